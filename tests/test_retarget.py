"""Retargeting maths (bpy-free): generated joints onto rest poses of every kind."""
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from runtime.motion.pose import rest_offsets
from runtime.retarget.retarget import RigRest, retarget, to_blender, to_humanml3d
from runtime.motion.skeleton import HUMANML3D


def _tpose_heads() -> np.ndarray:
    offsets = to_blender(rest_offsets(np.asarray(HUMANML3D.bone_lengths)))
    heads = np.zeros((22, 3))
    for j, p in enumerate(HUMANML3D.parents):
        if p >= 0:
            heads[j] = heads[p] + offsets[j]
    return heads + [0, 0, 0.95]


def _tpose_with_legs(left: float, right: float) -> np.ndarray:
    """``_tpose_heads`` with each leg's knee, ankle and toe scaled about its hip."""
    heads = _tpose_heads()
    for chain, factor in (((1, 4, 7, 10), left), ((2, 5, 8, 11), right)):
        hip = heads[chain[0]].copy()
        heads[list(chain[1:])] = hip + (heads[list(chain[1:])] - hip) * factor
    return heads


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


def test_feet_land_on_the_scenes_floor_not_the_rest_foot_height(reference):
    """The floor is world z = 0 (or the animator's height), whatever the rest pose: a rig
    whose rest hips sit at the origin (Bandai's) must not float by its leg length."""
    _, joints = reference
    feet = [7, 8, 10, 11]
    for shift in (0.0, -0.95):                      # rest feet on the floor / hips at z = 0
        rest, mapping = _rig(_tpose_heads() + [0, 0, shift])
        lifted = joints + [0, 0.5, 0]               # the same motion half a metre up
        assert retarget(lifted, rest, mapping).heads[:, feet, 2].min() == pytest.approx(0, abs=1e-9)
        raised = retarget(lifted, rest, mapping, floor=0.3)
        assert raised.heads[:, feet, 2].min() == pytest.approx(0.3, abs=1e-9)
        assert raised.floor == 0.3 and raised.target[..., 2].min() == pytest.approx(0.3, abs=0.01)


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
    from runtime.retarget.retarget import resample
    x = np.linspace(0, 1, 21)[:, None]                        # 1 s at 20 fps
    y = resample(x, 20, 24)
    assert len(y) == 25 and y[0, 0] == 0 and y[-1, 0] == pytest.approx(1.0)
    np.testing.assert_allclose(y[:, 0], np.linspace(0, 1, 25), atol=1e-12)


def test_ground_similarity_recovers_a_placement(reference):
    from runtime.retarget.retarget import fit_ground_similarity
    _, joints = reference
    angle, scale, shift = 0.7, 1.3, np.array([2.0, 0.1, -1.0])
    rot = np.array([[np.cos(angle), 0, -np.sin(angle)], [0, 1, 0],
                    [np.sin(angle), 0, np.cos(angle)]])
    moved = joints @ rot.T * scale + shift
    apply = fit_ground_similarity(joints, moved)
    np.testing.assert_allclose(apply(joints), moved, atol=1e-9)


