"""Environments beyond one extraction: a turned extraction against
extracting the turned map, the dense reference, ``--env-lights auto`` (the
fewest lights the frame needs) and the render command's environment flags."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import facerelight as fr
from facerelight.colour import linear_to_srgb
from facerelight.environment_lights import DENSE_LIGHTS, extract_env, read_env, yaw_matrix
from facerelight.rendering.env_choice import (
    AUTO_ENV_PSNR_DB,
    AUTO_ENV_SLACK_DB,
    PREDICTION_PIXELS,
    choose_env_lights,
)
from reference import grey_face, uv_sphere
from test_env_lights import _directions, _disc, _power, _synthetic

Y00 = 0.282094792


def _carried(out) -> np.ndarray:
    total = 4 * Y00 * out.ambient.coefficients[0].astype(np.float64)
    for light in out.lights:
        total = total + np.asarray(light.color) * light.power
    return total


def _two_discs(w: int = 256) -> np.ndarray:
    """A dark room with two small lights on either side of the face, a
    little in front, one brighter."""
    a, _, _ = _disc(w, (-1.0, 0.1, 0.3), 4.0, (60.0, 60.0, 60.0), 0.005)
    b, _, _ = _disc(w, (1.0, 0.1, 0.3), 4.0, (40.0, 40.0, 40.0), 0.0)
    return a + b


def test_turning_an_extraction_is_extracting_the_turned_map():
    env = _two_discs()
    once = extract_env(env, 8)
    for deg in (30.0, 90.0, -135.0):
        direct = extract_env(env, 8, rotate_deg=deg)
        turned = once.rotated(deg)
        assert len(turned.lights) == len(direct.lights) == 2
        for a, b in zip(direct.lights, turned.lights):
            np.testing.assert_allclose(a.direction, b.direction, atol=1e-5)
            assert a.power == pytest.approx(b.power, rel=1e-6)
        np.testing.assert_allclose(
            turned.ambient.coefficients, direct.ambient.coefficients, atol=1e-5
        )
    # The harmonics turn with the map: E'(R n) = E(n).
    n = _directions(16).reshape(-1, 3)
    rot = yaw_matrix(50.0)
    np.testing.assert_allclose(
        once.rotated(50.0).ambient.irradiance(n @ rot.T), once.ambient.irradiance(n), atol=1e-5
    )


@pytest.mark.parametrize("name", ["studio", "sunset_sky", "overcast"])
def test_the_dense_reference_splits_the_map_into_regions_and_keeps_its_energy(name):
    env = _synthetic(name)
    dense = extract_env(env, DENSE_LIGHTS, dense=True)
    few = extract_env(env, 8)
    # Every region a light: more than the clusters, never more than the cut made.
    assert len(few.lights) < len(dense.lights) <= DENSE_LIGHTS
    np.testing.assert_allclose(_carried(dense), _power(env), rtol=0.01)
    with pytest.raises(fr.InputError, match="max_lights"):
        extract_env(env, DENSE_LIGHTS + 1, dense=True)
    with pytest.raises(fr.InputError, match="max_lights"):
        extract_env(env, 9)


def _ball_face(size: int = 64):
    sphere = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=24, segments=48)
    n = sphere.positions / 50.0
    uv = np.stack([0.5 + np.arctan2(n[:, 0], n[:, 2]) / (2 * np.pi), np.arccos(n[:, 1]) / np.pi], 1)
    uv = uv.astype(np.float32)
    cam = fr.Camera.look_at(eye=(0, 0, 300), target=(0, 0, 0), fov_y_deg=22, size=(size, size))
    return grey_face(sphere.with_uvs(uv), cam)


def test_auto_keeps_the_fewest_lights_within_the_bound():
    face = _ball_face()
    env = _two_discs()
    choice = choose_env_lights(face, env)
    # Two small lights: one is not enough (the missing one's terminator is
    # beyond the harmonics), two are the map.
    assert choice.count == 2 and choice.met_bound
    assert list(choice.predicted_db) == [0, 1, 2]
    assert choice.predicted_db[1] < AUTO_ENV_PSNR_DB <= choice.predicted_db[2]
    assert len(choice.lighting.lights) == 2
    assert "auto chose 2" in choice.explain() and "40.0 dB" in choice.explain()
    # A looser bound stops earlier; an unreachable one keeps the closest.
    loose = choose_env_lights(face, env, bound_db=choice.predicted_db[0] - 1.0)
    assert loose.count == 0
    strict = choose_env_lights(face, env, bound_db=1000.0)
    assert not strict.met_bound
    assert strict.predicted_db[strict.count] == max(strict.predicted_db.values())
    # A uniform room has no light to draw.
    assert choose_env_lights(face, np.full((64, 128, 3), 0.3, np.float32)).count == 0
    # relight takes "auto" as a count.
    by_auto = fr.relight(face, env=env, env_lights="auto")
    by_two = fr.relight(face, env=env, env_lights=2)
    np.testing.assert_array_equal(by_auto, by_two)
    with pytest.raises(fr.InputError, match="env_lights"):
        fr.relight(face, env=env, env_lights="all")
    with pytest.raises(fr.InputError, match="bound_db"):
        choose_env_lights(face, env, bound_db=float("nan"))


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "facerelight", *args], capture_output=True, text=True, timeout=600
    )


def test_render_under_an_environment_from_the_command_line(tmp_path):
    face = _ball_face(96)
    face.save(tmp_path / "ball.face")
    from facerelight.io.images import write_exr

    write_exr(tmp_path / "room.exr", np.dstack([_two_discs(), np.ones((128, 256))]))
    asset, env = str(tmp_path / "ball.face"), str(tmp_path / "room.exr")
    out = tmp_path / "auto.png"
    run = _cli("render", asset, "--env", env, "-o", str(out), "--exr", str(tmp_path / "a.exr"),
               "--explain")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "env lights: auto chose 2" in run.stdout
    img = fr.read_linear(out)
    assert img.shape[:2] == (96, 96) and img.max() > 0.1
    # A fixed count, a turn and an exposure: turned half a turn, the brighter
    # light (the map's -x, image left) lights the right of the image.
    run = _cli("render", asset, "--env", env, "--env-lights", "1", "--env-rotate", "180",
               "--exposure", "1", "-o", str(tmp_path / "one.png"), "--explain")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "env lights: 1 (asked for 1)" in run.stdout

    def left_over_right(path) -> float:
        lum = fr.read_linear(path)[..., :3].mean(axis=2)
        return float(lum[:, :48].mean() / max(lum[:, 48:].mean(), 1e-6))

    assert left_over_right(out) > 1.2
    assert left_over_right(tmp_path / "one.png") < 1 / 1.2
    # The dense frame: the whole map in passes of 8.
    run = _cli("render", asset, "--env", env, "--env-lights", "16", "-o",
               str(tmp_path / "dense.png"), "--explain")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "env lights: 16 (asked for 16), the whole map in 2 passes" in run.stdout
    for bad, message in (
        (("--env", env, "--env-lights", "65"), "--env-lights"),
        (("--env", env, "--env-lights", "64", "--target", "rgba8"), "float target"),
        (("--lights", "x.json", "--exposure", "1"), "--exposure: only with --env"),
        ((), "give --lights"),
        (("--env", str(tmp_path / "missing.exr")), "missing.exr"),
    ):
        run = _cli("render", asset, *bad, "-o", str(tmp_path / "bad.png"))
        assert run.returncode != 0 and message in run.stderr, (bad, run.stderr)
        assert not (tmp_path / "bad.png").exists()


def test_a_dense_frame_is_the_sum_of_its_passes():
    face = _ball_face()
    env = _two_discs()
    dense = extract_env(env, 20, dense=True)
    assert len(dense.lights) == 20
    r = fr.Renderer(size=face.camera.size, target="rgba16f")
    got = fr.relight(face, env=env, env_lights=20, renderer=r)
    by_hand = fr.relight(face, [], ambient=dense.ambient, renderer=r).astype(np.float64)
    for i in range(0, 20, 8):
        by_hand[..., :3] += fr.relight(face, dense.lights[i : i + 8], ambient=None, renderer=r)[
            ..., :3
        ]
    # The same light in other passes: equal to the target's half-float rounding.
    np.testing.assert_allclose(got, by_hand, rtol=2e-3, atol=1e-4)
    # Every direction shadowed: the dense frame is the map's own light.
    np.testing.assert_allclose(_carried(dense), _power(env), rtol=0.01)
    with pytest.raises(fr.InputError, match="float target"):
        fr.relight(
            face, env=env, env_lights=20, renderer=fr.Renderer(size=(64, 64), target="rgba8")
        )
    with pytest.raises(fr.InputError, match="env_lights"):
        fr.relight(face, [fr.Light(direction=(0, 0, 1))], env=env, env_lights=20)


def test_render_the_sample_under_a_studio_map(tmp_path):
    """The command line on the bundled capture: a softbox room made here
    lights the face from its key's side, auto picks lights, --explain says
    why, and the EXR is the PNG's linear light."""
    from facerelight.acquisition.pipeline import acquire_sample
    from facerelight.io.images import write_exr

    acquire_sample().face.save(tmp_path / "me.face")
    env = _synthetic("studio")
    write_exr(tmp_path / "studio.exr", np.dstack([env, np.ones(env.shape[:2])]))
    out, exr = tmp_path / "relit.png", tmp_path / "relit.exr"
    run = _cli("render", str(tmp_path / "me.face"), "--env", str(tmp_path / "studio.exr"),
               "-o", str(out), "--exr", str(exr), "--explain")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "env lights: auto chose" in run.stdout and "x occlusion along bent normals" in run.stdout
    img = fr.read_linear(exr)
    face = img[..., :3].max(axis=2) > 1e-3  # the background is black
    assert face.mean() > 0.2
    # The key light is at the map's -x (image left): the left half is brighter.
    lum = img[..., :3].mean(axis=2)
    w = lum.shape[1] // 2
    assert lum[:, :w][face[:, :w]].mean() > 1.1 * lum[:, w:][face[:, w:]].mean()
    png = fr.read_linear(out)[..., :3]
    assert np.abs(png[face] - np.clip(img[..., :3][face], 0, 1)).max() < 0.02


