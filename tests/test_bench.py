"""``python -m runtime bench`` on a tiny model (100 training steps, so full DDPM is quick),
a tiny database and a tiny evaluator saved in tmp_path: every figure is there and adds up.
Speed itself is printed, never asserted."""
import json
import time

import numpy as np
import pytest
import torch

from runtime.__main__ import main
from runtime.evaluation.bench import PARTS, BenchConfig, _PartTimer, _timed_parts, format_bench, run_bench
from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.retrieval.database import build_database
from support import untrained_network
from runtime.model.network import AMDConfig, AMDNetwork
from runtime.pipeline import AMDPipeline
from runtime.model.schedule import ScheduleConfig
from runtime.text.text_encoder import shared_encoder
from test_evaluation import tiny_world  # noqa: F401  (the shared module fixture)


@pytest.fixture(scope="module")
def bench_world(tiny_world, tmp_path_factory):
    root, checkpoint, evaluator = tiny_world
    folder = tmp_path_factory.mktemp("bench")
    torch.manual_seed(0)
    model = untrained_network(AMDConfig(latent_dim=16, num_heads=2, ff_dim=32, fusion_layers=1,
                                 encoder_layers=1, dropout=0.0, max_frames=48, max_scripts=4))
    save_checkpoint(folder / "model", model, load_checkpoint(checkpoint).normalizer,
                    ScheduleConfig(num_train_timesteps=100))
    build_database(root, folder / "database", progress=False)
    evaluator.save(folder / "evaluator")
    return BenchConfig(checkpoint=str(folder / "model"), database=str(folder / "database"),
                       evaluator=str(folder / "evaluator"), dataset=str(root),
                       prompt="a person walks forward, then waves the left hand",
                       seconds=2.0, steps=5, texts=12)


def test_bench_measures_both_step_counts_fid_cold_start_and_memory(bench_world):
    result = run_bench(bench_world, progress=lambda _: None)
    default, ddpm = result["runs"]["default"], result["runs"]["ddpm"]
    assert (default["steps"], default["mode"]) == (5, "dpm++")      # the default sampler
    assert (ddpm["steps"], ddpm["mode"]) == (100, "ddpm")       # every training step
    for run in (default, ddpm):
        assert run["frames"] == 40
        assert set(run["parts"]) == set(PARTS)
        assert sum(run["parts"].values()) == pytest.approx(run["total"], rel=1e-6)
        assert all(run["parts"][p] > 0 for p in ("decomposition", "retrieval",
                                                 "text encoding", "sampling"))
    assert ddpm["parts"]["sampling"] > default["parts"]["sampling"]   # 100 vs 5 steps
    assert result["ratio"] == pytest.approx(ddpm["total"] / default["total"])
    # The default row is the median of the timed repeats (3 by default).
    assert len(default["repeats"]) == 3 and default["total"] == sorted(default["repeats"])[1]
    fid = result["fid"]
    assert fid["texts"] == 12 and fid["split"] == "test"
    assert np.isfinite(fid["default"]["fid"]) and np.isfinite(fid["ddpm"]["fid"])
    assert fid["default"]["fid"] != fid["ddpm"]["fid"]
    cold = result["cold_start"]
    assert cold["wall"] > cold["import"] + cold["pipeline"] + cold["text_encoder"]
    assert cold["peak_rss_mb"] > 50
    rss = result["peak_rss_mb"]
    assert 50 < rss["after_default"] <= rss["end"]
    text = format_bench(result)
    for label in ("default (5 dpm++)", "full DDPM (100)", "decomposition", "retrieval",
                  "text encoding", "sampling", "ratio (full DDPM / default)",
                  "FID (12 test texts)", "cold start:", "peak memory (RSS)"):
        assert label in text, label
    json.dumps(result)   # --json can write it


