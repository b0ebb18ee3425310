"""Flight metrics of the paper: RMS error per axis, eq. 16 totals, step figures, PWM chatter.

Every function works on a time axis and is batched over any leading axes (vehicles, runs):

* :func:`tracking_rms`: RMS error per axis, cm for x, y, z and deg for roll, pitch, yaw (angle
  errors wrapped to [-180, 180) deg, so a yaw of 179 deg against -179 deg is a 2 deg error), as in
  the paper's Tables 2-4; :attr:`TrackingRms.pos_total_cm` and :attr:`TrackingRms.att_total_deg`
  are eq. 16's ``||e_pos||_2 = sqrt(e_x^2 + e_y^2 + e_z^2)`` and ``||e_att||_2``.
* :func:`itae`: integral of time-weighted absolute error, ``int (t - t0) |e| dt`` (trapezoid).
* :func:`step_info`: overshoot, undershoot, settling time (2 % band by default) and 10-90 % rise
  time of a step response, with linear interpolation between samples.
* :func:`pwm_chatter`: the RMS of the high-pass part of the PWM signal, us (definition below);
  :func:`pwm_chatter_peak` its largest deviation, the paper's peak measure ("a deviation of over
  20 % of the entire PWM range", "a magnitude of 50 us", section 3.4).
* :func:`mean_offset` (the signed mean error over the settled part of a phase,
  :func:`settled_mask`), :func:`altitude_offset_cm` (its altitude form, + above the reference)
  and :func:`edge_offset_cm` (the signed mean error where the reference sits on its extreme):
  the paper's steady-state Z offsets and the rectangle's +X overshoot as numbers.

Definitions for a step from ``y0`` to ``y_final`` at ``t0`` (response normalised as
``r = (y - y0) / (y_final - y0)``, only samples at ``t >= t0``):

* overshoot: ``max(0, max r - 1)``, percent of the step size;
* undershoot: ``max(0, -min r)``, percent of the step size (the initial move the wrong way);
* settling time: from ``t0`` to the moment after which ``|r - 1| <= band`` holds to the end of the
  record; 0 when the response never leaves the band, ``inf`` when it is outside the band at the
  last sample;
* rise time: from the first crossing of ``r = 0.1`` to the first crossing of ``r = 0.9``; ``inf``
  when ``r`` never reaches 0.9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsmc_gym.frames import wrap_angle

__all__ = [
    "StepInfo",
    "TrackingRms",
    "altitude_offset_cm",
    "edge_offset_cm",
    "first_command_mask",
    "itae",
    "mean_offset",
    "pwm_chatter",
    "pwm_chatter_peak",
    "pwm_diff_rms",
    "rms",
    "rms_error",
    "settled_mask",
    "step_info",
    "time_mask",
    "total_error",
    "tracking_rms",
]


def rms(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Root mean square along ``axis``."""
    a = np.asarray(x, dtype=float)
    return np.sqrt(np.mean(a * a, axis=axis))


def rms_error(actual: np.ndarray, reference: np.ndarray, axis: int = -1,
              angle: bool = False) -> np.ndarray:
    """RMS of ``actual - reference`` along ``axis``; ``angle=True`` wraps the difference (rad)
    to [-pi, pi) first."""
    e = np.asarray(actual, dtype=float) - np.asarray(reference, dtype=float)
    if angle:
        e = wrap_angle(e)
    return rms(e, axis=axis)


def total_error(*components: np.ndarray) -> np.ndarray:
    """Eq. 16: the Euclidean norm of per-axis RMS errors, sqrt(sum_i e_i^2)."""
    if not components:
        raise ValueError("total_error needs at least one component")
    return np.sqrt(sum(np.asarray(c, dtype=float) ** 2 for c in components))


def time_mask(t: np.ndarray, t_start: float = -math.inf, t_end: float = math.inf) -> np.ndarray:
    """Boolean mask of samples with t_start <= t <= t_end (e.g. a trajectory phase)."""
    tt = np.asarray(t, dtype=float)
    return (tt >= t_start) & (tt <= t_end)


