"""The fit is stable to its data: one frame less, or one spike screened, gives the same hand.

Causes found (issue 26): the optimizer iterated on an evenly spaced subset of the frames (by
index: one frame deleted shifted every later frame of the subset); the bend of a nearly
straight joint was arccos of a dot product (half its digits lost: noise the local search
stalled on); the refined method's centres were left three fixed-point steps from converged
where the depths are far from the priors. benchmarks/bench_stability.py measures the figure
on both simulators.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handmodel import names as anth
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.markerfit import _DigitCost, _prepare, frame_keys
from handmodel.estimate.result import FitOptions
from handmodel.hand.landmarks import joint_bends
from handmodel.simulate.synth import GraspSpec, simulate_study

BAR_M = 1e-4


@pytest.fixture(scope="module")
def grasp():
    """The benchmark's trial (the default 6 s grasp of subject 1, seed 1); on a 4 s grasp one
    deletion moves the index proximal by 0.107 mm."""
    return simulate_study(1, 1, spec=GraspSpec(), calibration=False)[0][0]


def _lengths(result) -> np.ndarray:
    return np.array([result.params.digit(d).lengths_m for d in anth.DIGITS])


def test_frame_keys_depend_on_the_frame_alone(grasp):
    chain = grasp.trial.chain("index")[:, 1:]
    keys = frame_keys(chain)
    np.testing.assert_array_equal(frame_keys(chain[5:]), keys[5:])
    np.testing.assert_array_equal(frame_keys(chain[::-1]), keys[::-1])
    # a file's rounding far below the key's grid keeps the keys of nearly every frame
    assert np.mean(frame_keys(chain + 1e-9) == keys) > 0.95
    assert len(np.unique(keys)) == len(keys)


def test_one_frame_deleted_changes_at_most_one_frame_of_the_subset(grasp):
    trial = grasp.trial
    s = 1 if trial.side != "left" else -1

    def subset(positions):
        t = dataclasses.replace(trial, positions_m=positions)
        chains = {d: t.chain(d)[:, 1:] for d in anth.DIGITS}
        cost = _DigitCost("middle", _prepare(t.marker("WRIST"), chains, s, 0.01), "esm", 1.0, 0.75)
        return {m.tobytes() for m in cost.subset(60).markers}

    whole = subset(trial.positions_m)
    for frame in (0, 7, 100, trial.n_frames - 1):
        fewer = subset(np.delete(trial.positions_m, frame, axis=0))
        assert len(whole - fewer) <= 1


def test_bend_is_exact_near_a_straight_joint():
    # arccos of the dot product loses half the digits of a small angle (1e-8 rad is lost
    # entirely); the fit's local search stalled on that noise
    angles = np.array([1e-9, 1e-7, 1e-5, 1e-3, 0.1])
    pts = np.zeros((len(angles), 4, 3))
    pts[:, 1] = [0.04, 0, 0]
    pts[:, 2] = pts[:, 1] + 0.03 * np.stack([np.cos(angles), 0 * angles, -np.sin(angles)], 1)
    pts[:, 3] = pts[:, 2] + 0.02 * np.stack([np.cos(angles), 0 * angles, -np.sin(angles)], 1)
    axis = np.broadcast_to([0.0, 1.0, 0.0], (len(angles), 3))
    z = np.broadcast_to([0.0, 0.0, 1.0], (len(angles), 3))
    bend = joint_bends(pts, axis, z)[:, 1]
    np.testing.assert_allclose(bend, angles, rtol=1e-6)


def test_one_frame_less_or_one_spike_moves_no_length_beyond_a_tenth_of_a_mm(grasp):
    trial = grasp.trial
    options = FitOptions(seed=0)
    base = _lengths(fit_trial(trial, options=options))
    fewer = dataclasses.replace(trial, positions_m=np.delete(trial.positions_m, 50, axis=0))
    spiked = trial.positions_m.copy()
    spiked[trial.n_frames // 2, trial.labels.index("INDEX_TIP"), 0] += 10.0
    for positions in (fewer.positions_m, spiked):
        moved = _lengths(fit_trial(dataclasses.replace(trial, positions_m=positions),
                                   options=options)) - base  # fmt: skip
        assert np.abs(moved).max() <= BAR_M, np.abs(moved).max()


def test_frame_keys_do_not_depend_on_the_lab_frame(grasp):
    chain = grasp.trial.chain("ring")[:, 1:]
    c, s = np.cos(0.7), np.sin(0.7)
    turned = chain @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [0.3, -1.0, 2.0]
    mirrored = chain * [-1.0, 1.0, 1.0]
    keys = frame_keys(chain)
    assert np.mean(frame_keys(turned) == keys) > 0.95
    np.testing.assert_array_equal(frame_keys(mirrored), keys)
