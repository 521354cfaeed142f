"""A stage without a camera or lights works out of the box (issue 14).

Every command authors a framing camera and a default rig (a dome and a key)
into the shot's lighting layer when the stage has none, as usdview and
usdrecord frame and light such assets; the shot's own layers are never
written.  The framing is checked with pxr's own camera model (Gf.Camera's
frustum), not ours: every vertex of every synced mesh projects inside the
image.  The usd-wg test assets - no cameras, no lights, odd topology - go
through info, render, bake and preview with nothing written by hand.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from lightspeed.cli import main
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.image_metrics import read_exr_rgba
from lightspeed.lighting_layer import lighting_layer_path
from lightspeed.shot_defaults import (DOME_LIGHT, FRAMING_CAMERA, KEY_LIGHT, RIG_ROOT,
                                      framing_camera, open_shot)

from test_usd_wg_stages_sync import ASSETS, STAGES, require_assets, stage_ids

RES = (32, 24)
SMALL = ["--res", f"{RES[0]}x{RES[1]}", "--samples", "1", "--light-samples", "1"]


def run(capsys, *argv: str) -> dict:
    code = main([*argv, "--json"])
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == (0 if report["ok"] else 1)
    return report


def write_stage(path: Path, body: str, up_axis: str = "Y") -> Path:
    path.write_text(f'#usda 1.0\n(\n    upAxis = "{up_axis}"\n)\n{body}')
    return path


BOX = '''def Mesh "Box" {
    int[] faceVertexCounts = [4, 4, 4, 4, 4, 4]
    int[] faceVertexIndices = [0, 1, 3, 2, 2, 3, 7, 6, 6, 7, 5, 4, 4, 5, 1, 0, 1, 5, 7, 3,
                               4, 0, 2, 6]
    point3f[] points = [(-2, -1, -0.5), (2, -1, -0.5), (-2, 1, -0.5), (2, 1, -0.5),
                        (-2, -1, 0.5), (2, -1, 0.5), (-2, 1, 0.5), (2, 1, 0.5)]
}
'''


def projected(stage: Usd.Stage, camera_path: str, points: np.ndarray,
              frame: float = 0.0) -> np.ndarray:
    """Normalized device coordinates (x, y in -1..1 inside the image) and
    depth of ``points`` through pxr's model of the USD camera."""
    camera = UsdGeom.Camera(stage.GetPrimAtPath(camera_path)).GetCamera(Usd.TimeCode(frame))
    frustum = camera.frustum
    matrix = frustum.ComputeViewMatrix() * frustum.ComputeProjectionMatrix()
    m = np.array(matrix, np.float64)
    homogeneous = np.c_[points, np.ones(len(points))] @ m
    return homogeneous[:, :3] / homogeneous[:, 3:4]


def scene_points(scene) -> np.ndarray:
    """Every vertex a triangle of a synced mesh uses, at every motion time."""
    rows = [mesh.points[:, np.unique(mesh.triangles)].reshape(-1, 3) for mesh in scene.meshes
            if len(mesh.triangles)]
    return np.concatenate(rows) if rows else np.zeros((0, 3))


# -------------------------------------------------------------- framing

@pytest.mark.parametrize("up_axis", ["Y", "Z"])
@pytest.mark.parametrize("aspect", [2.0, 0.5])
def test_framing_camera_sees_every_corner_of_the_bounds(up_axis, aspect):
    bounds = Gf.Range3d(Gf.Vec3d(-2, -1, -0.5), Gf.Vec3d(2, 1, 0.5))
    camera = framing_camera(bounds, up_axis, aspect)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, up_axis)
    prim = UsdGeom.Camera.Define(stage, "/Cam")
    prim.CreateFocalLengthAttr(camera.focal_length)
    prim.CreateHorizontalApertureAttr(camera.horizontal_aperture)
    prim.CreateVerticalApertureAttr(camera.vertical_aperture)
    prim.CreateClippingRangeAttr(Gf.Vec2f(*camera.clipping_range))
    prim.MakeMatrixXform().Set(camera.transform)
    corners = np.array([list(bounds.GetCorner(i)) for i in range(8)])
    ndc = projected(stage, "/Cam", corners)
    assert np.all(np.abs(ndc[:, :2]) < 1.0)
    assert np.all(np.abs(ndc[:, 2]) < 1.0)  # inside the clipping range
    # Tight: the box fills the image along one axis, less the margin.
    assert np.abs(ndc[:, :2]).max() > 0.9
    assert camera.horizontal_aperture / camera.vertical_aperture == pytest.approx(aspect)


