"""The one place python-fcl is used: exact planar collision checks of posed shapes.

Planar shapes become solids that meet exactly when their footprints do. No fcl object
leaves this module: callers pass shapes and poses as arrays and get booleans back.

- A convex shape is a solid prism of height 1 (z in [-0.5, 0.5]): a cylinder or a
  convex polyhedron, which FCL's GJK treats as solid.
- A non-convex polygon is a triangle mesh (``fcl.BVHModel``), and FCL tests meshes
  triangle by triangle, so a mesh is only its surface: a closed prism would miss one
  inside another. Its footprint is therefore a flat *sheet* (the polygon's
  triangulation) at height z0 plus the open *walls* over its boundary, z in [-1, 1].
  Against a solid convex prism the sheet meets the solid exactly when the footprints
  overlap. Against another such mesh (z0 = 0 for the first shape, 0.25 for the
  second, so no two triangles are coplanar): crossing boundaries meet wall to wall, and
  a footprint inside the other has its walls through the other's sheet.

Each shape's FCL geometry is built once and cached by shape identity (a weak reference:
it goes with the shape); every query gets a fresh ``CollisionResult``.
"""

from __future__ import annotations

import weakref

import fcl
import numpy as np
from numpy.typing import NDArray

from .shapes import Circle, Polygon, Shape, SimplePolygon

FloatArray = NDArray[np.float64]
_HEIGHT = 1.0
_WALL = 1.0  # the walls of a mesh span z in [-_WALL, _WALL], beyond every solid
_SHEETS = (0.0, 0.25)  # sheet heights of the first and second shape of a query
_CACHE: weakref.WeakKeyDictionary[Shape, dict[float, fcl.CollisionGeometry]] = (
    weakref.WeakKeyDictionary()
)


def _geometry(shape: Shape, sheet: float = 0.0) -> fcl.CollisionGeometry:
    """The FCL geometry of ``shape`` (cached); ``sheet`` is the sheet height of a mesh."""
    key = sheet if isinstance(shape, SimplePolygon) else 0.0
    try:
        return _CACHE[shape][key]
    except KeyError:
        pass
    geometry = _mesh(shape, sheet) if isinstance(shape, SimplePolygon) else _solid(shape)
    _CACHE.setdefault(shape, {})[key] = geometry
    return geometry


def _mesh(shape: SimplePolygon, sheet: float) -> fcl.BVHModel:
    """Sheet (the triangulation at z = ``sheet``) plus walls (two triangles per edge)."""
    v = shape.vertices
    k = v.shape[0]
    verts = np.vstack(
        [
            np.column_stack([v, np.full(k, sheet)]),
            np.column_stack([v, np.full(k, -_WALL)]),
            np.column_stack([v, np.full(k, _WALL)]),
        ]
    )
    i = np.arange(k)
    j = (i + 1) % k
    walls = np.concatenate(
        [np.column_stack([k + i, k + j, 2 * k + j]), np.column_stack([k + i, 2 * k + j, 2 * k + i])]
    )
    triangles = np.ascontiguousarray(np.concatenate([shape.triangles, walls]), dtype=np.int32)
    model = fcl.BVHModel()
    model.beginModel(verts.shape[0], triangles.shape[0])
    model.addSubModel(verts, triangles)
    model.endModel()
    return model


def _solid(shape: Circle | Polygon) -> fcl.CollisionGeometry:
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
    # libccd only within ~1e-6 m. A mesh is tested triangle by triangle against a
    # solid with the same GJK (tests/engine/test_nonconvex.py), and mesh against mesh
    # by triangle-triangle tests, with no GJK.
    if isinstance(shape_a, Circle) or isinstance(shape_b, Circle):
        return fcl.GJKSolverType.GST_LIBCCD
    return fcl.GJKSolverType.GST_INDEP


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
        default one is off by up to ~1% of the size for two polygons. A non-convex
        polygon is a triangle mesh (see the module docstring), built once per shape.
    """
    poses_a = np.asarray(poses_a, dtype=float)
    poses_b = np.asarray(poses_b, dtype=float)
    if poses_a.ndim != 2 or poses_a.shape[1] != 3 or poses_b.shape != poses_a.shape:
        raise ValueError(
            f"poses must both have shape (K, 3), got {poses_a.shape} and {poses_b.shape}"
        )
    obj_a = fcl.CollisionObject(_geometry(shape_a, _SHEETS[0]), fcl.Transform())
    obj_b = fcl.CollisionObject(_geometry(shape_b, _SHEETS[1]), fcl.Transform())
    request = fcl.CollisionRequest(gjk_solver_type=_solver(shape_a, shape_b))
    out = np.empty(poses_a.shape[0], dtype=bool)
    for k in range(poses_a.shape[0]):
        obj_a.setTransform(_transform(poses_a[k]))
        obj_b.setTransform(_transform(poses_b[k]))
        # A CollisionResult accumulates contacts across calls: one per query.
        out[k] = fcl.collide(obj_a, obj_b, request, fcl.CollisionResult()) > 0
    return out


__all__ = ["collide_posed"]
