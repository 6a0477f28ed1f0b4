"""``benches/docs.py --check`` ties each number the pages' prose quotes to one
result: a copy of a page, its results and its ties in a temporary folder,
then a last digit mistyped, a number left untied, a whole-number quantity
mistyped and a result measured before the code it measures changed."""

from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent

PAGE = """# A page

The fit from 200 random starts scores 33.6 dB (section 4.2, 2026), and the
flash is found 0.045° from the truth in 3 runs.

1. a list item
"""

TIES = """
[[tie]]
page = "page.md"
number = "200"
context = "The fit from {} random starts"
result = "fit.json"
key = "/starts"

[[tie]]
page = "page.md"
number = "33.6"
context = "from 200 random starts scores {} dB (section 4.2,"
result = "fit.json"
key = "/psnr/side30"

[[tie]]
page = "page.md"
number = "0.045"
context = "flash is found {}° from the"
result = "acquisition.md"
key = "flash direction error | measured"

[[tie]]
page = "page.md"
number = "3"
context = "truth in {} runs"
why = "the bench's number of runs, a setting"
"""


def _docs() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_bench_docs", ROOT / "benches" / "docs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


docs = _docs()


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    (tmp_path / "results").mkdir()
    (tmp_path / "page.md").write_text(PAGE)
    (tmp_path / "ties.toml").write_text(TIES)
    fit = {"meta": {"commit": "0000000"}, "starts": 200, "psnr": {"side30": 33.5849}}
    (tmp_path / "results" / "fit.json").write_text(json.dumps(fit))
    (tmp_path / "results" / "acquisition.md").write_text(
        "# Acquisition\n\n| | measured | target |\n|---|---|---|\n"
        "| flash direction error | 0.045° | < 1° |\n"
    )
    return tmp_path


def _problems(tree: Path) -> list[str]:
    return docs.update(
        check=True,
        root=tree,
        pages=["page.md"],
        results=tree / "results",
        ties=tree / "ties.toml",
    )


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def test_a_page_whose_numbers_are_their_results_passes(tree: Path) -> None:
    assert _problems(tree) == []


@pytest.mark.parametrize(
    ("printed", "typo"),
    [("33.6", "33.5"), ("33.6", "33.7"), ("0.045", "0.046"), ("0.045", "0.044")],
)
def test_a_last_digit_typo_of_a_quoted_number_fails(tree: Path, printed: str, typo: str) -> None:
    _edit(tree / "page.md", printed, typo)
    problems = _problems(tree)
    assert len(problems) == 1 and problems[0].startswith(f"page.md: {typo} ("), problems


def test_a_decimal_without_a_tie_fails(tree: Path) -> None:
    _edit(tree / "page.md", "in 3 runs.", "in 3 runs, in 0.66 s.")
    problems = _problems(tree)
    assert len(problems) == 1 and "0.66" in problems[0] and "tied to no result" in problems[0]


def test_a_whole_number_quantity_is_checked(tree: Path) -> None:
    """201 fails against its result; 33.6, whose context holds the 200, keeps its tie."""
    _edit(tree / "page.md", "200 random", "201 random")
    problems = _problems(tree)
    assert len(problems) == 1 and problems[0].startswith("page.md: 201 ("), problems
    assert "fit.json /starts is 200" in problems[0]


def test_a_whole_number_quantity_without_a_tie_fails(tree: Path) -> None:
    _edit(tree / "page.md", "in 3 runs.", "in 3 runs on 2 workers.")
    problems = _problems(tree)
    assert len(problems) == 1 and "2 (" in problems[0] and "tied to no result" in problems[0]


def test_years_list_numbers_and_sections_are_not_quantities() -> None:
    quoted = docs.quoted_numbers("page.md", PAGE)
    assert [q.number for q in quoted] == ["200", "33.6", "4.2", "0.045", "3"]
    assert docs.is_quantity("3", " dB") and docs.is_quantity("8", " shadowed lights")
    assert docs.is_quantity("14", " / 13 / 17 %") and docs.is_quantity("31", "–117° from")
    assert not docs.is_quantity("8", "-bit detail") and not docs.is_quantity("2026", ")")


