"""The sample face and sample capture shipped with facerelight.

- ``james/``: a textured face scan from the menpo3d project (BSD-3, see
  ``LICENSE-menpo3d.txt``): OBJ in millimetres, its texture and 68 landmarks.
- ``james_flash/``: an acquisition of that face made with a physically based
  path tracer: flash photograph, mirror-ball probe, skin mask, camera and
  three validation photographs under other lights. ``truth.json`` holds the
  render's ground truth, for checking estimates only.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["sample_face_dir", "sample_face_obj", "sample_capture_dir", "sample_inputs"]

_HERE = Path(__file__).resolve().parent


def sample_face_dir() -> Path:
    return _HERE / "james"


def sample_face_obj() -> Path:
    return _HERE / "james" / "james.obj"


def sample_capture_dir() -> Path:
    return _HERE / "james_flash"


def sample_inputs() -> dict[str, Path]:
    """The sample capture as :func:`facerelight.acquire`'s keyword
    arguments: the scan, the flash photo, its camera, the probe, the painted
    skin mask and the scan's landmarks."""
    face, cap = sample_face_dir(), sample_capture_dir()
    return {
        "mesh": face / "james.obj",
        "photo": cap / "flash.png",
        "camera": cap / "camera.json",
        "probe": cap / "probe.png",
        "mask": cap / "skin_mask.png",
        "landmarks": face / "james.ljson",
    }
