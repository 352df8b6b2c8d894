"""Edit Joints, Extend / Prepend and No Prompt on the real add-on (installed from its zip)
with the shipped model: kept joints' and kept frames' keys bit for bit, smooth joins,
one undo step, bad input reported with nothing changed."""
import numpy as np
import pytest

from runtime.model.joint_groups import joints_of
from runtime.motion.skeleton import HUMANML3D
from test_generate_blender import _animated_character, _curves, _rigify, _settings, rigify  # noqa: F401
from test_gui import _draw
from support import last_result


def _bone(key):
    return key[0].split('"')[1] if '"' in key[0] else None


def _changed_bones(before, after):
    return {_bone(k) for k, v in before.items() if not np.array_equal(after[k][0], v[0])}


def _assert_kept(before, after, keep):
    """Every key of the curves of bones in ``keep`` bit-exact (co and both handles)."""
    checked = 0
    for key, value in before.items():
        if _bone(key) in keep:
            for a, b in zip(after[key], value):
                np.testing.assert_array_equal(a, b, err_msg=str(key))
            checked += 1
    assert checked


def _edit(bpy, group, preview=(30, 90), prompt="a person waves with the right hand"):
    scene = bpy.context.scene
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = preview
    scene.amd.prompt, scene.amd.edit_group = prompt, group
    return bpy.ops.amd.edit_joints()


@pytest.mark.parametrize("group", ["LEFT_ARM", "HEAD", "LEGS"])
def test_a_group_edit_keeps_every_other_joint_bit_exact(addon, group):
    import bpy
    target, original = _animated_character(bpy)
    before = _curves(addon, original, target)
    assert _edit(bpy, group) == {"FINISHED"}
    edited = target.animation_data.action
    assert edited != original and original.use_fake_user
    after = _curves(addon, edited, target)
    names = {HUMANML3D.names[j] for j in joints_of([group.lower()])}
    _assert_kept(before, after, {b.name for b in target.pose.bones} - names)
    changed = _changed_bones(before, after)
    assert changed and changed <= names, changed
    if group != "LEGS":       # the root path is kept unless the legs are edited
        assert "pelvis" not in changed
    for key, value in _curves(addon, original, target).items():     # the original action
        for a, b in zip(value, before[key]):
            np.testing.assert_array_equal(a, b)


def test_custom_joints_and_the_upper_body_preset(addon):
    import bpy
    target, original = _animated_character(bpy)
    before = _curves(addon, original, target)
    settings = bpy.context.scene.amd
    for name in ("r_elbow", "r_wrist"):
        settings.edit_joints[HUMANML3D.index(name)] = True
    assert _edit(bpy, "CUSTOM") == {"FINISHED"}
    after = _curves(addon, target.animation_data.action, target)
    _assert_kept(before, after, {b.name for b in target.pose.bones} - {"r_elbow", "r_wrist"})
    assert _changed_bones(before, after) <= {"r_elbow", "r_wrist"}
    # the upper-body preset is Edit Upper Body, key for key
    target.animation_data.action = original
    assert _edit(bpy, "UPPER_BODY") == {"FINISHED"}
    preset = _curves(addon, target.animation_data.action, target)
    target.animation_data.action = original
    assert bpy.ops.amd.edit_upper_body() == {"FINISHED"}
    upper = _curves(addon, target.animation_data.action, target)
    assert preset.keys() == upper.keys()
    for key in preset:
        for a, b in zip(preset[key], upper[key]):
            np.testing.assert_array_equal(a, b)


def test_the_shortest_extend_by_the_panel_allows_works_both_ways(addon):
    """Extend By went down to 0.05 s, one frame at 20 fps: Prepend failed ("the duration is
    shorter than two frames") and Extend wrote a single frame (QA, session 25). The
    field's least is the model's two frames, as Duration's, and both edits add them."""
    import bpy
    target, original = _animated_character(bpy, seconds=3.0)
    settings = bpy.context.scene.amd
    settings.extend_seconds = 0.01
    assert settings.extend_seconds == pytest.approx(0.1)             # clamped by the field
    low, high = (int(f) for f in original.frame_range)
    for before in (False, True):
        target.animation_data.action = original
        assert bpy.ops.amd.extend(before=before, move_into_range=True) == {"FINISHED"}
        first, last = (int(f) for f in target.animation_data.action.frame_range)
        assert (last - first) - (high - low) >= 2, (before, first, last, low, high)


