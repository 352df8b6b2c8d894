"""The training losses' bone-length term: zero on a rigid skeleton, the relative error of a
stretched bone, and absent from runs that do not weight it."""
import numpy as np
import pytest
import torch

from runtime.model.losses import LossWeights, bone_length_error, diffusion_losses
from runtime.motion.features import FeatureLayout, extract_features
from runtime.motion.skeleton import HUMANML3D

LAYOUT = FeatureLayout(HUMANML3D.num_joints)
WRIST, ELBOW = HUMANML3D.index("l_wrist"), HUMANML3D.index("l_elbow")


def _walking_rest_pose(frames: int = 12) -> np.ndarray:
    """The template skeleton standing on the floor, turning and moving forward (T, J, 3)."""
    offsets = HUMANML3D.template_offsets()
    rest = np.zeros_like(offsets)
    for joint, parent in enumerate(HUMANML3D.parents):
        if parent >= 0:
            rest[joint] = rest[parent] + offsets[joint]
    rest[:, 1] -= rest[:, 1].min()
    poses = []
    for t in range(frames):
        angle = 0.05 * t
        turn = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0],
                         [-np.sin(angle), 0, np.cos(angle)]])
        poses.append(rest @ turn.T + [0.0, 0.0, 0.04 * t])
    return np.stack(poses)


def _features() -> torch.Tensor:
    return torch.from_numpy(extract_features(_walking_rest_pose()))[None]   # (1, T, 263)


def _stretch_forearm(features: torch.Tensor, factor: float) -> torch.Tensor:
    """The left wrist moved along the forearm: ric channels are the joints in the root's
    frame, so the map is the same linear one in every frame."""
    out = features.clone()
    ric = out[..., LAYOUT.ric].reshape(*out.shape[:-1], HUMANML3D.num_joints - 1, 3)
    elbow, wrist = ric[..., ELBOW - 1, :], ric[..., WRIST - 1, :]
    ric[..., WRIST - 1, :] = elbow + factor * (wrist - elbow)
    out[..., LAYOUT.ric] = ric.reshape(*out.shape[:-1], -1)
    return out


def _losses(pred, target, weights):
    mask = torch.ones(target.shape[:2], dtype=torch.bool)
    zero, one = torch.zeros(target.shape[-1]), torch.ones(target.shape[-1])
    return diffusion_losses(pred, target, mask, zero, one, weights, LAYOUT)


def test_a_rigid_skeleton_has_no_bone_length_error_and_a_stretched_bone_its_ratio():
    features = _features()
    assert float(_losses(features, features, LossWeights(bone_length=1.0))["bone_length"]) \
        == pytest.approx(0.0, abs=1e-10)
    from runtime.motion.features import recover_joints
    true = recover_joints(features, LAYOUT)
    stretched = recover_joints(_stretch_forearm(features, 1.5), LAYOUT)
    error = bone_length_error(stretched, true, HUMANML3D.num_joints)           # (1, T, 21)
    assert torch.allclose(error[..., WRIST - 1], torch.tensor(0.5), atol=1e-5)
    others = [b for b in range(HUMANML3D.num_joints - 1) if b != WRIST - 1]
    assert float(error[..., others].abs().max()) < 1e-5
    # The loss term: that one bone's squared error averaged over the 21 bones.
    term = _losses(_stretch_forearm(features, 1.5), features,
                   LossWeights(bone_length=1.0))["bone_length"]
    assert float(term) == pytest.approx(0.25 / 21, rel=1e-4)


def test_the_bone_length_term_counts_only_when_weighted_and_pulls_toward_the_true_length():
    features = _features()
    stretched = _stretch_forearm(features, 1.3).requires_grad_(True)
    unweighted = LossWeights(bone_length=0.0)
    assert "bone_length" not in _losses(stretched, features, unweighted)
    plain = float(_losses(stretched, features, unweighted)["total"].detach())
    terms = _losses(stretched, features, LossWeights(bone_length=10.0))
    assert float(terms["total"].detach()) == pytest.approx(
        plain + 10 * float(terms["bone_length"].detach()))
    (grad,) = torch.autograd.grad(terms["bone_length"], stretched)
    ric_grad = grad[..., LAYOUT.ric].reshape(*grad.shape[:-1], HUMANML3D.num_joints - 1, 3)
    forearm = (stretched[..., LAYOUT.ric].reshape(ric_grad.shape)[..., WRIST - 1, :]
               - stretched[..., LAYOUT.ric].reshape(ric_grad.shape)[..., ELBOW - 1, :]).detach()
    # Descending the gradient moves the wrist back toward the elbow (shortens the forearm).
    assert float((ric_grad[..., WRIST - 1, :] * forearm).sum(-1).min()) > 0
