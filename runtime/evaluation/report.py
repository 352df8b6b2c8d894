"""The evaluation report: the paper's metrics for AMD, its ablations and baselines.

``evaluate`` runs, on each split (``test`` and ``complex``): real motions; AMD at the
default λ and s; λ = 0 (the canonical branch alone, an MDM-like baseline) and λ = 1; NTD
(no decomposition: the prompt is its own single script); NTDS (no reference motions); a
retrieval-only baseline (the database motion whose caption is nearest the prompt, no
diffusion). Every figure is repeated ``repeats`` times over freshly drawn texts and
reported as mean ± the 95% interval (Student's t over the repeats, ``metrics.confidence_interval``;
wider than the field's 1.96 σ/√n at the few repeats of quick mode). Then a λ sweep
from 0 to 1 with FID and Multimodality, drawn like the paper's trade-off figure.

Beside the paper's figures, the measures that see what an animator sees (issue 10): mean
joint acceleration (cm/frame²) and its and jerk's ratios to the real motions of the same
texts; the x0 reconstruction error per noise level on a fixed set of held-out real motions
(``runtime.model.denoising_check``); and joint heights over time for a fixed set of prompts beside
real takes of the same actions, with each motion's travel speed (``runtime.evaluation.trajectories``).

Quick and full mode share this code path; they differ only in counts (``EvaluationConfig``).
Outputs in ``out_dir``: ``report.md`` (the tables, machine, settings, checkpoint, wall time),
``results.json`` (every figure of every repeat), ``lambda_sweep.png``, ``trajectories.png``.
"""
from __future__ import annotations

import copy
import json
import platform
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from . import metrics
from ..data.dataset import MotionDataset
from ..motion.foot_cleanup import bone_length_change, clean_motion, foot_acceleration
from ..model.denoising_check import CHECK_TIMESTEPS
from .held_out import branch_errors, held_out_batch
from ..motion.skeleton import FPS
from ..pipeline import AMDPipeline, GenerationRequest
from ..model.sampling import SamplingConfig
from ..model.sampling_config import SAMPLER_NAMES
from .trajectories import (TRAJECTORY_PROMPTS, generate_rows, nearest_real_takes,
                           plot_trajectories, speed_table, travel_speeds)


EVERY_TEXT = 1_000_000  # more than any split holds: every caption of the split


@dataclass(frozen=True)
class EvaluationConfig:
    mode: str = "quick"
    # 5 repeats: at 2 (quick mode until session 25) the 95 % t-interval is 12.7 standard
    # errors wide each side and no two rows could be told apart; at 5 it is 2.8.
    repeats: int = 5
    texts: int = 32                 # texts per repeat (R-Precision needs batches of 32)
    mm_texts: int = 4               # Multimodality: texts ...
    mm_generations: int = 6         # ... generations per text ...
    mm_pairs: int = 3               # ... and pairs per text
    diversity_pairs: int = 16
    steps: int = SamplingConfig.steps        # the figures a user's generation gets
    sampler: str = SamplingConfig.mode      # SamplingConfig's mode: ddim, dpm++ or ddpm
    eta: float = SamplingConfig.eta         # DDIM's noise share (0: deterministic)
    lam: float = SamplingConfig.lam
    guidance: float = SamplingConfig.guidance
    sweep: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))
    sweep_repeats: int = 1
    splits: tuple[str, ...] = ("test", "complex")
    batch: int = 32
    seed: int = 0
    x0_motions: int = 32            # held-out real motions of the x0 check (test split)
    x0_timesteps: tuple[int, ...] = CHECK_TIMESTEPS
    trajectory_prompts: tuple[str, ...] = TRAJECTORY_PROMPTS

    def __post_init__(self):
        for name in ("repeats", "texts", "steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")

    @property
    def drawn_texts(self) -> int:
        """Texts each repeat draws: ``texts``, and at least one R-Precision batch
        (``metrics.r_precision``'s 32). The one home of that floor: a comparison asked for 4
        recorded 4 while it drew 32 (QA, session 25)."""
        return max(metrics.R_PRECISION_BATCH, self.texts)

    @classmethod
    def quick(cls, **overrides) -> "EvaluationConfig":
        return replace(cls(), **overrides)

    @classmethod
    def full(cls, **overrides) -> "EvaluationConfig":
        """The paper's counts (Guo et al.'s protocol): 20 repeats, Diversity over 300 pairs,
        Multimodality over 100 texts x 30 generations x 10 pairs, 50 steps of the default
        sampler (``sampler``: DPM-Solver++(2M))."""
        base = cls(mode="full", repeats=20, texts=EVERY_TEXT, mm_texts=100, mm_generations=30,
                   mm_pairs=10, diversity_pairs=300, steps=50, sweep_repeats=3)
        return replace(base, **overrides)


