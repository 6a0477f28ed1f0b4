"""Acquisition on the bundled capture, the asset format, relighting, the CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import cv2
import numpy as np
import pytest

import facerelight as fr
from facerelight.acquisition.pipeline import AcquireOptions, acquire
from facerelight.acquisition.shading import shade
from facerelight.colour import SATURATION_LEVEL
from facerelight.data import sample_capture_dir, sample_face_dir, sample_inputs
from facerelight.evaluate import compare, evaluate_images, lambertian_baseline
from facerelight.io.asset import FORMAT_VERSION, RelightableFace
from facerelight.io.images import read_linear, read_mask, write_png
from facerelight.lights import load_lights
from facerelight.rendering.relight import flash_light, relight

CAP = sample_capture_dir()
FACE = sample_face_dir()


def _acquire(**kw):
    return acquire(**{**sample_inputs(), **kw})


@pytest.fixture(scope="module")
def acquisition():
    return _acquire()


def test_acquire_sample_is_acquire_on_the_bundled_files(acquisition):
    from facerelight.acquisition.pipeline import acquire_sample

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
    # Phong's i_s is a fraction of the flash; the microfacet model's scales a
    # normalised lobe (pi D V F n.l), within the fit's bound of 2.
    assert 0 <= m.specular[0] < (1 if m.specular_model == "phong" else 2)
    assert acquisition.report["fit"]["converged"]
    assert len(acquisition.face.eyes) == 2


def test_asset_round_trip_and_its_flash_rerender_by_construction(acquisition, tmp_path):
    path = acquisition.face.save(tmp_path / "asset", acquisition.figures)
    face = RelightableFace.load(path)
    assert face.material == acquisition.face.material
    img = relight(face, [flash_light(face)])
    skin = read_mask(CAP / "skin_mask.png")
    s = evaluate_images(img[..., :3], acquisition.photo, skin, img[..., 3] > 0.5)
    # Circular by construction: the detail texture is the photo over
    # phong_flash, so this predicts nothing; it checks that the GPU's model
    # (fall-off, flash position and colour, ambient) and the detail's uv
    # lookup agree with that numpy model. Measured 53.8 dB.
    assert s["skin"]["psnr"] >= 53.0


VALIDATION_SETS = ("below20", "side30", "two_lights")
# The target: this far above the Lambertian quotient-image baseline.
ABOVE_BASELINE_DB = 3.0


@pytest.fixture(scope="module")
def true_gbuffer():
    """The scan's G-buffer in the photo's pose: the true normals and points."""
    cam = fr.Camera.load(CAP / "camera.json")
    return fr.Renderer(size=cam.size).gbuffer(fr.Mesh.load(FACE / "james.obj"), cam)


def _true_flash() -> fr.Light:
    flash = json.loads((CAP / "truth.json").read_text())["flash"]
    return fr.Light(position=flash["position"], color=flash["color"], power=flash["power"])


def _baseline_psnr(acquisition, gbuffer, name: str) -> float:
    lights, _ = load_lights(CAP / "lights" / f"{name}.json")
    img = lambertian_baseline(
        acquisition.photo, gbuffer.normal, gbuffer.position, gbuffer.coverage, _true_flash(), lights
    )
    ref = read_linear(CAP / f"{name}.png")
    skin = read_mask(CAP / "skin_mask.png")
    return evaluate_images(img, ref, skin, gbuffer.coverage)["skin"]["psnr"]


@pytest.mark.parametrize("name", VALIDATION_SETS)
def test_relit_against_validation_photos(acquisition, true_gbuffer, name):
    """3 dB above the flash photo times the Lambert shading ratio under the
    true lights and normals (measured: baselines 29.58 / 26.21 / 25.49 dB,
    relit 37.06 / 33.58 / 34.02 dB for below20 / side30 / two_lights)."""
    lights, ambient = load_lights(CAP / "lights" / f"{name}.json")
    img = relight(acquisition.face, lights, ambient=ambient)
    ref = read_linear(CAP / f"{name}.png")
    skin = read_mask(CAP / "skin_mask.png")
    s = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)
    baseline = _baseline_psnr(acquisition, true_gbuffer, name)
    assert 24.0 < baseline < 31.0
    assert s["skin"]["psnr"] >= baseline + ABOVE_BASELINE_DB


def test_lambertian_baseline_is_exact_on_a_lambertian_sphere():
    """On a matte sphere without ambient the quotient image is the truth:
    the flash render times the shading ratio is the render under the new
    lights (point lights with their 1 / d^2 fall-off, a directional one)."""
    from reference import phong, raycast, uv_sphere

    sphere = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=48, segments=96)
    cam = fr.Camera.look_at(eye=(0, 0, 400), target=(0, 0, 0), fov_y_deg=20, size=(64, 64))
    ref = raycast(sphere, cam)
    matte = fr.Material(ambient=(0, 0, 0), diffuse=(0.7, 0.5, 0.4), specular=(0, 0, 0))
    d0 = 400.0
    flash = fr.Light(position=(10.0, 20.0, 400.0), color=(1.0, 0.95, 0.9))
    new = [
        fr.Light(position=(300.0, -50.0, 200.0), color=(0.9, 0.9, 1.0), power=0.7),
        fr.Light(direction=(-1.0, 1.0, 1.0), color=(1.0, 0.8, 0.6), power=0.2),
    ]

    def shade(lights):
        # The reference's fall-off, at the same d0 for every point light.
        lights = [dataclasses.replace(x, attenuation_distance=d0 * x.is_point) for x in lights]
        return phong(ref["position"], ref["normal"], cam.centre, lights, matte)

    photo, want = shade([flash]), shade(new)
    got = lambertian_baseline(photo, ref["normal"], ref["position"], ref["hit"], flash, new, d0)
    lit = ref["hit"] & (photo.min(axis=-1) > 1e-2)
    assert lit.sum() > 1000
    np.testing.assert_allclose(got[lit], want[lit], rtol=1e-5, atol=1e-6)
    assert not got[~ref["hit"]].any()
    with pytest.raises(fr.InputError, match="normal"):
        lambertian_baseline(photo, ref["normal"][:10], ref["position"], ref["hit"], flash, new)


def test_flash_rerender_gives_unclipped_skin_back_by_construction(acquisition):
    """Under its own flash the asset gives the photo back wherever the photo
    was not clipped (clipped pixels hold no detail to give back). Circular by
    construction (the detail is the photo over the model): it checks the
    detail's storage and lookup, not a prediction."""
    face = acquisition.face
    img = relight(face, [flash_light(face)])
    skin = read_mask(CAP / "skin_mask.png") & (acquisition.photo.max(axis=2) < SATURATION_LEVEL)
    s = evaluate_images(img[..., :3], acquisition.photo, skin, img[..., 3] > 0.5)
    # Measured 67.98 dB with the model chosen for the sample (GGX + Burley;
    # 68.65 with Phong): the clipped pixels' filled detail costs the rest.
    assert s["skin"]["psnr"] >= 67.5


