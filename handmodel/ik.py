"""Inverse kinematics: the palm pose and 25 joint angles of every frame from the markers.

Per frame, weighted robust least squares of the hand's model markers
(:mod:`handmodel.markermodel`) against the measured ones, over the palm's pose in the lab
(6 DOF) and the 22 joint angles of the digits, with the joint limits as bounds:

* Gauss-Newton with Levenberg damping on iteratively reweighted residuals (the Cauchy loss by
  default, scale a few millimetres: a wild marker barely pulls); the bounds by an active set
  (a joint at its limit whose gradient points outward is held there) and projection, never
  by clipping the result;
* markers missing in a frame (gaps, NaN) are dropped from that frame's cost;
* every frame starts from a closed-form posture (joint centres from the markers, angles from
  segment directions, :func:`handmodel.posture.closed_form_posture`), where a digit without
  its markers holds the previous frame's angles; a frame that does not converge is solved
  again from the previous frame's solution and keeps the better of the two;
* all frames are solved at once, vectorized with numpy (Pinocchio has no batched kinematics
  and per-frame Python calls are two orders of magnitude too slow); the model's marker
  function is exact for every marker kind, its Jacobian by forward differences per digit,
  the palm's analytic. Tests check the kinematics against Pinocchio's frames.

The wrist angles come from the forearm markers when the trial has them (zero otherwise).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from . import anthropometry as anth
from .errors import HandModelError
from .markermodel import MarkerKinematics, MarkerModel
from .markers import MarkerTrial
from .parameters import HandParameters

LOSSES = ("cauchy", "huber", "l2")

# The coupled (distal) joint and the joint that drives it, per digit kind (indices into
# DIGIT_JOINTS[digit]): DIP from PIP, the thumb's IP from its MCP flexion.
COUPLED_JOINT = {"thumb": (5, 3), "finger": (3, 2)}


@dataclass(frozen=True)
class IKOptions:
    """Options of the IK.

    Attributes:
        loss: robust loss on each marker's 3D residual: "cauchy", "huber" or "l2".
        scale_m: the loss's scale (residuals well below it count as least squares).
        max_iterations: Gauss-Newton iterations per frame at most.
        tolerance: a frame has converged when its largest step is below this (rad or m).
        weights: per marker label a weight (default 1).
        exclude: marker labels left out of the cost.
        coupling: per digit ``(a, b)``: its distal joint follows ``a + b * driver`` (DIP from
            PIP, the thumb's IP from its MCP flexion) instead of being solved for.
    """

    loss: str = "cauchy"
    scale_m: float = 0.005
    max_iterations: int = 40
    tolerance: float = 1e-7
    weights: Mapping[str, float] = field(default_factory=dict)
    exclude: tuple[str, ...] = ()
    coupling: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise HandModelError(f"IKOptions.loss must be one of {LOSSES}, got {self.loss!r}")
        if not (math.isfinite(self.scale_m) and self.scale_m > 0):
            raise HandModelError(f"IKOptions.scale_m must be positive, got {self.scale_m}")
        if self.max_iterations < 1 or not self.tolerance > 0:
            raise HandModelError("IKOptions needs max_iterations >= 1 and a positive tolerance")
        for d in self.coupling:
            if d not in anth.DIGITS:
                raise HandModelError(f"IKOptions.coupling: unknown digit {d!r}")
        object.__setattr__(self, "exclude", tuple(x.upper() for x in self.exclude))


def _skew_apply(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the matrices -[v]x (the derivative of R p w.r.t. a left rotation)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return -np.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape(*v.shape, 3)


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) of rotation vectors (T, 3)."""
    th = np.linalg.norm(w, axis=-1)[:, None, None]
    K = -_skew_apply(w)
    small = th < 1e-12
    th_s = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(th_s) / th_s)
    b = np.where(small, 0.5, (1 - np.cos(th_s)) / th_s**2)
    return np.eye(3) + a * K + b * (K @ K)


