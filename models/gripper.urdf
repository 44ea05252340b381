<?xml version="1.0"?>
<!-- Parallel gripper (open), welded to the UR5e flange tool0. Frame gripper_base = flange frame F
     (z out of the flange); the TCP is 0.15 m beyond the flange along z. Fingers close along y. -->
<robot name="gripper">
  <link name="gripper_base">
    <inertial><origin xyz="0 0 0.05"/><mass value="0.9"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.07 0.12 0.10"/></geometry>
      <material name="gripper_dark"><color rgba="0.2 0.2 0.22 1.0"/></material></visual>
    <collision name="palm"><origin xyz="0 0 0.05"/><geometry><box size="0.07 0.12 0.10"/></geometry></collision>
    <visual><origin xyz="0 0.045 0.135"/><geometry><box size="0.02 0.015 0.07"/></geometry>
      <material name="gripper_dark"/></visual>
    <collision name="finger_left"><origin xyz="0 0.045 0.135"/><geometry><box size="0.02 0.015 0.07"/></geometry></collision>
    <visual><origin xyz="0 -0.045 0.135"/><geometry><box size="0.02 0.015 0.07"/></geometry>
      <material name="gripper_dark"/></visual>
    <collision name="finger_right"><origin xyz="0 -0.045 0.135"/><geometry><box size="0.02 0.015 0.07"/></geometry></collision>
  </link>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed">
    <parent link="gripper_base"/><child link="tcp"/>
    <origin xyz="0 0 0.15"/>
  </joint>
</robot>