def test_fid_over_several_draws_pairs_each_draws_change_on_its_own_texts(bench_world):
    from runtime.evaluation.bench import fid_by_steps
    from runtime.evaluation.evaluator import load_evaluator
    from runtime.model.sampling import SamplingConfig
    pipeline = AMDPipeline.from_paths(bench_world.checkpoint, bench_world.database)
    evaluator = load_evaluator(bench_world.evaluator)
    samplings = {"ddpm": SamplingConfig(steps=3, mode="ddim", seed=0),
                 "default": SamplingConfig(steps=2, seed=0)}
    three = fid_by_steps(pipeline, evaluator, bench_world.dataset, samplings, texts=6, draws=3)
    one = fid_by_steps(pipeline, evaluator, bench_world.dataset, samplings, texts=6)
    assert three["draws"] == 3 and one["draws"] == 1
    for label in samplings:
        fids = three[label]["fids"]
        assert len(fids) == 3 and len(set(fids)) == 3            # each draw its own texts
        assert three[label]["fid"] == pytest.approx(np.mean(fids))
        # Student's t over the 3 draws: t(2) at 97.5 % is 4.3027
        assert three[label]["interval"] == pytest.approx(
            4.302652729749462 * np.std(fids, ddof=1) / np.sqrt(3), rel=1e-9)
        assert fids[0] == pytest.approx(one[label]["fid"])       # draw 0 is the single draw
        assert one[label]["interval"] == 0.0
    change = np.asarray(three["default"]["fids"]) / np.asarray(three["ddpm"]["fids"]) - 1
    assert three["default"]["change"] == pytest.approx(change.mean())     # paired per draw
    assert three["ddpm"]["change"] == 0.0
    printed = format_bench({**run_bench_stub(), "fid": three})
    assert "FID (3 × 6 test texts)" in printed and "the change is paired" in printed
    with pytest.raises(ValueError, match="draws"):
        fid_by_steps(pipeline, evaluator, bench_world.dataset, samplings, texts=6, draws=0)


def run_bench_stub() -> dict:
    """The non-FID part of a bench result, as format_bench reads it (the FID test above
    formats its own figures; the whole bench runs in the first test)."""
    run = {"parts": dict.fromkeys(PARTS, 0.1), "total": 0.1 * len(PARTS), "frames": 40,
           "steps": 5, "mode": "dpm++"}
    return {"runs": {"default": run, "ddpm": {**run, "steps": 100, "mode": "ddpm"}},
            "config": {"checkpoint": "m", "database": "d", "seconds": 2.0,
                       "prompt": "p"}, "threads": 1, "torch": "t", "load_seconds": 0.1,
            "ratio": 1.0, "peak_rss_mb": {"after_default": 100.0, "end": 100.0}}


def test_the_timed_parts_are_put_back_and_exclusive(bench_world):
    pipeline = AMDPipeline.from_paths(bench_world.checkpoint, bench_world.database)
    encoder = shared_encoder()
    timer = _PartTimer()
    with _timed_parts(pipeline, timer):
        assert "encode" in vars(encoder) and "scripts_for" in vars(pipeline)
        pipeline.database.reference_motion(["walk forward"], 20)   # encodes inside retrieval
        slow = timer.wrap("decomposition", lambda: (time.sleep(0.05),
                                                    timer.wrap("sampling", time.sleep)(0.05)))
        slow()
    assert "encode" not in vars(encoder) and "scripts_for" not in vars(pipeline)
    assert "reference_motion" not in vars(pipeline.database)
    import runtime.pipeline as pipeline_module
    from runtime.model.sampling import sample
    assert pipeline_module.sample is sample
    assert 0.05 <= timer.seconds["decomposition"] < 0.1 <= (timer.seconds["decomposition"]
                                                            + timer.seconds["sampling"])
    assert timer.seconds["retrieval"] > 0 and timer.seconds["text encoding"] >= 0


def test_the_command_line_prints_and_writes_json(bench_world, tmp_path, capsys):
    args = ["bench", "--checkpoint", bench_world.checkpoint, "--no-database",
            "--evaluator", bench_world.evaluator, "--dataset", bench_world.dataset,
            "--seconds", "1", "--steps", "3", "--texts", "0", "--fid-draws", "2",
            "--no-cold-start", "--threads", "1",
            "--json", str(tmp_path / "bench.json")]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "default (3 dpm++)" in printed and "full DDPM (100)" in printed
    assert "FID" not in printed and "cold start" not in printed
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved["config"]["database"] is None and saved["runs"]["default"]["frames"] == 20
    assert saved["threads"] == 1 and saved["config"]["fid_draws"] == 2
    assert saved["runs"]["default"]["parts"]["retrieval"] == 0.0     # no database
    assert main(["bench", "--checkpoint", str(tmp_path / "missing")]) == 2
    assert "error:" in capsys.readouterr().err
