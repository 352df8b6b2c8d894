"""Joint-group edits, extend/prepend and no-prompt generation on a tiny random model
(the properties hold for any weights): kept features bit for bit, the groups' columns."""
import numpy as np
import pytest

from runtime.model.checkpoint import load_checkpoint, save_checkpoint
from runtime.model.editing import upper_body_mask
from runtime.motion.features import HUMANML3D_LAYOUT, Normalizer, recover_root
from runtime.model.joint_groups import (PRESETS, columns_of, joint_group_mask, joints_of,
                                  parse_joints)
from runtime.model.network import AMDConfig
from runtime.pipeline import AMDPipeline, GenerationRequest
from runtime.model.sampling import SamplingConfig
from runtime.model.schedule import ScheduleConfig
from runtime.motion.skeleton import HUMANML3D, LOWER_BODY_JOINTS
from support import spy_on_sampler, untrained_network

TINY = AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1, encoder_layers=1,
                 dropout=0.0, max_frames=48, max_scripts=4)
LAYOUT = HUMANML3D_LAYOUT


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory, reference):
    features, _ = reference
    folder = tmp_path_factory.mktemp("ckpt")
    save_checkpoint(folder, untrained_network(TINY), Normalizer.fit([features]),
                    ScheduleConfig())
    return AMDPipeline(load_checkpoint(folder), database=None,
                       decomposer=lambda text: [p.strip() for p in text.split(" then ")])


def _request(**kw):
    kw.setdefault("sampling", SamplingConfig(steps=4, seed=1))
    kw.setdefault("prompt", "wave")
    return GenerationRequest(**kw)


# --------------------------------------------------------------------------- the groups
def test_every_feature_belongs_to_exactly_one_joint():
    owners = np.zeros(LAYOUT.dim, int)
    for j in range(22):
        owners[columns_of((j,), LAYOUT)] += 1
    assert (owners == 1).all()
    assert set(columns_of((0,), LAYOUT)) >= set(range(4))                 # root -> pelvis
    contacts = {HUMANML3D.names[j] for j in range(22)
                if set(columns_of((j,), LAYOUT)) & set(range(259, 263))}
    assert contacts == {"l_ankle", "l_foot", "r_ankle", "r_foot"}


def test_presets_by_name():
    assert joints_of(["legs"]) == LOWER_BODY_JOINTS
    assert set(joints_of(["upper_body"])) == set(range(22)) - set(LOWER_BODY_JOINTS)
    assert joints_of(["whole_body"]) == tuple(range(22))
    assert joints_of(["arms"]) == joints_of(["left_arm", "right_arm"])
    assert parse_joints("head, l_wrist") == tuple(sorted(
        HUMANML3D.index(n) for n in ("neck", "head", "l_wrist")))
    assert set(PRESETS) == {"left_arm", "right_arm", "arms", "head", "legs", "upper_body",
                            "whole_body"}
    for bad in ("left_leg", "", " , "):
        with pytest.raises(ValueError, match="neither a joint|no joints"):
            parse_joints(bad)


def test_upper_body_preset_is_the_upper_body_mask():
    new = joint_group_mask(60, 10, 40, joints_of(["upper_body"]), LAYOUT)
    np.testing.assert_array_equal(new, upper_body_mask(60, 10, 40, LAYOUT))


# --------------------------------------------------------------------------- edits
@pytest.mark.parametrize("group", ["left_arm", "right_arm", "head", "arms"])
def test_a_group_edit_keeps_every_other_feature_bit_exact(pipeline, reference, group):
    motion = reference[0][:48].copy()
    joints = joints_of([group])
    result = pipeline.edit_joints(motion, 8, 40, joints, _request())
    edited = columns_of(joints, LAYOUT)
    kept = np.setdiff1d(np.arange(LAYOUT.dim), edited)
    assert np.array_equal(result.features[:, kept], motion[:, kept])
    assert np.array_equal(result.features[np.r_[0:8, 40:48]], motion[np.r_[0:8, 40:48]])
    assert not np.allclose(result.features[8:40, edited], motion[8:40, edited])
    others = [j for j in range(22) if j not in joints]
    from runtime.motion.features import recover_joints
    original = recover_joints(motion.astype(np.float64))
    assert np.abs(result.joints[:, others] - original[:, others]).max() < 1e-5


