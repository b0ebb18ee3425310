"""The MJCF assets: they load from the installed location, every number equals
quadsmc_gym.vehicle.S500, every element is named (once, in quadsmc_gym.mjcf_names), the chamber
has the paper's size, and the rotor actuators push and twist the way eq. 1 / eq. 3 say."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from quadsmc_gym import mjcf_names as names
from quadsmc_gym.assets import asset_dir
from quadsmc_gym.frames import mj_to_ned, ned_to_mj
from quadsmc_gym.plant.mujoco_plant import CHAMBER_HALF_X, CHAMBER_HALF_Y, CHAMBER_HEIGHT
from quadsmc_gym.plant.mujoco_scene import build_model, build_spec, contact_penetration
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.payload import payload_from_name

OBJ = mujoco.mjtObj
EXACT = 1e-12  # numbers written with 7+ digits in the XML or set from floats: rounding only
XML_DIGITS = 5e-8  # the XML writes l / sqrt(2) = 0.1767767 (7 digits)


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    assert i >= 0, f"{name!r} missing"
    return i


@pytest.fixture(scope="module")
def raw_vehicle() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(asset_dir() / names.VEHICLE_FILE))


@pytest.fixture(scope="module")
def raw_scene() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(asset_dir() / names.CHAMBER_FILE))


def test_assets_load_from_the_installed_location(raw_vehicle, raw_scene):
    # asset_dir() is what an installed wheel (quadsmc_gym/assets) or a checkout (assets/) uses;
    # tests/test_packaging.py covers the installed wheel itself.
    d = asset_dir()
    assert (d / names.VEHICLE_FILE).is_file() and (d / names.CHAMBER_FILE).is_file()
    assert (d / "README.md").is_file()
    assert raw_vehicle.nbody == 2  # world + s500
    assert raw_scene.nu == 4 and raw_scene.ncam == 4


@pytest.mark.parametrize("source", ["raw_vehicle", "raw_scene", "built"])
def test_vehicle_numbers_equal_s500(source, request):
    """The XML's own numbers, and the scene built from S500, equal Table 1 and vehicle.py."""
    m = build_model(S500) if source == "built" else request.getfixturevalue(source)
    b = _id(m, OBJ.mjOBJ_BODY, names.VEHICLE_BODY)
    assert m.body_mass[b] == S500.m  # explicit inertial: exactly Table 1
    np.testing.assert_array_equal(m.body_inertia[b], S500.inertia)
    np.testing.assert_allclose(m.body_ipos[b], 0.0, atol=EXACT)  # CM at the body origin
    np.testing.assert_allclose(m.body_iquat[b], [1, 0, 0, 0], atol=EXACT)  # principal = body
    np.testing.assert_allclose(-m.opt.gravity[2], S500.g, rtol=EXACT)
    rotors = np.array([m.site_pos[_id(m, OBJ.mjOBJ_SITE, s)] for s in names.ROTOR_SITES])
    np.testing.assert_allclose(mj_to_ned(rotors), S500.motor_positions_frd, atol=XML_DIGITS)
    for i, a in enumerate(names.ACTUATORS):
        k = _id(m, OBJ.mjOBJ_ACTUATOR, a)
        assert m.actuator_trnid[k, 0] == _id(m, OBJ.mjOBJ_SITE, names.ROTOR_SITES[i])
        expect = [0, 0, 1, 0, 0, -S500.motor_spin[i] * S500.Qmax / S500.Tmax]
        np.testing.assert_allclose(m.actuator_gear[k], expect, atol=EXACT)
        assert m.actuator_gainprm[k, 0] == 1.0 and m.actuator_biastype[k] == 0
        assert m.actuator_dyntype[k] == 0  # motor lag lives in plant/motors.py, not MuJoCo
    # legs: under each motor, the foot site at the landed sole height, the sphere bottom lower by
    # the contact's equilibrium penetration
    foot = _id(m, OBJ.mjOBJ_GEOM, names.FOOT_GEOMS[0])
    pen = contact_penetration(m.geom_solref[foot], m.geom_solimp[foot], S500.g, 4)
    assert 0 < pen < 1e-4  # 49 um: a stiff contact
    for i in range(4):
        site = mj_to_ned(m.site_pos[_id(m, OBJ.mjOBJ_SITE, names.FOOT_SITES[i])])
        np.testing.assert_allclose(site[:2], S500.motor_positions_frd[i, :2], atol=XML_DIGITS)
        assert site[2] == pytest.approx(S500.cm_height_landed, abs=EXACT)
        g = _id(m, OBJ.mjOBJ_GEOM, names.FOOT_GEOMS[i])
        bottom = -m.geom_pos[g, 2] + m.geom_size[g, 0]  # FRD z of the sphere's lowest point
        assert bottom == pytest.approx(S500.cm_height_landed + pen, abs=1e-8)
    # the leg under motor 4 is the right-rear one (FRD x < 0, y > 0)
    rr = mj_to_ned(m.site_pos[_id(m, OBJ.mjOBJ_SITE, "foot_rr")])
    assert rr[0] < 0 < rr[1]


