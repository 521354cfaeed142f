"""Shading samples: where the bake shades, decoupled from where it samples visibility.

docs/architecture.md section 3.4; paper chapter 4 (REYES's micropolygons, which shading
samples replace).  Visibility is supersampled - S x S samples per pixel, each
with its own time and lens position - but shading need not be: hits are
grouped, and each group is shaded once at a representative hit whose colour
every hit in the group reuses.  A group gathers the hits that share

* a prim (mesh) and its material,
* a *smooth region* of that mesh: triangles joined across edges where the
  normals and every face-varying or uniform primvar agree, so a group never
  straddles a crease or a UV seam, and
* a *shading cell*: ``shading_rate`` pixels on a side in screen space at the
  shading reference time (the motion time nearest the frame).  Hits are
  placed in cells by where their surface point sits at the reference time,
  so the samples of a moving or defocused surface at other times and lens
  positions share its shading, as a micropolygon's do;
* the same layer of surface within the cell: the side it faces the camera
  with, and a run of depths without a gap wider than `DEPTH_GAP` cells - so
  the front and back of a transparent object seen along one ray, or two
  folds of one surface, stay apart while a surface seen at a grazing angle
  does not split.

The representative is the group's hit nearest its cell's centre; its texture
footprint comes from ray differentials one cell apart (`HitShading`).  At or
below one sample spacing (``shading_rate <= 1/S``) every hit is its own
shading sample: per-sample shading, identical to the reference renderer's.

The background seen through the scene gets shading samples too (the dome
lights shade them): one per cell of film position, or one per visibility
sample at per-sample rates.

Shading sample ids are numbered material by material (then mesh, then cell),
so each material's samples are one contiguous range of ids.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera_rays import project_to_film
from .ray_tracer import RayTracer
from .scene import Mesh, Scene
from .visibility import HitLists

# Geometric normals of faceted triangles closer than this count as one plane.
COPLANAR_COS = 1.0 - 1e-6
# Hits of one cell further apart in depth than this many cell widths (in
# the world, at their depth) are separate layers of surface.
DEPTH_GAP = 2.0


@dataclass
class ShadingSamples:
    """The grouping of a frame's hits into shading samples.

    Surface samples have ids ``0 .. surface_count - 1``; background samples
    follow, ``surface_count .. count - 1``.
    """

    rate: float
    per_sample: bool  # every hit (and background sample) is its own shading sample
    of_hit: np.ndarray  # (hits,) int64 shading sample of each hit
    representative: np.ndarray  # (surface_count,) int64 hit row shaded for each sample
    material: np.ndarray  # (surface_count,) int64 index into HitShading.material_list
    background_of_sample: np.ndarray  # (visibility samples,) int64, -1: no background seen
    background_representative: np.ndarray  # (background_count,) int64 visibility sample

    @property
    def surface_count(self) -> int:
        return int(self.representative.shape[0])

    @property
    def background_count(self) -> int:
        return int(self.background_representative.shape[0])

    @property
    def count(self) -> int:
        return self.surface_count + self.background_count


def reference_bucket(scene: Scene) -> int:
    """The motion time nearest the frame: where shading cells are measured."""
    times = np.asarray(scene.motion_times, np.float64)
    return int(np.argmin(np.abs(times - scene.frame)))


class SmoothRegions:
    """Per mesh, a region label for each triangle (computed once per mesh).

    Two triangles sharing an edge are in one region when, at both ends of the
    edge, the normal and every face-varying or uniform primvar have the same
    value on either side (vertex, varying and constant data cannot differ).
    A faceted mesh (no normals) joins triangles whose geometric normals agree:
    the two triangles of a quad, not the faces of a cube.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self._labels: dict[int, np.ndarray] = {}

    def of_mesh(self, mesh_index: int) -> np.ndarray:
        labels = self._labels.get(mesh_index)
        if labels is None:
            labels = smooth_region_labels(self.scene.meshes[mesh_index])
            self._labels[mesh_index] = labels
        return labels


