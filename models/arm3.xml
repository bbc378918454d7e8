<!--
  A three-link planar arm (shoulder, elbow, wrist) in the vertical x-z plane: the paper's
  2R arm with a third, light link. It exists to exercise the n-DoF paths (the law, the
  kernel, the logs, the figures) on an arm the paper never saw; nothing here comes from
  the paper. Links 0.4 m, 0.35 m, 0.25 m; COMs at mid-link; inertias about the hinge axis.
  No armature, damping, friction or limits, so M, C and G are the rigid-body terms.
-->
<mujoco model="arm3">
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
      <geom name="mount" type="cylinder" size="0.07 0.05" euler="1.5708 0 0" pos="0 0.08 0" material="mount"/>
      <body name="link1">
        <joint name="shoulder"/>
        <inertial pos="0.2 0 0" mass="1.5" diaginertia="0.05 0.08 0.05"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.4 0 0" size="0.035" material="link"/>
        <body name="link2" pos="0.4 0 0">
          <joint name="elbow"/>
          <inertial pos="0.175 0 0" mass="0.8" diaginertia="0.02 0.035 0.02"/>
          <geom name="link2" type="capsule" fromto="0 0 0 0.35 0 0" size="0.028" material="link"/>
          <body name="link3" pos="0.35 0 0">
            <joint name="wrist"/>
            <inertial pos="0.125 0 0" mass="0.3" diaginertia="0.004 0.008 0.004"/>
            <geom name="link3" type="capsule" fromto="0 0 0 0.25 0 0" size="0.02" material="link"/>
            <site name="tip" pos="0.25 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder" joint="shoulder" class="arm"/>
    <motor name="elbow" joint="elbow" class="arm"/>
    <motor name="wrist" joint="wrist" class="arm"/>
  </actuator>
</mujoco>
