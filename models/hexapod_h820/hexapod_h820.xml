<mujoco model="hexapod_h820">
  <compiler angle="radian"/>

  <option timestep="0.001" integrator="implicitfast"/>

  <worldbody>
    <body name="base">
      <geom name="base_plate" size="0.175 0.015" pos="0 0 0.015" type="cylinder" contype="0" conaffinity="0" rgba="0.25 0.25 0.28 1" mass="5"/>
      <site name="base_anchor0" size="0.004" pos="0.147721 -0.0260472 0.03"/>
      <site name="base_anchor1" size="0.004" pos="0.147721 0.0260472 0.03"/>
      <site name="base_anchor2" size="0.004" pos="-0.051303 0.140954 0.03"/>
      <site name="base_anchor3" size="0.004" pos="-0.0964181 0.114907 0.03"/>
      <site name="base_anchor4" size="0.004" pos="-0.0964181 -0.114907 0.03"/>
      <site name="base_anchor5" size="0.004" pos="-0.051303 -0.140954 0.03"/>
    </body>
    <body name="platform" pos="0 0 0.3" gravcomp="1">
      <joint name="platform_free" type="free"/>
      <geom name="platform_plate" size="0.12 0.0175" pos="0 0 -0.0175" type="cylinder" contype="0" conaffinity="0" rgba="0.7 0.7 0.72 1" mass="1.5"/>
      <site name="platform_anchor0" size="0.004" pos="0.0642788 -0.0766044 -0.03"/>
      <site name="platform_anchor1" size="0.004" pos="0.0642788 0.0766044 -0.03"/>
      <site name="platform_anchor2" size="0.004" pos="0.034202 0.0939693 -0.03"/>
      <site name="platform_anchor3" size="0.004" pos="-0.0984808 0.0173648 -0.03"/>
      <site name="platform_anchor4" size="0.004" pos="-0.0984808 -0.0173648 -0.03"/>
      <site name="platform_anchor5" size="0.004" pos="0.034202 -0.0939693 -0.03"/>
      <site name="platform_top" size="0.003"/>
      <site name="pivot" size="0.003" rgba="1 0.5 0 1"/>
    </body>
    <body name="leg0" pos="0.147721 -0.0260472 0.03" quat="0.981423 0.0994204 -0.164089 0" gravcomp="1">
      <joint name="leg0_cardan_x" damping="0.05" axis="1 0 0"/>
      <joint name="leg0_cardan_y" damping="0.05" axis="0 1 0"/>
      <geom name="leg0_housing" size="0.014 0.051375" pos="0 0 0.061375" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1" mass="0.3"/>
      <body name="leg0_rod" gravcomp="1">
        <joint name="leg0_strut" type="slide" range="-0.0540727 0.0659273" armature="0.2"/>
        <geom name="leg0_spindle" size="0.008 0.041125" pos="0 0 0.207948" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.8 0.8 0.82 1" mass="0.1"/>
        <site name="leg0_top" size="0.004" pos="0 0 0.259073"/>
      </body>
    </body>
    <body name="leg1" pos="0.147721 0.0260472 0.03" quat="0.981423 -0.0994204 -0.164089 0" gravcomp="1">
      <joint name="leg1_cardan_x" damping="0.05" axis="1 0 0"/>
      <joint name="leg1_cardan_y" damping="0.05" axis="0 1 0"/>
      <geom name="leg1_housing" size="0.014 0.051375" pos="0 0 0.061375" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1" mass="0.3"/>
      <body name="leg1_rod" gravcomp="1">
        <joint name="leg1_strut" type="slide" range="-0.0540727 0.0659273" armature="0.2"/>
        <geom name="leg1_spindle" size="0.008 0.041125" pos="0 0 0.207948" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.8 0.8 0.82 1" mass="0.1"/>
        <site name="leg1_top" size="0.004" pos="0 0 0.259073"/>
      </body>
    </body>
    <body name="leg2" pos="-0.051303 0.140954 0.03" quat="0.981423 0.0923949 0.168145 0" gravcomp="1">
      <joint name="leg2_cardan_x" damping="0.05" axis="1 0 0"/>
      <joint name="leg2_cardan_y" damping="0.05" axis="0 1 0"/>
      <geom name="leg2_housing" size="0.014 0.051375" pos="0 0 0.061375" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1" mass="0.3"/>
      <body name="leg2_rod" gravcomp="1">
        <joint name="leg2_strut" type="slide" range="-0.0540727 0.0659273" armature="0.2"/>
        <geom name="leg2_spindle" size="0.008 0.041125" pos="0 0 0.207948" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.8 0.8 0.82 1" mass="0.1"/>
        <site name="leg2_top" size="0.004" pos="0 0 0.259073"/>
      </body>
    </body>
    <body name="leg3" pos="-0.0964181 0.114907 0.03" quat="0.981423 0.191815 -0.00405615 0" gravcomp="1">
      <joint name="leg3_cardan_x" damping="0.05" axis="1 0 0"/>
      <joint name="leg3_cardan_y" damping="0.05" axis="0 1 0"/>
      <geom name="leg3_housing" size="0.014 0.051375" pos="0 0 0.061375" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1" mass="0.3"/>
      <body name="leg3_rod" gravcomp="1">
        <joint name="leg3_strut" type="slide" range="-0.0540727 0.0659273" armature="0.2"/>
        <geom name="leg3_spindle" size="0.008 0.041125" pos="0 0 0.207948" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.8 0.8 0.82 1" mass="0.1"/>
        <site name="leg3_top" size="0.004" pos="0 0 0.259073"/>
      </body>
    </body>
    <body name="leg4" pos="-0.0964181 -0.114907 0.03" quat="0.981423 -0.191815 -0.00405615 0" gravcomp="1">
      <joint name="leg4_cardan_x" damping="0.05" axis="1 0 0"/>
      <joint name="leg4_cardan_y" damping="0.05" axis="0 1 0"/>
      <geom name="leg4_housing" size="0.014 0.051375" pos="0 0 0.061375" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1" mass="0.3"/>
      <body name="leg4_rod" gravcomp="1">
        <joint name="leg4_strut" type="slide" range="-0.0540727 0.0659273" armature="0.2"/>
        <geom name="leg4_spindle" size="0.008 0.041125" pos="0 0 0.207948" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.8 0.8 0.82 1" mass="0.1"/>
        <site name="leg4_top" size="0.004" pos="0 0 0.259073"/>
      </body>
    </body>
    <body name="leg5" pos="-0.051303 -0.140954 0.03" quat="0.981423 -0.0923949 0.168145 0" gravcomp="1">
      <joint name="leg5_cardan_x" damping="0.05" axis="1 0 0"/>
      <joint name="leg5_cardan_y" damping="0.05" axis="0 1 0"/>
      <geom name="leg5_housing" size="0.014 0.051375" pos="0 0 0.061375" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1" mass="0.3"/>
      <body name="leg5_rod" gravcomp="1">
        <joint name="leg5_strut" type="slide" range="-0.0540727 0.0659273" armature="0.2"/>
        <geom name="leg5_spindle" size="0.008 0.041125" pos="0 0 0.207948" quat="0 1 0 0" type="cylinder" contype="0" conaffinity="0" rgba="0.8 0.8 0.82 1" mass="0.1"/>
        <site name="leg5_top" size="0.004" pos="0 0 0.259073"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <connect name="leg0_ball" site1="leg0_top" site2="platform_anchor0" solref="0.002" solimp="0.99 0.999"/>
    <connect name="leg1_ball" site1="leg1_top" site2="platform_anchor1" solref="0.002" solimp="0.99 0.999"/>
    <connect name="leg2_ball" site1="leg2_top" site2="platform_anchor2" solref="0.002" solimp="0.99 0.999"/>
    <connect name="leg3_ball" site1="leg3_top" site2="platform_anchor3" solref="0.002" solimp="0.99 0.999"/>
    <connect name="leg4_ball" site1="leg4_top" site2="platform_anchor4" solref="0.002" solimp="0.99 0.999"/>
    <connect name="leg5_ball" site1="leg5_top" site2="platform_anchor5" solref="0.002" solimp="0.99 0.999"/>
  </equality>

  <actuator>
    <general name="leg0" joint="leg0_strut" ctrlrange="-0.0540727 0.0659273" forcerange="-200 200" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -600"/>
    <general name="leg1" joint="leg1_strut" ctrlrange="-0.0540727 0.0659273" forcerange="-200 200" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -600"/>
    <general name="leg2" joint="leg2_strut" ctrlrange="-0.0540727 0.0659273" forcerange="-200 200" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -600"/>
    <general name="leg3" joint="leg3_strut" ctrlrange="-0.0540727 0.0659273" forcerange="-200 200" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -600"/>
    <general name="leg4" joint="leg4_strut" ctrlrange="-0.0540727 0.0659273" forcerange="-200 200" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -600"/>
    <general name="leg5" joint="leg5_strut" ctrlrange="-0.0540727 0.0659273" forcerange="-200 200" input="pos" biastype="affine" gainprm="100000" biasprm="0 -100000 -600"/>
  </actuator>

  <sensor>
    <jointpos joint="leg0_strut" name="leg0_length"/>
    <jointpos joint="leg1_strut" name="leg1_length"/>
    <jointpos joint="leg2_strut" name="leg2_length"/>
    <jointpos joint="leg3_strut" name="leg3_length"/>
    <jointpos joint="leg4_strut" name="leg4_length"/>
    <jointpos joint="leg5_strut" name="leg5_length"/>
  </sensor>
</mujoco>
