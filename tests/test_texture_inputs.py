"""UsdUVTexture inputs through the whole pipeline: real stages, read by the
sync, lowered, rendered (`lightspeed render`), baked (`lightspeed bake`) and
described (`lightspeed info`).

The material is emission only and the stage has no lights, so every pixel's
beauty is exactly the looked-up texel (``Ci`` is the emission, coverage is
full, the camera's exposure scale is 1): expected values come from the image
array the test writes.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from PIL import Image
from pxr import Gf, Sdf, Sdr, Usd, UsdLux, UsdShade

from lightspeed.bake.image_output import read_exr_parts
from lightspeed.cli import main
from lightspeed.specialize import textures

from stage_factory import add_quad, add_top_camera, new_stage

RESOLUTION = (8, 6)
# 4 x 4 texels, rows top to bottom, every texel a distinct colour.
IMAGE = np.array([[[20 + 50 * i, 10 + 60 * j, 230 - 40 * i - 10 * j] for i in range(4)]
                  for j in range(4)], np.uint8)
MATERIAL = "/World/Looks/Glow"
TEXTURE = f"{MATERIAL}/Texture"
WARP = f"{MATERIAL}/Warp"


def texel(row: int, column: int) -> np.ndarray:
    return IMAGE[row, column].astype(np.float32) / np.float32(255.0)


def write_texture(path: Path, image: np.ndarray = IMAGE) -> Path:
    Image.fromarray(image).save(path)
    return path


def glow_stage(directory: Path, st: str | tuple[float, float] | None,
               texture: Path | None = None) -> Path:
    """A quad that fills the view, glowing with a clamped, raw texture.

    ``st``: a tuple is an authored constant; None leaves it unauthored;
    "primvar" reads the mesh's st; "cycle" routes it through a UsdTransform2d
    that reads the texture's own output."""
    path = directory / "glow.usda"
    stage = new_stage(path)
    add_top_camera(stage, 2.0, RESOLUTION)
    material = UsdShade.Material.Define(stage, MATERIAL)
    surface = UsdShade.Shader.Define(stage, f"{MATERIAL}/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0, 0, 0))
    tex = UsdShade.Shader.Define(stage, TEXTURE)
    tex.CreateIdAttr("UsdUVTexture")
    file = texture if texture is not None else write_texture(directory / "glow.png")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(str(file))
    for name, value in (("wrapS", "clamp"), ("wrapT", "clamp"), ("sourceColorSpace", "raw")):
        tex.CreateInput(name, Sdf.ValueTypeNames.Token).Set(value)
    if isinstance(st, tuple):
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(*st))
    elif st == "primvar":
        reader = UsdShade.Shader.Define(stage, f"{MATERIAL}/St")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            reader.ConnectableAPI(), "result")
    elif st == "cycle":
        warp = UsdShade.Shader.Define(stage, WARP)
        warp.CreateIdAttr("UsdTransform2d")
        warp.CreateInput("in", Sdf.ValueTypeNames.Float2).ConnectToSource(
            tex.ConnectableAPI(), "rgb")
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            warp.ConnectableAPI(), "result")
    surface.CreateInput("emissiveColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        tex.ConnectableAPI(), "rgb")
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    add_quad(stage, "/World/Ground", 3.0, material=material, st_scale=1.0)
    stage.GetRootLayer().Save()
    return path


def run_json(capsys, *args) -> tuple[int, dict]:
    code = main([*args, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, "exactly one JSON object on stdout"
    return code, json.loads(out[0])


def rendered_and_baked(capsys, stage: Path) -> list[np.ndarray]:
    """The beauty RGB of `lightspeed render` and of the bake's CPU preview
    (the glow alone: no default lights for these light-less stages)."""
    render_exr, preview_exr = stage.with_name("render.exr"), stage.with_name("preview.exr")
    code, report = run_json(capsys, "render", str(stage), "--samples", "1",
                            "--default-lights", "none", "--out", str(render_exr))
    assert code == 0, report.get("error")
    code, report = run_json(capsys, "bake", str(stage), "--samples", "1",
                            "--default-lights", "none", "--cpu-preview", str(preview_exr))
    assert code == 0, report.get("error")
    images = []
    for exr in (render_exr, preview_exr):
        beauty = read_exr_parts(str(exr))["beauty"]
        images.append(np.stack([beauty[c] for c in "RGB"], axis=-1))
    return images


# ---------------------------------------------------------------------------
# st: constant, unauthored, a cycle


def test_a_constant_st_renders_and_bakes_the_texel_it_names(capsys, tmp_path):
    row, column = 1, 2
    st = ((column + 0.5) / 4, 1.0 - (row + 0.5) / 4)  # that texel's centre
    for image in rendered_and_baked(capsys, glow_stage(tmp_path, st)):
        np.testing.assert_allclose(image, np.broadcast_to(texel(row, column), image.shape),
                                   rtol=1e-5, atol=1e-7)


def test_an_unauthored_st_samples_at_the_schema_fallback(capsys, tmp_path):
    fallback = Sdr.Registry().GetShaderNodeByIdentifier("UsdUVTexture") \
        .GetShaderInput("st").GetDefaultValue()
    assert tuple(fallback) == (0.0, 0.0)
    # Under clamp the corner st (0, 0) reads exactly the bottom-left texel.
    for image in rendered_and_baked(capsys, glow_stage(tmp_path, None)):
        np.testing.assert_allclose(image, np.broadcast_to(texel(3, 0), image.shape),
                                   rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("command", ["render", "bake", "info"])
def test_a_connection_cycle_fails_with_an_error_naming_its_shaders(capsys, tmp_path, command):
    stage = glow_stage(tmp_path, "cycle")
    out = {"render": ["--out", str(tmp_path / "glow.exr")], "bake": [], "info": []}[command]
    assert main([command, str(stage), "--samples", "1", *out] if command != "info"
                else [command, str(stage)]) == 1
    [line] = [ln for ln in capsys.readouterr().err.splitlines() if "error" in ln]
    assert "cycle" in line and MATERIAL in line
    assert f"{TEXTURE} -> {WARP} -> {TEXTURE}" in line


# ---------------------------------------------------------------------------
# Textures that fall back: info says what render says


def truncated(path: Path, keep: int) -> Path:
    path.write_bytes(path.read_bytes()[:keep])
    return path


def test_info_reports_the_texture_fallbacks_render_warns_about(capsys, tmp_path, monkeypatch):
    # A truncated PNG on the material, a corrupt EXR on a dome light and a
    # PNG over the pixel guard (lowered so that a 16 x 16 image trips it).
    broken = truncated(write_texture(tmp_path / "broken.png"), 60)
    stage_path = glow_stage(tmp_path, "primvar", texture=broken)
    stage = Usd.Stage.Open(str(stage_path))
    sky = tmp_path / "sky.exr"
    plane = np.ones((4, 8), np.float32)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"R": plane, "G": plane, "B": plane}) as f:
        f.write(str(sky))
    truncated(sky, sky.stat().st_size // 2)
    dome = UsdLux.DomeLight.Define(stage, "/World/Sky")
    dome.CreateTextureFileAttr(str(sky))
    huge = write_texture(tmp_path / "huge.png", np.zeros((16, 16, 3), np.uint8))
    add_quad(stage, "/World/Side", 0.5, z=0.5, st_scale=1.0,
             material=_textured(stage, "/World/Looks/Huge", huge))
    stage.GetRootLayer().Save()
    monkeypatch.setattr(textures, "MAX_TEXTURE_PIXELS", 100)

    refused = ("/World/Looks/Huge/Texture.inputs:file", str(huge))
    expected = {(f"{TEXTURE}.inputs:file", str(broken)),
                ("/World/Sky.inputs:texture:file", str(sky)), refused}

    def texture_warnings(report: dict) -> dict[tuple[str, str], str]:
        found = {}
        for line in report["warnings"]:
            for where, file in expected:
                if line.startswith(f"{where}: ") and file in line:
                    found[(where, file)] = line
        return found

    code, info = run_json(capsys, "info", str(stage_path))
    assert code == 0
    code, render = run_json(capsys, "render", str(stage_path), "--samples", "1",
                            "--out", str(tmp_path / "r.exr"))
    assert code == 0
    assert set(texture_warnings(info)) == expected
    assert texture_warnings(info) == texture_warnings(render)
    assert info["scene"]["counts"]["warnings"] >= len(expected)
    assert "16 x 16" in texture_warnings(info)[refused]


def _textured(stage, path: str, file: Path) -> UsdShade.Material:
    material = UsdShade.Material.Define(stage, path)
    surface = UsdShade.Shader.Define(stage, f"{path}/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    tex = UsdShade.Shader.Define(stage, f"{path}/Texture")
    tex.CreateIdAttr("UsdUVTexture")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(str(file))
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        tex.ConnectableAPI(), "rgb")
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    return material


def test_info_lists_each_texture_with_its_size_and_the_level_it_is_held_from(
        capsys, tmp_path, monkeypatch):
    stage = glow_stage(tmp_path, "primvar")
    # A 4 x 4 texture under a budget of 4 texels keeps its 2 x 2 level down.
    monkeypatch.setattr(textures, "MAX_RESIDENT_TEXELS", 4)
    code, info = run_json(capsys, "info", str(stage))
    assert code == 0
    [texture] = info["scene"]["textures"]
    assert texture["file"] == str(tmp_path / "glow.png")
    assert texture["attributes"] == [f"{TEXTURE}.inputs:file"]
    assert (texture["size"], texture["held"]) == ([4, 4], [2, 2])
    assert (texture["channels"], texture["bit_depth"]) == (3, 8)


def test_a_texture_named_through_a_material_input_is_reported_there(tmp_path):
    from lightspeed.delegate.scene_sync import sync_stage
    from lightspeed.specialize.diagnostics import Diagnostics

    broken = truncated(write_texture(tmp_path / "broken.png"), 60)
    stage_path = glow_stage(tmp_path, "primvar")
    stage = Usd.Stage.Open(str(stage_path))
    knob = UsdShade.Material(stage.GetPrimAtPath(MATERIAL)).CreateInput(
        "glowTexture", Sdf.ValueTypeNames.Asset)
    knob.Set(str(broken))
    UsdShade.Shader(stage.GetPrimAtPath(TEXTURE)).GetInput("file").ConnectToSource(knob)
    diagnostics = Diagnostics()
    scene = sync_stage(stage, diagnostics=diagnostics)
    [warning] = diagnostics.by_category("unreadable-texture")
    # The knob a look artist edits holds the file; the message names its reader.
    assert warning.where == f"{MATERIAL}.inputs:glowTexture"
    assert str(broken) in warning.message and f"{TEXTURE}.inputs:file" in warning.message
    assert scene.materials[MATERIAL].nodes[TEXTURE].inputs["file"].value == ""


def test_a_shared_upstream_shader_is_not_a_cycle_but_a_loop_behind_it_is():
    from lightspeed.bake.scene import Connection, ShaderInput, ShaderNode
    from lightspeed.specialize.usdshade_frontend import connection_cycle

    def node(path, *upstream):
        return ShaderNode(path, "UsdTransform2d", {
            f"in{i}": ShaderInput(f"in{i}", "", connection=Connection(u, "result"))
            for i, u in enumerate(upstream)})

    # S reads A and B, both read T: a diamond, each shader computed once.
    diamond = {n.path: n for n in (node("/S", "/A", "/B"), node("/A", "/T"), node("/B", "/T"),
                                   node("/T"))}
    assert connection_cycle(diamond, ["/S"]) is None
    diamond["/T"] = node("/T", "/B")  # now T reads B, which reads T
    cycle = connection_cycle(diamond, ["/S"])
    assert cycle[0] == cycle[-1] and sorted(cycle[:-1]) == ["/B", "/T"]
    for consumer, source in zip(cycle, cycle[1:]):  # each reads the next one's output
        assert source in {i.connection.node for i in diamond[consumer].inputs.values()}
