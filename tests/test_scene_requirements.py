"""A bake models only what its scene requires (paper ch. 3-4 and 6, docs/architecture.md 3.6).

`scene_requirements` sets what the scene uses beside what the bake
generated for each feature.  A shot with none of motion blur, transparency,
textures or shadows - one opaque, untextured ground seen from above, lit by a
sphere light with ``shadow:enable = false`` - must generate none of their
data or code; the same shot with one feature turned on must show that
feature's data and code, so the detectors are seen to find what is there.

Expected values come from the stages' construction: a quad is two
triangles, a ray through a pane reaches the opaque ground behind it (two
layers), B motion samples are B traced times, a loaded texture costs what
`load_texture` says.  What the shadowless shot keeps - its shadow geometry,
for a light switched to cast shadows in the preview without a re-bake - is
checked to be reported as kept for light edits, not hidden.
"""
from __future__ import annotations

import copy
import re
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image
from pxr import Gf, Sdf, UsdGeom

from lightspeed.bake.bake_assets import bake_layer_path, read_bake, write_bake
from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.input_hashes import scene_input_hashes
from lightspeed.bake.scene_requirements import (FEATURES, RECORD_KEY,
                                                format_scene_requirements, scene_requirements)
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.textures import load_texture

from bake_scenes import textured_material
from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    preview_material

VIEW = 4.0  # scene units across the view
RESOLUTION = (16, 16)
S = 2  # S x S visibility samples per pixel, and S x S motion samples when moving
KEY = "/World/Key"
GROUND, PANE, MOVER = "/World/Ground", "/World/Pane", "/World/Mover"
PANE_OPACITY = 0.5
# Samplers every light shader binds whatever the scene: the shading-sample
# list, deep-framebuffer channel textures, the light-link mask, the shadow map.
PLUMBING = re.compile(r"u_sample_list|u_ch_[fi]\d+|u_light_link|u_shadow_map")
SAMPLER = re.compile(r"^\s*uniform\s+\w*sampler\w*\s+(\w+)\s*;", re.M)


def bake_of(directory, *, texture=False, pane=False, moving=False, shadows=False,
            material=True, display_opacity=None):
    """Bake a ground larger than the view (no background is seen) under a
    sphere light, with the features asked for turned on."""
    stage = new_stage(directory / "shot.usda")
    camera = add_top_camera(stage, VIEW, RESOLUTION)
    if texture:
        file = directory / "checker.png"
        checker = (np.indices((4, 4)).sum(axis=0) % 2 * 200 + 30).astype(np.uint8)
        Image.fromarray(checker).convert("RGB").save(file)
        look = textured_material(stage, "/World/Looks/Ground", file)
    else:
        look = lambert_material(stage, "/World/Looks/Ground") if material else None
    ground = add_quad(stage, GROUND, VIEW, material=look, st_scale=1.0 if texture else None)
    if display_opacity is not None:
        UsdGeom.PrimvarsAPI(ground).CreatePrimvar(
            "displayOpacity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.constant).Set(
            [display_opacity])
    if pane:
        glass = preview_material(stage, "/World/Looks/Pane", diffuseColor=(0.8, 0.2, 0.2),
                                 opacity=PANE_OPACITY)
        add_quad(stage, PANE, 0.6, z=1.0, material=glass)
    if moving:
        camera.CreateShutterOpenAttr(-0.25)
        camera.CreateShutterCloseAttr(0.25)
        mover = add_quad(stage, MOVER, 0.4, z=1.0, material=lambert_material(
            stage, "/World/Looks/Mover"))
        op = mover.AddTranslateOp()
        op.Set(Gf.Vec3d(-0.5, 0.0, 0.0), 0.75)  # the frame is 1; the shutter 0.75..1.25
        op.Set(Gf.Vec3d(0.5, 0.0, 0.0), 1.25)
    add_light(stage, "sphere", KEY, translate=(0.0, 0.0, 3.0), intensity=5.0, radius=0.3,
              shadow__enable=shadows)
    stage.GetRootLayer().Save()
    scene = sync_stage(str(directory / "shot.usda"), motion_samples=S * S if moving else 1)
    bake, _ = bake_shot(scene, BakeSettings(samples=S, light_samples=1))
    return scene, bake


def samplers_of(bake) -> set[str]:
    return {name for shaders in bake.shaders.values() for source in shaders.glsl.values()
            for name in SAMPLER.findall(source)}


