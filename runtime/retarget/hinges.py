"""Elbows and knees as hinges: the twist of the upper arm and the thigh from the bend plane.

Positions give every bone its direction but not its twist about itself. For most bones
the retarget takes the twist closest to the parent's (``retarget._continuous_twist``).
An upper arm or a thigh can do better: its child bends about one axis fixed in the bone
(the hinge), so where the elbow or knee is bent, the plane of the three joints says
how the upper bone is turned. The lower bone then only bends, about that axis.

Without this, the forearm's turn is the shortest arc from the straight continuation of
the upper arm. Near a full bend (a jump's folded arms, 140-156 degrees) that arc flips
its twist by up to 140 degrees from one frame to the next. The continuity rule then
carries a twist of 100 degrees or more through the rest of the clip (an in-between's
last key landed on -q of the kept one). A hinge has no such flip: the bend angle
never reaches a half turn.

Where the joint is nearly straight or fully folded the plane is noise, and where it lies
outside the body's range of axial rotation it is the model bending the joint sideways: in
both the hinge's pull fades out (``twist_to_plane``) and the continuity rule has the twist
again. The pull turns the bone at most ``TWIST_RATE`` a frame, so the twist never snaps; the
lower bone bends about the upper bone's axis as it is and the shortest arc does the rest
(``bend_about_hinge``), so a lagging twist never flips the forearm or shin either.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.skeleton import HUMANML3D, LEFT_LEG, PELVIS, RIGHT_LEG
from .rotations import axis_angle, shortest_arc, unit as _unit

_ARMS = tuple(tuple(HUMANML3D.index(f"{side}_{n}") for n in ("shoulder", "elbow", "wrist"))
              for side in "lr")
CHEST = HUMANML3D.index("spine3")
# (upper joint, hinge joint, end joint, True for an elbow: it bends forward, a knee back)
CHAINS = tuple((*arm, True) for arm in _ARMS) + tuple((*leg, False) for leg in (LEFT_LEG, RIGHT_LEG))
# How far (degrees) the bend plane may turn the upper bone about itself from its neutral
# twist before the plane stops being trusted (full trust up to the first, none from the
# second): about the range of a thigh's and an upper arm's axial rotation. The neutral
# twist is the body's own: the anatomical hinge of a leg hanging straight down or an arm
# held out sideways, carried by the shortest arc to where the bone points (``twist_to_plane``),
# whatever the rig's rest pose. A generated knee that bends sideways (the model's error,
# 33 degrees in a jump) or backwards would otherwise spin the thigh a quarter or half turn;
# past these the shin bends off the hinge instead, as the positions say.
TWIST_RANGE = {True: (60.0, 100.0), False: (30.0, 60.0)}
# Bend angles (degrees) over which the bend plane takes over the twist. Below LOW the plane is
# noise. A 1-cm error on a 25-cm forearm moves the plane by about 2/sin(bend) degrees: 11 at
# 10 degrees, 5 at 25. A walk's elbows bend 15-30 degrees and its knees 5-60.
BEND_LOW, BEND_HIGH = 4.0, 12.0
# Near a full bend the plane is noise again (sin(bend) divides the error): trust fades out
# from the first to the second.
FOLD_LOW, FOLD_HIGH = 150.0, 170.0
# Most the bend plane turns an upper bone about itself per frame (radians, beyond what the
# continuity rule allows): 240 degrees a second at 24 fps, about as fast as an arm rolls.
# The model's elbow plane can turn half a turn in five frames (a jump's flailing arms);
# the upper arm follows without snapping and the forearm takes the rest (bend_about_hinge).
TWIST_RATE = np.radians(10.0)
# Where the lower bone points this close to the upper bone's hinge axis (cosine; the model
# bent the joint sideways while the upper bone's twist lags) the bend about the axis is
# not defined: bend_about_hinge hands it to the shortest arc, fading between the two.
ALONG_AXIS = (0.7, 0.95)
# A reference pose bent at least this much (an A-pose's soft elbows, a chosen frame of an
# imported take) names the hinge itself; a straighter one takes the anatomical axis.
REFERENCE_BEND = 5.0


@dataclass(frozen=True)
class Hinge:
    upper: int               # joint whose bone is the upper arm or thigh
    joint: int               # elbow or knee
    end: int                 # wrist or ankle
    axis: np.ndarray         # (3,) or per frame (T, 3): the hinge axis at the reference pose,
                             # armature space, unit
    elbow: bool
    # The body's neutral for the upper bone at the reference (armature space, unit): a
    # direction (down for a thigh, out sideways for an arm) and the hinge axis it has
    # there. None when the reference has no body frame.
    neutral_direction: np.ndarray | None = None
    neutral_axis: np.ndarray | None = None
    # The joint whose delta carries the neutral: the chest for an arm, the pelvis for a
    # leg (turned by Kabsch on several children, so no bone roll of a collar moves it).
    body: int = PELVIS


def bend_angles(upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """Degrees (T,) between the directions of the upper and lower bones (T, 3); 0 straight."""
    cos = np.clip((_unit(upper) * _unit(lower)).sum(-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def _body_frame(reference: dict[int, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """The body's left (left hip minus right, made square to up) and forward directions
    (3,) at the reference pose; forward = left × up (pelvis to head), as HumanML3D's
    +X × +Y = +Z. None when the joints are missing or degenerate."""
    if not {PELVIS, LEFT_LEG[0], RIGHT_LEG[0], HUMANML3D.index("head")} <= set(reference):
        return None
    left = reference[LEFT_LEG[0]] - reference[RIGHT_LEG[0]]
    up = reference[HUMANML3D.index("head")] - reference[PELVIS]
    forward = np.cross(left, up)
    if np.linalg.norm(forward) <= 1e-9 * max(np.linalg.norm(left) * np.linalg.norm(up), 1e-12):
        return None
    forward = _unit(forward)
    return _unit(np.cross(_unit(up), forward)), forward


def reference_axis(upper: np.ndarray, lower: np.ndarray, forward: np.ndarray | None,
                   elbow: bool) -> np.ndarray | None:
    """The hinge axis (3,) of bones pointing ``upper`` and ``lower`` (3,) at the reference:
    their own bend plane when they bend by REFERENCE_BEND degrees or more, else the
    anatomical one, about which an elbow's forearm bends forward and a knee's shin back
    (the body's ``forward``). Oriented so a bend turns ``upper`` about it towards
    ``lower`` (right-handed). None when neither is defined."""
    if bend_angles(upper, lower) >= REFERENCE_BEND:
        return _unit(np.cross(upper, lower))
    return None if forward is None else anatomical_axis(upper, forward, elbow)


def anatomical_axis(upper: np.ndarray, forward: np.ndarray, elbow: bool) -> np.ndarray | None:
    """The hinge axis (3,) of a bone pointing ``upper`` (3,) about which an elbow's forearm
    bends towards the body's ``forward`` and a knee's shin away from it; None along it."""
    axis = np.cross(upper, forward if elbow else -forward)
    return _unit(axis) if np.linalg.norm(axis) > 1e-6 * np.linalg.norm(upper) else None


def guide_axes(upper_delta: np.ndarray, lower_delta: np.ndarray, upper: np.ndarray,
               lower: np.ndarray, fallback: np.ndarray | None) -> np.ndarray | None:
    """The hinge axis (T, 3) at the reference pose that an animation itself uses on each
    frame: the deltas (T, 3, 3) of its upper and lower bones point them along
    ``upper``/``lower`` (reference directions (3,)); where the joint is bent, their bend
    plane taken back through the upper bone's delta is the axis in the bone, so a bone
    that stays where the animation has it keeps its twist exactly. Where the joint is
    straight, the animation's mean axis over its bent frames (``bend_weight``), or
    ``fallback`` (3,) when it never bends clearly or turns its plane over."""
    up, low = upper_delta @ upper, lower_delta @ lower                          # (T, 3)
    weight = bend_weight(bend_angles(up, low))                                  # (T,)
    local = np.einsum("tji,tj->ti", upper_delta, _unit(np.cross(up, low)))     # (T, 3)
    mean = (weight[:, None] * local).sum(0)
    if weight.sum() >= 1.0 and np.linalg.norm(mean) >= 0.5 * weight.sum():
        fallback = mean
    if fallback is None:
        return None
    d = _unit(upper)
    fallback = _unit(fallback - (fallback @ d) * d)
    return _unit(weight[:, None] * local + (1 - weight[:, None]) * fallback)


def hinges(reference_joints: dict[int, np.ndarray], children: dict[int, list[int]],
           guides: dict[int, tuple[np.ndarray, np.ndarray]] | None = None) -> list[Hinge]:
    """The chains of ``CHAINS`` a rig can bend as hinges: all three joints mapped, the
    upper and hinge joints each directed by the next one alone (``children``).
    ``reference_joints``: joint -> reference head (3,) in armature space. ``guides``:
    upper joint -> (upper delta, hinge delta) (T, 3, 3) each of an animation the rig has
    (an edit's kept keys), whose own hinge axis is kept (``guide_axis``)."""
    frame = _body_frame(reference_joints)
    forward = None if frame is None else frame[1]
    out = []
    for upper, joint, end, elbow in CHAINS:
        if children.get(upper) != [joint] or children.get(joint) != [end]:
            continue
        a = reference_joints[joint] - reference_joints[upper]
        b = reference_joints[end] - reference_joints[joint]
        axis = reference_axis(a, b, forward, elbow)
        if guides and upper in guides:
            axis = guide_axes(*guides[upper], a, b, axis)
        if axis is None:
            continue
        neutral = neutral_axis = None
        if frame is not None:
            left, _ = frame
            neutral = (left if upper == _ARMS[0][0] else -left) if elbow else np.cross(left, forward)
            neutral_axis = anatomical_axis(neutral, forward, elbow)
        out.append(Hinge(upper, joint, end, axis, elbow, neutral, neutral_axis,
                         CHEST if elbow else PELVIS))
    return out


def _fade(x: np.ndarray, low: float, high: float) -> np.ndarray:
    """1 up to ``low``, 0 from ``high`` on, a smoothstep between."""
    x = np.clip((x - low) / (high - low), 0.0, 1.0)
    return 1.0 - x * x * (3 - 2 * x)


def bend_weight(bend: np.ndarray) -> np.ndarray:
    """How much (T,) the bend plane sets the upper bone's twist: 0 at BEND_LOW degrees or
    less and FOLD_HIGH or more, 1 from BEND_HIGH to FOLD_LOW, smoothsteps between."""
    bend = np.asarray(bend, np.float64)
    return (1.0 - _fade(bend, BEND_LOW, BEND_HIGH)) * _fade(bend, FOLD_LOW, FOLD_HIGH)


def carried(deltas: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """A hinge ``axis`` ((3,) or (T, 3)) turned by ``deltas`` (T, 3, 3): (T, 3)."""
    return np.einsum("tij,tj->ti", deltas, np.broadcast_to(axis, deltas.shape[:-1]))


def twist_to_plane(swing: np.ndarray, hinge: Hinge, upper: np.ndarray, lower: np.ndarray,
                   body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The turn (T,) about the upper bone, after ``swing`` (T, 3, 3, which points the
    bone along ``upper`` (T, 3)), that puts the reference hinge axis on the bend plane's
    normal of ``upper`` and ``lower`` (T, 3), and how much (T,) it is to be taken: the
    plane's trust (``bend_weight``), fading out where the plane is past ``TWIST_RANGE``
    from the body's neutral, which ``body``, the delta (T, 3, 3) of ``hinge.body``,
    carries."""
    d = _unit(upper)
    normal = _unit(np.cross(upper, lower))                                     # (T, 3)
    angle = _signed_angles(carried(swing, hinge.axis), normal, d)             # (T,)
    weight = bend_weight(bend_angles(upper, lower))
    if hinge.neutral_direction is not None:
        arc = shortest_arc(body @ hinge.neutral_direction, d)                  # (T, 3, 3)
        neutral = carried(arc @ body, hinge.neutral_axis)
        off = np.degrees(np.abs(_signed_angles(neutral, normal, d)))
        weight = weight * _fade(off, *TWIST_RANGE[hinge.elbow])
    return angle, weight


def _signed_angles(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angles (T,) turning a (T, 3) towards b (T, 3) about ``axis`` (T, 3), both seen in
    the plane across the axis."""
    return np.arctan2((np.cross(a, b) * axis).sum(-1), (a * b).sum(-1)
                      - (a * axis).sum(-1) * (b * axis).sum(-1))


def bend_about_hinge(base: np.ndarray, axis: np.ndarray, upper: np.ndarray,
                     predicted: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """``base`` (T, 3, 3), which points the lower bone along ``predicted`` (T, 3), turned
    about the upper bone's hinge ``axis`` (T, 3, as the upper bone carries it now) by the
    change of bend from ``predicted`` to ``lower`` (T, 3), each measured from ``upper``
    (T, 3) in the plane across the axis. What is left between the turned bone and
    ``lower`` is off the hinge (the upper bone's twist lags the plane, or the model bent
    the joint sideways) and is small, so the shortest arc that follows cannot flip."""
    axis = _unit(axis)
    turn = _signed_angles(upper, lower, axis) - _signed_angles(upper, predicted, axis)
    # A bone along the axis has no bend about it (the angle jumps as it passes): the turn
    # fades out there and the shortest arc, a quarter turn at most then, does it all.
    along = np.maximum(np.abs((_unit(lower) * axis).sum(-1)), np.abs((_unit(predicted) * axis).sum(-1)))
    turn = turn * _fade(along, *ALONG_AXIS)
    return axis_angle(axis, turn) @ base
