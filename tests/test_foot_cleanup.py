"""The foot clean-up on synthetic motions whose answer is known, and on the real reference
clip (rigid bones, HumanML3D's own contact channels)."""
import numpy as np
import pytest

from runtime.evaluation import metrics
from runtime.motion.features import extract_features, recover_joints
from runtime.motion.foot_cleanup import (FootCleanupConfig, bone_length_change, clean_feet,
                                         clean_motion, contact_runs, detect_contacts,
                                         editable_frames, fastest_foot, foot_acceleration,
                                         leg_snaps, peak_leg_acceleration, replace_positions)
from runtime.motion.pose import forward_kinematics, rest_offsets
from runtime.motion.skeleton import HUMANML3D

L_ANKLE, L_TOE, R_ANKLE, R_TOE = 7, 10, 8, 11


def _axis_angle_x(angle):
    angle = np.asarray(angle, np.float64)
    return np.stack([np.cos(angle / 2), np.sin(angle / 2), 0 * angle, 0 * angle], -1)


def _standing(frames, *, slide=0.004, lift_right=0.0, knee=0.35):
    """A figure with bent knees whose whole body glides forward ``slide`` m per frame:
    both feet slide along the floor (the skating to remove). ``lift_right`` raises the
    right leg's foot off the floor by flexing that hip forward (radians)."""
    local = np.zeros((frames, 22, 4))
    local[..., 0] = 1
    for hip, knee_joint, ankle in ((1, 4, 7), (2, 5, 8)):
        local[:, hip] = _axis_angle_x(np.full(frames, -knee / 2))      # thigh forward
        local[:, knee_joint] = _axis_angle_x(np.full(frames, knee))     # shin back
        local[:, ankle] = _axis_angle_x(np.full(frames, -knee / 2))     # foot level
    if lift_right:
        local[:, 2] = _axis_angle_x(np.full(frames, -knee / 2 - lift_right))
    root = np.zeros((frames, 3))
    root[:, 2] = slide * np.arange(frames)
    joints = forward_kinematics(local, root, rest_offsets(HUMANML3D.bone_lengths))
    joints[..., 1] -= joints[:, [L_ANKLE, L_TOE], 1].min() - 0.02      # left foot 2 cm up
    return joints


def _all_contact(frames):
    return np.ones((frames, 4))


def test_a_sliding_foot_is_locked_within_a_millimetre():
    joints = _standing(40)
    before = metrics.foot_skating_ratio(joints, speed=0.05)
    # one contact run per joint (the piecewise lock of long slides is tested below)
    result = clean_feet(joints, _all_contact(40), FootCleanupConfig(max_drift=0.5))
    assert result.runs == 4
    for joint in (L_ANKLE, L_TOE, R_ANKLE, R_TOE):
        drift = np.ptp(result.joints[:, joint], axis=0)               # one run: 40 frames
        path = np.ptp(joints[:, joint], axis=0)
        assert path[2] > 0.15                                         # it slid 16 cm ...
        assert np.abs(drift[[0, 2]]).max() < 1e-3, joint              # ... now it stays put
        # (the heels lift 4 mm as the body passes over the toes, the legs as straight as
        # they stand: a planted leg never straightens further, a one-frame snap)
        assert drift[1] < (1e-3 if joint in (L_TOE, R_TOE) else 5e-3), joint
    # the hips still travel: the legs reach the planted feet by IK, not by freezing
    assert np.ptp(result.joints[:, 0, 2]) == pytest.approx(np.ptp(joints[:, 0, 2]))
    assert before > 0.9 and metrics.foot_skating_ratio(result.joints, speed=0.05) == 0.0


def test_a_long_glide_becomes_steps_that_clear_the_floor():
    """A foot that glides 1.8 m along the floor has no one place: it is planted in pieces
    (each within max_drift of its place) and steps from one to the next, lifted clear of
    the floor while it moves, so no frame slides along the floor."""
    joints = _standing(60, slide=0.03)
    result = clean_feet(joints, _all_contact(60))
    toe = result.joints[:, L_TOE]
    steps = np.linalg.norm(np.diff(toe, axis=0), axis=-1)
    assert result.runs > 4 and (steps < 1e-3).mean() > 0.5           # mostly planted
    moving = steps > 0.025                                            # the skating speed
    low = (toe[1:, 1] < 0.05) & (toe[:-1, 1] < 0.05)
    assert moving.any() and not (moving & low).any()                  # lifted while it moves
    assert metrics.foot_skating_ratio(result.joints) < 0.02 < 0.9 < metrics.foot_skating_ratio(joints)
    assert toe[:, 1].min() >= -1e-9 and toe[:, 1].max() < 0.15 and result.unreached < 1e-9
    assert bone_length_change(joints, result.joints) < 1e-6


def test_a_toe_leaves_and_lands_at_rest():
    """Between two contacts of a gliding toe (2 cm per frame) the toe steps from one place
    to the next: it leaves the first and lands on the second with no speed (the swing's
    correction cancels its own velocity at both ends), so the frames next to each lock do
    not slide along the floor. Shifting the path by a blend of the two corrections kept the
    glide's speed up to the lock: 2.3 cm on the frame next to it, low, a sliding frame."""
    joints = _standing(46, slide=0.02)
    channels = np.zeros((46, 4))
    channels[:14, 1] = channels[30:, 1] = 1                           # the left toe
    # (no growth of the contacts by touch_height: they stay two)
    result = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5, touch_height=0))
    toe, held = result.joints[:, L_TOE], result.planted[:, 1]
    assert result.runs == 2 and held[:14].all() and held[30:].all() and not held[14:30].any()
    flat = np.linalg.norm(np.diff(toe[:, [0, 2]], axis=0), axis=-1)  # (45,) ground steps
    assert flat[13] < 0.01 and flat[29] < 0.01                        # off and onto a lock
    assert flat[14:29].max() > 0.05                                   # it does travel
    assert metrics.foot_skating_ratio(result.joints) == 0.0           # (the right foot: 0.4 m/s)


def test_a_foot_in_the_air_is_untouched():
    joints = _standing(30)
    joints[..., 1] += 0.30                                             # floating
    result = clean_feet(joints, _all_contact(30))                    # the model says contact
    np.testing.assert_array_equal(result.joints, joints)
    assert result.runs == 0 and not result.contacts.any()


