"""facerelight batch: the manifest, the items, the records, resuming after a
kill and a Ctrl-C, bad inputs recorded and passed over, capture folders."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from batch_cases import (
    LIGHT_FILES,
    batch_argv,
    batch_cli,
    check_output,
    index_lines,
    mtimes,
    save_asset,
    sha,
)
from facerelight.batch import load_manifest, read_index, run_batch
from facerelight.batch.manifest import Manifest, with_paths_from
from facerelight.data import sample_capture_dir, sample_face_obj
from facerelight.errors import InputError
from hostile import assert_clean_error, cli, snapshot

STEMS = [Path(p).stem for p in LIGHT_FILES]


@pytest.fixture(scope="module")
def asset(tmp_path_factory) -> Path:
    return save_asset(tmp_path_factory.mktemp("batch-asset"))


def _manifest(**kw) -> Manifest:
    return with_paths_from(Manifest(**kw), Path.cwd())


# -- the manifest ---------------------------------------------------------------


def test_manifest_json_and_yaml_read_alike_with_paths_from_their_folder(tmp_path):
    doc = {"assets": ["a.face", {"capture": "cap", "mesh": "scan.obj", "name": "anna"}],
           "lights": ["l.json"], "env_rotations": [0, 90], "olat": 4, "size": [64, 64]}  # fmt: skip
    (tmp_path / "m.json").write_text(json.dumps(doc))
    import yaml

    (tmp_path / "m.yaml").write_text(yaml.safe_dump(doc))
    a, b = load_manifest(tmp_path / "m.json"), load_manifest(tmp_path / "m.yaml")
    assert a == b
    assert a.assets[0].path == str(tmp_path / "a.face")
    assert a.assets[1].capture == str(tmp_path / "cap")
    assert a.assets[1].mesh == str(tmp_path / "scan.obj")
    assert a.lights == [str(tmp_path / "l.json")]
    assert a.env_rotations == [0.0, 90.0] and a.olat == 4 and a.size == [64, 64]


@pytest.mark.parametrize(
    ("doc", "said"),
    [
        ({"assets": ["a"], "light": ["l.json"]}, "unknown key 'light'; did you mean 'lights'?"),
        ({"assets": []}, "assets: at least 1 items"),
        ({"assets": ["a"], "olat": "8"}, "olat: expected an integer"),
        ({"assets": ["a"], "size": [64]}, "size: at least 2 items"),
        ({"assets": ["a"], "engine": "dask"}, "engine: expected 'local' or 'ray'"),
        (
            {"assets": [{"path": "a", "capture": "b"}]},
            "assets[0]: give one of 'path' and 'capture'",
        ),
        ({"assets": [{"path": "a", "mesh": "m.obj"}]}, "'mesh' goes with a 'capture'"),
        ({"assets": [{"path": "a", "colour": 1}]}, "unknown key 'colour'"),
    ],
)
def test_manifest_refusals_name_the_file_and_the_key(tmp_path, doc, said):
    p = tmp_path / "m.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError) as e:
        load_manifest(p)
    assert str(p) in str(e.value) and said in str(e.value), str(e.value)


def test_manifest_refuses_bad_yaml_and_other_extensions(tmp_path):
    (tmp_path / "m.yaml").write_text("assets: [a\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_manifest(tmp_path / "m.yaml")
    (tmp_path / "m.toml").write_text("")
    with pytest.raises(InputError, match="extension '.toml'"):
        load_manifest(tmp_path / "m.toml")
    with pytest.raises(FileNotFoundError):
        load_manifest(tmp_path / "gone.yaml")


def test_cli_runs_a_yaml_manifest_with_its_relative_paths(tmp_path, asset):
    import shutil

    import yaml

    shutil.copytree(asset, tmp_path / "faces" / "anna.face")
    shutil.copy(LIGHT_FILES[0], tmp_path / "key.json")
    doc = {"assets": ["faces/anna.face"], "lights": ["key.json"], "size": [48, 32],
           "exr": True, "workers": 1}  # fmt: skip
    (tmp_path / "set.yaml").write_text(yaml.safe_dump(doc))
    res = batch_cli(str(tmp_path / "set.yaml"), "-o", str(tmp_path / "out"), cwd="/")
    assert res.returncode == 0, res.stderr
    (e,) = check_output(tmp_path / "out", {("anna", "key")})
    assert e["file"] == "anna/key.exr" and e["size"] == [48, 32]
    assert (tmp_path / "out" / e["file"]).read_bytes()[:4] == b"\x76\x2f\x31\x01"


def test_cli_refuses_flags_with_a_manifest_and_no_conditions(tmp_path, asset):
    (tmp_path / "m.json").write_text(json.dumps({"assets": [str(asset)], "olat": 2}))
    res = batch_cli(str(tmp_path / "m.json"), "--olat", "4", "-o", str(tmp_path / "o"))
    assert res.returncode == 2 and "--olat: the manifest" in res.stderr, res.stderr
    res = batch_cli("--assets", str(asset), "-o", str(tmp_path / "o"))
    assert res.returncode == 2 and "no conditions" in res.stderr, res.stderr


# -- a run, its records, a rerun ----------------------------------------------------


def test_cli_draws_every_asset_under_every_condition_and_a_rerun_skips_them(tmp_path, asset):
    out = tmp_path / "out"
    args = ["--assets", str(asset), "--lights", *LIGHT_FILES, "--size", "64x64", "-o", str(out)]
    res = batch_cli(*args, "--workers", "2")
    assert res.returncode == 0, res.stderr
    entries = check_output(out, {("me", s) for s in STEMS})
    for e in entries:
        assert e["file"] == f"me/{e['condition']}.png"
        assert e["size"] == [64, 64] and e["ms"] > 0
        assert e["inputs"]["source"] in LIGHT_FILES and e["inputs"]["asset"] == str(asset)
        assert e["lights"] and all("casts_shadow" in x for x in e["lights"])
        assert "material" in e["asset_params"] and "flash" in e["asset_params"]
        assert (out / e["file"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The summary: counts, images a second, where the time went.
    assert "3 done, 0 skipped" in res.stderr and "images/s" in res.stderr
    assert "acquire" in res.stderr and "render" in res.stderr and "write" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["done"] == 3 and summary["times_s"]["render"] > 0
    before = mtimes(out, entries)
    again = batch_cli(*args)
    assert again.returncode == 0, again.stderr
    assert "0 done, 3 skipped" in again.stderr, again.stderr
    assert index_lines(out) == entries
    assert mtimes(out, entries) == before


def test_a_changed_setting_redoes_the_items_it_changes(tmp_path, asset):
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], lights=LIGHT_FILES[:1], size=[64, 64])
    run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    s = run_batch(m.model_copy(update={"size": [32, 32]}), out, workers=1, progress=False,
                  say=lambda s: None)  # fmt: skip
    assert (s.done, s.skipped) == (1, 0)
    (e,) = check_output(out, {("me", STEMS[0])})
    assert e["size"] == [32, 32]


def test_resume_drops_a_torn_line_and_entries_whose_files_changed(tmp_path, asset):
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], lights=LIGHT_FILES, size=[64, 64])
    run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    entries = index_lines(out)
    # One file damaged, one gone, and a half-written line at the end.
    (out / entries[0]["file"]).write_bytes(b"not a png")
    (out / entries[1]["file"]).unlink()
    with open(out / "index.jsonl", "a") as f:
        f.write('{"asset": "me", "condition": "x", "fi')
    kept, dropped = read_index(out)
    assert dropped == 1 and len(kept) == 3
    redone = []
    s = run_batch(m, out, workers=1, progress=False, say=lambda s: None, on_result=redone.append)
    assert (s.done, s.skipped, s.failed) == (2, 1, 0)
    assert {e["condition"] for e in redone} == {entries[0]["condition"], entries[1]["condition"]}
    check_output(out, {("me", x) for x in STEMS})


def test_bad_asset_and_bad_map_land_in_errors_and_the_rest_is_drawn(tmp_path, asset):
    import shutil

    broken = tmp_path / "broken.face"
    shutil.copytree(asset, broken)
    (broken / "detail.exr").write_bytes(b"\x76\x2f\x31\x01 truncated")
    bad_env = tmp_path / "bad.hdr"
    bad_env.write_bytes(b"not a radiance map at all")
    env = tmp_path / "sky.hdr"
    _write_hdr(env, np.full((16, 32, 3), 0.2, np.float32))
    out = tmp_path / "out"
    res = batch_cli("--assets", str(asset), str(broken), "--lights", LIGHT_FILES[0],
                    "--envs", str(bad_env), str(env), "--env-rotations", "0,180",
                    "--size", "64x64", "--workers", "2", "-o", str(out))  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert "failed: see" in res.stderr
    errors = [json.loads(x) for x in (out / "errors.jsonl").read_text().splitlines()]
    failed = {(e["asset"], e["condition"]) for e in errors}
    conds = [STEMS[0], "bad-rot0", "bad-rot180", "sky-rot0", "sky-rot180"]
    expected_failed = {("broken", c) for c in conds} | {("me", "bad-rot0"), ("me", "bad-rot180")}
    assert failed == expected_failed
    by_asset = [
        e for e in errors if e["asset"] == "broken" and not e["condition"].startswith("bad")
    ]
    assert by_asset and all("detail.exr" in e["error"] for e in by_asset), errors
    assert all(str(bad_env) in e["error"] for e in errors if e["condition"].startswith("bad")), (
        errors
    )
    entries = check_output(out, {("me", STEMS[0]), ("me", "sky-rot0"), ("me", "sky-rot180")})
    sky = [e for e in entries if e["condition"] == "sky-rot180"][0]
    assert sky["inputs"]["rotate_deg"] == 180 and isinstance(sky["inputs"]["ambient"], dict)
    # Fixed inputs, rerun: only the failed items are drawn.
    shutil.rmtree(broken)
    shutil.copytree(asset, broken)
    bad_env.unlink()
    shutil.copy(env, bad_env)
    again = batch_cli("--assets", str(asset), str(broken), "--lights", LIGHT_FILES[0],
                      "--envs", str(bad_env), str(env), "--env-rotations", "0,180",
                      "--size", "64x64", "--workers", "2", "-o", str(out))  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert "7 done, 3 skipped (already complete), 0 failed" in again.stderr, again.stderr
    assert (out / "errors.jsonl").read_text() == ""


def _write_hdr(path: Path, rgb: np.ndarray) -> None:
    """A Radiance .hdr (flat RGBE), for a small map without an EXR writer."""
    h, w, _ = rgb.shape
    m = rgb.max(axis=2)
    e = np.ceil(np.log2(np.maximum(m, 1e-32))).astype(np.int32)
    scale = np.ldexp(1.0, -e)[..., None] * 256.0
    mant = np.clip(rgb * scale, 0, 255).astype(np.uint8)
    px = np.concatenate([mant, (e + 128).astype(np.uint8)[..., None]], axis=2)
    head = f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n".encode()
    path.write_bytes(head + px.tobytes())


def test_a_capture_folder_is_acquired_once_then_drawn(tmp_path):
    cap = tmp_path / "anna"
    cap.mkdir()
    src = sample_capture_dir()
    for name in ("flash.png", "probe.png", "camera.json", "skin_mask.png"):
        os.symlink(src / name, cap / name)
    os.symlink(sample_face_obj(), cap / "scan.obj")
    out = tmp_path / "out"
    m = _manifest(assets=[str(cap)], lights=LIGHT_FILES[:1], size=[64, 64])
    s = run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    assert (s.done, s.failed) == (1, 0) and s.times["acquire"] > 0
    (e,) = check_output(out, {("anna", STEMS[0])})
    assert e["inputs"]["asset_kind"] == "capture" and e["inputs"]["asset"] == str(cap)
    # Another condition later: the acquired face is reused, not acquired again.
    s = run_batch(m.model_copy(update={"lights": LIGHT_FILES[:2]}), out, workers=1,
                  progress=False, say=lambda s: None)  # fmt: skip
    assert (s.done, s.skipped) == (1, 1) and s.times["acquire"] == 0


# -- killed and interrupted ----------------------------------------------------------


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        batch_argv(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the workers with it
    )


def _wait_for_lines(out: Path, n: int, proc: subprocess.Popen[str], limit: float = 120) -> None:
    t = time.monotonic()
    while len(index_lines_safe(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t < limit, "the batch drew too slowly"
        time.sleep(0.02)


def index_lines_safe(out: Path) -> list[str]:
    p = out / "index.jsonl"
    return p.read_text().splitlines() if p.exists() else []


def _olat_args(asset: Path, out: Path) -> list[str]:
    return ["--assets", str(asset), "--olat", "24", "--size", "64x64", "--workers", "2",
            "-o", str(out)]  # fmt: skip


def test_sigkill_of_the_whole_batch_then_rerun_redoes_nothing_complete(tmp_path, asset):
    out = tmp_path / "out"
    proc = _start(_olat_args(asset, out))
    _wait_for_lines(out, 6, proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    first, _ = read_index(out)
    assert 6 <= len(first) < 24, len(first)
    before = {e["file"]: (e["sha256"], os.stat(out / e["file"]).st_mtime_ns) for e in first}
    res = batch_cli(*_olat_args(asset, out))
    assert res.returncode == 0, res.stderr
    assert f"{24 - len(first)} done, {len(first)} skipped" in res.stderr, res.stderr
    entries = check_output(out, {("me", f"olat-{i:03d}") for i in range(24)})
    for f, (digest, mtime) in before.items():
        assert sha(out / f) == digest and os.stat(out / f).st_mtime_ns == mtime, f
    assert len(entries) == 24


@pytest.mark.parametrize(
    ("signum", "group", "status"),
    [(signal.SIGINT, True, 130), (signal.SIGTERM, False, 143)],
    ids=["ctrl-c", "sigterm"],
)
def test_ctrl_c_or_sigterm_stops_cleanly_and_the_rerun_resumes(
    tmp_path, asset, signum, group, status
):
    out = tmp_path / "out"
    proc = _start(_olat_args(asset, out))
    _wait_for_lines(out, 4, proc)
    # Ctrl-C reaches the terminal's whole process group; a SIGTERM the batch alone.
    (os.killpg if group else os.kill)(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert "interrupted" in err and "Traceback" not in err, err
    first, dropped = read_index(out)
    assert dropped == 0 and len(first) < 24
    res = batch_cli(*_olat_args(asset, out))
    assert res.returncode == 0, res.stderr
    assert f"{len(first)} skipped" in res.stderr, res.stderr
    check_output(out, {("me", f"olat-{i:03d}") for i in range(24)})


def test_a_local_worker_killed_mid_batch_loses_nothing(tmp_path, asset):
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], olat=16, size=[64, 64])
    killed: list[int] = []

    def kill_once(entry):
        if not killed and "worker" in entry:
            killed.append(entry["worker"]["pid"])
            os.kill(entry["worker"]["pid"], signal.SIGKILL)

    s = run_batch(m, out, workers=2, progress=False, say=lambda s: None, on_result=kill_once)
    assert killed and s.worker_restarts >= 1
    assert (s.done, s.failed) == (16, 0)
    check_output(out, {("me", f"olat-{i:03d}") for i in range(16)})


def test_two_runs_never_write_one_folder_at_once(tmp_path, asset):
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    fd = os.open(out / ".batch.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        res = batch_cli("--assets", str(asset), "--olat", "2", "-o", str(out))
    finally:
        os.close(fd)
    assert res.returncode == 2 and "another facerelight batch is writing" in res.stderr


# -- hostile folders, names, manifests and index lines ------------------------------


def _out_with_users_files(tmp_path: Path) -> Path:
    """A folder of the user's holding the names a batch writes."""
    out = tmp_path / "out"
    (out / "me").mkdir(parents=True)
    (out / "summary.json").write_text('{"mine": true}\n')
    (out / "errors.jsonl").write_text("my errors\n")
    (out / "index.jsonl").write_text('{"my": "index"}\n')
    (out / "me" / f"{STEMS[0]}.png").write_bytes(b"my own picture")
    return out


