"""How much of a checkpoint's foot skating is its own reconstruction, not the sampler.

Real held-out motions (each caption's first window) are noised to step t with fixed noise
and denoised in one call of the canonical branch; the x0 error and the share of sliding
foot contacts (``metrics.foot_skating_ratio``, the evaluation's measure) of what comes back
are printed beside the real motions' own. A network that passed a nearly clean motion
through faithfully would skate at small t as the real motions do; session 9 measured the
9,250-step model's reconstructions at 18% against 10% real, about what its samples skate.

    python benchmarks/reconstruction.py CHECKPOINT [CHECKPOINT ...] [--dataset build/dataset]
        [--split test] [--count 64] [--timesteps 0,25,100]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.data.dataset import MotionDataset  # noqa: E402
from runtime.evaluation.metrics import foot_skating_ratio  # noqa: E402
from runtime.model.checkpoint import load_checkpoint  # noqa: E402
from runtime.model.denoising_check import (first_windows_batch, reconstruct,  # noqa: E402
                                            reconstruction_error)
from runtime.motion.features import recover_joints  # noqa: E402


def skating(features: torch.Tensor, mask: torch.Tensor, normalizer) -> float:
    """Mean sliding-contact share of normalised motions (B, N, F) over their valid frames."""
    motions = normalizer.denormalize(features)                              # (B, N, F)
    lengths = mask.sum(1).tolist()
    return float(np.mean([foot_skating_ratio(recover_joints(motion[:int(n)].numpy()))
                          for motion, n in zip(motions, lengths)]))


@torch.inference_mode()
def measure(checkpoint: str | Path, dataset: str | Path, split: str = "test", count: int = 64,
            timesteps=(0, 25, 100), seed: int = 0) -> dict:
    """{"real": skating, t: {"x0": error, "skating": share}} for one checkpoint."""
    loaded = load_checkpoint(checkpoint)
    model = loaded.model.eval()
    batch = first_windows_batch(MotionDataset(dataset, split, max_length=model.config.max_frames),
                                count)
    noise = torch.randn(batch.motion.shape, generator=torch.Generator().manual_seed(seed))
    figures = {"real": skating(batch.motion, batch.mask, loaded.normalizer)}
    for t in timesteps:
        x0 = reconstruct(model, loaded.schedule, batch, t, noise)               # (B, N, F)
        figures[int(t)] = {"x0": reconstruction_error(x0, batch),
                           "skating": skating(x0, batch.mask, loaded.normalizer)}
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--dataset", default="build/dataset")   # as compare_checkpoints
    parser.add_argument("--split", default="test")
    parser.add_argument("--count", type=int, default=64)
    parser.add_argument("--timesteps", default="0,25,100")
    args = parser.parse_args(argv)
    timesteps = [int(t) for t in args.timesteps.split(",")]
    print("| checkpoint | real skating | " + " | ".join(
        f"t = {t}: x0 / skating" for t in timesteps) + " |")
    print("|---|---|" + "---|" * len(timesteps))
    for checkpoint in args.checkpoints:
        figures = measure(checkpoint, args.dataset, args.split, args.count, timesteps)
        cells = [f"{figures[t]['x0']:.4f} / {figures[t]['skating']:.3f}" for t in timesteps]
        print(f"| {checkpoint} | {figures['real']:.3f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
