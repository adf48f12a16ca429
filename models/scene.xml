<!--
  The default vcep-mj scene: a 5 m x 5 m walled arena, the robot (robot.xml), a goal and the default
  obstacle layout. Obstacles are black boxes named "obstacle_*" directly under worldbody; the env reads
  the default layout from them, so this file is the one place that layout is written. Other layouts
  (vcep_mj/layouts.py) replace these boxes when the env rebuilds the model with MjSpec.

  The goal is a site, not a geom, so the rangefinders cannot see it; its radius is the success radius.
-->
<mujoco model="vcep_mj_arena">
  <!-- Angles in this file are in degrees (euler="..."), MuJoCo's default, written out. -->
  <compiler angle="degree"/>
  <include file="robot.xml"/>

  <!-- implicitfast: velocity servos are unstable under Euler at this timestep. The env steps
       10 physics steps of 10 ms per action, a 0.1 s control period. -->
  <option timestep="0.01" integrator="implicitfast"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <map znear="0.01"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6" specular="0 0 0"/>
  </visual>

  <default>
    <default class="arena">
      <geom type="box" friction="0.3 0.005 0.0001"/>
      <default class="wall">
        <geom rgba="0.45 0.45 0.5 1"/>
      </default>
      <default class="obstacle">
        <geom rgba="0.05 0.05 0.05 1"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.85 0.85 0.85"
             width="256" height="256" mark="edge" markrgb="0.7 0.7 0.7"/>
    <material name="floor" texture="grid" texrepeat="5 5" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="2.5 2.5 0.05" material="floor" friction="1 0.005 0.0001"/>
    <camera name="top" pos="0 0 7.2" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <!-- Walls: height 0.3 m, thickness 0.1 m, inner faces at +-2.5 m. -->
    <geom name="wall_north" class="wall" pos="0 2.55 0.15" size="2.6 0.05 0.15"/>
    <geom name="wall_south" class="wall" pos="0 -2.55 0.15" size="2.6 0.05 0.15"/>
    <geom name="wall_east" class="wall" pos="2.55 0 0.15" size="0.05 2.6 0.15"/>
    <geom name="wall_west" class="wall" pos="-2.55 0 0.15" size="0.05 2.6 0.15"/>

    <!-- Default layout: rectangles of different sizes across the diagonal from start (-2, -2) to goal
         (2, 2), so the straight line is blocked. Height 0.3 m (the rays run at 0.1 m). -->
    <geom name="obstacle_0" class="obstacle" pos="-0.9 -0.9 0.15" size="0.35 0.25 0.15"/>
    <geom name="obstacle_1" class="obstacle" pos="0.1 0.1 0.15" size="0.5 0.3 0.15"/>
    <geom name="obstacle_2" class="obstacle" pos="1.2 1.1 0.15" size="0.25 0.45 0.15"/>
    <geom name="obstacle_3" class="obstacle" pos="-1.4 0.9 0.15" size="0.3 0.4 0.15"/>
    <geom name="obstacle_4" class="obstacle" pos="1.0 -1.3 0.15" size="0.45 0.2 0.15"/>

    <site name="goal" pos="2 2 0.01" type="cylinder" size="0.25 0.01" rgba="0.9 0.1 0.1 0.8"/>
  </worldbody>
</mujoco>
