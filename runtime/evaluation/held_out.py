"""x0 reconstruction error of a pipeline's model on held-out real motions, conditioned
exactly as the pipeline conditions a generation (``runtime.model.denoising_check`` holds the
check itself, which training runs on its own validation batch)."""
from __future__ import annotations

import numpy as np
import torch

from ..data.dataset import MotionDataset
from ..model.denoising_check import CHECK_TIMESTEPS, CleanBatch, x0_errors
from ..model.guidance import stack_conditioning
from ..pipeline import GenerationRequest


def held_out_batch(pipeline, dataset_root, split: str = "test", count: int = 32,
                   seed: int = 0, references: bool = True) -> CleanBatch:
    """A fixed set of ``count`` distinct real motions of ``split`` (drawn with ``seed``, the
    first caption of each, the first model window of frames), conditioned exactly as the
    pipeline conditions a generation: caption, the caption's ground-truth scripts (or its
    decomposition) and, with ``references`` and a database, the retrieved reference motion."""
    data = MotionDataset(dataset_root, split, normalize=False, max_length=pipeline.window)
    picked = data.first_caption_indices()
    if not picked:
        raise ValueError(f"the {split} split of {dataset_root} has no motions")
    rng = np.random.default_rng(seed)
    picked = sorted(rng.choice(picked, size=min(count, len(picked)), replace=False).tolist())
    samples = [data[i] for i in picked]
    frames = max(s.length for s in samples)
    use_references = references and pipeline.database is not None
    conds = []
    for s in samples:
        scripts = list(s.text.scripts or pipeline.scripts_for(GenerationRequest(s.text.caption)))
        cond, _ = pipeline._conditioning(s.text.caption, scripts, s.length, use_references)
        conds.append(cond)
    cond = stack_conditioning(conds, frames)
    motion = torch.zeros(len(samples), frames, pipeline.layout.dim)          # (B, N, F)
    for row, s in zip(motion, samples):
        normalised = pipeline.checkpoint.normalizer.normalize(s.features)
        row[:s.length] = torch.from_numpy(np.asarray(normalised, np.float32))
    return CleanBatch(motion, cond.mask, cond.text_emb, cond.script_emb, cond.script_mask,
                      cond.reference if use_references else None,
                      cond.reference_mask if use_references else None)


def branch_errors(pipeline, batch: CleanBatch, timesteps=CHECK_TIMESTEPS,
                  seed: int = 0) -> dict[str, dict[int, float]]:
    """``x0_errors`` of the canonical branch and, when the batch has references, of the
    reference branch; timesteps past the model's schedule are left out."""
    schedule = pipeline.checkpoint.schedule
    steps = [t for t in timesteps if t < schedule.num_train_timesteps]
    out = {"canonical": x0_errors(pipeline.model, schedule, batch, steps, seed)}
    if batch.reference is not None:
        out["reference"] = x0_errors(pipeline.model, schedule, batch, steps, seed,
                                     branch="reference")
    return out
