"""The ``facerelight`` command line: acquire, render, evaluate, demo."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FaceRelightError
from .render import DETAIL_FORMATS, SHADING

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
        raise argparse.ArgumentTypeError(f"--size: expected WxH, got {text!r}") from e
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"--size: width and height must be positive, got {text!r}")
    return w, h


def cmd_acquire(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .acquire import AcquireOptions, acquire
    from .presets import preset

    options = preset(args.preset).acquire_options() if args.preset else AcquireOptions()
    if args.map_res is not None:
        options = replace(options, map_res_deg=args.map_res)
    if args.detail_reference is not None:
        options = replace(options, detail_reference=args.detail_reference)
    _say("acquiring" + (f" (preset {args.preset})" if args.preset else ""))
    a = acquire(
        args.mesh,
        args.photo,
        args.camera,
        args.probe,
        mask=args.mask,
        landmarks=args.landmarks,
        options=options,
        progress=_stage,
    )
    out = a.face.save(args.output, a.figures)
    _say(f"  total            {a.timings['total']:6.2f} s")
    _say(f"wrote {out}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from .asset import RelightableFace
    from .camera import Camera
    from .imageio import write_exr, write_png
    from .lights import load_lights
    from .relight import relight

    t = time.perf_counter()
    face = RelightableFace.load(args.asset)
    lights, ambient = load_lights(args.lights)
    from .render import Renderer

    cam = Camera.load(args.camera) if args.camera else face.camera
    if args.size:
        cam = cam.resized(*args.size)
    if args.preset:
        from .presets import preset

        p = preset(args.preset)
        r = Renderer(size=cam.size, **p.renderer_kwargs())
        img = relight(
            face,
            lights,
            ambient=ambient,
            camera=cam,
            renderer=r,
            preset=args.preset,
            eyes=not args.no_eyes,
            shading=args.shading,
        )
    else:
        r = Renderer(size=cam.size, target=args.target)
        img = relight(
            face,
            lights,
            ambient=ambient,
            camera=cam,
            renderer=r,
            shadows=not args.no_shadows,
            eyes=not args.no_eyes,
            lighting=args.lighting,
            shading=args.shading,
        )
    if args.explain and r.last_plan:
        print(r.last_plan["explain"])
    write_png(args.output, img)
    if args.exr:
        write_exr(args.exr, img)
    _say(f"rendered {len(lights)} light(s) in {time.perf_counter() - t:.2f} s -> {args.output}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluate import compare
    from .imageio import read_linear, read_mask

    pred = read_linear(args.pred, "pred")
    ref = read_linear(args.ref, "ref")
    out: dict[str, Any] = {}
    if args.mask:
        out["skin"] = compare(pred, ref, read_mask(args.mask, "mask"))
    face = read_mask(args.face_mask, "face mask") if args.face_mask else None
    out["face" if face is not None else "image"] = compare(pred, ref, face)
    print(json.dumps(out, indent=1))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from ._schemas import load_pairs
    from .calibrate import calibrate_from_correspondences
    from .camera import Camera

    # Checked strictly: {"points_3d": N x 3, "points_2d": N x 2, "units": optional}.
    pairs = load_pairs(args.pairs)
    p3, p2 = pairs.points_3d, pairs.points_2d
    K = Camera.load(args.intrinsics).K if args.intrinsics else None
    units = {} if pairs.units is None else {"units": pairs.units}
    cam = calibrate_from_correspondences(p3, p2, args.size, K=K, **units)
    Camera.from_dict(cam)  # what is written must load
    out = Path(args.output)
    # Written beside the target and renamed: never half a file.
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(cam, indent=1))
    os.replace(tmp, out)
    _say(f"reprojection RMS {cam['reprojection_rms_px']:.3f} px over {len(p2)} pairs -> {out}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import bench, frontal_camera, load_for_bench, ring_of_lights
    from .data import sample_face_obj

    if args.asset and args.mesh:
        raise FaceRelightError("bench: give an ASSET or --mesh, not both")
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
    # Over-exposure n: the lights together reach 2^n, so n doubling passes run.
    power = 2.0**args.overexposure / max(args.lights, 1)
    lights = ring_of_lights(args.lights, centre, distance, power, args.shadows)
    if not args.eyes:
        eyes = None
    elif eyes is None:
        raise FaceRelightError("bench: --eyes needs an asset with eye centres")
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
        shadows=args.shadows,
        moving_lights=args.moving_lights,
        lighting=args.lighting,
        pcf_radius=args.pcf,
        shading=args.shading,
        shadow_caster_error=args.caster_error,
        detail_format=args.detail_format,
    )
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(
            f"{result['adapter']}: {result['triangles']} triangles, {args.lights} light(s), "
            f"{size[0]}x{size[1]} {args.target}"
        )
        print(
            f"  {result['hz']:.1f} Hz ({result['ms_median']:.2f} ms), with readback "
            f"{result['hz_readback']:.1f} Hz (float32), "
            f"{result['hz_readback_native']:.1f} Hz ({args.target} as is); streamed "
            f"{result['hz_stream_readback']:.1f} Hz (float32), "
            f"{result['hz_stream_readback_native']:.1f} Hz (as is)"
        )
        if args.shadows:
            print(f"  shadow caster: {result['caster_triangles']} triangles")
        for name, runs, why in result["plan"]:
            print(f"  {'run ' if runs else 'skip'} {name:<12} {why}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), progress=_stage, say=_say)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="facerelight", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    a = sub.add_parser("acquire", help="build a relightable face from a capture")
    a.add_argument("--mesh", required=True, help="scan: OBJ or PLY (any unit)")
    a.add_argument(
        "--photo", required=True, help="flash photograph: 8-bit sRGB PNG/JPEG or linear EXR"
    )
    a.add_argument("--camera", required=True, help="camera JSON (OpenCV convention)")
    a.add_argument("--probe", required=True, help="mirror-ball photograph, same camera orientation")
    a.add_argument("--mask", help="skin mask PNG (white = skin); automatic when absent")
    a.add_argument("--landmarks", help="menpo LJSON 3D landmarks (eyes, brows, lips)")
    a.add_argument("--preset", choices=("fast", "balanced", "accurate"), help="acquisition knobs")
    a.add_argument("--map-res", type=float, help="reflectance-map resolution, degrees (default 1)")
    a.add_argument(
        "--detail-reference",
        choices=("map", "phong"),
        help="divide the photo by the fitted Phong render, or by the reflectance-map "
        "render (the paper)",
    )
    a.add_argument("-o", "--output", required=True, help="asset folder to write")
    a.set_defaults(func=cmd_acquire)

    r = sub.add_parser("render", help="relight an asset")
    r.add_argument("asset")
    r.add_argument("--lights", required=True, help="LIGHTS.json")
    r.add_argument("-o", "--output", required=True, help="PNG (8-bit sRGB)")
    r.add_argument("--exr", help="also write linear float EXR here")
    r.add_argument("--camera", help="camera JSON (default: the photo's)")
    r.add_argument("--size", type=_size, help="WxH (default: the camera's)")
    r.add_argument(
        "--preset",
        choices=("fast", "balanced", "accurate"),
        help="rendering knobs (overrides --target, --lighting, --no-shadows)",
    )
    r.add_argument("--no-shadows", action="store_true", help="no cast shadows")
    r.add_argument("--no-eyes", action="store_true", help="no eye highlights")
    r.add_argument("--lighting", choices=("pixel", "vertex"), default="pixel")
    r.add_argument(
        "--shading",
        choices=SHADING,
        default="auto",
        help="per-pixel lighting forward, deferred or as the planner picks",
    )
    r.add_argument("--explain", action="store_true", help="print the passes the frame ran and why")
    r.add_argument(
        "--target",
        choices=("rgba8", "rgba16f"),
        default="rgba16f",
        help="frame buffer: 8-bit as the paper, or half float (no doubling loss)",
    )
    r.set_defaults(func=cmd_render)

    e = sub.add_parser("evaluate", help="PSNR, SSIM, CIEDE2000 of a render against a photograph")
    e.add_argument("pred")
    e.add_argument("ref")
    e.add_argument("--mask", help="skin mask")
    e.add_argument("--face-mask", help="face mask (default: the whole image)")
    e.set_defaults(func=cmd_evaluate)

    c = sub.add_parser("calibrate", help="camera JSON from >= 6 2D-3D point pairs (OpenCV)")
    c.add_argument(
        "--pairs", required=True, help='JSON {"points_3d": [[x,y,z]...], "points_2d": [[u,v]...]}'
    )
    c.add_argument("--size", type=_size, required=True, help="image WxH")
    c.add_argument("--intrinsics", help="a camera JSON whose K is known (only the pose is solved)")
    c.add_argument("-o", "--output", required=True, help="camera JSON to write")
    c.set_defaults(func=cmd_calibrate)

    b = sub.add_parser(
        "bench", help="frame rate of the engine (median Hz, with and without readback)"
    )
    b.add_argument("asset", nargs="?", help="asset folder (default: the sample face, untextured)")
    b.add_argument("--mesh", help="a mesh file instead of an asset")
    b.add_argument("--lights", type=int, default=1, help="number of point lights (<= 8)")
    b.add_argument("--overexposure", type=int, default=0, help="n: lights sum to 2^n")
    b.add_argument("--shadows", action="store_true", help="shadow maps for every light")
    b.add_argument("--moving-lights", action="store_true", help="lights move each frame")
    b.add_argument("--eyes", action="store_true", help="eye highlights (asset with eyes)")
    b.add_argument("--pcf", type=int, default=0, help="PCF radius in texels")
    b.add_argument(
        "--caster-error",
        type=float,
        default=1.0,
        help="shadow caster: the mesh simplified within this many shadow-map texels (0: full)",
    )
    b.add_argument("--lighting", choices=("pixel", "vertex"), default="pixel")
    b.add_argument("--shading", choices=SHADING, default="auto")
    b.add_argument("--simplify", type=int, help="simplify the mesh to about N triangles first")
    b.add_argument("--frames", type=int, default=200)
    b.add_argument("--size", type=_size, help="WxH (default 512x512)")
    b.add_argument("--target", choices=("rgba8", "rgba16f"), default="rgba8")
    b.add_argument(
        "--detail-format",
        choices=DETAIL_FORMATS,
        default="rgba16f",
        help="detail texture storage (rgba8: the paper's 8-bit texture)",
    )
    b.add_argument("--json", action="store_true", help="print JSON")
    b.set_defaults(func=cmd_bench)

    d = sub.add_parser("demo", help="the whole pipeline on the bundled sample capture")
    d.add_argument("--out", default="out", help="output folder")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (FaceRelightError, FileNotFoundError) as e:
        _say(f"facerelight {args.command}: error: {e}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
