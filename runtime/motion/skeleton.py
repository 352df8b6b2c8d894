"""The 22-joint HumanML3D (SMPL body) skeleton and the 21-joint KIT-ML skeleton.

Joint order, kinematic chains and the raw offset directions are HumanML3D's
(``paramUtil.t2m_*``). The template bone lengths are the lengths of HumanML3D's target
skeleton (the first frame of its example clip 000021), read back from the reference motion
012314, whose bones all have these lengths to within 3e-7 m.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# HumanML3D's frame rate: every motion in runtime (joints, features, the model's window,
# caption time spans in texts/ID.txt) is sampled at it.
FPS = 20.0
MIN_FRAMES = 2             # the shortest motion: two frames (one velocity)
MIN_SECONDS = MIN_FRAMES / FPS
UP_AXIS = 1              # HumanML3D is Y-up: the height of a joint is its [..., 1]


@dataclass(frozen=True)
class Skeleton:
    names: tuple[str, ...]
    parents: tuple[int, ...]                    # -1 for the root
    chains: tuple[tuple[int, ...], ...]         # HumanML3D kinematic chains, root first
    raw_offsets: tuple[tuple[float, float, float], ...] | None  # unit rest directions
    bone_lengths: tuple[float, ...] | None      # template length of the bone ending at j
    mirror_pairs: tuple[tuple[int, int], ...]   # (left, right)
    face_joints: tuple[int, int, int, int]      # r_hip, l_hip, r_shoulder, l_shoulder
    feet_left: tuple[int, int]                  # ankle, foot
    feet_right: tuple[int, int]
    leg_scale_joints: tuple[int, int]           # bones whose lengths set the uniform scale

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def template_offsets(self) -> np.ndarray:
        """Rest offsets (J, 3): raw direction times template length (HumanML3D's tgt_offsets)."""
        if self.raw_offsets is None or self.bone_lengths is None:
            raise ValueError("this skeleton has no template offsets")
        return np.asarray(self.raw_offsets, np.float64) * np.asarray(self.bone_lengths)[:, None]

    def mirror_permutation(self) -> np.ndarray:
        perm = np.arange(self.num_joints)
        for left, right in self.mirror_pairs:
            perm[left], perm[right] = right, left
        return perm


def _parents_from_chains(num_joints: int, chains) -> tuple[int, ...]:
    parents = [-1] * num_joints
    for chain in chains:
        for parent, child in zip(chain[:-1], chain[1:]):
            parents[child] = parent
    return tuple(parents)


_T2M_CHAINS = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15),
               (9, 14, 17, 19, 21), (9, 13, 16, 18, 20))

HUMANML3D = Skeleton(
    names=("pelvis", "l_hip", "r_hip", "spine1", "l_knee", "r_knee", "spine2", "l_ankle",
           "r_ankle", "spine3", "l_foot", "r_foot", "neck", "l_collar", "r_collar", "head",
           "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist"),
    parents=_parents_from_chains(22, _T2M_CHAINS),
    chains=_T2M_CHAINS,
    raw_offsets=((0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, -1, 0),
                 (0, 1, 0), (0, -1, 0), (0, -1, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1),
                 (0, 1, 0), (1, 0, 0), (-1, 0, 0), (0, 0, 1), (0, -1, 0), (0, -1, 0),
                 (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0)),
    bone_lengths=(0.0, 0.103074, 0.1098834, 0.1315682, 0.3936232, 0.3901882, 0.1431902,
                  0.432433, 0.4256434, 0.0573647, 0.1433818, 0.1494191, 0.21936, 0.1374868,
                  0.1433828, 0.1030392, 0.131614, 0.1229844, 0.2568399, 0.2630919,
                  0.2660118, 0.2698763),
    mirror_pairs=((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21)),
    face_joints=(2, 1, 17, 16),
    feet_left=(7, 10),
    feet_right=(8, 11),
    leg_scale_joints=(5, 8),
)

# The rig rest pose (a T-pose) as unit bone directions, HumanML3D axes: spine, neck and
# head up, arms along +-X, legs down, feet forward, with the SMPL configuration of the
# pelvis's and spine3's children (measured on the HumanML3D reference clip, where they are
# rigid to 1e-6). ``runtime.motion.pose`` fits rotations against it; the add-on builds its
# armature from it.
_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_NEG_X, _NEG_Y = (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)

REST_DIRECTIONS = np.array([
    (0.0, 0.0, 0.0),                 # pelvis
    (0.5265, -0.8148, -0.2426),      # l_hip     (SMPL pelvis configuration)
    (-0.6033, -0.7643, -0.2276),     # r_hip
    (0.0249, 0.9997, 0.0),           # spine1
    _NEG_Y, _NEG_Y,                  # knees
    _Y,                              # spine2
    _NEG_Y, _NEG_Y,                  # ankles
    _Y,                              # spine3
    _Z, _Z,                          # feet
    (-0.0304, 0.9995, 0.0),          # neck      (SMPL spine3 configuration)
    (0.4811, 0.8698, -0.1101),       # l_collar
    (-0.5416, 0.834, -0.1055),       # r_collar
    _Y,                              # head
    _X, _NEG_X,                      # shoulders
    _X, _NEG_X,                      # elbows
    _X, _NEG_X,                      # wrists
])
REST_DIRECTIONS[1:] /= np.linalg.norm(REST_DIRECTIONS[1:], axis=-1, keepdims=True)