def test_a_swinging_leg_is_untouched_while_the_other_is_locked():
    joints = _standing(30, slide=0.0, lift_right=0.6)
    joints[:, :, 2] += np.linspace(0, 0.02, 30)[:, None]             # a slight slide
    assert joints[:, [R_ANKLE, R_TOE], 1].min() > 0.1                # the right foot is up
    result = clean_feet(joints, _all_contact(30))
    assert result.contacts[:, :2].all() and not result.contacts[:, 2:].any()
    assert result.pelvis_drop.max() == 0.0
    np.testing.assert_array_equal(result.joints[:, [2, 5, R_ANKLE, R_TOE]],
                                  joints[:, [2, 5, R_ANKLE, R_TOE]])
    assert np.ptp(result.joints[:, L_ANKLE], axis=0).max() < 1e-3


def test_contacts_called_while_the_foot_still_moves_leave_those_frames_to_the_swing():
    """The model calls a toe in contact two frames before it stops and after it starts
    (a shipped-model walk, session 23); locked there, the foot covered its 60-cm step in
    the three frames left between the locks, four times as fast as the generated foot."""
    frames = 30
    joints = _standing(frames, slide=0.0)
    x = np.clip((np.arange(frames) - 9) / 8, 0, 1)
    joints[..., 2] += 0.6 * (x * x * (3 - 2 * x))[:, None]  # one 60-cm stride, frames 9..17
    channels = np.zeros((frames, 4))
    channels[:12], channels[15:] = 1, 1                  # two frames late and early
    old = FootCleanupConfig(trim_moving_ends=False)
    assert (detect_contacts(joints, channels, old) == (channels > 0.5)).all()
    contacts = detect_contacts(joints, channels)
    step = np.abs(np.diff(joints[:, L_TOE, 2]))
    speed = np.concatenate([[0], (step[1:] + step[:-1]) / 2, [0]])
    np.testing.assert_array_equal(contacts[:, 1], (channels[:, 1] > 0.5) & (speed < 0.045))
    generated = fastest_foot(joints)
    squeezed, trimmed = (clean_feet(joints, channels, c).joints for c in (old, FootCleanupConfig()))
    assert fastest_foot(squeezed) > 1.8 * generated
    assert fastest_foot(trimmed) < 1.15 * generated
    generated = peak_leg_acceleration(joints)
    assert peak_leg_acceleration(squeezed) > 2.5 * generated
    assert peak_leg_acceleration(trimmed) < 1.7 * generated


def test_a_planted_toe_out_of_the_legs_soft_reach_lifts_the_heel_not_the_knee_straight():
    """The body travels on over a planted toe: the heel lifts once the leg stands as
    straight as its generated pose does (or 98 % of its length), as a swing's leg stretches
    softly from there; lifting only at full reach straightened planted legs for a frame
    between softly stretched ones (0.87 one-frame leg snaps a second on 20 prompts' cleaned
    motions, against 0.11 raw; 0.64 with this)."""
    joints = _standing(40, slide=0.008, knee=0.2)            # nearly straight legs
    result = clean_feet(joints, _all_contact(40), FootCleanupConfig(max_drift=0.5))
    held = result.planted[:, 1]
    assert held.all()
    out = result.joints
    length = (np.linalg.norm(joints[:, 4] - joints[:, 1], axis=-1)
              + np.linalg.norm(joints[:, 7] - joints[:, 4], axis=-1))
    own = np.linalg.norm(joints[:, 7] - joints[:, 1], axis=-1) / length        # 0.995
    stretch = np.linalg.norm(out[:, 7] - out[:, 1], axis=-1) / length
    assert stretch.max() <= own.max() + 1e-4                 # lifting at full reach: 0.999
    assert np.ptp(out[:, L_TOE], axis=0).max() < 1e-3        # the toe still holds its place
    assert np.ptp(out[:, L_ANKLE, 1]) > 1e-3                 # the heel lifts


def test_leg_snaps_count_a_leg_straightened_for_one_frame_only():
    frames = 40
    bent = _standing(frames, slide=0.0, knee=np.linspace(0.5, 0.3, frames))  # straightens slowly
    assert leg_snaps(bent) == 0.0
    snapped = bent.copy()
    straight = _standing(frames, slide=0.0, knee=np.full(frames, 0.05))
    leg = [4, 7, 10]                                        # left knee, ankle, toe

    def straighten(frame):                                  # about the same hip
        snapped[frame, leg] = bent[frame, 1] + straight[frame, leg] - straight[frame, 1]
    straighten(20)
    assert leg_snaps(snapped) == pytest.approx(20.0 / frames)   # one leg once, at 20 fps
    straighten(21)                                          # two frames: not a one-frame snap
    assert leg_snaps(snapped) == 0.0


def test_a_leg_stretched_for_one_frame_comes_back_to_its_neighbours_stretch():
    """``_stretch_peaks_lowered``: the straightened frame's ankle comes back along the hip's
    line to ``margin`` past its neighbours' stretch, the bones keep their lengths, the knee
    bends on its own side, a held toe keeps its place (the heel lifts about it) and a free
    one moves with the ankle; frames that may not change are left alone."""
    from runtime.motion.foot_cleanup import _stretch_peaks_lowered
    frames, margin = 40, 0.005
    bent = _standing(frames, slide=0.0, knee=np.linspace(0.5, 0.3, frames))
    straight = _standing(frames, slide=0.0, knee=np.full(frames, 0.05))
    snapped = bent.copy()
    snapped[20, [4, 7, 10]] = bent[20, 1] + straight[20, [4, 7, 10]] - straight[20, 1]
    leg = snapped[:, [1, 4, 7, 10]]                                 # left hip, knee, ankle, toe
    thigh = np.linalg.norm(leg[:, 1] - leg[:, 0], axis=-1)
    shin = np.linalg.norm(leg[:, 2] - leg[:, 1], axis=-1)
    stretch = lambda hip, ankle, at: (np.linalg.norm(ankle - hip, axis=-1)  # noqa: E731
                                      / (thigh[at] + shin[at]))
    before = stretch(leg[:, 0], leg[:, 2], slice(None))
    assert before[20] - max(before[19], before[21]) > 0.015         # the flick: 1.9 %
    wanted = max(before[19], before[21]) + margin
    foot = np.linalg.norm(leg[20, 3] - leg[20, 2])
    for held in (np.ones(frames, bool), np.zeros(frames, bool)):
        at, new = _stretch_peaks_lowered(leg, held, margin, np.ones(frames))
        assert at.tolist() == [20]
        assert stretch(leg[20, 0], new[0, 1], 20) == pytest.approx(wanted, abs=1e-9)
        assert np.linalg.norm(new[0, 0] - leg[20, 0]) == pytest.approx(thigh[20], abs=1e-9)
        assert np.linalg.norm(new[0, 1] - new[0, 0]) == pytest.approx(shin[20], abs=1e-9)
        assert np.linalg.norm(new[0, 2] - new[0, 1]) == pytest.approx(foot, abs=1e-9)
        assert (new[0, 0] - leg[20, 0])[2] * (leg[20, 1] - leg[20, 0])[2] > 0   # knee forward
        if held[20]:   # the held toe stays, the heel lifting about it
            np.testing.assert_allclose(new[0, 2], leg[20, 3], atol=1e-12)
            assert new[0, 1][1] > leg[20, 2][1]
        else:          # a free foot moves with its ankle
            np.testing.assert_allclose(new[0, 2] - leg[20, 3], new[0, 1] - leg[20, 2],
                                       atol=1e-12)
    editable = np.ones(frames)
    editable[20] = 0.0
    assert _stretch_peaks_lowered(leg, held, margin, editable) is None


