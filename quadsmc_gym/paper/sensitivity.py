"""Sensitivity studies: how the PID/SMC ratios move with the observer gain, the fan, the payload,
the jet's place and the hover length, each point with a 95 % confidence interval.

Every point is a hover (the report's hover task, its manoeuvre window) flown by both
controllers over the same seeds. Per seed the ratio PID / SMC of the eq.-16 position total
(``pos_total_cm``) and of the attitude total (``att_total_deg``) is taken, paired by seed; the
point's number is the geometric mean of the per-seed ratios with a Student-t interval on the
per-seed log ratios (:func:`ratio_interval`). A seed where either controller crashed, or where a
total is not a finite positive number (a failed flight), is left out of the ratio and counted.
Beside the ratios: each controller's mean and t-interval of ``pos_total_cm``,
``att_total_deg``, ``pwm_chatter_us`` and ``pwm_peak_us`` (the chatter's RMS and the paper's
peak measure) over its flights that neither crashed nor failed.

The grids live in one place, :data:`SWEEPS`. A point whose flights are the report's own
(the sweep's value is the report's: the paper's observer gain 5 /s, the scenario's own fan
speed, payload mass, jet placement, the report's hover length) flies the report's flights
(same names, same cache key: :func:`quadsmc_gym.paper.runner.fly_all` loads them); every other
flight is labelled ``sens-<tag><value>`` so that its name cannot be one of the report's.
Every sweep flies the report's main protocol (:attr:`PaperSettings.main_sets`: the first of
:attr:`PaperSettings.protocols`, the SMC and the PID each its own set, as that protocol's
tables do); only the observer sweep changes the SMC's gains (gain files ``<out>/gains/``), and
its value 0 flies the SMC without its observer. The metrics are scored on the settings'
:attr:`PaperSettings.score_basis`.

**Crashes are counted beside every ratio** (the summaries and lead paragraphs name each
controller's crashes at every point they quote, and a point where every seed crashed is
named, not dropped); where the two controllers crashed in different numbers of seeds the one
that crashed less is ahead at that point (:func:`quadsmc_gym.paper.stats.crash_side`).

Quick settings fly one point per sweep, the report's (:attr:`Sweep.quick_value`), with the
settings' seeds; the full study flies every value with ``settings.sensitivity_seeds`` seeds.
Outputs (all written atomically): ``tables/sensitivity.json``, ``tables/sensitivity.csv``,
``tables/sensitivity.md`` and ``figures/sensitivity.png``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import atomic_write, json_safe
from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.metrics import time_mask
from quadsmc_gym.paper.runner import (
    CONTROLLER_NAMES,
    OBSERVER_GAIN,
    OBSERVER_LABEL,
    Flight,
    PaperSettings,
    fly_all,
    observer_gains_file,
)
from quadsmc_gym.paper.stats import (
    LEVEL,
    crash_side,
    crash_text,
    interval_text,
    ratio_interval,
    t_interval,
)
from quadsmc_gym.paper.tables import metric_rows, write_rows_csv
from quadsmc_gym.trajectories import hover
from quadsmc_gym.validation import finite_float
from quadsmc_gym.world.fan import FanJet
from quadsmc_gym.world.lab import world_air
from quadsmc_gym.world.payload import payload_from_name
from quadsmc_gym.world.scenarios import FanWind, Scenario, custom_scenario, get_scenario

__all__ = ["METRICS", "SWEEPS", "Point", "SensitivityResult", "Sweep",
           "get_sweep", "jet_offset_scenario", "make_point", "run_sensitivity",
           "sensitivity_figure", "sensitivity_markdown", "sensitivity_summary", "study_seeds",
           "sweep_points",
           "world_fan"]

METRICS = ("pos_total_cm", "att_total_deg", "pwm_chatter_us", "pwm_peak_us")
"""The per-controller metrics summarised at each point (:meth:`FlightLog.metrics`)."""
RATIOS = {"pos": "pos_total_cm", "att": "att_total_deg"}
"""Ratio key -> the eq.-16 total it divides (PID over SMC)."""


_OWN_FAN_SPEED = FanJet().speed_at_target                      # 9 m/s at the aim point
_OWN_PAYLOAD_G = round(1000.0 * payload_from_name("cm").mass, 6)  # 131.7 g (both payloads)
_OWN_HOLD_S = float(inspect.signature(hover).parameters["hold_s"].default)  # 30 s
_QUICK_HOLD_S = float(PaperSettings(quick=True).trajectory_kwargs("hover")["hold_s"])  # 8 s


@dataclass(frozen=True)
class Sweep:
    """One sensitivity study: a parameter, its grid and the report's value of it.

    Attributes:
        name: key (``observer_gain``, ``fan_speed``, ...).
        title: what varies, for headings and figure panels.
        unit: the values' unit.
        values: the full study's grid, in ``unit``.
        operating: the report's value (full settings): there the flights are the report's own.
        quick_value: the one point of quick settings (the report's value under them).
        scenario: the registered scenario the sweep varies.
        tag: label prefix of its own flights (``sens-<tag><value>``).
        description: one line: what is flown.
        log_x: draw the values on a log axis (a grid of ratios).
        minimum, minimum_open: the lowest value it can fly (None: any finite value) and
            whether that value itself is excluded.
    """

    name: str
    title: str
    unit: str
    values: tuple[float, ...]
    operating: float
    quick_value: float
    scenario: str
    tag: str
    description: str
    log_x: bool = False
    minimum: float | None = 0.0
    minimum_open: bool = False

    def own_value(self, quick: bool) -> float:
        """The value at which this sweep flies the report's flights."""
        return self.quick_value if quick else self.operating

    def grid(self, quick: bool) -> tuple[float, ...]:
        """The values flown: the one report point (quick) or :attr:`values`."""
        return (self.quick_value,) if quick else self.values


SWEEPS: tuple[Sweep, ...] = (
    Sweep("observer_gain", "observer gain k_f = k_t", "1/s", (0.0, 1.0, 2.0, 5.0, 10.0, 20.0),
          OBSERVER_GAIN, OBSERVER_GAIN, "wind", "k",
          "hover in the wind; the SMC's observer gains k_f = k_t = the value (0: the SMC "
          "without its observer), its other gains its set's, the PID unchanged", log_x=True),
    Sweep("fan_speed", "fan speed", "m/s", (0.0, 3.0, 6.0, 9.0, 13.0), _OWN_FAN_SPEED,
          _OWN_FAN_SPEED, "wind", "fan",
          "hover in the wind with the fan's jet speed at its aim point set to the value "
          "(0: no fan, the nominal flight)"),
    Sweep("payload_cm", "centred payload mass", "g",
          (0.0, 100.0, _OWN_PAYLOAD_G, 200.0, 300.0, 400.0), _OWN_PAYLOAD_G, _OWN_PAYLOAD_G,
          "weight_cm", "cm",
          "hover with the ball on its string under the CM, of this mass (0: no ball, the "
          "nominal flight)"),
    Sweep("payload_offset", "offset payload mass", "g",
          (0.0, 100.0, _OWN_PAYLOAD_G, 200.0, 300.0, 400.0), _OWN_PAYLOAD_G, _OWN_PAYLOAD_G,
          "weight_offset", "off",
          "hover with the ball on its string under the right-rear leg, of this mass (0: no "
          "ball, the nominal flight)"),
    Sweep("jet_offset", "jet lateral offset", "cm", (-20.0, -10.0, 0.0, 10.0, 20.0), 0.0, 0.0,
          "wind", "jet",
          "hover in the wind with the fan moved sideways, perpendicular to its jet in the "
          "horizontal plane, its aim kept, by the value from where the world puts it "
          "(+: to the jet's left looking downstream, the side LabAir.jet_miss moves it, away "
          "from the vehicle in the lab world)", minimum=None),
    Sweep("hover_length", "hover length", "s", (10.0, 20.0, _OWN_HOLD_S, 40.0, 80.0),
          _OWN_HOLD_S, _QUICK_HOLD_S, "wind", "hold",
          "hover in the wind held for the value (the trajectory's hold_s; the RMS window is "
          "the hold)", log_x=True, minimum_open=True),
)
"""The sensitivity studies and their grids (the one place for them). The full grids hold the
report's own value (131.7 g, 30 s) so that the report's point is part of every curve."""


def get_sweep(name: str) -> Sweep:
    """The sweep called ``name``; ValueError naming the known ones."""
    for sw in SWEEPS:
        if sw.name == name:
            return sw
    raise ValueError(f"unknown sweep {name!r}; known: {', '.join(s.name for s in SWEEPS)}")


# ====================================================================== the flights
def study_seeds(settings: PaperSettings, quick: bool | None = None) -> list[int]:
    """The seeds of every point: the settings' seeds (quick), else ``sensitivity_seeds`` seeds
    from ``base_seed``."""
    quick = settings.quick if quick is None else quick
    if quick:
        return settings.seed_list()
    return [settings.base_seed + k for k in range(settings.sensitivity_seeds)]


def world_fan(world: Any) -> FanJet:
    """The paper's fan (the default :class:`FanJet`) where ``world`` (a name or a World) puts
    it: the lab world moves it sideways by ``LabAir.jet_miss``, the ideal world not at all."""
    fan = world_air(world, FanJet())
    if not isinstance(fan, FanJet):  # world_air keeps a lone fan a FanJet
        raise TypeError(f"world_air made {type(fan).__name__} of a FanJet")
    return fan


def _jet_left(fan: FanJet) -> np.ndarray:
    """Unit vector (3,), NED, horizontal and perpendicular to the jet: its left looking
    downstream (``axis x down``, the direction of ``LabAir.jet_miss``)."""
    left = np.cross(fan.axis, (0.0, 0.0, 1.0))
    return left / np.linalg.norm(left)


def jet_offset_scenario(offset_m: float, world: Any = "lab") -> Scenario:
    """The ``wind`` scenario with the fan moved ``offset_m`` (m) sideways from where ``world``
    puts it: nozzle and aim point both shifted along the jet's horizontal left
    (:func:`_jet_left`), so the jet's direction is kept and its axis passes ``offset_m``
    further to the left. The world leaves a fan placed so where it is (tested)."""
    d = float(offset_m)
    if not math.isfinite(d):
        raise ValueError(f"jet offset = {offset_m!r} m; allowed: a finite number")
    fan = world_fan(world)
    shift = d * _jet_left(fan)
    try:
        moved = dataclasses.replace(fan, position=tuple(np.add(fan.position, shift).tolist()),
                                    target=tuple(np.add(fan.target, shift).tolist()))
    except ValueError as exc:
        raise ValueError(f"jet offset = {100 * d:g} cm: {exc}") from None
    placed = world_air(world, moved)
    if not isinstance(placed, FanJet) or placed.position != moved.position:
        raise ValueError(f"jet offset = {100 * d:g} cm puts the fan back at its default "
                         "place, which the world moves; pick another offset")
    base = get_scenario("wind")
    return dataclasses.replace(base, name=f"wind+jet{100 * d:+g}cm", wind=FanWind(moved),
                               description=f"{base.description} (jet moved {100 * d:+g} cm "
                                           "sideways)")


def _check_value(sw: Sweep, value: float) -> float:
    """``value`` as a float if the sweep can fly it (finite, above :attr:`Sweep.minimum`);
    ValueError naming it otherwise."""
    return finite_float(f"{sw.name} ({sw.unit})", value, sw.minimum,
                        low_open=sw.minimum_open)


def _scenario(sw: Sweep, v: float, settings: PaperSettings, own: bool) -> str | Scenario:
    """The scenario of sweep ``sw`` at value ``v`` (registered names where it is one)."""
    if own or sw.name in ("observer_gain", "hover_length"):
        return sw.scenario
    if sw.name == "fan_speed":
        return "nominal" if v == 0.0 else custom_scenario(sw.scenario, fan_speed=v)
    if sw.name in ("payload_cm", "payload_offset"):
        return "nominal" if v == 0.0 else custom_scenario(sw.scenario, payload_mass=v / 1000.0)
    return jet_offset_scenario(v / 100.0, settings.world)


@dataclass(frozen=True)
class Point:
    """The flights of one point of one sweep.

    Attributes:
        sweep: the sweep's name; value: the swept value in its unit.
        seeds: the seeds, (n,); flights: controller -> its flights, one per seed, in seed order.
        own: True where this is the report's value (the report's flights).
    """

    sweep: str
    value: float
    seeds: tuple[int, ...]
    flights: dict[str, tuple[Flight, ...]] = field(default_factory=dict)
    own: bool = False

    def all_flights(self) -> list[Flight]:
        """Every flight of the point, controller by controller (CONTROLLER_NAMES order)."""
        return [f for c in CONTROLLER_NAMES for f in self.flights[c]]


def make_point(sweep: str, value: float, settings: PaperSettings, out: str | Path,
               seeds: Sequence[int], quick: bool | None = None) -> Point:
    """The flights of ``sweep`` at ``value`` (in the sweep's unit) over ``seeds``; the
    observer sweep writes its gain file under ``out``. Bad values raise ValueError naming them.
    """
    sw = get_sweep(sweep)
    quick = settings.quick if quick is None else quick
    v = _check_value(sw, value)
    own = math.isclose(v, sw.own_value(quick), rel_tol=1e-9, abs_tol=1e-12)
    tag = f"sens-{sw.tag}{v:g}"
    scen = _scenario(sw, v, settings, own)
    traj = {"hold_s": v} if sw.name == "hover_length" and not own else {}
    # a registered scenario with the settings' trajectory is a report flight: its name
    label = "" if isinstance(scen, str) and not traj else tag
    sets = settings.main_sets
    spec: dict[str, tuple[str, str | None, bool]] = {c: (label, None, True)
                                                     for c in CONTROLLER_NAMES}
    if sw.name == "observer_gain":  # the PID flies the report's flight; the SMC a gain file
        spec["pid"] = ("", None, True)
        spec["smc"] = ((tag, None, False) if v == 0.0 else  # no observer: its set's gains
                       (OBSERVER_LABEL if own else tag,
                        str(observer_gains_file(settings, out, v)), True))
    flights = {c: tuple(Flight("hover", scen, c, int(s), gains_file=gf, label=lab,
                               trajectory_kwargs=dict(traj),
                               gain_set=None if gf is not None else sets[c], observer=obs)
                        for s in seeds)
               for c, (lab, gf, obs) in spec.items()}
    return Point(sw.name, v, tuple(int(s) for s in seeds), flights, own)


def sweep_points(settings: PaperSettings, out: str | Path, quick: bool | None = None,
                 sweeps: Sequence[str] | None = None) -> list[Point]:
    """Every point of the chosen ``sweeps`` (default all of :data:`SWEEPS`), in grid order."""
    quick = settings.quick if quick is None else quick
    names = [s.name for s in SWEEPS] if sweeps is None else [get_sweep(n).name for n in sweeps]
    seeds = study_seeds(settings, quick)
    return [make_point(n, v, settings, out, seeds, quick)
            for n in names for v in get_sweep(n).grid(quick)]


def unique_flights(points: Iterable[Point]) -> list[Flight]:
    """The points' flights, each name once (points share flights, e.g. the PID in the wind);
    ValueError if two different flights share a name."""
    by_name: dict[str, Flight] = {}
    for p in points:
        for f in p.all_flights():
            prev = by_name.setdefault(f.name, f)
            if prev != f:
                raise ValueError(f"two different flights are named {f.name!r}")
    return list(by_name.values())


# ====================================================================== evaluation
def _flight_record(log: FlightLog, basis: str = "truth") -> dict[str, Any]:
    """One flight's metrics on ``basis`` (its manoeuvre window; NaN where it ended before the
    window), crash and failure flags."""
    w = log.meta.get("window")
    if w and not time_mask(log.t, *w).any():  # it ended (crashed) before its window
        row: Mapping[str, Any] = {m: math.nan for m in METRICS}
    else:
        row = metric_rows([log], basis)[0]
    rec: dict[str, Any] = {"flight": log.meta.get("flight"), "crashed": bool(log.crashed)}
    rec.update({m: float(row[m]) for m in METRICS})
    totals = [rec[m] for m in RATIOS.values()]
    rec["failed"] = (not rec["crashed"]) and not all(math.isfinite(x) and x > 0 for x in totals)
    return rec


def _usable(rec: Mapping[str, Any]) -> bool:
    return not rec["crashed"] and not rec["failed"]


def evaluate_point(point: Point, logs: Mapping[str, FlightLog], out: str | Path,
                   basis: str = "truth") -> dict[str, Any]:
    """The point's numbers (plain data) on ``basis``: per seed both flights' metrics and the
    ratios, the ratios' geometric means with 95 % intervals, each controller's metric
    intervals, the crashed / failed counts and the seeds left out of the ratios."""
    sw = get_sweep(point.sweep)
    recs = {c: [_flight_record(logs[f.name], basis) for f in point.flights[c]]
            for c in CONTROLLER_NAMES}
    per_seed, kept = [], {k: [] for k in RATIOS}
    for i, seed in enumerate(point.seeds):
        pid, smc = recs["pid"][i], recs["smc"][i]
        ok = _usable(pid) and _usable(smc)
        ratios = {k: (pid[m] / smc[m] if ok else None) for k, m in RATIOS.items()}
        for k, r in ratios.items():
            if r is not None:
                kept[k].append(r)
        per_seed.append({"seed": seed, "pid": pid, "smc": smc, "included": ok,
                         **{f"ratio_{k}": r for k, r in ratios.items()}})
    smc0 = point.flights["smc"][0]
    gains = smc0.gains_file  # the log's gain source is a set name or an absolute path
    return {
        "sweep": sw.name, "value": point.value, "unit": sw.unit, "report_point": point.own,
        "scenario": smc0.scenario_name, "seeds": list(point.seeds),
        "smc_gains": (logs[smc0.name].meta.get("gain_source") if gains is None
                      else Path(gains).resolve().relative_to(Path(out).resolve()).as_posix()),
        "flights": {c: [f.name for f in point.flights[c]] for c in CONTROLLER_NAMES},
        "ratio": {k: ratio_interval(v) if v else None for k, v in kept.items()},
        "controllers": {c: {m: t_interval([r[m] for r in recs[c] if _usable(r)
                                           and math.isfinite(r[m])]) for m in METRICS}
                        for c in CONTROLLER_NAMES},
        "crashed": {c: sum(r["crashed"] for r in recs[c]) for c in CONTROLLER_NAMES},
        "failed": {c: sum(r["failed"] for r in recs[c]) for c in CONTROLLER_NAMES},
        "excluded_seeds": [s["seed"] for s in per_seed if not s["included"]],
        "per_seed": per_seed,
    }


@dataclass
class SensitivityResult:
    """What :func:`run_sensitivity` found and wrote.

    Attributes:
        settings: the run's settings; out: its output folder; quick: one point per sweep.
        seeds: the seeds of every point.
        points: per point the plain data of :func:`evaluate_point`, in :data:`SWEEPS` order.
        flights: what fly_all did (:meth:`FlightLogs.summary`); wall_s: seconds it all took.
        paths: ``json``, ``csv``, ``md``, ``figure`` -> the files written.
    """

    settings: PaperSettings
    out: Path
    quick: bool
    seeds: list[int]
    points: list[dict[str, Any]]
    flights: str = ""
    wall_s: float = 0.0
    paths: dict[str, Path] = field(default_factory=dict)

    def sweeps(self) -> list[Sweep]:
        """The sweeps that have points, in :data:`SWEEPS` order."""
        names = {p["sweep"] for p in self.points}
        return [s for s in SWEEPS if s.name in names]

    def points_of(self, sweep: str) -> list[dict[str, Any]]:
        """The points of one sweep, in grid order."""
        return [p for p in self.points if p["sweep"] == sweep]

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``sensitivity.json`` (NaN as null; no timings: the same flights give
        the same file)."""
        s = self.settings
        about = {"world": s.world_name, "backend": s.backend, "gains": s.main_sets,
                 "score_basis": s.score_basis,
                 "quick": self.quick, "seeds": self.seeds, "level": LEVEL,
                 "ratio": "PID / SMC per seed (paired), geometric mean, Student-t interval on "
                          "the log ratios; crashed or failed seeds left out of it and counted "
                          "beside it (crashed, failed)",
                 "controllers": "mean and Student-t interval over the flights that neither "
                                "crashed nor failed",
                 "sweeps": [{"name": sw.name, "title": sw.title, "unit": sw.unit,
                             "values": list(sw.grid(self.quick)),
                             "report_value": sw.own_value(self.quick),
                             "description": sw.description} for sw in self.sweeps()]}
        return json_safe({"about": about, "points": self.points})


# ====================================================================== outputs
def _tidy_rows(result: SensitivityResult) -> list[dict[str, Any]]:
    """One row per (point, quantity): the ratios and each controller's metrics."""
    rows = []
    for p in result.points:
        base = {"sweep": p["sweep"], "value": p["value"], "unit": p["unit"],
                "report_point": p["report_point"], "seeds": len(p["seeds"])}
        for k, metric in RATIOS.items():
            r = p["ratio"][k] or {}
            rows.append({**base, "quantity": f"ratio_{metric}", "controller": "pid/smc",
                         "statistic": "geomean", "estimate": r.get("geomean"),
                         "ci_low": r.get("ci_low"), "ci_high": r.get("ci_high"),
                         "n": r.get("n", 0), "crashed": sum(p["crashed"].values()),
                         "failed": sum(p["failed"].values())})
        for c in CONTROLLER_NAMES:
            for metric in METRICS:
                t = p["controllers"][c][metric]
                rows.append({**base, "quantity": metric, "controller": c, "statistic": "mean",
                             "estimate": t["mean"], "ci_low": t["ci_low"],
                             "ci_high": t["ci_high"], "n": t["n"], "crashed": p["crashed"][c],
                             "failed": p["failed"][c]})
    return json_safe(rows)


def _with_unit(v: float, unit: str) -> str:
    """``5 /s``, ``9 m/s``, ``131.7 g``: a value with its unit."""
    return f"{v:g} {'/s' if unit == '1/s' else unit}"


def _at(values: Sequence[float], unit: str) -> str:
    return _with_unit(values[-1], unit) if len(values) == 1 else \
        ", ".join(f"{v:g}" for v in values[:-1]) + " and " + _with_unit(values[-1], unit)


def _side(p: Mapping[str, Any], key: str) -> str:
    """A point's side of 1 with its crashes counted (:func:`~quadsmc_gym.paper.stats.
    crash_side`: the controller that crashed in fewer seeds is ahead)."""
    return crash_side(p["ratio"][key], p["crashed"]["pid"], p["crashed"]["smc"])


def _troubled(p: Mapping[str, Any]) -> bool:
    """Whether any flight of the point crashed or failed."""
    return any(p["crashed"].values()) or any(p["failed"].values())


def _point_text(p: Mapping[str, Any], key: str) -> str:
    """A point's ratio with its crash counts (and failures, if any): ``0.60x [0.41, 0.88]
    (crashed PID 0, SMC 6 of 10; ratio over the 4 seeds both flew)``, ``no ratio (crashed PID
    0, SMC 10 of 10)``."""
    r = p["ratio"][key]
    text = crash_text(p["crashed"]["pid"], p["crashed"]["smc"], len(p["seeds"]),
                      (r or {}).get("n", 0))
    if any(p["failed"].values()):
        text += f"; failed PID {p['failed']['pid']}, SMC {p['failed']['smc']}"
    return f"{interval_text(r) if r else 'no ratio'} ({text})"


_SIDE_WORDS = {"above": "the SMC is ahead (interval above 1, or the PID crashed more)",
               "below": "the PID is ahead (interval below 1, or the SMC crashed more)",
               "across": "the interval spans 1 (no difference shown)",
               "open": "no interval (fewer than two usable seeds)"}


def _ratio_sentence(points: Sequence[Mapping[str, Any]], key: str, what: str, unit: str
                    ) -> str:
    """One sentence on a ratio across a sweep's points, from the numbers: every ratio it
    quotes carries its point's crash counts, and every point is placed (a point without a
    ratio too)."""
    have = [p for p in points if p["ratio"][key]]
    if len(points) == 1:
        p = points[0]
        return (f"The {what} ratio is {_point_text(p, key)} at "
                f"{_with_unit(p['value'], unit)}: {_SIDE_WORDS[_side(p, key)]}.")
    if have:
        lo = min(have, key=lambda p: p["ratio"][key]["geomean"])
        hi = max(have, key=lambda p: p["ratio"][key]["geomean"])
        text = (f"The {what} ratio is lowest, {_point_text(lo, key)}, at "
                f"{_with_unit(lo['value'], unit)} and highest, {_point_text(hi, key)}, at "
                f"{_with_unit(hi['value'], unit)}")
        own = [p for p in have if p["report_point"]]
        if own:
            text += (f" ({_point_text(own[0], key)} at the report's "
                     f"{_with_unit(own[0]['value'], unit)})")
    else:
        text = f"No {what} ratio at any point: every seed crashed or failed"
    groups = {s: [p["value"] for p in points if _side(p, key) == s]
              for s in ("above", "below", "across", "open")}
    parts = [f"{_SIDE_WORDS[s]} at {_at(v, unit)}" for s, v in groups.items() if v]
    none = [p for p in points if not p["ratio"][key]]
    if none and have:
        parts.append("no ratio at " + "; ".join(
            f"{_with_unit(p['value'], unit)} ({_point_text(p, key).split(' (', 1)[1]}"
            for p in none))
    return text + ": " + "; ".join(parts) + "."


def _crash_sentence(points: Sequence[Mapping[str, Any]], unit: str) -> str:
    n = sum(2 * len(p["seeds"]) for p in points)
    bad = [(p["value"], c, p["crashed"][c], p["failed"][c], len(p["seeds"])) for p in points
           for c in CONTROLLER_NAMES if p["crashed"][c] or p["failed"][c]]
    if not bad:
        return f"No flight crashed or failed ({n} flights)."
    items = [f"{c.upper()} at {_with_unit(v, unit)}: {k} of {m} crashed"
             + (f", {f} failed" if f else "") for v, c, k, f, m in bad]
    return "Left out of the ratios (their seeds) and counted: " + "; ".join(items) + "."


def sweep_lead(result: SensitivityResult, sweep: str) -> str:
    """The lead paragraph of one sweep: what is flown and what its numbers show."""
    sw = get_sweep(sweep)
    pts = result.points_of(sweep)
    n = len(result.seeds)
    sets = result.settings.main_sets
    who = (f"The SMC flies `{sets['smc']}` (its observer gains as the value), the PID "
           f"`{sets['pid']}`." if sweep == "observer_gain" else
           f"The SMC flies `{sets['smc']}`, the PID `{sets['pid']}`.")
    return (f"{sw.description[0].upper()}{sw.description[1:]}; {n} seed(s) per point. {who} "
            + _ratio_sentence(pts, "pos", "position (eq.-16 total)", sw.unit) + " "
            + _ratio_sentence(pts, "att", "attitude", sw.unit) + " "
            + _crash_sentence(pts, sw.unit))


def sweep_table(result: SensitivityResult, sweep: str) -> list[str]:
    """One sweep's markdown table: a row per value (the report's value in bold)."""
    sw = get_sweep(sweep)
    head = (f"| {sw.title} ({sw.unit}) | seeds used | PID/SMC position | PID/SMC attitude | "
            "position PID (cm) | position SMC (cm) | attitude PID (deg) | attitude SMC (deg) | "
            "chatter RMS PID (us) | chatter RMS SMC (us) | chatter peak PID (us) | "
            "chatter peak SMC (us) | crashed PID / SMC |")
    rows = [head, "|" + "---|" * 13]
    for p in result.points_of(sweep):
        c = p["controllers"]
        value = f"**{p['value']:g}**" if p["report_point"] else f"{p['value']:g}"
        used = (p["ratio"]["pos"] or {}).get("n", 0)
        rows.append(f"| {value} | {used} / {len(p['seeds'])} | "
                    f"{interval_text(p['ratio']['pos'])} | {interval_text(p['ratio']['att'])} | "
                    f"{interval_text(c['pid']['pos_total_cm'])} | "
                    f"{interval_text(c['smc']['pos_total_cm'])} | "
                    f"{interval_text(c['pid']['att_total_deg'])} | "
                    f"{interval_text(c['smc']['att_total_deg'])} | "
                    f"{interval_text(c['pid']['pwm_chatter_us'], nd=1)} | "
                    f"{interval_text(c['smc']['pwm_chatter_us'], nd=1)} | "
                    f"{interval_text(c['pid']['pwm_peak_us'], nd=0)} | "
                    f"{interval_text(c['smc']['pwm_peak_us'], nd=0)} | "
                    f"{p['crashed']['pid']} / {p['crashed']['smc']} of {len(p['seeds'])} |")
    return rows


def _sweep_sections(result: SensitivityResult, level: str = "###") -> list[str]:
    lines: list[str] = []
    for sw in result.sweeps():
        lines += [f"{level} {sw.title[0].upper()}{sw.title[1:]}", "",
                  sweep_lead(result, sw.name), "", *sweep_table(result, sw.name), ""]
    return lines


def sensitivity_summary(result: SensitivityResult) -> str:
    """One sentence for the report's opening: per sweep the range of the PID/SMC position
    ratio over the points where nothing crashed, every point with a crash or failure named
    with its counts and its ratio over the seeds both flew (or none), and where each controller
    is ahead (crashes counted: :func:`_side`). No point is dropped."""
    parts = []
    for sw in result.sweeps():
        pts = result.points_of(sw.name)
        clean = [p for p in pts if p["ratio"]["pos"] and not _troubled(p)]
        bad = [p for p in pts if _troubled(p) or not p["ratio"]["pos"]]
        name = sw.name.replace("_", " ")
        if len(clean) > 1:
            g = [p["ratio"]["pos"]["geomean"] for p in clean]
            text = (f"{min(g):.2f}-{max(g):.2f}x over "
                    f"{_at([p['value'] for p in clean], sw.unit)} (no crash)")
        elif clean:
            text = (f"{clean[0]['ratio']['pos']['geomean']:.2f}x at "
                    f"{_with_unit(clean[0]['value'], sw.unit)} (no crash)")
        else:
            text = "no point without a crash"
        if bad:
            text += "; with crashes: " + ", ".join(
                f"{_with_unit(p['value'], sw.unit)} {_point_text(p, 'pos')}" for p in bad)
        sides = {s: [p["value"] for p in pts if _side(p, "pos") == s]
                 for s in ("above", "below")}
        where = ", ".join(
            [f"SMC ahead at {_at(sides['above'], sw.unit)}" if sides["above"]
             else "the SMC ahead nowhere"]
            + ([f"PID ahead at {_at(sides['below'], sw.unit)}"] if sides["below"] else []))
        parts.append(f"{name} {text} ({where})")
    return (f"Sensitivity (hover, {len(result.seeds)} seed(s) per point; PID/SMC position, "
            "crash counts beside; a controller that crashed in more seeds is behind): "
            + "; ".join(parts) + ".")


def sensitivity_markdown(result: SensitivityResult) -> list[str]:
    """The report's sensitivity section (lines of markdown, links relative to ``result.out``):
    what was flown, the figure and, per sweep, a lead paragraph computed from the numbers and
    its table."""
    n = len(result.seeds)
    mode = ("quick settings: one point per sweep, the report's own" if result.quick else
            "every value of each grid")
    lines = ["## Sensitivity: PID/SMC ratios with 95 % intervals", "",
             f"Hover, {mode}; {n} seed(s) per point ({result.seeds[0]}-{result.seeds[-1]}), "
             "both controllers on the same seeds. Each number is the geometric mean of the "
             "per-seed PID/SMC ratios of the eq.-16 totals over the hover window, in brackets "
             "its 95 % interval (Student t on the log ratios); above 1 the SMC is better. "
             "Crashed or failed flights are counted and their seeds left out of the ratios. "
             f"{result.flights}; {result.wall_s:.0f} s. Tables: `tables/sensitivity.md`, "
             "`tables/sensitivity.csv`, `tables/sensitivity.json`.", ""]
    fig = result.paths.get("figure")
    if fig is not None:
        rel = Path(fig).resolve().relative_to(result.out.resolve()).as_posix()
        lines += [f"![sensitivity]({rel})", ""]
    return lines + _sweep_sections(result)


def sensitivity_figure(result: SensitivityResult, path: str | Path) -> Path:
    """One panel per sweep: the PID/SMC position and attitude ratios against the value with
    their 95 % intervals (log y), a dashed line at 1 (a tie), the report's value dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = result.sweeps()
    ncol = min(3, max(len(sweeps), 1))
    nrow = max(math.ceil(len(sweeps) / ncol), 1)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.8 * ncol, 3.7 * nrow), squeeze=False,
                             layout="constrained")
    flat = list(axes.ravel())
    for ax, sw in zip(flat, sweeps, strict=False):
        _ratio_panel(ax, sw, result.points_of(sw.name), len(result.seeds))
    for ax in flat[len(sweeps):]:
        ax.set_axis_off()
    handles: dict[str, Any] = {}
    for ax in flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncol=len(handles), frameon=False)
    fig.suptitle("PID / SMC eq.-16 totals, hover (geometric mean over seeds, 95 % interval; "
                 "> 1: the SMC is better; red: flights crashed or failed, left out)")
    path = Path(path)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path


def _ratio_panel(ax: Any, sw: Sweep, points: Sequence[Mapping[str, Any]], n: int) -> None:
    """One sweep's panel of :func:`sensitivity_figure`."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    values = [p["value"] for p in points]
    single = len(values) == 1
    for k, label, marker, color, dx in (("pos", "position", "o", "tab:purple", -1.0),
                                        ("att", "attitude", "s", "tab:green", 1.0)):
        got = [(p["value"], p["ratio"][k]) for p in points if p["ratio"][k]]
        if not got:
            continue
        x = _nudge(np.array([v for v, _ in got]), dx, values, sw.log_x and not single)
        y = np.array([r["geomean"] for _, r in got])
        lo = np.nan_to_num(y - np.array([r["ci_low"] for _, r in got]), nan=0.0)
        hi = np.nan_to_num(np.array([r["ci_high"] for _, r in got]) - y, nan=0.0)
        ax.errorbar(x, y, yerr=[lo, hi], fmt=marker + "-", color=color, capsize=3, ms=5,
                    lw=1, label=f"{label} ratio")
    ax.axhline(1.0, ls="--", color="k", lw=0.8, label="tie (1x)")
    own = [p["value"] for p in points if p["report_point"]]
    if own:
        ax.axvline(own[0], ls=":", color="0.4", lw=1.2, label="the report's point")
    for p in points:  # crashed flights, counted at the foot of the axis
        k = sum(p["crashed"].values()) + sum(p["failed"].values())
        if k:
            ax.annotate(f"{k} out", (p["value"], 0.03), xycoords=ax.get_xaxis_transform(),
                        ha="center", fontsize=7, color="tab:red")
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    lo, hi = min(values), max(values)
    if single:
        ax.set_xlim(lo - 1.0, hi + 1.0)
    elif sw.log_x:
        if lo > 0:
            ax.set_xscale("log")
            ax.set_xlim(lo / 1.2, hi * 1.2)
        else:  # a 0 (the SMC without its observer): linear below the smallest positive value
            lin = min(v for v in values if v > 0)
            ax.set_xscale("symlog", linthresh=lin)
            ax.set_xlim(-0.3 * lin, hi * 1.2)
        ax.set_xticks(values, [f"{v:g}" for v in values])
        ax.xaxis.set_minor_formatter(NullFormatter())
    else:  # every value in view, also one without a ratio (all its seeds crashed)
        ax.set_xlim(lo - 0.06 * (hi - lo), hi + 0.06 * (hi - lo))
    ax.set_xlabel(f"{sw.title} ({sw.unit})")
    ax.set_ylabel("PID / SMC")
    ax.set_title(f"{sw.title} (n = {n} seeds)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)


def _nudge(x: np.ndarray, side: float, values: Sequence[float], log_x: bool) -> np.ndarray:
    """``x`` moved by ``side`` x 1.2 % of the axis span (a factor on a log axis), so that the
    position and attitude markers of one value sit side by side."""
    if log_x:
        positive = [v for v in values if v > 0]
        return x * (max(positive) / min(positive)) ** (0.012 * side)
    span = (max(values) - min(values)) or 2.0
    return x + 0.012 * side * span


def write_outputs(result: SensitivityResult) -> dict[str, Path]:
    """Write ``tables/sensitivity.{json,csv,md}`` and ``figures/sensitivity.png`` under
    ``result.out`` (atomically); return and record their paths."""
    out = result.out
    paths = {"json": out / "tables" / "sensitivity.json",
             "csv": out / "tables" / "sensitivity.csv",
             "md": out / "tables" / "sensitivity.md",
             "figure": out / "figures" / "sensitivity.png"}
    with atomic_write(paths["json"]) as fh:
        fh.write(json.dumps(result.to_json(), indent=1, allow_nan=False) + "\n")
    write_rows_csv(_tidy_rows(result), paths["csv"])
    with atomic_write(paths["md"]) as fh:
        fh.write("\n".join(["# Sensitivity: PID/SMC ratios with 95 % intervals", "",
                            *_sweep_sections(result, "##")]))
    sensitivity_figure(result, paths["figure"])
    result.paths.update(paths)
    return paths


def run_sensitivity(settings: PaperSettings, out: str | Path,
                    progress: Callable[[int, int, str], None] | None = None,
                    quick: bool | None = None, sweeps: Sequence[str] | None = None
                    ) -> SensitivityResult:
    """Fly every point of the sensitivity studies (cached in ``<out>/logs``, in parallel over
    ``settings.workers``), evaluate them and write the four outputs.

    Args:
        settings: world, backend, gain set, seeds (``seeds`` when quick, else
            ``sensitivity_seeds``), workers.
        out: the output folder (the report's, so that its flights are reused).
        progress: ``(done, total, name)`` callback of :func:`fly_all`.
        quick: one point per sweep (default ``settings.quick``).
        sweeps: the sweeps to run (default all of :data:`SWEEPS`).
    """
    t0 = time.perf_counter()
    out = Path(out)
    quick = settings.quick if quick is None else quick
    points = sweep_points(settings, out, quick, sweeps)
    logs = fly_all(unique_flights(points), settings, out / "logs", progress=progress)
    result = SensitivityResult(settings, out, quick, study_seeds(settings, quick),
                               [evaluate_point(p, logs, out, settings.score_basis)
                                for p in points],
                               flights=logs.summary())
    write_outputs(result)
    result.wall_s = time.perf_counter() - t0
    return result
