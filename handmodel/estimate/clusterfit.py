"""The cluster protocol's lengths: the joint centres where the bones' own poses put them
(docs/method.md, "The cluster protocol").

With a rigid triad on every phalanx (and the thumb's metacarpal) and the palm's markers (the
four finger metacarpals' shaft markers and ``WRIST``), each bone's pose per frame is the
least-squares rigid fit of its cluster (:func:`cluster_poses`), and each joint's centre the
point fixed in both bones (SCoRE, Ehrig et al. 2006, J Biomech 39:2798), found for a whole
digit at once with each cluster's skin slide along its bone (one coefficient per bone and
radian of its distal joint's bend): one linear least-squares problem per digit
(:func:`digit_system`). A phalanx's length is the distance between its two centres in its own
frame; the distal phalanx's runs to the fingertip marker (on the nail, rigid on the distal
cluster), as in the paper's model.

Two things the motion cannot give are said as such:

* the directions of the unknowns the data pin less well than the placement prior (what a
  motion barely moves): those lean on the reference, the point nearest the joint's skin
  marker (along the axis a joint turns about, the digit's midline there:
  :func:`midline_place`). Along each direction the estimate weighs the data's value against
  the reference's by their inverse variances (:func:`data_weight`: the data's block-bootstrap
  SD, :func:`direction_sd`, drawn within each trial, against the prior, ``PriorWidths.
  placement_m`` per coordinate), first in each joint's SCoRE, which gives the reference of
  the digit's system, then in that system, where a bootstrap replicate or a time block weighs
  them alike (the prior as a penalty on the normal equations). A hinge's axis (the model's
  PIP, DIP and thumb IP, :data:`HINGES`) is left to the reference whatever the data seem to
  say. The prior's part goes into the intervals ("reference");
* the thumb's CMC: a grasp and the levels calibration turn its metacarpal about one axis (one
  synergy), and a centre fitted to them can be millimetres off along that axis with a
  bootstrap SD of tenths (on ours 4.4 mm short on average). The metacarpal then keeps the
  marker fit's length and interval, like the palm's links. Where the motion turns it about a
  second axis by :data:`CMC_SPAN_DEG` or more (the calibration's thumb circumduction,
  ``synth --calibration spread``; :func:`rotation_span_deg`), its length is the clusters' too,
  with the CMC's reference below its marker by the nominal depth
  (:func:`reference_centres`). ``DigitClusters.links`` says which lengths the fit takes.

A cluster's rotation fitted to noisy markers comes out shrunk toward no rotation
(``E[R_est] = R (I - K)``); the products of two bones' rotations in the normal equations then
pull every centre toward its cluster (a proximal phalanx came out 2 mm short at 0.3 mm of
unfiltered noise). ``K`` is computed by Monte Carlo from each cluster's shape and the noise
its rigid fit leaves (:func:`attenuation`, a fixed seed) and undone in the cross-bone products
(:func:`digit_estimate`); nothing in it was chosen on a simulator. The markers are low-pass
filtered first like the shaft protocol's (``shaftfit.SMOOTH_WINDOW_S``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import FitError
from ..hand.anthropometry import NOMINAL_MARKER_DEPTH_M
from ..hand.landmarks import _kabsch, centres_from_markers, palm_axes, thumb_axis_reference
from ..names import (
    CLUSTER_MARKERS,
    DIGITS,
    FINGERS,
    PALM_CLUSTER_MARKERS,
    WRIST_MARKER,
    cluster_markers,
    digit_markers,
)
from ..trials.markers import MarkerTrial
from ..trials.markersets import CLUSTER_LINKS as URDF_LINKS
from .bootstrap import block_count, draw_blocks
from .clusterbootstrap import data_weight, direction_sd, part_sizes, reweighted
from .markerfit import PRIOR_DEPTH_SD_M
from .result import LinkDiagnostics
from .shaftfit import SHAFT_SLIDE_PRIOR_SD, moving_average, smoothing_frames, with_rigid_markers
from .uncertainty import PriorWidths, block_spread, time_blocks

ATTENUATION_SAMPLES = 5000
"""Noisy copies of a cluster's shape :func:`attenuation` fits."""
ATTENUATION_SEED = 0
"""Seed of :func:`attenuation`'s draws (the same trial gives the same lengths)."""
SELECTION = "weighted"
"""How much of a direction of the unknowns is taken from the data, in both passes (SCoRE per
joint, then the digit's system): ``"weighted"``, the data's value and the reference's weighed
by their inverse variances, the data's its block-bootstrap SD (:func:`direction_sd`,
:func:`data_weight`). The alternatives compared in ``experiments/diag_cluster_rules.py``:
``"bootstrap"``, all or nothing, the data's where that SD is below the placement prior
(where the SD is near the prior the choice flips with the bootstrap's draw: one MyoHand
thumb's metacarpal came out 0.1 or 2.3 mm off with two draws), and
``"residual"`` (the SD the residuals give it, the moving average's frames counted as one, the
feasibility study's rule, which kept directions that only the artefacts' systematic parts
determine: with less noise the lengths got worse)."""
CMC_SPAN_DEG = 20.0
"""The thumb's metacarpal is the clusters' where its rotation against the palm's cluster spans
at least this about two of its principal axes (:func:`rotation_span_deg`, the 1-99 % range):
SCoRE's error along the weakest axis is the markers' unmodelled motion over the angle turned
about it, and at 20 degrees (0.35 rad) the 0.2-0.4 mm that skin moves a cluster against its
bone gives 0.6-1.2 mm, within the placement prior. Measured on 12 subjects of each simulator
(docs/results/thumb_cmc.md): a grasp with the levels calibration spans 6-13 degrees (ours'
metacarpal 4.4 mm short from the clusters on average), with the spread segment's circumduction
26-36."""
RANK_TOLERANCE = 1e-3
"""A direction of the unknowns whose singular value is below this fraction of the largest is
never taken from the data, whatever the rule (:data:`SELECTION`): it amplifies any misfit of
the rigid model a thousandfold. On MyoHand's error-free trials the middle finger's MCP, which
its motions turn about its flexion axis alone (singular value 2e-5 of the largest), put the
proximal phalanx 150-330 mm off: with no noise the bootstrap saw no spread."""
MIN_FRAMES = 30
"""Fewest complete frames (every cluster of the digit, the palm's and its tip marker) a digit
needs."""

