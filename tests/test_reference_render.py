"""The reference renderer honours what a stage asks for: linking, shadows,
transparency and cut-outs, textures, motion blur, depth of field, AOVs, and
reproducible sampling.  Every test renders a small real USD stage; expected
values are derived from the UsdLux/UsdPreviewSurface semantics."""
from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image
from pxr import Gf, Sdf, UsdGeom, UsdLux, UsdShade

from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics

from stage_factory import (add_light, add_quad, add_top_camera, lambert_material, new_stage,
                           pixel_world_xy, preview_material)

RES = (16, 16)
VIEW = 2.0
RHO = 0.5
SUN = 1.0  # irradiance of the overhead distant light


def render(stage, samples=2, light_samples=4, **settings):
    stage.Save()
    diagnostics = Diagnostics()
    scene = sync_stage(stage.GetRootLayer().realPath, motion_samples=samples * samples,
                       diagnostics=diagnostics)
    settings.setdefault("pixel_filter", PixelFilter("box", 1.0))
    result = render_reference(scene, ReferenceSettings(samples=samples, light_samples=light_samples,
                                                       **settings), diagnostics)
    return result, scene, diagnostics


def ground_stage(tmp_path, name="shot.usda", ground=True):
    stage = new_stage(tmp_path / name)
    add_top_camera(stage, VIEW, RES)
    if ground:
        add_quad(stage, "/World/Ground", 10.0, material=lambert_material(stage, "/World/Looks/Ground",
                                                                          (RHO,) * 3))
    return stage


def add_sun(stage, path="/World/Sun", **inputs):
    inputs.setdefault("intensity", SUN)
    return add_light(stage, "distant", path, (0, 0, 10), angle=0.0, specular=0.0, **inputs)


def lit(albedo=RHO, irradiance=SUN):
    return albedo / math.pi * irradiance


def add_shadow_caster(stage, path="/World/Caster", half_size=0.5, center=(-0.5, 0.0), z=1.0):
    """A quad facing down: camera rays from above see its back face, which a
    single-sided mesh hides, yet it still blocks the light."""
    mesh = add_quad(stage, path, half_size, z=z, center=center)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    return mesh


def region(xy_mask_fn):
    xy = pixel_world_xy(VIEW, RES)
    return xy_mask_fn(xy[..., 0], xy[..., 1])


# ------------------------------------------------------------------ linking

def test_light_link_collection_excludes_a_prim_from_a_light(tmp_path):
    stage = ground_stage(tmp_path, ground=False)
    add_quad(stage, "/World/Left", 0.5, center=(-0.5, 0), material=lambert_material(stage, "/World/Looks/L"))
    add_quad(stage, "/World/Right", 0.5, center=(0.5, 0), material=lambert_material(stage, "/World/Looks/R"))
    sun = add_sun(stage)
    UsdLux.LightAPI(sun).GetLightLinkCollectionAPI().GetExcludesRel().AddTarget("/World/Right")
    result, _, _ = render(stage)
    left = region(lambda x, y: (x < -0.1) & (x > -0.9) & (np.abs(y) < 0.4))
    right = region(lambda x, y: (x > 0.1) & (x < 0.9) & (np.abs(y) < 0.4))
    assert np.allclose(result.beauty[left, 0], lit(), rtol=1e-4)
    assert np.allclose(result.beauty[right, :3], 0.0, atol=1e-7)


def test_shadow_caster_blocks_a_distant_light(tmp_path):
    stage = ground_stage(tmp_path)
    add_shadow_caster(stage)
    add_sun(stage)
    result, _, _ = render(stage)
    shadow = region(lambda x, y: (x < -0.1) & (x > -0.9) & (np.abs(y) < 0.4))
    sunny = region(lambda x, y: x > 0.1)
    assert np.allclose(result.beauty[shadow, :3], 0.0, atol=1e-7)
    assert np.allclose(result.beauty[sunny, 0], lit(), rtol=1e-4)


def test_shadow_link_collection_lets_an_excluded_prim_cast_no_shadow(tmp_path):
    stage = ground_stage(tmp_path)
    add_shadow_caster(stage)
    sun = add_sun(stage)
    UsdLux.LightAPI(sun).GetShadowLinkCollectionAPI().GetExcludesRel().AddTarget("/World/Caster")
    result, _, _ = render(stage)
    assert np.allclose(result.beauty[..., 0], lit(), rtol=1e-4)


