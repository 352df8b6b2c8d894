"""Per-span composition: each part of a timed motion denoised with its own script.

A timing (``runtime.text.timing``) gives each script a span. At every denoising step the
guided x0 of the whole window is predicted once per *part* — each timed script (caption and
script embedding = that script, its reference motion on its span only) and, where the timing
leaves frames uncovered, the whole prompt without references — as one batch, and the
predictions are averaged per frame with weights that are 1 inside a part and ease across its
borders. This is the closed-form per-pixel average of MultiDiffusion (Bar-Tal et al. 2023,
Sec. 3.2) on the time axis, as PriorMDM's DoubleTake and DiffCollage compose motions in
time: no retraining, and a part's frames far from a border are exactly its own prediction.
Blending the x0 predictions is blending the steps: the DDIM step (Song et al. 2021, Eq. 12)
is affine in x0 for a given x_t and noise, with coefficients that sum to 1 over the parts.

The ease: a smoothstep over ``EASE_SECONDS`` centred on each border (so a border frame is
half each side's). Half a second is about one walking step: long enough that the change of
action is spread over ten frames (2.5 of the model's 4-frame tokens) instead of a jump in
the blended x0, short against the spans an animator types (seconds), so a script still owns
all but a quarter second at each end of its span. A span shorter than the ease eases over
its own length, so it still owns its middle frame.

The crop: a part's prediction only matters where its weight is above 0, so each part is
denoised on those frames and ``CONTEXT_SECONDS`` either side (MultiDiffusion's crops, Sec.
3.2, on the time axis), not on the whole window. The crop starts on a multiple of the
reference token's frames, so its tokens cover the same frames as the whole window's. The
model was trained on crops starting at position 0 of every length up to the window, so a
part's crop is as in-distribution as the whole window; the context on either side is the
shared x_t of the neighbouring part, which is what keeps the border continuous. Measured
(``benchmarks/part_context.py``, shipped model, 50 steps, complex split 2 × 64 texts):
half a second of context makes a 10-s three-script motion 0.89 s instead of 1.44 s, and is
no worse than the whole window — R@3 0.266 against 0.180, FID 2.34 ± 1.22 against
3.39 ± 0.43, skating 0.156 against 0.175, Diversity 5.4 against 6.5 — with the
acceleration at the borders 1.13× that elsewhere against 1.06× (a second of context: 1.02 s,
the same figures within their intervals). A part that sees less of its neighbours' actions
is conditioned more cleanly on its own. The pipeline crops by default
(``AMDPipeline.part_context``); here ``context`` None, the whole window, stays the plain
form a caller asks a crop of.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..motion.skeleton import FPS
from .guidance import Conditioning, stack_conditioning

EASE_SECONDS = 0.5
EASE_FRAMES = int(round(EASE_SECONDS * FPS))
CONTEXT_SECONDS = 0.5
CONTEXT_FRAMES = int(round(CONTEXT_SECONDS * FPS))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _gaps(spans, total: int) -> list[tuple[int, int]]:
    """[first, end) runs of frames no span covers."""
    covered = np.zeros(total + 2, bool)                                      # (T + 2,)
    covered[0] = covered[-1] = True          # sentinels: a run starts and ends inside
    for first, end in spans:
        covered[first + 1:end + 1] = True
    edges = np.flatnonzero(np.diff(covered.astype(np.int8)))                 # run borders
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def span_weights(spans, total: int, ease: int = EASE_FRAMES) -> np.ndarray:
    """Blend weights (K + 1, total) of K spans' [first, end) frames and, in the last row, of
    the frames no span covers (each run of them eased like a span). Every column sums to 1;
    the motion's own first and last frames are not borders (nothing is blended in from
    before or after the motion)."""
    centre = np.arange(total) + 0.5              # a border between frames f - 1 and f is at f
    weights = np.zeros((len(spans) + 1, total))                              # (K + 1, T)
    segments = [(k, span) for k, span in enumerate(spans)]
    segments += [(len(spans), gap) for gap in _gaps(spans, total)]
    for row, (first, end) in segments:
        width = max(1, min(ease, end - first))
        ramp = np.ones(total)                                                # (T,)
        if first > 0:
            ramp *= _smoothstep((centre - first) / width + 0.5)
        if end < total:
            ramp *= _smoothstep((end - centre) / width + 0.5)
        weights[row] += ramp
    # smoothstep(x) + smoothstep(1 - x) = 1, so two segments of equal ease already sum to 1
    # across their border; dividing only evens out a short segment's narrower one.
    return weights / weights.sum(0)


def part_crops(weights: torch.Tensor, mask: torch.Tensor, context: int | None,
               align: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Each part's [first, end) frames (B, P) each: where its weight is above 0 on the
    sample's valid frames, ``context`` more either side, ``first`` rounded down to a multiple
    of ``align``. ``context`` None: the whole window. A part with no weight gets one token."""
    b, p, n = weights.shape
    if context is None:
        return torch.zeros(b, p, dtype=torch.long), torch.full((b, p), n, dtype=torch.long)
    frames = torch.arange(n)                                                   # (N,)
    support = (weights > 0) & mask[:, None, :]                                 # (B, P, N)
    first = torch.where(support, frames, n).amin(-1)                           # (B, P)
    end = torch.where(support, frames + 1, 0).amax(-1)                         # (B, P)
    valid = mask.sum(-1, keepdim=True)                                         # (B, 1)
    first = (first - context).clamp(min=0) // align * align
    end = torch.minimum(end + context, valid)
    empty = ~support.any(-1)
    first = torch.where(empty, 0, first)
    end = torch.where(empty, torch.minimum(valid, torch.tensor(align)), end)
    return first, end


