import numpy as np
import pytest

from runtime.motion.skeleton import HUMANML3D, KIT, mirror_joints, skeleton_for


def test_parents_follow_the_kinematic_chains():
    assert HUMANML3D.parents[0] == -1
    assert HUMANML3D.parents[HUMANML3D.index("l_wrist")] == HUMANML3D.index("l_elbow")
    assert HUMANML3D.parents[HUMANML3D.index("l_collar")] == HUMANML3D.index("spine3")
    assert all(p < j for j, p in enumerate(HUMANML3D.parents) if p >= 0)


def test_template_offsets_have_template_lengths():
    offsets = HUMANML3D.template_offsets()
    assert offsets.shape == (22, 3)
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), HUMANML3D.bone_lengths)


def test_mirror_pairs_are_left_right_names():
    for left, right in HUMANML3D.mirror_pairs:
        assert HUMANML3D.names[left].startswith("l_")
        assert HUMANML3D.names[right] == "r_" + HUMANML3D.names[left][2:]


def test_mirroring_twice_is_identity_and_once_is_not():
    joints = np.random.default_rng(0).normal(size=(7, 22, 3))
    once = mirror_joints(joints)
    assert not np.allclose(once, joints)
    np.testing.assert_array_equal(mirror_joints(once), joints)
    # The left wrist of the mirror is the right wrist reflected through x = 0.
    np.testing.assert_array_equal(once[:, 20], joints[:, 21] * [-1, 1, 1])


def test_skeleton_for_joint_counts():
    assert skeleton_for(22) is HUMANML3D
    assert skeleton_for(21) is KIT
    with pytest.raises(ValueError, match="no skeleton with 17 joints"):
        skeleton_for(17)
