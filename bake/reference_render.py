"""The reference (final-frame) renderer: what every preview is measured against.

Lighting artists judge the preview by how closely it matches the final frame
(docs/architecture.md section 5, oracle step 3), so this renderer implements the UsdLux
and UsdPreviewSurface semantics directly and simply:

1. visibility samples (S x S per pixel, `camera_rays.py`) become hit lists
   (`visibility.py`) - the module the bake reuses, so differences between
   preview and reference isolate shading approximations;
2. every hit is shaded with its material's *full* IR program in the numpy
   interpreter, inside which the lights' own IR programs sample the lights
   and cast ray-traced shadow rays (`ray_tracer.py`);
3. each sample composites its hits front to back with premultiplied colour
   (``sum T_i Ci_i``) over the dome seen through what is left;
4. the pixel filter (`pixel_filter.py`) reconstructs pixels, and the camera's
   exposure scales the result.

Per-light images come from the interpreter's light groups: shading with each
light alone, minus shading with no light, exactly, so the EXR carries one part
per light beside beauty, depth, normal and primId.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import ALL_LIGHTS, NO_LIGHTS, LightInstance, run_program
from lightspeed.specialize.light_shaders import LightProgram
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

from .hit_shading import HitShading, SurfaceHits
from .memory_estimate import check_render_memory
from .ray_tracer import RayHits, RayTracer
from .scene import Scene
from .shot_setup import SamplingSettings, prepare_shot, render_space_light, trace_shot
from .vec3 import dot3, length3
from .visibility import HitLists, hit_depth, nearest_sample_front_hits

SHADING_BATCH = 131072


@dataclass(frozen=True)
class ReferenceSettings(SamplingSettings):
    """Quality settings of a reference render (the speed/accuracy knobs): the
    sampling settings plus whether shadow rays are cast."""

    shadows: bool = True


@dataclass
class RenderResult:
    """A finished frame: images in scene-linear with the camera exposure
    applied (beauty RGBA, per-light RGB) plus depth, normal and prim id from
    the sample nearest each pixel centre."""

    width: int
    height: int
    beauty: np.ndarray
    depth: np.ndarray
    normal: np.ndarray
    prim_id: np.ndarray
    lights: dict[str, np.ndarray]
    stats: dict = field(default_factory=dict)


def zero_non_finite(image: np.ndarray) -> tuple[np.ndarray, int, tuple[int, int] | None]:
    """(``image`` with every NaN/Inf value set to 0 - in place where it is
    writeable -, how many pixels held one, the first of them (x, y) in
    scanline order or None): what a renderer does to an image before it
    hands it out, and reports."""
    bad = ~np.isfinite(image)
    if not bad.any():
        return image, 0, None
    pixels = bad.reshape(image.shape[0], image.shape[1], -1).any(axis=-1)
    row, col = (int(v) for v in np.argwhere(pixels)[0])
    if not image.flags.writeable:
        image = image.copy()
    image[bad] = 0.0
    return image, int(pixels.sum()), (col, row)


def render_reference(scene: Scene, settings: ReferenceSettings = ReferenceSettings(),
                     diagnostics: Diagnostics | None = None,
                     progress: Callable[[str, float], None] | None = None) -> RenderResult:
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    report = progress or (lambda phase, fraction: None)
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    check_render_memory(scene, settings)  # refuse, before allocating, what cannot fit
    setup = prepare_shot(scene, settings, diagnostics)
    width, height = setup.width, setup.height
    origin, tracer, services, shading = setup.origin, setup.tracer, setup.services, setup.shading
    light_programs, lights = setup.light_programs, setup.lights
    if settings.shadows:
        install_shadow_queries(services, scene, tracer, shading)
    timings["setup"] = time.perf_counter() - clock

    clock = time.perf_counter()
    report("visibility", 0.0)
    hits = trace_shot(scene, setup, settings)
    samples = hits.samples
    camera_rays, camera_seconds = tracer.rays_cast, tracer.seconds
    timings["visibility"] = time.perf_counter() - clock
    report("visibility", 1.0)

    clock = time.perf_counter()
    configs = [ALL_LIGHTS, NO_LIGHTS] + list(range(len(lights)))
    # float32 per sample: each sample sums a handful of hits.
    sample_color = {c: np.zeros((samples.count, 3), np.float32) for c in configs}
    first_normal = np.zeros((samples.count, 3), np.float32)
    _shade_hits(hits, shading, lights, sample_color, first_normal, diagnostics, report)
    _add_background(hits, scene, light_programs, origin, services, sample_color, diagnostics)
    timings["shading"] = time.perf_counter() - clock
    # Every ray cast while shading is a shadow ray (segments continued
    # through transparent occluders count as rays of their own).
    shadow_rays, shadow_seconds = tracer.rays_cast - camera_rays, tracer.seconds - camera_seconds

    clock = time.perf_counter()
    filt = settings.pixel_filter
    exposure = float(scene.camera.exposure_scale)
    coverage = 1.0 - hits.final_transmittance.astype(np.float32)
    per_sample = {"beauty": np.column_stack([sample_color[ALL_LIGHTS], coverage])}
    for i, light in enumerate(scene.lights):
        # A light's own contribution: shading with it alone minus shading
        # with no light (emission and other unlit terms belong to no light).
        per_sample[light.path] = sample_color[i] - sample_color[NO_LIGHTS]
    images = filt.resolve(samples.film, per_sample, width, height, samples.spp)
    beauty = images.pop("beauty")
    beauty[..., :3] *= exposure
    light_images = {path: (image * exposure).astype(np.float32) for path, image in images.items()}
    depth, normal, prim_id = _nearest_sample_aovs(hits, scene, tracer, first_normal)
    timings["resolve"] = time.perf_counter() - clock

    for name, image in [("beauty", beauty), *light_images.items()]:
        # The interpreter already zeroes and reports non-finite shading; this
        # guards the last steps so no NaN/Inf ever reaches a pixel unreported.
        _, count, _ = zero_non_finite(image)  # in place
        if count:
            diagnostics.warn("non-finite", scene.stage_path,
                             f"{count} pixels of {name} were NaN/Inf; set to 0")
    stats = {
        "width": width, "height": height, "samples_per_pixel": samples.spp,
        "visibility_samples": samples.count, "hits": hits.count,
        "camera_rays": camera_rays, "shadow_rays": shadow_rays,
        "camera_rays_per_second": camera_rays / max(camera_seconds, 1e-9),
        "shadow_rays_per_second": shadow_rays / max(shadow_seconds, 1e-9),
        "peak_memory_mb": _peak_memory_mb(),
        "lights": len(scene.lights), "meshes": len(scene.meshes),
        "triangles": int(sum(m.triangle_count for m in scene.meshes)),
        "motion_times": len(scene.motion_times), "seconds": timings,
    }
    return RenderResult(width, height, beauty.astype(np.float32), depth, normal, prim_id,
                        light_images, stats)


def _peak_memory_mb() -> float:
    """Peak resident memory of this process so far (Linux reports KiB)."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def install_shadow_queries(services: ShadingServices, scene: Scene, tracer: RayTracer,
                            shading: HitShading) -> None:
    """Ray-traced shadows with shadow linking and transparent occluders."""
    casts = [light.shadow_link[tracer.prim_ids] if len(tracer.prim_ids) else np.zeros(0, bool)
             for light in scene.lights]

    def opacity_at(ray_hits: RayHits, rows: np.ndarray, directions: np.ndarray,
                   buckets: np.ndarray) -> np.ndarray:
        surf = SurfaceHits(ray_hits.mesh[rows], ray_hits.triangle[rows], ray_hits.u[rows],
                           ray_hits.v[rows], buckets[rows], directions[rows],
                           np.zeros(len(rows), np.int64))
        return shading.opacity(surf)

    def trace(points: ShadingPoints, p: np.ndarray, direction: np.ndarray, tmax: np.ndarray,
              light_index: int) -> np.ndarray:
        ng = points.global_value("Ng")
        side = np.where(dot3(ng, direction) >= 0, 1.0, -1.0)[:, None]
        eps = tracer.epsilon(p)
        origin = p + ng * (side * eps[:, None])
        return tracer.transmission(origin, direction, np.maximum(tmax - eps, 0.0),
                                   points.global_value("time_bucket"), casts[light_index],
                                   shading.mesh_opaque, opacity_at)

    def shadow(points, p, target, light_index):
        p = np.asarray(p, np.float32)
        to_target = np.asarray(target, np.float32) - p
        dist = length3(to_target)
        direction = to_target / np.maximum(dist, 1e-30)[:, None]
        return trace(points, p, direction, dist * (1.0 - 1e-4), light_index)

    def shadow_dir(points, p, direction, light_index):
        p = np.asarray(p, np.float32)
        direction = np.asarray(direction, np.float32)
        return trace(points, p, direction, np.full(len(p), np.inf, np.float32), light_index)

    services.shadow = shadow
    services.shadow_dir = shadow_dir


