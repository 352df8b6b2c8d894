"""Create Armature: the HumanML3D armature and its skinned body, built by the installed
add-on in bpy headless."""
import math

import numpy as np
import pytest

from runtime.motion.pose import rest_offsets
from runtime.motion.skeleton import HUMANML3D

LEFT_ARM = ("l_shoulder", "l_elbow", "l_wrist")
LEGS = ("l_hip", "l_knee", "l_ankle", "l_foot", "r_hip", "r_knee", "r_ankle", "r_foot")


def expected_heads(sole: float, pitch: float = 39.6) -> np.ndarray:
    """The T-pose joints (22, 3) in Blender axes, lowest toe joint ``sole`` above z = 0,
    the ankle-to-toe bones ``pitch`` degrees below the horizontal."""
    offsets = rest_offsets(np.asarray(HUMANML3D.bone_lengths))
    for toe in (10, 11):
        length, angle = HUMANML3D.bone_lengths[toe], math.radians(pitch)
        offsets[toe] = length * np.array([0.0, -math.sin(angle), math.cos(angle)])
    joints = np.zeros((22, 3))
    for j in range(1, 22):
        joints[j] = joints[HUMANML3D.parents[j]] + offsets[j]
    joints = np.stack([joints[:, 0], -joints[:, 2], joints[:, 1]], axis=-1)
    joints[:, 2] += sole - joints[[10, 11], 2].min()
    return joints


def body_of(rig):
    (body,) = rig.children
    return body


