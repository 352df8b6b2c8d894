"""Generate, in-between and upper-body editing on rigs of every kind, on the real add-on
installed from its zip, with the shipped model (few denoising steps keep it quick).

What "follows" means here: the shipped model is small and its skeletons are not rigid
(bone lengths vary by ~15% over a clip), so no rig can put every joint exactly where the
model did. What a retarget can and must do is (1) point every single-child bone exactly
along the generated bone and (2) leave the rig where the retargeting maths says, which
Blender's own evaluation is checked against. Positions on real mocap (rigid bones) are
checked to 1 cm in test_retarget.py; the world-space error here is printed.
"""
import math

import numpy as np
import pytest

from runtime.retarget.retarget import resample, solved_leg_joints, to_blender
from runtime.motion.skeleton import HUMANML3D
from support import last_result

SINGLE_CHILD_BONES = [j for j in range(1, 22)
                      if j not in (1, 2, 3, 13, 14, 12)]  # bones leaving the pelvis or spine3


def _settings(bpy, target, seconds=2.0, steps=4, prompt="a person walks forward"):
    s = bpy.context.scene.amd
    s.prompt, s.seconds, s.steps, s.seed, s.target = prompt, seconds, steps, 3, target
    s.use_scripts = False
    return s


def _fps(bpy):
    return bpy.context.scene.render.fps / bpy.context.scene.render.fps_base


def _heads(bpy, obj, names, frames):
    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        out.append([tuple(obj.matrix_world @ obj.pose.bones[n].head) for n in names])
    return np.array(out)                                                     # (F, K, 3)


def _check_follows(bpy, addon, obj, start, *, heads_of=None):
    """Angles (deg) between the rig's and the model's single-child bones, and positions.

    On frames where a leg was solved onto the clean-up's planted feet
    (``Retargeted.legs_solved``) that leg's thigh, shin and foot reach the planted joint
    with the rig's own lengths instead of following the model's (whose lengths vary frame
    to frame): their angles count as 0 there; ``_check_planted_feet`` checks those frames
    by where the feet are. Every other bone, and those bones on every other frame, keeps
    the direction check."""
    result, retargeted = last_result()
    mapping, _, _ = addon.rig.bone_map_of(obj)
    heads_of = heads_of or {}         # rigs whose deforming bones are not the mapped ones
    names = [heads_of.get(j) or mapping[j] for j in HUMANML3D.names]
    frames = start + np.arange(len(retargeted.rotations))
    rig = _heads(bpy, obj, names, frames)
    generated = to_blender(resample(result.joints, 20, _fps(bpy)))          # (F, 22, 3)
    angles = []
    for j in SINGLE_CHILD_BONES:
        p = HUMANML3D.parents[j]
        a, b = rig[:, j] - rig[:, p], generated[:, j] - generated[:, p]
        cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        angles.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    angles = np.array(angles)
    exempt = solved_leg_joints(retargeted.legs_solved, len(frames))
    parents = [HUMANML3D.parents[j] for j in SINGLE_CHILD_BONES]
    solved = exempt[:, parents].T                                          # (bones, F)
    if solved.any():
        print(f"{obj.name}: solved leg bones on solved frames up to {angles[solved].max():.1f}° "
              f"off the model's directions ({solved.any(0).mean():.0%} of frames)")
    angles = np.where(solved, 0.0, angles)
    scale = retargeted.scale * obj.matrix_world.to_scale()[0]
    placed = generated * scale
    offset = (rig[:, 0] - placed[:, 0]).mean(0)
    error = np.linalg.norm(rig - placed - offset, axis=-1) / scale           # motion metres
    print(f"{obj.name}: single-child bone angle max {angles.max():.3f}°, joint positions "
          f"mean {error.mean() * 100:.1f} cm, max {error.max() * 100:.1f} cm (model scale)")
    worst = {HUMANML3D.names[j]: round(float(a), 1) for j, a in zip(SINGLE_CHILD_BONES, angles.max(1))
             if a.max() > 1.0}
    if worst:
        print(f"  bones over 1°: {worst}")
    return angles, error, rig


def _check_planted_feet(bpy, addon, obj, rig, label):
    """Distances (model metres) of the rig's foot joints from the cleaned joints on the
    frames where the clean-up planted them (at the scene rate, by nearest model frame, as
    Generate passes them), the joints placed as the retarget places them (its scale, then
    one offset for the clip, fitted on the planted feet: a rig whose hips sit elsewhere on
    its legs, Rigify's, keeps its feet on the feet's path)."""
    from runtime.retarget.retarget import planted_at
    result, retargeted = last_result()
    assert result.foot_cleanup is not None and retargeted.legs_solved is not None
    frames = len(rig)
    times = np.arange(frames) * 20 / _fps(bpy)
    planted = planted_at(result.foot_cleanup.planted, times)[:, [0, 2, 1, 3]] == 1.0
    # Where a toe holds its place the solve puts the ankle at the rig's foot length from
    # it (the rig's foot is longer or shorter than the model's): the toe is what is
    # planted there, so the ankle of that foot is not measured.
    planted[:, :2] &= ~planted[:, 2:]
    feet = [7, 8, 10, 11]                                # l/r ankle, l/r toe
    scale = retargeted.scale * obj.matrix_world.to_scale()[0]
    placed = to_blender(resample(result.joints, 20, _fps(bpy)))[:frames] * scale
    # (the median: a few frames where the rig's stretched leg cannot reach its place
    # must not shift the offset for all the others)
    offset = np.median((rig[:, feet] - placed[:, feet])[planted], axis=0)
    error = np.linalg.norm(rig[:, feet] - placed[:, feet] - offset, axis=-1)[planted] / scale
    # how straight the leg of each measured foot is (1: fully stretched, out of reach)
    legs = [(1, 4, 7), (2, 5, 8)] * 2
    stretch = np.stack([np.linalg.norm(rig[:, a] - rig[:, h], axis=-1)
                        / (np.linalg.norm(rig[:, k] - rig[:, h], axis=-1)
                           + np.linalg.norm(rig[:, a] - rig[:, k], axis=-1))
                        for h, k, a in legs], 1)[planted]
    _check_planted_feet.stretch = stretch
    print(f"{label}: planted feet vs cleaned joints via Generate: mean {error.mean() * 100:.2f} "
          f"cm, max {error.max() * 100:.2f} cm, {(error < 0.01).mean():.1%} under 1 cm "
          f"({planted.sum()} planted foot-frames)")
    return error


