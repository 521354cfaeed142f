"""Every stage of the USD Working Group test assets syncs.

The assets are conformance cases written by others (odd attribute types,
subdivision schemes, references with bad targets, MaterialX references...),
so they probe robustness rather than one behaviour.  Stages without a camera
must be refused by the sync with an error naming the stage (the commands
author a framing camera first: test_stage_defaults.py); they are then synced
again with a camera authored on the session layer (never synthesized by the
sync) so their geometry, materials and lights are still exercised.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest
from pxr import Gf, Usd, UsdGeom

from lightspeed.bake.scene import Scene
from lightspeed.delegate.light_sync import LIGHT_SCHEMAS
from lightspeed.delegate.scene_report import format_scene_report, scene_report
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import InputError

ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "usd-wg"
STAGES = (
    sorted(p for p in ASSETS.rglob("*") if p.suffix in (".usd", ".usda") and p.is_file())
    if ASSETS.is_dir()
    else []
)
PURPOSES = ("default", "render")
SESSION_CAMERA = "/__SessionCamera"


def stage_ids():
    return [str(p.relative_to(ASSETS)) for p in STAGES] or ["no-assets"]


def require_assets(stage_path):
    if stage_path is None:
        pytest.skip(f"usd-wg test assets not found at {ASSETS} (absent in this clone)")


def has_gprims(stage: Usd.Stage) -> bool:
    return any(p.IsA(UsdGeom.Gprim) for p in stage.Traverse(Usd.TraverseInstanceProxies()))


def has_camera(stage: Usd.Stage) -> bool:
    return any(p.IsA(UsdGeom.Camera) for p in stage.Traverse(Usd.TraverseInstanceProxies()))


def add_session_camera(stage: Usd.Stage) -> None:
    """Author a camera framing the stage bounds on the session layer."""
    frame = Usd.TimeCode(stage.GetStartTimeCode())
    bound = UsdGeom.BBoxCache(frame, list(PURPOSES)).ComputeWorldBound(stage.GetPseudoRoot())
    box = bound.ComputeAlignedRange()
    if box.IsEmpty():
        centre, size = Gf.Vec3d(0, 0, 0), 1.0
    else:
        centre, size = box.GetMidpoint(), max(box.GetSize().GetLength(), 1e-3)
    up = (
        Gf.Vec3d(0, 0, 1)
        if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
        else Gf.Vec3d(0, 1, 0)
    )
    back = Gf.Vec3d(0, -1, 0) if up[2] else Gf.Vec3d(0, 0, 1)
    eye = centre + back * (2.0 * size)
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        camera = UsdGeom.Camera.Define(stage, SESSION_CAMERA)
        camera.AddTransformOp().Set(Gf.Matrix4d().SetLookAt(eye, centre, up).GetInverse())
        camera.CreateClippingRangeAttr(Gf.Vec2f(0.01 * size, 100.0 * size))


@cache
def synced(path: Path) -> tuple[Usd.Stage, Scene | None]:
    """The stage (with a session camera when it has none) and its Scene, or
    None for a stage with nothing to render."""
    stage = Usd.Stage.Open(str(path))
    if not has_gprims(stage):
        return stage, None
    if not has_camera(stage):
        add_session_camera(stage)
    return stage, sync_stage(stage)


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_stage_is_synced_or_refused_naming_the_stage(stage_path):
    require_assets(stage_path)
    stage = Usd.Stage.Open(str(stage_path))
    if has_camera(stage):
        assert isinstance(sync_stage(str(stage_path)), Scene)
        return
    with pytest.raises(InputError) as error:
        sync_stage(str(stage_path))
    assert error.value.where == str(stage_path)
    assert "no camera" in error.value.message


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_every_gprim_is_rendered_skipped_or_filtered(stage_path):
    require_assets(stage_path)
    stage, scene = synced(stage_path)
    if scene is None:
        pytest.skip("stage has no gprims (checked by the refusal test)")
    rendered = {m.path for m in scene.meshes}
    skipped = {s.path for s in scene.skipped}
    time = Usd.TimeCode(scene.frame)
    for prim in stage.Traverse(Usd.TraverseInstanceProxies()):
        if not prim.IsA(UsdGeom.Gprim):
            continue
        imageable = UsdGeom.Imageable(prim)
        filtered = (
            imageable.ComputePurpose() not in PURPOSES
            or imageable.ComputeVisibility(time) == UsdGeom.Tokens.invisible
        )
        path = str(prim.GetPath())
        assert filtered or path in rendered or path in skipped, f"{path} was silently dropped"


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_meshes_have_triangles_and_bound_materials_exist(stage_path):
    require_assets(stage_path)
    _stage, scene = synced(stage_path)
    if scene is None:
        pytest.skip("stage has no gprims (checked by the refusal test)")
    for mesh in scene.meshes:
        assert mesh.triangle_count > 0
        assert mesh.triangles.max() < mesh.points.shape[1]
        assert mesh.material_path is None or mesh.material_path in scene.materials
    assert [m.prim_id for m in scene.meshes] == list(range(1, len(scene.meshes) + 1))


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_every_visible_light_is_synced(stage_path):
    require_assets(stage_path)
    stage, scene = synced(stage_path)
    if scene is None:
        pytest.skip("stage has no gprims (checked by the refusal test)")
    time = Usd.TimeCode(scene.frame)
    expected = [
        str(p.GetPath())
        for p in stage.Traverse(Usd.TraverseInstanceProxies())
        if p.GetTypeName() in LIGHT_SCHEMAS
        and UsdGeom.Imageable(p).ComputeVisibility(time) != UsdGeom.Tokens.invisible
    ]
    assert [light.path for light in scene.lights] == expected
    for light in scene.lights:
        assert light.light_link.shape == (scene.prim_id_count,)


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_report_lists_every_skipped_prim(stage_path):
    require_assets(stage_path)
    _stage, scene = synced(stage_path)
    if scene is None:
        pytest.skip("stage has no gprims (checked by the refusal test)")
    text = format_scene_report(scene_report(scene))
    for skipped in scene.skipped:
        assert skipped.path in text
