<?xml version="1.0"?>
<!-- A Barrett BH8-like three-finger hand modelled for PartGrasp from primitives (boxes and a
     32-sided cylinder, stored as small OBJ meshes: pybullet's box-vs-triangle distances
     were off by up to 0.6 mm here, its convex-hull ones by 0.01 mm), Apache-2.0 like the project. Dimensions follow the BH8-280 kinematics: palm
     0.084 m across, finger pivots 0.025 m off the palm axis, 0.04 m knuckle offset, 0.070 m
     proximal and 0.056 m distal links, proximal 0..140 deg, distal 0..48 deg (coupled about
     1:3 in bh8.json), spread 0..180 deg on fingers 1 and 2 (f2 mirrors f1). Frames: the
     palm's +z is the approach axis, the palm top is at z = 0.06 m, finger 3 (the thumb) sits
     on +x, fingers 1 and 2 on -x at y = +-0.025 m; at spread 0 they oppose the thumb. -->
<robot name="barrett_bh8">
  <material name="bh_dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <material name="bh_light"><color rgba="0.75 0.75 0.78 1"/></material>
  <link name="bh_palm">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.8"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><mesh filename="meshes/palm.obj"/></geometry><material name="bh_dark"/></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><mesh filename="meshes/palm.obj"/></geometry></collision>
  </link>
  <link name="bh_f1_knuckle">
    <inertial><origin xyz="0.02 0 0.01"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0.02 0 0.01"/><geometry><mesh filename="meshes/knuckle.obj"/></geometry><material name="bh_dark"/></visual>
    <collision><origin xyz="0.02 0 0.01"/><geometry><mesh filename="meshes/knuckle.obj"/></geometry></collision>
  </link>
  <link name="bh_f1_proximal">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><mesh filename="meshes/proximal.obj"/></geometry><material name="bh_light"/></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><mesh filename="meshes/proximal.obj"/></geometry></collision>
  </link>
  <link name="bh_f1_distal">
    <inertial><origin xyz="0 0 0.028"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.028"/><geometry><mesh filename="meshes/distal.obj"/></geometry><material name="bh_light"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><mesh filename="meshes/distal.obj"/></geometry></collision>
  </link>
  <joint name="bh_f1_spread_joint" type="revolute">
    <parent link="bh_palm"/><child link="bh_f1_knuckle"/>
    <origin xyz="-0.025 0.025 0.06" rpy="0 0 3.141592653590"/><axis xyz="0 0 -1"/>
    <limit lower="0" upper="3.14159" effort="1" velocity="1"/>
  </joint>
  <joint name="bh_f1_proximal_joint" type="revolute">
    <parent link="bh_f1_knuckle"/><child link="bh_f1_proximal"/>
    <origin xyz="0.04 0 0.01"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="2.443" effort="1" velocity="1"/>
  </joint>
  <joint name="bh_f1_distal_joint" type="revolute">
    <parent link="bh_f1_proximal"/><child link="bh_f1_distal"/>
    <origin xyz="0 0 0.07"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.838" effort="1" velocity="1"/>
  </joint>
  <link name="bh_f2_knuckle">
    <inertial><origin xyz="0.02 0 0.01"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0.02 0 0.01"/><geometry><mesh filename="meshes/knuckle.obj"/></geometry><material name="bh_dark"/></visual>
    <collision><origin xyz="0.02 0 0.01"/><geometry><mesh filename="meshes/knuckle.obj"/></geometry></collision>
  </link>
  <link name="bh_f2_proximal">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><mesh filename="meshes/proximal.obj"/></geometry><material name="bh_light"/></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><mesh filename="meshes/proximal.obj"/></geometry></collision>
  </link>
  <link name="bh_f2_distal">
    <inertial><origin xyz="0 0 0.028"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.028"/><geometry><mesh filename="meshes/distal.obj"/></geometry><material name="bh_light"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><mesh filename="meshes/distal.obj"/></geometry></collision>
  </link>
  <joint name="bh_f2_spread_joint" type="revolute">
    <parent link="bh_palm"/><child link="bh_f2_knuckle"/>
    <origin xyz="-0.025 -0.025 0.06" rpy="0 0 3.141592653590"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="3.14159" effort="1" velocity="1"/>
  </joint>
  <joint name="bh_f2_proximal_joint" type="revolute">
    <parent link="bh_f2_knuckle"/><child link="bh_f2_proximal"/>
    <origin xyz="0.04 0 0.01"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="2.443" effort="1" velocity="1"/>
  </joint>
  <joint name="bh_f2_distal_joint" type="revolute">
    <parent link="bh_f2_proximal"/><child link="bh_f2_distal"/>
    <origin xyz="0 0 0.07"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.838" effort="1" velocity="1"/>
  </joint>
  <link name="bh_f3_knuckle">
    <inertial><origin xyz="0.02 0 0.01"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0.02 0 0.01"/><geometry><mesh filename="meshes/knuckle.obj"/></geometry><material name="bh_dark"/></visual>
    <collision><origin xyz="0.02 0 0.01"/><geometry><mesh filename="meshes/knuckle.obj"/></geometry></collision>
  </link>
  <link name="bh_f3_proximal">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><mesh filename="meshes/proximal.obj"/></geometry><material name="bh_light"/></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><mesh filename="meshes/proximal.obj"/></geometry></collision>
  </link>
  <link name="bh_f3_distal">
    <inertial><origin xyz="0 0 0.028"/><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.028"/><geometry><mesh filename="meshes/distal.obj"/></geometry><material name="bh_light"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><mesh filename="meshes/distal.obj"/></geometry></collision>
  </link>
  <joint name="bh_f3_base_joint" type="fixed">
    <parent link="bh_palm"/><child link="bh_f3_knuckle"/>
    <origin xyz="0.025 0 0.06" rpy="0 0 0.000000000000"/>
  </joint>
  <joint name="bh_f3_proximal_joint" type="revolute">
    <parent link="bh_f3_knuckle"/><child link="bh_f3_proximal"/>
    <origin xyz="0.04 0 0.01"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="2.443" effort="1" velocity="1"/>
  </joint>
  <joint name="bh_f3_distal_joint" type="revolute">
    <parent link="bh_f3_proximal"/><child link="bh_f3_distal"/>
    <origin xyz="0 0 0.07"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.838" effort="1" velocity="1"/>
  </joint>
</robot>
