"""The exceptions facerelight raises.

Every error the package raises on purpose derives from :class:`FaceRelightError`.
Bad arguments are also :class:`ValueError` (through :class:`InputError`), so
callers that already catch ``ValueError`` keep working.
"""

from __future__ import annotations

__all__ = [
    "FaceRelightError",
    "InputError",
    "AdapterError",
    "DeviceError",
    "AssetError",
]


class FaceRelightError(Exception):
    """Base class of every error raised by facerelight."""


class InputError(FaceRelightError, ValueError):
    """An argument or an input file is not what was expected.

    The message names the input, what was expected and what was found.
    """


class AdapterError(FaceRelightError):
    """No usable GPU adapter (not even the lavapipe software one)."""


class DeviceError(FaceRelightError):
    """The GPU device was lost, or a readback did not finish in time."""


class AssetError(FaceRelightError, ValueError):
    """A relightable-face asset on disk is missing, corrupt or of another version."""
