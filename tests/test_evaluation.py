"""The evaluation report end to end in quick mode on a tiny model and a tiny evaluator
(random weights: this checks the protocol and the outputs, not the numbers)."""
import json

import numpy as np
import pytest
import torch

from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.evaluation.report import EvaluationConfig, evaluate
from runtime.evaluation.evaluator import Evaluator, EvaluatorConfig, EvaluatorNetworks
from runtime.motion.features import Normalizer, extract_features
from support import untrained_network
from runtime.model.network import AMDConfig, AMDNetwork
from runtime.pipeline import AMDPipeline
from runtime.model.schedule import ScheduleConfig
from runtime.evaluation.word_vectors import MiniLMWordVectors

CAPTIONS = ["a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0",
            "someone waves the left hand.#someone/PRON wave/VERB the/DET left/ADJ hand/NOUN#0.0#0.0",
            "a man jumps and then sits down.#a/DET man/NOUN jump/VERB and/CCONJ then/ADV sit/VERB down/ADV#0.0#0.0"]


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    """A HumanML3D-layout folder with 36 test motions (real-shaped features from a simple
    walking skeleton, so joints and physical metrics are meaningful), a tiny random
    model and a tiny random evaluator."""
    from test_transitions import _walk
    root = tmp_path_factory.mktemp("eval") / "dataset"
    for sub in ("new_joint_vecs", "texts", "scripts"):
        (root / sub).mkdir(parents=True)
    ids, motions = [], []
    for i in range(36):
        features = extract_features(_walk(41 + i % 5, speed=0.02 + 0.001 * i, phase=i))
        motion_id = f"m{i:03d}"
        np.save(root / "new_joint_vecs" / f"{motion_id}.npy", features)
        (root / "texts" / f"{motion_id}.txt").write_text(CAPTIONS[i % 3] + "\n")
        (root / "scripts" / f"{motion_id}.txt").write_text("walk forward\n")
        ids.append(motion_id)
        motions.append(features)
    normalizer = Normalizer.fit(motions)
    normalizer.save(root)
    for split in ("test", "complex", "train"):
        (root / f"{split}.txt").write_text("\n".join(ids) + "\n")
    torch.manual_seed(0)
    model = untrained_network(AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1,
                                 encoder_layers=1, dropout=0.0, max_frames=48, max_scripts=4))
    checkpoint = tmp_path_factory.mktemp("eval") / "ckpt"
    save_checkpoint(checkpoint, model, normalizer, ScheduleConfig())
    config = EvaluatorConfig(text_hidden=16, movement_hidden=16, movement_latent=16,
                             motion_hidden=16, embedding_dim=8, min_motion_length=20)
    evaluator = Evaluator(config, EvaluatorNetworks(config), MiniLMWordVectors(), normalizer)
    return root, checkpoint, evaluator