def test_take_placement_stands_the_pelvis_at_the_rigs_leg_height(reference):
    """An edit places the canonical motion onto the rig's take; the rig's legs are 15%
    longer against its trunk than the template's (CMU's are 13%). Its take, built from
    the same directions with those legs and standing on the same floor, has its pelvis
    2.3 cm (mean) off where the whole-body similarity puts it (with the hips there, an
    in-between's feet went 12-15 cm into the floor); ``fit_take_placement`` puts it at
    the take's height to 3 mm, each frame moved as a whole, and the feet the legs reach
    (``reach``) at the take's own foot heights."""
    from runtime.motion.pose import forward_kinematics
    from runtime.retarget.retarget import fit_ground_similarity, fit_take_placement
    _, joints = reference
    joints = np.asarray(joints, np.float64)
    lengths = np.asarray(HUMANML3D.bone_lengths, np.float64).copy()
    lengths[[4, 5, 7, 8]] *= 1.15                     # knees and ankles: thigh and shin
    parents = HUMANML3D.parents
    take = np.zeros_like(joints)
    take[:, 0] = joints[:, 0]
    for j in range(1, 22):
        bone = joints[:, j] - joints[:, parents[j]]
        take[:, j] = take[:, parents[j]] + lengths[j] * bone / np.linalg.norm(
            bone, axis=-1, keepdims=True)
    feet = [7, 8, 10, 11]
    take[..., 1] += (joints[:, feet, 1].min(1) - take[:, feet, 1].min(1))[:, None]
    angle, scale, shift = 0.4, 1.1, np.array([0.5, 0.02, -2.0])
    rot = np.array([[np.cos(angle), 0, -np.sin(angle)], [0, 1, 0],
                    [np.sin(angle), 0, np.cos(angle)]])
    take = take @ rot.T * scale + shift
    similar = fit_ground_similarity(joints, take)(joints)
    placed = fit_take_placement(joints, take)(joints)
    # This clip crouches and jumps, where the map is rougher (up to 2.4 cm on a frame).
    assert np.abs(similar[:, 0, 1] - take[:, 0, 1]).mean() > 0.02       # 2.3 cm
    assert np.abs(placed[:, 0, 1] - take[:, 0, 1]).mean() < 0.005       # 0.3 cm
    moved = placed - similar                                    # (T, 22, 3)
    np.testing.assert_allclose(moved[..., [0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(moved[..., 1], moved[:, :1, 1].repeat(22, 1), atol=1e-12)
    same = fit_take_placement(joints, similar)(joints)         # proportions alike: as before
    np.testing.assert_allclose(same, similar, atol=1e-9)
    # The feet the legs reach: where the take's feet are, its toe joints built 3 cm higher
    # than the template's (as Bandai's walk) included; the rest of the body as placed.
    take[:, [10, 11], 1] += 0.03
    placement = fit_take_placement(joints, take)
    reach = placement.reach(joints)
    feet = [7, 10, 8, 11]
    assert np.abs(reach[:, feet, 1] - take[:, feet, 1]).mean() < 0.005
    assert np.abs(placement(joints)[:, feet, 1] - take[:, feet, 1]).mean() > 0.02
    others = [j for j in range(22) if j not in feet]
    np.testing.assert_array_equal(reach[:, others], placement(joints)[:, others])
    np.testing.assert_array_equal(reach[..., [0, 2]], placement(joints)[..., [0, 2]])


def test_planted_feet_stand_on_the_takes_floor():
    """``TakePlacement.on_the_floor``: the edit's planted feet (5th percentile of the lowest
    planted edited joint) move onto the take's ground, every foot joint by the same shift
    and nothing else; frames without a planted foot do not count, an edit that plants no
    foot moves nothing, and a one-leg edit counts its own leg's joints only."""
    from runtime.motion.skeleton import CONTACT_JOINTS
    from runtime.retarget.retarget import TakePlacement
    rng = np.random.default_rng(0)
    placement = TakePlacement(None, 1.0, 0.0, np.zeros(4), floor=0.03)
    reach = rng.normal(size=(40, 22, 3)) * 0.01 + [0.0, 0.5, 0.0]
    feet = list(CONTACT_JOINTS)                                   # l_ankle, l_toe, r_ankle, r_toe
    reach[:, feet, 1] = [0.09, 0.02, 0.08, -0.04]                 # the right toe sinks 7 cm
    reach[30:, feet, 1] -= 0.5                                    # frames nothing holds
    planted = np.zeros((40, 4))
    planted[:30, 1] = planted[:30, 3] = 1.0                       # both toes held on 0..29
    out, shift = placement.on_the_floor(reach, planted)
    assert shift == pytest.approx(0.07)
    np.testing.assert_allclose(out[:, feet, 1] - reach[:, feet, 1], 0.07)
    others = [j for j in range(22) if j not in feet]
    np.testing.assert_array_equal(out[:, others], reach[:, others])
    np.testing.assert_array_equal(out[..., [0, 2]], reach[..., [0, 2]])
    left, shift = placement.on_the_floor(reach, planted, joints=(7, 10))   # a left-leg edit
    assert shift == pytest.approx(0.01)
    same, shift = placement.on_the_floor(reach, np.zeros((40, 4)))
    assert shift == 0.0 and same is reach


def test_pitched_turns_a_vector_below_the_horizontal_and_keeps_the_rest():
    from runtime.retarget.retarget import pitched
    up = np.array([0.0, 0.0, 1.0])
    v = np.array([[0.3, -0.4, -0.2], [0.0, 0.0, -1.0]])                   # a foot; straight down
    out = pitched(v, up, np.radians(-20.0))
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), np.linalg.norm(v, axis=-1))
    before = np.degrees(np.arctan2(0.2, 0.5))
    after = np.degrees(np.arctan2(-out[0, 2], np.linalg.norm(out[0, :2])))
    assert after == pytest.approx(before - 20.0)
    np.testing.assert_allclose(out[0, :2] / np.linalg.norm(out[0, :2]), [0.6, -0.8])  # heading
    np.testing.assert_array_equal(out[1], v[1])                          # no heading: kept
    steep = pitched(v[:1], up, np.radians(80.0))[0]
    assert np.degrees(np.arctan2(-steep[2], np.linalg.norm(steep[:2]))) == pytest.approx(89.0)


def test_foot_pitch_offsets_read_the_takes_stance_against_the_generated_one():
    """A take whose feet stand at 13° (left) and 26° (right) where the toe is down: against
    a generated stance of 42°, or the motions' usual 39.6° where the generated motion puts
    no toe down; a side the take does not show gets no offset."""
    from runtime.motion.skeleton import STANDING_FOOT_PITCH
    from runtime.retarget.retarget import MIN_CONTACT_FRAMES, foot_pitch_offsets, stance_pitch

    def standing(left, right, frames=30):
        joints = np.zeros((frames, 22, 3))
        for (ankle, toe), degrees in (((7, 10), left), ((8, 11), right)):
            joints[:, ankle] = [0.0, 0.1, 0.0]
            joints[:, toe] = joints[:, ankle] + 0.13 * np.array(
                [0.0, -np.sin(np.radians(degrees)), np.cos(np.radians(degrees))])
        return joints
    take = standing(13.0, 26.0)
    contacts = np.zeros((30, 4), bool)
    contacts[:, 1] = contacts[:, 3] = True                           # both toes down
    take[:3, 10] += [0.0, 0.1, 0.0]                                   # three frames off the pitch
    np.testing.assert_allclose(np.degrees(stance_pitch(take, contacts)), [13.0, 26.0])
    generated = standing(42.0, 42.0)
    offsets = np.degrees(foot_pitch_offsets(stance_pitch(take, contacts),
                                            stance_pitch(generated, contacts)))
    np.testing.assert_allclose(offsets, [13.0 - 42.0, 26.0 - 42.0], atol=1e-9)
    offsets = np.degrees(foot_pitch_offsets(stance_pitch(take, contacts),
                                            stance_pitch(generated, np.zeros((30, 4), bool))))
    np.testing.assert_allclose(offsets, [13.0 - STANDING_FOOT_PITCH, 26.0 - STANDING_FOOT_PITCH],
                               atol=1e-9)
    contacts[MIN_CONTACT_FRAMES - 1:, 3] = False
    assert np.isnan(stance_pitch(take, contacts)[1])
    assert foot_pitch_offsets(stance_pitch(take, contacts))[1] == 0.0


def test_a_foot_pitch_turns_the_feet_and_nothing_else(reference):
    """``retarget(foot_pitch=...)``: each foot bone points along the generated foot pitched
    by its side's offset (``stance_pitched``), every other bone as without; the landing
    check reads the feet against the pitched directions (unpitched, they are off by the
    offset)."""
    from runtime.retarget.retarget import landing_problems, stance_pitched
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    placed = np.asarray(joints, np.float64) + [0.0, 0.05, 0.0]     # in the rig's space: no
    plain = retarget(placed, rest, mapping, in_rig_space=True)      # floor offset moves all
    offset = np.radians([-25.0, -15.0])
    turned = retarget(placed, rest, mapping, in_rig_space=True, foot_pitch=offset)
    feet = {7: 10, 8: 11}
    up = np.array([0.0, 0.0, 1.0])
    for (ankle, toe), radians in zip(feet.items(), offset):
        wanted = stance_pitched(plain.heads[:, toe] - plain.heads[:, ankle], up, radians)
        got = turned.heads[:, toe] - turned.heads[:, ankle]
        cos = (wanted * got).sum(-1) / np.linalg.norm(wanted, axis=-1) / np.linalg.norm(got, axis=-1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5
    others = [b for j, b in mapping.items() if j not in (10, 11)]
    np.testing.assert_allclose(turned.heads[:, others], plain.heads[:, others], atol=1e-9)
    landed = np.stack([turned.heads[:, mapping[j]] for j in range(22)], 1)
    assert not any("off the generated direction" in p for p in landing_problems(
        landed, turned.target, rest, mapping, floor=None, foot_pitch=turned.foot_pitch))
    unpitched = landing_problems(landed, turned.target, rest, mapping, floor=None)
    assert any("l_ankle" in p and "r_ankle" in p for p in unpitched), unpitched


def test_a_stance_offset_fades_out_towards_a_vertical_foot():
    """``stance_pitched``: the whole offset up to 45° from the horizontal, none at vertical,
    so a foot swinging through vertical (a kneel's tucked toes) turns smoothly instead of
    jumping from one side to the other (with ``pitched``, 26° in one 1° step here)."""
    from runtime.retarget.retarget import pitch_of, pitched, stance_pitched
    up = np.array([0.0, 0.0, 1.0])
    angles = np.radians(np.arange(30.0, 151.0, 1.0))          # down past vertical (90°) and on
    feet = np.stack([np.cos(angles), 0 * angles, -np.sin(angles)], -1)   # ankle to toe, in xz
    offset = np.radians(-25.0)
    turned = stance_pitched(feet, up, offset)
    def steps(v):
        cos = (v[1:] * v[:-1]).sum(-1) / np.linalg.norm(v[1:], axis=-1) / np.linalg.norm(v[:-1], axis=-1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert steps(turned).max() < 3.0 and steps(pitched(feet, up, offset)).max() > 20
    flat = np.abs(np.degrees(pitch_of(feet, up))) <= 45
    np.testing.assert_allclose(turned[flat], pitched(feet[flat], up, offset), atol=1e-12)
    np.testing.assert_allclose(turned[60], feet[60], atol=1e-12)       # vertical: as it was
    np.testing.assert_allclose(np.linalg.norm(turned, axis=-1), 1.0)


def test_the_take_placement_measures_the_feet_where_the_take_holds_them(reference):
    """Given the take's contacts, each foot joint's difference is its median over the
    frames where the take holds it down, not the mean over every frame: a rig whose
    toe, built otherwise than the template's, stands 3 cm higher on the ground but
    swings as the template's would."""
    from runtime.retarget.retarget import fit_take_placement
    _, joints = reference
    joints = np.asarray(joints, np.float64)
    take = joints.copy()
    down = np.zeros((len(joints), 4), bool)
    down[::2, 1] = True                                               # the left toe held
    take[down[:, 1], 10, 1] += 0.03
    everywhere = fit_take_placement(joints, take)
    held = fit_take_placement(joints, take, down)
    assert everywhere.feet[1] == pytest.approx(0.015, abs=3e-3)
    assert held.feet[1] == pytest.approx(0.03, abs=3e-3)
    others = [0, 2, 3]                                                # no contacts: all frames
    np.testing.assert_allclose(held.feet[others], everywhere.feet[others])


def test_a_toe_bone_built_pointing_up_rides_on_its_foot(reference):
    """A toe bone whose reference pose points it up (Character Creator's rest lies down,
    Bandai's right toe bone is built so) has no standing pitch to keep: it turns with its
    foot, frame by frame. Bent up about the cross of a near-vertical bone with the
    vertical, its axis swung between frames and the toes rolled 50-79° a frame."""
    _, joints = reference
    orientations = np.broadcast_to(np.eye(3), (22, 3, 3)).copy()
    orientations[[10, 11]] = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # Y up
    rest, mapping = _rig(_tpose_heads(), orientations)
    result = retarget(joints, rest, mapping)
    for ankle, toe in ((7, 10), (8, 11)):
        foot_turn = result.world[:, mapping[ankle]] @ rest.reference_orientations[mapping[ankle]].T
        toe_turn = result.world[:, mapping[toe]] @ rest.reference_orientations[mapping[toe]].T
        np.testing.assert_allclose(toe_turn, foot_turn, atol=1e-9)


def test_complete_joints_fills_what_a_rig_lacks(reference):
    from runtime.retarget.retarget import complete_joints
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


def test_in_rig_space_planted_legs_reach_the_given_feet_with_no_offset(reference):
    """In the rig's own space (the edits) the planted legs reach ``reach``'s feet where
    given, and exactly: no clip-wide offset moves them to where the rig's own feet are on
    average (no floor offset follows in that space to undo one; the built-in character's
    in-between feet went 3-5 cm below the generated ones). Where not planted, the legs
    keep the generated directions."""
    _, joints = reference
    joints = np.asarray(joints, np.float64)
    rest, mapping = _rig(_tpose_heads())
    reach = joints.copy()
    reach[:, [7, 8, 10, 11], 1] -= 0.02                  # the feet 2 cm lower than given
    planted = np.zeros((len(joints), 4))
    planted[:40] = 1.0
    result = retarget(joints, rest, mapping, in_rig_space=True, planted=planted, reach=reach)
    ankles = result.heads[:40][:, [mapping[7], mapping[8]]]
    np.testing.assert_allclose(ankles, to_blender(reach[:40][:, [7, 8]]), atol=2e-3)
    free = retarget(joints, rest, mapping, in_rig_space=True)
    np.testing.assert_allclose(result.heads[60:], free.heads[60:], atol=1e-9)
    with pytest.raises(ValueError, match="reach must be"):
        retarget(joints, rest, mapping, in_rig_space=True, planted=planted, reach=reach[1:])



# --------------------------------------------------------------------------- any rig
def _transformed(rest: RigRest, matrix: np.ndarray, **kw) -> RigRest:
    """The same rig in world space under object matrix ``matrix`` (rotation·scale + shift)."""
    inv = np.linalg.inv(matrix)
    heads = rest.heads @ inv[:3, :3].T + inv[:3, 3]
    linear = matrix[:3, :3] / np.cbrt(np.linalg.det(matrix[:3, :3]))
    orient = np.einsum("ji,bjk->bik", linear, rest.orientations)           # R^T @ O
    return RigRest(rest.names, rest.parents, heads, orient, rest.connected,
                   matrix_world=matrix, **kw)


def _object_matrix(angle_deg=90.0, scale=0.01, shift=(2.0, -1.0, 0.5)):
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("zx", [angle_deg, 20], degrees=True).as_matrix() * scale
    m[:3, 3] = shift
    return m


def test_object_transform_changes_nothing_in_the_world(reference):
    """A rig under a rotated, scaled (centimetre bones under 0.01) and moved object lands
    where the same rig without a transform does, feet on the world floor."""
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), Rotation.random(22, random_state=4).as_matrix())
    plain = retarget(joints, rest, mapping)
    moved = _transformed(rest, _object_matrix())
    result = retarget(joints, moved, mapping)
    np.testing.assert_allclose(moved.to_world(result.heads), plain.heads, atol=1e-7)
    assert result.scale == pytest.approx(plain.scale / 0.01, rel=1e-9)
    fk = _blender_fk(moved, result.rotations, result.locations)
    np.testing.assert_allclose(fk, result.heads, atol=1e-6)


def _lying(rest: RigRest) -> RigRest:
    """The rig's rest pose turned to lie face up along +Y (a Z-up file read as Y-up)."""
    turn = Rotation.from_euler("x", -90, degrees=True).as_matrix()
    return RigRest(rest.names, rest.parents, rest.heads @ turn.T,
                   np.einsum("ij,bjk->bik", turn, rest.orientations), rest.connected)


def test_a_lying_rest_pose_with_a_standing_reference_pose_lands_like_a_standing_rig(reference):
    _, joints = reference
    standing, mapping = _rig(_tpose_heads(), Rotation.random(22, random_state=5).as_matrix(),
                             extra_root=True)
    plain = retarget(joints, standing, mapping)
    lying = _lying(standing)
    # the pose at the reference frame: the root bone turned up, everything else at rest
    rest = RigRest(lying.names, lying.parents, lying.heads, lying.orientations,
                   lying.connected, reference_heads=standing.heads,
                   reference_orientations=standing.orientations)
    result = retarget(joints, rest, mapping)
    np.testing.assert_allclose(result.heads, plain.heads, atol=1e-7)
    np.testing.assert_allclose(result.world, plain.world, atol=1e-7)
    fk = _blender_fk(rest, result.rotations, result.locations)   # channels relative to rest
    np.testing.assert_allclose(fk, result.heads, atol=1e-7)
    # the unmapped root keeps the reference pose: standing, not lying
    np.testing.assert_allclose(result.world[:, 0], np.broadcast_to(standing.orientations[0],
                                                                   (len(joints), 3, 3)), atol=1e-9)


def test_a_lying_rest_pose_alone_still_stands_the_mapped_bones_up(reference):
    _, joints = reference
    standing, mapping = _rig(_tpose_heads())
    result = retarget(joints, _lying(standing), mapping)
    error = _check_follows(result, _lying(standing), mapping, joints, tol=0.01)
    assert np.isfinite(error).all()
    feet = [7, 8, 10, 11]
    assert result.heads[:, feet, 2].min() == pytest.approx(0.0, abs=1e-9)


def _colocated_rig():
    """CMU-like: spine3 and both collars at one point (zero-offset bones)."""
    heads = _tpose_heads()
    heads[[13, 14]] = heads[9]
    return _rig(heads)


def test_colocated_bones_give_defined_finite_rotations(reference):
    _, joints = reference
    rest, mapping = _colocated_rig()
    result = retarget(joints, rest, mapping)
    assert np.isfinite(result.rotations).all() and np.isfinite(result.locations).all()
    # spine3's zero-length collar directions drop out of its fit: it turns to the neck
    fk = _blender_fk(rest, result.rotations, result.locations)
    target = to_blender(joints) * result.scale
    for j, p in ((12, 9), (16, 13), (18, 16), (20, 18), (19, 17)):
        a, b = fk[:, j] - fk[:, p], target[:, j] - target[:, p]
        cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01


def test_degenerate_vectors_never_give_nan():
    from runtime.retarget.retarget import _shortest_arc
    a = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, 0], [1e-14, 0, 0], [1, 0, 0]])
    b = np.array([[0, 0, -1.0], [0, 0, 2.0], [1, 0, 0], [0, 1, 0], [-1, 1e-12, 0]])
    r = _shortest_arc(a, b)
    assert np.isfinite(r).all()
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    np.testing.assert_allclose(r[0] @ a[0], b[0], atol=1e-9)         # antiparallel: half a turn
    np.testing.assert_allclose(r[4] @ a[4], _unit_rows(b[4:])[0], atol=1e-9)
    np.testing.assert_allclose(r[2], np.eye(3))                      # zero vector: identity


