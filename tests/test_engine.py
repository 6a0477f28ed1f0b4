"""The section-5 engine: shadows, eye highlights, per-vertex lighting and
the frame planner (minimal plans give the image of a plan with every pass
forced on)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import facerelight as fr
from facerelight.data import sample_capture_dir
from facerelight.lights import load_lights
from facerelight.rendering.relight import EYE_APEX_OFFSET_MM
from facerelight.rendering.renderer import CORNEA_RADIUS_MM
from reference import segments_blocked, surface_distance, uv_sphere

FLASH = (-24.1, 49.3, 2478.4)
SIDE = (1225.9, -10.7, 2143.5)
SKIN = fr.Material.skin((0.6, 0.45, 0.35), specular_intensity=0.2, shininess=8.0)


@pytest.fixture(scope="module")
def eyes_renderer(photo_camera):
    r = fr.Renderer(size=(512, 512), target="rgba16f")
    from facerelight.data import sample_face_dir
    from facerelight.io.landmarks import Landmarks

    marks = Landmarks.load(sample_face_dir() / "james.ljson")
    centres = np.stack(marks.eye_centres())
    forward = photo_camera.centre - centres.mean(axis=0)
    forward /= np.linalg.norm(forward)
    eyes = r.upload_eyes(centres - forward * (CORNEA_RADIUS_MM - EYE_APEX_OFFSET_MM), forward)
    return r, centres, eyes


def test_plan_drops_what_the_scene_does_not_need(face, renderer):
    lights = [
        fr.Light(position=FLASH),
        fr.Light(position=SIDE, power=0.0),
        fr.Light(position=SIDE, casts_shadow=False),
    ]
    plan = renderer.plan(face, lights, SKIN, shadows=True, pcf_radius=0, paper_doubling=True)
    runs = {name: (run, why) for name, run, why in plan["passes"]}
    assert plan["lights"] == [0, 2]
    assert "zero power" in runs["light 1"][1]
    assert not runs["shadow 2"][0] and "casts no shadow" in runs["shadow 2"][1]
    assert runs["shadow 0"][0]
    assert not runs["eyes"][0] and "no eyes" in runs["eyes"][1]
    # Two lights of power 1 on a skin of at most 0.6 + 0.2: 1.6 needs one doubling.
    assert plan["doubling_passes"] == 1
    assert "2^1" in plan["explain"]


def test_plan_skips_shadows_of_lights_behind_the_surface(renderer):
    quad = fr.Mesh(
        np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32),
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
    )
    behind = renderer.plan(quad, [fr.Light(position=(0.0, 0.0, -10.0))], shadows=True, pcf_radius=0)
    front = renderer.plan(quad, [fr.Light(position=(0.0, 0.0, 10.0))], shadows=True, pcf_radius=0)
    assert "faces away" in dict((n, w) for n, _, w in behind["passes"])["shadow 0"]
    assert front["shadow_layers"] and not behind["shadow_layers"]


def test_doubling_passes_cover_the_brightest_light(face, renderer):
    for power, want in [(0.5, 0), (1.0, 0), (1.5, 1), (3.0, 2), (7.0, 3)]:
        plan = renderer.plan(
            face,
            [fr.Light(position=FLASH, power=power)],
            fr.Material.skin((0.8,) * 3, 0.2, 8.0),
            shadows=False,
            paper_doubling=True,
        )
        # Bound: power * (0.8 + 0.2) <= 2^n.
        assert plan["doubling_passes"] == want, (power, plan["explain"])


def test_shadow_maps_are_kept_while_light_and_mesh_stay(face, photo_camera):
    r = fr.Renderer(size=(128, 128), target="rgba16f")
    cam = photo_camera.resized(128, 128)
    lights = [fr.Light(position=SIDE)]
    r.render(face, cam, lights, SKIN, shadows=True, pcf_radius=0)
    assert r.last_plan["shadow_layers"] == [(0, 0, True)]
    r.render(face, cam, lights, SKIN, shadows=True, pcf_radius=0)
    assert r.last_plan["shadow_layers"] == [(0, 0, False)]
    r.render(
        face, cam, [fr.Light(position=(1300.0, 0.0, 2100.0))], SKIN, shadows=True, pcf_radius=0
    )
    assert r.last_plan["shadow_layers"] == [(0, 0, True)]


@pytest.mark.parametrize("target", ["rgba8", "rgba16f"])
def test_minimal_plan_gives_the_forced_image(face, photo_camera, eyes_renderer, target):
    lights = [
        fr.Light(position=FLASH, power=1.5),
        fr.Light(position=SIDE, power=0.0),
        fr.Light(position=SIDE, casts_shadow=False, color=(0.3, 0.3, 0.4)),
    ]
    r = fr.Renderer(size=(256, 256), target=target)
    _, centres, _ = eyes_renderer
    cam = photo_camera.resized(256, 256)
    forward = cam.centre - centres.mean(axis=0)
    forward /= np.linalg.norm(forward)
    eyes = r.upload_eyes(centres - forward * 5.8, forward)
    kw = dict(ambient=(0.02, 0.02, 0.02), shadows=True, eyes=eyes, pcf_radius=1)
    minimal = r.render(face, cam, lights, SKIN, **kw)
    plan = r.last_plan
    forced = r.render(face, cam, lights, SKIN, force_all_passes=True, **kw)
    forced_passes = sum(run for _, run, _ in r.last_plan["passes"])
    assert forced_passes > sum(run for _, run, _ in plan["passes"])
    np.testing.assert_array_equal(minimal, forced)


def test_no_shadow_acne_under_the_flash(face, photo_camera, float_renderer):
    """Lit from the camera, hardly anything visible is in shadow: a shadowed
    render must match the unshadowed one (acne would speckle it)."""
    lights = [fr.Light(position=FLASH)]
    plain = float_renderer.render(face, photo_camera, lights, SKIN, shadows=False)
    shadowed = float_renderer.render(face, photo_camera, lights, SKIN, shadows=True, pcf_radius=1)
    covered = plain[..., 3] > 0.5
    rel = np.abs(shadowed[..., :3] - plain[..., :3]).max(axis=-1)[covered]
    assert np.mean(rel < 0.01) > 0.995


# Where a lit point is shadowed by the map within this many shadow-map texels
# of a shadow's edge (a shadow ray from a point that far aside is blocked), it
# is the map's resolution, not acne.
EDGE_TEXELS = 1.0


def _shadow_verdicts(face, photo_camera, caster_error):
    """Each light of the capture's validation sets alone, and two directional
    lights: the shadow map's verdict at points facing the light against a
    shadow ray cast on the mesh itself. Points: 1,500 at random and every
    one within 5.7 degrees of grazing (n.l < 0.1). The point lights' maps are
    drawn after 0, 62, 1 and 40 redraws of other positions, so in depth
    slices 0, 63, 1 and 42 over what those left. Per light: (name, points,
    grazing points, fraction in shadow, acne points, leak fraction over the
    random points)."""
    size = (256, 256)
    cam = photo_camera.resized(*size)
    r = fr.Renderer(size=size, target="rgba16f", shadow_caster_error=caster_error)
    g = r.gbuffer(face, cam)
    lo, hi = face.bounds
    texel = float(np.linalg.norm(hi - lo)) / 1024
    white = fr.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))
    rng = np.random.default_rng(7)
    cases = []
    for name in ("side30", "below20", "two_lights"):
        lights, _ = load_lights(sample_capture_dir() / "lights" / f"{name}.json")
        cases += [(name, light) for light in lights]
    cases += [
        ("directional side", fr.Light(direction=(0.5, 0.0, 0.866))),
        ("directional above left", fr.Light(direction=(-0.6, 0.5, 0.6))),
    ]
    redraws_before = iter((0, 62, 1, 40, 0, 0))
    out = []
    for name, light in cases:
        for k in range(next(redraws_before)):
            x, y, z = light.position
            moved = dataclasses.replace(light, position=(x + 0.5 * (k + 1), y, z))
            r.render(face, cam, [moved], white, shadows=True, pcf_radius=0)
        plain = r.render(face, cam, [light], white, shadows=False)[..., 0]
        shadowed = r.render(face, cam, [light], white, shadows=True, pcf_radius=0)[..., 0]
        if light.is_point:
            to_light = np.asarray(light.position, np.float64) - g.position
            to_light /= np.linalg.norm(to_light, axis=-1, keepdims=True)
        else:
            d = np.asarray(light.direction, np.float64)
            to_light = np.broadcast_to(d / np.linalg.norm(d), g.position.shape)
        n_dot_l = (g.normal * to_light).sum(axis=-1)
        # Every point the light reaches, however grazing (the shader's cut is 1e-4).
        ys, xs = np.nonzero(g.coverage & (n_dot_l > 1e-4) & (plain > 0))
        grazing = n_dot_l[ys, xs] < 0.1
        sampled = np.zeros(len(ys), bool)
        sampled[rng.choice(len(ys), size=min(1500, len(ys)), replace=False)] = True
        keep = sampled | grazing
        ys, xs, sampled, grazing = ys[keep], xs[keep], sampled[keep], grazing[keep]
        origins = g.position[ys, xs].astype(np.float64)
        dirs = to_light[ys, xs]

        def blocked(o, dirs=dirs, light=light):
            target = np.asarray(light.position) if light.is_point else o + 1e4 * dirs
            return segments_blocked(face, o, target)

        in_shadow = blocked(origins)
        lit = shadowed[ys, xs] / plain[ys, xs] > 0.5
        acne = np.flatnonzero(~in_shadow & ~lit)
        if len(acne):
            # Shadow rays from EDGE_TEXELS aside, across the light's direction.
            d = dirs[acne]
            a = np.cross(d, [0.0, 1.0, 0.0])
            a /= np.linalg.norm(a, axis=1, keepdims=True)
            b = np.cross(d, a)
            near_edge = np.zeros(len(acne), bool)
            for side in (a, -a, b, -b):
                near_edge |= blocked(origins[acne] + EDGE_TEXELS * texel * side, d)
            acne = acne[~near_edge]
        # Over the random points: near grazing the mesh's own faces block
        # rays the interpolated normal says face the light (the terminator),
        # which the normal offset lets through.
        leak = float(np.mean((in_shadow & lit)[sampled]))
        out.append((name, len(ys), int(grazing.sum()), float(in_shadow.mean()), len(acne), leak))
    return out


@pytest.mark.parametrize("caster_error", [0.0, 1.0])
def test_shadows_match_ray_casting(face, photo_camera, caster_error):
    """No acne: every lit point away from a shadow's edge comes out lit,
    grazing points included. Little light leaks: points in shadow come out
    lit only where the 1.5-texel normal offset reaches past a shadow's edge
    (measured 0.9 to 1.9 % of the random points). Both with the full mesh as
    caster and with the default caster; point and directional lights (the
    sample: 2,072 to 2,627 points a light, 612 to 1,213 of them grazing)."""
    verdicts = _shadow_verdicts(face, photo_camera, caster_error)
    assert len(verdicts) == 6
    for name, points, grazing, in_shadow, acne, leak in verdicts:
        where = (name, caster_error)
        assert points > 1500 and grazing > 50, where
        assert in_shadow > 0.02, where  # the test sees shadows at all
        assert acne == 0, (*where, acne)
        assert leak <= 0.02, (*where, leak)


def test_a_caster_two_texels_off_shows_acne(face, photo_camera):
    """The check above finds acne where there is some: a caster simplified
    within two texels shadows lit points away from any shadow edge
    (measured 5 of the 14,603 points: 3 under side30, 2 under two_lights'
    second light; none with the full mesh or the default caster)."""
    verdicts = _shadow_verdicts(face, photo_camera, 2.0)
    assert sum(acne for *_, acne, _ in verdicts) >= 4, verdicts


def test_shadow_caster_is_simplified_within_its_bound(face):
    full = fr.Renderer(size=(64, 64), shadow_caster_error=0.0, target="rgba8")
    coarse = fr.Renderer(size=(64, 64), shadow_caster_error=1.0, target="rgba8")
    whole, simplified = full.upload(face), coarse.upload(face)
    assert whole.caster_triangles == whole.triangle_count == face.triangle_count
    assert whole.caster_error_mesh_units == 0.0
    assert 0 < simplified.caster_triangles < 0.8 * face.triangle_count
    assert len(simplified.caster_indices) == simplified.caster_triangles
    np.testing.assert_array_equal(whole.caster_indices.shape, face.indices.shape)
    # The simplifier's own estimate: one texel of a 1024-texel map over the
    # bounding sphere.
    lo, hi = face.bounds
    texel = float(np.linalg.norm(hi - lo)) / 1024
    assert 0.0 < simplified.caster_error_mesh_units <= texel * 1.001
    # The distance measured both ways: from every vertex of the mesh to the
    # caster's surface, and from seven points on each caster triangle to the
    # mesh's. Measured: 99 % of points within 0.99 texel, the farthest 2.12
    # texels (0.88 mm) off: the estimate is not a bound on the distance.
    positions = face.positions.astype(np.float64)
    caster = simplified.caster_indices
    # Centre, edge midpoints and three points between (barycentric, sixths).
    weights = np.array(
        [[2, 2, 2], [3, 3, 0], [0, 3, 3], [3, 0, 3], [4, 1, 1], [1, 4, 1], [1, 1, 4]]
    )
    weights = weights / 6.0
    on_caster = np.einsum("sk,tkc->tsc", weights, positions[caster.astype(np.int64)])
    distance = (
        np.concatenate(
            [
                surface_distance(positions, positions, caster),
                surface_distance(on_caster.reshape(-1, 3), positions, face.indices),
            ]
        )
        / texel
    )
    assert np.percentile(distance, 99) <= 1.0
    assert distance.max() <= 2.25
    # The full mesh is its own caster.
    assert surface_distance(positions[:500], positions, whole.caster_indices).max() < 1e-6
    plan = coarse.plan(face, [fr.Light(position=SIDE)], SKIN, shadows=True, pcf_radius=0)
    why = dict((n, w) for n, _, w in plan["passes"])["shadow 0"]
    assert f"caster of {simplified.caster_triangles} of its {face.triangle_count}" in why
    plan = full.plan(face, [fr.Light(position=SIDE)], SKIN, shadows=True, pcf_radius=0)
    assert (
        f"the mesh's {face.triangle_count} triangles"
        in dict((n, w) for n, _, w in plan["passes"])["shadow 0"]
    )
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(fr.InputError, match="shadow_caster_error"):
            fr.Renderer(size=(64, 64), shadow_caster_error=bad, target="rgba8")
    with pytest.raises(fr.InputError, match="shadow_caster_error"):
        fr.Renderer(size=(64, 64), shadow_caster_error="1", target="rgba8")  # type: ignore[arg-type]


def _ball_over_floor(ball_radius: float = 20.0) -> tuple[fr.Mesh, int]:
    """A sphere 5 units above a 200-unit square floor at y = 0, and the
    index of the floor's first triangle."""
    ball = uv_sphere(ball_radius, (0.0, ball_radius + 5.0, 0.0), rings=32, segments=64)
    floor_p = np.array([[-100, 0, -100], [100, 0, -100], [100, 0, 100], [-100, 0, 100]], np.float32)
    floor_i = np.array([[0, 2, 1], [0, 3, 2]], np.uint32) + len(ball.positions)
    mesh = fr.Mesh(
        np.concatenate([ball.positions, floor_p]),
        np.concatenate([ball.indices, floor_i]),
        np.concatenate([ball.normals, np.tile([[0, 1, 0]], (4, 1))]).astype(np.float32),
    )
    return mesh, ball.triangle_count


