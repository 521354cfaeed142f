"""From ray hits to shading points: what a shader sees at a surface hit.

For every hit (mesh, triangle, barycentrics, time bucket) this module builds
the globals of the shading IR - P, N, Ng, I, time, seed, prim_id - their
screen-space derivatives from ray differentials, and a primvar source that
interpolates any primvar (and its derivative) with the mesh's own
interpolation (`bake/scene.py`: one corner-index gather serves them all).

Derivatives follow RenderMan's Du/Dv idea: the rays through the neighbouring
visibility sample positions (one sample spacing away in x and in y) are
intersected with the hit's tangent plane; the difference in position gives
dP/dx, dP/dy, and solving ``dP = db1 e1 + db2 e2`` gives the barycentric
derivatives that carry to every primvar.  Texture lookups use them as their
filter footprint.

It also evaluates opacity at arbitrary hits (visibility's hit lists and
shadow rays through transparent surfaces) with each material's opacity
program.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightspeed.specialize.interpreter import run_program
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.usdshade_frontend import FALLBACK_MATERIAL_PATH, MaterialPrograms

from .camera_rays import camera_rays
from .ray_tracer import RayTracer
from .scene import Camera, Mesh, Scene
from .vec3 import dot3, unit3

MAX_DERIVATIVE = 1e3  # footprints past this (grazing silhouettes) are clamped


@dataclass
class SurfaceHits:
    """A batch of surface hits with what is needed to shade them.

    ``film``/``lens`` locate the visibility sample each hit came from (used
    for ray differentials); ``film`` None means no footprint (shadow-ray
    occluders), so texture lookups read the finest level.
    """

    mesh: np.ndarray
    triangle: np.ndarray
    u: np.ndarray
    v: np.ndarray
    bucket: np.ndarray
    direction: np.ndarray
    seed: np.ndarray
    film: np.ndarray | None = None
    lens: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.mesh.shape[0])

    def take(self, rows: np.ndarray) -> "SurfaceHits":
        pick = lambda a: None if a is None else a[rows]  # noqa: E731
        return SurfaceHits(self.mesh[rows], self.triangle[rows], self.u[rows], self.v[rows],
                           self.bucket[rows], self.direction[rows], self.seed[rows],
                           pick(self.film), pick(self.lens))


class HitPrimvars:
    """Interpolates primvars at hits, grouped by mesh (a Python loop over the
    meshes in the batch, vectorized within each)."""

    def __init__(self, scene: Scene, hits: SurfaceHits, groups: dict[int, np.ndarray],
                 corners: np.ndarray, db: tuple[np.ndarray, np.ndarray] | None):
        self.scene = scene
        self.hits = hits
        self.groups = groups
        self.corners = corners
        self.db = db

    def _weights(self, rows: np.ndarray) -> np.ndarray:
        u, v = self.hits.u[rows], self.hits.v[rows]
        return np.stack([1.0 - u - v, u, v], axis=-1).astype(np.float32)

    def _corner_values(self, name: str, width: int, mesh_index: int, rows: np.ndarray):
        mesh = self.scene.meshes[mesh_index]
        pv = mesh.primvars.get(name)
        if pv is None:
            return None
        idx = pv.corner_index[self.hits.triangle[rows]]  # (r, 3)
        values = pv.values
        if pv.time_varying:
            b = np.minimum(self.hits.bucket[rows], values.shape[0] - 1)
            corner = values[b[:, None], idx]
        else:
            corner = values[idx]
        corner = corner.astype(np.float32).reshape(len(rows), 3, -1)
        have = corner.shape[-1]
        if have < width:
            pad = np.zeros((len(rows), 3, width - have), np.float32)
            if width == 4 and have == 3:
                pad[...] = 1.0
            corner = np.concatenate([corner, pad], axis=-1)
        return corner[..., :width]

    def primvar(self, name: str, width: int):
        values = np.zeros((self.hits.count, width), np.float32)
        found = np.zeros(self.hits.count, bool)
        for mesh_index, rows in self.groups.items():
            corner = self._corner_values(name, width, mesh_index, rows)
            if corner is None:
                continue
            values[rows] = np.einsum("rc,rck->rk", self._weights(rows), corner)
            found[rows] = True
        if not found.any():
            return None
        return (values[:, 0] if width == 1 else values), found

    def primvar_derivative(self, name: str, width: int, axis: int):
        if self.db is None:
            return None
        d = np.zeros((self.hits.count, width), np.float32)
        db = self.db[axis]
        for mesh_index, rows in self.groups.items():
            corner = self._corner_values(name, width, mesh_index, rows)
            if corner is None:
                continue
            d[rows] = ((corner[:, 1] - corner[:, 0]) * db[rows, 0:1]
                       + (corner[:, 2] - corner[:, 0]) * db[rows, 1:2])
        return d[:, 0] if width == 1 else d

    def surface_tangent(self, varname: str, axis: int) -> np.ndarray:
        """dP/d(primvar component ``axis``) on each hit's triangle: with
        E = [p1-p0, p2-p0] and D the primvar's edge differences, E D^-1."""
        e1 = self.corners[:, 1] - self.corners[:, 0]
        e2 = self.corners[:, 2] - self.corners[:, 0]
        out = np.zeros((self.hits.count, 3), np.float32)
        have = np.zeros(self.hits.count, bool)
        for mesh_index, rows in self.groups.items():
            corner = self._corner_values(varname, 2, mesh_index, rows)
            if corner is None:
                continue
            ds1, ds2 = corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0]
            det = ds1[:, 0] * ds2[:, 1] - ds2[:, 0] * ds1[:, 1]
            ok = np.abs(det) > 1e-20
            safe = np.where(ok, det, 1.0)
            # Inverse of [[ds1.s, ds2.s], [ds1.t, ds2.t]].
            if axis == 0:
                c1, c2 = ds2[:, 1] / safe, -ds1[:, 1] / safe
            else:
                c1, c2 = -ds2[:, 0] / safe, ds1[:, 0] / safe
            t = e1[rows] * c1[:, None] + e2[rows] * c2[:, None]
            out[rows] = np.where(ok[:, None], t, 0.0)
            have[rows] = ok
        if (~have).any():
            # No usable parameterisation: any tangent perpendicular to Ng.
            ng = np.cross(e1, e2)
            helper = np.where(np.abs(ng[:, :1]) > 0.9 * np.linalg.norm(ng, axis=1, keepdims=True),
                              [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
            t = np.cross(helper, ng) if axis == 1 else np.cross(ng, np.cross(helper, ng))
            out[~have] = t[~have]
        return out


class HitShading:
    """Builds shading points for hits and evaluates materials on them.

    ``footprint`` is the spacing, in pixels, of the ray differentials that
    size texture filters: one visibility sample spacing (``1/samples``) by
    default, a shading cell's side for the bake's shading samples.
    """

    def __init__(self, scene: Scene, tracer: RayTracer, materials: dict[str | None, MaterialPrograms],
                 services: ShadingServices, camera: Camera, width: int, height: int,
                 samples: int, depth_of_field: bool, footprint: float | None = None):
        self.scene = scene
        self.tracer = tracer
        self.materials = materials
        self.services = services
        self.camera = camera
        self.width, self.height = width, height
        self.sample_spacing = footprint if footprint is not None else 1.0 / samples
        self.depth_of_field = depth_of_field
        self.motion_times = np.asarray(scene.motion_times, np.float32)
        self.mesh_material = [materials.get(m.material_path) or materials[None] for m in scene.meshes]
        self.mesh_opaque = np.array([mp.opaque or _display_opaque(mp, mesh)
                                     for mp, mesh in zip(self.mesh_material, scene.meshes)],
                                    dtype=bool)
        # Materials numbered so hits can be grouped by array ops.
        self.material_list: list[MaterialPrograms] = []
        index_of: dict[int, int] = {}
        for mp in self.mesh_material:
            if id(mp) not in index_of:
                index_of[id(mp)] = len(self.material_list)
                self.material_list.append(mp)
        self.mesh_material_index = np.array([index_of[id(mp)] for mp in self.mesh_material],
                                            dtype=np.int64)

    # ------------------------------------------------------------- points
    def shading_points(self, hits: SurfaceHits) -> ShadingPoints:
        n = hits.count
        corners = np.zeros((n, 3, 3), np.float32)
        normals = np.zeros((n, 3), np.float32)
        groups = {int(m): np.nonzero(hits.mesh == m)[0] for m in np.unique(hits.mesh)}
        for mesh_index, rows in groups.items():
            corners[rows] = self.tracer.vertices(mesh_index, hits.triangle[rows], hits.bucket[rows])
        e1 = corners[:, 1] - corners[:, 0]
        e2 = corners[:, 2] - corners[:, 0]
        w = np.stack([1.0 - hits.u - hits.v, hits.u, hits.v], axis=-1).astype(np.float32)
        p = np.einsum("nc,nck->nk", w, corners)
        ng = _unit(np.cross(e1, e2))
        for mesh_index, rows in groups.items():
            mesh = self.scene.meshes[mesh_index]
            if mesh.normals is None:
                normals[rows] = ng[rows]
                continue
            idx = mesh.normals.corner_index[hits.triangle[rows]]
            vals = mesh.normals.values
            if mesh.normals.time_varying:
                b = np.minimum(hits.bucket[rows], vals.shape[0] - 1)
                corner_n = vals[b[:, None], idx]
            else:
                corner_n = vals[idx]
            normals[rows] = np.einsum("rc,rck->rk", w[rows], corner_n.astype(np.float32))
        normals = _unit(normals)
        bad = ~np.isfinite(normals).all(axis=1) | (np.abs(normals).sum(axis=1) == 0)
        normals[bad] = ng[bad]
        prim_id = self.tracer.prim_ids[hits.mesh]
        globals_ = {
            "P": p, "N": normals, "Ng": ng, "I": _unit(hits.direction.astype(np.float32)),
            "time": self.motion_times[np.minimum(hits.bucket, len(self.motion_times) - 1)],
            "seed": hits.seed.astype(np.int64), "prim_id": prim_id,
            "time_bucket": hits.bucket.astype(np.int64),
        }
        derivatives, db = self._differentials(hits, p, ng, e1, e2)
        source = HitPrimvars(self.scene, hits, groups, corners, db)
        return ShadingPoints(n, globals_, self.services, source, derivatives)

    def _differentials(self, hits: SurfaceHits, p, ng, e1, e2):
        if hits.film is None:
            return {}, None
        derivatives = {}
        db = []
        g11, g12, g22 = dot3(e1, e1), dot3(e1, e2), dot3(e2, e2)
        det = g11 * g22 - g12 * g12
        safe = np.where(np.abs(det) > 1e-30, det, 1.0)
        for axis in (0, 1):
            film = hits.film.copy()
            film[:, axis] += self.sample_spacing
            rays = camera_rays(self.camera, film, hits.lens, hits.bucket, self.width, self.height,
                               self.tracer.origin, self.depth_of_field)
            denom = dot3(ng, rays.directions)
            safe_denom = np.where(np.abs(denom) > 1e-8, denom, 1e-8)
            t = dot3(ng, p - rays.origins) / safe_denom
            dp = rays.origins + rays.directions * t[:, None] - p
            limit = MAX_DERIVATIVE * self.tracer.epsilon(p)[:, None] / 2e-5
            dp = np.clip(dp, -limit, limit).astype(np.float32)
            derivatives[("P", axis)] = dp
            r1, r2 = dot3(e1, dp), dot3(e2, dp)
            db.append(np.stack([(g22 * r1 - g12 * r2) / safe, (g11 * r2 - g12 * r1) / safe],
                               axis=-1).astype(np.float32))
        return derivatives, (db[0], db[1])

    # ------------------------------------------------------------ opacity
    def opacity(self, hits: SurfaceHits) -> np.ndarray:
        """Compositing opacity at each hit (1 for statically opaque materials)."""
        alpha = np.ones(hits.count, np.float32)
        if hits.count == 0:
            return alpha
        material_of_hit = self.mesh_material_index[hits.mesh]
        for key in np.unique(material_of_hit):
            programs = self.material_list[int(key)]
            if programs.opaque:
                continue
            rows = np.nonzero((material_of_hit == key) & ~self.mesh_opaque[hits.mesh])[0]
            if len(rows) == 0:
                continue
            points = self.shading_points(hits.take(rows))
            out = run_program(programs.opacity, points, diagnostics=self.services.diagnostics)
            alpha[rows] = out["Oi"]
        return alpha


def _display_opaque(programs: MaterialPrograms, mesh: Mesh) -> bool:
    """Whether Hydra's fallback material is opaque on this mesh: its opacity
    is the ``displayOpacity`` primvar, 1 where the mesh has none."""
    if programs.path != FALLBACK_MATERIAL_PATH:
        return False
    opacity = mesh.primvars.get("displayOpacity")
    return opacity is None or bool(np.all(np.asarray(opacity.values) >= 1.0))


def _unit(v: np.ndarray) -> np.ndarray:
    return unit3(np.asarray(v, np.float32))
