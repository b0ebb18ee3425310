"""``quadsmc paper``: the whole of section 4 in one command, with a generated report.

Writes under ``out`` (default ``runs/paper``): ``logs/`` (every flight), ``tables/`` (tidy CSV of
every flight's metrics, summaries as JSON, the paper's Tables 2-4 as Markdown beside the paper's
numbers), ``figures/`` (PNG) and ``REPORT.md``, which states claim by claim what the paper
found, what this simulation finds and where they differ. Every number in the report comes from
the logs of this run; the only typed-in numbers are the paper's, read from
``quadsmc_gym/data/paper_results.json``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import atomic_write, check_writable_dir, json_safe, locked_dir
from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.paper import figures
from quadsmc_gym.paper.claims import (
    answer_table,
    cell_ratios,
    claims,
    claims_markdown,
    finetune_claims,
    story,
)
from quadsmc_gym.paper.runner import (
    CONTROLLER_NAMES,
    OBSERVER_GAIN,
    OBSERVER_LABEL,
    Flight,
    PaperSettings,
    fly_all,
    observer_gains_file,
)
from quadsmc_gym.paper.sensitivity import (
    run_sensitivity,
    sensitivity_markdown,
    sensitivity_summary,
)
from quadsmc_gym.paper.tables import (
    SCORE_BASES,
    TABLES,
    load_paper_results,
    metric_rows,
    summarize,
    table_markdown,
    write_rows_csv,
)
from quadsmc_gym.world.lab import World, get_world, world_air

__all__ = ["MIXER_SCENARIOS", "OBSERVER_SCENARIOS", "observer_readings", "paper_flights",
           "protocol_flights", "run_paper"]

STEP_AXES = ("x", "y", "z", "yaw")


OBSERVER_SCENARIOS = ("nominal", "weight_cm", "weight_offset", "wind")
"""The hover flights of section 4.3's observer readings."""
MIXER_SCENARIOS = ("weight_cm", "weight_offset")
"""The mixer comparison's payloads (Figure 7 flies the centred one; the offset one adds a roll
and pitch torque the simple mixer's fixed clamps must leave room for)."""


def protocol_flights(settings: PaperSettings) -> dict[str, list[Flight]]:
    """protocol name -> its table flights (Tables 2-4, every seed), each controller flying its
    protocol's gain set (:attr:`PaperSettings.protocols`). Two protocols that give a controller
    the same set share that controller's flights (same names, flown once)."""
    seeds = settings.seed_list()
    out: dict[str, list[Flight]] = {}
    for name, smc, pid in settings.protocols:
        sets = {"smc": smc, "pid": pid}
        out[name] = [Flight(traj, scen, ctrl, seed, gain_set=sets[ctrl])
                     for traj, scenarios in TABLES.values() for scen in scenarios
                     for ctrl in CONTROLLER_NAMES for seed in seeds]
    return out


