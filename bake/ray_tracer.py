"""Ray casting against the scene's triangles, in camera-relative space.

Embree (through embreex) answers closest-hit and occlusion queries.  Two
decisions shape this module:

* **Render space.**  Geometry is moved to camera-relative coordinates (world
  minus the camera position at the frame) before it becomes float32, so a shot
  placed 1e5 units from the origin keeps the precision of one at the origin.
* **Motion blur.**  embreex has no motion-blurred geometry, so every moving
  mesh is built once per motion time (`Scene.motion_times`) into its own BVH
  and each ray is traced against the static BVH plus the moving BVH of its
  time bucket; the nearer hit wins.  Static meshes are built once.

Transmission queries walk hits front to back (shadow rays through the glass
pane, shadow linking that lets some prims cast no shadow), with a fast path -
a plain occlusion test - when every candidate occluder is opaque and casts.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from .scene import Scene
from .vec3 import length3

MAX_TRANSMISSION_LAYERS = 16


@dataclass
class RayHits:
    """Closest hits of a batch of rays; ``mesh`` is -1 where a ray missed.
    ``u``/``v`` are the barycentric weights of triangle vertices 1 and 2."""

    t: np.ndarray
    mesh: np.ndarray
    triangle: np.ndarray
    u: np.ndarray
    v: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.mesh >= 0


def _ray_buffers(origins, directions, tmax):
    """Writable, contiguous float32 copies as Embree's binding requires."""
    n = len(origins)
    return (np.require(origins, np.float32, ["C", "W"]),
            np.require(directions, np.float32, ["C", "W"]),
            np.array(np.broadcast_to(tmax, (n,)), dtype=np.float32))


