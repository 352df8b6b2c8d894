"""``python -m runtime bench``: what generation costs, side by side in one run (issue 10, item 6).

* a motion of ``seconds`` (10 s by default) at the default settings with the model loaded,
  timed by part: decomposition, retrieval, text encoding, sampling (and the rest: joint
  recovery, normalising);
* the same request with full DDPM (every training step: 1000), and the ratio of the two;
* FID at the default step count and at full DDPM on a small fixed text set of the test
  split, with the fixed evaluator (``assets/evaluator``), against the real motions of the
  same texts; with ``fid_draws`` > 1, on that many text sets (mean ± 95% interval, and the
  default's change against DDPM paired draw by draw: one set of 32 texts is mostly noise);
* cold start: a fresh Python process importing the runtime and loading the pipeline and
  the text encoder (what has to happen before a first generation can start);
* peak memory: resident set size of this process after the default generation and at
  the end, and of the cold-start process.

The parts are timed by wrapping the pipeline's own callables for the duration of one
generation (``_timed_parts``), so the pipeline carries no timing code. Each part's time
is exclusive: text encoding done inside retrieval counts as text encoding. The text
encoder's cache is emptied before each timed generation, as for a new prompt. Timings are
printed, never asserted; targets on 2 cores are in the README.
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..defaults import DEFAULT_CHECKPOINT, DEFAULT_DATABASE, DEFAULT_EVALUATOR

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("decomposition", "retrieval", "text encoding", "sampling", "other")
BENCH_PROMPT = "a person walks forward, waves with the right hand and then bows"


@dataclass(frozen=True)
class BenchConfig:
    checkpoint: str = str(DEFAULT_CHECKPOINT)
    database: str | None = str(DEFAULT_DATABASE)    # None: no retrieval (NTDS)
    evaluator: str = str(DEFAULT_EVALUATOR)
    dataset: str = str(ROOT / "build" / "dataset")
    prompt: str = BENCH_PROMPT
    seconds: float = 10.0
    steps: int | None = None        # default step count; None: SamplingConfig's default
    texts: int = 32                 # FID text set (test split); 0 skips FID
    fid_draws: int = 1              # FID text sets, each its own texts and seeds
    split: str = "test"
    seed: int = 0
    cold_start: bool = True
    repeats: int = 3                # default generations timed; the median's row is printed
    threads: int | None = None      # torch CPU threads; None: torch's default (one per core)


class _PartTimer:
    """Exclusive wall time per part: a call's time minus that of the timed calls inside it."""

    def __init__(self):
        self.seconds = {part: 0.0 for part in PARTS}
        self._inner: list[float] = []

    def wrap(self, part: str, function):
        def timed(*args, **kwargs):
            began = time.perf_counter()
            self._inner.append(0.0)
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - began
                self.seconds[part] += elapsed - self._inner.pop()
                if self._inner:
                    self._inner[-1] += elapsed
        return timed


@contextmanager
def _timed_parts(pipeline, timer: _PartTimer):
    from .. import pipeline as pipeline_module
    from ..text.text_encoder import shared_encoder
    targets = [(pipeline, "scripts_for", "decomposition"),
               (shared_encoder(), "encode", "text encoding"),
               (pipeline_module, "sample", "sampling")]
    if pipeline.database is not None:   # whole-prompt layout and per-span layout
        targets += [(pipeline.database, "reference_motion", "retrieval"),
                    (pipeline.database, "reference_layout", "retrieval")]
    saved = [(owner, name, getattr(owner, name), name in vars(owner))
             for owner, name, _ in targets]
    for owner, name, part in targets:
        setattr(owner, name, timer.wrap(part, getattr(owner, name)))
    try:
        yield timer
    finally:
        for owner, name, original, own in saved:
            if own:
                setattr(owner, name, original)
            else:
                delattr(owner, name)        # an instance attribute hid the class's method


def _peak_rss_mb() -> float:
    """This process's peak resident set size, MB: /proc's VmHWM where there is one (Linux),
    else getrusage. (getrusage's ru_maxrss survives fork and exec, so a child started from a
    big process would report its parent's peak.)"""
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0                    # kB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux units: KiB


def timed_generation(pipeline, request) -> dict:
    """One generation with the text cache emptied: seconds per part and in total."""
    from ..text.text_encoder import shared_encoder
    shared_encoder().clear_cache()
    timer = _PartTimer()
    with _timed_parts(pipeline, timer):
        began = time.perf_counter()
        result = pipeline.generate(request)
        total = time.perf_counter() - began
    parts = dict(timer.seconds)
    parts["other"] = max(0.0, total - sum(parts.values()))
    return {"parts": parts, "total": total, "frames": len(result.features),
            "steps": request.sampling.steps if request.sampling.mode != "ddpm"
            else pipeline.checkpoint.schedule.num_train_timesteps,
            "mode": request.sampling.mode, "sampler": request.sampling.sampler_name}


