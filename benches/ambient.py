"""The ambient light against the rooms of the development captures.

Each capture of ``shared/data`` (see its README) was photographed in a room
of known radiance, in flash units; a surface open to the room receives pi
times that as irradiance, the units of an asset's ambient (``k`` times the
probe's reading). Per capture this bench records:

* the probe: its ambient and the uncertainty it states
  (``ProbeAnalysis.ambient_uncertainty``), and the probe's reading over the
  room's irradiance (what the truth's k undoes: the probe reads the room in
  its photograph's units, times the ball's reflectance);
* the fit: k with the library's bounds, whether it ended on one, and k fitted
  in [0, 100]; the fit's RMS Luv loss at the truth's k, at the bound and free
  (how little the flash photo says about k);
* what the free k absorbs: Gauss-Newton fits of the library's model (the
  capture's own GGX roughness) to photos of the face's skin pixels — the
  photograph (and with the flash's fall-off left out of the model); the
  photograph over the scan's texture (the renderer's base
  colour), the skin's texture taken out; a photo made by the model itself
  (the texture times the room's irradiance, weighted by the ambient
  occlusion, plus the flash), so everything but the light the model lacks;
  and that with a uniform skin. The texture stands for the base colour
  where the photograph over it, over the Lambert and Burley factors and the
  room's light, is flat in n.l away from the highlight (its spread is
  recorded);
* the light the model lacks: the photograph's irradiance (over the texture)
  beyond the model's flash, on skin that sees less of the room (ambient
  occlusion bands) against the room's own;
* relighting: the light sweep's and the validation lights' mean skin PSNR
  (as ``light_sweep.py`` scores them) at k held at the truth's, at 1 (the
  probe as read) and fitted (the library's defaults).

Writes ``ambient.json`` and ``ambient.md`` under ``--out``.

    python benches/ambient.py --out benches/results
"""

from __future__ import annotations

import argparse
import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from _results import machine
from light_sweep import SWEEP_LIGHTS, VALIDATION_LIGHTS
from numpy.typing import NDArray
from scipy import ndimage

from facerelight import _core
from facerelight.acquisition.fit import FitSamples
from facerelight.acquisition.model_choice import AMBIENT_BOUNDS, _gauss_newton, microfacet_terms
from facerelight.acquisition.pipeline import AcquireOptions, Acquisition, acquire
from facerelight.acquisition.shading import ShadingModel
from facerelight.camera import Camera
from facerelight.colour import SATURATION_LEVEL, srgb_to_linear
from facerelight.evaluate import evaluate_images
from facerelight.io.images import read_linear, read_mask
from facerelight.lights import load_lights
from facerelight.mesh import Mesh
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import Renderer

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("FACERELIGHT_SHARED_DATA", ROOT.parent / "shared" / "data"))
# The room's radiance in flash units, RGB (shared/data/README.md).
ROOM_RADIANCE = {
    "james_flash": (0.00227, 0.00250, 0.00295),
    "james_turned": (0.00295, 0.00318, 0.00409),
    "james_shiny": (0.00227, 0.00250, 0.00295),
}
# The lights light_sweep.py scores, the same on every capture.
SWEEP, VALIDATION = SWEEP_LIGHTS, VALIDATION_LIGHTS
FREE_BOUNDS = (0.0, 100.0)
AO_BANDS = ((0.0, 0.8), (0.8, 0.9), (0.9, 0.95), (0.95, 1.01))


def _acquire(folder: Path, bounds: tuple[float, float]) -> Acquisition:
    scan = DATA / "james"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return acquire(
            scan / "james.obj",
            folder / "flash.png",
            folder / "camera.json",
            folder / "probe.png",
            mask=folder / "skin_mask.png",
            landmarks=scan / "james.ljson",
            options=AcquireOptions(ambient_bounds=bounds),
        )


