"""MaterialX materials end to end: stages whose looks are MaterialX networks
(standard_surface and open_pbr_surface node graphs, a texture, a fractal
noise, an ``ifgreater`` driven by an editable input, one material from a
referenced ``.mtlx`` document) render, bake and preview with no fallback,
and keep the preview == reference chain of docs/architecture.md section 5.

Oracles: the bake resolved on the CPU against the reference render over the
same visibility samples (shadows off, shading rate = sample spacing: equal
to float32 rounding, as `test_bake_oracle.py` proves for UsdPreviewSurface);
the GPU preview's final level against the CPU resolve of the same bake
(`test_preview_graph.py`'s bound); an edit that flips the ``ifgreater``
against the reference render of the stage edited in USD.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.cpu_resolve import resolve_images, shade_full
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.cli import main
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.specializer import specialize
from lightspeed.specialize.usdshade_frontend import lower_material

from materialx_scenes import materialx_shot
from test_usd_wg_stages_sync import ASSETS

S = 2
SWITCH = "/World/Looks/Marble.inputs:tint_switch"
FALLBACK_CODES = {"unsupported-material", "unsupported-shader", "composition",
                  "unsupported-input"}
# What a fallback or a failed composition says in a command's warnings.
FALLBACK_WORDS = ("not supported", "falls back", "fallback", "default grey", "file format")
# float32 GPU arithmetic against numpy's float32 (test_preview_graph.py).
ATOL = 2e-5


def fallback_warnings(diagnostics: Diagnostics) -> list:
    return [w for w in diagnostics.warnings if w.category in FALLBACK_CODES]


@pytest.fixture(scope="module")
def shot_path(tmp_path_factory):
    return materialx_shot(tmp_path_factory.mktemp("materialx"))


@pytest.fixture(scope="module")
def synced(shot_path):
    diagnostics = Diagnostics()
    scene = sync_stage(str(shot_path), diagnostics=diagnostics, motion_samples=S * S)
    return scene, diagnostics


@pytest.fixture(scope="module")
def baked(synced):
    scene, _ = synced
    return bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S, editable=(SWITCH,)))


def test_every_material_is_lowered_from_its_materialx_network(synced):
    scene, diagnostics = synced
    assert fallback_warnings(diagnostics) == []
    ids = {path: {n.shader_id for n in m.nodes.values()} for path, m in scene.materials.items()}
    assert "ND_standard_surface_surfaceshader" in ids["/World/Looks/Floor"]
    assert "ND_open_pbr_surface_surfaceshader" in ids["/World/Looks/Marble"]
    # The referenced .mtlx document composed where usdMtlx would put it.
    assert "ND_standard_surface_surfaceshader" in ids["/World/Looks/Mtlx/Materials/Gold"]
    for material in scene.materials.values():
        programs = lower_material(material, diagnostics)
        assert programs.path == material.path and programs.surface.has_light_loop()
    assert fallback_warnings(diagnostics) == []


def test_the_bake_resolves_to_the_reference_render(synced, baked):
    scene, _ = synced
    bake, context = baked
    reference = render_reference(scene, ReferenceSettings(samples=S, shadows=False))
    images = resolve_images(bake, shade_full(context), [light.path for light in scene.lights])
    scale = np.abs(reference.beauty).max()
    assert scale > 0.05  # the shot is lit
    np.testing.assert_allclose(images["beauty"], reference.beauty, rtol=1e-4, atol=1e-5 * scale)


def test_the_preview_equals_the_reference_and_an_edit_flips_the_branch(shot_path, synced,
                                                                        baked, tmp_path):
    scene, _ = synced
    bake, _ = baked
    reference = render_reference(scene, ReferenceSettings(samples=S, shadows=False))
    with PreviewSession(scene, bake, shadows=False) as session:
        before = session.render_level("final").copy()
        np.testing.assert_allclose(before, reference.beauty, atol=ATOL + 1e-4 *
                                   np.abs(reference.beauty).max())
        assert session.set(SWITCH, 0.0) == "material"
        after = session.render_level("final").copy()
    # The same edit made in USD, rendered from scratch.
    shutil.copytree(shot_path.parent, tmp_path / "edited")
    edited_path = tmp_path / "edited" / shot_path.name
    edited = Usd.Stage.Open(str(edited_path))
    edited.GetAttributeAtPath(SWITCH).Set(0.0)
    edited.GetRootLayer().Save()
    edited_scene = sync_stage(str(edited_path), motion_samples=S * S)
    expected = render_reference(edited_scene, ReferenceSettings(samples=S, shadows=False))
    np.testing.assert_allclose(after, expected.beauty,
                               atol=ATOL + 1e-4 * np.abs(expected.beauty).max())
    # The ball turned from red-tinted to blue-tinted.
    ball = np.abs(after - before)[..., :3].sum(axis=-1) > 1e-3
    assert ball.any()
    assert before[ball][:, 0].sum() > before[ball][:, 2].sum()
    assert after[ball][:, 2].sum() > after[ball][:, 0].sum()


def test_an_editable_input_driving_ifgreater_makes_a_dynamic_branch(synced):
    scene, diagnostics = synced
    programs = lower_material(scene.materials["/World/Looks/Marble"], diagnostics)
    fixed = specialize(programs.surface).stats
    editable = specialize(programs.surface, (SWITCH,)).stats
    assert fixed.conditionals >= 1  # the ifgreater, lowered as an If
    assert editable.dynamic_conditionals > fixed.dynamic_conditionals
    assert editable.conditionals_specialized > fixed.conditionals_specialized


def test_fractal3d_octaves_are_a_bounded_loop(synced):
    scene, diagnostics = synced
    programs = lower_material(scene.materials["/World/Looks/Marble"], diagnostics)
    assert specialize(programs.surface).stats.loops >= 1


def test_an_unknown_node_falls_back_to_the_universal_output_with_one_warning(tmp_path):
    path = materialx_shot(tmp_path, with_document=False)
    stage = Usd.Stage.Open(str(path))
    unknown = UsdShade.Shader.Define(stage, "/World/Looks/Floor/Mystery")
    unknown.CreateIdAttr("ND_mystery_color3")
    unknown.CreateOutput("out", Sdf.ValueTypeNames.Color3f)
    floor = UsdShade.Shader.Get(stage, "/World/Looks/Floor/Surface")
    floor.GetInput("base_color").ConnectToSource(unknown.ConnectableAPI(), "out")
    universal = UsdShade.Shader.Define(stage, "/World/Looks/Floor/Preview")
    universal.CreateIdAttr("UsdPreviewSurface")
    universal.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((0.1, 0.6, 0.2))
    material = UsdShade.Material.Get(stage, "/World/Looks/Floor")
    material.CreateSurfaceOutput().ConnectToSource(universal.ConnectableAPI(), "surface")
    stage.GetRootLayer().Save()
    diagnostics = Diagnostics()
    scene = sync_stage(str(path), diagnostics=diagnostics)
    programs = lower_material(scene.materials["/World/Looks/Floor"], diagnostics)
    named = [w for w in diagnostics.warnings if "ND_mystery_color3" in w.message
             and w.where == "/World/Looks/Floor/Mystery"]
    assert len(named) == 1
    # It renders the UsdPreviewSurface: its diffuse colour is a parameter.
    assert any(p.path.endswith("Preview.inputs:diffuseColor")
               for p in programs.surface.params.values())


def test_render_bake_and_preview_commands_report_no_fallback(capsys, shot_path, tmp_path):
    for args in (["render", str(shot_path), "--samples", "1", "--out", str(tmp_path / "r.exr")],
                 ["bake", str(shot_path), "--samples", "1", "--edit", SWITCH],
                 ["preview", str(shot_path), "--samples", "1", "--edit", SWITCH,
                  "--set", f"{SWITCH}=0", "--out", str(tmp_path / "p.exr")],
                 ["specialize", str(shot_path), "--edit", SWITCH,
                  "--out", str(tmp_path / "glsl")]):
        code = main([*args, "--json"])
        report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert code == 0, (args[0], report)
        warnings = [w for w in report.get("warnings", [])
                    if any(word in w for word in FALLBACK_WORDS)]
        assert warnings == [], (args[0], warnings)
    marble = next(m for m in report["materials"] if m["material"] == "/World/Looks/Marble")
    assert marble["dynamic_conditionals"] >= 1 and marble["loops"] >= 1


# ---------------------------------------------------------------- foreign content

USD_WG = ASSETS / "test_assets" / "TextureCoordinateTest"


def render_usd_wg(name: str):
    from pxr import UsdLux

    from test_usd_wg_stages_sync import SESSION_CAMERA, add_session_camera

    stage = Usd.Stage.Open(str(USD_WG / name))
    add_session_camera(stage)
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        UsdLux.DomeLight.Define(stage, "/__SessionDome").CreateIntensityAttr(1.0)
    diagnostics = Diagnostics()
    scene = sync_stage(stage, camera_path=SESSION_CAMERA, resolution=(64, 48),
                       diagnostics=diagnostics)
    result = render_reference(scene, ReferenceSettings(samples=2, light_samples=4,
                                                       shadows=False), diagnostics)
    return scene, result, diagnostics


def test_the_usd_wg_materialx_texture_coordinate_test_maps_like_its_preview_surface_twin():
    """Foreign content: the USD Working Group's TextureCoordinateTest ships
    the same four textured quads twice - UsdPreviewSurface materials, and
    standard_surface materials in a referenced .mtlx document.  The MaterialX
    version composes, lowers with no fallback, and each quad shows the same
    texture layout: its image correlates with the preview-surface twin's
    (whose texture is scaled per channel by a colour) on that colour's
    dominant channel."""
    if not (USD_WG / "TextureCoordinateTestMaterialX.usda").is_file():
        pytest.skip("usd-wg assets are not beside this checkout")
    twin_scene, twin, _ = render_usd_wg("TextureCoordinateTest.usda")
    scene, result, diagnostics = render_usd_wg("TextureCoordinateTestMaterialX.usda")
    assert fallback_warnings(diagnostics) == []
    assert all(n.shader_id.startswith("ND_") for m in scene.materials.values()
               for n in m.nodes.values())
    textured = [mesh for mesh in scene.meshes
                if any(n.shader_id == "ND_image_color3"
                       for n in scene.materials[mesh.material_path].nodes.values())]
    assert len(textured) == 4
    twins = {mesh.path: mesh.prim_id for mesh in twin_scene.meshes}
    for mesh in textured:
        assert twins[mesh.path] == mesh.prim_id  # the same geometry, in the same order
        seen = result.prim_id == mesh.prim_id
        assert seen.sum() > 100
        ours = result.beauty[seen][:, :3].mean(axis=1)
        theirs = twin.beauty[seen][:, :3]
        channel = int(np.argmax(theirs.mean(axis=0)))
        assert np.corrcoef(ours, theirs[:, channel])[0, 1] > 0.98, mesh.path


def test_an_image_in_acescg_is_decoded_by_materialx_s_own_colour_transform(tmp_path):
    """A file colour space with no decoding of ours goes through MaterialX's
    cmlib transform to lin_rec709 after the lookup, as MaterialX's colour
    management does: the ACEScg (AP1) to Rec.709 primaries matrix - for
    image and for hextiledimage alike."""
    import dataclasses

    from PIL import Image

    from lightspeed.specialize import ir
    from lightspeed.specialize.interpreter import run_program
    from lightspeed.specialize.ir_builder import ProgramBuilder
    from lightspeed.specialize.materialx_frontend import MaterialGeometry, lower_node
    from lightspeed.specialize.materialx_library import node_definition
    from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

    file = tmp_path / "flat.png"
    Image.fromarray(np.full((4, 4, 3), (200, 100, 50), np.uint8)).save(file)

    def decoded(space: str, nodedef: str = "ND_image_color3"):
        b = ProgramBuilder("image", "surface")
        diagnostics = Diagnostics()
        out = lower_node(MaterialGeometry(b, diagnostics), node_definition(nodedef),
                         {"texcoord": ir.Const((0.5, 0.5), ir.FLOAT2)},
                         {"file": str(file), "file.colorspace": space})["out"]
        b.output("Ci", out)
        program = dataclasses.replace(b.build(), kind="dynamic")
        assert diagnostics.warnings == []
        return run_program(program, ShadingPoints(1, {}, ShadingServices()))["Ci"][0]

    raw = decoded("lin_rec709")
    np.testing.assert_allclose(raw, np.array([200, 100, 50]) / 255.0, rtol=1e-6)
    # AP1 -> linear Rec.709 (the ACES CSC matrix, D60 -> D65 Bradford).
    ap1_to_rec709 = np.array([[1.70505, -0.62179, -0.08326],
                              [-0.13026, 1.14080, -0.01055],
                              [-0.02400, -0.12897, 1.15297]])
    np.testing.assert_allclose(decoded("acescg"), ap1_to_rec709 @ raw, rtol=2e-4, atol=1e-5)
    # Hex tiling blends copies of a flat texture into itself: the same decoding.
    np.testing.assert_allclose(decoded("acescg", "ND_hextiledimage_color3"),
                               ap1_to_rec709 @ raw, rtol=2e-4, atol=1e-5)


def test_an_input_the_definition_does_not_have_is_named_and_ignored(tmp_path):
    path = materialx_shot(tmp_path, with_document=False)
    stage = Usd.Stage.Open(str(path))
    surface = UsdShade.Shader.Get(stage, "/World/Looks/Floor/Surface")
    surface.CreateInput("base_colour", Sdf.ValueTypeNames.Color3f).Set((1.0, 0.0, 0.0))
    stage.GetRootLayer().Save()
    diagnostics = Diagnostics()
    scene = sync_stage(str(path), diagnostics=diagnostics)
    lower_material(scene.materials["/World/Looks/Floor"], diagnostics)
    [warning] = diagnostics.by_category("unknown-input")
    assert warning.where == "/World/Looks/Floor/Surface.inputs:base_colour"
    assert "ND_standard_surface_surfaceshader" in warning.message


def test_the_materialx_demo_gives_every_look_a_network_that_lowers(tmp_path):
    """The measurement stage of the README: every demo look as standard_surface
    or open_pbr_surface on the mtlx context, lowered with no fallback."""
    from lightspeed.demo_stage import build_demo_stage
    from lightspeed.materialx_demo import OPEN_PBR_MATERIALS, write_materialx_demo

    build_demo_stage(tmp_path)
    diagnostics = Diagnostics()
    scene = sync_stage(str(write_materialx_demo(tmp_path)), diagnostics=diagnostics)
    looks = {path: m for path, m in scene.materials.items() if path.startswith("/World/Looks/")}
    assert len(looks) == 10
    for path, material in looks.items():
        surface = material.nodes[material.surface.node].shader_id
        expected = "open_pbr" if path.rsplit("/", 1)[-1] in OPEN_PBR_MATERIALS else "standard"
        assert surface.startswith(f"ND_{expected}_surface"), (path, surface)
        assert material.fallback_surface is not None  # the UsdPreviewSurface stays
        lower_material(material, diagnostics)
    assert fallback_warnings(diagnostics) == []


def test_object_space_positions_transform_to_world_space_by_the_prims_matrix(tmp_path):
    """transformpoint(position("object"), object -> world) is position("world"):
    the sync gives MaterialX-bound gprims their object-to-world matrix (a
    constant primvar, USD's row-vector convention) beside the two positions."""
    import dataclasses

    from pxr import Gf, UsdGeom

    from lightspeed.specialize import ir
    from lightspeed.specialize.interpreter import run_program
    from lightspeed.specialize.ir_builder import ProgramBuilder
    from lightspeed.specialize.materialx_frontend import (OBJECT_POSITION_PRIMVAR,
                                                          OBJECT_TO_WORLD_PRIMVAR,
                                                          WORLD_POSITION_PRIMVAR,
                                                          MaterialGeometry, lower_node)
    from lightspeed.specialize.materialx_library import node_definition
    from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

    from literal_primvars import LiteralPrimvars

    path = materialx_shot(tmp_path, with_document=False)
    stage = Usd.Stage.Open(str(path))
    ball = UsdGeom.Xformable(stage.GetPrimAtPath("/World/MarbleBall"))
    ball.AddRotateXYZOp(opSuffix="tilt").Set(Gf.Vec3f(30.0, 10.0, 50.0))
    ball.AddScaleOp().Set(Gf.Vec3f(1.5, 0.7, 1.2))
    stage.GetRootLayer().Save()
    scene = sync_stage(str(path))
    mesh = scene.mesh_by_path("/World/MarbleBall")
    expected = np.asarray(ball.ComputeLocalToWorldTransform(Usd.TimeCode(1)), np.float32)
    matrix = mesh.primvars[OBJECT_TO_WORLD_PRIMVAR].values.reshape(4, 4)
    np.testing.assert_allclose(matrix, expected, rtol=1e-6, atol=1e-6)

    b = ProgramBuilder("spaces", "surface")
    ctx = MaterialGeometry(b, Diagnostics())
    to_world = lower_node(ctx, node_definition("ND_transformpoint_vector3"),
                          {"in": ctx.position("object")},
                          {"fromspace": "object", "tospace": "world"})["out"]
    b.output("Ci", ir.call("to_color", to_world - ctx.position("world")))
    program = dataclasses.replace(b.build(), kind="dynamic")
    rows = mesh.triangles[:, 0]
    primvars = LiteralPrimvars(**{
        OBJECT_POSITION_PRIMVAR: mesh.primvars[OBJECT_POSITION_PRIMVAR].values[rows],
        WORLD_POSITION_PRIMVAR: mesh.primvars[WORLD_POSITION_PRIMVAR].values[rows],
        OBJECT_TO_WORLD_PRIMVAR: np.repeat(matrix.reshape(1, 16), len(rows), axis=0)})
    world = mesh.primvars[WORLD_POSITION_PRIMVAR].values[rows]
    points = ShadingPoints(len(rows), {"P": world}, ShadingServices(), primvars)  # fallbacks
    difference = run_program(program, points)["Ci"]
    assert np.abs(mesh.primvars[WORLD_POSITION_PRIMVAR].values).max() > 0.5
    np.testing.assert_allclose(difference, 0.0, atol=2e-6)


def test_the_scene_report_sees_materialx_textures_and_opacity(tmp_path):
    """What the bake reports a scene requires reads MaterialX networks too: the
    floor's image is a texture, and a standard_surface's opacity below 1
    makes its mesh transparent while the opaque looks stay opaque."""
    from lightspeed.bake.scene_requirements import may_be_transparent
    from lightspeed.delegate.scene_report import texture_files

    path = materialx_shot(tmp_path, with_document=False)
    stage = Usd.Stage.Open(str(path))
    floor = UsdShade.Shader.Get(stage, "/World/Looks/Floor/Surface")
    stage.GetRootLayer().Save()
    scene = sync_stage(str(path))
    assert [Path(t["file"]).name for t in texture_files(scene)] == ["checker.png"]
    for mesh in scene.meshes:
        assert not may_be_transparent(mesh, scene.materials[mesh.material_path]), mesh.path
    floor.CreateInput("opacity", Sdf.ValueTypeNames.Color3f).Set((0.5, 0.5, 0.5))
    stage.GetRootLayer().Save()
    scene = sync_stage(str(path))
    ground = scene.mesh_by_path("/World/Floor")
    assert may_be_transparent(ground, scene.materials[ground.material_path])


def test_the_object_space_normal_of_a_moved_sphere_is_its_object_space_radius(tmp_path):
    """An independent oracle for normal("object"): on a UsdGeom.Sphere centred
    at its origin the object-space normal is the object-space position made
    unit, however the prim is rotated and scaled in the world."""
    import dataclasses

    from pxr import Gf, UsdGeom

    from lightspeed.specialize import ir
    from lightspeed.specialize.interpreter import run_program
    from lightspeed.specialize.ir_builder import ProgramBuilder, normalize
    from lightspeed.specialize.materialx_frontend import (OBJECT_POSITION_PRIMVAR,
                                                          OBJECT_TO_WORLD_PRIMVAR,
                                                          MaterialGeometry)
    from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

    from literal_primvars import LiteralPrimvars

    path = materialx_shot(tmp_path, with_document=False)
    stage = Usd.Stage.Open(str(path))
    ball = UsdGeom.Xformable(stage.GetPrimAtPath("/World/MarbleBall"))
    ball.AddScaleOp().Set(Gf.Vec3f(1.6, 0.6, 1.1))  # non-uniform: normals are not positions
    stage.GetRootLayer().Save()
    mesh = sync_stage(str(path)).mesh_by_path("/World/MarbleBall")
    corner_normals = mesh.normals.values[mesh.normals.corner_index[:, 0]]
    rows = mesh.triangles[:, 0]
    b = ProgramBuilder("normals", "surface")
    ctx = MaterialGeometry(b, Diagnostics())
    b.output("Ci", ir.call("to_color", ctx.normal("object")
                           - normalize(ir.call("to_vector", ctx.position("object")))))
    program = dataclasses.replace(b.build(), kind="dynamic")
    matrix = mesh.primvars[OBJECT_TO_WORLD_PRIMVAR].values.reshape(1, 16)
    primvars = LiteralPrimvars(**{
        OBJECT_POSITION_PRIMVAR: mesh.primvars[OBJECT_POSITION_PRIMVAR].values[rows],
        OBJECT_TO_WORLD_PRIMVAR: np.repeat(matrix, len(rows), axis=0)})
    points = ShadingPoints(len(rows), {"N": corner_normals, "P": mesh.points[0][rows]},
                           ShadingServices(), primvars)
    np.testing.assert_allclose(run_program(program, points)["Ci"], 0.0, atol=1e-5)
