"""A detail texture that tints the diffuse terms only (Material.untinted_specular):
on every shading path the frame is the detail times the frame without the
specular, plus the specular frame with no detail; acquisition's detail is
made to match, and the asset keeps the choice."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import facerelight as fr
from facerelight.errors import AssetError
from facerelight.io.asset import FORMAT_VERSION, RelightableFace
from facerelight.rendering.relight import flash_light
from reference import uv_sphere

CENTRE = (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def scene():
    mesh = uv_sphere(50.0, CENTRE, rings=64, segments=128)
    cam = fr.Camera.look_at(eye=(40, 60, 300), target=CENTRE, fov_y_deg=25, size=(128, 112))
    uv = cam.project(mesh.positions) / np.array([cam.width, cam.height])
    mesh = mesh.with_uvs(uv)
    lights = [
        fr.Light(position=(200.0, 150.0, 250.0), color=(0.9, 0.8, 0.7), power=1.0),
        fr.Light(direction=(-1.0, 0.3, 0.5), color=(0.2, 0.3, 0.5), power=0.8),
    ]
    # Multipliers from 0.3 to 5 along u, three colours apart (2^k = 8 in 8 bits).
    ramp = np.linspace(0.3, 5.0, 64, dtype=np.float32)
    detail = np.stack([np.tile(ramp, (64, 1)) * f for f in (1.0, 0.7, 0.4)], axis=-1)
    return mesh, cam, lights, detail


MATERIALS = {
    "phong": fr.Material(
        ambient=(0.3, 0.2, 0.1), diffuse=(0.6, 0.5, 0.4), specular=(0.5, 0.5, 0.5), shininess=12.0
    ),
    "ggx": fr.Material(
        ambient=(0.3, 0.2, 0.1),
        diffuse=(0.6, 0.5, 0.4),
        specular=(1.2, 1.2, 1.2),
        specular_model="ggx",
        diffuse_model="burley",
        roughness=0.2,
    ),
}
# A sky brighter above, for the harmonics' specular term under GGX.
SKY = fr.SHAmbient(
    np.array([[0.6, 0.6, 0.7], [0.3, 0.3, 0.35]] + [[0.0, 0.0, 0.0]] * 7, np.float32)
)


def highlight_weight(d: np.ndarray, knee: float) -> np.ndarray:
    """What the detail d leaves of an untinted highlight (Material.untinted_knee):
    1 at and above the knee, w + (1 - w) d with w = d / knee below it."""
    if knee <= 0:
        return np.ones_like(d)
    w = np.minimum(d / knee, 1.0)
    return w + (1.0 - w) * d


@pytest.mark.parametrize("knee", [0.0, 0.6])
@pytest.mark.parametrize("model", sorted(MATERIALS))
@pytest.mark.parametrize("detail_format", ["rgba16f", "rgba8"])
@pytest.mark.parametrize(
    "path",
    [
        {"lighting": "pixel", "shading": "forward"},
        {"lighting": "pixel", "shading": "deferred"},
        {"lighting": "vertex"},
    ],
    ids=["forward", "deferred", "vertex"],
)
def test_the_detail_leaves_the_specular_untinted(scene, model, detail_format, path, knee):
    mesh, cam, lights, detail = scene
    r = fr.Renderer(size=cam.size, target="rgba16f", detail_format=detail_format)
    m = dataclasses.replace(MATERIALS[model], untinted_specular=True, untinted_knee=knee)
    ambient = SKY if model == "ggx" else (0.05, 0.04, 0.03)
    kw = dict(shadows=False, reuse_lights=False, **path)

    def frame(material, d=detail, amb=ambient):
        return r.render(mesh, cam, lights, material, ambient=amb, detail=d, **kw)

    got = frame(m)
    diffuse = frame(dataclasses.replace(m, specular=(0.0, 0.0, 0.0)))
    # The specular terms alone, with no detail: no ambient, no diffuse colour.
    spec_only = dataclasses.replace(m, ambient=(0.0, 0.0, 0.0), diffuse=(0.0, 0.0, 0.0))
    specular = frame(spec_only, d=None, amb=SKY if model == "ggx" else (0.0, 0.0, 0.0))
    specular_tinted = frame(dataclasses.replace(spec_only, untinted_specular=False))
    # The detail at each pixel, as drawn: an ambient of 1 on a material of 1.
    flat = fr.Material(ambient=(1, 1, 1), diffuse=(0, 0, 0), specular=(0, 0, 0))
    d = r.render(mesh, cam, [], flat, ambient=(1.0, 1.0, 1.0), detail=detail, **kw)[..., :3]
    lit = got[..., 3] > 0.5
    want = diffuse[..., :3] + specular[..., :3] * highlight_weight(d, knee)
    err = np.abs(got[..., :3] - want)[lit]
    # Half floats and the 8-bit detail's steps (a few percent of the detail
    # times the diffuse), not the detail's factor of up to 5 on the highlights.
    assert np.percentile(err, 99) < 0.02 * max(float(want[lit].max()), 1.0)
    assert np.median(err) < 2e-3
    # The tinted highlight differs where the detail is far from 1: the test sees it.
    tinted_err = np.abs(diffuse[..., :3] + specular_tinted[..., :3] - want)[lit]
    assert tinted_err.max() > 10 * np.percentile(err, 99)


def test_a_knee_below_the_floor_of_one_over_d_is_drawn_as_it_is(scene):
    """A knee under 1/64 (the least detail 1 / d divides by) still weights
    the texels below it w + (1 - w) d, as acquisition solves for."""
    mesh, cam, lights, detail = scene
    dark = detail * np.float32(0.01)  # 0.0012 .. 0.05; 0.0045 .. 0.04 in view
    knee = 0.01
    r = fr.Renderer(size=cam.size, target="rgba16f")
    m = dataclasses.replace(MATERIALS["ggx"], untinted_specular=True, untinted_knee=knee)
    kw = dict(shadows=False, reuse_lights=False, lighting="pixel", shading="forward")
    got = r.render(mesh, cam, lights, m, ambient=SKY, detail=dark, **kw)
    diffuse = r.render(
        mesh,
        cam,
        lights,
        dataclasses.replace(m, specular=(0.0, 0.0, 0.0)),
        ambient=SKY,
        detail=dark,
        **kw,
    )
    spec_only = dataclasses.replace(m, ambient=(0.0, 0.0, 0.0), diffuse=(0.0, 0.0, 0.0))
    specular = r.render(mesh, cam, lights, spec_only, ambient=SKY, detail=None, **kw)
    flat = fr.Material(ambient=(1, 1, 1), diffuse=(0, 0, 0), specular=(0, 0, 0))
    d = r.render(mesh, cam, [], flat, ambient=(1.0, 1.0, 1.0), detail=dark, **kw)[..., :3]
    lit = got[..., 3] > 0.5
    below = lit[..., None] & (d < knee)
    assert below.sum() > 100
    want = diffuse[..., :3] + specular[..., :3] * highlight_weight(d, knee)
    np.testing.assert_allclose(got[..., :3][below], want[below], rtol=1e-2, atol=2e-4)


def test_the_static_shade_keeps_the_specular_untinted(scene):
    """One light moved, the other kept in the static shade (which is tinted
    only when added to the frame): the frame drawn whole to within rounding."""
    mesh, cam, lights, detail = scene
    m = dataclasses.replace(MATERIALS["ggx"], untinted_specular=True)
    cached = fr.Renderer(size=cam.size, target="rgba16f")
    whole = fr.Renderer(size=cam.size, target="rgba16f")
    # One upload: a detail given as an array is a new texture each frame,
    # which the static shade of an untinted specular does not outlive.
    kw = dict(shadows=False, ambient=SKY, detail=cached.upload_detail(detail), reuse_lights=True)
    moved = [lights[0], dataclasses.replace(lights[1], direction=(-0.8, 0.5, 0.6))]
    for ls in (lights, lights, lights, moved, moved):
        got = cached.render(mesh, cam, ls, m, **kw)
    assert cached.plan(mesh, moved, m, camera=cam, **kw)["kept_lights"]
    want = whole.render(
        mesh, cam, moved, m, reuse_lights=False, shadows=False, ambient=SKY, detail=detail
    )
    lit = want[..., 3] > 0.5
    np.testing.assert_allclose(got[..., :3][lit], want[..., :3][lit], rtol=2e-3, atol=2e-3)


def test_another_detail_is_not_read_from_the_static_shade(scene):
    """The static shade of an untinted specular holds it divided by the
    detail: a frame with another detail draws it anew."""
    mesh, cam, lights, detail = scene
    m = dataclasses.replace(MATERIALS["ggx"], untinted_specular=True)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    whole = fr.Renderer(size=cam.size, target="rgba16f")
    first = r.upload_detail(detail)
    other_array = np.ascontiguousarray(detail[:, ::-1])
    other = r.upload_detail(other_array)
    kw = dict(shadows=False, ambient=SKY, reuse_lights=True)
    for _ in range(3):
        r.render(mesh, cam, lights, m, detail=first, **kw)
    assert r.plan(mesh, lights, m, camera=cam, detail=first, **kw)["kept_lights"]
    assert not r.plan(mesh, lights, m, camera=cam, detail=other, **kw)["kept_lights"]
    got = r.render(mesh, cam, lights, m, detail=other, **kw)
    want = whole.render(mesh, cam, lights, m, detail=other_array, **{**kw, "reuse_lights": False})
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=2e-3)


def test_the_acquired_detail_is_the_photo_less_the_specular_over_the_diffuse(tmp_path):
    # The flash re-render below is circular by construction (each detail is made
    # from that photo); what it tests is that both details differ and both give it back.
    acquired = fr.acquire_sample()
    face = acquired.face
    assert face.material.untinted_specular and face.shading.untinted_specular
    tinted = fr.acquire_sample(fr.AcquireOptions(untinted_specular=False)).face
    assert not tinted.material.untinted_specular
    # Both reproduce the flash photo: the detail absorbs what the model misses.
    skin = acquired.skin_mask
    for f in (face, tinted):
        img = fr.relight(f, [flash_light(f)])
        err = np.abs(img[..., :3] - acquired.photo[..., :3])[skin & (img[..., 3] > 0.5)]
        assert np.median(err) < 2e-3
    # ... with different details: the untinted one is the photo less the
    # highlight over the diffuse, not the photo over both.
    assert np.abs(face.detail - tinted.detail).max() > 0.05
    # The asset says so and keeps it.
    face.save(tmp_path / "u")
    text = (tmp_path / "u" / "params.json").read_text()
    assert f'"format_version": {FORMAT_VERSION}' in text and '"untinted_specular": true' in text
    loaded = RelightableFace.load(tmp_path / "u")
    assert loaded.material.untinted_specular and loaded.shading == face.shading


def test_an_older_asset_with_an_untinted_specular_is_refused(tmp_path) -> None:
    face = fr.acquire_sample(fr.AcquireOptions(specular_model="phong")).face
    shading = face.shading
    assert shading.specular == "phong" and shading.untinted_specular
    face.save(tmp_path / "p")
    params = tmp_path / "p" / "params.json"
    # Phong with an untinted detail is not the paper's: version 3, not 1.
    assert f'"format_version": {FORMAT_VERSION}' in params.read_text()
    assert RelightableFace.load(tmp_path / "p").shading == shading
    params.write_text(
        params.read_text().replace(f'"format_version": {FORMAT_VERSION}', '"format_version": 2')
    )
    with pytest.raises(AssetError, match="untinted_specular needs format_version 3"):
        RelightableFace.load(tmp_path / "p")
