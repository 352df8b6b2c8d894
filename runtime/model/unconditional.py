"""No-prompt generation: the model's unconditional branch, by explicit choice only.

Training replaces c_l by ∅ for 10% of the samples (the method's classifier-free
guidance), so the canonical branch with ∅ is the model's unconditional motion prior:
``A_s = G_A(x_t, ∅, t) + s (G_A(x_t, ∅, t) - G_A(x_t, ∅, t)) = G_A(x_t, ∅, t)`` for every
s. The reference branch has no scripts or references to look at, so λ is 0.
"""
from __future__ import annotations

from dataclasses import replace

import torch

from .guidance import Conditioning


def unconditional_conditioning(model, frames: int, dim: int) -> Conditioning:
    """∅ as the caption (both guidance passes then see ∅), one empty script slot and no
    reference motion; only branch A runs (``unconditional_sampling``)."""
    text = model.null_text.detach().float().reshape(1, -1)                    # (1, 384)
    return Conditioning(text, torch.ones(1, frames, dtype=torch.bool),
                        torch.zeros(1, 1, text.shape[1]),                     # (1, 1, 384)
                        torch.ones(1, 1, dtype=torch.bool),
                        torch.zeros(1, frames, dim),                          # (1, R, F)
                        torch.zeros(1, frames, dtype=torch.bool))


def unconditional_sampling(request):
    """The request's sampling settings, with λ = 0 when it asks for no prompt."""
    if not getattr(request, "unconditional", False):
        return request.sampling
    return replace(request.sampling, lam=0.0)
