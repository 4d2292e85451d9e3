<?xml version="1.0"?>
<!-- The forearm (root link), the 3-DOF wrist (flexion, deviation, rotation) and the palm. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="wrist" params="s palm_length palm_width palm_thickness palm_y lim">
    <!-- The forearm link is a 12 cm stub that roots the model; it is not a subject's forearm.
         Its 0.5 kg and inertia are placeholders so that simulators accept the root body (a
         whole forearm is about 1.6 % of body mass, 1.1 kg for 70 kg, over about 26 cm:
         de Leva 1996, J Biomech 29:1223); the wrist markers do not measure it. -->
    <link name="forearm">
      <visual>
        <origin xyz="${-0.06} 0 0" rpy="0 ${PI/2} 0"/>
        <geometry><cylinder radius="${palm_thickness*0.75}" length="0.12"/></geometry>
        <material name="forearm_skin"/>
      </visual>
      <inertial>
        <origin xyz="${-0.06} 0 0" rpy="0 0 0"/>
        <mass value="0.5"/>
        <inertia ixx="5e-4" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>
      </inertial>
    </link>
    <xacro:hinge name="wrist_flex" parent="forearm" child="wrist_flex_link"
                 xyz="0 0 0" rpy="0 0 0" axis="0 1 0"
                 lower="${lim['wrist_flex'][0]}" upper="${lim['wrist_flex'][1]}"/>
    <xacro:joint_link name="wrist_flex_link"/>
    <xacro:hinge name="wrist_dev" parent="wrist_flex_link" child="wrist_dev_link"
                 xyz="0 0 0" rpy="0 0 0" axis="0 0 ${s}"
                 lower="${lim['wrist_dev'][0]}" upper="${lim['wrist_dev'][1]}"/>
    <xacro:joint_link name="wrist_dev_link"/>
    <xacro:hinge name="wrist_rot" parent="wrist_dev_link" child="palm"
                 xyz="0 0 0" rpy="0 0 0" axis="${s} 0 0"
                 lower="${lim['wrist_rot'][0]}" upper="${lim['wrist_rot'][1]}"/>
    <xacro:property name="palm_mass" value="${density*palm_length*palm_width*palm_thickness}"/>
    <link name="palm">
      <visual>
        <origin xyz="${palm_length/2} ${s*palm_y} 0" rpy="0 0 0"/>
        <geometry><box size="${palm_length} ${palm_width} ${palm_thickness}"/></geometry>
        <material name="palm_skin"/>
      </visual>
      <collision>
        <origin xyz="${palm_length/2} ${s*palm_y} 0" rpy="0 0 0"/>
        <geometry><box size="${palm_length} ${palm_width} ${palm_thickness}"/></geometry>
      </collision>
      <inertial>
        <origin xyz="${palm_length/2} ${s*palm_y} 0" rpy="0 0 0"/>
        <mass value="${palm_mass}"/>
        <inertia ixx="${palm_mass*(palm_width**2 + palm_thickness**2)/12}" ixy="0" ixz="0"
                 iyy="${palm_mass*(palm_length**2 + palm_thickness**2)/12}" iyz="0"
                 izz="${palm_mass*(palm_length**2 + palm_width**2)/12}"/>
      </inertial>
    </link>
  </xacro:macro>
</robot>
