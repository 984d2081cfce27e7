<?xml version="1.0"?>
<!--
  A 2-DOF planar arm for ilc_ros tests: shoulder and elbow, both revolute about y, so the
  arm moves in the x-z plane against gravity (-z). Two uniform 0.3 m aluminium-like rods
  with a 0.2 kg motor lumped at the elbow. Not a real robot: it exists to show the core
  is not tied to the OpenManipulator-X (other joint names, other n).
-->
<robot name="two_link">
  <link name="world"/>
  <joint name="base_fixed" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
  <link name="base">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="10.0" velocity="5.0"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <!-- 0.4 kg rod of 0.3 m along x plus a 0.2 kg elbow motor at x = 0.3: COM 0.2 m,
           I_yy about the COM = 0.4 (0.09 / 12 + 0.05^2) + 0.2 * 0.1^2 = 6e-3 kg m^2 -->
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="2.0e-5" ixy="0" ixz="0" iyy="6.0e-3" iyz="0" izz="6.0e-3"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="10.0" velocity="5.0"/>
  </joint>
  <link name="forearm">
    <inertial>
      <!-- 0.3 kg uniform rod of 0.3 m: I = m L^2 / 12 about its centre -->
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="1.0e-5" ixy="0" ixz="0" iyy="2.25e-3" iyz="0" izz="2.25e-3"/>
    </inertial>
  </link>

  <joint name="tool_fixed" type="fixed">
    <parent link="forearm"/>
    <child link="tool"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
