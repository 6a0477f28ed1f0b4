"""Comparing a relit image with a reference photograph (the paper's Fig. 16, made numeric).

Three measures, each over a mask:

* **PSNR** on sRGB-encoded values in [0, 1] — what a viewer sees, and what an 8-bit file
  stores. Linear inputs are clipped to [0, 1] and encoded first; the mean squared error is
  taken over the masked pixels and the three channels. Identical images give ``inf``.
* **SSIM** (Wang et al. 2004) on the same sRGB-encoded values, computed per channel with an
  11x11 Gaussian window of sigma 1.5 and the usual constants ``K1 = 0.01``, ``K2 = 0.03``,
  ``L = 1``, then averaged over the channels. With a mask, the SSIM map is averaged over the
  masked pixels (the windows themselves still see the neighbouring pixels).
* **CIEDE2000** colour difference, the mean over the masked pixels of
  ``colour.delta_E(..., method="CIE 2000")`` between the CIE Lab values of the two images,
  taken from linear sRGB (D65) clipped to [0, 1].
"""

from __future__ import annotations

import math
import warnings
from typing import Any

# colour-science warns at import that its plotting needs Matplotlib when that
# optional package is absent; nothing here plots, so that one warning is dropped.
with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message='"Matplotlib" related API features')
    import colour

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from .colour import D65_XY, linear_to_srgb  # noqa: E402
from .errors import InputError  # noqa: E402
from .lights import Light  # noqa: E402

__all__ = ["compare", "evaluate_images", "lambertian_baseline", "ssim_map"]

SSIM_SIGMA = 1.5
SSIM_WINDOW = 11
SSIM_K1 = 0.01
SSIM_K2 = 0.03
DYNAMIC_RANGE = 1.0  # sRGB-encoded values span [0, 1]
# The Lambertian quotient's flash shading is floored at this (grazing pixels).
_LAMBERT_FLOOR = 1e-3


def _image(value: ArrayLike, what: str) -> NDArray[np.float32]:
    a = np.asarray(value)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise InputError(f"{what}: expected a linear RGB image of shape (H, W, 3), got {a.shape}")
    if a.dtype.kind not in "fiu":
        raise InputError(f"{what}: expected a numeric image, got dtype {a.dtype}")
    out = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise InputError(f"{what}: holds NaN or infinite values")
    return out


