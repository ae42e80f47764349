<?xml version="1.0"?>
<!--
  Pioneer P3-DX for the twoview_servo_ros simulator.

  Dimensions follow twoview_servo_ros/core/p3dx.py (the single source of truth; a test checks
  this file against it): wheel diameter 0.195 m, track 0.33 m, body 0.455 x 0.381 x 0.237 m,
  9.0 kg in all (chassis 7.5 + wheels 2 x 0.6 + caster 0.2 + camera 0.1).

  base_link sits at the midpoint of the drive axle, one wheel radius (0.0975 m) above the
  ground, x forward, y left, z up (REP 103). The drive axle is 0.04 m ahead of the body centre
  and the rear caster is a frictionless sphere, so the weight rests on three points.
  Both wheel joints turn about +y: a positive joint velocity drives the robot forward.
  Wheels collide as spheres of the wheel radius (a point contact under the axle).
  camera_link is a mount marker 0.45 m above the ground over the axle midpoint (the camera
  centre is on the rotation axis, as in the paper's planar-motion model); the simulator renders
  from the height given in its CameraSpec.
-->
<robot name="pioneer_p3dx">
  <material name="red"><color rgba="0.75 0.08 0.06 1"/></material>
  <material name="black"><color rgba="0.08 0.08 0.08 1"/></material>
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="-0.04 0 0.0425" rpy="0 0 0"/>
      <mass value="7.5"/>
      <inertia ixx="0.06500" ixy="0" ixz="0" iyy="0.14539" iyz="0" izz="0.17839"/>
    </inertial>
    <!-- lower body between the wheels: ground clearance 0.06 m, up to 0.22 m -->
    <visual>
      <origin xyz="-0.04 0 0.0425" rpy="0 0 0"/>
      <geometry><box size="0.455 0.28 0.16"/></geometry>
      <material name="red"/>
    </visual>
    <collision>
      <origin xyz="-0.04 0 0.0425" rpy="0 0 0"/>
      <geometry><box size="0.455 0.28 0.16"/></geometry>
    </collision>
    <!-- top deck over the wheels: the full 0.381 m width, top at 0.237 m -->
    <visual>
      <origin xyz="-0.04 0 0.131" rpy="0 0 0"/>
      <geometry><box size="0.455 0.381 0.017"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="-0.04 0 0.131" rpy="0 0 0"/>
      <geometry><box size="0.455 0.381 0.017"/></geometry>
    </collision>
    <!-- camera mast from the deck to just under the camera -->
    <visual>
      <origin xyz="-0.03 0 0.2415" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.204"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <link name="left_wheel">
    <contact>
      <lateral_friction value="1.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0015364" ixy="0" ixz="0" iyy="0.0028519" iyz="0" izz="0.0015364"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0975" length="0.047"/></geometry>
      <material name="black"/>
    </visual>
    <!-- a sphere, not a cylinder: pybullet's cylinder-plane contact sits on one rim edge,
         which shifts the turning centre sideways by half the wheel width -->
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0975"/></geometry>
    </collision>
  </link>

  <link name="right_wheel">
    <contact>
      <lateral_friction value="1.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0015364" ixy="0" ixz="0" iyy="0.0028519" iyz="0" izz="0.0015364"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0975" length="0.047"/></geometry>
      <material name="black"/>
    </visual>
    <!-- a sphere, not a cylinder: pybullet's cylinder-plane contact sits on one rim edge,
         which shifts the turning centre sideways by half the wheel width -->
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0975"/></geometry>
    </collision>
  </link>

  <link name="caster">
    <contact>
      <lateral_friction value="0.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001125" ixy="0" ixz="0" iyy="0.0001125" iyz="0" izz="0.0001125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0375"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0375"/></geometry>
    </collision>
  </link>

  <link name="camera_link">
    <inertial>
      <origin xyz="-0.035 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.00007" ixy="0" ixz="0" iyy="0.00004" iyz="0" izz="0.00008"/>
    </inertial>
    <!-- a small housing behind the optical centre, outside the rendered view -->
    <visual>
      <origin xyz="-0.035 0 0" rpy="0 0 0"/>
      <geometry><box size="0.05 0.08 0.04"/></geometry>
      <material name="black"/>
    </visual>
  </link>

  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.165 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.165 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- caster centre 0.0375 m above the ground, 0.2 m behind the axle -->
  <joint name="caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster"/>
    <origin xyz="-0.2 0 -0.06" rpy="0 0 0"/>
  </joint>

  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/>
    <child link="camera_link"/>
    <origin xyz="0 0 0.3525" rpy="0 0 0"/>
  </joint>
</robot>
