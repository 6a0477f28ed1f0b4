"""``facerelight animate``: frame count, size and duration read back from the
files, the lit side moving as the orbit says, atomic outputs."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest

import facerelight as fr
from facerelight.animate import animate, orbit_lights
from facerelight.cli import main


def _decode(path: Path) -> tuple[list[np.ndarray], float, float]:
    """The frames (RGB uint8), the stream's duration and its frame rate."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(s)]
        duration = float(s.duration * s.time_base) if s.duration else c.duration / 1e6
        rate = float(s.average_rate)
    return frames, duration, rate


def _halves(rgb: np.ndarray) -> tuple[float, float]:
    """Mean brightness of the image's left and right halves."""
    g = rgb.astype(np.float64).mean(axis=2)
    w = g.shape[1] // 2
    return float(g[:, :w].mean()), float(g[:, w:].mean())


def test_orbit_mp4_through_the_cli(sample_asset: Path, tmp_path: Path) -> None:
    out = tmp_path / "orbit.mp4"
    argv = [
        "animate", str(sample_asset), "--orbit-light", "--frames", "24", "--fps", "12",
        "--size", "256x192", "-o", str(out), "--quiet",
    ]  # fmt: skip
    assert main(argv) == 0
    frames, duration, rate = _decode(out)
    assert len(frames) == 24
    assert frames[0].shape == (192, 256, 3)
    assert rate == pytest.approx(12.0)
    assert duration == pytest.approx(24 / 12, abs=0.05)
    # The light goes from the face's -x side (the image's left) to its +x side.
    first, last = _halves(frames[0]), _halves(frames[-1])
    assert first[0] > 2 * first[1]
    assert last[1] > 2 * last[0]
    middle = _halves(frames[12])
    assert middle[0] > first[1] and middle[1] > last[0]
    # Nothing beside the output but the output.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["orbit.mp4"]
    # A second run is refused without --overwrite, and leaves the file.
    before = out.read_bytes()
    assert main(argv) == 2
    assert out.read_bytes() == before


def test_gif_and_frames_folder(sample_face: fr.RelightableFace, tmp_path: Path) -> None:
    gif = animate(sample_face, tmp_path / "o.gif", orbit_light=True, frames=6, fps=10,
                  size=(128, 128), progress=False)  # fmt: skip
    frames, duration, _ = _decode(gif)
    assert len(frames) == 6 and frames[0].shape == (128, 128, 3)
    assert duration == pytest.approx(0.6, abs=0.05)
    assert _halves(frames[0])[0] > _halves(frames[0])[1]
    folder = animate(sample_face, f"{tmp_path / 'frames'}/", orbit_light=True, frames=5,
                     size=(96, 64), frame_format="exr", progress=False)  # fmt: skip
    names = sorted(p.name for p in folder.iterdir())
    assert names == [f"frame_{i:05d}.exr" for i in range(5)]
    first = fr.read_linear(folder / names[0])
    last = fr.read_linear(folder / names[-1])
    assert first.shape[:2] == (64, 96)
    assert first[:, :48].mean() > first[:, 48:].mean()
    assert last[:, 48:].mean() > last[:, :48].mean()
    # A folder that holds something else is refused, untouched.
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    with pytest.raises(fr.InputError, match="notes.txt|not a facerelight"):
        animate(sample_face, other, orbit_light=True, frames=2, progress=False)
    assert (other / "notes.txt").read_text() == "keep"


def test_rotating_environment_turns_the_light(sample_asset: Path, tmp_path: Path) -> None:
    # A dark room with one bright patch on the face's -x side (azimuth -90).
    env = np.full((64, 128, 3), 0.002, np.float32)
    env[24:36, 26:38] = 60.0
    path = tmp_path / "room.exr"
    fr.write_exr(path, env)
    out = tmp_path / "turn"
    assert main(["animate", str(sample_asset), "--rotate-env",
                 str(path), "--frames", "4", "--size", "128x128", "-o", f"{out}/",
                 "--quiet"]) == 0  # fmt: skip
    images = [fr.read_linear(out / f"frame_{i:05d}.png") for i in range(4)]
    # Frame 0: lit from -x; frame 2 (turned 180 degrees): lit from +x.
    assert images[0][:, :64].mean() > 1.5 * images[0][:, 64:].mean()
    assert images[2][:, 64:].mean() > 1.5 * images[2][:, :64].mean()


