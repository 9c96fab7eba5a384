<!--
  KUKA LWR 4+ with a wrist force/torque sensor body (no tool: wtp attaches the tool at run time).
  Kinematics, limits and inertial data: see README.md beside this file for every number's source.
  Frames: the base mounting face is this model's origin; z up; at q = 0 the arm points straight up.
  Joint axes along the chain: z, -y, z, +y, z, -y, z (the convention of the AUTh/robamine model).
-->
<mujoco model="lwr4plus">
  <compiler angle="radian" autolimits="true"/>
  <!-- Euler without joint damping is explicit: the accelerations that MuJoCo reports (and that its force
       sensors use) are the ones it integrates. An implicit integrator would make them disagree. -->
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81"/>

  <default>
    <default class="lwr">
      <joint type="hinge" armature="0.02" damping="0"/>
      <!-- joint torque motors: wtp's joint position servo (wtp/sim.py) computes the torques -->
      <motor ctrllimited="false" forcelimited="true"/>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" rgba="0.93 0.47 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="lwr">
      <inertial pos="0 0 0.0564" mass="1.459" diaginertia="0.00388 0.00296 0.00296"/>
      <geom class="visual" type="cylinder" size="0.07 0.055" pos="0 0 0.055"/>
      <body name="link1" pos="0 0 0.1105">
        <inertial pos="0 0.0387 0.1519" quat="-0.696437 0.122373 0.122373 0.696437" mass="2.598"
                  diaginertia="0.01432 0.01406 0.00483"/>
        <joint name="joint1" axis="0 0 1" range="-2.967060 2.967060" actuatorfrcrange="-176 176"/>
        <geom class="visual" size="0.06" fromto="0 0 0 0 0 0.2"/>
        <body name="link2" pos="0 0 0.2">
          <inertial pos="0 -0.0371 0.0615" quat="0.137096 0.693691 0.693688 -0.137095" mass="2.613"
                    diaginertia="0.01675 0.01618 0.00449"/>
          <joint name="joint2" axis="0 -1 0" range="-2.094395 2.094395" actuatorfrcrange="-176 176"/>
          <geom class="visual" size="0.06" fromto="0 0 0 0 0 0.2"/>
          <body name="link3" pos="0 0 0.2">
            <inertial pos="0 -0.0387 0.1519" quat="0.696437 0.122373 -0.122373 0.696437" mass="2.598"
                      diaginertia="0.01432 0.01406 0.00483"/>
            <joint name="joint3" axis="0 0 1" range="-2.967060 2.967060" actuatorfrcrange="-100 100"/>
            <geom class="visual" size="0.06" fromto="0 0 0 0 0 0.2"/>
            <body name="link4" pos="0 0 0.2">
              <inertial pos="0 0.0371 0.0615" quat="0.137095 -0.693688 0.693691 0.137096" mass="2.613"
                        diaginertia="0.01675 0.01618 0.00449"/>
              <joint name="joint4" axis="0 1 0" range="-2.094395 2.094395" actuatorfrcrange="-100 100"/>
              <geom class="visual" size="0.06" fromto="0 0 0 0 0 0.2"/>
              <body name="link5" pos="0 0 0.2">
                <inertial pos="0.0004 0.0296 0.1109" quat="-0.693561 0.160821 0.152957 0.685357" mass="1.941"
                          diaginertia="0.00995 0.00893 0.00301"/>
                <joint name="joint5" axis="0 0 1" range="-2.967060 2.967060" actuatorfrcrange="-100 100"/>
                <geom class="visual" size="0.055" fromto="0 0 0 0 0 0.19"/>
                <body name="link6" pos="0 0 0.19">
                  <inertial pos="0 -0.0140 -0.0012" quat="-0.479635 -0.519656 0.478758 0.520288" mass="1.277"
                            diaginertia="0.00286 0.00247 0.00232"/>
                  <joint name="joint6" axis="0 -1 0" range="-2.094395 2.094395" actuatorfrcrange="-38 38"/>
                  <geom class="visual" type="sphere" size="0.06"/>
                  <body name="link7" pos="0 0 0.078">
                    <inertial pos="0 0 -0.0087" quat="-0.270598 0.653281 0.270598 0.653281" mass="0.070"
                              diaginertia="4.7e-05 2.5e-05 2.5e-05"/>
                    <joint name="joint7" axis="0 0 1" range="-2.967060 2.967060" actuatorfrcrange="-38 38"/>
                    <geom class="visual" type="cylinder" size="0.035 0.006" pos="0 0 -0.006" rgba="0.3 0.3 0.3 1"/>
                    <site name="flange" pos="0 0 0" size="0.005" group="3"/>
                    <!-- IIT FTSens: 0.122 kg, diameter 45 mm, height 18.4 mm; measuring frame on its tool-side face -->
                    <body name="ft_sensor_body" pos="0 0 0">
                      <inertial pos="0 0 0.0092" mass="0.122" diaginertia="1.89e-05 1.89e-05 3.09e-05"/>
                      <geom class="visual" type="cylinder" size="0.0225 0.0092" pos="0 0 0.0092" rgba="0.6 0.6 0.65 1"/>
                      <site name="ft_sensor" pos="0 0 0.0184" size="0.004" group="3"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="actuator1" class="lwr" joint="joint1" forcerange="-176 176"/>
    <motor name="actuator2" class="lwr" joint="joint2" forcerange="-176 176"/>
    <motor name="actuator3" class="lwr" joint="joint3" forcerange="-100 100"/>
    <motor name="actuator4" class="lwr" joint="joint4" forcerange="-100 100"/>
    <motor name="actuator5" class="lwr" joint="joint5" forcerange="-100 100"/>
    <motor name="actuator6" class="lwr" joint="joint6" forcerange="-38 38"/>
    <motor name="actuator7" class="lwr" joint="joint7" forcerange="-38 38"/>
  </actuator>

  <!-- Limits that MJCF has no field for, read by wtp (joint1..joint7). Velocity: CentroEPiaggio/kuka-lwr
       (110 110 128 128 204 184 184 deg/s); acceleration: chosen by wtp, no public source; jerk: the acceleration
       reached in 10 ms (jerk = acceleration / 0.01 s), derivation in README.md. -->
  <custom>
    <numeric name="velocity_limit" data="1.919862 1.919862 2.234021 2.234021 3.560472 3.211406 3.211406"/>
    <numeric name="acceleration_limit" data="8 8 10 10 12 12 12"/>
    <numeric name="jerk_limit" data="800 800 1000 1000 1200 1200 1200"/>
  </custom>

  <keyframe>
    <key name="home" qpos="0 -0.531 0 1.512 0 -1.099 0"/>
  </keyframe>
</mujoco>