def test_the_stretch_limit_never_moves_a_planted_ankle():
    """A heel strike holds its place: the whole figure lifted 3 cm for one frame over a
    planted left ankle straightens that leg for the frame, and the limit leaves it so
    (lowering it took the ankle 2.5 cm off its lock, a review finding)."""
    joints = _standing(40, slide=0.0)
    joints[20] += [0.0, 0.03, 0.0]
    channels = np.zeros((40, 4))
    channels[:, 0] = 1.0                                    # the left ankle only
    limited = clean_feet(joints, channels)
    kept = clean_feet(joints, channels, FootCleanupConfig(stretch_peak=None))
    assert limited.planted[20, 0]
    np.testing.assert_array_equal(limited.joints[:, L_ANKLE], kept.joints[:, L_ANKLE])
    assert np.ptp(limited.joints[:, L_ANKLE], axis=0).max() < 1e-3


def test_the_clean_up_leaves_no_leg_straightened_for_one_frame(reference):
    """On the HumanML3D reference clip the clean-up's held toes straightened a leg for one
    frame 0.35 times a second (the clip's own legs 0.12): with the stretch peaks limited,
    none; without (``stretch_peak=None``), as before."""
    features, _ = reference
    limited = recover_joints(clean_motion(features)[0].astype(np.float64))
    kept = recover_joints(clean_motion(features, FootCleanupConfig(stretch_peak=None))[0]
                          .astype(np.float64))
    assert leg_snaps(kept) > 0.2 and leg_snaps(limited) == 0.0
    assert metrics.foot_skating_ratio(limited) <= metrics.foot_skating_ratio(kept) + 0.01


def test_model_contacts_are_agreed_with_height_and_speed():
    joints = _standing(30)
    channels = np.zeros((30, 4))
    channels[5:20] = 1
    contacts = detect_contacts(joints, channels, FootCleanupConfig(touch_height=0))  # no growth
    assert contacts[5:20].all() and not contacts[:5].any() and not contacts[20:].any()
    # The model's contact feet glide (6 cm per frame at the median where the skating
    # measure sees them slide): with channels the speed does not veto a contact, ...
    fast = _standing(30, slide=0.08)                                  # 8 cm per frame
    assert detect_contacts(fast, _all_contact(30)).all()
    # ... without channels the speed decides, with HumanML3D's threshold
    assert detect_contacts(joints).all() and not detect_contacts(fast).any()
    # with touch_height (off by default) a contact takes in the frames next to it on which
    # the joint still touches the floor
    low = _standing(30, slide=0.0)
    low[:20, :, 1] += np.linspace(0.0, 0.045, 20)[::-1, None] - 0.02  # toes 0..4.5 cm up
    channels = np.zeros((30, 4))
    channels[25:] = 1
    grown = detect_contacts(low, channels, FootCleanupConfig(toe_height=0.04, touch_height=0.05))
    height = low[:, L_TOE, 1]
    np.testing.assert_array_equal(grown[:, 1], height < 0.05)
    assert not detect_contacts(low, channels, FootCleanupConfig(touch_height=0))[:25].any()


def test_short_runs_are_ignored_and_one_frame_gaps_closed():
    mask = np.array([1, 1, 0, 1, 1, 0, 0, 1, 1, 0, 1, 1, 1, 1], bool)
    assert contact_runs(mask, min_run=3, bridge_gap=1) == [(0, 5), (7, 14)]
    assert contact_runs(mask, min_run=1, bridge_gap=0) == [(0, 2), (3, 5), (7, 9), (10, 14)]
    joints = _standing(30)
    channels = np.zeros((30, 4))
    channels[10:12] = 1                                               # two frames: too short
    result = clean_feet(joints, channels)
    np.testing.assert_array_equal(result.joints, joints)


def test_bone_lengths_are_kept_even_when_the_model_stretches_them():
    """Generated skeletons are not rigid: each frame keeps its own lengths."""
    rng = np.random.default_rng(0)
    joints = _standing(50, slide=0.006)
    stretch = 1 + 0.1 * np.sin(np.arange(50) / 4)[:, None, None]
    joints = joints[:, :1] + (joints - joints[:, :1]) * stretch       # lengths vary 10%
    joints += rng.normal(scale=0.003, size=joints.shape)
    joints[..., 1] -= joints[..., 1].min() - 0.01
    result = clean_feet(joints, _all_contact(50))
    assert result.runs > 0 and np.abs(result.joints - joints).max() > 0.01
    assert bone_length_change(joints, result.joints) < 1e-6


def test_out_of_reach_lowers_the_pelvis_by_at_most_the_limit():
    joints = _standing(40, slide=0.02, knee=0.05)                      # nearly straight legs
    config = FootCleanupConfig(max_pelvis_drop=0.03, max_drift=0.5)
    result = clean_feet(joints, _all_contact(40), config)
    drop = joints[:, 0, 1] - result.joints[:, 0, 1]
    assert 0.01 < drop.max() <= 0.03 + 1e-9 and drop.min() >= 0
    np.testing.assert_allclose(drop, result.pelvis_drop)
    assert np.abs(np.diff(drop)).max() < 0.011                        # eased, no pop
    assert result.unreached > 0                                        # said, not hidden
    assert bone_length_change(joints, result.joints) < 1e-6


