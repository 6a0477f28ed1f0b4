"""Settings the native libraries read from the environment, made before they load.

* The Vulkan loader (under wgpu) wants ``XDG_RUNTIME_DIR`` and prints
  "error: XDG_RUNTIME_DIR is invalid or not set in the environment." on every
  instance it creates without one: where none is set to a folder, a private
  one (mode 700) is made, as ``scripts/env.sh`` does for the scripts.
* OpenCV logs warnings straight to stderr; its log level defaults here to
  errors only (``OPENCV_LOG_LEVEL``, which a user may still set). What the
  image decoders say is caught and turned into errors by ``imageio``.

Both only fill in what the user has not set.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

__all__ = ["prepare"]


def _private_dir(path: Path, uid: int) -> bool:
    """``path`` is (now) a folder of ours that only we can enter."""
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(path)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid:
            return False  # a link, or someone else's: not to be trusted
        if stat.S_IMODE(st.st_mode) != 0o700:
            os.chmod(path, 0o700)
    except OSError:
        return False
    return True


def runtime_dir() -> None:
    """Set ``XDG_RUNTIME_DIR`` to a private folder when it names no folder."""
    current = os.environ.get("XDG_RUNTIME_DIR", "")
    if (current and os.path.isdir(current)) or not hasattr(os, "getuid"):
        return
    uid = os.getuid()
    path = Path(tempfile.gettempdir()) / f"facerelight-xdg-{uid}"
    if not _private_dir(path, uid):
        try:
            path = Path(tempfile.mkdtemp(prefix=f"facerelight-xdg-{uid}-"))
        except OSError:
            return  # the loader only complains; nothing breaks
    os.environ["XDG_RUNTIME_DIR"] = str(path)


def prepare() -> None:
    runtime_dir()
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
