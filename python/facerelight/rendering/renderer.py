"""The GPU renderer: Phong lighting, detail texture, doubling passes, G-buffer.

One GPU device is opened per process and shared by every :class:`Renderer`.
The adapter is a hardware GPU when there is one and Mesa lavapipe otherwise;
``FACERELIGHT_ADAPTER=auto|hardware|software`` or the ``adapter`` argument
forces the choice.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .._checks import (
    check_choice,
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
from ..environment_lights import SHAmbient
from ..errors import InputError, RendererBusyError
from ..lights import MAX_LIGHTS, Light, Material
from ..mesh import Mesh
from .options import (
    LIGHTING,
    MAX_DOUBLING_PASSES,
    MAX_PCF_RADIUS,
    READBACK,
    SHADING,
    FrameOptions,
    with_overrides,
)

__all__ = [
    "Renderer",
    "shadow_map_size_for",
    "Eyes",
    "FrameOptions",
    "check_frame_size",
    "GBuffer",
    "gpu",
    "TARGETS",
    "DEFAULT_TARGET",
    "LIGHTING",
    "SHADING",
    "READBACK",
    "DETAIL_FORMATS",
    "CORNEA_RADIUS_MM",
    "MAX_DOUBLING_PASSES",
    "MAX_PCF_RADIUS",
]

TARGETS = ("rgba8", "rgba16f")
# The half-float target: the image without the 8-bit target's loss of a bit
# per doubling pass (benchmarks of the paper's engine ask for "rgba8").
DEFAULT_TARGET = "rgba16f"
# How detail textures are stored: half floats, or 8 bits of m / 2^k as the
# paper's engine did (2^k the smallest power of two >= the largest m; the
# square root is stored).
DETAIL_FORMATS = ("rgba16f", "rgba8")
# The cornea's radius (section 5) of the eye highlights, in mm, and their
# shininess: the core's.
CORNEA_RADIUS_MM = float(_core.CORNEA_RADIUS_MM)
EYE_SHININESS = float(_core.EYE_SHININESS)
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

    NO_TRIANGLE = int(_core.NO_TRIANGLE)


def check_frame_size(
    size: Any, arg: str = "size", target: str = DEFAULT_TARGET, adapter: str | None = None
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


class Eyes:
    """One face's eye highlights on the GPU (see :meth:`Renderer.upload_eyes`),
    given to each frame that draws them."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    @property
    def count(self) -> int:
        """How many eyes (hemispheres)."""
        return int(self._inner.count)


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


# Shadow-map texels per pixel of the frame's longer side, and the range of
# the default size (see shadow_map_size_for).
SHADOW_TEXELS_PER_PIXEL = 4
SHADOW_MAP_SIZES = (1024, 2048)


def shadow_map_size_for(size: tuple[int, int]) -> int:
    """The default shadow-map size for frames of `size`: the power of two at
    or above SHADOW_TEXELS_PER_PIXEL texels per pixel of the longer side,
    within SHADOW_MAP_SIZES.

    Lights are points: their shadows have no penumbra, and what blurs a
    shadow's edge is the map's texel and the PCF kernel (3 x 3 texels at
    radius 1). The map spans the mesh's bounding sphere, about the frame's
    width when the face fills the frame, so at four texels a pixel the
    kernel spans under a pixel of the frame. Measured on the bundled sample
    (benches/results/light_sweep.md): 1024² maps at 512² frames blur the
    cast-shadow edges enough to cost 0.5 dB of skin PSNR on average over the
    light sweep, 2048² maps recover it; 4096² gain 0.3 dB more for four
    times the memory (64 MiB a light), so 2048 is the ceiling."""
    longest = max(int(size[0]), int(size[1]))
    want = 1 << max(0, (SHADOW_TEXELS_PER_PIXEL * longest - 1).bit_length())
    return min(max(want, SHADOW_MAP_SIZES[0]), SHADOW_MAP_SIZES[1])


