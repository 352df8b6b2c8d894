"""Scripts in sequence on their own shares (the default) against the paper's conditioning.

AMD as the paper has it conditions every frame on the whole caption, all its scripts and
their references laid out in order (``compose_scripts=False``, the ``amd_whole`` method).
The pipeline's default gives each of several scripts its equal share instead, as an
equal-share timing does (``runtime.model.span_composition``). This measures both on the
same texts, seeds and evaluator, mean ± 95% interval over the repeats, raw output:

* per split (default: ``complex``, the test captions with the most scripts, and ``test``):
  R-Precision, FID, MM-Dist, Diversity, skating and smoothness (``Evaluation.run_split``
  with the ``amd`` and ``amd_whole`` methods; captions with one script come out the same);
* the compound prompt "a person walks forward, waves with the right hand and then bows"
  over ``--seeds`` seeds: in how many the right wrist rises above the head (1.4 m, the
  wave) and the pelvis's speed over the first third (the walk).

    python benchmarks/sequence_timing.py [--steps 50] [--repeats 2] [--texts 64] \
        [--seeds 8] [--splits complex,test] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.defaults import DEFAULT_CHECKPOINT, DEFAULT_DATABASE, DEFAULT_EVALUATOR  # noqa: E402
from runtime.evaluation.bench import BENCH_PROMPT  # noqa: E402
from runtime.evaluation.evaluator import load_evaluator  # noqa: E402
from runtime.evaluation.report import WHOLE, Evaluation, EvaluationConfig  # noqa: E402
from runtime.model.sampling import SamplingConfig  # noqa: E402
from runtime.model.span_composition import EASE_FRAMES  # noqa: E402
from runtime.motion.skeleton import FPS, HUMANML3D  # noqa: E402
from runtime.pipeline import AMDPipeline, GenerationRequest  # noqa: E402

KEYS = ("r_precision_top1", "r_precision_top3", "fid", "mm_dist", "diversity",
        "foot_skating", "acceleration_ratio", "jerk_ratio")
COMPOUND = BENCH_PROMPT     # the bench's three-script prompt: walk, wave, bow
WAVE_HEIGHT = 1.4     # metres: the right wrist above the head
R_WRIST, PELVIS = HUMANML3D.index("r_wrist"), HUMANML3D.index("pelvis")


def compound_figures(pipeline: AMDPipeline, seeds: int, steps: int, compose_scripts: bool,
                     seconds: float = 9.0) -> dict:
    """The compound prompt over ``seeds`` seeds: in how many the wrist rose above the head,
    the walk's speed over the first third, and the mean joint acceleration (m/frame²) within
    half an ease of the two borders against everywhere else (a seam shows as a ratio > 1)."""
    waved, speeds, seam = [], [], []
    for seed in range(seeds):
        request = GenerationRequest(COMPOUND, seconds=seconds, foot_cleanup=None,
                                    sampling=SamplingConfig(steps=steps, seed=seed),
                                    compose_scripts=compose_scripts)
        joints = pipeline.generate(request).joints                              # (T, 22, 3)
        waved.append(bool(joints[:, R_WRIST, 1].max() > WAVE_HEIGHT))
        third = len(joints) // 3
        path = joints[:third, PELVIS][:, [0, 2]]
        speeds.append(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
                            / (third - 1) * FPS))
        accel = np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1).mean(1)
        near = np.zeros(len(accel), bool)                                       # (T - 2,)
        for border in (third, 2 * third):
            near[max(0, border - 1 - EASE_FRAMES // 2):border - 1 + EASE_FRAMES // 2] = True
        seam.append(float(accel[near].mean() / accel[~near].mean()))
    return {"waved": int(sum(waved)), "seeds": seeds, "walk_speed": float(np.mean(speeds)),
            "seam_acceleration": float(np.mean(seam))}


def compound(pipeline: AMDPipeline, seeds: int, steps: int) -> dict:
    """The compound prompt on equal shares and on the whole prompt."""
    return {label: compound_figures(pipeline, seeds, steps, label != WHOLE)
            for label in ("amd", WHOLE)}


def describe(figures: dict) -> str:
    return (f"waves in {figures['waved']}/{figures['seeds']} seeds, walks at "
            f"{figures['walk_speed']:.2f} m/s over the first third, acceleration at the "
            f"borders {figures['seam_acceleration']:.2f}x elsewhere")


def table(results: dict) -> str:
    lines = ["| split | method | " + " | ".join(KEYS) + " |", "|---" * (len(KEYS) + 2) + "|"]
    for split, methods in results.items():
        for method, result in methods.items():
            cells = [f"{result['summary'][k]['mean']:.3f} ± {result['summary'][k]['ci95']:.3f}"
                     for k in KEYS]
            lines.append(f"| {split} | {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def evaluation_arguments(description: str) -> argparse.ArgumentParser:
    """The model, data and evaluation-size flags these composition benchmarks share."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    parser.add_argument("--database", default=str(DEFAULT_DATABASE))
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR))
    parser.add_argument("--dataset", default="build/dataset")
    parser.add_argument("--steps", type=int, default=SamplingConfig.steps)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--texts", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--json", default=None)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = evaluation_arguments(__doc__.split("\n\n")[0])
    parser.add_argument("--splits", default="complex,test")
    args = parser.parse_args(argv)
    pipeline = AMDPipeline.from_paths(args.checkpoint, args.database)
    config = EvaluationConfig.quick(repeats=args.repeats, texts=args.texts, steps=args.steps)
    run = Evaluation(pipeline, load_evaluator(args.evaluator), args.dataset, config,
                     progress=False)
    began = time.perf_counter()
    results = {}
    for split in args.splits.split(","):
        split_results = run.run_split(split, methods=("amd", WHOLE))
        results[split] = {m: {"summary": r["summary"]} for m, r in split_results.items()}
        print(f"{split}: {time.perf_counter() - began:.0f} s", flush=True)
    print(table(results))
    prompt = compound(pipeline, args.seeds, args.steps) if args.seeds else {}
    for label, figures in prompt.items():
        print(f"{COMPOUND!r}, {label}: {describe(figures)}")
    if args.json:
        Path(args.json).write_text(json.dumps({"splits": results, "compound": prompt,
                                               "steps": args.steps, "repeats": args.repeats,
                                               "texts": args.texts}, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