OVER_FLOOR = fr.Camera.look_at(eye=(0, 300, 200), target=(0, 0, 0), fov_y_deg=40, size=(200, 200))
MATTE_WHITE = fr.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))


def test_redrawn_shadow_maps_forget_what_earlier_draws_left():
    """Layers are cleared only every 64th redraw; in between, what an
    earlier draw left must cast no shadow. A big ball's map, then a small
    ball's in the same layer (the mesh changed): the floor where only the
    big ball shadowed is lit again, and stays so over 70 redraws (a full
    cycle of depth slices, the clearing one included) with the light moving."""
    big, big_floor = _ball_over_floor(40.0)
    small, small_floor = _ball_over_floor(10.0)
    r = fr.Renderer(size=OVER_FLOOR.size, target="rgba16f")
    light = fr.Light(position=(0.0, 1000.0, 0.0))
    g = r.gbuffer(small, OVER_FLOOR)
    seen_past_big = r.gbuffer(big, OVER_FLOOR).triangle >= big_floor
    xz = np.linalg.norm(g.position[..., [0, 2]], axis=-1)
    # Floor in both views, under the big ball's shadow, outside the small one's.
    between = g.coverage & (g.triangle >= small_floor) & seen_past_big & (xz > 20.0) & (xz < 35.0)
    assert between.sum() > 50
    lum = r.render(big, OVER_FLOOR, [light], MATTE_WHITE, shadows=True, pcf_radius=0)[..., 0]
    assert r.last_plan["shadow_layers"] == [(0, 0, True)]
    assert lum[between].max() < 0.05
    for k in range(70):
        moved = fr.Light(position=(0.1 * (k % 2), 1000.0, 0.0))
        lum = r.render(small, OVER_FLOOR, [moved], MATTE_WHITE, shadows=True, pcf_radius=0)[..., 0]
        assert r.last_plan["shadow_layers"] == [(0, 0, True)]
        assert lum[between].min() > 0.9, k


