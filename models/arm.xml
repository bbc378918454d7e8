<!--
  Two-link planar arm of the paper (Section 4, eqs. (34)-(36)), moving in the vertical x-z plane.

  Joint angles are measured counter-clockwise from the horizontal +x axis, seen from the
  camera at -y (hence hinge axis 0 -1 0). The paper gives the inertia matrix

      M = [[a1 + a2 + 4 a3 cos q2,  a2 + 2 a3 cos q2],
           [a2 + 2 a3 cos q2,       a2             ]]
      a1 = 2.25, a2 = 0.1, a3 = 0.04  [kg m^2]

  A planar 2R arm with link lengths l1, COM distances lc1, lc2, masses m1, m2 and COM
  inertias I1, I2 (about the joint axis) has
      a2 = m2 lc2^2 + I2,   2 a3 = m2 l1 lc2,   a1 = m1 lc1^2 + I1 + m2 l1^2.
  Choosing l1 = l2 = 0.5 m, lc1 = lc2 = 0.25 m, m1 = 2 kg gives
      m2 = 2 a3 / (l1 lc2)        = 0.08 / 0.125          = 0.64 kg
      I2 = a2 - m2 lc2^2          = 0.1 - 0.04            = 0.06 kg m^2
      I1 = a1 - m1 lc1^2 - m2 l1^2 = 2.25 - 0.125 - 0.16   = 1.965 kg m^2
  which reproduces M exactly. The two inertia components about axes other than the hinge
  axis (y) do not enter planar motion; they are chosen to satisfy the triangle inequality.

  Gravity: the paper's printed G (a4 = 0.2, a5 = 1) cannot be realised together with a1-a3
  (see README, "Readings"). This arm's physical gravity vector is
      G = [(m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1+q2),  m2 lc2 g cos(q1+q2)]
        = [0.82 g cos q1 + 0.16 g cos(q1+q2),  0.16 g cos(q1+q2)].

  No armature, damping, friction or joint limits: M, C and G are exactly the rigid-body terms.
  Geoms are visual only (no contacts, no mass: the <inertial> elements define the dynamics).
-->
<mujoco model="arm">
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
        <!-- m1 = 2 kg at lc1 = 0.25 m; I1 = 1.965 kg m^2 about y (from a1, see header) -->
        <inertial pos="0.25 0 0" mass="2" diaginertia="1.0 1.965 1.0"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.5 0 0" size="0.035" material="link"/>
        <body name="link2" pos="0.5 0 0">
          <joint name="elbow"/>
          <!-- m2 = 0.64 kg at lc2 = 0.25 m; I2 = 0.06 kg m^2 about y (from a2, a3) -->
          <inertial pos="0.25 0 0" mass="0.64" diaginertia="0.035 0.06 0.035"/>
          <geom name="link2" type="capsule" fromto="0 0 0 0.5 0 0" size="0.025" material="link"/>
          <site name="tip" pos="0.5 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder" joint="shoulder" class="arm"/>
    <motor name="elbow" joint="elbow" class="arm"/>
  </actuator>
</mujoco>
