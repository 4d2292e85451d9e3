"""The wheel ships the templates, viewer assets and bone meshes (with their NOTICE and
licences) and works outside the source tree."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "handmodel", "urdf_templates", "viewer", "bone_meshes")
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", ".*")

RENDER = r"""
import sys, xml.etree.ElementTree as ET
from pathlib import Path
import handmodel
from handmodel.hand.parameters import HandParameters
from handmodel.hand.template import render_urdf, template_path
target = Path(sys.argv[1]).resolve()
assert Path(handmodel.__file__).resolve().is_relative_to(target), handmodel.__file__
assert template_path().resolve().is_relative_to(target), template_path()
root = ET.fromstring(render_urdf(HandParameters.from_buchholz(0.18, 0.082, side="left")))
n = sum(j.get("type") == "revolute" for j in root.iter("joint"))
assert n == 25, n
from handmodel.export import bones
from handmodel.export.urdf import export_urdf
assert bones.mesh_folder().resolve().is_relative_to(target), bones.mesh_folder()
for name in ("NOTICE", "LICENSE-Apache-2.0", "LICENSE-CC-BY-3.0"):
    assert (bones.mesh_folder() / name).stat().st_size > 500, name
left = HandParameters.from_buchholz(0.18, 0.082, side="left")
urdf = export_urdf(left, Path(sys.argv[2]) / "left.urdf")
meshes = sorted(p.name for p in (urdf.parent / "left_meshes").glob("*.stl"))
assert len(meshes) == len(bones.bone_names()) == 27, meshes
assert all(bones.bone_mesh(n, "left").volume > 0 for n in bones.bone_names())
print("OK", handmodel.__file__)
"""


def _backend_available() -> bool:
    """True if this interpreter can build the wheel without downloading anything."""
    try:
        from importlib.metadata import version

        from packaging.version import Version

        st = Version(version("setuptools"))
    except Exception:
        return False
    has_wheel = importlib.util.find_spec("wheel") is not None
    return st >= Version("70.1") or (st >= Version("68") and has_wheel)


def _build_wheel(src: Path, out: Path) -> Path:
    cmd = [sys.executable, "-m", "build", "--wheel", "--outdir", str(out), str(src)]
    if _backend_available():
        cmd.insert(4, "--no-isolation")
    # else: the build frontend fetches pyproject's build requirements (setuptools>=68, wheel)
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=src)
    assert res.returncode == 0, f"{' '.join(cmd)} failed:\n{res.stdout[-3000:]}{res.stderr[-3000:]}"
    wheels = list(out.glob("handmodel-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


@pytest.mark.slow
def test_wheel_ships_data_and_runs_outside_the_tree(tmp_path):
    pytest.importorskip("build")
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=IGNORE)
        else:
            shutil.copy2(path, src / name)
    wheel = _build_wheel(src, tmp_path / "dist")

    names = set(zipfile.ZipFile(wheel).namelist())
    for xacro in sorted((ROOT / "urdf_templates").glob("*.xacro")):
        assert f"handmodel/urdf_templates/{xacro.name}" in names
    for required in ("hand.urdf.xacro", "common.xacro", "finger.xacro", "thumb.xacro"):
        assert f"handmodel/urdf_templates/{required}" in names
    assert any(n.startswith("handmodel/viewer_assets/") for n in names)
    for module in ("hand/template.py", "hand/parameters.py", "export/urdf.py", "hand/model.py"):
        assert f"handmodel/{module}" in names
    assert not any("__pycache__" in n or n.startswith("tests/") for n in names)
    shipped = {p.name for p in (ROOT / "bone_meshes").glob("*.*") if p.suffix != ".py"}
    assert len([n for n in shipped if n.endswith(".stl")]) == 27
    for name in sorted(shipped | {"NOTICE", "bones.json"}):
        assert f"handmodel/bone_meshes/{name}" in names, name

    target = tmp_path / "site"
    res = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet",
         "--target", str(target), str(wheel)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr

    # a fresh interpreter environment: no editable install, the dependencies after the wheel
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    deps = sysconfig.get_paths()["purelib"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = os.pathsep.join([str(target), deps])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = subprocess.run(
        [str(python), "-c", RENDER, str(target), str(elsewhere)],
        capture_output=True, text=True, timeout=120, cwd=elsewhere, env=env,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.startswith("OK")
