"""Every take's 20 fps joints and labels in one small file, for a machine without the raw mocap.

A GPU machine gets a copy of the repository only (64 MiB with what it carries): the mocap
archives (102 MB) and the built dataset (1.4 GB) do not fit, but the takes' joints at 20 fps
do once quantised to 0.5 mm and coded as frame-to-frame differences, which LZMA packs into
10 MB (3,140 takes, 286,264 frames). ``build-dataset --take-pack`` builds the same dataset
from such a pack as from the archives (captions, composites, mirrors and features are all
derived from these joints and labels), to 0.5 mm in the joints: the features move by 0.8%
of their standard deviation on average.

Layout: an LZMA-compressed ``.npz`` of ``starts`` (takes, 66) int32 and ``deltas`` (sum of
frames, 66) int16, both in units of ``QUANTUM`` metres (each take's first frame, then its
frame-to-frame differences, 0 on the first frame), ``lengths`` (takes,) int64 and ``takes``
(a JSON list of each take's labels).
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..packed_file import read_packed, write_packed
from .sources import Take

QUANTUM = 5e-4      # metres: 0.5 mm, about mocap marker noise
_FORMAT = 1
_LABELS = ("take_id", "source", "skip_frames", "content", "style", "description")


def write_take_pack(takes: list[Take], joints_of: dict[str, np.ndarray], path: Path) -> dict:
    """Pack the takes that have joints; returns {"takes": n, "frames": f, "bytes": b}."""
    kept = [t for t in takes if t.take_id in joints_of]
    quantised = [np.round(np.asarray(joints_of[t.take_id], np.float64) / QUANTUM).astype(np.int64)
                 .reshape(len(joints_of[t.take_id]), -1) for t in kept]          # (T, 66) each
    deltas = [np.diff(q, axis=0, prepend=q[:1]) for q in quantised]              # (T, 66) each
    stacked = np.concatenate(deltas) if deltas else np.zeros((0, 66), np.int64)
    if np.abs(stacked).max(initial=0) > np.iinfo(np.int16).max:
        limit = np.iinfo(np.int16).max * QUANTUM
        raise ValueError(f"a take's joint moves more than {limit:.1f} m in one frame; the "
                         f"pack's int16 differences in {QUANTUM * 1e3:g} mm cannot hold it")
    starts = np.array([q[0] for q in quantised], np.int32).reshape(len(kept), 66)
    labels = [{k: v for k, v in asdict(t).items() if k in _LABELS} for t in kept]
    # Transposed so each joint coordinate's differences lie together: LZMA finds the runs.
    size = write_packed(path, "takes", {"format": _FORMAT, "quantum": QUANTUM, "takes": labels},
                        {"starts": starts,
                         "deltas": np.ascontiguousarray(stacked.astype(np.int16).T),
                         "lengths": np.array([len(d) for d in deltas], np.int64)})
    return {"takes": len(kept), "frames": int(stacked.shape[0]), "bytes": size}


def read_take_pack(path: Path) -> tuple[list[Take], dict[str, np.ndarray], str]:
    """(takes, {take_id: joints (T, 22, 3) float32}, the pack's digest)."""
    header, packed, digest = read_packed(path, "takes", "take pack", _FORMAT)
    starts = packed["starts"].astype(np.int64)                                   # (N, 66)
    deltas = packed["deltas"].T.astype(np.int64)                                 # (F, 66)
    lengths = packed["lengths"]
    takes, joints_of = [], {}
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    for label, first, start, end in zip(header["takes"], starts, offsets[:-1], offsets[1:]):
        take = Take(path=path, **label)
        positions = (first + np.cumsum(deltas[start:end], axis=0)) * header["quantum"]  # (T, 66)
        takes.append(take)
        joints_of[take.take_id] = positions.reshape(-1, 22, 3).astype(np.float32)
    return takes, joints_of, digest
