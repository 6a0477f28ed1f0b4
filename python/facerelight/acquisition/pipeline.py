"""Acquisition (sections 3 and 4): from a scan, a flash photograph and a
light probe to a :class:`~facerelight.io.asset.RelightableFace`.

Stages, each timed and reported through ``progress``:

1. probe: flash direction and hue, ambient light (4.1);
2. gbuffer: the scan rasterized in the photo's pose;
   registration: the scan's outline against the photo's edges (a camera
   or photo of another capture is refused, a rough fit warned of);
3. skin: the user's mask, or an automatic one;
4. reflectance map: skin pixels clustered on the Gaussian sphere, robust
   means, dense fill (3, in Rust);
5. shininess: the highlight's width on the map and relation (3) (4.2);
6. fit: skin colour and specular intensity, then the ambient intensity,
   by varying-step descent in CIE Luv (4.2);
7. detail: the ratio image photo / shaded face (3), with saturated pixels
   filled from their neighbours.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .. import _core
from .._checks import check_image_arg, check_optional, check_path_or, type_error
from ..camera import Camera
from ..colour import SATURATION_LEVEL
from ..errors import InputError
from ..io.asset import RelightableFace
from ..io.images import read_linear, read_mask
from ..io.landmarks import Landmarks
from ..mesh import Mesh
from ..rendering.renderer import Renderer, check_frame_size
from .eyes import detect_eyes
from .fit import FitBounds, FitResult, FitSamples, fit_skin
from .model_choice import AMBIENT_BOUNDS, RoughnessFit, choose_model, fit_roughness
from .probe import ProbeWarning, analyse_probe, probe_figure
from .registration import (
    REFUSE,
    WARN,
    Registration,
    RegistrationWarning,
    measure_registration,
    occluding_outline,
)
from .shading import DIFFUSE_MODELS, SPECULAR_MODELS, ShadingModel, shade
from .shininess import estimate_shininess
from .skin import auto_skin_mask

__all__ = ["AcquireOptions", "Acquisition", "acquire", "acquire_sample", "DETAIL_REFERENCES"]

# Which skin model: the paper's Phong, the microfacet model (GGX specular
# with Smith and Schlick, see facerelight.shading), or "auto", the rule of
# facerelight.model_choice.
# What AcquireOptions.specular_model takes: a model, or "auto" (the choice).
SPECULAR_MODEL_CHOICES = SPECULAR_MODELS + ("auto",)

# "shaded" divides by the reflectance-map render, as the paper; "phong" by
# the fitted Phong render of the flash photo.
DETAIL_REFERENCES = ("map", "phong")
# In the shaded face, 0 is replaced by a small value (the paper's footnote 1).
_SHADED_EPSILON = 1e-4
# Fewer covered pixels than this and the mesh is said to miss the photo.
_MIN_FACE_PIXELS = 500
_MIN_SKIN_PIXELS = 200
# A mask covering more of the image than this is "all white".
_MAX_MASK_FRACTION = 0.98
# Pixels the detail texture is grown by around the face (bilinear lookups at
# the silhouette must not reach the background).
_DETAIL_MARGIN_PX = 6
# Detail multipliers are clipped at this percentile of the face's, times the margin.
_DETAIL_CLIP_PERCENTILE = 99.9
_DETAIL_CLIP_MARGIN = 1.25
# And never above this: section 5 finds multipliers up to 8 (n = 3) enough;
# a ratio past 16 is a division by a reference near 0, not detail. It keeps
# every texture renderable with at most 4 doubling passes per unit of light.
_DETAIL_MAX = 16.0

Progress = Callable[[str, float, str], None]


@dataclass(frozen=True)
class AcquireOptions:
    """Knobs of acquisition; the defaults follow the paper."""

    map_res_deg: float = 1.0
    detail_reference: str = "phong"
    fit_max_iter: int = 2000
    fit_tol: float = 1e-6
    fit_pixels: int | None = None
    inpaint_saturated: bool = True
    # Point lights fall off as (d0 / d)^2 with d0 the flash's distance to the
    # face (the light of a real flash does); False: constant intensity, as
    # GL's default attenuation.
    inverse_square: bool = True
    # The skin model (SPECULAR_MODEL_CHOICES): "phong" (the paper's), "ggx" (the
    # microfacet model of docs/specular_model.md) or "auto", which keeps
    # Phong only where the flash photo supports it better (model_choice);
    # and, for the microfacet model, its diffuse term (shading.DIFFUSE_MODELS).
    specular_model: str = "auto"
    diffuse_model: str = "burley"
    # The ambient is the probe's times k, k fitted within these bounds
    # (model_choice.AMBIENT_BOUNDS, which says why); low == high holds k there.
    ambient_bounds: tuple[float, float] = AMBIENT_BOUNDS
    # The detail texture tints the diffuse terms only: it is the photo less
    # the model's specular, over the model's diffuse, and the renderer adds
    # the specular untinted (Material.untinted_specular). The highlight is
    # reflected at the skin's surface, before its pigment can colour it, so
    # this holds for any face; under lights far from the flash the detail
    # otherwise scales the highlights by the pigment's variation. False: the
    # paper's ratio photo / model, which also scales the highlights. The
    # reflectance-map reference ("map") holds the whole shading: always False.
    untinted_specular: bool = True

    def __post_init__(self) -> None:
        if self.specular_model not in SPECULAR_MODEL_CHOICES:
            raise InputError(
                f"specular_model: expected one of {SPECULAR_MODEL_CHOICES}, "
                f"got {self.specular_model!r}"
            )
        if self.diffuse_model not in DIFFUSE_MODELS:
            raise InputError(
                f"diffuse_model: expected one of {DIFFUSE_MODELS}, got {self.diffuse_model!r}"
            )
        if self.detail_reference not in DETAIL_REFERENCES:
            raise InputError(
                f"detail_reference: expected one of {DETAIL_REFERENCES}, "
                f"got {self.detail_reference!r}"
            )
        bounds = self.ambient_bounds
        pair = isinstance(bounds, (tuple, list)) and len(bounds) == 2
        if not pair or not all(
            isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            for v in bounds
        ):
            raise InputError(f"ambient_bounds: expected (low, high), two numbers, got {bounds!r}")
        lo, hi = float(bounds[0]), float(bounds[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
            raise InputError(
                f"ambient_bounds: expected 0 <= low <= high, finite, got {self.ambient_bounds}"
            )
        object.__setattr__(self, "ambient_bounds", (lo, hi))
        if not (0.1 <= self.map_res_deg <= 10):
            raise InputError(f"map_res_deg: expected a value in [0.1, 10], got {self.map_res_deg}")


@dataclass
class Acquisition:
    """What acquisition returns: the face, the intermediate images and the timings."""

    face: RelightableFace
    photo: NDArray[np.float32]
    shaded: NDArray[np.float32]
    skin_mask: NDArray[np.bool_]
    coverage: NDArray[np.bool_]
    figures: dict[str, NDArray[np.float32]]
    timings: dict[str, float]
    report: dict[str, Any] = field(default_factory=dict)
    # The skin pixels the fit used, for studies of the fit.
    fit_samples: FitSamples | None = None


def _load_photo(
    photo: Any, camera: Camera, camera_file: str | os.PathLike[str] | None = None
) -> NDArray[np.float32]:
    img = (
        read_linear(photo, "photo")
        if isinstance(photo, (str, os.PathLike))
        else np.asarray(photo, np.float32)
    )
    if img.ndim != 3 or img.shape[2] < 3:
        raise InputError(f"photo: expected an (H, W, 3) colour image, got shape {img.shape}")
    img = np.ascontiguousarray(img[:, :, :3], dtype=np.float32)
    if img.shape[:2] != (camera.height, camera.width):
        shown = f" {photo}" if isinstance(photo, (str, os.PathLike)) else ""
        of = f" (in {camera_file})" if camera_file is not None else ""
        raise InputError(
            f"photo:{shown} is {img.shape[1]}x{img.shape[0]} but the camera's image_size{of} is "
            f"{camera.width}x{camera.height}"
        )
    if not np.all(np.isfinite(img)) or np.any(img < 0):
        shown = f" {photo}" if isinstance(photo, (str, os.PathLike)) else ""
        raise InputError(f"photo:{shown} holds NaN, infinite or negative values")
    return img


def _grow(image: NDArray[np.float32], known: NDArray[np.bool_], pixels: int) -> NDArray[np.float32]:
    """Extends `image` from `known` pixels outwards by `pixels`, each new ring the
    mean of its known neighbours; the rest becomes 1 (a neutral multiplier)."""
    out = np.where(known[..., None], image, 0.0).astype(np.float32)
    have = known.astype(np.float32)
    kernel = np.ones((3, 3), np.float32)
    for _ in range(pixels):
        total = cv2.filter2D(out * have[..., None], -1, kernel, borderType=cv2.BORDER_CONSTANT)
        count = cv2.filter2D(have, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        new = (count > 0) & (have == 0)
        if not new.any():
            break
        out[new] = total[new] / count[new][:, None]
        have[new] = 1.0
    out[have == 0] = 1.0
    return out


def _fill_holes(image: NDArray[np.float32], holes: NDArray[np.bool_]) -> NDArray[np.float32]:
    """Fills `holes` from the outside in, each ring the mean of its known
    neighbours (a membrane fill; small holes such as clipped highlights)."""
    if not holes.any():
        return image
    out = image.copy()
    # Each connected hole is filled within its own bounding box.
    n, labels, stats, _ = cv2.connectedComponentsWithStats(holes.astype(np.uint8), connectivity=8)
    h, w = holes.shape
    for k in range(1, n):
        x, y, bw, bh, _area = stats[k]
        x0, y0 = max(x - 1, 0), max(y - 1, 0)
        x1, y1 = min(x + bw + 1, w), min(y + bh + 1, h)
        box = (slice(y0, y1), slice(x0, x1))
        hole = labels[box] == k
        out[box] = np.where(hole[..., None], _grow(out[box], ~hole, max(bw, bh)), out[box])
    return out


def _registration_message(reg: Registration, photo: Any, camera: Any) -> str:
    """The refusal (under REFUSE) or the warning (under WARN) of a photo that
    does not line up with the mesh, naming the photo and the camera."""
    assert reg.score is not None
    shown = f" {photo}" if isinstance(photo, (str, os.PathLike)) else ""
    of = f" {camera}" if isinstance(camera, (str, os.PathLike)) else ""
    if reg.score < REFUSE:
        return (
            f"photo:{shown} does not line up with the mesh seen by the camera{of}: "
            f"registration score {reg.score:.2f}, under {REFUSE} (1: the mesh's outline lies on "
            "the photo's edges, 0: no closer to them than chance); check that the camera is "
            "this photo's, not another capture's or pose's, that the photo is not cropped, "
            "rotated or mirrored, and that the mesh is this face's scan"
        )
    return (
        f"photo:{shown} lines up only roughly with the mesh seen by the camera{of}: "
        f"registration score {reg.score:.2f}, under {WARN}; the detail texture may be smeared "
        "(check the camera's pose and that the photo is the one it was calibrated on)"
    )


def ambient_on_bound(k: float, bounds: tuple[float, float], fitted: bool = True) -> str | None:
    """``"upper"`` or ``"lower"`` where the fitted ambient scale k ended on that
    bound of its range (the bound, not the photo, set it), else None; None too
    where k was not fitted (``fitted`` False: no ambient on the probe, or a
    range of one value)."""
    lo, hi = bounds
    if not fitted or hi <= lo:
        return None
    tol = 1e-9 * (hi - lo)
    if k >= hi - tol:
        return "upper"
    if k <= lo + tol:
        return "lower"
    return None


def _highlight_lat_lon(
    direction_cam: NDArray[np.float64], view_cam: NDArray[np.float64]
) -> tuple[float, float]:
    h = direction_cam + view_cam
    h /= np.linalg.norm(h)
    return math.degrees(math.asin(-h[1])), math.degrees(math.atan2(h[0], -h[2]))


def _check_args(
    mesh: Any,
    photo: Any,
    camera: Any,
    probe: Any,
    mask: Any,
    landmarks: Any,
    options: Any,
    progress: Any,
    renderer: Any,
) -> None:
    """acquire()'s arguments are of the types it takes (see _checks)."""
    check_path_or(mesh, "mesh", Mesh)
    check_path_or(camera, "camera", Camera)
    check_image_arg(photo, "photo")
    check_image_arg(probe, "probe")
    if mask is not None:
        check_image_arg(mask, "mask")
    if landmarks is not None:
        check_path_or(landmarks, "landmarks", Landmarks)
    check_optional(options, "options", AcquireOptions, "an AcquireOptions or None")
    if progress is not None and not callable(progress):
        raise type_error("progress", "a callable (stage, seconds, note) or None", progress)
    check_optional(renderer, "renderer", Renderer, "a facerelight.Renderer or None")