def paper_flights(settings: PaperSettings,
                  observer_gains: Path | None = None) -> dict[str, list[Flight]]:
    """Every flight of the report, grouped: tables (every protocol's, each name once), steps,
    mixer, tuning (Figure 8), finetune (Figure 9: the hover flown with the SMC's stage-1 set
    and its fine-tuned set, :attr:`PaperSettings.finetune`, every seed) and, given
    ``observer_gains`` (the main protocol's SMC set with k_f = k_t = 5, a gain file), the
    observer readings' hover flights. Outside the tables every flight flies the main
    protocol's sets (:attr:`PaperSettings.main_sets`)."""
    seeds = settings.seed_list()
    s0 = seeds[0]
    smc = settings.main_sets["smc"]
    groups: dict[str, list[Flight]] = {"tables": [], "steps": [], "mixer": [], "tuning": [],
                                       "finetune": [], "observer": []}
    if observer_gains is not None:
        for scen in OBSERVER_SCENARIOS:
            groups["observer"].append(Flight("hover", scen, "smc", s0,
                                             gains_file=str(observer_gains),
                                             label=OBSERVER_LABEL))
    seen: set[str] = set()
    for flights in protocol_flights(settings).values():
        for f in flights:
            if f.name not in seen:
                seen.add(f.name)
                groups["tables"].append(f)
    for axis in STEP_AXES:
        groups["steps"].append(Flight("step", "nominal", "smc", s0, axis=axis, gain_set=smc))
    for scen in MIXER_SCENARIOS:
        for mixer in ("simple", "improved"):
            groups["mixer"].append(Flight("figure8", scen, "smc", s0, mixer=mixer,
                                          label="mixer", gain_set=smc))
    for gain_set in settings.finetune:
        for seed in seeds:
            groups["finetune"].append(Flight("hover", "nominal", "smc", seed,
                                             gain_set=gain_set))
    from quadsmc_gym.control import gains_path

    pso = Path(gains_path("smc", smc if smc != "baseline" else "pso"))
    hand = Path(gains_path("smc", "baseline"))
    if pso.exists():
        for axis in STEP_AXES:
            groups["tuning"].append(Flight("step", "nominal", "smc", s0, axis=axis,
                                           gains_file=str(hand), label="before"))
            groups["tuning"].append(Flight("step", "nominal", "smc", s0, axis=axis,
                                           gains_file=str(pso), label="after"))
    return groups


def _mean_window(log: FlightLog, series: np.ndarray) -> np.ndarray:
    w = log.meta["window"]
    sel = (log.t >= w[0]) & (log.t <= w[1])
    return np.nanmean(series[sel], axis=0)


def observer_readings(logs: dict[str, FlightLog], seed: int, label: str = "",
                      world: str | World = "ideal", gain_set: str | None = None
                      ) -> dict[str, Any]:
    """The DOB's readings on hover (SMC) against the truth of this simulation and the paper.

    Payload weight: mean F_z(weight_cm) - mean F_z(nominal) (NED: down is +). Offset torque:
    mean roll/pitch torque(weight_offset) - nominal. Wind: mean horizontal force(wind) - nominal;
    its truth is the fan's force on a still vehicle at the hover point: the drag of the default
    fan's air in the ideal world, the jet's rotor and airframe loads in a world with rotors
    (:func:`quadsmc_gym.world.rotors.loads_at`, at the real vehicle's hover command). ``label``
    picks the flights (``""``: the tables' SMC flights, of the set ``gain_set``; ``"obs5"``:
    the k_f = k_t = 5 ones).
    """
    from quadsmc_gym.vehicle import S500
    from quadsmc_gym.world.aero import drag_force
    from quadsmc_gym.world.chamber import HOVER_POINT
    from quadsmc_gym.world.fan import FanJet
    from quadsmc_gym.world.payload import payload_from_name

    def get(scen: str) -> FlightLog | None:
        return logs.get(Flight("hover", scen, "smc", seed, label=label,
                               gain_set=None if label else gain_set).name)

    nom = get("nominal")
    out: dict[str, Any] = {}
    if nom is None:
        return out
    f_nom = _mean_window(nom, nom.dob_force)
    t_nom = _mean_window(nom, nom.dob_torque)
    out["nominal_force_N"] = f_nom.tolist()
    out["nominal_torque_Nm"] = t_nom.tolist()
    cm = get("weight_cm")
    if cm is not None:
        pl = payload_from_name("cm")
        out["payload_weight"] = {"observer_N": float(_mean_window(cm, cm.dob_force)[2] - f_nom[2]),
                                 "truth_N": pl.mass * S500.g}
    off = get("weight_offset")
    if off is not None:
        pl = payload_from_name("offset")
        dt = _mean_window(off, off.dob_torque) - t_nom
        tru = pl.static_torque()
        out["offset_torque"] = {"observer_roll_Nm": float(dt[0]),
                                "observer_pitch_Nm": float(dt[1]),
                                "truth_roll_Nm": float(tru[0]), "truth_pitch_Nm": float(tru[1])}
    wind = get("wind")
    if wind is not None:
        df = _mean_window(wind, wind.dob_force) - f_nom
        w = get_world(world)
        if w.rotors is None:
            v = FanJet().velocity(0.0, np.array([HOVER_POINT]))
            tru = drag_force(-v, S500.drag_area)[0]
        else:
            from quadsmc_gym.world.rotors import loads_at
            from quadsmc_gym.world.scenarios import fan_wind

            u = np.full(4, S500.hover_throttle if w.vehicle is None
                        else w.vehicle.hover_command(S500))
            at = np.array(HOVER_POINT)
            tru = (loads_at(w, S500, world_air(w, fan_wind(), S500), at, u)["force"]
                   - loads_at(w, S500, None, at, u, wind=np.zeros(3))["force"])
        out["yaw_torque_Nm"] = float(_mean_window(wind, wind.dob_torque)[2] - t_nom[2])
        out["wind_force"] = {
            "observer_N": df[:2].tolist(), "truth_N": tru[:2].tolist(),
            "observer_from_deg": float(np.degrees(np.arctan2(-df[1], -df[0]))),
            "truth_from_deg": float(np.degrees(np.arctan2(-tru[1], -tru[0]))),
        }
    return out


