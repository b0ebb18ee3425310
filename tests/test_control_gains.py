"""Gain sets: the stability-constrained search space, named refusals, files, batches."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from quadsmc_gym.control import (
    PIDGains,
    SMCGains,
    default_gains_path,
    default_pid_gains,
    default_smc_gains,
)
from quadsmc_gym.control.gains import FORMAT_VERSION, RATE_SCALE
from quadsmc_gym.vehicle import S500


def _equalities(g: SMCGains) -> dict[str, np.ndarray]:
    """Residuals of A5, A12, A19, A26 written in the paper's form (should be exactly 0)."""
    v = g.vehicle
    l_t = 2.0 * np.sqrt(2.0) * v.l * v.Tmax
    return {
        "A5": g.a1 - g.k2,
        "A12": g.a2 - 4.0 * v.Tmax / v.m * g.k4,
        "A19 roll": g.a3[..., 0] - l_t / v.Jx * g.k6[..., 0],
        "A19 pitch": g.a3[..., 1] - l_t / v.Jy * g.k6[..., 1],
        "A26": g.a4 - 4.0 * v.Qmax / v.Jz * g.k8,
    }


def test_free_space_is_generated_from_metadata() -> None:
    lo, hi = SMCGains.free_bounds()
    names = SMCGains.free_names()
    assert lo.shape == hi.shape == (SMCGains.free_size(),) == (len(names),)
    assert (lo < hi).all()
    # every per-axis gain appears once per axis, in declaration order
    assert names[:4] == ["a1[0]", "a1[1]", "k1[0]", "k1[1]"]
    assert sum(n.startswith("eps[") for n in names) == 6
    assert {"k_f[2]", "k_t[2]", "a4", "k7", "b3", "b4"} <= set(names)
    # the dependent gains are not searched
    assert not any(n.startswith(("k2", "k4", "k6", "k8")) for n in names)
    # the box holds the defaults
    x0 = SMCGains().to_free()
    assert ((x0 >= lo) & (x0 <= hi)).all()
    x0 = PIDGains().to_free()
    plo, phi = PIDGains.free_bounds()
    assert ((x0 >= plo) & (x0 <= phi)).all()


def test_1000_random_free_vectors_satisfy_every_condition() -> None:
    rng = np.random.default_rng(1234)
    lo, hi = SMCGains.free_bounds()
    x = rng.uniform(lo, hi, size=(1000, lo.size))
    g = SMCGains.from_free(x)  # one batched set: 1000 particles
    assert g.batch_size == 1000
    for name, r in _equalities(g).items():
        # equalities hold to rounding: relative 1e-12
        assert np.all(np.abs(r) <= 1e-12 * (1 + np.abs(g.a1).max())), name
    for f in SMCGains.gain_fields():
        assert (np.asarray(getattr(g, f.name)) > 0).all(), f.name
    for k in ("k2", "k4", "k6", "k8"):
        assert (np.asarray(getattr(g, k)) > 0).all(), k
    # and the round trip is exact enough to re-tune from
    np.testing.assert_allclose(g.to_free(), x, rtol=0, atol=1e-12)
    # single sets from single vectors
    g0 = SMCGains.from_free(x[0])
    assert g0.batch_size is None
    np.testing.assert_allclose(g0.to_free(), x[0], atol=1e-12)


def test_dependent_gain_values() -> None:
    g = SMCGains()
    v = S500
    np.testing.assert_allclose(g.k2, g.a1)
    np.testing.assert_allclose(g.k4, g.a2 * v.m / (4 * v.Tmax))
    np.testing.assert_allclose(g.k6,
                               g.a3 * np.array([v.Jx, v.Jy]) / (2 * np.sqrt(2) * v.l * v.Tmax))
    np.testing.assert_allclose(g.k8, g.a4 * v.Jz / (4 * v.Qmax))