def _unit_rows(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_motion_with_nan_is_refused():
    rest, mapping = _rig(_tpose_heads())
    joints = np.zeros((3, 22, 3))
    joints[1, 4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        retarget(joints, rest, mapping)


def test_connected_hips_hand_root_motion_to_a_bone_that_can_move(reference):
    """A hips bone connected to its parent cannot translate: the parent carries the path
    (and says so); with no movable bone at all, the armature object does."""
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), extra_root=True)
    free = retarget(joints, rest, mapping)
    connected = tuple(b == 1 for b in range(23))
    hinged = RigRest(rest.names, rest.parents, rest.heads, rest.orientations, connected)
    result = retarget(joints, hinged, mapping)
    assert result.moved == (0,) and "'root'" in result.carrier and "connected" in result.carrier
    np.testing.assert_allclose(result.heads[:, 1], free.heads[:, 1], atol=1e-9)
    np.testing.assert_allclose(_blender_fk(hinged, result.rotations, result.locations),
                               result.heads, atol=1e-9)
    assert np.abs(result.locations[:, 1]).max() == 0.0         # nothing on the connected bone
    stuck = RigRest(rest.names, rest.parents, rest.heads, rest.orientations, connected,
                    movable=tuple(False for _ in connected))
    on_object = retarget(joints, stuck, mapping)
    assert on_object.moved == (-1,) and "armature object" in on_object.carrier
    np.testing.assert_allclose(on_object.heads[:, 1] + on_object.object_offsets,
                               free.heads[:, 1], atol=1e-9)


def _rotation_angles(r):
    rel = np.einsum("tij,tkj->tik", r[1:], r[:-1])
    return np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def test_twist_is_continuous_when_the_rest_direction_is_opposite(reference):
    """Legs pointing up at rest (as in the Character Creator files) put the walk's legs
    about half a turn from the rest direction, where the shortest arc's twist flips. Each
    frame may turn a bone only by its change of direction plus TWIST_PULL, and a thigh
    (or a shin with it) by TWIST_RATE more where the knee's bend plane sets its twist."""
    from runtime.retarget.hinges import TWIST_RATE
    from runtime.retarget.retarget import TWIST_PULL
    _, joints = reference
    heads = _tpose_heads()
    for leg in ((1, 4, 7, 10), (2, 5, 8, 11)):
        hip = heads[leg[0]].copy()
        for j in leg[1:]:
            heads[j] = hip + (hip - heads[j]) * [1, 1, 1]                # mirrored up
    rest, mapping = _rig(heads, Rotation.random(22, random_state=6).as_matrix())
    wobble = joints.astype(np.float64).copy()
    t = np.arange(len(joints))
    wobble[:, [4, 7, 10]] += (0.02 * np.sin(t / 3.0))[:, None, None] * [1, 0, 0]
    result = retarget(wobble, rest, mapping)
    target = to_blender(wobble)
    for j, k in ((1, 4), (4, 7), (2, 5), (5, 8)):
        d = _unit_rows(target[:, k] - target[:, j])
        change = np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1, 1)))
        turn = _rotation_angles(result.world[:, j])
        assert (turn - change).max() <= np.degrees(TWIST_PULL + TWIST_RATE) + 1e-6, (j, (turn - change).max())
        assert (turn > 45).sum() == 0
        bone = result.heads[:, mapping[k]] - result.heads[:, mapping[j]]
        assert np.degrees(np.arccos(np.clip((_unit_rows(bone) * d).sum(-1), -1, 1))).max() < 1e-3


def test_landing_problems_name_what_went_wrong(reference):
    from runtime.retarget.retarget import landing_problems
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    result = retarget(joints, rest, mapping)
    landed = result.heads[:, [mapping[j] for j in range(22)]]           # identity object
    assert landing_problems(landed, result.target, rest, mapping) == []
    floating = landed + [0, 0, 0.05]
    assert any("5.0 cm above the floor" in p for p in landing_problems(floating, result.target, rest, mapping))
    bent = landed.copy()
    bent[:, 20] = bent[:, 18] + (bent[:, 18] - bent[:, 16])              # a forearm off its direction
    problems = landing_problems(bent, result.target, rest, mapping)
    assert any("l_elbow" in p for p in problems)
    lying = landed.copy()
    lying[:, 15] = lying[:, 0] + [0.6, 0, 0]
    assert any("upright" in p for p in landing_problems(lying, result.target, rest, mapping))
    nan = landed.copy()
    nan[3, 5] = np.nan
    assert landing_problems(nan, result.target, rest, mapping)[0].startswith("some bones")