class RayTracer:
    """The scene's triangles in render space, in Embree BVHs."""

    def __init__(self, scene: Scene, render_origin: np.ndarray):
        self.scene = scene
        self.origin = np.asarray(render_origin, dtype=np.float64)
        self.bucket_count = len(scene.motion_times)
        self.meshes = scene.meshes
        # Per motion time, render-space float32 points of every mesh (static
        # meshes share one array).
        self.points: list[list[np.ndarray]] = []
        for mesh in scene.meshes:
            slices = [np.ascontiguousarray(mesh.points[i] - self.origin, dtype=np.float32)
                      for i in range(mesh.points.shape[0])]
            self.points.append(slices)
        self.static_ids = [i for i, m in enumerate(scene.meshes) if not m.moving]
        self.moving_ids = [i for i, m in enumerate(scene.meshes) if m.moving]
        self._static = self._build(self.static_ids, 0)
        self._moving = [self._build(self.moving_ids, b) for b in range(self.bucket_count)] \
            if self.moving_ids else []
        extent = [p.reshape(-1, 3) for slices in self.points for p in slices[:1] if p.size]
        if extent:
            allp = np.concatenate(extent)
            self.scene_scale = float(np.linalg.norm(allp.max(0) - allp.min(0))) or 1.0
        else:
            self.scene_scale = 1.0
        self.prim_ids = np.array([m.prim_id for m in scene.meshes], dtype=np.int64)
        # Rays cast and seconds spent in the BVH queries, for throughput stats.
        self.rays_cast = 0
        self.seconds = 0.0

    def _build(self, mesh_ids: list[int], bucket: int):
        bvh = rtcore_scene.EmbreeScene()
        geom_to_mesh = []
        for i in mesh_ids:
            mesh = self.meshes[i]
            if mesh.triangle_count == 0:
                continue
            slices = self.points[i]
            pts = slices[min(bucket, len(slices) - 1)]
            TriangleMesh(bvh, pts, np.ascontiguousarray(mesh.triangles, dtype=np.int32))
            geom_to_mesh.append(i)
        return bvh, np.asarray(geom_to_mesh, dtype=np.int64)

    # --------------------------------------------------------------- helpers
    def vertices(self, mesh: int, triangle: np.ndarray, bucket: np.ndarray) -> np.ndarray:
        """Render-space triangle corners (n, 3, 3) at each hit's time bucket."""
        slices = self.points[mesh]
        tri = self.meshes[mesh].triangles[triangle]
        if len(slices) == 1:
            return slices[0][tri]
        stacked = np.stack(slices)  # (buckets, vertices, 3)
        return stacked[np.asarray(bucket)[:, None], tri]

    def epsilon(self, positions: np.ndarray) -> np.ndarray:
        """A ray offset relative to the distance from the camera, so it
        scales with the shot (scenes from millimetres to kilometres)."""
        return 2e-5 * (length3(positions) + 1e-3 * self.scene_scale)

    # --------------------------------------------------------------- queries
    def intersect(self, origins: np.ndarray, directions: np.ndarray, tmax: np.ndarray,
                  buckets: np.ndarray) -> RayHits:
        """Closest hit along each ray within ``tmax`` (directions need not be
        unit; ``t`` is in units of the direction's length)."""
        n = len(origins)
        origins, directions, tmax = _ray_buffers(origins, directions, tmax)
        result = RayHits(np.full(n, np.inf, np.float32), np.full(n, -1, np.int64),
                         np.zeros(n, np.int64), np.zeros(n, np.float32), np.zeros(n, np.float32))
        if n == 0:
            return result
        start = time.perf_counter()
        self.rays_cast += n
        self._merge(result, self._static, origins, directions, tmax, np.arange(n))
        if self._moving:
            buckets = np.broadcast_to(np.asarray(buckets, np.int64), (n,))
            for b in np.unique(buckets):
                rows = np.nonzero(buckets == b)[0]
                self._merge(result, self._moving[int(b)], origins[rows], directions[rows],
                            np.minimum(tmax[rows], result.t[rows]), rows)
        self.seconds += time.perf_counter() - start
        return result

    @staticmethod
    def _merge(result: RayHits, bvh_and_map, origins, directions, tmax, rows) -> None:
        bvh, geom_to_mesh = bvh_and_map
        if len(geom_to_mesh) == 0 or len(rows) == 0:
            return
        out = bvh.run(origins, directions, dists=np.require(tmax, np.float32, ["C", "W"]), output=1)
        geom = out["geomID"]
        better = (geom >= 0) & (out["tfar"] < result.t[rows])
        sel = rows[better]
        result.t[sel] = out["tfar"][better]
        result.mesh[sel] = geom_to_mesh[geom[better]]
        result.triangle[sel] = out["primID"][better]
        result.u[sel] = out["u"][better]
        result.v[sel] = out["v"][better]

    def occluded(self, origins: np.ndarray, directions: np.ndarray, tmax: np.ndarray,
                 buckets: np.ndarray) -> np.ndarray:
        """Any hit within ``tmax`` (boolean per ray)."""
        n = len(origins)
        origins, directions, tmax = _ray_buffers(origins, directions, tmax)
        blocked = np.zeros(n, bool)
        if n == 0:
            return blocked
        start = time.perf_counter()
        self.rays_cast += n
        bvh, geom_to_mesh = self._static
        if len(geom_to_mesh):
            blocked |= bvh.run(origins, directions, dists=tmax, query="OCCLUDED") >= 0
        if self._moving:
            buckets = np.broadcast_to(np.asarray(buckets, np.int64), (n,))
            for b in np.unique(buckets):
                rows = np.nonzero((buckets == b) & ~blocked)[0]
                bvh, geom_to_mesh = self._moving[int(b)]
                if len(rows) and len(geom_to_mesh):
                    blocked[rows] |= bvh.run(origins[rows], directions[rows], dists=tmax[rows],
                                             query="OCCLUDED") >= 0
        self.seconds += time.perf_counter() - start
        return blocked

    def transmission(self, origins: np.ndarray, directions: np.ndarray, tmax: np.ndarray,
                     buckets: np.ndarray, casts_shadow: np.ndarray, opaque: np.ndarray,
                     opacity_at: Callable[[RayHits, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
                     ) -> np.ndarray:
        """Fraction of light passing along each ray segment.

        ``casts_shadow`` and ``opaque`` are per-mesh booleans (shadow linking;
        statically opaque materials).  ``opacity_at(hits, rows, directions,
        buckets)`` evaluates the opacity of ``hits`` at ``rows`` (the rays'
        directions and time buckets are given for all hits of the batch).
        """
        n = len(origins)
        transmit = np.ones(n, np.float32)
        if n == 0:
            return transmit
        if np.all(casts_shadow) and np.all(opaque):
            return np.where(self.occluded(origins, directions, tmax, buckets), 0.0, 1.0).astype(np.float32)
        origins = np.asarray(origins, np.float32).copy()
        directions = np.asarray(directions, np.float32)
        remaining = np.broadcast_to(np.asarray(tmax, np.float32), (n,)).copy()
        buckets = np.broadcast_to(np.asarray(buckets, np.int64), (n,))
        active = np.arange(n)
        dir_len = length3(directions)
        for _ in range(MAX_TRANSMISSION_LAYERS):
            if len(active) == 0:
                break
            hits = self.intersect(origins[active], directions[active], remaining[active],
                                  buckets[active])
            hit = hits.hit
            mesh = np.where(hit, hits.mesh, 0)
            casts = hit & casts_shadow[mesh]
            blocked = casts & opaque[mesh]
            transmit[active[blocked]] = 0.0
            partial = casts & ~opaque[mesh]
            if partial.any():
                rows = np.nonzero(partial)[0]
                alpha = opacity_at(hits, rows, directions[active], buckets[active])
                transmit[active[rows]] *= (1.0 - np.clip(alpha, 0.0, 1.0)).astype(np.float32)
            go_on = hit & ~blocked & (transmit[active] > 0.0)
            cont = active[go_on]
            # Step just past the surface and keep walking.
            t = hits.t[go_on]
            step = t + self.epsilon(origins[cont] + directions[cont] * t[:, None]) / dir_len[cont]
            origins[cont] += directions[cont] * step[:, None]
            remaining[cont] -= step
            keep = remaining[cont] > 0
            active = cont[keep]
        return transmit
