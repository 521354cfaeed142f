"""Primvars (and normals) resolved onto triangle corners.

A UsdGeomPrimvar is a value array plus an interpolation that says what one
element belongs to: the whole gprim (constant), a face (uniform), a point
(vertex, varying) or a face-vertex (faceVarying); indexed primvars add one
more indirection.  `lightspeed.bake.scene.Primvar` folds all of that into a
value table and, per triangle corner, the table row that corner reads - the
same gather for every interpolation.  Normals follow the same path and are
then carried to world space per motion time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pxr import Gf, Usd, UsdGeom

from lightspeed.bake.scene import Primvar
from lightspeed.specialize.diagnostics import Diagnostics, InputError

from .mesh_topology import Triangulation, read_only

# Primvars every gprim may carry that are not shading inputs: the sync reads
# them into Mesh fields of their own.
NORMALS = "normals"


@dataclass(frozen=True)
class ElementCounts:
    """How many elements each interpolation expects on one gprim: the
    number of authored faces, points and face-vertices (UsdGeomMesh's
    GetFaceCount / points size / faceVertexIndices size)."""

    faces: int
    points: int
    face_vertices: int
    implicit: bool = False  # an implicit surface (Sphere, Cube...) has no points

    def expected(self, interpolation: str, element_size: int = 1) -> int | None:
        per = {
            "constant": 1,
            "uniform": self.faces,
            "vertex": self.points,
            "varying": self.points,
            "faceVarying": self.face_vertices,
        }.get(interpolation)
        return None if per is None else per * max(element_size, 1)


@dataclass(frozen=True)
class AuthoredNormals:
    """Normals authored on a gprim (``primvars:normals`` or ``normals``),
    still in object space: one value array per sample time."""

    attribute: str
    interpolation: str
    values: tuple[np.ndarray, ...]  # one (rows, 3) array per time
    indices: np.ndarray | None


def corner_rows(interpolation: str, topo: Triangulation) -> np.ndarray:
    """The element each triangle corner belongs to under ``interpolation``."""
    tris = topo.triangle_count
    if interpolation == "constant":
        return np.zeros((tris, 3), dtype=np.int64)
    if interpolation == "uniform":
        return np.repeat(topo.face_of_triangle[:, None], 3, axis=1)
    if interpolation in ("vertex", "varying"):
        return np.asarray(topo.triangles)
    if interpolation == "faceVarying":
        return np.asarray(topo.corner_face_vertex)
    raise ValueError(f"unknown interpolation {interpolation!r}")


def value_rows(value: Any) -> np.ndarray | None:
    """A USD value as a (rows, components) float array - one row per array
    element, or a single row for a scalar - or None when it is not numeric
    (strings, tokens, assets)."""
    if value is None:
        return None
    if not is_array_value(value):
        value = [value]
    if len(value) and isinstance(value[0], (Gf.Quatf, Gf.Quatd, Gf.Quath)):
        value = [(q.GetReal(), *q.GetImaginary()) for q in value]
    array = np.asarray(value)
    if array.dtype.kind not in "biuf":
        return None
    return array.reshape(array.shape[0], -1) if array.size else array.reshape(0, 1)


def is_array_value(value: Any) -> bool:
    """Whether a value USD returned is an array (a Vt array), as authored:
    an attribute's schema type does not say what a layer actually holds."""
    return type(value).__module__ == "pxr.Vt" or isinstance(value, (list, tuple))


def vec3_rows(value: Any) -> np.ndarray | None:
    """An authored array of 3-vectors (any point/vector/normal/color/float3
    type, float or double) as (N, 3) float64; None for any other value."""
    if value is None or not is_array_value(value):
        return None
    rows = value_rows(value)
    if rows is None or rows.dtype.kind != "f" or (rows.shape[0] and rows.shape[1] != 3):
        return None
    return rows.reshape(-1, 3).astype(np.float64)


def check_finite(values: np.ndarray, where: str) -> None:
    """Raise `InputError` naming ``where`` when ``values`` holds NaN or Inf."""
    if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
        bad = int(np.argmax(~np.isfinite(values).reshape(values.shape[0], -1).all(axis=1)))
        raise InputError(f"element {bad} is not finite (NaN or Inf)", where=where)