# AMD conditioning every frame on the whole caption and all its scripts, as the paper does
# (GenerationRequest.compose_scripts=False); "amd" and the ablations give a caption with
# several scripts one equal share each (span composition, the pipeline's default).
WHOLE = "amd_whole"
METHODS = ("real", "amd", WHOLE, "lambda_0", "lambda_1", "ntd", "ntds", "retrieval")
# Rows that are also reported after the foot clean-up (runtime.motion.foot_cleanup), on the very
# same motions: "<method>_feet".
CLEANED = ("real", "amd")
LABELS = {"real_feet": "Real motions + foot clean-up",
          "amd_feet": "AMD (λ={lam}, s={guidance}) + foot clean-up",
          "real": "Real motions", "amd": "AMD (λ={lam}, s={guidance})",
          "lambda_0": "λ = 0 (canonical only, MDM-like)", "lambda_1": "λ = 1 (reference only)",
          "ntd": "NTD (no decomposition)", "ntds": "NTDS (no reference motions)",
          "retrieval": "Retrieval only (nearest database motion)",
          WHOLE: "AMD, every frame on the whole caption (the paper's conditioning)"}


def trajectory_sampling(config: EvaluationConfig) -> SamplingConfig:
    """The trajectory plot's settings: the report's λ, s, step count and seed."""
    return SamplingConfig(lam=config.lam, guidance=config.guidance, steps=config.steps,
                          mode=config.sampler, eta=config.eta, seed=config.seed)


def _request(method: str, caption: str, frames: int, config: EvaluationConfig, seed: int,
             lam: float | None = None) -> GenerationRequest:
    lam = {"lambda_0": 0.0, "lambda_1": 1.0}.get(method, config.lam if lam is None else lam)
    sampling = SamplingConfig(lam=lam, guidance=config.guidance, steps=config.steps,
                              mode=config.sampler, eta=config.eta, seed=seed)
    # The model's own output: the clean-up is measured separately, on the same motions.
    return GenerationRequest(caption, seconds=frames / FPS, sampling=sampling,
                             decompose=method != "ntd", references=method != "ntds",
                             foot_cleanup=None, compose_scripts=method != WHOLE)