def acquire(
    mesh: Mesh | str | os.PathLike[str],
    photo: Any,
    camera: Camera | str | os.PathLike[str],
    probe: Any,
    mask: Any = None,
    landmarks: Landmarks | str | os.PathLike[str] | None = None,
    options: AcquireOptions | None = None,
    progress: Progress | None = None,
    renderer: Renderer | None = None,
    fallback_flash_rgb: tuple[float, float, float] | None = None,
) -> Acquisition:
    """Builds a relightable face from a capture. Nothing is written to disk.

    ``fallback_flash_rgb`` is the flash colour to use when the probe shows no
    halo around its highlight (see :func:`~facerelight.acquisition.probe.analyse_probe`).

    The G-buffer is drawn at the camera's image size, which the GPU bounds
    (see :func:`~facerelight.rendering.renderer.check_frame_size`): a size over its
    limits is refused before any work.
    """
    _check_args(mesh, photo, camera, probe, mask, landmarks, options, progress, renderer)
    opts = options or AcquireOptions()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    last = [t0]

    def done(stage: str, note: str = "") -> None:
        now = time.perf_counter()
        timings[stage] = now - last[0]
        last[0] = now
        if progress:
            progress(stage, timings[stage], note)

    cam = camera if isinstance(camera, Camera) else Camera.load(camera)
    check_frame_size(cam.size, "camera image_size", "gbuffer")
    face_mesh = mesh if isinstance(mesh, Mesh) else Mesh.load(mesh)
    img = _load_photo(photo, cam, None if isinstance(camera, Camera) else camera)
    probe_img = (
        read_linear(probe, "probe")
        if isinstance(probe, (str, os.PathLike))
        else np.asarray(probe, np.float32)
    )
    marks = Landmarks.load(landmarks) if isinstance(landmarks, (str, os.PathLike)) else landmarks
    done("load")

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ProbeWarning)
        try:
            pa = analyse_probe(probe_img, camera_R=cam.R, fallback_flash_rgb=fallback_flash_rgb)
        except InputError as e:
            if not isinstance(probe, (str, os.PathLike)):
                raise
            # Name the file the probe analysis cannot see.
            raise InputError(f"probe: {probe}: {str(e).removeprefix('probe: ')}") from e
    probe_notes = [str(w.message) for w in caught]
    done(
        "probe",
        f"flash {np.round(pa.flash_rgb, 3).tolist()}, {pa.light_angle_deg:.2f} deg off the view",
    )

    r = renderer or Renderer(size=cam.size)
    g = r.gbuffer(face_mesh, cam)
    coverage = g.coverage
    if coverage.sum() < _MIN_FACE_PIXELS:
        shown = f" {mesh}" if isinstance(mesh, (str, os.PathLike)) else ""
        of = f" {camera}" if isinstance(camera, (str, os.PathLike)) else ""
        raise InputError(
            f"mesh:{shown} misses the photo: it covers {int(coverage.sum())} pixels of the "
            f"{cam.width}x{cam.height} image (check the camera{of} and the mesh's units)"
        )
    done("gbuffer", f"{int(coverage.sum())} face pixels")

    reg = measure_registration(
        img, coverage, occluding_outline(coverage, g.normal, g.position, cam.centre)
    )
    registration = reg.to_dict()
    if reg.verdict == "wrong":
        raise InputError(_registration_message(reg, photo, camera))
    if reg.verdict == "rough":
        registration["warning"] = _registration_message(reg, photo, camera)
        warnings.warn(registration["warning"], RegistrationWarning, stacklevel=2)
    done(
        "registration",
        reg.note if reg.score is None else f"score {reg.score:.2f} ({reg.verdict})",
    )

    if mask is None:
        try:
            skin = auto_skin_mask(img, coverage, cam, marks)
        except InputError as e:
            if not isinstance(photo, (str, os.PathLike)):
                raise
            # No mask was given: what failed is finding skin in the photo.
            raise InputError(
                f"photo: {photo}: no skin found automatically: "
                f"{str(e).removeprefix('mask: ')}; paint a skin mask and give it "
                "(facerelight acquire --mask; in Python, mask=)"
            ) from e
        mask_source = "automatic"
    else:
        m = (
            read_mask(mask, "mask")
            if isinstance(mask, (str, os.PathLike))
            else np.asarray(mask, bool)
        )
        shown = f" {mask}" if isinstance(mask, (str, os.PathLike)) else ""
        if m.shape != coverage.shape:
            raise InputError(
                f"mask:{shown} is {m.shape[1]}x{m.shape[0]} but the photo is "
                f"{cam.width}x{cam.height}"
            )
        if not m.any():
            raise InputError(f"mask:{shown} is empty (no skin painted)")
        if m.mean() > _MAX_MASK_FRACTION:
            raise InputError(
                f"mask:{shown} covers the whole image (all white?); paint only the skin"
            )
        skin = m & coverage
        mask_source = "given"
    if skin.sum() < _MIN_SKIN_PIXELS:
        raise InputError(f"mask: only {int(skin.sum())} skin pixels fall on the mesh")
    saturated = img.max(axis=2) >= SATURATION_LEVEL
    samples = skin & ~saturated
    n_skin, n_samples = int(skin.sum()), int(samples.sum())
    if n_samples < _MIN_SKIN_PIXELS:
        # Clipped pixels say nothing of the skin's colour: too few are left to fit.
        shown = f"{photo}: " if isinstance(photo, (str, os.PathLike)) else ""
        what = (
            f"every skin pixel is clipped (all {n_skin}"
            if n_samples == 0
            else f"only {n_samples} of {n_skin} skin pixels are not clipped (expected at least "
            f"{_MIN_SKIN_PIXELS}; the rest"
        )
        raise InputError(
            f"photo: {shown}{what} reach {SATURATION_LEVEL} in some channel); "
            "take the flash photograph with a shorter exposure or a weaker flash"
        )
    done(
        "skin",
        f"{int(skin.sum())} skin pixels ({mask_source}), {int((skin & saturated).sum())} saturated",
    )

    # The flash is a point light: on the probe's direction, as far from the
    # face as the camera is (section 6: the flash sits by the lens).
    face_centre = g.position[coverage].astype(np.float64).mean(axis=0)
    distance = float(np.linalg.norm(cam.centre - face_centre))
    assert pa.direction_world is not None
    flash_dir = np.asarray(pa.direction_world, dtype=np.float64)
    flash_pos = face_centre + distance * flash_dir
    flash_rgb = np.asarray(pa.flash_rgb, dtype=np.float64)
    ambient_probe = np.asarray(pa.ambient_rgb, dtype=np.float64)

    n_cam_all = (g.normal[coverage] @ cam.R.T.astype(np.float32)).astype(np.float32)
    n_cam = (g.normal[samples] @ cam.R.T.astype(np.float32)).astype(np.float32)
    rm = _core.reflectance_map(
        np.ascontiguousarray(n_cam), np.ascontiguousarray(img[samples]), opts.map_res_deg
    )
    shaded = np.zeros_like(img)
    shaded[coverage] = _core.sample_reflectance_map(
        rm["map"], opts.map_res_deg, np.ascontiguousarray(n_cam_all)
    )
    done("reflectance_map", f"{int((rm['count'] > 0).sum())} clusters at {opts.map_res_deg} deg")

    view_cam = -(cam.R @ face_centre + cam.t)
    view_cam /= np.linalg.norm(view_cam)
    lat, lon = _highlight_lat_lon(np.asarray(pa.direction_cam), view_cam)
    est = estimate_shininess(rm["map"], opts.map_res_deg, lat, lon, light_rgb=flash_rgb)
    done("shininess", f"s = {est.shininess:.2f} (alpha = {est.alpha_deg:.2f} deg)")

    fs = FitSamples(
        normals=g.normal[samples].astype(np.float64),
        positions=g.position[samples].astype(np.float64),
        photo=img[samples].astype(np.float64),
        camera_centre=cam.centre,
        light_position=flash_pos,
        light_rgb=flash_rgb,
        ambient_rgb=ambient_probe,
        attenuation_distance=distance if opts.inverse_square else 0.0,
    )
    model, choice, rough = _choose_model(opts, fs, samples, est.shininess)
    if model.specular == "phong" or rough is None:
        fit = fit_skin(
            fs,
            est.shininess,
            max_iter=opts.fit_max_iter,
            tol=opts.fit_tol,
            max_pixels=opts.fit_pixels,
            bounds=FitBounds(ambient_scale=opts.ambient_bounds),
        )
    else:
        # The roughness search's fit at the chosen roughness: the same Luv loss
        # as fit_skin's, converged by Gauss-Newton on its evenly spread pixels.
        theta = rough.theta
        fit = FitResult(
            skin_rgb=theta[:3].copy(),
            specular_intensity=float(theta[3]),
            ambient_scale=float(theta[4]),
            loss=math.sqrt(rough.loss),
            iterations=rough.iterations,
            converged=True,
            pixels=rough.pixels,
        )
    ambient = fit.ambient_scale * ambient_probe
    on_bound = ambient_on_bound(
        fit.ambient_scale, opts.ambient_bounds, fitted=bool(np.any(ambient_probe > 0.0))
    )
    untinted = opts.untinted_specular and opts.detail_reference != "map"
    rgb = (float(fit.skin_rgb[0]), float(fit.skin_rgb[1]), float(fit.skin_rgb[2]))
    lobe = "" if model.specular == "phong" else f", ggx alpha {model.roughness:.3f}"
    bound_note = f" (on its {on_bound} bound)" if on_bound else ""
    done(
        "fit",
        f"skin {np.round(fit.skin_rgb, 3).tolist()}, i_s {fit.specular_intensity:.3f}, "
        f"ambient x{fit.ambient_scale:.2f}{bound_note}, loss {fit.loss:.2f}{lobe}",
    )

    # The photo over what the detail tints (less, untinted, the model's
    # specular: see untinted_detail).
    if opts.detail_reference == "map":
        reference = shaded
    else:
        reference = np.zeros_like(img)

        def flash_model(specular_intensity: float) -> NDArray[np.float64]:
            return _model_flash(
                model,
                g.normal[coverage],
                g.position[coverage],
                cam.centre,
                flash_pos,
                flash_rgb,
                ambient,
                fit.skin_rgb,
                specular_intensity,
                distance if opts.inverse_square else 0.0,
            )

        whole = flash_model(fit.specular_intensity)
        reference[coverage] = flash_model(0.0) if untinted else whole
    if untinted:
        specular = np.zeros_like(img)
        specular[coverage] = whole - reference[coverage]
        detail, knee = untinted_detail(img, reference, specular, skin & coverage & ~saturated)
        model = replace(model, untinted_specular=True, untinted_knee=knee)
    else:
        detail = (img / np.maximum(reference, _SHADED_EPSILON)).astype(np.float32)
    # The skin model of section 4.2 (ambient = diffuse = skin colour) with the
    # chosen model's terms, so that the renderer draws what was fitted.
    material = model.material(rgb, rgb, fit.specular_intensity)
    holes = coverage & saturated
    if opts.inpaint_saturated:
        # A clipped pixel carries no detail: its ratio would be a blotch.
        detail = _fill_holes(np.where(coverage[..., None], detail, 1.0).astype(np.float32), holes)
    detail = np.maximum(_grow(detail.astype(np.float32), coverage, _DETAIL_MARGIN_PX), 0.0)
    # A handful of texels where the reference is nearly 0 (silhouettes) would
    # set the doubling passes for the whole face: clip them to the bulk.
    cap = float(np.percentile(detail[coverage], _DETAIL_CLIP_PERCENTILE)) * _DETAIL_CLIP_MARGIN
    detail = np.minimum(detail, min(cap, _DETAIL_MAX))
    uv = (cam.project(face_mesh.positions) + 0.5) / np.array([cam.width, cam.height])
    uv = np.nan_to_num(uv, nan=0.0)
    textured = face_mesh.with_uvs(uv.astype(np.float32))
    done(
        "detail",
        "multipliers {:.2f}..{:.2f}".format(*np.percentile(detail[coverage], [1, 99])),
    )

    eyes = [e.tolist() for e in marks.eye_centres()] if marks is not None else []
    eye_source = "landmarks" if eyes else "none"
    if not eyes:
        found = detect_eyes(img, coverage, g.position)
        eyes = [e.tolist() for e in found]
        eye_source = "detected" if eyes else "none"
    face = RelightableFace(
        mesh=textured,
        detail=detail,
        material=material,
        flash_position=flash_pos,
        flash_direction=flash_dir,
        flash_rgb=flash_rgb,
        ambient_rgb=ambient,
        camera=cam,
        eyes=eyes,
        reflectance_map=rm["map"],
        map_res_deg=opts.map_res_deg,
        extra={
            "acquisition": {
                "probe": pa.to_dict(),
                "probe_warnings": probe_notes,
                "shininess": {
                    "s": est.shininess,
                    "alpha_deg": est.alpha_deg,
                    "alpha_left_deg": est.alpha_left_deg,
                    "alpha_right_deg": est.alpha_right_deg,
                },
                "fit": {
                    "skin_rgb": fit.skin_rgb.tolist(),
                    "specular_intensity": fit.specular_intensity,
                    "ambient_scale": fit.ambient_scale,
                    "ambient_bounds": list(opts.ambient_bounds),
                    "ambient_scale_on_bound": on_bound,
                    "loss_luv": fit.loss,
                    "iterations": fit.iterations,
                    "converged": fit.converged,
                },
                "shading": {
                    "specular_model": model.specular,
                    "diffuse_model": model.diffuse,
                    "roughness": model.roughness,
                    "f0": model.f0,
                    "requested": opts.specular_model,
                    "choice": choice,
                },
                "registration": registration,
                "skin_mask": mask_source,
                "eyes": eye_source,
                "detail_reference": opts.detail_reference,
                "map_res_deg": opts.map_res_deg,
            },
        },
        attenuation_distance=distance if opts.inverse_square else 0.0,
        shading=model,
    )
    rm_img = rm["map"]
    figures = {
        "probe_classification": probe_figure(probe_img, pa),
        "reflectance_map": rm_img / max(float(rm_img.max()), 1e-6),
        "shaded_face": shaded,
        "detail_texture": np.clip(detail / 2.0, 0, 1),
    }
    timings["total"] = time.perf_counter() - t0
    return Acquisition(
        face=face,
        photo=img,
        shaded=shaded,
        skin_mask=skin,
        coverage=coverage,
        figures=figures,
        timings=timings,
        report=face.extra["acquisition"],
        fit_samples=fs,
    )


