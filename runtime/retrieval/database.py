"""AMD's retrieval database: (caption, script, motion window, length) rows of the training split.

For each script of a prompt, ``query`` returns the top-k rows by cosine similarity of script
embeddings, ties broken by length agreement; ``reference_motion`` lays the retrieved windows
out along time in script order, the reference motion ``m^{1:R}`` (method.md, "Retrieval
database"). Windows are raw (un-normalised) features; the caller normalises them with the
``mean``/``std`` stored alongside, so the database ships without the dataset.

On disk a folder holds ``database.safetensors`` (embeddings, the windows concatenated as
float16, offsets, lengths) and ``database.json`` (format version, row metadata, Mean/Std,
build settings, counts): plain arrays and text, nothing that runs code when read.

    python -m runtime build-db --dataset build/dataset --out build/database
    python -m runtime query-db --database build/database "walk forward" "wave with the right hand"
"""
from __future__ import annotations

import json
import warnings
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..data.dataset import MAX_MOTION_FRAMES, read_texts
from ..motion.features import Normalizer
from ..motion.skeleton import FPS
from ..text.text_encoder import EMBEDDING_DIM, shared_encoder

FORMAT_VERSION = 1
TENSORS_FILE, META_FILE = "database.safetensors", "database.json"
TENSOR_KEYS = ("script_embeddings", "caption_embeddings", "motions", "offsets", "lengths")
META_KEYS = ("format_version", "rows", "mean", "std", "settings", "counts")
# Similarities equal to six decimals are ties: MiniLM's float32 dot products carry about that
# much, and identical script texts (the common case) give bit-identical embeddings anyway.
TIE_DECIMALS = 6
# A top-1 cosine at or above this means the database holds the action; below it, the
# reference is some other motion and the user is told so. Measured on the shipped database
# (benchmarks/vocabulary.py: 46 in-vocabulary phrasings not in its own words, 28 actions it
# has no motion for): out-of-vocabulary scripts reach at most 0.617 ("do sit-ups" -> "sit
# down"; "cartwheel" 0.485, "play the guitar" 0.350), in-vocabulary ones are at 0.666 and
# above except 7 of 46 (0.39-0.58), 5 of which retrieve a wrong action anyway ("crouch
# down" -> "sit down", "do a spin" -> "turn"). 0.64 lies in the gap 0.617-0.666.
CLOSE_MATCH = 0.64


@dataclass(frozen=True)
class Row:
    motion_id: str
    caption: str
    script: str
    start: int  # feature frames of the stored window in the source motion
    end: int


@dataclass(frozen=True)
class Retrieved:
    row: int
    motion_id: str
    caption: str
    script: str
    similarity: float
    length: int
    query: str = ""   # the script it was retrieved for

    @property
    def close(self) -> bool:
        """Whether the row is the action asked for rather than the least unlike one."""
        return self.similarity >= CLOSE_MATCH


def vocabulary_notice(references: list[Retrieved]) -> str | None:
    """One line naming the scripts nothing in the database is close to, or None."""
    far = [r for r in references if not r.close]
    if not far:
        return None
    found = "; ".join(f"{r.query!r} (nearest {r.script!r}, cos {r.similarity:.2f})"
                      for r in far)
    return (f"nothing in the database is close to {found}: the model may not know "
            f"{'this action' if len(far) == 1 else 'these actions'}")


