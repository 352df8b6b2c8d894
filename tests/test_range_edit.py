"""The maths of editing a rig's frame range, without Blender (runtime.retarget.range_edit)."""
from __future__ import annotations

import numpy as np
import pytest

from runtime.motion.skeleton import (CONTACT_JOINTS, FPS, HUMANML3D, rest_offsets, to_blender,
                                     to_humanml3d)
from runtime.retarget.range_edit import (REACH_SLACK, _held_across, join_borders,
                                         legs_joined_to_the_rig, position_join, rig_window,
                                         window_frames)


def _standing() -> np.ndarray:
    """The template skeleton's rest pose, (22, 3) metres, Y-up, feet near y = 0."""
    offsets = rest_offsets(np.asarray(HUMANML3D.bone_lengths))
    joints = np.zeros((HUMANML3D.num_joints, 3))
    for j in range(1, HUMANML3D.num_joints):
        joints[j] = joints[HUMANML3D.parents[j]] + offsets[j]
    return joints - [0.0, joints[:, 1].min(), 0.0]


def test_the_window_is_the_range_with_context_inside_the_keys():
    frames = window_frames(100, 130, 1, 400, 30.0, 2.0, max_frames=200)
    assert (frames[0], frames[-1]) == (40, 190) and np.array_equal(np.diff(frames), np.ones(150))
    assert window_frames(100, 130, 90, 135, 30.0, 2.0, 200).tolist() == list(range(90, 136))


def test_the_cap_is_the_models_window_not_a_constant():
    # 178 frames at 30 fps with 2 s of context each side: 298 scene frames, 198 features at
    # 20 fps. A 200-frame model takes them; the add-on's old fixed cap (196) refused.
    longest = window_frames(300, 477, 1, 2000, 30.0, 2.0, max_frames=200)
    assert len(longest) == 298 and round((len(longest) - 1) * FPS / 30.0) == 198
    with pytest.raises(ValueError, match=r"is 9.9 s; edit at most about 6 s at once"):
        window_frames(300, 477, 1, 2000, 30.0, 2.0, max_frames=196)
    with pytest.raises(ValueError, match=r"with its context is"):
        window_frames(300, 500, 1, 2000, 30.0, 2.0, max_frames=200)


def test_the_rigs_joints_become_the_models_features_and_range():
    fps, frames = 30.0, np.arange(10, 71)                          # 2 s of scene frames
    walk = _standing()[None] + np.linspace(0, 1.4, len(frames))[:, None, None] * [0, 0, 1]
    heads = to_blender(walk)                                        # what Blender reports
    read = rig_window(heads, list(range(22)), frames, fps, first=25, last=54)
    assert read.features.shape == (40, 263)                        # 41 model frames - 1
    assert (read.start, read.end) == (10, 30)                      # frames 25..54 at 20 fps
    np.testing.assert_allclose(read.joints[:, 0, 2], np.linspace(0, 1.4, 41)[:40], atol=1e-9)
    # the features are HumanML3D's: recovered joints walk the same path in canonical place
    travelled = np.linalg.norm(read.canonical[-1, 0, [0, 2]] - read.canonical[0, 0, [0, 2]])
    assert travelled == pytest.approx(1.4 * 39 / 40, abs=2e-3)


def test_the_window_knows_the_kept_animations_lowest_foot():
    frames = np.arange(0, 30)
    pose = np.repeat(_standing()[None], len(frames), axis=0)
    heads = to_blender(pose)
    heads[12, 10, 2] -= 0.3                                        # inside the range: not kept
    heads[3, 11, 2] -= 0.2                                         # a kept toe 20 cm lower
    read = rig_window(heads, list(range(22)), frames, 20.0, 5, 20)
    assert read.kept_floor == pytest.approx(heads[3, 11, 2])
    no_feet = [j for j in range(22) if j not in (7, 8, 10, 11)]
    assert np.isnan(rig_window(heads[:, no_feet], no_feet, frames, 20.0, 5, 20).kept_floor)