def test_occluder_casts_a_shadow_that_touches_it():
    """A sphere above a floor: the floor under it is dark, right up to the
    contact region (no peter-panning), and lit elsewhere."""
    mesh, floor_first = _ball_over_floor()
    cam = OVER_FLOOR
    light = [fr.Light(position=(0.0, 1000.0, 0.0))]
    mat = MATTE_WHITE
    r = fr.Renderer(size=cam.size, target="rgba16f")
    img = r.render(mesh, cam, light, mat, shadows=True, pcf_radius=1)
    g = r.gbuffer(mesh, cam)
    on_floor = g.coverage & (g.triangle >= floor_first)
    xz = np.linalg.norm(g.position[..., [0, 2]], axis=-1)
    lum = img[..., 0]
    under = on_floor & (xz < 12.0)
    ring = on_floor & (xz > 16.0) & (xz < 19.0)  # inside the shadow, near its edge
    outside = on_floor & (xz > 30.0)
    assert under.sum() > 20 and outside.sum() > 100
    assert lum[under].max() < 0.05
    assert lum[ring].mean() < 0.2
    assert lum[outside].min() > 0.9


def test_eye_highlights_add_light_at_the_eyes(face, photo_camera, eyes_renderer):
    r, centres, eyes = eyes_renderer
    lights = [fr.Light(position=SIDE)]
    without = r.render(face, photo_camera, lights, SKIN, shadows=False)
    with_eyes = r.render(face, photo_camera, lights, SKIN, eyes=eyes, shadows=False)
    assert r.last_plan["eyes"]
    diff = (with_eyes - without)[..., :3].max(axis=-1)
    assert diff.min() >= -1e-3  # purely additive
    uv = photo_camera.project(centres)
    ys, xs = np.nonzero(diff > 0.05)
    assert len(ys) > 0
    # Every brightened pixel lies within a cornea's reach of an eye.
    near = np.min(np.hypot(xs[:, None] - uv[:, 0], ys[:, None] - uv[:, 1]), axis=1)
    assert near.max() < 20.0


