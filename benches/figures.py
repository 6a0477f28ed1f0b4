"""Every figure of docs/, made anew: the plots from the results stored in
``benches/results`` (no measurement is rerun), the pictures rendered again
from their inputs.

| figure | drawn by | from |
|---|---|---|
| ``pareto.png`` | ``tradeoff.plot`` | ``results/tradeoff.csv`` |
| ``accuracy_vs_angle.png`` | ``light_sweep.figure`` | ``results/light_sweep.json``, beside ``light_sweep_paper_model.json`` |
| ``env_tradeoff.png`` | ``env_lights.tradeoff_figure`` | ``results/env_lights.json`` |
| ``side_by_side.png`` | ``facerelight.demo.side_by_side`` (the main job's picture) | the sample acquired now, relit under its validation lights |
| ``env_faces.png`` | ``env_lights.faces_figure`` | the sample acquired now, relit under each map of ``shared/data/envs`` (auto and dense) beside its photograph |
| ``viewer.png`` | ``viewer.screenshot`` (the path ``viewer.py``'s screenshot takes) | the sample's live view in headless Chromium |

The acquisition and every frame depend only on their inputs, and the plots
carry no date or software version in their bytes: on the same packages,
adapter and browser a rerun writes the same pixels, but for the frame time
the live view prints under its image. Each PNG's ``Source`` text chunk names
what its pixels depend on besides the inputs (``_figure.py``).

    python benches/figures.py [--out DIR] [--only NAME ...]
"""  # noqa: E501

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
sys.path.insert(0, str(HERE))


class _Sample:
    """The sample acquired once (library defaults), for the pictures that need it."""

    def __init__(self) -> None:
        self._acquisition: Any = None

    @property
    def acquisition(self) -> Any:
        if self._acquisition is None:
            from facerelight.acquisition.pipeline import acquire_sample

            self._acquisition = acquire_sample()
        return self._acquisition


def _pareto(path: Path, sample: _Sample) -> None:
    import tradeoff

    tradeoff.plot(path, tradeoff.read_table(RESULTS / "tradeoff.csv"))


def _accuracy_vs_angle(path: Path, sample: _Sample) -> None:
    import light_sweep

    result = json.loads((RESULTS / "light_sweep.json").read_text())
    before = json.loads((RESULTS / "light_sweep_paper_model.json").read_text())
    light_sweep.figure(result, path, before)


def _env_tradeoff(path: Path, sample: _Sample) -> None:
    import env_lights

    env_lights.tradeoff_figure(json.loads((RESULTS / "env_lights.json").read_text())["rows"], path)


def _side_by_side(path: Path, sample: _Sample) -> None:
    from _figure import render_source, write_with_source

    from facerelight import demo
    from facerelight.rendering.renderer import Renderer

    a = sample.acquisition
    r = Renderer(size=a.face.camera.size, target="rgba16f")
    sheet = demo.side_by_side(a, demo.validation_frames(a, r))
    write_with_source(path, demo.encode_png(sheet, path), render_source(r.adapter))


def _env_faces(path: Path, sample: _Sample) -> None:
    import env_lights

    from facerelight.rendering.renderer import Renderer

    face = sample.acquisition.face
    r = Renderer(size=face.camera.size, target="rgba16f")
    env_lights.faces_figure(env_lights.face_images(face, r), path, r.adapter)


def _viewer(path: Path, sample: _Sample) -> None:
    import viewer

    viewer.screenshot(sample.acquisition.face, path)


# Name (the file under docs/, without .png) -> what draws it.
FIGURES: dict[str, Callable[[Path, _Sample], None]] = {
    "pareto": _pareto,
    "accuracy_vs_angle": _accuracy_vs_angle,
    "env_tradeoff": _env_tradeoff,
    "side_by_side": _side_by_side,
    "env_faces": _env_faces,
    "viewer": _viewer,
}


def _missing_inputs(names: Sequence[str]) -> list[str]:
    """What the asked figures need that is not here, in words."""
    import env_lights

    need = []
    if "env_faces" in names:
        for name in env_lights.ENVS:
            for p in (
                env_lights.SHARED / "envs" / f"{name}.exr",
                env_lights.SHARED / "james_flash" / "env" / f"{name}.png",
            ):
                if not p.is_file():
                    need.append(f"env_faces: no {p} (set FACERELIGHT_SHARED_DATA)")
    if "viewer" in names:
        sys.path.insert(0, str(ROOT / "tests"))
        from browser import CHROMEDRIVER, CHROMIUM

        need += [f"viewer: no {p}" for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    return need


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs", help="folder (default docs/)")
    p.add_argument(
        "--only",
        nargs="+",
        metavar="NAME",
        help=f"these figures only, of: {', '.join(FIGURES)}",
    )
    args = p.parse_args(argv)
    names = list(args.only or FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        p.error(f"--only: no figure {', '.join(unknown)} (figures: {', '.join(FIGURES)})")
    missing = _missing_inputs(names)
    if missing:
        p.error("; ".join(missing))
    if args.out.exists() and not args.out.is_dir():
        p.error(f"--out: {args.out} is not a folder")
    args.out.mkdir(parents=True, exist_ok=True)
    sample = _Sample()
    for name in names:
        t0 = time.perf_counter()
        path = args.out / f"{name}.png"
        FIGURES[name](path, sample)
        print(f"{path}  ({time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
