"""benchmarks/part_context.py and benchmarks/samplers.py on the tiny world (a tiny random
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


def test_samplers_measures_each_setting_on_the_same_draws(tiny_world, tmp_path, capsys):
    result = _run("samplers", tiny_world, tmp_path, "--settings", "ddim:2,dpm++:3",
                  "--repeats", "2")
    assert list(result["summary"]) == ["real motions", "ddim 2", "dpm++ 3"]
    assert set(result["seconds"]) == {"ddim 2", "dpm++ 3"}
    assert all(value > 0 for value in result["seconds"].values())
    ddim, dpm = result["summary"]["ddim 2"], result["summary"]["dpm++ 3"]
    assert ddim["fid"]["mean"] != dpm["fid"]["mean"]     # two samplers, the same texts
    assert result["summary"]["real motions"]["fid"]["mean"] < 1e-6
    printed = capsys.readouterr().out
    assert "| dpm++ 3 |" in printed and "R@3 ×real" in printed


def test_samplers_says_what_a_setting_looks_like():
    samplers = load_benchmark("samplers")
    assert samplers.parse_settings("ddim:40, dpm++:20, ddim:20:1") == [
        ("ddim", 40, 0.0), ("dpm++", 20, 0.0), ("ddim", 20, 1.0)]
    assert samplers.setting_label("ddim", 20, 1.0) == "ddim 20 η 1"
    assert samplers.setting_label("dpm++", 20, 0.0) == "dpm++ 20"
    for bad in ("ddim", "euler:20", "ddim:x", "ddim:20:2", "ddim:20:x", "dpm++:20:1"):
        try:
            samplers.parse_settings(bad)
        except (SystemExit, ValueError) as error:
            assert "ddim" in str(error) or "MODE:STEPS" in str(error)
        else:
            raise AssertionError(f"{bad!r} was accepted")
