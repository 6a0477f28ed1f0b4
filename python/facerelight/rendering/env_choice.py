"""How many lights an environment needs: ``--env-lights auto``.

An environment becomes a frame's few directional lights and a
spherical-harmonic ambient of the rest (:func:`facerelight.extract_env`).
Each light costs a shadow map and a lighting term every frame, so the frame
should carry no more lights than the picture needs. :func:`choose_env_lights`
renders, with the engine and the frame's own options, the face under a dense
reference of the same map — every region of the median cut a light of its
own (:data:`~facerelight.environment_lights.DENSE_LIGHTS`) and its harmonics,
drawn in several frames and summed, which the engine's linear float target
allows — and under 0, 1, 2 ... of the map's clustered lights, and keeps the
fewest whose frame is within :data:`AUTO_ENV_PSNR_DB` of the reference.

**The bound.** 40 dB PSNR on the face (sRGB values, peak 1) is an RMS
difference of 1 % of white, 2.5 steps of an 8-bit image. The relit face's
own error against a photograph is of the order of 30 dB (the skin model, the
flash photo's shading left in the texture, interreflection); errors that are
independent add in power, so an error 10 dB below it costs at most
10 log10(1.1) = 0.41 dB of the total. More lights than that buy less than
the model loses, whatever the map: the rule holds for any environment and
any face, and the user can ask for another bound or a fixed count.

**The prediction** is made at a reduced size (:data:`PREDICTION_PIXELS` on
the longer side): the light-count error is a difference of smooth shading
and shadow positions, which a smaller frame samples well enough to rank the
counts; it is a prediction, and `explain` says it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._checks import check_instance, check_number
from ..colour import linear_to_srgb
from ..environment_lights import DENSE_LIGHTS, EnvLighting, _env_array, extract_env
from ..errors import InputError
from ..lights import MAX_LIGHTS
from .options import FrameOptions

__all__ = ["AUTO_ENV_PSNR_DB", "PREDICTION_PIXELS", "EnvChoice", "choose_env_lights"]

# The predicted error a frame's lights may leave against the dense reference.
AUTO_ENV_PSNR_DB = 40.0
# The longer side of the frames the choice is predicted on.
PREDICTION_PIXELS = 160


@dataclass(frozen=True)
class EnvChoice:
    """The lights chosen for an environment: `lighting` (its `count`
    lights and the harmonics of the rest), the predicted PSNR against the
    dense reference of each count tried (`predicted_db`, in the order
    tried), the `bound_db` it met (or the best count when none did), the
    reference's light count, the prediction's frame size and its time."""

    lighting: EnvLighting
    count: int
    predicted_db: dict[int, float]
    bound_db: float
    reference_lights: int
    size: tuple[int, int]
    seconds: float

    @property
    def met_bound(self) -> bool:
        return self.predicted_db[self.count] >= self.bound_db

    def explain(self) -> str:
        """The choice and why, in one paragraph (``render --explain``)."""
        tried = ", ".join(f"{n}: {db:.1f} dB" for n, db in self.predicted_db.items())
        w, h = self.size
        why = (
            f"the fewest within {self.bound_db:.1f} dB PSNR of"
            if self.met_bound
            else f"none within {self.bound_db:.1f} dB of; the closest to"
        )
        return (
            f"env lights: auto chose {self.count} ({why} a dense reference: "
            f"{self.reference_lights} lights + SH, predicted on the face at {w}x{h} in "
            f"{self.seconds:.2f} s). Lights -> predicted PSNR: {tried}."
        )


def _face_psnr(a: NDArray[Any], b: NDArray[Any], mask: NDArray[np.bool_]) -> float:
    if not mask.any():
        return float("inf")
    pa = linear_to_srgb(np.clip(a[..., :3][mask], 0.0, 1.0))
    pb = linear_to_srgb(np.clip(b[..., :3][mask], 0.0, 1.0))
    mse = float(np.mean((pa.astype(np.float64) - pb) ** 2))
    return float("inf") if mse == 0.0 else 10.0 * float(np.log10(1.0 / mse))


def choose_env_lights(
    face: Any,
    env: Any,
    rotate_deg: float = 0.0,
    exposure_ev: float = 0.0,
    *,
    bound_db: float = AUTO_ENV_PSNR_DB,
    max_lights: int = MAX_LIGHTS,
    options: FrameOptions | None = None,
    camera: Any = None,
) -> EnvChoice:
    """The fewest of `env`'s lights (at most `max_lights`) whose frame of
    `face` is predicted within `bound_db` PSNR of the dense reference, drawn
    with `options` (the library's defaults when None; eye highlights off:
    the skin is what is compared) from `camera` (the face's when None).
    See the module's notes."""
    from ..io.asset import RelightableFace
    from .relight import relight
    from .renderer import Renderer

    check_instance(face, "face", RelightableFace)
    bound = check_number(bound_db, "bound_db")
    if not np.isfinite(bound):
        raise InputError(f"bound_db: expected a finite PSNR in dB, got {bound}")
    if isinstance(max_lights, bool) or not isinstance(max_lights, int):
        raise InputError(f"max_lights: expected an integer 0..{MAX_LIGHTS}, got {max_lights!r}")
    if not 0 <= max_lights <= MAX_LIGHTS:
        raise InputError(f"max_lights: expected 0..{MAX_LIGHTS}, got {max_lights}")
    t0 = time.perf_counter()
    env = _env_array(env)  # read once for every extraction below
    cam = camera if camera is not None else face.camera
    scale = min(1.0, PREDICTION_PIXELS / max(cam.size))
    small = cam.resized(max(1, round(cam.size[0] * scale)), max(1, round(cam.size[1] * scale)))
    opts = replace(options if options is not None else FrameOptions(), eyes=False)
    r = Renderer(size=small.size, target="rgba16f")

    def frame(lights: list[Any], ambient: Any) -> NDArray[np.float32]:
        return relight(
            face, lights, ambient=ambient, camera=small, renderer=r, options=opts
        ).astype(np.float32)

    dense = extract_env(env, DENSE_LIGHTS, rotate_deg, exposure_ev, dense=True)
    reference = frame([], dense.ambient)
    for i in range(0, len(dense.lights), MAX_LIGHTS):
        reference[..., :3] += frame(dense.lights[i : i + MAX_LIGHTS], None)[..., :3]
    mask = reference[..., 3] > 0.5

    available = len(extract_env(env, max_lights, rotate_deg, exposure_ev).lights)
    predicted: dict[int, float] = {}
    best: tuple[float, int, EnvLighting] | None = None
    for n in range(available + 1):
        lighting = extract_env(env, n, rotate_deg, exposure_ev)
        db = _face_psnr(frame(lighting.lights, lighting.ambient), reference, mask)
        predicted[n] = db
        if best is None or db > best[0]:
            best = (db, n, lighting)
        if db >= bound:
            best = (db, n, lighting)
            break
    assert best is not None
    return EnvChoice(
        lighting=best[2],
        count=best[1],
        predicted_db=predicted,
        bound_db=bound,
        reference_lights=len(dense.lights),
        size=small.size,
        seconds=time.perf_counter() - t0,
    )