def _images(pred: ArrayLike, ref: ArrayLike) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``pred`` and ``ref`` as images of one shape."""
    p = _image(pred, "pred")
    r = _image(ref, "ref")
    if p.shape != r.shape:
        raise InputError(f"pred: expected the shape of ref {r.shape}, got {p.shape}")
    return p, r


def _mask(value: ArrayLike | None, shape: tuple[int, int], what: str) -> NDArray[np.bool_]:
    if value is None:
        return np.ones(shape, dtype=bool)
    m = np.asarray(value)
    if m.ndim == 3 and m.shape[2] == 1:
        m = m[:, :, 0]
    if m.shape != shape:
        raise InputError(f"{what}: expected a mask of shape {shape} (the images'), got {m.shape}")
    m = m.astype(bool)
    if not m.any():
        raise InputError(f"{what}: the mask is empty; expected at least one pixel in it")
    return m


def ssim_map(a: NDArray[np.floating], b: NDArray[np.floating]) -> NDArray[np.float64]:
    """Per-pixel SSIM of two single-channel images of values in [0, 1]."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    c1 = (SSIM_K1 * DYNAMIC_RANGE) ** 2
    c2 = (SSIM_K2 * DYNAMIC_RANGE) ** 2

    def blur(img: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(
            cv2.GaussianBlur(
                img, (SSIM_WINDOW, SSIM_WINDOW), SSIM_SIGMA, borderType=cv2.BORDER_REFLECT
            ),
            dtype=np.float64,
        )

    mu_x, mu_y = blur(x), blur(y)
    var_x = blur(x * x) - mu_x * mu_x
    var_y = blur(y * y) - mu_y * mu_y
    cov = blur(x * y) - mu_x * mu_y
    num = (2.0 * mu_x * mu_y + c1) * (2.0 * cov + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    return num / den


def _lab(linear: NDArray[np.float32]) -> NDArray[np.float64]:
    rgb = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    xyz = colour.RGB_to_XYZ(rgb, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_decoding=False)
    return np.asarray(colour.XYZ_to_Lab(xyz, D65_XY), dtype=np.float64)


def compare(pred: ArrayLike, ref: ArrayLike, mask: ArrayLike | None = None) -> dict[str, Any]:
    """PSNR (dB), SSIM and mean CIEDE2000 of ``pred`` against ``ref`` over ``mask``.

    ``pred`` and ``ref`` are linear RGB ``(H, W, 3)``; ``mask`` is ``(H, W)`` (any
    truthy values), or None for the whole image. Returns ``{"psnr", "ssim", "delta_e",
    "pixels"}``; see the module notes for how each is taken.
    """
    p, r = _images(pred, ref)
    m = _mask(mask, (p.shape[0], p.shape[1]), "mask")
    pe = linear_to_srgb(p).astype(np.float64)
    re = linear_to_srgb(r).astype(np.float64)
    mse = float(np.mean((pe[m] - re[m]) ** 2))
    psnr = math.inf if mse == 0.0 else 10.0 * math.log10(DYNAMIC_RANGE**2 / mse)
    ssim = float(np.mean([ssim_map(pe[:, :, c], re[:, :, c])[m].mean() for c in range(3)]))
    delta_e = colour.delta_E(_lab(p[m]), _lab(r[m]), method="CIE 2000")
    return {
        "psnr": psnr,
        "ssim": ssim,
        "delta_e": float(np.mean(delta_e)),
        "pixels": int(m.sum()),
    }


def evaluate_images(
    pred: ArrayLike, ref: ArrayLike, skin_mask: ArrayLike, face_mask: ArrayLike
) -> dict[str, dict[str, Any]]:
    """:func:`compare` over the skin and over the whole face: ``{"skin": ..., "face": ...}``."""
    p, r = _images(pred, ref)
    shape = (p.shape[0], p.shape[1])
    skin = _mask(skin_mask, shape, "skin_mask")
    face = _mask(face_mask, shape, "face_mask")
    return {"skin": compare(p, r, skin), "face": compare(p, r, face)}


def _lambert(
    normal: NDArray[np.float64], position: NDArray[np.float64], light: Light, d0: float
) -> NDArray[np.float64]:
    """Lambert shading intensity * max(n.l, 0), times (d0 / d)^2 for a point light."""
    if light.position is not None:
        to_light = np.asarray(light.position, dtype=np.float64) - position
        d2 = np.maximum(np.sum(to_light * to_light, axis=-1, keepdims=True), 1e-12)
        l_dir = to_light / np.sqrt(d2)
        scale = d0 * d0 / d2
    else:
        d = np.asarray(light.direction, dtype=np.float64)
        l_dir = np.broadcast_to(d / np.linalg.norm(d), position.shape)
        scale = np.ones(position.shape[:-1] + (1,))
    cos = np.maximum(np.sum(normal * l_dir, axis=-1, keepdims=True), 0.0)
    return np.asarray(light.intensity * cos * scale, dtype=np.float64)


def lambertian_baseline(
    photo: ArrayLike,
    normal: ArrayLike,
    position: ArrayLike,
    coverage: ArrayLike,
    flash: Light,
    lights: list[Light],
    attenuation_distance: float | None = None,
) -> NDArray[np.float32]:
    """The quotient-image baseline a relighting method has to beat: the flash
    photo times the ratio of Lambert shadings, under `lights` over under
    `flash`, per pixel of `coverage` (0 elsewhere).

    ``normal`` and ``position`` (H, W, 3) are the true world normals and points
    (a :class:`~facerelight.rendering.renderer.GBuffer`'s). Point lights, the flash
    included, fall off as (d0 / d)^2, d0 = `attenuation_distance` or, by
    default, the flash's mean distance to the covered points: in the flash
    units of :func:`facerelight.rendering.relight.relight`. Directional lights do not
    fall off. No shadows, highlights or ambient: a matte surface under the
    true lights. Where the flash grazes the surface its shading is floored at
    1e-3 of its largest over `coverage`.
    """
    p = _image(photo, "photo").astype(np.float64)
    n = np.asarray(normal, dtype=np.float64)
    x = np.asarray(position, dtype=np.float64)
    if n.shape != p.shape or x.shape != p.shape:
        raise InputError(
            f"normal, position: expected the photo's shape {p.shape}, got {n.shape}, {x.shape}"
        )
    cov = _mask(coverage, (p.shape[0], p.shape[1]), "coverage")
    if flash.position is None:
        raise InputError("flash: expected a point light (with a position)")
    if attenuation_distance is None:
        to_flash = np.asarray(flash.position, dtype=np.float64) - x[cov]
        d0 = float(np.linalg.norm(to_flash, axis=-1).mean())
    else:
        d0 = float(attenuation_distance)
    if not (math.isfinite(d0) and d0 > 0.0):
        raise InputError(f"attenuation_distance: expected a finite value > 0, got {d0}")
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(length > 0, n / np.where(length > 0, length, 1.0), 0.0)
    under_flash = _lambert(n, x, flash, d0)
    floor = _LAMBERT_FLOOR * under_flash[cov].max(axis=0)
    relit = np.zeros_like(p)
    for light in lights:
        relit += _lambert(n, x, light, d0)
    out = p * relit / np.maximum(under_flash, floor)
    return np.where(cov[..., None], out, 0.0).astype(np.float32)