def test_a_leg_too_short_for_its_place_lifts_the_heel_and_the_toe_holds():
    """Nearly straight legs gliding 3 cm a frame: holding the toe at one place over the
    contact asks more of the leg than it has, even with the body 2 cm down (the default
    cap). The foot then turns about the toe (the heel lifts, as at a toe-off) and the toe
    stays put; a short leg pointed straight at the ankle's place dragged the toe 1.5 cm
    along instead. Before session 21 the body came down by up to 5 cm for such a place: a
    generated walk's pelvis dipped that much on every step."""
    joints = _standing(24, slide=0.03, knee=0.05)
    channels = np.zeros((24, 4))
    channels[:, 1] = 1                                   # the left toe, one contact
    result = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5))
    held = result.planted[:, 1]
    assert result.runs == 1 and held.sum() > 15
    assert result.pelvis_drop.max() == pytest.approx(FootCleanupConfig().max_pelvis_drop)
    assert np.ptp(result.joints[held, L_TOE], axis=0).max() < 1e-6   # the toe holds
    lift = result.joints[held, L_ANKLE, 1] - joints[held, L_ANKLE, 1]
    assert lift.max() > 0.02                                          # the heel lifts
    assert result.unreached < 1e-6 and bone_length_change(joints, result.joints) < 1e-6


def test_a_place_may_ask_more_than_the_body_comes_down():
    """The contact's places are chosen as if the body could come down by ``lock_reach``
    (5 cm) while it comes down by ``max_pelvis_drop`` (2 cm): choosing them by the 2 cm
    cut contacts into more pieces, the foot stepping between them (the benchmark's 20
    prompts: 300 -> 312 runs, floating 0.092 -> 0.114, no less skating)."""
    joints = _standing(60, slide=0.02, knee=0.05)
    default = clean_feet(joints, _all_contact(60))
    cut = clean_feet(joints, _all_contact(60), FootCleanupConfig(lock_reach=0.02))
    assert default.runs < cut.runs
    assert default.pelvis_drop.max() <= FootCleanupConfig().max_pelvis_drop + 1e-12
    assert default.unreached < 1e-6


def test_locks_blend_in_and_out_without_a_pop():
    joints = _standing(40, slide=0.01)
    channels = np.zeros((40, 4))
    channels[12:26] = 1
    # (the feet stay on the floor around the run: without touch_height the lock ends there)
    result = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5, touch_height=0))
    offset = result.joints[:, L_ANKLE] - joints[:, L_ANKLE]
    assert np.abs(offset[:7]).max() == 0.0 and np.abs(offset[33:]).max() == 0.0
    # the correction grows and fades over the blend frames: no frame jumps
    assert np.linalg.norm(np.diff(offset, axis=0), axis=-1).max() < 0.025
    popped = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5, blend=0, touch_height=0))
    pop = popped.joints[:, L_ANKLE] - joints[:, L_ANKLE]

    def jolt(x):
        return np.linalg.norm(np.diff(x, n=2, axis=0), axis=-1).max()
    assert jolt(offset) < 0.4 * jolt(pop)


def test_editable_frames_keep_the_others_bit_exact():
    joints = _standing(40)
    weights = editable_frames(40, 10, 30, blend=4)
    assert weights[:10].max() == 0 and weights[30:].max() == 0 and weights[20] == 1
    result = clean_feet(joints, _all_contact(40), FootCleanupConfig(max_drift=0.5),
                        editable=weights)
    np.testing.assert_array_equal(result.joints[:10], joints[:10])
    np.testing.assert_array_equal(result.joints[30:], joints[30:])
    assert np.ptp(result.joints[14:26, L_TOE], axis=0).max() < 1e-3


def test_features_follow_the_cleaned_joints():
    features = extract_features(_standing(41))
    features[:, -4:] = 1.0
    cleaned, joints, report = clean_motion(features)
    assert report.runs > 0
    np.testing.assert_allclose(recover_joints(cleaned.astype(np.float64)), joints, atol=2e-6)
    kept = [c for c in range(features.shape[1]) if not 4 <= c < 67 and not 193 <= c < 259]
    np.testing.assert_array_equal(cleaned[:, kept[4:]], features[:, kept[4:]])    # rot6d, contacts
    np.testing.assert_array_equal(cleaned[:, [0, 1, 2]], features[:, [0, 1, 2]])   # root path
    same = replace_positions(features, joints, np.zeros(len(features), bool))
    np.testing.assert_array_equal(same, features)


def test_real_motion_keeps_its_quality(reference):
    features, _ = reference
    joints = recover_joints(features.astype(np.float64))
    cleaned, out, report = clean_motion(features)
    real = metrics.physical_metrics(joints)
    clean = metrics.physical_metrics(out)
    print(f"reference clip: skating {real['foot_skating']:.3f} -> {clean['foot_skating']:.3f}, "
          f"foot acceleration {foot_acceleration(joints):.2f} -> {foot_acceleration(out):.2f}, "
          f"pelvis drop max {report.pelvis_drop.max() * 100:.1f} cm")
    assert clean["foot_skating"] <= real["foot_skating"] + 0.02
    assert foot_acceleration(out) <= foot_acceleration(joints) * 1.05
    assert bone_length_change(joints, out) < 1e-6
    assert report.unreached < 1e-3
    # where the toes are in contact they now hold still (to 1 mm) most of the time
    for toe, channel in ((L_TOE, 1), (R_TOE, 3)):
        step = np.linalg.norm(np.diff(out[:, toe], axis=0), axis=-1)
        before = np.linalg.norm(np.diff(joints[:, toe], axis=0), axis=-1)
        held = report.contacts[:-1, channel] & report.contacts[1:, channel]
        print(f"  joint {toe}: still to 1 mm on {(step[held] < 1e-3).mean():.0%} of contact "
              f"frames ({(before[held] < 1e-3).mean():.0%} before)")
        assert (step[held] < 1e-3).mean() > 0.6 > (before[held] < 1e-3).mean()


def test_bad_input_is_one_clear_line():
    with pytest.raises(ValueError, match="joints"):
        clean_feet(np.zeros((5, 21, 3)))
    with pytest.raises(ValueError, match="NaN"):
        clean_feet(np.full((5, 22, 3), np.nan))
    with pytest.raises(ValueError, match="contact channels"):
        clean_feet(_standing(5), np.ones((5, 3)))
    with pytest.raises(ValueError, match="max_pelvis_drop"):
        clean_feet(_standing(5), config=FootCleanupConfig(max_pelvis_drop=2.0))
    with pytest.raises(ValueError, match="lock_reach"):
        clean_feet(_standing(5), config=FootCleanupConfig(max_pelvis_drop=0.04, lock_reach=0.03))
    with pytest.raises(ValueError, match="editable"):
        clean_feet(_standing(5), editable=np.ones(4))


