"""Training on a tiny real dataset (three Bandai-Namco takes and their mirrors): the loss
falls, the model reproduces a training motion from its caption, training resumes exactly,
and two CPU processes train together under torchrun (gloo)."""
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import requires_shared
from runtime.data.dataset import MotionDataset
from runtime.data.build import BuildConfig, build_dataset
from runtime.model.losses import LossWeights
from runtime.model.network import AMDConfig, AMDNetwork
from runtime.model.training import TrainConfig, _learning_rate, train
from support import ROOT, SHARED

TAKES = ("bn2_raise-up-left-hand_normal_001", "bn2_run_normal_001",
         "bn2_walk-turn-right_normal_001")
TINY = AMDConfig(latent_dim=128, num_heads=2, ff_dim=256, fusion_layers=2, encoder_layers=1,
                 dropout=0.0, max_frames=66)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory, extracted_sources):
    out = tmp_path_factory.mktemp("tiny") / "dataset"
    build_dataset(BuildConfig(shared_data=SHARED / "data", out_dir=out, takes_filter=TAKES,
                              test_fraction=0.0, val_fraction=0.0, composites_per_take=0.0),
                  progress=False)
    return out


def _config(dataset, out, **kw):
    base = dict(dataset=str(dataset), out_dir=str(out), model=TINY, batch_size=8, lr=2e-3,
                max_frames=66, ema_decay=0.95, warmup_steps=50, log_every=10,
                losses=LossWeights(joints=0.0, velocity=0.0, foot_contact=0.0,
                                   bone_length=0.0))
    base.update(kw)
    return TrainConfig(**base)


@requires_shared
def test_tiny_model_overfits_and_reproduces_its_motion(tiny_dataset, tmp_path):
    config = _config(tiny_dataset, tmp_path / "run", steps=500, checkpoint_every=500)
    result = train(config, progress=False, resume=False)
    # Scored on one fixed batch (same samples, noise and timesteps) before and after.
    first, last = result.initial_eval_loss, result.final_eval_loss
    print(f"fixed-batch loss {first:.4f} -> {last:.4f} ({first / last:.1f}x) "
          f"in {result.seconds:.0f} s")
    assert first / last >= 10
    assert (tmp_path / "run" / "loss.png").is_file()
    assert (tmp_path / "run" / "loss.csv").read_text().count("\n") == 1 + 50

    from runtime.motion.features import recover_joints
    from runtime.pipeline import AMDPipeline, GenerationRequest
    from runtime.model.sampling import SamplingConfig
    pipeline = AMDPipeline.from_paths(tmp_path / "run" / "model")
    data = MotionDataset(tiny_dataset, "train", normalize=False)
    motions = {mid: feats for mid, feats, _ in data.entries}
    take = lambda motion_id: motion_id[1:] if motion_id.startswith("M") else motion_id
    wins = 0
    for motion_id, features, record in data.entries[::3]:
        request = GenerationRequest(record.caption, seconds=len(features) / 20,
                                    sampling=SamplingConfig(lam=0.0, steps=20, seed=0),
                                    decompose=False, references=False)
        generated = pipeline.generate(request).joints
        errors = {}
        for other, feats in motions.items():
            n = min(len(feats), len(generated))
            target = recover_joints(feats[:n].astype(np.float64))
            errors[other] = np.abs(generated[:n] - target).mean()
        # A take and its mirror can share a caption word for word ("runs forward"), so the
        # nearest motion counts when it is the caption's take or that take's mirror.
        wins += take(min(errors, key=errors.get)) == take(motion_id)
    # Chance is one take in three; a model that learnt its data finds its own take.
    trials = len(data.entries[::3])
    print(f"reproduced {wins} of {trials}")
    assert wins / trials > 0.5