def test_o_into_a_folder_of_the_users_is_refused_before_anything_is_written(tmp_path, asset):
    out = _out_with_users_files(tmp_path)
    before = snapshot(out)
    args = ("batch", "--assets", asset, "--lights", LIGHT_FILES[0], "-o", out)
    line = assert_clean_error(cli(*args), str(out), "not a facerelight batch output", "--overwrite")
    assert "index.jsonl" in line
    assert snapshot(out) == before
    # --overwrite writes beside the user's files, but replaces none of them.
    res = cli(*args, "--overwrite")
    line = assert_clean_error(res, "did not write it", "never replaces it")
    assert str(out / "errors.jsonl") in line or str(out / "index.jsonl") in line, line
    assert snapshot(out) == before


def test_overwrite_writes_beside_the_users_files_and_never_replaces_one(tmp_path, asset):
    out = tmp_path / "out"
    (out / "me").mkdir(parents=True)
    (out / "notes.txt").write_text("mine\n")
    (out / "me" / f"{STEMS[1]}.png").write_bytes(b"my own picture")
    args = ["--assets", str(asset), "--lights", LIGHT_FILES[0], "--size", "32x32", "-o", str(out)]
    res = batch_cli(*args, "--overwrite", "--workers", "1")
    assert res.returncode == 0, res.stderr
    check_output(out, {("me", STEMS[0])})
    assert (out / "notes.txt").read_text() == "mine\n"
    # Now a batch folder: a rerun needs no --overwrite, and the user's
    # picture, at the name of an item asked for later, is never replaced.
    before = snapshot(out)
    res = cli("batch", *args[:3], LIGHT_FILES[1], *args[3:])
    assert_clean_error(res, str(out / "me" / f"{STEMS[1]}.png"), "did not write it")
    assert snapshot(out) == before


