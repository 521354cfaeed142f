"""Visibility: camera samples to front-to-back hit lists.

Paper chapter 4 (RenderMan's visible point lists) and docs/architecture.md section 3.4.
Each visibility sample's ray collects the surfaces it passes through, nearest
first, until the accumulated opacity reaches the threshold:

* back faces of single-sided meshes are invisible to camera rays (RenderMan's
  ``Sides 1``) and are passed through;
* a cut-out (``opacityThreshold``) or fully transparent point is passed
  through without a record;
* every recorded hit keeps the transmittance in front of it, so the sample's
  colour is ``sum(T_i Ci_i) + T_final * background`` with premultiplied
  ``Ci`` - the linear weights the indirect framebuffer will store.

This module is the one both the reference renderer and the bake use: the
same settings and seed give the same samples and the same hit lists.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightspeed.specialize.builtins import hash_u32

from .camera_rays import CameraRays, CameraSamples, camera_rays
from .hit_shading import HitShading, SurfaceHits
from .ray_tracer import RayTracer
from .scene import Camera
from .vec3 import dot3

MAX_LAYERS = 32


@dataclass
class HitLists:
    """All recorded hits of a frame, ordered by (sample, layer).

    ``transmittance`` is the product of ``1 - alpha`` over the hits in front
    of each hit; ``final_transmittance`` is what reaches the background.
    ``distance`` is measured from the eye along the sample's ray.
    """

    samples: CameraSamples
    rays: CameraRays
    sample: np.ndarray
    layer: np.ndarray
    mesh: np.ndarray
    triangle: np.ndarray
    u: np.ndarray
    v: np.ndarray
    distance: np.ndarray
    alpha: np.ndarray
    transmittance: np.ndarray
    final_transmittance: np.ndarray
    seed: np.ndarray

    @property
    def count(self) -> int:
        return int(self.sample.shape[0])

    def surface_hits(self, rows: np.ndarray) -> SurfaceHits:
        s = self.sample[rows]
        return SurfaceHits(self.mesh[rows], self.triangle[rows], self.u[rows], self.v[rows],
                           self.samples.time_bucket[s], self.rays.directions[s], self.seed[rows],
                           self.samples.film[s], self.samples.lens[s])


def hit_seed(render_seed: int, sample: np.ndarray, layer: np.ndarray) -> np.ndarray:
    """Per-hit seed for light sampling: a function of the visibility sample
    and layer only, so reference and bake draw identical light samples."""
    return hash_u32(np.asarray(sample, np.int64) * 64 + layer, np.int64(render_seed))


def trace_visibility(camera: Camera, samples: CameraSamples, tracer: RayTracer,
                     shading: HitShading, *, seed: int, opacity_threshold: float = 0.995,
                     depth_of_field: bool = True, max_layers: int = MAX_LAYERS) -> HitLists:
    n = samples.count
    rays = camera_rays(camera, samples.film, samples.lens, samples.time_bucket,
                       samples.width, samples.height, tracer.origin, depth_of_field)
    origins = rays.origins.copy()
    directions = rays.directions
    remaining = rays.tmax.copy()
    travelled = rays.start.astype(np.float64).copy()
    transmittance = np.ones(n, np.float32)
    double_sided = np.array([m.double_sided for m in tracer.meshes] or [True], dtype=bool)
    stop_below = 1.0 - opacity_threshold
    active = np.arange(n)
    layer_of_sample = np.zeros(n, np.int64)
    records: list[tuple] = []
    for _ in range(max_layers):
        if len(active) == 0:
            break
        hits = tracer.intersect(origins[active], directions[active], remaining[active],
                                samples.time_bucket[active])
        hit = hits.hit
        rows = active[hit]
        if len(rows) == 0:
            break
        mesh, tri, u, v, t = (hits.mesh[hit], hits.triangle[hit], hits.u[hit], hits.v[hit],
                              hits.t[hit])
        buckets = samples.time_bucket[rows]
        facing_away = np.zeros(len(rows), bool)
        single = ~double_sided[mesh]
        if single.any():
            idx = np.nonzero(single)[0]
            for m in np.unique(mesh[idx]):
                sel = idx[mesh[idx] == m]
                c = tracer.vertices(int(m), tri[sel], buckets[sel])
                ng = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
                facing_away[sel] = dot3(ng, directions[rows[sel]]) > 0
        visible = np.nonzero(~facing_away)[0]
        alpha = np.zeros(len(rows), np.float32)
        if len(visible):
            layer = layer_of_sample[rows[visible]]
            surf = SurfaceHits(mesh[visible], tri[visible], u[visible], v[visible],
                               buckets[visible], directions[rows[visible]],
                               hit_seed(seed, rows[visible], layer),
                               samples.film[rows[visible]], samples.lens[rows[visible]])
            alpha[visible] = np.clip(shading.opacity(surf), 0.0, 1.0)
        keep = alpha > 0.0
        if keep.any():
            kr = rows[keep]
            records.append((kr, layer_of_sample[kr].copy(), mesh[keep], tri[keep], u[keep], v[keep],
                            (travelled[kr] + t[keep]).astype(np.float32), alpha[keep],
                            transmittance[kr].copy()))
            transmittance[kr] *= 1.0 - alpha[keep]
            layer_of_sample[kr] += 1
        # Carry on past this surface while enough light still gets through.
        go = transmittance[rows] > stop_below
        cont = rows[go]
        step = t[go] + tracer.epsilon(origins[cont] + directions[cont] * t[go][:, None])
        origins[cont] += directions[cont] * step[:, None]
        remaining[cont] -= step
        travelled[cont] += step
        active = cont[remaining[cont] > 0]
    if records:
        cols = [np.concatenate(c) for c in zip(*records)]
    else:
        cols = [np.zeros(0, np.int64)] * 4 + [np.zeros(0, np.float32)] * 5
    sample, layer, mesh, tri, u, v, dist, alpha, trans = cols
    order = np.lexsort((layer, sample))
    sample, layer = sample[order], layer[order]
    return HitLists(samples, rays, sample, layer, mesh[order], tri[order], u[order], v[order],
                    dist[order], alpha[order], trans[order], transmittance,
                    hit_seed(seed, sample, layer))


def nearest_sample_front_hits(hits: HitLists) -> np.ndarray:
    """(pixels,) int64: for each pixel, the front hit of its visibility
    sample nearest the pixel centre, or -1 where that sample hits nothing.
    Depth and id images come from it: filtering ids or depths would invent
    values."""
    samples = hits.samples
    w, h, spp = samples.width, samples.height, samples.spp
    film = samples.film.reshape(w * h, spp, 2)
    centers = np.stack([np.arange(w * h) % w + 0.5, np.arange(w * h) // w + 0.5], axis=-1)
    nearest = np.argmin(np.sum((film - centers[:, None, :]) ** 2, axis=-1), axis=1)
    sample = np.arange(w * h) * spp + nearest
    rows = np.full(w * h, -1, np.int64)
    if hits.count == 0:
        return rows
    first = np.searchsorted(hits.sample, sample)
    found = (first < hits.count) & (hits.sample[np.minimum(first, hits.count - 1)] == sample)
    rows[found] = first[found]
    return rows


def hit_depth(hits: HitLists, rows: np.ndarray, camera: Camera,
              render_origin: np.ndarray) -> np.ndarray:
    """Depth along the camera's view axis (at each sample's time) of hits."""
    s = hits.sample[rows]
    transforms = np.asarray(camera.transforms, np.float64)
    xf = transforms[np.minimum(hits.samples.time_bucket[s], len(transforms) - 1)]
    eye = xf[:, 3, :3] - render_origin
    forward = -xf[:, 2, :3] / np.linalg.norm(xf[:, 2, :3], axis=-1, keepdims=True)
    d = hits.rays.directions[s].astype(np.float64)
    lens_origin = hits.rays.origins[s] - d * hits.rays.start[s, None]
    p = lens_origin + d * hits.distance[rows, None]
    return np.sum((p - eye) * forward, axis=-1).astype(np.float32)
