"""Generate Variations on the real add-on: N candidates from one batched run shown as
ghost copies beside the target, Keep gives the target the chosen one, and neither Keep
nor Discard leaves any object, action, collection or other data behind."""
import numpy as np
import pytest

from test_generate_blender import _rigify, _settings, rigify  # noqa: F401
from test_gui import _draw
from support import last_result

KINDS = ("objects", "actions", "armatures", "collections", "meshes", "materials")


def _data(bpy):
    return {kind: set(getattr(bpy.data, kind).keys()) for kind in KINDS}


def _variations(bpy, target, count=3):
    settings = _settings(bpy, target, seconds=2.0)
    settings.variations = count
    bpy.context.scene.frame_set(1)
    return bpy.ops.amd.generate_variations()


def test_keep_one_and_nothing_else_is_left(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    before = _data(bpy)
    assert _variations(bpy, target) == {"FINISHED"}
    assert target.animation_data is None or target.animation_data.action is None  # untouched
    ghosts = addon.variations.ghosts_of(target)
    assert [g.get("amd_variation") for g in ghosts] == [1, 2, 3]
    assert all(g.data == target.data for g in ghosts)              # no new armature data
    actions = [g.animation_data.action for g in ghosts]
    assert len(set(actions)) == 3
    xs = [tuple(g.delta_location) for g in ghosts]
    assert len(set(xs)) == 3                                        # side by side
    results, _ = last_result()
    assert len({r.features.tobytes() for r in results}) == 3        # three different motions
    logged = _draw(bpy, "AMD_PT_variations")["operators"]
    assert logged.count("amd.keep_variation") == 3 and "amd.discard_variations" in logged
    with pytest.raises(RuntimeError, match="already shows variations"):
        bpy.ops.amd.generate_variations()
    chosen = actions[1]
    keys = {(fc.data_path, fc.array_index): np.array([k.co[1] for k in fc.keyframe_points])
            for fc in addon.keyframes.fcurves_for(chosen, ghosts[1])}
    assert addon.jobs.last_notices[-1][0] == "ERROR"
    assert bpy.ops.amd.keep_variation(index=2) == {"FINISHED"}
    # the panel says what Keep did, no longer the refusal before it
    ((level, line),) = addon.jobs.last_notices
    assert level == "INFO" and line.startswith("Kept variation 2"), line
    after = _data(bpy)
    kept = after["actions"] - before["actions"]
    assert len(kept) == 1 and target.animation_data.action.name in kept
    assert {k: v for k, v in after.items() if k != "actions"} == {
        k: v for k, v in before.items() if k != "actions"}
    for fc in addon.keyframes.fcurves_for(target.animation_data.action, target):
        np.testing.assert_array_equal([k.co[1] for k in fc.keyframe_points], keys[fc.data_path, fc.array_index])
    assert all(a.users > 0 for a in bpy.data.actions)               # no orphan
    assert not addon.variations.ghosts_of(target)


def test_discard_leaves_the_file_as_it_was(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    _settings(bpy, target, seconds=2.0)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    mine = target.animation_data.action
    fake = mine.use_fake_user
    before = _data(bpy)
    assert _variations(bpy, target, count=2) == {"FINISHED"}
    assert target.animation_data.action == mine and mine.use_fake_user == fake
    assert bpy.ops.amd.discard_variations() == {"FINISHED"}
    assert _data(bpy) == before
    assert target.animation_data.action == mine and mine.use_fake_user == fake
    assert [line for _level, line in addon.jobs.last_notices] == [
        f"Variations of {target.name!r} discarded"]
    with pytest.raises(RuntimeError, match="No variations are shown"):
        bpy.ops.amd.discard_variations()
    with pytest.raises(RuntimeError, match="No variation 1 is shown"):
        bpy.ops.amd.keep_variation(index=1)
    assert [level for level, _line in addon.jobs.last_notices] == ["ERROR"]


def test_one_undo_step_and_bad_input(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    name = target.name
    settings = _settings(bpy, target, seconds=2.0)
    settings.variations = 2
    before = _data(bpy)
    settings.prompt = " "
    with pytest.raises(RuntimeError, match="prompt is empty"):
        bpy.ops.amd.generate_variations()
    assert _data(bpy) == before
    settings.prompt = "a person jumps"
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.amd.generate_variations() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="variations")
    bpy.ops.ed.undo()
    assert _data(bpy) == before
    assert not addon.variations.ghosts_of(bpy.context.scene.amd.target)


@pytest.mark.parametrize("then", ["keep", "discard"])
def test_renaming_the_target_keeps_its_variations_its_own(addon, then):
    """An animator tidying the outliner renames the target while its variations are
    shown: Keep and Discard still find them (the ghosts' tag points at the target, not at
    its name), and nothing is left in the file (QA, session 25: "No variation 1 is shown
    for 'Hero'", the ghosts and their actions stranded)."""
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    before = _data(bpy)
    assert _variations(bpy, target, count=2) == {"FINISHED"}
    target.name = "Hero"
    assert [g.get("amd_variation") for g in addon.variations.ghosts_of(target)] == [1, 2]
    if then == "keep":
        assert bpy.ops.amd.keep_variation(index=1) == {"FINISHED"}
        assert target.animation_data.action is not None
    else:
        assert bpy.ops.amd.discard_variations() == {"FINISHED"}
    after = _data(bpy)
    before["objects"] = {"Hero" if n == "AMD Character" else n for n in before["objects"]}
    assert {k: v for k, v in after.items() if k != "actions"} == {
        k: v for k, v in before.items() if k != "actions"}
    assert len(after["actions"] - before["actions"]) == (then == "keep")
    # a ghost saved before the tag pointed at the target carries its name
    ghost = target.copy()
    bpy.context.scene.collection.objects.link(ghost)
    ghost["amd_variation_of"], ghost["amd_variation"] = "Hero", 1
    assert addon.variations.ghosts_of(target) == [ghost]


def test_variations_of_a_rigify_rig(addon, rigify):  # noqa: F811
    import bpy
    target = _rigify(bpy, generate=True)
    before = _data(bpy)
    assert _variations(bpy, target, count=2) == {"FINISHED"}
    ghosts = addon.variations.ghosts_of(target)
    for ghost in ghosts:     # the copy's constraints follow its own bones, not the target's
        targets = {c.target for b in ghost.pose.bones for c in b.constraints
                   if getattr(c, "target", None) is not None}
        assert target not in targets
    bpy.context.scene.frame_set(20)
    hands = [tuple(g.matrix_world @ g.pose.bones["DEF-hand.L"].head) for g in ghosts]
    spacing = np.array(ghosts[1].delta_location) - np.array(ghosts[0].delta_location)
    apart = np.array(hands[1]) - np.array(hands[0])
    # two different motions: neither the same pose moved by the spacing, nor one place
    assert np.linalg.norm(apart - spacing) > 1e-3 and np.linalg.norm(apart) > 1e-3
    assert bpy.ops.amd.discard_variations() == {"FINISHED"}
    assert _data(bpy) == before