class Evaluation:
    def __init__(self, pipeline: AMDPipeline, evaluator, dataset_root: str | Path,
                 config: EvaluationConfig, progress: bool = True):
        self.pipeline, self.evaluator, self.config = pipeline, evaluator, config
        self.root = Path(dataset_root)
        self.progress = progress
        self.window = pipeline.window

    # ------------------------------------------------------------------ motions
    def _generate(self, method: str, records, lengths, seed: int, lam=None) -> list[np.ndarray]:
        if method == "retrieval":
            return [self._retrieve(r.caption, n) for r, n in zip(records, lengths)]
        out = []
        for start in range(0, len(records), self.config.batch):
            chunk = [_request(method, r.caption, n, self.config, seed + start, lam)
                     for r, n in zip(records[start:start + self.config.batch],
                                     lengths[start:start + self.config.batch])]
            out += [g.features for g in self.pipeline.generate_batch(chunk)]
        return out

    def _retrieve(self, caption: str, frames: int) -> np.ndarray:
        from ..retrieval.database import fit_window
        from ..text.text_encoder import shared_encoder
        database = self.pipeline.database
        if database is None:
            raise ValueError("the retrieval baseline needs a retrieval database")
        similarity = database.caption_embeddings @ shared_encoder().encode([caption])[0]
        return fit_window(database.window(int(np.argmax(similarity))), frames)

    def _draw(self, data: MotionDataset, count: int, rng: np.random.Generator):
        index = rng.choice(len(data), size=min(count, len(data)), replace=False)
        entries = [data.entries[i] for i in index]
        motions = [m[: self.window] for _, m, _ in entries]
        return [r for _, _, r in entries], motions

    # ------------------------------------------------------------------ figures
    def _figures(self, records, motions, real, before=None) -> dict[str, float]:
        """``before``: the motions as they were ahead of the foot clean-up, if ``motions``
        are cleaned (for the bone-length change)."""
        texts = self.evaluator.embed_texts([(r.caption, r.tokens) for r in records])
        emb = self.evaluator.embed_motions(motions)
        real_emb = self.evaluator.embed_motions(real)
        rng = np.random.default_rng(self.config.seed)
        top = metrics.r_precision(texts, emb, batch_size=32, top_k=3, rng=rng)
        figures = {"r_precision_top1": float(top[0]), "r_precision_top2": float(top[1]),
                   "r_precision_top3": float(top[2]), "fid": metrics.fid(real_emb, emb),
                   "mm_dist": metrics.matching_score(texts, emb),
                   "diversity": metrics.diversity(emb, pairs=min(self.config.diversity_pairs,
                                                                 len(emb) - 1), rng=rng)}
        from ..motion.features import recover_joints
        joints = [recover_joints(m.astype(np.float64)) for m in motions]
        physical = [metrics.physical_metrics(j, fps=FPS) for j in joints]
        for key in physical[0]:
            figures[key] = float(np.mean([p[key] for p in physical]))
        figures.update(metrics.smoothness_ratios(physical, [_physical(m) for m in real]))
        figures["foot_acceleration"] = float(np.mean([foot_acceleration(j) for j in joints]))
        figures["bone_length_change"] = 0.0 if before is None else max(
            bone_length_change(recover_joints(b.astype(np.float64)), j)
            for b, j in zip(before, joints))
        return figures

    def _multimodality(self, method: str, data: MotionDataset, seed: int, lam=None,
                       cleaned: bool = False):
        """Multimodality of ``method``; with ``cleaned``, (as generated, after the foot
        clean-up) from the same generations."""
        if method == "real":
            return (float("nan"),) * 2 if cleaned else float("nan")  # one motion per text
        rng = np.random.default_rng(seed)
        records, motions = self._draw(data, self.config.mm_texts, rng)
        embeddings, embeddings_feet = [], []
        for r, m in zip(records, motions):
            copies = [r] * self.config.mm_generations
            generated = self._generate(method, copies, [len(m)] * len(copies), seed, lam)
            embeddings.append(self.evaluator.embed_motions(generated))
            if cleaned:
                embeddings_feet.append(self.evaluator.embed_motions(
                    [clean_motion(g)[0] for g in generated]))
        # Both variants draw the same pairs: the raw one from rng, as it always has.
        twin = copy.deepcopy(rng)
        values = [metrics.multimodality(np.stack(embeddings), pairs=self.config.mm_pairs, rng=rng)]
        if cleaned:
            values.append(metrics.multimodality(np.stack(embeddings_feet),
                                                pairs=self.config.mm_pairs, rng=twin))
        return tuple(values) if cleaned else values[0]

    def run_split(self, split: str, methods=METHODS) -> dict:
        data = MotionDataset(self.root, split, normalize=False, max_length=self.window)
        if len(data) < 32:
            raise ValueError(f"the {split} split has {len(data)} captions; R-Precision needs 32")
        results = {}
        for method in methods:
            runs, runs_feet = [], []
            for repeat in range(self.config.repeats):
                seed = self.config.seed + 1000 * repeat
                records, real = self._draw(data, self.config.drawn_texts,
                                           np.random.default_rng(seed))
                motions = real if method == "real" else self._generate(
                    method, records, [len(m) for m in real], seed)
                figures = self._figures(records, motions, real)
                if method in CLEANED:
                    feet = self._figures(records, [clean_motion(m)[0] for m in motions], real,
                                         before=motions)
                    figures["multimodality"], feet["multimodality"] = self._multimodality(
                        method, data, seed + 1, cleaned=True)
                    runs_feet.append(feet)
                else:
                    figures["multimodality"] = self._multimodality(method, data, seed + 1)
                runs.append(figures)
                if self.progress:
                    print(f"[evaluate] {split} {method} repeat {repeat + 1}/{self.config.repeats}",
                          flush=True)
            results[method] = {"runs": runs, "summary": _summarise(runs)}
            if runs_feet:
                results[f"{method}_feet"] = {"runs": runs_feet, "summary": _summarise(runs_feet)}
        return results

    def x0_check(self, split: str = "test") -> dict[str, dict[int, float]]:
        """x0 reconstruction error per noise level on ``x0_motions`` held-out real motions
        (fixed draw, fixed noise), per branch."""
        batch = held_out_batch(self.pipeline, self.root, split, self.config.x0_motions,
                               self.config.seed)
        return branch_errors(self.pipeline, batch, self.config.x0_timesteps, self.config.seed)

    def trajectories(self, split: str = "test", label: str = "generated"):
        """The fixed prompts generated beside the nearest real takes of ``split``."""
        takes = nearest_real_takes(self.root, self.config.trajectory_prompts, split=split,
                                   max_frames=self.window)
        return generate_rows({label: self.pipeline}, takes, trajectory_sampling(self.config))

    def run_sweep(self, split: str = "test") -> dict:
        data = MotionDataset(self.root, split, normalize=False, max_length=self.window)
        sweep = {}
        for lam in self.config.sweep:
            runs = []
            for repeat in range(self.config.sweep_repeats):
                seed = self.config.seed + 1000 * repeat
                records, real = self._draw(data, self.config.drawn_texts,
                                           np.random.default_rng(seed))
                motions = self._generate("amd", records, [len(m) for m in real], seed, lam)
                emb = self.evaluator.embed_motions(motions)
                runs.append({"fid": metrics.fid(self.evaluator.embed_motions(real), emb),
                             "multimodality": self._multimodality("amd", data, seed + 1, lam)})
            sweep[f"{lam:.1f}"] = _summarise(runs)
        return sweep


