"""Scene scale from 1e-3 to 1e5 units, and 1e5 units from the origin.

Issue 8 (part 3): "scenes scaled from 1e-3 to 1e5 units and placed 1e5 units
from the origin (camera-relative positions keep the preview error
unchanged)".

One small shot - a ground, a card and a sphere, a sphere light, a rect
light and a distant light, a perspective camera with depth of field - is
built at scale s in {1e-3, 1, 1e5}, at the origin and translated by 1e5 units
along each axis (a double-precision translate op above everything, as a
layout would place a set).  Every length scales with s: points, the
sphere's radius, translations, the light's radius and the rect's size, the
camera's clipping range and focus distance, and its focal length and
apertures - UsdGeomCamera keeps those in tenths of a scene unit, and the
lens radius is focalLength / (2 fStop) of them, so depth of field scales only
if they do.  Why the image is then invariant, light by light:

* sphere light, ``normalize`` off: radiance L = intensity, and the
  irradiance of a sphere of radius r at distance d is pi L (r/d)^2 - a ratio
  of lengths, unchanged by s;
* rect light, ``normalize`` on: L = intensity / area, area scaling as s^2,
  and irradiance is L times a solid angle (a ratio of areas): invariant
  when intensity scales as s^2, which it does here;
* distant light: no length at all.

So the reference render is the same image at every scale, and the
preview's error against it - mean absolute error as a fraction of the
reference's peak - must stay what it is at s = 1 at the origin, shadows on
(shadow maps against ray-traced shadows) and off (oracle step 3, ~1e-8).

The tolerance.  Render space is world minus the camera position, taken in
float64 before anything becomes float32 (`bake/camera_rays.render_origin`,
`ShotBake.render_origin`, `render_space_light`), and every epsilon is
relative (`RayTracer.epsilon`, the shadow-map bias, the cube maps' range), so
each stage rounds relative to its own magnitudes: a scaled or displaced shot
differs from the unit shot only by float32 rounding - authored points are
float32 (one rounding, 2^-24 relative), then a few dozen roundings along each
pixel's shading and filtering.  256 ulps of the image peak (1.5e-5) bounds
that with room (measured: at most 16).  Anything discrete - a visibility
sample that hits another surface, a shadow-map texel compared the other way -
would move a pixel by a quarter of its contrast at least, far past it.  By
the triangle inequality the error then changes by at most twice that.

The last test is the extreme inside one shot: the unit set beside a terrain
2e5 units wide.  Shadow maps used to clip at a fraction of the whole shot's
extent and lost every shadow; their range now follows the light's own
surroundings (`graph/shadow_maps.ShadowMapNode._cube_range`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, UsdGeom, UsdRender, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage

from stage_factory import add_light, new_stage, preview_material

S = 2
LIGHT_SAMPLES = 2
RES = (20, 20)
SCALES = (1e-3, 1.0, 1e5)
OFFSET = 1e5
IMAGE_TOL = 256 * 2.0 ** -24  # of the reference's peak
ERROR_TOL = 2 * IMAGE_TOL


def quad(stage, path: str, half: float, z: float, s: float, material, center=(0.0, 0.0),
         double_sided: bool = False) -> None:
    mesh = UsdGeom.Mesh.Define(stage, path)
    cx, cy = center
    corners = [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half),
               (cx - half, cy + half)]
    mesh.CreatePointsAttr([Gf.Vec3f(s * x, s * y, s * z) for x, y in corners])
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    mesh.CreateSubdivisionSchemeAttr("none")
    mesh.CreateDoubleSidedAttr(double_sided)
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)


def build_shot(folder: Path, s: float, offset: float) -> Path:
    """The shot at scale ``s``, everything under /World/Set translated by
    ``offset`` along x, -y and z."""
    path = folder / f"shot_{s:g}_{offset:g}.usda"
    stage = new_stage(path)
    root = UsdGeom.Xform.Define(stage, "/World/Set")
    root.AddTranslateOp().Set(Gf.Vec3d(offset, -offset, offset))
    camera = UsdGeom.Camera.Define(stage, "/World/Set/Camera")
    camera.CreateProjectionAttr("perspective")
    camera.CreateFocalLengthAttr(35.0 * s)  # tenths of a scene unit
    camera.CreateHorizontalApertureAttr(36.0 * s)
    camera.CreateVerticalApertureAttr(36.0 * s)
    camera.CreateClippingRangeAttr(Gf.Vec2f(0.01 * s, 100.0 * s))
    camera.CreateFStopAttr(4.0)
    camera.CreateFocusDistanceAttr(5.0 * s)
    camera.AddTranslateOp().Set(Gf.Vec3d(0.0, -3.0 * s, 4.0 * s))
    camera.AddRotateXYZOp().Set(Gf.Vec3f(37.0, 0.0, 0.0))
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateResolutionAttr(Gf.Vec2i(*RES))
    settings.GetCameraRel().SetTargets([camera.GetPath()])
    stage.SetMetadata("renderSettingsPrimPath", "/Render/Settings")
    grey = preview_material(stage, "/World/Looks/Grey", diffuseColor=(0.7, 0.7, 0.7),
                            roughness=0.8)
    glossy = preview_material(stage, "/World/Looks/Glossy", diffuseColor=(0.8, 0.3, 0.2),
                              roughness=0.3)
    quad(stage, "/World/Set/Ground", 2.0, 0.0, s, grey)
    quad(stage, "/World/Set/Card", 0.4, 0.7, s, glossy, center=(-0.3, 0.2), double_sided=True)
    ball = UsdGeom.Sphere.Define(stage, "/World/Set/Ball")
    ball.CreateRadiusAttr(0.4 * s)
    ball.AddTranslateOp().Set(Gf.Vec3d(0.7 * s, -0.3 * s, 0.4 * s))
    UsdShade.MaterialBindingAPI.Apply(ball.GetPrim()).Bind(glossy)
    add_light(stage, "sphere", "/World/Set/Bulb", translate=(1.0 * s, 0.5 * s, 2.5 * s),
              intensity=8.0, radius=0.3 * s)
    add_light(stage, "rect", "/World/Set/Panel", translate=(-1.5 * s, 1.0 * s, 3.0 * s),
              rotate_xyz=(20.0, -20.0, 0.0), intensity=4.0 * s * s, width=1.0 * s,
              height=0.6 * s, normalize=True)
    add_light(stage, "distant", "/World/Set/Sun", rotate_xyz=(30.0, 10.0, 0.0),
              intensity=300.0, angle=2.0)
    stage.GetRootLayer().Save()
    return path


def preview_error(image: np.ndarray, truth: np.ndarray) -> float:
    """Mean absolute error as a fraction of the reference's peak."""
    return float(np.abs(image[..., :3] - truth[..., :3]).mean() / truth[..., :3].max())


