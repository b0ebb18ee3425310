"""The shipped gain sets: ``quadsmc_gym/data/gains/<kind>_<name>.json``, their registry and the
package defaults (the one place that says which set a bare ``SMCController()`` flies)."""

from __future__ import annotations

from importlib import resources

from quadsmc_gym.control.gains import PIDGains, SMCGains

__all__ = ["DEFAULT_GAIN_SET", "GAIN_SETS", "GAIN_SET_MEMBERS", "default_gains_path",
           "default_pid_gains", "default_smc_gains", "gain_set_file", "gains_path", "load_gains"]


GAIN_SETS: dict[str, str] = {
    "paper": "the paper's protocol: the SMC after both stages (pso_hybrid: the PSO on the model, "
             "then fine-tuning on the vehicle, gated on the paper's trajectories) against the "
             "PID as PX4 ships it (baseline: 'a commercial PID controller'; docs/lab/"
             "paper-pid.md says why not a model-only PSO PID), never tuned on the vehicle",
    "pso_hybrid": "the paper's two-stage tuning: stage 1 (pso_paper) fine-tuned axis by axis in "
                  "the lab world's MuJoCo scene over the five scenarios, an axis's change kept "
                  "only where the paper's trajectories on two noise seeds do not get worse: the "
                  "package default",
    "pso_paper": "stage 1 of the two-stage tuning: PSO on the analytic model, nominal step "
                 "tests, the paper's K1 drag, the SMC's observer gains fixed at k_f = k_t = 5 /s "
                 "(50 x 100, seed 0); beyond the paper's score (ITAE, overshoot, undershoot, "
                 "settling time) it prices PWM chatter above 60 us",
    "pso": "PSO on the analytic plant over the nominal and wind_weight step tests with drag on "
           "airspeed, observer gains searched (50 x 100, seed 0): a robust single-stage variant",
    "baseline": "before tuning: hand-tuned SMC gains; PID at PX4's multicopter defaults",
}
"""The shipped gain sets, ``quadsmc_gym/data/gains/<kind>_<name>.json`` (each with a ``.md``
saying how it was made and how it transfers to MuJoCo, except the baseline). Every tuned set
prices PWM chatter above 60 us (:data:`quadsmc_gym.tune.objective.CHATTER_LIMIT_US`) except
``pso``, tuned before the chatter term existed."""
GAIN_SET_MEMBERS: dict[str, dict[str, str]] = {"paper": {"smc": "pso_hybrid", "pid": "baseline"}}
"""Gain sets made of other sets' files, per controller kind: ``paper`` pairs the two-stage SMC
with PX4's default PID (one file per fact: the values live in the member's file)."""
DEFAULT_GAIN_SET = "pso_hybrid"
"""The one default gain set: of ``SMCController()`` / ``PIDController()``, of the CLI and of
``quadsmc paper``'s report."""


def gains_path(kind: str, name: str = DEFAULT_GAIN_SET) -> str:
    """Path of the shipped gain file ``quadsmc_gym/data/gains/<kind>_<name>.json``.

    kind: ``"smc"`` or ``"pid"``; name: one of :data:`GAIN_SETS`.
    """
    if kind not in ("smc", "pid"):
        raise ValueError(f"kind = {kind!r}; allowed: 'smc', 'pid'")
    if name not in GAIN_SETS:
        raise ValueError(f"gain set {name!r}; allowed: {', '.join(GAIN_SETS)}")
    return str(resources.files("quadsmc_gym") / "data" / "gains"
               / f"{kind}_{gain_set_file(kind, name)}.json")


def gain_set_file(kind: str, name: str) -> str:
    """The shipped set whose file ``kind``'s gains of set ``name`` are (``name`` itself unless it
    is one of :data:`GAIN_SET_MEMBERS`)."""
    return GAIN_SET_MEMBERS.get(name, {}).get(kind, name)


def default_gains_path(kind: str) -> str:
    """Path of the package's default gain file (:data:`DEFAULT_GAIN_SET`) for ``kind``."""
    return gains_path(kind, DEFAULT_GAIN_SET)


def load_gains(kind: str, name: str = DEFAULT_GAIN_SET) -> SMCGains | PIDGains:
    """A shipped gain set (:func:`gains_path`), checked against every stability condition."""
    cls = SMCGains if kind == "smc" else PIDGains
    return cls.load(gains_path(kind, name))


def default_smc_gains() -> SMCGains:
    """The package's default SMC gains: the shipped hybrid-tuned set (:data:`DEFAULT_GAIN_SET`)."""
    return SMCGains.load(gains_path("smc"))


def default_pid_gains() -> PIDGains:
    """The package's default PID gains: the shipped hybrid-tuned set (:data:`DEFAULT_GAIN_SET`)."""
    return PIDGains.load(gains_path("pid"))
