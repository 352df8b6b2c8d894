"""Joining atomic clips into one continuous motion (the composite sequences).

Each clip is split into a heading-relative pose and a root path, as a character
controller would see it: per frame the pose in the root's facing frame, the change of
facing, and the root's velocity in the facing frame. Clips are laid end to end with their
last/first ``blend`` frames overlapping; inside the overlap every one of those quantities
is cross-faded with a smoothstep, and the root path is integrated again from the start.
Velocities, not positions, are blended, so the root never jumps and the second clip's
position and heading are wherever the first one left the character: no foot teleports,
and every frame outside the overlaps is a rigid copy of its source frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..motion.skeleton import HUMANML3D, Skeleton

HEADING_SMOOTHING_SIGMA = 3.0  # frames; only shapes the blend, exact elsewhere


@dataclass(frozen=True)
class RootRelative:
    pose: np.ndarray          # (T, J, 3) joints minus root xz, rotated into the facing frame
    turn: np.ndarray          # (T,) heading change from frame t to t+1 (last: repeated)
    velocity: np.ndarray      # (T, 2) root xz step to the next frame, facing frame
    heading0: float
    root0: np.ndarray         # (2,) xz of the first frame


def _yaw(points: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate xz of (T, ..., 3) points by angle (T,) about +Y (x toward z positive is +)."""
    c, s = np.cos(angle), np.sin(angle)
    while c.ndim < points.ndim - 1:
        c, s = c[..., None], s[..., None]
    x, z = points[..., 0], points[..., 2]
    out = points.copy()
    out[..., 0] = c * x + s * z
    out[..., 2] = -s * x + c * z
    return out


def headings(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Facing angle per frame (T,), radians, 0 = facing +Z, unwrapped and lightly smoothed."""
    r_hip, l_hip, r_sh, l_sh = skeleton.face_joints
    across = (joints[:, l_hip] - joints[:, r_hip]) + (joints[:, l_sh] - joints[:, r_sh])
    forward = np.cross(across, np.array([0.0, 1.0, 0.0]))
    angle = np.unwrap(np.arctan2(forward[:, 0], forward[:, 2]))
    return gaussian_filter1d(angle, HEADING_SMOOTHING_SIGMA, mode="nearest")


def to_root_relative(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> RootRelative:
    heading = headings(joints, skeleton)
    root = joints[:, 0, [0, 2]]
    centred = joints.copy()
    centred[..., 0] -= root[:, None, 0]
    centred[..., 2] -= root[:, None, 1]
    pose = _yaw(centred, -heading)
    step = np.zeros((len(joints), 3))
    step[:-1, [0, 2]] = root[1:] - root[:-1]
    velocity = _yaw(step, -heading)[:, [0, 2]]
    turn = np.zeros(len(joints))
    turn[:-1] = np.diff(heading)
    # The last frame has no step of its own; carrying the previous one over keeps a blend
    # that ends there from braking to a halt (reconstruction never uses it).
    turn[-1], velocity[-1] = turn[-2], velocity[-2]
    return RootRelative(pose, turn, velocity, float(heading[0]), root[0].copy())


def from_root_relative(motion: RootRelative) -> np.ndarray:
    heading = motion.heading0 + np.concatenate([[0.0], np.cumsum(motion.turn[:-1])])
    step = np.zeros((len(heading), 3))
    step[:, [0, 2]] = motion.velocity
    world_step = _yaw(step, heading)[:, [0, 2]]
    root = motion.root0 + np.concatenate([[[0.0, 0.0]], np.cumsum(world_step[:-1], axis=0)])
    joints = _yaw(motion.pose, heading)
    joints[..., 0] += root[:, None, 0]
    joints[..., 2] += root[:, None, 1]
    return joints


def _smoothstep(n: int) -> np.ndarray:
    x = np.arange(1, n + 1) / (n + 1)
    return x * x * (3 - 2 * x)


def join_clips(clips: list[np.ndarray], blend: int = 10,
               skeleton: Skeleton = HUMANML3D) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Join clips (each (T_i, J, 3), metres, on the floor) into one motion.

    Returns the joints (sum T_i - blend (n - 1), J, 3) and each clip's (start, end) frame
    span in it, the overlaps shared by neighbours. The first clip keeps its placement.
    """
    if not clips:
        raise ValueError("join_clips needs at least one clip")
    if any(len(c) <= 2 * blend for c in clips[1:-1]) or any(len(c) <= blend for c in clips):
        raise ValueError(f"every clip must be longer than the {blend}-frame blend "
                         "(twice that for inner clips)")
    parts = [to_root_relative(c, skeleton) for c in clips]
    pose, turn, velocity = parts[0].pose, parts[0].turn, parts[0].velocity
    spans = [(0, len(clips[0]))]
    weight = _smoothstep(blend)
    for part in parts[1:]:
        start = len(pose) - blend
        w3, w1 = weight[:, None, None], weight[:, None]
        mixed_pose = (1 - w3) * pose[start:] + w3 * part.pose[:blend]
        mixed_turn = (1 - weight) * turn[start:] + weight * part.turn[:blend]
        mixed_vel = (1 - w1) * velocity[start:] + w1 * part.velocity[:blend]
        pose = np.concatenate([pose[:start], mixed_pose, part.pose[blend:]])
        turn = np.concatenate([turn[:start], mixed_turn, part.turn[blend:]])
        velocity = np.concatenate([velocity[:start], mixed_vel, part.velocity[blend:]])
        spans.append((start, start + len(part.pose)))
    joined = RootRelative(pose, turn, velocity, parts[0].heading0, parts[0].root0)
    return from_root_relative(joined), spans
