"""Classifier-free guidance per branch (paper Eqs. for A_s and B_s).

``A_s = G_A(x_t, ∅, t) + s (G_A(x_t, c_l, t) - G_A(x_t, ∅, t))`` and
``B_s = G_B(x_t, ∅, c_s, m, t) + s (G_B(x_t, c_l, c_s, m, t) - G_B(x_t, ∅, c_s, m, t))``:
only the caption is replaced by ∅; B keeps its scripts and references in both passes. The
conditional and unconditional passes run as one batch of 2B.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .network import AMDNetwork


@dataclass(frozen=True)
class Conditioning:
    """Everything a batch is conditioned on; tensors are (B, ...)."""
    text_emb: torch.Tensor          # (B, 384)
    mask: torch.Tensor              # (B, N) True = valid frame
    script_emb: torch.Tensor        # (B, S, 384)
    script_mask: torch.Tensor       # (B, S)
    reference: torch.Tensor         # (B, R, F) normalised
    reference_mask: torch.Tensor    # (B, R)

    def select(self, index: torch.Tensor) -> "Conditioning":
        return Conditioning(*(getattr(self, f)[index] for f in self.__dataclass_fields__))

    def repeat(self, count: int) -> "Conditioning":
        """The batch ``count`` times over, (count * B, ...), in order (variations)."""
        return Conditioning(*(getattr(self, f).repeat(count, *([1] * (getattr(self, f).dim() - 1)))
                              for f in self.__dataclass_fields__))


def _pad(tensors: list[torch.Tensor], length: int) -> torch.Tensor:
    """Stack (1, L_i, ...) tensors into (B, length, ...), zero-padded."""
    out = tensors[0].new_zeros((len(tensors), length) + tuple(tensors[0].shape[2:]))
    for i, t in enumerate(tensors):
        out[i, :t.shape[1]] = t[0]
    return out


def stack_conditioning(conds: list[Conditioning], frames: int) -> Conditioning:
    """One-row conditionings as one batch: frames padded to ``frames`` and scripts to the
    most any row has, both masked."""
    scripts = max(c.script_emb.shape[1] for c in conds)
    return Conditioning(torch.cat([c.text_emb for c in conds]),
                        _pad([c.mask for c in conds], frames),
                        _pad([c.script_emb for c in conds], scripts),
                        _pad([c.script_mask for c in conds], scripts),
                        _pad([c.reference for c in conds], frames),
                        _pad([c.reference_mask for c in conds], frames))


def _twice(x: torch.Tensor) -> torch.Tensor:
    return torch.cat([x, x], dim=0)


def combine(conditional: torch.Tensor, unconditional: torch.Tensor, scale: float) -> torch.Tensor:
    return unconditional + scale * (conditional - unconditional)


def guided_canonical(model: AMDNetwork, x_t: torch.Tensor, t: torch.Tensor,
                     cond: Conditioning, scale: float) -> torch.Tensor:
    """A_s (B, N, F)."""
    b = x_t.shape[0]
    drop = torch.arange(2 * b, device=x_t.device) >= b
    text = model.text_or_null(_twice(cond.text_emb), drop)
    out = model.forward_canonical(_twice(x_t), _twice(t), text, _twice(cond.mask))
    conditional, unconditional = out.chunk(2)
    return combine(conditional, unconditional, scale)


def guided_reference(model: AMDNetwork, x_t: torch.Tensor, t: torch.Tensor,
                     cond: Conditioning, scale: float) -> torch.Tensor:
    """B_s (B, N, F)."""
    b = x_t.shape[0]
    drop = torch.arange(2 * b, device=x_t.device) >= b
    text = model.text_or_null(_twice(cond.text_emb), drop)
    out = model.forward_reference(_twice(x_t), _twice(t), text, _twice(cond.mask),
                                  _twice(cond.script_emb), _twice(cond.script_mask),
                                  _twice(cond.reference), _twice(cond.reference_mask))
    conditional, unconditional = out.chunk(2)
    return combine(conditional, unconditional, scale)