def test_bad_arguments_are_refused_before_work(
    sample_face: fr.RelightableFace, tmp_path: Path
) -> None:
    with pytest.raises(fr.InputError, match="orbit_light"):
        animate(sample_face, tmp_path / "x.mp4", progress=False)
    with pytest.raises(fr.InputError, match="even"):
        animate(sample_face, tmp_path / "x.mp4", orbit_light=True, size=(101, 100),
                progress=False)  # fmt: skip
    with pytest.raises(fr.InputError, match="formats written"):
        animate(sample_face, tmp_path / "x.avi", orbit_light=True, progress=False)
    with pytest.raises(fr.InputError, match="frames"):
        animate(sample_face, tmp_path / "x.gif", orbit_light=True, frames=0, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_orbit_lights_sweep_from_minus_x_to_plus_x() -> None:
    lights = orbit_lights(5, arc_deg=180.0, elevation_deg=0.0)
    xs = [light.direction[0] for light in (ls[0] for ls in lights)]
    assert xs[0] == pytest.approx(-1.0) and xs[-1] == pytest.approx(1.0)
    assert lights[2][0].direction == pytest.approx((0.0, 0.0, 1.0))


@pytest.mark.parametrize("name", ["cut.mp4", "cut.gif", "cut/"])
def test_an_interrupted_animation_leaves_nothing(
    sample_face: fr.RelightableFace, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    import facerelight.animate as animate_module

    real = animate_module._frames

    def two_then_interrupt(*args: object):  # type: ignore[no-untyped-def]
        frames = real(*args)  # type: ignore[arg-type]
        yield next(frames)
        yield next(frames)
        raise KeyboardInterrupt

    monkeypatch.setattr(animate_module, "_frames", two_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        animate(sample_face, f"{tmp_path}/{name}", orbit_light=True, frames=10, size=(64, 64),
                progress=False)  # fmt: skip
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("size", [(1, 1), (2, 2), (1, 7), (5, 1)])
def test_a_gif_of_tiny_frames(sample_face: fr.RelightableFace, tmp_path: Path, size) -> None:
    # Was: exit 1, "ValueError: all the input array dimensions ..." fitting the
    # palette (k-means on one pixel).
    out = animate(sample_face, tmp_path / "tiny.gif", orbit_light=True, frames=3, size=size,
                  progress=False)  # fmt: skip
    frames, _, _ = _decode(out)
    assert len(frames) == 3 and frames[0].shape == (size[1], size[0], 3)


def test_a_gif_of_few_colours_keeps_each_colour() -> None:
    from facerelight.animate import _Palette

    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[:, 3:] = (200, 40, 10)
    rgb[0, 0] = (7, 130, 250)
    palette = _Palette(rgb)
    colours = {tuple(c) for c in palette.argb[:, 1:].tolist()}
    assert {(0, 0, 0), (200, 40, 10), (7, 130, 250)} <= colours
    # Each pixel within the 5-bit lookup's step of its colour.
    got = palette.argb[palette.indices(rgb)][:, :, 1:]
    assert np.abs(got.astype(int) - rgb).max() <= 8


def test_the_output_kind_is_what_was_asked(sample_asset: Path, tmp_path: Path) -> None:
    # Was: PNG frames written, exit 0, into the folder x.mp4 and into a new
    # folder for a name with no extension.
    def run(out: str, *extra: str) -> int:
        return main(["animate", str(sample_asset), "--orbit-light", "--frames", "2",
                     "--size", "32x32", "-o", out, "--quiet", *extra])  # fmt: skip

    video_folder = tmp_path / "x.mp4"
    video_folder.mkdir()
    assert run(str(video_folder)) == 2
    assert run(str(video_folder), "--overwrite") == 2
    assert list(video_folder.iterdir()) == []
    assert run(str(tmp_path / "name")) == 2
    assert run(str(tmp_path / "name.avi")) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mp4"]
    # Frames only where a folder is named as such: a final slash, or an
    # existing folder with no extension.
    assert run(f"{tmp_path / 'frames'}/") == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run(str(empty)) == 0
    names = ["frame_00000.png", "frame_00001.png"]
    for folder in (tmp_path / "frames", empty):
        assert sorted(p.name for p in folder.iterdir()) == names


def test_the_output_kind_is_said_when_refused(sample_asset: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    (tmp_path / "x.mp4").mkdir()
    for out, expected in (
        ("x.mp4", "output: x.mp4 is a folder"),
        ("name", "output: name has no extension; the formats written are .mp4, .gif and numbered"),
    ):
        res = subprocess.run(
            [sys.executable, "-m", "facerelight", "animate", str(sample_asset), "--orbit-light",
             "--frames", "2", "--size", "32x32", "-o", out, "--quiet"],
            cwd=tmp_path, capture_output=True, text=True,
        )  # fmt: skip
        assert res.returncode == 2, res.stderr
        (line,) = res.stderr.splitlines()
        assert line.startswith(f"facerelight animate: error: {expected}"), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mp4"]


def test_each_frame_is_relight_of_its_inputs(
    sample_face: fr.RelightableFace, tmp_path: Path
) -> None:
    """An orbit's EXR frames and a turning room's: each is, bit for bit, the
    frame relight() draws of the same light, or of the map turned as far
    (the frames go through one renderer's stream; each depends only on its
    inputs)."""
    size = (96, 64)
    folder = animate(sample_face, f"{tmp_path / 'orbit'}/", orbit_light=True, frames=4,
                     size=size, frame_format="exr", progress=False)  # fmt: skip
    for i, lights in enumerate(orbit_lights(4)):
        got = fr.read_linear(folder / f"frame_{i:05d}.exr")
        want = fr.relight(sample_face, lights, size=size)
        assert np.array_equal(got, want[..., :3]), i
    env = np.full((64, 128, 3), 0.002, np.float32)
    env[24:36, 26:38] = 60.0
    folder = animate(sample_face, f"{tmp_path / 'turn'}/", env=env, frames=4, size=size,
                     frame_format="exr", progress=False)  # fmt: skip
    frames = [fr.read_linear(folder / f"frame_{i:05d}.exr") for i in range(4)]
    for i, got in enumerate(frames):
        want = fr.relight(sample_face, env=env, env_rotate_deg=90.0 * i, size=size)
        assert np.array_equal(got, want[..., :3]), i
    # The turn is in the image: a quarter turn moves the light, a whole one brings it back.
    assert not np.array_equal(frames[0], frames[1])
    assert np.abs(frames[0] - frames[2]).max() > 0.05
