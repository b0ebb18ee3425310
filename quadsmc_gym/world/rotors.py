"""Per-rotor aerodynamics of the lab world, written once for both plants.

Each rotor j (PX4 order) sits at ``r_j`` (body FRD, from the CM: the geometric hub position
minus the CM offset of :class:`~quadsmc_gym.world.lab.RealVehicle`) and sees the air at its own
hub, relative to the hub's motion: ``v_rel = R^T (v + R (w x r_j) - w_air(hub_j))`` (body FRD,
m/s), split into the axial part (along the rotor axis, body z) and the in-plane part.

**Static thrust** (the real vehicle, not the controllers' ``Tmax u``):
``T_s = f_j (V(t) / V0)^2 T_full c(u)``, with the thrust curve ``c(u) = (1 - k) x + k x^2``,
``x = (u - u_dead) / (1 - u_dead)`` clipped to [0, 1], the motor's spread factor ``f_j`` and the
battery voltage falling linearly from ``V0``. The rotor speed follows ``Omega / Omega_h =
sqrt(T_s / T_h)`` (``T_h = m g / 4``) and the hover induced velocity ``v_h = sqrt(T_s / (2 rho
A))`` (momentum theory, about 5 m/s for a 10-inch rotor at 3.2 N).

**Inflow** (momentum theory with a blade-element thrust at a fixed rotor speed, uniform inflow;
Leishman, *Principles of Helicopter Aerodynamics*, 2006, ch. 2-3; Glauert's forward-flight
inflow). In hover units ``l = lambda / lambda_h``, ``l_c = v_climb / v_h``, ``m = |v_inplane| /
v_h``, the thrust ratio ``tau = T / T_s`` and the inflow solve

    tau = 1 - s (l - 1),        l = l_c + tau / sqrt(m^2 + l^2)

(``s`` = :attr:`RotorAero.inflow_slope`): in still air ``l = tau = 1``; climbing (or an upward
gust through the disk, ``l_c > 0``) lowers the thrust, ``d tau / d l_c = -s / (2 + s)`` at hover
(-0.30 per v_h: -5.8 % per m/s); descending raises it; in-plane airspeed lowers the induced
inflow and raises the thrust (translational lift). Descents faster than
``vortex_ring_limit v_h`` are held there (the vortex-ring state is out of scope). The equation is
solved by :func:`thrust_ratio` (Newton, fixed iterations).

**Forces and moments per rotor** (body FRD): thrust ``T_j = tau T_s ge`` along -z (``ge`` the
plant's ground-effect factor); rotor drag (the H-force) ``-k_h (Omega / Omega_h) v_inplane``
(the linear rotor-drag model); the blade-flapping moment ``k_flap (Omega / Omega_h) e_z x
v_inplane`` (a vehicle flying forward pitches nose up: the disk flaps away from the oncoming
air); the reaction torque ``spin_j (Qmax / Tmax) T_j`` about z (it follows the thrust in
Table 1's ratio; the change of induced power with inflow is left out). Every force acts at its
hub, so its moment about the CM is ``r_j x F``. Airframe drag ``-1/2 rho CdA |v_rel| v_rel`` on
the central body at the CM and on each arm at its hub (its moment too).

**The air at the hubs.** The plants evaluate the wind field once per tick at the CM (mean flow
and turbulence); the hubs add the difference of the fan jets' mean flow between the hub and the
CM (:func:`hub_winds`): the turbulence is taken as coherent over the 0.5 m frame (its length
scale is 0.5 m in the room, 0.1 m in the jet, where this under-states the differences), and so is
the recirculation's mean flow (it varies over 0.3 m near the walls only).

Left out: rotor-rotor and rotor-body wake interaction, the vortex-ring state, blade
flexibility, the gyroscopic moment of the propellers, motor-speed dynamics beyond the motor
model's lag.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from quadsmc_gym.frames import rotmat_from_euler, rotmat_from_euler_into
from quadsmc_gym.jit import inline, njit
from quadsmc_gym.vehicle import VehicleParams
from quadsmc_gym.world.aero import AIR_DENSITY
from quadsmc_gym.world.fan import FAN_RECORD, FanJet, fan_point, fan_switch
from quadsmc_gym.world.lab import RealVehicle, World
from quadsmc_gym.world.wind import SumField, WindField

__all__ = ["LOAD_WIDTH", "NEWTON_STEPS", "ROTOR_PARAMS", "check_reals", "fan_records",
           "hub_winds", "loads_at", "rotor_loads", "rotor_params", "rotor_thrust", "rotor_tick",
           "thrust_ratio", "thrust_ratios"]

_F8 = np.float64
ROTOR_PARAMS = np.dtype([
    ("arm", _F8, (4, 3)),         # hub positions from the CM, body FRD, m
    ("cm", _F8, (3,)),            # CM offset from the geometric centre, body FRD, m
    ("t_full", _F8, (4,)),        # real static thrust at u = 1, fresh battery, per motor, N
    ("curvature", _F8),           # k of the thrust curve
    ("dead_band", _F8),           # u below which the motor does not turn
    ("sag_per_s", _F8),           # relative voltage fall per second, 1/s
    ("t_hover", _F8),             # m g / 4, N (rotor-speed reference)
    ("vh_per_sqrt_t", _F8),       # 1 / sqrt(2 rho A): v_h = sqrt(T) this, m/s per sqrt(N)
    ("slope", _F8),               # inflow slope s
    ("vrs", _F8),                 # lowest l_c
    ("k_h", _F8),                 # H-force per rotor at Omega_h, N per m/s
    ("k_flap", _F8),              # flapping moment per rotor at Omega_h, N m per m/s
    ("half_rho_cda_body", _F8),   # 1/2 rho CdA of the central body, kg/m
    ("half_rho_cda_arm", _F8),    # 1/2 rho CdA of one arm, kg/m
], align=True)
"""One vehicle's lab-rotor parameters as the compiled functions read them (zeros, unread, in
a world without rotors: the plants' ``cfg.lab`` says which)."""

