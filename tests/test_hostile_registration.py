"""A photo that does not line up with the mesh: acquisition measures the
registration (facerelight.acquisition.registration) and refuses a camera
or photo of another capture, warns of a rough one, and passes a registered
capture with a wide margin.

The measure itself is checked on a face-sized ellipse against what its
derivation says (1 up to the tolerance, chance past sqrt(2) times it); the
pipeline on the bundled capture with cameras moved and rolled here, and,
where the development captures are present, on every capture with its own
camera and with the others'.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from facerelight.acquisition.pipeline import acquire
from facerelight.acquisition.registration import (
    REFUSE,
    WARN,
    RegistrationWarning,
    measure_registration,
    occluding_outline,
)
from facerelight.camera import Camera
from facerelight.data import sample_capture_dir, sample_face_dir, sample_inputs
from facerelight.errors import InputError
from facerelight.io.images import read_linear
from facerelight.mesh import Mesh
from facerelight.rendering.renderer import Renderer
from hostile import CliResult, assert_clean_error, cli, snapshot

CAP = sample_capture_dir()
OBJ = sample_face_dir() / "james.obj"
# The development captures (data/README.md there): used where present.
DEV_DATA = Path(
    os.environ.get(
        "FACERELIGHT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"
    )
)
CAPTURES = ("james_flash", "james_turned", "james_shiny")

# --- The measure, on a face-sized ellipse ----------------------------------------------------

_H = _W = 512
_YY, _XX = np.mgrid[:_H, :_W].astype(np.float64)


def _ellipse(dx: float = 0.0, dy: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """A face-sized ellipse (220 x 290 px) centred in a 512 x 512 image."""
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    x, y = _XX - 256 - dx, _YY - 256 - dy
    u, v = x * c + y * s, -x * s + y * c
    return np.asarray((u / 110) ** 2 + (v / 145) ** 2 <= 1)


def _face_photo(noise: float = 0.0) -> np.ndarray:
    """The ellipse lit on a dark room, with eyes and a mouth of its own."""
    photo = np.where(_ellipse()[..., None], 0.3, 0.01) * np.ones(3)
    for ex in (215, 297):
        photo[(_XX - ex) ** 2 / 400 + (_YY - 230) ** 2 / 100 <= 1] = 0.02
    photo[(_XX - 256) ** 2 / 1600 + (_YY - 330) ** 2 / 64 <= 1] = 0.08
    if noise:
        photo *= 1 + noise * np.random.default_rng(0).standard_normal(photo.shape)
    return np.maximum(photo, 0).astype(np.float32)


def _refused(res: CliResult, *names: str) -> str:
    """:func:`assert_clean_error` past acquire's progress lines."""
    rest = [ln for ln in res.lines if not (ln == "acquiring" or ln.startswith("  "))]
    return assert_clean_error(replace(res, stderr="\n".join(rest)), *names)


def _tolerance() -> float:
    return measure_registration(_face_photo(), _ellipse()).tolerance_px


@pytest.mark.parametrize("noise", [0.0, 0.05])
@pytest.mark.parametrize("direction_deg", [0, 90, 45, 210])
def test_an_ellipse_scores_1_within_the_tolerance_and_chance_past_sqrt2_times_it(
    noise: float, direction_deg: float
) -> None:
    photo, r = _face_photo(noise), _tolerance()
    a = math.radians(direction_deg)

    def score(d: float) -> float:
        reg = measure_registration(photo, _ellipse(d * math.cos(a), d * math.sin(a)))
        assert reg.score is not None
        return reg.score

    assert score(0.0) > 0.95
    assert score(0.8 * r) > 0.9
    # The half of the outline facing the shift is off its edge by d cos(45)
    # or more: none of it within r once d > sqrt(2) r (the module's derivation).
    assert score(1.6 * r) < REFUSE
    assert score(3 * r) < REFUSE
    assert score(0.2 * math.sqrt(_ellipse().sum())) < REFUSE