def test_built_scene_follows_another_vehicle():
    v = S500.replace(m=1.5, Jx=0.02, Jy=0.021, Jz=0.035, l=0.3, rotor_z=-0.05,
                     cm_height_landed=0.15, Qmax=0.2, g=9.8)
    m = build_model(v)
    b = _id(m, OBJ.mjOBJ_BODY, names.VEHICLE_BODY)
    assert m.body_mass[b] == 1.5
    np.testing.assert_array_equal(m.body_inertia[b], v.inertia)
    rotors = np.array([m.site_pos[_id(m, OBJ.mjOBJ_SITE, s)] for s in names.ROTOR_SITES])
    np.testing.assert_allclose(mj_to_ned(rotors), v.motor_positions_frd, atol=EXACT)
    k = _id(m, OBJ.mjOBJ_ACTUATOR, names.ACTUATORS[0])
    assert m.actuator_gear[k, 5] == pytest.approx(-0.2 / 9.6, rel=EXACT)
    assert m.opt.gravity[2] == -9.8
    rr = mj_to_ned(m.site_pos[_id(m, OBJ.mjOBJ_SITE, "foot_rr")])
    np.testing.assert_allclose(rr, [-0.3 / math.sqrt(2), 0.3 / math.sqrt(2), 0.15], atol=EXACT)


def test_rotor_actuators_push_and_twist_as_the_allocation_matrix():
    """One motor at 1 N of ctrl must give the body wrench of VehicleParams.wrench_matrix / Tmax
    (read from qfrc_actuator: free-joint force in the world, torque in body FLU)."""
    m = build_model(S500)
    d = mujoco.MjData(m)
    for i in range(4):
        mujoco.mj_resetData(m, d)
        d.qpos[2] = 1.0  # level, airborne
        d.ctrl[:] = 0.0
        d.ctrl[i] = 1.0
        mujoco.mj_forward(m, d)
        force = mj_to_ned(d.qfrc_actuator[0:3])  # world NED (= body FRD, level, yaw 0)
        torque = mj_to_ned(d.qfrc_actuator[3:6])  # body FRD
        w = S500.wrench_matrix[:, i] / S500.Tmax
        np.testing.assert_allclose(force, [0, 0, -w[0]], atol=EXACT)  # thrust up
        np.testing.assert_allclose(torque, w[1:4], atol=1e-9)  # XML_DIGITS * 1 N on the lever


def _all_names(m: mujoco.MjModel) -> dict[str, list[str | None]]:
    kinds = {
        "body": (OBJ.mjOBJ_BODY, m.nbody), "geom": (OBJ.mjOBJ_GEOM, m.ngeom),
        "site": (OBJ.mjOBJ_SITE, m.nsite), "joint": (OBJ.mjOBJ_JOINT, m.njnt),
        "actuator": (OBJ.mjOBJ_ACTUATOR, m.nu), "camera": (OBJ.mjOBJ_CAMERA, m.ncam),
        "light": (OBJ.mjOBJ_LIGHT, m.nlight), "tendon": (OBJ.mjOBJ_TENDON, m.ntendon),
        "material": (OBJ.mjOBJ_MATERIAL, m.nmat), "texture": (OBJ.mjOBJ_TEXTURE, m.ntex),
    }
    return {k: [mujoco.mj_id2name(m, t, i) for i in range(n)] for k, (t, n) in kinds.items()}


