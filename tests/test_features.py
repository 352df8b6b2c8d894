"""The representation against HumanML3D's own reference clip (MIT, ../shared)."""
import numpy as np
import pytest
import torch

from runtime.motion.features import (HUMANML3D_LAYOUT, FeatureLayout, Normalizer,
                                      extract_features, recover_joints, recover_rot6d_rotations,
                                      _inverse_kinematics)
from runtime.motion.skeleton import HUMANML3D, mirror_joints
from support import REFERENCE


def test_layout_slices_match_the_263_layout():
    layout = HUMANML3D_LAYOUT
    assert layout.dim == 263
    assert (layout.root_rot_vel, layout.root_lin_vel, layout.root_y) == (
        slice(0, 1), slice(1, 3), slice(3, 4))
    assert layout.ric == slice(4, 67) and layout.rot6d == slice(67, 193)
    assert layout.local_vel == slice(193, 259) and layout.foot_contact == slice(259, 263)
    assert FeatureLayout.for_dim(251).num_joints == 21  # KIT-ML
    with pytest.raises(ValueError):
        FeatureLayout.for_dim(264)


def test_joint_columns_cover_each_joint_once():
    cols = HUMANML3D_LAYOUT.joint_columns(tuple(range(22)))
    assert len(cols) == 63 + 126 + 66 and len(set(cols)) == len(cols)


def test_recovered_joints_match_reference(reference):
    features, joints = reference
    recovered = recover_joints(features.astype(np.float64))
    assert recovered.shape == (170, 22, 3)
    assert np.abs(recovered - joints).max() <= 1e-4


def test_torch_recovery_is_batched_and_differentiable(reference):
    features, joints = reference
    x = torch.tensor(np.stack([features, features]), requires_grad=True)
    out = recover_joints(x)
    assert out.shape == (2, 170, 22, 3)
    out.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
    assert (out[1].detach().numpy() - joints).__abs__().max() <= 1e-4


def test_extraction_reproduces_reference_features(reference):
    features, joints = reference
    extracted = extract_features(joints)
    assert extracted.shape == (169, 263)
    # The reference was extracted from one more frame than we have (its last one is lost
    # to the velocity step), and the facing direction is smoothed with sigma = 20 frames,
    # so only frames beyond the filter's reach of the end (4 sigma) can match exactly.
    assert np.abs(extracted[:80] - features[:80]).max() <= 1e-4
    np.testing.assert_array_equal(extracted[:, -4:], features[:-1, -4:])


def test_extract_then_recover_round_trips(reference):
    _, joints = reference
    again = recover_joints(extract_features(joints).astype(np.float64))
    assert np.abs(again - joints[:-1]).max() <= 1e-3


def test_extraction_puts_motion_on_floor_at_origin_facing_z():
    rng = np.random.default_rng(1)
    _, joints = _reference_like(rng)
    # Rotate the motion by 90 degrees about Y and lift it: extraction must undo both.
    turned = joints @ np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]]).T + [3.0, 0.5, -2.0]
    recovered = recover_joints(extract_features(turned).astype(np.float64))
    assert abs(recovered[..., 1].min()) < 1e-6
    np.testing.assert_allclose(recovered[0, 0, [0, 2]], 0.0, atol=1e-9)
    left_minus_right = recovered[0, HUMANML3D.index("l_hip")] - recovered[0, HUMANML3D.index("r_hip")]
    assert left_minus_right[0] > 0.1  # left at +X when facing +Z


def test_rot6d_decoding_inverts_extraction(reference):
    _, joints = reference
    features = extract_features(joints)
    decoded = recover_rot6d_rotations(features)[:, 1:]
    # Reproduce the quaternions extraction encoded (same preprocessing) and compare as
    # rotations (q and -q are the same rotation).
    from runtime.motion.features import uniform_skeleton
    expected = _inverse_kinematics(_preprocessed(joints), HUMANML3D)[:-1, 1:]
    dots = np.abs(np.sum(decoded * expected, axis=-1))
    assert dots.min() > 1 - 1e-5


def test_mirrored_features_swap_foot_contacts(reference):
    _, joints = reference
    features = extract_features(joints)
    mirrored = extract_features(mirror_joints(joints))
    # The template's left and right bones differ by a few millimetres, so a contact that
    # sits on the threshold may flip; all but a handful must agree.
    agreement = (mirrored[:, 259:261] == features[:, 261:263]).mean()
    assert agreement > 0.98
    # Mirroring flips the turning direction: root rotation velocity changes sign (up to
    # the same left/right template asymmetry, which tilts the facing direction slightly).
    assert np.corrcoef(mirrored[:, 0], -features[:, 0])[0, 1] > 0.99


def test_reference_normalizer_round_trips(reference):
    features, _ = reference
    norm = Normalizer.load(REFERENCE)
    assert norm.mean.shape == norm.std.shape == (263,)
    z = norm.normalize(features)
    assert abs(float(z[:, 4:67].mean())) < 3  # HumanML3D statistics, not unit scale
    np.testing.assert_allclose(norm.denormalize(z), features, atol=1e-5)
    zt = norm.normalize(torch.from_numpy(features))
    np.testing.assert_allclose(zt.numpy(), z, atol=1e-6)


def test_fit_uses_one_std_per_group_like_humanml3d(reference):
    features, _ = reference
    fitted = Normalizer.fit([features, features[::-1].copy()])
    for group in HUMANML3D_LAYOUT.groups():
        assert np.ptp(fitted.std[group]) == 0
    reference_std = Normalizer.load(REFERENCE).std
    for group in HUMANML3D_LAYOUT.groups():  # the reference Std.npy has the same structure
        assert np.ptp(reference_std[group]) == 0


def _preprocessed(joints):
    """What extract_features does before IK (uniform skeleton, floor, origin, facing)."""
    from runtime.motion.features import uniform_skeleton, _forward_direction, _t
    from runtime.motion.quaternion import qbetween, qrot
    p = uniform_skeleton(np.asarray(joints, np.float64))
    p[..., 1] -= p.min(axis=(0, 1))[1]
    p -= p[0, 0] * np.array([1.0, 0.0, 1.0])
    f0 = _forward_direction(p[0], *HUMANML3D.face_joints, smooth=False)
    return qrot(qbetween(_t(f0), _t([0.0, 0.0, 1.0])), _t(p)).numpy()


def _reference_like(rng):
    """A walking-ish synthetic motion on the template skeleton (no ../shared needed)."""
    from runtime.motion.pose import forward_kinematics, rest_offsets
    frames = 40
    local = np.zeros((frames, 22, 4))
    local[..., 0] = 1.0
    swing = 0.3 * np.sin(np.linspace(0, 4 * np.pi, frames))
    for joint, sign in ((1, 1), (2, -1)):  # hips swing about X
        local[:, joint] = np.stack([np.cos(sign * swing / 2), np.sin(sign * swing / 2),
                                    0 * swing, 0 * swing], -1)
    local[:, 0] = [np.cos(0.05), 0, np.sin(0.05), 0]
    root = np.stack([np.zeros(frames), np.full(frames, 0.9), np.linspace(0, 2, frames)], -1)
    joints = forward_kinematics(local, root, rest_offsets(HUMANML3D.bone_lengths))
    return local, joints
