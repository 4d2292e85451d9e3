"""Marker placements measured at the session: where along the digit each joint marker sits.

With the paper's marker set the motion cannot tell where along the digit a joint marker was
stuck (docs/method.md, "Intervals"): that offset moves the joint centre, and length from one
phalanx to the next, one to one. A lab can measure it when it places the markers: the
distance from the joint's flexion axis (palpated, or the dorsal crease over it, finger
extended) to the marker's centre along the digit, distal positive, with the SD of that
measurement. A placements file (TOML, SI units) states it per marker::

    # handmodel placements: offset of each joint marker along the digit (m, distal +)
    [markers.INDEX_MCP]
    offset_m = -0.0010
    sd_m = 0.0005

The fit then puts each such marker at its offset (``FitOptions.placements``), the intervals
use its SD instead of the default placement prior (:mod:`handmodel.estimate.uncertainty`), and the
fitted hand's marker model (and so the IK) carries the offsets.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import tomllib

from ..errors import PlacementError
from ..names import DIGITS, digit_markers
from .landmarks import flexion_axis, joint_bends, joint_tangents, thumb_axis_reference
from .markermodel import MarkerModel, MarkerPlacement, derived_marker_model

JOINT_MARKERS = tuple(m for d in DIGITS for m in digit_markers(d)[:3])
"""The 15 joint markers a placement can be given for."""
MAX_OFFSET_M = 0.01


def check_placements(rows, source: str = "placements") -> tuple[tuple[str, float, float], ...]:
    """Validated ``(label, offset_m, sd_m)`` rows (labels upper-cased, sorted)."""
    out = {}
    for row in rows:
        try:
            label, offset, sd = row
            label, offset, sd = str(label).strip().upper(), float(offset), float(sd)
        except (TypeError, ValueError):
            raise PlacementError(f"{source}: expected (marker, offset_m, sd_m), got {row!r}"
                                 ) from None  # fmt: skip
        if label not in JOINT_MARKERS:
            raise PlacementError(f"{source}: {label!r} is not a joint marker (one of "
                                 f"{', '.join(JOINT_MARKERS)})")  # fmt: skip
        if not (math.isfinite(offset) and abs(offset) <= MAX_OFFSET_M):
            raise PlacementError(f"{source}: marker {label}: offset_m {offset} is not within "
                                 f"+-{MAX_OFFSET_M} m (metres?)")  # fmt: skip
        if not (math.isfinite(sd) and 0 < sd <= MAX_OFFSET_M):
            raise PlacementError(f"{source}: marker {label}: sd_m {sd} must lie in (0, "
                                 f"{MAX_OFFSET_M}] m")  # fmt: skip
        if label in out:
            raise PlacementError(f"{source}: marker {label} is given twice")
        out[label] = (label, offset, sd)
    return tuple(out[k] for k in sorted(out))


def load_placements(path: str | Path) -> tuple[tuple[str, float, float], ...]:
    """The rows of a placements file (see the module doc)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PlacementError(f"{p}: cannot read the placements file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise PlacementError(f"{p}: not valid TOML ({exc})") from None
    markers = data.get("markers")
    if not isinstance(markers, dict) or not markers:
        raise PlacementError(f"{p}: no [markers.LABEL] tables with offset_m and sd_m")
    rows = []
    for label, entry in markers.items():
        if not isinstance(entry, dict) or {"offset_m", "sd_m"} - set(entry):
            raise PlacementError(f"{p}: marker {label}: needs offset_m and sd_m")
        rows.append((label, entry["offset_m"], entry["sd_m"]))
    return check_placements(rows, str(p))


def placements_toml(rows) -> str:
    """A placements file's text for validated rows."""
    lines = ["# handmodel placements: offset of each joint marker along the digit (m, distal +)"]
    for label, offset, sd in check_placements(rows):
        lines += ["", f"[markers.{label}]", f"offset_m = {offset:.6f}", f"sd_m = {sd:.6f}"]
    return "\n".join(lines) + "\n"


def digit_offsets(rows, digit: str):
    """The three joint markers' offsets (m) of a digit (0 where not given)."""
    by = {label: offset for label, offset, _ in rows}
    return tuple(by.get(m, 0.0) for m in digit_markers(digit)[:3])


def with_marker_offsets(params, rows):
    """The hand with an explicit marker model whose joint markers sit at their offsets along
    the digit (the derived model otherwise; the IK then places them there)."""
    if not rows:
        return params
    by = {label: offset for label, offset, _ in rows}
    base = params.markers or derived_marker_model(params)
    out = []
    for m in base.placements:
        if m.kind == "skin" and m.label in by:
            x, y, z = m.offset_m
            m = MarkerPlacement(
                m.label, m.kind, m.link, (x + by[m.label], y, z), m.blend,
                m.depth_m_per_rad, m.excursion_m_per_rad, m.bend_ref_rad,
            )  # fmt: skip
        out.append(m)
    return params.replace(markers=MarkerModel(tuple(out), base.back_normal))


def simulated_placements(
    sim, sd_m, seed: int, nail_height_ratio: float
) -> tuple[tuple[str, float, float], ...]:
    """The placements file a lab would write for a simulated trial: each joint marker's true
    offset along the digit (:func:`true_offsets`) plus a measurement error of SD ``sd_m``
    (one SD for all, or a dict marker -> SD naming the markers measured), stated with it."""
    rng = np.random.default_rng(seed)
    sds = sd_m if isinstance(sd_m, dict) else dict.fromkeys(JOINT_MARKERS, sd_m)
    rows = [
        (label, offset + rng.normal(0.0, sds[label]), sds[label])
        for label, offset in true_offsets(sim, nail_height_ratio).items()
        if label in sds
    ]
    return check_placements(rows, "simulated placements")


def true_offsets(sim, nail_height_ratio: float) -> dict[str, float]:
    """Each joint marker's true offset along the digit (m) on a simulated trial, as a lab
    measures it: along the line of the extended digit's bones, from the point over the
    joint's centre. That is the fit's half-angle frame built from the true centres at the
    trial's most extended postures (where markers are placed), with the distal segment's
    line under the nail marker at ``nail_height_ratio`` x the DIP (IP) marker's true depth
    (the fit's stated nail prior: the simulators' own conventions for the distal axis
    differ, MyoHand's runs through the nail marker, and a lab measures along the bone).
    Works for both simulators' trials (their true centres)."""
    d_lab = sim.trial.positions_m - sim.palm_origin_m[:, None]
    pts = np.einsum("tji,tmj->tmi", sim.palm_rotation, d_lab)  # markers in the true palm frame
    labels = [lab.upper() for lab in sim.trial.labels]
    s = 1 if (sim.trial.side or "right") == "right" else -1
    n = pts.shape[0]
    z = np.broadcast_to([0.0, 0.0, 1.0], (n, 3))
    ref = np.broadcast_to(thumb_axis_reference(s), (n, 3))
    out = {}
    for k, d in enumerate(DIGITS):
        c = sim.centres_in_palm_m[:, k]
        m = np.stack([pts[:, labels.index(lab)] for lab in digit_markers(d)], axis=1)
        ok = np.isfinite(c).all(axis=(1, 2)) & np.isfinite(m).all(axis=(1, 2))
        c, m = c[ok], m[ok]
        a = flexion_axis(d, c, z[ok], ref[ok])
        depth = np.linalg.norm(m[:, 2] - c[:, 2], axis=-1)  # the DIP (IP) marker's depth
        h = nail_height_ratio * np.median(depth)
        t = joint_tangents(c, a, z[ok], h)
        bend = joint_bends(c, a, z[ok], h).sum(axis=1)
        rest = bend <= np.percentile(bend, 5)
        along = np.einsum("tji,tji->tj", m[rest, :3] - c[rest, :3], t[rest]).mean(axis=0)
        for j, label in enumerate(digit_markers(d)[:3]):
            out[label] = float(along[j])
    return out
