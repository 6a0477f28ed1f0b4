"""The GPU renderer: Phong lighting, detail texture, doubling passes, G-buffer.

One GPU device is opened per process and shared by every :class:`Renderer`.
The adapter is a hardware GPU when there is one and Mesa lavapipe otherwise;
``FACERELIGHT_ADAPTER=auto|hardware|software`` or the ``adapter`` argument
forces the choice.
"""

from __future__ import annotations

import inspect
import threading
import weakref
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .._checks import (
    check_choice,
    check_flag,
    check_flags,
    check_instance,
    check_int,
    check_lights,
    check_number,
    check_optional,
    check_size,
    check_vector,
    type_error,
)
from ..camera import Camera
from ..errors import InputError, RendererBusyError
from ..lights import MAX_LIGHTS, Light, Material, lights_array
from ..mesh import Mesh

__all__ = [
    "Renderer",
    "check_frame_size",
    "GBuffer",
    "gpu",
    "TARGETS",
    "LIGHTING",
    "SHADING",
    "READBACK_DTYPES",
    "DETAIL_FORMATS",
    "MAX_DOUBLING_PASSES",
    "MAX_PCF_RADIUS",
]

TARGETS = ("rgba8", "rgba16f")
LIGHTING = ("pixel", "vertex")
# Per-pixel lighting forward (as the mesh is drawn), deferred (normal and uv
# per pixel, then each covered pixel lit once) or as the planner picks.
SHADING = ("auto", "forward", "deferred")
# What render() reads back: float32 RGBA, or the target's own values.
READBACK_DTYPES = ("float32", "native")
# How detail textures are stored: half floats, or 8 bits of m / 2^k as the
# paper's engine did (2^k the smallest power of two >= the largest m; the
# square root is stored).
DETAIL_FORMATS = ("rgba16f", "rgba8")
# The cornea's radius (section 5) and the eye highlights' shininess: the core
# defines both (render/mod.rs CORNEA_RADIUS_MM, EYE_SHININESS); these mirror them
# until _core exports them.
CORNEA_RADIUS_MM = 7.8
EYE_SHININESS = 2000.0
MAX_DOUBLING_PASSES = int(_core.MAX_DOUBLING_PASSES)
# The widest PCF kernel, in shadow-map texels either side.
MAX_PCF_RADIUS = 4
DEFAULT_SIZE = (512, 512)

_gpus: dict[str, Any] = {}
_gpu_lock = threading.Lock()


def gpu(adapter: str | None = None) -> Any:
    """The process-wide GPU device for `adapter` (None: from FACERELIGHT_ADAPTER)."""
    if adapter is not None and not isinstance(adapter, str):
        raise type_error("adapter", '"auto", "hardware", "software" or None', adapter)
    key = adapter or ""
    with _gpu_lock:
        if key not in _gpus:
            _gpus[key] = _core.Gpu(adapter)
        return _gpus[key]


@dataclass(frozen=True)
class GBuffer:
    """Per-pixel geometry of a mesh seen by a camera.

    ``normal`` (H, W, 3) unit world normals, ``position`` (H, W, 3) world
    points, ``depth`` (H, W) camera-frame z, ``triangle`` (H, W) uint32
    triangle index (``NO_TRIANGLE`` on the background), ``coverage`` (H, W) bool.
    """

    normal: NDArray[np.float32]
    position: NDArray[np.float32]
    depth: NDArray[np.float32]
    triangle: NDArray[np.uint32]
    coverage: NDArray[np.bool_]

    NO_TRIANGLE = 0xFFFFFFFF


def check_frame_size(
    size: Any, arg: str = "size", target: str = "rgba8", adapter: str | None = None
) -> tuple[int, int]:
    """Refuses, naming `arg`, a (width, height) this GPU cannot draw: a
    side over its largest texture (``max_texture_dimension_2d``) or a
    readback buffer over its largest buffer (``max_buffer_size``, 256 MiB
    on most devices). `target` is a :data:`TARGETS` entry, or ``"gbuffer"``
    for :meth:`Renderer.gbuffer` at that size. Nothing is drawn."""
    w, h = check_size(size, arg)
    check_choice(target, "target", (*TARGETS, "gbuffer"))
    gpu(adapter).check_size(arg, w, h, target)
    return w, h


