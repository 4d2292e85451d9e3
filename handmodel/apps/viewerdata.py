"""ViewerData: everything the viewer shows of one trial, checked at the boundary.

The joint angles carry their joint names, and every drawn hand takes them in its own order by
name (:meth:`ViewerData.q_for`): a q whose order is not stated is refused. A long trial is cut
to the frame budget here (:meth:`ViewerData.decimated`); :mod:`handmodel.apps.viewer` draws it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import HandModelError
from ..names import JOINT_NAMES

if TYPE_CHECKING:
    from ..hand.model import HandModel

FRAME_BUDGET = 1000
"""Most frames a page (or the live viewer) animates: a longer trial is drawn every k-th frame
(about 8 kB of page per frame: a 6,000-frame recording would make a 48 MB page)."""
TABLE_ROWS = ("model", "baseline", "oracle")
"""The rows of the error table, in order."""


def _array(name: str, value: Any, shape: tuple[int | None, ...], allow_nan: bool) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise HandModelError(f"viewer data: {name} is not a numeric array") from None
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise HandModelError(f"viewer data: {name} has shape {a.shape}, expected {want}")
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if bad.any():
        raise HandModelError(
            f"viewer data: {name} has {int(bad.sum())} "
            f"{'infinite' if allow_nan else 'non-finite'} value(s)"
        )
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ViewerData:
    """Everything the viewer shows of one trial, in the palm frame (metres).

    The joint order of ``q`` is the data's own, named by ``joint_names`` (an IK posture's,
    the documentation's, Pinocchio's: any); the viewer maps it onto each drawn hand's order by
    name (:meth:`q_for`), so a q whose order is not stated cannot be drawn.

    Attributes:
        q: (T, 25) joint angles (radians), columns named by ``joint_names``.
        joint_names: the 25 joint names (``names.JOINT_NAMES`` in any order), the
            columns of ``q`` and ``baseline_q``.
        markers_m: (T, M, 3) measured skin markers; NaN marks a gap.
        marker_labels: the M marker labels.
        measured_tips_m: (T, 5, 3) measured fingertip markers (thumb .. little); NaN = gap.
        predicted_tips_m: (T, 5, 3) model-predicted fingertips.
        rate_hz: frame rate of the trial.
        title: page title, e.g. ``"S01 - S01.trc"``.
        error_table: ``{"model": {"digits": {digit: {"mean_mm", "sd_mm", "n"}},
            "grand_mean_mm": x}, "baseline": ... | None, "oracle": ... | None}``.
        baseline_q: optional (T, 25) posture of the baseline (ghost) hand.
        ball_centres_m: optional (T, 3) centre of the grasped ball (a simulated grasp), palm
            frame; NaN where unknown. ``ball_radius_m`` its radius.
        frame_step: recorded frames per drawn frame (>1 after :meth:`decimated`); frame i is
            at ``i * frame_step / rate_hz`` seconds of the recording.
        n_recorded_frames: frames of the recording (``n_frames * frame_step`` or fewer).
        table_note: a sentence under the error table (e.g. why its cells are empty).
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    markers_m: np.ndarray
    marker_labels: tuple[str, ...]
    measured_tips_m: np.ndarray
    predicted_tips_m: np.ndarray
    rate_hz: float
    title: str
    error_table: dict
    baseline_q: np.ndarray | None = None
    ball_centres_m: np.ndarray | None = None
    ball_radius_m: float | None = None
    frame_step: int = 1
    n_recorded_frames: int | None = None
    table_note: str = ""

    def __post_init__(self) -> None:
        q = _array("q", self.q, (None, 25), allow_nan=False)
        n = q.shape[0]
        if n < 1:
            raise HandModelError("viewer data: the trial has no frames")
        set_ = object.__setattr__
        set_(self, "q", q)
        names = self.joint_names
        if isinstance(names, str) or not isinstance(names, (tuple, list)):
            raise HandModelError(
                "viewer data: joint_names must name the 25 columns of q (a tuple of names)"
            )
        names = tuple(str(n) for n in names)
        if len(names) != 25 or sorted(names) != sorted(JOINT_NAMES):
            unknown = sorted(set(names) - set(JOINT_NAMES))
            missing = sorted(set(JOINT_NAMES) - set(names))
            raise HandModelError(
                f"viewer data: joint_names is not an order of the 25 hand joints "
                f"(unknown: {', '.join(unknown) or 'none'}; "
                f"missing: {', '.join(missing) or 'none'})"
            )
        set_(self, "joint_names", names)
        set_(self, "markers_m", _array("markers_m", self.markers_m, (n, None, 3), True))
        labels = tuple(str(s) for s in self.marker_labels)
        if len(labels) != self.markers_m.shape[1]:
            raise HandModelError(
                f"viewer data: {len(labels)} marker labels for {self.markers_m.shape[1]} markers"
            )
        if len(set(labels)) != len(labels):
            raise HandModelError("viewer data: marker labels are not unique")
        set_(self, "marker_labels", labels)
        set_(
            self,
            "measured_tips_m",
            _array("measured_tips_m", self.measured_tips_m, (n, 5, 3), True),
        )
        set_(
            self,
            "predicted_tips_m",
            _array("predicted_tips_m", self.predicted_tips_m, (n, 5, 3), False),
        )
        try:
            rate = float(self.rate_hz)
        except (TypeError, ValueError):
            rate = math.nan
        if not (math.isfinite(rate) and rate > 0):
            raise HandModelError(
                f"viewer data: rate_hz must be a positive number, got {self.rate_hz!r}"
            )
        set_(self, "rate_hz", rate)
        set_(self, "title", str(self.title))
        if not isinstance(self.error_table, Mapping) or not isinstance(
            self.error_table.get("model"), Mapping
        ):
            raise HandModelError("viewer data: error_table needs a 'model' entry")
        for key in TABLE_ROWS:
            entry = self.error_table.get(key)
            if entry is not None and not (
                isinstance(entry, Mapping) and isinstance(entry.get("digits", {}), Mapping)
            ):
                raise HandModelError(f"viewer data: error_table[{key!r}] has no 'digits' mapping")
        if self.baseline_q is not None:
            set_(self, "baseline_q", _array("baseline_q", self.baseline_q, (n, 25), False))
        if self.ball_centres_m is not None:
            set_(
                self, "ball_centres_m", _array("ball_centres_m", self.ball_centres_m, (n, 3), True)
            )
            r = float(self.ball_radius_m) if self.ball_radius_m is not None else math.nan
            if not (math.isfinite(r) and r > 0):
                raise HandModelError("viewer data: a ball needs a positive ball_radius_m")
            set_(self, "ball_radius_m", r)
        step = self.frame_step
        if not isinstance(step, (int, np.integer)) or step < 1:
            raise HandModelError(
                f"viewer data: frame_step must be a positive integer, got {step!r}"
            )
        set_(self, "frame_step", int(step))
        rec = n * int(step) if self.n_recorded_frames is None else int(self.n_recorded_frames)
        if not ((n - 1) * int(step) < rec <= n * int(step)):
            raise HandModelError(f"viewer data: {rec} recorded frames cannot give {n} drawn frames")
        set_(self, "n_recorded_frames", rec)

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return self.q.shape[0]

    @property
    def frame_times_s(self) -> np.ndarray:
        """(T,) time of each drawn frame in the recording (seconds)."""
        return np.arange(self.n_frames) * self.frame_step / self.rate_hz

    def decimated(self, max_frames: int | None = FRAME_BUDGET) -> ViewerData:
        """Every k-th frame, with k the smallest step that keeps at most ``max_frames``
        (itself when it has no more; None: no budget)."""
        if max_frames is None or self.n_frames <= max_frames:
            return self
        if max_frames < 1:
            raise HandModelError(f"viewer: the frame budget must be positive, got {max_frames}")
        step = -(-self.n_frames // int(max_frames))
        keep = slice(None, None, step)

        def cut(a):
            return None if a is None else a[keep]

        return dataclasses.replace(
            self, q=self.q[keep], markers_m=self.markers_m[keep],
            measured_tips_m=self.measured_tips_m[keep],
            predicted_tips_m=self.predicted_tips_m[keep], baseline_q=cut(self.baseline_q),
            ball_centres_m=cut(self.ball_centres_m), frame_step=self.frame_step * step,
            n_recorded_frames=self.n_recorded_frames,
        )  # fmt: skip

    def _in_order(self, q: np.ndarray, joint_names: tuple[str, ...]) -> np.ndarray:
        if tuple(joint_names) == self.joint_names:
            return q
        column = {n: i for i, n in enumerate(self.joint_names)}
        try:
            return q[:, [column[n] for n in joint_names]]
        except KeyError as exc:
            raise HandModelError(
                f"viewer data: the hand has a joint {exc} that q does not name"
            ) from None

    def q_for(self, model: HandModel) -> np.ndarray:
        """(T, 25) ``q`` in ``model``'s joint order (Pinocchio's), mapped by joint name."""
        return self._in_order(self.q, model.joint_names)

    def baseline_q_for(self, model: HandModel) -> np.ndarray:
        """(T, 25) the ghost's posture (``baseline_q``, else ``q``) in ``model``'s order."""
        q = self.q if self.baseline_q is None else self.baseline_q
        return self._in_order(q, model.joint_names)
