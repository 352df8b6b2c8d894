"""Time one generation (prompt -> motion) for model sizes, side by side in one run.

    .venv/bin/python benchmarks/generation.py [--seconds 6] [--steps 50]

Random weights: the time does not depend on what the weights are. Prints wall time per
generation and per denoising step, and the share of steps that ran the reference branch.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.model.checkpoint import Checkpoint  # noqa: E402
from runtime.motion.features import Normalizer  # noqa: E402
from runtime.model.network import AMDConfig, AMDNetwork  # noqa: E402
from runtime.pipeline import AMDPipeline, GenerationRequest  # noqa: E402
from runtime.model.sampling import SamplingConfig  # noqa: E402
from runtime.model.schedule import DiffusionSchedule  # noqa: E402

SIZES = {
    "small (latent 128, 4 fusion layers)": AMDConfig(latent_dim=128, ff_dim=512, fusion_layers=4,
                                                     encoder_layers=2),
    "default (latent 256, 4 fusion layers)": AMDConfig(),
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--steps", type=int, default=SamplingConfig.steps)
    parser.add_argument("--lam", type=float, default=SamplingConfig.lam)
    parser.add_argument("--database", default=None, help="retrieval database (optional)")
    args = parser.parse_args()
    database = None
    if args.database:
        from runtime.retrieval.database import MotionDatabase
        database = MotionDatabase.load(args.database)
    normalizer = Normalizer(np.zeros(263, np.float32), np.ones(263, np.float32))
    request = GenerationRequest("a person walks forward, then waves with the right hand",
                                seconds=args.seconds,
                                sampling=SamplingConfig(lam=args.lam, steps=args.steps, seed=0))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; "
          f"{args.seconds:g} s motion, {args.steps} DDIM steps, λ={args.lam}")
    for name, config in SIZES.items():
        torch.manual_seed(0)
        model = AMDNetwork(config).eval()
        pipeline = AMDPipeline(Checkpoint(model, DiffusionSchedule(), normalizer, {}), database)
        pipeline.generate(GenerationRequest("warm up", seconds=1.0,
                                            sampling=SamplingConfig(steps=2)))
        began = time.perf_counter()
        result = pipeline.generate(request)
        seconds = time.perf_counter() - began
        params = sum(p.numel() for p in model.parameters()) / 1e6
        print(f"{name:40s} {params:5.1f} M params  {seconds:6.2f} s per generation  "
              f"{1000 * seconds / args.steps:6.1f} ms per step  "
              f"(reference branch on {result.branch_rate:.0%} of steps)")


if __name__ == "__main__":
    main()
