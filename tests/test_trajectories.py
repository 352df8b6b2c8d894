"""Joint heights over time beside real takes: the heights, the nearest real take, the rows
each pipeline generates and the PNG (on the tiny world of the evaluation tests)."""
import numpy as np
import pytest

from runtime.model.checkpoint import load_checkpoint
from runtime.pipeline import AMDPipeline
from runtime.model.sampling import SamplingConfig
from runtime.motion.skeleton import HUMANML3D
from runtime.evaluation.trajectories import (TRACKED_JOINTS, TRAJECTORY_PROMPTS, generate_rows,
                                             joint_heights, nearest_real_takes, plot_trajectories,
                                             speed_table, travel_speeds)
from test_evaluation import tiny_world  # noqa: F401  (the shared module fixture)


def test_the_fixed_prompts_are_the_issues():
    assert TRAJECTORY_PROMPTS[0] == "a person walks forward, waves with the right hand and then bows"
    assert {"a person waves with the right hand", "a person walks forward",
            "a person runs forward"} <= set(TRAJECTORY_PROMPTS)


def test_joint_heights_pick_the_named_joints_up_axis():
    joints = np.random.default_rng(0).normal(size=(5, 22, 3))
    heights = joint_heights(joints)
    assert heights.shape == (5, 3)
    for column, name in enumerate(TRACKED_JOINTS):
        np.testing.assert_array_equal(heights[:, column], joints[:, HUMANML3D.index(name), 1])
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        joint_heights(joints[:, :21])


def test_nearest_real_take_is_the_closest_caption_cropped_to_the_window(tiny_world):
    root = tiny_world[0]
    takes = nearest_real_takes(root, ("a man jumps and then sits down", "a person walks"),
                               max_frames=30)
    assert [t.caption for t in takes] == ["a man jumps and then sits down.",
                                          "a person walks forward."]
    assert takes[0].similarity > 0.95 and takes[1].similarity < takes[0].similarity
    assert all(len(t.features) == 30 and t.features.shape[1] == 263 for t in takes)
    raw = np.load(root / "new_joint_vecs" / f"{takes[1].motion_id}.npy")
    np.testing.assert_array_equal(takes[1].features, raw[:30])


def test_rows_generate_each_prompt_with_every_pipeline_and_plot(tiny_world, tmp_path):
    root, checkpoint, _ = tiny_world
    pipeline = AMDPipeline(load_checkpoint(checkpoint), database=None)
    takes = nearest_real_takes(root, ("a person walks forward", "someone waves the left hand"),
                               max_frames=pipeline.window)
    rows = generate_rows({"A": pipeline, "B": pipeline}, takes, SamplingConfig(steps=2))
    assert [r.prompt for r in rows] == ["a person walks forward", "someone waves the left hand"]
    for row in rows:
        assert set(row.generated) == {"A", "B"}
        assert row.generated["A"].shape == row.real_joints.shape   # the real take's length
        np.testing.assert_array_equal(row.generated["A"], row.generated["B"])  # same seed
    speeds = travel_speeds(rows)
    assert [s["motion"] for s in speeds] == ["real", "A", "B"] * 2
    assert all(s["path_speed"] >= s["net_speed"] - 1e-9 for s in speeds)
    assert all(s["wrist_swing"] >= 0 and s["wrist_sway"] >= 0 for s in speeds)
    assert speed_table(rows).count("\n") == 2 + 6 - 1
    png = plot_trajectories(rows, tmp_path / "plots" / "trajectories.png")
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 10_000
    with pytest.raises(ValueError, match="no trajectories"):
        plot_trajectories([], tmp_path / "empty.png")
    assert not (tmp_path / "empty.png").exists()
