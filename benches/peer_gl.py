"""The peer renderer of the frame-rate table: the same scenes drawn the plain OpenGL way.

What a competent engineer without facerelight would write with moderngl: a
headless context on EGL (Mesa llvmpipe where there is no GPU) and

- one GLSL 330 program per (lights, shadows) variant, the light count and
  each light's kind compile-time constants and the light loop written out in
  the source, that evaluates the Phong equation of section 4 per pixel for
  point lights (with the engine's fall-off, ``(d0 / d)^2`` for an
  attenuation distance d0, where a light has one) and directional lights,
  and multiplies by the detail texture (GL_MODULATE of section 5) stored in
  8 bits (RGBA8);
- uniform arrays (six floats a light) written only when their values
  change, packed by numpy, the exposure folded into the lights' intensities
  on the CPU;
- the doubling passes of section 5 as one full-screen triangle each, blended
  with ``glBlendFunc(GL_DST_COLOR, GL_ONE)`` into the same framebuffer;
- optionally one 1024² depth-only shadow map per light, read through
  ``sampler2DShadow`` (hardware 2x2 PCF) and kept while its light and the
  mesh stay put (only the maps whose light moved are redrawn), and the
  additive eye highlights of section 5.

Each row of the frame-rate table divides facerelight's frame rate by this
renderer's on the same machine, a ratio that holds when the machine is
noisy. The scene of :func:`sample_scene` is the one of
``benches/frame_rate.rs``.

    python benches/peer_gl.py --lights 8 --overexposure 2 --shadows --eyes --json

Cameras follow the project's OpenCV convention: x right, y down, z
forward, ``x_img ~ K (R X + t)`` with pixel (0, 0)'s centre at image
coordinates (0, 0). Images come back top row first.

Only the engine's limits and the eye highlights' constants come from
facerelight (the light count, the doubling passes, the cornea's radius and
shininess), so that both renderers draw the same scene.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import moderngl
import numpy as np
from numpy.typing import ArrayLike, NDArray

from facerelight import _core
from facerelight.rendering.renderer import CORNEA_RADIUS_MM, EYE_SHININESS

__all__ = [
    "PeerRenderer",
    "bench",
    "sample_scene",
    "load_mesh",
    "area_weighted_normals",
    "load_camera",
    "load_eye_centres",
    "detail_scale",
    "main",
    "MAX_LIGHTS",
    "MAX_DOUBLING_PASSES",
]

DEFAULT_SIZE = (512, 512)
MAX_LIGHTS = int(_core.MAX_LIGHTS)
MAX_DOUBLING_PASSES = int(_core.MAX_DOUBLING_PASSES)
SHADOW_MAP_SIZE = 1024
# glPolygonOffset(factor, units) of the shadow pass: enough slope-scaled
# bias to keep lit skin off its own shadow-map texels (no acne).
SHADOW_POLYGON_OFFSET = (2.0, 4.0)
# Section 5: the eye hemispheres (the engine's corneal radius and shininess)
# and their tessellation.
EYE_RINGS = 15
EYE_SEGMENTS = 17
EYE_VERTICES = 1 + EYE_RINGS * EYE_SEGMENTS  # 256, as in the paper
EYE_SPECULAR = (1.0, 1.0, 1.0)
# Depth range margins around the bounding sphere of what is drawn.
DEPTH_MARGIN = 1.01
MIN_NEAR_FRACTION = 1e-4
# A directional light's shadow map looks at the mesh from this many
# bounding radii away (an orthographic view: the distance only has to clear it).
DIRECTIONAL_EYE_RADII = 2.0
GLSL_VERSION = 330

_REPO = Path(__file__).resolve().parents[1]
SAMPLE_MESH = _REPO / "python" / "facerelight" / "data" / "james" / "james.obj"
SAMPLE_CAMERA = _REPO / "python" / "facerelight" / "data" / "james_flash" / "camera.json"

_VERTEX_SHADER = """
#version 330
#define LIGHT_COUNT {light_count}
#define SHADOWS {shadows}
uniform mat4 clip_from_world;
#if SHADOWS
// Each light's clip space with the [-1, 1] -> [0, 1] bias folded in.
uniform mat4 shadow_from_world[LIGHT_COUNT];
out vec4 shadow_coord[LIGHT_COUNT];
#endif
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
out vec3 position_in_world;
out vec3 normal_in_world;
out vec2 uv;
void main() {{
    vec4 p = vec4(in_position, 1.0);
    gl_Position = clip_from_world * p;
    position_in_world = in_position;
    normal_in_world = in_normal;
    uv = in_uv;
#if SHADOWS
{shadow_coords}
#endif
}}
"""

# The Phong equation of section 4 per pixel:
#   I = A_l A_m + sum_lights f(d) I_l [D_m max(n.l, 0) + S_m max(r.v, 0)^s],
# a light counting only where n.l > 0 (the engine's grazing cosine), times
# the detail texture. The exposure 2^-n that the n doubling passes undo and
# the detail texture's scale 2^k are folded into the lights' intensities
# and the ambient on the CPU. Each light's kind is compiled in (see
# _LIGHT_KINDS): six uniform floats a light, the fall-off only where the
# light has one. The eye variant is the specular term alone, undetailed.
_FRAGMENT_SHADER = """
#version 330
#define LIGHT_COUNT {light_count}
#define SHADOWS {shadows}
#define EYE {eye}
// Below this r.v counts as 0: pow(0, s) is undefined in GLSL.
const float MIN_COSINE = 1e-30;
const float GRAZING_COSINE = 1e-4;
uniform vec3 camera_centre;
uniform vec3 material_diffuse;
uniform vec3 material_specular;
uniform float shininess;
#if LIGHT_COUNT > 0
// xyz: the position, or the unit direction towards a directional light;
// w: d0^2 of a point light that falls off as (d0 / d)^2.
uniform vec4 light_position[LIGHT_COUNT];
uniform vec3 light_intensity[LIGHT_COUNT];
#endif
#if !EYE
uniform vec3 base;
// The square roots of the multipliers over their scale, in 8 bits.
uniform sampler2D detail;
in vec2 uv;
#endif
#if SHADOWS
uniform sampler2DShadow shadow_map[LIGHT_COUNT];
in vec4 shadow_coord[LIGHT_COUNT];
#endif
in vec3 position_in_world;
in vec3 normal_in_world;
out vec4 colour;
// One light from the unit direction l towards it.
vec3 lit(vec3 intensity, vec3 l, vec3 n, vec3 v, float n_dot_v) {{
    float n_dot_l = dot(n, l);
    if (n_dot_l <= GRAZING_COSINE) {{
        return vec3(0.0);
    }}
    float r_dot_v = 2.0 * n_dot_l * n_dot_v - dot(l, v);
    vec3 reflected = material_specular * pow(max(r_dot_v, MIN_COSINE), shininess);
#if !EYE
    reflected += material_diffuse * n_dot_l;
#endif
    return intensity * reflected;
}}
vec3 point(vec4 position, vec3 intensity, vec3 p, vec3 n, vec3 v, float n_dot_v) {{
    return lit(intensity, normalize(position.xyz - p), n, v, n_dot_v);
}}
vec3 faded(vec4 position, vec3 intensity, vec3 p, vec3 n, vec3 v, float n_dot_v) {{
    vec3 to_light = position.xyz - p;
    float d2 = max(dot(to_light, to_light), MIN_COSINE);
    return lit(intensity, to_light * inversesqrt(d2), n, v, n_dot_v) * (position.w / d2);
}}
vec3 directional(vec4 position, vec3 intensity, vec3 p, vec3 n, vec3 v, float n_dot_v) {{
    return lit(intensity, position.xyz, n, v, n_dot_v);
}}
void main() {{
    vec3 p = position_in_world;
    vec3 n = normalize(normal_in_world);
    vec3 v = normalize(camera_centre - p);
    float n_dot_v = dot(n, v);
#if EYE
    vec3 shade = vec3(0.0);
#else
    vec3 shade = base;
#endif
{light_terms}
#if EYE
    colour = vec4(shade, 1.0);
#else
    vec3 d = texture(detail, uv).rgb;
    colour = vec4(shade * (d * d), 1.0);
#endif
}}
"""

_SHADOW_VERTEX_SHADER = """
#version 330
uniform mat4 clip_from_world;
in vec3 in_position;
void main() {
    gl_Position = clip_from_world * vec4(in_position, 1.0);
}
"""

_SHADOW_FRAGMENT_SHADER = """
#version 330
void main() {}
"""

# One triangle over the whole target, drawn in (1, 1, 1): with the blend
# dst * src + dst * 1 it doubles every pixel (section 5).
_DOUBLING_VERTEX_SHADER = """
#version 330
void main() {
    vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}
