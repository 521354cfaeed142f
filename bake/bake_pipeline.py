"""The bake, end to end: a frozen Scene in, a `ShotBake` out.

Paper chapters 3.4 and 4, docs/architecture.md sections 3.4-3.5.  Read `bake_shot`
top to bottom; each step is one module:

1. visibility (`visibility.py`): the reference renderer's camera samples and
   hit lists, with the same settings and seed, so preview and reference see
   the very same hits;
2. shading samples (`shading_samples.py`): hits grouped by prim, smooth
   region and shading cell;
3. the indirect framebuffer (`indirect_framebuffer.py`), built before any
   shading so unreferenced shading samples are culled before they cost
   anything;
4. the deep framebuffer (`deep_framebuffer.py`): per material, the static
   program of its specialization over its shading samples, compression, and
   the dynamic GLSL regenerated from the compressed layout;
5. shadow geometry (`shadow_geometry.py`) and the graph description.

`BakeContext` keeps what the CPU resolve (`cpu_resolve.py`) needs to shade
the same shading samples with the full programs - the oracle of the preview.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from lightspeed.specialize.cache_compression import compress
from lightspeed.specialize.channel_layout import ChannelLayout
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir import VECTOR
from lightspeed.specialize.light_shaders import LightProgram
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.specializer import SpecializedProgram, check_editable_globs, specialize
from lightspeed.specialize.usdshade_frontend import MaterialPrograms

from .deep_framebuffer import BACKGROUND, DeepFramebuffer, DeepFramebufferBlock
from .hit_shading import HitShading
from .indirect_framebuffer import CulledSamples, build_indirect_framebuffer
from .input_hashes import content_hash
from .memory_estimate import check_bake_memory
from .ray_tracer import RayTracer
from .reference_render import install_shadow_queries
from .scene import Scene
from .scene_requirements import RECORD_KEY, bake_record
from .shading_samples import ShadingSamples, group_shading_samples, reference_bucket
from .shadow_geometry import ShadowGeometry
from .shot_bake import BakeSettings, MaterialShaders, ShotBake
from .shot_setup import prepare_shot, trace_shot
from .specialization import LightVariant, file_stem, light_variants
from .visibility import HitLists

SHADING_BATCH = 131072
GRAPH_FORMAT = 1
BAKE_ID_CHARS = 8  # of the identity hash in a bake's name


@dataclass
class MaterialBake:
    """One material's part of the bake: its programs, its specialization
    compressed for this frame, and its rows in the deep framebuffer."""

    name: str
    programs: MaterialPrograms
    specialized: SpecializedProgram  # compressed: the dynamic program reads `block`
    block: DeepFramebufferBlock
    representative: np.ndarray  # hit rows shaded for the block's samples


@dataclass
class BakeContext:
    """What the bake saw, kept in memory for the CPU resolve: the hit lists,
    the shading samples after culling, the shading of their representative
    hits, the lights in render space and every material's bake."""

    scene: Scene
    settings: BakeSettings
    hits: HitLists
    shading_samples: ShadingSamples
    shading: HitShading
    services: ShadingServices
    light_programs: list[LightProgram]
    lights: list[LightInstance]
    materials: list[MaterialBake]
    background_directions: np.ndarray  # (background samples, 3) float32
    background_samples: np.ndarray  # their shading sample ids
    timings: dict[str, float] = field(default_factory=dict)


