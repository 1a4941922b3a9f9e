"""Rotation conversions, for numpy arrays and torch tensors alike.

Conventions (DESIGN.md):

- axis-angle ``(..., 3)``: unit axis times angle in radians (SMPL parameters);
- rotation matrices ``(..., 3, 3)``, acting on column vectors (``R @ v``);
- quaternions ``(..., 4)`` ordered **w x y z**, returned with ``w >= 0``;
- 6D ``(..., 6)``: the *forward* column (the rotated z axis, SMPL faces +z)
  followed by the *up* column (the rotated y axis); recovered by
  Gram-Schmidt, so any non-degenerate 6-vector maps to a rotation.

Every function accepts any leading batch shape and works with autograd:
small angles use series expansions instead of dividing by zero.
"""

from __future__ import annotations

from typing import Any

from array_api_compat import device

from core.array_ns import as_array, eye, namespace

_SMALL = 1e-6


def _skew(v, xp):
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = xp.zeros_like(x)
    rows = [o, -z, y, z, o, -x, -y, x, o]
    return xp.reshape(xp.stack(rows, axis=-1), (*v.shape[:-1], 3, 3))


def axis_angle_to_matrix(axis_angle: Any):
    """Rodrigues' formula.

    axis_angle : (..., 3) float, radians  ->  (..., 3, 3) rotation matrices.
    """
    aa = as_array(axis_angle)
    xp = namespace(aa)
    t2 = xp.sum(aa * aa, axis=-1)
    small = t2 < _SMALL
    safe_t2 = xp.where(small, xp.ones_like(t2), t2)
    theta = xp.sqrt(safe_t2)
    a = xp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, xp.sin(theta) / theta)
    b = xp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - xp.cos(theta)) / safe_t2)
    k = _skew(aa, xp)
    return eye(3, like=aa) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def quat_to_matrix(quat: Any):
    """quat : (..., 4) float, w x y z (normalised here)  ->  (..., 3, 3)."""
    q = as_array(quat)
    xp = namespace(q)
    q = q / xp.linalg.vector_norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]
    return xp.reshape(xp.stack(rows, axis=-1), (*q.shape[:-1], 3, 3))


def matrix_to_quat(matrix: Any):
    """Shepperd's method, branch-free.

    matrix : (..., 3, 3) rotation  ->  (..., 4) quaternion w x y z with w >= 0.
    """
    m = as_array(matrix)
    xp = namespace(m)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    sq = xp.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                   1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1)
    q_abs = xp.sqrt(xp.clip(sq, min=1e-12))
    # Candidate quaternions, each accurate where its own component is large.
    cands = xp.stack([
        xp.stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], axis=-1),
        xp.stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20], axis=-1),
        xp.stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21], axis=-1),
        xp.stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2], axis=-1),
    ], axis=-2)
    cands = cands / (2.0 * xp.clip(q_abs[..., None], min=0.1))
    best = xp.argmax(sq, axis=-1)
    onehot = xp.astype(best[..., None] == xp.arange(4, device=device(m)), m.dtype)
    q = xp.sum(cands * onehot[..., None], axis=-2)
    q = q / xp.linalg.vector_norm(q, axis=-1, keepdims=True)
    return q * xp.where(q[..., :1] < 0, -1.0, 1.0)


def axis_angle_to_quat(axis_angle: Any):
    """axis_angle : (..., 3) radians  ->  (..., 4) w x y z with w >= 0."""
    aa = as_array(axis_angle)
    xp = namespace(aa)
    t2 = xp.sum(aa * aa, axis=-1, keepdims=True)
    small = t2 < _SMALL
    theta = xp.sqrt(xp.where(small, xp.ones_like(t2), t2))
    half_sinc = xp.where(small, 0.5 - t2 / 48.0, xp.sin(theta / 2) / theta)
    w = xp.where(small, 1.0 - t2 / 8.0, xp.cos(theta / 2))
    q = xp.concat([w, aa * half_sinc], axis=-1)
    return q * xp.where(q[..., :1] < 0, -1.0, 1.0)


def quat_to_axis_angle(quat: Any):
    """quat : (..., 4) w x y z  ->  (..., 3) axis-angle with angle in [0, pi]."""
    q = as_array(quat)
    xp = namespace(q)
    q = q / xp.linalg.vector_norm(q, axis=-1, keepdims=True)
    q = q * xp.where(q[..., :1] < 0, -1.0, 1.0)
    w, v = q[..., :1], q[..., 1:]
    s2 = xp.sum(v * v, axis=-1, keepdims=True)
    small = s2 < _SMALL
    s = xp.sqrt(xp.where(small, xp.ones_like(s2), s2))
    angle = 2.0 * xp.atan2(s, w)
    safe_w = xp.where(small, w, xp.ones_like(w))
    ratio = xp.where(small, 2.0 / safe_w * (1.0 - s2 / (3.0 * safe_w * safe_w)), angle / s)
    return v * ratio


def matrix_to_axis_angle(matrix: Any):
    """matrix : (..., 3, 3)  ->  (..., 3) axis-angle (through the quaternion, stable near pi)."""
    return quat_to_axis_angle(matrix_to_quat(matrix))


def matrix_to_rot6d(matrix: Any):
    """matrix : (..., 3, 3)  ->  (..., 6): forward (z) column, then up (y) column."""
    m = as_array(matrix)
    xp = namespace(m)
    return xp.concat([m[..., :, 2], m[..., :, 1]], axis=-1)


def rot6d_to_matrix(rot6d: Any):
    """rot6d : (..., 6) forward then up  ->  (..., 3, 3), by Gram-Schmidt on forward first."""
    r = as_array(rot6d)
    xp = namespace(r)
    # norms and the cross product written out: the same numbers as ``vector_norm`` and
    # ``cross`` in numpy, at a third of their cost on the rollout's small arrays
    a, b = r[..., :3], r[..., 3:]
    f = a / xp.sqrt(xp.sum(a * a, axis=-1, keepdims=True))
    u = b - xp.sum(f * b, axis=-1, keepdims=True) * f
    u = u / xp.sqrt(xp.sum(u * u, axis=-1, keepdims=True))
    x = xp.stack([u[..., 1] * f[..., 2] - u[..., 2] * f[..., 1],
                  u[..., 2] * f[..., 0] - u[..., 0] * f[..., 2],
                  u[..., 0] * f[..., 1] - u[..., 1] * f[..., 0]], axis=-1)
    return xp.stack([x, u, f], axis=-1)


def quat_multiply(a: Any, b: Any):
    """Hamilton product ``a * b`` of (..., 4) w x y z quaternions (rotate by b, then a)."""
    a = as_array(a)
    b = as_array(b, like=a)
    xp = namespace(a, b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)
