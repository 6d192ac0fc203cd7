<!-- Fanuc M-6iB kinematic chain (joint table: ros-industrial fanuc_m6ib_support,
     m6ib_macro.xacro, via docs/hardware.md, status C). Geometry, masses, gains:
     assumed, see README.md. No world, floor or lights: scenes add those. -->
<mujoco model="arm_m6ib">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <custom>
    <!-- joint velocity limits [rad/s], same table (MuJoCo has no joint velocity limit). -->
    <numeric name="vmax_joint_1" data="2.6179"/>
    <numeric name="vmax_joint_2" data="2.7925"/>
    <numeric name="vmax_joint_3" data="2.9670"/>
    <numeric name="vmax_joint_4" data="6.9813"/>
    <numeric name="vmax_joint_5" data="6.9813"/>
    <numeric name="vmax_joint_6" data="9.0757"/>
  </custom>

  <default>
    <default class="m6ib">
      <!-- armature: reflected rotor inertia behind ~100:1 gears (assumed). -->
      <joint armature="1.0" damping="5.0"/>
      <position kp="20000" kv="1200" forcerange="-5000 5000"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
      <!-- collision geoms collide with the environment (conaffinity-1 geoms), not with
           each other: no self-collision model. -->
      <default class="collision">
        <geom contype="1" conaffinity="0" group="3" mass="0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="m6ib">
      <geom class="visual" type="cylinder" fromto="0 0 0 0 0 0.33" size="0.13" rgba="0.95 0.8 0.05 1"/>
      <geom class="collision" type="cylinder" fromto="0 0 0 0 0 0.33" size="0.13"/>
      <body name="link_1" pos="0 0 0.450" gravcomp="1">
        <inertial pos="0.05 0 -0.03" mass="30" diaginertia="0.6 0.6 0.5"/>
        <joint name="joint_1" axis="0 0 1" range="-2.9670 2.9670"/>
        <geom class="visual" type="cylinder" fromto="0 0 -0.11 0 0 0.05" size="0.12" rgba="0.95 0.8 0.05 1"/>
        <geom class="visual" type="cylinder" fromto="0.15 -0.1 0 0.15 0.1 0" size="0.08" rgba="0.95 0.8 0.05 1"/>
        <geom class="collision" type="cylinder" fromto="0 0 -0.11 0 0 0.05" size="0.12"/>
        <body name="link_2" pos="0.150 0 0" gravcomp="1">
          <inertial pos="0 0 0.3" mass="20" diaginertia="0.7 0.7 0.05"/>
          <joint name="joint_2" axis="0 1 0" range="-1.5707 2.7925"/>
          <geom class="visual" type="capsule" fromto="0 0.11 0 0 0.11 0.6" size="0.06" rgba="0.95 0.8 0.05 1"/>
          <geom class="collision" type="capsule" fromto="0 0.11 0 0 0.11 0.6" size="0.06"/>
          <body name="link_3" pos="0 0 0.600" gravcomp="1">
            <inertial pos="0.05 0 0.08" mass="15" diaginertia="0.2 0.2 0.1"/>
            <joint name="joint_3" axis="0 -1 0" range="-2.9670 2.9670"/>
            <geom class="visual" type="cylinder" fromto="0 -0.09 0 0 0.09 0" size="0.07" rgba="0.95 0.8 0.05 1"/>
            <geom class="visual" type="cylinder" fromto="-0.12 0 0.1 0.1 0 0.1" size="0.07" rgba="0.95 0.8 0.05 1"/>
            <geom class="collision" type="cylinder" fromto="-0.12 0 0.1 0.1 0 0.1" size="0.07"/>
            <body name="link_4" pos="0 0 0.100" gravcomp="1">
              <inertial pos="0.3 0 0" mass="6" diaginertia="0.01 0.15 0.15"/>
              <joint name="joint_4" axis="-1 0 0" range="-3.3161 3.3161"/>
              <geom class="visual" type="capsule" fromto="0.12 0 0 0.55 0 0" size="0.045" rgba="0.95 0.8 0.05 1"/>
              <geom class="collision" type="capsule" fromto="0.12 0 0 0.55 0 0" size="0.045"/>
              <body name="link_5" pos="0.615 0 0" gravcomp="1">
                <inertial pos="0.03 0 0" mass="3" diaginertia="0.005 0.005 0.005"/>
                <joint name="joint_5" axis="0 -1 0" range="-2.4434 2.4434"/>
                <geom class="visual" type="cylinder" fromto="0 -0.05 0 0 0.05 0" size="0.045" rgba="0.2 0.2 0.2 1"/>
                <geom class="collision" type="cylinder" fromto="0 -0.05 0 0 0.05 0" size="0.045"/>
                <body name="link_6" pos="0.100 0 0" gravcomp="1">
                  <inertial pos="-0.01 0 0" mass="0.5" diaginertia="0.0005 0.0005 0.0005"/>
                  <joint name="joint_6" axis="-1 0 0" range="-6.2831 6.2831"/>
                  <geom class="visual" type="cylinder" fromto="-0.03 0 0 0 0 0" size="0.032" rgba="0.3 0.3 0.3 1"/>
                  <geom class="collision" type="cylinder" fromto="-0.03 0 0 0 0 0" size="0.032"/>
                  <!-- flange = link_6 frame; tool0: rpy (pi, -pi/2, 0) from the flange
                       (URDF fixed-axis roll-pitch-yaw -> quaternion w x y z). -->
                  <body name="tool0" quat="0 0.7071067811865476 0 0.7071067811865476">
                    <site name="tool0" size="0.005"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position class="m6ib" name="joint_1" joint="joint_1" ctrlrange="-2.9670 2.9670"/>
    <position class="m6ib" name="joint_2" joint="joint_2" ctrlrange="-1.5707 2.7925"/>
    <position class="m6ib" name="joint_3" joint="joint_3" ctrlrange="-2.9670 2.9670"/>
    <position class="m6ib" name="joint_4" joint="joint_4" ctrlrange="-3.3161 3.3161"/>
    <position class="m6ib" name="joint_5" joint="joint_5" ctrlrange="-2.4434 2.4434"/>
    <position class="m6ib" name="joint_6" joint="joint_6" ctrlrange="-6.2831 6.2831"/>
  </actuator>
</mujoco>
