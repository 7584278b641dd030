<?xml version="1.0"?>
<!-- Franka Emika Panda hand alone (no arm), cut from pybullet_data/franka_panda/panda.urdf
     (Apache-2.0, see LICENSE.txt). Meshes are the collision meshes of that model, copied here
     and used for drawing too so the package stays small. Frames and limits as in the original:
     z is the approach axis, the fingers slide along +-y, 0 .. 0.04 m each (0.08 m opening).
     Their mtllib/usemtl lines are removed (the .mtl files are not shipped). The original's
     <mimic> tag is dropped: pybullet ignores it, and panda.json closes each finger as its
     own actor (as Simox does), so a finger that touches first does not hold the other back. -->
<robot name="panda_hand">
  <material name="panda_white"><color rgba="0.9 0.9 0.9 1"/></material>
  <material name="panda_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <link name="panda_hand">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0.04"/>
      <mass value="0.81"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual>
      <geometry><mesh filename="meshes/hand.obj"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision>
      <geometry><mesh filename="meshes/hand.obj"/></geometry>
    </collision>
  </link>
  <link name="panda_leftfinger">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0.01 0.02"/>
      <mass value="0.1"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual>
      <geometry><mesh filename="meshes/finger.obj"/></geometry>
      <material name="panda_grey"/>
    </visual>
    <collision>
      <geometry><mesh filename="meshes/finger.obj"/></geometry>
    </collision>
  </link>
  <link name="panda_rightfinger">
    <inertial>
      <origin rpy="0 0 0" xyz="0 -0.01 0.02"/>
      <mass value="0.1"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual>
      <origin rpy="0 0 3.14159265359" xyz="0 0 0"/>
      <geometry><mesh filename="meshes/finger.obj"/></geometry>
      <material name="panda_grey"/>
    </visual>
    <collision>
      <origin rpy="0 0 3.14159265359" xyz="0 0 0"/>
      <geometry><mesh filename="meshes/finger.obj"/></geometry>
    </collision>
  </link>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
    <origin rpy="0 0 0" xyz="0 0 0.0584"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" lower="0.0" upper="0.04" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
    <origin rpy="0 0 0" xyz="0 0 0.0584"/>
    <axis xyz="0 -1 0"/>
    <limit effort="20" lower="0.0" upper="0.04" velocity="0.2"/>
  </joint>
</robot>
