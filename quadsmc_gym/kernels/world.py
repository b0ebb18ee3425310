"""Compiled per-tick kernels of the world models: the sensor model, the fan jet and the chamber
turbulence (:mod:`quadsmc_gym.world`).

Each kernel loops over the vehicles and does one vehicle's arithmetic with the same operations,
in the same order, as the numpy reference in the world modules, so its numbers do not depend on
N or on the vehicle's place in the batch. The transcendental functions are the exception: numpy's
float64 ``exp``, ``log`` and ``tanh`` are its own SIMD implementations on x86-64 with AVX-512
(SVML), which differ from libm's (what a kernel calls) by an ulp in 0.3-30 % of arguments. The
kernels therefore come in phases around them: a phase writes the arguments into a contiguous work
block, the caller applies numpy's ufunc in place (elementwise: a vehicle's value does not depend
on the batch), and the next phase reads the results. With that, every path here is bit-identical
to its reference (``tests/test_kernels_world.py``); ``sqrt``, ``floor`` and ``fmod`` are exact in
both.

numpy's ``maximum``/``minimum`` return their second argument when the two compare equal (so
``maximum(-0.0, 0.0)`` is ``+0.0``) and ``clip`` keeps the value; :func:`npmax`, :func:`npmin` and
:func:`npclip` do the same, so even the signs of zeros agree.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc_gym.kernels import njit
from quadsmc_gym.kernels.streams import circle_times, inline, normal_block, unit, word

__all__ = ["FAN_PARAMS", "FAN_ROWS", "SENSOR_WORK", "TURB_PARAMS", "TW_ROWS", "all_finite",
           "fan_out", "fan_prep", "npclip", "npmax", "npmin", "sensor_measure", "turb_finish",
           "turb_mid", "turb_prep", "wrap_angle"]

PI = math.pi
TWO_PI = 2.0 * math.pi


@inline
def npmax(a, b):  # type: ignore[no-untyped-def]
    """np.maximum of two floats (NaN propagates; equal values give b)."""
    if a != a:
        return a
    return a if a > b else b


@inline
def npmin(a, b):  # type: ignore[no-untyped-def]
    """np.minimum of two floats (NaN propagates; equal values give b)."""
    if a != a:
        return a
    return a if a < b else b


@inline
def npclip(x, lo, hi):  # type: ignore[no-untyped-def]
    """np.clip of a float."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@inline
def wrap_angle(a):  # type: ignore[no-untyped-def]
    """The sensor model's ``_wrap``: ``(a + pi) % (2 pi) - pi`` where ``|a| > pi`` (numpy's
    float remainder: fmod, then the sign fix-up), else ``a``."""
    if not abs(a) > PI:
        return a
    x = a + PI
    mod = np.fmod(x, TWO_PI)
    if mod != 0.0:
        if mod < 0.0:  # the divisor 2 pi is positive
            mod += TWO_PI
    else:
        mod = 0.0  # copysign(0, 2 pi)
    return mod - PI


