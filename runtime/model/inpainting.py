"""Inpainting for edits and a long motion's later windows: what the sampler does with known
features at every denoising step.

Known features overwrite the predicted x0 before the schedule re-noises it (MDM's
replacement), so the last step returns them unchanged. Replacement alone leaves the border
to the network, and ours does not continue the kept frames there: in-betweens of real test
motions with the 17,500-step network jumped at their borders (``benchmarks/
inbetween_seams.py``: the worst joint's acceleration within 4 frames of a border, median of
30 in-betweens, 0.49 and 0.46 m/frame² against 0.073 away from the borders and the real
motions' 0.034 and 0.012 there; a foot moved 55 cm in one frame). Reconstruction guidance
(Ho et al. 2022: the gradient of the known frames' error through the network, a backward
pass per step) halved it in a first trial; feeding the network the clean known frames did
nothing.

What works is cheaper: each free feature is also pulled towards its value on the nearest
known frame, fully beside the border and easing off (smoothstep) over ``blend`` frames, at
every step. The network then denoises a motion that starts where the kept one stands and
makes the move away from it its own: 0.071 and 0.071 at 12 frames, about the in-between's
own 0.064 away from the borders. The pull acts on every step's predicted x0, the last
one's too (which is the output), so a first generated frame starts at 96% of the kept pose
and the network's own takes over within the blend; past it the frames are the network's
alone. The pose is held, not carried on at the kept frames' speed: carrying it brought the
start border to 0.055 but the acceleration inside the range from 0.064 to 0.079 and the
worst limb turn from 49° to 52°.

Joint positions are pulled as a skeleton (``SkeletonColumns``), not point by point: a
straight blend of two poses whose forearm points opposite ways shrinks the forearm through nothing,
and the direction flips in a frame (109° on the add-on's 4-step in-between test, the
forearm 4 cm long there). Each bone turns from the network's direction to the kept one
along the great circle and changes length linearly, from the blended pelvis outwards: the
worst limb turn within 16 frames of a border, median of the same 30 in-betweens, 52° a
frame blending features, 49° blending bones (without a pull 86°, the real motions 16°).
What is left is the network's own: its 8-s generations turn a limb by 49° in their worst
frame (median of 18, six prompts, ``metrics.limb_turns``, a one-off run; 30 real test
motions over 8 s: 32°).

Partly known frames (Edit Upper Body keeps the pelvis and legs, a joint group's edit what
it leaves out) pull the same way, each free bone growing from between the network's
parent and the kept one: the worst limb turn near the borders of 60 upper-body edits
(``inbetween_seams.py --count 20 --edit upper``) 48° a frame blending features, 39°
blending bones (the real motions there 29°), the border accelerations unchanged (0.063 /
0.062 and 0.063 / 0.060 m/frame², real 0.059 / 0.060).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..motion.features import FeatureLayout, Normalizer
from ..motion.skeleton import skeleton_for


@dataclass(frozen=True)
class SkeletonColumns:
    """Where normalised features keep the joint positions, for a pull that turns bones:
    joints 1.. relative to the root in the facing frame (``ric``), the pelvis at height
    ``root_y`` above the root."""
    ric: slice
    root_y: int
    parents: tuple[int, ...]     # every parent before its child
    mean: torch.Tensor           # (F,) the normaliser's
    std: torch.Tensor            # (F,)

    @classmethod
    def of(cls, layout: FeatureLayout, normalizer: Normalizer) -> "SkeletonColumns":
        """The columns of ``layout``'s skeleton (HumanML3D's 22 joints or KIT-ML's 21) and
        the normaliser's statistics, which turn them into metres."""
        parents = skeleton_for(layout.num_joints).parents
        if any(p >= j for j, p in enumerate(parents)):
            raise ValueError("the bone-by-bone pull needs every parent before its child")
        return cls(layout.ric, layout.root_y.start, parents,
                   torch.from_numpy(np.asarray(normalizer.mean, np.float32)),
                   torch.from_numpy(np.asarray(normalizer.std, np.float32)))

    def positions(self, x: torch.Tensor) -> torch.Tensor:
        """Joints (..., J, 3) in the root's facing frame from normalised features (..., F)."""
        raw = x * self.std + self.mean
        ric = raw[..., self.ric].unflatten(-1, (-1, 3))                         # (..., J-1, 3)
        pelvis = torch.zeros_like(ric[..., :1, :])
        pelvis[..., 0, 1] = raw[..., self.root_y]
        return torch.cat([pelvis, ric], dim=-2)

    def ric_columns(self, joints: torch.Tensor) -> torch.Tensor:
        """Normalised ``ric`` columns (..., 3(J-1)) of joints (..., J, 3)."""
        return (joints[..., 1:, :].flatten(-2) - self.mean[self.ric]) / self.std[self.ric]

    def blend(self, a: torch.Tensor, b: torch.Tensor, w: torch.Tensor,
              kept: torch.Tensor | None = None, is_kept: torch.Tensor | None = None,
              b_parents: torch.Tensor | None = None) -> torch.Tensor:
        """Joints (..., J, 3) from ``a`` towards ``b`` by ``w`` (..., J), each joint's own
        weight: the pelvis height linearly, each bone along the great circle between its two
        directions with its length blended linearly, placed on its blended parent. A ``w``
        of shape (...,) is every joint's.

        Where ``is_kept`` (..., J) a joint is ``kept``'s (..., J, 3) instead (a partly known
        frame's known joints), and a free joint's bone grows from between ``a``'s parent
        and the kept one, by its weight: at 0 the joint is exactly ``a``'s, at 1 its bone
        sits on the kept parent. ``b_parents`` (..., J, 3) is each joint's parent on the
        frame its ``b`` comes from (a partly known frame's joints lean to other frames
        than its kept ones), by default ``b``'s own."""
        if w.dim() == a.dim() - 2:
            w = w[..., None].expand(a.shape[:-1])
        w = w[..., None]                                                        # (..., J, 1)
        out = [torch.lerp(a[..., 0, :], b[..., 0, :], w[..., 0, :])]
        if is_kept is not None:
            out[0] = torch.where(is_kept[..., :1], kept[..., 0, :], out[0])
        for j in range(1, a.shape[-2]):
            p, wj = self.parents[j], w[..., j, :]
            bone_a = a[..., j, :] - a[..., p, :]
            bone_b = b[..., j, :] - (b[..., p, :] if b_parents is None else b_parents[..., j, :])
            length = torch.lerp(bone_a.norm(dim=-1, keepdim=True),
                                bone_b.norm(dim=-1, keepdim=True), wj)
            anchor = out[p]
            if is_kept is not None:
                anchor = torch.where(is_kept[..., p:p + 1], torch.lerp(a[..., p, :], out[p], wj),
                                     anchor)
            joint = anchor + length * _slerp(bone_a, bone_b, wj)
            if is_kept is not None:
                joint = torch.where(is_kept[..., j:j + 1], kept[..., j, :], joint)
            out.append(joint)
        return torch.stack(out, dim=-2)


