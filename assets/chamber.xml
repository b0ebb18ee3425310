<!--
  The closed test chamber of Jing et al. (Drones 2023, section 4): 2.15 m (x, north) by 2.20 m
  (y) by 2.30 m (height), floor, four walls and ceiling collidable, with the stationary fan near
  the north wall and the S500 (included from s500.xml). MuJoCo z-up world: x north, y west,
  z up; origin at the centre of the floor (NED origin). Units m, kg, s. Every element is named
  (quadsmc_gym/mjcf_names.py). Walls are 0.05 m thick boxes whose inner faces bound the chamber.
  See assets/README.md.
-->
<mujoco model="s500_chamber">
  <compiler angle="radian" autolimits="true"/>
  <!-- 2 ms physics step (two per 250 Hz control tick); explicit Euler is stable here and the
       cheapest (docs: ../shared/design/mujoco-notes.md). No built-in fluid model: drag and wind
       are computed by the plant and applied as external forces. -->
  <option timestep="0.002" gravity="0 0 -9.81" integrator="Euler" density="0" viscosity="0"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="200" elevation="-20"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.55 0.55 0.55" rgb2="0.45 0.45 0.45"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="4 4" reflectance="0.05"/>
    <material name="wall_mat" rgba="0.85 0.85 0.88 0.25"/>
    <material name="fan_mat" rgba="0.3 0.3 0.32 1"/>
  </asset>

  <default>
    <default class="chamber">
      <!-- contype 1, conaffinity 1: collides with the vehicle (2/1) and the payload ball (4/1). -->
      <geom contype="1" conaffinity="1" group="0" material="wall_mat"/>
    </default>
    <default class="fan_visual">
      <geom contype="0" conaffinity="0" group="1" material="fan_mat"/>
    </default>
  </default>

  <include file="s500.xml"/>

  <worldbody>
    <light name="ceiling_light" pos="0 0 2.2" dir="0 0 -1" directional="false" diffuse="0.6 0.6 0.6"
           castshadow="true"/>

    <geom name="floor" class="chamber" type="plane" size="1.075 1.1 0.05" material="floor_mat"/>
    <!-- inner faces: x = +-1.075 (north/south), y = +-1.10 (MuJoCo +y is west), z = 2.30 -->
    <geom name="wall_north" class="chamber" type="box" size="0.025 1.15 1.175" pos="1.1 0 1.15"/>
    <geom name="wall_south" class="chamber" type="box" size="0.025 1.15 1.175" pos="-1.1 0 1.15"/>
    <geom name="wall_east" class="chamber" type="box" size="1.125 0.025 1.175" pos="0 -1.125 1.15"/>
    <geom name="wall_west" class="chamber" type="box" size="1.125 0.025 1.175" pos="0 1.125 1.15"/>
    <geom name="ceiling" class="chamber" type="box" size="1.125 1.15 0.025" pos="0 0 2.325"/>

    <!-- The fan: NED (0.9, 0.345, -1.0) -> MuJoCo (0.9, -0.345, 1.0), 21 deg east of the vehicle's
         +x axis as seen from the hover point (the paper's observer saw the wind from the north-east,
         about 21 deg, Figure 22). Its body x axis is the blowing direction, aimed at the hover
         point (0, 0, 1) m. Drawing only: the flow is quadsmc_gym.world.wind's business. -->
    <body name="fan" pos="0.9 -0.345 1.0" quat="0.18200808 0 0 0.98329703">
      <geom name="fan_housing" class="fan_visual" type="cylinder" size="0.10 0.04" zaxis="1 0 0"/>
      <geom name="fan_hub" class="fan_visual" type="cylinder" size="0.04 0.05" zaxis="1 0 0"
            rgba="0.1 0.1 0.1 1"/>
      <geom name="fan_stand" class="fan_visual" type="capsule" size="0.015" fromto="0 0 0 0 0 -0.98"/>
      <geom name="fan_foot" class="fan_visual" type="cylinder" size="0.10 0.01" pos="0 0 -0.99"/>
      <site name="fan_outlet" pos="0.04 0 0" size="0.01" group="4"/>
    </body>

    <!-- Fixed cameras (z-up world): top looks down with north up; front sits by the north wall
         looking south at the vehicle's face; side sits by the east wall looking west. -->
    <camera name="top" pos="0 0 2.25" xyaxes="0 -1 0 1 0 0" fovy="60"/>
    <camera name="front" pos="1.0 0.35 1.2" xyaxes="0 1 0 -0.15 0 1" fovy="75"/>
    <camera name="side" pos="0 -1.05 1.2" xyaxes="1 0 0 0 0.15 1" fovy="80"/>
  </worldbody>
</mujoco>