LOAD_WIDTH = 13
"""Length of :func:`rotor_loads`' output: thrusts (4), the rest of the body force (3) and
moment (3) about the CM, the airframe drag in the world (3)."""
NEWTON_STEPS = 4
"""Newton iterations of :func:`thrust_ratio`: from the axial start, within 1e-12 of the root
over climb -1 to 2 v_h and in-plane speed 0 to 3 v_h (5 reach machine precision)."""


def rotor_params(world: World, vehicles: Sequence[VehicleParams],
                 real: Sequence[RealVehicle | None] | None = None) -> np.ndarray:
    """The (N,) :data:`ROTOR_PARAMS` records of ``world`` for N vehicles (zeros in a world
    without :attr:`World.rotors`).

    ``real``: per vehicle, the :class:`~quadsmc_gym.world.lab.RealVehicle` flown in place of
    ``world.vehicle`` (the domain randomisation's per-vehicle draw); None, or a None entry: the
    world's own. Like ``world.vehicle`` it is read only in a world with rotors.
    """
    n = len(vehicles)
    if real is not None and len(real) != n:
        raise ValueError(f"real has {len(real)} entries; need one per vehicle ({n}) or None")
    rec = np.zeros(n, dtype=ROTOR_PARAMS)
    ro = world.rotors
    if ro is None:
        return rec
    for i, v in enumerate(vehicles):
        rv = world.vehicle if real is None or real[i] is None else real[i]
        r = rec[i]
        cm = np.zeros(3) if rv is None else np.asarray(rv.cm_offset)
        r["arm"] = v.motor_positions_frd - cm
        r["cm"] = cm
        if rv is None:  # the model's thrust curve, the lab's aerodynamics
            r["t_full"] = v.Tmax
        else:
            r["t_full"] = rv.full_thrust(v) * np.asarray(rv.motor_spread)
            r["curvature"] = rv.curvature
            r["dead_band"] = rv.dead_band
            r["sag_per_s"] = rv.battery_sag_v_per_min / 60.0 / rv.battery_start_v
        r["t_hover"] = v.weight / 4.0
        r["vh_per_sqrt_t"] = 1.0 / math.sqrt(2.0 * AIR_DENSITY * ro.disk_area)
        r["slope"] = ro.inflow_slope
        r["vrs"] = ro.vortex_ring_limit
        r["k_h"] = ro.rotor_drag * v.m / 4.0
        r["k_flap"] = ro.flap_moment
        r["half_rho_cda_body"] = 0.5 * AIR_DENSITY * ro.body_drag_area
        r["half_rho_cda_arm"] = 0.5 * AIR_DENSITY * ro.arm_drag_area
    return rec


