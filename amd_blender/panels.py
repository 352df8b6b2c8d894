"""The newer sub-panels: Variations (under Text to Motion), Edit Joints (presets or picked
joints) and Extend / Prepend (under Edit Existing Animation). Beside ``gui``, which holds
the main panels."""
from __future__ import annotations

import bpy

from . import gui

# The custom picker, laid out as a body: (label, joint names) per row.
_PICKER_ROWS = (("Head", ("head", "neck")),
                ("Arms", ("r_wrist", "r_elbow", "r_shoulder", "r_collar",
                          "l_collar", "l_shoulder", "l_elbow", "l_wrist")),
                ("Spine", ("spine3", "spine2", "spine1")),
                ("Legs", ("r_hip", "pelvis", "l_hip")),
                ("", ("r_knee", "l_knee")),
                ("Feet", ("r_ankle", "r_foot", "l_foot", "l_ankle")))


class AMD_PT_edit_joints(gui._SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_edit_joints"
    bl_label = "Edit Joints"
    bl_parent_id = "AMD_PT_edit"

    def draw(self, context) -> None:
        from ..runtime.motion.skeleton import HUMANML3D
        settings = context.scene.amd
        layout = self.layout
        layout.prop(settings, "edit_group")
        if settings.edit_group == "CUSTOM":
            column = layout.column(align=True)
            for label, names in _PICKER_ROWS:
                row = column.row(align=True)
                if label:
                    row.label(text=label)
                for name in names:
                    row.prop(settings, "edit_joints", index=HUMANML3D.index(name),
                             text=name, toggle=True)
        layout.operator("amd.edit_joints", icon="BONE_DATA")


class AMD_PT_extend(gui._SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_extend"
    bl_label = "Extend"
    bl_parent_id = "AMD_PT_edit"

    def draw(self, context) -> None:
        layout = self.layout
        layout.prop(context.scene.amd, "extend_seconds")
        row = layout.row(align=True)
        row.operator("amd.extend", text="Prepend", icon="TRIA_LEFT").before = True
        row.operator("amd.extend", text="Extend", icon="TRIA_RIGHT").before = False


class AMD_PT_variations(gui._SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_variations"
    bl_label = "Variations"
    bl_parent_id = "AMD_PT_generate"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context) -> None:
        from .variations import ghosts_of
        settings = context.scene.amd
        layout = self.layout
        row = layout.row(align=True)
        row.prop(settings, "variations")
        row.operator("amd.generate_variations", text="Generate", icon="PLAY")
        ghosts = ghosts_of(settings.target) if settings.target is not None else []
        if not ghosts:
            return
        box = layout.box()
        for ghost in ghosts:
            row = box.row(align=True)
            row.label(text=ghost.name, icon="OUTLINER_OB_ARMATURE")
            row.operator("amd.keep_variation", text="Keep").index = ghost.get("amd_variation", 1)
        box.operator("amd.discard_variations", icon="TRASH")


classes = (AMD_PT_variations, AMD_PT_edit_joints, AMD_PT_extend)
register, unregister = bpy.utils.register_classes_factory(classes)
