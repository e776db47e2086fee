<?xml version="1.0"?>
<!--
  A UR5e-like arm in a small cell: the second robot of the dynamics tests (not the RV12L).

  Where the numbers come from:
    joint origins (xyz, rpy)   the nominal UR5e DH parameters of Universal Robots' public
                               "DH parameters for calculations of kinematics and dynamics"
                               page (d1 0.1625, a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997,
                               d6 0.0996 m), laid out as UniversalRobots/
                               Universal_Robots_ROS2_Description's ur_macro.xacro does
                               (config/ur5e/default_kinematics.yaml): base_link_inertia turned
                               by pi, rpy joint origins, flange and tool0 with rpy.
    masses, COMs, inertias     config/ur5e/physical_parameters.yaml of the same repository
                               (COM in link frames, inertial rpy, full tensors).
    limits                     UR5e data sheet: +-360 deg (elbow +-180 deg), 150 / 28 N m,
                               180 deg/s. All joints are revolute: RobotModel rejects continuous.
  Added for the tests, not UR data: a tilted mount of base_link on the world root, a
  gripper on tool0 with a prismatic finger (off the chain: locked at zero, its mass rides on
  wrist_3_link), and a one-axis positioner on the world (off the chain: ignored).
  Units: metres, radians, kilograms, kg m^2, N m, rad/s.
-->
<robot name="ur5e_like">
  <link name="world"/>
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443333156" ixy="0" ixz="0" iyy="0.00443333156" iyz="0" izz="0.0072"/>
    </inertial>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 -0.00193 -0.02561" rpy="1.570796326794897 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.00700210" ixy="0.00000073" ixz="-0.00001053" iyy="0.00648091" iyz="0.00049994" izz="0.00657286"/>
    </inertial>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0 0.11336" rpy="0 0 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.01505885" ixy="-0.00005400" ixz="0.00000563" iyy="0.33388086" iyz="-0.00000181" izz="0.33247207"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.2422 0 0.0265" rpy="0 0 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.00399632" ixy="-0.00001365" ixz="0.00137272" iyy="0.07879254" iyz="-0.00000660" izz="0.07848510"/>
    </inertial>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 -0.01634 -0.0018" rpy="1.570796326794897 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.00165491" ixy="-0.00000282" ixz="-0.00000438" iyy="0.00135962" iyz="0.00010157" izz="0.00126279"/>
    </inertial>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0.01634 -0.0018" rpy="-1.570796326794897 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.00135617" ixy="-0.00000274" ixz="0.00000444" iyy="0.00127827" iyz="-0.00005048" izz="0.00096614"/>
    </inertial>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 -0.001159" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.00018694" ixy="0.00000006" ixz="-0.00000017" iyy="0.00018908" iyz="-0.00000092" izz="0.00025756"/>
    </inertial>
  </link>
  <link name="flange"/>
  <link name="tool0"/>
  <link name="gripper_body">
    <inertial>
      <origin xyz="0.005 0 0.04" rpy="0 0.3 0"/>
      <mass value="0.9"/>
      <inertia ixx="0.00096" ixy="0" ixz="0" iyy="0.00096" iyz="0" izz="0.0008"/>
    </inertial>
  </link>
  <link name="finger_left">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.08"/>
      <inertia ixx="0.00002" ixy="0" ixz="0" iyy="0.00002" iyz="0" izz="0.000005"/>
    </inertial>
  </link>
  <link name="positioner_base"/>
  <link name="positioner_table">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="50"/>
      <inertia ixx="2.0" ixy="0" ixz="0" iyy="2.0" iyz="0" izz="3.5"/>
    </inertial>
  </link>

  <!-- Tilted mount: exercises gravity given in base_link's frame, not the world's. -->
  <joint name="mount_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.4 -0.3 0.9" rpy="0.3 -0.2 1.1"/>
  </joint>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="150"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="150"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.141592653589793" effort="150"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 -2.044881182297852e-11" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0996 -2.042830148012698e-11" rpy="1.570796326589793 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="28"/>
  </joint>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>

  <!-- Off the chain, below the tool: locked at zero, lumped onto wrist_3_link. -->
  <joint name="tool0-gripper" type="fixed">
    <parent link="tool0"/>
    <child link="gripper_body"/>
    <origin xyz="0 0 0.01" rpy="0 0 0.7853981633974483"/>
  </joint>
  <joint name="finger_left_joint" type="prismatic">
    <parent link="gripper_body"/>
    <child link="finger_left"/>
    <origin xyz="0.03 0 0.09" rpy="0 0 0.2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.02" upper="0.04" velocity="0.1" effort="40"/>
  </joint>

  <!-- Off the chain, beside the arm: ignored. -->
  <joint name="positioner_mount" type="fixed">
    <parent link="world"/>
    <child link="positioner_base"/>
    <origin xyz="1.2 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="positioner_joint" type="revolute">
    <parent link="positioner_base"/>
    <child link="positioner_table"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" velocity="1.0" effort="500"/>
  </joint>
</robot>
