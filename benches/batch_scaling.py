"""facerelight batch: images a second against workers and engines, and a
resume after a SIGKILL.

The bundled capture is acquired once; each item is that face at 512 x 512
under one lights file of 2 shadowed point lights (the files made here, the
lights at different places), written as PNG. Each configuration draws the
same items into a fresh folder:

- local engine, 1 and 2 workers, with lavapipe's threads per worker left at
  its default (one per core) and with ``LP_NUM_THREADS=1``. With the
  default, one worker already draws on both cores, so a second worker has
  little left to gain; with one thread each, the workers split the cores
  and the scaling is the engine's.
- Ray, 2 workers (actors) on a local cluster of 2 CPUs, with one thread each.

images/s is measured from the 10th recorded image to the last (the steady
rate, without starting the workers, which ``total s`` includes); the
medians over rounds give the headline ratios, and the ratios within each
round are listed too. Rounds
alternate the configurations, so a load on the shared machine falls on
all of them alike.

Then the resume: ``facerelight batch`` on 200 items (local, 2 workers, one
thread each) is SIGKILLed (with its workers) once 100 lines are in its
index, and run again: what the first run indexed must be skipped, its files
untouched, and the index must end with 200 lines, none twice.

    nice -n 10 python benches/batch_scaling.py --out benches/results
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import adapter_name, machine, write  # noqa: E402

SIZE = 512
ROUNDS = 3
STEADY_FROM = 10


def _lights_files(folder: Path, n: int) -> list[str]:
    """`n` lights files of 2 shadowed point lights each, placed on a ring."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n
        lights = [
            {"position": [900 * np.sin(a), 300, 900 * np.cos(a) + 1200], "power": 0.6},
            {"position": [-700 * np.cos(a), -200, 1500], "power": 0.4, "color": [1, 0.9, 0.8]},
        ]
        p = folder / f"l{i:03d}.json"
        p.write_text(json.dumps({"lights": lights}))
        out.append(str(p))
    return out


def _run(asset: Path, lights: list[str], out: Path, **kw: Any) -> dict[str, Any]:
    from facerelight.batch import run_batch
    from facerelight.batch.manifest import Manifest, with_paths_from

    m = with_paths_from(Manifest(assets=[str(asset)], lights=lights, size=[SIZE, SIZE]), Path.cwd())
    stamps: list[float] = []
    s = run_batch(
        m,
        out,
        progress=False,
        say=lambda s: None,
        on_result=lambda e: stamps.append(time.perf_counter()),
        **kw,
    )
    assert s.done == len(lights) and s.failed == 0, s.to_dict()
    steady = (len(stamps) - STEADY_FROM) / (stamps[-1] - stamps[STEADY_FROM - 1])
    return {
        "images_per_s": steady,
        "total_s": s.seconds,
        # The machine is shared: what else ran shows here.
        "load_average_1min_after": os.getloadavg()[0],
        "summary": s.to_dict(),
    }


CONFIGS = [
    ("local, 1 worker, default threads", {"engine": "local", "workers": 1}),
    ("local, 2 workers, default threads", {"engine": "local", "workers": 2}),
    ("local, 1 worker, 1 thread", {"engine": "local", "workers": 1, "threads_per_worker": 1}),
    ("local, 2 workers, 1 thread each", {"engine": "local", "workers": 2, "threads_per_worker": 1}),
    ("ray, 2 workers, 1 thread each", {"engine": "ray", "workers": 2, "threads_per_worker": 1}),
]


def _resume(asset: Path, lights: list[str], out: Path) -> dict[str, Any]:
    manifest = out.parent / "resume.json"
    manifest.write_text(
        json.dumps({"assets": [str(asset)], "lights": lights, "size": [SIZE, SIZE], "workers": 2})
    )
    argv = [sys.executable, "-m", "facerelight", "batch", str(manifest), "-o", str(out),
            "--no-progress", "--threads-per-worker", "1"]  # fmt: skip
    proc = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    index = out / "index.jsonl"
    while not index.exists() or index.read_bytes().count(b"\n") < 100:
        assert proc.poll() is None, "the batch ended before it was killed"
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    from facerelight.batch import read_index

    first, torn = read_index(out)
    before = {e["file"]: os.stat(out / e["file"]).st_mtime_ns for e in first}
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True, check=False)
    rerun_s = time.perf_counter() - t
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    lines = [json.loads(x) for x in index.read_text().splitlines()]
    keys = [(e["asset"], e["condition"]) for e in lines]
    redone = sum(1 for f, m in before.items() if os.stat(out / f).st_mtime_ns != m)
    return {
        "items": len(lights),
        "indexed_when_killed": len(first),
        "lines_dropped_on_resume": torn,
        "skipped_on_rerun": summary["skipped"],
        "drawn_on_rerun": summary["done"],
        "complete_items_redone": redone,
        "index_lines_after": len(lines),
        "duplicate_lines": len(keys) - len(set(keys)),
        "rerun_s": rerun_s,
    }


def _frame_ms(run: dict[str, Any]) -> float:
    """A worker's mean time an image (drawing and encoding it), ms."""
    t = run["summary"]["times_s"]
    return 1000.0 * (t["render"] + t["encode"]) / run["summary"]["done"]


