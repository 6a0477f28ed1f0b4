"""facerelight batch: the manifest, the items, the records, resuming after a
kill and a Ctrl-C, bad inputs recorded and passed over, capture folders."""

from __future__ import annotations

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