def check_reals(real: Sequence[RealVehicle | None] | None, n: int) -> list[RealVehicle | None]:
    """A plant's ``set_vehicles(..., real)`` argument as a list of N entries (RealVehicle or
    None: the world's); None gives N Nones. ValueError naming what is allowed otherwise."""
    if real is None:
        return [None] * n
    if isinstance(real, RealVehicle) or not isinstance(real, Sequence):
        raise ValueError(f"real = {real!r}; allowed: None or a sequence of {n} RealVehicle "
                         "(or None) entries")
    rs = list(real)
    if len(rs) != n:
        raise ValueError(f"real has {len(rs)} entries; allowed: one per vehicle ({n}) or None")
    for i, r in enumerate(rs):
        if r is not None and not isinstance(r, RealVehicle):
            raise ValueError(f"real[{i}] must be a RealVehicle or None, got "
                             f"{type(r).__name__}")
    return rs


def _fan_jets(air: WindField | None) -> list[FanJet]:
    """The FanJets of ``air``: itself, or those a SumField holds (at any depth)."""
    if type(air) is FanJet:
        return [air]
    if type(air) is SumField:
        return [f for g in air.fields for f in _fan_jets(g)]
    return []


def fan_records(air: WindField | None) -> np.ndarray:
    """The :data:`~quadsmc_gym.world.fan.FAN_RECORD` of every fan jet in ``air`` (a FanJet, or
    the FanJets of a SumField), (K,); one fan at zero speed when there is none (so the compiled
    loop has a record to read)."""
    fans = _fan_jets(air)
    if not fans:
        rec = np.zeros(1, dtype=FAN_RECORD)
        rec["axis"] = (1.0, 0.0, 0.0)
        rec["diameter"] = rec["core_length"] = rec["spread_rate"] = rec["min_width"] = 1.0
        rec["t_on"], rec["t_off"] = -math.inf, math.inf
        return rec
    return np.concatenate([f.record for f in fans])


# ====================================================================== compiled functions
@inline
def rotor_thrust(rp: np.ndarray, i: int, j: int, u: float, t: float) -> float:
    """Static thrust (N) of vehicle i's rotor j at motor factor ``u`` at episode time ``t`` (s)."""
    r = rp[i]
    x = (u - r.dead_band) / (1.0 - r.dead_band)
    x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    volt = 1.0 - r.sag_per_s * t
    volt = 0.5 if volt < 0.5 else volt
    k = r.curvature
    return r.t_full[j] * (volt * volt) * ((1.0 - k) * x + k * (x * x))


@inline
def thrust_ratio(lc: float, mu: float, s: float) -> float:
    """``tau = T / T_static`` of a rotor at axial inflow ``lc`` and in-plane speed ``mu`` (both
    over the hover induced velocity; ``lc`` > 0 climbing) with inflow slope ``s`` (module
    docstring): Newton on ``l - lc - tau(l) / sqrt(mu^2 + l^2)`` from the axial momentum
    solution ``l = (lc + sqrt(lc^2 + 4)) / 2``."""
    ell = 0.5 * (lc + math.sqrt(lc * lc + 4.0))
    m2 = mu * mu
    for _ in range(NEWTON_STEPS):
        tau = 1.0 + s - s * ell
        if tau < 0.0:
            tau = 0.0
        q = math.sqrt(m2 + ell * ell)
        f = ell - lc - tau / q
        df = 1.0 + (s / q if tau > 0.0 else 0.0) + tau * ell / (q * q * q)
        ell = ell - f / df
        if ell < 1e-3:
            ell = 1e-3
    tau = 1.0 + s - s * ell
    return tau if tau > 0.0 else 0.0