def test_landing_problems_name_a_bone_that_pops_and_the_frame(reference):
    """A collar swung 150° about the chest for one frame and back, or the collars changing
    sides for a frame (what a jump in-between's collapsed collars did to the chest, session
    15), is named with the frame it pops at; the same turn over ten frames, 15° a frame, is
    motion, not a pop."""
    from runtime.retarget.retarget import landing_problems
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    result = retarget(joints, rest, mapping)
    landed = result.heads[:, [mapping[j] for j in range(22)]]
    assert not any("pops" in p for p in landing_problems(landed, result.target, rest, mapping))

    def swung(degrees):
        """Turns a vector by ``degrees`` about an axis square to it (Rodrigues)."""
        def turn(v):
            axis = np.cross(v, [1.0, 0.0, 0.0]) + np.cross(v, [0.0, 1.0, 0.0])
            axis /= np.linalg.norm(axis)
            a = np.radians(degrees)
            return v * np.cos(a) + np.cross(axis, v) * np.sin(a)
        return turn

    popped = landed.copy()
    chest, collar = popped[6, 9], popped[6, 13]
    popped[6, 13] = chest + swung(150.0)(collar - chest)                   # frame 6 only
    problems = landing_problems(popped, result.target, rest, mapping,
                                frames=np.arange(101, 101 + len(landed)))
    pops = [p for p in problems if "pops" in p]
    # into frame 107 and out of it: both steps turn 150°, either names the pop
    assert len(pops) == 1 and re.search("spine3→l_collar 150° at frame 10[78]", pops[0]), problems
    swapped = landed.copy()
    swapped[6, [13, 14]] = swapped[6, [14, 13]]            # the collars change sides, once
    pops = [p for p in landing_problems(swapped, result.target, rest, mapping) if "pops" in p]
    assert len(pops) == 1 and re.search("l_collar↔r_collar 1[78][0-9]° at frame [67]", pops[0]), pops
    turning = landed.copy()
    for k in range(len(landed) - 6):                       # turns, then stays turned
        chest, collar = turning[6 + k, 9], turning[6 + k, 13]
        turning[6 + k, 13] = chest + swung(min(15.0 * (k + 1), 150.0))(collar - chest)
    assert not any("pops" in p for p in landing_problems(turning, result.target, rest, mapping))

def _collapsing_collars(joints: np.ndarray, start: int, frames: int, swing: float) -> np.ndarray:
    """The clip with its collars drawn together about their midpoint over ``frames``
    frames from ``start`` (to 15% of their distance at the middle) while their line swings
    ``swing`` degrees about the neck and back, mostly while they are closest, as the
    model's collapsed collars did in a jump in-between (session 15)."""
    out = np.array(joints)
    neck, left, right = HUMANML3D.index("neck"), HUMANML3D.index("l_collar"), HUMANML3D.index("r_collar")
    for k in range(frames):
        bump = np.sin(np.pi * (k + 0.5) / frames)             # 0 -> 1 -> 0
        t = start + k
        mid = (out[t, left] + out[t, right]) / 2
        axis = _unit_rows(out[t, neck] - out[t, HUMANML3D.index("spine3")])
        turn = Rotation.from_rotvec(axis * np.radians(swing) * bump ** 10).as_matrix()
        half = (out[t, left] - out[t, right]) / 2 * (1 - 0.85 * bump)
        out[t, left], out[t, right] = mid + turn @ half, mid - turn @ half
    return out


def test_a_chest_whose_collars_collapse_keeps_its_roll_instead_of_spinning(reference):
    """The chest's three children (neck, collars) give its roll only while the collars are
    apart: the model's collars meeting and swinging about the neck spun the chest 94-111°
    in a frame on imported rigs (session 15). Here they swing 175° and back over 10
    frames; the chest keeps the roll of the frames around (a few degrees a frame, no pop
    warning), and where the collars are apart as usual it is exactly the three-child fit,
    as before."""
    from runtime.retarget.retarget import _kabsch, _unit, joint_deltas, landing_problems
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    chest = HUMANML3D.index("spine3")
    kids = [HUMANML3D.index(n) for n in ("neck", "l_collar", "r_collar")]
    heads = rest.reference_heads
    rest_dirs = _unit(np.stack([heads[k] - heads[chest] for k in kids]))

    def chest_turns(motion):
        local = to_blender(motion)                       # this rig's armature space
        delta = joint_deltas(local, rest, mapping)[chest]
        fit = _kabsch(rest_dirs, _unit(local[:, kids] - local[:, chest:chest + 1]))
        steps = Rotation.from_matrix(np.swapaxes(delta[:-1], -1, -2) @ delta[1:]).magnitude()
        return delta, fit, np.degrees(steps)

    delta, fit, steps = chest_turns(joints)
    np.testing.assert_allclose(delta, fit, atol=1e-12)  # real, rigid collars: the fit itself
    collapsed = _collapsing_collars(joints, 60, 10, 175.0)
    delta, fit, steps = chest_turns(collapsed)
    fit_steps = np.degrees(Rotation.from_matrix(np.swapaxes(fit[:-1], -1, -2) @ fit[1:]).magnitude())
    # (the clip's own chest turns up to 37° a frame elsewhere, at frame 25)
    window = slice(55, 75)
    print(f"chest turn per frame, frames 55-75: fit {fit_steps[window].max():.0f}°, "
          f"retarget {steps[window].max():.0f}°")
    assert fit_steps[window].max() > 80                # the fit alone spins the chest
    assert steps[window].max() < 12
    # Collars apart as usual: the fit, to within the ease into the frames between.
    far = np.r_[0:55, 75:len(joints)]
    off = Rotation.from_matrix(np.swapaxes(fit[far], -1, -2) @ delta[far]).magnitude()
    assert np.degrees(off).max() < 0.5
    result = retarget(collapsed, rest, mapping)
    landed = result.heads[:, [mapping[j] for j in range(22)]]
    assert not any("pops" in p for p in landing_problems(landed, result.target, rest, mapping))


def test_the_trunk_check_reads_a_bent_spine_with_the_rigs_own_proportions(reference):
    """A crouch bends the lower spine forward; a rig whose lower spine is short and upper
    spine long (CMU's BVH: 0.08 + 0.05 m under 0.15 + 0.27 m, HumanML3D's the other way
    round) draws it more upright with every spine bone on its generated direction. Not a
    lean; a head off the trunk still is."""
    from runtime.retarget.retarget import _angles, _unit, landing_problems
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    result = retarget(joints, rest, mapping)
    target, landed = result.target.copy(), result.heads[:, [mapping[j] for j in range(22)]]
    spine = (0, 3, 6, 9, 12, 15)
    forward_down, up = _unit(np.array([0.0, -0.95, -0.3])), np.array([0.0, 0.0, 1.0])
    for chain, lengths in ((target, (0.17, 0.21, 0.06, 0.24, 0.12)),      # generated
                           (landed, (0.08, 0.05, 0.15, 0.27, 0.08))):     # the rig's
        for (a, b), length, direction in zip(zip(spine, spine[1:]), lengths,
                                             (forward_down, forward_down, up, up, up)):
            chain[:, b] = chain[:, a] + length * direction
    plain = _angles(landed[:, 15] - landed[:, 0], target[:, 15] - target[:, 0])
    assert plain.max() > 15                    # what the check read before it drew the rig's
    assert not any("upright" in p for p in landing_problems(landed, target, rest, mapping))
    nodding = landed.copy()
    nodding[:, 15] = nodding[:, 12] + 0.08 * forward_down
    assert any("upright" in p for p in landing_problems(nodding, target, rest, mapping))
    # Edit Upper Body keeps the pelvis bone, which sets the pelvis-to-spine segment; the
    # model may tilt that segment (the kept hips fix the pelvis's yaw and roll, not its
    # pitch). The check is of the bones the edit wrote.
    tilted = target.copy()                     # the generated pelvis segment straight up
    tilted[:, spine[1:]] += (0.17 * up - (target[:, 3] - target[:, 0]))[:, None]
    kept = landed.copy()                       # the kept pelvis bone's long, tilted segment
    for (a, b), length, direction in zip(zip(spine, spine[1:]), (0.2, 0.05, 0.15, 0.27, 0.08),
                                         (forward_down, forward_down, up, up, up)):
        kept[:, b] = kept[:, a] + length * direction
    upper = [j for j in range(22) if j not in (0, 1, 2, 4, 5, 7, 8, 10, 11)]
    assert any("upright" in p for p in landing_problems(kept, tilted, rest, mapping))
    assert not any("upright" in p for p in landing_problems(kept, tilted, rest, mapping,
                                                            joints=upper))


