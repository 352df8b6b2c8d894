"""Prompt to motion: decomposition, retrieval, conditioning, sampling, editing, long motions.

``AMDPipeline`` is what the CLI and the Blender add-on call. Everything it returns is in
raw (de-normalised) HumanML3D features plus the recovered joints.

Timing: with the request's ``timing`` (``runtime.text.timing``) each part of the motion is
conditioned on the script active there, by per-span composition of the denoiser's
prediction (``runtime.model.span_composition``). Without one, a prompt with several scripts
(which follow one another: simultaneous actions are one script, "walk + wave") is timed in
equal shares, in order, the same way (``compose_scripts``). Measured with the fixed evaluator
(``benchmarks/sequence_timing.py``, 50 steps, 2 x 64 texts): on the complex split FID
8.8 ± 2.3 -> 4.2 ± 0.05, MM-Dist 5.24 -> 4.07, R@3 0.195 -> 0.242, skating 0.41 -> 0.17; on
the test split (mostly one script) FID 2.86 ± 0.33 -> 3.50 ± 0.81, overlapping; the
compound walk-wave-bow prompt waves in 8 of 8 seeds instead of 1. ``compose_scripts=False``
conditions every frame on the whole prompt and all its scripts, as the paper does.

Long prompts: a motion longer than the model's window is generated window by window; the
scripts are laid out on one timeline (equal shares, in order, or the timing), each window is
conditioned on the scripts that fall in it (with a timing: the whole motion's blend, cut to
the window), and every window after the first is in-betweened from the last ``overlap``
frames of the one before, which it keeps exactly, so there is no seam.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .model.checkpoint import Checkpoint, load_checkpoint
from .model.editing import inbetween_mask, keep_known, match_root_path, upper_body_mask
from .motion.features import FeatureLayout, recover_joints
from .motion.skeleton import FPS, MIN_FRAMES, MIN_SECONDS
from .motion.foot_cleanup import FootCleanup, FootCleanupConfig, clean_motion, editable_frames
from .model.guidance import Conditioning, stack_conditioning
from .model.inpainting import SkeletonColumns
from .model.sampling import SampleTrace, SamplingConfig, sample
from .model.span_composition import (CONTEXT_FRAMES, SpanComposition, compose, span_weights,
                                     stack_compositions)
from .text.decompose import script_caption
from .text.text_encoder import shared_encoder
from .model.unconditional import unconditional_conditioning, unconditional_sampling
from .text.timing import ScriptSpan, check_spans, equal_spans, span_frames

MAX_PROMPT_CHARS = 2000
MAX_SECONDS = 120.0
WINDOW_OVERLAP = 40  # frames two neighbouring windows share when a motion is long


@dataclass(frozen=True)
class GenerationRequest:
    prompt: str
    seconds: float = 6.0
    sampling: SamplingConfig = SamplingConfig()
    scripts: tuple[str, ...] | None = None   # the user's own scripts instead of decomposing
    decompose: bool = True                   # False: NTD, the prompt is its own single script
    references: bool = True                  # False: NTDS, no reference motions
    # Planted feet after sampling (runtime.motion.foot_cleanup); None leaves the model's joints.
    foot_cleanup: FootCleanupConfig | None = FootCleanupConfig()
    # True: no text at all, the model's unconditional branch (c_l = ∅, λ = 0); only by
    # this explicit choice, an empty prompt is otherwise an error.
    unconditional: bool = False
    # When each script happens (runtime.text.timing); its scripts are the scripts. None: equal
    # shares in order.
    timing: tuple[ScriptSpan, ...] | None = None
    # Without a timing, several scripts each condition their equal share of the motion (as
    # an equal-share timing does). False: every frame sees the whole prompt and all the
    # scripts, their references in equal shares (the paper's conditioning; evaluation's
    # "amd_whole" row).
    compose_scripts: bool = True

    def validate(self) -> None:
        if self.unconditional:
            if self.scripts:
                raise ValueError("no-prompt generation takes no scripts")
            if self.timing:
                raise ValueError("no-prompt generation takes no timing")
        elif not self.prompt or not self.prompt.strip():
            raise ValueError("the prompt is empty (or choose no-prompt generation)")
        if len(self.prompt) > MAX_PROMPT_CHARS:
            raise ValueError(f"the prompt is {len(self.prompt)} characters long; "
                             f"at most {MAX_PROMPT_CHARS} are accepted")
        if not 0 < self.seconds <= MAX_SECONDS:
            raise ValueError(f"the duration must be within (0, {MAX_SECONDS:g}] seconds, "
                             f"got {self.seconds:g}")
        if round(self.seconds * FPS) < MIN_FRAMES:
            raise ValueError(f"the duration is shorter than two of the model's frames: ask "
                             f"for at least {MIN_SECONDS:g} s")
        if self.timing is not None:
            check_spans(self.timing, self.seconds)
            span_frames(self.timing, int(round(self.seconds * FPS)), FPS)
            if self.scripts is not None:
                given = [s.strip() for s in self.scripts if s.strip()]
                timed = [span.script for span in self.timing]
                if unknown := [t for t in timed if t not in given]:
                    raise ValueError(f"the timing names {unknown[0]!r}, which is not one of "
                                     f"the scripts {given}")
                if timed != given:
                    raise ValueError(f"the timing has {len(timed)} spans for the scripts "
                                     f"{given}; give each script one span, in order")
        self.sampling.validate()
        if self.foot_cleanup is not None:
            self.foot_cleanup.validate()


@dataclass
class GenerationResult:
    features: np.ndarray                     # (T, D) raw
    joints: np.ndarray                       # (T, J, 3) metres
    scripts: list[str]
    references: list = field(default_factory=list)   # database.Retrieved per window script
    branch_rate: float = 0.0                 # share of steps that ran the reference branch
    # With the foot clean-up: features and joints above are the cleaned ones (position
    # channels rewritten), these are the model's own joints and what the clean-up did.
    generated_joints: np.ndarray | None = None
    foot_cleanup: FootCleanup | None = None


StepCallback = Callable[[int, int, np.ndarray], bool]


class AMDPipeline:
    def __init__(self, checkpoint: Checkpoint, database=None, decomposer=None):
        self.checkpoint = checkpoint
        self.model = checkpoint.model.eval()
        self.database = database
        self.decomposer = decomposer
        self.layout = FeatureLayout.for_dim(self.model.config.feature_dim)
        self.window = self.model.config.max_frames
        # Frames a composed part sees past its own span (span_composition's crop); None:
        # every part is denoised over the whole window. Crops since session 8, measured
        # side by side by benchmarks/part_context.py (complex split: R@3 0.266 against
        # 0.180, FID 2.34 against 3.39, 0.89 s against 1.44 s per 10-s motion).
        self.part_context: int | None = CONTEXT_FRAMES

    @classmethod
    def from_paths(cls, checkpoint: str | Path, database: str | Path | None = None,
                   decomposer=None) -> "AMDPipeline":
        from .retrieval.database import MotionDatabase
        db = MotionDatabase.load(database) if database else None
        return cls(load_checkpoint(checkpoint), db, decomposer)

    # ------------------------------------------------------------------ text side
    def scripts_for(self, request: GenerationRequest) -> list[str]:
        if request.unconditional:
            return []
        if request.timing:
            return [span.script for span in request.timing]
        if request.scripts:
            return [s.strip() for s in request.scripts if s.strip()]
        if not request.decompose:
            return [request.prompt.strip()]
        if self.decomposer is not None:
            return list(self.decomposer(request.prompt))
        from .text.decompose import decompose
        return decompose(request.prompt)

    def _timing_frames(self, request: GenerationRequest, total: int,
                       scripts: list[str] | None = None):
        """[first, end) frames per timed script: the request's timing, or equal shares of
        ``scripts`` when there are several and ``compose_scripts`` (None: no composition)."""
        if request.timing:
            return span_frames(request.timing, total, FPS)
        if request.compose_scripts and scripts is not None and len(scripts) > 1:
            if len(scripts) > total:
                raise ValueError(f"the prompt names {len(scripts)} actions, more than the "
                                 f"{request.seconds:g}-s motion's {total} frames can give one "
                                 "frame each: shorten the prompt or lengthen the motion")
            return span_frames(equal_spans(scripts, request.seconds), total, FPS)
        return None

    def _timing_blend(self, request: GenerationRequest, total: int, scripts: list[str]):
        """The timed scripts' [first, end) frames and their blend weights (K + 1, total), or
        (None, None) when every frame is conditioned on the whole prompt."""
        spans = self._timing_frames(request, total, scripts)
        return (None, None) if spans is None else (spans, span_weights(spans, total))

    def _request_conditioning(self, request: GenerationRequest, scripts: list[str],
                              frames: int):
        """A one-window request's conditioning: with a timing, its span composition."""
        spans, weights = self._timing_blend(request, frames, scripts)
        if spans is None:
            return self._conditioning(request.prompt, scripts, frames, request.references)
        return self._composed_conditioning(request.prompt, scripts, frames, request.references,
                                           spans, weights)

    def _conditioning(self, caption: str, scripts: list[str], frames: int,
                      use_references: bool, spans: list[tuple[int, int]] | None = None):
        """``spans``: each script's [first, end) frames for its reference (None: equal
        shares); frames no span covers get no reference (masked)."""
        if not scripts:
            return unconditional_conditioning(self.model, frames, self.layout.dim), []
        encoder = shared_encoder()
        text_emb = torch.from_numpy(encoder.encode([caption]))                # (1, 384)
        scripts = scripts[: self.model.config.max_scripts]
        if spans is not None:
            spans = spans[: len(scripts)]
        script_emb = torch.from_numpy(encoder.encode(scripts))[None]          # (1, S, 384)
        script_mask = torch.ones(1, len(scripts), dtype=torch.bool)
        reference = torch.zeros(1, frames, self.layout.dim)
        reference_mask = torch.zeros(1, frames, dtype=torch.bool)
        retrieved = []
        if use_references and self.database is not None:
            if spans is None:
                raw, retrieved = self.database.reference_motion(scripts, frames)
                covered = np.ones(frames, bool)
            else:
                raw, covered, retrieved = self.database.reference_layout(scripts, frames, spans)
            normalised = self.checkpoint.normalizer.normalize(raw).astype(np.float32)
            normalised[~covered] = 0.0
            reference[0] = torch.from_numpy(normalised)
            reference_mask[0] = torch.from_numpy(covered)
        mask = torch.ones(1, frames, dtype=torch.bool)
        return Conditioning(text_emb, mask, script_emb, script_mask, reference,
                            reference_mask), retrieved

    def _composed_conditioning(self, prompt: str, scripts: list[str], frames: int,
                               use_references: bool, spans: list[tuple[int, int]],
                               weights: np.ndarray):
        """The parts of a timed window (``runtime.model.span_composition``): each script with
        weight in the window, captioned (``script_caption``) and scripted by itself alone,
        its reference on its ``spans`` [first, end) frames (window frames; clipped, and none
        if the span lies outside), and, where ``weights`` (K + 1, frames) gives the last row
        a share, the frames no span covers: the whole prompt, all the scripts, no reference."""
        parts, rows, retrieved = [], [], []
        for k, (script, (first, end)) in enumerate(zip(scripts, spans)):
            if not weights[k].any():
                continue
            first, end = max(first, 0), min(end, frames)
            part, hits = self._conditioning(script_caption(script), [script], frames,
                                            use_references and end > first,
                                            [(first, end)] if end > first else None)
            parts.append(part)
            rows.append(k)
            retrieved += hits
        if weights[len(scripts)].any():
            parts.append(self._conditioning(prompt, scripts, frames, False)[0])
            rows.append(len(scripts))
        return compose(parts, weights[rows], self.part_context), retrieved

    # ------------------------------------------------------------------ sampling
    def _sample_window(self, caption: str, scripts: list[str], frames: int,
                       request: GenerationRequest, generator: torch.Generator,
                       on_step: StepCallback | None, known_raw: np.ndarray | None = None,
                       known: np.ndarray | None = None, progress_offset=(0, 1), spans=None,
                       weights: np.ndarray | None = None):
        """One sample of ``_sample_windows``: raw (frames, D), the references, the branch rate."""
        raws, retrieved, rates = self._sample_windows(
            caption, scripts, frames, request, generator, on_step,
            None if known_raw is None else known_raw[None], None if known is None else known[None],
            progress_offset, spans, weights)
        return raws[0], retrieved, rates[0]

    def _sample_windows(self, caption: str, scripts: list[str], frames: int,
                        request: GenerationRequest, generator: torch.Generator,
                        on_step: StepCallback | None, known_raw: np.ndarray | None = None,
                        known: np.ndarray | None = None, progress_offset=(0, 1), spans=None,
                        weights: np.ndarray | None = None, count: int = 1):
        """``count`` samples of one window on one conditioning: raw (count, frames, D), the
        references and each sample's branch rate. ``known_raw``/``known`` (count, frames, D).
        ``weights`` (K + 1, frames): the timing's blend of the K ``scripts`` on their
        ``spans`` (``_composed_conditioning``); None conditions every frame on all of them."""
        if weights is None:
            cond, retrieved = self._conditioning(caption, scripts, frames, request.references,
                                                 spans)
        else:
            cond, retrieved = self._composed_conditioning(request.prompt, scripts, frames,
                                                          request.references, spans, weights)
        if count > 1:
            cond = cond.repeat(count)
        norm = self.checkpoint.normalizer
        known_t = known_mask_t = None
        if known is not None:
            known_t = torch.from_numpy(norm.normalize(known_raw).astype(np.float32))
            known_mask_t = torch.from_numpy(known)                             # (count, N, D)
        trace = SampleTrace()
        window_index, window_count = progress_offset
        sampling = unconditional_sampling(request)

        def step_callback(step, total, x0):
            if on_step is None:
                return True
            return on_step(window_index * total + step, window_count * total,
                           norm.denormalize(x0[0].numpy()))

        x0 = sample(self.model, self.checkpoint.schedule, cond, sampling, generator,
                    on_step=step_callback, known=known_t, known_mask=known_mask_t, trace=trace,
                    skeleton=None if known is None else SkeletonColumns.of(self.layout, norm))
        raw = norm.denormalize(x0.numpy().astype(np.float64)).astype(np.float32)  # (count, N, D)
        if known is not None:
            raw = keep_known(raw, known_raw.astype(np.float32), known)
        rates = (torch.stack(trace.branches).float().mean(0).tolist() if trace.branches
                 else [0.0] * count)
        return raw, retrieved, rates

    def generate(self, request: GenerationRequest,
                 on_step: StepCallback | None = None) -> GenerationResult:
        request.validate()
        scripts = self.scripts_for(request)
        if not scripts and not request.unconditional:
            raise ValueError("the prompt gave no actions to generate")
        total = int(round(request.seconds * FPS))
        generator = torch.Generator().manual_seed(request.sampling.seed)
        if total <= self.window:
            spans, weights = self._timing_blend(request, total, scripts)
            raw, retrieved, rate = self._sample_window(request.prompt, scripts, total, request,
                                                       generator, on_step, spans=spans,
                                                       weights=weights)
            return self._result(raw, scripts, retrieved, rate, request.foot_cleanup)
        return self._generate_long(request, scripts, total, generator, on_step)[0]

    def generate_batch(self, requests: list[GenerationRequest]) -> list[GenerationResult]:
        """Several prompts of at most one window each in one sampling loop (evaluation).

        Motions are padded to the longest and masked; all requests share the first one's
        sampling settings (λ, s, steps, seed). Each sample still draws its own branch at
        every step, so results depend on the batch's composition, not only on the seed.
        Requests whose conditioning has different numbers of parts (scripts on their shares)
        are sampled in one batch per part count.
        """
        if not requests:
            return []
        for request in requests:
            request.validate()
        frames = [int(round(r.seconds * FPS)) for r in requests]
        if max(frames) > self.window:
            raise ValueError(f"generate_batch takes motions of at most {self.window} frames")
        scripts = [self.scripts_for(r)[: self.model.config.max_scripts] for r in requests]
        parts = [self._request_conditioning(r, s, n) for r, s, n in zip(requests, scripts, frames)]
        conds = [c for c, _ in parts]
        # One batch runs every sample on as many parts as its largest composition has
        # (stack_compositions pads the rest at weight 0), so one 4-script caption among 32
        # single-script ones would cost 4x: samples with different part counts go in
        # separate batches instead.
        counts = [c.count if isinstance(c, SpanComposition) else 1 for c in conds]
        results: list[GenerationResult | None] = [None] * len(requests)
        for count in sorted(set(counts)):
            group = [i for i, k in enumerate(counts) if k == count]
            sampled = self._sample_batch([requests[i] for i in group], [frames[i] for i in group],
                                         [scripts[i] for i in group], [parts[i] for i in group])
            for i, result in zip(group, sampled):
                results[i] = result
        return results

    def _sample_batch(self, requests, frames, scripts, parts) -> list[GenerationResult]:
        """One sampling loop for requests whose conditionings (``parts``: (conditioning,
        retrieved) each) have one part count, padded to the longest of ``frames``."""
        conds = [c for c, _ in parts]
        cond = (stack_compositions(conds, max(frames), self.part_context)
                if any(isinstance(c, SpanComposition) for c in conds) else
                stack_conditioning(conds, max(frames)))
        sampling = requests[0].sampling
        trace = SampleTrace()
        x0 = sample(self.model, self.checkpoint.schedule, cond, sampling,
                    torch.Generator().manual_seed(sampling.seed), trace=trace)
        branches = torch.stack(trace.branches).float()                         # (steps, B)
        norm = self.checkpoint.normalizer
        return [self._result(norm.denormalize(x0[i, :n].numpy().astype(np.float64))
                             .astype(np.float32), s, retrieved, float(branches[:, i].mean()),
                             r.foot_cleanup)
                for i, (n, s, (_, retrieved), r) in enumerate(zip(frames, scripts, parts,
                                                                   requests))]

    def _generate_long(self, request, scripts, total, generator, on_step,
                       count: int = 1) -> list[GenerationResult]:
        """``count`` motions of ``total`` frames, window by window, in one batch per window."""
        step = self.window - WINDOW_OVERLAP
        starts = list(range(0, total - self.window, step)) + [total - self.window]
        edges = np.linspace(0, total, len(scripts) + 1)
        centres = (edges[:-1] + edges[1:]) / 2
        # A timing's blend is laid over the whole motion, so a window cuts it without new
        # borders; each window composes the parts that have weight in it.
        timed, weights = self._timing_blend(request, total, scripts)
        pieces, retrieved_all, rates = None, [], []
        for w, start in enumerate(starts):
            spans = window_weights = None
            if timed is not None:
                inside = scripts
                spans = [(a - start, b - start) for a, b in timed]
                window_weights = weights[:, start:start + self.window]
            else:
                inside = [s for s, c in zip(scripts, centres) if start <= c < start + self.window]
            if not inside and scripts:  # a window between two long scripts: the nearest one
                inside = [scripts[int(np.argmin(np.abs(centres - (start + self.window / 2))))]]
            caption = request.prompt if len(scripts) == 1 else ", then ".join(inside)
            known = given = None
            if pieces is not None:
                shared = pieces.shape[1] - start                   # frames kept from before
                given = np.zeros((count, self.window, self.layout.dim), np.float32)
                given[:, :shared] = pieces[:, start:]
                known = np.zeros_like(given, dtype=bool)
                known[:, :shared] = True
            raw, retrieved, rate = self._sample_windows(
                caption, inside, self.window, request, generator, on_step, known_raw=given,
                known=known, progress_offset=(w, len(starts)), spans=spans,
                weights=window_weights, count=count)                           # (count, W, D)
            pieces = raw if pieces is None else np.concatenate([pieces, raw[:, shared:]], axis=1)
            retrieved_all += retrieved
            rates.append(rate)
        rates = np.mean(rates, axis=0)                                         # (count,)
        return [self._result(pieces[i, :total], scripts, retrieved_all, float(rates[i]),
                             request.foot_cleanup) for i in range(count)]

    def _result(self, raw: np.ndarray, scripts, retrieved, rate,
                cleanup: FootCleanupConfig | None = None, editable=None) -> GenerationResult:
        joints = recover_joints(raw.astype(np.float64)).astype(np.float32)
        if cleanup is None:
            return GenerationResult(raw, joints, list(scripts), retrieved, rate)
        cleaned, cleaned_joints, report = clean_motion(raw, cleanup, editable=editable,
                                                       layout=self.layout)
        return GenerationResult(cleaned, cleaned_joints.astype(np.float32), list(scripts),
                                retrieved, rate, generated_joints=joints, foot_cleanup=report)

    # ------------------------------------------------------------------ editing
    def _edit(self, features: np.ndarray, start: int, end: int, request: GenerationRequest,
              known: np.ndarray, on_step) -> GenerationResult:
        request.validate()
        features = np.asarray(features, np.float32)
        if features.ndim != 2 or features.shape[1] != self.layout.dim:
            raise ValueError(f"expected motion features (T, {self.layout.dim}), got {features.shape}")
        if len(features) > self.window:
            raise ValueError(f"editing works on at most {self.window} frames at a time "
                             f"(the motion has {len(features)}); pass a window around the range")
        scripts = self.scripts_for(request)
        if not scripts and not request.unconditional:
            raise ValueError("the prompt gave no actions to generate")
        generator = torch.Generator().manual_seed(request.sampling.seed)
        raw, retrieved, rate = self._sample_window(request.prompt, scripts, len(features),
                                                   request, generator, on_step,
                                                   known_raw=features, known=known)
        return self._result(raw, scripts, retrieved, rate)

    def inbetween(self, features: np.ndarray, start: int, end: int, request: GenerationRequest,
                  on_step: StepCallback | None = None) -> GenerationResult:
        """Regenerate frames [start, end) from the prompt; every other frame is kept exactly,
        in feature space and, after the root fix, in world space."""
        known = inbetween_mask(len(features), start, end, self.layout)
        result = self._edit(features, start, end, request, known, on_step)
        fixed = match_root_path(result.features, np.asarray(features, np.float32), start, end,
                                self.layout)
        fixed = keep_known(fixed, np.asarray(features, np.float32), known)
        # The clean-up touches generated frames only and eases toward the kept ones.
        editable = editable_frames(len(fixed), start, end, (request.foot_cleanup or
                                                            FootCleanupConfig()).blend)
        return self._result(fixed, result.scripts, result.references, result.branch_rate,
                            request.foot_cleanup, editable)

    def edit_upper_body(self, features: np.ndarray, start: int, end: int,
                        request: GenerationRequest,
                        on_step: StepCallback | None = None) -> GenerationResult:
        """Regenerate the upper body on frames [start, end); the lower body and root are kept.

        The feet are then the kept animation's, bit for bit, so the foot clean-up has
        nothing generated to plant and is not run."""
        known = upper_body_mask(len(features), start, end, self.layout)
        return self._edit(features, start, end, request, known, on_step)

    def edit_joints(self, features: np.ndarray, start: int, end: int, joints,
                    request: GenerationRequest,
                    on_step: StepCallback | None = None) -> GenerationResult:
        """Regenerate the features of ``joints`` (indices, ``runtime.model.joint_groups``) on
        frames [start, end); every feature of the other joints comes back bit for bit.

        The whole body is the in-between; the upper body is Edit Upper Body. A group with
        the pelvis regenerates the root path, which then gets the in-between's root fix;
        the foot clean-up runs only on the whole body (planting a foot moves the pelvis,
        which would move joints the edit keeps)."""
        from .model.joint_groups import edits_root, joint_group_mask
        joints = tuple(sorted(set(int(j) for j in joints)))
        if len(joints) == self.layout.num_joints:
            return self.inbetween(features, start, end, request, on_step)
        known = joint_group_mask(len(features), start, end, joints, self.layout)
        result = self._edit(features, start, end, request, known, on_step)
        if not edits_root(joints):
            return result
        original = np.asarray(features, np.float32)
        fixed = keep_known(match_root_path(result.features, original, start, end, self.layout),
                           original, known)
        return self._result(fixed, result.scripts, result.references, result.branch_rate)

    def extend(self, features: np.ndarray, request: GenerationRequest, *, before: bool = False,
               on_step: StepCallback | None = None) -> GenerationResult:
        """The motion with ``request.seconds`` of new motion after its last frame (or, with
        ``before``, before its first): in-betweening with one side known. The original
        frames come back bit for bit; the model sees as many of them as fit in its window."""
        from .model.extend import extension_window, join_extension, open_end_weights
        request.validate()
        features = np.asarray(features, np.float32)
        if features.ndim != 2 or features.shape[1] != self.layout.dim:
            raise ValueError(f"expected motion features (T, {self.layout.dim}), got {features.shape}")
        window = extension_window(features, int(round(request.seconds * FPS)), self.window,
                                  before)
        result = self._edit(window.given, window.start, window.end, request, window.known,
                            on_step)
        whole = join_extension(features, result.features, window, before)
        new = len(whole) - len(features)
        start, end = (0, new) if before else (len(features), len(whole))
        editable = open_end_weights(len(whole), start, end,
                                    (request.foot_cleanup or FootCleanupConfig()).blend)
        return self._result(whole, result.scripts, result.references, result.branch_rate,
                            request.foot_cleanup, editable)

    def generate_variations(self, request: GenerationRequest, count: int,
                            on_step: StepCallback | None = None) -> list[GenerationResult]:
        """``count`` candidates for one request in one batched sampling run (a long motion:
        one per window), ``runtime.model.variations``."""
        from .model.variations import generate_variations
        return generate_variations(self, request, count, on_step)