CLUSTERED_LINKS: dict[str, tuple[int, ...]] = {"thumb": (2, 3), **{f: (1, 2, 3) for f in FINGERS}}
"""Per digit the links (of its four, ``LINK_NAMES`` order) the cluster protocol always
estimates: a finger's three phalanges, the thumb's two. Every digit's palm link keeps the
marker fit's; the thumb's metacarpal too unless its CMC turns about two axes
(:func:`cmc_turns_twice`; ``DigitClusters.links`` has the links of a trial)."""

PALM_LABELS: tuple[str, ...] = (*PALM_CLUSTER_MARKERS, WRIST_MARKER)
"""The palm's cluster."""

HINGES: dict[str, tuple[int, ...]] = {"thumb": (2,), **{f: (1, 2) for f in FINGERS}}
"""Per digit the joints (0-2, proximal to distal) the hand model makes hinges: the fingers'
PIP and DIP, the thumb's IP. A hinge's centre may lie anywhere on its axis (every point of it
is fixed in both bones); whatever little the data seem to say about where (the axis's wobble,
which the markers' filter and skin distort) is not taken: the point nearest the joint's skin
marker moved along the axis to the digit's midline there (:func:`midline_place`) is, with the
reference's prior in the intervals."""

POINT_BONES = (0, 1, 1, 2, 2, 3, 3)
"""The bone (palm or thumb metacarpal's parent 0, then the three clustered bones) each of a
digit's seven points is in."""


def has_clusters(trial: MarkerTrial) -> bool:
    """Whether the trial carries clusters (any of the ``cluster`` marker set's bone-cluster
    markers; a digit whose markers are missing keeps the marker fit, and the fit says so)."""
    return any(trial.has(lab) for lab in CLUSTER_MARKERS)


def _points(trial: MarkerTrial, labels) -> np.ndarray:
    """The markers ``labels`` (T, k, 3), a marker the trial lacks all NaN."""
    gap = np.full((trial.n_frames, 3), np.nan)
    return np.stack([trial.marker(lab) if trial.has(lab) else gap for lab in labels], axis=1)


def smoothed(trial: MarkerTrial, trial_frames=()) -> MarkerTrial:
    """A cluster-protocol trial with its clusters, joint, tip and wrist markers filtered by the
    shaft protocol's moving average (:func:`handmodel.estimate.shaftfit.moving_average`)."""
    labels = (*PALM_LABELS, *CLUSTER_MARKERS, *(m for d in DIGITS for m in digit_markers(d)))
    return moving_average(trial, labels, trial_frames)


def cluster_poses(pts: np.ndarray):
    """A cluster's pose per frame: rotations (T, 3, 3) and translations (T, 3) with
    ``pts ~ R ref + t`` against its mean shape ``ref`` (K, 3) centred on its centroid, and
    that shape; NaN in a frame missing any of its markers."""
    ok = np.isfinite(pts).all(axis=(1, 2))
    sub = pts[ok]
    every = np.ones(sub.shape[:2], dtype=bool)
    ref = sub[0] - sub[0].mean(axis=0)
    for _ in range(3):
        rot, t = _kabsch(ref, sub, every)
        ref = np.einsum("tji,tkj->tki", rot, sub - t[:, None]).mean(axis=0)
        ref -= ref.mean(axis=0)
    rot_s, t_s = _kabsch(ref, sub, every)
    rot = np.full((pts.shape[0], 3, 3), np.nan)
    t = np.full((pts.shape[0], 3), np.nan)
    rot[ok], t[ok] = rot_s, t_s
    return rot, t, ref


