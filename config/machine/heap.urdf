<?xml version="1.0"?>
<!--
  HEAP-like excavator (Menzi Muck M545, 12 t), flattened URDF (no xacro). drystone's machine model.

  Frames (REP-103): x forward, y left, z up. `base` is the undercarriage frame on the ground under the
  slew axis. Every pitch joint turns about its frame's +y axis, so a positive angle pitches the
  child's x axis DOWN (boom/dipper/grapple "curl"). Joint names are those of
  model/include/drystone/model/joints.hpp; the loader (model/src/machine_model.cpp) checks them.

  Limits: from the public HEAP figures (leggedrobotics/rsl_heap, see shared docs/engineering.md):
    cabin_slew continuous 1.047 rad/s; boom -1.34..0.44 rad; dipper 0.58..2.78 rad;
    telescope 0..1.8 m; grapple_pitch -0.35..2.28 rad; grapple_roll +-0.698 rad;
    grapple_yaw continuous 0.898 rad/s.
  Joint rates from cylinder speeds: a cylinder moving at v with an effective lever arm r (the
  perpendicular distance of the cylinder line from the joint axis, mid-stroke) turns the joint at
  about v / r:
    boom     0.132 m/s / 0.35 m  ~= 0.38 rad/s
    dipper   0.371 m/s / 0.60 m  ~= 0.62 rad/s
    pitch    0.398 m/s / 0.35 m  ~= 1.14 rad/s
    telescope: the cylinder is the joint, 0.755 m/s.
    roll: no public figure; 0.5 rad/s assumed (small tilt cylinders).
  Acceleration limits and hydraulic lag time constants are not URDF: they live in
  heap_dynamics.yaml beside this file and are read by the same loader.

  Masses from the HEAP figures: cabin 4400 kg, boom 1400 kg, dipper 1222 kg, telescope 526 kg; the
  undercarriage takes the rest of 12 t with the grapple (~830 kg with rotator and jaws).

  Link lengths (M545-like): boom 3.6 m, dipper 2.2 m + telescope 0..1.8 m, grapple ~1.5 m from the
  pitch axis to the jaw tips: closing-centre reach ~9 m from the slew axis, lift height ~9 m (paper 3.1).

  Collision elements are coarse boxes/cylinders per link: the planner's and perception's
  self-model. The grapple's jaws are two prismatic joints (jaw_left/jaw_right, each the half
  opening along +-y of the grapple frame); the opening is the gap between their inner faces,
  0..1.6 m.

  Grapple frame (link `grapple`): origin at the jaw closing centre (midway between the jaws' inner
  faces, half-way down the jaw depth), z along the approach direction (from the rotator towards the
  jaw tips), y across the jaws (the left jaw's inner face at y = +opening/2), x = y cross z (along
  the jaw width).

  Sensors: two VLP-16 mounts on the front edge of the cabin roof, mounted orthogonally (paper
  Fig. 2g): lidar_left horizontal (spin axis = cabin z), lidar_right with its spin axis along the
  cabin's forward x axis (a vertical scan fan that sweeps the ground as the cabin slews). A VLP-16
  frame has z along the spin axis and x at azimuth 0.
