"""Which way a motion's bones point, where the network shrank one (numpy only).

A rig's bones keep their lengths and take only the directions of the motion's bones, and
so does the BVH a motion is written as. A generated bone that comes out far shorter than
it is over the rest of the motion (the network put an elbow and its wrist 2.5 cm apart
for a frame) points wherever its two joints' noise puts it, and the rig turns the whole
forearm that way: the built-in character's flipped 139° in one frame of a Prepend ("a
person jumps", seed 1, session 24; the wrist jumped 52 cm). Over 20 prompts, 15 % of the
generated motions had a bone under half its median length on some frame, mostly the
forearms; none of 100 real test motions did.

``mended_directions`` gives such a bone, on those frames, the direction it has on the
frames around it where it has its length (interpolated along the great circle in time),
blended in by how short it is; its own (short) length is kept and everything below it
moves with it. A motion without a short bone comes back unchanged, bit for bit.
"""
from __future__ import annotations

import numpy as np

from .skeleton import HUMANML3D, Skeleton

# Shares of a bone's median length over the motion: below SHORT its direction is wholly
# its neighbouring frames', from LONG wholly its own (smoothstep between). Real takes stay
# above 0.9 (their bones are rigid); the generated forearm that flipped was at 0.1.
SHORT = 0.3
LONG = 0.8


def unit(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) scaled to length 1 (a zero vector stays zero): the motion layer's
    one home for it (the clean-up and the leg IK use it too)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def smoothstep(x: np.ndarray) -> np.ndarray:
    """``x`` clipped to [0, 1] and eased (3x² - 2x³): the motion layer's one ease curve."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def slerp_directions(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unit vectors (T, 3) ``w (T,)`` of the way from unit ``a`` to unit ``b`` along the
    great circle (``a`` where they are opposite: no circle to take)."""
    cos = np.clip((a * b).sum(-1), -1.0, 1.0)
    angle = np.arccos(cos)
    sin = np.sin(angle)
    ok = sin > 1e-6
    safe = np.where(ok, sin, 1.0)
    wa = np.where(ok, np.sin((1 - w) * angle) / safe, 1 - w)
    wb = np.where(ok, np.sin(w * angle) / safe, w)
    wb = np.where(cos < -1 + 1e-9, 0.0, wb)
    wa = np.where(cos < -1 + 1e-9, 1.0, wa)
    return unit(wa[:, None] * a + wb[:, None] * b)


def trusted_share(lengths: np.ndarray) -> np.ndarray:
    """(T,) how much a bone's direction is its own on each frame, from its lengths (T,):
    1 from ``LONG`` of its median length, 0 below ``SHORT``."""
    ratio = lengths / max(float(np.median(lengths)), 1e-12)
    return smoothstep((ratio - SHORT) / (LONG - SHORT))


def _from_neighbours(directions: np.ndarray, trusted: np.ndarray) -> np.ndarray:
    """Directions (T, 3): on each frame, the great-circle interpolation in time between
    the nearest wholly ``trusted`` frames (T, bool) before and after it (the one there is
    at an end; the frame's own where none is)."""
    frames = np.arange(len(directions))
    good = np.flatnonzero(trusted)
    if not len(good):
        return directions
    after = np.clip(np.searchsorted(good, frames), 0, len(good) - 1)
    before = np.clip(after - 1, 0, len(good) - 1)
    a, b = good[before], good[after]
    a = np.where(a > frames, b, a)        # nothing trusted before: the one after alone
    b = np.where(b < frames, a, b)        # nothing trusted after: the one before alone
    span = np.maximum(b - a, 1)
    w = np.clip((frames - a) / span, 0.0, 1.0)
    return slerp_directions(directions[a], directions[b], w)


def mended_directions(joints: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Joints (T, J, 3) whose bones shorter than ``LONG`` of their median length take the
    direction of the frames around them where they have it (``trusted_share`` of their
    own), their length kept, everything below them moved along. ``joints`` itself where
    no bone is short."""
    joints = np.asarray(joints)
    bones = joints[:, 1:] - joints[:, list(skeleton.parents[1:])]               # (T, J-1, 3)
    lengths = np.linalg.norm(bones, axis=-1)                                    # (T, J-1)
    shares = [trusted_share(lengths[:, b]) for b in range(bones.shape[1])]
    if all(share.min() >= 1.0 for share in shares):
        return joints
    shift = np.zeros(joints.shape, np.float64)                                  # (T, J, 3)
    for j in range(1, skeleton.num_joints):      # parents come first in HumanML3D's order
        bone, share = bones[:, j - 1].astype(np.float64), shares[j - 1]
        moved = np.zeros_like(bone)
        short = share < 1.0
        if short.any():
            own = unit(bone)
            around = _from_neighbours(own, ~short)[short]
            direction = slerp_directions(around, own[short], share[short])
            moved[short] = direction * lengths[short, j - 1, None] - bone[short]
        shift[:, j] = shift[:, skeleton.parents[j]] + moved
    return (joints + shift).astype(joints.dtype)
