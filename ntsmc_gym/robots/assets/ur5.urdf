<?xml version="1.0"?>
<robot name="ur5">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.10000000000000001" ixy="0" ixz="0" iyy="0.10000000000000001" iyz="0" izz="0.10000000000000001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.14999999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.080000000000000002" length="0.29999999999999999"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="150" velocity="3.1499999999999999"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 -0.0019300000000000016 0.063548999999999994" rpy="0 0 0"/>
      <mass value="3.7000000000000002"/>
      <inertia ixx="0.010267499999999999" ixy="0" ixz="0" iyy="0.010267499999999999" iyz="0" izz="0.0066600000000000001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.044579500000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.040000000000000001" length="0.089159000000000002"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.089159000000000002" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="150" velocity="3.1499999999999999"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="-0.21249999999999999 0 0.11336" rpy="0 0 0"/>
      <mass value="8.3930000000000007"/>
      <inertia ixx="0.0151074" ixy="0" ixz="0" iyy="0.13388583541666668" iyz="0" izz="0.13388583541666668"/>
    </inertial>
    <visual>
      <origin xyz="-0.21249999999999999 0 0" rpy="0 1.5707963267948966 3.1415926535897931"/>
      <geometry><cylinder radius="0.040000000000000001" length="0.42499999999999999"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="-0.42499999999999999 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="150" velocity="3.1499999999999999"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="-0.24224999999999999 0 0.026499999999999999" rpy="0 0 0"/>
      <mass value="2.2749999999999999"/>
      <inertia ixx="0.0023034374999999999" ixy="0" ixz="0" iyy="0.030321022265624994" iyz="0" izz="0.030321022265624994"/>
    </inertial>
    <visual>
      <origin xyz="-0.19612499999999999 0 0" rpy="0 1.5707963267948966 3.1415926535897931"/>
      <geometry><cylinder radius="0.040000000000000001" length="0.39224999999999999"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.39224999999999999 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="28" velocity="3.2000000000000002"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0 -0.01634 0.10735" rpy="0 0 0"/>
      <mass value="1.2190000000000001"/>
      <inertia ixx="0.0020799187500000001" ixy="0" ixz="0" iyy="0.0020799187500000001" iyz="0" izz="0.0012342375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.054574999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.029999999999999999" length="0.10915"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="28" velocity="3.2000000000000002"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0.01634 0.092850000000000002" rpy="0 0 0"/>
      <mass value="1.2190000000000001"/>
      <inertia ixx="0.0020799187500000001" ixy="0" ixz="0" iyy="0.0020799187500000001" iyz="0" izz="0.0012342375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.047324999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.029999999999999999" length="0.094649999999999998"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.094649999999999998" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="28" velocity="3.2000000000000002"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.081141000000000005" rpy="0 0 0"/>
      <mass value="0.18790000000000001"/>
      <inertia ixx="7.584505208333335e-05" ixy="0" ixz="0" iyy="7.584505208333335e-05" iyz="0" izz="0.00013211718749999999"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.041149999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.029999999999999999" length="0.082299999999999998"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link6"/>
    <child link="tool"/>
    <origin xyz="0 0 0.082299999999999998" rpy="0 0 0"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
