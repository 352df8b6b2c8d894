"""The target armature as the runtime sees it: rest pose, bone map, evaluated joints, keys.

Reading and writing Blender data happens only here and in the operators; the maths is
``runtime.retarget.retarget``. Two ways to turn the retargeted world orientations into channels:

* analytic (rigs whose bones have no constraints above the mapped ones: the add-on's
  armature, Rigify's metarig, Mixamo, most game rigs): Blender's pose rule in numpy;
* evaluated (rigs driven through constraints, like Rigify's generated rig, whose FK
  controls sit under mechanism bones that copy other bones): per frame, parents before
  children, ``pose_bone.matrix`` is set and the view layer updated, so Blender's own
  evaluation of the constraints decides each basis.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

import bpy

from . import keyframes

ROTATION = "rotation_quaternion"


# --------------------------------------------------------------------------- rest pose
def hierarchy_order(armature: bpy.types.Armature) -> list[bpy.types.Bone]:
    order = [b for b in armature.bones if b.parent is None]
    for bone in order:
        order.extend(bone.children)
    return order


def rig_rest(obj: bpy.types.Object, reference_frame: int | None = None, scene=None):
    """``runtime.retarget.retarget.RigRest`` of an armature object (armature space).

    ``reference_frame``: retarget from the pose the rig has at that scene frame (an
    imported T-pose or the first frame of a take) instead of its rest pose."""
    from ..runtime.retarget.retarget import RigRest
    bones = hierarchy_order(obj.data)
    index = {b.name: i for i, b in enumerate(bones)}
    heads = np.array([b.head_local for b in bones], np.float64).reshape(-1, 3)
    orient = np.array([_orientation(b.matrix_local) for b in bones], np.float64).reshape(-1, 3, 3)
    parents = tuple(index[b.parent.name] if b.parent else -1 for b in bones)
    connected = tuple(bool(b.use_connect) for b in bones)
    movable = tuple(not c and not all(obj.pose.bones[b.name].lock_location)
                    for b, c in zip(bones, connected))
    reference_heads = reference_orient = None
    matrix_world = np.array(obj.matrix_world, np.float64)
    if reference_frame is not None:
        with frame_kept(scene or bpy.context.scene) as scene:
            scene.frame_set(int(reference_frame))
            pose = [obj.pose.bones[b.name] for b in bones]
            reference_heads = np.array([p.head for p in pose], np.float64).reshape(-1, 3)
            reference_orient = np.array([_orientation(p.matrix) for p in pose],
                                        np.float64).reshape(-1, 3, 3)
            matrix_world = np.array(obj.matrix_world, np.float64)
    return RigRest(tuple(b.name for b in bones), parents, heads, orient, connected,
                   reference_heads, reference_orient, matrix_world, movable)


def _orientation(matrix) -> np.ndarray:
    """A bone matrix's rotation (unit axes, scale dropped)."""
    return np.array(matrix.to_3x3().normalized(), np.float64)


def reference_frame_of(obj: bpy.types.Object) -> int | None:
    """The frame whose pose is the reference for ``obj`` (None: the rest pose)."""
    return obj.amd.reference_frame if obj.amd.reference_pose == "FRAME" else None


