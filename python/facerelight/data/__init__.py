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

__all__ = ["sample_face_dir", "sample_face_obj", "sample_capture_dir"]

_HERE = Path(__file__).resolve().parent


def sample_face_dir() -> Path:
    return _HERE / "james"


def sample_face_obj() -> Path:
    return _HERE / "james" / "james.obj"


def sample_capture_dir() -> Path:
    return _HERE / "james_flash"