def _principal_rotations(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Bone B's rotation relative to bone A (their clusters' rotations (T, 3, 3),
    :func:`cluster_poses`) over the frames where both are known, as rotation vectors about
    their mean in their principal axes (n, 3; largest variance first; radians)."""
    from scipy.spatial.transform import Rotation

    ok = np.isfinite(ra).all(axis=(1, 2)) & np.isfinite(rb).all(axis=(1, 2))
    rel = Rotation.from_matrix(np.einsum("tji,tjk->tik", ra[ok], rb[ok]))
    vec = (rel.mean().inv() * rel).as_rotvec()
    vec -= vec.mean(axis=0)
    return vec @ np.linalg.eigh(np.cov(vec.T))[1][:, ::-1]


def rotation_sd_deg(pts_a: np.ndarray, pts_b: np.ndarray) -> np.ndarray:
    """How much bone B turns against bone A about each axis: the principal SDs (3,, largest
    first, degrees) of B's rotation relative to A's (each from its cluster,
    :func:`_principal_rotations`). SCoRE places a joint's centre only along the axes it turns
    about: a second SD near the noise floor (the third's, about 1 degree at 0.3 mm of noise)
    leaves the centre free along the first axis (docs/method.md, "The cluster protocol")."""
    rot = _principal_rotations(cluster_poses(pts_a)[0], cluster_poses(pts_b)[0])
    return np.degrees(np.std(rot, axis=0, ddof=1))


def rotation_span_deg(pts_a: np.ndarray, pts_b: np.ndarray) -> np.ndarray:
    """The range (3,, degrees) of bone B's rotation against bone A's about each principal axis
    (:func:`_principal_rotations`, largest variance first) between its 1st and 99th
    percentiles: how far a motion turns the joint about each axis, as long as it takes more
    than 2 % of the frames (an SD over the whole trial is diluted by every frame that holds
    the joint still; :data:`CMC_SPAN_DEG`)."""
    return _span_deg(cluster_poses(pts_a)[0], cluster_poses(pts_b)[0])


def _span_deg(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """:func:`rotation_span_deg` from the two clusters' rotations."""
    rot = _principal_rotations(ra, rb)
    return np.degrees(np.percentile(rot, 99, axis=0) - np.percentile(rot, 1, axis=0))


def attenuation(pts: np.ndarray, rot: np.ndarray, t: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """How much the cluster's estimated rotation is shrunk by its markers' noise: ``K`` (3, 3,
    in the cluster's frame) with ``E[R_est] = R (I - K)``, by Monte Carlo: its shape with white
    noise of the variance its rigid fit leaves (3 k - 6 degrees of freedom per frame), fitted by
    the same Kabsch (:data:`ATTENUATION_SAMPLES` draws, :data:`ATTENUATION_SEED`). To first
    order ``K = (tr(C) I - C) / 2`` for the rotation noise's covariance ``C``; about a small
    cluster's weak axes the shrinkage is about twice that, hence the simulation."""
    ok = np.isfinite(t).all(axis=1)
    local = np.einsum("tji,tkj->tki", rot[ok], pts[ok] - t[ok, None])
    k = ref.shape[0]
    var = np.sum((local - ref) ** 2) / (ok.sum() * (3 * k - 6))
    rng = np.random.default_rng(ATTENUATION_SEED)
    noisy = ref[None] + rng.normal(0.0, np.sqrt(var), (ATTENUATION_SAMPLES, k, 3))
    r_mc, _ = _kabsch(ref, noisy, np.ones(noisy.shape[:2], dtype=bool))
    kk = np.eye(3) - r_mc.mean(axis=0)
    return 0.5 * (kk + kk.T)


def score(rot_a, t_a, rot_b, t_b, reference, rate_hz: float, prior_sd_m: float,
          hinge: bool = False, midline=None, sizes=None):  # fmt: skip
    """SCoRE: the point fixed in bones A and B (in A's and B's frames) over the frames given,
    in the directions the data pin (:data:`SELECTION`); along the others the point nearest
    ``reference`` (T, 3, lab). A ``hinge`` leaves its axis (the direction of the smallest
    singular value) to the reference whatever the data, and returns it (6,) too (None
    otherwise). A direction whose singular value is below :data:`RANK_TOLERANCE` of the
    largest is never taken from the data (the axis of a joint the motion turns about one axis
    only: error-free data that the rigid model does not quite fit put it anywhere). With
    ``midline`` (the digit's midline on either side of the joint, two (T, 3, lab):
    :func:`midline_place`) and the smallest singular value's direction (the axis the joint
    turns about most) left to the reference, the reference is moved along that axis to the
    midline's place on it. ``sizes``: the frames of each trial (:func:`direction_sd`)."""
    n = rot_a.shape[0]
    a = np.concatenate([rot_a, -rot_b], axis=2)  # (n, 3, 6)
    _, sv, vt = np.linalg.svd(a.reshape(3 * n, 6), full_matrices=False)
    keep = sv > RANK_TOLERANCE * sv[0]
    if hinge:
        keep[-1] = False
    gram = np.einsum("tri,trj->tij", a, a)
    rhs = np.einsum("tri,tr->ti", a, t_b - t_a)

    def centre(reference):
        in_a = np.einsum("tji,tj->ti", rot_a, reference - t_a).mean(axis=0)
        return np.concatenate([in_a, np.einsum("tji,tj->ti", rot_b, reference - t_b).mean(axis=0)])

    x0 = centre(reference)
    weight = keep.astype(float)
    if SELECTION in ("bootstrap", "weighted") and keep.any():
        sd = direction_sd(gram, rhs, x0, vt[keep].T, rate_hz, sizes)
        weight[keep] = data_weight(sd, prior_sd_m) if SELECTION == "weighted" else sd < prior_sd_m
    if midline is not None and weight[-1] < 1.0:  # the axis it turns about: the midline's place
        axis = np.einsum("tij,j->ti", rot_a, vt[-1, :3] / np.linalg.norm(vt[-1, :3]))
        along = midline_place(reference, axis, *midline)
        x0 = centre(reference + along[:, None] * axis)
    use = weight > 0
    basis = vt[use].T
    g, h = gram.sum(axis=0), rhs.sum(axis=0) - gram.sum(axis=0) @ x0
    x = x0 + basis @ (weight[use] * np.linalg.solve(basis.T @ g @ basis, basis.T @ h))
    return x[:3], x[3:], (vt[-1] if hinge else None)


def midline_place(point, axis, near, far) -> np.ndarray:
    """Where along a joint's axis (the line through the joint's skin marker ``point`` along the
    unit ``axis``, each (T, 3)) the digit's dorsal midline crosses it, as a signed distance
    from ``point`` (T,): the mean of the marker's own place on the axis (0) and of the place
    nearest the midline's line from ``near`` to ``far``, the midline on either side of the
    joint (a triad's straddling pair's midpoint, a finger metacarpal's shaft marker). The
    motion cannot tell
    that place (every point of a hinge's axis is fixed in both bones); a placement to one side
    (a marker on one condyle of the joint's head) lengthens or shortens the bone between two
    joints whose axes are not parallel. The line, not its points, because an axis is not
    square to its bones: a point on the shaft 15 mm away sits 3 mm along a 12-degree tilted
    axis from the point above the joint."""
    w = point - near
    d = far - near
    b, c = np.sum(axis * d, axis=1), np.sum(d * d, axis=1)
    s_line = (b * np.sum(d * w, axis=1) - c * np.sum(axis * w, axis=1)) / (c - b * b)
    return 0.5 * s_line


def _straddle(cluster: np.ndarray) -> np.ndarray:
    """A bone's midline point (T, 3) from its triad: the midpoint of ``C1`` and ``C2``, which
    sit either side of the bone's dorsal midline."""
    return 0.5 * (cluster[:, 0] + cluster[:, 1])


def _angle(rot_a, rot_b):
    rel = np.einsum("tji,tjk->tik", rot_a, rot_b)
    return np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))


