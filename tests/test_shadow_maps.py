"""Shadow maps (paper 6.1) against the reference renderer's ray-cast shadows.

DESIGN.md section 5, step 4: shadow maps are an approximation, so their
error is measured and bounded, not asserted to be zero.  The bounds:

* the whole preview shot - six local and distant lights over three
  semi-transparent panes, a transparent sphere and a metal ball, and a dome
  whose occlusion the bake ray-casts per sample - keeps the mean error at
  most 4% of the mean brightness (measured 2.9%) and at most 40% of what
  leaving shadows out costs (measured 28%): what remains is transparent
  receivers dimmed by their own transmittance, one visibility per point
  where the reference casts a ray per light sample (a long tube light is the
  worst case), and the dome's visibility being one number per sample rather
  than one per direction;
* the dome alone keeps it within 5% (measured 2.9%, against 9% without);
* a small light over opaque casters - where a map is exact but for its
  texel size and the filter - keeps it within 1% (measured 0.5%).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pxr import Usd, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage

from bake_scenes import preview_shot

S = 2
RES = (96, 64)
FILTER = PixelFilter("gaussian", 2.0)


def shot_of(path, lights=None):
    scene = sync_stage(str(path), motion_samples=S * S)
    if lights is not None:
        scene = replace(scene, lights=[li for li in scene.lights if li.path in lights])
    bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S, pixel_filter=FILTER))
    return scene, bake


def reference(scene, shadows):
    return render_reference(scene, ReferenceSettings(samples=S, shadows=shadows,
                                                     pixel_filter=FILTER)).beauty


def relative_error(image, truth):
    return float(np.abs(image[..., :3] - truth[..., :3]).mean() / truth[..., :3].mean())


@pytest.fixture(scope="module")
def full_shot(tmp_path_factory):
    return shot_of(preview_shot(tmp_path_factory.mktemp("shadows"), resolution=RES))


@pytest.fixture(scope="module")
def opaque_spot(tmp_path_factory):
    path = preview_shot(tmp_path_factory.mktemp("opaque"), resolution=RES)
    stage = Usd.Stage.Open(str(path))
    for prim in stage.Traverse():
        opacity = UsdShade.Shader(prim).GetInput("opacity") if prim.GetName() == "Surface" \
            else None
        if opacity:
            opacity.Set(1.0)
    stage.GetRootLayer().Save()
    return shot_of(path, lights={"/World/Lights/Spot"})


def test_shadow_maps_bring_the_preview_close_to_ray_traced_shadows(full_shot):
    scene, bake = full_shot
    truth = reference(scene, shadows=True)
    with PreviewSession(scene, bake, shadows=True) as s:
        mapped = s.render_level("final")
        s.set_shadows(False)
        unshadowed = s.render_level("final")
    error, without = relative_error(mapped, truth), relative_error(unshadowed, truth)
    assert error <= 0.04 and error <= 0.4 * without, (error, without)


def test_the_dome_is_occluded_by_its_baked_visibility(full_shot):
    scene, bake = full_shot
    dome = replace(scene, lights=[li for li in scene.lights if li.type == "dome"])
    truth = reference(dome, shadows=True)
    with PreviewSession(dome, bake, shadows=True) as s:
        error = relative_error(s.render_level("final"), truth)
    without = relative_error(reference(dome, shadows=False), truth)
    assert error <= 0.05 and error < 0.5 * without, (error, without)
    assert all(b.dome_visibility is not None for b in bake.dfb.blocks
               if b.material != "<background>")


def test_a_small_light_over_opaque_casters_matches_ray_traced_shadows_closely(opaque_spot):
    scene, bake = opaque_spot
    truth = reference(scene, shadows=True)
    with PreviewSession(scene, bake, shadows=True) as s:
        error = relative_error(s.render_level("final"), truth)
    assert error <= 0.01, error
    assert relative_error(reference(scene, shadows=False), truth) > 0.05  # shadows matter here


def test_the_coarse_level_has_no_shadow_maps_by_default_but_keeps_the_dome_occlusion(
        full_shot):
    scene, bake = full_shot
    dome = replace(scene, lights=[li for li in scene.lights if li.type == "dome"])
    with PreviewSession(dome, bake, shadows=True) as s:
        occluded = s.render_level("coarse").copy()
        s.set_shadows(False)
        assert occluded[..., :3].mean() < s.render_level("coarse")[..., :3].mean()
    local = replace(scene, lights=[li for li in scene.lights if li.type != "dome"])
    with PreviewSession(local, bake, shadows=True) as s:
        coarse = s.render_level("coarse").copy()
        s.set_shadows(False)
        np.testing.assert_array_equal(coarse, s.render_level("coarse"))
        s.set_shadows(True, coarse_shadows=True)
        assert not np.array_equal(coarse, s.render_level("coarse"))


def test_shadow_enable_off_and_an_empty_shadow_link_cast_no_shadow(full_shot):
    scene, bake = full_shot
    bulb = next(li for li in scene.lights if li.path == "/World/Lights/Bulb")
    alone = replace(scene, lights=[bulb])
    with PreviewSession(alone, bake, shadows=False) as s:
        unshadowed = s.render_level("final").copy()
    with PreviewSession(alone, bake, shadows=True) as s:
        assert not np.allclose(s.render_level("final"), unshadowed, atol=1e-4)
        assert s.set(f"{bulb.path}.inputs:shadow:enable", False) == "light"  # not authored
        np.testing.assert_allclose(s.render_level("final"), unshadowed, atol=1e-6)
    unlinked = replace(bulb, shadow_link=np.zeros_like(bulb.shadow_link))
    with PreviewSession(replace(scene, lights=[unlinked]), bake, shadows=True) as s:
        np.testing.assert_allclose(s.render_level("final"), unshadowed, atol=1e-6)


def test_moving_a_light_renders_its_shadow_map_again_and_no_other(full_shot):
    scene, bake = full_shot
    with PreviewSession(scene, bake, shadows=True) as s:
        for level in ("coarse", "half", "pixel", "final"):
            s.render_level(level)
        maps = s.graph.shadow_node.runs
        kept = set(s.graph._shadow_maps)
        bulb = s.scene_lights["/World/Lights/Bulb"][1]
        moved = np.array(bulb.transform)
        moved[3, :3] += (0.3, -0.2, 0.0)
        s.set_light_transform(bulb.path, moved)
        for level in ("coarse", "half", "pixel", "final"):
            s.render_level(level)
        assert s.graph.shadow_node.runs == maps + 1
        # The old map went once no cache held the old light any more.
        assert len(set(s.graph._shadow_maps) - kept) == 1
        assert len(s.graph._shadow_maps) == len(kept)


def test_without_shadows_the_preview_is_the_reference_render_without_shadows(full_shot):
    """Oracle step 3 end to end: GPU preview at the final level against the
    reference renderer over the same samples (shading rate one sample
    spacing), every light type, blur, defocus and transparency."""
    scene, bake = full_shot
    with PreviewSession(scene, bake, shadows=False) as s:
        preview = s.render_level("final")
    truth = reference(scene, shadows=False)
    np.testing.assert_allclose(preview, truth, atol=2e-5, rtol=1e-5)


def test_a_white_shadow_colour_undoes_the_shadow(full_shot):
    """UsdLux's shadow:color tints the occluded part, Cl * mix(color, 1, T):
    white makes the shadow map's T irrelevant, so the image is unshadowed."""
    scene, bake = full_shot
    bulb = next(li for li in scene.lights if li.path == "/World/Lights/Bulb")
    alone = replace(scene, lights=[bulb])
    with PreviewSession(alone, bake, shadows=False) as s:
        unshadowed = s.render_level("final").copy()
    with PreviewSession(alone, bake, shadows=True) as s:
        shadowed = s.render_level("final").copy()
        s.set(f"{bulb.path}.inputs:shadow:color", (1.0, 1.0, 1.0))
        np.testing.assert_allclose(s.render_level("final"), unshadowed, atol=1e-6)
        s.set(f"{bulb.path}.inputs:shadow:color", (1.0, 0.0, 0.0))
        tinted = s.render_level("final")
    # Red shadows: red as if unshadowed, green and blue as the black shadow.
    np.testing.assert_allclose(tinted[..., 0], unshadowed[..., 0], atol=1e-6)
    np.testing.assert_allclose(tinted[..., 1:3], shadowed[..., 1:3], atol=1e-6)


