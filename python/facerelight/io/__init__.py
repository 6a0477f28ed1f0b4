"""Every file format facerelight reads or writes, on one side of the boundary.

``images`` (PNG, JPEG, EXR, with ``_imagecheck``'s checks before decoding),
``asset`` (the relightable face's folder), ``landmarks`` (menpo LJSON),
``outputs`` (checked, atomic writes) and ``_schemas`` (the JSON schemas).
"""