def _predicted(addon, obj, frames_first):
    """The retargeter's own armature-space heads for the mapped bones."""
    _, retargeted = last_result()
    rest = addon.rig.rig_rest(obj)
    mapping, _, _ = addon.rig.bone_map_of(obj)
    return retargeted.heads[:, [rest.index(mapping[j]) for j in HUMANML3D.names]]


def _armature_heads(bpy, obj, names, frames):
    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        out.append([tuple(obj.pose.bones[n].head) for n in names])
    return np.array(out)


# --------------------------------------------------------------------------- rigs
def _mixamo_rig(bpy):
    """A Mixamo-named rig as an FBX import gives it: A-pose arms, 'mixamorig:' prefix,
    bones in centimetres under an object scaled 0.01, every bone's Y axis along the bone
    but rolled differently from Blender's defaults."""
    from runtime.retarget.retarget import to_blender as tb
    from runtime.motion.pose import rest_offsets
    from runtime.retarget.rig_map import MIXAMO
    offsets = tb(rest_offsets(np.asarray(HUMANML3D.bone_lengths))) * 100.0
    heads = np.zeros((22, 3))
    for j, p in enumerate(HUMANML3D.parents):
        if p >= 0:
            heads[j] = heads[p] + offsets[j]
    heads[:, 2] += 94.0
    for chain, sign in (((16, 18, 20), 1), ((17, 19, 21), -1)):        # arms 40° down
        c, s = math.cos(math.radians(40)), math.sin(math.radians(40))
        base = heads[chain[0]].copy()
        for j in chain:
            d = heads[j] - base
            heads[j] = base + [d[0] * c, d[1], -abs(d[0]) * s * 1 + d[2]]
    data = bpy.data.armatures.new("Mixamo")
    obj = bpy.data.objects.new("Mixamo", data)
    bpy.context.scene.collection.objects.link(obj)
    obj.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    children = {j: [c for c, p in enumerate(HUMANML3D.parents) if p == j] for j in range(22)}
    bones = {}
    for j, name in enumerate(HUMANML3D.names):
        bone = data.edit_bones.new("mixamorig:" + MIXAMO[name])
        bone.head = heads[j]
        kid = children[j][0] if children[j] else None
        tail = heads[kid] if kid is not None else heads[j] + (heads[j] - heads[HUMANML3D.parents[j]]) * 0.5
        bone.tail = tail if np.linalg.norm(tail - heads[j]) > 1e-3 else heads[j] + [0, 0, 5]
        bone.roll = 0.3 * j
        bones[j] = bone
    for j, p in enumerate(HUMANML3D.parents):
        if p >= 0:
            bones[j].parent = bones[p]
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


@pytest.fixture
def rigify():
    """Blender's bundled Rigify, enabled for one test. Disabling it again matters: bpy 4.5
    hangs at exit (audio thread) in processes that leave it on, 4.2 crashes at exit either
    way (scripts/test_lts.sh ends its processes with os._exit for that)."""
    import addon_utils
    addon_utils.enable("rigify", default_set=True)
    yield
    addon_utils.disable("rigify", default_set=True)


def _rigify(bpy, generate: bool):
    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.object
    if not generate:
        return metarig
    bpy.ops.pose.rigify_generate()
    return bpy.data.objects["rig"]


