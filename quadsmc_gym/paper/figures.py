"""The paper's figures from flight logs (matplotlib, Agg backend, PNG files written atomically).

Each function takes logs (:class:`~quadsmc_gym.flightlog.FlightLog`) and a path and returns the
path. Figure numbers are the paper's.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.frames import wrap_angle
from quadsmc_gym.metrics import first_command_mask
from quadsmc_gym.vehicle import S500

__all__ = ["error_scatter", "finetune_comparison", "mixer_comparison", "observer_estimates",
           "phase_portraits", "rolling_mean", "step_responses", "tracking", "wind_polar"]

COLORS = {"smc": "tab:red", "pid": "tab:blue", "ref": "k"}
AXIS_NAMES = ("X", "Y", "Z", "roll", "pitch", "yaw")
MOTOR_NAMES = ("front-right", "rear-left", "front-left", "rear-right")
"""PX4 quad-x positions of motors 1-4."""


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def rolling_mean(y: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of ``y`` (T, ...) over ``n`` samples along axis 0, NaN-aware;
    near the ends the window shrinks to the samples that exist."""
    y = np.asarray(y, dtype=float)
    n = max(int(n), 1)
    ok = np.isfinite(y)
    pad = [(1, 0)] + [(0, 0)] * (y.ndim - 1)
    c = np.pad(np.cumsum(np.where(ok, y, 0.0), axis=0), pad)
    k = np.pad(np.cumsum(ok, axis=0), pad)
    idx = np.arange(y.shape[0])
    lo = np.clip(idx - n // 2, 0, y.shape[0])
    hi = np.clip(idx - n // 2 + n, 0, y.shape[0])
    total, count = c[hi] - c[lo], k[hi] - k[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _samples(log: FlightLog, seconds: float) -> int:
    """Samples of ``log`` in ``seconds``."""
    dt = float(np.median(np.diff(log.t))) if log.t.size > 1 else 1.0
    return max(round(seconds / dt), 1)


def _shared_legend(fig: plt.Figure, axes: Sequence[plt.Axes], ncol: int | None = None) -> None:
    """One legend for the whole figure, below the axes, with each label once."""
    seen: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if not lab.startswith("_"):
                seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center",
                   ncol=ncol or len(seen), frameon=False)


def _window(log: FlightLog) -> np.ndarray:
    w = log.meta.get("window")
    if not w:
        return np.ones(log.t.shape, dtype=bool)
    return (log.t >= w[0]) & (log.t <= w[1])


def phase_portraits(step_logs: Mapping[str, FlightLog], slopes: Mapping[str, float],
                    path: str | Path) -> Path:
    """Figures 12-17: sliding-surface phase portraits e vs de/dt with the s = 0 line, coloured
    by time, for the X, Y, Z and yaw steps and the pitch (X step) / roll (Y step) inner loops.

    Args:
        step_logs: axis ("x", "y", "z", "yaw") -> SMC log of that step test.
        slopes: sliding-surface slope a per panel ("x", "y", "z", "yaw", "pitch", "roll").
    """
    panels = [("x", 0, "Fig. 12: X step"), ("y", 1, "Fig. 13: Y step"),
              ("x", 4, "Fig. 14: pitch during X step"), ("y", 3, "Fig. 15: roll during Y step"),
              ("z", 2, "Fig. 16: Z step"), ("yaw", 5, "Fig. 17: yaw step")]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, (axis, col, title) in zip(axes.ravel(), panels, strict=True):
        log = step_logs.get(axis)
        if log is None:
            ax.set_visible(False)
            continue
        t0 = log.meta.get("step_time", log.t[0])
        sel = (log.t >= t0) & np.isfinite(log.err[:, col])
        e, ed, t = log.err[sel, col], log.err_rate[sel, col], log.t[sel] - t0
        sc = ax.scatter(e, ed, c=t, s=3, cmap="viridis")
        name = AXIS_NAMES[col]
        a = slopes[name if name in slopes else axis]
        lim = max(np.abs(e).max(), 1e-6) * 1.1
        xs = np.linspace(-lim, lim, 10)
        ax.plot(xs, -a * xs, "k--", lw=1, label=f"s = 0 (de/dt = -{a:.2f} e)")
        unit = "rad" if col >= 3 else "m"
        ax.set_xlabel(f"e [{unit}]")
        ax.set_ylabel(f"de/dt [{unit}/s]")
        ax.set_title(title)
        ax.set_ylim(min(ed.min(), -1e-6) * 1.2, max(ed.max(), 1e-6) * 1.2)
        ax.legend(fontsize=7, loc="best")
        fig.colorbar(sc, ax=ax, label="t after step [s]")
    fig.suptitle("SMC sliding surfaces, step tests (nominal)")
    fig.tight_layout()
    return _save(fig, path)


def tracking(logs: Mapping[str, FlightLog], path: str | Path, title: str) -> Path:
    """Figures 18-20, 24-25, 28-29: X, Y, altitude, yaw and the position error vs time, and the
    XY path, per controller. Every length is in cm, angles in deg; one legend below."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5), layout="constrained")
    ax_xy = axes[0, 0]
    first = next(iter(logs.values()))
    cm = 100.0
    ax_xy.plot(first.ref_pos[:, 1] * cm, first.ref_pos[:, 0] * cm, color=COLORS["ref"], lw=1,
               ls="--", label="reference")
    series = [(axes[0, 1], "north X [cm]"), (axes[0, 2], "east Y [cm]"),
              (axes[1, 0], "altitude -Z [cm]")]
    for ctrl, log in logs.items():
        c = COLORS.get(ctrl)
        ax_xy.plot(log.pos[:, 1] * cm, log.pos[:, 0] * cm, color=c, lw=0.8, label=ctrl.upper())
        for k, (ax, lab) in enumerate(series):
            sign = -1.0 if k == 2 else 1.0
            ax.plot(log.t, sign * log.pos[:, k] * cm, color=c, lw=0.8, label=ctrl.upper())
            ax.set_ylabel(lab)
        yaw = log.ref_yaw + wrap_angle(log.euler[:, 2] - log.ref_yaw)  # continuous beside ref
        axes[1, 1].plot(log.t, np.degrees(yaw), color=c, lw=0.8, label=ctrl.upper())
        err = np.linalg.norm(log.pos - log.ref_pos, axis=1) * cm
        axes[1, 2].plot(log.t, err, color=c, lw=0.8, label=ctrl.upper())
    for k, (ax, _) in enumerate(series):
        sign = -1.0 if k == 2 else 1.0
        ax.plot(first.t, sign * first.ref_pos[:, k] * cm, color="k", lw=0.8, ls="--",
                label="reference")
    axes[1, 1].plot(first.t, np.degrees(first.ref_yaw), "k--", lw=0.8, label="reference")
    axes[1, 1].set_ylabel("yaw [deg]")
    axes[1, 2].set_ylabel("|position error| [cm]")
    ax_xy.set_xlabel("east Y [cm]")
    ax_xy.set_ylabel("north X [cm]")
    ax_xy.set_aspect("equal", adjustable="datalim")
    for ax in axes.ravel()[1:]:
        ax.set_xlabel("t [s]")
    for ax in axes.ravel():
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.grid(alpha=0.3)
    _shared_legend(fig, axes.ravel())
    fig.suptitle(title)
    return _save(fig, path)


def observer_estimates(logs: Mapping[str, FlightLog], path: str | Path, title: str,
                       mean_s: float = 0.5) -> Path:
    """Figures 21, 26, 30: the DOB's force (N) and torque (N m) estimates per scenario (SMC):
    every tick (thin) and a ``mean_s`` rolling mean (bold); one legend below."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5), sharex=True, layout="constrained")
    labels = ["F_x [N]", "F_y [N]", "F_z [N]", "roll torque [N m]", "pitch torque [N m]",
              "yaw torque [N m]"]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (scen, log) in enumerate(logs.items()):
        c = colors[j % len(colors)]
        n = _samples(log, mean_s)
        for row, est in ((0, log.dob_force), (1, log.dob_torque)):
            for k in range(3):
                ax = axes[row, k]
                ax.plot(log.t, est[:, k], color=c, lw=0.3, alpha=0.25)
                ax.plot(log.t, rolling_mean(est[:, k], n), color=c, lw=1.3, label=scen)
    for ax, lab in zip(axes.ravel(), labels, strict=True):
        ax.set_ylabel(lab)
        ax.yaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    _shared_legend(fig, axes.ravel())
    fig.suptitle(f"{title}\n(thin: every control tick; bold: {mean_s:g} s rolling mean)")
    return _save(fig, path)


def wind_polar(wind_log: FlightLog, nominal_log: FlightLog | None, path: str | Path) -> Path:
    """Figure 22: the DOB's horizontal force in the wind (minus the nominal mean), polar
    (0 deg = +X north, 90 deg = +Y east), coloured by time."""
    sel = _window(wind_log)
    f = wind_log.dob_force[sel, :2].copy()
    if nominal_log is not None:
        f -= np.nanmean(nominal_log.dob_force[_window(nominal_log), :2], axis=0)
    # the direction the air pushes the vehicle from: the force points away from the fan
    ang = np.arctan2(f[:, 1], f[:, 0])
    mag = np.linalg.norm(f, axis=1)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)  # clockwise: east at 90 deg, as in NED
    sc = ax.scatter(ang, mag, c=wind_log.t[sel], s=3, cmap="viridis")
    mean = np.nanmean(f, axis=0)
    ax.plot([np.arctan2(mean[1], mean[0])] * 2, [0, np.linalg.norm(mean)], "r-", lw=2,
            label=f"mean {np.linalg.norm(mean):.2f} N at "
                  f"{np.degrees(np.arctan2(mean[1], mean[0])):.0f} deg")
    fig.colorbar(sc, ax=ax, label="t [s]", shrink=0.7)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("Fig. 22: observer wind force in the XY plane (N)")
    return _save(fig, path)


def error_scatter(summary: Mapping[tuple[str, str, str], Mapping[str, tuple]], trajectory: str,
                  scenarios: Sequence[str], path: str | Path, title: str) -> Path:
    """Figures 23, 27, 31: position vs attitude error (eq. 16) per scenario, with the region
    (convex hull) of each controller."""
    fig, ax = plt.subplots(figsize=(7, 5.5))
    markers = dict(zip(scenarios, "osD^v", strict=False))
    for ctrl in ("pid", "smc"):
        pts = []
        for s in scenarios:
            d = summary.get((trajectory, s, ctrl))
            if d is None:
                continue
            p = (d["pos_total_cm"][0], d["att_total_deg"][0])
            pts.append(p)
            ax.scatter(*p, color=COLORS[ctrl], marker=markers[s], s=50,
                       label=f"{ctrl}_{s}")
        if len(pts) >= 3:
            hull = _convex_hull(np.array(pts))
            ax.fill(hull[:, 0], hull[:, 1], color=COLORS[ctrl], alpha=0.15)
    ax.set_xlabel("position error, eq. 16 [cm]")
    ax.set_ylabel("attitude error, eq. 16 [deg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title)
    return _save(fig, path)


def _convex_hull(p: np.ndarray) -> np.ndarray:
    """Monotone-chain convex hull of 2-D points (closed polygon)."""
    pts = sorted(map(tuple, p))
    if len(pts) < 3:
        return np.array(pts)

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for q in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list[tuple] = []
    for q in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    hull = lower[:-1] + upper[:-1]
    return np.array([*hull, hull[0]])


def mixer_comparison(simple: FlightLog, improved: FlightLog, path: str | Path,
                     payload: str = "hanging weight", window_s: float = 8.0,
                     mean_s: float = 0.2) -> Path:
    """Figure 7: the figure eight with the hanging weight (``payload`` names it in the title),
    simple vs improved mixer.

    Left, the flown paths. Right, one panel per motor and mixer: the PWM of every control tick
    (grey) and its ``mean_s`` rolling mean, over ``window_s`` seconds in the middle of the
    manoeuvre (ending where the simple-mixer flight ended if it crashed earlier), with the idle
    and maximum PWM; one legend below.
    """
    fig = plt.figure(figsize=(15, 9), layout="constrained")
    gs = fig.add_gridspec(4, 3, width_ratios=(1.2, 1.0, 1.0))
    ax_xy = fig.add_subplot(gs[:, 0])
    mixers = ((simple, "simple", "tab:orange"), (improved, "improved", "tab:green"))
    for log, name, c in mixers:
        end = log.meta.get("termination") or "completed"
        ax_xy.plot(log.pos[:, 1] * 100, log.pos[:, 0] * 100, color=c, lw=0.8,
                   label=f"{name} mixer ({end})")
    ax_xy.plot(improved.ref_pos[:, 1] * 100, improved.ref_pos[:, 0] * 100, "k--", lw=0.6,
               label="reference path")
    ax_xy.set_xlabel("east Y [cm]")
    ax_xy.set_ylabel("north X [cm]")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.grid(alpha=0.3)
    ax_xy.set_title("path")

    w = improved.meta.get("window") or (float(improved.t[0]), float(improved.t[-1]))
    mid = 0.5 * (w[0] + w[1])
    t1 = min(mid + 0.5 * window_s, float(simple.t[-1]), float(improved.t[-1]))
    t0 = t1 - window_s
    vehicle = S500
    axes: list[plt.Axes] = [ax_xy]
    first: plt.Axes | None = None
    for col, (log, name, c) in enumerate(mixers):
        sel = (log.t >= t0) & (log.t <= t1)
        mean = rolling_mean(log.pwm, _samples(log, mean_s))
        for k in range(4):
            ax = fig.add_subplot(gs[k, col + 1], sharex=first, sharey=first)
            first = first or ax
            ax.plot(log.t[sel], log.pwm[sel, k], color="0.6", lw=0.4,
                    label="PWM, every control tick")
            ax.plot(log.t[sel], mean[sel, k], color=c, lw=1.5,
                    label=f"{name} mixer, {mean_s:g} s rolling mean")
            ax.axhline(vehicle.pwm_idle_us, color="k", ls=":", lw=0.8, label="idle PWM")
            ax.axhline(vehicle.pwm_max_us, color="k", ls="--", lw=0.8, label="maximum PWM")
            ax.grid(alpha=0.3)
            ax.yaxis.set_major_locator(MaxNLocator(nbins=5))
            if k == 0:
                ax.set_title(f"{name} mixer")
            if k == 3:
                ax.set_xlabel("t [s]")
            else:
                ax.tick_params(labelbottom=False)
            if col == 0:
                ax.set_ylabel(f"motor {k + 1}\n{MOTOR_NAMES[k]}\nPWM [µs]")
            else:
                ax.tick_params(labelleft=False)
            axes.append(ax)
    if first is not None:
        first.set_ylim(vehicle.pwm_min_us - 20.0, vehicle.pwm_max_us + 20.0)
    _shared_legend(fig, axes, ncol=4)
    fig.suptitle(f"Fig. 7: simple vs improved mixer, figure eight with {payload} "
                 f"(motors: {t0:.0f}-{t1:.0f} s)")
    return _save(fig, path)


STEP_LABELS = {"x": ("X step", "m north"), "y": ("Y step", "m east"),
               "z": ("Z step", "m up"), "yaw": ("yaw step", "deg")}


def _step_series(log: FlightLog, axis: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(response, reference, step size) of a step log in physical units (m, altitude up;
    yaw deg, continuous beside the reference)."""
    if axis == "yaw":
        r = np.degrees(log.ref_yaw)
        y = r + np.degrees(wrap_angle(log.euler[:, 2] - log.ref_yaw))
    else:
        k = "xyz".index(axis)
        sign = -1.0 if axis == "z" else 1.0
        y, r = sign * log.pos[:, k], sign * log.ref_pos[:, k]
    return y, r, float(r[-1] - r[0]) if r.size else 0.0


def step_responses(before: Mapping[str, FlightLog], after: Mapping[str, FlightLog] | None,
                   path: str | Path, title: str, band: float = 0.05) -> Path:
    """Figure 8: step responses on X, Y, Z and yaw before and after tuning, each normalised by
    its step (0 before, 1 at the new set-point; the step sizes with units in the titles), over
    the step phase, with the ±``band`` settling band; one legend below."""
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2), sharey=True, layout="constrained")
    for ax, axis in zip(axes, ("x", "y", "z", "yaw"), strict=True):
        size_txt = ""
        for logs, name, ls, c in ((before, "before PSO", "--", "tab:blue"),
                                  (after, "after PSO", "-", "tab:red")):
            if not logs or axis not in logs:
                continue
            log = logs[axis]
            t0 = float(log.meta.get("step_time") or 0.0)
            w = log.meta.get("window")
            t_end = float(w[1]) if w else float(log.t[-1])
            sel = (log.t >= t0 - 0.5) & (log.t <= t_end)
            y, r, _ = _step_series(log, axis)
            pre = log.t < t0
            r0 = float(r[pre][-1]) if pre.any() else float(r[0])
            r1 = float(r[sel][-1])
            size = r1 - r0 if r1 != r0 else 1.0
            size_txt = f"{r1 - r0:+.2f} {STEP_LABELS[axis][1]}" if axis != "yaw" else \
                f"{r1 - r0:+.0f} deg"
            ax.plot(log.t[sel] - t0, (y[sel] - r0) / size, ls=ls, color=c, lw=1.1, label=name)
            if name == "before PSO":
                ax.plot(log.t[sel] - t0, (r[sel] - r0) / size, "k:", lw=0.9, label="reference")
        ax.axhspan(1 - band, 1 + band, color="0.5", alpha=0.15,
                   label=f"settling band (±{band:.0%})")
        ax.set_xlim(-0.5, None)
        ax.set_title(f"{STEP_LABELS[axis][0]} ({size_txt})" if size_txt else
                     STEP_LABELS[axis][0])
        ax.set_xlabel("t after step [s]")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("response / step size [-]")
    _shared_legend(fig, axes)
    fig.suptitle(title)
    return _save(fig, path)


def finetune_comparison(before: FlightLog, after: FlightLog, path: str | Path,
                        labels: tuple[str, str], basis: str = "estimate") -> Path:
    """Figure 9: the same hover flown by the SMC before and after fine-tuning (``labels``:
    the two gain sets' names): the X, Y, Z (cm) and yaw (deg) errors against time on ``basis``
    (``"estimate"``: the onboard estimate, as the paper's flight logs; ``"truth"``), and the
    PWM of each motor minus its 0.1 s moving average (us; the chatter the paper measures),
    over each flight's manoeuvre window."""
    fig, axes = plt.subplots(5, 1, figsize=(11, 11), sharex=True, layout="constrained")
    for log, label, color in ((before, labels[0], "tab:orange"), (after, labels[1], "tab:red")):
        sel = _window(log)
        t = log.t[sel]
        pos, eul = (log.est_pos, log.est_euler) if basis == "estimate" else (log.pos, log.euler)
        err = (pos - log.ref_pos)[sel] * 100.0
        for k, name in enumerate(("X", "Y", "Z")):
            axes[k].plot(t, err[:, k], color=color, lw=0.7, alpha=0.8, label=label)
            axes[k].set_ylabel(f"{name} error [cm]")
        axes[3].plot(t, np.degrees(wrap_angle(eul[:, 2] - log.ref_yaw))[sel], color=color,
                     lw=0.8, label=label)
        cmd = sel & first_command_mask(log.pwm)  # (row 0 holds no command yet)
        pwm = log.pwm[cmd]
        if np.isfinite(pwm).all() and pwm.shape[0] > 2:
            dev = pwm - rolling_mean(pwm, _samples(log, 0.1))
            axes[4].plot(log.t[cmd], dev, color=color, lw=0.4, alpha=0.6)
            axes[4].plot([], [], color=color, lw=0.8, label=label)
    axes[3].set_ylabel("yaw error [deg]")
    axes[4].set_ylabel("PWM - 0.1 s mean [us]")
    axes[4].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
    _shared_legend(fig, list(axes))
    on = "onboard estimate" if basis == "estimate" else "truth"
    fig.suptitle(f"Fig. 9: hover, nominal: before / after fine-tuning (SMC `{labels[0]}` / "
                 f"`{labels[1]}`, errors on the {on})")
    return _save(fig, path)
