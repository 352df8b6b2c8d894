"""Training losses: x0 MSE over valid frames plus MDM's geometric losses.

Geometric terms work on joints recovered (differentiably) from the de-normalised
prediction: joint positions, joint velocities, and foot contact (feet that the ground
truth marks as in contact should not move; Tevet et al. 2023, Eq. 4-6).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .features import FeatureLayout, recover_joints
from .skeleton import HUMANML3D


@dataclass(frozen=True)
class LossWeights:
    x0: float = 1.0
    joints: float = 1.0
    velocity: float = 1.0
    foot_contact: float = 1.0


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of values (B, N, ...) over valid frames (B, N)."""
    per_frame = values.reshape(values.shape[0], values.shape[1], -1).mean(-1)  # (B, N)
    return (per_frame * mask).sum() / mask.sum().clamp(min=1)


def diffusion_losses(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                     mean: torch.Tensor, std: torch.Tensor, weights: LossWeights,
                     layout: FeatureLayout) -> dict[str, torch.Tensor]:
    """pred, target (B, N, F) normalised; mask (B, N). Returns named terms and 'total'."""
    terms = {"x0": masked_mean((pred - target) ** 2, mask)}
    if weights.joints or weights.velocity or weights.foot_contact:
        joints_pred = recover_joints(pred * std + mean, layout)               # (B, N, J, 3)
        joints_true = recover_joints(target * std + mean, layout)
        terms["joints"] = masked_mean((joints_pred - joints_true) ** 2, mask)
        pair = mask[:, 1:] & mask[:, :-1]                                      # (B, N-1)
        vel_pred = joints_pred[:, 1:] - joints_pred[:, :-1]                    # (B, N-1, J, 3)
        vel_true = joints_true[:, 1:] - joints_true[:, :-1]
        terms["velocity"] = masked_mean((vel_pred - vel_true) ** 2, pair)
        if layout.num_joints == HUMANML3D.num_joints:
            # Contact channels are (l_ankle, l_foot, r_ankle, r_foot), the joints' order here.
            feet = [*HUMANML3D.feet_left, *HUMANML3D.feet_right]
            contact = (target * std + mean)[:, :-1, layout.foot_contact] > 0.5  # (B, N-1, 4)
            foot_vel = vel_pred[:, :, feet]                                     # (B, N-1, 4, 3)
            terms["foot_contact"] = masked_mean((foot_vel * contact[..., None]) ** 2, pair)
    total = sum(getattr(weights, name) * value for name, value in terms.items())
    terms["total"] = total
    return terms