@inline
def hub_winds(fans: np.ndarray, t: float, pos: np.ndarray, rot: np.ndarray, rp: np.ndarray,
              i: int, w0: float, w1: float, w2: float, out: np.ndarray) -> None:
    """The air velocity (NED, m/s) at vehicle i's four hubs into ``out`` (4, 3): the wind at the
    CM ``(w0, w1, w2)`` plus, for every fan, its mean jet at the hub minus at the CM (``pos``
    (3,) NED m, ``rot`` (3, 3) body FRD -> NED, ``t`` the episode time, s)."""
    arm = rp[i].arm
    for j in range(4):
        out[j, 0] = w0
        out[j, 1] = w1
        out[j, 2] = w2
    for k in range(fans.shape[0]):
        f = fans[k]
        sw = fan_switch(t, f)
        if sw == 0.0 or f.exit_speed == 0.0:
            continue
        c0, c1, c2 = fan_point(pos[0], pos[1], pos[2], f)
        for j in range(4):
            a0, a1, a2 = arm[j, 0], arm[j, 1], arm[j, 2]
            h0 = pos[0] + ((rot[0, 0] * a0 + rot[0, 1] * a1) + rot[0, 2] * a2)
            h1 = pos[1] + ((rot[1, 0] * a0 + rot[1, 1] * a1) + rot[1, 2] * a2)
            h2 = pos[2] + ((rot[2, 0] * a0 + rot[2, 1] * a1) + rot[2, 2] * a2)
            v0, v1, v2 = fan_point(h0, h1, h2, f)
            out[j, 0] += sw * (v0 - c0)
            out[j, 1] += sw * (v1 - c1)
            out[j, 2] += sw * (v2 - c2)


@inline
def rotor_loads(rp: np.ndarray, i: int, u: np.ndarray, t: float, rot: np.ndarray,
                v0: float, v1: float, v2: float, p: float, q: float, r: float,
                w0: float, w1: float, w2: float, hub: np.ndarray, ge: float,
                out: np.ndarray) -> None:
    """Vehicle i's rotor and airframe loads into ``out`` (:data:`LOAD_WIDTH`,).

    Args:
        rp: (N,) :data:`ROTOR_PARAMS`; u: the four motor factors; t: episode time, s.
        rot: (3, 3) body FRD -> world NED; v0-v2: CM velocity, NED m/s; p, q, r: body rates,
            FRD rad/s; w0-w2: the wind at the CM, NED m/s; hub: (4, 3) the wind at the hubs
            (:func:`hub_winds`); ge: the ground-effect factor on thrust.

    Output: ``out[0:4]`` the rotor thrusts T_j (N, along body -z, at the hubs); ``out[4:7]``
    the rest of the body force (the H-forces; FRD, N); ``out[7:10]`` the body moment about
    the CM of everything except the thrusts at the geometric hubs and their reaction torques,
    i.e. the H-force, flapping and arm-drag moments and the thrust moment of the CM offset
    (FRD, N m); ``out[10:13]`` the airframe drag, world NED, N. The thrust's own moment
    ``r_geo x (0, 0, -T_j)`` and reaction ``spin_j (Qmax / Tmax) T_j`` are the caller's (the
    allocation the ideal world uses, with T_j in place of Tmax u).
    """
    rec = rp[i]
    arm = rec.arm
    for a in range(3, LOAD_WIDTH):
        out[a] = 0.0
    ra0 = v0 - w0  # CM airspeed, NED
    ra1 = v1 - w1
    ra2 = v2 - w2
    kb = -rec.half_rho_cda_body * math.sqrt((ra0 * ra0 + ra1 * ra1) + ra2 * ra2)
    out[10] = kb * ra0
    out[11] = kb * ra1
    out[12] = kb * ra2
    tsum = 0.0
    for j in range(4):
        a0, a1, a2 = arm[j, 0], arm[j, 1], arm[j, 2]
        wa0 = q * a2 - r * a1  # w x r_j, body
        wa1 = r * a0 - p * a2
        wa2 = p * a1 - q * a0
        # hub velocity relative to the air, world NED
        g0 = (v0 + ((rot[0, 0] * wa0 + rot[0, 1] * wa1) + rot[0, 2] * wa2)) - hub[j, 0]
        g1 = (v1 + ((rot[1, 0] * wa0 + rot[1, 1] * wa1) + rot[1, 2] * wa2)) - hub[j, 1]
        g2 = (v2 + ((rot[2, 0] * wa0 + rot[2, 1] * wa1) + rot[2, 2] * wa2)) - hub[j, 2]
        b0 = (rot[0, 0] * g0 + rot[1, 0] * g1) + rot[2, 0] * g2  # R^T: body FRD
        b1 = (rot[0, 1] * g0 + rot[1, 1] * g1) + rot[2, 1] * g2
        b2 = (rot[0, 2] * g0 + rot[1, 2] * g1) + rot[2, 2] * g2
        ts = rotor_thrust(rp, i, j, u[j], t)
        tau = 1.0
        omega = 0.0
        if ts > 1e-9:
            vh = rec.vh_per_sqrt_t * math.sqrt(ts)
            lc = -b2 / vh  # moving up through the air (b2 < 0) is a climb
            if lc < rec.vrs:
                lc = rec.vrs
            tau = thrust_ratio(lc, math.sqrt(b0 * b0 + b1 * b1) / vh, rec.slope)
            omega = math.sqrt(ts / rec.t_hover)
        tj = tau * ts * ge
        out[j] = tj
        tsum += tj
        hx = -rec.k_h * omega * b0  # H-force, in the rotor plane
        hy = -rec.k_h * omega * b1
        out[4] += hx
        out[5] += hy
        # arm drag at the hub, on the hub's airspeed (body frame, same law as the body's)
        ka = -rec.half_rho_cda_arm * math.sqrt((b0 * b0 + b1 * b1) + b2 * b2)
        fx = hx + ka * b0
        fy = hy + ka * b1
        fz = ka * b2
        out[7] += (a1 * fz - a2 * fy) + rec.k_flap * omega * -b1
        out[8] += (a2 * fx - a0 * fz) + rec.k_flap * omega * b0
        out[9] += a0 * fy - a1 * fx
        # the arm drag's force, back to the world frame
        out[10] += ka * ((rot[0, 0] * b0 + rot[0, 1] * b1) + rot[0, 2] * b2)
        out[11] += ka * ((rot[1, 0] * b0 + rot[1, 1] * b1) + rot[1, 2] * b2)
        out[12] += ka * ((rot[2, 0] * b0 + rot[2, 1] * b1) + rot[2, 2] * b2)
    # the thrusts act at r_j = r_geo - cm; the caller applies r_geo x (0, 0, -T), this adds
    # -cm x (0, 0, -T_sum) = (cm_y T_sum, -cm_x T_sum, 0)
    out[7] += rec.cm[1] * tsum
    out[8] -= rec.cm[0] * tsum