def _crop(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """x (R, N, ...) at ``index`` (R, L) frames -> (R, L, ...)."""
    index = index.view(*index.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
    return x.gather(1, index)


@dataclass(frozen=True)
class SpanComposition:
    """The conditionings of P parts per sample and their per-frame blend weights; stands in
    for a ``Conditioning`` in ``sampling.sample`` (``mask``, ``select``, ``repeat``)."""
    parts: Conditioning     # (B * P, ...) row b * P + p is part p of sample b
    weights: torch.Tensor   # (B, P, N), summing to 1 over P at every frame
    context: int | None = None   # frames each part sees past its weight (CONTEXT_FRAMES); None: all

    @property
    def count(self) -> int:
        return self.weights.shape[1]

    @property
    def mask(self) -> torch.Tensor:
        return self.parts.mask[::self.count]                                  # (B, N)

    def select(self, index: torch.Tensor) -> "SpanComposition":
        rows = (index[:, None] * self.count + torch.arange(self.count)).reshape(-1)  # (b * P,)
        return SpanComposition(self.parts.select(rows), self.weights[index], self.context)

    def repeat(self, count: int) -> "SpanComposition":
        """``count`` identical samples (variations)."""
        return SpanComposition(self.parts.repeat(count), self.weights.repeat(count, 1, 1),
                               self.context)

    def predict(self, guided, model, x_t: torch.Tensor, t: torch.Tensor,
                scale: float) -> torch.Tensor:
        """The blended guided x0 (B, N, F) of one branch (``guidance.guided_*``), all parts of
        all samples in one network call, each on its crop (``part_crops``)."""
        b, p, n = x_t.shape[0], self.count, x_t.shape[1]
        align = math.lcm(model.config.frames_per_token, model.config.reference_frames_per_token)
        first, end = part_crops(self.weights, self.mask, self.context, align)  # (B, P) each
        first, end = first.reshape(-1), end.reshape(-1)                        # (B * P,)
        x_t, t = x_t.repeat_interleave(p, 0), t.repeat_interleave(p, 0)       # (B * P, N, F)
        if bool((first == 0).all()) and bool((end == n).all()):
            x0 = guided(model, x_t, t, self.parts, scale)                     # (B * P, N, F)
        else:
            index = first[:, None] + torch.arange(int((end - first).max()))   # (B * P, L)
            inside = index < end[:, None]                                     # (B * P, L)
            index = index.clamp(max=n - 1)
            parts = self.parts
            cropped = Conditioning(parts.text_emb, _crop(parts.mask, index) & inside,
                                   parts.script_emb, parts.script_mask,
                                   _crop(parts.reference, index),
                                   _crop(parts.reference_mask, index) & inside)
            own = guided(model, _crop(x_t, index), t, cropped, scale)         # (B * P, L, F)
            # Back onto the window; frames outside a crop have weight 0. Whatever lies past
            # a crop's end goes to column n, which is dropped, so no window frame is written
            # twice.
            x0 = own.new_zeros(b * p, n + 1, own.shape[2])                    # (B * P, N+1, F)
            x0.scatter_(1, torch.where(inside, index, n)[..., None].expand_as(own), own)
            x0 = x0[:, :n]                                                    # (B * P, N, F)
        x0 = x0.view(b, p, *x0.shape[1:])                                    # (B, P, N, F)
        return (self.weights[..., None].to(x0.dtype) * x0).sum(1)            # (B, N, F)


def compose(parts: list[Conditioning], weights: np.ndarray,
            context: int | None = None) -> SpanComposition:
    """One sample of P one-row parts over the same N frames and their weights (P, N)."""
    if len(parts) != len(weights):
        raise ValueError(f"{len(parts)} parts for {len(weights)} rows of weights")
    frames = weights.shape[1]
    return SpanComposition(stack_conditioning(parts, frames),
                           torch.from_numpy(np.asarray(weights, np.float32))[None],  # (1, P, N)
                           context)


def stack_compositions(items: list, frames: int,
                       context: int | None = None) -> SpanComposition:
    """Samples of different lengths and part counts as one batch (``generate_batch``); a
    plain ``Conditioning`` is one part weighted 1. Missing parts repeat a sample's last one
    at weight 0; padded frames take the first part, so every column still sums to 1."""
    items = [c if isinstance(c, SpanComposition) else
             SpanComposition(c, torch.ones(1, 1, c.mask.shape[1])) for c in items]
    count = max(c.count for c in items)
    rows, weights = [], torch.zeros(len(items), count, frames)              # (B, P, N)
    for i, c in enumerate(items):
        n = c.weights.shape[2]
        rows += [c.parts.select(torch.tensor([min(p, c.count - 1)])) for p in range(count)]
        weights[i, :c.count, :n] = c.weights[0]
        weights[i, 0, n:] = 1.0
    return SpanComposition(stack_conditioning(rows, frames), weights, context)