class MotionDatabase:
    def __init__(self, *, rows: list[Row], script_embeddings: np.ndarray,
                 caption_embeddings: np.ndarray, motions: np.ndarray, offsets: np.ndarray,
                 mean: np.ndarray, std: np.ndarray, settings: dict):
        self.rows, self.settings = rows, settings
        self.script_embeddings = script_embeddings    # (R, 384) float32, L2-normalised
        self.caption_embeddings = caption_embeddings  # (R, 384) float32, L2-normalised
        self.motions = motions                        # (sum of lengths, D) float16
        self.offsets = offsets                        # (R + 1,) int64
        self.lengths = np.diff(offsets)               # (R,) int64
        self.mean, self.std = mean, std               # (D,) float32 each

    @classmethod
    def build(cls, dataset_root: str | Path, out_dir: str | Path, **settings) -> "MotionDatabase":
        """``build_database`` under the class, next to ``load``."""
        return build_database(dataset_root, out_dir, **settings)

    def __len__(self) -> int:
        return len(self.rows)

    def window(self, row: int) -> np.ndarray:
        return self.motions[self.offsets[row]:self.offsets[row + 1]].astype(np.float32)  # (L, D)

    def unique_scripts(self) -> int:
        return len({r.script for r in self.rows})

    def query(self, scripts: list[str], k: int = 1,
              target_lengths: list[int] | None = None) -> list[list[Retrieved]]:
        """Top-k rows per script: highest cosine similarity of script embeddings first; among
        rows whose similarities agree to ``TIE_DECIMALS`` decimals, the length closest to the
        script's target length, then the lowest row index."""
        if k < 1:
            raise ValueError(f"k must be at least 1, got {k}")
        if target_lengths is not None and len(target_lengths) != len(scripts):
            raise ValueError(f"{len(target_lengths)} target lengths for {len(scripts)} scripts")
        if not self.rows:
            raise ValueError("the database has no rows")
        similarity = shared_encoder().encode(list(scripts)) @ self.script_embeddings.T  # (Q, R)
        results = []
        for q, sims in enumerate(similarity):
            gap = (np.abs(self.lengths - target_lengths[q]) if target_lengths is not None
                   else np.zeros(len(self.rows), np.int64))                    # (R,)
            # lexsort is stable and sorts by its last key first, so equal keys keep row order.
            order = np.lexsort((gap, -np.round(sims.astype(np.float64), TIE_DECIMALS)))[:k]
            results.append([self._retrieved(int(i), float(sims[i]), scripts[q])
                            for i in order])
        return results

    def reference_motion(self, scripts: list[str], total_frames: int, k: int = 1,
                         rng: np.random.Generator | None = None
                         ) -> tuple[np.ndarray, list[Retrieved]]:
        """The reference motion m^{1:R}, R = ``total_frames``, raw features (R, D).

        Each script (" + "-joined actions are one script) gets an equal share of the frames
        and one retrieved window fitted to it by ``fit_window``: the top-1 row, or with ``rng``
        one of the top-k drawn uniformly, so repeated samples see different references.
        """
        if not scripts:
            raise ValueError("reference_motion needs at least one script")
        if total_frames < len(scripts):
            raise ValueError(f"{total_frames} frames cannot hold {len(scripts)} scripts")
        edges = np.linspace(0, total_frames, len(scripts) + 1).round().astype(int)
        shares = np.diff(edges).tolist()
        hits = self.query(scripts, k=k, target_lengths=shares)
        chosen = [h[int(rng.integers(len(h)))] if rng is not None else h[0] for h in hits]
        parts = [fit_window(self.window(r.row), n) for r, n in zip(chosen, shares)]
        return np.concatenate(parts, axis=0), chosen                          # (R, D)

    def reference_layout(self, scripts: list[str], total_frames: int,
                         spans: list[tuple[int, int]], k: int = 1,
                         rng: np.random.Generator | None = None
                         ) -> tuple[np.ndarray, np.ndarray, list[Retrieved]]:
        """Like ``reference_motion``, each script's window fitted to its own [first, end)
        frames (``runtime.text.timing``) instead of an equal share: raw features (R, D), the
        mask (R,) of frames some span covers (the rest are zero, the model sees no
        reference there), and the rows chosen. Consecutive spans covering every frame give
        exactly ``reference_motion``'s layout."""
        if not scripts or len(spans) != len(scripts):
            raise ValueError(f"{len(spans)} spans for {len(scripts)} scripts")
        lengths = [end - first for first, end in spans]
        if min(lengths) < 1 or min(f for f, _ in spans) < 0 or max(e for _, e in spans) > total_frames:
            raise ValueError(f"spans {spans} do not fit in {total_frames} frames")
        hits = self.query(scripts, k=k, target_lengths=lengths)
        chosen = [h[int(rng.integers(len(h)))] if rng is not None else h[0] for h in hits]
        motion = np.zeros((total_frames, self.motions.shape[1]), np.float32)   # (R, D)
        mask = np.zeros(total_frames, bool)                                    # (R,)
        for r, (first, end) in zip(chosen, spans):
            motion[first:end] = fit_window(self.window(r.row), end - first)
            mask[first:end] = True
        return motion, mask, chosen

    def _retrieved(self, row: int, similarity: float, query: str = "") -> Retrieved:
        r = self.rows[row]
        return Retrieved(row, r.motion_id, r.caption, r.script, similarity,
                         int(self.lengths[row]), query)

    def known_actions(self) -> list[str]:
        """The scripts the database holds, the most represented first (then A to Z)."""
        counts: dict[str, int] = defaultdict(int)
        for row in self.rows:
            counts[row.script] += 1
        return sorted(counts, key=lambda script: (-counts[script], script))

    # ------------------------------------------------------------------ storage
    def save(self, folder: str | Path) -> None:
        from safetensors.numpy import save_file
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        save_file({"script_embeddings": self.script_embeddings,
                   "caption_embeddings": self.caption_embeddings,
                   "motions": self.motions, "offsets": self.offsets,
                   "lengths": self.lengths.astype(np.int64)}, str(folder / TENSORS_FILE),
                  metadata={"format": "amd-database"})
        meta = {"format_version": FORMAT_VERSION, "rows": [asdict(r) for r in self.rows],
                # float32 -> Python float is exact and JSON keeps 17 digits, so this round-trips.
                "mean": self.mean.tolist(), "std": self.std.tolist(),
                "settings": self.settings,
                "counts": {"rows": len(self), "unique_scripts": self.unique_scripts(),
                           "frames": int(len(self.motions))}}
        (folder / META_FILE).write_text(json.dumps(meta, indent=1), encoding="utf-8")

    @classmethod
    def load(cls, folder: str | Path) -> "MotionDatabase":
        """Strict: any missing, extra or inconsistent part is a ``ValueError`` naming the file."""
        from safetensors import SafetensorError
        from safetensors.numpy import load_file
        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"no database folder at {folder}")
        meta_path, tensor_path = folder / META_FILE, folder / TENSORS_FILE
        for path in (meta_path, tensor_path):
            if not path.is_file():
                raise FileNotFoundError(f"database file missing: {path}")
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ValueError(f"{meta_path} is not valid JSON ({error})") from None
        if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
            version = meta.get("format_version") if isinstance(meta, dict) else None
            raise ValueError(f"{meta_path}: database format version {version!r}, this code "
                             f"reads version {FORMAT_VERSION} (rebuild the database)")
        if missing := [key for key in META_KEYS if key not in meta]:
            raise ValueError(f"{meta_path}: missing keys {missing}")
        try:
            tensors = load_file(str(tensor_path))
        except (SafetensorError, OSError) as error:
            raise ValueError(f"{tensor_path} is corrupt ({error})") from None
        if set(tensors) != set(TENSOR_KEYS):
            raise ValueError(f"{tensor_path}: tensors {sorted(tensors)}, expected "
                             f"{sorted(TENSOR_KEYS)}")
        try:
            rows = [Row(**r) for r in meta["rows"]]
        except TypeError as error:
            raise ValueError(f"{meta_path}: malformed row ({error})") from None
        mean, std = np.asarray(meta["mean"], np.float32), np.asarray(meta["std"], np.float32)
        _check_consistent(tensor_path, tensors, len(rows), len(mean))
        return cls(rows=rows, script_embeddings=tensors["script_embeddings"],
                   caption_embeddings=tensors["caption_embeddings"],
                   motions=tensors["motions"], offsets=tensors["offsets"], mean=mean, std=std,
                   settings=meta["settings"])


