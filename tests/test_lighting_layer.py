"""The light editor's edits live in a lighting layer beside the shot, are
undoable step by step, and never touch the shot's own layer."""
from __future__ import annotations

import os

import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from lightspeed.lighting_layer import LightingLayer, lighting_layer_path, open_with_lighting

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

BULB = "/World/Lights/Bulb"


@pytest.fixture
def shot(tmp_path):
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 3.0, (16, 12))
    add_quad(stage, "/World/Ground", 2.0, material=lambert_material(stage, "/World/Looks/Matte"))
    add_light(stage, "sphere", BULB, translate=(0.3, 0.2, 2.0), intensity=5.0, radius=0.2)
    stage.GetRootLayer().Save()
    return str(tmp_path / "shot.usda")


def intensity(lighting, path=BULB):
    return lighting.stage.GetAttributeAtPath(f"{path}.inputs:intensity").Get()


def test_edits_go_to_the_lighting_layer_and_undo_back_to_the_shots_value(shot):
    lighting = LightingLayer.open(shot)
    assert lighting.layer.realPath == lighting_layer_path(shot)
    lighting.set(f"{BULB}.inputs:intensity", 9.0)
    assert intensity(lighting) == 9.0
    assert lighting.layer.GetAttributeAtPath(f"{BULB}.inputs:intensity").default == 9.0
    lighting.set(f"{BULB}.inputs:intensity", 12.0)
    assert lighting.undo() and intensity(lighting) == 9.0
    assert lighting.undo() and intensity(lighting) == 5.0  # the shot's own opinion again
    assert lighting.layer.GetAttributeAtPath(f"{BULB}.inputs:intensity") is None or \
        not lighting.layer.GetAttributeAtPath(f"{BULB}.inputs:intensity").HasDefaultValue()
    assert lighting.undo() is None
    assert lighting.redo() and lighting.redo() and intensity(lighting) == 12.0


def test_a_drag_is_one_step(shot):
    lighting = LightingLayer.open(shot)
    with lighting.gesture("drag intensity"):
        for value in range(6, 30):
            lighting.set(f"{BULB}.inputs:intensity", float(value))
    assert intensity(lighting) == 29.0
    assert lighting.undo() == "drag intensity" and intensity(lighting) == 5.0
    assert not lighting.can_undo


def test_lights_are_added_duplicated_and_removed_undoably(shot):
    lighting = LightingLayer.open(shot)
    lighting.add_light("/World/Lights/Extra", "DiskLight", intensity=3.0)
    copy = lighting.duplicate_light(BULB, "/World/Lights/BulbCopy")
    assert intensity(lighting, "/World/Lights/BulbCopy") == 5.0
    assert UsdGeom.Xformable(copy).ComputeLocalToWorldTransform(1.0).ExtractTranslation() == \
        Gf.Vec3d(0.3, 0.2, 2.0)
    lighting.remove_light(BULB)  # the shot's light: deactivated from the lighting layer
    assert not lighting.stage.GetPrimAtPath(BULB).IsActive()
    lighting.remove_light("/World/Lights/Extra")  # this layer's own light: gone
    assert not lighting.stage.GetPrimAtPath("/World/Lights/Extra")
    lighting.undo()
    assert intensity(lighting, "/World/Lights/Extra") == 3.0
    lighting.undo()
    assert lighting.stage.GetPrimAtPath(BULB).IsActive()
    lighting.undo()
    assert not lighting.stage.GetPrimAtPath("/World/Lights/BulbCopy")
    lighting.redo()
    assert intensity(lighting, "/World/Lights/BulbCopy") == 5.0


def test_saving_writes_the_lighting_layer_only_and_reopening_brings_it_back(shot):
    before = open(shot, "rb").read()
    lighting = LightingLayer.open(shot)
    lighting.set(f"{BULB}.inputs:intensity", 7.0)
    lighting.set_muted({BULB})  # viewport state: never saved
    path = lighting.save()
    assert open(shot, "rb").read() == before
    assert os.path.isfile(path)
    stage, _ = open_with_lighting(shot)
    assert stage.GetAttributeAtPath(f"{BULB}.inputs:intensity").Get() == 7.0
    assert UsdGeom.Imageable(stage.GetPrimAtPath(BULB)).ComputeVisibility() == "inherited"
    plain = Usd.Stage.Open(shot)
    assert plain.GetAttributeAtPath(f"{BULB}.inputs:intensity").Get() == 5.0


def test_save_as_writes_the_shot_with_its_lighting_flattened(shot, tmp_path):
    lighting = LightingLayer.open(shot)
    lighting.set(f"{BULB}.inputs:intensity", 7.0)
    out = lighting.save_as(str(tmp_path / "lit.usda"))
    flat = Usd.Stage.Open(out)
    assert flat.GetAttributeAtPath(f"{BULB}.inputs:intensity").Get() == 7.0
    assert flat.GetPrimAtPath("/World/Ground")
    assert Sdf.Layer.FindOrOpen(out).subLayerPaths == []
