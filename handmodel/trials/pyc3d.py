"""The C3D file as py-c3d reads it: the second reader of :mod:`handmodel.trials.c3d`.

py-c3d decodes the MIPS (SGI) processor format, files whose header and parameters give
ezc3d the wrong counts, and some that ezc3d cannot open. It runs where ezc3d runs: in the
forked child of the isolated reader process, never in the caller's process.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np


def pyc3d_payload(path: str) -> dict[str, Any]:
    """The file as py-c3d reads it, in the shape of ezc3d's payload (runs in the child).

    py-c3d's own metadata checks (assertions) refuse what it cannot make consistent; they
    become a ValueError with py-c3d's message.
    """
    import c3d as pyc3d  # py-c3d (the "c3d" distribution)

    with warnings.catch_warnings(record=True) as caught, open(path, "rb") as handle:
        warnings.simplefilter("always")
        try:
            reader = pyc3d.Reader(handle)
        except AssertionError as exc:
            raise ValueError(str(exc) or "inconsistent metadata") from None
        frames = [points[:, :4].astype(np.float64) for _, points, _ in reader.read_frames()]
        notes = [str(w.message) for w in caught]
        parameters: dict[str, dict[str, Any]] = {}
        for group_name, group in reader.group_items():
            entries = {}
            for name, param in group.param_items():
                try:
                    kind = param.bytes_per_element
                    if kind == -1:  # characters
                        value = [str(v) for v in np.ravel(param.string_array)]
                    elif not param.dimensions:  # a scalar
                        value = [
                            {4: param.float_value, 2: param.int16_value}.get(kind, param.int8_value)
                        ]
                    elif kind == 4:
                        value = np.ravel(param.float_array).tolist()
                    elif kind == 2:
                        value = np.ravel(param.int16_array).tolist()
                    else:
                        value = np.ravel(param.int8_array).tolist()
                except Exception:  # a parameter py-c3d cannot decode: not one we need
                    continue
                entries[name] = value
            parameters[str(group_name)] = entries
        for group in ("POINT", "ANALOG"):
            name = "USED"
            param = reader.get(f"{group}:{name}")
            value = None if param is None else param.uint16_value
            if value is not None:  # unsigned, as the standard reads counts
                parameters.setdefault(group, {})[name] = [int(value)]
        declared = int(reader.frame_count)
        head = reader.header
    data = np.array(frames) if frames else np.zeros((0, int(reader.point_used), 4))
    points = np.transpose(data[..., :3], (2, 1, 0))  # 3 x points x frames
    residuals = np.transpose(data[..., 3], (1, 0))[None]
    return {
        "points": np.ascontiguousarray(points),
        "residuals": np.ascontiguousarray(residuals),
        "analog_shape": (),
        "parameters": parameters,
        "header": {
            "points": {"size": int(head.point_count), "frame_rate": float(head.frame_rate)},
            "analogs": {},
        },
        "declared_frames": declared,
        "notes": notes,
    }
