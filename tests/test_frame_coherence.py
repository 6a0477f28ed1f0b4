"""Frame coherence: the lights that stay put are kept as one float texture
between frames and only the lights that changed are drawn (FrameOptions
``reuse_lights``, asked for by frames that are seen rather than kept). Every
such frame must equal the frame drawn whole, to within one 8-bit step on an
8-bit target and 1e-3 (relative above 1) on a float one, whatever the
sequence of light edits, camera moves and face switches.

Without it (the default) a frame depends only on its inputs: the same
inputs give the same bytes through any renderer, whatever it drew before.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import facerelight as fr
from facerelight.data import sample_face_dir
from facerelight.io.landmarks import Landmarks
from facerelight.rendering.bench import orbited
from facerelight.rendering.relight import EYE_APEX_OFFSET_MM
from facerelight.rendering.renderer import CORNEA_RADIUS_MM
from reference import uv_sphere

FLASH = np.array([-24.1, 49.3, 2478.4])
SKIN = fr.Material.skin((0.6, 0.45, 0.35), specular_intensity=0.2, shininess=8.0)
GGX = dataclasses.replace(
    fr.Material.skin((0.55, 0.4, 0.3), specular_intensity=0.3, shininess=12.0),
    specular_model="ggx",
    diffuse_model="burley",
    roughness=0.4,
)
SIZE = (96, 96)
# What a frame of the random sequence changes (moving one light is the
# viewer's case, so it comes up most).
EDITS = ["none", "none", "one", "one", "one", "some", "colour", "camera", "mesh", "model", "eyes"]


def _ring(n: int, rng: np.random.Generator) -> list[fr.Light]:
    """n point lights on a ring in front of the face, of mixed colours."""
    lights = []
    for k in range(n):
        a = 2 * np.pi * k / n + rng.uniform(-0.2, 0.2)
        position = FLASH + np.array([1400 * np.cos(a), 900 * np.sin(a), -400.0])
        colour = tuple(rng.uniform(0.2, 0.9, 3))
        lights.append(fr.Light(position=tuple(position), color=colour, power=0.6))
    return lights


def _nudged(light: fr.Light, rng: np.random.Generator) -> fr.Light:
    return dataclasses.replace(
        light, position=tuple(np.asarray(light.position) + rng.normal(0.0, 60.0, 3))
    )


def _close(got: np.ndarray, want: np.ndarray, target: str) -> float:
    """The largest error in units of the frame's tolerance (<= 1 passes)."""
    err = np.abs(got[..., :3].astype(np.float64) - want[..., :3])
    if target == "rgba8":
        return float(err.max() * 255.0 / 1.0001)
    return float((err / (1e-3 * np.maximum(1.0, np.abs(want[..., :3])))).max())


def _beyond(got: np.ndarray, want: np.ndarray, target: str) -> int:
    """Pixels off by more than the frame's tolerance (see _close)."""
    err = np.abs(got[..., :3].astype(np.float64) - want[..., :3])
    if target == "rgba8":
        return int((err * 255.0 / 1.0001 > 1.0).any(axis=-1).sum())
    return int((err > 1e-3 * np.maximum(1.0, np.abs(want[..., :3]))).any(axis=-1).sum())


