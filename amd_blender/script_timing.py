"""Timing per script in the panel: each script's Start and Duration (seconds, shown in the
scene's frames from the current frame, where Generate puts the motion), equal shares by
default. Off, Generate gives the scripts equal shares (the pipeline generates each share
from its own script, ``GenerationRequest.compose_scripts``); on, it passes the spans
(``runtime.text.timing``) with the edited scripts, and each span is generated from its own
script (``runtime.model.span_composition``)."""
from __future__ import annotations

import bpy

from . import gui


def _fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def scene_frames(scene, start_s: float, duration_s: float) -> tuple[int, int]:
    """The scene frames a span runs between: from the frame it starts on to the one it
    ends on (where the next consecutive span starts)."""
    fps, origin = _fps(scene), scene.frame_current
    return origin + round(start_s * fps), origin + round((start_s + duration_s) * fps)


def _rows(settings):
    return [row for row in settings.scripts if row.text.strip()]


def equal_shares(settings) -> list[tuple[float, float]]:
    """(start, duration) in seconds per script row with text: the default."""
    from ..runtime.text.timing import equal_spans
    rows = _rows(settings)
    return [(s.start_s, s.duration_s)
            for s in equal_spans([r.text for r in rows], settings.seconds)]


def set_equal_shares(settings) -> None:
    for row, (start, duration) in zip(_rows(settings), equal_shares(settings)):
        row.start, row.duration = start, duration


def timing_of(settings):
    """The request's ``timing``: None (equal shares) unless Timing per Script is on with
    the edited scripts."""
    from ..runtime.text.timing import ScriptSpan
    if not (settings.use_scripts and settings.use_timing) or settings.no_prompt:
        return None
    return tuple(ScriptSpan(" ".join(r.text.split()), r.start, r.duration)
                 for r in _rows(settings)) or None


class AMD_OT_timing_equal_shares(bpy.types.Operator):
    """Give the scripts equal consecutive shares of the Duration again"""
    bl_idname = "amd.timing_equal_shares"
    bl_label = "Equal Shares"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context) -> bool:
        return bool(_rows(context.scene.amd))

    def execute(self, context) -> set[str]:
        set_equal_shares(context.scene.amd)
        return {"FINISHED"}


class AMD_PT_script_timing(gui._SidebarPanel, bpy.types.Panel):
    bl_idname = "AMD_PT_script_timing"
    bl_label = "Timing"
    bl_parent_id = "AMD_PT_scripts"

    def draw(self, context) -> None:
        settings, scene = context.scene.amd, context.scene
        layout = self.layout
        rows = _rows(settings)
        if not rows:
            layout.label(text="Decompose the prompt to time its scripts")
            return
        layout.prop(settings, "use_timing")
        timed = settings.use_timing and settings.use_scripts
        shares = equal_shares(settings)
        for row, (start, duration) in zip(rows, shares):
            box = layout.box()
            box.label(text=row.text)
            if timed:
                line = box.row(align=True)
                line.prop(row, "start")
                line.prop(row, "duration")
                start, duration = row.start, row.duration
            first, last = scene_frames(scene, start, duration)
            column = box.column()
            column.alert = timed and start + duration > settings.seconds + 1e-6
            column.label(text=f"frames {first}–{last}" + ("" if timed else " (equal share)")
                         + (", past the Duration" if column.alert else ""))
        if timed:
            layout.operator("amd.timing_equal_shares", icon="ALIGN_JUSTIFY")


classes = (AMD_OT_timing_equal_shares, AMD_PT_script_timing)
register, unregister = bpy.utils.register_classes_factory(classes)
