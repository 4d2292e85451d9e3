<?xml version="1.0"?>
<!-- Shared pieces of the handmodel hand: materials, a capsule segment with its inertia. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="PI" value="3.141592653589793"/>
  <xacro:property name="density" value="$(arg tissue_density)"/>

  <material name="skin"><color rgba="0.89 0.71 0.60 1.0"/></material>
  <material name="palm_skin"><color rgba="0.84 0.66 0.55 1.0"/></material>
  <material name="forearm_skin"><color rgba="0.75 0.60 0.52 1.0"/></material>

  <!-- A capsule along +x of the link frame, from the origin to (length, 0, 0): a cylinder
       and a sphere at each end (URDF has no capsule primitive), with the inertia of a solid
       cylinder of the given radius and tissue density. -->
  <xacro:macro name="capsule_link" params="name length radius material:=skin">
    <link name="${name}">
      <visual>
        <origin xyz="${length/2} 0 0" rpy="0 ${PI/2} 0"/>
        <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
        <material name="${material}"/>
      </visual>
      <visual>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <geometry><sphere radius="${radius}"/></geometry>
        <material name="${material}"/>
      </visual>
      <visual>
        <origin xyz="${length} 0 0" rpy="0 0 0"/>
        <geometry><sphere radius="${radius}"/></geometry>
        <material name="${material}"/>
      </visual>
      <collision>
        <origin xyz="${length/2} 0 0" rpy="0 ${PI/2} 0"/>
        <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
      </collision>
      <collision>
        <origin xyz="${length} 0 0" rpy="0 0 0"/>
        <geometry><sphere radius="${radius}"/></geometry>
      </collision>
      <xacro:property name="mass" value="${density*PI*radius*radius*length}"/>
      <inertial>
        <origin xyz="${length/2} 0 0" rpy="0 0 0"/>
        <mass value="${mass}"/>
        <inertia ixx="${mass*radius*radius/2}" ixy="0" ixz="0"
                 iyy="${mass*(3*radius*radius + length*length)/12}" iyz="0"
                 izz="${mass*(3*radius*radius + length*length)/12}"/>
      </inertial>
    </link>
  </xacro:macro>

  <!-- An intermediate link between two joints at one point (multi-DOF joints): no geometry,
       a tiny but valid inertia so that every simulator accepts it. -->
  <xacro:macro name="joint_link" params="name">
    <link name="${name}">
      <inertial>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <mass value="1e-05"/>
        <inertia ixx="1e-10" ixy="0" ixz="0" iyy="1e-10" iyz="0" izz="1e-10"/>
      </inertial>
    </link>
  </xacro:macro>

  <!-- A revolute joint with its limits. -->
  <xacro:macro name="hinge" params="name parent child xyz rpy axis lower upper">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <axis xyz="${axis}"/>
      <limit lower="${lower}" upper="${upper}" effort="10" velocity="10"/>
    </joint>
  </xacro:macro>

  <!-- The fingertip marker: at distance "length" from the last joint, "height" dorsal of the
       distal segment's axis (a marker on the nail). -->
  <xacro:macro name="tip_frame" params="digit parent length height">
    <joint name="${digit}_tip_joint" type="fixed">
      <parent link="${parent}"/>
      <child link="${digit}_tip"/>
      <origin xyz="${(length**2 - height**2)**0.5} 0 ${height}" rpy="0 0 0"/>
    </joint>
    <xacro:joint_link name="${digit}_tip"/>
  </xacro:macro>

  <!-- One fixed frame per marker, marker_<LABEL>, on the link that carries it, at its
       rest-posture (q = 0) position in that link's frame (right-hand coordinates; s mirrors
       y). items: a list of (label, link, x, y, z). -->
  <xacro:macro name="marker_frames" params="items s">
    <xacro:if value="${len(items) > 0}">
      <joint name="marker_${items[0][0]}_joint" type="fixed">
        <parent link="${items[0][1]}"/>
        <child link="marker_${items[0][0]}"/>
        <origin xyz="${items[0][2]} ${s*items[0][3]} ${items[0][4]}" rpy="0 0 0"/>
      </joint>
      <xacro:joint_link name="marker_${items[0][0]}"/>
      <xacro:marker_frames items="${items[1:]}" s="${s}"/>
    </xacro:if>
  </xacro:macro>
</robot>
