<?xml version="1.0"?>
<!-- Differential-drive base (MiR-class footprint 0.90 x 0.60 x 0.35 m).
     Frame base_link (B) is at the footprint centre on the floor, x forward, z up.
     The planar joint gives the generalized positions (x, y, yaw) of B in the world. -->
<robot name="mobile_base">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.175"/>
      <mass value="200.0"/>
      <inertia ixx="8.04" ixy="0" ixz="0" iyy="15.54" iyz="0" izz="19.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.175"/>
      <geometry><box size="0.90 0.60 0.35"/></geometry>
      <material name="base_grey"><color rgba="0.55 0.57 0.60 1.0"/></material>
    </visual>
    <collision name="footprint">
      <origin xyz="0 0 0.175"/>
      <geometry><box size="0.90 0.60 0.35"/></geometry>
    </collision>
  </link>
  <!-- Where the UR5e DH base frame is mounted: (+0.30, 0, 0.35) in B, same orientation as B. -->
  <link name="arm_mount"/>
  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/>
    <child link="arm_mount"/>
    <origin xyz="0.30 0 0.35"/>
  </joint>
  <joint name="base_planar" type="planar">
    <parent link="world"/>
    <child link="base_link"/>
    <axis xyz="0 0 1"/>
  </joint>
</robot>
