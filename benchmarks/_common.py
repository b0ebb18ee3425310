"""Helpers shared by the benchmark scripts: the machine description, which checkout of the
package ran, and the first-call (numba compile) timing. The scripts run as
``python benchmarks/<name>.py``, so this module is imported from the script's own folder."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any


def machine() -> dict[str, Any]:
    """This machine and the software versions: platform, CPU model, cores, load average,
    Python, numpy, numba, MuJoCo, Gymnasium."""
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
    }
    for pkg in ("numpy", "numba", "mujoco", "gymnasium"):
        try:
            info[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:  # pragma: no cover
            info[pkg] = None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    if hasattr(os, "getloadavg"):
        info["load_average_1_5_15"] = [round(x, 2) for x in os.getloadavg()]
    return info


def package_info() -> dict[str, Any]:
    """Which quadsmc_gym ran: its folder, version and, in a git checkout, the commit (a script
    run with ``PYTHONPATH=/path/to/checkout`` times that checkout, not the installed one)."""
    import quadsmc_gym

    root = Path(quadsmc_gym.__file__).resolve().parent
    info: dict[str, Any] = {"path": str(root),
                            "version": getattr(quadsmc_gym, "__version__", None)}
    try:
        proc = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        if proc.returncode == 0:
            info["git_commit"] = proc.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    info["numba_disable_jit"] = os.environ.get("NUMBA_DISABLE_JIT", "0")
    return info


def first_call_times(snippet: str) -> dict[str, Any]:
    """Run ``snippet`` (Python code printing two numbers: import seconds, first-use seconds) in
    a fresh process twice over one temporary numba cache: with it empty (the first-call compile
    time) and with the cache the first run wrote."""
    res: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for key in ("cold_cache", "warm_cache"):
            proc = subprocess.run([sys.executable, "-c", snippet], env=env, text=True,
                                  capture_output=True, check=True)
            imp, first = (float(v) for v in proc.stdout.split())
            res[key] = {"import_s": round(imp, 3), "first_use_s": round(first, 3)}
    return res