def test_framing_camera_looks_from_the_front_right_and_above_for_either_up_axis():
    bounds = Gf.Range3d(Gf.Vec3d(-1, -1, -1), Gf.Vec3d(1, 1, 1))
    y_up = framing_camera(bounds, "Y", 1.0).eye
    z_up = framing_camera(bounds, "Z", 1.0).eye
    # Y up: the front is +Z, above is +Y.  Z up: the front is -Y, above is +Z.
    assert y_up[2] > 0 and y_up[1] > 0 and y_up[0] > 0
    assert z_up[1] < 0 and z_up[2] > 0 and z_up[0] > 0
    # 30 degrees right of the front, 20 above the horizon.
    assert math.degrees(math.atan2(y_up[0], y_up[2])) == pytest.approx(30.0)
    assert math.degrees(math.asin(z_up[2] / z_up.GetLength())) == pytest.approx(20.0)


@pytest.mark.parametrize("up_axis", ["Y", "Z"])
def test_framing_camera_keeps_the_stage_up_axis_up_in_the_image(up_axis, tmp_path):
    stage_path = write_stage(tmp_path / "box.usda", BOX, up_axis)
    shot = open_shot(str(stage_path), resolution=RES)
    up = np.array([0.0, 1.0, 0.0]) if up_axis == "Y" else np.array([0.0, 0.0, 1.0])
    base = np.zeros(3)
    ndc = projected(shot.stage, FRAMING_CAMERA, np.array([base, base + 0.5 * up]))
    assert ndc[1, 1] > ndc[0, 1]  # the world's up is the image's up
    assert ndc[1, 0] == pytest.approx(ndc[0, 0], abs=1e-9)


# ----------------------------------------------------- lighting layer

def test_defaults_go_into_the_lighting_layer_and_the_shot_is_never_written(tmp_path):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    before = stage_path.read_bytes()
    shot = open_shot(str(stage_path), resolution=RES)
    assert stage_path.read_bytes() == before
    assert shot.lighting_layer == lighting_layer_path(str(stage_path))
    assert shot.camera_path == FRAMING_CAMERA and shot.framing_camera
    assert shot.authored == [FRAMING_CAMERA, DOME_LIGHT, KEY_LIGHT]
    layer = Sdf.Layer.FindOrOpen(shot.lighting_layer)
    assert layer.GetPrimAtPath(FRAMING_CAMERA).typeName == "Camera"
    assert layer.GetPrimAtPath(DOME_LIGHT).typeName == "DomeLight"
    assert layer.GetPrimAtPath(KEY_LIGHT).typeName == "DistantLight"
    # A second open finds them there and authors nothing.
    again = open_shot(str(stage_path), resolution=RES)
    assert again.authored == [] and again.camera_path == FRAMING_CAMERA
    assert again.default_lights == [DOME_LIGHT, KEY_LIGHT]


