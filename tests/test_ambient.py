"""The ambient light of an acquisition: the probe's reading against the rooms
the development captures were photographed in (``data/README.md``), the
ambient scale k's range (``AcquireOptions.ambient_bounds``, ``acquire
--ambient-bounds``), the report's flag of a k that ends on a bound, and the
fit there."""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from facerelight.acquisition.model_choice import AMBIENT_BOUNDS, fit_roughness
from facerelight.acquisition.pipeline import (
    AcquireOptions,
    Acquisition,
    acquire,
    acquire_sample,
    ambient_on_bound,
)
from facerelight.acquisition.probe import ProbeWarning, analyse_probe
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.errors import InputError
from facerelight.io.images import read_linear, read_mask
from hostile import CliResult, assert_clean_error, cli, snapshot

CAP = sample_capture_dir()
FACE = sample_face_dir()
DEV_DATA = Path(
    os.environ.get(
        "FACERELIGHT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"
    )
)
# The room each capture was photographed in: its radiance in flash units, RGB
# (data/README.md). A surface open to the room receives pi times it.
ROOM_RADIANCE = {
    "james_flash": (0.00227, 0.00250, 0.00295),
    "james_turned": (0.00295, 0.00318, 0.00409),
    "james_shiny": (0.00227, 0.00250, 0.00295),
}


def _dev_capture(name: str) -> Path:
    folder = DEV_DATA / name
    if not (folder / "flash.png").is_file():
        pytest.skip(f"the development captures are not at {DEV_DATA} (FACERELIGHT_SHARED_DATA)")
    return folder


def _probe(folder: Path):
    camera = json.loads((folder / "camera.json").read_text())
    return analyse_probe(read_linear(folder / "probe.png", "probe"), camera_R=camera["R"])


# --- The probe against the rooms --------------------------------------------------------------


def test_the_probe_reads_the_rooms_hue_and_their_ratio_within_its_uncertainty() -> None:
    """The ball and the exposure are the same in every capture, the rooms not:
    the probe's ambient of one capture over another's, channel by channel, is
    the rooms' ratio, and each probe's hue (channel over channel) its room's,
    within the uncertainties the probes state (the ball's reflectance and the
    exposure, which the probe cannot resolve, cancel in both)."""
    turned, frontal = _probe(_dev_capture("james_turned")), _probe(_dev_capture("james_flash"))
    a_t, a_f = np.asarray(turned.ambient_rgb), np.asarray(frontal.ambient_rgb)
    u_t, u_f = np.asarray(turned.ambient_uncertainty), np.asarray(frontal.ambient_uncertainty)
    room_t = np.asarray(ROOM_RADIANCE["james_turned"])
    room_f = np.asarray(ROOM_RADIANCE["james_flash"])
    # Not vacuous: a few per cent, 8-bit rounding at these levels.
    assert np.all(u_t < 0.06) and np.all(u_f < 0.06), (u_t, u_f)
    ratio = (a_t / a_f) / (room_t / room_f)
    assert np.all(np.abs(ratio - 1.0) <= u_t + u_f), (ratio, u_t + u_f)
    for a, u, room in ((a_t, u_t, room_t), (a_f, u_f, room_f)):
        for i, j in ((0, 1), (2, 1), (0, 2)):
            hue = (a[i] / a[j]) / (room[i] / room[j])
            assert abs(hue - 1.0) <= u[i] + u[j], (i, j, hue, u)


def _skin_occlusion(a: Acquisition, folder: Path) -> float:
    """The mean cosine-weighted share of the room the skin pixels see (the
    asset's ambient occlusion, baked in its uv space: the photo's)."""
    occ = a.face.occlusion()[..., 3]
    skin = read_mask(folder / "skin_mask.png") & a.coverage
    ys, xs = np.nonzero(skin)
    size = occ.shape[0]
    cam = a.face.camera
    rows = np.clip(((ys + 0.5) / cam.height * size).astype(int), 0, size - 1)
    cols = np.clip(((xs + 0.5) / cam.width * size).astype(int), 0, size - 1)
    return float(occ[rows, cols].mean())


# The mirror ball's reflectance: rough aluminium (data/README.md), whose
# normal-incidence reflectance from its optical constants is 0.91 to 0.93
# across the visible (Rakic 1995). The probe cannot resolve it.
BALL_REFLECTANCE = 0.92
BALL_REFLECTANCE_SPREAD = 0.015


def _render_radiance(folder: Path) -> np.ndarray:
    """The room's radiance in the photographs' units: the render's ambient
    constant (truth.json)."""
    truth = json.loads((folder / "truth.json").read_text())
    found = re.search(r"ambient constant \[([^\]]+)\]", truth["renderer"])
    assert found, truth["renderer"]
    return np.array([float(v) for v in found.group(1).split(",")])


