"""The measured pages of docs/ from the stored results of the benches.

Each measured page (``docs/performance.md``, ``docs/accuracy.md``,
``docs/tradeoff.md``) holds its tables between markers::

    <!-- results: benches/results/NAME (written by benches/docs.py; do not edit) -->
    ...
    <!-- end of results -->

and this script fills them from ``benches/results/``: a ``.md`` result is
copied with its headings moved down two levels; the criterion log
``criterion_frame_rate.txt`` becomes the frame-rate tables. The prose around
the markers is written by hand, and every number in it (one with a decimal
point or a thousands separator) must appear in a committed result file or a
generated table, unless it is one of the constants in ``NOT_MEASURED``; so
a page cannot quote a number that no measurement backs.

    python benches/docs.py            # rewrite the tables from the results
    python benches/docs.py --check    # fail (exit 1) where the pages differ
                                      # from the results, or quote an unbacked number
    python benches/docs.py --api DIR  # the API reference (pdoc) into DIR

``_results.write`` runs the rewrite after each bench that stores its
results there, and ``scripts/test.sh`` runs the check and the API build.
"""

from __future__ import annotations

import argparse
import difflib
import os
import re
import statistics
import sys
from collections.abc import Iterable
from pathlib import Path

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

NUMBER = re.compile(r"(?<![\w.])(\d{1,3}(?:,\d{3})+(?:\.\d+)?|\d+\.\d+)(?![\w])")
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


def generated(name: str) -> str:
    """The text that goes between the markers for ``benches/results/NAME``."""
    path = RESULTS / name
    text = path.read_text()
    if name == "criterion_frame_rate.txt":
        return criterion_tables(text)
    if path.suffix != ".md":
        raise ValueError(f"benches/results/{name}: only .md results and the criterion log")
    # Headings two levels down, so the result's title sits under the page's.
    return re.sub(
        r"^(#+) ", lambda m: "#" * min(len(m.group(1)) + 2, 6) + " ", text.rstrip(), flags=re.M
    )


def render(page: str) -> str:
    """``page`` with every results block filled from the results."""

    def fill(m: re.Match[str]) -> str:
        head = m.group(0).split("\n", 1)[0]
        return f"{head}\n{generated(m.group('name'))}\n<!-- end of results -->"

    return BEGIN.sub(fill, page)


def _prose(text: str) -> str:
    text = BEGIN.sub("", text)
    text = FENCE.sub("", text)
    text = CODE.sub("", text)
    return LINK.sub("]", text)


def backed_numbers() -> set[str]:
    found: set[str] = set()
    for path in sorted(RESULTS.iterdir()):
        if path.suffix in (".md", ".json", ".csv", ".txt"):
            found |= set(NUMBER.findall(path.read_text()))
    found |= set(
        NUMBER.findall(criterion_tables((RESULTS / "criterion_frame_rate.txt").read_text()))
    )
    return found


def unbacked(text: str, backed: set[str]) -> list[str]:
    return sorted({n for n in NUMBER.findall(_prose(text)) if n not in backed | NOT_MEASURED})


def update(check: bool = False) -> list[str]:
    """Rewrite (or, with ``check``, compare) the measured pages; the problems found."""
    problems: list[str] = []
    backed = backed_numbers()
    for rel in PAGES:
        path = ROOT / rel
        old = path.read_text()
        new = render(old)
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
        for n in unbacked(new, backed):
            problems.append(f"{rel}: {n} is in no file of benches/results")
    return problems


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
    args = p.parse_args(argv)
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
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
