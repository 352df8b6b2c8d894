"""Building the dataset from a few real takes of ../shared, and the loader on it and on a
KIT-ML-shaped folder."""
import json
import random

import numpy as np
import pytest

from runtime.data.captions import SCRIPT_SEPARATOR
from runtime.data.dataset import MotionDataset, parse_text_line, read_texts
from runtime.data.build import BuildConfig, assign_splits, build_dataset, format_stats
from runtime.motion.features import recover_joints
from runtime.data.sources import Take
from support import SHARED
from conftest import requires_shared

# Three contents of one performer style, plus a few CMU trials (both rigs).
FEW_TAKES = ("bn2_walk_normal_00", "bn2_wave-right-hand_normal_00",
             "bn2_raise-up-left-hand_normal_00", "bn1_bow_normal", "cmu_002_0", "cmu_131_01")


@pytest.fixture(scope="module")
def small_build(tmp_path_factory, extracted_sources):
    out = tmp_path_factory.mktemp("dataset") / "amd"
    config = BuildConfig(shared_data=SHARED / "data", out_dir=out, takes_filter=FEW_TAKES,
                         test_fraction=0.3, workers=2)
    return config, build_dataset(config, progress=False)


@requires_shared
def test_layout_is_humanml3d(small_build):
    config, stats = small_build
    out = config.out_dir
    for name in ("Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "complex.txt",
                 "all.txt", "ATTRIBUTION.md", "stats.json"):
        assert (out / name).is_file(), name
    ids = (out / "all.txt").read_text().split()
    assert len(ids) == stats["items"] > 0
    for motion_id in ids[:40]:
        features = np.load(out / "new_joint_vecs" / f"{motion_id}.npy")
        joints = np.load(out / "new_joints" / f"{motion_id}.npy")
        assert features.shape[1] == 263 and joints.shape == (len(features), 22, 3)
        np.testing.assert_allclose(recover_joints(features), joints, atol=1e-5)
        lines = (out / "texts" / f"{motion_id}.txt").read_text().splitlines()
        assert len(lines) >= 3 and all(len(l.split("#")) == 4 for l in lines)
        scripts = (out / "scripts" / f"{motion_id}.txt").read_text().splitlines()
        assert len(scripts) == len(lines)
    assert "CC BY-NC 4.0" in (out / "ATTRIBUTION.md").read_text()
    assert "mocap.cs.cmu.edu" in (out / "ATTRIBUTION.md").read_text()


@requires_shared
def test_mirrors_composites_and_captions(small_build):
    config, stats = small_build
    out = config.out_dir
    ids = set((out / "all.txt").read_text().split())
    assert stats["by_kind"]["mirror"] == stats["by_kind"]["clip"] + stats["by_kind"]["composite"]
    assert stats["by_kind"]["composite"] > 0
    take = "bn2_wave-right-hand_normal_001"
    assert take in ids and "M" + take in ids
    original = (out / "texts" / f"{take}.txt").read_text()
    mirrored = (out / "texts" / f"M{take}.txt").read_text()
    assert "right hand" in original and "left hand" in mirrored and "right hand" not in mirrored
    composite = next(i for i in sorted(ids) if i.startswith("cmp_"))
    scripts = (out / "scripts" / f"{composite}.txt").read_text().splitlines()[0].split(SCRIPT_SEPARATOR)
    assert len(scripts) >= 2
    frames = len(np.load(out / "new_joint_vecs" / f"{composite}.npy"))
    assert frames <= config.max_composite_frames
    spans = json.loads((out / "script_spans.json").read_text())
    assert set(spans) == ids
    assert len(spans[composite]) == len(scripts)
    starts = [a for a, _ in spans[composite]]
    assert starts == sorted(starts) and starts[0] == 0 and spans[composite][-1][1] <= frames
    assert all(b > a for a, b in spans[composite])
    assert spans["M" + composite] == spans[composite]


@requires_shared
def test_splits_are_by_take(small_build):
    config, stats = small_build
    out = config.out_dir
    splits = {s: set((out / f"{s}.txt").read_text().split()) for s in ("train", "val", "test")}
    assert not (splits["train"] & splits["test"]) and not (splits["train"] & splits["val"])
    assert splits["test"], "the small build must still have a test split"
    for motion_id in splits["test"]:
        base = motion_id[1:] if motion_id.startswith("M") else motion_id
        assert base in splits["test"]  # a test take's mirror is in test too
    complex_ids = set((out / "complex.txt").read_text().split())
    assert complex_ids and complex_ids <= splits["test"]
    for motion_id in complex_ids:
        assert motion_id.lstrip("M").startswith("cmp_test")
        first = (out / "scripts" / f"{motion_id}.txt").read_text().splitlines()[0]
        assert len(first.split(SCRIPT_SEPARATOR)) >= stats["complex_min_scripts"] >= 3
    composites = [i for i in splits["train"] if i.startswith("cmp_")]
    assert all(i.startswith(("cmp_train", "Mcmp_train")) for i in composites)


