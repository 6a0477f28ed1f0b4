"""Shared fixtures: one GPU device per test process (lavapipe here and in CI)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

# Vulkan loaders complain on every init without a private runtime directory.
if not os.environ.get("XDG_RUNTIME_DIR"):
    _runtime = Path(tempfile.gettempdir()) / f"facerelight-xdg-{os.getuid()}"
    _runtime.mkdir(mode=0o700, exist_ok=True)
    os.environ["XDG_RUNTIME_DIR"] = str(_runtime)

import pytest  # noqa: E402

import facerelight as fr  # noqa: E402
from facerelight.data import sample_capture_dir, sample_face_obj  # noqa: E402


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
