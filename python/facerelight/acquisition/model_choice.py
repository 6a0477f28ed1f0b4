"""Choosing, per capture, between the paper's Phong model and the microfacet
model (GGX + Smith + Schlick specular, Burley diffuse), and fitting the
microfacet model's roughness.

Both models have the same free parameters in number: skin colour (3), the
specular intensity i_s, the ambient scale k and one lobe-shape parameter
(Phong's exponent s from relation (3), the microfacet roughness alpha fitted
here). So neither wins a comparison on held-out pixels by having more
freedom: the rule compares the two on skin pixels that neither fit saw.

The rule (:func:`choose_model`): the skin pixels the fit uses are split into
16-pixel blocks in a checkerboard. The roughness is searched on all of them
(as Phong's exponent comes from the reflectance map of all of them); each
model's linear parameters (skin, i_s, k) are fitted on the "black" blocks,
and its render is compared with the photo on the "white" ones, block by
block: the Luv distance of the block's mean colours (block means, because
the texture both models leave to the detail texture would otherwise drown
the difference between their shading, and because neighbouring pixels'
errors are correlated). The per-block difference (Phong minus microfacet)
gives a mean and a standard error over blocks. Phong, the paper's model,
is kept where the photo does not constrain the microfacet lobe (its
roughness at an end of ROUGHNESS_RANGE) or where Phong fits the held-out
blocks better by at least ``MIN_Z`` standard errors; otherwise the
microfacet model is kept.

Why the burden is on Phong: under a near-coaxial flash, v.h is 1 and the
highlight is seen only near normal incidence, so the flash photo hardly
tells the two lobes apart (on the sample their held-out losses differ by
0.2 %, well within the noise), yet they extrapolate very differently to
lights far from the flash, where only the microfacet model follows skin's
Fresnel reflectance and reciprocity. With the same number of parameters,
the physically grounded model is the one to keep unless the photo shows
it wrong. Nothing in the rule depends on the face, the skin tone, the pose
or the flash's position and colour: it asks only what the photo itself
shows, on pixels the linear parameters were not fitted to.

The fits used by the rule and the roughness search are fast Gauss-Newton
fits of the same Luv loss as :func:`facerelight.fit.fit_skin` (the render is
linear in skin colour, i_s and k, so a few damped Gauss-Newton steps with the
analytic Luv Jacobian converge), on evenly spread subsets of the pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..colour import linear_to_luv
from .fit import FitSamples, _even_subset, _luv_vjp, phong_terms
from .shading import SKIN_F0, ShadingModel, light_factors

__all__ = [
    "MIN_Z",
    "ROUGHNESS_RANGE",
    "AMBIENT_BOUNDS",
    "ModelChoice",
    "RoughnessFit",
    "fit_roughness",
    "choose_model",
    "microfacet_terms",
]

# Phong is kept where its held-out loss is lower than the microfacet model's
# by this many standard errors (over blocks).
MIN_Z = 3.0
# The roughness alpha is searched in this range (log scale); an optimum at
# either end means the photo does not constrain the lobe.
ROUGHNESS_RANGE = (0.02, 0.9)
# The ambient is the probe's measurement (section 4.1) times k, kept within
# this factor of it whatever the model. k stands for what the probe cannot
# resolve (the ball's reflectance, the probe photograph's exposure against
# the flash's light; what it can resolve is ProbeAnalysis.ambient_uncertainty,
# a few per cent), and the flash photo does not pin it down: the Luv loss is
# nearly flat in k, and the skin's texture, which follows the face's relief,
# and the light the model lacks (bounced between the cheeks, the nose and
# the eyes) tilt it towards ever more ambient, so the fit ends on the upper
# bound (reported as acquisition.fit.ambient_scale_on_bound; docs/method.md).
# A larger factor would let the ambient absorb them, lifting every shadow of
# every relit image.
AMBIENT_BOUNDS = (0.8, 1.25)
# Pixels per half for the rule and for the roughness search.
_RULE_PIXELS = 6144
_SEARCH_PIXELS = 8192
_BLOCK = 16
_GN_ITERATIONS = 12
_GOLDEN_STEPS = 9


def microfacet_terms(model: ShadingModel) -> Any:
    """The flash factors of ``model`` for :func:`facerelight.fit.fit_skin`'s ``terms``."""

    def terms(s: FitSamples) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return light_factors(
            model,
            s.normals,
            s.positions,
            s.camera_centre,
            s.light_position,
            None,
            s.attenuation_distance,
        )

    return terms


