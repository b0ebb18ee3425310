<!--
  S500 quadcopter (Jing et al., Drones 2023, Table 1), MuJoCo z-up world, FLU body frame.
  Units: m, kg, s, N. Every element is named; the names are quadsmc_gym/mjcf_names.py.
  The numbers below equal quadsmc_gym.vehicle.S500 (tests/test_assets.py checks every one), and
  quadsmc_gym/plant/mujoco_scene.py rewrites them from a VehicleParams at load time, so the
  Python dataclass stays the single source. See assets/README.md for frames, rotor order and
  spin, and the provenance of every number.

  Rotor order (PX4 quad-x), FRD position (l/sqrt2 = 0.1767767 m) -> FLU position here:
    1 front-right CCW   FRD (+a, +a, -0.04) -> FLU (+a, -a, +0.04)
    2 rear-left   CCW   FRD (-a, -a, -0.04) -> FLU (-a, +a, +0.04)
    3 front-left  CW    FRD (+a, -a, -0.04) -> FLU (+a, +a, +0.04)
    4 rear-right  CW    FRD (-a, +a, -0.04) -> FLU (-a, -a, +0.04)
  Actuator i: force = ctrl along site +z (up) and torque = ctrl * gear[5] about site z; with
  ctrl = Tmax u the torque is Qmax u. A CCW rotor gives +Qmax u about FRD +z (down), i.e. about
  FLU -z: gear[5] = -Qmax/Tmax = -0.015625 m for rotors 1, 2 and +0.015625 m for rotors 3, 4.
