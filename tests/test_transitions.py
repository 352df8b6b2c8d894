import numpy as np
import pytest

from runtime.data.transitions import from_root_relative, join_clips, to_root_relative

FEET = [7, 8, 10, 11]


def _walk(frames, speed=0.05, turn=0.0, phase=0.0):
    """A stick figure walking along its facing direction (metres per frame, radians)."""
    from runtime.motion.pose import forward_kinematics, rest_offsets
    from runtime.motion.skeleton import HUMANML3D
    t = np.arange(frames)
    swing = 0.4 * np.sin(0.3 * t + phase)
    local = np.zeros((frames, 22, 4))
    local[..., 0] = 1
    heading = turn * t
    local[:, 0] = np.stack([np.cos(heading / 2), 0 * t, np.sin(heading / 2), 0 * t], -1)
    for joint, sign in ((1, 1), (2, -1)):
        local[:, joint] = np.stack([np.cos(sign * swing / 2), np.sin(sign * swing / 2), 0 * t, 0 * t], -1)
    step = np.stack([np.sin(heading), 0 * t, np.cos(heading)], -1) * speed
    root = np.cumsum(step, axis=0) + [0, 0.9, 0]
    return forward_kinematics(local, root, rest_offsets(HUMANML3D.bone_lengths))


def test_root_relative_round_trip_is_exact():
    joints = _walk(50, turn=0.03)
    assert np.abs(from_root_relative(to_root_relative(joints)) - joints).max() < 1e-9


def test_join_keeps_first_clip_and_copies_second_rigidly():
    a, b = _walk(60), _walk(50, speed=0.02, turn=0.05, phase=1.0)
    joined, spans = join_clips([a, b], blend=10)
    assert joined.shape == (100, 22, 3) and spans == [(0, 60), (50, 100)]
    np.testing.assert_allclose(joined[:50], a[:50], atol=1e-9)
    # After the blend the second clip is a rigid motion of itself: pairwise joint
    # distances inside each frame are the source's.
    tail, source = joined[60:], b[10:]
    d_tail = np.linalg.norm(tail[:, :, None] - tail[:, None], axis=-1)
    d_src = np.linalg.norm(source[:, :, None] - source[:, None], axis=-1)
    np.testing.assert_allclose(d_tail, d_src, atol=1e-9)


def test_join_has_no_teleport():
    a, b, c = _walk(60), _walk(40, speed=0.0, phase=2.0), _walk(50, turn=-0.04)
    # Put the second clip far away and turned: the join must ignore its placement.
    b = b @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]).T + [5.0, 0, -3.0]
    joined, _ = join_clips([a, b, c], blend=8)
    steps = np.linalg.norm(np.diff(joined[:, FEET], axis=0), axis=-1).max()
    source_steps = max(np.linalg.norm(np.diff(x[:, FEET], axis=0), axis=-1).max() for x in (a, b, c))
    assert steps <= 1.2 * source_steps
    root_steps = np.linalg.norm(np.diff(joined[:, 0, [0, 2]], axis=0), axis=-1)
    assert root_steps.max() <= 0.05 + 1e-6


def test_join_rejects_short_clips():
    with pytest.raises(ValueError, match="longer than"):
        join_clips([_walk(30), _walk(12), _walk(30)], blend=10)
