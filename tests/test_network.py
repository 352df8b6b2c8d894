"""The denoiser's parts: frames-per-token patches, adaLN-Zero start, fp16 checkpoints, the
per-timestep loss weights, the EMA warm-up and the x0 reconstruction check."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from support import untrained_network
from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.model.denoising_check import CleanBatch, x0_errors
from runtime.motion.features import Normalizer
from runtime.model.losses import snr_weights
from runtime.model.network import AMDConfig, AMDNetwork, patchify
from runtime.model.schedule import DiffusionSchedule, ScheduleConfig
from runtime.model.training import EMA, ema_decay_at

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 max_frames=48, max_scripts=4)


def test_patchify_groups_frames_and_marks_validity():
    x = torch.arange(2 * 7 * 3, dtype=torch.float32).reshape(2, 7, 3)
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[1, 5:] = False
    tokens, valid = patchify(x, mask, 4)
    assert tokens.shape == (2, 2, 4 * 4)                      # ceil(7/4) tokens of 4 frames
    frames = tokens.reshape(2, 8, 4)
    assert torch.equal(frames[0, :7, :3], x[0]) and frames[0, 7].abs().sum() == 0
    assert frames[0, :7, 3].eq(1).all() and frames[0, 7, 3] == 0   # validity channel
    assert frames[1, 5:, :].abs().sum() == 0                  # invalid frames are zeroed
    assert valid.tolist() == [[True, True], [True, True]]
    mask[1, 4:] = False
    assert patchify(x, mask, 4)[1].tolist() == [[True, True], [True, False]]


def test_output_ignores_what_lies_past_the_end_of_a_motion():
    model = untrained_network(TINY)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1, 21, 263, generator=g)
    mask = torch.ones(1, 21, dtype=torch.bool)
    mask[0, 13:] = False
    t, text = torch.tensor([300]), torch.randn(1, 384, generator=g)
    other = x.clone()
    other[0, 13:] = torch.randn(8, 263, generator=g) * 10
    a = model.forward_canonical(x, t, text, mask)
    b = model.forward_canonical(other, t, text, mask)
    assert a.shape == (1, 21, 263)                            # 21 frames back from 6 tokens
    assert torch.allclose(a[0, :13], b[0, :13], atol=1e-5)
    other[0, 5] += 1.0                                        # a valid frame does count
    assert not torch.allclose(model.forward_canonical(other, t, text, mask)[0, :13], a[0, :13])


def test_adaln_zero_starts_at_zero_output():
    """DiT's initialisation: every block is the identity and the output layer zero, so the
    untrained network predicts x0 = 0 (the normalised data mean) for any input."""
    torch.manual_seed(0)
    model = AMDNetwork(TINY).eval()
    x = torch.randn(2, 16, 263)
    out = model.forward_canonical(x, torch.tensor([0, 999]), torch.randn(2, 384),
                                  torch.ones(2, 16, dtype=torch.bool))
    assert out.abs().max() == 0
    assert untrained_network(TINY).forward_canonical(
        x, torch.tensor([0, 999]), torch.randn(2, 384),
        torch.ones(2, 16, dtype=torch.bool)).abs().max() > 0


def test_float16_checkpoint_loads_as_float32(tmp_path):
    model = untrained_network(TINY)
    features = np.random.default_rng(0).normal(size=(30, 263)).astype(np.float32)
    save_checkpoint(tmp_path, model, Normalizer.fit([features]), ScheduleConfig())
    from safetensors.torch import load_file, save_file
    state = load_file(str(tmp_path / "model.safetensors"))
    save_file({k: v.half() for k, v in state.items()}, str(tmp_path / "model.safetensors"))
    loaded = load_checkpoint(tmp_path).model
    for name, value in loaded.state_dict().items():
        assert value.dtype == torch.float32
        assert torch.allclose(value, state[name], atol=1e-3 * (1 + state[name].abs().max()))
    assert json.loads((tmp_path / "config.json").read_text())["format_version"] == 2


def test_snr_weights_emphasise_small_t_within_their_cap():
    schedule = DiffusionSchedule()
    t = torch.tensor([0, 100, 500, 900, 999])
    w = snr_weights(schedule.alphas_cumprod, t, 5.0)
    ab = schedule.alphas_cumprod[t]
    expected = (ab / (1 - ab)).clamp(1, 5).float()
    assert torch.allclose(w, expected)
    assert w[0] == 5.0 and w[-1] == 1.0 and w[2] == pytest.approx(1.0)
    assert torch.equal(snr_weights(schedule.alphas_cumprod, t, 0.0), torch.ones(5))


def test_ema_warms_up_then_reaches_its_decay():
    assert ema_decay_at(0, 0.999) == pytest.approx(0.1)
    assert ema_decay_at(90, 0.999) == pytest.approx(91 / 100)
    assert ema_decay_at(100_000, 0.999) == 0.999
    model = torch.nn.Linear(2, 2)
    ema = EMA(model, 0.999)
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.update(model)                     # decay 0.1: the average moves 90% of the way
    start = ema.module.weight.detach().clone()
    assert int(ema.n_averaged) == 1
    assert torch.all(start > 0.5)
    assert set(ema.state_dict()) == {"n_averaged", "module.weight", "module.bias"}


def test_x0_errors_of_a_network_that_predicts_zero_are_the_data_power():
    torch.manual_seed(0)
    model = AMDNetwork(TINY)                                   # adaLN-Zero: answers 0
    g = torch.Generator().manual_seed(1)
    motion = torch.randn(3, 20, 263, generator=g)
    mask = torch.ones(3, 20, dtype=torch.bool)
    mask[2, 12:] = False
    batch = CleanBatch(motion, mask, torch.randn(3, 384, generator=g))
    errors = x0_errors(model, DiffusionSchedule(), batch, (0, 500, 999))
    power = float((motion[mask] ** 2).mean())
    assert list(errors) == [0, 500, 999]
    assert all(e == pytest.approx(power, rel=1e-5) for e in errors.values())
    with pytest.raises(ValueError, match="branch"):
        x0_errors(model, DiffusionSchedule(), batch, (0,), branch="other")


def test_frames_start_as_linear_interpolation_between_token_centres():
    from runtime.model.network import TokenUpsampling
    up = TokenUpsampling(3, 4)
    constant = torch.ones(2, 5, 3) * torch.tensor([1.0, -2.0, 0.5])
    assert torch.allclose(up(constant), torch.ones(2, 20, 3) * torch.tensor([1.0, -2.0, 0.5]))
    # Token k sits at frame 4k + 1.5; values on a line there give that line at every frame
    # between the first and last centre: no step at the token boundaries.
    centres = torch.arange(5, dtype=torch.float32) * 4 + 1.5
    frames = up((0.3 * centres - 1.0)[None, :, None].expand(1, 5, 3)).detach()
    inner = torch.arange(2, 18)
    assert torch.allclose(frames[0, inner, 0], 0.3 * inner.float() - 1.0, atol=1e-5)
    assert torch.allclose(frames[0, :2, 0], frames[0, 2, 0] * 0 + (0.3 * 1.5 - 1.0))  # held
    with pytest.raises(ValueError, match="even"):
        TokenUpsampling(3, 3)
