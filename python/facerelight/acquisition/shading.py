"""The skin's shading models, evaluated in numpy (the reference of the shaders).

Two models share one form, linear in the skin colour and the specular
intensity. For a light of RGB intensity ``c`` (colour x power) at a point
with unit normal n, unit vector l to the light and v to the eye::

    I = skin * (A + sum_lights c * vis * falloff * Fd)
        + i_s * sum_lights c * vis * falloff * Fs

with ``A`` the ambient light (the probe's, scaled), ``vis`` the light's
shadow visibility, ``falloff`` = (d0 / d)^2 for a point light with an
attenuation distance d0 (else 1), and the per-light factors Fd, Fs zero
where n.l <= GRAZING_COSINE:

* ``phong`` (the paper's, section 4): Fd = n.l, Fs = max(r.v, 0)^s with
  r = 2 (n.l) n - l;
* ``ggx``: Fd = n.l (``lambert``) or n.l * B (``burley``, Burley's 2012
  diffuse: B = (1 + (F90 - 1)(1 - n.l)^5)(1 + (F90 - 1)(1 - n.v)^5),
  F90 = 0.5 + 2 r (l.h)^2 with r = sqrt(alpha)); Fs = pi * D * V * F * n.l,
  the GGX (Trowbridge-Reitz) distribution D = alpha^2 / (pi ((n.h)^2
  (alpha^2 - 1) + 1)^2), the height-correlated Smith visibility
  V = 0.5 / (n.l sqrt((n.v)^2 (1 - alpha^2) + alpha^2) + n.v sqrt((n.l)^2
  (1 - alpha^2) + alpha^2)) (= G / (4 n.l n.v)) and Schlick's Fresnel
  F = f0 + (1 - f0)(1 - v.h)^5, h = normalize(l + v); n.v clamped to
  [MIN_NV, 1].

The factor pi puts the specular lobe in the diffuse term's units (the skin
colour is the albedo times the flash's irradiance over pi), so i_s is the
specular albedo in those units. ``docs/specular_model.md`` states the same
equations for the shaders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..lights import DIFFUSE_MODELS, SPECULAR_MODELS, Material

__all__ = [
    "SPECULAR_MODELS",
    "DIFFUSE_MODELS",
    "SKIN_F0",
    "GRAZING_COSINE",
    "ShadingModel",
    "ggx_distribution",
    "light_factors",
    "shade",
]

# Schlick's F0 of skin's oily layer, refractive index 1.4: ((n - 1) / (n + 1))^2.
SKIN_F0 = ((1.4 - 1.0) / (1.4 + 1.0)) ** 2
# As the shaders: a light lights a point only where n.l exceeds this.
GRAZING_COSINE = 1e-4
# n.v is held at least this (silhouette points seen edge-on).
MIN_NV = 1e-4
_MIN_LENGTH = 1e-12


@dataclass(frozen=True)
class ShadingModel:
    """Which model and its non-linear parameters: the Phong exponent, or the
    GGX roughness alpha (= perceptual roughness squared) and Schlick's F0;
    and whether the detail texture leaves the specular term untinted
    (:class:`facerelight.Material`'s ``untinted_specular``)."""

    specular: str = "phong"
    diffuse: str = "lambert"
    shininess: float = 1.0
    roughness: float = 0.3
    f0: float = SKIN_F0
    untinted_specular: bool = False
    untinted_knee: float = 0.0

    def __post_init__(self) -> None:
        if self.specular not in SPECULAR_MODELS:
            raise InputError(
                f"specular_model: expected one of {SPECULAR_MODELS}, got {self.specular!r}"
            )
        if self.diffuse not in DIFFUSE_MODELS:
            raise InputError(
                f"diffuse_model: expected one of {DIFFUSE_MODELS}, got {self.diffuse!r}"
            )
        if self.specular == "phong" and self.diffuse != "lambert":
            raise InputError("diffuse_model: the Phong model's diffuse term is Lambert's")
        for name, lo, hi in (
            ("shininess", 0.0, math.inf),
            ("roughness", 1e-3, 1.0),
            ("f0", 0.0, 1.0),
            ("untinted_knee", 0.0, 1.0),
        ):
            value = float(getattr(self, name))
            if not math.isfinite(value) or not lo <= value <= hi:
                raise InputError(f"{name}: expected a value in [{lo}, {hi}], got {value!r}")

    def material(
        self,
        ambient: tuple[float, float, float],
        diffuse: tuple[float, float, float],
        specular_intensity: float,
    ) -> Material:
        """The renderer's material for this model: the given colours, a grey
        specular of ``specular_intensity``, and the model's terms (the
        shaders evaluate the same equations as :func:`light_factors`)."""
        s = float(specular_intensity)
        # The paper's Phong keeps Material's defaults for the lobe's terms.
        lobe: dict[str, Any] = (
            {}
            if self.specular == "phong"
            else {
                "specular_model": self.specular,
                "diffuse_model": self.diffuse,
                "roughness": self.roughness,
                "f0": self.f0,
            }
        )
        return Material(
            ambient,
            diffuse,
            (s, s, s),
            shininess=self.shininess,
            untinted_specular=self.untinted_specular,
            untinted_knee=self.untinted_knee,
            **lobe,
        )


def _unit(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _MIN_LENGTH)


def ggx_distribution(n_dot_h: NDArray[np.float64], alpha: float) -> NDArray[np.float64]:
    """The GGX (Trowbridge-Reitz) distribution of microfacet normals of width
    ``alpha`` at the cosines ``n_dot_h`` (in [0, 1]):
    D = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2), per steradian of half
    vectors, normalised so that the microfacets' projected area is the
    surface's: the integral of D (n.h) over the hemisphere is 1."""
    a2 = alpha * alpha
    denom = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0
    return a2 / (math.pi * denom * denom)


def light_factors(
    model: ShadingModel,
    normals: NDArray[np.floating],
    positions: NDArray[np.floating],
    eye: NDArray[np.floating],
    light_position: NDArray[np.floating] | None = None,
    light_direction: NDArray[np.floating] | None = None,
    attenuation_distance: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fd * falloff and Fs * falloff (see the module notes) per point, (N,) each,
    for one point light (``light_position``) or directional light
    (``light_direction``, towards the light). Normals are normalised here."""
    n = _unit(np.asarray(normals, dtype=np.float64))
    p = np.asarray(positions, dtype=np.float64)
    v = _unit(np.asarray(eye, dtype=np.float64)[None, :] - p)
    if light_position is not None:
        to_light = np.asarray(light_position, dtype=np.float64)[None, :] - p
        d2 = np.maximum(np.einsum("ij,ij->i", to_light, to_light), _MIN_LENGTH)
        l_dir = to_light / np.sqrt(d2)[:, None]
        d0 = float(attenuation_distance)
        falloff = d0 * d0 / d2 if d0 > 0.0 else np.ones(len(p))
    elif light_direction is not None:
        l_dir = np.broadcast_to(_unit(np.asarray(light_direction, dtype=np.float64)), p.shape)
        falloff = np.ones(len(p))
    else:
        raise InputError("light: needs a position or a direction")
    nl = np.einsum("ij,ij->i", n, l_dir)
    lit = nl > GRAZING_COSINE
    nv_raw = np.einsum("ij,ij->i", n, v)
    if model.specular == "phong":
        rv = 2.0 * nl * nv_raw - np.einsum("ij,ij->i", l_dir, v)
        with np.errstate(under="ignore", divide="ignore"):
            fs = np.where(rv > 0.0, np.power(np.maximum(rv, 1e-30), model.shininess), 0.0)
        if model.shininess == 0.0:
            fs = np.ones_like(fs)
        fd = nl
    else:
        nv = np.clip(nv_raw, MIN_NV, 1.0)
        nlc = np.clip(nl, 0.0, 1.0)
        h = _unit(l_dir + v)
        nh = np.clip(np.einsum("ij,ij->i", n, h), 0.0, 1.0)
        vh = np.clip(np.einsum("ij,ij->i", v, h), 0.0, 1.0)
        a2 = model.roughness * model.roughness
        d = ggx_distribution(nh, model.roughness)
        vis = 0.5 / (
            nlc * np.sqrt(nv * nv * (1.0 - a2) + a2) + nv * np.sqrt(nlc * nlc * (1.0 - a2) + a2)
        )
        f = model.f0 + (1.0 - model.f0) * (1.0 - vh) ** 5
        fs = math.pi * d * vis * f * nlc
        if model.diffuse == "burley":
            f90 = 0.5 + 2.0 * math.sqrt(model.roughness) * vh * vh
            fd = (
                nlc * (1.0 + (f90 - 1.0) * (1.0 - nlc) ** 5) * (1.0 + (f90 - 1.0) * (1.0 - nv) ** 5)
            )
        else:
            fd = nlc
    fd = np.where(lit, fd * falloff, 0.0)
    fs = np.where(lit, fs * falloff, 0.0)
    return fd, fs


def shade(
    model: ShadingModel,
    normals: NDArray[np.floating],
    positions: NDArray[np.floating],
    eye: NDArray[np.floating],
    lights: list[
        tuple[NDArray[np.floating] | None, NDArray[np.floating] | None, NDArray[np.floating], float]
    ],
    ambient_rgb: NDArray[np.floating],
    skin_rgb: NDArray[np.floating],
    specular_intensity: float,
    visibility: list[NDArray[np.floating]] | None = None,
) -> NDArray[np.float64]:
    """Linear RGB (N, 3) of the model under ``lights``, each a tuple
    (position or None, direction or None, RGB intensity, attenuation distance),
    with per-light ``visibility`` (N,) when given (1 elsewhere)."""
    skin = np.asarray(skin_rgb, dtype=np.float64)
    diffuse = np.zeros((len(positions), 3)) + np.asarray(ambient_rgb, dtype=np.float64)
    specular = np.zeros((len(positions), 3))
    for i, (pos, direction, rgb, d0) in enumerate(lights):
        fd, fs = light_factors(model, normals, positions, eye, pos, direction, d0)
        if visibility is not None:
            fd = fd * visibility[i]
            fs = fs * visibility[i]
        c = np.asarray(rgb, dtype=np.float64)
        diffuse += fd[:, None] * c
        specular += fs[:, None] * c
    return skin * diffuse + float(specular_intensity) * specular
