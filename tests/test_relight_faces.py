"""Faces relit through one renderer each keep their own eyes: nothing of one
face's frame is left in the renderer for the next."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import facerelight as fr
from facerelight.acquisition.pipeline import acquire_sample
from facerelight.rendering.relight import flash_light, relight


def test_faces_a_b_a_through_one_renderer_draw_a_twice_bit_for_bit() -> None:
    a = acquire_sample().face
    assert a.eyes, "the sample face has eyes"
    # B is A with its eyes 12 mm to the side: only the eye highlights differ
    # (a few pixels at this size: the cornea is small and very shiny).
    b = replace(a, eyes=[[x + 12.0, y, z] for x, y, z in a.eyes])
    camera = a.camera.resized(1024, 1024)
    r = fr.Renderer(size=(1024, 1024), target="rgba16f")
    lights = [flash_light(a)]
    first_a = relight(a, lights, camera=camera, renderer=r, shadows=False)
    only_b = relight(b, lights, camera=camera, renderer=r, shadows=False)
    again_a = relight(a, lights, camera=camera, renderer=r, shadows=False)
    assert not np.array_equal(first_a, only_b), "B's eyes must show in B's frame"
    assert np.array_equal(first_a, again_a), "A's second frame drew another face's eyes"