def _check_consistent(path: Path, t: dict[str, np.ndarray], rows: int, dim: int) -> None:
    offsets = t["offsets"]
    if offsets.shape != (rows + 1,) or offsets.dtype != np.int64 or offsets[0] != 0 or \
            np.any(np.diff(offsets) < 1):
        raise ValueError(f"{path}: offsets are not {rows + 1} increasing int64 from 0")
    expected = {"script_embeddings": ((rows, EMBEDDING_DIM), np.float32),
                "caption_embeddings": ((rows, EMBEDDING_DIM), np.float32),
                "motions": ((int(offsets[-1]), dim), np.float16),
                "lengths": ((rows,), np.int64)}
    for key, (shape, dtype) in expected.items():
        if t[key].shape != shape or t[key].dtype != dtype:
            raise ValueError(f"{path}: {key} is {t[key].dtype}{list(t[key].shape)}, expected "
                             f"{np.dtype(dtype)}{list(shape)} for {rows} rows")
    if not np.array_equal(np.diff(offsets), t["lengths"]):
        raise ValueError(f"{path}: lengths disagree with offsets")


def fit_window(window: np.ndarray, frames: int) -> np.ndarray:
    """``window`` (L, D) to exactly ``frames`` frames.

    Too long: the centred crop, whose middle is the most typical part of the action (a
    composite's span edges are blends into its neighbours). Too short: looped, not resampled:
    every frame stays a captured frame at captured speed, while stretching time would slow
    the action down and leave its velocity channels off by the stretch factor; the seam is a
    single-frame jump that the diffusion model smooths over anyway.
    """
    if len(window) >= frames:
        start = (len(window) - frames) // 2
        return window[start:start + frames]                                   # (frames, D)
    return window[np.arange(frames) % len(window)]                            # (frames, D)


