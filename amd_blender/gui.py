"""The AMD tab in the 3D Viewport's sidebar (N-panel): generate, scripts, edit, rig."""
from __future__ import annotations

import textwrap

import bpy

from . import dependencies, jobs


class AMD_UL_scripts(bpy.types.UIList):
    bl_idname = "AMD_UL_scripts"

    def draw_item(self, _context, layout, _data, item, _icon, _active, _prop) -> None:
        layout.prop(item, "text", text="", emboss=False)


class AMD_UL_bone_map(bpy.types.UIList):
    bl_idname = "AMD_UL_bone_map"

    def draw_item(self, context, layout, _data, item, _icon, _active, _prop) -> None:
        target = context.scene.amd.target
        row = layout.row(align=True)
        row.label(text=item.joint)
        if target is not None and target.type == "ARMATURE":
            row.prop_search(item, "bone", target.data, "bones", text="")
        else:
            row.prop(item, "bone", text="")


def _wrapped(layout, text: str, width: int = 38) -> None:
    for line in textwrap.wrap(text, width)[:8]:
        layout.label(text=line)


def _progress(layout) -> bool:
    job = jobs.current()
    if job is None:
        return False
    box = layout.box()
    if hasattr(box, "progress"):  # Blender 4.0+
        box.progress(factor=job.fraction, type="BAR", text=job.message)
    else:
        box.label(text=f"{job.message} ({job.fraction:.0%})")
    box.operator("amd.cancel", icon="CANCEL")
    return True


_ICONS = {"INFO": "INFO", "WARNING": "ERROR", "ERROR": "CANCEL"}


def _notices(layout) -> None:
    """What the last job left to say (LLM fallback, unknown actions, why it failed)."""
    if not jobs.last_notices:
        return
    box = layout.box()
    for level, line in jobs.last_notices:
        column = box.column(align=True)
        column.alert = level == "ERROR"
        lines = textwrap.wrap(line, 44) or [""]
        column.label(text=lines[0], icon=_ICONS.get(level, "INFO"))
        for more in lines[1:6]:
            column.label(text=more, icon="BLANK1")
    if any("database is close" in line for _level, line in jobs.last_notices):
        box.operator("amd.known_actions", icon="VIEWZOOM")


class _SidebarPanel:
    """Where every AMD panel lives: View3D › Sidebar › AMD."""
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "AMD"


