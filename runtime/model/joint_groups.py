"""Body parts an edit may regenerate, and which of the 263 features belong to which joint.

A group is a set of joint names of ``runtime.motion.skeleton.HUMANML3D``. Editing a group on a
range keeps every feature that belongs to the other joints, so their channels come back
bit for bit. Which feature belongs to which joint (HumanML3D's layout, see
``runtime.motion.features.FeatureLayout``):

* ``ric``, ``rot6d`` (joints 1..21) and ``local_vel`` (all 22): the joint's own columns;
* the root channels (heading velocity, ground velocity, height): the pelvis, so the root
  path is kept unless the pelvis is edited (the legs and whole-body groups);
* the four foot contacts: HumanML3D's order ``feet_left + feet_right`` = l_ankle, l_foot,
  r_ankle, r_foot, each with its joint.

The upper-body preset is exactly the mask Edit Upper Body always used (the root, the
foot contacts and the lower-body joints kept).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..motion.skeleton import HUMANML3D, LOWER_BODY_JOINTS

if TYPE_CHECKING:  # numpy and the skeleton only: the panel lists the groups without torch
    from ..motion.features import FeatureLayout

_NAMES = HUMANML3D.names
LEGS = tuple(_NAMES[j] for j in LOWER_BODY_JOINTS)
LEFT_ARM = ("l_collar", "l_shoulder", "l_elbow", "l_wrist")
RIGHT_ARM = ("r_collar", "r_shoulder", "r_elbow", "r_wrist")
HEAD_AND_NECK = ("neck", "head")

# Preset id -> (label, joint names). The ids are what the CLI and the panel use.
PRESETS: dict[str, tuple[str, tuple[str, ...]]] = {
    "left_arm": ("Left Arm", LEFT_ARM),
    "right_arm": ("Right Arm", RIGHT_ARM),
    "arms": ("Both Arms", LEFT_ARM + RIGHT_ARM),
    "head": ("Head and Neck", HEAD_AND_NECK),
    "legs": ("Legs", LEGS),
    "upper_body": ("Upper Body", tuple(n for n in _NAMES if n not in LEGS)),
    "whole_body": ("Whole Body", tuple(_NAMES)),
}


def joints_of(names) -> tuple[int, ...]:
    """Sorted joint indices of ``names`` (joint names or preset ids, mixed); a clear error
    names whatever is neither."""
    indices: set[int] = set()
    for name in names:
        name = name.strip()
        if name in PRESETS:
            indices |= {_NAMES.index(n) for n in PRESETS[name][1]}
        elif name in _NAMES:
            indices.add(_NAMES.index(name))
        else:
            raise ValueError(f"{name!r} is neither a joint ({', '.join(_NAMES)}) nor a group "
                             f"({', '.join(PRESETS)})")
    if not indices:
        raise ValueError("no joints to edit: name a group or at least one joint")
    return tuple(sorted(indices))


def parse_joints(text: str) -> tuple[int, ...]:
    """``"left_arm,head"`` or ``"l_elbow, l_wrist"`` -> joint indices."""
    return joints_of([part for part in text.split(",") if part.strip()])


def edits_root(joints) -> bool:
    """Whether editing ``joints`` regenerates the root path (the pelvis is among them)."""
    return HUMANML3D.index("pelvis") in set(joints)


def contact_joints() -> tuple[int, ...]:
    """The joint each foot-contact column belongs to, in column order."""
    return HUMANML3D.feet_left + HUMANML3D.feet_right


def columns_of(joints, layout: FeatureLayout) -> np.ndarray:
    """Every feature column that belongs to ``joints`` (sorted): their ric, rot6d and
    local-velocity columns, the root channels with the pelvis, the foot contacts with
    their ankle or foot."""
    joints = tuple(sorted(set(joints)))
    if layout.num_joints != HUMANML3D.num_joints:
        raise ValueError("joint groups are defined on the 22-joint HumanML3D skeleton")
    columns = [layout.joint_columns(joints)]
    if edits_root(joints):
        columns.append(np.arange(layout.root.start, layout.root.stop))
    columns.append(np.asarray([layout.foot_contact.start + i
                               for i, j in enumerate(contact_joints()) if j in joints], int))
    return np.unique(np.concatenate(columns).astype(int))


def joint_group_mask(frames: int, start: int, end: int, joints,
                     layout: FeatureLayout) -> np.ndarray:
    """Known features (frames, D): everything outside [start, end), and inside it every
    feature that does not belong to ``joints``."""
    from .editing import check_range
    check_range(frames, start, end)
    known = np.ones((frames, layout.dim), dtype=bool)
    known[start:end, columns_of(joints, layout)] = False
    return known
