"""RL on the motors end to end: PPO (stable-baselines3) learns to hold the S500's hover from the
four motor commands, then flies beside the SMC + DOB and the PID through ``quadsmc_gym.rollout``.

The agent sees what ``FlatObservation`` shows (28 numbers: the estimate's tracking errors,
velocity, attitude and rates, the reference, the measured motors) and acts through
``SymmetricAction`` (four numbers in [-1, 1] -> motor factors in [0, 1]); the reward is the
env's (position, attitude and effort terms, -100 on a crash) plus, for training only, an alive
bonus of ``--alive-bonus`` per tick (without it a random policy's episodes, which crash within
a second, all score about the same and PPO has little to climb). Episodes start in the air at the
hover point (``trajectory_kwargs={"takeoff": False}``) and last ``--episode-s`` seconds, on the
analytic plant in the ``nominal`` scenario (room turbulence, VIO + IMU sensors). Training runs
``--n-envs`` envs in a DummyVecEnv, seeded (``--seed``), with a progress bar.

The trained policy is then flown by :func:`quadsmc_gym.envs.policy_controller` (the same
wrappers, so it sees the inputs it was trained on) over ``--eval-seeds`` seeds of the same
flight, and so are the SMC and the PID; the table gives the paper's RMS errors (eq. 16) and
the crash count.

Outputs under ``--out``: ``ppo_hover.zip`` (the model), ``learning_curve.csv`` and
``learning_curve.png`` (mean episode return and length against environment steps),
``compare.md`` / ``compare.json`` (the table).

    python experiments/train_ppo_hover.py                          # 1M steps, 5-15 min
    python experiments/train_ppo_hover.py --steps 20000 --quick    # smoke run, ~40 s

Needs the ``rl`` extra (``pip install torch==2.13.0`` first, then ``.[rl]``).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import quadsmc_gym
from quadsmc_gym.control import PIDController, SMCController
from quadsmc_gym.envs import FlatObservation, SymmetricAction, policy_controller

ENV_ID = "quadsmc_gym/S500Hover-v0"


def make_env(episode_s: float, backend: str, scenario: str, alive_bonus: float = 0.0) -> gym.Env:
    """The training / evaluation env: hover from the air, ``episode_s`` long, wrapped for SB3
    (``alive_bonus`` added to every tick's reward)."""
    steps = round(episode_s * 250)
    env: gym.Env = SymmetricAction(FlatObservation(gym.make(
        ENV_ID, backend=backend, scenario=scenario, trajectory_kwargs={"takeoff": False},
        max_episode_steps=steps)))
    if alive_bonus:
        env = gym.wrappers.TransformReward(env, lambda r: r + alive_bonus)
    return env


def _progress(total: int) -> Any:
    """A tqdm bar over the environment steps (SB3's own needs the ``rich`` package)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Bar(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, desc="PPO", unit="step")

        def _on_step(self) -> bool:
            self.bar.update(min(self.num_timesteps, total) - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Bar()


def train(args: argparse.Namespace, out: Path) -> Any:
    """PPO with SB3's defaults for continuous control (a 64x64 MLP), seeded; returns the model
    and writes the learning curve (one row per finished episode)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)  # a 64x64 MLP: threads cost more than they give

    vec = make_vec_env(lambda: make_env(args.episode_s, args.backend, args.scenario,
                                        args.alive_bonus),
                       n_envs=args.n_envs, seed=args.seed, monitor_dir=str(out / "monitor"),
                       wrapper_class=None)
    assert isinstance(vec.envs[0], Monitor)
    model = PPO("MlpPolicy", vec, seed=args.seed, n_steps=1024, batch_size=256,
                learning_rate=3e-4, gamma=0.995, verbose=0, device="cpu")
    model.learn(total_timesteps=args.steps, callback=_progress(args.steps))
    model.save(out / "ppo_hover.zip")
    rows = []
    for i, m in enumerate(vec.envs):
        for r, n, t in zip(m.get_episode_rewards(), m.get_episode_lengths(),
                           m.get_episode_times(), strict=True):
            rows.append((i, r, n, t))
    vec.close()
    return model, rows


