"""Acquisition from other input formats (a PLY scan, a JPEG photo), the
landmark-based skin mask, and the estimated shininess, on the bundled
capture. The capture's truth.json checks estimates only; it is never an
input."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import trimesh

import facerelight as fr
from facerelight.acquisition.pipeline import acquire
from facerelight.acquisition.shininess import alpha_max_from_shininess, estimate_shininess
from facerelight.acquisition.skin import auto_skin_mask
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.evaluate import evaluate_images
from facerelight.io.images import read_linear, read_mask
from facerelight.io.landmarks import Landmarks
from facerelight.lights import load_lights
from facerelight.rendering.relight import relight

CAP = sample_capture_dir()
FACE = sample_face_dir()
LIGHTS = ("side30", "below20", "two_lights")
FEATURES = ("left_eye", "right_eye", "left_eyebrow", "right_eyebrow", "mouth")


def paper_relation_3(z: float) -> float:
    """Relation (3) exactly as printed in the paper."""
    root = math.sqrt(-16.0 * z**6 + 8.0 * z**4 + 1.0)
    return (4.0 * z**4 - 2.0 * z**2 - 1.0 - root) / (8.0 * z**2 * (z - 1.0) * (z + 1.0))


def _acquire_and_score(mesh, photo) -> tuple[fr.Material, dict[str, float], dict]:
    a = acquire(
        mesh=mesh,
        photo=photo,
        camera=CAP / "camera.json",
        probe=CAP / "probe.png",
        mask=CAP / "skin_mask.png",
        landmarks=FACE / "james.ljson",
    )
    skin = read_mask(CAP / "skin_mask.png")
    r = fr.Renderer(size=a.face.camera.size, target="rgba16f")
    psnr = {}
    for name in LIGHTS:
        lights, ambient = load_lights(CAP / "lights" / f"{name}.json")
        img = relight(a.face, lights, ambient=ambient, renderer=r)
        ref = read_linear(CAP / f"{name}.png", "reference")
        psnr[name] = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]["psnr"]
    return a.face.material, psnr, a.face.extra["acquisition"]


@pytest.fixture(scope="module")
def baseline():
    """The OBJ scan and the PNG photo, as bundled."""
    return _acquire_and_score(FACE / "james.obj", CAP / "flash.png")


def test_a_ply_scan_acquires_as_the_obj_does(baseline, tmp_path):
    """The scan converted to PLY by trimesh (read back by trimesh, normals
    recomputed by the loader): the same mesh, the same material, scores
    within 0.3 dB (measured: identical but for 0.17 dB under below20)."""
    ply = tmp_path / "james.ply"
    trimesh.load(str(FACE / "james.obj"), force="mesh", process=False).export(str(ply))
    obj_mesh, ply_mesh = fr.Mesh.load(FACE / "james.obj"), fr.Mesh.load(ply)
    # The same triangles (the OBJ reader splits vertices by their uv and normal).
    assert ply_mesh.triangle_count == obj_mesh.triangle_count
    assert ply_mesh.uvs is not None and obj_mesh.uvs is not None
    corners = []
    for m in (obj_mesh, ply_mesh):
        c = np.concatenate([m.positions, m.uvs], axis=1)[m.indices.astype(np.int64)].mean(axis=1)
        corners.append(c[np.lexsort(c.T[::-1])])
    np.testing.assert_allclose(corners[1], corners[0], atol=1e-4)

    material, psnr, _ = _acquire_and_score(ply, CAP / "flash.png")
    base_material, base_psnr, _ = baseline
    assert material.shininess == pytest.approx(base_material.shininess, rel=1e-3)
    np.testing.assert_allclose(material.diffuse, base_material.diffuse, rtol=1e-3)
    for name in LIGHTS:
        assert psnr[name] == pytest.approx(base_psnr[name], abs=0.3), name


def test_a_jpeg_photo_is_decoded_as_srgb_and_acquires_close_to_the_png(baseline, tmp_path):
    """The flash photo as a quality-95 JPEG: decoded to linear as the PNG is
    (to JPEG's error), material within 3 %, scores within 2 dB of the PNG's
    (JPEG's blocks in the detail texture; measured 0.41–0.95 dB lower with
    the paper's Phong, 1.44 dB on below20 with the microfacet model, 0.79 /
    1.75 / 1.11 dB with its highlights untinted, whose PNG scores rose more:
    the blocks are a larger share of what is left)."""
    jpg = tmp_path / "flash.jpg"
    png = cv2.imread(str(CAP / "flash.png"), cv2.IMREAD_COLOR)
    assert cv2.imwrite(str(jpg), png, [cv2.IMWRITE_JPEG_QUALITY, 95])
    linear_png = read_linear(CAP / "flash.png", "photo")[..., :3]
    linear_jpg = read_linear(jpg, "photo")[..., :3]
    assert linear_jpg.shape == linear_png.shape
    assert np.abs(linear_jpg - linear_png).mean() < 0.005

    material, psnr, _ = _acquire_and_score(FACE / "james.obj", jpg)
    base_material, base_psnr, _ = baseline
    assert material.shininess == pytest.approx(base_material.shininess, rel=0.03)
    np.testing.assert_allclose(material.diffuse, base_material.diffuse, rtol=0.03)
    # The microfacet model's i_s trades against its roughness (a flat valley
    # of the loss): measured 5.4 % apart.
    np.testing.assert_allclose(material.specular, base_material.specular, rtol=0.08)
    for name in LIGHTS:
        assert base_psnr[name] - 2.0 < psnr[name] < base_psnr[name] + 0.3, name


def _feature_hulls(marks: Landmarks, cam: fr.Camera, shape) -> dict[str, np.ndarray]:
    out = {}
    for name in FEATURES:
        uv = cam.project(marks.group(name))
        hull = np.zeros(shape, np.uint8)
        cv2.fillConvexPoly(hull, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
        out[name] = hull > 0
    return out


def test_landmark_skin_mask_leaves_out_eyes_brows_and_lips(face, photo_camera):
    """Without a painted mask, skin comes from the photo's colours; with
    landmarks, no mask pixel lies inside the projected eye, brow or lip
    outlines (without them, the colour model alone lets some in: the cut is
    what keeps them out). Against the painted mask (measured: IoU 0.718,
    78.6 % of the mask inside the painted one, 89.3 % of the painted one found)."""
    coverage = fr.Renderer(size=photo_camera.size).gbuffer(face, photo_camera).coverage
    photo = read_linear(CAP / "flash.png", "photo")[..., :3]
    marks = Landmarks.load(FACE / "james.ljson")
    painted = read_mask(CAP / "skin_mask.png")
    hulls = _feature_hulls(marks, photo_camera, coverage.shape)

    plain = auto_skin_mask(photo, coverage, photo_camera)
    assert all((plain & hull).sum() > 20 for hull in hulls.values())

    mask = auto_skin_mask(photo, coverage, photo_camera, marks)
    for name, hull in hulls.items():
        assert hull.sum() > 300, name
        assert not (mask & hull).any(), name
    assert not (mask & ~coverage).any()
    both = (mask & painted).sum()
    assert both / (mask | painted).sum() > 0.70
    assert both / mask.sum() > 0.77
    assert both / painted.sum() > 0.88


@pytest.mark.parametrize("s", [3.0, 8.0, 30.0])
def test_shininess_from_a_known_highlight_width_is_relation_3(s):
    """A reflectance map whose highlight has a known width: alpha, the
    inflection of relation (2) for the exponent s (solved numerically). The
    estimate measures that width and gives relation (3) as printed at
    sin(alpha), to 1 % (the map's 1° cells)."""
    from test_shininess import phong_map

    alpha = alpha_max_from_shininess(s)
    est = estimate_shininess(phong_map(s, 1.0), 1.0, 3.0, 0.0)
    assert est.alpha_deg == pytest.approx(math.degrees(alpha), rel=0.01)
    assert est.shininess == pytest.approx(paper_relation_3(math.sin(alpha)), rel=0.01)


def test_capture_shininess_is_relation_3_of_its_highlight_and_no_narrower_than_the_truth(baseline):
    """On the capture, s is relation (3) at the measured highlight width. The
    capture was rendered with a principled BSDF of roughness 0.42 (truth.json),
    not Phong. Under a flash beside the lens the half-vector is the view, so
    along the reflectance map the ratio of its highlight to the diffuse
    follows the true lobe D(n.h) G / (n.l n.v) at n.h = cos(angle): the
    truth's width, the angle where that ratio falls fastest, is 4.6 degrees.
    The map measures the photo's highlight over the scan's normals in 1-degree
    cells, a blur that can only widen it, so the estimate lies at the truth's
    width or beyond it, and within 2.5 times it (measured 9.15 degrees: the
    scan's normals are not those the capture was rendered with)."""
    material, _, extra = baseline
    shininess = extra["shininess"]
    alpha = math.radians(shininess["alpha_deg"])
    assert material.shininess == pytest.approx(paper_relation_3(math.sin(alpha)), rel=1e-9)
    assert shininess["s"] == material.shininess
    assert shininess["alpha_deg"] == pytest.approx(
        (shininess["alpha_left_deg"] + shininess["alpha_right_deg"]) / 2, rel=1e-9
    )

    truth = json.loads((CAP / "truth.json").read_text())
    roughness = float(truth["renderer"].split("'roughness': ")[1].split(",")[0])
    a = roughness**2
    theta = np.radians(np.linspace(0.01, 60.0, 60000))
    c = np.cos(theta)
    lobe = a**2 / (np.pi * (c**2 * (a**2 - 1.0) + 1.0) ** 2)
    smith = 2.0 / (1.0 + np.sqrt(1.0 + a**2 * (1.0 - c**2) / c**2))
    ratio = lobe * smith**2 / c**2
    true_width = math.degrees(theta[np.argmin(np.gradient(ratio, theta))])
    assert true_width == pytest.approx(4.6, abs=0.05)
    assert true_width <= shininess["alpha_deg"] < 2.5 * true_width