def test_the_rate_warms_up_holds_and_cools_down_to_zero_at_the_last_step():
    config = TrainConfig(dataset="d", out_dir="o", steps=12_000, lr=4e-4, warmup_steps=500,
                         cooldown_steps=1_000)
    assert _learning_rate(config, 0) == pytest.approx(4e-4 / 500)
    assert _learning_rate(config, 5_000) == 4e-4
    assert _learning_rate(config, 11_000) == 4e-4                 # the decay starts here
    assert _learning_rate(config, 11_500) == pytest.approx(2e-4)
    assert _learning_rate(config, 11_999) == pytest.approx(4e-7)
    # A run continued from shipped weights warms up from where it loaded them; a branch
    # cooled down from a long run's state needs no warm-up, its optimizer state is restored.
    assert _learning_rate(config, 11_500, since_start=0) == pytest.approx(2e-4 / 500)
    constant = TrainConfig(dataset="d", out_dir="o", steps=12_000, lr=4e-4, warmup_steps=0)
    assert _learning_rate(constant, 11_999) == 4e-4


@requires_shared
def test_resume_continues_exactly(tiny_dataset, tmp_path):
    straight = train(_config(tiny_dataset, tmp_path / "a", steps=6, checkpoint_every=3),
                     progress=False, resume=False)
    first = train(_config(tiny_dataset, tmp_path / "b", steps=3, checkpoint_every=3),
                  progress=False, resume=False)
    with open(tmp_path / "b" / "loss.csv", "a") as log:  # logged after the checkpoint, then killed
        log.write("5,9,9,9,9,9,99,99\n")
    resumed = train(_config(tiny_dataset, tmp_path / "b", steps=6, checkpoint_every=3),
                    progress=False, resume=True)
    assert first.steps == 3 and resumed.steps == 6 and len(resumed.losses) == 3
    steps = [int(r.split(",")[0]) for r in (tmp_path / "b" / "loss.csv").read_text().split()[1:]]
    assert steps == [3, 6]                           # the row past the checkpoint is gone
    assert resumed.losses == straight.losses[3:]
    from safetensors.torch import load_file
    a = load_file(str(tmp_path / "a" / "model" / "model.safetensors"))
    b = load_file(str(tmp_path / "b" / "model" / "model.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)


@requires_shared
def test_loader_workers_build_the_same_run(tiny_dataset, tmp_path):
    inline = train(_config(tiny_dataset, tmp_path / "a", steps=4), progress=False, resume=False)
    ahead = train(_config(tiny_dataset, tmp_path / "b", steps=4, loader_workers=2),
                  progress=False, resume=False)
    assert inline.losses == ahead.losses and len(ahead.losses) == 4
    from safetensors.torch import load_file
    a = load_file(str(tmp_path / "a" / "model" / "model.safetensors"))
    b = load_file(str(tmp_path / "b" / "model" / "model.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)


@requires_shared
def test_a_time_limit_stops_the_run_and_saves_where_it_stopped(tiny_dataset, tmp_path):
    import json
    out = tmp_path / "timed"
    result = train(_config(tiny_dataset, out, steps=500, checkpoint_every=1000,
                           time_limit=1e-6), progress=False, resume=False)
    assert result.steps == 1 and len(result.losses) == 1
    info = json.loads((out / "model" / "config.json").read_text())["info"]
    assert info["steps"] == 1
    state = json.loads((out / "train_state" / "state.json").read_text())
    assert state["step"] == 1


@requires_shared
def test_two_cpu_processes_with_torchrun(tiny_dataset, tmp_path):
    out = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               "--nproc_per_node", "2", "-m", "runtime", "train", "--dataset", str(tiny_dataset),
               "--out", str(out), "--steps", "3", "--batch-size", "2", "--latent", "32",
               "--layers", "1", "--max-frames", "40", "--device", "cpu", "--quiet", "--fresh",
               "--database", "", "--cooldown", "2"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    result = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    import json
    info = json.loads((out / "model" / "config.json").read_text())["info"]
    assert info["world_size"] == 2 and info["steps"] == 3
    assert info["train"]["cooldown_steps"] == 2


def test_captions_without_scripts_are_decomposed_once_and_cached(tmp_path):
    """A HumanML3D-shaped folder (no scripts/): the training data decomposes its captions
    with the offline splitter and caches them next to the dataset."""
    from runtime.model.training import DECOMPOSED_FILE, decomposed_scripts
    rng = np.random.default_rng(0)
    (tmp_path / "new_joint_vecs").mkdir()
    (tmp_path / "texts").mkdir()
    np.save(tmp_path / "new_joint_vecs" / "000001.npy", rng.normal(size=(40, 263)).astype(np.float32))
    (tmp_path / "texts" / "000001.txt").write_text(
        "a man walks forward and then sits down.#a/DET man/NOUN#0.0#0.0\n")
    np.save(tmp_path / "Mean.npy", np.zeros(263, np.float32))
    np.save(tmp_path / "Std.npy", np.ones(263, np.float32))
    (tmp_path / "train.txt").write_text("000001\n")
    data = MotionDataset(tmp_path, "train")
    scripts = decomposed_scripts(data)
    assert scripts == {"a man walks forward and then sits down.": ("walk forward", "sit down")}
    import json
    cached = json.loads((tmp_path / DECOMPOSED_FILE).read_text())
    assert cached["a man walks forward and then sits down."] == ["walk forward", "sit down"]


@requires_shared
def test_a_fresh_clone_continues_from_the_shipped_half_precision_weights(tiny_dataset, tmp_path):
    """``train --init CHECKPOINT`` with no state in --out: the run goes on from the
    checkpoint's step count with its (float16) weights, as a fresh clone does from
    assets/default_model."""
    from runtime.model.checkpoint import export_checkpoint, load_checkpoint
    # Seed 1 here and 0 below: a run that ignored --init would start from seed 0's weights,
    # far from these.
    first = train(_config(tiny_dataset, tmp_path / "a", steps=4, checkpoint_every=4, seed=1),
                  progress=False, resume=False)
    export_checkpoint(tmp_path / "a" / "model", tmp_path / "shipped")
    assert (tmp_path / "shipped" / "loss.csv").read_text() == \
        (tmp_path / "a" / "loss.csv").read_text()
    shipped = load_checkpoint(tmp_path / "shipped")
    assert shipped.info["steps"] == 4 and shipped.info["train_seconds"] > 0
    more = train(_config(tiny_dataset, tmp_path / "c", steps=7, checkpoint_every=7,
                         init_from=str(tmp_path / "shipped"), model=AMDConfig()),
                 progress=False, resume=True)
    assert first.steps == 4 and more.steps == 7 and len(more.losses) == 3
    resumed = load_checkpoint(tmp_path / "c" / "model")
    log = (tmp_path / "c" / "loss.csv").read_text().splitlines()
    assert log[1:] == (tmp_path / "a" / "loss.csv").read_text().splitlines()[1:] + log[-1:] \
        and log[-1].startswith("7,")                       # the curve goes on from step 4
    assert resumed.model.config == shipped.model.config      # the checkpoint's shape, not --model
    assert resumed.info["steps"] == 7
    assert resumed.info["train_seconds"] > shipped.info["train_seconds"]
    # The resumed weights moved on from the shipped ones, not from a fresh initialisation.
    a, c = shipped.model.state_dict(), resumed.model.state_dict()
    drift = max(float((a[k] - c[k]).abs().max()) for k in a)
    torch.manual_seed(0)
    fresh = AMDNetwork(TINY).state_dict()
    assert drift < 0.1 * max(float((a[k] - fresh[k]).abs().max()) for k in a)


@requires_shared
def test_a_run_that_adds_the_bone_length_term_logs_it_after_the_shipped_runs_columns(
        tiny_dataset, tmp_path):
    """A run without the bone-length term (the shipped run to 26,250 steps); a run from
    its weights that weights one goes on appending to that log, with the term in a new last column (earlier rows
    keep their fields and read as empty there), and the loss plot draws what each row has."""
    import csv
    from runtime.model.checkpoint import export_checkpoint
    train(_config(tiny_dataset, tmp_path / "a", steps=4, checkpoint_every=4, log_every=2),
          progress=False, resume=False)
    export_checkpoint(tmp_path / "a" / "model", tmp_path / "shipped")
    shipped_log = (tmp_path / "shipped" / "loss.csv").read_text().splitlines()
    assert not shipped_log[0].endswith("bone_length")
    train(_config(tiny_dataset, tmp_path / "c", steps=8, checkpoint_every=8, log_every=2,
                  init_from=str(tmp_path / "shipped"), model=AMDConfig(),
                  losses=LossWeights(bone_length=10.0)), progress=False, resume=True)
    log = (tmp_path / "c" / "loss.csv").read_text().splitlines()
    assert log[0] == shipped_log[0] + ",bone_length"
    assert log[1:len(shipped_log)] == shipped_log[1:]
    with open(tmp_path / "c" / "loss.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["step"]) for r in rows] == [2, 4, 6, 8]
    assert rows[1]["bone_length"] is None and float(rows[-1]["bone_length"]) > 0
    assert (tmp_path / "c" / "loss.png").stat().st_size > 0


@requires_shared
def test_a_run_from_shipped_weights_resumes_exactly_with_the_same_command(tiny_dataset, tmp_path):
    """The README's resume line carries --init; stopped and run again with it, the run
    goes on as if never stopped. It used to build the network from the command's shape
    flags instead of the checkpoint's (a shipped model of another size failed to load),
    and to count the learning-rate warm-up from step 0 instead of the step --init loaded
    (a resume inside the warm-up jumped to a higher rate)."""
    from runtime.model.checkpoint import export_checkpoint
    train(_config(tiny_dataset, tmp_path / "a", steps=4, checkpoint_every=4, seed=1),
          progress=False, resume=False)
    export_checkpoint(tmp_path / "a" / "model", tmp_path / "shipped")
    init = dict(init_from=str(tmp_path / "shipped"), model=AMDConfig())
    straight = train(_config(tiny_dataset, tmp_path / "b", steps=9, checkpoint_every=9, **init),
                     progress=False, resume=True)
    stopped = train(_config(tiny_dataset, tmp_path / "c", steps=6, checkpoint_every=6, **init),
                    progress=False, resume=True)
    resumed = train(_config(tiny_dataset, tmp_path / "c", steps=9, checkpoint_every=9, **init),
                    progress=False, resume=True)
    assert stopped.steps == 6 and resumed.steps == 9
    assert resumed.losses == straight.losses[2:]
    # --steps is the total: asked for no more than a run has, it says so (it trained
    # nothing and printed where its checkpoint was: QA, session 25)
    with pytest.raises(ValueError, match=r"run's total and the run it resumes is at step 9"):
        train(_config(tiny_dataset, tmp_path / "c", steps=9, **init), progress=False,
              resume=True)
    with pytest.raises(ValueError, match=r"the --init checkpoint is at step 4 already: ask "
                                         r"for more than 4 \(e\.g\. 7\)"):
        train(_config(tiny_dataset, tmp_path / "d", steps=3, **init), progress=False,
              resume=True)


def test_text_embeddings_are_cached_on_disk_under_a_hash_of_the_texts(tmp_path):
    from runtime.text.text_encoder import shared_encoder
    from runtime.model.training import cached_embeddings

    class Counting:
        calls = 0

        def encode(self, texts):
            Counting.calls += 1
            return shared_encoder().encode(texts)

    texts = ["walk forward", "wave with the right hand"]
    heard = []
    first = cached_embeddings(tmp_path, texts, Counting(), heard.append)
    again = cached_embeddings(tmp_path, texts, Counting(), heard.append)
    assert Counting.calls == 1 and np.array_equal(first, again)
    # one line before the encoding the cache did not spare, none when it did
    assert len(heard) == 1 and "encoding 2 captions and scripts" in heard[0]
    assert np.allclose(first, shared_encoder().encode(texts))
    cached_embeddings(tmp_path, texts + ["bow"], Counting())     # other texts, other file
    assert Counting.calls == 2 and len(list((tmp_path / "text_embeddings").iterdir())) == 2


@requires_shared
def test_the_x0_check_batch_is_each_motions_first_window(tiny_dataset):
    from runtime.model.denoising_check import first_windows_batch
    data = MotionDataset(tiny_dataset, "train", max_length=40)
    batch = first_windows_batch(data, 3)
    assert batch.motion.shape[0] == 3 and batch.mask.shape == batch.motion.shape[:2]
    for row in range(3):
        sample = data[row]
        assert torch.equal(batch.motion[row, :sample.length], torch.from_numpy(sample.features))
        assert batch.mask[row].sum() == sample.length
    again = first_windows_batch(data, 3)
    assert torch.equal(again.motion, batch.motion) and torch.equal(again.text_emb, batch.text_emb)


@requires_shared
def test_the_default_loss_weights_let_velocity_sliding_feet_and_bone_length_count(tiny_dataset):
    """The geometric terms are in metres, so at weight 1 they were about a thousandth of
    the loss (x0 0.12, velocity 0.00018, foot contact 0.00013 in the shipped run's log) and
    shaped nothing; the bone-length term is relative (unitless). At the default weights
    each must be a real share of the x0 term for the errors the shipped network actually
    makes: its reconstruction of real motions."""
    from runtime.defaults import DEFAULT_CHECKPOINT
    from runtime.model.checkpoint import load_checkpoint
    from runtime.model.denoising_check import first_windows_batch
    from runtime.model.losses import LossWeights, diffusion_losses
    shipped = load_checkpoint(DEFAULT_CHECKPOINT)
    data = MotionDataset(tiny_dataset, "train", max_length=66)
    batch = first_windows_batch(data, 6)
    with torch.inference_mode():
        t = torch.full((len(batch.motion),), 10)
        noise = torch.randn(batch.motion.shape, generator=torch.Generator().manual_seed(0))
        x_t = shipped.schedule.add_noise(batch.motion, noise, t)
        pred = shipped.model.forward_canonical(x_t, t, batch.text_emb, batch.mask)
    weights = LossWeights()
    terms = diffusion_losses(pred, batch.motion, batch.mask, torch.as_tensor(data.normalizer.mean),
                             torch.as_tensor(data.normalizer.std), weights, data.layout)
    x0 = float(terms["x0"]) * weights.x0
    for name in ("velocity", "foot_contact", "bone_length"):
        share = float(terms[name]) * getattr(weights, name) / x0
        print(f"{name}: {share:.3f} of the x0 term")
        assert 0.02 < share < 1.0


@requires_shared
def test_the_reconstruction_benchmark_scores_real_motions_and_the_networks_copy(tiny_dataset):
    """``benchmarks/reconstruction.py``: the real figure is the evaluation's skating measure
    on the motions themselves, and each t's x0 error is the x0 check's for the same noise."""
    from runtime.defaults import DEFAULT_CHECKPOINT
    from runtime.evaluation.metrics import foot_skating_ratio
    from runtime.model.checkpoint import load_checkpoint
    from runtime.model.denoising_check import first_windows_batch, x0_errors
    from runtime.motion.features import recover_joints
    from support import load_benchmark
    figures = load_benchmark("reconstruction").measure(DEFAULT_CHECKPOINT, tiny_dataset,
                                                       "train", count=3, timesteps=(0, 300))
    raw = MotionDataset(tiny_dataset, "train", normalize=False, max_length=200)
    real = [foot_skating_ratio(recover_joints(raw[i].features[:raw[i].length]))
            for i in range(3)]
    assert figures["real"] == pytest.approx(float(np.mean(real)), abs=1e-4)
    shipped = load_checkpoint(DEFAULT_CHECKPOINT)
    batch = first_windows_batch(MotionDataset(tiny_dataset, "train", max_length=200), 3)
    expected = x0_errors(shipped.model, shipped.schedule, batch, timesteps=(0, 300))
    for t in (0, 300):
        assert figures[t]["x0"] == pytest.approx(expected[t], rel=1e-4)
        assert 0.0 <= figures[t]["skating"] <= 1.0
    assert figures[300]["x0"] > figures[0]["x0"]


@requires_shared
@pytest.mark.parametrize("edit", ["inbetween", "upper"])
def test_the_inbetween_seams_benchmark_measures_the_border_pull(tiny_dataset, edit):
    """``benchmarks/inbetween_seams.py`` on real takes with the shipped model: the real
    figure is the motions' own, and the sampler's border pull (same seeds) brings the
    acceleration at the borders of an in-between, and of an upper-body edit, down from
    replacement alone's."""
    from runtime.defaults import DEFAULT_CHECKPOINT
    from runtime.motion.features import recover_joints
    from support import load_benchmark
    seams = load_benchmark("inbetween_seams")
    figures = seams.measure(DEFAULT_CHECKPOINT, tiny_dataset, "train", count=2, blends=(0, 12),
                            steps=10, prompts=("a person jumps",), start=12, end=28,
                            edit=edit)
    motions = seams.real_motions(tiny_dataset, "train", 2, 28 + 2 * 16)
    joints = [recover_joints(m.astype(np.float64)) for m in motions]
    real = [seams.seam_figures(j, 12, 28)[:2] + (seams.zone_turn(j, 12, 28),) for j in joints]
    assert figures["real"] == pytest.approx(tuple(np.median(real, axis=0)))
    print(figures)
    assert figures[12][0] < figures[0][0] and figures[12][1] < figures[0][1]


@requires_shared
def test_the_seams_benchmark_takes_the_sampler(tiny_dataset):
    """``inbetween_seams.py --sampler MODE:STEPS[:ETA]``: the sampler reaches every
    in-between (DDIM's noise changes the figures, the real motions' stay), and a setting
    that is not one is refused with the form it takes."""
    from runtime.defaults import DEFAULT_CHECKPOINT
    from support import load_benchmark
    seams = load_benchmark("inbetween_seams")
    common = dict(count=2, blends=(12,), steps=6, prompts=("a person jumps",), start=12, end=28)
    default = seams.measure(DEFAULT_CHECKPOINT, tiny_dataset, "train", **common)
    noisy = seams.measure(DEFAULT_CHECKPOINT, tiny_dataset, "train", mode="ddim", eta=1.0,
                          **common)
    assert noisy["real"] == default["real"]
    assert noisy[12] != default[12]
    with pytest.raises(SystemExit, match="MODE:STEPS"):
        seams.main(["--sampler", "ddim:many"])


def test_the_seams_benchmark_measures_a_long_motions_window_joins():
    """``inbetween_seams.window_joins``: a motion longer than a window has a join, measured
    with and without the pull on the same seeds; the pull makes it smoother (the shipped
    model); a motion of one window has none, and says so."""
    from runtime.defaults import DEFAULT_CHECKPOINT
    from runtime.model.sampling_config import SamplingConfig
    from support import load_benchmark
    seams = load_benchmark("inbetween_seams")
    # Two prompts x 4 seeds: on one prompt x 2 seeds the default sampler's joins measured
    # 0.143 with the pull against 0.136 without (noise); over these 8, 0.118 against 0.194
    # (40 DDIM steps: 0.153 against 0.160).
    figures = seams.window_joins(DEFAULT_CHECKPOINT, blends=(0, 12), steps=SamplingConfig.steps,
                                 prompts=("a person walks forward", "a person runs forward"),
                                 seeds=4, seconds=12.0)
    print(figures)
    assert figures[12][0] < figures[0][0]
    with pytest.raises(ValueError, match="one window"):
        seams.window_joins(DEFAULT_CHECKPOINT, blends=(0,), steps=2,
                           prompts=("a person walks forward",), seeds=1, seconds=5.0)