def tilted_from_rest(obj: bpy.types.Object, frame: int, scene=None,
                     limit: float = 45.0) -> tuple[str, float] | None:
    """(bone, degrees) of the top-level bone whose pose at ``frame`` is tilted furthest from
    its rest pose, when more than ``limit`` degrees; None otherwise or without an action.

    Imported takes often have a rest pose unlike any frame (Character Creator's BVH files
    lie with the hips at floor level and their root bone along the floor): with the rest
    pose as the reference, the bones outside the map keep that lying orientation, so the
    root bone lies at hip height instead of standing under the hips as in the take. Only
    the tilt counts (how far the rotation from rest to pose moves the world's up axis): a
    take that starts facing another way is turned about the vertical, not lying."""
    if obj.animation_data is None or obj.animation_data.action is None:
        return None
    world = _orientation(obj.matrix_world)
    up = world.T @ np.array([0.0, 0.0, 1.0])               # the world's up, armature axes
    tops = [b for b in obj.data.bones if b.parent is None]
    with frame_kept(scene or bpy.context.scene) as scene:
        scene.frame_set(int(frame))
        tilts = []
        for bone in tops:
            rest, posed = _orientation(bone.matrix_local), _orientation(obj.pose.bones[bone.name].matrix)
            moved_up = posed @ rest.T @ up
            tilts.append((float(np.degrees(np.arccos(np.clip(moved_up @ up, -1.0, 1.0)))), bone.name))
    if not tilts:
        return None
    degrees, name = max(tilts)
    return (name, degrees) if degrees > limit else None


def sole_clearance(obj, rest, joint_bones: dict[int, int], reference_frame=None, scene=None) -> float:
    """How far the lowest foot joint sits above the soles of the meshes the armature
    deforms, in its reference pose (0 without such a mesh). HumanML3D's floor is at its
    lowest joint; a character's mesh reaches lower (the add-on's mannequin has 3 cm soles),
    so that joint lands this much above the floor and the mesh stands on it."""
    from ..runtime.retarget.retarget import FOOT_JOINTS
    feet = [rest.names[joint_bones[j]] for j in FOOT_JOINTS if j in joint_bones]
    if not feet:
        return 0.0
    foot_bones = set()
    for name in feet:
        foot_bones.add(name)
        foot_bones.update(c.name for c in obj.data.bones[name].children_recursive)
    meshes = [m for m in (scene or bpy.context.scene).objects if m.type == "MESH" and any(
        mod.type == "ARMATURE" and mod.object == obj for mod in m.modifiers)]
    if not meshes:
        return 0.0
    lowest = np.inf
    with frame_kept(scene or bpy.context.scene) as scene:
        if reference_frame is not None:
            scene.frame_set(int(reference_frame))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for mesh_obj in meshes:
            groups = {g.index for g in mesh_obj.vertex_groups if g.name in foot_bones}
            if not groups:
                continue
            source = mesh_obj.evaluated_get(depsgraph) if reference_frame is not None else mesh_obj
            mesh = source.to_mesh()
            try:
                original = mesh_obj.data.vertices
                chosen = [v.index for v in original
                          if any(g.group in groups and g.weight >= 0.5 for g in v.groups)]
                if not chosen or len(mesh.vertices) != len(original):
                    continue
                co = np.zeros(3 * len(mesh.vertices))
                mesh.vertices.foreach_get("co", co)
                m = np.array(mesh_obj.matrix_world, np.float64)
                points = co.reshape(-1, 3)[chosen] @ m[:3, :3].T + m[:3, 3]
                lowest = min(lowest, float(points[:, 2].min()))
            finally:
                source.to_mesh_clear()
    if not np.isfinite(lowest):
        return 0.0
    joints = rest.to_world(rest.reference_heads[[rest.index(n) for n in feet]])
    return max(0.0, float(joints[:, 2].min()) - lowest)


# --------------------------------------------------------------------------- bone map
def detect(obj: bpy.types.Object):
    """The bone map guessed from names, hierarchy and where the bones sit (rest heads)."""
    from ..runtime.retarget.rig_map import detect_bone_map
    return detect_bone_map([(b.name, b.parent.name if b.parent else None)
                            for b in obj.data.bones],
                           heads={b.name: tuple(b.head_local) for b in obj.data.bones})


def store_bone_map(obj: bpy.types.Object, bone_map) -> None:
    """Write a detected map into the object's editable list (``Object.amd``)."""
    from ..runtime.motion.skeleton import HUMANML3D
    items = obj.amd.bone_map
    items.clear()
    for joint in HUMANML3D.names:
        item = items.add()
        item.joint = joint
        item.bone = bone_map.bones.get(joint, "")
    obj.amd.root_bone = bone_map.root or ""
    obj.amd.rig_kind = bone_map.kind


