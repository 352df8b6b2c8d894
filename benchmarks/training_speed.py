"""Training samples per second: the session-1 network against today's, side by side.

    python benchmarks/training_speed.py [--dataset build/dataset] [--batch-size 32]
        [--threads 1 2] [--steps 6]

One run measures every variant on the same real batches (random windows of the train
split, half the samples through each branch, references from the sample's own take so
both branches run at full length), full training steps (forward, x0 + geometric losses,
backward, AdamW), fp32 and bfloat16 autocast, at each thread count. The median step time
of ``--steps`` steps after one warm-up step is reported; ratios are within one run, so a
busy machine slows every row alike.
"""
from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import baseline_network_v1 as network_v1  # noqa: E402
from runtime.model import network  # noqa: E402
from runtime.data.dataset import MotionDataset  # noqa: E402
from runtime.model.losses import LossWeights, diffusion_losses  # noqa: E402
from runtime.model.schedule import DiffusionSchedule  # noqa: E402
from runtime.model.training import Batches  # noqa: E402

VARIANTS = {
    "session 1 (latent 128, 4+2+2 layers, 1 frame/token)": lambda: network_v1.AMDNetwork(
        network_v1.AMDConfig(latent_dim=128, ff_dim=512, fusion_layers=4, encoder_layers=2)),
    "today (latent 256, 4+1+1 layers, 4 frames/token, adaLN)": lambda: network.AMDNetwork(
        network.AMDConfig()),
}


def own_take_reference(dataset: MotionDataset):
    by_id = {e[0]: e[1] for e in dataset.entries}

    def reference(motion_id, scripts, frames):
        return by_id[motion_id][:frames]
    return reference


def step_seconds(model, batches: Batches, batch_size: int, steps: int, bf16: bool) -> float:
    schedule = DiffusionSchedule()
    dataset = batches.dataset
    mean = torch.as_tensor(dataset.normalizer.mean)
    std = torch.as_tensor(dataset.normalizer.std)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    rng = random.Random(0)
    generator = torch.Generator().manual_seed(0)
    times = []
    for _ in range(steps + 1):
        batch = batches.make([rng.randrange(len(dataset)) for _ in range(batch_size)], rng)
        began = time.perf_counter()
        b = batch["motion"].shape[0]
        t = torch.randint(0, 1000, (b,), generator=generator)
        x_t = schedule.add_noise(batch["motion"], torch.randn(batch["motion"].shape,
                                                              generator=generator), t)
        use_reference = torch.arange(b) % 2 == 1
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            pred = model(x_t, t, batch["text_emb"], batch["mask"], use_reference,
                         batch["script_emb"], batch["script_mask"], batch["reference"],
                         batch["reference_mask"])
        terms = diffusion_losses(pred.float(), batch["motion"], batch["mask"], mean, std,
                                 LossWeights(), dataset.layout)
        optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        optimizer.step()
        times.append(time.perf_counter() - began)
    return statistics.median(times[1:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", default="build/dataset")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=6)
    args = parser.parse_args()
    dataset = MotionDataset(args.dataset, "train")
    dataset.entries = dataset.entries[:512]
    batches = Batches(dataset, own_take_reference(dataset), max_scripts=16)
    print(f"batch {args.batch_size}, median of {args.steps} steps, torch {torch.__version__}")
    print("| network | threads | precision | s/step | samples/s | vs session 1 |")
    print("|---|---|---|---|---|---|")
    for threads in args.threads:
        torch.set_num_threads(threads)
        baseline = None
        for name, make in VARIANTS.items():
            for bf16 in (False, True):
                if bf16 and name.startswith("session 1"):
                    continue  # its training mixture cannot take bfloat16 branch outputs
                torch.manual_seed(0)
                seconds = step_seconds(make(), batches, args.batch_size, args.steps, bf16)
                baseline = baseline or seconds
                print(f"| {name} | {threads} | {'bf16' if bf16 else 'fp32'} | {seconds:.2f} | "
                      f"{args.batch_size / seconds:.1f} | {baseline / seconds:.2f}x |",
                      flush=True)


if __name__ == "__main__":
    main()
