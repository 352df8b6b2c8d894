"""Add-on preferences (the extension issue adds the checkpoint, dependencies and LLM)."""
from __future__ import annotations

import bpy

# With the manifest at the repository root, this package is "<root>.amd_blender" and the
# preferences belong to the root package.
ROOT_PACKAGE = __package__.rpartition(".")[0]


class AMD_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ROOT_PACKAGE

    def draw(self, context) -> None:
        self.layout.label(text="AMD for Blender: text to character animation.")


classes = (AMD_AddonPreferences,)
register, unregister = bpy.utils.register_classes_factory(classes)