def _choose_model(
    opts: AcquireOptions, fs: FitSamples, samples: NDArray[np.bool_], shininess: float
) -> tuple[ShadingModel, dict[str, Any] | None, RoughnessFit | None]:
    """The skin model that ``opts.specular_model`` asks for: Phong, the
    microfacet model with its roughness fitted to the flash photo, or the
    choice of :func:`facerelight.model_choice.choose_model` with its evidence;
    and, for the microfacet model, its roughness fit (skin, i_s and k with it)."""
    if opts.specular_model == "phong":
        return ShadingModel(shininess=shininess), None, None
    if opts.specular_model == "ggx":
        rough = fit_roughness(fs, opts.diffuse_model, k_bounds=opts.ambient_bounds)
        model = ShadingModel("ggx", opts.diffuse_model, shininess=shininess, roughness=rough.alpha)
        evidence = {"roughness": rough.alpha, "roughness_inside": rough.inside, "chosen": "ggx"}
        return model, evidence, rough
    pixel_index = np.flatnonzero(samples.reshape(-1))
    choice = choose_model(
        fs,
        pixel_index,
        samples.shape[1],
        shininess,
        opts.diffuse_model,
        k_bounds=opts.ambient_bounds,
    )
    return choice.model, choice.evidence, choice.roughness_fit


