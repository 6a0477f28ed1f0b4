"""The measured pages of docs/ from the stored results of the benches.

Each measured page (``docs/performance.md``, ``docs/accuracy.md``,
``docs/tradeoff.md``) holds its tables between markers::

    <!-- results: benches/results/NAME (written by benches/docs.py; do not edit) -->
    ...
    <!-- end of results -->

and this script fills them from ``benches/results/``: a ``.md`` result is
copied with its headings moved down two levels; the criterion log
``criterion_frame_rate.txt`` becomes the frame-rate tables.

The prose around the markers (of README.md and every page in ``PAGES``) is
written by hand, and each quantity it prints is tied to the one result it
quotes in ``docs/numbers.toml``: a file of benches/results and a key in it
(a JSON pointer into a .json; ``row | column`` for a table cell of a .md, a
.csv or the criterion log's tables; ``text: WORDS`` for the number after
WORDS), found on the page by a few words of its context. The check fails
on a quantity with no tie, on a tie whose value, rounded as the page prints
the number (within half a unit of its last digit), is not the page's, on a
tie to a missing file or key and on a tie that fits no number of its page.
``--tie`` prints entries for the numbers that have none, the result whose
value prints as the number and whose file and key best match the sentence
filled in, the other candidates as comments, for a writer to check.

A quantity is a number printed with a decimal point or a thousands
separator, or a whole number followed by a unit (``UNITS``: "3 dB", "40 %",
"12°"), by ``x`` or ``×`` ("1.00×"), or by a count word (``COUNT_WORDS``)
straight after it or after one more word ("200 random starts", "8 shadowed
lights"); a list or a range ("13 / 17 %", "31–117°", "2, 4 and 8 lights")
counts as its last number does. Other whole numbers (years, list and
section numbers, versions, names such as "8-bit" or "512×512") are not
checked. Quantities that are not measurements are exempt: the constants in
``NOT_MEASURED``, and ties that say ``why`` (a setting, a target, a bound);
a tie marked ``unbacked`` is a measurement no stored result holds, listed
as a warning.

Each result records the commit it was measured at (``meta.commit`` or
``machine.commit`` in a .json, "commit HASH" in a .md or the log; where it
had uncommitted changes, the commit that stored it if no commit between
touched the code it measures); one that records none stands at its file's
last commit. ``MEASURES`` says what code each result measures, and a result
measured before the last commit to that code (or to its bench) is stale:
the check lists it as a warning, and fails on it only with ``--strict``.

    python benches/docs.py            # rewrite the tables from the results
    python benches/docs.py --check    # fail (exit 1) where the pages differ from
                                      # the results or a quoted number from its tie
    python benches/docs.py --tie      # propose ties for the untied numbers
    python benches/docs.py --api DIR  # the API reference (pdoc) into DIR

``_results.write`` runs the rewrite after each bench that stores its
results there, and ``scripts/test.sh`` runs the check and the API build.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import json
import os
import re
import statistics
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import tomllib

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benches" / "results"
DOCS = ROOT / "docs"
# The pages whose numbers are checked against the results.
PAGES = (
    "README.md",
    *(
        f"docs/{p}"
        for p in (
            "performance.md",
            "accuracy.md",
            "tradeoff.md",
            "method.md",
            "environments.md",
            "batch.md",
            "viewer.md",
        )
    ),
)

BEGIN = re.compile(
    r"<!-- results: benches/results/(?P<name>[\w.]+) "
    r"\(written by benches/docs\.py; do not edit\) -->\n"
    r"(?P<body>.*?)"
    r"<!-- end of results -->",
    re.S,
)

# Numbers that the pages quote and that are not measurements: the paper's
# section numbers, constants of the method and settings.
NOT_MEASURED = frozenset(
    {
        "4.1",  # the paper's sections
        "4.2",
        "1.5",  # the shadow lookup's normal offset, texels
        "7.8",  # the cornea's radius, mm
        "0.98",  # the level at which a photo's pixel counts as clipped
        "0.25",  # the presets' rule: within 0.25 dB / 1.0 dB of the most accurate point
        "1.0",
        "0.01",  # the G-buffer's reprojection target, px
        "2.5",  # the paper's fit robustness, %
        "2,048",  # sizes of shadow maps and meshes named as settings
        "1,024",
        "1,150",
        "12,228",  # the sample scan's triangles
        "106,111",  # the template head's triangles
        "1,143",  # the paper's simple model
        "0.5",  # --env-lights auto: the slack below the best count, dB
        "0.41",  # ... and what an error 10 dB below the model's costs, dB
    }
)

FENCE = re.compile(r"```.*?```", re.S)
CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"\]\([^)]*\)")


# -- the criterion log ----------------------------------------------------------

MESHES = (
    ("simple_1150tris", "simple (1,150)"),
    ("scanner_12228tris", "scanner (12,228)"),
    ("large_106111tris", "large (106,111)"),
)
SCENES = (
    ("1L", "1 light"),
    ("8L+OE", "8 lights + over-exposure"),
    ("8L+OE+shadows+eyes static", "8 shadowed lights + OE + eyes, static"),
    ("8L+OE+shadows+eyes moving", "the same, lights moving"),
)


def criterion_runs(text: str) -> list[dict[str, float]]:
    """Per run (``## run N``), each benchmark's median throughput (frames/s)."""
    runs: list[dict[str, float]] = []
    bench = None
    for line in text.splitlines():
        if line.startswith("## run"):
            runs.append({})
        elif line.startswith("frame_rate_512px/"):
            bench = line.split("/", 1)[1].strip()
        elif line.strip().startswith("thrpt:") and bench is not None and runs:
            values = re.findall(r"([\d.]+)\s+elem/s", line)
            runs[-1][bench] = float(values[1])
            bench = None
    return runs


def _cells(runs: list[dict[str, float]], key: str) -> list[float]:
    return [run[key] for run in runs]


def _joined(values: Iterable[float]) -> str:
    return " / ".join(f"{v:.0f}" for v in values)


def _cost(base: list[float], other: list[float]) -> str:
    """What the readback costs, % of the frame rate without it, per run."""
    return " / ".join(f"{100 * (1 - o / b):.0f}" for b, o in zip(base, other))


def _scene_name(mesh: str, scene: str, name: str) -> str:
    if mesh == "large_106111tris" and "eyes" in scene:
        return name.replace(" + eyes", "") + " ¹"
    return name


def criterion_tables(text: str) -> str:
    runs = criterion_runs(text)
    header = text.splitlines()[0].lstrip("# ").strip()
    n = len(runs)
    out = [
        f"The log: {header}. Frames per second, criterion's median "
        f"estimate, run 1 / … / run {n}; each frame waited for before the next is drawn:",
        "",
        "| mesh | scene | no readback | readback, float32 | readback, native "
        "| readback cost %, float32 | readback cost %, native |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for mesh, mesh_name in MESHES:
        for scene, scene_name in SCENES:
            base = _cells(runs, key_of(mesh, scene))
            f32 = _cells(runs, key_of(mesh, scene, ", readback"))
            native = _cells(runs, key_of(mesh, scene, ", readback native"))
            out.append(
                f"| {mesh_name} | {_scene_name(mesh, scene, scene_name)} | "
                f"{_joined(base)} | {_joined(f32)} | "
                f"{_joined(native)} | {_cost(base, f32)} | {_cost(base, native)} |"
            )
    out += [
        "",
        "Streamed, as `Renderer.stream()` reads frames: frame n + 1 is submitted before "
        "frame n is waited for or read back. The costs compare with the streamed frame "
        "rate without readback and with the waited one above:",
        "",
        "| mesh | scene | no readback | readback, float32 | readback, native "
        "| cost % of streamed, float32 | cost % of streamed, native "
        "| cost % of waited, float32 | cost % of waited, native |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for mesh, mesh_name in MESHES:
        for scene, scene_name in SCENES:
            waited = _cells(runs, key_of(mesh, scene))
            s = _cells(runs, key_of(mesh, scene, ", stream"))
            s32 = _cells(runs, key_of(mesh, scene, ", stream, readback"))
            snat = _cells(runs, key_of(mesh, scene, ", stream, readback native"))
            out.append(
                f"| {mesh_name} | {_scene_name(mesh, scene, scene_name)} | "
                f"{_joined(s)} | {_joined(s32)} | "
                f"{_joined(snat)} | {_cost(s, s32)} | {_cost(s, snat)} | "
                f"{_cost(waited, s32)} | {_cost(waited, snat)} |"
            )
    out += [
        "",
        "With the half-float detail texture (the library's default) instead of the "
        "8-bit one, one light, no readback:",
        "",
        "| mesh | 8-bit detail | half-float detail | ratio (median) |",
        "|---|---:|---:|---:|",
    ]
    for mesh, mesh_name in MESHES:
        eight = _cells(runs, key_of(mesh, "1L"))
        half = _cells(runs, key_of(mesh, "1L", ", half detail"))
        ratio = statistics.median(e / h for e, h in zip(eight, half))
        out.append(f"| {mesh_name} | {_joined(eight)} | {_joined(half)} | {ratio:.2f} |")
    out += ["", "¹ The template head has no landmarks: its eyes rows draw no eyes."]
    return "\n".join(out)


def key_of(mesh: str, scene: str, suffix: str = "") -> str:
    """The criterion benchmark's name under ``frame_rate_512px/``."""
    return f"{mesh}/{scene}{suffix}"


# -- the pages ------------------------------------------------------------------


def generated(name: str, results: Path = RESULTS) -> str:
    """The text that goes between the markers for ``benches/results/NAME``."""
    path = results / name
    text = path.read_text()
    if name == "criterion_frame_rate.txt":
        return criterion_tables(text)
    if path.suffix != ".md":
        raise ValueError(f"benches/results/{name}: only .md results and the criterion log")
    # Headings two levels down, so the result's title sits under the page's.
    return re.sub(
        r"^(#+) ", lambda m: "#" * min(len(m.group(1)) + 2, 6) + " ", text.rstrip(), flags=re.M
    )


def render(page: str, results: Path = RESULTS) -> str:
    """``page`` with every results block filled from the results."""

    def fill(m: re.Match[str]) -> str:
        head = m.group(0).split("\n", 1)[0]
        return f"{head}\n{generated(m.group('name'), results)}\n<!-- end of results -->"

    return BEGIN.sub(fill, page)


# -- the numbers the prose quotes -------------------------------------------------

# Where each quoted number's result is named: one [[tie]] a number.
TIES = DOCS / "numbers.toml"

# What a whole number must be followed by to count as a quantity: a unit, or
# a count word right after it or after one more word ("200 random starts").
UNITS = frozenset({"dB", "%", "°", "ms", "s", "px", "mm", "MB", "MiB", "GiB", "KiB", "Hz", "fps"})
COUNT_WORDS = frozenset(
    {
        "bits",
        "blocks",
        "bytes",
        "captures",
        "cores",
        "CPUs",
        "directions",
        "faces",
        "fits",
        "frames",
        "images",
        "items",
        "iterations",
        "landmarks",
        "levels",
        "lights",
        "megapixels",
        "passes",
        "photos",
        "pixels",
        "rays",
        "regions",
        "rounds",
        "runs",
        "samples",
        "seeds",
        "starts",
        "taps",
        "texels",
        "threads",
        "triangles",
        "vertices",
        "workers",
    }
)
ANY_NUMBER = re.compile(
    r"(?<![\w.])(?<!e-)(?<!\^)(?<!\^-)(?<!\^−)(\d{1,3}(?:,\d{3})+(?:\.\d+)?|\d+\.\d+|\d+)"
    r"(?=[x×](?![\w])|(?![\w]|[.,]\d|-\d|:\d|/\d))"
)
# the rest of a list or a range ("13 / 17 %", "31–117°", "2, 4 and 8 lights"),
# whose numbers are quantities if its last one is
_CHAIN = re.compile(r"^(?:(?: ?/ ?|–|-|, | and | to | or )\d(?:[\d.,]*\d)?)+")
_AFTER_INTEGER = re.compile(r" ?([^\s\w]|\w+)(?: (\w+))?")
_CONTEXT_WORDS = 4
_VALUE = re.compile(r"[−-]?(?<![\w.])(?:\d{1,3}(?:,\d{3})+(?:\.\d+)?|\d+\.\d+|\d+)(?!\d|(?!x)\w)")


def _blanked(text: str) -> str:
    """``text`` with what is not prose (the results blocks, code, link targets)
    blanked to spaces, newlines kept, so positions stay the page's."""

    def blank(m: re.Match[str]) -> str:
        return re.sub(r"[^\n]", " ", m.group(0))

    for pattern in (BEGIN, FENCE, CODE):
        text = pattern.sub(blank, text)
    return LINK.sub(lambda m: "]" + " " * (len(m.group(0)) - 1), text)


def _squeezed(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def is_quantity(number: str, after: str) -> bool:
    """Whether a number printed as ``number``, with ``after`` the text that
    follows it, is a quantity whose value the check ties to a result."""
    if "." in number or "," in number:
        return True
    after = _CHAIN.sub("", _squeezed(after))
    if after[:1] in ("x", "×") and not after[1:2].isalnum():
        return True
    m = _AFTER_INTEGER.match(after)
    if m is None or (m.group(0)[:1] != " " and m.group(1) not in UNITS):
        return False
    # a unit straight after ("3 dB", "40 %", "12°"); a count word after it or one
    # word on ("200 random starts"); an en dash or hyphen joins a range or a
    # compound ("8-bit"), which is a setting's name
    return m.group(1) in UNITS or m.group(1) in COUNT_WORDS or m.group(2) in COUNT_WORDS


class Quoted(NamedTuple):
    """One number in a page's prose, as printed, with the words around it."""

    page: str
    number: str
    before: str  # the page's prose before the number, whitespace squeezed
    after: str
    start: int  # where it is in the page
    before_n: str = ""  # the prose next to it, its numbers as "#"
    after_n: str = ""

    def context(self, words: int = _CONTEXT_WORDS) -> str:
        """A few words of prose either side, ``{}`` where the number is."""
        before = " ".join(self.before.split(" ")[-(words + 1) :])
        after = " ".join(self.after.split(" ")[: words // 2 + 1])
        return f"{before}{{}}{after}"

    def fits(self, context: str) -> bool:
        """Whether ``context`` is the prose around this number, whatever the
        numbers in it: a neighbour mistyped or measured anew keeps its tie."""
        before, _, after = context.partition("{}")
        return self.before_n.endswith(_numberless(before)) and self.after_n.startswith(
            _numberless(after)
        )


_DIGITS = re.compile(r"\d(?:[\d.,]*\d)?")
_WINDOW = 600  # characters of prose either side that a context may span


def _numberless(text: str) -> str:
    return _DIGITS.sub("#", text)


def quoted_numbers(page: str, text: str) -> list[Quoted]:
    """The quantities the prose of ``text`` (the page ``page``) prints."""
    prose = _blanked(text)
    out = []
    for m in ANY_NUMBER.finditer(prose):
        number = m.group(1)
        if not is_quantity(number, prose[m.end() : m.end() + 60]):
            continue
        before = _squeezed(prose[: m.start()]).lstrip()
        after = _squeezed(prose[m.end() :])
        near = (_numberless(before[-_WINDOW:]), _numberless(after[:_WINDOW]))
        out.append(Quoted(page, number, before, after, m.start(), *near))
    return out


class Tie(NamedTuple):
    """A quoted number and the result it is: ``result`` (a file of
    benches/results) and ``key`` in it, less ``minus`` (a key of
    ``minus_result``, by default the same file) where the number is a
    difference, times ``scale``; or ``why`` it is not a measurement; or
    ``unbacked``: a measurement that no stored result holds, listed by the
    check as a warning until a result holds it or the page drops it."""

    page: str
    number: str
    context: str
    result: str = ""
    key: str = ""
    scale: float = 1.0
    why: str = ""
    minus: str = ""
    minus_result: str = ""
    unbacked: str = ""


def read_ties(path: Path) -> list[Tie]:
    if not path.exists():
        return []
    with path.open("rb") as f:
        return [Tie(**entry) for entry in tomllib.load(f).get("tie", [])]


def _toml_string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)


def tie_toml(tie: Tie, comments: Iterable[str] = ()) -> str:
    lines = ["[[tie]]", *(f"# {c}" for c in comments)]
    names: tuple[str, ...] = ("page", "number", "context")
    names += ("why",) if tie.why else ("unbacked",) if tie.unbacked else ("result", "key")
    names += tuple(n for n in ("minus", "minus_result") if getattr(tie, n) and not tie.why)
    lines += [f"{name} = {_toml_string(getattr(tie, name))}" for name in names]
    if tie.scale != 1.0 and not (tie.why or tie.unbacked):
        lines.append(f"scale = {tie.scale:g}")
    return "\n".join(lines) + "\n"


def _number(printed: str) -> float:
    return float(printed.replace(",", "").replace("−", "-"))


def agrees(printed: str, value: float) -> bool:
    """Whether ``value`` prints as ``printed``: within half a unit of its last
    digit (the result's own text may itself be rounded)."""
    decimals = len(printed.split(".", 1)[1]) if "." in printed else 0
    half = 0.5 * 10.0**-decimals
    return abs(abs(value) - _number(printed)) <= half * (1 + 1e-9) + 1e-12


def _tables(text: str) -> list[list[list[str]]]:
    """The Markdown tables of ``text``: each a list of rows of cells, header first."""
    tables: list[list[list[str]]] = []
    rows: list[list[str]] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r":?-+:?", c) for c in cells):
                rows.append(cells)
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def _values(text: str) -> list[float]:
    return [_number(v) for v in _VALUE.findall(text)]


def _result_text(path: Path) -> str:
    if path.name == "criterion_frame_rate.txt":
        return criterion_tables(path.read_text())
    return path.read_text()


def _flat(node: object, pointer: str = "") -> Iterable[tuple[str, float]]:
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _flat(v, f"{pointer}/{str(k).replace('~', '~0').replace('/', '~1')}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _flat(v, f"{pointer}/{i}")
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield pointer, float(node)


_CACHE: dict[tuple[Path, int, int], dict[str, float]] = {}


def result_values(path: Path) -> dict[str, float]:
    """Every number of a result by its key (read once a version of the file)."""
    stat = path.stat()
    key = (path.resolve(), stat.st_mtime_ns, stat.st_size)
    if key not in _CACHE:
        _CACHE[key] = _result_values(path)
    return _CACHE[key]


def _result_values(path: Path) -> dict[str, float]:
    """Every number of a result by its key: a JSON pointer (``/rows/side30``)
    into a .json; ``row | column`` (``N: row | column`` where several tables
    have that cell; `` #i`` for the i-th number of a cell holding several) or
    ``text: WORDS`` (the number right after WORDS, outside the tables) in a
    .md, a .csv or the criterion log's tables."""
    if path.suffix == ".json":
        return dict(_flat(json.loads(path.read_text())))
    text = _result_text(path)
    if path.suffix == ".csv":
        rows = [[c.strip() for c in row] for row in csv.reader(text.splitlines()) if row]
        tables = [rows]
    else:
        tables = _tables(text)
    cells: dict[str, list[tuple[int, float]]] = {}
    for t, table in enumerate(tables, 1):
        header = table[0]
        for label, row in zip(_row_labels(table[1:]), table[1:]):
            for column, cell in list(zip(header, row))[len(label.split(" / ")) :]:
                values = _values(cell)
                for i, v in enumerate(values, 1):
                    key = f"{label} | {column}" + (f" #{i}" if len(values) > 1 else "")
                    cells.setdefault(key, []).append((t, v))
    out: dict[str, float] = {}
    for key, found in cells.items():
        if len(found) == 1:
            out[key] = found[0][1]
        else:
            out.update({f"{t}: {key}": v for t, v in found})
    if path.suffix != ".csv":
        out.update(_text_values(text))
    return out


def _row_labels(rows: list[list[str]]) -> list[str]:
    """Each row's name: its first cell, or its first cells joined by `` / ``
    where the first ones repeat in the table."""
    for n in range(1, 4):
        labels = [" / ".join(row[:n]) for row in rows]
        if len(set(labels)) == len(labels):
            break
    return labels


def _outside_tables(text: str) -> str:
    return _squeezed("\n".join(line for line in text.splitlines() if not line.startswith("|")))


def _text_values(text: str) -> dict[str, float]:
    """``text: WORDS`` keys for the numbers outside the tables: the fewest words
    before the number (up to a line's) that occur once in the text."""
    prose = _outside_tables(text)
    out: dict[str, float] = {}
    for m in _VALUE.finditer(prose):
        pieces = prose[: m.start()].split(" ")
        for n in range(2, 12):
            words = " ".join(pieces[-n:])
            if prose.count(words) == 1 or n == len(pieces):
                break
        if prose.count(words) == 1 and words.strip():
            out[f"text: {words}"] = _number(m.group(0))
    return out


def value_of(results: Path, tie: Tie) -> float:
    """The value ``tie`` names, times its scale; KeyError names what is missing."""
    value = _lookup(results, tie.result, tie.key)
    if tie.minus:
        value -= _lookup(results, tie.minus_result or tie.result, tie.minus)
    return value * tie.scale


def _lookup(results: Path, result: str, key: str) -> float:
    path = results / result
    if not result or not path.is_file():
        raise KeyError(f"no result benches/results/{result}")
    if key.startswith("text: ") and path.suffix != ".json":
        words = key[len("text: ") :]
        prose = _outside_tables(_result_text(path))
        if prose.count(words) != 1:
            raise KeyError(f"{result} holds {words!r} {prose.count(words)} times, not once")
        m = _VALUE.search(prose, prose.index(words) + len(words))
        if m is None:
            raise KeyError(f"{result} has no number after {words!r}")
        return _number(m.group(0))
    values = result_values(path)
    if key not in values:
        raise KeyError(f"{result} has no key {key!r}")
    return values[key]


def _tie_of(q: Quoted, ties: list[Tie]) -> Tie | None:
    """The tie whose context fits ``q`` (one that names the same number first):
    a number mistyped or changed keeps its tie, which then checks its value."""
    fitting = [t for t in ties if t.page == q.page and q.fits(t.context)]
    fitting.sort(key=lambda t: t.number != q.number)
    return fitting[0] if fitting else None


def check_numbers(root: Path, pages: Iterable[str], results: Path, ties_path: Path) -> list[str]:
    """Each quantity the pages' prose prints against the result its tie names:
    an untied number, a tie whose value does not print as the page does, a tie
    to a missing key and a tie that fits no number of its page are problems."""
    ties = read_ties(ties_path)
    used: set[int] = set()
    problems = []
    for rel in pages:
        for q in quoted_numbers(rel, (root / rel).read_text()):
            if q.number in NOT_MEASURED:
                continue
            tie = _tie_of(q, ties)
            if tie is None:
                problems.append(
                    f"{rel}: {q.number} ({q.context()!r}) is tied to no result in "
                    f"{ties_path.name} (python benches/docs.py --tie proposes one)"
                )
                continue
            used.add(id(tie))
            if tie.why or tie.unbacked:
                continue
            try:
                value = value_of(results, tie)
            except KeyError as e:
                problems.append(f"{rel}: {q.number} ({tie.context!r}): {e.args[0]}")
                continue
            if not agrees(q.number, value):
                less = f" less {tie.minus_result or tie.result} {tie.minus}" if tie.minus else ""
                problems.append(
                    f"{rel}: {q.number} ({tie.context!r}) but {tie.result} {tie.key}{less} "
                    f"is {value:.6g}"
                )
            elif tie.number != q.number:
                problems.append(
                    f"{ties_path.name}: the tie of {tie.context!r} on {rel} says "
                    f"{tie.number}, the page prints {q.number} (the result agrees)"
                )
    for tie in ties:
        if id(tie) not in used and tie.page in pages:
            problems.append(
                f"{ties_path.name}: the tie of {tie.number} ({tie.context!r}) fits no "
                f"number of {tie.page}"
            )
    return problems


def unbacked_ties(ties_path: Path = TIES) -> list[Tie]:
    """The ties that say their number is a measurement no stored result holds."""
    return [tie for tie in read_ties(ties_path) if tie.unbacked]


def _mentioned(text: str, start: int) -> tuple[set[str], set[str]]:
    """The results named in the paragraph around ``start`` and in its section."""
    para_start = text.rfind("\n\n", 0, start)
    para_end = text.find("\n\n", start)
    sec_start = text.rfind("\n#", 0, start)
    sec_end = text.find("\n#", start)
    named = r"results/([\w.]+\.(?:md|json|csv|txt))"
    para = text[para_start + 1 : para_end if para_end >= 0 else None]
    section = text[sec_start + 1 : sec_end if sec_end >= 0 else None]
    return set(re.findall(named, para)), set(re.findall(named, section))


def _words(text: str) -> set[str]:
    return {w for w in re.findall(r"[a-z][a-z0-9]+", text.lower()) if len(w) > 2}


def candidates(results: Path, q: Quoted, text: str) -> list[tuple[float, str, str, float]]:
    """The results' keys whose value prints as ``q`` does, the likeliest first:
    (score, file, key, value)."""
    para, section = _mentioned(text, q.start)
    near = _words(q.context(8))
    out = []
    for path in sorted(results.iterdir()):
        if path.suffix not in (".md", ".json", ".csv", ".txt"):
            continue
        for key, value in result_values(path).items():
            if agrees(q.number, value):
                score = 10.0 * (path.name in para) + 4.0 * (path.name in section)
                score += 3.0 * (path.stem in {Path(p).stem for p in para | section})
                score += len(near & _words(key)) - 1.0 * (MEASURES.get(path.stem, ()) is None)
                if path.suffix == ".json":
                    score += 1.0 - 0.5 * len(re.findall(r"/\d+(?=/|$)", key))
                    score -= 3.0 * bool(re.match(r"/(meta|machine)/", key))
                else:
                    score += 0.0 if key.startswith("text: ") else 0.5
                out.append((score, path.name, key, value))
    return sorted(out, key=lambda c: -c[0])


def propose(root: Path, pages: Iterable[str], results: Path, ties_path: Path) -> str:
    """``[[tie]]`` entries for the numbers that have none: the likeliest
    candidate filled in, the others as comments, for a writer to check."""
    ties = read_ties(ties_path)
    out = []
    for rel in pages:
        text = (root / rel).read_text()
        quoted = quoted_numbers(rel, text)
        for q in quoted:
            if q.number in NOT_MEASURED or _tie_of(q, ties) is not None:
                continue
            words = _CONTEXT_WORDS
            while words < 16 and any(o is not q and o.fits(q.context(words)) for o in quoted):
                words += 2
            found = candidates(results, q, text)
            best = found[0] if found else None
            tie = Tie(
                rel, q.number, q.context(words), best[1] if best else "", best[2] if best else ""
            )
            comments = [f"also {f} {k!r} = {v:.6g}" for _, f, k, v in found[1:6]]
            if best is None:
                comments = ["no result prints as this number: a result to find, or a why"]
            out.append(tie_toml(tie, comments))
    return "\n".join(out)


# -- when each result was measured ----------------------------------------------

# The code each result measures (besides its bench, benches/STEM.py): a result
# measured before the last commit to one of these paths is stale. None: a
# record of an earlier state, kept to compare with, never measured again.
ACQUIRE = "python/facerelight/acquisition"
SHADERS = "rust/facerelight-core/shaders"
CORE = "rust/facerelight-core/src"
RENDERING = "python/facerelight/rendering"
MEASURES: dict[str, tuple[str, ...] | None] = {
    "acquisition": (ACQUIRE, SHADERS),
    "ambient": (ACQUIRE,),
    "batch_scaling": ("python/facerelight/batch", RENDERING, CORE, SHADERS),
    "coherence": (RENDERING, CORE, SHADERS),
    "criterion_ab": None,  # two builds alternated on one day
    "criterion_frame_rate": (CORE, SHADERS, "benches/frame_rate.rs"),
    "env_lights": (ACQUIRE, "python/facerelight/environment_lights.py", RENDERING, SHADERS),
    "fit_robustness": (f"{ACQUIRE}/fit.py", f"{ACQUIRE}/model_choice.py"),
    "frame_table": (RENDERING, CORE, SHADERS, "benches/peer_gl.py"),
    "imperfect_camera": (ACQUIRE, SHADERS),
    "imperfect_camera_paper_model": None,  # the paper's model, before the study
    "light_sweep": (ACQUIRE, SHADERS),
    "light_sweep_clipped_k": (ACQUIRE, SHADERS),
    "light_sweep_paper_model": None,  # the paper's model, before the study
    "light_sweep_tinted": None,  # the highlights tinted by the detail, before
    "model_study": (f"{ACQUIRE}/fit.py", f"{ACQUIRE}/shading.py", "benches/model_study_cache.py"),
    "model_study_auto": None,  # the study's inputs, cached at its time
    "model_study_auto_2048": None,
    "per_vertex": (RENDERING, CORE, SHADERS),
    "tradeoff": (ACQUIRE, RENDERING, CORE, SHADERS),
    "viewer": ("python/facerelight/viewer", "python/facerelight/animate.py", RENDERING),
}
_RECORDED = re.compile(r"\b(?:commit|at) ([0-9a-f]{7,40})(\+[\w-]+)?")


def _git(repo: Path, *args: str) -> str | None:
    res = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True)
    return res.stdout.strip() if res.returncode == 0 else None


def recorded_commit(path: Path) -> tuple[str, bool] | None:
    """The commit a result says it was measured at (``meta.commit`` or
    ``machine.commit`` in a .json, ``commit HASH`` in a .md or a log) and
    whether the checkout had uncommitted changes then."""
    found: str | None = None
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        for part in ("meta", "machine"):
            if isinstance(data.get(part), dict) and isinstance(data[part].get("commit"), str):
                found = data[part]["commit"]
        if found is None:
            return None
        sha, _, extra = found.partition("+")
        return sha, bool(extra)
    m = _RECORDED.search(path.read_text())
    return (m.group(1), m.group(2) is not None) if m else None


def measured_at(
    repo: Path, results: Path, stem: str, code: list[str] | None = None
) -> tuple[str, str]:
    """The full commit a result was measured at, and how that is known."""
    files = sorted(p for p in results.glob(f"{stem}.*") if p.suffix != ".png")
    rel = [str(p.resolve().relative_to(repo.resolve())) for p in files]
    committed = _git(repo, "log", "-1", "--format=%H", "--", *rel) or ""
    for path in files:
        rec = recorded_commit(path)
        full = _git(repo, "rev-parse", "--verify", "-q", f"{rec[0]}^{{commit}}") if rec else None
        if rec and full:
            # measured on uncommitted changes: they are the commit that stored the
            # result if no commit between touched the code it measures
            if rec[1] and committed and code is not None:
                between = _git(repo, "rev-list", f"{full}..{committed}^", "--", *code)
                if between == "":
                    return (
                        committed,
                        f"{path.name} says {rec[0]}+changes, stored at {committed[:7]}",
                    )
            return full, f"{path.name} says {rec[0]}"
    return committed, f"no commit recorded; last stored at {committed[:7]}"


def stale_results(
    repo: Path = ROOT,
    results: Path = RESULTS,
    measures: dict[str, tuple[str, ...] | None] = MEASURES,
) -> list[str]:
    """The results measured before the last commit to the code they measure."""
    out = []
    stems = sorted({p.stem for p in results.iterdir() if p.suffix in (".md", ".json", ".txt")})
    for stem in stems:
        if stem not in measures:
            out.append(f"{stem}: not in docs.py's MEASURES (say what code it measures)")
            continue
        paths = measures[stem]
        if paths is None:
            continue
        bench = f"benches/{stem}.py"
        code = [p for p in (*paths, bench) if (repo / p).exists()]
        changed = _git(repo, "log", "-1", "--format=%H", "--", *code)
        measured, how = measured_at(repo, results, stem, code)
        if not changed or not measured:
            continue
        if _git(repo, "merge-base", "--is-ancestor", changed, measured) is None:
            later = _git(repo, "rev-list", "--count", f"{measured}..{changed}", "--", *code)
            subject = _git(repo, "log", "-1", "--format=%h %s", changed) or changed
            out.append(
                f"{stem}: measured at {measured[:7]} ({how}); {later} later commit(s) to "
                f"the code it measures, the last {subject[:90]}"
            )
    return out


def update(
    check: bool = False,
    root: Path = ROOT,
    pages: Iterable[str] = PAGES,
    results: Path = RESULTS,
    ties: Path = TIES,
) -> list[str]:
    """Rewrite (or, with ``check``, compare) the measured pages; the problems
    found, the prose's numbers against their ties included."""
    problems: list[str] = []
    pages = tuple(pages)
    for rel in pages:
        path = root / rel
        old = path.read_text()
        new = render(old, results)
        if new != old:
            if check:
                diff = difflib.unified_diff(
                    old.splitlines(),
                    new.splitlines(),
                    rel,
                    f"{rel} from benches/results",
                    lineterm="",
                    n=1,
                )
                problems.append(
                    f"{rel} differs from benches/results (run python benches/docs.py):\n"
                    + "\n".join(list(diff)[:40])
                )
            else:
                path.write_text(new)
    return problems + check_numbers(root, pages, results, ties)


def api(out: Path) -> None:
    """The API reference of the public modules, by pdoc, into ``out``. Any module
    that fails to import fails the build."""
    import warnings

    import pdoc

    warnings.filterwarnings("error", category=RuntimeWarning, module=r"pdoc(\..*)?")
    pdoc.render.configure(docformat="restructuredtext", search=True, show_source=False)
    pdoc.pdoc(
        "facerelight",
        "facerelight.acquisition",
        "facerelight.rendering",
        "facerelight.io",
        "facerelight.batch",
        "facerelight.live",
        "facerelight.animate",
        "facerelight.viewer",
        "facerelight.notebook",
        "!facerelight.io._.*",
        output_directory=out,
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="compare only; exit 1 on a difference")
    p.add_argument("--api", type=Path, metavar="DIR", help="build the API reference into DIR")
    p.add_argument(
        "--tie",
        action="store_true",
        help=f"print [[tie]] entries for {TIES.relative_to(ROOT)} for the untied numbers",
    )
    p.add_argument("--strict", action="store_true", help="a stale result fails the check too")
    args = p.parse_args(argv)
    if args.tie:
        print(propose(ROOT, PAGES, RESULTS, TIES), end="")
        return 0
    if args.api is not None:
        api(args.api)
        print(f"API reference in {args.api}", flush=True)
        # Every module of the package is imported by now (OpenCV, the Vulkan
        # loader, the driver): at the interpreter's teardown one of their exit
        # handlers crashed (SIGSEGV) once in about twenty runs here. The work
        # is done and written, so the process ends without that teardown.
        sys.stderr.flush()
        os._exit(0)
    problems = update(check=args.check)
    for problem in problems:
        print(problem, file=sys.stderr)
    stale = stale_results()
    for line in stale:
        print(f"stale result: {line}", file=sys.stderr)
    for tie in unbacked_ties():
        stale.append(tie.number)
        print(
            f"unbacked number: {tie.page}: {tie.number} ({tie.context!r}): {tie.unbacked}",
            file=sys.stderr,
        )
    return 1 if problems or (stale and args.strict) else 0


if __name__ == "__main__":
    sys.exit(main())
