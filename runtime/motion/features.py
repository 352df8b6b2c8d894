"""The HumanML3D motion representation: joints (T, J, 3) <-> features (T-1, 8 + 12(J-1) + 3J).

Written for this project from the description in Guo et al. 2022 (HumanML3D) and its
reference pipeline, which it reproduces number for number, quirks included (they are part
of the format every published model was trained on):

* the facing direction used for the root rotation adds the hip vector (left minus right)
  to the shoulder vector (right minus left), so it is dominated by the shoulders;
* the root rotation is a quaternion stored as the arcsine of its y component (half angles),
  and the first frame's root rotation is forced to identity (the released data was made
  that way: the reference clip's first rotation velocity only matches with it), so frame 0
  of ric is in the world frame that already faces +Z;
* the 6-D rotation of the first joint of every chain is relative to the root rotation, not
  to the chain's parent joint.

Layout per frame (names used everywhere else, ``FeatureLayout``):
root_rot_vel 1 | root_lin_vel 2 | root_y 1 | ric 3(J-1) | rot6d 6(J-1) | local_vel 3J |
foot_contact 4.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from .quaternion import qbetween, qinv, qmul, qrot, quaternion_to_cont6d, cont6d_to_matrix, \
    matrix_to_quaternion
from .skeleton import HUMANML3D, Skeleton

FOOT_CONTACT_THRESHOLD = 0.002  # squared metres per frame, HumanML3D's feet_thre
FACING_SMOOTHING_SIGMA = 20     # frames, gaussian on the forward vector before IK


@dataclass(frozen=True)
class FeatureLayout:
    """Named slices of the feature vector for a skeleton of ``num_joints`` joints."""
    num_joints: int = 22

    def _slice(self, name: str) -> slice:
        j = self.num_joints
        sizes = {"root_rot_vel": 1, "root_lin_vel": 2, "root_y": 1, "ric": 3 * (j - 1),
                 "rot6d": 6 * (j - 1), "local_vel": 3 * j, "foot_contact": 4}
        start = 0
        for key, size in sizes.items():
            if key == name:
                return slice(start, start + size)
            start += size
        raise KeyError(name)

    GROUPS = ("root_rot_vel", "root_lin_vel", "root_y", "ric", "rot6d", "local_vel",
              "foot_contact")

    root_rot_vel = property(lambda self: self._slice("root_rot_vel"))
    root_lin_vel = property(lambda self: self._slice("root_lin_vel"))
    root_y = property(lambda self: self._slice("root_y"))
    ric = property(lambda self: self._slice("ric"))
    rot6d = property(lambda self: self._slice("rot6d"))
    local_vel = property(lambda self: self._slice("local_vel"))
    foot_contact = property(lambda self: self._slice("foot_contact"))

    @property
    def root(self) -> slice:
        """The four root channels (rotation velocity, xz velocity, height)."""
        return slice(0, 4)

    @property
    def dim(self) -> int:
        return self.foot_contact.stop

    def groups(self) -> list[slice]:
        return [self._slice(name) for name in self.GROUPS]

    def joint_columns(self, joints: tuple[int, ...]) -> np.ndarray:
        """Feature columns that belong to the given joints (ric, rot6d, local_vel)."""
        cols: list[int] = []
        for j in joints:
            if j > 0:
                cols += range(self.ric.start + 3 * (j - 1), self.ric.start + 3 * j)
                cols += range(self.rot6d.start + 6 * (j - 1), self.rot6d.start + 6 * j)
            cols += range(self.local_vel.start + 3 * j, self.local_vel.start + 3 * j + 3)
        return np.asarray(sorted(cols))

    @classmethod
    def for_dim(cls, dim: int) -> "FeatureLayout":
        # dim = 4 + 3 (J - 1) + 6 (J - 1) + 3 J + 4 = 12 J - 1
        if (dim + 1) % 12 or dim < 23:
            raise ValueError(f"{dim} features is not a HumanML3D-style layout (12 J - 1)")
        return cls((dim + 1) // 12)


HUMANML3D_LAYOUT = FeatureLayout(22)


def _t(a) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float64))


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _forward_direction(joints: np.ndarray, hip_a: int, hip_b: int, sdr_r: int, sdr_l: int,
                       smooth: bool) -> np.ndarray:
    across = (joints[..., hip_a, :] - joints[..., hip_b, :]) + (joints[..., sdr_r, :]
                                                              - joints[..., sdr_l, :])
    forward = np.cross(np.array([0.0, 1.0, 0.0]), _normalise(across))
    if smooth:
        forward = gaussian_filter1d(forward, FACING_SMOOTHING_SIGMA, axis=0, mode="nearest")
    return _normalise(forward)


def uniform_skeleton(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Retarget positions (T, J, 3) onto the template bone lengths, keeping bone directions.

    Equivalent to HumanML3D's IK + FK with the target offsets: its shortest-arc IK
    reproduces each bone's direction, so FK lays every bone along that direction with the
    template length. The root trajectory is scaled by the ratio of the lower-leg lengths.
    """
    lengths = np.asarray(skeleton.bone_lengths)
    src = np.linalg.norm(joints[0, 1:] - joints[0, list(skeleton.parents[1:])], axis=-1)
    src = np.concatenate([[0.0], src])
    a, b = skeleton.leg_scale_joints
    scale = (lengths[a] + lengths[b]) / (src[a] + src[b])
    out = np.zeros_like(joints)
    out[:, 0] = joints[:, 0] * scale
    for chain in skeleton.chains:
        for parent, child in zip(chain[:-1], chain[1:]):
            direction = _normalise(joints[:, child] - joints[:, parent])
            out[:, child] = out[:, parent] + lengths[child] * direction
    return out