def test_shadow_color_tints_the_shadowed_light(tmp_path):
    stage = ground_stage(tmp_path)
    add_shadow_caster(stage)
    add_sun(stage, **{"shadow__color": (0.25, 0.5, 0.0)})
    result, _, _ = render(stage)
    shadow = region(lambda x, y: (x < -0.1) & (x > -0.9) & (np.abs(y) < 0.4))
    assert np.allclose(result.beauty[shadow, :3], lit() * np.array([0.25, 0.5, 0.0]), atol=1e-6)


def test_disabled_shadows_let_the_light_through(tmp_path):
    stage = ground_stage(tmp_path)
    add_shadow_caster(stage)
    add_sun(stage, **{"shadow__enable": False})
    result, _, _ = render(stage)
    assert np.allclose(result.beauty[..., 0], lit(), rtol=1e-4)


def test_rendering_without_shadows_ignores_casters(tmp_path):
    stage = ground_stage(tmp_path)
    add_shadow_caster(stage)
    add_sun(stage)
    result, _, _ = render(stage, shadows=False)
    assert np.allclose(result.beauty[..., 0], lit(), rtol=1e-4)


def test_area_light_shadow_has_the_penumbra_its_geometry_predicts(tmp_path):
    stage = ground_stage(tmp_path)
    add_shadow_caster(stage, center=(-1.0, 0.0), half_size=1.0, z=0.5)
    add_light(stage, "rect", "/World/Key", (0, 0, 1.5), width=1.0, height=1.0, intensity=5.0,
              specular=0.0)
    shadowed, _, _ = render(stage, light_samples=16)
    stage.RemovePrim("/World/Caster")
    open_sky, _, _ = render(stage, light_samples=16)
    x = pixel_world_xy(VIEW, RES)[RES[1] // 2, :, 0]
    row, full = shadowed.beauty[RES[1] // 2, :, 0], open_sky.beauty[RES[1] // 2, :, 0]
    # Lines from the light's edges (x = +-0.5, z = 1.5) past the caster's edge
    # (x = 0, z = 0.5) reach the ground at x = -+0.25: umbra left of -0.25,
    # penumbra between, full light right of +0.25 (pixels are 0.125 wide).
    assert np.all(row[x < -0.32] == 0.0)
    penumbra = np.abs(x) < 0.25 - 0.0625
    assert np.all((row[penumbra] > 0.0) & (row[penumbra] < 0.98 * full[penumbra]))
    assert np.allclose(row[x > 0.32], full[x > 0.32], rtol=1e-6)


# ----------------------------------------------------------- transparency

def test_semi_transparent_pane_composites_front_to_back_and_shadows_by_its_opacity(tmp_path):
    alpha, pane_albedo = 0.4, 0.8
    stage = ground_stage(tmp_path)
    pane = preview_material(stage, "/World/Looks/Pane", diffuseColor=(pane_albedo,) * 3,
                            opacity=alpha, roughness=1.0, ior=1.0)
    add_quad(stage, "/World/Pane", 0.5, z=0.5, center=(-0.5, 0.0), material=pane)
    add_sun(stage)
    result, _, _ = render(stage)
    under = region(lambda x, y: (x < -0.1) & (x > -0.9) & (np.abs(y) < 0.4))
    # Transparent mode scales the pane's diffuse by alpha; the ground behind
    # it is seen through (1 - alpha) and lit through (1 - alpha).
    expected = alpha * lit(pane_albedo) + (1 - alpha) * lit(RHO, (1 - alpha) * SUN)
    assert np.allclose(result.beauty[under, 0], expected, rtol=1e-4)
    assert np.allclose(result.beauty[region(lambda x, y: x > 0.1), 0], lit(), rtol=1e-4)


def test_opacity_threshold_cuts_out_below_it_and_is_opaque_above(tmp_path):
    stage = ground_stage(tmp_path)
    cut = preview_material(stage, "/World/Looks/Cut", diffuseColor=(0.9, 0.9, 0.9), opacity=0.3,
                           opacityThreshold=0.5, roughness=1.0, ior=1.0)
    solid = preview_material(stage, "/World/Looks/Solid", diffuseColor=(0.9, 0.9, 0.9), opacity=0.7,
                             opacityThreshold=0.5, roughness=1.0, ior=1.0)
    add_quad(stage, "/World/CutPane", 0.5, z=0.5, center=(-0.5, 0.0), material=cut)
    add_quad(stage, "/World/SolidPane", 0.5, z=0.5, center=(0.5, 0.0), material=solid)
    add_sun(stage)
    result, _, _ = render(stage)
    assert np.allclose(result.beauty[region(lambda x, y: (x < -0.1) & (x > -0.9) & (np.abs(y) < 0.4)), 0],
                       lit(), rtol=1e-4)
    assert np.allclose(result.beauty[region(lambda x, y: (x > 0.1) & (x < 0.9) & (np.abs(y) < 0.4)), 0],
                       lit(0.9), rtol=1e-4)


# ---------------------------------------------------------------- textures

def textured_ground(tmp_path, wrap="repeat", color_space="sRGB", scale=None, bias=None,
                    file_name="quadrants.png", write=True):
    """A ground quad filling the view with st in [0, 2]^2, its diffuse colour
    read from a 64x64 texture whose quadrants hold four colours."""
    stage = new_stage(tmp_path / "tex.usda")
    add_top_camera(stage, VIEW, RES)
    texels = np.zeros((64, 64, 3), np.uint8)
    texels[:32, :32] = (200, 40, 40)    # top-left: t in (0.5, 1), s in (0, 0.5)
    texels[:32, 32:] = (40, 200, 40)    # top-right
    texels[32:, :32] = (40, 40, 200)    # bottom-left
    texels[32:, 32:] = (128, 128, 128)  # bottom-right
    if write:
        Image.fromarray(texels, "RGB").save(tmp_path / file_name)
    material = UsdShade.Material.Define(stage, "/World/Looks/Tex")
    surface = UsdShade.Shader.Define(stage, "/World/Looks/Tex/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
    surface.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(1.0)
    reader = UsdShade.Shader.Define(stage, "/World/Looks/Tex/St")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
    tex = UsdShade.Shader.Define(stage, "/World/Looks/Tex/Image")
    tex.CreateIdAttr("UsdUVTexture")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(f"./{file_name}")
    tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
    tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(wrap)
    tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(wrap)
    tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(color_space)
    tex.CreateInput("fallback", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(0.3, 0.6, 0.9, 1.0))
    if scale is not None:
        tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*scale))
    if bias is not None:
        tex.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*bias))
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        tex.ConnectableAPI(), "rgb")
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    add_quad(stage, "/World/Ground", 1.0, material=material, st_scale=2.0)
    add_sun(stage, intensity=math.pi)  # diffuse radiance = albedo exactly
    return stage