def test_the_upper_body_preset_edits_exactly_like_edit_upper_body(pipeline, reference):
    motion = reference[0][:48].copy()
    a = pipeline.edit_joints(motion, 8, 40, joints_of(["upper_body"]), _request())
    b = pipeline.edit_upper_body(motion, 8, 40, _request())
    assert np.array_equal(a.features, b.features) and np.array_equal(a.joints, b.joints)


def test_editing_the_legs_moves_the_root_and_keeps_the_path_after(pipeline, reference):
    import torch
    motion = reference[0][:48].copy()
    result = pipeline.edit_joints(motion, 8, 32, joints_of(["legs"]), _request())
    assert not np.allclose(result.features[8:32, :4], motion[8:32, :4])     # the root moves
    kept = np.setdiff1d(np.arange(LAYOUT.dim), columns_of(LOWER_BODY_JOINTS, LAYOUT))
    assert np.array_equal(result.features[:, kept], motion[:, kept])

    def root(x):
        return recover_root(torch.from_numpy(np.asarray(x, np.float64)))[1].numpy()
    np.testing.assert_allclose(root(result.features)[32:], root(motion)[32:], atol=1e-4)


def test_whole_body_is_the_inbetween(pipeline, reference):
    motion = reference[0][:48].copy()
    a = pipeline.edit_joints(motion, 8, 32, joints_of(["whole_body"]), _request())
    b = pipeline.inbetween(motion, 8, 32, _request())
    assert np.array_equal(a.features, b.features)


# --------------------------------------------------------------------------- extend
@pytest.mark.parametrize("before", [False, True])
def test_extend_and_prepend_keep_the_motion_and_add_frames(pipeline, reference, before):
    motion = reference[0][:30].copy()
    result = pipeline.extend(motion, _request(seconds=0.5), before=before)
    assert result.features.shape == (40, LAYOUT.dim)
    kept, new = (slice(10, 40), slice(0, 10)) if before else (slice(0, 30), slice(30, 40))
    assert np.array_equal(result.features[kept], motion)
    assert np.isfinite(result.joints).all()
    assert np.abs(result.features[new]).max() > 0
    # the join: the step into (or out of) the new frames is no teleport
    joints = result.joints
    border = 9 if before else 29
    step = np.linalg.norm(joints[border + 1, 0] - joints[border, 0])
    assert step < 0.5


def test_extend_uses_only_what_fits_and_refuses_too_long(pipeline, reference):
    motion = reference[0][:100].copy()
    result = pipeline.extend(motion, _request(seconds=1.0))           # 28 of 100 frames seen
    assert result.features.shape == (120, LAYOUT.dim)
    assert np.array_equal(result.features[:100], motion)
    with pytest.raises(ValueError, match="at most 46 new frames"):
        pipeline.extend(motion, _request(seconds=3.0))
    with pytest.raises(ValueError, match="at least 2"):
        pipeline.extend(motion[:1], _request(seconds=0.5))


# --------------------------------------------------------------------------- no prompt
def test_no_prompt_only_by_choice(pipeline):
    with pytest.raises(ValueError, match="prompt is empty"):
        pipeline.generate(_request(prompt="", seconds=1.0))
    a = pipeline.generate(_request(prompt="", seconds=1.0, unconditional=True))
    assert a.scripts == [] and a.features.shape == (20, LAYOUT.dim) and a.branch_rate == 0.0
    # The text never reaches the model: any prompt, any guidance scale, the same motion
    # (to float rounding: with two torch threads the two runs' kernels may add in another
    # order, 1e-7 apart; a prompt that reached the model would move it by far more).
    b = pipeline.generate(_request(prompt="jump", seconds=1.0, unconditional=True,
                                   sampling=SamplingConfig(steps=4, seed=1, guidance=7.0,
                                                           lam=1.0)))
    np.testing.assert_allclose(a.features, b.features, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="takes no scripts"):
        pipeline.generate(_request(unconditional=True, scripts=("wave",)))
    long = pipeline.generate(_request(prompt="", seconds=4.0, unconditional=True))
    assert long.features.shape == (80, LAYOUT.dim)


# --------------------------------------------------------------------------- variations
def test_variations_are_one_batched_sampling_run(pipeline, monkeypatch):
    seen = spy_on_sampler(monkeypatch)
    results = pipeline.generate_variations(_request(seconds=1.0), 4)
    assert [c.mask.shape[0] for c in seen] == [4] and len(results) == 4
    assert len({r.features.tobytes() for r in results}) == 4             # all different
    again = pipeline.generate_variations(_request(seconds=1.0), 4)
    assert all(np.array_equal(a.features, b.features) for a, b in zip(results, again))
