"""Colour conversions used across the package.

Everything inside facerelight is linear RGB with sRGB primaries; 8-bit files
are sRGB-encoded. CIE Luv is taken with the D65 white of sRGB and Y = 1 for
linear white.

The constants other modules need are defined here once: the sRGB transfer
(:func:`srgb_to_linear`, :func:`linear_to_srgb`), the RGB to XYZ matrix, its
luminance row and its white (:data:`RGB_TO_XYZ`, :data:`LUMINANCE_WEIGHTS`,
:data:`WHITE_XYZ`, :data:`WHITE_UV`), the CIE 1976 Luv constants
(:data:`LUV_EPSILON`, :data:`LUV_KAPPA`), the D65 chromaticity for
colour-science (:data:`D65_XY`) and the level at which an 8-bit capture is
clipped (:data:`SATURATION_LEVEL`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "D65_XY",
    "LUMINANCE_WEIGHTS",
    "LUV_EPSILON",
    "LUV_KAPPA",
    "RGB_TO_XYZ",
    "SATURATION_LEVEL",
    "WHITE_UV",
    "WHITE_XYZ",
    "linear_to_luv",
    "linear_to_srgb",
    "srgb_to_linear",
]


def srgb_to_linear(encoded: NDArray[np.floating]) -> NDArray[np.float32]:
    """Decode sRGB values in [0, 1] to linear RGB (IEC 61966-2-1)."""
    c = np.asarray(encoded, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear: NDArray[np.floating]) -> NDArray[np.float32]:
    """Encode linear RGB to sRGB in [0, 1]; values are clamped to [0, 1] first."""
    c = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1.0 / 2.4) - 0.055).astype(np.float32)


RGB_TO_XYZ = np.array(
    [
        [0.4124, 0.3576, 0.1805],
        [0.2126, 0.7152, 0.0722],
        [0.0193, 0.1192, 0.9505],
    ],
    dtype=np.float64,
)
"""Linear sRGB (D65) to CIE XYZ, the matrix of IEC 61966-2-1: ``xyz = rgb @ RGB_TO_XYZ.T``."""

LUMINANCE_WEIGHTS = RGB_TO_XYZ[1].copy()
"""The Rec. 709 / sRGB luminance weights of linear RGB: Y = rgb @ LUMINANCE_WEIGHTS."""

WHITE_XYZ = RGB_TO_XYZ.sum(axis=1)
"""The white of :func:`linear_to_luv`: the XYZ of linear RGB (1, 1, 1), with Y = 1."""

WHITE_UV = np.array(
    [
        4.0 * WHITE_XYZ[0] / (WHITE_XYZ[0] + 15.0 * WHITE_XYZ[1] + 3.0 * WHITE_XYZ[2]),
        9.0 * WHITE_XYZ[1] / (WHITE_XYZ[0] + 15.0 * WHITE_XYZ[1] + 3.0 * WHITE_XYZ[2]),
    ]
)
"""The CIE 1976 chromaticity (u', v') of :data:`WHITE_XYZ`."""

LUV_EPSILON = 216.0 / 24389.0
"""CIE 1976: below this relative luminance Y / Yn, L* is linear in Y (the exact (6/29)^3)."""

LUV_KAPPA = 24389.0 / 27.0
"""CIE 1976: the slope of L* against Y / Yn in its linear part (the exact (29/3)^3)."""

D65_XY = np.array([0.3127, 0.3290])
"""CIE D65 white, CIE 1931 2-degree observer, as xy: the white point of sRGB.

colour-science takes its white as xy; the four-digit values of the sRGB
standard give an XYZ a few parts in 10^5 off :data:`WHITE_XYZ`.
"""

SATURATION_LEVEL = 0.98
"""A linear channel value at or above this is taken as clipped by the sensor.

It is a property of 8-bit sRGB files, not of a camera: the codes 252 and 253
decode to 0.9734 and 0.9823, so the level marks exactly the three top codes
253, 254 and 255 of any 8-bit capture. Sensors compress just below clipping,
so those codes are not trusted either. (Checked in tests/test_colour.py.)
"""


def linear_to_luv(linear: NDArray[np.floating]) -> NDArray[np.float64]:
    """Linear RGB (..., 3) to CIE L*u*v* (..., 3), white = RGB (1, 1, 1).

    A vectorised evaluation of the CIE 1976 formulas; it agrees with
    ``colour.XYZ_to_Luv(colour.sRGB_to_XYZ(rgb, apply_cctf_decoding=False))``
    (checked in the tests) and is several times faster, which matters inside
    the parameter fit that calls it thousands of times.
    """
    rgb = np.asarray(linear, dtype=np.float64)
    xyz = rgb @ RGB_TO_XYZ.T
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    yr = y / WHITE_XYZ[1]
    lum = np.where(yr > LUV_EPSILON, 116.0 * np.cbrt(yr) - 16.0, LUV_KAPPA * yr)
    denom = x + 15.0 * y + 3.0 * z
    safe = np.where(denom > 0.0, denom, 1.0)
    up = np.where(denom > 0.0, 4.0 * x / safe, WHITE_UV[0])
    vp = np.where(denom > 0.0, 9.0 * y / safe, WHITE_UV[1])
    u = 13.0 * lum * (up - WHITE_UV[0])
    v = 13.0 * lum * (vp - WHITE_UV[1])
    return np.stack([lum, u, v], axis=-1)
