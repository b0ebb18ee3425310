"""ESC and motor model shared by both plants: a 400 Hz PWM latch, then a first-order lag.

The flight controller issues a command every control tick (250 Hz). The ESC latches the newest
command at each PWM edge (every 1 / pwm_rate_hz s), so a command reaches the motor 0-2.5 ms after
it is issued. The motor factor then follows the latched value with time constant ``tau``:
``u(t + h) = u(t) + (latched - u(t)) alpha`` with ``alpha = 1 - exp(-h / tau)`` (exact for a
held input over a substep of ``h`` s).

Both plants call the compiled functions here once per physics substep, from inside their own
compiled tick (:func:`pwm_latch_new`, :func:`motor_substep`, :func:`motor_end_tick`), so their
motor dynamics are the same code. Times are each vehicle's episode time: the latch's phase (PWM
edges every 2.5 ms against 4 ms ticks) restarts with the vehicle.

Per-vehicle state and parameters travel as one record per vehicle (:data:`MOTOR_DTYPE`):
``u`` the motor factors (4,), ``held`` the command the latch holds until its next edge (4,),
``alpha`` the lag's step factor for the plant's substep.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.jit import inline, njit

__all__ = ["EDGE_EPS", "MOTOR_DTYPE", "MotorModel", "motor_command_ok", "motor_end_tick",
           "motor_substep", "motor_tick", "pwm_latch_new"]

EDGE_EPS = 1e-9
"""s: a substep that starts on a PWM edge sees that edge."""

MOTOR_DTYPE = np.dtype([
    ("u", np.float64, (4,)),     # motor factors applied, [0, 1], PX4 quad-x order
    ("held", np.float64, (4,)),  # command held by the latch (the previous tick's), [0, 1]
    ("alpha", np.float64),       # lag step factor 1 - exp(-physics_dt / tau), dimensionless
], align=True)
"""One vehicle's ESC + motor record."""


@inline
def pwm_latch_new(t_tick: float, t_sub: float, period: float) -> bool:
    """True when the ESC holds the command issued at ``t_tick`` (s) by ``t_sub`` (s): a PWM edge
    (every ``period`` s; 0 latches every substep) lies in ``[t_tick, t_sub]``."""
    if period == 0.0:
        return True
    return math.floor((t_sub + EDGE_EPS) / period) * period >= t_tick - EDGE_EPS


@inline
def motor_substep(mot: np.ndarray, i: int, cmd: np.ndarray, new: bool) -> None:
    """Advance vehicle i's motor factors ``mot[i].u`` over one substep toward the latched
    command: ``cmd[i]`` (N, 4) when ``new``, else the held one."""
    r = mot[i]
    alpha = r.alpha
    for j in range(4):
        tgt = cmd[i, j] if new else r.held[j]
        r.u[j] = r.u[j] + (tgt - r.u[j]) * alpha


@inline
def motor_end_tick(mot: np.ndarray, i: int, cmd: np.ndarray) -> None:
    """The latch holds the finished tick's command ``cmd[i]`` until its next edge."""
    r = mot[i]
    for j in range(4):
        r.held[j] = cmd[i, j]


@njit
def motor_tick(mot: np.ndarray, cmd: np.ndarray, t_tick: np.ndarray, h: float, nsub: int,
               period: float, out: np.ndarray) -> None:
    """One control tick of the motors alone (what both plants do inside their tick).

    Args:
        mot: (N,) :data:`MOTOR_DTYPE` records, updated in place.
        cmd: (N, 4) commands issued at the tick start.
        t_tick: (N,) each vehicle's episode time at the tick start, s.
        h: substep, s; nsub: substeps per tick; period: PWM period, s (0: no latch).
        out: (nsub, N, 4) the motor factors after each substep.
    """
    for i in range(cmd.shape[0]):
        for k in range(nsub):
            motor_substep(mot, i, cmd, pwm_latch_new(t_tick[i], t_tick[i] + k * h, period))
            for j in range(4):
                out[k, i, j] = mot[i].u[j]
        motor_end_tick(mot, i, cmd)


@njit
def motor_command_ok(cmd: np.ndarray) -> bool:
    """True when every entry of ``cmd`` (N, 4) lies in [0, 1] (so clipping is the identity);
    False on any NaN or entry outside (the caller then runs the full check, which raises or
    clips)."""
    for i in range(cmd.shape[0]):
        for j in range(4):
            c = cmd[i, j]
            if not (c >= 0.0 and c <= 1.0):
                return False
    return True


class MotorModel:
    """The (N,) motor records of a plant, with their construction and reset.

    Args:
        n: number of vehicles.
        tau: motor time constant, s, scalar or (N,).
        pwm_rate_hz: ESC latch rate, Hz; None or 0 latches every substep (no latch delay).
        physics_dt: the plant's substep, s (fixes the lag's step factor).

    Attributes:
        rec: (N,) :data:`MOTOR_DTYPE` records (what the compiled ticks read and write).
        tau: (N,) time constants, s; pwm_period: s (0: no latch); physics_dt: s.
    """

    def __init__(self, n: int, tau: float | np.ndarray, pwm_rate_hz: float | None,
                 physics_dt: float = 0.002) -> None:
        self.n = int(n)
        if pwm_rate_hz is not None and pwm_rate_hz < 0:
            raise ValueError(f"pwm_rate_hz must be >= 0 or None, got {pwm_rate_hz}")
        self.pwm_period = 1.0 / pwm_rate_hz if pwm_rate_hz else 0.0
        self.physics_dt = float(physics_dt)
        self.rec = np.zeros(self.n, dtype=MOTOR_DTYPE)
        self.set_tau(tau)

    def set_tau(self, tau: float | np.ndarray) -> None:
        """New time constants (scalar or (N,), s); the lag factor follows."""
        t = np.broadcast_to(np.asarray(tau, dtype=float), (self.n,)).copy()
        if (t <= 0).any() or not np.isfinite(t).all():
            raise ValueError(f"motor time constant must be finite and > 0, got {t}")
        self.tau = t
        self.rec["alpha"] = -np.expm1(-self.physics_dt / t)

    @property
    def u(self) -> np.ndarray:
        """Motor factors (N, 4) (a view of the records)."""
        return self.rec["u"]

    def reset(self, u0: np.ndarray, ids: np.ndarray | None = None) -> None:
        """Set the motor factors and the held command to ``u0``: (N, 4) for all rows, or
        (len(ids), 4) for rows ``ids`` only."""
        rows = slice(None) if ids is None else np.asarray(ids, dtype=np.intp).reshape(-1)
        v = np.asarray(u0, dtype=float).reshape(-1, 4)
        self.rec["u"][rows] = v
        self.rec["held"][rows] = v

    def tick(self, cmd: np.ndarray, t_tick: np.ndarray, nsub: int) -> np.ndarray:
        """Run one tick of ``nsub`` substeps from episode times ``t_tick`` (N,) s with commands
        ``cmd`` (N, 4); return the motor factors after each substep (nsub, N, 4)."""
        out = np.empty((nsub, self.n, 4))
        motor_tick(self.rec, np.ascontiguousarray(cmd, dtype=float),
                   np.broadcast_to(np.asarray(t_tick, dtype=float), (self.n,)).copy(),
                   self.physics_dt, int(nsub), self.pwm_period, out)
        return out