def fid_by_steps(pipeline, evaluator, dataset: str, samplings: dict, *, texts: int,
                 split: str = "test", seed: int = 0, draws: int = 1) -> dict:
    """FID of generations against the real motions of the same ``texts`` captions of
    ``split``, one figure per labelled SamplingConfig, over ``draws`` draws (draw d: texts
    and sampling seed from ``seed + d``), every label on each draw's texts and seeds.

    Each label's ``fid`` is the mean over the draws, ``interval`` its 95% half-width and
    ``fids`` the draws'; ``change`` is each label's FID relative to the first label's, per
    draw (paired: both figures of a draw share its texts), mean and half-width."""
    from . import metrics
    from ..data.dataset import MotionDataset
    from ..motion.skeleton import FPS
    from ..pipeline import GenerationRequest
    if draws < 1:
        raise ValueError(f"draws must be at least 1, got {draws}")
    data = MotionDataset(dataset, split, normalize=False, max_length=pipeline.window)
    if len(data) < 2:
        raise ValueError(f"the {split} split of {dataset} has fewer than 2 captions")
    fids = {label: [] for label in samplings}
    seconds = dict.fromkeys(samplings, 0.0)
    for draw in range(draws):
        index = np.random.default_rng(seed + draw).choice(len(data), size=min(texts, len(data)),
                                                          replace=False)
        records = [data.entries[i][2] for i in index]
        real = [data.entries[i][1][:pipeline.window] for i in index]
        real_emb = evaluator.embed_motions(real)
        for label, sampling in samplings.items():
            began = time.perf_counter()
            drawn = replace(sampling, seed=sampling.seed + draw)
            requests = [GenerationRequest(r.caption, seconds=len(m) / FPS, sampling=drawn)
                        for r, m in zip(records, real)]
            generated = [g.features for g in pipeline.generate_batch(requests)]
            fids[label].append(metrics.fid(real_emb, evaluator.embed_motions(generated)))
            seconds[label] += time.perf_counter() - began
    out = {"texts": len(records), "split": split, "draws": draws}
    first = np.asarray(fids[next(iter(samplings))])                    # (draws,)
    for label, values in fids.items():
        mean, half = metrics.confidence_interval(values)
        change = np.asarray(values) / first - 1.0                        # (draws,)
        change_mean, change_half = metrics.confidence_interval(change)
        out[label] = {"fid": mean, "interval": half, "fids": values, "seconds": seconds[label],
                      "change": change_mean, "change_interval": change_half}
    return out


_COLD_START = """
import json, time
began = time.perf_counter()
from runtime.evaluation.bench import _peak_rss_mb
from runtime.pipeline import AMDPipeline
from runtime.text.text_encoder import shared_encoder
imported = time.perf_counter()
pipeline = AMDPipeline.from_paths({checkpoint!r}, {database!r})
loaded = time.perf_counter()
shared_encoder().encode(["warm up"])
ready = time.perf_counter()
print("COLD " + json.dumps({{"import": imported - began, "pipeline": loaded - imported,
                            "text_encoder": ready - loaded, "peak_rss_mb": _peak_rss_mb()}}))
"""


def cold_start(checkpoint: str, database: str | None) -> dict:
    """A fresh interpreter: import, load the pipeline, load the text encoder; wall seconds
    of the whole process (interpreter start included) and of each part."""
    code = _COLD_START.format(checkpoint=str(checkpoint), database=database)
    began = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True)
    wall = time.perf_counter() - began
    lines = [l for l in done.stdout.splitlines() if l.startswith("COLD ")]
    if done.returncode != 0 or not lines:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"the cold-start process failed: {tail}")
    return {"wall": wall, **json.loads(lines[-1][5:])}