def srgb_decode(v8):
    c = np.asarray(v8, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def quadrant_pixels(s_range, t_range):
    """Pixels whose st (st = x + 1, y + 1 on this ground) lies well inside."""
    xy = pixel_world_xy(VIEW, RES)
    s, t = xy[..., 0] + 1.0, xy[..., 1] + 1.0
    return (s > s_range[0]) & (s < s_range[1]) & (t > t_range[0]) & (t < t_range[1])


def test_texture_colors_are_srgb_decoded_and_repeat(tmp_path):
    result, _, _ = render(textured_ground(tmp_path))
    red_first = quadrant_pixels((0.1, 0.4), (0.6, 0.9))
    red_repeat = quadrant_pixels((1.1, 1.4), (1.6, 1.9))
    expected = srgb_decode((200, 40, 40))
    assert np.allclose(result.beauty[red_first, :3], expected, rtol=1e-3)
    assert np.allclose(result.beauty[red_repeat, :3], expected, rtol=1e-3)


def test_raw_texture_reads_code_values_linearly(tmp_path):
    result, _, _ = render(textured_ground(tmp_path, color_space="raw"))
    grey = quadrant_pixels((0.6, 0.9), (0.1, 0.4))
    assert np.allclose(result.beauty[grey, :3], 128 / 255.0, rtol=1e-3)


def test_texture_scale_and_bias_apply_after_decoding(tmp_path):
    result, _, _ = render(textured_ground(tmp_path, color_space="raw", scale=(0.5, 0.25, 2.0, 1.0),
                                          bias=(0.1, 0.2, -0.1, 0.0)))
    blue = quadrant_pixels((0.1, 0.4), (0.1, 0.4))
    expected = np.array([40, 40, 200]) / 255.0 * (0.5, 0.25, 2.0) + (0.1, 0.2, -0.1)
    assert np.allclose(result.beauty[blue, :3], expected, rtol=1e-3)


def test_clamp_wrap_extends_the_edge_texels(tmp_path):
    result, _, _ = render(textured_ground(tmp_path, wrap="clamp"))
    beyond = quadrant_pixels((1.2, 1.9), (1.2, 1.9))  # s, t > 1 clamp to the top-right texel
    assert np.allclose(result.beauty[beyond, :3], srgb_decode((40, 200, 40)), rtol=1e-3)


def test_black_wrap_is_black_outside_the_unit_square(tmp_path):
    result, _, _ = render(textured_ground(tmp_path, wrap="black"))
    beyond = quadrant_pixels((1.2, 1.9), (0.1, 1.9))
    assert np.allclose(result.beauty[beyond, :3], 0.0, atol=1e-6)


def test_missing_texture_uses_the_fallback_and_warns_once(tmp_path):
    result, _, diagnostics = render(textured_ground(tmp_path, file_name="absent.png", write=False))
    assert np.allclose(result.beauty[..., :3], (0.3, 0.6, 0.9), rtol=1e-3)
    missing = [w for w in diagnostics.warnings if "absent.png" in str(w)]
    assert len(missing) >= 1 and len(set(map(str, missing))) == len(missing)


# -------------------------------------------------------------- time, lens

def emissive_square(stage, path="/World/Square", half_size=0.25, z=0.5):
    glow = preview_material(stage, "/World/Looks/Glow", diffuseColor=(0, 0, 0),
                            emissiveColor=(1, 1, 1), roughness=1.0, ior=1.0)
    return add_quad(stage, path, half_size, z=z, material=glow)


def test_moving_object_is_motion_blurred_over_the_shutter(tmp_path):
    stage = new_stage(tmp_path / "blur.usda")
    cam = add_top_camera(stage, VIEW, (32, 8))
    cam.CreateShutterOpenAttr(-0.25)
    cam.CreateShutterCloseAttr(0.25)
    square = emissive_square(stage)
    op = UsdGeom.Xformable(square).AddTranslateOp()
    op.Set(Gf.Vec3d(-0.5, 0, 0), 0.75)  # moves 1 unit over the shutter
    op.Set(Gf.Vec3d(0.5, 0, 0), 1.25)
    result, scene, _ = render(stage, samples=4)
    assert scene.mesh_by_path("/World/Square").moving
    row = result.beauty[4, :, 0]
    x = pixel_world_xy(VIEW, (32, 8))[4, :, 0]
    # A 0.5-wide square sweeping 1 unit covers |x| < 0.25 half the time.
    assert np.allclose(row[np.abs(x) < 0.2], 0.5, atol=0.08)
    assert np.all(row[np.abs(x) > 0.8] == 0.0)
    # Blur redistributes but keeps the energy of the static square.
    assert row.sum() * (VIEW / 32) == pytest.approx(0.5, rel=0.05)


def test_instantaneous_shutter_renders_the_frame_sharp(tmp_path):
    stage = new_stage(tmp_path / "sharp.usda")
    add_top_camera(stage, VIEW, (32, 8))
    square = emissive_square(stage)
    op = UsdGeom.Xformable(square).AddTranslateOp()
    op.Set(Gf.Vec3d(-0.5, 0, 0), 0.75)
    op.Set(Gf.Vec3d(0.5, 0, 0), 1.25)
    result, scene, _ = render(stage, samples=4)
    assert not scene.mesh_by_path("/World/Square").moving
    row = result.beauty[4, :, 0]
    x = pixel_world_xy(VIEW, (32, 8))[4, :, 0]
    assert np.all(row[np.abs(x) < 0.2] == 1.0) and np.all(row[np.abs(x) > 0.3] == 0.0)


def test_depth_of_field_blurs_out_of_focus_objects_by_the_thin_lens_circle(tmp_path):
    f_stop, focus, distance, res = 8.0, 2.0, 3.5, 32

    def render_square(stop):
        stage = new_stage(tmp_path / f"dof{stop}.usda")
        cam = add_top_camera(stage, VIEW, (res, res), height=4.0, projection="perspective")
        cam.CreateFStopAttr(stop)
        cam.CreateFocusDistanceAttr(focus)
        emissive_square(stage, half_size=0.3)  # at z = 0.5: 3.5 from the camera
        return render(stage, samples=4)[0].beauty[..., 0]

    sharp, blurred = render_square(0.0), render_square(f_stop)
    lens_radius = (50.0 * 0.1) / (2 * f_stop)  # focal length is in tenths of a unit
    # Rays through a point at distance D spread over a disk of radius
    # R |D - F| / D on the focus plane, which spans 2 F tan(fov/2) = W pixels.
    focus_plane_width = 2.0 * focus * (36.0 / 2) / 50.0
    blur_px = lens_radius * abs(distance - focus) / distance / focus_plane_width * res
    middle = res // 2

    def extent(img):
        return int(((img[middle - 1] + img[middle]) > 2e-3).sum())

    assert extent(blurred) == pytest.approx(extent(sharp) + 2 * blur_px, abs=2.0)
    assert blurred.sum() == pytest.approx(sharp.sum(), rel=0.03)


# ---------------------------------------------------------- outputs, AOVs

def test_aovs_report_depth_normal_and_prim_id_of_the_front_surface(tmp_path):
    stage = ground_stage(tmp_path)
    add_sun(stage)
    result, scene, _ = render(stage)
    assert np.allclose(result.depth, 20.0, rtol=1e-5)  # camera at z = 20 looking down
    assert np.allclose(result.normal, (0, 0, 1), atol=1e-5)
    assert np.all(result.prim_id == scene.mesh_by_path("/World/Ground").prim_id)
    assert np.allclose(result.beauty[..., 3], 1.0)


def test_per_light_images_are_each_lights_own_contribution(tmp_path):
    stage = ground_stage(tmp_path)
    add_sun(stage, "/World/SunA", intensity=1.0)
    add_sun(stage, "/World/SunB", intensity=2.0)
    result, _, _ = render(stage)
    a, b = result.lights["/World/SunA"], result.lights["/World/SunB"]
    assert np.allclose(a[..., 0], lit(irradiance=1.0), rtol=1e-4)
    assert np.allclose(b[..., 0], lit(irradiance=2.0), rtol=1e-4)
    assert np.allclose(a + b, result.beauty[..., :3], rtol=1e-5)


def test_background_shows_the_dome_and_has_zero_alpha(tmp_path):
    stage = ground_stage(tmp_path, ground=False)
    add_quad(stage, "/World/Tile", 0.5, material=lambert_material(stage, "/World/Looks/T"))
    add_light(stage, "dome", "/World/Sky", intensity=0.5, color=(0.2, 0.4, 1.0))
    result, _, _ = render(stage)
    outside = region(lambda x, y: (np.abs(x) > 0.6) | (np.abs(y) > 0.6))
    assert np.allclose(result.beauty[outside, :3], 0.5 * np.array([0.2, 0.4, 1.0]), rtol=1e-5)
    assert np.allclose(result.beauty[outside, 3], 0.0)
    assert np.allclose(result.lights["/World/Sky"][outside], result.beauty[outside, :3])


def test_same_seed_gives_the_same_image_and_another_seed_other_noise(tmp_path):
    stage = ground_stage(tmp_path)
    add_light(stage, "sphere", "/World/Key", (0.2, 0.1, 0.8), radius=0.3, intensity=2.0)
    first, _, _ = render(stage, seed=7)
    again, _, _ = render(stage, seed=7)
    other, _, _ = render(stage, seed=8)
    assert np.array_equal(first.beauty, again.beauty)
    assert not np.array_equal(first.beauty, other.beauty)
    # Both are unbiased estimates of the same image.
    assert other.beauty[..., 0].mean() == pytest.approx(first.beauty[..., 0].mean(), rel=0.01)


def test_shot_far_from_the_origin_renders_like_the_shot_at_the_origin(tmp_path):
    def shot(offset, name):
        stage = new_stage(tmp_path / name)
        root = UsdGeom.Xform.Get(stage, "/World")
        root.AddTranslateOp().Set(Gf.Vec3d(offset, -offset, 0.0))
        add_top_camera(stage, VIEW, RES)
        add_quad(stage, "/World/Ground", 10.0, material=lambert_material(stage, "/World/Looks/G"))
        add_light(stage, "sphere", "/World/Key", (0.2, 0.1, 0.8), radius=0.3, intensity=2.0)
        return render(stage)[0].beauty

    near, far = shot(0.0, "near.usda"), shot(1e5, "far.usda")
    assert np.allclose(near, far, rtol=2e-3, atol=1e-5)


def test_deforming_points_are_motion_blurred_like_a_moving_transform(tmp_path):
    stage = new_stage(tmp_path / "deform.usda")
    cam = add_top_camera(stage, VIEW, (32, 8))
    cam.CreateShutterOpenAttr(-0.25)
    cam.CreateShutterCloseAttr(0.25)
    square = emissive_square(stage)
    points = np.array(square.GetPointsAttr().Get())
    square.GetPointsAttr().Set([Gf.Vec3f(*(p + (-0.5, 0, 0))) for p in points], 0.75)
    square.GetPointsAttr().Set([Gf.Vec3f(*(p + (0.5, 0, 0))) for p in points], 1.25)
    result, scene, _ = render(stage, samples=4)
    assert scene.mesh_by_path("/World/Square").moving
    row = result.beauty[4, :, 0]
    x = pixel_world_xy(VIEW, (32, 8))[4, :, 0]
    assert np.allclose(row[np.abs(x) < 0.2], 0.5, atol=0.08)
    assert row.sum() * (VIEW / 32) == pytest.approx(0.5, rel=0.05)


# ---------------------------------------------------------------- shaping

def point_light_stage(tmp_path, height=1.0, **shaping):
    stage = ground_stage(tmp_path)
    add_light(stage, "sphere", "/World/Spot", (0, 0, height), radius=0.1, intensity=100.0,
              treatAsPoint=True, specular=0.0, **shaping)
    return stage


def single_sample_world_xy(seed=0):
    """Where each pixel's one visibility sample lands (S = 1, seed 0): with a
    box filter of width 1 the pixel is exactly that sample's value."""
    from lightspeed.bake.camera_rays import generate_camera_samples

    w, h = RES
    film = generate_camera_samples(w, h, 1, seed, 1).film.reshape(h, w, 2)
    return np.stack([(film[..., 0] / w - 0.5) * VIEW, (0.5 - film[..., 1] / h) * VIEW * h / w], -1)


def point_light_expected(height, factor):
    """rho/pi * I cos(theta) / d^2 * factor(theta_off, cos_off) for a spot
    pointing down (its -Z axis) at the single sample positions."""
    xy = single_sample_world_xy()
    d2 = xy[..., 0] ** 2 + xy[..., 1] ** 2 + height ** 2
    cos_off = height / np.sqrt(d2)
    intensity = 100.0 * math.pi * 0.1 ** 2
    radiance = lit(irradiance=intensity * cos_off / d2)
    f = factor(np.arccos(cos_off), cos_off)
    return radiance[..., None] * f if np.ndim(f) == 3 else radiance * f


def test_cone_shaping_follows_one_minus_smoothstep_to_the_cutoff(tmp_path):
    angle, softness = 30.0, 0.5
    stage = point_light_stage(tmp_path, **{"shaping__cone__angle": angle,
                                           "shaping__cone__softness": softness})
    result, _, _ = render(stage, samples=1)
    cutoff = math.radians(angle)
    start = cutoff * (1 - softness)

    def cone(theta, _):
        t = np.clip((theta - start) / (cutoff - start), 0, 1)
        return 1 - t * t * (3 - 2 * t)

    expected = point_light_expected(1.0, cone)
    assert np.allclose(result.beauty[..., 0], expected, rtol=1e-4, atol=1e-7)
    assert (expected == 0).any() and (expected > 0).any()  # the cutoff is in view


def test_focus_narrows_the_beam_towards_the_focus_tint(tmp_path):
    tint = np.array([0.2, 0.0, 0.5])
    stage = point_light_stage(tmp_path, **{"shaping__focus": 4.0,
                                           "shaping__focusTint": tuple(tint)})
    result, _, _ = render(stage, samples=1)

    def focus(_, cos_off):
        f = (np.abs(cos_off) ** 4.0)[..., None]
        return tint * (1 - f) + f  # lerp(focusFactor, focusTint, white)

    assert np.allclose(result.beauty[..., :3], point_light_expected(1.0, focus), rtol=1e-4)


def test_ies_profile_scales_the_light_by_its_candela_distribution(tmp_path):
    ies = tmp_path / "beam.ies"
    # Axially symmetric: 1000 cd at nadir falling linearly to 0 at 60 degrees.
    ies.write_text("IESNA:LM-63-2002\n[TEST] beam\nTILT=NONE\n"
                   "1 1000 1 4 1 1 2 0 0 0\n1 1 0\n"
                   "0 20 40 60\n0\n1000 666.667 333.333 0\n")
    stage = point_light_stage(tmp_path, **{"shaping__ies__file": Sdf.AssetPath(str(ies))})
    result, _, _ = render(stage, samples=1)

    def profile(theta, _):  # peak-normalized: candela / 1000
        return np.clip(1.0 - np.degrees(theta) / 60.0, 0, 1)

    assert np.allclose(result.beauty[..., 0], point_light_expected(1.0, profile), rtol=1e-3,
                       atol=1e-7)
