<!--
  A heavier, longer variant of the paper's two-link arm (models/arm.xml), for mixed teams
  (fts_mj/scenarios/hetero.toml). Same joints, axes and motors; not from the paper.
  l1 = l2 = 0.7 m, lc1 = lc2 = 0.35 m, m1 = 3.5 kg, m2 = 1.2 kg; inertias about the hinge
  axis I1 = 0.35, I2 = 0.12 kg m^2. In the paper's notation (see models/arm.xml)
      a2 = m2 lc2^2 + I2 = 0.267, 2 a3 = m2 l1 lc2 = 0.294, a1 = m1 lc1^2 + I1 + m2 l1^2 = 1.367,
  so M is positive definite at every q2 (a1 a2 = 0.365 > 4 a3^2 = 0.086). Its gravity
  coefficients are (m1 lc1 + m2 l1) g = 2.065 g and m2 lc2 g = 0.42 g, 2.5x the paper arm's.
-->
<mujoco model="arm_heavy">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 -1 0" damping="0" armature="0" frictionloss="0"/>
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
      <motor gear="1"/>
      <site group="3" size="0.02"/>
    </default>
  </default>

  <asset>
    <material name="link" rgba="0.8 0.3 0.2 1"/>
    <material name="mount" rgba="0.35 0.35 0.38 1"/>
  </asset>

  <worldbody>
    <body name="base" childclass="arm">
      <geom name="mount" type="cylinder" size="0.09 0.05" euler="1.5708 0 0" pos="0 0.08 0" material="mount"/>
      <body name="link1">
        <joint name="shoulder"/>
        <inertial pos="0.35 0 0" mass="3.5" diaginertia="0.2 0.35 0.2"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.7 0 0" size="0.05" material="link"/>
        <body name="link2" pos="0.7 0 0">
          <joint name="elbow"/>
          <inertial pos="0.35 0 0" mass="1.2" diaginertia="0.07 0.12 0.07"/>
          <geom name="link2" type="capsule" fromto="0 0 0 0.7 0 0" size="0.035" material="link"/>
          <site name="tip" pos="0.7 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder" joint="shoulder" class="arm"/>
    <motor name="elbow" joint="elbow" class="arm"/>
  </actuator>
</mujoco>
