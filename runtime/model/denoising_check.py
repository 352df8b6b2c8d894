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

    def to(self, device) -> "CleanBatch":
        """The batch on ``device`` (the model's: a GPU run checks a CPU-built batch)."""
        from dataclasses import fields
        return CleanBatch(**{f.name: None if getattr(self, f.name) is None
                             else getattr(self, f.name).to(device) for f in fields(self)})


@torch.inference_mode()
def reconstruct(model: AMDNetwork, schedule: DiffusionSchedule, batch: CleanBatch, t: int,
                noise: torch.Tensor, branch: str = "canonical") -> torch.Tensor:
    """The batch noised to step ``t`` with ``noise`` (B, N, F), denoised in one call -> x0,
    on the model's device."""
    device = next(model.parameters()).device
    batch, noise = batch.to(device), noise.to(device)
    t_batch = torch.full((batch.motion.shape[0],), int(t), dtype=torch.long, device=device)
    x_t = schedule.add_noise(batch.motion, noise, t_batch)                   # (B, N, F)
    if branch == "canonical":
        return model.forward_canonical(x_t, t_batch, batch.text_emb, batch.mask)
    if branch == "reference":
        return model.forward_reference(x_t, t_batch, batch.text_emb, batch.mask,
                                       batch.script_emb, batch.script_mask,
                                       batch.reference, batch.reference_mask)
    raise ValueError(f"branch must be canonical or reference, got {branch!r}")


def reconstruction_error(x0: torch.Tensor, batch: CleanBatch) -> float:
    """Mean squared error of x0 (B, N, F) over the batch's valid frames and features."""
    batch = batch.to(x0.device)
    valid = batch.mask[..., None].float()                                    # (B, N, 1)
    squared = (x0 - batch.motion) ** 2 * valid                               # (B, N, F)
    return float(squared.sum() / (valid.sum() * batch.motion.shape[-1]))


@torch.inference_mode()
def x0_errors(model: AMDNetwork, schedule: DiffusionSchedule, batch: CleanBatch,
              timesteps=CHECK_TIMESTEPS, seed: int = 0,
              branch: str = "canonical") -> dict[int, float]:
    """Mean squared x0 error over valid frames and features, per timestep."""
    was_training = model.training
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    noise = torch.randn(batch.motion.shape, generator=generator)             # (B, N, F)
    errors = {int(t): reconstruction_error(reconstruct(model, schedule, batch, t, noise, branch),
                                           batch)
              for t in timesteps}
    model.train(was_training)
    return errors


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