def test_a_file_the_batch_wrote_but_did_not_index_is_drawn_again(tmp_path, asset):
    """Killed between an image's rename and its index line, a run leaves a
    file of its own unindexed: the rerun redraws it (its name was claimed)."""
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], lights=LIGHT_FILES[:2], size=[32, 32])
    run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    first, second = index_lines(out)
    (out / "index.jsonl").write_text(json.dumps(first) + "\n")
    (out / second["file"]).write_bytes(b"half of an image")
    s = run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    assert (s.done, s.skipped, s.failed) == (1, 1, 0)
    check_output(out, {("me", STEMS[0]), ("me", STEMS[1])})


def test_a_batch_folder_of_an_earlier_release_resumes(tmp_path, asset):
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], olat=3, size=[32, 32])
    run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    (out / ".batch.json").unlink()  # what earlier releases wrote: no marker, no claims
    (out / ".batch.files").unlink()
    s = run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    assert (s.done, s.skipped, s.failed) == (0, 3, 0)
    assert (out / ".batch.json").is_file()


@pytest.mark.parametrize("where", ["asset", "inside", "captures"])
def test_o_at_an_asset_or_inside_one_is_refused_even_with_overwrite(tmp_path, asset, where):
    import shutil

    face = tmp_path / "anna.face"
    shutil.copytree(asset, face)
    out = {"asset": face, "inside": face / "batch", "captures": face / "figures" / "x"}[where]
    before = snapshot(face)
    for extra in ((), ("--overwrite",)):
        res = cli("batch", "--assets", asset, "--olat", "2", "-o", out, *extra)
        assert_clean_error(res, str(out), "facerelight asset", "never writes into an asset")
        assert snapshot(face) == before


