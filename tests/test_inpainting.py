"""The sampler's inpainting: known features exact, free ones beside them pulled to the
nearest kept frame and easing off over the border blend."""
import pytest
import torch

from runtime.model.inpainting import Inpainting


def _range_mask(frames=30, features=5, start=10, end=20):
    mask = torch.ones(1, frames, features, dtype=torch.bool)
    mask[:, start:end] = False
    return mask


def test_known_features_come_back_exactly_and_free_ones_lean_to_the_nearest_kept_frame():
    known = torch.randn(1, 30, 5, generator=torch.Generator().manual_seed(0))
    mask = _range_mask()
    inpainting = Inpainting.build(known, mask, blend=4)
    x0 = torch.randn(1, 30, 5, generator=torch.Generator().manual_seed(1))
    out = inpainting.apply(x0)
    assert torch.equal(out[mask], known[mask])
    assert torch.equal(inpainting.hold[0, 10:15], known[0, 9:10].expand(5, 5))   # before
    assert torch.equal(inpainting.hold[0, 15:20], known[0, 20:21].expand(5, 5))  # after
    pull = inpainting.pull[0, :, 0]
    assert (pull[10:14].diff() < 0).all() and (pull[16:20].diff() > 0).all()     # easing off
    assert pull[10] == pull[19] and 0.85 < float(pull[10]) < 1.0
    assert (pull[14:16] == 0).all()                   # more than `blend` frames from a border
    assert torch.equal(out[0, 14:16], x0[0, 14:16])
    expected = x0[0, 11] + float(pull[11]) * (known[0, 9] - x0[0, 11])
    assert torch.allclose(out[0, 11], expected, atol=1e-6)


def test_no_blend_is_plain_replacement():
    known, x0 = torch.zeros(1, 30, 5), torch.ones(1, 30, 5)
    mask = _range_mask()
    out = Inpainting.build(known, mask, blend=0).apply(x0)
    assert torch.equal(out, torch.where(mask, known, x0))


def test_each_feature_leans_to_its_own_kept_frames():
    """Edit Upper Body: the lower body's columns are known on every frame, the upper body's
    only outside the range; a long motion's later window: only the first frames are known,
    so nothing pulls from beyond the window's end; a column known nowhere is left alone."""
    known = torch.arange(30.0).view(1, 30, 1).expand(1, 30, 3).clone()
    mask = torch.ones(1, 30, 3, dtype=torch.bool)
    mask[:, 10:20, 0] = False          # an upper-body column
    mask[:, 8:, 1] = False             # a later window: known up to frame 7
    mask[:, :, 2] = False              # known nowhere
    inpainting = Inpainting.build(known, mask, blend=4)
    assert torch.equal(inpainting.hold[0, 10:15, 0], torch.full((5,), 9.0))
    assert torch.equal(inpainting.hold[0, 8:30, 1], torch.full((22,), 7.0))
    assert (inpainting.pull[0, 8:12, 1] > 0).all() and (inpainting.pull[0, 12:, 1] == 0).all()
    assert (inpainting.pull[0, :, 2] == 0).all()


def test_a_negative_border_blend_is_refused():
    from runtime.model.sampling_config import SamplingConfig
    with pytest.raises(ValueError, match="border blend"):
        SamplingConfig(border_blend=-1).validate()