def digit_system(poses, tip_lab, centres, tip, undo=None):
    """One digit's linear system over its frames: ``A`` (n, 12, 24) and ``b`` (n, 12) per
    frame, the reference ``x0`` (24,), and ``A`` with each rotation right-multiplied by its
    bone's ``undo`` (3 x 3; the bends stay those of the rotations as estimated), None without
    ``undo``. Unknowns: the digit's seven points (each joint's centre in its two bones'
    frames, then the tip point in the distal bone's), then each clustered bone's slide (per
    radian of its distal joint's bend, along the bone as the reference gives it). ``poses``:
    the four bones' (R, t) (the palm, or for the thumb the palm too, first); ``tip_lab`` (n, 3)
    the tip marker; ``centres``, ``tip``: the first pass."""
    c = [np.asarray(x) for pair in centres for x in pair]
    u = [c[2] - c[1], c[4] - c[3], tip - c[5]]
    u = [v / np.linalg.norm(v) for v in u]
    rots, ts = [p[0] for p in poses], [p[1] for p in poses]
    bend = [_angle(rots[1], rots[2]), _angle(rots[2], rots[3])]
    bend.append(bend[1])  # the distal bone slides with the DIP (IP), its proximal joint

    def matrix(rots):
        a = np.zeros((tip_lab.shape[0], 4, 3, 24))
        for j in range(3):  # joint j between bone j and bone j + 1
            a[:, j, :, 6 * j : 6 * j + 3] = rots[j]
            a[:, j, :, 6 * j + 3 : 6 * j + 6] = -rots[j + 1]
            if j >= 1:  # bone j slides (the palm does not)
                a[:, j, :, 21 + j - 1] = -bend[j - 1][:, None] * (rots[j] @ u[j - 1])
            a[:, j, :, 21 + j] = bend[j][:, None] * (rots[j + 1] @ u[j])
        a[:, 3, :, 18:21] = rots[3]  # the tip marker, rigid on the distal cluster
        a[:, 3, :, 23] = -bend[2][:, None] * (rots[3] @ u[2])
        return a.reshape(-1, 12, 24)

    b = np.stack([ts[1] - ts[0], ts[2] - ts[1], ts[3] - ts[2], tip_lab - ts[3]], axis=1)
    undone = None
    if undo is not None:
        undone = matrix([r @ m for r, m in zip(rots, undo, strict=True)])
    x0 = np.concatenate([*c, tip, np.zeros(3)])
    return matrix(rots), b.reshape(-1, 12), x0, undone


BONE_POINTS = ((1, 2), (3, 4), (5, 6))
"""Per clustered bone its two points of a digit's seven (its proximal centre, its distal
centre or the tip point): its length is their distance."""


def lengths_of(x: np.ndarray) -> np.ndarray:
    """The three bones' lengths (..., 3) of solutions ``x`` (..., 24)."""
    p = x[..., :21].reshape(*x.shape[:-1], 7, 3)
    near, far = zip(*BONE_POINTS, strict=True)
    return np.linalg.norm(p[..., list(far), :] - p[..., list(near), :], axis=-1)


def _length_jacobian(x: np.ndarray) -> np.ndarray:
    p = x[:21].reshape(7, 3)
    jac = np.zeros((3, 24))
    for k, (a, b) in enumerate(BONE_POINTS):
        e = (p[b] - p[a]) / np.linalg.norm(p[b] - p[a])
        jac[k, 3 * b : 3 * b + 3], jac[k, 3 * a : 3 * a + 3] = e, -e
    return jac