def _git_revision() -> str:
    try:
        root = Path(__file__).resolve().parents[2]
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10)
        if rev.returncode == 0:
            return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    from quadsmc_gym._version import __version__

    return f"quadsmc_gym {__version__} (no git checkout)"


def run_paper(out: str | Path = "runs/paper", settings: PaperSettings | None = None,
              progress: Callable[[int, int, str], None] | None = None,
              command: str | None = None) -> Path:
    """Fly everything, write tables, figures and REPORT.md under ``out``; return its path.

    ``out`` is checked before the first flight (:func:`~quadsmc_gym._io.check_writable_dir`:
    an OSError naming it) and held for the run (:func:`~quadsmc_gym._io.locked_dir`: a second
    run on it is refused with :class:`~quadsmc_gym._io.DirectoryBusyError`)."""
    settings = settings or PaperSettings()
    out = check_writable_dir(out)
    with locked_dir(out):
        return _run_paper(out, settings, progress, command)


def _write_text(path: Path, text: str) -> None:
    with atomic_write(path) as fh:
        fh.write(text)


ANSWER_LEAD = ("**Does SMC + DOB beat a PID under disturbances, and when?** In the `{world}` "
               "world over {seeds} seeds, scored on {basis}: the table cells (Tables 2-4) each "
               "controller wins by its PID/SMC eq.-16 position ratio (> 1: the SMC tracks "
               "better; a cell is won where the 95 % interval lies on one side of 1x, and a "
               "controller that crashed in more seeds of a cell is behind in it), the crashes, "
               "and the geometric-mean ratio without and with a disturbance.")
"""The first paragraph of the report (and of the README): the question and how to read the
answer table that follows it (:func:`~quadsmc_gym.paper.claims.answer_table`)."""

PROTOCOL_TITLES = {
    "reproduction": "Reproduction: the paper's protocol",
    "extension": "Extension: both controllers tuned the same way (the package's own)",
}
"""Headings of the known protocols (another protocol is headed by its name)."""
PROTOCOL_NOTES = {
    "reproduction": "the paper's asymmetric protocol: only the SMC is fine-tuned on the "
                    "vehicle (\"followed by onboard manual fine-tuning\", abstract; section "
                    "3.3), the PID (\"a PSO-optimized PID controller\", abstract; \"a "
                    "commercial PID controller\", section 1) is never tuned on it; what each "
                    "set is: the last section",
    "extension": "both controllers flying the same shipped set, tuned the same way, a "
                 "symmetric comparison the paper did not fly",
}


def _title(name: str) -> str:
    return PROTOCOL_TITLES.get(name, f"Protocol `{name}`")