@dataclass
class _Fitted:
    theta: NDArray[np.float64]
    loss: float  # mean squared Luv distance per pixel
    iterations: int = 0


def _gauss_newton(
    samples: FitSamples,
    diffuse: NDArray[np.float64],
    specular: NDArray[np.float64],
    k_bounds: tuple[float, float],
    clip_level: float | None = None,
    start: NDArray[np.float64] | None = None,
) -> _Fitted:
    """Skin RGB, i_s and k minimising the Luv loss, by damped Gauss-Newton in
    the box (skin, i_s in [0, 2] as FitBounds, k in k_bounds): a parameter on a
    bound that the loss's gradient pushes outwards is held there and the step
    solved for the others (a projected step would spoil theirs: each was
    solved as if it moved too), and the step is clipped to the box.

    With ``clip_level``, a photo channel at or above it is censored: it says
    only that the true value is at least the clipped one, so a render above
    it costs nothing there (the render is taken as the photo's value)."""
    c = samples.light_rgb
    amb = samples.ambient_rgb
    bd = c[None, :] * diffuse[:, None]
    bs = c[None, :] * specular[:, None]
    target = linear_to_luv(samples.photo)
    n = samples.count
    lower = np.array([0.0, 0.0, 0.0, 0.0, k_bounds[0]])
    upper = np.array([2.0, 2.0, 2.0, 2.0, k_bounds[1]])
    # Start: linear least squares in RGB with k at its bound nearest 1.
    k0 = float(np.clip(1.0, *k_bounds))
    design = np.zeros((3 * n, 4))
    for ch in range(3):
        rows = slice(ch * n, (ch + 1) * n)
        design[rows, ch] = k0 * amb[ch] + bd[:, ch]
        design[rows, 3] = bs[:, ch]
    if start is None:
        sol = np.linalg.lstsq(design, samples.photo.T.reshape(-1), rcond=None)[0]
        theta = np.clip(np.concatenate([sol, [k0]]), lower, upper)
        theta[:3] = np.maximum(theta[:3], 1e-3)
    else:
        theta = np.clip(np.asarray(start, dtype=np.float64), lower, upper)
    eye3 = np.eye(3)

    clipped = (
        samples.photo >= clip_level
        if clip_level is not None
        else np.zeros(samples.photo.shape, dtype=bool)
    )

    def render(t: NDArray[np.float64]) -> NDArray[np.float64]:
        r = t[:3] * (t[4] * amb + bd) + t[3] * bs
        return np.where(clipped & (r > samples.photo), samples.photo, r)

    def loss_of(t: NDArray[np.float64]) -> float:
        d = linear_to_luv(render(t)) - target
        return float(np.einsum("ij,ij->", d, d)) / n

    loss = loss_of(theta)
    damping = 1e-3
    free_k = k_bounds[1] > k_bounds[0] * (1.0 + 1e-6) and np.any(amb > 0.0)
    iterations = 0
    for _ in range(_GN_ITERATIONS):
        iterations += 1
        rgb = np.maximum(render(theta), 1e-9)
        resid = linear_to_luv(rgb) - target
        # Rows of the Luv Jacobian per pixel: J[m] = J^T e_m.
        jl = np.stack([_luv_vjp(rgb, np.broadcast_to(eye3[m], rgb.shape)) for m in range(3)], 1)
        # d rgb / d theta per pixel: (N, 3, 5).
        jr = np.zeros((n, 3, 5))
        for ch in range(3):
            jr[:, ch, ch] = theta[4] * amb[ch] + bd[:, ch]
        jr[:, :, 3] = bs
        jr[:, :, 4] = theta[:3] * amb
        raw = theta[:3] * (theta[4] * amb + bd) + theta[3] * bs
        jr[clipped & (raw > samples.photo)] = 0.0
        jac = np.einsum("nab,nbp->nap", jl, jr).reshape(-1, 5)
        if not free_k:
            jac[:, 4] = 0.0
        grad = jac.T @ resid.reshape(-1)
        held = ((theta <= lower) & (grad > 0.0)) | ((theta >= upper) & (grad < 0.0))
        jac[:, held] = 0.0
        jtj = jac.T @ jac
        jtr = jac.T @ resid.reshape(-1)
        improved = False
        for _ in range(8):
            step = np.linalg.solve(
                jtj + damping * np.diag(np.diag(jtj) + 1e-12) + 1e-12 * np.eye(5), jtr
            )
            cand = np.clip(theta - step, lower, upper)
            cand_loss = loss_of(cand)
            if cand_loss <= loss:
                converged = loss - cand_loss < 1e-9 * max(loss, 1.0)
                theta, loss = cand, cand_loss
                damping = max(damping / 3.0, 1e-7)
                improved = True
                break
            damping *= 10.0
        if not improved or converged:
            break
    return _Fitted(theta, loss, iterations)


