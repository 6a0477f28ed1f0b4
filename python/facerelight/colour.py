"""Colour conversions used across the package.

Everything inside facerelight is linear RGB with sRGB primaries; 8-bit files
are sRGB-encoded. CIE Luv is taken with the D65 white of sRGB and Y = 1 for
linear white.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["srgb_to_linear", "linear_to_srgb", "linear_to_luv"]


def srgb_to_linear(encoded: NDArray[np.floating]) -> NDArray[np.float32]:
    """Decode sRGB values in [0, 1] to linear RGB (IEC 61966-2-1)."""
    c = np.asarray(encoded, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear: NDArray[np.floating]) -> NDArray[np.float32]:
    """Encode linear RGB to sRGB in [0, 1]; values are clamped to [0, 1] first."""
    c = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1.0 / 2.4) - 0.055).astype(np.float32)


# Linear sRGB (D65) to CIE XYZ, the matrix of IEC 61966-2-1.
_RGB_TO_XYZ = np.array(
    [
        [0.4124, 0.3576, 0.1805],
        [0.2126, 0.7152, 0.0722],
        [0.0193, 0.1192, 0.9505],
    ],
    dtype=np.float64,
)
_WHITE_XYZ = _RGB_TO_XYZ.sum(axis=1)
_WHITE_UV = np.array(
    [
        4.0 * _WHITE_XYZ[0] / (_WHITE_XYZ[0] + 15.0 * _WHITE_XYZ[1] + 3.0 * _WHITE_XYZ[2]),
        9.0 * _WHITE_XYZ[1] / (_WHITE_XYZ[0] + 15.0 * _WHITE_XYZ[1] + 3.0 * _WHITE_XYZ[2]),
    ]
)


def linear_to_luv(linear: NDArray[np.floating]) -> NDArray[np.float64]:
    """Linear RGB (..., 3) to CIE L*u*v* (..., 3), white = RGB (1, 1, 1).

    A vectorised evaluation of the CIE 1976 formulas; it agrees with
    ``colour.XYZ_to_Luv(colour.sRGB_to_XYZ(rgb, apply_cctf_decoding=False))``
    (checked in the tests) and is several times faster, which matters inside
    the parameter fit that calls it thousands of times.
    """
    rgb = np.asarray(linear, dtype=np.float64)
    xyz = rgb @ _RGB_TO_XYZ.T
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    yr = y / _WHITE_XYZ[1]
    eps = 216.0 / 24389.0
    kappa = 24389.0 / 27.0
    lum = np.where(yr > eps, 116.0 * np.cbrt(yr) - 16.0, kappa * yr)
    denom = x + 15.0 * y + 3.0 * z
    safe = np.where(denom > 0.0, denom, 1.0)
    up = np.where(denom > 0.0, 4.0 * x / safe, _WHITE_UV[0])
    vp = np.where(denom > 0.0, 9.0 * y / safe, _WHITE_UV[1])
    u = 13.0 * lum * (up - _WHITE_UV[0])
    v = 13.0 * lum * (vp - _WHITE_UV[1])
    return np.stack([lum, u, v], axis=-1)