@pytest.mark.parametrize("target", ["rgba8", "rgba16f"])
def test_random_edits_give_the_frame_drawn_whole(face, photo_camera, target):
    rng = np.random.default_rng(15)
    kept_on, whole = (fr.Renderer(size=SIZE, target=target) for _ in range(2))
    cam = photo_camera.resized(*SIZE)
    lo, hi = face.bounds
    centre = (np.asarray(lo, np.float64) + hi) / 2
    sphere = uv_sphere(radius=60.0, centre=tuple(centre), rings=24, segments=32)
    meshes = [face, sphere]
    detail = np.clip(1.0 + 0.3 * rng.standard_normal((64, 64, 3)), 0.2, 3.0).astype(np.float32)
    details = [r.upload_detail(detail) for r in (kept_on, whole)]
    centres = np.stack(Landmarks.load(sample_face_dir() / "james.ljson").eye_centres())
    forward = cam.centre - centres.mean(axis=0)
    forward /= np.linalg.norm(forward)
    apex = centres - forward * (CORNEA_RADIUS_MM - EYE_APEX_OFFSET_MM)
    eye_handles = [r.upload_eyes(apex, forward) for r in (kept_on, whole)]
    lights = _ring(8, rng)
    mesh, material, shadows, eyes_on = face, SKIN, True, False
    reused = rebuilt = flips = 0
    for frame in range(48):
        edit = rng.choice(EDITS)
        if edit == "one":
            # The same light most of the time: the viewer's drag.
            k = 0 if rng.random() < 0.7 else int(rng.integers(8))
            lights[k] = _nudged(lights[k], rng)
        elif edit == "some":
            for k in rng.choice(8, size=3, replace=False):
                lights[k] = _nudged(lights[k], rng)
        elif edit == "colour":
            k = int(rng.integers(8))
            lights[k] = dataclasses.replace(lights[k], color=tuple(rng.uniform(0.1, 1.0, 3)))
        elif edit == "camera":
            cam = orbited(cam, centre, float(rng.uniform(-8, 8)))
        elif edit == "mesh":
            mesh = meshes[1] if mesh is meshes[0] else meshes[0]
        elif edit == "model":
            material = GGX if material is SKIN else SKIN
            shadows = not shadows
        elif edit == "eyes":
            eyes_on = not eyes_on
        images = []
        pairs = zip((kept_on, whole), details, eye_handles, (True, False))
        for r, d, e, reuse in pairs:
            images.append(
                r.render(
                    mesh,
                    cam,
                    lights,
                    material,
                    ambient=(0.03, 0.03, 0.03),
                    detail=d if mesh is face else None,
                    shadows=shadows,
                    pcf_radius=1,
                    eyes=e if eyes_on and mesh is face else None,
                    reuse_lights=reuse,
                )
            )
        plan = kept_on.last_plan
        assert whole.last_plan["kept_lights"] is None
        if plan["kept_lights"]:
            reused += 1
            rebuilt += bool(plan["static_shade_drawn"])
        worst = _close(images[0], images[1], target)
        # A shadow map redrawn into another depth slice (reuse_lights redraws
        # without a clear) rounds depth differently: a comparison at a
        # shadow's edge may flip. Measured: 1 pixel of 9,216, in 1 frame of 96.
        flipped = _beyond(images[0], images[1], target)
        assert flipped <= 4, (frame, edit, worst, flipped, plan["explain"])
        flips += flipped
    assert flips <= 4
    # The sequence exercised the texture: drawn anew and read many times.
    assert rebuilt >= 3 and reused - rebuilt >= 5, (reused, rebuilt)
    assert kept_on.static_shade_bytes == SIZE[0] * SIZE[1] * 16
    assert whole.static_shade_bytes == 0


def _why(plan: dict) -> str:
    return dict((n, w) for n, _, w in plan["passes"])["static shade"]


def test_the_planner_keeps_lights_that_stay_and_says_why(face, photo_camera):
    r = fr.Renderer(size=SIZE, target="rgba16f")
    cam = photo_camera.resized(*SIZE)
    lights = _ring(4, np.random.default_rng(1))
    kw = dict(shadows=True, pcf_radius=0, readback="none", reuse_lights=True)

    def frame(ls, camera=cam, **extra):
        r.render(face, camera, ls, SKIN, **{**kw, **extra})
        return r.last_plan

    assert "first frame" in _why(frame(lights))
    # Unchanged once: not yet worth a pass of its own.
    p = frame(lights)
    assert p["kept_lights"] is None and "one frame only" in _why(p)
    # Unchanged over two frames: drawn into the texture, then read.
    p = frame(lights)
    assert p["kept_lights"] == [0, 1, 2, 3] and p["static_shade_drawn"]
    p = frame(lights)
    assert p["kept_lights"] == [0, 1, 2, 3] and not p["static_shade_drawn"]
    assert "0 light(s) drawn" in _why(p)
    # No shadow map is drawn or read for a kept light.
    assert all(not redraw for _, _, redraw in p["shadow_layers"])
    # Light 2 starts moving: the others are kept, light 2 alone is drawn.
    moved = list(lights)
    rng = np.random.default_rng(2)
    moved[2] = _nudged(moved[2], rng)
    p = frame(moved)
    assert p["kept_lights"] == [0, 1, 3] and p["static_shade_drawn"]
    moved[2] = _nudged(moved[2], rng)
    p = frame(moved)
    assert p["kept_lights"] == [0, 1, 3] and not p["static_shade_drawn"]
    assert [layer[0] for layer in p["shadow_layers"]] == [2]
    # The camera moves: nothing is reusable but the shadow maps.
    lo, hi = face.bounds
    p = frame(moved, camera=orbited(cam, (np.asarray(lo, np.float64) + hi) / 2, 3.0))
    assert p["kept_lights"] is None and "camera" in _why(p)
    # Asked off, or every pass forced: drawn whole.
    assert frame(moved, reuse_lights=False)["kept_lights"] is None
    assert "not asked" in _why(frame(moved, reuse_lights=False))
    assert frame(moved, force_all_passes=True)["kept_lights"] is None


def test_lights_that_change_every_frame_are_drawn_whole(face, photo_camera):
    """A different light moving each frame: a texture drawn for them would be
    stale the next frame, so none is drawn."""
    r = fr.Renderer(size=SIZE, target="rgba8")
    cam = photo_camera.resized(*SIZE)
    rng = np.random.default_rng(3)
    lights = _ring(4, rng)
    for k in range(12):
        lights[k % 4] = _nudged(lights[k % 4], rng)
        r.render(face, cam, lights, SKIN, shadows=False, readback="none", reuse_lights=True)
        assert not r.last_plan["static_shade_drawn"], r.last_plan["explain"]
    assert r.static_shade_bytes == 0