def _declared() -> set[str]:
    out: set[str] = set()
    for key, value in vars(names).items():
        if key.isupper() and not key.endswith("_FILE"):
            out.update(value if isinstance(value, tuple) else (value,))
    return out


@pytest.mark.parametrize(("payload", "string"),
                         [(None, "tendon"), ("cm", "tendon"), ("offset", "tendon"),
                          ("cm", "rod"), ("offset", "rod")])
def test_every_element_is_named_and_declared_once(payload, string):
    m = build_model(S500, payload, string)
    found = _all_names(m)
    declared = _declared()
    for kind, lst in found.items():
        named = lst[1:] if kind == "body" else lst  # the world body is MuJoCo's
        assert all(named), f"an unnamed {kind}: {lst}"
        missing = set(named) - declared
        assert not missing, f"{kind} names not in mjcf_names: {missing}"
    everything = [x for lst in found.values() for x in lst if x]
    assert len(everything) == len(set(everything))  # no name used twice, across kinds too
    for name in (*names.ROTOR_SITES, *names.FOOT_SITES, *names.LEGS, *names.CAMERAS,
                 *names.CHAMBER_GEOMS, names.FAN_BODY, *names.FAN_GEOMS):
        assert name in everything


def test_chamber_has_the_papers_size_and_is_closed(raw_scene):
    m = raw_scene

    def box(name):
        g = _id(m, OBJ.mjOBJ_GEOM, name)
        assert m.geom_contype[g] & 1 and m.geom_conaffinity[g] & 1  # collidable
        return m.geom_pos[g], m.geom_size[g]

    floor = _id(m, OBJ.mjOBJ_GEOM, names.FLOOR)
    assert m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE and m.geom_pos[floor, 2] == 0.0
    (pn, sn), (ps, ss) = box("wall_north"), box("wall_south")
    (pe, se), (pw, sw) = box("wall_east"), box("wall_west")
    pc, sc = box(names.CEILING)
    inner_x = (pn[0] - sn[0]) - (ps[0] + ss[0])
    inner_y = (pw[1] - sw[1]) - (pe[1] + se[1])  # MuJoCo +y is west
    height = pc[2] - sc[2]
    assert inner_x == pytest.approx(2.15, abs=1e-12) == 2 * CHAMBER_HALF_X
    assert inner_y == pytest.approx(2.20, abs=1e-12) == 2 * CHAMBER_HALF_Y
    assert height == pytest.approx(2.30, abs=1e-12) == CHAMBER_HEIGHT
    # closed: every wall spans the full inside extent (walls overlap at the corners)
    assert sn[1] >= CHAMBER_HALF_Y and se[0] >= CHAMBER_HALF_X
    assert sn[2] * 2 >= CHAMBER_HEIGHT and sc[0] >= CHAMBER_HALF_X and sc[1] >= CHAMBER_HALF_Y
    assert pe[1] < 0 < pw[1]  # east is NED +y = MuJoCo -y


def test_fan_sits_north_east_of_the_vehicle_aiming_at_the_hover_point(raw_scene):
    m = raw_scene
    b = _id(m, OBJ.mjOBJ_BODY, names.FAN_BODY)
    pos = mj_to_ned(m.body_pos[b])
    np.testing.assert_allclose(pos, [0.9, 0.345, -1.0], atol=EXACT)
    bearing = math.degrees(math.atan2(pos[1], pos[0]))
    assert bearing == pytest.approx(21.0, abs=0.1)  # the paper's ~21 deg (Fig. 22)
    assert CHAMBER_HALF_X - pos[0] < 0.2  # near the north wall
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.body_quat[b])
    axis = mj_to_ned(rot.reshape(3, 3)[:, 0])  # body x = blowing direction
    to_hover = np.array([0, 0, -1.0]) - pos
    np.testing.assert_allclose(axis, to_hover / np.linalg.norm(to_hover), atol=1e-7)
    for g in names.FAN_GEOMS:  # drawing only: the flow is world/wind's
        i = _id(m, OBJ.mjOBJ_GEOM, g)
        assert m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0


