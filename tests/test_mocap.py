"""Each rig family on a real clip from ../shared, and the generic pieces on made-up data."""
import numpy as np
import pytest

from runtime.motion.bvh import BvhError, parse_bvh
from runtime.motion.skeleton import FPS
from runtime.data.mocap import detect_family, leg_length, load_mocap, resample
from runtime.data.motion_bvh import write_motion_bvh
from runtime.motion.skeleton import HUMANML3D
from conftest import requires_shared

L_SHOULDER, R_SHOULDER, HEAD = 16, 17, 15


def test_resample_to_20_fps_interpolates_linearly():
    t = np.arange(31) / 30.0                                     # one second at 30 fps
    joints = np.repeat(np.stack([t, 2 * t, 0 * t], -1)[:, None], 22, axis=1)
    out = resample(joints, 30.0)
    assert out.shape == (21, 22, 3)
    np.testing.assert_allclose(out[:, 0, 0], np.arange(21) / FPS, atol=1e-12)


def test_unknown_rig_is_named_in_the_error():
    text = "HIERARCHY\nROOT Foo\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n" \
           "MOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n"
    with pytest.raises(BvhError, match="unsupported skeleton"):
        detect_family(parse_bvh(text).names)


def test_wrong_units_are_caught(tmp_path):
    from runtime.motion.pose import forward_kinematics, rest_offsets
    local = np.tile([1.0, 0, 0, 0], (5, 22, 1))
    # A 22-joint motion whose BVH is in metres although the family is centimetres.
    joints = forward_kinematics(local, np.tile([0, 0.9, 0], (5, 1)),
                                rest_offsets(HUMANML3D.bone_lengths)) * 0.01
    path = tmp_path / "tiny.bvh"
    write_motion_bvh(path, joints)
    with pytest.raises(BvhError, match="units"):
        load_mocap(path)


@requires_shared
@pytest.mark.parametrize("relative, skip, family", [
    ("bandai/dataset/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_walk_normal_001.bvh", 0, "bandai-namco"),
    ("cmu/bvh11/resources/131_01.bvh", 0, "cmu-31"),
    ("cmu/iclone-cmu/All_BVH/subjects/002/002_01.bvh", 0, "character-creator"),
])
def test_real_rigs_map_to_a_plausible_human(extracted_sources, relative, skip, family):
    root = extracted_sources["bandai"].parent
    clip = load_mocap(root / relative, skip_frames=skip)
    assert clip.family == family
    joints = clip.joints
    duration = (clip.source_frames - 1 - skip) / clip.source_fps
    assert len(joints) == int(np.floor(duration * FPS + 1e-6)) + 1
    assert 0.6 <= leg_length(joints) <= 1.0                      # metres
    height = joints[:, HEAD, 1] - joints[:, :, 1].min(axis=1)
    assert np.median(height) > 1.1                                # Y is up
    # A walk goes forward: the left shoulder is on the left of the direction of travel.
    travel = joints[-1, 0] - joints[0, 0]
    left = joints[:, L_SHOULDER] - joints[:, R_SHOULDER]
    side = np.cross([0, 1, 0], travel * [1, 0, 1])                # points to the walker's left
    assert np.mean(left @ side) > 0
    assert np.linalg.norm(travel * [1, 0, 1]) > 0.5


@requires_shared
def test_character_creator_leading_t_pose_is_dropped(extracted_sources):
    from runtime.motion.bvh import read_bvh
    from runtime.data.mocap import CHARACTER_CREATOR, map_to_smpl
    path = extracted_sources["cmu"] / "iclone-cmu/All_BVH/subjects/007/007_07.bvh"
    raw = map_to_smpl(read_bvh(path), CHARACTER_CREATOR)
    assert np.abs(raw[1] - raw[0]).max() > 2.0       # the prepended T-pose, metres away
    clip = load_mocap(path).joints
    assert np.abs(np.diff(clip[:5], axis=0)).max() < 0.2
    # A trial without one keeps its first frame.
    plain = extracted_sources["cmu"] / "iclone-cmu/All_BVH/subjects/002/002_01.bvh"
    np.testing.assert_allclose(load_mocap(plain).joints[0],
                               map_to_smpl(read_bvh(plain), CHARACTER_CREATOR)[0])
