"""Image comparison (Fig. 16): PSNR, SSIM and CIEDE2000 over masks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from facerelight.colour import linear_to_srgb, srgb_to_linear
from facerelight.errors import InputError
from facerelight.evaluate import compare, evaluate_images, ssim_map


def textured(h: int = 48, w: int = 64, seed: int = 0) -> NDArray[np.float32]:
    """Linear RGB image with sRGB-encoded values in [0.25, 0.75] (no clipping under small noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    base = 0.5 + 0.2 * np.sin(xx[..., None] / 5.0 + np.array([0.0, 1.0, 2.0])) * np.cos(
        yy[..., None] / 7.0
    )
    enc = base + rng.uniform(-0.05, 0.05, (h, w, 3))
    return srgb_to_linear(enc)


def test_identical_images() -> None:
    img = textured()
    out = compare(img, img)
    assert out["psnr"] == math.inf
    assert out["ssim"] == pytest.approx(1.0, abs=1e-9)
    assert out["delta_e"] == pytest.approx(0.0, abs=1e-9)
    assert out["pixels"] == img.shape[0] * img.shape[1]


def test_psnr_of_known_noise_is_on_srgb_values() -> None:
    ref = textured()
    enc = linear_to_srgb(ref).astype(np.float64)
    # A +-0.01 checkerboard in encoded values: MSE 1e-4, PSNR 40 dB exactly.
    yy, xx = np.mgrid[0 : ref.shape[0], 0 : ref.shape[1]]
    sign = np.where((xx + yy) % 2 == 0, 1.0, -1.0)[..., None]
    pred = srgb_to_linear(enc + 0.01 * sign)
    assert compare(pred, ref)["psnr"] == pytest.approx(40.0, abs=0.01)
    # Gaussian noise of sigma 0.02: PSNR near 20 log10(1 / 0.02) = 33.98 dB.
    noise = np.random.default_rng(3).normal(0.0, 0.02, enc.shape)
    pred = srgb_to_linear(enc + noise)
    expected = 10.0 * math.log10(1.0 / float(np.mean(noise**2)))
    assert compare(pred, ref)["psnr"] == pytest.approx(expected, abs=0.02)
    assert expected == pytest.approx(33.98, abs=0.3)


def test_psnr_over_a_mask_ignores_pixels_outside() -> None:
    ref = textured()
    pred = ref.copy()
    mask = np.zeros(ref.shape[:2], dtype=bool)
    mask[10:30, 10:40] = True
    pred[~mask] = 0.0  # wrong everywhere outside the mask
    out = compare(pred, ref, mask)
    assert out["psnr"] == math.inf and out["delta_e"] == pytest.approx(0.0, abs=1e-9)
    assert out["pixels"] == 600
    assert compare(pred, ref)["psnr"] < 20.0


def test_ssim_of_constant_images_is_the_luminance_term() -> None:
    a, b = 0.4, 0.5
    x = np.full((32, 32), a)
    y = np.full((32, 32), b)
    c1 = (0.01) ** 2
    expected = (2 * a * b + c1) / (a * a + b * b + c1)
    assert np.allclose(ssim_map(x, y), expected)


def test_ssim_matches_a_direct_window_sum() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, (40, 40))
    y = np.clip(x + rng.normal(0, 0.1, x.shape), 0, 1)
    s = ssim_map(x, y)
    # The centre pixel, by an explicit 11x11 Gaussian window.
    g = np.exp(-((np.arange(11) - 5.0) ** 2) / (2 * 1.5**2))
    win = np.outer(g, g) / np.outer(g, g).sum()
    px, py = x[15:26, 15:26], y[15:26, 15:26]
    mx, my = (win * px).sum(), (win * py).sum()
    vx = (win * px * px).sum() - mx * mx
    vy = (win * py * py).sum() - my * my
    cxy = (win * px * py).sum() - mx * my
    c1, c2 = 0.01**2, 0.03**2
    direct = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    assert s[20, 20] == pytest.approx(direct, rel=1e-6)
    assert 0.0 < s.mean() < 0.95


def test_noise_lowers_ssim_and_raises_delta_e() -> None:
    ref = textured()
    enc = linear_to_srgb(ref).astype(np.float64)
    rng = np.random.default_rng(5)
    small = compare(srgb_to_linear(enc + rng.normal(0, 0.01, enc.shape)), ref)
    large = compare(srgb_to_linear(enc + rng.normal(0, 0.05, enc.shape)), ref)
    assert 1.0 > small["ssim"] > large["ssim"]
    assert 0.0 < small["delta_e"] < large["delta_e"]
    assert small["psnr"] > large["psnr"]


def test_delta_e_white_against_black_is_100() -> None:
    white = np.ones((8, 8, 3), dtype=np.float32)
    black = np.zeros((8, 8, 3), dtype=np.float32)
    assert compare(white, black)["delta_e"] == pytest.approx(100.0, abs=1e-3)
    # Values above 1 (a bright render) are what a viewer sees: clipped white.
    assert compare(white * 3.0, white)["delta_e"] == pytest.approx(0.0, abs=1e-9)


def test_evaluate_images_skin_and_face() -> None:
    ref = textured()
    pred = ref.copy()
    face = np.zeros(ref.shape[:2], dtype=bool)
    face[5:40, 5:55] = True
    skin = np.zeros_like(face)
    skin[10:20, 10:30] = True
    pred[25:35, 30:50] *= 1.2  # differs on the face, off the skin
    out = evaluate_images(pred, ref, skin, face)
    assert set(out) == {"skin", "face"}
    assert out["skin"]["psnr"] == math.inf
    assert out["face"]["psnr"] < 60.0 and out["face"]["delta_e"] > 0.0
    assert out["skin"]["pixels"] == 200 and out["face"]["pixels"] == 35 * 50


def test_errors_name_the_argument() -> None:
    img = textured()
    with pytest.raises(InputError, match="pred: expected the shape of ref"):
        compare(img[:-1], img)
    with pytest.raises(InputError, match=r"ref: expected .*\(H, W, 3\)"):
        compare(img, img[:, :, 0])
    with pytest.raises(InputError, match="mask: expected a mask of shape"):
        compare(img, img, np.ones((3, 3), dtype=bool))
    with pytest.raises(InputError, match="mask: the mask is empty"):
        compare(img, img, np.zeros(img.shape[:2], dtype=bool))
    with pytest.raises(InputError, match="pred: holds NaN"):
        compare(np.full_like(img, np.nan), img)
    empty = np.zeros(img.shape[:2], dtype=bool)
    full = ~empty
    with pytest.raises(InputError, match="skin_mask: the mask is empty"):
        evaluate_images(img, img, empty, full)
    with pytest.raises(InputError, match="face_mask: expected a mask of shape"):
        evaluate_images(img, img, full, full[:-2])
