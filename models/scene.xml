<!--
  The scene the arms are attached to (fts_mj.model composes it with dm_control.mjcf):
  floor, lights and a camera facing the arms' x-z plane. Arms are attached at sites
  created by the composer on a grid in that plane; the camera is moved to frame them.

  The timestep and integrator here are the defaults of a scenario; a scenario's sim.dt
  replaces the timestep. Euler keeps mj_step1 / mj_step2 (control at the current state)
  valid; RK4 would not.
-->
<mujoco model="fts_mj_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.8"/>

  <visual>
    <global offwidth="1920" offheight="1080"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.85 0.85 0.87" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
  </asset>

  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="0" conaffinity="0"/>
    <light name="key" pos="0 -6 8" dir="0 0.6 -0.8" directional="true" diffuse="0.6 0.6 0.6"/>
    <camera name="front" pos="0 -8 1.3" xyaxes="1 0 0 0 0 1" fovy="45"/>
  </worldbody>
</mujoco>