def light_shader_count(bake) -> int:
    return sum(1 for shaders in bake.shaders.values() for v in shaders.glsl if v != "ambient")


@pytest.fixture(scope="module")
def bare(tmp_path_factory):
    return bake_of(tmp_path_factory.mktemp("bare"))


def test_a_shot_using_no_feature_generates_none_of_their_data_or_code(bare):
    scene, bake = bare
    report = scene_requirements(bake)
    assert report["features"] == {name: False for name in FEATURES}
    assert report["generated_without_need"] == []
    # One material, one light that casts no shadows, nothing behind the ground.
    assert report["graph_nodes"] == {"shade": 1, "resolve": 1, "display": 1}
    assert list(bake.light_variants.values()) == [[KEY]]
    data = report["data"]
    assert data["motion_samples"] == 1 and data["moving_meshes"] == 0
    assert data["hit_layers_max"] == 1  # opaque: every hit list ends at its first hit
    assert data["non_opaque_triangles"] == data["translucent_triangles"] == 0
    assert np.all(bake.shadow_geometry.opacity == 1.0)
    assert data["materials_evaluating_opacity"] == 0
    assert data["textures_read"] == data["texture_bytes"] == data["texture_lookups"] == 0
    assert data["shadow_map_nodes"] == data["dome_visibility_rows"] == 0
    assert data["background_samples"] == data["background_nodes"] == 0
    # No texture and no translucency sampler in any shader: only the plumbing.
    assert {s for s in samplers_of(bake) if not PLUMBING.fullmatch(s)} == set()
    assert not any("u_shadow_trans" in source for shaders in bake.shaders.values()
                   for source in shaders.glsl.values())


def test_the_shadowless_shot_keeps_its_shadow_geometry_for_light_edits_and_says_so(bare):
    """Lights change without a re-bake: a light switched to cast shadows
    (or added) in the preview needs the casters, so the quad's two
    triangles stay - reported, with the disabled lookup, as kept."""
    scene, bake = bare
    report = scene_requirements(bake)
    assert report["data"]["shadow_triangles"] == sum(m.triangle_count for m in scene.meshes) == 2
    kept = report["kept_for_light_edits"]
    assert any(item.startswith("shadow geometry, 2 triangles") for item in kept)
    assert any("shadow lookup in 1 light shaders" in item for item in kept)


def with_lights(scene, **params):
    return replace(scene, lights=tuple(replace(light, params={**light.params, **params})
                                       for light in scene.lights))


def pretend_unused(bake, feature):
    """The bake as if its scene did not use ``feature``: the data stays, so
    the report must call it generated without need."""
    bake = copy.copy(bake)
    bake.stats = copy.deepcopy(bake.stats)
    record = bake.stats[RECORD_KEY]
    record["features"][feature] = False
    record["details"][feature] = []
    if feature == "shadows":
        record["details"]["shadow_maps"] = []
    return bake


def check_textures(scene, bake, report, directory):
    data = report["data"]
    assert data["textures_read"] == 1
    assert data["texture_bytes"] == load_texture(str(directory / "checker.png"), "auto").nbytes
    assert data["texture_lookups"] >= 1
    assert "textures" in report["materials"]["/World/Looks/Ground"]["uses"]


def check_transparency(scene, bake, report, directory):
    data = report["data"]
    assert data["hit_layers_max"] == 2  # the pane, then the opaque ground behind it
    assert data["translucent_triangles"] == 2  # the pane's quad
    pane = scene.mesh_by_path(PANE).prim_id
    np.testing.assert_allclose(
        bake.shadow_geometry.opacity[bake.shadow_geometry.prim_id == pane], PANE_OPACITY)
    assert data["materials_evaluating_opacity"] == 1
    # The translucency maps are read where the shadow lookup is: the
    # preview's visibility pass (graph/shadow_maps.py), its translucent
    # variant for this shot; the light shaders (two materials, one light)
    # only read each sample's visibility.
    assert data["translucent_shadow_lookup"] and light_shader_count(bake) == 2
    assert not {"u_shadow_trans", "u_shadow_trans_depth"} & samplers_of(bake)
    from lightspeed.delegate.preview_session import PreviewSession

    with PreviewSession(scene, bake, shadows=True) as session:
        assert session.graph.visibility_node.translucent
        assert "u_shadow_trans" in session.graph.visibility_node.program_spec().samplers


