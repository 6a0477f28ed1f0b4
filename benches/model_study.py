"""Which skin model relights best far from the flash: a numpy study.

Reads the engine-side inputs cached by ``benches/model_study_cache.py`` (the
default acquisition, the G-buffer in the photo's pose, each light's shadow
visibility, the library's relit images) and, per variant, fits the model to
the flash photo, forms the detail image photo / model(flash) in image space
(the relit photos share the flash photo's camera), relights it under the
sweep and validation lights (detail x model(light), shadows from the cache,
no eye highlights) and scores the skin as ``benches/light_sweep.py`` does.

    python benches/model_study.py /tmp/model_study.npz [--check] [--variants NAME ...]
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from facerelight.acquisition.fit import FitBounds, FitSamples, fit_skin
from facerelight.acquisition.pipeline import (
    _DETAIL_CLIP_MARGIN,
    _DETAIL_CLIP_PERCENTILE,
    _DETAIL_MAX,
    _fill_holes,
)
from facerelight.acquisition.shading import SKIN_F0, ShadingModel, light_factors
from facerelight.evaluate import evaluate_images

CLIPPED = 0.98


@dataclass(frozen=True)
class Variant:
    name: str
    specular: str = "phong"
    diffuse: str = "lambert"
    ambient: tuple[float, float] = (0.0, 4.0)  # k bounds (relative to the probe)
    refit: bool = False  # refit skin and i_s at the final k
    roughness: float | None = None  # None: fitted
    use_saturated: bool = False
    f0: float = SKIN_F0


VARIANTS = {
    v.name: v
    for v in [
        Variant("phong_fit"),
        Variant("phong_probe", ambient=(1.0, 1.0 + 1e-9)),
        Variant("phong_bounded", ambient=(0.8, 1.25)),
        Variant("phong_bounded_refit", ambient=(0.8, 1.25), refit=True),
        Variant("phong_probe_refit", ambient=(1.0, 1.0 + 1e-9), refit=True),
        Variant("ggx_fit", "ggx"),
        Variant("ggx_probe", "ggx", ambient=(1.0, 1.0 + 1e-9)),
        Variant("ggx_bounded", "ggx", ambient=(0.8, 1.25)),
        Variant("ggx_bounded_refit", "ggx", ambient=(0.8, 1.25), refit=True),
        Variant("burley_fit", "ggx", "burley"),
        Variant("burley_probe", "ggx", "burley", ambient=(1.0, 1.0 + 1e-9)),
        Variant("burley_bounded", "ggx", "burley", ambient=(0.8, 1.25)),
        Variant("burley_bounded_refit", "ggx", "burley", ambient=(0.8, 1.25), refit=True),
        Variant("burley_probe_refit", "ggx", "burley", ambient=(1.0, 1.0 + 1e-9), refit=True),
    ]
}


class Study:
    def __init__(self, cache: dict[str, Any]) -> None:
        self.c = cache
        cov = cache["coverage"]
        self.cov = cov
        self.skin = cache["skin"] & cov
        self.photo = cache["photo"].astype(np.float64)
        self.sat = self.photo.max(axis=2) >= CLIPPED
        self.N = cache["normal"][cov].astype(np.float64)
        self.P = cache["position"][cov].astype(np.float64)
        self.eye = np.asarray(cache["camera_centre"], np.float64)
        self.d0 = float(cache["attenuation_distance"])
        self.flash = (
            np.asarray(cache["flash_position"]),
            None,
            np.asarray(cache["flash_rgb"]),
            self.d0,
        )

    def model(self, v: Variant, s: float, roughness: float) -> ShadingModel:
        return ShadingModel(v.specular, v.diffuse, s, roughness, v.f0)

    def factors(self, m: ShadingModel, light: Any, vis: Any = None) -> tuple[Any, Any]:
        pos, direction, _rgb, d0 = light
        fd, fs = light_factors(m, self.N, self.P, self.eye, pos, direction, d0)
        if vis is not None:
            fd, fs = fd * vis, fs * vis
        return fd, fs

    def samples(self, mask: Any) -> FitSamples:
        c = self.c
        return FitSamples(
            normals=c["normal"][mask].astype(np.float64),
            positions=c["position"][mask].astype(np.float64),
            photo=self.photo[mask],
            camera_centre=self.eye,
            light_position=np.asarray(c["flash_position"]),
            light_rgb=np.asarray(c["flash_rgb"]),
            ambient_rgb=np.asarray(c["ambient_probe"]),
            attenuation_distance=self.d0,
        )

    def fit(self, v: Variant, mask: Any, s: float, roughness: float, coarse: bool = False):
        m = self.model(v, s, roughness)
        terms = None
        if v.specular != "phong":

            def terms(fs: FitSamples) -> tuple[Any, Any]:
                return light_factors(
                    m,
                    fs.normals,
                    fs.positions,
                    fs.camera_centre,
                    fs.light_position,
                    None,
                    fs.attenuation_distance,
                )

        kw = dict(max_pixels=8192) if coarse else {}
        samples = self.samples(mask)
        r = fit_skin(samples, s, bounds=FitBounds(ambient_scale=v.ambient), terms=terms, **kw)
        if v.refit:
            k = r.ambient_scale
            r = fit_skin(
                samples,
                s,
                start=r.parameters,
                bounds=FitBounds(ambient_scale=(k, k + 1e-9)),
                terms=terms,
                **kw,
            )
        return r

    def fit_roughness(self, v: Variant, mask: Any, s: float) -> float:
        """Golden-section search of alpha on log scale, coarse fits."""
        lo, hi = math.log(0.02), math.log(0.9)
        g = (math.sqrt(5) - 1) / 2
        f = lambda x: self.fit(v, mask, s, math.exp(x), coarse=True).loss  # noqa: E731
        a, b = lo, hi
        x1, x2 = b - g * (b - a), a + g * (b - a)
        f1, f2 = f(x1), f(x2)
        for _ in range(12):
            if f1 < f2:
                b, x2, f2 = x2, x1, f1
                x1 = b - g * (b - a)
                f1 = f(x1)
            else:
                a, x1, f1 = x1, x2, f2
                x2 = a + g * (b - a)
                f2 = f(x2)
        return math.exp((a + b) / 2)

    def detail(self, ref_img: Any) -> Any:
        img = self.photo
        detail = np.ones_like(img)
        detail[self.cov] = img[self.cov] / np.maximum(ref_img[self.cov], 1e-4)
        detail = _fill_holes(detail.astype(np.float32), self.cov & self.sat).astype(np.float64)
        cap = float(np.percentile(detail[self.cov], _DETAIL_CLIP_PERCENTILE)) * _DETAIL_CLIP_MARGIN
        return np.minimum(np.maximum(detail, 0.0), min(cap, _DETAIL_MAX))

    def render(
        self, m: ShadingModel, skin: Any, i_s: float, ambient: Any, lights: list, vis: list | None
    ) -> Any:
        out = np.zeros_like(self.photo)
        diff = np.zeros((len(self.N), 3)) + ambient
        spec = np.zeros((len(self.N), 3))
        for i, light in enumerate(lights):
            fd, fs = self.factors(m, light, None if vis is None else vis[i])
            diff += fd[:, None] * light[2]
            spec += fs[:, None] * light[2]
        out[self.cov] = skin * diff + i_s * spec
        return out

    def score(self, img: Any, ref: Any) -> float:
        return float(
            evaluate_images(img.astype(np.float32), ref, self.skin, self.cov)["skin"]["psnr"]
        )

    @staticmethod
    def lights_of(entry: dict) -> list:
        out = []
        for L in entry["lights"]:
            out.append(
                (
                    None if L.position is None else np.asarray(L.position),
                    None
                    if L.direction is None or L.position is not None
                    else np.asarray(L.direction),
                    L.intensity,
                    L.attenuation_distance if L.position is not None else 0.0,
                )
            )
        return out

    def ambient_of(self, entry: dict, scene_ambient: Any) -> Any:
        a = entry["ambient"]
        base = scene_ambient if a is ... else (np.zeros(3) if a is None else np.asarray(a))
        for L in entry["lights"]:
            base = base + np.asarray(L.ambient)
        return base

    def evaluate(
        self, m: ShadingModel, skin: Any, i_s: float, k: float, detail: Any = None
    ) -> dict:
        ambient = k * np.asarray(self.c["ambient_probe"])
        flash_img = self.render(m, skin, i_s, ambient, [self.flash], None)
        if detail is None:
            detail = self.detail(flash_img)
        rows = {}
        for e in self.c["entries"]:
            vis = [vv[self.cov].astype(np.float64) for vv in e["vis"]]
            img = detail * self.render(
                m, skin, i_s, self.ambient_of(e, ambient), self.lights_of(e), vis
            )
            rows[e["name"]] = self.score(img, e["ref"])
        self_img = detail * flash_img
        unclipped = self.skin & ~self.sat
        rows["flash_self_unclipped"] = float(
            evaluate_images(
                self_img.astype(np.float32), self.photo.astype(np.float32), unclipped, self.cov
            )["skin"]["psnr"]
        )
        return rows

    def summarise(self, rows: dict) -> dict:
        sweep = [rows[e["name"]] for e in self.c["entries"] if e["set"] == "sweep"]
        val = [rows[e["name"]] for e in self.c["entries"] if e["set"] == "validation"]
        return {"sweep_mean": float(np.mean(sweep)), "validation": val}


def holdout_masks(skin: Any) -> tuple[Any, Any]:
    """Two halves of the skin: 16-pixel blocks in a checkerboard."""
    h, w = skin.shape
    yy, xx = np.mgrid[0:h, 0:w]
    board = ((yy // 16) + (xx // 16)) % 2 == 0
    return skin & board, skin & ~board


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("cache", type=Path)
    p.add_argument("--check", action="store_true")
    p.add_argument("--variants", nargs="*", default=list(VARIANTS))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--roughness", type=float, default=None)
    p.add_argument(
        "--acquire",
        choices=("phong", "ggx", "auto"),
        default=None,
        help="score the library's acquisition with this specular_model (its own detail texture)",
    )
    args = p.parse_args()
    st = Study(pickle.loads(args.cache.read_bytes()))
    names = [e["name"] for e in st.c["entries"]]
    s = float(st.c["shininess"])
    if args.check:
        f = st.c["fit"]
        m = ShadingModel("phong", "lambert", s)
        lib = {e["name"]: st.score(e["lib"][..., :3], e["ref"]) for e in st.c["entries"]}
        same_detail = st.evaluate(
            m,
            np.array(f["skin_rgb"]),
            f["specular_intensity"],
            f["ambient_scale"],
            detail=st.c["detail"].astype(np.float64),
        )
        own = st.evaluate(m, np.array(f["skin_rgb"]), f["specular_intensity"], f["ambient_scale"])
        print(f"{'light':<14}{'library':>9}{'numpy(lib detail)':>19}{'numpy':>8}")
        for n in names:
            print(f"{n:<14}{lib[n]:9.2f}{same_detail[n]:19.2f}{own[n]:8.2f}")
        print("self", own["flash_self_unclipped"])
        return
    if args.acquire:
        from facerelight.acquisition.pipeline import AcquireOptions, acquire_sample

        t0 = time.perf_counter()
        a = acquire_sample(AcquireOptions(specular_model=args.acquire))
        f = a.report["fit"]
        rows = st.evaluate(
            a.face.shading,
            np.array(f["skin_rgb"]),
            f["specular_intensity"],
            f["ambient_scale"],
            detail=a.face.detail.astype(np.float64),
        )
        summ = st.summarise(rows)
        print(
            json.dumps(
                {
                    "model": str(a.face.shading),
                    "timings": a.timings,
                    "rows": rows,
                    **summ,
                    "shading": a.report["shading"],
                },
                indent=1,
                default=float,
            )
        )
        return
    fit_mask = st.skin & ~st.sat
    train, test = holdout_masks(fit_mask)
    results = {}
    for name in args.variants:
        v = VARIANTS[name]
        t0 = time.perf_counter()
        rough = args.roughness or v.roughness or 0.3
        if v.specular != "phong" and v.roughness is None and args.roughness is None:
            rough = st.fit_roughness(v, fit_mask, s)
        r = st.fit(v, fit_mask, s, rough)
        # Held-out loss: fit on one half, loss on the other.
        rt = st.fit(v, train, s, rough)
        m = st.model(v, s, rough)
        test_s = st.samples(test)
        from facerelight.acquisition.fit import _Problem

        terms = None
        if v.specular != "phong":

            def terms(fs: FitSamples, m: ShadingModel = m) -> Any:
                return light_factors(
                    m,
                    fs.normals,
                    fs.positions,
                    fs.camera_centre,
                    fs.light_position,
                    None,
                    fs.attenuation_distance,
                )

        held = math.sqrt(_Problem(test_s, s, terms).loss(rt.parameters))
        rows = st.evaluate(m, r.skin_rgb, r.specular_intensity, r.ambient_scale)
        summ = st.summarise(rows)
        results[name] = {
            "rows": rows,
            **summ,
            "roughness": rough,
            "k": r.ambient_scale,
            "skin": r.skin_rgb.tolist(),
            "i_s": r.specular_intensity,
            "loss": r.loss,
            "heldout": held,
            "seconds": time.perf_counter() - t0,
        }
        print(
            f"{name:<22} sweep {summ['sweep_mean']:5.2f} val "
            + " ".join(f"{x:5.2f}" for x in summ["validation"])
            + f" k {r.ambient_scale:4.2f} rough {rough:.3f} i_s {r.specular_intensity:.3f} "
            f"loss {r.loss:.3f} held {held:.3f} "
            f"self {rows['flash_self_unclipped']:.1f}  "
            + " ".join(f"{rows[n]:5.2f}" for n in names[:10]),
            flush=True,
        )
    if args.out:
        args.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
