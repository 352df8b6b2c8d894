"""The network, guidance, the λ fusion, sampling, editing and checkpoints on a tiny
random model (no training needed for these properties)."""
import json
import math

import numpy as np
import pytest
import torch

from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.motion.features import HUMANML3D_LAYOUT, Normalizer, recover_joints
from runtime.model.guidance import Conditioning, combine, guided_canonical, guided_reference
from support import untrained_network
from runtime.model.network import FORMAT_VERSION, AMDConfig, AMDNetwork
from runtime.pipeline import WINDOW_OVERLAP, AMDPipeline, GenerationRequest
from runtime.model.sampling import Cancelled, SampleTrace, SamplingConfig, sample
from runtime.model.schedule import DiffusionSchedule, ScheduleConfig

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 dropout=0.0, max_frames=48, max_scripts=4)


@pytest.fixture(scope="module")
def model():
    return untrained_network(TINY)


def _cond(b=2, n=24, s=3, r=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(b, n, dtype=torch.bool)
    return Conditioning(torch.randn(b, 384, generator=g), mask, torch.randn(b, s, 384, generator=g),
                        torch.ones(b, s, dtype=torch.bool), torch.randn(b, r, 263, generator=g),
                        torch.ones(b, r, dtype=torch.bool))


def test_shapes_and_padding_do_not_leak(model):
    cond = _cond(b=1, n=20)
    x = torch.randn(1, 20, 263)
    t = torch.tensor([500])
    short_a = model.forward_canonical(x, t, cond.text_emb, cond.mask)
    short_b = model.forward_reference(x, t, cond.text_emb, cond.mask, cond.script_emb,
                                      cond.script_mask, cond.reference, cond.reference_mask)
    assert short_a.shape == short_b.shape == (1, 20, 263)
    # The same motion padded with 8 garbage frames: the valid outputs must not change.
    padded = torch.cat([x, torch.randn(1, 8, 263) * 50], dim=1)
    mask = torch.cat([cond.mask, torch.zeros(1, 8, dtype=torch.bool)], dim=1)
    long_a = model.forward_canonical(padded, t, cond.text_emb, mask)
    torch.testing.assert_close(long_a[:, :20], short_a, atol=1e-5, rtol=1e-5)
    refs = torch.cat([cond.reference, torch.randn(1, 8, 263) * 50], dim=1)
    ref_mask = torch.cat([cond.reference_mask, torch.zeros(1, 8, dtype=torch.bool)], dim=1)
    scripts = torch.cat([cond.script_emb, torch.randn(1, 1, 384)], dim=1)
    script_mask = torch.cat([cond.script_mask, torch.zeros(1, 1, dtype=torch.bool)], dim=1)
    long_b = model.forward_reference(padded, t, cond.text_emb, mask, scripts, script_mask,
                                     refs, ref_mask)
    torch.testing.assert_close(long_b[:, :20], short_b, atol=1e-5, rtol=1e-5)


def test_branches_see_their_own_conditions(model):
    cond, other = _cond(seed=0), _cond(seed=1)
    x, t = torch.randn(2, 24, 263), torch.tensor([10, 900])
    a = model.forward_canonical(x, t, cond.text_emb, cond.mask)
    a_other_refs = model.forward_canonical(x, t, cond.text_emb, cond.mask)
    torch.testing.assert_close(a, a_other_refs)
    b = model.forward_reference(x, t, cond.text_emb, cond.mask, cond.script_emb, cond.script_mask,
                                cond.reference, cond.reference_mask)
    b_other = model.forward_reference(x, t, cond.text_emb, cond.mask, cond.script_emb,
                                      cond.script_mask, other.reference, cond.reference_mask)
    assert not torch.allclose(b, b_other)  # the references reach branch B


def test_guidance_formula_against_hand_computation(model):
    cond = _cond()
    x, t, s = torch.randn(2, 24, 263), torch.tensor([300, 300]), 2.5
    null = model.null_text.expand(2, 384)
    g_c = model.forward_canonical(x, t, cond.text_emb, cond.mask)
    g_u = model.forward_canonical(x, t, null, cond.mask)
    torch.testing.assert_close(guided_canonical(model, x, t, cond, s), g_u + s * (g_c - g_u),
                               atol=1e-5, rtol=1e-5)
    args = (cond.script_emb, cond.script_mask, cond.reference, cond.reference_mask)
    b_c = model.forward_reference(x, t, cond.text_emb, cond.mask, *args)
    b_u = model.forward_reference(x, t, null, cond.mask, *args)  # ∅ caption, scripts and m kept
    torch.testing.assert_close(guided_reference(model, x, t, cond, s), b_u + s * (b_c - b_u),
                               atol=1e-5, rtol=1e-5)
    one = torch.tensor([1.0, 4.0])
    torch.testing.assert_close(combine(one, torch.tensor([0.0, 2.0]), 0.5), torch.tensor([0.5, 3.0]))


@pytest.mark.parametrize("lam", [0.0, 0.3, 1.0])
def test_branch_rate_is_binomial(model, lam):
    schedule = DiffusionSchedule()
    trace = SampleTrace()
    cond = _cond(b=4, n=8, r=8)
    config = SamplingConfig(lam=lam, steps=100, guidance=1.0, seed=3)
    sample(model, schedule, cond, config, torch.Generator().manual_seed(3), trace=trace)
    draws = torch.stack(trace.branches).float()                                 # (100, 4)
    n = draws.numel()
    rate = draws.mean().item()
    if lam in (0.0, 1.0):
        assert rate == lam
    else:
        sd = math.sqrt(lam * (1 - lam) / n)
        assert abs(rate - lam) < 4 * sd  # 4 sigma: fails by chance once in ~16,000 runs


def test_same_seed_same_motion_bit_for_bit(model):
    schedule = DiffusionSchedule()
    cond = _cond(b=2, n=16, r=16)
    config = SamplingConfig(lam=0.5, steps=8, seed=11)
    a = sample(model, schedule, cond, config, torch.Generator().manual_seed(11))
    b = sample(model, schedule, cond, config, torch.Generator().manual_seed(11))
    c = sample(model, schedule, cond, config, torch.Generator().manual_seed(12))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_cancel_through_on_step(model):
    seen = []

    def stop_at_three(step, total, x0):
        seen.append((step, total, tuple(x0.shape)))
        return step < 2

    with pytest.raises(Cancelled):
        sample(model, DiffusionSchedule(), _cond(b=1, n=8, r=8), SamplingConfig(steps=10),
               torch.Generator().manual_seed(0), on_step=stop_at_three)
    assert seen == [(0, 10, (1, 8, 263)), (1, 10, (1, 8, 263)), (2, 10, (1, 8, 263))]


@pytest.mark.parametrize("bad, message", [
    (SamplingConfig(lam=1.5), "λ"), (SamplingConfig(guidance=-1), "guidance"),
    (SamplingConfig(mode="plms"), "mode")])
def test_bad_sampling_settings(bad, message):
    with pytest.raises(ValueError, match=message):
        bad.validate()


# ---------------------------------------------------------------- pipeline on a tiny model

@pytest.fixture(scope="module")
def pipeline(model, tmp_path_factory, reference):
    features, _ = reference
    folder = tmp_path_factory.mktemp("ckpt")
    save_checkpoint(folder, model, Normalizer.fit([features]), ScheduleConfig(), {"note": "random"})
    return AMDPipeline(load_checkpoint(folder), database=None,
                       decomposer=lambda text: [p.strip() for p in text.split(" then ")])


def _request(**kw):
    kw.setdefault("sampling", SamplingConfig(steps=4, seed=1))
    return GenerationRequest(**kw)


def test_checkpoint_round_trip(model, pipeline):
    loaded = pipeline.model
    for (k, v), (k2, v2) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)