def bone_map_of(obj: bpy.types.Object) -> tuple[dict[str, str], str | None, str]:
    """The object's (joint -> bone) map, root bone and kind; detected if never stored."""
    items = obj.amd.bone_map
    if not len(items):
        detected = detect(obj)
        return dict(detected.bones), detected.root, detected.kind
    mapping = {i.joint: i.bone for i in items if i.bone}
    return mapping, obj.amd.root_bone or None, obj.amd.rig_kind


def check_bone_map(obj: bpy.types.Object, mapping: dict[str, str]) -> list[str]:
    """Problems with a map, in words (empty list: usable)."""
    from collections import Counter

    from ..runtime.motion.skeleton import HUMANML3D, missing_joints
    problems = []
    missing = missing_joints({HUMANML3D.index(j): b for j, b in mapping.items() if b})
    if missing:
        problems.append("no bone for " + ", ".join(missing))
    absent = sorted({b for b in mapping.values() if b not in obj.data.bones})
    if absent:
        problems.append("the armature has no bone " + ", ".join(repr(b) for b in absent))
    twice = sorted(b for b, n in Counter(mapping.values()).items() if b and n > 1)
    if twice:
        problems.append("bones mapped to two joints: " + ", ".join(twice))
    return problems


def joint_indices(rest, mapping: dict[str, str]) -> dict[int, int]:
    from ..runtime.motion.skeleton import HUMANML3D
    return {HUMANML3D.names.index(j): rest.index(b) for j, b in mapping.items()
            if b in rest.names}


def needs_evaluation(obj: bpy.types.Object, bone_names) -> bool:
    """True when a constraint on a mapped bone or any of its ancestors shapes the pose."""
    for name in bone_names:
        pose_bone = obj.pose.bones.get(name)
        while pose_bone is not None:
            if any(c.enabled and c.influence > 0 for c in pose_bone.constraints):
                return True
            pose_bone = pose_bone.parent
    return False


def rigify_switches(obj: bpy.types.Object) -> dict[str, float]:
    """The IK/FK switch values of a Rigify rig's limbs (empty for other rigs)."""
    from ..runtime.retarget.rig_map import RIGIFY_FK_SWITCHES
    return {n: obj.pose.bones[n]["IK_FK"] for n in RIGIFY_FK_SWITCHES
            if n in obj.pose.bones and "IK_FK" in obj.pose.bones[n].keys()}


def prepare_rigify(obj: bpy.types.Object) -> None:
    """Rigify's limbs play their FK controls only with the IK/FK switches at FK (1.0)."""
    for name in rigify_switches(obj):
        obj.pose.bones[name]["IK_FK"] = 1.0


# --------------------------------------------------------------------------- evaluation
@contextmanager
def frame_kept(scene):
    """Step the scene through frames inside; its current frame is back afterwards."""
    keep = scene.frame_current, scene.frame_subframe
    try:
        yield scene
    finally:
        scene.frame_set(keep[0], subframe=keep[1])


def evaluated_heads(context, obj, bone_names: list[str], frames, *, world: bool = False) -> np.ndarray:
    """Heads (F, K, 3) of bones at scene frames, evaluated: armature space, or world
    space (through the object's matrix at each frame) with ``world``."""
    return evaluated_pose(context, obj, bone_names, frames, world=world)[0]


