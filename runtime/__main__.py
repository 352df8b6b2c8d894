"""Command line: ``python -m runtime COMMAND``. Errors are one line and a non-zero exit.

Commands: build-dataset, build-db, query-db, decompose, benchmark-decompose, train, generate,
inbetween, edit, extend, evaluate, evaluator (train, sanity), export-model, vocabulary, bench.

The only argument parser of the project: every other module takes plain arguments or
config dataclasses, so this file is where an option is named, defaulted and documented.
"""
from __future__ import annotations

import argparse
import json
import sys
from contextlib import contextmanager
from pathlib import Path

from . import defaults
from .defaults import DEFAULT_EVALUATOR
from .model.sampling_config import (SAMPLER_NAMES, SAMPLING_MODES,  # torch-free: a cheap import
                                    SamplingConfig)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SHARED_DATA = ROOT.parent / "shared" / "data"
DEFAULT_DATASET = ROOT / "build" / "dataset"
DEFAULT_DATABASE = ROOT / "build" / "database"
DEFAULT_RUN = ROOT / "build" / "train"
# generate, inbetween, edit and evaluate use the shipped model and database unless told
# otherwise, so a fresh clone runs them with nothing built
DEFAULT_CHECKPOINT = defaults.DEFAULT_CHECKPOINT
SHIPPED_DATABASE = defaults.DEFAULT_DATABASE


def _build_dataset(args) -> int:
    from .data.build import BuildConfig, build_dataset, format_stats
    config = BuildConfig(shared_data=Path(args.data), out_dir=Path(args.out), seed=args.seed,
                         limit_per_source=args.limit, workers=args.workers,
                         take_pack=Path(args.take_pack) if args.take_pack else None)
    stats = build_dataset(config, progress=not args.quiet)
    print(f"dataset in {config.out_dir}")
    print(format_stats(stats))
    return 0


def _pack_takes(args) -> int:
    from .data.build import pack_takes
    summary = pack_takes(Path(args.data), Path(args.out), args.workers, not args.quiet)
    print(f"{summary['takes']} takes, {summary['frames']} frames at 20 fps in {args.out} "
          f"({summary['bytes'] / 1e6:.1f} MB); {len(summary['unreadable'])} unreadable")
    return 0


def _pack_texts(args) -> int:
    from .data.dataset import MotionDataset
    from .model.training import cached_embeddings, conditioning_texts
    from .text.embedding_table import write_embedding_table
    from .text.text_encoder import shared_encoder
    texts: set[str] = set()
    for split in args.splits:
        # Every length and every script: the table serves any crop and any model's
        # script count.
        dataset = MotionDataset(args.dataset, split, min_length=1)
        texts |= set(conditioning_texts(dataset, max_scripts=1_000))
    ordered = sorted(texts)
    size = write_embedding_table(ordered, cached_embeddings(Path(args.dataset), ordered,
                                                            shared_encoder()), Path(args.out))
    print(f"{len(ordered)} texts of {', '.join(args.splits)} in {args.out} ({size / 1e6:.1f} MB)")
    return 0


def run_command(args) -> int:
    """Run ``args.run(args)``; expected failures print ``error: ...`` and return 2."""
    try:
        return args.run(args)
    except (ValueError, OSError, RuntimeError) as error:  # FileNotFoundError is an OSError
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _build_db(args) -> int:
    import time
    from .retrieval.database import MotionDatabase, build_database, size_on_disk
    given = {} if args.max_window is None else {"max_window": args.max_window}
    started = time.perf_counter()
    database = build_database(args.dataset, args.out, max_rows_per_script=args.max_rows,
                              seed=args.seed, progress=not args.quiet, **given)
    build_s = time.perf_counter() - started
    started = time.perf_counter()
    MotionDatabase.load(args.out)
    load_s = time.perf_counter() - started
    print(f"database in {args.out}")
    print(f"rows            {len(database)} (of {database.settings['candidate_rows']} before "
          f"the cap of {args.max_rows} per script)")
    print(f"unique scripts  {database.unique_scripts()}")
    print(f"frames          {len(database.motions)}")
    print(f"spans from      {database.settings['spans']}")
    print(f"size on disk    {size_on_disk(args.out) / 1e6:.2f} MB")
    print(f"build time      {build_s:.1f} s")
    print(f"load time       {load_s * 1000:.1f} ms (target < 1 s)")
    return 0