def bake_shot(scene: Scene, settings: BakeSettings = BakeSettings(),
              diagnostics: Diagnostics | None = None,
              progress: Callable[[str, float], None] | None = None
              ) -> tuple[ShotBake, BakeContext]:
    """Bake ``scene`` (a shot: camera, geometry and materials frozen)."""
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    report = progress or (lambda phase, fraction: None)
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    width, height = settings.resolution or scene.render_settings.resolution
    if width <= 0 or height <= 0:
        raise LightspeedError(f"{scene.stage_path}: resolution {width}x{height} is empty")
    check_bake_memory(scene, settings)  # refuse, before allocating, what cannot fit
    # Visibility is set up and traced exactly as the reference renderer does it.
    setup = prepare_shot(scene, settings, diagnostics)
    origin, tracer, services = setup.origin, setup.tracer, setup.services
    light_programs, lights = setup.light_programs, setup.lights
    timings["setup"] = time.perf_counter() - clock

    clock = time.perf_counter()
    report("visibility", 0.0)
    hits = trace_shot(scene, setup, settings)
    if hits.count == 0 and len(scene.meshes):
        diagnostics.warn("empty-view", scene.camera.path, "the camera sees no geometry; the "
                         "bake holds the background only")
    timings["visibility"] = time.perf_counter() - clock
    report("visibility", 1.0)

    clock = time.perf_counter()
    grouped = group_shading_samples(hits, scene, tracer, setup.shading.mesh_material_index,
                                    settings.shading_rate)
    timings["shading_samples"] = time.perf_counter() - clock

    clock = time.perf_counter()
    ifb, culled = build_indirect_framebuffer(hits, grouped, settings.pixel_filter, scene.camera,
                                             origin, tracer.prim_ids)
    kept = _cull(grouped, culled)
    timings["indirect_framebuffer"] = time.perf_counter() - clock

    clock = time.perf_counter()
    footprint = max(settings.shading_rate, 1.0 / settings.samples)
    shading = HitShading(scene, tracer, setup.materials, services, scene.camera, width, height,
                         settings.samples, setup.depth_of_field, footprint=footprint)
    check_editable_globs([m.surface for m in shading.material_list], settings.editable,
                         diagnostics)
    material_bakes = []
    for index, programs in enumerate(shading.material_list):
        ids = np.flatnonzero(kept.material == index)
        if len(ids) == 0:
            continue
        material_bakes.append(_bake_material(programs, ids, kept.representative[ids], hits,
                                             shading, settings, diagnostics))
        report("deep framebuffer", len(material_bakes) / len(shading.material_list))
    domes = [i for i, light in enumerate(scene.lights)
             if light.type == "dome" and light.param("shadow:enable", True)]
    if domes:
        # Ray-cast queries on a copy: the programs run later on the bake's
        # own services (the CPU preview) stay unshadowed, as documented.
        tracing = replace(services)
        install_shadow_queries(tracing, scene, tracer, shading)
        for material in material_bakes:
            material.block.dome_visibility = _dome_visibility(material, hits, shading,
                                                              tracing, domes[0])
    background_samples = np.arange(kept.surface_count, kept.count, dtype=np.int64)
    background_directions = hits.rays.directions[kept.background_representative]
    blocks = [m.block for m in material_bakes]
    if len(background_samples):
        blocks.append(_background_block(background_samples, background_directions))
    dfb = DeepFramebuffer(blocks, kept.count)
    timings["deep_framebuffer"] = time.perf_counter() - clock

    shadow_geometry = _shadow_geometry(scene, tracer, shading)
    clock = time.perf_counter()
    variants = light_variants(scene, settings.light_samples, diagnostics)
    shaders = {m.name: _material_shaders(m, variants, services) for m in material_bakes}
    timings["glsl"] = time.perf_counter() - clock

    context = BakeContext(scene, settings, hits, kept, shading, services, light_programs,
                          lights, material_bakes, background_directions, background_samples,
                          timings)
    stats = _statistics(hits, grouped, kept, ifb, material_bakes, width, height, timings)
    stats[RECORD_KEY] = bake_record(context)  # what the scene uses (scene_requirements.py)
    bake = ShotBake(
        name=bake_name(scene, settings, (width, height)),
        stage_path=scene.stage_path, camera_path=scene.camera.path, frame=scene.frame,
        width=width, height=height, settings=settings, render_origin=origin,
        exposure_scale=float(scene.camera.exposure_scale), dfb=dfb, ifb=ifb,
        shadow_geometry=shadow_geometry, shaders=shaders,
        light_variants={v.key: [lp.path for lp in v.lights] for v in variants},
        graph=_graph_description(scene, dfb, variants), input_hashes={}, stats=stats)
    return bake, context


