"""Relighting a :class:`~facerelight.io.asset.RelightableFace` under new lights."""

from __future__ import annotations

import math
import weakref
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._checks import check_flag, check_instance, check_lights, check_optional, check_size
from ..camera import Camera
from ..environment_lights import SHAmbient
from ..errors import InputError
from ..io.asset import RelightableFace
from ..lights import MAX_LIGHTS, Light
from .options import FrameOptions, with_overrides
from .renderer import CORNEA_RADIUS_MM, DEFAULT_TARGET, Eyes, Renderer

__all__ = ["relight", "flash_light"]


def flash_light(face: RelightableFace) -> Light:
    """The acquisition flash as a light (intensity 1 by definition)."""
    return Light(
        position=tuple(face.flash_position),
        direction=tuple(face.flash_direction),
        color=tuple(face.flash_rgb),
        power=1.0,
        attenuation_distance=face.attenuation_distance,
    )


# A light given both a position and a direction is a point light at the
# position; its direction, towards the light, must then say the same, seen
# from the face, to within this angle (the face's bounding-box centre stands
# for the point the direction was measured from: a few centimetres off on a
# head, a few degrees for a light half a metre away).
DIRECTION_AGREEMENT_DEG = 10.0


def check_directions(face: RelightableFace, lights: list[Light]) -> None:
    """Refuses a light whose ``direction`` disagrees with its ``position``
    as seen from `face` (by more than :data:`DIRECTION_AGREEMENT_DEG`)."""
    both = [
        (i, x) for i, x in enumerate(lights) if x.position is not None and x.direction is not None
    ]
    if not both:  # directional or position-only lights: no pass over the mesh
        return
    lo, hi = face.mesh.bounds
    centre = (np.asarray(lo, np.float64) + np.asarray(hi, np.float64)) / 2.0
    for i, light in both:
        towards = np.asarray(light.position, np.float64) - centre
        length = float(np.linalg.norm(towards))
        if length == 0.0:
            continue
        d = np.asarray(light.direction, np.float64)
        cos = float(towards @ d) / (length * float(np.linalg.norm(d)))
        angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
        if angle > DIRECTION_AGREEMENT_DEG:
            raise InputError(
                f"lights[{i}]: its direction is {angle:.0f} degrees from the way to its "
                f"position seen from the face (at most {DIRECTION_AGREEMENT_DEG:.0f}): a light "
                "with a position is a point light there; drop the direction, or make it "
                "point from the face towards the position"
            )


def in_face_units(face: RelightableFace, lights: list[Light]) -> list[Light]:
    """Point lights without a fall-off distance of their own get the face's:
    their power is then the intensity at the flash's distance. A light's
    direction must agree with its position (:func:`check_directions`)."""
    check_directions(face, lights)
    return [
        replace(light, attenuation_distance=face.attenuation_distance)
        if light.is_point and light.attenuation_distance == 0.0
        else light
        for light in lights
    ]


# The cornea's apex is put this far in front of the eye landmarks' centre.
EYE_APEX_OFFSET_MM = 2.0


def eye_centres(face: RelightableFace, radius: float = CORNEA_RADIUS_MM) -> tuple[NDArray, NDArray]:
    """Hemisphere centres behind the eye landmarks, and the face's forward
    direction (towards the photo's camera)."""
    eyes = np.asarray(face.eyes, dtype=np.float64).reshape(-1, 3)
    mid = eyes.mean(axis=0) if len(eyes) else face.mesh.positions.mean(axis=0)
    forward = face.camera.centre - mid
    forward /= np.linalg.norm(forward)
    return eyes - forward * (radius - EYE_APEX_OFFSET_MM), forward


def _coarse(face: RelightableFace, triangles: int) -> RelightableFace:
    """The face on a simplified mesh, made once per face and size."""
    cache: dict[int, RelightableFace] = face.__dict__.setdefault("_coarse", {})
    if triangles not in cache:
        cache[triangles] = replace(face, mesh=face.mesh.simplified(triangles))
    return cache[triangles]


def _eyes(face: RelightableFace, r: Renderer) -> Eyes | None:
    """The face's eyes on renderer `r`, uploaded once per (renderer, face)."""
    if not face.eyes:
        return None
    cache: weakref.WeakKeyDictionary[Renderer, Eyes] = face.__dict__.setdefault(
        "_eyes_on", weakref.WeakKeyDictionary()
    )
    if r not in cache:
        cache[r] = r.upload_eyes(*eye_centres(face))
    return cache[r]


def face_detail(face: RelightableFace, r: Renderer, occluded: bool) -> Any:
    """The face's detail texture on renderer `r` (with its occlusion texture
    when `occluded`), uploaded once per (renderer, face, occluded)."""
    cache: weakref.WeakKeyDictionary[Renderer, dict[bool, Any]] = face.__dict__.setdefault(
        "_detail_on", weakref.WeakKeyDictionary()
    )
    handles = cache.setdefault(r, {})
    if occluded not in handles:
        occlusion = face.occlusion() if occluded else None
        handles[occluded] = r.upload_detail(face.detail, occlusion=occlusion)
    return handles[occluded]