def test_an_input_inside_a_folder_the_batch_writes_is_refused(tmp_path, asset):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(asset, out / "me")  # the asset is named "me": OUT/me is its folder
    before = snapshot(out)
    res = cli("batch", "--assets", out / "me", "--olat", "2", "-o", out, "--overwrite")
    assert_clean_error(res, str(out / "me"))
    assert snapshot(out) == before


def test_names_are_unique_against_every_name_taken(tmp_path, asset):
    import shutil

    for sub, name in (("x", "me.face"), ("y", "me.face"), (".", "me-2.face")):
        shutil.copytree(asset, tmp_path / sub / name)
    lights = []
    for sub, name in (("a", "side30"), ("b", "side30"), (".", "side30-2"), (".", "olat-000")):
        (tmp_path / sub).mkdir(exist_ok=True)
        shutil.copy(LIGHT_FILES[0], tmp_path / sub / f"{name}.json")
        lights.append(str(tmp_path / sub / f"{name}.json"))
    assets = [str(tmp_path / "x/me.face"), str(tmp_path / "y/me.face"), str(tmp_path / "me-2.face")]
    m = _manifest(assets=assets, lights=lights, olat=2, size=[16, 16])
    s = run_batch(m, tmp_path / "out", workers=2, progress=False, say=lambda s: None)
    conds = {"side30", "side30-3", "side30-2", "olat-000-2", "olat-000", "olat-001"}
    names = {"me", "me-3", "me-2"}
    assert (s.total, s.done, s.failed) == (18, 18, 0)
    entries = check_output(tmp_path / "out", {(a, c) for a in names for c in conds})
    source = {e["condition"]: e["inputs"]["source"] for e in entries if e["asset"] == "me"}
    assert source["side30-2"] == lights[2] and source["olat-000-2"] == lights[3]
    asset_of = {e["asset"]: e["inputs"]["asset"] for e in entries}
    assert asset_of == {"me": assets[0], "me-3": assets[1], "me-2": assets[2]}