def _query_db(args) -> int:
    from .retrieval.database import MotionDatabase
    database = MotionDatabase.load(args.database)
    empty = [repr(script) for script in args.scripts if not script.strip()]
    if empty:   # an empty script matched rows by nothing (QA, session 25)
        raise ValueError(f"empty script {', '.join(empty)}: give the actions to look up")
    for script, hits in zip(args.scripts, database.query(args.scripts, k=args.k)):
        print(f'"{script}"')
        for rank, hit in enumerate(hits, 1):
            print(f"  {rank}. {hit.similarity:.3f}  {hit.script!r}  {hit.motion_id} "
                  f"({hit.length} frames)  {hit.caption!r}")
    return 0


def _llm_backend(args):
    """The LLM decomposer when --llm-url is given (the key comes from AMD_LLM_API_KEY, so it
    stays out of shell history), else None: the offline splitter."""
    if not getattr(args, "llm_url", None):
        return None
    import os
    from .text.llm_decompose import LLMConfig, LLMDecomposer
    timeout = {} if getattr(args, "timeout", None) is None else {"timeout": args.timeout}
    return LLMDecomposer(LLMConfig(base_url=args.llm_url, model=args.llm_model,
                                   api_key=os.environ.get("AMD_LLM_API_KEY") or None, **timeout))


def _llm_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--llm-url", default=None,
                        help="OpenAI-compatible base URL for the LLM decomposer (default: offline)")
    parser.add_argument("--llm-model", default="default", help="model name on that server")


def _decompose(args) -> int:
    from .text.decompose import decompose
    scripts = decompose(_prompt(args), backend=_llm_backend(args))
    for i, script in enumerate(scripts, 1):
        print(f"{i}. {script}")
    return 0


def _benchmark(args) -> int:
    from .evaluation.decompose_benchmark import format_benchmark, run_benchmark
    print(format_benchmark(run_benchmark(args.tsv, _llm_backend(args))))
    return 0


def _train(args) -> int:
    from .model.network import AMDConfig
    from .model.losses import LossWeights
    from .model.training import TrainConfig, database_references, train
    model = AMDConfig(latent_dim=args.latent, ff_dim=4 * args.latent, fusion_layers=args.layers,
                      encoder_layers=args.encoder_layers, frames_per_token=args.frames_per_token)
    config = TrainConfig(dataset=args.dataset, out_dir=args.out, model=model, steps=args.steps,
                         batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         device=args.device, max_frames=args.max_frames or model.max_frames,
                         checkpoint_every=args.checkpoint_every, subset=args.subset,
                         bf16=args.bf16, threads=args.threads, warmup_steps=args.warmup,
                         cooldown_steps=args.cooldown, init_from=args.init,
                         loader_workers=args.loader_workers, time_limit=args.time_limit,
                         losses=LossWeights(**{name: value for name, value in (
                             ("velocity", args.velocity_weight),
                             ("foot_contact", args.foot_contact_weight),
                             ("bone_length", args.bone_length_weight)) if value is not None}))
    references = None
    if args.database:
        from .retrieval.database import MotionDatabase
        references = database_references(MotionDatabase.load(args.database))
    result = train(config, references, progress=not args.quiet, resume=not args.fresh)
    if result.losses:
        print(f"trained to step {result.steps} in {result.seconds:.0f} s; "
              f"loss {result.losses[0]:.4f} -> {result.losses[-1]:.4f}")
    print(f"checkpoint in {Path(args.out) / 'model'}")
    return 0


def _prompt(args) -> str:
    """The prompt words; empty only with --no-prompt (and then it must be empty)."""
    prompt = " ".join(args.prompt).strip()
    if getattr(args, "no_prompt", False):
        if prompt:
            raise ValueError("--no-prompt and a prompt contradict each other")
        return ""
    if not prompt:
        raise ValueError("the prompt is empty (--no-prompt generates without one)")
    return prompt


def _load_features(path: str):
    import numpy as np
    source = Path(path)
    if not source.is_file():
        raise FileNotFoundError(f"motion features not found: {source}")
    try:
        return np.load(source)
    except ValueError as error:
        raise ValueError(f"{source} is not a .npy feature file ({error})") from None


def _database_path(args) -> Path | None:
    """--no-references: none; no --database: the shipped one; a named one must exist."""
    if args.no_references:
        if args.database is not None:
            raise ValueError("--database and --no-references contradict each other")
        return None
    database = SHIPPED_DATABASE if args.database is None else Path(args.database)
    if not args.database and args.database is not None:
        raise ValueError("--database needs a folder (--no-references generates without one)")
    if not (database / "database.json").is_file():
        raise FileNotFoundError(f"no retrieval database at {database} (build one with "
                                "`python -m runtime build-db`, or pass --no-references)")
    return database


