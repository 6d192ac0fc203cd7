<!-- ATI Nano43 force/torque sensor body. Frame: origin at the centre of the mounting
     (robot-side) face, +z along the sensor axis toward the tool side. Site "sensing" is the
     sensing frame, Dz = 0.0043434 m above the mounting face (.cal BasicTransform, docs/hardware.md:
     C). Site "tool_mount" is the tool-side face. Dimensions and mass: see README.md. -->
<mujoco model="ati_nano43">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="sensor">
      <geom name="housing" type="cylinder" size="0.0215 0.00575" pos="0 0 0.00575"
            mass="0.0386" rgba="0.75 0.75 0.78 1" contype="0" conaffinity="0" group="2"/>
      <site name="sensing" pos="0 0 0.0043434" size="0.002" rgba="1 0 0 1"/>
      <site name="tool_mount" pos="0 0 0.0115" size="0.002"/>
    </body>
  </worldbody>
  <sensor>
    <!-- force/torque the parent exerts on this body's subtree (sensor + everything it
         carries), in the sensing frame [N], [N m]. -->
    <force name="force" site="sensing"/>
    <torque name="torque" site="sensing"/>
  </sensor>
</mujoco>
