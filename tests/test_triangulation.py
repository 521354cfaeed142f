"""Triangulation of polygon topology (delegate/mesh_topology.py).

Expected values are derived from the polygons themselves: shoelace areas,
point-in-polygon tests and Newell normals computed here, independently of the
code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from lightspeed.delegate.mesh_topology import ear_clip, triangulate
from lightspeed.specialize.diagnostics import InputError


def shoelace_area(polygon2d: np.ndarray) -> float:
    x, y = polygon2d[:, 0], polygon2d[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def inside_polygon(point: np.ndarray, polygon2d: np.ndarray) -> bool:
    """Even-odd ray casting, strict interior (the test points are centroids)."""
    x, y = point
    inside = False
    n = len(polygon2d)
    for i in range(n):
        (x0, y0), (x1, y1) = polygon2d[i], polygon2d[(i + 1) % n]
        if (y0 > y) != (y1 > y):
            cross_x = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if cross_x > x:
                inside = not inside
    return inside


def flat(points2d) -> np.ndarray:
    points2d = np.asarray(points2d, dtype=np.float64)
    return np.column_stack([points2d, np.zeros(len(points2d))])


def triangle_areas_2d(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    a, b, c = (points[triangles[:, k], :2] for k in range(3))
    return 0.5 * (
        (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    )


L_SHAPE = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], dtype=float)
# An arrow whose first vertex is the reflex one is easy for a fan; this one
# starts at a convex tip so a fan from vertex 0 would leave the outline.
ARROW = np.array([(0, 0), (2, 1), (0, 2), (0.5, 1)], dtype=float)
COMB = np.array(
    [
        (0, 0),
        (5, 0),
        (5, 3),
        (4, 3),
        (4, 1),
        (3, 1),
        (3, 3),
        (2, 3),
        (2, 1),
        (1, 1),
        (1, 3),
        (0, 3),
    ],
    float,
)


def assert_covers_exactly(polygon2d: np.ndarray, points: np.ndarray, triangles: np.ndarray) -> None:
    areas = triangle_areas_2d(points, triangles)
    assert np.all(areas > 0), "every triangle keeps the face's counter-clockwise winding"
    assert areas.sum() == pytest.approx(shoelace_area(polygon2d))
    centroids = points[triangles].mean(axis=1)[:, :2]
    assert all(inside_polygon(c, polygon2d) for c in centroids)


def test_triangles_pass_through_unchanged():
    points = flat([(0, 0), (1, 0), (0, 1), (1, 1)])
    topo = triangulate([3, 3], [0, 1, 2, 2, 1, 3], points)
    np.testing.assert_array_equal(topo.triangles, [[0, 1, 2], [2, 1, 3]])
    np.testing.assert_array_equal(topo.face_of_triangle, [0, 1])


def test_convex_quad_is_fanned_from_its_first_vertex():
    points = flat([(0, 0), (1, 0), (1, 1), (0, 1)])
    topo = triangulate([4], [0, 1, 2, 3], points)
    np.testing.assert_array_equal(topo.triangles, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(topo.corner_face_vertex, [[0, 1, 2], [0, 2, 3]])


def test_convex_polygon_gives_count_minus_two_fan_triangles():
    angles = np.linspace(0, 2 * np.pi, 7)[:-1]
    points = flat(np.column_stack([np.cos(angles), np.sin(angles)]))
    topo = triangulate([6], np.arange(6), points)
    assert topo.triangle_count == 4
    np.testing.assert_array_equal(topo.triangles[:, 0], 0)
    assert topo.concave_faces == 0


@pytest.mark.parametrize("polygon", [L_SHAPE, ARROW, COMB], ids=["L", "arrow", "comb"])
def test_concave_face_is_ear_clipped_inside_its_outline(polygon):
    points = flat(polygon)
    topo = triangulate([len(polygon)], np.arange(len(polygon)), points)
    assert topo.concave_faces == 1
    assert topo.triangle_count == len(polygon) - 2
    assert_covers_exactly(polygon, points, topo.triangles)


def test_fan_of_the_arrow_would_leave_its_outline():
    """The premise of the arrow case: a naive fan is wrong for it."""
    fan = np.array([[0, 1, 2], [0, 2, 3]])
    areas = triangle_areas_2d(flat(ARROW), fan)
    assert np.any(areas < 0)  # a fan triangle winds backwards: it lies outside


def test_concave_face_in_a_tilted_plane_is_clipped_in_that_plane():
    rotation = np.linalg.qr(np.array([[1.0, 0.3, 0.2], [0.1, 1.0, 0.4], [0.3, 0.2, 1.0]]))[0]
    if np.linalg.det(rotation) < 0:
        rotation[:, 0] *= -1
    points = flat(L_SHAPE) @ rotation + np.array([5.0, -3.0, 2.0])
    topo = triangulate([6], np.arange(6), points)
    # Undo the rigid motion; the triangles must cover the L exactly.
    local = (points - np.array([5.0, -3.0, 2.0])) @ rotation.T
    assert_covers_exactly(L_SHAPE, local, topo.triangles)


def test_concave_triangles_face_along_the_face_normal():
    points = flat(L_SHAPE)[::-1].copy()  # clockwise: its front is -Z
    topo = triangulate([6], np.arange(6), points)
    p = points[topo.triangles]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(normals[:, 2] < 0)


def test_mixed_mesh_keeps_triangles_in_face_order():
    points = flat(np.vstack([L_SHAPE, [(3, 0), (4, 0), (4, 1)]]))
    counts = [6, 3]
    indices = list(range(9))
    topo = triangulate(counts, indices, points)
    np.testing.assert_array_equal(topo.face_of_triangle, [0, 0, 0, 0, 1])


def test_triangle_corners_read_the_face_vertex_they_came_from():
    points = flat(L_SHAPE)
    indices = np.array([3, 4, 5, 0, 1, 2])  # the L, starting elsewhere
    reordered = points.copy()
    topo = triangulate([6], indices, reordered)
    np.testing.assert_array_equal(topo.triangles, indices[topo.corner_face_vertex])


def test_hole_faces_are_removed_and_counted():
    points = flat([(0, 0), (1, 0), (1, 1), (0, 1), (2, 0), (2, 1)])
    topo = triangulate([4, 4], [0, 1, 2, 3, 1, 4, 5, 2], points, hole_indices=[1])
    assert topo.holes_removed == 1
    np.testing.assert_array_equal(np.unique(topo.face_of_triangle), [0])


def test_hole_indices_naming_no_face_are_counted_separately():
    points = flat([(0, 0), (1, 0), (1, 1)])
    topo = triangulate([3], [0, 1, 2], points, hole_indices=[7])
    assert (topo.holes_removed, topo.invalid_hole_indices) == (0, 1)
    assert topo.triangle_count == 1


def test_faces_with_fewer_than_three_vertices_are_skipped_and_counted():
    points = flat([(0, 0), (1, 0), (1, 1)])
    topo = triangulate([2, 0, 3], [0, 1, 0, 1, 2], points)
    assert topo.degenerate_faces == 2
    np.testing.assert_array_equal(topo.face_of_triangle, [2])


def test_zero_area_triangles_are_skipped_and_counted():
    points = flat([(0, 0), (1, 0), (2, 0), (0, 1)])
    topo = triangulate([3, 3, 3], [0, 1, 2, 0, 1, 3, 1, 1, 3], points)
    assert topo.zero_area_triangles == 2  # collinear, and a repeated vertex
    np.testing.assert_array_equal(topo.face_of_triangle, [1])


def test_rewound_triangulation_swaps_the_winding():
    points = flat([(0, 0), (1, 0), (0, 1)])
    topo = triangulate([3], [0, 1, 2], points).rewound()
    np.testing.assert_array_equal(topo.triangles, [[0, 2, 1]])
    np.testing.assert_array_equal(topo.corner_face_vertex, [[0, 2, 1]])


def test_counts_that_do_not_sum_to_the_indices_raise_naming_the_counts():
    with pytest.raises(InputError) as error:
        triangulate([4], [0, 1, 2], flat([(0, 0), (1, 0), (1, 1)]), where="/World/M")
    assert error.value.where == "/World/M.faceVertexCounts"


def test_out_of_range_index_raises_naming_the_indices():
    with pytest.raises(InputError) as error:
        triangulate([3], [0, 1, 9], flat([(0, 0), (1, 0), (1, 1)]), where="/World/M")
    assert error.value.where == "/World/M.faceVertexIndices"
    assert "9" in error.value.message


def test_negative_face_count_raises():
    with pytest.raises(InputError) as error:
        triangulate([-1, 4], [0, 1, 2], flat([(0, 0), (1, 0), (1, 1)]), where="/World/M")
    assert error.value.where == "/World/M.faceVertexCounts"


def test_large_quad_grid_is_covered_exactly():
    n = 120
    xs, ys = np.meshgrid(np.arange(n + 1, dtype=float), np.arange(n + 1, dtype=float))
    points = flat(np.column_stack([xs.ravel(), ys.ravel()]))
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    v0 = (j * (n + 1) + i).ravel()
    quads = np.stack([v0, v0 + 1, v0 + n + 2, v0 + n + 1], axis=1)
    topo = triangulate(np.full(n * n, 4), quads.ravel(), points)
    assert topo.triangle_count == 2 * n * n
    assert triangle_areas_2d(points, topo.triangles).sum() == pytest.approx(n * n)


def test_ear_clip_forces_a_cut_when_no_clean_ear_exists():
    collinear = np.array([(0, 0), (1, 0), (2, 0), (3, 0)], dtype=float)
    triangles, forced = ear_clip(collinear)
    assert forced
    assert len(triangles) == len(collinear) - 2