def _slerp(a: torch.Tensor, b: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Unit directions (..., 3) from ``a``'s to ``b``'s by ``w`` (..., 1) along the great
    circle: a straight blend renormalised where they (nearly) coincide, and about an axis
    square to ``a`` where they (nearly) oppose, so no blend passes through nothing."""
    ua = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-9)                      # (..., 3)
    ub = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    cos = (ua * ub).sum(-1, keepdim=True).clamp(-1.0, 1.0)                      # (..., 1)
    angle = torch.arccos(cos)
    sin = torch.sin(angle)
    curved = (torch.sin((1 - w) * angle) * ua + torch.sin(w * angle) * ub) / sin.clamp_min(1e-6)
    # Opposed: turn through a direction square to ``a`` (any one is as good as another).
    helper = torch.where(ua[..., :1].abs() < 0.9, torch.tensor([1.0, 0.0, 0.0]),
                         torch.tensor([0.0, 1.0, 0.0]))                         # (..., 3)
    square = torch.linalg.cross(ua, helper.expand_as(ua))
    square = square / square.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    turned = torch.cos(w * torch.pi) * ua + torch.sin(w * torch.pi) * square
    out = torch.where(sin > 1e-3, curved, torch.where(cos > 0, torch.lerp(ua, ub, w), turned))
    return out / out.norm(dim=-1, keepdim=True).clamp_min(1e-9)


@dataclass(frozen=True)
class Inpainting:
    """Known features and the pull towards them, built once per sampling run
    (``build``) and applied to every step's predicted x0 (``apply``)."""
    known: torch.Tensor     # (B, N, F) normalised values, used where ``mask``
    mask: torch.Tensor      # (B, N, F) bool, True = known
    hold: torch.Tensor      # (B, N, F) each feature's value on its nearest known frame
    pull: torch.Tensor      # (B, N, F) in [0, 1]: how far a free feature is pulled to ``hold``
    nearest: torch.Tensor   # (B, N, F) long: the frame ``hold`` comes from
    skeleton: SkeletonColumns | None = None

    @classmethod
    def build(cls, known: torch.Tensor, mask: torch.Tensor, blend: int,
              skeleton: SkeletonColumns | None = None) -> "Inpainting":
        """``blend`` frames of pull beside each border (0: replacement only); ``known`` and
        ``mask`` (B, N, F), the batch's own. With a ``skeleton`` the joints are pulled bone
        by bone (``apply``), on frames free in every feature (an in-between's, a later
        window's) and on partly known ones (Edit Upper Body, a joint group's edit) alike."""
        n = mask.shape[1]
        frame = torch.arange(n).view(1, n, 1).expand_as(mask)                   # (B, N, F)
        far = 4 * n                         # no known frame on that side within the window
        before = torch.where(mask, frame, -far).cummax(dim=1).values            # (B, N, F)
        after = torch.where(mask, frame, far).flip(1).cummin(dim=1).values.flip(1)
        from_before, from_after = frame - before, after - frame
        nearest = torch.where(from_before <= from_after, before, after).clamp(0, n - 1)
        distance = torch.minimum(from_before, from_after).to(known.dtype)       # 0 on known
        x = (1.0 - distance / (blend + 1.0)).clamp(0.0, 1.0)
        # A feature known on no frame (an edit whose range is the whole window) has
        # nothing to lean on, however long the blend.
        unanchored = mask | ~mask.any(dim=1, keepdim=True)
        pull = torch.where(unanchored, torch.zeros_like(x), x * x * (3.0 - 2.0 * x))
        return cls(known, mask, known.gather(1, nearest), pull, nearest, skeleton)

    def apply(self, x0: torch.Tensor) -> torch.Tensor:
        """The predicted x0 (B, N, F) with the known features in and the free ones pulled."""
        pulled = torch.lerp(x0, self.hold, self.pull)                           # (B, N, F)
        if self.skeleton is not None:
            s = self.skeleton
            joint_mask = torch.cat([self.mask[..., s.root_y:s.root_y + 1],
                                    self.mask[..., s.ric][..., 0::3]], dim=-1)   # (B, N, J)
            weight = torch.cat([self.pull[..., s.root_y:s.root_y + 1],
                                self.pull[..., s.ric][..., 0::3]], dim=-1)       # (B, N, J)
            ric_mask = self.mask[..., s.ric].unflatten(-1, (-1, 3))             # (B, N, J-1, 3)
            ric_pull = self.pull[..., s.ric].unflatten(-1, (-1, 3))
            # Bone by bone on frames where some joint is pulled and each joint's three
            # columns agree (known or free, one weight); elsewhere feature by feature.
            agree = ((ric_mask == ric_mask[..., :1]).all(-1).all(-1)
                     & (ric_pull == ric_pull[..., :1]).all(-1).all(-1))          # (B, N)
            frames = agree & ((weight > 0) & ~joint_mask).any(-1)
            if frames.any():
                kept = s.positions(self.known)                                  # (B, N, J, 3)
                source = torch.cat([self.nearest[..., s.root_y:s.root_y + 1],
                                    self.nearest[..., s.ric][..., 0::3]], dim=-1)  # (B, N, J)
                # Each joint's parent on the frame that joint leans to: its target bone
                # (the root's "parent" -1 picks some joint; the root has no bone).
                parents = kept[:, :, list(s.parents)].gather(
                    1, source[..., None].expand(*source.shape, 3))              # (B, N, J, 3)
                joints = s.blend(s.positions(x0[frames]), s.positions(self.hold[frames]),
                                 weight[frames], kept[frames], joint_mask[frames],
                                 parents[frames])                               # (K, J, 3)
                pulled[frames, s.ric] = s.ric_columns(joints)
        return torch.where(self.mask, self.known, pulled)