@requires_shared
def test_second_build_reuses_and_statistics_print(small_build):
    config, first = small_build
    again = build_dataset(config, progress=False)
    assert again["reused"] is True and again["items"] == first["items"]
    text = format_stats(again)
    assert "captions" in text and "scripts per caption" in text and "(reused)" in text


@requires_shared
def test_loader_reads_the_build(small_build):
    config, _ = small_build
    data = MotionDataset(config.out_dir, "train")
    assert len(data) > 0 and data.layout.dim == 263 and data.skeleton.num_joints == 22
    sample = data[0]
    assert sample.features.shape == (sample.length, 263)
    assert sample.text.scripts and sample.text.caption.endswith(".")
    window = data.random_window(0, random.Random(0))
    assert window.length <= 196
    raw = MotionDataset(config.out_dir, "train", normalize=False)[0]
    z = data.normalizer.normalize(raw.features)
    np.testing.assert_allclose(z, sample.features, atol=1e-5)


def test_complex_threshold_is_the_top_quartile():
    from runtime.data.build import complex_threshold
    counts = [2] * 219 + [3] * 312 + [4] * 114 + [5] * 39 + [6] * 3
    assert complex_threshold(counts) == 4          # 156 of 687 reach 4 scripts
    assert complex_threshold([2, 2, 2]) == 3        # never below three scripts
    assert complex_threshold([5] * 10) == 5


def test_splits_are_stratified_and_seeded(tmp_path):
    takes = [Take(f"bn2_{c}_normal_{i:03d}", tmp_path, "bandai", 0, content=c, style="normal")
             for c in ("walk", "run") for i in range(20)]
    config = BuildConfig(shared_data=tmp_path, out_dir=tmp_path / "out")
    split = assign_splits(takes, config)
    assert split == assign_splits(takes, config)
    for content in ("walk", "run"):
        tests = [t for t, s in split.items() if content in t and s == "test"]
        assert len(tests) == 3  # 15% of 20 in each content
    other = assign_splits(takes, BuildConfig(shared_data=tmp_path, out_dir=tmp_path, seed=1))
    assert other != split


def test_loader_reads_a_kit_ml_shaped_folder(tmp_path):
    """KIT-ML itself cannot be shipped; a folder of its shapes (21 joints, 251 features,
    HumanML3D text lines with a time span) stands in for it."""
    rng = np.random.default_rng(0)
    (tmp_path / "new_joint_vecs").mkdir()
    (tmp_path / "texts").mkdir()
    for i in range(3):
        np.save(tmp_path / "new_joint_vecs" / f"{i:05d}.npy", rng.normal(size=(80, 251)).astype(np.float32))
        (tmp_path / "texts" / f"{i:05d}.txt").write_text(
            "a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\n"
            "a person waves.#a/DET person/NOUN wave/VERB#1.0#3.0\n")
    np.save(tmp_path / "Mean.npy", np.zeros(251, np.float32))
    np.save(tmp_path / "Std.npy", np.ones(251, np.float32))
    (tmp_path / "test.txt").write_text("00000\n00001\n00002\n99999\n")
    data = MotionDataset(tmp_path, "test")
    assert data.skeleton.num_joints == 21 and data.layout.dim == 251
    assert len(data) == 6  # two captions each; the missing id 99999 is skipped
    spans = sorted(data[i].length for i in range(len(data)))
    assert spans == [40, 40, 40, 80, 80, 80]  # the 1 s - 3 s caption is its own sub-motion
    assert data[0].text.scripts is None
    assert recover_joints(data[0].features).shape == (80, 21, 3)


def test_text_lines_parse_and_reject_garbage(tmp_path):
    record = parse_text_line("a man kicks.#a/DET man/NOUN kick/VERB#0.0#0.0")
    assert record.caption == "a man kicks." and record.tokens[-1] == "kick/VERB"
    with pytest.raises(ValueError, match="caption#tokens#start#end"):
        parse_text_line("no tokens here")


def test_missing_split_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="dataset folder"):
        MotionDataset(tmp_path, "train")


@requires_shared
def test_a_build_in_worker_processes_is_the_build_in_one(tmp_path, extracted_sources,
                                                          monkeypatch):
    """Big builds read takes and write features in spawned workers (a forked pool hung in
    the test session), small ones in their own process: both give the same files."""
    import filecmp
    import runtime.data.build as build
    common = dict(shared_data=SHARED / "data", takes_filter=FEW_TAKES[:3], test_fraction=0.3,
                  workers=2)
    build_dataset(BuildConfig(out_dir=tmp_path / "serial", **common), progress=False)
    monkeypatch.setattr(build, "PARALLEL_FROM", 1)
    build_dataset(BuildConfig(out_dir=tmp_path / "workers", **common), progress=False)
    serial, workers = tmp_path / "serial", tmp_path / "workers"
    names = sorted(p.relative_to(serial) for p in serial.rglob("*")
                   if p.is_file() and p.name != "stats.json")
    assert len(names) > 20
    assert names == sorted(p.relative_to(workers) for p in workers.rglob("*")
                           if p.is_file() and p.name != "stats.json")
    assert all(filecmp.cmp(serial / n, workers / n, shallow=False) for n in names)

