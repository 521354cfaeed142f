"""Input hashes and stale-bake detection (bake/input_hashes.py, bake_status,
open_fresh_bake; docs/architecture.md section 3.5).

A real small stage - a textured ground under an orthographic camera, a key
light and a textured rect light - is synced, its input hashes are recorded in
a bake, and then edited: geometry, camera, static material and texture edits
must stale the bake and be reported by name; light edits and edits of an
editable (dynamic) material parameter must not, since they are what the
preview re-shades.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pxr import Gf, Sdf, UsdGeom, UsdLux, UsdShade

from lightspeed.bake.bake_assets import (
    bake_layer_path,
    bake_status,
    open_fresh_bake,
    write_bake,
)
from lightspeed.bake.deep_framebuffer import DeepFramebuffer
from lightspeed.bake.indirect_framebuffer import IndirectFramebuffer
from lightspeed.bake.input_hashes import FORMAT_TOKEN, MISSING, scene_input_hashes
from lightspeed.bake.shadow_geometry import ShadowGeometry
from lightspeed.bake.shot_bake import BakeSettings, ShotBake
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import LightspeedError

sys.path.insert(0, str(Path(__file__).parent))
from stage_factory import add_light, add_quad, add_top_camera, new_stage  # noqa: E402

RES = (8, 6)
GROUND = "/World/Ground"
CAMERA = "/World/Camera"
LOOK = "/World/Looks/Tex"
SURFACE = f"{LOOK}/Surface"
EDITABLE = (f"{SURFACE}.inputs:metal*",)
SETTINGS = BakeSettings(resolution=RES, editable=EDITABLE)


def write_png(path: Path, color) -> None:
    texels = np.zeros((4, 4, 3), np.uint8)
    texels[:2] = color
    Image.fromarray(texels, "RGB").save(path)


class Shot:
    """The stage and the files it uses."""

    def __init__(self, tmp_path: Path):
        self.path = tmp_path / "shot.usda"
        self.texture = tmp_path / "wood.png"
        self.light_texture = tmp_path / "gobo.png"
        write_png(self.texture, (200, 40, 40))
        write_png(self.light_texture, (255, 255, 255))
        stage = new_stage(self.path)
        add_top_camera(stage, 4.0, RES)
        material = UsdShade.Material.Define(stage, LOOK)
        surface = UsdShade.Shader.Define(stage, SURFACE)
        surface.CreateIdAttr("UsdPreviewSurface")
        surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
        surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)  # editable
        reader = UsdShade.Shader.Define(stage, f"{LOOK}/St")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
        image = UsdShade.Shader.Define(stage, f"{LOOK}/Image")
        image.CreateIdAttr("UsdUVTexture")
        image.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(f"./{self.texture.name}")
        image.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            reader.ConnectableAPI(), "result")
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
            image.ConnectableAPI(), "rgb")
        material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        add_quad(stage, GROUND, 1.0, material=material, st_scale=1.0)
        add_light(stage, "sphere", "/World/Key", translate=(0.0, 0.0, 3.0), intensity=5.0)
        panel = add_light(stage, "rect", "/World/Panel", translate=(1.0, 0.0, 2.0), intensity=2.0)
        panel.CreateTextureFileAttr().Set(f"./{self.light_texture.name}")
        stage.Save()
        self.stage = stage

    def hashes(self, settings: BakeSettings = SETTINGS) -> dict[str, str]:
        return scene_input_hashes(sync_stage(self.stage), settings)

    @property
    def layer(self) -> str:
        return bake_layer_path(str(self.path))


def tiny_bake(shot: Shot, hashes: dict[str, str], name: str = "main") -> ShotBake:
    """A one-pixel bake carrying ``hashes``: staleness only reads those."""
    ifb = IndirectFramebuffer(1, 1, np.zeros(2, np.int64), np.zeros(0, np.int32),
                              np.zeros(0, np.float32), np.zeros((1, 1), np.float32),
                              np.full((1, 1), np.inf, np.float32), np.zeros((1, 1), np.uint32),
                              np.full((1, 1), -1, np.int32))
    shadow = ShadowGeometry(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                            np.zeros(0, np.int32), np.zeros(0, bool), np.zeros(0, bool))
    return ShotBake(name, str(shot.path), CAMERA, 1.0, 1, 1, SETTINGS, np.zeros(3), 1.0,
                    DeepFramebuffer([], 0), ifb, shadow, {}, {}, {}, dict(hashes))


@pytest.fixture
def baked(tmp_path) -> Shot:
    shot = Shot(tmp_path)
    write_bake(tiny_bake(shot, shot.hashes()))
    return shot


# ---------------------------------------------------------------------------
# what the hashes cover


def test_every_input_of_the_shot_has_a_named_hash(tmp_path):
    shot = Shot(tmp_path)
    hashes = shot.hashes()
    assert set(hashes) == {f"mesh:{GROUND}", f"camera:{CAMERA}", f"material:{LOOK}",
                           f"texture:{shot.texture.name}", "render:settings",
                           "format"}
    assert hashes["format"] == FORMAT_TOKEN
    assert not any("Key" in k or "Panel" in k or "gobo" in k for k in hashes)


HASH_SCRIPT = """
import json, sys
from lightspeed.bake.input_hashes import scene_input_hashes
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage
settings = BakeSettings(resolution=tuple(json.loads(sys.argv[2])),
                        editable=tuple(json.loads(sys.argv[3])))
