"""Hostile inputs found by trying the merged CLI as a new user would: names
that are not UTF-8, damaged assets, masks and images that do not match, a
closed or full stdout, and the like.

Each case checks what a user sees: the exit status, one line that names the
input, no traceback, and nothing destroyed or half-written.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from facerelight.data import sample_capture_dir
from hostile import assert_clean_error, cli, snapshot, start_cli

CAP = sample_capture_dir()
LIGHTS = CAP / "lights" / "side30.json"


@pytest.fixture(scope="module")
def shared_asset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One acquired asset, for all the tests: copy it before changing it."""
    from facerelight.acquisition.pipeline import acquire_sample

    a = acquire_sample()
    return a.face.save(tmp_path_factory.mktemp("shared") / "face", a.figures)


@pytest.fixture
def asset(shared_asset: Path, tmp_path: Path) -> Path:
    """A private copy of the shared asset."""
    dst = tmp_path / "assets" / "face"
    shutil.copytree(shared_asset, dst)
    return dst


def _not_utf8(folder: Path, stem: bytes, suffix: str) -> str:
    """A path under ``folder`` whose name is not valid UTF-8, as Python holds
    it (the bad byte kept as a surrogate)."""
    return os.fsdecode(os.fsencode(folder) + b"/" + stem + b"\xff" + suffix.encode())


# -- names that are not UTF-8 --------------------------------------------------------------------


def test_an_image_whose_name_is_not_utf8_reads_as_any_other(tmp_path: Path) -> None:
    # OpenCV's imread crashes the interpreter (SIGSEGV) on such a name.
    odd = _not_utf8(tmp_path, b"flash", ".png")
    shutil.copyfile(CAP / "flash.png", odd)
    res = cli("evaluate", odd, CAP / "side30.png")
    assert res.rc == 0, (res.rc, res.stderr)
    same = cli("evaluate", CAP / "flash.png", CAP / "side30.png")
    assert json.loads(res.stdout) == json.loads(same.stdout)


def test_a_corrupt_jpeg_whose_name_is_not_utf8_is_refused(tmp_path: Path) -> None:
    # Its header is sound: only the decoder can tell, so decoding is reached.
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.imread(str(CAP / "flash.png")))
    data = buf.tobytes()
    sos = data.find(b"\xff\xda")
    at = sos + 2 + int.from_bytes(data[sos + 2 : sos + 4], "big") + 200
    odd = _not_utf8(tmp_path, b"garbled", ".jpg")
    Path(odd).write_bytes(data[:at] + bytes(range(1, 255)) * 4 + data[at + 1016 :])
    assert_clean_error(cli("evaluate", odd, CAP / "side30.png"), "pred", "corrupt JPEG")


# -- assets damaged in one file -------------------------------------------------------------------


@pytest.mark.parametrize("command", ["render", "bench"])
def test_a_png_in_place_of_the_detail_exr_is_refused(asset: Path, command: str) -> None:
    # Read by its content, it would give 8-bit sRGB values as multipliers.
    shutil.copyfile(CAP / "flash.png", asset / "detail.exr")
    before = snapshot(asset.parent)
    out = asset.parent.parent / "out.png"
    args = ["-o", out, "--lights", LIGHTS] if command == "render" else ["--frames", "1"]
    assert_clean_error(cli(command, asset, *args), str(asset / "detail.exr"), "not an EXR file")
    assert not out.exists()
    assert snapshot(asset.parent) == before


@pytest.mark.parametrize("name", ["mesh.obj", "detail.exr"])
def test_a_device_or_fifo_in_place_of_an_asset_file_is_named_as_such(
    asset: Path, tmp_path: Path, name: str
) -> None:
    # Was: "asset: ASSET is missing mesh.obj", of a name that is there.
    (asset / name).unlink()
    if name == "mesh.obj":
        (asset / name).symlink_to("/dev/zero")
    else:
        os.mkfifo(asset / name)
    res = cli("render", asset, "--lights", LIGHTS, "-o", tmp_path / "out.png")
    line = assert_clean_error(res, str(asset / name), "not a regular file")
    assert "missing" not in line


