"""The AMD tab in the 3D Viewport's sidebar (N-panel)."""
from __future__ import annotations

import bpy


class AMD_PT_generate(bpy.types.Panel):
    bl_idname = "AMD_PT_generate"
    bl_label = "Text to Motion"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "AMD"

    def draw(self, context) -> None:
        settings = context.scene.amd
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(settings, "prompt", text="")
        layout.prop(settings, "target")
        column = layout.column(align=True)
        column.prop(settings, "lam")
        column.prop(settings, "guidance")
        column = layout.column(align=True)
        column.prop(settings, "seconds")
        column.prop(settings, "steps")
        column.prop(settings, "seed")


classes = (AMD_PT_generate,)
register, unregister = bpy.utils.register_classes_factory(classes)