def _protocol_line(name: str, smc: str, pid: str) -> str:
    note = PROTOCOL_NOTES.get(name)
    return (f"SMC `{smc}`, PID `{pid}`" + (f": {note}" if note else "") + ".")


def _run_paper(out: Path, settings: PaperSettings,
               progress: Callable[[int, int, str], None] | None,
               command: str | None) -> Path:
    t_start = time.perf_counter()
    groups = paper_flights(settings, observer_gains_file(settings, out))
    unique: dict[str, Flight] = {}
    for g in groups.values():
        for f in g:
            unique.setdefault(f.name, f)
    logs = fly_all(list(unique.values()), settings, out / "logs", progress=progress)
    wall = time.perf_counter() - t_start
    paper = load_paper_results()
    basis = settings.score_basis
    n_seeds = len(settings.seed_list())
    s0 = settings.seed_list()[0]
    main = settings.main_sets
    (out / "tables").mkdir(parents=True, exist_ok=True)

    mix = {(f.scenario_name, f.mixer): logs[f.name] for f in groups["mixer"]}
    mix_ends = {k: (log.meta.get("termination") or "completed", float(log.t[-1]))
                for k, log in mix.items()}

    # ---- tables and claims, one set per protocol
    all_rows: list[dict[str, Any]] = []
    per: dict[str, dict[str, Any]] = {}
    for k, (name, smc, pid) in enumerate(settings.protocols):
        mine = protocol_flights(settings)[name]
        rows = metric_rows([logs[f.name] for f in mine], basis)
        for r, f in zip(rows, mine, strict=True):  # (a shared flight's log names its flyer)
            r["gains"] = f"set:{f.gain_set}"
        all_rows += [{"protocol": name, **r} for r in rows]
        summary = summarize(rows)
        ratios = cell_ratios(rows)
        md = {tid: table_markdown(tid, summary, paper, ratios, basis) for tid in TABLES}
        for tid, text in md.items():
            _write_text(out / "tables" / f"{name}_{tid}.md", text + "\n")
        found = claims(rows, ratios, mix_ends if k == 0 else None, paper)
        per[name] = {"smc": smc, "pid": pid, "rows": rows, "summary": summary,
                     "ratios": ratios, "md": md, "claims": found}
    write_rows_csv(all_rows, out / "tables" / "flights.csv")
    _write_text(out / "tables" / "summary.json", json.dumps(
        {"|".join((name, *key)): v for name, r in per.items() for key, v in
         r["summary"].items()}, indent=1))
    ft_sets = settings.finetune
    ft_rows = {g: metric_rows([logs[f.name] for f in groups["finetune"] if f.gain_set == g],
                              basis) for g in ft_sets}
    ft_claims = finetune_claims(ft_rows[ft_sets[0]], ft_rows[ft_sets[1]], paper, ft_sets)

    # ---- figures (the main protocol's flights)
    first = per[settings.protocols[0][0]]
    fig_dir = out / "figures"
    figs: dict[str, Path] = {}
    step_logs = {f.axis: logs[f.name] for f in groups["steps"]}
    from quadsmc_gym.control import load_gains

    g = load_gains("smc", main["smc"])
    slopes = {"x": float(g.a1[0]), "y": float(g.a1[1]), "z": float(g.a2),
              "roll": float(g.a3[0]), "pitch": float(g.a3[1]), "yaw": float(g.a4)}
    figs["phase"] = figures.phase_portraits(step_logs, slopes, fig_dir / "fig12-17_phase.png")
    fig_no = {("hover", "nominal"): "18", ("hover", "weight_cm"): "19a",
              ("hover", "weight_offset"): "19b", ("hover", "wind"): "20a",
              ("hover", "wind_weight"): "20b", ("rectangle", "nominal"): "24",
              ("rectangle", "weight_cm"): "25a", ("rectangle", "weight_offset"): "25b",
              ("figure8", "nominal"): "28", ("figure8", "weight_cm"): "29a",
              ("figure8", "weight_offset"): "29b"}

    def log_of(traj: str, scen: str, ctrl: str, seed: int = s0) -> FlightLog:
        return logs[Flight(traj, scen, ctrl, seed, gain_set=main[ctrl]).name]

    for (traj, scen), num in fig_no.items():
        pair = {c: log_of(traj, scen, c) for c in CONTROLLER_NAMES}
        figs[f"track_{traj}_{scen}"] = figures.tracking(
            pair, fig_dir / f"fig{num}_{traj}_{scen}.png",
            f"Fig. {num}: {traj}, {scen} (seed {s0}; SMC `{main['smc']}`, PID "
            f"`{main['pid']}`)")
    for tid, num in (("table2", "21"), ("table3", "26"), ("table4", "30")):
        traj, scens = TABLES[tid]
        figs[f"dob_{traj}"] = figures.observer_estimates(
            {s: log_of(traj, s, "smc") for s in scens},
            fig_dir / f"fig{num}_observer_{traj}.png",
            f"Fig. {num}: SMC disturbance-observer estimates, {traj}")
    figs["polar"] = figures.wind_polar(log_of("hover", "wind", "smc"),
                                       log_of("hover", "nominal", "smc"),
                                       fig_dir / "fig22_wind_polar.png")
    for tid, num in (("table2", "23"), ("table3", "27"), ("table4", "31")):
        traj, scens = TABLES[tid]
        figs[f"scatter_{traj}"] = figures.error_scatter(
            first["summary"], traj, scens, fig_dir / f"fig{num}_errors_{traj}.png",
            f"Fig. {num}: {traj}, position vs attitude error (mean over seeds)")
    figs["mixer"] = figures.mixer_comparison(mix["weight_cm", "simple"],
                                             mix["weight_cm", "improved"],
                                             fig_dir / "fig7_mixer.png")
    figs["mixer_offset"] = figures.mixer_comparison(
        mix["weight_offset", "simple"], mix["weight_offset", "improved"],
        fig_dir / "fig7b_mixer_offset.png", "offset payload")
    if groups["tuning"]:
        before = {f.axis: logs[f.name] for f in groups["tuning"] if f.label == "before"}
        after = {f.axis: logs[f.name] for f in groups["tuning"] if f.label == "after"}
        figs["pso"] = figures.step_responses(before, after, fig_dir / "fig8_pso_steps.png",
                                             "Fig. 8: step responses before / after PSO")
    ft = {f.gain_set: logs[f.name] for f in groups["finetune"] if f.seed == s0}
    figs["finetune"] = figures.finetune_comparison(ft[ft_sets[0]], ft[ft_sets[1]],
                                                   fig_dir / "fig9_finetune.png", ft_sets,
                                                   basis)

    obs = observer_readings(logs, s0, world=settings.world, gain_set=main["smc"])
    obs5 = observer_readings(logs, s0, OBSERVER_LABEL, settings.world)
    _write_text(out / "tables" / "observer.json", json.dumps(
        {**obs, "paper_observer_gains": obs5}, indent=1))
    # ---- sensitivity studies (quadsmc_gym/paper/sensitivity.py), after the report's flights
    sens = run_sensitivity(settings, out, progress) if settings.sensitivity else None
    with atomic_write(out / "tables" / "claims.json") as fh:
        json.dump(json_safe({
            "score_basis": basis,
            "protocols": {name: {"smc": r["smc"], "pid": r["pid"],
                                 "claims": [dataclasses.asdict(c) for c in r["claims"]],
                                 "cells": {"|".join(k): v for k, v in r["ratios"].items()}}
                          for name, r in per.items()},
            "finetune": {"sets": list(ft_sets),
                         "claims": [dataclasses.asdict(c) for c in ft_claims]}}), fh, indent=1)
    on = SCORE_BASES[basis]
    paras = [ANSWER_LEAD.format(world=settings.world_name, seeds=n_seeds, basis=on),
             "\n".join(answer_table([(_title(n), r["smc"], r["pid"], r["ratios"])
                                      for n, r in per.items()], paper)),
             "The long form, per protocol and cell:"]
    for name, r in per.items():
        paras.append(f"*{_title(name)}* (SMC `{r['smc']}`, PID `{r['pid']}`): "
                     + story(r["ratios"], paper, settings.world_name,
                             f"the SMC flying `{r['smc']}` and the PID `{r['pid']}`", n_seeds,
                             basis=on))
    if sens is not None:
        paras.append(sensitivity_summary(sens))
    claim_lines = [f"Scored on {on} (`score_basis = \"{basis}\"`; {_BASIS_NOTE}). "
                   "Every ratio is PID over SMC (> 1: the SMC is better) with both "
                   "controllers' crash counts; a seed where either crashed is left out of the "
                   "ratio, and where they crashed in different numbers of seeds the one that "
                   "crashed less is ahead in that cell.", ""]
    for name, r in per.items():
        claim_lines += [f"### {_title(name)}", "", _protocol_line(name, r["smc"], r["pid"]),
                        "", *claims_markdown(r["claims"], n_seeds), ""]
    claim_lines += [f"### Fine-tuning (Figure 9): SMC `{ft_sets[0]}` -> `{ft_sets[1]}`", "",
                    "The hover (nominal) flown with the SMC's stage-1 set and its fine-tuned "
                    "set, paired by seed (`figures/fig9_finetune.png`). The chatter's peak is "
                    "the largest |PWM - its 0.1 s moving average| "
                    "(`quadsmc_gym.metrics.pwm_chatter_peak`), its RMS beside it.", "",
                    *claims_markdown(ft_claims, n_seeds)]
    table_lines: list[str] = []
    for name, r in per.items():
        table_lines += [f"### {_title(name)} (SMC `{r['smc']}`, PID `{r['pid']}`)", ""]
        for tid, text in r["md"].items():
            t = paper["tables"][tid]
            table_lines += [f"#### {tid.capitalize()}: {t['title']} (paper section "
                            f"{t['section']})", "", text, ""]
    report = _report(settings, "\n\n".join(paras), claim_lines, table_lines, figs, obs5, paper,
                     out, wall, command, logs.summary(), first["summary"])
    if sens is not None:  # the sensitivity section, after the report's own
        report += "\n" + "\n".join(sensitivity_markdown(sens)) + "\n"
    path = out / "REPORT.md"
    with atomic_write(path) as fh:
        fh.write(report)
    return path