class DetailHandle:
    """A detail texture uploaded to the GPU (see :meth:`Renderer.upload_detail`)."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    @property
    def size(self) -> tuple[int, int]:
        w, h = self._inner.size
        return (int(w), int(h))

    @property
    def format(self) -> str:
        """How the multipliers are stored (one of :data:`DETAIL_FORMATS`)."""
        return str(self._inner.format)

    @property
    def scale(self) -> float:
        """The power of two 2^k the stored multipliers are divided by (1 on rgba16f)."""
        return float(self._inner.scale)


def check_detail(texture: ArrayLike) -> NDArray[np.float32]:
    a = np.asarray(texture)
    if a.dtype.kind not in "fiu":
        raise InputError(f"detail: expected real numbers, got dtype {a.dtype}")
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise InputError(f"detail: expected shape (H, W, 3) with H, W > 0, got {a.shape}")
    out = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise InputError("detail: multipliers must be finite and >= 0")
    return out


class Renderer:
    """Draws meshes offscreen at `size` = (width, height) into `target`.

    ``target="rgba8"`` is the 8-bit frame buffer of the paper, where each
    doubling pass costs one bit; ``"rgba16f"`` gives the same image without
    that loss.

    Shadow maps have ``shadow_map_size``² texels. Each mesh is drawn into
    them as its *shadow caster*: the mesh simplified (at upload) until it
    departs from the mesh by ``shadow_caster_error`` texels of those maps,
    which the maps cannot resolve; 0 draws the full mesh.

    Detail textures are stored as ``detail_format`` (:data:`DETAIL_FORMATS`):
    ``"rgba16f"`` half floats, or ``"rgba8"``, the paper's 8-bit texture of
    m / 2^k (2^k the smallest power of two at or above the largest
    multiplier) stored as its square root, so the steps, 2 sqrt(m 2^k) / 255,
    are finest on dim multipliers; a software rasterizer samples it faster.

    `size` is bounded by the GPU: each side by its largest texture, and the
    frame's readback by its largest buffer (256 MiB on most devices: 8192²
    on ``rgba8``, 5792² on ``rgba16f``); a size over either is refused at
    once with an :class:`InputError` naming ``size`` and the limit (see
    :func:`check_frame_size`).

    Threads: one renderer may be shared by several threads. Every call
    into the GPU (:meth:`render`, :meth:`plan`, :meth:`upload`,
    :meth:`upload_detail`, :meth:`set_eyes`, :meth:`gbuffer` and each
    frame of :meth:`stream`) holds the renderer's lock, so frames from
    several threads are drawn one after another, each exactly as if it
    were drawn alone; the GIL is released while a frame draws.
    :attr:`last_plan` is the plan of the last frame of any thread. A
    :meth:`stream` may run while other threads call :meth:`render`, but a
    renderer runs one stream at a time: a second one is refused with
    :class:`~facerelight.errors.RendererBusyError`. For frames truly in
    parallel, make one renderer per thread (they share the GPU device).
    """

    def __init__(
        self,
        size: tuple[int, int] = DEFAULT_SIZE,
        target: str = "rgba8",
        adapter: str | None = None,
        shadow_map_size: int = 1024,
        shadow_caster_error: float = 1.0,
        detail_format: str = "rgba16f",
    ) -> None:
        self._size = check_size(size, "size")
        check_choice(target, "target", TARGETS)
        check_choice(detail_format, "detail_format", DETAIL_FORMATS)
        map_size = check_int(shadow_map_size, "shadow_map_size")
        caster_error = check_number(shadow_caster_error, "shadow_caster_error")
        self._gpu = gpu(adapter)
        self._inner = _core.Renderer(
            self._gpu,
            self._size[0],
            self._size[1],
            target,
            map_size,
            caster_error,
            detail_format,
        )
        self.last_plan: dict[str, Any] | None = None
        self._meshes: weakref.WeakKeyDictionary[Mesh, Any] = weakref.WeakKeyDictionary()
        self.target = target
        # Held around every call into the core (see the class docstring);
        # reentrant, so relight() can hold it across set_eyes and render.
        self._lock = threading.RLock()
        self._streaming = False
        # The face whose eyes set_eyes last placed (see relight.relight).
        self._eyes_of: Any = None

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    @property
    def detail_format(self) -> str:
        """How this renderer stores detail textures (:data:`DETAIL_FORMATS`)."""
        with self._lock:
            return str(self._inner.detail_format)

    @property
    def adapter(self) -> dict[str, str]:
        """The adapter in use: name, backend, device_type, driver."""
        return dict(self._gpu.summary())

    def upload(self, mesh: Mesh) -> Any:
        """Uploads `mesh` once; later renders of the same object reuse it."""
        check_instance(mesh, "mesh", Mesh)
        with self._lock:
            handle = self._meshes.get(mesh)
            if handle is None:
                handle = self._inner.upload_mesh(
                    mesh.positions, mesh.normals, mesh.uvs, mesh.indices
                )
                self._meshes[mesh] = handle
            return handle

    def upload_detail(self, texture: ArrayLike) -> DetailHandle:
        """Uploads a detail texture (H, W, 3) of linear RGB multipliers, stored
        as this renderer's ``detail_format``."""
        if not isinstance(texture, np.ndarray):
            check_vector(texture, "detail")
        detail = check_detail(texture)
        with self._lock:
            return DetailHandle(self._inner.upload_detail(detail))

    def set_eyes(
        self,
        centres: ArrayLike,
        forward: ArrayLike,
        radius: float = CORNEA_RADIUS_MM,
    ) -> None:
        """Eye highlights (section 5): a specular hemisphere of `radius` per
        centre (world), facing `forward`. An empty list removes them."""
        c = check_vector(centres, "centres").astype(np.float32)
        if c.size % 3:
            raise InputError(f"centres: expected (N, 3) points, got shape {c.shape}")
        c = c.reshape(-1, 3)
        f = check_vector(forward, "forward")
        if f.shape != (3,) or not np.all(np.isfinite(f)) or not np.any(f):
            raise InputError(f"forward: expected a non-zero 3-vector, got {forward!r}")
        r = check_number(radius, "radius")
        with self._lock:
            self._inner.set_eyes(np.ascontiguousarray(c), [float(v) for v in f], r)
            self._eyes_of = None

    def _args(
        self,
        mesh: Mesh,
        lights: list[Light],
        material: Material | None,
        ambient: ArrayLike,
        detail: ArrayLike | DetailHandle | None,
        doubling_passes: int | None,
        lighting: str,
        pcf_radius: int,
        shading: str = "auto",
    ) -> tuple[Any, ...]:
        check_instance(mesh, "mesh", Mesh)
        lights = check_lights(lights)
        check_optional(material, "material", Material, "a facerelight.Material or None")
        if len(lights) > MAX_LIGHTS:
            raise InputError(f"lights: at most {MAX_LIGHTS} lights, got {len(lights)}")
        if doubling_passes is not None:
            n = check_int(doubling_passes, "doubling_passes")
            if n < 0 or n > MAX_DOUBLING_PASSES:
                raise InputError(
                    f"doubling_passes: expected an integer in [0, {MAX_DOUBLING_PASSES}], "
                    f"got {doubling_passes!r}"
                )
        check_choice(lighting, "lighting", LIGHTING)
        check_choice(shading, "shading", SHADING)
        pcf = check_int(pcf_radius, "pcf_radius")
        if not 0 <= pcf <= MAX_PCF_RADIUS:
            raise InputError(
                f"pcf_radius: expected an integer in [0, {MAX_PCF_RADIUS}], got {pcf_radius!r}"
            )
        amb = check_vector(ambient, "ambient").astype(np.float32)
        if amb.shape != (3,) or not np.all(np.isfinite(amb)) or np.any(amb < 0):
            raise InputError(f"ambient: expected 3 finite values >= 0, got {ambient!r}")
        handle = None
        if isinstance(detail, DetailHandle):
            handle = detail._inner
        elif detail is not None:
            handle = self.upload_detail(detail)._inner
        return (
            self.upload(mesh),
            handle,
            lights_array(lights),
            amb,
            (material or Material()).as_array(),
        )

    def render(
        self,
        mesh: Mesh,
        camera: Camera,
        lights: list[Light],
        material: Material | None = None,
        ambient: ArrayLike = (0.0, 0.0, 0.0),
        detail: ArrayLike | DetailHandle | None = None,
        doubling_passes: int | None = None,
        readback: bool = True,
        lighting: str = "pixel",
        shadows: bool = False,
        pcf_radius: int = 0,
        eyes: bool = False,
        force_all_passes: bool = False,
        cull: bool = False,
        shading: str = "auto",
        dtype: str = "float32",
    ) -> NDArray[Any] | None:
        """Draws one frame; returns the (H, W, 4) float32 linear RGBA image.

        ``dtype="native"`` returns the target's own values instead, with no
        conversion (the cheapest readback): uint8 on ``rgba8`` (value / 255
        gives the float32 image), float16 on ``rgba16f``. ``readback=False``
        returns None once the frame is drawn.

        The lighting pass is scaled by 2^-n and n = `doubling_passes` doubling
        passes follow (section 5), so light intensities and detail multipliers
        up to 2^n are not clamped before the passes combine. ``None`` lets the
        frame planner pick the fewest that suffice (none on float targets).
        `shading` schedules per-pixel lighting (:data:`SHADING`); ``"auto"``
        defers it where that is cheaper. :attr:`last_plan` tells which passes
        ran and why.
        """
        check_flag(readback, "readback")
        return self._draw(
            mesh=mesh,
            camera=camera,
            lights=lights,
            material=material,
            ambient=ambient,
            detail=detail,
            doubling_passes=doubling_passes,
            lighting=lighting,
            shadows=shadows,
            pcf_radius=pcf_radius,
            eyes=eyes,
            force_all_passes=force_all_passes,
            cull=cull,
            shading=shading,
            dtype=dtype,
            readback="now" if readback else "none",
        )

    def _draw(
        self,
        *,
        mesh: Mesh,
        camera: Camera,
        lights: list[Light],
        material: Material | None,
        ambient: ArrayLike,
        detail: ArrayLike | DetailHandle | None,
        doubling_passes: int | None,
        lighting: str,
        shadows: bool,
        pcf_radius: int,
        eyes: bool,
        force_all_passes: bool,
        cull: bool,
        shading: str,
        dtype: str,
        readback: str,
    ) -> NDArray[Any] | None:
        """One frame; `readback` is ``"now"`` (read it), ``"none"`` (wait
        for it) or ``"queue"`` (copy it for ``_inner.read_back``, no wait)."""
        check_instance(camera, "camera", Camera)
        check_choice(dtype, "dtype", READBACK_DTYPES)
        check_flags(shadows=shadows, eyes=eyes, force_all_passes=force_all_passes, cull=cull)
        if camera.size != self._size:
            camera = camera.resized(*self._size)
        with self._lock:
            gm, handle, la, amb, mat = self._args(
                mesh,
                lights,
                material,
                ambient,
                detail,
                doubling_passes,
                lighting,
                pcf_radius,
                shading,
            )
            out, plan = self._inner.render(
                gm,
                handle,
                camera.K,
                camera.R,
                camera.t,
                la,
                amb,
                mat,
                doubling_passes,
                lighting,
                bool(shadows),
                int(pcf_radius),
                bool(eyes),
                bool(force_all_passes),
                readback == "now",
                bool(cull),
                shading,
                dtype == "native",
                readback == "queue",
            )
            self.last_plan = dict(plan)
            return None if out is None else self._image(out)

    @staticmethod
    def _image(out: Any) -> NDArray[Any]:
        out = np.asarray(out)
        # The half-float target's bits arrive as uint16.
        return out.view(np.float16) if out.dtype == np.uint16 else out

    def stream(
        self,
        frames: Iterable[Mapping[str, Any]],
        dtype: str = "float32",
        **common: Any,
    ) -> Iterator[NDArray[Any]]:
        """Draws a sequence of frames and yields their images in order, each
        read back while the next one draws (one frame of latency): the way
        to pull many frames to the CPU, e.g. for video.

        Each item of `frames` holds :meth:`render`'s keyword arguments for
        that frame (``mesh``, ``camera``, ``lights``, ...), over those given
        in `common`; `dtype` is :meth:`render`'s. ``readback`` is not
        allowed. Frames are drawn as they are pulled: a frame's arguments are
        read once the previous frame's image is asked for.
        """
        check_choice(dtype, "dtype", READBACK_DTYPES)
        if isinstance(frames, (str, bytes, Mapping)) or not isinstance(frames, Iterable):
            raise type_error("frames", "an iterable of dicts of render() arguments", frames)
        params = inspect.signature(self.render).parameters
        names = set(params) - {"readback", "dtype"}
        defaults = {
            n: p.default for n, p in params.items() if n in names and p.default is not p.empty
        }
        pending = 0
        with self._lock:
            if self._streaming:
                raise RendererBusyError(
                    "stream: this renderer is already running a stream (in this thread or "
                    "another); finish or close that one first, or make one Renderer per stream"
                )
            self._streaming = True
        try:
            for i, frame in enumerate(frames):
                if not isinstance(frame, Mapping):
                    raise type_error(f"frames[{i}]", "a dict of render() arguments", frame)
                kw = {**common, **frame}
                unknown = set(kw) - names
                if unknown:
                    raise InputError(
                        f"frames[{i}]: unknown render arguments {sorted(unknown)}"
                        + (" (stream always reads back)" if "readback" in unknown else "")
                    )
                missing = {"mesh", "camera", "lights"} - set(kw)
                if missing:
                    raise InputError(f"frames[{i}]: missing {sorted(missing)}")
                args = {**defaults, **kw}
                self._draw(**args, dtype=dtype, readback="queue")
                pending += 1
                if pending == 2:
                    pending -= 1
                    yield self._read_back(dtype)
            while pending:
                pending -= 1
                yield self._read_back(dtype)
        finally:
            # Stopped early (or failed): later renders start with an empty queue.
            with self._lock:
                self._inner.drop_queued_readbacks()
                self._streaming = False

    def _read_back(self, dtype: str) -> NDArray[Any]:
        """The oldest frame a stream queued (renders of other threads take
        their own frame, the newest, and leave the stream's queued)."""
        with self._lock:
            out = self._inner.read_back(dtype == "native")
        return self._image(out)

    def plan(
        self,
        mesh: Mesh,
        lights: list[Light],
        material: Material | None = None,
        ambient: ArrayLike = (0.0, 0.0, 0.0),
        detail: ArrayLike | DetailHandle | None = None,
        doubling_passes: int | None = None,
        lighting: str = "pixel",
        shadows: bool = False,
        pcf_radius: int = 0,
        eyes: bool = False,
        force_all_passes: bool = False,
        shading: str = "auto",
    ) -> dict[str, Any]:
        """The passes a frame would run and why, without drawing it.

        Keys: ``doubling_passes``, ``deferred``, ``lights`` (indices drawn), ``shadow_layers``
        ((light, layer, redrawn) triples), ``eyes``, ``passes`` ((name, runs,
        reason) triples) and ``explain`` (the same as text).
        """
        check_flags(shadows=shadows, eyes=eyes, force_all_passes=force_all_passes)
        with self._lock:
            gm, handle, la, amb, mat = self._args(
                mesh,
                lights,
                material,
                ambient,
                detail,
                doubling_passes,
                lighting,
                pcf_radius,
                shading,
            )
            plan = self._inner.plan(
                gm,
                handle,
                la,
                amb,
                mat,
                doubling_passes,
                lighting,
                bool(shadows),
                int(pcf_radius),
                bool(eyes),
                bool(force_all_passes),
                shading,
            )
        return dict(plan)

    def gbuffer(self, mesh: Mesh, camera: Camera) -> GBuffer:
        """The G-buffer of `mesh` in `camera`'s pose, at the camera's image size."""
        check_instance(mesh, "mesh", Mesh)
        check_instance(camera, "camera", Camera)
        with self._lock:
            d = self._inner.gbuffer(
                mesh.positions,
                mesh.normals,
                mesh.indices,
                camera.K,
                camera.R,
                camera.t,
                camera.width,
                camera.height,
            )
        return GBuffer(
            normal=d["normal"],
            position=d["position"],
            depth=d["depth"],
            triangle=d["triangle"],
            coverage=d["coverage"] > 0.5,
        )
