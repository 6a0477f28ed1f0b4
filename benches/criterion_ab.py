"""Two builds of the criterion frame_rate bench, alternated row by row.

Each round runs every row with the old binary, then with the new one (or
the other way round on even rounds), so a slow spell of a shared machine
falls on both; the table gives each row's time per round and the ratio of
the medians (old / new time: above 1 the new build is faster). Rows only
the new binary has (e.g. "lobe GGX" beside "lobe Phong") are timed in it
alone, alternated with each other: the frame-coherence rows, one light of
eight moving drawn whole and with the seven others kept.

Build each binary with
``cargo bench -p facerelight-bench --bench frame_rate --no-run`` in its
checkout (with its own CARGO_TARGET_DIR) and copy
``target/release/deps/frame_rate-*``:

    python benches/criterion_ab.py OLD NEW --rounds 5 --out benches/results/criterion_ab.md
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import time
from pathlib import Path

ROWS = (
    "simple_1150tris/1L",
    "simple_1150tris/1L, readback native",
    "simple_1150tris/1L, stream, readback",
    "scanner_12228tris/8L+OE",
    "scanner_12228tris/8L+OE+shadows+eyes static",
    "scanner_12228tris/8L+OE+shadows+eyes moving",
    "scanner_12228tris/8L+OE, lobe Phong",
    "scanner_12228tris/8L+OE, lobe GGX",
)
NEW_ONLY = (
    "scanner_12228tris/8L+OE+shadows+eyes, one moving",
    "scanner_12228tris/8L+OE+shadows+eyes, one moving, kept",
)
_UNITS = {"ns": 1e-6, "µs": 1e-3, "us": 1e-3, "ms": 1.0, "s": 1e3}
_TIME = re.compile(r"time:\s+\[[\d.]+ \S+ ([\d.]+) (\S+) [\d.]+ \S+\]")


def run_row(binary: Path, row: str, home: Path) -> float:
    """The row's median estimate, ms, from one criterion run."""
    pattern = "^frame_rate_512px/" + re.escape(row) + "$"
    out = subprocess.run(
        [
            str(binary),
            "--bench",
            pattern,
            "--noplot",
            "--warm-up-time",
            "1",
            "--measurement-time",
            "2",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "CRITERION_HOME": str(home)},
        check=True,
    ).stdout
    m = _TIME.search(out)
    if m is None:
        raise SystemExit(f"{binary}: no timing for {row!r} in\n{out}")
    return float(m.group(1)) * _UNITS[m.group(2)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path)
    p.add_argument("new", type=Path)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--home", type=Path, default=Path("/tmp/criterion_ab"))
    args = p.parse_args()
    times: dict[tuple[str, str], list[float]] = {}
    start = time.time()
    for r in range(args.rounds):
        for row in ROWS:
            order = ("old", "new") if r % 2 == 0 else ("new", "old")
            for which in order:
                binary = args.old if which == "old" else args.new
                times.setdefault((row, which), []).append(run_row(binary, row, args.home / which))
        for k in range(2):
            for row in NEW_ONLY if k == 0 else NEW_ONLY[::-1]:
                times.setdefault((row, "new"), []).append(run_row(args.new, row, args.home / "new"))
    lines = [
        "# Frame times of two builds, alternated row by row",
        "",
        f"`python benches/criterion_ab.py {args.old.name} {args.new.name} --rounds {args.rounds}`;"
        f" {time.strftime('%Y-%m-%d %H:%M')}, {time.time() - start:.0f} s. Criterion's median "
        "estimate of each row per round (ms, 512², lavapipe on a shared 2-core machine); "
        "ratio: the old build's median over the new one's (above 1: the new is faster).",
        "",
        "| row | old (ms, by round) | new (ms, by round) | old / new |",
        "|---|---|---|---|",
    ]
    for row in ROWS:
        o, n = times[(row, "old")], times[(row, "new")]
        lines.append(
            f"| {row} | {' / '.join(f'{x:.2f}' for x in o)} | {' / '.join(f'{x:.2f}' for x in n)}"
            f" | {statistics.median(o) / statistics.median(n):.2f} |"
        )
    whole, kept = times[(NEW_ONLY[0], "new")], times[(NEW_ONLY[1], "new")]
    lines += [
        "",
        "The new build alone: one light of the eight moving each frame, drawn whole and with "
        "the seven others kept as their summed light (frame coherence):",
        "",
        "| row | ms, by run | whole / kept (median of the paired runs) |",
        "|---|---|---|",
        f"| {NEW_ONLY[0]} | {' / '.join(f'{x:.2f}' for x in whole)} | |",
        f"| {NEW_ONLY[1]} | {' / '.join(f'{x:.2f}' for x in kept)} | "
        f"{statistics.median(w / k for w, k in zip(whole, kept)):.2f} |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
