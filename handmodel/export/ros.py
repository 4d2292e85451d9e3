"""A ROS 2 description package of a hand: URDF with ``package://`` meshes, launch file, RViz.

``handmodel export --params S01.params.json --format ros -o S01_description/`` writes::

    S01_description/
      package.xml            format 3, ament_cmake
      CMakeLists.txt         installs launch/ meshes/ rviz/ urdf/ to share/S01_description
      README.md              how to build and display it
      NOTICE, LICENSE-*      the bone meshes' credits
      urdf/S01.urdf          meshes as package://S01_description/meshes/<bone>.stl
      meshes/<bone>.stl      the subject's bone meshes (mirrored for a left hand)
      launch/display.launch.py   robot_state_publisher, joint_state_publisher_gui, rviz2
      rviz/display.rviz      a RobotModel and TF view, fixed frame ``forearm``

The package's name is the folder's name (ROS asks for lower case, ``[a-z][a-z0-9_]*``; other
letters are allowed with a warning by colcon, a ``-`` or a leading digit is refused here).
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import HandModelError
from ..hand.parameters import HandParameters
from ..ids import sanitize
from ..output import check_writable, output_set, write_atomic
from .bones import LICENSE_FILES, mesh_folder, write_bone_meshes
from .urdf import VISUALS, render_export_urdf

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def package_name(folder: str | Path) -> str:
    """The ROS package name of an output folder (its name), checked.

    Raises:
        HandModelError: the folder's name cannot be a ROS package name.
    """
    name = Path(folder).resolve().name
    if not _NAME.fullmatch(name):
        raise HandModelError(
            f"{folder}: {name!r} cannot name a ROS package (letters, digits and _ , starting "
            "with a letter, e.g. s01_description)"
        )
    return name


def package_files(params: HandParameters, name: str, visuals: str = "bones") -> dict[str, str]:
    """The text files of the package (relative path -> text), the meshes aside."""
    if visuals not in VISUALS:
        raise HandModelError(f"visuals must be one of {', '.join(VISUALS)}, got {visuals!r}")
    stem = sanitize(params.subject)
    urdf = f"urdf/{stem}.urdf"
    return {
        urdf: render_export_urdf(params, visuals, f"package://{name}/meshes/"),
        "package.xml": _PACKAGE_XML.format(
            name=name, subject=_xml(params.subject), side=params.side
        ),
        "CMakeLists.txt": _CMAKE.format(name=name),
        "launch/display.launch.py": _LAUNCH.format(name=name, urdf=urdf),
        "rviz/display.rviz": _RVIZ,
        "README.md": _README.format(name=name, urdf=urdf, subject=params.subject, side=params.side),
    }


def export_ros_package(
    params: HandParameters, folder: str | Path, force: bool = False, visuals: str = "bones"
) -> Path:
    """Write a ROS 2 description package of a hand into ``folder`` (see the module doc).

    Args:
        params: the hand.
        folder: the package folder; its name is the package's name.
        force: overwrite existing files.
        visuals: ``"bones"`` or ``"capsules"`` (then no meshes/).

    Returns:
        The folder.

    Raises:
        HandModelError: the folder's name cannot name a package, or ``folder`` is a file.
        OutputExistsError: a file of the package exists and ``force`` is false (nothing is
            written then).
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise HandModelError(f"{folder}: is a file, not a package folder")
    name = package_name(folder)
    files = package_files(params, name, visuals)
    for rel in files:
        check_writable(folder / rel, force)
    with output_set(force):
        if visuals == "bones":
            write_bone_meshes(params, folder / "meshes", force=force, notice=False)
        for rel in LICENSE_FILES:
            write_atomic(folder / rel, (mesh_folder() / rel).read_bytes(), force=force)
        for rel, text in files.items():
            write_atomic(folder / rel, text, force=force)
    return folder


def _xml(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_PACKAGE_XML = """<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>{name}</name>
  <version>0.1.0</version>
  <description>Subject-specific hand model of {subject} ({side} hand), exported by handmodel:
    URDF, bone meshes and a display launch file.</description>
  <maintainer email="maintainer@example.com">handmodel user (edit me)</maintainer>
  <license>Apache-2.0</license>
  <license>CC-BY-3.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>joint_state_publisher_gui</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
"""

_CMAKE = """cmake_minimum_required(VERSION 3.8)
project({name})

find_package(ament_cmake REQUIRED)

install(DIRECTORY launch meshes rviz urdf
  DESTINATION share/${{PROJECT_NAME}})

ament_package()
"""

_LAUNCH = '''"""Display the hand: robot_state_publisher, joint_state_publisher_gui and RViz 2.

    ros2 launch {name} display.launch.py [gui:=false]
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("{name}")
    with open(os.path.join(share, "{urdf}"), encoding="utf-8") as f:
        robot_description = f.read()
    gui = LaunchConfiguration("gui")
    return LaunchDescription([
        DeclareLaunchArgument("gui", default_value="true",
                              description="sliders for the 25 joints"),
        Node(package="robot_state_publisher", executable="robot_state_publisher",
             parameters=[{{"robot_description": robot_description}}]),
        Node(package="joint_state_publisher_gui", executable="joint_state_publisher_gui",
             condition=IfCondition(gui)),
        Node(package="joint_state_publisher", executable="joint_state_publisher",
             condition=UnlessCondition(gui)),
        Node(package="rviz2", executable="rviz2",
             arguments=["-d", os.path.join(share, "rviz", "display.rviz")]),
    ])
'''

_RVIZ = """Panels:
  - Class: rviz_common/Displays
    Name: Displays
Visualization Manager:
  Class: ""
  Displays:
    - Class: rviz_default_plugins/Grid
      Name: Grid
      Cell Size: 0.05
      Plane Cell Count: 10
      Enabled: true
    - Class: rviz_default_plugins/RobotModel
      Name: RobotModel
      Enabled: true
      Description Source: Topic
      Description Topic:
        Value: /robot_description
      Visual Enabled: true
      Collision Enabled: false
    - Class: rviz_default_plugins/TF
      Name: TF
      Enabled: false
  Global Options:
    Fixed Frame: forearm
    Background Color: 48; 48; 48
  Views:
    Current:
      Class: rviz_default_plugins/Orbit
      Distance: 0.45
      Focal Point:
        X: 0.08
        Y: 0
        Z: 0
      Pitch: 0.8
      Yaw: 2.4
"""

_README = """# {name}

The hand of subject `{subject}` ({side}), exported by
[handmodel](https://pypi.org/project/handmodel/) as a ROS 2 description package: the URDF
`{urdf}` (25 revolute joints, frames of REP-103, SI units) with anatomical bone meshes in
`meshes/` (`package://{name}/meshes/...`), collision capsules, and a display launch file.

    # in a colcon workspace: src/{name}
    colcon build --packages-select {name}
    source install/setup.bash
    ros2 launch {name} display.launch.py          # RViz 2 with joint sliders

The bone meshes are MyoHand's (myo-sim, Apache-2.0), the Holzbaur/MoBL bones of OpenSim's
arm geometry (CC BY 3.0): see `NOTICE` and the `LICENSE-*` files, which travel with them.
Edit the maintainer in `package.xml` before you publish the package.
"""
