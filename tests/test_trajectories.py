"""Trajectories: analytic derivatives vs finite differences, continuity, the paper's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.frames import wrap_angle
from quadsmc_gym.trajectories import (
    TRAJECTORY_NAMES,
    Reference,
    StepTest,
    Trajectory,
    TrajectoryBatch,
    make_trajectory,
)
from quadsmc_gym.vehicle import S500

Z_LANDED = -S500.cm_height_landed

ALL = [
    ("hover", {}),
    ("rectangle", {}),
    ("figure8", {}),
    ("step", {"axis": "x", "transition_s": 1.5}),
    ("step", {"axis": "y", "transition_s": 1.5}),
    ("step", {"axis": "z", "transition_s": 1.5}),
    ("step", {"axis": "yaw", "transition_s": 1.5}),
]


def _ids(case: tuple[str, dict]) -> str:
    return case[0] + "".join(f"-{v}" for v in case[1].values())


@pytest.fixture(scope="module", params=ALL, ids=_ids)
def traj(request: pytest.FixtureRequest) -> Trajectory:
    name, kw = request.param
    return make_trajectory(name, **kw)


def test_derivatives_match_finite_differences(traj: Trajectory) -> None:
    # Central differences with step h: vel vs d(pos)/dt and yaw_rate vs d(yaw)/dt have error
    # h^2/6 max|jerk| <= 1e-8 * O(10) for these gentle paths -> 1e-6 tolerance. acc vs d(vel)/dt
    # and yaw_acc vs d(yaw_rate)/dt: the minimum-jerk blends have a jerk step at segment ends, so
    # the central difference is off by up to h/4 |jump| ~ 1e-4 -> 1e-3 tolerance.
    h = 1e-4
    t = np.linspace(0.0, traj.duration, 6001)[1:-1]
    s, sp, sm = traj.sample(t), traj.sample(t + h), traj.sample(t - h)
    np.testing.assert_allclose((sp.pos - sm.pos) / (2 * h), s.vel, atol=1e-6)
    np.testing.assert_allclose((sp.vel - sm.vel) / (2 * h), s.acc, atol=1e-3)
    np.testing.assert_allclose((sp.yaw - sm.yaw) / (2 * h), s.yaw_rate, atol=1e-6)
    np.testing.assert_allclose((sp.yaw_rate - sm.yaw_rate) / (2 * h), s.yaw_acc, atol=1e-3)
    # and the second difference of position (h = 1e-3: truncation 1e-7 x snap, roundoff 1e-10)
    h2 = 1e-3
    s2p, s2m = traj.sample(t + h2), traj.sample(t - h2)
    np.testing.assert_allclose((s2p.pos - 2 * s.pos + s2m.pos) / h2**2, s.acc, atol=2e-3)


def test_continuity_at_every_segment_boundary(traj: Trajectory) -> None:
    # Position, velocity, acceleration and the yaw triple are continuous: across a boundary
    # (+-1e-9 s) nothing may change by more than Lipschitz x 2e-9 ~ 1e-8.
    b = traj.boundaries
    assert b.size > 3
    lo, hi = traj.sample(b - 1e-9), traj.sample(b + 1e-9)
    for name in ("pos", "vel", "acc", "yaw", "yaw_rate", "yaw_acc"):
        np.testing.assert_allclose(getattr(lo, name), getattr(hi, name), atol=1e-7,
                                   err_msg=name)


def test_starts_landed_climbs_and_lands_at_0_1_m_per_s(traj: Trajectory) -> None:
    s = traj.sample(np.array([0.0, traj.duration, traj.duration + 5.0]))
    assert s.pos[0, 2] == pytest.approx(Z_LANDED)
    assert s.pos[1, 2] == pytest.approx(Z_LANDED)
    np.testing.assert_allclose(s.pos[2], s.pos[1])  # holds the final point after the end
    np.testing.assert_allclose(s.vel[[0, 1, 2]], 0.0, atol=1e-12)
    up, down = traj.phase("takeoff"), traj.phase("landing")
    # climb: constant 0.1 m/s between the 1 s blends, ends at 1 m altitude
    t_up = np.linspace(up.t_start + 1.0, up.t_end - 1.0, 50)
    np.testing.assert_allclose(traj.sample(t_up).vel, [[0, 0, -0.1]] * 50, atol=1e-12)
    assert traj(up.t_end).pos[0, 2] == pytest.approx(-1.0)
    assert up.t_end - up.t_start == pytest.approx((1.0 - S500.cm_height_landed) / 0.1 + 1.0)
    t_dn = np.linspace(down.t_start + 1.0, down.t_end - 1.0, 50)
    np.testing.assert_allclose(traj.sample(t_dn).vel[:, 2], 0.1, atol=1e-12)
    # a settle hover after the climb
    settle = traj.phase("settle")
    assert settle.t_start == pytest.approx(up.t_end) and settle.t_end - settle.t_start == 2.0


def test_hover_holds_the_setpoint() -> None:
    tr = make_trajectory("hover", hold_s=10.0)
    ph = tr.phase("hover")
    s = tr.sample(np.linspace(ph.t_start, ph.t_end, 20))
    np.testing.assert_allclose(s.pos, [[0, 0, -1.0]] * 20)
    assert np.all(s.yaw == 0) and np.all(s.vel == 0) and np.all(s.acc == 0)


def test_rectangle_geometry() -> None:
    tr = make_trajectory("rectangle")
    ph = tr.phase("rectangle")
    assert ph.t_end - ph.t_start == pytest.approx(2 * 4 * (3.0 + 1.0))
    corners = np.array([[0.3, 0, -1], [0.3, 0.3, -1], [0, 0.3, -1], [0, 0, -1]] * 2)
    # mid-hover at each corner: 3 s side then 1 s hold; corner k held over [4k + 3, 4k + 4]
    t_mid = ph.t_start + 4.0 * np.arange(8) + 3.5
    s = tr.sample(t_mid)
    np.testing.assert_allclose(s.pos, corners, atol=1e-12)
    np.testing.assert_allclose(s.vel, 0.0, atol=1e-12)
    # each side takes exactly 3 s and moves along one axis only
    side = tr.sample(np.linspace(ph.t_start, ph.t_start + 3.0, 101))
    assert np.ptp(side.pos[:, 1]) == 0 and np.ptp(side.pos[:, 0]) == pytest.approx(0.3)
    everything = tr.sample(np.linspace(0, tr.duration, 5000))
    assert np.all(everything.yaw == 0)


def test_figure_eight_geometry_period_and_heading() -> None:
    r, period = 0.3, 8.0
    tr = make_trajectory("figure8", radius=r, period_s=period)
    ph = tr.phase("figure8")
    assert ph.t_end - ph.t_start == pytest.approx(4 * period + 4.0)  # 4 loops + entry/exit
    # cruise: between the 4 s entry ramp and the exit ramp
    t = np.linspace(ph.t_start + 4.0, ph.t_start + 4.0 + period, 4001)
    s = tr.sample(t)
    d = s.pos - np.array([0, 0, -1.0])
    assert np.abs(d[:, 0]).max() == pytest.approx(2 * r, rel=1e-5)  # lobes 2R x 2R
    assert np.abs(d[:, 1]).max() == pytest.approx(r, rel=1e-5)
    assert np.all(d[:, 2] == 0)
    # one loop every 8 s
    s_next = tr.sample(t[:-1000] + period)
    np.testing.assert_allclose(s_next.pos, s.pos[:-1000], atol=1e-9)
    np.testing.assert_allclose(s_next.yaw, s.yaw[:-1000], atol=1e-9)
    # heading = direction of travel
    heading = np.arctan2(s.vel[:, 1], s.vel[:, 0])
    np.testing.assert_allclose(wrap_angle(s.yaw - heading), 0.0, atol=1e-9)
    # four loops: the path passes the centre twice per loop (once per lobe) -> 8 passes
    full = tr.sample(np.linspace(ph.t_start + 1e-6, ph.t_end - 1e-6, 40001))
    x = full.pos[:, 0]
    assert np.count_nonzero(np.sign(x[1:]) != np.sign(x[:-1])) == 7  # 8 half-loops, 7 inner
    # it starts and ends at the hover point at rest (smooth entry/exit) facing the path
    for ref in (tr(ph.t_start), tr(ph.t_end)):
        np.testing.assert_allclose(ref.pos[0], [0, 0, -1.0], atol=1e-12)
        np.testing.assert_allclose(ref.vel[0], 0.0, atol=1e-12)
        assert ref.yaw[0] == pytest.approx(math.pi / 4)
    # the heading is turned from 0 before the entry and back to 0 after the exit
    assert tr(ph.t_start - 3.0).yaw[0] == 0.0 and tr(ph.t_end + 3.0).yaw[0] == pytest.approx(0.0)


@pytest.mark.parametrize(("axis", "delta_pos", "delta_yaw"), [
    ("x", (0.5, 0, 0), 0.0), ("y", (0, 0.5, 0), 0.0), ("z", (0, 0, -0.3), 0.0),
    ("yaw", (0, 0, 0), math.pi / 2)])
def test_step_tests(axis: str, delta_pos: tuple[float, float, float], delta_yaw: float) -> None:
    tr = make_trajectory("step", axis=axis)
    assert isinstance(tr, StepTest) and tr.axis == axis
    ts = tr.step_time
    assert ts == pytest.approx(tr.phase("takeoff").t_end + 2.0)
    before, after = tr(ts - 1e-9), tr(ts)
    np.testing.assert_allclose(before.pos[0], [0, 0, -1.0], atol=1e-12)
    np.testing.assert_allclose(after.pos[0] - before.pos[0], delta_pos, atol=1e-12)
    assert after.yaw[0] - before.yaw[0] == pytest.approx(delta_yaw)
    # a true step: no feed-forward; the hold lasts 10 s
    assert np.all(after.vel == 0) and np.all(after.acc == 0) and after.yaw_rate[0] == 0
    assert tr.phase("step").t_end - ts == pytest.approx(10.0)
    # landing from where the step left the vehicle
    end = tr(tr.duration)
    np.testing.assert_allclose(end.pos[0, :2], np.array(delta_pos[:2]), atol=1e-12)


def test_step_without_takeoff_for_tuning() -> None:
    tr = make_trajectory("step", axis="z", takeoff=False, landing=False, hold_s=5.0)
    assert tr.duration == pytest.approx(6.0) and tr.step_time == pytest.approx(1.0)
    assert tr(0.0).pos[0, 2] == -1.0 and tr(1.0).pos[0, 2] == pytest.approx(-1.3)


def test_batch_mixes_trajectories_per_vehicle() -> None:
    trs = [make_trajectory("step", axis=a, takeoff=False, landing=False) for a in
           ("x", "y", "z", "yaw")]
    batch = TrajectoryBatch(trs * 3)
    assert batch.n == 12
    ref = batch(5.0)
    assert isinstance(ref, Reference) and ref.pos.shape == (12, 3) and ref.yaw.shape == (12,)
    for i in range(12):
        solo = trs[i % 4](5.0)
        np.testing.assert_array_equal(ref.pos[i], solo.pos[0])
        np.testing.assert_array_equal(ref.yaw[i], solo.yaw[0])
    r3 = trs[0](5.0, n=3)
    assert r3.n == 3 and np.all(r3.pos == r3.pos[0])


def test_call_and_sample_agree() -> None:
    tr = make_trajectory("figure8", takeoff=False, landing=False)
    t = np.linspace(0, tr.duration, 37)
    s = tr.sample(t)
    for i, ti in enumerate(t):
        r = tr(ti)
        np.testing.assert_allclose(r.pos[0], s.pos[i], atol=1e-12)
        np.testing.assert_allclose(r.acc[0], s.acc[i], atol=1e-12)
        assert r.yaw_acc[0] == pytest.approx(s.yaw_acc[i], abs=1e-12)


def test_registry_and_bad_arguments() -> None:
    assert set(TRAJECTORY_NAMES) == {"hover", "rectangle", "figure8", "step"}
    with pytest.raises(ValueError, match="valid names: hover, rectangle, figure8, step"):
        make_trajectory("circle")
    with pytest.raises(ValueError, match="step axis 'roll'"):
        make_trajectory("step", axis="roll")
    with pytest.raises(ValueError, match="radius"):
        make_trajectory("figure8", radius=-0.3)
    with pytest.raises(ValueError, match="laps"):
        make_trajectory("rectangle", laps=1.5)
    with pytest.raises(ValueError, match="finite"):
        make_trajectory("hover")(float("nan"))
    with pytest.raises(ValueError, match="not a Trajectory"):
        TrajectoryBatch(["hover"])  # type: ignore[list-item]


@pytest.mark.parametrize("task", TRAJECTORY_NAMES)
def test_reference_table_is_the_trajectory_bit_for_bit(task):
    """The tabulated rows are ``trajectory(t)`` at every tick (whole table, blocks of 256 ticks,
    a flight too long to tabulate), including ticks past the end (the final point)."""
    from quadsmc_gym.trajectories import REF_COLUMNS, ReferenceTable

    kw = {"axis": "yaw"} if task == "step" else {}
    traj = make_trajectory(task, **kw)
    hz = 250.0
    max_steps = int(np.ceil(traj.duration * hz - 1e-9))
    full = ReferenceTable(traj, hz, max_steps)
    blocked = ReferenceTable(traj, hz, max_steps, block=256)
    ticks = np.r_[np.arange(0, max_steps + 40, 7), 255, 256, 257, max_steps, max_steps + 1,
                  max_steps + 2, 3 * max_steps]
    got = full.rows(ticks)
    for j, k in enumerate(ticks.tolist()):
        r = traj(k / hz)
        want = np.concatenate([r.pos[0], r.vel[0], r.acc[0], r.yaw, r.yaw_rate, r.yaw_acc])
        np.testing.assert_array_equal(got[j], want, err_msg=f"tick {k}")
        np.testing.assert_array_equal(blocked.row(k)[0], want, err_msg=f"tick {k} (blocked)")
        for name, col in REF_COLUMNS.items():
            np.testing.assert_array_equal(got[j][col], np.ravel(getattr(r, name)))
    np.testing.assert_array_equal(blocked.rows(ticks), got)
    long = ReferenceTable(traj, hz, ReferenceTable.FULL_MAX_TICKS)  # too long: evaluated
    np.testing.assert_array_equal(long.rows(ticks), got)
    assert long._rows.shape[0] < ReferenceTable.FULL_MAX_TICKS
