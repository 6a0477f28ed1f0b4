"""OLAT bases: the lattice, the weights of an environment, and relighting a
basis equal to drawing the same lights at once (shadows included)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import facerelight as fr
from batch_cases import save_asset
from facerelight.batch import OlatBasis, fibonacci_directions, load_olat_basis, olat_weights
from facerelight.batch.manifest import Manifest, with_paths_from
from facerelight.batch.olat import olat_lights
from facerelight.errors import InputError

SIZE = (128, 128)
# rgba16f, the renderer's float target, stores half floats: each basis
# image and the direct frame are each rounded once to 11 significant bits.
HALF_EPS = 2.0**-11


@pytest.fixture(scope="module")
def face_path(tmp_path_factory) -> Path:
    return save_asset(tmp_path_factory.mktemp("olat-asset"))


@pytest.fixture(scope="module")
def face(face_path):
    return fr.RelightableFace.load(face_path)


@pytest.fixture(scope="module")
def renderer():
    return fr.Renderer(size=SIZE, target="rgba16f")


def test_fibonacci_directions_are_unit_and_spread_evenly():
    d = fibonacci_directions(200)
    assert d.shape == (200, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert abs(d.mean(axis=0)).max() < 0.01  # balanced over the sphere
    # Nearest-neighbour distances within a factor of two of each other.
    g = d @ d.T
    np.fill_diagonal(g, -2)
    nearest = np.arccos(np.clip(g.max(axis=1), -1, 1))
    assert nearest.max() / nearest.min() < 2.0
    with pytest.raises(InputError, match="olat"):
        fibonacci_directions(0)


def test_the_weights_of_an_environment_integrate_its_radiance():
    d = fibonacci_directions(32)
    uniform = np.full((64, 128, 3), 1.0 / np.pi, np.float32)
    w = olat_weights(d, uniform)
    # Radiance 1/pi over 4 pi steradians: 4 in all, about 4/32 each.
    np.testing.assert_allclose(w.sum(axis=0), 4.0, rtol=1e-6)  # 1/pi in float32
    assert w.min() > 0.5 * 4 / 32 and w.max() < 2.0 * 4 / 32
    # A map lit only straight above gives its weight to the top direction.
    top = np.zeros((64, 128, 3), np.float32)
    top[0, :, 1] = 5.0
    w = olat_weights(d, top, exposure_ev=1.0)
    assert np.argmax(w[:, 1]) == np.argmax(d[:, 1]) and w[:, 0].max() == 0
    assert w[:, 1].sum() == pytest.approx(2 * 5.0 * 2 * np.pi * (1 - np.cos(np.pi / 64)), 1e-9)
    # Turning the map turns the weights with it.
    side = np.zeros((64, 128, 3), np.float32)
    side[32, 64, :] = 1.0  # straight ahead (+z)
    for rot, axis in ((0.0, 2), (90.0, 0)):
        k = int(np.argmax(olat_weights(d, side, rotate_deg=rot)[:, 0]))
        assert np.argmax(np.abs(d[k])) == axis and d[k, axis] > 0


def test_relighting_the_basis_equals_drawing_the_lights_at_once(face, renderer):
    n = fr.MAX_LIGHTS  # one frame can draw them all at once
    d = fibonacci_directions(n)
    cam = face.camera.resized(*SIZE)
    basis = np.stack(
        [fr.relight(face, [x], ambient=None, camera=cam, renderer=renderer) for x in olat_lights(d)]
    )
    rng = np.random.default_rng(7)
    w = rng.uniform(0.05, 0.6, size=(n, 3))
    lights = [
        fr.Light(direction=tuple(d[i]), color=tuple(w[i] / w[i].max()), power=float(w[i].max()))
        for i in range(n)
    ]
    direct = fr.relight(face, lights, ambient=None, camera=cam, renderer=renderer)
    relit = fr.olat_relight(OlatBasis(d, basis), lights)
    np.testing.assert_allclose(olat_weights(d, lights), w, rtol=1e-15)
    # Each side rounded to half floats once per image: n + 1 roundings.
    diff = np.abs(relit[..., :3] - direct[..., :3])
    bound = (n + 1) * HALF_EPS * np.maximum(np.abs(direct[..., :3]), 2.0**-14)
    assert np.all(diff <= bound), float((diff / bound).max())
    np.testing.assert_array_equal(relit[..., 3], direct[..., 3])
    # Shadows are part of it: without them the same lights look otherwise.
    unshadowed = fr.relight(
        face, lights, ambient=None, camera=cam, renderer=renderer, shadows=False
    )
    assert np.abs(unshadowed[..., :3] - direct[..., :3]).max() > 100 * diff.max()
    assert np.mean(basis[..., :3].max(axis=3) == 0, axis=(1, 2)).min() > 0  # some texels unlit


def test_a_batch_basis_relights_as_the_environment_says(face_path, tmp_path):
    from facerelight.batch import run_batch

    out = tmp_path / "out"
    m = with_paths_from(Manifest(assets=[str(face_path)], olat=12, size=[64, 64]), Path.cwd())
    s = run_batch(m, out, workers=2, progress=False, say=lambda s: None)
    assert (s.done, s.failed) == (12, 0)
    doc = json.loads((out / "me" / "directions.json").read_text())
    np.testing.assert_allclose(doc["directions"], fibonacci_directions(12))
    assert doc["files"] == [f"olat-{i:03d}.exr" for i in range(12)]
    basis = load_olat_basis(out / "me")
    assert basis.images.shape == (12, 64, 64, 3)
    env = np.zeros((32, 64, 3), np.float32)
    env[8:16, 20:30] = (2.0, 1.5, 1.0)
    from_folder = fr.olat_relight(out / "me", env, rotate_deg=30.0)
    w = olat_weights(basis.directions, env, rotate_deg=30.0)
    expected = np.einsum("nc,nhwc->hwc", w, basis.images.astype(np.float64))
    np.testing.assert_allclose(from_folder, expected, rtol=1e-5, atol=1e-7)
    assert from_folder.max() > 0
    with pytest.raises(FileNotFoundError, match="olat-012"):
        (out / "me" / "directions.json").write_text(
            json.dumps({"directions": fibonacci_directions(13).tolist()})
        )
        fr.olat_relight(out / "me", env)
