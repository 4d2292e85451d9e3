"""A fit with intervals screens its trial for outliers once: one line per marker, and the
intervals' point fit sees the same frames as a fit without intervals (screening the cleaned
trial again found more 'outliers' next to the dropped ones, e.g. caliscope's frame 114)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handmodel.estimate.fit import fit_trial
from handmodel.estimate.result import FitOptions
from handmodel.trials.formats import load_trial

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
if not REAL.exists():
    REAL = Path("/work/shared/data/real")
CALISCOPE = REAL / "caliscope_holistic" / "xyz_SIMPLE_HOLISTIC.csv"


@pytest.mark.skipif(not CALISCOPE.exists(), reason=f"{CALISCOPE} is not present")
def test_outliers_are_screened_and_reported_once():
    trial = load_trial(CALISCOPE, markerset="mediapipe", side="right").slice_frames(0, 200)
    plain = fit_trial(trial, subject="k", options=FitOptions(bootstrap=0))
    boot = fit_trial(trial, subject="k", options=FitOptions(bootstrap=10))
    lines = [w for w in boot.warnings if "outlier frame(s) dropped" in w]
    labels = [w.split("marker ")[1].split(":")[0] for w in lines]
    assert "WRIST" in labels and len(labels) == len(set(labels)), lines
    assert lines == [w for w in plain.warnings if "outlier frame(s) dropped" in w]
    for d in ("index", "thumb"):  # the same point fit, now with intervals around it
        np.testing.assert_allclose(
            boot.params.digit(d).lengths_m, plain.params.digit(d).lengths_m, atol=1e-9
        )