def test_cameras(raw_scene):
    m = raw_scene
    chase = _id(m, OBJ.mjOBJ_CAMERA, names.CAM_CHASE)
    assert m.cam_mode[chase] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    assert m.cam_bodyid[chase] == _id(m, OBJ.mjOBJ_BODY, names.VEHICLE_BODY)
    d = mujoco.MjData(m)
    d.qpos[2] = 1.0
    mujoco.mj_forward(m, d)
    target = np.array([0.0, 0.0, 1.0])  # hover point, MuJoCo frame
    for cam in names.CAMERAS:
        c = _id(m, OBJ.mjOBJ_CAMERA, cam)
        look = -d.cam_xmat[c].reshape(3, 3)[:, 2]
        to_target = target - d.cam_xpos[c]
        cos = look @ to_target / np.linalg.norm(to_target)
        assert cos > math.cos(math.radians(30)), f"{cam} does not look at the hover point"
        inside = (np.abs(d.cam_xpos[c][:2]) < [CHAMBER_HALF_X, CHAMBER_HALF_Y]).all()
        assert inside and 0 < d.cam_xpos[c][2] < CHAMBER_HEIGHT


def _collide(m, g1, g2):
    return bool((m.geom_contype[g1] & m.geom_conaffinity[g2])
                or (m.geom_contype[g2] & m.geom_conaffinity[g1]))


def test_collision_filters():
    """Vehicle geoms hit the chamber, the ball hits the chamber, the ball passes the vehicle."""
    m = build_model(S500, "offset")
    ball = _id(m, OBJ.mjOBJ_GEOM, names.PAYLOAD_GEOM)
    vehicle = _id(m, OBJ.mjOBJ_BODY, names.VEHICLE_BODY)
    solid = [g for g in range(m.ngeom) if m.geom_bodyid[g] == vehicle and m.geom_contype[g]]
    assert {_id(m, OBJ.mjOBJ_GEOM, g) for g in (*names.FOOT_GEOMS, *names.LEGS)} <= set(solid)
    for wall in names.CHAMBER_GEOMS:
        w = _id(m, OBJ.mjOBJ_GEOM, wall)
        assert all(_collide(m, g, w) for g in solid)
        assert _collide(m, ball, w)
    assert not any(_collide(m, g, ball) for g in solid)
    for p in names.PROPS:
        assert not m.geom_contype[_id(m, OBJ.mjOBJ_GEOM, p)]


@pytest.mark.parametrize("string", ["tendon", "rod"])
def test_payload_pieces(string):
    for name, anchor in (("offset", "foot_rr"), ("cm", names.PAYLOAD_ANCHOR_SITE)):
        pl = payload_from_name(name)
        m = build_model(S500, name, string)
        b = _id(m, OBJ.mjOBJ_BODY, names.PAYLOAD_BODY)
        assert m.body_mass[b] == pl.mass == 0.1317
        np.testing.assert_allclose(m.body_inertia[b], 0.4 * pl.mass * pl.radius**2, rtol=EXACT)
        site = _id(m, OBJ.mjOBJ_SITE, anchor)
        np.testing.assert_allclose(m.site_pos[site], ned_to_mj(pl.attach), atol=1e-12)
        j = _id(m, OBJ.mjOBJ_JOINT, names.PAYLOAD_JOINT)
        if string == "tendon":
            assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
            t = _id(m, OBJ.mjOBJ_TENDON, names.PAYLOAD_TENDON)
            assert m.tendon_limited[t] and tuple(m.tendon_range[t]) == (0.0, pl.length)
            assert m.wrap_objid[m.tendon_adr[t]] == site  # the string starts at the anchor
        else:
            assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL
            assert m.body_parentid[b] == _id(m, OBJ.mjOBJ_BODY, names.VEHICLE_BODY)
            np.testing.assert_allclose(m.body_ipos[b], [0, 0, -pl.length], atol=EXACT)


def test_bad_scene_arguments():
    with pytest.raises(ValueError, match="unknown string model 'chain'"):
        build_spec(S500, "cm", "chain")
    with pytest.raises(ValueError, match="unknown payload 'heavy'"):
        build_spec(S500, "heavy")
    with pytest.raises(ValueError, match="constant"):
        contact_penetration(np.array([0.02, 1]), np.array([0.9, 0.95, 0.001, 0.5, 2]), 9.81, 1)
