"""Shading samples (docs/architecture.md section 3.4): hits grouped by prim, smooth
region and shading cell, each group shaded once at its representative hit."""
from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, UsdGeom, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.camera_rays import project_to_film
from lightspeed.bake.shading_samples import reference_bucket, smooth_region_labels
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    preview_material

VIEW = 4.0


def two_quad_mesh(stage, path, st_right_offset=(0.0, 0.0), normals=None):
    """Two unit quads side by side sharing the edge x = 0, with face-varying
    st; the right quad's st is shifted by ``st_right_offset`` (a seam when
    non-zero).  ``normals``: optional face-varying normals per face."""
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr([(-1, -0.5, 0), (0, -0.5, 0), (0, 0.5, 0), (-1, 0.5, 0),
                           (1, -0.5, 0), (1, 0.5, 0)])
    mesh.CreateFaceVertexCountsAttr([4, 4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 5, 2])
    mesh.CreateSubdivisionSchemeAttr("none")
    dx, dy = st_right_offset
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                 UsdGeom.Tokens.faceVarying)
    st.Set([(0, 0), (0.5, 0), (0.5, 1), (0, 1),
            (0.5 + dx, dy), (1 + dx, dy), (1 + dx, 1 + dy), (0.5 + dx, 1 + dy)])
    if normals is not None:
        mesh.CreateNormalsAttr([normals[0]] * 4 + [normals[1]] * 4)
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
    return mesh


def synced_mesh(tmp_path, build, name="regions.usda"):
    stage = new_stage(tmp_path / name)
    add_top_camera(stage, VIEW, (8, 8))
    build(stage)
    stage.GetRootLayer().Save()
    return sync_stage(str(tmp_path / name)).meshes[0]


# ------------------------------------------------------------ smooth regions

def test_matching_face_varying_uvs_make_one_smooth_region(tmp_path):
    mesh = synced_mesh(tmp_path, lambda s: two_quad_mesh(s, "/World/M"))
    assert len(np.unique(smooth_region_labels(mesh))) == 1


def test_a_uv_seam_splits_the_mesh_into_two_smooth_regions(tmp_path):
    mesh = synced_mesh(tmp_path, lambda s: two_quad_mesh(s, "/World/M", st_right_offset=(0.3, 0)))
    labels = smooth_region_labels(mesh)
    left, right = labels[mesh.face_of_triangle == 0], labels[mesh.face_of_triangle == 1]
    assert len(np.unique(left)) == 1 and len(np.unique(right)) == 1
    assert left[0] != right[0]


def test_a_crease_in_the_authored_normals_splits_smooth_regions(tmp_path):
    mesh = synced_mesh(tmp_path, lambda s: two_quad_mesh(
        s, "/World/M", normals=[(0, 0, 1), (0.6, 0, 0.8)]))
    assert len(np.unique(smooth_region_labels(mesh))) == 2


def test_a_faceted_cube_has_one_region_per_face(tmp_path):
    def build(stage):
        cube = UsdGeom.Cube.Define(stage, "/World/Cube")
        cube.CreateSizeAttr(1.0)
    mesh = synced_mesh(tmp_path, build)
    labels = smooth_region_labels(mesh)
    assert len(np.unique(labels)) == 6
    # The two triangles of each face are one region.
    for face in np.unique(mesh.face_of_triangle):
        assert len(np.unique(labels[mesh.face_of_triangle == face])) == 1


def test_a_smooth_sphere_is_one_region(tmp_path):
    mesh = synced_mesh(tmp_path, lambda s: UsdGeom.Sphere.Define(s, "/World/Ball"))
    assert len(np.unique(smooth_region_labels(mesh))) == 1


# ------------------------------------------------------------------ grouping

def plane_shot(tmp_path, name="plane.usda", resolution=(16, 16), build=None, motion_samples=1):
    stage = new_stage(tmp_path / name)
    add_top_camera(stage, VIEW, resolution)
    if build is None:
        add_quad(stage, "/World/Ground", 3.0, material=lambert_material(stage, "/World/Looks/G"),
                 st_scale=1.0)
    else:
        build(stage)
    add_light(stage, "distant", "/World/Sun", intensity=1.0)
    stage.GetRootLayer().Save()
    return sync_stage(str(tmp_path / name), motion_samples=motion_samples)


def test_at_one_sample_spacing_every_hit_is_its_own_shading_sample(tmp_path):
    scene = plane_shot(tmp_path)
    _, context = bake_shot(scene, BakeSettings(samples=4, shading_rate=0.25))
    grouped = context.shading_samples
    assert grouped.per_sample
    assert grouped.surface_count == context.hits.count
    np.testing.assert_array_equal(np.sort(grouped.of_hit), np.arange(context.hits.count))
    np.testing.assert_array_equal(grouped.representative[grouped.of_hit],
                                  np.arange(context.hits.count))


