"""Two-bone leg IK shared by the foot clean-up (on joint positions) and the rig retarget
(on the rig's own bones): which way a knee bends and how far a leg stretches (numpy only).

Both solve a hip-knee-ankle chain for a new ankle target, both turn a foot about its
planted toe where the leg falls short of the ankle's place (``heel_lifted``), and both
read and set a foot's pitch below the horizontal (``pitch_of``, ``pitched``). The knee's
bend is read from the leg as it is (its offset from its own hip-to-ankle line, pushed a
little towards the toes), then made square to the new line: read from the new line, a
target moved behind the knee put the knee on the line's other side, and the leg bent
backwards for a frame.
The push matters where a leg is (nearly) straight, because there the offset is a few
millimetres of noise and the knee would swing about the leg from frame to frame: a
Rigify shin turned 51-60° in one frame on heel strikes where the generated leg was
straight (the joints' shin turned 11-22°). Where the foot itself lies along the leg (a
toe-off's pointed foot) its direction square to the leg is noise too, and the push goes
towards the body's front instead (``facing``).
"""
from __future__ import annotations

import numpy as np

from .bone_directions import smoothstep, unit as _unit
from .skeleton import HEEL_BACK, STANDING_FOOT_PITCH

# Share of the thigh's length by which the knee is pushed towards the toes before its
# bend is read (2 cm on HumanML3D's 0.4-m thigh), so a straight leg bends forward, the
# same way on every frame.
KNEE_FORWARD_BIAS = 0.05
# Sine of the angle off the leg's line from which the foot's direction alone says which
# way the knee bends (30°); nearer the line the body's front takes over, all of it on
# the line. Pointed along a straight leg at a toe-off, the foot's few millimetres square
# to the line turned the push backwards: a Prepend's knee bent backwards for two frames
# and snapped forward (22.9 cm/frame² on the built-in character, session 24).
FOOT_HINT_TRUSTED = 0.5
# Share of thigh + shin past which a free leg stretches softly (``soft_extension``).
SOFT_REACH = 0.98


