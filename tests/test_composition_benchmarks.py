"""benchmarks/part_context.py and benchmarks/step_count.py on the tiny world (a tiny random
model and evaluator, so the figures mean nothing; what is tested is that every setting is
measured on the same texts and written out)."""
import json

from support import load_benchmark
from test_evaluation import tiny_world  # noqa: F401  (the shared module fixture)


def _run(name: str, world, tmp_path, *flags: str) -> dict:
    """The benchmark on the tiny world's model, evaluator and dataset; its JSON."""
    root, checkpoint, evaluator = world
    evaluator.save(tmp_path / "evaluator")
    out = tmp_path / f"{name}.json"
    assert load_benchmark(name).main([
        "--checkpoint", str(checkpoint), "--evaluator", str(tmp_path / "evaluator"),
        "--dataset", str(root), "--database", "", "--texts", "32", "--threads", "1",
        "--json", str(out), *flags]) == 0
    return json.loads(out.read_text())


def test_part_context_measures_each_context_on_the_same_texts(tiny_world, tmp_path, capsys):
    result = _run("part_context", tiny_world, tmp_path, "--contexts", "whole,8",
                  "--steps", "2", "--repeats", "2", "--seeds", "1", "--timings", "1")
    assert set(result["seconds"]) == {"whole", "8"}
    assert set(result["splits"]) == {"complex, context whole", "complex, context 8"}
    for figures in result["compound"].values():
        assert figures["seeds"] == 1 and figures["seam_acceleration"] > 0
    printed = capsys.readouterr().out
    assert "context 8:" in printed and "| complex, context whole | amd |" in printed


def test_step_count_gives_fid_per_draw_and_seconds_per_count(tiny_world, tmp_path, capsys):
    rows = _run("step_count", tiny_world, tmp_path, "--steps", "2,3", "--draws", "2")["rows"]
    assert set(rows) == {"2", "3"}
    for row in rows.values():
        assert len(row["fid"]) == 2 and row["seconds"] > 0 and row["ci95"] >= 0
    assert "| 3 |" in capsys.readouterr().out
