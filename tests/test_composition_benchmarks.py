"""benchmarks/part_context.py and benchmarks/step_count.py on the tiny world (a tiny random
model and evaluator, so the figures mean nothing; what is tested is that every setting is
measured on the same texts and written out)."""
import importlib.util
import json

from support import ROOT
from test_evaluation import tiny_world  # noqa: F401  (the shared module fixture)


def _benchmark(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_part_context_measures_each_context_on_the_same_texts(tiny_world, tmp_path, capsys):
    root, checkpoint, evaluator = tiny_world
    evaluator.save(tmp_path / "evaluator")
    out = tmp_path / "part_context.json"
    assert _benchmark("part_context").main([
        "--checkpoint", str(checkpoint), "--evaluator", str(tmp_path / "evaluator"),
        "--dataset", str(root), "--database", "", "--contexts", "whole,8", "--steps", "2",
        "--repeats", "2", "--texts", "32", "--seeds", "1", "--timings", "1", "--threads", "1",
        "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["seconds"]) == {"whole", "8"}
    assert set(result["splits"]) == {"complex, context whole", "complex, context 8"}
    for figures in result["compound"].values():
        assert figures["seeds"] == 1 and figures["seam_acceleration"] > 0
    printed = capsys.readouterr().out
    assert "context 8:" in printed and "| complex, context whole | amd |" in printed


def test_step_count_gives_fid_per_draw_and_seconds_per_count(tiny_world, tmp_path, capsys):
    root, checkpoint, evaluator = tiny_world
    evaluator.save(tmp_path / "evaluator")
    out = tmp_path / "steps.json"
    assert _benchmark("step_count").main([
        "--checkpoint", str(checkpoint), "--evaluator", str(tmp_path / "evaluator"),
        "--dataset", str(root), "--database", "", "--steps", "2,3", "--draws", "2",
        "--texts", "32", "--threads", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert set(rows) == {"2", "3"}
    for row in rows.values():
        assert len(row["fid"]) == 2 and row["seconds"] > 0 and row["ci95"] >= 0
    assert "| 3 |" in capsys.readouterr().out
