"""The default fan's mean wind speed on a horizontal slice at 1 m altitude, seen from above.

Top view in NED: north (x) up, east (y) right. Shows the chamber outline (section 4.1), the fan
and its axis, the hover point, the jet's half-speed edge and arrows of the flow direction.

    python experiments/plot_fan_field.py --out runs/figures/fan_field.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.aero import drag_force
from quadsmc_gym.world.chamber import CHAMBER, HOVER_POINT
from quadsmc_gym.world.fan import FanJet


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/figures/fan_field.png"))
    ap.add_argument("--altitude", type=float, default=1.0, help="slice altitude, m")
    ap.add_argument("--resolution", type=float, default=0.005, help="grid spacing, m")
    args = ap.parse_args(argv)

    fan = FanJet()
    hx, hy = CHAMBER.half_extents
    xs = np.arange(-hx, hx + 1e-9, args.resolution)
    ys = np.arange(-hy, hy + 1e-9, args.resolution)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pos = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -args.altitude)])
    v = fan.velocity(0.0, pos)
    speed = np.linalg.norm(v, axis=1).reshape(gx.shape)

    fig, ax = plt.subplots(figsize=(7.2, 7.6), layout="constrained")
    mesh = ax.pcolormesh(gy, gx, speed, shading="auto", cmap="viridis", vmin=0.0,
                         vmax=fan.exit_speed)
    fig.colorbar(mesh, ax=ax, label="mean wind speed (m/s)", shrink=0.85)
    ax.contour(gy, gx, speed, levels=[1.0, 0.5 * fan.speed_at_target], colors=["0.8", "w"],
               linewidths=[0.6, 1.0], linestyles=[":", "--"])
    # flow direction arrows (sparse), only where the jet blows
    step = max(1, round(0.12 / args.resolution))
    sl = (slice(None, None, step), slice(None, None, step))
    vx, vy = v[:, 0].reshape(gx.shape)[sl], v[:, 1].reshape(gx.shape)[sl]
    mask = speed[sl] > 2.0
    ax.quiver(gy[sl][mask], gx[sl][mask], vy[mask], vx[mask], color="w", alpha=0.7,
              scale=120, width=0.003)
    outline = CHAMBER.outline_xy()
    ax.plot(outline[:, 1], outline[:, 0], "k-", lw=2.5, label="chamber walls (2.15 x 2.20 m)")
    # the fan: a bar across the axis at the nozzle
    p0, e = np.asarray(fan.position), fan.axis
    perp = np.array([-e[1], e[0]]) * fan.diameter / 2
    ax.plot([p0[1] - perp[1], p0[1] + perp[1]], [p0[0] - perp[0], p0[0] + perp[0]], "-",
            color="orangered", lw=5, solid_capstyle="butt", label=f"fan (D = {fan.diameter} m)")
    ax.plot([p0[1], HOVER_POINT[1]], [p0[0], HOVER_POINT[0]], ":", color="orangered", lw=1)
    hp = np.array([HOVER_POINT])
    f = drag_force(-fan.velocity(0.0, hp), S500.drag_area)[0]
    ax.plot(HOVER_POINT[1], HOVER_POINT[0], "o", mfc="none", mec="r", ms=12, mew=2,
            label=f"hover point: {np.linalg.norm(fan.velocity(0.0, hp)):.1f} m/s; red arrow: "
                  f"drag F = ({f[0]:.2f}, {f[1]:.2f}) N (0.5 m per N)")
    ax.annotate("", xy=(HOVER_POINT[1] + 0.5 * f[1], HOVER_POINT[0] + 0.5 * f[0]),
                xytext=(HOVER_POINT[1], HOVER_POINT[0]),
                arrowprops=dict(arrowstyle="->", color="r", lw=2))
    ax.plot([], [], "--", color="0.5", label="4.5 m/s (half the hover-point speed)")
    ax.plot([], [], ":", color="0.5", label="1 m/s")
    ax.set_aspect("equal")
    ax.set_xlim(-hy - 0.05, hy + 0.05)
    ax.set_ylim(-hx - 0.05, hx + 0.05)
    ax.set_xlabel("y, east (m)")
    ax.set_ylabel("x, north (m)")
    ax.set_title(f"Fan jet at {args.altitude:g} m altitude (NED top view, north up)")
    fig.legend(loc="outside lower center", fontsize=8, ncol=2)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=130)
    plt.close(fig)
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    main()
