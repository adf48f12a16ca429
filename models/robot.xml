<!--
  Differential-drive robot for vcep-mj.

  A box chassis on a free joint, two driven wheels on hinge joints with velocity servos, and a
  passive ball caster at the rear (a sphere on a ball joint that rolls freely). The three
  rangefinders sit on a mast at the front of the chassis, above the wheel tops, so their horizontal
  rays can never meet the wheels or the caster (a rangefinder ignores only the geoms of its own body).

  Frame: x forward, y left, z up. The env drives the wheels with differential-drive kinematics:
    v_left  = v - omega * track / 2,   v_right = v + omega * track / 2,   wheel rate = v_wheel / radius.
  The track (0.2 m) and wheel radius (0.04 m) below are read back from the compiled model by the env,
  so they are written only here.
-->
<mujoco model="diffdrive">
  <!-- Angles in this file are in degrees (euler="..."), MuJoCo's default, written out. -->
  <compiler angle="degree"/>
  <default>
    <default class="robot">
      <default class="chassis">
        <geom type="box" rgba="0.15 0.35 0.85 1" friction="0.3 0.005 0.0001"/>
      </default>
      <default class="wheel">
        <!-- High friction and condim 3: the wheels must not slip laterally when the robot turns. -->
        <geom type="cylinder" size="0.04 0.012" friction="1.5 0.005 0.0001" rgba="0.1 0.1 0.1 1"
              euler="90 0 0" mass="0.15"/>
        <joint type="hinge" axis="0 1 0" damping="0.0005" armature="0.0005"/>
      </default>
      <default class="caster">
        <!-- Low friction: the ball caster only carries load; it should not steer the robot. -->
        <geom type="sphere" size="0.02" friction="0.05 0.0001 0.0001" rgba="0.6 0.6 0.6 1" mass="0.05"/>
        <joint type="ball" damping="0.00005" armature="0.00005"/>
      </default>
      <default class="ray">
        <site type="sphere" size="0.008" rgba="1 0.8 0 1" group="2"/>
      </default>
      <default class="drive">
        <!-- Velocity servo on a wheel: torque = kv * (ctrl - qvel), saturated at forcerange (N m).
             ctrlrange in rad/s: 25 rad/s * 0.04 m = 1 m/s wheel speed. -->
        <velocity kv="0.5" ctrlrange="-25 25" forcerange="-1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- The env places the robot at its start pose on reset; this pose is the default layout's start. -->
    <body name="robot" pos="-2 -2 0.045" euler="0 0 45" childclass="robot">
      <freejoint name="robot_root"/>
      <!-- Chassis: 0.24 x 0.16 x 0.05 m, 1.2 kg; centre of mass between axle and caster. -->
      <geom name="chassis" class="chassis" size="0.12 0.08 0.025" pos="0 0 0.02" mass="1.2"/>
      <geom name="mast" class="chassis" size="0.015 0.03 0.04" pos="0.1 0 0.065" mass="0.05"/>
      <!-- Chase camera: follows the robot position from behind-left, world-aligned. -->
      <camera name="follow" mode="track" pos="-1.0 -1.0 1.3" xyaxes="0.7071 -0.7071 0 0.45 0.45 0.77"/>
      <site name="imu" pos="0 0 0.02" size="0.01" group="3"/>
      <!-- Rangefinders measure along their site's +z axis. Angles are set by the env (default +-45 deg);
           the orientations written here are the defaults. -->
      <site name="ray_left" class="ray" pos="0.12 0 0.1" zaxis="0.7071068 0.7071068 0"/>
      <site name="ray_front" class="ray" pos="0.12 0 0.1" zaxis="1 0 0"/>
      <site name="ray_right" class="ray" pos="0.12 0 0.1" zaxis="0.7071068 -0.7071068 0"/>
      <body name="left_wheel" pos="0.03 0.1 0">
        <joint name="left_wheel" class="wheel"/>
        <geom name="left_wheel" class="wheel"/>
      </body>
      <body name="right_wheel" pos="0.03 -0.1 0">
        <joint name="right_wheel" class="wheel"/>
        <geom name="right_wheel" class="wheel"/>
      </body>
      <body name="caster" pos="-0.09 0 -0.02">
        <joint name="caster" class="caster"/>
        <geom name="caster" class="caster"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="left_wheel" joint="left_wheel" class="drive"/>
    <velocity name="right_wheel" joint="right_wheel" class="drive"/>
  </actuator>

  <sensor>
    <rangefinder name="range_left" site="ray_left"/>
    <rangefinder name="range_front" site="ray_front"/>
    <rangefinder name="range_right" site="ray_right"/>
    <velocimeter name="body_velocity" site="imu"/>
    <gyro name="body_gyro" site="imu"/>
  </sensor>
</mujoco>