def smooth_region_labels(mesh: Mesh) -> np.ndarray:
    """(triangles,) int64 labels: equal labels for the same smooth region."""
    tris = np.asarray(mesh.triangles, np.int64)
    t = tris.shape[0]
    if t == 0:
        return np.zeros(0, np.int64)
    # Every triangle edge once per triangle: (lower vertex, higher vertex)
    # and the corner slots they occupy in that triangle.
    a = np.repeat(np.arange(3)[None], t, axis=0).reshape(-1)
    b = (a + 1) % 3
    tri_of_edge = np.repeat(np.arange(t), 3)
    va, vb = tris[tri_of_edge, a], tris[tri_of_edge, b]
    swap = va > vb
    lo, hi = np.where(swap, vb, va), np.where(swap, va, vb)
    slot_lo, slot_hi = np.where(swap, b, a), np.where(swap, a, b)
    order = np.lexsort((hi, lo))
    same_edge = (lo[order][1:] == lo[order][:-1]) & (hi[order][1:] == hi[order][:-1])
    first, second = order[:-1][same_edge], order[1:][same_edge]
    if len(first) == 0:
        return np.arange(t, dtype=np.int64)
    t1, t2 = tri_of_edge[first], tri_of_edge[second]
    joined = np.ones(len(first), bool)
    for pv in _discontinuous_data(mesh):
        for s1, s2 in ((slot_lo[first], slot_lo[second]), (slot_hi[first], slot_hi[second])):
            i1, i2 = pv.corner_index[t1, s1], pv.corner_index[t2, s2]
            differ = i1 != i2
            if differ.any():
                values = pv.values
                v1 = values[..., i1[differ], :] if values.ndim == 3 else values[i1[differ]]
                v2 = values[..., i2[differ], :] if values.ndim == 3 else values[i2[differ]]
                equal = _rows_equal(v1, v2, values.ndim)
                joined[np.flatnonzero(differ)[~equal]] = False
    if mesh.normals is None:
        p = np.asarray(mesh.points[0], np.float64)
        ng = np.cross(p[tris[:, 1]] - p[tris[:, 0]], p[tris[:, 2]] - p[tris[:, 0]])
        ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
        joined &= np.sum(ng[t1] * ng[t2], axis=1) >= COPLANAR_COS
    return _connected_components(t, t1[joined], t2[joined])


def _rows_equal(v1: np.ndarray, v2: np.ndarray, ndim: int) -> np.ndarray:
    """Per edge: whether the two corner values agree (at every motion time)."""
    eq = v1 == v2
    if ndim == 3:  # (times, edges, components)
        return eq.all(axis=(0, 2))
    return eq.reshape(eq.shape[0], -1).all(axis=1)


def _discontinuous_data(mesh: Mesh):
    """The per-corner data that can jump across an edge."""
    data = [pv for pv in mesh.primvars.values() if pv.interpolation in ("faceVarying", "uniform")]
    if mesh.normals is not None and mesh.normals.interpolation in ("faceVarying", "uniform"):
        data.append(mesh.normals)
    return data