def rest_offsets(lengths: np.ndarray) -> np.ndarray:
    """T-pose offsets (J, 3) from the parent, in the units of ``lengths``."""
    return REST_DIRECTIONS * np.asarray(lengths)[:, None]



# HumanML3D (x left, y up, z forward) -> Blender (x left, y backward, z up): a proper
# rotation, +90 degrees about x.
HML_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def to_blender(points: np.ndarray) -> np.ndarray:
    return np.asarray(points, np.float64) @ HML_TO_BLENDER.T


def to_humanml3d(points: np.ndarray) -> np.ndarray:
    return np.asarray(points, np.float64) @ HML_TO_BLENDER


# HumanML3D joints by name, for code that means one joint (indices come from the names).
PELVIS, HEAD = HUMANML3D.index("pelvis"), HUMANML3D.index("head")
LEFT_LEG = tuple(HUMANML3D.index(n) for n in ("l_hip", "l_knee", "l_ankle"))
RIGHT_LEG = tuple(HUMANML3D.index(n) for n in ("r_hip", "r_knee", "r_ankle"))
# Ankles and toes in index order (7, 8, 10, 11); CONTACT_JOINTS in the contact channels'
# order (l_ankle, l_toe, r_ankle, r_toe), which the foot clean-up's planted flags and the
# retarget's planted weights share.
FOOT_JOINTS = tuple(sorted(HUMANML3D.feet_left + HUMANML3D.feet_right))
CONTACT_JOINTS = HUMANML3D.feet_left + HUMANML3D.feet_right                # (7, 10, 8, 11)
# Degrees below the horizontal of the ankle-to-toe bone of a standing foot in the motions
# the model learnt from (median 39.6° over 156,565 still, grounded toe frames of the built
# dataset's first 1,500 takes, quartiles 38.9° and 39.6°). The built-in character's T-pose
# foot is pitched so (amd_blender.character), so that a generated stance leaves it as
# built, flat on the floor; built flat (as HumanML3D's rest directions have it), every
# stance turned it 40° down: toes 3.9 cm into the floor, heels up. On a rig with a take,
# the feet turn by what the take's stance differs from the generated one's, this where the
# generated motion shows none (runtime.retarget.retarget.foot_pitch_offsets).
STANDING_FOOT_PITCH = 39.6
# Metres behind the ankle joint where the heel meets the floor in a standing foot (at the
# toe joint's height), about an adult's: the built-in character's mesh puts its heel there
# (amd_blender.character), and the foot clean-up keeps that point out of the floor
# (runtime.motion.leg_ik.heel_height).
HEEL_BACK = 0.05
# Joints that belong to the lower body for upper-body editing: pelvis, hips, knees,
# ankles, feet (the method's "root and leg joints").
LOWER_BODY_JOINTS = tuple(sorted({PELVIS, *LEFT_LEG, *RIGHT_LEG, *FOOT_JOINTS}))
# Joints a rig must map for a retarget to mean anything: pelvis, legs, arms, and the head.
# Here rather than in runtime.retarget.retarget (which needs torch) so that Detect Bones can
# check a bone map in a Blender where the runtime's packages are not installed yet.
REQUIRED_JOINTS = (PELVIS, *sorted(LEFT_LEG + RIGHT_LEG), *(HUMANML3D.index(n) for n in (
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")), HEAD)


def missing_joints(joint_bones: dict[int, int]) -> list[str]:
    return [HUMANML3D.names[j] for j in REQUIRED_JOINTS if j not in joint_bones]

_KIT_CHAINS = ((0, 11, 12, 13, 14, 15), (0, 16, 17, 18, 19, 20), (0, 1, 2, 3, 4),
               (3, 5, 6, 7), (3, 8, 9, 10))

# KIT-ML is only read (features -> joints), never extracted, so it carries no template.
KIT = Skeleton(
    names=("root", "bp", "bt", "bln", "bun", "ls", "le", "lw", "rs", "re", "rw", "lh", "lk",
           "la", "lmt", "lf", "rh", "rk", "ra", "rmt", "rf"),
    parents=_parents_from_chains(21, _KIT_CHAINS),
    chains=_KIT_CHAINS,
    raw_offsets=None,
    bone_lengths=None,
    mirror_pairs=((5, 8), (6, 9), (7, 10), (11, 16), (12, 17), (13, 18), (14, 19), (15, 20)),
    face_joints=(11, 16, 5, 8),
    feet_left=(19, 20),
    feet_right=(14, 15),
    leg_scale_joints=(17, 18),
)


def skeleton_for(num_joints: int) -> Skeleton:
    for skeleton in (HUMANML3D, KIT):
        if skeleton.num_joints == num_joints:
            return skeleton
    raise ValueError(f"no skeleton with {num_joints} joints (HumanML3D has 22, KIT-ML 21)")


def mirror_joints(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Mirror a motion (..., J, 3) through the YZ plane: swap left/right joints, negate x."""
    mirrored = joints[..., skeleton.mirror_permutation(), :].copy()
    mirrored[..., 0] *= -1
    return mirrored