@dataclass(frozen=True)
class TrackingRms:
    """RMS tracking error per axis (arrays over the leading batch axes).

    Attributes: x_cm, y_cm, z_cm (cm); roll_deg, pitch_deg, yaw_deg (deg).
    """

    x_cm: np.ndarray
    y_cm: np.ndarray
    z_cm: np.ndarray
    roll_deg: np.ndarray
    pitch_deg: np.ndarray
    yaw_deg: np.ndarray

    @property
    def pos_total_cm(self) -> np.ndarray:
        """Eq. 16, ||e_pos||_2, cm."""
        return total_error(self.x_cm, self.y_cm, self.z_cm)

    @property
    def att_total_deg(self) -> np.ndarray:
        """Eq. 16, ||e_att||_2, deg."""
        return total_error(self.roll_deg, self.pitch_deg, self.yaw_deg)

    def as_dict(self) -> dict[str, np.ndarray]:
        """Per-axis values and the eq. 16 totals."""
        return {"x_cm": self.x_cm, "y_cm": self.y_cm, "z_cm": self.z_cm,
                "roll_deg": self.roll_deg, "pitch_deg": self.pitch_deg, "yaw_deg": self.yaw_deg,
                "pos_total_cm": self.pos_total_cm, "att_total_deg": self.att_total_deg}


def tracking_rms(pos: np.ndarray, ref_pos: np.ndarray, euler: np.ndarray | None = None,
                 ref_euler: np.ndarray | None = None,
                 mask: np.ndarray | None = None) -> TrackingRms:
    """RMS tracking errors per axis (the paper's Tables 2-4).

    Args:
        pos, ref_pos: positions (..., T, 3), m (world NED).
        euler, ref_euler: ZYX Euler angles (..., T, 3), rad; None gives NaN attitude errors.
        mask: optional (T,) boolean selection of samples (e.g. :func:`time_mask` of a phase).
    """
    p = np.asarray(pos, dtype=float)
    pr = np.asarray(ref_pos, dtype=float)
    if p.shape[-1] != 3 or p.ndim < 2:
        raise ValueError(f"pos must have shape (..., T, 3), got {p.shape}")
    pr = np.broadcast_to(pr, p.shape)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (p.shape[-2],):
            raise ValueError(f"mask must have shape ({p.shape[-2]},), got {m.shape}")
        if not m.any():
            raise ValueError("mask selects no sample")
        p, pr = p[..., m, :], pr[..., m, :]
    e_pos = rms_error(p, pr, axis=-2) * 100.0
    if euler is None or ref_euler is None:
        e_att = np.full_like(e_pos, np.nan)
    else:
        e = np.asarray(euler, dtype=float)
        er = np.broadcast_to(np.asarray(ref_euler, dtype=float), e.shape)
        if e.shape[-1] != 3 or e.shape[-2] != np.asarray(pos).shape[-2]:
            raise ValueError(f"euler must have shape (..., T, 3) like pos, got {e.shape}")
        if mask is not None:
            e, er = e[..., m, :], er[..., m, :]
        e_att = np.degrees(rms_error(e, er, axis=-2, angle=True))
    return TrackingRms(e_pos[..., 0], e_pos[..., 1], e_pos[..., 2],
                       e_att[..., 0], e_att[..., 1], e_att[..., 2])


