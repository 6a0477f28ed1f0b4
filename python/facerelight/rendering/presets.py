"""Named points of the speed/accuracy trade: ``fast``, ``balanced``, ``accurate``.

Each preset fixes the knobs of acquisition and of rendering. They were
chosen from the Pareto front measured by ``benches/tradeoff.py`` on the
bundled capture (see the README's trade-off table): every preset is a point
of that front.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ..acquisition.pipeline import AcquireOptions
from ..errors import InputError
from .options import FrameOptions

__all__ = ["Preset", "PRESETS", "preset"]


@dataclass(frozen=True)
class Preset:
    name: str
    # Rendering.
    target: str
    lighting: str
    shadows: bool
    shadow_map_size: int
    pcf_radius: int
    # Shadow casters simplified within this many shadow-map texels (0: full mesh).
    shadow_caster_error: float
    # How the detail texture is stored: "rgba16f" or "rgba8" (the paper's).
    detail_format: str
    # Simplify the mesh to about this many triangles first (None: keep it).
    mesh_triangles: int | None
    # Acquisition.
    map_res_deg: float
    fit_max_iter: int
    fit_tol: float
    # Skin pixels the fit uses (evenly spread); None: all.
    fit_pixels: int | None
    detail_reference: str
    # The skin model: "phong" (the paper's; the cheapest acquisition and
    # frame) or "auto" (the microfacet model where the photo supports it).
    specular_model: str

    def acquire_options(self) -> AcquireOptions:
        return AcquireOptions(
            map_res_deg=self.map_res_deg,
            fit_max_iter=self.fit_max_iter,
            fit_tol=self.fit_tol,
            fit_pixels=self.fit_pixels,
            detail_reference=self.detail_reference,
            specular_model=self.specular_model,
        )

    @property
    def options(self) -> FrameOptions:
        """The preset's frame options (the library's defaults for the rest)."""
        return FrameOptions(
            lighting=self.lighting, shadows=self.shadows, pcf_radius=self.pcf_radius
        )

    def renderer_settings(self) -> dict[str, Any]:
        """Keyword arguments of :class:`facerelight.rendering.renderer.Renderer`."""
        return {
            "target": self.target,
            "shadow_map_size": self.shadow_map_size,
            "shadow_caster_error": self.shadow_caster_error,
            "detail_format": self.detail_format,
        }

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# From the fronts of benches/results/tradeoff.md (run of benches/tradeoff.py):
# "accurate" is the most accurate front point, "balanced" the cheapest
# within 0.25 dB of it, "fast" the cheapest within 1 dB (costs within 10 %
# count as ties); render and acquisition knobs from their own fronts. The
# acquisition half was measured on the one bundled capture: looser fits
# scored as well as the library defaults there, which need not hold for
# every capture. The skin model was added after that run: "fast" keeps the
# paper's Phong, the others the library's per-capture choice (its cost and
# gain: benches/results/light_sweep.md and docs/performance.md's lobe rows).
PRESETS: dict[str, Preset] = {
    "fast": Preset(
        name="fast",
        target="rgba16f",
        lighting="pixel",
        shadows=True,
        shadow_map_size=1024,
        pcf_radius=0,
        shadow_caster_error=1.0,
        detail_format="rgba16f",
        mesh_triangles=None,
        map_res_deg=5.0,
        fit_max_iter=50,
        fit_tol=1e-3,
        fit_pixels=5000,
        detail_reference="phong",
        specular_model="phong",
    ),
    "balanced": Preset(
        name="balanced",
        target="rgba16f",
        lighting="pixel",
        shadows=True,
        shadow_map_size=2048,
        pcf_radius=1,
        shadow_caster_error=1.0,
        detail_format="rgba16f",
        mesh_triangles=None,
        map_res_deg=5.0,
        fit_max_iter=50,
        fit_tol=1e-3,
        fit_pixels=5000,
        detail_reference="phong",
        specular_model="auto",
    ),
    "accurate": Preset(
        name="accurate",
        target="rgba16f",
        lighting="pixel",
        shadows=True,
        shadow_map_size=2048,
        pcf_radius=1,
        shadow_caster_error=1.0,
        detail_format="rgba16f",
        mesh_triangles=None,
        map_res_deg=2.0,
        fit_max_iter=200,
        fit_tol=1e-3,
        fit_pixels=None,
        detail_reference="phong",
        specular_model="auto",
    ),
}


def preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"preset: expected one of {sorted(PRESETS)}, got {name!r}") from None
