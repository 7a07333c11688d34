<?xml version="1.0"?>
<!--
  Two-link planar arm with geared motors: the arm of the arm_sqp course report (its eq. 8 and
  Table I), which is the arm of Siciliano, Sciavicco, Villani, Oriolo, "Robotics: Modelling,
  Planning and Control" (2010), section 7.3.2.

  Physical parameters
    link lengths            a1 = a2 = 1 m
    centres of mass         l1 = l2 = 0.5 m from the joint axis (the report's l1, l2)
    link masses             m_l1 = m_l2 = 50 kg, inertias about their centres I_l1 = I_l2 = 10 kg m^2
    motor masses            m_m1 = m_m2 = 5 kg (motor 2 sits at the elbow, carried by link 1)
    rotor inertias          I_m1 = I_m2 = 0.01 kg m^2, gear ratios k_r1 = k_r2 = 100
    gravity                 9.81 m/s^2 along world -z

  The arm moves in the world x-z plane.  Both joints turn about -y, so that q = 0 points the arm
  along +x and q1 = pi/2 points it straight up (+z), as in the report:
    end effector = [a1 cos q1 + a2 cos(q1+q2),  a1 sin q1 + a2 sin(q1+q2)]   (world x, z)

  How the rotor terms of Table I are represented
  ================================================
  Siciliano's inertia matrix is
    b11 = I_l1 + m_l1 l1^2 + k_r1^2 I_m1 + I_l2 + m_m2 a1^2 + I_m2 + m_l2 (a1^2 + l2^2 + 2 a1 l2 cos q2)
    b12 = I_l2 + m_l2 (l2^2 + a1 l2 cos q2) + k_r2 I_m2
    b22 = I_l2 + m_l2 l2^2 + k_r2^2 I_m2
  A rigid-body model plus a diagonal "armature" (reflected rotor inertia, Pinocchio's
  model.armature) only adds to the diagonal of B, but b12 holds the gyroscopic coupling
  k_r2 I_m2 = 1 kg m^2 of rotor 2.  It is represented exactly by lumping inertia between links:
    link2:  I_zz = I_l2 + k_r2 I_m2 = 11      (puts +1 into b11, b12 and b22)
    link1:  I_zz = I_l1 - k_r2 I_m2 =  9      (takes the +1 back out of b11)
    armature joint2 = k_r2^2 I_m2 - k_r2 I_m2 = 99   (b22 = 11 + 12.5 + 99 = 122.5)
    armature joint1 = k_r1^2 I_m1              = 100
    motor2 (fixed to link1 at the elbow): 5 kg point mass plus I_m2 = 0.01 about the joint axis
  Then b1 = 9 + 12.5 + 5 + 0.01 + 11 + 62.5 + 100 = 200.01, b2 = 2 m_l2 a1 l2 = 50,
  b3 = 11 + 12.5 = 23.5, b4 = m_l2 a1 l2 = 25, b5 = 122.5, c1 = m_l2 a1 l2 = +25,
  g1 = (m_l1 l1 + m_m2 a1 + m_l2 a1) g = 784.8, g2 = m_l2 l2 g = 245.25.
  (Table I rounds b1 to 200.0 and g2 to 245.3 and prints c1 = -25; see arm_sqp.LagrangianArm.)
  Motor 1 sits on the fixed base: its mass does not move, and its rotor only adds k_r1^2 I_m1.

  The armature travels with this file: URDF has no tag for it, so each joint carries an
  <armature value="..."/> element (kg m^2, reflected rotor inertia about the joint axis) that
  arm_sqp reads; other URDF parsers ignore it.  A user URDF may carry the same element, or pass
  armature= to arm_sqp.Arm.from_urdf.

  Joint limits: |dq| <= 3 pi / 2 rad/s and |tau| <= 1000 Nm as in the report.  The report leaves
  the joint angles unbounded (the goal is pi/2 itself, not modulo 2 pi); URDF revolute joints
  need position limits, so they are set to +-10 pi rad, wide enough never to be active.
-->
<robot name="two_link_arm">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1.0"/></material>
  <material name="link1_orange"><color rgba="0.95 0.45 0.10 1.0"/></material>
  <material name="link2_blue"><color rgba="0.10 0.40 0.90 1.0"/></material>
  <material name="motor_dark"><color rgba="0.15 0.15 0.15 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.1"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-31.41592653589793" upper="31.41592653589793" velocity="4.71238898038469" effort="1000.0"/>
    <armature value="100.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="50.0"/>
      <!-- only the axis inertia (about y) matters for planar motion; the others are
           those of a slender rod, kept positive for a valid body -->
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="9.0" iyz="0" izz="9.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.08 0.08"/></geometry>
      <material name="link1_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
      <material name="motor_dark"/>
    </visual>
  </link>

  <joint name="motor2_mount" type="fixed">
    <parent link="link1"/>
    <child link="motor2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="motor2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="motor_dark"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-31.41592653589793" upper="31.41592653589793" velocity="4.71238898038469" effort="1000.0"/>
    <armature value="99.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="50.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="11.0" iyz="0" izz="11.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.06 0.06"/></geometry>
      <material name="link2_blue"/>
    </visual>
  </link>

  <joint name="ee_fixed" type="fixed">
    <parent link="link2"/>
    <child link="ee"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="ee">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="motor_dark"/>
    </visual>
  </link>
</robot>
