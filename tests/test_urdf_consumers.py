"""The exported URDF stays within what URDF consumers load (Pinocchio-based retargeting such
as dex-retargeting, RViz, PyBullet): revolute joints only, nq == nv, a positive mass and a
positive-definite inertia on every moving link, and plain numbers in every numeric field."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

import handmodel as hm

NUMERIC = {
    "origin": ("xyz", "rpy"),
    "axis": ("xyz",),
    "limit": ("lower", "upper", "effort", "velocity"),
    "mass": ("value",),
    "inertia": ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
    "mesh": ("scale",),
    "cylinder": ("radius", "length"),
    "sphere": ("radius",),
    "box": ("size",),
}


@pytest.fixture(params=["right", "left"])
def urdf_path(request, tmp_path, right_params, left_params):
    params = right_params if request.param == "right" else left_params
    return hm.export_urdf(params, tmp_path / f"{request.param}.urdf")


def test_only_revolute_and_fixed_joints_and_nq_equals_nv(urdf_path):
    root = ET.parse(urdf_path).getroot()
    kinds = {j.get("type") for j in root.iter("joint")}
    assert kinds <= {"revolute", "fixed"}, kinds
    model = pin.buildModelFromUrdf(str(urdf_path))
    assert model.nq == model.nv == 25
    revolute = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
    assert {model.joints[i].shortname() for i in range(1, model.njoints)} <= revolute


def test_every_moving_link_has_mass_and_a_positive_definite_inertia(urdf_path):
    root = ET.parse(urdf_path).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    moving = {
        j.find("child").get("link") for j in root.iter("joint") if j.get("type") == "revolute"
    }
    assert len(moving) == 25
    for name in moving:
        inertial = links[name].find("inertial")
        assert inertial is not None, name
        assert float(inertial.find("mass").get("value")) > 0, name
        i = inertial.find("inertia").attrib
        m = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                      [i["ixz"], i["iyz"], i["izz"]]], dtype=float)  # fmt: skip
        assert np.linalg.eigvalsh(m).min() > 0, name
    # Pinocchio agrees: every body it builds has a positive mass
    model = pin.buildModelFromUrdf(str(urdf_path))
    assert min(model.inertias[i].mass for i in range(1, model.njoints)) > 0


def test_every_numeric_field_is_a_plain_number(urdf_path):
    root = ET.parse(urdf_path).getroot()
    seen = 0
    for tag, attrs in NUMERIC.items():
        for el in root.iter(tag):
            for a in attrs:
                if a in el.attrib:
                    values = [float(v) for v in el.get(a).split()]  # raises on '${pi}', 'pi/2'
                    assert all(np.isfinite(values)), (tag, a, el.get(a))
                    seen += 1
    assert seen > 100
