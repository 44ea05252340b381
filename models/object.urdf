<?xml version="1.0"?>
<!-- Box object 0.05 x 0.05 x 0.15 m. Frame object (O) is at the centre of its bottom face, z up.
     It stands on `support` (welded to the table top by the scene directives) through a planar
     joint, whose positions are the object's (x, y, yaw) on the table top. -->
<robot name="object">
  <link name="support"/>
  <link name="object">
    <inertial><origin xyz="0 0 0.075"/><mass value="0.2"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0 0 0.075"/><geometry><box size="0.05 0.05 0.15"/></geometry>
      <material name="object_red"><color rgba="0.85 0.2 0.15 1.0"/></material></visual>
    <collision name="object_box"><origin xyz="0 0 0.075"/><geometry><box size="0.05 0.05 0.15"/></geometry></collision>
  </link>
  <joint name="object_planar" type="planar">
    <parent link="support"/>
    <child link="object"/>
    <axis xyz="0 0 1"/>
  </joint>
</robot>