@pytest.mark.parametrize("before, move", [(False, True), (True, True), (True, False)])
def test_extend_and_prepend_keep_every_key_and_join_smoothly(addon, before, move, capfd):
    import bpy
    target, original = _animated_character(bpy, seconds=3.0)
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    low, high = (int(round(f)) for f in original.frame_range)
    start_before = scene.frame_start
    scene.frame_end = high              # the take fills the scene: new frames grow it
    old = _curves(addon, original, target)
    scene.amd.prompt, scene.amd.extend_seconds = "a person jumps", 1.5
    assert bpy.ops.amd.extend(before=before, move_into_range=move) == {"FINISHED"}
    edited = target.animation_data.action
    assert edited != original
    new = _curves(addon, edited, target)
    added = int(round(1.5 * fps))
    # A Prepend past frame 0 moves the new action later so that it starts where the scene
    # does (frames before 0 never play: no scene can start there); or, not moved, says so.
    hidden = before and low - added < 0
    assert hidden == before      # the take starts at frame 1: 1.5 s before it is below 0
    offset = start_before - (low - added) if hidden and move else 0
    for key, (co, left, right) in old.items():
        co2 = new[key][0]
        kept = (co2[:, 0] >= low + offset) & (co2[:, 0] <= high + offset)
        np.testing.assert_array_equal(co2[kept], co + [offset, 0])     # bit-exact values
        for handle, moved in ((left, new[key][1]), (right, new[key][2])):
            np.testing.assert_allclose(moved[kept], handle + [offset, 0], atol=1e-4)
        fresh = co2[~kept, 0]
        if "rotation" not in key[0] and not len(fresh):
            continue      # a constant location (an unmapped bone's offset) holds its value
        assert len(fresh) == added, key
        assert (fresh < low + offset).all() if before else (fresh > high).all()
        steps = np.abs(np.diff(co2[:, 1]))
        border = (np.searchsorted(co2[:, 0], low + offset) - 1 if before
                  else np.searchsorted(co2[:, 0], high))
        assert steps[border] <= max(np.abs(np.diff(co[:, 1])).max() * 2.0, 1e-3), key
    # the scene's range takes the new frames in (Blender's scenes start at frame 0 at most)
    if before:
        assert scene.frame_start == (start_before if move else max(0, low - added))
        assert scene.frame_end >= high + offset
    else:
        assert scene.frame_end >= high + added
    levels = [level for level, _line in addon.jobs.last_notices]
    # A warning stays in the panel's notices; an Info report goes to the status bar (and,
    # headless, to stdout).
    report = " ".join(line for _level, line in addon.jobs.last_notices) + capfd.readouterr().out
    assert ("WARNING" in levels) == (hidden and not move), addon.jobs.last_notices
    if hidden and not move:
        assert f"frames {low - added}..-1 lie before frame 0" in report
    # and says so, as Generate does (Extend grew it silently: QA, session 26)
    grown_to = high + (offset if before else added)
    if grown_to > high:
        assert f"end frame moved from {high} to {grown_to}" in report, report
    assert "moved from 1 to -" not in report
    if hidden and move:
        assert f"starts {offset} frames later than the original, at frame {start_before}" in report
        assert original.frame_range[0] == low                     # the original is as it was


@pytest.mark.parametrize("before", [False, True])
def test_extend_checks_its_feet_against_the_floor_of_the_frames_it_continues(addon, before,
                                                                            monkeypatch):
    """Extend and Prepend warn of a new foot deeper than the kept animation's lowest foot,
    as the in-between does (``pops_checked(kept_floor=...)``, whose warning
    ``test_retarget_imported`` checks): the floor passed is that of the kept frames read,
    the ``CONTEXT_SECONDS`` the model continues, as Blender plays them."""
    import bpy
    target, original = _animated_character(bpy, seconds=3.0)
    low, high = (int(round(f)) for f in original.frame_range)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    margin = int(round(addon.operators.CONTEXT_SECONDS * fps))
    context = np.arange(low, low + margin) if before else np.arange(high + 1 - margin, high + 1)
    mapping, _, _ = addon.rig.bone_map_of(target)
    feet = [target.pose.bones[mapping[HUMANML3D.names[j]]] for j in (7, 8, 10, 11)]
    lowest = np.inf
    for frame in context:
        bpy.context.scene.frame_set(int(frame))
        lowest = min(lowest, min((target.matrix_world @ b.head).z for b in feet))
    seen = []
    check = addon.operators.pops_checked

    def spy(*args, **kwargs):
        seen.append(kwargs.get("kept_floor"))
        return check(*args, **kwargs)
    monkeypatch.setattr(addon.operators, "pops_checked", spy)
    bpy.context.scene.amd.extend_seconds = 1.0
    assert bpy.ops.amd.extend(before=before, move_into_range=False) == {"FINISHED"}
    assert len(seen) == 1 and seen[0] == pytest.approx(lowest, abs=1e-5)


