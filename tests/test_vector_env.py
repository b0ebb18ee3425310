"""Native vector env: gym.make_vec, equivalence with single envs (bit for bit), Gymnasium 1.x
autoreset, seeding, infos, and the batch independence underneath (partial plant resets,
per-vehicle clocks and random streams)."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

import quadsmc_gym  # noqa: F401  (registers the ids)
from quadsmc_gym.envs.registration import ENV_IDS
from quadsmc_gym.envs.vector import S500FlightVectorEnv
from quadsmc_gym.plant.analytic import AnalyticPlant
from quadsmc_gym.plant.mujoco_plant import MujocoPlant
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.scenarios import fan_wind
from quadsmc_gym.world.sensors import SensorModel
from quadsmc_gym.world.turbulence import ChamberTurbulence
from quadsmc_gym.world.wind import Gust, Sinusoid

HOVER_ID = "quadsmc_gym/S500Hover-v1"
FLIGHT_IDS = [i for i in ENV_IDS if "GainTuning" not in i]
H = S500.hover_throttle
# a short flight that starts airborne and ends after 0.3 s (75 ticks): truncations in a test
SHORT = dict(takeoff=False, landing=False, hold_s=0.3, settle_s=0.0)


def make_vec(n, **kw):
    return gym.make_vec(HOVER_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)


# ------------------------------------------------------------------ construction and spaces
@pytest.mark.parametrize("env_id", FLIGHT_IDS)
def test_make_vec_gives_the_native_vector_env_for_every_task(env_id):
    v = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point",
                     backend="analytic")
    single = gym.make(env_id, backend="analytic")
    assert isinstance(v.unwrapped, S500FlightVectorEnv) and v.num_envs == 3
    assert v.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert v.single_observation_space == single.observation_space
    assert v.single_action_space == single.action_space
    assert v.observation_space == gym.vector.utils.batch_space(single.observation_space, 3)
    assert v.action_space == gym.vector.utils.batch_space(single.action_space, 3)
    assert v.unwrapped.max_episode_steps == single.spec.max_episode_steps
    obs, _ = v.reset(seed=0)
    assert v.observation_space.contains(obs)
    obs, r, te, tr, _ = v.step(v.action_space.sample())
    assert v.observation_space.contains(obs)
    assert r.shape == te.shape == tr.shape == (3,) and te.dtype == tr.dtype == np.bool_
    v.close()


def test_bad_arguments_raise_with_the_allowed_values():
    with pytest.raises(ValueError, match="allowed"):
        make_vec(2, bogus=1)
    with pytest.raises(ValueError, match="num_envs"):
        S500FlightVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="one per sub-env"):
        make_vec(3, scenario=["nominal", "wind"], backend="analytic")
    with pytest.raises(ValueError, match="unknown scenario"):
        make_vec(2, scenario=["nominal", "nope"], backend="analytic")
    v = make_vec(2, backend="analytic")
    with pytest.raises(RuntimeError, match="reset"):
        v.step(np.full((2, 4), H))
    v.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        v.step(np.full((3, 4), H))


# ------------------------------------------------------------------ equivalence
def _compare(backend, n, ticks, scenario, traj, seed=100, **extra):
    """Step a vector env and n single envs (gym.make, same seeds) with the same actions; return
    the max abs difference of obs, rewards, truth, wind and reward terms, and the counts of
    terminations, truncations and invalid actions seen. Flags must match exactly. ``extra``:
    more env arguments (both kinds)."""
    kw = dict(backend=backend, trajectory_kwargs=traj, **extra)
    scen = scenario if isinstance(scenario, list) else [scenario] * n
    v = make_vec(n, scenario=scenario, **kw)
    envs = [gym.make(HOVER_ID, scenario=scen[i], **kw) for i in range(n)]
    ov, iv = v.reset(seed=seed)
    singles = [e.reset(seed=seed + i) for i, e in enumerate(envs)]
    diff = max(np.abs(ov[k][i] - singles[i][0][k]).max() for k in ov for i in range(n))
    rng = np.random.default_rng(0)
    done = np.zeros(n, dtype=bool)
    counts = {"terminated": 0, "truncated": 0, "invalid": 0, "autoreset": 0}
    for k in range(ticks):
        a = np.clip(H + 0.05 * rng.standard_normal((n, 4)), 0.0, 1.0)
        if k % 50 >= 20:
            a[(k // 50) % n] = [1.0, 0.0, 1.0, 0.0]  # front motors only: a crash (tilt)
        if k == 40:
            a[1] = np.nan  # invalid action: terminates without stepping
        ov, rv, tv, trv, iv = v.step(a)
        for i, e in enumerate(envs):
            if done[i]:
                o, info = e.reset()
                r, te, tr = 0.0, False, False
                counts["autoreset"] += 1
            else:
                o, r, te, tr, info = e.step(a[i])
            assert bool(tv[i]) == te and bool(trv[i]) == tr, (k, i)
            assert iv["termination"][i] == info["termination"]
            diff = max(diff, abs(rv[i] - r), *(np.abs(ov[q][i] - o[q]).max() for q in o))
            diff = max(diff, *(np.abs(iv["truth"][q][i] - info["truth"][q]).max()
                               for q in info["truth"]))
            diff = max(diff, np.abs(iv["wind"][i] - info["wind"]).max(),
                       np.abs(iv["motors_applied"][i] - info["motors_applied"]).max(),
                       np.abs(iv["motors_commanded"][i] - info["motors_commanded"]).max())
            assert bool(iv["reward_terms"]["_position"][i]) == bool(info["reward_terms"])
            for q, val in info["reward_terms"].items():
                diff = max(diff, abs(iv["reward_terms"][q][i] - val))
            if info["payload_pos"] is not None:
                assert iv["_payload_pos"][i]
                diff = max(diff, np.abs(iv["payload_pos"][i] - info["payload_pos"]).max())
            else:
                assert not iv["_payload_pos"][i]
            if "invalid_action" in info:
                counts["invalid"] += 1
                assert iv["_invalid_action"][i]
                assert iv["invalid_action"][i] == info["invalid_action"]
            counts["terminated"] += te
            counts["truncated"] += tr
            done[i] = te or tr
    v.close()
    return diff, counts


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_sixteen_sub_envs_equal_sixteen_single_envs_bit_for_bit(backend):
    # the default scenario "nominal": stochastic room turbulence and VIO/IMU sensor noise. Each
    # sub-env must equal the single env with the same seed exactly (every draw is per vehicle,
    # every sum in a fixed order), through crashes, an invalid action and their autoresets.
    traj = dict(takeoff=False, landing=False, hold_s=0.5, settle_s=0.0)  # 125 ticks
    diff, c = _compare(backend, 16, 250, "nominal", traj)
    print(backend, "nominal", diff, c)
    assert diff == 0.0
    assert c["terminated"] >= 4 and c["invalid"] == 1 and c["truncated"] >= 8
    assert c["autoreset"] >= 12


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_mixed_scenarios_with_truncations_equal_single_envs(backend):
    # four scenarios (two payloads, the fan) in one vector env: one plant per scenario, results
    # reassembled in sub-env order; a 75-tick trajectory truncates every sub-env 3 times.
    scen = ["nominal", "wind", "weight_offset", "wind_weight", "weight_cm", "nominal", "wind",
            "weight_offset"]
    diff, c = _compare(backend, 8, 240, scen, SHORT)
    print(backend, "mixed", diff, c)
    assert diff == 0.0
    assert c["truncated"] >= 16 and c["autoreset"] >= 16


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
@pytest.mark.parametrize("world", ["lab", "ideal"])
def test_randomised_sub_envs_equal_single_envs(backend, world):
    # domain randomisation on: every episode (the first and each autoreset, a partial reset of
    # the plant) draws the sub-env's vehicle, noise scale and, in the lab world, its real
    # vehicle (motor spread, CM offset, battery sag, curvature) and attitude bias from its own
    # seed, as the single env does: bit for bit.
    diff, c = _compare(backend, 6, 160, "nominal", SHORT, domain_randomization=True,
                       world=world)
    print(backend, world, "randomised", diff, c)
    assert diff == 0.0
    assert c["truncated"] >= 6 and c["autoreset"] >= 6 and c["invalid"] == 1


# ------------------------------------------------------------------ autoreset and seeding
def test_next_step_autoreset_semantics():
    v = make_vec(3, backend="analytic", trajectory_kwargs=SHORT)
    v.reset(seed=1)
    a = np.full((3, 4), H)
    a[0] = [1.0, 0.0, 1.0, 0.0]  # sub-env 0 crashes (tilt) within a few ticks
    for _ in range(200):
        obs, r, te, tr, info = v.step(a)
        if te[0]:
            break
    assert te[0] and not tr[0] and info["termination"][0] in ("tilt", "wall", "floor")
    assert r[0] < -50  # the crash term on the terminating tick
    # the next step resets sub-env 0: its action is ignored (even NaN), reward 0, no flags,
    # and its obs is the reset obs of a fresh episode
    a[0] = np.nan
    obs, r, te, tr, info = v.step(a)
    assert r[0] == 0.0 and not te[0] and not tr[0]
    assert "_invalid_action" not in info or not info["_invalid_action"][0]
    assert info["t"][0] == 0.0 and info["termination"][0] == ""
    assert not info["reward_terms"]["_position"][0] and info["reward_terms"]["_position"][1]
    np.testing.assert_array_equal(info["motors_commanded"][0], 0.0)
    np.testing.assert_allclose(obs["reference"][0, :3], [0.0, 0.0, -1.0])
    assert info["t"][1] > 0  # the others went on
    # the step after that is an ordinary step of the new episode
    a[0] = H
    obs, r, te, tr, info = v.step(a)
    assert info["t"][0] == pytest.approx(1 / 250) and r[0] != 0.0


def test_truncation_at_the_registered_limit_counts_every_step():
    v = make_vec(2, backend="analytic", trajectory_kwargs=SHORT, max_episode_steps=10)
    v.reset(seed=0)
    a = np.full((2, 4), H)
    for k in range(10):
        _, _, te, tr, _ = v.step(a)
        assert tr.all() == (k == 9) and not te.any()
    _, r, te, tr, info = v.step(a)
    np.testing.assert_array_equal(r, 0.0)
    assert not (te | tr).any() and (info["t"] == 0).all()


def test_seeding_same_seed_same_run_and_per_sub_env_seeds():
    def run(seed):
        v = make_vec(3, backend="analytic")
        obs, _ = v.reset(seed=seed)
        out = [obs]
        for _ in range(5):
            out.append(v.step(np.full((3, 4), H))[0])
        return out

    a, b = run(7), run(7)
    assert all(data_equivalence(x, y, exact=True) for x, y in zip(a, b, strict=True))
    c = run(8)
    assert not data_equivalence(a[-1], c[-1])
    # seed s gives sub-env i the seed s + i: a list [7, 8, 9] is the same
    d = run([7, 8, 9])
    assert all(data_equivalence(x, y, exact=True) for x, y in zip(a, d, strict=True))
    # sub-env 1 of seed 7 = sub-env 0 of seed 8
    np.testing.assert_array_equal(a[-1]["state"][1], c[-1]["state"][0])
    # None: fresh entropy, still valid
    v = make_vec(2, backend="analytic")
    obs, _ = v.reset()
    assert v.observation_space.contains(obs)


def test_reset_mask_resets_only_those_sub_envs():
    kw = dict(backend="analytic")
    v = make_vec(3, **kw)
    ref = make_vec(3, **kw)
    v.reset(seed=3)
    ref.reset(seed=3)
    a = np.full((3, 4), H + 0.02)
    for _ in range(20):
        v.step(a)
        ref.step(a)
    obs, info = v.reset(seed=[None, 50, None], options={"reset_mask": np.array([0, 1, 0],
                                                                               bool)})
    np.testing.assert_array_equal(info["_t"], [False, True, False])
    single = gym.make(HOVER_ID, **kw)
    o1, _ = single.reset(seed=50)
    np.testing.assert_array_equal(obs["state"][1], o1["state"])
    # the other two did not move: they continue exactly as the untouched twin
    for _ in range(5):
        ov = v.step(a)[0]
        orf = ref.step(a)[0]
        o1 = single.step(a[1])[0]
    np.testing.assert_array_equal(ov["state"][[0, 2]], orf["state"][[0, 2]])
    np.testing.assert_array_equal(ov["state"][1], o1["state"])


def test_info_format_and_returned_arrays_are_not_reused():
    v = make_vec(4, backend="analytic", scenario=["nominal", "weight_cm", "nominal", "wind"])
    obs, info = v.reset(seed=0)
    for key in ("t", "wind", "motors_commanded", "motors_applied", "termination", "truth",
                "reference", "reward_terms"):
        assert info[f"_{key}"].all(), key
    np.testing.assert_array_equal(info["_payload_pos"], [False, True, False, False])
    assert np.isnan(info["payload_pos"][0]).all() and np.isfinite(info["payload_pos"][1]).all()
    assert info["truth"]["pos"].shape == (4, 3) and info["reference"]["yaw"].shape == (4,)
    assert v.unwrapped.groups[1][1].tolist() == [1]  # the payload scenario has its own plant
    first = copy.deepcopy(obs)
    obs2 = v.step(np.full((4, 4), H))[0]
    assert data_equivalence(obs, first, exact=True)  # the env did not write into old obs
    assert not data_equivalence(obs2, first)
    # rewards are the sum of the terms
    _, r, _, _, info = v.step(np.full((4, 4), H))
    total = sum(info["reward_terms"][k] for k in ("position", "attitude", "effort", "crash"))
    np.testing.assert_allclose(r, total, rtol=0, atol=1e-12)


def test_pwm_actions_and_gymnasium_vector_wrappers():
    v = make_vec(2, backend="analytic", action_type="pwm")
    assert v.single_action_space.low[0] == S500.pwm_min_us
    w = gym.wrappers.vector.RecordEpisodeStatistics(
        gym.make_vec(HOVER_ID, num_envs=2, vectorization_mode="vector_entry_point",
                     backend="analytic", trajectory_kwargs=SHORT))
    w.reset(seed=0)
    episodes = 0
    for _ in range(80):
        info = w.step(np.full((2, 4), H))[4]
        if "episode" in info:
            episodes += int(info["_episode"].sum())
    assert episodes == 2  # both truncated at tick 75
    f = gym.wrappers.vector.FlattenObservation(make_vec(2, backend="analytic"))
    obs, _ = f.reset(seed=0)
    assert obs.shape == (2, 28)


def test_pickling_keeps_every_kwarg():
    v = make_vec(2, backend="analytic", scenario=["wind", "nominal"], action_type="pwm",
                 trajectory_kwargs=SHORT)
    for clone in (copy.deepcopy(v.unwrapped), pickle.loads(pickle.dumps(v.unwrapped))):
        assert clone._init_kwargs == v.unwrapped._init_kwargs
        assert clone.action_type == "pwm" and clone.num_envs == 2
        o1, _ = clone.reset(seed=4)
        o2, _ = v.reset(seed=4)
        assert data_equivalence(o1, o2, exact=True)


# ------------------------------------------------------------------ the layers underneath
@pytest.mark.parametrize("cls", [AnalyticPlant, MujocoPlant])
def test_partial_plant_reset_leaves_the_other_rows_bit_identical(cls):
    """Rows 1 and 3 of a 5-vehicle plant are reset mid-flight; the other rows must continue
    exactly as in a twin that was not reset, and the reset rows exactly as fresh vehicles."""
    n = 5
    kw = dict(payload="offset", ground_effect=True)
    a, b = cls(n=n, wind=fan_wind(), **kw), cls(n=n, wind=fan_wind(), **kw)
    start = dict(pos=np.tile([0.0, 0.0, -1.0], (n, 1)), motors=np.full((n, 4), H))
    for p in (a, b):
        p.reset(seed=list(range(n)), **start)
    rng = np.random.default_rng(2)
    cmds = H + rng.uniform(-0.03, 0.03, (120, n, 4))
    ids = np.array([1, 3])
    solo = [cls(n=1, wind=fan_wind(), **kw) for _ in ids]
    for k in range(120):
        if k == 37:  # not a multiple of the PWM / re-orthonormalisation period
            a.reset(seed=[11, 13], pos=np.tile([0.1, 0.0, -0.9], (2, 1)),
                    motors=np.full((2, 4), H), ids=ids)
            for s, sd in zip(solo, (11, 13), strict=True):
                s.reset(seed=sd, pos=[0.1, 0.0, -0.9], motors=np.full(4, H))
            np.testing.assert_array_equal(a.episode_t[ids], 0.0)
        sa, sb = a.step(cmds[k]), b.step(cmds[k])
        others = [0, 2, 4]
        for f in ("pos", "vel", "euler", "rates", "motors", "payload_pos", "payload_vel"):
            np.testing.assert_array_equal(getattr(sa, f)[others], getattr(sb, f)[others])
        np.testing.assert_array_equal(a.last_wind[others], b.last_wind[others])
        if k >= 37:
            for j, s in zip(ids, solo, strict=True):
                ss = s.step(cmds[k, j:j + 1])
                for f in ("pos", "vel", "euler", "rates", "motors", "payload_pos"):
                    np.testing.assert_array_equal(getattr(sa, f)[j], getattr(ss, f)[0])
    assert a.t == b.t and a.episode_t[0] == a.t and a.episode_t[1] < a.t


def test_partial_reset_of_a_plant_takes_only_those_rows_new_vehicles():
    p = AnalyticPlant(n=3)
    p.reset(pos=np.tile([0.0, 0.0, -1.0], (3, 1)))
    heavy = S500.replace(m=1.6)
    p.set_vehicles([heavy, heavy, heavy])
    p.reset(pos=[0.0, 0.0, -1.0], ids=[1])
    assert [v.m for v in p.vehicles] == [S500.m, 1.6, S500.m]
    p.reset(pos=[0.0, 0.0, -1.0], ids=[0, 2])  # the still-pending rows
    assert [v.m for v in p.vehicles] == [1.6, 1.6, 1.6]


def test_wind_fields_take_per_vehicle_times():
    pos = np.tile([0.0, 0.0, -1.0], (3, 1))
    t = np.array([0.0, 0.6, 2.0])
    for f in (Gust(t_start=0.5, rise_time=0.2, hold_time=0.5), Sinusoid(),
              FanJet(t_on=0.5, ramp_time=1.0)):
        v = f.velocity(t, pos)
        for i in range(3):
            np.testing.assert_array_equal(v[i], f.velocity(float(t[i]), pos[i:i + 1])[0])
    with pytest.raises(ValueError, match="per-vehicle"):
        Gust().velocity(np.zeros(2), pos)


def test_turbulence_and_sensor_rows_reset_alone():
    pos = np.tile([0.0, 0.0, -1.0], (4, 1))
    a, b, solo = ChamberTurbulence(), ChamberTurbulence(), ChamberTurbulence()
    a.reset(4, [1, 2, 3, 4])
    b.reset(4, [1, 2, 3, 4])
    for k in range(10):
        a.velocity(k * 0.004, pos)
        b.velocity(k * 0.004, pos)
    a.reset(4, [9], ids=[2])
    solo.reset(1, 9)
    times = np.full(4, 10 * 0.004)  # the twin b keeps every row's clock
    times_a = times.copy()
    times_a[2] = 0.0  # row 2 of a restarted its clock
    for _ in range(10):
        va, vb = a.velocity(times_a, pos), b.velocity(times, pos)
        vs = solo.velocity(float(times_a[2]), pos[:1])
        np.testing.assert_array_equal(va[[0, 1, 3]], vb[[0, 1, 3]])
        np.testing.assert_array_equal(va[2], vs[0])
        times += 0.004
        times_a += 0.004
    with pytest.raises(ValueError, match="backwards"):
        a.velocity(times_a - 1.0, pos)
    # sensors: a reset row starts afresh; the others do not notice
    from quadsmc_gym.contracts import State

    st = State(0.0, pos, np.zeros((4, 3)), np.zeros((4, 3)), np.zeros((4, 3)),
               np.full((4, 4), H))
    s1, s2, s3 = SensorModel(), SensorModel(), SensorModel()
    s1.reset(4, [5, 6, 7, 8])
    s2.reset(4, [5, 6, 7, 8])
    for _ in range(7):
        s1.measure(st)
        s2.measure(st)
    s1.reset(4, [42], ids=[0])
    s3.reset(1, 42)
    one = State(0.0, pos[:1], *(np.zeros((1, 3)),) * 3, np.full((1, 4), H))
    for _ in range(5):
        e1, e2, e3 = s1.measure(st), s2.measure(st), s3.measure(one)
        np.testing.assert_array_equal(e1.pos[1:], e2.pos[1:])
        np.testing.assert_array_equal(e1.rates[0], e3.rates[0])


def _leaves(x):
    """The arrays of a step's / reset's result (dicts and tuples walked), in a fixed order."""
    if isinstance(x, dict):
        return [leaf for k in sorted(x) for leaf in _leaves(x[k])]
    if isinstance(x, (tuple, list)):
        return [leaf for v in x for leaf in _leaves(v)]
    return [x]


def _same(x, y):
    """Bit for bit (NaN-safe), dtype, shape and layout; object arrays by value."""
    lx, ly = _leaves(x), _leaves(y)
    assert len(lx) == len(ly)
    for a, b in zip(lx, ly, strict=True):
        assert type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape
        assert a.flags.c_contiguous == b.flags.c_contiguous
        assert a.tolist() == b.tolist() if a.dtype == object else a.tobytes() == b.tobytes()


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_one_scenario_returns_fresh_arrays_and_ignores_writes_into_them(backend):
    """One scenario (one group: the step takes the plant's and sensors' arrays without copying
    them): no array returned is written by later steps, partial resets or invalid actions, and
    writing into every returned array changes nothing the env returns afterwards."""
    kw = dict(backend=backend, trajectory_kwargs=SHORT, max_episode_steps=30)
    a, b = make_vec(3, **kw), make_vec(3, **kw)
    ra, rb = a.reset(seed=1), b.reset(seed=1)
    returned, kept = [ra], [copy.deepcopy(ra)]
    for k in range(90):  # through an invalid action, a partial reset and truncations
        _same(ra, rb)
        co_a, co_b = a.unwrapped.controller_observation, b.unwrapped.controller_observation
        _same((co_a.state.pos, co_a.state.rates, co_a.motors),
              (co_b.state.pos, co_b.state.rates, co_b.motors))
        for leaf in _leaves(rb):  # scribble over everything b returned
            leaf[...] = "x" if leaf.dtype == object else ~leaf if leaf.dtype == bool else 1e9
        act = np.full((3, 4), H)
        if k in (5, 40):
            act[1] = np.nan
        if k == 20:
            mask = np.array([True, False, True])
            ra = a.reset(options={"reset_mask": mask})
            rb = b.reset(options={"reset_mask": mask})
        else:
            ra, rb = a.step(act), b.step(act)
        returned.append(ra)
        kept.append(copy.deepcopy(ra))
    steps = [r for r in returned if len(r) == 5]
    assert sum("invalid_action" in r[4] for r in steps) == 2
    assert sum(int(r[3].sum()) for r in steps) >= 3  # truncations (and their autoresets)
    for r, c in zip(returned, kept, strict=True):
        _same(r, c)
