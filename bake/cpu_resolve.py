"""The CPU resolve: shade the bake's shading samples in numpy and resolve the IFB.

docs/architecture.md section 5, oracle step 3: the preview at full refinement must
equal the reference render over the same visibility samples.  This module
computes that preview on the CPU in two ways:

* `shade_full` runs each material's *full* program on the representative
  hit of every shading sample - the oracle the GPU preview is checked
  against, since with per-sample shading it reproduces the reference
  renderer hit for hit;
* `shade_from_deep_framebuffer` runs each material's compressed *dynamic*
  program on the channels stored in its deep framebuffer block - what the
  GPU does, here in numpy: the preview path for a machine without a GPU, and
  the proof that the cache holds everything the dynamic program needs.

Both return per-shading-sample colours for every light configuration (all
lights, no light, each light alone); `resolve_images` turns them into the
beauty image and per-light images with the indirect framebuffer's weights
(a sparse matrix product), scaled by the camera's exposure.
"""
from __future__ import annotations

import numpy as np

from lightspeed.specialize.interpreter import ALL_LIGHTS, NO_LIGHTS, run_program
from lightspeed.specialize.shading_points import ShadingPoints
from lightspeed.specialize.specializer import LIGHT_LOOP_GLOBALS

from .bake_pipeline import SHADING_BATCH, BakeContext, MaterialBake, shading_points_of
from .indirect_framebuffer import resolve
from .reference_render import RenderResult
from .shot_setup import render_space_light
from .shot_bake import ShotBake


def light_configs(context: BakeContext) -> list:
    return [ALL_LIGHTS, NO_LIGHTS] + [light.index for light in context.lights]


def shade_full(context: BakeContext) -> dict:
    """Per shading sample colours from the full material programs."""
    colors = _empty_colors(context)
    for material in context.materials:
        for start in range(0, len(material.representative), SHADING_BATCH):
            stop = min(start + SHADING_BATCH, len(material.representative))
            points = shading_points_of(context, material, start, stop)
            result = run_program(material.programs.surface, points, lights=context.lights,
                                 light_groups=True, diagnostics=context.services.diagnostics)
            ids = material.block.samples[start:stop]
            for config, acc in colors.items():
                acc[ids] = result[config]["Ci"]
    _shade_background(context, colors)
    return colors


def shade_from_deep_framebuffer(context: BakeContext, bindings: dict | None = None) -> dict:
    """Per shading sample colours from the dynamic programs over the cached
    channels (``bindings``: editable material parameter values by uniform
    name; their baked values by default)."""
    colors = _empty_colors(context)
    for material in context.materials:
        points = deep_framebuffer_points(context, material)
        result = run_program(material.specialized.dynamic, points, bindings=bindings,
                             lights=context.lights, light_groups=True,
                             diagnostics=context.services.diagnostics)
        for config, acc in colors.items():
            acc[material.block.samples] = result[config]["Ci"]
    _shade_background(context, colors)
    return colors


def deep_framebuffer_points(context: BakeContext, material: MaterialBake) -> ShadingPoints:
    """Shading points that read a block's channels: the cached values, and
    the light shaders' globals (P, N, ...) from their ``global:`` channels."""
    block = material.block
    layout = block.layout
    channels = layout.unpack(block.floats, block.ints)
    n = block.rows
    globals_ = {}
    for name in LIGHT_LOOP_GLOBALS:
        key = f"global:{name}"
        channel = layout.channels.get(key)
        if channel is None:
            continue
        if channel.literal is not None:
            value = np.asarray(channel.literal)
            dtype = np.int64 if channel.pool == "int" else np.float32
            globals_[name] = np.broadcast_to(value.astype(dtype),
                                             (n,) + value.shape).copy()
        else:
            globals_[name] = channels[key]
    return ShadingPoints(n, globals_, context.services, channels=channels)


def _empty_colors(context: BakeContext) -> dict:
    count = context.shading_samples.count
    return {config: np.zeros((count, 3), np.float32) for config in light_configs(context)}


def _shade_background(context: BakeContext, colors: dict) -> None:
    """Dome lights seen through the scene: each one's background program
    along the background samples' view directions."""
    ids = context.background_samples
    if len(ids) == 0:
        return
    n = len(ids)
    zeros3 = np.zeros((n, 3), np.float32)
    points = ShadingPoints(n, {"I": context.background_directions, "P": zeros3, "N": zeros3,
                               "Ng": zeros3, "time": np.zeros(n, np.float32),
                               "seed": np.zeros(n, np.int64), "prim_id": np.zeros(n, np.int64)},
                           context.services)
    origin = context.shading.tracer.origin
    for lp, light in zip(context.light_programs, context.lights):
        if lp.background is None:
            continue
        out = run_program(lp.background, points, bindings=render_space_light(lp, origin),
                          diagnostics=context.services.diagnostics)
        colors[ALL_LIGHTS][ids] += out["Cl"]
        colors[light.index][ids] += out["Cl"]


def resolve_images(bake: ShotBake, colors: dict, light_paths: list[str]) -> dict:
    """``{"beauty": (h, w, 4) RGBA, <light path>: (h, w, 3)}`` in scene-linear
    with the camera exposure applied: the IFB's weighted sums of the colours
    (a light's image: shading with it alone minus shading with no light)."""
    exposure = float(bake.exposure_scale)
    beauty = resolve(bake.ifb, colors[ALL_LIGHTS]) * exposure
    images = {"beauty": np.concatenate([beauty, bake.ifb.alpha[..., None]], axis=-1)}
    for i, path in enumerate(light_paths):
        images[path] = resolve(bake.ifb, colors[i] - colors[NO_LIGHTS]) * exposure
    return images


def preview_render_result(bake: ShotBake, context: BakeContext, colors: dict) -> RenderResult:
    """The CPU-resolved preview as a `RenderResult` (for the EXR writer):
    beauty and per-light images from ``colors``; depth and prim id from the
    indirect framebuffer; the normal of each pixel's front shading sample
    (its interpolated shading normal, before any normal map)."""
    paths = [light.path for light in context.scene.lights]
    images = resolve_images(bake, colors, paths)
    normals = np.zeros((context.shading_samples.count, 3), np.float32)
    for material in context.materials:
        try:
            normals[material.block.samples] = deep_framebuffer_points(
                context, material).global_value("N")
        except KeyError:  # a material whose lighting never reads N
            pass
    front = bake.ifb.front_sample
    normal = np.where((front >= 0)[..., None], normals[np.maximum(front, 0)], 0.0)
    return RenderResult(bake.width, bake.height, images.pop("beauty").astype(np.float32),
                        bake.ifb.depth, normal.astype(np.float32), bake.ifb.prim_id,
                        {path: images[path].astype(np.float32) for path in paths},
                        dict(bake.stats))