def _connected_components(count: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Labels of the components of the graph with edges (a, b): the smallest
    node of each component, by min-label propagation with pointer jumping."""
    labels = np.arange(count, dtype=np.int64)
    while True:
        before = labels.copy()
        low = np.minimum(labels[a], labels[b])
        np.minimum.at(labels, a, low)
        np.minimum.at(labels, b, low)
        while True:  # pointer jumping: follow labels to their roots
            jumped = labels[labels]
            if np.array_equal(jumped, labels):
                break
            labels = jumped
        if np.array_equal(labels, before):
            return labels


def group_shading_samples(hits: HitLists, scene: Scene, tracer: RayTracer,
                          material_of_mesh: np.ndarray, rate: float, *,
                          regions: SmoothRegions | None = None) -> ShadingSamples:
    """Group the frame's hits (and its background) into shading samples.

    ``material_of_mesh`` numbers each mesh's material (`HitShading`'s
    ``mesh_material_index``); ``rate`` is the shading cell's side in pixels.
    """
    samples = hits.samples
    spacing = 1.0 / np.sqrt(samples.spp)
    per_sample = rate <= spacing * (1.0 + 1e-9)
    material = np.asarray(material_of_mesh, np.int64)[hits.mesh] if hits.count else \
        np.zeros(0, np.int64)
    if per_sample:
        keys = [material, np.arange(hits.count, dtype=np.int64)]
        distance = np.zeros(hits.count)
    else:
        regions = regions or SmoothRegions(scene)
        cell, distance, region, facing, depth, gap = _surface_cells(hits, scene, tracer, rate,
                                                                    regions)
        keys = [material, hits.mesh.astype(np.int64), region, facing, cell[:, 1], cell[:, 0]]
    of_hit, representative = _group(keys, distance, None if per_sample else (depth, gap))
    through = np.flatnonzero(hits.final_transmittance > 0)
    if per_sample:
        bg_keys, bg_distance = [through.astype(np.int64)], np.zeros(len(through))
    else:
        film = samples.film[through]
        cell = np.floor(film / rate).astype(np.int64)
        bg_distance = np.sum((film - (cell + 0.5) * rate) ** 2, axis=1)
        bg_keys = [cell[:, 1], cell[:, 0]]
    bg_group, bg_first = _group(bg_keys, bg_distance)
    background_of_sample = np.full(samples.count, -1, np.int64)
    background_of_sample[through] = representative.shape[0] + bg_group
    return ShadingSamples(rate, per_sample, of_hit, representative,
                          material[representative] if hits.count else np.zeros(0, np.int64),
                          background_of_sample, through[bg_first].astype(np.int64))


def _surface_cells(hits: HitLists, scene: Scene, tracer: RayTracer, rate: float,
                   regions: SmoothRegions):
    """Each hit's shading cell (x, y), its squared distance to the cell's
    centre in pixels, its smooth region, the side it faces the camera with,
    its depth, and the depth gap that separates layers there - all at the
    reference time."""
    bucket = reference_bucket(scene)
    n = hits.count
    position = np.zeros((n, 3), np.float64)
    normal = np.zeros((n, 3), np.float64)
    region = np.zeros(n, np.int64)
    order = np.argsort(hits.mesh, kind="stable")
    bounds = np.flatnonzero(np.diff(hits.mesh[order])) + 1
    for rows in np.split(order, bounds):
        if len(rows) == 0:
            continue
        mesh = int(hits.mesh[rows[0]])
        corners = tracer.vertices(mesh, hits.triangle[rows], np.full(len(rows), bucket))
        u, v = hits.u[rows].astype(np.float64), hits.v[rows].astype(np.float64)
        corners = corners.astype(np.float64)
        position[rows] = (corners[:, 0] * (1.0 - u - v)[:, None] + corners[:, 1] * u[:, None]
                          + corners[:, 2] * v[:, None])
        normal[rows] = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        region[rows] = regions.of_mesh(mesh)[hits.triangle[rows]]
    camera = scene.camera
    samples = hits.samples
    film, depth = project_to_film(camera, position, bucket, samples.width, samples.height,
                                  tracer.origin)
    cell_xy = np.floor(film / rate)
    # The world width of a cell at each hit's depth, and the view direction.
    xf = np.asarray(camera.transforms, np.float64)[min(bucket, len(camera.transforms) - 1)]
    if camera.projection == "orthographic":
        cell_width = np.full(n, rate * camera.horizontal_aperture * 0.1 / samples.width)
        view = np.broadcast_to(-xf[2, :3], position.shape)
    else:
        pixel_angle = camera.horizontal_aperture / camera.focal_length / samples.width
        cell_width = rate * pixel_angle * np.maximum(depth, 0.0)
        view = position - (xf[3, :3] - tracer.origin)
    facing = (np.sum(normal * view, axis=1) > 0).astype(np.int64)
    distance = np.sum((film - (cell_xy + 0.5) * rate) ** 2, axis=1)
    return (cell_xy.astype(np.int64), distance, region, facing, depth,
            DEPTH_GAP * cell_width)


def _group(keys: list[np.ndarray], distance: np.ndarray,
           layers: tuple[np.ndarray, np.ndarray] | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Group rows by equal key columns (groups numbered in key order); with
    ``layers`` = (depth, gap), rows of one key also split where sorted depths
    jump by more than the gap.  Return each row's group and each group's row
    with the smallest ``distance``."""
    n = len(distance)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    key = _composite_key(keys)
    order = np.lexsort((layers[0], key)) if layers is not None else np.argsort(key, kind="stable")
    sorted_key = key[order]
    starts = np.ones(n, bool)
    starts[1:] = sorted_key[1:] != sorted_key[:-1]
    if layers is not None:
        depth, gap = layers[0][order], layers[1][order]
        starts[1:] |= (depth[1:] - depth[:-1]) > np.maximum(gap[1:], gap[:-1])
    group_sorted = np.cumsum(starts) - 1
    of_row = np.empty(n, np.int64)
    of_row[order] = group_sorted
    # Nearest the centre first within each group.
    pick = np.lexsort((distance, of_row))
    first = np.ones(n, bool)
    first[1:] = of_row[pick][1:] != of_row[pick][:-1]
    return of_row, pick[first].astype(np.int64)


def _composite_key(columns: list[np.ndarray]) -> np.ndarray:
    """One int64 per row ordered like the rows' key tuples: columns are
    folded in one by one, re-ranked densely when the product would overflow
    (one sort of one key is much faster than a lexsort of many)."""
    key = np.zeros(len(columns[0]), np.int64)
    span = 1
    for column in columns:
        column = np.asarray(column, np.int64)
        low = int(column.min())
        width = int(column.max()) - low + 1
        if span * width >= 2 ** 62:
            ranks, key = np.unique(key, return_inverse=True)
            key = key.astype(np.int64)
            span = len(ranks)
        key = key * width + (column - low)
        span *= width
    return key
