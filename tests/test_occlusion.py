"""The environment's ambient on a face with relief: ambient occlusion and
bent normals baked in uv space weight the spherical-harmonic ambient, and
the GGX lobe reflects the harmonics (split-sum), against analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

import facerelight as fr
from facerelight.environment_lights import SHAmbient
from facerelight.io.asset import RelightableFace
from reference import grey_face, pixel_rays

Y00 = 0.282094792


def _uniform_sh(irradiance: float) -> SHAmbient:
    c = np.zeros((9, 3), np.float32)
    # E(n) = c0 Y00 for a constant irradiance.
    c[0] = irradiance / Y00
    return SHAmbient(c)


def _floor_and_wall(wall: bool, size: int = 64) -> RelightableFace:
    """A 2 x 2 floor facing +z (uv: the floor seen from above), seen from
    straight above, with a tall wall facing +x along its left edge."""
    n = 17
    xs = np.linspace(-1, 1, n)
    gx, gy = np.meshgrid(xs, xs)
    pos = np.stack([gx.ravel(), gy.ravel(), np.zeros(n * n)], 1)
    uv = np.stack([(gx.ravel() + 1) / 2, (1 - gy.ravel()) / 2], 1)
    tris = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i
            tris += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    if wall:
        base = len(pos)
        w = np.array([[-1.0, -5, -1], [-1.0, 5, -1], [-1.0, 5, 6], [-1.0, -5, 6]])
        pos = np.vstack([pos, w])
        uv = np.vstack([uv, np.zeros((4, 2))])
        tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    mesh = fr.Mesh(pos.astype(np.float32), np.array(tris, np.uint32)).with_uvs(
        uv.astype(np.float32)
    )
    cam = fr.Camera.look_at((0, 0, 40), (0, 0, 0), fov_y_deg=3.2, size=(size, size))
    return grey_face(mesh, cam, detail_side=8)


def test_a_wall_darkens_the_floor_beside_it_and_only_with_occlusion():
    sky = _uniform_sh(1.0)
    open_floor = _floor_and_wall(wall=False)
    walled = _floor_and_wall(wall=True)
    occ = open_floor.occlusion()
    assert occ.shape == (512, 512, 4) and occ.dtype == np.float32
    # An open plane sees the whole sky along its normal.
    np.testing.assert_allclose(occ[..., 3], 1.0, atol=1e-6)
    np.testing.assert_allclose(occ[..., 2], 1.0, atol=1e-3)
    flat = fr.relight(open_floor, [], ambient=sky)[..., 0]
    img = fr.relight(walled, [], ambient=sky)[..., 0]
    plain = fr.relight(walled, [], ambient=sky, ambient_occlusion=False)[..., 0]
    row = 32
    # No occlusion: A_m E = 0.5 everywhere; the open floor is the same.
    np.testing.assert_allclose(plain[row, 4:60], 0.5, atol=2e-3)
    np.testing.assert_allclose(flat[row, 4:60], 0.5, atol=2e-3)
    # With it: half the sky at the wall's foot (image left, world -x),
    # more away from it (the wall, 7 high, still hides a third of the sky
    # two units away).
    assert img[row, 8] == pytest.approx(0.25, abs=0.03)
    assert np.all(np.diff(img[row, 8:60]) >= -2e-3)
    assert img[row, 60] > 1.2 * img[row, 8]
    # The baked texture says the same: A at the wall's foot about 1/2,
    # bent away from it (+x).
    o = walled.occlusion()[256, 40]
    assert o[3] == pytest.approx(0.5, abs=0.08) and o[0] > 0.2


def _centre_n_dot_v(camera: fr.Camera) -> float:
    """n.v at the floor point (z = 0, normal +z) the centre pixel sees."""
    eye, rays = pixel_rays(camera)
    ray = rays[camera.height // 2, camera.width // 2]
    point = eye - ray * (eye[2] / ray[2])
    return float((eye - point)[2] / np.linalg.norm(eye - point))


# n.v of the views below: table entries (the split sum tabulates n.v = i / 15)
# and points half-way between two (0.3, 0.5), where it interpolates.
VIEWS = (0.2, 0.3, 0.5, 0.8, 1.0)


@pytest.mark.parametrize("alpha", [0.1, 0.2, 0.4])
def test_the_lobe_reflects_a_uniform_sky_as_its_directional_albedo(alpha):
    """Under a uniform sky (irradiance 1 everywhere) a GGX surface with no
    diffuse and no ambient reflects S_m times the lobe's directional albedo
    f0 A + B at its n.v: the split sum's table against numeric integration
    of the library's own lobe (facerelight.acquisition.shading), seen from
    straight above down to n.v = 0.2, with skin's f0 and with f0 = 1 (A and
    B apart). Within 2 %: the table's 512 importance samples a row and its
    linear interpolation between rows (worst measured 1.8 %, alpha = 0.2
    and f0 = 1 at n.v = 0.2; at most 1.1 % elsewhere)."""
    from facerelight.acquisition.shading import ShadingModel
    from test_microfacet import lobe_albedo

    face = _floor_and_wall(wall=False, size=32)
    sky = _uniform_sh(1.0)
    for f0 in (0.04, 1.0):
        face.material = fr.Material(
            ambient=(0, 0, 0),
            diffuse=(0, 0, 0),
            specular=(1, 1, 1),
            specular_model="ggx",
            roughness=alpha,
            f0=f0,
        )
        model = ShadingModel("ggx", "lambert", roughness=alpha, f0=f0)
        for view in VIEWS:
            # Turned about x from straight above; the centre pixel sees the origin.
            eye = (0.0, -40.0 * np.sqrt(1.0 - view * view), 40.0 * view)
            cam = fr.Camera.look_at(eye, (0, 0, 0), fov_y_deg=3.2, size=(32, 32))
            img = fr.relight(face, [], ambient=sky, camera=cam, eyes=False)
            want = lobe_albedo(model, _centre_n_dot_v(cam))
            assert float(img[16, 16, 0]) == pytest.approx(want, rel=0.02), (f0, view)
    # The Phong model reflects no ambient (the paper's).
    face.material = fr.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1))
    assert float(fr.relight(face, [], ambient=sky)[16, 16, 0]) == 0.0
