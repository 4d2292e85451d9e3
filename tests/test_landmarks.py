"""Joint centres from skin markers, against a planar finger written out in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from handmodel.landmarks import centres_from_markers


def planar_finger(flexion_rad: np.ndarray, lengths_m=(0.045, 0.026, 0.022)):
    """Centres (T, 4, 3) of a finger in the palm's x-z plane flexing toward -z, and the
    bisector normal and tangent (T, 3, 3) of its three joints, by hand: segment k points at
    the cumulative flexion phi_k, (cos phi, 0, -sin phi); its dorsal normal (sin phi, 0,
    cos phi); the palm side of the MCP is phi = 0; a joint's bisector sits at the mean angle
    of its two sides."""
    phi = np.cumsum(flexion_rad, axis=1)  # (T, 3)
    u = np.stack([np.cos(phi), np.zeros_like(phi), -np.sin(phi)], axis=-1)
    base = np.array([0.08, 0.0, 0.0])
    centres = np.concatenate(
        [
            np.broadcast_to(base, (len(phi), 1, 3)),
            base + np.cumsum(u * np.array(lengths_m)[:, None], axis=1),
        ],
        axis=1,
    )
    psi = (np.concatenate([np.zeros((len(phi), 1)), phi[:, :-1]], axis=1) + phi) / 2
    n = np.stack([np.sin(psi), np.zeros_like(psi), np.cos(psi)], axis=-1)
    t = np.stack([np.cos(psi), np.zeros_like(psi), -np.sin(psi)], axis=-1)
    return centres, n, t


@pytest.mark.parametrize("along_mm", [(0.0, 0.0, 0.0), (-1.2, 0.8, 1.5)])
def test_markers_off_the_bisector_are_inverted_exactly(along_mm):
    """A marker placed ``s`` along the digit from its bisector through the centre: with
    ``along_m`` the centres are recovered to a micrometre; without it they are off by s."""
    rng = np.random.default_rng(1)
    flexion = rng.uniform(0.05, 1.2, (40, 3))
    centres, n, t = planar_finger(flexion)
    depths = np.array([0.011, 0.009, 0.0075])
    along = np.array(along_mm) * 1e-3
    markers = centres.copy()
    markers[:, :3] += depths[:, None] * n + along[:, None] * t
    z = np.broadcast_to([0.0, 0.0, 1.0], (40, 3))
    got = centres_from_markers("index", markers, depths, z, iterations=30, along_m=along)
    np.testing.assert_allclose(got, centres, atol=1e-6)
    if np.any(along):
        naive = centres_from_markers("index", markers, depths, z, iterations=30)
        assert np.abs(naive - centres).max() > 0.8 * np.abs(along).max()
