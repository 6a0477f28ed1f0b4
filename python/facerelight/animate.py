"""Relighting animations: a light orbiting the face, or the environment
turning, written as an H.264 MP4, a GIF or a folder of numbered frames.

Frames are drawn through :meth:`facerelight.Renderer.stream`, each read
back while the next one draws, and encoded as they come (PyAV: FFmpeg's
libx264 and GIF encoders). Every output is written under a temporary name
beside the target and renamed once complete, so an interrupted run leaves
nothing half-written.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .io.asset import RelightableFace
from .io.outputs import FolderKind, OutputError, check_file, check_folder, write_folder
from .lights import MAX_LIGHTS, Light
from .live import FaceFrames, light_direction, srgb8

__all__ = [
    "animate",
    "orbit_lights",
    "FRAMES",
    "VIDEO_SUFFIXES",
    "FRAME_FORMATS",
    "is_folder_output",
]

VIDEO_SUFFIXES = (".mp4", ".gif")
FRAME_FORMATS = ("png", "exr")
_FRAME_NAME = re.compile(r"frame_\d{5}\.(png|exr)")


def _frame_files_only(folder: Path) -> bool:
    try:
        with os.scandir(folder) as it:
            return all(e.is_file() and _FRAME_NAME.fullmatch(e.name) for e in it)
    except OSError:
        return False


def _complete_frames(folder: Path) -> bool:
    return (
        not folder.is_symlink()
        and folder.is_dir()
        and _frame_files_only(folder)
        and any(folder.iterdir())
    )


def _foreign_frames(folder: Path) -> list[str]:
    try:
        names = sorted(e.name for e in os.scandir(folder))
    except OSError:
        return []
    ours = [n for n in names if _FRAME_NAME.fullmatch(n)]
    return [n for n in names if not _FRAME_NAME.fullmatch(n)] if ours else []


FRAMES = FolderKind(
    "a facerelight animation (numbered frames)",
    _complete_frames,
    lambda folder: not folder.is_symlink() and _frame_files_only(folder),
    _foreign_frames,
)
"""The kind of output folder ``animate`` writes: only ``frame_NNNNN.png|exr``."""


def is_folder_output(path: str | os.PathLike[str]) -> bool:
    """Whether an output path names a folder of frames rather than a video:
    it ends with a slash (``frames/``, made when missing), or it is an
    existing folder whose name has no extension. Any other path is a video
    named by its extension: ``.mp4`` or ``.gif``; :func:`check_output`
    refuses the rest (a name with no extension that is no folder, a folder
    named ``x.mp4``), so frames are never written where a file was meant."""
    text = os.fspath(path)
    if text.endswith(("/", os.sep)):
        return True
    p = Path(text)
    return p.suffix == "" and p.is_dir()


@dataclass(frozen=True)
class Motion:
    """What moves: a light on an arc, or the environment turning."""

    kind: str  # "orbit" or "env"
    frames: int
    arc_deg: float = 180.0
    elevation_deg: float = 20.0
    power: float = 1.0
    env: NDArray[np.float32] | None = None

    def angle(self, i: int) -> float:
        """The light's azimuth (orbit: from -arc/2 to +arc/2, both ends
        drawn) or the environment's rotation (a whole turn, looping) at
        frame `i`."""
        if self.kind == "orbit":
            t = 0.5 if self.frames == 1 else i / (self.frames - 1)
            return -self.arc_deg / 2 + self.arc_deg * t
        return 360.0 * i / self.frames


def orbit_lights(
    frames: int, arc_deg: float = 180.0, elevation_deg: float = 20.0, power: float = 1.0
) -> list[list[Light]]:
    """The lights of each frame of an orbit: one white directional light at
    `elevation_deg`, its azimuth going from -arc/2 (the face's -x side) to
    +arc/2 (+x) past the camera, casting shadows."""
    m = Motion("orbit", frames, arc_deg, elevation_deg, power)
    return [
        [Light(direction=light_direction(m.angle(i), elevation_deg), power=power)]
        for i in range(frames)
    ]


def _frame_args(ff: FaceFrames, motion: Motion) -> Iterator[dict[str, Any]]:
    for i in range(motion.frames):
        if motion.kind == "orbit":
            lights = [
                Light(
                    direction=light_direction(motion.angle(i), motion.elevation_deg),
                    power=motion.power,
                )
            ]
            yield ff.frame(lights)
        else:
            assert motion.env is not None
            lights, ambient = ff.env_lighting(motion.env, motion.angle(i), MAX_LIGHTS)
            yield ff.frame(lights, ambient)


def _frames(ff: FaceFrames, motion: Motion) -> Iterator[NDArray[Any]]:
    """The frames, drawn through the renderer's stream (native readback)."""
    return ff.renderer.stream(_frame_args(ff, motion), readback="native")


# Colours of a GIF's palette: 240 from the first frame (k-means), 16 greys.
_GIF_FITTED = 240
_GIF_SAMPLES = 20000


class _Palette:
    """A GIF palette fitted to the first frame, and a 32³ table from 5-bit
    RGB to the nearest palette entry (so each frame is one lookup)."""

    def __init__(self, rgb: NDArray[np.uint8]) -> None:
        import cv2

        pixels = rgb.reshape(-1, 3).astype(np.float32)
        rng = np.random.default_rng(0)
        take = pixels[rng.choice(len(pixels), min(len(pixels), _GIF_SAMPLES), replace=False)]
        distinct = np.unique(take, axis=0)
        centres: NDArray[Any]
        if len(distinct) <= _GIF_FITTED:
            # Few colours (a tiny or a flat frame): each one exactly. k-means
            # has nothing to fit there, and OpenCV reads a single sample row
            # as three samples of one channel.
            centres = distinct
        else:
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 1.0)
            _, _, centres = cv2.kmeans(take, _GIF_FITTED, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
        k = len(centres)
        greys = np.repeat(np.linspace(0, 255, 256 - k)[:, None], 3, axis=1)
        colours = np.clip(np.round(np.vstack([centres, greys])), 0, 255)
        self.argb = np.zeros((256, 4), np.uint8)
        self.argb[:, 0] = 255
        self.argb[:, 1:] = colours.astype(np.uint8)
        levels = np.arange(32, dtype=np.float32) * 8 + 4
        cube = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
        d = ((cube[:, None, :] - colours[None, :, :].astype(np.float32)) ** 2).sum(-1)
        self.table = d.argmin(axis=1).astype(np.uint8)

    def indices(self, rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
        q = (rgb >> 3).astype(np.intp)
        return self.table[(q[:, :, 0] << 10) | (q[:, :, 1] << 5) | q[:, :, 2]]


def _need(module: str) -> Any:
    """An optional dependency of animate, or an error saying how to get it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise InputError(
            f"animate needs the {module!r} package: pip install 'facerelight[animate]'"
        ) from e


def _encode_video(
    tmp: Path,
    fmt: str,
    frames: Iterator[NDArray[Any]],
    fps: int,
    size: tuple[int, int],
    exposure_ev: float,
    tick: Callable[[], Any],
) -> None:
    av = _need("av")
    w, h = size
    with av.open(str(tmp), "w", format=fmt) as container:
        if fmt == "mp4":
            stream = container.add_stream("libx264", rate=fps)
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": "18", "preset": "veryfast"}
        else:
            stream = container.add_stream("gif", rate=fps)
            stream.pix_fmt = "pal8"
        stream.width, stream.height = w, h
        palette: _Palette | None = None
        for image in frames:
            rgb = np.ascontiguousarray(srgb8(image, exposure_ev))
            if fmt == "mp4":
                frame = av.VideoFrame.from_ndarray(rgb, "rgb24")
            else:
                palette = palette or _Palette(rgb)
                # pal8 takes an (indices, ARGB palette) pair.
                pair: Any = (palette.indices(rgb), palette.argb)
                frame = av.VideoFrame.from_ndarray(pair, format="pal8")
            for packet in stream.encode(frame):
                container.mux(packet)
            tick()
        for packet in stream.encode():
            container.mux(packet)


def _write_video(
    path: Path,
    frames: Iterator[NDArray[Any]],
    fps: int,
    size: tuple[int, int],
    exposure_ev: float,
    tick: Callable[[], Any],
    overwrite: bool,
) -> None:
    from .io.outputs import _new_temp, prepare_file

    fmt = "mp4" if path.suffix.lower() == ".mp4" else "gif"
    p = prepare_file(path, "output")
    try:
        tmp = _new_temp(p, folder=False)
    except OSError as e:
        raise OutputError(f"output: could not write {p} ({e.strerror or e})") from e
    try:
        _encode_video(tmp, fmt, frames, fps, size, exposure_ev, tick)
        check_file(p, "output", overwrite=overwrite, suffixes=VIDEO_SUFFIXES)
        os.replace(tmp, p)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def _write_frames(
    path: Path,
    frames: Iterator[NDArray[Any]],
    frame_format: str,
    exposure_ev: float,
    tick: Callable[[], Any],
    overwrite: bool,
) -> None:
    from .io.images import write_exr, write_png

    scale = np.float32(2.0**exposure_ev)

    def fill(folder: Path) -> None:
        for i, image in enumerate(frames):
            linear = image[:, :, :3].astype(np.float32) * scale
            if frame_format == "png":
                write_png(folder / f"frame_{i:05d}.png", linear)
            else:
                write_exr(folder / f"frame_{i:05d}.exr", linear)
            tick()

    write_folder(path, fill, FRAMES, "output", overwrite=overwrite)


def check_output(
    output: str | os.PathLike[str],
    size: tuple[int, int],
    overwrite: bool = False,
    inputs: tuple[Any, ...] = (),
    hint: str | None = None,
) -> Path:
    """Refuses, before any work, an output ``animate`` cannot write (see
    :func:`is_folder_output` for how the kind is told): a name with no
    extension that is no folder, or another extension than ``.mp4``/``.gif``
    (the message lists what is written); a folder where a video is named; an
    MP4 of odd width or height (H.264 in 4:2:0 needs even sides); an
    existing file or frames folder without `overwrite`; a folder of
    something else."""
    from .io.outputs import PYTHON_HINT

    kw: dict[str, Any] = {"overwrite": overwrite, "inputs": inputs, "hint": hint or PYTHON_HINT}
    if is_folder_output(output):
        return check_folder(Path(os.fspath(output).rstrip("/") or "/"), FRAMES, "output", **kw)
    p = Path(output)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        found = f"the extension {p.suffix!r}" if p.suffix else "no extension"
        raise OutputError(
            f"output: {p} has {found}; the formats written are {', '.join(VIDEO_SUFFIXES)} "
            "and numbered frames into a folder (give it with a final slash, "
            f"{p if not p.suffix else 'frames'}/, or make the folder first)"
        )
    if p.is_dir() and not p.is_symlink():
        raise OutputError(
            f"output: {p} is a folder; give the name of a {p.suffix.lower()} file to write "
            f"(or {p}/, with the slash, to write frames into the folder)"
        )
    p = check_file(output, "output", suffixes=VIDEO_SUFFIXES, **kw)
    if p.suffix.lower() == ".mp4" and (size[0] % 2 or size[1] % 2):
        raise InputError(
            f"size: an MP4 (H.264, 4:2:0) needs an even width and height, got {size[0]}x{size[1]}"
        )
    return p


def animate(
    face: RelightableFace,
    output: str | os.PathLike[str],
    *,
    orbit_light: bool = False,
    env: Any = None,
    frames: int = 120,
    fps: int = 30,
    size: tuple[int, int] = (512, 512),
    arc_deg: float = 180.0,
    elevation_deg: float = 20.0,
    power: float = 1.0,
    exposure_ev: float = 0.0,
    frame_format: str = "png",
    preset: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Writes an animation of `face`: with `orbit_light`, one light at
    `elevation_deg` sweeping `arc_deg` degrees in front of the face (from
    its -x side to its +x side, both ends drawn); with `env` (a path or an
    (H, W, 3) array), the environment turning a whole turn about +y (its
    lights and spherical-harmonic ambient). `output` is ``.mp4`` (H.264),
    ``.gif``, or a folder of ``frame_NNNNN.png`` or ``.exr`` (`frame_format`;
    EXR frames are linear): a path ending with a slash, or an existing folder
    whose name has no extension (see :func:`is_folder_output`).
    A progress bar with the time left is shown on stderr when `progress`.
    Returns the path written."""
    from ._checks import check_flag
    from .environment_lights import read_env

    if bool(orbit_light) == (env is not None):
        raise InputError("animate: give orbit_light=True or an env to turn (one of the two)")
    check_flag(orbit_light, "orbit_light")
    for name, value in (("frames", frames), ("fps", fps)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise InputError(f"{name}: expected an integer >= 1, got {value!r}")
    if frame_format not in FRAME_FORMATS:
        raise InputError(f"frame_format: expected one of {FRAME_FORMATS}, got {frame_format!r}")
    for name, v in (("arc_deg", arc_deg), ("elevation_deg", elevation_deg), ("power", power)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InputError(f"{name}: expected a finite number, got {v!r}")
    if power < 0:
        raise InputError(f"power: expected a value >= 0, got {power}")
    ff = FaceFrames(face, size, preset)
    as_frames = is_folder_output(output)
    out = check_output(
        output, ff.size, overwrite, (env,) if isinstance(env, (str, os.PathLike)) else ()
    )
    radiance = None
    if env is not None:
        from ._checks import check_radiance

        given = isinstance(env, (str, os.PathLike))
        radiance = read_env(env) if given else np.asarray(env, np.float32)
        check_radiance(radiance, 1.0, f"env: {env}" if given else "env")
    motion = Motion(
        "orbit" if orbit_light else "env",
        int(frames),
        float(arc_deg),
        float(elevation_deg),
        float(power),
        radiance,
    )
    tqdm = _need("tqdm").tqdm
    with tqdm(
        total=motion.frames,
        unit="frame",
        desc="animate",
        disable=not progress,
        leave=True,
        dynamic_ncols=True,
    ) as bar:
        stream = _frames(ff, motion)
        try:
            if as_frames:
                _write_frames(out, stream, frame_format, exposure_ev, bar.update, overwrite)
            else:
                _write_video(out, stream, int(fps), ff.size, exposure_ev, bar.update, overwrite)
        finally:
            close = getattr(stream, "close", None)
            if close is not None:
                close()
    return out
