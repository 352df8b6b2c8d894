"""Bulk pose-bone keys (``amd_blender.keyframes``) on the installed add-on in headless bpy:
written keys read back and evaluate exactly, a rewritten span leaves every other key
bit-exact, and a new action never replaces the one the animator had."""
import numpy as np
import pytest

BONES = ("root", 'he said "hi"', "arm.L")
FRAMES = np.arange(1, 201, dtype=np.float32)  # (200,)


def quaternions(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))  # (n, 4)
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture
def keyframes(addon):
    """The installed add-on's ``keyframes`` module (imported by name: the package's
    ``__init__`` need not import it)."""
    import importlib
    return importlib.import_module(addon.__name__ + ".keyframes")


@pytest.fixture
def rig(addon):
    """An armature object with the three BONES, linked to the scene and active."""
    import bpy
    armature = bpy.data.armatures.new("Rig")
    obj = bpy.data.objects.new("Rig", armature)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for i, name in enumerate(BONES):
        bone = armature.edit_bones.new(name)
        bone.head, bone.tail = (0.0, 0.0, float(i)), (0.0, 0.0, float(i) + 1.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def write_rotations(keyframes, action, obj, frames=FRAMES, seed=0) -> dict[str, np.ndarray]:
    rotations = {name: quaternions(len(frames), seed + i) for i, name in enumerate(BONES)}
    channels = [channel for name, q in rotations.items()
                for channel in keyframes.bone_channels(name, "rotation_quaternion", frames, q)]
    keyframes.write_channels(action, obj, channels)
    return rotations


def key_arrays(fcurve) -> dict[str, np.ndarray]:
    points = fcurve.keyframe_points
    n = len(points)
    arrays = {}
    for name, width, dtype in (("co", 2, np.float32), ("handle_left", 2, np.float32),
                               ("handle_right", 2, np.float32), ("interpolation", 1, np.int32),
                               ("handle_left_type", 1, np.int32),
                               ("handle_right_type", 1, np.int32)):
        array = np.empty(n * width, dtype)
        points.foreach_get(name, array)
        arrays[name] = array.reshape(n, width) if width > 1 else array
    return arrays


def test_pose_bone_path_escapes_quotes_and_resolves(keyframes, rig):
    path = keyframes.pose_bone_path('he said "hi"', "rotation_quaternion")
    assert path == 'pose.bones["he said \\"hi\\""].rotation_quaternion'
    assert rig.path_resolve(path) == rig.pose.bones['he said "hi"'].rotation_quaternion
    assert keyframes.pose_bone_path("arm.L", "location") == 'pose.bones["arm.L"].location'


def test_written_keys_read_back_exactly_in_bone_groups(keyframes, rig):
    action = keyframes.new_action(rig, "AMD motion")
    rotations = write_rotations(keyframes, action, rig)
    fcurves = keyframes.fcurves_for(action, rig)
    assert len(fcurves) == len(BONES) * 4
    for name, q in rotations.items():
        path = keyframes.pose_bone_path(name, "rotation_quaternion")
        for i in range(4):
            frames, values = keyframes.read_channel(action, rig, path, i)
            assert frames.dtype == np.float32 and values.dtype == np.float32
            assert np.array_equal(frames, FRAMES)
            assert np.array_equal(values, q[:, i])
            fcurve = fcurves.find(path, index=i)
            assert fcurve.group is not None and fcurve.group.name == name
    assert keyframes.read_channel(action, rig, keyframes.pose_bone_path("root", "scale"), 0) \
        is None


def test_object_evaluates_to_the_written_values(keyframes, rig):
    import bpy
    action = keyframes.new_action(rig, "AMD motion")
    rotations = write_rotations(keyframes, action, rig)
    scene = bpy.context.scene
    for frame in (1, 57, 123, 200):
        scene.frame_set(frame)
        for name, q in rotations.items():
            posed = np.array(rig.pose.bones[name].rotation_quaternion, np.float32)
            assert np.array_equal(posed, q[frame - 1]), (name, frame)
    # Between keys the pose follows the curve that evaluate_channel reads.
    scene.frame_set(57, subframe=0.5)
    path = keyframes.pose_bone_path("arm.L", "rotation_quaternion")
    between = [keyframes.evaluate_channel(action, rig, path, i, [57.5])[0] for i in range(4)]
    np.testing.assert_allclose(rig.pose.bones["arm.L"].rotation_quaternion, between,
                               rtol=0, atol=1e-6)
    assert not np.allclose(between, rotations["arm.L"][56], atol=1e-4)


def test_new_keys_are_bezier_auto_clamped_unless_asked_for_linear(keyframes, rig):
    action = keyframes.new_action(rig, "AMD motion")
    path = keyframes.pose_bone_path("root", "location")
    frames, values = np.array([1.0, 2.0, 3.0]), np.array([0.0, 1.0, 0.0])
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 0, "root", frames, values)])
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 1, "root", frames, values)],
                             interpolation="LINEAR")
    fcurves = keyframes.fcurves_for(action, rig)
    smooth, linear = fcurves.find(path, index=0), fcurves.find(path, index=1)
    assert {(k.interpolation, k.handle_left_type, k.handle_right_type)
            for k in smooth.keyframe_points} == {("BEZIER", "AUTO_CLAMPED", "AUTO_CLAMPED")}
    assert {k.interpolation for k in linear.keyframe_points} == {"LINEAR"}
    assert keyframes.evaluate_channel(action, rig, path, 1, [1.25])[0] == pytest.approx(0.25)
    # Flat handles at the turning points ease in and out instead of kinking.
    assert keyframes.evaluate_channel(action, rig, path, 0, [1.25])[0] < 0.2
    assert keyframes.evaluate_channel(action, rig, path, 0, [2.0])[0] == 1.0  # clamped peak


