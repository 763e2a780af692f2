<?xml version="1.0"?>
<!-- A seven-joint arm on a pedestal with a fixed gripper: the second robot the articulated
     trackers are tested on (a chain of nine links, where the humanoid is a tree of 29).
     Primitives only, so it needs no mesh files. Lengths in metres, angles in radians. -->
<robot name="arm7">
  <link name="base">
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.12"/></geometry>
    </visual>
  </link>
  <link name="shoulder">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
    </visual>
  </link>
  <link name="upper_arm">
    <visual>
      <origin xyz="0 0 0.18" rpy="0 0 0"/>
      <geometry><box size="0.09 0.09 0.36"/></geometry>
    </visual>
  </link>
  <link name="upper_arm_roll">
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.14"/></geometry>
    </visual>
  </link>
  <link name="forearm">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.075 0.075 0.3"/></geometry>
    </visual>
  </link>
  <link name="forearm_roll">
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
    </visual>
  </link>
  <link name="wrist">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.065 0.065 0.1"/></geometry>
    </visual>
  </link>
  <link name="flange">
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
    </visual>
  </link>
  <link name="gripper">
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.16 0.04 0.08"/></geometry>
    </visual>
  </link>

  <joint name="shoulder_pan" type="revolute">
    <parent link="base"/>
    <child link="shoulder"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="50" velocity="2"/>
  </joint>
  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="50" velocity="2"/>
  </joint>
  <joint name="upper_arm_twist" type="revolute">
    <parent link="upper_arm"/>
    <child link="upper_arm_roll"/>
    <origin xyz="0 0 0.36" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="30" velocity="2"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_roll"/>
    <child link="forearm"/>
    <origin xyz="0 0 0.14" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.2" upper="2.2" effort="30" velocity="2"/>
  </joint>
  <joint name="forearm_twist" type="revolute">
    <parent link="forearm"/>
    <child link="forearm_roll"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="20" velocity="3"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm_roll"/>
    <child link="wrist"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="1.8" effort="10" velocity="3"/>
  </joint>
  <joint name="wrist_roll" type="continuous">
    <parent link="wrist"/>
    <child link="flange"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="gripper_mount" type="fixed">
    <parent link="flange"/>
    <child link="gripper"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
  </joint>
</robot>
