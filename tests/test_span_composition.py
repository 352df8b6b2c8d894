"""Per-span composition: the blend weights, the blended prediction, and sampling with it
(one part is the plain conditioning bit for bit; known frames come back exactly)."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from runtime.model.guidance import Conditioning, guided_canonical, guided_reference
from runtime.model.network import AMDConfig
from runtime.model.sampling import SamplingConfig, sample
from runtime.model.schedule import DiffusionSchedule
from runtime.model.span_composition import (CONTEXT_FRAMES, EASE_FRAMES, SpanComposition,
                                            compose, part_crops, span_weights,
                                            stack_compositions)
from support import untrained_network

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 dropout=0.0, max_frames=48, max_scripts=4)


# ---------------------------------------------------------------- the weights

def test_weights_are_one_inside_a_span_and_ease_across_its_borders():
    w = span_weights([(0, 40), (40, 70), (80, 100)], 100, ease=10)          # (4, 100)
    assert w.shape == (4, 100)
    np.testing.assert_allclose(w.sum(0), 1.0, atol=1e-12)
    half = 10 // 2
    # A span's own frames beyond half the ease from a border are its own, exactly.
    assert (w[0, :40 - half] == 1).all() and (w[0, 40 + half:] == 0).all()
    assert (w[1, 40 + half:70 - half] == 1).all() and (w[2, 80 + half:] == 1).all()
    # The border between frames 39 and 40 is shared half and half, symmetrically.
    assert w[0, 39] > 0.5 > w[0, 40] and w[0, 39] == pytest.approx(w[1, 40])
    assert (np.diff(w[0, 30:50]) <= 0).all() and (np.diff(w[1, 30:50]) >= 0).all()
    # The frames 70-80 no span covers go to the last row, which is nothing where spans meet.
    assert w[3, 75] > 0.99 and w[3, 70] == pytest.approx(w[1, 69])
    assert (w[3, :70 - half] == 0).all() and (w[3, 80 + half:] == 0).all()
    # The motion's own ends are not borders.
    assert w[0, 0] == 1 and w[2, 99] == 1


def test_a_span_shorter_than_the_ease_still_owns_its_middle():
    w = span_weights([(0, 50), (50, 53), (53, 100)], 100, ease=10)
    assert w[1, 51] > 0.5 and w[1, 51] == w[1].max()
    assert (w[1, :45] == 0).all() and (w[1, 59:] == 0).all()


def test_one_span_over_the_whole_motion_is_weight_one_everywhere():
    w = span_weights([(0, 30)], 30)
    assert (w[0] == 1).all() and (w[1] == 0).all()
    assert EASE_FRAMES == 10   # 0.5 s at 20 fps, the ease the module's docstring argues for


# ---------------------------------------------------------------- the blend

def _cond(b=1, n=24, s=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return Conditioning(torch.randn(b, 384, generator=g), torch.ones(b, n, dtype=torch.bool),
                        torch.randn(b, s, 384, generator=g), torch.ones(b, s, dtype=torch.bool),
                        torch.randn(b, n, 263, generator=g), torch.ones(b, n, dtype=torch.bool))


def test_each_part_predicts_the_whole_window_and_the_blend_is_per_frame():
    parts = [_cond(seed=i, s=i + 1) for i in range(3)]
    weights = span_weights([(0, 10), (10, 24)], 24, ease=4)[:2]              # (2, 24)
    composition = compose(parts[:2], weights).repeat(2)                      # B = 2, P = 2
    assert composition.count == 2 and composition.mask.shape == (2, 24)
    calls = []

    def fake(model, x_t, t, cond, scale):   # each row's x0: its caption's first number
        calls.append(x_t.shape[0])
        return cond.text_emb[:, :1, None].expand(-1, x_t.shape[1], x_t.shape[2]) + 0 * x_t

    x_t = torch.zeros(2, 24, 263)
    out = composition.predict(fake, SimpleNamespace(config=TINY), x_t,
                              torch.zeros(2, dtype=torch.long), 2.5)
    assert calls == [4]                                  # all parts of all samples, one call
    own = torch.stack([p.text_emb[0, 0] for p in parts[:2]])                 # (2,)
    expected = (torch.from_numpy(weights).float() * own[:, None]).sum(0)     # (24,)
    for b in range(2):
        torch.testing.assert_close(out[b, :, 0], expected)
    # select keeps each sample's parts together.
    second = composition.select(torch.tensor([1]))
    assert second.count == 2 and torch.equal(second.parts.text_emb,
                                             torch.cat([p.text_emb for p in parts[:2]]))


def test_stacking_pads_parts_at_weight_zero_and_frames_to_the_first_part():
    one = compose([_cond(n=20, seed=5)], np.ones((1, 20)))
    two = compose([_cond(n=24, seed=6), _cond(n=24, seed=7)],
                  span_weights([(0, 12), (12, 24)], 24)[:2])
    plain = _cond(n=16, seed=8)
    batch = stack_compositions([one, two, plain], 24)
    assert batch.count == 2 and batch.weights.shape == (3, 2, 24)
    torch.testing.assert_close(batch.weights.sum(1), torch.ones(3, 24))
    assert (batch.weights[0, 1] == 0).all() and (batch.weights[2, 1] == 0).all()
    assert torch.equal(batch.mask[0], torch.arange(24) < 20)
    assert torch.equal(batch.parts.text_emb[4], plain.text_emb[0])


# ---------------------------------------------------------------- sampling

@pytest.fixture(scope="module")
def model():
    return untrained_network(TINY)


def test_one_part_weighted_one_samples_exactly_as_its_conditioning(model):
    cond = _cond(b=1, n=24)
    config = SamplingConfig(steps=4, lam=0.5, seed=0)
    plain = sample(model, DiffusionSchedule(), cond, config, torch.Generator().manual_seed(3))
    composed = sample(model, DiffusionSchedule(), compose([cond], np.ones((1, 24))), config,
                      torch.Generator().manual_seed(3))
    assert torch.equal(plain, composed)


@pytest.mark.parametrize("guided", [guided_canonical, guided_reference])
def test_the_blend_lies_between_the_parts(model, guided):
    a, b = _cond(seed=1), _cond(seed=2)
    weights = span_weights([(0, 12), (12, 24)], 24, ease=4)[:2]
    x_t, t = torch.randn(1, 24, 263), torch.tensor([500])
    both = compose([a, b], weights).predict(guided, model, x_t, t, 2.5)
    alone_a, alone_b = guided(model, x_t, t, a, 2.5), guided(model, x_t, t, b, 2.5)
    torch.testing.assert_close(both[:, :10], alone_a[:, :10])    # inside a, away from the ease
    torch.testing.assert_close(both[:, 14:], alone_b[:, 14:])
    w = torch.from_numpy(weights).float()
    torch.testing.assert_close(both[0, 11], w[0, 11] * alone_a[0, 11] + w[1, 11] * alone_b[0, 11])


def test_known_frames_come_back_exactly_with_a_composition(model):
    composition = compose([_cond(seed=1), _cond(seed=2)],
                          span_weights([(0, 12), (12, 24)], 24)[:2])
    known = torch.randn(1, 24, 263)
    known_mask = torch.zeros(1, 24, 263, dtype=torch.bool)
    known_mask[:, :8] = True
    x = sample(model, DiffusionSchedule(), composition, SamplingConfig(steps=4),
               torch.Generator().manual_seed(0), known=known, known_mask=known_mask)
    assert torch.equal(x[known_mask], known[known_mask]) and torch.isfinite(x).all()


def test_compose_wants_one_row_of_weights_per_part():
    assert isinstance(compose([_cond()], np.ones((1, 24))), SpanComposition)
    with pytest.raises(ValueError, match="2 parts for 1 rows"):
        compose([_cond(), _cond()], np.ones((1, 24)))


# ---------------------------------------------------------------- the crops

def test_each_part_is_cropped_to_its_weight_and_the_context_either_side():
    weights = torch.from_numpy(span_weights([(0, 60), (60, 130), (130, 200)], 200,
                                            ease=10)).float()[None, :3]      # (1, 3, 200)
    mask = torch.ones(1, 200, dtype=torch.bool)
    first, end = part_crops(weights, mask, 20, 8)
    # Weight reaches half the ease past each border; 20 frames more; starts on 8s.
    assert first.tolist() == [[0, 32, 104]] and end.tolist() == [[85, 155, 200]]
    assert (first % 8 == 0).all()
    whole = part_crops(weights, mask, None, 8)
    assert whole[0].tolist() == [[0, 0, 0]] and whole[1].tolist() == [[200, 200, 200]]
    # A padded sample's crops end at its own last frame; a part without weight gets a token.
    short = torch.zeros(1, 2, 200)
    short[0, 0, :150] = 1.0
    first, end = part_crops(short, torch.arange(200)[None] < 120, 20, 8)
    assert first.tolist() == [[0, 0]] and end.tolist() == [[120, 8]]
    assert CONTEXT_FRAMES == 10   # half a second at 20 fps, what the docstring measured


@pytest.mark.parametrize("guided", [guided_canonical, guided_reference])
def test_a_cropped_part_is_its_own_prediction_on_its_crop(model, guided):
    n = 48
    a, b = _cond(n=n, seed=1), _cond(n=n, seed=2)
    weights = span_weights([(0, 24), (24, n)], n, ease=4)[:2]                # (2, 48)
    x_t, t = torch.randn(1, n, 263), torch.tensor([500])
    cropped = compose([a, b], weights, context=4).predict(guided, model, x_t, t, 2.5)
    # Part a's weight ends at frame 26, so it sees frames [0, 30); b's starts at 22: [16, 48).
    alone_a = guided(model, x_t[:, :30], t, _window(a, 0, 30), 2.5)
    alone_b = guided(model, x_t[:, 16:], t, _window(b, 16, n), 2.5)
    torch.testing.assert_close(cropped[:, :22], alone_a[:, :22])
    torch.testing.assert_close(cropped[:, 27:], alone_b[:, 27 - 16:])
    w = torch.from_numpy(weights).float()
    torch.testing.assert_close(cropped[0, 24], w[0, 24] * alone_a[0, 24]
                               + w[1, 24] * alone_b[0, 24 - 16])
    # Over the whole window (context None) part a's frames are not what its crop gives.
    whole = compose([a, b], weights, context=None).predict(guided, model, x_t, t, 2.5)
    torch.testing.assert_close(whole[:, :22], guided(model, x_t, t, a, 2.5)[:, :22])
    assert not torch.allclose(whole[:, :22], cropped[:, :22])


def _window(cond: Conditioning, first: int, end: int) -> Conditioning:
    """A conditioning's frames [first, end), by slicing (what the crop should equal)."""
    return Conditioning(cond.text_emb, cond.mask[:, first:end], cond.script_emb,
                        cond.script_mask, cond.reference[:, first:end],
                        cond.reference_mask[:, first:end])


def test_a_padded_batch_of_crops_gives_each_sample_what_it_gives_alone(model):
    long = compose([_cond(n=48, seed=1), _cond(n=48, seed=2)],
                   span_weights([(0, 24), (24, 48)], 48)[:2], context=8)
    short = compose([_cond(n=32, seed=3), _cond(n=32, seed=4)],
                    span_weights([(0, 10), (10, 32)], 32)[:2], context=8)
    batch = stack_compositions([long, short], 48, context=8)
    x_t, t = torch.randn(2, 48, 263), torch.tensor([300, 300])
    both = batch.predict(guided_reference, model, x_t, t, 2.5)
    torch.testing.assert_close(both[:1], long.predict(guided_reference, model, x_t[:1], t[:1], 2.5))
    torch.testing.assert_close(both[1:, :32], short.predict(guided_reference, model,
                                                            x_t[1:, :32], t[1:], 2.5))
