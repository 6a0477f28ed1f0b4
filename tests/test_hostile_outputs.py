"""Hostile outputs: every writer of the CLI and of the library refuses to
replace what is not its own, replaces its own only when asked, checks before
the work, writes atomically and cleans the debris of a killed write."""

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

import facerelight as fr
from facerelight.data import sample_capture_dir, sample_face_obj
from facerelight.io.asset import RelightableFace
from facerelight.io.images import read_linear
from facerelight.io.outputs import ASSET, DEMO, OutputError, clean_debris, finite_json
from hostile import assert_clean_error, cli, snapshot, start_cli

CAP = sample_capture_dir()
MESH = sample_face_obj()
LIGHTS = CAP / "lights" / "side30.json"
# /proc takes no new entries, not even from root (chmod does not stop root).
UNWRITABLE = Path("/proc/facerelight-hostile")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JPEG_MAGIC = b"\xff\xd8\xff"
EXR_MAGIC = b"\x76\x2f\x31\x01"


@pytest.fixture(scope="module")
def acquisition():
    from facerelight.acquisition.pipeline import acquire_sample

    return acquire_sample()


@pytest.fixture(scope="module")
def shared_asset(acquisition, tmp_path_factory) -> Path:
    """One acquired asset, for all the tests: copy it before changing it."""
    return acquisition.face.save(tmp_path_factory.mktemp("shared") / "face", acquisition.figures)


@pytest.fixture
def asset(shared_asset, tmp_path) -> Path:
    """A private copy of the shared asset, in its own folder under tmp_path."""
    dst = tmp_path / "assets" / "face"
    shutil.copytree(shared_asset, dst)
    return dst


def acquire_args(out: Path | str, *extra: str) -> list[str]:
    return [
        "acquire",
        "--mesh",
        str(MESH),
        "--photo",
        str(CAP / "flash.png"),
        "--camera",
        str(CAP / "camera.json"),
        "--probe",
        str(CAP / "probe.png"),
        "-o",
        str(out),
        *extra,
    ]


def dead_pid() -> int:
    """The id of a process that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def leftovers(folder: Path) -> list[str]:
    """Hidden temporary names under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*.tmp"))


