"""Degenerate geometry: zero-area and sliver triangles, degenerate and
zero-length normals - finite everywhere, and covering what their area covers.

Issue 8 (part 3): "zero-area and sliver triangles" must neither crash nor
put a NaN in any stage - sync, bake, reference render, preview.

What each case must do, derived:

* a **zero-area triangle** (a repeated vertex, three collinear vertices, a
  polygon whose vertices lie on one line - so its Newell normal is zero
  too) has no interior: a ray meets it in a set of measure zero, so it
  contributes no hits.  Sync drops and counts such triangles; a renderer
  handed them directly (a host that is not USD fills `Scene` itself) must
  render exactly the image it renders without them;
* an **authored zero-length normal** has no direction.  Where the
  interpolated normal vanishes or is not finite, shading uses the geometric
  normal, so a flat quad whose normals are (0, 0, 1) at some corners and
  zero at the others shades as the faceted quad with no normals at all:
  bit-identical images;
* a **bowtie** face (its Newell normal is zero, but its two fan triangles
  have real area) is valid topology with real triangles: finite, rendered;
* a **sliver** (height 1e-6 of its length) has a real, tiny area.  This one
  is 2e5 units long and 0.2 high, so it covers a visible band one or two
  pixels high across the frame; within the view its edges match a convex
  pentagon in the same plane to 5e-6 units, far under the sample spacing,
  so the two cover the same visibility samples (the same prim-id and alpha
  images).  Its (Lambertian) shading can differ only by where float32 puts
  a point interpolated from corners 1e5 units away: barycentrics good to
  an ulp of 0.5 and products and sums rounded at 1e5 leave it within about
  two float32 ulps at 1e5, 1.6e-2 units, and irradiance falling off as
  1 / d^2 from lights at least 2.5 units away changes by at most
  2 * 1.6e-2 / 2.5, 1.3% (measured: 0.4%).  The preview resolves the bake
  of those same hits, so it matches the reference to oracle step 3's
  float32 tolerance regardless.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pxr import Gf, UsdGeom, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    preview_material

S = 2
RES = (16, 16)
VIEW = 4.0
FILTER = PixelFilter("box", 1.0)
# Oracle step 3 (docs/architecture.md section 5): per-sample shading, shadows off.
ORACLE_RTOL = 1e-5
SLIVER_LENGTH, SLIVER_HEIGHT, SLIVER_Y, SLIVER_Z = 2e5, 0.2, 0.25, 0.05
# Two float32 ulps at 1e5 of position error, irradiance from 2.5 units.
SLIVER_RTOL = 2.0 * (2.0 * np.spacing(np.float32(1e5))) / 2.5


def base_stage(path):
    stage = new_stage(path)
    add_top_camera(stage, VIEW, RES, height=6.0)
    add_quad(stage, "/World/Ground", 3.0, material=lambert_material(stage, "/World/Looks/Grey"))
    add_light(stage, "sphere", "/World/Lights/Bulb", translate=(0.6, 0.4, 2.5), intensity=20.0,
              radius=0.3)
    add_light(stage, "rect", "/World/Lights/Panel", translate=(-1.0, -0.5, 3.0),
              rotate_xyz=(15.0, -10.0, 0.0), intensity=6.0, width=1.0, height=0.6)
    return stage


def shards(stage, *, degenerate: bool):
    """A card above the ground at (-0.8, 0.8); with ``degenerate`` the same
    mesh also holds a repeated-vertex triangle, a collinear triangle, a
    collinear quad and vertex normals, zero at two of the card's corners."""
    mesh = UsdGeom.Mesh.Define(stage, "/World/Shards")
    card = [(-1.3, 0.3, 0.3), (-0.3, 0.3, 0.3), (-0.3, 1.3, 0.3), (-1.3, 1.3, 0.3)]
    line = [(0.5, -1.5, 0.4), (1.0, -1.0, 0.4), (1.5, -0.5, 0.4), (1.75, -0.25, 0.4)]
    counts, indices, points = [4], [0, 1, 2, 3], card
    if degenerate:
        points = card + line
        counts += [3, 3, 4]
        indices += [0, 1, 1, 4, 5, 6, 4, 5, 6, 7]
        mesh.CreateNormalsAttr([Gf.Vec3f(0, 0, 1), Gf.Vec3f(0, 0, 0), Gf.Vec3f(0, 0, 1),
                                Gf.Vec3f(0, 0, 0)] + [Gf.Vec3f(0, 0, 0)] * 4)
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in points])
    mesh.CreateFaceVertexCountsAttr(counts)
    mesh.CreateFaceVertexIndicesAttr(indices)
    mesh.CreateSubdivisionSchemeAttr("none")
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(
        preview_material(stage, "/World/Looks/Card", diffuseColor=(0.9, 0.4, 0.1),
                         roughness=0.4))


