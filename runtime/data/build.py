"""Build a HumanML3D-layout training set from the real mocap in ../shared/data.

Output (the standard layout, so HumanML3D's own loaders read it too):
``new_joint_vecs/ID.npy`` (T-1, 263) features, ``new_joints/ID.npy`` (T-1, 22, 3) joints
recovered from them (as HumanML3D stores them), ``texts/ID.txt`` lines
``caption#tokens#0.0#0.0``, ``Mean.npy``/``Std.npy`` (train split only),
``train.txt``/``val.txt``/``test.txt``/``complex.txt``/``all.txt``; plus ``scripts/ID.txt``
(each caption's anatomical scripts, line for line), ``script_spans.json`` (the feature
frames of each script, shared by all captions of a motion), ``stats.json`` and
``ATTRIBUTION.md``.

Items: every take (Bandai-Namco clip or CMU trial), its mirror ("M" prefix, left/right
swapped in the text too: HumanML3D's augmentation) and composites of 2-4 Bandai clips of
one split joined by ``runtime.data.transitions`` with their composite captions and scripts.

Splits are drawn per take, stratified by content, before anything is derived from the
takes, so a test take's clip, mirror and composites are all in test. ``complex`` is the
test composites whose captions have the most scripts (at most the top quartile of them by
script count, at least 3 scripts: the paper's SLCD, long and compositional texts).
"""
from __future__ import annotations

import hashlib
import json
import random
import shutil
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .dataset import MAX_MOTION_FRAMES
from .captions import Caption, bandai_captions, cmu_captions, composite_caption, mirror_caption
from ..motion.features import Normalizer, extract_features, recover_joints
from .mocap import load_mocap
from ..motion.skeleton import FPS, mirror_joints
from .sources import ATTRIBUTION, Take, all_takes, cache_dir, extract_archives
from .take_pack import read_take_pack, write_take_pack
from .transitions import join_clips

BUILD_VERSION = 1  # bump when the outputs of the same inputs change

# The build is reused only if the code that shapes its outputs is unchanged too (paths
# relative to runtime/; the hash is of their contents).
_RUNTIME = Path(__file__).resolve().parents[1]
_JOINT_MODULES = ("motion/bvh.py", "data/mocap.py", "data/sources.py")
_OUTPUT_MODULES = _JOINT_MODULES + ("data/captions.py", "data/lexicon.py", "motion/features.py",
                                    "motion/quaternion.py", "motion/skeleton.py",
                                    "data/transitions.py", "data/build.py")


