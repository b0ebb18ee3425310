"""The result of a tuning run, its files, and its plots.

:class:`TuneResult` is what :func:`~quadsmc_gym.tune.pso.run_pso` and
:func:`~quadsmc_gym.tune.optimizers.run_optimizer` return. ``history`` holds arrays:

=====================  ==========  ===========================================================
key                    shape       meaning
=====================  ==========  ===========================================================
``x``                  (E, D)      every evaluated free vector, in evaluation order
``cost``               (E,)        its cost
``batch``              (E,)        index of the objective call (the PSO iteration) it was in
``best_so_far``        (E,)        best cost after each evaluation
``iter_best_cost``     (I,)        best cost so far at the end of each batch (PSO: iteration)
``iter_mean_cost``     (I,)        mean cost of the batch's vectors
``iter_median_cost``   (I,)        median cost of the batch's vectors
``iter_best_x``        (I, D)      best position so far at the end of each batch
``iter_evaluations``   (I,)        evaluations used at the end of each batch
``iter_wall_s``        (I,)        wall time at the end of each batch, s
=====================  ==========  ===========================================================

For PSO every batch is the whole swarm, so ``particle_costs()`` (I, P) and
``positions()`` (I, P, D) reshape ``cost`` and ``x`` per iteration.

:meth:`TuneResult.save` writes, each file atomically (temporary file + ``os.replace``):
``result.json`` (scalars, settings, provenance, SHA-256 of the other files), ``history.npz``
(every array, plus ``particle_cost`` (I, P) for PSO), ``history.csv`` (one row per batch),
``evaluations.csv`` (one row per evaluated vector), ``best_gains.json`` (``GainSet.save``;
loadable with ``SMCGains.load`` / ``PIDGains.load``) and, with ``plots=True``,
``convergence.png`` and -- given the objective -- ``step_responses.png`` (the paper's Figure 8:
the step responses before and after tuning).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import platform
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc_gym._io import atomic_write
from quadsmc_gym.control import PIDGains, SMCGains

__all__ = ["RESULT_FORMAT_VERSION", "TuneResult", "atomic_write", "git_revision", "git_status",
           "plot_convergence", "plot_step_responses", "provenance", "sha256_file"]

RESULT_FORMAT_VERSION = 1


# ---------------------------------------------------------------------- small utilities
def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def git_revision(repo: str | os.PathLike | None = None) -> str | None:
    """``git rev-parse HEAD`` of the package's repository (``+dirty`` if tracked files under
    ``quadsmc_gym/`` differ from it), or None outside a git checkout."""
    st = git_status(repo)
    if st is None:
        return None
    return st["revision"] + ("+dirty" if st["modified"] else "")


def git_status(repo: str | os.PathLike | None = None) -> dict[str, Any] | None:
    """``{"revision", "modified", "untracked"}`` of the package's checkout (file lists under
    ``quadsmc_gym/``), or None outside a git checkout."""
    root = Path(repo) if repo is not None else Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        lines = subprocess.run(["git", "status", "--porcelain", "--", "quadsmc_gym"], cwd=root,
                               capture_output=True, text=True, timeout=10,
                               check=True).stdout.splitlines()
    except (OSError, subprocess.SubprocessError):
        return None
    modified = sorted(ln[3:] for ln in lines if not ln.startswith("??"))
    blobs = {}
    for f in modified:  # the git blob id of what actually ran (compare with a later commit)
        try:
            blobs[f] = subprocess.run(["git", "hash-object", "--", f], cwd=root,
                                      capture_output=True, text=True, timeout=10,
                                      check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            blobs[f] = None
    return {"revision": rev, "modified": modified, "modified_blobs": blobs,
            "untracked": sorted(ln[3:] for ln in lines if ln.startswith("??"))}


def provenance(command: str | None = None) -> dict[str, Any]:
    """Where a result came from: command line, git revision, versions, host."""
    import gymnasium
    import mujoco

    from quadsmc_gym._version import __version__

    st = git_status()
    return {"command": command if command is not None else " ".join(sys.argv),
            "git_revision": git_revision(),
            "git_modified": None if st is None else st["modified_blobs"],
            "git_untracked": None if st is None else st["untracked"],
            "quadsmc_gym": __version__,
            "python": platform.python_version(), "numpy": np.__version__,
            "mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__,
            "platform": platform.platform(), "cpus": os.cpu_count()}


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else str(f)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return repr(v)


def gains_cls_for(controller: str) -> type[SMCGains] | type[PIDGains]:
    """SMCGains / PIDGains by name."""
    if controller == "smc":
        return SMCGains
    if controller == "pid":
        return PIDGains
    raise ValueError(f"unknown controller {controller!r}; allowed: smc, pid")


# ---------------------------------------------------------------------- the result
@dataclass
class TuneResult:
    """Outcome of one tuning run (module docstring).

    Attributes:
        controller: ``"smc"`` or ``"pid"``; optimizer: its name (``"pso"``, ``"cmaes"``, ...).
        best_cost: the lowest cost evaluated; best_x: its search vector (D,) (the objective's
            space: the free coordinates not fixed);
        best_gains: the gain set of best_x (``objective.space.gains(best_x)``: the fixed gains
            filled in; every stability condition holds).
        history: the arrays of the module docstring.
        evaluations: objective evaluations used (gain vectors flown).
        wall_time_s: wall-clock duration of the search, s.
        settings: optimiser and objective settings, seed, workers (JSON-ready).
        provenance: command, git revision, versions.
    """

    controller: str
    optimizer: str
    best_cost: float
    best_x: np.ndarray
    best_gains: SMCGains | PIDGains
    history: dict[str, np.ndarray]
    evaluations: int
    wall_time_s: float
    settings: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ views
    @property
    def iterations(self) -> int:
        """Number of batches (PSO iterations)."""
        return len(self.history["iter_best_cost"])

    def particle_costs(self) -> np.ndarray:
        """(I, P) costs per iteration and particle (batches must all have the same size)."""
        return self._per_batch(self.history["cost"])

    def positions(self) -> np.ndarray:
        """(I, P, D) evaluated positions per iteration and particle."""
        return self._per_batch(self.history["x"])

    def _per_batch(self, a: np.ndarray) -> np.ndarray:
        sizes = np.bincount(self.history["batch"])
        if sizes.size == 0 or (sizes != sizes[0]).any():
            raise ValueError("batches have different sizes; use history['batch'] to group")
        return a.reshape(sizes.size, sizes[0], *a.shape[1:])

    def level_out_iteration(self, rel_tol: float = 0.01) -> int:
        """First iteration (1-based) after which the best cost improves by less than
        ``rel_tol`` of its final value in total ("the scores level out"), i.e. the smallest i
        with best[i] <= final x (1 + rel_tol)."""
        b = self.history["iter_best_cost"]
        if b.size == 0:
            raise ValueError("empty history")
        final = float(b[-1])
        return int(np.argmax(b <= final * (1.0 + rel_tol) + 1e-15)) + 1

    def summary(self) -> dict[str, Any]:
        """Scalars for tables and result.json."""
        return {"controller": self.controller, "optimizer": self.optimizer,
                "best_cost": float(self.best_cost), "evaluations": int(self.evaluations),
                "iterations": self.iterations, "wall_time_s": float(self.wall_time_s),
                "evaluations_per_s": (float(self.evaluations / self.wall_time_s)
                                      if self.wall_time_s > 0 else None),
                "level_out_iteration_1pct": (self.level_out_iteration(0.01)
                                             if self.iterations else None)}

    # ------------------------------------------------------------------ files
    def save(self, out_dir: str | os.PathLike, plots: bool = True, objective: Any = None,
             initial_gains: SMCGains | PIDGains | None = None) -> dict[str, Path]:
        """Write the result files into ``out_dir`` (module docstring); returns name -> path.

        ``objective`` (a StepObjective) enables the step-response figure; ``initial_gains``
        are the "before" gains of that figure (default: the shipped defaults).
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths: dict[str, Path] = {}
        paths["best_gains"] = self.best_gains.save(out / "best_gains.json")
        arrays = dict(self.history)
        try:  # PSO: every batch is the swarm -> (iterations, particles) costs for convenience
            arrays["particle_cost"] = self.particle_costs()
        except ValueError:
            pass
        with atomic_write(out / "history.npz", "wb") as fh:
            np.savez_compressed(fh, **arrays)
        paths["history_npz"] = out / "history.npz"
        h = self.history
        with atomic_write(out / "history.csv") as fh:
            w = csv.writer(fh)
            w.writerow(["iteration", "evaluations", "best_cost", "mean_cost", "median_cost",
                        "wall_s"])
            for i in range(self.iterations):
                w.writerow([i + 1, int(h["iter_evaluations"][i]),
                            repr(float(h["iter_best_cost"][i])),
                            repr(float(h["iter_mean_cost"][i])),
                            repr(float(h["iter_median_cost"][i])), f"{h['iter_wall_s'][i]:.3f}"])
        paths["history_csv"] = out / "history.csv"
        names = self.settings.get("space", {}).get("names") or \
            gains_cls_for(self.controller).free_names()
        with atomic_write(out / "evaluations.csv") as fh:
            w = csv.writer(fh)
            w.writerow(["evaluation", "batch", "cost", *names])
            for i in range(len(h["cost"])):
                w.writerow([i + 1, int(h["batch"][i]), repr(float(h["cost"][i])),
                            *(repr(float(v)) for v in h["x"][i])])
        paths["evaluations_csv"] = out / "evaluations.csv"
        if plots:
            paths["convergence"] = plot_convergence([self], out / "convergence.png")
            if objective is not None:
                from quadsmc_gym.control import load_gains

                before = initial_gains if initial_gains is not None else load_gains(
                    self.controller, "baseline")
                paths["step_responses"] = plot_step_responses(
                    objective, {"before (baseline)": before, "after (tuned)": self.best_gains},
                    out / "step_responses.png")
        doc = {"format_version": RESULT_FORMAT_VERSION, **self.summary(),
               "best_x": self.best_x.tolist(), "free_names": names,
               "settings": self.settings, "provenance": self.provenance, "extra": self.extra,
               "files": {k: {"name": p.name, "sha256": sha256_file(p)}
                         for k, p in paths.items()}}
        with atomic_write(out / "result.json") as fh:
            json.dump(_jsonable(doc), fh, indent=2)
            fh.write("\n")
        paths["result"] = out / "result.json"
        return paths

    @classmethod
    def load(cls, out_dir: str | os.PathLike) -> TuneResult:
        """Read a directory written by :meth:`save` (checksums verified)."""
        out = Path(out_dir)
        try:
            doc = json.loads((out / "result.json").read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{out}: no readable result.json ({exc})") from exc
        if doc.get("format_version") != RESULT_FORMAT_VERSION:
            raise ValueError(f"{out}/result.json: format_version {doc.get('format_version')!r} "
                             f"is not {RESULT_FORMAT_VERSION}")
        for k, f in doc.get("files", {}).items():
            p = out / f["name"]
            if not p.exists() or sha256_file(p) != f["sha256"]:
                raise ValueError(f"{p}: missing or modified (checksum of {k} does not match)")
        cls_g = gains_cls_for(doc["controller"])
        with np.load(out / "history.npz", allow_pickle=False) as z:
            history = {k: z[k] for k in z.files if k != "particle_cost"}

        def num(v: Any) -> float:  # inf/nan are stored as strings
            return float(v)

        return cls(controller=doc["controller"], optimizer=doc["optimizer"],
                   best_cost=num(doc["best_cost"]), best_x=np.asarray(doc["best_x"]),
                   best_gains=cls_g.load(out / "best_gains.json"), history=history,
                   evaluations=int(doc["evaluations"]), wall_time_s=num(doc["wall_time_s"]),
                   settings=doc.get("settings", {}), provenance=doc.get("provenance", {}),
                   extra=doc.get("extra", {}))


# ---------------------------------------------------------------------- plots
def _save_figure(fig: Any, path: str | os.PathLike) -> Path:
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return path


def plot_convergence(results: list[TuneResult], path: str | os.PathLike,
                     labels: list[str] | None = None, x_axis: str = "auto") -> Path:
    """Best cost vs iteration (one run: plus every particle's cost) or vs evaluations (several
    runs). Written atomically; returns the path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    single = len(results) == 1
    use_iter = x_axis == "iteration" or (x_axis == "auto" and single)
    for i, r in enumerate(results):
        h = r.history
        lab = labels[i] if labels else f"{r.optimizer} ({r.controller})"
        if use_iter:
            it = np.arange(1, r.iterations + 1)
            if single:
                try:
                    pc = r.particle_costs()
                    for j in range(pc.shape[1]):
                        ax.plot(it, pc[:, j], ".", color="0.75", ms=2,
                                label="particles" if j == 0 else None)
                except ValueError:
                    pass
            ax.plot(it, h["iter_best_cost"], "-", lw=2, label=f"{lab}: best")
            ax.set_xlabel("iteration")
        else:
            ax.plot(np.arange(1, len(h["best_so_far"]) + 1), h["best_so_far"], lw=1.5,
                    label=lab)
            ax.set_xlabel("evaluations")
    ax.set_yscale("log")
    ax.set_ylabel("cost (step tests, normalised)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("convergence")
    p = _save_figure(fig, path)
    plt.close(fig)
    return p


def plot_step_responses(objective: Any, gain_sets: dict[str, SMCGains | PIDGains],
                        path: str | os.PathLike) -> Path:
    """The paper's Figure 8: the responses of every step test for each named gain set.

    ``objective`` is a :class:`~quadsmc_gym.tune.objective.StepObjective`; the labels get
    the set's cost. Written atomically; returns the path.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = list(gain_sets)
    cls = type(next(iter(gain_sets.values())))
    flown = objective.fly(cls.stack(list(gain_sets.values())))
    objective.evaluations -= len(names)
    scores = objective.score(flown)
    k = len(objective.tests)
    fig, axes = plt.subplots(1, k, figsize=(3.6 * k, 3.2), squeeze=False)
    t = flown["t"]
    for j in range(k):
        ax = axes[0, j]
        axis = objective.tests[j]
        unit, scale = ("deg", 180.0 / math.pi) if axis == "yaw" else ("m", 1.0)
        sign = -1.0 if axis == "z" else 1.0  # altitude up
        ref = np.where(t >= flown["step_time"][j], flown["y1"][j], flown["y0"][j])
        ax.plot(t, sign * ref * scale, "k--", lw=1, label="reference")
        for i, nm in enumerate(names):
            ax.plot(t, sign * flown["y"][i, j] * scale, lw=1.4,
                    label=f"{nm}: {scores['test_cost'][i, j]:.3f}")
        ax.set_title(f"{'altitude' if axis == 'z' else axis} step")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{'altitude' if axis == 'z' else axis} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(", ".join(f"{nm}: cost {c:.3f}" for nm, c in zip(names, scores["cost"],
                                                                     strict=True)), fontsize=9)
    p = _save_figure(fig, path)
    plt.close(fig)
    return p