@pytest.mark.parametrize("field_name, condition", [
    ("a1", "eq. 8: a1 > 0"), ("k1", "A5: k1' > 0"), ("c", "A5: c > 0"),
    ("a2", "eq. 8: a2 > 0"), ("k3", "A12: k3' > 0"), ("a3", "eq. 8: a3 > 0"),
    ("k5", "A19: k5 > 0"), ("a4", "eq. 8: a4 > 0"), ("k7", "A26: k7 > 0"),
    ("eps", "eq. 9: eps > 0"), ("k_f", "A35: k_f > 0"), ("k_t", "A38: k_t > 0"),
    ("b1", "A5: k1' > 0"), ("b4", "A12: k3' > 0"),
])
def test_positivity_violations_are_refused_by_name(field_name: str, condition: str) -> None:
    bad = np.array(dataclasses.asdict(SMCGains())[field_name], dtype=float)
    bad.flat[-1] = -0.1
    with pytest.raises(ValueError, match=re.escape(condition)):
        SMCGains(**{field_name: bad})
    bad.flat[-1] = 0.0
    with pytest.raises(ValueError, match=field_name):
        SMCGains(**{field_name: bad})


@pytest.mark.parametrize("dep, condition", [
    ("k2", "A5: k2 = a1"), ("k4", "A12: k4 = a2 m / (4 Tmax)"),
    ("k6", "A19: k6"), ("k8", "A26: k8 = a4 Jz / (4 Qmax)"),
])
def test_equality_violations_are_refused_by_name(dep: str, condition: str, tmp_path) -> None:
    d = SMCGains().to_dict()
    d["dependent"][dep] = (np.asarray(d["dependent"][dep]) * 1.01).tolist()
    with pytest.raises(ValueError, match=re.escape(condition)):
        SMCGains.from_dict(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=dep):
        SMCGains.load(p)


def test_save_load_round_trip_and_refusals(tmp_path) -> None:
    rng = np.random.default_rng(7)
    lo, hi = SMCGains.free_bounds()
    g = SMCGains.from_free(rng.uniform(lo, hi))
    path = g.save(tmp_path / "sub" / "g.json")
    assert not list(path.parent.glob("*.tmp"))  # written atomically, no leftovers
    d = json.loads(path.read_text())
    assert d["format_version"] == FORMAT_VERSION and d["kind"] == "smc"
    assert set(d["dependent"]) == {"k2", "k4", "k6", "k8"}
    g2 = SMCGains.load(path)
    np.testing.assert_array_equal(g2.to_free(), g.to_free())
    # a batch round-trips too
    gb = SMCGains.from_free(rng.uniform(lo, hi, size=(3, lo.size)))
    gb2 = SMCGains.load(gb.save(tmp_path / "b.json"))
    assert gb2.batch_size == 3
    np.testing.assert_array_equal(gb2.to_free(), gb.to_free())
    # refusals: version, kind, unknown gain, negative gain in the file
    for mutate, msg in [
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d.update(kind="pid"), "kind"),
        (lambda d: d["gains"].update(zz=1.0), "unknown gain"),
        (lambda d: d["gains"].update(c=[-1.0, 1.0]), "A5: c > 0"),
    ]:
        dd = json.loads(path.read_text())
        mutate(dd)
        with pytest.raises(ValueError, match=msg):
            SMCGains.from_dict(dd)
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a JSON gain file"):
        SMCGains.load(tmp_path / "junk.json")