def bowtie(stage):
    """A self-crossing quad: Newell normal zero, two real fan triangles."""
    mesh = UsdGeom.Mesh.Define(stage, "/World/Bowtie")
    mesh.CreatePointsAttr([Gf.Vec3f(0.4, 0.4, 0.2), Gf.Vec3f(1.4, 1.4, 0.2),
                           Gf.Vec3f(1.4, 0.4, 0.2), Gf.Vec3f(0.4, 1.4, 0.2)])
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    mesh.CreateSubdivisionSchemeAttr("none")
    mesh.CreateDoubleSidedAttr(True)


def sliver_or_band(stage, *, sliver: bool):
    """The sliver (-L/2, y, z), (L/2, y, z), (0, y + h, z) with h / L = 1e-6,
    or the convex pentagon that is the sliver clipped to |x| <= 2.5."""
    mesh = UsdGeom.Mesh.Define(stage, "/World/Sliver")
    y, h, z, half = SLIVER_Y, SLIVER_HEIGHT, SLIVER_Z, SLIVER_LENGTH / 2
    if sliver:
        points = [(-half, y, z), (half, y, z), (0.0, y + h, z)]
    else:
        edge = y + h * (1.0 - 2.5 / half)
        points = [(-2.5, y, z), (2.5, y, z), (2.5, edge, z), (0.0, y + h, z), (-2.5, edge, z)]
    mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in points])
    mesh.CreateFaceVertexCountsAttr([len(points)])
    mesh.CreateFaceVertexIndicesAttr(list(range(len(points))))
    mesh.CreateSubdivisionSchemeAttr("none")
    # Lambertian: its shading depends on the point only through irradiance.
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(
        lambert_material(stage, "/World/Looks/Red", albedo=(0.9, 0.05, 0.05)))


def synced(tmp_path, name, *builders, diagnostics=None):
    path = tmp_path / f"{name}.usda"
    stage = base_stage(path)
    for build in builders:
        build(stage)
    stage.GetRootLayer().Save()
    return sync_stage(str(path), diagnostics=diagnostics)


def reference(scene, shadows=False, diagnostics=None):
    return render_reference(scene, ReferenceSettings(samples=S, shadows=shadows,
                                                     pixel_filter=FILTER, light_samples=2),
                            diagnostics=diagnostics)


def preview(scene, shadows=False):
    """(final-level image, bake, diagnostics of bake and preview)."""
    diagnostics = Diagnostics()
    bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S, pixel_filter=FILTER,
                                            light_samples=2), diagnostics=diagnostics)
    with PreviewSession(scene, bake, shadows=shadows, diagnostics=diagnostics) as session:
        image = session.render_level("final").copy()
    return image, bake, diagnostics


def assert_finite_and_unreported(images, diagnostics):
    for image in images:
        assert np.isfinite(image).all()
    assert not diagnostics.by_category("non-finite"), diagnostics.by_category("non-finite")


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    scene = synced(tmp_path_factory.mktemp("clean"), "clean",
                   lambda st: shards(st, degenerate=False))
    return scene, reference(scene), preview(scene)[0]


@pytest.fixture(scope="module")
def degenerate(tmp_path_factory):
    diagnostics = Diagnostics()
    scene = synced(tmp_path_factory.mktemp("degenerate"), "degenerate",
                   lambda st: shards(st, degenerate=True), diagnostics=diagnostics)
    return scene, diagnostics


def test_sync_drops_and_counts_every_zero_area_triangle(degenerate):
    scene, diagnostics = degenerate
    mesh = scene.mesh_by_path("/World/Shards")
    assert mesh.triangle_count == 2  # the card's two; 1 + 1 + 2 had no area
    assert scene.stats["zero_area_triangles"] == 4
    assert any(w.where == "/World/Shards" and "4 zero-area triangles" in w.message
               for w in diagnostics.by_category("geometry"))
    assert np.isfinite(mesh.normals.values).all()


def test_zero_area_faces_and_zero_length_normals_change_no_pixel(degenerate, clean):
    """Reference and preview of the degenerate mesh equal those of the bare
    card, exactly: the dropped triangles had no hits, and the normals that
    vanish shade as the geometric normal the bare card uses."""
    scene, _ = degenerate
    _, clean_reference, clean_preview = clean
    diagnostics = Diagnostics()
    truth = reference(scene, diagnostics=diagnostics)
    image, _, bake_diagnostics = preview(scene)
    diagnostics.extend(bake_diagnostics)
    assert_finite_and_unreported([truth.beauty, image], diagnostics)
    np.testing.assert_array_equal(truth.beauty, clean_reference.beauty)
    np.testing.assert_array_equal(image, clean_preview)


