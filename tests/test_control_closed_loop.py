"""Closed loop, default gains, no disturbance, SMC and PID: the paper's flights, analytic plant.

One batch flies every trajectory for both controllers at once (SMC on the first half of the
vehicles, PID on the second), take-off and landing included; the tests read that log. The same
checks on the MuJoCo plant are in test_control_closed_loop_mujoco.py (it imports this module's
helpers and tests).
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc_gym.contracts import Observation, Reference, State
from quadsmc_gym.control import PIDController, SMCController, SMCGains
from quadsmc_gym.frames import wrap_angle
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.trajectories import TrajectoryBatch, make_trajectory

STEP_AXES = ("x", "y", "z", "yaw")
NAMES = ("hover", "rectangle", "figure8", *(f"step_{a}" for a in STEP_AXES))
CTRL = ("smc", "pid")


def _plant(kind: str, n: int):
    if kind == "analytic":
        return AnalyticPlant(n)
    mj = pytest.importorskip("quadsmc_gym.plant.mujoco_plant")
    return mj.MujocoPlant(n)


def _slice_ref(r: Reference, s: slice) -> Reference:
    return Reference(r.t, r.pos[s], r.vel[s], r.acc[s], r.yaw[s], r.yaw_rate[s], r.yaw_acc[s])


class _Split:
    """Several controllers, each on a contiguous block of the batch (a test harness only)."""

    def __init__(self, parts: list[tuple[object, int]]) -> None:
        self.parts = parts
        self.slices, i = [], 0
        for _, k in parts:
            self.slices.append(slice(i, i + k))
            i += k

    def reset(self, n: int) -> None:
        for (c, k), _ in zip(self.parts, self.slices, strict=True):
            c.reset(k)

    def act(self, obs: Observation) -> np.ndarray:
        out = [c.act(Observation(obs.state.select(s), _slice_ref(obs.ref, s)))
               for (c, _), s in zip(self.parts, self.slices, strict=True)]
        return np.concatenate(out, axis=0)


def fly(plant, controller, traj: TrajectoryBatch, duration: float,
        start: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Fly from ``start`` (default: landed; else hovering there at the hover throttle) for
    ``duration`` s; log state and reference."""
    if start is None:
        st: State = plant.reset()
    else:
        st = plant.reset(pos=start, motors=np.full((plant.n, 4), 0.332))
    controller.reset(plant.n)
    k_max = round(duration / plant.dt)
    log = {k: np.empty((k_max, plant.n, 3)) for k in ("pos", "euler", "ref_pos")}
    log["ref_yaw"] = np.empty((k_max, plant.n))
    log["t"] = np.empty(k_max)
    for k in range(k_max):
        m = controller.act(Observation(st, traj(st.t)))
        st = plant.step(m)
        ref = traj(st.t)
        log["t"][k] = st.t
        log["pos"][k], log["euler"][k] = st.pos, st.euler
        log["ref_pos"][k], log["ref_yaw"][k] = ref.pos, ref.yaw
    return log


def paper_trajectories(**kw: object) -> list:
    """hover, rectangle, figure eight, steps x, y, z, yaw (keyword arguments to every builder)."""
    trajs = [make_trajectory("hover", **kw), make_trajectory("rectangle", **kw),
             make_trajectory("figure8", **kw)]
    return trajs + [make_trajectory("step", axis=a, **kw) for a in STEP_AXES]


def fly_both(kind: str, trajs: list, start: np.ndarray | None = None):
    """SMC on the first len(trajs) vehicles, PID on the rest, one plant batch."""
    k = len(trajs)
    batch = TrajectoryBatch(trajs + trajs)
    plant = _plant(kind, 2 * k)
    ctrl = _Split([(SMCController(), k), (PIDController(), k)])
    return fly(plant, ctrl, batch, batch.duration + 1.0, start)


@pytest.fixture(scope="module")
def flights():
    # the analytic plant flies the paper's flights in full: take-off at 0.1 m/s, manoeuvre,
    # landing at 0.1 m/s (the figure eight's four loops make it a 66 s flight)
    trajs = paper_trajectories()
    return "analytic", trajs, fly_both("analytic", trajs)


def _col(name: str, ctrl: str) -> int:
    return NAMES.index(name) + (0 if ctrl == "smc" else len(NAMES))


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", CTRL)
def test_hover_30_s(flights, ctrl: str) -> None:
    kind, trajs, log = flights
    ph = trajs[0].phase("hover")
    sel = (log["t"] > ph.t_start) & (log["t"] <= ph.t_end)
    i = _col("hover", ctrl)
    err = log["pos"][sel, i] - log["ref_pos"][sel, i]
    rms = np.sqrt((err ** 2).sum(axis=1).mean())
    print(f"\n{kind} {ctrl} hover: 3-D RMS {100 * rms:.3f} cm over {ph.t_end - ph.t_start:.0f} s")
    # no disturbance, no noise: the SMC must hold 1 m within 1 cm RMS (issue spec); the PID too
    assert rms < 0.01
    # no steady-state offset: the mean error over the last 10 s is below 1 mm on every axis
    late = log["t"][sel] > ph.t_end - 10.0
    assert np.all(np.abs(err[late].mean(axis=0)) < 1e-3)


