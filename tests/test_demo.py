"""`facerelight demo`, run as a user runs it, writes what the README says:
out/asset/ (the relightable face, with pictures of each stage in
out/asset/figures/), out/relit_*.png, out/side_by_side.png and
out/scores.json, with the README's scores. One run (about 6 s here) serves
every test of this file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import facerelight as fr
from facerelight.data import sample_capture_dir, sample_face_obj
from facerelight.evaluate import evaluate_images
from facerelight.io.asset import RelightableFace
from facerelight.io.images import read_linear, read_mask

CAP = sample_capture_dir()
LIGHTS = ("side30", "below20", "two_lights")
# README, "Headline numbers" (and docs/accuracy.md, from benches/results/acquisition.md):
# skin PSNR under the flash (all skin, unclipped skin) and relit.
README_PSNR = {
    "flash": 53.8,
    "flash_unclipped": 69.0,
    "side30": 33.6,
    "below20": 37.1,
    "two_lights": 34.0,
}
FIGURES = ("detail_texture", "probe_classification", "reflectance_map", "shaded_face")


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "out"
    res = subprocess.run(
        [sys.executable, "-m", "facerelight.cli", "demo", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    return out


def _png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img


def test_demo_writes_what_the_readme_says(demo):
    names = sorted(p.relative_to(demo).as_posix() for p in demo.rglob("*") if p.is_file())
    expected = {f"relit_{n}.png" for n in LIGHTS} | {"side_by_side.png", "scores.json"}
    assert expected <= set(names), names
    assert {f"asset/figures/{f}.png" for f in FIGURES} <= set(names), names
    # The asset loads (validated on load) and relights.
    face = RelightableFace.load(demo / "asset")
    size = face.camera.size
    assert face.detail.shape[:2] == (size[1], size[0])
    # Three rows (the validation lights) of five tiles: photo, shaded, detail, relit, reference.
    assert _png(demo / "side_by_side.png").shape == (3 * size[1], 5 * size[0], 3)
    for n in LIGHTS:
        assert _png(demo / f"relit_{n}.png").shape[:2] == (size[1], size[0])


def test_demo_scores_are_the_readme_ones_and_its_renders(demo):
    scores = json.loads((demo / "scores.json").read_text())
    assert set(scores["lights"]) == set(README_PSNR)
    for name, psnr in README_PSNR.items():
        assert scores["lights"][name]["skin"]["psnr"] == pytest.approx(psnr, abs=0.15), name
    assert scores["acquisition_seconds"]["total"] > 0
    # The written relit pictures are the scored renders (to their 8-bit rounding).
    skin = read_mask(CAP / "skin_mask.png")
    for name in LIGHTS:
        img = read_linear(demo / f"relit_{name}.png", "relit")
        face = _png(demo / f"relit_{name}.png")[..., 3] > 127
        ref = read_linear(CAP / f"{name}.png", "reference")
        s = evaluate_images(img[..., :3], ref, skin, face)["skin"]["psnr"]
        assert s == pytest.approx(scores["lights"][name]["skin"]["psnr"], abs=0.1), name


def test_figures_are_the_stages_at_their_sizes_and_not_blank(demo):
    face = RelightableFace.load(demo / "asset")
    w, h = face.camera.size
    probe_h, probe_w = _png(CAP / "probe.png").shape[:2]
    cells = int(round(180.0 / face.map_res_deg))
    sizes = {
        "detail_texture": (h, w),
        "shaded_face": (h, w),
        "probe_classification": (probe_h, probe_w),
        "reflectance_map": (cells, cells),
    }
    for name, shape in sizes.items():
        img = _png(demo / "asset" / "figures" / f"{name}.png")
        assert img.shape[:2] == shape, name
        assert img.dtype == np.uint8
        assert img.std() > 20 and len(np.unique(img)) > 30, name
    # The shaded face is the face: lit inside its projection, black outside.
    inside = fr.Renderer(size=(w, h)).gbuffer(fr.Mesh.load(sample_face_obj()), face.camera).coverage
    lit = _png(demo / "asset" / "figures" / "shaded_face.png").max(axis=2) > 0
    assert (lit & inside).sum() > 0.95 * inside.sum()
    assert (lit & ~inside).sum() < 0.01 * lit.sum()
    # The detail texture differs from 1 (neutral) on the face.
    detail = _png(demo / "asset" / "figures" / "detail_texture.png").astype(np.float64)
    assert detail[inside].std() > 2 * detail[~inside].std()


def test_the_side_by_side_is_the_readmes_picture(demo):
    # docs/side_by_side.png is made by benches/figures.py through the demo's
    # own functions; the main job's frames depend only on their inputs, so
    # on the adapter the docs' picture names it is the same pixels. Another
    # adapter rounds and rasterises edges otherwise: at most 1 % of pixels
    # more than 8 levels apart.
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    from _figure import SOURCE, png_text, render_source

    docs = Path(__file__).resolve().parents[1] / "docs" / "side_by_side.png"
    made, shown = _png(demo / "side_by_side.png"), _png(docs)
    assert made.shape == shown.shape
    diff = np.abs(made.astype(np.int16) - shown.astype(np.int16)).max(axis=2)
    if png_text(docs).get(SOURCE) == render_source(fr.Renderer(size=(8, 8)).adapter):
        assert int((diff > 0).sum()) == 0, "run python benches/figures.py --only side_by_side"
    else:
        assert float((diff > 8).mean()) <= 0.01