def write_curve(rows: list[tuple[int, float, int, float]], n_envs: int, out: Path) -> None:
    """learning_curve.csv (env steps, return, length per episode, in finishing order) and a
    PNG of the returns and lengths with a 20-episode running mean."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(rows, key=lambda r: r[3])  # by wall time of the episode's end
    steps = np.cumsum([r[2] for r in rows]) * 1.0
    ret = np.array([r[1] for r in rows])
    length = np.array([r[2] for r in rows]) / 250.0
    with (out / "learning_curve.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["env_steps", "episode_return", "episode_length_s"])
        for s, r, n in zip(steps, ret, length, strict=True):
            w.writerow([int(s), f"{r:.4f}", f"{n:.3f}"])
    k = max(1, min(20, len(ret) // 5))
    smooth = np.convolve(ret, np.ones(k) / k, mode="valid") if len(ret) >= k else ret
    smooth_len = np.convolve(length, np.ones(k) / k, mode="valid") if len(ret) >= k else length
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(steps, ret, ".", ms=2, alpha=0.4, label="episode")
    ax[0].plot(steps[k - 1:], smooth, lw=2, label=f"running mean of {k}")
    ax[0].set_ylabel("episode return\n(env reward + alive bonus)")
    ax[0].legend(loc="lower right")
    ax[1].plot(steps, length, ".", ms=2, alpha=0.4)
    ax[1].plot(steps[k - 1:], smooth_len, lw=2)
    ax[1].set_ylabel("episode length, s")
    ax[1].set_xlabel(f"environment steps ({n_envs} envs, 250 Hz)")
    fig.suptitle("PPO on the S500's motors: hover from the air (analytic plant)")
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=120)
    plt.close(fig)


def evaluate(model: Any, args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """The paper's RMS errors of PPO, SMC and PID over the same flights (rollout)."""
    table: dict[str, dict[str, float]] = {}
    for name in ("ppo", "smc", "pid"):
        per_seed = []
        for seed in range(args.eval_seeds):
            env = make_env(args.episode_s, args.backend, args.scenario)
            ctrl = (policy_controller(model, env) if name == "ppo"
                    else SMCController() if name == "smc" else PIDController())
            log = quadsmc_gym.rollout(env, ctrl, seed=1000 + seed,
                                      max_steps=round(args.episode_s * 250))
            m = log.metrics()
            m["flown_s"] = float(log.t[-1])
            per_seed.append(m)
        keys = ("pos_total_cm", "att_total_deg", "rms_x_cm", "rms_y_cm", "rms_z_cm", "flown_s")
        row = {k: float(np.mean([m[k] for m in per_seed])) for k in keys}
        row["crashes"] = float(sum(bool(m["crashed"]) for m in per_seed))
        table[name] = row
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000, help="environment steps to train")
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--episode-s", type=float, default=4.0, help="episode length, s")
    ap.add_argument("--backend", default="analytic", choices=("analytic", "mujoco"))
    ap.add_argument("--scenario", default="nominal")
    ap.add_argument("--eval-seeds", type=int, default=5)
    ap.add_argument("--alive-bonus", type=float, default=1.0,
                    help="training reward added per tick (0: the env's reward alone)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="2 evaluation seeds")
    ap.add_argument("--out", default="runs/ppo_hover")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.n_envs < 1 or args.eval_seeds < 1 or not args.episode_s > 0:
        ap.error("--steps, --n-envs, --eval-seeds must be >= 1 and --episode-s > 0")
    if args.quick:
        args.eval_seeds = 2
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("error: needs stable-baselines3 (pip install torch==2.13.0, then '.[rl]')",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model, rows = train(args, out)
    write_curve(rows, args.n_envs, out)
    table = evaluate(model, args)
    (out / "compare.json").write_text(json.dumps({"args": vars(args), "table": table},
                                                 indent=1))
    head = ("| controller | pos total, cm | att total, deg | x | y | z (cm) | flown, s | "
            "crashes |\n|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {n} | {r['pos_total_cm']:.2f} | {r['att_total_deg']:.2f} | "
             f"{r['rms_x_cm']:.2f} | {r['rms_y_cm']:.2f} | {r['rms_z_cm']:.2f} | "
             f"{r['flown_s']:.1f} | {int(r['crashes'])}/{args.eval_seeds} |"
             for n, r in table.items()]
    md = (f"Hover from the air, {args.episode_s:g} s, {args.backend}, {args.scenario}, "
          f"{args.eval_seeds} seeds; PPO after {args.steps} steps.\n\n" + head
          + "\n".join(lines) + "\n")
    (out / "compare.md").write_text(md)
    print(md)
    print(f"wrote {out}/ppo_hover.zip, learning_curve.png/.csv, compare.md/.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
