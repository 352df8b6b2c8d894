"""A generated motion as a BVH on the 22-joint skeleton, and back.

The file is rotation-driven (root position + one rotation per joint, T-pose rest), in
centimetres like most BVH tools expect, so Blender's importer builds a normal armature.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..motion.bone_directions import mended_directions
from ..motion.bvh import write_bvh
from .mocap import AMD_22, load_mocap
from ..motion.pose import bone_lengths, children_of, local_rotations, rest_offsets, rotation_matrices
from ..motion.skeleton import FPS, HUMANML3D

_END_SITE_LENGTH = 0.08  # metres: gives the leaf bones (head, hands, feet) a visible length


def write_motion_bvh(path: str | Path, joints: np.ndarray, fps: float = FPS) -> None:
    """Write joint positions (T, 22, 3) in metres as a BVH."""
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (22, 3):
        raise ValueError(f"expected joints (T, 22, 3), got {joints.shape}")
    # Rotations over fixed offsets play directions only: a bone the network shrank takes
    # the direction of the frames around it (``bone_directions``).
    joints = mended_directions(joints)
    scale = 1.0 / AMD_22.metres_per_unit
    offsets = rest_offsets(bone_lengths(joints)) * scale
    local = local_rotations(joints)
    children = children_of(HUMANML3D)
    leaf_dirs = {15: (0.0, 1.0, 0.0), 20: (1.0, 0.0, 0.0), 21: (-1.0, 0.0, 0.0),
                 10: (0.0, 0.0, 1.0), 11: (0.0, 0.0, 1.0)}
    end_sites = {j: np.array(leaf_dirs[j]) * _END_SITE_LENGTH * scale
                 for j in range(22) if not children[j]}
    write_bvh(path, names=list(HUMANML3D.names), parents=list(HUMANML3D.parents),
              offsets=offsets, root_positions=joints[:, 0] * scale,
              rotations=rotation_matrices(local), frame_time=1.0 / fps, end_sites=end_sites)


def read_motion_bvh(path: str | Path) -> np.ndarray:
    """Joint positions (T, 22, 3) in metres of a BVH this module wrote (or any 20 fps rig)."""
    return load_mocap(path).joints