def _phong_factors(samples: FitSamples, shininess: float) -> tuple[Any, Any]:
    return phong_terms(samples, shininess)


@dataclass(frozen=True)
class RoughnessFit:
    """The roughness alpha found, whether it is inside ROUGHNESS_RANGE (False:
    at an end, the photo does not constrain the lobe), and the Gauss-Newton fit
    at alpha on the search's pixels: parameters (skin r, g, b, i_s, k), mean
    squared Luv loss, pixel count."""

    alpha: float
    inside: bool
    theta: NDArray[np.float64]
    loss: float
    pixels: int
    iterations: int


def fit_roughness(
    samples: FitSamples,
    diffuse_model: str = "burley",
    f0: float = SKIN_F0,
    k_bounds: tuple[float, float] = AMBIENT_BOUNDS,
    clip_level: float | None = None,
) -> RoughnessFit:
    """The GGX roughness alpha minimising the flash photo's Luv loss: golden
    section on log alpha over ROUGHNESS_RANGE, each trial a Gauss-Newton fit of
    skin, i_s and k on _SEARCH_PIXELS evenly spread pixels (fewer pixels make
    the estimate wander by +-10 %: the loss is flat in alpha)."""
    sub = samples.subset(_even_subset(samples.count, _SEARCH_PIXELS))

    def trial(log_alpha: float) -> _Fitted:
        model = ShadingModel("ggx", diffuse_model, roughness=math.exp(log_alpha), f0=f0)
        fd, fs = microfacet_terms(model)(sub)
        return _gauss_newton(sub, fd, fs, k_bounds, clip_level)

    a, b = math.log(ROUGHNESS_RANGE[0]), math.log(ROUGHNESS_RANGE[1])
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = b - ratio * (b - a), a + ratio * (b - a)
    t1, t2 = trial(x1), trial(x2)
    iterations = t1.iterations + t2.iterations
    for _ in range(_GOLDEN_STEPS):
        if t1.loss < t2.loss:
            b, x2, t2 = x2, x1, t1
            x1 = b - ratio * (b - a)
            t1 = trial(x1)
            iterations += t1.iterations
        else:
            a, x1, t1 = x1, x2, t2
            x2 = a + ratio * (b - a)
            t2 = trial(x2)
            iterations += t2.iterations
    best_x, best = (x1, t1) if t1.loss < t2.loss else (x2, t2)
    alpha = math.exp(best_x)
    span = math.log(ROUGHNESS_RANGE[1]) - math.log(ROUGHNESS_RANGE[0])
    margin = min(best_x - math.log(ROUGHNESS_RANGE[0]), math.log(ROUGHNESS_RANGE[1]) - best_x)
    return RoughnessFit(alpha, margin > 0.02 * span, best.theta, best.loss, sub.count, iterations)


