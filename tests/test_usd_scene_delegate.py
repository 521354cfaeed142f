"""USD edits become Hydra dirty bits as UsdImaging makes them (docs/architecture.md 3.7).

Each edit below is made with the plain Usd API on a small stage; the USD
scene delegate copies the changed paths out of `Usd.Notice.ObjectsChanged`
and `sync` turns them into the bits the render delegate sorts.
"""
from __future__ import annotations

import pytest
from pxr import Gf, Sdf, UsdGeom, UsdLux

from lightspeed.delegate.change_tracking import DirtyBits
from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

MATTE = "/World/Looks/Matte"


@pytest.fixture
def scene(tmp_path):
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 3.0, (16, 12))
    add_quad(stage, "/World/Ground", 2.0, material=lambert_material(stage, MATTE))
    UsdGeom.Xform.Define(stage, "/World/Rig")
    add_light(stage, "sphere", "/World/Rig/Bulb", translate=(0.3, 0.2, 2.0), intensity=5.0,
              radius=0.2)
    add_light(stage, "distant", "/World/Sun", intensity=1.0)
    delegate = UsdSceneDelegate(stage)
    yield stage, delegate
    delegate.close()


def changes_after(scene, edit):
    stage, delegate = scene
    edit(stage)
    delegate.sync()
    return delegate.change_tracker.take()


def test_a_light_input_is_dirty_params_and_a_shadow_input_dirty_shadow_params(scene):
    changes = changes_after(scene, lambda s: s.GetAttributeAtPath(
        "/World/Sun.inputs:intensity").Set(3.0))
    assert changes.dirty == {"/World/Sun": DirtyBits.DirtyParams}
    changes = changes_after(scene, lambda s: UsdLux.ShadowAPI(s.GetPrimAtPath(
        "/World/Sun")).CreateShadowColorAttr(Gf.Vec3f(1, 0, 0)))
    assert changes.dirty["/World/Sun"] & DirtyBits.DirtyShadowParams
    assert scene[1].get_light_param_value("/World/Sun", "shadow:color") == (1.0, 0.0, 0.0)


def test_moving_an_ancestor_dirties_the_transform_of_the_lights_below_it_only(scene):
    def move(stage):
        UsdGeom.Xformable(stage.GetPrimAtPath("/World/Rig")).AddTranslateOp().Set(
            Gf.Vec3d(1, 0, 0))

    changes = changes_after(scene, move)
    assert changes.dirty == {"/World/Rig/Bulb": DirtyBits.DirtyTransform}
    assert scene[1].get_transform("/World/Rig/Bulb")[3, 0] == pytest.approx(1.3)


def test_a_link_collection_edit_is_dirty_collection(scene):
    changes = changes_after(scene, lambda s: UsdLux.LightAPI(s.GetPrimAtPath(
        "/World/Sun")).GetLightLinkCollectionAPI().ExcludePath("/World/Ground"))
    assert changes.dirty == {"/World/Sun": DirtyBits.DirtyCollection}
    assert not scene[1].get_light_param_value("/World/Sun", "lightLink")[1]


def test_new_lights_are_inserted_and_deactivated_ones_removed(scene):
    changes = changes_after(scene, lambda s: UsdLux.DiskLight.Define(s, "/World/Rig/Disk"))
    assert changes.inserted == {"/World/Rig/Disk": "diskLight"} and not changes.removed
    changes = changes_after(scene, lambda s: s.GetPrimAtPath("/World/Rig").SetActive(False))
    assert changes.removed == {"/World/Rig/Bulb", "/World/Rig/Disk"}
    assert "/World/Rig/Bulb" not in scene[1].prims()


def test_what_the_bake_froze_gets_its_own_bits(scene):
    changes = changes_after(scene, lambda s: s.GetAttributeAtPath(
        "/World/Ground.points").Set([Gf.Vec3f(0, 0, 0)] * 4))
    assert changes.dirty == {"/World/Ground": DirtyBits.DirtyPoints}
    changes = changes_after(scene, lambda s: s.GetAttributeAtPath(
        f"{MATTE}/Surface.inputs:diffuseColor").Set(Gf.Vec3f(0.1, 0.2, 0.3)))
    assert changes.dirty == {MATTE: DirtyBits.DirtyMaterialResource}
    node = scene[1].get_material_resource(MATTE).nodes[f"{MATTE}/Surface"]
    assert node.inputs["diffuseColor"].value == pytest.approx((0.1, 0.2, 0.3))
    changes = changes_after(scene, lambda s: s.GetAttributeAtPath(
        "/World/Camera.focalLength").Set(80.0))
    assert changes.dirty == {"/World/Camera": DirtyBits.DirtyCameraParams}


def test_a_change_block_is_one_batch(scene):
    def many(stage):
        with Sdf.ChangeBlock():
            for value in range(50):
                stage.GetAttributeAtPath("/World/Sun.inputs:intensity").Set(float(value))
                stage.GetAttributeAtPath("/World/Rig/Bulb.inputs:exposure").Set(float(value))

    version = scene[1].change_tracker.version
    changes = changes_after(scene, many)
    assert changes.dirty == {"/World/Sun": DirtyBits.DirtyParams,
                             "/World/Rig/Bulb": DirtyBits.DirtyParams}
    assert scene[1].change_tracker.version == version + 1
    assert scene[1].get_light_param_value("/World/Sun", "intensity") == 49.0
