"""What the live views share: the half-float table to 8-bit sRGB, and the
two angles of a light."""

from __future__ import annotations

import numpy as np
import pytest

import facerelight as fr
from facerelight.colour import linear_to_srgb
from facerelight.live import bgr8, light_angles, light_direction, srgb8


@pytest.mark.parametrize("ev", [0.0, 1.5, -2.0])
def test_the_table_is_the_srgb_transfer(ev: float) -> None:
    rng = np.random.default_rng(1)
    image = (rng.random((40, 30, 4)) * 1.5).astype(np.float16)
    want = np.round(
        linear_to_srgb(image[:, :, :3].astype(np.float32) * np.float32(2.0**ev)) * 255
    ).astype(np.int16)
    got = srgb8(image, ev)
    assert got.shape == (40, 30, 3) and got.dtype == np.uint8 and got.flags.c_contiguous
    assert np.abs(got.astype(np.int16) - want).max() <= 1
    assert np.array_equal(bgr8(image, ev), got[:, :, ::-1])
    # float32 and 3 channels give the same codes.
    assert np.array_equal(srgb8(image[:, :, :3].astype(np.float32), ev), got)


def test_odd_values_and_bad_input() -> None:
    image = np.array([[[np.nan, -1.0, np.inf]]], np.float32)
    assert srgb8(image).tolist() == [[[0, 0, 255]]]
    assert srgb8(np.full((1, 1, 4), 255, np.uint8)).tolist() == [[[255, 255, 255]]]
    with pytest.raises(fr.InputError, match="shape"):
        srgb8(np.zeros((4, 4)))
    with pytest.raises(fr.InputError, match="exposure"):
        srgb8(np.zeros((4, 4, 3)), float("nan"))


def test_light_angles_round_trip() -> None:
    assert light_direction(0, 0) == pytest.approx((0.0, 0.0, 1.0))
    assert light_direction(90, 0) == pytest.approx((1.0, 0.0, 0.0))
    assert light_direction(0, 90) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    for az, el in [(-135.0, 10.0), (30.0, -45.0), (170.0, 80.0)]:
        assert light_angles(light_direction(az, el)) == pytest.approx((az, el))
    with pytest.raises(fr.InputError, match="finite"):
        light_direction(float("inf"), 0)