def test_the_default_rig_is_ordinary_usdlux_lights_a_command_can_edit(tmp_path, capsys):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    out = tmp_path / "p.exr"
    lit = run(capsys, "preview", str(stage_path), *SMALL, "--out", str(out))
    assert lit["ok"], lit
    brighter = run(capsys, "preview", str(stage_path), *SMALL, "--out", str(tmp_path / "q.exr"),
                   "--set", f"{KEY_LIGHT}.inputs:intensity=12", "--set",
                   f"{DOME_LIGHT}.inputs:intensity=0")
    assert brighter["ok"], brighter
    base, edited = read_exr_rgba(str(out)), read_exr_rgba(str(tmp_path / "q.exr"))
    covered = base[..., 3] > 0.99
    assert covered.any()
    # Where the key reaches, four times its illuminance without the dome
    # is brighter; in its shadow only the dome lit it, so it goes dark.
    assert edited[..., :3][covered].max() > base[..., :3][covered].max()
    assert edited[..., :3][covered].min() < base[..., :3][covered].min() + 1e-6


def test_default_lights_none_renders_the_stage_unlit_and_authors_no_rig(tmp_path, capsys):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    report = run(capsys, "render", str(stage_path), *SMALL, "--default-lights", "none",
                 "--out", str(tmp_path / "r.exr"))
    assert report["ok"], report
    assert report["defaults"]["default_lights"] == []
    assert report["lights"] == []
    assert np.all(read_exr_rgba(str(tmp_path / "r.exr"))[..., :3] == 0.0)
    layer = Sdf.Layer.FindOrOpen(lighting_layer_path(str(stage_path)))
    assert layer.GetPrimAtPath(FRAMING_CAMERA) and not layer.GetPrimAtPath(RIG_ROOT)


def test_default_lights_none_also_turns_off_a_rig_authored_before(tmp_path, capsys):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    assert run(capsys, "info", str(stage_path))["defaults"]["default_lights"]
    report = run(capsys, "info", str(stage_path), "--default-lights", "none")
    assert report["scene"]["lights"] == []
    layer = Sdf.Layer.FindOrOpen(lighting_layer_path(str(stage_path)))
    assert layer.GetPrimAtPath(KEY_LIGHT)  # kept for the next command


def test_a_rig_the_user_deleted_stays_deleted(tmp_path):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    path = open_shot(str(stage_path)).lighting_layer
    layer = Sdf.Layer.FindOrOpen(path)
    del layer.GetPrimAtPath("/LightspeedDefaults").nameChildren["Lights"]
    layer.Save()
    shot = open_shot(str(stage_path))
    assert shot.authored == [] and shot.default_lights == []


def test_a_stage_with_its_own_lights_gets_no_rig(tmp_path):
    stage_path = write_stage(tmp_path / "box.usda", BOX + 'def SphereLight "Lamp" {}\n')
    shot = open_shot(str(stage_path))
    assert shot.authored == [FRAMING_CAMERA] and shot.default_lights == []


def test_the_shots_own_camera_wins_over_a_framing_camera_kept_from_before(tmp_path):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    assert open_shot(str(stage_path)).camera_path == FRAMING_CAMERA
    stage_path.write_text(stage_path.read_text() + 'def Camera "ShotCam" {}\n')
    shot = open_shot(str(stage_path))
    assert shot.camera_path == "/ShotCam" and not shot.framing_camera


def test_camera_option_overrides_the_framing_camera(tmp_path, capsys):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    framed = run(capsys, "info", str(stage_path))
    assert framed["scene"]["camera"]["path"] == FRAMING_CAMERA
    stage_path.write_text(stage_path.read_text() + 'def Camera "Other" {}\n'
                          'def Camera "Chosen" {\n    float focalLength = 20\n}\n')
    report = run(capsys, "info", str(stage_path), "--camera", "/Chosen")
    assert report["scene"]["camera"]["path"] == "/Chosen"
    assert not report["defaults"]["framing_camera"]
    missing = run(capsys, "info", str(stage_path), "--camera", "/Nope")
    assert not missing["ok"] and "/Nope" in missing["error"]