def evaluated_pose(context, obj, bone_names: list[str], frames, *, world: bool = False):
    """Heads (F, K, 3) (armature or, with ``world``, world space) and armature-space
    orientations (F, K, 3, 3) of bones at scene frames, evaluated."""
    heads = np.zeros((len(frames), len(bone_names), 3))
    orientations = np.zeros((len(frames), len(bone_names), 3, 3))
    with frame_kept(context.scene) as scene:
        for f, frame in enumerate(frames):
            scene.frame_set(int(frame))
            for k, name in enumerate(bone_names):
                pose_bone = obj.pose.bones[name]
                heads[f, k] = pose_bone.head
                orientations[f, k] = _orientation(pose_bone.matrix)
            if world:
                m = np.array(obj.matrix_world, np.float64)
                heads[f] = heads[f] @ m[:3, :3].T + m[:3, 3]
    return heads, orientations


def landed_joints(context, obj, rest, joint_bones: dict[int, int], frames) -> np.ndarray:
    """World heads (F, 22, 3) of the mapped joints' bones as Blender plays them (NaN for
    unmapped joints): what ``runtime.retarget.retarget.landing_problems`` checks."""
    joints = sorted(joint_bones)
    heads = evaluated_heads(context, obj, [rest.names[joint_bones[j]] for j in joints], frames,
                            world=True)
    out = np.full((len(frames), 22, 3), np.nan)
    out[:, joints] = heads
    return out


def _snapshot_pose(obj):
    return {pb.name: (tuple(pb.location), tuple(pb.rotation_quaternion),
                      tuple(pb.rotation_euler), tuple(pb.rotation_axis_angle), tuple(pb.scale))
            for pb in obj.pose.bones}


def _restore_pose(obj, snapshot) -> None:
    for pb in obj.pose.bones:
        loc, quat, euler, axis_angle, scale = snapshot[pb.name]
        pb.location, pb.rotation_quaternion, pb.rotation_euler = loc, quat, euler
        pb.rotation_axis_angle, pb.scale = axis_angle, scale


def _basis_quaternion(pose_bone) -> tuple:
    """The bone's rotation as its curves hold it: a quaternion bone's own sign (the
    matrix would always give w >= 0), any other mode through its matrix."""
    if pose_bone.rotation_mode == "QUATERNION":
        return tuple(pose_bone.rotation_quaternion.normalized())
    return tuple(pose_bone.matrix_basis.to_quaternion())


def evaluated_basis(context, obj, bone_names: list[str], frames):
    """Per frame, the (K, 4) basis quaternions and (K, 3) locations the animation gives."""
    out = []
    with frame_kept(context.scene) as scene:
        for frame in frames:
            scene.frame_set(int(frame))
            bones = [obj.pose.bones[n] for n in bone_names]
            out.append((np.array([_basis_quaternion(b) for b in bones]),
                        np.array([tuple(b.location) for b in bones])))
    return out


def evaluated_eulers(context, obj, bone_names: list[str], frame: int) -> dict:
    """Euler values of Euler-mode bones at ``frame``: new keys continue them without 2π jumps."""
    with frame_kept(context.scene) as scene:
        scene.frame_set(int(frame))
        return {n: tuple(obj.pose.bones[n].rotation_euler) for n in bone_names
                if obj.pose.bones[n].rotation_mode not in ("QUATERNION", "AXIS_ANGLE")}