def bake_identity(scene: Scene, settings: BakeSettings, resolution: tuple[int, int]) -> dict:
    """Everything that makes one bake of a shot another bake: the camera,
    the image, the frame and its motion times, the material binding purpose
    and every `BakeSettings` field (samples, seed, light samples, filter and
    its width, opacity threshold, depth of field, shading rate, editable
    globs).  Bakes that differ in any of these live side by side; what the
    stage says (geometry, materials, textures) is not identity but freshness
    (`input_hashes`): a change there makes the same bake stale."""
    return {"camera": scene.camera.path, "resolution": [int(r) for r in resolution],
            "frame": float(scene.frame),
            "motion_times": [float(t) for t in scene.motion_times],
            "material_purpose": scene.material_purpose, "settings": settings.as_dict()}


def bake_name(scene: Scene, settings: BakeSettings, resolution: tuple[int, int]) -> str:
    """A readable name - camera, image size, samples, shading rate - ending
    in a hash of the whole `bake_identity`, so no two bakes that differ in
    anything share a name."""
    camera = file_stem(scene.camera.path).replace(".", "_")
    rate = f"{settings.shading_rate:g}".replace(".", "p")
    identity = content_hash(bake_identity(scene, settings, resolution))[:BAKE_ID_CHARS]
    return f"{camera}_{resolution[0]}x{resolution[1]}_s{settings.samples}_r{rate}_{identity}"


# ---------------------------------------------------------------- steps

def _cull(grouped: ShadingSamples, culled: CulledSamples) -> ShadingSamples:
    """The shading samples the indirect framebuffer references, renumbered
    in order (so each material's ids stay contiguous); -1 marks hits and
    visibility samples whose shading sample was culled."""
    def renumber(ids: np.ndarray) -> np.ndarray:
        return np.where(ids >= 0, culled.new_id[np.maximum(ids, 0)], -1)

    surface = culled.referenced[:grouped.surface_count]
    background = culled.referenced[grouped.surface_count:]
    return ShadingSamples(grouped.rate, grouped.per_sample, renumber(grouped.of_hit),
                          grouped.representative[surface], grouped.material[surface],
                          renumber(grouped.background_of_sample),
                          grouped.background_representative[background])


def _bake_material(programs: MaterialPrograms, ids: np.ndarray, representative: np.ndarray,
                   hits: HitLists, shading: HitShading, settings: BakeSettings,
                   diagnostics: Diagnostics) -> MaterialBake:
    """Run the material's static program over its shading samples, compress
    its cache for this frame and pack the deep framebuffer block."""
    specialized = specialize(programs.surface, settings.editable, diagnostics=diagnostics)
    chunks: dict[str, list[np.ndarray]] = {}
    for start in range(0, len(representative), SHADING_BATCH):
        rows = representative[start:start + SHADING_BATCH]
        points = shading.shading_points(hits.surface_hits(rows))
        out = run_program(specialized.static, points, diagnostics=diagnostics)
        for name in specialized.layout.channels:
            chunks.setdefault(name, []).append(np.asarray(out[name]))
    channels = {name: np.concatenate(parts) for name, parts in chunks.items()}
    compressed, stats = compress(specialized, channels)
    floats, ints = compressed.layout.pack(channels, len(ids))
    prim_id = shading.tracer.prim_ids[hits.mesh[representative]].astype(np.int32)
    block = DeepFramebufferBlock(programs.path, ids.astype(np.int32), prim_id, compressed.layout,
                                 floats, ints, stats.as_dict())
    return MaterialBake(programs.path, programs, compressed, block, representative)


DOME_VISIBILITY_RAYS = 16


