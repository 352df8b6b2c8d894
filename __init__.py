"""AMD for Blender: the extension's root package.

The repository root is the extension (its manifest sits beside this file); the add-on
itself lives in ``amd_blender`` and the bpy-free core in ``runtime``.
"""


def register() -> None:
    from .amd_blender import register as register_addon
    register_addon()


def unregister() -> None:
    from .amd_blender import unregister as unregister_addon
    unregister_addon()
