"""The take pack: every take's 20 fps joints and labels in one small file, from which a
machine without the mocap archives builds the same dataset (to the pack's 0.5 mm)."""
import json
from pathlib import Path

import numpy as np
import pytest

from runtime.data.build import BuildConfig, build_dataset, pack_takes
from runtime.data.sources import Take
from runtime.data.take_pack import QUANTUM, read_take_pack, write_take_pack
from support import SHARED


def _walk(frames: int, start: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 0.3, (1, 22, 3)) + [start, 0.9, -start]                 # (1, 22, 3)
    path = np.linspace(0, 1.4 * frames / 20, frames)[:, None, None] * [1, 0, 0]  # (T, 1, 3)
    return (base + path + rng.normal(0, 0.01, (frames, 22, 3))).astype(np.float32)


def test_a_pack_gives_back_each_takes_labels_and_joints_to_half_a_quantum(tmp_path):
    takes = [Take("bn2_walk_normal_001", Path("a.bvh"), "bandai", 0, content="walk",
                  style="normal"),
             Take("cmu_002_01", Path("b.bvh"), "cmu", 3, description="walk far away"),
             Take("cmu_unreadable", Path("c.bvh"), "cmu", 0)]
    # The second take starts 40 m from the origin: more than int16 holds in 0.5 mm steps.
    joints = {"bn2_walk_normal_001": _walk(90, 0.0, 0), "cmu_002_01": _walk(40, 40.0, 1)}
    summary = write_take_pack(takes, joints, tmp_path / "takes.pack")
    assert summary["takes"] == 2 and summary["frames"] == 130
    back, joints_back, digest = read_take_pack(tmp_path / "takes.pack")
    assert [t.take_id for t in back] == ["bn2_walk_normal_001", "cmu_002_01"]
    assert (back[0].content, back[0].style, back[1].skip_frames, back[1].description) == (
        "walk", "normal", 3, "walk far away")
    for take_id, original in joints.items():
        assert joints_back[take_id].shape == original.shape
        # float32 at 40 m is good to 4e-6
        assert np.abs(joints_back[take_id] - original).max() <= QUANTUM / 2 + 1e-5
    assert len(digest) == 16


def test_a_joint_that_jumps_metres_in_a_frame_is_refused_with_a_reason(tmp_path):
    jumpy = _walk(10, 0.0, 2)
    jumpy[5:] += 20.0
    with pytest.raises(ValueError, match="more than 16.4 m in one frame"):
        write_take_pack([Take("cmu_x", Path("x.bvh"), "cmu", 0)], {"cmu_x": jumpy},
                        tmp_path / "takes.pack")


def test_a_file_that_is_no_pack_says_so(tmp_path):
    (tmp_path / "junk.pack").write_bytes(b"not a pack")
    with pytest.raises(ValueError, match="is not a take pack"):
        read_take_pack(tmp_path / "junk.pack")
    with pytest.raises(FileNotFoundError, match="take pack not found"):
        read_take_pack(tmp_path / "missing.pack")


def test_the_dataset_built_from_a_pack_is_the_one_built_from_the_archives(
        tmp_path, extracted_sources):
    takes = ("bn2_raise-up-left-hand_normal_001", "bn2_run_normal_001", "cmu_002_01")
    summary = pack_takes(SHARED / "data", tmp_path / "takes.pack", progress=False)
    assert summary["takes"] > 3000 and summary["bytes"] < 12e6   # it has to travel
    common = dict(takes_filter=takes, test_fraction=0.0, val_fraction=0.0)
    build_dataset(BuildConfig(shared_data=SHARED / "data", out_dir=tmp_path / "a", **common),
                  progress=False)
    build_dataset(BuildConfig(shared_data=tmp_path / "nowhere", out_dir=tmp_path / "b",
                              take_pack=tmp_path / "takes.pack", **common), progress=False)
    a, b = tmp_path / "a", tmp_path / "b"
    ids = (a / "all.txt").read_text().split()
    assert ids == (b / "all.txt").read_text().split() and len(ids) >= 6
    assert (a / "train.txt").read_text() == (b / "train.txt").read_text()
    std = np.load(a / "Std.npy")
    for motion_id in ids:
        assert ((a / "texts" / f"{motion_id}.txt").read_text()
                == (b / "texts" / f"{motion_id}.txt").read_text())
        assert ((a / "scripts" / f"{motion_id}.txt").read_text()
                == (b / "scripts" / f"{motion_id}.txt").read_text())
        x = np.load(a / "new_joint_vecs" / f"{motion_id}.npy")
        y = np.load(b / "new_joint_vecs" / f"{motion_id}.npy")
        assert x.shape == y.shape
        # Foot contacts (the last four) may flip where a foot's speed sits at the threshold.
        assert (np.abs(x - y) / std)[:, :-4].mean() < 0.02
    stats = json.loads((b / "stats.json").read_text())
    assert stats["takes_used"] == 3
