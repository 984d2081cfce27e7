<?xml version="1.0"?>
<!--
  OpenManipulator-X (ROBOTIS), arm joints joint1..joint4, for ilc_ros.

  Kinematic and inertial numbers: the vendor description (ROBOTIS-GIT/open_manipulator,
  jazzy, open_manipulator_description/urdf/open_manipulator_x/open_manipulator_x_arm.urdf.xacro).
  Inertias are the vendor's centre-of-mass
  tensors (the paper's Table 1 gives the same tensors moved to each proximal joint).

  Departures from the vendor file, and why:
    * no visuals/collisions: dynamics only, no mesh packages needed;
    * gripper_left_joint / gripper_right_joint are FIXED at zero (their 1 g links kept,
      so the moving mass stays 0.514937 kg): the paper controls the 4 arm joints;
    * effort="4.1": XM430-W350 stall torque at 12 V (the vendor's 1000 is a placeholder);
    * no <dynamics damping>: the vendor's 0.1 is a placeholder, not an identification;
      joint friction is a plant parameter in ilc_ros configs instead.
  joint1 origin z = 0.0 (jazzy); humble's 0.017 does not change M(q) or g(q).
-->
<robot name="open_manipulator_x">

  <link name="world"/>

  <joint name="world_fixed" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="link1"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="3.0876154e-04 0.0000000e+00 -1.2176461e-04" rpy="0 0 0"/>
      <mass value="7.9119962e-02"/>
      <inertia ixx="1.2505234e-05" ixy="0.0" ixz="-1.7855208e-07"
               iyy="2.1898364e-05" iyz="0.0"
               izz="1.9267361e-05"/>
    </inertial>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.012 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit velocity="4.8" effort="4.1" lower="-3.141592653589793" upper="3.141592653589793"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="-3.0184870e-04 5.4043684e-04 0.047433464" rpy="0 0 0"/>
      <mass value="9.8406837e-02"/>
      <inertia ixx="3.4543422e-05" ixy="-1.6031095e-08" ixz="-3.8375155e-07"
               iyy="3.2689329e-05" iyz="2.8511935e-08"
               izz="1.8850320e-05"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.0 0.0 0.0595" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="4.8" effort="4.1" lower="-1.5" upper="1.5"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="1.0308393e-02 3.7743363e-04 1.0170197e-01" rpy="0 0 0"/>
      <mass value="1.3850917e-01"/>
      <inertia ixx="3.3055381e-04" ixy="-9.7940978e-08" ixz="-3.8505711e-05"
               iyy="3.4290447e-04" iyz="-1.5717516e-06"
               izz="6.0346498e-05"/>
    </inertial>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.024 0 0.128" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="4.8" effort="4.1" lower="-1.5" upper="1.4"/>
  </joint>

  <link name="link4">
    <inertial>
      <origin xyz="9.0909590e-02 3.8929816e-04 2.2413279e-04" rpy="0 0 0"/>
      <mass value="1.3274562e-01"/>
      <inertia ixx="3.0654178e-05" ixy="-1.2764155e-06" ixz="-2.6874417e-07"
               iyy="2.4230292e-04" iyz="1.1559550e-08"
               izz="2.5155057e-04"/>
    </inertial>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.124 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="4.8" effort="4.1" lower="-1.7" upper="1.97"/>
  </joint>

  <link name="link5">
    <inertial>
      <origin xyz="4.4206755e-02 3.6839985e-07 8.9142216e-03" rpy="0 0 0"/>
      <mass value="1.4327573e-01"/>
      <inertia ixx="8.0870749e-05" ixy="0.0" ixz="-1.0157896e-06"
               iyy="7.5980465e-05" iyz="0.0"
               izz="9.3127351e-05"/>
    </inertial>
  </link>

  <!-- vendor: prismatic, axis 0 1 0, limits -0.011..0.02 m (humble: -0.010..0.019); FIXED here -->
  <joint name="gripper_left_joint" type="fixed">
    <parent link="link5"/>
    <child link="gripper_left_link"/>
    <origin xyz="0.0817 0.021 0.0" rpy="0 0 0"/>
  </joint>

  <link name="gripper_left_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0e-03"/>
      <inertia ixx="1.0e-06" ixy="0.0" ixz="0.0"
               iyy="1.0e-06" iyz="0.0"
               izz="1.0e-06"/>
    </inertial>
  </link>

  <!-- vendor: prismatic, axis 0 -1 0, mimic gripper_left_joint multiplier 1; FIXED here -->
  <joint name="gripper_right_joint" type="fixed">
    <parent link="link5"/>
    <child link="gripper_right_link"/>
    <origin xyz="0.0817 -0.021 0" rpy="0 0 0"/>
  </joint>

  <link name="gripper_right_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0e-03"/>
      <inertia ixx="1.0e-06" ixy="0.0" ixz="0.0"
               iyy="1.0e-06" iyz="0.0"
               izz="1.0e-06"/>
    </inertial>
  </link>

  <joint name="end_effector_joint" type="fixed">
    <parent link="link5"/>
    <child link="end_effector_link"/>
    <origin xyz="0.126 0.0 0.0" rpy="0 0 0"/>
  </joint>

  <link name="end_effector_link"/>

</robot>