_BASIS_NOTE = ("the paper's tables are most likely its onboard estimate: its graphs are "
               "\"based on the flight logs\" (section 4.3.1; Figures 18-29: \"top: cameras; "
               "bottom: onboard flight logs\"), \"From the sensors' data, the SMC clearly had "
               "less variance\", and its external cameras were there \"to validate the data "
               "from the onboard sensors\" (section 4.1); it names no other source for Tables "
               "2-4. The tables give the truth-based eq. 16 and the estimate's own error beside")


def _observer_table(o: dict) -> list[str]:
    """Section 4.3's observer readings beside this run's, from the SMC flown with the paper's
    observer gains (k_f = k_t = 5 /s) on hover (first seed): the report's observer claims."""
    rows = ["The SMC of this gain set flown with k_f = k_t = 5 /s (\"k_f = 5 is selected in the "
            "experiments\", after A35; \"we chose k_t = 5\", after A38), hover, first seed; "
            "the mean over the hover phase, differences to the nominal flight.", "",
            "| reading (section 4.3) | paper | here | true here |", "|---|---|---|---|"]
    f = o.get("nominal_force_N")
    if f:
        for i, (axis, paper) in enumerate((("X", "+0.75"), ("Y", "-0.2"), ("Z", "-3"))):
            rows.append(f"| nominal hover, {axis} force (N) | {paper} | {f[i]:+.3f} | 0 |")
    if o.get("payload_weight"):
        w = o["payload_weight"]
        rows.append(f"| payload weight (centred payload, Z force, N) | about 1 | "
                    f"{w['observer_N']:.3f} | {w['truth_N']:.3f} |")
    if o.get("offset_torque"):
        t = o["offset_torque"]
        rows.append(f"| offset torques (offset payload, roll / pitch, N m) | about 0.2 / 0.2 | "
                    f"{t['observer_roll_Nm']:.3f} / {t['observer_pitch_Nm']:.3f} | "
                    f"{t['truth_roll_Nm']:.3f} / {t['truth_pitch_Nm']:.3f} |")
    if o.get("wind_force"):
        w = o["wind_force"]
        rows.append(f"| wind, X / Y force (N) | about -0.5 / -0.2 | {w['observer_N'][0]:+.3f} / "
                    f"{w['observer_N'][1]:+.3f} | {w['truth_N'][0]:+.3f} / "
                    f"{w['truth_N'][1]:+.3f} |")
        rows.append(f"| wind, from (deg) | about 21 | {w['observer_from_deg']:.0f} | "
                    f"{w['truth_from_deg']:.0f} |")
    if "yaw_torque_Nm" in o:
        rows.append(f"| wind, yaw torque (N m) | a clear positive increase | "
                    f"{o['yaw_torque_Nm']:+.3f} | |")
    return rows


