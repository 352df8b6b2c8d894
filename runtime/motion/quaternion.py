"""Unit quaternions (w, x, y, z), Hamilton product, on torch tensors of any batch shape.

One implementation serves both float64 dataset processing (numpy in, numpy out via
``torch.from_numpy``) and differentiable float32 recovery inside the model losses.
"""
from __future__ import annotations

import torch


def qinv(q: torch.Tensor) -> torch.Tensor:
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def qmul(q: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    q, r = torch.broadcast_tensors(q, r)
    w1, x1, y1, z1 = q.unbind(-1)
    w2, x2, y2, z2 = r.unbind(-1)
    return torch.stack((w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2), dim=-1)


def qrot(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by q (..., 4); the batch shapes broadcast."""
    shape = torch.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    q = q.expand(shape + (4,))
    v = v.expand(shape + (3,))
    qvec = q[..., 1:]
    uv = torch.linalg.cross(qvec, v, dim=-1)
    uuv = torch.linalg.cross(qvec, uv, dim=-1)
    return v + 2 * (q[..., :1] * uv + uuv)


def qbetween(v0: torch.Tensor, v1: torch.Tensor) -> torch.Tensor:
    """The shortest-arc rotation taking direction v0 to direction v1."""
    v0, v1 = torch.broadcast_tensors(v0, v1)
    axis = torch.linalg.cross(v0, v1, dim=-1)
    w = torch.sqrt((v0 ** 2).sum(-1, keepdim=True) * (v1 ** 2).sum(-1, keepdim=True))
    w = w + (v0 * v1).sum(-1, keepdim=True)
    q = torch.cat([w, axis], dim=-1)
    norm = q.norm(dim=-1, keepdim=True)
    # Antiparallel vectors leave q = 0: any half turn about an axis orthogonal to v0 works.
    degenerate = norm[..., 0] < 1e-9
    if degenerate.any():
        helper = torch.zeros_like(v0)
        helper[..., 0] = 1.0
        helper[(v0[..., 0].abs() > 0.9)] = v0.new_tensor([0.0, 1.0, 0.0])
        ortho = torch.linalg.cross(v0, helper, dim=-1)
        half_turn = torch.cat([torch.zeros_like(w), ortho / ortho.norm(dim=-1, keepdim=True)], -1)
        q = torch.where(degenerate[..., None], half_turn, q)
        norm = q.norm(dim=-1, keepdim=True)
    return q / norm


def qfix(q: torch.Tensor) -> torch.Tensor:
    """Choose q or -q per frame so consecutive quaternions (T, ..., 4) agree in sign."""
    dots = (q[1:] * q[:-1]).sum(-1)
    flips = (torch.cumsum((dots < 0).long(), dim=0) % 2).bool()
    out = q.clone()
    out[1:][flips] *= -1
    return out


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = q.unbind(-1)
    two_s = 2.0 / (q * q).sum(-1)
    m = torch.stack((1 - two_s * (y * y + z * z), two_s * (x * y - z * w), two_s * (x * z + y * w),
                     two_s * (x * y + z * w), 1 - two_s * (x * x + z * z), two_s * (y * z - x * w),
                     two_s * (x * z - y * w), two_s * (y * z + x * w), 1 - two_s * (x * x + y * y)),
                    dim=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) to unit quaternions with w >= 0 (Shepperd's method)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    candidates = torch.stack([
        torch.stack([1 + m00 + m11 + m22, m[..., 2, 1] - m[..., 1, 2],
                     m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        torch.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22,
                     m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1),
        torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1],
                     1 - m00 + m11 - m22, m[..., 2, 1] + m[..., 1, 2]], -1),
        torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                     m[..., 2, 1] + m[..., 1, 2], 1 - m00 - m11 + m22], -1),
    ], dim=-2)                                                   # (..., 4, 4)
    # The row whose pivot (its largest diagonal term) is largest is the stable one.
    pivots = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                          1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = pivots.argmax(-1)
    q = torch.gather(candidates, -2, best[..., None, None].expand(best.shape + (1, 4)))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_cont6d(q: torch.Tensor) -> torch.Tensor:
    """Zhou et al.'s continuous 6-D rotation: the first two matrix columns, HumanML3D order."""
    m = quaternion_to_matrix(q)
    return torch.cat([m[..., 0], m[..., 1]], dim=-1)


def cont6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    x = d6[..., 0:3] / d6[..., 0:3].norm(dim=-1, keepdim=True)
    z = torch.linalg.cross(x, d6[..., 3:6], dim=-1)
    z = z / z.norm(dim=-1, keepdim=True)
    y = torch.linalg.cross(z, x, dim=-1)
    return torch.stack([x, y, z], dim=-1)