def _dome_visibility(material: "MaterialBake", hits: HitLists, shading: HitShading,
                     services: ShadingServices, dome_index: int) -> np.ndarray:
    """Per shading sample, the cosine-weighted fraction of the hemisphere
    around its (viewer-facing) normal that the dome's shadow rays reach -
    the occlusion the preview's dome applies, since no shadow map can hold
    a light from every direction (paper 6.1 leaves environment shadows out)."""
    out = np.empty(material.block.rows, np.float32)
    u = (np.arange(DOME_VISIBILITY_RAYS) + 0.5) / DOME_VISIBILITY_RAYS  # stratified in u
    golden = np.mod(np.arange(DOME_VISIBILITY_RAYS) * 0.6180339887, 1.0)
    for start in range(0, material.block.rows, SHADING_BATCH):
        rows = material.representative[start:start + SHADING_BATCH]
        points = shading.shading_points(hits.surface_hits(rows))
        p = points.global_value("P")
        n = points.global_value("N")
        facing = np.where(np.sum(n * points.global_value("I"), axis=1) > 0, -1.0, 1.0)
        n = (n * facing[:, None]).astype(np.float64)
        t = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t = np.cross(n, t)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        b = np.cross(n, t)
        # A per-sample rotation of the pattern (from its seed) decorrelates
        # neighbours; cosine-weighted directions (Malley).
        spin = (np.asarray(points.global_value("seed"), np.int64) % 9973) / 9973.0
        visible = np.zeros(len(rows), np.float64)
        for k in range(DOME_VISIBILITY_RAYS):
            r, phi = np.sqrt(u[k]), 2.0 * np.pi * np.mod(golden[k] + spin, 1.0)
            d = (t * (r * np.cos(phi))[:, None] + b * (r * np.sin(phi))[:, None]
                 + n * np.sqrt(max(1.0 - u[k], 0.0)))
            visible += services.shadow_dir(points, p, d.astype(np.float32), dome_index)
        out[start:start + len(rows)] = visible / DOME_VISIBILITY_RAYS
    return out


def _background_block(ids: np.ndarray, directions: np.ndarray) -> DeepFramebufferBlock:
    """The background's block: each sample's view direction, which is all a
    dome light needs to shade what the camera sees of it."""
    layout = ChannelLayout.build([("global:I", VECTOR)])
    floats, ints = layout.pack({"global:I": directions.astype(np.float32)}, len(ids))
    return DeepFramebufferBlock(BACKGROUND, ids.astype(np.int32), np.zeros(len(ids), np.int32),
                                layout, floats, ints, {})


def _material_shaders(material: MaterialBake, variants: list[LightVariant],
                      services: ShadingServices) -> MaterialShaders:
    from lightspeed.specialize.glsl_codegen import generate_shader

    sp = material.specialized
    stem = file_stem(material.name)
    glsl = {"ambient": generate_shader(sp.dynamic, None, sp.layout, name=f"{stem}_ambient",
                                       services=services).source}
    for variant in variants:
        glsl[variant.key] = generate_shader(sp.dynamic, variant.program, sp.layout,
                                            name=f"{stem}_{variant.key}",
                                            services=services).source
    parameters = {path: (uniform, t.name) for path, (uniform, t) in sp.parameters.items()}
    return MaterialShaders(material.name, glsl, parameters)


def _shadow_geometry(scene: Scene, tracer: RayTracer, shading: HitShading) -> ShadowGeometry:
    """Every mesh's triangles at the shading reference time, in render space."""
    bucket = reference_bucket(scene)
    positions, triangles, prim_id, opaque, double_sided, opacity = [], [], [], [], [], []
    base = 0
    for i, mesh in enumerate(scene.meshes):
        slices = tracer.points[i]
        pts = slices[min(bucket, len(slices) - 1)]
        positions.append(pts)
        triangles.append(np.asarray(mesh.triangles, np.int64) + base)
        t = mesh.triangle_count
        prim_id.append(np.full(t, mesh.prim_id, np.int32))
        opaque.append(np.full(t, bool(shading.mesh_opaque[i])))
        double_sided.append(np.full(t, bool(mesh.double_sided)))
        opacity.append(np.ones(t, np.float32) if shading.mesh_opaque[i] else
                       _centroid_opacity(shading, i, t, bucket))
        base += len(pts)
    if not positions:  # an empty stage: nothing casts
        positions, triangles = [np.zeros((0, 3), np.float32)], [np.zeros((0, 3), np.int64)]
        prim_id, opaque = [np.zeros(0, np.int32)], [np.zeros(0, bool)]
        double_sided, opacity = [np.zeros(0, bool)], [np.zeros(0, np.float32)]
    return ShadowGeometry(np.concatenate(positions).astype(np.float32),
                          np.concatenate(triangles).astype(np.int32),
                          np.concatenate(prim_id), np.concatenate(opaque),
                          np.concatenate(double_sided), np.concatenate(opacity))