def test_release_static_shade_frees_it_and_frames_stay_right(face, photo_camera):
    r = fr.Renderer(size=SIZE, target="rgba16f")
    cam = photo_camera.resized(*SIZE)
    lights = _ring(3, np.random.default_rng(4))
    first = None
    for _ in range(4):
        first = r.render(face, cam, lights, SKIN, shadows=False, reuse_lights=True)
    assert r.static_shade_bytes > 0 and r.last_plan["kept_lights"] == [0, 1, 2]
    r.release_static_shade()
    assert r.static_shade_bytes == 0
    again = r.render(face, cam, lights, SKIN, shadows=False, reuse_lights=True)
    # The held sum is forgotten with the texture: drawn anew, same image.
    assert r.last_plan["static_shade_drawn"]
    np.testing.assert_allclose(again, first, rtol=1e-3, atol=1e-4)


def _scenes(face, photo_camera, rng: np.random.Generator) -> list[dict]:
    """Frames of several kinds: the face and a sphere, shadows with and
    without PCF or soft, both reflectance models, per-vertex lighting, eyes."""
    cam = photo_camera.resized(*SIZE)
    lo, hi = face.bounds
    centre = (np.asarray(lo, np.float64) + hi) / 2
    sphere = uv_sphere(radius=60.0, centre=tuple(centre), rings=24, segments=32)
    lights = _ring(4, rng)
    broad = [dataclasses.replace(x, size_deg=12.0) for x in lights[:2]]
    base = dict(mesh=face, camera=cam, lights=lights, material=SKIN, ambient=(0.03, 0.03, 0.03))
    return [
        {**base, "shadows": True, "pcf_radius": 1},
        {**base, "lights": [_nudged(x, rng) for x in lights], "shadows": True, "pcf_radius": 0},
        {**base, "material": GGX, "shadows": True, "pcf_radius": 2, "eyes": "eyes"},
        {**base, "lights": broad, "shadows": True, "soft_shadows": True, "pcf_radius": 1},
        {**base, "mesh": sphere, "shadows": True, "pcf_radius": 1},
        {**base, "camera": orbited(cam, centre, 5.0), "shadows": False, "lighting": "vertex"},
        {**base, "lights": lights[:1], "shadows": True, "pcf_radius": 1, "detail": "detail"},
    ]


@pytest.mark.parametrize(("target", "seed"), [("rgba16f", 27), ("rgba8", 28)])
def test_a_frame_depends_only_on_its_inputs(face, photo_camera, target, seed):
    """A random history of frames through one renderer (faces switched, lights
    moved, models, shadow kinds and eyes toggled), with the default options:
    every frame is bit for bit the frame a new renderer draws of the same
    inputs, however often and after whatever it comes."""
    rng = np.random.default_rng(seed)
    scenes = _scenes(face, photo_camera, rng)
    detail = np.clip(1.0 + 0.3 * rng.standard_normal((64, 64, 3)), 0.2, 3.0).astype(np.float32)
    centres = np.stack(Landmarks.load(sample_face_dir() / "james.ljson").eye_centres())
    cam = photo_camera.resized(*SIZE)
    forward = cam.centre - centres.mean(axis=0)
    forward /= np.linalg.norm(forward)
    apex = centres - forward * (CORNEA_RADIUS_MM - EYE_APEX_OFFSET_MM)

    def draw(r: fr.Renderer, k: int) -> np.ndarray:
        kw = dict(scenes[k])
        if kw.get("eyes") == "eyes":
            kw["eyes"] = r.upload_eyes(apex, forward)
        if kw.get("detail") == "detail":
            kw["detail"] = detail
        out = r.render(**kw)
        assert r.last_plan["kept_lights"] is None
        return out

    fresh = [draw(fr.Renderer(size=SIZE, target=target), k) for k in range(len(scenes))]
    history = fr.Renderer(size=SIZE, target=target)
    order = [int(k) for k in rng.integers(0, len(scenes), 24)]
    # Each kind of frame comes up at least twice, some in a row.
    order += [k for k in range(len(scenes)) for _ in range(2)]
    rng.shuffle(order)
    for step, k in enumerate(order):
        got = draw(history, k)
        assert np.array_equal(got, fresh[k]), (step, k, np.abs(got - fresh[k]).max())


def test_relight_gives_the_same_bytes_through_a_shared_renderer():
    """The sample under side30 three times, and faces A, B, A, through one
    renderer: each frame is the frame of a new renderer."""
    from facerelight.data import sample_capture_dir

    cap = sample_capture_dir()
    a = fr.acquire_sample().face
    b = fr.acquire_sample(fr.AcquireOptions(untinted_specular=False)).face
    lights, ambient = fr.load_lights(cap / "lights" / "side30.json")
    shared = fr.Renderer(size=a.camera.size)
    want = {
        name: fr.relight(f, lights, ambient=ambient, renderer=fr.Renderer(size=a.camera.size))
        for name, f in (("a", a), ("b", b))
    }
    for name in "aaabab":
        got = fr.relight(a if name == "a" else b, lights, ambient=ambient, renderer=shared)
        assert np.array_equal(got, want[name]), (name, np.abs(got - want[name]).max())