# ---------------------------------------------------------------- in the pipeline (tiny model)

@pytest.fixture(scope="module")
def pipeline(tmp_path_factory, reference):
    import torch
    from runtime.model.checkpoint import load_checkpoint, save_checkpoint
    from runtime.motion.features import Normalizer
    from runtime.model.network import AMDConfig, AMDNetwork
    from runtime.pipeline import AMDPipeline
    from runtime.model.schedule import ScheduleConfig
    from support import untrained_network
    torch.manual_seed(0)
    model = untrained_network(AMDConfig(latent_dim=32, num_heads=2, ff_dim=64, fusion_layers=1,
                                 encoder_layers=1, dropout=0.0, max_frames=64, max_scripts=4))
    folder = tmp_path_factory.mktemp("ckpt")
    save_checkpoint(folder, model.eval(), Normalizer.fit([reference[0]]), ScheduleConfig())
    return AMDPipeline(load_checkpoint(folder), database=None)


def test_the_motions_contacts_are_the_clean_ups_with_nothing_moved(reference):
    """With Plant Feet off the retarget still reaches the feet where the model put them
    down: ``motion_contacts`` finds the contacts the clean-up would lock (the model's
    contact channels agreed with height and speed) on a real walk, alternating feet, and
    a contact channel at 0 takes that joint's contacts away."""
    from runtime.motion.foot_cleanup import motion_contacts
    features, _ = reference
    contacts = motion_contacts(features)
    _, _, report = clean_motion(features)
    np.testing.assert_array_equal(contacts, report.contacts)
    assert contacts.shape == (len(features), 4) and contacts.dtype == bool
    assert 0.2 < contacts.mean() < 0.9
    left, right = contacts[:, [0, 1]].any(1), contacts[:, [2, 3]].any(1)
    assert (left & ~right).any() and (right & ~left).any()
    silent = np.array(features, copy=True)
    silent[:, -4] = 0.0                                   # the l_ankle channel
    assert not motion_contacts(silent)[:, 0].any()
    np.testing.assert_array_equal(motion_contacts(silent)[:, 1:], contacts[:, 1:])


def _request(prompt="walk forward", cleanup=FootCleanupConfig(), seconds=2.0):
    from runtime.pipeline import GenerationRequest
    from runtime.model.sampling import SamplingConfig
    return GenerationRequest(prompt, seconds=seconds, sampling=SamplingConfig(steps=3, seed=2),
                             foot_cleanup=cleanup)


def test_generate_cleans_by_default_and_can_skip_it(pipeline):
    plain = pipeline.generate(_request(cleanup=None))
    assert plain.generated_joints is None and plain.foot_cleanup is None
    np.testing.assert_array_equal(plain.joints,
                                  recover_joints(plain.features.astype(np.float64)).astype(np.float32))
    cleaned = pipeline.generate(_request())
    np.testing.assert_array_equal(cleaned.generated_joints, plain.joints)   # same sample
    expected_features, expected_joints, _ = clean_motion(plain.features)
    np.testing.assert_array_equal(cleaned.features, expected_features)
    np.testing.assert_array_equal(cleaned.joints, expected_joints.astype(np.float32))
    batch = pipeline.generate_batch([_request(), _request("jump", cleanup=None, seconds=1.0)])
    assert batch[0].foot_cleanup is not None and batch[1].foot_cleanup is None


def test_inbetween_keeps_every_frame_outside_the_range_bit_exact(pipeline, reference):
    """Real motion outside the range has real contacts the clean-up would lock (and so
    move) if it were let loose on them."""
    features = reference[0][:64].copy()
    start, end = 20, 44
    assert clean_motion(features)[2].runs > 0
    result = pipeline.inbetween(features, start, end, _request("jump"))
    kept = np.r_[0:start, end:64]
    np.testing.assert_array_equal(result.features[kept], features[kept])
    original = recover_joints(features.astype(np.float64))
    np.testing.assert_array_equal(result.joints[kept],
                                  result.generated_joints[kept])
    assert np.abs(result.joints[kept] - original[kept]).max() < 1e-4
    assert bone_length_change(result.generated_joints, result.joints) < 1e-6
    plain = pipeline.inbetween(features, start, end, _request("jump", cleanup=None))
    np.testing.assert_array_equal(plain.features[kept], features[kept])


def test_upper_body_edit_leaves_the_kept_legs_alone(pipeline, reference):
    from runtime.motion.skeleton import LOWER_BODY_JOINTS
    features = reference[0][:64].copy()
    result = pipeline.edit_upper_body(features, 10, 50, _request("wave"))
    original = recover_joints(features.astype(np.float64))
    assert np.abs(result.joints[:, LOWER_BODY_JOINTS] - original[:, LOWER_BODY_JOINTS]).max() < 1e-5


def test_bad_cleanup_settings_are_refused_before_sampling(pipeline):
    with pytest.raises(ValueError, match="min_run"):
        pipeline.generate(_request(cleanup=FootCleanupConfig(min_run=0)))


def test_a_free_foot_keeps_its_path_when_the_pelvis_comes_down():
    joints = _standing(40, slide=0.02, knee=0.05)
    channels = np.zeros((40, 4))
    channels[:, :2] = 1                                  # only the left foot is planted
    result = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5, max_pelvis_drop=0.05))
    assert result.pelvis_drop.max() > 0.02
    np.testing.assert_allclose(result.joints[:, [R_ANKLE, R_TOE]],
                               joints[:, [R_ANKLE, R_TOE]], atol=1e-9)
    assert result.joints[:, [R_ANKLE, R_TOE], 1].min() >= joints[:, [R_ANKLE, R_TOE], 1].min() - 1e-9
    assert bone_length_change(joints, result.joints) < 1e-6