def test_edits_keep_the_twist_the_animation_has(reference):
    """Guided by the orientations bones have now (an edit's kept animation), a bone
    pointing where it already points keeps its twist exactly instead of taking the
    parent's: the edited range joins the kept keys without a roll."""
    from runtime.retarget.retarget import directing_children
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), Rotation.random(22, random_state=7).as_matrix())
    plain = retarget(joints, rest, mapping)
    single = [j for j, kids in directing_children(rest, mapping).items() if len(kids) == 1]
    guides = {}
    for j in single:
        k = directing_children(rest, mapping)[j][0]
        axis = _unit_rows(plain.heads[:, k] - plain.heads[:, j])
        twist = Rotation.from_rotvec(axis * np.radians(40)).as_matrix()
        guides[j] = twist @ plain.world[:, j]
    guided = retarget(joints, rest, mapping, guides=guides)
    for j in single:
        np.testing.assert_allclose(guided.world[:, j], guides[j], atol=1e-7)
    np.testing.assert_allclose(guided.heads, plain.heads, atol=1e-7)     # same positions


def test_an_edit_keeps_an_unmapped_roots_turn_as_the_take_has_it(reference):
    """A take whose unmapped root bone stands a quarter turn from its rest (Character
    Creator's RL_BoneRoot; its hips undo the turn) and whose hips carry the root motion:
    held as the take has it, the root keeps the turn in the new keys and the hips keep
    theirs, so the joins fade between keys that hold the pose the same way (at the rest
    relation the turn moved onto the hips and a Legs edit's joins swung the hips 20 cm).
    The pose itself is the same either way."""
    from runtime.retarget.retarget import held_bones, held_relations
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), extra_root=True)
    rest = RigRest(rest.names, rest.parents, rest.heads, rest.orientations,
                   tuple(b == 0 for b in range(len(rest.names))))   # only the root can move
    assert held_bones(rest, mapping) == [0]
    placed = joints * 1.0 + [0.0, 0.0, 0.5]
    plain = retarget(placed, rest, mapping, in_rig_space=True)
    turn = Rotation.from_euler("x", -90, degrees=True).as_matrix()
    frames = len(joints)
    names = [rest.names[0]] + [rest.names[b] for b in mapping.values()]
    orientations = np.concatenate([np.broadcast_to(turn, (frames, 1, 3, 3)),
                                   plain.world[:, list(mapping.values())]], axis=1)
    held = held_relations(rest, mapping, names, orientations)
    np.testing.assert_allclose(held[0], np.broadcast_to(turn, (frames, 3, 3)))
    kept = retarget(placed, rest, mapping, in_rig_space=True, held=held)
    root_turn = Rotation.from_quat(kept.rotations[:, 0][:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(root_turn, np.broadcast_to(turn, (frames, 3, 3)), atol=1e-9)
    assert np.abs(plain.rotations[:, 0, 1:]).max() < 1e-9               # rest relation: none
    mapped = list(mapping.values())
    np.testing.assert_allclose(kept.heads[:, mapped], plain.heads[:, mapped], atol=1e-9)
    np.testing.assert_allclose(kept.world[:, mapped], plain.world[:, mapped], atol=1e-9)
    fk = _blender_fk(rest, kept.rotations, kept.locations)
    np.testing.assert_allclose(fk, kept.heads, atol=1e-9)    # the channels give that pose
    # The hips' own keys now differ from the rest-relation ones by the root's turn.
    hips = mapping[0]
    assert not np.allclose(kept.rotations[:, hips], plain.rotations[:, hips], atol=1e-3)


def test_a_bone_aims_its_child_through_the_unmapped_bones_an_edit_holds_bent(reference):
    """Character Creator's neck reaches its head through an unmapped second neck bone,
    which an edit holds as the take bends it (``held_relations``). Aimed by the reference
    pose's offset, the head landed 13° off the generated neck on every edit of a 007_03
    take (QA, session 25): the neck now turns so that the head, where the bent bone puts
    it, lies along the generated neck-to-head line."""
    _, joints = reference
    base, _ = _rig(_tpose_heads())
    # a bone "neck2" between neck (12) and head (15), halfway up, unmapped: bone 15
    shift = lambda b: b if b < 15 else b + 1                              # noqa: E731
    names = base.names[:15] + ("neck2",) + base.names[15:]
    parents = [shift(p) if p >= 0 else p for p in base.parents]
    parents = parents[:15] + [12] + parents[15:]
    parents[16] = 15                                                      # head hangs from it
    heads = np.vstack([base.heads[:15], 0.5 * (base.heads[12] + base.heads[15]),
                       base.heads[15:]])
    orient = np.concatenate([base.orientations[:15], base.orientations[12][None],
                             base.orientations[15:]])
    rest = RigRest(names, tuple(parents), heads, orient, tuple(False for _ in names))
    mapping = {j: shift(j) for j in range(22)}
    neck, head = mapping[12], mapping[15]
    frames = len(joints)
    placed = joints * 1.0 + [0.0, 0.0, 0.5]
    bend = Rotation.from_euler("x", 35, degrees=True).as_matrix()
    held = {15: np.broadcast_to(bend, (frames, 3, 3))}
    aimed = retarget(placed, rest, mapping, in_rig_space=True, held=held)
    wanted = to_blender(placed[:, 15] - placed[:, 12])                     # (T, 3) world
    landed = aimed.heads[:, head] - aimed.heads[:, neck]
    cos = (landed * wanted).sum(-1) / np.linalg.norm(landed, axis=-1) / np.linalg.norm(wanted, axis=-1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    fk = _blender_fk(rest, aimed.rotations, aimed.locations)
    np.testing.assert_allclose(fk, aimed.heads, atol=1e-9)       # the channels give that pose
    unaimed = retarget(placed, rest, mapping, in_rig_space=True)          # rest relation: on it
    landed = unaimed.heads[:, head] - unaimed.heads[:, neck]
    cos = (landed * wanted).sum(-1) / np.linalg.norm(landed, axis=-1) / np.linalg.norm(wanted, axis=-1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01


def test_a_twist_step_keeps_the_whole_frames_turn_within_the_swing_plus_the_extra():
    """A frame's shortest arc by ``change`` then a twist by ``twist_step`` about the bone
    turns it by exactly ``change + extra``; a still bone twists by ``extra`` alone, and a
    bone that turns half round may twist freely."""
    from runtime.retarget.retarget import twist_step
    extra = np.radians(26)
    assert twist_step(0.0, extra) == pytest.approx(extra)
    assert twist_step(np.pi - extra / 2, extra) == np.pi
    for change in np.radians([1, 10, 45, 90, 140]):
        twist = twist_step(change, extra)
        arc = Rotation.from_rotvec([change, 0, 0])                   # square to the bone (z)
        whole = Rotation.from_rotvec([0, 0, twist]) * arc
        assert twist > extra
        assert np.degrees(whole.magnitude()) == pytest.approx(np.degrees(change + extra))


def test_a_forearm_the_motion_flips_takes_its_twist_on_the_flip(reference):
    """A generated forearm that points the other way from one frame on: the twist it
    needs there lands on the flip frame, whose half turn hides it, instead of unwinding
    at LOWER_TWIST_STEP over the frames after (it spun 24° a frame for 5 frames)."""
    from runtime.retarget.retarget import LOWER_TWIST_STEP
    _, joints = reference
    joints = joints.astype(np.float64).copy()
    elbow, wrist, flip = HUMANML3D.index("l_elbow"), HUMANML3D.index("l_wrist"), 60
    joints[flip:, wrist] = 2 * joints[flip:, elbow] - joints[flip:, wrist]
    rest, mapping = _rig(_tpose_heads())
    result = retarget(joints, rest, mapping)
    d = _unit_rows(result.heads[:, mapping[wrist]] - result.heads[:, mapping[elbow]])
    change = np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1, 1)))
    excess = _rotation_angles(result.world[:, elbow]) - change      # excess[k]: k to k + 1
    assert change[flip - 1] > 150                                    # the flip itself
    assert excess.max() <= np.degrees(LOWER_TWIST_STEP) + 1e-6
    assert excess[flip:flip + 6].max() < 3, excess[flip - 1:flip + 6]


def test_a_guide_that_jumps_never_turns_a_shin_about_itself_in_a_frame(reference):
    """A guiding animation whose shin turns about itself on one frame only (what a leg
    solved onto a planted foot gives where the 4-step model's knee jumps): the edit's
    shins and forearms turn at most LOWER_TWIST_STEP a frame beyond their change of
    direction, and where the guide does not jump they still keep its twist exactly."""
    from runtime.retarget.retarget import LOWER_TWIST_STEP, directing_children
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), Rotation.random(22, random_state=7).as_matrix())
    plain = retarget(joints, rest, mapping)
    children = directing_children(rest, mapping)
    guides = {j: plain.world[:, j].copy() for j, kids in children.items() if len(kids) == 1}
    shin, ankle, jump = 5, 8, 60
    axis = _unit_rows(plain.heads[jump, ankle] - plain.heads[jump, shin])
    guides[shin][jump] = Rotation.from_rotvec(axis * np.radians(70)).as_matrix() @ guides[shin][jump]
    guided = retarget(joints, rest, mapping, guides=guides)
    d = _unit_rows(guided.heads[:, ankle] - guided.heads[:, shin])
    change = np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1, 1)))
    turn = _rotation_angles(guided.world[:, shin])
    assert (turn - change).max() <= np.degrees(LOWER_TWIST_STEP) + 1e-6
    assert (turn - change)[jump - 1:jump + 1].max() > 10        # it did turn towards the guide
    np.testing.assert_allclose(guided.world[:jump - 1, shin], guides[shin][:jump - 1], atol=1e-7)