def test_corrupt_checkpoints_give_clear_errors(model, tmp_path, reference):
    features, _ = reference
    save_checkpoint(tmp_path, model, Normalizer.fit([features]), ScheduleConfig())
    (tmp_path / "model.safetensors").write_bytes(b"\x00" * 40)
    with pytest.raises(ValueError, match="corrupt"):
        load_checkpoint(tmp_path)
    save_checkpoint(tmp_path, model, Normalizer.fit([features]), ScheduleConfig())
    config = json.loads((tmp_path / "config.json").read_text())
    config["format_version"] = 99
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="format 99"):
        load_checkpoint(tmp_path)
    config["format_version"] = FORMAT_VERSION
    config["model"]["latent_dim"] = 64
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="does not match"):
        load_checkpoint(tmp_path)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_checkpoint(tmp_path / "missing")


def test_generate_shapes_and_validation(pipeline):
    result = pipeline.generate(_request(prompt="walk forward then wave", seconds=2.0))
    assert result.features.shape == (40, 263) and result.joints.shape == (40, 22, 3)
    assert result.scripts == ["walk forward", "wave"]
    for bad, message in [(dict(prompt="  "), "empty"), (dict(prompt="x" * 3000), "characters"),
                         (dict(prompt="walk", seconds=0), "duration"),
                         (dict(prompt="walk", seconds=500), "duration")]:
        with pytest.raises(ValueError, match=message):
            pipeline.generate(_request(**bad))