def check_motion_blur(scene, bake, report, directory):
    data = report["data"]
    assert data["motion_samples"] == len(scene.motion_times) == S * S
    assert data["moving_meshes"] == 1
    assert report["features"]["motion_blur"]


def check_shadows(scene, bake, report, directory):
    data = report["data"]
    assert [n["light"] for n in bake.graph["nodes"] if n["kind"] == "shadow_map"] == [KEY]
    assert data["shadow_map_nodes"] == 1
    assert data["shadow_lookup_shaders"] == light_shader_count(bake) == 1
    assert not any(item.startswith("shadow geometry") for item in report["kept_for_light_edits"])


FEATURE_SHOTS = {
    "textures": ({"texture": True}, check_textures),
    "transparency": ({"pane": True}, check_transparency),
    "motion_blur": ({"moving": True}, check_motion_blur),
    "shadows": ({"shadows": True}, check_shadows),
}


@pytest.mark.parametrize("feature", list(FEATURE_SHOTS))
def test_a_feature_turned_on_shows_its_data_and_code(tmp_path, feature):
    options, check = FEATURE_SHOTS[feature]
    scene, bake = bake_of(tmp_path, **options)
    report = scene_requirements(bake)
    assert report["features"] == {name: name == feature for name in FEATURES}
    check(scene, bake, report, tmp_path)
    assert report["generated_without_need"] == []
    # The same data under a scene that would not use the feature is flagged.
    flagged = scene_requirements(pretend_unused(bake, feature))["generated_without_need"]
    label = feature.replace("_", " ")
    assert flagged and all(item.startswith(f"{label}:") for item in flagged)


def test_a_mesh_without_material_or_display_opacity_is_opaque_to_the_bake(tmp_path):
    """Hydra's fallback reads ``displayOpacity``, 1 where the mesh has none:
    no opacity program in visibility, no non-opaque casters."""
    _, bake = bake_of(tmp_path, material=False)
    report = scene_requirements(bake)
    assert not report["features"]["transparency"]
    assert report["data"]["non_opaque_triangles"] == 0
    assert report["data"]["materials_evaluating_opacity"] == 0
    assert report["generated_without_need"] == []


def test_a_display_opacity_below_one_makes_the_fallback_transparent(tmp_path):
    _, bake = bake_of(tmp_path, material=False, display_opacity=0.5)
    report = scene_requirements(bake)
    assert report["features"]["transparency"]
    assert report["data"]["translucent_triangles"] == 2
    np.testing.assert_allclose(bake.shadow_geometry.opacity, 0.5)


def test_a_light_switched_to_cast_shadows_in_the_preview_renders_without_a_rebake(bare):
    """The opaque shot's shaders carry no translucency lookup; the preview
    regenerates the very same GLSL (it refuses a bake whose stored GLSL it
    would not generate) and shadows the ground with the kept geometry."""
    from lightspeed.delegate.preview_session import PreviewSession

    scene, bake = bare
    occluder_free = with_lights(scene, **{"shadow:enable": True})
    with PreviewSession(occluder_free, bake, shadows=True) as session:
        shadowed = session.render_level("final")
        sources = {node.compiled.shader.source for node in session.graph.shade_nodes.values()}
        session.set_shadows(False)
        unshadowed = session.render_level("final")
    assert not any("u_shadow_trans" in source for source in sources)
    assert any("ls_shadow_hook" in source for source in sources)
    # Nothing stands between the light and the ground: the map blocks nothing.
    assert unshadowed[..., :3].min() > 0
    np.testing.assert_allclose(shadowed, unshadowed, rtol=1e-5, atol=1e-6)


def test_the_report_of_a_bake_read_from_disk_is_the_report_of_the_bake(tmp_path):
    scene, bake = bake_of(tmp_path, pane=True)
    bake.input_hashes = scene_input_hashes(scene, bake.settings)
    write_bake(bake)
    assert scene_requirements(read_bake(bake_layer_path(bake.stage_path))) == \
        scene_requirements(bake)


def test_the_printed_report_names_every_feature_and_the_verdict(bare):
    _, bake = bare
    text = format_scene_requirements(scene_requirements(bake))
    for name in FEATURES:
        assert f"{name} no" in text
    assert "generated without need: none" in text
    assert "kept for light edits:" in text