def test_the_maths_imports_without_torch_and_shares_humanml3ds_threshold():
    import subprocess
    import sys
    from runtime.motion.features import FOOT_CONTACT_THRESHOLD
    from support import ROOT
    assert FootCleanupConfig().max_step == pytest.approx(np.sqrt(FOOT_CONTACT_THRESHOLD))
    code = ("import sys, runtime.motion.foot_cleanup as f; import numpy as np; "
            "f.clean_feet(np.zeros((3, 22, 3)) + np.arange(22)[:, None] * 0.1); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_the_leg_bends_the_way_the_generated_knee_does_wherever_the_target_moves():
    """A leg bent slightly forward (+z) whose ankle target moves well ahead of it: the
    knee's bend plane is read from the generated leg, so the knee stays in front of the
    new hip-to-ankle line. Read from the new line, the generated knee lies behind it and
    the leg bent backwards (a thigh turning 48° in a frame after the clean-up)."""
    from runtime.motion.foot_cleanup import _two_bone_ik
    hip = np.array([[0.0, 0.9, 0.0]] * 3)
    knee = np.array([[0.0, 0.5, 0.05]] * 3)
    ankle = np.array([[0.0, 0.1, 0.0]] * 3)
    toes = np.array([[0.0, 0.0, 0.15]] * 3)                  # the foot points forward
    targets = np.array([[0.0, 0.3, 0.35], [0.0, 0.15, 0.0], [0.0, 0.3, -0.3]])
    thigh = np.linalg.norm(knee - hip, axis=-1)
    shin = np.linalg.norm(ankle - knee, axis=-1)
    new_knee, new_ankle = _two_bone_ik(hip, knee, ankle, targets, toes, thigh, shin)
    np.testing.assert_allclose(new_ankle, targets, atol=1e-9)   # all within reach
    np.testing.assert_allclose(np.linalg.norm(new_knee - hip, axis=-1), thigh, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(new_ankle - new_knee, axis=-1), shin, atol=1e-9)
    line = (targets - hip) / np.linalg.norm(targets - hip, axis=-1, keepdims=True)
    off = (new_knee - hip) - ((new_knee - hip) * line).sum(-1, keepdims=True) * line
    forward = np.array([0.0, 0.0, 1.0])
    square = forward - (line @ forward)[:, None] * line           # forward, square to the line
    assert ((off * square).sum(-1) > 0).all(), off                # the knee in front
    straight = np.array([[0.0, 0.5, 0.0]] * 3)                    # a straight generated leg
    bent, _ = _two_bone_ik(hip, straight, ankle, targets[1:2].repeat(3, 0), toes,
                           np.full(3, 0.4), np.full(3, 0.4))
    assert (bent[:, 2] > 0.05).all()                              # bends towards the toes


def test_a_foot_pointing_along_a_straight_leg_leaves_the_knee_bend_to_the_body_front():
    """A toe-off: the leg straight, the foot pointed down along it, its few millimetres
    square to the leg a little behind. Pushed that way, the knee of a leg that must bend
    (its target nearer) bent backwards: a Prepend's knee on the built-in character for two
    frames, then it snapped forward (22.9 cm/frame², session 24). With the body's front
    (``leg_ik.facing``) it bends forward; where the foot stands off the leg (30° and more)
    the foot alone decides, as before."""
    from runtime.motion.leg_ik import bend_direction, facing
    hip = np.array([[0.0, 0.9, 0.0]] * 2)
    knee = np.array([[0.0, 0.5, 0.0]] * 2)                    # straight
    ankle = np.array([[0.0, 0.1, 0.0]] * 2)
    pointed = np.array([[0.0, -0.15, -0.004]] * 2)            # along the leg, a hair behind
    line = np.array([[0.0, -1.0, 0.0]] * 2)
    front = facing(np.array([[0.1, 0.9, 0.0]] * 2), np.array([[-0.1, 0.9, 0.0]] * 2),
                   [0.0, 1.0, 0.0])
    np.testing.assert_allclose(front, [[0.0, 0.0, 1.0]] * 2)  # HumanML3D faces +z
    thigh = np.full(2, 0.4)
    assert (bend_direction(hip, knee, ankle, line, pointed, thigh)[:, 2] < -0.99).all()
    assert (bend_direction(hip, knee, ankle, line, pointed, thigh, front=front)[:, 2]
            > 0.99).all()
    half = 0.15 * np.array([[0.0, -np.sqrt(1 - 0.25 ** 2), -0.25]] * 2)   # trusted half-way,
    ahead = bend_direction(hip, knee, ankle, line, half, thigh, front=front)  # straight back
    np.testing.assert_allclose(ahead, [[0.0, 0.0, 1.0]] * 2, atol=1e-9)      # the front decides
    standing = np.array([[0.0, -0.05, 0.15]] * 2)             # the foot well off the leg
    back = -front                                             # (the front cannot overrule it)
    np.testing.assert_array_equal(
        bend_direction(hip, knee, ankle, line, standing, thigh, front=back),
        bend_direction(hip, knee, ankle, line, standing, thigh))


def test_soft_extension_is_exact_up_to_its_start_and_never_reaches_the_length():
    from runtime.motion.leg_ik import soft_extension
    length, start = np.full(400, 0.8), np.full(400, 0.784)
    dist = np.linspace(0.5, 1.2, 400)
    soft = soft_extension(dist, length, start)
    inside = dist <= start
    np.testing.assert_array_equal(soft[inside], dist[inside])
    assert (soft[~inside] < length[~inside]).all() and (soft[~inside] <= dist[~inside]).all()
    assert (np.diff(soft) > 0).all()                                  # still follows the target
    slope = np.diff(soft) / np.diff(dist)
    assert slope.max() <= 1 + 1e-9 and slope[~inside[1:]].max() > 0.95  # no kink at the start


def test_a_target_passing_the_legs_reach_does_not_snap_the_knee_straight():
    """An ankle target moving straight down away from the hip, 1 cm a frame, through the
    leg's full length: without the soft stretch the shin turns faster and faster until it
    turns 9° in one frame and locks straight; with it, at most a third of that. A target
    on the generated ankle is still reached exactly."""
    from runtime.motion.foot_cleanup import _two_bone_ik
    frames = 25
    hip = np.tile([0.0, 0.9, 0.0], (frames, 1))
    knee = np.tile([0.0, 0.5, 0.08], (frames, 1))                    # generated: bent
    ankle = np.tile([0.0, 0.1, 0.0], (frames, 1))
    toes = np.tile([0.0, 0.0, 0.15], (frames, 1))
    thigh = np.linalg.norm(knee - hip, axis=-1)
    shin = np.linalg.norm(ankle - knee, axis=-1)
    length = (thigh + shin)[0]
    target = hip - np.linspace(length - 0.12, length + 0.12, frames)[:, None] * [0.0, 1.0, 0.0]

    def shin_turns(soft_reach, hold=None):
        new_knee, new_ankle = _two_bone_ik(hip, knee, ankle, target, toes, thigh, shin,
                                           soft_reach, hold)
        bone = (new_ankle - new_knee) / shin[:, None]
        return np.degrees(np.arccos(np.clip((bone[1:] * bone[:-1]).sum(-1), -1, 1)))

    assert shin_turns(1.0).max() > 8                                 # the snap this guards
    assert shin_turns(0.98).max() < 3.5
    # a planted foot (hold 1) is reached exactly wherever the leg reaches: no soft stretch
    np.testing.assert_allclose(shin_turns(0.98, np.ones(frames, bool)), shin_turns(1.0))
    _, on_own = _two_bone_ik(hip, knee, ankle, ankle, toes, thigh, shin, 0.5 + 1e-9)
    np.testing.assert_allclose(on_own, ankle, atol=1e-9)


def test_the_benchmark_prints_a_row_per_pelvis_drop_cap(monkeypatch, capsys):
    """``benchmarks/foot_cleanup.py --max-pelvis-drop 0.05,0.02`` cleans the same motions
    once per cap and says how far the pelvis came down; here on a stick figure whose
    nearly straight legs glide (real motions only: ``--prompts 0 --test-prompts 0``)."""
    from support import load_benchmark
    bench = load_benchmark("foot_cleanup")
    motion = extract_features(_standing(41, slide=0.03, knee=0.05))
    monkeypatch.setattr(bench, "real_motions", lambda limit: [("gliding stick figure", [motion])])
    monkeypatch.setattr("sys.argv", ["foot_cleanup.py", "--prompts", "0", "--test-prompts", "0",
                                     "--max-pelvis-drop", "0.05,0.02"])
    bench.main()
    rows = [line.split(" | ") for line in capsys.readouterr().out.splitlines()
            if line.startswith("| gliding stick figure")]
    assert [r[1] for r in rows] == ["off", "on, drop ≤ 5 cm", "on, drop ≤ 2 cm"]
    mean_drop = [float(r[-4]) for r in rows[1:]]                   # pelvis down cm (mean)
    largest = [float(r[-3]) for r in rows[1:]]
    assert mean_drop[0] > mean_drop[1] > 0 and largest[1] <= 2.0 < largest[0]


def test_heel_lifted_turns_the_foot_about_the_toe_only_where_the_leg_falls_short():
    """``leg_ik.heel_lifted``, shared by the clean-up and the rig's leg solve: an ankle
    out of the leg's reach moves onto the point at the foot's length from the toe that
    the leg reaches, nearest where it was (the heel rises towards the hip); a reachable
    ankle, or one whose toe is not planted, is left where it is."""
    from runtime.motion.leg_ik import heel_lifted
    hip = np.array([[0.0, 0.9, 0.0]] * 3)
    toe = np.array([[0.0, 0.0, 0.3]] * 3)
    ankle = toe - [0.0, -0.05, 0.15]                     # heel down, 15 cm behind the toe
    foot = np.linalg.norm(ankle - toe, axis=-1)
    reach = np.array([0.8, 0.99, 0.8])                   # short, long enough, short
    weight = np.array([1.0, 1.0, 0.0])                   # the third toe is not planted
    out = heel_lifted(ankle, toe, foot, hip, reach, weight)
    np.testing.assert_allclose(out[1:], ankle[1:])
    assert np.linalg.norm(ankle[0] - hip[0]) > 0.8
    assert np.linalg.norm(out[0] - hip[0]) == pytest.approx(0.8)
    assert np.linalg.norm(out[0] - toe[0]) == pytest.approx(foot[0])
    assert out[0, 1] > ankle[0, 1] + 0.02                # the heel lifted ...
    assert out[0, 2] < toe[0, 2] - 0.05                  # ... behind the toe, as it was


def test_heel_lifted_has_an_answer_on_the_hip_toe_line_and_for_a_long_leg():
    """The two cases with no circle to pick from: a target on the line from the toe to
    the hip (any side will do, at the foot's length), and a leg long enough to reach the
    whole sphere round the toe (a target off it, where the toe's weight eases: the
    target's own direction from the toe)."""
    from runtime.motion.leg_ik import heel_lifted
    hip = np.array([[0.0, 0.9, 0.0], [0.0, 0.9, 0.0]])
    toe = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.3]])
    target = np.array([[0.0, -0.15, 0.0], [0.0, -0.7, 0.0]])  # below the toe; far below
    out = heel_lifted(target, toe, 0.15, hip, np.array([0.8, 1.5]), np.array([1.0, 0.5]))
    assert np.linalg.norm(out[0] - toe[0]) == pytest.approx(0.15)
    assert np.linalg.norm(out[0] - hip[0]) <= 0.8 + 1e-9
    whole = toe[1] + 0.15 * (target[1] - toe[1]) / np.linalg.norm(target[1] - toe[1])
    np.testing.assert_allclose(out[1], target[1] + 0.5 * (whole - target[1]))


