"""Composed parts on crops of the window against each part over the whole window.

A prompt with several scripts in sequence is denoised once per script at every step
(``runtime.model.span_composition``). Each part's prediction only counts on its own span
and the ease around it, so it is denoised on that crop and ``CONTEXT_FRAMES`` either side
(``AMDPipeline.part_context``, the default since session 8; None: the whole window). This
measures what the crop costs and saves, side by side on the same texts, seeds and fixed
evaluator, raw output:

* seconds per 10-s motion of the compound prompt (three parts), model loaded, median of
  ``--timings`` runs per setting, interleaved so the machine's load falls on all alike;
* the ``complex`` split (the test captions with the most scripts), mean ± 95% interval over
  the repeats: R-Precision, FID, MM-Dist, Diversity, skating, smoothness;
* the compound prompt over ``--seeds`` seeds: waves, walk speed, and the acceleration within
  half an ease of the borders against elsewhere (a seam between crops would raise it).

    python benchmarks/part_context.py [--contexts whole,20,10] [--steps 50] [--repeats 2] \\
        [--texts 64] [--seeds 8] [--timings 5] [--json out.json]
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

from runtime.evaluation.evaluator import load_evaluator  # noqa: E402
from runtime.evaluation.report import Evaluation, EvaluationConfig  # noqa: E402
from runtime.model.sampling import SamplingConfig  # noqa: E402
from runtime.pipeline import AMDPipeline, GenerationRequest  # noqa: E402
from sequence_timing import (COMPOUND, compound_figures, describe,  # noqa: E402
                             evaluation_arguments, table)

WHOLE_WINDOW = "whole"


def _context(label: str) -> int | None:
    return None if label == WHOLE_WINDOW else int(label)


def timings(pipeline: AMDPipeline, labels: list[str], runs: int, steps: int) -> dict:
    """Median seconds per 10-s compound motion for each context, runs interleaved."""
    seconds = {label: [] for label in labels}
    request = GenerationRequest(COMPOUND, seconds=10.0, sampling=SamplingConfig(steps=steps))
    pipeline.generate(request)                                   # warm-up, not counted
    for _ in range(runs):
        for label in labels:
            pipeline.part_context = _context(label)
            began = time.perf_counter()
            pipeline.generate(request)
            seconds[label].append(time.perf_counter() - began)
    return {label: statistics.median(values) for label, values in seconds.items()}


def main(argv: list[str] | None = None) -> int:
    parser = evaluation_arguments(__doc__.split("\n\n")[0])
    parser.add_argument("--contexts", default=f"{WHOLE_WINDOW},20,10",
                        help=f"frames of context per part; {WHOLE_WINDOW!r}: the whole window")
    parser.add_argument("--timings", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    labels = args.contexts.split(",")
    pipeline = AMDPipeline.from_paths(args.checkpoint, args.database)
    speed = timings(pipeline, labels, args.timings, args.steps) if args.timings else {}
    for label, value in speed.items():
        print(f"context {label}: {value:.2f} s per 10-s three-script motion", flush=True)
    run = Evaluation(pipeline, load_evaluator(args.evaluator), args.dataset,
                     EvaluationConfig.quick(repeats=args.repeats, texts=args.texts,
                                            steps=args.steps), progress=False)
    results, prompt = {}, {}
    for label in labels:
        pipeline.part_context = _context(label)
        began = time.perf_counter()
        if args.texts:
            split = run.run_split("complex", methods=("amd",))
            results[f"complex, context {label}"] = {"amd": {"summary": split["amd"]["summary"]}}
        if args.seeds:
            prompt[label] = compound_figures(pipeline, args.seeds, args.steps, True)
            print(f"context {label}: {describe(prompt[label])}", flush=True)
        print(f"context {label}: {time.perf_counter() - began:.0f} s", flush=True)
    if results:
        print(table(results))
    if args.json:
        Path(args.json).write_text(json.dumps({"seconds": speed, "splits": results,
                                               "compound": prompt, "steps": args.steps,
                                               "repeats": args.repeats, "texts": args.texts},
                                              indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
