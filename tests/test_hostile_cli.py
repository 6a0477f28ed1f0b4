"""Hostile inputs to the CLI itself: Ctrl-C, out-of-range flags, broken meshes,
an all-clipped photo, a probe without a halo, and errors nobody planned for.

Each case checks what a user sees: the exit status, one line that names the
input, no traceback, and nothing written where the run did not finish.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from facerelight import cli as cli_module
from facerelight.acquisition.probe import ProbeLabel, classify_probe
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.io.images import read_linear
from hostile import CliResult, assert_clean_error, cli, snapshot, start_cli

CAP = sample_capture_dir()
FACE = sample_face_dir()
OBJ = FACE / "james.obj"


def _acquire_args(out: Path, **given: str | Path) -> list[str]:
    files: dict[str, str | Path] = {
        "mesh": OBJ,
        "photo": CAP / "flash.png",
        "camera": CAP / "camera.json",
        "probe": CAP / "probe.png",
    }
    files.update(given)
    args = ["acquire"]
    for flag, value in files.items():
        args += [f"--{flag.replace('_', '-')}", str(value)]
    return [*args, "-o", str(out)]


def _acquire_refused(res: CliResult, *names: str) -> str:
    """:func:`assert_clean_error` for acquire, whose progress ("acquiring" and
    the indented stage lines before the failure) also goes to stderr."""
    progress = [ln for ln in res.lines if ln == "acquiring" or ln.startswith("  ")]
    assert res.lines[: len(progress)] == progress, res.stderr
    rest = "\n".join(res.lines[len(progress) :])
    return assert_clean_error(replace(res, stderr=rest), *names)


# --- Ctrl-C -----------------------------------------------------------------------------------


def test_ctrl_c_during_acquire_exits_130_with_one_line_and_writes_nothing(tmp_path: Path) -> None:
    before = snapshot(tmp_path)
    out = tmp_path / "asset"
    p = start_cli(*_acquire_args(out))
    assert p.stderr is not None
    seen: list[str] = []
    deadline = time.monotonic() + 120.0
    # Interrupt once acquisition is under way (the probe analysed, the
    # rasterization, clustering and fit still to come).
    while time.monotonic() < deadline:
        line = p.stderr.readline().decode()
        assert line, f"the run ended before it could be interrupted: {seen}"
        seen.append(line)
        if line.strip().startswith("probe"):
            break
    p.send_signal(signal.SIGINT)
    _, rest = p.communicate(timeout=120)
    assert p.returncode == 130, (p.returncode, rest)
    text = rest.decode()
    assert "Traceback" not in text, text
    assert [ln for ln in text.splitlines() if ln.strip()] == ["facerelight acquire: interrupted"]
    assert not out.exists()
    assert snapshot(tmp_path) == before


def test_keyboard_interrupt_anywhere_is_130(monkeypatch, capsys) -> None:
    def interrupted(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_module, "cmd_evaluate", interrupted)
    try:
        rc = cli_module.main(["evaluate", "a.png", "b.png"])
    except KeyboardInterrupt:  # not pytest's own: it must not end the session
        pytest.fail("main() let KeyboardInterrupt through")
    assert rc == 130
    err = capsys.readouterr().err
    assert err == "facerelight evaluate: interrupted\n"


# --- Errors nobody planned for ---------------------------------------------------------------


def test_an_internal_error_is_one_line_exit_1_saying_how_to_see_it(monkeypatch, capsys) -> None:
    def broken(args: object) -> int:
        return {}["missing"]  # type: ignore[no-any-return]

    monkeypatch.delenv("FACERELIGHT_DEBUG", raising=False)
    monkeypatch.setattr(cli_module, "cmd_evaluate", broken)
    assert cli_module.main(["evaluate", "a.png", "b.png"]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("facerelight evaluate: internal error: KeyError")
    assert "bug" in lines[0] and "FACERELIGHT_DEBUG=1" in lines[0]

    monkeypatch.setenv("FACERELIGHT_DEBUG", "1")
    assert cli_module.main(["evaluate", "a.png", "b.png"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "KeyError" in err


class PanicException(BaseException):
    """What a panic in the Rust core raises in Python (pyo3_runtime.PanicException)."""


def test_a_panic_in_the_core_is_an_internal_error(monkeypatch, capsys) -> None:
    def panics(args: object) -> int:
        raise PanicException("called `Option::unwrap()` on a `None` value")

    monkeypatch.delenv("FACERELIGHT_DEBUG", raising=False)
    monkeypatch.setattr(cli_module, "cmd_evaluate", panics)
    try:
        rc = cli_module.main(["evaluate", "a.png", "b.png"])
    except PanicException:
        pytest.fail("main() let the panic through")
    assert rc == 1
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "internal error: PanicException" in lines[0], lines


def test_an_os_error_is_refused_naming_the_path(monkeypatch, capsys) -> None:
    def denied(args: object) -> int:
        raise PermissionError(13, "Permission denied", "/root/out.png")

    monkeypatch.setattr(cli_module, "cmd_evaluate", denied)
    assert cli_module.main(["evaluate", "a.png", "b.png"]) == 2
    assert capsys.readouterr().err == (
        "facerelight evaluate: error: /root/out.png: Permission denied\n"
    )


def test_a_closed_output_pipe_is_quiet() -> None:
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "facerelight.cli",
            "evaluate",
            CAP / "flash.png",
            CAP / "side30.png",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert p.stdout is not None
    p.stdout.close()  # the reader is gone before the scores are printed
    _, err = p.communicate(timeout=120)
    assert b"Traceback" not in err and b"Exception ignored" not in err, err
    assert p.returncode == 141, (p.returncode, err)


def test_help_lists_the_exit_status() -> None:
    res = cli("bench", "--help")
    assert res.rc == 0, res.stderr
    for code in ("0 ", "1 ", "2 ", "130 "):
        assert f"  {code}" in res.stdout, res.stdout
    assert "FACERELIGHT_DEBUG=1" in res.stdout


# --- Flags out of range, refused while parsing ------------------------------------------------


@pytest.mark.parametrize(
    ("flag", "value", "allowed"),
    [
        ("--frames", "0", ">= 1"),
        ("--frames", "-5", ">= 1"),
        ("--frames", "many", ">= 1"),
        ("--lights", "-1", "[0, 8]"),
        ("--lights", "9", "[0, 8]"),
        ("--overexposure", "100", "[0, 8]"),
        ("--overexposure", "-1", "[0, 8]"),
        ("--pcf", "-1", "[0, 4]"),
        ("--pcf", "5", "[0, 4]"),
        ("--simplify", "0", ">= 1"),
        ("--caster-error", "-1", ">= 0"),
        ("--caster-error", "nan", ">= 0"),
        ("--caster-error", "inf", ">= 0"),
    ],
)
def test_bench_flag_out_of_range(flag: str, value: str, allowed: str) -> None:
    res = cli("bench", f"{flag}={value}", "--frames=1" if flag != "--frames" else "--json")
    line = assert_clean_error(res, "facerelight bench: error:", flag, allowed, value)
    assert "(see facerelight bench --help)" in line


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        ("--flash-rgb", "0,0,0", "not all zero"),
        ("--flash-rgb", "1,0.9", "R,G,B"),
        ("--flash-rgb", "1,nan,1", "finite"),
        ("--flash-rgb", "-1,1,1", "non-negative"),
        ("--flash-rgb", "red", "R,G,B"),
        ("--map-res", "0", "[0.1, 10]"),
        ("--map-res", "nan", "[0.1, 10]"),
    ],
)
def test_acquire_flag_refused_before_any_work(
    tmp_path: Path, flag: str, value: str, expected: str
) -> None:
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out), f"{flag}={value}")
    _acquire_refused(res, "facerelight acquire: error:", flag, expected, value)
    assert not out.exists()


def test_unknown_flag_and_missing_command_are_one_line() -> None:
    assert_clean_error(cli("bench", "--lightz", "2"), "facerelight bench: error:", "--lightz")
    # A flag without a command (bare `facerelight` shows the help instead).
    assert_clean_error(cli("--bogus"), "facerelight: error:", "command")


# --- Meshes -----------------------------------------------------------------------------------

_TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        ("no_faces.obj", _TRIANGLE, ["3 vertices but no faces"]),
        (
            "bad_index.obj",
            "# a triangle and a bad face\n" + _TRIANGLE + "f 1 2 3\nf 1 2 9\n",
            ["line 6", "face 2", "vertex 9", "has 3 vertices"],
        ),
        # The core's reader renumbers vertices in the order faces use them: the
        # file's vertex 2 would be reported as its vertex 1.
        (
            "nan_vertex.obj",
            "# header\nv 0 0 0\nv nan 0 0\nv 0 1 0\nf 3 2 1\n",
            ["line 3", "vertex 2 is not finite"],
        ),
        ("zero_index.obj", _TRIANGLE + "f 0 1 2\n", ["line 4", "vertex 0", "numbered from 1"]),
        ("back_too_far.obj", _TRIANGLE + "f -1 -2 -4\n", ["line 4", "vertex -4"]),
        (
            "bad_uv_index.obj",
            _TRIANGLE + "vt 0 0\nf 1/1 2/2 3/1\n",
            ["line 5", "texture coordinate 2", "has 1 texture coordinate "],
        ),
        ("two_corners.obj", _TRIANGLE + "f 1 2\n", ["line 4", "face 1 has 2 corners"]),
        ("not_numbers.obj", "v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", ["line 2", "vertex 2"]),
        ("empty.obj", "", ["the file is empty"]),
        ("comments.obj", "# nothing\n\n", ["the file defines no vertices"]),
    ],
)
def test_broken_obj_is_described_in_the_files_own_numbering(
    tmp_path: Path, name: str, text: str, expected: list[str]
) -> None:
    path = tmp_path / name
    path.write_text(text)
    assert_clean_error(cli("bench", "--mesh", path, "--frames", "1"), str(path), *expected)


def test_ply_garbage_and_empty_ply_are_refused(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(np.random.default_rng(1).bytes(300))
    assert_clean_error(cli("bench", "--mesh", garbage, "--frames", "1"), str(garbage))
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    assert_clean_error(cli("bench", "--mesh", empty, "--frames", "1"), str(empty))


def test_ply_with_a_face_past_the_last_vertex_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad_face.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
        "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"
    )
    assert_clean_error(cli("bench", "--mesh", path, "--frames", "1"), str(path))


@pytest.mark.parametrize("command", ["bench", "acquire"])
def test_a_folder_given_for_the_mesh_is_named_as_such(tmp_path: Path, command: str) -> None:
    folder = tmp_path / "scan.obj"
    folder.mkdir()
    out = tmp_path / "asset"
    args = ["bench", "--mesh", folder] if command == "bench" else _acquire_args(out, mesh=folder)
    refused = _acquire_refused if command == "acquire" else assert_clean_error
    refused(cli(*args), str(folder), "is a folder")
    assert not out.exists()


def test_a_missing_mesh_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.obj"
    assert_clean_error(cli("bench", "--mesh", missing), str(missing), "no such file")


# --- Photo and probe --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("skin white", "every skin pixel is clipped"),
        ("all white, automatic mask", "every skin pixel is clipped"),
        ("100 skin pixels left", "only 100 of 47777 skin pixels are not clipped"),
    ],
)
def test_clipped_photo_says_so(tmp_path: Path, case: str, expected: str) -> None:
    photo = cv2.imread(str(CAP / "flash.png"), cv2.IMREAD_COLOR)
    skin = cv2.imread(str(CAP / "skin_mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    mask: dict[str, Path] = {"mask": CAP / "skin_mask.png"}
    if case == "all white, automatic mask":
        photo[:] = 255
        mask = {}
    else:
        clip = skin.copy()
        if case == "100 skin pixels left":
            ys, xs = np.nonzero(skin)
            clip[ys[:100], xs[:100]] = False
        photo[clip] = 255
    clipped = tmp_path / "clipped.png"
    cv2.imwrite(str(clipped), photo)
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, photo=clipped, **mask))
    _acquire_refused(res, "photo", str(clipped), expected)
    assert not out.exists()


@pytest.fixture(scope="module")
def no_halo_probe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample probe with its halo (the unsaturated glow around the
    highlight, which gives the flash hue) painted in the ambient colour."""
    labels = classify_probe(read_linear(CAP / "probe.png", "probe"))
    img = cv2.imread(str(CAP / "probe.png"), cv2.IMREAD_COLOR)
    ambient = np.median(img[labels == ProbeLabel.AMBIENT], axis=0)
    img[labels == ProbeLabel.HALO] = ambient.astype(np.uint8)
    path = tmp_path_factory.mktemp("probe") / "no_halo.png"
    cv2.imwrite(str(path), img)
    return path


def test_probe_without_halo_says_to_give_the_flash_colour(
    tmp_path: Path, no_halo_probe: Path
) -> None:
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, probe=no_halo_probe))
    line = _acquire_refused(res, "probe", str(no_halo_probe), "no halo", "--flash-rgb R,G,B")
    assert "pass fallback_flash_rgb" not in line
    assert not out.exists()


def test_probe_without_halo_and_flash_rgb_acquires(tmp_path: Path, no_halo_probe: Path) -> None:
    out = tmp_path / "asset"
    res = cli(*_acquire_args(out, probe=no_halo_probe), "--flash-rgb", "2,1.8,1.6")
    assert res.rc == 0, res.stderr
    assert "Traceback" not in res.stderr
    params = json.loads((out / "params.json").read_text())
    np.testing.assert_allclose(params["flash"]["color"], [1.0, 0.9, 0.8])
    notes = params["acquisition"]["probe_warnings"]
    assert any("fallback" in n for n in notes), notes
