"""Every benchmark runs (tiny sizes, --quick) and writes valid JSON with its expected keys.

Speed is never asserted here: it lives in the benchmarks' JSON, not in tests.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = sorted((ROOT / "benchmarks").glob("bench_*.py"))

# per script: top-level keys, and the keys of one row of each listed section
COMMON = {"benchmark", "quick", "machine", "package"}
MACHINE = {"platform", "cpu_count", "python", "numpy", "numba", "mujoco"}
EXPECTED: dict[str, dict[str, Any]] = {
    "bench_analytic_plant": {"keys": {"plant", "results"},
                             "rows": {"results": {"config", "n", "vehicle_ticks_per_s_best"}}},
    "bench_lab_world": {"keys": {"cases"}},
    "bench_control": {"keys": {"rows"},
                      "rows": {"rows": {"controller", "n", "act_us_per_tick"}}},
    "bench_mujoco_plant": {"keys": {"scene", "results"},
                           "rows": {"results": {"kind", "n", "ticks_per_s"}}},
    "bench_pso": {"keys": {"paper_size", "results"},
                  "rows": {"results": {"controller", "plant", "wall_s", "paper_size_wall_s"}}},
    "bench_rollout": {"keys": {"rows", "ratios", "replay", "memory", "episode_ticks"}},
    "bench_scaling": {"keys": {"closed_loop", "particles"},
                      "rows": {"closed_loop": {"plant", "n"}}},
    "bench_vector_env": {"keys": {"rows"},
                         "rows": {"rows": {"kind", "backend", "num_envs"}}},
    "bench_world": {"keys": {"first_call", "results"},
                    "rows": {"results": {"component", "n", "us_per_call_best"}}},
}
ROLLOUT_ROWS = {"raw_mj_step_loop", "mujoco_rollout", "rollout_smc", "rollout_pid",
                "step_act_smc", "step_act_pid"}
ROW_KEYS = {"ticks", "us_per_tick_rounds", "us_per_tick_median", "us_per_tick_best",
            "ticks_per_s_best", "x_real_time_best"}


def test_every_script_has_expectations():
    assert {p.stem for p in BENCH} == set(EXPECTED)


def _run(script: Path, out: Path) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    proc = subprocess.run([sys.executable, str(script), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = out.read_text()
    assert "NaN" not in text and "Infinity" not in text
    return json.loads(text)


@pytest.mark.slow  # each benchmark script run in its own interpreter
@pytest.mark.parametrize("script", BENCH, ids=[p.stem for p in BENCH])
def test_benchmark_quick_run_writes_json(script, tmp_path):
    data = _run(script, tmp_path / "result.json")
    want = EXPECTED[script.stem]
    missing = (COMMON | want["keys"]) - set(data)
    assert not missing, f"{script.stem}: missing keys {sorted(missing)}"
    assert data["quick"] is True
    assert MACHINE <= set(data["machine"]), sorted(MACHINE - set(data["machine"]))
    assert Path(data["package"]["path"]).resolve() == (ROOT / "quadsmc_gym").resolve()
    for section, keys in want.get("rows", {}).items():
        rows = data[section]
        assert rows, f"{script.stem}: empty {section}"
        for row in rows:
            assert keys <= set(row), f"{script.stem}.{section}: missing {keys - set(row)}"
    if script.stem in EXTRA_CHECKS:
        EXTRA_CHECKS[script.stem](data)


def _check_rollout(data: dict[str, Any]) -> None:
    """bench_rollout: the six rows, each with its per-round times, and the ratios."""
    assert set(data["rows"]) == ROLLOUT_ROWS
    for name, row in data["rows"].items():
        assert ROW_KEYS <= set(row), (name, ROW_KEYS - set(row))
        assert row["ticks"] > 0 and row["us_per_tick_best"] > 0
        assert row["us_per_tick_best"] <= row["us_per_tick_median"]
    assert set(data["ratios"]) == ROLLOUT_ROWS - {"raw_mj_step_loop"}
    for name in ("rollout_smc", "step_act_smc"):
        assert {"over_raw_mj_step_loop_best", "over_mujoco_rollout_best"} <= \
            set(data["ratios"][name])
    assert "peak_rss_MiB" in data["memory"], data["memory"]


EXTRA_CHECKS = {"bench_rollout": _check_rollout}