print(json.dumps(scene_input_hashes(sync_stage(sys.argv[1]), settings)))
"""


def test_hashes_agree_across_processes(tmp_path):
    shot = Shot(tmp_path)
    run = subprocess.run([sys.executable, "-c", HASH_SCRIPT, str(shot.path), json.dumps(RES),
                          json.dumps(EDITABLE)], capture_output=True, text=True,
                         env={**os.environ, "PYTHONHASHSEED": "123"})
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout) == shot.hashes()


def test_a_texture_deleted_after_the_sync_hashes_as_missing(tmp_path):
    shot = Shot(tmp_path)
    scene = sync_stage(shot.stage)
    shot.texture.unlink()
    assert scene_input_hashes(scene, SETTINGS)[f"texture:{shot.texture.name}"] \
        == MISSING


# ---------------------------------------------------------------------------
# edits that stale the bake


def move_ground(shot):
    mesh = UsdGeom.Mesh(shot.stage.GetPrimAtPath(GROUND))
    points = np.array(mesh.GetPointsAttr().Get()) + (0.0, 0.0, 0.25)
    mesh.GetPointsAttr().Set([Gf.Vec3f(*p) for p in points.tolist()])
    return f"mesh:{GROUND}"


def move_camera(shot):
    [translate] = UsdGeom.Xformable(shot.stage.GetPrimAtPath(CAMERA)).GetOrderedXformOps()
    translate.Set(Gf.Vec3d(0.5, 0.0, 20.0))
    return f"camera:{CAMERA}"


def edit_static_input(shot):
    UsdShade.Shader(shot.stage.GetPrimAtPath(SURFACE)).GetInput("roughness").Set(0.3)
    return f"material:{LOOK}"


def rewrite_texture(shot):
    write_png(shot.texture, (10, 200, 40))
    return f"texture:{shot.texture.name}"


@pytest.mark.parametrize("edit", [move_ground, move_camera, edit_static_input, rewrite_texture])
def test_a_scene_edit_stales_the_bake_and_is_named(baked, edit):
    changed = edit(baked)
    status = bake_status(baked.layer, "main", baked.hashes())
    assert (status.fresh, status.missing, status.changed) == (False, False, [changed])
    with pytest.raises(LightspeedError, match=f"stale.*{changed}"):
        open_fresh_bake(baked.layer, "main", baked.hashes())


def test_other_bake_settings_stale_the_bake(baked):
    more_samples = BakeSettings(resolution=RES, editable=EDITABLE, samples=8)
    assert bake_status(baked.layer, "main", baked.hashes(more_samples)).changed == \
        ["render:settings"]
    # Without the glob, metallic's value is static: the material changes too.
    no_globs = BakeSettings(resolution=RES)
    assert bake_status(baked.layer, "main", baked.hashes(no_globs)).changed == \
        sorted([f"material:{LOOK}", "render:settings"])


def test_a_new_mesh_is_reported_as_an_added_input(baked):
    add_quad(baked.stage, "/World/Step", 0.5, z=0.5)
    assert bake_status(baked.layer, "main", baked.hashes()).changed == ["mesh:/World/Step"]


def test_a_bake_of_another_format_version_is_stale(baked):
    old = dict(baked.hashes(), format="lightspeed-bake/0")
    write_bake(tiny_bake(baked, old, name="old"))
    assert bake_status(baked.layer, "old", baked.hashes()).changed == ["format"]


# ---------------------------------------------------------------------------
# edits the preview handles: the bake stays fresh


def light_intensity(shot):
    UsdLux.SphereLight(shot.stage.GetPrimAtPath("/World/Key")).GetIntensityAttr().Set(50.0)


def light_transform(shot):
    [translate] = UsdGeom.Xformable(shot.stage.GetPrimAtPath("/World/Key")).GetOrderedXformOps()
    translate.Set(Gf.Vec3d(1.0, -1.0, 4.0))


def light_texture(shot):
    write_png(shot.light_texture, (0, 0, 255))
    other = shot.light_texture.with_name("gobo2.png")
    write_png(other, (9, 9, 9))
    UsdLux.RectLight(shot.stage.GetPrimAtPath("/World/Panel")).GetTextureFileAttr().Set(
        f"./{other.name}")


def add_a_light(shot):
    add_light(shot.stage, "distant", "/World/Sun", rotate_xyz=(30.0, 0.0, 0.0), intensity=2.0)


def edit_editable_input(shot):
    UsdShade.Shader(shot.stage.GetPrimAtPath(SURFACE)).GetInput("metallic").Set(1.0)


@pytest.mark.parametrize("edit", [light_intensity, light_transform, light_texture, add_a_light,
                                  edit_editable_input])
def test_light_and_editable_parameter_edits_keep_the_bake_fresh(baked, edit):
    before = baked.hashes()
    edit(baked)
    assert baked.hashes() == before
    status = bake_status(baked.layer, "main", baked.hashes())
    assert (status.fresh, status.changed, status.missing) == (True, [], False)
    assert open_fresh_bake(baked.layer, "main", baked.hashes()).input_hashes == before


def test_the_same_input_edit_stales_a_bake_that_does_not_list_it_as_editable(baked):
    static = BakeSettings(resolution=RES)
    before = baked.hashes(static)
    edit_editable_input(baked)
    after = baked.hashes(static)
    assert [k for k in after if after[k] != before[k]] == [f"material:{LOOK}"]


# ---------------------------------------------------------------------------
# missing bakes


def test_a_missing_bake_or_layer_is_reported_not_opened(baked, tmp_path):
    hashes = baked.hashes()
    status = bake_status(baked.layer, "other", hashes)
    assert (status.missing, status.fresh) == (True, False)
    with pytest.raises(LightspeedError, match="no bake named 'other'.*main"):
        open_fresh_bake(baked.layer, "other", hashes)
    assert bake_status(str(tmp_path / "elsewhere.lightspeed.usda"), "main", hashes).missing
    assert bake_status(baked.layer, None, hashes).fresh  # the only bake
