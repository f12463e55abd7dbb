<?xml version="1.0"?>
<!-- The rig's planar 2-link arm: shoulder driven (Faulhaber 2342L012 + 14:1 gearhead), elbow
     passive, a camera marker at each link end. This file is the one place of the arm's
     numbers: fmtej_controller.rig reads the link lengths, centres of mass, masses and izz
     for the controller node's default arm model and the simulator's `rig` preset, and the
     joints' damping and friction and the shoulder's effort limit for that preset's friction
     and saturation (docs/plant.md argues them); tests/test_urdf.py checks the forward
     kinematics of the joint chain against fmtej_controller.arm.
     The arm moves in the x-y plane of base_link; both joints turn about z; a link's x axis
     runs along it, so q = 0 is the arm stretched along x (the core's convention).
     Used by robot_state_publisher from robot/joint_states (both joints: the drive's shoulder
     and the vision's elbow, merged by fmtej_controller's joint_state_merger). -->
<robot name="fmtej_arm">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="base_marker"><color rgba="0 0 1 1"/></material>
  <material name="elbow_marker"><color rgba="0 1 0 1"/></material>
  <material name="tip_marker"><color rgba="1 0 0 1"/></material>

  <link name="base_link">
    <visual><geometry><cylinder radius="0.03" length="0.02"/></geometry><material name="grey"/></visual>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- torque at the joint: the controller's torque_limit_nm. Travel +-pi/2 about the
         arm's x axis: beyond it the first link's share of dy/dq1 changes sign and the
         transpose laws drive the arm towards the far branch (docs/rig.md). Speed: the
         fastest from which the braking zone stops the arm within half the travel. A lab
         sets its mechanical stops here. -->
    <limit lower="-1.5708" upper="1.5708" effort="0.5" velocity="3.0"/>
    <dynamics damping="0.01" friction="0.05"/>
  </joint>

  <link name="link1">
    <visual>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.02 0.005"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="0.25"/>
      <!-- izz about the centre of mass: the rod (0.25 * 0.4^2 / 12) plus the rotor reflected
           through the gearhead (5.7e-7 kg m^2 * 14^2) -->
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="0.003333" iyz="0" izz="0.003445053333333334"/>
    </inertial>
  </link>

  <joint name="elbow" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.4 0 0.01" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.005" friction="0"/>
  </joint>

  <link name="link2">
    <visual>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.02 0.005"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
  </link>

  <joint name="tip" type="fixed">
    <parent link="link2"/>
    <child link="tip_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip_link"/>

  <!-- Camera markers (fmtej_vision): base, elbow and tip, each its own colour. -->
  <!-- The vision node's frame (its frame_id, fmtej_base): the plane of the markers, origin on
       the shoulder axis, x along the stretched arm at q = 0 (docs/vision.md). -->
  <joint name="fmtej_base_joint" type="fixed">
    <parent link="base_link"/><child link="fmtej_base"/><origin xyz="0 0 0.03"/>
  </joint>
  <link name="fmtej_base"/>

  <joint name="base_marker_joint" type="fixed">
    <parent link="base_link"/><child link="base_marker"/><origin xyz="0 0 0.03"/>
  </joint>
  <link name="base_marker">
    <visual><geometry><sphere radius="0.012"/></geometry><material name="base_marker"/></visual>
  </link>
  <joint name="elbow_marker_joint" type="fixed">
    <parent link="link2"/><child link="elbow_marker"/><origin xyz="0 0 0.01"/>
  </joint>
  <link name="elbow_marker">
    <visual><geometry><sphere radius="0.012"/></geometry><material name="elbow_marker"/></visual>
  </link>
  <joint name="tip_marker_joint" type="fixed">
    <parent link="tip_link"/><child link="tip_marker"/><origin xyz="0 0 0.01"/>
  </joint>
  <link name="tip_marker">
    <visual><geometry><sphere radius="0.012"/></geometry><material name="tip_marker"/></visual>
  </link>
</robot>
