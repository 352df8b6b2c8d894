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
    _, skeleton = _skeleton_of_identity_normaliser()
    known, x0 = torch.zeros(1, 30, 263), torch.ones(1, 30, 263)
    mask = _range_mask(features=263)
    out = Inpainting.build(known, mask, blend=0, skeleton=skeleton).apply(x0)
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
    longer = Inpainting.build(known, mask, blend=200)     # longer than the window
    assert (longer.pull[0, :, 2] == 0).all() and (longer.pull[0, 12:, 1] > 0).all()


def test_a_negative_border_blend_is_refused():
    from runtime.model.sampling_config import SamplingConfig
    with pytest.raises(ValueError, match="border blend"):
        SamplingConfig(border_blend=-1).validate()


def _skeleton_of_identity_normaliser():
    import numpy as np
    from runtime.model.inpainting import SkeletonColumns
    from runtime.motion.features import FeatureLayout, Normalizer
    layout = FeatureLayout.for_dim(263)
    return layout, SkeletonColumns.of(layout, Normalizer(np.zeros(263, np.float32),
                                                  np.ones(263, np.float32)))


def test_the_pull_turns_bones_instead_of_shrinking_them_through_nothing():
    """Two poses whose left forearm points opposite ways: a straight blend of the points
    shrinks the forearm to nothing halfway and flips it there; the skeleton's blend keeps
    its length and turns it by the same angle for the same change of weight."""
    layout, skeleton = _skeleton_of_identity_normaliser()
    a = torch.randn(1, 263, generator=torch.Generator().manual_seed(0)) * 0.3
    ja = skeleton.positions(a)
    jb = ja.clone()
    forearm = ja[0, 20] - ja[0, 18]
    jb[0, 20] = jb[0, 18] - forearm + torch.tensor([0.0, 0.0, 0.01])  # nearly opposite
    jb[0, 21] = jb[0, 20] + (ja[0, 21] - ja[0, 20])
    w = torch.linspace(0, 1, 21)
    blended = skeleton.blend(ja.expand(21, -1, -1), jb.expand(21, -1, -1), w)    # (21, 22, 3)
    bone = blended[:, 20] - blended[:, 18]
    straight = torch.lerp(ja[0, 20] - ja[0, 18], jb[0, 20] - jb[0, 18], w[:, None])
    assert straight.norm(dim=-1).min() < 0.1 * forearm.norm()            # what lerp does
    lengths = torch.lerp(forearm.norm(), (jb[0, 20] - jb[0, 18]).norm(), w)
    assert torch.allclose(bone.norm(dim=-1), lengths, atol=1e-5)
    unit = bone / bone.norm(dim=-1, keepdim=True)
    steps = torch.rad2deg(torch.arccos((unit[1:] * unit[:-1]).sum(-1).clamp(-1, 1)))
    assert steps.max() - steps.min() < 0.5 and steps.max() < 10          # 180° / 20 steps
    assert torch.allclose(blended[0], ja[0], atol=1e-5) and torch.allclose(blended[-1], jb[0], atol=1e-5)
    exactly = ja.clone()
    exactly[0, 20] = exactly[0, 18] - forearm                              # exactly opposite
    turned = skeleton.blend(ja.expand(21, -1, -1), exactly.expand(21, -1, -1), w)
    assert torch.allclose((turned[:, 20] - turned[:, 18]).norm(dim=-1), forearm.norm().expand(21),
                          atol=1e-5)
    assert torch.allclose(turned[-1, 20], exactly[0, 20], atol=1e-5)


