"""The default sampler and step count's trade-off: every figure per setting on the same draws,
and the seconds of one 10-s motion.

Each ``--settings`` entry is ``MODE:STEPS[:ETA]`` (``ddim:40``, ``dpm++:20``, ``ddim:20:1``
for DDIM with its noise share eta; ``runtime.model.schedule`` has the samplers). For each, the shipped model's quick-mode figures at the default
λ and s on ``--repeats`` × ``--texts`` captions of ``--split`` (R-Precision, FID, MM-Dist,
Diversity, Multimodality, foot skating, acceleration and jerk against real, limb pops; the
fixed evaluator, the same texts and seeds for every setting, the real motions' row once), and
the seconds of one 10-s motion of the bench's three-script prompt (model loaded and warm,
median of 3), so the default can be picked from one run's figures. With equal cost per step
the bench's ratio to full DDPM is at most 1000 / steps (≥ 20× is the target).

    python benchmarks/samplers.py [--settings ddim:40,dpm++:20] [--split test] \\
        [--repeats 4] [--texts 64] [--threads 2] [--json out.json]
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
from runtime.evaluation.bench import BenchConfig, timed_generation  # noqa: E402
from runtime.evaluation.evaluator import load_evaluator  # noqa: E402
from runtime.evaluation.report import Evaluation, EvaluationConfig  # noqa: E402
from runtime.model.sampling import SamplingConfig  # noqa: E402
from runtime.pipeline import AMDPipeline, GenerationRequest  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_checkpoints import REAL, figures_table, shares_table  # noqa: E402


def parse_settings(text: str) -> list[tuple[str, int, float]]:
    """``"ddim:40,dpm++:20,ddim:20:1"`` -> [("ddim", 40, 0.0), ("dpm++", 20, 0.0),
    ("ddim", 20, 1.0)]: MODE:STEPS[:ETA] (ETA, DDIM's noise share, defaults to 0; DDIM's
    alone), each checked."""
    settings = []
    for item in text.split(","):
        mode, _, rest = item.strip().partition(":")
        steps, _, eta = rest.partition(":")
        try:
            eta = float(eta) if eta else SamplingConfig.eta
        except ValueError:
            eta = None
        if not steps.isdigit() or eta is None or (eta and mode != "ddim"):
            raise SystemExit(f"a setting is MODE:STEPS[:ETA] (ddim:40, dpm++:20, ddim:20:1), "
                             f"got {item!r}")
        try:
            SamplingConfig(mode=mode, steps=int(steps), eta=eta).validate()
        except ValueError as error:
            raise SystemExit(f"setting {item!r}: {error}") from None
        settings.append((mode, int(steps), eta))
    return settings


def setting_label(mode: str, steps: int, eta: float) -> str:
    """The table's row name: "ddim 40", or "ddim 20 η 1" where DDIM adds noise."""
    return f"{mode} {steps}" + (f" η {eta:g}" if eta else "")


def seconds_per_motion(pipeline: AMDPipeline, sampling: SamplingConfig, runs: int = 3) -> float:
    request = GenerationRequest(BenchConfig.prompt, seconds=BenchConfig.seconds,
                                sampling=sampling)
    pipeline.generate(request)                                   # warm-up, not counted
    return statistics.median(timed_generation(pipeline, request)["total"] for _ in range(runs))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    parser.add_argument("--database", default=str(DEFAULT_DATABASE),
                        help="retrieval database folder ('' for none)")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    parser.add_argument("--dataset", default="build/dataset")
    parser.add_argument("--settings", default="ddim:40,dpm++:20")
    parser.add_argument("--split", default="test")
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--texts", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    settings = parse_settings(args.settings)
    torch.set_num_threads(args.threads)
    pipeline = AMDPipeline.from_paths(args.checkpoint, args.database or None)
    evaluator = load_evaluator(args.evaluator)
    summaries, seconds = {}, {}
    for mode, steps, eta in settings:
        label = setting_label(mode, steps, eta)
        config = EvaluationConfig.quick(repeats=args.repeats, texts=args.texts, steps=steps,
                                        sampler=mode, eta=eta)
        run = Evaluation(pipeline, evaluator, args.dataset, config, progress=False)
        if not summaries:   # the same draws for every setting: the real row once
            summaries[REAL] = run.run_split(args.split, methods=("real",))["real"]["summary"]
        began = time.perf_counter()
        summaries[label] = run.run_split(args.split, methods=("amd",))["amd"]["summary"]
        seconds[label] = seconds_per_motion(pipeline, SamplingConfig(mode=mode, steps=steps,
                                                                     eta=eta))
        print(f"{label}: measured in {time.perf_counter() - began:.0f} s, "
              f"{seconds[label]:.2f} s per 10-s motion", flush=True)
    print(f"\n{args.split} split, {args.repeats} × {args.texts} texts:")
    print(figures_table(summaries))
    print("\nR-Precision as a share of the real motions' on the same texts:")
    print(shares_table(summaries))
    print("\n| setting | s per 10-s motion |\n|---|---|")
    for label, value in seconds.items():
        print(f"| {label} | {value:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"split": args.split, "repeats": args.repeats, "texts": args.texts,
             "summary": summaries, "seconds": seconds}, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