def markdown(data: dict[str, Any]) -> str:
    """The results page of `data` (the JSON this bench writes)."""
    runs, med, resume = data["runs"], data["median_images_per_s"], data["resume"]
    items, rounds = data["items_per_run"], data["rounds"]
    rows = []
    for name, _ in CONFIGS:
        per = " / ".join(f"{x['images_per_s']:.2f}" for x in runs[name])
        total = " / ".join(f"{x['total_s']:.1f}" for x in runs[name])
        loads = " / ".join(f"{x['load_average_1min_after']:.1f}" for x in runs[name])
        ms = " / ".join(f"{_frame_ms(x):.0f}" for x in runs[name])
        rows.append(f"| {name} | {per} | {med[name]:.2f} | {total} | {ms} | {loads} |")

    def per_round(a: str, b: str) -> str:
        pairs = zip(runs[CONFIGS[int(a)][0]], runs[CONFIGS[int(b)][0]])
        return " / ".join(f"{x['images_per_s'] / y['images_per_s']:.2f}" for x, y in pairs)

    return "\n".join(
        [
            "# Batch scaling",
            "",
            f"{data['machine']['cpus']} CPUs, {data['machine']['adapter']}; the sample face at "
            f"{SIZE}x{SIZE}, 2 shadowed lights, PNG; {items} items per run, {rounds} rounds "
            f"(commit {data['machine']['commit']}). The machine is shared with other work: "
            "its 1-minute load average (this bench's driver and workers included) is given "
            f"after each run, and was {data['machine']['load_average_1min']:.1f} at the end.",
            "",
            f"| configuration | images/s, rounds 1 to {rounds} | median "
            f"| total s, rounds 1 to {rounds} | ms of a worker an image | load average after |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "- 2 workers over 1, lavapipe's default threads: "
            f"{data['speedup_2_workers_default_threads']:.2f}x",
            f"- 2 workers over 1, one thread each: {data['speedup_2_workers_1_thread']:.2f}x "
            "(the target: 1.6x)",
            f"- Ray over local, 2 workers, one thread each: {data['ray_vs_local_2_workers']:.2f}x "
            "(the target: within 15 %, 0.85x or more)",
            "",
            "The same ratios round by round (each round's runs follow one another, so they "
            "share its load):",
            "",
            f"- 2 workers over 1, default threads: {per_round('1', '0')}",
            f"- 2 workers over 1, one thread each: {per_round('3', '2')}",
            f"- Ray over local, 2 workers, one thread each: {per_round('4', '3')}",
            "",
            "## Resume after SIGKILL",
            "",
            f"- {resume['items']} items; killed with {resume['indexed_when_killed']} indexed "
            f"({resume['lines_dropped_on_resume']} torn line(s) dropped on resume)",
            f"- rerun: {resume['skipped_on_rerun']} skipped, {resume['drawn_on_rerun']} drawn, "
            f"{resume['complete_items_redone']} complete item(s) redone, "
            f"in {resume['rerun_s']:.1f} s",
            f"- index after: {resume['index_lines_after']} lines, "
            f"{resume['duplicate_lines']} duplicate(s)",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None, help="results folder (default: print)")
    ap.add_argument("--items", type=int, default=60, help="items per configuration and round")
    ap.add_argument(
        "--redraw", action="store_true", help="rewrite the page from the stored JSON in --out"
    )
    args = ap.parse_args()
    if args.redraw:
        data = json.loads((args.out / "batch_scaling.json").read_text())
        write("batch_scaling", data, markdown(data), args.out)
        return

    import ray

    from facerelight.acquisition.pipeline import acquire_sample

    work = Path(tempfile.mkdtemp(prefix="batch-bench-"))
    asset = acquire_sample().face.save(work / "me.face")
    lights = _lights_files(work / "lights", args.items)
    ray.init(
        num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=256 << 20
    )
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in CONFIGS}
    for r in range(ROUNDS):
        for i, (name, kw) in enumerate(CONFIGS):
            res = _run(asset, lights, work / f"r{r}-{i}", **kw)
            runs[name].append(res)
            print(f"round {r + 1}: {name}: {res['images_per_s']:.2f} images/s", file=sys.stderr)
    ray.shutdown()
    resume = _resume(asset, _lights_files(work / "lights200", 200), work / "resume")
    print(f"resume: {resume}", file=sys.stderr)

    med = {name: statistics.median(x["images_per_s"] for x in v) for name, v in runs.items()}
    one_d, two_d = med[CONFIGS[0][0]], med[CONFIGS[1][0]]
    one_t, two_t = med[CONFIGS[2][0]], med[CONFIGS[3][0]]
    ray_t = med[CONFIGS[4][0]]
    data = {
        "machine": machine(adapter_name()),
        "size": SIZE,
        "items_per_run": args.items,
        "rounds": ROUNDS,
        "runs": runs,
        "median_images_per_s": med,
        "speedup_2_workers_default_threads": two_d / one_d,
        "speedup_2_workers_1_thread": two_t / one_t,
        "ray_vs_local_2_workers": ray_t / two_t,
        "resume": resume,
    }
    md = markdown(data)
    if args.out is None:
        print(md)
    else:
        write("batch_scaling", data, md, args.out)
        print(f"wrote {args.out}/batch_scaling.md", file=sys.stderr)


if __name__ == "__main__":
    main()
