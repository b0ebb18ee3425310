"""The state estimate the controller sees: truth + bias + VIO/IMU-like noise, a 30 Hz low-pass,
latency.

The paper's vehicle estimates its state with PX4's EKF from a visual-inertial odometry (VIO)
system and three IMUs, "with a cutoff frequency of 30 Hz for the IMU/GYRO sensor" (sections 1
and 4.1), at the 250 Hz control rate. :class:`SensorModel` reproduces the effect of that chain on
what the controller reads, not its internals. Per call (once per control tick, ``sample_hz``):

1. bias and noise: the constant ``euler_bias`` on the Euler angles, white Gaussian noise on
   every channel, plus a slow position drift (a first-order Gauss-Markov bias, the VIO drift);
2. low-pass: a second-order Butterworth filter at ``cutoff_hz`` sampled at ``sample_hz`` (the
   bilinear transform with pre-warping, -3 dB exactly at the cutoff: the form of PX4's
   ``LowPassFilter2p`` behind ``IMU_GYRO_CUTOFF``) on the channels in ``filtered``; by default the
   body rates (the gyro path the paper names), the velocity (integrated accelerometer, whose
   ``IMU_ACCEL_CUTOFF`` is also 30 Hz) and the Euler angles (integrated gyro). The position is not
   filtered (the VIO fix enters the EKF unfiltered). Angles are unwrapped before filtering and
   wrapped back to [-pi, pi] after. The filter starts in steady state at the first sample (no
   start-up transient);
3. latency: the estimate is delayed by ``latency_ticks`` control ticks, its position (the VIO
   part) by ``vio_latency_ticks`` more (one ring buffer; until a channel's delay has filled, the
   oldest estimate is repeated).

Estimate errors beyond noise (both 0 by default, in every preset and scenario; the lab world of
:mod:`quadsmc_gym.world.lab` sets them through its ``estimate_config``):

* ``euler_bias``: a constant (roll, pitch, yaw) bias, rad, added to the measured ZYX Euler angles
  before the low-pass and the latency -- fixed in the body (``bias_frame="body"``, a mounting
  misalignment of the IMU) or in the world's level (``"level"``, an error of the estimate's
  gravity reference: the roll/pitch bias is turned by the heading each tick): the estimate is
  truth + bias + noise (the filter's DC gain is 1, so it passes the bias whole; the
  bias is not noise, so ``noise_scale`` and :meth:`SensorConfig.scaled` leave it alone). The
  lab world derives it from the paper's nominal-hover observer readings (X +0.75 N, Y -0.2 N:
  ``d = T_model sin(bias)`` with the model's hover thrust: 0.077 rad pitch, 0.021 rad roll on the
  S500). The configuration's bias is every vehicle's default; ``reset(..., euler_bias=...)``
  gives the reset rows their own (the domain randomisation draws one per vehicle around the
  world's, :mod:`quadsmc_gym.world.randomization`);
* ``vio_latency_ticks``: an extra delay of the position only, control ticks, so it lags
  ``latency_ticks + vio_latency_ticks`` while the velocity, Euler angles and body rates lag
  ``latency_ticks``: PX4's EKF fuses the late VIO fix at its own time stamp and carries the
  velocity forward with the IMU, so what reaches the controller late is the position's
  correction (a 32 ms delay on the velocity too would be an EKF that ignores the time stamp,
  and it makes the paper's SMC hit a wall within 6 s). The lab world sets the VIO latency of a
  RealSense T265 fused by PX4's EKF, 32 ms = 8 ticks at 250 Hz.

Default noise levels (:data:`VIO_IMU`, per 250 Hz sample, before filtering; 1 sigma per axis):

* position 3 mm white + 5 mm drift with a 10 s correlation time: the jitter and slow drift of a
  VIO pose (e.g. Intel RealSense T265: millimetre jitter at rest, drift about 1 % of the distance
  travelled) fused by the EKF;
* velocity 0.02 m/s: an EKF velocity from VIO + accelerometer;
* attitude 0.2 deg (0.0035 rad): typical EKF roll/pitch/yaw accuracy of a PX4 vehicle with
  external vision yaw (0.1-0.5 deg);
* gyro 0.02 rad/s (1.1 deg/s): an MPU/ICM-class MEMS gyro with the frame's motor vibration (the
  noise density alone, about 0.005 deg/s/sqrt(Hz), would be 0.06 deg/s).

The 30 Hz two-pole filter passes 0.50 of white noise sampled at 250 Hz
(:meth:`SensorModel.noise_gain`), so the controller reads 0.010 m/s, 0.10 deg and 0.58 deg/s rms
on the filtered channels, and 5.8 mm on the position (tests/test_world_sensors.py).

Randomness and resets: every vehicle draws its noise from its own counter-based stream
(:class:`~quadsmc_gym.random_streams.VehicleStreams`), so its estimate does not depend on the
batch it sits in; ``reset(n, seed, ids=...)`` restarts only rows ``ids`` (their streams, drift,
filter, angle unwrapping and latency buffer start afresh at their next measurement), which the
vector env's autoreset uses.

The latency default is one tick (4 ms) for the estimator-to-controller hand-over; the 30 Hz
filter adds its own group delay (about 7 ms at low frequency). The motor factors (the measured
``u_r`` of A30) pass through unchanged: the flight controller knows what it commanded. The
estimate's ``payload_pos`` / ``payload_vel`` are None: no sensor sees the payload; truth stays
with the caller (the plant's ``state``) for metrics.

Implementation: one tick of the model is written once, as the compiled :func:`sensor_measure`
(one vehicle at a time; the configuration as one :data:`SENSOR_RECORD`, each vehicle's noise
scale, attitude bias, noise stream, drift, filter, unwrapping and ring position as one
:data:`SENSOR_STATE` record);
:meth:`SensorModel.measure` is one call of it. The ring holds the last
``latency_ticks + vio_latency_ticks + 1`` estimates of each vehicle (96 bytes each, so no upper
bound on the delays is needed); each channel reads the slot its own delay back. The estimate's
four channels are views of one (4, N, 3) block (pos, vel, euler, rates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from quadsmc_gym.contracts import State
from quadsmc_gym.jit import Kernel, inline, njit
from quadsmc_gym.random_streams import VehicleStreams, normals
from quadsmc_gym.validation import (
    ArgumentTypeError,
    choice,
    finite_float,
    finite_vector,
    positive_int,
)
from quadsmc_gym.world.wind import check_ids

__all__ = ["BIAS_FRAMES", "CHANNELS", "IDEAL", "MAX_EULER_BIAS", "SENSOR_RECORD", "SENSOR_STATE",
           "VIO_IMU", "SensorConfig", "SensorModel", "butterworth2", "sensor_measure"]

CHANNELS = ("pos", "vel", "euler", "rates")

BIAS_FRAMES = ("body", "level")
"""Where :attr:`SensorConfig.euler_bias` is fixed: the airframe or the world's level."""
MAX_EULER_BIAS = 0.2
"""Largest ``|SensorConfig.euler_bias|`` per axis, rad (11.5 deg: far beyond a mounting error, so
a value in degrees is refused)."""


