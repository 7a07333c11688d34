<?xml version="1.0"?>
<!-- A 3-link planar arm (joints about y, hanging along -z: q = 0 is a rest state with zero
     gravity torque). The same arm as tests/test_arms.py's three_link_urdf(); used by the
     examples, benchmarks and tests as "a simple arm that is not the report's". -->
<robot name="three_link">
  <link name="base">
    <inertial>
      <origin xyz="0 0 -0.05"/>
      <mass value="1.0"/>
      <inertia ixx="0.0008333333333333335" ixy="0" ixz="0" iyy="0.0008333333333333335" iyz="0" izz="0.0001"/>
    </inertial>
    <visual><origin xyz="0 0 -0.05"/>
      <geometry><cylinder radius="0.02" length="0.1"/></geometry></visual>
  </link>
  <link name="l1">
    <inertial>
      <origin xyz="0 0 -0.25"/>
      <mass value="2.0"/>
      <inertia ixx="0.041666666666666664" ixy="0" ixz="0" iyy="0.041666666666666664" iyz="0" izz="0.0001"/>
    </inertial>
    <visual><origin xyz="0 0 -0.25"/>
      <geometry><cylinder radius="0.02" length="0.5"/></geometry></visual>
  </link>
  <link name="l2">
    <inertial>
      <origin xyz="0 0 -0.2"/>
      <mass value="1.5"/>
      <inertia ixx="0.020000000000000004" ixy="0" ixz="0" iyy="0.020000000000000004" iyz="0" izz="0.0001"/>
    </inertial>
    <visual><origin xyz="0 0 -0.2"/>
      <geometry><cylinder radius="0.02" length="0.4"/></geometry></visual>
  </link>
  <link name="l3">
    <inertial>
      <origin xyz="0 0 -0.15"/>
      <mass value="1.0"/>
      <inertia ixx="0.0075" ixy="0" ixz="0" iyy="0.0075" iyz="0" izz="0.0001"/>
    </inertial>
    <visual><origin xyz="0 0 -0.15"/>
      <geometry><cylinder radius="0.02" length="0.3"/></geometry></visual>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.5" velocity="3.0" effort="60.0"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 -0.5"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.5" velocity="3.0" effort="60.0"/>
    <armature value="0.05"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 -0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.5" velocity="3.0" effort="60.0"/>
  </joint>
  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="l3"/><child link="tool"/><origin xyz="0 0 -0.3"/>
  </joint>
</robot>