def test_an_asset_named_as_the_batchs_own_files_gets_another_name(tmp_path, asset):
    assets = [{"path": str(asset), "name": n} for n in ("index.jsonl", "summary.json")]
    m = _manifest(assets=assets, olat=1, size=[16, 16])
    s = run_batch(m, tmp_path / "out", workers=1, progress=False, say=lambda s: None)
    assert (s.done, s.failed) == (2, 0)
    check_output(tmp_path / "out", {("index.jsonl-2", "olat-000"), ("summary.json-2", "olat-000")})
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["done"] == 2


@pytest.mark.parametrize("link", ["me", "index.jsonl", "me/olat-000.exr"])
def test_a_symbolic_link_in_the_output_folder_is_never_followed(tmp_path, asset, link):
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], olat=2, size=[16, 16])
    run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    target = elsewhere / "x"
    if link == "me":
        os.rename(out / "me", target)
    else:
        os.rename(out / link, target)
    os.symlink(target, out / link)
    before, outside = snapshot(out), snapshot(elsewhere)
    res = cli("batch", "--assets", asset, "--olat", "2", "--size", "16x16", "-o", out)
    assert_clean_error(res, str(out / link), "symbolic link")
    assert snapshot(out) == before and snapshot(elsewhere) == outside


def _laughs(levels: int) -> str:
    """A YAML "billion laughs": each level's list names the last one's 9 times."""
    lines = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels + 1):
        lines.append(f"l{i}: &l{i} [" + ",".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join([*lines, "assets: [a.face]", f"lights: *l{levels}"]) + "\n"


def test_yaml_manifest_billion_laughs_is_refused_before_it_expands(tmp_path):
    p = tmp_path / "laughs.yaml"
    p.write_text(_laughs(8))
    assert len(p.read_bytes()) < 500
    res = cli("batch", p, "-o", tmp_path / "out", timeout=60)
    assert_clean_error(res, str(p), "more than 1048576 values once its aliases are expanded")
    assert not (tmp_path / "out").exists()
    # Aliases and merge keys within the bound are read as PyYAML reads them.
    (tmp_path / "ok.yaml").write_text(
        "base: &b {path: a.face}\nassets: [{<<: *b, name: anna}]\nlights: &l [x.json]\n"
    )
    with pytest.raises(InputError, match="unknown key 'base'"):
        load_manifest(tmp_path / "ok.yaml")


def test_yaml_manifest_nested_deep_or_with_a_key_twice_is_refused(tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text("assets: " + "[" * 5000 + "]" * 5000 + "\n")
    assert_clean_error(cli("batch", deep, "-o", tmp_path / "o"), str(deep), "nested deeper than")
    assert not (tmp_path / "o").exists()
    for text, key in (("assets: [a]\nolat: 2\nassets: [b]\n", "assets"),
                      ("assets: [{path: a, path: b}]\n", "path")):  # fmt: skip
        (tmp_path / "twice.yaml").write_text(text)
        with pytest.raises(InputError, match=f"key '{key}' given twice"):
            load_manifest(tmp_path / "twice.yaml")


def test_resume_reads_only_regular_files_inside_the_folder(tmp_path, asset):
    import hashlib

    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], olat=2, size=[16, 16])
    run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    (first, second) = index_lines(out)
    outside = tmp_path / "secret.txt"
    outside.write_text("not the batch's\n")
    os.mkfifo(out / "me" / "fifo")
    os.symlink(outside, out / "me" / "link")
    digest = hashlib.sha256(outside.read_bytes()).hexdigest()
    lines = [{**first, "file": "/dev/zero"}]  # an item drawn here, pointed at a device
    for i, f in enumerate(["/dev/zero", "me/fifo", "../secret.txt", "me/link", str(outside)]):
        lines.append({**second, "condition": f"gone-{i}", "file": f, "sha256": digest})
    lines.append(second)
    (out / "index.jsonl").write_text("".join(json.dumps(e) + "\n" for e in lines))
    res = batch_cli("--assets", str(asset), "--olat", "2", "--size", "16x16", "-o", str(out),
                    timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "1 done, 1 skipped" in res.stderr, res.stderr
    check_output(out, {("me", "olat-000"), ("me", "olat-001")})


@contextlib.contextmanager
def _not_ray():
    """A local server that answers each connection with a line of HTTP/1."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield server.getsockname()[1]
    finally:
        server.shutdown(socket.SHUT_RDWR)  # wakes the accept
        server.close()
        t.join(timeout=10)


def test_address_and_engine_checked_before_anything_is_written(tmp_path, asset):
    out = tmp_path / "out"
    base = ("batch", "--assets", asset, "--olat", "2", "-o", out)
    line = assert_clean_error(cli(*base, "--address", "127.0.0.1:1"), "--address")
    assert "--engine ray" in line
    res = cli(*base, "--engine", "ray", "--address", "127.0.0.1:1", timeout=120)
    line = assert_clean_error(res, "--address 127.0.0.1:1", "no Ray cluster answers")
    with _not_ray() as port:  # a server that answers, but not as Ray: Ray would keep trying
        res = cli(*base, "--engine", "ray", "--address", f"127.0.0.1:{port}", timeout=120)
    assert_clean_error(res, f"--address 127.0.0.1:{port}", "not as a Ray cluster")
    too_many = 4 * len(os.sched_getaffinity(0)) + 1
    if too_many <= 256:
        assert_clean_error(cli(*base, "--workers", str(too_many)), "workers", "4 a core")
    assert_clean_error(cli(*base, "--workers", "257"), "--workers")
    assert_clean_error(cli("batch", "--assets", asset, "-o", out), "no conditions")
    assert not out.exists()


def test_a_size_over_the_limits_is_refused_at_load(tmp_path, asset):
    from facerelight.rendering.renderer import gpu

    p = tmp_path / "m.json"
    p.write_text(json.dumps({"assets": [str(asset)], "olat": 2, "size": [100000, 100000]}))
    with pytest.raises(InputError) as e:
        load_manifest(p)
    assert str(p) in str(e.value) and "size[0]" in str(e.value), str(e.value)
    wide = dict(gpu().limits())["max_texture_dimension_2d"] + 1
    p.write_text(json.dumps({"assets": [str(asset)], "olat": 2, "size": [wide, 8]}))
    res = cli("batch", p, "-o", tmp_path / "out")
    assert_clean_error(res, str(p), "size", "max_texture_dimension_2d")
    assert not (tmp_path / "out").exists()


def test_an_error_line_says_its_input_once(tmp_path, asset):
    import shutil

    broken = tmp_path / "broken.face"
    shutil.copytree(asset, broken)
    (broken / "detail.exr").write_bytes(b"\x76\x2f\x31\x01 truncated")
    out = tmp_path / "out"
    res = batch_cli("--assets", str(asset), str(broken), "--lights", str(tmp_path / "gone.json"),
                    "--envs", str(tmp_path / "gone.exr"), "--olat", "1", "--size", "16x16",
                    "--workers", "1", "-o", str(out))  # fmt: skip
    assert res.returncode == 2, res.stderr
    lines = [json.loads(x) for x in (out / "errors.jsonl").read_text().splitlines()]
    errors = {(e["asset"], e["condition"]): e["error"] for e in lines}
    assert errors[("me", "gone")] == f"lights: no such file: {tmp_path / 'gone.json'}"
    assert errors[("me", "gone-rot0")] == f"env: no such file: {tmp_path / 'gone.exr'}"
    assert errors[("broken", "olat-000")].startswith(f"asset: {broken}: "), errors
    for e in errors.values():
        head = e.split(":")[0]
        assert e.count(f"{head}:") == 1, e


def test_the_interrupted_summary_counts_what_the_index_holds(tmp_path, asset, monkeypatch):
    """A Ctrl-C that lands while an index line is flushed to disk: the line is
    in the index, so the summary counts it."""
    out = tmp_path / "out"
    m = _manifest(assets=[str(asset)], olat=4, size=[16, 16])
    real_fsync, flushed = os.fsync, []

    def fsync(fd: int) -> None:
        if os.readlink(f"/proc/self/fd/{fd}").endswith("index.jsonl"):
            flushed.append(fd)
            if len(flushed) == 2:  # the second line is written, not yet flushed
                os.kill(os.getpid(), signal.SIGINT)
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    said: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        run_batch(m, out, workers=1, progress=False, say=said.append)
    monkeypatch.undo()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["done"] == len(index_lines(out)) == 2, summary
    assert any(s.startswith("interrupted: 2 done") for s in said), said


def test_the_folders_made_are_said_once_and_never_under_the_root(tmp_path, asset):
    """The output folder and its missing parents are said in one line, as
    every command's are; the asset folders inside are the batch's own."""
    out = tmp_path / "new" / "out"
    args = ["--assets", str(asset), "--lights", *LIGHT_FILES[:2], "--size", "32x32"]
    res = batch_cli(*args, "--workers", "1", "-o", str(out))
    assert res.returncode == 0, res.stderr
    made = [line for line in res.stderr.splitlines() if "made folder" in line]
    assert made == [f"facerelight batch: made folders {tmp_path / 'new'}, {out}"], res.stderr
    check_output(out, {("me", STEMS[0]), ("me", STEMS[1])})
    name = f"facerelight-batch-{os.getpid()}"
    assert not Path("/", name).exists()
    res = cli("batch", *args, "-o", f"/{name}/out")
    assert_clean_error(res, f"/{name}", "root")
    assert not Path("/", name).exists()


def test_every_image_is_relight_of_its_inputs(tmp_path, asset):
    """Each image a batch writes (a lights file, an environment turned,
    OLAT directions) is, byte for byte, what relight() gives for the same
    inputs; and the OLAT basis relights a set of its own lights as relight()
    does, to within the half-float rounding of the images it sums."""
    import facerelight as fr
    from facerelight.batch.olat import fibonacci_directions, olat_lights, olat_relight

    env = np.full((32, 64, 3), 0.02, np.float32)
    env[8:14, 10:20] = 30.0
    env_path = tmp_path / "room.exr"
    fr.write_exr(env_path, env)
    size = (48, 48)
    m = _manifest(assets=[str(asset)], lights=LIGHT_FILES[:1], envs=[str(env_path)],
                  env_rotations=[0, 90], olat=6, size=list(size))  # fmt: skip
    out = tmp_path / "out"
    s = run_batch(m, out, workers=1, progress=False, say=lambda s: None)
    assert s.failed == 0 and s.done == 1 + 2 + 6
    face = fr.RelightableFace.load(asset)
    lights, ambient = fr.load_lights(LIGHT_FILES[0])
    want = {STEMS[0]: fr.relight(face, lights, ambient=ambient, size=size)}
    for rot in (0, 90):
        env_lights, sh = fr.lights_from_env(env_path, 8, rot)
        want[f"room-rot{rot}"] = fr.relight(face, env_lights, ambient=sh, size=size)
    basis = olat_lights(fibonacci_directions(6))
    for i, light in enumerate(basis):
        want[f"olat-{i:03d}"] = fr.relight(face, [light], ambient=None, size=size)
    for line in index_lines(out):
        stem = Path(line["file"]).stem
        written = out / line["file"]
        again = tmp_path / f"again{written.suffix}"
        (fr.write_png if written.suffix == ".png" else fr.write_exr)(again, want.pop(stem))
        assert written.read_bytes() == again.read_bytes(), line["file"]
    assert not want
    # The environment's rotation is in the image, not only in the record.
    turned = [fr.read_linear(out / "me" / f"room-rot{r}.png") for r in (0, 90)]
    assert np.abs(turned[0] - turned[1]).max() > 0.1
    # Two of the basis's own lights, weighted: the basis sums what relight() draws.
    pair = [dataclasses.replace(basis[1], power=0.7), dataclasses.replace(basis[4], power=1.3)]
    summed = olat_relight(out / "me", pair)[..., :3]
    direct = fr.relight(face, pair, ambient=None, size=size)[..., :3]
    np.testing.assert_allclose(summed, direct, rtol=2e-3, atol=2e-4)
