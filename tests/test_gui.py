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
    assert {"floor", "reference_pose"} <= {p for p, _ in log["props"]}
    assert not any("unmapped" in text for text, _ in log["labels"])    # all 22 bones mapped


def test_rig_panel_says_what_unmapped_bones_do(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    bpy.ops.amd.detect_bones()
    for item in target.amd.bone_map:
        if item.joint in ("l_collar", "r_collar"):
            item.bone = ""
    text = " ".join(t for t, _ in _draw(bpy, "AMD_PT_rig")["labels"])
    assert "2 unmapped bones keep the rest pose" in text
    assert "edits keep them as the action has them" in text
    target.amd.reference_pose, target.amd.reference_frame = "FRAME", 7
    log = _draw(bpy, "AMD_PT_rig")
    assert "reference_frame" in {p for p, _ in log["props"]}
    assert "keep their pose at frame 7" in " ".join(t for t, _ in log["labels"])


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
