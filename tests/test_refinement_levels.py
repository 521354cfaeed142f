"""Progressive refinement levels (paper 5.2): what each level keeps of the
indirect framebuffer, and that brightness holds at every level."""
from __future__ import annotations

import numpy as np
import pytest

from lightspeed.graph.refinement import LEVELS, build_levels


def synthetic_ifb(rng, width=12, height=8, samples=60, background_from=50):
    counts = rng.integers(0, 5, width * height)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    sample = rng.integers(0, samples, offsets[-1])
    weight = rng.uniform(0.01, 1.0, offsets[-1]).astype(np.float32)
    for p in range(width * height):  # heaviest first, as the bake stores them
        s = slice(offsets[p], offsets[p + 1])
        order = np.argsort(-weight[s], kind="stable")
        weight[s], sample[s] = weight[s][order], sample[s][order]
    background = np.arange(samples) >= background_from
    return offsets, sample, weight, background, width, height


def per_pixel(level, values, pixels):
    out = np.zeros(pixels)
    pixel_of = np.repeat(np.arange(pixels), np.diff(level.offsets))
    np.add.at(out, pixel_of, values)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_every_level_keeps_each_pixels_surface_and_background_weight(seed):
    offsets, sample, weight, background, w, h = synthetic_ifb(np.random.default_rng(seed))
    levels = build_levels(offsets, sample, weight, w, h, background)
    final = levels["final"]
    for name in LEVELS:
        lv = levels[name]
        for part in (background, ~background):
            np.testing.assert_allclose(
                per_pixel(lv, lv.weight * part[lv.sample], w * h),
                per_pixel(final, final.weight * part[final.sample], w * h), rtol=1e-6,
                err_msg=name)
        assert set(lv.samples.tolist()) == set(lv.sample.tolist())


def test_coarser_levels_reference_fewer_samples_and_at_most_two_entries_a_pixel():
    offsets, sample, weight, background, w, h = synthetic_ifb(np.random.default_rng(9),
                                                              width=32, height=24, samples=900,
                                                              background_from=800)
    levels = build_levels(offsets, sample, weight, w, h, background)
    sizes = [len(levels[n].samples) for n in LEVELS]
    assert sizes == sorted(sizes) and sizes[0] < sizes[-1]
    for name in ("coarse", "half", "pixel"):
        counts = np.diff(levels[name].offsets)
        assert counts.max() <= 2
        # One surface sample per block: a 4x4 block's surface entries agree.
    coarse = levels["coarse"]
    surface_of = np.full(w * h, -1)
    for p in range(w * h):
        for e in range(coarse.offsets[p], coarse.offsets[p + 1]):
            if not background[coarse.sample[e]]:
                surface_of[p] = coarse.sample[e]
    blocks = surface_of.reshape(h // 4, 4, w // 4, 4).transpose(0, 2, 1, 3).reshape(-1, 16)
    for block in blocks:
        assert len(set(block[block >= 0].tolist())) <= 1


def test_the_pixel_level_keeps_each_pixels_heaviest_surface_entry():
    offsets, sample, weight, background, w, h = synthetic_ifb(np.random.default_rng(4))
    pixel = build_levels(offsets, sample, weight, w, h, background)["pixel"]
    for p in range(w * h):
        surface = [sample[e] for e in range(offsets[p], offsets[p + 1])
                   if not background[sample[e]]]
        kept = [pixel.sample[e] for e in range(pixel.offsets[p], pixel.offsets[p + 1])
                if not background[pixel.sample[e]]]
        assert kept == surface[:1]


def test_each_levels_brightness_is_within_one_percent_on_the_demo_stage(tmp_path):
    """At the issue's resolution (one sample per pixel, to keep the suite
    quick): the levels' images from the bake's own shading, resolved as the
    GPU does (a level is just another weighted sum of the same colours)."""
    from lightspeed.bake.bake_pipeline import bake_shot
    from lightspeed.bake.cpu_resolve import shade_from_deep_framebuffer
    from lightspeed.bake.shot_bake import BakeSettings
    from lightspeed.delegate.scene_sync import sync_stage
    from lightspeed.demo_stage import build_demo_stage
    from lightspeed.specialize.interpreter import ALL_LIGHTS

    scene = sync_stage(str(build_demo_stage(tmp_path)), resolution=(640, 360), motion_samples=1)
    bake, context = bake_shot(scene, BakeSettings(samples=1, light_samples=2))
    colors = shade_from_deep_framebuffer(context)[ALL_LIGHTS].astype(np.float64)
    group = np.zeros(bake.dfb.sample_count, np.int64)
    for i, block in enumerate(bake.dfb.blocks):
        group[block.samples] = i
    ifb = bake.ifb
    levels = build_levels(ifb.offsets, ifb.sample, ifb.weight, bake.width, bake.height, group)
    means = {name: float((lv.weight[:, None] * colors[lv.sample]).sum())
             for name, lv in levels.items()}
    for name in LEVELS[:-1]:
        assert abs(means[name] / means["final"] - 1.0) <= 0.01, (name, means)
