"""Confidence intervals of the report: Student-t intervals of means and of paired ratios.

Every interval the report prints comes from here: a mean over seeds with its t-interval
(:func:`t_interval`), and a PID/SMC ratio as the geometric mean of per-seed paired ratios with the
t-interval of their logs taken back (:func:`ratio_interval`; a ratio is symmetric in log space:
2x and 0.5x are equally far from a tie).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["LEVEL", "band_side", "crash_side", "crash_text", "interval_side", "interval_text",
           "ratio_interval", "t_interval", "t_quantile"]

LEVEL = 0.95
"""The confidence level of every interval of the report."""


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile of Student's t with ``df`` degrees of freedom (``scipy.stats.t.ppf``,
    imported here: scipy.stats takes a noticeable time to import)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p = {p!r}; allowed: 0 < p < 1")
    if isinstance(df, bool) or not isinstance(df, (int, np.integer)) or df < 1:
        raise ValueError(f"df = {df!r}; allowed: an integer >= 1")
    from scipy import stats

    return float(stats.t.ppf(p, df))


def t_interval(x: Sequence[float], level: float = LEVEL) -> dict[str, float | int]:
    """Mean of ``x`` (n,) with its Student-t confidence interval: ``mean -+ t_{(1+level)/2,
    n-1} s / sqrt(n)`` (``s`` the sample standard deviation). Keys ``mean``, ``ci_low``,
    ``ci_high``, ``std``, ``n``; the interval (and ``std``) is NaN for n < 2, everything NaN
    for n = 0."""
    v = np.asarray(x, dtype=float).ravel()
    n = int(v.size)
    nan = float("nan")
    if n == 0:
        return {"mean": nan, "ci_low": nan, "ci_high": nan, "std": nan, "n": 0}
    mean = float(v.mean())
    if n < 2:
        return {"mean": mean, "ci_low": nan, "ci_high": nan, "std": nan, "n": 1}
    std = float(v.std(ddof=1))
    half = t_quantile(0.5 + level / 2.0, n - 1) * std / math.sqrt(n)
    return {"mean": mean, "ci_low": mean - half, "ci_high": mean + half, "std": std, "n": n}


def ratio_interval(ratios: Sequence[float], level: float = LEVEL) -> dict[str, float | int]:
    """Geometric mean of positive per-seed ratios (n,) with the t-interval of their logs, taken
    back: ``exp(mean(log r) -+ t s_log / sqrt(n))``. Keys ``geomean``, ``ci_low``,
    ``ci_high``, ``log_mean``, ``log_sd``, ``n`` (NaN where :func:`t_interval` has none)."""
    r = np.asarray(ratios, dtype=float).ravel()
    if not (np.isfinite(r) & (r > 0)).all():
        raise ValueError(f"ratios must be finite and > 0, got {r.tolist()}")
    t = t_interval(np.log(r), level)
    return {"geomean": math.exp(t["mean"]), "ci_low": math.exp(t["ci_low"]),
            "ci_high": math.exp(t["ci_high"]), "log_mean": t["mean"], "log_sd": t["std"],
            "n": t["n"]}


def interval_side(interval: Mapping[str, Any] | None, threshold: float = 1.0) -> str:
    """Where an interval (:func:`t_interval` or :func:`ratio_interval`) lies against
    ``threshold``: ``above`` (its low end above it), ``below`` (its high end below it),
    ``across`` (it contains the threshold: no difference shown) or ``open`` (no interval: fewer
    than two values, or none)."""
    if not interval or not (math.isfinite(interval["ci_low"])
                            and math.isfinite(interval["ci_high"])):
        return "open"
    if interval["ci_low"] > threshold:
        return "above"
    if interval["ci_high"] < threshold:
        return "below"
    return "across"


def interval_text(interval: Mapping[str, Any] | None, unit: str = "", nd: int = 2) -> str:
    """An interval as text: ``1.23x [0.98, 1.55]`` for a ratio (:func:`ratio_interval`, unit
    ``"x"`` implied), ``3.10 cm [2.80, 3.40]`` for a mean (:func:`t_interval` with ``unit=" cm"``);
    ``(1 seed)`` without an interval, ``n/a`` without a value."""
    if not interval:
        return "n/a"
    ratio = "geomean" in interval
    v = interval["geomean" if ratio else "mean"]
    if v is None or not math.isfinite(v):  # (None: a NaN read back from strict JSON)
        return "n/a"
    text = f"{v:.{nd}f}{'x' if ratio and not unit else unit}"
    lo, hi = interval["ci_low"], interval["ci_high"]
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{text} ({interval['n']} seed)" if interval["n"] == 1 else text
    return f"{text} [{lo:.{nd}f}, {hi:.{nd}f}]"


def band_side(interval: Mapping[str, Any] | None, low: float, high: float) -> str:
    """Where an interval lies against the band [``low``, ``high``]: ``inside`` (wholly in it),
    ``outside`` (wholly out of it), ``across`` (partly in it) or ``open`` (no interval)."""
    if not interval or not (math.isfinite(interval["ci_low"])
                            and math.isfinite(interval["ci_high"])):
        return "open"
    lo, hi = interval["ci_low"], interval["ci_high"]
    if low <= lo and hi <= high:
        return "inside"
    if hi < low or lo > high:
        return "outside"
    return "across"


def crash_side(interval: Mapping[str, Any] | None, crashed_pid: int, crashed_smc: int,
               threshold: float = 1.0) -> str:
    """:func:`interval_side` of a PID/SMC ratio, crashes counted: a crash is the worst result,
    so where the two controllers crashed in different numbers of seeds the one that crashed
    less is ahead whatever the survivors' ratio (``above``: the PID crashed more, the ratio is
    taken as infinite; ``below``: the SMC crashed more); with equal counts (none, or as many
    each) the survivors' interval decides."""
    if crashed_pid != crashed_smc:
        return "above" if crashed_pid > crashed_smc else "below"
    return interval_side(interval, threshold)


def crash_text(crashed_pid: int, crashed_smc: int, seeds: int, used: int | None = None) -> str:
    """The crash count that goes beside every ratio: ``crashed PID 0, SMC 3 of 10; ratio over
    the 7 seeds both flew``; ``used`` (the seeds in the ratio) is named only where it is not
    every seed and not none (then the ratio itself reads n/a)."""
    text = f"crashed PID {crashed_pid}, SMC {crashed_smc} of {seeds}"
    if used and used != seeds:
        text += f"; ratio over the {used} seed{'s' if used != 1 else ''} both flew"
    return text
