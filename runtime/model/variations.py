"""Variations: N candidates for one request, batched in one sampling run.

The N samples share the request's conditioning (caption, scripts, references) and differ
in their noise: one generator seeded by the request's seed draws x_T for the whole batch
(B = N), and each sample draws its own Bernoulli(λ) branch at every step. The same seed
and N give the same N candidates.
"""
from __future__ import annotations

import numpy as np
import torch

from .sampling import SampleTrace, sample
from .unconditional import unconditional_sampling

MAX_VARIATIONS = 8


def check_variations(request, count: int, window: int) -> int:
    """The frames of each candidate; a clear error for a count or a length out of reach."""
    from ..motion.skeleton import FPS
    request.validate()
    if not 1 <= count <= MAX_VARIATIONS:
        raise ValueError(f"ask for 1 to {MAX_VARIATIONS} variations, got {count}")
    frames = int(round(request.seconds * FPS))
    if frames > window:
        raise ValueError(f"variations are at most {window / FPS:g} s long (one model "
                         f"window), got {request.seconds:g} s")
    return frames


def generate_variations(pipeline, request, count: int, on_step=None) -> list:
    """``count`` GenerationResults for ``request`` (one model window at most)."""
    frames = check_variations(request, count, pipeline.window)
    scripts = pipeline.scripts_for(request)
    if not scripts and not request.unconditional:
        raise ValueError("the prompt gave no actions to generate")
    single, retrieved = pipeline._request_conditioning(request, scripts, frames)
    norm = pipeline.checkpoint.normalizer
    trace = SampleTrace()

    def step_callback(step, total, x0):
        return True if on_step is None else on_step(step, total,
                                                    norm.denormalize(x0[0].numpy()))

    x0 = sample(pipeline.model, pipeline.checkpoint.schedule,
                single.repeat(count), unconditional_sampling(request),
                torch.Generator().manual_seed(request.sampling.seed), on_step=step_callback,
                trace=trace)                                                   # (N, T, F)
    branches = torch.stack(trace.branches).float()                             # (steps, N)
    return [pipeline._result(norm.denormalize(x0[i].numpy().astype(np.float64))
                             .astype(np.float32), scripts, retrieved,
                             float(branches[:, i].mean()), request.foot_cleanup)
            for i in range(count)]
