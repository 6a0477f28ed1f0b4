"""Engine-side inputs of benches/model_study.py, cached once: the default
acquisition of the bundled capture, the scan's G-buffer in the photo's pose,
per light of the sweep and validation sets its shadow visibility (a Lambert
render with cast shadows over one without), and the library's own relit
image (for checking the numpy evaluator).

    python benches/model_study_cache.py /tmp/model_study.pkl [SHADOW_MAP_SIZE PCF]

(the shadow map size and PCF radius of the visibility: 1024 and 1 by default,
the library's relight defaults).
"""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np

from facerelight.acquisition.pipeline import acquire_sample
from facerelight.data import sample_capture_dir
from facerelight.io.images import read_linear, read_mask
from facerelight.lights import Material, load_lights
from facerelight.rendering.relight import in_face_units, relight
from facerelight.rendering.renderer import Renderer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benches"))
from light_sweep import CAP, SWEEP, SWEEP_LIGHTS, VALIDATION_LIGHTS  # noqa: E402


def main() -> None:
    out = Path(sys.argv[1])
    map_size = int(sys.argv[2]) if len(sys.argv) > 2 else 1024
    pcf = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    a = acquire_sample()
    face = a.face
    cam = face.camera
    r = Renderer(size=cam.size, target="rgba16f")
    shadow = Renderer(size=cam.size, target="rgba16f", shadow_map_size=map_size)
    g = r.gbuffer(face.mesh, cam)
    white = Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0), shininess=1.0)
    sets = [("sweep", n, SWEEP) for n in SWEEP_LIGHTS]
    sets += [("validation", n, CAP) for n in VALIDATION_LIGHTS]
    entries = []
    for kind, name, folder in sets:
        lights, ambient = load_lights(folder / "lights" / f"{name}.json")
        ref = read_linear(folder / f"{name}.png", "reference")
        lib = relight(face, lights, ambient=ambient, renderer=r)
        vis = []
        for light in in_face_units(face, lights):
            kw = dict(ambient=(0, 0, 0), pcf_radius=pcf)
            on = shadow.render(face.mesh, cam, [light], white, shadows=True, **kw)[..., 0]
            off = shadow.render(face.mesh, cam, [light], white, shadows=False, **kw)[..., 0]
            vis.append(np.where(off > 1e-6, np.clip(on / np.maximum(off, 1e-6), 0, 1), 0.0))
        entries.append(
            {
                "set": kind,
                "name": name,
                "lights": in_face_units(face, lights),
                "ambient": ambient,
                "ref": ref,
                "lib": lib,
                "vis": np.stack(vis).astype(np.float32),
            }
        )
        print(name, flush=True)
    data = {
        "photo": a.photo,
        "coverage": a.coverage,
        "skin": read_mask(sample_capture_dir() / "skin_mask.png"),
        "normal": g.normal,
        "position": g.position,
        "camera_centre": cam.centre,
        "flash_position": face.flash_position,
        "flash_rgb": face.flash_rgb,
        "ambient_probe": np.asarray(a.report["probe"]["ambient_rgb"]),
        "attenuation_distance": face.attenuation_distance,
        "fit": a.report["fit"],
        "shininess": a.report["shininess"]["s"],
        "detail": face.detail,
        "entries": entries,
        "timings": a.timings,
    }
    out.write_bytes(pickle.dumps(data))


if __name__ == "__main__":
    main()