def test_replacing_a_span_keeps_every_other_key_bit_exact(keyframes, rig):
    action = keyframes.new_action(rig, "AMD motion")
    write_rotations(keyframes, action, rig)
    path = keyframes.pose_bone_path('he said "hi"', "rotation_quaternion")
    fcurve = keyframes.fcurves_for(action, rig).find(path, index=2)
    # Kept keys with what an animator may have set by hand, right beside the span too.
    points = fcurve.keyframe_points
    points[9].interpolation = "CONSTANT"
    points[48].handle_right_type = "FREE"
    points[48].handle_right = (49.7, 3.25)
    points[120].interpolation = "ELASTIC"
    before = key_arrays(fcurve)

    span = np.arange(50.0, 80.01, 1.5, dtype=np.float32)  # (21,) not on the old frames
    new = np.linspace(-2.0, 2.0, len(span), dtype=np.float32)
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 2, BONES[1], span, new)])
    after = key_arrays(fcurve)

    outside = (before["co"][:, 0] < 50) | (before["co"][:, 0] > 80)  # (200,)
    kept = (after["co"][:, 0] < 50) | (after["co"][:, 0] > 80)
    assert outside.sum() == 200 - 31 and kept.sum() == outside.sum()
    for name in before:
        assert np.array_equal(after[name][kept], before[name][outside]), name
    assert np.array_equal(after["co"][~kept], np.stack([span, new], axis=1))
    assert len(fcurve.keyframe_points) == outside.sum() + len(span)
    assert np.all(np.diff(after["co"][:, 0]) > 0)
    # The other three components of that bone were not touched.
    frames, _ = keyframes.read_channel(action, rig, path, 1)
    assert np.array_equal(frames, FRAMES)


def test_a_key_within_a_hundredth_of_a_frame_of_the_span_merges_into_it(keyframes, rig):
    """Blender's curve update merges keys less than 0.01 frame apart, keeping the later:
    a 120-Hz take imported with Scale FPS keys 79.9997, and an edit of 80..85 takes it into
    its first new key (the README says so); one 0.02 frame off stays, bit for bit."""
    action = keyframes.new_action(rig, "AMD motion")
    path = keyframes.pose_bone_path("root", "location")
    old = np.array([78.0, 79.98, 79.9997, 86.0], np.float32)
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 0, BONES[0], old,
                                                             np.arange(4, dtype=np.float32))])
    span = np.arange(80.0, 86.0, dtype=np.float32)[:-1]                  # 80..84
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 0, BONES[0], span,
                                                             np.full(5, 9.0, np.float32))])
    frames, values = keyframes.read_channel(action, rig, path, 0)
    assert np.array_equal(frames, np.r_[78.0, 79.98, span, 86.0].astype(np.float32))
    assert np.array_equal(values[:2], [0.0, 1.0]) and values[2] == 9.0


def test_appending_after_the_last_key_keeps_the_earlier_keys_bit_exact(keyframes, rig):
    action = keyframes.new_action(rig, "AMD motion")
    path = keyframes.pose_bone_path("arm.L", "location")
    first = np.sin(FRAMES[:100] / 7.0)
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 0, "arm.L", FRAMES[:100],
                                                             first)])
    fcurve = keyframes.fcurves_for(action, rig).find(path, index=0)
    before = key_arrays(fcurve)
    # A jump right after the last key: Blender would now recompute that key's auto handles.
    keyframes.write_channels(action, rig, [keyframes.Channel(path, 0, "arm.L", FRAMES[100:],
                                                             np.full(100, 5.0))])
    after = key_arrays(fcurve)
    for name in before:
        assert np.array_equal(after[name][:100], before[name]), name
    assert np.array_equal(after["co"][100:], np.stack([FRAMES[100:], np.full(100, 5.0)], 1))