def with_zero_area_triangles(mesh):
    """``mesh`` plus one triangle of each zero-area kind - a repeated
    vertex, and three vertices on one line through the middle of the card -
    appended as a host that is not USD could hand them over."""
    points = np.asarray(mesh.points)
    mid = (points[0, 0] + points[0, 2]) / 2.0
    extra_points = np.stack([points[0, 0], mid, points[0, 2]])[None]
    start = points.shape[1]
    points = np.concatenate([points, extra_points], axis=1)
    extra = np.array([[0, 1, 1], [start, start + 1, start + 2]])

    def extended(pv):
        if pv is None:
            return None
        rows = pv.corner_index[:1].repeat(2, axis=0)
        return replace(pv, corner_index=np.concatenate([pv.corner_index, rows]))

    return replace(mesh, points=points, triangles=np.concatenate([mesh.triangles, extra]),
                   face_of_triangle=np.concatenate([mesh.face_of_triangle, [0, 0]]),
                   normals=extended(mesh.normals),
                   primvars={k: extended(v) for k, v in mesh.primvars.items()})


def test_zero_area_triangles_handed_to_the_renderer_directly_cover_nothing(clean):
    scene, clean_reference, clean_preview = clean
    meshes = tuple(with_zero_area_triangles(m) if m.path == "/World/Shards" else m
                   for m in scene.meshes)
    assert scene.mesh_by_path("/World/Shards").triangle_count + 2 == \
        next(m for m in meshes if m.path == "/World/Shards").triangle_count
    raw = replace(scene, meshes=meshes)
    diagnostics = Diagnostics()
    truth = reference(raw, diagnostics=diagnostics)
    image, bake, bake_diagnostics = preview(raw)
    diagnostics.extend(bake_diagnostics)
    assert_finite_and_unreported([truth.beauty, image], diagnostics)
    np.testing.assert_array_equal(truth.beauty, clean_reference.beauty)
    np.testing.assert_array_equal(image, clean_preview)
    assert np.isfinite(bake.shadow_geometry.positions).all()


def test_a_bowtie_face_with_a_zero_normal_renders_finite(tmp_path):
    scene = synced(tmp_path, "bowtie", bowtie)
    mesh = scene.mesh_by_path("/World/Bowtie")
    assert mesh.triangle_count == 2
    diagnostics = Diagnostics()
    truth = reference(scene, shadows=True, diagnostics=diagnostics)
    image, bake, bake_diagnostics = preview(scene, shadows=True)
    diagnostics.extend(bake_diagnostics)
    assert_finite_and_unreported([truth.beauty, image], diagnostics)
    assert mesh.prim_id in truth.prim_id  # its triangles are real: it is seen


@pytest.fixture(scope="module")
def sliver_and_band(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sliver")
    return (synced(folder, "sliver", lambda st: sliver_or_band(st, sliver=True)),
            synced(folder, "band", lambda st: sliver_or_band(st, sliver=False)))


def test_the_sliver_is_kept_and_covers_what_the_band_covers(sliver_and_band):
    sliver, band = sliver_and_band
    mesh = sliver.mesh_by_path("/World/Sliver")
    assert mesh.triangle_count == 1
    p = np.asarray(mesh.points[0], np.float64)
    aspect = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])) / \
        np.linalg.norm(p[1] - p[0]) ** 2
    assert aspect == pytest.approx(1e-6, rel=1e-6)
    a, b = reference(sliver), reference(band)
    prim = mesh.prim_id
    seen = a.prim_id == prim
    assert 0 < seen.sum() <= 2 * RES[0]  # a band one or two pixels high
    np.testing.assert_array_equal(seen, b.prim_id == band.mesh_by_path("/World/Sliver").prim_id)
    np.testing.assert_array_equal(a.beauty[..., 3], b.beauty[..., 3])


def test_the_sliver_shades_like_the_band_within_float32_at_1e5(sliver_and_band):
    sliver, band = sliver_and_band
    a, b = reference(sliver).beauty[..., :3], reference(band).beauty[..., :3]
    assert np.isfinite(a).all()
    np.testing.assert_allclose(a, b, rtol=SLIVER_RTOL, atol=1e-6 * b.max())


@pytest.mark.parametrize("shadows", [False, True])
def test_the_sliver_contributes_consistently_in_preview_and_reference(sliver_and_band, shadows):
    """Shadows off: oracle step 3 (the same hits, float32 shading).  On: the
    sliver is a caster 1e5 units long in every shadow map, and the preview's
    shadow-map error stays what it is for the band."""
    sliver, band = sliver_and_band
    errors = []
    for scene in (sliver, band):
        diagnostics = Diagnostics()
        truth = reference(scene, shadows=shadows, diagnostics=diagnostics).beauty
        image, _, bake_diagnostics = preview(scene, shadows=shadows)
        diagnostics.extend(bake_diagnostics)
        assert_finite_and_unreported([truth, image], diagnostics)
        if not shadows:
            np.testing.assert_allclose(image, truth, rtol=ORACLE_RTOL,
                                       atol=ORACLE_RTOL * truth.max())
        errors.append(float(np.abs(image - truth)[..., :3].mean() / truth[..., :3].max()))
    assert errors[0] <= errors[1] + 1e-3, errors
