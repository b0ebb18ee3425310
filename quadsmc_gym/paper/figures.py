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

from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.frames import wrap_angle

__all__ = ["error_scatter", "mixer_comparison", "observer_estimates", "phase_portraits",
           "step_responses", "tracking", "wind_polar"]

COLORS = {"smc": "tab:red", "pid": "tab:blue", "ref": "k"}
AXIS_NAMES = ("X", "Y", "Z", "roll", "pitch", "yaw")


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)
    return path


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
    """Figures 18-20, 24-25, 28-29: X, Y, Z, yaw vs time and the XY path, per controller."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    ax_xy = axes[0, 0]
    first = next(iter(logs.values()))
    ax_xy.plot(first.ref_pos[:, 1], first.ref_pos[:, 0], color=COLORS["ref"], lw=1, ls="--",
               label="reference")
    for ctrl, log in logs.items():
        c = COLORS.get(ctrl)
        ax_xy.plot(log.pos[:, 1], log.pos[:, 0], color=c, lw=0.8, label=ctrl.upper())
        for k, (ax, lab) in enumerate(zip([axes[0, 1], axes[0, 2], axes[1, 0]],
                                          ["X [m]", "Y [m]", "altitude -Z [m]"], strict=True)):
            sign = -1.0 if k == 2 else 1.0
            ax.plot(log.t, sign * log.pos[:, k], color=c, lw=0.8, label=ctrl.upper())
            ax.set_ylabel(lab)
        yaw = log.ref_yaw + wrap_angle(log.euler[:, 2] - log.ref_yaw)  # continuous beside ref
        axes[1, 1].plot(log.t, np.degrees(yaw), color=c, lw=0.8, label=ctrl.upper())
        err = np.linalg.norm(log.pos - log.ref_pos, axis=1) * 100.0
        axes[1, 2].plot(log.t, err, color=c, lw=0.8, label=ctrl.upper())
    for k, ax in enumerate([axes[0, 1], axes[0, 2], axes[1, 0]]):
        sign = -1.0 if k == 2 else 1.0
        ax.plot(first.t, sign * first.ref_pos[:, k], color="k", lw=0.8, ls="--", label="ref")
    axes[1, 1].plot(first.t, np.degrees(first.ref_yaw), "k--", lw=0.8, label="ref")
    axes[1, 1].set_ylabel("yaw [deg]")
    axes[1, 2].set_ylabel("|position error| [cm]")
    ax_xy.set_xlabel("east Y [m]")
    ax_xy.set_ylabel("north X [m]")
    ax_xy.set_aspect("equal", adjustable="datalim")
    for ax in axes.ravel()[1:]:
        ax.set_xlabel("t [s]")
    for ax in axes.ravel():
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def observer_estimates(logs: Mapping[str, FlightLog], path: str | Path, title: str) -> Path:
    """Figures 21, 26, 30: the DOB's force (N) and torque (N m) estimates per scenario (SMC)."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    labels = ["F_x [N]", "F_y [N]", "F_z [N]", "roll torque [N m]", "pitch torque [N m]",
              "yaw torque [N m]"]
    for scen, log in logs.items():
        for k in range(3):
            axes[0, k].plot(log.t, log.dob_force[:, k], lw=0.7, label=scen)
            axes[1, k].plot(log.t, log.dob_torque[:, k], lw=0.7, label=scen)
    for ax, lab in zip(axes.ravel(), labels, strict=True):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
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


def mixer_comparison(simple: FlightLog, improved: FlightLog, path: str | Path) -> Path:
    """Figure 7: the figure eight with the hanging weight, simple vs improved mixer: path and
    PWM traces."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for log, name, c in ((simple, "simple", "tab:orange"), (improved, "improved", "tab:green")):
        end = log.meta.get("termination") or "completed"
        axes[0].plot(log.pos[:, 1], log.pos[:, 0], color=c, lw=0.8, label=f"{name} ({end})")
    axes[0].plot(improved.ref_pos[:, 1], improved.ref_pos[:, 0], "k--", lw=0.6, label="ref")
    axes[0].set_xlabel("east Y [m]")
    axes[0].set_ylabel("north X [m]")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=7)
    for ax, log, name in ((axes[1], simple, "simple"), (axes[2], improved, "improved")):
        for k in range(4):
            ax.plot(log.t, log.pwm[:, k], lw=0.5, label=f"motor {k + 1}")
        ax.set_title(f"PWM, {name} mixer")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("PWM [us]")
        ax.legend(fontsize=6)
    fig.suptitle("Fig. 7: simple vs improved mixer, figure eight with hanging weight")
    fig.tight_layout()
    return _save(fig, path)


def step_responses(before: Mapping[str, FlightLog], after: Mapping[str, FlightLog] | None,
                   path: str | Path, title: str) -> Path:
    """Figure 8: step responses on X, Y, Z, yaw, before and after tuning (normalised)."""
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    for ax, axis in zip(axes, ("x", "y", "z", "yaw"), strict=True):
        for logs, name, ls in ((before, "before", "--"), (after, "after", "-")):
            if not logs or axis not in logs:
                continue
            log = logs[axis]
            t0 = log.meta.get("step_time", 0.0)
            if axis == "yaw":
                y = np.degrees(wrap_angle(log.euler[:, 2]))
                r = np.degrees(wrap_angle(log.ref_yaw))
            else:
                k = "xyz".index(axis)
                sign = -1.0 if axis == "z" else 1.0
                y, r = sign * log.pos[:, k], sign * log.ref_pos[:, k]
            ax.plot(log.t - t0, y, ls=ls, lw=1, label=name)
            if name == "before":
                ax.plot(log.t - t0, r, "k:", lw=0.8, label="reference")
        ax.set_xlim(-0.5, None)
        ax.set_title(f"{axis} step")
        ax.set_xlabel("t after step [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)