def render_shot(path: Path) -> dict:
    """Per shadows on/off: (preview final level, reference) - and the scene."""
    scene = sync_stage(str(path))
    bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S,
                                            light_samples=LIGHT_SAMPLES))
    out = {"scene": scene, "bake": bake}
    for shadows in (True, False):
        truth = render_reference(scene, ReferenceSettings(
            samples=S, shadows=shadows, light_samples=LIGHT_SAMPLES)).beauty
        with PreviewSession(scene, bake, shadows=shadows) as session:
            image = session.render_level("final").copy()
            assert not session.diagnostics.by_category("non-finite")
        out[shadows] = (image, truth)
    return out


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scales")
    return {(s, offset): render_shot(build_shot(folder, s, offset))
            for s in SCALES for offset in (0.0, OFFSET)}


PLACEMENTS = [(s, offset) for s in SCALES for offset in (0.0, OFFSET)
              if (s, offset) != (1.0, 0.0)]


def test_the_unit_shot_is_lit_shadowed_and_defocused(shots):
    """The baseline exercises what the scales must preserve: every light
    contributes, shadows change the image, the lens has an aperture."""
    unit = shots[(1.0, 0.0)]
    scene = unit["scene"]
    assert {light.type for light in scene.lights} == {"sphere", "rect", "distant"}
    assert scene.camera.f_stop > 0 and scene.camera.focus_distance == pytest.approx(5.0)
    shadowed, unshadowed = unit[True][1], unit[False][1]
    assert preview_error(unshadowed, shadowed) > 0.01
    coverage = shadowed[..., 3]
    assert 0.3 < coverage.mean() < 1.0


@pytest.mark.parametrize("s, offset", PLACEMENTS)
def test_render_space_is_camera_relative_in_float64(shots, s, offset):
    bake = shots[(s, offset)]["bake"]
    camera = np.array([0.0, -3.0 * s, 4.0 * s]) + np.array([offset, -offset, offset])
    np.testing.assert_allclose(bake.render_origin, camera, rtol=1e-12, atol=1e-12 * s)
    # What the GPU receives is small: the shading points around the camera.
    positions = bake.shadow_geometry.positions
    assert np.abs(positions).max() <= 10.0 * s


@pytest.mark.parametrize("shadows", [True, False])
@pytest.mark.parametrize("s, offset", PLACEMENTS)
def test_the_preview_error_is_unchanged_by_scale_and_placement(shots, s, offset, shadows):
    unit = preview_error(*shots[(1.0, 0.0)][shadows])
    here = preview_error(*shots[(s, offset)][shadows])
    assert abs(here - unit) <= ERROR_TOL, (here, unit)
    if not shadows:  # oracle step 3: the same hits, shaded in float32
        assert here <= 1e-5


@pytest.mark.parametrize("shadows", [True, False])
@pytest.mark.parametrize("s, offset", PLACEMENTS)
def test_the_images_are_the_same_at_every_scale_and_placement(shots, s, offset, shadows):
    unit_preview, unit_truth = shots[(1.0, 0.0)][shadows]
    image, truth = shots[(s, offset)][shadows]
    peak = float(unit_truth[..., :3].max())
    np.testing.assert_allclose(truth, unit_truth, rtol=0, atol=IMAGE_TOL * peak)
    np.testing.assert_allclose(image, unit_preview, rtol=0, atol=IMAGE_TOL * peak)


def test_a_terrain_1e5_units_wide_leaves_the_small_sets_shadows_mapped(tmp_path, shots):
    """The unit set on a 2e5-unit terrain: the shadow maps' error against
    ray-traced shadows stays that of the set alone (within 1% of the peak:
    the terrain adds receivers, not error), where clipping at a fraction of
    the terrain's extent made it as large as leaving shadows out."""
    from pxr import Usd

    path = build_shot(tmp_path, 1.0, 0.0)
    stage = Usd.Stage.Open(str(path))
    quad(stage, "/World/Set/Terrain", 1e5, -0.5, 1.0,
         UsdShade.Material.Get(stage, "/World/Looks/Grey"))
    stage.GetRootLayer().Save()
    wide = render_shot(path)
    image, truth = wide[True]
    unshadowed = wide[False][1]
    error, without = preview_error(image, truth), preview_error(unshadowed, truth)
    alone = preview_error(*shots[(1.0, 0.0)][True])
    assert error <= alone + 0.01 and error < 0.25 * without, (error, alone, without)
