<?xml version="1.0"?>
<!-- Franka Emika Panda: a kinematic URDF written for amsipd (no meshes, no gripper).

     Where the numbers come from:
     - the joints' origins (xyz m, rpy rad): Franka's published kinematics, the Panda's
       Denavit-Hartenberg table (Craig's convention) in "Robot and interface specifications"
       (frankaemika.github.io/docs/control_parameters.html): d1 = 0.333, d3 = 0.316,
       a4 = 0.0825, a5 = -0.0825, d5 = 0.384, a7 = 0.088 m, flange d_F = 0.107 m, alpha =
       (0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2); written as franka_description's
       panda_arm.xacro writes them (a joint origin per DH row: xyz = (a, -d sin alpha,
       d cos alpha), rpy = (alpha, 0, 0)), so that the link frames are Franka's.
     - the limits: the same page's table of joint limits: q_max = (2.8973, 1.7628, 2.8973,
       -0.0698, 2.8973, 3.7525, 2.8973) rad, q_min = (-2.8973, -1.7628, -2.8973, -3.0718,
       -2.8973, -0.0175, -2.8973) rad, qdot_max = (2.1750 x 4, 2.6100 x 3) rad/s; effort
       (87 x 4, 12 x 3) N m.
     Base: panda_link0 (the mounting flange, the root of Franka's URDF); hand point:
     panda_link8, the arm's flange (docs/robots.md). Checked against the Panda URDF that
     example-robot-data ships (tests/urdf/test_manufacturer.py). -->
<robot name="panda">
  <link name="panda_link0"/>
  <link name="panda_link1"/>
  <link name="panda_link2"/>
  <link name="panda_link3"/>
  <link name="panda_link4"/>
  <link name="panda_link5"/>
  <link name="panda_link6"/>
  <link name="panda_link7"/>
  <link name="panda_link8"/>
  <!-- DH row 1: d1 = 0.333, alpha = 0 -->
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.1750" effort="87"/>
  </joint>
  <!-- DH row 2: alpha = -pi/2 -->
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.1750" effort="87"/>
  </joint>
  <!-- DH row 3: d3 = 0.316, alpha = pi/2 -->
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.1750" effort="87"/>
  </joint>
  <!-- DH row 4: a4 = 0.0825, alpha = pi/2 -->
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.1750" effort="87"/>
  </joint>
  <!-- DH row 5: a5 = -0.0825, d5 = 0.384, alpha = -pi/2 -->
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.6100" effort="12"/>
  </joint>
  <!-- DH row 6: alpha = pi/2 -->
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.6100" effort="12"/>
  </joint>
  <!-- DH row 7: a7 = 0.088, alpha = pi/2 -->
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.6100" effort="12"/>
  </joint>
  <!-- the flange: d_F = 0.107 -->
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
</robot>