def _check_time(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tt = np.asarray(t, dtype=float)
    yy = np.asarray(y, dtype=float)
    if tt.ndim != 1 or yy.shape[-1] != tt.shape[0]:
        raise ValueError(f"t must be (T,) and the signal (..., T); got {tt.shape} and {yy.shape}")
    if tt.shape[0] < 2 or not (np.diff(tt) > 0).all():
        raise ValueError("t must hold at least 2 strictly increasing times")
    return tt, yy


def itae(t: np.ndarray, error: np.ndarray, t0: float | None = None) -> np.ndarray:
    """Integral of time-weighted absolute error, int_{t0}^{t_end} (t - t0) |e(t)| dt.

    ``error`` is (..., T) over times ``t`` (T,), s; ``t0`` defaults to t[0]. Trapezoid rule on the
    samples at t >= t0. Units: error unit x s^2.
    """
    tt, e = _check_time(t, error)
    t0 = tt[0] if t0 is None else float(t0)
    sel = tt >= t0
    if sel.sum() < 2:
        raise ValueError(f"fewer than 2 samples at t >= t0 = {t0}")
    ts = tt[sel]
    f = (ts - t0) * np.abs(e[..., sel])
    return np.trapezoid(f, ts, axis=-1)


@dataclass(frozen=True)
class StepInfo:
    """Step-response figures (arrays over the leading batch axes).

    Attributes:
        overshoot_pct: peak beyond the final value, % of the step size.
        undershoot_pct: initial move the wrong way, % of the step size.
        settling_time_s: time from the step to entering the band for good, s (inf: not settled).
        rise_time_s: 10 % -> 90 % time, s (inf: never reached 90 %).
        peak_time_s: time from the step to the peak of the normalised response, s.
    """

    overshoot_pct: np.ndarray
    undershoot_pct: np.ndarray
    settling_time_s: np.ndarray
    rise_time_s: np.ndarray
    peak_time_s: np.ndarray


def _first_crossing(ts: np.ndarray, r: np.ndarray, level: float) -> np.ndarray:
    """First time r reaches ``level`` (linear interpolation), inf if never. r: (M, T)."""
    above = r >= level
    hit = above.any(axis=-1)
    k = np.argmax(above, axis=-1)
    out = np.full(r.shape[0], np.inf)
    rows = np.nonzero(hit)[0]
    kk = k[rows]
    at0 = kk == 0
    out[rows[at0]] = ts[0]
    rr, k1 = rows[~at0], kk[~at0]
    if rr.size:
        r0, r1 = r[rr, k1 - 1], r[rr, k1]
        frac = (level - r0) / (r1 - r0)
        out[rr] = ts[k1 - 1] + frac * (ts[k1] - ts[k1 - 1])
    return out


def step_info(t: np.ndarray, y: np.ndarray, y0: float | np.ndarray, y_final: float | np.ndarray,
              t0: float = 0.0, band: float = 0.02) -> StepInfo:
    """Overshoot, undershoot, settling and rise time of step responses (module docstring).

    Args:
        t: sample times (T,), s.
        y: responses (..., T).
        y0, y_final: initial and final (commanded) values, scalars or (...,); must differ.
        t0: time of the step, s; samples before it are ignored.
        band: settling band as a fraction of the step size (0.02: 2 %).
    """
    tt, yy = _check_time(t, y)
    if not (0.0 < band < 1.0):
        raise ValueError(f"band = {band!r} must be in (0, 1)")
    y0a = np.asarray(y0, dtype=float)
    yfa = np.asarray(y_final, dtype=float)
    step = yfa - y0a
    if (np.abs(step) == 0).any() or not np.isfinite(step).all():
        raise ValueError("y_final - y0 must be finite and non-zero")
    sel = tt >= t0
    if sel.sum() < 2:
        raise ValueError(f"fewer than 2 samples at t >= t0 = {t0}")
    ts = tt[sel]
    r = (yy[..., sel] - y0a[..., None]) / step[..., None]
    batch = r.shape[:-1]
    r2 = r.reshape(-1, r.shape[-1])
    over = np.maximum(r2.max(axis=-1) - 1.0, 0.0) * 100.0
    under = np.maximum(-r2.min(axis=-1), 0.0) * 100.0
    peak_t = ts[np.argmax(r2, axis=-1)] - t0
    # settling: last sample outside the band, then interpolate the re-entry
    outside = np.abs(r2 - 1.0) > band
    settle = np.zeros(r2.shape[0])
    any_out = outside.any(axis=-1)
    last = r2.shape[-1] - 1 - np.argmax(outside[:, ::-1], axis=-1)
    not_settled = any_out & (last == r2.shape[-1] - 1)
    settle[not_settled] = np.inf
    rows = np.nonzero(any_out & ~not_settled)[0]
    if rows.size:
        k = last[rows]
        d0 = np.abs(r2[rows, k] - 1.0)
        d1 = np.abs(r2[rows, k + 1] - 1.0)
        frac = np.clip((d0 - band) / np.maximum(d0 - d1, 1e-300), 0.0, 1.0)
        settle[rows] = ts[k] + frac * (ts[k + 1] - ts[k]) - t0
    with np.errstate(invalid="ignore"):  # inf - inf where 10 % and 90 % are never reached
        rise = _first_crossing(ts, r2, 0.9) - _first_crossing(ts, r2, 0.1)
    rise = np.where(np.isnan(rise), np.inf, rise)
    return StepInfo(over.reshape(batch), under.reshape(batch), settle.reshape(batch),
                    rise.reshape(batch), peak_t.reshape(batch))


PWM_RANGE_US = 1000.0
"""The paper's PWM range, us: "PWM signals are constrained in the range of 1000 to 2000"
(section 3.2); :func:`pwm_chatter_peak`'s percentages are of it."""


def _pwm_residual(pwm: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """The PWM (..., T, M) minus its centred moving average over ``window_s`` (s), on the
    samples with a full window: (..., T - w, M) (:func:`pwm_chatter`'s definition)."""
    x = np.asarray(pwm, dtype=float)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} must be finite and > 0")
    if x.ndim == 1:
        x = x[:, None]  # one signal (T,)
    w = max(2, round(window_s / dt))  # window length in sample intervals
    n_t = x.shape[-2]
    if n_t < w + 2:
        raise ValueError(f"need more than {w + 1} samples for a {window_s} s window at "
                         f"dt = {dt} s, got {n_t}")
    c = np.cumsum(x, axis=-2)
    c = np.concatenate([np.zeros_like(c[..., :1, :]), c], axis=-2)
    h = w // 2
    if w % 2:
        # odd: plain mean of w samples x[k : k + w], centred on k + (w - 1) / 2
        mavg = (c[..., w:, :] - c[..., :-w, :]) / w
    else:
        # even: trapezoid mean over w intervals (w + 1 samples, half weight at both ends),
        # centred on k + w / 2
        s_in = c[..., w + 1:, :] - c[..., :-(w + 1), :]
        mavg = (s_in - 0.5 * (x[..., :n_t - w, :] + x[..., w:, :])) / w
    return x[..., h:n_t - h, :] - mavg


def pwm_chatter(pwm: np.ndarray, dt: float, window_s: float = 0.1,
                per_motor: bool = False) -> np.ndarray:
    """PWM chatter, us: the RMS of the PWM minus its centred moving average.

    The moving average over ``window_s`` (default 0.1 s: 25 samples at 250 Hz; an even number of
    sample intervals uses the trapezoid weights, so the window is exactly ``window_s``) keeps
    what the vehicle's manoeuvre needs (below ~10 Hz); the residual is the high-frequency chatter
    the paper reports in us of pulse width (section 3.4: "a magnitude of 50 us"). Only samples with
    a full window are used (no edge effects). A pure sinusoid of amplitude A whose period divides
    the window gives A / sqrt(2); constants and ramps give 0.

    Args:
        pwm: PWM pulse widths (..., T, M), motors last (M = 4 for the quad), or one signal
            (T,), us.
        dt: sample period, s.
        window_s: moving-average window, s.
        per_motor: return (..., M) per motor instead of the RMS over motors (...,).
    """
    resid = _pwm_residual(pwm, dt, window_s)
    ms = np.mean(resid * resid, axis=-2)
    if per_motor:
        return np.sqrt(ms)
    return np.sqrt(np.mean(ms, axis=-1))


def pwm_chatter_peak(pwm: np.ndarray, dt: float, window_s: float = 0.1,
                     per_motor: bool = False) -> np.ndarray:
    """PWM chatter as the paper states it, a peak: the largest ``|PWM - moving average|``, us.

    The same residual as :func:`pwm_chatter` (its moving average over ``window_s``, full
    windows only), its maximum instead of its RMS: section 3.4's "a deviation of over 20 % of
    the entire PWM range" before fine-tuning and "a magnitude of 50 us" after it. A sinusoid of
    amplitude A whose period divides the window gives A (its RMS: A / sqrt(2)); divide by
    :data:`PWM_RANGE_US` for the share of the range.

    Args:
        pwm: PWM pulse widths (..., T, M) or one signal (T,), us.
        dt: sample period, s.
        window_s: moving-average window, s.
        per_motor: return (..., M) per motor instead of the maximum over motors (...,).
    """
    peak = np.max(np.abs(_pwm_residual(pwm, dt, window_s)), axis=-2)
    return peak if per_motor else np.max(peak, axis=-1)


def first_command_mask(pwm: np.ndarray) -> np.ndarray:
    """(T,) True from the first row of ``pwm`` (T, M) that is finite on every motor on (the
    first command; a later gap is kept): the samples a chatter figure is taken over."""
    keep = np.isfinite(np.asarray(pwm, dtype=float)).all(axis=1)
    if keep.any():
        keep[np.argmax(keep):] = True
    return keep


def settled_mask(t: np.ndarray, t_start: float, t_end: float,
                 settled_fraction: float = 0.5) -> np.ndarray:
    """(T,) the samples of the phase [t_start, t_end] (s) after its first ``1 -
    settled_fraction``: by default its second half, the "steady state" of a steady-state offset
    (a full flight's hover, rectangle and figure eight phases last 30-40 s, so their second
    half starts 15-20 s in, after the paper's figure-eight height error "was reduced within the
    first 10 s")."""
    f = float(settled_fraction)
    if not 0.0 < f <= 1.0:
        raise ValueError(f"settled_fraction = {settled_fraction!r}; allowed: 0 < f <= 1")
    return time_mask(t, t_end - f * (t_end - t_start), t_end)


def mean_offset(actual: np.ndarray, reference: np.ndarray,
                mask: np.ndarray | None = None) -> np.ndarray:
    """The signed mean of ``actual - reference`` (..., T) over the time axis (last), on the
    ``mask`` (T,) samples if given; NaN where no sample is selected."""
    e = np.asarray(actual, dtype=float) - np.asarray(reference, dtype=float)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (e.shape[-1],):
            raise ValueError(f"mask must have shape ({e.shape[-1]},), got {m.shape}")
        e = e[..., m]
    if e.shape[-1] == 0:
        return np.full(e.shape[:-1], np.nan)
    return np.mean(e, axis=-1)


def altitude_offset_cm(z_ned: np.ndarray, ref_z_ned: np.ndarray,
                       mask: np.ndarray | None = None) -> np.ndarray:
    """The signed mean altitude error, cm, + above the reference (NED z is down, so altitude
    error = -(z - z_ref)): an undershoot of the altitude, as the paper's PID shows it ("a
    consistent undershoot in the altitude", section 4.3.2), is negative."""
    return -100.0 * mean_offset(z_ned, ref_z_ned, mask)


def edge_offset_cm(x: np.ndarray, ref_x: np.ndarray, mask: np.ndarray | None = None,
                   tol_m: float = 1e-3) -> np.ndarray:
    """The signed mean error ``x - ref_x`` (cm, (T,)) where the reference sits on its largest
    value (within ``tol_m``, m) among the ``mask`` samples: on the rectangle the +X edge, where
    the paper's PID showed "a consistent overshoot in +X ... after the first side of the
    rectangle is traced" (section 4.3.2; + is beyond the edge). NaN where the reference moves
    less than 1 cm in the selection (no edge: a hover)."""
    xs = np.asarray(x, dtype=float)
    rs = np.asarray(ref_x, dtype=float)
    sel = np.ones(rs.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if not sel.any() or np.ptp(rs[sel]) < 0.01:
        return np.float64(np.nan)
    edge = sel & (rs >= rs[sel].max() - tol_m)
    return 100.0 * mean_offset(xs, rs, edge)


def pwm_diff_rms(pwm: np.ndarray) -> np.ndarray:
    """RMS of the sample-to-sample PWM change (..., T, 4) -> (...,), us per sample (a cruder,
    rate-dependent chatter figure)."""
    x = np.asarray(pwm, dtype=float)
    d = np.diff(x, axis=-2)
    return np.sqrt(np.mean(d * d, axis=(-2, -1)))