def test_unmapped_joints_are_completed_from_their_neighbours():
    fps, frames = 20.0, np.arange(0, 30)
    pose = np.repeat(_standing()[None], len(frames), axis=0)
    mapped = [j for j in range(22) if j not in (3, 6, 13, 14)]     # no spine1/2, collars
    read = rig_window(to_blender(pose[:, mapped]), mapped, frames, fps, 5, 20)
    assert np.isfinite(read.features).all()
    np.testing.assert_allclose(read.joints[:, mapped], pose[:29, mapped], atol=1e-9)


def _border(q_before, q_after, l_before=0.0, l_after=0.0):
    k = len(q_before)
    loc = lambda v: np.full((k, 3), v)                              # noqa: E731
    return ((q_before, loc(l_before)), (q_before, loc(l_before)),
            (q_after, loc(l_after)), (q_after, loc(l_after)))


def test_joins_start_where_the_kept_animation_continues_and_fade_out():
    window = np.arange(0, 30)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (30, 2, 1))
    locs = np.zeros((30, 2, 3))
    # kept animation: still at location 0 before, 1 m after; the new curves sit at 0.5 m
    quats, joined = join_borders(window, 5, 24, identity, locs + 0.5,
                                 _border(identity[0], identity[0], 0.0, 1.0), span=6)
    assert joined[5] == pytest.approx(np.zeros((2, 3)))             # continues the kept 0
    assert joined[24] == pytest.approx(np.ones((2, 3)))             # lands on the kept 1
    assert joined[11:19] == pytest.approx(np.full((8, 2, 3), 0.5))  # untouched in between
    steps = np.diff(joined[5:12, 0, 0])
    assert (steps > 0).all() and steps[0] < steps[2]                # eases out, no jump
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0)


def test_joins_carry_the_kept_rate_towards_the_new_curves_but_never_past_them():
    """Bollo's inertialization: the offset at the border decays with its rate (the kept
    animation's speed, continued) where that takes it towards nothing, up to 3 |offset|
    / span a frame, so the fade never passes through zero; a rate that would first grow
    the offset is left out (it swung an in-between's shin 27° further from both curves
    and a built-in walk's foot 10 cm through the floor, session 23)."""
    window = np.arange(0, 40)
    span = 7
    new_l = np.full((40, 1, 3), 0.5)
    new_q = np.tile(_about_x(80.0), (40, 1, 1))                     # 40° past the kept 40

    def border(l_far, l_near, q_far, q_near):            # kept keys at frames 3, 4, 35, 36
        keys = ((q_far, l_far), (q_near, l_near), (q_near, l_near), (q_far, l_far))
        return tuple((np.array([_about_x(q)]), np.full((1, 3), l)) for q, l in keys)
    # towards: kept 0.0, 0.1 -> continues at 0.2, 0.3 (0.1 a frame towards the new 0.5)
    quats, locs = join_borders(window, 5, 34, new_q, new_l, border(0.0, 0.1, 20.0, 30.0),
                               span=span)
    path = np.concatenate([[0.0, 0.1], locs[5:35, 0, 0], [0.1, 0.0]])          # frames 3..36
    steps = np.diff(path)
    assert steps[:2] == pytest.approx([0.1, 0.1])        # continues the kept 0.1 a frame
    assert steps[2] > 0.8 * 0.1                          # and keeps most of it (dead stop: 0.02)
    assert (path[2:-2] <= 0.5 + 1e-12).all()             # never past the new curves
    assert steps[-3] < -0.8 * 0.1                        # the same into the end
    turns = np.array([2 * np.degrees(np.arccos(q[0])) for q in quats[5:35, 0]])
    assert turns[0] == pytest.approx(40.0, abs=0.2) and turns[1] - turns[0] > 8.0
    assert (turns <= 80.0 + 1e-6).all()
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0)
    # away: kept 0.4, 0.3 -> continues at 0.2 moving away from 0.5; no dip below 0.2
    _, locs = join_borders(window, 5, 34, new_q, new_l, border(0.4, 0.3, 40.0, 30.0),
                           span=span)
    assert locs[5, 0, 0] == pytest.approx(0.2)
    assert (np.diff(locs[5:5 + span, 0, 0]) >= -1e-12).all()     # straight back, no swing
    from runtime.retarget.range_edit import join_one_side
    _, one = join_one_side(new_q[5:20], new_l[5:20].copy(), (np.array([_about_x(30.0)]),
                           np.full((1, 3), 0.1)), (np.array([_about_x(20.0)]), np.full((1, 3), 0.0)),
                           span, at_end=False)
    assert one[0, 0, 0] == pytest.approx(0.2) and one[1, 0, 0] - one[0, 0, 0] > 0.08


