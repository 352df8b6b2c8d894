"""Create armature: the 22-joint HumanML3D armature with a simple skinned body mesh.

The armature has one bone per HumanML3D joint, named after it, in the runtime's T-pose
(``runtime.motion.skeleton.REST_DIRECTIONS`` times the template bone lengths), so a generated motion
plays on it without any bone mapping. The body is a low-poly mannequin: a capsule per bone,
a box per foot, every vertex weighted 1.0 to the one bone it rides on.

Conventions (used by whatever retargets a motion onto this armature):

* HumanML3D is Y-up with the character facing +Z; Blender is Z-up with the character
  facing -Y, so ``(x, y, z)_blender = (x_h, -z_h, y_h)`` (``runtime.motion.skeleton.to_blender``).
* The armature's origin is on the floor under the pelvis. The lowest foot joint (the
  ``l_foot``/``r_foot`` toe joints; the ankles above them, the foot bone pitched down by
  :data:`STANDING_FOOT_PITCH` as a standing foot is in the generated motions) sits
  :data:`SOLE_HEIGHT` above the floor, the thickness of the mesh's soles, so the feet
  rest on z = 0. HumanML3D puts its floor at the lowest joint instead, so a motion's
  root height plus ``SOLE_HEIGHT`` keeps this mesh on the floor.
* Every bone's local Z axis points forward (-Y), except the feet and toes, which point
  forward themselves and have Z up.
"""
from __future__ import annotations

import bpy

# numpy ships with every Blender build, and runtime.motion.skeleton needs nothing else.
from ..runtime.motion.skeleton import (HEEL_BACK, HUMANML3D, REST_DIRECTIONS,
                                       STANDING_FOOT_PITCH, rest_offsets, to_blender)

JOINT_BONES: tuple[str, ...] = HUMANML3D.names

SOLE_HEIGHT = 0.03  # m from the floor to the lowest foot joint: the mesh's sole thickness

# The bone of a joint with several children points at the one that continues its chain.
_TAIL_CHILD = {"pelvis": "spine1", "spine3": "neck"}
# Leaf joints have no child to point at: their bones continue the incoming direction.
_LEAF_LENGTH = {"head": 0.15, "l_wrist": 0.08, "r_wrist": 0.08, "l_foot": 0.06, "r_foot": 0.06}

_FORWARD = (0.0, -1.0, 0.0)
_UP = (0.0, 0.0, 1.0)
_SEGMENTS = 12    # around each capsule
_CAP_RINGS = 3    # per hemispherical end


def rest_joint_positions():
    """T-pose joint positions (22, 3) in the armature's space (Blender axes, floor z = 0)."""
    import numpy as np
    offsets = rest_offsets(np.asarray(HUMANML3D.bone_lengths))             # (J, 3)
    pitch = np.radians(STANDING_FOOT_PITCH)
    for toe in ("l_foot", "r_foot"):        # HumanML3D axes: y up, z forward
        j = HUMANML3D.index(toe)
        offsets[j] = HUMANML3D.bone_lengths[j] * np.array([0.0, -np.sin(pitch), np.cos(pitch)])
    joints = np.zeros_like(offsets)                                         # (J, 3)
    for j, parent in enumerate(HUMANML3D.parents):
        if parent >= 0:  # parents precede their children in HumanML3D's order
            joints[j] = joints[parent] + offsets[j]
    joints = to_blender(joints)
    feet = [HUMANML3D.index("l_foot"), HUMANML3D.index("r_foot")]
    joints[:, 2] += SOLE_HEIGHT - joints[feet, 2].min()
    return joints


def _rest_bones():
    """(heads, tails) per joint (22, 3) each, in the armature's space."""
    import numpy as np
    heads = rest_joint_positions()
    children = {name: [] for name in JOINT_BONES}
    for j, parent in enumerate(HUMANML3D.parents):
        if parent >= 0:
            children[JOINT_BONES[parent]].append(JOINT_BONES[j])
    tails = np.empty_like(heads)
    for j, name in enumerate(JOINT_BONES):
        if name in _LEAF_LENGTH:
            direction = to_blender(REST_DIRECTIONS[j])
            tails[j] = heads[j] + direction * _LEAF_LENGTH[name]
        else:
            (child,) = [_TAIL_CHILD[name]] if name in _TAIL_CHILD else children[name]
            tails[j] = heads[HUMANML3D.index(child)]
    return heads, tails


def _body_parts(heads, tails):
    """The mannequin as (bone, kind, geometry): capsules (start, end, r0, r1, width) along
    the bones, width scaling the radius sideways, and a box (8 corners) per foot and toe."""
    import numpy as np
    at = {name: heads[j] for j, name in enumerate(JOINT_BONES)}
    tip = {name: tails[j] for j, name in enumerate(JOINT_BONES)}
    up = np.array(_UP)

    def toward(a, b, t):
        return at[a] + (at[b] - at[a]) * t

    parts = [
        ("pelvis", "capsule", (at["pelvis"] - 0.04 * up, at["spine1"], 0.11, 0.11, 1.45)),
        ("spine1", "capsule", (at["spine1"], at["spine2"], 0.105, 0.10, 1.4)),
        ("spine2", "capsule", (at["spine2"], at["spine3"], 0.10, 0.11, 1.45)),
        ("spine3", "capsule", (at["spine3"], toward("spine3", "neck", 0.45), 0.115, 0.12, 1.5)),
        ("neck", "capsule", (at["neck"] - 0.03 * up, at["head"], 0.05, 0.05, 1.0)),
        ("head", "capsule", (at["head"] + 0.05 * up, at["head"] + 0.09 * up, 0.095, 0.095, 0.9)),
    ]
    for side in "lr":
        hand = tip[f"{side}_wrist"] - at[f"{side}_wrist"]
        parts += [
            (f"{side}_collar", "capsule",
             (at[f"{side}_collar"], at[f"{side}_shoulder"], 0.05, 0.05, 1.0)),
            (f"{side}_shoulder", "capsule",
             (at[f"{side}_shoulder"], at[f"{side}_elbow"], 0.05, 0.04, 1.0)),
            (f"{side}_elbow", "capsule",
             (at[f"{side}_elbow"], at[f"{side}_wrist"], 0.04, 0.032, 1.0)),
            (f"{side}_wrist", "capsule",
             (at[f"{side}_wrist"] + 0.15 * hand, tip[f"{side}_wrist"], 0.03, 0.03, 1.4)),
            (f"{side}_hip", "capsule", (at[f"{side}_hip"], at[f"{side}_knee"], 0.085, 0.055, 1.0)),
            # The shin's end stays inside the foot box, above the sole.
            (f"{side}_knee", "capsule",
             (at[f"{side}_knee"], at[f"{side}_ankle"], 0.055, SOLE_HEIGHT - 0.002, 1.0)),
        ]
        ankle, toe, toe_tip = at[f"{side}_ankle"], at[f"{side}_foot"], tip[f"{side}_foot"]
        heel = ankle - np.array(_FORWARD) * HEEL_BACK
        parts += [
            (f"{side}_ankle", "box", _foot_box(heel, toe, ankle[2] + 0.045, toe[2] + 0.025)),
            (f"{side}_foot", "box", _foot_box(toe, toe_tip, toe[2] + 0.025, toe[2] + 0.012)),
        ]
    return parts


def _foot_box(back, front, top_back, top_front, half_width=0.045):
    """A box from ``back`` to ``front`` with its sole on the floor: corners (8, 3)."""
    import numpy as np
    corners = []
    for point, top in ((back, top_back), (front, top_front)):
        for x in (-half_width, half_width):
            for z in (0.0, top):
                corners.append((point[0] + x, point[1], z))
    return np.array(corners)


def _add_capsule(bm, start, end, r0, r1, width):
    """Capsule verts and faces from ``start`` to ``end``; returns its vertices."""
    import math

    from mathutils import Vector
    start, end = Vector(start), Vector(end)
    axis = (end - start).normalized()
    side = Vector((1.0, 0.0, 0.0))
    if abs(axis.dot(side)) > 0.9:  # along the arms: widen the hands forward, not up
        side = Vector(_FORWARD)
    side = (side - axis * axis.dot(side)).normalized()
    other = axis.cross(side)

    # (centre, ring radius scale, radius) from the start pole to the end pole.
    rings = []
    for k in range(1, _CAP_RINGS + 1):
        angle = math.pi / 2 * k / _CAP_RINGS
        rings.append((start - axis * r0 * math.cos(angle), math.sin(angle), r0))
    for k in range(_CAP_RINGS, 0, -1):
        angle = math.pi / 2 * k / _CAP_RINGS
        rings.append((end + axis * r1 * math.cos(angle), math.sin(angle), r1))

    verts = [bm.verts.new(start - axis * r0)]
    loops = []
    for centre, scale, radius in rings:
        loop = []
        for s in range(_SEGMENTS):
            a = 2 * math.pi * s / _SEGMENTS
            offset = side * (math.cos(a) * width) + other * math.sin(a)
            loop.append(bm.verts.new(centre + offset * (radius * scale)))
        loops.append(loop)
        verts += loop
    verts.append(bm.verts.new(end + axis * r1))

    faces = []
    for s in range(_SEGMENTS):
        t = (s + 1) % _SEGMENTS
        faces.append(bm.faces.new((verts[0], loops[0][t], loops[0][s])))
        for lower, upper in zip(loops[:-1], loops[1:]):
            faces.append(bm.faces.new((lower[s], lower[t], upper[t], upper[s])))
        faces.append(bm.faces.new((loops[-1][s], loops[-1][t], verts[-1])))
    for face in faces:
        face.smooth = True
    return verts