class _Problem:
    """The markers of one hand against one trial, with the digit variables laid out."""

    def __init__(self, trial: MarkerTrial, kin: MarkerKinematics, options: IKOptions):
        self.kin = kin
        self.options = options
        self.digits = anth.DIGITS
        self.labels = list(kin.labels(None))
        self.slices = {}
        start = len(self.labels)
        for d in self.digits:
            lab = kin.labels(d)
            self.slices[d] = slice(start, start + len(lab))
            self.labels.extend(lab)
            start += len(lab)
        T = trial.n_frames
        M = len(self.labels)
        y = np.full((T, M, 3), np.nan)
        w0 = np.zeros(M)
        index = {lab: i for i, lab in enumerate(trial.labels)}
        for m, lab in enumerate(self.labels):
            if lab in index:
                y[:, m] = trial.positions_m[:, index[lab]]
                w0[m] = 0.0 if lab in options.exclude else float(options.weights.get(lab, 1.0))
        self.present = np.isfinite(y).all(axis=-1) & (w0 > 0)
        self.y = np.where(self.present[..., None], y, 0.0)
        self.w0 = w0
        # per digit the free variables (coupled joint removed) and their bounds
        self.free: dict[str, np.ndarray] = {}
        self.lo: dict[str, np.ndarray] = {}
        self.hi: dict[str, np.ndarray] = {}
        self.coupling: dict[str, tuple[int, int, float, float]] = {}
        for d in self.digits:
            names = anth.DIGIT_JOINTS[d]
            lim = np.array([anth.JOINT_LIMITS_RAD[n] for n in names])
            free = np.arange(len(names))
            if d in options.coupling:
                j, drv = COUPLED_JOINT["thumb" if d == "thumb" else "finger"]
                a, b = options.coupling[d]
                self.coupling[d] = (j, drv, float(a), float(b))
                free = free[free != j]
            self.free[d] = free
            self.lo[d], self.hi[d] = lim[:, 0], lim[:, 1]

    def full_q(self, d: str, q: np.ndarray) -> np.ndarray:
        """Apply the digit's coupling (if any) to angles (..., n)."""
        if d not in self.coupling:
            return q
        j, drv, a, b = self.coupling[d]
        q = q.copy()
        q[..., j] = np.clip(a + b * q[..., drv], self.lo[d][j], self.hi[d][j])
        return q

    def palm_frame_markers(self, q: dict[str, np.ndarray], frames: np.ndarray) -> np.ndarray:
        """(n, M, 3) model markers in the palm frame for the given frames."""
        n = len(frames)
        out = np.empty((n, len(self.labels), 3))
        k = len(self.kin.palm)
        out[:, :k] = self.kin.palm_positions()
        for d in self.digits:
            out[:, self.slices[d]] = self.kin.digit_positions(d, self.full_q(d, q[d]))
        return out

    def cost_terms(self, P, R, o, frames):
        """Residuals (n, M, 3), their norms, robust weights (n, M) and cost (n,)."""
        r = np.einsum("tij,tmj->tmi", R, P) + o[:, None, :] - self.y[frames]
        rn = np.sqrt(np.einsum("tmi,tmi->tm", r, r))
        c = self.options.scale_m
        present = self.present[frames]
        w0 = self.w0[None, :] * present
        if self.options.loss == "cauchy":
            rho = 0.5 * c * c * np.log1p((rn / c) ** 2)
            w = 1.0 / (1.0 + (rn / c) ** 2)
        elif self.options.loss == "huber":
            rho = np.where(rn <= c, 0.5 * rn**2, c * (rn - 0.5 * c))
            w = np.where(rn <= c, 1.0, c / np.maximum(rn, 1e-300))
        else:
            rho = 0.5 * rn**2
            w = np.ones_like(rn)
        return r, rn, w * w0, np.sum(rho * w0, axis=1)