@inline
def rotor_tick(rp: np.ndarray, fans: np.ndarray, i: int, t: float, pos: np.ndarray,
               rot: np.ndarray, v0: float, v1: float, v2: float, p: float, q: float, r: float,
               w0: float, w1: float, w2: float, u: np.ndarray, ge: float, hub: np.ndarray,
               lo: np.ndarray, ratio: np.ndarray) -> None:
    """The lab loads both plants hold over one control tick, from its start: the hub winds
    (:func:`hub_winds`), :func:`rotor_loads` into ``lo`` and each rotor's thrust over its
    static thrust, ``ratio[i, j] = T_j / T_static(u_j)`` (inflow and ``ge``; ``ge`` where the
    motor is off). A plant then applies ``T_static(u_jk) ratio_j`` at every substep k (the
    motor factors move within the tick, the inflow is held) and ``lo[4:13]`` throughout."""
    hub_winds(fans, t, pos, rot, rp, i, w0, w1, w2, hub)
    rotor_loads(rp, i, u, t, rot, v0, v1, v2, p, q, r, w0, w1, w2, hub, ge, lo)
    for j in range(4):
        ts = rotor_thrust(rp, i, j, u[j], t)
        ratio[i, j] = lo[j] / ts if ts > 1e-9 else ge


@njit
def _thrust_ratios(lc: np.ndarray, mu: np.ndarray, s: float, out: np.ndarray) -> None:
    for k in range(lc.shape[0]):
        out[k] = thrust_ratio(lc[k], mu[k], s)


