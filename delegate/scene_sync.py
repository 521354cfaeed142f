"""Scene sync: a `Usd.Stage` becomes the immutable `Scene` snapshot.

This is the job Hydra splits between UsdImaging (the scene delegate that
reads USD) and a render delegate's Rprim/Sprim ``Sync``: walk the composed
stage once, decide what renders (purpose, visibility, instancing), and turn
each renderable prim into plain arrays in world space over the camera's
shutter.  The pieces live in their own modules; this one orders them:

1. open and check the stage (`stage_loading`), read render settings and pick
   the camera (`camera_sync`), derive the motion sample times;
2. traverse with instance proxies, so native instances render at their proxy
   paths; expand PointInstancers (their prototypes never render directly);
3. per gprim: tessellate implicit surfaces (`implicit_gprims`), triangulate
   (`mesh_topology`), resolve primvars and normals (`primvar_sync`), bind and
   sync the material (`material_sync`), split per-face GeomSubset bindings;
4. sync lights with link masks over the final prim ids (`light_sync`).

PointInstancer instances are named ``{instancer}.instance[{i}]{suffix}``
where ``i`` is the instance's index in ``protoIndices`` (not its ``ids``
value) and ``suffix`` is the prototype gprim's path relative to the
instancer (``/Protos/Ball/Geom``), or its absolute path when the prototype
lives outside the instancer.  Material-bind GeomSubsets render as separate
meshes named by the subset's path; the faces no subset claims keep the mesh's
path.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from lightspeed.bake.scene import Material, Mesh, Primvar, RenderSettings, Scene, SkippedPrim
from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.materialx_frontend import (OBJECT_POSITION_PRIMVAR,
                                                      OBJECT_TO_WORLD_PRIMVAR,
                                                      WORLD_POSITION_PRIMVAR)

from . import implicit_gprims
from .camera_sync import select_camera, shutter_interval, sync_camera, sync_render_settings
from .input_checks import non_finite_transform_error
from .light_sync import LIGHT_SCHEMAS, sync_light, unsupported_light_reason
from .material_sync import MaterialSync, binding_purposes, bound_material, material_bind_subsets
from .mesh_topology import Triangulation, read_only, triangulate
from .primvar_sync import (
    AuthoredNormals,
    ElementCounts,
    authored_normals,
    check_finite,
    smooth_vertex_normals,
    sync_primvars,
    value_rows,
    vec3_rows,
    world_normals,
)
from .mtlx_documents import substitute_mtlx_documents
from .stage_loading import check_composition, open_stage, stage_name


def sync_stage(
    stage: Usd.Stage | str | os.PathLike[str],
    *,
    frame: float | None = None,
    camera_path: str | None = None,
    resolution: tuple[int, int] | None = None,
    motion_samples: int = 1,
    material_purpose: str = "full",
    diagnostics: Diagnostics | None = None,
) -> Scene:
    """Sync ``stage`` (a stage or the path of one) into a `Scene`.

    ``frame`` defaults to the stage's start time code.  With
    ``motion_samples`` B > 1 and an open camera shutter, meshes and the
    camera are sampled at B times spread over the shutter (unless the render
    settings disable motion blur or ask for an instantaneous shutter).
    ``material_purpose`` "preview" binds preview materials first; "full"
    follows the render settings' ``materialBindingPurposes``.  Warnings go to
    ``diagnostics`` (and ``Scene.warnings``); unusable input raises
    `InputError` naming the file, prim or attribute.
    """
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    first_warning = len(diagnostics.warnings)
    if isinstance(stage, Usd.Stage):
        # A host's stage: a .mtlx arc its USD build could not read is
        # translated through its session layer, as open_stage does.
        substitute_mtlx_documents(stage, diagnostics)
        check_composition(stage, diagnostics)
    else:
        stage = open_stage(stage, diagnostics)
    if int(motion_samples) < 1:
        raise InputError(
            f"motion_samples must be at least 1 (got {motion_samples})", where="motion_samples"
        )
    builder = _SceneBuilder(
        stage,
        frame=stage.GetStartTimeCode() if frame is None else float(frame),
        camera_path=camera_path,
        resolution=resolution,
        motion_samples=int(motion_samples),
        material_purpose=material_purpose,
        diagnostics=diagnostics,
    )
    return builder.build(first_warning)


def motion_sample_times(
    frame: float, shutter: tuple[float, float], samples: int, settings: RenderSettings
) -> tuple[float, ...]:
    """The absolute times moving things are sampled at: B stratum centres
    over the shutter ``frame + open .. frame + close``, or just the frame."""
    shutter_open, shutter_close = shutter
    interval = shutter_close - shutter_open
    if (
        samples <= 1
        or interval <= 0
        or settings.disable_motion_blur
        or settings.instantaneous_shutter
    ):
        return (float(frame),)
    return tuple(
        float(frame + shutter_open + (k + 0.5) / samples * interval) for k in range(samples)
    )


class _UnrenderableError(Exception):
    """A gprim whose data cannot make a surface (reported as skipped)."""


@dataclass(frozen=True)
class _LocalGprim:
    """A gprim read in object space: what every placement of it shares (all
    instances of a prototype, every instance of a PointInstancer prototype)."""

    path: str
    source_type: str
    points: np.ndarray  # (1 or T, V, 3) object space
    topo: Triangulation  # wound as authored (right-handed)
    left_handed: bool
    normals: AuthoredNormals | None  # object space; analytic for implicit gprims
    counts: ElementCounts
    subdivision_scheme: str
    double_sided: bool
    st: np.ndarray | None = None  # generated parameterisation of implicit gprims


@dataclass(frozen=True)
class _Part:
    """One output mesh of a gprim: its triangles, material and name."""

    path: str
    triangle_mask: np.ndarray | None  # None: all triangles
    material: Material | None


@dataclass(frozen=True)
class _PrototypeGprim:
    """A gprim under a PointInstancer prototype, read once and placed at
    every instance of that prototype."""

    prim: Usd.Prim
    local: _LocalGprim
    relative: np.ndarray  # (T, 4, 4) gprim-to-prototype-root per motion time
    primvars: dict[str, Primvar]
    parts: list[_Part]


class _SceneBuilder:
    """One sync of one stage: traversal state, caches and the counters that
    end up in `Scene.stats`."""

    def __init__(
        self,
        stage: Usd.Stage,
        *,
        frame: float,
        camera_path: str | None,
        resolution: tuple[int, int] | None,
        motion_samples: int,
        material_purpose: str,
        diagnostics: Diagnostics,
    ):
        self.stage = stage
        self.name = stage_name(stage)
        self.frame = frame
        self.camera_path = camera_path
        self.diagnostics = diagnostics
        self.settings = sync_render_settings(stage, resolution, diagnostics)
        self.material_purpose = material_purpose
        self.purposes = binding_purposes(material_purpose, self.settings.material_binding_purposes)
        self.included_purposes = set(self.settings.included_purposes)
        self.motion_samples = motion_samples
        self.skipped: dict[str, SkippedPrim] = {}
        self.materials = MaterialSync(frame, diagnostics, self.skipped)
        self.meshes: list[Mesh] = []
        self.link_paths: list[str | None] = [None]
        self.local_cache: dict[str, _LocalGprim | None] = {}
        self.unrenderable: dict[str, str] = {}  # local_cache keys -> why
        self.stats: dict[str, int] = {
            "gprims": 0,
            "gprims_skipped_by_purpose": 0,
            "gprims_skipped_by_visibility": 0,
            "lights_skipped_by_purpose": 0,
            "lights_skipped_by_visibility": 0,
            "point_instancers": 0,
            "point_instances": 0,
            "point_instances_masked": 0,
            "instance_proxy_meshes": 0,
            "holes_removed": 0,
            "degenerate_faces": 0,
            "zero_area_triangles": 0,
            "concave_faces": 0,
        }

    # -- the pass --------------------------------------------------------

    def build(self, first_warning: int) -> Scene:
        items = self._traverse()
        if self.stats["gprims"] + self.stats["point_instancers"] == 0:
            # usdview shows such a stage (a shading or lighting layer) as
            # empty; so does the preview: the background and what lights it.
            self.diagnostics.warn("empty-stage", self.name,
                                  "stage has nothing to render (it has no gprims); the image "
                                  "is the background only")
        camera_prim = select_camera(self.stage, self.camera_path, self.settings, self.name)
        self.times = motion_sample_times(
            self.frame,
            shutter_interval(camera_prim, self.frame),
            self.motion_samples,
            self.settings,
        )
        self.xform_caches = [UsdGeom.XformCache(Usd.TimeCode(t)) for t in self.times]
        camera = sync_camera(camera_prim, self.frame, self.times, self.settings, self.diagnostics)

        lights = []
        for kind, prim in items:
            if kind == "gprim":
                self._sync_gprim(prim)
            elif kind == "instancer":
                self._sync_instancer(prim)
            else:
                lights.append(prim)
        up_axis = str(UsdGeom.GetStageUpAxis(self.stage))
        synced_lights = tuple(
            sync_light(prim, light_id, self.frame, self.link_paths, up_axis, self.diagnostics)
            for light_id, prim in enumerate(lights, start=1)
        )
        self.stats["meshes"] = len(self.meshes)
        self.stats["triangles"] = int(sum(m.triangle_count for m in self.meshes))
        return Scene(
            stage_path=self.name,
            frame=self.frame,
            motion_times=self.times,
            meshes=tuple(self.meshes),
            materials=dict(self.materials.materials),
            lights=synced_lights,
            camera=camera,
            render_settings=self.settings,
            prim_id_count=len(self.link_paths),
            skipped=tuple(self.skipped.values()),
            warnings=tuple(str(w) for w in self.diagnostics.warnings[first_warning:]),
            meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(self.stage)),
            up_axis=up_axis,
            time_codes_per_second=float(self.stage.GetTimeCodesPerSecond()),
            stats=dict(self.stats),
            link_paths=tuple(self.link_paths),
            material_purpose=self.material_purpose,
        )

    def _skip(self, prim: Usd.Prim, reason: str) -> None:
        """Report ``prim`` once; a second reason for the same prim (a volume
        that is also a light) joins the first."""
        path = str(prim.GetPath())
        previous = self.skipped.get(path)
        if previous is None:
            self.skipped[path] = SkippedPrim(path, prim.GetTypeName(), reason)
        elif reason not in previous.reason:
            self.skipped[path] = replace(previous, reason=f"{previous.reason}; {reason}")

    def _renders(self, prim: Usd.Prim, what: str) -> bool:
        """Purpose and visibility filtering (counted in stats, not skipped)."""
        imageable = UsdGeom.Imageable(prim)
        if imageable.ComputePurpose() not in self.included_purposes:
            self.stats[f"{what}_skipped_by_purpose"] += 1
            return False
        if imageable.ComputeVisibility(Usd.TimeCode(self.frame)) == UsdGeom.Tokens.invisible:
            self.stats[f"{what}_skipped_by_visibility"] += 1
            return False
        return True

    def _traverse(self) -> list[tuple[str, Usd.Prim]]:
        """Ordered renderable items ("gprim", "instancer", "light")."""
        items: list[tuple[str, Usd.Prim]] = []
        prototype_roots: list[Sdf.Path] = []
        iterator = iter(Usd.PrimRange.Stage(self.stage, Usd.TraverseInstanceProxies()))
        for prim in iterator:
            if prim.IsA(UsdGeom.PointInstancer):
                self.stats["point_instancers"] += 1
                prototype_roots.extend(
                    UsdGeom.PointInstancer(prim).GetPrototypesRel().GetForwardedTargets()
                )
                iterator.PruneChildren()
                if self._renders(prim, "gprims"):
                    items.append(("instancer", prim))
                continue
            reason = unsupported_light_reason(prim)
            if reason is not None:
                self._skip(prim, reason)
            if prim.IsA(UsdGeom.Gprim):
                self.stats["gprims"] += 1
                if self._renders(prim, "gprims"):
                    if (
                        prim.GetTypeName() == "Mesh"
                        or prim.GetTypeName() in implicit_gprims.IMPLICIT_TYPES
                    ):
                        items.append(("gprim", prim))
                    else:
                        self._skip(prim, f"{prim.GetTypeName()} gprims are not supported")
            elif prim.GetTypeName() in LIGHT_SCHEMAS:
                if self._renders(prim, "lights"):
                    items.append(("light", prim))
            elif prim.GetTypeName() and prim.GetPrimTypeInfo().GetSchemaType().isUnknown:
                self._skip(prim, f"unknown prim type {prim.GetTypeName()!r} (no schema registered)")
        if prototype_roots:
            items = [
                (kind, prim)
                for kind, prim in items
                if not any(prim.GetPath().HasPrefix(root) for root in prototype_roots)
            ]
        return items

    # -- gprims ----------------------------------------------------------

    def _world_transforms(self, prim: Usd.Prim) -> np.ndarray:
        return np.stack(
            [
                np.asarray(cache.GetLocalToWorldTransform(prim), dtype=np.float64)
                for cache in self.xform_caches
            ]
        )

    def _sync_gprim(self, prim: Usd.Prim) -> None:
        local = self._local_gprim(prim)
        if local is None:
            return
        instance_of = None
        if prim.IsInstanceProxy():
            instance_of = str(prim.GetPrimInPrototype().GetPath())
            self.stats["instance_proxy_meshes"] += 1
        primvars = sync_primvars(prim, local.topo, local.counts, self.frame, self.diagnostics)
        if local.source_type in implicit_gprims.IMPLICIT_TYPES:
            primvars.setdefault("st", _implicit_st(local))
        parts = self._parts(prim, local)
        self._place(
            local,
            self._world_transforms(prim),
            parts,
            primvars,
            instance_of,
            link_path=str(prim.GetPath()),
        )

    def _local_gprim(self, prim: Usd.Prim) -> _LocalGprim | None:
        """Read (or reuse) a gprim's object-space data; None when it has
        nothing to render (reported as skipped)."""
        key = str(prim.GetPrimInPrototype().GetPath() if prim.IsInstanceProxy() else prim.GetPath())
        if key in self.local_cache:
            if key in self.unrenderable:  # every instance of it is reported
                self._skip(prim, self.unrenderable[key])
            return self.local_cache[key]
        try:
            local = (
                self._read_mesh(prim) if prim.GetTypeName() == "Mesh" else self._read_implicit(prim)
            )
            if local.topo.triangle_count == 0:
                faces = local.topo.face_count
                raise _UnrenderableError(
                    "the mesh has no faces"
                    if faces == 0
                    else f"all {faces} faces are holes or degenerate"
                )
        except _UnrenderableError as reason:
            self.unrenderable[key] = f"nothing to render: {reason}"
            self._skip(prim, self.unrenderable[key])
            self.local_cache[key] = None
            return None
        if prim.HasAPI(UsdSkel.BindingAPI):
            self.diagnostics.warn(
                "approximation",
                str(prim.GetPath()),
                "skinned mesh (UsdSkel) is rendered in its authored pose without skinning",
            )
        self.local_cache[key] = local
        return local

    def _read_mesh(self, prim: Usd.Prim) -> _LocalGprim:
        mesh = UsdGeom.Mesh(prim)
        path = str(prim.GetPath())
        time = Usd.TimeCode(self.frame)
        points = self._local_points(prim)
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(time) or [], dtype=np.int64)
        indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(time) or [], dtype=np.int64)
        holes = np.asarray(mesh.GetHoleIndicesAttr().Get(time) or [], dtype=np.int64)
        topo = triangulate(counts, indices, points[0], hole_indices=holes, where=path)
        self._report_topology(path, topo)
        scheme = str(mesh.GetSubdivisionSchemeAttr().Get(time) or "none")
        if scheme != "none" and topo.triangle_count:
            self.diagnostics.warn(
                "approximation",
                path,
                f"subdivision surface ({scheme}) is rendered as its control cage "
                "with smooth normals",
            )
        element_counts = ElementCounts(
            faces=topo.face_count, points=points.shape[1], face_vertices=topo.face_vertex_count
        )
        normal_times = self.times if points.shape[0] > 1 else (self.frame,)
        return _LocalGprim(
            path=path,
            source_type="Mesh",
            points=points,
            topo=topo,
            left_handed=_left_handed(prim, time),
            normals=authored_normals(prim, normal_times, self.diagnostics),
            counts=element_counts,
            subdivision_scheme=scheme,
            double_sided=bool(mesh.GetDoubleSidedAttr().Get(time)),
        )

    def _local_points(self, prim: Usd.Prim) -> np.ndarray:
        """Object-space points at every motion time, velocities and
        accelerations applied (UsdGeomPointBased.ComputePointsAtTimes)."""
        path = str(prim.GetPath())
        attr = UsdGeom.PointBased(prim).GetPointsAttr()
        value = attr.Get(Usd.TimeCode(self.frame))
        authored = np.zeros((0, 3)) if value is None else vec3_rows(value)
        if authored is None:
            raise _UnrenderableError(
                f"points holds {type(value).__name__} values, not an array of 3-vectors"
            )
        check_finite(authored, f"{path}.points")
        for name in ("velocities", "accelerations"):
            # Checked even when the shutter is closed: an authored NaN is an
            # error whether or not this frame happens to read it.
            attr = prim.GetAttribute(name)
            motion = vec3_rows(attr.Get(Usd.TimeCode(self.frame))) if attr.HasValue() else None
            if motion is not None:
                check_finite(motion, f"{path}.{name}")
        if authored.shape[0] == 0:
            raise _UnrenderableError("the mesh has no points")
        samples = None
        if len(self.times) > 1:
            computed = UsdGeom.PointBased(prim).ComputePointsAtTimes(
                [Usd.TimeCode(t) for t in self.times], Usd.TimeCode(self.frame)
            )
            if (
                computed
                and len(computed) == len(self.times)
                and all(len(c) == len(authored) for c in computed)
            ):
                samples = np.stack([np.asarray(c, dtype=np.float64) for c in computed])
            else:
                self.diagnostics.warn(
                    "motion",
                    path,
                    "points could not be sampled over the shutter (changing point count?); "
                    "using the frame's points",
                )
        if samples is None:
            samples = authored.reshape(1, -1, 3)
        if not np.all(np.isfinite(samples)):
            raise InputError(
                "points extrapolated over the shutter are not finite", where=f"{path}.velocities"
            )
        if all(np.array_equal(samples[0], s) for s in samples[1:]):
            samples = samples[:1]
        return samples

    def _read_implicit(self, prim: Usd.Prim) -> _LocalGprim:
        path = str(prim.GetPath())
        time = Usd.TimeCode(self.frame)
        varying = any(
            a.ValueMightBeTimeVarying()
            for a in prim.GetAttributes()
            if a.GetName()
            in ("radius", "size", "height", "width", "length", "radiusTop", "radiusBottom")
        )
        times = self.times if varying and len(self.times) > 1 else (self.frame,)
        surfaces = [implicit_gprims.tessellate(prim, t) for t in times]
        left_handed = _left_handed(prim, time)
        sign = -1.0 if left_handed else 1.0  # inside-out surfaces face inward
        points = np.stack([s.points for s in surfaces])
        if all(np.array_equal(points[0], p) for p in points[1:]):
            points, surfaces = points[:1], surfaces[:1]
        triangles = surfaces[0].triangles
        topo = triangulate(
            np.full(triangles.shape[0], 3), triangles.reshape(-1), points[0], where=path
        )
        counts = ElementCounts(faces=0, points=points.shape[1], face_vertices=0, implicit=True)
        normals = AuthoredNormals(
            attribute=path,
            interpolation="vertex",
            values=tuple(sign * s.normals for s in surfaces),
            indices=None,
        )
        return _LocalGprim(
            path=path,
            source_type=prim.GetTypeName(),
            points=points,
            topo=topo,
            left_handed=left_handed,
            normals=normals,
            counts=counts,
            subdivision_scheme="none",
            double_sided=bool(UsdGeom.Gprim(prim).GetDoubleSidedAttr().Get(time)),
            st=surfaces[0].st,
        )

    def _report_topology(self, path: str, topo: Triangulation) -> None:
        for key, count, what in (
            ("holes_removed", topo.holes_removed, "hole faces removed (holeIndices)"),
            ("degenerate_faces", topo.degenerate_faces, "faces with fewer than 3 vertices skipped"),
            ("zero_area_triangles", topo.zero_area_triangles, "zero-area triangles skipped"),
            ("concave_faces", topo.concave_faces, None),
        ):
            self.stats[key] += count
            if count and what:
                self.diagnostics.warn("geometry", path, f"{count} {what}")
        if topo.invalid_hole_indices:
            self.diagnostics.warn(
                "geometry",
                f"{path}.holeIndices",
                f"{topo.invalid_hole_indices} hole indices name no face; ignored",
            )
        if topo.ear_clip_fallbacks:
            self.diagnostics.warn(
                "geometry",
                path,
                f"{topo.ear_clip_fallbacks} concave faces are not simple polygons; "
                "their triangulation may cover the outline imperfectly",
            )

    def _parts(self, prim: Usd.Prim, local: _LocalGprim) -> list[_Part]:
        """Split by material-bind GeomSubsets; one part without them."""
        own = self._material(prim)
        subsets = material_bind_subsets(prim, self.frame) if prim.GetTypeName() == "Mesh" else []
        if not subsets:
            return [_Part(str(prim.GetPath()), None, own)]
        owner = np.full(local.topo.face_count, -1, dtype=np.int64)
        for number, (_subset, faces) in reversed(list(enumerate(subsets))):
            faces = faces[(faces >= 0) & (faces < local.topo.face_count)]
            owner[faces] = number  # reversed: the first subset claiming a face wins
        triangle_owner = owner[local.topo.face_of_triangle]
        parts = []
        rest = triangle_owner < 0
        if rest.any():
            parts.append(_Part(str(prim.GetPath()), rest, own))
        for number, (subset, _faces) in enumerate(subsets):
            mask = triangle_owner == number
            if mask.any():
                parts.append(_Part(str(subset.GetPath()), mask, self._material(subset)))
        return parts

    def _material(self, prim: Usd.Prim) -> Material | None:
        material = bound_material(prim, self.purposes)
        return None if material is None else self.materials.sync(material)

    def _place(
        self,
        local: _LocalGprim,
        transforms: np.ndarray,
        parts: list[_Part],
        primvars: dict[str, Primvar],
        instance_of: str | None,
        link_path: str,
    ) -> None:
        """Emit the meshes of one placement of ``local`` under ``transforms``
        (T, 4, 4): world points, winding, normals, one Mesh per part."""
        if not np.all(np.isfinite(transforms)):
            raise non_finite_transform_error(
                self.stage.GetPrimAtPath(link_path), self.times, "world transform"
            )
        count = max(transforms.shape[0], local.points.shape[0])
        world = np.stack(
            [
                local.points[min(k, local.points.shape[0] - 1)]
                @ transforms[min(k, transforms.shape[0] - 1), :3, :3]
                + transforms[min(k, transforms.shape[0] - 1), 3, :3]
                for k in range(count)
            ]
        )
        if all(np.array_equal(world[0], w) for w in world[1:]):
            world = world[:1]
        moving = world.shape[0] > 1
        if transforms.shape[0] < world.shape[0]:
            transforms = np.repeat(transforms[:1], world.shape[0], axis=0)

        # USD winding: leftHanded flips it, and so does a mirroring transform.
        mirrored = np.linalg.det(transforms[0, :3, :3]) < 0
        topo = local.topo.rewound() if local.left_handed != mirrored else local.topo
        if topo is not local.topo:
            primvars = {name: _rewound(pv) for name, pv in primvars.items()}
        if local.normals is not None:
            # Generated normals of implicit surfaces are per generated vertex,
            # unlike authored primvars on them.
            counts = replace(local.counts, implicit=False)
            normals = world_normals(
                local.normals, transforms, moving, topo, counts, self.diagnostics
            )
        else:
            normals = None
        if normals is None and local.subdivision_scheme != "none":
            normals = smooth_vertex_normals(world, topo)
        points = read_only(world)
        if any(part.material is not None and part.material.is_materialx for part in parts):
            primvars = {**primvars, **_materialx_geometry(local, world, topo, transforms)}
        for part in parts:
            self._emit(local, part, points, topo, normals, primvars, instance_of, link_path)

    def _emit(
        self,
        local: _LocalGprim,
        part: _Part,
        points: np.ndarray,
        topo: Triangulation,
        normals: Primvar | None,
        primvars: dict[str, Primvar],
        instance_of: str | None,
        link_path: str,
    ) -> None:
        if part.triangle_mask is not None:
            topo = topo.subset(part.triangle_mask)
            normals = None if normals is None else _masked(normals, part.triangle_mask)
            primvars = {name: _masked(pv, part.triangle_mask) for name, pv in primvars.items()}
        prim_id = len(self.link_paths)
        self.link_paths.append(link_path)
        self.meshes.append(
            Mesh(
                path=part.path,
                prim_id=prim_id,
                points=points,
                triangles=topo.triangles,
                face_of_triangle=topo.face_of_triangle,
                normals=normals,
                primvars=primvars,
                material_path=None if part.material is None else part.material.path,
                double_sided=local.double_sided,
                source_type=local.source_type,
                instance_of=instance_of,
                subdivision_scheme=local.subdivision_scheme,
            )
        )

    # -- point instancers --------------------------------------------------

    def _sync_instancer(self, prim: Usd.Prim) -> None:
        instancer = UsdGeom.PointInstancer(prim)
        path = str(prim.GetPath())
        time = Usd.TimeCode(self.frame)
        prototypes = instancer.GetPrototypesRel().GetForwardedTargets()
        proto_indices = np.asarray(instancer.GetProtoIndicesAttr().Get(time) or [], dtype=np.int64)
        count = int(proto_indices.shape[0])
        if count == 0:
            return
        bad = (proto_indices < 0) | (proto_indices >= len(prototypes))
        if bad.any():
            raise InputError(
                f"protoIndices entry {int(proto_indices[np.argmax(bad)])} names none of the "
                f"{len(prototypes)} prototypes",
                where=f"{path}.protoIndices",
            )
        for attr in (
            instancer.GetPositionsAttr(),
            instancer.GetOrientationsAttr(),
            instancer.GetOrientationsfAttr(),
            instancer.GetScalesAttr(),
            instancer.GetVelocitiesAttr(),
            instancer.GetAngularVelocitiesAttr(),
            instancer.GetAccelerationsAttr(),
        ):
            values = attr.Get(time) if attr.HasValue() else None
            if values is not None and len(values):
                rows = np.asarray(
                    [
                        (v.GetReal(), *v.GetImaginary()) if hasattr(v, "GetReal") else tuple(v)
                        for v in values
                    ],
                    dtype=np.float64,
                )
                check_finite(rows, str(attr.GetPath()))
        per_time = instancer.ComputeInstanceTransformsAtTimes(
            [Usd.TimeCode(t) for t in self.times],
            time,
            UsdGeom.PointInstancer.IncludeProtoXform,
            UsdGeom.PointInstancer.IgnoreMask,
        )
        if (
            not per_time
            or len(per_time) != len(self.times)
            or any(len(x) != count for x in per_time)
        ):
            raise InputError(
                "instance transforms could not be computed (positions, orientations, scales and "
                "protoIndices must have matching lengths)",
                where=path,
            )
        instance_xforms = np.stack(
            [np.asarray(x, dtype=np.float64).reshape(count, 4, 4) for x in per_time]
        )
        mask = np.asarray(instancer.ComputeMaskAtTime(time) or [True] * count, dtype=bool)
        self.stats["point_instances"] += int(mask.sum())
        self.stats["point_instances_masked"] += int(count - mask.sum())
        instancer_world = self._world_transforms(prim)
        instancer_primvars = self._instancer_primvars(prim, count)

        # Object-space data and prototype-relative transforms, once per
        # prototype gprim.
        placements = []
        for root_path in prototypes:
            root = self.stage.GetPrimAtPath(root_path)
            placements.append(self._prototype_gprims(root, path) if root else [])

        prefix = Sdf.Path(path)
        for i in np.nonzero(mask)[0].tolist():
            for entry in placements[proto_indices[i]]:
                local, primvars = entry.local, entry.primvars
                transforms = np.einsum(
                    "tij,tjk,tkl->til", entry.relative, instance_xforms[:, i], instancer_world
                )
                gprim_path = entry.prim.GetPath()
                suffix = (
                    "/" + str(gprim_path.MakeRelativePath(prefix))
                    if gprim_path.HasPrefix(prefix)
                    else str(gprim_path)
                )
                # Per-instance values override the prototype's constant ones.
                instance_primvars = dict(primvars)
                for name, (type_name, values) in instancer_primvars.items():
                    current = instance_primvars.get(name)
                    if current is None or current.interpolation == "constant":
                        instance_primvars[name] = _constant(
                            name, type_name, values[i : i + 1], local.topo.triangle_count
                        )
                instance_path = f"{path}.instance[{i}]{suffix}"
                renamed = [
                    replace(part, path=instance_path + part.path[len(str(gprim_path)) :])
                    for part in entry.parts
                ]
                self._place(
                    local,
                    transforms,
                    renamed,
                    instance_primvars,
                    instance_of=str(gprim_path),
                    link_path=str(gprim_path),
                )

    def _prototype_gprims(self, root: Usd.Prim, instancer_path: str) -> list[_PrototypeGprim]:
        """The renderable gprims under one prototype, each with its object
        data, its transform relative to the prototype root per motion time,
        primvars and material parts.  Visibility and purpose are judged
        inside the prototype (its ancestors above the root do not count)."""
        result = []
        iterator = iter(Usd.PrimRange(root, Usd.TraverseInstanceProxies()))
        for prim in iterator:
            if _authored_invisible(prim, self.frame):
                iterator.PruneChildren()
                self.stats["gprims_skipped_by_visibility"] += 1 if prim.IsA(UsdGeom.Gprim) else 0
                continue
            if prim.IsA(UsdGeom.PointInstancer):
                self._skip(
                    prim,
                    "nested PointInstancers are not supported "
                    f"(inside a prototype of {instancer_path})",
                )
                iterator.PruneChildren()
                continue
            if prim.GetTypeName() in LIGHT_SCHEMAS:
                self._skip(
                    prim,
                    f"lights inside PointInstancer prototypes are not supported ({instancer_path})",
                )
                continue
            reason = unsupported_light_reason(prim)
            if reason is not None:
                self._skip(prim, reason)
            if not prim.IsA(UsdGeom.Gprim):
                continue
            self.stats["gprims"] += 1
            if _purpose_within(prim, root) not in self.included_purposes:
                self.stats["gprims_skipped_by_purpose"] += 1
                continue
            if (
                prim.GetTypeName() != "Mesh"
                and prim.GetTypeName() not in implicit_gprims.IMPLICIT_TYPES
            ):
                self._skip(prim, f"{prim.GetTypeName()} gprims are not supported")
                continue
            local = self._local_gprim(prim)
            if local is None:
                continue
            relative = (
                np.stack(
                    [
                        np.asarray(cache.ComputeRelativeTransform(prim, root)[0], dtype=np.float64)
                        for cache in self.xform_caches
                    ]
                )
                if prim != root
                else np.repeat(np.eye(4)[None], len(self.times), axis=0)
            )
            primvars = sync_primvars(prim, local.topo, local.counts, self.frame, self.diagnostics)
            if local.source_type in implicit_gprims.IMPLICIT_TYPES:
                primvars.setdefault("st", _implicit_st(local))
            result.append(
                _PrototypeGprim(prim, local, relative, primvars, self._parts(prim, local))
            )
        return result

    def _instancer_primvars(self, prim: Usd.Prim, count: int) -> dict[str, tuple[str, np.ndarray]]:
        """Per-instance primvars on a PointInstancer (vertex/varying, one
        element per instance): each instance sees its element as constant."""
        result = {}
        for primvar in UsdGeom.PrimvarsAPI(prim).GetPrimvarsWithValues():
            if str(primvar.GetInterpolation()) not in ("vertex", "varying"):
                continue
            where = str(primvar.GetAttr().GetPath())
            values = value_rows(primvar.ComputeFlattened(Usd.TimeCode(self.frame)))
            if values is None:
                continue
            check_finite(values, where)
            if values.shape[0] != count:
                self.diagnostics.warn(
                    "primvar",
                    where,
                    f"per-instance primvar has {values.shape[0]} elements for {count} "
                    "instances; skipped",
                )
                continue
            result[str(primvar.GetPrimvarName())] = (str(primvar.GetTypeName().scalarType), values)
        return result


def _left_handed(prim: Usd.Prim, time: Usd.TimeCode) -> bool:
    return UsdGeom.Gprim(prim).GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded


def _authored_invisible(prim: Usd.Prim, frame: float) -> bool:
    attr = UsdGeom.Imageable(prim).GetVisibilityAttr() if prim.IsA(UsdGeom.Imageable) else None
    return bool(attr) and attr.Get(Usd.TimeCode(frame)) == UsdGeom.Tokens.invisible


def _purpose_within(prim: Usd.Prim, root: Usd.Prim) -> str:
    """A prim's purpose computed no higher than ``root``: the nearest authored
    purpose on the way up, else "default"."""
    current = prim
    while current:
        if current.IsA(UsdGeom.Imageable):
            attr = UsdGeom.Imageable(current).GetPurposeAttr()
            if attr.HasAuthoredValue():
                return str(attr.Get())
        if current == root:
            break
        current = current.GetParent()
    return "default"


def _implicit_st(local: _LocalGprim) -> Primvar:
    """The generated ``st`` of an implicit surface (vertex interpolation)."""
    return Primvar(
        name="st",
        interpolation="vertex",
        type_name="texCoord2f",
        values=read_only(np.asarray(local.st, dtype=np.float32)),
        corner_index=local.topo.triangles,
    )


def _constant(name: str, type_name: str, value: np.ndarray, triangles: int) -> Primvar:
    return Primvar(
        name=name,
        interpolation="constant",
        type_name=type_name,
        values=read_only(value.astype(np.float32)),
        corner_index=read_only(np.zeros((triangles, 3), dtype=np.int64)),
    )


def _rewound(primvar: Primvar) -> Primvar:
    return replace(primvar, corner_index=read_only(primvar.corner_index[:, [0, 2, 1]]))


def _masked(primvar: Primvar, mask: np.ndarray) -> Primvar:
    return replace(primvar, corner_index=read_only(primvar.corner_index[mask]))


def _materialx_geometry(local: _LocalGprim, world: np.ndarray, topo: Triangulation,
                        transforms: np.ndarray) -> dict[str, Primvar]:
    """The geometric properties MaterialX nodes read that a shading point does
    not carry (`materialx_frontend.GEOMETRY_PRIMVARS`): world- and
    object-space position, per point, interpolated like any vertex primvar,
    and the object-to-world matrix as a constant primvar (one row, per
    motion time), from which the front-end also takes normals, tangents and
    view directions back to object space."""
    def per_point(name: str, values: np.ndarray) -> Primvar:
        values = np.asarray(values, np.float32)
        values = values[0] if values.ndim == 3 and values.shape[0] == 1 else values
        return Primvar(name, "vertex", "point3f", read_only(values), topo.triangles)

    matrices = np.asarray(transforms, np.float32).reshape(-1, 1, 16)
    matrices = matrices[0] if all(np.array_equal(matrices[0], m) for m in matrices[1:]) \
        else matrices
    corners = np.zeros_like(topo.triangles)
    return {
        WORLD_POSITION_PRIMVAR: per_point(WORLD_POSITION_PRIMVAR, world),
        OBJECT_POSITION_PRIMVAR: per_point(OBJECT_POSITION_PRIMVAR, local.points),
        OBJECT_TO_WORLD_PRIMVAR: Primvar(OBJECT_TO_WORLD_PRIMVAR, "constant", "matrix4d",
                                         read_only(matrices), corners),
    }