def _step(prob: _Problem, q, R, o, frames, P, r, w, lam):
    """One damped Gauss-Newton step for the given frames: new (q, R, o) candidates."""
    n = len(frames)
    digits = prob.digits
    nvar = 6 + sum(len(prob.free[d]) for d in digits)
    M = len(prob.labels)
    J = np.zeros((n, M, 3, nvar))
    X = np.einsum("tij,tmj->tmi", R, P)  # R p, markers relative to the palm origin
    J[:, :, :, 0:3] = np.eye(3)
    J[:, :, :, 3:6] = _skew_apply(X)
    col = 6
    h = 1e-6
    for d in digits:
        sl = prob.slices[d]
        base = P[:, sl]
        for j in prob.free[d]:
            qp = q[d].copy()
            qp[:, j] += h
            dP = (prob.kin.digit_positions(d, prob.full_q(d, qp)) - base) / h
            J[:, sl, :, col] = np.einsum("tij,tmj->tmi", R, dP)
            col += 1
    Jf = J.reshape(n, M * 3, nvar)
    wf = np.repeat(w, 3, axis=1)
    rf = r.reshape(n, M * 3)
    H = np.einsum("tki,tk,tkj->tij", Jf, wf, Jf)
    g = np.einsum("tki,tk,tk->ti", Jf, wf, rf)
    # active bounds: a joint at a limit whose descent direction (-g) points outward
    x = np.concatenate([q[d][:, prob.free[d]] for d in digits], axis=1)
    lo = np.concatenate([prob.lo[d][prob.free[d]] for d in digits])
    hi = np.concatenate([prob.hi[d][prob.free[d]] for d in digits])
    eps = 1e-12
    active = ((x <= lo + eps) & (g[:, 6:] > 0)) | ((x >= hi - eps) & (g[:, 6:] < 0))
    act = np.concatenate([np.zeros((n, 6), dtype=bool), active], axis=1)
    diag = np.einsum("tii->ti", H)
    scale = np.maximum(diag, 1e-9 * np.maximum(diag.max(axis=1, keepdims=True), 1e-12))
    A = H + (lam[:, None] * scale)[:, :, None] * np.eye(nvar)
    keep = ~act
    A = A * (keep[:, :, None] & keep[:, None, :]) + np.where(act, 1.0, 0.0)[:, :, None] * np.eye(
        nvar
    )
    g = np.where(act, 0.0, g)
    dx = -np.linalg.solve(A, g[..., None])[..., 0]
    o_new = o + dx[:, 0:3]
    R_new = _rodrigues(dx[:, 3:6]) @ R
    q_new = {}
    col = 6
    step = np.abs(dx[:, :6]).max(axis=1)
    for d in digits:
        k = len(prob.free[d])
        qd = q[d].copy()
        f = prob.free[d]
        new = np.clip(qd[:, f] + dx[:, col : col + k], prob.lo[d][f], prob.hi[d][f])
        step = np.maximum(step, np.abs(new - qd[:, f]).max(axis=1))
        qd[:, f] = new
        q_new[d] = qd
        col += k
    return q_new, R_new, o_new, step


def _solve_frames(prob: _Problem, q, R, o, frames):
    """Damped Gauss-Newton on the given frames from (q, R, o); returns the solution, the
    final cost and the converged flag per frame (arrays over ``frames``)."""
    opt = prob.options
    q = {d: v.copy() for d, v in q.items()}
    R, o = R.copy(), o.copy()
    n = len(frames)
    lam = np.full(n, 1e-4)
    converged = np.zeros(n, dtype=bool)
    P = prob.palm_frame_markers(q, frames)
    r, _, w, cost = prob.cost_terms(P, R, o, frames)
    active = np.arange(n)
    for _ in range(opt.max_iterations):
        if active.size == 0:
            break
        fa = frames[active]
        qa = {d: q[d][active] for d in q}
        qn, Rn, on, step = _step(prob, qa, R[active], o[active], fa, P[active], r[active],
                                 w[active], lam[active])  # fmt: skip
        Pn = prob.palm_frame_markers(qn, fa)
        rn_, _, wn, cn = prob.cost_terms(Pn, Rn, on, fa)
        better = cn <= cost[active] * (1 + 1e-12) + 1e-18
        acc = active[better]
        for d in q:
            q[d][acc] = qn[d][better]
        R[acc], o[acc], P[acc], r[acc], w[acc], cost[acc] = (
            Rn[better], on[better], Pn[better], rn_[better], wn[better], cn[better]
        )
        lam[acc] = np.maximum(lam[acc] / 3.0, 1e-9)
        rej = active[~better]
        lam[rej] = lam[rej] * 8.0
        done = (better & (step < opt.tolerance)) | (lam[active] > 1e8)
        converged[active[better & (step < opt.tolerance)]] = True
        active = active[~done]
    return q, R, o, cost, converged


