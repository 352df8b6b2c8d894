"""Extend and prepend: in-betweening with only one side known.

Extending a motion by N frames is an in-between whose range runs off the end: the model
window holds the motion's last frames (the context, kept exactly) followed by N frames to
generate; prepending puts the N frames first and the motion's first frames after them.
The context is as much of the motion as fits beside the new frames in one window.
Features store the root as velocities, so the new frames start where the kept ones
leave off (extend) or lead into them (prepend) without any root fix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.skeleton import FPS

MIN_CONTEXT = 2   # feature frames of the motion the model must see to continue it


@dataclass(frozen=True)
class Extension:
    given: np.ndarray        # (W, D) raw: the context in place, zeros where generated
    known: np.ndarray        # (W, D) bool
    start: int               # generated frames [start, end) of the window
    end: int
    context: slice           # the motion's frames inside the window


def extension_window(features: np.ndarray, new_frames: int, window: int,
                     before: bool) -> Extension:
    """Lay out the window for extending (``before`` False) or prepending ``new_frames``."""
    features = np.asarray(features, np.float32)
    if new_frames < 1:
        raise ValueError("extend by at least one frame")
    room = window - new_frames
    if room < MIN_CONTEXT:
        raise ValueError(f"at most {window - MIN_CONTEXT} new frames "
                         f"({(window - MIN_CONTEXT) / FPS:g} s) fit in one model window beside "
                         "the motion they continue")
    if len(features) < MIN_CONTEXT:
        raise ValueError(f"the motion has {len(features)} frames; at least {MIN_CONTEXT} "
                         "are needed to continue it")
    kept = min(room, len(features))
    context = slice(0, kept) if before else slice(len(features) - kept, len(features))
    total = kept + new_frames
    given = np.zeros((total, features.shape[1]), np.float32)
    known = np.zeros_like(given, dtype=bool)
    if before:
        given[new_frames:], known[new_frames:] = features[context], True
        start, end = 0, new_frames
    else:
        given[:kept], known[:kept] = features[context], True
        start, end = kept, total
    return Extension(given, known, start, end, context)


def join_extension(features: np.ndarray, generated: np.ndarray, extension: Extension,
                   before: bool) -> np.ndarray:
    """The whole motion: the original frames (exactly) and the generated ones before or
    after them (raw features (T + N, D))."""
    features = np.asarray(features, np.float32)
    new = generated[extension.start:extension.end].astype(np.float32)
    return np.concatenate([new, features] if before else [features, new], axis=0)


def open_end_weights(frames: int, start: int, end: int, blend: int) -> np.ndarray:
    """Foot clean-up weights (frames,) for generated frames [start, end) next to kept
    frames on one side only: 0 on kept frames, easing up to 1 over ``blend`` frames from
    the kept side, 1 up to the open end."""
    t = np.arange(frames, dtype=np.float64)
    inside = (t >= start) & (t < end)
    depth = (t - start + 1) if start > 0 else (end - t)
    x = np.clip(depth / (blend + 1.0), 0.0, 1.0)
    return np.where(inside, x * x * (3 - 2 * x), 0.0)