@pytest.mark.parametrize("existing", [False, True], ids=["new curve", "rewritten span"])
def test_new_keys_match_what_keyframe_insert_makes(keyframes, rig, existing):
    action = keyframes.new_action(rig, "AMD motion")
    bone = rig.pose.bones["root"]
    bone.keyframe_insert("scale", frame=1.0)
    reference = keyframes.fcurves_for(action, rig).find(
        keyframes.pose_bone_path("root", "scale"), index=0).keyframe_points[0]
    path = keyframes.pose_bone_path("root", "location")
    channel = keyframes.Channel(path, 0, "root", FRAMES[:10], np.arange(10.0))
    if existing:
        keyframes.write_channels(action, rig, [channel])
        channel = keyframes.Channel(path, 0, "root", FRAMES[2:5], np.zeros(3))
    keyframes.write_channels(action, rig, [channel])
    fields = ("interpolation", "handle_left_type", "handle_right_type", "type", "easing",
              "back", "amplitude", "period", "select_control_point", "select_left_handle",
              "select_right_handle")
    expected = {name: getattr(reference, name) for name in fields}
    assert expected["back"] != 0.0  # the reference is a real inserted key
    points = keyframes.fcurves_for(action, rig).find(path, index=0).keyframe_points
    for key in list(points)[2:5]:
        assert {name: getattr(key, name) for name in fields} == expected


def test_new_action_never_overwrites_an_existing_one(keyframes, rig):
    import bpy
    old = keyframes.new_action(rig, "AMD motion")
    rotations = write_rotations(keyframes, old, rig)
    path = keyframes.pose_bone_path("root", "rotation_quaternion")
    new = keyframes.new_action(rig, "AMD motion")
    assert new != old and new.name != old.name and old.name == "AMD motion"
    assert rig.animation_data.action == new
    fcurves = keyframes.fcurves_for(new, rig)
    assert fcurves is None or len(fcurves) == 0
    _, values = keyframes.read_channel(old, rig, path, 0)
    assert np.array_equal(values, rotations["root"][:, 0])
    assert bpy.data.actions.get("AMD motion") == old


def test_assign_action_puts_back_the_previous_action(keyframes, rig):
    import bpy
    previous = bpy.data.actions.new("Hand-made")
    previous_slot = None
    if keyframes.LAYERED:
        # A slot not named after the rig (the action came from elsewhere): only the slot
        # handed back to assign_action finds it again.
        previous_slot = previous.slots.new(id_type="OBJECT", name="Walk cycle")
    keyframes.assign_action(rig, previous, slot=previous_slot)
    rotations = write_rotations(keyframes, previous, rig, seed=10)
    generated = keyframes.new_action(rig, "AMD motion")
    write_rotations(keyframes, generated, rig, seed=20)
    scene = bpy.context.scene
    scene.frame_set(30)
    posed = np.array(rig.pose.bones["root"].rotation_quaternion, np.float32)
    assert not np.array_equal(posed, rotations["root"][29])

    keyframes.assign_action(rig, previous, slot=previous_slot)
    assert rig.animation_data.action == previous
    if keyframes.LAYERED:
        assert rig.animation_data.action_slot == previous_slot
    scene.frame_set(31)
    scene.frame_set(30)
    posed = np.array(rig.pose.bones["root"].rotation_quaternion, np.float32)
    assert np.array_equal(posed, rotations["root"][29])

    keyframes.assign_action(rig, generated)  # without a slot: the object's own one
    assert rig.animation_data.action == generated
    if keyframes.LAYERED:
        assert rig.animation_data.action_slot.identifier == "OB" + rig.name
    keyframes.assign_action(rig, None)
    assert rig.animation_data.action is None


def test_actions_are_layered_from_blender_5(keyframes, rig):
    import bpy
    if bpy.app.version < (4, 4):
        assert not keyframes.LAYERED
        pytest.skip("legacy actions before Blender 4.4")
    from bpy_extras.anim_utils import action_get_channelbag_for_slot
    assert keyframes.LAYERED
    action = keyframes.new_action(rig, "AMD motion")
    write_rotations(keyframes, action, rig)
    if bpy.app.version >= (5, 0):
        assert not hasattr(action, "fcurves")
    slot = rig.animation_data.action_slot
    assert slot is not None and slot.target_id_type == "OBJECT"
    assert list(action.slots) == [slot]
    channelbag = action_get_channelbag_for_slot(action, slot)
    assert channelbag is not None and len(channelbag.fcurves) == len(BONES) * 4
    fcurves = keyframes.fcurves_for(action, rig)
    assert [f.data_path for f in fcurves] == [f.data_path for f in channelbag.fcurves]
    assert fcurves[0] == channelbag.fcurves[0]
    assert sorted(g.name for g in channelbag.groups) == sorted(BONES)
    # An object without a slot in the action has no channels there.
    other = bpy.data.objects.new("Other", rig.data)
    assert keyframes.fcurves_for(action, other) is None


def test_bad_channels_are_refused(keyframes, rig):
    path = keyframes.pose_bone_path("root", "location")
    with pytest.raises(ValueError, match="same non-empty"):
        keyframes.Channel(path, 0, "root", np.arange(3.0), np.zeros(4))
    action = keyframes.new_action(rig, "AMD motion")
    with pytest.raises(ValueError, match="duplicate frames"):
        keyframes.write_channels(action, rig, [
            keyframes.Channel(path, 0, "root", np.array([1.0, 2.0, 2.0]), np.zeros(3))])
