"""Hostile JSON inputs: lights files, cameras, an asset's params.json and the
point pairs of ``calibrate`` are checked by strict schemas.

The CLI cases run ``facerelight`` in a subprocess (tests/hostile.py) and check
exit 2, one line naming the file and the bad key, no traceback, nothing
written. The API cases check the same refusals in-process, that every valid
file still loads to the same values, and a hypothesis fuzz feeds random JSON
and mutated valid documents to each loader: it loads or raises our error
naming the file, never anything else.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import facerelight as fr
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.errors import AssetError, InputError
from facerelight.io._schemas import MAX_BYTES, MAX_DEPTH, load_pairs, read_json
from facerelight.io.asset import RelightableFace
from facerelight.io.landmarks import _ALIASES, Landmarks
from facerelight.lights import Light, Material, load_lights
from hostile import assert_clean_error, cli, snapshot

CAP = sample_capture_dir()
GOOD_LIGHTS = CAP / "lights" / "side30.json"


def _camera_doc() -> dict[str, Any]:
    return json.loads((CAP / "camera.json").read_text())


def _lights_doc() -> dict[str, Any]:
    return {
        "lights": [
            {"position": [0.0, 0.0, 1000.0], "color": [1, 1, 1], "power": 1.0},
            {"direction": [0.0, -1.0, 0.3], "power": 0.5, "casts_shadow": False},
            {"position": [300.0, 0.0, 800.0], "color": [1.0, 0.9, 0.8], "power": 2},
        ],
        "ambient": [0.01, 0.01, 0.01],
    }


def _pairs_doc() -> dict[str, Any]:
    cam = fr.Camera.load(CAP / "camera.json")
    rng = np.random.default_rng(1)
    pts = rng.uniform(-60.0, 60.0, (12, 3))
    return {"points_3d": pts.tolist(), "points_2d": cam.project(pts).tolist()}


def _tiny_face() -> RelightableFace:
    pos = np.array([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], np.float32)
    mesh = fr.Mesh(pos, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)).with_uvs(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    )
    return RelightableFace(
        mesh=mesh,
        detail=np.ones((4, 4, 3), np.float32),
        material=Material.skin((0.43, 0.27, 0.13), 0.15, 10.4),
        flash_position=np.array([0.0, 50.0, 2500.0]),
        flash_direction=np.array([0.0, 0.02, 1.0]),
        flash_rgb=np.array([1.0, 0.94, 0.87]),
        ambient_rgb=np.array([0.035, 0.04, 0.046]),
        camera=fr.Camera.load(CAP / "camera.json"),
        eyes=[[-46.3, 10.5, 5.6], [19.8, 9.5, -1.5]],
        extra={"acquisition": {"fit": {"loss_luv": 0.5, "converged": True}, "eyes": "landmarks"}},
        attenuation_distance=2504.7,
    )


@pytest.fixture(scope="module")
def asset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _tiny_face().save(tmp_path_factory.mktemp("asset") / "face")


def _params(asset: Path) -> dict[str, Any]:
    return json.loads((asset / "params.json").read_text())


# -- bad documents -----------------------------------------------------------
# Each: (kind, how to damage the valid document or the bytes to write, names
# the error line must hold besides the file).

Damage = Callable[[dict[str, Any]], Any]


def _set(path: str, value: Any) -> Damage:
    """Sets doc[a][b]... (dotted, integers as list indices) to value."""

    def damage(doc: dict[str, Any]) -> dict[str, Any]:
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        d: Any = doc
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
        return doc

    return damage


def _rename(path: str, new: str) -> Damage:
    def damage(doc: dict[str, Any]) -> dict[str, Any]:
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        d: Any = doc
        for k in keys[:-1]:
            d = d[k]
        d[new] = d.pop(keys[-1])
        return doc

    return damage


def _text(text: str) -> Damage:
    return lambda doc: text


def _bytes(data: bytes) -> Damage:
    return lambda doc: data


NAN = float("nan")
BINARY = bytes(range(256)) * 4  # not UTF-8
DEEP = "[" * 100_000 + "]" * 100_000
FOLDER = "<folder>"
# int() refuses more than 4300 digits with a ValueError of its own.
BIG_INT = '{"lights": [{"direction": [0, 0, 1], "power": 1' + "0" * 5000 + "}]}"
# Every item bad: validation stops at the first (not 300,000 errors, gigabytes).
MANY_BAD = '{"lights": [' + ",".join(["[]"] * 300_000) + "]}"

CLI_CASES: list[tuple[str, str, Damage, tuple[str, ...]]] = [
    # lights files (render ASSET --lights BAD)
    ("lights", "misspelt_top_key", _rename("ambient", "ambiant"), ("ambiant", "'ambient'")),
    ("lights", "casts_shadow_string", _set("lights.1.casts_shadow", "no"), ("casts_shadow",)),
    ("lights", "power_string", _set("lights.2.power", "1.0"), ("lights[2].power", '"1.0"')),
    ("lights", "power_nan", _set("lights.0.power", NAN), ("lights[0].power", "NaN")),
    ("lights", "power_bool", _set("lights.0.power", True), ("lights[0].power", "true")),
    ("lights", "colour_misspelt", _rename("lights.0.color", "colour"), ("'color'",)),
    ("lights", "position_short", _set("lights.0.position", [1, 2]), ("lights[0].position",)),
    ("lights", "lights_not_list", _set("lights", {"position": [0, 0, 1]}), ("lights",)),
    ("lights", "binary", _bytes(BINARY), ("binary",)),
    ("lights", "nested_100000", _text(DEEP), ("nested",)),
    ("lights", "empty", _text(""), ("not valid JSON",)),
    ("lights", "truncated", lambda d: json.dumps(d)[:40], ("not valid JSON",)),
    ("lights", "too_large", lambda d: {**d, "pad": " " * (2 << 20)}, ("MiB",)),
    ("lights", "folder", lambda d: FOLDER, ("folder",)),
    ("lights", "int_5000_digits", _text(BIG_INT), ("lights[0].power", "too large")),
    ("lights", "duplicate_key", _text('{"lights": [], "lights": []}'), ("'lights'", "twice")),
    ("lights", "top_level_list", lambda d: [d], ("expected an object",)),
    # cameras (render ASSET --lights GOOD --camera BAD)
    ("camera", "K_strings", _set("K.0.0", "3660.97"), ("K[0][0]", "number")),
    ("camera", "t_strings", _set("t", ["0", "0", "0"]), ("t[0]",)),
    ("camera", "size_floats", _set("image_size", [512.0, 512.0]), ("image_size[0]", "integer")),
    ("camera", "size_bools", _set("image_size", [True, True]), ("image_size[0]", "true")),
    ("camera", "dist_coeffs", _set("dist_coeffs", [0.1, 0, 0, 0, 0]), ("dist_coeffs", "undistort")),
    ("camera", "reflection", _set("R", [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]), ("reflection",)),
    ("camera", "unknown_key", _rename("K", "k"), ("'k'", "'K'")),
    ("camera", "t_infinity", _set("t.2", float("inf")), ("t[2]", "Infinity")),
    ("camera", "binary", _bytes(BINARY), ("binary",)),
    ("camera", "folder", lambda d: FOLDER, ("folder",)),
    ("camera", "lone_surrogate", lambda d: {**d, "\ud800": 1}, ("surrogate", "\\ud800")),
    # calibration pairs (calibrate --pairs BAD --size 512x512 -o OUT)
    ("pairs", "binary", _bytes(BINARY), ("binary",)),
    ("pairs", "nested_100000", _text(DEEP), ("nested",)),
    ("pairs", "strings", _set("points_3d.3.1", "12.5"), ("points_3d[3][1]",)),
    ("pairs", "unequal", lambda d: {**d, "points_2d": d["points_2d"][:-1]}, ("points_2d",)),
    ("pairs", "unknown_key", _rename("points_3d", "point_3d"), ("'points_3d'",)),
    ("pairs", "nan", _set("points_2d.0.0", NAN), ("points_2d[0][0]", "NaN")),
    ("pairs", "folder", lambda d: FOLDER, ("folder",)),
    # an asset's params.json (render BAD_ASSET --lights GOOD)
    ("params", "flash_power_nan", _set("flash.power", NAN), ("flash.power", "NaN")),
    ("params", "flash_power_2", _set("flash.power", 2.0), ("flash.power",)),
    ("params", "shininess_string", _set("material.shininess", "10"), ("material.shininess",)),
    ("params", "unknown_key", _rename("flash", "flsh"), ("'flsh'", "'flash'")),
    ("params", "size_floats", _set("camera.image_size", [512.5, 512]), ("camera.image_size[0]",)),
    ("params", "eye_short", _set("eyes", [[1.0, 2.0]]), ("eyes[0]",)),
    ("params", "version_true", _set("format_version", True), ("format_version",)),
    ("params", "binary", _bytes(BINARY), ("binary",)),
    ("params", "nested_100000", _text(DEEP), ("nested",)),
    ("params", "folder", lambda d: FOLDER, ("folder",)),
]


def _write(path: Path, content: Any) -> None:
    if content == FOLDER:
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content)
    else:
        path.write_text(json.dumps(content))


@pytest.mark.parametrize(
    "kind,damage,names",
    [(kind, damage, names) for kind, _, damage, names in CLI_CASES],
    ids=[f"{kind}-{name}" for kind, name, _, _ in CLI_CASES],
)
def test_cli_refuses_bad_json(
    kind: str, damage: Damage, names: tuple[str, ...], asset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out.png"
    if kind == "params":
        bad_asset = tmp_path / "bad_asset"
        shutil.copytree(asset, bad_asset)
        bad = bad_asset / "params.json"
        doc = damage(_params(asset))
        bad.unlink()
        _write(bad, doc)
        args: list[Any] = ["render", bad_asset, "--lights", GOOD_LIGHTS, "-o", out]
    else:
        base = {"lights": _lights_doc, "camera": _camera_doc, "pairs": _pairs_doc}[kind]()
        bad = tmp_path / f"bad_{kind}.json"
        _write(bad, damage(base))
        args = {
            "lights": ["render", asset, "--lights", bad, "-o", out],
            "camera": ["render", asset, "--lights", GOOD_LIGHTS, "--camera", bad, "-o", out],
            "pairs": ["calibrate", "--pairs", bad, "--size", "512x512", "-o", tmp_path / "o.json"],
        }[kind]
    before = snapshot(tmp_path)
    res = cli(*args)
    assert_clean_error(res, bad.name, *names)
    assert snapshot(tmp_path) == before  # nothing written, nothing changed
    assert res.max_rss_mb < 1024


FACE_DIR = sample_face_dir()


def _ljson_doc() -> dict[str, Any]:
    return json.loads((FACE_DIR / "james.ljson").read_text())


@pytest.mark.parametrize(
    "damage,names",
    [
        (_bytes(BINARY), ("binary",)),
        (_text(DEEP), ("nested",)),
        (_set("groups.LJSON.landmarks.points.4", ["1", "2", "3"]), ("points[4][0]",)),
        (lambda d: {"groups": {"LJSON": {"labels": []}}}, ("missing key 'landmarks'",)),
    ],
    ids=["binary", "nested_100000", "point_strings", "no_points"],
)
def test_cli_refuses_bad_landmarks(damage: Damage, names: tuple[str, ...], tmp_path: Path) -> None:
    """acquire --landmarks: menpo's format keeps its other fields, but what
    is read is checked; refused before any acquisition work."""
    bad = tmp_path / "bad.ljson"
    _write(bad, damage(_ljson_doc()))
    out = tmp_path / "asset"
    res = cli(
        "acquire",
        "--mesh",
        FACE_DIR / "james.obj",
        "--photo",
        CAP / "flash.png",
        "--camera",
        CAP / "camera.json",
        "--probe",
        CAP / "probe.png",
        "--landmarks",
        bad,
        "-o",
        out,
    )
    # acquire says "acquiring" first; then the one line of the refusal.
    assert "Traceback" not in res.stderr and res.rc == 2, res.stderr
    assert res.lines[:-1] == ["acquiring"], res.stderr
    for n in ("bad.ljson", *names):
        assert n in res.lines[-1], (n, res.lines[-1])
    assert not out.exists()


def test_bundled_landmarks_load_as_written() -> None:
    marks = Landmarks.load(FACE_DIR / "james.ljson")
    group = _ljson_doc()["groups"]["LJSON"]
    np.testing.assert_array_equal(marks.points, np.asarray(group["landmarks"]["points"]))
    assert {k: v.tolist() for k, v in marks.groups.items()} == {
        _ALIASES.get(x["label"], x["label"]): x["mask"] for x in group["labels"]
    }


@pytest.mark.parametrize(
    "doc,pattern",
    [
        (
            {"landmarks": {"points": [[1, 2, 3], None]}, "labels": [{"label": "x"}]},
            r"labels\[0\]: missing key 'mask'",
        ),
        (
            {"landmarks": {"points": [[1, 2, 3]]}, "labels": [{"label": "x", "mask": [1.0]}]},
            r"mask\[0\]: expected an integer",
        ),
        (
            {"landmarks": {"points": [[1, 2, 3]]}, "labels": [{"label": "x", "mask": [3]}]},
            r"group x refers past",
        ),
        ({"groups": {}}, r"groups: at least 1 items"),
        ({"landmarks": {"points": []}}, r"holds no points"),
    ],
)
def test_landmarks_api_refusals(doc: Any, pattern: str, tmp_path: Path) -> None:
    f = tmp_path / "marks.ljson"
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=pattern) as e:
        Landmarks.load(f)
    assert "marks.ljson" in str(e.value)


def test_cli_many_bad_items_stop_at_the_first(asset: Path, tmp_path: Path) -> None:
    """300,000 bad lights: one error, in bounded memory (collecting every
    item's error took 550 MB and 8 s for this 1 MB file; the 4 MB pairs
    limit would have taken gigabytes)."""
    bad = tmp_path / "many.json"
    bad.write_text(MANY_BAD)
    res = cli("render", asset, "--lights", bad, "-o", tmp_path / "o.png")
    line = assert_clean_error(res, "many.json", "lights[0]", "expected an object")
    assert "more" not in line
    assert res.max_rss_mb < 300, res.max_rss_mb


def test_cli_valid_pairs_still_calibrate(tmp_path: Path) -> None:
    """The schema lets the pairs of a real calibration through, units too."""
    doc = {**_pairs_doc(), "units": "mm"}
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps(doc))
    out = tmp_path / "cam.json"
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert res.rc == 0, res.stderr
    got = fr.Camera.load(out)
    want = fr.Camera.load(CAP / "camera.json")
    pts = np.asarray(doc["points_3d"])
    np.testing.assert_allclose(got.project(pts), want.project(pts), atol=0.05)


# -- the API -----------------------------------------------------------------


def test_bundled_files_load_as_written() -> None:
    """Every bundled lights file and camera loads to exactly the JSON's values."""
    for f in sorted((CAP / "lights").glob("*.json")):
        lights, ambient = load_lights(f)
        raw = json.loads(f.read_text())
        assert ambient is ... and "ambient" not in raw
        want = [
            Light(
                position=tuple(x["position"]),
                direction=tuple(x["direction"]),
                color=tuple(x["color"]),
                power=x["power"],
            )
            for x in raw["lights"]
        ]
        assert lights == want
        assert all(type(v) is float for light in lights for v in (*light.color, light.power))
    cam = fr.Camera.load(CAP / "camera.json")
    raw = _camera_doc()
    assert cam.size == tuple(raw["image_size"])
    for k in ("K", "R", "t"):
        np.testing.assert_array_equal(getattr(cam, k), np.asarray(raw[k], np.float64))


