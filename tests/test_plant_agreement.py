"""Both plants: they agree on an open-loop flight, and each obeys the shared physics facts (PWM
latch, motor lag, drag sign, free fall), determinism across processes, the thread guard and the
MuJoCo model/instability guards.

The agreement: the same open-loop motor sequence flies the same path.

Both plants share the motor model (PWM latch + lag), the drag on airspeed and the rotational
drag, and integrate the same rigid body (MuJoCo: semi-implicit Euler at 2 ms; analytic: RK4 at
2 ms). Over 2 s the integrator difference is O(dt) on a trajectory of tens of centimetres, so
millimetres; the issue's bound is 2 cm and 1 deg.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.lab import LAB, RealVehicle


def _sequence(ticks: int, seed: int, hover: float = S500.hover_throttle) -> np.ndarray:
    """Hover throttle plus small, smooth perturbations on every channel (ticks, 4)."""
    rng = np.random.default_rng(seed)
    t = np.arange(ticks) * S500.control_hz ** -1
    tau = np.zeros((ticks, 4))
    for ch, amp in ((0, 0.005), (1, 0.0005), (2, 0.0005), (3, 0.005)):
        f, ph = rng.uniform(0.5, 2.0), rng.uniform(0, 2 * np.pi)
        tau[:, ch] = amp * np.sin(2 * np.pi * f * t + ph)
    tau[:, 0] += hover
    return tau @ np.asarray(S500.unmix_matrix).T


@pytest.mark.parametrize("world", ["ideal", "lab"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_open_loop_sequence_ends_within_2cm_and_1deg(seed, world):
    # the lab world (rotor aerodynamics, thrust curve, battery sag) on a balanced vehicle: with
    # its CM offset and motor spread uncancelled, the open-loop vehicle flips within 1 s and the
    # comparison would measure wall contacts; it hovers at its own command
    if world == "lab":
        world = LAB.replace(vehicle=RealVehicle(cm_offset=(0.0, 0.0, 0.0),
                                                motor_spread=(1.0, 1.0, 1.0, 1.0)))
    u_hover = world.vehicle.hover_command() if world != "ideal" else S500.hover_throttle
    ticks = round(2.0 * S500.control_hz)
    u = np.clip(_sequence(ticks, seed, u_hover), 0.0, 1.0)
    start = np.array([[0.0, 0.0, -1.0]])
    hover = np.full((1, 4), u_hover)
    plants = [MujocoPlant(n=1, world=world), AnalyticPlant(n=1, world=world)]
    states = [p.reset(pos=start, motors=hover) for p in plants]
    for k in range(ticks):
        states = [p.step(u[k:k + 1]) for p in plants]
    moved = np.linalg.norm(states[1].pos - start)
    assert moved > 0.02  # the sequence really moves the vehicle (the check is not vacuous)
    dpos = np.linalg.norm(states[0].pos - states[1].pos)
    datt = np.degrees(np.abs(states[0].euler - states[1].euler)).max()
    assert dpos < 0.02, (dpos, moved)
    assert datt < 1.0, datt
    np.testing.assert_allclose(states[0].motors, states[1].motors, atol=1e-12)


# ====================================================================== shared physics facts
# Each fact is checked on each plant against an independent expectation, not against the other
# plant.
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from quadsmc_gym.world.aero import AIR_DENSITY  # noqa: E402
from quadsmc_gym.world.wind import Constant  # noqa: E402

PLANTS = {"analytic": AnalyticPlant, "mujoco": MujocoPlant}
H = S500.hover_throttle
UP = np.array([[0.0, 0.0, -1.0]])
ROOT = Path(__file__).resolve().parents[1]
TAU = S500.motor_tau


def _run(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.mark.parametrize("kind", PLANTS)
def test_new_command_reaches_the_motors_only_on_400hz_pwm_edges(kind):
    """4 ms ticks, 2 ms substeps, PWM edges every 2.5 ms. A command issued at tick k (t = 4k ms)
    is latched at the first edge at or after 4k ms: substep 0 (t = 4k) sees it when 4k is an edge
    (k = 0, 5: t = 0, 20 ms), otherwise only substep 1 (t = 4k + 2 ms, after the edge at 2.5,
    7.5, 12.5 or 17.5 ms ... i.e. 5, 10, 15 ms for k = 1..4). The motor factor after the tick
    tells which: a + (b - a)(1 - (1 - alpha)^2) when both substeps lagged toward b, a + (b - a)
    alpha when only the second did (alpha = 1 - exp(-2 ms / tau))."""
    a, b = 0.2, 0.6
    alpha = 1.0 - math.exp(-0.002 / TAU)
    both, second = a + (b - a) * (1 - (1 - alpha) ** 2), a + (b - a) * alpha
    seen = []
    for k in range(6):
        p = PLANTS[kind](n=1)
        p.reset(pos=UP, motors=[a] * 4)
        for _ in range(k):
            p.step(np.full((1, 4), a))
        s = p.step(np.full((1, 4), b))
        u = s.motors[0, 0]
        seen.append("both" if u == pytest.approx(both, rel=1e-12) else
                    "second" if u == pytest.approx(second, rel=1e-12) else u)
    assert seen == ["both", "second", "second", "second", "second", "both"]


def test_mujoco_ctrl_per_substep_follows_the_latch():
    """On the MuJoCo plant directly: ctrl (= Tmax u) written before each mj_step; at tick 1 the
    first substep still lags toward the old command (ctrl stays at Tmax a), the second moves."""
    a, b = 0.2, 0.6
    p = MujocoPlant(n=1)
    p.reset(pos=UP, motors=[a] * 4)
    p.step(np.full((1, 4), a))  # tick 0
    seen = []
    step = p._step_fn
    p._step_fn = lambda: (seen.append(p.get_data(0).ctrl[0] / S500.Tmax), step())[1]
    p.step(np.full((1, 4), b))  # tick 1: t = 4 ms, next edge at 5 ms
    alpha = 1.0 - math.exp(-0.002 / TAU)
    assert seen[0] == pytest.approx(a, rel=1e-12)
    assert seen[1] == pytest.approx(a + (b - a) * alpha, rel=1e-12)


@pytest.mark.parametrize("kind", PLANTS)
def test_motor_lag_is_an_exact_first_order_step_response(kind):
    """Without the latch (pwm_rate_hz = 0) a held command b from a gives
    u(t) = b + (a - b) exp(-t / tau) at every tick, to rounding."""
    a, b = 0.2, 0.7
    p = PLANTS[kind](n=1, pwm_rate_hz=0)
    p.reset(pos=UP, motors=[a] * 4)
    for k in range(1, 30):
        s = p.step(np.full((1, 4), b))
        expect = b + (a - b) * math.exp(-k * p.dt / TAU)
        np.testing.assert_allclose(s.motors, expect, rtol=1e-12)


@pytest.mark.parametrize("kind", PLANTS)
def test_drag_opposes_the_airspeed_with_the_calibrated_magnitude(kind):
    """1/2 rho CdA |v_air| v_air / m: wind +5 m/s north pushes a hovering vehicle north; a vehicle
    flying 5 m/s north in still air decelerates by the same amount. Over one 4 ms tick the drag
    changes by ~1e-4 of itself (analytic RK4 follows it; MuJoCo holds it): 1e-3."""
    acc = 0.5 * AIR_DENSITY * S500.drag_area * 25.0 / S500.m
    p = PLANTS[kind](n=1, wind=Constant((5.0, 0.0, 0.0)))
    s0 = p.reset(pos=UP, motors=[H] * 4)
    ax = (p.step(np.full((1, 4), H)).vel[0, 0] - s0.vel[0, 0]) / p.dt
    assert ax > 0 and ax == pytest.approx(acc, rel=1e-3)
    p = PLANTS[kind](n=1)
    s0 = p.reset(pos=UP, motors=[H] * 4, vel=[5.0, 0.0, 0.0])
    ax = (p.step(np.full((1, 4), H)).vel[0, 0] - s0.vel[0, 0]) / p.dt
    assert ax < 0 and ax == pytest.approx(-acc, rel=1e-3)


@pytest.mark.parametrize("kind", PLANTS)
def test_free_fall(kind):
    """Motors off at 2 m: z(t) = z0 + g t^2 / 2 for the analytic plant (RK4 is exact on it);
    MuJoCo's semi-implicit Euler over n substeps of h gives g h^2 n (n + 1) / 2 (+2 % at
    n = 50). Drag at <= 1 m/s is ~1e-3 g: 0.5 %."""
    p = PLANTS[kind](n=1)
    p.reset(pos=[0.0, 0.0, -2.0])
    for _ in range(25):
        s = p.step(np.zeros((1, 4)))
    t = 25 * p.dt
    n, h = 25 * p.n_substeps, p.physics_dt
    drop = 0.5 * S500.g * t * t if kind == "analytic" else S500.g * h * h * n * (n + 1) / 2
    assert s.pos[0, 2] + 2.0 == pytest.approx(drop, rel=5e-3)
    assert s.vel[0, 2] == pytest.approx(S500.g * t, rel=5e-3)
    assert np.abs(s.pos[0, :2]).max() < 1e-12 and np.abs(s.euler).max() < 1e-12


_DETERMINISM = """
import hashlib, numpy as np
from quadsmc_gym.plant.{mod} import {cls}
from quadsmc_gym.world.scenarios import fan_wind
p = {cls}(n=3, payload="offset", wind=fan_wind())
s = p.reset(seed=[4, 5, 6], pos=np.tile([0.0, 0.0, -1.0], (3, 1)), motors=np.full((3, 4), 0.5))
rng = np.random.default_rng(9)
h = hashlib.sha256()
for k in range(40):
    s = p.step(np.clip(0.5 + rng.normal(0, 0.05, (3, 4)), 0, 1))
    for a in (s.pos, s.vel, s.euler, s.rates, s.motors, s.payload_pos, p.last_wind):
        h.update(a.tobytes())
