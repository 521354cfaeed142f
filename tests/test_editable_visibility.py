"""Inputs that decide visibility are never editable (paper section 4.1).

The bake freezes what a pixel sees: each visibility sample's hit list stops
where accumulated opacity reaches the threshold, the indirect framebuffer's
weights fold every layer's transmittance, and the shadow geometry carries
each caster's opacity.  No shader the preview re-runs can change those, so a
material input that reaches opacity - ``opacity``, ``opacityThreshold`` and
whatever is connected upstream of them - is refused as editable: a glob that
matches only such inputs is an error naming them, one that also matches
others warns and keeps them baked, and since their value stays part of the
material's hash, editing one makes the bake stale (the preview re-bakes).
"""
from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.input_hashes import scene_input_hashes
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.specializer import editable_parameters, visibility_parameters
from lightspeed.specialize.usdshade_frontend import lower_material

from stage_factory import add_light, add_quad, add_top_camera, new_stage, preview_material

RES = (8, 6)
GLASS = "/World/Looks/Glass/Surface"
CUTOUT = "/World/Looks/Leaf/Surface"


@pytest.fixture
def stage(tmp_path):
    """A half-transparent pane over a cut-out leaf whose opacity comes from
    a primvar reader (an upstream node that reaches opacity)."""
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 3.0, RES)
    glass = preview_material(stage, "/World/Looks/Glass", diffuseColor=(0.2, 0.4, 0.8),
                             opacity=0.5, roughness=0.3)
    add_quad(stage, "/World/Pane", 0.8, z=0.5, material=glass)
    leaf = preview_material(stage, "/World/Looks/Leaf", diffuseColor=(0.2, 0.7, 0.2),
                            opacityThreshold=0.5, roughness=0.6)
    reader = UsdShade.Shader.Define(stage, "/World/Looks/Leaf/Alpha")
    reader.CreateIdAttr("UsdPrimvarReader_float")
    reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("alpha")
    reader.CreateInput("fallback", Sdf.ValueTypeNames.Float).Set(0.8)
    UsdShade.Shader(stage.GetPrimAtPath(CUTOUT)).CreateInput(
        "opacity", Sdf.ValueTypeNames.Float).ConnectToSource(reader.ConnectableAPI(), "result")
    add_quad(stage, "/World/Ground", 1.5, material=leaf)
    add_light(stage, "sphere", "/World/Key", translate=(0.0, 0.0, 3.0), intensity=5.0)
    stage.Save()
    return stage


def surface_program(stage, material):
    return lower_material(sync_stage(stage).materials[material]).surface


def paths(program, names):
    return {program.params[name].path for name in names}


def test_opacity_its_threshold_and_what_feeds_them_reach_visibility(stage):
    glass = surface_program(stage, "/World/Looks/Glass")
    leaf = surface_program(stage, "/World/Looks/Leaf")
    assert paths(glass, visibility_parameters(glass)) == {
        f"{GLASS}.inputs:opacity", f"{GLASS}.inputs:opacityThreshold"}
    # The leaf's opacity is the reader's: its fallback reaches visibility.
    assert paths(leaf, visibility_parameters(leaf)) == {
        f"{CUTOUT}.inputs:opacityThreshold", "/World/Looks/Leaf/Alpha.inputs:fallback"}
    # Shading-only inputs do not.
    for program, surface in ((glass, GLASS), (leaf, CUTOUT)):
        for name in ("roughness", "diffuseColor", "metallic"):
            assert f"{surface}.inputs:{name}" not in paths(program, visibility_parameters(program))


def test_a_glob_keeps_shading_inputs_editable_and_opacity_baked(stage):
    glass = surface_program(stage, "/World/Looks/Glass")
    names = editable_parameters(glass, ["*.inputs:opacity", "*.inputs:roughness"])
    assert paths(glass, names) == {f"{GLASS}.inputs:roughness"}


@pytest.mark.parametrize("glob", ["*.inputs:opacity", "*.inputs:opacity*",
                                  "/World/Looks/Leaf/Alpha.inputs:fallback"])
def test_a_glob_matching_only_inputs_that_reach_opacity_is_refused_naming_them(stage, glob):
    settings = BakeSettings(resolution=RES, editable=(glob, "*.inputs:roughness"))
    with pytest.raises(InputError, match=r"matches only inputs that cannot be editable.*"
                                         r"visibility.*4\.1") as error:
        bake_shot(sync_stage(stage), settings)
    assert error.value.where.split(".inputs:")[1] in ("opacity", "opacityThreshold",
                                                       "fallback")


def test_opacity_matched_beside_editable_inputs_warns_and_is_left_out_of_the_bake(stage):
    diagnostics = Diagnostics()
    bake, _ = bake_shot(sync_stage(stage), BakeSettings(
        resolution=RES, editable=(f"{GLASS}.inputs:*",)), diagnostics)
    refused = {w.where for w in diagnostics.by_category("not-editable")}
    assert refused == {f"{GLASS}.inputs:opacity", f"{GLASS}.inputs:opacityThreshold"}
    editable = {p for shaders in bake.shaders.values() for p in shaders.parameters}
    assert {f"{GLASS}.inputs:roughness", f"{GLASS}.inputs:diffuseColor"} <= editable
    assert not editable & refused


def test_editing_an_opacity_a_glob_matches_stales_the_bake(stage):
    settings = BakeSettings(resolution=RES, editable=(f"{GLASS}.inputs:*",))
    before = scene_input_hashes(sync_stage(stage), settings)
    UsdShade.Shader(stage.GetPrimAtPath(GLASS)).GetInput("roughness").Set(0.9)
    after_roughness = scene_input_hashes(sync_stage(stage), settings)
    assert after_roughness == before  # an editable value: the preview re-shades it
    UsdShade.Shader(stage.GetPrimAtPath(GLASS)).GetInput("opacity").Set(0.25)
    after_opacity = scene_input_hashes(sync_stage(stage), settings)
    changed = sorted(k for k in before if before[k] != after_opacity[k])
    assert changed == ["material:/World/Looks/Glass"]


def test_the_preview_of_an_opacity_edit_is_the_rebaked_preview(stage, tmp_path):
    """Through the render delegate: the opacity edit re-bakes, and the new
    image shows the pane at its new opacity (more of the ground through it)."""
    from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
    from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
    from lightspeed.delegate.render_pass import AovBinding
    from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

    scene_delegate = UsdSceneDelegate(stage, resolution=RES)
    delegate = LightspeedRenderDelegate({"lightspeed:samples": 1,
                                         "lightspeed:editable": (f"{GLASS}.inputs:*",),
                                         "lightspeed:bakeInBackground": False})
    try:
        render_pass = delegate.create_render_pass(scene_delegate)
        color = RenderBuffer(COLOR)
        bindings = [AovBinding(COLOR, color)]

        def converge():
            for _ in range(200):
                render_pass.execute(bindings)
                if render_pass.is_converged():
                    return color.resolve().copy()
            raise AssertionError("did not converge")

        before = converge()
        bakes = delegate.stats["bakes"]
        UsdShade.Shader(stage.GetPrimAtPath(GLASS)).GetInput("opacity").Set(0.1)
        after = converge()
        assert delegate.stats["bakes"] == bakes + 1
        # The pane's alpha is its opacity where nothing else is behind it:
        # the re-baked preview's coverage follows the edit.
        assert not np.allclose(after, before)
        fresh = bake_shot(sync_stage(stage), delegate.bake_settings())[0]
        np.testing.assert_allclose(delegate.bake.ifb.weight, fresh.ifb.weight)
    finally:
        scene_delegate.close()
        delegate.release()