def test_lights_file_values(tmp_path: Path) -> None:
    f = tmp_path / "l.json"
    f.write_text(json.dumps(_lights_doc()))
    lights, ambient = load_lights(f)
    assert ambient == (0.01, 0.01, 0.01)
    assert lights[1] == Light(direction=(0.0, -1.0, 0.3), power=0.5, casts_shadow=False)
    assert lights[2].power == 2.0 and type(lights[2].power) is float
    f.write_text(json.dumps({**_lights_doc(), "ambient": None}))
    assert load_lights(f)[1] is None


def test_saved_asset_loads_identically(asset: Path) -> None:
    want = _tiny_face()
    got = RelightableFace.load(asset)
    assert got.material == want.material
    for k in ("flash_position", "flash_direction", "flash_rgb", "ambient_rgb"):
        np.testing.assert_array_equal(getattr(got, k), getattr(want, k))
    assert got.eyes == want.eyes
    assert got.extra == want.extra
    assert got.attenuation_distance == want.attenuation_distance
    assert got.map_res_deg == 1.0
    np.testing.assert_array_equal(got.camera.K, want.camera.K)
    assert got.camera.size == want.camera.size


def test_older_optional_params_entries(asset: Path, tmp_path: Path) -> None:
    """eyes and reflectance_map as null, files and ambient_rgb of the material
    absent: loaded as before."""
    p = _params(asset)
    p.update(eyes=None, reflectance_map=None)
    del p["files"], p["material"]["ambient_rgb"]
    bad = tmp_path / "a"
    shutil.copytree(asset, bad)
    (bad / "params.json").write_text(json.dumps(p))
    face = RelightableFace.load(bad)
    assert face.eyes == [] and face.material.ambient == face.material.diffuse