def test_a_position_join_starts_where_the_kept_joints_continue_and_keeps_feet_up():
    """The new joints of frames 10..29 start where the rig's own, continued at their
    velocity, would be and fade to the new ones over the span, at both ends; nothing moves
    outside the range. A foot that both stand on or above the floor stays on or above it
    in the blend (rotation joins swung such feet 7 cm through it)."""
    frames, span = 40, 6
    t = np.arange(frames, dtype=np.float64)
    kept = np.zeros((frames, 2, 3))
    kept[:, 0, 2] = 0.1 * t                        # a joint travelling 0.1 a frame
    kept[:, 1, 1] = 0.05 + 0.04 * np.abs(np.sin(t / 3))   # a foot stepping, 5-9 cm up
    new = kept.copy()
    new[10:30, 0, 2] += 0.5                        # the new frames 0.5 ahead
    new[10:30, 1, 1] = 0.05                        # a foot flat on its floor
    joined = new + position_join(new, kept, 10, 29, span)
    np.testing.assert_array_equal(joined[:10], kept[:10])
    np.testing.assert_array_equal(joined[30:], kept[30:])
    assert joined[10, 0, 2] == pytest.approx(2 * kept[9, 0, 2] - kept[8, 0, 2])
    assert joined[29, 0, 2] == pytest.approx(2 * kept[30, 0, 2] - kept[31, 0, 2])
    np.testing.assert_allclose(joined[10 + span:30 - span], new[10 + span:30 - span])
    steps = np.diff(joined[8:13, 0, 2])
    assert (np.abs(steps - 0.1) < 0.1).all()       # no 0.5 jump into the range
    assert joined[:, 1, 1].min() >= 0.05 - 1e-12   # the feet never go below either floor


@pytest.mark.parametrize("length", [1, 2, 3])
def test_a_short_range_joined_at_both_ends_takes_a_shared_offset_whole(length):
    """New frames standing 0.5 beside a still kept motion, over 1-3 frames: every new
    frame comes back by the whole 0.5, none by twice that (a one-frame range took both
    joins' whole offsets) and none left out (a 3-frame range's middle frame stood 0.5
    off between two joined ones)."""
    frames, i0 = 20, 8
    i1 = i0 + length - 1
    kept = np.zeros((frames, 1, 3))
    new = kept.copy()
    new[i0:i1 + 1, 0, 0] = 0.5
    offsets = position_join(new, kept, i0, i1, 6)
    np.testing.assert_allclose(offsets[i0:i1 + 1, 0, 0], -0.5, atol=1e-12)
    assert not offsets[:i0].any() and not offsets[i1 + 1:].any()


def test_joins_turn_new_quaternions_to_the_kept_keys_hemisphere():
    window = np.arange(0, 20)
    q = np.array([0.9, 0.1, 0.3, 0.3]) / np.linalg.norm([0.9, 0.1, 0.3, 0.3])
    new = np.tile(q, (20, 1, 1))
    border = _border(np.array([q]), np.array([q]))
    same, _ = join_borders(window, 4, 15, new, np.zeros((20, 1, 3)), border, span=4)
    flipped, _ = join_borders(window, 4, 15, -new, np.zeros((20, 1, 3)), border, span=4)
    np.testing.assert_allclose(flipped, same, atol=1e-12)
    np.testing.assert_allclose(same, new, atol=1e-12)              # nothing to join


def _about_x(degrees: float) -> np.ndarray:
    half = np.radians(degrees) / 2
    return np.array([np.cos(half), np.sin(half), 0.0, 0.0])