@dataclass(frozen=True)
class DigitClusters:
    """One digit's cluster estimate and what its intervals need.

    Attributes:
        digit: the digit.
        lengths_m: its three clustered bones' lengths (the thumb: metacarpal, proximal,
            distal; only the last two are used).
        rows: the trial's frames the estimate used (complete in every cluster).
        gram: (n, 24, 24) each frame's normal-equation matrix (rotation noise undone).
        rhs: (n, 24) each frame's right-hand side.
        x0: the reference (24,); ``basis`` (24, r) the directions the data pin (the rest keep
            ``x0``); ``x`` the solution.
        reference_var_m2: (3,) the lengths' variance from the prior of the directions left
            to the reference.
        frame_sd_m: (3,) the SD over the frames of each bone's length seen from its
            neighbours (its proximal centre through the proximal bone's pose, its distal
            centre through the distal bone's, the tip marker itself): how well the clusters'
            centres agree frame by frame.
        links: the digit's links (1-3) whose lengths the fit takes from here
            (:data:`CLUSTERED_LINKS`, and the thumb's metacarpal where its CMC turns about two
            axes: :data:`CMC_SPAN_DEG`).
    """

    digit: str
    lengths_m: np.ndarray
    rows: np.ndarray
    gram: np.ndarray
    rhs: np.ndarray
    x0: np.ndarray
    basis: np.ndarray
    x: np.ndarray
    reference_var_m2: np.ndarray
    frame_sd_m: np.ndarray
    links: tuple[int, ...] = ()
    penalty: np.ndarray | None = None

    def weighted_lengths(self, weights: np.ndarray) -> np.ndarray:
        """The lengths (W, 3) of the estimate with the frames reweighted (W, n) in the
        directions it keeps (a bootstrap replicate, a time block), each held toward the
        reference as the estimate holds it (``penalty`` in proportion to the frames weighed: a
        time block's estimate weighs its data against the reference as the trial's does)."""
        penalty = self.penalty
        if penalty is not None:
            penalty = penalty * (weights.sum(axis=1, keepdims=True) / weights.shape[1])
        coef = reweighted(self.gram, self.rhs, self.x0, self.basis, weights, penalty)
        return lengths_of(self.x0 + coef @ self.basis.T)


def reference_prior_var_m2(placement_sd_m: float, base_sd_m: float | None = None) -> np.ndarray:
    """The reference's prior variance (24,) per unknown of a digit's system: the base joint's
    point in both its bones (6) with ``base_sd_m`` (default ``placement_sd_m``), the other two
    joints' points and the tip point (15) with ``placement_sd_m``, the three bones' slides
    with ``SHAFT_SLIDE_PRIOR_SD``."""
    base = placement_sd_m if base_sd_m is None else base_sd_m
    return np.r_[np.full(6, base), np.full(15, placement_sd_m),
                 np.full(3, SHAFT_SLIDE_PRIOR_SD)] ** 2  # fmt: skip


def digit_estimate(
    digit: str,
    palm: np.ndarray,
    bones: list[np.ndarray],
    joints: np.ndarray,
    rate_hz: float,
    placement_sd_m: float,
    window: int,
    cache: dict | None = None,
    base_sd_m: float | None = None,
    trial_frames=(),
) -> DigitClusters:
    """One digit's cluster estimate (module doc).

    Args:
        digit: the digit.
        palm: (T, 5, 3) the palm's cluster; ``bones``: the three bones' clusters (T, 3, 3).
        joints: (T, 4, 3) the digit's joint and tip markers (the reference, the tip).
        rate_hz: the trial's frame rate (the bootstrap's blocks, :func:`direction_sd`).
        placement_sd_m: the placement prior (``PriorWidths.placement_m``): a direction is kept
            where the data pin it better (:data:`SELECTION`); it is also the SD of the
            reference in the others.
        window: the moving average's frames (the ``"residual"`` rule counts them as one).
        cache: clusters' poses and shrinkage already computed (by ``id``; the palm's, shared
            by the digits of a trial).
        base_sd_m: the SD of the base joint's reference in the directions left to it
            (default ``placement_sd_m``; below its marker by a prior depth, the depth's SD
            too: :func:`cluster_fit`), in the first pass's SCoRE and the digit's system.
        trial_frames: the frames of each trial put together (:func:`direction_sd` draws
            within each); default one trial.

    Raises:
        FitError: fewer than :data:`MIN_FRAMES` complete frames.
    """
    clusters = [palm, *bones]
    ok = np.isfinite(joints).all(axis=(1, 2))
    for c in clusters:
        ok &= np.isfinite(c).all(axis=(1, 2))
    rows = np.flatnonzero(ok)
    if rows.size < MIN_FRAMES:
        raise FitError(f"{digit}: {rows.size} frames with every cluster complete, "
                       f"{MIN_FRAMES} needed")  # fmt: skip
    cache = {} if cache is None else cache
    fitted = [_pose(c, cache) for c in clusters]
    poses = [(rot[rows], t[rows]) for (rot, t, _), _ in fitted]
    shrink = [k for _, k in fitted]
    ref = joints[rows]
    # the midline on either side of each joint: a finger's metacarpal shaft marker, the triads
    sides = [None if digit == "thumb" else palm[rows, FINGERS.index(digit)],
             *(_straddle(c[rows]) for c in bones)]  # fmt: skip
    midlines = [None if sides[j] is None else (sides[j], sides[j + 1]) for j in range(3)]
    sizes = part_sizes(rows, trial_frames)
    base_sd = placement_sd_m if base_sd_m is None else base_sd_m
    first = [score(*poses[j], *poses[j + 1], ref[:, j], rate_hz,
                   base_sd if j == 0 else placement_sd_m, j in HINGES[digit], midlines[j], sizes)
             for j in range(3)]  # fmt: skip
    centres = [(ca, cb) for ca, cb, _ in first]
    r3, t3 = poses[3]
    tip = np.median(np.einsum("tji,tj->ti", r3, ref[:, 3] - t3), axis=0)
    undo = [np.linalg.inv(np.eye(3) - k) for k in shrink]
    a, b, x0, de = digit_system(poses, ref[:, 3], centres, tip, undo)
    bone = np.array([k for k in POINT_BONES for _ in range(3)] + [1, 2, 3])
    same = bone[:, None] == bone[None, :]
    gram = np.where(same, np.einsum("tri,trj->tij", a, a), np.einsum("tri,trj->tij", de, de))
    rhs = np.einsum("tri,tr->ti", de, b)
    axes = np.zeros((24, 3))  # each hinge's axis (in both bones' frames): left to x0
    for j, (_, _, axis) in enumerate(first):
        if axis is not None:
            axes[6 * j : 6 * j + 6, j] = axis
    proj = np.eye(24) - axes @ axes.T
    gram = proj @ gram @ proj
    rhs = rhs @ proj
    g_all, h_all = gram.sum(axis=0), rhs.sum(axis=0) - gram.sum(axis=0) @ x0
    lam, vec = np.linalg.eigh(g_all)
    pos = lam > RANK_TOLERANCE**2 * lam.max()
    prior = reference_prior_var_m2(placement_sd_m, base_sd_m)
    weight = np.zeros(24)  # of the data, per direction (0: the reference alone)
    if SELECTION == "residual":
        full = vec[:, pos] @ ((vec[:, pos].T @ h_all) / lam[pos])
        resid = b - np.einsum("tri,i->tr", a, x0 + full)
        sigma2 = np.sum(resid**2) / max(resid.size - 24, 1)
        weight[pos] = np.sqrt(sigma2 * window / lam[pos]) < placement_sd_m
    else:
        sd = direction_sd(gram, rhs, x0, vec[:, pos], rate_hz, sizes)
        prior_sd = np.sqrt(np.einsum("ik,i,ik->k", vec[:, pos], prior, vec[:, pos]))
        weight[pos] = data_weight(sd, prior_sd) if SELECTION == "weighted" else sd < placement_sd_m
    keep = weight > 0
    basis, w = vec[:, keep], weight[keep]
    x = x0 + basis @ (w * (basis.T @ h_all) / lam[keep])
    rest = np.eye(24) - (basis * w) @ basis.T  # how the reference reaches the estimate
    cov = rest @ (rest.T * prior[:, None])  # the prior's, in the directions left to it
    jac = _length_jacobian(x)
    placement = np.einsum("ki,ij,kj->k", jac, cov, jac)
    p = x[:21].reshape(7, 3)
    lab = [np.einsum("tij,j->ti", poses[k][0], p[i]) + poses[k][1]
           for k, i in ((0, 0), (2, 3), (1, 2), (3, 5), (2, 4))]  # fmt: skip
    per_frame = [np.linalg.norm(lab[0] - lab[1], axis=1), np.linalg.norm(lab[2] - lab[3], axis=1),
                 np.linalg.norm(lab[4] - ref[:, 3], axis=1)]  # fmt: skip
    frame_sd = np.array([np.std(v) for v in per_frame])
    penalty = lam[keep] * (1.0 - w) / w  # the reference's prior as data: w of the data's
    return DigitClusters(digit, lengths_of(x), rows, gram, rhs, x0, basis, x, placement,
                         frame_sd, CLUSTERED_LINKS[digit], penalty)  # fmt: skip


