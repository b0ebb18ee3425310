"""Online gain scheduling: PPO retunes the SMC in flight inside the stability box.

Trains stable-baselines3 PPO on :class:`quadsmc_gym.tune.schedule.GainSchedulingEnv` (10 s
hover in the wind + payload scenario, analytic plant) and compares the trained schedule with the
fixed base gains (the package's default, PSO-tuned SMC gains) on held-out noise seeds, in the
training scenario and in others (wind, weight_offset, a figure-eight loop in the wind, MuJoCo).
Every episode is flown by both with the same seed (paired): the report gives the mean paired
difference and its standard error. The schedule's dwell-time certificate
(:mod:`quadsmc_gym.tune.dwell`) is reported; ``--certified`` sets ``--scale`` to the largest
reach whose bound fits the decision interval::

    # 10 Hz, reach 0.1 of each box range (not certified by the dwell-time bound)
    python experiments/gain_scheduling.py --timesteps 200000 --out runs/gain_scheduling_10hz
    # 2 Hz, the certified reach for 0.5 s between switches
    python experiments/gain_scheduling.py --timesteps 40000 --decision-ticks 125 --certified \
        --out runs/gain_scheduling_2hz_certified

Writes ``result.json`` / ``result.md`` and the policy (``ppo_schedule.zip``) under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timesteps", type=int, default=20000, help="PPO decisions (10 Hz)")
    ap.add_argument("--scenario", default="wind_weight")
    ap.add_argument("--backend", default="analytic", choices=("analytic", "mujoco"))
    ap.add_argument("--envs", type=int, default=2, help="parallel training envs (processes)")
    ap.add_argument("--episodes", type=int, default=10, help="evaluation episodes per case")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=float, default=0.1,
                    help="reach per unit action, fraction of each free coordinate's range")
    ap.add_argument("--decision-ticks", type=int, default=25,
                    help="control ticks between decisions (25: 10 Hz)")
    ap.add_argument("--certified", action="store_true",
                    help="use the largest scale the dwell-time bound certifies")
    ap.add_argument("--out", default="runs/gain_scheduling")
    ap.add_argument("--quick", action="store_true", help="512 steps, 1 episode per case")
    args = ap.parse_args(argv)
    if args.quick:
        args.timesteps, args.episodes = 512, 1

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from quadsmc_gym.tune.isolation import isolated_global_rng
    from quadsmc_gym.tune.result import atomic_write, provenance
    from quadsmc_gym.tune.schedule import GainSchedulingEnv, base_gains, evaluate_schedule
    from quadsmc_gym.vehicle import S500

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.certified:
        from quadsmc_gym.tune.dwell import certified_scale
        from quadsmc_gym.tune.schedule import scheduled_mask

        interval = args.decision_ticks / S500.control_hz
        args.scale = certified_scale(base_gains(), interval, scheduled_mask())
        print(f"certified scale for {interval:.3f} s: {args.scale:.4f}", flush=True)
    env_kw = {"scenario": args.scenario, "backend": args.backend, "scale": args.scale,
              "decision_ticks": args.decision_ticks}
    certificate = GainSchedulingEnv(**env_kw).dwell_certificate()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    with isolated_global_rng(args.seed, python=True, torch=True):
        venv = make_vec_env(GainSchedulingEnv, n_envs=args.envs, seed=args.seed,
                            env_kwargs=env_kw,
                            vec_env_cls=SubprocVecEnv if args.envs > 1 else None,
                            vec_env_kwargs={"start_method": "spawn"} if args.envs > 1 else None)
        model = PPO("MlpPolicy", venv, n_steps=256, batch_size=128, n_epochs=10,
                    learning_rate=3e-4, gamma=0.98, gae_lambda=0.95, ent_coef=0.0,
                    policy_kwargs={"log_std_init": -1.0, "net_arch": [64, 64]},
                    seed=args.seed, verbose=0, device="cpu")
        model.learn(total_timesteps=args.timesteps)
        venv.close()
    train_s = time.perf_counter() - t0
    model.save(out / "ppo_schedule.zip")

    cases: list[tuple[str, dict[str, Any]]] = [
        (f"hover/{args.scenario} (training task)", {}),
        ("hover/wind", {"scenario": "wind"}),
        ("hover/weight_offset", {"scenario": "weight_offset"}),
        ("figure8 loop/wind_weight", {"trajectory": "figure8",
                                      "trajectory_kwargs": {"loops": 1}}),
    ]
    if args.backend == "analytic":
        cases.append(("hover/wind_weight on MuJoCo", {"backend": "mujoco"}))
    if args.quick:
        cases = cases[:1]
    rows: dict[str, Any] = {}
    for name, kw in cases:
        env = GainSchedulingEnv(**{**env_kw, **kw})
        fixed = evaluate_schedule(env, None, episodes=args.episodes, seed=10_000)
        sched = evaluate_schedule(env, model, episodes=args.episodes, seed=10_000)
        diff = (np.asarray(sched["pos_err_cm_per_episode"])
                - np.asarray(fixed["pos_err_cm_per_episode"]))
        paired = {"mean_cm": float(diff.mean()),
                  "sem_cm": float(diff.std(ddof=1) / math.sqrt(len(diff))) if len(diff) > 1
                  else None,
                  "relative": float(diff.mean() / fixed["pos_err_cm_mean"])}
        rows[name] = {"fixed": fixed, "scheduled": sched, "paired_difference": paired}
        print(f"{name:34s} fixed {fixed['pos_err_cm_mean']:.3f} cm ({fixed['crashes']} "
              f"crashes)  scheduled {sched['pos_err_cm_mean']:.3f} cm ({sched['crashes']} "
              f"crashes)  paired {paired['mean_cm']:+.4f} +- {paired['sem_cm'] or 0:.4f} cm",
              flush=True)
    doc = {"timesteps": args.timesteps, "train_wall_s": train_s, "env": env_kw,
           "dwell_certificate": certificate, "episodes": args.episodes,
           "base_gains": base_gains().to_dict(False), "cases": rows,
           "provenance": provenance()}
    with atomic_write(out / "result.json") as fh:
        json.dump(doc, fh, indent=2, default=float)
    cert = certificate
    md = [f"# Gain scheduling (PPO, {args.timesteps} decisions, {train_s / 60:.1f} min)", "",
          f"Decisions every {cert['decision_interval_s']:.3f} s, reach {args.scale:.4f} of each "
          f"free coordinate's range; dwell-time bound per axis (s): "
          + ", ".join(f"{k} {v:.3f}" for k, v in cert["tau_d_s"].items())
          + f" -> {'certified' if cert['certified'] else 'NOT certified'} "
          "(local, boundary layer; quadsmc_gym.tune.dwell).", "",
          f"{args.episodes} paired episodes per case (same seeds for both).", "",
          "| case | fixed: mean pos. error cm | scheduled | paired difference cm (+- s.e.) "
          "| relative | crashes fixed / sched. |",
          "|---|---|---|---|---|---|"]
    for name, r in rows.items():
        pd = r["paired_difference"]
        md.append(f"| {name} | {r['fixed']['pos_err_cm_mean']:.3f} | "
                  f"{r['scheduled']['pos_err_cm_mean']:.3f} | {pd['mean_cm']:+.4f} "
                  f"(+- {pd['sem_cm'] or 0:.4f}) | {100 * pd['relative']:+.1f} % | "
                  f"{r['fixed']['crashes']} / {r['scheduled']['crashes']} |")
    with atomic_write(out / "result.md") as fh:
        fh.write("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