def test_inbetween_keeps_outside_exactly(pipeline, reference):
    features, joints = reference
    motion = features[:48].copy()
    result = pipeline.inbetween(motion, 16, 32, _request(prompt="jump"))
    kept = np.r_[0:16, 32:48]
    assert np.abs(result.features[kept] - motion[kept]).max() == 0.0
    assert not np.allclose(result.features[16:32], motion[16:32])
    original_joints = recover_joints(motion.astype(np.float64))
    assert np.abs(result.joints[kept] - original_joints[kept]).max() < 1e-4


def test_upper_body_edit_keeps_lower_body_exactly(pipeline, reference):
    from runtime.model.editing import lower_body_columns
    from runtime.motion.skeleton import LOWER_BODY_JOINTS
    features, _ = reference
    motion = features[:48].copy()
    result = pipeline.edit_upper_body(motion, 8, 40, _request(prompt="wave both arms"))
    lower = lower_body_columns(HUMANML3D_LAYOUT)
    assert np.abs(result.features[:, lower] - motion[:, lower]).max() == 0.0
    assert np.abs(result.features[np.r_[0:8, 40:48]] - motion[np.r_[0:8, 40:48]]).max() == 0.0
    upper = np.setdiff1d(np.arange(263), lower)
    assert not np.allclose(result.features[8:40, upper], motion[8:40, upper])
    original = recover_joints(motion.astype(np.float64))
    assert np.abs(result.joints[:, LOWER_BODY_JOINTS] - original[:, LOWER_BODY_JOINTS]).max() < 1e-5


def test_bad_edit_ranges(pipeline, reference):
    features, _ = reference
    for start, end in [(10, 10), (30, 20), (-1, 5), (40, 60)]:
        with pytest.raises(ValueError, match="range"):
            pipeline.inbetween(features[:48], start, end, _request(prompt="jump"))


def test_long_motion_windows_are_stitched_on_their_overlap(pipeline, monkeypatch):
    """30 s in windows of the model's length: each window after the first is given the
    previous frames it overlaps as known (in-betweened from them), and the motion is every
    window's output, bit for bit, where that window lies. On a random model frame steps are
    large everywhere, so only this exact bookkeeping shows a broken overlap or stitch."""
    calls = []
    sample_windows = pipeline._sample_windows

    def spy(*args, known_raw=None, known=None, **kw):
        raw, retrieved, rates = sample_windows(*args, known_raw=known_raw, known=known, **kw)
        assert raw.shape[0] == 1                            # one motion: a batch of one
        calls.append((None if known_raw is None else known_raw[0],
                      None if known is None else known[0], raw[0]))
        return raw, retrieved, rates
    monkeypatch.setattr(pipeline, "_sample_windows", spy)
    prompt = " then ".join(["walk forward", "turn left", "wave", "jump", "sit down", "stand up"])
    result = pipeline.generate(_request(prompt=prompt, seconds=30.0, foot_cleanup=None))
    assert result.features.shape == (600, 263) and np.isfinite(result.joints).all()
    window, step = pipeline.window, pipeline.window - WINDOW_OVERLAP
    starts = list(range(0, 600 - window, step)) + [600 - window]
    assert len(calls) == len(starts) and calls[0][1] is None
    for (given, known, raw), start, previous_end in zip(calls, starts,
                                                        [0] + [s + window for s in starts]):
        assert raw.shape == (window, 263)
        assert np.array_equal(result.features[start:start + window], raw), start
        if start == 0:
            continue
        shared = previous_end - start                  # frames the previous windows made
        assert shared >= WINDOW_OVERLAP
        assert known[:shared].all() and not known[shared:].any(), start
        assert np.array_equal(given[:shared], result.features[start:start + shared]), start


def test_batched_generation_pads_and_masks(pipeline):
    requests = [_request(prompt="walk forward then wave", seconds=2.0),
                _request(prompt="jump", seconds=1.0)]
    results = pipeline.generate_batch(requests)
    assert [r.features.shape for r in results] == [(40, 263), (20, 263)]
    assert results[0].scripts == ["walk forward", "wave"] and results[1].scripts == ["jump"]
    assert all(np.isfinite(r.joints).all() for r in results)
    with pytest.raises(ValueError, match="at most"):
        pipeline.generate_batch([_request(prompt="walk", seconds=30.0)])
