"""The flight task (quadsmc_gym/task.py): the one crash rule, the reward terms, the observation
bounds, checked on hand-built states whose answers follow from the rule's definition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc_gym.contracts import State
from quadsmc_gym.task import (
    AIRBORNE_REF_M,
    FLOOR_MARGIN_M,
    REASONS,
    REF_HIGH,
    STATE_HIGH,
    TERMS,
    WALL_MARGIN_M,
    FlightTask,
    RewardWeights,
)
from quadsmc_gym.vehicle import S500
from quadsmc_gym.world.chamber import CHAMBER

TASK = FlightTask(S500)
HALF_X, HALF_Y = (float(h) for h in CHAMBER.half_extents)


def _state(pos, euler=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), motors=0.3) -> State:
    p = np.atleast_2d(np.asarray(pos, dtype=float))
    n = p.shape[0]
    e = np.broadcast_to(np.asarray(euler, dtype=float), (n, 3)).copy()
    v = np.broadcast_to(np.asarray(vel, dtype=float), (n, 3)).copy()
    return State(t=0.0, pos=p, vel=v, euler=e, rates=np.zeros((n, 3)),
                 motors=np.full((n, 4), motors))


def _rows(n: int, pos=(0.0, 0.0, -1.0), yaw: float = 0.0) -> np.ndarray:
    r = np.zeros((n, 12))
    r[:, 0:3] = pos
    r[:, 9] = yaw
    return r


def _reason(state: State, rows: np.ndarray | None = None) -> list[str]:
    rows = _rows(state.pos.shape[0]) if rows is None else rows
    code, _ = TASK.outcome(state, rows, np.full((state.pos.shape[0], 4), 0.3))
    return [REASONS[int(c)] for c in code]


def test_no_crash_at_the_hover_point():
    assert _reason(_state([0.0, 0.0, -1.0])) == [""]


def test_tilt_beyond_the_limit_is_a_crash_on_roll_and_on_pitch_not_on_yaw():
    lim = math.radians(60.0)
    eps = 1e-6
    cases = [(lim - eps, 0, 0), (lim + eps, 0, 0), (0, -(lim + eps), 0), (0, 0, 3.0)]
    got = [_reason(_state([0.0, 0.0, -1.0], euler=e))[0] for e in cases]
    assert got == ["", "tilt", "tilt", ""]


@pytest.mark.parametrize("axis, sign", [(0, 1), (0, -1), (1, 1), (1, -1)])
def test_a_wall_within_the_margin_is_a_crash(axis, sign):
    half = HALF_X if axis == 0 else HALF_Y
    inside = np.array([0.0, 0.0, -1.0])
    inside[axis] = sign * (half - WALL_MARGIN_M + 1e-3)
    outside = inside.copy()
    outside[axis] = sign * (half - WALL_MARGIN_M - 1e-3)
    assert _reason(_state(inside)) == ["wall"]
    assert _reason(_state(outside)) == [""]


def test_the_ceiling_is_a_wall_and_the_floor_only_while_the_reference_flies():
    top = -(CHAMBER.height - WALL_MARGIN_M + 1e-3)
    assert _reason(_state([0.0, 0.0, top])) == ["wall"]
    landed = -(S500.cm_height_landed + FLOOR_MARGIN_M) + 1e-3   # within 2 cm of landed
    flying_ref = _rows(1, pos=(0.0, 0.0, -(AIRBORNE_REF_M + 0.01)))
    ground_ref = _rows(1, pos=(0.0, 0.0, -(AIRBORNE_REF_M - 0.01)))
    assert _reason(_state([0.0, 0.0, landed]), flying_ref) == ["floor"]
    assert _reason(_state([0.0, 0.0, landed]), ground_ref) == [""]


def test_nan_wins_over_every_other_reason_and_rows_are_independent():
    st = _state([[0.0, 0.0, -1.0], [HALF_X, 0.0, -1.0], [0.0, 0.0, -1.0]],
                euler=(1.5, 0.0, 0.0))
    st.vel[2, 1] = np.nan
    assert _reason(st) == ["tilt", "tilt", "unstable"]
    st.euler[:] = 0.0
    assert _reason(st) == ["", "wall", "unstable"]


def test_reward_terms_are_the_documented_formulas():
    w = RewardWeights(position=2.0, attitude=0.5, effort=3.0, crash=7.0)
    task = FlightTask(S500, w)
    st = _state([0.3, -0.4, -1.0], euler=(0.1, -0.2, 3.0))
    rows = _rows(1, yaw=-3.0)
    cmd = np.array([[0.5, 0.1, 0.3, np.nan]])
    code, terms = task.outcome(st, rows, cmd)
    hv = S500.hover_throttle
    yaw_err = (3.0 - (-3.0) + math.pi) % (2 * math.pi) - math.pi    # wrapped: 6 - 2 pi
    assert code[0] == 0
    assert terms[0, TERMS.index("position")] == pytest.approx(-2.0 * 0.5, rel=1e-15)
    assert terms[0, TERMS.index("attitude")] == pytest.approx(
        -0.5 * math.sqrt(0.1 ** 2 + 0.2 ** 2 + yaw_err ** 2), rel=1e-15)
    assert terms[0, TERMS.index("effort")] == pytest.approx(
        -3.0 * ((0.5 - hv) ** 2 + (0.1 - hv) ** 2 + (0.3 - hv) ** 2 + hv ** 2), rel=1e-15)
    assert terms[0, TERMS.index("crash")] == 0.0
    code, terms = task.outcome(_state([0.0, 0.0, -1.0], euler=(1.2, 0, 0)), rows, cmd)
    assert REASONS[int(code[0])] == "tilt" and terms[0, 3] == -7.0


def test_a_lost_vehicle_counts_as_on_the_reference_and_level():
    st = _state([np.nan, 0.0, -1.0], euler=(0.3, 0.3, 0.3))
    code, terms = TASK.outcome(st, _rows(1, pos=(0.2, 0.1, -1.0)), np.full((1, 4), 0.3))
    assert REASONS[int(code[0])] == "unstable"
    assert terms[0, 0] == 0.0 and terms[0, 1] == 0.0


def test_observation_is_clipped_to_the_bounds_and_nan_is_zero():
    st = _state([[100.0, -100.0, np.nan]], euler=(4.0, -4.0, 0.1), vel=(50.0, 0.0, 0.0),
                motors=np.nan)
    rows = _rows(1, pos=(0.0, 0.0, -1.0))
    rows[0, 11] = 1e6
    state, ref, mot = TASK.observation(st, rows)
    assert state[0, 0] == STATE_HIGH[0] and state[0, 1] == -STATE_HIGH[1]
    assert state[0, 2] == 0.0 and state[0, 3] == STATE_HIGH[3]
    assert state[0, 6] == math.pi and state[0, 7] == -math.pi and state[0, 8] == 0.1
    assert ref[0, 11] == REF_HIGH[11] and ref[0, 2] == -1.0
    np.testing.assert_array_equal(mot, np.zeros((1, 4)))


def test_bad_task_arguments_are_refused():
    with pytest.raises(ValueError, match="tilt_limit"):
        FlightTask(S500, tilt_limit=2.0)
    with pytest.raises(ValueError, match="wall_margin"):
        FlightTask(S500, wall_margin=-0.1)
    with pytest.raises(ValueError, match=r"RewardWeights\.crash"):
        RewardWeights(crash=float("nan"))


def test_one_crash_rule_for_the_envs_and_the_tuning_flights():
    """The env's task (default arguments) and the tuning flights' task are the same rule."""
    from quadsmc_gym.envs.flight import flight_setup

    env_task = flight_setup().make_task()
    assert env_task.cfg.tobytes() == FlightTask(S500).cfg.tobytes()
