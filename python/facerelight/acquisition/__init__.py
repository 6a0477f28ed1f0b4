"""Acquisition: from a scan, a flash photo and a probe photo to a relightable face.

`facerelight.acquire` (in `facerelight.acquisition.pipeline`) runs the
stages in this order:

- `facerelight.acquisition.probe`: the mirror ball; the flash's direction
  and colour, the room's ambient light (section 4.1 of the paper).
- `facerelight.acquisition.registration`: whether the photo lines up with
  the mesh the camera projects (refused when it clearly does not).
- `facerelight.acquisition.skin`: the skin mask, painted or segmented from
  the photo.
- `facerelight.acquisition.eyes`: where the eyes are, for the eye
  highlights.
- `facerelight.acquisition.shininess`: the specular exponent from the
  highlight on the reflectance map (relation 3, section 4.2).
- `facerelight.acquisition.fit`: the skin colour, specular and ambient
  intensities, fitted to the photo in CIE Luv (section 4.2).
- `facerelight.acquisition.pipeline`: the reflectance map, the detail
  texture (section 3) and the whole run; `AcquireOptions` holds its knobs.

`facerelight.acquisition.calibrate` estimates a camera from 2D-3D point
pairs (``facerelight calibrate``).
"""
