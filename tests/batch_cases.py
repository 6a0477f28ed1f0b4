"""What the batch tests share: a small acquired asset, a CLI runner and
checks of an output folder (every indexed file whole, once)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from facerelight.data import sample_capture_dir

LIGHTS = sample_capture_dir() / "lights"
LIGHT_FILES = sorted(str(p) for p in LIGHTS.glob("*.json"))


def save_asset(folder: Path) -> Path:
    """The bundled capture acquired into `folder`/me.face."""
    from facerelight.acquisition.pipeline import acquire_sample

    return acquire_sample().face.save(folder / "me.face")


def batch_cli(*args: str, timeout: float = 300, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "facerelight", "batch", "--no-progress", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        **kw,
    )


def batch_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "facerelight", "batch", "--no-progress", *args]


def index_lines(out: Path) -> list[dict[str, Any]]:
    p = out / "index.jsonl"
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def check_output(out: Path, expected: set[tuple[str, str]]) -> list[dict[str, Any]]:
    """Every expected item indexed exactly once, each file matching its
    sha256; no temporary file left anywhere under `out`."""
    entries = index_lines(out)
    keys = [(e["asset"], e["condition"]) for e in entries]
    assert len(keys) == len(set(keys)), "an item is indexed twice"
    assert set(keys) == expected
    for e in entries:
        assert sha(out / e["file"]) == e["sha256"], e["file"]
    debris = [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert not debris, debris
    return entries


def mtimes(out: Path, entries: list[dict[str, Any]]) -> dict[str, int]:
    return {e["file"]: os.stat(out / e["file"]).st_mtime_ns for e in entries}