@lru_cache(maxsize=None)
def _code_hash(modules: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for name in modules:
        digest.update((_RUNTIME / name).read_bytes())
    return digest.hexdigest()[:16]

# Contents whose clips repeat a cycle, so any window of at least a second and a half still
# shows the labelled action; composites may trim these to fit in one model window.
CYCLIC_CONTENTS = {"walk", "run", "dash", "walk-back", "walk-left", "walk-right",
                   "wave-both-hands", "wave-left-hand", "wave-right-hand", "dance-short",
                   "dance-long", "byebye"}


@dataclass(frozen=True)
class BuildConfig:
    shared_data: Path
    out_dir: Path
    seed: int = 0
    captions_per_clip: int = 3
    test_fraction: float = 0.15
    val_fraction: float = 0.05
    composites_per_take: float = 0.5    # composites per atomic Bandai take of the split
    min_frames: int = 20                # 1 s at 20 fps; shorter takes are dropped
    max_composite_frames: int = MAX_MOTION_FRAMES  # 9.8 s
    blend_frames: int = 10
    min_trim_frames: int = 30
    limit_per_source: int | None = None  # a small build for tests and quick looks
    workers: int = 2
    takes_filter: tuple[str, ...] = field(default=())  # only takes whose id contains one
    # The takes from a pack (``runtime.data.take_pack``) instead of the archives in
    # shared_data: how a machine without the raw mocap builds the dataset.
    take_pack: Path | None = None

    def fingerprint(self) -> str:
        d = asdict(self)
        d.pop("workers")
        d["shared_data"] = d["out_dir"] = d["take_pack"] = ""
        d["version"] = BUILD_VERSION
        d["code"] = _code_hash(_OUTPUT_MODULES)
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


MIRROR_PREFIX = "M"  # HumanML3D's name for a mirrored copy: "M" + the motion's id


def unmirrored_id(motion_id: str) -> str:
    """The id of the motion a mirrored copy was made from (itself if not mirrored)."""
    return motion_id[len(MIRROR_PREFIX):] if motion_id.startswith(MIRROR_PREFIX) else motion_id


@dataclass
class Item:
    item_id: str
    split: str
    joints: np.ndarray          # (T, 22, 3) at 20 fps, before feature extraction
    captions: list[Caption]
    kind: str                   # "clip" | "mirror" | "composite"
    # Frame span of each joined clip and how many of the scripts it carries (one part for
    # a plain clip); the retrieval database cuts its reference windows with these.
    parts: list[tuple[int, int, int]] = field(default_factory=list)  # (start, end, scripts)

    def script_spans(self) -> list[tuple[int, int]]:
        """(start, end) feature frames of every script, in script order.

        Each part's span is shared evenly among its scripts (a "walk forward | turn left"
        clip: first half, second half), the best the labels allow.
        """
        parts = self.parts or [(0, len(self.joints), len(self.captions[0].scripts))]
        last = len(self.joints) - 1  # features have one frame fewer than joints
        spans = []
        for start, end, count in parts:
            edges = np.linspace(start, min(end, last), count + 1).round().astype(int)
            spans += [(int(a), int(max(b, a + 1))) for a, b in zip(edges[:-1], edges[1:])]
        return spans


# ---------------------------------------------------------------- takes and their joints

def _stable_seed(*parts) -> int:
    return int(hashlib.sha256("/".join(map(str, parts)).encode()).hexdigest()[:12], 16)


def select_takes(takes: list[Take], config: BuildConfig) -> list[Take]:
    if config.takes_filter:
        takes = [t for t in takes if any(key in t.take_id for key in config.takes_filter)]
    if config.limit_per_source is None:
        return takes
    chosen: list[Take] = []
    for source in sorted({t.source for t in takes}):
        pool = [t for t in takes if t.source == source]
        rng = random.Random(_stable_seed(config.seed, "limit", source))
        rng.shuffle(pool)
        chosen += sorted(pool[:config.limit_per_source], key=lambda t: t.take_id)
    return chosen


def assign_splits(takes: list[Take], config: BuildConfig) -> dict[str, str]:
    """take_id -> split, stratified by content (Bandai) or source (CMU), seeded."""
    groups: dict[str, list[Take]] = defaultdict(list)
    for take in takes:
        groups[take.content or take.source].append(take)
    split = {}
    for key in sorted(groups):
        members = sorted(groups[key], key=lambda t: t.take_id)
        random.Random(_stable_seed(config.seed, "split", key)).shuffle(members)
        n_test = int(round(config.test_fraction * len(members)))
        n_val = int(round(config.val_fraction * len(members)))
        if len(members) >= 3:
            n_test = max(n_test, 1)
        for i, take in enumerate(members):
            split[take.take_id] = "test" if i < n_test else "val" if i < n_test + n_val else "train"
    return split


def _joints_cache_path(take: Take) -> Path:
    return cache_dir() / "joints" / f"{take.take_id}.npz"


def _take_stamp(take: Take) -> str:
    stat = take.path.stat()
    return f"{stat.st_size}:{int(stat.st_mtime)}:{take.skip_frames}:{_code_hash(_JOINT_MODULES)}"


def load_take_joints(take: Take) -> tuple[str, np.ndarray | None, str]:
    """(take_id, joints at 20 fps or None, error). Cached per source file."""
    path = _joints_cache_path(take)
    stamp = _take_stamp(take)
    if path.is_file():
        with np.load(path) as cached:
            if str(cached["stamp"]) == stamp:
                return take.take_id, cached["joints"], ""
    try:
        joints = load_mocap(take.path, skip_frames=take.skip_frames).joints.astype(np.float32)
    except ValueError as error:
        return take.take_id, None, str(error)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, joints=joints, stamp=np.array(stamp))
    tmp.replace(path)
    return take.take_id, joints, ""


# Below this many jobs a build maps in its own process: starting workers (each imports
# torch, seconds apiece) costs more than the few takes or motions of a test's build.
PARALLEL_FROM = 64