@pytest.mark.parametrize("capture", sorted(ROOM_RADIANCE))
def test_the_asset_ambient_against_the_room_it_was_photographed_in(capture: str) -> None:
    """k times the probe's ambient against the room's irradiance on the skin
    (pi times the README's radiance, times the share of the room the skin
    sees), within the probe's stated uncertainty.

    The k that makes them equal is the truth's: room / probe. Its channels
    agree (the probe reads the room's hue), and it is what the ball and the
    exposure make it, pi / (the ball's reflectance x the photographs' units
    per flash unit), which the probe cannot resolve (its reading is in its
    photograph's units). The flash photo does not give that k either: the
    fit ends on its upper bound, flagged, and the asset's ambient is the
    bound's, above the room's by more than the probe's uncertainty (what the
    extra ambient absorbs: docs/method.md, benches/results/ambient.md)."""
    folder = _dev_capture(capture)
    scan = DEV_DATA / "james"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProbeWarning)
        a = acquire(
            scan / "james.obj",
            folder / "flash.png",
            folder / "camera.json",
            folder / "probe.png",
            mask=folder / "skin_mask.png",
            landmarks=scan / "james.ljson",
        )
    radiance = np.asarray(ROOM_RADIANCE[capture])
    share = _skin_occlusion(a, folder)
    room = math.pi * radiance * share
    probe = np.asarray(a.report["probe"]["ambient_rgb"])
    u = np.asarray(a.report["probe"]["ambient_uncertainty"])
    k_truth = room / probe
    # One k for the three channels: the probe reads the room's hue.
    for i, j in ((0, 1), (2, 1), (0, 2)):
        assert abs(k_truth[i] / k_truth[j] - 1.0) <= u[i] + u[j], (i, j, k_truth, u)
    # ... and the room's level, in its photograph's units.
    units = _render_radiance(folder) / radiance
    assert np.ptp(units) <= 0.01 * units.mean(), units  # one scale: the README's units
    expected = math.pi * share / (BALL_REFLECTANCE * units)
    assert np.all(
        np.abs(k_truth / expected - 1.0) <= u + BALL_REFLECTANCE_SPREAD / BALL_REFLECTANCE
    ), (k_truth, expected, u)
    # The asset's ambient is k times the probe's: k / k_truth times the room's.
    fit = a.report["fit"]
    assert np.array_equal(a.face.ambient_rgb, fit["ambient_scale"] * probe)
    over = a.face.ambient_rgb / room
    assert np.allclose(over, fit["ambient_scale"] / k_truth, rtol=1e-12)
    # The flash photo asks for ever more ambient: k ends on its upper bound,
    # flagged, where the ambient is more than the probe's uncertainty above the room's.
    assert fit["ambient_scale_on_bound"] == "upper", fit
    assert np.all(over - 1.0 > u), (over, u)


# --- The flag of a k on its bound, and the fit there --------------------------------------


def test_ambient_on_bound_names_the_bound_a_fitted_k_ended_on() -> None:
    assert ambient_on_bound(1.25, (0.8, 1.25)) == "upper"
    assert ambient_on_bound(0.8, (0.8, 1.25)) == "lower"
    assert ambient_on_bound(1.0, (0.8, 1.25)) is None
    assert ambient_on_bound(1.25 - 1e-3, (0.8, 1.25)) is None
    # Not fitted: a range of one value, or no ambient on the probe.
    assert ambient_on_bound(1.0, (1.0, 1.0)) is None
    assert ambient_on_bound(1.25, (0.8, 1.25), fitted=False) is None


@pytest.fixture(scope="module")
def sample() -> tuple[Acquisition, list[str]]:
    notes: list[str] = []
    a = acquire_sample(progress=lambda stage, _s, note: notes.append(f"{stage}: {note}"))
    return a, notes


def test_the_sample_fit_ends_on_the_upper_bound_and_says_so(sample) -> None:
    """On the sample k ends on AMBIENT_BOUNDS' upper end (the flash photo keeps
    asking for more ambient): the report flags it and the fit's progress line
    (what ``acquire`` prints) says it; the asset's ambient is k times the probe's."""
    a, notes = sample
    fit = a.report["fit"]
    assert fit["ambient_bounds"] == list(AMBIENT_BOUNDS)
    assert fit["ambient_scale"] == AMBIENT_BOUNDS[1]
    assert fit["ambient_scale_on_bound"] == "upper"
    line = next(n for n in notes if n.startswith("fit: "))
    assert f"ambient x{AMBIENT_BOUNDS[1]:.2f} (on its upper bound)" in line, line
    probe = np.asarray(a.report["probe"]["ambient_rgb"])
    assert np.array_equal(a.face.ambient_rgb, fit["ambient_scale"] * probe)
    assert a.face.params()["acquisition"]["fit"]["ambient_scale_on_bound"] == "upper"