def test_a_cell_of_r_pixels_groups_the_hits_in_it_around_the_hit_nearest_its_centre(tmp_path):
    rate, samples = 2.0, 4
    scene = plane_shot(tmp_path)
    _, context = bake_shot(scene, BakeSettings(samples=samples, shading_rate=rate))
    hits, grouped = context.hits, context.shading_samples
    # Orthographic and static: a hit's cell is its film position's.
    film = hits.samples.film[hits.sample]
    cell = np.floor(film / rate).astype(np.int64)
    for g in range(grouped.surface_count):
        members = np.flatnonzero(grouped.of_hit == g)
        assert len(np.unique(cell[members], axis=0)) == 1
        centre = (cell[members[0]] + 0.5) * rate
        distance = np.sum((film[members] - centre) ** 2, axis=1)
        assert distance[members == grouped.representative[g]][0] == distance.min()
    # Every 2x2-pixel cell of the 16x16 image holds one plane sample.
    assert grouped.surface_count == (16 // 2) ** 2
    assert np.bincount(grouped.of_hit).tolist() == [(rate * samples) ** 2] * grouped.surface_count


def test_a_shading_sample_never_straddles_a_uv_seam(tmp_path):
    def build(stage):
        two_quad_mesh(stage, "/World/M", st_right_offset=(0.3, 0.0))
        UsdShade.MaterialBindingAPI.Apply(stage.GetPrimAtPath("/World/M")).Bind(
            lambert_material(stage, "/World/Looks/G"))
    # Cells of 4 pixels straddle x = 0 (the seam) in the middle of the image.
    scene = plane_shot(tmp_path, build=build, resolution=(6, 4))
    _, context = bake_shot(scene, BakeSettings(samples=2, shading_rate=3.0))
    hits, grouped = context.hits, context.shading_samples
    face = scene.meshes[0].face_of_triangle[hits.triangle]
    for g in range(grouped.surface_count):
        assert len(np.unique(face[grouped.of_hit == g])) == 1
    assert len(np.unique(face)) == 2


def test_the_front_and_back_of_a_transparent_sphere_are_separate_shading_samples(tmp_path):
    def build(stage):
        glass = preview_material(stage, "/World/Looks/Glass", diffuseColor=(0.5, 0.5, 0.5),
                                 opacity=0.4)
        ball = UsdGeom.Sphere.Define(stage, "/World/Ball")
        ball.CreateRadiusAttr(1.5)
        ball.CreateDoubleSidedAttr(True)  # its inside is seen through its front
        UsdShade.MaterialBindingAPI.Apply(ball.GetPrim()).Bind(glass)
    scene = plane_shot(tmp_path, build=build)
    _, context = bake_shot(scene, BakeSettings(samples=2, shading_rate=4.0))
    hits, grouped = context.hits, context.shading_samples
    assert hits.layer.max() == 1
    back = np.flatnonzero(hits.layer == 1)
    front = np.searchsorted(hits.sample, hits.sample[back])  # layer 0 of the same sample
    assert np.all(grouped.of_hit[front] != grouped.of_hit[back])
    # Yet each side is shared by many hits.
    assert grouped.surface_count < hits.count / 8


def test_a_moving_surface_shares_its_shading_across_the_shutter(tmp_path):
    def build(stage):
        glow = preview_material(stage, "/World/Looks/Glow", diffuseColor=(0, 0, 0),
                                emissiveColor=(1, 1, 1))
        square = add_quad(stage, "/World/Square", 0.5, z=0.5, material=glow)
        op = UsdGeom.Xformable(square).AddTranslateOp()
        op.Set(Gf.Vec3d(-0.5, 0, 0), 0.75)
        op.Set(Gf.Vec3d(0.5, 0, 0), 1.25)
        cam = UsdGeom.Camera.Get(stage, "/World/Camera")
        cam.CreateShutterOpenAttr(-0.25)
        cam.CreateShutterCloseAttr(0.25)
    scene = plane_shot(tmp_path, build=build, motion_samples=9)
    _, context = bake_shot(scene, BakeSettings(samples=4, shading_rate=1.0))
    hits, grouped = context.hits, context.shading_samples
    assert scene.meshes[0].moving
    bucket = hits.samples.time_bucket[hits.sample]
    times_per_sample = [len(np.unique(bucket[grouped.of_hit == g]))
                        for g in range(grouped.surface_count)]
    assert max(times_per_sample) > 1
    # Cells are measured where the surface is at the frame (the shutter's middle).
    frame = reference_bucket(scene)
    assert scene.motion_times[frame] == scene.frame
    corners = context.shading.tracer.vertices(0, hits.triangle, np.full(hits.count, frame))
    b = np.stack([1 - hits.u - hits.v, hits.u, hits.v], axis=1)[..., None]
    film, _ = project_to_film(scene.camera, np.sum(corners * b, axis=1), frame, 16, 16,
                              context.shading.tracer.origin)
    cell = np.floor(film).astype(np.int64)
    for g in range(grouped.surface_count):
        assert len(np.unique(cell[grouped.of_hit == g], axis=0)) == 1


def test_each_materials_shading_samples_are_one_contiguous_range_of_ids(tmp_path):
    def build(stage):
        add_quad(stage, "/World/A", 1.0, center=(-1.0, 0.0),
                 material=lambert_material(stage, "/World/Looks/A", (1, 0, 0)))
        add_quad(stage, "/World/B", 1.0, center=(1.0, 0.0),
                 material=lambert_material(stage, "/World/Looks/B", (0, 1, 0)))
    scene = plane_shot(tmp_path, build=build)
    bake, _ = bake_shot(scene, BakeSettings(samples=2, shading_rate=1.0))
    surface_blocks = [b for b in bake.dfb.blocks if not b.material.startswith("<")]
    assert {b.material for b in surface_blocks} == {"/World/Looks/A", "/World/Looks/B"}
    covered = np.concatenate([b.samples for b in bake.dfb.blocks])
    np.testing.assert_array_equal(np.sort(covered), np.arange(bake.dfb.sample_count))
    for block in bake.dfb.blocks:
        np.testing.assert_array_equal(block.samples,
                                      np.arange(block.samples[0], block.samples[0] + block.rows))