def test_per_vertex_lighting_approaches_per_pixel():
    sphere = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=96, segments=192)
    cam = fr.Camera.look_at(eye=(0, 0, 300), target=(0, 0, 0), fov_y_deg=25, size=(128, 128))
    mat = fr.Material(ambient=(0.1,) * 3, diffuse=(0.7,) * 3, specular=(0.0,) * 3)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    lights = [fr.Light(position=(200.0, 100.0, 300.0))]
    pixel = r.render(sphere, cam, lights, mat, lighting="pixel", shadows=False)
    vertex = r.render(sphere, cam, lights, mat, lighting="vertex", shadows=False)
    covered = pixel[..., 3] > 0.5
    err = np.abs(pixel - vertex)[..., :3][covered]
    assert np.median(err) < 2e-3
    with pytest.raises(ValueError, match="lighting"):
        r.render(sphere, cam, lights, mat, lighting="flat", shadows=False)


@pytest.mark.parametrize("target", ["rgba8", "rgba16f"])
def test_deferred_lighting_gives_the_forward_image(face, photo_camera, eyes_renderer, target):
    """Deferred lighting (surface pass, then each pixel lit once) draws the
    forward image: same coverage, and colours apart by rounding only (the
    point is rebuilt from the depth buffer, the uv kept to 1/65535)."""
    _, centres, _ = eyes_renderer
    r = fr.Renderer(size=(256, 256), target=target)
    cam = photo_camera.resized(256, 256)
    forward = cam.centre - centres.mean(axis=0)
    forward /= np.linalg.norm(forward)
    eyes = r.upload_eyes(centres - forward * 5.8, forward)
    rng = np.random.default_rng(3)
    detail = rng.uniform(0.6, 1.6, size=(64, 64, 3)).astype(np.float32)
    lights = [
        fr.Light(position=FLASH, power=1.5),
        fr.Light(position=SIDE, color=(0.9, 0.8, 0.7)),
        fr.Light(direction=(0.0, -1.0, 0.3), power=0.4, casts_shadow=False),
    ]
    images = {}
    for shading in ("forward", "deferred"):
        images[shading] = r.render(
            face,
            cam,
            lights,
            SKIN,
            ambient=(0.03, 0.03, 0.03),
            detail=detail,
            shadows=True,
            pcf_radius=1,
            eyes=eyes,
            shading=shading,
        )
        assert r.last_plan["deferred"] == (shading == "deferred")
    a, b = images["forward"], images["deferred"]
    np.testing.assert_array_equal(a[..., 3], b[..., 3])
    covered = a[..., 3] > 0.5
    assert covered.sum() > 0.2 * covered.size
    d = np.abs(a[..., :3] - b[..., :3])[covered]
    n = r.last_plan["doubling_passes"]
    # 8-bit: one level before the n doublings; float: half-float rounding.
    level = 2.0**n / 255.0 if target == "rgba8" else 2e-3
    assert float(np.median(d)) <= 1e-3
    assert float(np.percentile(d, 99.5)) <= level + 1e-6
    # Shadow-map edges may flip a tap where the rebuilt point moves by a
    # rounding error: a handful of pixels at most.
    assert float(np.mean(d > level + 1e-6)) < 2e-3