# ---------------------------------------------------------------------- building

def build_database(dataset_root: str | Path, out_dir: str | Path, *, split: str = "train",
                   max_rows_per_script: int = 16, max_window: int = MAX_MOTION_FRAMES, seed: int = 0,
                   progress: bool = True,
                   decompose: Callable[[str], list[str]] | None = None) -> MotionDatabase:
    """Build from ``split`` of a HumanML3D-layout folder, save to ``out_dir`` and return it.

    One row per (motion, script span), keeping the first caption: all captions of a motion
    share its scripts. A dataset without ``scripts/`` uses each caption (or ``decompose``'s
    pieces of it, splitting its frames evenly) as its scripts. Scripts with more than
    ``max_rows_per_script`` rows keep a seeded random subset: "walk forward" alone has
    thousands, and more copies of one action add size, not coverage.
    """
    from tqdm import tqdm
    if max_rows_per_script < 1 or max_window < 1:
        raise ValueError("max_rows_per_script and max_window must be at least 1")
    root = Path(dataset_root)
    split_file = root / f"{split}.txt"
    if not split_file.is_file():
        raise FileNotFoundError(f"{split_file} not found: is {root} a dataset folder?")
    normalizer = Normalizer.load(root)
    spans_file = root / "script_spans.json"
    spans = json.loads(spans_file.read_text()) if spans_file.is_file() else None
    if spans is None and (root / "scripts").is_dir():
        warnings.warn(f"{spans_file} missing: each motion's scripts split its frames evenly")

    candidates: list[Row] = []
    seen: set[tuple] = set()
    for motion_id in tqdm(split_file.read_text().split(), desc="database", unit="motion",
                          disable=not progress):
        path = root / "new_joint_vecs" / f"{motion_id}.npy"
        if not path.is_file():
            continue  # HumanML3D's split files list a few ids it has no motion for
        frames = np.load(path, mmap_mode="r").shape[0]
        for row in _script_rows(root, motion_id, frames, spans, decompose, max_window):
            key = (row.motion_id, row.start, row.end, row.script)
            if key not in seen:
                seen.add(key)
                candidates.append(row)
    rows = _cap_per_script(candidates, max_rows_per_script, seed)

    windows = _read_windows(root, rows)
    encoder = shared_encoder()
    settings = {"dataset": str(root), "split": split, "max_rows_per_script": max_rows_per_script,
                "max_window": max_window, "seed": seed, "decompose": decompose is not None,
                "spans": "script_spans.json" if spans is not None else "even",
                "encoder": "all-MiniLM-L6-v2", "candidate_rows": len(candidates)}
    database = MotionDatabase(
        rows=rows,
        script_embeddings=encoder.encode([r.script for r in rows]),           # (R, 384)
        caption_embeddings=encoder.encode([r.caption for r in rows]),         # (R, 384)
        motions=(np.concatenate(windows).astype(np.float16) if windows
                 else np.zeros((0, len(normalizer.mean)), np.float16)),        # (sum L, D)
        offsets=np.concatenate([[0], np.cumsum([len(w) for w in windows])]).astype(np.int64),
        mean=normalizer.mean.astype(np.float32), std=normalizer.std.astype(np.float32),
        settings=settings)
    database.save(out_dir)
    return database