def _shade_hits(hits: HitLists, shading: HitShading, lights: list[LightInstance],
                sample_color: dict, first_normal: np.ndarray, diagnostics: Diagnostics,
                report) -> None:
    """Run each material's surface program over its hits, compositing
    ``T * Ci`` into the samples of every light configuration."""
    if hits.count == 0:
        return
    material_of_hit = shading.mesh_material_index[hits.mesh]
    order = np.argsort(material_of_hit, kind="stable")
    boundaries = np.flatnonzero(np.diff(material_of_hit[order])) + 1
    groups = np.split(order, boundaries)
    done = 0
    n_samples = next(iter(sample_color.values())).shape[0]
    for group in groups:
        programs = shading.material_list[int(material_of_hit[group[0]])]
        for start in range(0, len(group), SHADING_BATCH):
            rows = group[start:start + SHADING_BATCH]
            points = shading.shading_points(hits.surface_hits(rows))
            result = run_program(programs.surface, points, lights=lights, light_groups=True,
                                 diagnostics=diagnostics)
            weight = hits.transmittance[rows].astype(np.float64)
            sample = hits.sample[rows]
            for config, acc in sample_color.items():
                ci = result[config]["Ci"]
                for c in range(3):
                    acc[:, c] += np.bincount(sample, weights=weight * ci[:, c], minlength=n_samples)
            front = hits.layer[rows] == 0
            first_normal[sample[front]] = result[ALL_LIGHTS]["N"][front]
            done += len(rows)
            report("shading", done / hits.count)


