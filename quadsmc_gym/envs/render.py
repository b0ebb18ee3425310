"""Rendering: RGB frames of the MJCF scene for either backend, and mp4 videos of a flight.

Headless machines need an OpenGL context without a display: set ``MUJOCO_GL=egl`` (Mesa's EGL,
Debian packages ``libegl1`` and ``libegl-mesa0``; GPU drivers work too) or ``MUJOCO_GL=osmesa``
(``libosmesa6``) *before* importing mujoco. ``import quadsmc_gym`` sets ``MUJOCO_GL=egl`` when it
is unset and no ``DISPLAY`` exists. Videos need the ``render`` extra (imageio + imageio-ffmpeg,
which ships its own ffmpeg).

The MuJoCo backend renders its live simulation. The analytic backend has no MuJoCo state: its
truth pose (and payload ball) is written into a kinematic copy of the same scene, so both
backends look alike.
"""

from __future__ import annotations

import errno
import os
import secrets
import struct
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from quadsmc_gym import mjcf_names as names
from quadsmc_gym.contracts import State
from quadsmc_gym.frames import mj_quat_from_euler, ned_to_mj

__all__ = ["SceneRenderer", "check_mp4", "write_video"]


class SceneRenderer:
    """Render vehicle 0 of a plant with a named camera (``chase``, ``top``, ``front``,
    ``side``).

    Args:
        plant: a MujocoPlant (rendered live) or an AnalyticPlant (pose copied into the scene).
        size: (height, width) in pixels.
        payload: the scenario's payload name (for the analytic backend's scene).
    """

    def __init__(self, plant: Any, size: tuple[int, int] = (480, 640),
                 payload: Any = None) -> None:
        self.plant = plant
        h, w = (int(size[0]), int(size[1]))
        if h < 16 or w < 16:
            raise ValueError(f"render size {size!r} must be at least 16 x 16 pixels")
        self._live = hasattr(plant, "get_data")
        if self._live:
            self.model = plant.get_model(0)
            self.data = None
        else:
            from quadsmc_gym.plant.mujoco_scene import build_model

            self.model = build_model(plant.vehicle, payload, string="tendon")
            self.data = mujoco.MjData(self.model)
            jv = self.model.joint(names.VEHICLE_JOINT)
            self._qv = int(jv.qposadr[0])
            self._qb = (int(self.model.joint(names.PAYLOAD_JOINT).qposadr[0])
                        if payload is not None else None)
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, w)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, h)
        try:
            self._renderer = mujoco.Renderer(self.model, h, w)
        except mujoco.FatalError as exc:  # no OpenGL context: the backend mujoco chose
            raise RuntimeError(gl_context_help(exc)) from exc
        self._window: Any = None

    def render(self, state: State | None = None, camera: str = "chase") -> np.ndarray:
        """An RGB frame (H, W, 3) uint8 of the current state."""
        if camera not in names.CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; allowed: {', '.join(names.CAMERAS)}")
        if self._live:
            data = self.plant.get_data(0)
        else:
            if state is None:
                state = self.plant.state
            data = self.data
            data.qpos[self._qv:self._qv + 3] = ned_to_mj(state.pos[0])
            data.qpos[self._qv + 3:self._qv + 7] = mj_quat_from_euler(state.euler[0])
            if self._qb is not None and state.payload_pos is not None:
                data.qpos[self._qb:self._qb + 3] = ned_to_mj(state.payload_pos[0])
                data.qpos[self._qb + 3:self._qb + 7] = (1.0, 0.0, 0.0, 0.0)
            mujoco.mj_forward(self.model, data)
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render().copy()

    def show(self, frame: np.ndarray) -> None:
        """Show a frame in a window (``render_mode="human"``; needs a display and matplotlib)."""
        import matplotlib.pyplot as plt

        if self._window is None:
            plt.ion()
            fig, ax = plt.subplots()
            ax.set_axis_off()
            self._window = (fig, ax.imshow(frame))
        else:
            self._window[1].set_data(frame)
        self._window[0].canvas.draw_idle()
        plt.pause(1e-3)

    def close(self) -> None:
        self._renderer.close()


