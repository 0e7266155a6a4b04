<mujoco model="robosmc_two_link">
  <!--
    The paper's two-link arm (eq. 17, Table 1), for MuJoCo: written by
    robosmc.robots.mujoco_robot.two_link_mjcf from robosmc.robots.two_link.TwoLinkParams.
    Point masses at the link ends (inertia 1e-14 kg m^2: MuJoCo's smallest), the
    motor inertias J1, J2 as joint armature, no limits, no damping.
  -->
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 -9.8" integrator="RK4"/>
  <worldbody>
    <body name="base" quat="0.7071067811865476 0.7071067811865476 0 0">
      <body name="link1">
        <joint name="joint1" type="hinge" axis="0 0 1" armature="5.0"/>
        <inertial pos="1.0 0 0" mass="0.5" diaginertia="1e-14 1e-14 1e-14"/>
        <geom type="capsule" fromto="0 0 0 1.0 0 0" size="0.03" rgba="0.3 0.5 0.8 1"/>
        <body name="link2" pos="1.0 0 0">
          <joint name="joint2" type="hinge" axis="0 0 1" armature="5.0"/>
          <inertial pos="0.85 0 0" mass="1.5" diaginertia="1e-14 1e-14 1e-14"/>
          <geom type="capsule" fromto="0 0 0 0.85 0 0" size="0.025" rgba="0.8 0.5 0.3 1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