@pytest.mark.parametrize(
    "doc,pattern",
    [
        ({"lights": [{"direction": [0, 0, 1], "power": -1}]}, r"lights\[0\]\.power: .*>= 0"),
        ({"lights": [{"direction": [0, 0, 0]}]}, r"lights\[0\]\.direction: must be non-zero"),
        ({"lights": [{"color": [1, 1, 1]}]}, r"lights\[0\]: needs a position"),
        ({"lights": [{"direction": [0, 0, 1], "color": [1, -1, 1]}]}, r"color\[1\]"),
        (
            {"lights": [{"direction": [0, 0, 1], "zzzzz": 1}]},
            r"lights\[0\]: unknown key .zzzzz.; expected one",
        ),
        ({"lights": [{"direction": [0, 0, 1]}] * 9}, r"9 lights; at most 8"),
        ({}, r"missing key 'lights'"),
        ([1, 2], r"expected an object"),
        ('{"lights": [{"direction": [0, 0, 1], "power": 1e400}]}', r"power: .*too large"),
        (
            {"lights": [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]},
            "nested",
        ),
    ],
)
def test_lights_api_refusals(doc: Any, pattern: str, tmp_path: Path) -> None:
    f = tmp_path / "lights_x.json"
    f.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    with pytest.raises(InputError, match=pattern) as e:
        load_lights(f)
    assert "lights_x.json" in str(e.value)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_literals(literal: str, tmp_path: Path) -> None:
    doc = _camera_doc()
    doc["t"][0] = float(literal)
    f = tmp_path / "cam.json"
    f.write_text(json.dumps(doc))  # json writes NaN, Infinity, -Infinity
    assert literal in f.read_text()
    with pytest.raises(InputError, match=rf"cam\.json: t\[0\]: .*got {literal}"):
        fr.Camera.load(f)