def _world_remark(world: str) -> str:
    """One report line: what the flown world is (:mod:`quadsmc_gym.world.lab`)."""
    if world == "ideal":
        return ("- World `ideal`: the simulated vehicle is the paper's own model (Table 1) with "
                "documented assumptions (motor lag 30 ms, drag area calibrated to the paper's "
                "observer reading, VIO/IMU noise levels); the real S500 has unmodelled effects "
                "(flexible frame, battery sag, propeller wear, asymmetric mass).")
    return (f"- World `{world}`: the controllers fly the paper's model (Table 1) while the plant "
            "adds what `quadsmc_gym/world/lab.py` documents for the paper's chamber and vehicle, "
            "calibrated to the paper's observer readings only, never to Tables 2-4; effects "
            "beyond it (flexible frame, propeller wear) stay unmodelled.")


def _observer_remark(gain_set: str) -> str:
    """One report line: the flown SMC set's observer gains and what a slow axis means."""
    from quadsmc_gym.control import load_gains

    g = load_gains("smc", gain_set)
    names = ["force X", "force Y", "force Z", "torque roll", "torque pitch", "torque yaw"]
    k = np.concatenate([np.ravel(g.k_f), np.ravel(g.k_t)])
    slow = int(np.argmin(k))
    text = ("- The SMC's observer gains in this set: k_f = ("
            + ", ".join(f"{v:.2f}" for v in np.ravel(g.k_f)) + ") /s, k_t = ("
            + ", ".join(f"{v:.2f}" for v in np.ravel(g.k_t)) + ") /s; the slowest axis is "
            f"{names[slow]}, time constant {1.0 / k[slow]:.2f} s.")
    if 1.0 / k[slow] > 1.0:
        text += (" On that axis a constant disturbance is left for seconds to the sliding-mode "
                 "law alone, whose boundary layer makes it a finite-gain loop: a slow transient "
                 "error; a PID's integrator removes it. A gain search with the observer gains "
                 "free rewards a fast observer only as far as the disturbances of its objective "
                 f"need one; the paper fixes k_f = k_t = {OBSERVER_GAIN:g} /s, as the "
                 "`pso_paper` and `pso_hybrid` sets do (the observer table above flies that).")
    return text