@njit
def all_finite(a):  # type: ignore[no-untyped-def]
    """np.isfinite(a).all() of a C-contiguous 2-D float64 array."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


# ---------------------------------------------------------------------------------- sensors
SENSOR_WORK = 4
"""Columns of the sensor's per-vehicle float block before the filter states: scale (1),
drift (3)."""


@njit
def sensor_measure(pos, vel, euler, rates, rows, pick, keys, counters, log_u, fs, ring, head,
                   fresh, cfg, icfg, out):  # type: ignore[no-untyped-def]
    """One :meth:`SensorModel.measure` for rows ``rows`` (int64, R) into out (4, R, 3).

    pos/vel/euler/rates: truth (R or N, 3), row ``rows[i]`` if ``pick`` else ``i``.
    keys/counters: the noise streams (N,); log_u (R, m) = log of this tick's radius uniforms.
    fs (N, 4 + 2 F + 6): scale, drift (3), z1 (F), z2 (F), previous euler (3), unwrapped euler
    (3). ring (L, N, 12), head (N,) int, fresh (N,) bool.
    cfg: drift a, drift innovation factor, b0, b1, b2, a1, a2, 1 - b0, b2 - a2, channel stds.
    icfg: has drift, number of noise channels, their first columns (4), F, filtered columns.
    """
    nr = rows.shape[0]
    L = ring.shape[0]
    has_drift = icfg[0]
    n_noise = icfg[1]
    nf = icfg[6]
    m = log_u.shape[1]
    n_draw = 3 * (n_noise + has_drift)
    drift_a = cfg[0]
    drift_c = cfg[1]
    b0 = cfg[2]
    b1 = cfg[3]
    b2 = cfg[4]
    a1 = cfg[5]
    a2 = cfg[6]
    omb0 = cfg[7]
    b2ma2 = cfg[8]
    o_z1 = SENSOR_WORK
    o_z2 = o_z1 + nf
    o_ep = o_z2 + nf
    o_eu = o_ep + 3
    x = np.empty(12)
    z = np.empty(2 * m + 1)
    zc = np.empty((nr, m))
    zs = np.empty((nr, m))
    if n_draw > 0:
        normal_block(keys, counters, rows, log_u, zc, zs)
    for i in range(nr):
        r = rows[i]
        src = r if pick else i
        for j in range(3):
            x[j] = pos[src, j]
            x[3 + j] = vel[src, j]
            x[6 + j] = euler[src, j]
            x[9 + j] = rates[src, j]
        f = fresh[r]
        if n_draw > 0:
            for j in range(m):
                z[j] = zc[i, j]
                z[m + j] = zs[i, j]
            counters[r] += np.uint64(2 * m)
            scale = fs[r, 0]
            for j in range(n_draw):
                z[j] *= scale
            k = 0
            if has_drift:
                for j in range(3):
                    z[j] *= drift_c
                    d = fs[r, 1 + j] * drift_a
                    d += z[j]
                    fs[r, 1 + j] = d
                k = 3
            for j in range(3):
                x[j] += fs[r, 1 + j]
            for ch in range(n_noise):
                col = icfg[2 + ch]
                std = cfg[9 + ch]
                for j in range(3):
                    x[col + j] += z[k + j] * std
                k += 3
        else:
            for j in range(3):
                x[j] += fs[r, 1 + j]
        # unwrap the angles (the filter never sees a 2 pi jump)
        for j in range(3):
            e = x[6 + j]
            if f:
                u = e
            else:
                u = fs[r, o_eu + j] + wrap_angle(e - fs[r, o_ep + j])
            fs[r, o_ep + j] = e
            fs[r, o_eu + j] = u
            x[6 + j] = u
        for q in range(nf):
            col = icfg[7 + q]
            xv = x[col]
            if f:  # steady state at a row's first sample
                z1 = omb0 * xv
                z2 = b2ma2 * xv
            else:
                z1 = fs[r, o_z1 + q]
                z2 = fs[r, o_z2 + q]
            y = b0 * xv + z1
            fs[r, o_z1 + q] = b1 * xv - a1 * y + z2
            fs[r, o_z2 + q] = b2 * xv - a2 * y
            x[col] = y
        for j in range(3):
            x[6 + j] = wrap_angle(x[6 + j])
        if L == 1:
            for j in range(3):
                out[0, i, j] = x[j]
                out[1, i, j] = x[3 + j]
                out[2, i, j] = x[6 + j]
                out[3, i, j] = x[9 + j]
        else:
            h = head[r] + 1  # (head + 1) % L without an integer division (0 <= head < L)
            if h >= L:
                h = 0
            head[r] = h
            for j in range(12):
                ring[h, r, j] = x[j]
            if f:  # until a row's buffer has filled, its oldest is repeated
                for s in range(L):
                    for j in range(12):
                        ring[s, r, j] = x[j]
            o = h + 1
            if o >= L:
                o = 0
            for j in range(3):
                out[0, i, j] = ring[o, r, j]
                out[1, i, j] = ring[o, r, 3 + j]
                out[2, i, j] = ring[o, r, 6 + j]
                out[3, i, j] = ring[o, r, 9 + j]
        fresh[r] = False


# ---------------------------------------------------------------------------------- fan jet
FAN_PARAMS = ("px", "py", "pz", "e0", "e1", "e2", "diameter", "core_length", "spread_rate",
              "min_width", "exit_speed", "has_chamber", "hx", "hy", "height", "wall_layer",
              "t_on", "t_off", "ramp_time", "four_minus_pi", "sqrt_pi", "half_diameter")
"""Layout of the fan parameter vector (FanJet._kernel_params)."""

# Work blocks are (rows, N) float64, one row per per-vehicle quantity, so that the block of
# arguments a numpy ufunc is applied to is one contiguous (k, N) array.
# The fan's rows, from a base row b: b the Gaussian's exp argument (then exp), b + 1..b + 6 the
# walls' tanh arguments (then tanh), b + 7 the switch factor, b + 8 the centreline ratio.
FAN_ROWS = 9


@inline
def fan_switch(t, fp):  # type: ignore[no-untyped-def]
    """FanJet._switch of one time."""
    t_on = fp[16]
    t_off = fp[17]
    ramp = fp[18]
    on = (t >= t_on) and (t < t_off + ramp)
    if ramp == 0.0:
        return 1.0 if (on and t < t_off) else 0.0
    up = npmin((t - t_on) / ramp, 1.0)
    down = npclip((t_off + ramp - t) / ramp, 0.0, 1.0)
    return npmin(up, down) if on else 0.0


@inline
def fan_tuple(fp):  # type: ignore[no-untyped-def]
    """The fan parameter vector as a tuple (passed to the row helpers by value: an array
    argument would cost an atomic reference-count pair per vehicle)."""
    return (fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7], fp[8], fp[9], fp[10],
            fp[11], fp[12], fp[13], fp[14], fp[15], fp[16], fp[17], fp[18], fp[19], fp[20],
            fp[21])


@inline
def fan_row_prep(p0, p1, p2, t, fp):  # type: ignore[no-untyped-def]
    """Fan phase 1 of one vehicle (fp: :func:`fan_tuple`): (the Gaussian's exp argument, the
    six walls' tanh arguments, the switch factor, the centreline ratio)."""
    e0 = fp[3]
    e1 = fp[4]
    e2 = fp[5]
    dia = fp[6]
    xc = fp[7]
    d0 = p0 - fp[0]
    d1 = p1 - fp[1]
    d2 = p2 - fp[2]
    x = d0 * e0 + d1 * e1 + d2 * e2
    q0 = d0 - x * e0
    q1 = d1 - x * e1
    q2 = d2 - x * e2
    r = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    sig = npmax(fp[8] * x, fp[9])
    disc = npmax(dia * dia - fp[19] * sig * sig, 0.0)
    rc = 0.5 * (math.sqrt(disc) - fp[20] * sig)
    if x >= xc:
        rc = 0.0
    else:
        rc = npclip(rc, 0.0, fp[21])
    excess = npmax(r - rc, 0.0)
    qq = excess / sig
    arg = npmin(0.5 * (qq * qq), 300.0)
    t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    if fp[11] != 0.0:
        hx = fp[12]
        hy = fp[13]
        wl = fp[15]
        t0 = npmax(hx - p0, 0.0) / wl
        t1 = npmax(hx + p0, 0.0) / wl
        t2 = npmax(hy - p1, 0.0) / wl
        t3 = npmax(hy + p1, 0.0) / wl
        t4 = npmax(-p2, 0.0) / wl
        t5 = npmax(fp[14] + p2, 0.0) / wl
    cr = 0.0 if x < 0.0 else xc / npmax(x, xc)
    return -arg, t0, t1, t2, t3, t4, t5, fan_switch(t, fp), cr


@inline
def fan_row_velocity(p0, p1, p2, fp, ex, t0, t1, t2, t3, t4, t5, s,
                     cr):  # type: ignore[no-untyped-def]
    """Fan phase 2 of one vehicle: ex = exp(arg), t0..t5 = tanh(...), s, cr from phase 1. The
    steady velocity times the switch factor (FanJet.velocity's general case; the steady
    velocity itself where the switch is 1, bit for bit)."""
    sp = fp[10] * (cr * ex)
    v0 = sp * fp[3]
    v1 = sp * fp[4]
    v2 = sp * fp[5]
    if fp[11] != 0.0:
        v0 *= t0 * t1
        v1 *= t2 * t3
        v2 *= t4 * t5
        hx = fp[12]
        hy = fp[13]
        dmin = npmin(npmin(npmin(npmin(npmin(hx - p0, hx + p0), hy - p1), hy + p1), -p2),
                     fp[14] + p2)
        if dmin < 0.0:  # outside the chamber
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
    return s * v0, s * v1, s * v2


@inline
def _times_ok(tt):  # type: ignore[no-untyped-def]
    for i in range(tt.shape[0]):
        if not math.isfinite(tt[i]):
            return False
    return True


@inline
def _pos_ok(p):  # type: ignore[no-untyped-def]
    for i in range(p.shape[0]):
        for j in range(3):
            if not math.isfinite(p[i, j]):
                return False
    return True


@njit
def fan_prep(p, tt, t, fp, w):  # type: ignore[no-untyped-def]
    """Phase 1 of FanJet.velocity (tt (N,) per-vehicle times, or empty: the float t for all)
    into w (FAN_ROWS, N). Returns -1 (a position is not finite), -2 (a time is not finite),
    0 (the fan is off for every vehicle) or 1."""
    per_row = tt.shape[0] > 0
    if not _pos_ok(p):
        return -1
    if per_row and not _times_ok(tt):
        return -2
    f = fan_tuple(fp)
    any_on = False
    for i in range(p.shape[0]):
        (w[0, i], w[1, i], w[2, i], w[3, i], w[4, i], w[5, i], w[6, i], w[7, i],
         w[8, i]) = fan_row_prep(p[i, 0], p[i, 1], p[i, 2], tt[i] if per_row else t, f)
        if w[7, i] != 0.0:
            any_on = True
    return 1 if any_on else 0


@njit
def fan_out(p, fp, w, out):  # type: ignore[no-untyped-def]
    """Phase 2 of FanJet.velocity (after exp of w[0], tanh of w[1:7]) into out (N, 3)."""
    f = fan_tuple(fp)
    for i in range(p.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = fan_row_velocity(
            p[i, 0], p[i, 1], p[i, 2], f, w[0, i], w[1, i], w[2, i], w[3, i], w[4, i], w[5, i],
            w[6, i], w[7, i], w[8, i])


# ---------------------------------------------------------------------------------- turbulence
TURB_PARAMS = ("sigma", "length_scale", "min_convection_speed", "wall_gain", "wall_scale",
               "low_gain", "low_altitude", "jet_intensity", "jet_length_scale", "recirculation",
               "recirculation_speed", "recirculation_layer", "hx", "hy", "height", "has_jet")
"""Layout of the turbulence parameter vector (ChamberTurbulence._kernel_params)."""
# rows of the turbulence work block (TW_ROWS, N): exp arguments 0..2 (recirculation, room
# intensity, the fan's Gaussian), the fan's tanh 3..8, switch 9, centreline ratio 10 (the fan
# block from row 2), the radius uniforms of the next normals 11..14 (room 2, jet 2; then log),
# the OU exp arguments 15..16 (room, jet; then exp), the per-vehicle step, advancing flag,
# vertical mean flow, room intensity, jet intensity coefficient and low-altitude factor, and the
# normals of the OU steps.
TW_EXP, TW_FAN, TW_LOG, TW_A = 0, 2, 11, 15
TW_DT, TW_MOVE, TW_MEAN, TW_ROOM, TW_JET, TW_LOW = 17, 18, 19, 20, 21, 22
TW_NRM = 23  # 23..28: the normals of the OU steps (room n0, n1, n2, jet n0, n1, n2)
TW_FV = 29  # 29..31: with a jet, 0.0 + the fan's velocity (FanJet.velocity's numbers, + 0.0)
TW_ROWS = 32


@njit
def turb_prep(p, tt, t, per_row, common, t_last, tp, fp, keys_r, ctr_r, keys_j, ctr_j, w,
              flags):  # type: ignore[no-untyped-def]
    """Phase 1 of ChamberTurbulence.velocity into the work block w (TW_ROWS, N).

    Validates (positions finite, times finite, time not going backwards) before touching any
    state, then advances the clocks (t_last) and writes each row's step and advancing flag,
    the exp arguments, the fan's phase 1 (with a jet) and the radius uniforms of the advancing
    rows (1 elsewhere, so that their log stays finite).

    per_row False: every row shares the clock ``common`` (NaN: all fresh) and t is a float;
    per_row True: per-row clocks t_last, with tt (N,) the times or, tt empty, t for all.
    flags out: [code, row, advancing rows, all times equal]; code 0 ok, 1 bad position, 2 bad
    time, 3 time went backwards (row: the first such row).
    """
    n = p.shape[0]
    has_jet = tp[15] != 0.0
    flags[0] = 0
    flags[1] = -1
    flags[2] = 0
    flags[3] = 1
    if not _pos_ok(p):
        flags[0] = 1
        return
    arr = tt.shape[0] > 0
    if arr and not _times_ok(tt):
        flags[0] = 2
        return
    if not per_row:
        dt = t - common if not math.isnan(common) else math.nan
        if dt < 0.0:
            flags[0] = 3
            return
        adv = dt > 0.0
        for i in range(n):
            w[TW_DT, i] = dt
            w[TW_MOVE, i] = 1.0 if adv else 0.0
            t_last[i] = t
        flags[2] = n if adv else 0
    else:
        for i in range(n):
            if (tt[i] if arr else t) - t_last[i] < 0.0:
                flags[0] = 3
                flags[1] = i
                return
        t0 = tt[0] if arr else t
        moving = 0
        for i in range(n):
            ti = tt[i] if arr else t
            dt = ti - t_last[i]
            mv = dt > 0.0
            w[TW_DT, i] = dt if mv else 0.0
            w[TW_MOVE, i] = 1.0 if mv else 0.0
            moving += 1 if mv else 0
            t_last[i] = ti
            if ti != t0:
                flags[3] = 0
        flags[2] = moving
    hx = tp[12]
    hy = tp[13]
    height = tp[14]
    for i in range(n):
        p0 = p[i, 0]
        p1 = p[i, 1]
        p2 = p[i, 2]
        if tp[9] != 0.0:
            d = npmax(npmin(hx - abs(p0), hy - abs(p1)), 0.0)
            w[TW_EXP, i] = -d / tp[11]
        else:
            w[TW_EXP, i] = 0.0  # unused; keeps the in-place exp from overflowing
        dw = npmin(npmin(npmin(npmin(hx - p0, hx + p0), hy - p1), hy + p1), height + p2)
        w[TW_EXP + 1, i] = -npmax(dw, 0.0) / tp[4]
        w[TW_LOW, i] = npmax(1.0 - npmax(-p2, 0.0) / tp[6], 0.0)
    if flags[2] > 0:  # the radius uniforms of the next normals (1 on rows that do not move)
        for k in range(2 if has_jet else 1):
            keys = keys_j if k else keys_r
            ctr = ctr_j if k else ctr_r
            for q in range(2):
                row = TW_LOG + 2 * k + q
                for i in range(n):
                    u = unit(word(keys[i], ctr[i] + np.uint64(q + 1)))
                    w[row, i] = u if w[TW_MOVE, i] != 0.0 else 1.0
    if has_jet:  # a loop of its own: inside the one above it runs 3x slower (register spills)
        f = fan_tuple(fp)
        for i in range(n):
            (w[TW_FAN, i], w[TW_FAN + 1, i], w[TW_FAN + 2, i], w[TW_FAN + 3, i],
             w[TW_FAN + 4, i], w[TW_FAN + 5, i], w[TW_FAN + 6, i], w[TW_FAN + 7, i],
             w[TW_FAN + 8, i]) = fan_row_prep(p[i, 0], p[i, 1], p[i, 2], tt[i] if arr else t, f)


@njit
def turb_mid(p, tp, fp, w):  # type: ignore[no-untyped-def]
    """Phase 2, after exp / tanh of the exp and fan rows: the vertical mean flow, the room
    intensity and the jet's intensity coefficient, and the OU exp arguments of the advancing
    rows (0 elsewhere)."""
    has_jet = tp[15] != 0.0
    vmin = tp[2]
    f = fan_tuple(fp)
    b = TW_FAN
    for i in range(p.shape[0]):
        mz = -tp[10] * w[TW_EXP, i] if tp[9] != 0.0 else 0.0
        w[TW_MEAN, i] = mz
        w[TW_ROOM, i] = tp[0] * (1.0 + tp[3] * w[TW_EXP + 1, i] + tp[5] * w[TW_LOW, i])
        u_jet = 0.0
        if has_jet:
            v0, v1, v2 = fan_row_velocity(
                p[i, 0], p[i, 1], p[i, 2], f, w[b, i], w[b + 1, i], w[b + 2, i], w[b + 3, i],
                w[b + 4, i], w[b + 5, i], w[b + 6, i], w[b + 7, i], w[b + 8, i])
            u_jet = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            w[TW_JET, i] = tp[7] * u_jet
            # the jet's velocity for a fan + turbulence sum (SumField: 0 + fan + turbulence;
            # FanJet's all-off zeros are these rows too: 0.0 + 0.0 * v = +0.0)
            w[TW_FV, i] = 0.0 + v0
            w[TW_FV + 1, i] = 0.0 + v1
            w[TW_FV + 2, i] = 0.0 + v2
        if w[TW_MOVE, i] != 0.0:
            dt = w[TW_DT, i]
            w[TW_A, i] = -dt / (tp[1] / npmax(abs(mz), vmin))
            if has_jet:
                w[TW_A + 1, i] = -dt / (tp[8] / npmax(u_jet, vmin))
        else:
            w[TW_A, i] = 0.0
            w[TW_A + 1, i] = 0.0


@njit
def turb_finish(tp, w, xi_r, keys_r, ctr_r, xi_j, keys_j, ctr_j, advance, add_fan,
                out):  # type: ignore[no-untyped-def]
    """Phase 3, after exp of the OU rows and log of the uniform rows: the OU steps of the
    advancing rows, xi <- a xi + sqrt(max(1 - a^2, 0)) n with n the stream's next three normals
    (two Box-Muller pairs, the last sine unused; the counters advance by 4), then out (N, 3) =
    mean + sigma_room xi_room (+ sigma_jet xi_jet); add_fan (with a jet): plus the jet's
    velocity rows TW_FV (the sum 0 + fan + turbulence of SumField, bit for bit). The normals
    are made for every row in loops over the vehicles (they vectorise); the rows that do not
    move discard theirs."""
    n = out.shape[0]
    has_jet = tp[15] != 0.0
    if advance:
        for k in range(2 if has_jet else 1):
            keys = keys_j if k else keys_r
            ctr = ctr_j if k else ctr_r
            b = TW_NRM + 3 * k
            for q in range(2):  # angle uniforms: words 3 and 4
                row = b + q
                for i in range(n):
                    w[row, i] = unit(word(keys[i], ctr[i] + np.uint64(q + 3)))
            lr = TW_LOG + 2 * k
            for i in range(n):  # pair 0: normals 0 (cos) and 2 (sin)
                w[b, i], w[b + 2, i] = circle_times(w[b, i], math.sqrt(w[lr, i] * -2.0))
            for i in range(n):  # pair 1: normal 1 (cos)
                w[b + 1, i] = circle_times(w[b + 1, i], math.sqrt(w[lr + 1, i] * -2.0))[0]
        for k in range(2 if has_jet else 1):
            xi = xi_j if k else xi_r
            ctr = ctr_j if k else ctr_r
            b = TW_NRM + 3 * k
            for i in range(n):
                if w[TW_MOVE, i] != 0.0:
                    a = w[TW_A + k, i]
                    s = math.sqrt(npmax(1.0 - a * a, 0.0))
                    xi[i, 0] = a * xi[i, 0] + s * w[b, i]
                    xi[i, 1] = a * xi[i, 1] + s * w[b + 1, i]
                    xi[i, 2] = a * xi[i, 2] + s * w[b + 2, i]
                    ctr[i] += np.uint64(4)
    for i in range(n):
        room = w[TW_ROOM, i]
        o0 = 0.0 + room * xi_r[i, 0]
        o1 = 0.0 + room * xi_r[i, 1]
        o2 = w[TW_MEAN, i] + room * xi_r[i, 2]
        if has_jet:
            jet = w[TW_JET, i]
            o0 += jet * xi_j[i, 0]
            o1 += jet * xi_j[i, 1]
            o2 += jet * xi_j[i, 2]
        if add_fan and has_jet:
            o0 = w[TW_FV, i] + o0
            o1 = w[TW_FV + 1, i] + o1
            o2 = w[TW_FV + 2, i] + o2
        out[i, 0] = o0
        out[i, 1] = o1
        out[i, 2] = o2
