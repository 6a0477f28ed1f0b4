"""facerelight: relight human faces in real time.

From a 3D face scan, one calibrated flash photograph taken in a dark room and
a photograph of a mirror ball, build a *relightable face* (a detail texture
and the parameters of a Phong skin model) and render it under any lights.
The method is that of Paris, Sillion & Quan, "Lightweight Face Relighting"
(Pacific Graphics 2003).

A capture to a relit image, on the bundled sample:

    import facerelight as fr
    from facerelight.data import sample_capture_dir, sample_face_obj

    cap = sample_capture_dir()
    a = fr.acquire(sample_face_obj(), cap / "flash.png", cap / "camera.json",
                   cap / "probe.png", mask=cap / "skin_mask.png")
    a.face.save("me.face")
    lights, ambient = fr.load_lights(cap / "lights" / "side30.json")
    fr.write_png("relit.png", fr.relight(a.face, lights, ambient=ambient))

What is here, by stage:

- acquisition: `acquire` (and `acquire_sample`, `AcquireOptions`) builds a
  `RelightableFace`; its stages are in `facerelight.acquisition`.
- rendering: `relight` draws a face under lights, `Renderer` draws any
  `Mesh` seen by a `Camera` under `Light`s with a `Material`; `preset`
  and `PRESETS` name trade-offs of speed and accuracy. More in
  `facerelight.rendering`.
- environments: `lights_from_env` (and `extract_env`) turns an HDR
  environment map into lights and an `SHAmbient` (a normal-dependent
  ambient); `choose_env_lights` finds the fewest lights a frame needs;
  `relight(face, env=PATH)` lights a face by one.
- files: `RelightableFace.save` / `RelightableFace.load`, `load_lights`,
  `read_linear`, `write_png`, `write_exr`; every format is in
  `facerelight.io`.
- datasets: `run_batch` draws many faces under many lightings (the
  ``facerelight batch`` command; :mod:`facerelight.batch`), and
  `olat_relight` relights a one-light-at-a-time basis by an environment.
- scores: `evaluate_images`, `compare` (PSNR, SSIM, CIEDE2000).
- errors: everything raised on purpose is a `FaceRelightError`; a bad
  argument or input file is an `InputError` (also a `ValueError`), a bad
  asset an `AssetError`.

The names of the pipeline (``acquire``, ``relight``, ...) are imported on
first use, so ``import facerelight`` stays quick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._environment import prepare as _prepare

# Before anything loads OpenCV or the Vulkan loader.
_prepare()

from .camera import Camera  # noqa: E402
from .errors import (  # noqa: E402
    AdapterError,
    ArgumentTypeError,
    AssetError,
    DeviceError,
    FaceRelightError,
    InputError,
    RendererBusyError,
)
from .lights import MAX_LIGHTS, Light, Material, load_lights  # noqa: E402
from .mesh import Mesh  # noqa: E402
from .rendering.options import FrameOptions  # noqa: E402
from .rendering.renderer import Eyes, GBuffer, Renderer  # noqa: E402

__version__ = "0.1.0"

if TYPE_CHECKING:
    from .acquisition.pipeline import AcquireOptions, acquire, acquire_sample
    from .batch.olat import olat_relight
    from .batch.run import run_batch
    from .environment_lights import SHAmbient, extract_env, lights_from_env
    from .evaluate import compare, evaluate_images
    from .io.asset import RelightableFace
    from .io.images import read_linear, write_exr, write_png
    from .rendering.env_choice import choose_env_lights
    from .rendering.presets import PRESETS, Preset, preset
    from .rendering.relight import relight

# The pipeline's entry points load OpenCV and the fitting code; they are
# imported on first use, so `import facerelight` stays quick (and a Ctrl-C
# during it is a plain interrupt, not a half-imported OpenCV).
_LAZY = {
    "AcquireOptions": "acquisition.pipeline",
    "acquire": "acquisition.pipeline",
    "acquire_sample": "acquisition.pipeline",
    "RelightableFace": "io.asset",
    "relight": "rendering.relight",
    "Preset": "rendering.presets",
    "preset": "rendering.presets",
    "PRESETS": "rendering.presets",
    "lights_from_env": "environment_lights",
    "extract_env": "environment_lights",
    "choose_env_lights": "rendering.env_choice",
    "SHAmbient": "environment_lights",
    "compare": "evaluate",
    "evaluate_images": "evaluate",
    "read_linear": "io.images",
    "write_png": "io.images",
    "write_exr": "io.images",
    "olat_relight": "batch.olat",
    "run_batch": "batch.run",
}


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'facerelight' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "AcquireOptions",
    "AdapterError",
    "ArgumentTypeError",
    "AssetError",
    "Camera",
    "DeviceError",
    "Eyes",
    "FaceRelightError",
    "FrameOptions",
    "GBuffer",
    "InputError",
    "Light",
    "MAX_LIGHTS",
    "Material",
    "Mesh",
    "PRESETS",
    "Preset",
    "RelightableFace",
    "Renderer",
    "RendererBusyError",
    "SHAmbient",
    "acquire",
    "acquire_sample",
    "choose_env_lights",
    "compare",
    "evaluate_images",
    "extract_env",
    "lights_from_env",
    "load_lights",
    "olat_relight",
    "preset",
    "read_linear",
    "relight",
    "run_batch",
    "write_exr",
    "write_png",
]