def _floor_remark(summary: dict, basis: str) -> str:
    """One report line: the sensor's floor in numbers, nominal hover of the main protocol."""
    d = {c: summary.get(("hover", "nominal", c)) for c in ("smc", "pid")}
    if not all(d.values()):
        return ""
    parts = []
    for c, v in d.items():
        floor, truth = v["floor_pos_cm"][0], v["truth_pos_total_cm"][0]
        share = (floor / truth) ** 2 if truth > 0 else float("nan")
        parts.append(f"{c.upper()} {floor:.2f} cm of its {truth:.2f} cm eq.-16 error on the "
                     f"truth ({100 * share:.0f} % of the squared error)")
    return ("- Both controllers track the VIO/IMU estimate, not the truth: the estimate's own "
            "error against the truth (eq. 16, the tables' \"estimate vs truth\" rows) is a "
            "floor under every truth-based error, which pulls truth-based ratios towards 1x. "
            "Nominal hover, main protocol: " + "; ".join(parts) + f". The tables are scored on "
            f"the {basis}, the other basis beside.")


def _report(settings: PaperSettings, opening: str, claim_lines: list[str],
            table_lines: list[str], figs: dict[str, Path], observer: dict, paper: dict,
            out: Path, wall: float, command: str | None, flights: str,
            summary: dict) -> str:
    from quadsmc_gym.control import GAIN_SETS

    rel = {k: os.path.relpath(p, out) for k, p in figs.items()}
    protocols = "; ".join(f"{n}: SMC `{smc}`, PID `{pid}`" for n, smc, pid in settings.protocols)
    sets = sorted({g for _, smc, pid in settings.protocols for g in (smc, pid)}
                  | set(settings.finetune))
    lines = [
        "# quadsmc_gym: the paper's section 4 in simulation",
        "",
        opening,
        "",
        f"Generated {_dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} by "
        f"`{command or 'quadsmc paper'}`; git revision {_git_revision()}; world "
        f"`{settings.world_name}` (`quadsmc_gym/world/lab.py`); backend "
        f"{settings.backend}; protocols ({protocols}); scored on the {settings.score_basis}; "
        f"{'quick' if settings.quick else 'full'} flights; seeds "
        f"{settings.seed_list()}; {flights}; {wall:.0f} s wall time on "
        f"{os.cpu_count()} cores ({platform.processor() or platform.machine()}, Python "
        f"{sys.version.split()[0]}).",
        "",
        "Paper: Jing, Mirza, Sipahi, Martinez-Lorenzo, Drones 2023, 7, 328 (real flights). "
        "Ours: simulated flights of the same trajectories and scenarios; every number below "
        "comes from the flight logs under `logs/` of this run, the paper's from "
        "`quadsmc_gym/data/paper_results.json`. A simulation does not reproduce real-flight "
        "numbers; compare ratios and orderings.",
        "",
        "## Claims",
        "",
        *claim_lines,
    ]
    if observer:
        lines += ["", "## Observer readings with the paper's observer gains", "",
                  *_observer_table(observer)]
    lines += ["", "## Tables (ours mean ± std over seeds (paper))", "", *table_lines]
    lines += ["## Figures", ""]
    for k, p in rel.items():
        lines += [f"![{k}]({p})", ""]
    lines += ["## Where and why simulation and paper differ", "",
              _world_remark(settings.world_name),
              "- The room turbulence and the fan jet are models calibrated to the paper's "
              "description and its observer readings, not measurements of the chamber.",
              _floor_remark(summary, settings.score_basis),
              _observer_remark(settings.main_sets["smc"]),
              "- The gain sets flown: " + "; ".join(f"`{g}`: {GAIN_SETS[g]}" for g in sets)
              + ". The PID is a PX4-style cascade, not the authors' implementation.",
              "- Stage 1 (`pso_paper`) is the paper's PSO on the model with one addition: its "
              "score adds a PWM chatter term (`quadsmc_gym/tune/objective.py`) to the paper's "
              "\"ITAE (integral time absolute error), overshoot, undershoot, and settling "
              "time\" (section 3.3), which the paper's score does not have.",
              ""]
    return "\n".join(ln for ln in lines if ln is not None)