def _script_rows(root: Path, motion_id: str, frames: int, spans: dict | None,
                 decompose: Callable[[str], list[str]] | None, max_window: int) -> list[Row]:
    rows = []
    for record in read_texts(root, motion_id):
        if record.scripts is not None:
            scripts = record.scripts
            if spans is not None:
                if motion_id not in spans:
                    raise ValueError(f"{root / 'script_spans.json'} has no spans for {motion_id}")
                pieces = [tuple(s) for s in spans[motion_id]]
                if len(pieces) != len(scripts):
                    raise ValueError(f"{motion_id}: {len(pieces)} script spans for "
                                     f"{len(scripts)} scripts")
            else:
                pieces = _even_spans(0, frames, len(scripts))
        else:
            start, end = 0, frames
            if record.end > record.start:  # HumanML3D's sub-motion captions, in seconds
                start, end = int(record.start * FPS), min(int(record.end * FPS), frames)
            scripts = tuple(decompose(record.caption)) if decompose else (record.caption,)
            pieces = _even_spans(start, end, len(scripts))
        for script, (start, end) in zip(scripts, pieces):
            start, end = max(0, int(start)), min(frames, int(end))
            if end - start > max_window:
                start += (end - start - max_window) // 2  # centred, as in fit_window
                end = start + max_window
            if end > start and script.strip():
                rows.append(Row(motion_id, record.caption, script.strip(), start, end))
    return rows


def _even_spans(start: int, end: int, count: int) -> list[tuple[int, int]]:
    edges = np.linspace(start, end, count + 1).round().astype(int)
    return list(zip(edges[:-1].tolist(), edges[1:].tolist()))


def _cap_per_script(rows: list[Row], cap: int, seed: int) -> list[Row]:
    by_script: dict[str, list[int]] = defaultdict(list)
    for i, row in enumerate(rows):
        by_script[row.script].append(i)
    rng = np.random.default_rng(seed)
    keep: list[int] = []
    for indices in by_script.values():  # first-appearance order: the draw is reproducible
        keep += indices if len(indices) <= cap else rng.choice(indices, cap, replace=False).tolist()
    return [rows[i] for i in sorted(keep)]


def _read_windows(root: Path, rows: list[Row]) -> list[np.ndarray]:
    windows, cached_id, motion = [], None, None
    for row in rows:  # rows of one motion are adjacent: each file is read once
        if row.motion_id != cached_id:
            cached_id = row.motion_id
            motion = np.load(root / "new_joint_vecs" / f"{row.motion_id}.npy")
        windows.append(np.asarray(motion[row.start:row.end], np.float32))     # (L, D)
    return windows


def size_on_disk(folder: str | Path) -> int:
    """Bytes of a database folder's two files."""
    return sum((Path(folder) / name).stat().st_size for name in (TENSORS_FILE, META_FILE))