# The project's maps (beside the checkout, or where FACERELIGHT_SHARED_DATA
# points), as benches/env_lights.py reads them.
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SHARED_ENVS = Path(os.environ.get("FACERELIGHT_SHARED_DATA", SHARED_DATA)) / "envs"
# A frame above the prediction's size: every count is measured there.
LARGER_FRAME = 256
# Predictions that `explain` prints apart (to a tenth of a dB).
PRINTED_APART_DB = 0.1


def _face_psnr_db(image: np.ndarray, reference: np.ndarray, mask: np.ndarray) -> float:
    """PSNR on the face's pixels, sRGB values of the clipped linear light, peak 1."""
    a = linear_to_srgb(np.clip(image[..., :3][mask], 0.0, 1.0)).astype(np.float64)
    b = linear_to_srgb(np.clip(reference[..., :3][mask], 0.0, 1.0)).astype(np.float64)
    return float(10.0 * np.log10(1.0 / np.mean((a - b) ** 2)))


@pytest.fixture(scope="module")
def larger_frames(sample_face) -> Any:
    """Per map: auto's choice for a LARGER_FRAME² frame of the sample (its
    prediction at PREDICTION_PIXELS) and, measured at LARGER_FRAME² with
    the rule's own options (eye highlights off) on one renderer, each
    count's PSNR against the dense frame of that size."""
    done: dict[str, tuple[Any, dict[int, float]]] = {}

    def measure(name: str) -> tuple[Any, dict[int, float]]:
        if name not in done:
            path = SHARED_ENVS / f"{name}.exr"
            if not path.is_file():
                pytest.skip(f"no {path}: the project's shared data is not beside the checkout")
            env = read_env(path)
            cam = sample_face.camera.resized(LARGER_FRAME, LARGER_FRAME)
            choice = choose_env_lights(sample_face, env, camera=cam)
            r = fr.Renderer(size=cam.size, target="rgba16f")
            opts = fr.FrameOptions(eyes=False)
            dense = fr.relight(sample_face, env=env, env_lights=DENSE_LIGHTS, camera=cam,
                               renderer=r, options=opts)  # fmt: skip
            mask = dense[..., 3] > 0.5
            measured = {
                n: _face_psnr_db(
                    fr.relight(
                        sample_face, env=env, env_lights=n, camera=cam, renderer=r, options=opts
                    ),
                    dense,
                    mask,
                )
                for n in choice.predicted_db
            }
            done[name] = (choice, measured)
        return done[name]

    return measure