def test_solved_legs_are_exempt_from_the_direction_check_on_solved_frames_only(reference):
    """A leg solved onto a planted foot leaves the generated direction on purpose: the
    check skips its thigh, shin and foot on those frames, and keeps every other bone and
    frame (a bent shin on an unsolved frame, or a bent forearm anywhere, still shows); the
    pop check skips nothing."""
    from runtime.retarget.retarget import landing_problems, solved_leg_joints
    _, joints = reference
    rest, mapping = _rig(_tpose_heads())
    result = retarget(joints, rest, mapping)
    landed = result.heads[:, [mapping[j] for j in range(22)]]
    bent = landed.copy()
    bent[:10, 7] = bent[:10, 4] + (bent[:10, 4] - bent[:10, 1])          # left shin, frames 0-9
    solved = np.zeros((len(landed), 2), bool)
    assert any("l_knee" in p for p in landing_problems(bent, result.target, rest, mapping,
                                                      legs_solved=solved))
    solved[:10, 0] = True
    assert landing_problems(bent, result.target, rest, mapping, legs_solved=solved,
                            pops=False) == []
    # ... but not from the pop check: the ankle jumping back at frame 10 turns the foot
    # (a solved foot on a kneeling CMU take flipped 100° in one frame, unreported)
    popped = landing_problems(bent, result.target, rest, mapping, legs_solved=solved)
    assert len(popped) == 1 and "l_ankle→l_foot" in popped[0] and "at frame 10" in popped[0]
    solved[:10] = [False, True]                                # the other leg: still wrong
    assert any("l_knee" in p for p in landing_problems(bent, result.target, rest, mapping,
                                                      legs_solved=solved))
    solved[:9] = [True, False]                                 # frame 9 is not solved
    assert any("l_knee" in p for p in landing_problems(bent, result.target, rest, mapping,
                                                      legs_solved=solved))
    arm = landed.copy()
    arm[:, 20] = arm[:, 18] + (arm[:, 18] - arm[:, 16])
    assert any("l_elbow" in p for p in landing_problems(arm, result.target, rest, mapping,
                                                       legs_solved=np.ones_like(solved)))
    exempt = solved_leg_joints(np.array([[True, False]]), 1)[0]
    assert set(np.flatnonzero(exempt)) == {1, 4, 7}


def test_planted_at_takes_the_nearest_model_frame():
    from runtime.retarget.retarget import planted_at, planted_legs
    planted = np.zeros((40, 4), bool)
    planted[10:20, 0] = True
    same = planted_at(planted, np.arange(40.0))
    np.testing.assert_array_equal(same, planted_legs(planted))
    times = np.arange(60) * 20 / 30                        # 20 fps model, 30 fps scene
    weights = planted_at(planted, times)
    assert weights.shape == (60, 4)
    full = np.flatnonzero(weights[:, 0] == 1.0)
    np.testing.assert_array_equal(full, np.flatnonzero((np.rint(times) >= 10) & (np.rint(times) < 20)))
    eased = np.flatnonzero((weights[:, 0] > 0) & (weights[:, 0] < 1))
    assert len(eased) == 12                                # 4 model frames = 6 scene frames a side
    assert not weights[:, 1:].any()


def _planted_feet_error(result, mapping, joints, planted):
    """Distances (motion metres) of the rig's foot heads from the cleaned joints, placed
    as the retarget places them (its scale, one offset for the clip), on the frames a
    foot joint is planted (the toe's, not its ankle, where both are)."""
    feet = [7, 8, 10, 11]
    rig = result.heads[:, [mapping[j] for j in range(22)]]
    placed = to_blender(joints) * result.scale
    mask = planted[:, [0, 2, 1, 3]].copy()
    mask[:, :2] &= ~mask[:, 2:]
    offset = np.median((rig[:, feet] - placed[:, feet])[mask], axis=0)
    return np.linalg.norm(rig[:, feet] - placed[:, feet] - offset, axis=-1)[mask] / result.scale


def test_a_leg_too_short_to_reach_its_planted_foot_brings_the_hips_down(reference, monkeypatch):
    """A rig whose left leg is 6 % shorter than the motion's (and the right 6 % longer, so
    the scale stays 1) cannot reach the left foot's planted places with a straight leg:
    the hips come down, eased over HIPS_DROP_EASE and at most MAX_HIPS_DROP, and past
    that the foot turns about its planted toe (the heel lifts), until it does; the free
    foot keeps its path (its knee bends), and frames that need no drop are what they were
    without it, bit for bit."""
    from runtime.motion.foot_cleanup import clean_motion
    from runtime.retarget import retarget as module
    from runtime.retarget.retarget import (FPS, HIPS_DROP_EASE, MAX_HIPS_DROP, landing_problems,
                                           planted_legs)
    features, _ = reference
    _, joints, report = clean_motion(features)
    weights = planted_legs(report.planted)
    rest, mapping = _rig(_tpose_with_legs(0.94, 1.06))
    result = retarget(joints, rest, mapping, planted=weights)
    with monkeypatch.context() as patch:            # no lowering and no heel lift
        patch.setattr(module, "MAX_HIPS_DROP", 0.0)
        lifted = retarget(joints, rest, mapping, planted=weights)
        patch.setattr(module, "heel_lifted", lambda ankle, *args: ankle)
        stretched = retarget(joints, rest, mapping, planted=weights)
    assert not stretched.hips_drop.any() and not lifted.hips_drop.any()
    short = _planted_feet_error(stretched, mapping, joints, report.planted)
    assert (short >= 0.01).sum() >= 3 and short.max() > 0.02         # out of reach: up to 2.9 cm
    # The heel lift alone lands the planted toes (the error is the toe's where it is
    # planted): 53 of 257 toe-frames missed by up to 2.9 cm without it, 1 by 7.5 mm with it
    # (there the toe is out of reach even with the foot pointing at the hip).
    toes = report.planted[:, [0, 2, 1, 3]].copy()
    toes[:, :2] &= ~toes[:, 2:]
    on_toe = np.concatenate([np.zeros_like(toes[:, :2]), toes[:, 2:]], 1)[toes]
    alone = _planted_feet_error(lifted, mapping, joints, report.planted)
    assert (short[on_toe] > 1e-3).sum() > 40
    assert (alone[on_toe] > 1e-3).sum() <= 2 and alone[on_toe].max() < 0.01
    error = _planted_feet_error(result, mapping, joints, report.planted)
    assert error.max() < 1e-3                                        # every planted foot lands
    drop = result.hips_drop
    assert 0.01 < drop.max() <= MAX_HIPS_DROP * result.scale + 1e-12
    assert np.abs(np.diff(drop)).max() < 0.01                        # eased: no pop
    # the drop starts and ends with an ease of HIPS_DROP_EASE seconds, not a step
    ease = int(round(HIPS_DROP_EASE * FPS))
    starts = np.flatnonzero((drop[1:] > 0) & (drop[:-1] == 0)) + 1
    for s in starts:
        assert drop[s] < drop[min(s + ease, len(drop) - 1)] / 4
    # the hips come down by the drop (up to one constant: the clip's lowest foot on the floor)
    lowered = result.heads[:, mapping[0], 2] - stretched.heads[:, mapping[0], 2]
    assert np.ptp(lowered + drop) < 1e-3
    calm = drop == 0
    assert calm.any()
    np.testing.assert_array_equal(result.rotations[calm], stretched.rotations[calm])
    # a foot that is not planted keeps its path while the hips are down
    for side, (ankle, toe) in enumerate(((7, 10), (8, 11))):
        free = (weights[:, 2 * side:2 * side + 2].max(1) == 0) & (drop > 0)
        for j in (ankle, toe):
            moved = np.linalg.norm(result.heads[free, mapping[j]]
                                   - stretched.heads[free, mapping[j]], axis=-1)
            assert moved.max(initial=0.0) < 1e-3
    assert result.legs_solved[drop > 0].all()
    # the body above the legs came down with the hips: the checks see no problem
    landed = result.heads[:, [mapping[j] for j in range(22)]]
    assert landing_problems(landed, result.target, rest, mapping,
                            legs_solved=result.legs_solved) == []



def _right_knee_on_a_longer_rig(joints, weights, frames):
    """``joints`` retargeted onto a rig whose legs are 6 % longer, its feet planted by
    ``weights``: the rig's 22 joints (T, 22, 3) and, on ``frames``, its right knee's offset
    square to the hip-to-ankle line (how far and which way it bends)."""
    hip, knee, ankle = 2, 5, 8
    rest, mapping = _rig(_tpose_with_legs(1.06, 1.06))
    result = retarget(joints, rest, mapping, planted=weights)
    rig = result.heads[:, [mapping[j] for j in range(22)]]
    offset = rig[frames, knee] - rig[frames, hip]
    along = _unit_rows(rig[frames, ankle] - rig[frames, hip])
    return rig, offset - (offset * along).sum(-1, keepdims=True) * along