def test_planner_defers_dense_meshes_and_many_lights(face, photo_camera, renderer):
    simple = face.simplified(1150)
    cam = photo_camera.resized(512, 512)
    one = [fr.Light(position=FLASH)]
    two = one + [fr.Light(position=SIDE)]
    r = renderer

    def deferred(mesh, lights, **kw):
        r.render(mesh, cam, lights, SKIN, readback="none", **{"shadows": False, **kw})
        why = dict((name, w) for name, _, w in r.last_plan["passes"])["surface"]
        return r.last_plan["deferred"], why

    # One unshadowed light: forward on any mesh.
    single, why = deferred(face, one)
    assert not single and "forward lighting is cheaper" in why
    # Two on the dense face defer; the coarse one waits for five.
    dense, why = deferred(face, two)
    assert dense and "pixels a triangle" in why
    assert not deferred(simple, two)[0]
    assert deferred(simple, [fr.Light(position=(x, 0.0, 2400.0)) for x in range(5)])[0]
    # Seen from far away, the dense face is a few pixels a triangle: one
    # light defers too.
    f = cam.K[0, 0] / 4
    far = dataclasses.replace(cam, K=np.array([[f, 0, 255.5], [0, f, 255.5], [0, 0, 1]]))
    r.render(face, far, one, SKIN, readback="none", shadows=False)
    assert r.last_plan["deferred"]
    shadowed, why = deferred(simple, one, shadows=True)
    assert shadowed and "shadow maps" in why
    assert not deferred(face, two, shading="forward")[0]
    assert deferred(simple, one, shading="deferred")[0]
    vertex, why = deferred(face, two, lighting="vertex")
    assert not vertex and "per-vertex" in why
    # Without a camera the mesh is taken to fill the image.
    assert r.plan(face, two, SKIN, shadows=False)["deferred"]
    assert not r.plan(simple, two, SKIN, shadows=False)["deferred"]


