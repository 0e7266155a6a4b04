<?xml version="1.0"?>
<!--
  The two-link arm of the paper (eq. 17, Table 1), for Pinocchio.

  * Point masses at the link ends: link i carries mass m_i at distance l_i along its x axis,
    with zero rotational inertia (l1 = 1 m, l2 = 0.85 m, m1 = 0.5 kg, m2 = 1.5 kg).
  * Both joints rotate about their z axis; the arm moves in the x-y plane of "base".
    The fixed joint world -> base turns that plane upright (roll = pi/2), so that base +y is
    world +z: with gravity along -z of the world, the height of a point is its base y, and
    q1 = 0 is the horizontal, as in the paper's G1 = g[(m1+m2) l1 cos q1 + m2 l2 cos(q1+q2)].
  * The motor inertias J1 = J2 = 5 kg m^2 enter only the diagonal of M. URDF has no field for
    them: they are Pinocchio's model.armature, set after loading
    (robosmc.robots.pinocchio_robot.paper_two_link sets armature = (J1, J2) and g = 9.8).
-->
<robot name="robosmc_two_link">
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1e3" upper="1e3" effort="1e6" velocity="1e6"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1e3" upper="1e3" effort="1e6" velocity="1e6"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.85 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
