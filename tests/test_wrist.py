"""Wrist angles from forearm markers agree with the URDF's wrist joints."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import wrist_postures

from handmodel.motion.posture import wrist_angles
from handmodel.names import FOREARM_MARKERS, REQUIRED_MARKERS, WRIST_JOINTS
from handmodel.trials.markers import MarkerTrial


@pytest.mark.parametrize("side", ["right", "left"])
def test_wrist_angles_from_forearm_markers_invert_the_urdf(side):
    n = 20
    model, q, s, forearm_pts, rng = wrist_postures(side, seed=1, n=n)
    palm_rot = np.stack([model.frame_in_palm(qi, "forearm")[:3, :3].T for qi in q])
    labels = tuple(REQUIRED_MARKERS) + FOREARM_MARKERS
    positions = np.zeros((n, len(labels), 3))
    for name in FOREARM_MARKERS:
        positions[:, labels.index(name)] = forearm_pts[name]
    positions[:, : len(REQUIRED_MARKERS)] = rng.normal(0, 0.05, (n, 21, 3))
    trial = MarkerTrial(positions, labels, 60.0, side)
    angles = wrist_angles(trial, palm_rot, s)
    for name in WRIST_JOINTS:
        np.testing.assert_allclose(angles[name], q[:, model.q_index(name)], atol=1e-9)


def test_no_forearm_markers_means_zero_wrist_angles():
    labels = tuple(REQUIRED_MARKERS)
    trial = MarkerTrial(np.zeros((3, len(labels), 3)), labels, 60.0, "right")
    angles = wrist_angles(trial, np.broadcast_to(np.eye(3), (3, 3, 3)), 1)
    assert all(np.all(a == 0) for a in angles.values())