def _pose(cluster: np.ndarray, cache: dict):
    """A cluster's pose (:func:`cluster_poses`) and its rotations' shrinkage
    (:func:`attenuation`), computed once per array while ``cache`` lives (the palm's is shared
    by a trial's digits)."""
    if id(cluster) not in cache:
        rot, t, ref = cluster_poses(cluster)
        # the array itself is kept, so that its id is not reused while the cache lives
        cache[id(cluster)] = ((rot, t, ref), attenuation(cluster, rot, t, ref), cluster)
    return cache[id(cluster)][:2]


def reference_centres(trial: MarkerTrial, depths_m: dict, side_sign: int) -> dict:
    """Per digit of ``depths_m`` (its three joint markers' depths, the marker fit's) the joint
    centres below its skin markers (T, 4, 3; the tip stays the tip marker): each marker moved
    by its depth into the digit along its joint's bisector
    (:func:`handmodel.hand.landmarks.centres_from_markers`, the back of the hand's normal from
    the wrist and MCP markers). The reference of :func:`digit_estimate` (where a skin marker
    itself would put a centre its depth, 5-15 mm, too far dorsal in the directions a motion
    leaves open)."""
    mcp = [trial.marker(digit_markers(d)[0]) for d in ("index", "middle", "little")]
    # the back normal, and the palm axes from the wrist marker itself (no depth)
    rot, _, z = palm_axes(trial.marker(WRIST_MARKER), *mcp, 0.0, side_sign, fill_gaps=False)
    thumb_ref = np.einsum("tij,j->ti", rot, thumb_axis_reference(side_sign))
    out = {}
    for d, depths in depths_m.items():
        markers = np.stack([trial.marker(m) for m in digit_markers(d)], axis=1)
        ok = np.isfinite(markers).all(axis=(1, 2)) & np.isfinite(z).all(axis=1)
        ok &= np.isfinite(thumb_ref).all(axis=1)
        centres = np.full(markers.shape, np.nan)
        if ok.any():
            centres[ok] = centres_from_markers(d, markers[ok], np.asarray(depths)[None], z[ok],
                                               thumb_ref[ok], iterations=4)  # fmt: skip
        out[d] = centres
    return out