# The untinted highlight fades to the tinted one on texels darker than all
# but this percentile of the skin's own (see untinted_detail).
UNTINTED_KNEE_PERCENTILE = 5.0


def untinted_detail(
    photo: NDArray[np.floating],
    diffuse: NDArray[np.floating],
    specular: NDArray[np.floating],
    skin: NDArray[np.bool_],
) -> tuple[NDArray[np.float32], float]:
    """The detail d and knee c of a face whose highlights the detail leaves
    untinted, from the photo and the model's diffuse D and specular S under
    the flash (H, W, 3 each; ``skin`` the texels of skin that did not clip).

    The renderer draws ``d D + S (w + (1 - w) d)`` with ``w = min(d / c, 1)``
    (Material.untinted_knee): the highlight untinted where the texel is as
    bright as the face's skin, fading to the paper's tinted ``d S`` on
    texels darker than it (hair, brows, lashes), where the skin model's
    highlight does not hold. c is the darkest skin's ratio, the
    ``UNTINTED_KNEE_PERCENTILE`` of ``(photo - S) / D`` on the skin, so it
    follows each face's own skin, whatever its tone or texture. d solves the
    render equal to the photo: ``(photo - S) / D`` at and above c, the
    smaller root of ``(S / c) d^2 - (D + S + S / c) d + photo = 0`` below
    (the two meet at d = c; the root lies in [0, c])."""
    p = np.asarray(photo, dtype=np.float64)
    dd = np.maximum(np.asarray(diffuse, dtype=np.float64), _SHADED_EPSILON)
    s = np.maximum(np.asarray(specular, dtype=np.float64), 0.0)
    full = (p - s) / dd
    on_skin = full[skin].mean(axis=-1) if skin.any() else np.zeros(0)
    knee = (
        float(np.clip(np.percentile(on_skin, UNTINTED_KNEE_PERCENTILE), 0.0, 1.0))
        if len(on_skin)
        else 0.0
    )
    if knee <= 0.0:
        return np.maximum(full, 0.0).astype(np.float32), 0.0
    a = s / knee
    b = dd + s + a
    root = 2.0 * np.maximum(p, 0.0) / (b + np.sqrt(np.maximum(b * b - 4.0 * a * p, 0.0)))
    detail = np.where(p >= knee * dd + s, full, root)
    return np.maximum(detail, 0.0).astype(np.float32), knee


