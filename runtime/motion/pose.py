"""Joint rotations of the 22-joint skeleton from positions: the rig view of a motion.

HumanML3D's own rot6d channels rotate each bone on its own (the two hips and the spine
leave the pelvis with three unrelated rotations), which no armature can play. A rig needs
one rotation per joint that carries all of its children, so this module fits them:

* the rest pose is a T-pose: spine, neck and head up, arms along +-X, legs down, feet
  forward, with the SMPL configuration of the pelvis's and spine3's children (measured on
  the HumanML3D reference clip, where they are rigid to 1e-6);
* a joint with several children gets the least-squares rotation (Kabsch) taking its rest
  child directions onto the current ones;
* a joint with one child gets the shortest arc from where its parent's rotation puts the
  child to where the child is, so twist is inherited, never invented;
* joints without children (head, wrists, feet) keep their parent's rotation.

Forward kinematics of these rotations over rest offsets with the motion's bone lengths
reproduces the positions exactly whenever bone lengths are constant and the multi-child
joints are rigid, as they are for real data.
"""
from __future__ import annotations

import numpy as np
import torch

from .quaternion import qbetween, qmul, qinv, qrot, quaternion_to_matrix, matrix_to_quaternion
from .skeleton import HUMANML3D, REST_DIRECTIONS, Skeleton, rest_offsets  # noqa: F401 (re-exported)

def children_of(skeleton: Skeleton) -> list[list[int]]:
    children: list[list[int]] = [[] for _ in range(skeleton.num_joints)]
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[p].append(j)
    return children


def topological_order(skeleton: Skeleton) -> list[int]:
    order, children = [0], children_of(skeleton)
    for j in order:
        order.extend(children[j])
    return order


def bone_lengths(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Mean length over frames of the bone ending at each joint (J,), 0 for the root."""
    parents = np.array(skeleton.parents[1:])
    lengths = np.linalg.norm(joints[:, 1:] - joints[:, parents], axis=-1).mean(axis=0)
    return np.concatenate([[0.0], lengths])


def kabsch(rest: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (T, 3, 3) best mapping rest (K, 3) onto current (T, K, 3)."""
    h = torch.einsum("ka,tkb->tab", rest, current)                      # (T, 3, 3)
    u, _, vt = torch.linalg.svd(h)
    d = torch.sign(torch.linalg.det(vt.transpose(-1, -2) @ u.transpose(-1, -2)))
    fix = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    return vt.transpose(-1, -2) @ fix @ u.transpose(-1, -2)


def global_rotations(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """World rotation quaternion of every joint (T, J, 4) for positions (T, J, 3)."""
    pos = torch.as_tensor(np.asarray(joints, np.float64))
    rest = torch.as_tensor(REST_DIRECTIONS)
    children = children_of(skeleton)
    frames = pos.shape[0]
    out = torch.zeros(frames, skeleton.num_joints, 4, dtype=torch.float64)
    identity = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64).expand(frames, 4)
    for j in topological_order(skeleton):
        parent = skeleton.parents[j]
        inherited = identity if parent < 0 else out[:, parent]
        kids = children[j]
        if len(kids) > 1:
            current = pos[:, kids] - pos[:, j:j + 1]                       # (T, K, 3)
            current = current / current.norm(dim=-1, keepdim=True)
            out[:, j] = matrix_to_quaternion(kabsch(rest[kids], current))
        elif len(kids) == 1:
            k = kids[0]
            predicted = qrot(inherited, rest[k].expand(frames, 3))
            swing = qbetween(predicted, pos[:, k] - pos[:, j])
            out[:, j] = qmul(swing, inherited)
        else:
            out[:, j] = inherited
    return out.numpy()


def local_rotations(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Rotation of every joint relative to its parent (T, J, 4); the root's is global."""
    world = torch.as_tensor(global_rotations(joints, skeleton))
    parents = list(skeleton.parents)
    local = world.clone()
    for j in range(1, skeleton.num_joints):
        local[:, j] = qmul(qinv(world[:, parents[j]]), world[:, j])
    return local.numpy()


def forward_kinematics(local: np.ndarray, root_positions: np.ndarray, offsets: np.ndarray,
                       skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Positions (T, J, 3) from local rotations (T, J, 4), root path (T, 3), offsets (J, 3)."""
    local_t = torch.as_tensor(np.asarray(local, np.float64))
    offsets_t = torch.as_tensor(np.asarray(offsets, np.float64))
    frames = local_t.shape[0]
    world = torch.zeros_like(local_t)
    pos = torch.zeros(frames, skeleton.num_joints, 3, dtype=torch.float64)
    for j in topological_order(skeleton):
        parent = skeleton.parents[j]
        if parent < 0:
            world[:, j] = local_t[:, j]
            pos[:, j] = torch.as_tensor(np.asarray(root_positions, np.float64))
        else:
            world[:, j] = qmul(world[:, parent], local_t[:, j])
            pos[:, j] = pos[:, parent] + qrot(world[:, parent], offsets_t[j].expand(frames, 3))
    return pos.numpy()


def rotation_matrices(quaternions: np.ndarray) -> np.ndarray:
    return quaternion_to_matrix(torch.as_tensor(quaternions)).numpy()