def test_shading_must_be_known(face, photo_camera, renderer):
    with pytest.raises(fr.InputError, match="shading"):
        renderer.render(
            face, photo_camera, [fr.Light(position=FLASH)], shading="fast", shadows=False
        )


@pytest.mark.parametrize("target", ["rgba8", "rgba16f"])
def test_native_readback_is_the_float_image_unconverted(face, photo_camera, target):
    r = fr.Renderer(size=(128, 128), target=target)
    cam = photo_camera.resized(128, 128)
    lights = [fr.Light(position=FLASH, power=1.2), fr.Light(position=SIDE, power=0.6)]
    floats = r.render(face, cam, lights, SKIN, shadows=True, pcf_radius=0)
    native = r.render(face, cam, lights, SKIN, shadows=True, readback="native", pcf_radius=0)
    assert native.shape == floats.shape == (128, 128, 4)
    if target == "rgba8":
        assert native.dtype == np.uint8
        np.testing.assert_array_equal(native.astype(np.float32) / 255.0, floats)
    else:
        assert native.dtype == np.float16
        np.testing.assert_array_equal(native.astype(np.float32), floats)
    assert floats[..., :3].max() > 0.2
    with pytest.raises(fr.InputError, match="readback"):
        r.render(face, cam, lights, SKIN, readback="uint8", shadows=False)


@pytest.mark.parametrize("readback", ["float32", "native"])
def test_stream_yields_every_frame_in_order(face, photo_camera, readback):
    r = fr.Renderer(size=(96, 96), target="rgba8")
    cam = photo_camera.resized(96, 96)
    # Lights moving and shadowed: each frame differs and redraws its maps.
    frames = [
        {"lights": [fr.Light(position=(x, 49.3, 2478.4), power=0.5 + 0.1 * k)]}
        for k, x in enumerate(np.linspace(-900.0, 900.0, 7))
    ]
    common = {"mesh": face, "camera": cam, "material": SKIN, "shadows": True, "pcf_radius": 0}
    images = list(r.stream(frames, readback=readback, **common))
    assert len(images) == len(frames)
    for frame, image in zip(frames, images, strict=True):
        want = r.render(lights=frame["lights"], readback=readback, **common)
        np.testing.assert_array_equal(image, want)
    assert np.abs(images[0].astype(np.float32) - images[-1].astype(np.float32)).max() > 0.1 * (
        255 if readback == "native" else 1
    )
    # A frame drawn with render() while a stream waits returns itself, and
    # the stream goes on with its own frames.
    it = r.stream(frames, readback=readback, **common)
    np.testing.assert_array_equal(next(it), images[0])
    between = r.render(lights=frames[-1]["lights"], readback=readback, **common)
    np.testing.assert_array_equal(between, images[-1])
    np.testing.assert_array_equal(next(it), images[1])
    # Stopped early: the rest of the queue is dropped, not read next.
    it.close()
    assert r._inner.queued_readbacks == 0
    with pytest.raises(fr.InputError, match="readback"):
        list(r.stream([{"readback": "none"}], **common, lights=[]))
    with pytest.raises(fr.InputError, match="camera"):
        list(r.stream([{"lights": []}], mesh=face, shadows=False))