def test_flash_rerender_predicts_held_back_blocks_better_than_the_photo_alone(acquisition):
    """What the flash re-render does not get by construction: square blocks of
    32 pixels (a fifth of the photo, on a staggered grid) are held back, marked
    as clipped, so the fit never sees them and their detail is filled from the
    neighbouring texels. Re-rendered under the flash, the asset predicts those
    pixels from the detail around them times the shading its model and the
    scan's geometry give; the baseline fills the same blocks of the photo
    itself with the same membrane fill, so all the asset can add is the
    shading's variation across a block. Measured 22.82 dB against the
    baseline's 21.69 (blocks of 24 px: 26.03 / 25.07; 48 px: 21.34 / 19.85)."""
    from facerelight.acquisition.pipeline import _fill_holes

    photo = acquisition.photo
    yy, xx = np.mgrid[0 : photo.shape[0], 0 : photo.shape[1]]
    block = 32
    held = ((yy // block) + 2 * (xx // block)) % 5 == 0
    a = _acquire(photo=np.where(held[..., None], np.float32(1.0), photo))
    img = relight(a.face, [flash_light(a.face)])
    clean = read_mask(CAP / "skin_mask.png") & (photo.max(axis=2) < SATURATION_LEVEL)
    face = img[..., 3] > 0.5
    predicted = evaluate_images(img[..., :3], photo, clean & held, face)["skin"]
    filled = _fill_holes(photo.astype(np.float32), held)
    baseline = evaluate_images(filled, photo, clean & held, face)["skin"]
    kept = evaluate_images(img[..., :3], photo, clean & ~held, face)["skin"]
    assert predicted["pixels"] > 8000
    assert predicted["psnr"] >= baseline["psnr"] + 0.6
    # The kept pixels are given back by construction (the detail holds them):
    # measured 69.0 dB.
    assert kept["psnr"] >= 67.5


def test_hole_fill_stays_within_its_surroundings():
    from facerelight.acquisition.pipeline import _fill_holes

    rng = np.random.default_rng(1)
    img = (1.0 + 0.1 * rng.random((64, 64, 3))).astype(np.float32)
    holes = np.zeros((64, 64), bool)
    holes[30:36, 28:33] = True
    holes[5, 5] = True
    out = _fill_holes(img, holes)
    np.testing.assert_array_equal(out[~holes], img[~holes])
    assert out[holes].min() >= img[~holes].min() and out[holes].max() <= img[~holes].max()


def _unfilled(a, reference):
    """Covered pixels where the detail is photo / reference as it stands:
    not clipped in the photo (filled), not at the clip of the multipliers."""
    d = a.face.detail
    return (
        a.coverage
        & (a.photo.max(axis=2) < SATURATION_LEVEL)
        & (reference.min(axis=2) > 1e-3)
        & (d.max(axis=2) < d[a.coverage].max())
    )


def test_both_detail_references_are_photo_over_their_reference(acquisition):
    """The detail texture is the photo over the reference each option names:
    the reflectance-map render ("map", the paper's) or the fitted model's
    render ("phong", its specular term first taken from the photo)."""

    a = _acquire(options=AcquireOptions(detail_reference="map", map_res_deg=2.0))
    assert a.face.map_res_deg == 2.0 and a.report["detail_reference"] == "map"
    ok = _unfilled(a, a.shaded)
    assert ok.sum() > 0.9 * (a.skin_mask & (a.photo.max(axis=2) < SATURATION_LEVEL)).sum()
    np.testing.assert_allclose(
        a.face.detail[ok], (a.photo / np.maximum(a.shaded, 1e-4))[ok], rtol=1e-5
    )

    b = acquisition
    m, g = b.face.material, fr.Renderer(size=b.face.camera.size).gbuffer(b.face.mesh, b.face.camera)

    # The fitted model's render under the flash (the model acquisition
    # chose), without and with its specular term: the detail tints only the
    # former, so it is (photo - specular) / diffuse.
    def flash_model(specular_intensity: float) -> np.ndarray:
        out = np.zeros_like(b.photo)
        out[g.coverage] = shade(
            b.face.shading,
            g.normal[g.coverage],
            g.position[g.coverage],
            b.face.camera.centre,
            [(b.face.flash_position, None, b.face.flash_rgb, b.face.attenuation_distance)],
            b.face.ambient_rgb,
            np.asarray(m.diffuse),
            specular_intensity,
        )
        return out

    assert m.untinted_specular and 0.0 < m.untinted_knee < 1.0
    phong, diffuse = flash_model(m.specular[0]), flash_model(0.0)
    ok = _unfilled(b, diffuse) & g.coverage
    assert b.report["detail_reference"] == "phong"
    assert ok.sum() > 0.9 * (b.skin_mask & (b.photo.max(axis=2) < SATURATION_LEVEL)).sum()
    # d D + S (w + (1 - w) d), w = min(d / knee, 1), gives the photo back.
    d = b.face.detail.astype(np.float64)
    w = np.minimum(d / m.untinted_knee, 1.0)
    back = d * diffuse + (phong - diffuse) * (w + (1.0 - w) * d)
    np.testing.assert_allclose(back[ok], b.photo[ok], rtol=1e-4, atol=1e-6)
    # Above the knee it is (photo - specular) / diffuse.
    above = ok & (d > m.untinted_knee).all(axis=2)
    expected = (b.photo - (phong - diffuse))[above] / diffuse[above]
    np.testing.assert_allclose(d[above], expected, rtol=1e-4, atol=1e-6)
    # The two references are different images.
    both = ok & _unfilled(a, a.shaded) & b.skin_mask
    assert np.median(np.abs(a.shaded[both] - phong[both]) / phong[both]) > 0.01


def test_automatic_skin_mask():
    a = _acquire(mask=None)
    painted = read_mask(CAP / "skin_mask.png")
    auto = a.skin_mask
    iou = (auto & painted).sum() / (auto | painted).sum()
    assert iou > 0.5


def test_bad_inputs_name_the_input(tmp_path):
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
    bad.write_text(json.dumps(cam))
    assert "NaN" in bad.read_text()
    with pytest.raises(fr.InputError, match="camera"):
        _acquire(camera=bad)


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
    photo, mask = CAP / "side30.png", CAP / "skin_mask.png"
    small = tmp_path / "side30_photo.png"
    write_png(small, cv2.resize(read_linear(photo), (256, 256), interpolation=cv2.INTER_AREA))
    small_mask = tmp_path / "skin256.png"
    skin256 = cv2.resize(read_mask(mask).astype(np.uint8), (256, 256)) > 0
    write_png(small_mask, np.repeat(skin256[..., None], 3, axis=2).astype(np.float32))
    assert main(["evaluate", str(png), str(small), "--mask", str(small_mask)]) == 0
    scores = json.loads(capsys.readouterr().out)
    want = compare(read_linear(png), read_linear(small), read_mask(small_mask))
    assert scores["skin"] == pytest.approx(want)
    assert scores["image"] == pytest.approx(compare(read_linear(png), read_linear(small)))
    # The relit render is near the photo, not equal to it.
    assert 25.0 < scores["skin"]["psnr"] < 40.0


def test_corrupt_assets_are_refused(acquisition, tmp_path):
    good = acquisition.face.save(tmp_path / "good")
    for damage, pattern in [
        (lambda p: (p / "mesh.obj").unlink(), "mesh.obj"),
        (lambda p: (p / "params.json").write_text("{"), "JSON"),
        (
            lambda p: (p / "params.json").write_text(
                (p / "params.json")
                .read_text()
                .replace(f'"format_version": {FORMAT_VERSION}', '"format_version": 99')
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


# The presets as the README's table gives them: renderer, relight and
# acquisition settings.
DOCUMENTED_PRESETS = {
    "fast": ({"shadow_map_size": 1024}, {"pcf_radius": 0}, {"map_res_deg": 5.0, "max_iter": 50}),
    "balanced": (
        {"shadow_map_size": 2048},
        {"pcf_radius": 1},
        {"map_res_deg": 5.0, "max_iter": 50},
    ),
    "accurate": (
        {"shadow_map_size": 2048},
        {"pcf_radius": 1},
        {"map_res_deg": 2.0, "max_iter": 200},
    ),
}


@pytest.mark.parametrize("name", sorted(DOCUMENTED_PRESETS))
def test_presets_acquire_and_render_the_face(name):
    """Each preset's acquisition runs with its knobs, and relight(preset=)
    without a renderer draws what the documented settings draw."""
    from facerelight.rendering.presets import preset

    renderer_kw, relight_kw, acquire_kw = DOCUMENTED_PRESETS[name]
    a = _acquire(options=preset(name).acquire_options())
    assert a.report["map_res_deg"] == acquire_kw["map_res_deg"]
    if a.report["shading"]["specular_model"] == "phong":
        # The preset's iteration budget is the Phong fit's; the microfacet
        # model's roughness search runs its own Gauss-Newton steps.
        assert a.report["fit"]["iterations"] <= acquire_kw["max_iter"]
    lights, ambient = load_lights(CAP / "lights" / "side30.json")
    size = (256, 256)
    img = relight(a.face, lights, ambient=ambient, preset=name, size=size)
    r = fr.Renderer(size=size, target="rgba16f", **renderer_kw)
    want = relight(
        a.face, lights, ambient=ambient, renderer=r, size=size, shadows=True, **relight_kw
    )
    np.testing.assert_array_equal(img, want)
    ran = {n for n, runs, _ in r.last_plan["passes"] if runs}
    assert "shadow 0" in ran
    # A different PCF radius or map size would draw another picture.
    other = relight(
        a.face,
        lights,
        ambient=ambient,
        renderer=fr.Renderer(size=size, target="rgba16f", shadow_map_size=512),
        size=size,
        pcf_radius=1 - relight_kw["pcf_radius"],
    )
    assert np.abs(other - img).max() > 0.01
    with pytest.raises(ValueError, match="preset"):
        preset("slowest")


def test_eyes_are_detected_without_landmarks():
    """With no landmarks the eyes are found on the photo and put on the
    scan: within 10 mm of the landmarks' eye centres."""
    a = _acquire(landmarks=None)
    assert a.report["eyes"] == "detected"
    from facerelight.io.landmarks import Landmarks

    want = Landmarks.load(FACE / "james.ljson").eye_centres()
    got = np.asarray(a.face.eyes)
    assert got.shape == (2, 3)
    d = np.linalg.norm(got[:, None, :] - np.asarray(want)[None, :, :], axis=-1).min(axis=1)
    assert d.max() < 10.0
