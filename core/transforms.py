"""Rigid transforms as 4x4 homogeneous matrices (numpy or torch).

``T_a_from_b`` maps points in frame b to frame a: ``p_a = R p_b + t``.
Translations are in metres.
"""

from __future__ import annotations

from typing import Any

from core.array_ns import as_array, eye, namespace


def make_transform(rotation: Any, translation: Any):
    """rotation : (..., 3, 3), translation : (..., 3) metres  ->  (..., 4, 4)."""
    r = as_array(rotation)
    t = as_array(translation, like=r)
    xp = namespace(r, t)
    top = xp.concat([r, t[..., :, None]], axis=-1)
    bottom = xp.zeros_like(top[..., :1, :]) + eye(4, like=r)[3:, :]
    return xp.concat([top, bottom], axis=-2)


def invert_transform(transform: Any):
    """(..., 4, 4) rigid transform  ->  its inverse, using R^T (no general inverse)."""
    m = as_array(transform)
    xp = namespace(m)
    rt = xp.matrix_transpose(m[..., :3, :3])
    return make_transform(rt, -(rt @ m[..., :3, 3:])[..., 0])


def apply_transform(transform: Any, points: Any):
    """transform : (..., 4, 4), points : (..., N, 3) metres  ->  (..., N, 3)."""
    m = as_array(transform)
    p = as_array(points, like=m)
    xp = namespace(m, p)
    return p @ xp.matrix_transpose(m[..., :3, :3]) + m[..., None, :3, 3]
