"""Timing per script in Blender: after Decompose each script shows its span in the scene's
frames (equal shares by default, Generate then passes no timing); with Timing per Script
each row gets Start and Duration, and Generate passes those spans to the runtime."""
import importlib

import pytest

from support import draw_panel

PROMPT = "a person walks forward, then waves with the right hand"


def _decomposed(bpy, seconds=5.0):
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_set(1)
    settings = scene.amd
    settings.prompt, settings.seconds, settings.steps = PROMPT, seconds, 2
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    assert [s.text for s in settings.scripts] == ["walk forward", "wave with the right hand"]
    return settings


def _labels(bpy):
    return [text for text, _ in draw_panel(bpy, "AMD_PT_script_timing")["labels"]]


def test_timing_panel_before_and_after_decompose(addon):
    import bpy
    assert _labels(bpy) == ["Decompose the prompt to time its scripts"]
    settings = _decomposed(bpy)
    labels = _labels(bpy)
    assert "frames 1–61 (equal share)" in labels and "frames 61–121 (equal share)" in labels
    assert addon.properties.generation_request(bpy.context).timing is None


def test_timed_rows_draw_start_and_duration_and_generate_passes_them(addon):
    import bpy
    from runtime.text.timing import ScriptSpan
    settings = _decomposed(bpy)
    settings.use_timing = True                      # starts from the equal shares
    assert [(s.start, s.duration) for s in settings.scripts] == [(0.0, 2.5), (2.5, 2.5)]
    walk, wave = settings.scripts
    walk.duration, wave.start, wave.duration = 3.0, 3.0, 2.0
    log = draw_panel(bpy, "AMD_PT_script_timing")
    assert [p for p, _ in log["props"]].count("start") == 2
    assert [p for p, _ in log["props"]].count("duration") == 2
    assert ("frames 1–73", False) in log["labels"] and ("frames 73–121", False) in log["labels"]
    assert "amd.timing_equal_shares" in log["operators"]
    request = addon.properties.generation_request(bpy.context)
    assert [(s.script, s.start_s, s.duration_s) for s in request.timing] == [
        ("walk forward", 0.0, 3.0), ("wave with the right hand", 3.0, 2.0)]
    request.validate()

    # Generate hands exactly these spans to the pipeline.
    runtime = importlib.import_module(addon.__name__.rsplit(".", 1)[0] + ".runtime.pipeline")
    seen, original = [], runtime.AMDPipeline.generate

    def spy(self, request, on_step=None):
        seen.append(request.timing)
        return original(self, request, on_step)

    runtime.AMDPipeline.generate = spy
    try:
        bpy.ops.amd.create_armature()
        settings.target = bpy.context.scene.amd.target
        assert bpy.ops.amd.generate() == {"FINISHED"}
    finally:
        runtime.AMDPipeline.generate = original
    assert [[(s.script, s.start_s, s.duration_s) for s in t] for t in seen] == [
        [("walk forward", 0.0, 3.0), ("wave with the right hand", 3.0, 2.0)]]
    assert ScriptSpan  # the runtime's own type, also outside Blender


def test_a_span_past_the_duration_is_shown_and_refused(addon):
    import bpy
    settings = _decomposed(bpy)
    settings.use_timing = True
    settings.scripts[1].duration = 4.0              # 2.5 + 4 > 5 s
    assert ("frames 61–157, past the Duration", True) in \
        draw_panel(bpy, "AMD_PT_script_timing")["labels"]
    bpy.ops.amd.create_armature()
    settings.target = bpy.context.scene.amd.target
    with pytest.raises(RuntimeError, match="ends at 6.5 s, after the motion's 5 s"):
        bpy.ops.amd.generate()
    assert bpy.ops.amd.timing_equal_shares() == {"FINISHED"}
    assert [(s.start, s.duration) for s in settings.scripts] == [(0.0, 2.5), (2.5, 2.5)]