def test_a_folder_in_place_of_the_mesh_is_named_as_such(asset: Path, tmp_path: Path) -> None:
    (asset / "mesh.obj").unlink()
    (asset / "mesh.obj").mkdir()
    res = cli("render", asset, "--lights", LIGHTS, "-o", tmp_path / "out.png")
    line = assert_clean_error(res, str(asset / "mesh.obj"), "is a folder")
    assert "missing" not in line


# -- evaluate: images and masks that do not match ------------------------------------------------


@pytest.mark.parametrize(
    ("flag", "case", "expected"),
    [
        ("--mask", "small", "mask: {path} is 300x200; the images are 512x512"),
        ("--face-mask", "small", "face mask: {path} is 300x200; the images are 512x512"),
        ("--mask", "black", "mask: {path} is all black"),
        ("--face-mask", "black", "face mask: {path} is all black"),
    ],
    ids=["mask-small", "face-mask-small", "mask-black", "face-mask-black"],
)
def test_evaluate_names_the_mask_that_does_not_fit(
    tmp_path: Path, flag: str, case: str, expected: str
) -> None:
    import cv2

    skin = cv2.imread(str(CAP / "skin_mask.png"), cv2.IMREAD_GRAYSCALE)
    path = tmp_path / f"{case} mask.png"
    cv2.imwrite(str(path), skin[:200, :300] if case == "small" else skin * 0)
    res = cli("evaluate", CAP / "flash.png", CAP / "side30.png", flag, path)
    line = assert_clean_error(res, expected.format(path=path))
    if flag == "--face-mask":
        assert "error: mask:" not in line  # the other flag's name


def test_evaluate_names_both_images_of_other_sizes(tmp_path: Path) -> None:
    import cv2

    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.imread(str(CAP / "flash.png"))[:100, :120])
    res = cli("evaluate", small, CAP / "side30.png")
    assert_clean_error(res, f"pred: {small} is 120x100", f"ref: {CAP / 'side30.png'} is 512x512")


# -- stdout closed, full, or a pipe whose reader left ---------------------------------------------