# --------------------------------------------------------------------------- generate
def test_generate_onto_the_builtin_armature(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    _settings(bpy, target)
    bpy.context.scene.frame_set(10)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    action = target.animation_data.action
    assert action is not None and action.name.startswith("AMD a person walks")
    fcurves = addon.keyframes.fcurves_for(action, target)
    frames = sorted({k.co[0] for fc in fcurves for k in fc.keyframe_points})
    assert frames[0] == 10 and len(frames) == round(2.0 * _fps(bpy))
    assert {fc.group.name for fc in fcurves} == set(HUMANML3D.names)
    angles, error, heads = _check_follows(bpy, addon, target, 10)
    assert angles.max() < 0.5
    feet = _check_planted_feet(bpy, addon, target, heads, "built-in armature")
    assert len(feet) and feet.mean() < 0.01 and np.median(feet) < 0.01   # (longer clips:
    # test_foot_cleanup_blender.py's Generate tests)
    rig = _armature_heads(bpy, target, list(HUMANML3D.names), 10 + np.arange(len(frames)))
    np.testing.assert_allclose(rig, _predicted(addon, target, 10), atol=1e-5)
    # feet on the floor: the lowest foot joint over the clip is at the rest sole height
    feet = rig[:, [7, 8, 10, 11], 2].min()
    assert feet == pytest.approx(target.data.bones["l_foot"].head_local[2], abs=1e-4)


def test_generate_keeps_the_users_action(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    target.animation_data_create()
    mine = bpy.data.actions.new("My Walk")
    addon.keyframes.assign_action(target, mine)
    target.pose.bones["pelvis"].location = (0, 0, 0.1)
    target.pose.bones["pelvis"].keyframe_insert("location", frame=1)
    before = [tuple(k.co) for fc in addon.keyframes.fcurves_for(mine, target)
              for k in fc.keyframe_points]
    _settings(bpy, target)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    assert target.animation_data.action != mine
    assert "My Walk" in bpy.data.actions and mine.use_fake_user  # survives saving
    after = [tuple(k.co) for fc in addon.keyframes.fcurves_for(mine, target)
             for k in fc.keyframe_points]
    assert after == before
    assert bpy.ops.amd.generate() == {"FINISHED"}   # a second run: a second, new action
    tries = [a for a in bpy.data.actions if a.name.startswith("AMD a person walks")]
    assert len(tries) == 2
    second = target.animation_data.action
    assert second.name.endswith(".001")
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 12, 30
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    # the edit is named from the try without Blender's ".001" in the middle
    assert target.animation_data.action.name == "AMD a person walks forward In-between"
    # back to the animator's own action to try again: every try stays in the file (Blender
    # drops actions without users on save, as orphans_purge does here; the tries had none)
    addon.keyframes.assign_action(target, mine)
    bpy.data.orphans_purge(do_recursive=True)
    assert {a.name for a in bpy.data.actions} >= {t.name for t in tries} | {
        "AMD a person walks forward In-between", "My Walk"}


def test_generate_onto_a_mixamo_rig(addon):
    import bpy
    target = _mixamo_rig(bpy)
    _settings(bpy, target)
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    assert target.amd.rig_kind == "Mixamo"
    assert bpy.ops.amd.generate() == {"FINISHED"}
    angles, error, _ = _check_follows(bpy, addon, target, bpy.context.scene.frame_current)
    assert angles.max() < 0.5


def test_generate_onto_a_rigify_metarig(addon, rigify):
    import bpy
    target = _rigify(bpy, generate=False)
    _settings(bpy, target)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    assert addon.rig.bone_map_of(target)[2] == "Rigify metarig"
    angles, error, _ = _check_follows(bpy, addon, target, bpy.context.scene.frame_current)
    # spine.005 sits between neck and head unmapped, so the head bone's direction is
    # the neck's: compare only the limbs and the spine below the neck
    assert angles[:12].max() < 0.5 and np.median(angles) < 0.5


def test_generate_onto_a_rigify_generated_rig(addon, rigify):
    """The generated rig plays through constraints; its deforming bones must follow."""
    import bpy
    target = _rigify(bpy, generate=True)
    _settings(bpy, target)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    assert addon.rig.bone_map_of(target)[2] == "Rigify rig"
    assert target.pose.bones["upper_arm_parent.L"]["IK_FK"] == 1.0
    deform = {"pelvis": "DEF-spine", "l_hip": "DEF-thigh.L", "r_hip": "DEF-thigh.R",
              "l_knee": "DEF-shin.L", "r_knee": "DEF-shin.R", "l_ankle": "DEF-foot.L",
              "r_ankle": "DEF-foot.R", "l_foot": "DEF-toe.L", "r_foot": "DEF-toe.R",
              "l_shoulder": "DEF-upper_arm.L", "r_shoulder": "DEF-upper_arm.R",
              "l_elbow": "DEF-forearm.L", "r_elbow": "DEF-forearm.R",
              "l_wrist": "DEF-hand.L", "r_wrist": "DEF-hand.R", "l_collar": "DEF-shoulder.L",
              "r_collar": "DEF-shoulder.R", "spine1": "DEF-spine.001",
              "spine2": "DEF-spine.002", "spine3": "DEF-spine.003", "neck": "DEF-spine.004",
              "head": "DEF-spine.006"}
    angles, error, heads = _check_follows(bpy, addon, target, bpy.context.scene.frame_current,
                                          heads_of=deform)
    limbs = [SINGLE_CHILD_BONES.index(j) for j in (4, 5, 7, 8, 10, 11, 18, 19, 20, 21)]
    assert angles[limbs].max() < 2.0
    # Rigify's legs have other proportions than the model's: the solve puts its feet on
    # the planted joints (directions alone: 2-3 cm off).
    feet = _check_planted_feet(bpy, addon, target, heads, "Rigify rig")
    assert len(feet) and feet.mean() < 0.01 and np.median(feet) < 0.01   # (longer clips:
    # test_foot_cleanup_blender.py's Generate tests)
    # root motion on the rig's root bone: the root travels on the ground, the torso rides
    frames = 1 + np.arange(len(last_result()[1].rotations))
    hips_path = _heads(bpy, target, ["DEF-spine"], frames)
    bpy.context.scene.amd.root_motion = "ROOT"
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    action = target.animation_data.action
    paths = {fc.data_path for fc in addon.keyframes.fcurves_for(action, target)}
    assert 'pose.bones["root"].location' in paths
    root = _heads(bpy, target, ["root"], frames)[:, 0]
    assert np.abs(root[:, 2]).max() < 1e-5                          # on the ground
    assert np.linalg.norm(root[-1, :2] - root[0, :2]) > 0.05        # and travelling
    again = _heads(bpy, target, ["DEF-spine"], frames)
    np.testing.assert_allclose(again, hips_path, atol=2e-3)         # the same motion


# --------------------------------------------------------------------------- undo, cancel
def test_one_undo_step_removes_the_result(addon):
    """Background bpy pushes no undo steps for operators (there is no window manager event
    loop), so the test pushes the steps the UI would push around the operator itself."""
    import bpy
    assert "UNDO" in bpy.types.AMD_OT_generate.bl_options
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    name = target.name
    _settings(bpy, target)
    bpy.ops.ed.undo_push(message="before")
    actions_before = set(bpy.data.actions.keys())
    assert bpy.ops.amd.generate() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Generate")
    assert set(bpy.data.actions.keys()) != actions_before
    bpy.ops.ed.undo()
    assert set(bpy.data.actions.keys()) == actions_before
    target = bpy.data.objects[name]      # undo rebuilds the data: look it up again
    assert target.animation_data is None or target.animation_data.action is None


def test_cancel_leaves_the_scene_unchanged(addon):
    """Cancel is what the panel's button calls (jobs.cancel_current), here from another
    thread while the operator waits for its job, as the modal timer would."""
    import threading
    import time
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    _settings(bpy, target, seconds=6.0, steps=200)
    actions = set(bpy.data.actions.keys())

    def cancel_when_running():
        for _ in range(600):
            job = addon.jobs.current()
            if job is not None and job.fraction > 0:
                addon.jobs.cancel_current()
                return
            time.sleep(0.05)
    threading.Thread(target=cancel_when_running, daemon=True).start()
    assert bpy.ops.amd.generate() == {"CANCELLED"}
    assert set(bpy.data.actions.keys()) == actions
    assert target.animation_data is None or target.animation_data.action is None
    assert addon.jobs.current() is None


# --------------------------------------------------------------------------- bad input
def test_bad_inputs_are_reported_and_change_nothing(addon, tmp_path):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    settings = _settings(bpy, target)
    before = set(bpy.data.actions.keys())

    def refused(match):
        with pytest.raises(RuntimeError, match=match):
            bpy.ops.amd.generate()
        assert set(bpy.data.actions.keys()) == before

    settings.prompt = "   "
    refused("prompt is empty")
    settings.prompt = "a person jumps"
    settings.target = None
    refused("Choose a target armature")
    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    bpy.context.scene.collection.objects.link(mesh)
    try:
        settings.target = mesh
    except (TypeError, ValueError):
        pass  # the property's poll already refuses it
    else:
        refused("not an armature")
    settings.target = target
    bpy.ops.amd.detect_bones()
    next(i for i in target.amd.bone_map if i.joint == "l_elbow").bone = ""
    refused("no bone for l_elbow")
    next(i for i in target.amd.bone_map if i.joint == "l_elbow").bone = "nonexistent"
    refused("no bone 'nonexistent'")
    next(i for i in target.amd.bone_map if i.joint == "l_elbow").bone = "l_elbow"
    prefs = addon.preferences.addon_preferences(bpy.context)
    prefs.checkpoint = str(tmp_path)
    refused("No AMD model at")
    prefs.checkpoint = ""
    settings.root_motion = "ROOT"
    refused("no root bone")
    settings.root_motion = "HIPS"
    assert bpy.ops.amd.generate() == {"FINISHED"}   # and it works again once fixed


# --------------------------------------------------------------------------- editing
def _animated_character(bpy, seconds=5.0):
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    _settings(bpy, target, seconds=seconds, prompt="a person walks forward")
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    return target, target.animation_data.action


def _curves(addon, action, target):
    out = {}
    for fc in addon.keyframes.fcurves_for(action, target):
        n = len(fc.keyframe_points)
        co, left, right = (np.zeros(2 * n, np.float32) for _ in range(3))
        fc.keyframe_points.foreach_get("co", co)
        fc.keyframe_points.foreach_get("handle_left", left)
        fc.keyframe_points.foreach_get("handle_right", right)
        out[(fc.data_path, fc.array_index)] = (co.reshape(-1, 2), left.reshape(-1, 2),
                                               right.reshape(-1, 2))
    return out


def test_inbetween_keeps_keys_outside_and_joins_smoothly(addon):
    import bpy
    target, original = _animated_character(bpy)
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 80
    settings = scene.amd
    settings.prompt, settings.range_source = "a person jumps", "PREVIEW"
    before = _curves(addon, original, target)
    scene.frame_set(57)
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert scene.frame_current == 57          # stepping through the range leaves no trace
    edited = target.animation_data.action
    assert edited != original and original.use_fake_user
    after = _curves(addon, edited, target)
    changed = 0
    for key, (co, left, right) in before.items():
        outside = (co[:, 0] < 40) | (co[:, 0] > 80)
        co2, left2, right2 = after[key]
        outside2 = (co2[:, 0] < 40) | (co2[:, 0] > 80)
        np.testing.assert_array_equal(co2[outside2], co[outside])     # bit-exact
        np.testing.assert_array_equal(left2[outside2][1:-1], left[outside][1:-1])
        inside = ~outside2
        assert inside.sum() == 41
        changed += not np.array_equal(co2[inside], co[~outside])
        # continuity: the step into and out of the range is no bigger than the largest
        # step the kept animation itself takes
        values = co2[:, 1]
        steps = np.abs(np.diff(values))
        kept_steps = np.abs(np.diff(co[:, 1]))
        border = [np.searchsorted(co2[:, 0], 40) - 1, np.searchsorted(co2[:, 0], 80)]
        assert steps[border].max() <= max(kept_steps.max() * 2.0, 1e-3), key
    assert changed > 10
    for key, value in _curves(addon, original, target).items():   # the original action
        for a, b in zip(value, before[key]):
            np.testing.assert_array_equal(a, b)


def _walking_character(bpy):
    """(scene, target, settings): the built-in character with a 6-s generated walk (seed
    3) from frame 1, the take the in-between tests edit."""
    bpy.ops.amd.create_armature()
    scene, target = bpy.context.scene, bpy.context.scene.amd.target
    settings = scene.amd
    settings.prompt, settings.seconds, settings.seed = "a person walks forward", 6.0, 3
    scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    return scene, target, settings


def test_an_inbetween_into_a_walk_keeps_its_feet_on_the_walks_floor(addon):
    """A jump in-betweened into the built-in character's walk, at the add-on's default
    settings: the rotation joins alone swung the left toe 4 cm down into the kept floor at
    the end border (3.1 cm under the walk's lowest foot, frame 77, reported as a warning),
    because the model's reproduction of the kept frames stood up to 8 cm off the rig's own
    keys. The hips and feet now join the rig's own in position first, at the kept
    velocity (``range_edit.legs_joined_to_the_rig``), and the border's hitch is gone: the
    left ankle's acceleration there 19.0 cm/frame², the kept walk's own at most 10.9."""
    import bpy
    scene, target, settings = _walking_character(bpy)
    mapping, _, _ = addon.rig.bone_map_of(target)
    feet = [mapping[HUMANML3D.names[j]] for j in (7, 8, 10, 11)]
    frames = np.arange(1, scene.frame_end + 1)
    kept = (frames < 40) | (frames > 80)
    floor = _heads(bpy, target, feet, frames[kept])[..., 2].min()
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 80
    settings.prompt, settings.range_source, settings.seed = "a person jumps", "PREVIEW", 0
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    # a warning stays in the panel's notices (an Info report goes to the status bar)
    assert "WARNING" not in [level for level, _ in addon.jobs.last_notices], addon.jobs.last_notices
    # (1.6 cm now, where the model's right toe rushes low to its kept place: under the
    # warning's 2 cm)
    lowest = _heads(bpy, target, feet, frames[~kept])[..., 2].min()
    assert lowest > floor - 0.017, (lowest, floor)
    ankle = mapping["l_ankle"]
    path = _heads(bpy, target, [ankle], np.arange(30, 91))[:, 0]             # (61, 3)
    accel = lambda p: np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1)   # noqa: E731
    assert accel(path).max() < 0.16, accel(path).max()


def test_an_inbetween_keeps_a_foot_planted_across_its_border_on_the_kept_place(addon):
    """A walk in-betweened into the built-in character's walk (frames 40-80, seed 1): the
    walk has both feet down at frame 39 and the new motion plants them from frame 40 to
    frame 48, but 10-25 cm from the kept places; the join's fade slid both toes there
    over frames 41-47 (24 cm the right toe, 22 the left: QA, session 26). They now stay
    on the kept places until the new motion lifts them
    (``range_edit.legs_joined_to_the_rig``)."""
    import bpy
    scene, target, settings = _walking_character(bpy)
    mapping, _, _ = addon.rig.bone_map_of(target)
    toes = [mapping["l_foot"], mapping["r_foot"]]
    travel = lambda p: np.linalg.norm(np.diff(p[..., :2], axis=0), axis=-1).sum(0)  # noqa: E731
    kept = _heads(bpy, target, toes, np.arange(38, 40))
    assert travel(kept).max() < 0.01, travel(kept)        # both feet down on the kept side
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 80
    settings.range_source, settings.seed = "PREVIEW", 1
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    held = _heads(bpy, target, toes, np.arange(39, 49))                      # (10, 2, 3)
    assert travel(held).max() < 0.02, travel(held)


def test_an_inbetween_no_longer_than_its_joins_is_a_warning(addon):
    """Five frames between kept ones on a walk: the two 7-frame joins (0.3 s at 24 fps)
    blend every frame, so the prompt hardly shows and the feet may jerk (30.6 cm/frame²
    against the walk's 7.6); reported as plain success before (QA, session 26). Fifteen
    frames are not."""
    import bpy
    bpy.ops.amd.create_armature()
    scene, target = bpy.context.scene, bpy.context.scene.amd.target
    _settings(bpy, target, seconds=4.0)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 44
    scene.amd.range_source = "PREVIEW"
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    ((level, line),) = [n for n in addon.jobs.last_notices if n[0] == "WARNING"]
    assert "the range's 5 frames are no more than its two joins' 14 (0.3 s each)" in line, line
    scene.frame_preview_end = 53                                   # 14 frames: still blended
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert any("its two joins' 14" in line for _, line in addon.jobs.last_notices)
    scene.frame_preview_end = 54
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert not any("its two joins" in line for _, line in addon.jobs.last_notices)


def test_an_inbetween_on_blocking_keys_leaves_the_frames_outside_the_range_as_they_played(
        addon, capfd):
    """Pose-to-pose blocking: every bone keyed at 1, 40 and 100 only, then an in-between of
    50..80. Blender interpolates between a kept key and the range's first new key, so
    frames 41-49 and 81-99 took the new motion's ends (bone heads up to 10 cm off, while
    the report said only the range was regenerated: QA, session 25). Those frames are now
    keyed as they played, and the report says so; the hips' location, keyed once before
    the range, holds its value after it."""
    import bpy
    from mathutils import Quaternion
    bpy.ops.amd.create_armature()
    settings, scene = bpy.context.scene.amd, bpy.context.scene
    target = settings.target
    _settings(bpy, target, prompt="a person jumps")
    target.animation_data_create()
    target.animation_data.action = bpy.data.actions.new("Blocking")
    for frame, angle in ((1, 0.0), (40, 0.6), (100, -0.4)):
        for bone in target.pose.bones:
            bone.rotation_mode = "QUATERNION"
            bone.rotation_quaternion = Quaternion((1, 0, 0), angle)
            bone.keyframe_insert("rotation_quaternion", frame=frame)
    # the hips' location keyed once, at frame 1: no key after the range to hold it by
    hips = target.pose.bones[addon.rig.bone_map_of(target)[0]["pelvis"]]
    hips.location = (0.0, 0.05, 0.0)
    hips.keyframe_insert("location", frame=1)
    names = [b.name for b in target.pose.bones]
    outside = np.r_[30:50, 81:100]
    before = _heads(bpy, target, names, outside)
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 50, 80
    settings.range_source = "PREVIEW"
    capfd.readouterr()
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    said = capfd.readouterr().out
    assert "frames 2..49, 81..99 between the range and the keys around it were keyed" in said
    np.testing.assert_allclose(_heads(bpy, target, names, outside), before, atol=1e-5)
    inside = _heads(bpy, target, names, np.r_[55:76])                # the range did change
    assert np.abs(inside - before[15]).max() > 0.05                    # (against frame 45)


@pytest.mark.parametrize("fps", [24, 30, 60])
def test_generate_lasts_the_duration_at_any_frame_rate_and_the_scene_plays_it_all(
        addon, fps, capfd):
    """3 s at 60 fps gave 178 frames (resampling spanned first to last model frame) and
    at 30 fps 89, said as "(3.0 s)"; and a motion past the scene's end stopped playing
    there unsaid (QA, session 25). 3 s is 3 x fps frames now, and the scene's end moves to
    the motion's last frame, said in the report."""
    import bpy
    bpy.ops.amd.create_armature()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps, 1.0
    scene.frame_start, scene.frame_end = 1, 50
    settings = _settings(bpy, scene.amd.target, seconds=3.0)
    scene.frame_set(1)
    capfd.readouterr()
    assert bpy.ops.amd.generate() == {"FINISHED"}
    said = capfd.readouterr().out
    assert f"Generated {3 * fps} frames (3.0 s)" in said, said
    assert scene.frame_end == 3 * fps
    assert f"the scene's end frame moved from 50 to {3 * fps}" in said
    first, last = settings.target.animation_data.action.frame_range
    assert (first, last) == (1, 3 * fps)
    scene.frame_end = 1000                                    # long enough: left as it is
    capfd.readouterr()
    assert bpy.ops.amd.generate() == {"FINISHED"}
    assert scene.frame_end == 1000 and "end frame moved" not in capfd.readouterr().out


def test_upper_body_edit_keeps_the_lower_body_bit_exact(addon):
    import bpy
    target, original = _animated_character(bpy)
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 30, 90
    scene.amd.prompt = "a person waves with the right hand"
    before = _curves(addon, original, target)
    assert bpy.ops.amd.edit_upper_body() == {"FINISHED"}
    after = _curves(addon, target.animation_data.action, target)
    lower = {HUMANML3D.names[j] for j in (0, 1, 2, 4, 5, 7, 8, 10, 11)}
    upper_changed = 0
    for key, value in before.items():
        bone = key[0].split('"')[1]
        if bone in lower:
            for a, b in zip(after[key], value):
                np.testing.assert_array_equal(a, b)
        else:
            upper_changed += not np.array_equal(after[key][0], value[0])
    assert upper_changed >= 20


def test_edit_range_problems_are_reported(addon):
    import bpy
    target, original = _animated_character(bpy, seconds=3.0)
    scene = bpy.context.scene
    keys = set(bpy.data.actions.keys())
    scene.use_preview_range = False
    with pytest.raises(RuntimeError, match="preview range"):
        bpy.ops.amd.inbetween()
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = 200, 260
    with pytest.raises(RuntimeError, match="inside the action"):
        bpy.ops.amd.inbetween()
    scene.frame_preview_start, scene.frame_preview_end = 1, 30
    with pytest.raises(RuntimeError, match="inside the action"):
        bpy.ops.amd.edit_upper_body()
    scene.amd.range_source = "KEYS"
    for fc in addon.keyframes.fcurves_for(original, target):
        for k in fc.keyframe_points:
            k.select_control_point = False
    with pytest.raises(RuntimeError, match="Select at least two keyframes"):
        bpy.ops.amd.inbetween()
    for fc in addon.keyframes.fcurves_for(original, target):    # all, as a BVH import leaves them
        for k in fc.keyframe_points:
            k.select_control_point = True
    with pytest.raises(RuntimeError, match="Every key of the action is selected"):
        bpy.ops.amd.inbetween()
    for fc in addon.keyframes.fcurves_for(original, target):    # neighbours: nothing between
        for k in fc.keyframe_points:
            k.select_control_point = k.co[0] in (10.0, 11.0)
    with pytest.raises(RuntimeError, match="inverted or empty"):
        bpy.ops.amd.inbetween()
    scene.amd.range_source = "PREVIEW"
    scene.frame_preview_start, scene.frame_preview_end = 40, 20   # Blender makes it 20..20
    assert scene.frame_preview_start == scene.frame_preview_end
    for operator in (bpy.ops.amd.inbetween, bpy.ops.amd.edit_upper_body):
        with pytest.raises(RuntimeError, match="holds 1 frame"):
            operator()
    assert set(bpy.data.actions.keys()) == keys
    assert target.animation_data.action == original


def test_real_mocap_lands_on_the_builtin_armature_within_a_centimetre(addon, reference):
    """The Blender half of Generate (solve inputs, retarget, bulk keys, evaluation) on a
    rigid real motion, HumanML3D's reference clip, instead of the model's output. The scene
    runs at the clip's 20 fps so that no resampling blurs the comparison."""
    import bpy
    from runtime.retarget.retarget import retarget
    _, joints = reference
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 20, 1.0
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    _settings(bpy, target)
    fps = _fps(bpy)
    solve = addon.operators._solve_inputs(bpy.context, target)
    moved = resample(joints, 20, fps)
    result = retarget(moved, solve.rest, solve.joint_bones)
    addon.actions.write_new_action(bpy.context, solve, result, "AMD reference", 1)
    names = list(HUMANML3D.names)
    rig = _armature_heads(bpy, target, names, 1 + np.arange(len(moved)))
    placed = to_blender(moved) * result.scale
    offset = (rig[:, 0] - placed[:, 0]).mean(0)
    error = np.linalg.norm(rig - placed - offset, axis=-1)
    print(f"reference clip on the built-in armature: mean {error.mean() * 1000:.1f} mm, "
          f"max {error.max() * 1000:.1f} mm")
    assert error.max() < 0.01


def test_decompose_shows_editable_scripts_and_references(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    settings = _settings(bpy, target, prompt="a person walks forward, then waves with the right hand")
    assert bpy.ops.amd.decompose() == {"FINISHED"}
    scripts = [s.text for s in settings.scripts]
    assert len(scripts) == 2 and "walk" in scripts[0] and "wave" in scripts[1]
    assert settings.use_scripts and len(settings.references) == 2
    assert all(r.motion and r.similarity > 0.3 for r in settings.references)
    settings.scripts[1].text = "jump on both feet"              # the animator's edit
    assert bpy.ops.amd.generate() == {"FINISHED"}
    result, _ = last_result()
    assert result.scripts == [scripts[0], "jump on both feet"]
    assert [s.text for s in settings.scripts] == result.scripts   # kept as edited
    assert {r.script for r in settings.references} <= set(result.scripts)


def _with_root_bone(bpy, target):
    """The add-on's armature with a root bone on the floor above the pelvis."""
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.mode_set(mode="EDIT")
    root = target.data.edit_bones.new("root")
    root.head, root.tail = (0, 0, 0), (0, 0.3, 0)
    target.data.edit_bones["pelvis"].parent = root
    bpy.ops.object.mode_set(mode="OBJECT")
    return target


def test_inbetween_under_an_animated_root_does_not_double_the_travel(addon):
    import bpy
    bpy.ops.amd.create_armature()
    target = _with_root_bone(bpy, bpy.context.scene.amd.target)
    settings = _settings(bpy, target, seconds=5.0)
    settings.root_motion = "ROOT"
    bpy.context.scene.frame_set(1)
    assert bpy.ops.amd.generate() == {"FINISHED"}
    assert addon.rig.bone_map_of(target)[1] == "root"
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 80
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    _, retargeted = last_result()            # armature-space targets of the window
    rest = addon.rig.rig_rest(target)
    window_start = max(1, 40 - round(2.0 * _fps(bpy)))    # 2 s of context, from frame 1 on
    for frame in (50, 60, 70):
        scene.frame_set(frame)
        pelvis = np.array(target.pose.bones["pelvis"].head)
        wanted = retargeted.heads[frame - window_start, rest.index("pelvis")]
        assert np.linalg.norm(pelvis - wanted) < 1e-3, frame


def test_edits_keep_the_curves_own_quaternion_signs_and_euler_turns(addon):
    import bpy
    target, original = _animated_character(bpy)
    kf = addon.keyframes
    for fc in kf.fcurves_for(original, target):          # same rotations, other sign
        if fc.data_path == kf.pose_bone_path("spine1", "rotation_quaternion"):
            for k in fc.keyframe_points:
                k.co[1] = -k.co[1]
                k.handle_left[1], k.handle_right[1] = -k.handle_left[1], -k.handle_right[1]
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 40, 80
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    edited = target.animation_data.action
    path = kf.pose_bone_path("spine1", "rotation_quaternion")
    q = np.stack([kf.read_channel(edited, target, path, i)[1] for i in range(4)], axis=1)
    assert ((q[1:] * q[:-1]).sum(-1) > 0.9).all()        # no pair of keys across q / -q


def test_the_builtin_characters_soles_stand_on_the_floor_and_never_hover(addon):
    """What an animator sees of the floor with the built-in character and the shipped
    model (Plant Feet on, 20 steps): through a standing wave its soles touch the floor on
    every frame (its T-pose foot is pitched as a standing generated foot is: built flat,
    every stance turned the toes 3.5 cm into the floor), and after "runs forward then
    stops" it stands on the floor again (one frame whose generated shin was short set the
    clip's floor offset before, and the whole stance after the run hovered 6-7 cm up).
    With Plant Feet off the feet are not locked, but the legs still reach the generated
    feet where the model put them down (with directions only, the run's stance hovered
    7-9 cm)."""
    import bpy
    from test_character import body_of, evaluated_vertices
    lowest = {}
    for prompt, plant in (("a person waves with the right hand", True),
                          ("a person runs forward then stops", True),
                          ("a person runs forward then stops", False)):
        bpy.ops.amd.create_armature()
        target = bpy.context.scene.amd.target
        settings = _settings(bpy, target, seconds=3.0, steps=20, prompt=prompt)
        settings.seed, settings.foot_cleanup = 0, plant
        bpy.context.scene.frame_set(1)
        assert bpy.ops.amd.generate() == {"FINISHED"}
        body = body_of(target)
        heights = []
        for frame in range(1, 73, 3):
            bpy.context.scene.frame_set(frame)
            heights.append(evaluated_vertices(bpy, body)[:, 2].min())
        lowest[prompt, plant] = np.array(heights)
        bpy.data.objects.remove(body)
        bpy.data.objects.remove(target)
    wave, run, run_unplanted = lowest.values()
    assert np.abs(wave).max() < 0.015, wave
    assert np.abs(run[-8:]).max() < 0.02, run          # the last second: standing again
    # Unlocked, the feet stand where the model put them: its raw stance is 2-3 cm above
    # the run's lowest foot (the directions-only retarget put it 7-9 cm up).
    assert np.abs(run_unplanted[-8:]).max() < 0.035, run_unplanted


def test_the_panel_forgets_a_failure_once_the_rig_is_fixed_and_in_another_file(addon):
    """The panel's notices say what the last action did: a Generate that failed for want
    of a target stops showing once Detect Bones has run on the target chosen since (a
    tester still saw "Choose a target armature" then, and after File › New)."""
    import bpy
    bpy.ops.amd.create_armature()
    scene = bpy.context.scene
    target = scene.amd.target
    scene.amd.target = None
    with pytest.raises(RuntimeError, match="Choose a target armature"):
        bpy.ops.amd.generate()
    assert [level for level, _line in addon.jobs.last_notices] == ["ERROR"]
    scene.amd.target = target
    assert bpy.ops.amd.detect_bones() == {"FINISHED"}
    ((level, line),) = addon.jobs.last_notices
    assert level == "INFO" and line.startswith(repr(target.name))
    scene.amd.target = None
    with pytest.raises(RuntimeError, match="Choose a target armature"):
        bpy.ops.amd.detect_bones()
    assert [level for level, _line in addon.jobs.last_notices] == ["ERROR"]
    bpy.ops.wm.read_homefile(use_empty=True)
    assert addon.jobs.last_notices == []


def test_an_action_the_model_may_not_know_is_a_warning_not_success(addon, capfd):
    """"does a cartwheel": nothing in the database is close to the script, and the panel
    said so while the operator's own report (the status bar, the Info log) said plain
    success. Now the report is a warning naming it; a known action's stays Info."""
    import bpy
    bpy.ops.amd.create_armature()
    _settings(bpy, bpy.context.scene.amd.target)
    settings = bpy.context.scene.amd
    settings.prompt = "a person does a cartwheel"
    capfd.readouterr()
    assert bpy.ops.amd.generate() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Warning: Generated" in out and "the model may not know this action" in out
    assert "Info: Generated" not in out
    settings.prompt = "a person walks forward"
    assert bpy.ops.amd.generate() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Info: Generated" in out and "Warning" not in out


def test_an_edited_copys_name_keeps_its_label_within_blenders_name_length(addon):
    """A long action name is shortened so the edit's label and Blender's ".001" still fit
    (63 bytes before Blender 5.0, 255 since); a property that is not the add-on's own
    makes the name as it stands the start."""
    import bpy
    actions = addon.actions
    limit = 255 if bpy.app.version >= (5, 0, 0) else 63
    source = bpy.data.actions.new("é" * 200)               # 2 bytes a letter: Blender cuts it
    for _ in range(2):
        copy = source.copy()
        actions.name_edited_copy(copy, source, "Upper Body")
        assert copy.name.startswith("é") and copy.name.split(".")[0].endswith(" Upper Body")
        assert len(copy.name.encode()) <= limit
    source[actions.EDITED] = "not json"
    odd = bpy.data.actions.new("Walk")
    odd[actions.EDITED] = "[1, 2, 3]"
    copy = odd.copy()
    actions.name_edited_copy(copy, odd, "Extend")
    assert copy.name == "Walk Extend"
    # a number of the animator's own (no "Take" beside it to have made Blender add it)
    own = bpy.data.actions.new("Take.120")
    copy = own.copy()
    actions.name_edited_copy(copy, own, "Extend")
    assert copy.name == "Take.120 Extend"


def test_panel_warnings_turn_a_report_into_a_warning(addon):
    """``operators.with_panel_warnings``: only warnings count, and a warning report stays
    as it is."""
    say = addon.operators.with_panel_warnings
    assert say({"INFO"}, "Done", [("INFO", "Online access is off")]) == ({"INFO"}, "Done")
    assert say({"INFO"}, "Done", [("WARNING", "Nothing is close")]) == (
        {"WARNING"}, "Done; but nothing is close")
    assert say({"WARNING"}, "Done; but a foot", [("WARNING", "X")]) == (
        {"WARNING"}, "Done; but a foot")


def test_actions_crowded_into_a_short_motion_are_a_warning(addon, capfd):
    """Five actions in 1.5 s (0.3 s each, equal shares): none has time to play out, and
    the report says so as a warning instead of plain success (a 2,000-character prompt
    became 69 scripts of 2 frames each without a word)."""
    import bpy
    bpy.ops.amd.create_armature()
    settings = _settings(bpy, bpy.context.scene.amd.target, seconds=1.5,
                         prompt="a person walks forward, waves, bows, jumps and then kicks")
    capfd.readouterr()
    assert bpy.ops.amd.generate() == {"FINISHED"}
    out = capfd.readouterr().out
    assert len(settings.scripts) == 5, [s.text for s in settings.scripts]
    assert "Warning: Generated" in out and "5 actions share 1.5 s, 0.30 s each" in out, out


def test_generate_and_edits_run_in_pose_mode(addon):
    """Animators select keys and scrub in Pose Mode: Generate and an In-between start and
    apply there (they were refused with "Switch to Object Mode first"); Edit Mode is still
    refused, with a message."""
    import bpy
    bpy.ops.amd.create_armature()
    target = bpy.context.scene.amd.target
    _settings(bpy, target)
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.mode_set(mode="POSE")
    assert bpy.context.mode == "POSE"
    assert bpy.ops.amd.generate() == {"FINISHED"}
    assert target.animation_data.action.name.startswith("AMD a person walks")
    scene = bpy.context.scene
    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 12, 30
    generated = target.animation_data.action.name
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert target.animation_data.action.name == f"{generated} In-between"
    # a chain of edits names each copy from where it started, with the latest edit's label
    # ("... In-between Upper Body Extend Prepend" grew with every edit: QA, session 25)
    assert bpy.ops.amd.edit_upper_body() == {"FINISHED"}
    assert target.animation_data.action.name == f"{generated} Upper Body"
    assert bpy.ops.amd.inbetween() == {"FINISHED"}
    assert target.animation_data.action.name == f"{generated} In-between.001"
    # renamed by the animator: the new name is where the chain starts
    target.animation_data.action.name = "Mine"
    assert bpy.ops.amd.edit_upper_body() == {"FINISHED"}
    assert target.animation_data.action.name == "Mine Upper Body"
    bpy.ops.object.mode_set(mode="EDIT")
    assert not bpy.ops.amd.generate.poll()
    bpy.ops.object.mode_set(mode="OBJECT")
