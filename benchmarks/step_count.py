"""The default DDIM step count's trade-off: FID and seconds per 10-s motion per step count.

For each ``--steps`` count, FID of the shipped model's generations against the real motions
of the same ``--texts`` test captions (``bench.fid_by_steps``: fixed evaluator, default λ and
s, scripts on their shares), over ``--draws`` draws of texts and seeds, and the seconds of one
10-s motion of the bench's three-script prompt (model loaded and warm, median of 3), so the
default can be picked from one run's figures. Full DDPM's seconds set the ratio the bench
reports (≥ 20× is the target): with equal cost per step it is at most 1000 / steps.

    python benchmarks/step_count.py [--steps 30,40,50] [--draws 4] [--texts 64] \\
        [--threads 2] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.defaults import DEFAULT_CHECKPOINT, DEFAULT_DATABASE, DEFAULT_EVALUATOR  # noqa: E402
from runtime.evaluation.bench import BenchConfig, fid_by_steps  # noqa: E402
from runtime.evaluation.evaluator import load_evaluator  # noqa: E402
from runtime.evaluation.metrics import confidence_interval  # noqa: E402
from runtime.model.sampling import SamplingConfig  # noqa: E402
from runtime.pipeline import AMDPipeline, GenerationRequest  # noqa: E402


def seconds_per_motion(pipeline: AMDPipeline, steps: int, runs: int = 3) -> float:
    request = GenerationRequest(BenchConfig.prompt, seconds=BenchConfig.seconds,
                                sampling=SamplingConfig(steps=steps))
    pipeline.generate(request)                                   # warm-up, not counted
    times = []
    for _ in range(runs):
        began = time.perf_counter()
        pipeline.generate(request)
        times.append(time.perf_counter() - began)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    parser.add_argument("--database", default=str(DEFAULT_DATABASE))
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    parser.add_argument("--dataset", default="build/dataset")
    parser.add_argument("--steps", default="30,40,50")
    parser.add_argument("--draws", type=int, default=4)
    parser.add_argument("--texts", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    counts = [int(n) for n in args.steps.split(",")]
    pipeline = AMDPipeline.from_paths(args.checkpoint, args.database)
    evaluator = load_evaluator(args.evaluator)
    fids = {n: [] for n in counts}
    for draw in range(args.draws):
        figures = fid_by_steps(pipeline, evaluator, args.dataset,
                               {n: SamplingConfig(steps=n, seed=draw) for n in counts},
                               texts=args.texts, seed=draw)
        for n in counts:
            fids[n].append(figures[n]["fid"])
        print(f"draw {draw}: " + ", ".join(f"{n} steps FID {figures[n]['fid']:.2f}"
                                            for n in counts), flush=True)
    seconds = {n: seconds_per_motion(pipeline, n) for n in counts}
    rows = {}
    print("| DDIM steps | FID (mean ± 95% interval over draws) | per draw | s per 10-s motion |")
    print("|---|---|---|---|")
    for n in counts:
        mean, interval = confidence_interval(fids[n])
        rows[n] = {"fid": fids[n], "mean": mean, "ci95": interval, "seconds": seconds[n]}
        print(f"| {n} | {mean:.2f} ± {interval:.2f} | "
              + " / ".join(f"{v:.2f}" for v in fids[n]) + f" | {seconds[n]:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"texts": args.texts, "draws": args.draws,
                                               "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
