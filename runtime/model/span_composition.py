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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..motion.skeleton import FPS
from .guidance import Conditioning, stack_conditioning

EASE_SECONDS = 0.5
EASE_FRAMES = int(round(EASE_SECONDS * FPS))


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


@dataclass(frozen=True)
class SpanComposition:
    """The conditionings of P parts per sample and their per-frame blend weights; stands in
    for a ``Conditioning`` in ``sampling.sample`` (``mask``, ``select``, ``repeat``)."""
    parts: Conditioning     # (B * P, ...) row b * P + p is part p of sample b
    weights: torch.Tensor   # (B, P, N), summing to 1 over P at every frame

    @property
    def count(self) -> int:
        return self.weights.shape[1]

    @property
    def mask(self) -> torch.Tensor:
        return self.parts.mask[::self.count]                                  # (B, N)

    def select(self, index: torch.Tensor) -> "SpanComposition":
        rows = (index[:, None] * self.count + torch.arange(self.count)).reshape(-1)  # (b * P,)
        return SpanComposition(self.parts.select(rows), self.weights[index])

    def repeat(self, count: int) -> "SpanComposition":
        """``count`` identical samples (variations)."""
        return SpanComposition(self.parts.repeat(count), self.weights.repeat(count, 1, 1))

    def predict(self, guided, model, x_t: torch.Tensor, t: torch.Tensor,
                scale: float) -> torch.Tensor:
        """The blended guided x0 (B, N, F) of one branch (``guidance.guided_*``), all parts of
        all samples in one network call."""
        b, p = x_t.shape[0], self.count
        x0 = guided(model, x_t.repeat_interleave(p, 0), t.repeat_interleave(p, 0),
                    self.parts, scale)                                       # (B * P, N, F)
        x0 = x0.view(b, p, *x0.shape[1:])                                    # (B, P, N, F)
        return (self.weights[..., None].to(x0.dtype) * x0).sum(1)            # (B, N, F)


def compose(parts: list[Conditioning], weights: np.ndarray) -> SpanComposition:
    """One sample of P one-row parts over the same N frames and their weights (P, N)."""
    if len(parts) != len(weights):
        raise ValueError(f"{len(parts)} parts for {len(weights)} rows of weights")
    frames = weights.shape[1]
    return SpanComposition(stack_conditioning(parts, frames),
                           torch.from_numpy(np.asarray(weights, np.float32))[None])  # (1, P, N)


def stack_compositions(items: list, frames: int) -> SpanComposition:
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
    return SpanComposition(stack_conditioning(rows, frames), weights)
