"""Motion capture of any supported rig -> the 22 HumanML3D joints, metres, Y-up, 20 fps.

Each skeleton family has a mapping table: for every SMPL joint, the rig joint (or the mean
of several rig joints) that stands in for it. Rig joints that sit at zero offset from their
parent (CMU's collars and lower neck, CC's pelvis-to-hip) do not mark a distinct place, so
the tables average neighbours instead, as the Bandai table does for spine3.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..motion.bvh import Bvh, BvhError, read_bvh
from ..motion.skeleton import FPS, HUMANML3D


@dataclass(frozen=True)
class RigFamily:
    name: str
    marker_joints: tuple[str, ...]         # all present => this family
    joint_map: tuple[tuple[str, ...], ...]  # per SMPL joint: rig joints to average
    metres_per_unit: float


def _mirror_names(table: dict[str, tuple[str, ...]], left: str, right: str) -> dict:
    out = dict(table)
    for smpl in list(table):
        if smpl.startswith("l_"):
            out["r_" + smpl[2:]] = tuple(n.replace(left, right) for n in table[smpl])
    return out


def _family(name: str, markers: tuple[str, ...], left_table: dict[str, tuple[str, ...]],
            left: str, right: str, metres_per_unit: float) -> RigFamily:
    table = _mirror_names(left_table, left, right)
    missing = [j for j in HUMANML3D.names if j not in table]
    if missing:
        raise AssertionError(f"{name} table lacks {missing}")
    return RigFamily(name, markers, tuple(table[j] for j in HUMANML3D.names), metres_per_unit)


BANDAI_NAMCO = _family(
    "bandai-namco", ("Hips", "UpperLeg_L", "Toes_R", "Chest"),
    {"pelvis": ("Hips",), "spine1": ("Spine",), "spine2": ("Chest",),
     "spine3": ("Chest", "Neck"), "neck": ("Neck",), "head": ("Head",),
     "l_hip": ("UpperLeg_L",), "l_knee": ("LowerLeg_L",), "l_ankle": ("Foot_L",),
     "l_foot": ("Toes_L",), "l_collar": ("Shoulder_L",), "l_shoulder": ("UpperArm_L",),
     "l_elbow": ("LowerArm_L",), "l_wrist": ("Hand_L",)},
    "_L", "_R", 0.01)

# CMU's own 31-joint rig, in the units of the original ASF (length 0.45 in = 1/0.45 in).
CMU_31 = _family(
    "cmu-31", ("Hips", "LeftHip", "Chest2", "LeftCollar"),
    {"pelvis": ("Hips",), "spine1": ("Chest",), "spine2": ("Chest2",),
     "spine3": ("Chest2", "Neck"), "neck": ("Neck",), "head": ("Head",),
     "l_hip": ("LeftHip",), "l_knee": ("LeftKnee",), "l_ankle": ("LeftAnkle",),
     "l_foot": ("LeftToe",), "l_collar": ("Chest2", "LeftShoulder"),
     "l_shoulder": ("LeftShoulder",), "l_elbow": ("LeftElbow",), "l_wrist": ("LeftWrist",)},
    "Left", "Right", 0.0254 / 0.45)

# Reallusion Character Creator (iClone's 101-joint CC_Base rig), centimetres.
CHARACTER_CREATOR = _family(
    "character-creator", ("CC_Base_Pelvis", "CC_Base_L_Thigh", "CC_Base_Spine02"),
    {"pelvis": ("CC_Base_Pelvis",), "spine1": ("CC_Base_Waist",),
     "spine2": ("CC_Base_Spine01",), "spine3": ("CC_Base_Spine02",),
     "neck": ("CC_Base_NeckTwist01",), "head": ("CC_Base_Head",),
     "l_hip": ("CC_Base_L_Thigh",), "l_knee": ("CC_Base_L_Calf",),
     "l_ankle": ("CC_Base_L_Foot",), "l_foot": ("CC_Base_L_ToeBase",),
     "l_collar": ("CC_Base_L_Clavicle",), "l_shoulder": ("CC_Base_L_Upperarm",),
     "l_elbow": ("CC_Base_L_Forearm",), "l_wrist": ("CC_Base_L_Hand",)},
    "_L_", "_R_", 0.01)

# The 22-joint skeleton this project writes (runtime.data.motion_bvh), centimetres.
AMD_22 = RigFamily("amd-22", ("pelvis", "l_hip", "spine3", "r_wrist"),
                   tuple((name,) for name in HUMANML3D.names), 0.01)

FAMILIES = (BANDAI_NAMCO, CMU_31, CHARACTER_CREATOR, AMD_22)


def detect_family(names: list[str]) -> RigFamily:
    present = set(names)
    for family in FAMILIES:
        if all(marker in present for marker in family.marker_joints):
            return family
    raise BvhError("unsupported skeleton: none of the rig families "
                   f"({', '.join(f.name for f in FAMILIES)}) matches its joint names")


@dataclass(frozen=True)
class MocapClip:
    joints: np.ndarray      # (T, 22, 3) metres, Y-up, FPS
    family: str
    source_fps: float
    source_frames: int


def map_to_smpl(bvh: Bvh, family: RigFamily) -> np.ndarray:
    """World positions of the 22 SMPL joints (F, 22, 3) in metres at the file's frame rate."""
    positions, _ = bvh.forward_kinematics()
    index = {name: i for i, name in enumerate(bvh.names)}
    try:
        columns = [[index[name] for name in group] for group in family.joint_map]
    except KeyError as error:
        raise BvhError(f"{family.name} rig is missing joint {error.args[0]!r}") from None
    smpl = np.stack([positions[:, cols].mean(axis=1) for cols in columns], axis=1)
    return smpl * family.metres_per_unit