def check_mp4(path: str | os.PathLike) -> Path:
    """Make sure ``path`` is a complete mp4: non-empty, its top-level boxes (atoms) fill the file
    exactly, one of them the ``moov`` atom (the index a player needs, written last by ffmpeg:
    a full disk or a file size limit leaves a file without it). Raises OSError (EIO) naming the
    file and what is wrong; returns the path."""
    path = Path(path)
    size = path.stat().st_size

    def bad(why: str) -> OSError:
        return OSError(errno.EIO, f"incomplete mp4 ({why}; a full disk or a file size limit?)",
                       str(path))

    if size == 0:
        raise bad("empty")
    kinds = []
    with open(path, "rb") as fh:
        pos = 0
        while pos < size:
            fh.seek(pos)
            head = fh.read(8)
            if len(head) < 8:
                raise bad(f"a truncated box header at byte {pos}")
            n, kind = struct.unpack(">I4s", head)
            if n == 1:  # a 64-bit size follows
                big = fh.read(8)
                if len(big) < 8:
                    raise bad(f"a truncated box header at byte {pos}")
                n = struct.unpack(">Q", big)[0]
            elif n == 0:  # the box runs to the end of the file
                n = size - pos
            if n < 8 or pos + n > size:
                raise bad(f"the {kind!r} box at byte {pos} runs past the end of the file")
            kinds.append(kind)
            pos += n
    if b"moov" not in kinds:
        raise bad("no 'moov' atom")
    return path


def gl_context_help(exc: BaseException) -> str:
    """The message for MuJoCo's failure to make an OpenGL context: MuJoCo picks its backend
    (``MUJOCO_GL``) when it is first imported, so ``import quadsmc_gym``'s headless default
    (``MUJOCO_GL=egl``) does not apply where ``mujoco`` was imported before it."""
    try:
        from mujoco.rendering.classic import gl_context
        chosen = getattr(gl_context, "_MUJOCO_GL", None)
    except ImportError:  # pragma: no cover - another mujoco layout
        chosen = None
    picked = (f"MUJOCO_GL={chosen!r}" if chosen else "MUJOCO_GL unset: glfw, which needs a "
              "display")
    return (f"MuJoCo could not create an OpenGL context for rendering ({exc}). MuJoCo chose its "
            f"OpenGL backend when mujoco was first imported ({picked}); on a machine without a "
            "display set MUJOCO_GL=egl (or osmesa) in the environment before mujoco is imported "
            "(e.g. `MUJOCO_GL=egl python ...`, or os.environ['MUJOCO_GL'] = 'egl' before "
            "`import mujoco`). import quadsmc_gym sets it only when mujoco is not yet imported.")


def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float = 50.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 to an mp4 (H.264) file; needs the ``render`` extra.

    The frames are streamed to the encoder (``frames`` may be a generator: memory does not grow
    with the video) into a temporary file next to ``path``, which is checked (:func:`check_mp4`)
    and only then renamed onto ``path``; on any failure it is removed and ``path`` is
    untouched. An encoder or disk failure is an OSError naming ``path``."""
    try:
        import imageio.v2 as imageio
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise ImportError("writing videos needs the render extra: pip install "
                          "'quadsmc_gym[render]'") from exc
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"write_video writes .mp4 files, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    # the writer's pid in the name: a second writer never shares it (quadsmc_gym._io)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(6)}.partial.mp4")
    def encoder(fn: Any, *args: Any) -> Any:
        """``fn(*args)``, an encoder failure (ffmpeg ended by a full disk, a file size limit)
        as an OSError naming ``path``."""
        try:
            return fn(*args)
        except (OSError, RuntimeError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
            raise OSError(getattr(exc, "errno", None) or errno.EIO,
                          f"the video encoder (ffmpeg) failed ({first}; a full disk or a file "
                          "size limit?)", str(path)) from exc

    n = 0
    try:
        writer = encoder(lambda: imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7,
                                                    macro_block_size=8))
        try:
            for frame in frames:
                encoder(writer.append_data, np.asarray(frame, dtype=np.uint8))
                n += 1
        finally:
            encoder(writer.close)
        if n == 0:
            raise ValueError("write_video got no frames")
        check_mp4(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno is not None and \
                exc.filename in (None, str(tmp)):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    return path
