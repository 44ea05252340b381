<?xml version="1.0"?>
<!-- Cylindrical table: diameter 0.85 m (the UR5e's maximum reach), height 0.72 m.
     Frame table is at the centre of its footprint on the floor; table_top at the top centre. -->
<robot name="table">
  <link name="table">
    <inertial><origin xyz="0 0 0.36"/><mass value="20.0"/>
      <inertia ixx="1.0" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/></inertial>
    <visual><origin xyz="0 0 0.36"/><geometry><cylinder radius="0.425" length="0.72"/></geometry>
      <material name="table_wood"><color rgba="0.72 0.58 0.42 1.0"/></material></visual>
    <collision name="table_body"><origin xyz="0 0 0.36"/><geometry><cylinder radius="0.425" length="0.72"/></geometry></collision>
  </link>
  <link name="table_top"/>
  <joint name="table_top_joint" type="fixed">
    <parent link="table"/><child link="table_top"/>
    <origin xyz="0 0 0.72"/>
  </joint>
</robot>
