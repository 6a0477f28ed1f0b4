"""Shared by the benches that store their output under ``benches/results/``:
where it goes, what it was run on, the writing of the JSON and Markdown pair,
and the refresh of the docs/ pages that show those results."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def commit() -> str:
    """The checkout's short commit, with ``+dirty`` when it has uncommitted changes."""
    try:
        here = Path(__file__).parent
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=here,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            cwd=here,
        ).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine(adapter: str | None = None) -> dict[str, Any]:
    """What a result was measured on."""
    out: dict[str, Any] = {
        "commit": commit(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        # the machine is shared: times taken under a high load are slow
        "load_average_1min": os.getloadavg()[0],
    }
    if adapter is not None:
        out["adapter"] = adapter
    return out


def adapter_name() -> str:
    """The Vulkan adapter a default Renderer picks."""
    from facerelight.rendering.renderer import Renderer

    return str(Renderer(size=(8, 8)).adapter.get("name", "unknown"))


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def refresh_docs() -> None:
    """Rewrite the tables of docs/ from benches/results (``benches/docs.py``),
    and say what in the pages' prose the new results no longer back."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_bench_docs", Path(__file__).parent / "docs.py")
    assert spec is not None and spec.loader is not None
    docs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(docs)
    for problem in docs.update():
        print(f"docs: {problem} (edit the page)", file=sys.stderr)


def write(stem: str, data: dict[str, Any], markdown: str, out: Path | None = None) -> Path:
    """Write ``STEM.json`` and ``STEM.md`` under ``out`` (default benches/results);
    results stored there refresh the docs/ pages that show them."""
    folder = out if out is not None else RESULTS
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.json"
    path.write_text(json.dumps(data, indent=1, default=_plain) + "\n")
    (folder / f"{stem}.md").write_text(markdown.rstrip() + "\n")
    if folder.resolve() == RESULTS:
        refresh_docs()
    return path