def butterworth2(cutoff_hz: float, sample_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Second-order Butterworth low-pass, bilinear with pre-warping: (b (3,), a (3,)), a[0] = 1."""
    if not (0.0 < cutoff_hz < 0.5 * sample_hz):
        raise ValueError(f"cutoff_hz = {cutoff_hz!r} must be in (0, sample_hz / 2 = "
                         f"{0.5 * sample_hz})")
    k = math.tan(math.pi * cutoff_hz / sample_hz)
    s2 = math.sqrt(2.0)
    norm = 1.0 / (1.0 + s2 * k + k * k)
    b0 = k * k * norm
    b = np.array([b0, 2.0 * b0, b0])
    a = np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - s2 * k + k * k) * norm])
    return b, a


@dataclass(frozen=True)
class SensorConfig:
    """Noise, filter and latency of the state estimate (see the module docstring).

    Attributes:
        pos_std: white position noise, m.
        pos_drift_std: stationary std of the position drift, m.
        pos_drift_tau: correlation time of the position drift, s.
        vel_std: velocity noise, m/s.
        euler_std: Euler-angle noise, rad.
        rates_std: body-rate (gyro) noise, rad/s.
        cutoff_hz: low-pass cutoff, Hz, or None for no filter (paper: 30 Hz).
        sample_hz: rate of :meth:`SensorModel.measure` calls, Hz (the 250 Hz control rate).
        filtered: channels passed through the low-pass, a subset of ``CHANNELS``.
        latency_ticks: delay of the estimate, control ticks (>= 0).
        euler_bias: constant (roll, pitch, yaw) bias added to the measured Euler angles before
            the low-pass and the latency, rad, each ``|b| <= 0.2`` (default 0: none; the lab
            world's attitude bias). Not scaled by :meth:`scaled` or ``noise_scale``.
        vio_latency_ticks: extra delay of the position (the VIO part), control ticks (>= 0),
            on top of ``latency_ticks`` (default 0; the lab world: 8 = 32 ms).
        bias_frame: where the roll and pitch bias is fixed (:data:`BIAS_FRAMES`): ``"body"``
            (default), a mounting misalignment, added to the measured roll and pitch as it is,
            so the tilt it causes turns with the heading; ``"level"``, an error of the
            estimate's level reference fixed in the world (the VIO's gravity alignment, or a
            steady room flow read as a tilt): ``euler_bias[:2]`` is the (roll, pitch) bias at
            heading 0 and is turned into the heading frame by the true yaw each tick, so the
            horizontal force it causes keeps its world direction. The lab world uses
            ``"level"`` (:class:`~quadsmc_gym.world.lab.EstimateErrors`).
    """

    pos_std: float = 0.003
    pos_drift_std: float = 0.005
    pos_drift_tau: float = 10.0
    vel_std: float = 0.02
    euler_std: float = math.radians(0.2)
    rates_std: float = 0.02
    cutoff_hz: float | None = 30.0
    sample_hz: float = 250.0
    filtered: tuple[str, ...] = ("vel", "euler", "rates")
    latency_ticks: int = 1
    euler_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vio_latency_ticks: int = 0
    bias_frame: str = "body"

    def __post_init__(self) -> None:
        for k in ("pos_std", "pos_drift_std", "vel_std", "euler_std", "rates_std"):
            object.__setattr__(self, k, finite_float(f"SensorConfig.{k}", getattr(self, k), 0.0))
        for k in ("pos_drift_tau", "sample_hz"):
            object.__setattr__(self, k, finite_float(f"SensorConfig.{k}", getattr(self, k), 0.0,
                                                     low_open=True))
        if self.cutoff_hz is not None:
            object.__setattr__(self, "cutoff_hz", finite_float("SensorConfig.cutoff_hz",
                                                               self.cutoff_hz, 0.0, low_open=True))
            butterworth2(self.cutoff_hz, self.sample_hz)  # validates the range
        if isinstance(self.filtered, str) or not isinstance(self.filtered, (tuple, list)):
            raise ArgumentTypeError(f"SensorConfig.filtered = {self.filtered!r}; allowed: a tuple "
                                    f"of channel names ({', '.join(CHANNELS)})")
        bad = [c for c in self.filtered if c not in CHANNELS]
        if bad:
            raise ValueError(f"SensorConfig.filtered has unknown channels {bad}; allowed: "
                             f"{', '.join(CHANNELS)}")
        object.__setattr__(self, "filtered", tuple(self.filtered))
        object.__setattr__(self, "latency_ticks",
                           positive_int("SensorConfig.latency_ticks", self.latency_ticks, 0))
        bias = finite_vector("SensorConfig.euler_bias", self.euler_bias, (3,), -MAX_EULER_BIAS,
                             MAX_EULER_BIAS)
        object.__setattr__(self, "euler_bias", tuple(float(b) for b in bias))
        object.__setattr__(self, "vio_latency_ticks", positive_int(
            "SensorConfig.vio_latency_ticks", self.vio_latency_ticks, 0))
        choice("SensorConfig.bias_frame", self.bias_frame, BIAS_FRAMES)

    def scaled(self, factor: float) -> SensorConfig:
        """The same configuration with every noise level multiplied by ``factor`` (>= 0); the
        bias and the latencies are kept."""
        if not (math.isfinite(factor) and factor >= 0):
            raise ValueError(f"noise scale factor = {factor!r} must be finite and >= 0")
        return replace(self, pos_std=self.pos_std * factor,
                       pos_drift_std=self.pos_drift_std * factor, vel_std=self.vel_std * factor,
                       euler_std=self.euler_std * factor, rates_std=self.rates_std * factor)

    @property
    def is_ideal(self) -> bool:
        """True when the estimate equals the truth (no noise, no bias, no filter, no latency)."""
        return (self.pos_std == self.pos_drift_std == self.vel_std == self.euler_std
                == self.rates_std == 0.0 and (self.cutoff_hz is None or not self.filtered)
                and self.latency_ticks == 0 and self.vio_latency_ticks == 0
                and not any(self.euler_bias))

    @property
    def channel_delays(self) -> tuple[int, int, int, int]:
        """Delay of each of ``CHANNELS`` (pos, vel, euler, rates), control ticks."""
        vio = self.latency_ticks + self.vio_latency_ticks
        return (vio, self.latency_ticks, self.latency_ticks, self.latency_ticks)


VIO_IMU = SensorConfig()
"""The default estimate: VIO + IMU noise, 30 Hz filter, one tick of latency."""

IDEAL = SensorConfig(pos_std=0.0, pos_drift_std=0.0, vel_std=0.0, euler_std=0.0, rates_std=0.0,
                     cutoff_hz=None, filtered=(), latency_ticks=0)
"""Perfect state knowledge: the estimate is the truth."""


_F64 = np.dtype(np.float64)

SENSOR_RECORD = np.dtype([
    ("drift_a", np.float64),       # drift's AR(1) factor per tick, exp(-1 / (f_s tau))
    ("drift_c", np.float64),       # drift's innovation std, sqrt(1 - a^2) pos_drift_std, m
    ("b", np.float64, (3,)),       # biquad numerator
    ("a", np.float64, (3,)),       # biquad denominator, a[0] = 1
    ("has_drift", np.bool_),
    ("n_noise", np.int64),         # white-noise channels, in the order of their draws
    ("noise_col", np.int64, (4,)),  # their first column in (pos, vel, euler, rates) (12,)
    ("noise_std", np.float64, (4,)),
    ("n_filt", np.int64),          # filtered columns
    ("filt_col", np.int64, (12,)),
    ("delay", np.int64, (4,)),     # delay of (pos, vel, euler, rates), ticks; ring length - 1 = max
    ("bias_level", np.bool_),      # bias_frame == "level": the roll/pitch bias turns with yaw
], align=True)
"""A :class:`SensorConfig` as the compiled tick reads it."""

SENSOR_STATE = np.dtype([
    ("scale", np.float64),          # the vehicle's noise scale
    ("bias_on", np.bool_),          # a non-zero Euler bias
    ("euler_bias", np.float64, (3,)),  # added to the measured Euler angles, rad (set at reset)
    ("drift", np.float64, (3,)),    # position drift, m
    ("z1", np.float64, (12,)),      # biquad states of the filtered columns
    ("z2", np.float64, (12,)),
    ("euler_prev", np.float64, (3,)),       # last measured (noisy) Euler angles, rad
    ("euler_unwrapped", np.float64, (3,)),  # their unwrapped value, rad
    ("head", np.int64),             # ring position of the newest estimate
    ("fresh", np.bool_),            # no sample since the reset
    ("key", np.uint64),             # the noise stream (random_streams)
    ("ctr", np.uint64),
], align=True)
"""The per-vehicle state of :class:`SensorModel`, one record per vehicle."""

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@inline
def wrap_angle(a):  # type: ignore[no-untyped-def]
    """An angle (rad) to [-pi, pi): ``(a + pi) mod 2 pi - pi`` where ``|a| > pi``, else ``a``
    unchanged (numpy's float remainder: the result takes the divisor's sign)."""
    if not abs(a) > _PI:
        return a
    mod = np.fmod(a + _PI, _TWO_PI)
    if mod != 0.0:
        if mod < 0.0:
            mod += _TWO_PI
    else:
        mod = 0.0
    return mod - _PI


@inline
def biquad(x, z1, z2, b, a):  # type: ignore[no-untyped-def]
    """One sample of the biquad (transposed direct form II): (y, z1', z2')."""
    y = b[0] * x + z1
    return y, b[1] * x - a[1] * y + z2, b[2] * x - a[2] * y


@njit
def _impulse_energy(b, a, n):  # type: ignore[no-untyped-def]
    """sum of h[k]^2 over the first n samples of the biquad's impulse response."""
    z1 = 0.0
    z2 = 0.0
    e = 0.0
    for k in range(n):
        y, z1, z2 = biquad(1.0 if k == 0 else 0.0, z1, z2, b, a)
        e += y * y
    return e


@njit
def sensor_kernel(pos, vel, euler, rates, out, cfg, state, ring,
                  rows):  # type: ignore[no-untyped-def]
    """:class:`SensorModel`'s kernel (:meth:`SensorModel.kernel`): every row measured."""
    sensor_measure(cfg, state, ring, pos, vel, euler, rates, rows, False, out)


@njit
def sensor_measure(cfg, state, ring, pos, vel, euler, rates, rows, pick,
                   out):  # type: ignore[no-untyped-def]
    """One :meth:`SensorModel.measure` of rows ``rows`` (int64, R) into out (4, R, 3): pos (m),
    vel (m/s), euler (rad), rates (rad/s) of the estimate.

    cfg (1,) SENSOR_RECORD; state (N,) SENSOR_STATE; ring (L, N, 12) the latency buffer, L =
    the longest channel delay + 1; pos/vel/euler/rates the truth (R or N, 3), row ``rows[i]`` if
    ``pick`` else ``i``. Per vehicle: the Euler bias, noise (drift, white), angle unwrapping, the
    low-pass, wrapping, each channel's delay.
    """
    c = cfg[0]
    L = ring.shape[0]
    n_draw = 3 * (c.n_noise + (1 if c.has_drift else 0))
    m = (n_draw + 1) // 2
    x = np.empty(12)
    z = np.empty(2 * m)
    for i in range(rows.shape[0]):
        r = rows[i]
        s = state[r]
        src = r if pick else i
        for j in range(3):
            x[j] = pos[src, j]
            x[3 + j] = vel[src, j]
            x[6 + j] = euler[src, j]
            x[9 + j] = rates[src, j]
        if s.bias_on:  # truth + bias (+ noise below)
            b0, b1 = s.euler_bias[0], s.euler_bias[1]
            if c.bias_level:  # fixed in the world: the heading-0 bias turned by the true yaw
                cy, sy = math.cos(x[8]), math.sin(x[8])
                b0, b1 = cy * b0 + sy * b1, cy * b1 - sy * b0
            x[6] += b0
            x[7] += b1
            x[8] += s.euler_bias[2]
        f = s.fresh
        # 1. noise: the drift's Gauss-Markov step, then white noise per channel
        if n_draw > 0:
            normals(s.key, s.ctr, z)
            s.ctr += np.uint64(2 * m)
            for j in range(n_draw):
                z[j] *= s.scale
            k = 0
            if c.has_drift:
                for j in range(3):
                    z[j] *= c.drift_c
                    d = s.drift[j] * c.drift_a
                    d += z[j]
                    s.drift[j] = d
                k = 3
            for j in range(3):
                x[j] += s.drift[j]
            for ch in range(c.n_noise):
                col = c.noise_col[ch]
                std = c.noise_std[ch]
                for j in range(3):
                    x[col + j] += z[k + j] * std
                k += 3
        else:
            for j in range(3):
                x[j] += s.drift[j]
        # 2. unwrap the angles (the filter never sees a 2 pi jump)
        for j in range(3):
            e = x[6 + j]
            u = e if f else s.euler_unwrapped[j] + wrap_angle(e - s.euler_prev[j])
            s.euler_prev[j] = e
            s.euler_unwrapped[j] = u
            x[6 + j] = u
        # 3. the low-pass, in steady state at a vehicle's first sample
        for q in range(c.n_filt):
            col = c.filt_col[q]
            xv = x[col]
            if f:
                z1 = (1.0 - c.b[0]) * xv
                z2 = (c.b[2] - c.a[2]) * xv
            else:
                z1 = s.z1[q]
                z2 = s.z2[q]
            x[col], s.z1[q], s.z2[q] = biquad(xv, z1, z2, c.b, c.a)
        for j in range(3):
            x[6 + j] = wrap_angle(x[6 + j])
        # 4. latency: a ring of the last L estimates (newest at head); channel ch reads the one
        # delay[ch] ticks back (pos, vel: latency + VIO latency; euler, rates: latency)
        if L == 1:
            for ch in range(4):
                for j in range(3):
                    out[ch, i, j] = x[3 * ch + j]
        else:
            h = s.head + 1
            if h >= L:
                h = 0
            s.head = h
            for j in range(12):
                ring[h, r, j] = x[j]
            if f:  # until a vehicle's buffer has filled, its oldest is repeated
                for q in range(L):
                    for j in range(12):
                        ring[q, r, j] = x[j]
            for ch in range(4):
                o = h - c.delay[ch]
                if o < 0:
                    o += L
                for j in range(3):
                    out[ch, i, j] = ring[o, r, 3 * ch + j]
        s.fresh = False


def _new_state(t: float, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
               motors: np.ndarray) -> State:
    """``State(t, pos, vel, euler, rates, motors)`` without the frozen dataclass's field-by-field
    ``object.__setattr__`` (1 us of the few a kernel measurement costs); the same object
    Falls back to the constructor should State ever gain a
    ``__post_init__`` or ``__slots__``."""
    if _STATE_PLAIN:
        est = object.__new__(State)
        est.__dict__.update(t=t, pos=pos, vel=vel, euler=euler, rates=rates, motors=motors,
                            payload_pos=None, payload_vel=None)
        return est
    return State(t=t, pos=pos, vel=vel, euler=euler, rates=rates, motors=motors)


_STATE_PLAIN = ("__post_init__" not in vars(State) and "__slots__" not in vars(State)
                and [f.name for f in fields(State)] == ["t", "pos", "vel", "euler", "rates",
                                                        "motors", "payload_pos", "payload_vel"])


class SensorModel:
    """Stateful estimate generator for N vehicles: ``reset(n, seed)``, ``measure(truth)``.

    Per vehicle one :data:`SENSOR_STATE` record (``_state``, (N,)) and a latency ring
    (``_ring``, (latency_ticks + vio_latency_ticks + 1, N, 12): pos, vel, euler, rates).
    """

    _kern = True
    """Read by ``envs/flight.py``'s fast path (the estimate is one (4, N, 3) block); goes with
    that path."""

    def __init__(self, config: SensorConfig = VIO_IMU) -> None:
        if not isinstance(config, SensorConfig):
            raise ValueError(f"config must be a SensorConfig, got {config!r}")
        self.config = config
        self.n: int | None = None
        self._state: np.ndarray | None = None
        c = config
        rec = np.zeros(1, dtype=SENSOR_RECORD)
        r = rec[0]
        if c.cutoff_hz is not None:
            self._b, self._a = butterworth2(c.cutoff_hz, c.sample_hz)
            r["b"], r["a"] = self._b, self._a
        drift_a = math.exp(-1.0 / (c.sample_hz * c.pos_drift_tau))
        r["drift_a"] = drift_a
        r["drift_c"] = math.sqrt(1 - drift_a * drift_a) * c.pos_drift_std
        r["has_drift"] = c.pos_drift_std > 0
        stds = {"pos": c.pos_std, "vel": c.vel_std, "euler": c.euler_std, "rates": c.rates_std}
        noise = [(3 * i, stds[ch]) for i, ch in enumerate(CHANNELS) if stds[ch] > 0]
        r["n_noise"] = len(noise)
        for k, (col, std) in enumerate(noise):
            r["noise_col"][k] = col
            r["noise_std"][k] = std
        filt = c.filtered if c.cutoff_hz is not None else ()
        fcols = [3 * CHANNELS.index(ch) + k for ch in CHANNELS if ch in filt for k in range(3)]
        r["n_filt"] = len(fcols)
        r["filt_col"][:len(fcols)] = fcols
        r["delay"] = c.channel_delays
        r["bias_level"] = c.bias_frame == "level"
        rec.setflags(write=False)
        self.record = rec

    @classmethod
    def ideal(cls) -> SensorModel:
        """A model whose estimate is the truth."""
        return cls(IDEAL)

    def noise_gain(self, channel: str) -> float:
        """Output / input std of white noise through this channel's filter (1 if unfiltered)."""
        if channel not in CHANNELS:
            raise ValueError(f"unknown channel {channel!r}; allowed: {', '.join(CHANNELS)}")
        if self.config.cutoff_hz is None or channel not in self.config.filtered:
            return 1.0
        return math.sqrt(_impulse_energy(self._b, self._a, 4000))  # the biquad's energy

    def reset(self, n: int, seed: Any = None, noise_scale: np.ndarray | None = None,
              ids: np.ndarray | None = None, euler_bias: np.ndarray | None = None) -> None:
        """Restart noise streams, filters and the latency buffer for ``n`` vehicles, or for rows
        ``ids`` only (the others untouched).

        ``seed``: anything :func:`~quadsmc_gym.random_streams.seed_keys` takes for the reset
        rows (an int, a Generator, or one seed per row). ``noise_scale`` (rows,) multiplies every
        noise level per vehicle (domain randomisation, :mod:`quadsmc_gym.world.randomization`);
        None: 1. ``euler_bias`` (rows, 3), rad, each ``|b| <= MAX_EULER_BIAS``: the attitude
        bias of each reset row in place of the configuration's ``euler_bias`` (the domain
        randomisation's per-vehicle bias); None: the configuration's. It holds until the row's
        next reset.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n = {n!r} must be a positive integer")
        n = int(n)
        if ids is None:
            rows = np.arange(n)
        else:
            if self.n != n or self._state is None:
                raise RuntimeError(f"SensorModel: a partial reset (ids) needs a full reset(n={n}, "
                                   "seed) first")
            rows = check_ids(ids, n)
        m = rows.size
        if noise_scale is None:
            scale = np.ones(m)
        else:
            scale = np.asarray(noise_scale, dtype=float)
            if scale.shape != (m,) or not (np.isfinite(scale).all() and (scale >= 0).all()):
                raise ValueError(f"noise_scale must be a finite (rows,) = ({m},) array >= 0, got "
                                 f"{noise_scale!r}")
        if euler_bias is None:
            bias = np.broadcast_to(np.array(self.config.euler_bias), (m, 3))
            bias_on = np.full(m, any(self.config.euler_bias))
        else:
            bias = finite_vector("euler_bias", euler_bias, (m, 3), -MAX_EULER_BIAS,
                                 MAX_EULER_BIAS)
            bias_on = (bias != 0.0).any(axis=1)
        if m == 0:
            return
        streams = VehicleStreams.from_seed(seed, m)
        if ids is None:
            self.n = n
            self._state = np.zeros(n, dtype=SENSOR_STATE)
            self._ring = np.zeros((max(self.config.channel_delays) + 1, n, 12))
            self._all_rows = np.arange(n, dtype=np.int64)
        st = self._state
        assert st is not None
        drift0 = streams.normal(3)  # the drift starts in its stationary distribution
        st["scale"][rows] = scale
        st["euler_bias"][rows] = bias
        st["bias_on"][rows] = bias_on
        st["drift"][rows] = self.config.pos_drift_std * scale[:, None] * drift0
        st["key"][rows] = streams.keys
        st["ctr"][rows] = streams.counters
        st["fresh"][rows] = True

    @property
    def euler_bias(self) -> np.ndarray:
        """Each row's attitude bias in force, (N, 3) rad (a copy; set by :meth:`reset`)."""
        if self._state is None:
            raise RuntimeError("SensorModel.euler_bias read before reset(n, seed)")
        return self._state["euler_bias"].copy()

    def kernel(self) -> Kernel:
        """The compiled measurement of all N rows (bound after :meth:`reset`), for the
        closed-loop driver: ``fn(pos, vel, euler, rates, out, *args)`` with the truth (N, 3)
        arrays and ``out`` (4, N, 3) the estimate's pos, vel, euler, rates; the numbers of
        :meth:`measure` (whose estimate's motors are the truth's)."""
        if self._state is None:
            raise RuntimeError("SensorModel.kernel called before reset(n, seed)")
        return Kernel(sensor_kernel, (self.record, self._state, self._ring, self._all_rows))

    def measure(self, state: State, ids: np.ndarray | None = None) -> State:
        """The estimate of ``state`` (truth) the controller sees: a new :class:`State`.

        ``ids``: measure only those rows (``state`` then holds just them, in that order, or all
        N rows of which those are taken); the other rows' noise, filters and buffers do not
        move. Returns the estimate of the measured rows.
        """
        n = self.n
        if n is None or self._state is None:
            raise RuntimeError("SensorModel.measure called before reset(n, seed)")
        rows = self._all_rows if ids is None else check_ids(ids, n).astype(np.int64, copy=False)
        m = rows.shape[0]
        pos = state.pos
        sn = pos.shape[0] if type(pos) is np.ndarray and pos.ndim == 2 else -1
        if sn != m and not (ids is not None and sn == n):
            raise ValueError(f"state has {state.n} vehicles, the sensor model was reset for "
                             f"n = {n}" + ("" if ids is None else f" (measuring {m} rows)"))
        pick = ids is not None and sn == n and m != n
        truth = [pos, state.vel, state.euler, state.rates]
        for k, a in enumerate(truth):
            if type(a) is not np.ndarray or a.dtype is not _F64 or a.shape != (sn, 3):
                a = np.asarray(a, dtype=float)
                if a.shape != (sn, 3):
                    raise ValueError(f"state.{CHANNELS[k]} must have shape ({sn}, 3), got "
                                     f"{a.shape}")
                truth[k] = a
        motors = np.array(state.motors, dtype=float, copy=True)
        if pick:
            motors = motors[rows]
        out = np.empty((4, m, 3))
        sensor_measure(self.record, self._state, self._ring, truth[0], truth[1], truth[2],
                       truth[3], rows, pick, out)
        return _new_state(state.t, out[0], out[1], out[2], out[3], motors)
