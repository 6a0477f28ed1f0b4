"""Bad input gets a clear ValueError naming the argument, never a crash."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import facerelight as fr

TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
IDX = np.array([[0, 1, 2]], dtype=np.uint32)


@pytest.mark.parametrize(
    ("positions", "indices", "arg"),
    [
        (np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], dtype=np.float32), IDX, "positions"),
        (TRI, np.array([[0, 1, 3]], dtype=np.uint32), "indices"),
        (TRI, np.array([[0, -1, 2]]), "indices"),
        (np.zeros((0, 3), dtype=np.float32), IDX, "positions"),
        (TRI, np.zeros((0, 3), dtype=np.uint32), "indices"),
        (TRI[:, :2], IDX, "positions"),
        (TRI.astype(np.complex64), IDX, "positions"),
        (TRI, IDX.astype(np.float32), "indices"),
        (np.array([["a", "b", "c"]] * 3), IDX, "positions"),
    ],
)
def test_bad_meshes(positions, indices, arg):
    with pytest.raises(ValueError, match=arg) as e:
        fr.Mesh(positions, indices)
    assert isinstance(e.value, fr.FaceRelightError)


def test_wrong_normals_and_uvs():
    with pytest.raises(ValueError, match="normals"):
        fr.Mesh(TRI, IDX, normals=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="uvs"):
        fr.Mesh(TRI, IDX, uvs=np.zeros((3, 3)))


def test_too_many_lights(renderer, face, photo_camera):
    lights = [fr.Light(direction=(0, 0, 1))] * (fr.MAX_LIGHTS + 1)
    with pytest.raises(ValueError, match="lights"):
        renderer.render(face, photo_camera, lights, shadows=False)


def test_zero_size_image():
    with pytest.raises(ValueError, match="size"):
        fr.Renderer(size=(0, 512), target="rgba8")
    with pytest.raises(ValueError, match="camera"):
        fr.Camera(K=np.eye(3), R=np.eye(3), t=np.zeros(3), width=0, height=10)


def test_bad_detail_format():
    with pytest.raises(ValueError, match="detail_format"):
        fr.Renderer(size=(8, 8), detail_format="rgb565", target="rgba8")


def test_bad_detail_and_doubling(renderer, face, photo_camera):
    light = [fr.Light(direction=(0, 0, 1))]
    with pytest.raises(ValueError, match="detail"):
        renderer.render(face, photo_camera, light, detail=np.ones((4, 4)), shadows=False)
    with pytest.raises(ValueError, match="detail"):
        renderer.render(face, photo_camera, light, detail=np.full((4, 4, 3), np.nan), shadows=False)
    with pytest.raises(ValueError, match="detail"):
        renderer.render(face, photo_camera, light, detail=np.ones((0, 4, 3)), shadows=False)
    with pytest.raises(ValueError, match="doubling_passes"):
        renderer.render(face, photo_camera, light, doubling_passes=9, shadows=False)


def test_bad_camera_and_lights():
    with pytest.raises(ValueError, match="camera.K"):
        fr.Camera(K=np.full((3, 3), np.nan), R=np.eye(3), t=np.zeros(3), width=4, height=4)
    with pytest.raises(ValueError, match="camera.R"):
        fr.Camera(K=np.eye(3), R=2 * np.eye(3), t=np.zeros(3), width=4, height=4)
    with pytest.raises(ValueError, match="light.power"):
        fr.Light(direction=(0, 0, 1), power=-1)
    with pytest.raises(ValueError, match="light"):
        fr.Light()
    with pytest.raises(ValueError, match="material.shininess"):
        fr.Material(shininess=float("nan"))


def test_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        fr.Mesh.load(tmp_path / "none.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("f 1 2 3\n")
    with pytest.raises(ValueError):
        fr.Mesh.load(bad)


def test_no_adapter_error_says_how_to_install():
    """Forcing a hardware adapter on a machine with none fails cleanly; on a
    machine with one, the adapter it opens is a hardware one. A crash, or
    any other outcome, fails."""
    code = (
        "import facerelight as fr\n"
        "try:\n"
        "    r = fr.Renderer(adapter='hardware')\n"
        "except fr.AdapterError as e:\n"
        "    print('ADAPTER-ERROR', e)\n"
        "else:\n"
        "    print('ADAPTER-OPENED', r.adapter['device_type'])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=120,
    )
    assert out.returncode == 0, f"exit {out.returncode}: {out.stdout} {out.stderr[-600:]}"
    if "ADAPTER-OPENED" in out.stdout:
        # This machine has a GPU: 'hardware' must not have fallen back to lavapipe.
        device_type = out.stdout.split("ADAPTER-OPENED", 1)[1].strip()
        assert device_type in ("DiscreteGpu", "IntegratedGpu", "VirtualGpu"), out.stdout
        return
    assert "ADAPTER-ERROR" in out.stdout, f"{out.stdout} {out.stderr[-600:]}"
    assert "mesa-vulkan-drivers" in out.stdout
