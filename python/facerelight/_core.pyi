# Type stubs of the Rust extension module facerelight._core (rust/facerelight-py).
from os import PathLike
from typing import Any

import numpy as np
from numpy.typing import NDArray

MAX_LIGHTS: int
MAX_DOUBLING_PASSES: int

class Gpu:
    def __init__(self, adapter: str | None = None) -> None: ...
    def summary(self) -> dict[str, str]: ...
    def check_size(self, arg: str, width: int, height: int, kind: str) -> None: ...
    def limits(self) -> dict[str, int]: ...

class GpuMesh:
    @property
    def triangle_count(self) -> int: ...
    @property
    def caster_triangles(self) -> int: ...
    @property
    def caster_error(self) -> float: ...
    @property
    def caster_indices(self) -> NDArray[np.uint32]: ...

class DetailTexture:
    @property
    def size(self) -> tuple[int, int]: ...
    @property
    def format(self) -> str: ...
    @property
    def scale(self) -> float: ...

class Renderer:
    def __init__(
        self,
        gpu: Gpu,
        width: int,
        height: int,
        target: str,
        shadow_map_size: int = 1024,
        shadow_caster_error: float = 1.0,
        detail_format: str = "rgba16f",
    ) -> None: ...
    @property
    def size(self) -> tuple[int, int]: ...
    @property
    def target(self) -> str: ...
    @property
    def shadow_map_size(self) -> int: ...
    @property
    def shadow_caster_error(self) -> float: ...
    def upload_mesh(
        self,
        positions: NDArray[np.float32],
        normals: NDArray[np.float32] | None,
        uvs: NDArray[np.float32] | None,
        indices: NDArray[np.uint32],
    ) -> GpuMesh: ...
    def upload_detail(self, texture: NDArray[np.float32]) -> DetailTexture: ...
    def set_eyes(
        self, centres: NDArray[np.float32], forward: list[float], radius: float
    ) -> None: ...
    def render(
        self,
        mesh: GpuMesh,
        detail: DetailTexture | None,
        k: NDArray[np.float64],
        r: NDArray[np.float64],
        t: NDArray[np.float64],
        lights: NDArray[np.float32],
        ambient: NDArray[np.float32],
        material: NDArray[np.float32],
        doubling_passes: int | None = None,
        lighting: str = "pixel",
        shadows: bool = False,
        pcf_radius: int = 0,
        eyes: bool = False,
        force_all_passes: bool = False,
        readback: bool = True,
        cull: bool = False,
        shading: str = "auto",
        native: bool = False,
        queue: bool = False,
    ) -> tuple[NDArray[Any] | None, dict[str, Any]]: ...
    def read_back(self, native: bool = False) -> NDArray[Any]: ...
    @property
    def queued_readbacks(self) -> int: ...
    def drop_queued_readbacks(self) -> None: ...
    @property
    def detail_format(self) -> str: ...
    def plan(
        self,
        mesh: GpuMesh,
        detail: DetailTexture | None,
        lights: NDArray[np.float32],
        ambient: NDArray[np.float32],
        material: NDArray[np.float32],
        doubling_passes: int | None = None,
        lighting: str = "pixel",
        shadows: bool = False,
        pcf_radius: int = 0,
        eyes: bool = False,
        force_all_passes: bool = False,
        shading: str = "auto",
    ) -> dict[str, Any]: ...
    def gbuffer(
        self,
        positions: NDArray[np.float32],
        normals: NDArray[np.float32] | None,
        indices: NDArray[np.uint32],
        k: NDArray[np.float64],
        r: NDArray[np.float64],
        t: NDArray[np.float64],
        width: int,
        height: int,
    ) -> dict[str, NDArray[Any]]: ...

def load_obj(path: str | PathLike[str]) -> dict[str, NDArray[Any]]: ...
def vertex_normals(
    positions: NDArray[np.float32], indices: NDArray[np.uint32]
) -> NDArray[np.float32]: ...
def write_png(path: str | PathLike[str], image: NDArray[np.float32]) -> None: ...
def write_exr(path: str | PathLike[str], image: NDArray[np.float32]) -> None: ...
def read_exr(path: str | PathLike[str]) -> NDArray[np.float32]: ...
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
