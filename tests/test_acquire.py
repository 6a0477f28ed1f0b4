"""Acquisition on the bundled capture, the asset format, relighting, the CLI."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

import facerelight as fr
from facerelight.acquire import AcquireOptions, acquire
from facerelight.asset import RelightableFace
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.evaluate import evaluate_images
from facerelight.imageio import read_linear, read_mask
from facerelight.lights import load_lights
from facerelight.relight import flash_light, relight

CAP = sample_capture_dir()
FACE = sample_face_dir()


def _acquire(**kw):
    args = dict(
        mesh=FACE / "james.obj",
        photo=CAP / "flash.png",
        camera=CAP / "camera.json",
        probe=CAP / "probe.png",
        mask=CAP / "skin_mask.png",
        landmarks=FACE / "james.ljson",
    )
    args.update(kw)
    return acquire(**args)


@pytest.fixture(scope="module")
def acquisition():
    return _acquire()


def test_acquire_sample_is_acquire_on_the_bundled_files(acquisition):
    from facerelight.acquire import acquire_sample

    again = acquire_sample(options=AcquireOptions())
    assert again.face.material == acquisition.face.material
    np.testing.assert_array_equal(again.face.detail, acquisition.face.detail)
    np.testing.assert_array_equal(again.skin_mask, acquisition.skin_mask)


def test_flash_matches_ground_truth(acquisition):
    truth = json.loads((CAP / "truth.json").read_text())
    centre = np.array(truth["face_centre"])
    want = np.array(truth["flash"]["position"]) - centre
    want /= np.linalg.norm(want)
    got = acquisition.face.flash_direction
    angle = math.degrees(math.acos(np.clip(got @ want, -1, 1)))
    assert angle < 1.0
    rg = lambda c: np.asarray(c)[:2] / np.sum(c)  # noqa: E731
    assert np.abs(rg(acquisition.face.flash_rgb) - rg(truth["flash"]["color"])).max() < 0.01


def test_parameters_are_sane(acquisition):
    m = acquisition.face.material
    assert all(0 < c < 1.5 for c in m.diffuse)
    # Skin is redder than it is blue.
    assert m.diffuse[0] > m.diffuse[2]
    assert m.shininess >= 1.0
    assert 0 <= m.specular[0] < 1
    assert acquisition.report["fit"]["converged"]
    assert len(acquisition.face.eyes) == 2


def test_asset_round_trip_and_flash_rerender(acquisition, tmp_path):
    path = acquisition.face.save(tmp_path / "asset", acquisition.figures)
    face = RelightableFace.load(path)
    assert face.material == acquisition.face.material
    img = relight(face, [flash_light(face)])
    skin = read_mask(CAP / "skin_mask.png")
    s = evaluate_images(img[..., :3], acquisition.photo, skin, img[..., 3] > 0.5)
    # Measured 33.3 dB with the Phong-referenced detail texture.
    assert s["skin"]["psnr"] > 32.0


# The targets: 3 dB above the Lambertian quotient-image baseline
# (26.5 / 29.5 / 25.4 dB, true lights and normals, no shadows or highlights).
TARGET_SKIN_PSNR_DB = {"side30": 29.5, "below20": 32.5, "two_lights": 28.4}


@pytest.mark.parametrize("name", sorted(TARGET_SKIN_PSNR_DB))
def test_relit_against_validation_photos(acquisition, name):
    lights, ambient = load_lights(CAP / "lights" / f"{name}.json")
    img = relight(acquisition.face, lights, ambient=ambient)
    ref = read_linear(CAP / f"{name}.png")
    skin = read_mask(CAP / "skin_mask.png")
    s = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)
    assert s["skin"]["psnr"] >= TARGET_SKIN_PSNR_DB[name]


def test_flash_rerender_on_unclipped_skin(acquisition):
    """Under its own flash the asset gives the photo back wherever the photo
    was not clipped (clipped pixels hold no detail to give back)."""
    face = acquisition.face
    img = relight(face, [flash_light(face)])
    skin = read_mask(CAP / "skin_mask.png") & (acquisition.photo.max(axis=2) < 0.98)
    s = evaluate_images(img[..., :3], acquisition.photo, skin, img[..., 3] > 0.5)
    assert s["skin"]["psnr"] >= 35.0


def test_hole_fill_stays_within_its_surroundings():
    from facerelight.acquire import _fill_holes

    rng = np.random.default_rng(1)
    img = (1.0 + 0.1 * rng.random((64, 64, 3))).astype(np.float32)
    holes = np.zeros((64, 64), bool)
    holes[30:36, 28:33] = True
    holes[5, 5] = True
    out = _fill_holes(img, holes)
    np.testing.assert_array_equal(out[~holes], img[~holes])
    assert out[holes].min() >= img[~holes].min() and out[holes].max() <= img[~holes].max()


def test_both_detail_references_run():
    a = _acquire(options=AcquireOptions(detail_reference="map", map_res_deg=2.0))
    assert np.isfinite(a.face.detail).all()
    assert a.face.map_res_deg == 2.0


def test_automatic_skin_mask():
    a = _acquire(mask=None)
    painted = read_mask(CAP / "skin_mask.png")
    auto = a.skin_mask
    iou = (auto & painted).sum() / (auto | painted).sum()
    assert iou > 0.5


def test_bad_inputs_name_the_input(tmp_path):
    from facerelight.imageio import write_png

    with pytest.raises(fr.InputError, match="photo"):
        _acquire(photo=np.zeros((100, 100, 3), np.float32))
    white = np.ones((512, 512), bool)
    with pytest.raises(fr.InputError, match="mask"):
        _acquire(mask=white)
    with pytest.raises(fr.InputError, match="mask"):
        _acquire(mask=np.zeros((512, 512), bool))
    with pytest.raises(fr.InputError, match="probe"):
        _acquire(probe=np.full((64, 64, 3), 0.01, np.float32))
    with pytest.raises(fr.InputError, match="probe"):
        _acquire(probe=np.ones((64, 64, 3), np.float32))
    far = fr.Mesh.load(FACE / "james.obj")
    far = fr.Mesh(far.positions + np.float32(5000.0), far.indices, far.normals)
    with pytest.raises(fr.InputError, match="mesh"):
        _acquire(mesh=far)
    cam = json.loads((CAP / "camera.json").read_text())
    cam["t"][0] = float("nan")
    bad = tmp_path / "cam.json"
    bad.write_text(json.dumps(cam).replace("NaN", "NaN"))
    with pytest.raises(fr.InputError, match="camera"):
        _acquire(camera=bad)
    write_png(tmp_path / "x.png", np.zeros((8, 8, 3), np.float32))


def test_cli_leaves_nothing_on_failure(tmp_path, capsys):
    from facerelight.cli import main

    out = tmp_path / "asset"
    rc = main(
        [
            "acquire",
            "--mesh",
            str(FACE / "james.obj"),
            "--photo",
            str(CAP / "probe.png"),
            "--camera",
            str(CAP / "camera.json"),
            "--probe",
            str(CAP / "probe.png"),
            "-o",
            str(out),
        ]
    )
    assert rc == 2
    assert "photo" in capsys.readouterr().err
    assert not out.exists()
    assert not list(tmp_path.iterdir())


def test_cli_acquire_render_evaluate(tmp_path, capsys):
    from facerelight.cli import main

    asset = tmp_path / "asset"
    assert (
        main(
            [
                "acquire",
                "--mesh",
                str(FACE / "james.obj"),
                "--photo",
                str(CAP / "flash.png"),
                "--camera",
                str(CAP / "camera.json"),
                "--probe",
                str(CAP / "probe.png"),
                "--mask",
                str(CAP / "skin_mask.png"),
                "-o",
                str(asset),
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    for stage in ("probe", "gbuffer", "reflectance_map", "shininess", "fit", "detail", "total"):
        assert stage in err
    png = tmp_path / "side30.png"
    assert (
        main(
            [
                "render",
                str(asset),
                "--lights",
                str(CAP / "lights" / "side30.json"),
                "-o",
                str(png),
                "--exr",
                str(tmp_path / "side30.exr"),
                "--size",
                "256x256",
                "--explain",
            ]
        )
        == 0
    )
    assert "shadow 0" in capsys.readouterr().out
    assert read_linear(png).shape == (256, 256, 3)
    assert read_linear(tmp_path / "side30.exr").shape == (256, 256, 3)
    capsys.readouterr()
    assert main(["evaluate", str(png), str(png)]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert scores["image"]["ssim"] == pytest.approx(1.0)


def test_corrupt_assets_are_refused(acquisition, tmp_path):
    good = acquisition.face.save(tmp_path / "good")
    for damage, pattern in [
        (lambda p: (p / "mesh.obj").unlink(), "mesh.obj"),
        (lambda p: (p / "params.json").write_text("{"), "JSON"),
        (
            lambda p: (p / "params.json").write_text(
                (p / "params.json")
                .read_text()
                .replace('"format_version": 1', '"format_version": 99')
            ),
            "format_version",
        ),
        (
            lambda p: (p / "params.json").write_text(
                json.dumps({**json.loads((p / "params.json").read_text()), "ambient_rgb": [1, "x"]})
            ),
            "ambient_rgb",
        ),
    ]:
        bad = tmp_path / f"bad{len(list(tmp_path.iterdir()))}"
        shutil.copytree(good, bad)
        damage(bad)
        with pytest.raises(fr.AssetError, match=pattern):
            RelightableFace.load(bad)


def test_cli_calibrate_from_point_pairs(tmp_path, capsys):
    from facerelight.cli import main

    cam = fr.Camera.load(CAP / "camera.json")
    mesh = fr.Mesh.load(FACE / "james.obj")
    pts = mesh.positions[:: max(1, len(mesh.positions) // 30)].astype(np.float64)
    pairs = tmp_path / "pairs.json"
    pairs.write_text(
        json.dumps({"points_3d": pts.tolist(), "points_2d": cam.project(pts).tolist()})
    )
    out = tmp_path / "camera.json"
    args = ["calibrate", "--pairs", str(pairs), "--size", "512x512", "-o", str(out)]
    assert main([*args, "--intrinsics", str(CAP / "camera.json")]) == 0
    got = fr.Camera.load(out)
    np.testing.assert_allclose(got.project(pts), cam.project(pts), atol=0.01)
    few = tmp_path / "few.json"
    few.write_text(
        json.dumps({"points_3d": pts[:5].tolist(), "points_2d": cam.project(pts[:5]).tolist()})
    )
    assert (
        main(
            ["calibrate", "--pairs", str(few), "--size", "512x512", "-o", str(tmp_path / "x.json")]
        )
        == 2
    )
    assert "6" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("name", ["fast", "balanced", "accurate"])
def test_presets_render_the_face(acquisition, name):
    from facerelight.presets import preset

    p = preset(name)
    lights, ambient = load_lights(CAP / "lights" / "side30.json")
    r = fr.Renderer(size=(256, 256), **p.renderer_kwargs())
    img = relight(
        acquisition.face, lights, ambient=ambient, renderer=r, preset=name, size=(256, 256)
    )
    assert np.isfinite(img).all() and (img[..., 3] > 0.5).sum() > 5000
    ran = {n for n, runs, _ in r.last_plan["passes"] if runs}
    assert ("shadow 0" in ran) == p.shadows
    assert r.target == p.target
    a = preset(name).acquire_options()
    assert a.map_res_deg == p.map_res_deg
    with pytest.raises(ValueError, match="preset"):
        preset("slowest")


def test_eyes_are_detected_without_landmarks():
    """With no landmarks the eyes are found on the photo and put on the
    scan: within 10 mm of the landmarks' eye centres."""
    a = _acquire(landmarks=None)
    assert a.report["eyes"] == "detected"
    from facerelight.landmarks import Landmarks

    want = Landmarks.load(FACE / "james.ljson").eye_centres()
    got = np.asarray(a.face.eyes)
    assert got.shape == (2, 3)
    d = np.linalg.norm(got[:, None, :] - np.asarray(want)[None, :, :], axis=-1).min(axis=1)
    assert d.max() < 10.0