"""

_DOUBLING_FRAGMENT_SHADER = """
#version 330
out vec4 colour;
void main() {
    colour = vec4(1.0);
}
"""

# [-1, 1] clip coordinates to [0, 1] texture coordinates and depths.
_BIAS = np.array(
    [[0.5, 0.0, 0.0, 0.5], [0.0, 0.5, 0.0, 0.5], [0.0, 0.0, 0.5, 0.5], [0.0, 0.0, 0.0, 1.0]]
)


# The kinds of light a program is compiled for, one letter a light: a point
# light without fall-off, one with the engine's (d0 / d)^2, a directional one.
_LIGHT_KINDS = {"p": "point", "f": "faded", "d": "directional"}


def _shaders(kinds: str, shadows: bool, eye: bool) -> tuple[str, str]:
    """The vertex and fragment shaders of one variant: one light of each kind
    in `kinds` (letters of _LIGHT_KINDS), the light loop written out."""
    light_count = len(kinds)
    shadowed = shadows and light_count > 0
    coords = "\n".join(
        f"    shadow_coord[{i}] = shadow_from_world[{i}] * p;" for i in range(light_count)
    )
    terms = []
    for i, kind in enumerate(kinds):
        term = f"{_LIGHT_KINDS[kind]}(light_position[{i}], light_intensity[{i}], p, n, v, n_dot_v)"
        if shadowed:
            term += f" * textureProj(shadow_map[{i}], shadow_coord[{i}])"
        terms.append(f"    shade += {term};")
    vertex = _VERTEX_SHADER.format(
        light_count=light_count, shadows=int(shadowed), shadow_coords=coords
    )
    fragment = _FRAGMENT_SHADER.format(
        light_count=light_count,
        shadows=int(shadowed),
        eye=int(eye),
        light_terms="\n".join(terms),
    )
    return vertex, fragment


def detail_scale(max_value: float) -> float:
    """The power of two the 8-bit detail texture's multipliers are divided by:
    the smallest at or above `max_value`, at least 1 (the engine's rgba8 rule)."""
    scale = 2.0 ** max(0, math.ceil(math.log2(max(max_value, 1e-30))))
    while scale < max_value:
        scale *= 2.0
    return scale


def _matrix(value: ArrayLike, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: expected numbers of shape {shape}, got {value!r}") from e
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: expected finite numbers, found NaN or infinity")
    return a


def _rgb(value: Any, what: str) -> NDArray[np.float64]:
    a = _matrix(value, (3,), what)
    if np.any(a < 0):
        raise ValueError(f"{what}: expected values >= 0, got {a.tolist()}")
    return a


def clip_from_camera(
    K: NDArray[np.float64], width: int, height: int, near: float, far: float
) -> NDArray[np.float64]:
    """OpenCV camera frame to GL clip space, pixel centres exact.

    Image coordinates (u, v) land on ``x_ndc = (2u + 1)/W - 1`` and
    ``y_ndc = 1 - (2v + 1)/H``: image row v is GL framebuffer row H - 1 - v,
    so the readback is flipped to come back top row first.
    """
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    w, h = float(width), float(height)
    return np.array(
        [
            [2.0 * fx / w, 2.0 * s / w, (2.0 * cx + 1.0) / w - 1.0, 0.0],
            [0.0, -2.0 * fy / h, 1.0 - (2.0 * cy + 1.0) / h, 0.0],
            [0.0, 0.0, (far + near) / (far - near), -2.0 * far * near / (far - near)],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def _camera_from_world(R: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    m = np.eye(4)
    m[:3, :3] = R
    m[:3, 3] = t
    return m


def _look(eye: NDArray[np.float64], forward: NDArray[np.float64]) -> NDArray[np.float64]:
    """GL eye space (looking down -z) at `eye` looking along unit `forward`."""
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    view = np.eye(4)
    view[:3, :3] = np.stack([right, up, -forward])
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def _light_clip_from_world(
    light: NDArray[np.float64], directional: bool, centre: NDArray[np.float64], radius: float
) -> NDArray[np.float64]:
    """The shadow map's clip space of a light at `light` (or, `directional`,
    towards it), framing the sphere of `radius` at `centre`: a perspective
    from a point light, an orthographic view along a direction."""
    r = radius * DEPTH_MARGIN
    if directional:
        towards = light[:3] / np.linalg.norm(light[:3])
        distance = DIRECTIONAL_EYE_RADII * r
        near, far = distance - r, distance + r
        proj = np.array(
            [
                [1.0 / r, 0.0, 0.0, 0.0],
                [0.0, 1.0 / r, 0.0, 0.0],
                [0.0, 0.0, -2.0 / (far - near), -(far + near) / (far - near)],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        return proj @ _look(centre + towards * distance, -towards)
    position = light[:3]
    forward = centre - position
    distance = float(np.linalg.norm(forward))
    if distance > r:
        tan_half = r / math.sqrt(distance * distance - r * r)
        near = distance - r
    else:  # the light sits inside the bounding sphere: frame a wide cone
        tan_half = 1.0
        near = radius * MIN_NEAR_FRACTION
    far = distance + r
    g = 1.0 / tan_half
    proj = np.array(
        [
            [g, 0.0, 0.0, 0.0],
            [0.0, g, 0.0, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2.0 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    forward = forward / distance if distance > 0 else np.array([0.0, 0.0, -1.0])
    return proj @ _look(position, forward)


def _column_major(matrices: Sequence[NDArray[np.float64]]) -> bytes:
    """Matrices laid out as glUniformMatrix4fv reads them (transpose = false)."""
    return np.ascontiguousarray(np.stack([m.T for m in matrices]), dtype=np.float32).tobytes()


def _hemisphere(
    centre: NDArray[np.float64], pole: NDArray[np.float64], radius: float
) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """A UV hemisphere (EYE_VERTICES vertices) facing `pole`: interleaved
    position, normal, uv rows and its triangles."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(pole[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(pole, helper)
    a /= np.linalg.norm(a)
    b = np.cross(pole, a)
    normals = [pole]
    for ring in range(1, EYE_RINGS + 1):
        theta = 0.5 * math.pi * ring / EYE_RINGS
        for seg in range(EYE_SEGMENTS):
            phi = 2.0 * math.pi * seg / EYE_SEGMENTS
            normals.append(
                math.cos(theta) * pole + math.sin(theta) * (math.cos(phi) * a + math.sin(phi) * b)
            )
    n = np.asarray(normals)
    rows = np.concatenate([centre + radius * n, n, np.zeros((len(n), 2))], axis=1)
    tris = []
    for seg in range(EYE_SEGMENTS):
        tris.append((0, 1 + seg, 1 + (seg + 1) % EYE_SEGMENTS))
    for ring in range(EYE_RINGS - 1):
        inner, outer = 1 + ring * EYE_SEGMENTS, 1 + (ring + 1) * EYE_SEGMENTS
        for seg in range(EYE_SEGMENTS):
            nxt = (seg + 1) % EYE_SEGMENTS
            tris.append((inner + seg, outer + seg, outer + nxt))
            tris.append((inner + seg, outer + nxt, inner + nxt))
    return rows.astype(np.float32), np.asarray(tris, dtype=np.uint32)


_LIGHT_FIELDS = {"position", "direction", "color", "power", "attenuation_distance"}


def _light_arrays(
    lights: Sequence[dict[str, Any]],
) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """(N, 4) positions or unit directions towards the light, w the d0^2 of
    the lights that fall off; (N, 3) intensities (color * power); the
    lights' kinds (letters of _LIGHT_KINDS)."""
    if len(lights) > MAX_LIGHTS:
        raise ValueError(f"lights: at most {MAX_LIGHTS} lights, got {len(lights)}")
    n = len(lights)
    positions = np.zeros((n, 4))
    intensities = np.zeros((n, 3))
    kinds = ""
    for i, light in enumerate(lights):
        if not isinstance(light, dict):
            raise ValueError(f"lights[{i}]: expected a dict, got {type(light).__name__}")
        unknown = set(light) - _LIGHT_FIELDS
        if unknown:
            raise ValueError(f"lights[{i}]: unknown field(s) {sorted(unknown)}")
        if "position" in light:
            positions[i, :3] = _matrix(light["position"], (3,), f"lights[{i}].position")
        elif "direction" in light:
            d = _matrix(light["direction"], (3,), f"lights[{i}].direction")
            if not np.any(d):
                raise ValueError(f"lights[{i}].direction: must be non-zero")
            positions[i, :3] = d / np.linalg.norm(d)
        else:
            raise ValueError(f"lights[{i}]: expected a position (point) or a direction")
        power = float(light.get("power", 1.0))
        if not math.isfinite(power) or power < 0:
            raise ValueError(f"lights[{i}].power: expected a finite value >= 0, got {power}")
        intensities[i] = _rgb(light.get("color", (1.0, 1.0, 1.0)), f"lights[{i}].color") * power
        d0 = float(light.get("attenuation_distance", 0.0))
        if not math.isfinite(d0) or d0 < 0:
            raise ValueError(
                f"lights[{i}].attenuation_distance: expected a finite value >= 0, got {d0}"
            )
        # The engine's rule: a point light with d0 > 0 falls off as (d0 / d)^2.
        if "position" not in light:
            kinds += "d"
        elif d0 > 0:
            kinds += "f"
            positions[i, 3] = d0 * d0
        else:
            kinds += "p"
    return positions, intensities, kinds


def _material_arrays(material: dict[str, Any]) -> tuple[NDArray[np.float64], ...]:
    """The material's RGB ambient, diffuse, specular and its shininess (a 1-vector)."""
    unknown = set(material) - {"ambient", "diffuse", "specular", "shininess"}
    if unknown:
        raise ValueError(f"material: unknown field(s) {sorted(unknown)}")
    rgb = [
        _rgb(material.get(name, (0.0, 0.0, 0.0)), f"material.{name}")
        for name in ("ambient", "diffuse", "specular")
    ]
    shininess = float(material.get("shininess", 1.0))
    if not math.isfinite(shininess) or shininess < 0:
        raise ValueError(f"material.shininess: expected a finite value >= 0, got {shininess}")
    return (*rgb, np.array([shininess]))


def _same(a: Any, b: Any) -> bool:
    """Whether two inputs compare equal (False where they cannot be compared,
    as dicts holding numpy arrays)."""
    try:
        return bool(a == b)
    except ValueError:
        return False


def _f4(a: ArrayLike) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float32).tobytes()


class _Uniforms:
    """A program's uniforms by name, each written only when its bytes change
    (a uniform the compiler optimised away is skipped)."""

    def __init__(self, program: moderngl.Program) -> None:
        self._members: dict[str, moderngl.Uniform] = {}
        for name in program:
            member = program[name]
            if isinstance(member, moderngl.Uniform):
                self._members[name] = member
        self._last: dict[str, bytes] = {}

    def write(self, name: str, data: bytes) -> None:
        if self._last.get(name) == data:
            return
        member = self._members.get(name)
        if member is not None:
            member.write(data)
        self._last[name] = data


class _Variant:
    """One compiled program: its uniforms and, per mesh, its vertex array."""

    def __init__(self, ctx: moderngl.Context, kinds: str, shadows: bool, eye: bool) -> None:
        light_count = len(kinds)
        vertex, fragment = _shaders(kinds, shadows, eye)
        self.program = ctx.program(vertex_shader=vertex, fragment_shader=fragment)
        self.uniforms = _Uniforms(self.program)
        samplers = np.arange(1 + light_count, dtype=np.int32)
        if not eye:
            self.uniforms.write("detail", samplers[:1].tobytes())
        if shadows and light_count:
            # Units 1..n: no sampler type shares a unit with another.
            self.uniforms.write("shadow_map", samplers[1:].tobytes())
        self.eye = eye
        # The face mesh's (or, on an eye variant, the eyes') vertex array.
        self.vao: Any = None

    def release_vao(self) -> None:
        if self.vao is not None:
            self.vao.release()
            self.vao = None


class PeerRenderer:
    """Draws one mesh offscreen into a `size` = (width, height) RGBA8 target."""

    def __init__(self, size: tuple[int, int] = DEFAULT_SIZE) -> None:
        try:
            w, h = (int(v) for v in size)
        except (TypeError, ValueError) as e:
            raise ValueError(f"size: expected (width, height), got {size!r}") from e
        if w <= 0 or h <= 0:
            raise ValueError(f"size: width and height must be positive, got {w}x{h}")
        self.size = (w, h)
        # moderngl annotates `backend` wrongly (as a dict); glcontext takes the name.
        self.ctx = moderngl.create_standalone_context(
            backend="egl",  # type: ignore[arg-type]
            require=GLSL_VERSION,
        )
        ctx = self.ctx
        self._colour = ctx.renderbuffer(self.size, 4, dtype="f1")
        self._depth = ctx.depth_renderbuffer(self.size)
        self.fbo = ctx.framebuffer(color_attachments=[self._colour], depth_attachment=self._depth)
        self._readback = bytearray(w * h * 4)
        self._variants: dict[tuple[str, bool, bool], _Variant] = {}
        self._shadow_program = ctx.program(
            vertex_shader=_SHADOW_VERTEX_SHADER, fragment_shader=_SHADOW_FRAGMENT_SHADER
        )
        self._shadow_uniforms = _Uniforms(self._shadow_program)
        self._doubling_program = ctx.program(
            vertex_shader=_DOUBLING_VERTEX_SHADER, fragment_shader=_DOUBLING_FRAGMENT_SHADER
        )
        self._doubling_vao = ctx.vertex_array(self._doubling_program, [])
        self._white = self._texture(np.full((1, 1, 3), 1.0, dtype=np.float32), 1.0)
        self._detail = self._white
        self._detail_scale = 1.0
        self._shadow_maps: list[Any] = []
        self._shadow_fbos: list[Any] = []
        # What each map was drawn for (light and mesh), None: not drawn.
        self._shadow_keys: list[tuple[int, bytes] | None] = []
        self._shadow_clip: list[NDArray[np.float64]] = []
        # Maps drawn since construction: a kept map is not counted again.
        self.shadow_map_draws = 0
        self._vbo: Any = None
        self._ibo: Any = None
        self._shadow_vao: Any = None
        self._mesh_generation = 0
        self._triangles = 0
        self._centre = np.zeros(3)
        self._radius = 0.0
        self._eye_key: tuple[float, ...] | None = None
        self._eye_vbo: Any = None
        self._eye_ibo: Any = None
        # The last inputs seen and what was derived from them, reused while
        # they compare equal.
        self._camera_key: bytes | None = None
        self._camera: tuple[bytes, NDArray[np.float64], NDArray[np.float64]] | None = None
        self._lights_src: Any = None
        self._lights: tuple[NDArray[np.float64], ...] = _light_arrays([])
        self._lights_version = 0
        self._material_src: Any = None
        self._material: tuple[NDArray[np.float64], ...] = _material_arrays({})
        self._material_version = 0
        self._ambient_src: Any = None
        self._ambient = np.zeros(3)
        self._face_key: tuple[Any, ...] | None = None
        self._face_bytes: dict[str, bytes] = {}
        self._eye_light_key: tuple[Any, ...] | None = None
        self._eye_bytes: dict[str, bytes] = {}

    @property
    def gl_renderer(self) -> str:
        return str(self.ctx.info["GL_RENDERER"])

    @property
    def gl_version(self) -> str:
        return str(self.ctx.info["GL_VERSION"])

    @property
    def triangles(self) -> int:
        return self._triangles

    def release(self) -> None:
        self.ctx.release()

    def _variant(self, kinds: str, shadows: bool, eye: bool = False) -> _Variant:
        """The program for lights of `kinds`, compiled on first use."""
        key = (kinds, bool(shadows) and len(kinds) > 0 and not eye, eye)
        v = self._variants.get(key)
        if v is None:
            v = self._variants[key] = _Variant(self.ctx, *key)
        return v

    def _texture(self, rgb: NDArray[np.float32], scale: float) -> Any:
        """An RGBA8 texture of sqrt(rgb / scale) (the shader squares it back)."""
        h, w = rgb.shape[:2]
        rgba = np.empty((h, w, 4), dtype=np.uint8)
        root = np.sqrt(np.asarray(rgb, dtype=np.float32) / np.float32(scale))
        rgba[..., :3] = np.minimum(np.rint(root * 255.0), 255.0).astype(np.uint8)
        rgba[..., 3] = 255
        # Row 0 of the image goes to t = 0, where uv v = 0 (the top) samples.
        tex = self.ctx.texture((w, h), 4, rgba.tobytes(), dtype="f1")
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        tex.repeat_x = False
        tex.repeat_y = False
        return tex

    def set_mesh(
        self, positions: ArrayLike, normals: ArrayLike, uvs: ArrayLike, indices: ArrayLike
    ) -> None:
        """Uploads the mesh: (N,3) positions in mm, (N,3) normals, (N,2) uvs with
        (0, 0) the texture's top-left corner, (M,3) triangle indices."""
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or not np.all(np.isfinite(p)):
            raise ValueError(f"positions: expected finite (N, 3) values, got shape {p.shape}")
        n = np.asarray(normals, dtype=np.float64)
        if n.shape != p.shape or not np.all(np.isfinite(n)):
            raise ValueError(f"normals: expected finite values of shape {p.shape}, got {n.shape}")
        uv = np.asarray(uvs, dtype=np.float64)
        if uv.shape != (len(p), 2) or not np.all(np.isfinite(uv)):
            raise ValueError(f"uvs: expected finite values of shape {(len(p), 2)}, got {uv.shape}")
        idx = np.asarray(indices)
        if idx.dtype.kind not in "iu" or idx.ndim != 2 or idx.shape[1] != 3 or len(idx) == 0:
            raise ValueError(
                f"indices: expected a non-empty (M, 3) integer array, got {idx.dtype} {idx.shape}"
            )
        if idx.min() < 0 or idx.max() >= len(p):
            raise ValueError(
                f"indices: expected values in [0, {len(p) - 1}], found [{idx.min()}, {idx.max()}]"
            )
        for v in self._variants.values():
            if not v.eye:  # eye variants draw the eyes' own arrays
                v.release_vao()
        for obj in (self._shadow_vao, self._vbo, self._ibo):
            if obj is not None:
                obj.release()
        rows = np.concatenate([p, n, uv], axis=1).astype(np.float32)
        self._vbo = self.ctx.buffer(rows.tobytes())
        self._ibo = self.ctx.buffer(np.ascontiguousarray(idx, dtype=np.uint32).tobytes())
        self._shadow_vao = self.ctx.vertex_array(
            self._shadow_program,
            [(self._vbo, "3f 20x", "in_position")],
            index_buffer=self._ibo,
            index_element_size=4,
        )
        self._mesh_generation += 1  # every shadow map is stale
        self._triangles = int(len(idx))
        lo, hi = p.min(axis=0), p.max(axis=0)
        self._centre = 0.5 * (lo + hi)
        self._radius = float(np.linalg.norm(p - self._centre, axis=1).max())
        self._camera_key = None  # the depth range follows the mesh

    def _face_vao(self, v: _Variant) -> Any:
        if v.vao is None:
            v.vao = self.ctx.vertex_array(
                v.program,
                [(self._vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")],
                index_buffer=self._ibo,
                index_element_size=4,
                # Without lights the compiler drops the normals.
                skip_errors=True,
            )
        return v.vao

    def set_detail(self, texture: ArrayLike) -> None:
        """The detail texture: (H, W, 3) linear RGB multipliers, sampled
        bilinearly, stored in 8 bits as the square roots of the multipliers
        over :func:`detail_scale` (as the engine's ``detail_format="rgba8"``)."""
        a = np.asarray(texture, dtype=np.float32)
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
            raise ValueError(f"detail: expected shape (H, W, 3), got {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError("detail: multipliers must be finite and >= 0")
        if self._detail is not self._white:
            self._detail.release()
        self._detail_scale = detail_scale(float(a.max()))
        self._detail = self._texture(a, self._detail_scale)

    def _eyes(self, centres: NDArray[np.float64], camera_centre: NDArray[np.float64]) -> None:
        """(Re)builds the eye hemispheres, each facing the camera."""
        key = tuple(np.concatenate([centres.ravel(), camera_centre]).tolist())
        if key == self._eye_key:
            return
        for v in self._variants.values():
            if v.eye:
                v.release_vao()
        for obj in (self._eye_vbo, self._eye_ibo):
            if obj is not None:
                obj.release()
        rows, tris = [], []
        for i, c in enumerate(centres):
            to_camera = camera_centre - c
            r, t = _hemisphere(c, to_camera / np.linalg.norm(to_camera), CORNEA_RADIUS_MM)
            rows.append(r)
            tris.append(t + i * EYE_VERTICES)
        self._eye_vbo = self.ctx.buffer(np.concatenate(rows).tobytes())
        self._eye_ibo = self.ctx.buffer(np.concatenate(tris).tobytes())
        self._eye_key = key

    def _eye_vao(self, v: _Variant) -> Any:
        if v.vao is None:
            v.vao = self.ctx.vertex_array(
                v.program,
                [(self._eye_vbo, "3f 3f 8x", "in_position", "in_normal")],
                index_buffer=self._eye_ibo,
                index_element_size=4,
                skip_errors=True,
            )
        return v.vao

    def _frame_camera(
        self, K: ArrayLike, R: ArrayLike, t: ArrayLike, eye_centres: NDArray[np.float64]
    ) -> tuple[bytes, NDArray[np.float64]]:
        """clip_from_world (as bytes) and the camera centre, derived again only
        when the camera, the mesh or the eyes changed."""
        key = b"".join(np.asarray(a, dtype=np.float64).tobytes() for a in (K, R, t, eye_centres))
        if key != self._camera_key or self._camera is None:
            k = _matrix(K, (3, 3), "K")
            r = _matrix(R, (3, 3), "R")
            tt = _matrix(t, (3,), "t")
            camera_centre = -r.T @ tt
            # Depth range: the mesh's bounding sphere and the eyes, in front of the camera.
            zs = [(r @ self._centre + tt)[2] + s * self._radius for s in (-1.0, 1.0)]
            for c in eye_centres:
                zc = (r @ c + tt)[2]
                zs += [zc - CORNEA_RADIUS_MM, zc + CORNEA_RADIUS_MM]
            far = max(zs) * DEPTH_MARGIN
            near = max(min(zs) / DEPTH_MARGIN, far * MIN_NEAR_FRACTION)
            w, h = self.size
            clip = clip_from_camera(k, w, h, near, far) @ _camera_from_world(r, tt)
            self._camera = (_column_major([clip]), _f4(camera_centre), camera_centre)
            self._camera_key = key
        return self._camera[0], self._camera[2]

    def _frame_inputs(self, lights: Any, material: Any, ambient: Any) -> None:
        """Validates and packs lights, material and ambient, again only when
        they differ from the last frame's."""
        if not _same(lights, self._lights_src):
            self._lights = _light_arrays(lights)
            self._lights_src = copy.deepcopy(list(lights))
            self._lights_version += 1
        if not _same(material, self._material_src):
            self._material = _material_arrays(material)
            self._material_src = copy.deepcopy(material)
            self._material_version += 1
        if ambient is not self._ambient_src and not np.array_equal(
            np.asarray(ambient), np.asarray(self._ambient_src)
        ):
            self._ambient = _rgb(ambient, "ambient")
            self._ambient_src = copy.deepcopy(ambient)
            self._material_version += 1

    def _face_uniforms(self, exposure: float) -> dict[str, bytes]:
        """The face program's lights, material and ambient, the exposure and
        the detail texture's scale folded into the intensities and the ambient."""
        key = (self._lights_version, self._material_version, exposure, self._detail_scale)
        if key != self._face_key:
            positions, intensities, _ = self._lights
            ambient_m, diffuse_m, specular_m, shininess = self._material
            gain = exposure * self._detail_scale
            self._face_bytes = {
                "light_position": _f4(positions),
                "light_intensity": _f4(intensities * gain),
                "base": _f4(self._ambient * ambient_m * gain),
                "material_diffuse": _f4(diffuse_m),
                "material_specular": _f4(specular_m),
                "shininess": _f4(shininess),
            }
            self._face_key = key
        return self._face_bytes

    def _eye_uniforms(self, exposure: float) -> dict[str, bytes]:
        """The eye program's lights (the face's, at the exposure) and material."""
        key = (self._lights_version, exposure)
        if key != self._eye_light_key:
            positions, intensities, _ = self._lights
            self._eye_bytes = {
                "light_position": _f4(positions),
                "light_intensity": _f4(intensities * exposure),
                "material_specular": _f4(EYE_SPECULAR),
                "shininess": _f4([EYE_SHININESS]),
            }
            self._eye_light_key = key
        return self._eye_bytes

    def render(
        self,
        K: ArrayLike,
        R: ArrayLike,
        t: ArrayLike,
        lights: Sequence[dict[str, Any]],
        material: dict[str, Any],
        ambient: ArrayLike = (0.0, 0.0, 0.0),
        doubling_passes: int = 0,
        shadows: bool = False,
        eyes: Sequence[ArrayLike] | None = None,
        readback: bool = False,
    ) -> NDArray[np.float32] | None:
        """Draws one frame; with `readback` returns (H, W, 4) float32 RGBA in [0, 1].

        `lights`: point lights ``{"position": xyz, "color": rgb, "power": p,
        "attenuation_distance": d0}`` (of intensity ``color * power``, for
        diffuse and specular, falling off as ``(d0 / d)^2`` where d0 > 0) or
        directional ones, ``{"direction": xyz towards the light, ...}``.
        `material`: ``{"ambient", "diffuse", "specular": rgb, "shininess": s}``.
        The lighting pass is scaled by 2^-n and n = `doubling_passes` doubling
        passes follow, so values up to 2^n survive until the passes combine.
        `shadows`: one shadow map per light, redrawn only when its light or
        the mesh changed. `eyes`: centres of the eye hemispheres (section 5), or None.
        """
        if self._vbo is None:
            raise ValueError("render: no mesh; call set_mesh first")
        gl, ctx = moderngl, self.ctx
        n_double = int(doubling_passes)
        if n_double != doubling_passes or not 0 <= n_double <= MAX_DOUBLING_PASSES:
            raise ValueError(
                f"doubling_passes: expected an integer in [0, {MAX_DOUBLING_PASSES}], "
                f"got {doubling_passes!r}"
            )
        eye_centres = (
            np.array([_matrix(e, (3,), f"eyes[{i}]") for i, e in enumerate(eyes)]).reshape(-1, 3)
            if eyes
            else np.zeros((0, 3))
        )
        self._frame_inputs(lights, material, ambient)
        clip_from_world, camera_centre = self._frame_camera(K, R, t, eye_centres)
        centre_bytes = _f4(camera_centre)
        n_lights = len(self._lights[0])
        exposure = 2.0**-n_double
        shadowed = bool(shadows) and n_lights > 0

        if shadowed:
            self._draw_shadow_maps()

        face = self._variant(self._lights[2], shadowed)
        u = face.uniforms
        u.write("clip_from_world", clip_from_world)
        u.write("camera_centre", centre_bytes)
        for name, data in self._face_uniforms(exposure).items():
            u.write(name, data)
        if shadowed:
            u.write("shadow_from_world", _column_major(self._shadow_clip[:n_lights]))

        self.fbo.use()
        w, h = self.size
        ctx.viewport = (0, 0, w, h)
        ctx.disable(gl.BLEND)
        ctx.enable(gl.DEPTH_TEST)
        ctx.depth_func = "<"
        self.fbo.depth_mask = True
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._detail.use(location=0)
        if shadowed:
            for i in range(n_lights):
                self._shadow_maps[i].use(location=1 + i)
        self._face_vao(face).render(gl.TRIANGLES)

        if len(eye_centres):
            self._draw_eyes(eye_centres, camera_centre, clip_from_world, exposure)

        if n_double:
            ctx.disable(gl.DEPTH_TEST)
            ctx.enable(gl.BLEND)
            ctx.blend_func = (gl.DST_COLOR, gl.ONE)
            for _ in range(n_double):
                self._doubling_vao.render(gl.TRIANGLES, vertices=3)
            ctx.disable(gl.BLEND)

        if not readback:
            return None
        self.fbo.read_into(self._readback, components=4, dtype="f1")
        img = np.frombuffer(self._readback, dtype=np.uint8).reshape(h, w, 4)[::-1]
        return img * np.float32(1.0 / 255.0)

    def _draw_shadow_maps(self) -> None:
        """One depth-only pass per light whose map is stale (its light moved,
        or the mesh changed), from the light towards the mesh centre."""
        gl, ctx = moderngl, self.ctx
        positions, _, kinds = self._lights
        while len(self._shadow_maps) < len(positions):
            tex = ctx.depth_texture((SHADOW_MAP_SIZE, SHADOW_MAP_SIZE))
            tex.compare_func = "<="
            # Linear filtering on a comparison sampler: hardware 2x2 PCF.
            tex.filter = (gl.LINEAR, gl.LINEAR)
            tex.repeat_x = False
            tex.repeat_y = False
            self._shadow_maps.append(tex)
            self._shadow_fbos.append(ctx.framebuffer(depth_attachment=tex))
            self._shadow_keys.append(None)
            self._shadow_clip.append(np.eye(4))
        stale = []
        for i, light in enumerate(positions):
            key = (self._mesh_generation, light[:3].tobytes() + kinds[i].encode())
            if self._shadow_keys[i] != key:
                stale.append(i)
                self._shadow_keys[i] = key
        if not stale:
            return
        ctx.disable(gl.BLEND)
        ctx.enable(gl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.polygon_offset = SHADOW_POLYGON_OFFSET
        ctx.viewport = (0, 0, SHADOW_MAP_SIZE, SHADOW_MAP_SIZE)
        for i in stale:
            m = _light_clip_from_world(positions[i], kinds[i] == "d", self._centre, self._radius)
            # The lookup reads texture coordinates and depths in [0, 1].
            self._shadow_clip[i] = _BIAS @ m
            fbo = self._shadow_fbos[i]
            fbo.use()
            fbo.clear(depth=1.0)
            self._shadow_uniforms.write("clip_from_world", _column_major([m]))
            self._shadow_vao.render(gl.TRIANGLES)
            self.shadow_map_draws += 1
        ctx.polygon_offset = (0.0, 0.0)

    def _draw_eyes(
        self,
        centres: NDArray[np.float64],
        camera_centre: NDArray[np.float64],
        clip_from_world: bytes,
        exposure: float,
    ) -> None:
        """Section 5: purely specular hemispheres added over the face, depth-tested
        against it but not written, without detail texture or shadows."""
        gl, ctx = moderngl, self.ctx
        self._eyes(centres, camera_centre)
        v = self._variant(self._lights[2], False, eye=True)
        u = v.uniforms
        u.write("clip_from_world", clip_from_world)
        u.write("camera_centre", _f4(camera_centre))
        for name, data in self._eye_uniforms(exposure).items():
            u.write(name, data)
        self.fbo.depth_mask = False
        ctx.enable(gl.BLEND)
        ctx.blend_func = (gl.ONE, gl.ONE)
        self._eye_vao(v).render(gl.TRIANGLES)
        ctx.disable(gl.BLEND)
        self.fbo.depth_mask = True


def bench(
    renderer: PeerRenderer, frame: Callable[[], object], frames: int = 100, warmup: int = 10
) -> dict[str, Any]:
    """Calls `frame` (one ``renderer.render(...)``) `frames` times after `warmup`
    untimed calls, each finished on the GPU; returns the median, min and max
    frame rate in Hz over the frames, and what the renderer drew them on."""
    if frames < 1 or warmup < 0:
        raise ValueError(f"frames, warmup: expected >= 1 and >= 0, got {frames}, {warmup}")
    times = []
    for i in range(warmup + frames):
        start = time.perf_counter()
        frame()
        renderer.ctx.finish()
        if i >= warmup:
            times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return {
        "hz": 1.0 / median,
        "hz_min": 1.0 / max(times),
        "hz_max": 1.0 / min(times),
        "ms_median": 1e3 * median,
        "frames": frames,
        "renderer": renderer.gl_renderer,
        "gl_version": renderer.gl_version,
        "triangles": renderer.triangles,
        "size": list(renderer.size),
    }


def sample_scene(n_lights: int) -> tuple[list[dict[str, Any]], dict[str, Any], list[float]]:
    """The scene of benches/frame_rate.rs: `n_lights` point lights on an
    ellipse in front of the face, a skin-like material and a dim ambient."""
    if not 0 <= n_lights <= MAX_LIGHTS:
        raise ValueError(f"n_lights: expected 0..{MAX_LIGHTS}, got {n_lights}")
    lights = []
    for i in range(n_lights):
        a = i / n_lights * 2.0 * math.pi
        lights.append(
            {
                "position": [1500.0 * math.cos(a), 800.0 * math.sin(a), 2200.0],
                "color": [0.6, 0.55, 0.5],
                "power": 1.0,
            }
        )
    material = {
        "ambient": [0.55, 0.4, 0.32],
        "diffuse": [0.55, 0.4, 0.32],
        "specular": [0.15, 0.15, 0.15],
        "shininess": 6.0,
    }
    return lights, material, [0.02, 0.02, 0.02]


def load_mesh(
    path: str | Path,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.uint32]]:
    """Positions, normals, uvs (v down; zeros without uvs) and indices of a mesh file."""
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"mesh: no such file: {p}")
    mesh = trimesh.load(str(p), force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh: {p} holds no triangles")
    n = len(mesh.vertices)
    uv = getattr(mesh.visual, "uv", None)
    uvs = np.zeros((n, 2)) if uv is None else np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
    positions = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    return (
        positions.astype(np.float32),
        area_weighted_normals(positions, faces),
        np.asarray(uvs, dtype=np.float32),
        faces.astype(np.uint32),
    )


def area_weighted_normals(
    positions: NDArray[np.float64], faces: NDArray[np.int64]
) -> NDArray[np.float32]:
    """Vertex normals as facerelight computes them: the sum of the adjacent
    triangles' normals weighted by their areas, +z where that sum vanishes."""
    a, b, c = (positions[faces[:, i]] for i in range(3))
    face_normals = np.cross(b - a, c - a)  # length: twice the area
    acc = np.zeros_like(positions)
    for i in range(3):
        np.add.at(acc, faces[:, i], face_normals)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    out = np.where(length > 0, acc / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    return out.astype(np.float32)


def load_camera(
    path: str | Path,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], tuple[int, int]]:
    """K, R, t and (width, height) of a camera.json."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera: no such file: {p}")
    d = json.loads(p.read_text())
    w, h = (int(v) for v in d["image_size"])
    return (
        _matrix(d["K"], (3, 3), "camera.K"),
        _matrix(d["R"], (3, 3), "camera.R"),
        _matrix(d["t"], (3,), "camera.t"),
        (w, h),
    )


def load_eye_centres(path: str | Path) -> list[list[float]]:
    """The centre of each eye contour of a menpo LJSON landmark file."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"landmarks: no such file: {p}")
    d = json.loads(p.read_text())
    group = next(iter(d["groups"].values())) if "groups" in d else d
    points = group["landmarks"]["points"]
    out = []
    for label in group.get("labels", []):
        if label["label"] in ("left_eye", "right_eye", "leye", "reye"):
            pts = np.array([points[i] for i in label["mask"] if points[i] is not None])
            if len(pts):
                out.append(pts.mean(axis=0).tolist())
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--mesh", default=str(SAMPLE_MESH), help="mesh file (OBJ, PLY, ...)")
    ap.add_argument("--camera", default=str(SAMPLE_CAMERA), help="camera.json (K, R, t)")
    ap.add_argument("--landmarks", help="LJSON for --eyes (default: the mesh's .ljson)")
    ap.add_argument("--size", type=int, nargs=2, default=DEFAULT_SIZE, metavar=("W", "H"))
    ap.add_argument("--lights", type=int, default=1, help=f"point lights, 0..{MAX_LIGHTS}")
    ap.add_argument("--overexposure", type=int, default=0, help="doubling passes n")
    ap.add_argument("--shadows", action="store_true", help="one shadow map per light")
    ap.add_argument("--eyes", action="store_true", help="eye highlights at the landmarks")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--readback", action="store_true", help="read each frame back")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    K, R, t, cam_size = load_camera(args.camera)
    size = tuple(args.size)
    if size != cam_size:
        # Scale the intrinsics so the image keeps its framing.
        sx, sy = size[0] / cam_size[0], size[1] / cam_size[1]
        K = K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 1] *= sy
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    eyes = None
    if args.eyes:
        marks = Path(args.landmarks) if args.landmarks else Path(args.mesh).with_suffix(".ljson")
        eyes = load_eye_centres(marks)
        if not eyes:
            print(f"--eyes: no eye landmarks in {marks}", file=sys.stderr)
            return 2
    renderer = PeerRenderer((int(size[0]), int(size[1])))
    renderer.set_mesh(*load_mesh(args.mesh))
    lights, material, ambient = sample_scene(args.lights)
    result = bench(
        renderer,
        lambda: renderer.render(
            K,
            R,
            t,
            lights,
            material,
            ambient,
            doubling_passes=args.overexposure,
            shadows=args.shadows,
            eyes=eyes,
            readback=args.readback,
        ),
        frames=args.frames,
        warmup=args.warmup,
    )
    result["lights"] = len(lights)
    result["doubling_passes"] = args.overexposure
    result["shadows"] = bool(args.shadows)
    result["eyes"] = 0 if eyes is None else len(eyes)
    result["readback"] = bool(args.readback)
    result["mesh"] = str(args.mesh)
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{result['hz']:.1f} Hz (min {result['hz_min']:.1f}, max {result['hz_max']:.1f}) "
            f"over {result['frames']} frames: {result['triangles']} triangles, "
            f"{result['lights']} lights, {result['doubling_passes']} doubling passes, "
            f"shadows {result['shadows']}, eyes {result['eyes']}, readback "
            f"{result['readback']}, {size[0]}x{size[1]} on {result['renderer']}"
        )
    renderer.release()
    return 0


if __name__ == "__main__":
    sys.exit(main())
