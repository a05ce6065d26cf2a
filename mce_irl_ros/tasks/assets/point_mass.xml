<!--
  RiskyPath on real physics: a point mass in a 2-D arena [-1, 1]^2.

  Dynamics.  The mass (1 kg sphere, radius 0.05) rides on two slide joints x, y
  (damping 1 N s/m) driven by two *velocity servos* (force = kv (ctrl - qvel)).
  kv = 400 N s/m with the implicitfast integrator (actuator velocity derivatives
  are integrated implicitly, so kv * timestep / mass = 2 is stable) gives a
  velocity time constant of ~2.5 ms.  A control step is 20 physics steps of
  5 ms = 0.1 s, so within one control step the mass follows the commanded
  velocity: after a velocity change dv the position lags by only ~0.0025 * dv m
  (< 5 % of a 1/6 grid cell for the largest change).  The state is therefore
  ~ the position: near-Markov on a position grid.  The python task compensates
  the joint damping (ctrl = v (kv + damping) / kv) so the steady velocity equals
  the command.  Gravity is off; the floor is visual only.

  Contacts: only the mass against the wall_* boxes, declared as explicit
  <pair>s (no broad phase: ~1.7x faster).  ADD A PAIR FOR EVERY NEW WALL.
  solref 0.01 (= 2 timesteps, the stiffest MuJoCo allows) with margin 0.005
  keeps wall penetration below ~1 cm even when the servo pushes into a wall.

  Layout (regions aligned with the default 12 x 12 grid, cell = 1/6):
    start   : left, (-0.75, -0.083) +- 0.04
    goal    : right, x in [2/3, 5/6], y in [-1/3, 1/6]
    pit     : middle bottom, x in [-1/3, 1/3], y in [-1, -1/6]      (hazard)
    noisy   : the ledge x in [-1/3, 1/3], y in [-1/6, 0]: a one-cell corridor
              between the pit (below) and the divider wall (above) = the SHORT
              path; the actuators there get strong random y pushes.
    divider : wall x in [-1/3, 1/3], y in [0, 2/3]; the LONG safe path goes
              over it through the top corridor y in [2/3, 1].
  mce_irl_ros/tasks/point_mass.py reads the regions from the box sites below
  (pos = centre, size = half extents) and the obstacles from the wall_* geoms.
  Sites are visual only (they never collide; floor contype = conaffinity = 0).
-->
<mujoco model="point_mass_risky">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 0">
    <flag energy="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="wall">
      <geom type="box" rgba="0.45 0.45 0.5 1" friction="0 0 0"/>
    </default>
    <default class="region">
      <site type="box" group="1"/>
    </default>
    <pair solref="0.01 1" solimp="0.99 0.999 0.001" margin="0.005" friction="0 0 0 0 0"
          condim="1"/>
  </default>

  <visual>
    <global offwidth="800" offheight="800"/>
    <headlight ambient="0.6 0.6 0.6" diffuse="0.4 0.4 0.4"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="120" height="120"
             rgb1="0.93 0.93 0.93" rgb2="0.86 0.86 0.86"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>

  <worldbody>
    <camera name="top" pos="0 0 2.9" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="floor" type="plane" size="1.1 1.1 0.1" material="grid"/>

    <!-- arena boundary: inner faces at x, y = +-1 -->
    <geom name="wall_east"  class="wall" pos=" 1.05 0 0.05" size="0.05 1.1 0.05"/>
    <geom name="wall_west"  class="wall" pos="-1.05 0 0.05" size="0.05 1.1 0.05"/>
    <geom name="wall_north" class="wall" pos="0  1.05 0.05" size="1.1 0.05 0.05"/>
    <geom name="wall_south" class="wall" pos="0 -1.05 0.05" size="1.1 0.05 0.05"/>
    <!-- interior divider between the ledge and the top corridor -->
    <geom name="wall_divider" class="wall" pos="0 0.3333333333333333 0.05"
          size="0.3333333333333333 0.3333333333333333 0.05"/>

    <!-- visual-only regions (sites never collide) -->
    <site name="start" class="region" pos="-0.75 -0.08333333333333333 0.002"
          size="0.04 0.04 0.001" rgba="0.2 0.4 1 0.7"/>
    <site name="goal"  class="region" pos="0.75 -0.08333333333333333 0.001"
          size="0.08333333333333333 0.25 0.001" rgba="0.1 0.75 0.2 0.7"/>
    <site name="pit"   class="region" pos="0 -0.5833333333333333 0.001"
          size="0.3333333333333333 0.4166666666666667 0.001" rgba="0.05 0.05 0.05 0.9"/>
    <site name="noisy" class="region" pos="0 -0.08333333333333333 0.001"
          size="0.3333333333333333 0.08333333333333333 0.001" rgba="1 0.6 0 0.7"/>

    <body name="mass" pos="0 0 0.05">
      <joint name="x" type="slide" axis="1 0 0" damping="1"/>
      <joint name="y" type="slide" axis="0 1 0" damping="1"/>
      <geom name="mass" type="sphere" size="0.05" mass="1" rgba="0.8 0.1 0.1 1"/>
    </body>
  </worldbody>

  <contact>
    <pair geom1="mass" geom2="wall_east"/>
    <pair geom1="mass" geom2="wall_west"/>
    <pair geom1="mass" geom2="wall_north"/>
    <pair geom1="mass" geom2="wall_south"/>
    <pair geom1="mass" geom2="wall_divider"/>
  </contact>

  <actuator>
    <velocity name="vx" joint="x" kv="400" ctrlrange="-8 8"/>
    <velocity name="vy" joint="y" kv="400" ctrlrange="-8 8"/>
  </actuator>
</mujoco>
