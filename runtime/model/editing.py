"""What editing keeps: masks for in-betweening and upper-body editing, and the root fix.

In-betweening keeps every feature of the frames outside [start, end). Upper-body editing
keeps, inside the range, the root channels, the foot contacts and every feature of the
lower-body joints (pelvis, hips, knees, ankles, feet), and everything outside the range.

Features store the root as velocities, so frames after an in-between range would land
wherever the generated range walked to. ``match_root_path`` spreads the difference in
heading and displacement evenly over the generated frames' root velocities, so the kept
frames after the range are where they were, in world space too.
"""
from __future__ import annotations

import numpy as np
import torch

from ..motion.features import FeatureLayout, recover_root
from ..motion.quaternion import qrot
from ..motion.skeleton import LOWER_BODY_JOINTS


def check_range(frames: int, start: int, end: int) -> None:
    if not 0 <= start < end <= frames:
        raise ValueError(f"the edited range {start}..{end} must lie within the motion's "
                         f"{frames} frames and be non-empty")


def inbetween_mask(frames: int, start: int, end: int, layout: FeatureLayout) -> np.ndarray:
    """Known features (frames, D): True outside the edited range."""
    check_range(frames, start, end)
    known = np.ones((frames, layout.dim), dtype=bool)
    known[start:end] = False
    return known


def lower_body_columns(layout: FeatureLayout) -> np.ndarray:
    columns = np.concatenate([np.arange(layout.root.start, layout.root.stop),
                              layout.joint_columns(LOWER_BODY_JOINTS),
                              np.arange(layout.foot_contact.start, layout.foot_contact.stop)])
    return np.unique(columns)


def upper_body_mask(frames: int, start: int, end: int, layout: FeatureLayout) -> np.ndarray:
    """Known features (frames, D): all outside the range, the lower body inside it."""
    check_range(frames, start, end)
    known = np.ones((frames, layout.dim), dtype=bool)
    known[start:end] = False
    known[start:end, lower_body_columns(layout)] = True
    return known


def keep_known(generated: np.ndarray, given: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Exactly the given values where known (raw features, bit for bit)."""
    return np.where(known, given, generated)


def match_root_path(generated: np.ndarray, original: np.ndarray, start: int, end: int,
                    layout: FeatureLayout) -> np.ndarray:
    """Adjust the root velocities of frames [start, end) so frame ``end`` onward keeps its
    original world heading and position. Raw features (T, D); returns a copy."""
    out = np.array(generated, dtype=np.float64)
    if end >= len(out):
        return out.astype(generated.dtype)
    rot = layout.root_rot_vel.start
    # Heading at frame `end` is the sum of rotation velocities before it.
    out[start:end, rot] += (original[start:end, rot].sum() - out[start:end, rot].sum()) / (end - start)

    def root_position(features: np.ndarray) -> np.ndarray:
        _, position = recover_root(torch.from_numpy(np.asarray(features, np.float64)))
        return position.numpy()

    # The step into frame k + 1 is frame k's local velocity turned by the heading at k + 1;
    # adding the same world offset to each of the range's steps moves frame `end` by the
    # missing displacement and leaves every other frame's heading alone.
    missing = root_position(original)[end, [0, 2]] - root_position(out)[end, [0, 2]]
    r_rot, _ = recover_root(torch.from_numpy(out))
    per_step = torch.zeros(end - start, 3, dtype=torch.float64)
    per_step[:, 0], per_step[:, 2] = missing[0] / (end - start), missing[1] / (end - start)
    local = qrot(r_rot[start + 1:end + 1], per_step).numpy()                    # world -> local
    out[start:end, layout.root_lin_vel.start] += local[:, 0]
    out[start:end, layout.root_lin_vel.start + 1] += local[:, 2]
    return out.astype(generated.dtype)