def _step_degrees(quats: np.ndarray) -> np.ndarray:
    """Rotation between neighbouring keys (F-1,) of one bone's quaternions (F, 4)."""
    dots = np.abs((quats[1:] * quats[:-1]).sum(-1)).clip(0, 1)
    return np.degrees(2 * np.arccos(dots))


def test_a_large_offset_at_a_join_turns_evenly_not_in_one_flip():
    """A kept upper arm rolled 150° from the new keys (bandai's Edit Upper Body, session 13):
    the join turns it over the fade, at most the smoothstep's steepest slope of the offset a
    frame (1.5 / span · 150° = 32° at span 7), where a renormalised quaternion difference spun
    67° and 55° in two frames; it lands on the kept key's side of the sphere."""
    window = np.arange(0, 40)
    new = np.tile(_about_x(0.0), (40, 1, 1))
    kept = np.array([_about_x(150.0)])
    border = _border(np.array([_about_x(0.0)]), kept)
    quats, _ = join_borders(window, 5, 30, new, np.zeros((40, 1, 3)), border, span=7)
    steps = _step_degrees(quats[5:31, 0])
    assert steps.max() <= 150.0 * 1.5 / 7 + 0.5, steps.round(1)
    assert _step_degrees(np.stack([quats[30, 0], kept[0]]))[0] < 1e-6   # continues the kept key
    assert (quats[30, 0] * kept[0]).sum() > 0                           # same hemisphere
    from runtime.retarget.range_edit import join_one_side
    ends, _ = join_one_side(new[:10], np.zeros((10, 1, 3)), (kept, np.zeros((1, 3))),
                            (kept, np.zeros((1, 3))), span=7, at_end=True)
    assert _step_degrees(ends[:, 0]).max() <= 150.0 * 1.5 / 7 + 0.5
    assert (ends[-1, 0] * kept[0]).sum() > 0.9999


def test_a_bone_that_spins_a_whole_turn_inside_the_range_meets_both_kept_keys():
    """The new keys turn a bone 360° about itself between two kept keys at rest (a jump's
    spine, session 15): chained from the start key, the last new key would be -q of the end
    key and the curves jump by 2 there. Both borders now continue their kept keys'
    hemisphere; the one sign change sits where the new keys turn the most (a 40° step)."""
    window = np.arange(0, 30)
    angles = np.concatenate([np.linspace(0.0, 200.0, 14), np.linspace(240.0, 360.0, 16)])
    new = np.stack([_about_x(a) for a in angles])[:, None]                   # (30, 1, 4)
    rest = np.array([_about_x(0.0)])
    quats, _ = join_borders(window, 0, 29, new, np.zeros((30, 1, 3)), _border(rest, rest),
                            span=1)
    assert (quats[0, 0] * rest[0]).sum() > 0 and (quats[29, 0] * rest[0]).sum() > 0
    signs = np.sign((quats[1:, 0] * quats[:-1, 0]).sum(-1))
    assert (signs < 0).sum() == 1 and np.flatnonzero(signs < 0)[0] == 13    # the 40° step
    np.testing.assert_allclose(np.abs((quats[:, 0] * new[:, 0]).sum(-1)), 1.0, atol=1e-9)


