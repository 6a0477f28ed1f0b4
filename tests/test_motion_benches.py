"""The parts of benches/coherence.py and benches/per_vertex.py that decide
what is measured: the analytic sky's lights, the frame-option flags, the
rows' motions, the planner's pixels a triangle recomputed, the reference's
averaging and the light sets."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

import facerelight as fr
from facerelight.environment_lights import extract_env

BENCHES = Path(__file__).resolve().parents[1] / "benches"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, BENCHES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


coherence = _load("coherence")
per_vertex = _load("per_vertex")


def test_the_analytic_sky_is_a_sun_over_a_sky_and_gives_eight_lights():
    sky = coherence.sky_map()
    h, w, _ = sky.shape
    assert (w, h) == coherence.SKY_SIZE and sky.dtype == np.float32
    assert sky[: h // 2].mean() > sky[h // 2 :].mean()  # sky above, ground below
    sun = np.unravel_index(np.argmax(sky[..., 0]), sky.shape[:2])
    assert sun[0] < h // 2  # the sun above the horizon
    assert sky.max() == pytest.approx(coherence.SUN_RADIANCE)
    lighting = extract_env(sky, 8)
    assert len(lighting.lights) == 8
    assert all(light.casts_shadow for light in lighting.lights)
    brightest = max(lighting.lights, key=lambda light: light.power)
    assert brightest.direction[1] > 0  # the sun's light comes from above


def test_frame_option_flags_are_checked_by_frame_options():
    assert coherence.parse_options(["pcf_radius=2", "cull_back_faces=true"], "--option") == {
        "pcf_radius": 2,
        "cull_back_faces": True,
    }
    with pytest.raises(fr.InputError, match="coherence: not an option of a frame"):
        coherence.parse_options(["coherence=true"], "--option")
    with pytest.raises(fr.InputError, match="--option: expected FIELD=VALUE"):
        coherence.parse_options(["shadows"], "--option")
    with pytest.raises(fr.InputError, match="pcf_radius"):
        coherence.parse_options(["pcf_radius=99"], "--option")
    assert coherence.parse_compare("shadows=false,true") == ("shadows", [False, True])
    with pytest.raises(fr.InputError, match="--compare: expected FIELD=A,B"):
        coherence.parse_compare("shadows=true")
    with pytest.raises(fr.InputError, match="reuse: not an option"):
        coherence.parse_compare("reuse=false,true")


def test_the_rows_move_what_they_say(face, photo_camera):
    class Sample:
        mesh, centre, distance = face, np.zeros(3), 2500.0

        def ring(self, n: int, overexposure: int, shadows: bool) -> list[fr.Light]:
            return coherence.Face.ring(self, n, overexposure, shadows)  # type: ignore[arg-type]

    env = extract_env(coherence.sky_map(), 8)
    rows = coherence.rows_for(Sample(), env, coherence.BENCH_OPTIONS)
    assert len(rows) == 7
    assert [r.motion for r in rows[:3]] == ["none", "1 moving", "all lights moving"]
    assert rows[3].orbit_deg and rows[4].env_turn_deg and rows[4].env is env
    assert all(r.options.shadows for r in rows[:5])
    assert not any(r.options.shadows for r in rows[5:])
    assert [r.options.lighting for r in rows[5:]] == ["pixel", "vertex"]
    assert not any(r.options.reuse_lights for r in rows[5:])
    assert all(r.options.reuse_lights for r in rows[:5])
    assert all(r.options.doubling_passes is None for r in rows)
    assert sum(light.power for light in rows[5].lights) == pytest.approx(4.0)


def test_pixels_a_triangle_is_the_planners_figure(face, photo_camera):
    for side in (64, 128, 512):
        r = fr.Renderer(size=(side, side))  # the planner takes the renderer's image size
        camera = photo_camera.resized(side, side)
        exact = per_vertex.planner_pixels_per_triangle(face, camera)
        assert per_vertex.planner_figure(r, face, camera) == round(exact)
    # The whole 512x512 image over half of the 12,228 triangles, or less.
    assert per_vertex.planner_pixels_per_triangle(face, photo_camera) <= 512 * 512 / 6114


def test_the_reference_is_averaged_over_its_samples_and_the_mask_scaled():
    image = np.arange(4 * 4 * 4, dtype=np.float32).reshape(4, 4, 4)
    small = per_vertex._downsampled(image, 2)
    assert small.shape == (2, 2, 4)
    np.testing.assert_allclose(small[0, 0], image[:2, :2].mean(axis=(0, 1)))
    mask = np.zeros((4, 4), bool)
    mask[:2, 2:] = True
    np.testing.assert_array_equal(
        per_vertex.resized_mask(mask, (2, 2)), [[False, True], [False, False]]
    )
    assert per_vertex.resized_mask(mask, (8, 8)).sum() == 16


def test_light_sets_sum_to_the_flash_and_turn_as_named(sample_face):
    lo, hi = sample_face.mesh.bounds
    centre = (lo + hi) / 2
    to_camera = sample_face.camera.centre - centre
    for name, deg in per_vertex.DIRECTIONS.items():
        for count in per_vertex.LIGHT_COUNTS:
            lights = per_vertex.light_set(sample_face, name, count)
            assert len(lights) == count
            assert sum(light.power for light in lights) == pytest.approx(1.0)
            mean = np.mean([np.asarray(light.position) - centre for light in lights], axis=0)
            cos = mean @ to_camera / (np.linalg.norm(mean) * np.linalg.norm(to_camera))
            assert math.degrees(math.acos(min(1.0, cos))) == pytest.approx(deg, abs=0.5)
    materials = per_vertex.materials_of(sample_face.material)
    assert materials["matte"].specular == (0.0, 0.0, 0.0)
    assert materials["sharp"].specular_model == sample_face.material.specular_model
    if sample_face.material.specular_model == "ggx":
        assert materials["sharp"].roughness < sample_face.material.roughness
