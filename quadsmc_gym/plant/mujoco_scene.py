"""Build the MuJoCo scene of the S500 in its chamber from the MJCF assets and a VehicleParams.

:func:`build_spec` loads ``assets/chamber.xml`` (which includes ``assets/s500.xml``) into a
``mujoco.MjSpec``, rewrites every vehicle number from the :class:`VehicleParams` (mass, inertia,
rotor sites, arm and leg geometry, actuator gears, gravity), then attaches the payload, so one
vehicle file serves every variant:

* ``string="tendon"`` (default): a free ball tied to the anchor by a spatial tendon limited to
  ``[0, length]``. The string pulls only when taut: the ball can rest on the floor before
  take-off, go slack and snap taut.
* ``string="rod"``: the ball on a massless rigid link (a ball joint at the anchor), cheaper
  but it also pushes, so the ball cannot lie on the floor beside a landed vehicle.

All conversions between NED/FRD and MuJoCo's z-up FLU go through :mod:`quadsmc_gym.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from quadsmc_gym import mjcf_names as names
from quadsmc_gym.assets import asset_path
from quadsmc_gym.frames import ned_to_mj
from quadsmc_gym.vehicle import S500, VehicleParams
from quadsmc_gym.world.payload import Payload, payload_from_name

__all__ = [
    "STRING_MODELS",
    "SceneInfo",
    "build_model",
    "build_spec",
    "contact_penetration",
    "scene_info",
]

STRING_MODELS = ("tendon", "rod")
"""Allowed ``string`` arguments: a slack-capable tendon, or a rigid massless rod."""

_SITE_MATCH_TOL = 1e-9  # m: an existing vehicle site this close to the attach point is reused
# The string's limit: constant impedance 0.95 and a 20 ms time constant (MuJoCo's default
# stiffness): a static stretch of (1 - d) invweight0 m g tc^2, about 0.3 mm under the ball, and
# about 8 mm on a snap (../shared/design/mujoco-notes.md).
_STRING_SOLREF = (0.02, 1.0)
_STRING_SOLIMP = (0.95, 0.95, 0.001, 0.5, 2.0)


def contact_penetration(solref: np.ndarray, solimp: np.ndarray, g: float,
                        n_contacts: int) -> float:
    """Equilibrium penetration [m] of a body resting on ``n_contacts`` equal contacts.

    For a soft contact of constant impedance d (solimp dmin = dmax), time constant tc and damping
    ratio zeta (solref), MuJoCo's steady state under gravity is
    ``r = (1 - d) g tc^2 zeta^2 / n`` (independent of mass and inertia; measured, see
    assets/README.md). Raises ValueError for a position-dependent impedance.
    """
    d0, d1 = float(solimp[0]), float(solimp[1])
    if d0 != d1:
        raise ValueError(f"contact impedance must be constant (solimp dmin == dmax), got {solimp}")
    tc, zeta = float(solref[0]), float(solref[1])
    if tc <= 0:
        raise ValueError(f"solref must use the (timeconst, dampratio) form, got {solref}")
    return (1.0 - d0) * g * tc * tc * zeta * zeta / n_contacts


def _apply_vehicle(spec: mujoco.MjSpec, vehicle: VehicleParams) -> None:
    """Rewrite the vehicle numbers of the loaded spec from ``vehicle``."""
    spec.option.gravity = [0.0, 0.0, -vehicle.g]
    body = spec.body(names.VEHICLE_BODY)
    body.explicitinertial = True
    body.mass = vehicle.m
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.inertia = vehicle.inertia.tolist()
    body.pos = ned_to_mj(np.array([0.0, 0.0, -vehicle.cm_height_landed])).tolist()

    rotors = ned_to_mj(vehicle.motor_positions_frd)  # (4, 3) FLU
    ratio = vehicle.Qmax / vehicle.Tmax
    foot_class = spec.geom(names.FOOT_GEOMS[0])
    pen = contact_penetration(foot_class.solref, foot_class.solimp, vehicle.g, 4)
    for i in range(4):
        x, y, z = rotors[i]
        spec.site(names.ROTOR_SITES[i]).pos = [x, y, z]
        # FRD yaw reaction +spin Qmax u about +z(down) is -spin Qmax u about FLU +z.
        spec.actuator(names.ACTUATORS[i]).gear = [0.0, 0.0, 1.0, 0.0, 0.0,
                                                  -vehicle.motor_spin[i] * ratio]
        spec.geom(names.ARMS[i]).fromto = [0.0, 0.0, 0.0, x, y, 0.0]
        spec.geom(names.MOTORS[i]).pos = [x, y, z / 2.0]
        spec.geom(names.PROPS[i]).pos = [x, y, z]
        foot = spec.geom(names.FOOT_GEOMS[i])
        zc = -(vehicle.cm_height_landed + pen - foot.size[0])  # sphere bottom at sole - pen
        foot.pos = [x, y, zc]
        spec.geom(names.LEGS[i]).fromto = [x, y, 0.0, x, y, zc]
        spec.site(names.FOOT_SITES[i]).pos = [x, y, -vehicle.cm_height_landed]


def _anchor_site(spec: mujoco.MjSpec, attach_flu: np.ndarray) -> str:
    """Name of a vehicle site at ``attach_flu`` (reusing a foot site), adding one if needed."""
    for site_name in (*names.FOOT_SITES, names.IMU_SITE):
        if np.max(np.abs(np.asarray(spec.site(site_name).pos) - attach_flu)) < _SITE_MATCH_TOL:
            return site_name
    spec.body(names.VEHICLE_BODY).add_site(name=names.PAYLOAD_ANCHOR_SITE,
                                           pos=attach_flu.tolist(), size=[0.004],
                                           rgba=[1, 0.6, 0, 1], group=4)
    return names.PAYLOAD_ANCHOR_SITE


def _ball_geom(body: mujoco.MjsBody, payload: Payload, pos: list[float]) -> None:
    # contype 4, conaffinity 1: collides with the chamber (1/1), not with the vehicle (2/1).
    # Same constant-impedance contact as the feet, with priority so the floor's defaults do not
    # mix in: resting penetration (1 - d) g tc^2 (contact_penetration, one contact).
    body.add_geom(name=names.PAYLOAD_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                  size=[payload.radius, 0, 0], pos=pos, contype=4, conaffinity=1, priority=1,
                  solref=[0.02, 1.0], solimp=[0.95, 0.95, 0.001, 0.5, 2.0],
                  friction=[1.0, 0.005, 0.0001], rgba=[0.85, 0.1, 0.1, 1], mass=0.0,
                  group=2)
    body.add_site(name=names.PAYLOAD_SITE, pos=pos, size=[0.003], group=4)


def _apply_payload(spec: mujoco.MjSpec, payload: Payload, string: str) -> None:
    attach_flu = ned_to_mj(payload.attach)
    anchor = _anchor_site(spec, attach_flu)
    i_ball = 0.4 * payload.mass * payload.radius**2  # solid sphere, kg m^2
    if string == "tendon":
        # qpos0 (where mj_setConst evaluates tendon_invweight0): hanging under the landed anchor
        anchor0 = np.asarray(spec.body(names.VEHICLE_BODY).pos) + attach_flu
        ball = spec.worldbody.add_body(name=names.PAYLOAD_BODY,
                                       pos=(anchor0 - [0.0, 0.0, payload.length]).tolist())
        ball.add_freejoint(name=names.PAYLOAD_JOINT)
        ball.explicitinertial = True
        ball.mass = payload.mass
        ball.ipos = [0.0, 0.0, 0.0]
        ball.iquat = [1.0, 0.0, 0.0, 0.0]
        ball.inertia = [i_ball] * 3
        _ball_geom(ball, payload, [0.0, 0.0, 0.0])
        tendon = spec.add_tendon(name=names.PAYLOAD_TENDON, limited=True,
                                 range=[0.0, payload.length], width=0.0015,
                                 rgba=[0.9, 0.9, 0.8, 1], solref_limit=list(_STRING_SOLREF),
                                 solimp_limit=list(_STRING_SOLIMP))
        tendon.wrap_site(anchor)
        tendon.wrap_site(names.PAYLOAD_SITE)
    else:  # rod
        vehicle = spec.body(names.VEHICLE_BODY)
        ball = vehicle.add_body(name=names.PAYLOAD_BODY, pos=attach_flu.tolist())
        ball.add_joint(name=names.PAYLOAD_JOINT, type=mujoco.mjtJoint.mjJNT_BALL)
        ball.explicitinertial = True
        ball.mass = payload.mass
        ball.ipos = [0.0, 0.0, -payload.length]
        ball.iquat = [1.0, 0.0, 0.0, 0.0]
        ball.inertia = [i_ball] * 3
        _ball_geom(ball, payload, [0.0, 0.0, -payload.length])
        ball.add_geom(name=names.PAYLOAD_ROD_GEOM, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[0.0, 0.0, 0.0, 0.0, 0.0, -payload.length], size=[0.0015, 0, 0],
                      contype=0, conaffinity=0, mass=0.0, rgba=[0.9, 0.9, 0.8, 1], group=1)


def build_spec(vehicle: VehicleParams = S500, payload: str | Payload | None = None,
               string: str = "tendon") -> mujoco.MjSpec:
    """The chamber scene with the vehicle numbers of ``vehicle`` and the payload attached.

    Args:
        vehicle: the vehicle's parameters (mass, inertia, geometry, rotor constants, g).
        payload: None, ``"cm"``, ``"offset"`` or a :class:`Payload`.
        string: ``"tendon"`` (slack-capable string) or ``"rod"`` (rigid massless link).
    """
    if string not in STRING_MODELS:
        raise ValueError(f"unknown string model {string!r}; allowed: {STRING_MODELS}")
    pl = payload_from_name(payload, vehicle)
    spec = mujoco.MjSpec.from_file(str(asset_path(names.CHAMBER_FILE)))
    _apply_vehicle(spec, vehicle)
    if pl is not None:
        _apply_payload(spec, pl, string)
    return spec


def build_model(vehicle: VehicleParams = S500, payload: str | Payload | None = None,
                string: str = "tendon") -> mujoco.MjModel:
    """Compiled :func:`build_spec`."""
    return build_spec(vehicle, payload, string).compile()


@dataclass(frozen=True)
class SceneInfo:
    """Indices into a compiled scene that the plant needs (all ints are MuJoCo ids/addresses)."""

    vehicle_body: int
    vehicle_qpos: int  # first of 7: pos (3, MuJoCo world), quat (4, FLU -> world)
    vehicle_dof: int  # first of 6: lin. vel. (3, world), ang. vel. (3, body FLU)
    actuators: tuple[int, ...]
    payload_body: int | None
    payload_qpos: int | None  # free joint: 7 (tendon); ball joint: 4 (rod)
    payload_dof: int | None  # free joint: 6; ball joint: 3
    payload_string: str | None
    anchor_site: int | None
    foot_penetration: float  # m, built into the feet
    ball_penetration: float  # m, resting penetration of the ball on the floor


def scene_info(model: mujoco.MjModel, string: str | None) -> SceneInfo:
    """Look up the ids the plant uses; ``string`` is None without payload."""
    def oid(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise ValueError(f"MJCF element {name!r} missing from the model")
        return i

    jv = oid(mujoco.mjtObj.mjOBJ_JOINT, names.VEHICLE_JOINT)
    act = tuple(oid(mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in names.ACTUATORS)
    foot = oid(mujoco.mjtObj.mjOBJ_GEOM, names.FOOT_GEOMS[0])
    g = float(-model.opt.gravity[2])
    foot_pen = contact_penetration(model.geom_solref[foot], model.geom_solimp[foot], g, 4)
    pb = pq = pd = anchor = None
    ball_pen = 0.0
    if string is not None:
        pb = oid(mujoco.mjtObj.mjOBJ_BODY, names.PAYLOAD_BODY)
        jp = oid(mujoco.mjtObj.mjOBJ_JOINT, names.PAYLOAD_JOINT)
        pq, pd = int(model.jnt_qposadr[jp]), int(model.jnt_dofadr[jp])
        ball = oid(mujoco.mjtObj.mjOBJ_GEOM, names.PAYLOAD_GEOM)
        ball_pen = contact_penetration(model.geom_solref[ball], model.geom_solimp[ball], g, 1)
        anchor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, names.PAYLOAD_ANCHOR_SITE)
        if anchor < 0:  # the anchor reused a vehicle site at the attach point
            if string == "tendon":
                t = oid(mujoco.mjtObj.mjOBJ_TENDON, names.PAYLOAD_TENDON)
                anchor = int(model.wrap_objid[model.tendon_adr[t]])
            else:
                vb = oid(mujoco.mjtObj.mjOBJ_BODY, names.VEHICLE_BODY)
                gap = np.abs(model.site_pos - model.body_pos[pb]).max(axis=1)
                anchor = int(np.flatnonzero((model.site_bodyid == vb)
                                            & (gap < _SITE_MATCH_TOL))[0])
    return SceneInfo(
        vehicle_body=oid(mujoco.mjtObj.mjOBJ_BODY, names.VEHICLE_BODY),
        vehicle_qpos=int(model.jnt_qposadr[jv]),
        vehicle_dof=int(model.jnt_dofadr[jv]),
        actuators=act,
        payload_body=pb,
        payload_qpos=pq,
        payload_dof=pd,
        payload_string=string,
        anchor_site=anchor,
        foot_penetration=foot_pen,
        ball_penetration=ball_pen,
    )