def test_a_rolled_ellipse_is_refused_once_its_outline_moves_past_the_tolerance() -> None:
    photo = _face_photo()
    scores = {deg: measure_registration(photo, _ellipse(roll_deg=deg)).score for deg in (2, 20)}
    # Turning an ellipse of semi-axes a > b by phi moves its outline across
    # itself by up to (a - b) phi: 1.2 px at 2 degrees, within the tolerance
    # (3.4 px here); 12 px at 20 degrees, past sqrt(2) times it.
    assert scores[2] is not None and scores[2] > 0.9
    assert scores[20] is not None and scores[20] < REFUSE


def test_a_photo_without_edges_is_not_measured() -> None:
    # A clipped, black or flat photo: acquisition's own refusals name what is wrong.
    for value, note in ((0.0, "black or clipped"), (1.0, "black or clipped"), (0.3, "no edges")):
        reg = measure_registration(np.full((_H, _W, 3), value, np.float32), _ellipse())
        assert reg.score is None and reg.verdict == "not measured"
        assert note in reg.note


# --- The pipeline, on the bundled capture -----------------------------------------------------


@pytest.fixture(scope="module")
def sample() -> tuple[Camera, float]:
    """The sample's camera and the face's size L there (px)."""
    cam = Camera.load(CAP / "camera.json")
    g = Renderer(size=cam.size).gbuffer(Mesh.load(OBJ), cam)
    return cam, math.sqrt(float(g.coverage.sum()))


def _moved(cam: Camera, dx: float = 0.0, dy: float = 0.0) -> Camera:
    """The camera with its image moved by (dx, dy) px (its principal point)."""
    K = cam.K.copy()
    K[0, 2] += dx
    K[1, 2] += dy
    return Camera(K=K, R=cam.R, t=cam.t, width=cam.width, height=cam.height)


def _rolled(cam: Camera, degrees: float) -> Camera:
    """The camera turned about its optical axis: the photo rotated in its plane."""
    a = math.radians(degrees)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    return Camera(K=cam.K, R=Rz @ cam.R, t=Rz @ cam.t, width=cam.width, height=cam.height)


def test_the_sample_with_its_own_camera_passes_with_a_wide_margin() -> None:
    a = acquire(**sample_inputs())
    reg = a.report["registration"]
    assert reg["verdict"] == "good" and reg["score"] >= WARN + 0.4, reg
    assert "warning" not in reg


@pytest.mark.parametrize(
    "how", ["moved 5% of the face right", "moved 5% of the face left", "rolled 10 deg"]
)
def test_a_moved_or_rolled_camera_is_refused_naming_photo_and_camera(
    tmp_path: Path, sample: tuple[Camera, float], how: str
) -> None:
    cam, size = sample
    bad = {
        "moved 5% of the face right": _moved(cam, dx=0.05 * size),
        "moved 5% of the face left": _moved(cam, dx=-0.05 * size),
        "rolled 10 deg": _rolled(cam, 10.0),
    }[how]
    camera = tmp_path / "camera.json"
    bad.save(camera)
    before = snapshot(tmp_path)
    out = tmp_path / "asset"
    res = cli(
        "acquire", "--mesh", OBJ, "--photo", CAP / "flash.png", "--camera", camera,
        "--probe", CAP / "probe.png", "--mask", CAP / "skin_mask.png", "-o", out,
    )  # fmt: skip
    line = _refused(
        res,
        f"photo: {CAP / 'flash.png'} does not line up",
        f"camera {camera}",
        "registration score",
        f"under {REFUSE}",
        "check that the camera is this photo's",
    )
    assert line.startswith("facerelight acquire: error: ")
    assert snapshot(tmp_path) == before and not out.exists()


