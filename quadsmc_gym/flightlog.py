"""Fly a controller in an environment to the end and keep everything: :class:`FlightLog`.

(``quadsmc_gym.rollout`` is the function :func:`rollout` of this module.)

``rollout(env, controller, seed=0) -> FlightLog`` works with any controller of the
:class:`~quadsmc_gym.control.base.Controller` protocol (SMC, PID, a wrapped SB3 policy) and any
:class:`~quadsmc_gym.envs.flight.S500FlightEnv` (made by ``gym.make``; wrappers are looked
through). The log holds time series as arrays with a leading time axis T and saves to an open
format: ``.npz`` (NumPy; every array under its name plus a JSON ``meta`` string) with a CSV export
of the scalar columns. Logs are read without pickle (``allow_pickle=False``): loading a file
runs no code from it. A file that cannot be read as a complete log of this format -- empty,
truncated, a flipped byte, a missing or misshapen array, unreadable ``meta`` -- raises
:class:`CorruptLogError` naming the file. So does anything hostile under a log's name, before
it can hang, exhaust or crash the reader: a directory, a FIFO (which would block the reader),
a socket or a device (only regular files are opened, and never blocking); a ``meta`` longer
than :data:`MAX_META_CHARS` or nested deeper than :data:`MAX_META_DEPTH`; an array whose
declared size exceeds what the archive holds, what deflate could expand its bytes to, or
:data:`MAX_ROWS` rows (each checked from the members' headers, before anything is allocated).

The world the flight flew in (:mod:`quadsmc_gym.world.lab`) is in ``meta["world"]``: its
:meth:`~quadsmc_gym.world.lab.World.describe` as JSON data (``name`` and every part's fields).
A log written before the world was recorded has no such key: :attr:`FlightLog.world` is then
None (unknown, not assumed ``"ideal"``), and the paper runner's cache treats such a log as
flown with other settings (its cache key differs) and flies it again.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from quadsmc_gym._io import atomic_write
from quadsmc_gym.metrics import pwm_chatter, time_mask, tracking_rms

__all__ = ["MAX_META_CHARS", "MAX_META_DEPTH", "MAX_ROWS", "CorruptLogError", "FlightLog",
           "loads_json", "open_regular_file", "rollout", "world_record"]

FORMAT_VERSION = 1
MAX_ROWS = 1 << 22
"""Most rows (control ticks + 1) a log holds: 4,194,304, the longest flight a log can hold
(4.6 h at the default 250 Hz, 8.7 min at the top control rate, 8 kHz; 2.6 GB of series).
:meth:`FlightLog.save` refuses a longer one and :meth:`FlightLog.load` a file declaring one."""
MAX_META_CHARS = 1 << 20
"""Longest ``meta`` JSON a log holds, characters (a flight's is a few thousand)."""
MAX_META_DEPTH = 64
"""Deepest nesting of lists and objects in a log's ``meta`` (a flight's is about 5)."""
_DEFLATE_RATIO = 1100
"""deflate expands a stream at most about 1032-fold (258 bytes per 2-bit code): a zip member's
declared size above this many times its stored bytes is a lie."""
_COLUMNS = {"t": 0, "ref_yaw": 0, "reward": 0, "motors": 4, "motors_applied": 4, "pwm": 4,
            "sliding": 6, "err": 6, "err_rate": 6}
"""Columns of each series that is not (T, 3): 0 for a 1-D series (T,)."""


class CorruptLogError(ValueError):
    """A file is not a readable, complete :class:`FlightLog`; ``path`` names it."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path} is not a readable FlightLog (.npz): {reason}")


# ---------------------------------------------------------------------- reading untrusted files
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"))


def _not_regular(mode: int) -> str:
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    return f"{kind}, not a regular file"


def open_regular_file(path: str | os.PathLike, max_bytes: int | None = None) -> BinaryIO:
    """Open ``path`` for binary reading if it is a regular file (a symlink to one counts) of at
    most ``max_bytes`` bytes; never blocks (``O_NONBLOCK``: a FIFO put in its place after the
    check is seen by ``fstat`` and refused, not waited on).

    Raises:
        FileNotFoundError, PermissionError: no such file / not allowed to read it.
        ValueError: a directory, FIFO, socket or device, or a file over ``max_bytes`` (the
            message says which).
    """
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):  # (checked before opening: opening a FIFO would block)
        raise ValueError(_not_regular(mode))
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(path, flags)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(_not_regular(st.st_mode))
        if max_bytes is not None and st.st_size > max_bytes:
            raise ValueError(f"{st.st_size} bytes, more than the {max_bytes} allowed")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')


def loads_json(text: str, max_chars: int, max_depth: int) -> Any:
    """``json.loads(text)`` for untrusted text: at most ``max_chars`` characters and
    ``max_depth`` levels of nested lists and objects, both checked before parsing (a deep
    nesting would otherwise escape as RecursionError).

    Raises:
        ValueError: too long, too deep, or not JSON (the message says which).
    """
    if len(text) > max_chars:
        raise ValueError(f"{len(text)} characters of JSON, more than the {max_chars} allowed")
    # depth: the running count of brackets outside strings (an unterminated string only
    # overcounts, and is not JSON anyway)
    code = np.frombuffer(_JSON_STRING.sub('""', text).encode("utf-8", "replace"), np.uint8)
    step = (np.isin(code, (ord("["), ord("{"))).astype(np.int64)
            - np.isin(code, (ord("]"), ord("}"))))
    depth = int(np.cumsum(step).max(initial=0))
    if depth > max_depth:
        raise ValueError(f"JSON nested {depth} levels deep, more than the {max_depth} allowed")
    try:
        return json.loads(text)
    except RecursionError as exc:  # (a parser deeper than its stack: not expected below depth)
        raise ValueError("JSON nested too deep to parse") from exc


def _npy_header(member: BinaryIO) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """The shape, Fortran order, dtype and header length of an ``.npy`` stream (format 1.0 or
    2.0, as ``np.save`` writes; numpy's parser, which reads no code)."""
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
    else:
        raise ValueError(f".npy format version {version}")
    return shape, fortran, dtype, member.tell()


@dataclass
class FlightLog:
    """Time series of one flight (leading axis T = number of control ticks + 1).

    Attributes:
        t: time, s, (T,).
        pos, vel, euler, rates: truth, NED m, m/s, rad, FRD rad/s, (T, 3).
        est_pos, est_vel, est_euler, est_rates: the estimate the controller saw, (T, 3).
        ref_pos, ref_vel: reference position and velocity, NED, (T, 3).
        ref_yaw: reference yaw, rad, (T,).
        motors: commanded motor factors, (T, 4) (row 0: zeros, before the first command).
        motors_applied: motor factors the ESCs applied, (T, 4).
        pwm: commanded PWM, us, (T, 4) (NaN where the controller reports none).
        dob_force: observer force estimate, N, world NED, (T, 3) (NaN without an observer).
        dob_torque: observer torque estimate, N m, body FRD, (T, 3) (NaN without an observer).
        sliding: sliding variables s of x, y, z, roll, pitch, yaw, (T, 6) (NaN if none).
        err, err_rate: the SMC's tracking errors e and de/dt of the same six axes (m, rad;
            m/s, rad/s), (T, 6) (NaN if none): the phase portraits of Figures 12-17.
        wind: air velocity at the vehicle, NED m/s, (T, 3).
        payload_pos, payload_vel: payload ball, NED, (T, 3) (NaN without a payload).
        reward: reward of the tick that ended at this row, (T,) (row 0: 0).
        meta: controller, env id and kwargs, world, seed, termination, package version.
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    est_pos: np.ndarray
    est_vel: np.ndarray
    est_euler: np.ndarray
    est_rates: np.ndarray
    ref_pos: np.ndarray
    ref_vel: np.ndarray
    ref_yaw: np.ndarray
    motors: np.ndarray
    motors_applied: np.ndarray
    pwm: np.ndarray
    dob_force: np.ndarray
    dob_torque: np.ndarray
    sliding: np.ndarray
    err: np.ndarray
    err_rate: np.ndarray
    wind: np.ndarray
    payload_pos: np.ndarray
    payload_vel: np.ndarray
    reward: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def world(self) -> dict[str, Any] | None:
        """The world flown, as :meth:`~quadsmc_gym.world.lab.World.describe` data (``["name"]``:
        ``"lab"``, ``"ideal"``, ...), or None for a log that did not record it."""
        w = self.meta.get("world")
        return w if isinstance(w, dict) else None

    @property
    def crashed(self) -> bool:
        """True if the episode terminated (crash or invalid action) before its end."""
        return bool(self.meta.get("terminated", False))

    def metrics(self, window: tuple[float, float] | None = None) -> dict[str, float | bool]:
        """The paper's table entries over ``window`` (s; default the whole flight).

        Keys ``rms_x_cm, rms_y_cm, rms_z_cm, rms_roll_deg, rms_pitch_deg, rms_yaw_deg``
        (roll and pitch errors are against level, as the paper's logs report the attitude
        error of a vehicle that should fly level), ``pos_total_cm, att_total_deg`` (eq. 16) and
        ``pwm_chatter_us`` (:func:`quadsmc_gym.metrics.pwm_chatter` of the commanded PWM, us;
        NaN where the controller reports no PWM or the window holds too few samples) and
        ``crashed`` (bool).
        """
        mask = None if window is None else time_mask(self.t, *window)
        ref_att = np.zeros_like(self.euler)
        ref_att[:, 2] = self.ref_yaw
        rms = tracking_rms(self.pos, self.ref_pos, self.euler, ref_att, mask=mask).as_dict()
        out = {("rms_" + k if not k.endswith("total_cm") and not k.endswith("total_deg") else k):
               float(v) for k, v in rms.items()}
        out["pwm_chatter_us"] = self._chatter(mask)
        out["crashed"] = self.crashed
        return out

    def _chatter(self, mask: np.ndarray | None) -> float:
        """PWM chatter (us) over ``mask`` (None: the whole flight) from the first commanded
        PWM on (row 0, the start, has none), or NaN where the controller reports no PWM."""
        keep = np.isfinite(self.pwm).all(axis=1)
        keep[np.argmax(keep):] = True  # a gap after the first command is not skipped
        if mask is not None:
            keep &= mask
        pwm = self.pwm[keep]
        if self.t.size < 2 or not pwm.size or not np.isfinite(pwm).all():
            return float("nan")
        try:
            return float(pwm_chatter(pwm, float(self.t[1] - self.t[0])))
        except ValueError:  # fewer samples than one chatter window
            return float("nan")

    # ------------------------------------------------------------------ persistence
    def _arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}

    def save(self, path: str | os.PathLike) -> Path:
        """Write the log to ``path`` (``.npz``), atomically (a temp file renamed into place).

        Raises:
            ValueError: not a ``.npz`` name, or more than :data:`MAX_ROWS` rows.
        """
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"FlightLog.save writes .npz files, got {path.name!r}")
        if self.t.shape[0] > MAX_ROWS:
            raise ValueError(f"FlightLog.save: {self.t.shape[0]} rows; allowed: at most "
                             f"MAX_ROWS = {MAX_ROWS} (the longest flight a log holds)")
        meta = dict(self.meta, format_version=FORMAT_VERSION)
        with atomic_write(path, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta, default=str)),
                                **self._arrays())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> FlightLog:
        """Read a log written by :meth:`save`, without pickle, and only from a regular file
        whose declared contents fit it (module docstring).

        Raises:
            FileNotFoundError, PermissionError: no such file / not allowed to read it.
            CorruptLogError: anything else that keeps the file from being a complete log of
                this format (module docstring).
        """
        path = Path(path)
        names = [f.name for f in fields(cls) if f.name != "meta"]
        try:
            with open_regular_file(path) as fh:
                meta_text, data = cls._read_members(path, fh, names)
        except (FileNotFoundError, PermissionError, CorruptLogError):
            raise
        except Exception as exc:  # zlib.error, BadZipFile, EOFError, ValueError, MemoryError...
            raise CorruptLogError(path, f"{type(exc).__name__}: {exc}") from exc
        try:
            meta = loads_json(meta_text, MAX_META_CHARS, MAX_META_DEPTH)
        except ValueError as exc:
            raise CorruptLogError(path, f"meta is not JSON ({exc})") from exc
        if not isinstance(meta, dict):
            raise CorruptLogError(path, "meta is not a JSON object")
        if meta.get("format_version") != FORMAT_VERSION:
            raise CorruptLogError(path, f"FlightLog format {meta.get('format_version')!r}, this "
                                        f"version reads {FORMAT_VERSION}")
        return cls(**data, meta=meta)

    @staticmethod
    def _read_members(path: Path, fh: BinaryIO,
                      names: list[str]) -> tuple[str, dict[str, np.ndarray]]:
        """``meta`` and the arrays ``names`` of the archive ``fh``. Every member's header is
        checked first (its dtype, its shape against ``t``'s and :data:`MAX_ROWS`, its declared
        bytes against the member's size and deflate's ratio), so nothing is allocated for a
        shape the file cannot hold; members of other names are not read."""
        with zipfile.ZipFile(fh) as zf:
            members = {i.filename: i for i in zf.infolist()}
            missing = [n for n in ["meta", *names] if f"{n}.npy" not in members]
            if missing:
                raise CorruptLogError(path, f"missing {missing}")
            heads = {}
            for n in ["meta", *names]:
                info = members[f"{n}.npy"]
                if info.file_size > _DEFLATE_RATIO * info.compress_size + 1024:
                    raise CorruptLogError(path, f"{n} declares {info.file_size} bytes in "
                                                f"{info.compress_size} stored: more than "
                                                "deflate can expand them to")
                with zf.open(info) as m:
                    heads[n] = _npy_header(m)
            t_shape = heads["t"][0]
            rows = t_shape[0] if len(t_shape) == 1 else -1
            if rows > MAX_ROWS:
                raise CorruptLogError(path, f"t declares {rows} rows, more than MAX_ROWS = "
                                            f"{MAX_ROWS} (the longest flight a log holds)")
            for n, (shape, _, dtype, header) in heads.items():
                if dtype.hasobject:
                    raise CorruptLogError(path, f"{n} holds Python objects, which only pickle "
                                                "could read (logs are read without pickle)")
                if n == "meta":
                    if shape != () or dtype.kind != "U" or dtype.itemsize > 4 * MAX_META_CHARS:
                        raise CorruptLogError(path, f"meta is a {shape} {dtype} array, expected "
                                                    f"a JSON string of at most {MAX_META_CHARS} "
                                                    "characters")
                else:
                    cols = _COLUMNS.get(n, 3)
                    want = (rows,) if cols == 0 else (rows, cols)
                    if shape != want or dtype.kind != "f":
                        raise CorruptLogError(path, f"{n} has shape {shape} dtype {dtype}, "
                                                    f"expected {want} float")
                declared = math.prod(shape) * dtype.itemsize
                held = members[f"{n}.npy"].file_size - header
                if declared != held:
                    raise CorruptLogError(path, f"{n} declares {declared} bytes of data, its "
                                                f"archive member holds {held}")
            data = {}
            for n in ["meta", *names]:
                with zf.open(members[f"{n}.npy"]) as m:
                    data[n] = np.lib.format.read_array(m, allow_pickle=False)
                    if m.read(1):  # (and the end of the member checks its CRC)
                        raise CorruptLogError(path, f"{n} has data past its array")
        return str(data.pop("meta")), data

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Export every series as columns (``pos_x``, ``motors_1``, ...) to a CSV file."""
        path = Path(path)
        cols: dict[str, np.ndarray] = {}
        for name, a in self._arrays().items():
            if a.ndim == 1:
                cols[name] = a
            else:
                labels = ("x", "y", "z") if a.shape[1] == 3 else [str(i + 1) for i in
                                                                   range(a.shape[1])]
                for j, lab in enumerate(labels):
                    cols[f"{name}_{lab}"] = a[:, j]
        header = ",".join(cols)
        table = np.column_stack(list(cols.values()))
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.9g")
        return path


def rollout(env: Any, controller: Any, seed: int | None = 0, max_steps: int | None = None,
            options: dict[str, Any] | None = None) -> FlightLog:
    """Fly ``controller`` in ``env`` from ``reset(seed)`` to termination or truncation.

    The env's own plant, sensor model, reference and task are flown by the closed-loop driver
    (:func:`quadsmc_gym.closed_loop.fly`): the numbers are those of stepping the env with the
    controller's commands, tick by tick (tested), without the Gymnasium bookkeeping of each
    step. Afterwards the env must be reset before it is stepped again.

    Args:
        env: an ``S500FlightEnv`` or a Gymnasium wrapper around one.
        controller: anything with ``reset(n)``, ``act(Observation) -> (1, 4)``, ``status()``.
        seed: the episode seed (wind, sensor noise, domain randomisation), an integer >= 0
            or None.
        max_steps: stop after this many ticks, an integer >= 0 (None: the episode's natural
            end).
        options: passed to ``env.reset``.
    """
    from quadsmc_gym.closed_loop import fly
    from quadsmc_gym.envs.flight import S500FlightEnv
    from quadsmc_gym.validation import ArgumentTypeError, positive_int

    base = env.unwrapped
    if not isinstance(base, S500FlightEnv):
        raise ValueError(f"rollout needs an S500FlightEnv (or a wrapper of one), got "
                         f"{type(base).__name__}")
    limit = base.max_steps if max_steps is None else positive_int("max_steps", max_steps, 0)
    if seed is not None:
        seed = positive_int("seed", seed, 0)
    for method in ("reset", "act"):
        if not callable(getattr(controller, method, None)):
            raise ArgumentTypeError(f"controller = {controller!r} has no {method}() method; "
                                    "allowed: a controller with reset(n), act(Observation) -> "
                                    "(1, 4) and status()")
    env.reset(seed=seed, options=options)
    controller.reset(1)
    ticks = min(limit, base.max_steps)
    rec = fly(base.plant, base.sensors, controller, base.reference_rows(ticks), base.task_rules,
              base.truth, ticks=ticks, dt=base.dt_control, estimate=base.estimate, stop="any",
              record_estimate=True, record_status=True, record_wind=True)
    base._truth = base._estimate = None  # the env's episode was flown here: reset() to reuse
    truth = rec.truth
    nan3 = np.full((rec.t.size, 3), np.nan)
    arrays = {
        "t": rec.t,
        **{k: truth[k][:, 0] for k in ("pos", "vel", "euler", "rates")},
        **{f"est_{k}": rec.est[k][:, 0] for k in ("pos", "vel", "euler", "rates")},
        "ref_pos": rec.ref[:, 0, 0:3], "ref_vel": rec.ref[:, 0, 3:6],
        "ref_yaw": rec.ref[:, 0, 9],
        "motors": rec.cmd[:, 0], "motors_applied": truth["motors"][:, 0],
        **{k: v[:, 0] for k, v in rec.status.items()},
        "wind": rec.wind[:, 0] if rec.wind is not None else nan3,
        "payload_pos": truth["payload_pos"][:, 0] if "payload_pos" in truth else nan3,
        "payload_vel": truth["payload_vel"][:, 0] if "payload_vel" in truth else nan3,
        "reward": rec.reward[:, 0],
    }
    terminated = bool(rec.terminated[0])
    from quadsmc_gym._version import __version__

    meta = {
        "controller": type(controller).__name__,
        "env": getattr(getattr(env, "spec", None), "id", None),
        "env_kwargs": {k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                       for k, v in base._init_kwargs.items()},
        "world": world_record(base.world),
        "seed": seed,
        "steps": rec.ticks,
        "terminated": terminated,
        "truncated": (not terminated) and rec.ticks >= base.max_steps,
        "termination": rec.reasons[0],
        "quadsmc_gym_version": __version__,
    }
    return FlightLog(**{k: np.ascontiguousarray(v, dtype=float) for k, v in arrays.items()},
                     meta=meta)


def world_record(world: Any) -> dict[str, Any]:
    """A world's :meth:`~quadsmc_gym.world.lab.World.describe` as plain JSON data (tuples as
    lists), as a log's ``meta["world"]`` holds it before and after a save/load round trip."""
    from quadsmc_gym.world.lab import get_world

    return json.loads(json.dumps(get_world(world).describe()))
