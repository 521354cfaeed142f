"""Scene sync from USD (delegate/scene_sync.py and the modules it drives).

Each test builds a small stage with the pxr API, syncs it, and checks one
behaviour against a value derived here from the authored data.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdRender, UsdShade

from lightspeed.bake.scene import LIGHT_TYPES, Scene
from lightspeed.delegate.scene_report import format_scene_report, scene_report
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.delegate.stage_loading import open_stage
from lightspeed.specialize.diagnostics import Diagnostics, InputError

SQUARE = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


# -- helpers ----------------------------------------------------------------


def new_stage(up_axis: str = "Y", camera: bool = True) -> Usd.Stage:
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, up_axis)
    stage.SetTimeCodesPerSecond(24)
    if camera:
        UsdGeom.Camera.Define(stage, "/Cam")
    return stage


def define_mesh(stage, path, points, counts, indices, scheme="none") -> UsdGeom.Mesh:
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in points])
    mesh.CreateFaceVertexCountsAttr(counts)
    mesh.CreateFaceVertexIndicesAttr(indices)
    mesh.CreateSubdivisionSchemeAttr(scheme)
    return mesh


def define_quad(stage, path="/World/Quad", scheme="none") -> UsdGeom.Mesh:
    return define_mesh(stage, path, SQUARE, [4], [0, 1, 2, 3], scheme)


def define_two_quads(stage, path="/World/Strip") -> UsdGeom.Mesh:
    points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0)]
    return define_mesh(stage, path, points, [4, 4], [0, 1, 2, 3, 1, 4, 5, 2])


def sync(stage, **kwargs) -> Scene:
    return sync_stage(stage, **kwargs)


def geometric_normals(mesh, time_index: int = 0) -> np.ndarray:
    p = mesh.points[time_index][mesh.triangles]
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def corner_values(primvar, time_index: int | None = None) -> np.ndarray:
    values = primvar.values if time_index is None else primvar.values[time_index]
    return values[primvar.corner_index]


def to_numpy(matrix) -> np.ndarray:
    return np.array(matrix, dtype=np.float64)


def define_material(stage, path, roughness=0.25):
    material = UsdShade.Material.Define(stage, path)
    surface = UsdShade.Shader.Define(stage, f"{path}/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(roughness)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    return material, surface


def bind(prim, material, purpose=UsdShade.Tokens.allPurpose):
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material, materialPurpose=purpose)


def write(path, text: str):
    path.write_text(text)
    return path


CAMERA_AND_QUAD = """
def Camera "Cam" {}
def Mesh "Quad" {
    point3f[] points = [(0,0,0), (1,0,0), (1,1,0), (0,1,0)]
    int[] faceVertexCounts = [4]
    int[] faceVertexIndices = [0, 1, 2, 3]
}
"""


# -- stage loading -------------------------------------------------------------


def test_missing_stage_file_raises_naming_the_file(tmp_path):
    missing = tmp_path / "nope.usda"
    with pytest.raises(InputError) as error:
        sync_stage(str(missing))
    assert error.value.where == str(missing)


def test_unparsable_stage_raises_naming_the_file(tmp_path):
    bad = write(tmp_path / "bad.usda", "#usda 1.0\ndef Xform {{{ nonsense\n")
    with pytest.raises(InputError) as error:
        open_stage(bad)
    assert error.value.where == str(bad)


def test_missing_sublayer_raises_naming_the_sublayer(tmp_path):
    root = write(
        tmp_path / "root.usda",
        "#usda 1.0\n(\n subLayers = [@./lighting.usda@]\n)\n" + CAMERA_AND_QUAD,
    )
    with pytest.raises(InputError) as error:
        sync_stage(str(root))
    assert "lighting.usda" in str(error.value)


def test_missing_reference_raises_naming_the_asset(tmp_path):
    text = '#usda 1.0\ndef Xform "Asset" (references = @./chair.usda@) {}\n' + CAMERA_AND_QUAD
    root = write(tmp_path / "root.usda", text)
    with pytest.raises(InputError) as error:
        sync_stage(str(root))
    assert "chair.usda" in str(error.value)


def test_reference_to_a_missing_prim_in_an_existing_file_is_a_warning(tmp_path):
    write(tmp_path / "chair.usda", '#usda 1.0\ndef Xform "Chair" {}\n')
    text = (
        '#usda 1.0\ndef Xform "Asset" (references = @./chair.usda@</Table>) {}\n' + CAMERA_AND_QUAD
    )
    root = write(tmp_path / "root.usda", text)
    diagnostics = Diagnostics()
    sync_stage(str(root), diagnostics=diagnostics)
    [warning] = diagnostics.by_category("composition")
    assert warning.where == "/Asset"


def test_stage_without_gprims_syncs_empty_with_a_warning_naming_it(tmp_path):
    # A shading or lighting layer opened on its own: usdview shows it empty,
    # and so does the preview (its background), rather than refusing it.
    root = write(tmp_path / "empty.usda", '#usda 1.0\ndef Camera "Cam" {}\ndef Xform "World" {}\n')
    diagnostics = Diagnostics()
    scene = sync_stage(str(root), diagnostics=diagnostics)
    assert len(scene.meshes) == 0
    [warning] = diagnostics.by_category("empty-stage")
    assert warning.where == str(root)
    assert "nothing to render" in warning.message


def test_frame_defaults_to_the_stage_start_time_code():
    stage = new_stage()
    stage.SetStartTimeCode(12)
    stage.SetEndTimeCode(20)
    define_quad(stage)
    assert sync(stage).frame == 12.0


# -- meshes --------------------------------------------------------------------


def test_mesh_points_are_in_world_space():
    stage = new_stage()
    parent = UsdGeom.Xform.Define(stage, "/World")
    parent.AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
    parent.AddScaleOp().Set(Gf.Vec3f(2, 2, 2))
    define_quad(stage)
    mesh = sync(stage).mesh_by_path("/World/Quad")
    expected = np.array(SQUARE) * 2 + np.array([1, 2, 3])
    np.testing.assert_allclose(mesh.points[0], expected)


def test_right_handed_quad_keeps_its_counter_clockwise_front():
    stage = new_stage()
    define_quad(stage)
    mesh = sync(stage).mesh_by_path("/World/Quad")
    assert np.all(geometric_normals(mesh)[:, 2] > 0)


def test_left_handed_mesh_is_rewound_so_the_cross_product_is_its_front():
    stage = new_stage()
    define_quad(stage).CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    mesh = sync(stage).mesh_by_path("/World/Quad")
    # Left-handed: the counter-clockwise-from-+Z quad faces -Z.
    assert np.all(geometric_normals(mesh)[:, 2] < 0)


def test_mirroring_transform_keeps_the_front_facing_the_transformed_normal():
    stage = new_stage()
    xform = UsdGeom.Xform.Define(stage, "/World")
    xform.AddScaleOp().Set(Gf.Vec3f(1, 1, -1))  # mirror in Z
    define_quad(stage)
    mesh = sync(stage).mesh_by_path("/World/Quad")
    # The front normal +Z maps through the inverse transpose to -Z.
    assert np.all(geometric_normals(mesh)[:, 2] < 0)


def test_hole_faces_are_not_rendered_and_are_reported():
    stage = new_stage()
    define_two_quads(stage).CreateHoleIndicesAttr([1])
    diagnostics = Diagnostics()
    mesh = sync(stage, diagnostics=diagnostics).mesh_by_path("/World/Strip")
    np.testing.assert_array_equal(np.unique(mesh.face_of_triangle), [0])
    assert any("1 hole" in w.message for w in diagnostics.by_category("geometry"))


def test_degenerate_faces_are_counted_in_one_warning_per_mesh():
    stage = new_stage()
    points = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0)]
    define_mesh(stage, "/World/M", points, [2, 3, 3], [0, 1, 0, 1, 2, 0, 1, 3])
    diagnostics = Diagnostics()
    scene = sync(stage, diagnostics=diagnostics)
    messages = [w.message for w in diagnostics.by_category("geometry") if w.where == "/World/M"]
    assert any(m.startswith("1 faces with fewer than 3") for m in messages)
    assert any(m.startswith("1 zero-area") for m in messages)
    np.testing.assert_array_equal(scene.mesh_by_path("/World/M").face_of_triangle, [2])


def test_out_of_range_face_vertex_index_raises_naming_the_attribute():
    stage = new_stage()
    define_mesh(stage, "/World/M", SQUARE, [4], [0, 1, 2, 4])
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/World/M.faceVertexIndices"


def test_face_vertex_counts_that_do_not_sum_raise_naming_the_attribute():
    stage = new_stage()
    define_mesh(stage, "/World/M", SQUARE, [5], [0, 1, 2, 3])
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/World/M.faceVertexCounts"


def test_nan_point_raises_naming_the_points_attribute():
    stage = new_stage()
    define_mesh(stage, "/World/M", [(0, 0, 0), (1, 0, 0), (math.nan, 1, 0)], [3], [0, 1, 2])
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/World/M.points"


def test_concave_face_is_triangulated_inside_its_outline():
    stage = new_stage()
    l_shape = [(0, 0, 0), (2, 0, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0), (0, 2, 0)]
    define_mesh(stage, "/World/L", l_shape, [6], list(range(6)))
    mesh = sync(stage).mesh_by_path("/World/L")
    areas = 0.5 * geometric_normals(mesh)[:, 2]
    assert np.all(areas > 0)
    assert areas.sum() == pytest.approx(3.0)  # 2x2 square minus a 1x1 corner


def test_mesh_without_points_is_skipped_by_path():
    stage = new_stage()
    define_quad(stage)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Empty")
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    scene = sync(stage)
    assert [s.path for s in scene.skipped] == ["/World/Empty"]


# -- primvars ------------------------------------------------------------------


def add_primvar(mesh, name, type_name, interpolation, values, indices=None):
    primvar = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(name, type_name, interpolation)
    primvar.Set(values)
    if indices is not None:
        primvar.SetIndices(indices)
    return primvar


def test_constant_primvar_is_one_row_read_by_every_corner():
    stage = new_stage()
    mesh = define_quad(stage)
    add_primvar(mesh, "displayColor", Sdf.ValueTypeNames.Color3fArray, "constant", [(1, 0.5, 0)])
    primvar = sync(stage).mesh_by_path("/World/Quad").primvars["displayColor"]
    assert primvar.values.shape == (1, 3)
    np.testing.assert_allclose(corner_values(primvar), np.broadcast_to([1, 0.5, 0], (2, 3, 3)))


def test_uniform_primvar_is_read_per_authored_face():
    stage = new_stage()
    mesh = define_two_quads(stage)
    add_primvar(mesh, "faceId", Sdf.ValueTypeNames.FloatArray, "uniform", [10.0, 20.0])
    synced = sync(stage).mesh_by_path("/World/Strip")
    values = corner_values(synced.primvars["faceId"])[..., 0]
    expected = np.where(synced.face_of_triangle == 0, 10.0, 20.0)
    np.testing.assert_allclose(values, np.repeat(expected[:, None], 3, axis=1))


def test_vertex_primvar_is_read_per_point():
    stage = new_stage()
    mesh = define_quad(stage)
    heights = [0.0, 1.0, 2.0, 3.0]
    add_primvar(mesh, "height", Sdf.ValueTypeNames.FloatArray, "vertex", heights)
    synced = sync(stage).mesh_by_path("/World/Quad")
    np.testing.assert_allclose(
        corner_values(synced.primvars["height"])[..., 0], np.array(heights)[synced.triangles]
    )


def test_face_varying_primvar_is_read_per_face_vertex():
    stage = new_stage()
    mesh = define_two_quads(stage)
    indices = [0, 1, 2, 3, 1, 4, 5, 2]
    st = [(k, 10 + k) for k in range(8)]  # distinct per face-vertex, even on shared points
    add_primvar(mesh, "st", Sdf.ValueTypeNames.TexCoord2fArray, "faceVarying", st)
    synced = sync(stage).mesh_by_path("/World/Strip")
    counts = [4, 4]
    starts = np.cumsum(counts) - counts
    for t, face in enumerate(synced.face_of_triangle):
        face_points = indices[starts[face] : starts[face] + counts[face]]
        for k in range(3):
            face_vertex = starts[face] + face_points.index(synced.triangles[t, k])
            np.testing.assert_allclose(corner_values(synced.primvars["st"])[t, k], st[face_vertex])


def test_varying_primvar_is_read_per_point_like_vertex():
    stage = new_stage()
    mesh = define_quad(stage)
    weights = [0.5, 1.5, 2.5, 3.5]
    add_primvar(mesh, "weight", Sdf.ValueTypeNames.FloatArray, "varying", weights)
    synced = sync(stage).mesh_by_path("/World/Quad")
    primvar = synced.primvars["weight"]
    assert primvar.interpolation == "varying"
    np.testing.assert_allclose(corner_values(primvar)[..., 0], np.array(weights)[synced.triangles])


def test_indexed_face_varying_primvar_reads_through_its_indices():
    stage = new_stage()
    mesh = define_quad(stage)
    table = [(0, 0), (1, 0), (1, 1), (0, 1)]
    fv_indices = [3, 2, 1, 0]
    add_primvar(mesh, "st", Sdf.ValueTypeNames.TexCoord2fArray, "faceVarying", table, fv_indices)
    synced = sync(stage).mesh_by_path("/World/Quad")
    primvar = synced.primvars["st"]
    assert primvar.values.shape == (4, 2)  # the table stays unflattened
    quad_order = [0, 1, 2, 3]
    for t in range(synced.triangle_count):
        for k in range(3):
            face_vertex = quad_order.index(synced.triangles[t, k])
            np.testing.assert_allclose(corner_values(primvar)[t, k], table[fv_indices[face_vertex]])


def test_indexed_vertex_primvar_reads_through_its_indices():
    stage = new_stage()
    mesh = define_quad(stage)
    table = [0.25, 0.75]
    add_primvar(mesh, "mask", Sdf.ValueTypeNames.FloatArray, "vertex", table, [0, 1, 1, 0])
    synced = sync(stage).mesh_by_path("/World/Quad")
    expected = np.array(table)[np.array([0, 1, 1, 0])[synced.triangles]]
    np.testing.assert_allclose(corner_values(synced.primvars["mask"])[..., 0], expected)


def test_constant_primvar_is_inherited_from_an_ancestor():
    stage = new_stage()
    parent = UsdGeom.Xform.Define(stage, "/World")
    primvar = UsdGeom.PrimvarsAPI(parent).CreatePrimvar(
        "tint", Sdf.ValueTypeNames.Color3f, "constant"
    )
    primvar.Set(Gf.Vec3f(0.1, 0.2, 0.3))
    define_quad(stage)
    synced = sync(stage).mesh_by_path("/World/Quad")
    np.testing.assert_allclose(synced.primvars["tint"].values, [[0.1, 0.2, 0.3]], rtol=1e-6)


def test_primvar_keys_drop_the_namespace_and_keep_the_scalar_type_name():
    stage = new_stage()
    mesh = define_quad(stage)
    add_primvar(mesh, "st", Sdf.ValueTypeNames.TexCoord2fArray, "vertex", [(0, 0)] * 4)
    primvar = sync(stage).mesh_by_path("/World/Quad").primvars["st"]
    assert (primvar.name, primvar.type_name, primvar.values.dtype) == (
        "st",
        "texCoord2f",
        np.float32,
    )


def test_primvar_with_wrong_element_count_is_skipped_with_a_warning_naming_it():
    stage = new_stage()
    mesh = define_quad(stage)
    add_primvar(mesh, "height", Sdf.ValueTypeNames.FloatArray, "vertex", [1.0, 2.0])
    diagnostics = Diagnostics()
    synced = sync(stage, diagnostics=diagnostics).mesh_by_path("/World/Quad")
    assert "height" not in synced.primvars
    assert [w.where for w in diagnostics.by_category("primvar")] == ["/World/Quad.primvars:height"]


def test_nan_primvar_raises_naming_the_attribute():
    stage = new_stage()
    mesh = define_quad(stage)
    add_primvar(mesh, "height", Sdf.ValueTypeNames.FloatArray, "vertex", [0.0, math.inf, 0.0, 0.0])
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/World/Quad.primvars:height"


# -- normals -------------------------------------------------------------------


def test_authored_normals_go_to_world_space_with_the_inverse_transpose():
    stage = new_stage()
    xform = UsdGeom.Xform.Define(stage, "/World")
    scale = np.diag([2.0, 1.0, 1.0])
    xform.AddScaleOp().Set(Gf.Vec3f(2, 1, 1))
    mesh = define_quad(stage)
    authored = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    mesh.CreateNormalsAttr([Gf.Vec3f(*authored)] * 4)
    mesh.SetNormalsInterpolation("vertex")
    normals = sync(stage).mesh_by_path("/World/Quad").normals
    expected = authored @ np.linalg.inv(scale).T
    expected /= np.linalg.norm(expected)
    np.testing.assert_allclose(
        corner_values(normals).reshape(-1, 3), np.tile(expected, (6, 1)), rtol=1e-6
    )


def test_normals_survive_a_scale_that_flattens_the_mesh():
    stage = new_stage()
    UsdGeom.Xform.Define(stage, "/World").AddScaleOp().Set(Gf.Vec3f(1, 1, 0))
    mesh = define_quad(stage)
    mesh.CreateNormalsAttr([Gf.Vec3f(0, 0.6, 0.8)] * 4)
    mesh.SetNormalsInterpolation("vertex")
    normals = sync(stage).mesh_by_path("/World/Quad").normals
    # The limit of the inverse transpose of diag(1, 1, s) as s -> 0.
    np.testing.assert_allclose(normals.values, np.tile([0, 0, 1], (4, 1)), atol=1e-6)


def test_primvars_normals_take_precedence_over_the_normals_attribute():
    stage = new_stage()
    mesh = define_quad(stage)
    mesh.CreateNormalsAttr([Gf.Vec3f(1, 0, 0)] * 4)
    add_primvar(mesh, "normals", Sdf.ValueTypeNames.Normal3fArray, "constant", [(0, 1, 0)])
    normals = sync(stage).mesh_by_path("/World/Quad").normals
    assert normals.interpolation == "constant"
    np.testing.assert_allclose(normals.values, [[0, 1, 0]])


def test_face_varying_normals_keep_their_interpolation():
    stage = new_stage()
    mesh = define_quad(stage)
    authored = [(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 0, -1)]
    mesh.CreateNormalsAttr([Gf.Vec3f(*n) for n in authored])
    mesh.SetNormalsInterpolation("faceVarying")
    synced = sync(stage).mesh_by_path("/World/Quad")
    assert synced.normals.interpolation == "faceVarying"
    # Point k of the quad is face-vertex k, so corner values follow points.
    np.testing.assert_allclose(
        corner_values(synced.normals), np.array(authored, float)[synced.triangles]
    )


def test_normals_are_not_a_shading_primvar():
    stage = new_stage()
    mesh = define_quad(stage)
    add_primvar(mesh, "normals", Sdf.ValueTypeNames.Normal3fArray, "constant", [(0, 0, 1)])
    assert "normals" not in sync(stage).mesh_by_path("/World/Quad").primvars


def test_subdivision_surface_without_normals_gets_area_weighted_vertex_normals():
    stage = new_stage()
    # Two triangles of different areas and slopes sharing the edge (0,0,0)-(0,1,0).
    points = np.array([(0, 0, 0), (0, 1, 0), (1, 0, 1), (-2, 0, 0.5)], dtype=float)
    triangles = np.array([[0, 2, 1], [0, 1, 3]])
    define_mesh(
        stage, "/World/Tent", points, [3, 3], triangles.ravel().tolist(), scheme="catmullClark"
    )
    synced = sync(stage).mesh_by_path("/World/Tent")
    face = np.cross(
        points[triangles[:, 1]] - points[triangles[:, 0]],
        points[triangles[:, 2]] - points[triangles[:, 0]],
    )
    shared = face.sum(axis=0) / np.linalg.norm(face.sum(axis=0))
    assert synced.normals.interpolation == "vertex"
    np.testing.assert_allclose(synced.normals.values[0], shared, rtol=1e-6)
    np.testing.assert_allclose(synced.normals.values[1], shared, rtol=1e-6)


def test_polygonal_mesh_without_normals_is_faceted():
    stage = new_stage()
    define_quad(stage, scheme="none")
    assert sync(stage).mesh_by_path("/World/Quad").normals is None


def test_subdivision_surface_is_reported_once_as_an_approximation():
    stage = new_stage()
    define_quad(stage, "/World/A", scheme="catmullClark")
    define_quad(stage, "/World/B", scheme="loop")
    diagnostics = Diagnostics()
    sync(stage, diagnostics=diagnostics)
    assert sorted(w.where for w in diagnostics.by_category("approximation")) == [
        "/World/A",
        "/World/B",
    ]


# -- motion --------------------------------------------------------------------


def shutter(stage, open_, close):
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/Cam"))
    camera.CreateShutterOpenAttr(open_)
    camera.CreateShutterCloseAttr(close)


def test_motion_times_are_stratum_centres_over_the_shutter():
    stage = new_stage()
    define_quad(stage)
    shutter(stage, -0.25, 0.25)
    scene = sync(stage, frame=10, motion_samples=4)
    expected = [10 - 0.25 + (k + 0.5) / 4 * 0.5 for k in range(4)]
    assert scene.motion_times == pytest.approx(expected)


def test_single_motion_sample_is_the_frame():
    stage = new_stage()
    define_quad(stage)
    shutter(stage, -0.25, 0.25)
    assert sync(stage, frame=3).motion_times == (3.0,)


def test_closed_shutter_gives_the_frame_only():
    stage = new_stage()
    define_quad(stage)
    assert sync(stage, frame=3, motion_samples=4).motion_times == (3.0,)


def test_render_settings_disabling_motion_blur_give_the_frame_only():
    stage = new_stage()
    define_quad(stage)
    shutter(stage, 0, 0.5)
    UsdRender.Settings.Define(stage, "/Render/Settings").CreateDisableMotionBlurAttr(True)
    assert sync(stage, frame=1, motion_samples=3).motion_times == (1.0,)


def test_instantaneous_shutter_gives_the_frame_only():
    stage = new_stage()
    define_quad(stage)
    shutter(stage, 0, 0.5)
    UsdRender.Settings.Define(stage, "/Render/Settings").CreateInstantaneousShutterAttr(True)
    assert sync(stage, frame=1, motion_samples=3).motion_times == (1.0,)


def test_time_sampled_transform_gives_points_at_each_motion_time():
    stage = new_stage()
    xform = UsdGeom.Xform.Define(stage, "/World")
    translate = xform.AddTranslateOp()
    translate.Set(Gf.Vec3d(0, 0, 0), 0)
    translate.Set(Gf.Vec3d(2, 0, 0), 2)  # x(t) = t
    define_quad(stage)
    shutter(stage, 0, 2)
    scene = sync(stage, frame=0, motion_samples=2)
    mesh = scene.mesh_by_path("/World/Quad")
    assert mesh.points.shape == (2, 4, 3)
    for k, t in enumerate(scene.motion_times):
        np.testing.assert_allclose(mesh.points[k], np.array(SQUARE) + [t, 0, 0])


def test_time_sampled_points_deform_over_the_shutter():
    stage = new_stage()
    mesh = define_quad(stage)
    points = mesh.GetPointsAttr()
    points.Set([Gf.Vec3f(*p) for p in SQUARE], 0)
    points.Set([Gf.Vec3f(p[0], p[1], 4.0) for p in SQUARE], 1)  # z(t) = 4t
    shutter(stage, 0, 1)
    scene = sync(stage, frame=0, motion_samples=2)
    synced = scene.mesh_by_path("/World/Quad")
    np.testing.assert_allclose(
        synced.points[:, :, 2], [[4 * t] * 4 for t in scene.motion_times], rtol=1e-6
    )


def test_velocities_extrapolate_points_to_the_motion_times():
    stage = new_stage()
    mesh = define_quad(stage)
    mesh.GetPointsAttr().Set([Gf.Vec3f(*p) for p in SQUARE], 0)
    velocity = 48.0  # scene units per second
    mesh.CreateVelocitiesAttr().Set([Gf.Vec3f(velocity, 0, 0)] * 4, 0)
    shutter(stage, 0, 1)
    scene = sync(stage, frame=0, motion_samples=2)
    synced = scene.mesh_by_path("/World/Quad")
    seconds = np.array(scene.motion_times) / stage.GetTimeCodesPerSecond()
    np.testing.assert_allclose(synced.points[:, 0, 0], velocity * seconds, rtol=1e-6)


def test_static_mesh_stores_one_points_slice_when_the_camera_moves():
    stage = new_stage()
    define_quad(stage)
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/Cam"))
    op = camera.AddTranslateOp()
    op.Set(Gf.Vec3d(0, 0, 5), 0)
    op.Set(Gf.Vec3d(1, 0, 5), 1)
    shutter(stage, 0, 1)
    scene = sync(stage, frame=0, motion_samples=3)
    assert scene.mesh_by_path("/World/Quad").points.shape[0] == 1
    assert scene.camera.transforms.shape == (3, 4, 4)


def test_moving_mesh_has_time_varying_world_normals():
    stage = new_stage()
    xform = UsdGeom.Xform.Define(stage, "/World")
    rotate = xform.AddRotateXOp()
    rotate.Set(0.0, 0)
    rotate.Set(90.0, 1)
    mesh = define_quad(stage)
    mesh.CreateNormalsAttr([Gf.Vec3f(0, 0, 1)] * 4)
    mesh.SetNormalsInterpolation("vertex")
    shutter(stage, 0, 1)
    scene = sync(stage, frame=0, motion_samples=2)
    normals = scene.mesh_by_path("/World/Quad").normals
    assert normals.time_varying and normals.values.shape == (2, 4, 3)
    for k, t in enumerate(scene.motion_times):
        rotation = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(1, 0, 0), 90.0 * t))
        expected = np.array(rotation.TransformDir(Gf.Vec3d(0, 0, 1)))
        np.testing.assert_allclose(normals.values[k, 0], expected, atol=1e-6)


# -- implicit gprims -----------------------------------------------------------

IMPLICIT = {
    "Sphere": UsdGeom.Sphere,
    "Cube": UsdGeom.Cube,
    "Cylinder": UsdGeom.Cylinder,
    "Cone": UsdGeom.Cone,
    "Capsule": UsdGeom.Capsule,
    "Plane": UsdGeom.Plane,
    "Cylinder_1": UsdGeom.Cylinder_1,
    "Capsule_1": UsdGeom.Capsule_1,
}


def sync_implicit(kind, **attributes):
    stage = new_stage()
    prim = IMPLICIT[kind].Define(stage, "/World/Shape").GetPrim()
    for name, value in attributes.items():
        prim.GetAttribute(name).Set(value)
    return sync(stage).mesh_by_path("/World/Shape"), prim


@pytest.mark.parametrize("kind", sorted(IMPLICIT))
def test_implicit_gprim_becomes_a_mesh_with_outward_normals(kind):
    mesh, _prim = sync_implicit(kind)
    assert mesh.source_type == kind and mesh.triangle_count > 0
    corner_normal = corner_values(mesh.normals).mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", geometric_normals(mesh), corner_normal) > 0)


def test_sphere_points_lie_at_its_radius_with_radial_normals():
    mesh, _ = sync_implicit("Sphere", radius=2.5)
    radii = np.linalg.norm(mesh.points[0], axis=1)
    np.testing.assert_allclose(radii, 2.5)
    np.testing.assert_allclose(mesh.normals.values, mesh.points[0] / 2.5, atol=1e-6)


def test_sphere_is_tessellated_finely_enough_for_a_smooth_silhouette():
    mesh, _ = sync_implicit("Sphere")
    assert mesh.triangle_count >= 64 * 32


def test_cube_extent_is_its_size_with_one_normal_per_face():
    mesh, _ = sync_implicit("Cube", size=3.0)
    np.testing.assert_allclose(mesh.points[0].min(axis=0), [-1.5] * 3)
    np.testing.assert_allclose(mesh.points[0].max(axis=0), [1.5] * 3)
    # Hard edges: every normal is an axis direction.
    assert np.all(np.count_nonzero(np.abs(mesh.normals.values) > 1e-6, axis=1) == 1)


def test_cylinder_axis_and_size_are_honoured():
    mesh, _ = sync_implicit("Cylinder", axis="X", height=4.0, radius=0.5)
    points = mesh.points[0]
    np.testing.assert_allclose([points[:, 0].min(), points[:, 0].max()], [-2.0, 2.0])
    np.testing.assert_allclose(np.linalg.norm(points[:, 1:], axis=1).max(), 0.5)


def test_cylinder_caps_are_flat_with_axis_normals():
    mesh, _ = sync_implicit("Cylinder", axis="Z", height=2.0, radius=1.0)
    on_top = np.isclose(mesh.points[0][:, 2], 1.0)
    cap = on_top & np.isclose(mesh.normals.values[:, 2], 1.0)
    side = on_top & np.isclose(mesh.normals.values[:, 2], 0.0, atol=1e-6)
    assert cap.any() and side.any()  # the rim is split: a hard edge


def test_cone_apex_points_along_the_positive_axis():
    mesh, _ = sync_implicit("Cone", axis="Y", height=2.0, radius=1.5)
    points = mesh.points[0]
    apex = np.isclose(points[:, 1], 1.0)
    np.testing.assert_allclose(np.linalg.norm(points[apex][:, [0, 2]], axis=1), 0.0, atol=1e-12)
    base = np.isclose(points[:, 1], -1.0)
    np.testing.assert_allclose(np.linalg.norm(points[base][:, [0, 2]], axis=1).max(), 1.5)


def test_capsule_extent_is_its_height_plus_both_caps():
    mesh, _ = sync_implicit("Capsule", axis="Z", height=2.0, radius=0.5)
    z = mesh.points[0][:, 2]
    np.testing.assert_allclose([z.min(), z.max()], [-(1.0 + 0.5), 1.0 + 0.5])


def test_cylinder_1_has_its_two_radii():
    mesh, _ = sync_implicit("Cylinder_1", axis="Z", height=2.0, radiusBottom=1.0, radiusTop=0.25)
    points = mesh.points[0]
    radial = np.linalg.norm(points[:, :2], axis=1)
    np.testing.assert_allclose(radial[np.isclose(points[:, 2], -1.0)].max(), 1.0)
    np.testing.assert_allclose(radial[np.isclose(points[:, 2], 1.0)].max(), 0.25)


def test_capsule_1_caps_have_their_own_radii():
    mesh, _ = sync_implicit("Capsule_1", axis="Z", height=3.0, radiusBottom=1.0, radiusTop=0.5)
    z = mesh.points[0][:, 2]
    np.testing.assert_allclose([z.min(), z.max()], [-(1.5 + 1.0), 1.5 + 0.5])


def test_plane_spans_width_and_length_per_axis_and_faces_the_axis():
    mesh, _ = sync_implicit("Plane", axis="Y", width=4.0, length=6.0)
    points = mesh.points[0]
    np.testing.assert_allclose(points.min(axis=0), [-2.0, 0.0, -3.0])
    np.testing.assert_allclose(points.max(axis=0), [2.0, 0.0, 3.0])
    assert np.all(geometric_normals(mesh)[:, 1] > 0)


def test_plane_is_double_sided_by_default_unlike_other_gprims():
    plane, _ = sync_implicit("Plane")
    sphere, _ = sync_implicit("Sphere")
    assert (plane.double_sided, sphere.double_sided) == (True, False)


def test_implicit_gprim_has_a_generated_st_primvar():
    mesh, _ = sync_implicit("Sphere")
    st = mesh.primvars["st"]
    assert st.values.shape == (mesh.points.shape[1], 2)
    np.testing.assert_array_equal(st.corner_index, mesh.triangles)


def test_single_uniform_value_on_an_implicit_gprim_is_constant():
    stage = new_stage()
    sphere = UsdGeom.Sphere.Define(stage, "/World/Ball")
    sphere.CreateDisplayColorPrimvar("uniform").Set([(0.2, 0.4, 0.6)])
    primvar = sync(stage).mesh_by_path("/World/Ball").primvars["displayColor"]
    assert primvar.interpolation == "constant"
    np.testing.assert_allclose(primvar.values, [[0.2, 0.4, 0.6]], rtol=1e-6)


def test_negative_sphere_radius_raises_naming_the_attribute():
    stage = new_stage()
    UsdGeom.Sphere.Define(stage, "/World/Ball").CreateRadiusAttr(-1.0)
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/World/Ball.radius"


# -- instancing ----------------------------------------------------------------


def point_instancer(stage, positions, invisible_ids=None):
    instancer = UsdGeom.PointInstancer.Define(stage, "/World/PI")
    instancer.AddTranslateOp().Set(Gf.Vec3d(0, 0, 100))
    ball = UsdGeom.Xform.Define(stage, "/World/PI/Protos/Ball")
    ball.AddTranslateOp().Set(Gf.Vec3d(0, 1, 0))
    geom = define_quad(stage, "/World/PI/Protos/Ball/Geom")
    geom.AddTranslateOp().Set(Gf.Vec3d(0, 0, 2))
    instancer.CreatePrototypesRel().SetTargets([ball.GetPath()])
    instancer.CreateProtoIndicesAttr([0] * len(positions))
    instancer.CreatePositionsAttr([Gf.Vec3f(*p) for p in positions])
    if invisible_ids is not None:
        instancer.CreateInvisibleIdsAttr(invisible_ids)
    return instancer


def test_point_instancer_makes_one_mesh_per_instance_at_its_position():
    stage = new_stage()
    positions = [(10, 0, 0), (20, 0, 0), (30, 0, 0)]
    point_instancer(stage, positions)
    scene = sync(stage)
    for i, position in enumerate(positions):
        mesh = scene.mesh_by_path(f"/World/PI.instance[{i}]/Protos/Ball/Geom")
        # gprim (0,0,2) within the prototype, prototype root (0,1,0), the
        # instance position, then the instancer's own (0,0,100).
        offset = np.array([0, 0, 2]) + [0, 1, 0] + np.array(position) + [0, 0, 100]
        np.testing.assert_allclose(mesh.points[0], np.array(SQUARE) + offset)
        assert mesh.instance_of == "/World/PI/Protos/Ball/Geom"


def test_point_instancer_prototypes_do_not_render_by_themselves():
    stage = new_stage()
    point_instancer(stage, [(0, 0, 0)])
    paths = [m.path for m in sync(stage).meshes]
    assert paths == ["/World/PI.instance[0]/Protos/Ball/Geom"]


def test_invisible_ids_hide_their_instances():
    stage = new_stage()
    point_instancer(stage, [(0, 0, 0), (1, 0, 0), (2, 0, 0)], invisible_ids=[1])
    scene = sync(stage)
    assert [m.path for m in scene.meshes] == [
        "/World/PI.instance[0]/Protos/Ball/Geom",
        "/World/PI.instance[2]/Protos/Ball/Geom",
    ]
    assert scene.stats["point_instances_masked"] == 1


def test_per_instance_primvar_on_the_instancer_is_constant_on_each_instance():
    stage = new_stage()
    instancer = point_instancer(stage, [(0, 0, 0), (1, 0, 0)])
    colors = [(1, 0, 0), (0, 0, 1)]
    instancer.GetPrim().CreateAttribute("primvars:displayColor", Sdf.ValueTypeNames.Color3fArray)
    primvar = UsdGeom.PrimvarsAPI(instancer).GetPrimvar("displayColor")
    primvar.Set(colors)
    primvar.SetInterpolation("vertex")
    scene = sync(stage)
    for i, color in enumerate(colors):
        synced = scene.mesh_by_path(f"/World/PI.instance[{i}]/Protos/Ball/Geom")
        assert synced.primvars["displayColor"].interpolation == "constant"
        np.testing.assert_allclose(synced.primvars["displayColor"].values, [color])


def test_instanceable_prims_render_at_their_instance_proxy_paths():
    stage = new_stage()
    stage.CreateClassPrim("/Library")
    UsdGeom.Xform.Define(stage, "/Library/Asset")
    define_quad(stage, "/Library/Asset/Geom")
    for name, x in (("I1", 0.0), ("I2", 5.0)):
        instance = UsdGeom.Xform.Define(stage, f"/World/{name}")
        instance.AddTranslateOp().Set(Gf.Vec3d(x, 0, 0))
        instance.GetPrim().GetReferences().AddInternalReference("/Library/Asset")
        instance.GetPrim().SetInstanceable(True)
    scene = sync(stage)
    assert [m.path for m in scene.meshes] == ["/World/I1/Geom", "/World/I2/Geom"]
    prototype = stage.GetPrimAtPath("/World/I1").GetPrototype().GetPath()
    assert scene.meshes[0].instance_of == str(prototype.AppendChild("Geom"))
    np.testing.assert_allclose(scene.meshes[1].points[0], np.array(SQUARE) + [5, 0, 0])


# -- purpose, visibility, ids ---------------------------------------------------


def test_guide_and_proxy_purposes_are_filtered_and_counted():
    stage = new_stage()
    define_quad(stage, "/World/Render").CreatePurposeAttr(UsdGeom.Tokens.render)
    define_quad(stage, "/World/Guide").CreatePurposeAttr(UsdGeom.Tokens.guide)
    define_quad(stage, "/World/Proxy").CreatePurposeAttr(UsdGeom.Tokens.proxy)
    scene = sync(stage)
    assert [m.path for m in scene.meshes] == ["/World/Render"]
    assert scene.stats["gprims_skipped_by_purpose"] == 2
    assert scene.skipped == ()


def test_render_settings_included_purposes_are_honoured():
    stage = new_stage()
    define_quad(stage, "/World/Proxy").CreatePurposeAttr(UsdGeom.Tokens.proxy)
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateIncludedPurposesAttr(["default", "proxy"])
    assert [m.path for m in sync(stage).meshes] == ["/World/Proxy"]


def test_invisible_ancestor_hides_gprims_and_is_counted():
    stage = new_stage()
    UsdGeom.Xform.Define(stage, "/World/Hidden").MakeInvisible()
    define_quad(stage, "/World/Hidden/Quad")
    define_quad(stage, "/World/Shown")
    scene = sync(stage)
    assert [m.path for m in scene.meshes] == ["/World/Shown"]
    assert scene.stats["gprims_skipped_by_visibility"] == 1


def test_prim_ids_follow_traversal_order():
    stage = new_stage()
    for name in ("C", "A", "B"):
        define_quad(stage, f"/World/{name}")
    scene = sync(stage)
    traversal = [str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert [m.path for m in scene.meshes] == traversal
    assert [m.prim_id for m in scene.meshes] == list(range(1, len(traversal) + 1))
    assert scene.prim_id_count == len(traversal) + 1


@pytest.mark.parametrize("kind", ["BasisCurves", "Points", "NurbsPatch", "TetMesh", "Volume"])
def test_unsupported_gprims_are_skipped_once_by_path(kind):
    stage = new_stage()
    define_quad(stage)
    stage.DefinePrim("/World/Other", kind)
    scene = sync(stage)
    assert [(s.path, s.type_name) for s in scene.skipped] == [("/World/Other", kind)]


# -- materials -----------------------------------------------------------------


def test_mesh_without_a_binding_has_no_material():
    stage = new_stage()
    define_quad(stage)
    scene = sync(stage)
    assert scene.mesh_by_path("/World/Quad").material_path is None
    assert scene.materials == {}


def test_full_purpose_binding_is_used_by_default_and_preview_on_request():
    stage = new_stage()
    quad = define_quad(stage).GetPrim()
    full, _ = define_material(stage, "/Looks/Full")
    preview, _ = define_material(stage, "/Looks/Preview")
    bind(quad, full, UsdShade.Tokens.full)
    bind(quad, preview, UsdShade.Tokens.preview)
    assert sync(stage).mesh_by_path("/World/Quad").material_path == "/Looks/Full"
    assert (
        sync(stage, material_purpose="preview").mesh_by_path("/World/Quad").material_path
        == "/Looks/Preview"
    )


def test_all_purpose_binding_is_the_fallback_for_preview():
    stage = new_stage()
    quad = define_quad(stage).GetPrim()
    material, _ = define_material(stage, "/Looks/Any")
    bind(quad, material)
    assert (
        sync(stage, material_purpose="preview").mesh_by_path("/World/Quad").material_path
        == "/Looks/Any"
    )


def test_render_settings_material_binding_purposes_are_honoured():
    stage = new_stage()
    quad = define_quad(stage).GetPrim()
    full, _ = define_material(stage, "/Looks/Full")
    preview, _ = define_material(stage, "/Looks/Preview")
    bind(quad, full, UsdShade.Tokens.full)
    bind(quad, preview, UsdShade.Tokens.preview)
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateMaterialBindingPurposesAttr(["preview", "allPurpose"])
    assert sync(stage).mesh_by_path("/World/Quad").material_path == "/Looks/Preview"


def test_material_ids_count_from_one_in_binding_order():
    stage = new_stage()
    for name in ("A", "B"):
        material, _ = define_material(stage, f"/Looks/{name}")
        bind(define_quad(stage, f"/World/{name}").GetPrim(), material)
    scene = sync(stage)
    assert {p: m.material_id for p, m in scene.materials.items()} == {"/Looks/A": 1, "/Looks/B": 2}


def test_plain_input_value_has_its_own_attribute_as_param_path():
    stage = new_stage()
    material, surface = define_material(stage, "/Looks/Red", roughness=0.25)
    bind(define_quad(stage).GetPrim(), material)
    node = sync(stage).materials["/Looks/Red"].nodes["/Looks/Red/Surface"]
    roughness = node.inputs["roughness"]
    assert roughness.value == pytest.approx(0.25)
    assert roughness.param_path == "/Looks/Red/Surface.inputs:roughness"
    assert node.shader_id == "UsdPreviewSurface"


def test_interface_connection_resolves_to_the_interface_value_and_path():
    stage = new_stage()
    material, surface = define_material(stage, "/Looks/Red")
    knob = material.CreateInput("rough", Sdf.ValueTypeNames.Float)
    knob.Set(0.7)
    surface.GetInput("roughness").ConnectToSource(knob)
    bind(define_quad(stage).GetPrim(), material)
    roughness = sync(stage).materials["/Looks/Red"].nodes["/Looks/Red/Surface"].inputs["roughness"]
    assert roughness.connection is None
    assert roughness.value == pytest.approx(0.7)
    assert roughness.param_path == "/Looks/Red.inputs:rough"


def test_interface_input_without_a_value_leaves_the_default_but_names_the_knob():
    stage = new_stage()
    material, surface = define_material(stage, "/Looks/Red")
    knob = material.CreateInput("opacity", Sdf.ValueTypeNames.Float)
    surface.CreateInput("opacity", Sdf.ValueTypeNames.Float).ConnectToSource(knob)
    bind(define_quad(stage).GetPrim(), material)
    opacity = sync(stage).materials["/Looks/Red"].nodes["/Looks/Red/Surface"].inputs["opacity"]
    assert (opacity.value, opacity.connection, opacity.authored) == (None, None, False)
    assert opacity.param_path == "/Looks/Red.inputs:opacity"


def test_interface_chain_through_a_node_graph_resolves_to_the_material_input():
    stage = new_stage()
    material, _ = define_material(stage, "/Looks/M")
    knob = material.CreateInput("scale", Sdf.ValueTypeNames.Float4)
    knob.Set(Gf.Vec4f(2, 2, 2, 1))
    graph = UsdShade.NodeGraph.Define(stage, "/Looks/M/Graph")
    graph_in = graph.CreateInput("scale", Sdf.ValueTypeNames.Float4)
    graph_in.ConnectToSource(knob)
    texture = UsdShade.Shader.Define(stage, "/Looks/M/Graph/Tex")
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("scale", Sdf.ValueTypeNames.Float4).ConnectToSource(graph_in)
    graph_out = graph.CreateOutput("color", Sdf.ValueTypeNames.Float3)
    graph_out.ConnectToSource(texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3))
    surface = UsdShade.Shader(stage.GetPrimAtPath("/Looks/M/Surface"))
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(graph_out)
    bind(define_quad(stage).GetPrim(), material)
    nodes = sync(stage).materials["/Looks/M"].nodes
    diffuse = nodes["/Looks/M/Surface"].inputs["diffuseColor"]
    assert (diffuse.connection.node, diffuse.connection.output) == ("/Looks/M/Graph/Tex", "rgb")
    scale = nodes["/Looks/M/Graph/Tex"].inputs["scale"]
    assert scale.value == (2.0, 2.0, 2.0, 1.0)
    assert scale.param_path == "/Looks/M.inputs:scale"


def test_surface_terminal_names_the_surface_shader():
    stage = new_stage()
    material, _ = define_material(stage, "/Looks/M")
    bind(define_quad(stage).GetPrim(), material)
    surface = sync(stage).materials["/Looks/M"].surface
    assert (surface.node, surface.output) == ("/Looks/M/Surface", "surface")


def test_unauthored_unconnected_inputs_are_left_to_the_shader_default():
    stage = new_stage()
    material, surface = define_material(stage, "/Looks/M")
    surface.CreateInput("metallic", Sdf.ValueTypeNames.Float)  # declared, no value
    bind(define_quad(stage).GetPrim(), material)
    assert "metallic" not in sync(stage).materials["/Looks/M"].nodes["/Looks/M/Surface"].inputs


def texture_material(stage, file_value):
    material, surface = define_material(stage, "/Looks/T")
    texture = UsdShade.Shader.Define(stage, "/Looks/T/Tex")
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file_value))
    rgb = texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
    bind(define_quad(stage).GetPrim(), material)
    return material


def test_existing_texture_resolves_to_an_absolute_path(tmp_path):
    image = tmp_path / "wood.png"
    from PIL import Image
    Image.new("RGB", (1, 1)).save(image)  # readable: an unreadable texture syncs as ""
    stage = new_stage()
    texture_material(stage, str(image))
    file_input = sync(stage).materials["/Looks/T"].nodes["/Looks/T/Tex"].inputs["file"]
    assert file_input.value == str(image)


def test_missing_texture_becomes_empty_with_a_warning_naming_the_attribute():
    stage = new_stage()
    texture_material(stage, "./no_such_texture.png")
    diagnostics = Diagnostics()
    scene = sync(stage, diagnostics=diagnostics)
    assert scene.materials["/Looks/T"].nodes["/Looks/T/Tex"].inputs["file"].value == ""
    [warning] = diagnostics.by_category("missing-asset")
    assert warning.where == "/Looks/T/Tex.inputs:file"
    assert "no_such_texture.png" in warning.message


def test_udim_texture_is_unsupported_and_falls_back():
    stage = new_stage()
    texture_material(stage, "./wood.<UDIM>.png")
    diagnostics = Diagnostics()
    scene = sync(stage, diagnostics=diagnostics)
    assert scene.materials["/Looks/T"].nodes["/Looks/T/Tex"].inputs["file"].value == ""
    assert any("UDIM" in w.message for w in diagnostics.by_category("unsupported"))


def test_unsupported_shader_is_skipped_but_its_material_is_kept():
    stage = new_stage()
    material = UsdShade.Material.Define(stage, "/Looks/X")
    shader = UsdShade.Shader.Define(stage, "/Looks/X/Std")
    shader.CreateIdAttr("arnold:standard_surface")
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "out")
    bind(define_quad(stage).GetPrim(), material)
    scene = sync(stage)
    [skipped] = scene.skipped
    assert (skipped.path, skipped.type_name) == ("/Looks/X/Std", "Shader")
    assert "unsupported shader id" in skipped.reason
    assert scene.mesh_by_path("/World/Quad").material_path == "/Looks/X"


def test_a_materialx_node_we_cannot_lower_is_skipped_with_the_reason():
    stage = new_stage()
    material = UsdShade.Material.Define(stage, "/Looks/Hair")
    shader = UsdShade.Shader.Define(stage, "/Looks/Hair/Bsdf")
    shader.CreateIdAttr("ND_chiang_hair_bsdf")
    material.CreateSurfaceOutput("mtlx").ConnectToSource(shader.ConnectableAPI(), "out")
    bind(define_quad(stage).GetPrim(), material)
    [skipped] = sync(stage).skipped
    assert skipped.path == "/Looks/Hair/Bsdf"
    assert "ND_chiang_hair_bsdf" in skipped.reason and "hair" in skipped.reason


def test_material_bind_subsets_split_the_mesh_by_material():
    stage = new_stage()
    mesh = define_two_quads(stage)
    blue, _ = define_material(stage, "/Looks/Blue")
    red, _ = define_material(stage, "/Looks/Red")
    bind(mesh.GetPrim(), blue)
    subset = UsdShade.MaterialBindingAPI(mesh.GetPrim()).CreateMaterialBindSubset("redFaces", [1])
    bind(subset.GetPrim(), red)
    scene = sync(stage)
    rest = scene.mesh_by_path("/World/Strip")
    part = scene.mesh_by_path("/World/Strip/redFaces")
    assert (rest.material_path, part.material_path) == ("/Looks/Blue", "/Looks/Red")
    np.testing.assert_array_equal(np.unique(rest.face_of_triangle), [0])
    np.testing.assert_array_equal(np.unique(part.face_of_triangle), [1])


# -- lights --------------------------------------------------------------------

LIGHT_SCHEMAS = {
    "sphere": UsdLux.SphereLight,
    "rect": UsdLux.RectLight,
    "disk": UsdLux.DiskLight,
    "distant": UsdLux.DistantLight,
    "dome": UsdLux.DomeLight,
    "cylinder": UsdLux.CylinderLight,
}


def lit_stage(schema=UsdLux.SphereLight):
    stage = new_stage()
    define_quad(stage, "/World/A")
    define_quad(stage, "/World/B")
    light = schema.Define(stage, "/Lights/Key")
    return stage, light


@pytest.mark.parametrize("kind", LIGHT_TYPES)
def test_each_concrete_light_type_is_synced_with_its_type_name(kind):
    stage, _ = lit_stage(LIGHT_SCHEMAS[kind])
    [light] = sync(stage).lights
    assert (light.type, light.path, light.light_id) == (kind, "/Lights/Key", 1)


def test_dome_light_1_is_a_dome():
    stage, _ = lit_stage(UsdLux.DomeLight_1)
    assert sync(stage).lights[0].type == "dome"


def test_light_params_include_schema_fallbacks_with_their_attribute_paths():
    stage, light = lit_stage()
    [synced] = sync(stage).lights
    for attr in light.GetPrim().GetAttributes():
        if attr.GetName().startswith("inputs:") and attr.GetTypeName() != Sdf.ValueTypeNames.Asset:
            key = attr.GetName()[len("inputs:") :]
            assert synced.params[key] == pytest.approx(attr.Get())
            assert synced.param_paths[key] == str(attr.GetPath())


def test_shaping_and_shadow_api_inputs_are_included_when_applied():
    stage, light = lit_stage()
    UsdLux.ShapingAPI.Apply(light.GetPrim()).CreateShapingConeAngleAttr().Set(30.0)
    UsdLux.ShadowAPI.Apply(light.GetPrim())
    [synced] = sync(stage).lights
    assert synced.has_shaping and synced.has_shadow_api
    assert synced.params["shaping:cone:angle"] == pytest.approx(30.0)
    fallback = UsdLux.ShadowAPI(light.GetPrim()).GetShadowEnableAttr().Get()
    assert synced.params["shadow:enable"] == fallback
    assert synced.param_paths["shadow:color"] == "/Lights/Key.inputs:shadow:color"


def test_light_without_shaping_api_says_so():
    stage, _ = lit_stage()
    [synced] = sync(stage).lights
    assert (synced.has_shaping, synced.has_shadow_api) == (False, False)


@pytest.mark.parametrize(
    "schema,attribute",
    [
        (UsdLux.SphereLight, "treatAsPoint"),
        (UsdLux.CylinderLight, "treatAsLine"),
        (UsdLux.DomeLight_1, "poleAxis"),
    ],
)
def test_non_input_shape_attributes_travel_with_the_params(schema, attribute):
    stage, light = lit_stage(schema)
    [synced] = sync(stage).lights
    assert synced.params[attribute] == light.GetPrim().GetAttribute(attribute).Get()
    assert synced.param_paths[attribute] == f"/Lights/Key.{attribute}"


def test_dome_light_1_scene_pole_axis_is_the_stage_up_axis():
    stage = new_stage(up_axis="Z")
    define_quad(stage)
    UsdLux.DomeLight_1.Define(stage, "/Lights/Sky")
    UsdLux.DomeLight.Define(stage, "/Lights/OldSky")
    scene = sync(stage)
    assert scene.light_by_path("/Lights/Sky").dome_pole_axis == "Z"
    assert scene.light_by_path("/Lights/OldSky").dome_pole_axis == "Y"


def test_light_transform_is_light_to_world_at_the_frame():
    stage, light = lit_stage()
    light.AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
    light.AddRotateYOp().Set(30.0)
    [synced] = sync(stage).lights
    expected = to_numpy(light.ComputeLocalToWorldTransform(Usd.TimeCode(0)))
    np.testing.assert_allclose(synced.transform, expected)
    np.testing.assert_allclose(synced.transform[3, :3], [1, 2, 3])


def test_light_link_collection_excludes_a_prim():
    stage, light = lit_stage()
    UsdLux.LightAPI(light).GetLightLinkCollectionAPI().GetExcludesRel().AddTarget("/World/B")
    scene = sync(stage)
    ids = {m.path: m.prim_id for m in scene.meshes}
    link = scene.lights[0].light_link
    assert link.shape == (scene.prim_id_count,)
    assert (link[0], link[ids["/World/A"]], link[ids["/World/B"]]) == (False, True, False)
    assert scene.lights[0].shadow_link[ids["/World/B"]]


def test_light_link_without_root_includes_only_its_includes():
    stage, light = lit_stage()
    collection = UsdLux.LightAPI(light).GetLightLinkCollectionAPI()
    collection.CreateIncludeRootAttr(False)
    collection.GetIncludesRel().AddTarget("/World/A")
    scene = sync(stage)
    ids = {m.path: m.prim_id for m in scene.meshes}
    link = scene.lights[0].light_link
    assert (link[ids["/World/A"]], link[ids["/World/B"]]) == (True, False)


def test_shadow_link_collection_is_resolved_separately():
    stage, light = lit_stage()
    UsdLux.LightAPI(light).GetShadowLinkCollectionAPI().GetExcludesRel().AddTarget("/World/A")
    scene = sync(stage)
    ids = {m.path: m.prim_id for m in scene.meshes}
    light_out = scene.lights[0]
    assert (light_out.shadow_link[ids["/World/A"]], light_out.light_link[ids["/World/A"]]) == (
        False,
        True,
    )


def test_point_instances_link_through_their_prototype_gprim():
    stage = new_stage()
    point_instancer(stage, [(0, 0, 0), (1, 0, 0)])
    light = UsdLux.SphereLight.Define(stage, "/Lights/Key")
    UsdLux.LightAPI(light).GetLightLinkCollectionAPI().GetExcludesRel().AddTarget(
        "/World/PI/Protos/Ball"
    )
    scene = sync(stage)
    assert not scene.lights[0].light_link[1:].any()


def test_nan_light_input_raises_naming_the_attribute():
    stage, light = lit_stage()
    light.CreateIntensityAttr(math.nan)
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/Lights/Key.inputs:intensity"


def test_negative_light_radius_raises_naming_the_attribute():
    stage, light = lit_stage()
    light.CreateRadiusAttr(-0.5)
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/Lights/Key.inputs:radius"


def test_cone_softness_outside_zero_to_one_is_clamped_with_a_warning():
    stage, light = lit_stage()
    UsdLux.ShapingAPI.Apply(light.GetPrim()).CreateShapingConeSoftnessAttr().Set(1.5)
    diagnostics = Diagnostics()
    [synced] = sync(stage, diagnostics=diagnostics).lights
    assert synced.params["shaping:cone:softness"] == 1.0
    assert [w.where for w in diagnostics.by_category("light")] == [
        "/Lights/Key.inputs:shaping:cone:softness"
    ]


def test_negative_focus_is_treated_as_zero_with_a_warning():
    stage, light = lit_stage()
    UsdLux.ShapingAPI.Apply(light.GetPrim()).CreateShapingFocusAttr().Set(-2.0)
    diagnostics = Diagnostics()
    [synced] = sync(stage, diagnostics=diagnostics).lights
    assert synced.params["shaping:focus"] == 0.0
    assert len(diagnostics.by_category("light")) == 1


def test_distant_light_angle_is_clamped_below_360_degrees():
    stage, light = lit_stage(UsdLux.DistantLight)
    light.CreateAngleAttr(400.0)
    diagnostics = Diagnostics()
    [synced] = sync(stage, diagnostics=diagnostics).lights
    assert 0.0 <= synced.params["angle"] < 360.0
    assert len(diagnostics.by_category("light")) == 1


def test_connected_light_input_warns_and_uses_the_authored_value():
    stage, light = lit_stage()
    light.CreateColorAttr(Gf.Vec3f(1, 0, 0))
    texture = UsdShade.Shader.Define(stage, "/Lights/Key/Tex")
    texture.CreateIdAttr("UsdUVTexture")
    rgb = texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    UsdShade.Input(light.GetColorAttr()).ConnectToSource(rgb)
    diagnostics = Diagnostics()
    [synced] = sync(stage, diagnostics=diagnostics).lights
    assert synced.params["color"] == (1.0, 0.0, 0.0)
    [warning] = diagnostics.by_category("light")
    assert "connected light inputs are not supported" in warning.message


def test_invisible_light_is_skipped_and_counted():
    stage, light = lit_stage()
    light.MakeInvisible()
    scene = sync(stage)
    assert scene.lights == ()
    assert scene.stats["lights_skipped_by_visibility"] == 1


@pytest.mark.parametrize(
    "kind", ["PortalLight", "PluginLight", "GeometryLight", "PluginLightFilter", "LightFilter"]
)
def test_unsupported_light_prims_are_skipped_by_path(kind):
    stage = new_stage()
    define_quad(stage)
    stage.DefinePrim("/Lights/Other", kind)
    scene = sync(stage)
    assert [(s.path, s.type_name) for s in scene.skipped] == [("/Lights/Other", kind)]


def test_mesh_light_geometry_renders_but_the_emission_is_reported():
    stage = new_stage()
    quad = define_quad(stage)
    UsdLux.MeshLightAPI.Apply(quad.GetPrim())
    scene = sync(stage)
    assert [m.path for m in scene.meshes] == ["/World/Quad"]
    [skipped] = scene.skipped
    assert skipped.path == "/World/Quad" and "MeshLightAPI" in skipped.reason


def test_volume_light_is_reported_once_with_both_reasons():
    stage = new_stage()
    define_quad(stage)
    volume = stage.DefinePrim("/World/Smoke", "Volume")
    UsdLux.VolumeLightAPI.Apply(volume)
    [skipped] = sync(stage).skipped
    assert "VolumeLightAPI" in skipped.reason and "Volume gprims" in skipped.reason


def test_missing_dome_texture_is_empty_with_a_warning_naming_the_input():
    stage = new_stage()
    define_quad(stage)
    UsdLux.DomeLight.Define(stage, "/Lights/Sky").CreateTextureFileAttr("./no_sky.exr")
    diagnostics = Diagnostics()
    [light] = sync(stage, diagnostics=diagnostics).lights
    assert light.params["texture:file"] == ""
    [warning] = diagnostics.by_category("missing-asset")
    assert warning.where == "/Lights/Sky.inputs:texture:file"


def test_unauthored_asset_input_is_an_empty_path_without_a_warning():
    stage = new_stage()
    define_quad(stage)
    UsdLux.DomeLight.Define(stage, "/Lights/Sky")
    diagnostics = Diagnostics()
    [light] = sync(stage, diagnostics=diagnostics).lights
    assert light.params["texture:file"] == ""
    assert diagnostics.by_category("missing-asset") == []


# -- camera and render settings ---------------------------------------------------


def test_stage_without_a_camera_raises_naming_the_stage_file(tmp_path):
    root = write(
        tmp_path / "shot.usda", "#usda 1.0\n" + CAMERA_AND_QUAD.replace('def Camera "Cam" {}', "")
    )
    with pytest.raises(InputError) as error:
        sync_stage(str(root))
    assert error.value.where == str(root)
    assert "--camera" in error.value.message


def test_camera_path_that_is_not_a_camera_raises_naming_it():
    stage = new_stage()
    define_quad(stage)
    with pytest.raises(InputError) as error:
        sync(stage, camera_path="/World/Quad")
    assert error.value.where == "/World/Quad"


def test_render_settings_camera_is_preferred_over_the_first_camera():
    stage = new_stage()
    define_quad(stage)
    UsdGeom.Camera.Define(stage, "/Shot")
    UsdRender.Settings.Define(stage, "/Render/Settings").CreateCameraRel().SetTargets(["/Shot"])
    assert sync(stage).camera.path == "/Shot"


def test_camera_argument_wins_over_everything():
    stage = new_stage()
    define_quad(stage)
    UsdGeom.Camera.Define(stage, "/Other")
    assert sync(stage, camera_path="/Other").camera.path == "/Other"


def test_default_resolution_without_render_settings():
    stage = new_stage()
    define_quad(stage)
    assert sync(stage).render_settings.resolution == (640, 360)


def test_render_settings_resolution_and_its_override():
    stage = new_stage()
    define_quad(stage)
    UsdRender.Settings.Define(stage, "/Render/Settings").CreateResolutionAttr(Gf.Vec2i(320, 200))
    assert sync(stage).render_settings.resolution == (320, 200)
    assert sync(stage, resolution=(64, 32)).render_settings.resolution == (64, 32)


def conformed(policy, resolution, pixel_aspect=1.0):
    stage = new_stage()
    define_quad(stage)
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/Cam"))
    camera.CreateHorizontalApertureAttr(36.0)
    camera.CreateVerticalApertureAttr(24.0)
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateResolutionAttr(Gf.Vec2i(*resolution))
    settings.CreateAspectRatioConformPolicyAttr(policy)
    settings.CreatePixelAspectRatioAttr(pixel_aspect)
    diagnostics = Diagnostics()
    scene = sync(stage, diagnostics=diagnostics)
    return (scene.camera.horizontal_aperture, scene.camera.vertical_aperture), diagnostics


def test_expand_aperture_grows_the_short_side_to_the_image_aspect():
    # 36x24 (3:2) into a square image: the vertical side grows to 36.
    (h, v), _ = conformed("expandAperture", (100, 100))
    assert (h, v) == pytest.approx((36.0, 36.0 / 1.0))
    # ... into a 2:1 image: the horizontal side grows to 24 * 2.
    (h, v), _ = conformed("expandAperture", (200, 100))
    assert (h, v) == pytest.approx((24.0 * 2.0, 24.0))


def test_crop_aperture_shrinks_the_long_side_to_the_image_aspect():
    (h, v), _ = conformed("cropAperture", (100, 100))
    assert (h, v) == pytest.approx((24.0, 24.0))


def test_adjust_aperture_width_and_height_change_only_that_side():
    width_only, _ = conformed("adjustApertureWidth", (100, 100))
    height_only, _ = conformed("adjustApertureHeight", (100, 100))
    assert width_only == pytest.approx((24.0 * 1.0, 24.0))
    assert height_only == pytest.approx((36.0, 36.0 / 1.0))


def test_pixel_aspect_ratio_widens_the_image_aspect():
    (h, v), _ = conformed("expandAperture", (100, 100), pixel_aspect=2.0)
    assert (h, v) == pytest.approx((24.0 * 2.0, 24.0))


def test_adjust_pixel_aspect_ratio_is_treated_as_expand_aperture_with_a_warning():
    apertures, diagnostics = conformed("adjustPixelAspectRatio", (100, 100))
    expanded, _ = conformed("expandAperture", (100, 100))
    assert apertures == pytest.approx(expanded)
    assert len(diagnostics.by_category("approximation")) == 1


def test_camera_exposure_scale_is_two_to_the_exposure():
    stage = new_stage()
    define_quad(stage)
    UsdGeom.Camera(stage.GetPrimAtPath("/Cam")).CreateExposureAttr(2.0)
    assert sync(stage).camera.exposure_scale == pytest.approx(2.0**2)


def test_camera_lens_and_shutter_fields_are_copied():
    stage = new_stage()
    define_quad(stage)
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/Cam"))
    camera.CreateFocalLengthAttr(35.0)
    camera.CreateClippingRangeAttr(Gf.Vec2f(0.5, 500.0))
    camera.CreateFStopAttr(2.8)
    camera.CreateFocusDistanceAttr(12.0)
    camera.CreateHorizontalApertureOffsetAttr(1.5)
    shutter(stage, -0.25, 0.25)
    synced = sync(stage).camera
    assert synced.focal_length == pytest.approx(35.0)
    assert synced.clipping == pytest.approx((0.5, 500.0))
    assert (synced.f_stop, synced.focus_distance) == pytest.approx((2.8, 12.0))
    assert synced.horizontal_aperture_offset == pytest.approx(1.5)
    assert (synced.shutter_open, synced.shutter_close) == (-0.25, 0.25)
    assert synced.projection == "perspective"


def test_negative_focal_length_raises_naming_the_attribute():
    stage = new_stage()
    define_quad(stage)
    UsdGeom.Camera(stage.GetPrimAtPath("/Cam")).CreateFocalLengthAttr(-10.0)
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/Cam.focalLength"


def test_zero_aperture_raises_naming_the_attribute():
    stage = new_stage()
    define_quad(stage)
    UsdGeom.Camera(stage.GetPrimAtPath("/Cam")).CreateVerticalApertureAttr(0.0)
    with pytest.raises(InputError) as error:
        sync(stage)
    assert error.value.where == "/Cam.verticalAperture"


# -- report --------------------------------------------------------------------


def reported_stage():
    stage, _ = lit_stage(UsdLux.RectLight)
    stage.DefinePrim("/World/Hair", "BasisCurves")
    stage.DefinePrim("/World/Dust", "Points")
    return sync(stage)


def test_scene_report_is_json_serialisable_and_counts_the_scene():
    scene = reported_stage()
    report = json.loads(json.dumps(scene_report(scene)))
    assert report["counts"]["meshes"] == len(scene.meshes)
    assert report["counts"]["triangles"] == sum(m.triangle_count for m in scene.meshes)
    assert report["lights_by_type"]["rect"] == 1
    assert report["camera"]["path"] == "/Cam"
    assert {s["path"] for s in report["skipped"]} == {"/World/Hair", "/World/Dust"}


def test_formatted_report_lists_every_skipped_prim_by_path():
    text = format_scene_report(scene_report(reported_stage()))
    assert "/World/Hair" in text and "/World/Dust" in text


def test_scene_arrays_are_read_only():
    stage = new_stage()
    define_quad(stage, scheme="catmullClark")
    mesh = sync(stage).mesh_by_path("/World/Quad")
    for array in (mesh.points, mesh.triangles, mesh.face_of_triangle, mesh.normals.values):
        with pytest.raises(ValueError):
            array[...] = 0
