"""The one place python-fcl is used: exact planar collision checks of posed shapes.

Planar shapes become prisms of equal height, so two prisms collide exactly when
their footprints do. No fcl object leaves this module: callers pass shapes and
poses as arrays and get booleans back.
"""

from __future__ import annotations

import fcl
import numpy as np
from numpy.typing import NDArray

from .shapes import Circle, Polygon, Shape

FloatArray = NDArray[np.float64]
_HEIGHT = 1.0


def _geometry(shape: Shape) -> fcl.CollisionGeometry:
    if isinstance(shape, Circle):
        return fcl.Cylinder(shape.radius, _HEIGHT)
    v = shape.vertices
    k = v.shape[0]
    z = np.full((k, 1), 0.5 * _HEIGHT)
    verts = np.vstack([np.hstack([v, -z]), np.hstack([v, z])])
    # Bottom face clockwise seen from above (outward normal -z), top counter-clockwise.
    faces = [k, *range(k - 1, -1, -1), k, *range(k, 2 * k)]
    for i in range(k):
        j = (i + 1) % k
        faces += [4, i, j, k + j, k + i]
    return fcl.Convex(verts, k + 2, np.asarray(faces, dtype=np.int32))


def _transform(pose: FloatArray) -> fcl.Transform:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return fcl.Transform(rotation, np.array([pose[0], pose[1], 0.0]))


def _solver(shape_a: Shape, shape_b: Shape) -> fcl.GJKSolverType:
    # Measured against exact signed separations (tests/engine/test_geometry.py): between
    # two convex prisms the default libccd solver reports overlaps up to ~1% of their
    # size apart (6 mm seen), FCL's own GJK only within its 1e-6 m tolerance; with a
    # cylinder involved FCL's own GJK misses overlaps up to ~3e-5 of the size deep,
    # libccd only within ~1e-6 m.
    if isinstance(shape_a, Polygon) and isinstance(shape_b, Polygon):
        return fcl.GJKSolverType.GST_INDEP
    return fcl.GJKSolverType.GST_LIBCCD


def collide_posed(
    shape_a: Shape, poses_a: FloatArray, shape_b: Shape, poses_b: FloatArray
) -> NDArray[np.bool_]:
    """Whether ``shape_a`` at each of ``poses_a`` overlaps ``shape_b`` at ``poses_b``.

    Parameters
    ----------
    shape_a, shape_b : Shape
        Body-frame shapes.
    poses_a, poses_b : array (K, 3)
        Poses (x, y, heading) in m, m, rad; row k of each is one query.

    Returns
    -------
    array (K,) of bool
        FCL's verdict per query, the reference of the exact vectorized tests
        (:func:`geometry.sampled_collisions_fcl`). Within ~1e-6 m of contact it may
        go either way (it reports overlaps; the vectorized tests count contact as
        collision). The GJK solver is chosen per shape pair (see ``_solver``): the
        default one is off by up to ~1% of the size for two polygons.
    """
    poses_a = np.asarray(poses_a, dtype=float)
    poses_b = np.asarray(poses_b, dtype=float)
    if poses_a.ndim != 2 or poses_a.shape[1] != 3 or poses_b.shape != poses_a.shape:
        raise ValueError(
            f"poses must both have shape (K, 3), got {poses_a.shape} and {poses_b.shape}"
        )
    obj_a = fcl.CollisionObject(_geometry(shape_a), fcl.Transform())
    obj_b = fcl.CollisionObject(_geometry(shape_b), fcl.Transform())
    request = fcl.CollisionRequest(gjk_solver_type=_solver(shape_a, shape_b))
    out = np.empty(poses_a.shape[0], dtype=bool)
    for k in range(poses_a.shape[0]):
        obj_a.setTransform(_transform(poses_a[k]))
        obj_b.setTransform(_transform(poses_b[k]))
        # A CollisionResult accumulates contacts across calls: one per query.
        out[k] = fcl.collide(obj_a, obj_b, request, fcl.CollisionResult()) > 0
    return out


__all__ = ["collide_posed"]
