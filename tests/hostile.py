"""Helpers of the hostile-input tests: run the CLI as a user would and check
what it did — exit code, one line of error naming the input, no traceback,
bounded memory, nothing on disk destroyed or half-written.

Not a test module itself (no ``test_`` prefix): the ``test_hostile_*``
modules import it.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CliResult", "cli", "assert_clean_error", "snapshot", "start_cli"]


@dataclass
class CliResult:
    rc: int
    stdout: str
    stderr: str
    max_rss_mb: float
    """Peak resident memory of the CLI process itself, in MiB."""

    @property
    def lines(self) -> list[str]:
        """The non-empty lines of stderr."""
        return [ln for ln in self.stderr.splitlines() if ln.strip()]


def _env(extra: dict[str, str] | None) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("FACERELIGHT_MAX_PIXELS", None)
    env.update(extra or {})
    return env


# The CLI as ``python -m facerelight.cli`` runs it, with one addition: on its
# way out the process writes its own peak RSS (VmHWM: the high-water mark of
# its address space since exec) to the file that _HWM_FILE names. wait4's
# ru_maxrss cannot serve alone: Linux folds the forking parent's high-water
# mark into it at exec, so a child of a large pytest process would read as
# large as pytest.
_HWM_FILE = "FACERELIGHT_TEST_HWM_FILE"
_BOOT = f"""
import atexit, os, runpy, sys

def _hwm():
    dest = os.environ.get({_HWM_FILE!r})
    if dest:
        with open("/proc/self/status") as f:
            kib = next(ln.split()[1] for ln in f if ln.startswith("VmHWM:"))
        with open(dest, "w") as f:
            f.write(kib)

atexit.register(_hwm)
sys.argv[0] = "facerelight"
runpy.run_module("facerelight.cli", run_name="__main__", alter_sys=True)
"""

# A test run started with SIGINT ignored (a background job of a
# non-interactive shell) would pass that on to every CLI it starts, and
# Python keeps an ignored SIGINT: the Ctrl-C tests need the default handler
# here, which exec turns back into the default in the child.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def start_cli(
    *args: str | os.PathLike[str],
    cwd: str | os.PathLike[str] | None = None,
    env: dict[str, str] | None = None,
) -> subprocess.Popen[bytes]:
    """Start the CLI (as ``python -m facerelight.cli ARGS``) with stdout and
    stderr piped."""
    return subprocess.Popen(
        [sys.executable, "-c", _BOOT, *map(str, args)],
        cwd=cwd,
        env=_env(env),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def cli(
    *args: str | os.PathLike[str],
    cwd: str | os.PathLike[str] | None = None,
    env: dict[str, str] | None = None,
    timeout: float = 300.0,
) -> CliResult:
    """Run the CLI to completion and measure its own peak RSS: the VmHWM it
    reports on exit, or wait4's upper bound where it could not report (killed)."""
    with tempfile.TemporaryDirectory() as tmp:
        hwm = Path(tmp) / "hwm"
        res = _run(args, cwd, {**(env or {}), _HWM_FILE: str(hwm)}, timeout)
        if hwm.is_file() and hwm.read_text().strip():
            res.max_rss_mb = int(hwm.read_text()) / 1024.0
        return res


def _run(
    args: tuple[str | os.PathLike[str], ...],
    cwd: str | os.PathLike[str] | None,
    env: dict[str, str],
    timeout: float,
) -> CliResult:
    p = start_cli(*args, cwd=cwd, env=env)
    out: dict[str, bytes] = {}

    def drain(name: str, stream: object) -> None:
        out[name] = stream.read()  # type: ignore[attr-defined]
        stream.close()  # type: ignore[attr-defined]

    readers = [
        threading.Thread(target=drain, args=("stdout", p.stdout)),
        threading.Thread(target=drain, args=("stderr", p.stderr)),
    ]
    for t in readers:
        t.start()
    timer = threading.Timer(timeout, lambda: os.kill(p.pid, signal.SIGKILL))
    timer.start()
    try:
        _, status, usage = os.wait4(p.pid, 0)
    finally:
        timer.cancel()
    p.returncode = os.waitstatus_to_exitcode(status)
    for t in readers:
        t.join()
    return CliResult(
        rc=p.returncode,
        stdout=out["stdout"].decode(errors="replace"),
        stderr=out["stderr"].decode(errors="replace"),
        max_rss_mb=usage.ru_maxrss / 1024.0,  # Linux reports KiB; an upper bound
    )


def assert_clean_error(res: CliResult, *names: str, rc: int = 2) -> str:
    """The CLI refused cleanly: exit ``rc``, no traceback, exactly one line on
    stderr, and that line names each of ``names``. Returns the line."""
    assert "Traceback" not in res.stderr, res.stderr
    assert res.rc == rc, (res.rc, res.stderr)
    assert len(res.lines) == 1, res.stderr
    line = res.lines[0]
    for n in names:
        assert n in line, (n, line)
    return line


def snapshot(root: str | os.PathLike[str]) -> dict[str, str]:
    """Every file and folder under ``root`` (hidden ones included) with the
    sha256 of its bytes: compare before and after to prove nothing changed."""
    root = Path(root)
    if root.is_file():
        return {".": hashlib.sha256(root.read_bytes()).hexdigest()}
    found: dict[str, str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        found[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return found