def evaluated_vertices(bpy, obj) -> np.ndarray:
    """World positions (V, 3) of the mesh after its modifiers."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3)
        mesh.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3)
        matrix = np.array(evaluated.matrix_world)
        return co @ matrix[:3, :3].T + matrix[:3, 3]
    finally:
        evaluated.to_mesh_clear()


def vertices_in(body, names) -> np.ndarray:
    """Indices of the vertices weighted to any of the named bones."""
    groups = {body.vertex_groups[n].index for n in names}
    return np.array([v.index for v in body.data.vertices
                     if any(g.group in groups and g.weight > 0 for g in v.groups)])


@pytest.fixture
def rig(addon):
    import bpy
    return addon.character.create_character(bpy.context)


def test_joint_bones_are_the_humanml3d_joints(addon):
    assert addon.character.JOINT_BONES == HUMANML3D.names and len(HUMANML3D.names) == 22


def test_one_bone_per_joint_with_the_skeleton_parents(rig):
    bones = rig.data.bones
    assert rig.type == "ARMATURE" and len(bones) == 22
    assert sorted(b.name for b in bones) == sorted(HUMANML3D.names)
    for name, parent in zip(HUMANML3D.names, HUMANML3D.parents):
        expected = None if parent < 0 else HUMANML3D.names[parent]
        assert (bones[name].parent.name if bones[name].parent else None) == expected, name
        assert not bones[name].use_connect
    assert all(pb.rotation_mode == "QUATERNION" for pb in rig.pose.bones)


def test_bone_heads_are_the_t_pose_joints(addon, rig):
    sole = addon.character.SOLE_HEIGHT
    assert 0.0 < sole <= 0.05
    heads = np.array([rig.data.bones[n].head_local for n in HUMANML3D.names])
    np.testing.assert_allclose(heads, expected_heads(sole), atol=1e-5)
    np.testing.assert_allclose(addon.character.rest_joint_positions(), expected_heads(sole),
                               atol=1e-12)


def test_tails_point_at_the_chain_child_or_continue_the_leaf(rig):
    bones, heads = rig.data.bones, expected_heads(0.0)
    index = HUMANML3D.index
    for name, child in (("pelvis", "spine1"), ("spine3", "neck"), ("l_knee", "l_ankle"),
                        ("r_elbow", "r_wrist"), ("l_collar", "l_shoulder")):
        np.testing.assert_allclose(np.array(bones[name].tail_local) - bones[name].head_local,
                                   heads[index(child)] - heads[index(name)], atol=1e-5)
    for name, direction in (("head", (0, 0, 1)), ("l_wrist", (1, 0, 0)),
                            ("r_wrist", (-1, 0, 0)), ("l_foot", (0, -1, 0))):
        vector = np.array(bones[name].tail_local) - bones[name].head_local
        assert 0.05 <= np.linalg.norm(vector) <= 0.2, name
        np.testing.assert_allclose(vector / np.linalg.norm(vector), direction, atol=1e-6)


def test_bone_z_axes_face_forward_or_up_for_the_feet(rig):
    for bone in rig.data.bones:
        z_axis = np.array(bone.matrix_local)[:3, 2]
        wanted = np.array((0, 0, 1) if bone.name.endswith(("_ankle", "_foot")) else (0, -1, 0),
                          float)
        along = np.array(bone.matrix_local)[:3, 1]          # the bone's own direction
        wanted = wanted - along * along.dot(wanted)          # square to it (a pitched foot)
        np.testing.assert_allclose(z_axis, wanted / np.linalg.norm(wanted), atol=1e-3,
                                   err_msg=bone.name)


def test_body_is_skinned_to_the_armature(rig):
    body = body_of(rig)
    assert body.type == "MESH" and body.parent == rig
    (modifier,) = [m for m in body.modifiers if m.type == "ARMATURE"]
    assert modifier.object == rig and modifier.use_vertex_groups
    assert [g.name for g in body.vertex_groups] == list(HUMANML3D.names)
    assert 500 < len(body.data.vertices) < 5000
    for vertex in body.data.vertices:
        assert sum(g.weight for g in vertex.groups) == pytest.approx(1.0), vertex.index
    for name in HUMANML3D.names:
        assert len(vertices_in(body, [name])) >= 8, name


def test_body_stands_on_the_floor_in_rest_pose(blender, rig):
    vertices = evaluated_vertices(blender, body_of(rig))
    assert vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert 1.6 < vertices[:, 2].max() < 1.9  # a person's height, head included


def test_posing_the_shoulder_moves_the_arm_not_the_legs(blender, rig):
    body = body_of(rig)
    rest = evaluated_vertices(blender, body)
    arm, legs = vertices_in(body, LEFT_ARM), vertices_in(body, LEGS)
    pose_bone = rig.pose.bones["l_shoulder"]
    pose_bone.rotation_quaternion = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
    blender.context.view_layer.update()
    posed = evaluated_vertices(blender, body)
    np.testing.assert_allclose(posed[legs], rest[legs], atol=1e-6)
    assert np.linalg.norm(posed[arm] - rest[arm], axis=-1).max() > 0.4
    # The arm follows the bone rigidly: pose matrix times the inverse rest matrix.
    deform = np.array(pose_bone.matrix) @ np.linalg.inv(np.array(rig.data.bones["l_shoulder"]
                                                               .matrix_local))
    expected = rest[arm] @ deform[:3, :3].T + deform[:3, 3]
    np.testing.assert_allclose(posed[arm], expected, atol=1e-5)


def test_character_is_placed_at_the_cursor_and_made_active(blender, addon):
    blender.context.scene.cursor.location = (1.0, -2.0, 0.5)
    rig = addon.character.create_character(blender.context, name="Placed")
    assert rig.name == "Placed" and tuple(rig.location) == pytest.approx((1.0, -2.0, 0.5))
    assert blender.context.view_layer.objects.active == rig and rig.select_get()
    assert blender.context.mode == "OBJECT"
    vertices = evaluated_vertices(blender, body_of(rig))
    assert vertices[:, 2].min() == pytest.approx(0.5, abs=1e-6)
    assert rig.name in blender.context.collection.objects


def test_operator_creates_and_targets_a_second_character_untouched_first(blender, addon):
    assert blender.ops.amd.create_armature.poll()
    assert blender.ops.amd.create_armature() == {"FINISHED"}
    first = blender.context.scene.amd.target
    assert first is not None and first.type == "ARMATURE" and first.name == "AMD Character"
    first_heads = [tuple(b.head_local) for b in first.data.bones]
    first_body = body_of(first)
    assert blender.ops.amd.create_armature() == {"FINISHED"}
    second = blender.context.scene.amd.target
    assert second != first and second.name == "AMD Character.001"
    assert body_of(second).name == "AMD Character.001 Body" != first_body.name
    assert [tuple(b.head_local) for b in first.data.bones] == first_heads
    assert body_of(first) == first_body and first_body.modifiers["Armature"].object == first
    assert len([o for o in blender.data.objects if o.type == "ARMATURE"]) == 2


def test_operator_refuses_outside_object_mode(blender, addon):
    rig = addon.character.create_character(blender.context)
    blender.ops.object.mode_set(mode="POSE")
    assert blender.context.mode == "POSE" and not blender.ops.amd.create_armature.poll()
    blender.ops.object.mode_set(mode="OBJECT")
    assert blender.ops.amd.create_armature.poll() and rig.name in blender.data.objects
