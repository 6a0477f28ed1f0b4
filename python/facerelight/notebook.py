"""Relighting in a notebook: frames and faces that show themselves, and a
small live widget (ipywidgets sliders and an image; no server).

    import facerelight as fr
    from facerelight.notebook import widget

    face = fr.RelightableFace.load("me.face")
    face                      # a relit preview (RelightableFace._repr_png_)
    widget(face)              # sliders: the light's direction, power, exposure

The widget needs the optional ``notebook`` extra (``pip install
'facerelight[notebook]'``: ipywidgets).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._checks import check_instance
from .errors import InputError
from .io.asset import RelightableFace
from .lights import Light
from .live import FaceFrames, bgr8, light_direction, srgb8

__all__ = ["Frame", "widget", "FaceWidget", "preview_png", "PREVIEW_SIZE"]

# The side of the preview a face shows of itself, and of the widget's frames.
PREVIEW_SIZE = 256
WIDGET_SIZE = 384
# The light of the preview: from the camera's left and above.
PREVIEW_LIGHT = Light(direction=light_direction(-35.0, 20.0), power=1.0)


def _png(bgr: NDArray[np.uint8]) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise InputError("the frame could not be encoded as PNG")
    return bytes(buf)


class Frame:
    """A rendered frame (linear RGB(A), as :func:`facerelight.relight`
    returns it) that a notebook shows as an 8-bit sRGB PNG; `exposure_ev`
    scales it first."""

    def __init__(self, image: Any, exposure_ev: float = 0.0) -> None:
        self.image = np.asarray(image)
        self.exposure_ev = exposure_ev
        srgb8(self.image[:1, :1], exposure_ev)  # the shape and exposure checked now

    def _repr_png_(self) -> bytes:
        return _png(bgr8(self.image, self.exposure_ev))


def _frames(face: RelightableFace, size: int) -> FaceFrames:
    """The face set up for frames of `size`², made once per face and size."""
    cache: dict[int, FaceFrames] = face.__dict__.setdefault("_notebook_frames", {})
    if size not in cache:
        cache[size] = FaceFrames(face, (size, size))
    return cache[size]


def preview_png(face: RelightableFace, size: int = PREVIEW_SIZE) -> bytes:
    """`face` relit under :data:`PREVIEW_LIGHT` and its room's ambient, as a
    `size`² PNG."""
    check_instance(face, "face", RelightableFace)
    return _png(bgr8(_frames(face, size).render([PREVIEW_LIGHT])))


class FaceWidget:
    """The widget of :func:`widget`: :attr:`box` (what the notebook shows),
    :attr:`image` and :attr:`controls` (the sliders and the checkbox, by
    name); :meth:`render` draws the frame of the controls' values."""

    def __init__(self, face: RelightableFace, size: int = WIDGET_SIZE) -> None:
        try:
            import ipywidgets as w
        except ImportError as e:
            raise InputError(
                "the notebook widget needs ipywidgets: pip install 'facerelight[notebook]'"
            ) from e
        check_instance(face, "face", RelightableFace)
        self.face = face
        self.frames = _frames(face, size)
        slider = {"continuous_update": True, "readout_format": ".1f"}
        self.controls: dict[str, Any] = {
            "azimuth": w.FloatSlider(-35.0, min=-180.0, max=180.0, step=1.0,
                                     description="azimuth", **slider),
            "elevation": w.FloatSlider(20.0, min=-90.0, max=90.0, step=1.0,
                                       description="elevation", **slider),
            "power": w.FloatSlider(1.0, min=0.0, max=4.0, step=0.05, description="power", **slider),
            "exposure": w.FloatSlider(0.0, min=-4.0, max=4.0, step=0.1,
                                      description="exposure", **slider),
            "shadows": w.Checkbox(True, description="shadows"),
        }  # fmt: skip
        self.image = w.Image(format="png", width=size, height=size)
        self.status = w.Label()
        self.box = w.HBox([self.image, w.VBox([*self.controls.values(), self.status])])
        for control in self.controls.values():
            control.observe(lambda change: self.render(), names="value")
        self.render()

    def render(self) -> None:
        c = {k: v.value for k, v in self.controls.items()}
        light = Light(direction=light_direction(c["azimuth"], c["elevation"]), power=c["power"])
        options = replace(self.frames.options, shadows=bool(c["shadows"]))
        frame = self.frames.render([light], options=options)
        self.image.value = _png(bgr8(frame, c["exposure"]))
        plan = self.frames.last_plan or {}
        ran = [name for name, runs, _ in plan.get("passes", []) if runs]
        self.status.value = "passes: " + ", ".join(ran)

    def _repr_mimebundle_(self, **kwargs: Any) -> Any:
        return self.box._repr_mimebundle_(**kwargs)


def widget(face: RelightableFace, size: int = WIDGET_SIZE) -> FaceWidget:
    """A live view of `face` inside the notebook: sliders for one light's
    azimuth and elevation (see :mod:`facerelight.live`), its power, the
    exposure and shadows; the frame is drawn again as a slider moves."""
    return FaceWidget(face, size)
