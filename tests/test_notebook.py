"""Notebooks: a face and a frame show themselves as PNG; the widget builds
and draws again when a slider moves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import facerelight as fr
from facerelight.notebook import PREVIEW_SIZE, Frame, widget


def _decode(png: bytes) -> np.ndarray:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


def test_a_face_shows_a_relit_preview(sample_face: fr.RelightableFace) -> None:
    image = _decode(sample_face._repr_png_())
    assert image.shape == (PREVIEW_SIZE, PREVIEW_SIZE, 3)
    c = PREVIEW_SIZE // 2
    assert image[c - 20 : c + 20, c - 20 : c + 20].mean() > 30
    assert image[:8, :8].max() < 5


def test_a_frame_shows_itself() -> None:
    frame = np.zeros((4, 6, 4), np.float32)
    frame[:, :3, :3] = 0.5
    image = _decode(Frame(frame)._repr_png_())
    assert image.shape == (4, 6, 3)
    assert image[0, 0, 0] == 188 and image[0, 5, 0] == 0  # sRGB of 0.5 is 188
    brighter = _decode(Frame(frame, exposure_ev=1.0)._repr_png_())
    assert brighter[0, 0, 0] == 255
    with pytest.raises(fr.InputError, match="shape"):
        Frame(np.zeros((4, 6)))


def test_the_widget_draws_again_when_a_slider_moves(sample_face: fr.RelightableFace) -> None:
    w = widget(sample_face, size=128)
    first = w.image.value
    left = _decode(first)
    assert left.shape == (128, 128, 3)
    w.controls["azimuth"].value = 80.0
    right = _decode(w.image.value)
    assert w.image.value != first
    # The light went from the face's -x side (image left) to its +x side.
    assert left[:, :64].mean() > left[:, 64:].mean()
    assert right[:, 64:].mean() > right[:, :64].mean()
    w.controls["exposure"].value = -3.0
    assert _decode(w.image.value).mean() < right.mean()
    w.controls["shadows"].value = False
    assert "shadow" not in w.status.value
    bundle = w._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle
