"""Generated 22-joint motion onto any armature's rest pose: bone rotations, root path, feet.

The armature arrives as plain arrays (``RigRest``: rest heads and orientations in
armature space, parents), so this module knows nothing of Blender and runs in tests
without it. Blender's pose convention is reproduced exactly: a bone's posed matrix is
``M_parent · (Rest_parent⁻¹ · Rest_bone) · Basis``.

The method, per frame:

* joint positions go from HumanML3D's Y-up, +Z-forward frame to Blender's Z-up,
  -Y-forward frame and are scaled by the rig's leg length over the motion's;
* every mapped bone gets a *delta* rotation from its own rest pose: a bone with several
  mapped children (pelvis, chest) the least-squares rotation (Kabsch) taking its rest
  child directions onto the current ones, a bone with one the shortest arc from where its
  parent's delta puts the child, a leaf its parent's delta. Working from the rig's rest
  pose, not a T-pose, is what makes A-pose rigs, bone rolls and odd bone axes come out
  right: at the rest directions every delta is the identity whatever the bone axes are;
* unmapped bones keep their rest relation to their parent (identity basis), so extra
  spine, twist or root bones ride along;
* the hips (or, with root motion on the root bone, the root's ground projection and the
  hips above it) follow the pelvis path, and one constant vertical offset puts the lowest
  foot of the whole motion at the rig's rest foot height: feet stay on the floor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .pose import children_of, kabsch
from .quaternion import matrix_to_quaternion, qbetween, qfix, quaternion_to_matrix
from .skeleton import HML_TO_BLENDER, HUMANML3D, to_blender, to_humanml3d  # noqa: F401
from .skeleton import REQUIRED_JOINTS, missing_joints  # noqa: F401 (re-exported)

LEFT_LEG = (1, 4, 7)     # l_hip, l_knee, l_ankle
RIGHT_LEG = (2, 5, 8)
FOOT_JOINTS = (7, 8, 10, 11)
ROOT_MOTION_CHOICES = ("HIPS", "ROOT")


@dataclass(frozen=True)
class RigRest:
    """An armature's rest pose in armature space, bones ordered parents first."""
    names: tuple[str, ...]
    parents: tuple[int, ...]         # index into names, -1 for a root bone
    heads: np.ndarray                # (B, 3)
    orientations: np.ndarray         # (B, 3, 3) rest rotation (matrix_local's 3×3, unit axes)
    connected: tuple[bool, ...]      # use_connect: such a bone cannot be translated

    def __post_init__(self):
        for b, p in enumerate(self.parents):
            if p >= b:
                raise ValueError(f"bone {self.names[b]!r} comes before its parent")

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclass
class Retargeted:
    rotations: np.ndarray            # (T, B, 4) basis quaternions (w, x, y, z), sign-continuous
    locations: np.ndarray            # (T, B, 3) basis locations (zero except moved bones)
    world: np.ndarray                # (T, B, 3, 3) posed orientations, armature space
    heads: np.ndarray                # (T, B, 3) posed heads, armature space
    moved: tuple[int, ...]           # bones whose location channels carry the root motion
    scale: float                     # rig metres per motion metre


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _kabsch(rest: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) best taking rest directions (K, 3) onto current ones (T, K, 3)."""
    return kabsch(torch.from_numpy(rest), torch.from_numpy(current)).numpy()


def _shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) turning directions a (T, 3) onto b (T, 3) the shortest way."""
    return quaternion_to_matrix(qbetween(torch.from_numpy(a), torch.from_numpy(b))).numpy()


def _mapped_children(joint_bones: dict[int, int]) -> dict[int, list[int]]:
    """Nearest mapped descendants of each mapped joint along the HumanML3D tree."""
    out: dict[int, list[int]] = {j: [] for j in joint_bones}
    for j in joint_bones:
        p = HUMANML3D.parents[j]
        while p >= 0 and p not in joint_bones:
            p = HUMANML3D.parents[p]
        if p >= 0:
            out[p].append(j)
    return out


def _leg_length(points: np.ndarray) -> float:
    """Mean of both legs' hip-knee-ankle length for (..., 22, 3) positions."""
    total = 0.0
    for leg in (LEFT_LEG, RIGHT_LEG):
        segs = np.linalg.norm(points[..., leg[1:], :] - points[..., leg[:-1], :], axis=-1)
        total += float(segs.sum(-1).mean())
    return total / 2


def joint_deltas(joints: np.ndarray, rest: RigRest, joint_bones: dict[int, int]) -> dict[int, np.ndarray]:
    """Delta rotation (T, 3, 3) from rest of every mapped joint's bone, for positions (T, 22, 3)
    already in the rig's frame and scale."""
    children = _mapped_children(joint_bones)
    frames = len(joints)
    deltas: dict[int, np.ndarray] = {}
    order = [j for j in range(HUMANML3D.num_joints) if j in joint_bones]  # parents first
    for j in order:
        parent = HUMANML3D.parents[j]
        while parent >= 0 and parent not in joint_bones:
            parent = HUMANML3D.parents[parent]
        inherited = deltas[parent] if parent >= 0 else np.broadcast_to(np.eye(3), (frames, 3, 3))
        kids = children[j]
        head = rest.heads[joint_bones[j]]
        if len(kids) > 1:
            rest_dirs = _unit(np.stack([rest.heads[joint_bones[k]] - head for k in kids]))
            current = _unit(joints[:, kids] - joints[:, j:j + 1])               # (T, K, 3)
            deltas[j] = _kabsch(rest_dirs, current)
        elif len(kids) == 1:
            k = kids[0]
            predicted = inherited @ (rest.heads[joint_bones[k]] - head)         # (T, 3)
            deltas[j] = _shortest_arc(predicted, joints[:, k] - joints[:, j]) @ inherited
        else:
            deltas[j] = np.array(inherited)
    return deltas


def _pose(rest: RigRest, world: np.ndarray, targets: dict[int, np.ndarray]):
    """Heads (T, B, 3) and basis locations (T, B, 3) for posed orientations ``world`` and
    head targets of the moved bones; every other head follows its parent."""
    frames, bones = world.shape[:2]
    heads = np.zeros((frames, bones, 3))
    locations = np.zeros((frames, bones, 3))
    for b in range(bones):
        p = rest.parents[b]
        rb = rest.orientations[b]
        if p < 0:
            predicted = np.broadcast_to(rest.heads[b], (frames, 3))
            frame_rot = np.broadcast_to(np.eye(3), (frames, 3, 3))
        else:
            rp = rest.orientations[p]
            frame_rot = world[:, p] @ rp.T                                       # (T, 3, 3)
            predicted = heads[:, p] + frame_rot @ (rest.heads[b] - rest.heads[p])
        if b in targets and not rest.connected[b]:
            heads[:, b] = targets[b]
            # loc = R_b^T (R_p W_p^T (h - h_p) - (t_b - t_p)), i.e. undo the parent frame
            offset = np.einsum("tji,tj->ti", frame_rot, targets[b] - predicted)   # (T, 3)
            locations[:, b] = offset @ rb
        else:
            heads[:, b] = predicted
    return heads, locations


def propagate_unmapped(rest: RigRest, world: np.ndarray, mapped) -> np.ndarray:
    """Orientations (T, B, 3, 3) of bones not in ``mapped`` from their parents' (in place)."""
    mapped = set(mapped)
    for b, p in enumerate(rest.parents):
        if b in mapped:
            continue
        world[:, b] = (world[:, p] @ rest.orientations[p].T @ rest.orientations[b] if p >= 0
                       else rest.orientations[b])
    return world


def basis_rotations(rest: RigRest, world: np.ndarray) -> np.ndarray:
    """Basis quaternions (T, B, 4) that give posed orientations ``world`` (T, B, 3, 3)."""
    local = np.empty_like(world)
    for b, p in enumerate(rest.parents):
        rb = rest.orientations[b]
        if p < 0:
            local[:, b] = rb.T @ world[:, b]
        else:
            local[:, b] = rb.T @ rest.orientations[p] @ np.swapaxes(world[:, p], -1, -2) @ world[:, b]
    # Neighbouring keys on the same hemisphere, so interpolation takes the short way.
    return qfix(matrix_to_quaternion(torch.from_numpy(local))).numpy()           # (T, B, 4)


def retarget(joints: np.ndarray, rest: RigRest, joint_bones: dict[int, int], *,
             root_motion: str = "HIPS", root_bone: int | None = None,
             in_rig_space: bool = False) -> Retargeted:
    """Pose ``rest`` to follow HumanML3D joints (T, 22, 3) in metres.

    ``joint_bones`` maps joint index -> bone index. ``root_motion`` "HIPS" moves the
    pelvis bone; "ROOT" moves ``root_bone`` (an unmapped ancestor of the pelvis bone)
    along the ground and the pelvis bone above it. The motion's first pelvis position lands
    on the ground plane under the rig's rest hips.
    ``in_rig_space``: the joints are already where the rig's bones should be (HumanML3D
    axes, rig units), as when editing the rig's own animation: no scale, shift or floor.
    """
    missing = missing_joints(joint_bones)
    if missing:
        raise ValueError("these joints have no bone in the bone map: " + ", ".join(missing))
    if root_motion not in ROOT_MOTION_CHOICES:
        raise ValueError(f"root motion goes to one of {ROOT_MOTION_CHOICES}, got {root_motion!r}")
    hips = joint_bones[0]
    if root_motion == "ROOT":
        if root_bone is None:
            raise ValueError("root motion on the root bone needs a root bone")
        # Usually the root is the hips' top ancestor; in constraint rigs (Rigify) it carries
        # the hips through a constraint instead. Either way it must not ride on the hips.
        below = root_bone
        while below >= 0 and below != hips:
            below = rest.parents[below]
        if below == hips:
            raise ValueError(f"bone {rest.names[root_bone]!r} is the hips bone "
                             f"{rest.names[hips]!r} or below it, not a root")
    joints = to_blender(joints)                                                  # (T, 22, 3)
    frames = len(joints)
    rest_joints = np.zeros((22, 3))
    for j, b in joint_bones.items():
        rest_joints[j] = rest.heads[b]
    scale = 1.0 if in_rig_space else _leg_length(rest_joints) / max(_leg_length(joints), 1e-9)
    joints = joints * scale
    if not in_rig_space:
        start = rest.heads[hips]
        joints[..., :2] += start[:2] - joints[0, 0, :2]

    deltas = joint_deltas(joints, rest, joint_bones)
    bone_joint = {b: j for j, b in joint_bones.items()}
    world = np.empty((frames, len(rest.names), 3, 3))
    for b in bone_joint:
        world[:, b] = deltas[bone_joint[b]] @ rest.orientations[b]
    propagate_unmapped(rest, world, bone_joint)

    def targets_for(pelvis: np.ndarray) -> dict[int, np.ndarray]:
        targets = {hips: pelvis}
        if root_motion == "ROOT":
            ground = pelvis.copy()
            ground[:, 2] = rest.heads[root_bone][2]
            targets[root_bone] = ground
        return targets

    pelvis = joints[:, 0].copy()
    heads, _ = _pose(rest, world, targets_for(pelvis))
    feet = [joint_bones[j] for j in FOOT_JOINTS if j in joint_bones]
    if not in_rig_space:
        pelvis[:, 2] += rest.heads[feet, 2].min() - heads[:, feet, 2].min()
    targets = targets_for(pelvis)
    heads, locations = _pose(rest, world, targets)
    moved = tuple(sorted(b for b in targets if not rest.connected[b]))
    return Retargeted(basis_rotations(rest, world), locations, world, heads, moved, scale)


def resample(values: np.ndarray, source_fps: float, target_fps: float,
             frames: int | None = None) -> np.ndarray:
    """Linear resampling of (T, ...) along time from one frame rate to another.

    Positions interpolate linearly without artefacts, so motion is resampled as joints,
    before any rotation is fitted. ``frames`` defaults to covering the same duration."""
    values = np.asarray(values, np.float64)
    count = len(values)
    if frames is None:
        frames = max(int(round((count - 1) * target_fps / source_fps)) + 1, 1)
    times = np.arange(frames) * source_fps / target_fps                       # in source frames
    times = np.clip(times, 0, count - 1)
    low = np.floor(times).astype(int)
    high = np.minimum(low + 1, count - 1)
    w = (times - low).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[low] * (1 - w) + values[high] * w


def fit_ground_similarity(source: np.ndarray, target: np.ndarray):
    """Yaw about the up axis, uniform scale and translation best taking source points
    (..., 3) onto target points (..., 3), HumanML3D axes (y up). Returns a function."""
    src = np.asarray(source, np.float64).reshape(-1, 3)
    dst = np.asarray(target, np.float64).reshape(-1, 3)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    # 2-D Procrustes in the ground plane (x, z); height only scales and shifts.
    sxz, dxz = a[:, [0, 2]], b[:, [0, 2]]
    cross = (sxz[:, 0] * dxz[:, 1] - sxz[:, 1] * dxz[:, 0]).sum()
    dot = (sxz * dxz).sum()
    angle = np.arctan2(cross, dot)
    c, s = np.cos(angle), np.sin(angle)
    # rotation about y taking (x, z) by angle in the x-z plane
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    rotated = a @ rot.T
    scale = (rotated * b).sum() / max((rotated * rotated).sum(), 1e-12)

    def apply(points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, np.float64) - mu_s) @ rot.T * scale + mu_d
    return apply


def complete_joints(partial: np.ndarray) -> np.ndarray:
    """All 22 joints (T, 22, 3) from positions with NaN rows for joints the rig lacks
    (spine segments, collars, neck, toes): interior joints on the line between their
    nearest known parent and child at template-length proportions, end joints continuing
    their parent bone by the template length."""
    joints = np.array(partial, np.float64)
    known = ~np.isnan(joints).any(axis=(0, 2))
    lengths = np.asarray(HUMANML3D.bone_lengths)
    children = children_of(HUMANML3D)
    for j in range(22):
        if known[j]:
            continue
        parent = HUMANML3D.parents[j]
        down, length_down = j, 0.0
        while not known[down] and children[down]:
            down = children[down][0]
            length_down += lengths[down]
        if known[down] and parent >= 0:
            w = lengths[j] / max(lengths[j] + length_down, 1e-9)
            joints[:, j] = joints[:, parent] + w * (joints[:, down] - joints[:, parent])
        elif parent >= 0:
            grand = HUMANML3D.parents[parent]
            direction = _unit(joints[:, parent] - joints[:, grand]) if grand >= 0 else 0.0
            joints[:, j] = joints[:, parent] + direction * lengths[j]
        known[j] = True
    return joints

