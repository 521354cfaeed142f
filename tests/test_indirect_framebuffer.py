"""The indirect framebuffer (paper chapter 4, docs/architecture.md section 3.4): per
pixel, (shading sample, weight) entries that fold the pixel filter and
front-to-back transparency; coalesced, culled, sorted by weight."""
from __future__ import annotations

import numpy as np
import pytest

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.indirect_framebuffer import build_indirect_framebuffer, resolve
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.shading_samples import group_shading_samples
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    preview_material

VIEW = 4.0
RES = (12, 8)


def shot(tmp_path, *, ground=True, pane_opacity=None, dome=False):
    stage = new_stage(tmp_path / "ifb.usda")
    add_top_camera(stage, VIEW, RES)
    if ground:
        add_quad(stage, "/World/Ground", 4.0, material=lambert_material(stage, "/World/Looks/G"))
    if pane_opacity is not None:
        pane = preview_material(stage, "/World/Looks/Pane", diffuseColor=(0.2, 0.4, 0.8),
                                opacity=pane_opacity)
        add_quad(stage, "/World/Pane", 4.0, z=1.0, material=pane)
    add_light(stage, "distant", "/World/Sun", intensity=1.0)
    if dome:
        add_light(stage, "dome", "/World/Sky", intensity=0.5)
    stage.GetRootLayer().Save()
    return sync_stage(str(tmp_path / "ifb.usda"))


def entries(ifb, pixel):
    lo, hi = ifb.offsets[pixel], ifb.offsets[pixel + 1]
    return ifb.sample[lo:hi], ifb.weight[lo:hi]


def test_the_weights_of_a_pixel_covered_by_an_opaque_surface_sum_to_one(tmp_path):
    bake, _ = bake_shot(shot(tmp_path), BakeSettings(samples=4, shading_rate=1.0))
    ifb = bake.ifb
    sums = np.add.reduceat(ifb.weight.astype(np.float64), ifb.offsets[:-1])
    np.testing.assert_allclose(sums, 1.0, rtol=1e-6)
    np.testing.assert_allclose(ifb.alpha, 1.0, rtol=1e-6)


def test_each_pixels_entries_come_heaviest_first(tmp_path):
    bake, _ = bake_shot(shot(tmp_path, pane_opacity=0.3),
                        BakeSettings(samples=3, shading_rate=0.5))
    ifb = bake.ifb
    for pixel in range(ifb.pixels):
        _, weight = entries(ifb, pixel)
        assert np.all(np.diff(weight) <= 0)


def test_a_pane_weighs_the_ground_behind_it_by_the_light_it_lets_through(tmp_path):
    # A box filter one pixel wide and one-pixel cells aligned with the pixels
    # (orthographic, static): each pixel is the pane's sample with weight
    # T = 1 plus the ground's with T = 1 - opacity.
    opacity = 0.3
    bake, context = bake_shot(shot(tmp_path, pane_opacity=opacity),
                              BakeSettings(samples=2, shading_rate=1.0,
                                           pixel_filter=PixelFilter("box", 1.0)))
    ifb = bake.ifb
    assert ifb.entries_per_pixel().tolist() == [2] * ifb.pixels
    pane_block = next(b for b in bake.dfb.blocks if b.material == "/World/Looks/Pane")
    for pixel in range(ifb.pixels):
        sample, weight = entries(ifb, pixel)
        np.testing.assert_allclose(weight, [1.0, 1.0 - opacity], rtol=1e-6)
        assert sample[0] in pane_block.samples and sample[1] not in pane_block.samples


def test_the_background_is_weighted_by_the_transmittance_left_after_the_last_surface(tmp_path):
    opacity = 0.25
    bake, context = bake_shot(shot(tmp_path, ground=False, pane_opacity=opacity, dome=True),
                              BakeSettings(samples=2, shading_rate=1.0,
                                           pixel_filter=PixelFilter("box", 1.0)))
    ifb = bake.ifb
    background = set(context.background_samples.tolist())
    assert background
    for pixel in range(ifb.pixels):
        sample, weight = entries(ifb, pixel)
        by_kind = {s in background: w for s, w in zip(sample, weight)}
        assert by_kind == pytest.approx({False: 1.0, True: 1.0 - opacity}, rel=1e-6)
    np.testing.assert_allclose(ifb.alpha, opacity, rtol=1e-6)


def test_coalescing_and_culling_change_nothing_in_the_image(tmp_path):
    # A box filter half a pixel wide ignores the samples far from pixel
    # centres: cells of 0.3 pixels that fit between two pixels' windows are
    # referenced by no pixel, and those that a window overlaps gather
    # samples one pixel sees twice.
    scene = shot(tmp_path, pane_opacity=0.5, dome=True)
    settings = BakeSettings(samples=4, shading_rate=0.3, pixel_filter=PixelFilter("box", 0.5))
    _, context = bake_shot(scene, settings)
    tracer = context.shading.tracer
    grouped = group_shading_samples(context.hits, scene, tracer,
                                    context.shading.mesh_material_index, settings.shading_rate)
    args = (context.hits, grouped, settings.pixel_filter, scene.camera, tracer.origin,
            tracer.prim_ids)
    raw, _ = build_indirect_framebuffer(*args, coalesce=False, cull=False)
    compact, culled = build_indirect_framebuffer(*args)
    assert compact.entry_count < raw.entry_count
    assert 0 < culled.kept < grouped.count
    colors = np.random.default_rng(0).uniform(0.0, 5.0, (grouped.count, 3)).astype(np.float32)
    np.testing.assert_allclose(resolve(compact, colors[culled.referenced]), resolve(raw, colors),
                               rtol=1e-6, atol=1e-6)


def test_coalescing_merges_the_samples_of_a_pixel_that_share_a_shading_sample(tmp_path):
    # One-pixel cells under a one-pixel box filter: all S*S samples of a
    # pixel see the ground's one shading sample - one entry of weight 1.
    bake, _ = bake_shot(shot(tmp_path), BakeSettings(samples=4, shading_rate=1.0,
                                                     pixel_filter=PixelFilter("box", 1.0)))
    assert bake.stats["ifb_entries_before_coalescing"] == RES[0] * RES[1] * 16
    assert bake.ifb.entry_count == RES[0] * RES[1]
    np.testing.assert_allclose(bake.ifb.weight, 1.0, rtol=1e-6)