def test_quick_report_end_to_end(tiny_world, tmp_path):
    root, checkpoint, evaluator = tiny_world
    pipeline = AMDPipeline(load_checkpoint(checkpoint), database=None)
    config = EvaluationConfig.quick(repeats=2, texts=32, steps=2, mm_texts=2,
                                    mm_generations=4, mm_pairs=2, diversity_pairs=8,
                                    sweep=(0.0, 0.5, 1.0))
    document = evaluate(pipeline, evaluator, root, tmp_path, config,
                        checkpoint=str(checkpoint), progress=False)
    table = (tmp_path / "report.md").read_text()
    for label in ("Real motions", "AMD (λ=0.5, s=2.5)", "λ = 0", "λ = 1", "NTD", "NTDS",
                  "FID", "R@1", "MModality", "Skate", "wall time", "## complex"):
        assert label in table, label
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["machine"]["torch"] == torch.__version__
    real = saved["results"]["test"]["real"]["summary"]
    assert real["fid"]["mean"] == pytest.approx(0.0, abs=1e-6)   # real against itself
    assert len(saved["results"]["test"]["amd"]["runs"]) == 2
    assert saved["results"]["test"]["amd"]["summary"]["fid"]["mean"] > 0
    assert set(saved["lambda_sweep"]) == {"0.0", "0.5", "1.0"}
    assert (tmp_path / "lambda_sweep.png").stat().st_size > 1000
    assert 0.0 <= real["foot_skating"]["mean"] <= 1.0
    assert "retrieval" not in saved["results"]["test"]  # no database: no retrieval baseline
    # the foot clean-up's rows, on the same motions, and their own table
    for label in ("Real motions + foot clean-up", "AMD (λ=0.5, s=2.5) + foot clean-up",
                  "physical plausibility with and without the foot clean-up", "Bone Δ µm",
                  "Foot acc."):
        assert label in table, label
    results = saved["results"]["test"]
    real_feet, amd_feet = results["real_feet"]["summary"], results["amd_feet"]["summary"]
    assert real["bone_length_change"]["mean"] == 0.0
    assert 0.0 < real_feet["bone_length_change"]["mean"] < 1e-6    # the walk has contacts
    assert real_feet["foot_skating"]["mean"] <= real["foot_skating"]["mean"] + 0.02
    # These walks are stick figures whose feet slide on every frame (skating 0.91): planting
    # them stops feet that were moving, which is acceleration by definition (here 8.5 ->
    # 10.9 m/s²), a cost bounded here, not hidden (issue 12). Since session 21 the body
    # comes down 2 cm at most and a leg short of its planted toe lifts the heel instead,
    # and these strides outreach the stick legs on every step: 8.5 -> 11.4 (1.35x). Real
    # motions keep theirs (100 test motions of the built dataset 1.45 -> 1.46 m/s² since
    # session 21, 1.45 before; the benchmark's 2 x 64 real texts 6.09 -> 6.22 in session
    # 4, 6.09 -> 6.33 in session 21; test_foot_cleanup.py holds the reference clip to
    # 1.05x), so 1.05x here would test the stick figure, not the clean-up.
    assert real_feet["foot_acceleration"]["mean"] <= real["foot_acceleration"]["mean"] * 1.4
    assert real_feet["fid"]["mean"] > 0.0 and amd_feet["fid"]["mean"] > 0.0
    assert amd_feet["multimodality"]["n"] == 2
    assert "lambda_0_feet" not in results


def test_report_has_the_animators_measures(tiny_world, tmp_path):
    root, checkpoint, evaluator = tiny_world
    pipeline = AMDPipeline(load_checkpoint(checkpoint), database=None)
    config = EvaluationConfig.quick(repeats=2, texts=32, steps=2, mm_texts=2,
                                    mm_generations=4, mm_pairs=2, diversity_pairs=8,
                                    sweep=(0.5,), x0_motions=8,
                                    trajectory_prompts=("a person walks forward",
                                                        "someone waves the left hand"))
    evaluate(pipeline, evaluator, root, tmp_path, config, progress=False)
    saved = json.loads((tmp_path / "results.json").read_text())
    test = saved["results"]["test"]
    real, amd = test["real"]["summary"], test["amd"]["summary"]
    # real motions against themselves are exactly as smooth as real
    assert real["acceleration_ratio"]["mean"] == pytest.approx(1.0)
    assert real["jerk_ratio"]["mean"] == pytest.approx(1.0)
    # each repeat divides by the real motions of the same texts (the real row's same repeat)
    for generated, reference in zip(test["amd"]["runs"], test["real"]["runs"]):
        for key in ("acceleration", "jerk"):
            assert generated[f"{key}_ratio"] == pytest.approx(generated[key] / reference[key])
            assert generated[f"{key}_ratio"] != pytest.approx(1.0, abs=1e-3)
    assert amd["acceleration"]["mean"] > 0
    # the real takes' skeleton is rigid; the tiny model's joint positions are not
    assert real["bone_stretch"]["mean"] < 1e-6 < amd["bone_stretch"]["mean"]
    # x0 check: every timestep, canonical branch only (no database, no references)
    assert set(saved["x0_errors"]) == {"canonical"}
    errors = {int(t): e for t, e in saved["x0_errors"]["canonical"].items()}
    assert sorted(errors) == [0, 10, 50, 200, 500, 999]
    assert all(np.isfinite(e) and e > 0 for e in errors.values())
    takes = saved["trajectories"]["real_takes"]
    assert [t["prompt"] for t in takes] == ["a person walks forward", "someone waves the left hand"]
    assert takes[0]["caption"] == "a person walks forward."   # the nearest caption of the split
    assert takes[1]["caption"] == "someone waves the left hand."
    speeds = saved["trajectories"]["speeds"]
    assert [(s["prompt"], s["motion"]) for s in speeds][:2] == [
        ("a person walks forward", "real"), ("a person walks forward", "generated")]
    assert speeds[0]["net_speed"] > 0.1     # the synthetic walks do travel
    report = (tmp_path / "report.md").read_text()
    for label in ("Accel cm/frame²", "Accel ×real", "Jerk ×real", "Bone stretch",
                  "## x0 reconstruction error",
                  "| model | canonical |", "t = 999", "## Trajectories", "pelvis speed m/s",
                  "trajectories.png"):
        assert label in report, label
    assert (tmp_path / "trajectories.png").stat().st_size > 10_000


