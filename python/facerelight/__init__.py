"""facerelight: relight human faces in real time.

From a 3D face scan, one calibrated flash photograph taken in a dark room and
a photograph of a mirror ball, build a *relightable face* (a detail texture
and the parameters of a Phong skin model) and render it under any lights.
The method is that of Paris, Sillion & Quan, "Lightweight Face Relighting"
(Pacific Graphics 2003).
"""

from __future__ import annotations

from .camera import Camera
from .errors import (
    AdapterError,
    AssetError,
    DeviceError,
    FaceRelightError,
    InputError,
)
from .lights import MAX_LIGHTS, Light, Material, load_lights
from .mesh import Mesh
from .render import GBuffer, Renderer

__version__ = "0.1.0"

__all__ = [
    "AdapterError",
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
    "load_lights",
]
