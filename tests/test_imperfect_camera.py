"""Acquisition from a calibrated, imperfect camera instead of the exact ``camera.json``.

The scan's 68 landmarks are projected with the true camera, given 1 px of
Gaussian noise (seed 0), and calibrated by ``facerelight calibrate`` as a
user would; the capture is acquired with that camera and relit under the
``side30`` validation light. ``benches/imperfect_camera.py`` runs the same
over ten seeds, with the focal length calibrated and known, every stage
against the exact camera (``benches/results/imperfect_camera.json``); the
bounds below are set near its seed-0 row. Seed 0 is among the mildest of the
ten: their median loss on side30 is 5.45 dB, the largest 12.47 dB, the focal
length and the camera's distance being nearly interchangeable through this
long lens (about 8 degrees across). The exact camera's figures are measured in
the same test (the same renderer, the same code), not copied from a file.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

import facerelight.io.asset as fr_asset
from facerelight.acquisition.pipeline import acquire
from facerelight.camera import Camera
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.evaluate import evaluate_images
from facerelight.io.images import read_linear, read_mask
from facerelight.io.landmarks import Landmarks
from facerelight.lights import load_lights
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import Renderer

CAP, FACE = sample_capture_dir(), sample_face_dir()


def _flash_error_deg(face: fr_asset.RelightableFace, truth: dict) -> float:
    want = np.array(truth["flash"]["position"]) - np.array(truth["face_centre"])
    want /= np.linalg.norm(want)
    cos = float(np.clip(face.flash_direction @ want, -1.0, 1.0))
    return math.degrees(math.acos(cos))


def _side30_skin_psnr(face: fr_asset.RelightableFace, renderer: Renderer) -> float:
    lights, ambient = load_lights(CAP / "lights" / "side30.json")
    img = relight(face, lights, ambient=ambient, renderer=renderer)
    skin = read_mask(CAP / "skin_mask.png")
    score = evaluate_images(img[..., :3], read_linear(CAP / "side30.png"), skin, img[..., 3] > 0.5)
    return float(score["skin"]["psnr"])


def test_calibrated_camera_costs_what_the_study_measured(tmp_path: Path) -> None:
    exact = Camera.load(CAP / "camera.json")
    marks = Landmarks.load(FACE / "james.ljson")
    assert marks.points.shape == (68, 3)
    pixels = exact.project(marks.points)
    noisy = pixels + np.random.default_rng(0).normal(0.0, 1.0, pixels.shape)
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps({"points_3d": marks.points.tolist(), "points_2d": noisy.tolist()}))
    cam_path = tmp_path / "camera.json"
    res = subprocess.run(
        [sys.executable, "-m", "facerelight.cli", "calibrate", "--pairs", str(pairs)]
        + ["--size", "512x512", "-o", str(cam_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    fields = json.loads(cam_path.read_text())
    cam = Camera.load(cam_path)

    # The camera: 1 px of noise on 68 points leaves a 1.28 px reprojection RMS, but
    # the calibrated camera sits 69.7 mm farther from the face (focal +2.6 %) and is
    # turned by 0.29 degrees.
    assert 1.1 < fields["reprojection_rms_px"] < 1.45
    depth_error = float(-(cam.centre - exact.centre) @ exact.R[2])
    assert 55.0 < depth_error < 85.0
    assert 0.01 < cam.K[0, 0] / exact.K[0, 0] - 1.0 < 0.04
    turned = math.degrees(math.acos(min(1.0, (float(np.trace(cam.R @ exact.R.T)) - 1.0) / 2.0)))
    assert 0.2 < turned < 0.4

    renderer = Renderer(size=cam.size, target="rgba16f")  # relight()'s default target

    def acquire_with(camera: Path) -> Any:
        return acquire(
            FACE / "james.obj",
            CAP / "flash.png",
            camera,
            CAP / "probe.png",
            mask=CAP / "skin_mask.png",
            landmarks=FACE / "james.ljson",
            renderer=renderer,
        )

    a = acquire_with(cam_path)
    exact_face = acquire_with(CAP / "camera.json").face
    # truth.json only scores the estimates here; the pipeline never reads it.
    truth = json.loads((CAP / "truth.json").read_text())
    flash = np.array(truth["flash"]["position"])
    angle = _flash_error_deg(a.face, truth)
    exact_angle = _flash_error_deg(exact_face, truth)
    # Flash direction: 0.227 degrees off (0.045 with the exact camera); the flash is
    # placed at the camera's distance, so its position is off by the depth error.
    assert exact_angle < 0.1
    assert 0.15 < angle < 0.30
    assert angle > 3.0 * exact_angle
    assert 55.0 < float(np.linalg.norm(a.face.flash_position - flash)) < 85.0
    # Shininess 28.5 (10.4 with the exact camera): the highlight's width on the
    # reflectance map moves with the pose. The microfacet model is kept, as with
    # the exact camera, with i_s 1.12 (1.14).
    assert 22.0 < a.face.material.shininess < 35.0
    assert a.report["shading"]["specular_model"] == "ggx"
    assert 1.0 < a.report["fit"]["specular_intensity"] < 1.25

    psnr = _side30_skin_psnr(a.face, renderer)
    exact_psnr = _side30_skin_psnr(exact_face, renderer)
    # Relit under side30, both frames drawn here by the same renderer: the exact
    # camera 33.59 dB, the calibrated one 31.43, a loss of 2.15 dB (the study's
    # seed-0 row: 2.15 dB too).
    assert exact_psnr > 32.5
    assert 30.9 < psnr < 31.8
    assert 1.5 < exact_psnr - psnr < 2.6