def _physical(features: np.ndarray) -> dict[str, float]:
    from ..motion.features import recover_joints
    return metrics.physical_metrics(recover_joints(features.astype(np.float64)), fps=FPS)


def _summarise(runs: list[dict]) -> dict:
    out = {}
    for key in runs[0]:
        values = [r[key] for r in runs if np.isfinite(r[key])]
        if values:
            mean, half = metrics.confidence_interval(values)
            out[key] = {"mean": mean, "ci95": half, "n": len(values)}
        else:
            out[key] = {"mean": float("nan"), "ci95": float("nan"), "n": 0}
    return out


COLUMNS = (("r_precision_top1", "R@1 ↑"), ("r_precision_top2", "R@2 ↑"),
           ("r_precision_top3", "R@3 ↑"), ("fid", "FID ↓"), ("mm_dist", "MM-Dist ↓"),
           ("diversity", "Diversity →"), ("multimodality", "MModality ↑"),
           ("foot_skating", "Skate ↓"), ("floor_penetration", "Penetr. m ↓"),
           ("floating", "Float ↓"), ("jerk", "Jerk m/s³ ↓"),
           ("acceleration", "Accel cm/frame² ↓"), ("acceleration_ratio", "Accel ×real →1"),
           ("jerk_ratio", "Jerk ×real →1"), ("limb_pops", "Limb pops /s ↓"),
           ("bone_stretch", "Bone stretch ↓"))


