"""Acquisition: from a scan, a flash photo and a probe photo to a relightable face.

The stages, in the order :func:`facerelight.acquire` runs them: the probe
(``probe``: flash direction and colour, ambient), the skin mask (``skin``),
the eyes (``eyes``), the specular exponent (``shininess``, relation 3 of the
paper), the fit of the skin model (``fit``) and the detail texture
(``pipeline``); ``calibrate`` estimates a camera from 2D-3D pairs.
"""