def thrust_ratios(climb_over_vh: np.ndarray, inplane_over_vh: np.ndarray,
                  slope: float = 0.85) -> np.ndarray:
    """:func:`thrust_ratio` on arrays of equal shape (for tests, plots and reports)."""
    lc, mu = np.broadcast_arrays(np.asarray(climb_over_vh, dtype=float),
                                 np.asarray(inplane_over_vh, dtype=float))
    flat_lc = np.ascontiguousarray(lc.ravel())
    out = np.empty_like(flat_lc)
    _thrust_ratios(flat_lc, np.ascontiguousarray(mu.ravel()), float(slope), out)
    return out.reshape(lc.shape)


@njit
def _loads_at(rp: np.ndarray, fans: np.ndarray, pos: np.ndarray, euler: np.ndarray,
              vel: np.ndarray, rates: np.ndarray, wind: np.ndarray, u: np.ndarray, t: float,
              hub: np.ndarray, given: np.ndarray, out: np.ndarray) -> None:
    rot = np.empty((3, 3))
    rotmat_from_euler_into(euler[0], euler[1], euler[2], rot)
    if given.shape[0] == 4:
        hub[:, :] = given
    else:
        hub_winds(fans, t, pos, rot, rp, 0, wind[0], wind[1], wind[2], hub)
    rotor_loads(rp, 0, u, t, rot, vel[0], vel[1], vel[2], rates[0], rates[1], rates[2], wind[0],
                wind[1], wind[2], hub, 1.0, out)


def loads_at(world: World, vehicle: VehicleParams, air: WindField | None, pos: np.ndarray,
             u: np.ndarray, *, euler: np.ndarray | None = None, vel: np.ndarray | None = None,
             rates: np.ndarray | None = None, wind: np.ndarray | None = None,
             hub_wind: np.ndarray | None = None, t: float = 0.0) -> dict[str, np.ndarray]:
    """The lab world's loads on one vehicle at a pose, for analysis, tests and figures.

    Args:
        world: a world with rotors; vehicle: its parameters; air: the wind field whose fan jets
            the hubs see (None: no jet); pos (3,) NED m; u (4,) motor factors; euler (3,) rad,
            vel (3,) NED m/s, rates (3,) FRD rad/s (default 0); wind: the air at the CM (3,)
            NED m/s (default: the fans' mean jet there, at full speed); hub_wind: (4, 3) NED m/s,
            the air at the hubs in place of :func:`hub_winds` (e.g. a prescribed gradient);
            t: episode time, s.

    Returns ``thrust`` (4,) N, ``hub_wind`` (4, 3) NED m/s, ``force`` (3,) the total force
    (rotors, H-forces, airframe drag; world NED, N, gravity excluded) and ``torque`` (3,) about
    the CM (body FRD, N m: thrust levers with the CM offset, reaction torques, H-force,
    flapping and arm-drag moments), without ground effect.
    """
    if world.rotors is None:
        raise ValueError(f"world {world.name!r} has no rotor model; allowed: a world with rotors")
    z3 = np.zeros(3)
    e = z3 if euler is None else np.asarray(euler, dtype=float)
    p = np.asarray(pos, dtype=float)
    fans = fan_records(air)
    if wind is None:
        w = sum((f.steady_velocity(p[None])[0] for f in _fan_jets(air)), np.zeros(3))
    else:
        w = np.asarray(wind, dtype=float)
    rp = rotor_params(world, [vehicle])
    hub = np.empty((4, 3))
    out = np.empty(LOAD_WIDTH)
    _loads_at(rp, fans, p, e, z3 if vel is None else np.asarray(vel, dtype=float),
              z3 if rates is None else np.asarray(rates, dtype=float), w,
              np.asarray(u, dtype=float), float(t), hub,
              np.empty((0, 3)) if hub_wind is None else np.asarray(hub_wind, dtype=float), out)
    thrust = out[:4].copy()
    # the allocation matrix with T_j in place of Tmax u_j, as the plants apply it
    wrench = vehicle.wrench_matrix @ (thrust / vehicle.Tmax)  # (T, Mx, My, Mz)
    f_body = np.array([out[4], out[5], -wrench[0]])
    return {"thrust": thrust, "hub_wind": hub,
            "force": rotmat_from_euler(e) @ f_body + out[10:13],
            "torque": wrench[1:] + out[7:10]}
