"""The README and docs/ say what is true: their code blocks run on the bundled
sample, their links lead somewhere, their measured tables are the stored
results (``benches/docs.py --check``), and the README's headline scores are
the ones the demo pins (``tests/test_demo.py``)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import cv2
import pytest

import facerelight as fr
from facerelight.data import sample_capture_dir
from test_demo import README_PSNR

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
PAGES = sorted((ROOT / "docs").glob("*.md"))


def _block(text: str, marker: str) -> str:
    """The fenced block right after ``<!-- quick start: MARKER -->``."""
    m = re.search(rf"<!-- quick start: {marker} -->\n```\w+\n(.*?)```", text, re.S)
    assert m, f"no quick start block {marker!r} in the README"
    return m.group(1)


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, re.S)


def _docs_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_bench_docs", ROOT / "benches" / "docs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_two_commands_are_the_ones_scripts_and_ci_run() -> None:
    block = README.split("## Two commands", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    commands = [line.split("#", 1)[0].strip() for line in block.splitlines()]
    assert commands == ["bash scripts/main.sh", "bash scripts/test.sh"]
    assert "bash scripts/test.sh" in (ROOT / ".ci" / "run").read_text()
    for script in ("main.sh", "test.sh"):
        assert (ROOT / "scripts" / script).is_file()


def test_python_quick_start_runs(tmp_path, monkeypatch) -> None:
    code = _block(README, "python")
    assert len(code.strip().splitlines()) <= 12, "the quick start is about ten lines"
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md (quick start)", "exec"), {"__name__": "__readme__"})
    face = fr.RelightableFace.load(tmp_path / "me.face")
    w, h = face.camera.size
    relit = cv2.imread(str(tmp_path / "relit.png"), cv2.IMREAD_UNCHANGED)
    assert relit is not None and relit.shape[:2] == (h, w)
    assert relit[..., :3].std() > 10  # a face, not a blank image


def test_cli_quick_start_runs(tmp_path) -> None:
    """The block as written, from a folder laid out like the checkout (its
    data folder the installed package's), ``facerelight`` being this
    interpreter's CLI."""
    code = _block(README, "sh")
    (tmp_path / "python" / "facerelight").mkdir(parents=True)
    (tmp_path / "python" / "facerelight" / "data").symlink_to(sample_capture_dir().parent)
    script = f'facerelight() {{ "{sys.executable}" -m facerelight "$@"; }}\nset -euo pipefail\n'
    res = subprocess.run(
        ["bash", "-c", script + code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ},
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "me.face" / "params.json").is_file()
    scores = json.loads(res.stdout)
    psnr = scores["skin"]["psnr"]
    assert psnr == pytest.approx(README_PSNR["side30"], abs=0.5), scores


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_python_blocks_in_docs_run(page: Path, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    for i, code in enumerate(_python_blocks(page.read_text())):
        exec(compile(code, f"{page.name} (block {i + 1})", "exec"), {"__name__": "__docs__"})


def test_headline_scores_are_the_ones_the_demo_pins() -> None:
    table = README.split("## Headline numbers", 1)[1].split("\n## ", 1)[0]
    relit = " / ".join(f"{README_PSNR[n]:.1f}" for n in ("side30", "below20", "two_lights"))
    assert f"| {relit} dB" in table, table
    assert f"{README_PSNR['flash']:.1f} dB ({README_PSNR['flash_unclipped']:.1f} dB" in table


def test_docs_are_the_stored_results() -> None:
    """Each measured page's tables are what benches/results holds, and its
    prose quotes no number that no result holds."""
    problems = _docs_script().update(check=True)
    assert not problems, "\n".join(problems)


def _anchors(markdown: str) -> set[str]:
    """GitHub's anchors of a page's headings."""
    out = set()
    for heading in re.findall(r"^#+ (.+)$", markdown, re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        out.add(slug)
    return out


@pytest.mark.parametrize("page", [ROOT / "README.md", *PAGES], ids=lambda p: p.name)
def test_links_lead_somewhere(page: Path) -> None:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"\w+://", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.name}: {target} does not exist"
        if anchor:
            assert anchor in _anchors(dest.read_text()), f"{page.name}: no #{anchor} in {path}"


def test_the_package_docstrings_example_runs(tmp_path, monkeypatch) -> None:
    """The example at the top of the API reference (``facerelight.__doc__``)."""
    doc = fr.__doc__ or ""
    after = doc.split("on the bundled sample:\n\n", 1)[1].splitlines()
    lines = []
    for line in after:  # the indented block
        if line and not line.startswith("    "):
            break
        lines.append(line[4:])
    code = "\n".join(lines)
    assert "fr.relight" in code, code
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "facerelight.__doc__", "exec"), {"__name__": "__doc__"})
    assert (tmp_path / "relit.png").is_file()


def test_the_presets_table_is_the_presets() -> None:
    page = (ROOT / "docs" / "tradeoff.md").read_text()
    rows = dict(re.findall(r"^\| `(\w+)` \| (.+)$", page, re.M))
    assert set(rows) == set(fr.PRESETS), rows
    for name, p in fr.PRESETS.items():
        row = rows[name]
        lighting = {"pixel": "per-pixel", "vertex": "per-vertex"}[p.lighting]
        want = [
            f"{lighting}, shadows {p.shadow_map_size} + PCF {p.pcf_radius} |",
            f"map {p.map_res_deg:g}°, ≤ {p.fit_max_iter} iterations, tol {p.fit_tol:.0e}",
            f"{p.fit_pixels} pixels" if p.fit_pixels else "all pixels",
            f"model {p.specular_model} |",
        ]
        for part in want:
            assert part.replace("e-03", "e-3") in row, (name, part, row)
        assert (p.target, p.shadow_caster_error, p.detail_format) == ("rgba16f", 1.0, "rgba16f")
        assert p.shadows and p.mesh_triangles is None and p.detail_reference == "phong"