@contextmanager
def _mapper(workers: int, jobs: int):
    """``map`` over worker processes started fresh ("spawn": a process forked from one
    whose torch threads have run can wait forever on a lock it inherited; a build inside
    the test session hung that way in the features' torch calls), or the built-in ``map``
    for one worker or a few jobs. The results are the same either way, in order."""
    if workers <= 1 or jobs < PARALLEL_FROM:
        yield lambda fn, *iterables, chunksize=1: map(fn, *iterables)
        return
    import multiprocessing
    with ProcessPoolExecutor(max_workers=workers,
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool.map


def read_takes(takes: list[Take], workers: int, progress: bool = True
               ) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """({take_id: joints at 20 fps}, {take_id: why it could not be read}), in parallel."""
    from tqdm import tqdm
    joints_of, errors = {}, {}
    with _mapper(workers, len(takes)) as parallel_map:
        results = parallel_map(load_take_joints, takes, chunksize=8)
        for take_id, joints, error in tqdm(results, total=len(takes), desc="reading mocap",
                                           disable=not progress, unit="take"):
            if joints is None:
                errors[take_id] = error
            else:
                joints_of[take_id] = joints
    return joints_of, errors


def pack_takes(shared_data: Path, path: Path, workers: int = 2, progress: bool = True) -> dict:
    """Every readable take of the archives into one take pack (``runtime.data.take_pack``)."""
    takes = all_takes(extract_archives(shared_data))
    joints_of, errors = read_takes(takes, workers, progress)
    summary = write_take_pack(takes, joints_of, path)
    summary["unreadable"] = errors
    return summary


# ---------------------------------------------------------------- captions and composites

def take_captions(take: Take, config: BuildConfig) -> list[Caption]:
    rng = random.Random(_stable_seed(config.seed, "caption", take.take_id))
    if take.source == "bandai":
        return bandai_captions(take.content, take.style, rng, config.captions_per_clip)
    return cmu_captions(take.description, rng, config.captions_per_clip)


def _trim(joints: np.ndarray, content: str, target: int, rng: random.Random) -> np.ndarray:
    if content not in CYCLIC_CONTENTS or len(joints) <= target:
        return joints
    start = rng.randrange(0, len(joints) - target + 1)
    return joints[start:start + target]


def make_composites(split: str, clips: list[tuple[Take, np.ndarray, list[Caption]]],
                    count: int, config: BuildConfig) -> list[Item]:
    """``count`` composites of 2-4 clips of one split, same performer style where possible."""
    by_style: dict[tuple[str, str], list[int]] = defaultdict(list)
    for i, (take, _, _) in enumerate(clips):
        by_style[(take.take_id[:3], take.style)].append(i)
    items: list[Item] = []
    attempt = 0
    while len(items) < count and attempt < count * 20 and clips:
        attempt += 1
        rng = random.Random(_stable_seed(config.seed, "composite", split, attempt))
        n = rng.choice((2, 3, 3, 4))
        first = rng.randrange(len(clips))
        pool = by_style[(clips[first][0].take_id[:3], clips[first][0].style)]
        chosen = [first]
        while len(chosen) < n:
            previous = clips[chosen[-1]][0].content
            options = [i for i in pool if clips[i][0].content != previous and i not in chosen]
            if not options:
                break
            chosen.append(rng.choice(options))
        if len(chosen) < 2:
            continue
        budget = config.max_composite_frames + config.blend_frames * (len(chosen) - 1)
        share = max(config.min_trim_frames, budget // len(chosen))
        parts = [_trim(clips[i][1], clips[i][0].content, share, rng) for i in chosen]
        if sum(len(p) for p in parts) > budget or min(len(p) for p in parts) <= 2 * config.blend_frames:
            continue
        joints, spans = join_clips(parts, config.blend_frames)
        captions = [composite_caption([rng.choice(clips[i][2]) for i in chosen], rng)
                    for _ in range(config.captions_per_clip)]
        part_scripts = [len(clips[i][2][0].scripts) for i in chosen]
        items.append(Item(f"cmp_{split}_{len(items):05d}", split, joints, captions, "composite",
                          [(a, b, n) for (a, b), n in zip(spans, part_scripts)]))
    return items


# ---------------------------------------------------------------- writing

def _write_item(out: Path, item_id: str, joints: np.ndarray, captions: list[Caption]) -> int:
    """Write one motion's features, joints, texts and scripts; returns its feature frames."""
    features = extract_features(joints)
    np.save(out / "new_joint_vecs" / f"{item_id}.npy", features)
    np.save(out / "new_joints" / f"{item_id}.npy", recover_joints(features).astype(np.float32))
    (out / "texts" / f"{item_id}.txt").write_text(
        "\n".join(c.text_line() for c in captions) + "\n", encoding="utf-8")
    (out / "scripts" / f"{item_id}.txt").write_text(
        "\n".join(c.script_line() for c in captions) + "\n", encoding="utf-8")
    return len(features)


def _summary(values: list[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"count": 0}
    return {"count": int(a.size), "mean": round(float(a.mean()), 2), "min": float(a.min()),
            "max": float(a.max())}


def build_dataset(config: BuildConfig, progress: bool = True) -> dict:
    """Build (or reuse) the dataset in ``config.out_dir``; returns its statistics."""
    from tqdm import tqdm

    started = time.time()
    out = Path(config.out_dir)
    packed: dict[str, np.ndarray] | None = None
    if config.take_pack is not None:
        in_pack, packed, digest = read_take_pack(config.take_pack)
        takes = select_takes(in_pack, config)
        stamps = {t.take_id: f"pack:{digest}" for t in takes}
    else:
        takes = select_takes(all_takes(extract_archives(config.shared_data)), config)
        stamps = {t.take_id: _take_stamp(t) for t in takes}
    if not takes:
        raise ValueError("no takes selected: check the data folder and the filters")
    manifest_key = hashlib.sha256(json.dumps([config.fingerprint(), stamps],
                                             sort_keys=True).encode()).hexdigest()
    manifest = out / "manifest.json"
    if manifest.is_file() and json.loads(manifest.read_text()).get("key") == manifest_key:
        stats = json.loads((out / "stats.json").read_text())
        stats["reused"] = True
        return stats

    split_of = assign_splits(takes, config)
    if packed is None:
        loaded, errors = read_takes(takes, config.workers, progress)
    else:
        loaded, errors = {t.take_id: packed[t.take_id] for t in takes}, {}
    joints_of: dict[str, np.ndarray] = {}
    for take_id, joints in loaded.items():
        if len(joints) < config.min_frames:
            errors[take_id] = f"shorter than {config.min_frames} frames"
        else:
            joints_of[take_id] = joints.astype(np.float64)

    items: list[Item] = []
    per_split: dict[str, list[tuple[Take, np.ndarray, list[Caption]]]] = defaultdict(list)
    for take in takes:
        if take.take_id not in joints_of:
            continue
        joints, captions = joints_of[take.take_id], take_captions(take, config)
        split = split_of[take.take_id]
        items.append(Item(take.take_id, split, joints, captions, "clip"))
        if take.source == "bandai":
            per_split[split].append((take, joints, captions))
    for split in ("train", "val", "test"):
        count = int(round(config.composites_per_take * len(per_split[split])))
        items += make_composites(split, per_split[split], count, config)
    items += [Item(MIRROR_PREFIX + it.item_id, it.split, mirror_joints(it.joints),
                   [mirror_caption(c) for c in it.captions], "mirror", it.parts)
              for it in list(items)]

    staging = out.with_name(out.name + ".building")
    if staging.exists():
        shutil.rmtree(staging)
    for sub in ("new_joint_vecs", "new_joints", "texts", "scripts"):
        (staging / sub).mkdir(parents=True)
    split_ids = defaultdict(list)
    script_counts: dict[str, int] = {}
    frames: dict[str, int] = {}
    with _mapper(config.workers, len(items)) as parallel_map:
        lengths = parallel_map(_write_item, [staging] * len(items), [it.item_id for it in items],
                           [it.joints for it in items], [it.captions for it in items],
                           chunksize=16)
        for item, length in tqdm(zip(items, lengths), total=len(items), desc="writing features",
                                 disable=not progress, unit="motion"):
            split_ids[item.split].append(item.item_id)
            script_counts[item.item_id] = max(len(c.scripts) for c in item.captions)
            frames[item.item_id] = length
    train_features = [np.load(staging / "new_joint_vecs" / f"{i}.npy")
                      for i in split_ids["train"]]
    spans = {item.item_id: item.script_spans() for item in items}
    (staging / "script_spans.json").write_text(json.dumps(spans, separators=(",", ":")))
    Normalizer.fit(train_features or [np.load(staging / "new_joint_vecs" / f"{items[0].item_id}.npy")]).save(staging)

    composite_tests = [i for i in split_ids["test"] if unmirrored_id(i).startswith("cmp_")]
    complex_min = complex_threshold([script_counts[i] for i in composite_tests])
    split_ids["complex"] = [i for i in composite_tests if script_counts[i] >= complex_min]
    split_ids["all"] = [it.item_id for it in items]
    for split in ("train", "val", "test", "complex", "all"):
        ids = sorted(split_ids[split])
        (staging / f"{split}.txt").write_text("".join(f"{i}\n" for i in ids))
    (staging / "ATTRIBUTION.md").write_text(_attribution(takes))

    kinds = defaultdict(list)
    for item in items:
        kinds[item.kind].append(item)
    captions_all = [c for it in items for c in it.captions]
    stats = {
        "takes": len(takes), "takes_used": len(joints_of), "takes_dropped": errors,
        "items": len(items), "by_kind": {k: len(v) for k, v in sorted(kinds.items())},
        "hours": round(sum(frames.values()) / FPS / 3600, 3),
        "hours_source_clips": round(sum(frames[it.item_id] for it in kinds["clip"]) / FPS / 3600, 3),
        "captions": len(captions_all),
        "scripts_per_caption": _summary([len(c.scripts) for c in captions_all]),
        "frames_per_item": _summary(list(frames.values())),
        "frames_per_kind": {k: _summary([frames[it.item_id] for it in v]) for k, v in kinds.items()},
        "splits": {k: len(v) for k, v in sorted(split_ids.items())},
        "complex_min_scripts": complex_min,
        "build_seconds": round(time.time() - started, 1),
        "config": {k: str(v) for k, v in asdict(config).items()},
    }
    (staging / "stats.json").write_text(json.dumps(stats, indent=2))
    (staging / "manifest.json").write_text(json.dumps({"key": manifest_key}, indent=2))
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    stats["reused"] = False
    return stats


def complex_threshold(counts: list[int], share: float = 0.25, floor: int = 3) -> int:
    """Fewest scripts a complex motion has: the smallest count that at most ``share`` of
    the test composites reach (the top quartile by script count), never below ``floor``."""
    a = np.asarray(counts)
    for value in sorted(set(counts)):
        if value >= floor and (a >= value).mean() <= share:
            return int(value)
    return int(max(floor, a.max())) if a.size else floor


def _attribution(takes: list[Take]) -> str:
    sources = sorted({t.source for t in takes})
    lines = ["# Attribution", "", "This dataset is derived from:", ""]
    lines += [f"- {ATTRIBUTION[s]}" for s in sources]
    if "bandai" in sources:
        lines += ["", "Anything derived from the Bandai Namco data, models trained on it included, "
                  "is for non-commercial use only (CC BY-NC 4.0)."]
    return "\n".join(lines) + "\n"


def format_stats(stats: dict) -> str:
    spc, fpi = stats["scripts_per_caption"], stats["frames_per_item"]
    rows = [
        ("takes read / used", f"{stats['takes']} / {stats['takes_used']}"),
        ("motions (clips, mirrors, composites)",
         f"{stats['items']} ({', '.join(f'{k} {v}' for k, v in stats['by_kind'].items())})"),
        ("hours (all motions / source clips)", f"{stats['hours']} / {stats['hours_source_clips']}"),
        ("captions", str(stats["captions"])),
        ("scripts per caption (mean, min-max)", f"{spc['mean']}, {spc['min']:.0f}-{spc['max']:.0f}"),
        ("frames per motion (mean, min-max)", f"{fpi['mean']}, {fpi['min']:.0f}-{fpi['max']:.0f}"),
        ("splits", ", ".join(f"{k} {v}" for k, v in stats["splits"].items())),
        ("complex split", f"test composites with >= {stats['complex_min_scripts']} scripts"),
        ("dropped takes", str(len(stats["takes_dropped"]))),
        ("build time", f"{stats['build_seconds']} s" + (" (reused)" if stats.get("reused") else "")),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