def test_an_inbetweens_hips_and_feet_join_the_rigs_own_kept_ones():
    """``legs_joined_to_the_rig``: where the first retarget put the kept frames 4 cm off
    the rig's own keys (the model's reproduction of them), the second pass's feet start
    at the rig's kept feet continued across each border, the body moves with the hips'
    offset (not counting the first pass's hips drop), the legs reach those ankles and aim
    at those toes; elsewhere nothing changes."""
    frames, span = np.arange(40), 5
    walk = np.repeat(_standing()[None], len(frames), axis=0)
    walk[:, :, 2] += 0.05 * frames[:, None]                        # forward at 5 cm a frame
    rig = to_blender(walk)                                          # (F, 22, 3) the rig's heads
    read = rig_window(rig, list(range(22)), frames, 20.0, 10, 29)
    joints = to_humanml3d(rig + [0.0, 0.04, 0.0])                   # the first pass's, 4 cm off
    reach = joints.copy()
    landed = rig + [0.0, 0.04, 0.0]                                 # where it posed the rig,
    dropped = np.full(len(frames), 0.02)
    landed[:, 0, 2] -= dropped                                      # its hips 2 cm down
    planted = np.tile([0.2, 0.6, 0.3, 0.7], (len(frames), 1))      # l/r ankle, l/r toe columns
    i0, i1 = 10, 29
    j2, r2, p2 = legs_joined_to_the_rig(read, landed, dropped, joints, reach, planted,
                                        i0, i1, span)
    feet = list(CONTACT_JOINTS)
    kept = to_humanml3d(rig)
    np.testing.assert_allclose(r2[i0, feet], 2 * kept[i0 - 1, feet] - kept[i0 - 2, feet], atol=1e-9)
    np.testing.assert_allclose(r2[i1, feet], 2 * kept[i1 + 1, feet] - kept[i1 + 2, feet], atol=1e-9)
    # the hips where the rig's continue, the first pass's drop not counted as a gap (the
    # second retarget drops them as far as its own legs need)
    np.testing.assert_allclose(j2[i0, 0], 2 * kept[i0 - 1, 0] - kept[i0 - 2, 0], atol=1e-9)
    # the whole body moves with its hips (bone directions unchanged)
    np.testing.assert_allclose(j2[i0] - joints[i0], np.broadcast_to(j2[i0, 0] - joints[i0, 0], (22, 3)))
    # the legs reach the ankles (planted) and aim the feet at the toes (a planted toe would
    # set the ankle from the rig's stance pitch again); planted's columns are CONTACT_JOINTS'
    joined = np.r_[i0:i0 + span, i1 - span + 1:i1 + 1]
    np.testing.assert_array_equal(p2[joined], np.tile([1.0, 0.0, 1.0, 0.0], (len(joined), 1)))
    rest = np.setdiff1d(frames, joined)
    np.testing.assert_array_equal(p2[rest], planted[rest])
    np.testing.assert_array_equal(j2[rest], joints[rest])
    np.testing.assert_array_equal(r2[rest], reach[rest])
    # a range shorter than both joins: each fades over half of it, as position_join's do
    short = legs_joined_to_the_rig(read, landed, dropped, joints, reach, planted, 10, 15, span)[2]
    assert (short[10:16, [0, 2]] == 1).all() and (short[16:, [0, 2]] == planted[16:, [0, 2]]).all()
    # no hips or a foot joint missing on the rig: nothing to join by
    for missing in (0, 11):
        kept_joints = [j for j in range(22) if j != missing]
        partial = rig_window(rig[:, kept_joints], kept_joints, frames, 20.0, 10, 29)
        same = legs_joined_to_the_rig(partial, landed[:, kept_joints], dropped, joints, reach,
                                      planted, i0, i1, span)
        assert same[0] is joints and same[1] is reach and same[2] is planted