def test_a_straight_generated_leg_bends_the_same_way_on_a_longer_rig(reference):
    """Where the generated leg is straight (the clean-up stretches a landing leg to its
    target) a rig whose leg is longer must bend its knee to reach the planted foot. The
    bend read from a straight leg is rounding noise, so the knee swung about the leg from
    frame to frame (a Rigify shin turned 51-60° in one frame at heel strikes, where the
    generated shin turned 11-22°); it now bends towards the toes on every frame."""
    from runtime.motion.foot_cleanup import clean_motion
    from runtime.retarget.retarget import planted_legs
    features, _ = reference
    _, joints, report = clean_motion(features)
    joints = joints.copy()
    hip, knee, ankle, toe = 2, 5, 8, 11                    # the right leg
    weights = planted_legs(report.planted)
    planted = np.flatnonzero(weights[:, 2:].max(1) == 1.0)
    frames = planted[(planted > 5) & (planted < len(joints) - 5)][:12]
    assert len(frames) >= 6
    line = joints[frames, ankle] - joints[frames, hip]
    share = np.linalg.norm(joints[frames, knee] - joints[frames, hip], axis=-1) / np.linalg.norm(line, axis=-1)
    joints[frames, knee] = joints[frames, hip] + share[:, None] * line      # straight, same ankle
    rig, offset = _right_knee_on_a_longer_rig(joints, weights, frames)
    foot = _unit_rows(rig[frames, toe] - rig[frames, ankle])
    assert (np.linalg.norm(offset, axis=-1) > 0.02).all()          # it does bend to reach
    assert ((_unit_rows(offset) * foot).sum(-1) > 0.5).all()        # towards the toes
    def shin_turns(points):
        shin = _unit_rows(points[:, ankle] - points[:, knee])
        return np.degrees(np.arccos(np.clip((shin[1:] * shin[:-1]).sum(-1), -1, 1)))
    # no faster than the generated shin (which jumps where this test straightens it)
    assert shin_turns(rig).max() < shin_turns(to_blender(joints)).max() + 3

def _folding_arm(joints):
    """The clip with its left wrist replaced: the elbow folds from 30 to 160 degrees and
    back over frames 40-100 while its bend plane swings a quarter turn about the upper
    arm near the full fold, as the model's flailing arms in a jump do (156 degrees)."""
    j = joints.astype(np.float64).copy()
    t = np.arange(len(j))
    bend = np.radians(30 + 130 * np.sin(np.pi * np.clip((t - 40) / 60.0, 0, 1)))
    plane_turn = np.radians(90) * np.exp(-((t - 70) / 5.0) ** 2)
    upper = _unit_rows(j[:, 18] - j[:, 16])
    forward = _unit_rows(np.cross(j[:, 1] - j[:, 2], [0, 1.0, 0]))           # left × up
    normal = Rotation.from_rotvec(upper * plane_turn[:, None]).apply(
        _unit_rows(np.cross(upper, forward)))                                # forearm bends forward
    forearm = Rotation.from_rotvec(normal * bend[:, None]).apply(upper)
    j[:, 20] = j[:, 18] + np.linalg.norm(j[0, 20] - j[0, 18]) * forearm
    return j


def test_a_folding_elbow_never_leaves_the_forearm_twisted(reference):
    """The elbow is a hinge: the upper arm takes its twist from the bend plane, the forearm
    only bends. Before this the forearm's twist came from a continuity rule that carried
    what a near-full fold's shortest arc flipped through the rest of the clip (95 degrees
    before the fold, 41 after it, here; an in-between's last key landed on -q of the kept
    key). Now it is under 10 degrees outside the fold, and no frame flips a bone."""
    _, joints = reference
    rest, mapping = _rig(_tpose_heads(), Rotation.random(22, random_state=3).as_matrix())
    folded = _folding_arm(joints)
    result = retarget(folded, rest, mapping)
    delta = {j: result.world[:, j] @ rest.orientations[j].T for j in (16, 18)}
    relative = delta[18] @ np.swapaxes(delta[16], -1, -2)                     # (T, 3, 3)
    target = to_blender(folded)
    forearm = _unit_rows(target[:, 20] - target[:, 18])
    q = Rotation.from_matrix(relative).as_quat()                              # x, y, z, w
    twist = np.degrees(2 * np.arctan2(np.abs((q[:, :3] * forearm).sum(-1)), np.abs(q[:, 3])))
    outside = np.r_[0:40, 105:len(joints)]
    assert twist[outside].max() < 10, twist[outside].max()
    for j, k in ((16, 18), (18, 20)):
        d = _unit_rows(target[:, k] - target[:, j])
        change = np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(-1), -1, 1)))
        assert (_rotation_angles(result.world[:, j]) - change).max() < 45, j


def test_a_rig_with_bent_reference_elbows_is_still_the_identity_at_its_reference():
    """A reference pose with soft elbows and knees (an A-pose) names its own hinge axes,
    so posing the rig at its reference turns no bone, whatever its bend direction."""
    heads = _tpose_heads()
    for elbow, wrist, sign in ((18, 20, 1), (19, 21, -1)):
        forearm = heads[wrist] - heads[elbow]
        heads[wrist] = heads[elbow] + Rotation.from_rotvec([0, 0, sign * 0.4]).apply(forearm)
    for knee, ankle, toe in ((4, 7, 10), (5, 8, 11)):
        heads[[ankle, toe]] += [0, 0.06, 0]                                    # knees bent 8°
    rest, mapping = _rig(heads, Rotation.random(22, random_state=4).as_matrix())
    joints = np.repeat(to_humanml3d(heads)[None], 5, axis=0)
    result = retarget(joints, rest, mapping)
    for j in range(22):
        np.testing.assert_allclose(result.world[:, j], np.broadcast_to(rest.orientations[j], (5, 3, 3)),
                                   atol=1e-9)


def test_a_frame_whose_generated_shin_shrinks_no_longer_lifts_the_whole_clip(reference):
    """The generated bones change length from frame to frame; the rig's do not. Where the
    generated left shin is 6 cm short on a few frames with that foot on the ground, the
    rig's leg, pointed along the generated directions, puts its foot 6 cm below the
    generated floor there. With planted feet given (none planted), those foot joints are
    solved onto their generated places first, so the clip's floor offset is not set by
    them: the other frames' feet stay on the generated height instead of hovering 6 cm."""
    _, joints = reference
    joints = np.array(joints, np.float64)
    feet = [7, 8, 10, 11]
    swing = joints[:, [8, 11], 1].min(1) - joints[:, [7, 10], 1].min(1)   # right foot up
    frame = int(np.argmax(swing))
    assert swing[frame] > 0.1
    short = slice(max(frame - 2, 0), frame + 3)
    shin = joints[short, 7] - joints[short, 4]
    offset = 0.06 * (shin / np.linalg.norm(shin, axis=-1, keepdims=True))[:, None]  # (n, 1, 3)
    joints[short] += offset                          # the body 6 cm down its shin ...
    joints[short, 7:8] -= offset                     # ... but the left foot where it was:
    joints[short, 10:11] -= offset                   # the shin 6 cm short
    rest, mapping = _rig(_tpose_heads())
    planted = np.zeros((len(joints), 4))

    def hover(result):
        """Median over frames of how much higher the rig's lowest foot head is above the
        floor (z = 0) than the generated lowest foot joint above the generated clip's."""
        rig = result.heads[:, [mapping[j] for j in feet], 2].min(1)
        generated = result.target[:, feet, 2].min(1)
        return float(np.median(rig - (generated - generated.min())))

    directions_only = retarget(joints, rest, mapping)
    solved = retarget(joints, rest, mapping, planted=planted)
    assert hover(directions_only) > 0.04             # the dip sets the offset: 6 cm up
    assert abs(hover(solved)) < 0.01
    assert solved.heads[:, [mapping[j] for j in feet], 2].min() == pytest.approx(0.0, abs=1e-9)
    assert solved.legs_solved[short, 0].all() and not solved.legs_solved[:, 1].any()
    from runtime.retarget.retarget import below_generated_floor
    below = below_generated_floor(rest, mapping, directions_only.heads, directions_only.target,
                                  0.01)             # columns: l_ankle, l_toe, r_ankle, r_toe
    assert below[short, :2].any(axis=1).sum() >= 3 and not below[:, 2:].any()
    assert not np.delete(below, np.arange(len(below))[short], axis=0).any()


def test_a_straight_leg_on_a_pointed_foot_bends_its_knee_forward_on_a_longer_rig(reference):
    """A toe-off as the network makes it: the leg straight and the planted toe's foot
    pointed down along it, its few millimetres square to the leg a little behind. The
    rig's longer leg must bend to reach; pushed towards such a foot its knee bent
    backwards (a Prepend's on the built-in character, two frames, then it snapped
    forward: 22.9 cm/frame², session 24). It bends towards the body's front."""
    from runtime.motion.foot_cleanup import clean_motion
    from runtime.motion.leg_ik import facing
    from runtime.retarget.retarget import planted_legs
    features, _ = reference
    _, joints, report = clean_motion(features)
    joints = joints.astype(np.float64)
    hip, knee, ankle, toe = 2, 5, 8, 11                    # the right leg
    weights = planted_legs(report.planted)
    planted = np.flatnonzero(weights[:, 3] == 1.0)
    frames = planted[(planted > 5) & (planted < len(joints) - 5)][:12]
    assert len(frames) >= 6
    front = facing(joints[frames, 1], joints[frames, 2], [0.0, 1.0, 0.0])
    line = _unit_rows(joints[frames, ankle] - joints[frames, hip])
    joints[frames, knee] = joints[frames, hip] + 0.5 * (joints[frames, ankle] - joints[frames, hip])
    foot = np.linalg.norm(joints[frames, toe] - joints[frames, ankle], axis=-1)
    joints[frames, toe] = joints[frames, ankle] + foot[:, None] * _unit_rows(
        line - 0.03 * front)                               # pointed, a hair behind the leg
    _, offset = _right_knee_on_a_longer_rig(joints, weights, frames)
    assert (np.linalg.norm(offset, axis=-1) > 0.02).all()          # it does bend to reach
    assert ((_unit_rows(offset) * to_blender(front)).sum(-1) > 0.5).all()   # forward


