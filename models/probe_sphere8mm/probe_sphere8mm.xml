<!-- Spherical indenter, diameter 8 mm (seed 001, Konstantinova et al. 2017: C), on a stem.
     Frame: origin at the centre of the mounting face (bolts to the Nano17 tool side),
     +z along the stem toward the sphere. Site "tip_centre" = probe frame of
     palpsim.tissue.types.SphereProbe (sphere centre). Stem and adapter: assumed, README.md. -->
<mujoco model="probe_sphere8mm">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="probe">
      <geom name="adapter" type="cylinder" size="0.0085 0.0015" pos="0 0 0.0015"
            density="2700" rgba="0.6 0.6 0.65 1" contype="0" conaffinity="0" group="2"/>
      <geom name="stem" type="cylinder" fromto="0 0 0.003 0 0 0.0265" size="0.002"
            density="2700" rgba="0.6 0.6 0.65 1" contype="0" conaffinity="0" group="2"/>
      <!-- the indenter: no MuJoCo contacts (the tissue contact is the FE model's) -->
      <geom name="sphere" type="sphere" size="0.004" pos="0 0 0.0300"
            density="7850" rgba="0.85 0.85 0.9 1" contype="0" conaffinity="0" group="2"/>
      <site name="tip_centre" pos="0 0 0.0300" size="0.001" rgba="0 1 0 1"/>
    </body>
  </worldbody>
</mujoco>
