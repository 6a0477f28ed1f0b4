"""Rendering: the GPU renderer and what drives it.

``renderer`` wraps the Rust engine (:class:`facerelight.Renderer`), ``relight``
renders a relightable face under new lights, ``presets`` names trade-offs of
speed and accuracy, ``bench`` measures frame rates.
"""
