"""The relightable face: a versioned folder written atomically, validated on load.

Layout of an asset folder::

    params.json          format_version, material, flash, ambient_rgb, eyes, camera, ...
    mesh.obj             the scan with texture coordinates into the detail texture
    detail.exr           the detail texture (linear RGB multipliers, section 3)
    reflectance_map.exr  the Gaussian-sphere reflectance map of the flash photo
    figures/             pictures of each stage, for people

``params.json`` carries ``"written_by": "facerelight"``: the mark that lets a
later save replace the folder (with ``overwrite``) and nothing else. The folder
is assembled under a temporary name beside the target and renamed in one step,
so a failed run leaves nothing half-written (see :mod:`facerelight.io.outputs`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from .._checks import check_optional, check_path
from ..acquisition.shading import ShadingModel
from ..camera import Camera
from ..errors import AssetError, InputError
from ..lights import Material
from ..mesh import Mesh
from .images import read_linear, write_exr
from .outputs import ASSET, WRITTEN_BY, write_folder

__all__ = ["FORMAT_VERSION", "RelightableFace", "write_atomically"]

FORMAT_VERSION = 3
"""The newest format read and written. Version 2 adds ``shading`` (the skin
model, :class:`facerelight.shading.ShadingModel`), version 3 its
``untinted_specular`` (a detail that tints the diffuse terms only); a face is
written with the oldest version that holds it (the paper's Phong model with
a detail that tints everything: version 1, which every reader takes)."""
FORMAT_VERSIONS = (1, 2, 3)
PARAMS = "params.json"
MESH = "mesh.obj"
DETAIL = "detail.exr"
REFLECTANCE_MAP = "reflectance_map.exr"
EXR_MAGIC = b"\x76\x2f\x31\x01"
_FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass
class RelightableFace:
    """Everything needed to relight a face: mesh with UVs, detail texture and
    the Phong parameters of section 4, in flash units."""

    mesh: Mesh
    detail: NDArray[np.float32]
    material: Material
    flash_position: NDArray[np.float64]
    flash_direction: NDArray[np.float64]
    flash_rgb: NDArray[np.float64]
    ambient_rgb: NDArray[np.float64]
    camera: Camera
    eyes: list[list[float]] = field(default_factory=list)
    reflectance_map: NDArray[np.float32] | None = None
    map_res_deg: float = 1.0
    extra: dict[str, Any] = field(default_factory=dict)
    # Point lights' intensities hold at this distance (the flash's, in mesh
    # units) and fall off as (d0 / d)^2; 0: no fall-off.
    attenuation_distance: float = 0.0
    # The skin model; Phong (the paper's) unless acquisition chose another.
    shading: ShadingModel = field(default_factory=ShadingModel)

    def occlusion(self) -> NDArray[np.float32]:
        """The mesh's ambient occlusion and bent normals baked in its uv space
        (the detail texture's): (512, 512, 4) float32 of ``(A b, A)``, A the
        cosine-weighted share of the sky a point sees, b the mean direction
        it sees it in (see ``facerelight-core/src/occlusion.rs``). A
        spherical-harmonic ambient is weighted by it. Baked on first use
        (128 rays a vertex, a fraction of a second for a scan) and kept."""
        cached = self.__dict__.get("_occlusion")
        if cached is not None and cached[0] is self.mesh:
            return cast(NDArray[np.float32], cached[1])
        from .. import _core

        m = self.mesh
        occ = np.asarray(
            _core.bake_occlusion(
                m.positions,
                m.normals,
                m.uvs,
                m.indices,
                _core.OCCLUSION_TEXTURE_SIZE,
                _core.OCCLUSION_RAYS,
            )
        )
        occ.setflags(write=False)
        self.__dict__["_occlusion"] = (self.mesh, occ)
        return occ

    def params(self) -> dict[str, Any]:
        """What ``params.json`` holds: the format version, the material, the flash,
        the ambient light, the eyes, the camera, the names of the asset's files
        and the acquisition's notes."""
        m = self.material
        phong = self.shading.specular == "phong" and not self.shading.untinted_specular
        shading = (
            {}
            if phong
            else {
                "shading": {
                    "specular_model": self.shading.specular,
                    "diffuse_model": self.shading.diffuse,
                    "roughness": self.shading.roughness,
                    "f0": self.shading.f0,
                    # Only where set: version 2 files stay as they were.
                    **(
                        {
                            "untinted_specular": True,
                            "untinted_knee": self.shading.untinted_knee,
                        }
                        if self.shading.untinted_specular
                        else {}
                    ),
                }
            }
        )
        return {
            "format_version": (
                1 if phong else FORMAT_VERSION if self.shading.untinted_specular else 2
            ),
            "written_by": WRITTEN_BY,
            "material": {
                "diffuse_rgb": list(m.diffuse),
                "ambient_rgb": list(m.ambient),
                "specular_intensity": m.specular[0],
                "shininess": m.shininess,
            },
            "flash": {
                "position": self.flash_position.tolist(),
                "direction": self.flash_direction.tolist(),
                "color": self.flash_rgb.tolist(),
                "power": 1.0,
                "attenuation_distance": self.attenuation_distance,
            },
            "ambient_rgb": self.ambient_rgb.tolist(),
            "eyes": self.eyes,
            "camera": self.camera.to_dict(),
            "reflectance_map": {"file": REFLECTANCE_MAP, "res_deg": self.map_res_deg},
            "files": {"mesh": MESH, "detail": DETAIL},
            **shading,
            **{k: v for k, v in self.extra.items() if k != "written_by"},
        }

    def _repr_png_(self) -> bytes:
        """A small relit preview, for notebooks (see :mod:`facerelight.notebook`)."""
        from ..notebook import preview_png

        return preview_png(self)

    def save(
        self,
        path: str | os.PathLike[str],
        figures: dict[str, NDArray] | None = None,
        overwrite: bool = False,
    ) -> Path:
        """Write the asset folder at ``path`` atomically (see :mod:`facerelight.io.outputs`).

        A missing or empty ``path`` is written; an existing asset is replaced
        only with ``overwrite``, and stays whole until the new one is complete;
        anything else there is never touched (an OutputError).
        """
        path = check_path(path, "path")
        check_optional(figures, "figures", dict, "a dict of name: image, or None")

        def fill(tmp: Path) -> None:
            self.mesh.save_obj(tmp / MESH)
            write_exr(tmp / DETAIL, self.detail)
            if self.reflectance_map is not None:
                write_exr(tmp / REFLECTANCE_MAP, self.reflectance_map)
            if figures:
                from .images import write_png

                (tmp / "figures").mkdir()
                for name, img in figures.items():
                    write_png(tmp / "figures" / f"{name}.png", img)
            (tmp / PARAMS).write_text(json.dumps(_jsonable(self.params()), indent=1))

        return write_atomically(Path(path), fill, overwrite=overwrite)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RelightableFace:
        """Loads and checks an asset; anything missing or inconsistent is an AssetError.

        ``params.json`` is checked strictly (see :mod:`facerelight.io._schemas`):
        unknown keys, strings or booleans for numbers and NaN are refused,
        naming the file and the JSON path of the bad value."""
        from ._schemas import ParamsFile, read_json, validate

        path = check_path(path, "path")
        root = Path(path)
        if not os.path.lexists(root):
            raise AssetError(f"asset: no such folder: {root}")
        if not root.is_dir():
            raise AssetError(f"asset: {root} is not a folder (expected a relightable-face asset)")
        pfile = root / PARAMS
        if not pfile.exists():
            raise AssetError(f"asset: {root} has no {PARAMS}")
        pfile, p = read_json(pfile, "asset", error=AssetError)
        if not isinstance(p, dict):
            raise AssetError(f"asset: {pfile} must hold a JSON object")
        version = p.get("format_version")
        if type(version) is not int or version not in FORMAT_VERSIONS:
            raise AssetError(
                f"asset: {pfile} has format_version {version!r}; this facerelight reads "
                f"versions {', '.join(map(str, FORMAT_VERSIONS))}"
            )
        if version == 1 and "shading" in p:
            raise AssetError(f"asset: {pfile}: shading needs format_version 2, found 1")
        shading_block = p.get("shading")
        if version < 3 and isinstance(shading_block, dict) and "untinted_specular" in shading_block:
            raise AssetError(
                f"asset: {pfile}: shading.untinted_specular needs format_version 3, found {version}"
            )
        s = validate(ParamsFile, p, f"asset: {pfile}", AssetError)
        for key in ("material", "flash", "ambient_rgb", "eyes", "camera"):
            # The renderer takes float32: such a value would be inf there.
            big = _past_float32(p.get(key), key)
            if big is not None:
                raise AssetError(
                    f"asset: {pfile}: {big[0]}: {big[1]} is past the renderer's float32 "
                    f"range (at most {_FLOAT32_MAX:.4g})"
                )
        m = s.material
        ambient_m = m.diffuse_rgb if m.ambient_rgb is None else m.ambient_rgb
        try:
            camera = Camera._from_schema(s.camera, "camera")
            sh = s.shading
            shading = (
                ShadingModel(shininess=m.shininess)
                if sh is None
                else ShadingModel(
                    sh.specular_model,
                    sh.diffuse_model,
                    shininess=m.shininess,
                    roughness=sh.roughness,
                    f0=sh.f0,
                    untinted_specular=sh.untinted_specular,
                    untinted_knee=sh.untinted_knee,
                )
            )
            material = shading.material(
                ambient=(ambient_m[0], ambient_m[1], ambient_m[2]),
                diffuse=(m.diffuse_rgb[0], m.diffuse_rgb[1], m.diffuse_rgb[2]),
                specular_intensity=m.specular_intensity,
            )
        except InputError as e:
            raise AssetError(f"asset: {pfile}: {e}") from e
        for name in (MESH, DETAIL):
            if (root / name).is_dir():
                raise AssetError(f"asset: {root / name} is a folder; expected a file")
            if (root / name).exists() and not (root / name).is_file():
                raise AssetError(f"asset: {root / name} is not a regular file")
            if not (root / name).is_file():
                raise AssetError(f"asset: {root} is missing {name}")
        with open(root / DETAIL, "rb") as fh:
            # The detail multipliers are linear floats: an 8-bit image put in
            # their place would read as other, wrong multipliers.
            if fh.read(4) != EXR_MAGIC:
                raise AssetError(
                    f"asset: {root / DETAIL} is not an EXR file (the detail texture "
                    "facerelight writes is one)"
                )
        try:
            mesh = Mesh.load(root / MESH)
            detail = read_linear(root / DETAIL, "detail")
        except (InputError, OSError) as e:
            raise AssetError(f"asset: {root}: {e}") from e
        if mesh.uvs is None:
            raise AssetError(f"asset: {root / MESH} has no texture coordinates")
        if np.any(detail < 0):
            raise AssetError(f"asset: {root / DETAIL} holds negative multipliers")
        rmap = None
        if (root / REFLECTANCE_MAP).is_file():
            rmap = read_linear(root / REFLECTANCE_MAP, "reflectance map")
        known = set(ParamsFile.model_fields) - {"acquisition"}
        f = s.flash
        return cls(
            mesh=mesh,
            detail=detail,
            material=material,
            flash_position=np.asarray(f.position, dtype=np.float64),
            flash_direction=np.asarray(f.direction, dtype=np.float64),
            flash_rgb=np.asarray(f.color, dtype=np.float64),
            ambient_rgb=np.asarray(s.ambient_rgb, dtype=np.float64),
            camera=camera,
            eyes=[list(e) for e in s.eyes or []],
            reflectance_map=rmap,
            map_res_deg=1.0 if s.reflectance_map is None else s.reflectance_map.res_deg,
            extra={k: v for k, v in p.items() if k not in known},
            attenuation_distance=f.attenuation_distance,
            shading=shading,
        )


def _past_float32(value: Any, path: str) -> tuple[str, int | float] | None:
    """The JSON path and value of the first number in ``value`` past float32's range."""
    if isinstance(value, dict):
        items: Any = ((f"{path}.{k}", v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if abs(value) > _FLOAT32_MAX:
                return path, value
        return None
    for sub, v in items:
        found = _past_float32(v, sub)
        if found is not None:
            return found
    return None


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def write_atomically(target: Path, fill: Callable[[Path], None], overwrite: bool = False) -> Path:
    """Runs `fill(tmp_dir)` and then puts tmp_dir at `target` in one step.

    `target` may be missing or an empty folder; an existing asset is replaced
    only with `overwrite`, after `fill` succeeded (swapped in one step, so the
    old asset stays whole until the new one is complete); anything else is
    refused. On any failure the temporary folder is removed and `target` is
    untouched. Debris of an earlier, interrupted write to `target` is removed.
    """
    return write_folder(target, fill, ASSET, "asset", overwrite=overwrite)