def resample(joints: np.ndarray, source_fps: float, target_fps: float = FPS) -> np.ndarray:
    """Linear interpolation in time of positions (F, J, 3) onto the target frame rate."""
    duration = (len(joints) - 1) / source_fps
    count = int(np.floor(duration * target_fps + 1e-6)) + 1
    src = np.arange(len(joints)) / source_fps
    dst = np.arange(count) / target_fps
    flat = joints.reshape(len(joints), -1)
    out = np.stack([np.interp(dst, src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape((count,) + joints.shape[1:])


def load_mocap(path: str | Path, *, skip_frames: int = 0) -> MocapClip:
    """Read a BVH of a supported rig and return its 22 joints at 20 fps.

    ``skip_frames`` drops leading frames; beyond those, a leading frame that is a
    different pose altogether (iClone's CMU conversions prepend a T-pose to some trials)
    is detected and dropped, see ``leading_pose_frames``.
    """
    bvh = read_bvh(path)
    family = detect_family(bvh.names)
    joints = map_to_smpl(bvh, family)[skip_frames:]
    joints = joints[leading_pose_frames(joints):]
    if len(joints) < 2:
        raise BvhError(f"{path}: too few frames ({bvh.num_frames})")
    leg = leg_length(joints)
    if not LEG_LENGTH_RANGE[0] <= leg <= LEG_LENGTH_RANGE[1]:
        raise BvhError(f"{path}: legs measure {leg:.2f} m as a {family.name} rig; "
                       "the file's units are not the family's")
    return MocapClip(resample(joints, bvh.fps), family.name, bvh.fps, bvh.num_frames)


# A frame-to-frame jump this large (metres, any joint) is no motion at mocap rates.
LEADING_POSE_JUMP = 0.5


def leading_pose_frames(joints: np.ndarray, max_frames: int = 3) -> int:
    """How many leading frames (F, 22, 3) are a separate pose, not the motion's start.

    The iClone CMU trials 007_03-12 start with a T-pose 2.4-3 m away from the motion; the
    other trials' first frame is motion (their frame counts match the CMU index). A jump
    over LEADING_POSE_JUMP and ten times the clip's median step marks such a frame.
    """
    if len(joints) < 8:
        return 0
    steps = np.abs(np.diff(joints[:60], axis=0)).max(axis=(1, 2))
    typical = float(np.median(steps[max_frames:]))
    count = 0
    while count < max_frames and steps[count] > max(LEADING_POSE_JUMP, 10 * typical):
        count += 1
    return count


# Hip to ankle of an adult (or a child's 0.4 m); outside it the units are wrong.
LEG_LENGTH_RANGE = (0.35, 1.3)


def leg_length(joints: np.ndarray) -> float:
    """Median hip-knee-ankle length (m) over frames of the left leg of (F, 22, 3) joints."""
    thigh = np.linalg.norm(joints[:, 4] - joints[:, 1], axis=-1)
    shin = np.linalg.norm(joints[:, 7] - joints[:, 4], axis=-1)
    return float(np.median(thigh + shin))
