"""How many lights an environment needs: ``--env-lights auto``.

An environment becomes a frame's few directional lights and a
spherical-harmonic ambient of the rest (:func:`facerelight.extract_env`).
Each light costs a shadow map and a lighting term every frame, so the frame
should carry no more lights than the picture needs. :func:`choose_env_lights`
renders, with the engine and the frame's own options, the face under a dense
reference of the same map — the whole map cut into
:data:`~facerelight.environment_lights.DENSE_LIGHTS` regions, each a
shadowed light, drawn in passes of 8 and summed on the linear float target
— and under 0, 1, 2 ... of the map's clustered lights with the harmonics
of the rest, and keeps the fewest whose frame is within
:data:`AUTO_ENV_PSNR_DB` of the reference; when no count is, the fewest
within :data:`AUTO_ENV_SLACK_DB` of the best count.

**The bound.** 40 dB PSNR on the face (sRGB values, peak 1) is an RMS
difference of 1 % of white, 2.5 steps of an 8-bit image. The relit face's
own error against a photograph is of the order of 30 dB (the skin model, the
flash photo's shading left in the texture, interreflection); errors that are
independent add in power, so an error 10 dB below it costs at most
10 log10(1.1) = 0.41 dB of the total. More lights than that buy less than
the model loses, whatever the map.

**The slack.** A map whose shadows come from everywhere (an overcast sky)
keeps some error against the reference with any 8 lights: the frame's
harmonics are shadowed only through the ambient occlusion. There the
choice is the fewest lights predicted within 0.5 dB of the best count's
prediction, a difference not seen side by side; a user who wants every
last tenth of a dB asks for 8, or for the dense frame itself
(``--env-lights 64``, eight passes). Both rules hold for any environment
and any face; the user can give other bounds or a fixed count.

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

__all__ = [
    "env_lighting",
    "AUTO_ENV_PSNR_DB",
    "AUTO_ENV_SLACK_DB",
    "PREDICTION_PIXELS",
    "EnvChoice",
    "choose_env_lights",
]

# The predicted error a frame's lights may leave against the dense reference.
AUTO_ENV_PSNR_DB = 40.0
# Where no count reaches it: how far below the best count's prediction the
# chosen one may be.
AUTO_ENV_SLACK_DB = 0.5
# The longer side of the frames the choice is predicted on.
PREDICTION_PIXELS = 128


@dataclass(frozen=True)
class EnvChoice:
    """The lights chosen for an environment: `lighting` (its `count`
    lights and the harmonics of the rest), the predicted PSNR against the
    dense reference of each count (`predicted_db`), the `bound_db` and the
    `slack_db` of the choice (see the module's notes), the prediction's
    frame size and its time."""

    lighting: EnvLighting
    count: int
    predicted_db: dict[int, float]
    bound_db: float
    slack_db: float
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
            f"the fewest predicted within {self.bound_db:.1f} dB PSNR of"
            if self.met_bound
            else f"no count reaches {self.bound_db:.1f} dB; the fewest within "
            f"{self.slack_db:.1f} dB of the best count's prediction against"
        )
        return (
            f"env lights: auto chose {self.count} ({why} a dense reference: the whole map "
            f"as {DENSE_LIGHTS} shadowed lights in {DENSE_LIGHTS // MAX_LIGHTS} passes, "
            f"rendered on the face at {w}x{h}; {self.seconds:.2f} s). "
            f"Lights -> predicted PSNR: {tried}."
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
    slack_db: float = AUTO_ENV_SLACK_DB,
    max_lights: int = MAX_LIGHTS,
    options: FrameOptions | None = None,
    camera: Any = None,
) -> EnvChoice:
    """The fewest of `env`'s lights (at most `max_lights`) whose frame of
    `face` is predicted within `bound_db` PSNR of the dense reference (or
    within `slack_db` of the best count's prediction when none is), drawn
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
    slack = check_number(slack_db, "slack_db")
    if not (np.isfinite(slack) and slack >= 0):
        raise InputError(f"slack_db: expected a finite number of dB >= 0, got {slack}")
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
    # Shadow maps of 4 texels a pixel, as the renderer's own rule (at least 256).
    r = Renderer(
        size=small.size,
        target="rgba16f",
        shadow_map_size=max(256, 1 << (4 * max(small.size) - 1).bit_length()),
    )

    def frame(lights: list[Any], ambient: Any) -> NDArray[np.float32]:
        return relight(
            face, lights, ambient=ambient, camera=small, renderer=r, options=opts
        ).astype(np.float32)

    reference = relight(
        face,
        env=env,
        env_lights=DENSE_LIGHTS,
        env_rotate_deg=rotate_deg,
        exposure_ev=exposure_ev,
        camera=small,
        renderer=r,
        options=opts,
    )
    mask = reference[..., 3] > 0.5

    most = extract_env(env, max_lights, rotate_deg, exposure_ev)
    available = len(most.lights)
    tried: list[tuple[int, float, EnvLighting]] = []
    for n in range(available + 1):
        lighting = most if n == available else extract_env(env, n, rotate_deg, exposure_ev)
        db = _face_psnr(frame(lighting.lights, lighting.ambient), reference, mask)
        tried.append((n, db, lighting))
    best_db = max(db for _, db, _ in tried)
    # The fewest within the bound, or within the slack of the best count
    # when no count reaches the bound.
    needed = min(bound, best_db - slack)
    count, _, chosen = next(t for t in tried if t[1] >= needed)
    return EnvChoice(
        lighting=chosen,
        count=count,
        predicted_db={n: db for n, db, _ in tried},
        bound_db=bound,
        slack_db=slack,
        size=small.size,
        seconds=time.perf_counter() - t0,
    )


def env_lighting(
    face: Any,
    env: Any,
    count: int | str,
    rotate_deg: float = 0.0,
    exposure_ev: float = 0.0,
    *,
    given: int = 0,
    options: FrameOptions | None = None,
    camera: Any = None,
    arg: str = "env_lights",
) -> tuple[EnvLighting, str]:
    """The lighting of a frame of `face` under `env` beside `given` other
    lights, and a line saying what was drawn: `count` lights ("auto": as
    :func:`choose_env_lights` picks, for `options` and `camera`), or beyond
    8 and without other lights the whole map as that many shadowed lights
    (``extract_env(dense=True)``, drawn in passes of 8). Errors name `arg`."""
    room = MAX_LIGHTS - given
    if count == "auto":
        choice = choose_env_lights(
            face, env, rotate_deg, exposure_ev, max_lights=room, options=options, camera=camera
        )
        return choice.lighting, choice.explain()
    if isinstance(count, bool) or not isinstance(count, int):
        raise InputError(f'{arg}: expected an integer or "auto", got {count!r}')
    dense = MAX_LIGHTS < count <= DENSE_LIGHTS and not given
    if not (dense or 0 <= count <= room):
        raise InputError(
            f"{arg}: expected 0..{room} ({MAX_LIGHTS} lights a frame, {given} given), or "
            f"{MAX_LIGHTS + 1}..{DENSE_LIGHTS} without other lights (drawn in passes of "
            f"{MAX_LIGHTS}), got {count}"
        )
    lighting = extract_env(env, count, rotate_deg, exposure_ev, dense=dense)
    note = f"env lights: {len(lighting.lights)} (asked for {count})"
    if dense:
        note += f", the whole map in {-(-len(lighting.lights) // MAX_LIGHTS)} passes"
    return lighting, note
