<?xml version="1.0"?>
<!-- A finger (digits II-V): MCP abduction then flexion at the MCP centre, PIP and DIP flexion,
     the D-H chain of the paper's Table 1 (alpha_1 = -pi/2, a = l1, l2, l3).
     Inputs are right-hand coordinates; s = -1 mirrors them (y -> -y) for a left hand.
     ax, o: per joint (MCP abduction, MCP flexion, PIP, DIP) its axis and the fixed rotation
     (rpy) of its frame before it turns; the defaults are the D-H chain's (z, y, y, y; none).
     flexfirst: the MCP flexes before it abducts (an anatomical model's order). -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="finger" params="name s base rest l r lim h ax o flexfirst">
    <xacro:property name="_first" value="${'flex' if flexfirst else 'abd'}"/>
    <xacro:property name="_second" value="${'abd' if flexfirst else 'flex'}"/>
    <xacro:property name="_i1" value="${1 if flexfirst else 0}"/>
    <xacro:property name="_i2" value="${0 if flexfirst else 1}"/>
    <xacro:hinge name="${name}_mcp_${_first}" parent="palm" child="${name}_mcp_${_first}_link"
                 xyz="${base[0]} ${s*base[1]} ${base[2]}"
                 rpy="${s*rest[0]} ${rest[1]} ${s*rest[2]}"
                 axis="${s*ax[_i1][0]} ${ax[_i1][1]} ${s*ax[_i1][2]}"
                 lower="${lim[name + '_mcp_' + _first][0]}"
                 upper="${lim[name + '_mcp_' + _first][1]}"/>
    <xacro:joint_link name="${name}_mcp_${_first}_link"/>
    <xacro:hinge name="${name}_mcp_${_second}" parent="${name}_mcp_${_first}_link"
                 child="${name}_proximal" xyz="0 0 0"
                 rpy="${s*o[_i2][0]} ${o[_i2][1]} ${s*o[_i2][2]}"
                 axis="${s*ax[_i2][0]} ${ax[_i2][1]} ${s*ax[_i2][2]}"
                 lower="${lim[name + '_mcp_' + _second][0]}"
                 upper="${lim[name + '_mcp_' + _second][1]}"/>
    <xacro:capsule_link name="${name}_proximal" length="${l[0]}" radius="${r[0]}"/>
    <xacro:hinge name="${name}_pip_flex" parent="${name}_proximal" child="${name}_middle"
                 xyz="${l[0]} 0 0" rpy="${s*o[2][0]} ${o[2][1]} ${s*o[2][2]}"
                 axis="${s*ax[2][0]} ${ax[2][1]} ${s*ax[2][2]}"
                 lower="${lim[name + '_pip_flex'][0]}" upper="${lim[name + '_pip_flex'][1]}"/>
    <xacro:capsule_link name="${name}_middle" length="${l[1]}" radius="${r[1]}"/>
    <xacro:hinge name="${name}_dip_flex" parent="${name}_middle" child="${name}_distal"
                 xyz="${l[1]} 0 0" rpy="${s*o[3][0]} ${o[3][1]} ${s*o[3][2]}"
                 axis="${s*ax[3][0]} ${ax[3][1]} ${s*ax[3][2]}"
                 lower="${lim[name + '_dip_flex'][0]}" upper="${lim[name + '_dip_flex'][1]}"/>
    <xacro:capsule_link name="${name}_distal" length="${l[2]}" radius="${r[2]}"/>
    <xacro:tip_frame digit="${name}" parent="${name}_distal" length="${l[2]}" height="${h}"/>
  </xacro:macro>
</robot>
