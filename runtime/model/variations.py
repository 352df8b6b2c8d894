"""Variations: N candidates for one request, batched in one sampling run.

The N samples share the request's conditioning (caption, scripts, references) and differ
in their noise: one generator seeded by the request's seed draws x_T for the whole batch
(B = N), and each sample draws its own Bernoulli(λ) branch at every step. The same seed
and N give the same N candidates. A motion longer than the model's window is the pipeline's
long-motion path with the batch of N: every window samples all N at once, each in-betweened
from its own previous window.
"""
from __future__ import annotations

import torch

MAX_VARIATIONS = 8


def check_variations(request, count: int) -> int:
    """The frames of each candidate; a clear error for a count out of reach."""
    from ..motion.skeleton import FPS
    request.validate()
    if not 1 <= count <= MAX_VARIATIONS:
        raise ValueError(f"ask for 1 to {MAX_VARIATIONS} variations, got {count}")
    return int(round(request.seconds * FPS))


def generate_variations(pipeline, request, count: int, on_step=None) -> list:
    """``count`` GenerationResults for ``request``."""
    frames = check_variations(request, count)
    scripts = pipeline.scripts_for(request)
    if not scripts and not request.unconditional:
        raise ValueError("the prompt gave no actions to generate")
    generator = torch.Generator().manual_seed(request.sampling.seed)
    if frames > pipeline.window:
        return pipeline._generate_long(request, scripts, frames, generator, on_step, count)
    spans, weights = pipeline._timing_blend(request, frames, scripts)
    raw, retrieved, rates = pipeline._sample_windows(
        request.prompt, scripts, frames, request, generator, on_step, spans=spans,
        weights=weights, count=count)
    return [pipeline._result(raw[i], scripts, retrieved, rates[i], request.foot_cleanup)
            for i in range(count)]