def test_whole_free_frames_pull_bones_and_the_other_features_lean_one_by_one():
    layout, skeleton = _skeleton_of_identity_normaliser()
    known = torch.randn(1, 30, 263, generator=torch.Generator().manual_seed(2)) * 0.3
    x0 = torch.randn(1, 30, 263, generator=torch.Generator().manual_seed(3)) * 0.3
    mask = torch.ones(1, 30, 263, dtype=torch.bool)
    mask[:, 10:20] = False                               # an in-between's range
    inpainting = Inpainting.build(known, mask, blend=4, skeleton=skeleton)
    out = inpainting.apply(x0)
    plain = Inpainting.build(known, mask, blend=4).apply(x0)
    assert torch.equal(out[mask], known[mask])
    w = inpainting.pull[0, 11, 0]
    expected = skeleton.blend(skeleton.positions(x0[0, 11]), skeleton.positions(known[0, 9]), w)
    assert torch.allclose(skeleton.positions(out[0, 11]), expected, atol=1e-5)
    assert not torch.allclose(out[0, 11, layout.ric], plain[0, 11, layout.ric])
    others = torch.ones(263, dtype=torch.bool)
    others[layout.ric] = False
    assert torch.equal(out[0, 11, others], plain[0, 11, others])          # the rest: features
    assert torch.equal(out[0, 14:16], x0[0, 14:16])                       # no pull there


def test_partly_known_frames_grow_the_free_bones_from_the_kept_joints():
    """Edit Upper Body's frames keep the legs and pelvis: the free joints' bones turn from
    the network's direction to the kept frame's and start from the kept parent, so the
    forearm keeps its length where a point-by-point blend shrinks it through nothing."""
    import numpy as np
    from runtime.model.editing import upper_body_mask
    from runtime.motion.skeleton import HUMANML3D, LOWER_BODY_JOINTS
    layout, skeleton = _skeleton_of_identity_normaliser()
    known = torch.randn(1, 30, 263, generator=torch.Generator().manual_seed(2)) * 0.3
    x0 = torch.randn(1, 30, 263, generator=torch.Generator().manual_seed(3)) * 0.3
    mask = torch.from_numpy(upper_body_mask(30, 10, 20, layout))[None]
    # Frame 11's left forearm points the other way from frame 9's (kept) one; the pull is
    # halfway there, where a straight blend of the points shrinks it the most.
    joints = skeleton.positions(x0[0, 11])
    kept = skeleton.positions(known[0, 9])
    elbow, wrist = HUMANML3D.index("l_elbow"), HUMANML3D.index("l_wrist")
    joints[wrist] = joints[elbow] - (kept[wrist] - kept[elbow]) + torch.tensor([0.0, 0.0, 0.01])
    x0[0, 11, layout.ric] = skeleton.ric_columns(joints)
    inpainting = Inpainting.build(known, mask, blend=3, skeleton=skeleton)
    out = inpainting.apply(x0)
    plain = Inpainting.build(known, mask, blend=3).apply(x0)
    assert torch.equal(out[mask], known[mask])                            # legs exact
    got, straight = skeleton.positions(out[0, 11]), skeleton.positions(plain[0, 11])
    length = lambda j: (j[wrist] - j[elbow]).norm()                       # noqa: E731
    w = float(inpainting.pull[0, 11, layout.ric][3 * (wrist - 1)])
    assert 0.4 < w < 0.6
    between = torch.lerp(length(joints), length(kept), w)
    assert abs(length(got) - between) < 1e-5                              # the bone's length
    assert length(straight) < 0.2 * between                               # what points do
    # A joint whose parent is kept (the spine on the pelvis) grows from between the
    # network's pelvis and the kept one, towards the kept frame's own bone.
    spine = HUMANML3D.index("spine1")
    free = torch.ones(22, dtype=torch.bool)
    free[list(LOWER_BODY_JOINTS)] = False
    assert free[spine] and not free[0] and skeleton.parents[spine] == 0
    anchor = torch.lerp(joints[0], skeleton.positions(known[0, 11])[0], w)
    assert torch.allclose(got[0], skeleton.positions(known[0, 11])[0])    # the kept pelvis
    assert torch.allclose((got[spine] - anchor).norm(), torch.lerp(
        (joints[spine] - joints[0]).norm(), (kept[spine] - kept[0]).norm(), w), atol=1e-5)
    # Past the blend (frames 13-16) the free joints are exactly the network's.
    assert torch.allclose(skeleton.positions(out[0, 13:17])[:, free],
                          skeleton.positions(x0[0, 13:17])[:, free], atol=1e-5)
    assert np.isfinite(out.numpy()).all()