def test_camera_from_dict_keeps_python_inputs() -> None:
    """Dicts built in Python (NumPy arrays, tuples) still convert; strings do not."""
    cam = fr.Camera.load(CAP / "camera.json")
    d = {"image_size": (cam.width, np.int64(cam.height)), "K": cam.K, "R": cam.R, "t": cam.t}
    again = fr.Camera.from_dict(d)
    np.testing.assert_array_equal(again.K, cam.K)
    assert again.size == cam.size
    with pytest.raises(InputError, match=r"camera: t\[1\]: expected a number"):
        fr.Camera.from_dict({**d, "t": [0, "1", 2]})
    assert fr.Camera.from_dict({**cam.to_dict(), "dist_coeffs": [0.0] * 5}).size == cam.size


@pytest.mark.parametrize(
    "coeffs,ok",
    [([0.0] * 5, True), ([[0, 0, 0, 0, 0]], True), ([], True), ([[0.1, 0, 0, 0, 0]], False)],
)
def test_dist_coeffs_zero_or_refused(coeffs: Any, ok: bool) -> None:
    """No distortion, as a list or as OpenCV's one row, is accepted; any
    other is refused rather than ignored."""
    d = {**_camera_doc(), "dist_coeffs": coeffs}
    if ok:
        assert fr.Camera.from_dict(d).size == (512, 512)
    else:
        with pytest.raises(InputError, match=r"dist_coeffs: lens distortion .* undistort"):
            fr.Camera.from_dict(d)


