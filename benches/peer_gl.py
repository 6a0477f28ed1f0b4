"""The peer renderer of the frame-rate table: the same scenes drawn the plain OpenGL way.

A user without facerelight would write this: a headless moderngl context on
EGL (Mesa llvmpipe where there is no GPU), one GLSL 330 program that
evaluates the Phong equation of section 4 per pixel and multiplies by the
detail texture (GL_MODULATE of section 5), then the doubling passes of
section 5 drawn with ``glBlendFunc(GL_DST_COLOR, GL_ONE)``; optionally one
depth-only shadow map per light read through ``sampler2DShadow`` (hardware
PCF) and the additive eye highlights of section 5.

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
GLSL_VERSION = 330

_REPO = Path(__file__).resolve().parents[1]
SAMPLE_MESH = _REPO / "python" / "facerelight" / "data" / "james" / "james.obj"
SAMPLE_CAMERA = _REPO / "python" / "facerelight" / "data" / "james_flash" / "camera.json"

_VERTEX_SHADER = """
#version 330
uniform mat4 clip_from_world;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
out vec3 position_in_world;
out vec3 normal_in_world;
out vec2 uv;
void main() {
    gl_Position = clip_from_world * vec4(in_position, 1.0);
    position_in_world = in_position;
    normal_in_world = in_normal;
    uv = in_uv;
}
"""

# The Phong equation of section 4 per pixel:
#   I = A_l A_m + sum_lights [D_l D_m max(n.l, 0) + S_l S_m max(r.v, 0)^s],
# the specular term only where n.l > 0, times the detail texture and the
# exposure 2^-n that the n doubling passes undo.
_FRAGMENT_SHADER = """
#version 330
#define SHADOWS {shadows}
const int MAX_LIGHTS = {max_lights};
// Below this r.v counts as 0: pow(0, s) is undefined in GLSL.
const float MIN_COSINE = 1e-30;
uniform vec3 camera_centre;
uniform vec3 scene_ambient;
uniform vec3 material_ambient;
uniform vec3 material_diffuse;
uniform vec3 material_specular;
uniform float shininess;
uniform float exposure;
uniform int light_count;
uniform vec3 light_position[MAX_LIGHTS];
uniform vec3 light_intensity[MAX_LIGHTS];
uniform sampler2D detail;
#if SHADOWS
uniform mat4 shadow_from_world[MAX_LIGHTS];
uniform sampler2DShadow shadow_map[MAX_LIGHTS];
// GLSL 3.30 indexes sampler arrays only with constants.
float visibility(int i, vec3 p) {{
    vec4 q = shadow_from_world[i] * vec4(p, 1.0);
    vec3 c = q.xyz / q.w * 0.5 + 0.5;
    switch (i) {{
{shadow_cases}
    }}
    return 1.0;
}}
#endif
in vec3 position_in_world;
in vec3 normal_in_world;
in vec2 uv;
out vec4 colour;
void main() {{
    vec3 n = normalize(normal_in_world);
    vec3 v = normalize(camera_centre - position_in_world);
    vec3 shade = scene_ambient * material_ambient;
    for (int i = 0; i < light_count; ++i) {{
        vec3 l = normalize(light_position[i] - position_in_world);
        float n_dot_l = dot(n, l);
        if (n_dot_l > 0.0) {{
            vec3 r = 2.0 * n_dot_l * n - l;
            vec3 lit = light_intensity[i] * (material_diffuse * n_dot_l
                + material_specular * pow(max(dot(r, v), MIN_COSINE), shininess));
#if SHADOWS
            lit *= visibility(i, position_in_world);
#endif
            shade += lit;
        }}
    }}
    colour = vec4(shade * texture(detail, uv).rgb * exposure, 1.0);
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


def _fragment_shader(shadows: bool) -> str:
    cases = "\n".join(
        f"        case {i}: return texture(shadow_map[{i}], c);" for i in range(MAX_LIGHTS)
    )
    return _FRAGMENT_SHADER.format(shadows=int(shadows), max_lights=MAX_LIGHTS, shadow_cases=cases)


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


def _light_clip_from_world(
    light: NDArray[np.float64], centre: NDArray[np.float64], radius: float
) -> NDArray[np.float64]:
    """Perspective from a point light towards `centre`, framing the sphere of `radius`."""
    forward = centre - light
    distance = float(np.linalg.norm(forward))
    forward = forward / distance
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    # GL eye space looks down -z.
    view = np.eye(4)
    view[:3, :3] = np.stack([right, up, -forward])
    view[:3, 3] = -view[:3, :3] @ light
    r = radius * DEPTH_MARGIN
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
    return proj @ view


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


def _light_arrays(
    lights: Sequence[dict[str, Any]],
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Positions and intensities (color * power) of `lights`, padded to MAX_LIGHTS rows."""
    if len(lights) > MAX_LIGHTS:
        raise ValueError(f"lights: at most {MAX_LIGHTS} lights, got {len(lights)}")
    positions = np.zeros((MAX_LIGHTS, 3), dtype=np.float32)
    intensities = np.zeros((MAX_LIGHTS, 3), dtype=np.float32)
    for i, light in enumerate(lights):
        if not isinstance(light, dict):
            raise ValueError(f"lights[{i}]: expected a dict, got {type(light).__name__}")
        unknown = set(light) - {"position", "color", "power"}
        if unknown:
            raise ValueError(f"lights[{i}]: unknown field(s) {sorted(unknown)}")
        if "position" not in light:
            raise ValueError(f"lights[{i}]: expected a position (a point light)")
        power = float(light.get("power", 1.0))
        if not math.isfinite(power) or power < 0:
            raise ValueError(f"lights[{i}].power: expected a finite value >= 0, got {power}")
        positions[i] = _matrix(light["position"], (3,), f"lights[{i}].position")
        intensities[i] = _rgb(light.get("color", (1.0, 1.0, 1.0)), f"lights[{i}].color") * power
    return positions, intensities


def _material_uniforms(material: dict[str, Any]) -> dict[str, Any]:
    """The material's uniforms: RGB ambient, diffuse, specular and the shininess."""
    unknown = set(material) - {"ambient", "diffuse", "specular", "shininess"}
    if unknown:
        raise ValueError(f"material: unknown field(s) {sorted(unknown)}")
    out: dict[str, Any] = {
        f"material_{name}": _rgb(material.get(name, (0.0, 0.0, 0.0)), f"material.{name}")
        .astype(np.float32)
        .tobytes()
        for name in ("ambient", "diffuse", "specular")
    }
    shininess = float(material.get("shininess", 1.0))
    if not math.isfinite(shininess) or shininess < 0:
        raise ValueError(f"material.shininess: expected a finite value >= 0, got {shininess}")
    out["shininess"] = shininess
    return out


def _uniform(program: moderngl.Program, name: str) -> moderngl.Uniform:
    """The uniform `name` of `program` (a KeyError names it when the
    compiler optimised it away)."""
    member = program[name]
    if not isinstance(member, moderngl.Uniform):
        raise TypeError(f"{name}: expected a uniform, found a {type(member).__name__}")
    return member


def _write_material(
    program: moderngl.Program, scene_ambient: bytes, material: dict[str, Any]
) -> None:
    _uniform(program, "scene_ambient").write(scene_ambient)
    for name, value in material.items():
        if isinstance(value, bytes):
            _uniform(program, name).write(value)
        else:
            _uniform(program, name).value = value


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
        self._face_programs = {
            shadows: ctx.program(
                vertex_shader=_VERTEX_SHADER, fragment_shader=_fragment_shader(shadows)
            )
            for shadows in (False, True)
        }
        for i, program in enumerate(self._face_programs.values()):
            _uniform(program, "detail").value = 0
            if i == 1:
                # Units 1..MAX_LIGHTS: no sampler type shares a unit with another.
                _uniform(program, "shadow_map").value = list(range(1, MAX_LIGHTS + 1))
        self._shadow_program = ctx.program(
            vertex_shader=_SHADOW_VERTEX_SHADER, fragment_shader=_SHADOW_FRAGMENT_SHADER
        )
        self._doubling_program = ctx.program(
            vertex_shader=_DOUBLING_VERTEX_SHADER, fragment_shader=_DOUBLING_FRAGMENT_SHADER
        )
        self._doubling_vao = ctx.vertex_array(self._doubling_program, [])
        self._white = self._texture(np.ones((1, 1, 3), dtype=np.float32))
        self._detail = self._white
        self._shadow_maps: list[Any] = []
        self._shadow_fbos: list[Any] = []
        self._shadow_matrices = _column_major([np.eye(4)] * MAX_LIGHTS)
        self._face_vaos: dict[bool, Any] = {}
        self._shadow_vao: Any = None
        self._triangles = 0
        self._centre = np.zeros(3)
        self._radius = 0.0
        self._eye_key: tuple[float, ...] | None = None
        self._eye_vao: Any = None
        self._eye_material = _material_uniforms(
            {"specular": EYE_SPECULAR, "shininess": EYE_SHININESS}
        )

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

    def _texture(self, rgb: NDArray[np.float32]) -> Any:
        h, w = rgb.shape[:2]
        # Row 0 of the image goes to t = 0, where uv v = 0 (the top) samples.
        tex = self.ctx.texture((w, h), 3, np.ascontiguousarray(rgb).tobytes(), dtype="f4")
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
        for vao in [*self._face_vaos.values(), self._shadow_vao]:
            if vao is not None:
                vao.release()
        rows = np.concatenate([p, n, uv], axis=1).astype(np.float32)
        vbo = self.ctx.buffer(rows.tobytes())
        ibo = self.ctx.buffer(np.ascontiguousarray(idx, dtype=np.uint32).tobytes())
        layout = (vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")
        self._face_vaos = {
            shadows: self.ctx.vertex_array(
                program, [layout], index_buffer=ibo, index_element_size=4
            )
            for shadows, program in self._face_programs.items()
        }
        self._shadow_vao = self.ctx.vertex_array(
            self._shadow_program,
            [(vbo, "3f 20x", "in_position")],
            index_buffer=ibo,
            index_element_size=4,
        )
        self._triangles = int(len(idx))
        lo, hi = p.min(axis=0), p.max(axis=0)
        self._centre = 0.5 * (lo + hi)
        self._radius = float(np.linalg.norm(p - self._centre, axis=1).max())

    def set_detail(self, texture: ArrayLike) -> None:
        """The detail texture: (H, W, 3) linear RGB multipliers, sampled bilinearly."""
        a = np.asarray(texture, dtype=np.float32)
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
            raise ValueError(f"detail: expected shape (H, W, 3), got {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError("detail: multipliers must be finite and >= 0")
        if self._detail is not self._white:
            self._detail.release()
        self._detail = self._texture(a)

    def _eyes(self, centres: NDArray[np.float64], camera_centre: NDArray[np.float64]) -> None:
        """(Re)builds the eye hemispheres, each facing the camera."""
        key = tuple(np.concatenate([centres.ravel(), camera_centre]).tolist())
        if key == self._eye_key:
            return
        if self._eye_vao is not None:
            self._eye_vao.release()
        rows, tris = [], []
        for i, c in enumerate(centres):
            to_camera = camera_centre - c
            r, t = _hemisphere(c, to_camera / np.linalg.norm(to_camera), CORNEA_RADIUS_MM)
            rows.append(r)
            tris.append(t + i * EYE_VERTICES)
        vbo = self.ctx.buffer(np.concatenate(rows).tobytes())
        ibo = self.ctx.buffer(np.concatenate(tris).tobytes())
        self._eye_vao = self.ctx.vertex_array(
            self._face_programs[False],
            [(vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")],
            index_buffer=ibo,
            index_element_size=4,
        )
        self._eye_key = key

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

        `lights`: point lights ``{"position": xyz, "color": rgb, "power": p}``
        of intensity ``color * power`` for both diffuse and specular.
        `material`: ``{"ambient", "diffuse", "specular": rgb, "shininess": s}``.
        The lighting pass is scaled by 2^-n and n = `doubling_passes` doubling
        passes follow, so values up to 2^n survive until the passes combine.
        `eyes`: centres of the eye hemispheres (section 5), or None.
        """
        if not self._face_vaos:
            raise ValueError("render: no mesh; call set_mesh first")
        gl, ctx = moderngl, self.ctx
        k = _matrix(K, (3, 3), "K")
        r = _matrix(R, (3, 3), "R")
        tt = _matrix(t, (3,), "t")
        light_pos, light_int = _light_arrays(lights)
        n_double = int(doubling_passes)
        if n_double != doubling_passes or not 0 <= n_double <= MAX_DOUBLING_PASSES:
            raise ValueError(
                f"doubling_passes: expected an integer in [0, {MAX_DOUBLING_PASSES}], "
                f"got {doubling_passes!r}"
            )
        eye_centres = np.array(
            [_matrix(e, (3,), f"eyes[{i}]") for i, e in enumerate(eyes or [])]
        ).reshape(-1, 3)
        face_material = _material_uniforms(material)
        scene_ambient = _rgb(ambient, "ambient").astype(np.float32).tobytes()

        camera_centre = -r.T @ tt
        # Depth range: the mesh's bounding sphere and the eyes, in front of the camera.
        zs = [(r @ self._centre + tt)[2] + s * self._radius for s in (-1.0, 1.0)]
        for c in eye_centres:
            zc = (r @ c + tt)[2]
            zs += [zc - CORNEA_RADIUS_MM, zc + CORNEA_RADIUS_MM]
        far = max(zs) * DEPTH_MARGIN
        near = max(min(zs) / DEPTH_MARGIN, far * MIN_NEAR_FRACTION)
        w, h = self.size
        clip_from_world = clip_from_camera(k, w, h, near, far) @ _camera_from_world(r, tt)

        if shadows:
            self._draw_shadow_maps(light_pos[: len(lights)].astype(np.float64))

        # What the face and the eyes share; the eyes use the unshadowed program.
        program = self._face_programs[bool(shadows)]
        frame_programs = {program}
        if len(eye_centres):
            frame_programs.add(self._face_programs[False])
        frame = {
            "clip_from_world": _column_major([clip_from_world]),
            "camera_centre": camera_centre.astype(np.float32).tobytes(),
            "light_position": light_pos.tobytes(),
            "light_intensity": light_int.tobytes(),
        }
        for p in frame_programs:
            for name, data in frame.items():
                _uniform(p, name).write(data)
            _uniform(p, "exposure").value = 2.0**-n_double
            _uniform(p, "light_count").value = len(lights)

        self.fbo.use()
        ctx.viewport = (0, 0, w, h)
        ctx.disable(gl.BLEND)
        ctx.enable(gl.DEPTH_TEST)
        ctx.depth_func = "<"
        self.fbo.depth_mask = True
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        _write_material(program, scene_ambient, face_material)
        self._detail.use(location=0)
        if shadows:
            _uniform(program, "shadow_from_world").write(self._shadow_matrices)
            for i, tex in enumerate(self._shadow_maps[: len(lights)]):
                tex.use(location=1 + i)
        self._face_vaos[bool(shadows)].render(gl.TRIANGLES)

        if len(eye_centres):
            self._draw_eyes(eye_centres, camera_centre)

        if n_double:
            ctx.disable(gl.DEPTH_TEST)
            ctx.enable(gl.BLEND)
            ctx.blend_func = (gl.DST_COLOR, gl.ONE)
            for _ in range(n_double):
                self._doubling_vao.render(gl.TRIANGLES, vertices=3)
            ctx.disable(gl.BLEND)

        if not readback:
            return None
        raw = self.fbo.read(components=4, dtype="f1")
        img = np.frombuffer(raw, dtype=np.uint8).reshape(h, w, 4)[::-1]
        return img.astype(np.float32) / np.float32(255.0)

    def _draw_shadow_maps(self, light_positions: NDArray[np.float64]) -> None:
        """One depth-only pass per light from its position towards the mesh centre."""
        gl, ctx = moderngl, self.ctx
        while len(self._shadow_maps) < len(light_positions):
            tex = ctx.depth_texture((SHADOW_MAP_SIZE, SHADOW_MAP_SIZE))
            tex.compare_func = "<="
            # Linear filtering on a comparison sampler: hardware 2x2 PCF.
            tex.filter = (gl.LINEAR, gl.LINEAR)
            tex.repeat_x = False
            tex.repeat_y = False
            self._shadow_maps.append(tex)
            self._shadow_fbos.append(ctx.framebuffer(depth_attachment=tex))
        matrices = [np.eye(4)] * MAX_LIGHTS
        ctx.disable(gl.BLEND)
        ctx.enable(gl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.polygon_offset = SHADOW_POLYGON_OFFSET
        for i, pos in enumerate(light_positions):
            m = _light_clip_from_world(pos, self._centre, self._radius)
            matrices[i] = m
            fbo = self._shadow_fbos[i]
            fbo.use()
            ctx.viewport = (0, 0, SHADOW_MAP_SIZE, SHADOW_MAP_SIZE)
            fbo.clear(depth=1.0)
            _uniform(self._shadow_program, "clip_from_world").write(_column_major([m]))
            self._shadow_vao.render(gl.TRIANGLES)
        ctx.polygon_offset = (0.0, 0.0)
        # GL maps NDC to the [0, 1] window depth and texture coordinates with
        # x * 0.5 + 0.5; the lighting shader applies that after the divide.
        self._shadow_matrices = _column_major(matrices)

    def _draw_eyes(self, centres: NDArray[np.float64], camera_centre: NDArray[np.float64]) -> None:
        """Section 5: purely specular hemispheres added over the face, depth-tested
        against it but not written, without detail texture or shadows."""
        gl, ctx = moderngl, self.ctx
        self._eyes(centres, camera_centre)
        zero = np.zeros(3, dtype=np.float32).tobytes()
        _write_material(self._face_programs[False], zero, self._eye_material)
        self._white.use(location=0)
        self.fbo.depth_mask = False
        ctx.enable(gl.BLEND)
        ctx.blend_func = (gl.ONE, gl.ONE)
        self._eye_vao.render(gl.TRIANGLES)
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
