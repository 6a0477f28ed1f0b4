"""Shared fixtures: one GPU device per test process (lavapipe here and in CI).

Under scripts/test.sh (which exports FACERELIGHT_NO_SKIPS=1) and wherever the
CI variable is set, a skipped or xfailed test fails the run: every test there
has what it needs, so a skip would be a claim left unchecked. The count is
printed at the end of every run.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

# Vulkan loaders complain on every init without a private runtime directory.
if not os.environ.get("XDG_RUNTIME_DIR"):
    _runtime = Path(tempfile.gettempdir()) / f"facerelight-xdg-{os.getuid()}"
    _runtime.mkdir(mode=0o700, exist_ok=True)
    os.environ["XDG_RUNTIME_DIR"] = str(_runtime)

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

import facerelight as fr  # noqa: E402
from facerelight.data import sample_capture_dir, sample_face_obj  # noqa: E402


def _no_skips() -> bool:
    return any(os.environ.get(v, "") not in ("", "0") for v in ("FACERELIGHT_NO_SKIPS", "CI"))


# Under scripts/test.sh and in CI the property tests draw the same examples
# every run (a commit that passed once passes again); a plain pytest run
# draws new ones, to find faults.
settings.register_profile("ci", derandomize=True)
if _no_skips():
    settings.load_profile("ci")


def _unrun(config: pytest.Config) -> tuple[int, int]:
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is None:
        return 0, 0
    return len(reporter.stats.get("skipped", [])), len(reporter.stats.get("xfailed", []))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    skipped, xfailed = _unrun(session.config)
    if _no_skips() and (skipped or xfailed) and exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    skipped, xfailed = _unrun(config)
    verdict = ""
    if skipped or xfailed:
        verdict = " — not allowed here (FACERELIGHT_NO_SKIPS or CI): the run fails"
        if not _no_skips():
            verdict = " (allowed: neither FACERELIGHT_NO_SKIPS nor CI is set)"
    terminalreporter.write_line(f"facerelight: {skipped} skipped, {xfailed} xfailed{verdict}")


@pytest.fixture(scope="session")
def face() -> fr.Mesh:
    return fr.Mesh.load(sample_face_obj())


@pytest.fixture(scope="session")
def photo_camera() -> fr.Camera:
    return fr.Camera.load(sample_capture_dir() / "camera.json")


@pytest.fixture(scope="session")
def renderer() -> fr.Renderer:
    return fr.Renderer(size=(512, 512), target="rgba8")


@pytest.fixture(scope="session")
def float_renderer() -> fr.Renderer:
    return fr.Renderer(size=(512, 512), target="rgba16f")


@pytest.fixture(scope="session")
def sample_asset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bundled capture acquired once, saved as an asset folder."""
    from facerelight.acquisition.pipeline import acquire_sample

    path = tmp_path_factory.mktemp("sample") / "sample.face"
    acquire_sample().face.save(path)
    return path


@pytest.fixture(scope="session")
def sample_face(sample_asset: Path) -> Any:
    """The asset of :func:`sample_asset`, loaded (a RelightableFace)."""
    return fr.RelightableFace.load(sample_asset)