def _run_cli(*args: str | Path, stdout: int | None, unbuffered: bool = True) -> tuple[int, str]:
    """Run the CLI with the given stdout (None: started with fd 1 closed)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1" if unbuffered else "")
    p = subprocess.Popen(
        [sys.executable, "-m", "facerelight.cli", *map(str, args)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL if stdout is None else stdout,
        stderr=subprocess.PIPE,
        env=env,
        preexec_fn=(lambda: os.close(1)) if stdout is None else None,
    )
    _, err = p.communicate(timeout=300)
    return p.returncode, err.decode()


def _one_line(rc: int, err: str, *names: str, want_rc: int = 2) -> None:
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert rc == want_rc, (rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for n in names:
        assert n in lines[0], (n, lines[0])


def test_scores_printed_to_a_closed_stdout_are_an_error_naming_stdout() -> None:
    # Was: exit 1, "internal error: AttributeError: 'NoneType' object has no attribute 'flush'".
    rc, err = _run_cli("evaluate", CAP / "flash.png", CAP / "side30.png", stdout=None)
    _one_line(rc, err, "facerelight evaluate: error: stdout", "closed")


def test_a_render_with_stdout_closed_still_renders(asset: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.png"
    rc, err = _run_cli("render", asset, "--lights", LIGHTS, "-o", out, stdout=None)
    assert rc == 0, err
    assert out.is_file()


@pytest.mark.parametrize("unbuffered", [True, False])
def test_a_full_stdout_is_named(unbuffered: bool) -> None:
    # Was: "error: [Errno 28] No space left on device", and with a buffered
    # stdout a second report ("Exception ignored ...") and exit 120 at exit.
    with open("/dev/full", "wb") as full:
        rc, err = _run_cli(
            "evaluate",
            CAP / "flash.png",
            CAP / "side30.png",
            stdout=full.fileno(),
            unbuffered=unbuffered,
        )
    _one_line(rc, err, "facerelight evaluate: error: stdout: No space left on device")


def test_explain_into_a_pipe_closed_early_still_writes_the_image(
    asset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out.png"
    r, w = os.pipe()
    os.close(r)  # the reader (| head) is gone before anything is printed
    try:
        rc, err = _run_cli("render", asset, "--lights", LIGHTS, "-o", out, "--explain", stdout=w)
    finally:
        os.close(w)
    assert rc == 141, err
    assert "Traceback" not in err, err
    assert out.is_file()


# -- calibrate: pairs the solver cannot use --------------------------------------------------


def _pairs(tmp_path: Path, name: str, n: int = 30, scale_u: float = 1.0) -> Path:
    import numpy as np

    import facerelight as fr
    from facerelight.data import sample_face_obj

    cam = fr.Camera.load(CAP / "camera.json")
    pts = fr.Mesh.load(sample_face_obj()).positions.astype(np.float64)
    pts = pts[:: len(pts) // n][:n]
    uv = cam.project(pts)
    uv[:, 0] *= scale_u
    path = tmp_path / name
    path.write_text(json.dumps({"points_3d": pts.tolist(), "points_2d": uv.tolist()}))
    return path


@pytest.mark.parametrize(
    ("n", "expected"),
    [(5, "at least 6 correspondences"), (1, "at least 6 correspondences")],
)
def test_calibrate_names_the_pairs_the_solver_refuses(
    tmp_path: Path, n: int, expected: str
) -> None:
    pairs = _pairs(tmp_path, "few pairs.json", n)
    out = tmp_path / "cam.json"
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert_clean_error(res, f"pairs: {pairs}", expected)
    assert not out.exists()


def test_calibrate_refuses_pixels_outside_the_image(tmp_path: Path) -> None:
    # Was: exit 0 and a camera.json with 'reprojection RMS 16144046.931 px'.
    pairs = _pairs(tmp_path, "far.json", scale_u=1e6)
    out = tmp_path / "cam.json"
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert_clean_error(res, f"pairs: {pairs}", "points_2d[0]", "outside the 512x512 image")
    assert not out.exists()


def test_calibrate_refuses_a_size_smaller_than_the_pixels(tmp_path: Path) -> None:
    pairs = _pairs(tmp_path, "pairs.json")
    out = tmp_path / "cam.json"
    res = cli("calibrate", "--pairs", pairs, "--size", "100x100", "-o", out)
    assert_clean_error(res, str(pairs), "outside the 100x100 image of --size")
    assert not out.exists()


# -- a bad pixel budget in the environment ---------------------------------------------------------


@pytest.mark.parametrize("command", ["render", "bench"])
def test_a_bad_budget_in_the_environment_is_not_blamed_on_the_asset(
    asset: Path, tmp_path: Path, command: str
) -> None:
    # Was: "error: asset: ASSET: FACERELIGHT_MAX_PIXELS: expected ...".
    out = tmp_path / "out.png"
    args = ["-o", out, "--lights", LIGHTS] if command == "render" else ["--frames", "1"]
    res = cli(command, asset, *args, env={"FACERELIGHT_MAX_PIXELS": "lots"})
    line = assert_clean_error(res, f"{command}: error: FACERELIGHT_MAX_PIXELS", "'lots'")
    assert "asset" not in line
    assert not out.exists()


def test_a_bad_budget_in_the_environment_does_not_stop_calibrate(tmp_path: Path) -> None:
    pairs = _pairs(tmp_path, "pairs.json")
    res = cli(
        "calibrate",
        "--pairs",
        pairs,
        "--size",
        "512x512",
        "-o",
        tmp_path / "cam.json",
        env={"FACERELIGHT_MAX_PIXELS": "lots"},
    )
    assert res.rc == 0, res.stderr


# -- SIGTERM -----------------------------------------------------------------------------------


def _acquire_args(out: Path, *extra: str | Path, photo: Path = CAP / "flash.png") -> list[str]:
    from facerelight.data import sample_face_obj

    return [
        "acquire", "--mesh", str(sample_face_obj()), "--photo", str(photo),
        "--camera", str(CAP / "camera.json"), "--probe", str(CAP / "probe.png"),
        "-o", str(out), *map(str, extra),
    ]  # fmt: skip


def test_sigterm_during_acquire_is_143_with_one_line_and_writes_nothing(tmp_path: Path) -> None:
    # Was: killed by the signal (-15), not a word said.
    out = tmp_path / "asset"
    p = start_cli(*_acquire_args(out))
    assert p.stderr is not None
    seen: list[str] = []
    while True:
        line = p.stderr.readline().decode()
        assert line, f"the run ended before it could be terminated: {seen}"
        seen.append(line)
        if line.strip().startswith("probe"):
            break
    p.send_signal(signal.SIGTERM)
    _, rest = p.communicate(timeout=120)
    assert p.returncode == 143, (p.returncode, rest)
    lines = [ln for ln in rest.decode().splitlines() if ln.strip()]
    progress = [ln for ln in lines if ln.startswith("  ")]
    assert lines[len(progress) :] == ["facerelight acquire: terminated"], lines
    assert os.listdir(tmp_path) == []


def test_sigterm_during_save_leaves_the_old_asset_and_no_debris(asset: Path) -> None:
    # Was: the half-built '.face.PID-XXXXXXXX.tmp' folder left beside the
    # asset until the next write to it.
    before = snapshot(asset)
    pattern = re.compile(r"\.face\.\d+-[a-z0-9_]{8}\.tmp")
    p = start_cli(*_acquire_args(asset, "--overwrite", "--preset", "fast"))
    landed = False
    deadline = time.monotonic() + 240
    try:
        while p.poll() is None and time.monotonic() < deadline:
            with os.scandir(asset.parent) as it:  # the folder, not the writability probe
                hit = any(pattern.fullmatch(e.name) and e.is_dir() for e in it)
            if hit:
                p.send_signal(signal.SIGTERM)
                landed = True
                break
            time.sleep(0.001)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert landed, "the acquisition ended before its save could be terminated"
    assert p.returncode == 143, (p.returncode, err)
    assert snapshot(asset) == before
    assert os.listdir(asset.parent) == ["face"]


# -- numbers past float32 -------------------------------------------------------------------------


LIGHT_BOUND = "is over the bound of 1e+09 on powers, colours and ambients"
PLACE_BOUND = "is over the bound of 1e+15 on positions, directions and camera entries"


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("power", 1e308, f"lights[0].power: 1e+308 {LIGHT_BOUND}"),
        ("position", [1e300, 0, 0], f"lights[0].position[0]: 1e+300 {PLACE_BOUND}"),
        ("color", [1e30, 1, 1], f"lights[0].color[0]: 1e+30 {LIGHT_BOUND}"),  # power 1e10
        # Near float32's limit (3.4e38): each fits, but a product overflows.
        # Was: exit 0 and an EXR of inf and NaN (or, beside an --env, the
        # core's "direction must be finite and non-zero", naming no file).
        ("power", 3e38, f"lights[0].power: 3e+38 {LIGHT_BOUND}"),
        ("color", [1, 3e38, 1], f"lights[0].color[1]: 3e+38 {LIGHT_BOUND}"),
        ("ambient", [0, 0, 3e38], f"lights[0].ambient[2]: 3e+38 {LIGHT_BOUND}"),
        ("file ambient", [3e38, 0, 0], f"ambient[0]: 3e+38 {LIGHT_BOUND}"),
        ("position", [0, 3e38, 0], f"lights[0].position[1]: 3e+38 {PLACE_BOUND}"),
        ("direction", [3e38, 0, 1], f"lights[0].direction[0]: 3e+38 {PLACE_BOUND}"),
    ],
)
def test_a_light_past_float32_is_refused_naming_the_file(
    asset: Path, tmp_path: Path, key: str, value: object, expected: str
) -> None:
    # Was: numpy's "RuntimeWarning: overflow encountered in cast" and then
    # "lights[0]: expected finite values >= 0, found inf", no file named.
    doc = json.loads(LIGHTS.read_text())
    if key == "file ambient":
        doc["ambient"] = value
    else:
        doc["lights"][0][key] = value
        if key == "direction":
            del doc["lights"][0]["position"]
    if key == "color" and value == [1e30, 1, 1]:
        doc["lights"][0]["power"] = 1e10
    lights = tmp_path / "bright.json"
    lights.write_text(json.dumps(doc))
    out = tmp_path / "out.exr"
    res = cli("render", asset, "--lights", lights, "-o", out, "--size", "64x64")
    assert_clean_error(res, f"lights: {lights}: {expected}", "float32")
    assert not out.exists()


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("K", 1e300, "K[0][0]: 1e+300"),
        ("t", 1e300, "t[2]: 1e+300"),
        # Was: exit 0 and an image of nothing.
        ("K", 3e38, "K[0][0]: 3e+38"),
        ("t", 3e38, "t[2]: 3e+38"),
    ],
)
def test_a_camera_past_float32_is_refused_naming_the_file(
    asset: Path, tmp_path: Path, key: str, value: float, expected: str
) -> None:
    # Was: exit 0 and an image of nothing (inf in the renderer's float32).
    doc = json.loads((CAP / "camera.json").read_text())
    if key == "K":
        doc["K"][0][0] = value
    else:
        doc["t"][2] = value
    camera = tmp_path / "far camera.json"
    camera.write_text(json.dumps(doc))
    out = tmp_path / "out.png"
    res = cli("render", asset, "--lights", LIGHTS, "--camera", camera, "-o", out)
    assert_clean_error(res, f"camera: {camera}: {expected} {PLACE_BOUND}", "float32")
    assert not out.exists()


def test_a_light_near_float32_is_refused_in_python() -> None:
    import facerelight as fr

    # Was: accepted, and drawn as inf (3e38 fits a float32; 3e38 x 0.8 + the
    # ambient does not).
    with pytest.raises(fr.InputError, match=r"light.color x power: 3e\+38 is over the bound"):
        fr.Light(direction=(0, 0, 1), power=3e38)
    with pytest.raises(fr.InputError, match=r"light.position: 3e\+38 is over the bound of 1e"):
        fr.Light(position=(3e38, 0, 0))
    fr.Light(direction=(0, 0, 1), power=1e9, color=(1e9, 1, 1))  # the bound itself


@pytest.mark.parametrize(("peak", "exposure"), [(3e38, None), (1.0, "64")])
def test_an_env_past_the_radiance_bound_is_refused_naming_it(
    asset: Path, tmp_path: Path, peak: float, exposure: str | None
) -> None:
    # Was: "ambient: expected 9x3 finite SH coefficients, got shape (9, 3)",
    # naming neither the map nor --exposure; or, times 2^64, exit 0.
    import facerelight as fr

    env = np.full((16, 32, 3), 0.01, np.float32)
    env[4:8, 4:8] = peak
    path = tmp_path / "sun.exr"
    fr.write_exr(path, env)
    out = tmp_path / "out.png"
    args = ["render", asset, "--env", path, "-o", out, "--size", "64x64"]
    res = cli(*args, *(["--exposure", exposure] if exposure else []))
    by = " times 2^64 of --exposure" if exposure else ""
    assert_clean_error(
        res, f"--env: {path}: its brightest value, {peak:g}{by}, is over the bound of 1e+15"
    )
    assert not out.exists()
    if exposure is None:
        with pytest.raises(fr.InputError, match=f"env: {path}: its brightest value"):
            from facerelight.animate import animate

            animate(fr.RelightableFace.load(asset), tmp_path / "turn.gif", env=path, frames=2,
                    size=(32, 32), progress=False)  # fmt: skip
        assert not (tmp_path / "turn.gif").exists()
        # The one place every command's environment goes through (view, batch, bench).
        with pytest.raises(fr.InputError, match=f"env: {path}: its brightest value"):
            fr.lights_from_env(path)
        with pytest.raises(fr.InputError, match="env: its brightest value"):
            fr.lights_from_env(env)


@pytest.mark.parametrize(
    ("key", "path"),
    [
        ("material.shininess", "material.shininess"),
        ("material.diffuse_rgb.0", "material.diffuse_rgb[0]"),
        ("ambient_rgb.0", "ambient_rgb[0]"),
        ("eyes.0.0", "eyes[0][0]"),
        ("flash.attenuation_distance", "flash.attenuation_distance"),
    ],
)
def test_an_asset_past_float32_is_refused_naming_the_value(
    asset: Path, tmp_path: Path, key: str, path: str
) -> None:
    # Was: numpy's "RuntimeWarning: overflow encountered in cast" (two lines)
    # and a message naming no file, for the eyes a misleading one ("forward:
    # expected a non-zero 3-vector").
    params = asset / "params.json"
    doc = json.loads(params.read_text())
    *parents, last = (int(k) if k.isdigit() else k for k in key.split("."))
    d = doc
    for k in parents:
        d = d[k]
    d[last] = 1e300
    params.write_text(json.dumps(doc))
    out = tmp_path / "out.png"
    res = cli("render", asset, "--lights", LIGHTS, "-o", out)
    assert_clean_error(res, f"asset: {params}: {path}: 1e+300", "float32")
    assert not out.exists()


# -- acquire: a photo or mask that does not fit ----------------------------------------------------


def _acquire_refused(res: object, *names: str) -> str:
    """assert_clean_error for acquire, whose progress lines come first."""
    from dataclasses import replace

    lines = res.lines  # type: ignore[attr-defined]
    progress = [ln for ln in lines if ln == "acquiring" or ln.startswith("  ")]
    rest = "\n".join(lines[len(progress) :])
    return assert_clean_error(replace(res, stderr=rest), *names)  # type: ignore[type-var]


def test_acquire_names_the_photo_and_camera_of_other_sizes(tmp_path: Path) -> None:
    import cv2

    photo = tmp_path / "half size.png"
    cv2.imwrite(str(photo), cv2.resize(cv2.imread(str(CAP / "flash.png")), (256, 256)))
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, photo=photo))
    _acquire_refused(res, f"photo: {photo} is 256x256", str(CAP / "camera.json"), "512x512")
    assert not out.exists()


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("small", "is 300x200 but the photo is 512x512"),
        ("black", "is empty"),
        ("white", "covers the whole image"),
    ],
)
def test_acquire_names_the_mask_it_refuses(tmp_path: Path, case: str, expected: str) -> None:
    import cv2

    skin = cv2.imread(str(CAP / "skin_mask.png"), cv2.IMREAD_GRAYSCALE)
    mask = tmp_path / f"{case} mask.png"
    img = {"small": skin[:200, :300], "black": skin * 0, "white": skin * 0 + 255}[case]
    cv2.imwrite(str(mask), img)
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out), "--mask", mask)
    _acquire_refused(res, f"mask: {mask} {expected}")
    assert not out.exists()


def test_acquire_without_a_mask_on_a_dark_photo_blames_the_photo(tmp_path: Path) -> None:
    # Was: "mask: too few bright pixels ...", for a mask the user never gave.
    import cv2

    photo = tmp_path / "dark.png"
    cv2.imwrite(str(photo), cv2.imread(str(CAP / "flash.png")) * 0)
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, photo=photo))
    _acquire_refused(res, f"photo: {photo}: no skin found automatically", "--mask")
    assert not out.exists()


# -- small messages ------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["render", "bench"])
def test_a_missing_asset_is_said_to_be_missing(tmp_path: Path, command: str) -> None:
    # Was: "asset: NAME is not a folder", for a path that is nothing at all.
    missing = tmp_path / "no asset"
    args = ["--lights", LIGHTS, "-o", tmp_path / "out.png"] if command == "render" else []
    line = assert_clean_error(cli(command, missing, *args), "no such folder", str(missing))
    assert "not a folder" not in line


@pytest.mark.parametrize(
    ("args", "expected"),
    [(["--eyes"], "--eyes needs an asset"), (["--mesh", "x.obj", "ASSET"], "not both")],
)
def test_bench_refusals_say_bench_once(args: list[str], expected: str) -> None:
    line = assert_clean_error(cli("bench", "--frames", "1", *args), expected)
    assert line.count("bench") == 1, line


# -- --size past any GPU -------------------------------------------------------------------


@pytest.mark.parametrize("command", ["render", "bench", "calibrate"])
@pytest.mark.parametrize("size", ["99999999999999999999x1", "5000000000x1", "512x65537"])
def test_a_size_past_any_gpu_is_refused_while_parsing(
    asset: Path, tmp_path: Path, command: str, size: str
) -> None:
    # Was: exit 1, "internal error: OverflowError: Python int too large to
    # convert to C long" (render, bench) or OpenCV's overload text (calibrate).
    out = tmp_path / ("out.png" if command == "render" else "cam.json")
    args = {
        "render": [asset, "--lights", LIGHTS, "-o", out],
        "bench": ["--frames", "1"],
        "calibrate": ["--pairs", CAP / "camera.json", "-o", out],
    }[command]
    res = cli(command, *args, "--size", size)
    line = assert_clean_error(res, "argument --size", "at most 65536", size)
    assert line.count("--size") == 1, line
    assert not out.exists()


@pytest.mark.parametrize("width", [5_000_000_000, 65537])
def test_a_camera_image_size_past_any_gpu_is_refused_naming_the_file(
    asset: Path, tmp_path: Path, width: int
) -> None:
    # Was (past 2^32): exit 1, "internal error: OverflowError: out of range
    # integral type conversion attempted".
    doc = json.loads((CAP / "camera.json").read_text())
    doc["image_size"] = [width, 512]
    camera = tmp_path / "wide.json"
    camera.write_text(json.dumps(doc))
    out = tmp_path / "out.png"
    res = cli("render", asset, "--lights", LIGHTS, "--camera", camera, "-o", out)
    assert_clean_error(res, f"camera: {camera}", "image_size", "at most 65536", f"{width}x512")
    assert not out.exists()


# -- a file that cannot be read -----------------------------------------------------------

# A regular file whose reads fail with EIO: what a failing disk gives (and,
# for a user other than root, a file without read permission gives at open).
UNREADABLE = "/proc/self/mem"


@pytest.mark.parametrize(
    ("what", "args"),
    [
        ("pred", ["evaluate", UNREADABLE, CAP / "side30.png"]),
        ("lights", ["render", "ASSET", "--lights", UNREADABLE, "-o", "OUT"]),
        ("camera", ["render", "ASSET", "--lights", LIGHTS, "--camera", UNREADABLE, "-o", "OUT"]),
        ("pairs", ["calibrate", "--pairs", UNREADABLE, "--size", "8x8", "-o", "OUT"]),
    ],
)
def test_a_read_error_names_the_input(
    asset: Path, tmp_path: Path, what: str, args: list[str | Path]
) -> None:
    # Was: "error: [Errno 5] Input/output error", no input named.
    out = tmp_path / "out.png"
    given = [asset if a == "ASSET" else out if a == "OUT" else a for a in args]
    res = cli(*given)
    assert_clean_error(res, f"{what}: could not read {UNREADABLE}", "Input/output error")
    assert not out.exists()


# -- meshes with nothing to see -----------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        ("big.obj", "v 1e39 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "line 1: vertex 1 is past float32"),
        (
            "big.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
            "property double z\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n1e39 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            "row 0 is past float32",
        ),
    ],
)
def test_a_vertex_past_float32_is_refused_in_one_line(
    tmp_path: Path, name: str, text: str, expected: str
) -> None:
    # Was (OBJ): "big.obj: positions: vertex 0 is not finite: [inf, 0.0, 0.0]"
    # without "mesh:" and in the core's numbering; (PLY) numpy's two-line
    # RuntimeWarning first, and "not finite" of a finite 1e39.
    path = tmp_path / name
    path.write_text(text)
    res = cli("bench", "--mesh", path, "--frames", "1")
    assert_clean_error(res, f"mesh: {path}", expected)


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        ("point.obj", "v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n", "its triangle has no area"),
        ("line.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "its triangle has no area"),
        ("same corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 1 1\n" * 3, "all 3 triangles"),
        (
            "point.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
            "end_header\n0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n",
            "its triangle has no area",
        ),
    ],
)
def test_a_mesh_without_area_is_refused(
    tmp_path: Path, name: str, text: str, expected: str
) -> None:
    # Was, for bench: exit 1, "internal error: ZeroDivisionError: float
    # division by zero"; for acquire: "mesh: misses the photo".
    path = tmp_path / name
    path.write_text(text)
    assert_clean_error(cli("bench", "--mesh", path, "--frames", "1"), str(path), expected)


def test_acquire_names_the_mesh_that_misses_the_photo(tmp_path: Path) -> None:
    # A thousand times too large (a unit mixed up): the camera sits inside it.
    from facerelight.data import sample_face_obj

    lines = []
    for ln in sample_face_obj().read_text().splitlines():
        if ln.startswith("v "):
            x, y, z = (float(v) * 1000 for v in ln.split()[1:4])
            ln = f"v {x} {y} {z}"
        lines.append(ln)
    mesh = tmp_path / "x1000.obj"
    mesh.write_text("\n".join(lines) + "\n")
    out = tmp_path / "asset"
    args = _acquire_args(out)
    args[args.index("--mesh") + 1] = str(mesh)
    res = cli(*args)
    _acquire_refused(res, f"mesh: {mesh} misses the photo", str(CAP / "camera.json"))
    assert not out.exists()


def test_acquire_names_an_exr_photo_with_negative_values(tmp_path: Path) -> None:
    from facerelight import _core
    from facerelight.io.images import read_linear

    img = read_linear(CAP / "flash.png")
    img[5, 5, 1] = -1.0
    photo = tmp_path / "negative.exr"
    _core.write_exr(str(photo), np.ascontiguousarray(img))
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, photo=photo))
    _acquire_refused(res, f"photo: {photo} holds", "negative")
    assert not out.exists()


# -- an earlier output holding a file of the user's ----------------------------------------


@pytest.mark.parametrize("extra", ["notes.txt", "figures/todo.txt"])
def test_acquire_overwrite_never_deletes_a_users_file_in_the_asset(asset: Path, extra: str) -> None:
    # Was: exit 0, the asset replaced whole and notes.txt gone with it.
    (asset / extra).write_text("the user's own notes")
    before = snapshot(asset.parent)
    res = cli(*_acquire_args(asset, "--overwrite", "--preset", "fast"))
    assert_clean_error(res, str(asset), f"also holds {extra}", "never deletes")
    assert snapshot(asset.parent) == before


def test_save_overwrite_never_deletes_a_users_file_in_the_asset(asset: Path) -> None:
    from facerelight.io.asset import RelightableFace
    from facerelight.io.outputs import OutputError

    (asset / "notes.txt").write_text("mine")
    before = snapshot(asset.parent)
    with pytest.raises(OutputError, match="also holds notes.txt"):
        RelightableFace.load(asset).save(asset, overwrite=True)
    assert snapshot(asset.parent) == before


def test_demo_overwrite_names_the_users_file_it_keeps(asset: Path, tmp_path: Path) -> None:
    out = tmp_path / "demo"
    out.mkdir()
    shutil.copytree(asset, out / "asset")
    (out / "scores.json").write_text("{}")
    (out / "asset" / "mine.txt").write_text("mine")
    before = snapshot(out)
    res = cli("demo", "--out", out, "--overwrite")
    assert_clean_error(res, str(out), "also holds asset/mine.txt")
    assert snapshot(out) == before


def test_a_light_whose_direction_disagrees_with_its_position_is_refused(
    asset: Path, tmp_path: Path
) -> None:
    # Was: drawn as a point light at the position, the direction ignored silently.
    doc = json.loads(LIGHTS.read_text())
    position = np.asarray(doc["lights"][0]["position"], np.float64)
    doc["lights"][0]["direction"] = [-position[0], position[1], position[2]]
    lights = tmp_path / "crossed.json"
    lights.write_text(json.dumps(doc))
    out = tmp_path / "out.png"
    res = cli("render", asset, "--lights", lights, "-o", out, "--size", "64x64")
    assert_clean_error(res, f"lights: {lights}: lights[0]: its direction is", "degrees")
    assert not out.exists()


def test_every_lights_file_of_the_captures_agrees_with_itself(shared_asset: Path) -> None:
    """The captures' lights give both a position and the direction towards it
    from the face: each pair agrees (measured: within 0.71 degrees)."""
    import facerelight as fr
    from facerelight.rendering.relight import check_directions

    shared = Path(__file__).resolve().parents[2] / "shared" / "data"
    files = sorted(shared.glob("*/lights/*.json")) + sorted(shared.glob("*/sweep/lights/*.json"))
    files += sorted((CAP / "lights").glob("*.json"))
    assert len(files) > 10
    face = fr.RelightableFace.load(shared_asset)
    for f in files:
        lights, _ = fr.load_lights(f)
        assert any(x.position is not None and x.direction is not None for x in lights), f
        check_directions(face, lights)
