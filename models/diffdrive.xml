<!--
  diffdrive.xml - two-wheeled differential-drive robot for the costaware planner.

  Frames: the chassis body origin is the midpoint of the wheel axle, at wheel-centre
  height; chassis +x is the driving direction, +y points to the left wheel, +z up.
  The robot is meant to be attached to an arena (sim/execution/arena.py) whose floor is z = 0;
  with the chassis origin at z = wheel_radius every wheel and caster touches z = 0.

  Named parameters (also exposed as <custom><numeric> below and re-derived from the
  geometry by sim.execution.robot, which checks that both agree):
    wheel_radius = 0.065 m   radius of the collision spheres of the driven wheels
    track_width  = 0.26 m    distance between the two wheel contact points (y = +-0.13)
    wheel_width  = 0.03 m    visual only (cylinder half-length 0.015 m)
    caster x     = +-0.12 m  two passive ball casters, front and back, radius 0.02 m,
                             bottoms 1 mm above the floor (pitch stops: they touch the
                             floor only when the chassis pitches by more than ~0.5 deg)

  Masses and inertias (explicit <inertial>, so visual geoms do not change them):
    chassis incl. battery, electronics, motors, casters: 4.0 kg, treated as a solid
      box 0.28 x 0.18 x 0.07 m: Ixx = m/12 (b^2+c^2) = 0.0124, Iyy = 0.0278,
      Izz = 0.0369 kg m^2; CoM on the axle line (x = 0), 1 cm below the axle.
    each wheel: 0.3 kg solid disc r = 0.065 m, w = 0.03 m: I_axle = m r^2 / 2
      = 6.34e-4 kg m^2, I_diam = m/12 (3 r^2 + w^2) = 3.39e-4 kg m^2.
    total mass 4.6 kg.  The CoM lies on the axle line, below it, so the chassis rests
    on the two wheels alone (static load 22.6 N per wheel, measured) and hangs like a
    pendulum; casters on the floor at the wheels' height would take ~70% of the load
    (measured: 16.4 N each) and leave the wheels 6 N of normal force, i.e. little
    traction.

  Motor model (per wheel, referred to the wheel shaft): velocity-servoed brushed DC
  gearmotor, 30:1 gearbox.
    rotor inertia 2.2e-6 kg m^2 -> reflected inertia 30^2 * 2.2e-6 = 0.002 kg m^2
      (joint armature);
    speed loop: torque = kv * (omega_cmd - omega), kv = 1.5 N m s / rad;
    no-load speed 45 rad/s at the wheel (430 rpm) -> ctrlrange = +-45 rad/s
      (2.9 m/s wheel rim speed);
    torque limit (forcerange) +-1.2 N m, set just under the traction limit
      mu * N * r = 1.0 * 22.6 N * 0.065 m = 1.47 N m, so the servo cannot spin
      the wheels on a nominal floor;
    bearing/gear viscous friction: joint damping 0.002 N m s / rad.
  Requirement check: v = 2 m/s with |omega| <= pi/2 rad/s needs wheel speeds of
    (v +- omega * track_width / 2) / r = (2 +- 0.204) / 0.065 <= 33.9 rad/s < 45 rad/s;
    lateral acceleration v * omega = 3.1 m/s^2 < mu g, and tipping needs
    a_lat > g * 0.13 / 0.055 = 23 m/s^2.

  Contact modelling (measured: cylinder collision wheels hop): driven wheels collide
  as spheres (cylinder geoms are visual only); the chassis sinks ~0.2 mm into the
  floor (soft contact), which shortens the effective rolling radius by ~0.3%.  The casters are frictionless spheres
  whose priority (2) beats the floor's (1), so their zero friction wins; the floor's
  priority beats the wheels' (0), so the floor's friction is the wheel friction.
  Visual geoms: contype = conaffinity = 0, group 1.  Collision geoms: group 3.
-->
<mujoco model="diffdrive">
  <compiler angle="radian" autolimits="true"/>
  <!-- Not carried over by MjSpec.attach: sim/execution/arena.py sets these on the arena spec. -->
  <option timestep="0.002" integrator="implicitfast"/>

  <custom>
    <numeric name="wheel_radius" data="0.065"/>
    <numeric name="track_width" data="0.26"/>
  </custom>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <default class="collision">
      <geom group="3" density="0"/>
    </default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" armature="0.002" damping="0.002"/>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0.065">
      <freejoint name="root"/>
      <inertial pos="0 0 -0.01" mass="4.0" diaginertia="0.0124 0.0278 0.0369"/>
      <geom name="chassis_visual" class="visual" type="box" size="0.14 0.09 0.035"
            pos="0 0 0.01" rgba="0.2 0.4 0.8 1"/>
      <geom name="chassis_collision" class="collision" type="box" size="0.14 0.09 0.035"
            pos="0 0 0.01"/>
      <!-- passive ball casters: frictionless, priority 2 (> floor 1) -->
      <geom name="caster_front_visual" class="visual" type="sphere" size="0.02"
            pos="0.12 0 -0.044" rgba="0.3 0.3 0.3 1"/>
      <geom name="caster_back_visual" class="visual" type="sphere" size="0.02"
            pos="-0.12 0 -0.044" rgba="0.3 0.3 0.3 1"/>
      <geom name="caster_front" class="collision" type="sphere" size="0.02"
            pos="0.12 0 -0.044" friction="0 0 0" priority="2" condim="1"/>
      <geom name="caster_back" class="collision" type="sphere" size="0.02"
            pos="-0.12 0 -0.044" friction="0 0 0" priority="2" condim="1"/>
      <site name="chassis_centre" pos="0 0 0" size="0.01"/>

      <body name="wheel_left" pos="0 0.13 0">
        <joint name="wheel_left" class="wheel"/>
        <inertial pos="0 0 0" mass="0.3" diaginertia="3.39e-4 6.34e-4 3.39e-4"/>
        <geom name="wheel_left_visual" class="visual" type="cylinder" size="0.065 0.015"
              euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"/>
        <geom name="wheel_left_collision" class="collision" type="sphere" size="0.065"
              friction="1.0 0.005 0.0001" condim="3"/>
      </body>
      <body name="wheel_right" pos="0 -0.13 0">
        <joint name="wheel_right" class="wheel"/>
        <inertial pos="0 0 0" mass="0.3" diaginertia="3.39e-4 6.34e-4 3.39e-4"/>
        <geom name="wheel_right_visual" class="visual" type="cylinder" size="0.065 0.015"
              euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"/>
        <geom name="wheel_right_collision" class="collision" type="sphere" size="0.065"
              friction="1.0 0.005 0.0001" condim="3"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="1.5" ctrlrange="-45 45"
              forcerange="-1.2 1.2"/>
    <velocity name="wheel_right" joint="wheel_right" kv="1.5" ctrlrange="-45 45"
              forcerange="-1.2 1.2"/>
  </actuator>
</mujoco>
