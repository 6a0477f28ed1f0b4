"""Rendering: the GPU renderer and what drives it.

- `facerelight.rendering.renderer`: `facerelight.Renderer`, the Rust engine
  (wgpu, offscreen): Phong lighting, the detail texture, shadow maps, the
  eye highlights and the doubling passes, as a frame planner schedules them.
- `facerelight.rendering.relight`: `facerelight.relight`, a relightable face
  drawn under new lights.
- `facerelight.rendering.presets`: `facerelight.preset`, named trade-offs of
  speed and accuracy.
- `facerelight.rendering.bench`: frame rates (``facerelight bench``).
"""
