"""The facerelight command line: build relightable faces from a flash capture and relight them."""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from .camera import MAX_IMAGE_SIDE
from .errors import FaceRelightError, InputError
from .lights import MAX_LIGHTS
from .rendering.bench import BENCH_OPTIONS
from .rendering.options import LIGHTING, MAX_DOUBLING_PASSES, MAX_PCF_RADIUS, SHADING, FrameOptions
from .rendering.renderer import DEFAULT_TARGET, DETAIL_FORMATS, TARGETS

__all__ = ["main"]


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _stage(stage: str, seconds: float, note: str) -> None:
    _say(f"  {stage:<16} {seconds:6.2f} s  {note}")


def _size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected WxH, got {text!r}") from e
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got {text!r}")
    if w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE:
        raise argparse.ArgumentTypeError(
            f"width and height must be at most {MAX_IMAGE_SIDE}, got {text!r}"
        )
    return w, h


# The argparse types below leave the flag out of their messages: argparse puts
# "argument --frames:" before them.


def _int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi] (no upper bound when hi is None)."""
    allowed = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {allowed}, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {allowed}, got {v}")
        return v

    parse.__name__ = "integer"  # what argparse calls the type in its messages
    return parse


def _float_in(lo: float, hi: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] (no upper bound when hi is None)."""
    allowed = f"a finite number >= {lo:g}" if hi is None else f"a number in [{lo:g}, {hi:g}]"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {allowed}, got {text!r}") from None
        if not math.isfinite(v) or v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {allowed}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def _env_count(text: str) -> str:
    from .environment_lights import DENSE_LIGHTS

    if text == "auto":
        return text
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n <= DENSE_LIGHTS:
        raise argparse.ArgumentTypeError(
            f"expected 0 to {MAX_LIGHTS}, up to {DENSE_LIGHTS} (passes of {MAX_LIGHTS}), "
            f"or auto, got {text!r}"
        )
    return str(n)


def _bounds(text: str) -> tuple[float, float]:
    """LO,HI: 0 <= LO <= HI, finite (argparse type)."""
    parts = text.split(",")
    try:
        lo, hi = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI (two numbers), got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise argparse.ArgumentTypeError(f"expected 0 <= LO <= HI, finite, got {text!r}")
    return lo, hi


def _rgb(text: str) -> tuple[float, float, float]:
    """``--flash-rgb R,G,B``: three finite non-negative numbers, not all zero."""
    try:
        rgb = tuple(float(v) for v in text.split(","))
    except ValueError:
        rgb = ()
    if len(rgb) != 3 or not all(math.isfinite(v) and v >= 0 for v in rgb) or max(rgb) <= 0:
        raise argparse.ArgumentTypeError(
            f"expected R,G,B, three finite non-negative numbers, not all zero, got {text!r}"
        )
    return rgb[0], rgb[1], rgb[2]


