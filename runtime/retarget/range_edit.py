"""Editing a frame range of a rig's own animation, the maths without Blender: which frames
the model sees, the rig's sampled joints as the model's features, and the joins of the new
curves into the kept keys at both ends. The add-on samples the rig (``amd_blender.rig``) and
writes the keys; everything between is here, so it is tested without bpy."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.features import extract_features, recover_joints
from ..motion.skeleton import (CONTACT_JOINTS, FOOT_JOINTS, FPS, HUMANML3D, LEFT_LEG, PELVIS,
                               RIGHT_LEG, UP_AXIS, to_humanml3d)
from .retarget import complete_joints, resample

# The two axes along the floor (HumanML3D's, y up).
ALONG_THE_FLOOR = [axis for axis in range(3) if axis != UP_AXIS]


@dataclass(frozen=True)
class RigWindow:
    """The rig's animation around an edited range, at the model's frame rate."""
    frames: np.ndarray       # (F,) scene frames read: the range and its context on each side
    features: np.ndarray     # (T, 263) of the rig's joints, T = model frames - 1
    start: int               # the range in feature frames, [start, end)
    end: int
    canonical: np.ndarray    # (T, 22, 3) joints recovered from ``features`` (canonical place)
    joints: np.ndarray       # (T, 22, 3) the rig's joints (world place), for the fit back
    kept_floor: float        # world height of the lowest mapped foot joint outside the range
                             # on the frames read (NaN: none), the edit's floor
    mapped: tuple[int, ...] = ()          # the HumanML3D joints the rig has bones for
    scene_heads: np.ndarray | None = None  # (F, K, 3) their bones' world heads on ``frames``
                                           # (Blender axes), K in ``mapped`` order


def window_frames(first: int, last: int, low: int, high: int, fps: float,
                  context_seconds: float, max_frames: int) -> np.ndarray:
    """Scene frames to read for regenerating ``first..last`` (inclusive): the range with up
    to ``context_seconds`` of kept animation on each side, inside the keyed ``low..high``.
    ValueError when that is longer than ``max_frames`` model frames (the model's window)."""
    margin = int(round(context_seconds * fps))
    frames = np.arange(max(low, first - margin), min(high, last + margin) + 1)
    if _model_frames(len(frames), fps) - 1 > max_frames:
        raise ValueError(f"The range with its context is {len(frames) / fps:.1f} s; edit at "
                         f"most about {max_frames / FPS - 2 * context_seconds:.0f} s at once")
    return frames


def _model_frames(scene_frames: int, fps: float) -> int:
    return int(round((scene_frames - 1) * FPS / fps)) + 1


def rig_window(heads: np.ndarray, joints: list[int], frames: np.ndarray, fps: float,
               first: int, last: int) -> RigWindow:
    """``heads`` (F, K, 3): world positions (Blender axes) of the bones standing for
    HumanML3D ``joints`` (K indices) on scene ``frames`` at ``fps``. Unmapped joints are
    completed from their neighbours; the range ``first..last`` becomes feature frames."""
    partial = np.full((len(frames), HUMANML3D.num_joints, 3), np.nan)
    partial[:, list(joints)] = to_humanml3d(heads)
    completed = complete_joints(partial)                                     # (F, 22, 3)
    at_model_rate = resample(completed, fps, FPS, _model_frames(len(frames), fps))
    features = extract_features(at_model_rate)                               # (T, 263)
    start = int(round((first - frames[0]) * FPS / fps))
    end = int(round((last + 1 - frames[0]) * FPS / fps))
    start, end = max(start, 1), min(max(end, start + 1), len(features) - 1)
    canonical = recover_joints(features.astype(np.float64))
    feet = [k for k, j in enumerate(joints) if j in FOOT_JOINTS]
    kept = (frames < first) | (frames > last)
    kept_floor = float(heads[kept][:, feet, 2].min()) if feet and kept.any() else float("nan")
    return RigWindow(frames, features, start, end, canonical, at_model_rate[:len(features)],
                     kept_floor, tuple(joints), np.asarray(heads, np.float64))


def _join_span(span: int, i0: int, i1: int) -> int:
    """The frames each border's join fades over inside the range ``i0..i1``: ``span``, at
    most half the range rounded up, at least one. Both fades of an odd-length range reach
    its middle frame (at half their weight each over 3 frames, a quarter over 5), which
    blends the two borders' offsets there (rounded down, a 3-frame range joined at both
    ends left its middle frame unmoved between two moved ones)."""
    return max(1, min(span, (i1 - i0 + 2) // 2))


def joined_frames(frames: int, i0: int, i1: int, span: int) -> np.ndarray:
    """(frames,) True on the range's frames a position join moves: ``_join_span`` frames
    inside each border that has a kept frame beyond it."""
    span, joined = _join_span(span, i0, i1), np.zeros(frames, bool)
    joined[i0:i0 + span] = i0 >= 1
    joined[i1 - span + 1:i1 + 1] |= i1 + 1 < frames
    return joined


def position_join(joints: np.ndarray, kept: np.ndarray, i0: int, i1: int,
                  span: int, *, with_rates: bool = False) -> np.ndarray:
    """Offsets (F, J, 3) that join the new joint positions ``joints`` (F, J, 3) of frames
    ``i0..i1`` (inclusive) to ``kept`` (F, J, 3, the same frames and space: the window's
    joints themselves, whose frames outside the range are the kept motion as the model
    reproduced it, before they are retargeted; or the rig's own bone heads against the
    retargeted ones, ``legs_joined_to_the_rig``) at both ends: at each
    border the new joints start where the kept ones, continued at their velocity, would
    be (never lower than the lower of the kept and the new joint; HumanML3D axes, y up),
    and the difference fades out (smoothstep) over ``span`` frames inside. Positions, not
    bone rotations: a foot that
    stands above the floor in both stays above it in every blend of the two, where the
    rotation joins alone (``join_borders``) swung feet up to 7 cm through a built-in walk's
    floor at in-betweens' ends (session 23); they then join what is left.

    ``with_rates``: the joints also leave the border at the kept ones' velocity (Bollo's
    inertialization, as ``join_borders`` does for rotations, but whole: the rotations'
    rate that would first grow the offset swung feet through the floor, while a position
    that swings past both curves is held above the lower of the kept joint and the new),
    so a foot the kept animation holds still starts still and speeds up over the join
    instead of in the border's frame."""
    offsets = np.zeros_like(joints, dtype=np.float64)
    if i1 < i0:
        return offsets
    span = _join_span(span, i0, i1)
    fade, lift = (c[:, None, None] for c in _fade_curves(span))               # (span, 1, 1)

    def continued(near: int, far: int, new: np.ndarray) -> np.ndarray:
        # Not lower than the lower of the kept and the new joint: a kept foot coming down
        # onto the floor is not continued through it.
        ahead = 2 * kept[near] - kept[far] if 0 <= far < len(kept) else kept[near].copy()
        ahead[:, UP_AXIS] = np.maximum(ahead[:, UP_AXIS], np.minimum(kept[near, :, UP_AXIS],
                                                                    new[:, UP_AXIS]))
        return ahead

    def join_at(near: int, far: int, border: int, inner: int, frames: slice, order: slice):
        offset = fade[order] * (continued(near, far, joints[border]) - joints[border])
        if with_rates and 0 <= far < len(kept) and inner != border:
            rate = (kept[near] - kept[far]) - (joints[inner] - joints[border])       # (J, 3)
            offset = offset + lift[order] * rate
            low = np.minimum(joints[frames, :, UP_AXIS], kept[near, :, UP_AXIS])  # (span, J)
            offset[..., UP_AXIS] = np.maximum(offset[..., UP_AXIS],
                                              low - joints[frames, :, UP_AXIS])
        offsets[frames] += offset
    if i0 >= 1:
        join_at(i0 - 1, i0 - 2, i0, min(i0 + 1, i1), slice(i0, i0 + span), slice(None))
    if i1 + 1 < len(kept):
        join_at(i1 + 1, i1 + 2, i1, max(i1 - 1, i0), slice(i1 - span + 1, i1 + 1),
                slice(None, None, -1))
        if i1 == i0 and i0 >= 1:
            # one frame between kept ones: halfway between both continuations, as
            # join_borders does (each join's whole offset on it went twice as far)
            offsets[i0] *= 0.5
    return offsets


def legs_joined_to_the_rig(window: RigWindow, landed: np.ndarray, dropped: np.ndarray,
                           joints: np.ndarray, reach: np.ndarray, planted: np.ndarray,
                           i0: int, i1: int, span: int):
    """A second retarget's ``joints``, ``reach`` and ``planted`` (``retarget``'s, on the
    window's scene frames; the range is ``i0..i1``) that join an in-between's hips and
    feet to the rig's own kept ones in position. ``landed`` (F, K, 3): the mapped bones'
    world heads (Blender axes, ``window.mapped`` order) as the first retarget posed them,
    its hips ``dropped`` (F,) world units lower (``Retargeted.hips_drop``; the second
    retarget drops them as far as its own legs need).

    ``position_join`` joins the new joints to the kept motion as the model reproduced it,
    up to 8 cm off the rig's own keys (a built-in walk's ankle, session 25); the rotation
    joins (``join_borders``) then closed that gap bone by bone, and a leg's blended
    rotations swung its toe 4 cm down, 3 cm under the kept floor, while the new feet
    rushed onto the kept places and stopped in the border's frame. Here the gap between
    the rig's kept heads and the first pass's, continued across each border at the kept
    joints' rate and faded over ``span`` frames inside (``position_join(with_rates=True)``
    on the rig's own bones, so a BVH rig whose joints stand elsewhere than HumanML3D's is
    compared with itself), moves the body with its hips and the feet with their own: the
    legs reach those ankles (planted 1) and aim the feet at those toes (a planted toe
    would set the ankle from the rig's stance pitch again, 5 cm lower on a CMU rig). So
    they start where and as fast as the kept feet go on, their places no lower than the
    kept floor (``retarget(kept_floor=...)``), and the rotation joins have little left to
    blend. A foot planted across a border (``_held_across``) stays on the kept place for
    as long as the new motion keeps it planted, and the join's offset fades over its next
    swing instead: over the join, the new motion's own feet stood 10-25 cm from the kept
    ones (the network's first frames put the feet down elsewhere) and the fade slid both
    planted toes that far in 7 frames on a built-in walk's in-between (QA, session 26);
    the held foot comes no further from its hip than the leg reaches
    (``_pulled_into_reach``). Unchanged without the hips and all four foot joints
    mapped."""
    mapped = list(window.mapped)
    if window.scene_heads is None or not {PELVIS, *CONTACT_JOINTS} <= set(mapped):
        return joints, reach, planted
    new = to_humanml3d(landed)                                                # (F, K, 3)
    new[:, mapped.index(PELVIS), UP_AXIS] += dropped        # where the first pass's hips were
    rig_heads = to_humanml3d(window.scene_heads)                              # (F, K, 3)
    offsets = position_join(new, rig_heads, i0, i1, span, with_rates=True)
    body = offsets[:, mapped.index(PELVIS)][:, None]                          # (F, 1, 3)
    joints, reach, planted = joints + body, reach + body, np.array(planted, np.float64)
    joined = joined_frames(len(joints), i0, i1, span)
    kept_contacts = _kept_contacts(window)                                    # (F, 4)
    for side, foot in enumerate((HUMANML3D.feet_left, HUMANML3D.feet_right)):
        columns = [2 * side, 2 * side + 1]       # planted's: l_ankle, l_toe, r_ankle, r_toe
        k_ankle, k_toe = (mapped.index(j) for j in foot)
        moved = offsets[:, [k_ankle, k_toe]].copy()                           # (F, 2, 3)
        # Along the floor, the held foot's offsets (ankle, toe) and how much of the join's
        # own is left (none while held, fading back in after). Past the join the legs
        # reach the model's own places (``reach``) moved by them, measured on the first
        # pass's heads (which stood on those places where it planted the foot); the
        # heights and planted flags there stay the first pass's (forcing the legs onto
        # the rig's ankle heads there put a CMU rig's ankle 6 cm under the floor).
        along_floor = np.zeros((len(joints), 2, 3))                           # (F, 2, 3)
        join_left = np.ones(len(joints))                                      # (F,)
        for hold, fade, near in _held_across(kept_contacts[:, columns].any(-1),
                                             planted[:, columns].max(-1), i0, i1, span):
            # the toe on its kept place, no further from the hip (as the first pass dropped
            # the hips: the second drops them as far as its own legs need) than the leg
            # reaches (``_pulled_into_reach``); the foot turns about it from the kept
            # foot's way to the new one's over the join, as the join turned it before
            held = rig_heads[near, k_toe] - new[hold, k_toe]                  # (n, 3)
            held[:, UP_AXIS] = 0.0
            held += _pulled_into_reach(mapped, rig_heads, new + body,
                                       new[hold, k_ankle] + held, hold, side)
            along_floor[hold] = held[:, None]
            turning = hold[:span]
            along_floor[turning, 0] += _turned_about_the_toe(
                rig_heads[near, k_ankle] - rig_heads[near, k_toe],
                new[turning, k_ankle] - new[turning, k_toe], span)
            weight = _fade_curves(len(fade) + 1)[0][1:]                       # (m,)
            along_floor[fade] = weight[:, None, None] * along_floor[hold[-1]]
            join_left[hold], join_left[fade] = 0.0, 1.0 - weight
        moved[..., ALONG_THE_FLOOR] *= join_left[:, None, None]
        moved += along_floor
        for k, (joint, head) in enumerate(zip(foot, (k_ankle, k_toe))):
            reach[joined, joint] = new[joined, head] + moved[joined, k]
            reach[~joined, joint] += along_floor[~joined, k]
        planted[joined, columns[0]], planted[joined, columns[1]] = 1.0, 0.0
    return joints, reach, planted


# Of a leg's thigh and shin, how much further a held ankle may be from its hip: past the
# join the held toe is what the leg reaches (``planted``), the heel lifting about it. On the
# suite's in-betweens, 2.5 % (the clean-up's ``max_pelvis_drop``, 2 cm of a 0.8-m leg)
# pulled a built-in walk's held toe 11 cm along the floor and 8 % 3.8 cm; without a limit a
# Bandai take's foot went 3.5 cm under its floor.
REACH_SLACK = 0.12


def _pulled_into_reach(mapped: list, rig_heads: np.ndarray, hips_at: np.ndarray,
                       ankles: np.ndarray, frames: np.ndarray, side: int) -> np.ndarray:
    """(n, 3): how far to move the held ``ankles`` (n, 3) of the leg on ``side`` (0 left,
    1 right) on ``frames`` along the floor toward its hip, as the second pass places it
    (``hips_at`` (F, K, 3), the mapped heads in ``mapped`` order), so the leg reaches them:
    the rig's thigh and shin (``rig_heads`` (F, K, 3); without a knee bone, the longest
    hip-to-ankle distance the window shows) and ``REACH_SLACK`` of that more. Held further
    off, a Bandai take's foot went 3.5 cm under its floor (the retarget drops the hips for
    a leg that falls short); pulled in, the foot follows the hips as little as they need.
    Nothing where the rig has no hip bone."""
    hip, knee, ankle = (LEFT_LEG, RIGHT_LEG)[side]
    if hip not in mapped:
        return np.zeros_like(ankles)
    k_hip, k_ankle = mapped.index(hip), mapped.index(ankle)
    if knee in mapped:
        from ..motion.foot_cleanup import leg_lengths
        _, thigh, shin = leg_lengths(*(rig_heads[:, mapped.index(j)] for j in (hip, knee, ankle)))
        leg = (thigh + shin).max()
    else:
        leg = np.linalg.norm(rig_heads[:, k_hip] - rig_heads[:, k_ankle], axis=-1).max()
    away = ankles - hips_at[frames, k_hip]                                    # (n, 3)
    height = away[:, UP_AXIS].copy()                                          # (n,)
    away[:, UP_AXIS] = 0.0                  # along the floor: the heights stay as they are
    flat = np.linalg.norm(away, axis=-1, keepdims=True)                      # (n, 1)
    limit = np.sqrt(np.maximum(((1.0 + REACH_SLACK) * leg) ** 2 - height ** 2,
                               0.0))[:, None]                                 # (n, 1)
    return away * (np.minimum(flat, limit) / np.maximum(flat, 1e-9) - 1.0)


def _turned_about_the_toe(kept_way: np.ndarray, new_ways: np.ndarray, span: int) -> np.ndarray:
    """(t, 3): what to add to a held ankle's offset along the floor on the first t frames
    of a hold (t <= ``span``) so the foot, held at its toe, points the kept foot's way
    (``kept_way`` (3,), toe to ankle) at the border and the new motion's (``new_ways``
    (t, 3)) after the join's fade (``_fade_curves``): on the kept toe plus the new foot's
    way, the heel jumped a few cm in the border's frame. The way turns, its length along
    the floor easing from the kept foot's to the new one's (blended straight, a 60° turn
    shortened the foot to 0.87)."""
    along = ALONG_THE_FLOOR
    fade = _fade_curves(span)[0][:len(new_ways), None]                        # (t, 1)
    kept, new = kept_way[along], new_ways[:, along]                           # (2,), (t, 2)
    blended = fade * kept + (1.0 - fade) * new                                # (t, 2)
    length = fade * np.linalg.norm(kept) + (1.0 - fade) * np.linalg.norm(new, axis=-1,
                                                                          keepdims=True)
    turned = np.zeros((len(new_ways), 3))                                     # (t, 3)
    turned[:, along] = (blended * length / np.maximum(np.linalg.norm(blended, axis=-1,
                                                                     keepdims=True), 1e-9)
                        - new)
    return turned


def _kept_contacts(window: RigWindow) -> np.ndarray:
    """(F, 4) bool: the rig's own contacts (``motion_contacts`` of the window's features, as
    the clean-up finds them) on the window's scene frames, each from its nearest model
    frame."""
    from ..motion.foot_cleanup import motion_contacts
    contacts = motion_contacts(window.features)                               # (T, 4)
    scene = len(window.frames)
    nearest = np.rint(np.arange(scene) * len(contacts) / max(scene - 1, 1)).astype(int)
    return contacts[np.clip(nearest, 0, len(contacts) - 1)]


def _held_across(kept: np.ndarray, planted: np.ndarray, i0: int, i1: int, span: int):
    """For one foot, each border of the range ``i0..i1`` across which it stays planted:
    (frames the foot holds the kept place, frames after them over which the offset fades,
    the kept frame next to the border). ``kept (F,)``: the rig's own contact of the foot;
    ``planted (F,)``: the new motion's eased planted weight. A foot holds where the kept
    frame next to the border has it in contact and the new motion plants it from the
    border on (its weight above 0 there, fully planted within ``span`` frames), until the
    new motion first lifts it (the weight drops from 1); the fade then takes the next
    ``span`` frames of the swing, or its frames before the foot is fully down again. A contact the new motion never lifts, or whose fade would
    reach the range's last ``span`` frames (the other border's join), is not held; nor is
    the end border's where it would overlap the start's."""
    found = []
    for near, border, step in ((i0 - 1, i0, 1), (i1 + 1, i1, -1)):
        if not 0 <= near < len(kept) or not kept[near] or planted[border] <= 0:
            continue
        inside = np.arange(border, i1 + 1) if step > 0 else np.arange(border, i0 - 1, -1)
        full = np.flatnonzero(planted[inside] >= 1.0 - 1e-6)
        if not len(full) or full[0] > span:
            continue
        lifted = np.flatnonzero(planted[inside[full[0]:]] < 1.0 - 1e-6)
        if not len(lifted) or full[0] + lifted[0] + span > len(inside) - span:
            continue
        end = full[0] + lifted[0]
        # the fade ends before the foot is fully down again (at least 2 frames): run on
        # into the next stance, it slid a toe 5.0, 3.6 and 1.4 cm after a short step
        # (QA, session 27)
        again = np.flatnonzero(planted[inside[end:end + span]] >= 1.0 - 1e-6)
        hold, fade = inside[:end], inside[end:end + (max(again[0], 2) if len(again) else span)]
        if found and np.intersect1d(np.r_[hold, fade], np.r_[found[0][0], found[0][1]]).size:
            continue       # a lift shorter than the fade: the start's hold is kept whole
        found.append((hold, fade, near))
    return found


def join_borders(window, first, last, quats, locs, border, span: int):
    """Inertialized joins (Bollo, GDC 2016): at each end of the range the new curves start
    where the kept animation, continued at its own velocity, would be, and the difference
    decays smoothly to nothing over ``span`` frames, with the rate at which the kept
    animation closes it where it does (a cubic Hermite curve; ``_no_overshoot``). The
    model keeps the frames outside the range, but nothing forces its first new frame to
    continue them; this does.

    ``quats`` (F, K, 4) and ``locs`` (F, K, 3) are the new channels on scene frames
    ``window``; ``border`` the kept channels ((quats (K, 4), locs (K, 3)) each) at
    first-2, first-1, last+1 and last+2."""
    (q_a, l_a), (q_b, l_b), (q_c, l_c), (q_d, l_d) = border      # first-2, first-1, last+1, last+2
    i0, i1 = int(np.searchsorted(window, first)), int(np.searchsorted(window, last))
    quats, locs = quats.copy(), locs.copy()
    # The kept keys' signs are the curve's own: turn each new block to their hemisphere so
    # no key pair straddles q and -q (interpolation through zero between them).
    flip = (quats[i0] * q_b).sum(-1) < 0                                     # (K,)
    quats[:, flip] *= -1
    q_a, q_c, q_d = (_same_hemisphere(q, r) for q, r in ((q_a, q_b), (q_c, quats[i1]),
                                                         (q_d, quats[i1])))
    start_q = _offset(_unit(2 * q_b - q_a), quats[i0])                        # (K, 3)
    end_q = _offset(_unit(2 * q_c - q_d), quats[i1])
    start_l, end_l = 2 * l_b - l_a - locs[i0], 2 * l_c - l_d - locs[i1]
    length = i1 - i0 + 1
    if length == 1:  # one frame between kept keys: halfway between both continuations
        quats[i0] = _turned(0.5 * (start_q + end_q), quats[i0])
        locs[i0] += 0.5 * (start_l + end_l)
    else:
        span = _join_span(span, i0, i1)
        start = _join_offsets(start_q, start_l, _rate_mismatch(
            (q_a, l_a), (q_b, l_b), quats[i0 + 1], locs[i0 + 1], start_q, start_l, span), span)
        end = _join_offsets(end_q, end_l, _rate_mismatch(
            (q_d, l_d), (q_c, l_c), quats[i1 - 1], locs[i1 - 1], end_q, end_l, span), span)
        quats[i0:i0 + span] = _turned(start[0], quats[i0:i0 + span])
        locs[i0:i0 + span] += start[1]
        quats[i1 - span + 1:i1 + 1] = _turned(end[0][::-1], quats[i1 - span + 1:i1 + 1])
        locs[i1 - span + 1:i1 + 1] += end[1][::-1]
    quats = _continuous(quats, q_b, np.arange(i0, len(quats)))
    return _meet_the_end_key(quats, border[2][0], i0, i1), locs    # the kept key's own sign


def _meet_the_end_key(quats: np.ndarray, end_key: np.ndarray, i0: int, i1: int) -> np.ndarray:
    """``quats`` (F, K, 4) chained from the start key's hemisphere, with each bone's last new
    key (``i1``) on the hemisphere of the kept key after it (``end_key`` (K, 4)) too.

    A bone whose new keys turn it a whole number of half turns more (or less) than the kept
    animation did between the borders (the spine spun about itself in a jump: session 15)
    ends a chain that starts on the start key's side on the far side of the end key's, and
    the curves jump by 2 at the end border. Its sign changes once, between the two new keys
    that already turn the most (the least visible place; it must change somewhere)."""
    wrong = (quats[i1] * end_key).sum(-1) < 0                                 # (K,)
    if i1 <= i0 or not wrong.any():
        return quats
    dots = np.abs((quats[i0 + 1:i1 + 1] * quats[i0:i1]).sum(-1))             # (i1 - i0, K)
    after = i0 + 1 + dots.argmin(0)                                           # (K,)
    for bone in np.flatnonzero(wrong):
        quats[after[bone]:i1 + 1, bone] *= -1
    return quats


def join_one_side(quats, locs, near, far, span: int, at_end: bool):
    """The in-between's inertialized join on one side only: the new block (T, K, 4/3)
    starts (``at_end``: ends) where the kept keys continued at their own velocity would
    be, and the difference fades out (smoothstep) over ``span`` frames. ``near`` is the
    kept key next to the border, ``far`` the one beyond it, each (quats (K, 4), locs)."""
    (q1, l1), (q2, l2) = near, far
    quats, locs = quats.copy(), locs.copy()
    i, inner = (-1, -2) if at_end else (0, 1)
    flip = (quats[i] * q1).sum(-1) < 0                                        # (K,)
    quats[:, flip] *= -1
    q2 = _same_hemisphere(q2, q1)
    dq, dl = _offset(_unit(2 * q1 - q2), quats[i]), 2 * l1 - l2 - locs[i]
    span = max(1, min(span, len(quats)))
    rates = (_rate_mismatch((q2, l2), (q1, l1), quats[inner], locs[inner], dq, dl, span)
             if len(quats) > 1 else (np.zeros_like(dq), np.zeros_like(dl)))
    offsets_q, offsets_l = _join_offsets(dq, dl, rates, span)               # (span, K, 3) each
    if at_end:
        quats[-span:] = _turned(offsets_q[::-1], quats[-span:])
        locs[-span:] += offsets_l[::-1]
    else:
        quats[:span] = _turned(offsets_q, quats[:span])
        locs[:span] += offsets_l
    frames = np.arange(len(quats))
    return _continuous(quats, q1, frames[::-1] if at_end else frames), locs


def _smoothstep(x: np.ndarray) -> np.ndarray:
    return x * x * (3 - 2 * x)


def _fade_curves(span: int) -> tuple[np.ndarray, np.ndarray]:
    """The join's two cubic Hermite weights (span,) on the frames from the border in:
    ``fade`` takes the offset from 1 at the border to 0 with no slope at either end, and
    ``lift`` a rate of 1 a frame at the border to 0 (value 0 at both ends)."""
    x = np.arange(span) / span
    return 1.0 - _smoothstep(x), span * x * (1 - x) ** 2


def _join_offsets(offset_q, offset_l, rates, span: int):
    """The offsets (span, K, 3) a join adds on the frames from the border in: the border's
    rotation-vector and location offsets (K, 3) faded out, plus the kept animation's
    ``rates`` (``_rate_mismatch``) fading in and out (``_fade_curves``)."""
    fade, lift = (c[:, None, None] for c in _fade_curves(span))               # (span, 1, 1)
    rate_q, rate_l = rates
    return fade * offset_q + lift * rate_q, fade * offset_l + lift * rate_l


# Rotation offsets a frame apart differ by more than this only where the short way round
# switched sides between them, not because the curves turn at such different rates.
_MAX_RATE_MISMATCH = np.pi / 2


def _rate_mismatch(beyond, kept, inner_q, inner_l, offset_q, offset_l, span: int):
    """How much faster (rotation vectors (K, 3) and locations (K, 3) a frame) the kept
    animation, continued across the border, moves than the new curves there: the offset
    one frame further in (``inner_q``/``inner_l``: the new key next to the border key)
    minus the offset at the border (``offset_q``/``offset_l``). ``kept`` is the kept key
    at the border, ``beyond`` the one past it (each (quats (K, 4), locs (K, 3)))."""
    (q_far, l_far), (q_near, l_near) = beyond, kept
    q_far = _same_hemisphere(q_far, q_near)
    rate_q = _offset(_unit(3 * q_near - 2 * q_far), inner_q) - offset_q
    rate_q[np.linalg.norm(rate_q, axis=-1) > _MAX_RATE_MISMATCH] = 0.0
    return (_no_overshoot(rate_q, offset_q, span),
            _no_overshoot(3 * l_near - 2 * l_far - inner_l - offset_l, offset_l, span))


def _no_overshoot(rate: np.ndarray, offset: np.ndarray, span: int) -> np.ndarray:
    """The part of ``rate`` (K, 3) along ``offset`` (K, 3) that takes the offset towards
    nothing without passing it, as Bollo's inertialization keeps it: between 0 and
    ``3 |offset| / span`` a frame (a cubic Hermite fade then never changes sign). A rate
    that would grow the offset first swung an in-between's shin 27° further from both
    curves and its foot 10 cm through the floor."""
    size = np.linalg.norm(offset, axis=-1, keepdims=True)                  # (K, 1)
    axis = offset / np.maximum(size, 1e-12)
    along = np.clip((rate * axis).sum(-1, keepdims=True), -3.0 * size / span, 0.0)
    return along * axis


# The joins fade a rotation offset, not a quaternion difference: a difference added to the
# new keys and renormalised turns through most of a large offset (a kept upper arm rolled
# 120° from the new one) in the one or two frames where the sum is shortest, a roll flip;
# the offset's rotation vector, scaled down by the fade, turns it evenly (at most the
# smoothstep's steepest slope, 1.5 / span, of the offset a frame).
def _offset(target: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Rotation vectors (K, 3) of the turns that take quaternions ``new`` to ``target``
    (both (K, 4), w first), the short way round."""
    import torch

    from ..motion.quaternion import qinv, qmul
    turn = qmul(torch.from_numpy(target), qinv(torch.from_numpy(new))).numpy()  # (K, 4)
    turn = np.where(turn[:, :1] < 0, -turn, turn)
    sine = np.linalg.norm(turn[:, 1:], axis=-1, keepdims=True)               # (K, 1)
    angle = 2 * np.arctan2(sine, turn[:, :1])
    return np.where(sine > 1e-12, turn[:, 1:] * angle / np.maximum(sine, 1e-12), 2 * turn[:, 1:])


def _turned(vectors: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """``quats`` (..., K, 4) turned by rotation vectors (..., K, 3), unit length."""
    import torch

    from ..motion.quaternion import qmul
    angle = np.linalg.norm(vectors, axis=-1, keepdims=True)                  # (..., K, 1)
    axis = vectors / np.maximum(angle, 1e-12)
    turn = np.concatenate([np.cos(angle / 2), axis * np.sin(angle / 2)], axis=-1)
    return _unit(qmul(torch.from_numpy(turn), torch.from_numpy(quats)).numpy())


def _continuous(quats: np.ndarray, reference: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``quats`` (F, K, 4) with each of ``frames`` (in that order) on the hemisphere of the
    one before it, the first on ``reference``'s (K, 4): a turned key may come out as -q,
    and key pairs that straddle q and -q interpolate through zero."""
    import torch

    from ..motion.quaternion import qfix
    chain = np.concatenate([reference[None], quats[frames]])                  # (1 + n, K, 4)
    quats[frames] = qfix(torch.from_numpy(chain))[1:].numpy()
    return quats


def _unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _same_hemisphere(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.where(((q * reference).sum(-1) < 0)[:, None], -q, q)