def test_a_grounded_toe_bends_up_where_the_heel_lifts_and_rides_on_a_raised_foot(reference):
    """A toe's bone rides on its foot, except where the ball of the foot is on the
    ground: there it never pitches below its reference pitch against the floor (the toes
    bend as the heel lifts); a foot off the ground (TOE_FREE of the leg length up) keeps
    its toes in line with it."""
    from runtime.retarget.retarget import TOE_FREE, TOE_GROUNDED
    _, joints = reference
    joints = np.array(joints, np.float64)
    orientations = np.tile(np.eye(3), (22, 1, 1))
    orientations[[10, 11]] = np.diag([-1.0, -1.0, 1.0])   # the toe bones point forward (-Y)
    joints[:5, [4, 7, 10], 1] += 0.3                       # the left foot raised (a knee lift)
    rest, mapping = _rig(_tpose_heads(), orientations)
    result = retarget(joints, rest, mapping)
    up = np.array([0.0, 0.0, 1.0])
    along = rest.reference_orientations[mapping[10]][:, 1]               # the toe bone's axis
    toe = result.world[:, mapping[10]] @ np.linalg.inv(rest.reference_orientations[mapping[10]]) @ along
    foot = result.world[:, mapping[7]] @ np.linalg.inv(rest.reference_orientations[mapping[7]]) @ along
    pitch = lambda d: np.degrees(np.arcsin(np.clip(d @ up, -1, 1)))      # noqa: E731
    legs = 0.5 * sum(np.linalg.norm(_tpose_heads()[a] - _tpose_heads()[b])
                     for a, b in ((1, 4), (4, 7), (2, 5), (5, 8)))
    height = (result.heads[:, mapping[10], 2] - result.heads[:, [mapping[j] for j in (7, 8, 10, 11)],
                                                             2].min()) / legs
    grounded, free = height <= TOE_GROUNDED, height >= TOE_FREE
    riding_down = grounded & (pitch(foot) < pitch(along) - 5)
    assert riding_down.sum() >= 3                  # the clip lifts a heel with its toes down
    assert pitch(toe)[grounded].min() >= pitch(along) - 1e-6
    assert free.any()
    np.testing.assert_allclose(toe[free], foot[free], atol=1e-9)


def test_an_edit_keeps_its_feet_off_the_kept_animations_floor(reference):
    """``retarget(kept_floor=...)``: an edit continues its take on the take's ground, and
    the model's new feet may land lower (an Extend's jump went 2.1 cm into a built-in
    walk's floor, session 24). With the body 4 cm down on 20 frames, the feet stay within
    ``BELOW_FLOOR_TOLERANCE`` of the kept floor; a floor under every foot changes
    nothing."""
    from runtime.motion.foot_cleanup import clean_motion
    from runtime.retarget.retarget import BELOW_FLOOR_TOLERANCE, planted_legs
    features, _ = reference
    _, joints, report = clean_motion(features)
    dipped = joints.astype(np.float64)
    floor = float(dipped[:, [7, 8, 10, 11], 1].min())       # HumanML3D's up is Blender's z
    dipped[60:80, :, 1] -= 0.04
    rest, mapping = _rig(_tpose_heads())
    weights = planted_legs(report.planted)
    feet = [mapping[j] for j in (7, 8, 10, 11)]

    def lowest(**kw):
        result = retarget(dipped, rest, mapping, in_rig_space=True, planted=weights, **kw)
        return result, result.heads[:, feet, 2].min()
    plain, sunk = lowest()
    assert sunk < floor - 0.03
    _, guarded = lowest(kept_floor=floor)
    assert guarded > floor - BELOW_FLOOR_TOLERANCE - 1e-3
    under, _ = lowest(kept_floor=floor - 1.0)
    np.testing.assert_array_equal(under.rotations, plain.rotations)
    nan, _ = lowest(kept_floor=float("nan"))
    np.testing.assert_array_equal(nan.rotations, plain.rotations)


def test_sunk_feet_are_measured_against_the_kept_animations_lowest_foot():
    from runtime.retarget.retarget import sunk_feet_problems
    kept = 0.05                                               # the take's feet stand 5 cm up
    landed = np.full((4, 22, 3), 0.05)
    feet = {j: j for j in range(22)}
    assert sunk_feet_problems(landed, kept, feet, [10, 11, 12, 13]) == []
    landed[2, 10, 2] = 0.04                                   # 1 cm: within the tolerance
    assert sunk_feet_problems(landed, kept, feet, [10, 11, 12, 13]) == []
    landed[1, 7, 2] = 0.0                                     # 5 cm below on frame 11
    assert sunk_feet_problems(landed, kept, feet, [10, 11, 12, 13]) == [
        "a foot goes 5.0 cm below the kept animation's lowest foot (frame 11)"]
    no_feet = {j: j for j in range(22) if j not in (7, 8, 10, 11)}
    assert sunk_feet_problems(landed, kept, no_feet, [10, 11, 12, 13]) == []
    assert sunk_feet_problems(landed, float("nan"), feet, [10, 11, 12, 13]) == []
    # only the written feet count (Edit Upper Body keeps them: a take's own dip is not
    # the edit's)
    upper = [j for j in range(22) if j not in (0, 1, 2, 4, 5, 7, 8, 10, 11)]
    assert sunk_feet_problems(landed, kept, feet, [10, 11, 12, 13], joints=upper) == []
    assert sunk_feet_problems(landed, kept, feet, [10, 11, 12, 13], joints=[7]) != []
    assert sunk_feet_problems(landed, kept, feet, [10, 11, 12, 13], joints=[0]) != []  # hips


def test_the_checks_measure_in_the_characters_metres_on_a_rig_not_built_in_metres():
    """A BVH imported at Blender's default scale stands about 24 units tall: 2 units of
    dip were read as 200 "cm" and 0.06 units (under 1 cm of the character) as 6 cm. The
    checks measure in motion metres (``world_units_per_metre``, from the rig's legs)."""
    from runtime.retarget.retarget import (landing_problems, sunk_feet_problems,
                                           world_units_per_metre)
    rest, mapping = _rig(_tpose_heads())
    assert world_units_per_metre(rest, mapping) == pytest.approx(1.0, abs=1e-6)
    big, _ = _rig(_tpose_heads() * 14.0)                            # 14 units a metre
    metre = world_units_per_metre(big, mapping)
    assert metre == pytest.approx(14.0, rel=1e-6)
    # the object's scale counts (the same rig as an armature of 2 units a metre, object 7x)
    scaled = _transformed(big, np.diag([7.0, 7.0, 7.0, 1.0]))
    assert world_units_per_metre(scaled, mapping) == pytest.approx(14.0, rel=1e-6)
    no_right_leg = {j: b for j, b in mapping.items() if j not in (2, 5, 8)}
    assert world_units_per_metre(rest, no_right_leg) == 1.0         # a leg without bones
    tall, _ = _rig(_tpose_heads() * 1.5)                            # a giant, in metres
    assert world_units_per_metre(tall, mapping) == 1.0
    landed = np.full((4, 22, 3), 0.05 * metre)
    landed[1, 7, 2] = 0.0                                           # 5 cm of the character
    assert sunk_feet_problems(landed, 0.05 * metre, mapping, [1, 2, 3, 4], metre=metre) == [
        "a foot goes 5.0 cm below the kept animation's lowest foot (frame 2)"]
    landed[1, 7, 2] = 0.04 * metre                                  # 1 cm: within tolerance
    assert sunk_feet_problems(landed, 0.05 * metre, mapping, [1, 2, 3, 4], metre=metre) == []
    assert sunk_feet_problems(landed, 0.05 * metre, mapping, [1, 2, 3, 4]) != []  # in units
    pose = np.repeat(big.to_world(big.reference_heads)[None], 3, axis=0)      # (3, 22, 3)
    lifted = pose + [0.0, 0.0, 0.01 * metre]                        # 1 cm up: within tolerance
    assert landing_problems(lifted, lifted, big, mapping, floor=float(pose[..., 2].min()),
                            metre=metre) == []
    assert landing_problems(lifted + [0.0, 0.0, 0.02 * metre], lifted, big, mapping,
                            floor=float(pose[..., 2].min()), path=False, metre=metre) == [
        "the lowest foot is 3.0 cm above the floor (z = %g)" % float(pose[..., 2].min())]
