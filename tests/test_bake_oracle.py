"""Oracle step 3 (docs/architecture.md section 5) on the CPU: the bake resolved through
its indirect framebuffer equals the reference render over the same
visibility samples.

The shot (`bake_scenes.oracle_shot`) has depth of field, a motion-blurred
sphere, three overlapping semi-transparent panes over a transparent sphere
(up to four layers per sample, front and back of one mesh among them), a
textured ground, sphere, rect, distant and dome lights, and a pixel filter
two pixels wider than the default.  Shadows are off on both sides: shadow
maps are the preview's own approximation, measured elsewhere.
"""
from __future__ import annotations

import numpy as np
import pytest

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.cpu_resolve import resolve_images, shade_from_deep_framebuffer, shade_full
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage

from bake_scenes import oracle_shot

S = 3
WIDE_FILTER = PixelFilter("gaussian", 4.0)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return sync_stage(str(oracle_shot(tmp_path_factory.mktemp("oracle"))), motion_samples=S * S)


@pytest.fixture(scope="module")
def reference(scene):
    return render_reference(scene, ReferenceSettings(samples=S, shadows=False,
                                                     pixel_filter=WIDE_FILTER))


def baked(scene, rate):
    return bake_shot(scene, BakeSettings(samples=S, shading_rate=rate, pixel_filter=WIDE_FILTER))


@pytest.fixture(scope="module")
def per_sample_bake(scene):
    return baked(scene, 1.0 / S)


@pytest.fixture(scope="module")
def rate_one_bake(scene):
    return baked(scene, 1.0)


def light_paths(scene):
    return [light.path for light in scene.lights]


def test_the_shot_exercises_blur_defocus_and_layers(scene, per_sample_bake):
    _, context = per_sample_bake
    assert scene.mesh_by_path("/World/Ball").moving
    assert scene.camera.f_stop > 0
    assert context.hits.layer.max() >= 3  # four surfaces along some samples
    assert context.shading_samples.background_count > 0


def test_per_sample_shading_resolves_to_the_reference_render(scene, reference, per_sample_bake):
    bake, context = per_sample_bake
    images = resolve_images(bake, shade_full(context), light_paths(scene))
    scale = np.abs(reference.beauty).max()
    np.testing.assert_allclose(images["beauty"], reference.beauty, rtol=1e-5, atol=1e-6 * scale)
    for path in light_paths(scene):
        np.testing.assert_allclose(images[path], reference.lights[path], rtol=1e-5,
                                   atol=1e-6 * scale, err_msg=path)


def test_static_images_match_the_reference_aovs(reference, per_sample_bake):
    bake, _ = per_sample_bake
    np.testing.assert_allclose(bake.ifb.alpha, reference.beauty[..., 3], rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(bake.ifb.prim_id, reference.prim_id)
    np.testing.assert_allclose(bake.ifb.depth, reference.depth, rtol=1e-6)


@pytest.mark.parametrize("which", ["per_sample_bake", "rate_one_bake"])
def test_the_deep_framebuffer_shades_like_the_full_programs(request, which):
    # Compression (literals, aliases) is active: what the GPU will read.
    bake, context = request.getfixturevalue(which)
    full = shade_full(context)
    cached = shade_from_deep_framebuffer(context)
    for config, colors in full.items():
        np.testing.assert_allclose(cached[config], colors, rtol=1e-5,
                                   atol=1e-6 * max(np.abs(colors).max(), 1e-6),
                                   err_msg=f"light configuration {config}")


def test_the_difference_to_the_reference_shrinks_as_the_shading_rate_drops(
        scene, reference, per_sample_bake, rate_one_bake):
    errors = {}
    for rate, result in [(2.0, baked(scene, 2.0)), (1.0, rate_one_bake),
                         (1.0 / S, per_sample_bake)]:
        bake, context = result
        beauty = resolve_images(bake, shade_full(context), light_paths(scene))["beauty"]
        errors[rate] = float(np.abs(beauty[..., :3] - reference.beauty[..., :3]).mean())
    print("mean |preview - reference| by shading rate:", errors)  # the measured trade
    assert errors[2.0] > errors[1.0] > errors[1.0 / S]
    assert errors[1.0 / S] < 1e-6 * np.abs(reference.beauty).max()


def test_coarser_shading_shades_fewer_samples_than_there_are_hits(per_sample_bake, rate_one_bake):
    per_sample, _ = per_sample_bake
    coarse, _ = rate_one_bake
    assert per_sample.stats["surface_shading_samples"] == per_sample.stats["hits"]
    assert coarse.stats["surface_shading_samples"] < per_sample.stats["hits"] / 4
    assert coarse.stats["ifb_entries"] < coarse.stats["ifb_entries_before_coalescing"]
