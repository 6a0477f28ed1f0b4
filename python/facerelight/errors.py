"""The exceptions facerelight raises.

Every error the package raises on purpose derives from :class:`FaceRelightError`.
Bad arguments are also :class:`ValueError` (through :class:`InputError`), so
callers that already catch ``ValueError`` keep working; arguments of the wrong
type are :class:`ArgumentTypeError`, a :class:`TypeError` as well.
"""

from __future__ import annotations

__all__ = [
    "FaceRelightError",
    "InputError",
    "ArgumentTypeError",
    "AdapterError",
    "DeviceError",
    "AssetError",
    "RendererBusyError",
]


class FaceRelightError(Exception):
    """Base class of every error raised by facerelight."""


class InputError(FaceRelightError, ValueError):
    """An argument or an input file is not what was expected.

    The message names the input, what was expected and what was found.
    """


class ArgumentTypeError(InputError, TypeError):
    """An argument of the wrong type: None, a number or bytes for a path, a
    string for a material, something that is not a Light in ``lights``...

    The message names the argument, what was expected and what was given.
    It is a :class:`TypeError`, and also an :class:`InputError` (so a
    ``ValueError``): code that catches either keeps working, as numpy's
    ``AxisError`` is both a ``ValueError`` and an ``IndexError``.
    """


class AdapterError(FaceRelightError):
    """No usable GPU adapter (not even the lavapipe software one)."""


class DeviceError(FaceRelightError):
    """The GPU device was lost, or a readback did not finish in time."""


class AssetError(FaceRelightError, ValueError):
    """A relightable-face asset on disk is missing, corrupt or of another version."""


class RendererBusyError(FaceRelightError, RuntimeError):
    """A renderer was asked for a second :meth:`~facerelight.Renderer.stream`
    while one is running: make one renderer per stream."""