def test_a_foot_planted_across_a_border_holds_its_kept_place_until_the_new_motion_lifts_it():
    """``legs_joined_to_the_rig``: the rig stands still (both feet in contact on the kept
    frames); the new motion puts both feet down 15 cm ahead from the range's start and
    plants the right one on frames 10-21 (easing in over the first two). The right toe
    stays on its kept place while the new motion keeps it planted, and the offset fades
    over the next ``span`` frames of its swing; the left foot, never fully planted there,
    is joined as before (the fade slid a planted toe 10-25 cm in 7 frames on a built-in
    walk: QA, session 26). A held foot comes no further from its hip than the leg
    reaches; a contact that reaches the other border's join is joined as before."""
    frames, span, i0, i1 = np.arange(60), 5, 10, 49
    stand = np.repeat(_standing()[None], len(frames), axis=0)
    rig = to_blender(stand)                                                  # (F, 22, 3)
    read = rig_window(rig, list(range(22)), frames, 20.0, i0, i1)
    ahead = stand.copy()
    ahead[:, list(CONTACT_JOINTS), 2] += 0.15                  # the feet 15 cm ahead, not the hips
    joints, landed, dropped = ahead.copy(), to_blender(ahead), np.zeros(len(frames))
    planted = np.zeros((len(frames), 4))
    planted[i0:i0 + 12, 2:] = 1.0                                            # the right foot
    planted[i0, 2:], planted[i0 + 1, 2:] = 0.3, 0.8
    planted[i0:i0 + 12, :2] = 0.5                                            # the left: eased only
    _, reach, p2 = legs_joined_to_the_rig(read, landed, dropped, joints, joints.copy(),
                                          planted, i0, i1, span)
    toe = HUMANML3D.feet_right[1]
    kept_toe = stand[0, toe]
    np.testing.assert_allclose(reach[i0:i0 + 12, toe], np.broadcast_to(kept_toe, (12, 3)),
                               atol=1e-9)
    fade = reach[i0 + 12:i0 + 12 + span, toe, 2] - ahead[0, toe, 2]          # forward offset
    assert (np.diff(fade) > 0).all() and -0.15 < fade[0] < 0 and fade[-1] > -0.15 * 0.2
    np.testing.assert_allclose(reach[i0 + 12 + span:i1 - span, toe], ahead[0, toe][None]
                               .repeat(i1 - span - i0 - 12 - span, 0), atol=1e-9)
    # the legs reach the joined ankles and aim at the toes over the join; past it the
    # planted flags (and heights) stay the first pass's
    assert (p2[i0:i0 + span, 2] == 1).all() and (p2[i0:i0 + span, 3] == 0).all()
    np.testing.assert_array_equal(p2[i0 + span:i1 - span + 1], planted[i0 + span:i1 - span + 1])
    # the left foot: the join's fade from the kept place to the new one over span frames
    left = HUMANML3D.feet_left[1]
    np.testing.assert_allclose(reach[i0 + span:i1 - span, left], ahead[0, left][None]
                               .repeat(i1 - 2 * span - i0, 0), atol=1e-9)
    # the new right foot turned 30° about its toe: held, it turns about the kept toe from
    # the kept foot's way at the border to the new one's over the join (the ankle on the
    # kept toe plus the new foot's way jumped a heel a few cm in the border's frame)
    ankle, c, n = HUMANML3D.feet_right[0], np.cos(np.pi / 6), np.sin(np.pi / 6)
    turned = ahead.copy()
    way = stand[0, ankle] - stand[0, toe]
    turned[:, ankle] = turned[:, toe] + [c * way[0] + n * way[2], way[1], -n * way[0] + c * way[2]]
    r_turn = legs_joined_to_the_rig(read, to_blender(turned), dropped, turned, turned.copy(),
                                    planted, i0, i1, span)[1]
    floor = [0, 2]
    np.testing.assert_allclose(r_turn[i0, ankle, floor], stand[0, ankle, floor], atol=1e-9)
    np.testing.assert_allclose(r_turn[i0 + span, ankle, floor],
                               (kept_toe + turned[0, ankle] - turned[0, toe])[floor], atol=1e-9)
    np.testing.assert_allclose(r_turn[i0:i0 + 12, toe, floor],
                               np.broadcast_to(kept_toe[floor], (12, 2)), atol=1e-9)
    # the whole body 60 cm ahead: once the hips, faded onto the new ones, are further from
    # the kept place than the leg reaches, the held foot follows them only as far as that
    # takes (held further, the retarget dropped the hips for it, and the other foot went
    # under the floor); it fades onto the new one after the contact as before
    far = stand + [0.0, 0.0, 0.6]
    j_far, r_far, _ = legs_joined_to_the_rig(read, to_blender(far), dropped, far, far.copy(),
                                             planted, i0, i1, span)
    hip = 2
    leg = np.linalg.norm(stand[0, hip] - stand[0, 5]) + np.linalg.norm(stand[0, 5] - stand[0, ankle])
    hold = slice(i0, i0 + 12)
    reached = np.linalg.norm(r_far[hold, ankle] - to_humanml3d(to_blender(far))[hold, hip]
                             - (j_far[hold, 0] - far[hold, 0]), axis=-1)
    assert (reached <= (1 + REACH_SLACK) * leg + 1e-9).all()
    assert np.isclose(reached[-1], (1 + REACH_SLACK) * leg)      # pulled in by the end
    assert (r_far[hold, toe, 2] < far[0, toe, 2] - 0.1).all()    # still well behind the new
    np.testing.assert_allclose(r_far[i0 + 12 + span:i1 - span, toe], far[0, toe][None]
                               .repeat(i1 - 2 * span - i0 - 12, 0), atol=1e-9)
    # planted from border to border: neither kept place can be held, joined as before
    planted[:, 2:] = 1.0
    through = legs_joined_to_the_rig(read, landed, dropped, joints, joints.copy(), planted,
                                     i0, i1, span)[1]
    np.testing.assert_allclose(through[i0 + span:i1 - span + 1, toe],
                               ahead[0, toe][None].repeat(i1 - 2 * span - i0 + 1, 0), atol=1e-9)