def solve(
    trial: MarkerTrial,
    params: HandParameters,
    joint_names: tuple[str, ...] = anth.JOINT_NAMES,
    options: IKOptions | None = None,
    markers: MarkerModel | None = None,
):
    """Inverse kinematics of a trial for a hand.

    Args:
        trial: the markers (lab frame).
        params: the hand.
        joint_names: the order of the output's q (``HandModel.joint_names``).
        options: see :class:`IKOptions`.
        markers: the marker model (default: the hand's own).

    Returns:
        A :class:`handmodel.posture.Posture` (palm pose, q, per-marker residuals, convergence).
    """
    from .posture import Posture, closed_form_posture, wrist_angles

    options = options or IKOptions()
    kin = MarkerKinematics(params, markers)
    prob = _Problem(trial, kin, options)
    T = trial.n_frames
    R0, o0, q0 = closed_form_posture(trial, params)
    q0 = {
        d: np.clip(v, prob.lo[d], prob.hi[d]) for d, v in q0.items()
    }  # a start inside the bounds
    for d in prob.coupling:
        q0[d] = prob.full_q(d, q0[d])
    frames = np.arange(T)
    q, R, o, cost, conv = _solve_frames(prob, q0, R0, o0, frames)
    # frames that did not converge: again from the previous frame's solution
    retry = np.nonzero(~conv & (frames > 0))[0]
    for _ in range(2):
        if retry.size == 0:
            break
        prev = retry - 1
        q1, R1, o1, c1, v1 = _solve_frames(
            prob, {d: q[d][prev] for d in q}, R[prev], o[prev], retry
        )
        better = (c1 < cost[retry]) | (v1 & ~conv[retry])
        idx = retry[better]
        for d in q:
            q[d][idx] = q1[d][better]
        R[idx], o[idx], cost[idx] = R1[better], o1[better], c1[better]
        conv[idx] = v1[better]
        retry = np.nonzero(~conv & (frames > 0))[0]
    P = prob.palm_frame_markers(q, frames)
    lab = np.einsum("tij,tmj->tmi", R, P) + o[:, None, :]
    residual = np.linalg.norm(lab - _measured(trial, prob), axis=-1)  # NaN where absent
    angles = {}
    for d in anth.DIGITS:
        qd = prob.full_q(d, q[d])
        for j, name in enumerate(anth.DIGIT_JOINTS[d]):
            angles[name] = qd[:, j]
    angles.update(wrist_angles(trial, R, params.mirror_sign))
    qout = np.stack([angles[n] for n in joint_names], axis=1)
    return Posture.from_ik(
        trial=trial,
        params=params,
        joint_names=tuple(joint_names),
        q=qout,
        q_by_digit={d: prob.full_q(d, q[d]) for d in anth.DIGITS},
        palm_rotation=R,
        palm_origin_m=o,
        model_labels=tuple(prob.labels),
        model_markers_in_palm_m=P,
        residuals_m=residual,
        converged=conv,
        cost=cost,
    )


def _measured(trial: MarkerTrial, prob: _Problem) -> np.ndarray:
    """(T, M, 3) the measured markers in the model's label order (NaN where absent)."""
    out = np.full((trial.n_frames, len(prob.labels), 3), np.nan)
    index = {lab: i for i, lab in enumerate(trial.labels)}
    for m, lab in enumerate(prob.labels):
        if lab in index:
            out[:, m] = trial.positions_m[:, index[lab]]
    return out
