"""bpy-free core of AMD for Blender: motion representation, data, model, sampling.

Nothing in this package imports ``bpy`` or ``amd_blender``; the Blender side calls into it
with plain dataclasses. Imports inside the package are relative so that it works both as the
top-level ``runtime`` package and bundled inside the extension zip.
"""