def _square_to(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The part of ``v (T, 3)`` square to the unit ``axis (T, 3)``."""
    return v - (v * axis).sum(-1, keepdims=True) * axis


def facing(left_hip: np.ndarray, right_hip: np.ndarray, up) -> np.ndarray:
    """(T, 3) unit directions the body faces, square to ``up`` (3,), from its hips (T, 3):
    where its knees bend. Right-handed axes (a mirrored space flips it)."""
    return _unit(np.cross(left_hip - right_hip, np.asarray(up, np.float64)))


def bend_direction(hip, knee, ankle, line, pole_hint, thigh, *,
                   keep_bent: bool = False, front=None) -> np.ndarray:
    """(T, 3) unit vectors square to the new hip-to-ankle ``line`` (unit, (T, 3)) towards
    which the knee of the leg ``hip``, ``knee``, ``ankle`` (T, 3) bends: its offset from
    its own hip-to-ankle line plus ``KNEE_FORWARD_BIAS`` of ``thigh (T,)`` towards
    ``pole_hint`` (the foot's direction, ankle to toe); towards the toes alone where that
    lies along the new line. ``front`` (T, 3; ``facing``): where the foot lies within 30°
    of the leg's line (``FOOT_HINT_TRUSTED``) the push turns towards it instead, easing
    (smoothstep), as the foot's direction square to the leg is noise there (None: the
    foot's alone).

    ``keep_bent``: the push fades out (smoothstep) as the offset grows to its size, so a
    knee bent further keeps its own bend exactly, as the retarget needs (a rig with the
    motion's proportions must come out as it went in). The clean-up, which solves only
    the frames it moves, keeps the whole push: faded there, its limb pops rose from
    0.041 to 0.042 a second on 128 held-out captions."""
    along = _unit(ankle - hip)
    bend = _square_to(knee - hip, along)                                       # (T, 3)
    push = KNEE_FORWARD_BIAS * np.asarray(thigh, np.float64)                   # (T,)
    if keep_bent:
        push = push * (1.0 - smoothstep(np.linalg.norm(bend, axis=-1) / push))
    aside = _square_to(pole_hint, along)
    hint = _unit(aside)
    if front is not None:
        off_line = np.linalg.norm(aside, axis=-1) / np.maximum(
            np.linalg.norm(pole_hint, axis=-1), 1e-12)
        trust = smoothstep(off_line / FOOT_HINT_TRUSTED)[:, None]
        ahead = _unit(_square_to(front, along))
        blend = trust * hint + (1.0 - trust) * ahead
        # (Half-trusted toes pointing exactly behind cancel the front: the front decides.)
        hint = np.where(np.linalg.norm(blend, axis=-1, keepdims=True) < 1e-6, ahead,
                        _unit(blend))
    bend = bend + push[:, None] * hint
    v = _square_to(bend, line)
    weak = np.linalg.norm(v, axis=-1) < 1e-6
    if weak.any():
        v[weak] = _square_to(hint if front is not None else pole_hint, line)[weak]
    return _unit(v)


def pitch_of(vectors: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Radians below the horizontal of ``up`` (unit; HumanML3D's y by default) of vectors
    (..., 3)."""
    up = np.asarray(up, np.float64)
    height = vectors @ up
    return np.arctan2(-height, np.linalg.norm(vectors - height[..., None] * up, axis=-1))


def pitched(vectors: np.ndarray, up: np.ndarray, radians) -> np.ndarray:
    """Vectors (..., 3) pitched ``radians`` (one, or one per vector) further below the
    horizontal of ``up`` (unit), their length and heading kept; within 89° of straight
    down or up. A vertical vector has no heading and stays."""
    flat = vectors - (vectors @ up)[..., None] * up
    across = np.linalg.norm(flat, axis=-1)
    length = np.linalg.norm(vectors, axis=-1)
    limit = np.radians(89.0)
    angle = np.clip(pitch_of(vectors, up) + radians, -limit, limit)
    heading = flat / np.maximum(across, 1e-12)[..., None]
    turned = length[..., None] * (np.cos(angle)[..., None] * heading
                                  - np.sin(angle)[..., None] * up)
    return np.where((across > 1e-9 * np.maximum(length, 1e-12))[..., None], turned, vectors)


def heel_height(toe_to_ankle, toe_height, up=(0.0, 1.0, 0.0)):
    """Heights (T,) of the heels of rigid feet whose toe joints are at ``toe_height`` (T,)
    and whose ankles are ``toe_to_ankle`` (T, 3) from them: in a standing foot (the ankle
    ``STANDING_FOOT_PITCH`` above the toe) the heel is ``HEEL_BACK`` behind the ankle at
    the toe's height, and it turns with the foot about the toe in the foot's own upright
    plane (the joints give no roll)."""
    standing = np.radians(STANDING_FOOT_PITCH)
    return toe_height + _toe_to_heel(toe_to_ankle) * np.sin(-pitch_of(toe_to_ankle, up)
                                                            - standing)


def _toe_to_heel(toe_to_ankle) -> np.ndarray:
    """(T,) how far the heel of a rigid foot lies from its toe: the ankle's reach back
    along a standing foot plus ``HEEL_BACK``."""
    length = np.linalg.norm(toe_to_ankle, axis=-1)
    return length * np.cos(np.radians(STANDING_FOOT_PITCH)) + HEEL_BACK


def heel_kept(toe_to_ankle, toe_height, lowest, up=(0.0, 1.0, 0.0)):
    """``toe_to_ankle`` (T, 3) turned up about the toe, heading kept, where its heel
    (``heel_height``) would be below ``lowest`` (T,): the flattest foot whose heel is at
    ``lowest``."""
    standing = np.radians(STANDING_FOOT_PITCH)
    back = np.maximum(_toe_to_heel(toe_to_ankle), 1e-9)
    least = standing + np.arcsin(np.clip((lowest - toe_height) / back, -1.0, 1.0))
    raise_by = np.maximum(least + pitch_of(toe_to_ankle, up), 0.0)  # elevation = -pitch
    return pitched(toe_to_ankle, np.asarray(up, np.float64), -raise_by)


def soft_extension(dist, length, start):
    """Hip-to-ankle distances (T,) a leg of ``length`` (T,) is given for targets ``dist``
    away: ``dist`` up to ``start`` (T,), then an exponential approach to ``length`` with
    slope 1 at ``start`` (the "soft IK" of game animation), so the ankle slows as the leg
    straightens instead of the knee snapping straight where the target passes its reach:
    near full stretch the knee angle a reach needs changes without bound per millimetre."""
    room = np.maximum(length - start, 1e-9)
    over = np.maximum(dist - start, 0.0)
    return np.where(dist > start, start + room * (1.0 - np.exp(-over / room)), dist)


def soft_start(hip, ankle, length, soft_reach: float = SOFT_REACH, hold=None) -> np.ndarray:
    """Where ``soft_extension`` starts for a leg whose ankle is now at ``ankle``: past
    ``soft_reach`` of its ``length`` or its own stretch, whichever is more (a target on
    the ankle is reached exactly), and at the full length where ``hold (T,)`` is True
    (a planted foot is reached exactly wherever the leg can reach it)."""
    own = np.linalg.norm(ankle - hip, axis=-1)
    start = np.minimum(np.maximum(soft_reach * length, own), length)
    return start if hold is None else np.where(hold, length, start)


def heel_lifted(ankle_target, toe_goal, foot, hip, reach, toe_weight):
    """Ankle targets (T, 3) turned about the toe's place towards ``hip`` where the leg
    (``reach`` (T,) or one length) falls short of them: the nearest point at the foot's
    length from the toe (``foot`` (T,) or one length) that the leg reaches, the heel
    lifting as at a toe-off, so the planted toe holds its place instead of being dragged
    along by a short leg. Weighted by ``toe_weight`` (T,): how much the toe's place
    counts, so the lift eases in and out with it. Where even the toe is out of reach the
    foot points at the hip (the toe then misses).

    (The clean-up passes the reach ``soft_start`` gives, past ``SOFT_REACH`` of the leg
    or its generated stretch, whichever is more, since session 23: at full reach a
    planted leg straightened for a frame between softly stretched ones. Starting at
    ``SOFT_REACH`` alone lifted the heels of legs the generated pose stands straight on,
    and gained nothing on the feet's acceleration: 11.64 m/s² either way on the
    benchmark's first 10 prompts, session 21.)"""
    far = (toe_weight > 0) & (np.linalg.norm(ankle_target - hip, axis=-1) > reach)
    if not far.any():
        return ankle_target
    foot, reach = np.broadcast_to(foot, far.shape), np.broadcast_to(reach, far.shape)
    toe, length, radius = toe_goal[far], foot[far], reach[far]
    axis = hip[far] - toe
    d = np.maximum(np.linalg.norm(axis, axis=-1), 1e-9)
    u = axis / d[:, None]
    target = ankle_target[far]
    # Where the ankle would go: the point of the circle of places at ``length`` from the
    # toe and ``radius`` from the hip nearest the target, the circle's plane square to u.
    along = np.clip((d ** 2 + length ** 2 - radius ** 2) / (2 * d), -length, length)
    aside = _square_to(target - toe, u)
    # (A target on the hip-toe line has no nearest side: any square direction will do.)
    flat = np.linalg.norm(aside, axis=-1) < 1e-9
    if flat.any():
        other = np.where(np.abs(u[flat, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        aside[flat] = _square_to(other, u[flat])
    lifted = toe + along[:, None] * u + np.sqrt(length ** 2 - along ** 2)[:, None] * _unit(aside)
    # A leg that reaches the whole sphere round the toe (a target off the sphere, where
    # the toe's weight eases) reaches the target's own direction from the toe.
    whole = d + length <= radius
    lifted[whole] = toe[whole] + length[whole, None] * _unit(target[whole] - toe[whole])
    out = ankle_target.copy()
    out[far] += toe_weight[far, None] * (lifted - target)
    return out
