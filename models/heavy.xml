<!--
  heavy.xml - a heavier, wider two-wheeled differential-drive base (a utility cart) for the costaware planner.

  Same interface as diffdrive.xml (docs/simulation.md "Your own robot"): the chassis body origin is the
  midpoint of the wheel axle, at wheel-centre height; chassis +x is the driving direction, +y points to the
  left wheel, +z up; two wheel hinges about +y with one velocity servo each; two passive ball casters.
  A scenario selects it with [robot] model = "heavy".

  Named parameters (also exposed as <custom><numeric> below; sim.execution.robot checks that both agree):
    wheel_radius = 0.08 m    radius of the collision spheres of the driven wheels
    track_width  = 0.32 m    distance between the two wheel contact points (y = +-0.16)
    wheel_width  = 0.04 m    visual only (cylinder half-length 0.02 m)
    caster x     = +-0.16 m  two passive ball casters, radius 0.03 m, bottoms 1 mm above the floor
                             (pitch stops, as on diffdrive.xml)
    footprint    = 0.24 m    the wheel spheres' reach (0.16 + 0.08); the chassis box's corners reach
                             hypot(0.19, 0.12) = 0.225 m. Below the workspace's 0.25 m border margin and
                             every built-in zone radius.

  Masses and inertias (explicit <inertial>):
    chassis incl. batteries, motors, casters: 12.0 kg, a solid box 0.38 x 0.24 x 0.10 m:
      Ixx = m/12 (b^2+c^2) = 0.0676, Iyy = 0.1544, Izz = 0.2020 kg m^2; CoM on the axle line, 1.5 cm below it
      (the chassis hangs on the two wheels like a pendulum and the casters stay off the floor).
    each wheel: 0.8 kg solid disc r = 0.08 m, w = 0.04 m: I_axle = m r^2 / 2 = 2.56e-3 kg m^2,
      I_diam = m/12 (3 r^2 + w^2) = 1.39e-3 kg m^2.
    total mass 13.6 kg (3 x diffdrive.xml's 4.6 kg); static load 66.7 N per wheel.

  Motor model (per wheel, at the wheel shaft): velocity-servoed gearmotor.
    reflected rotor inertia 0.006 kg m^2 (joint armature);
    speed loop: torque = kv (omega_cmd - omega), kv = 6 N m s / rad: the wheel's share of the robot's inertia
      (m / 2) r^2 + I_axle + armature = 0.052 kg m^2 over kv gives a 8.7 ms speed-loop time constant, as
      diffdrive.xml's 0.0124 / 1.5 = 8.2 ms, so the tracking controller's gains suit both;
    no-load speed 36 rad/s at the wheel (344 rpm) -> ctrlrange = +-36 rad/s (2.9 m/s rim speed);
    torque limit (forcerange) +-4.5 N m, under the traction limit mu N r = 1.0 x 66.7 N x 0.08 m = 5.3 N m;
    bearing/gear viscous friction: joint damping 0.004 N m s / rad.
  Requirement check: v = 2 m/s with |omega| <= pi/2 rad/s needs wheel speeds of
    (v +- omega track_width / 2) / r = (2 +- 0.251) / 0.08 <= 28.1 rad/s < 36 rad/s (78 % of the range;
    diffdrive.xml: 75 %).

  Contact modelling as diffdrive.xml: sphere collision wheels (cylinders are visual only), frictionless
  casters of priority 2, visual geoms contype = conaffinity = 0 in group 1, collision geoms in group 3.
-->
<mujoco model="heavy">
  <compiler angle="radian" autolimits="true"/>
  <!-- Not carried over by MjSpec.attach: sim/execution/arena.py sets these on the arena spec. -->
  <option timestep="0.002" integrator="implicitfast"/>

  <custom>
    <numeric name="wheel_radius" data="0.08"/>
    <numeric name="track_width" data="0.32"/>
  </custom>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <default class="collision">
      <geom group="3" density="0"/>
    </default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" armature="0.006" damping="0.004"/>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0.08">
      <freejoint name="root"/>
      <inertial pos="0 0 -0.015" mass="12.0" diaginertia="0.0676 0.1544 0.2020"/>
      <geom name="chassis_visual" class="visual" type="box" size="0.19 0.12 0.05"
            pos="0 0 0.015" rgba="0.9 0.55 0.1 1"/>
      <geom name="deck_visual" class="visual" type="box" size="0.12 0.09 0.015"
            pos="-0.03 0 0.08" rgba="0.25 0.25 0.25 1"/>
      <geom name="bumper_visual" class="visual" type="box" size="0.015 0.11 0.03"
            pos="0.175 0 0.0" rgba="0.1 0.1 0.1 1"/>
      <geom name="chassis_collision" class="collision" type="box" size="0.19 0.12 0.05"
            pos="0 0 0.015"/>
      <!-- passive ball casters: frictionless, priority 2 (> floor 1) -->
      <geom name="caster_front_visual" class="visual" type="sphere" size="0.03"
            pos="0.16 0 -0.049" rgba="0.3 0.3 0.3 1"/>
      <geom name="caster_back_visual" class="visual" type="sphere" size="0.03"
            pos="-0.16 0 -0.049" rgba="0.3 0.3 0.3 1"/>
      <geom name="caster_front" class="collision" type="sphere" size="0.03"
            pos="0.16 0 -0.049" friction="0 0 0" priority="2" condim="1"/>
      <geom name="caster_back" class="collision" type="sphere" size="0.03"
            pos="-0.16 0 -0.049" friction="0 0 0" priority="2" condim="1"/>
      <site name="chassis_centre" pos="0 0 0" size="0.01"/>

      <body name="wheel_left" pos="0 0.16 0">
        <joint name="wheel_left" class="wheel"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="1.39e-3 2.56e-3 1.39e-3"/>
        <geom name="wheel_left_visual" class="visual" type="cylinder" size="0.08 0.02"
              euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"/>
        <geom name="wheel_left_collision" class="collision" type="sphere" size="0.08"
              friction="1.0 0.005 0.0001" condim="3"/>
      </body>
      <body name="wheel_right" pos="0 -0.16 0">
        <joint name="wheel_right" class="wheel"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="1.39e-3 2.56e-3 1.39e-3"/>
        <geom name="wheel_right_visual" class="visual" type="cylinder" size="0.08 0.02"
              euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"/>
        <geom name="wheel_right_collision" class="collision" type="sphere" size="0.08"
              friction="1.0 0.005 0.0001" condim="3"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="6" ctrlrange="-36 36" forcerange="-4.5 4.5"/>
    <velocity name="wheel_right" joint="wheel_right" kv="6" ctrlrange="-36 36" forcerange="-4.5 4.5"/>
  </actuator>
</mujoco>