def pairs_file(tmp_path: Path) -> Path:
    cam = fr.Camera.load(CAP / "camera.json")
    mesh = fr.Mesh.load(MESH)
    pts = mesh.positions[:: max(1, len(mesh.positions) // 30)].astype(np.float64)
    p = tmp_path / "pairs.json"
    p.write_text(json.dumps({"points_3d": pts.tolist(), "points_2d": cam.project(pts).tolist()}))
    return p


# -- acquire -o ---------------------------------------------------------------


@pytest.mark.parametrize("overwrite", [False, True])
def test_acquire_into_the_folder_of_its_inputs_deletes_nothing(tmp_path, overwrite):
    inputs = tmp_path / "capture"
    inputs.mkdir()
    for name in ("flash.png", "camera.json", "probe.png"):
        shutil.copy(CAP / name, inputs / name)
    shutil.copy(MESH, inputs / "james.obj")
    before = snapshot(tmp_path)
    args = [
        "acquire",
        "--mesh",
        str(inputs / "james.obj"),
        "--photo",
        str(inputs / "flash.png"),
        "--camera",
        str(inputs / "camera.json"),
        "--probe",
        str(inputs / "probe.png"),
        "-o",
        str(inputs),
    ]
    res = cli(*args, *(["--overwrite"] if overwrite else []))
    assert_clean_error(res, str(inputs), "not a facerelight asset")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("overwrite", [False, True])
def test_acquire_onto_a_file_leaves_it_alone(tmp_path, overwrite):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    before = snapshot(tmp_path)
    res = cli(*acquire_args(f, *(["--overwrite"] if overwrite else [])))
    assert_clean_error(res, str(f), "not a folder")
    assert snapshot(tmp_path) == before  # and no hidden .notes.txt.old.XXXX


def test_acquire_onto_an_asset_needs_overwrite(asset):
    before = snapshot(asset.parent)
    t = time.perf_counter()
    res = cli(*acquire_args(asset))
    assert_clean_error(res, str(asset), "--overwrite")
    assert snapshot(asset.parent) == before
    assert time.perf_counter() - t < 30  # refused before the acquisition


def test_acquire_overwrite_replaces_an_asset_of_an_earlier_release(asset):
    params = json.loads((asset / "params.json").read_text())
    del params["written_by"]  # assets written before the marker existed
    (asset / "params.json").write_text(json.dumps(params))
    res = cli(*acquire_args(asset, "--overwrite", "--preset", "fast"))
    assert res.rc == 0, res.stderr
    assert json.loads((asset / "params.json").read_text())["written_by"] == "facerelight"
    RelightableFace.load(asset)
    assert leftovers(asset.parent) == []
    assert sorted(os.listdir(asset.parent)) == ["face"]


def test_acquire_into_an_unwritable_folder_is_refused_before_the_work():
    t = time.perf_counter()
    res = cli(*acquire_args(UNWRITABLE / "face"))
    assert_clean_error(res, str(UNWRITABLE / "face"), "not writable")
    assert "acquiring" not in res.stderr
    assert time.perf_counter() - t < 30


def test_acquire_under_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    before = snapshot(tmp_path)
    res = cli(*acquire_args(f / "face"))
    assert_clean_error(res, str(f / "face"), "is a file")
    assert snapshot(tmp_path) == before


def test_acquire_onto_a_symlink_is_refused(asset, tmp_path):
    link = tmp_path / "link"
    link.symlink_to(asset)
    before = snapshot(asset)
    res = cli(*acquire_args(link, "--overwrite"))
    assert_clean_error(res, str(link), "symbolic link")
    assert snapshot(asset) == before and link.is_symlink()


def test_acquire_overwrite_never_replaces_its_own_input(asset):
    mask = asset / "figures" / "mask.png"
    shutil.copy(CAP / "skin_mask.png", mask)
    before = snapshot(asset)
    res = cli(*acquire_args(asset, "--overwrite", "--mask", str(mask)))
    assert_clean_error(res, str(asset), "input")
    assert snapshot(asset) == before


# -- RelightableFace.save (the library) ----------------------------------------


def test_save_never_replaces_a_folder_of_the_users(acquisition, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    before = snapshot(tmp_path)
    for overwrite in (False, True):
        with pytest.raises(OutputError, match="not a facerelight asset"):
            acquisition.face.save(mine, overwrite=overwrite)
    assert snapshot(tmp_path) == before


def test_save_refuses_a_params_json_that_is_not_an_asset(acquisition, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    (other / "params.json").write_text(json.dumps({"learning_rate": 0.1}))
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match="not a facerelight asset"):
        acquisition.face.save(other, overwrite=True)
    assert snapshot(tmp_path) == before


def test_save_into_an_empty_folder(acquisition, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    acquisition.face.save(empty)
    assert ASSET.is_complete(empty)
    assert leftovers(tmp_path) == []


def test_save_keeps_the_old_asset_until_the_new_one_is_complete(acquisition, asset, monkeypatch):
    import facerelight.io.asset as asset_module

    before = snapshot(asset.parent)

    def broken(path, image):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(asset_module, "write_exr", broken)
    with pytest.raises(OutputError, match="No space left"):
        acquisition.face.save(asset, acquisition.figures, overwrite=True)
    assert snapshot(asset.parent) == before  # the old asset whole, no temporary folder
    monkeypatch.undo()
    acquisition.face.save(asset, overwrite=True)  # and replaced when it works
    assert not (asset / "figures").exists()
    assert sorted(os.listdir(asset.parent)) == ["face"]


# -- render -o / --exr ------------------------------------------------------------


def test_render_onto_an_existing_image_needs_overwrite(asset, tmp_path):
    png = tmp_path / "r.png"
    png.write_bytes(b"my photo")
    before = snapshot(tmp_path)
    res = cli("render", asset, "--lights", LIGHTS, "-o", png)
    assert_clean_error(res, str(png), "--overwrite")
    assert snapshot(tmp_path) == before
    res = cli("render", asset, "--lights", LIGHTS, "-o", png, "--size", "64x64", "--overwrite")
    assert res.rc == 0, res.stderr
    assert png.read_bytes().startswith(PNG_MAGIC)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("flag", ["-o", "--exr"])
def test_render_into_a_folder_writes_nothing(asset, tmp_path, flag):
    folder = tmp_path / "renders"
    folder.mkdir()
    png, exr = tmp_path / "r.png", tmp_path / "r.exr"
    outs = {"-o": [folder, exr], "--exr": [png, folder]}[flag]
    before = snapshot(tmp_path)
    res = cli("render", asset, "--lights", LIGHTS, "-o", outs[0], "--exr", outs[1])
    assert_clean_error(res, str(folder), "folder")
    assert snapshot(tmp_path) == before  # in particular no r.png beside a refused --exr


@pytest.mark.parametrize(
    ("name", "magic"), [("r.jpg", JPEG_MAGIC), ("r.JPEG", JPEG_MAGIC), ("r.exr", EXR_MAGIC)]
)
def test_render_writes_the_format_its_extension_names(asset, tmp_path, name, magic):
    out = tmp_path / name
    res = cli("render", asset, "--lights", LIGHTS, "-o", out, "--size", "64x64")
    assert res.rc == 0, res.stderr
    assert out.read_bytes().startswith(magic)
    assert read_linear(out).shape == (64, 64, 3)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("flag", "name"), [("-o", "r.gif"), ("-o", "render"), ("-o", "r.png.bak"), ("--exr", "r.png")]
)
def test_render_refuses_an_extension_it_does_not_write(asset, tmp_path, flag, name):
    out = tmp_path / name
    args = ["-o", tmp_path / "ok.png"] if flag == "--exr" else []
    before = snapshot(tmp_path)
    res = cli("render", asset, "--lights", LIGHTS, *args, flag, out)
    line = assert_clean_error(res, str(out), ".exr")
    assert ".png" in line if flag == "-o" else True
    assert snapshot(tmp_path) == before


def test_render_refuses_the_same_file_for_png_and_exr(asset, tmp_path):
    out = tmp_path / "r.exr"
    res = cli("render", asset, "--lights", LIGHTS, "-o", out, "--exr", out)
    assert_clean_error(res, str(out))
    assert not out.exists()


def test_render_into_an_unwritable_folder(asset):
    res = cli("render", asset, "--lights", LIGHTS, "-o", UNWRITABLE / "r.png")
    assert_clean_error(res, str(UNWRITABLE / "r.png"), "not writable")


def test_render_never_writes_into_its_asset(asset):
    before = snapshot(asset)
    res = cli("render", asset, "--lights", LIGHTS, "-o", asset / "detail.exr", "--overwrite")
    assert_clean_error(res, str(asset / "detail.exr"), "input")
    assert snapshot(asset) == before


def test_a_device_is_never_written_over():
    res = cli("calibrate", "--pairs", CAP / "camera.json", "--size", "8x8", "-o", "/dev/null")
    assert_clean_error(res, "/dev/null", "regular file")


# -- calibrate -o -------------------------------------------------------------------


def test_calibrate_into_a_folder_leaves_no_stray_file(tmp_path):
    pairs = pairs_file(tmp_path)
    folder = tmp_path / "cams"
    folder.mkdir()
    before = snapshot(tmp_path)
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", folder)
    assert_clean_error(res, str(folder), "folder")
    assert snapshot(tmp_path) == before
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", "/")
    assert_clean_error(res, "/")
    assert not Path("/.tmp.tmp").exists()


def test_calibrate_into_a_missing_folder_makes_it(tmp_path):
    pairs = pairs_file(tmp_path)
    out = tmp_path / "new" / "sub" / "camera.json"
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert res.rc == 0, res.stderr
    fr.Camera.load(out)
    assert leftovers(tmp_path) == []
    # Was: made without a word.
    made = f"facerelight calibrate: made folders {tmp_path / 'new'}, {tmp_path / 'new' / 'sub'}"
    assert res.lines[0] == made, res.stderr


def test_render_says_the_folder_it_made(asset, tmp_path):
    out = tmp_path / "renders" / "r.png"
    res = cli("render", asset, "--lights", LIGHTS, "-o", out, "--size", "64x64")
    assert res.rc == 0, res.stderr
    assert res.lines.count(f"facerelight render: made folder {tmp_path / 'renders'}") == 1
    assert out.is_file()


@pytest.mark.parametrize("command", ["calibrate", "render"])
def test_no_folder_is_made_under_the_root(asset, tmp_path, command):
    # Was: /NAME/dir made at the root without a word, the file written there.
    top = Path("/") / f"facerelight-hostile-{os.getpid()}-{command}"
    assert not top.exists()
    if command == "calibrate":
        args = ["calibrate", "--pairs", pairs_file(tmp_path), "--size", "512x512", "-o"]
    else:
        args = ["render", asset, "--lights", LIGHTS, "--size", "64x64", "-o"]
    try:
        out = top / "dir" / "a.png"
        res = cli(*args, out)
        assert_clean_error(res, str(out), f"the folder {top} does not exist", "root")
        assert not top.exists()
        # A relative name from the root folder is the same path.
        out = Path(top.name) / "dir" / "a.png"
        res = cli(*args, out, cwd="/")
        assert_clean_error(res, str(out), f"the folder {top.name} does not exist", "root")
        assert not top.exists()
    finally:
        shutil.rmtree(top, ignore_errors=True)


def test_the_writers_say_the_folders_they_make(tmp_path):
    from facerelight.io.images import write_png
    from facerelight.io.outputs import make_folder, notices, write_bytes

    said: list[str] = []
    with notices(said.append):
        write_bytes(tmp_path / "a" / "b" / "x.json", b"{}")
        write_bytes(tmp_path / "a" / "b" / "y.json", b"{}")  # nothing more made
        write_png(tmp_path / "c" / "x.png", np.zeros((2, 2, 3), np.float32))
        assert make_folder(tmp_path / "a") == []
    assert said == [
        f"made folders {tmp_path / 'a'}, {tmp_path / 'a' / 'b'}",
        f"made folder {tmp_path / 'c'}",
    ]
    write_bytes(tmp_path / "d" / "x.json", b"{}")  # outside notices: silent, still made
    assert said[2:] == [] and (tmp_path / "d" / "x.json").is_file()
    top = Path("/") / f"facerelight-hostile-{os.getpid()}-api"
    try:
        with pytest.raises(OutputError, match="root"):
            write_bytes(top / "x.json", b"{}")
        with pytest.raises(OutputError, match="root"):
            make_folder(top / "sub")
        assert not top.exists()
    finally:
        shutil.rmtree(top, ignore_errors=True)


def test_calibrate_onto_an_existing_file_needs_overwrite(tmp_path):
    pairs = pairs_file(tmp_path)
    out = tmp_path / "camera.json"
    out.write_text("{}")
    before = snapshot(tmp_path)
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert_clean_error(res, str(out), "--overwrite")
    assert snapshot(tmp_path) == before
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out, "--overwrite")
    assert res.rc == 0, res.stderr
    fr.Camera.load(out)


def test_calibrate_never_writes_over_its_pairs(tmp_path):
    pairs = pairs_file(tmp_path)
    before = snapshot(tmp_path)
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", pairs, "--overwrite")
    assert_clean_error(res, str(pairs), "input")
    assert snapshot(tmp_path) == before


def test_calibrate_into_an_unwritable_folder(tmp_path):
    pairs = pairs_file(tmp_path)
    out = UNWRITABLE / "camera.json"
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert_clean_error(res, str(out), "not writable")


# -- demo --out -----------------------------------------------------------------------


def test_demo_refuses_a_folder_that_is_not_a_demo_output(tmp_path):
    mine = tmp_path / "out"
    mine.mkdir()
    (mine / "results.csv").write_text("1,2,3")
    before = snapshot(tmp_path)
    for extra in ([], ["--overwrite"]):
        res = cli("demo", "--out", mine, *extra)
        assert_clean_error(res, str(mine), "not a facerelight demo output")
    assert snapshot(tmp_path) == before


def test_demo_onto_an_earlier_demo_output_needs_overwrite(asset, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    shutil.copytree(asset, out / "asset")
    (out / "scores.json").write_text("{}")
    (out / "side_by_side.png").write_bytes(PNG_MAGIC)
    assert DEMO.is_complete(out)
    before = snapshot(tmp_path)
    res = cli("demo", "--out", out)
    assert_clean_error(res, str(out), "--overwrite")
    assert snapshot(tmp_path) == before


def test_demo_onto_a_file(tmp_path):
    f = tmp_path / "out"
    f.write_text("x")
    res = cli("demo", "--out", f, "--overwrite")
    assert_clean_error(res, str(f), "not a folder")
    assert f.read_text() == "x"


# -- evaluate: JSON that is JSON ------------------------------------------------------------


def _strict_json(text: str) -> object:
    def refuse(name: str) -> object:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_evaluate_identical_images_prints_valid_json(tmp_path):
    res = cli("evaluate", CAP / "flash.png", CAP / "flash.png")
    assert res.rc == 0, res.stderr
    scores = _strict_json(res.stdout)
    assert scores["image"]["psnr"] is None
    assert "infinite" in scores["image"]["psnr_note"]
    assert scores["image"]["ssim"] == pytest.approx(1.0)


def test_finite_json():
    value = {"a": [1.0, float("inf"), np.float32("nan"), 2], "b": -float("inf"), "c": True}
    assert finite_json(value) == {"a": [1.0, None, None, 2], "b": None, "c": True}


# -- debris of killed writes -------------------------------------------------------------


def _kill_during_save(args: list[str], parent: Path, name: str, want_dir: bool, sig: int) -> bool:
    """Start the CLI and send ``sig`` as soon as an entry whose name matches the
    regular expression ``name`` (a folder if ``want_dir``) appears in ``parent``.
    True when the signal was sent while that entry existed."""
    pattern = re.compile(name)
    p = start_cli(*args)
    deadline = time.monotonic() + 240
    try:
        while p.poll() is None and time.monotonic() < deadline:
            with os.scandir(parent) as it:
                hit = any(pattern.fullmatch(e.name) and e.is_dir() == want_dir for e in it)
            if hit:
                p.send_signal(sig)
                p.wait(timeout=60)
                return True
            time.sleep(0.001)
        return False
    finally:
        if p.poll() is None:
            p.kill()
        p.communicate()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_acquire_leaves_the_asset_and_the_next_write_cleans_up(acquisition, asset, sig):
    before = snapshot(asset)
    landed = _kill_during_save(
        acquire_args(asset, "--overwrite", "--preset", "fast"),
        asset.parent,
        r"\.face\.\d+-[a-z0-9_]{8}\.tmp",
        True,
        sig,
    )
    assert landed, "the acquisition ended before its save could be interrupted"
    assert snapshot(asset) == before  # the old asset whole
    debris = [n for n in os.listdir(asset.parent) if n != "face"]
    if sig == signal.SIGKILL:
        assert debris, "a SIGKILL during the save leaves its temporary folder"
    acquisition.face.save(asset, acquisition.figures, overwrite=True)
    assert sorted(os.listdir(asset.parent)) == ["face"]


def test_a_killed_render_leaves_debris_the_next_render_removes(asset, tmp_path):
    out = tmp_path / "r.png"
    args = ["render", str(asset), "--lights", str(LIGHTS), "-o", str(out), "--size", "2048x2048"]
    for _ in range(4):  # the PNG's write is short: try again when the kill missed it
        landed = _kill_during_save(args, tmp_path, r"\.r\.png\.\d+\.tmp", False, signal.SIGKILL)
        if landed and leftovers(tmp_path):
            break
        if out.exists():
            out.unlink()
    else:
        pytest.fail("no kill landed during the PNG's write")
    assert not out.exists()  # never half a file at the target
    res = cli("render", asset, "--lights", LIGHTS, "-o", out, "--size", "64x64")
    assert res.rc == 0, res.stderr
    assert leftovers(tmp_path) == []
    assert out.read_bytes().startswith(PNG_MAGIC)


def test_file_debris_rule(tmp_path):
    target = tmp_path / "r.png"
    dead = dead_pid()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    time.sleep(1.5)  # its start is taken to the second: make the files clearly newer
    ours = [f".r.png.{dead}.tmp", f".r.png.{dead}-abcd1234.tmp", ".r.png.tmp"]
    kept = [
        f".r.png.{live.pid}.tmp",  # a live writer's
        f".r.png.{dead}.tmp.keep",
        f"r.png.{dead}.tmp",
        f".x.png.{dead}.tmp",
        f".r.png.{dead}-ABCD1234.tmp",
        ".r.png.bak",
    ]
    for n in ours + kept:
        (tmp_path / n).write_text("x")
    (tmp_path / f".r.png.{dead}-folder00.tmp").mkdir()  # a folder is no file debris
    kept.append(f".r.png.{dead}-folder00.tmp")
    from facerelight.io.images import write_png

    try:
        write_png(target, np.zeros((4, 4, 3), np.float32))
    finally:
        live.kill()
        live.wait()
    assert sorted(os.listdir(tmp_path)) == sorted([*kept, "r.png"])


def test_folder_debris_rule(asset, tmp_path):
    parent = asset.parent
    dead = dead_pid()
    partial = parent / f".face.{dead}-abcd1234.tmp"
    (partial / "figures").mkdir(parents=True)
    (partial / "mesh.obj").write_text("v 0 0 0\n")
    (partial / f".detail.exr.{dead}.tmp").write_bytes(b"\0")
    (partial / "figures" / "probe.png").write_bytes(PNG_MAGIC)
    legacy = parent / ".face.a1b2c3d4"
    legacy.mkdir()
    (legacy / "mesh.obj").write_text("")
    foreign = parent / f".face.{dead}-zzzz0000.tmp"
    foreign.mkdir()
    (foreign / "mesh.obj").write_text("")
    (foreign / "thesis.tex").write_text("not ours")
    old = parent / ".face.old.a1b2c3d4"  # an earlier release's set-aside copy: maybe the only one
    shutil.copytree(asset, old)
    live = parent / f".face.{os.getpid()}-live0000.tmp"
    live.mkdir()
    probe = parent / f".face.{dead}-probe000.tmp"  # a writability check's empty test file
    probe.touch()
    full = parent / f".face.{dead}-full0000.tmp"
    full.write_text("a file with something in it is not ours to judge")
    removed = clean_debris(asset, ASSET)
    assert sorted(removed) == sorted([partial, legacy, probe])
    assert foreign.exists() and old.exists() and live.exists() and full.exists()


def test_a_complete_asset_under_a_temporary_name_is_kept_while_the_target_is_missing(
    asset, tmp_path
):
    stash = asset.with_name(f".face.{dead_pid()}-abcd1234.tmp")
    asset.rename(stash)
    assert clean_debris(asset, ASSET) == []
    assert stash.exists()


# -- the library's writers ------------------------------------------------------------


def test_save_without_the_one_step_swap_still_replaces_whole(acquisition, asset, monkeypatch):
    import facerelight.io.outputs as outputs

    monkeypatch.setattr(outputs, "_renameat2", lambda src, dst, flags: False)
    (asset / "figures" / "stale.png").write_bytes(PNG_MAGIC)
    acquisition.face.save(asset, overwrite=True)
    assert not (asset / "figures").exists()  # the new asset, not a merge of both
    assert sorted(os.listdir(asset.parent)) == ["face"]


def test_ctrl_c_during_save_leaves_the_old_asset(acquisition, asset, monkeypatch):
    import facerelight.io.asset as asset_module

    before = snapshot(asset.parent)

    def interrupted(path, image):
        raise KeyboardInterrupt

    monkeypatch.setattr(asset_module, "write_exr", interrupted)
    with pytest.raises(KeyboardInterrupt):
        acquisition.face.save(asset, overwrite=True)
    assert snapshot(asset.parent) == before


def test_a_folder_that_appears_during_the_work_is_not_replaced(tmp_path):
    from facerelight.io.outputs import write_folder

    target = tmp_path / "face"

    def fill(tmp: Path) -> None:
        (tmp / "mesh.obj").write_text("")
        target.mkdir()
        (target / "notes.txt").write_text("made meanwhile")

    with pytest.raises(OutputError, match="not a facerelight asset"):
        write_folder(target, fill, ASSET)
    assert sorted(os.listdir(tmp_path)) == ["face"]
    assert (target / "notes.txt").read_text() == "made meanwhile"


def test_image_writers_refuse_a_folder_and_an_unknown_extension(tmp_path):
    from facerelight.io.images import write_exr, write_image, write_png

    img = np.zeros((4, 4, 3), np.float32)
    folder = tmp_path / "x.png"
    folder.mkdir()
    (folder / "keep").write_text("x")
    before = snapshot(tmp_path)
    for write in (write_png, write_exr, write_image):
        with pytest.raises(OutputError, match="folder"):
            write(folder, img)
    with pytest.raises(OutputError, match=r"\.jpeg, \.jpg, \.png"):
        write_image(tmp_path / "x.tiff", img)
    assert snapshot(tmp_path) == before


def test_render_onto_a_symlink_is_refused(asset, tmp_path):
    real = tmp_path / "real.png"
    real.write_bytes(b"mine")
    link = tmp_path / "link.png"
    link.symlink_to(real)
    res = cli("render", asset, "--lights", LIGHTS, "-o", link, "--overwrite")
    assert_clean_error(res, str(link), "symbolic link")
    assert real.read_bytes() == b"mine" and link.is_symlink()


def test_calibrate_with_a_name_too_long(tmp_path):
    pairs = pairs_file(tmp_path)
    out = tmp_path / ("c" * 300 + ".json")
    before = snapshot(tmp_path)
    res = cli("calibrate", "--pairs", pairs, "--size", "512x512", "-o", out)
    assert_clean_error(res, "too long")
    assert snapshot(tmp_path) == before


def test_an_asset_is_told_from_other_folders(asset, tmp_path):
    from facerelight.io.outputs import is_asset

    assert is_asset(asset)
    params = json.loads((asset / "params.json").read_text())
    for bad in ({**params, "format_version": "1"}, {**params, "format_version": True}, [1]):
        (asset / "params.json").write_text(json.dumps(bad))
        assert not is_asset(asset), bad
    (asset / "params.json").write_text("{")
    assert not is_asset(asset)
    assert not is_asset(tmp_path / "missing")