def _relit_psnr(a: Acquisition, folder: Path, renderer: Renderer) -> dict[str, float]:
    skin = read_mask(folder / "skin_mask.png")
    out: dict[str, float] = {}
    for kind, names, where in (
        ("sweep", SWEEP, folder / "sweep"),
        ("validation", VALIDATION, folder),
    ):
        scores = []
        for name in names:
            lights, ambient = load_lights(where / "lights" / f"{name}.json")
            ref = read_linear(where / f"{name}.png", "reference")
            img = relight(a.face, lights, ambient=ambient, renderer=renderer)
            scores.append(
                evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]["psnr"]
            )
        out[kind] = float(np.mean(scores))
    return out


def _texture_albedo(mesh: Mesh, cam: Camera, renderer: Renderer) -> dict[str, Any]:
    """Per covered pixel: the scan's texture (linear) at the surface point, the
    normal, the point and the ambient occlusion (the cosine-weighted share of
    the room it sees)."""
    g = renderer.gbuffer(mesh, cam)
    cov = g.coverage
    assert mesh.uvs is not None
    p = g.position[cov].astype(np.float64)
    corners = mesh.positions[mesh.indices[g.triangle[cov].astype(np.int64)]].astype(np.float64)
    e1, e2, ep = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0], p - corners[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d1, d2 = (ep * e1).sum(1), (ep * e2).sum(1)
    den = d11 * d22 - d12 * d12
    b1, b2 = (d22 * d1 - d12 * d2) / den, (d11 * d2 - d12 * d1) / den
    tri_uv = mesh.uvs[mesh.indices[g.triangle[cov].astype(np.int64)]].astype(np.float64)
    uv = (
        (1 - b1 - b2)[:, None] * tri_uv[:, 0]
        + b1[:, None] * tri_uv[:, 1]
        + b2[:, None] * tri_uv[:, 2]
    )
    tex = cv2.imread(str(DATA / "james" / "james.jpg"), cv2.IMREAD_COLOR)[:, :, ::-1]
    lin = srgb_to_linear(tex.astype(np.float32) / 255.0)
    h, w = lin.shape[:2]
    ty, tx = uv[:, 1] * h - 0.5, uv[:, 0] * w - 0.5
    albedo = np.stack(
        [
            ndimage.map_coordinates(lin[:, :, c], [ty, tx], order=1, mode="nearest")
            for c in range(3)
        ],
        1,
    )
    image_uv = (cam.project(mesh.positions) + 0.5) / np.array([cam.width, cam.height])
    occ = np.asarray(
        _core.bake_occlusion(
            mesh.positions,
            mesh.normals,
            np.nan_to_num(image_uv).astype(np.float32),
            mesh.indices,
            _core.OCCLUSION_TEXTURE_SIZE,
            _core.OCCLUSION_RAYS,
        )
    )
    ys, xs = np.nonzero(cov)
    size = occ.shape[0]
    ao = ndimage.map_coordinates(
        occ[:, :, 3],
        [(ys + 0.5) / cam.height * size - 0.5, (xs + 0.5) / cam.width * size - 0.5],
        order=1,
    )
    return {"coverage": cov, "albedo": albedo, "normal": g.normal[cov], "position": p, "ao": ao}


def _burley(
    mu_l: NDArray[np.float64], mu_v: NDArray[np.float64], cos_d: NDArray[np.float64], r: float
) -> NDArray[np.float64]:
    f90 = 0.5 + 2.0 * r * cos_d**2
    return (1 + (f90 - 1) * (1 - mu_l) ** 5) * (1 + (f90 - 1) * (1 - mu_v) ** 5)


def capture(name: str, renderer: Renderer) -> dict[str, Any]:
    folder = DATA / name
    room = math.pi * np.asarray(ROOM_RADIANCE[name])
    a = _acquire(folder, AMBIENT_BOUNDS)
    probe = a.report["probe"]
    amb = np.asarray(probe["ambient_rgb"])
    k_truth = float(np.mean(room / amb))
    free = _acquire(folder, FREE_BOUNDS)
    at_truth = _acquire(folder, (k_truth, k_truth))
    as_read = _acquire(folder, (1.0, 1.0))

    # The skin pixels, their texture and their relief.
    cam = a.face.camera
    mesh = Mesh.load(DATA / "james" / "james.obj")
    t = _texture_albedo(mesh, cam, renderer)
    cov = t["coverage"]
    photo = read_linear(folder / "flash.exr", "photo")[cov].astype(np.float64)
    skin = read_mask(folder / "skin_mask.png")[cov]
    ok = skin & (photo.max(axis=1) < SATURATION_LEVEL) & (t["albedo"].min(axis=1) > 0.02)
    n, p, albedo, ao = t["normal"][ok], t["position"][ok], t["albedo"][ok], t["ao"][ok]
    photo = photo[ok]
    truth = json.loads((folder / "truth.json").read_text())
    flash_pos = np.asarray(truth["flash"]["position"], dtype=np.float64)
    flash_rgb = np.asarray(truth["flash"]["color"], dtype=np.float64)
    d0 = float(np.linalg.norm(flash_pos - np.asarray(truth["face_centre"])))
    samples = FitSamples(n, p, photo, cam.centre, flash_pos, flash_rgb, amb, d0)
    alpha = float(a.face.shading.roughness)
    fd, fs = microfacet_terms(ShadingModel("ggx", "burley", roughness=alpha))(samples)

    # The texture stands for the base colour: the photo over it, over the
    # flash's diffuse factors and the room, flat in n.l away from the highlight.
    to_light = flash_pos - p
    dist = np.linalg.norm(to_light, axis=1)
    to_light /= dist[:, None]
    to_eye = cam.centre - p
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
    half = to_light + to_eye
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    nl = np.sum(n * to_light, axis=1)
    burley = _burley(
        np.clip(nl, 0, 1),
        np.clip(np.sum(n * to_eye, axis=1), 0, 1),
        np.sum(to_light * half, 1),
        math.sqrt(alpha),
    )
    # The flash's diffuse and the room's light on the skin, in flash units.
    lit_model = (nl * (d0 / dist) ** 2 * burley)[:, None] * flash_rgb + room * ao[:, None]
    flat = (photo / albedo / lit_model).mean(axis=1)
    mid = (nl > 0.55) & (nl < 0.85)
    scale = float(np.median(flat[mid]))
    bands = [
        float(np.median(flat[mid & (nl >= lo) & (nl < lo + 0.1)])) / scale
        for lo in (0.55, 0.65, 0.75)
    ]

    def gauss_newton(pixels: NDArray[np.float64]) -> dict[str, float]:
        s = FitSamples(n, p, np.maximum(pixels, 0.0), cam.centre, flash_pos, flash_rgb, amb, d0)
        fitted = _gauss_newton(s, fd, fs, FREE_BOUNDS)
        k = float(fitted.theta[4])
        return {"k": k, "ambient_over_room": float(np.mean(k * amb / room))}

    base = _gauss_newton(samples, fd, fs, FREE_BOUNDS).theta
    specular = base[3] * flash_rgb[None, :] * fs[:, None]
    mean_albedo = albedo.mean(axis=0)
    flash_diffuse = flash_rgb[None, :] * fd[:, None]
    made = scale * (room[None, :] * ao[:, None] + flash_diffuse)
    flat_fd, flat_fs = microfacet_terms(ShadingModel("ggx", "burley", roughness=alpha))(
        FitSamples(n, p, photo, cam.centre, flash_pos, flash_rgb, amb, 0.0)
    )
    no_falloff = _gauss_newton(
        FitSamples(n, p, photo, cam.centre, flash_pos, flash_rgb, amb, 0.0),
        flat_fd,
        flat_fs,
        FREE_BOUNDS,
    )
    absorbed = {
        "photograph": gauss_newton(photo),
        "photograph_no_falloff": {
            "k": float(no_falloff.theta[4]),
            "ambient_over_room": float(np.mean(no_falloff.theta[4] * amb / room)),
        },
        "photograph_over_texture": gauss_newton(
            (photo - specular) / albedo * mean_albedo + specular
        ),
        "model_photo_textured": gauss_newton(albedo * made + specular),
        "model_photo_uniform_skin": gauss_newton(mean_albedo * made + specular),
    }
    # Irradiance beyond the model's flash and the room's, by ambient occlusion.
    excess = photo / albedo / scale - flash_rgb * (nl * (d0 / dist) ** 2 * burley)[:, None]
    lit = nl < 0.9  # away from the highlight
    lacking = []
    for lo, hi in AO_BANDS:
        m = lit & (ao >= lo) & (ao < hi)
        lacking.append(
            {
                "ao": [lo, min(hi, 1.0)],
                "pixels": int(m.sum()),
                "irradiance_over_room": np.round(np.median(excess[m], axis=0) / room, 2).tolist(),
            }
        )
    fit = a.report["fit"]
    return {
        "capture": name,
        "room_irradiance": room.tolist(),
        "skin_occlusion_mean": float(ao.mean()),
        "probe_ambient_rgb": amb.tolist(),
        "probe_ambient_uncertainty": probe["ambient_uncertainty"],
        "probe_ambient_uncertainty_terms": probe["ambient_uncertainty_terms"],
        "probe_over_room": (amb / room).tolist(),
        "k_truth": k_truth,
        "k_fitted": fit["ambient_scale"],
        "k_fitted_on_bound": fit["ambient_scale_on_bound"],
        "fitted_ambient_over_room": (fit["ambient_scale"] * amb / room).tolist(),
        "k_free": free.report["fit"]["ambient_scale"],
        "free_ambient_over_room": (free.report["fit"]["ambient_scale"] * amb / room).tolist(),
        "loss_luv": {
            "k_truth": at_truth.report["fit"]["loss_luv"],
            "k_fitted": fit["loss_luv"],
            "k_free": free.report["fit"]["loss_luv"],
        },
        "texture_flatness": bands,
        "diffuse_scale": scale,
        "absorbed": absorbed,
        "lacking_by_occlusion": lacking,
        "psnr": {
            "k_truth": _relit_psnr(at_truth, folder, renderer),
            "k_1": _relit_psnr(as_read, folder, renderer),
            "k_fitted": _relit_psnr(a, folder, renderer),
        },
    }


def _f(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}f}"


