"""The paper figures' readability rules (issue 16): one legend per figure, outside the axes;
lengths in one unit (cm); labelled axes with units; per-motor PWM panels; normalised steps.

Short analytic flights stand in for the paper's MuJoCo logs; the figure functions are the same.
They fly the ``"ideal"`` world (the controllers' model): the step-response checks are that
plant's.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import pytest

import quadsmc_gym
from quadsmc_gym.control.factory import make_controller
from quadsmc_gym.flightlog import FlightLog
from quadsmc_gym.paper import figures


def _fly(env_id: str, controller: str = "smc", mixer: str = "improved",
         **kw: object) -> FlightLog:
    env = gym.make(env_id, backend="analytic", world="ideal", **kw)
    log = quadsmc_gym.rollout(env, make_controller(controller, mixer=mixer), seed=0)
    traj = env.unwrapped.trajectory
    phase = traj.phases[-1]
    log.meta.update(window=[phase.t_start, phase.t_end],
                    step_time=getattr(traj, "step_time", None))
    env.close()
    return log


AIR = {"takeoff": False, "landing": False}


@pytest.fixture(scope="module")
def hover_logs() -> dict[str, FlightLog]:
    return {c: _fly("quadsmc_gym/S500Hover-v1", c, trajectory_kwargs={**AIR, "hold_s": 3.0})
            for c in ("smc", "pid")}


@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> list[plt.Figure]:
    """The figures the functions draw, kept open instead of saved."""
    figs: list[plt.Figure] = []

    def keep(fig: plt.Figure, path: str | Path) -> Path:
        fig.canvas.draw()
        figs.append(fig)
        return Path(path)

    monkeypatch.setattr(figures, "_save", keep)
    yield figs
    for f in figs:
        plt.close(f)


def _one_figure_legend(fig: plt.Figure) -> list[str]:
    assert len(fig.legends) == 1, "expected one legend for the whole figure"
    assert all(ax.get_legend() is None for ax in fig.axes), "a legend inside an axes"
    return [t.get_text() for t in fig.legends[0].get_texts()]


def test_rolling_mean_known_answers() -> None:
    y = np.arange(10.0)
    np.testing.assert_allclose(figures.rolling_mean(y, 3)[1:-1], y[1:-1])  # linear: itself
    np.testing.assert_allclose(figures.rolling_mean(np.full((7, 2), 4.0), 4), 4.0)
    assert figures.rolling_mean(y, 3)[0] == 0.5  # the window shrinks at the ends
    z = y.copy()
    z[4] = np.nan
    assert figures.rolling_mean(z, 3)[4] == 4.0  # NaN skipped: mean of 3 and 5
    alt = np.tile([1.0, -1.0], 50)
    assert np.abs(figures.rolling_mean(alt, 2)[1:-1]).max() == 0.0  # a 2-tick toggle averages out


def test_tracking_one_length_unit_and_one_legend(hover_logs, captured) -> None:
    figures.tracking(hover_logs, "x.png", "hover")
    (fig,) = captured
    labels = [ax.get_ylabel() for ax in fig.axes] + [ax.get_xlabel() for ax in fig.axes]
    assert not [lab for lab in labels if "[m]" in lab], labels
    assert sum("[cm]" in lab for lab in labels) >= 5
    assert "[deg]" in " ".join(labels)
    assert set(_one_figure_legend(fig)) == {"reference", "SMC", "PID"}


def test_observer_estimates_one_legend_per_figure(hover_logs, captured) -> None:
    logs = {"nominal": hover_logs["smc"], "again": hover_logs["smc"]}
    figures.observer_estimates(logs, "x.png", "observer")
    (fig,) = captured
    assert _one_figure_legend(fig) == ["nominal", "again"]
    assert all(ax.get_ylabel().endswith(("[N]", "[N m]")) for ax in fig.axes)


def test_mixer_figure_has_a_panel_per_motor_and_mixer(captured) -> None:
    kw = {"trajectory_kwargs": {**AIR, "loops": 1}}
    simple = _fly("quadsmc_gym/S500Figure8-v1", mixer="simple", **kw)
    improved = _fly("quadsmc_gym/S500Figure8-v1", **kw)
    figures.mixer_comparison(simple, improved, "x.png", window_s=4.0)
    (fig,) = captured
    assert len(fig.axes) == 1 + 8  # the path and 4 motors x 2 mixers
    pwm_labels = [ax.get_ylabel() for ax in fig.axes if "PWM" in ax.get_ylabel()]
    assert len(pwm_labels) == 4 and all("[µs]" in lab for lab in pwm_labels)
    for ax in fig.axes[1:]:
        lo, hi = ax.get_xlim()
        assert hi - lo < 4.5  # a zoomed window, not the whole 20 s flight
    texts = _one_figure_legend(fig)
    assert any("rolling mean" in t for t in texts)


def test_step_responses_normalised_with_units(captured) -> None:
    kw = {"trajectory_kwargs": {**AIR, "hold_s": 3.0}}
    logs = {a: _fly("quadsmc_gym/S500Step-v1", axis=a, **kw) for a in ("x", "y", "z", "yaw")}
    figures.step_responses(logs, logs, "x.png", "steps")
    (fig,) = captured
    assert fig.axes[0].get_ylabel() == "response / step size [-]"
    assert [ax.get_title() for ax in fig.axes] == [
        "X step (+0.50 m north)", "Y step (+0.50 m east)", "Z step (+0.30 m up)",
        "yaw step (+90 deg)"]
    for ax in fig.axes:
        after = next(ln for ln in ax.get_lines() if ln.get_label() == "after PSO")
        assert abs(after.get_ydata()[-1] - 1.0) < 0.1  # settled at the new set-point
        assert after.get_ydata()[0] == pytest.approx(0.0, abs=0.05)
    assert "settling band (±5%)" in _one_figure_legend(fig)
