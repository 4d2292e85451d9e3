"""From the command line alone, the oracle of a MyoHand trial is the documented one and wins.

``synth --simulator myohand`` writes the whole true hand (MyoHand's joint axes, fixed
rotations, its marker model) into ``truth.json``; ``fit`` then ``evaluate`` on the files must
give the oracle row at least as good as the fitted hand with both error definitions, and equal
to the in-memory oracle (``evaluation.oracle_hand``) of the same simulation.
"""

from __future__ import annotations

import json

import pytest

from handmodel.apps.cli import main
from handmodel.evaluation.accuracy import evaluate, oracle_hand
from handmodel.hand.parameters import HandParameters
from handmodel.trials.formats import load_trial

pytest.importorskip("mujoco")


def test_cli_oracle_wins_on_a_myohand_trial(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["synth", "--simulator", "myohand", "--out", str(out), "--subjects", "1",
                 "--duration-s", "3", "--seed", "7"]) == 0  # fmt: skip
    trial = out / "S01.trc"
    assert main(["fit", str(trial), "--out", str(out / "fit"), "--quiet", "--bootstrap", "0"]) == 0
    params = out / "fit" / "S01.params.json"
    js = tmp_path / "ev.json"
    assert main(["evaluate", str(trial), "--model", str(params), "--json", str(js)]) == 0
    capsys.readouterr()
    ev = json.loads(js.read_text())
    for definition in (None, "tip_left_out"):
        o = ev["oracle"] if definition is None else ev["oracle"][definition]
        m = ev["model"] if definition is None else ev["model"][definition]
        assert o["grand_mean_mm"] <= m["grand_mean_mm"], (definition, o, m)
        for d, e in o["digits"].items():  # and per digit, within the frame noise
            assert e["mean_mm"] <= m["digits"][d]["mean_mm"] + 0.1, (definition, d)
    # the same oracle as in memory: the simulation of the same seed, evaluated directly
    from handmodel.simulate import myohand
    from handmodel.simulate.synth import GraspSpec, SkinArtefacts

    spec = GraspSpec(duration_s=3.0)
    sim = myohand.simulate_study(1, 7, "right", spec, SkinArtefacts(noise_m=0.3e-3), False)[0][0]
    direct = evaluate(load_trial(trial), HandParameters.load(params), truth=oracle_hand(sim))
    assert ev["oracle"]["grand_mean_mm"] == pytest.approx(direct.oracle.grand_mean_mm, abs=0.01)