-->
<mujoco model="s500">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="s500">
      <!-- vehicle geoms: contype 2, conaffinity 1 -> collide with the chamber (contype 1), not
           with the payload ball (contype 4, conaffinity 1). -->
      <geom contype="2" conaffinity="1" group="2" rgba="0.15 0.15 0.17 1"/>
      <site group="4" rgba="1 0.2 0.2 1" size="0.006"/>
      <default class="s500_visual">
        <geom contype="0" conaffinity="0" group="1" mass="0"/>
      </default>
      <default class="s500_foot">
        <!-- constant impedance d = 0.95, time constant 0.02 s: the landed equilibrium
             penetration is (1 - d) g tc^2 / 4 = 49.05 um (four feet), built into the foot
             spheres so that the vehicle stands still at reset (assets/README.md). -->
        <geom type="sphere" size="0.012" priority="1" solref="0.02 1" solimp="0.95 0.95 0.001 0.5 2"
              friction="1 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="s500" pos="0 0 0.12" childclass="s500">
      <freejoint name="s500_free"/>
      <!-- Table 1: m = 1.300 kg, Jx, Jy, Jz = 0.015, 0.016, 0.029 kg m^2, CM at the body origin.
           Explicit: geoms carry no mass. -->
      <inertial pos="0 0 0" mass="1.3" diaginertia="0.015 0.016 0.029"/>

      <geom name="hub" type="box" size="0.07 0.07 0.012" pos="0 0 0"/>
      <geom name="battery" type="box" size="0.07 0.035 0.018" pos="0 0 -0.03"
            rgba="0.2 0.3 0.6 1"/>
      <geom name="arm_1" type="capsule" size="0.01" fromto="0 0 0 0.1767767 -0.1767767 0"
            rgba="0.8 0.15 0.1 1"/>
      <geom name="arm_2" type="capsule" size="0.01" fromto="0 0 0 -0.1767767 0.1767767 0"/>
      <geom name="arm_3" type="capsule" size="0.01" fromto="0 0 0 0.1767767 0.1767767 0"
            rgba="0.8 0.15 0.1 1"/>
      <geom name="arm_4" type="capsule" size="0.01" fromto="0 0 0 -0.1767767 -0.1767767 0"/>

      <geom name="motor_1" type="cylinder" size="0.014 0.015" pos="0.1767767 -0.1767767 0.02"/>
      <geom name="motor_2" type="cylinder" size="0.014 0.015" pos="-0.1767767 0.1767767 0.02"/>
      <geom name="motor_3" type="cylinder" size="0.014 0.015" pos="0.1767767 0.1767767 0.02"/>
      <geom name="motor_4" type="cylinder" size="0.014 0.015" pos="-0.1767767 -0.1767767 0.02"/>

      <!-- 10-inch propellers (radius 0.127 m), drawing only. CCW blue, CW green. -->
      <geom name="prop_1" class="s500_visual" type="cylinder" size="0.127 0.002"
            pos="0.1767767 -0.1767767 0.04" rgba="0.2 0.4 0.9 0.35"/>
      <geom name="prop_2" class="s500_visual" type="cylinder" size="0.127 0.002"
            pos="-0.1767767 0.1767767 0.04" rgba="0.2 0.4 0.9 0.35"/>
      <geom name="prop_3" class="s500_visual" type="cylinder" size="0.127 0.002"
            pos="0.1767767 0.1767767 0.04" rgba="0.2 0.8 0.3 0.35"/>
      <geom name="prop_4" class="s500_visual" type="cylinder" size="0.127 0.002"
            pos="-0.1767767 -0.1767767 0.04" rgba="0.2 0.8 0.3 0.35"/>

      <!-- Landing gear: one leg under each motor; the foot sites are the nominal soles at
           cm_height_landed = 0.12 m below the CM (FLU z = -0.12); each foot sphere reaches
           49.05 um lower (the contact's equilibrium penetration). leg_rr (under motor 4) carries
           the offset payload string at foot_rr. -->
      <geom name="leg_fr" type="capsule" size="0.005"
            fromto="0.1767767 -0.1767767 0 0.1767767 -0.1767767 -0.10804905"/>
      <geom name="leg_rl" type="capsule" size="0.005"
            fromto="-0.1767767 0.1767767 0 -0.1767767 0.1767767 -0.10804905"/>
      <geom name="leg_fl" type="capsule" size="0.005"
            fromto="0.1767767 0.1767767 0 0.1767767 0.1767767 -0.10804905"/>
      <geom name="leg_rr" type="capsule" size="0.005"
            fromto="-0.1767767 -0.1767767 0 -0.1767767 -0.1767767 -0.10804905"/>
      <geom name="foot_geom_fr" class="s500_foot" pos="0.1767767 -0.1767767 -0.10804905"/>
      <geom name="foot_geom_rl" class="s500_foot" pos="-0.1767767 0.1767767 -0.10804905"/>
      <geom name="foot_geom_fl" class="s500_foot" pos="0.1767767 0.1767767 -0.10804905"/>
      <geom name="foot_geom_rr" class="s500_foot" pos="-0.1767767 -0.1767767 -0.10804905"/>
      <site name="foot_fr" pos="0.1767767 -0.1767767 -0.12"/>
      <site name="foot_rl" pos="-0.1767767 0.1767767 -0.12"/>
      <site name="foot_fl" pos="0.1767767 0.1767767 -0.12"/>
      <site name="foot_rr" pos="-0.1767767 -0.1767767 -0.12"/>

      <!-- Rotor hubs: thrust along site +z (body up); sites share the body orientation. -->
      <site name="rotor_1" pos="0.1767767 -0.1767767 0.04"/>
      <site name="rotor_2" pos="-0.1767767 0.1767767 0.04"/>
      <site name="rotor_3" pos="0.1767767 0.1767767 0.04"/>
      <site name="rotor_4" pos="-0.1767767 -0.1767767 0.04"/>
      <site name="imu" pos="0 0 0"/>

      <!-- Chase camera: follows the CM, keeps its world orientation, behind (south) and above. -->
      <camera name="chase" mode="trackcom" pos="-0.8 0 0.4" xyaxes="0 -1 0 0.5 0 1" fovy="60"/>
    </body>
  </worldbody>

  <actuator>
    <!-- force [N] = ctrl; the plant writes ctrl = Tmax u (u from quadsmc_gym.plant.motors). -->
    <motor name="thrust_1" site="rotor_1" gear="0 0 1 0 0 -0.015625"/>
    <motor name="thrust_2" site="rotor_2" gear="0 0 1 0 0 -0.015625"/>
    <motor name="thrust_3" site="rotor_3" gear="0 0 1 0 0 0.015625"/>
    <motor name="thrust_4" site="rotor_4" gear="0 0 1 0 0 0.015625"/>
  </actuator>
</mujoco>
