<?xml version="1.0"?>
<!--
  handmodel: a parameterized 25-DOF human hand (wrist 3, thumb CMC 3, MCP 2 x 5, IP 9).

  Frames follow REP-103 and docs/method.md: the palm frame has its origin at the
  wrist joint centre, x distal along the third metacarpal, z dorsal, y radial for a right
  hand. Positive flexion moves a digit toward the palm. side:=left gives the mirror image.
  Units: metres, radians, kilograms.

  Usage without Python (all args have defaults: a Buchholz hand of length 186 mm):
    xacro hand.urdf.xacro side:=left index_lengths:="0.046 0.027 0.018"
  Vectors are space-separated numbers, in right-hand coordinates (the template mirrors them).
  <digit>_axes and <digit>_joint_rpy: three numbers per joint in the order of the joint names
  (finger: mcp_abd, mcp_flex, pip_flex, dip_flex; thumb: cmc_flex, cmc_abd, cmc_rot,
  mcp_flex, mcp_abd, ip_flex), each joint's axis in its own frame and the fixed rotation of
  that frame before the joint turns (URDF <axis>, <origin rpy>; the chain's first joint takes
  <digit>_rest instead). <finger>_mcp_flexion_first:=true puts MCP flexion before abduction.
-->
<robot name="hand" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="side" default="right"/>
  <xacro:arg name="tissue_density" default="1100.0"/>
  <xacro:arg name="hand_breadth" default="0.0846"/>
  <xacro:arg name="thumb_base" default="0.013578 0.0165816 0"/>
  <xacro:arg name="thumb_rest" default="-1.308996939 0.3490658504 0.6981317008"/>
  <xacro:arg name="thumb_lengths" default="0.046686 0.036456 0.029388"/>
  <xacro:arg name="thumb_tip_height" default="0"/>
  <xacro:arg name="thumb_radii" default="0.010575 0.009306 0.008037"/>
  <xacro:arg name="thumb_axes" default="0 1 0 0 0 1 1 0 0 0 1 0 0 0 1 0 1 0"/>
  <xacro:arg name="thumb_joint_rpy" default="0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0"/>
  <xacro:arg name="index_base" default="0.083142 0.0212346 0"/>
  <xacro:arg name="index_rest" default="0 0 0"/>
  <xacro:arg name="index_lengths" default="0.04557 0.026598 0.018042"/>
  <xacro:arg name="index_tip_height" default="0"/>
  <xacro:arg name="index_radii" default="0.00846 0.0074448 0.0065988"/>
  <xacro:arg name="index_axes" default="0 0 1 0 1 0 0 1 0 0 1 0"/>
  <xacro:arg name="index_joint_rpy" default="0 0 0 0 0 0 0 0 0 0 0 0"/>
  <xacro:arg name="index_mcp_flexion_first" default="false"/>
  <xacro:arg name="middle_base" default="0.082956 0 0"/>
  <xacro:arg name="middle_rest" default="0 0 0"/>
  <xacro:arg name="middle_lengths" default="0.049476 0.03162 0.020088"/>
  <xacro:arg name="middle_tip_height" default="0"/>
  <xacro:arg name="middle_radii" default="0.0087984 0.0077832 0.006768"/>
  <xacro:arg name="middle_axes" default="0 0 1 0 1 0 0 1 0 0 1 0"/>
  <xacro:arg name="middle_joint_rpy" default="0 0 0 0 0 0 0 0 0 0 0 0"/>
  <xacro:arg name="middle_mcp_flexion_first" default="false"/>
  <xacro:arg name="ring_base" default="0.076074 -0.0174276 0"/>
  <xacro:arg name="ring_rest" default="0 0 0"/>
  <xacro:arg name="ring_lengths" default="0.045384 0.03069 0.019902"/>
  <xacro:arg name="ring_tip_height" default="0"/>
  <xacro:arg name="ring_radii" default="0.0082908 0.0073602 0.0065142"/>
  <xacro:arg name="ring_axes" default="0 0 1 0 1 0 0 1 0 0 1 0"/>
  <xacro:arg name="ring_joint_rpy" default="0 0 0 0 0 0 0 0 0 0 0 0"/>
  <xacro:arg name="ring_mcp_flexion_first" default="false"/>
  <xacro:arg name="little_base" default="0.068448 -0.0340092 0"/>
  <xacro:arg name="little_rest" default="0 0 0"/>
  <xacro:arg name="little_lengths" default="0.037944 0.021762 0.017298"/>
  <xacro:arg name="little_tip_height" default="0"/>
  <xacro:arg name="little_radii" default="0.0072756 0.0065142 0.005922"/>
  <xacro:arg name="little_axes" default="0 0 1 0 1 0 0 1 0 0 1 0"/>
  <xacro:arg name="little_joint_rpy" default="0 0 0 0 0 0 0 0 0 0 0 0"/>
  <xacro:arg name="little_mcp_flexion_first" default="false"/>
  <!-- Joint limits: "name lower upper" triples (radians); the defaults are docs/method.md's. -->
  <xacro:arg name="joint_limits" default="wrist_flex -1.221730476 1.308996939 wrist_dev -0.6108652382 0.3490658504 wrist_rot -1.396263402 1.483529864 thumb_cmc_flex -0.436332313 0.6108652382 thumb_cmc_abd -0.1745329252 1.047197551 thumb_cmc_rot -0.7853981634 1.047197551 thumb_mcp_flex -0.1745329252 0.9599310886 thumb_mcp_abd 0 1.047197551 thumb_ip_flex -0.2617993878 1.396263402 index_mcp_abd -0.2268928028 0.7330382858 index_mcp_flex -0.7853981634 1.570796327 index_pip_flex 0 1.745329252 index_dip_flex -0.5235987756 1.570796327 middle_mcp_abd -0.1396263402 0.6108652382 middle_mcp_flex -0.7853981634 1.570796327 middle_pip_flex 0 1.745329252 middle_dip_flex -0.5235987756 1.570796327 ring_mcp_abd -0.3490658504 0.2443460953 ring_mcp_flex -0.7853981634 1.570796327 ring_pip_flex 0 1.745329252 ring_dip_flex -0.5235987756 1.570796327 little_mcp_abd -0.3316125579 0.5759586532 little_mcp_flex -0.7853981634 1.570796327 little_pip_flex 0 1.745329252 little_dip_flex -0.5235987756 1.570796327"/>

  <!-- Markers: "LABEL link x y z" groups (right-hand coordinates, metres), one fixed frame
       marker_LABEL each at its rest-posture position on its link. -->
  <xacro:arg name="markers" default="WRIST palm 0.003085973287 -0.0008208213678 0.01567810643 THUMB_CMC thumb_metacarpal -0.005502248683 0 0.01066420458 THUMB_MCP thumb_proximal 0 0 0.0105 THUMB_IP thumb_distal 0 0 0.0085 THUMB_TIP thumb_distal 0.029388 0 0 INDEX_MCP index_proximal 0 0 0.0105 INDEX_PIP index_middle 0 0 0.009 INDEX_DIP index_distal 0 0 0.0075 INDEX_TIP index_distal 0.018042 0 0 MIDDLE_MCP middle_proximal 0 0 0.011 MIDDLE_PIP middle_middle 0 0 0.0095 MIDDLE_DIP middle_distal 0 0 0.0078 MIDDLE_TIP middle_distal 0.020088 0 0 RING_MCP ring_proximal 0 0 0.0105 RING_PIP ring_middle 0 0 0.009 RING_DIP ring_distal 0 0 0.0075 RING_TIP ring_distal 0.019902 0 0 LITTLE_MCP little_proximal 0 0 0.0095 LITTLE_PIP little_middle 0 0 0.008 LITTLE_DIP little_distal 0 0 0.0068 LITTLE_TIP little_distal 0.017298 0 0"/>

  <xacro:include filename="common.xacro"/>
  <xacro:include filename="wrist.xacro"/>
  <xacro:include filename="finger.xacro"/>
  <xacro:include filename="thumb.xacro"/>

  <xacro:property name="s" value="${1 if '$(arg side)' == 'right' else -1}"/>
  <xacro:property name="_lt" value="${'$(arg joint_limits)'.split()}"/>
  <xacro:property name="lim" value="${dict((_lt[i], (float(_lt[i + 1]), float(_lt[i + 2]))) for i in python.range(0, len(_lt), 3))}"/>
  <xacro:property name="hb" value="$(arg hand_breadth)"/>

  <xacro:property name="thumb_base" value="${[float(v) for v in '$(arg thumb_base)'.split()]}"/>
  <xacro:property name="index_base" value="${[float(v) for v in '$(arg index_base)'.split()]}"/>
  <xacro:property name="middle_base" value="${[float(v) for v in '$(arg middle_base)'.split()]}"/>
  <xacro:property name="ring_base" value="${[float(v) for v in '$(arg ring_base)'.split()]}"/>
  <xacro:property name="little_base" value="${[float(v) for v in '$(arg little_base)'.split()]}"/>

  <!-- The palm: a box from the wrist centre to the MCP row, across MCP II to V. -->
  <xacro:wrist s="${s}"
               palm_length="${max(index_base[0], middle_base[0], ring_base[0], little_base[0])}"
               palm_width="${(index_base[1] - little_base[1]) + 0.18*hb}"
               palm_thickness="${0.30*hb}"
               palm_y="${(index_base[1] + little_base[1])/2}"
               lim="${lim}"/>

  <xacro:thumb s="${s}" base="${thumb_base}" lim="${lim}"
               rest="${[float(v) for v in '$(arg thumb_rest)'.split()]}"
               l="${[float(v) for v in '$(arg thumb_lengths)'.split()]}"
               r="${[float(v) for v in '$(arg thumb_radii)'.split()]}"
               h="${float('$(arg thumb_tip_height)')}"
               ax="${[[float(v) for v in '$(arg thumb_axes)'.split()][i:i + 3] for i in python.range(0, 3 * 6, 3)]}"
               o="${[[float(v) for v in '$(arg thumb_joint_rpy)'.split()][i:i + 3] for i in python.range(0, 3 * 6, 3)]}"/>
  <xacro:finger name="index" s="${s}" base="${index_base}" lim="${lim}"
                rest="${[float(v) for v in '$(arg index_rest)'.split()]}"
                l="${[float(v) for v in '$(arg index_lengths)'.split()]}"
                r="${[float(v) for v in '$(arg index_radii)'.split()]}"
                h="${float('$(arg index_tip_height)')}"
                ax="${[[float(v) for v in '$(arg index_axes)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                o="${[[float(v) for v in '$(arg index_joint_rpy)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                flexfirst="${'$(arg index_mcp_flexion_first)'.lower() in ('true', '1')}"/>
  <xacro:finger name="middle" s="${s}" base="${middle_base}" lim="${lim}"
                rest="${[float(v) for v in '$(arg middle_rest)'.split()]}"
                l="${[float(v) for v in '$(arg middle_lengths)'.split()]}"
                r="${[float(v) for v in '$(arg middle_radii)'.split()]}"
                h="${float('$(arg middle_tip_height)')}"
                ax="${[[float(v) for v in '$(arg middle_axes)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                o="${[[float(v) for v in '$(arg middle_joint_rpy)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                flexfirst="${'$(arg middle_mcp_flexion_first)'.lower() in ('true', '1')}"/>
  <xacro:finger name="ring" s="${s}" base="${ring_base}" lim="${lim}"
                rest="${[float(v) for v in '$(arg ring_rest)'.split()]}"
                l="${[float(v) for v in '$(arg ring_lengths)'.split()]}"
                r="${[float(v) for v in '$(arg ring_radii)'.split()]}"
                h="${float('$(arg ring_tip_height)')}"
                ax="${[[float(v) for v in '$(arg ring_axes)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                o="${[[float(v) for v in '$(arg ring_joint_rpy)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                flexfirst="${'$(arg ring_mcp_flexion_first)'.lower() in ('true', '1')}"/>
  <xacro:finger name="little" s="${s}" base="${little_base}" lim="${lim}"
                rest="${[float(v) for v in '$(arg little_rest)'.split()]}"
                l="${[float(v) for v in '$(arg little_lengths)'.split()]}"
                r="${[float(v) for v in '$(arg little_radii)'.split()]}"
                h="${float('$(arg little_tip_height)')}"
                ax="${[[float(v) for v in '$(arg little_axes)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                o="${[[float(v) for v in '$(arg little_joint_rpy)'.split()][i:i + 3] for i in python.range(0, 3 * 4, 3)]}"
                flexfirst="${'$(arg little_mcp_flexion_first)'.lower() in ('true', '1')}"/>

  <xacro:property name="_mk" value="${'$(arg markers)'.split()}"/>
  <xacro:marker_frames s="${s}" items="${[(_mk[i], _mk[i + 1], float(_mk[i + 2]), float(_mk[i + 3]), float(_mk[i + 4])) for i in python.range(0, len(_mk), 5)]}"/>

  <!-- Keep the fingertip frames as bodies when MuJoCo imports this URDF. -->
  <mujoco>
    <compiler fusestatic="false" discardvisual="false" balanceinertia="true"/>
  </mujoco>
</robot>
