# Type stubs of the Rust extension module facerelight._core (rust/facerelight-py).
# Checked against the module by `python -m mypy.stubtest facerelight._core`
# (scripts/test.sh).
from os import PathLike
from typing import Any, final

import numpy as np
from numpy.typing import NDArray

# The binding reads these by attribute (see rust/facerelight-py/src/conversions.rs).
from facerelight.camera import Camera
from facerelight.lights import Light, Material
from facerelight.rendering.options import FrameOptions

__all__ = [
    "CORNEA_RADIUS_MM",
    "DEFAULT_CASTER_ERROR_TEXELS",
    "DEFAULT_SHADOW_MAP_SIZE",
    "DetailTexture",
    "EYE_SHININESS",
    "Eyes",
    "GBuffer",
    "Gpu",
    "GpuMesh",
    "MAX_DOUBLING_PASSES",
    "MAX_LIGHTS",
    "MAX_PCF_RADIUS",
    "MAX_QUEUED_READBACKS",
    "NO_TRIANGLE",
    "OCCLUSION_RAYS",
    "OCCLUSION_TEXTURE_SIZE",
    "Renderer",
    "bake_occlusion",
    "check_env_size",
    "env_lights",
    "load_obj",
    "read_env",
    "read_exr",
    "reflectance_map",
    "sample_reflectance_map",
    "simplify",
    "vertex_normals",
    "write_exr",
    "write_png",
]

MAX_LIGHTS: int
MAX_DOUBLING_PASSES: int
MAX_PCF_RADIUS: int
MAX_QUEUED_READBACKS: int
DEFAULT_SHADOW_MAP_SIZE: int
DEFAULT_CASTER_ERROR_TEXELS: float
CORNEA_RADIUS_MM: float
EYE_SHININESS: float
NO_TRIANGLE: int
OCCLUSION_RAYS: int
OCCLUSION_TEXTURE_SIZE: int

@final
class Gpu:
    def __new__(cls, adapter: str | None = None) -> Gpu: ...
    def summary(self) -> dict[str, str]: ...
    def check_size(self, arg: str, width: int, height: int, kind: str) -> None: ...
    def limits(self) -> dict[str, int]: ...

@final
class GpuMesh:
    @property
    def triangle_count(self) -> int: ...
    @property
    def caster_triangles(self) -> int: ...
    @property
    def caster_error_mesh_units(self) -> float: ...
    @property
    def caster_indices(self) -> NDArray[np.uint32]: ...

@final
class DetailTexture:
    @property
    def size(self) -> tuple[int, int]: ...
    @property
    def format(self) -> str: ...
    @property
    def scale(self) -> float: ...

@final
class Eyes:
    @property
    def count(self) -> int: ...
    @property
    def radius(self) -> float: ...

@final
class GBuffer:
    @property
    def normal(self) -> NDArray[np.float32]: ...
    @property
    def position(self) -> NDArray[np.float32]: ...
    @property
    def depth(self) -> NDArray[np.float32]: ...
    @property
    def coverage(self) -> NDArray[np.bool_]: ...
    @property
    def triangle(self) -> NDArray[np.uint32]: ...

@final
class Renderer:
    def __new__(
        cls,
        gpu: Gpu,
        width: int,
        height: int,
        target: str,
        shadow_map_size: int = ...,  # DEFAULT_SHADOW_MAP_SIZE
        shadow_caster_error_texels: float = ...,  # DEFAULT_CASTER_ERROR_TEXELS
        detail_format: str = "rgba16f",
    ) -> Renderer: ...
    @property
    def size(self) -> tuple[int, int]: ...
    @property
    def target(self) -> str: ...
    @property
    def detail_format(self) -> str: ...
    @property
    def shadow_map_size(self) -> int: ...
    @property
    def static_shade_bytes(self) -> int: ...
    def release_static_shade(self) -> None: ...
    @property
    def shadow_caster_error_texels(self) -> float: ...
    @property
    def queued_readbacks(self) -> int: ...
    def upload_mesh(
        self,
        positions: NDArray[np.float32],
        normals: NDArray[np.float32] | None,
        uvs: NDArray[np.float32] | None,
        indices: NDArray[np.uint32],
    ) -> GpuMesh: ...
    def upload_detail(
        self, texture: NDArray[np.float32], occlusion: NDArray[np.float32] | None = None
    ) -> DetailTexture: ...
    def upload_eyes(
        self, centres: NDArray[np.float32], forward: list[float], radius: float
    ) -> Eyes: ...
    def render(
        self,
        mesh: GpuMesh,
        detail: DetailTexture | None,
        camera: Camera,
        lights: list[Light],
        ambient: list[float],
        material: Material,
        options: FrameOptions,
        eyes: Eyes | None = None,
        sh: list[list[float]] | None = None,
    ) -> tuple[NDArray[Any] | None, dict[str, Any]]: ...
    def read_back(self, readback: str = "float32") -> NDArray[Any]: ...
    def drop_queued_readbacks(self) -> None: ...
    def plan(
        self,
        mesh: GpuMesh,
        detail: DetailTexture | None,
        camera: Camera | None,
        lights: list[Light],
        ambient: list[float],
        material: Material,
        options: FrameOptions,
        eyes: Eyes | None = None,
        sh: list[list[float]] | None = None,
    ) -> dict[str, Any]: ...
    def gbuffer(
        self,
        positions: NDArray[np.float32],
        normals: NDArray[np.float32] | None,
        indices: NDArray[np.uint32],
        camera: Camera,
    ) -> GBuffer: ...

def load_obj(path: str | PathLike[str]) -> dict[str, NDArray[Any]]: ...
def vertex_normals(
    positions: NDArray[np.float32], indices: NDArray[np.uint32]
) -> NDArray[np.float32]: ...
def write_png(path: str | PathLike[str], image: NDArray[np.float32]) -> None: ...
def write_exr(path: str | PathLike[str], image: NDArray[np.float32]) -> None: ...
def read_exr(path: str | PathLike[str]) -> NDArray[np.float32]: ...
def read_env(path: str | PathLike[str], max_pixels: int | None = None) -> NDArray[np.float32]: ...
def check_env_size(what: str, width: int, height: int, max_pixels: int | None = None) -> None: ...
def bake_occlusion(
    positions: NDArray[np.float32],
    normals: NDArray[np.float32] | None,
    uvs: NDArray[np.float32] | None,
    indices: NDArray[np.uint32],
    size: int,
    rays: int,
) -> NDArray[np.float32]: ...
def env_lights(
    env: NDArray[np.float32],
    max_lights: int,
    rotate_deg: float,
    scale: float,
    regions: bool = False,
) -> tuple[list[tuple[list[float], list[float], float]], NDArray[np.float32]]: ...
def reflectance_map(
    normals: NDArray[np.float32], colors: NDArray[np.float32], res_deg: float
) -> dict[str, Any]: ...
def sample_reflectance_map(
    map: NDArray[np.float32], res_deg: float, normals: NDArray[np.float32]
) -> NDArray[np.float32]: ...
def simplify(
    positions: NDArray[np.float32],
    normals: NDArray[np.float32] | None,
    uvs: NDArray[np.float32] | None,
    indices: NDArray[np.uint32],
    target_triangles: int,
) -> dict[str, Any]: ...
