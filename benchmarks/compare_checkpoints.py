"""Two checkpoints side by side on the same texts, seeds and evaluator (AMD at λ, s); one
checkpoint alone gives its baseline figures.

    python benchmarks/compare_checkpoints.py A [B] [--evaluator assets/evaluator] \
        [--dataset build/dataset] [--database assets/default_database] [--repeats 5] \
        [--texts 64] [--guidance 2.5] [--out build/compare]

Prints R-Precision, FID, MM-Dist, Diversity, Multimodality, the physical figures and
acceleration and jerk as ratios to the real motions of the same texts (mean ± 95% interval
over the repeats), with the real motions' own row on the same texts and each checkpoint's
R-Precision as a share of theirs (R-Precision depends on the texts drawn together, so a
target such as "R@3 at least 0.8x real" is read on the same draws), then the x0
reconstruction error per noise level on the same held-out
test motions, and the pelvis travel speed per prompt; writes ``trajectories.png`` (joint
heights over time for the fixed prompts, both checkpoints beside the real take) and
``comparison.json`` into ``--out``. Everything goes through ``runtime.evaluation.report``'s code
path, so a shipped model is replaced only when the new one is measured better.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.defaults import DEFAULT_DATABASE, DEFAULT_EVALUATOR  # noqa: E402
from runtime.evaluation.report import (Evaluation, EvaluationConfig,  # noqa: E402
                                       figure_cell, trajectory_sampling, x0_table)
from runtime.evaluation.evaluator import load_evaluator  # noqa: E402
from runtime.pipeline import AMDPipeline  # noqa: E402
from runtime.model.sampling_config import SAMPLING_MODES  # noqa: E402
from runtime.evaluation.trajectories import (generate_rows, nearest_real_takes,  # noqa: E402
                                             plot_trajectories, speed_table, travel_speeds)

REAL = "real motions"
KEYS = ("r_precision_top1", "r_precision_top3", "fid", "mm_dist", "diversity",
        "multimodality", "foot_skating", "floating", "acceleration", "acceleration_ratio",
        "jerk_ratio", "limb_pops", "bone_stretch")


def labels_for(checkpoints: list[str]) -> list[str]:
    """Short names for the tables and the plot legend: the folder names, or A/B and the
    paths when those clash."""
    names = [Path(c).name or str(c) for c in checkpoints]
    if len(set(names)) == len(names):
        return names
    return [f"{chr(ord('A') + i)}: {c}" for i, c in enumerate(checkpoints)]


def compare(checkpoints: list[str], evaluator_path: str, dataset: str, database: str | None,
            config: EvaluationConfig, out: Path, split: str = "test") -> dict:
    evaluator = load_evaluator(evaluator_path)
    out.mkdir(parents=True, exist_ok=True)
    labels = labels_for(checkpoints)
    summaries, x0, pipelines, seconds = {}, {}, {}, {}
    for label, checkpoint in zip(labels, checkpoints):
        began = time.perf_counter()
        pipeline = AMDPipeline.from_paths(checkpoint, database or None)
        run = Evaluation(pipeline, evaluator, dataset, config, progress=False)
        if not summaries:   # the same draws for every checkpoint, so measured once
            summaries[REAL] = run.run_split(split, methods=("real",))["real"]["summary"]
        summaries[label] = run.run_split(split, methods=("amd",))["amd"]["summary"]
        x0[label] = run.x0_check("test")
        pipelines[label] = pipeline
        seconds[label] = round(time.perf_counter() - began, 1)
        print(f"{checkpoint}: {seconds[label]:.0f} s", flush=True)
    takes = nearest_real_takes(dataset, config.trajectory_prompts, split="test",
                               max_frames=min(p.window for p in pipelines.values()))
    rows = generate_rows(pipelines, takes, trajectory_sampling(config))
    plot_trajectories(rows, out / "trajectories.png")
    document = {"checkpoints": dict(zip(labels, checkpoints)), "evaluator": evaluator_path,
                "dataset": dataset, "database": database, "split": split,
                "config": {"repeats": config.repeats, "texts": config.drawn_texts,
                           "steps": config.steps, "sampler": config.sampler,
                           "lam": config.lam,
                           "guidance": config.guidance, "seed": config.seed},
                "seconds": seconds, "summary": summaries, "x0_errors": x0,
                "speeds": travel_speeds(rows)}
    (out / "comparison.json").write_text(json.dumps(document, indent=2, default=float))
    document["tables"] = {"figures": figures_table(summaries), "x0": x0_table(x0),
                          "speeds": speed_table(rows), "shares": shares_table(summaries)}
    return document


def shares_table(summaries: dict) -> str:
    """Each checkpoint's mean R@1 and R@3 over the real motions' on the same texts."""
    real = summaries[REAL]
    lines = ["| checkpoint | R@1 ×real | R@3 ×real |", "|---|---|---|"]
    for label, summary in summaries.items():
        if label == REAL:
            continue
        cells = [f"{summary[key]['mean'] / real[key]['mean']:.2f}" if real[key]["mean"] else "–"
                 for key in ("r_precision_top1", "r_precision_top3")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figures_table(summaries: dict) -> str:
    lines = ["| checkpoint | " + " | ".join(KEYS) + " |", "|---" * (len(KEYS) + 1) + "|"]
    for label, summary in summaries.items():
        cells = []
        for key in KEYS:
            figure = summary.get(key)
            cells.append("–" if figure is None else figure_cell(figure))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="+", help="one or more checkpoint folders")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="evaluator folder (default: the shipped assets/evaluator)")
    parser.add_argument("--dataset", default="build/dataset")
    parser.add_argument("--database", default=str(DEFAULT_DATABASE),
                        help="retrieval database folder ('' for none)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--repeats", type=int, default=EvaluationConfig.repeats,
                        help="text draws, each its own texts and seeds (default: %(default)s, "
                             "the report's); the ± is Student's t over them")
    parser.add_argument("--texts", type=int, default=64)
    parser.add_argument("--steps", type=int, default=EvaluationConfig.steps,
                        help="sampler steps (default: %(default)s, the generation's)")
    parser.add_argument("--sampler", default=EvaluationConfig.sampler,
                        choices=list(SAMPLING_MODES),
                        help="ddim, dpm++ or ddpm (default: the default setting's)")
    parser.add_argument("--x0-motions", type=int, default=32)
    parser.add_argument("--guidance", type=float, default=EvaluationConfig.guidance,
                        help="classifier-free guidance scale s (default: the default setting)")
    parser.add_argument("--out", default="build/compare",
                        help="folder for trajectories.png and comparison.json")
    args = parser.parse_args(argv)
    config = EvaluationConfig.quick(repeats=args.repeats, texts=args.texts, steps=args.steps,
                                    sampler=args.sampler, x0_motions=args.x0_motions,
                                    guidance=args.guidance)
    document = compare(args.checkpoints, args.evaluator, args.dataset, args.database, config,
                       Path(args.out), args.split)
    tables = document["tables"]
    print(tables["figures"])
    print("\nR-Precision as a share of the real motions' on the same texts:")
    print(tables["shares"])
    print("\nx0 reconstruction error (normalised features), held-out test motions:")
    print(tables["x0"])
    print("\npelvis travel speed per prompt:")
    print(tables["speeds"])
    print(f"\nwrote {Path(args.out) / 'trajectories.png'} and comparison.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