def test_a_roughly_registered_camera_warns_once_and_the_asset_notes_it(
    tmp_path: Path, sample: tuple[Camera, float]
) -> None:
    cam, _ = sample
    # A roll of 4.5 degrees moves the outline's far ends by about 1.5 times
    # the tolerance: part of it still on the photo's edges, part off.
    camera = tmp_path / "camera.json"
    _rolled(cam, 4.5).save(camera)
    out = tmp_path / "asset"
    res = cli(
        "acquire", "--mesh", OBJ, "--photo", CAP / "flash.png", "--camera", camera,
        "--probe", CAP / "probe.png", "--mask", CAP / "skin_mask.png", "-o", out,
    )  # fmt: skip
    assert res.rc == 0, res.stderr
    assert "Traceback" not in res.stderr
    said = [ln for ln in res.lines if "warning" in ln.lower()]
    assert len(said) == 1, res.stderr
    assert said[0].startswith("facerelight acquire: warning: photo: "), said
    assert "lines up only roughly" in said[0] and str(camera) in said[0]
    params = json.loads((out / "params.json").read_text())
    reg = params["acquisition"]["registration"]
    assert REFUSE <= reg["score"] < WARN and reg["verdict"] == "rough", reg
    assert reg["warning"] in said[0]


def test_a_rough_registration_is_a_registration_warning_in_python(
    sample: tuple[Camera, float],
) -> None:
    cam, _ = sample
    inputs = {**sample_inputs(), "camera": _rolled(cam, 4.5)}
    with pytest.warns(RegistrationWarning, match="lines up only roughly"):
        a = acquire(**inputs)
    assert a.report["registration"]["verdict"] == "rough"


def test_a_wrong_registration_is_an_input_error_in_python(sample: tuple[Camera, float]) -> None:
    cam, size = sample
    inputs = {**sample_inputs(), "camera": _moved(cam, dy=-0.1 * size)}
    with pytest.raises(InputError, match="does not line up with the mesh seen by the camera"):
        acquire(**inputs)


# --- Every development capture, with its own camera and with the others' ---------------------


def _dev_capture(name: str) -> Path:
    folder = DEV_DATA / name
    if not (folder / "flash.png").is_file():
        pytest.skip(f"the development captures are not at {DEV_DATA} (FACERELIGHT_SHARED_DATA)")
    return folder


@pytest.mark.parametrize("camera_of", CAPTURES)
@pytest.mark.parametrize("photo_of", CAPTURES)
def test_every_capture_passes_with_its_own_camera_and_fails_with_another_pose(
    photo_of: str, camera_of: str
) -> None:
    photo_dir, camera_dir = _dev_capture(photo_of), _dev_capture(camera_of)
    mesh = Mesh.load(DEV_DATA / "james" / "james.obj")
    cam = Camera.load(camera_dir / "camera.json")
    own = Camera.load(photo_dir / "camera.json")
    g = Renderer(size=cam.size).gbuffer(mesh, cam)
    reg = measure_registration(
        read_linear(photo_dir / "flash.png"),
        g.coverage,
        occluding_outline(g.coverage, g.normal, g.position, cam.centre),
    )
    assert reg.score is not None
    # james_flash and james_shiny share one camera: their pairs are registered.
    if np.allclose(cam.K, own.K) and np.allclose(cam.R, own.R) and np.allclose(cam.t, own.t):
        assert reg.score >= WARN + 0.4, reg
    else:
        assert reg.score < REFUSE, reg


def test_the_turned_photo_with_the_frontal_camera_is_refused(tmp_path: Path) -> None:
    turned, frontal = _dev_capture("james_turned"), _dev_capture("james_flash")
    out = tmp_path / "asset"
    res = cli(
        "acquire", "--mesh", DEV_DATA / "james" / "james.obj",
        "--photo", turned / "flash.png", "--camera", frontal / "camera.json",
        "--probe", turned / "probe.png", "--mask", turned / "skin_mask.png", "-o", out,
    )  # fmt: skip
    _refused(
        res,
        f"photo: {turned / 'flash.png'} does not line up",
        f"camera {frontal / 'camera.json'}",
    )
    assert not out.exists()