def test_reflection_and_non_rotation_messages() -> None:
    flip = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(InputError, match=r"camera\.R: is a reflection \(det -1"):
        fr.Camera(K=np.eye(3), R=flip, t=np.zeros(3), width=4, height=4)
    with pytest.raises(InputError, match=r"\|R\^T R - I\| = 3\.00e\+00"):
        fr.Camera(K=np.eye(3), R=2 * np.eye(3), t=np.zeros(3), width=4, height=4)


@pytest.mark.parametrize("width", [1.5, True, float("nan"), "512"])
def test_camera_size_must_be_whole(width: Any) -> None:
    """int() would truncate 1.5 and make True a 1-pixel image."""
    with pytest.raises(InputError, match="image size must be whole numbers"):
        fr.Camera(K=np.eye(3), R=np.eye(3), t=np.zeros(3), width=width, height=4)


def test_camera_size_whole_numbers_of_any_type() -> None:
    for width in (512, np.int64(512), 512.0):
        cam = fr.Camera(K=np.eye(3), R=np.eye(3), t=np.zeros(3), width=width, height=4)
        assert cam.width == 512 and type(cam.width) is int


def test_light_from_dict_names_what() -> None:
    with pytest.raises(InputError, match=r"spot: casts_shadow: expected true or false"):
        Light.from_dict({"direction": [0, 0, 1], "casts_shadow": 0}, "spot")
    assert Light.from_dict({"direction": (0, 0, 1)}).direction == (0.0, 0.0, 1.0)