def test_edits_on_a_rigify_generated_rig(addon, rigify):  # noqa: F811
    import bpy
    target = _rigify(bpy, generate=True)
    _settings(bpy, target, seconds=5.0)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    original = target.animation_data.action
    before = _curves(addon, original, target)
    mapping, _, _ = addon.rig.bone_map_of(target)
    arm = {mapping[n] for n in ("l_collar", "l_shoulder", "l_elbow", "l_wrist")}
    assert _edit(bpy, "LEFT_ARM") == {"FINISHED"}
    after = _curves(addon, target.animation_data.action, target)
    _assert_kept(before, after, {b.name for b in target.pose.bones} - arm)
    changed = _changed_bones(before, after)
    assert changed and changed <= arm, changed
    target.animation_data.action = original
    low, high = (int(round(f)) for f in original.frame_range)
    assert bpy.ops.amd.extend() == {"FINISHED"}
    extended = _curves(addon, target.animation_data.action, target)
    for key, (co, _l, _r) in before.items():
        co2 = extended[key][0]
        np.testing.assert_array_equal(co2[co2[:, 0] <= high], co)
        assert co2[-1, 0] > high


def test_one_undo_step_each(addon):
    import bpy
    target, original = _animated_character(bpy, seconds=3.0)
    name, original_name = target.name, original.name      # undo rebuilds the data
    for run in (lambda: _edit(bpy, "ARMS", preview=(20, 40)), lambda: bpy.ops.amd.extend()):
        bpy.ops.ed.undo_push(message="before")
        actions = set(bpy.data.actions.keys())
        assert run() == {"FINISHED"}
        bpy.ops.ed.undo_push(message="edit")
        assert set(bpy.data.actions.keys()) != actions
        bpy.ops.ed.undo()
        assert set(bpy.data.actions.keys()) == actions
        target = bpy.data.objects[name]
        assert target.animation_data.action.name == original_name


def test_bad_input_is_reported_and_changes_nothing(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    settings = _settings(bpy, target, seconds=3.0)
    with pytest.raises(RuntimeError, match="no action to extend"):
        bpy.ops.amd.extend()
    with pytest.raises(RuntimeError, match="no action to prepend"):
        bpy.ops.amd.extend(before=True)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    actions = set(bpy.data.actions.keys())
    with pytest.raises(RuntimeError, match="Tick at least one joint"):
        _edit(bpy, "CUSTOM")
    settings.prompt = "  "
    with pytest.raises(RuntimeError, match="prompt is empty"):
        bpy.ops.amd.extend()
    with pytest.raises(RuntimeError, match="prompt is empty"):
        _edit(bpy, "HEAD", preview=(20, 40), prompt="  ")
    assert set(bpy.data.actions.keys()) == actions


def test_no_prompt_is_an_explicit_choice(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    settings = _settings(bpy, target, prompt="")
    with pytest.raises(RuntimeError, match="prompt is empty"):
        bpy.ops.amd.generate()
    assert target.animation_data is None or target.animation_data.action is None
    settings.no_prompt = True
    assert bpy.ops.amd.generate() == {"FINISHED"}
    result, _ = last_result()
    assert result.scripts == [] and result.branch_rate == 0.0
    settings.prompt = "a person jumps"        # ignored while No Prompt is on
    assert bpy.ops.amd.generate() == {"FINISHED"}
    again, _ = last_result()
    np.testing.assert_array_equal(again.features, result.features)


def test_the_panels_offer_them(addon):
    import bpy
    edit = _draw(bpy, "AMD_PT_edit_joints")
    assert "amd.edit_joints" in edit["operators"]
    assert "edit_group" in {p for p, _ in edit["props"]}
    bpy.context.scene.amd.edit_group = "CUSTOM"
    assert sum(p == "edit_joints" for p, _ in _draw(bpy, "AMD_PT_edit_joints")["props"]) == 22
    assert "amd.extend" in _draw(bpy, "AMD_PT_extend")["operators"]
    assert "no_prompt" in {p for p, _ in _draw(bpy, "AMD_PT_generate")["props"]}
