"""The held-out x0 check: which motions, how they are conditioned, both branches."""
import numpy as np
import pytest
import torch

from runtime.model.checkpoint import load_checkpoint
from runtime.retrieval.database import build_database
from runtime.evaluation.held_out import branch_errors, held_out_batch
from runtime.model.denoising_check import CHECK_TIMESTEPS
from runtime.pipeline import AMDPipeline
from test_evaluation import tiny_world  # noqa: F401  (the shared module fixture)


@pytest.fixture(scope="module")
def pipeline_with_database(tiny_world, tmp_path_factory):
    root, checkpoint, _ = tiny_world
    database = build_database(root, tmp_path_factory.mktemp("db") / "db", progress=False)
    return AMDPipeline(load_checkpoint(checkpoint), database=database)


def test_a_fixed_draw_of_distinct_real_motions_normalised_and_masked(tiny_world):
    root, checkpoint, _ = tiny_world
    pipeline = AMDPipeline(load_checkpoint(checkpoint), database=None)
    batch = held_out_batch(pipeline, root, "test", count=6, seed=3)
    again = held_out_batch(pipeline, root, "test", count=6, seed=3)
    other = held_out_batch(pipeline, root, "test", count=6, seed=4)
    torch.testing.assert_close(batch.motion, again.motion, rtol=0, atol=0)
    assert not torch.equal(batch.motion, other.motion)
    assert batch.motion.shape[0] == 6 and batch.reference is None
    lengths = batch.mask.sum(1).tolist()
    # the tiny world's features are 40-44 frames: each row holds one whole motion, padded
    assert all(40 <= n <= 44 for n in lengths) and batch.motion.shape[1] == max(lengths)
    assert float(batch.motion[~batch.mask].abs().sum()) == 0.0
    normalizer = pipeline.checkpoint.normalizer
    raws = [np.load(p) for p in sorted((root / "new_joint_vecs").glob("*.npy"))]
    first = batch.motion[0, :lengths[0]].numpy()
    assert any(len(r) == lengths[0] and np.allclose(normalizer.normalize(r), first, atol=1e-5)
               for r in raws)
    assert held_out_batch(pipeline, root, "test", count=100).motion.shape[0] == 36  # all


def test_both_branches_are_checked_when_there_are_references(tiny_world, pipeline_with_database):
    root = tiny_world[0]
    batch = held_out_batch(pipeline_with_database, root, "test", count=4)
    assert batch.reference is not None and torch.equal(batch.reference_mask, batch.mask)
    assert batch.script_emb.shape[:2] == (4, 1)     # "walk forward", one script each
    errors = branch_errors(pipeline_with_database, batch)
    assert set(errors) == {"canonical", "reference"}
    for by_t in errors.values():
        assert list(by_t) == list(CHECK_TIMESTEPS)
        assert all(np.isfinite(e) and e > 0 for e in by_t.values())
    assert errors["canonical"] != errors["reference"]
    assert branch_errors(pipeline_with_database, batch, seed=1) != errors  # other noise


def test_the_check_runs_on_the_models_device_whatever_the_batchs():
    """A GPU run's x0 check scores a batch built on the CPU with the model on the GPU. No
    GPU here: PyTorch's meta device (shapes only) stands in for it, and mixing it with CPU
    tensors fails as a GPU's would."""
    from runtime.model.denoising_check import CleanBatch, reconstruct
    from runtime.model.network import AMDConfig, AMDNetwork
    from runtime.model.schedule import DiffusionSchedule
    config = AMDConfig(feature_dim=263, latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1,
                       encoder_layers=1, max_frames=16)
    model = AMDNetwork(config).to("meta")
    batch = CleanBatch(torch.zeros(2, 16, 263), torch.ones(2, 16, dtype=torch.bool),
                       torch.zeros(2, 384))
    x0 = reconstruct(model, DiffusionSchedule(), batch, 10, torch.zeros(2, 16, 263))
    assert x0.device.type == "meta" and x0.shape == (2, 16, 263)
    assert batch.to("meta").motion.device.type == "meta" and batch.motion.device.type == "cpu"