def _model_flash(
    model: ShadingModel,
    normals: NDArray[np.floating],
    positions: NDArray[np.floating],
    camera_centre: NDArray[np.float64],
    flash_position: NDArray[np.float64],
    flash_rgb: NDArray[np.float64],
    ambient: NDArray[np.float64],
    skin_rgb: NDArray[np.float64],
    specular_intensity: float,
    attenuation_distance: float,
) -> NDArray[np.float64]:
    """The fitted model under the flash at the given points (no shadows: the
    flash sits by the lens), the detail texture's reference. A numpy
    evaluation of facerelight.shading; the GPU's render of the same model can
    replace it once the shaders have it."""
    return shade(
        model,
        normals,
        positions,
        camera_centre,
        [(flash_position, None, flash_rgb, attenuation_distance)],
        ambient,
        skin_rgb,
        specular_intensity,
    )


def acquire_sample(
    options: AcquireOptions | None = None,
    progress: Progress | None = None,
    renderer: Renderer | None = None,
) -> Acquisition:
    """:func:`acquire` on the bundled sample capture (``facerelight.data``):
    the scan, the flash photo, its camera, the probe, the painted skin mask
    and the scan's landmarks."""
    from ..data import sample_inputs

    i = sample_inputs()
    return acquire(
        i["mesh"],
        i["photo"],
        i["camera"],
        i["probe"],
        mask=i["mask"],
        landmarks=i["landmarks"],
        options=options,
        progress=progress,
        renderer=renderer,
    )