# The foot clean-up's own table: each cleaned row beside the row it was made from.
PHYSICAL_COLUMNS = (("foot_skating", "Skate ↓"), ("floor_penetration", "Penetr. m ↓"),
                    ("floating", "Float ↓"), ("bone_length_change", "Bone Δ µm (max)"),
                    ("foot_acceleration", "Foot acc. m/s² ↓"), ("fid", "FID ↓"))


def figure_cell(figure: dict) -> str:
    """A summary figure as a table cell: "mean ± 95% interval", or "(1 run)" with none."""
    if not np.isfinite(figure["mean"]):
        return "–"
    if figure.get("n", 2) < 2:
        return f"{figure['mean']:.3f} (1 run)"  # no interval from a single run
    return f"{figure['mean']:.3f} ± {figure['ci95']:.3f}"


def markdown_table(results: dict, config: EvaluationConfig, columns=COLUMNS,
                   methods=None) -> str:
    head = "| method | " + " | ".join(label for _, label in columns) + " |"
    rule = "|---" * (len(columns) + 1) + "|"
    rows = [head, rule]
    for method in (methods or results):
        if method not in results:
            continue
        label = LABELS[method].format(lam=config.lam, guidance=config.guidance)
        summary = results[method]["summary"]
        rows.append(f"| {label} | " + " | ".join(figure_cell(_scaled(summary[k], k)) if k in summary
                                                 else "–" for k, _ in columns) + " |")
    return "\n".join(rows)


def _scaled(figure: dict, key: str) -> dict:
    """Bone-length changes are shown in µm: in metres they would all read 0.000."""
    if key != "bone_length_change":
        return figure
    return {**figure, "mean": figure["mean"] * 1e6, "ci95": figure["ci95"] * 1e6}


def physical_table(results: dict, config: EvaluationConfig) -> str:
    """Plausibility with and without the foot clean-up (the same motions both times)."""
    methods = [m for base in CLEANED for m in (base, f"{base}_feet")]
    return markdown_table(results, config, PHYSICAL_COLUMNS, methods)


def x0_table(errors: dict[str, dict[str, dict[int, float]]]) -> str:
    """label -> branch -> {t: x0-MSE} as a Markdown table, one row per label and branch."""
    steps = sorted({int(t) for branches in errors.values() for e in branches.values() for t in e})
    lines = ["| model | branch | " + " | ".join(f"t = {t}" for t in steps) + " |",
             "|---|---" + "|---" * len(steps) + "|"]
    for label, branches in errors.items():
        for branch, by_t in branches.items():
            by_t = {int(t): e for t, e in by_t.items()}
            lines.append(f"| {label} | {branch} | " + " | ".join(
                f"{by_t[t]:.4f}" if t in by_t else "–" for t in steps) + " |")
    return "\n".join(lines)


