"""Training losses: x0 MSE over valid frames plus MDM's geometric losses.

Geometric terms work on joints recovered (differentiably) from the de-normalised
prediction: joint positions, joint velocities, and foot contact (feet that the ground
truth marks as in contact should not move; Tevet et al. 2023, Eq. 4-6), plus bone length
(each bone's length relative to the ground truth's: the generated skeleton is not rigid).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..motion.features import FeatureLayout, recover_joints
from ..motion.skeleton import HUMANML3D, skeleton_for


@dataclass(frozen=True)
class LossWeights:
    x0: float = 1.0
    joints: float = 1.0
    # The geometric terms are in metres (squared, per frame), so at weight 1 a joint
    # velocity or a sliding contact foot counted for nothing: over steps 13,000-13,750 of
    # the shipped run the terms were x0 0.12, joints 0.035, velocity 0.00018 and foot
    # contact 0.00013 of the loss. At 100 each is about a tenth of the x0 term, as the
    # joints term already was (session 9: from 13,750 steps on).
    velocity: float = 100.0
    foot_contact: float = 100.0
    # Per-timestep weight clamp(SNR(t), 1, snr_cap) on every term (0: uniform, as MDM).
    # Truncated-SNR weighting (Salimans & Ho 2022, Sec. 4: max(SNR, 1) in x0 space) capped
    # as in Min-SNR-γ (Hang et al. 2023, γ = 5): with uniform weights the large errors of
    # the noisiest steps drown the small-t steps, and the network learns to read x_t
    # (the copy that makes samples sharp and smooth at the end of sampling) very slowly.
    snr_cap: float = 5.0
    # Relative bone-length error, (|pred bone| / |true bone| - 1)^2 over the 21 bones: the
    # joints term is in metres, so a 10-cm collar shrunk to half costs it a 0.0025 m^2,
    # nothing next to the x0 term, while the retarget follows that bone's direction,
    # which a shrunk bone no longer defines (session 15: the chest spun where the
    # collars met). The shipped run has it from 26,250 steps on (session 16): at 10 it
    # started at about a third of the x0 term at small t (0.0011 unweighted) and took
    # bone stretch 0.243 -> 0.182 (test) and 0.383 -> 0.319 (complex) in 2,000 steps.
    bone_length: float = 10.0


def snr_weights(alphas_cumprod: torch.Tensor, t: torch.Tensor, cap: float) -> torch.Tensor:
    """clamp(SNR(t), 1, cap) per sample (B,); ones when cap is 0."""
    if not cap:
        return torch.ones(t.shape, dtype=torch.float32, device=t.device)
    ab = alphas_cumprod.to(t.device)[t]
    return (ab / (1 - ab)).clamp(1.0, cap).float()                            # (B,)


def masked_mean(values: torch.Tensor, mask: torch.Tensor,
                sample_weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of values (B, N, ...) over valid frames (B, N), each sample weighted (B,)."""
    per_frame = values.reshape(values.shape[0], values.shape[1], -1).mean(-1)  # (B, N)
    mask = mask.float()
    if sample_weight is not None:
        per_frame = per_frame * sample_weight[:, None]
    return (per_frame * mask).sum() / mask.sum().clamp(min=1)


def bone_length_error(joints_pred: torch.Tensor, joints_true: torch.Tensor,
                      num_joints: int) -> torch.Tensor:
    """Each bone's predicted length over its true length, minus 1: (B, N, J-1) from joints
    (B, N, J, 3). True bones shorter than 1 cm count as 1 cm (no division by nothing)."""
    parents = list(skeleton_for(num_joints).parents[1:])
    pred = (joints_pred[:, :, 1:] - joints_pred[:, :, parents]).norm(dim=-1)  # (B, N, J-1)
    true = (joints_true[:, :, 1:] - joints_true[:, :, parents]).norm(dim=-1)
    return pred / true.clamp(min=0.01) - 1


def diffusion_losses(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                     mean: torch.Tensor, std: torch.Tensor, weights: LossWeights,
                     layout: FeatureLayout,
                     sample_weight: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """pred, target (B, N, F) normalised; mask (B, N); sample_weight (B,) from
    ``snr_weights``. Returns named terms and 'total'."""
    w = sample_weight
    terms = {"x0": masked_mean((pred - target) ** 2, mask, w)}
    if weights.joints or weights.velocity or weights.foot_contact or weights.bone_length:
        joints_pred = recover_joints(pred * std + mean, layout)               # (B, N, J, 3)
        joints_true = recover_joints(target * std + mean, layout)
        terms["joints"] = masked_mean((joints_pred - joints_true) ** 2, mask, w)
        pair = mask[:, 1:] & mask[:, :-1]                                      # (B, N-1)
        vel_pred = joints_pred[:, 1:] - joints_pred[:, :-1]                    # (B, N-1, J, 3)
        vel_true = joints_true[:, 1:] - joints_true[:, :-1]
        terms["velocity"] = masked_mean((vel_pred - vel_true) ** 2, pair, w)
        if layout.num_joints == HUMANML3D.num_joints:
            # Contact channels are (l_ankle, l_foot, r_ankle, r_foot), the joints' order here.
            feet = [*HUMANML3D.feet_left, *HUMANML3D.feet_right]
            contact = (target * std + mean)[:, :-1, layout.foot_contact] > 0.5  # (B, N-1, 4)
            foot_vel = vel_pred[:, :, feet]                                     # (B, N-1, 4, 3)
            terms["foot_contact"] = masked_mean((foot_vel * contact[..., None]) ** 2, pair, w)
        if weights.bone_length:
            terms["bone_length"] = masked_mean(
                bone_length_error(joints_pred, joints_true, layout.num_joints) ** 2, mask, w)
    total = sum(getattr(weights, name) * value for name, value in terms.items())
    terms["total"] = total
    return terms
