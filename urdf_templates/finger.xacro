<?xml version="1.0"?>
<!-- A finger (digits II-V): MCP abduction then flexion at the MCP centre, PIP and DIP flexion,
     the D-H chain of the paper's Table 1 (alpha_1 = -pi/2, a = l1, l2, l3).
     Inputs are right-hand coordinates; s = -1 mirrors them (y -> -y) for a left hand. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="finger" params="name s base rest l r lim h">
    <xacro:hinge name="${name}_mcp_abd" parent="palm" child="${name}_mcp_abd_link"
                 xyz="${base[0]} ${s*base[1]} ${base[2]}"
                 rpy="${s*rest[0]} ${rest[1]} ${s*rest[2]}" axis="0 0 ${s}"
                 lower="${lim[name + '_mcp_abd'][0]}" upper="${lim[name + '_mcp_abd'][1]}"/>
    <xacro:joint_link name="${name}_mcp_abd_link"/>
    <xacro:hinge name="${name}_mcp_flex" parent="${name}_mcp_abd_link" child="${name}_proximal"
                 xyz="0 0 0" rpy="0 0 0" axis="0 1 0"
                 lower="${lim[name + '_mcp_flex'][0]}" upper="${lim[name + '_mcp_flex'][1]}"/>
    <xacro:capsule_link name="${name}_proximal" length="${l[0]}" radius="${r[0]}"/>
    <xacro:hinge name="${name}_pip_flex" parent="${name}_proximal" child="${name}_middle"
                 xyz="${l[0]} 0 0" rpy="0 0 0" axis="0 1 0"
                 lower="${lim[name + '_pip_flex'][0]}" upper="${lim[name + '_pip_flex'][1]}"/>
    <xacro:capsule_link name="${name}_middle" length="${l[1]}" radius="${r[1]}"/>
    <xacro:hinge name="${name}_dip_flex" parent="${name}_middle" child="${name}_distal"
                 xyz="${l[1]} 0 0" rpy="0 0 0" axis="0 1 0"
                 lower="${lim[name + '_dip_flex'][0]}" upper="${lim[name + '_dip_flex'][1]}"/>
    <xacro:capsule_link name="${name}_distal" length="${l[2]}" radius="${r[2]}"/>
    <xacro:tip_frame digit="${name}" parent="${name}_distal" length="${l[2]}" height="${h}"/>
  </xacro:macro>
</robot>
