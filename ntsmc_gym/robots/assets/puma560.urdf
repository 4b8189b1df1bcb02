<?xml version="1.0"?>
<robot name="puma560">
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
    <limit lower="-2.7925268031909272" upper="2.7925268031909272" effort="97.599999999999994" velocity="8"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.20000000000000001" ixy="0" ixz="0" iyy="0.20000000000000001" iyz="0" izz="0.34999999999999998"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.040000000000000001"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.78539816339744828" upper="3.9269908169872414" effort="186.40000000000001" velocity="8"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.068000000000000005 0.0060000000000000001 0.22750000000000001" rpy="0 0 0"/>
      <mass value="17.399999999999999"/>
      <inertia ixx="0.13" ixy="0" ixz="0" iyy="0.52400000000000002" iyz="0" izz="0.53900000000000003"/>
    </inertial>
    <visual>
      <origin xyz="0.21590000000000001 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.040000000000000001" length="0.43180000000000002"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.43180000000000002 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9269908169872414" upper="0.78539816339744828" effort="89.400000000000006" velocity="8"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 0.070000000000000007 0.16414999999999999" rpy="0 0 0"/>
      <mass value="4.7999999999999998"/>
      <inertia ixx="0.068500000002501005" ixy="0" ixz="0" iyy="0.015000000002500999" iyz="0" izz="0.083499999997498991"/>
    </inertial>
    <visual>
      <origin xyz="0.010149999999999999 0 0.075024999999999994" rpy="0 0.13447179528216183 0"/>
      <geometry><cylinder radius="0.040000000000000001" length="0.15141694918337245"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.020299999999999999 0 0.15004999999999999" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9198621771937625" upper="2.9670597283903604" effort="24.199999999999999" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.45080000000000003" rpy="0 0 0"/>
      <mass value="0.81999999999999995"/>
      <inertia ixx="0.0018" ixy="0" ixz="0" iyy="0.0018" iyz="0" izz="0.0012999999999999999"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.21590000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.029999999999999999" length="0.43180000000000002"/></geometry>
      <material name="orange"><color rgba="0.9 0.55 0.2 1"/></material>
    </visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.43180000000000002" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453292519943295" upper="1.7453292519943295" effort="20.100000000000001" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.34000000000000002"/>
      <inertia ixx="0.00029999999999999997" ixy="0" ixz="0" iyy="0.00029999999999999997" iyz="0" izz="0.00040000000000000002"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.029999999999999999"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.6425758103049164" upper="4.6425758103049164" effort="21.300000000000001" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.032000000000000001" rpy="0 0 0"/>
      <mass value="0.089999999999999997"/>
      <inertia ixx="0.00014999999999999999" ixy="0" ixz="0" iyy="0.00014999999999999999" iyz="0" izz="4.0000000000000003e-05"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.029999999999999999"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link6"/>
    <child link="tool"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