def test_the_evaluations_sampler_settings_reach_every_request():
    """A sampler measured with DDIM's noise (``EvaluationConfig.eta``) is measured so: every
    method's request and the trajectory plot sample with it (the default stays 0)."""
    from runtime.evaluation.report import METHODS, _request, trajectory_sampling
    config = EvaluationConfig.quick(sampler="ddim", steps=20, eta=1.0)
    for method in METHODS:
        if method not in ("real", "retrieval"):
            sampling = _request(method, "a man walks", 40, config, 3).sampling
            assert (sampling.mode, sampling.steps, sampling.eta, sampling.seed) == ("ddim", 20, 1.0, 3)
    assert trajectory_sampling(config).eta == 1.0
    assert _request("amd", "a man walks", 40, EvaluationConfig.quick(), 0).sampling.eta == 0.0


def test_the_whole_prompt_method_is_the_papers_conditioning(tiny_world):
    """``amd_whole`` is AMD with ``compose_scripts`` off (every frame on the whole caption,
    as the paper does); ``amd`` and the ablations keep the pipeline's default, and the
    method runs through ``run_split``."""
    from runtime.evaluation.report import WHOLE, Evaluation, _request
    root, checkpoint, evaluator = tiny_world
    config = EvaluationConfig.quick(repeats=1, texts=32, steps=2, mm_texts=2,
                                    mm_generations=2, mm_pairs=1)
    assert not _request(WHOLE, "a man jumps and then sits down", 40, config, 0).compose_scripts
    assert all(_request(m, "a man jumps and then sits down", 40, config, 0).compose_scripts
               for m in ("amd", "lambda_0", "lambda_1", "ntds"))
    run = Evaluation(AMDPipeline.from_paths(checkpoint), evaluator, root, config, progress=False)
    figures = run.run_split("complex", methods=(WHOLE,))[WHOLE]["summary"]
    assert np.isfinite(figures["fid"]["mean"])


def test_the_texts_a_run_draws_are_at_least_one_r_precision_batch():
    """A comparison asked for 4 texts drew 32 (R-Precision ranks among batches of 32) and
    recorded 4 (QA, session 25): ``drawn_texts`` is the one home of what is drawn."""
    from runtime.evaluation.metrics import R_PRECISION_BATCH
    from runtime.evaluation.report import EvaluationConfig
    assert EvaluationConfig.quick(texts=4).drawn_texts == R_PRECISION_BATCH == 32
    assert EvaluationConfig.quick(texts=64).drawn_texts == 64