def _rgb(v: list[float], digits: int = 2) -> str:
    return ", ".join(_f(x, digits) for x in v)


def markdown(result: dict[str, Any]) -> str:
    rows = result["captures"]
    lo, hi = AMBIENT_BOUNDS
    lines = [
        "# The ambient against the rooms of the development captures",
        "",
        "`python benches/ambient.py`: per capture of `shared/data`, the room's irradiance "
        "(pi times the README's radiance, flash units) against the probe's ambient and the "
        f"asset's (k times the probe's, k fitted in [{lo:g}, {hi:g}], the library's defaults) "
        "and k fitted in [0, 100]; the RMS Luv loss of the fit at each; what a free k "
        "absorbs (Gauss-Newton fits of the capture's model to other photos of its skin); "
        "and the mean skin PSNR of the sweep's ten and the three validation lights relit "
        "with k at each value.",
        "",
        "| capture | probe / room (R, G, B) | probe's uncertainty (%) | truth's k | k fitted | "
        "on a bound | fitted ambient / room | k free | free ambient / room |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        u = [100 * x for x in r["probe_ambient_uncertainty"]]
        lines.append(
            f"| {r['capture']} | {_rgb(r['probe_over_room'])} | {_rgb(u, 1)} | "
            f"{_f(r['k_truth'])} | {_f(r['k_fitted'])} | {r['k_fitted_on_bound']} | "
            f"{_rgb(r['fitted_ambient_over_room'], 1)} | {_f(r['k_free'], 1)} | "
            f"{_rgb(r['free_ambient_over_room'], 1)} |"
        )
    lines += [
        "",
        "RMS Luv loss of the fit (how little the flash photo says about k) and, with k "
        "free, the k that each photo of the skin pixels gives:",
        "",
        "| capture | loss at truth's k | at k fitted | at k free | photograph | photograph, "
        "no fall-off | photograph over the texture | model's photo, textured | model's photo, "
        "uniform skin |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        loss, ab = r["loss_luv"], r["absorbed"]
        lines.append(
            f"| {r['capture']} | {_f(loss['k_truth'], 3)} | {_f(loss['k_fitted'], 3)} | "
            f"{_f(loss['k_free'], 3)} | {_f(ab['photograph']['k'], 1)} | "
            f"{_f(ab['photograph_no_falloff']['k'], 1)} | "
            f"{_f(ab['photograph_over_texture']['k'], 1)} | "
            f"{_f(ab['model_photo_textured']['k'], 1)} | "
            f"{_f(ab['model_photo_uniform_skin']['k'])} |"
        )
    lines += [
        "",
        "The texture stands for the base colour: the photograph over it, over the flash's "
        "Lambert and Burley factors and the room's light, in three n.l bands between 0.55 and "
        "0.85, relative to their median: "
        + "; ".join(f"{r['capture']} {_rgb(r['texture_flatness'], 3)}" for r in rows)
        + ".",
        "",
        "Irradiance beyond the model's flash (photograph over the texture), over the room's "
        "(pi times its radiance), median, by the skin's ambient occlusion (n.l < 0.9, away "
        "from the highlight); the room alone gives the occlusion's share, about 1:",
        "",
        "| capture | " + " | ".join(f"AO {b[0]:g}-{b[1]:g}" for b in AO_BANDS) + " |",
        "|---|" + "---|" * len(AO_BANDS),
    ]
    for r in rows:
        cells = [
            f"{_rgb(b['irradiance_over_room'], 1)} ({b['pixels']} px)"
            for b in r["lacking_by_occlusion"]
        ]
        lines.append(f"| {r['capture']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Mean skin PSNR (dB) relit with k at the truth's, at 1 (the probe as read) and fitted:",
        "",
        "| capture | sweep, truth's k | sweep, k = 1 | sweep, k fitted | validation, truth's k "
        "| validation, k = 1 | validation, k fitted |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ps = r["psnr"]
        lines.append(
            f"| {r['capture']} | {_f(ps['k_truth']['sweep'])} | {_f(ps['k_1']['sweep'])} | "
            f"{_f(ps['k_fitted']['sweep'])} | {_f(ps['k_truth']['validation'])} | "
            f"{_f(ps['k_1']['validation'])} | {_f(ps['k_fitted']['validation'])} |"
        )
    m = result["machine"]
    lines += ["", f"Measured at {m['commit']} on {m['date']} ({result['adapter']})."]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "benches" / "results")
    p.add_argument("--captures", default=",".join(ROOM_RADIANCE))
    args = p.parse_args()
    if not (DATA / "james_flash").is_dir():
        p.error(f"no development captures at {DATA} (set FACERELIGHT_SHARED_DATA)")
    rows = []
    adapter = "unknown"
    for name in args.captures.split(","):
        size = Camera.load(DATA / name / "camera.json").size
        renderer = Renderer(size=size, target="rgba16f")
        adapter = renderer.adapter.get("name", "unknown")
        rows.append(capture(name, renderer))
        r = rows[-1]
        print(
            f"{name}: probe/room {_rgb(r['probe_over_room'])}, truth's k {r['k_truth']:.2f}, "
            f"k fitted {r['k_fitted']:.2f} ({r['k_fitted_on_bound']}), free {r['k_free']:.1f}",
            flush=True,
        )
    result = {
        "machine": machine(),
        "adapter": adapter,
        "ambient_bounds": list(AMBIENT_BOUNDS),
        "captures": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ambient.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    (args.out / "ambient.md").write_text(markdown(result))
    print(f"wrote {args.out}/ambient.json and ambient.md")


if __name__ == "__main__":
    main()