def _add_background(hits: HitLists, scene: Scene, light_programs: list[LightProgram],
                    origin: np.ndarray, services: ShadingServices, sample_color: dict,
                    diagnostics: Diagnostics) -> None:
    """Dome lights seen through whatever transmittance is left."""
    through = np.nonzero(hits.final_transmittance > 0)[0]
    if len(through) == 0:
        return
    for i, lp in enumerate(light_programs):
        if lp.background is None:
            continue
        n = len(through)
        zeros3 = np.zeros((n, 3), np.float32)
        points = ShadingPoints(n, {"I": hits.rays.directions[through], "P": zeros3, "N": zeros3,
                                   "Ng": zeros3, "time": np.zeros(n, np.float32),
                                   "seed": np.zeros(n, np.int64), "prim_id": np.zeros(n, np.int64)},
                               services)
        out = run_program(lp.background, points, bindings=render_space_light(lp, origin),
                          diagnostics=diagnostics)
        radiance = out["Cl"] * hits.final_transmittance[through, None]
        sample_color[ALL_LIGHTS][through] += radiance
        sample_color[i][through] += radiance


def _nearest_sample_aovs(hits: HitLists, scene: Scene, tracer: RayTracer, first_normal: np.ndarray):
    """Depth, normal and prim id of the front hit of the sample nearest each
    pixel centre (filtering ids or depths would invent values)."""
    samples = hits.samples
    w, h = samples.width, samples.height
    rows = nearest_sample_front_hits(hits)
    has_hit = rows >= 0
    depth = np.full(w * h, np.inf, np.float32)
    normal = np.zeros((w * h, 3), np.float32)
    prim_id = np.zeros(w * h, np.uint32)
    if has_hit.any():
        rows = rows[has_hit]
        depth[has_hit] = hit_depth(hits, rows, scene.camera, tracer.origin)
        normal[has_hit] = first_normal[hits.sample[rows]]
        prim_id[has_hit] = tracer.prim_ids[hits.mesh[rows]].astype(np.uint32)
    return depth.reshape(h, w), normal.reshape(h, w, 3), prim_id.reshape(h, w)
