"""Hostile inputs to the Python API: wrong types at every public entry point.

Each case must be refused where it was passed, with the library's own error
(an :class:`~facerelight.errors.ArgumentTypeError`, also a ``TypeError``,
for a wrong type; an :class:`~facerelight.errors.InputError`, also a
``ValueError``, for a right type with a wrong value) whose message names the
argument and says what it got, never a raw TypeError or AttributeError from
deep inside. Frames here are 64x64.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import facerelight as fr
from facerelight.acquisition.pipeline import acquire
from facerelight.data import sample_capture_dir, sample_face_dir, sample_inputs
from facerelight.errors import ArgumentTypeError, FaceRelightError, InputError
from facerelight.io.asset import RelightableFace
from facerelight.io.images import read_linear, read_mask, write_exr, write_png
from facerelight.io.landmarks import Landmarks
from facerelight.rendering.options import FrameOptions
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import check_frame_size, gpu

SIZE = (64, 64)
CAP = sample_capture_dir()
FACE = sample_face_dir()


@dataclass
class Scene:
    renderer: fr.Renderer
    mesh: fr.Mesh
    camera: fr.Camera
    lights: list[fr.Light]
    face: RelightableFace


@pytest.fixture(scope="module")
def scene() -> Scene:
    positions = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    mesh = fr.Mesh(positions, np.array([[0, 1, 2], [0, 2, 3]], np.uint32))
    camera = fr.Camera.look_at((0, 0, 10), (0, 0, 0), size=SIZE)
    face = RelightableFace(
        mesh=mesh.with_uvs(np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)),
        detail=np.ones((4, 4, 3), np.float32),
        material=fr.Material(),
        flash_position=np.array([0.0, 0.0, 10.0]),
        flash_direction=np.array([0.0, 0.0, 1.0]),
        flash_rgb=np.ones(3),
        ambient_rgb=np.zeros(3),
        camera=camera,
    )
    return Scene(
        fr.Renderer(size=SIZE, target="rgba8"), mesh, camera, [fr.Light(direction=(0, 0, 1))], face
    )


def _acquire(**kw: Any) -> Any:
    return acquire(**{**sample_inputs(), **kw})


def _render(s: Scene, **kw: Any) -> Any:
    args: dict[str, Any] = dict(mesh=s.mesh, camera=s.camera, lights=s.lights)
    args.update(kw)
    return s.renderer.render(**args)


def _plan(s: Scene, **kw: Any) -> Any:
    args: dict[str, Any] = dict(mesh=s.mesh, lights=s.lights)
    args.update(kw)
    return s.renderer.plan(**args)


IMG = np.zeros((4, 4, 3), np.float32)
SUN = fr.Light(direction=(0, 0, 1))

# (id, call, argument named in the message, TypeError or ValueError)
Case = tuple[str, Callable[[Scene], Any], str, type]
CASES: list[Case] = [
    # Paths: None, numbers and bytes are not paths.
    ("Mesh.load(None)", lambda s: fr.Mesh.load(None), "path", TypeError),
    ("Mesh.load(3)", lambda s: fr.Mesh.load(3), "path", TypeError),
    ("Mesh.load(bytes)", lambda s: fr.Mesh.load(b"face.obj"), "path", TypeError),
    ("Camera.load(None)", lambda s: fr.Camera.load(None), "path", TypeError),
    ("Camera.load(float)", lambda s: fr.Camera.load(1.5), "path", TypeError),
    ("load_lights(None)", lambda s: fr.load_lights(None), "path", TypeError),
    ("load_lights(bytes)", lambda s: fr.load_lights(b"lights.json"), "path", TypeError),
    ("load_lights(list)", lambda s: fr.load_lights(["a.json"]), "path", TypeError),
    ("RelightableFace.load(None)", lambda s: RelightableFace.load(None), "path", TypeError),
    ("RelightableFace.load(int)", lambda s: RelightableFace.load(7), "path", TypeError),
    ("RelightableFace.save(None)", lambda s: s.face.save(None), "path", TypeError),
    ("RelightableFace.save(figures=list)", lambda s: s.face.save("x", [IMG]), "figures", TypeError),
    ("Landmarks.load(None)", lambda s: Landmarks.load(None), "path", TypeError),
    ("read_linear(None)", lambda s: read_linear(None), "path", TypeError),
    ("read_linear(bytes)", lambda s: read_linear(b"photo.png"), "path", TypeError),
    ("read_linear('')", lambda s: read_linear(""), "path", ValueError),
    ("read_mask(int)", lambda s: read_mask(3), "path", TypeError),
    ("write_png(None)", lambda s: write_png(None, IMG), "path", TypeError),
    ("write_exr(int)", lambda s: write_exr(5, IMG), "path", TypeError),
    # Lights and materials.
    (
        "Light(power=str)",
        lambda s: fr.Light(direction=(0, 0, 1), power="1.0"),
        "light.power",
        TypeError,
    ),
    (
        "Light(power=None)",
        lambda s: fr.Light(direction=(0, 0, 1), power=None),
        "light.power",
        TypeError,
    ),
    (
        "Light(casts_shadow=str)",
        lambda s: fr.Light(direction=(0, 0, 1), casts_shadow="no"),
        "light.casts_shadow",
        TypeError,
    ),
    (
        "Light(attenuation_distance=None)",
        lambda s: fr.Light(position=(0, 0, 1), attenuation_distance=None),
        "light.attenuation_distance",
        TypeError,
    ),
    (
        "Material(shininess=str)",
        lambda s: fr.Material(shininess="2"),
        "material.shininess",
        TypeError,
    ),
    # acquire(): every argument, before any work.
    ("acquire(mesh=None)", lambda s: _acquire(mesh=None), "mesh", TypeError),
    ("acquire(mesh=int)", lambda s: _acquire(mesh=3), "mesh", TypeError),
    ("acquire(mesh=bytes)", lambda s: _acquire(mesh=b"james.obj"), "mesh", TypeError),
    ("acquire(camera=None)", lambda s: _acquire(camera=None), "camera", TypeError),
    ("acquire(camera=dict)", lambda s: _acquire(camera={"K": 1}), "camera", TypeError),
    ("acquire(photo=None)", lambda s: _acquire(photo=None), "photo", TypeError),
    ("acquire(photo=bytes)", lambda s: _acquire(photo=b"flash.png"), "photo", TypeError),
    ("acquire(probe=int)", lambda s: _acquire(probe=5), "probe", TypeError),
    ("acquire(mask=float)", lambda s: _acquire(mask=3.0), "mask", TypeError),
    ("acquire(landmarks=int)", lambda s: _acquire(landmarks=7), "landmarks", TypeError),
    ("acquire(options=str)", lambda s: _acquire(options="fast"), "options", TypeError),
    ("acquire(progress=str)", lambda s: _acquire(progress="yes"), "progress", TypeError),
    ("acquire(renderer=str)", lambda s: _acquire(renderer="gpu"), "renderer", TypeError),
    # Renderer(): size and the other settings.
    ("Renderer(size=floats)", lambda s: fr.Renderer(size=(1.5, 2)), "size", TypeError),
    ("Renderer(size=bools)", lambda s: fr.Renderer(size=(True, True)), "size", TypeError),
    ("Renderer(size=negative)", lambda s: fr.Renderer(size=(-4, 8)), "size", ValueError),
    ("Renderer(size=zero)", lambda s: fr.Renderer(size=(0, 8)), "size", ValueError),
    ("Renderer(size=None)", lambda s: fr.Renderer(size=None), "size", TypeError),
    ("Renderer(size=str)", lambda s: fr.Renderer(size="64x64"), "size", TypeError),
    ("Renderer(size=3 values)", lambda s: fr.Renderer(size=(8, 8, 8)), "size", TypeError),
    ("Renderer(target=None)", lambda s: fr.Renderer(SIZE, target=None), "target", TypeError),
    ("Renderer(target=bad)", lambda s: fr.Renderer(SIZE, target="rgb"), "target", ValueError),
    (
        "Renderer(shadow_map_size=float)",
        lambda s: fr.Renderer(SIZE, shadow_map_size=512.5),
        "shadow_map_size",
        TypeError,
    ),
    ("Renderer(adapter=int)", lambda s: fr.Renderer(SIZE, adapter=3), "adapter", TypeError),
    ("gpu(adapter=bytes)", lambda s: gpu(b"software"), "adapter", TypeError),
    ("check_frame_size(floats)", lambda s: check_frame_size((1.5, 2)), "size", TypeError),
    # Renderer.render(), plan(), stream(), upload(), gbuffer(), upload_eyes().
    ("render(mesh=None)", lambda s: _render(s, mesh=None), "mesh", TypeError),
    ("render(mesh=path)", lambda s: _render(s, mesh="face.obj"), "mesh", TypeError),
    ("render(camera=None)", lambda s: _render(s, camera=None), "camera", TypeError),
    ("render(camera=dict)", lambda s: _render(s, camera={"K": 1}), "camera", TypeError),
    ("render(lights=None)", lambda s: _render(s, lights=None), "lights", TypeError),
    ("render(lights=Light)", lambda s: _render(s, lights=SUN), "lights", TypeError),
    ("render(lights=str)", lambda s: _render(s, lights="sun"), "lights", TypeError),
    (
        "render(lights=[Light, str])",
        lambda s: _render(s, lights=[SUN, "x"]),
        "lights[1]",
        TypeError,
    ),
    ("render(lights=[dict])", lambda s: _render(s, lights=[{"power": 1}]), "lights[0]", TypeError),
    ("render(material=str)", lambda s: _render(s, material="skin"), "material", TypeError),
    ("render(ambient=str)", lambda s: _render(s, ambient="dark"), "ambient", TypeError),
    ("render(ambient=None)", lambda s: _render(s, ambient=None), "ambient", TypeError),
    ("render(detail=str)", lambda s: _render(s, detail="detail.exr"), "detail", TypeError),
    ("render(shadows=str)", lambda s: _render(s, shadows="no"), "shadows", TypeError),
    ("render(eyes=str)", lambda s: _render(s, eyes="left"), "eyes", TypeError),
    ("render(eyes=True)", lambda s: _render(s, eyes=True), "eyes", TypeError),
    ("render(readback=bool)", lambda s: _render(s, readback=False), "readback", TypeError),
    ("render(readback=str)", lambda s: _render(s, readback="no"), "readback", ValueError),
    (
        "render(options=dict)",
        lambda s: _render(s, options={"shadows": False}),
        "options",
        TypeError,
    ),
    ("render(unknown option)", lambda s: _render(s, cull=True), "cull", TypeError),
    ("plan(camera=str)", lambda s: _plan(s, camera="c.json"), "camera", TypeError),
    ("FrameOptions(shadows=str)", lambda s: FrameOptions(shadows="no"), "shadows", TypeError),
    ("FrameOptions(pcf_radius=9)", lambda s: FrameOptions(pcf_radius=9), "pcf_radius", ValueError),
    ("render(pcf_radius=None)", lambda s: _render(s, pcf_radius=None), "pcf_radius", TypeError),
    (
        "render(doubling_passes=float)",
        lambda s: _render(s, doubling_passes=1.5),
        "doubling_passes",
        TypeError,
    ),
    ("render(lighting=int)", lambda s: _render(s, lighting=1), "lighting", TypeError),
    ("render(shading=None)", lambda s: _render(s, shading=None), "shading", TypeError),
    ("render(readback=type)", lambda s: _render(s, readback=np.float32), "readback", TypeError),
    ("plan(lights=None)", lambda s: _plan(s, lights=None), "lights", TypeError),
    ("plan(material=str)", lambda s: _plan(s, material="skin"), "material", TypeError),
    ("plan(mesh=int)", lambda s: _plan(s, mesh=1), "mesh", TypeError),
    ("stream(frames=None)", lambda s: list(s.renderer.stream(None)), "frames", TypeError),
    ("stream(frames=[None])", lambda s: list(s.renderer.stream([None])), "frames[0]", TypeError),
    (
        "stream(frames=[{lights: None}])",
        lambda s: list(s.renderer.stream([{"lights": None}], mesh=s.mesh, camera=s.camera)),
        "lights",
        TypeError,
    ),
    ("upload(None)", lambda s: s.renderer.upload(None), "mesh", TypeError),
    ("upload(dict)", lambda s: s.renderer.upload({"positions": []}), "mesh", TypeError),
    ("upload_detail(str)", lambda s: s.renderer.upload_detail("x.exr"), "detail", TypeError),
    ("gbuffer(mesh=None)", lambda s: s.renderer.gbuffer(None, s.camera), "mesh", TypeError),
    ("gbuffer(camera=None)", lambda s: s.renderer.gbuffer(s.mesh, None), "camera", TypeError),
    ("upload_eyes(forward=str)", lambda s: s.renderer.upload_eyes([], "up"), "forward", TypeError),
    (
        "upload_eyes(radius=None)",
        lambda s: s.renderer.upload_eyes([], (0, 0, 1), None),
        "radius",
        TypeError,
    ),
    # relight().
    ("relight(face=None)", lambda s: relight(None, s.lights), "face", TypeError),
    ("relight(face=path)", lambda s: relight("asset", s.lights), "face", TypeError),
    ("relight(lights=None)", lambda s: relight(s.face, None), "lights", TypeError),
    ("relight(lights=Light)", lambda s: relight(s.face, SUN), "lights", TypeError),
    (
        "relight(camera=str)",
        lambda s: relight(s.face, s.lights, camera="c.json"),
        "camera",
        TypeError,
    ),
    (
        "relight(renderer=str)",
        lambda s: relight(s.face, s.lights, renderer="r"),
        "renderer",
        TypeError,
    ),
    ("relight(size=floats)", lambda s: relight(s.face, s.lights, size=(1.5, 2)), "size", TypeError),
    (
        "relight(shadows=str)",
        lambda s: relight(s.face, s.lights, shadows="off"),
        "shadows",
        TypeError,
    ),
]


@pytest.mark.parametrize(("call", "arg", "kind"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_wrong_type_is_refused_naming_the_argument(
    scene: Scene, call: Callable[[Scene], Any], arg: str, kind: type, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FaceRelightError) as info:
        call(scene)
    e = info.value
    assert isinstance(e, kind), (type(e).__mro__, e)
    if kind is TypeError:
        assert isinstance(e, ArgumentTypeError), type(e)
    else:
        assert isinstance(e, InputError), type(e)
    message = str(e)
    assert message.startswith(f"{arg}:"), message
    assert "got" in message, message
    # Nothing was written by a refused call.
    assert list(tmp_path.iterdir()) == []


def test_a_wrong_type_is_also_an_input_error() -> None:
    """Code that caught InputError (or ValueError) for bad arguments keeps
    catching wrong types; code that catches TypeError catches them too."""
    assert issubclass(ArgumentTypeError, InputError)
    assert issubclass(ArgumentTypeError, ValueError)
    assert issubclass(ArgumentTypeError, TypeError)
    assert fr.ArgumentTypeError is ArgumentTypeError


def test_good_arguments_still_draw(scene: Scene) -> None:
    """Integers of numpy types, paths as Path or str, 0/1 flags: all accepted."""
    img = _render(scene, shadows=np.bool_(False), pcf_radius=np.int64(0), force_all_passes=0)
    assert img is not None and img.shape == (*SIZE[::-1], 4)
    r = fr.Renderer(size=(np.int32(32), np.int64(16)))
    assert r.size == (32, 16)
    assert fr.Camera.load(str(CAP / "camera.json")).size == fr.Camera.load(CAP / "camera.json").size


def test_size_over_the_device_limits_names_the_limit() -> None:
    """8192² on rgba16f needs a 512 MiB readback buffer: refused at once,
    naming size and the device's limit (item 5), never wgpu's text."""
    limits = gpu().limits()
    side = int((limits["max_buffer_size"] / 8) ** 0.5) + 1
    if side > limits["max_texture_dimension_2d"]:
        pytest.skip("this device's buffers hold any frame its textures can")
    with pytest.raises(InputError) as info:
        fr.Renderer(size=(side, side), target="rgba16f")
    message = str(info.value)
    assert message.startswith("size:"), message
    assert str(limits["max_buffer_size"]) in message and "max_buffer_size" in message
    assert "\n" not in message
    with pytest.raises(InputError, match="max_texture_dimension_2d"):
        fr.Renderer(size=(limits["max_texture_dimension_2d"] + 1, 4))
    with pytest.raises(InputError, match=r"^camera image_size: .*G-buffer"):
        check_frame_size((side, side), "camera image_size", "gbuffer")