def _pipeline(args):
    from .pipeline import AMDPipeline
    checkpoint = Path(args.checkpoint)
    if not (checkpoint / "config.json").is_file():
        raise FileNotFoundError(f"no checkpoint at {checkpoint} (train one with "
                                "`python -m runtime train` and pass --checkpoint)")
    database = _database_path(args)
    backend = _llm_backend(args)
    decomposer = None
    if backend is not None:
        from .text.decompose import decompose
        decomposer = lambda text: decompose(text, backend=backend)  # noqa: E731
    return AMDPipeline.from_paths(checkpoint, database, decomposer)


def _request(args, prompt: str):
    from .pipeline import GenerationRequest
    sampling = SamplingConfig(lam=args.lam, guidance=args.guidance, steps=args.steps,
                              mode=args.mode, seed=args.seed)
    timing, seconds = None, args.seconds
    if getattr(args, "timing", None) is not None:
        from .text.timing import parse_timing
        timing = parse_timing(args.timing)
        if seconds is None:   # the motion lasts as long as its timing
            seconds = max(span.end_s for span in timing)
    args.timing_spans = timing
    request = GenerationRequest(prompt=prompt, seconds=6.0 if seconds is None else seconds,
                                sampling=sampling, timing=timing,
                                unconditional=getattr(args, "no_prompt", False),
                                compose_scripts=not getattr(args, "whole_prompt", False))
    if getattr(args, "no_foot_cleanup", False):
        from dataclasses import replace
        request = replace(request, foot_cleanup=None)
    return request


def _write_outputs(result, out: Path, prompt: str, args) -> None:
    import numpy as np
    from .data.motion_bvh import write_motion_bvh
    from .motion.preview import write_preview
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "features.npy", result.features)
    np.save(out / "joints.npy", result.joints)
    write_motion_bvh(out / "motion.bvh", result.joints)
    if not args.no_preview:
        write_preview(out / "preview.gif", result.joints, prompt or "(no prompt)")
    from .retrieval.database import vocabulary_notice
    notice = vocabulary_notice(result.references)
    if notice:
        notice += "; `python -m runtime vocabulary` lists the actions it knows"
    # What ran, so that two files tell their runs apart (the mode was not said, a full
    # DDPM run said "steps": 7 as asked, and an edit left out what it edited: QA, session 25).
    no_prompt = getattr(args, "no_prompt", False)
    edit = {name: getattr(args, key) for name, key in (
        ("source", "motion"), ("start", "start"), ("end", "end"), ("joints", "joints"),
        ("before", "before")) if getattr(args, key, None) is not None}
    if "source" in edit:
        edit["source"] = str(edit["source"])
    summary = {"prompt": prompt, "scripts": result.scripts,
               "lambda": 0.0 if no_prompt else args.lam,     # no prompt: the canonical branch
               "guidance": args.guidance, "sampler": SAMPLER_NAMES[args.mode], "mode": args.mode,
               # full DDPM takes every step of the training schedule, whatever --steps says
               "steps": None if args.mode == "ddpm" else args.steps, "seed": args.seed,
               "edit": edit or None,
               "frames": len(result.features), "reference_branch_rate": result.branch_rate,
               "checkpoint": str(args.checkpoint), "database": _shown_database(args),
               "references": [dict(r.__dict__, close=r.close) for r in result.references],
               "notice": notice, "foot_cleanup": _cleanup_summary(result.foot_cleanup),
               "no_prompt": no_prompt,
               "variation": getattr(args, "variation", None), "timing": _timing_summary(args),
               # Without a timing: each script on its equal share (True) or every frame on
               # the whole prompt (--whole-prompt).
               "compose_scripts": not getattr(args, "whole_prompt", False)}
    (out / "generation.json").write_text(json.dumps(summary, indent=2))
    if result.foot_cleanup is not None:
        info = summary["foot_cleanup"]
        print(f"feet planted: {info['runs']} contact runs, pelvis lowered at most "
              f"{info['max_pelvis_drop_m'] * 100:.1f} cm (--no-foot-cleanup skips this)")
    print("scripts:")
    spans = {span["script"]: span for span in summary["timing"] or []}
    for i, script in enumerate(result.scripts, 1):
        span = spans.get(script)
        print(f"  {i}. {script}" + (f" ({span['start_s']:g}–{span['start_s'] + span['duration_s']:g} s, "
                                    f"frames {span['frames'][0]}–{span['frames'][1]})"
                                    if span else ""))
    if result.references:
        print("references:")
        for r in result.references:
            print(f"  {r.query!r} <- {r.motion_id} {r.script!r} ({r.length} frames, "
                  f"cos {r.similarity:.2f}{'' if r.close else ', not close'})")
    else:
        print("references: none (--no-references)")
    if notice:
        print(f"notice: {notice}")
    print(f"wrote {out}/features.npy, joints.npy, motion.bvh"
          + ("" if args.no_preview else ", preview.gif") + ", generation.json")