def test_an_unwritable_lighting_layer_keeps_the_defaults_for_the_command_and_warns(tmp_path):
    from lightspeed.specialize.diagnostics import Diagnostics

    stage_path = write_stage(tmp_path / "box.usda", BOX)
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the lighting layer's folder would be")
    diagnostics = Diagnostics()
    shot = open_shot(str(stage_path), lighting_layer=str(blocker / "box.lighting.usda"),
                     diagnostics=diagnostics)
    assert shot.lighting_layer is None
    assert shot.camera_path == FRAMING_CAMERA and shot.default_lights  # still in the stage
    [warning] = diagnostics.by_category("lighting-layer")
    assert "this command only" in warning.message
    assert sync_stage(shot.stage, camera_path=shot.camera_path).lights


def test_text_output_names_the_framing_camera_and_default_lights(tmp_path, capsys):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    assert main(["info", str(stage_path)]) == 0
    out = capsys.readouterr().out
    assert f"framing camera {FRAMING_CAMERA}" in out
    assert DOME_LIGHT in out and KEY_LIGHT in out
    assert lighting_layer_path(str(stage_path)) in out


# --------------------------------------------------- usd-wg, end to end

@pytest.fixture(scope="module")
def usd_wg_copy(tmp_path_factory):
    """The usd-wg assets copied aside: the commands write lighting layers
    and bakes beside each stage, and the shared folder stays untouched."""
    if not STAGES:
        return None
    target = tmp_path_factory.mktemp("usd-wg")
    shutil.copytree(ASSETS, target, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("*.lighting.usda", "*.lightspeed*"))
    return target


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_usd_wg_stage_goes_through_every_command_framed_and_lit(stage_path, usd_wg_copy,
                                                                capsys):
    require_assets(stage_path)
    stage = usd_wg_copy / stage_path.relative_to(ASSETS)
    out = stage.parent
    reports = {
        "info": run(capsys, "info", str(stage), "--res", f"{RES[0]}x{RES[1]}"),
        "render": run(capsys, "render", str(stage), *SMALL, "--out", str(out / "r.exr")),
        "bake": run(capsys, "bake", str(stage), *SMALL),
        "preview": run(capsys, "preview", str(stage), *SMALL, "--no-bake",
                       "--out", str(out / "p.exr")),
    }
    for command, report in reports.items():
        assert report["ok"], (command, report.get("error"))
        assert report["defaults"]["camera"] or report["camera"], command
    defaults = reports["render"]["defaults"]
    camera = reports["render"]["camera"]
    with_lights = Usd.Stage.Open(str(stage))
    own_lights = [p for p in with_lights.Traverse() if p.HasAPI(UsdLux.LightAPI)]
    if not own_lights:
        assert defaults["default_lights"] == [DOME_LIGHT, KEY_LIGHT]

    # Framed: every vertex of every synced mesh inside the image.
    shot = open_shot(str(stage), resolution=RES)
    scene = sync_stage(shot.stage, camera_path=shot.camera_path, resolution=RES)
    points = scene_points(scene)
    if defaults["framing_camera"] and len(points):
        ndc = projected(shot.stage, camera, points, scene.frame)
        assert np.all(np.abs(ndc[:, :2]) <= 1.0), np.abs(ndc[:, :2]).max()
        assert np.all(np.abs(ndc[:, 2]) < 1.0)  # between the clipping planes

    # Lit: no black image, and lit wherever geometry covers a pixel.
    for image in (read_exr_rgba(str(out / "r.exr")), read_exr_rgba(str(out / "p.exr"))):
        assert np.isfinite(image).all()
        assert image[..., :3].max() > 0.0
        covered = image[..., 3] > 0.5
        if covered.any():
            assert image[..., :3][covered].mean() > 0.0


def test_a_command_refused_by_its_checks_writes_no_lighting_layer(tmp_path, capsys):
    stage_path = write_stage(tmp_path / "box.usda", BOX)
    report = run(capsys, "render", str(stage_path), *SMALL, "--display", "No Such Display",
                 "--out", str(tmp_path / "r.exr"))
    assert not report["ok"] and "--display" in report["error"]
    assert not Path(lighting_layer_path(str(stage_path))).exists()
