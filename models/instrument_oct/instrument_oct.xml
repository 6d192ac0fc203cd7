<!-- Seed 000 3D-printed instrument (Otte et al. 2016), compliant: a straight PLA rod,
     diameter 3 mm, 120 mm long with a hemispherical distal tip, cantilevered from its holder
     and modelled as a chain of rigid segments joined by bending hinges (README.md).
     Frame: origin at the centre of the proximal (mounting) end face, +z pointing away from
     the rod (toward the holder); the rod lies along -z, distal tip at z = -0.120.
     Chain: N = 8 hinge pairs (x and y bending) at the segment midpoints z = -(j - 1/2) l,
     l = L / N = 15 mm, j = 1..8 (midpoint rule: the static tip deflection is
     F L^3 / (3 E I) (1 - 1 / (4 N^2)), -0.4 %); each hinge has the rotational stiffness
     E I / l of the rod length it stands for. Body "instrument" is the rigid root piece
     (0 ... 7.5 mm), "seg1" ... "seg7" are 15 mm, "tip" is the last 7.5 mm.
     Site "probe" = probe frame of palpsim.tissue.types.CapsuleProbe of geom "rod_tip"
     (capsule centre, +z toward the proximal end); site "tip" = distal tip point.
     Contacts: rod_1 ... rod_7 collide only with conaffinity-2 geoms (the trocar sleeve of
     oct_indentation); rod_0 and rod_tip collide with nothing; the tissue contact is the FE
     model's, on body "tip". -->
<mujoco model="instrument_oct">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="bend">
      <!-- stiffness = E_eff I / l with E_eff = 1.7e9 Pa (the CALIBRATED number, README),
           I = pi r^4 / 4 = 3.9761e-12 m^4, l = 0.015 m -> 0.45062 N m/rad.
           damping 0.004 N m s/rad, armature 1e-6 kg m^2: numerical (README: they shape the
           settle and keep the explicit hinge springs stable against the trocar contact; the
           statics do not depend on them) -->
      <joint type="hinge" stiffness="0.45062" damping="0.004" armature="1e-6" springref="0"/>
    </default>
    <default class="seg">
      <!-- 15 mm of PLA rod: 1240 kg/m^3 x pi r^2 x l = 1.3148e-4 kg (hemispheres overlap
           the neighbours visually only: the mass is set, not computed from the capsule) -->
      <geom type="capsule" size="0.0015 0.0075" pos="0 0 -0.0075" mass="1.3148e-4"
            rgba="0.95 0.95 0.9 1" contype="2" conaffinity="0" group="2"/>
    </default>
  </default>
  <worldbody>
    <body name="instrument">
      <geom name="rod_0" class="seg" size="0.0015 0.00375" pos="0 0 -0.00375" mass="6.574e-5" contype="0"/>
      <site name="root" pos="0 0 0" size="0.001" rgba="0 0 1 1"/>
      <body name="seg1" pos="0 0 -0.0075">
        <joint name="bend1_x" class="bend" axis="1 0 0"/>
        <joint name="bend1_y" class="bend" axis="0 1 0"/>
        <geom name="rod_1" class="seg"/>
        <body name="seg2" pos="0 0 -0.015">
          <joint name="bend2_x" class="bend" axis="1 0 0"/>
          <joint name="bend2_y" class="bend" axis="0 1 0"/>
          <geom name="rod_2" class="seg"/>
          <body name="seg3" pos="0 0 -0.015">
            <joint name="bend3_x" class="bend" axis="1 0 0"/>
            <joint name="bend3_y" class="bend" axis="0 1 0"/>
            <geom name="rod_3" class="seg"/>
            <body name="seg4" pos="0 0 -0.015">
              <joint name="bend4_x" class="bend" axis="1 0 0"/>
              <joint name="bend4_y" class="bend" axis="0 1 0"/>
              <geom name="rod_4" class="seg"/>
              <body name="seg5" pos="0 0 -0.015">
                <joint name="bend5_x" class="bend" axis="1 0 0"/>
                <joint name="bend5_y" class="bend" axis="0 1 0"/>
                <geom name="rod_5" class="seg"/>
                <body name="seg6" pos="0 0 -0.015">
                  <joint name="bend6_x" class="bend" axis="1 0 0"/>
                  <joint name="bend6_y" class="bend" axis="0 1 0"/>
                  <geom name="rod_6" class="seg"/>
                  <body name="seg7" pos="0 0 -0.015">
                    <joint name="bend7_x" class="bend" axis="1 0 0"/>
                    <joint name="bend7_y" class="bend" axis="0 1 0"/>
                    <geom name="rod_7" class="seg"/>
                    <body name="tip" pos="0 0 -0.015">
                      <joint name="bend8_x" class="bend" axis="1 0 0"/>
                      <joint name="bend8_y" class="bend" axis="0 1 0"/>
                      <!-- last 7.5 mm: cylinder 0 ... -6 mm, hemisphere to -7.5 mm (the tip) -->
                      <geom name="rod_tip" class="seg" size="0.0015 0.003" pos="0 0 -0.003" mass="6.574e-5"
                            contype="0"/>
                      <site name="probe" pos="0 0 -0.003" size="0.001" rgba="0 1 0 1"/>
                      <site name="tip" pos="0 0 -0.0075" size="0.0008" rgba="1 0 0 1"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