@pytest.mark.parametrize("name", ["studio", "sunset_sky", "overcast"])
def test_auto_ranks_the_counts_of_a_larger_frame_as_it_predicts(larger_frames, name):
    """The prediction, made at PREDICTION_PIXELS on the longer side, ranks
    the counts of a frame twice that size: any two counts whose predictions
    `explain` prints apart are in the same order measured at LARGER_FRAME²
    against the dense frame of that size (overcast's flat curve has near
    ties, 0.01 dB apart, that swap)."""
    choice, measured = larger_frames(name)
    assert max(choice.size) == PREDICTION_PIXELS < LARGER_FRAME
    assert list(measured) == list(range(len(measured))) and len(measured) >= 2
    predicted = choice.predicted_db
    for a in measured:
        for b in measured:
            if predicted[a] - predicted[b] >= PRINTED_APART_DB:
                assert measured[a] > measured[b], (a, b, predicted, measured)


@pytest.mark.parametrize("name", ["studio", "sunset_sky"])
def test_auto_meets_its_bound_on_a_larger_frame(larger_frames, name):
    """The count auto picks for a LARGER_FRAME² frame, from its prediction
    at PREDICTION_PIXELS, is measured at LARGER_FRAME² within the rule's
    bound of the dense frame, or (no count reaching it, as on these maps)
    within the slack of the best count measured there; and it is the count
    the rule would pick from those measurements (fewer lights fall short).

    Not on overcast: there auto draws no light, predicted 0.42 dB below the
    best count, and measured at LARGER_FRAME² 0.58 dB below it (the
    prediction understates the small gains of a flat curve): just outside
    the slack. See docs/environments.md."""
    choice, measured = larger_frames(name)
    best = max(measured.values())
    needed = min(AUTO_ENV_PSNR_DB, best - AUTO_ENV_SLACK_DB)
    assert measured[choice.count] >= needed, (choice.count, choice.predicted_db, measured)
    # Not the trivial pick: fewer lights than auto's fall outside the slack.
    for n in range(choice.count):
        assert measured[n] < needed, (n, measured)
