<!-- Seed 000 3D-printed instrument (Otte et al. 2016). The paper gives no shape: assumed a
     straight PLA rod, diameter 3 mm, 120 mm long with a hemispherical distal tip (README.md).
     Frame: origin at the centre of the proximal (mounting) end face, +z pointing away from
     the rod (toward the holder); the rod lies along -z, distal tip at z = -0.120.
     Site "probe" = probe frame of palpsim.tissue.types.CapsuleProbe (capsule centre, +z
     toward the proximal end); site "tip" = distal tip point. -->
<mujoco model="instrument_oct">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="instrument">
      <!-- capsule: radius 1.5 mm, half-length (0.120 - 2 * 0.0015) / 2 = 0.0585 m,
           centre at z = -0.060. No MuJoCo contacts: the tissue contact is the FE model's. -->
      <geom name="rod" type="capsule" size="0.0015 0.0585" pos="0 0 -0.060"
            density="1240" rgba="0.95 0.95 0.9 1" contype="0" conaffinity="0" group="2"/>
      <site name="probe" pos="0 0 -0.060" size="0.001" rgba="0 1 0 1"/>
      <site name="tip" pos="0 0 -0.120" size="0.0008" rgba="1 0 0 1"/>
    </body>
  </worldbody>
</mujoco>