def test_size_limit_is_checked_before_parsing(tmp_path: Path) -> None:
    """An oversized file is refused by its size alone: garbage that would not
    even parse gets the size message."""
    f = tmp_path / "huge.json"
    with open(f, "wb") as out:
        out.truncate(MAX_BYTES["camera"] + 1)  # sparse: all NUL bytes
    with pytest.raises(
        InputError, match=r"camera: .*huge\.json is 1\.0 MiB, over the limit of 1 MiB"
    ):
        fr.Camera.load(f)


def test_byte_order_mark_is_allowed(tmp_path: Path) -> None:
    f = tmp_path / "bom.json"
    f.write_bytes(b"\xef\xbb\xbf" + json.dumps(_lights_doc()).encode())
    assert len(load_lights(f)[0]) == 3


def test_nul_bytes_and_missing_files(tmp_path: Path) -> None:
    f = tmp_path / "nul.json"
    f.write_bytes(b'{"lights": []}\x00')
    with pytest.raises(InputError, match="NUL bytes"):
        load_lights(f)
    with pytest.raises(FileNotFoundError, match="lights: no such file"):
        load_lights(tmp_path / "none.json")


def test_depth_limit_below_the_recursion_limit(tmp_path: Path) -> None:
    """Nesting json itself parses (under the recursion limit) is still refused."""
    f = tmp_path / "deep.json"
    f.write_text('{"lights": ' + "[" * (MAX_DEPTH + 5) + "]" * (MAX_DEPTH + 5) + "}")
    with pytest.raises(
        InputError, match=rf"deep\.json: lights\[0\]\[0\]\.\.\.: nested deeper than {MAX_DEPTH}"
    ):
        load_lights(f)


@pytest.mark.parametrize(
    "damage,pattern",
    [
        (_set("files.mesh", "../other.obj"), r"files\.mesh: expected 'mesh\.obj'"),
        (_set("acquisition.fit.loss_luv", NAN), r"acquisition\.fit\.loss_luv: .*NaN"),
        (_set("format_version", "1"), r"format_version '1'"),
        (_set("reflectance_map.res_deg", 0), r"reflectance_map\.res_deg: expected a number > 0"),
        (_set("material", [1, 2, 3]), r"material: expected an object"),
        (lambda p: {k: v for k, v in p.items() if k != "camera"}, r"missing key 'camera'"),
        (_set("camera.convention", 7), r"camera\.convention: expected a string"),
    ],
)
def test_params_api_refusals(damage: Damage, pattern: str, asset: Path, tmp_path: Path) -> None:
    bad = tmp_path / "a"
    shutil.copytree(asset, bad)
    (bad / "params.json").write_text(json.dumps(damage(_params(asset))))
    with pytest.raises(AssetError, match=pattern) as e:
        RelightableFace.load(bad)
    assert "params.json" in str(e.value)


