<?xml version="1.0"?>
<!-- The thumb: 3-DOF CMC (flexion, abduction, axial rotation), 2-DOF MCP (flexion,
     abduction), 1-DOF IP. Inputs are right-hand coordinates; s = -1 mirrors them. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="thumb" params="s base rest l r lim h">
    <xacro:hinge name="thumb_cmc_flex" parent="palm" child="thumb_cmc_flex_link"
                 xyz="${base[0]} ${s*base[1]} ${base[2]}"
                 rpy="${s*rest[0]} ${rest[1]} ${s*rest[2]}" axis="0 1 0"
                 lower="${lim['thumb_cmc_flex'][0]}" upper="${lim['thumb_cmc_flex'][1]}"/>
    <xacro:joint_link name="thumb_cmc_flex_link"/>
    <xacro:hinge name="thumb_cmc_abd" parent="thumb_cmc_flex_link" child="thumb_cmc_abd_link"
                 xyz="0 0 0" rpy="0 0 0" axis="0 0 ${s}"
                 lower="${lim['thumb_cmc_abd'][0]}" upper="${lim['thumb_cmc_abd'][1]}"/>
    <xacro:joint_link name="thumb_cmc_abd_link"/>
    <xacro:hinge name="thumb_cmc_rot" parent="thumb_cmc_abd_link" child="thumb_metacarpal"
                 xyz="0 0 0" rpy="0 0 0" axis="${s} 0 0"
                 lower="${lim['thumb_cmc_rot'][0]}" upper="${lim['thumb_cmc_rot'][1]}"/>
    <xacro:capsule_link name="thumb_metacarpal" length="${l[0]}" radius="${r[0]}"/>
    <xacro:hinge name="thumb_mcp_flex" parent="thumb_metacarpal" child="thumb_mcp_flex_link"
                 xyz="${l[0]} 0 0" rpy="0 0 0" axis="0 1 0"
                 lower="${lim['thumb_mcp_flex'][0]}" upper="${lim['thumb_mcp_flex'][1]}"/>
    <xacro:joint_link name="thumb_mcp_flex_link"/>
    <xacro:hinge name="thumb_mcp_abd" parent="thumb_mcp_flex_link" child="thumb_proximal"
                 xyz="0 0 0" rpy="0 0 0" axis="0 0 ${s}"
                 lower="${lim['thumb_mcp_abd'][0]}" upper="${lim['thumb_mcp_abd'][1]}"/>
    <xacro:capsule_link name="thumb_proximal" length="${l[1]}" radius="${r[1]}"/>
    <xacro:hinge name="thumb_ip_flex" parent="thumb_proximal" child="thumb_distal"
                 xyz="${l[1]} 0 0" rpy="0 0 0" axis="0 1 0"
                 lower="${lim['thumb_ip_flex'][0]}" upper="${lim['thumb_ip_flex'][1]}"/>
    <xacro:capsule_link name="thumb_distal" length="${l[2]}" radius="${r[2]}"/>
    <xacro:tip_frame digit="thumb" parent="thumb_distal" length="${l[2]}" height="${h}"/>
  </xacro:macro>
</robot>