@dataclass(frozen=True)
class ModelChoice:
    """The chosen model and the evidence: each model's held-out mean squared
    Luv loss, the per-block difference's mean and z, the roughness found."""

    model: ShadingModel
    evidence: dict[str, Any] = field(default_factory=dict)
    roughness_fit: RoughnessFit | None = None

    @property
    def name(self) -> str:
        return self.model.specular


def _block_ids(pixels: NDArray[np.intp], width: int) -> NDArray[np.intp]:
    y, x = np.divmod(pixels, width)
    return (y // _BLOCK) * (width // _BLOCK + 1) + (x // _BLOCK)


def choose_model(
    samples: FitSamples,
    pixel_index: NDArray[np.intp],
    image_width: int,
    shininess: float,
    diffuse_model: str = "burley",
    f0: float = SKIN_F0,
    k_bounds: tuple[float, float] = AMBIENT_BOUNDS,
) -> ModelChoice:
    """The rule of the module notes. ``pixel_index`` gives each sample's flat
    index in the photo (row * image_width + column), for the blocks."""
    y, x = np.divmod(np.asarray(pixel_index), image_width)
    black = ((y // _BLOCK) + (x // _BLOCK)) % 2 == 0
    train_all = samples.subset(np.flatnonzero(black))
    test_idx = np.flatnonzero(~black)
    train = train_all.subset(_even_subset(train_all.count, _RULE_PIXELS))

    # The lobe's shape parameter sees every pixel, as Phong's exponent does
    # (relation (3) on the reflectance map of all of them); the linear
    # parameters are fitted on the training blocks only.
    rough = fit_roughness(samples, diffuse_model, f0, k_bounds)
    alpha, inside = rough.alpha, rough.inside
    new_model = ShadingModel("ggx", diffuse_model, shininess=shininess, roughness=alpha, f0=f0)

    test_full = samples.subset(test_idx)
    blocks = _block_ids(np.asarray(pixel_index)[test_idx], image_width)
    _, inverse = np.unique(blocks, return_inverse=True)
    counts = np.bincount(inverse).astype(np.float64)
    n_blocks = counts.size

    def block_means(rgb: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([np.bincount(inverse, rgb[:, ch]) / counts for ch in range(3)], 1)

    photo_luv = linear_to_luv(block_means(test_full.photo))

    def held_out(factors: Any) -> NDArray[np.float64]:
        fd, fs = factors(train)
        fitted = _gauss_newton(train, fd, fs, k_bounds)
        fd, fs = factors(test_full)
        t = fitted.theta
        c = test_full.light_rgb
        rgb = t[:3] * (t[4] * test_full.ambient_rgb + c * fd[:, None]) + t[3] * c * fs[:, None]
        d = linear_to_luv(block_means(rgb)) - photo_luv
        return np.einsum("ij,ij->i", d, d)

    e_phong = held_out(lambda s: _phong_factors(s, shininess))
    e_new = held_out(microfacet_terms(new_model))
    diff = e_phong - e_new
    mean = float(diff.mean())
    se = float(diff.std(ddof=1) / math.sqrt(n_blocks)) if n_blocks > 1 else math.inf
    z = mean / se if se > 0.0 else 0.0
    phong_loss, new_loss = float(e_phong.mean()), float(e_new.mean())
    gain = (phong_loss - new_loss) / phong_loss if phong_loss > 0.0 else 0.0
    # Phong is kept where the photo does not constrain the lobe, or where it
    # fits the held-out blocks better by MIN_Z standard errors.
    keep_new = inside and z > -MIN_Z
    evidence = {
        "rule": f"ggx unless its roughness is at an end of {list(ROUGHNESS_RANGE)} or Phong's "
        f"held-out Luv MSE (means over {_BLOCK}-pixel blocks) is lower by {MIN_Z} standard errors",
        "heldout_mse_luv": {"phong": phong_loss, "ggx": new_loss},
        "gain": gain,
        "z": z,
        "blocks": n_blocks,
        "roughness": alpha,
        "roughness_inside": inside,
        "chosen": "ggx" if keep_new else "phong",
    }
    chosen = new_model if keep_new else ShadingModel("phong", "lambert", shininess=shininess)
    return ModelChoice(chosen, evidence, rough)
