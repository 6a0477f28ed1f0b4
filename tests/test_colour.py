"""The constants of facerelight.colour: what each claims holds for the numbers."""

from __future__ import annotations

import cv2
import numpy as np

from facerelight.colour import (
    D65_XY,
    LUV_EPSILON,
    LUV_KAPPA,
    RGB_TO_XYZ,
    SATURATION_LEVEL,
    WHITE_UV,
    WHITE_XYZ,
    linear_to_luv,
)
from facerelight.io.images import read_linear


def test_saturation_level_marks_the_three_top_codes_of_an_8bit_file(tmp_path) -> None:
    """Read as any capture is read: the codes 253, 254 and 255 are clipped, 252 is not."""
    codes = np.arange(256, dtype=np.uint8)
    path = tmp_path / "ramp.png"
    assert cv2.imwrite(str(path), np.repeat(codes[None, :, None], 3, axis=2))
    linear = read_linear(path)[0, :, 0]
    clipped = np.flatnonzero(linear >= SATURATION_LEVEL)
    assert clipped.tolist() == [253, 254, 255]


def test_the_white_is_rgb_one_with_y_one() -> None:
    assert WHITE_XYZ[1] == 1.0
    assert np.allclose(WHITE_XYZ, np.ones(3) @ RGB_TO_XYZ.T, rtol=0, atol=0)
    np.testing.assert_allclose(linear_to_luv(np.ones(3)), [100.0, 0.0, 0.0], atol=1e-12)


def test_the_matrix_white_is_d65_to_the_standards_digits() -> None:
    """WHITE_UV (from the IEC matrix) and D65_XY (for colour-science) are one white point."""
    x, y = D65_XY
    d65_uv = np.array([4.0 * x, 9.0 * y]) / (-2.0 * x + 12.0 * y + 3.0)
    np.testing.assert_allclose(WHITE_UV, d65_uv, rtol=0, atol=5e-5)
    xyz = np.array([x / y, 1.0, (1.0 - x - y) / y])
    np.testing.assert_allclose(WHITE_XYZ, xyz, rtol=1e-4)


def test_luv_constants_join_the_two_branches_of_lightness() -> None:
    """At Y / Yn = LUV_EPSILON the cube-root and the linear branch of L* meet."""
    cube = 116.0 * np.cbrt(LUV_EPSILON) - 16.0
    assert abs(cube - LUV_KAPPA * LUV_EPSILON) < 1e-12
    assert abs(LUV_EPSILON - (6.0 / 29.0) ** 3) < 1e-15
