"""Two checkpoints side by side on the same texts, seeds and evaluator (AMD at λ, s).

    python benchmarks/compare_checkpoints.py A B --evaluator build/evaluator \
        [--dataset build/dataset] [--database assets/default_database] [--repeats 2] [--texts 64]

Prints R-Precision, FID, MM-Dist, Diversity, Multimodality and the physical figures for
each (mean ± 95% interval over the repeats), using ``runtime.evaluation``'s code path,
so a shipped model is replaced only when the new one is measured better.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.evaluation import Evaluation, EvaluationConfig  # noqa: E402
from runtime.evaluator import load_evaluator  # noqa: E402
from runtime.pipeline import AMDPipeline  # noqa: E402

KEYS = ("r_precision_top1", "r_precision_top3", "fid", "mm_dist", "diversity",
        "multimodality", "foot_skating", "floating")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs=2)
    parser.add_argument("--evaluator", required=True)
    parser.add_argument("--dataset", default="build/dataset")
    parser.add_argument("--database", default="assets/default_database")
    parser.add_argument("--split", default="test")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--texts", type=int, default=64)
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args()
    evaluator = load_evaluator(args.evaluator)
    config = EvaluationConfig.quick(repeats=args.repeats, texts=args.texts, steps=args.steps)
    rows = {}
    for checkpoint in args.checkpoints:
        began = time.perf_counter()
        pipeline = AMDPipeline.from_paths(checkpoint, args.database)
        result = Evaluation(pipeline, evaluator, args.dataset, config, progress=False)
        summary = result.run_split(args.split, methods=("amd",))["amd"]["summary"]
        rows[checkpoint] = summary
        print(f"{checkpoint}: {time.perf_counter() - began:.0f} s", flush=True)
    print("| checkpoint | " + " | ".join(KEYS) + " |")
    print("|---" * (len(KEYS) + 1) + "|")
    for checkpoint, summary in rows.items():
        cells = []
        for key in KEYS:
            figure = summary.get(key)
            cells.append("–" if figure is None else f"{figure['mean']:.3f} ± {figure['ci95']:.3f}")
        print(f"| {checkpoint} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
