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
makes the move away from it its own: 0.072 and 0.077 at 12 frames, about the in-between's
own 0.064 away from the borders. A pull on the predicted x0, not on the output: past the
blend the frames are the network's alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Inpainting:
    known: torch.Tensor     # (B, N, F) normalised values, used where ``mask``
    mask: torch.Tensor      # (B, N, F) bool, True = known
    hold: torch.Tensor      # (B, N, F) each feature's value on its nearest known frame
    pull: torch.Tensor      # (B, N, F) in [0, 1]: how far a free feature is pulled to ``hold``

    @classmethod
    def build(cls, known: torch.Tensor, mask: torch.Tensor, blend: int) -> "Inpainting":
        """``blend`` frames of pull beside each border (0: replacement only)."""
        n = mask.shape[1]
        frame = torch.arange(n).view(1, n, 1).expand_as(mask)                   # (B, N, F)
        far = 4 * n                         # no known frame on that side within the window
        before = torch.where(mask, frame, -far).cummax(dim=1).values            # (B, N, F)
        after = torch.where(mask, frame, far).flip(1).cummin(dim=1).values.flip(1)
        from_before, from_after = frame - before, after - frame
        nearest = torch.where(from_before <= from_after, before, after).clamp(0, n - 1)
        distance = torch.minimum(from_before, from_after).to(known.dtype)       # 0 on known
        x = (1.0 - distance / (blend + 1.0)).clamp(0.0, 1.0)
        pull = torch.where(mask, torch.zeros_like(x), x * x * (3.0 - 2.0 * x))
        return cls(known, mask, known.gather(1, nearest), pull)

    def apply(self, x0: torch.Tensor) -> torch.Tensor:
        """The predicted x0 (B, N, F) with the known features in and the free ones pulled."""
        return torch.where(self.mask, self.known, torch.lerp(x0, self.hold, self.pull))
