"""Reading a motion dataset in the HumanML3D layout: ours, HumanML3D itself or KIT-ML.

The skeleton and feature layout follow from the feature width (263: 22 joints, 251: 21),
so a user who has the real HumanML3D or KIT-ML folders trains on them unchanged. Captions
with a time span (HumanML3D's ``#start#end`` in seconds) become their own sub-motion, as
in HumanML3D's loader. ``scripts/`` is ours; a dataset without it gives ``scripts=None``
and the training code decomposes those captions itself.
"""
from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .captions import SCRIPT_SEPARATOR
from ..motion.features import FeatureLayout, Normalizer
from ..motion.skeleton import FPS, Skeleton, skeleton_for

# HumanML3D's longest motion (9.8 s): the loader crops to it, composites fit in it, the
# database's reference windows and the evaluator's motions are at most this long.
MAX_MOTION_FRAMES = 196




@dataclass(frozen=True)
class TextRecord:
    caption: str
    tokens: tuple[str, ...]
    scripts: tuple[str, ...] | None
    start: float
    end: float


@dataclass(frozen=True)
class MotionSample:
    motion_id: str
    features: np.ndarray        # (T, D), normalised when the dataset normalises
    text: TextRecord
    length: int


def parse_text_line(line: str) -> TextRecord:
    fields = line.rstrip("\n").split("#")
    if len(fields) < 4:
        raise ValueError(f"text line needs caption#tokens#start#end, got {line!r}")
    caption, tokens = fields[0].strip(), tuple(fields[1].split())
    start, end = (float(v) if v.strip() not in ("", "nan") else 0.0 for v in fields[2:4])
    return TextRecord(caption, tokens, None, start, end)


def read_texts(folder: Path, motion_id: str) -> list[TextRecord]:
    lines = [l for l in (folder / "texts" / f"{motion_id}.txt").read_text(
        encoding="utf-8").splitlines() if l.strip()]
    records = [parse_text_line(l) for l in lines]
    script_file = folder / "scripts" / f"{motion_id}.txt"
    if script_file.is_file():
        script_lines = script_file.read_text(encoding="utf-8").splitlines()
        if len(script_lines) != len(records):
            raise ValueError(f"{script_file}: {len(script_lines)} script lines for "
                             f"{len(records)} captions")
        records = [TextRecord(r.caption, r.tokens, tuple(s.split(SCRIPT_SEPARATOR)), r.start,
                              r.end) for r, s in zip(records, script_lines)]
    return records


class MotionDataset:
    """One split of a HumanML3D-layout folder, as (motion window, one caption) samples."""

    def __init__(self, root: str | Path, split: str = "train", *, normalize: bool = True,
                 min_length: int = 20, max_length: int = MAX_MOTION_FRAMES, fps: float = FPS):
        self.root = Path(root)
        split_file = self.root / f"{split}.txt"
        if not split_file.is_file():
            raise FileNotFoundError(f"{split_file} not found: is {self.root} a dataset folder?")
        self.normalizer = Normalizer.load(self.root)
        self.layout = FeatureLayout.for_dim(len(self.normalizer.mean))
        self.skeleton: Skeleton = skeleton_for(self.layout.num_joints)
        self.normalize, self.max_length = normalize, max_length
        self.entries: list[tuple[str, np.ndarray, TextRecord]] = []
        for motion_id in split_file.read_text().split():
            path = self.root / "new_joint_vecs" / f"{motion_id}.npy"
            if not path.is_file():
                continue  # HumanML3D's split files list a few ids it has no motion for
            motion = np.load(path)
            if motion.shape[-1] != self.layout.dim:
                raise ValueError(f"{path}: {motion.shape[-1]} features, expected {self.layout.dim}")
            for record in read_texts(self.root, motion_id):
                segment = motion
                if record.end > record.start:
                    segment = motion[int(record.start * fps):int(record.end * fps)]
                if len(segment) >= min_length:
                    self.entries.append((motion_id, segment, record))

    def __len__(self) -> int:
        return len(self.entries)

    def first_caption_indices(self) -> list[int]:
        """Each distinct motion's first entry (its first caption), in entry order."""
        first: dict[str, int] = {}
        for index, (motion_id, _, _) in enumerate(self.entries):
            first.setdefault(motion_id, index)
        return sorted(first.values())

    def __getitem__(self, index: int) -> MotionSample:
        return self._sample(index, None)

    def random_window(self, index: int, rng: random.Random) -> MotionSample:
        """A random crop of at most ``max_length`` frames (for training)."""
        return self._sample(index, rng)

    def _sample(self, index: int, rng: random.Random | None) -> MotionSample:
        motion_id, motion, record = self.entries[index]
        if len(motion) > self.max_length:
            start = rng.randrange(len(motion) - self.max_length + 1) if rng else 0
            motion = motion[start:start + self.max_length]
        features = self.normalizer.normalize(motion) if self.normalize else motion
        return MotionSample(motion_id, features.astype(np.float32), record, len(motion))
