"""benchmarks/compare_checkpoints.py on the tiny world: two different tiny models, the same
texts, seeds and evaluator; every table row, the x0 check and the shared trajectory plot."""
import json

import pytest
import torch

from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.model.network import AMDConfig, AMDNetwork
from runtime.model.schedule import ScheduleConfig
from support import load_benchmark, untrained_network
from test_evaluation import tiny_world  # noqa: F401  (the shared module fixture)


def _benchmark():
    return load_benchmark("compare_checkpoints")


def test_two_checkpoints_side_by_side(tiny_world, tmp_path, capsys):
    root, first, evaluator = tiny_world
    evaluator.save(tmp_path / "evaluator")
    model = untrained_network(AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1,
                                        encoder_layers=1, dropout=0.0, max_frames=48,
                                        max_scripts=4), seed=1)
    second = tmp_path / "other"
    save_checkpoint(second, model, load_checkpoint(first).normalizer, ScheduleConfig())
    out = tmp_path / "compare"
    compare = _benchmark()
    assert compare.main([str(first), str(second), "--evaluator", str(tmp_path / "evaluator"),
                         "--dataset", str(root), "--database", "", "--repeats", "2",
                         "--texts", "32", "--steps", "2", "--sampler", "dpm++",
                         "--x0-motions", "4",
                         "--guidance", "3.5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    labels = [first.name, second.name]
    for label in labels:
        assert f"| {label} |" in printed and f"| {label} | canonical |" in printed
    for heading in ("acceleration_ratio", "jerk_ratio", "t = 0 ", "t = 999",
                    "pelvis speed m/s", "a person runs forward", "| real motions |",
                    "R@3 ×real"):
        assert heading in printed, heading
    saved = json.loads((out / "comparison.json").read_text())
    assert list(saved["x0_errors"]) == labels
    assert saved["config"]["guidance"] == 3.5 and saved["config"]["sampler"] == "dpm++"
    a, b = (saved["x0_errors"][label]["canonical"] for label in labels)
    assert a.keys() == b.keys() and a != b                # two models, the same motions
    assert saved["summary"][labels[0]]["acceleration_ratio"]["mean"] > 0
    real = saved["summary"]["real motions"]
    assert real["fid"]["mean"] < 1e-6 and real["acceleration_ratio"]["mean"] == pytest.approx(1)
    share = saved["summary"][labels[1]]["r_precision_top3"]["mean"] / real["r_precision_top3"]["mean"]
    assert f"| {labels[1]} | " in printed.split("R@3 ×real |")[1]
    assert f"{share:.2f} |" in printed.split("R@3 ×real |")[1].splitlines()[3]
    motions = {s["motion"] for s in saved["speeds"]}
    assert motions == {"real", *labels}
    assert len(saved["speeds"]) == 4 * 3                  # 4 prompts x (real + 2 models)
    assert (out / "trajectories.png").stat().st_size > 20_000


def test_one_draw_reads_as_one_run_not_as_an_interval_of_zero():
    """``--repeats 1`` has no interval: its cells say so, as the report's do."""
    compare = _benchmark()
    table = compare.figures_table({"m": {"fid": {"mean": 1.5, "ci95": 0.0, "n": 1}},
                                   "n": {"fid": {"mean": 1.5, "ci95": 0.2, "n": 3}}})
    assert "1.500 (1 run)" in table and "1.500 ± 0.200" in table and "± 0.000" not in table


def test_the_defaults_are_the_reports(monkeypatch):
    """Steps and repeats start where the evaluation report's do (it compared at 10 steps,
    which no generation uses, over 2 draws, where a t-interval is 12.7 standard errors)."""
    import argparse
    from runtime.evaluation.report import EvaluationConfig
    from runtime.model.sampling_config import SamplingConfig
    compare = _benchmark()
    original, seen = argparse.ArgumentParser.parse_args, {}

    def parsed_then_stop(self, argv=None, namespace=None):
        seen.update(vars(original(self, argv, namespace)))
        raise SystemExit(0)
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parsed_then_stop)
    with pytest.raises(SystemExit):
        compare.main(["somewhere"])
    assert (seen["steps"], seen["repeats"]) == (SamplingConfig.steps, EvaluationConfig.repeats)
    with pytest.raises(ValueError, match="repeats must be at least 1"):
        EvaluationConfig.quick(repeats=0)


def test_labels_stay_distinct():
    compare = _benchmark()
    assert compare.labels_for(["a/model", "b/other"]) == ["model", "other"]
    assert compare.labels_for(["a/model", "b/model"]) == ["A: a/model", "B: b/model"]
    with pytest.raises(SystemExit):
        compare.main([])
