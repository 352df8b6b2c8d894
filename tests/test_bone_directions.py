"""A bone the network shrank takes the direction of the frames around it
(``runtime.motion.bone_directions``), in the retarget and in the BVH a motion is written as."""
import numpy as np
from scipy.spatial.transform import Rotation

from runtime.motion.bone_directions import LONG, mended_directions, trusted_share
from runtime.motion.pose import rest_offsets
from runtime.motion.skeleton import HUMANML3D

ELBOW, WRIST = HUMANML3D.index("l_elbow"), HUMANML3D.index("l_wrist")
COLLAPSED = [30, 31, 32]


def _tpose(frames: int) -> np.ndarray:
    offsets = rest_offsets(np.asarray(HUMANML3D.bone_lengths))
    heads = np.zeros((22, 3))
    for j, p in enumerate(HUMANML3D.parents):
        if p >= 0:
            heads[j] = heads[p] + offsets[j]
    return np.repeat((heads + [0, 0.95, 0])[None], frames, axis=0)


def _swinging_forearm(collapse: bool) -> np.ndarray:
    """A T-pose whose left forearm swings 90° forward over 60 frames (1.5° a frame); with
    ``collapse`` the wrist comes to 2 cm from the elbow on three frames, pointing back the
    way the model's shrunken forearms point: wherever."""
    joints = _tpose(60)
    forearm = joints[0, WRIST] - joints[0, ELBOW]
    angles = np.radians(np.linspace(0, 90, 60))
    turned = Rotation.from_rotvec(np.outer(angles, [0, 1.0, 0])).apply(forearm)
    joints[:, WRIST] = joints[:, ELBOW] + turned
    if collapse:
        wherever = np.array([[0, 0, -1.0], [0, -1.0, 0], [0.3, 0.9, 0.3]])
        joints[COLLAPSED, WRIST] = joints[COLLAPSED, ELBOW] + 0.02 * (
            wherever / np.linalg.norm(wherever, axis=-1, keepdims=True))
    return joints


def _tpose_rig():
    """A rig whose reference pose is ``_tpose`` in Blender's axes, one bone per joint."""
    from runtime.retarget.retarget import RigRest, to_blender
    return RigRest(tuple(HUMANML3D.names), tuple(HUMANML3D.parents), to_blender(_tpose(1)[0]),
                   np.broadcast_to(np.eye(3), (22, 3, 3)).copy(), tuple(False for _ in range(22)))


def _turns(joints: np.ndarray) -> np.ndarray:
    d = joints[:, WRIST] - joints[:, ELBOW]
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1, 1)))


def test_a_motion_whose_bones_keep_their_lengths_comes_back_unchanged():
    joints = _swinging_forearm(collapse=False)
    assert mended_directions(joints) is joints
    lengths = np.full(50, 0.25)
    lengths[10] = LONG * 0.25 * 0.99                      # just under LONG: partly its own
    share = trusted_share(lengths)
    assert share[0] == 1.0 and 0.9 < share[10] < 1.0


def test_a_shrunken_forearm_points_where_the_frames_around_it_do():
    joints = _swinging_forearm(collapse=True)
    assert _turns(joints).max() > 90                      # the generated forearm flips
    mended = mended_directions(joints)
    assert _turns(mended).max() < 2.0                     # the swing's own 1.5° a frame
    smooth = _swinging_forearm(collapse=False)
    d = mended[COLLAPSED, WRIST] - mended[COLLAPSED, ELBOW]
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 0.02, atol=1e-9)   # length kept
    want = smooth[COLLAPSED, WRIST] - smooth[COLLAPSED, ELBOW]
    cos = (d * want).sum(-1) / np.linalg.norm(d, axis=-1) / np.linalg.norm(want, axis=-1)
    assert (cos > np.cos(np.radians(1.0))).all()          # on the swing's path
    others = [j for j in range(22) if j != WRIST]
    np.testing.assert_array_equal(mended[:, others], joints[:, others])
    kept = np.setdiff1d(np.arange(60), COLLAPSED)
    np.testing.assert_array_equal(mended[kept], joints[kept])


def test_what_hangs_below_a_mended_bone_moves_with_it():
    """The left upper arm shrinks on three frames: the elbow turns back onto the arm's
    line and the forearm (whose length and direction hold) goes with it."""
    joints = _tpose(40)
    shoulder = HUMANML3D.index("l_shoulder")
    joints[COLLAPSED, ELBOW] = joints[COLLAPSED, shoulder] + [0, -0.02, 0]   # 2 cm, down
    joints[COLLAPSED, WRIST] = joints[COLLAPSED, ELBOW] + (joints[0, WRIST] - joints[0, ELBOW])
    mended = mended_directions(joints)
    upper = mended[COLLAPSED, ELBOW] - mended[COLLAPSED, shoulder]
    along = (joints[0, ELBOW] - joints[0, shoulder]) / np.linalg.norm(joints[0, ELBOW]
                                                                      - joints[0, shoulder])
    np.testing.assert_allclose(upper, 0.02 * along[None].repeat(3, 0), atol=1e-9)
    np.testing.assert_allclose(mended[COLLAPSED, WRIST] - mended[COLLAPSED, ELBOW],
                               joints[COLLAPSED, WRIST] - joints[COLLAPSED, ELBOW], atol=1e-12)


def test_the_retarget_and_the_bvh_play_the_mended_forearm(tmp_path):
    from runtime.data.motion_bvh import read_motion_bvh, write_motion_bvh
    from runtime.retarget.retarget import retarget
    joints = _swinging_forearm(collapse=True)
    result = retarget(joints, _tpose_rig(), {j: j for j in range(22)})
    assert _turns(result.heads).max() < 2.0               # the rig's forearm swings, no flip
    path = tmp_path / "motion.bvh"
    write_motion_bvh(path, joints)
    assert _turns(read_motion_bvh(path)).max() < 2.0


def test_the_rig_benchmark_replays_a_call_with_the_rules_off_and_on():
    """``benchmarks/rig_retargets.py`` switches the knee-front push and the mending off by
    replacing two helpers of the retarget module for "neither", and puts them back."""
    from runtime.retarget import retarget as module
    from support import load_benchmark
    bench = load_benchmark("rig_retargets")
    calls = [((_swinging_forearm(collapse=True), _tpose_rig(), {j: j for j in range(22)}), {})]
    front, mended = module._front, module.mended_directions
    off = bench.accelerations(module, calls, "neither")
    on = bench.accelerations(module, calls, "both")
    assert (module._front, module.mended_directions) == (front, mended)
    assert on["arms"][0].max() < 0.5 * off["arms"][0].max()