def test_a_foot_is_held_at_the_end_border_too_and_never_by_both_borders_at_once():
    """``_held_across``: a contact into the end border holds from the border back to the
    new motion's lift, fading before it, the kept frame after the range its place; the
    kept frame not in contact holds nothing; a lift shorter than the fade between two
    held contacts keeps the start's only (the end's fade ran back over its hold), and
    the start's fade ends where the foot is fully down again."""
    kept, span, i0, i1 = np.ones(60, bool), 5, 10, 49
    planted = np.zeros(60)
    planted[38:50] = 1.0
    ((hold, fade, near),) = _held_across(kept, planted, i0, i1, span)
    assert hold.tolist() == list(range(49, 37, -1)) and fade.tolist() == [37, 36, 35, 34, 33]
    assert near == 50
    kept[50] = False
    assert _held_across(kept, planted, i0, i1, span) == []
    kept[50] = True
    planted[10:22], planted[25:50] = 1.0, 1.0                      # lifted on 22-24 only
    ((hold, fade, near),) = _held_across(kept, planted, i0, i1, span)
    assert near == 9 and hold.tolist() == list(range(10, 22))
    assert fade.tolist() == [22, 23, 24]        # over the swing only, not into the stance


def test_a_position_join_with_rates_leaves_the_border_at_the_kept_velocity():
    """``position_join(with_rates=True)``: a joint the kept animation holds still, which the
    new frames move at 10 cm a frame, starts still at each border and speeds up over the
    join (without rates it moves off at the new speed in the border's frame: the hitch at
    an in-between's end); it meets the new path at the span's end, and a foot the rate
    would pull down stays above the lower of the kept and the new joint."""
    frames, span, i0, i1 = 40, 8, 10, 29
    kept = np.zeros((frames, 2, 3))
    t = np.arange(frames, dtype=np.float64)
    kept[:, 1, 1] = 0.05 + 0.02 * np.maximum(i0 - t, 0)  # a foot coming down to 5 cm at i0
    new = kept.copy()
    new[i0:i1 + 1, 0, 2] = 0.1 * (t[i0:i1 + 1] - 19.5)    # moving through the range
    new[i0:i1 + 1, 1, 1] = 0.05                           # the new foot flat at 5 cm
    plain = new + position_join(new, kept, i0, i1, span)
    rated = new + position_join(new, kept, i0, i1, span, with_rates=True)
    for joined in (plain, rated):                         # both start where the kept continue
        assert joined[i0, 0, 2] == pytest.approx(0.0) and joined[i1, 0, 2] == pytest.approx(0.0)
    step = lambda joined, a, b: abs(joined[b, 0, 2] - joined[a, 0, 2])     # noqa: E731
    assert step(plain, i0, i0 + 1) > 0.05 and step(plain, i1 - 1, i1) > 0.05
    assert step(rated, i0, i0 + 1) < 0.03 and step(rated, i1 - 1, i1) < 0.03
    np.testing.assert_allclose(rated[i0 + span:i1 - span + 1], new[i0 + span:i1 - span + 1])
    # the kept foot's descent, continued, would take the new one under its 5 cm: held there
    assert rated[i0:i1 + 1, 1, 1].min() >= 0.05 - 1e-12