def cluster_fit(trial: MarkerTrial, placement_sd_m: float, trial_frames=(),
                depths_m: dict | None = None, side_sign: int = 1) -> dict:  # fmt: skip
    """Every digit's cluster estimate (:func:`digit_estimate`), on the trial filtered as the
    protocol filters it; a digit with too few complete frames is left out. The reference: with
    ``depths_m`` (per digit its joint markers' depths) the centres below the skin markers
    (:func:`reference_centres`), without it the skin markers themselves; the thumb's CMC,
    where the motion turns it about two axes (:data:`CMC_SPAN_DEG`: its metacarpal is then
    the clusters' too), below its marker by the nominal depth if ``depths_m`` has no thumb.
    A base joint's reference below its marker has the depth prior's SD
    (``markerfit.PRIOR_DEPTH_SD_M``) besides the placement's in the directions left to it."""
    trial = smoothed(trial, trial_frames)
    window = smoothing_frames(trial.rate_hz)
    palm = _points(trial, PALM_LABELS)
    below = {} if depths_m is None else reference_centres(trial, depths_m, side_sign)
    out, cache = {}, {}
    for d in DIGITS:
        bones = [_points(trial, bone) for bone in cluster_markers(d)]
        joints = np.stack([trial.marker(m) for m in digit_markers(d)], axis=1)
        links = CLUSTERED_LINKS[d]
        if d == "thumb" and cmc_turns_twice(_pose(palm, cache)[0][0], _pose(bones[0], cache)[0][0]):
            links = (1, *links)
            if d not in below:
                below |= reference_centres(trial, {d: NOMINAL_MARKER_DEPTH_M[d]}, side_sign)
        base_sd_m = None
        if d in below:  # the base joint's reference below its marker (reference_centres)
            joints[:, 0] = below[d][:, 0]
            base_sd_m = float(np.hypot(placement_sd_m, PRIOR_DEPTH_SD_M))
        try:
            est = digit_estimate(d, palm, bones, joints, trial.rate_hz, placement_sd_m, window,
                                 cache, base_sd_m, trial_frames)  # fmt: skip
        except FitError:
            continue
        out[d] = dataclasses.replace(est, links=links)
    return out


def cmc_span_deg(rot_palm: np.ndarray, rot_metacarpal: np.ndarray) -> float:
    """How far the thumb's metacarpal turns against the palm about its second axis: the
    second largest range of :func:`rotation_span_deg`, from the two clusters' rotations
    (:func:`cluster_poses`); NaN with fewer than :data:`MIN_FRAMES` frames where both are
    known."""
    known = np.isfinite(rot_palm).all(axis=(1, 2)) & np.isfinite(rot_metacarpal).all(axis=(1, 2))
    if known.sum() < MIN_FRAMES:
        return float("nan")
    return float(np.sort(_span_deg(rot_palm, rot_metacarpal))[-2])


def cmc_turns_twice(rot_palm: np.ndarray, rot_metacarpal: np.ndarray) -> bool:
    """Whether the thumb's CMC turns about two axes by :data:`CMC_SPAN_DEG` or more
    (:func:`cmc_span_deg`; the clusters then give the thumb's metacarpal)."""
    return bool(cmc_span_deg(rot_palm, rot_metacarpal) >= CMC_SPAN_DEG)


@dataclass(frozen=True)
class ClusterFit:
    """A trial's cluster estimates and the frames they rest on (what their intervals need).

    Attributes:
        digits: per digit with enough complete frames its :class:`DigitClusters`.
        n_frames, rate_hz: the fitted trial's frames and rate.
        trial_frames: the frames of each trial put together in it (the filter's and the
            drift blocks' boundaries).
    """

    digits: dict[str, DigitClusters]
    n_frames: int
    rate_hz: float
    trial_frames: tuple[int, ...]

    def links(self, digit: str) -> tuple[int, ...]:
        """The digit's links whose lengths are the clusters' (none without an estimate)."""
        return self.digits[digit].links if digit in self.digits else ()


def with_cluster_lengths(result, trial: MarkerTrial, options):
    """A marker fit's result with the cluster protocol's lengths (``DigitClusters.links``) in
    its hand and its link diagnostics, its clusters rigid on their links in its marker model
    (:func:`handmodel.estimate.shaftfit.with_rigid_markers`) and its estimate
    (:class:`ClusterFit`) in ``result.clusters``; the result as it is when the trial has no
    clusters."""
    if not has_clusters(trial):
        return result
    frames = tuple(options.trial_frames)
    if sum(frames) != trial.n_frames:  # the filter then takes the frames as one trial
        frames = (trial.n_frames,)
    side_sign = 1 if result.params.side == "right" else -1
    fits = cluster_fit(trial, PriorWidths().placement_m, frames, side_sign=side_sign)
    digits, diagnostics = {}, {}
    for d, f in fits.items():
        p = result.params.digit(d)
        lengths = list(p.lengths_m)
        links = list(result.digits[d].links)
        by = list(p.links_estimated_by or ("markers",) * 4)
        for j in f.links:
            lengths[j - 1] = float(f.lengths_m[j - 1])
            by[j] = "clusters"
            links[j] = LinkDiagnostics(links[j].name, lengths[j - 1], float(f.frame_sd_m[j - 1]),
                                       int(f.rows.size))  # fmt: skip
        digits[d] = dataclasses.replace(p, lengths_m=tuple(lengths), links_estimated_by=tuple(by))
        diagnostics[d] = dataclasses.replace(result.digits[d], links=tuple(links))
    missing = [d for d in DIGITS if d not in fits]
    clusters = ClusterFit(fits, trial.n_frames, trial.rate_hz, frames)
    if 1 in clusters.links("thumb"):
        rest = "palm's links the marker fit's; the thumb's metacarpal the clusters', its CMC " \
               "turned about two axes"  # fmt: skip
    else:
        rest = "thumb's metacarpal and the palm's links the marker fit's: the motion turns the " \
               f"CMC about a second axis by less than {CMC_SPAN_DEG:g} degrees"  # fmt: skip
    note = f"cluster protocol: the phalanges' lengths are the clusters' joint centres (the {rest})"
    if missing:
        note += f"; too few complete cluster frames for {', '.join(missing)}: marker fit there"
    params = result.params.replace(**digits)
    rigid = [(lab, d, 0, "palm") for d, lab in zip(FINGERS, PALM_CLUSTER_MARKERS)]
    rigid += [(lab, d, k + 1, link) for d in DIGITS
              for k, (bone, link) in enumerate(zip(cluster_markers(d), URDF_LINKS[d]))
              for lab in bone]  # fmt: skip
    params = with_rigid_markers(params, trial, [r for r in rigid if trial.has(r[0])])
    return dataclasses.replace(result, params=params, digits={**result.digits, **diagnostics},
                               warnings=(*result.warnings, note), clusters=clusters)  # fmt: skip