def evaluated_channels(context, obj, rest, result, bones: list[int],
                       frames) -> tuple[np.ndarray, np.ndarray]:
    """Basis quaternions (T, K, 4) and locations (T, K, 3) of ``bones`` found by letting
    Blender evaluate the rig's constraints, level by level, for every frame. The scene is
    stepped through ``frames`` so the bones that are not solved play their animation."""
    import torch  # here, not at the top: the add-on enables before torch is installed
    from mathutils import Matrix

    from ..runtime.motion.quaternion import qfix
    depth = {}
    for b in bones:
        d, p = 0, rest.parents[b]
        while p >= 0:
            d, p = d + 1, rest.parents[p]
        depth[b] = d
    levels = sorted(set(depth.values()))
    frame_numbers, frames = frames, len(result.world)
    if len(frame_numbers) != frames:
        raise ValueError(f"{len(frame_numbers)} frame numbers for {frames} solved frames")
    quats = np.zeros((frames, len(bones), 4))
    locs = np.zeros((frames, len(bones), 3))
    pose_bones = [obj.pose.bones[rest.names[b]] for b in bones]
    snapshot = _snapshot_pose(obj)
    modes = {pb.name: pb.rotation_mode for pb in pose_bones}
    layer = context.view_layer
    with frame_kept(context.scene) as scene:
        try:
            for pb in pose_bones:
                pb.rotation_mode = "QUATERNION"
                pb.location = (0, 0, 0)
                pb.rotation_quaternion = (1, 0, 0, 0)
            for t in range(frames):
                scene.frame_set(int(frame_numbers[t]))
                for level in levels:
                    for k, b in enumerate(bones):
                        if depth[b] != level:
                            continue
                        m = Matrix.Identity(4)
                        m.col[0][:3], m.col[1][:3], m.col[2][:3] = result.world[t, b].T
                        head = result.heads[t, b] if b in result.moved else pose_bones[k].head
                        m.translation = tuple(head)
                        pose_bones[k].matrix = m
                        if b not in result.moved:
                            pose_bones[k].location = (0, 0, 0)
                    layer.update()
                for k, pb in enumerate(pose_bones):
                    quats[t, k] = tuple(pb.rotation_quaternion)
                    locs[t, k] = tuple(pb.location)
        finally:
            for pb in pose_bones:
                pb.rotation_mode = modes[pb.name]
            _restore_pose(obj, snapshot)
    import torch
    return qfix(torch.from_numpy(quats)).numpy(), locs


# --------------------------------------------------------------------------- writing keys
def _rotation_channels(pose_bone, quats: np.ndarray, previous=None):
    """(data_path property, (T, n) values) in the pose bone's own rotation mode; Euler
    values continue ``previous`` (the kept key before them) without 2π jumps."""
    mode = pose_bone.rotation_mode
    if mode == "QUATERNION":
        return ROTATION, quats
    from mathutils import Quaternion
    if mode == "AXIS_ANGLE":
        values = []
        for q in quats:
            axis, angle = Quaternion(q).to_axis_angle()
            values.append((angle, *axis))
        return "rotation_axis_angle", np.array(values)
    from mathutils import Euler
    values = []
    previous = Euler(previous, mode) if previous is not None else None
    for q in quats:
        euler = (Quaternion(q).to_euler(mode, previous) if previous is not None
                 else Quaternion(q).to_euler(mode))
        values.append(tuple(euler))
        previous = euler
    return "rotation_euler", np.array(values)


def channels_for(obj, rest, bones: list[int], frames: np.ndarray, quats: np.ndarray,
                 locs: np.ndarray, moved: tuple[int, ...], previous_eulers=None) -> list:
    """``keyframes.Channel`` list: rotations for ``bones``, locations for the ``moved``
    ones. Every value is checked finite first: no NaN ever reaches a key."""
    out = []
    previous_eulers = previous_eulers or {}
    for k, b in enumerate(bones):
        name = rest.names[b]
        pose_bone = obj.pose.bones[name]
        prop, values = _rotation_channels(pose_bone, quats[:, k], previous_eulers.get(name))
        out += keyframes.bone_channels(name, prop, frames, values)
        if b in moved:
            out += keyframes.bone_channels(name, "location", frames, locs[:, k])
    bad = sorted({c.group for c in out if not np.isfinite(c.values).all()})
    if bad:
        raise ValueError("non-finite values for " + ", ".join(bad) + "; nothing was written")
    return out


def object_channels(frames: np.ndarray, locations: np.ndarray) -> list:
    """The object's own location channels (root motion on the armature object)."""
    from .keyframes import Channel
    if not np.isfinite(locations).all():
        raise ValueError("non-finite object locations; nothing was written")
    return [Channel("location", i, "Object Transforms", np.asarray(frames), locations[:, i])
            for i in range(3)]