def test_heel_height_puts_a_standing_heel_at_the_toe_and_heel_kept_lifts_a_flat_one():
    """``leg_ik.heel_height``: a foot standing at ``STANDING_FOOT_PITCH`` has its heel at
    the toe's height; pitched 15° flatter about the toe the heel goes down by the toe-to-
    heel distance times sin 15°. ``heel_kept`` turns that foot back up about the toe just
    until its heel is at the lowest allowed, heading and length kept, and leaves a foot
    whose heel is above it alone."""
    from runtime.motion.leg_ik import heel_height, heel_kept, pitched
    from runtime.motion.skeleton import HEEL_BACK, STANDING_FOOT_PITCH
    up = np.array([0.0, 1.0, 0.0])
    standing = np.radians(STANDING_FOOT_PITCH)
    length = 0.14
    # toe to ankle: up and back (-z) at the standing pitch, then 15° flatter, then 10° steeper
    heading = np.array([0.3, 0.0, -1.0]) / np.hypot(0.3, 1.0)
    stand = length * (np.cos(standing) * heading + np.sin(standing) * up)[None]
    flat, steep = pitched(stand, up, np.radians(15.0)), pitched(stand, up, np.radians(-10.0))
    toe = np.array([0.02])
    assert heel_height(stand, toe)[0] == pytest.approx(0.02)
    back = length * np.cos(standing) + HEEL_BACK
    assert heel_height(flat, toe)[0] == pytest.approx(0.02 - back * np.sin(np.radians(15.0)))
    kept = heel_kept(np.concatenate([flat, steep]), np.array([0.02, 0.02]), np.array([0.01, 0.01]))
    assert heel_height(kept[:1], toe)[0] == pytest.approx(0.01)
    np.testing.assert_allclose(kept[1], steep[0])                        # left alone
    np.testing.assert_allclose(np.linalg.norm(kept, axis=-1), length)
    across = kept[0, [0, 2]] / np.linalg.norm(kept[0, [0, 2]])
    np.testing.assert_allclose(across, heading[[0, 2]])


