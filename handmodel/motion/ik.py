"""Inverse kinematics: the palm pose and 25 joint angles of every frame from the markers.

Per frame, weighted robust least squares of the hand's model markers
(:mod:`handmodel.hand.markermodel`) against the measured ones, over the palm's pose in the lab
(6 DOF) and the 22 joint angles of the digits, with the joint limits as bounds:

* Levenberg-Marquardt on iteratively reweighted residuals (the Cauchy loss by default,
  scale a few millimetres: a wild marker barely pulls), damping ``lambda`` times the
  Hessian's diagonal with Nielsen's update, starting at ``LAMBDA_START`` and at least
  ``LAMBDA_REJECTED`` after a rejected step; the bounds by an active set (a joint at its
  limit whose gradient points outward is held there; a step that would cross a limit stops
  at it and the other variables are solved again), never by clipping the result;
* markers missing in a frame (gaps, NaN) are dropped from that frame's cost;
* frames are solved in interleaved streams of consecutive frames (``stream_frames``): the
  first frame of a stream starts from a closed-form posture (joint centres from the
  markers, angles from segment directions, :func:`handmodel.motion.posture.closed_form_posture`),
  every other frame from the previous frame's solution (warm start); all streams advance
  together, vectorized with numpy, on Gauss-Newton's model ``J^T W J``. Frames that need
  more than ``stream_iterations`` are continued together on the full Hessian model
  (:func:`_add_second_order`: Gauss-Newton's plus the residuals' curvature, which on noisy
  data dominates in weakly determined directions such as a nearly straight thumb's axial
  rotation, where Gauss-Newton's steps overshoot and zig-zag for hundreds of iterations),
  and a frame that still does not converge is solved again from its closed-form start,
  keeping the better of the two; ``Posture.converged`` flags the rest;
* the model's marker function (:class:`handmodel.hand.markermodel.MarkerKinematics`) is exact
  for every marker kind and so is its analytic Jacobian (tested against finite differences
  and, for rigid markers, Pinocchio's frame Jacobians). Pinocchio has no batched
  kinematics, and per-frame Python calls into it are far too slow for whole recordings;
* each step is solved in the palm frame (residuals and Jacobians there, the palm's update
  ``o + R v``, ``R exp(w)``), its damping taken in the lab's coordinates: the steps of a
  solve in the lab frame without rotating every digit's Jacobian.

The wrist angles come from the forearm markers when the trial has them (zero otherwise).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import HandModelError
from ..hand import anthropometry as anth
from ..hand.kinematics import chain_positions
from ..hand.markermodel import MarkerKinematics, MarkerModel, chain_fk
from ..hand.parameters import HandParameters
from ..names import DIGIT_JOINTS, DIGITS, JOINT_NAMES, WRIST_MARKER
from ..trials.markers import MarkerTrial
from .posture import Posture, closed_form_posture, wrist_angles

LAMBDA_START = 1e-3
"""The damping at a frame's first step (times the Hessian's diagonal)."""

LAMBDA_CONVERGED = 1.0
"""A step counts for convergence only if damped by at most this (times the diagonal)."""

LAMBDA_REJECTED = 0.1
"""After a rejected step the damping is at least this: a smaller one barely shortens it."""
LOSSES = ("cauchy", "huber", "l2")

IK_CHUNK_FRAMES = 20_000
"""Frames per chunk of a long trial (whole streams; bounds the IK's working memory)."""

# The coupled (distal) joint and the joint that drives it, per digit kind (indices into
# DIGIT_JOINTS[digit]): DIP from PIP, the thumb's IP from its MCP flexion.
COUPLED_JOINT = {"thumb": (5, 3), "finger": (3, 2)}


@dataclass(frozen=True)
class IKOptions:
    """Options of the IK.

    Attributes:
        loss: robust loss on each marker's 3D residual: "cauchy", "huber" or "l2".
        scale_m: the loss's scale (residuals well below it count as least squares).
        max_iterations: iterations per frame at most (in each of the two solves of a frame
            the streams leave unconverged: continued, then from the closed form).
        tolerance: a frame has converged when an accepted step's largest component is below
            this (rad or m)...
        cost_tolerance: ... or when an accepted step lowers its cost by less than this
            fraction of it. ``Posture.converged`` means exactly one of these two held at
            the frame's last step; in a direction the markers barely determine, the angles
            may then still be some degrees from the minimum (the cost within about 1e-4 of
            it on the noisy caliscope keypoints).
        weights: per marker label a weight (default 1).
        exclude: marker labels left out of the cost.
        coupling: per digit ``(a, b)``: its distal joint follows ``a + b * driver`` (DIP from
            PIP, the thumb's IP from its MCP flexion) instead of being solved for.
        stream_frames: frames per warm-started stream (see :func:`solve`); the first frame of
            each stream starts from the closed-form posture.
        stream_iterations: iterations per frame within a stream; frames that need more
            are continued together afterwards (up to ``max_iterations``).
    """

    loss: str = "cauchy"
    scale_m: float = 0.005
    max_iterations: int = 100
    tolerance: float = 1e-6
    cost_tolerance: float = 1e-5
    weights: Mapping[str, float] = field(default_factory=dict)
    exclude: tuple[str, ...] = ()
    coupling: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    stream_frames: int = 32
    stream_iterations: int = 8

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise HandModelError(f"IKOptions.loss must be one of {LOSSES}, got {self.loss!r}")
        if not (math.isfinite(self.scale_m) and self.scale_m > 0):
            raise HandModelError(f"IKOptions.scale_m must be positive, got {self.scale_m}")
        if self.max_iterations < 1 or not self.tolerance > 0:
            raise HandModelError("IKOptions needs max_iterations >= 1 and a positive tolerance")
        for d in self.coupling:
            if d not in DIGITS:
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
        # per digit each joint's place in its chain (the second-order term's order)
        self.chain_pos = {d: chain_positions(d, kin.params.digit(d)) for d in DIGITS}
        self.options = options
        self.second_order = False  # the full Hessian model (set by _solve_frames)
        self.digits = DIGITS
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
            names = DIGIT_JOINTS[d]
            lim = np.array([anth.JOINT_LIMITS_RAD[n] for n in names])
            free = np.arange(len(names))
            if d in options.coupling:
                j, drv = COUPLED_JOINT["thumb" if d == "thumb" else "finger"]
                a, b = options.coupling[d]
                self.coupling[d] = (j, drv, float(a), float(b))
                free = free[free != j]
            self.free[d] = free
            self.lo[d], self.hi[d] = lim[:, 0], lim[:, 1]
        self.cols: dict[str, slice] = {}
        col = 6
        for d in self.digits:
            self.cols[d] = slice(col, col + len(self.free[d]))
            col += len(self.free[d])
        self.nvar = col
        self.lo_free = np.concatenate([self.lo[d][self.free[d]] for d in self.digits])
        self.hi_free = np.concatenate([self.hi[d][self.free[d]] for d in self.digits])

    def full_q(self, d: str, q: np.ndarray) -> np.ndarray:
        """Apply the digit's coupling (if any) to angles (..., n)."""
        if d not in self.coupling:
            return q
        j, drv, a, b = self.coupling[d]
        q = q.copy()
        q[..., j] = np.clip(a + b * q[..., drv], self.lo[d][j], self.hi[d][j])
        return q

    def palm_frame_markers(self, q: dict[str, np.ndarray], frames: np.ndarray):
        """Model markers (n, M, 3) in the palm frame for the given frames, and per digit the
        Jacobian (n, K, 3, free) of its markers w.r.t. its free variables."""
        n = len(frames)
        out = np.empty((n, len(self.labels), 3))
        k = len(self.kin.palm)
        out[:, :k] = self.kin.palm_positions()
        jac = {}
        qf = {d: self.full_q(d, q[d]) for d in self.digits}
        ev = self.kin.evaluate(qf)
        if self.second_order:  # every joint's Jacobian and axis (for _add_second_order)
            for d in self.digits:
                jac["_full" + d] = ev[d][1]
                jac["_axes" + d] = chain_fk(d, self.kin.params.digit(d), qf[d],
                                            self.kin.side_sign)[2]  # fmt: skip
        for d in self.digits:
            pos, J = ev[d]
            out[:, self.slices[d]] = pos
            if d in self.coupling:
                j, drv, _, b = self.coupling[d]
                J = J.copy()
                J[..., drv] += b * J[..., j]
            jac[d] = J[..., self.free[d]]
        return out, jac

    def cost_terms(self, P, R, o, frames):
        """Residuals (n, M, 3) in the palm frame, their norms, robust weights (n, M) and the
        cost (n,)."""
        r = P - np.matmul(self.y[frames] - o[:, None, :], R)  # R^T (y - o) row-wise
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


def _normal_equations(prob: _Problem, P, jac, r, w):
    """Gauss-Newton's ``H = J^T W J`` (n, nvar, nvar) and the gradient ``g = J^T W r``.

    Everything is in the palm frame (residuals, Jacobians): the palm's update is a
    translation ``v`` and a rotation ``w`` in its own frame, ``o + R v`` and ``R exp(w)``,
    so the digits' Jacobians are used as the kinematics gives them.
    """
    n = len(P)
    nvar = prob.nvar
    M = len(prob.labels)
    Jp = np.empty((n, M, 3, 6))  # w.r.t. the palm's translation and rotation: [I, -[P]x]
    Jp[..., 0:3] = np.eye(3)
    Jp[..., 3:6] = _skew_apply(P)
    wf = np.repeat(w, 3, axis=1)[..., None]  # (n, 3M, 1)
    rf = r.reshape(n, M * 3, 1)
    wrf = wf * rf
    Jpf = Jp.reshape(n, M * 3, 6)
    JpW = np.swapaxes(Jpf * wf, 1, 2)  # (n, 6, 3M)
    H = np.zeros((n, nvar, nvar))
    g = np.empty((n, nvar))
    H[:, :6, :6] = JpW @ Jpf
    g[:, :6] = (np.swapaxes(Jpf, 1, 2) @ wrf)[..., 0]
    for d in prob.digits:  # the digits' blocks: each digit's markers depend on its joints only
        c = prob.cols[d]
        sl = prob.slices[d]
        rows = slice(3 * sl.start, 3 * sl.stop)
        Jd = jac[d].reshape(n, -1, c.stop - c.start)  # (n, 3K, k)
        JdT = np.swapaxes(Jd, 1, 2)
        JdW = JdT * np.swapaxes(wf[:, rows], 1, 2)  # (n, k, 3K)
        H[:, c, c] = JdW @ Jd
        H[:, c, :6] = JdW @ Jpf[:, rows]
        H[:, :6, c] = np.swapaxes(H[:, c, :6], 1, 2)
        g[:, c] = (JdT @ wrf[:, rows])[..., 0]
    return H, g


def _step(prob: _Problem, q, R, o, frames, P, jac, r, w, lam):
    """One damped step for the given frames: new (q, R, o) candidates, the largest step and
    the decrease the quadratic model predicts.

    The model is Gauss-Newton's (``prob.second_order`` false: the streams) or the full
    Hessian's (:func:`_add_second_order`, falling back to Gauss-Newton's in a frame where its
    damped step is no descent); the bounds by the active set of :func:`_bounded_solve`.
    """
    n = len(frames)
    digits = prob.digits
    nvar = prob.nvar
    Hgn, g = _normal_equations(prob, P, jac, r, w)
    so = prob.second_order
    H = _add_second_order(prob, Hgn, P, jac, r, w) if so else Hgn
    # active bounds: a joint at a limit whose descent direction (-g) points outward
    x = np.concatenate([q[d][:, prob.free[d]] for d in digits], axis=1)
    lo, hi = prob.lo_free, prob.hi_free
    eps = 1e-12
    act = np.zeros((n, nvar), dtype=bool)
    act[:, 6:] = ((x <= lo + eps) & (g[:, 6:] > 0)) | ((x >= hi - eps) & (g[:, 6:] < 0))
    # Levenberg-Marquardt damping, lam times the Hessian's diagonal in the lab's coordinates
    # (the palm's rotation there is R w): the same steps as a solve in the lab frame
    diag = np.einsum("tii->ti", Hgn).copy()
    Hrr = Hgn[:, 3:6, 3:6]
    diag[:, 3:6] = np.einsum("tij,tjk,tik->ti", R, Hrr, R)  # diag(R Hrr R^T)
    scale = np.maximum(diag, 1e-9 * np.maximum(diag.max(axis=1, keepdims=True), 1e-12))
    A = H.copy()
    damp = lam[:, None] * scale
    A.reshape(n, -1)[:, :: nvar + 1] += damp
    A[:, 3:6, 3:6] -= damp[:, 3:6, None] * np.eye(3)  # the rotation's: R^T diag R
    A[:, 3:6, 3:6] += np.einsum("tji,tj,tjk->tik", R, damp[:, 3:6], R)
    g[act] = 0.0
    # bounds relative to the current point (the palm is free)
    blo = np.full((n, nvar), -np.inf)
    bhi = np.full((n, nvar), np.inf)
    blo[:, 6:] = lo - x
    bhi[:, 6:] = hi - x
    dx = _bounded_solve(A, -g, act, blo, bhi)
    if so:  # the full model may be indefinite: where its step is no descent, Gauss-Newton's
        gdx = np.sum(g * dx, axis=1)
        bad = (gdx >= 0) | (gdx + 0.5 * np.einsum("ti,tij,tj->t", dx, H, dx) >= 0)
        if bad.any():
            A2 = Hgn[bad] + (A[bad] - H[bad])  # the same damping
            dx[bad] = _bounded_solve(A2, -g[bad], act[bad], blo[bad], bhi[bad])
            H[bad] = Hgn[bad]
    # the decrease the quadratic model predicts (for the damping's gain ratio)
    pred = -(np.sum(g * dx, axis=1) + 0.5 * np.einsum("ti,tij,tj->t", dx, H, dx))
    o_new = o + np.einsum("tij,tj->ti", R, dx[:, 0:3])
    R_new = R @ _rodrigues(dx[:, 3:6])
    q_new = {}
    dlab = np.einsum("tij,tpj->tpi", R, dx[:, :6].reshape(n, 2, 3))  # the palm's step in
    step = np.abs(dlab).max(axis=(1, 2))  # the lab's coordinates
    for d in digits:
        c = prob.cols[d]
        qd = q[d].copy()
        f = prob.free[d]
        new = np.clip(qd[:, f] + dx[:, c], prob.lo[d][f], prob.hi[d][f])
        step = np.maximum(step, np.abs(new - qd[:, f]).max(axis=1))
        qd[:, f] = new
        q_new[d] = qd
    return q_new, R_new, o_new, step, pred


def _add_second_order(prob: _Problem, H, P, jac, r, w):
    """``H`` (Gauss-Newton's ``J^T W J``) plus the residuals' curvature ``sum w r . d2p``.

    Gauss-Newton leaves out that term; on noisy data with weakly determined directions (a
    nearly straight thumb's axial rotation) it is up to 20 times ``J^T W J`` there, and the
    Gauss-Newton steps overshoot and zig-zag for hundreds of iterations. For a marker turning
    with joints ``a`` (proximal) and ``b``, ``d2p / da db = W_a x dp/db`` (``W_a`` the joint's
    axis), so the term is ``W_a . V_b`` with ``V_b = sum_m w_m J_mb x r_m``; the palm's
    rotation is proximal to every joint (its axes the palm frame's) and its own block is
    ``sum w (r_a P_b + r_b P_a) / 2 - (r . P) delta_ab``. Exact for rigid markers, for skin
    markers the rigid part of their motion. The robust loss's weights are held (IRLS).
    """
    H = H.copy()
    rP = np.einsum("tm,tmi,tmj->tij", w, r, P)
    H[:, 3:6, 3:6] += 0.5 * (rP + np.swapaxes(rP, 1, 2))
    H[:, 3:6, 3:6] -= np.einsum("tii->t", rP)[:, None, None] * np.eye(3)
    for d in prob.digits:
        c, sl, free = prob.cols[d], prob.slices[d], prob.free[d]
        Jf = np.moveaxis(jac["_full" + d], 3, 2)  # (n, K, joints, 3)
        V = np.einsum("tk,tkbi->tbi", w[:, sl], np.cross(Jf, r[:, sl, None, :]))  # (n, nf, 3)
        S = np.einsum("tai,tbi->tab", jac["_axes" + d], V)  # S[a, b] for a proximal of b
        nf = S.shape[1]
        pos = prob.chain_pos[d]
        S = np.where(pos[:, None] <= pos[None, :], S, np.swapaxes(S, 1, 2))
        C = np.zeros((nf, len(free)))  # full joints from the free ones (the coupling)
        C[free, np.arange(len(free))] = 1.0
        if d in prob.coupling:
            j, drv, _, b = prob.coupling[d]
            C[j, list(free).index(drv)] = b
        H[:, c, c] += C.T @ S @ C
        X = np.swapaxes(V, 1, 2) @ C  # (n, 3, free): the palm's rotation with the joints
        H[:, 3:6, c] += X
        H[:, c, 3:6] += np.swapaxes(X, 1, 2)
    return H


def _bounded_solve(A, rhs, fixed, blo, bhi, rounds: int = 3):
    """Solve ``A dx = rhs`` per frame with the variables ``fixed`` held at 0; a variable
    whose step leaves ``[blo, bhi]`` stops at the bound and the rest are solved again (up to
    ``rounds`` solves, each only for the frames that need it)."""
    n, nvar = rhs.shape
    dx = np.zeros((n, nvar))
    todo = np.arange(n)
    fixed = fixed.copy()
    fixed_dx = np.zeros((n, nvar))
    eye = np.eye(nvar)
    for i in range(rounds):
        if i == 0:  # nothing held at a bound yet but the active set: no step to carry
            Ai, fi, fdx, b, bl, bh = A, fixed, fixed_dx, rhs, blo, bhi
        else:
            Ai, fi, fdx, bl, bh = A[todo], fixed[todo], fixed_dx[todo], blo[todo], bhi[todo]
            b = rhs[todo] - np.matmul(Ai, fdx[..., None])[..., 0]
        keep = ~fi
        if fi.any():
            Ai = Ai * (keep[:, :, None] & keep[:, None, :]) + fi[:, :, None] * eye
            b = np.where(fi, fdx, b)
        d = np.linalg.solve(Ai, b[..., None])[..., 0]
        dx[todo] = d
        over = keep & ((d < bl) | (d > bh))
        rows = over.any(axis=1)
        if i == rounds - 1 or not rows.any():
            break
        fixed_dx[todo] = np.where(over, np.clip(d, bl, bh), fdx)
        fixed[todo] |= over
        todo = todo[rows]
    return dx


def _solve_frames(prob: _Problem, q, R, o, frames, max_iterations=None, second_order=True):
    """Damped Newton steps on the given frames from (q, R, o) (the full Hessian model of
    :func:`_add_second_order`; ``second_order=False``: Gauss-Newton's); returns the solution,
    the final cost and the converged flag per frame (arrays over ``frames``)."""
    opt = prob.options
    prob.second_order = second_order
    q = {d: v.copy() for d, v in q.items()}
    R, o = R.copy(), o.copy()
    n = len(frames)
    lam = np.full(n, LAMBDA_START)
    nu = np.full(n, 2.0)
    converged = np.zeros(n, dtype=bool)
    P, jac = prob.palm_frame_markers(q, frames)
    r, _, w, cost = prob.cost_terms(P, R, o, frames)
    state = (q, jac, R, o, P, r, w, cost, lam, nu)
    active = np.arange(n)
    for _ in range(max_iterations or opt.max_iterations):
        if active.size == 0:
            break
        fa = frames[active]
        done, small = _lm_iteration(prob, state, active, fa)
        converged[active[small]] = True
        active = active[~done]
    prob.second_order = False
    return q, R, o, cost, converged


def _lm_iteration(prob, state, active, frames):
    """One damped Gauss-Newton step of the slots ``active`` (at ``frames``), accepted or
    rejected in ``state`` by :func:`_lm_update`; returns per slot done, converged."""
    q, jac, R, o, P, r, w, _, lam, _ = state
    qa = {d: q[d][active] for d in q}
    ja = {d: jac[d][active] for d in jac}
    qn, Rn, on, step, pred = _step(prob, qa, R[active], o[active], frames, P[active], ja,
                                   r[active], w[active], lam[active])  # fmt: skip
    Pn, jn = prob.palm_frame_markers(qn, frames)
    rn_, _, wn, cn = prob.cost_terms(Pn, Rn, on, frames)
    return _lm_update(prob, state, active, qn, Rn, on, Pn, jn, rn_, wn, cn, step, pred)


def _lm_update(prob, state, idx, qn, Rn, on, Pn, jn, rn_, wn, cn, step, pred):
    """Accept or reject the candidate steps of the slots ``idx`` (Nielsen's damping update);
    returns per slot whether it is done and whether it converged."""
    opt = prob.options
    q, jac, R, o, P, r, w, cost, lam, nu = state
    old = cost[idx]
    gain = (old - cn) / np.maximum(pred, 1e-300)
    better = (cn <= old) & ((gain > 1e-3) | (old - cn <= 1e-14 + 0 * old))
    # converged: an accepted step that is small or gains little, and not only because the
    # damping shortened it (at most LAMBDA_CONVERGED times the diagonal: about the full step)
    small = better & (lam[idx] <= LAMBDA_CONVERGED)
    small &= (step < opt.tolerance) | (old - cn <= opt.cost_tolerance * old + 1e-16)
    acc = idx[better]
    for d in q:
        q[d][acc] = qn[d][better]
        jac[d][acc] = jn[d][better]
    R[acc], o[acc], P[acc], r[acc], w[acc], cost[acc] = (
        Rn[better],
        on[better],
        Pn[better],
        rn_[better],
        wn[better],
        cn[better],
    )
    gb = np.clip(gain[better], 0.0, 1.0)
    lam[acc] = np.maximum(lam[acc] * np.maximum(1 / 3, 1 - (2 * gb - 1) ** 3), 1e-15)
    nu[acc] = 2.0
    rej = idx[~better]
    lam[rej] = np.maximum(lam[rej] * nu[rej], LAMBDA_REJECTED)
    nu[rej] = nu[rej] * 2.0
    return small | (lam[idx] > 1e8), small


def _solve_streams(prob: _Problem, heads, seg, T, init, iterations, store):
    """Every stream's frames in order, each from the previous frame's solution (its first
    from ``init``), at most ``iterations`` damped Gauss-Newton steps per frame.

    The streams advance asynchronously: a stream whose frame is done moves on to its next
    frame while the others keep iterating, so every step works on a full batch of streams.
    Each frame's iterations are exactly those of :func:`_solve_frames` from the same start.
    """
    q0, R0, o0 = init
    S = len(heads)
    q = {d: v.copy() for d, v in q0.items()}
    R, o = R0.copy(), o0.copy()
    frame = heads.copy()
    last = np.minimum(heads + seg, T) - 1
    P, jac = prob.palm_frame_markers(q, frame)
    r, _, w, cost = prob.cost_terms(P, R, o, frame)
    lam, nu, iters = np.full(S, LAMBDA_START), np.full(S, 2.0), np.zeros(S, dtype=int)
    state = (q, jac, R, o, P, r, w, cost, lam, nu)
    active = np.arange(S)
    while active.size:
        fa = frame[active]
        done, small = _lm_iteration(prob, state, active, fa)
        iters[active] += 1
        done |= iters[active] >= iterations
        fin = active[done]
        nxt = fin[:0]
        if fin.size:
            store(frame[fin], ({d: q[d][fin] for d in q}, R[fin], o[fin], cost[fin],
                               small[done]))  # fmt: skip
            nxt = fin[frame[fin] < last[fin]]
            if nxt.size:  # the next frame from this one's solution (P, jac depend on q only)
                frame[nxt] += 1
                r[nxt], _, w[nxt], cost[nxt] = prob.cost_terms(P[nxt], R[nxt], o[nxt],
                                                               frame[nxt])  # fmt: skip
                lam[nxt], nu[nxt], iters[nxt] = LAMBDA_START, 2.0, 0
        active = np.sort(np.concatenate([active[~done], nxt]))


def solve(
    trial: MarkerTrial,
    params: HandParameters,
    joint_names: tuple[str, ...] = JOINT_NAMES,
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
        A :class:`handmodel.motion.posture.Posture` (palm pose, q, per-marker residuals,
        convergence).
    """
    options = options or IKOptions()
    kin = MarkerKinematics(params, markers)
    T = trial.n_frames
    lo = {d: np.array([anth.JOINT_LIMITS_RAD[n][0] for n in DIGIT_JOINTS[d]])
          for d in DIGITS}  # fmt: skip
    hi = {d: np.array([anth.JOINT_LIMITS_RAD[n][1] for n in DIGIT_JOINTS[d]])
          for d in DIGITS}  # fmt: skip

    def frames_of(idx) -> MarkerTrial:
        return dataclasses.replace(trial, positions_m=trial.positions_m[idx])

    def start(prob, idx):
        """The closed-form start of some frames (over exactly those frames), in the bounds."""
        sub = frames_of(idx)
        if trial.has(WRIST_MARKER):
            R0, o0, q0 = closed_form_posture(sub, params)
        else:  # a sparse marker set (no joint markers): the palm markers registered
            R0, o0, q0 = registered_start(sub, kin)
        q0 = {d: prob.full_q(d, np.clip(v, lo[d], hi[d])) for d, v in q0.items()}
        return q0, R0, o0

    # Frames are solved in S interleaved streams of consecutive frames: every frame but the
    # first of its stream starts from the previous frame's solution (warm start), and all
    # streams are solved at once (vectorized). Long trials go in chunks of whole streams
    # (bounded memory); every frame's iterations are the same as without chunks.
    seg = max(1, min(int(options.stream_frames), -(-T // 64)))  # at least 64 streams
    heads_all = np.arange(0, T, seg)
    prob = _Problem(frames_of(slice(0, 0)), kin, options)
    h_q, h_R, h_o = start(prob, heads_all)  # the closed form over all heads at once
    M = len(prob.labels)
    q = {d: np.zeros((T, len(DIGIT_JOINTS[d]))) for d in DIGITS}
    R, o = np.zeros((T, 3, 3)), np.zeros((T, 3))
    cost, conv = np.zeros(T), np.zeros(T, dtype=bool)
    chunk = seg * max(1, IK_CHUNK_FRAMES // seg)
    for a in range(0, T, chunk):
        b = min(a + chunk, T)
        prob = _Problem(frames_of(slice(a, b)), kin, options)
        qc = {d: v[a:b] for d, v in q.items()}  # views: the chunk's frames
        Rc, oc, cc, vc = R[a:b], o[a:b], cost[a:b], conv[a:b]

        def store(idx, sol, qc=qc, Rc=Rc, oc=oc, cc=cc, vc=vc):
            qs, Rs, os_, cs, vs = sol
            for d in qc:
                qc[d][idx] = qs[d]
            Rc[idx], oc[idx], cc[idx], vc[idx] = Rs, os_, cs, vs

        hs = slice(a // seg, a // seg + -(-(b - a) // seg))
        init = ({d: v[hs] for d, v in h_q.items()}, h_R[hs], h_o[hs])
        _solve_streams(prob, np.arange(0, b - a, seg), seg, b - a, init,
                       options.stream_iterations, store)  # fmt: skip
        # frames not converged within the stream's iterations: continued, all at once
        retry = np.nonzero(~vc)[0]
        if retry.size:
            init = {d: qc[d][retry] for d in qc}
            store(retry, _solve_frames(prob, init, Rc[retry], oc[retry], retry))
    # frames that still did not converge: again from the closed form, keeping the better
    retry = np.nonzero(~conv)[0]
    if retry.size:
        prob = _Problem(frames_of(retry), kin, options)
        q0, R0, o0 = start(prob, retry)
        q1, R1, o1, c1, v1 = _solve_frames(prob, q0, R0, o0, np.arange(retry.size))
        better = (v1 & ~conv[retry]) | ((v1 == conv[retry]) & (c1 < cost[retry]))
        idx = retry[better]
        for d in q:
            q[d][idx] = q1[d][better]
        R[idx], o[idx], cost[idx], conv[idx] = R1[better], o1[better], c1[better], v1[better]
    P = np.empty((T, M, 3))
    residual = np.empty((T, M))
    for a in range(0, T, chunk):
        b = min(a + chunk, T)
        prob = _Problem(frames_of(slice(a, b)), kin, options)
        f = np.arange(b - a)
        P[a:b], _ = prob.palm_frame_markers({d: v[a:b] for d, v in q.items()}, f)
        lab = np.einsum("tij,tmj->tmi", R[a:b], P[a:b]) + o[a:b, None, :]
        residual[a:b] = np.linalg.norm(lab - _measured(frames_of(slice(a, b)), prob), axis=-1)
    angles = {}
    for d in DIGITS:
        qd = prob.full_q(d, q[d])
        for j, name in enumerate(DIGIT_JOINTS[d]):
            angles[name] = qd[:, j]
    angles.update(wrist_angles(trial, R, params.mirror_sign))
    qout = np.stack([angles[n] for n in joint_names], axis=1)
    # a frame in which no marker of the model is seen has no pose of its own (it holds its
    # start): not converged, whatever the solver said
    cols = [trial.labels.index(lb) for lb in prob.labels if lb in trial.labels]
    conv = conv & np.isfinite(trial.positions_m[:, cols]).all(axis=2).any(axis=1)
    return Posture.from_ik(
        trial=trial,
        params=params,
        joint_names=tuple(joint_names),
        q=qout,
        q_by_digit={d: prob.full_q(d, q[d]) for d in DIGITS},
        palm_rotation=R,
        palm_origin_m=o,
        model_labels=tuple(prob.labels),
        model_markers_in_palm_m=P,
        residuals_m=residual,
        converged=conv,
        cost=cost,
    )


def estimate_posture(
    trial: MarkerTrial,
    params: HandParameters,
    joint_names: tuple[str, ...] = JOINT_NAMES,
    options=None,
    markers=None,
) -> Posture:
    """Palm pose and joint angles of every frame of a trial for a hand, by IK.

    Args:
        trial: the markers.
        params: the hand.
        joint_names: the order of q (``HandModel.joint_names``).
        options: :class:`IKOptions`.
        markers: the hand's marker model (default: its own).
    """
    return solve(trial, params, joint_names, options, markers)


def registered_start(trial: MarkerTrial, kin: MarkerKinematics):
    """The IK's start without joint markers: the palm by its markers, the digits straight.

    The palm pose is the rigid registration (Kabsch) of the model's palm markers onto the
    measured ones (at least three present); frames with fewer hold the previous frame's pose.

    Returns:
        palm rotation (T, 3, 3), palm origin (T, 3), angles per digit (T, n_joints), zeros.
    """
    T = trial.n_frames
    model = kin.palm_positions()
    labels = kin.labels(None)
    index = {lab: i for i, lab in enumerate(trial.labels)}
    cols = [index.get(lab, -1) for lab in labels]
    y = np.full((T, len(labels), 3), np.nan)
    for m, c in enumerate(cols):
        if c >= 0:
            y[:, m] = trial.positions_m[:, c]
    ok = np.isfinite(y).all(axis=-1)  # (T, K)
    R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
    o = np.zeros((T, 3))
    good = ok.sum(axis=1) >= 3
    for t in np.nonzero(good)[0]:
        a, b = model[ok[t]], y[t, ok[t]]
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        U, _, Vt = np.linalg.svd((b - cb).T @ (a - ca))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
        R[t] = U @ D @ Vt
        o[t] = cb - R[t] @ ca
    if good.any():
        idx = np.where(good, np.arange(T), -1)
        np.maximum.accumulate(idx, out=idx)
        idx = np.where(idx < 0, np.argmax(good), idx)
        R, o = R[idx], o[idx]
    else:
        o[:] = np.nan_to_num(np.nanmean(trial.positions_m.reshape(-1, 3), axis=0))
    q = {d: np.zeros((T, len(DIGIT_JOINTS[d]))) for d in DIGITS}
    return R, o, q


def _measured(trial: MarkerTrial, prob: _Problem) -> np.ndarray:
    """(T, M, 3) the measured markers in the model's label order (NaN where absent)."""
    out = np.full((trial.n_frames, len(prob.labels), 3), np.nan)
    index = {lab: i for i, lab in enumerate(trial.labels)}
    for m, lab in enumerate(prob.labels):
        if lab in index:
            out[:, m] = trial.positions_m[:, index[lab]]
    return out
