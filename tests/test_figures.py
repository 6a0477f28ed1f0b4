"""The figures of docs/ are what ``python benches/figures.py`` makes: the
plots drawn again from the stored results, the pictures (the main job's
side-by-side, the faces under the environment maps, the live view's
screenshot) rendered again. One run of the command, into a temporary
folder (about 15 s here), serves every test of this file."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
COMMAND = ROOT / "benches" / "figures.py"
sys.path.insert(0, str(ROOT / "benches"))
from _figure import SOURCE, png_text  # noqa: E402

PLOTS = ("pareto", "accuracy_vs_angle", "env_tradeoff")
RENDERS = ("side_by_side", "env_faces")
SCREENSHOTS = ("viewer",)
# The live view prints the server's time for the frame on the line under
# its 512² image (16 px from the page's corner): that line, in the
# screenshot's pixels, is the one part of the page that is not a function
# of its inputs.
FRAME_TIME_LINE = (slice(528, 558), slice(0, 528))
# The image itself in the screenshot.
FRAME = (slice(16, 528), slice(16, 528))
# Where what made the docs' figure (its Source chunk) is not what is
# installed here, pixels may move without the figure being stale, and a
# bound takes the place of equality: (largest fraction of pixels, levels of
# 255 a pixel may differ by and not count).
# - plots: another matplotlib or FreeType rasterises the text (and its
#   anti-aliased edges) differently, where a moved point or line of the
#   data changes whole marks (the Pareto plot made before the stored
#   results of today differs on 4.7 % of its pixels by more than 32 levels);
BOUND_PLOT = (0.02, 32)
# - renders: another adapter rounds and rasterises triangle edges otherwise
#   (a level or two inside, silhouette pixels more);
BOUND_RENDER = (0.01, 8)
# - the screenshot: another Chromium sets the page's fonts and controls
#   differently (about 6 % of the page is text and controls); the frame it
#   shows is the server's PNG, decoded, held to the renders' bound.
BOUND_SCREENSHOT = (0.08, 16)


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("figures")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    res = subprocess.run(
        [sys.executable, str(COMMAND), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def _pixels(path: Path) -> NDArray[np.uint8]:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return np.asarray(img)


def differences(name: str, made: Path) -> list[str]:
    """What differs between the figure `name` just made and the one in
    docs/, in words (nothing when the docs' figure is what the command makes)."""
    new_path, old_path = made / f"{name}.png", DOCS / f"{name}.png"
    if not old_path.is_file():
        return [f"no {old_path}"]
    new, old = _pixels(new_path), _pixels(old_path)
    if new.shape != old.shape:
        return [f"{name}: {old.shape} in docs/, {new.shape} made"]
    diff = np.abs(new.astype(np.int16) - old.astype(np.int16))
    diff = diff.max(axis=-1) if diff.ndim == 3 else diff
    made_with = png_text(old_path).get(SOURCE)
    if made_with is None:
        return [f"{name}: docs/ holds a figure benches/figures.py did not make (no {SOURCE})"]
    same_source = png_text(new_path).get(SOURCE) == made_with
    if name in SCREENSHOTS:
        if same_source:
            diff[FRAME_TIME_LINE] = 0
        else:
            return _within(name, diff, BOUND_SCREENSHOT) + _within(
                f"{name}'s frame", diff[FRAME], BOUND_RENDER
            )
    elif not same_source:
        return _within(name, diff, BOUND_PLOT if name in PLOTS else BOUND_RENDER)
    n = int((diff > 0).sum())
    return [f"{name}: {n} pixels differ (up to {int(diff.max())} levels)"] if n else []


def _within(name: str, diff: NDArray[np.int16], bound: tuple[float, int]) -> list[str]:
    fraction, levels = bound
    off = float((diff > levels).mean())
    if off <= fraction:
        return []
    return [
        f"{name}: {off:.2%} of pixels differ by more than {levels} levels (bound {fraction:.0%})"
    ]


@pytest.mark.parametrize("name", PLOTS + RENDERS + SCREENSHOTS)
def test_the_docs_figure_is_what_the_command_makes(made: Path, name: str) -> None:
    assert differences(name, made) == [], (
        f"docs/{name}.png is stale: run python benches/figures.py --only {name}"
    )


def test_the_command_makes_every_figure_the_docs_show(made: Path) -> None:
    shown = {p.stem for p in DOCS.glob("*.png")}
    assert shown == {p.stem for p in made.glob("*.png")} == set(PLOTS + RENDERS + SCREENSHOTS)
    # One copy of each figure: results/ holds measurements, docs/ the figures.
    assert list((ROOT / "benches" / "results").glob("*.png")) == []


def test_an_unknown_figure_is_refused_before_anything_is_made(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, str(COMMAND), "--out", str(tmp_path / "out"), "--only", "pareto", "nope"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert res.returncode == 2
    assert "--only: no figure nope" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()
