"""What a user of any Python command line expects: ``--version`` and
``python -m facerelight``."""

from __future__ import annotations

import subprocess
import sys

import facerelight as fr


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_version_is_the_packages() -> None:
    res = _run("-m", "facerelight", "--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"facerelight {fr.__version__}"


def test_python_dash_m_is_the_cli() -> None:
    res = _run("-m", "facerelight", "bench", "--frames", "0")
    assert res.returncode == 2
    assert res.stderr.strip().startswith("facerelight bench: error:"), res.stderr
    assert "--frames" in res.stderr
