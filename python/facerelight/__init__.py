"""facerelight: relight human faces in real time.

From a 3D face scan, one calibrated flash photograph taken in a dark room and
a photograph of a mirror ball, build a *relightable face* (a detail texture
and the parameters of a Phong skin model) and render it under any lights.
The method is that of Paris, Sillion & Quan, "Lightweight Face Relighting"
(Pacific Graphics 2003).
"""

from __future__ import annotations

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
from .render import GBuffer, Renderer  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "AdapterError",
    "ArgumentTypeError",
    "AssetError",
    "Camera",
    "DeviceError",
    "FaceRelightError",
    "GBuffer",
    "InputError",
    "Light",
    "MAX_LIGHTS",
    "Material",
    "Mesh",
    "Renderer",
    "RendererBusyError",
    "load_lights",
]
