"""The state estimate the controller sees: truth + VIO/IMU-like noise, a 30 Hz low-pass, latency.

The paper's vehicle estimates its state with PX4's EKF from a visual-inertial odometry (VIO)
system and three IMUs, "with a cutoff frequency of 30 Hz for the IMU/GYRO sensor" (sections 1
and 4.1), at the 250 Hz control rate. :class:`SensorModel` reproduces the effect of that chain on
what the controller reads, not its internals. Per call (once per control tick, ``sample_hz``):

1. noise: white Gaussian noise on every channel, plus a slow position drift (a first-order
   Gauss-Markov bias, the VIO drift);
2. low-pass: a second-order Butterworth filter at ``cutoff_hz`` sampled at ``sample_hz`` (the
   bilinear transform with pre-warping, -3 dB exactly at the cutoff: the form of PX4's
   ``LowPassFilter2p`` behind ``IMU_GYRO_CUTOFF``) on the channels in ``filtered``; by default the
   body rates (the gyro path the paper names), the velocity (integrated accelerometer, whose
   ``IMU_ACCEL_CUTOFF`` is also 30 Hz) and the Euler angles (integrated gyro). The position is not
   filtered (the VIO fix enters the EKF unfiltered). Angles are unwrapped before filtering and
   wrapped back to [-pi, pi] after. The filter starts in steady state at the first sample (no
   start-up transient);
3. latency: the estimate is delayed by ``latency_ticks`` control ticks (a ring buffer; until it
   has filled, the oldest estimate is repeated).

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

Implementation: :meth:`SensorModel.measure` runs the compiled kernel
:func:`quadsmc_gym.kernels.world.sensor_measure` (one vehicle at a time, a few microseconds per
call at N = 1), or the vectorised numpy reference when ``QUADSMC_KERNELS=numpy`` was set at
:meth:`~SensorModel.reset`. Both give bit-identical estimates (the kernel does the same float
operations in the same order and leaves the noise's logarithm to numpy;
``tests/test_kernels_world.py``); unusual inputs (other dtypes, non-(N, 3) arrays) always take
the reference path, which raises the errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from quadsmc_gym.contracts import State
from quadsmc_gym.kernels import kernels_enabled
from quadsmc_gym.kernels import streams as _ks
from quadsmc_gym.kernels import world as _kw
from quadsmc_gym.random_streams import VehicleStreams

__all__ = ["CHANNELS", "IDEAL", "VIO_IMU", "SensorConfig", "SensorModel", "butterworth2"]

CHANNELS = ("pos", "vel", "euler", "rates")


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

    def __post_init__(self) -> None:
        for k in ("pos_std", "pos_drift_std", "vel_std", "euler_std", "rates_std"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"SensorConfig.{k} = {v!r} must be finite and >= 0")
        for k in ("pos_drift_tau", "sample_hz"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SensorConfig.{k} = {v!r} must be finite and > 0")
        if self.cutoff_hz is not None:
            butterworth2(self.cutoff_hz, self.sample_hz)  # validates the range
        bad = [c for c in self.filtered if c not in CHANNELS]
        if bad:
            raise ValueError(f"SensorConfig.filtered has unknown channels {bad}; allowed: "
                             f"{', '.join(CHANNELS)}")
        if not isinstance(self.latency_ticks, (int, np.integer)) or self.latency_ticks < 0:
            raise ValueError(f"SensorConfig.latency_ticks = {self.latency_ticks!r} must be an "
                             "integer >= 0")

    def scaled(self, factor: float) -> SensorConfig:
        """The same configuration with every noise level multiplied by ``factor`` (>= 0)."""
        if not (math.isfinite(factor) and factor >= 0):
            raise ValueError(f"noise scale factor = {factor!r} must be finite and >= 0")
        return replace(self, pos_std=self.pos_std * factor,
                       pos_drift_std=self.pos_drift_std * factor, vel_std=self.vel_std * factor,
                       euler_std=self.euler_std * factor, rates_std=self.rates_std * factor)

    @property
    def is_ideal(self) -> bool:
        """True when the estimate equals the truth (no noise, no filter, no latency)."""
        return (self.pos_std == self.pos_drift_std == self.vel_std == self.euler_std
                == self.rates_std == 0.0 and (self.cutoff_hz is None or not self.filtered)
                and self.latency_ticks == 0)


VIO_IMU = SensorConfig()
"""The default estimate: VIO + IMU noise, 30 Hz filter, one tick of latency."""

IDEAL = SensorConfig(pos_std=0.0, pos_drift_std=0.0, vel_std=0.0, euler_std=0.0, rates_std=0.0,
                     cutoff_hz=None, filtered=(), latency_ticks=0)
"""Perfect state knowledge: the estimate is the truth."""


_F64 = np.dtype(np.float64)


def _new_state(t: float, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
               motors: np.ndarray) -> State:
    """``State(t, pos, vel, euler, rates, motors)`` without the frozen dataclass's field-by-field
    ``object.__setattr__`` (1 us of the few a kernel measurement costs); the same object
    (``tests/test_kernels_world.py``). Falls back to the constructor should State ever gain a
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


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi]; values already there are returned unchanged."""
    return np.where(np.abs(a) > np.pi, (a + np.pi) % (2.0 * np.pi) - np.pi, a)


class SensorModel:
    """Stateful estimate generator for N vehicles: ``reset(n, seed)``, ``measure(truth)``.

    Internally the four channels are one (N, 12) block (pos, vel, euler, rates), the filter
    state two (N, 3 F) blocks for the F filtered channels and the latency buffer an
    (L + 1, N, 12) ring.
    """

    def __init__(self, config: SensorConfig = VIO_IMU) -> None:
        if not isinstance(config, SensorConfig):
            raise ValueError(f"config must be a SensorConfig, got {config!r}")
        self.config = config
        self.n: int | None = None
        self._streams: VehicleStreams | None = None
        if config.cutoff_hz is not None:
            self._b, self._a = butterworth2(config.cutoff_hz, config.sample_hz)
        self._drift_a = math.exp(-1.0 / (config.sample_hz * config.pos_drift_tau))
        # white-noise channels (std > 0), in the order of their draws: (column slice, std)
        stds = {"pos": config.pos_std, "vel": config.vel_std, "euler": config.euler_std,
                "rates": config.rates_std}
        self._noise = [(slice(3 * i, 3 * i + 3), stds[c]) for i, c in enumerate(CHANNELS)
                       if stds[c] > 0]
        self._n_draw = 3 * (len(self._noise) + (config.pos_drift_std > 0))
        filt = config.filtered if config.cutoff_hz is not None else ()
        self._fcols = np.array([3 * CHANNELS.index(c) + k for c in CHANNELS if c in filt
                                for k in range(3)], dtype=np.intp)
        # the kernel's configuration vectors (quadsmc_gym.kernels.world.sensor_measure)
        self._m_draw = (self._n_draw + 1) // 2
        b, a = (self._b, self._a) if config.cutoff_hz is not None else (np.zeros(3), np.zeros(3))
        has_drift = config.pos_drift_std > 0
        cols = [cs.start for cs, _ in self._noise]
        self._kcfg = np.array([self._drift_a, math.sqrt(1 - self._drift_a * self._drift_a)
                               * config.pos_drift_std, b[0], b[1], b[2], a[1], a[2], 1.0 - b[0],
                               b[2] - a[2]] + [std for _, std in self._noise], dtype=np.float64)
        self._kicfg = np.array([int(has_drift), len(self._noise)] + cols + [0] * (4 - len(cols))
                               + [self._fcols.size] + self._fcols.tolist(), dtype=np.int64)
        self._kern = False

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
        # impulse response energy of the biquad
        h = np.zeros(4000)
        x = np.zeros(4000)
        x[0] = 1.0
        b, a = self._b, self._a
        for k in range(4000):
            h[k] = (b[0] * x[k] + (b[1] * x[k - 1] if k >= 1 else 0.0)
                    + (b[2] * x[k - 2] if k >= 2 else 0.0)
                    - (a[1] * h[k - 1] if k >= 1 else 0.0) - (a[2] * h[k - 2] if k >= 2 else 0.0))
        return float(np.sqrt(np.sum(h * h)))

    _FS_VIEWS = ("_scale", "_drift", "_z1", "_z2", "_euler_prev", "_euler_unwrapped")

    def _views(self) -> None:
        """The per-vehicle state attributes as views of the one block ``_fs``."""
        fs, nf = self._fs, self._fcols.size
        self._scale = fs[:, 0:1]
        self._drift = fs[:, 1:4]
        self._z1 = fs[:, 4:4 + nf]
        self._z2 = fs[:, 4 + nf:4 + 2 * nf]
        self._euler_prev = fs[:, 4 + 2 * nf:7 + 2 * nf]
        self._euler_unwrapped = fs[:, 7 + 2 * nf:10 + 2 * nf]

    def __getstate__(self) -> dict[str, Any]:
        # a copy (pickle, deepcopy) would turn the views of _fs into arrays of their own: they
        # are left out and made again from the copied _fs
        return {k: v for k, v in self.__dict__.items() if k not in self._FS_VIEWS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "_fs" in state:
            self._views()

    def reset(self, n: int, seed: Any = None, noise_scale: np.ndarray | None = None,
              ids: np.ndarray | None = None) -> None:
        """Restart noise streams, filters and the latency buffer for ``n`` vehicles, or for rows
        ``ids`` only (the others untouched).

        ``seed``: anything :func:`~quadsmc_gym.random_streams.seed_keys` takes for the reset
        rows (an int, a Generator, or one seed per row). ``noise_scale`` (rows,) multiplies every
        noise level per vehicle (domain randomisation, :mod:`quadsmc_gym.world.randomization`);
        None: 1.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n = {n!r} must be a positive integer")
        n = int(n)
        if ids is None:
            rows = np.arange(n)
        else:
            if self.n != n or self._streams is None:
                raise RuntimeError(f"SensorModel: a partial reset (ids) needs a full reset(n={n}, "
                                   "seed) first")
            from quadsmc_gym.world.wind import check_ids

            rows = check_ids(ids, n)
        m = rows.size
        if noise_scale is None:
            scale = np.ones(m)
        else:
            scale = np.asarray(noise_scale, dtype=float)
            if scale.shape != (m,) or not (np.isfinite(scale).all() and (scale >= 0).all()):
                raise ValueError(f"noise_scale must be a finite (rows,) = ({m},) array >= 0, got "
                                 f"{noise_scale!r}")
        streams = VehicleStreams.from_seed(seed, m) if m else None
        c = self.config
        if ids is None:
            assert streams is not None
            self.n = n
            self._streams = streams
            self._kern = kernels_enabled()
            # every per-vehicle float of the model in one (N, 4 + 2 F + 6) block (one kernel
            # argument); the attributes below are views of its columns
            self._fs = np.zeros((n, 10 + 2 * self._fcols.size))
            self._views()
            self._scale[...] = scale[:, None]
            self._drift[...] = c.pos_drift_std * self._scale * streams.normal(3)
            self._ring = np.zeros((c.latency_ticks + 1, n, 12))
            self._head = np.zeros(n, dtype=np.intp)  # per-row ring position
            self._fresh = np.ones(n, dtype=bool)
            self._all_rows = np.arange(n, dtype=np.int64)
            self._log_u = np.ones((n, self._m_draw))  # the kernel's radius uniforms
            return
        if m == 0:
            return
        assert streams is not None and self._streams is not None
        self._scale[rows] = scale[:, None]
        self._drift[rows] = c.pos_drift_std * scale[:, None] * streams.normal(3)
        self._streams.reseed(rows, streams)
        self._fresh[rows] = True

    def measure(self, state: State, ids: np.ndarray | None = None) -> State:
        """The estimate of ``state`` (truth) the controller sees: a new :class:`State`.

        ``ids``: measure only those rows (``state`` then holds just them, in that order, or all
        N rows of which those are taken); the other rows' noise, filters and buffers do not
        move. Returns the estimate of the measured rows.
        """
        if self._kern:
            est = self._measure_kernel(state, ids)
            if est is not None:
                return est
        return self._measure_numpy(state, ids)

    def _measure_kernel(self, state: State, ids: np.ndarray | None) -> State | None:
        """:meth:`measure` through the compiled kernel; None where the input needs the
        reference path (other dtypes or shapes, wrong row counts: it raises the errors)."""
        n = self.n
        assert n is not None and self._streams is not None
        if ids is None:
            rows = self._all_rows
        else:
            from quadsmc_gym.world.wind import check_ids

            rows = check_ids(ids, n).astype(np.int64, copy=False)
        m = rows.shape[0]
        sn = state.pos.shape[0] if isinstance(state.pos, np.ndarray) else -1
        if sn != m and not (ids is not None and sn == n):
            return None
        pick = ids is not None and sn == n and m != n
        shape = (sn, 3)
        pos, vel, euler, rates = state.pos, state.vel, state.euler, state.rates
        for a in (pos, vel, euler, rates):
            if type(a) is not np.ndarray or a.dtype is not _F64 or a.shape != shape:
                return None
        motors = np.array(state.motors, dtype=float, copy=True)
        if pick:
            motors = motors[rows]
        st = self._streams
        lu = self._log_u[:m]
        if self._n_draw:
            _ks.radius_uniforms(st.keys, st.counters, rows, lu)
            np.log(lu, out=lu)  # numpy's log, as in the reference (kernels.streams)
        out = np.empty((4, m, 3))
        asc = np.ascontiguousarray
        _kw.sensor_measure(asc(pos), asc(vel), asc(euler), asc(rates), rows, pick, st.keys,
                           st.counters, lu, self._fs, self._ring, self._head, self._fresh,
                           self._kcfg, self._kicfg, out)
        return _new_state(state.t, out[0], out[1], out[2], out[3], motors)

    def _measure_numpy(self, state: State, ids: np.ndarray | None = None) -> State:
        """:meth:`measure`, the vectorised numpy reference."""
        if self._streams is None or self.n is None:
            raise RuntimeError("SensorModel.measure called before reset(n, seed)")
        if ids is None:
            rows: Any = slice(None)
            m = self.n
        else:
            from quadsmc_gym.world.wind import check_ids

            rows = check_ids(ids, self.n)
            m = rows.size
        if state.n != m and not (ids is not None and state.n == self.n):
            raise ValueError(f"state has {state.n} vehicles, the sensor model was reset for "
                             f"n = {self.n}" + ("" if ids is None else f" (measuring {m} rows)"))
        pick = ids is not None and state.n == self.n and m != self.n
        c = self.config
        x = np.concatenate([state.pos, state.vel, state.euler, state.rates], axis=1)
        x = x.astype(float, copy=False)
        motors = np.array(state.motors, dtype=float, copy=True)
        if pick:
            x, motors = x[rows], motors[rows]
        fresh = self._fresh[rows]
        any_fresh = bool(fresh.any())
        drift = self._drift[rows]
        if self._n_draw:
            z = self._streams.normal(self._n_draw, rows=None if ids is None else rows)
            z *= self._scale[rows]
            k = 0
            if c.pos_drift_std > 0:
                a = self._drift_a
                z[:, 0:3] *= math.sqrt(1 - a * a) * c.pos_drift_std
                drift *= a
                drift += z[:, 0:3]
                self._drift[rows] = drift
                k = 3
            x[:, 0:3] += drift
            for cols, std in self._noise:
                zz = z[:, k:k + 3]
                zz *= std
                x[:, cols] += zz
                k += 3
        else:
            x[:, 0:3] += drift
        # unwrap the angles so that the filter never sees a 2 pi jump
        euler = x[:, 6:9].copy()
        unwrapped = self._euler_unwrapped[rows] + _wrap(euler - self._euler_prev[rows])
        if any_fresh:
            unwrapped[fresh] = euler[fresh]
        self._euler_prev[rows] = euler
        self._euler_unwrapped[rows] = unwrapped
        x[:, 6:9] = unwrapped
        if self._fcols.size:
            b, a = self._b, self._a
            xf = x[:, self._fcols]
            z1, z2 = self._z1[rows], self._z2[rows]
            if any_fresh:  # steady state at a row's first sample
                z1[fresh] = (1.0 - b[0]) * xf[fresh]
                z2[fresh] = (b[2] - a[2]) * xf[fresh]
            y = b[0] * xf + z1
            self._z1[rows] = b[1] * xf - a[1] * y + z2
            self._z2[rows] = b[2] * xf - a[2] * y
            x[:, self._fcols] = y
        x[:, 6:9] = _wrap(x[:, 6:9])
        ring = self._ring
        L = ring.shape[0]
        if L == 1:
            out = x
        else:
            idx = np.arange(self.n)[rows]
            head = (self._head[rows] + 1) % L
            self._head[rows] = head
            ring[head, idx] = x
            if any_fresh:  # until a row's buffer has filled, its oldest is repeated
                ring[:, idx[fresh]] = x[fresh]
            out = ring[(head + 1) % L, idx]
        self._fresh[rows] = False
        return State(t=state.t, pos=out[:, 0:3].copy(), vel=out[:, 3:6].copy(),
                     euler=out[:, 6:9].copy(), rates=out[:, 9:12].copy(), motors=motors)