def test_the_opaque_triangles_of_a_partly_transparent_prim_cast_depth(tmp_path):
    """A card whose left face is opaque (displayOpacity 1) and right face
    half transparent: the prim is not opaque, but its left triangles have
    centroid opacity 1 and must shadow like an opaque caster (dark, as the
    ray-traced reference), the right ones pass half the light."""
    from pxr import Gf, Sdf, UsdGeom

    from stage_factory import add_light, add_quad, add_top_camera, lambert_material, \
        new_stage, pixel_world_xy

    path = tmp_path / "card.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, (32, 32))
    add_quad(stage, "/World/Ground", 2.0, material=lambert_material(stage, "/World/Looks/G"))
    card = UsdGeom.Mesh.Define(stage, "/World/Card")
    card.CreatePointsAttr([Gf.Vec3f(x, y, 1.0) for y in (-0.5, 0.5) for x in (-1.0, 0.0, 1.0)])
    card.CreateFaceVertexCountsAttr([4, 4])
    card.CreateFaceVertexIndicesAttr([0, 1, 4, 3, 1, 2, 5, 4])
    card.CreateSubdivisionSchemeAttr("none")
    UsdGeom.PrimvarsAPI(card).CreatePrimvar(
        "displayOpacity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.uniform).Set([1.0, 0.5])
    # A small light behind the card in y: its shadow lands on open ground at
    # y = 1 (the card's centres projected from the light onto z = 0).
    light_at = np.array([0.0, -6.0, 7.0])
    add_light(stage, "sphere", "/World/Lights/Key", translate=tuple(light_at), radius=0.05,
              intensity=2000.0)
    stage.GetRootLayer().Save()
    scene, bake = shot_of(path)
    truth, unshadowed = reference(scene, shadows=True), reference(scene, shadows=False)
    with PreviewSession(scene, bake, shadows=True) as s:
        image = s.render_level("final").copy()
        s.set_shadows(False)
        unmapped = s.render_level("final")
    xy = pixel_world_xy(4.0, (32, 32))

    def at(img, x, y):
        d = np.hypot(xy[..., 0] - x, xy[..., 1] - y)
        return float(img[..., :3][d < 0.2].mean())

    scale = light_at[2] / (light_at[2] - 1.0)  # card plane z=1 projected to z=0
    left = (-0.5 * scale, light_at[1] + (0.0 - light_at[1]) * scale)
    right = (0.5 * scale, left[1])
    for shadowed, open_sky in ((truth, unshadowed), (image, unmapped)):
        assert at(shadowed, *left) <= 0.05 * at(open_sky, *left)
        assert at(shadowed, *right) == pytest.approx(0.5 * at(open_sky, *right), rel=0.2)
