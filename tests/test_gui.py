"""The sidebar panels draw headless (with a recording layout that checks every property,
list and operator it is given exists) in each state an animator meets."""
import threading

from support import Recorder


def _draw(bpy, panel_name):
    panel = getattr(bpy.types, panel_name)

    class Drawn:
        layout = Recorder()
    panel.draw(Drawn(), bpy.context)
    return Drawn.layout.log


PANELS = ("AMD_PT_generate", "AMD_PT_scripts", "AMD_PT_edit", "AMD_PT_rig")


def test_panels_draw_on_an_empty_scene(addon):
    import bpy
    logs = {name: _draw(bpy, name) for name in PANELS}
    assert "amd.generate" in logs["AMD_PT_generate"]["operators"]
    assert "amd.create_armature" in logs["AMD_PT_generate"]["operators"]
    assert {"prompt", "target", "lam", "guidance", "seconds", "steps", "seed"} <= {
        p for p, _ in logs["AMD_PT_generate"]["props"]}
    assert "AMD_UL_scripts" in logs["AMD_PT_scripts"]["lists"]
    assert {"amd.inbetween", "amd.edit_upper_body"} <= set(logs["AMD_PT_edit"]["operators"])
    assert ("Choose a target armature", False) in logs["AMD_PT_rig"]["labels"]


def test_rig_panel_lists_the_bone_map(addon):
    import bpy
    bpy.ops.amd.create_armature()
    bpy.ops.amd.detect_bones()
    log = _draw(bpy, "AMD_PT_rig")
    assert "AMD_UL_bone_map" in log["lists"] and "amd.detect_bones" in log["operators"]
    assert ("AMD 22-joint", False) in log["labels"]


def test_a_running_job_shows_progress_and_cancel(addon):
    import bpy
    release = threading.Event()
    job = addon.jobs.Job("Generate", lambda job: release.wait(10)).start()
    job.step(5, 50)
    try:
        log = _draw(bpy, "AMD_PT_generate")
        assert log["progress"] == [(0.1, "Generate: step 5 of 50")]
        assert "amd.cancel" in log["operators"] and "amd.generate" not in log["operators"]
    finally:
        release.set()
        job.wait(10)


def test_references_are_listed_after_decompose(addon):
    import bpy
    bpy.context.scene.amd.prompt = "a person walks forward, then waves with the right hand"
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    labels = [text for text, _ in _draw(bpy, "AMD_PT_scripts")["labels"]]
    assert any(text.startswith("walk forward → ") for text in labels)