class Renderer:
    """Draws meshes offscreen at `size` = (width, height) into `target`.

    ``target="rgba8"`` is the 8-bit frame buffer of the paper, where each
    doubling pass costs one bit; ``"rgba16f"`` gives the same image without
    that loss.

    Shadow maps have ``shadow_map_size``² texels; by default
    (:func:`shadow_map_size_for`) four texels per pixel of the frame's longer
    side, a power of two in [1024, 2048]. Each mesh is drawn into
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
    :meth:`upload_detail`, :meth:`upload_eyes`, :meth:`gbuffer` and each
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
        target: str = DEFAULT_TARGET,
        adapter: str | None = None,
        shadow_map_size: int | None = None,
        shadow_caster_error: float = float(_core.DEFAULT_CASTER_ERROR_TEXELS),
        detail_format: str = "rgba16f",
    ) -> None:
        self._size = check_size(size, "size")
        check_choice(target, "target", TARGETS)
        check_choice(detail_format, "detail_format", DETAIL_FORMATS)
        map_size = (
            shadow_map_size_for(self._size)
            if shadow_map_size is None
            else check_int(shadow_map_size, "shadow_map_size")
        )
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
        # reentrant, so relight() can hold it across its uploads and render.
        self._lock = threading.RLock()
        self._streaming = False

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    @property
    def shadow_map_size(self) -> int:
        """The side of this renderer's shadow maps, in texels."""
        with self._lock:
            return int(self._inner.shadow_map_size)

    @property
    def static_shade_bytes(self) -> int:
        """Bytes this renderer keeps for frame coherence: the summed light of
        the lights that stayed put (``reuse_lights``), an RGBA32F texture of
        the frame's size (16 bytes a pixel) once a frame kept lights, else 0."""
        with self._lock:
            return int(self._inner.static_shade_bytes)

    def release_static_shade(self) -> None:
        """Frees the texture of :attr:`static_shade_bytes`; frames draw every
        light until lights stay put again."""
        with self._lock:
            self._inner.release_static_shade()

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

    def upload_detail(self, texture: ArrayLike, occlusion: ArrayLike | None = None) -> DetailHandle:
        """Uploads a detail texture (H, W, 3) of linear RGB multipliers, stored
        as this renderer's ``detail_format``, and with it the face's
        `occlusion` texture in the same uv space when given ((H', W', 4) of
        ``(A b, A)``: the ambient occlusion A times the bent normal b, see
        :meth:`facerelight.RelightableFace.occlusion`), which weights a
        spherical-harmonic ambient."""
        if not isinstance(texture, np.ndarray):
            check_vector(texture, "detail")
        detail = check_detail(texture)
        occ = None
        if occlusion is not None:
            occ = np.ascontiguousarray(occlusion, dtype=np.float32)
            if occ.ndim != 3 or occ.shape[2] != 4:
                raise InputError(f"occlusion: expected shape (H, W, 4), got {occ.shape}")
        with self._lock:
            return DetailHandle(self._inner.upload_detail(detail, occ))

    def upload_eyes(
        self,
        centres: ArrayLike,
        forward: ArrayLike,
        radius: float = CORNEA_RADIUS_MM,
    ) -> Eyes:
        """Eye highlights (section 5) of one face: a specular hemisphere of
        `radius` per centre (world), facing `forward`. Frames given the
        handle (``eyes=``) draw them; an empty list of centres gives a face
        without eyes."""
        c = check_vector(centres, "centres").astype(np.float32)
        if c.size % 3:
            raise InputError(f"centres: expected (N, 3) points, got shape {c.shape}")
        c = c.reshape(-1, 3)
        f = check_vector(forward, "forward")
        if f.shape != (3,) or not np.all(np.isfinite(f)) or not np.any(f):
            raise InputError(f"forward: expected a non-zero 3-vector, got {forward!r}")
        r = check_number(radius, "radius")
        with self._lock:
            return Eyes(self._inner.upload_eyes(np.ascontiguousarray(c), [float(v) for v in f], r))

    def _frame_args(
        self,
        mesh: Mesh,
        lights: list[Light],
        material: Material | None,
        ambient: ArrayLike | SHAmbient,
        detail: ArrayLike | DetailHandle | None,
        eyes: Eyes | None,
    ) -> tuple[Any, ...]:
        """What the core takes for a frame, checked: the uploaded mesh and
        detail texture, the lights, the ambient, the material, the eyes."""
        check_instance(mesh, "mesh", Mesh)
        lights = check_lights(lights)
        check_optional(material, "material", Material, "a facerelight.Material or None")
        check_optional(eyes, "eyes", Eyes, "a handle of Renderer.upload_eyes or None")
        if len(lights) > MAX_LIGHTS:
            raise InputError(f"lights: at most {MAX_LIGHTS} lights, got {len(lights)}")
        sh = None
        if isinstance(ambient, SHAmbient):
            # A normal-dependent ambient in place of the constant one.
            sh = ambient.coefficients.astype(np.float64).tolist()
            ambient = (0.0, 0.0, 0.0)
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
            lights,
            [float(v) for v in amb],
            material or Material(),
            None if eyes is None else eyes._inner,
            sh,
        )

    def _camera(self, camera: Camera) -> Camera:
        check_instance(camera, "camera", Camera)
        return camera if camera.size == self._size else camera.resized(*self._size)

    def render(
        self,
        mesh: Mesh,
        camera: Camera,
        lights: list[Light],
        material: Material | None = None,
        options: FrameOptions | None = None,
        *,
        ambient: ArrayLike | SHAmbient = (0.0, 0.0, 0.0),
        detail: ArrayLike | DetailHandle | None = None,
        eyes: Eyes | None = None,
        **overrides: Any,
    ) -> NDArray[Any] | None:
        """Draws one frame of `mesh` seen by `camera` under `lights`, with its
        `detail` texture and `eyes` (:meth:`upload_eyes`) when given.

        `ambient` is the scene's constant RGB ambient (times the material's
        ambient colour), or a :class:`~facerelight.SHAmbient` (an
        environment's, :func:`facerelight.lights_from_env`): a
        normal-dependent ambient in its place.

        `options` (:class:`FrameOptions`, its defaults when None), with any
        of its fields given as keywords over it (``shadows=False``), say how.
        Returns the (H, W, 4) float32 linear RGBA image; with
        ``readback="native"`` the target's own values, unconverted (the
        cheapest readback): uint8 on ``rgba8`` (value / 255 gives the
        float32 image), float16 on ``rgba16f``; with ``readback="none"``
        None, once the frame is drawn. :attr:`last_plan` tells which passes
        ran and why (the same as :meth:`plan` with the camera).
        """
        opts = with_overrides(options, overrides)
        if opts.readback == "queue":
            raise InputError(
                'readback: "queue" is for Renderer.stream, which reads the queued frames; '
                'expected "float32", "native" or "none"'
            )
        return self._draw(mesh, camera, lights, material, ambient, detail, eyes, opts)

    def _draw(
        self,
        mesh: Mesh,
        camera: Camera,
        lights: list[Light],
        material: Material | None,
        ambient: ArrayLike | SHAmbient,
        detail: ArrayLike | DetailHandle | None,
        eyes: Eyes | None,
        options: FrameOptions,
    ) -> NDArray[Any] | None:
        camera = self._camera(camera)
        with self._lock:
            gm, handle, la, amb, mat, eh, sh = self._frame_args(
                mesh, lights, material, ambient, detail, eyes
            )
            out, plan = self._inner.render(gm, handle, camera, la, amb, mat, options, eh, sh)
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
        options: FrameOptions | None = None,
        **common: Any,
    ) -> Iterator[NDArray[Any]]:
        """Draws a sequence of frames and yields their images in order, each
        read back while the next one draws (one frame of latency): the way
        to pull many frames to the CPU, e.g. for video.

        Each item of `frames` holds :meth:`render`'s keyword arguments for
        that frame (``mesh``, ``camera``, ``lights``, ``material``,
        ``ambient``, ``detail``, ``eyes``, ``options`` and option fields),
        over those given in `common`. The stream's ``readback``
        (``"float32"`` or ``"native"``, from `options` or `common`) is every
        frame's; a frame may not set its own. Frames are drawn as they are
        pulled: a frame's arguments are read once the previous frame's image
        is asked for.
        """
        if isinstance(frames, (str, bytes, Mapping)) or not isinstance(frames, Iterable):
            raise type_error("frames", "an iterable of dicts of render() arguments", frames)
        base = dict(common)
        base_options = with_overrides(
            base.pop("options", options), {k: base.pop(k) for k in _OPTION_FIELDS & set(base)}
        )
        readback = base_options.readback
        if readback not in ("float32", "native"):
            raise InputError(
                f'readback: a stream reads every frame back: expected "float32" or "native", '
                f"got {readback!r}"
            )
        unknown = set(base) - _FRAME_ARGS
        if unknown:
            raise InputError(f"stream: unknown render arguments {sorted(unknown)}")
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
                kw = {**base, **frame}
                unknown = set(kw) - _FRAME_ARGS - {"options"} - _OPTION_FIELDS
                if unknown or "readback" in kw:
                    raise InputError(
                        f"frames[{i}]: unknown render arguments {sorted(unknown)}"
                        if unknown
                        else f"frames[{i}]: readback is the stream's, not a frame's "
                        "(stream always reads back)"
                    )
                missing = {"mesh", "camera", "lights"} - set(kw)
                if missing:
                    raise InputError(f"frames[{i}]: missing {sorted(missing)}")
                opts = with_overrides(
                    kw.pop("options", base_options),
                    {k: kw.pop(k) for k in _OPTION_FIELDS & set(kw)},
                )
                self._draw(
                    kw["mesh"],
                    kw["camera"],
                    kw["lights"],
                    kw.get("material"),
                    kw.get("ambient", (0.0, 0.0, 0.0)),
                    kw.get("detail"),
                    kw.get("eyes"),
                    replace(opts, readback="queue"),
                )
                pending += 1
                if pending == 2:
                    pending -= 1
                    yield self._read_back(readback)
            while pending:
                pending -= 1
                yield self._read_back(readback)
        finally:
            # Stopped early (or failed): later renders start with an empty queue.
            with self._lock:
                self._inner.drop_queued_readbacks()
                self._streaming = False

    def _read_back(self, readback: str) -> NDArray[Any]:
        """The oldest frame a stream queued (renders of other threads take
        their own frame, the newest, and leave the stream's queued)."""
        with self._lock:
            out = self._inner.read_back(readback)
        return self._image(out)

    def plan(
        self,
        mesh: Mesh,
        lights: list[Light],
        material: Material | None = None,
        options: FrameOptions | None = None,
        *,
        camera: Camera | None = None,
        ambient: ArrayLike | SHAmbient = (0.0, 0.0, 0.0),
        detail: ArrayLike | DetailHandle | None = None,
        eyes: Eyes | None = None,
        **overrides: Any,
    ) -> dict[str, Any]:
        """The passes a frame would run and why, without drawing it: with the
        frame's `camera`, the plan :meth:`render` runs for the same
        arguments; without one the mesh is taken to fill the image.

        Keys: ``doubling_passes``, ``deferred``, ``lights`` (indices drawn), ``shadow_layers``
        ((light, layer, redrawn) triples), ``eyes``, ``passes`` ((name, runs,
        reason) triples) and ``explain`` (the same as text).
        """
        opts = with_overrides(options, overrides)
        cam = None if camera is None else self._camera(camera)
        with self._lock:
            gm, handle, la, amb, mat, eh, sh = self._frame_args(
                mesh, lights, material, ambient, detail, eyes
            )
            plan = self._inner.plan(gm, handle, cam, la, amb, mat, opts, eh, sh)
        return dict(plan)

    def gbuffer(self, mesh: Mesh, camera: Camera) -> GBuffer:
        """The G-buffer of `mesh` in `camera`'s pose, at the camera's image size."""
        check_instance(mesh, "mesh", Mesh)
        check_instance(camera, "camera", Camera)
        with self._lock:
            g = self._inner.gbuffer(mesh.positions, mesh.normals, mesh.indices, camera)
        return GBuffer(
            normal=g.normal,
            position=g.position,
            depth=g.depth,
            triangle=g.triangle,
            coverage=g.coverage,
        )


# The per-frame arguments of render() other than its options.
_FRAME_ARGS = {"mesh", "camera", "lights", "material", "ambient", "detail", "eyes"}
# The options a frame may name as keywords (``eyes`` there is the frame's
# eyes; FrameOptions.eyes is set through ``options``).
_OPTION_FIELDS = {f.name for f in fields(FrameOptions)} - _FRAME_ARGS
