"""An IK result as a file: OpenSim's .mot (drives the exported .osim), CSV or npz.

CSV/npz columns: time, the joint angles (rad), the palm pose (origin in m, rotation as a unit
quaternion w x y z), the convergence flag and the per-marker residuals (m). The .mot: time,
the joint angles and the palm's free-joint coordinates (degrees, metres).
"""

from __future__ import annotations

import numpy as np

from ..errors import HandModelError
from ..hand.kinematics import palm_coordinates
from ..names import PALM_COORDINATES
from ..output import check_writable, write_atomic

OUTPUT_FORMATS = (".mot", ".csv", ".npz")


def ik_table(posture, rate_hz: float) -> tuple[list[str], np.ndarray]:
    """Columns and rows (T x columns) of an IK result: time, joint angles (rad), palm pose
    (origin in m, rotation as a unit quaternion w x y z), convergence flag, residuals (m)."""
    T = posture.q.shape[0]
    t = np.arange(T) / rate_hz
    quat = _quaternions(posture.palm_rotation)
    cols = ["time_s", *(f"{n}_rad" for n in posture.joint_names)]
    cols += ["palm_x_m", "palm_y_m", "palm_z_m", "palm_qw", "palm_qx", "palm_qy", "palm_qz"]
    cols += ["converged", *(f"residual_{lab}_m" for lab in posture.model_labels)]
    rows = np.column_stack(
        [t, posture.q, posture.palm_origin_m, quat, posture.converged.astype(float),
         posture.residuals_m]
    )  # fmt: skip
    return cols, rows


def _quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation matrices (T, 3, 3)."""
    w = np.sqrt(np.maximum(0.0, 1 + R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2])) / 2
    x = np.sqrt(np.maximum(0.0, 1 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2])) / 2
    y = np.sqrt(np.maximum(0.0, 1 - R[:, 0, 0] + R[:, 1, 1] - R[:, 2, 2])) / 2
    z = np.sqrt(np.maximum(0.0, 1 - R[:, 0, 0] - R[:, 1, 1] + R[:, 2, 2])) / 2
    x = np.copysign(x, R[:, 2, 1] - R[:, 1, 2])
    y = np.copysign(y, R[:, 0, 2] - R[:, 2, 0])
    z = np.copysign(z, R[:, 1, 0] - R[:, 0, 1])
    return np.stack([w, x, y, z], axis=1)


def mot_text(posture, rate_hz: float, name: str = "handmodel_ik") -> str:
    """OpenSim motion (.mot) text, the header OpenSim's ``Storage`` writes (the motion's
    name, ``version=1``, ``nRows``, ``nColumns``, ``inDegrees=yes``, ``endheader``), then a
    ``time`` column, one column per joint in degrees and the palm pose in the lab as the
    exported .osim's free joint (:data:`handmodel.names.PALM_COORDINATES`: three angles in
    degrees, the origin in metres), tab-separated: it drives that model in the lab frame."""
    T = posture.q.shape[0]
    t = np.arange(T) / rate_hz
    palm = palm_coordinates(posture.palm_rotation, posture.palm_origin_m)
    values = np.column_stack([np.degrees(posture.q), np.degrees(palm[:, :3]), palm[:, 3:]])
    header = [
        name,
        "version=1",
        f"nRows={T}",
        f"nColumns={values.shape[1] + 1}",
        "inDegrees=yes",
        "endheader",
        "\t".join(["time", *posture.joint_names, *PALM_COORDINATES]),
    ]
    body = ["\t".join([f"{t[i]:.6f}", *(f"{v:.8f}" for v in values[i])]) for i in range(T)]
    return "\n".join(header + body) + "\n"


def write_ik(posture, rate_hz: float, path, force: bool = False):
    """Write an IK result as OpenSim ``.mot`` (degrees), ``.csv`` or ``.npz`` (SI units).

    Raises:
        HandModelError: an unknown suffix.
        OutputExistsError: ``path`` exists and ``force`` is false.
    """
    import io
    from pathlib import Path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_FORMATS:
        raise HandModelError(
            f"{path}: unknown IK output format '{path.suffix}'; use one of "
            f"{', '.join(OUTPUT_FORMATS)}"
        )
    check_writable(path, force)
    if suffix == ".mot":
        return write_atomic(path, mot_text(posture, rate_hz, path.stem), force=force)
    if suffix == ".csv":
        cols, rows = ik_table(posture, rate_hz)
        lines = [",".join(cols)] + [",".join(f"{v:.10g}" for v in row) for row in rows]
        return write_atomic(path, "\n".join(lines) + "\n", force=force)
    buf = io.BytesIO()
    np.savez(
        buf,
        time_s=np.arange(posture.q.shape[0]) / rate_hz,
        joint_names=np.array(posture.joint_names),
        q_rad=posture.q,
        palm_rotation=posture.palm_rotation,
        palm_origin_m=posture.palm_origin_m,
        marker_labels=np.array(posture.model_labels),
        residuals_m=posture.residuals_m,
        converged=posture.converged,
    )
    return write_atomic(path, buf.getvalue(), force=force)