def _timing_summary(args) -> list[dict] | None:
    """Each timed script's span in seconds and frames; None: equal shares."""
    from .motion.skeleton import FPS
    from .text.timing import spans_summary
    spans = getattr(args, "timing_spans", None)
    return None if spans is None else spans_summary(spans, FPS)


def _cleanup_summary(report) -> dict | None:
    if report is None:
        return None
    return {"runs": report.runs, "contact_frames": int(report.contacts.any(axis=1).sum()),
            "max_pelvis_drop_m": float(report.pelvis_drop.max()),
            "unreached_m": report.unreached}


def _shown_database(args) -> str | None:
    return None if args.no_references else str(args.database or SHIPPED_DATABASE)


def _export_model(args) -> int:
    from .model.checkpoint import export_checkpoint
    from .model.learning_curve import plot_learning_curves
    export_checkpoint(args.checkpoint, args.out)
    print(f"float16 checkpoint in {args.out}")
    if (Path(args.out) / "loss.csv").is_file():
        print(f"learning curves in {plot_learning_curves(args.out, Path(args.out) / 'learning_curve.png')}")
    return 0


def _vocabulary(args) -> int:
    from .retrieval.database import MotionDatabase
    database = Path(args.database)
    if not (database / "database.json").is_file():
        raise FileNotFoundError(f"no retrieval database at {database}")
    actions = MotionDatabase.load(database).known_actions()
    print(f"{len(actions)} actions in {database} (most examples first):")
    for action in actions:
        print(f"  {action}")
    return 0


@contextmanager
def _progress():
    """``on_step`` for the pipeline, drawing a denoising bar from the first step on, and
    closing it however the block ends: an error raised before sampling (a bad script, a
    missing database) printed its line after an empty bar, on the bar's line (QA, session 25).
    """
    from tqdm import tqdm
    bar = None

    def on_step(step, total, _x0):
        nonlocal bar
        bar = bar or tqdm(total=total, desc="denoising", unit="step")
        bar.total = total
        bar.update(step + 1 - bar.n)
        return True

    try:
        yield on_step
    finally:
        if bar is not None:
            bar.close()


def _generate(args) -> int:
    prompt = _prompt(args)
    request = _request(args, prompt)
    request.validate()
    pipeline = _pipeline(args)
    if args.variations != 1:
        return _variations(args, request, pipeline, prompt)
    with _progress() as on_step:
        result = pipeline.generate(request, on_step=on_step)
    _write_outputs(result, Path(args.out), prompt, args)
    return 0


def _variations(args, request, pipeline, prompt: str) -> int:
    import argparse
    from .model.variations import check_variations
    check_variations(request, args.variations)
    with _progress() as on_step:
        results = pipeline.generate_variations(request, args.variations, on_step=on_step)
    for i, result in enumerate(results, 1):
        print(f"variation {i} of {len(results)}:")
        recorded = argparse.Namespace(**vars(args), variation=i)  # generation.json says which
        _write_outputs(result, Path(args.out) / f"variation_{i}", prompt, recorded)
    return 0


def _edit_command(args, upper_body: bool) -> int:
    prompt = _prompt(args)
    features = _load_features(args.motion)
    joints = None
    if getattr(args, "joints", None):
        from .model.joint_groups import parse_joints
        joints = parse_joints(args.joints)
    pipeline = _pipeline(args)
    from dataclasses import replace
    from .motion.skeleton import FPS
    request = replace(_request(args, prompt), seconds=len(features) / FPS)
    edit = pipeline.edit_upper_body if upper_body else pipeline.inbetween
    with _progress() as on_step:
        if joints is not None:
            result = pipeline.edit_joints(features, args.start, args.end, joints, request,
                                          on_step=on_step)
        else:
            result = edit(features, args.start, args.end, request, on_step=on_step)
    _write_outputs(result, Path(args.out), prompt, args)
    return 0


def _extend(args) -> int:
    from .model.extend import extension_window
    from .motion.skeleton import FPS
    prompt = _prompt(args)
    features = _load_features(args.motion)
    request = _request(args, prompt)
    request.validate()
    pipeline = _pipeline(args)
    extension_window(features, int(round(request.seconds * FPS)), pipeline.window, args.before)
    with _progress() as on_step:
        result = pipeline.extend(features, request, before=args.before, on_step=on_step)
    _write_outputs(result, Path(args.out), prompt, args)
    return 0