def resolve_corner_primvar(
    name: str,
    interpolation: str,
    type_name: str,
    values: np.ndarray,
    indices: np.ndarray | None,
    element_size: int,
    topo: Triangulation,
    counts: ElementCounts,
    where: str,
    diagnostics: Diagnostics,
) -> Primvar | None:
    """Build a corner-indexed `Primvar`, or warn (naming ``where``) and return
    None when the element count does not match the interpolation."""
    check_finite(values, where)
    element_size = max(int(element_size), 1)
    if element_size > 1:
        if values.shape[0] % element_size:
            diagnostics.warn(
                "primvar",
                where,
                f"{values.shape[0]} values is not a multiple of elementSize "
                f"{element_size}; skipped",
            )
            return None
        values = values.reshape(values.shape[0] // element_size, -1)
    elements = int(indices.shape[0]) if indices is not None else int(values.shape[0])

    if counts.implicit and interpolation != "constant":
        # Implicit surfaces have no authored faces or points; a single
        # uniform value is the only per-element data that still has meaning.
        if interpolation == "uniform" and elements == 1:
            interpolation = "constant"
        else:
            diagnostics.warn(
                "primvar",
                where,
                f"{interpolation} primvar with {elements} elements on an implicit surface "
                "has no per-element meaning; skipped",
            )
            return None

    expected = counts.expected(interpolation)
    if expected is None:
        diagnostics.warn("primvar", where, f"unknown interpolation {interpolation!r}; skipped")
        return None
    if elements != expected:
        diagnostics.warn(
            "primvar",
            where,
            f"{interpolation} primvar has {elements} elements, expected {expected}; skipped",
        )
        return None
    rows = corner_rows(interpolation, topo)
    if indices is not None:
        if indices.size and (indices.min() < 0 or indices.max() >= values.shape[0]):
            diagnostics.warn(
                "primvar",
                where,
                f"indices reach outside the {values.shape[0]} values; skipped",
            )
            return None
        rows = indices[rows] if rows.size else rows
    return Primvar(
        name=name,
        interpolation=interpolation,
        type_name=type_name,
        values=read_only(values.astype(np.float32)),
        corner_index=read_only(rows.astype(np.int64)),
    )


def sync_primvars(
    prim: Usd.Prim,
    topo: Triangulation,
    counts: ElementCounts,
    frame: float,
    diagnostics: Diagnostics,
) -> dict[str, Primvar]:
    """Every primvar with a value on ``prim``, inherited constant primvars
    included, keyed by name without the ``primvars:`` prefix.  Normals are
    left to `authored_normals` (they go to world space)."""
    result: dict[str, Primvar] = {}
    time = Usd.TimeCode(frame)
    for primvar in UsdGeom.PrimvarsAPI(prim).FindPrimvarsWithInheritance():
        name = str(primvar.GetPrimvarName())
        if name == NORMALS or not primvar.HasValue():
            continue
        # An inherited primvar's attribute lives on the ancestor that
        # authored it, so warnings name the attribute a user must fix.
        attr_path = str(primvar.GetAttr().GetPath())
        type_name = primvar.GetTypeName()
        values = value_rows(primvar.Get(time))
        if values is None:
            diagnostics.warn(
                "unsupported",
                attr_path,
                f"non-numeric primvar of type {type_name} is not supported; skipped",
            )
            continue
        indices = (
            np.asarray(primvar.GetIndices(time), dtype=np.int64) if primvar.IsIndexed() else None
        )
        resolved = resolve_corner_primvar(
            name,
            str(primvar.GetInterpolation()),
            str(type_name.scalarType),
            values,
            indices,
            primvar.GetElementSize(),
            topo,
            counts,
            attr_path,
            diagnostics,
        )
        if resolved is not None:
            result[name] = resolved
    return result


def authored_normals(
    prim: Usd.Prim, times: tuple[float, ...], diagnostics: Diagnostics
) -> AuthoredNormals | None:
    """Normals authored on a point-based gprim at each of ``times``.

    ``primvars:normals`` wins over the ``normals`` attribute, as in
    UsdGeomPointBased.  Returns None when neither has a value, or (with a
    warning) when the value is not an array of 3-vectors.
    """
    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar(NORMALS)
    if primvar and primvar.HasValue():
        attr = primvar.GetAttr()
        interpolation = str(primvar.GetInterpolation())
        indices = (
            np.asarray(primvar.GetIndices(Usd.TimeCode(times[0])), dtype=np.int64)
            if primvar.IsIndexed()
            else None
        )
    else:
        attr = prim.GetAttribute(NORMALS)
        if not attr or not attr.HasValue():
            return None
        interpolation = str(UsdGeom.PointBased(prim).GetNormalsInterpolation())
        indices = None
    samples = []
    for t in times:
        rows = vec3_rows(attr.Get(Usd.TimeCode(t)))
        if rows is None:
            diagnostics.warn(
                "primvar",
                str(attr.GetPath()),
                "normals must be an array of 3-vectors; ignored",
            )
            return None
        samples.append(rows)
    if any(s.shape != samples[0].shape for s in samples):
        # A changing normal count over the shutter: use the frame's normals.
        samples = samples[:1]
    return AuthoredNormals(str(attr.GetPath()), interpolation, tuple(samples), indices)


def normal_matrices(transforms: np.ndarray) -> np.ndarray:
    """Row-vector normal matrices, ``n_world ~ n_local @ inv(A).T`` for the
    upper 3x3 ``A`` of each (T, 4, 4) transform, up to a positive scale.

    Built from the cofactor matrix (rows a1 x a2, a2 x a0, a0 x a1, which is
    det(A) inv(A).T) times the sign of det(A): the same direction as the
    inverse transpose, but still defined when a scale of zero flattens the
    geometry (normals then point along the collapsed axis).
    """
    a = transforms[:, :3, :3]
    cofactor = np.stack(
        [np.cross(a[:, 1], a[:, 2]), np.cross(a[:, 2], a[:, 0]), np.cross(a[:, 0], a[:, 1])],
        axis=1,
    )
    sign = np.where(np.linalg.det(a) < 0, -1.0, 1.0)
    return cofactor * sign[:, None, None]


def _normalized(vectors: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)


def world_normals(
    normals: AuthoredNormals,
    transforms: np.ndarray,
    moving: bool,
    topo: Triangulation,
    counts: ElementCounts,
    diagnostics: Diagnostics,
) -> Primvar | None:
    """Authored normals carried to world space with the inverse transpose,
    renormalized; time-varying (T, rows, 3) when the mesh moves."""
    for values in normals.values:
        check_finite(values, normals.attribute)
    base = resolve_corner_primvar(
        NORMALS,
        normals.interpolation,
        "normal3f",
        normals.values[0],
        normals.indices,
        1,
        topo,
        counts,
        normals.attribute,
        diagnostics,
    )
    if base is None:
        return None
    times = transforms.shape[0] if moving else 1
    local = np.stack([normals.values[min(k, len(normals.values) - 1)] for k in range(times)])
    world = np.einsum("trj,tjk->trk", local, normal_matrices(transforms[:times]))
    world = _normalized(world)
    values = world if moving else world[0]
    return Primvar(
        name=NORMALS,
        interpolation=base.interpolation,
        type_name="normal3f",
        values=read_only(values.astype(np.float32)),
        corner_index=base.corner_index,
    )


def smooth_vertex_normals(world_points: np.ndarray, topo: Triangulation) -> Primvar:
    """Area-weighted vertex normals of triangles over world points (T, V, 3),
    the normals a subdivision surface's limit would approximate."""
    tris = topo.triangles
    slices = []
    vertex_count = world_points.shape[1]
    for points in world_points:
        p0, p1, p2 = (points[tris[:, k]] for k in range(3))
        face = np.cross(p1 - p0, p2 - p0)  # length = twice the area: the weight
        accum = np.zeros((vertex_count, 3))
        for k in range(3):
            for c in range(3):
                accum[:, c] += np.bincount(tris[:, k], weights=face[:, c], minlength=vertex_count)
        slices.append(_normalized(accum))
    values = np.stack(slices) if len(slices) > 1 else slices[0]
    return Primvar(
        name=NORMALS,
        interpolation="vertex",
        type_name="normal3f",
        values=read_only(values.astype(np.float32)),
        corner_index=read_only(np.asarray(tris, dtype=np.int64)),
    )
