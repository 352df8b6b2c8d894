"""Can the denoiser undo its own noise? x0 reconstruction error per noise level.

Real motions are noised to step t with fixed noise and denoised in one call of the
canonical branch (and, when references are given, of the reference branch). A trained x0
model is near 0 at small t, where x_t is almost x0, and rises towards the data variance at
t = T-1, where x_t is almost pure noise. A flat curve means the network ignores the noise
level: the first thing to check before blaming the amount of training.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .network import AMDNetwork
from .schedule import DiffusionSchedule

CHECK_TIMESTEPS = (0, 10, 50, 200, 500, 999)


@dataclass(frozen=True)
class CleanBatch:
    """Real motions to reconstruct, normalised: motion (B, N, F), mask (B, N), text (B, 384)."""
    motion: torch.Tensor
    mask: torch.Tensor
    text_emb: torch.Tensor
    script_emb: torch.Tensor | None = None       # (B, S, 384)
    script_mask: torch.Tensor | None = None      # (B, S)
    reference: torch.Tensor | None = None        # (B, R, F)
    reference_mask: torch.Tensor | None = None   # (B, R)


@torch.inference_mode()
def x0_errors(model: AMDNetwork, schedule: DiffusionSchedule, batch: CleanBatch,
              timesteps=CHECK_TIMESTEPS, seed: int = 0,
              branch: str = "canonical") -> dict[int, float]:
    """Mean squared x0 error over valid frames and features, per timestep."""
    was_training = model.training
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    noise = torch.randn(batch.motion.shape, generator=generator)             # (B, N, F)
    valid = batch.mask[..., None].float()                                    # (B, N, 1)
    errors = {}
    for t in timesteps:
        t_batch = torch.full((batch.motion.shape[0],), int(t), dtype=torch.long)
        x_t = schedule.add_noise(batch.motion, noise, t_batch)               # (B, N, F)
        if branch == "canonical":
            x0 = model.forward_canonical(x_t, t_batch, batch.text_emb, batch.mask)
        elif branch == "reference":
            x0 = model.forward_reference(x_t, t_batch, batch.text_emb, batch.mask,
                                         batch.script_emb, batch.script_mask,
                                         batch.reference, batch.reference_mask)
        else:
            raise ValueError(f"branch must be canonical or reference, got {branch!r}")
        squared = (x0 - batch.motion) ** 2 * valid                           # (B, N, F)
        errors[int(t)] = float(squared.sum() / (valid.sum() * batch.motion.shape[-1]))
    model.train(was_training)
    return errors


def format_errors(errors: dict[int, float]) -> str:
    return "  ".join(f"t={t}: {e:.4f}" for t, e in errors.items())


def first_windows_batch(dataset, count: int, references=None) -> CleanBatch:
    """The first ``count`` samples of a split (each motion's first window and caption),
    with their caption and script embeddings and, when ``references`` is a ReferenceFn,
    their reference motions: the same batch every call, so checkpoints compare."""
    from .training import Batches
    import random
    count = min(count, len(dataset))
    batches = Batches(dataset, references, max_scripts=16, subset=range(count))
    made = batches.make(list(range(count)), random.Random(0), crop=False)
    return CleanBatch(made["motion"], made["mask"], made["text_emb"], made["script_emb"],
                      made["script_mask"], made["reference"], made["reference_mask"])


def held_out_batch(pipeline, dataset_root, split: str = "test", count: int = 32,
                   seed: int = 0, references: bool = True) -> CleanBatch:
    """A fixed set of ``count`` distinct real motions of ``split`` (drawn with ``seed``, the
    first caption of each, the first model window of frames), conditioned exactly as the
    pipeline conditions a generation: caption, the caption's ground-truth scripts (or its
    decomposition) and, with ``references`` and a database, the retrieved reference motion."""
    import numpy as np

    from ..data.dataset import MotionDataset
    from ..pipeline import GenerationRequest, _stack
    data = MotionDataset(dataset_root, split, normalize=False, max_length=pipeline.window)
    first: dict[str, int] = {}
    for index, (motion_id, _, _) in enumerate(data.entries):
        first.setdefault(motion_id, index)
    if not first:
        raise ValueError(f"the {split} split of {dataset_root} has no motions")
    picked = sorted(first.values())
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
    cond = _stack(conds, frames)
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
