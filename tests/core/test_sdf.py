"""The distance field's culling bound against its own trilinear queries."""

import numpy as np
import pytest
import trimesh

from core.mesh import ObjectMesh
from core.sdf import build_distance_field


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    path = tmp_path_factory.mktemp("sdf") / "capsule.ply"
    trimesh.creation.capsule(height=0.2, radius=0.06, count=[16, 16]).export(path)
    return build_distance_field(ObjectMesh.load(path), voxel=0.01)


def _points(field, n, rng):
    """Points in, near and beyond the grid (up to 10 cm outside its box)."""
    lo, hi = field.bounds
    return rng.uniform(lo - 0.1, hi + 0.1, size=(n, 3))


def test_lower_bound_holds_everywhere_within_reach(field):
    """query(x) >= lower_bound(p) - |x - p| for x around p, inside and outside the
    object and beyond the grid; and the bound is close (not vacuous)."""
    rng = np.random.default_rng(0)
    p = _points(field, 4000, rng)
    b = field.lower_bound(p)
    lo, hi = field.bounds
    for reach in (0.0, 0.004, 0.02, 0.08):
        d = rng.normal(size=(p.shape[0], 3))
        d *= reach * rng.uniform(0, 1, (p.shape[0], 1)) / np.linalg.norm(d, axis=1,
                                                                          keepdims=True)
        x = np.clip(p + d, lo, hi)                       # the bound speaks of grid points x
        assert np.all(field.query(x) >= b - np.linalg.norm(x - p, axis=1) - 1e-9), reach
    inside = np.all((p > lo) & (p < hi), axis=1)
    slack = field.query(p[inside]) - b[inside]
    assert np.all(slack >= -1e-9)
    assert np.median(slack) < 1.5 * field.voxel           # half a diagonal plus an offset
    assert (field.query(p) < 0).sum() > 50                # some points inside the object


def test_compiled_bound_is_the_same(field):
    """The collision kernel's scalar bound and trilinear read equal the field's own."""
    from benchmark import collision_kernel as ck

    rng = np.random.default_rng(1)
    p = _points(field, 500, rng)
    sdf = np.require(field.sdf, np.float32, ["C", "W"])
    origin = np.asarray(field.origin, np.float64)
    lb = [ck._lower_bound(sdf, origin, field.voxel, *q) for q in p]
    val = [ck._trilinear(sdf, origin, field.voxel, *q) for q in p]
    np.testing.assert_allclose(lb, field.lower_bound(p), atol=1e-7)
    np.testing.assert_allclose(val, field.query(p), atol=1e-7)