def _flattening_foot(frames):
    """A figure standing still whose left foot, at first at the standing pitch, turns 20°
    flatter about its ankle over the ``frames`` (the toe comes up), the lowest foot joint
    on the floor."""
    from runtime.motion.leg_ik import pitch_of, pitched
    from runtime.motion.skeleton import STANDING_FOOT_PITCH
    joints = _standing(frames, slide=0.0)
    foot = joints[:, L_TOE] - joints[:, L_ANKLE]
    up = np.array([0.0, 1.0, 0.0])
    turn = np.radians(STANDING_FOOT_PITCH - np.linspace(0.0, 20.0, frames)) - pitch_of(foot, up)
    joints[:, L_TOE] = joints[:, L_ANKLE] + pitched(foot, up, turn)
    joints[..., 1] -= joints[:, [L_ANKLE, L_TOE, R_ANKLE, R_TOE], 1].min()
    return joints


def test_a_toe_pulled_onto_its_place_does_not_take_the_heel_through_the_floor():
    """A landing foot flattening about its ankle (the toe comes up 2-3 cm over the
    contact while the generated heel stays near the floor): holding the toe at its
    contact's one place pulls it down on the frames it was high, and with the foot's
    generated pitch kept the heel went through the floor (the built-in character's mesh
    dipped 3.8 cm at heel strikes, the cleaned joints' heels 6.9 cm on a brisk walk
    where the model's own went 0.5 cm). With ``keep_heels`` the foot turns up about the
    planted toe instead: no heel deeper than the generated one, the toe still held."""
    from runtime.motion.leg_ik import heel_height
    frames = 24
    joints = _flattening_foot(frames)
    channels = np.zeros((frames, 4))
    channels[:, 1] = 1                                                 # the left toe's contact

    def heel(j):
        return heel_height(j[:, L_ANKLE] - j[:, L_TOE], j[:, L_TOE, 1])
    generated = heel(joints)
    kept = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5))
    loose = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5, keep_heels=False))
    held = kept.planted[:, 1]
    assert held.sum() > 15 and np.array_equal(held, loose.planted[:, 1])
    assert np.ptp(joints[:, L_TOE, 1]) > 0.02                           # the toe came up ...
    assert np.ptp(kept.joints[held, L_TOE], axis=0).max() < 1e-6        # ... and is held
    floor = np.minimum(generated - joints[:, [L_ANKLE, L_TOE, R_ANKLE, R_TOE], 1].min(), 0.0)
    assert (heel(kept.joints) >= floor - 1e-6).all()                    # no deeper than made
    assert (heel(loose.joints) - floor).min() < -0.005                  # the heel went through
    assert bone_length_change(joints, kept.joints) < 1e-6


def _benchmark_rows(monkeypatch, capsys, name, motion, flags, column):
    """``benchmarks/foot_cleanup.py`` run on ``motion`` alone with ``flags``: each row's
    clean-up label and its figure in ``column``."""
    from support import load_benchmark
    bench = load_benchmark("foot_cleanup")
    monkeypatch.setattr(bench, "real_motions", lambda limit: [(name, [motion])])
    monkeypatch.setattr("sys.argv", ["foot_cleanup.py", "--prompts", "0", "--test-prompts", "0",
                                     *flags])
    bench.main()
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("| motions"))
    at = header.split(" | ").index(column)
    rows = [line.split(" | ") for line in out.splitlines() if line.startswith(f"| {name}")]
    return [r[1] for r in rows], [float(r[at]) for r in rows]


def test_the_benchmark_prints_a_row_with_and_without_kept_heels(monkeypatch, capsys):
    """``benchmarks/foot_cleanup.py --keep-heels off,on`` cleans the same motions both ways
    and says how deep the heels went (here the flattening foot above, whose toe the
    clean-up pulls down onto its place)."""
    labels, (off, loose, kept) = _benchmark_rows(
        monkeypatch, capsys, "flattening foot", extract_features(_flattening_foot(41)),
        ["--keep-heels", "off,on"], "heel below floor cm")
    assert labels == ["off", "on, drop ≤ 2 cm, heels not kept", "on, drop ≤ 2 cm"]
    assert loose > kept + 0.5 and kept <= off + 0.05


def test_the_benchmark_prints_a_row_with_and_without_the_stretch_limit(monkeypatch, capsys,
                                                                        reference):
    """``benchmarks/foot_cleanup.py --stretch-peak off,on`` cleans the same motions both
    ways: on the reference clip the limit takes the leg snaps the held toes made away."""
    labels, (raw, kept, limited) = _benchmark_rows(
        monkeypatch, capsys, "reference", reference[0], ["--stretch-peak", "off,on"],
        "leg snaps /s")
    assert labels == ["off", "on, drop ≤ 2 cm, stretch peaks kept", "on, drop ≤ 2 cm"]
    assert kept > raw and limited == 0.0


def test_a_foot_keeps_facing_forward_while_its_toe_swings_and_its_ankle_lands():
    """The toe and the ankle ease towards their own places on their own schedules: here the
    toe swings between two locks (frames 0-9 and 22-39) while the ankle's own lock starts
    at frame 16, further along the glide. The ankle went to its place while the toe, still
    on its swing from the first lock, lagged behind, and the foot faced backwards (a CMU
    in-between's turned back 129° in one frame as its toe landed). The foot now keeps the
    generated direction from the toe until the toe holds its place (eased in over the
    blend frames inside the hold), and a direction from two places that disagree with the
    generated foot counts for less."""
    frames = 40
    joints = _standing(frames, slide=0.02)
    channels = np.zeros((frames, 4))
    channels[:10, 1] = channels[22:, 1] = 1                          # the left toe's two locks
    channels[16:, 0] = 1                                               # the left ankle's
    result = clean_feet(joints, channels, FootCleanupConfig(max_drift=0.5))
    assert result.planted[:10, 1].all() and result.planted[22:, 1].all()

    def facing(j):
        foot = (j[:, L_TOE] - j[:, L_ANKLE])[:, [0, 2]]
        return foot / np.linalg.norm(foot, axis=-1, keepdims=True)
    cos = (facing(result.joints) * facing(joints)).sum(-1)
    assert cos.min() > np.cos(np.radians(60)), np.degrees(np.arccos(cos.min()))
    steps = np.linalg.norm(np.diff(result.joints[:, L_ANKLE], axis=0), axis=-1)
    assert steps.max() < 0.08                                          # no jump either