def relight(
    face: RelightableFace,
    lights: list[Light] | None = None,
    ambient: Any = ...,
    camera: Camera | None = None,
    size: tuple[int, int] | None = None,
    renderer: Renderer | None = None,
    options: FrameOptions | None = None,
    preset: str | None = None,
    target: str = DEFAULT_TARGET,
    *,
    env: Any = None,
    env_lights: int | str = 8,
    env_rotate_deg: float = 0.0,
    exposure_ev: float = 0.0,
    ambient_occlusion: bool = True,
    **overrides: Any,
) -> NDArray[np.float32]:
    """Renders `face` under `lights` (flash units). `ambient` defaults to the
    room's ambient light measured at acquisition; ``None`` removes it.

    The frame is drawn with `options` (:class:`FrameOptions`, the defaults
    when None: cast shadows, eye highlights when the face has eyes, the
    fewest doubling passes), any of its fields given as keywords over it
    (``shadows=False``). A `preset` (``fast``, ``balanced``, ``accurate``)
    gives the options and the renderer's settings instead (target, shadow-map
    size and caster, mesh resolution); keywords still apply over it. Without
    a `renderer`, one of `target` is made for the frame.

    `ambient` may also be a :class:`~facerelight.SHAmbient`. With `env` (an
    environment map's path or (H, W, 3) array, see
    :mod:`facerelight.environment_lights`) the face is lit by it instead of
    the room: `env_lights` directional lights (at most, and after any
    `lights` given; ``"auto"``: the fewest the frame needs, see
    :func:`facerelight.rendering.env_choice.choose_env_lights`) and its
    spherical-harmonic ambient, the map turned by `env_rotate_deg` about +y
    and scaled by 2^`exposure_ev`. Beyond 8 (up to 64, the map alone) the
    whole map is cut into that many shadowed lights
    (``extract_env(dense=True)``), drawn in passes of 8 and summed: an
    offline frame, more accurate and much slower (every pass draws its
    lights' shadow maps anew).

    A spherical-harmonic ambient is weighted by the face's ambient occlusion
    along its bent normals (:meth:`RelightableFace.occlusion`, baked on
    first use) unless `ambient_occlusion` is False."""
    check_instance(face, "face", RelightableFace)
    check_optional(camera, "camera", Camera, "a facerelight.Camera or None")
    size = None if size is None else check_size(size, "size")
    if env is not None:
        if ambient is not ...:
            raise InputError("ambient: an environment gives the ambient; pass env or ambient")
        from .env_choice import env_lighting

        given = [] if lights is None else check_lights(lights)
        env_cam = camera or face.camera
        lit, _ = env_lighting(
            face,
            env,
            env_lights,
            env_rotate_deg,
            exposure_ev,
            given=len(given),
            options=with_overrides(options, overrides),
            camera=env_cam if size is None else env_cam.resized(*size),
        )
        lights, ambient = given + lit.lights, lit.ambient
    lights = check_lights(lights)
    check_optional(renderer, "renderer", Renderer, "a facerelight.Renderer or None")
    check_optional(preset, "preset", str, '"fast", "balanced", "accurate" or None')
    cam = camera or face.camera
    if size is not None:
        cam = cam.resized(*size)
    settings: dict[str, Any] = {"target": target}
    if preset is not None:
        from .presets import preset as get_preset

        p = get_preset(preset)
        options = p.options if options is None else options
        settings = p.renderer_settings()
        if p.mesh_triangles is not None and face.mesh.triangle_count > p.mesh_triangles:
            face = _coarse(face, p.mesh_triangles)
    opts = with_overrides(options, overrides)
    amb = (
        face.ambient_rgb
        if ambient is ...
        else (
            np.zeros(3)
            if ambient is None
            else ambient
            if isinstance(ambient, SHAmbient)
            else np.asarray(ambient)
        )
    )
    r = renderer or Renderer(size=cam.size, **settings)
    lights = in_face_units(face, lights)
    occluded = isinstance(amb, SHAmbient) and check_flag(ambient_occlusion, "ambient_occlusion")
    # More lights than a frame draws (a dense environment): passes of
    # MAX_LIGHTS summed, which only a float target keeps linear.
    passes = [lights[i : i + MAX_LIGHTS] for i in range(0, len(lights), MAX_LIGHTS)] or [[]]
    if len(passes) > 1 and (r.target == "rgba8" or opts.readback != "float32"):
        raise InputError(
            f"lights: {len(lights)} lights take {len(passes)} passes, summed in linear light: "
            'that needs a float target (rgba16f) and readback="float32"'
        )
    with r._lock:
        detail = face_detail(face, r, occluded)
        eyes = _eyes(face, r)
        out = None
        for i, pass_lights in enumerate(passes):
            image = r.render(
                face.mesh,
                cam,
                pass_lights,
                face.material,
                opts,
                ambient=amb if i == 0 else np.zeros(3),
                detail=detail,
                eyes=eyes,
            )
            assert image is not None
            if out is None:
                out = image
            else:
                out[..., :3] += image[..., :3]
    assert out is not None
    return out
