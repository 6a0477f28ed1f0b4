"""Camera calibration from 3D-2D correspondences, checked against the sample camera."""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from facerelight.acquisition.calibrate import calibrate_from_correspondences
from facerelight.camera import Camera
from facerelight.data import sample_face_dir
from facerelight.errors import InputError

DATA = sample_face_dir().parent
N_POINTS = 20
NOISE_PX = 0.3


@pytest.fixture(scope="module")
def camera() -> Camera:
    return Camera.load(DATA / "james_flash" / "camera.json")


@pytest.fixture(scope="module")
def vertices() -> NDArray[np.float64]:
    mesh = cast(trimesh.Trimesh, trimesh.load(DATA / "james" / "james.obj", process=False))
    v = np.asarray(mesh.vertices, dtype=np.float64)
    idx = np.random.default_rng(0).choice(len(v), N_POINTS, replace=False)
    return v[idx]


def rotation_error_deg(a: object, b: NDArray[np.float64]) -> float:
    r = np.asarray(a, dtype=np.float64)
    return math.degrees(math.acos(float(np.clip((np.trace(r.T @ b) - 1.0) / 2.0, -1.0, 1.0))))


def check_format(result: dict[str, object], camera: Camera) -> Camera:
    assert set(result) == {
        "image_size",
        "K",
        "R",
        "t",
        "units",
        "convention",
        "reprojection_rms_px",
    }
    assert result["image_size"] == [camera.width, camera.height]
    assert result["units"] == "mm" and "OpenCV" in str(result["convention"])
    return Camera.from_dict(result)


def reprojection_rms(
    cam: Camera, points_3d: NDArray[np.float64], points_2d: NDArray[np.float64]
) -> float:
    return float(np.sqrt(np.mean(np.sum((cam.project(points_3d) - points_2d) ** 2, axis=1))))


@pytest.mark.parametrize("known_k", [False, True])
def test_exact_correspondences_recover_the_camera(
    camera: Camera, vertices: NDArray[np.float64], known_k: bool
) -> None:
    pixels = camera.project(vertices)
    result = calibrate_from_correspondences(
        vertices, pixels, camera.size, camera.K if known_k else None
    )
    cam = check_format(result, camera)
    assert float(result["reprojection_rms_px"]) < 1e-3
    assert reprojection_rms(cam, vertices, pixels) < 1e-3
    assert rotation_error_deg(cam.R, camera.R) < 1e-3
    assert np.allclose(cam.t, camera.t, atol=0.05)
    assert np.allclose(cam.K, camera.K, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_noisy_correspondences_known_k(
    camera: Camera, vertices: NDArray[np.float64], seed: int
) -> None:
    pixels = camera.project(vertices)
    noisy = pixels + np.random.default_rng(seed).normal(0.0, NOISE_PX, pixels.shape)
    result = calibrate_from_correspondences(vertices, noisy, camera.size, camera.K)
    cam = check_format(result, camera)
    rms = float(result["reprojection_rms_px"])
    assert rms == pytest.approx(reprojection_rms(cam, vertices, noisy), rel=1e-6)
    assert rms < 2.0 * NOISE_PX * math.sqrt(2.0)  # 2-D noise of 0.3 px per axis: ~0.42 px
    assert reprojection_rms(cam, vertices, pixels) < NOISE_PX  # closer to the truth than the noise
    assert rotation_error_deg(cam.R, camera.R) < 0.3
    assert np.linalg.norm(cam.t - camera.t) < 10.0  # mm, at 2.5 m


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_noisy_correspondences_unknown_k(
    camera: Camera, vertices: NDArray[np.float64], seed: int
) -> None:
    pixels = camera.project(vertices)
    noisy = pixels + np.random.default_rng(seed).normal(0.0, NOISE_PX, pixels.shape)
    result = calibrate_from_correspondences(vertices, noisy, camera.size)
    cam = check_format(result, camera)
    assert float(result["reprojection_rms_px"]) < 2.0 * NOISE_PX * math.sqrt(2.0)
    assert reprojection_rms(cam, vertices, pixels) < NOISE_PX
    assert rotation_error_deg(cam.R, camera.R) < 0.5
    # A face 2.5 m away through a 8-degree lens is nearly an affine view: focal length and
    # distance trade off, so each is known to some per cent, their ratio much better.
    assert cam.K[0, 0] == pytest.approx(camera.K[0, 0], rel=0.1)
    assert cam.t[2] == pytest.approx(camera.t[2], rel=0.1)
    assert cam.K[0, 0] / cam.t[2] == pytest.approx(camera.K[0, 0] / camera.t[2], rel=0.005)
    assert np.allclose(cam.t[:2], camera.t[:2], atol=1.0)
    assert cam.K[0, 2] == (camera.width - 1) / 2 and cam.K[1, 2] == (camera.height - 1) / 2


def test_wide_angle_and_planar_targets() -> None:
    cam = Camera.look_at((300.0, 200.0, 600.0), (0.0, 0.0, 0.0), fov_y_deg=55.0, size=(640, 480))
    rng = np.random.default_rng(4)
    cloud = rng.uniform(-150.0, 150.0, (12, 3))
    result = calibrate_from_correspondences(
        cloud, cam.project(cloud) + rng.normal(0.0, NOISE_PX, (12, 2)), cam.size
    )
    assert result["K"][0][0] == pytest.approx(cam.K[0, 0], rel=0.03)
    gx, gy = np.meshgrid(np.linspace(-150.0, 150.0, 5), np.linspace(-100.0, 100.0, 4))
    grid = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    result = calibrate_from_correspondences(grid, cam.project(grid), cam.size)
    assert result["K"][0][0] == pytest.approx(cam.K[0, 0], rel=1e-4)
    assert rotation_error_deg(result["R"], cam.R) < 1e-3


def test_errors_name_the_argument(camera: Camera, vertices: NDArray[np.float64]) -> None:
    pixels = camera.project(vertices)
    with pytest.raises(InputError, match="points_3d: expected at least 6 correspondences, got 5"):
        calibrate_from_correspondences(vertices[:5], pixels[:5], camera.size)
    with pytest.raises(InputError, match="points_2d: expected as many points"):
        calibrate_from_correspondences(vertices, pixels[:-1], camera.size)
    with pytest.raises(InputError, match=r"points_3d: expected an \(N, 3\) array"):
        calibrate_from_correspondences(vertices[:, :2], pixels, camera.size)
    with pytest.raises(InputError, match="points_2d: holds NaN"):
        calibrate_from_correspondences(vertices, np.full_like(pixels, np.nan), camera.size)
    with pytest.raises(InputError, match="image_size"):
        calibrate_from_correspondences(vertices, pixels, (0, 512))
    with pytest.raises(InputError, match="K: expected positive focal lengths"):
        calibrate_from_correspondences(vertices, pixels, camera.size, np.diag([-1.0, 1.0, 1.0]))
    line = np.outer(np.arange(8.0), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="points_3d: the points are all on one line"):
        calibrate_from_correspondences(line, np.zeros((8, 2)), camera.size)
