<?xml version="1.0"?>
<!-- KUKA LBR iiwa 14 R820: a kinematic URDF written for amsipd (no meshes, no tool).

     Where the numbers come from: KUKA's data sheet of the LBR iiwa 14 R820 (the "LBR iiwa"
     specification, sections "Technical data" and "Axis data"):
     - the kinematics: the axes A1 and A3, A5, A7 are vertical at the zero position, A2, A4, A6
       horizontal; A2 is 360 mm above the mounting flange, A4 420 mm above A2, A6 400 mm above
       A4, the tool flange 126 mm above A6 (the data sheet's "main dimensions" figure: 360,
       420, 400, 126 mm). No offsets (ROS-Industrial's kuka_experimental file has +-0.436 mm
       in x on A2 and A4 from its meshes; the data sheet has none: tests/urdf/test_manufacturer.py).
     - the axes' senses: KUKA's, as in ROS-Industrial's lbr_iiwa_14_r820 (rtb-data ships it):
       A2 and A6 turn about +y, A4 about -y, the others about +z.
     - the limits (axis data): range A1, A3, A5 +-170 deg, A2, A4, A6 +-120 deg, A7 +-175 deg;
       speed at rated payload A1 85, A2 85, A3 100, A4 75, A5 130, A6 135, A7 135 deg/s
       (here in rad and rad/s, rad = deg pi/180, 12 digits).
     Base: base_link (the mounting flange, the root of KUKA's and ROS-Industrial's URDFs); hand
     point: tool0, the tool flange (docs/robots.md). -->
<robot name="iiwa14">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="link_7"/>
  <link name="tool0"/>
  <!-- A1: at the mounting flange; +-170 deg, 85 deg/s -->
  <joint name="joint_a1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="1.48352986420" effort="320"/>
  </joint>
  <!-- A2: 360 mm above the flange; +-120 deg, 85 deg/s -->
  <joint name="joint_a2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.36" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="1.48352986420" effort="320"/>
  </joint>
  <!-- A3: on A2's point; +-170 deg, 100 deg/s -->
  <joint name="joint_a3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="1.74532925199" effort="176"/>
  </joint>
  <!-- A4: 420 mm above A2; +-120 deg, 75 deg/s -->
  <joint name="joint_a4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.42" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="1.30899693900" effort="176"/>
  </joint>
  <!-- A5: on A4's point; +-170 deg, 130 deg/s -->
  <joint name="joint_a5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="2.26892802759" effort="110"/>
  </joint>
  <!-- A6: 400 mm above A4; +-120 deg, 135 deg/s -->
  <joint name="joint_a6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="2.35619449019" effort="40"/>
  </joint>
  <!-- A7: on A6's point; +-175 deg, 135 deg/s -->
  <joint name="joint_a7" type="revolute">
    <parent link="link_6"/>
    <child link="link_7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05432619099" upper="3.05432619099" velocity="2.35619449019" effort="40"/>
  </joint>
  <!-- the tool flange: 126 mm above A6 -->
  <joint name="joint_a7-tool0" type="fixed">
    <parent link="link_7"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.126" rpy="0 0 0"/>
  </joint>
</robot>