-->
<robot name="heap">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.6" rpy="0 0 0"/>
      <mass value="3650"/>
      <inertia ixx="2600" ixy="0" ixz="0" iyy="5200" iyz="0" izz="6800"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.6" rpy="0 0 0"/>
      <geometry><box size="3.6 2.4 1.0"/></geometry>
    </collision>
  </link>

  <joint name="cabin_slew" type="continuous">
    <parent link="base"/>
    <child link="cabin"/>
    <origin xyz="0 0 1.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="60000" velocity="1.047"/>
  </joint>

  <link name="cabin">
    <inertial>
      <origin xyz="-0.6 0.1 0.7" rpy="0 0 0"/>
      <mass value="4400"/>
      <inertia ixx="2900" ixy="0" ixz="0" iyy="4100" iyz="0" izz="4600"/>
    </inertial>
    <!-- operator cab, left of the boom -->
    <collision>
      <origin xyz="-0.45 0.55 0.95" rpy="0 0 0"/>
      <geometry><box size="2.3 1.5 1.9"/></geometry>
    </collision>
    <!-- engine housing and counterweight, right rear -->
    <collision>
      <origin xyz="-1.0 -0.55 0.6" rpy="0 0 0"/>
      <geometry><box size="2.0 1.0 1.2"/></geometry>
    </collision>
  </link>

  <!-- boom foot right of the cab; at boom = 0 the boom rises 0.2 rad above the horizontal -->
  <joint name="boom" type="revolute">
    <parent link="cabin"/>
    <child link="boom"/>
    <origin xyz="0.9 -0.45 0.6" rpy="0 -0.2 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.34" upper="0.44" effort="400000" velocity="0.38"/>
  </joint>

  <link name="boom">
    <inertial>
      <origin xyz="1.8 0 0" rpy="0 0 0"/>
      <mass value="1400"/>
      <inertia ixx="40" ixy="0" ixz="0" iyy="1900" iyz="0" izz="1900"/>
    </inertial>
    <collision>
      <origin xyz="1.8 0 0" rpy="0 0 0"/>
      <geometry><box size="3.9 0.4 0.5"/></geometry>
    </collision>
  </link>

  <joint name="dipper" type="revolute">
    <parent link="boom"/>
    <child link="dipper"/>
    <origin xyz="3.6 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.58" upper="2.78" effort="250000" velocity="0.62"/>
  </joint>

  <link name="dipper">
    <inertial>
      <origin xyz="1.2 0 0" rpy="0 0 0"/>
      <mass value="1222"/>
      <inertia ixx="25" ixy="0" ixz="0" iyy="600" iyz="0" izz="600"/>
    </inertial>
    <collision>
      <origin xyz="1.05 0 0" rpy="0 0 0"/>
      <geometry><box size="2.5 0.35 0.4"/></geometry>
    </collision>
  </link>

  <!-- the telescope's frame sits at its tip; retracted (0 m) the tip is at the dipper's end -->
  <joint name="telescope" type="prismatic">
    <parent link="dipper"/>
    <child link="telescope"/>
    <origin xyz="2.2 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="1.8" effort="150000" velocity="0.755"/>
  </joint>

  <link name="telescope">
    <inertial>
      <origin xyz="-0.9 0 0" rpy="0 0 0"/>
      <mass value="526"/>
      <inertia ixx="8" ixy="0" ixz="0" iyy="180" iyz="0" izz="180"/>
    </inertial>
    <collision>
      <origin xyz="-0.85 0 0" rpy="0 0 0"/>
      <geometry><box size="2.0 0.26 0.3"/></geometry>
    </collision>
  </link>

  <!-- the fixed pi/2 turns the approach axis (child z) onto the telescope's x at pitch = 0 -->
  <joint name="grapple_pitch" type="revolute">
    <parent link="telescope"/>
    <child link="grapple_pitch"/>
    <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.35" upper="2.28" effort="60000" velocity="1.14"/>
  </joint>

  <link name="grapple_pitch">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="120"/>
      <inertia ixx="2" ixy="0" ixz="0" iyy="2" iyz="0" izz="2"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.35 0.4 0.3"/></geometry>
    </collision>
  </link>

  <joint name="grapple_roll" type="revolute">
    <parent link="grapple_pitch"/>
    <child link="grapple_roll"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.698" upper="0.698" effort="30000" velocity="0.5"/>
  </joint>

  <link name="grapple_roll">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="80"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.2"/></geometry>
    </collision>
  </link>

  <joint name="grapple_yaw" type="continuous">
    <parent link="grapple_roll"/>
    <child link="grapple_yaw"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="20000" velocity="0.898"/>
  </joint>

  <link name="grapple_yaw">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="120"/>
      <inertia ixx="2" ixy="0" ixz="0" iyy="2" iyz="0" izz="3"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.22" length="0.25"/></geometry>
    </collision>
  </link>

  <!-- jaw closing centre 1.0 m below the rotator joint -->
  <joint name="grapple_mount" type="fixed">
    <parent link="grapple_yaw"/>
    <child link="grapple"/>
    <origin xyz="0 0 1.0" rpy="0 0 0"/>
  </joint>

  <link name="grapple">
    <inertial>
      <origin xyz="0 0 -0.6" rpy="0 0 0"/>
      <mass value="390"/>
      <inertia ixx="120" ixy="0" ixz="0" iyy="15" iyz="0" izz="120"/>
    </inertial>
    <!-- housing with the jaw slides, spanning the widest opening -->
    <collision>
      <origin xyz="0 0 -0.6" rpy="0 0 0"/>
      <geometry><box size="0.6 1.9 0.3"/></geometry>
    </collision>
  </link>

  <!-- each jaw joint is the half opening: opening = jaw_left + jaw_right, 0..1.6 m -->
  <joint name="jaw_left" type="prismatic">
    <parent link="grapple"/>
    <child link="jaw_left"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.8" effort="60000" velocity="0.25"/>
  </joint>

  <link name="jaw_left">
    <inertial>
      <origin xyz="0 0.06 0" rpy="0 0 0"/>
      <mass value="60"/>
      <inertia ixx="4" ixy="0" ixz="0" iyy="6" iyz="0" izz="2"/>
    </inertial>
    <!-- inner face at the link origin (y = 0), 0.12 m thick outwards, 0.9 m deep -->
    <collision>
      <origin xyz="0 0.06 0" rpy="0 0 0"/>
      <geometry><box size="0.6 0.12 0.9"/></geometry>
    </collision>
  </link>

  <joint name="jaw_right" type="prismatic">
    <parent link="grapple"/>
    <child link="jaw_right"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.8" effort="60000" velocity="0.25"/>
  </joint>

  <link name="jaw_right">
    <inertial>
      <origin xyz="0 -0.06 0" rpy="0 0 0"/>
      <mass value="60"/>
      <inertia ixx="4" ixy="0" ixz="0" iyy="6" iyz="0" izz="2"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.06 0" rpy="0 0 0"/>
      <geometry><box size="0.6 0.12 0.9"/></geometry>
    </collision>
  </link>

  <!-- VLP-16 mounts on the front edge of the cabin roof (roof at cabin z = 1.9 m) -->
  <joint name="lidar_left_mount" type="fixed">
    <parent link="cabin"/>
    <child link="lidar_left"/>
    <origin xyz="0.75 1.2 2.0" rpy="0 0 0"/>
  </joint>
  <link name="lidar_left"/>

  <joint name="lidar_right_mount" type="fixed">
    <parent link="cabin"/>
    <child link="lidar_right"/>
    <origin xyz="0.75 -0.1 2.0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <link name="lidar_right"/>
</robot>