def _step_metrics(log, tr, col: int) -> tuple[float, float]:
    """(overshoot fraction, 2 % settling time after the step, s)."""
    t = log["t"]
    axis = tr.axis
    if axis == "yaw":
        y = np.unwrap(log["euler"][:, col, 2])
    else:
        y = log["pos"][:, col, {"x": 0, "y": 1, "z": 2}[axis]]
    k0 = np.searchsorted(t, tr.step_time)
    y0 = y[k0 - 1]
    size = tr.size if axis != "z" else -tr.size   # z: altitude gain = NED z decreasing
    rel = (y[k0:] - y0) / size
    end = np.searchsorted(t, tr.step_time + 9.0)  # before the landing settle
    rel = rel[: end - k0]
    overshoot = max(0.0, rel.max() - 1.0)
    outside = np.nonzero(np.abs(rel - 1.0) > 0.02)[0]
    settle = 0.0 if outside.size == 0 else t[k0 + outside[-1] + 1] - tr.step_time
    return overshoot, settle


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", CTRL)
@pytest.mark.parametrize("axis", STEP_AXES)
def test_step_responses(flights, ctrl: str, axis: str) -> None:
    kind, trajs, log = flights
    tr = trajs[3 + STEP_AXES.index(axis)]
    col = _col(f"step_{axis}", ctrl)
    overshoot, settle = _step_metrics(log, tr, col)
    print(f"\n{kind} {ctrl} step {axis}: overshoot {100 * overshoot:.1f} %, "
          f"settling (2 %) {settle:.2f} s")
    # 25 %: the default PID's horizontal loop is its stage-1 set (the trajectory gate refused
    # the stage-2 changes), which overshoots a raw 0.5 m step by 20-21 % (PX4 shapes such a
    # step with its jerk-limited trajectory generator, which the paper's step tests do not)
    assert overshoot <= 0.25
    assert settle <= 5.0


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", CTRL)
@pytest.mark.parametrize("name", ["rectangle", "figure8", "hover"])
def test_trajectories_complete_without_crash(flights, ctrl: str, name: str) -> None:
    kind, _, log = flights
    i = _col(name, ctrl)
    pos, eul = log["pos"][:, i], log["euler"][:, i]
    assert np.isfinite(pos).all() and np.isfinite(eul).all()
    err = pos - log["ref_pos"][:, i]
    yaw_err = wrap_angle(eul[:, 2] - log["ref_yaw"][:, i])
    rms = 100 * np.sqrt((err ** 2).mean(axis=0))
    yaw_rms = np.degrees(np.sqrt((yaw_err ** 2).mean()))
    print(f"\n{kind} {ctrl} {name}: RMS x y z {rms.round(2)} cm, max |e| "
          f"{100 * np.abs(err).max():.1f} cm, yaw RMS {yaw_rms:.2f} deg, "
          f"max tilt {np.degrees(np.abs(eul[:, :2]).max()):.1f} deg")
    # no crash: the vehicle tracks within 15 cm everywhere (the figure eight's peak speed is
    # 0.67 m/s; a crash or a flip is metres or tens of degrees), stays upright ...
    assert np.abs(err).max() < 0.15
    assert np.degrees(np.abs(eul[:, :2]).max()) < 30.0
    # ... and ends where the trajectory ends (landed: the CM at its landed height)
    np.testing.assert_allclose(pos[-1], log["ref_pos"][-1, i], atol=0.02)


def test_batch_equals_each_alone() -> None:
    """Three vehicles with three gain sets flown together give the trajectories each gives
    alone (the controller and plant are row-independent)."""
    g0 = SMCGains()
    sets = [g0, g0.replace(a1=(1.2, 2.0), k7=0.1), g0.replace(a3=(6.0, 10.0), eps=(0.3,) * 6)]
    starts = np.array([[0.0, 0.0, -1.0], [0.2, -0.1, -0.8], [-0.3, 0.2, -1.2]])
    traj = make_trajectory("step", axis="x", takeoff=False, landing=False, pre_s=0.5, hold_s=2.0)

    def run(gains, pos0):
        n = len(pos0)
        plant = AnalyticPlant(n)
        st = plant.reset(pos=pos0, motors=np.full((n, 4), 0.332))
        c = SMCController(gains=gains)
        c.reset(n)
        out = []
        for _ in range(500):
            st = plant.step(c.act(Observation(st, traj(st.t, n))))
            out.append(np.concatenate([st.pos, st.euler], axis=1))
        return np.array(out)

    together = run(sets, starts)
    for i in range(3):
        alone = run([sets[i]], starts[i:i + 1])
        np.testing.assert_allclose(together[:, i], alone[:, 0], rtol=0, atol=1e-9)
    # and a batched gain object is the same as the list
    batched = run(SMCGains.stack(sets), starts)
    np.testing.assert_array_equal(batched, together)
