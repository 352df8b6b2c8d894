"""The BVH reader/writer on files written here (no ../shared needed)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from runtime.motion.bvh import BvhError, parse_bvh, read_bvh, write_bvh

# Two joints with six channels each (like Bandai-Namco's rig) and mixed Euler orders.
SIX_CHANNELS = """HIERARCHY
ROOT Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Arm
  {
    OFFSET 10 0 0
    CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
    JOINT Hand
    {
      OFFSET 0 5 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 2 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0   10 0 0 0 0 0   0 0 0
1 2 3 90 0 0  12 0 0 0 0 90  0 0 0
"""


def test_parses_hierarchy_channels_and_end_sites():
    bvh = parse_bvh(SIX_CHANNELS)
    assert bvh.names == ["Root", "Arm", "Hand"]
    assert [j.parent for j in bvh.joints] == [-1, 0, 1]
    assert bvh.joints[1].channels[3:] == ("Yrotation", "Xrotation", "Zrotation")
    np.testing.assert_array_equal(bvh.joints[2].end_site, [0, 2, 0])
    assert bvh.motion.shape == (2, 15)
    assert abs(bvh.fps - 30) < 1e-3


def test_forward_kinematics_uses_position_channels_and_rotation_order():
    positions, _ = parse_bvh(SIX_CHANNELS).forward_kinematics()
    # Frame 0: no rotation; the Arm's position channels (10, 0, 0) replace its offset.
    np.testing.assert_allclose(positions[0], [[1, 2, 3], [11, 2, 3], [11, 7, 3]], atol=1e-12)
    # Frame 1: root turned 90 degrees about Z carries the arm (now 12 long) to +Y; the
    # arm's own 90 degrees about Z adds to the root's: the hand's +Y offset points to -Y.
    np.testing.assert_allclose(positions[1, 1], [1, 14, 3], atol=1e-9)
    np.testing.assert_allclose(positions[1, 2], [1, 14 - 5, 3], atol=1e-9)


def test_intrinsic_euler_order_matters():
    text = SIX_CHANNELS.replace("0 0 0   10 0 0 0 0 0", "30 60 0   10 0 0 0 0 0")
    _, rotations = parse_bvh(text).forward_kinematics()
    expected = Rotation.from_euler("ZXY", [30, 60, 0], degrees=True).as_matrix()
    np.testing.assert_allclose(rotations[0, 0], expected, atol=1e-12)
    wrong = Rotation.from_euler("zxy", [30, 60, 0], degrees=True).as_matrix()
    assert not np.allclose(rotations[0, 0], wrong)


@pytest.mark.parametrize("text, message", [
    ("hello", "not a BVH"),
    (SIX_CHANNELS.replace("CHANNELS 3 Xrotation", "CHANNELS 3 Qrotation"), "unknown channel"),
    (SIX_CHANNELS.replace("Frames: 2", "Frames: 9"), "expected 9 frames"),
    (SIX_CHANNELS.replace("OFFSET 10 0 0", "OFFSET ten 0 0"), "bad number"),
    (SIX_CHANNELS.replace("Frame Time: 0.0333333", "Frame Time: 0"), "Frame Time"),
])
def test_malformed_files_raise_clear_errors(text, message):
    with pytest.raises(BvhError, match=message):
        parse_bvh(text)


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(BvhError, match="nope.bvh"):
        read_bvh(tmp_path / "nope.bvh")


def test_write_then_read_reproduces_rotations_and_positions(tmp_path):
    rng = np.random.default_rng(0)
    frames = 5
    rotations = Rotation.random(frames * 3, random_state=1).as_matrix().reshape(frames, 3, 3, 3)
    offsets = np.array([[0, 0, 0], [0, 10, 0], [5, 0, 0]], float)
    root = rng.normal(size=(frames, 3)) * 20
    path = tmp_path / "chain.bvh"
    write_bvh(path, names=["a", "b", "c"], parents=[-1, 0, 1], offsets=offsets,
              root_positions=root, rotations=rotations, frame_time=0.05,
              end_sites={2: np.array([0, 3.0, 0])})
    bvh = read_bvh(path)
    assert bvh.names == ["a", "b", "c"] and abs(bvh.frame_time - 0.05) < 1e-9
    _, local = bvh.local_transforms()
    np.testing.assert_allclose(local, rotations, atol=1e-6)
    positions, _ = bvh.forward_kinematics()
    expected_b = root + np.einsum("fab,b->fa", rotations[:, 0], offsets[1])
    np.testing.assert_allclose(positions[:, 1], expected_b, atol=1e-4)
