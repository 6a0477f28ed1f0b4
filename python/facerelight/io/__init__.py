"""Every file format facerelight reads or writes, on one side of the boundary.

- `facerelight.io.images`: PNG, JPEG and EXR, read as linear RGB (each
  header checked against a pixel budget before decoding) and written
  atomically.
- `facerelight.io.asset`: `facerelight.RelightableFace`, the relightable
  face's versioned folder.
- `facerelight.io.landmarks`: menpo LJSON landmarks.
- `facerelight.io.outputs`: the checks on an output path before any work,
  and atomic writes of files and folders.

Every JSON input (lights, cameras, an asset's ``params.json``, calibration
pairs) is checked strictly against its schema: an unknown key, a wrong
type or a non-finite number is an `facerelight.InputError` naming the file
and the JSON path.
"""