class _MaxPixels(argparse.Action):
    """``--max-pixels N``: the pixel budget of every image read (imageio.set_max_pixels)."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
        from .io._imagecheck import set_max_pixels

        try:
            set_max_pixels(values)
        except FaceRelightError as e:
            parser.error(f"argument --max-pixels: {e}")


def _add_max_pixels(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--max-pixels",
        action=_MaxPixels,
        metavar="N",
        help="refuse an image whose header declares more than N pixels, before decoding it "
        "(default 64 megapixels, or $FACERELIGHT_MAX_PIXELS)",
    )


def cmd_acquire(args: argparse.Namespace) -> int:
    import warnings
    from dataclasses import replace

    from .acquisition.pipeline import AcquireOptions, acquire
    from .acquisition.registration import RegistrationWarning
    from .io.outputs import ASSET, CLI_HINT, check_folder
    from .rendering.presets import preset

    inputs = (args.mesh, args.photo, args.camera, args.probe, args.mask, args.landmarks)
    check_folder(
        args.output, ASSET, "output", overwrite=args.overwrite, inputs=inputs, hint=CLI_HINT
    )
    options = preset(args.preset).acquire_options() if args.preset else AcquireOptions()
    if args.map_res is not None:
        options = replace(options, map_res_deg=args.map_res)
    if args.detail_reference is not None:
        options = replace(options, detail_reference=args.detail_reference)
    if args.specular_model is not None:
        options = replace(options, specular_model=args.specular_model)
    if args.ambient_bounds is not None:
        options = replace(options, ambient_bounds=args.ambient_bounds)
    _say("acquiring" + (f" (preset {args.preset})" if args.preset else ""))
    with warnings.catch_warnings():
        # Said below on one line, as the asset's report keeps it.
        warnings.simplefilter("ignore", RegistrationWarning)
        a = acquire(
            args.mesh,
            args.photo,
            args.camera,
            args.probe,
            mask=args.mask,
            landmarks=args.landmarks,
            options=options,
            progress=_stage,
            fallback_flash_rgb=args.flash_rgb,
        )
    if "warning" in a.report.get("registration", {}):
        _say(f"facerelight acquire: warning: {a.report['registration']['warning']}")
    out = a.face.save(args.output, a.figures, overwrite=args.overwrite)
    _say(f"  total            {a.timings['total']:6.2f} s")
    _say(f"wrote {out}")
    return 0


# The frame-option flags of render and bench, and the FrameOptions field each
# sets; a flag left out (None) keeps the base's value.
_OPTION_FLAGS = {
    "shadows": "shadows",
    "pcf": "pcf_radius",
    "eyes": "eyes",
    "lighting": "lighting",
    "shading": "shading",
    "cull_back_faces": "cull_back_faces",
    "reuse_lights": "reuse_lights",
    "paper_doubling": "paper_doubling",
    "soft_shadows": "soft_shadows",
}
# What a --preset of render fixes: these flags are not read with one.
_PRESET_FIELDS = ("lighting", "shadows", "pcf_radius")


def _frame_options(args: argparse.Namespace, base: Any = None) -> Any:
    """The FrameOptions of a command's flags over `base` (the library's
    defaults when None): the one place flags map onto frame options."""
    from .rendering.options import with_overrides

    preset = getattr(args, "preset", None)
    given = {
        field: getattr(args, flag)
        for flag, field in _OPTION_FLAGS.items()
        if getattr(args, flag, None) is not None and not (preset and field in _PRESET_FIELDS)
    }
    return with_overrides(base, given)


def _add_option_flags(
    parser: argparse.ArgumentParser, base: Any, eyes_flag: bool, sequence: bool = False
) -> None:
    """The frame-option flags (see _frame_options) of a command whose frames
    default to `base`: a flag turns an option that `base` has on off, and
    one it has off on. `eyes_flag`: whether --no-eyes is offered;
    `sequence`: the command draws many frames (--no-reuse is offered)."""
    if base.shadows:
        parser.add_argument(
            "--no-shadows",
            dest="shadows",
            action="store_const",
            const=False,
            help="no cast shadows",
        )
    else:
        parser.add_argument(
            "--shadows",
            dest="shadows",
            action="store_const",
            const=True,
            help="shadow maps for every light",
        )
    if eyes_flag:
        parser.add_argument(
            "--no-eyes", dest="eyes", action="store_const", const=False, help="no eye highlights"
        )
    parser.add_argument(
        "--pcf",
        type=_int_in(0, MAX_PCF_RADIUS),
        help=f"PCF radius in shadow-map texels, 0 to {MAX_PCF_RADIUS} (default {base.pcf_radius})",
    )
    parser.add_argument(
        "--lighting",
        choices=LIGHTING,
        help=f"where lighting is evaluated (default {base.lighting})",
    )
    parser.add_argument(
        "--shading",
        choices=SHADING,
        help="per-pixel lighting forward, deferred or as the planner picks "
        f"(default {base.shading})",
    )
    parser.add_argument(
        "--cull-back-faces",
        dest="cull_back_faces",
        action="store_const",
        const=True,
        help="cull back faces of meshes whose winding agrees with their normals "
        "(a few per cent faster; folds of a scan can lose silhouette pixels)",
    )
    if sequence:
        parser.add_argument(
            "--no-reuse",
            dest="reuse_lights",
            action="store_const",
            const=False,
            help="draw every frame whole: do not keep the summed light of the lights "
            "that stayed put between frames",
        )
    parser.add_argument(
        "--paper-doubling",
        dest="paper_doubling",
        action="store_const",
        const=True,
        help="8-bit targets: the paper's doubling passes (the fewest that cover the "
        "brightest pixel) instead of none",
    )
    parser.add_argument(
        "--soft-shadows",
        dest="soft_shadows",
        action="store_const",
        const=True,
        help="broad lights (an environment's, or size_deg in a lights file) cast soft "
        "shadows: the shadow filter spreads over their penumbra",
    )


def cmd_render(args: argparse.Namespace) -> int:
    from .camera import Camera
    from .io.asset import RelightableFace
    from .io.images import WRITERS, write_exr, write_image
    from .io.outputs import CLI_HINT, OutputError, check_file
    from .lights import load_lights
    from .rendering.presets import preset as get_preset
    from .rendering.relight import relight
    from .rendering.renderer import check_frame_size

    if args.lights is None and args.env is None:
        raise InputError(
            "render: give --lights LIGHTS.json, --env MAP (.exr/.hdr/.png/.jpg) or both"
        )
    if args.env is None:
        for flag, value in (
            ("--env-lights", args.env_lights),
            ("--env-rotate", args.env_rotate),
            ("--exposure", args.exposure),
        ):
            if value is not None:
                raise InputError(f"{flag}: only with --env MAP")
    # Every output is checked before any work, and before any is written.
    inputs = (args.asset, args.lights, args.camera, args.env)
    ow = {"overwrite": args.overwrite, "inputs": inputs, "hint": CLI_HINT}
    check_file(args.output, "output", suffixes=WRITERS, **ow)
    if args.exr:
        check_file(args.exr, "--exr", suffixes=[".exr"], **ow)
        if Path(args.exr).absolute() == Path(args.output).absolute():
            raise OutputError(f"--exr: {args.exr} is also the -o output; give two names")
    p = get_preset(args.preset) if args.preset else None
    # The preset's target and options, or the flags' (see _frame_options).
    settings = p.renderer_settings() if p else {"target": args.target}
    if args.size:  # within the GPU's limits, before any work
        check_frame_size(args.size, "--size", settings["target"])
    options = _frame_options(args, p.options if p else None)
    t = time.perf_counter()
    # The small files first: a bad lights or camera file is refused before
    # the asset (mesh and textures) is read.
    lights, ambient = load_lights(args.lights) if args.lights else ([], ...)
    user_camera = Camera.load(args.camera) if args.camera else None
    env = None
    if args.env is not None:
        from ._checks import check_radiance
        from .environment_lights import read_env

        env = read_env(args.env)
        ev = args.exposure or 0.0
        by = f" times 2^{ev:g} of --exposure" if ev else ""
        check_radiance(env, 2.0**ev, f"--env: {args.env}", by)
    face = RelightableFace.load(args.asset)
    from .rendering.relight import check_directions
    from .rendering.renderer import Renderer

    try:
        check_directions(face, lights)
    except InputError as e:
        raise InputError(f"lights: {args.lights}: {e}") from None
    cam = user_camera if user_camera is not None else face.camera
    if args.size:
        cam = cam.resized(*args.size)
    choice_note = ""
    if env is not None:
        # The environment's lights after the file's; its harmonics replace
        # the file's ambient (the room's light is the map's).
        from .rendering.env_choice import env_lighting

        count = args.env_lights or "auto"
        lighting, choice_note = env_lighting(
            face,
            env,
            count if count == "auto" else int(count),
            args.env_rotate or 0.0,
            args.exposure or 0.0,
            given=len(lights),
            options=options,
            camera=cam,
            arg="--env-lights",
        )
        lights = list(lights) + lighting.lights
        ambient = lighting.ambient
    r = Renderer(size=cam.size, **settings)
    img = relight(
        face, lights, ambient=ambient, camera=cam, renderer=r, options=options, preset=args.preset
    )
    write_image(args.output, img)
    if args.exr:
        write_exr(args.exr, img)
    # Printed once the files are written: a reader that goes away early
    # (| head) does not cost the render.
    if args.explain and choice_note:
        print(choice_note)
    if args.explain and r.last_plan:
        print(r.last_plan["explain"])
    _say(f"rendered {len(lights)} light(s) in {time.perf_counter() - t:.2f} s -> {args.output}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .errors import InputError
    from .evaluate import compare
    from .io.images import read_linear, read_mask
    from .io.outputs import finite_json

    def wxh(a: np.ndarray) -> str:
        return f"{a.shape[1]}x{a.shape[0]}"

    pred = read_linear(args.pred, "pred")
    ref = read_linear(args.ref, "ref")
    if pred.shape != ref.shape:
        raise InputError(
            f"pred: {args.pred} is {wxh(pred)} but ref: {args.ref} is {wxh(ref)}; "
            "expected two images of one size"
        )
    masks: dict[str, np.ndarray] = {}
    # Checked here, where the files' names are known.
    for what, path in (("mask", args.mask), ("face mask", args.face_mask)):
        if path:
            m = masks[what] = read_mask(path, what)
            if m.shape != pred.shape[:2]:
                raise InputError(f"{what}: {path} is {wxh(m)}; the images are {wxh(pred)}")
            if not m.any():
                raise InputError(f"{what}: {path} is all black: no pixel is in the mask")
    out: dict[str, Any] = {}
    if "mask" in masks:
        out["skin"] = compare(pred, ref, masks["mask"])
    face = masks.get("face mask")
    out["face" if face is not None else "image"] = compare(pred, ref, face)
    for scores in out.values():
        if scores["psnr"] == math.inf:
            # JSON has no infinity: null, and a note that says why.
            scores["psnr"] = None
            scores["psnr_note"] = "the images are identical here: PSNR is infinite"
    print(json.dumps(finite_json(out), indent=1, allow_nan=False))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .acquisition.calibrate import calibrate_from_correspondences
    from .camera import Camera
    from .errors import InputError
    from .io._schemas import load_pairs
    from .io.outputs import CLI_HINT, check_file, write_bytes

    inputs = (args.pairs, args.intrinsics)
    check_file(args.output, "output", overwrite=args.overwrite, inputs=inputs, hint=CLI_HINT)
    # Checked strictly: {"points_3d": N x 3, "points_2d": N x 2, "units": optional}.
    pairs = load_pairs(args.pairs)
    p3, p2 = pairs.points_3d, pairs.points_2d
    K = Camera.load(args.intrinsics).K if args.intrinsics else None
    units = {} if pairs.units is None else {"units": pairs.units}
    w, h = args.size
    off = [i for i, (u, v) in enumerate(p2) if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5)]
    if off:
        # A pixel the camera cannot have seen: the pairs or --size are wrong.
        u, v = p2[off[0]]
        raise InputError(
            f"pairs: {args.pairs}: points_2d[{off[0]}] = [{u:g}, {v:g}] is outside the "
            f"{w}x{h} image of --size ({len(off)} of {len(p2)} points are)"
        )
    try:
        cam = calibrate_from_correspondences(p3, p2, args.size, K=K, **units)
    except InputError as e:
        raise InputError(f"pairs: {args.pairs}: {e}") from e
    Camera.from_dict(cam)  # what is written must load
    # Written beside the target and renamed: never half a file.
    out = write_bytes(args.output, json.dumps(cam, indent=1).encode(), "output")
    _say(f"reprojection RMS {cam['reprojection_rms_px']:.3f} px over {len(p2)} pairs -> {out}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .data import sample_face_obj
    from .rendering.bench import bench, frontal_camera, load_for_bench, ring_of_lights
    from .rendering.renderer import check_frame_size

    if args.size:  # within the GPU's limits, before any work
        check_frame_size(args.size, "--size", args.target)

    if args.asset and args.mesh:
        raise FaceRelightError("give an ASSET or --mesh, not both")
    mesh, camera, detail, material, eyes = load_for_bench(
        args.asset, args.mesh or (None if args.asset else str(sample_face_obj()))
    )
    if args.simplify:
        mesh = mesh.simplified(args.simplify)
    size = args.size or (512, 512)
    cam = camera or frontal_camera(mesh, size)
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    distance = float(np.linalg.norm(cam.centre - centre))
    options = _frame_options(args, BENCH_OPTIONS)
    env_lighting = _bench_env(args)
    if env_lighting is None:
        # Over-exposure n: the lights together reach 2^n, so n doubling passes run.
        count = 1 if args.lights is None else args.lights
        power = 2.0**args.overexposure / max(count, 1)
        lights = ring_of_lights(count, centre, distance, power, options.shadows)
    else:
        lights = []
    if not args.bench_eyes:
        eyes = None
    elif eyes is None:
        raise FaceRelightError("--eyes needs an asset with eye centres")
    result = bench(
        mesh,
        cam,
        lights,
        material,
        detail=detail,
        eyes=eyes,
        frames=args.frames,
        size=size,
        target=args.target,
        options=options,
        moving_lights=args.moving_lights,
        shadow_caster_error=args.caster_error,
        detail_format=args.detail_format,
        orbit_deg=args.orbit or 0.0,
        env=env_lighting,
        env_rotate_per_frame_deg=args.env_rotate_per_frame or 0.0,
    )
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(
            f"{result['adapter']}: {result['triangles']} triangles, {result['lights']} light(s), "
            f"{size[0]}x{size[1]} {args.target}; moving: {result['motion']['kind']}"
        )
        print(
            f"  {result['hz']:.1f} Hz ({result['ms_median']:.2f} ms), with readback "
            f"{result['hz_readback']:.1f} Hz (float32), "
            f"{result['hz_readback_native']:.1f} Hz ({args.target} as is); streamed "
            f"{result['hz_stream_readback']:.1f} Hz (float32), "
            f"{result['hz_stream_readback_native']:.1f} Hz (as is)"
        )
        if options.shadows:
            print(
                f"  shadow caster: {result['caster_triangles']} triangles; shadow maps "
                f"redrawn a frame: {result['shadow_maps_redrawn_per_frame']:g} (median)"
            )
        for name, runs, why in result["plan"]:
            print(f"  {'run ' if runs else 'skip'} {name:<12} {why}")
    return 0


def _bench_env(args: argparse.Namespace) -> Any:
    """The environment lighting of bench --env (None without one): --env-lights
    shadowed lights and the harmonics of the rest; refuses the flags that
    make no sense with or without a map, naming them."""
    if args.env is None:
        for flag, value in (
            ("--env-lights", args.env_lights),
            ("--env-rotate-per-frame", args.env_rotate_per_frame),
        ):
            if value is not None:
                raise InputError(f"{flag}: only with --env MAP")
        return None
    for flag, given in (
        ("--lights", args.lights is not None),
        ("--overexposure", args.overexposure),
        ("--moving-lights", args.moving_lights),
    ):
        if given:
            raise InputError(
                f"{flag}: not with --env (the map gives the lights; "
                "--env-rotate-per-frame DEG moves them all)"
            )
    from .environment_lights import read_env
    from .rendering.env_choice import env_lighting

    lighting, _ = env_lighting(
        None,
        read_env(args.env),
        MAX_LIGHTS if args.env_lights is None else args.env_lights,
        arg="--env-lights",
    )
    return lighting


def cmd_demo(args: argparse.Namespace) -> int:
    from .io.outputs import CLI_HINT, DEMO, check_folder

    # Checked before the (slow) imports and the work.
    check_folder(args.out, DEMO, "--out", overwrite=args.overwrite, hint=CLI_HINT)
    from .demo import run_demo

    run_demo(Path(args.out), progress=_stage, say=_say, overwrite=args.overwrite)
    return 0


def _rotations(text: str) -> list[float]:
    """``--env-rotations 0,90,180``: finite angles in degrees (argparse type)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected degrees A,B,..., finite numbers, got {text!r}")
    return values