def test_read_json_of_a_folder_is_the_callers_error(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match="is a folder"):
        read_json(tmp_path, "asset", error=AssetError)


# -- fuzz --------------------------------------------------------------------

_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6)
)
_json = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(doc: Any, here: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    found = [here]
    if isinstance(doc, dict):
        for k, v in doc.items():
            found += _paths(v, (*here, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            found += _paths(v, (*here, i))
    return found


@st.composite
def _mutated(draw: st.DrawFn, base: dict[str, Any]) -> Any:
    """A valid document with one to three random changes."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            return doc
        where = draw(st.sampled_from(paths))
        parent: Any = doc
        for k in where[:-1]:
            parent = parent[k]
        key = where[-1]
        op = draw(st.sampled_from(["drop", "rename", "replace", "nan", "string", "wrap"]))
        if op == "drop":
            del parent[key]
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = parent.pop(key)
        elif op == "replace":
            parent[key] = draw(_json)
        elif op == "nan":
            parent[key] = draw(st.sampled_from([NAN, math.inf, -math.inf, 1e308 * 10]))
        elif op == "string":
            parent[key] = json.dumps(parent[key])
        else:
            parent[key] = [parent[key]]
    return doc


@pytest.fixture(scope="module")
def fuzz_dir(asset: Path) -> Path:
    d = Path(tempfile.mkdtemp(prefix="fuzz-", dir=asset.parent))
    shutil.copytree(asset, d / "face")
    return d


def _check_loader(load: Callable[[Path], Any], path: Path, doc: Any, errors: Any) -> None:
    path.write_text(json.dumps(doc))
    try:
        load(path)
    except errors as e:
        assert path.name in str(e), str(e)
        assert "\n" not in str(e)


_FUZZ = settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_FUZZ
@given(doc=_json | _mutated(_lights_doc()))
def test_fuzz_lights(doc: Any, fuzz_dir: Path) -> None:
    _check_loader(load_lights, fuzz_dir / "lights.json", doc, InputError)


@_FUZZ
@given(doc=_json | _mutated(_camera_doc()))
def test_fuzz_camera(doc: Any, fuzz_dir: Path) -> None:
    _check_loader(fr.Camera.load, fuzz_dir / "camera.json", doc, InputError)


@_FUZZ
@given(doc=_json | _mutated(_pairs_doc()))
def test_fuzz_pairs(doc: Any, fuzz_dir: Path) -> None:
    _check_loader(load_pairs, fuzz_dir / "pairs.json", doc, InputError)


@_FUZZ
@given(doc=_json | _mutated(_ljson_doc()))
def test_fuzz_landmarks(doc: Any, fuzz_dir: Path) -> None:
    _check_loader(Landmarks.load, fuzz_dir / "marks.ljson", doc, InputError)


@_FUZZ
@given(data=st.data())
def test_fuzz_params(data: st.DataObject, fuzz_dir: Path, asset: Path) -> None:
    doc = data.draw(_json | _mutated(_params(asset)))
    face = fuzz_dir / "face"
    (face / "params.json").write_text(json.dumps(doc))
    try:
        RelightableFace.load(face)
    except AssetError as e:
        assert "params.json" in str(e), str(e)


@_FUZZ
@given(doc=_json | _mutated(_lights_doc()["lights"][0]) | _mutated(_camera_doc()))
def test_fuzz_from_dict(doc: Any) -> None:
    """The in-memory forms: InputError or a valid object."""
    for convert in (Light.from_dict, fr.Camera.from_dict):
        try:
            convert(doc)
        except InputError as e:
            assert "\n" not in str(e)