def _block_counts(n_frames, start, stop, rate_hz, replicates, seed) -> np.ndarray:
    """How often a block bootstrap of frames ``start:stop`` alone draws each of ``n_frames``
    (replicates, n_frames)."""
    out = np.zeros((replicates, n_frames))
    out[:, start:stop] = draw_blocks((stop - start,), rate_hz, replicates, seed).counts()
    return out


def cluster_variances(fit: ClusterFit, seed: int,
                      replicates: int) -> dict[str, dict[str, np.ndarray]]:  # fmt: skip
    """Per digit of ``fit`` the variance (3,) of its clustered lengths per source.

    * "frames": the circular block bootstrap within each trial
      (:func:`~handmodel.estimate.bootstrap.draw_blocks`, the marker fit's draw), each
      replicate the estimate reweighted in its kept directions.
    * "drift": the spread between the marker fit's time blocks
      (:func:`handmodel.estimate.uncertainty.time_blocks`) beyond each block's
      own frame noise (its own block bootstrap): a block holds part of the motion, so its
      estimate's variance is not the whole trial's scaled by its frames (on simulated trials
      without drift that scaling gave "drift" of up to 3 mm).
    * "reference": the reference's prior in the directions left to it.
    """
    n, rate = fit.n_frames, fit.rate_hz
    counts = draw_blocks(fit.trial_frames or (n,), rate, replicates, seed).counts()
    kk = max(block_count(n, rate), 2.0)
    within = block_bootstraps(fit, seed, max(replicates // 4, 20))
    out = {}
    for d, dc in fit.digits.items():
        reps = dc.weighted_lengths(counts[:, dc.rows])
        frame_var = np.var(reps, axis=0) * kk / (kk - 1.0)
        ss, expected, dof = drift_terms(dc, within, rate)
        drift = np.maximum(ss - expected, 0.0) / dof if dof else np.full(3, np.nan)
        out[d] = {"frames": frame_var, "drift": drift, "reference": dc.reference_var_m2}
    return out


def block_bootstraps(fit: ClusterFit, seed: int, replicates: int) -> list[list[tuple]]:
    """Per trial of ``fit``, per time block of it (:func:`~handmodel.estimate.uncertainty.
    time_blocks`): the frame counts (replicates, n) of the block's own bootstrap (seed ``seed
    + 1 + k`` for its k-th block) and the block's frame indicator (n,)."""
    n, rate = fit.n_frames, fit.rate_hz
    frame = np.arange(n)
    return [[(_block_counts(n, a, b, rate, replicates, seed + 1 + k), (frame >= a) & (frame < b))
             for k, (a, b) in enumerate(trial_blocks)]
            for trial_blocks in time_blocks(list(fit.trial_frames), rate)]  # fmt: skip


def drift_terms(dc: DigitClusters, within, rate_hz: float):
    """The digit's time blocks' spread against what their own bootstraps expect of it:
    ``(ss, expected, dof)`` pooled over the trials (``within``: :func:`block_bootstraps`),
    each (3,) but ``dof``; blocks with fewer than :data:`MIN_FRAMES` of the digit's frames are
    left out, and trials with fewer than two blocks. The drift variance is the positive part
    of ``(ss - expected) / dof`` (:func:`cluster_variances`)."""
    estimates, variances = [], []
    for parts in within:
        est, var = [], []
        for boot, inside in parts:
            if inside[dc.rows].sum() < MIN_FRAMES:
                continue
            est.append(dc.weighted_lengths(inside[None, dc.rows].astype(float))[0])
            kb = max(block_count(int(inside.sum()), rate_hz), 2.0)
            var.append(np.var(dc.weighted_lengths(boot[:, dc.rows]), axis=0) * kb / (kb - 1))
        estimates.append(est)
        variances.append(var)
    ss, expected, dof = block_spread(estimates, variances)
    return ss + np.zeros(3), expected + np.zeros(3), dof


__all__ = [
    "CLUSTERED_LINKS",
    "ClusterFit",
    "DigitClusters",
    "cluster_fit",
    "cluster_poses",
    "cluster_variances",
    "cmc_span_deg",
    "cmc_turns_twice",
    "digit_estimate",
    "has_clusters",
    "rotation_sd_deg",
    "rotation_span_deg",
    "with_cluster_lengths",
]