def _inverse_kinematics(joints: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """HumanML3D's per-bone local quaternions (T, J, 4) with the smoothed root rotation."""
    r_hip, l_hip, sdr_r, sdr_l = skeleton.face_joints
    # HumanML3D unpacks face_joint_indx as (l_hip, r_hip, sdr_r, sdr_l) here: hips left minus right.
    forward = _forward_direction(joints, l_hip, r_hip, sdr_r, sdr_l, smooth=True)
    root_quat = qbetween(_t(forward), _t([0.0, 0.0, 1.0]))             # (T, 4)
    root_quat[0] = _t([1.0, 0.0, 0.0, 0.0])
    raw = _t(skeleton.raw_offsets)
    pos = _t(joints)
    quats = torch.zeros(joints.shape[:-1] + (4,), dtype=torch.float64)
    quats[:, 0] = root_quat
    for chain in skeleton.chains:
        accumulated = root_quat
        for parent, child in zip(chain[:-1], chain[1:]):
            swing = qbetween(raw[child].expand_as(pos[:, child]), pos[:, child] - pos[:, parent])
            local = qmul(qinv(accumulated), swing)
            quats[:, child] = local
            accumulated = qmul(accumulated, local)
    return quats.numpy()


def extract_features(joints: np.ndarray, skeleton: Skeleton = HUMANML3D,
                     feet_threshold: float = FOOT_CONTACT_THRESHOLD) -> np.ndarray:
    """Joint positions (T, J, 3) in metres, Y-up, 20 fps -> features (T-1, D), float32.

    HumanML3D's ``process_file``: uniform skeleton, floor at y = 0, first root at the XZ
    origin, first frame facing +Z, then root velocities, rotation-invariant positions (ric),
    6-D joint rotations, local velocities and foot contacts.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (skeleton.num_joints, 3) or len(joints) < 2:
        raise ValueError(f"expected joints (T >= 2, {skeleton.num_joints}, 3), got {joints.shape}")
    positions = uniform_skeleton(joints, skeleton)
    positions[..., 1] -= positions.min(axis=(0, 1))[1]
    positions -= positions[0, 0] * np.array([1.0, 0.0, 1.0])

    r_hip, l_hip, sdr_r, sdr_l = skeleton.face_joints
    forward0 = _forward_direction(positions[0], r_hip, l_hip, sdr_r, sdr_l, smooth=False)
    face_z = qbetween(_t(forward0), _t([0.0, 0.0, 1.0]))               # (4,)
    positions = qrot(face_z, _t(positions)).numpy()                    # (T, J, 3)
    global_positions = positions.copy()

    def contacts(foot):
        step = np.sum((positions[1:, list(foot)] - positions[:-1, list(foot)]) ** 2, axis=-1)
        return (step < feet_threshold).astype(np.float64)             # (T-1, 2)

    feet_l, feet_r = contacts(skeleton.feet_left), contacts(skeleton.feet_right)

    quats = _inverse_kinematics(positions, skeleton)                   # (T, J, 4)
    cont6d = quaternion_to_cont6d(_t(quats)).numpy()                   # (T, J, 6)
    r_rot = _t(quats[:, 0])                                            # (T, 4)
    velocity = qrot(r_rot[1:], _t(positions[1:, 0] - positions[:-1, 0])).numpy()  # (T-1, 3)
    r_velocity = qmul(r_rot[1:], qinv(r_rot[:-1])).numpy()             # (T-1, 4)

    ric = positions.copy()
    ric[..., 0] -= ric[:, :1, 0]
    ric[..., 2] -= ric[:, :1, 2]
    ric = qrot(r_rot[:, None], _t(ric)).numpy()                        # (T, J, 3)

    local_vel = qrot(r_rot[:-1, None], _t(global_positions[1:] - global_positions[:-1]))
    n = len(positions) - 1
    data = np.concatenate([
        np.arcsin(np.clip(r_velocity[:, 2:3], -1.0, 1.0)),            # root_rot_vel (T-1, 1)
        velocity[:, [0, 2]],                                           # root_lin_vel (T-1, 2)
        ric[:-1, 0, 1:2],                                              # root_y (T-1, 1)
        ric[:-1, 1:].reshape(n, -1),                                   # ric
        cont6d[:-1, 1:].reshape(n, -1),                                # rot6d
        local_vel.numpy().reshape(n, -1),                              # local_vel
        feet_l, feet_r,                                                # foot_contact
    ], axis=-1)
    return data.astype(np.float32)


def recover_root(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Integrate the root channels: rotation quaternions (..., T, 4) and positions (..., T, 3)."""
    rot_vel = features[..., 0]
    angle = torch.zeros_like(rot_vel)
    angle[..., 1:] = rot_vel[..., :-1]
    angle = torch.cumsum(angle, dim=-1)                                # half angles
    zeros = torch.zeros_like(angle)
    r_rot = torch.stack([torch.cos(angle), zeros, torch.sin(angle), zeros], dim=-1)
    step = torch.zeros(features.shape[:-1] + (3,), dtype=features.dtype, device=features.device)
    step[..., 1:, 0] = features[..., :-1, 1]
    step[..., 1:, 2] = features[..., :-1, 2]
    r_pos = torch.cumsum(qrot(qinv(r_rot), step), dim=-2)
    r_pos = torch.cat([r_pos[..., :1], features[..., 3:4], r_pos[..., 2:3]], dim=-1)
    return r_rot, r_pos


def recover_joints(features, layout: FeatureLayout | None = None):
    """Features (..., T, D) -> joint positions (..., T, J, 3) from the root and ric channels.

    Accepts numpy (returns numpy) or torch (returns torch, differentiable).
    """
    is_numpy = isinstance(features, np.ndarray)
    x = torch.from_numpy(features) if is_numpy else features
    layout = layout or FeatureLayout.for_dim(x.shape[-1])
    r_rot, r_pos = recover_root(x)
    ric = x[..., layout.ric].reshape(x.shape[:-1] + (layout.num_joints - 1, 3))
    world = qrot(qinv(r_rot)[..., None, :], ric)                       # (..., T, J-1, 3)
    world = world + torch.stack([r_pos[..., 0], torch.zeros_like(r_pos[..., 0]),
                                 r_pos[..., 2]], dim=-1)[..., None, :]
    joints = torch.cat([r_pos[..., None, :], world], dim=-2)           # (..., T, J, 3)
    return joints.numpy() if is_numpy else joints


def recover_rot6d_rotations(features, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Decode the rot6d channels into HumanML3D's per-bone quaternions (T, J, 4).

    Index 0 is the root rotation recovered from the root channels (world -> facing frame);
    index j > 0 rotates the raw offset direction of the bone ending at j, relative to its
    chain predecessor (relative to the root rotation for the first joint of a chain). This
    is the exact inverse of what ``extract_features`` stores; rig rotations for
    retargeting come from ``runtime.motion.pose`` instead, which works from positions.
    """
    x = torch.as_tensor(np.asarray(features, dtype=np.float64))
    layout = FeatureLayout.for_dim(x.shape[-1])
    r_rot, _ = recover_root(x)
    d6 = x[..., layout.rot6d].reshape(x.shape[:-1] + (layout.num_joints - 1, 6))
    local = matrix_to_quaternion(cont6d_to_matrix(d6))                 # (T, J-1, 4)
    return torch.cat([r_rot[..., None, :], local], dim=-2).numpy()


@dataclass(frozen=True)
class Normalizer:
    """Dataset Mean/Std (D,) as HumanML3D stores them in Mean.npy / Std.npy."""
    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def load(cls, folder) -> "Normalizer":
        from pathlib import Path
        folder = Path(folder)
        return cls(np.load(folder / "Mean.npy"), np.load(folder / "Std.npy"))

    @classmethod
    def fit(cls, motions: list[np.ndarray]) -> "Normalizer":
        """HumanML3D's cal_mean_variance: one std per feature group (the group's mean std)."""
        data = np.concatenate(motions, axis=0).astype(np.float64)
        mean, std = data.mean(axis=0), data.std(axis=0)
        for group in FeatureLayout.for_dim(data.shape[-1]).groups():
            std[group] = std[group].mean()
        return cls(mean.astype(np.float32), std.astype(np.float32))

    def save(self, folder) -> None:
        from pathlib import Path
        np.save(Path(folder) / "Mean.npy", self.mean)
        np.save(Path(folder) / "Std.npy", self.std)

    def normalize(self, features):
        return (features - self._like(self.mean, features)) / self._like(self.std, features)

    def denormalize(self, features):
        return features * self._like(self.std, features) + self._like(self.mean, features)

    @staticmethod
    def _like(stat: np.ndarray, x):
        if isinstance(x, torch.Tensor):
            return torch.as_tensor(stat, dtype=x.dtype, device=x.device)
        return stat
