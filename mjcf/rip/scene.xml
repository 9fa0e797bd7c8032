<mujoco model="rip scene">
  <include file="rip.xml"/>

  <visual>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.05" material="groundplane" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