def _centroid_opacity(shading: HitShading, mesh: int, count: int, bucket: int) -> np.ndarray:
    """A transparent mesh's opacity at each triangle's centroid (what its
    shadow lets through, for the preview's translucency maps)."""
    from .hit_shading import SurfaceHits

    third = np.full(count, 1.0 / 3.0, np.float32)
    hits = SurfaceHits(np.full(count, mesh, np.int64), np.arange(count, dtype=np.int64),
                       third, third, np.full(count, bucket, np.int64),
                       np.tile(np.float32([0.0, 0.0, -1.0]), (count, 1)),
                       np.zeros(count, np.int64))
    return np.clip(shading.opacity(hits), 0.0, 1.0).astype(np.float32)


def _graph_description(scene: Scene, dfb: DeepFramebuffer, variants: list[LightVariant]) -> dict:
    """The computation graph this shot needs (docs/architecture.md section 3.6): a shade
    node per material block and light variant, a background node only with
    a dome light, a shadow-map node only for lights that cast shadows, the
    resolve and the display transform."""
    nodes = []
    for block in dfb.blocks:
        if block.material == BACKGROUND:
            # The block stays without a dome (one added in the preview shades it).
            domes = [light.path for light in scene.lights if light.type == "dome"]
            if domes:
                nodes.append({"kind": "background", "block": block.material, "lights": domes})
            continue
        nodes.append({"kind": "shade", "block": block.material,
                      "variants": ["ambient"] + [v.key for v in variants]})
    for light in scene.lights:
        if light.param("shadow:enable", True) and light.type != "dome":
            nodes.append({"kind": "shadow_map", "light": light.path})
    nodes.append({"kind": "resolve", "inputs": [b.material for b in dfb.blocks]})
    nodes.append({"kind": "display", "inputs": ["resolve"]})
    return {"format": GRAPH_FORMAT, "nodes": nodes}


def _statistics(hits: HitLists, grouped: ShadingSamples, kept: ShadingSamples, ifb,
                materials: list[MaterialBake], width: int, height: int, timings: dict) -> dict:
    """The numbers of the paper's Figs. 3-4 and 4-2."""
    covered = int(np.count_nonzero(ifb.alpha > 0))
    channels = {m.name: {**{k: m.block.compression[k]
                            for k in ("dynamic_scalars", "varying_scalars", "unique_scalars")},
                         "recomputed_scalars": m.specialized.stats.recomputed_scalars}
                for m in materials}
    return {
        "width": width, "height": height, "pixels": width * height, "covered_pixels": covered,
        "visibility_samples": hits.samples.count, "hits": hits.count,
        "shading_samples_before_culling": grouped.count, "shading_samples": kept.count,
        "surface_shading_samples": kept.surface_count,
        "background_shading_samples": kept.background_count,
        "ifb_entries_before_coalescing": ifb.stats["entries_before_coalescing"],
        "ifb_entries": ifb.entry_count,
        "channels": channels,
        "dfb_scalars": int(sum(m.block.rows * (m.block.layout.float_slots
                                               + m.block.layout.int_slots) for m in materials)),
        "seconds": timings,
    }


def shading_points_of(context: BakeContext, material: MaterialBake, start: int,
                      stop: int) -> ShadingPoints:
    """Shading points of a slice of a material's shading samples (their
    representative hits, with the bake's footprint)."""
    rows = material.representative[start:stop]
    return context.shading.shading_points(context.hits.surface_hits(rows))
