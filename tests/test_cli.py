"""The command line end to end on a tiny random checkpoint: outputs, and errors that are
one line and a non-zero exit, never a traceback."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from runtime.__main__ import main
from runtime.model.checkpoint import save_checkpoint
from runtime.motion.features import Normalizer
from runtime.model.network import AMDConfig, AMDNetwork
from runtime.model.schedule import ScheduleConfig
from support import ROOT, untrained_network

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 dropout=0.0, max_frames=60, max_scripts=4)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, reference):
    features, _ = reference
    folder = tmp_path_factory.mktemp("cli") / "ckpt"
    torch.manual_seed(0)
    save_checkpoint(folder, untrained_network(TINY), Normalizer.fit([features]), ScheduleConfig())
    return folder


def _args(checkpoint, out, *extra):
    return ["--checkpoint", str(checkpoint), "--no-references", "--out", str(out),
            "--steps", "3", *extra]


def test_generate_writes_everything(checkpoint, tmp_path, capsys):
    out = tmp_path / "gen"
    code = main(["generate", "a person walks forward and then waves with the right hand",
                 "--seconds", "2", "--lambda", "0.3", "--guidance", "2", *_args(checkpoint, out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "1. walk forward" in printed and "2. wave with the right hand" in printed
    assert np.load(out / "features.npy").shape == (40, 263)
    assert np.load(out / "joints.npy").shape == (40, 22, 3)
    assert (out / "motion.bvh").read_text().startswith("HIERARCHY")
    gif = (out / "preview.gif").read_bytes()
    assert gif[:6] in (b"GIF89a", b"GIF87a") and len(gif) > 1000
    summary = json.loads((out / "generation.json").read_text())
    assert summary["lambda"] == 0.3 and summary["frames"] == 40
    # what ran, so that two files tell their runs apart (QA, session 25)
    assert (summary["sampler"], summary["mode"], summary["steps"]) == (
        "DPM-Solver++(2M)", "dpm++", 3) and summary["edit"] is None


def test_inbetween_and_edit_commands(checkpoint, tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", "walk", "--seconds", "2", "--no-preview", *_args(checkpoint, out)]) == 0
    motion = out / "features.npy"
    for command in ("inbetween", "edit"):
        target = tmp_path / command
        code = main([command, str(motion), "jump", "--start", "10", "--end", "30", "--no-preview",
                     *_args(checkpoint, target)])
        assert code == 0
        edited, original = np.load(target / "features.npy"), np.load(motion)
        np.testing.assert_array_equal(edited[:10], original[:10])
    # a range past the motion fails before sampling: the error line alone, no empty
    # denoising bar before it on the same line (QA, session 25)
    capsys.readouterr()
    assert main(["inbetween", str(motion), "jump", "--start", "50", "--end", "70",
                 "--no-preview", *_args(checkpoint, tmp_path / "past")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "denoising" not in err, err


def test_decompose_command(capsys):
    assert main(["decompose", "someone jogs in a circle while waving"]) == 0
    assert "jog in a circle + wave" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["generate", " "], "the prompt is empty"),
    (["generate", "walk", "--lambda", "1.5"], "λ must be within [0, 1]"),
    (["generate", "walk", "--guidance", "-1"], "guidance scale"),
    (["generate", "walk", "--seconds", "0"], "duration"),
    (["generate", "walk", "--seconds", "1000"], "duration"),
    (["generate", "walk", "--seconds", "0.04"], "ask for at least 0.1 s"),
    (["generate", "x" * 2500], "characters"),
])
def test_bad_inputs_are_one_line(checkpoint, tmp_path, capsys, argv, message):
    assert main(argv + _args(checkpoint, tmp_path / "x")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err


def test_missing_and_corrupt_checkpoints(checkpoint, tmp_path, capsys):
    assert main(["generate", "walk", *_args(tmp_path / "none", tmp_path / "x")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    import shutil
    broken = tmp_path / "broken"
    shutil.copytree(checkpoint, broken)
    (broken / "model.safetensors").write_bytes(b"junk")
    assert main(["generate", "walk", *_args(broken, tmp_path / "x")]) == 2
    assert "corrupt" in capsys.readouterr().err
    args = _args(checkpoint, tmp_path / "x")
    args[args.index("--no-references")] = "--database=" + str(tmp_path / "no-db")
    assert main(["generate", "walk", *args]) == 2
    assert "no retrieval database" in capsys.readouterr().err


def test_no_traceback_from_a_real_process(tmp_path):
    result = subprocess.run([sys.executable, "-m", "runtime", "generate", "walk",
                             "--checkpoint", str(tmp_path / "none")], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and result.stderr.startswith("error: no checkpoint")


def test_foot_cleanup_is_on_by_default_and_can_be_skipped(checkpoint, tmp_path, capsys):
    from runtime.motion.features import recover_joints
    on, off = tmp_path / "on", tmp_path / "off"
    assert main(["generate", "walk", "--seconds", "2", "--no-preview", *_args(checkpoint, on)]) == 0
    assert "feet planted:" in capsys.readouterr().out
    info = json.loads((on / "generation.json").read_text())["foot_cleanup"]
    assert set(info) == {"runs", "contact_frames", "max_pelvis_drop_m", "unreached_m"}
    assert main(["generate", "walk", "--seconds", "2", "--no-preview", "--no-foot-cleanup",
                 *_args(checkpoint, off)]) == 0
    assert "feet planted:" not in capsys.readouterr().out
    assert json.loads((off / "generation.json").read_text())["foot_cleanup"] is None
    features = np.load(off / "features.npy")
    np.testing.assert_array_equal(np.load(off / "joints.npy"),
                                  recover_joints(features.astype(np.float64)).astype(np.float32))
    np.testing.assert_allclose(np.load(on / "joints.npy"),
                               recover_joints(np.load(on / "features.npy").astype(np.float64)),
                               atol=1e-5)


# --------------------------------------------------------------------------- shipped defaults
SMALL = ["--steps", "2", "--seconds", "1", "--no-preview"]


def test_generate_uses_the_shipped_model_and_database_and_says_what_it_found(tmp_path, capsys):
    from runtime.defaults import DEFAULT_CHECKPOINT, DEFAULT_DATABASE
    out = tmp_path / "known"
    assert main(["generate", "a person walks forward, then waves with the right hand",
                 "--out", str(out), *SMALL]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "generation.json").read_text())
    assert summary["checkpoint"] == str(DEFAULT_CHECKPOINT)
    assert summary["database"] == str(DEFAULT_DATABASE)
    assert [r["query"] for r in summary["references"]] == ["walk forward",
                                                           "wave with the right hand"]
    assert all(r["close"] and r["similarity"] > 0.9 for r in summary["references"])
    assert summary["notice"] is None and "notice:" not in printed
    assert "'walk forward' <- " in printed and "cos 1.00" in printed


def test_actions_the_database_does_not_know_get_a_notice(tmp_path, capsys):
    out = tmp_path / "unknown"
    assert main(["generate", "a person does a cartwheel and plays the guitar",
                 "--out", str(out), *SMALL]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "generation.json").read_text())
    far = {r["query"]: r for r in summary["references"]}
    assert set(far) == {"cartwheel", "play the guitar"}
    assert not any(r["close"] for r in far.values())
    notice = summary["notice"]
    assert "'cartwheel'" in notice and "'play the guitar'" in notice
    assert "python -m runtime vocabulary" in notice
    assert f"notice: {notice}" in printed and printed.count("not close") == 2


def test_no_references_generates_without_a_database(tmp_path, capsys):
    out = tmp_path / "none"
    assert main(["generate", "walk", "--no-references", "--out", str(out), *SMALL]) == 0
    summary = json.loads((out / "generation.json").read_text())
    assert summary["references"] == [] and summary["database"] is None
    assert summary["reference_branch_rate"] >= 0 and summary["notice"] is None
    assert "references: none (--no-references)" in capsys.readouterr().out


@pytest.mark.parametrize("extra, message", [
    (["--database", "/nonexistent/db"], "no retrieval database at /nonexistent/db"),
    (["--database", ""], "--database needs a folder"),
    (["--database", "/x", "--no-references"], "contradict"),
    (["--checkpoint", "/nonexistent/model"], "no checkpoint at /nonexistent/model"),
])
def test_a_named_folder_that_is_not_there_is_an_error(tmp_path, capsys, extra, message):
    out = tmp_path / "x"
    assert main(["generate", "walk", "--out", str(out), *SMALL, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err
    assert not out.exists()                                  # nothing written


def test_vocabulary_lists_the_shipped_actions(capsys):
    import json as _json

    from runtime.defaults import DEFAULT_DATABASE
    assert main(["vocabulary"]) == 0
    lines = capsys.readouterr().out.splitlines()
    meta = _json.loads((DEFAULT_DATABASE / "database.json").read_text())
    scripts = {row["script"] for row in meta["rows"]}
    assert lines[0].startswith(f"{len(scripts)} actions in ")
    assert {line.strip() for line in lines[1:]} == scripts


def test_export_model_ships_half_precision_weights_with_the_learning_curve(checkpoint, tmp_path,
                                                                           capsys):
    import shutil
    from runtime.model.checkpoint import load_checkpoint
    run = tmp_path / "run"
    shutil.copytree(checkpoint, run / "model")
    (run / "loss.csv").write_text("step,total,x0,joints,velocity,foot_contact,seconds,"
                                  "cpu_seconds\n50,1.0,0.9,0.05,0,0,60,100\n")
    out = tmp_path / "shipped"
    assert main(["export-model", str(run / "model"), "--out", str(out)]) == 0
    assert "learning curves in" in capsys.readouterr().out
    from safetensors.torch import load_file
    assert {v.dtype for v in load_file(str(out / "model.safetensors")).values()} == {torch.float16}
    assert (out / "learning_curve.png").stat().st_size > 0 and (out / "loss.csv").is_file()
    assert load_checkpoint(out).model.config == load_checkpoint(checkpoint).model.config
    assert main(["export-model", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("extra,steps,sampler,repeats", [
    ([], 20, "dpm++", 5), (["--steps", "50", "--mode", "ddim"], 50, "ddim", 5),
    (["--full"], 50, "dpm++", 20), (["--full", "--steps", "20", "--repeats", "3"], 20, "dpm++", 3)])
def test_evaluate_takes_the_steps_it_is_given(checkpoint, tmp_path, monkeypatch, extra, steps,
                                              sampler, repeats):
    """``evaluate --steps N --mode M --repeats R`` samples with N steps of sampler M (default:
    the default sampler) over R text draws; without --steps quick mode takes the generation
    default (SamplingConfig.steps, 20: the figures a user's motion gets) and full mode the
    paper's 50. The evaluation itself is replaced by a recorder: only the configuration the
    command builds is under test here (the report has its own tests)."""
    import runtime.evaluation.report as report
    seen = {}

    def record(pipeline, evaluator, dataset, out, config, **kwargs):
        seen["config"] = config
        (tmp_path / "report.md").write_text("report")
        return {"wall_seconds": 0.0}
    monkeypatch.setattr(report, "evaluate", record)
    assert main(["evaluate", "--checkpoint", str(checkpoint), "--no-references",
                 "--out", str(tmp_path), *extra]) == 0
    assert (seen["config"].steps, seen["config"].sampler) == (steps, sampler)
    assert seen["config"].repeats == repeats
    assert seen["config"].mode == ("full" if "--full" in extra else "quick")


def test_evaluates_help_gives_the_configs_counts(capsys):
    """``evaluate --help`` states quick and full mode's steps and repeats as
    EvaluationConfig has them (it said "default: None" for --steps)."""
    from runtime.evaluation.report import EvaluationConfig
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    quick, full = EvaluationConfig.quick(), EvaluationConfig.full()
    assert f"quick mode the generation's {quick.steps}, --full {full.steps}" in text
    assert f"(quick {quick.repeats}, full {full.repeats})" in text
    assert "default: None" not in text


def test_evaluate_refuses_a_single_repeat(checkpoint, tmp_path, capsys):
    """One draw has no interval: a clear one-line error before anything loads."""
    assert main(["evaluate", "--checkpoint", str(checkpoint), "--no-references",
                 "--out", str(tmp_path), "--repeats", "1"]) == 2
    err = capsys.readouterr().err
    assert "--repeats must be at least 2" in err and "Traceback" not in err
    assert not (tmp_path / "report.md").exists()


def test_the_sampling_flags_default_to_the_runtime_defaults():
    """--lambda, --guidance, --steps and --seed start where SamplingConfig does (the panel
    too: tests/test_extension.py), so every front end gives the same default motion."""
    import argparse
    from runtime.__main__ import _sampling_arguments
    from runtime.model.sampling_config import SamplingConfig
    parser = argparse.ArgumentParser()
    _sampling_arguments(parser)
    args, default = parser.parse_args([]), SamplingConfig()
    assert (args.lam, args.guidance, args.steps, args.mode, args.seed) == (
        default.lam, default.guidance, default.steps, default.mode, default.seed)


@pytest.mark.parametrize("extra,velocity,foot,bone", [
    ([], None, None, None),
    (["--velocity-weight", "30", "--foot-contact-weight", "200", "--bone-length-weight", "10"],
     30.0, 200.0, 10.0)])
def test_train_takes_the_loss_weights_it_is_given(tmp_path, monkeypatch, extra, velocity, foot,
                                                  bone):
    """``train --velocity-weight W --foot-contact-weight W --bone-length-weight W`` reach the
    run's LossWeights;
    without them LossWeights' own defaults hold (so a resumed run keeps the shipped run's
    weights). Training itself is replaced by a recorder: only the configuration the command
    builds is under test here (training has its own tests)."""
    import runtime.model.training as training
    from runtime.model.losses import LossWeights
    seen = {}

    def record(config, references=None, **kwargs):
        seen["losses"] = config.losses
        return training.TrainResult(steps=0)
    monkeypatch.setattr(training, "train", record)
    assert main(["train", "--out", str(tmp_path), "--database", "", *extra]) == 0
    default = LossWeights()
    assert seen["losses"].velocity == (default.velocity if velocity is None else velocity)
    assert seen["losses"].foot_contact == (default.foot_contact if foot is None else foot)
    assert seen["losses"].bone_length == (default.bone_length if bone is None else bone)
    assert seen["losses"].x0 == default.x0 and seen["losses"].joints == default.joints


def test_query_db_refuses_an_empty_script(capsys):
    """``query-db ""`` listed rows matched by nothing (QA, session 25)."""
    from runtime.defaults import DEFAULT_DATABASE
    assert main(["query-db", "--database", str(DEFAULT_DATABASE), "walk", " "]) == 2
    assert "empty script ' '" in capsys.readouterr().err


def test_generate_help_shows_the_sampling_defaults(capsys):
    """A researcher reading ``generate --help`` sees λ, s, steps, sampler and seed's
    defaults (QA, session 25: none were shown)."""
    from runtime.model.sampling_config import SamplingConfig
    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    default = SamplingConfig()
    for shown in (f"(λ; default: {default.lam})", f"s (default: {default.guidance})",
                  f"default: {default.steps})", f"(default: {default.mode})",
                  f"(default: {default.seed})"):
        assert shown in text, shown