def plot_sweep(sweep: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    lams = [float(k) for k in sweep]
    figure, left = plt.subplots(figsize=(5.5, 3.5))
    left.errorbar(lams, [sweep[k]["fid"]["mean"] for k in sweep],
                  yerr=[sweep[k]["fid"]["ci95"] for k in sweep], color="tab:blue", marker="o")
    left.set_xlabel("λ (probability of the reference branch)")
    left.set_ylabel("FID ↓", color="tab:blue")
    right = left.twinx()
    right.errorbar(lams, [sweep[k]["multimodality"]["mean"] for k in sweep],
                   yerr=[sweep[k]["multimodality"]["ci95"] for k in sweep], color="tab:red",
                   marker="s")
    right.set_ylabel("Multimodality ↑", color="tab:red")
    left.set_title("Fidelity / diversity trade-off over λ")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def evaluate(pipeline: AMDPipeline, evaluator, dataset_root: str | Path, out_dir: str | Path,
             config: EvaluationConfig, *, checkpoint: str = "", evaluator_path: str = "",
             progress: bool = True) -> dict:
    began = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = Evaluation(pipeline, evaluator, dataset_root, config, progress)
    methods = METHODS if pipeline.database is not None else tuple(m for m in METHODS
                                                                  if m != "retrieval")
    results = {split: run.run_split(split, methods) for split in config.splits}
    sweep = run.run_sweep(config.splits[0])
    plot_sweep(sweep, out / "lambda_sweep.png")
    x0 = run.x0_check("test")
    rows = run.trajectories("test", label="generated")
    plot_trajectories(rows, out / "trajectories.png")
    seconds = time.time() - began
    import torch
    machine = {"platform": platform.platform(), "python": platform.python_version(),
               "torch": torch.__version__, "cpu_count": __import__("os").cpu_count(),
               "threads": torch.get_num_threads()}
    document = {"machine": machine, "config": asdict(config), "checkpoint": checkpoint,
                "evaluator": evaluator_path, "dataset": str(dataset_root),
                "wall_seconds": round(seconds, 1), "results": results, "lambda_sweep": sweep,
                "x0_errors": x0, "x0_motions": config.x0_motions,
                "trajectories": {"real_takes": [{"prompt": r.prompt, "motion_id": r.real.motion_id,
                                                 "caption": r.real.caption,
                                                 "similarity": r.real.similarity} for r in rows],
                                 "speeds": travel_speeds(rows)}}
    (out / "results.json").write_text(json.dumps(document, indent=2, default=float))
    lines = [f"# AMD evaluation ({config.mode} mode)", "",
             f"- checkpoint: `{checkpoint}`", f"- evaluator: `{evaluator_path}`",
             f"- dataset: `{dataset_root}`", f"- machine: {machine['platform']}, "
             f"{machine['cpu_count']} CPUs, torch {machine['torch']}",
             f"- settings: {config.repeats} repeats × {config.texts} texts, {config.steps} "
             f"{SAMPLER_NAMES[config.sampler]} "
             f"steps, Multimodality {config.mm_texts} texts × {config.mm_generations} "
             f"generations × {config.mm_pairs} pairs, Diversity {config.diversity_pairs} pairs",
             f"- wall time: {seconds:.0f} s", "",
             "Figures are mean ± 95% interval over the repeats (Student's t, n − 1 degrees of "
             "freedom).", ""]
    for split, result in results.items():
        lines += [f"## {split}", "", markdown_table(result, config), "",
                  f"### {split}: physical plausibility with and without the foot clean-up", "",
                  "Foot acceleration: mean |Δ²x|·fps² of ankles and toes (no new jitter); "
                  "Bone Δ: the largest change of any bone's length on any frame.", "",
                  physical_table(result, config), ""]
    lines += ["## λ sweep", "", "| λ | FID | Multimodality |", "|---|---|---|"]
    lines += [f"| {k} | {figure_cell(v['fid'])} | {figure_cell(v['multimodality'])} |" for k, v in sweep.items()]
    lines += ["", "![λ sweep](lambda_sweep.png)", "",
              "## x0 reconstruction error (normalised features)", "",
              f"{config.x0_motions} held-out test motions (fixed draw and noise), noised to t "
              "and denoised in one call; a trained x0 model is near 0 at small t.", "",
              x0_table({"model": x0}), "",
              "## Trajectories", "",
              f"Joint heights over time at λ {config.lam}, s {config.guidance}, "
              f"{config.steps} {SAMPLER_NAMES[config.sampler]} steps, seed {config.seed}, "
              "beside the test take whose "
              "caption is nearest each prompt:", ""]
    lines += [f"- {r.prompt!r}: real `{r.real.motion_id}` ({r.real.caption!r}, cos "
              f"{r.real.similarity:.2f})" for r in rows]
    lines += ["", speed_table(rows), "", "![trajectories](trajectories.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    return document