def test_bench_prints_rates_adapter_triangles_and_plan(capsys):
    import json

    from facerelight.cli import main

    args = ["bench", "--lights", "3", "--shadows", "--frames", "3", "--size", "96x96"]
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "hz",
        "hz_readback",
        "hz_readback_native",
        "hz_stream_readback",
        "hz_stream_readback_native",
    ):
        assert out[key] > 0, key
    assert out["adapter"] and out["triangles"] == 12228
    assert 0 < out["caster_triangles"] < out["triangles"]
    ran = {name for name, runs, _ in out["plan"] if runs}
    assert "lighting" in ran
    assert out["detail_format"] == "rgba16f"
    assert main([*args, "--caster-error", "0", "--detail-format", "rgba8"]) == 0
    text = capsys.readouterr().out
    assert "shadow caster: 12228 triangles" in text and "Hz" in text
    # --moving-lights N moves the first N lights: only their shadow maps are
    # redrawn; with no N every light moves.
    for flag, moving in ((["--moving-lights", "1"], 1), (["--moving-lights"], 3), ([], 0)):
        assert main([*args, *flag, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["moving_lights"] == moving
        drawn = [name for name, runs, _ in out["plan"] if name.startswith("shadow") and runs]
        assert len(drawn) == moving, out["plan"]


def test_bench_orbit_keeps_shadow_maps_and_a_turning_environment_redraws_all(capsys, tmp_path):
    """--orbit DEG moves only the camera: every shadow map is kept; an
    environment turning by --env-rotate-per-frame moves every light, so
    every shadow map is redrawn every frame; a still environment keeps
    them. The JSON says what moved."""
    import json

    from facerelight.cli import main
    from test_env_lights import _write_hdr

    base = ["bench", "--shadows", "--frames", "3", "--size", "64x64", "--json"]

    def run(*flags: str) -> dict:
        assert main([*base, *flags]) == 0
        return json.loads(capsys.readouterr().out)

    def shadows_drawn(out: dict) -> int:
        return sum(1 for name, runs, _ in out["plan"] if name.startswith("shadow") and runs)

    orbit = run("--lights", "3", "--orbit", "5")
    assert orbit["motion"]["kind"] == "camera orbit"
    assert orbit["motion"]["orbit_deg_per_frame"] == 5.0
    assert shadows_drawn(orbit) == 0 and orbit["shadow_maps_redrawn_per_frame"] == 0
    assert "lighting" in {name for name, runs, _ in orbit["plan"] if runs}
    assert run("--lights", "3")["motion"]["kind"] == "static"
    both = run("--lights", "3", "--orbit", "5", "--moving-lights", "1")
    assert both["motion"]["kind"] == "moving lights + camera orbit"
    assert both["shadow_maps_redrawn_per_frame"] == 1

    # A sky with a sun: the map's eight clustered lights, shadowed.
    sky = np.full((32, 64, 3), 0.3, np.float32)
    sky[16:] = 0.05
    sky[6:9, 20:24] = 400.0
    sky[10:12, 50:53] = 80.0
    _write_hdr(tmp_path / "sky.hdr", sky)
    env = ["--env", str(tmp_path / "sky.hdr")]
    turning = run(*env, "--env-rotate-per-frame", "3")
    assert turning["motion"]["kind"] == "environment rotation"
    assert turning["motion"]["env_rotate_deg_per_frame"] == 3.0
    n = turning["lights"]
    assert n >= 2
    assert shadows_drawn(turning) == n and turning["shadow_maps_redrawn_per_frame"] == n
    still = run(*env, "--env-lights", "2")
    assert still["lights"] == 2 and still["motion"]["kind"] == "static"
    assert shadows_drawn(still) == 0

    # Bad values and flags that do not go together are refused, named.
    for flags, named in (
        (["--orbit", "nan"], "--orbit"),
        (["--orbit", "400"], "--orbit"),
        (["--env-rotate-per-frame", "inf", *env], "--env-rotate-per-frame"),
    ):
        assert main([*base, *flags]) == 2
        assert f"argument {named}: expected" in capsys.readouterr().err
    for flags, named in (
        (["--env-rotate-per-frame", "3"], "--env-rotate-per-frame: only with --env"),
        (["--env-lights", "2"], "--env-lights: only with --env"),
        ([*env, "--lights", "2"], "--lights: not with --env"),
        ([*env, "--moving-lights"], "--moving-lights: not with --env"),
    ):
        assert main([*base, *flags]) != 0
        assert named in capsys.readouterr().err
    assert main([*base, "--env", str(tmp_path / "missing.hdr")]) != 0
    assert "missing.hdr" in capsys.readouterr().err


def test_bench_refuses_bad_motion_arguments_by_name(face, photo_camera):
    from facerelight.environment_lights import extract_env
    from facerelight.rendering.bench import bench

    lights = [fr.Light(position=FLASH)]
    common = dict(frames=1, warmup=0, size=(32, 32))
    for kw, named in (
        ({"orbit_deg": float("nan")}, "orbit_deg"),
        ({"orbit_deg": 361.0}, "orbit_deg"),
        ({"env_rotate_per_frame_deg": 2.0}, "env_rotate_per_frame_deg: only with"),
        ({"moving_lights": -1}, "moving_lights"),
        ({"env": "sky.hdr"}, "env"),
    ):
        with pytest.raises(fr.InputError, match=named):
            bench(face, photo_camera, lights, SKIN, **common, **kw)
    env = extract_env(np.full((8, 16, 3), 0.5, np.float32), 1)
    with pytest.raises(fr.InputError, match="lights: an environment"):
        bench(face, photo_camera, lights, SKIN, env=env, **common)
    with pytest.raises(fr.InputError, match="moving_lights: an environment"):
        bench(face, photo_camera, [], SKIN, env=env, moving_lights=True, **common)
    with pytest.raises(fr.InputError, match="env_rotate_per_frame_deg"):
        bench(face, photo_camera, [], SKIN, env=env, env_rotate_per_frame_deg=1e9, **common)


def test_orbited_camera_turns_about_the_centre_and_keeps_it_in_view(photo_camera):
    from facerelight.rendering.bench import orbited

    centre = np.array([10.0, 20.0, 30.0])
    turned = orbited(photo_camera, centre, 90.0)
    # The centre is seen where it was; the camera's distance to it is kept,
    # its height too (a turn about +y), and its offset turned by 90 degrees.
    np.testing.assert_allclose(
        turned.project(centre[None]), photo_camera.project(centre[None]), atol=1e-6
    )
    before, after = photo_camera.centre - centre, turned.centre - centre
    np.testing.assert_allclose(np.linalg.norm(after), np.linalg.norm(before), rtol=1e-9)
    assert after[1] == pytest.approx(before[1])
    assert np.dot(after[[0, 2]], before[[0, 2]]) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(orbited(turned, centre, -90.0).R, photo_camera.R, atol=1e-12)


def test_plan_with_the_frame_camera_is_the_plan_render_runs(face, photo_camera, renderer):
    """plan(camera=...) is the plan render() runs: seen from far away the
    dense face is a few pixels a triangle and defers its one light, which a
    plan without the camera (the mesh taken to fill the image) does not."""
    cam = photo_camera.resized(*renderer.size)
    f = cam.K[0, 0] / 4
    far = dataclasses.replace(cam, K=np.array([[f, 0, 255.5], [0, f, 255.5], [0, 0, 1]]))
    one = [fr.Light(position=FLASH)]
    options = fr.FrameOptions(shadows=False, readback="none")
    for camera in (cam, far):
        # Planned before: the plan also says what the frame takes from the
        # frames before it (see test_frame_coherence.py).
        planned = renderer.plan(face, one, SKIN, options, camera=camera)
        renderer.render(face, camera, one, SKIN, options)
        assert planned == renderer.last_plan
    assert renderer.last_plan["deferred"]
    assert not renderer.plan(face, one, SKIN, options)["deferred"]


def test_a_frame_without_eyes_draws_none_after_one_with_eyes(face, photo_camera, eyes_renderer):
    """Eyes belong to the frame they are given to: the next frame without
    them draws no highlights, though the renderer drew some just before."""
    r, _, eyes = eyes_renderer
    lights = [fr.Light(position=SIDE)]
    bare = r.render(face, photo_camera, lights, SKIN, shadows=False)
    lit = r.render(face, photo_camera, lights, SKIN, eyes=eyes, shadows=False)
    assert r.last_plan["eyes"] and not np.array_equal(bare, lit)
    again = r.render(face, photo_camera, lights, SKIN, shadows=False)
    assert not r.last_plan["eyes"]
    np.testing.assert_array_equal(bare, again)
