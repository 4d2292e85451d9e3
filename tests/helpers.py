"""Small assertion helpers shared by the test modules."""

from __future__ import annotations

import numpy as np
import pytest

from handmodel.hand import anthropometry as anth
from handmodel.names import DIGIT_JOINTS, DIGITS, WRIST_JOINTS


def assert_one_line(exc: pytest.ExceptionInfo, *parts: str) -> str:
    """The exception's message is one line and contains every part."""
    text = str(exc.value)
    assert "\n" not in text
    for part in parts:
        assert part in text, f"{part!r} not in {text!r}"
    return text


def assert_digit_jacobians_match_differences(kin, rng: np.random.Generator) -> None:
    """Every digit's analytic marker Jacobian of ``kin`` (a MarkerKinematics) equals central
    differences of its marker positions at random postures, and the markers do move."""
    for d in DIGITS:
        n = len(DIGIT_JOINTS[d])
        q = rng.uniform(-0.1, 0.9, (6, n))
        _, J = kin.digit_positions_and_jacobian(d, q)
        h = 1e-6
        fd = np.stack(
            [(kin.digit_positions(d, q + h * e) - kin.digit_positions(d, q - h * e)) / (2 * h)
             for e in np.eye(n)], axis=-1,
        )  # fmt: skip
        np.testing.assert_allclose(J, fd, atol=1e-8, err_msg=d)
        assert np.abs(fd).max() > 0.03


def index_abduction_past_a_limit(truth, true_rad: np.ndarray, limit_rad: float):
    """A copy of ``truth`` whose index rest orientation is turned by ``delta`` about its
    abduction axis so that about half of the frames' true abductions ``true_rad``, shifted by
    ``delta``, pass ``limit_rad``; returns ``(params, measured abduction, delta)``."""
    values = np.unique(np.round(true_rad, 9))
    assert values.size > 10
    cut = 0.5 * (values[values.size // 2] + values[values.size // 2 + 1])
    delta = limit_rad - cut  # frames on the far side of ``cut`` end up past the limit
    s = truth.mirror_sign
    params = truth.with_digit("index", rest_rpy_rad=(0.0, 0.0, -s * delta))
    return params, true_rad + delta, delta


def wrist_postures(side: str, seed: int, n: int):
    """A Buchholz hand's model, ``n`` random wrist postures inside 80 % of the joint limits
    (q, (n, nq)), and the forearm markers' fixed positions in the forearm (URDF root) frame:
    the styloids either side, one proximal."""
    from handmodel.hand.model import HandModel
    from handmodel.hand.parameters import HandParameters

    params = HandParameters.from_buchholz(0.19, 0.085, side=side)
    model = HandModel.from_parameters(params)
    rng = np.random.default_rng(seed)
    q = np.zeros((n, model.nq))
    for name in WRIST_JOINTS:
        lo, hi = anth.JOINT_LIMITS_RAD[name]
        q[:, model.q_index(name)] = rng.uniform(0.8 * lo, 0.8 * hi, n)
    s = params.mirror_sign
    in_forearm = {
        "WRIST_RAD": np.array([-0.01, s * 0.025, 0.0]),
        "WRIST_ULN": np.array([-0.01, -s * 0.025, 0.0]),
        "FOREARM": np.array([-0.15, 0.0, 0.0]),
    }
    return model, q, s, in_forearm, rng


def marker_in_palm(sim, label: str) -> np.ndarray:
    """A marker of a simulated trial in its palm frame (T, 3)."""
    from handmodel.hand.landmarks import to_frame

    return to_frame(sim.trial.marker(label), sim.palm_rotation, sim.palm_origin_m)


def assert_evaluated_on_the_paper_markers(sim, params) -> None:
    """The evaluation of a simulated trial with extra markers (a protocol's, rigid on the
    fitted hand alone) equals that of its paper markers: every hand (fitted, baseline, oracle)
    is posed on the same 21."""
    from handmodel.evaluation.accuracy import evaluate

    paper = sim.trial.select(sim.trial.labels[:21])
    a = evaluate(sim.trial, params, truth=sim.oracle_hand())
    b = evaluate(paper, params, truth=sim.oracle_hand())
    for row in ("model", "baseline", "oracle"):
        assert a.to_dict()[row] == b.to_dict()[row]