print(h.hexdigest())
"""


@pytest.mark.parametrize("kind", PLANTS)
def test_same_seed_gives_identical_numbers_in_fresh_processes(kind):
    mod, cls = ("analytic", "AnalyticPlant") if kind == "analytic" else \
        ("mujoco_plant", "MujocoPlant")
    code = _DETERMINISM.format(mod=mod, cls=cls)
    runs = [_run(code) for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert runs[0].stdout == runs[1].stdout and len(runs[0].stdout.strip()) == 64
    ns: dict = {}
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(code, ns)
    assert buf.getvalue() == runs[0].stdout


_THREADS = """
import threading, time, numpy as np
from quadsmc_gym.plant.{mod} import {cls}
from quadsmc_gym.world.wind import WindField

class Slow(WindField):
    def reset(self, n, seed=None, ids=None):
        pass
    def velocity(self, t, pos):
        time.sleep(0.3)
        return np.zeros((np.asarray(pos).shape[0], 3))

p = {cls}(n=1, wind=Slow())
p.reset(pos=[0.0, 0.0, -1.0], motors=[0.5] * 4)
th = threading.Thread(target=p.step, args=(np.full((1, 4), 0.5),))
th.start()
time.sleep(0.1)
msgs = []
for call in (lambda: p.step(np.full((1, 4), 0.5)), lambda: p.reset()):
    try:
        call()
    except RuntimeError as e:
        msgs.append(str(e))