def test_a_k_on_its_bound_gets_the_fit_that_holds_k_there(sample) -> None:
    """Where the loss pushes k past a bound, the other parameters are fitted
    with k at that bound, as if it were held there: the roughness search's
    fit in [0.8, 1.25], which ends at 1.25, is the one with k = 1.25 fixed
    (a step solved for all five, then clipped, would leave the others where
    a moving k wanted them)."""
    a, _ = sample
    fs = a.fit_samples
    assert fs is not None
    lo, hi = AMBIENT_BOUNDS
    bounded = fit_roughness(fs, "burley", k_bounds=(lo, hi))
    held = fit_roughness(fs, "burley", k_bounds=(hi, hi))
    assert bounded.theta[4] == hi
    assert bounded.alpha == pytest.approx(held.alpha, rel=1e-6)
    assert np.allclose(bounded.theta, held.theta, rtol=1e-5, atol=1e-7), (bounded.theta, held.theta)
    assert bounded.loss == pytest.approx(held.loss, rel=1e-9)


@pytest.mark.parametrize("model", ["phong", "auto"])
@pytest.mark.parametrize(
    ("bounds", "k", "flag"),
    [((0.9, 1.1), 1.1, "upper"), ((1.0, 1.0), 1.0, None), ((40.0, 50.0), 40.0, "lower")],
)
def test_ambient_bounds_are_applied_on_both_fits(
    model: str, bounds: tuple[float, float], k: float, flag: str | None
) -> None:
    """AcquireOptions.ambient_bounds holds k on the Phong fit and on the
    microfacet one; low == high holds k there exactly (not flagged: not
    fitted); a range above what the photo wants ends on its lower bound."""
    a = acquire_sample(AcquireOptions(ambient_bounds=bounds, specular_model=model))
    fit = a.report["fit"]
    assert fit["ambient_bounds"] == list(bounds)
    assert fit["ambient_scale"] == k
    assert fit["ambient_scale_on_bound"] == flag
    assert np.array_equal(a.face.ambient_rgb, k * np.asarray(a.report["probe"]["ambient_rgb"]))


@pytest.mark.parametrize(
    "bounds",
    [
        (2.0, 1.0),
        (-0.5, 1.0),
        (math.nan, 1.0),
        (1.0, math.inf),
        (1.0,),
        (1, 2, 3),
        None,
        ("1", "2"),
    ],
)
def test_bad_ambient_bounds_are_refused_naming_them(bounds: object) -> None:
    with pytest.raises(InputError, match="ambient_bounds"):
        AcquireOptions(ambient_bounds=bounds)  # type: ignore[arg-type]


def test_ambient_bounds_of_one_value_and_of_integers_are_taken() -> None:
    assert AcquireOptions(ambient_bounds=(1.0, 1.0)).ambient_bounds == (1.0, 1.0)
    assert AcquireOptions(ambient_bounds=(0, 2)).ambient_bounds == (0.0, 2.0)


# --- acquire --ambient-bounds --------------------------------------------------------------


def _acquire_args(out: Path, *extra: str) -> list[str]:
    return [
        "acquire",
        "--mesh", str(FACE / "james.obj"),
        "--photo", str(CAP / "flash.png"),
        "--camera", str(CAP / "camera.json"),
        "--probe", str(CAP / "probe.png"),
        "--mask", str(CAP / "skin_mask.png"),
        "-o", str(out),
        *extra,
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("2,1", "0 <= LO <= HI"),
        ("-1,1", "0 <= LO <= HI"),
        ("nan,1", "finite"),
        ("1,inf", "finite"),
        ("1", "LO,HI"),
        ("1,2,3", "LO,HI"),
        ("low,high", "LO,HI"),
    ],
)
def test_bad_ambient_bounds_flag_is_refused_before_any_work(
    tmp_path: Path, value: str, expected: str
) -> None:
    out = tmp_path / "asset"
    before = snapshot(tmp_path)
    res = cli(*_acquire_args(out, f"--ambient-bounds={value}"))
    assert_clean_error(res, "facerelight acquire: error:", "--ambient-bounds", expected, value)
    assert snapshot(tmp_path) == before


def _fit_line(res: CliResult) -> str:
    return next(ln for ln in res.lines if ln.lstrip().startswith("fit "))


@pytest.mark.parametrize(
    ("value", "k", "flag", "said"),
    [
        ("1,1", 1.0, None, "ambient x1.00, "),
        ("0.9,1.1", 1.1, "upper", "ambient x1.10 (on its upper bound)"),
    ],
)
def test_ambient_bounds_flag_is_applied(
    tmp_path: Path, value: str, k: float, flag: str | None, said: str
) -> None:
    """--ambient-bounds sets k's range (LO = HI holds k there); the asset keeps
    the range, k and whether it ended on a bound, and acquire's fit line says so."""
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, "--ambient-bounds", value))
    assert res.rc == 0, res.stderr
    assert said in _fit_line(res), _fit_line(res)
    params = json.loads((out / "params.json").read_text())
    fit = params["acquisition"]["fit"]
    lo, hi = (float(v) for v in value.split(","))
    assert fit["ambient_bounds"] == [lo, hi]
    assert fit["ambient_scale"] == k
    assert fit["ambient_scale_on_bound"] == flag
    probe = np.asarray(params["acquisition"]["probe"]["ambient_rgb"])
    assert np.allclose(params["ambient_rgb"], k * probe, rtol=1e-12, atol=0)