def test_a_difference_is_checked_against_its_two_keys(tree: Path) -> None:
    """0.6 dB over the other light: /psnr/side30 less /psnr/below20 (33.58 − 33.0)."""
    fit = json.loads((tree / "results" / "fit.json").read_text())
    fit["psnr"]["below20"] = 33.0
    (tree / "results" / "fit.json").write_text(json.dumps(fit))
    _edit(tree / "page.md", "in 3 runs.", "in 3 runs, 0.6 dB over the other light.")
    _edit(
        tree / "ties.toml",
        "[[tie]]",
        '[[tie]]\npage = "page.md"\nnumber = "0.6"\ncontext = "runs, {} dB over"\n'
        'result = "fit.json"\nkey = "/psnr/side30"\nminus = "/psnr/below20"\n\n[[tie]]',
    )
    assert _problems(tree) == []
    _edit(tree / "page.md", "0.6 dB", "0.7 dB")
    problems = _problems(tree)
    assert len(problems) == 1 and "less fit.json /psnr/below20 is 0.5849" in problems[0], problems


def test_a_tie_to_a_missing_key_or_file_fails(tree: Path) -> None:
    _edit(tree / "ties.toml", 'key = "/starts"', 'key = "/start"')
    _edit(tree / "ties.toml", 'result = "acquisition.md"', 'result = "acquisitions.md"')
    problems = _problems(tree)
    assert len(problems) == 2, problems
    assert "fit.json has no key '/start'" in problems[0]
    assert "no result benches/results/acquisitions.md" in problems[1]


def test_a_tie_that_fits_no_number_of_its_page_fails(tree: Path) -> None:
    _edit(tree / "page.md", "is found 0.045°", "lies 0.045°")
    problems = _problems(tree)
    assert any("0.045" in p and "tied to no result" in p for p in problems), problems
    assert any("the tie of 0.045" in p and "fits no number" in p for p in problems), problems


def test_the_helper_proposes_the_result_that_prints_as_the_number(tree: Path) -> None:
    _edit(tree / "page.md", "in 3 runs.", "in 3 runs; 200 random starts scored 33.58 dB.")
    proposed = docs.propose(tree, ["page.md"], tree / "results", tree / "ties.toml")
    entries = proposed.split("[[tie]]")[1:]
    assert len(entries) == 2, proposed
    assert 'result = "fit.json"' in entries[0] and 'key = "/starts"' in entries[0]
    assert 'number = "33.58"' in entries[1] and 'key = "/psnr/side30"' in entries[1]


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false", *args],
        cwd=repo,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()


def test_a_result_older_than_the_code_it_measures_is_listed(tmp_path: Path) -> None:
    """``fit`` records its commit, ``sweep`` does not (its own last commit
    stands in); both are older than the last change to fit.py, ``camera``
    measures code that has not changed since; ``old`` is a kept record."""
    _git(tmp_path, "init", "-q")
    results = tmp_path / "results"
    results.mkdir()
    (tmp_path / "fit.py").write_text("K = 1\n")
    (tmp_path / "camera.py").write_text("F = 1\n")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-q", "-m", "code")
    measured = _git(tmp_path, "rev-parse", "--short", "HEAD")
    (results / "fit.json").write_text(json.dumps({"meta": {"commit": measured}}))
    (results / "sweep.md").write_text("# Sweep\n\nno commit named here\n")
    (results / "camera.md").write_text(f"# Camera\n\ncommit {measured}, today\n")
    (results / "old.md").write_text(f"# Old\n\ncommit {measured}\n")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-q", "-m", "results")
    measures = {"fit": ("fit.py",), "sweep": ("fit.py",), "camera": ("camera.py",), "old": None}
    assert docs.stale_results(tmp_path, results, measures) == []
    (tmp_path / "fit.py").write_text("K = 2\n")
    _git(tmp_path, "commit", "-q", "-am", "the fit changes")
    stale = docs.stale_results(tmp_path, results, measures)
    assert [line.split(":")[0] for line in stale] == ["fit", "sweep"], stale
    assert "1 later commit(s)" in stale[0] and "the fit changes" in stale[0]
    assert "no commit recorded" in stale[1]
    # a result the mapping does not know is listed too
    (results / "new.md").write_text("# New\n")
    assert docs.stale_results(tmp_path, results, measures)[1].startswith("new: not in")


def test_stale_results_warn_and_fail_only_when_strict(monkeypatch, capsys) -> None:
    monkeypatch.setattr(docs, "update", lambda check=False: [])
    monkeypatch.setattr(docs, "stale_results", lambda: ["fit: measured before the fit"])
    assert docs.main(["--check"]) == 0
    assert "stale result: fit: measured before the fit" in capsys.readouterr().err
    assert docs.main(["--check", "--strict"]) == 1
