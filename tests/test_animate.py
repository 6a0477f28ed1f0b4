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
    folder = animate(sample_face, tmp_path / "frames", orbit_light=True, frames=5,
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


@pytest.mark.parametrize("name", ["cut.mp4", "cut.gif", "cut"])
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
        animate(sample_face, tmp_path / name, orbit_light=True, frames=10, size=(64, 64),
                progress=False)  # fmt: skip
    assert list(tmp_path.iterdir()) == []