def cmd_batch(args: argparse.Namespace) -> int:
    from .batch.manifest import Manifest, load_manifest, with_paths_from
    from .batch.run import ERRORS, run_batch
    from .errors import InputError
    from .io._schemas import validate

    content = {
        "assets": args.assets,
        "lights": args.lights,
        "envs": args.envs,
        "env_rotations": args.env_rotations,
        "env_lights": args.env_lights,
        "exposure_ev": args.exposure_ev,
        "olat": args.olat,
        "size": None if args.size is None else list(args.size),
        "exr": args.exr or None,
        "preset": args.preset,
    }
    given = {k: v for k, v in content.items() if v is not None}
    if args.manifest is not None:
        if given:
            flags = ", ".join("--" + k.replace("_", "-") for k in given)
            raise InputError(f"{flags}: the manifest {args.manifest} says what to draw; give one")
        m = load_manifest(args.manifest)
    else:
        if not args.assets:
            raise InputError("--assets: give the assets to draw (or a MANIFEST file)")
        m = with_paths_from(validate(Manifest, given, "batch"), Path.cwd(), "batch")
    if m.size is not None:  # within the GPU's limits, named as given, before any work
        from .batch.run import check_size

        check_size(m, "--size" if args.manifest is None else f"manifest: {args.manifest}: size")
    summary = run_batch(
        m,
        args.output,
        engine=args.engine,
        workers=args.workers,
        address=args.address,
        threads_per_worker=args.threads_per_worker,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        say=_say,
    )
    if summary.failed:
        _say(f"{summary.failed} item(s) failed: see {Path(args.output) / ERRORS}")
        return 2
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from .animate import animate, check_output
    from .io.asset import RelightableFace
    from .io.outputs import CLI_HINT
    from .rendering.renderer import check_frame_size

    size = args.size or (512, 512)
    check_frame_size(size, "--size")
    # The output is checked before the asset is read and any frame drawn.
    check_output(args.output, size, args.overwrite, (args.asset, args.rotate_env), CLI_HINT)
    face = RelightableFace.load(args.asset)
    t = time.perf_counter()
    out = animate(
        face,
        args.output,
        orbit_light=args.orbit_light,
        env=args.rotate_env,
        frames=args.frames,
        fps=args.fps,
        size=size,
        arc_deg=args.arc,
        elevation_deg=args.elevation,
        power=args.power,
        exposure_ev=args.exposure,
        frame_format=args.frame_format,
        preset=args.preset,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    _say(f"{args.frames} frames in {time.perf_counter() - t:.2f} s -> {out}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from .io.asset import RelightableFace
    from .viewer.server import serve

    face = RelightableFace.load(args.asset)
    serve(
        face,
        env=args.env,
        host=args.host,
        port=args.port,
        open_browser=not args.no_browser,
        size=args.size or (512, 512),
        say=_say,
    )
    return 0


# Set (to anything but "" or "0") to print the traceback of any error.
DEBUG_ENV = "FACERELIGHT_DEBUG"

EXIT_STATUS = f"""\
exit status:
  0    done
  1    failed: out of memory, or an internal error (a bug; run again with
       {DEBUG_ENV}=1 for the traceback)
  2    refused: a bad argument or input file, or no usable GPU; one line
       names what was wrong
  130  interrupted (Ctrl-C); no half-written output is left
  143  terminated (SIGTERM); no half-written output is left
  141  the reader of the output went away (e.g. piped into head)
"""


# What each command's --help shows above the exit status (docs/cli.md has the
# same examples; tests/test_cli_conventions.py checks they name real commands).
_SAMPLE = "python/facerelight/data"
EXAMPLES = {
    "facerelight": """\
  facerelight demo --out out
  facerelight acquire --mesh scan.obj --photo flash.png --camera camera.json \\
      --probe probe.png -o me.face
  facerelight render me.face --lights lights.json -o relit.png
  facerelight render --help""",
    "acquire": f"""\
  facerelight acquire --mesh {_SAMPLE}/james/james.obj \\
      --photo {_SAMPLE}/james_flash/flash.png \\
      --camera {_SAMPLE}/james_flash/camera.json \\
      --probe {_SAMPLE}/james_flash/probe.png \\
      --mask {_SAMPLE}/james_flash/skin_mask.png -o me.face""",
    "render": f"""\
  facerelight render me.face --lights {_SAMPLE}/james_flash/lights/side30.json \\
      -o relit.png --explain
  facerelight render me.face --lights lights.json -o relit.exr --preset fast""",
    "evaluate": f"""\
  facerelight evaluate relit.png {_SAMPLE}/james_flash/side30.png \\
      --mask {_SAMPLE}/james_flash/skin_mask.png""",
    "calibrate": """\
  facerelight calibrate --pairs pairs.json --size 512x512 -o camera.json
  facerelight calibrate --pairs pairs.json --size 512x512 \\
      --intrinsics known.json -o camera.json""",
    "bench": """\
  facerelight bench --lights 8 --overexposure 2 --shadows --frames 100
  facerelight bench me.face --lights 1 --json
  facerelight bench me.face --lights 8 --shadows --moving-lights 1 --eyes
  facerelight bench me.face --lights 8 --shadows --orbit 1
  facerelight bench me.face --env room.exr --shadows --env-rotate-per-frame 2""",
    "demo": """\
  facerelight demo --out out --overwrite""",
    "batch": f"""\
  facerelight batch --assets me.face --lights {_SAMPLE}/james_flash/lights/*.json \\
      --envs studio.exr --env-rotations 0,90,180,270 -o out/batch
  facerelight batch --assets me.face --olat 64 --size 256x256 -o out/olat
  facerelight batch dataset.yaml -o out/batch --engine ray --address auto""",
    "animate": """\
  facerelight animate me.face --orbit-light -o orbit.mp4
  facerelight animate me.face --rotate-env room.exr --frames 60 --size 256x256 -o turn.gif
  facerelight animate me.face --orbit-light --frame-format exr -o frames/""",
    "view": """\
  facerelight view me.face
  facerelight view me.face --env room.exr --port 8081 --no-browser""",
}


def _epilog(command: str) -> str:
    """The examples of ``command`` (or of ``facerelight``), then the exit status."""
    return f"example:\n{EXAMPLES[command]}\n\n{EXIT_STATUS}"


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's one-line refusal, ``facerelight CMD: error: MESSAGE``,
    and the exit status listed in every ``--help``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("epilog", EXIT_STATUS)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)
        # The top level's commands by name (set by build_parser).
        self.commands: dict[str, _Parser] = {}

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args: Any = None, namespace: Any = None) -> argparse.Namespace:  # type: ignore[override]
        # Extra arguments are refused by the command they were given to,
        # with the flag of that command they come nearest ("did you mean").
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = self.commands.get(getattr(parsed, "command", None) or "", self)
            command.error(f"unrecognized arguments: {' '.join(extras)}{command.nearest(extras)}")
        return parsed

    def nearest(self, extras: list[str]) -> str:
        """ "; did you mean --x?" for the first unknown flag near one of ours."""
        import difflib

        flags = [f for f in self._option_string_actions if f.startswith("--")]
        for e in extras:
            if e.startswith("--"):
                close = difflib.get_close_matches(e.split("=", 1)[0], flags, n=1, cutoff=0.6)
                if close:
                    return f"; did you mean {close[0]}?"
        return ""


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="facerelight", description=__doc__, epilog=_epilog("facerelight"))
    p.add_argument("--version", action="version", version=f"facerelight {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    p.commands = sub.choices

    a = sub.add_parser(
        "acquire",
        help="build a relightable face from a capture",
        description=(
            "Builds a relightable face (an asset folder) from a scan, one flash photograph\n"
            "taken in a dark room, its camera and a photograph of a mirror ball. Nothing is\n"
            "written until the whole acquisition has succeeded."
        ),
        epilog=_epilog("acquire"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    a.add_argument("--mesh", required=True, help="scan: OBJ or PLY (any unit)")
    a.add_argument(
        "--photo", required=True, help="flash photograph: 8-bit sRGB PNG/JPEG or linear EXR"
    )
    a.add_argument("--camera", required=True, help="camera JSON (OpenCV convention)")
    a.add_argument("--probe", required=True, help="mirror-ball photograph, same camera orientation")
    a.add_argument("--mask", help="skin mask PNG (white = skin); automatic when absent")
    a.add_argument("--landmarks", help="menpo LJSON 3D landmarks (eyes, brows, lips)")
    a.add_argument("--preset", choices=("fast", "balanced", "accurate"), help="acquisition knobs")
    a.add_argument(
        "--map-res",
        type=_float_in(0.1, 10.0),
        help="reflectance-map resolution, degrees, in [0.1, 10] (default 1)",
    )
    a.add_argument(
        "--detail-reference",
        choices=("map", "phong"),
        help="divide the photo by the fitted skin model's render (phong), or by the "
        "reflectance-map render (map, the paper)",
    )
    a.add_argument(
        "--specular-model",
        choices=("auto", "phong", "ggx"),
        help="skin model: the paper's Phong, the GGX microfacet lobe with Burley's diffuse, "
        "or auto (GGX unless the flash photo supports Phong better; the default)",
    )
    a.add_argument(
        "--ambient-bounds",
        type=_bounds,
        metavar="LO,HI",
        help="the ambient is the probe's times k, k fitted in [LO, HI] (default 0.8,1.25; "
        "LO = HI holds k there)",
    )
    a.add_argument(
        "--flash-rgb",
        type=_rgb,
        metavar="R,G,B",
        help="flash colour to use when the probe shows no halo around the highlight "
        "(e.g. 1,0.94,0.87; scaled to a largest channel of 1)",
    )
    a.add_argument(
        "-o",
        "--output",
        required=True,
        help="asset folder to write: a new or empty folder, or an earlier asset with --overwrite",
    )
    a.add_argument("--overwrite", action="store_true", help="replace an existing asset at -o")
    _add_max_pixels(a)
    a.set_defaults(func=cmd_acquire)

    r = sub.add_parser(
        "render",
        help="relight an asset",
        description=(
            "Relights an asset under the lights of a LIGHTS.json and writes the image:\n"
            "PNG or JPEG (8-bit sRGB) or EXR (linear float), as its extension names."
        ),
        epilog=_epilog("render"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("asset")
    r.add_argument("--lights", help="LIGHTS.json (with --env: lights drawn besides the map's)")
    r.add_argument(
        "--env",
        help="environment map, equirectangular: .exr or .hdr, or an 8-bit .png/.jpg panorama "
        "(sRGB; see docs/environments.md)",
    )
    r.add_argument(
        "--env-lights",
        type=_env_count,
        help=f"lights taken from --env: 0 to {MAX_LIGHTS}; auto (default): the fewest the "
        "frame needs, predicted against a dense reference; 9 to 64: the whole map as that "
        "many shadowed lights, drawn in passes (offline quality, float target)",
    )
    r.add_argument(
        "--env-rotate", type=_float_in(-1e6, 1e6), help="turn --env by DEG about +y (default 0)"
    )
    r.add_argument("--exposure", type=_float_in(-64, 64), help="scale --env by 2^EV (default 0)")
    r.add_argument(
        "-o",
        "--output",
        required=True,
        help="image to write, in the format its extension names: .png or .jpg/.jpeg "
        "(8-bit sRGB), .exr (linear float); an existing file only with --overwrite",
    )
    r.add_argument("--exr", help="also write linear float EXR here")
    r.add_argument(
        "--overwrite", action="store_true", help="replace existing files at -o and --exr"
    )
    r.add_argument("--camera", help="camera JSON (default: the photo's)")
    r.add_argument("--size", type=_size, help="WxH (default: the camera's)")
    r.add_argument(
        "--preset",
        choices=("fast", "balanced", "accurate"),
        help="rendering knobs (overrides --target, --lighting, --no-shadows, --pcf)",
    )
    _add_option_flags(r, FrameOptions(), eyes_flag=True)
    r.add_argument("--explain", action="store_true", help="print the passes the frame ran and why")
    r.add_argument(
        "--target",
        choices=TARGETS,
        default=DEFAULT_TARGET,
        help=f"frame buffer: 8-bit as the paper, or half float (no doubling loss; default "
        f"{DEFAULT_TARGET})",
    )
    _add_max_pixels(r)
    r.set_defaults(func=cmd_render)

    e = sub.add_parser(
        "evaluate",
        help="PSNR, SSIM, CIEDE2000 of a render against a photograph",
        description=(
            "Compares a render with a photograph: PSNR, SSIM and CIEDE2000 on the skin\n"
            "(--mask) and on the face, printed as JSON."
        ),
        epilog=_epilog("evaluate"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("pred")
    e.add_argument("ref")
    e.add_argument("--mask", help="skin mask")
    e.add_argument("--face-mask", help="face mask (default: the whole image)")
    _add_max_pixels(e)
    e.set_defaults(func=cmd_evaluate)

    c = sub.add_parser(
        "calibrate",
        help="camera JSON from >= 6 2D-3D point pairs (OpenCV)",
        description=(
            "Estimates a camera (JSON, OpenCV convention) from at least 6 pairs of 3D\n"
            "points on the scan and their pixels in the photograph."
        ),
        epilog=_epilog("calibrate"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument(
        "--pairs", required=True, help='JSON {"points_3d": [[x,y,z]...], "points_2d": [[u,v]...]}'
    )
    c.add_argument("--size", type=_size, required=True, help="image WxH")
    c.add_argument("--intrinsics", help="a camera JSON whose K is known (only the pose is solved)")
    c.add_argument(
        "-o",
        "--output",
        required=True,
        help="camera JSON to write (an existing file only with --overwrite)",
    )
    c.add_argument("--overwrite", action="store_true", help="replace an existing file at -o")
    c.set_defaults(func=cmd_calibrate)

    b = sub.add_parser(
        "bench",
        help="frame rate of the engine (median Hz, with and without readback)",
        description=(
            "Times the engine's frames (median Hz), with and without readback, on an\n"
            "asset, a mesh or the sample face."
        ),
        epilog=_epilog("bench"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    b.add_argument("asset", nargs="?", help="asset folder (default: the sample face, untextured)")
    b.add_argument("--mesh", help="a mesh file instead of an asset")
    b.add_argument(
        "--lights",
        type=_int_in(0, MAX_LIGHTS),
        help=f"number of point lights, 0 to {MAX_LIGHTS} (default 1)",
    )
    b.add_argument(
        "--overexposure",
        type=_int_in(0, MAX_DOUBLING_PASSES),
        default=0,
        help=f"n: lights sum to 2^n, 0 to {MAX_DOUBLING_PASSES}",
    )
    _add_option_flags(b, BENCH_OPTIONS, eyes_flag=False, sequence=True)
    b.add_argument(
        "--moving-lights",
        nargs="?",
        const=True,
        default=False,
        type=_int_in(0),
        metavar="N",
        help="N of the lights move each frame (no N: all of them)",
    )
    b.add_argument(
        "--orbit",
        type=_float_in(-360, 360),
        metavar="DEG",
        help="the camera orbits the mesh's centre by DEG a frame about +y (lights stay put)",
    )
    b.add_argument(
        "--env",
        metavar="FILE",
        help="lights from an environment map (.exr, .hdr, .png, .jpg) instead of --lights",
    )
    b.add_argument(
        "--env-lights",
        type=_int_in(0, MAX_LIGHTS),
        help=f"lights taken from --env, 0 to {MAX_LIGHTS} (default {MAX_LIGHTS}), "
        "with the harmonics of the rest",
    )
    b.add_argument(
        "--env-rotate-per-frame",
        type=_float_in(-360, 360),
        metavar="DEG",
        help="--env turns by DEG a frame about +y: every light moves every frame",
    )
    b.add_argument(
        "--eyes", action="store_true", help="eye highlights (asset with eyes)", dest="bench_eyes"
    )
    b.add_argument(
        "--caster-error",
        type=_float_in(0.0),
        default=1.0,
        help="shadow caster: the mesh simplified within this many shadow-map texels (0: full)",
    )
    b.add_argument(
        "--simplify", type=_int_in(1), help="simplify the mesh to about N triangles first"
    )
    b.add_argument("--frames", type=_int_in(1), default=200, help="frames timed (>= 1)")
    b.add_argument("--size", type=_size, help="WxH (default 512x512)")
    b.add_argument(
        "--target",
        choices=TARGETS,
        default="rgba8",
        help="frame buffer (default rgba8: the paper's, as the engine was timed)",
    )
    b.add_argument(
        "--detail-format",
        choices=DETAIL_FORMATS,
        default="rgba16f",
        help="detail texture storage (rgba8: the paper's 8-bit texture)",
    )
    b.add_argument("--json", action="store_true", help="print JSON")
    b.set_defaults(func=cmd_bench)

    d = sub.add_parser(
        "demo",
        help="the whole pipeline on the bundled sample capture",
        description=(
            "Acquires the bundled sample capture, relights it under its three validation\n"
            "lights, scores it against their photographs and writes it all under --out."
        ),
        epilog=_epilog("demo"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d.add_argument(
        "--out",
        default="out",
        help="output folder: a new or empty folder, or an earlier demo output with --overwrite",
    )
    d.add_argument(
        "--overwrite", action="store_true", help="replace an earlier demo output at --out"
    )
    d.set_defaults(func=cmd_demo)

    bt = sub.add_parser(
        "batch",
        help="relight many assets under many lightings (local processes or a Ray cluster)",
        description=(
            "Draws every asset under every condition (each lights file, each environment\n"
            "at each rotation, each direction of an OLAT basis) into OUT/ASSET/CONDITION.png\n"
            "(or .exr), with OUT/index.jsonl (one line per image) and OUT/errors.jsonl.\n"
            "A rerun skips the images already complete. See docs/batch.md."
        ),
        epilog=_epilog("batch"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    bt.add_argument("manifest", nargs="?", help="a manifest (.json or .yaml) instead of the flags")
    bt.add_argument(
        "--assets", nargs="+", metavar="A", help="asset folders, or capture folders to acquire"
    )
    bt.add_argument("--lights", nargs="+", metavar="L.json", help="LIGHTS.json files")
    bt.add_argument(
        "--envs", nargs="+", metavar="E.exr", help="environment maps (.exr, .hdr, .png, .jpg)"
    )
    bt.add_argument(
        "--env-rotations",
        type=_rotations,
        metavar="A,B,...",
        help="each environment turned by each of these degrees about +y (default 0)",
    )
    bt.add_argument(
        "--env-lights",
        type=_int_in(0, MAX_LIGHTS),
        help=f"lights drawn from each environment, 0 to {MAX_LIGHTS} (default 8)",
    )
    bt.add_argument(
        "--exposure-ev", type=_float_in(-64.0, 64.0), help="environments scaled by 2^EV"
    )
    bt.add_argument(
        "--olat",
        type=_int_in(1, 4096),
        metavar="N",
        help="an OLAT basis: N directional lights on a Fibonacci lattice (written as EXR)",
    )
    bt.add_argument("--size", type=_size, help="WxH (default: each asset's camera)")
    bt.add_argument(
        "--exr", action="store_true", default=None, help="write linear EXR instead of PNG"
    )
    bt.add_argument("--preset", choices=("fast", "balanced", "accurate"), help="rendering knobs")
    bt.add_argument("-o", "--output", required=True, help="output folder (a rerun resumes it)")
    bt.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a folder that holds other files (none of them is replaced)",
    )
    bt.add_argument(
        "--engine", choices=("local", "ray"), help="local processes (default) or a Ray cluster"
    )
    bt.add_argument(
        "--workers",
        type=_int_in(1, 256),  # facerelight.batch.manifest.MAX_WORKERS
        help="workers, at most 256, locally 4 a core (default: the cores here; the GPUs, "
        "else CPUs, of a Ray cluster)",
    )
    bt.add_argument(
        "--address", help="the Ray cluster: auto or HOST:PORT (default: start one here)"
    )
    bt.add_argument(
        "--threads-per-worker",
        type=_int_in(1, 1024),
        metavar="N",
        help="lavapipe's threads per worker (LP_NUM_THREADS; CPU rendering only)",
    )
    bt.add_argument("--no-progress", action="store_true", help="no progress bar")
    bt.set_defaults(func=cmd_batch)

    _add_animate_parser(sub)
    _add_view_parser(sub)
    return p


def _add_animate_parser(sub: Any) -> None:
    n = sub.add_parser(
        "animate",
        help="a relighting animation: a light orbiting the face, or the environment turning",
        description=(
            "Writes an animation of an asset: one light sweeping an arc in front of the face\n"
            "(--orbit-light), or an environment map turning a whole turn (--rotate-env), as an\n"
            "H.264 MP4, a GIF or a folder of numbered PNG/EXR frames (OUT/). Written under a\n"
            "temporary name and renamed once complete."
        ),
        epilog=_epilog("animate"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    n.add_argument("asset")
    motion = n.add_mutually_exclusive_group(required=True)
    motion.add_argument("--orbit-light", action="store_true", help="a light orbits the face")
    motion.add_argument(
        "--rotate-env", metavar="FILE", help="an environment map (.exr, .hdr, .png, .jpg) turns"
    )
    n.add_argument("--frames", type=_int_in(1, 100000), default=120, help="frames (default 120)")
    n.add_argument("--fps", type=_int_in(1, 240), default=30, help="frames a second (default 30)")
    n.add_argument("--size", type=_size, help="WxH (default 512x512; even sides for MP4)")
    n.add_argument(
        "--arc",
        type=_float_in(0.0, 360.0),
        default=180.0,
        help="--orbit-light: degrees the light sweeps, from the face's left to its right "
        "past the camera (default 180)",
    )
    n.add_argument(
        "--elevation",
        type=_float_in(-90.0, 90.0),
        default=20.0,
        help="--orbit-light: the light's elevation in degrees (default 20)",
    )
    n.add_argument(
        "--power",
        type=_float_in(0.0),
        default=1.0,
        help="--orbit-light: the light's power in flash units (default 1)",
    )
    n.add_argument(
        "--exposure", type=_float_in(-16.0, 16.0), default=0.0, help="exposure in EV (default 0)"
    )
    n.add_argument(
        "--frame-format",
        choices=("png", "exr"),
        default="png",
        help="frames of a folder output: 8-bit sRGB PNG or linear EXR (default png)",
    )
    n.add_argument("--preset", choices=("fast", "balanced", "accurate"), help="rendering knobs")
    n.add_argument(
        "-o",
        "--output",
        required=True,
        help="OUT.mp4, OUT.gif, or OUT/ (a folder of frame_NNNNN.png|exr: a name ending "
        "with /, or an existing folder with no extension)",
    )
    n.add_argument("--overwrite", action="store_true", help="replace an existing output at -o")
    n.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_max_pixels(n)
    n.set_defaults(func=cmd_animate)


def _add_view_parser(sub: Any) -> None:
    v = sub.add_parser(
        "view",
        help="a live relighting view in the browser",
        description=(
            "Serves a local web page showing the asset relit live: drag a light on the image,\n"
            "change its colour and power, add lights, turn an environment map, change the\n"
            "exposure, the preset and the frame options. Ctrl-C stops it."
        ),
        epilog=_epilog("view"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    v.add_argument("asset")
    v.add_argument(
        "--env", metavar="FILE", help="an environment map (.exr, .hdr, .png, .jpg) to offer"
    )
    v.add_argument("--port", type=_int_in(0, 65535), default=8080, help="port (default 8080)")
    v.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1: this machine only)",
    )
    v.add_argument("--size", type=_size, help="frame WxH (default 512x512)")
    v.add_argument("--no-browser", action="store_true", help="do not open a browser")
    _add_max_pixels(v)
    v.set_defaults(func=cmd_view)


def _one_line(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror and e.filename is not None:
        # "[Errno 13] Permission denied: 'x'" -> "x: Permission denied"
        names = [str(e.filename)] + ([str(e.filename2)] if e.filename2 is not None else [])
        text = f"{' -> '.join(names)}: {e.strerror}"
    else:
        text = str(e) or type(e).__name__
    return " ".join(text.split())


def _discard_stdout(stream: Any) -> None:
    """Point the file descriptor of ``stream`` at /dev/null."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return  # not a real file (a test's capture): nothing flushes it at exit
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


class _Stdout:
    """stdout as the commands see it: a failed write (a full disk, ``>/dev/full``)
    names stdout, and a stdout the CLI was started without (``>&-``) is an
    error as soon as something is printed; a closed pipe stays BrokenPipeError."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def _do(self, op: Callable[[], Any]) -> Any:
        if self._inner is None:
            raise OSError(errno.EBADF, "closed, so the output has nowhere to go", "stdout")
        try:
            return op()
        except BrokenPipeError:
            raise
        except OSError as e:
            if e.filename is not None:
                raise
            # What is left in the buffer must not fail again at exit.
            _discard_stdout(self._inner)
            raise OSError(e.errno, e.strerror, "stdout") from e

    def write(self, text: str) -> int:
        return int(self._do(lambda: self._inner.write(text)))

    def flush(self) -> None:
        if self._inner is not None:
            self._do(self._inner.flush)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised as a kind of Ctrl-C: whatever cleans up after an
    interrupted write cleans up after it too."""


def _terminate(signum: int, frame: Any) -> None:
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    """Runs one command; returns the exit status (see EXIT_STATUS). Never raises
    and never prints a traceback unless FACERELIGHT_DEBUG is set."""
    debug = os.environ.get(DEBUG_ENV, "") not in ("", "0")
    given_stdout = sys.stdout
    sys.stdout = _Stdout(given_stdout)
    try:
        given_sigterm = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: signals stay as they are
        given_sigterm = None
    try:
        return _run(argv, debug)
    finally:
        sys.stdout = given_stdout
        if given_sigterm is not None:
            signal.signal(signal.SIGTERM, given_sigterm)


def _run(argv: list[str] | None, debug: bool) -> int:
    prog = "facerelight"
    try:
        # stdout is flushed here so that a closed pipe is found while the
        # error can still be handled, not by the interpreter at exit.
        given = sys.argv[1:] if argv is None else argv
        if not given:  # bare `facerelight`: what it can do, not an error
            build_parser().print_help()
            sys.stdout.flush()
            return 0
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, or a refused argument (already said)
            sys.stdout.flush()
            return e.code if isinstance(e.code, int) else 2
        prog = f"facerelight {args.command}"
        if args.command != "calibrate":  # every other command may read images
            from .io._imagecheck import max_pixels

            # A bad FACERELIGHT_MAX_PIXELS is said as such before any work,
            # not inside the refusal of the first image read.
            max_pixels()
        from .io.outputs import notices

        # Each folder made for an output is said: "facerelight render: made folder out".
        with notices(lambda line: _say(f"{prog}: {line}")):
            status = int(args.func(args))
        sys.stdout.flush()
        return status
    except _Terminated:
        _say(f"{prog}: terminated")
        return 143
    except KeyboardInterrupt:
        _say(f"{prog}: interrupted")
        return 130
    except BrokenPipeError:
        # Whoever read stdout is gone; the interpreter's own flush at exit must
        # not fail on it again.
        _discard_stdout(sys.stdout)
        return 141
    except (FaceRelightError, OSError) as e:
        if debug:
            traceback.print_exc()
        _say(f"{prog}: error: {_one_line(e)}")
        return 2
    except MemoryError:
        _say(f"{prog}: error: out of memory")
        return 1
    except BaseException as e:
        # A panic in the Rust core reaches Python as pyo3's PanicException,
        # a BaseException: a bug like any other. SystemExit and the like pass.
        if not isinstance(e, Exception) and type(e).__name__ != "PanicException":
            raise
        if debug:
            traceback.print_exc()
        _say(
            f"{prog}: internal error: {type(e).__name__}: {_one_line(e)} "
            f"(a bug; run again with {DEBUG_ENV}=1 for the traceback, and report it)"
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
