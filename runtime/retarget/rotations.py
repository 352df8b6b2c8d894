"""Rotation helpers the retarget's modules share (numpy only, any leading shape)."""
from __future__ import annotations

import numpy as np

from ..motion.bone_directions import unit   # noqa: F401  (the retarget's modules take it here)


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) by ``angle`` (T,) about unit ``axis`` (T, 3) (Rodrigues)."""
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                  np.stack([-y, x, zero], -1)], -2)                           # (T, 3, 3)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) turning directions a (T, 3) onto b (T, 3) the shortest way.
    Opposite directions turn half a turn about an axis across ``a``; a zero vector gives
    the identity: always a rotation, never NaN."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    ua, ub = unit(a), unit(b)
    axis = np.cross(ua, ub)
    sin, cos = np.linalg.norm(axis, axis=-1), np.clip((ua * ub).sum(-1), -1.0, 1.0)
    angle = np.arctan2(sin, cos)
    # Across a: the component of the least-aligned world axis perpendicular to a.
    helper = np.eye(3)[np.argmin(np.abs(ua), axis=-1)]
    across = unit(helper - (helper * ua).sum(-1, keepdims=True) * ua)
    axis = np.where((sin > 1e-9)[..., None], unit(axis), across)
    angle = np.where((na > 1e-12) & (nb > 1e-12), angle, 0.0)
    return axis_angle(axis, angle)