def _evaluate(args) -> int:
    from .evaluation.report import EvaluationConfig, evaluate
    from .evaluation.evaluator import load_evaluator
    evaluator_dir = Path(args.evaluator)
    if not (evaluator_dir / "config.json").is_file():
        raise FileNotFoundError(f"no evaluator at {evaluator_dir} (train one with "
                                "`python -m runtime evaluator train`)")
    # --steps given: that many steps of the sampler (--mode); not given: the evaluation
    # mode's own (quick: the generation default, full: 50)
    counts = {name: value for name, value in (("steps", args.steps), ("repeats", args.repeats))
              if value is not None}
    if args.repeats is not None and args.repeats < 2:
        raise ValueError(f"--repeats must be at least 2 (an interval needs two runs), got "
                         f"{args.repeats}")
    pipeline = _pipeline(args)
    config = (EvaluationConfig.full if args.full else EvaluationConfig.quick)(
        seed=args.seed, lam=args.lam, guidance=args.guidance, sampler=args.mode, **counts)
    document = evaluate(pipeline, load_evaluator(evaluator_dir), args.dataset, args.out, config,
                        checkpoint=str(args.checkpoint), evaluator_path=str(evaluator_dir),
                        progress=True)
    print((Path(args.out) / "report.md").read_text())
    print(f"wrote {args.out}/report.md, results.json, lambda_sweep.png "
          f"in {document['wall_seconds']:.0f} s")
    return 0


def _train_evaluator(args) -> int:
    import numpy as np
    from dataclasses import replace
    from .evaluation.evaluator import EvaluatorConfig, train_evaluator
    _set_threads(args)
    defaults = EvaluatorConfig()
    config = replace(defaults, text_hidden=args.text_hidden or defaults.text_hidden,
                     movement_hidden=args.movement_hidden or defaults.movement_hidden,
                     movement_latent=args.movement_hidden or defaults.movement_latent,
                     motion_hidden=args.motion_hidden or defaults.motion_hidden)
    result = train_evaluator(args.dataset, args.out, config, steps=args.steps,
                             batch_size=args.batch_size, seed=args.seed,
                             progress=not args.quiet, lr=args.lr, half=args.fp16)
    tail = result["loss"][-100:]
    final = f", final loss {np.mean(tail):.4f}" if tail else ""
    print(f"evaluator in {args.out} ({result['seconds']:.0f} s{final})")
    return 0


def _evaluator_sanity(args) -> int:
    from .evaluation.evaluator import format_sanity, load_evaluator, sanity_check
    _set_threads(args)
    result = sanity_check(load_evaluator(args.evaluator), args.dataset, args.split,
                          seed=args.seed)
    print(format_sanity(result))
    return 0


def _set_threads(args) -> None:
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)