class AMD_PT_generate(_SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_generate"
    bl_label = "Text to Motion"

    def draw(self, context) -> None:
        settings = context.scene.amd
        layout = self.layout
        layout.prop(settings, "prompt_text")
        if settings.prompt_text is None:
            layout.prop(settings, "prompt", text="")
            if len(settings.prompt) > 38:
                _wrapped(layout.column(align=True), settings.prompt)
        row = layout.row(align=True)
        row.prop(settings, "target")
        row.operator("amd.create_armature", text="", icon="OUTLINER_OB_ARMATURE")
        layout.use_property_split = True
        layout.use_property_decorate = False
        column = layout.column(align=True)
        column.prop(settings, "lam")
        column.prop(settings, "guidance")
        column = layout.column(align=True)
        column.prop(settings, "seconds")
        column.prop(settings, "steps")
        column.prop(settings, "seed")
        layout.prop(settings, "foot_cleanup")
        layout.prop(settings, "no_prompt")
        if missing := dependencies.missing():
            box = layout.box()
            box.label(text="Needs " + ", ".join(missing), icon="ERROR")
            if not dependencies.draw_status(box):
                box.operator("amd.install_dependencies", icon="IMPORT")
        if not _progress(layout):
            layout.operator("amd.generate", icon="PLAY")
            _notices(layout)


class AMD_PT_scripts(_SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_scripts"
    bl_label = "Anatomical Scripts"
    bl_parent_id = "AMD_PT_generate"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context) -> None:
        settings = context.scene.amd
        layout = self.layout
        layout.operator("amd.decompose", icon="OUTLINER")
        layout.prop(settings, "use_scripts")
        row = layout.row()
        row.template_list("AMD_UL_scripts", "", settings, "scripts", settings, "scripts_index",
                          rows=3)
        buttons = row.column(align=True)
        buttons.operator("amd.script_add", text="", icon="ADD")
        buttons.operator("amd.script_remove", text="", icon="REMOVE")
        if len(settings.references):
            box = layout.box()
            box.label(text="Reference motions", icon="ARMATURE_DATA")
            for ref in settings.references:
                row = box.column(align=True)
                row.alert = not ref.close
                row.label(text=f"{ref.script} → {ref.motion} ({ref.similarity:.2f}"
                          + (")" if ref.close else ", not close)"),
                          icon="CHECKMARK" if ref.close else "ERROR")
                if ref.caption:
                    row.label(text=f"    “{ref.caption}”")
            box.operator("amd.known_actions", icon="VIEWZOOM")


class AMD_PT_edit(_SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_edit"
    bl_label = "Edit Existing Animation"
    bl_parent_id = "AMD_PT_generate"

    def draw(self, context) -> None:
        settings, scene = context.scene.amd, context.scene
        layout = self.layout
        layout.prop(settings, "range_source", expand=True)
        if settings.range_source == "PREVIEW":
            row = layout.row(align=True)
            row.prop(scene, "use_preview_range", text="")
            row.prop(scene, "frame_preview_start", text="Start")
            row.prop(scene, "frame_preview_end", text="End")
        row = layout.row(align=True)
        row.operator("amd.inbetween", icon="IPO_EASE_IN_OUT")
        row.operator("amd.edit_upper_body", icon="MOD_ARMATURE")


class AMD_PT_rig(_SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_rig"
    bl_label = "Retargeting"
    bl_parent_id = "AMD_PT_generate"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context) -> None:
        settings = context.scene.amd
        layout = self.layout
        layout.prop(settings, "root_motion", expand=True)
        layout.prop(settings, "floor")
        target = settings.target
        if target is None:
            layout.label(text="Choose a target armature", icon="INFO")
            return
        rig = target.amd
        row = layout.row(align=True)
        row.prop(rig, "reference_pose", text="")
        if rig.reference_pose == "FRAME":
            row.prop(rig, "reference_frame", text="Frame")
        row = layout.row()
        row.operator("amd.detect_bones", icon="VIEWZOOM")
        if rig.rig_kind:
            row.label(text=rig.rig_kind)
        if len(rig.bone_map):
            layout.template_list("AMD_UL_bone_map", "", rig, "bone_map", rig,
                                 "bone_map_index", rows=6)
            layout.prop_search(rig, "root_bone", target.data, "bones")
            _unmapped_note(layout, target)
        else:
            layout.label(text="Bones are detected when you generate", icon="INFO")


def _unmapped_note(layout, target) -> None:
    """What the bones outside the map do: they keep the reference pose, relative to their
    parent (and a new action keys them so, so no pose from an older action lingers); an
    edit keeps them as the action has them (``held_relations``)."""
    mapped = {item.bone for item in target.amd.bone_map if item.bone}
    count = sum(1 for b in target.data.bones if b.name not in mapped)
    if not count:
        return
    rig = target.amd
    pose = ("the rest pose" if rig.reference_pose == "REST"
            else f"their pose at frame {rig.reference_frame}")
    _wrapped(layout.column(align=True), f"{count} unmapped bone{'s' if count > 1 else ''} "
             f"keep {pose}, relative to their parent; edits keep them as the action has "
             "them")


classes = (AMD_UL_scripts, AMD_UL_bone_map, AMD_PT_generate, AMD_PT_scripts, AMD_PT_edit,
           AMD_PT_rig)
register, unregister = bpy.utils.register_classes_factory(classes)
