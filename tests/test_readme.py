"""The README's code snippets run against a demo output, as a new user would run them."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

# The demo (a session fixture, 40 s) runs once: both of its files on one worker.
pytestmark = pytest.mark.xdist_group("demo")

README = Path(__file__).resolve().parents[1] / "README.md"


def snippets() -> dict[str, str]:
    """The README's ```python blocks whose first line is ``# README: NAME``."""
    text = README.read_text(encoding="utf-8")
    out = {}
    for block in re.findall(r"```python\n(.*?)```", text, re.S):
        m = re.match(r"# README: (\w+)\n", block)
        if m:
            out[m.group(1)] = block
    return out


def test_the_readme_has_the_loading_snippets():
    assert {"pinocchio", "yourdfpy", "mujoco", "pybullet", "ros", "api", "opensim"} <= set(
        snippets()
    )


@pytest.mark.parametrize(
    "name", ["pinocchio", "yourdfpy", "mujoco", "pybullet", "ros", "api", "opensim"]
)
def test_readme_snippet_runs(name, demo_dir, tmp_path):
    code = snippets()[name]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "demo").symlink_to(demo_dir, target_is_directory=True)
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    if name == "api":
        _check_api_output(proc.stdout)
    elif name == "ros":
        assert "27 bone meshes from package:// URIs" in proc.stdout
    elif name == "opensim":
        assert "OpenSim IK frames: 16 columns: " in proc.stdout  # 0 to 0.25 s at 60 Hz
        assert "bone meshes: 27" in proc.stdout
        assert not (tmp_path / "opensim.log").exists()
    else:
        assert "index tip" in proc.stdout
    if name in ("pinocchio", "yourdfpy"):
        assert proc.stdout.startswith("27 bone meshes"), proc.stdout


PHALANGES = {
    "thumb": ("metacarpal", "proximal", "distal"),
    **{f: ("proximal", "middle", "distal") for f in ("index", "middle", "ring", "little")},
}


def _check_api_output(stdout: str) -> None:
    """What the API snippet prints is right: its fitted phalanges against the simulated truth
    (the snippet's subject, rebuilt here), its evaluation table with the fitted hand beating
    the SANTOS baseline and the oracle (the true hand) the best of the three."""
    import handmodel as hm

    truth = hm.synth.simulate_study(n_subjects=1, seed=0)[0][0].truth
    fitted = {}
    for line in stdout.splitlines():
        m = re.match(r"^(thumb|index|middle|ring|little)\s+(\S+)\s+(\d+\.\d+)\s", line)
        if m and m.group(2) in PHALANGES[m.group(1)]:
            fitted[(m.group(1), PHALANGES[m.group(1)].index(m.group(2)))] = float(m.group(3))
    assert len(fitted) == 15, stdout
    for (d, k), mm in fitted.items():  # grasp + calibration: the 0.4 mm RMS bar, 1 mm each
        assert mm == pytest.approx(truth.digit(d).lengths_m[k] * 1000, abs=1.0), (d, k)
    grand = {}
    for line in stdout.splitlines():
        m = re.match(r"^(model|baseline|oracle)\s+((?:\d+\.\d+ \(\d+\.\d+\)\s+){5})(\d+\.\d+)$",
                     line.strip())  # fmt: skip
        if m:
            grand[m.group(1)] = float(m.group(3))
    assert set(grand) == {"model", "baseline", "oracle"}, stdout
    assert grand["oracle"] <= grand["model"] < grand["baseline"], grand


def test_snippets_agree_on_the_fingertip(demo_dir, tmp_path):
    """Pinocchio, yourdfpy, MuJoCo and PyBullet snippets print the same index tip."""
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "demo").symlink_to(demo_dir, target_is_directory=True)
    tips = {}
    for name in ("pinocchio", "yourdfpy", "mujoco", "pybullet"):
        code = snippets()[name].replace("np.round(tip, 4)", "tip")
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
        ).stdout
        numbers = re.findall(r"-?\d+\.\d+(?:e-?\d+)?", out.split(":", 1)[1])
        tips[name] = [float(v) for v in numbers[:3]]
    # MuJoCo's world is the forearm (the root is fixed at the origin), as are the others'
    for name in ("yourdfpy", "mujoco", "pybullet"):
        assert tips[name] == pytest.approx(tips["pinocchio"], abs=1e-6), (name, tips)
