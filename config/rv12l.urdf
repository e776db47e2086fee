<?xml version="1.0"?>
<!--
  Reis RV12L arc-welding arm: the default robot of rv12l_dynamics.

  Built from shared/docs/rv12l-model.md. The source paper (Liu et al., 2002) publishes no
  kinematic or inertial parameters, and no public data sheet of an "RV12L" was found, so
  every number below is reconstructed. Provenance, per the model notes:
    kinematics (joint origins and axes)   FITTED to the paper's joint vectors of example
                                          3.3.2 (both reach the start pose within 0.22 mm)
    joint speed limits                    PUBLIC data of similar Reis arms (RV6L, RV10-6)
    joint position limits                 ESTIMATED (RoboDK Reis template, signs unknown)
    effort limits                         ESTIMATED (static gravity torques with a 12 kg
                                          torch plus a dynamic margin)
    masses, centres of mass, inertias     ESTIMATED (arm ~246 kg, cf. Reis RV10-6 235 kg)
  The torch (12 kg) is NOT in this file: it is a payload parameter of the package, since
  users change torches. Load your own robot's URDF for anything but the paper's examples.

  Every link frame is parallel to base_link at q = 0 (arm stretched vertically).
  Units: metres, radians, kilograms, kg m^2, N m, rad/s.
-->
<robot name="rv12l">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="70"/>
      <inertia ixx="2.0" ixy="0" ixz="0" iyy="2.0" iyz="0" izz="2.5"/>
    </inertial>
  </link>
  <link name="link_1">
    <inertial>
      <origin xyz="-0.05 0 0.533" rpy="0 0 0"/>
      <mass value="75"/>
      <inertia ixx="2.7" ixy="0" ixz="0" iyy="2.7" iyz="0" izz="2.3"/>
    </inertial>
  </link>
  <link name="link_2">
    <inertial>
      <origin xyz="0 0 0.343" rpy="0 0 0"/>
      <mass value="45"/>
      <inertia ixx="2.9" ixy="0" ixz="0" iyy="2.9" iyz="0" izz="0.38"/>
    </inertial>
  </link>
  <link name="link_3">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="35"/>
      <inertia ixx="0.58" ixy="0" ixz="0" iyy="0.58" iyz="0" izz="0.45"/>
    </inertial>
  </link>
  <link name="link_4">
    <inertial>
      <origin xyz="0 0 0.328" rpy="0 0 0"/>
      <mass value="14"/>
      <inertia ixx="0.31" ixy="0" ixz="0" iyy="0.31" iyz="0" izz="0.045"/>
    </inertial>
  </link>
  <link name="link_5">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/>
    </inertial>
  </link>
  <link name="link_6">
    <inertial>
      <origin xyz="0 0 0.113" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.003"/>
    </inertial>
  </link>
  <link name="tool0"/>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- -179.5 .. 179.5 deg -->
    <limit lower="-3.132866" upper="3.132866" velocity="2.4" effort="600"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.783" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- -70 .. 145 deg -->
    <limit lower="-1.221730" upper="2.530727" velocity="2.4" effort="1200"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.703" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <!-- -150 .. 120 deg -->
    <limit lower="-2.617994" upper="2.094395" velocity="2.4" effort="450"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- -200 .. 200 deg -->
    <limit lower="-3.490659" upper="3.490659" velocity="4.6" effort="70"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.608" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <!-- -123 .. 123 deg -->
    <limit lower="-2.146755" upper="2.146755" velocity="4.6" effort="70"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- -360 .. 360 deg -->
    <limit lower="-6.283185" upper="6.283185" velocity="6.8" effort="35"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.133" rpy="0 0 3.141592653589793"/>
  </joint>
</robot>