def _add_box(bm, corners):
    """Box from 8 corners ordered (end, x, z) as ``_foot_box`` makes them."""
    v = [bm.verts.new(c) for c in corners]
    for quad in ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                 (1, 5, 7, 3)):
        bm.faces.new([v[i] for i in quad])
    return v


def _build_body_mesh(name, heads, tails):
    """The body mesh with one vertex group per bone; vertices in the armature's space."""
    import bmesh
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    deform = bm.verts.layers.deform.verify()
    group_index = {bone: i for i, bone in enumerate(JOINT_BONES)}
    for bone, kind, geometry in _body_parts(heads, tails):
        verts = _add_capsule(bm, *geometry) if kind == "capsule" else _add_box(bm, geometry)
        for vert in verts:
            vert[deform][group_index[bone]] = 1.0
    bmesh.ops.recalc_face_normals(bm, faces=bm.faces[:])
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _target_collection(context, obj):
    """Link ``obj`` where the user works, or the scene's collection if that is excluded."""
    collection = context.collection or context.scene.collection
    collection.objects.link(obj)
    if obj.name not in context.view_layer.objects:
        collection.objects.unlink(obj)
        context.scene.collection.objects.link(obj)
    return obj.users_collection[0]


def create_character(context, name: str = "AMD Character") -> bpy.types.Object:
    """A HumanML3D armature with a skinned body mesh, at the 3D cursor; returns the armature.

    Works headless (edit bones need Edit Mode, entered through the active object, not a
    viewport). Leaves the new armature active and selected, in Object Mode.
    """
    import numpy as np
    if context.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    heads, tails = _rest_bones()

    armature = bpy.data.armatures.new(name)
    rig = bpy.data.objects.new(name, armature)
    collection = _target_collection(context, rig)
    rig.location = context.scene.cursor.location
    rig.show_in_front = True  # the bones stay visible inside the body
    for obj in context.selected_objects:
        obj.select_set(False)
    context.view_layer.objects.active = rig
    rig.select_set(True)

    bpy.ops.object.mode_set(mode="EDIT")
    try:
        edit_bones = {}
        for j, bone_name in enumerate(JOINT_BONES):
            bone = armature.edit_bones.new(bone_name)
            bone.head, bone.tail = heads[j], tails[j]
            # The feet (ankle and toe bones) point forward: their Z axis is up.
            bone.align_roll(_UP if bone_name.endswith(("_ankle", "_foot")) else _FORWARD)
            bone.use_connect = False
            parent = HUMANML3D.parents[j]
            if parent >= 0:
                bone.parent = edit_bones[JOINT_BONES[parent]]
            edit_bones[bone_name] = bone
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    for pose_bone in rig.pose.bones:
        pose_bone.rotation_mode = "QUATERNION"

    body = bpy.data.objects.new(f"{rig.name} Body", _build_body_mesh(f"{rig.name} Body",
                                                                     heads, tails))
    for bone_name in JOINT_BONES:
        body.vertex_groups.new(name=bone_name)
    collection.objects.link(body)
    body.parent = rig
    modifier = body.modifiers.new("Armature", "ARMATURE")
    modifier.object = rig
    return rig


class AMD_OT_create_armature(bpy.types.Operator):
    """Add a HumanML3D armature with a simple body at the 3D cursor and make it the target"""
    bl_idname = "amd.create_armature"
    bl_label = "Create Armature"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context) -> bool:
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode to create an armature")
            return False
        return True

    def execute(self, context) -> set[str]:
        # Needs only numpy (runtime.motion.skeleton), which every Blender ships: works before the
        # model's dependencies are installed.
        rig = create_character(context)
        context.scene.amd.target = rig
        self.report({"INFO"}, f"Created {rig.name} with {len(rig.data.bones)} bones")
        return {"FINISHED"}


classes = (AMD_OT_create_armature,)
register, unregister = bpy.utils.register_classes_factory(classes)
