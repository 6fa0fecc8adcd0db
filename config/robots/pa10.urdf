<?xml version="1.0"?>
<!-- Mitsubishi PA10-7C as a kinematic URDF: the standard DH table of config/robots/pa10.yaml
     (docs/spec.md, "The PA10": alpha = (-90, 90, -90, 90, -90, 90, 0) deg, a = 0,
     d = (0.317, 0, 0.45, 0, 0.48, 0, 0.07) m; limits +-(177, 91, 174, 137, 255, 165, 255) deg),
     written as URDF joints: joint k turns about z of its frame, and its origin is the fixed part
     Tz(d) Tx(a) Rx(alpha) of DH row k-1 (joint S1: the base itself). Link k+1 is at the origin
     of DH frame k, link "hand" at frame 7 (the hand point). Velocity limits: the conservative
     defaults of pa10.yaml (1.0 rad/s S1-E1, 2.0 rad/s E2-W2; not published reliably).
     No meshes: a kinematic description for viewers, simulators and amsipd (docs/robots.md). -->
<robot name="pa10">
  <link name="base_link"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="link5"/>
  <link name="link6"/>
  <link name="link7"/>
  <link name="hand"/>
  <!-- S1: S1 at the base; limits +-177 deg, 1.0 rad/s -->
  <joint name="S1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0892327760299634" upper="3.0892327760299634" velocity="1.0" effort="0"/>
  </joint>
  <!-- S2: DH row 1: d = 0.317 m, alpha = -90 deg; limits +-91 deg, 1.0 rad/s -->
  <joint name="S2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.317" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5882496193148399" upper="1.5882496193148399" velocity="1.0" effort="0"/>
  </joint>
  <!-- S3: DH row 2: d = 0 m, alpha = 90 deg; limits +-174 deg, 1.0 rad/s -->
  <joint name="S3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.036872898470133" upper="3.036872898470133" velocity="1.0" effort="0"/>
  </joint>
  <!-- E1: DH row 3: d = 0.45 m, alpha = -90 deg; limits +-137 deg, 1.0 rad/s -->
  <joint name="E1" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0.45" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.3911010752322315" upper="2.3911010752322315" velocity="1.0" effort="0"/>
  </joint>
  <!-- E2: DH row 4: d = 0 m, alpha = 90 deg; limits +-255 deg, 2.0 rad/s -->
  <joint name="E2" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.4505895925855405" upper="4.4505895925855405" velocity="2.0" effort="0"/>
  </joint>
  <!-- W1: DH row 5: d = 0.48 m, alpha = -90 deg; limits +-165 deg, 2.0 rad/s -->
  <joint name="W1" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.48" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8797932657906435" upper="2.8797932657906435" velocity="2.0" effort="0"/>
  </joint>
  <!-- W2: DH row 6: d = 0 m, alpha = 90 deg; limits +-255 deg, 2.0 rad/s -->
  <joint name="W2" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.4505895925855405" upper="4.4505895925855405" velocity="2.0" effort="0"/>
  </joint>
  <!-- the hand point: DH row 7, d = 0.07 m -->
  <joint name="hand_joint" type="fixed">
    <parent link="link7"/>
    <child link="hand"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
  </joint>
</robot>
