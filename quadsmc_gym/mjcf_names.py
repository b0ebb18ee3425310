"""Every MJCF element name of the S500 scene, defined once (assets/s500.xml, assets/chamber.xml,
and the payload pieces that :mod:`quadsmc_gym.plant.mujoco_scene` adds with ``mujoco.MjSpec``).

Per-rotor and per-leg tuples are in PX4 quad-x order: 1 front-right, 2 rear-left, 3 front-left,
4 rear-right. Tests check that every name here exists in the compiled model and that every named
element of the model is listed here.
"""

from __future__ import annotations

__all__ = [
    "ACTUATORS",
    "ARMS",
    "CAMERAS",
    "CAM_CHASE",
    "CAM_FRONT",
    "CAM_SIDE",
    "CAM_TOP",
    "CEILING",
    "CHAMBER_FILE",
    "CHAMBER_GEOMS",
    "FAN_BODY",
    "FAN_GEOMS",
    "FAN_OUTLET_SITE",
    "FLOOR",
    "FOOT_GEOMS",
    "FOOT_SITES",
    "IMU_SITE",
    "LEGS",
    "LIGHTS",
    "MATERIALS",
    "MOTORS",
    "PAYLOAD_ANCHOR_SITE",
    "PAYLOAD_BODY",
    "PAYLOAD_GEOM",
    "PAYLOAD_JOINT",
    "PAYLOAD_ROD_GEOM",
    "PAYLOAD_SITE",
    "PAYLOAD_TENDON",
    "PROPS",
    "ROTOR_SITES",
    "TEXTURES",
    "VEHICLE_BODY",
    "VEHICLE_FILE",
    "VEHICLE_FRAME_GEOMS",
    "VEHICLE_JOINT",
    "WALLS",
]

# --------------------------------------------------------------------------- files
VEHICLE_FILE = "s500.xml"
CHAMBER_FILE = "chamber.xml"

# --------------------------------------------------------------------------- vehicle (s500.xml)
VEHICLE_BODY = "s500"
VEHICLE_JOINT = "s500_free"
ROTOR_SITES = ("rotor_1", "rotor_2", "rotor_3", "rotor_4")
ACTUATORS = ("thrust_1", "thrust_2", "thrust_3", "thrust_4")
ARMS = ("arm_1", "arm_2", "arm_3", "arm_4")
MOTORS = ("motor_1", "motor_2", "motor_3", "motor_4")
PROPS = ("prop_1", "prop_2", "prop_3", "prop_4")
LEGS = ("leg_fr", "leg_rl", "leg_fl", "leg_rr")
FOOT_GEOMS = ("foot_geom_fr", "foot_geom_rl", "foot_geom_fl", "foot_geom_rr")
FOOT_SITES = ("foot_fr", "foot_rl", "foot_fl", "foot_rr")
VEHICLE_FRAME_GEOMS = ("hub", "battery")
IMU_SITE = "imu"
CAM_CHASE = "chase"

# --------------------------------------------------------------------------- chamber.xml
FLOOR = "floor"
WALLS = ("wall_north", "wall_south", "wall_east", "wall_west")
CEILING = "ceiling"
CHAMBER_GEOMS = (FLOOR, *WALLS, CEILING)
FAN_BODY = "fan"
FAN_GEOMS = ("fan_housing", "fan_hub", "fan_stand", "fan_foot")
FAN_OUTLET_SITE = "fan_outlet"
CAM_TOP = "top"
CAM_FRONT = "front"
CAM_SIDE = "side"
CAMERAS = (CAM_CHASE, CAM_TOP, CAM_FRONT, CAM_SIDE)
LIGHTS = ("ceiling_light",)
MATERIALS = ("floor_mat", "wall_mat", "fan_mat")
TEXTURES = ("floor_tex",)

# --------------------------------------------------------------------------- payload (MjSpec)
PAYLOAD_BODY = "payload"
PAYLOAD_JOINT = "payload_joint"  # free joint (string="tendon") or ball joint (string="rod")
PAYLOAD_GEOM = "payload_ball"
PAYLOAD_SITE = "payload_knot"  # the string's end on the ball (its centre)
PAYLOAD_ANCHOR_SITE = "payload_anchor"  # added when no vehicle site sits at the attach point
PAYLOAD_TENDON = "payload_string"  # string="tendon"
PAYLOAD_ROD_GEOM = "payload_rod"  # drawing of the link, string="rod"
