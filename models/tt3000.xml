<!--
  SEIKO D-TRAN TT-3000 SCARA arm, axes T1 and T2 (joints 2 and 3 of the robot).

  Every value below has its unit and source in models/README.md.  Inertia: the nearest physically
  consistent fit to eq. 4.2 of the reference study (python -m tt3000.models.fit_inertia).  Friction: the
  study's identified asymmetric viscous and Coulomb law; the symmetric parts are MuJoCo's implicit
  joint damping and frictionloss (real stiction), the asymmetric remainder is added by the runner's
  passive callback from the custom numerics friction_t1 / friction_t2.
  Both axes are vertical: gravity gives no joint torque.
  No <option>: the physics step and the integrator are the scenario's sim_dt and integrator, which
  the runner's plant sets on the model (runner/sim/plant.py).
-->
<mujoco model="tt3000">
  <compiler angle="degree" autolimits="true"/>

  <custom>
    <!-- Eq. 4.2 friction, per joint: f_v- f_v+ (N m s/rad) f_c- f_c+ (N m). -->
    <numeric name="friction_t1" data="11.49036 10.9504 -7.2718 8.1348"/>
    <numeric name="friction_t2" data="7.9495 8.5941 -4.2873 4.2454"/>
    <!-- Geometry the designer knows (m): T1 axis to T2 axis, T2 axis to tool flange. -->
    <numeric name="link_lengths" data="0.35 0.30"/>
    <!-- Rated payload (kg): designer knowledge (ArmInfo.payload_rating).  The payload's radius and
         offset are scenario keys (payload.radius, payload.offset). -->
    <numeric name="payload_rating" data="2.0"/>
  </custom>

  <default>
    <!-- Stiff frictionloss constraint: real stiction (drift < 2e-4 rad in 1 s at 95 % of the
         break-away torque); the time constant stays above 2 sim_dt for sim_dt <= 1 ms. -->
    <joint type="hinge" axis="0 0 1" limited="true" solreffriction="0.002 1" solimpfriction="0.999 0.999 0.001"/>
    <geom contype="0" conaffinity="0" group="1"/>
    <default class="t1">
      <!-- damping = (f_v- + f_v+)/2, frictionloss = (f_c+ - f_c-)/2 -->
      <joint damping="11.22038" frictionloss="7.7033" armature="0" range="-150 150"/>
    </default>
    <default class="t2">
      <joint damping="8.2718" frictionloss="4.26635" armature="0.027052" range="-145 145"/>
    </default>
  </default>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.85 0.85 0.85 1"/>
    <geom name="base" type="cylinder" pos="0 0 0.2" size="0.09 0.2" rgba="0.3 0.3 0.35 1"/>

    <body name="link1" pos="0 0 0.45">
      <joint name="t1" class="t1"/>
      <!-- Centre of mass on the T1 axis (counterbalanced link); only Izz enters the planar dynamics. -->
      <inertial pos="0 0 0" mass="4.0" diaginertia="0.0147 0.0147 0.024500"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.35 0 0" size="0.05" rgba="0.9 0.9 0.92 1"/>

      <body name="link2" pos="0.35 0 0">
        <joint name="t2" class="t2"/>
        <inertial pos="0.231644 0 0" mass="3.69750" diaginertia="0.00644 0.00644 0.010732"/>
        <geom name="link2" type="capsule" fromto="0 0 0.06 0.30 0 0.06" size="0.04" rgba="0.9 0.9 0.92 1"/>
        <geom name="quill" type="cylinder" pos="0.30 0 0" size="0.015 0.12" rgba="0.5 0.5 0.55 1"/>
        <site name="tool" pos="0.30 0 -0.12" size="0.01"/>

        <!-- Payload: mass and inertia set by the runner during a run (pick and place). -->
        <body name="payload" pos="0.30 0 -0.12">
          <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>
          <geom name="payload" type="sphere" pos="0 0 -0.04" size="0.04" rgba="0.85 0.45 0.1 1" group="2"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="t1" joint="t1" gear="1"/>
    <motor name="t2" joint="t2" gear="1"/>
  </actuator>
</mujoco>