th.join()
s = p.step(np.full((1, 4), 0.5))  # alone again: works
assert s.is_finite().all()
print("|".join(msgs))
"""


@pytest.mark.parametrize("kind", PLANTS)
def test_two_threads_stepping_one_plant_get_a_clear_error(kind):
    mod, cls = ("analytic", "AnalyticPlant") if kind == "analytic" else \
        ("mujoco_plant", "MujocoPlant")
    r = _run(_THREADS.format(mod=mod, cls=cls))
    assert r.returncode == 0, r.stderr
    msgs = r.stdout.strip().split("|")
    assert len(msgs) == 2
    assert all("is being stepped or reset by another thread" in m for m in msgs)


def test_replacing_the_mujoco_model_is_refused():
    r = _run("""
import mujoco
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.plant.mujoco_scene import build_model
from quadsmc_gym.vehicle import S500
p = MujocoPlant(n=1)
p.reset(pos=[0.0, 0.0, -1.0])
m0 = p.model
try:
    p.model = build_model(S500.replace(m=2.0), None, "tendon")
except AttributeError as e:
    print(e)
assert p.model is m0
""")
    assert r.returncode == 0, r.stderr
    assert "cannot be replaced" in r.stdout and "set_vehicles" in r.stdout \
        and "new MujocoPlant" in r.stdout


def test_unstable_mujoco_simulation_gives_nan_not_a_landed_pose():
    """A 1e300 m/s start makes MuJoCo warn and reset that simulation to qpos0 (landed at the
    origin); the plant reports NaN for that vehicle instead, until it is reset."""
    p = MujocoPlant(n=1)
    p.reset(pos=UP, motors=[H] * 4, vel=[0.0, 0.0, 1e300])
    s = p.step(np.full((1, 4), H))
    assert np.isnan(s.pos).all() and np.isnan(s.euler).all()
    assert np.isnan(p.step(np.full((1, 4), H)).vel).all()  # stays lost
    s = p.reset(pos=UP, motors=[H] * 4)
    assert s.is_finite().all()
    assert p.step(np.full((1, 4), H)).is_finite().all()
    json.dumps(p.describe())  # the plant is still usable


def test_unstable_vehicle_in_a_batch_leaves_the_others_alone():
    p = MujocoPlant(n=3)
    p.reset(pos=np.tile([0.0, 0.0, -1.0], (3, 1)), motors=np.full((3, 4), H),
            vel=[[0.0, 0.0, 0.0], [0.0, 0.0, 1e300], [0.0, 0.0, 0.0]])
    s = p.step(np.full((3, 4), H))
    assert np.isnan(s.pos[1]).all()
    assert np.isfinite(s.pos[[0, 2]]).all()
    alone = MujocoPlant(n=1)
    alone.reset(pos=UP, motors=[H] * 4)
    np.testing.assert_array_equal(s.pos[0], alone.step(np.full((1, 4), H)).pos[0])
