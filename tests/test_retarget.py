"""Retargeting maths (bpy-free): generated joints onto rest poses of every kind."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from runtime.pose import rest_offsets
from runtime.retarget import RigRest, retarget, to_blender, to_humanml3d
from runtime.skeleton import HUMANML3D


def _tpose_heads() -> np.ndarray:
    offsets = to_blender(rest_offsets(np.asarray(HUMANML3D.bone_lengths)))
    heads = np.zeros((22, 3))
    for j, p in enumerate(HUMANML3D.parents):
        if p >= 0:
            heads[j] = heads[p] + offsets[j]
    return heads + [0, 0, 0.95]


def _rig(heads, orientations=None, extra_root=False) -> tuple[RigRest, dict[int, int]]:
    names, parents = list(HUMANML3D.names), list(HUMANML3D.parents)
    heads = np.asarray(heads, np.float64)
    orient = np.broadcast_to(np.eye(3), (22, 3, 3)) if orientations is None else orientations
    if extra_root:  # a root bone on the floor above everything, as Rigify and many rigs have
        names, parents = ["root"] + names, [-1] + [p + 1 for p in parents]
        heads = np.vstack([[0, 0, 0], heads])
        orient = np.concatenate([np.eye(3)[None], orient])
    parents = [p for p in parents]
    if extra_root:
        parents[1] = 0
    offset = 1 if extra_root else 0
    rest = RigRest(tuple(names), tuple(parents), heads, np.array(orient),
                   tuple(False for _ in names))
    return rest, {j: j + offset for j in range(22)}


def _blender_fk(rest: RigRest, rotations, locations) -> np.ndarray:
    """Heads from basis channels by Blender's rule M_b = M_p (Rest_p^-1 Rest_b) Basis,
    written independently of the module under test (scipy rotations, 4x4 matrices)."""
    frames, bones = rotations.shape[:2]
    heads = np.zeros((frames, bones, 3))
    for t in range(frames):
        pose = [None] * bones
        for b in range(bones):
            basis = np.eye(4)
            w, x, y, z = rotations[t, b]
            basis[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
            basis[:3, 3] = locations[t, b]
            rest_b = np.eye(4)
            rest_b[:3, :3], rest_b[:3, 3] = rest.orientations[b], rest.heads[b]
            p = rest.parents[b]
            if p < 0:
                pose[b] = rest_b @ basis
            else:
                rest_p = np.eye(4)
                rest_p[:3, :3], rest_p[:3, 3] = rest.orientations[p], rest.heads[p]
                pose[b] = pose[p] @ np.linalg.inv(rest_p) @ rest_b @ basis
            heads[t, b] = pose[b][:3, 3]
    return heads


def _check_follows(result, rest, mapping, joints, tol):
    fk = _blender_fk(rest, result.rotations, result.locations)
    np.testing.assert_allclose(fk, result.heads, atol=1e-9)   # the channels mean what they say
    ours = np.stack([fk[:, mapping[j]] for j in range(22)], axis=1)       # (T, 22, 3)
    target = to_blender(joints) * result.scale
    # compare shapes: same pelvis path up to the constant placement offset
    ours -= ours[:, :1]
    target -= target[:, :1]
    error = np.linalg.norm(ours - target, axis=-1)
    assert error.max() < tol, error.max()
    return error


def test_coordinates_round_trip():
    p = np.random.default_rng(0).normal(size=(5, 22, 3))
    np.testing.assert_allclose(to_humanml3d(to_blender(p)), p)
    # HumanML3D up (y) is Blender up (z); forward (+z) is Blender's -y
    np.testing.assert_allclose(to_blender([[0, 1, 0], [0, 0, 1]]), [[0, 0, 1], [0, -1, 0]])


def test_tpose_rig_reproduces_the_reference_joints(reference):
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    result = retarget(joints, rest, mapping)
    assert result.scale == pytest.approx(1.0, abs=0.02)
    error = _check_follows(result, rest, mapping, joints, tol=0.01)
    assert np.median(error) < 2e-3


def test_apose_rolled_rig_with_root_bone_still_follows(reference):
    """Arms 45° down at rest, every bone with its own roll/axes, a root bone, twice the size:
    the delta-from-rest method makes all of it come out the same."""
    _, joints = reference
    heads = _tpose_heads() * 2.0
    down = Rotation.from_euler("y", 45, degrees=True).as_matrix()
    for side, sign in (((16, 18, 20), 1), ((17, 19, 21), -1)):
        turn = Rotation.from_euler("y", 45 * sign, degrees=True).as_matrix()
        base = heads[side[0]].copy()
        for j in side:
            heads[j] = base + turn @ (heads[j] - base)
    rolls = Rotation.random(22, random_state=3).as_matrix()
    rest, mapping = _rig(heads, rolls, extra_root=True)
    result = retarget(joints, rest, mapping)
    assert result.scale == pytest.approx(2.0, abs=0.05)
    _check_follows(result, rest, mapping, joints, tol=0.02)
    assert not np.allclose(down, np.eye(3))


def test_root_motion_on_the_root_bone(reference):
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), extra_root=True)
    hips_only = retarget(joints, rest, mapping, root_motion="HIPS")
    on_root = retarget(joints, rest, mapping, root_motion="ROOT", root_bone=0)
    np.testing.assert_allclose(on_root.heads[:, 1:], hips_only.heads[:, 1:], atol=1e-9)
    assert on_root.moved == (0, 1) and hips_only.moved == (1,)
    assert np.abs(hips_only.locations[:, 0]).max() == 0.0
    travel = on_root.locations[:, 0]
    assert np.ptp(travel[:, :2], axis=0).max() > 0.1 and np.abs(travel[:, 2]).max() < 1e-9


def test_feet_stay_on_the_floor(reference):
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    lifted = joints + [0, 0.5, 0]                   # the same motion half a metre up
    result = retarget(lifted, rest, mapping)
    feet = [7, 8, 10, 11]
    assert result.heads[:, feet, 2].min() == pytest.approx(rest.heads[feet, 2].min(), abs=1e-9)


def test_quaternions_are_sign_continuous(reference):
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), Rotation.random(22, random_state=1).as_matrix())
    q = retarget(joints, rest, mapping).rotations
    assert ((q[1:] * q[:-1]).sum(-1) >= 0).all()


def test_unmapped_required_joints_are_named():
    rest, mapping = _rig(_tpose_heads())
    del mapping[18], mapping[0]
    with pytest.raises(ValueError, match="pelvis, .*l_elbow"):
        retarget(np.zeros((3, 22, 3)), rest, mapping)


def test_root_bone_must_not_ride_on_the_hips():
    rest, mapping = _rig(_tpose_heads())
    with pytest.raises(ValueError, match="or below it, not a root"):
        retarget(np.zeros((3, 22, 3)), rest, mapping, root_motion="ROOT", root_bone=5)


def test_resample_keeps_duration_and_end_points():
    from runtime.retarget import resample
    x = np.linspace(0, 1, 21)[:, None]                        # 1 s at 20 fps
    y = resample(x, 20, 24)
    assert len(y) == 25 and y[0, 0] == 0 and y[-1, 0] == pytest.approx(1.0)
    np.testing.assert_allclose(y[:, 0], np.linspace(0, 1, 25), atol=1e-12)


def test_ground_similarity_recovers_a_placement(reference):
    from runtime.retarget import fit_ground_similarity
    _, joints = reference
    angle, scale, shift = 0.7, 1.3, np.array([2.0, 0.1, -1.0])
    rot = np.array([[np.cos(angle), 0, -np.sin(angle)], [0, 1, 0],
                    [np.sin(angle), 0, np.cos(angle)]])
    moved = joints @ rot.T * scale + shift
    apply = fit_ground_similarity(joints, moved)
    np.testing.assert_allclose(apply(joints), moved, atol=1e-9)


def test_complete_joints_fills_what_a_rig_lacks(reference):
    from runtime.retarget import complete_joints
    _, joints = reference
    partial = joints.astype(np.float64).copy()
    partial[:, [6, 13, 14, 10]] = np.nan            # spine2, both collars, left toe
    filled = complete_joints(partial)
    assert not np.isnan(filled).any()
    np.testing.assert_array_equal(filled[:, [0, 5, 20]], partial[:, [0, 5, 20]])
    assert np.linalg.norm(filled[:, 6] - joints[:, 6], axis=-1).max() < 0.05
    # the collar sits off the spine3-shoulder line, so its estimate is rougher
    assert np.linalg.norm(filled[:, 13] - joints[:, 13], axis=-1).max() < 0.1


def test_in_rig_space_keeps_the_joints_where_they_are(reference):
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    placed = joints * 1.0 + [3.0, 0.2, 1.0]
    result = retarget(placed, rest, mapping, in_rig_space=True)
    assert result.scale == 1.0
    np.testing.assert_allclose(result.heads[:, 0], to_blender(placed[:, 0]), atol=1e-9)