def run_bench(config: BenchConfig, progress=print) -> dict:
    import torch

    from ..pipeline import AMDPipeline, GenerationRequest
    from ..model.sampling import SamplingConfig
    from ..text.text_encoder import shared_encoder
    steps = config.steps or SamplingConfig().steps
    if config.threads:
        torch.set_num_threads(config.threads)
    began = time.perf_counter()
    pipeline = AMDPipeline.from_paths(config.checkpoint, config.database or None)
    load_seconds = time.perf_counter() - began
    default = SamplingConfig(steps=steps, seed=config.seed)
    ddpm = replace(default, mode="ddpm")
    # Warm-up (the same request once): MiniLM and torch's kernels are loaded for the shapes
    # both branches run (each composed part's crop is its own shape; a 2-step warm-up may
    # not draw both branches, and then measured 1.06 s against 0.84-0.94 s warm), as they
    # are for an animator's second generation; the text cache is emptied before timing.
    shared_encoder().encode(["warm up"])
    request = GenerationRequest(config.prompt, seconds=config.seconds, sampling=default)
    pipeline.generate(request)
    progress(f"[bench] {config.seconds:g}-s motion, {steps} {default.sampler_name} steps")
    # The median of a few: this shared machine's speed drifts by half between minutes
    # (1.38 s and 0.91 s for the same generation in two runs of session 7).
    repeats = [timed_generation(pipeline, request) for _ in range(max(1, config.repeats))]
    runs = {"default": sorted(repeats, key=lambda run: run["total"])[len(repeats) // 2]}
    runs["default"]["repeats"] = [run["total"] for run in repeats]
    rss_after_default = _peak_rss_mb()
    progress(f"[bench] the same with full DDPM "
             f"({pipeline.checkpoint.schedule.num_train_timesteps} steps)")
    runs["ddpm"] = timed_generation(pipeline, replace(request, sampling=ddpm))
    result = {"config": asdict(config), "steps": steps, "threads": torch.get_num_threads(),
              "torch": torch.__version__, "load_seconds": load_seconds, "runs": runs,
              "ratio": runs["ddpm"]["total"] / runs["default"]["total"],
              "peak_rss_mb": {"after_default": rss_after_default}}
    if config.texts:
        from .evaluator import load_evaluator
        progress(f"[bench] FID on {config.fid_draws} × {config.texts} {config.split} texts "
                 f"at {steps} {default.sampler_name} steps and full DDPM")
        # DDPM first: each draw's change is the default's FID relative to full DDPM's.
        result["fid"] = fid_by_steps(pipeline, load_evaluator(config.evaluator), config.dataset,
                                     {"ddpm": ddpm, "default": default}, texts=config.texts,
                                     split=config.split, seed=config.seed,
                                     draws=config.fid_draws)
    if config.cold_start:
        progress("[bench] cold start in a fresh process")
        result["cold_start"] = cold_start(config.checkpoint, config.database or None)
    result["peak_rss_mb"]["end"] = _peak_rss_mb()
    return result


def format_bench(result: dict) -> str:
    runs, config = result["runs"], result["config"]
    d, p = runs["default"], runs["ddpm"]
    heads = (f"default ({d['steps']} {d['mode']})", f"full DDPM ({p['steps']})")
    row = "{:<28}{:>18}{:>18}"
    lines = [f"checkpoint {config['checkpoint']}, database {config['database']}, "
             f"{result['threads']} torch threads, torch {result['torch']}",
             f"{config['seconds']:g}-s motion ({d['frames']} frames), prompt {config['prompt']!r}, "
             f"model loaded in {result['load_seconds']:.2f} s", "",
             row.format("part", *heads)]
    for part in PARTS:
        lines.append(row.format(part, f"{d['parts'][part]:.3f} s", f"{p['parts'][part]:.3f} s"))
    lines.append(row.format("total", f"{d['total']:.3f} s", f"{p['total']:.3f} s"))
    if len(d.get("repeats", [])) > 1:
        lines.append(f"  (default: the median of {len(d['repeats'])} runs, "
                     + ", ".join(f"{t:.3f}" for t in d["repeats"]) + " s)")
    lines.append(f"ratio (full DDPM / default): {result['ratio']:.1f}×")
    if "fid" in result:
        f = result["fid"]
        if f["draws"] == 1:
            cells = [f"{f[k]['fid']:.3f}" for k in ("default", "ddpm")]
            change = f"{f['default']['change']:+.1%}"
            title = f"FID ({f['texts']} {f['split']} texts)"
        else:
            cells = [f"{f[k]['fid']:.3f} ± {f[k]['interval']:.3f}" for k in ("default", "ddpm")]
            change = f"{f['default']['change']:+.1%} ± {f['default']['change_interval']:.1%}"
            title = f"FID ({f['draws']} × {f['texts']} {f['split']} texts)"
        lines.append(row.format(title, *cells) + f"   default vs DDPM: {change}")
        if f["draws"] > 1:
            lines.append("  (per draw: default " + ", ".join(f"{v:.3f}" for v in f["default"]["fids"])
                         + "; DDPM " + ", ".join(f"{v:.3f}" for v in f["ddpm"]["fids"])
                         + "; the change is paired, draw by draw)")
        lines.append(row.format("  (generating them)", f"{f['default']['seconds']:.1f} s",
                                f"{f['ddpm']['seconds']:.1f} s"))
    if "cold_start" in result:
        c = result["cold_start"]
        lines.append(f"cold start: {c['wall']:.2f} s wall (interpreter + import "
                     f"{c['wall'] - c['pipeline'] - c['text_encoder']:.2f} s, of which import "
                     f"{c['import']:.2f} s; pipeline {c['pipeline']:.2f} s; text encoder "
                     f"{c['text_encoder']:.2f} s), peak RSS {c['peak_rss_mb']:.0f} MB")
    rss = result["peak_rss_mb"]
    lines.append(f"peak memory (RSS): {rss['after_default']:.0f} MB after the default "
                 f"generation, {rss['end']:.0f} MB at the end")
    return "\n".join(lines)
