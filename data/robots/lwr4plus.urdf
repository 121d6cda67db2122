<?xml version="1.0"?>
<!--
  KUKA LWR4+ kinematic model, written from the standard Denavit-Hartenberg table of
  docs/method.md section 7 (all a_i = 0):
      d     = [0.31, 0, 0.4, 0, 0.39, 0, 0]                      (m)
      alpha = [pi/2, -pi/2, -pi/2, pi/2, pi/2, -pi/2, 0]         (rad)
  Standard DH gives link i the transform Rz(q_i) Tz(d_i) Rx(alpha_i). In URDF the rotation of a
  joint comes after its fixed origin, so joint i+1 carries the fixed part Tz(d_i) Rx(alpha_i) of
  link i as its <origin>, and joint 1 sits at the base origin. Link frame link_i is therefore DH
  frame i-1 rotated by q_i about its z axis.
  Frames: flange 0.078 m beyond the wrist centre along the last axis; tool 0.010 m beyond the
  flange (the paper's q0 -> p0 pair is matched to 1 mm by this tool point; motion/robot.py can
  override the tool offset).
  Limits: published ranges +-170 deg (A1, A3, A5, A7), +-120 deg (A2, A4, A6); maximum speeds
  110, 110, 128, 128, 204, 184, 184 deg/s. Effort values are the published torque limits
  (176, 176, 100, 100, 100, 38, 38 N m); the project's model is kinematic and does not use them.
  Link geometry: each <collision> cylinder is read by motion/robot.py as a capsule (the cylinder's
  axis is the capsule's segment, same radius): a slightly larger, conservative envelope of the arm.
  Spheres are capsules of zero length. Radii 0.07/0.065/0.06 m follow the real arm's size.
-->
<robot name="lwr4plus">
  <material name="orange"><color rgba="1.0 0.45 0.0 1.0"/></material>
  <material name="grey"><color rgba="0.6 0.6 0.6 1.0"/></material>

  <link name="base_link">
    <visual><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.07" length="0.11"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.07" length="0.11"/></geometry></collision>
  </link>

  <!-- A1: base column up to the shoulder (d1 = 0.31 along z) -->
  <joint name="a1" type="revolute">
    <parent link="base_link"/><child link="link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.9198621771937625" effort="176"/>
  </joint>
  <link name="link_1">
    <visual><origin xyz="0 0 0.21"/><geometry><cylinder radius="0.07" length="0.2"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0 0.21"/><geometry><cylinder radius="0.07" length="0.2"/></geometry></collision>
  </link>

  <!-- A2: shoulder. origin = Tz(d1) Rx(alpha1) -->
  <joint name="a2" type="revolute">
    <parent link="link_1"/><child link="link_2"/>
    <origin xyz="0 0 0.31" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.9198621771937625" effort="176"/>
  </joint>
  <link name="link_2">
    <!-- first half of the upper arm: it runs along +y of this frame (the next joint's z) -->
    <visual><origin xyz="0 0.1 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.2"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0.1 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.07" length="0.2"/></geometry></collision>
  </link>

  <!-- A3: origin = Tz(d2) Rx(alpha2) = Rx(-pi/2) -->
  <joint name="a3" type="revolute">
    <parent link="link_2"/><child link="link_3"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.234021442552742" effort="100"/>
  </joint>
  <link name="link_3">
    <visual><origin xyz="0 0 0.3"/><geometry><cylinder radius="0.07" length="0.2"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0 0.3"/><geometry><cylinder radius="0.07" length="0.2"/></geometry></collision>
  </link>

  <!-- A4: elbow. origin = Tz(d3) Rx(alpha3) -->
  <joint name="a4" type="revolute">
    <parent link="link_3"/><child link="link_4"/>
    <origin xyz="0 0 0.4" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.234021442552742" effort="100"/>
  </joint>
  <link name="link_4">
    <!-- first half of the forearm: it runs along -y of this frame (the next joint's z) -->
    <visual><origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.065" length="0.2"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.065" length="0.2"/></geometry></collision>
  </link>

  <!-- A5: origin = Tz(d4) Rx(alpha4) = Rx(pi/2) -->
  <joint name="a5" type="revolute">
    <parent link="link_4"/><child link="link_5"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.560471674068432" effort="100"/>
  </joint>
  <link name="link_5">
    <visual><origin xyz="0 0 0.295"/><geometry><cylinder radius="0.065" length="0.19"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0 0.295"/><geometry><cylinder radius="0.065" length="0.19"/></geometry></collision>
  </link>

  <!-- A6: wrist centre. origin = Tz(d5) Rx(alpha5) -->
  <joint name="a6" type="revolute">
    <parent link="link_5"/><child link="link_6"/>
    <origin xyz="0 0 0.39" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="3.211405823669566" effort="38"/>
  </joint>
  <link name="link_6">
    <visual><geometry><sphere radius="0.06"/></geometry><material name="orange"/></visual>
    <collision><geometry><sphere radius="0.06"/></geometry></collision>
  </link>

  <!-- A7: origin = Tz(d6) Rx(alpha6) = Rx(-pi/2) -->
  <joint name="a7" type="revolute">
    <parent link="link_6"/><child link="link_7"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.211405823669566" effort="38"/>
  </joint>
  <link name="link_7">
    <!-- flange housing: the capsule's end cap reaches the flange face on the axis, not beyond -->
    <visual><origin xyz="0 0 0.019"/><geometry><cylinder radius="0.04" length="0.038"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.019"/><geometry><cylinder radius="0.04" length="0.038"/></geometry></collision>
  </link>

  <!-- flange: Tz(d7) Rx(alpha7) = identity, then 0.078 m along the last axis -->
  <joint name="flange_joint" type="fixed">
    <parent link="link_7"/><child link="flange"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>

  <!-- tool point: 0.010 m beyond the flange (the paper's simulations) -->
  <joint name="tool_joint" type="fixed">
    <parent link="flange"/><child link="tool"/>
    <origin xyz="0 0 0.010" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
