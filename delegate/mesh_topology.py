"""Triangulation of UsdGeomMesh polygon topology.

Hydra's `HdMeshUtil::ComputeTriangleIndices` fans every face; this module does
the same for convex faces but ear-clips concave ones, so an L-shaped or arrow
face renders as authored instead of spilling triangles outside its outline.
Everything downstream keeps two maps per triangle corner: the point it reads
(``triangles``) and the authored face-vertex it came from
(``corner_face_vertex``), so faceVarying primvars stay exact.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lightspeed.specialize.diagnostics import InputError

# A turn of |sin| below this (relative to the two edge lengths) counts as
# straight: collinear vertices keep a face convex.
_CONVEXITY_TOLERANCE = 1e-9
# A triangle whose height is below this fraction of its longest edge is
# treated as having zero area (repeated or collinear points).
_ZERO_AREA_TOLERANCE = 1e-7


@dataclass(frozen=True)
class Triangulation:
    """The triangles of one polygonal mesh, with the maps primvars need.

    This is the triangle form of a USD mesh's ``faceVertexCounts`` /
    ``faceVertexIndices`` topology.  ``triangles`` (T, 3) index points;
    ``corner_face_vertex`` (T, 3) index the authored face-vertex list (the row
    a faceVarying primvar reads); ``face_of_triangle`` (T,) names the authored
    face (the row a uniform primvar reads).  The counts say what was dropped.
    """

    triangles: np.ndarray
    corner_face_vertex: np.ndarray
    face_of_triangle: np.ndarray
    face_count: int
    face_vertex_count: int
    holes_removed: int = 0
    invalid_hole_indices: int = 0
    degenerate_faces: int = 0
    zero_area_triangles: int = 0
    concave_faces: int = 0
    ear_clip_fallbacks: int = 0

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    def rewound(self) -> Triangulation:
        """The same triangles with the opposite winding (corners 1 and 2
        swapped), used for leftHanded meshes and mirroring transforms."""
        order = [0, 2, 1]
        return replace(
            self,
            triangles=read_only(self.triangles[:, order]),
            corner_face_vertex=read_only(self.corner_face_vertex[:, order]),
        )

    def subset(self, triangle_mask: np.ndarray) -> Triangulation:
        """Only the triangles selected by ``triangle_mask`` (GeomSubset parts)."""
        return replace(
            self,
            triangles=read_only(self.triangles[triangle_mask]),
            corner_face_vertex=read_only(self.corner_face_vertex[triangle_mask]),
            face_of_triangle=read_only(self.face_of_triangle[triangle_mask]),
        )


def triangulate(
    face_vertex_counts: np.ndarray,
    face_vertex_indices: np.ndarray,
    points: np.ndarray,
    *,
    hole_indices: np.ndarray | None = None,
    where: str = "",
) -> Triangulation:
    """Triangulate a polygon mesh given in USD topology form.

    ``points`` (V, 3) are used for the convexity test, the ear clipping of
    concave faces and the zero-area test (object space at the frame is fine:
    affine transforms keep all three).  ``where`` is the prim path used in
    error messages.  Raises `InputError` for counts that do not add up or
    indices outside the point array.  Triangles come out grouped by face, in
    face order, each wound like its face (right-handed: counter-clockwise
    around the face's Newell normal).
    """
    counts = np.asarray(face_vertex_counts, dtype=np.int64).reshape(-1)
    indices = np.asarray(face_vertex_indices, dtype=np.int64).reshape(-1)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    _validate(counts, indices, len(points), where)

    face_count = int(counts.shape[0])
    starts = np.cumsum(counts) - counts
    keep = counts >= 3
    degenerate_faces = int(np.count_nonzero(~keep))

    holes_removed = 0
    invalid_holes = 0
    if hole_indices is not None and len(hole_indices):
        holes = np.unique(np.asarray(hole_indices, dtype=np.int64).reshape(-1))
        valid = (holes >= 0) & (holes < face_count)
        invalid_holes = int(np.count_nonzero(~valid))
        holes = holes[valid]
        holes_removed = int(np.count_nonzero(keep[holes]))
        keep[holes] = False

    faces = np.nonzero(keep)[0]
    polygon_faces = faces[counts[faces] > 3]
    concave = _concave_faces(polygon_faces, counts, starts, indices, points)
    fan_faces = np.setdiff1d(faces, concave, assume_unique=True)

    fan_corners, fan_face = _fan(fan_faces, counts, starts)
    ear_corners, ear_face, fallbacks = _ear_clip_faces(concave, counts, starts, indices, points)
    corners = np.concatenate([fan_corners, ear_corners])
    face_of_triangle = np.concatenate([fan_face, ear_face])

    # Keep triangles in face order so the output does not depend on which
    # path (fan or ear clipping) produced them.
    order = np.argsort(face_of_triangle, kind="stable")
    corners = corners[order]
    face_of_triangle = face_of_triangle[order]

    triangles = indices[corners]
    nonzero = _nonzero_area(points, triangles)
    zero_area = int(np.count_nonzero(~nonzero))
    return Triangulation(
        triangles=read_only(triangles[nonzero].astype(np.int64)),
        corner_face_vertex=read_only(corners[nonzero].astype(np.int64)),
        face_of_triangle=read_only(face_of_triangle[nonzero].astype(np.int64)),
        face_count=face_count,
        face_vertex_count=int(indices.shape[0]),
        holes_removed=holes_removed,
        invalid_hole_indices=invalid_holes,
        degenerate_faces=degenerate_faces,
        zero_area_triangles=zero_area,
        concave_faces=int(concave.shape[0]),
        ear_clip_fallbacks=fallbacks,
    )


def _validate(counts: np.ndarray, indices: np.ndarray, point_count: int, where: str) -> None:
    if counts.size and counts.min() < 0:
        face = int(np.argmin(counts))
        raise InputError(
            f"face {face} has a negative vertex count ({int(counts[face])})",
            where=f"{where}.faceVertexCounts",
        )
    total = int(counts.sum())
    if total != indices.shape[0]:
        raise InputError(
            f"faceVertexCounts sum to {total} but faceVertexIndices has {indices.shape[0]} entries",
            where=f"{where}.faceVertexCounts",
        )
    bad = (indices < 0) | (indices >= point_count)
    if bad.any():
        first = int(np.argmax(bad))
        raise InputError(
            f"index {int(indices[first])} at position {first} is out of range for "
            f"{point_count} points",
            where=f"{where}.faceVertexIndices",
        )


def _face_corner_tables(faces: np.ndarray, counts: np.ndarray, starts: np.ndarray):
    """Per corner of the given faces: its face-vertex index, the previous and
    next face-vertex index around the face, and the face's row in ``faces``."""
    n = counts[faces]
    row = np.repeat(np.arange(faces.shape[0]), n)
    first = np.repeat(starts[faces], n)
    size = np.repeat(n, n)
    local = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    here = first + local
    prev = first + (local - 1) % size
    nxt = first + (local + 1) % size
    return here, prev, nxt, row


def newell_normals(
    faces: np.ndarray,
    counts: np.ndarray,
    starts: np.ndarray,
    indices: np.ndarray,
    points: np.ndarray,
) -> np.ndarray:
    """Newell normals (twice the vector area) of the given faces, (F, 3).

    Points are taken relative to each face's first vertex so that faces far
    from the origin do not lose precision to cancellation.
    """
    if faces.size == 0:
        return np.zeros((0, 3))
    here, _prev, nxt, row = _face_corner_tables(faces, counts, starts)
    origin = points[indices[starts[faces]]][row]
    p = points[indices[here]] - origin
    q = points[indices[nxt]] - origin
    boundaries = np.cumsum(counts[faces]) - counts[faces]
    return np.add.reduceat(np.cross(p, q), boundaries, axis=0)


def _concave_faces(
    faces: np.ndarray,
    counts: np.ndarray,
    starts: np.ndarray,
    indices: np.ndarray,
    points: np.ndarray,
) -> np.ndarray:
    """The faces (of those given, all with > 3 vertices) that a fan from their
    first vertex would not cover: any corner turning against the Newell normal."""
    if faces.size == 0:
        return faces
    normals = newell_normals(faces, counts, starts, indices, points)
    here, prev, nxt, row = _face_corner_tables(faces, counts, starts)
    p = points[indices[here]]
    e_in = p - points[indices[prev]]
    e_out = points[indices[nxt]] - p
    turn = np.einsum("ij,ij->i", np.cross(e_in, e_out), normals[row])
    scale = (
        np.linalg.norm(e_in, axis=1)
        * np.linalg.norm(e_out, axis=1)
        * np.linalg.norm(normals, axis=1)[row]
    )
    against = turn < -_CONVEXITY_TOLERANCE * scale
    concave_rows = np.unique(row[against])
    return faces[concave_rows]


def _fan(faces: np.ndarray, counts: np.ndarray, starts: np.ndarray):
    """Fan triangles (v0, vk, vk+1) of convex faces, as face-vertex indices."""
    ntri = counts[faces] - 2
    total = int(ntri.sum())
    face = np.repeat(faces, ntri)
    k = np.arange(total) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    first = starts[face]
    corners = np.stack([first, first + k, first + k + 1], axis=1)
    return corners.reshape(-1, 3), face


def _ear_clip_faces(
    faces: np.ndarray,
    counts: np.ndarray,
    starts: np.ndarray,
    indices: np.ndarray,
    points: np.ndarray,
):
    """Ear-clip each concave face in the plane of its Newell normal."""
    all_corners: list[np.ndarray] = [np.zeros((0, 3), dtype=np.int64)]
    all_faces: list[np.ndarray] = [np.zeros((0,), dtype=np.int64)]
    fallbacks = 0
    if faces.size == 0:
        return all_corners[0], all_faces[0], 0
    normals = newell_normals(faces, counts, starts, indices, points)
    for face, normal in zip(faces.tolist(), normals, strict=True):
        start, count = int(starts[face]), int(counts[face])
        polygon = points[indices[start : start + count]]
        local, fell_back = ear_clip(_project(polygon, normal))
        fallbacks += int(fell_back)
        all_corners.append(np.asarray(local, dtype=np.int64).reshape(-1, 3) + start)
        all_faces.append(np.full(len(local), face, dtype=np.int64))
    return np.concatenate(all_corners), np.concatenate(all_faces), fallbacks


def _project(polygon: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """2-D coordinates in a basis (u, v) with u x v along ``normal``, so a face
    that winds counter-clockwise about its normal stays counter-clockwise."""
    length = np.linalg.norm(normal)
    n = normal / length if length > 0 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    centred = polygon - polygon.mean(axis=0)
    return np.stack([centred @ u, centred @ v], axis=1)


def ear_clip(polygon2d: np.ndarray) -> tuple[list[tuple[int, int, int]], bool]:
    """Triangulate a simple polygon given counter-clockwise in 2-D.

    Returns local vertex triples, each counter-clockwise, and whether the
    clipper had to force a cut (the polygon was not simple, or numerically
    degenerate); forced cuts keep the face rendered rather than dropped.
    """
    pts = np.asarray(polygon2d, dtype=np.float64)
    remaining = list(range(len(pts)))
    extent = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    eps = (extent * extent) * 1e-12
    triangles: list[tuple[int, int, int]] = []
    forced = False
    while len(remaining) > 3:
        ring = np.asarray(remaining)
        a = pts[np.roll(ring, 1)]
        b = pts[ring]
        c = pts[np.roll(ring, -1)]
        orient = _orient(a, b, c)
        ear = -1
        for i in np.nonzero(orient > eps)[0].tolist():
            if not _any_inside(pts, ring, i, eps):
                ear = i
                break
        if ear < 0:
            # No clean ear: cut the most convex corner so the face still
            # renders; the caller reports it.
            forced = True
            ear = int(np.argmax(orient))
        n = len(remaining)
        triangles.append((remaining[(ear - 1) % n], remaining[ear], remaining[(ear + 1) % n]))
        del remaining[ear]
    if len(remaining) == 3:
        triangles.append((remaining[0], remaining[1], remaining[2]))
    return triangles, forced


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Twice the signed area of triangles (a, b, c); positive when CCW."""
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def _any_inside(pts: np.ndarray, ring: np.ndarray, i: int, eps: float) -> bool:
    """Whether any other ring vertex lies inside or on the candidate ear at
    ring position ``i`` (vertices sharing the ear's positions do not count)."""
    n = len(ring)
    ia, ib, ic = ring[(i - 1) % n], ring[i], ring[(i + 1) % n]
    a, b, c = pts[ia], pts[ib], pts[ic]
    others = np.delete(ring, [(i - 1) % n, i, (i + 1) % n])
    if others.size == 0:
        return False
    q = pts[others]
    coincident = np.all(q == a, axis=1) | np.all(q == b, axis=1) | np.all(q == c, axis=1)
    inside = (_orient(a, b, q) >= -eps) & (_orient(b, c, q) >= -eps) & (_orient(c, a, q) >= -eps)
    return bool(np.any(inside & ~coincident))


def _nonzero_area(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Mask of triangles with a real area (relative to their longest edge)."""
    if triangles.size == 0:
        return np.zeros((0,), dtype=bool)
    p0, p1, p2 = (points[triangles[:, k]] for k in range(3))
    e0, e1, e2 = p1 - p0, p2 - p0, p2 - p1
    doubled_area = np.linalg.norm(np.cross(e0, e1), axis=1)
    longest2 = np.maximum(
        np.maximum(np.einsum("ij,ij->i", e0, e0), np.einsum("ij,ij->i", e1, e1)),
        np.einsum("ij,ij->i", e2, e2),
    )
    return doubled_area > _ZERO_AREA_TOLERANCE * longest2


def read_only(array: np.ndarray) -> np.ndarray:
    """Mark an array read-only: the Scene is an immutable snapshot and shares
    arrays between meshes (instances, GeomSubset parts)."""
    array = np.ascontiguousarray(array)
    array.flags.writeable = False
    return array
