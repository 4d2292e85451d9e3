<?xml version="1.0"?>
<!-- The thumb: 3-DOF CMC (flexion, abduction, axial rotation), 2-DOF MCP (flexion,
     abduction), 1-DOF IP. Inputs are right-hand coordinates; s = -1 mirrors them.
     ax, o: per joint its axis and the fixed rotation (rpy) of its frame before it turns;
     the defaults are y, z, x, y, z, y and none. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="thumb" params="s base rest l r lim h ax o">
    <xacro:hinge name="thumb_cmc_flex" parent="palm" child="thumb_cmc_flex_link"
                 xyz="${base[0]} ${s*base[1]} ${base[2]}"
                 rpy="${s*rest[0]} ${rest[1]} ${s*rest[2]}"
                 axis="${s*ax[0][0]} ${ax[0][1]} ${s*ax[0][2]}"
                 lower="${lim['thumb_cmc_flex'][0]}" upper="${lim['thumb_cmc_flex'][1]}"/>
    <xacro:joint_link name="thumb_cmc_flex_link"/>
    <xacro:hinge name="thumb_cmc_abd" parent="thumb_cmc_flex_link" child="thumb_cmc_abd_link"
                 xyz="0 0 0" rpy="${s*o[1][0]} ${o[1][1]} ${s*o[1][2]}"
                 axis="${s*ax[1][0]} ${ax[1][1]} ${s*ax[1][2]}"
                 lower="${lim['thumb_cmc_abd'][0]}" upper="${lim['thumb_cmc_abd'][1]}"/>
    <xacro:joint_link name="thumb_cmc_abd_link"/>
    <xacro:hinge name="thumb_cmc_rot" parent="thumb_cmc_abd_link" child="thumb_metacarpal"
                 xyz="0 0 0" rpy="${s*o[2][0]} ${o[2][1]} ${s*o[2][2]}"
                 axis="${s*ax[2][0]} ${ax[2][1]} ${s*ax[2][2]}"
                 lower="${lim['thumb_cmc_rot'][0]}" upper="${lim['thumb_cmc_rot'][1]}"/>
    <xacro:capsule_link name="thumb_metacarpal" length="${l[0]}" radius="${r[0]}"/>
    <xacro:hinge name="thumb_mcp_flex" parent="thumb_metacarpal" child="thumb_mcp_flex_link"
                 xyz="${l[0]} 0 0" rpy="${s*o[3][0]} ${o[3][1]} ${s*o[3][2]}"
                 axis="${s*ax[3][0]} ${ax[3][1]} ${s*ax[3][2]}"
                 lower="${lim['thumb_mcp_flex'][0]}" upper="${lim['thumb_mcp_flex'][1]}"/>
    <xacro:joint_link name="thumb_mcp_flex_link"/>
    <xacro:hinge name="thumb_mcp_abd" parent="thumb_mcp_flex_link" child="thumb_proximal"
                 xyz="0 0 0" rpy="${s*o[4][0]} ${o[4][1]} ${s*o[4][2]}"
                 axis="${s*ax[4][0]} ${ax[4][1]} ${s*ax[4][2]}"
                 lower="${lim['thumb_mcp_abd'][0]}" upper="${lim['thumb_mcp_abd'][1]}"/>
    <xacro:capsule_link name="thumb_proximal" length="${l[1]}" radius="${r[1]}"/>
    <xacro:hinge name="thumb_ip_flex" parent="thumb_proximal" child="thumb_distal"
                 xyz="${l[1]} 0 0" rpy="${s*o[5][0]} ${o[5][1]} ${s*o[5][2]}"
                 axis="${s*ax[5][0]} ${ax[5][1]} ${s*ax[5][2]}"
                 lower="${lim['thumb_ip_flex'][0]}" upper="${lim['thumb_ip_flex'][1]}"/>
    <xacro:capsule_link name="thumb_distal" length="${l[2]}" radius="${r[2]}"/>
    <xacro:tip_frame digit="thumb" parent="thumb_distal" length="${l[2]}" height="${h}"/>
  </xacro:macro>
</robot>