def test_from_free_rejects_bad_vectors() -> None:
    lo, hi = SMCGains.free_bounds()
    with pytest.raises(ValueError, match="shape"):
        SMCGains.from_free(np.zeros(lo.size + 1))
    x = (lo + hi) / 2
    x[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        SMCGains.from_free(x)
    x = (lo + hi) / 2
    x[5] = hi[5] + 1.0
    with pytest.raises(ValueError, match=SMCGains.free_names()[5].replace("[", r"\[")):
        SMCGains.from_free(x)
    # a hair outside (PSO rounding) is clipped, not refused
    x = hi + 1e-9 * (hi - lo)
    g = SMCGains.from_free(x)
    assert np.all(g.to_free() <= hi + 1e-12)


def test_batches_stack_take_broadcast() -> None:
    a, b = SMCGains(), SMCGains(a1=(1.0, 2.0), k7=0.2)
    s = SMCGains.stack([a, b])
    assert s.batch_size == 2
    np.testing.assert_array_equal(s.a1, [[1.6, 1.6], [1.0, 2.0]])
    np.testing.assert_allclose(s.k8, [a.k8, b.k8])
    r = s.take(np.repeat([0, 1], 3))
    assert r.batch_size == 6 and r.a1[4, 1] == 2.0
    assert a.broadcast(5)["eps"].shape == (5, 6)
    with pytest.raises(ValueError, match="cannot drive"):
        s.broadcast(5)
    with pytest.raises(ValueError, match="batch size"):
        SMCGains(a1=np.ones((3, 2)), c=np.ones((4, 2)))
    with pytest.raises(ValueError, match="shape"):
        SMCGains(a1=np.ones(3))


def test_pid_gains_api_and_px4_scaling(tmp_path) -> None:
    g = PIDGains()
    # position/velocity gains are PX4's (physical units); rate gains scaled by RATE_SCALE
    assert g.xy_p == 0.95 and g.z_vel_p == 4.0 and g.z_vel_i == 2.0
    np.testing.assert_allclose(g.rate_p, np.array([0.15, 0.15, 0.2]) * RATE_SCALE)
    np.testing.assert_allclose(g.rate_i, np.array([0.2, 0.2, 0.1]) * RATE_SCALE)
    # the S500 has more authority per inertia than the X500 on roll/pitch, so gains shrink
    assert (RATE_SCALE < 1).all()
    lo, hi = PIDGains.free_bounds()
    rng = np.random.default_rng(3)
    x = rng.uniform(lo, hi, size=(200, lo.size))
    gb = PIDGains.from_free(x)
    np.testing.assert_allclose(gb.to_free(), x, atol=1e-12)
    assert (np.asarray(gb.xy_p) > 0).all() and (np.asarray(gb.rate_d) >= 0).all()
    with pytest.raises(ValueError, match="PID: rate_p > 0"):
        PIDGains(rate_p=(0.1, -0.1, 0.1))
    with pytest.raises(ValueError, match="PID: z_vel_i >= 0"):
        PIDGains(z_vel_i=-1.0)
    g2 = PIDGains.load(g.save(tmp_path / "pid.json"))
    np.testing.assert_array_equal(g2.to_free(), g.to_free())
    with pytest.raises(ValueError, match="kind"):
        SMCGains.load(tmp_path / "pid.json")


def test_shipped_default_files_load_and_pass_every_condition() -> None:
    for kind, loader, cls in (("smc", default_smc_gains, SMCGains),
                              ("pid", default_pid_gains, PIDGains)):
        g = loader()
        assert isinstance(g, cls) and g.batch_size is None
        g.check()
        # the file is the one the package ships (the tuning issue replaces it)
        assert cls.load(default_gains_path(kind)).to_free().shape == (cls.free_size(),)


def test_gain_sets_registry_default_is_the_hybrid_set() -> None:
    from quadsmc_gym.control import (
        DEFAULT_GAIN_SET,
        GAIN_SETS,
        PIDController,
        SMCController,
        gains_path,
        load_gains,
    )
    from quadsmc_gym.paper.runner import PaperSettings

    assert DEFAULT_GAIN_SET == "pso_hybrid" == PaperSettings().gains  # one default, everywhere
    for kind, loader in (("smc", default_smc_gains), ("pid", default_pid_gains)):
        # the default is the shipped two-stage file, not the untuned baseline
        assert default_gains_path(kind) == gains_path(kind, "pso_hybrid")
        np.testing.assert_array_equal(loader().to_free(),
                                      load_gains(kind, "pso_hybrid").to_free())
        assert not np.array_equal(loader().to_free(), load_gains(kind, "baseline").to_free())
        for name in GAIN_SETS:
            load_gains(kind, name).check()
    np.testing.assert_array_equal(SMCController().gains.to_free(), default_smc_gains().to_free())
    np.testing.assert_array_equal(PIDController().gains.to_free(), default_pid_gains().to_free())
    # the paper's protocol: both SMC stages fly the paper's observer gains, k_f = k_t = 5 /s
    for name in ("pso_paper", "pso_hybrid"):
        g = load_gains("smc", name)
        assert g.k_f.tolist() == [5.0, 5.0, 5.0] == g.k_t.tolist(), name
    with pytest.raises(ValueError, match="allowed: paper, pso_hybrid, pso_paper, pso, baseline"):
        gains_path("smc", "tuned")
    # the paper's protocol is the two-stage SMC against PX4's default PID, from their files
    assert gains_path("smc", "paper") == gains_path("smc", "pso_hybrid")
    assert gains_path("pid", "paper") == gains_path("pid", "baseline")
    np.testing.assert_array_equal(load_gains("pid", "paper").to_free(),
                                  PIDGains().to_free())  # PX4's defaults, as PIDGains() holds
    with pytest.raises(ValueError, match="kind"):
        gains_path("lqr")


# ---------------------------------------------------------------------- GainSpace
def test_gain_space_holds_fixed_gains_and_inverts() -> None:
    # The paper's protocol: observer gains fixed at 5 /s (after A35, A38), the rest searched.
    space = SMCGains.space({"k_f": 5.0, "k_t": 5.0})
    assert space.size == SMCGains.free_size() - 6
    assert "k_f[0]" not in space.names and "a1[0]" in space.names
    lo, hi = space.bounds()
    x = np.random.default_rng(0).uniform(lo, hi, (7, space.size))
    g = space.gains(x)
    assert g.batch_size == 7
    assert np.array_equal(g.k_f, np.full((7, 3), 5.0)) and np.array_equal(g.k_t, g.k_f)
    np.testing.assert_allclose(space.free(g), x, rtol=1e-12, atol=1e-12)
    # a set's own observer gains are dropped by free(), replaced by the space's
    other = SMCGains().replace(k_f=np.array([1.0, 2.0, 3.0]))
    assert np.array_equal(space.gains(space.free(other)).k_f, np.full(3, 5.0))


def test_gain_space_without_fixed_gains_is_the_whole_box() -> None:
    space = PIDGains.space()
    assert space.names == PIDGains.free_names()
    x = PIDGains().to_free()
    assert np.array_equal(space.gains(x).to_free(), PIDGains.from_free(x).to_free())


@pytest.mark.parametrize("fixed,match", [({"kf": 5.0}, r"fixed gain\(s\) \['kf'\]"),
                                         ({"k_f": 100.0}, r"outside its bounds \[0.2, 50.0\]"),
                                         ({"k_f": [1.0, 2.0]}, "need a number or shape"),
                                         ({"k_f": float("nan")}, "outside its bounds")])
def test_gain_space_refuses_bad_fixed_values(fixed: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SMCGains.space(fixed)


def test_gain_space_refuses_a_vector_of_the_wrong_size() -> None:
    space = SMCGains.space({"k_t": 5.0})
    with pytest.raises(ValueError, match=rf"shape \({space.size},\)"):
        space.gains(np.zeros(SMCGains.free_size()))


def test_gain_space_searches_one_axis_around_a_base_set() -> None:
    # the fine-tuning's block: the roll/pitch law and its two boundary layers, the rest held
    base = default_smc_gains()
    space = SMCGains.space(base=base, search=["a3", "k5", "eps[3]", "eps[4]"])
    assert space.names == ["a3[0]", "a3[1]", "k5[0]", "k5[1]", "eps[3]", "eps[4]"]
    x = space.free(base) + 0.1
    g = space.gains(x)
    assert np.array_equal(g.a1, base.a1) and np.array_equal(g.k_f, base.k_f)  # held exactly
    np.testing.assert_allclose(g.a3, base.a3 * 10 ** 0.1, rtol=1e-12)
    np.testing.assert_allclose(g.eps[:3], base.eps[:3], rtol=1e-12)
    np.testing.assert_allclose(g.eps[3:5], base.eps[3:5] * 10 ** 0.1, rtol=1e-12)
    with pytest.raises(ValueError, match=r"searched coordinate\(s\) \['eps\[9\]'\]"):
        SMCGains.space(base=base, search=["eps[9]"])
    with pytest.raises(ValueError, match="searches nothing"):
        SMCGains.space({"k_f": 5.0}, base=base, search=["k_f"])


# ------------------------------------------------------------------ narrowed boxes (limits)
def test_px4_limits_keep_every_searched_pid_gain_inside_the_ranges_px4_accepts():
    from quadsmc_gym.control.gains import PX4_PARAM_RANGES

    space = PIDGains.space(limits=PX4_PARAM_RANGES)
    lo, hi = space.bounds()
    corners = np.stack([lo, hi, np.random.default_rng(0).uniform(lo, hi, lo.shape)])
    sets = space.gains(corners)
    for name, (low, high) in PX4_PARAM_RANGES.items():
        v = np.asarray(getattr(sets, name))
        assert (v >= np.asarray(low) * (1 - 1e-12)).all() and \
            (v <= np.asarray(high) * (1 + 1e-12)).all(), name
        # and the box reaches both ends (it is PX4's range, not a smaller one)
        np.testing.assert_allclose(v[0], np.broadcast_to(low, v[0].shape), rtol=1e-12)
        np.testing.assert_allclose(v[1], np.broadcast_to(high, v[1].shape), rtol=1e-12)
    # PX4's MC_YAW_P [0, 5] is narrower than its roll and pitch [0, 12]
    assert sets.att_p[1][2] == pytest.approx(5.0) and sets.att_p[1][0] == pytest.approx(12.0)
    # the unlimited rate gains keep the class's box
    full_lo, full_hi = PIDGains.space().bounds()
    rate = [i for i, n in enumerate(space.names) if n.startswith("rate_")]
    np.testing.assert_array_equal(lo[rate], full_lo[rate])
    np.testing.assert_array_equal(hi[rate], full_hi[rate])
    assert space.spec()["limits"]["z_p"] == [0.1, 1.5]
    assert "limits" not in PIDGains.space().spec()  # earlier results' specs are unchanged


@pytest.mark.parametrize("limits, match", [
    ({"bogus": (0.1, 1.0)}, "bogus"),
    ({"z_p": (0.01, 1.0)}, "z_p"),          # below the field's own bound 0.05
    ({"z_p": (1.0, 1.0)}, "low < high"),
    ({"z_p": (float("nan"), 1.0)}, "z_p"),
    ({"z_p": "abc"}, "z_p"),
    ({"att_p": (0.2, (12.0, 5.0))}, "att_p"),  # wrong shape
])
def test_bad_gain_limits_are_refused_naming_the_field(limits, match):
    with pytest.raises(ValueError, match=match):
        PIDGains.space(limits=limits)


def test_the_step_objective_takes_named_limits_for_the_pid_only():
    from quadsmc_gym.tune.objective import StepObjective

    obj = StepObjective(controller="pid", tests=("z",), hold_s=0.5, gain_limits="px4")
    assert obj.space.spec()["limits"]["xy_vel_p"] == [1.2, 5.0]
    with pytest.raises(ValueError, match="px4"):
        StepObjective(controller="smc", tests=("z",), hold_s=0.5, gain_limits="px4")