def _bench(args) -> int:
    from dataclasses import fields
    from .evaluation.bench import BenchConfig, format_bench, run_bench
    given = {f.name: getattr(args, f.name) for f in fields(BenchConfig)
             if getattr(args, f.name, None) is not None}   # unset options keep the defaults
    if args.no_database:
        given["database"] = None
    config = BenchConfig(**given)
    result = run_bench(config)
    print(format_bench(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


def _sampling_arguments(parser: argparse.ArgumentParser, steps_help: str | None = None) -> None:
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT),
                        help="model folder (default: the shipped assets/default_model)")
    parser.add_argument("--database", default=None,
                        help="retrieval database folder (default: the shipped "
                        "assets/default_database)")
    parser.add_argument("--no-references", action="store_true",
                        help="no retrieval database: the reference branch gets no motion")
    default = SamplingConfig()
    parser.add_argument("--lambda", dest="lam", type=float, default=default.lam,
                        help="probability of the reference branch per step (λ; default: "
                             "%(default)s)")
    parser.add_argument("--guidance", type=float, default=default.guidance,
                        help="guidance scale s (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=default.steps,
                        help=steps_help or "denoising steps of the sampler (--mode; default: "
                                           "%(default)s)")
    parser.add_argument("--mode", default=default.mode, choices=list(SAMPLING_MODES),
                        help="sampler: DDIM, DPM-Solver++(2M) or full DDPM (default: "
                             "%(default)s)")
    parser.add_argument("--seed", type=int, default=default.seed,
                        help="noise seed (default: %(default)s)")
    parser.add_argument("--out", default=str(ROOT / "build" / "generated"))
    parser.add_argument("--no-preview", action="store_true")
    parser.add_argument("--no-foot-cleanup", action="store_true",
                        help="keep the model's feet as sampled (default: plant them during "
                        "contacts, runtime.motion.foot_cleanup)")
    _llm_arguments(parser)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m runtime", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    build = commands.add_parser("build-dataset", help="build the training set from mocap")
    build.add_argument("--data", default=str(DEFAULT_SHARED_DATA),
                       help="folder with the mocap archives (default: ../shared/data)")
    build.add_argument("--out", default=str(DEFAULT_DATASET))
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--limit", type=int, default=None,
                       help="use only this many takes per source (a quick look)")
    build.add_argument("--workers", type=int, default=2)
    build.add_argument("--take-pack", default=None,
                       help="build from this take pack (pack-takes) instead of --data")
    build.add_argument("--quiet", action="store_true", help="no progress bars")
    build.set_defaults(run=_build_dataset)

    pack = commands.add_parser("pack-takes", help="every take's 20 fps joints and labels in "
                               "one small file, to build the dataset where the mocap is not")
    pack.add_argument("--data", default=str(DEFAULT_SHARED_DATA),
                      help="folder with the mocap archives (default: ../shared/data)")
    pack.add_argument("--out", required=True, help="the pack file to write")
    pack.add_argument("--workers", type=int, default=2)
    pack.add_argument("--quiet", action="store_true", help="no progress bar")
    pack.set_defaults(run=_pack_takes)

    texts = commands.add_parser("pack-texts", help="the MiniLM embeddings of a dataset's "
                                "captions and scripts in one small file, to train where "
                                "MiniLM is not (AMD_TEXT_TABLE)")
    texts.add_argument("--dataset", default=str(DEFAULT_DATASET))
    texts.add_argument("--splits", nargs="+", default=["train", "val"])
    texts.add_argument("--out", required=True, help="the table file to write")
    texts.set_defaults(run=_pack_texts)

    db = commands.add_parser("build-db", help="build the retrieval database from a dataset's "
                             "training split")
    db.add_argument("--dataset", default=str(DEFAULT_DATASET),
                    help="HumanML3D-layout dataset folder")
    db.add_argument("--out", default=str(DEFAULT_DATABASE), help="database folder to write")
    db.add_argument("--max-rows", type=int, default=16, help="rows kept per script")
    db.add_argument("--max-window", type=int, default=None,
                    help="frames per window (default: HumanML3D's longest motion, 196)")
    db.add_argument("--seed", type=int, default=0)
    db.add_argument("--quiet", action="store_true", help="no progress bar")
    db.set_defaults(run=_build_db)

    query = commands.add_parser("query-db", help="the database's top rows for each script")
    query.add_argument("scripts", nargs="+")
    query.add_argument("--database", default=str(SHIPPED_DATABASE),
                       help="database folder (default: the shipped assets/default_database)")
    query.add_argument("-k", type=int, default=3, help="rows per script")
    query.set_defaults(run=_query_db)

    dec = commands.add_parser("decompose", help="split a prompt into anatomical scripts")
    dec.add_argument("prompt", nargs="+")
    _llm_arguments(dec)
    dec.set_defaults(run=_decompose)

    bench = commands.add_parser("benchmark-decompose", help="decomposition accuracy")
    bench.add_argument("--tsv", default=None, help="examples file (default: "
                       "../shared/data/decomposition-examples.tsv, or $AMD_SHARED/data/...)")
    _llm_arguments(bench)
    bench.add_argument("--timeout", type=float, default=60.0,
                       help="seconds per LLM request (with --llm-url)")
    bench.set_defaults(run=_benchmark)

    tr = commands.add_parser("train", help="train AMD (torchrun for several processes)")
    tr.add_argument("--dataset", default=str(DEFAULT_DATASET))
    tr.add_argument("--database", default=str(DEFAULT_DATABASE) if DEFAULT_DATABASE.is_dir() else None)
    tr.add_argument("--out", default=str(DEFAULT_RUN))
    tr.add_argument("--steps", type=int, default=20000,
                    help="the run's total steps, counting those a --init checkpoint or a "
                         "resumed run has already (default: %(default)s)")
    tr.add_argument("--batch-size", type=int, default=32)
    tr.add_argument("--lr", type=float, default=1e-4)
    tr.add_argument("--warmup", type=int, default=500, help="learning-rate warm-up steps")
    tr.add_argument("--cooldown", type=int, default=0,
                    help="the last N of --steps decay the learning rate linearly to 0")
    tr.add_argument("--latent", type=int, default=256)
    tr.add_argument("--layers", type=int, default=4, help="Fusion Block layers")
    tr.add_argument("--encoder-layers", type=int, default=1, help="E_s and E_l layers each")
    tr.add_argument("--frames-per-token", type=int, default=4)
    tr.add_argument("--velocity-weight", type=float, default=None,
                    help="weight of the joint-velocity loss (default: LossWeights')")
    tr.add_argument("--foot-contact-weight", type=float, default=None,
                    help="weight of the loss on feet that slide while in contact "
                         "(default: LossWeights')")
    tr.add_argument("--bone-length-weight", type=float, default=None,
                    help="weight of the relative bone-length loss (default: LossWeights')")
    tr.add_argument("--subset", type=int, default=0,
                    help="train on the first N motions only (the sanity check)")
    tr.add_argument("--bf16", action="store_true", help="bfloat16 autocast")
    tr.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    tr.add_argument("--init", default=None,
                    help="continue from this checkpoint's weights and step count when --out "
                         "has no training state (e.g. assets/default_model: a fresh clone "
                         "resumes the shipped model's run); its model config is used")
    tr.add_argument("--max-frames", type=int, default=None,
                    help="training crops (default: the model's window)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--device", default="auto")
    tr.add_argument("--checkpoint-every", type=int, default=1000)
    tr.add_argument("--loader-workers", type=int, default=0,
                    help="processes building batches ahead of the step (for a GPU; the run "
                         "is the same with any number)")
    tr.add_argument("--time-limit", type=float, default=0.0,
                    help="stop and save after this many wall seconds (0: no limit)")
    tr.add_argument("--fresh", action="store_true", help="ignore a resumable state in --out")
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(run=_train)

    def no_prompt_argument(parser):
        parser.add_argument("--no-prompt", action="store_true",
                            help="no text at all: the model's unconditional branch "
                                 "(give no prompt)")

    gen = commands.add_parser("generate", help="text to motion")
    gen.add_argument("prompt", nargs="*")
    gen.add_argument("--seconds", type=float, default=None,
                     help="length of the motion (default: the end of --timing, else 6)")
    gen.add_argument("--timing", default=None,
                     help="when each script happens, in seconds: 'walk forward:3,wave:2' "
                     "(consecutive) or 'script@start:duration'; its scripts are the scripts, "
                     "each span is generated from its own script (frames no span covers: "
                     "from the prompt); default: equal shares, each from its own script")
    gen.add_argument("--whole-prompt", action="store_true",
                     help="without --timing: every frame from the whole prompt and all its "
                     "scripts (the paper's conditioning) instead of each script on its share")
    gen.add_argument("--variations", type=int, default=1,
                     help="N candidates in one batched run, in --out/variation_1 … _N")
    no_prompt_argument(gen)
    _sampling_arguments(gen)
    gen.set_defaults(run=_generate)

    for name, upper in (("inbetween", False), ("edit", True)):
        edit = commands.add_parser(name, help=("regenerate the upper body of" if upper else
                                               "in-between") + " a frame range of a motion")
        edit.add_argument("motion", help="features .npy (T, 263), e.g. a generate output")
        edit.add_argument("prompt", nargs="*")
        edit.add_argument("--start", type=int, required=True)
        edit.add_argument("--end", type=int, required=True)
        if upper:
            edit.add_argument("--joints", default=None,
                              help="regenerate these instead of the upper body: groups "
                              "(left_arm, right_arm, arms, head, legs, upper_body, whole_body) "
                              "and/or joint names, comma-separated")
        no_prompt_argument(edit)
        _sampling_arguments(edit)
        edit.set_defaults(run=lambda a, upper=upper: _edit_command(a, upper), seconds=6.0)

    ext = commands.add_parser("extend", help="continue a motion after its last frame (or "
                              "before its first) for --seconds")
    ext.add_argument("motion", help="features .npy (T, 263), e.g. a generate output")
    ext.add_argument("prompt", nargs="*")
    ext.add_argument("--seconds", type=float, default=2.0, help="how much to add")
    ext.add_argument("--before", action="store_true", help="prepend instead of extending")
    no_prompt_argument(ext)
    _sampling_arguments(ext)
    ext.set_defaults(run=_extend)

    ev = commands.add_parser("evaluate", help="the paper's metrics, ablations and λ sweep")
    ev.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                    help="evaluator folder (default: the shipped assets/evaluator)")
    ev.add_argument("--dataset", default=str(DEFAULT_DATASET))
    ev.add_argument("--full", action="store_true", help="the paper's counts (slow)")
    ev.add_argument("--repeats", type=int, default=None,
                    help="text draws per figure (quick 5, full 20); the 95%% interval is "
                         "Student's t over them")
    # (the quick and full counts here are EvaluationConfig's; a test holds them equal)
    _sampling_arguments(ev, steps_help="denoising steps of the sampler (--mode; default: "
                        f"quick mode the generation's {SamplingConfig.steps}, --full 50)")
    ev.set_defaults(run=_evaluate, out=str(ROOT / "build" / "evaluation"), steps=None)

    evaluator = commands.add_parser("evaluator", help="Guo et al.'s text-motion evaluator")
    evaluator_commands = evaluator.add_subparsers(dest="evaluator_command", required=True)
    ev_train = evaluator_commands.add_parser("train", help="train on a dataset's train split")
    ev_train.add_argument("--dataset", required=True, help="HumanML3D-layout dataset folder")
    ev_train.add_argument("--out", required=True, help="evaluator folder to write")
    ev_train.add_argument("--steps", type=int, default=3000)
    ev_train.add_argument("--batch-size", type=int, default=32)
    ev_train.add_argument("--lr", type=float, default=1e-4)
    ev_train.add_argument("--seed", type=int, default=0)
    ev_train.add_argument("--text-hidden", type=int, default=None, help="default 512")
    ev_train.add_argument("--movement-hidden", type=int, default=None,
                          help="movement encoder hidden and latent width, default 512")
    ev_train.add_argument("--motion-hidden", type=int, default=None, help="default 1024")
    ev_train.add_argument("--fp16", action="store_true",
                          help="store the weights as float16 (as assets/evaluator is)")
    ev_train.add_argument("--quiet", action="store_true", help="no progress bar")
    ev_train.set_defaults(run=_train_evaluator)
    sanity = evaluator_commands.add_parser("sanity", help="R-Precision of real pairs vs shuffled")
    sanity.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="evaluator folder (default: the shipped assets/evaluator)")
    sanity.add_argument("--dataset", required=True, help="HumanML3D-layout dataset folder")
    sanity.add_argument("--split", default="test")
    sanity.add_argument("--seed", type=int, default=0)
    sanity.set_defaults(run=_evaluator_sanity)
    for command in (ev_train, sanity):
        command.add_argument("--threads", type=int, default=None,
                             help="torch CPU threads (1 is fastest on a busy machine)")

    exp = commands.add_parser("export-model", help="a checkpoint in float16 with its training "
                                                   "logs and learning curves (what ships)")
    exp.add_argument("checkpoint", help="e.g. build/train/model")
    exp.add_argument("--out", default=str(DEFAULT_CHECKPOINT))
    exp.set_defaults(run=_export_model)

    voc = commands.add_parser("vocabulary", help="the actions the retrieval database holds")
    voc.add_argument("--database", default=str(SHIPPED_DATABASE))
    voc.set_defaults(run=_vocabulary)

    be = commands.add_parser("bench", help="speed: default steps vs full DDPM, FID of both, "
                             "cold start, peak memory")
    be.add_argument("--checkpoint", default=None, help="default: the shipped model")
    be.add_argument("--database", default=None, help="default: the shipped database")
    be.add_argument("--no-database", action="store_true", help="no retrieval")
    be.add_argument("--evaluator", default=None, help="default: the shipped evaluator")
    be.add_argument("--dataset", default=None, help="FID texts (default: build/dataset)")
    be.add_argument("--prompt", default=None)
    be.add_argument("--seconds", type=float, default=None, help="default 10")
    be.add_argument("--steps", type=int, default=None, help="default: the sampler's default")
    be.add_argument("--texts", type=int, default=None, help="FID texts, default 32; 0: no FID")
    be.add_argument("--fid-draws", type=int, default=None,
                    help="FID text sets, each its own texts and seeds: mean ± 95%% interval "
                    "(default 1)")
    be.add_argument("--seed", type=int, default=None)
    be.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    be.add_argument("--repeats", type=int, default=None,
                    help="default generations timed, the median counts (default 3)")
    be.add_argument("--no-cold-start", dest="cold_start", action="store_false", default=None)
    be.add_argument("--json", default=None, help="also write the figures to this file")
    be.set_defaults(run=_bench)

    args = parser.parse_args(argv)
    import warnings
    # Warnings (an LLM that fell back to the offline splitter) read as one line each.
    warnings.formatwarning = lambda message, *_args, **_kw: f"warning: {message}\n"
    return run_command(args)


if __name__ == "__main__":
    sys.exit(main())
