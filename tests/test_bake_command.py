"""`lightspeed bake`: the bake layer and assets beside the stage, the
figures it reports, staleness, the CPU preview, and how it fails on bad
input (one line naming the file, prim or setting; nothing half-written)."""
from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdLux

from lightspeed.bake.image_output import read_exr_parts
from lightspeed.cli import main

from bake_scenes import oracle_shot
from stage_factory import add_light, add_top_camera, new_stage


def run_json(capsys, *args) -> tuple[int, dict]:
    code = main([*args, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, "exactly one JSON object on stdout"
    return code, json.loads(out[0])


def error_line(capsys, *args) -> str:
    code = main(list(args))
    assert code == 1
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1, err
    return err[0]


@pytest.fixture()
def shot(tmp_path) -> Path:
    return oracle_shot(tmp_path, resolution=(16, 12))


def bake(capsys, shot, *extra):
    return run_json(capsys, "bake", str(shot), "--samples", "2", *extra)


def test_bake_writes_a_layer_and_its_assets_beside_the_stage(capsys, shot):
    code, report = bake(capsys, shot)
    assert code == 0 and report["ok"] and report["previous"] == "new"
    layer = shot.with_name("oracle.lightspeed.usda")
    assert report["layer"] == str(layer) and report["outputs"][0] == str(layer)
    folder = Path(report["outputs"][1])
    assert folder.parent == shot.with_name("oracle.lightspeed") and folder.is_dir()
    names = {Path(p).name for p in report["assets"]}
    assert {"dfb.exr", "ifb.exr", "shadow.exr", "graph.json", "ambient.frag"} <= names
    assert all(Path(p).is_file() for p in report["assets"])
    # Others can read what the bake wrote (not mkstemp's private mode).
    mask = os.umask(0)
    os.umask(mask)
    for path in [layer, folder, *map(Path, report["assets"])]:
        assert stat.S_IMODE(path.stat().st_mode) & 0o444 == 0o444 & ~mask
    # The layer sublayers into the shot without touching its prims.
    stage = Usd.Stage.Open(str(shot))
    stage.GetRootLayer().subLayerPaths.append(str(layer))
    assert stage.GetPrimAtPath(f"/Lightspeed/Bakes/{report['bake']}")
    assert stage.GetPrimAtPath("/World/Ball")


def test_bake_reports_the_papers_figures_consistently(capsys, shot):
    _, report = bake(capsys, shot)
    stats = report["stats"]
    assert stats["visibility_samples"] == 16 * 12 * 4
    assert stats["shading_samples"] <= stats["shading_samples_before_culling"]
    assert stats["shading_samples"] == (stats["surface_shading_samples"]
                                        + stats["background_shading_samples"])
    assert stats["ifb_entries"] <= stats["ifb_entries_before_coalescing"]
    for channels in stats["channels"].values():
        assert channels["dynamic_scalars"] >= channels["varying_scalars"] \
            >= channels["unique_scalars"]
        assert channels["recomputed_scalars"] >= 3  # at least the view vector
    assert stats["bytes_on_disk"] == sum(os.path.getsize(p) for p in report["assets"]) \
        + os.path.getsize(report["layer"])
    assert {"visibility", "shading_samples", "indirect_framebuffer", "deep_framebuffer",
            "glsl", "writing"} <= set(stats["seconds"])


def test_an_up_to_date_bake_is_kept_and_a_geometry_edit_makes_it_stale(capsys, shot):
    bake(capsys, shot)
    _, again = bake(capsys, shot, "--if-stale")
    assert again["previous"] == "fresh" and again["outputs"] == []
    stage = Usd.Stage.Open(str(shot))
    UsdGeom.Sphere(stage.GetPrimAtPath("/World/Bubble")).GetRadiusAttr().Set(0.5)
    stage.GetRootLayer().Save()
    _, rebaked = bake(capsys, shot, "--if-stale")
    assert rebaked["previous"] == "stale" and rebaked["outputs"]
    assert rebaked["changed_inputs"] == ["mesh:/World/Bubble"]
    assert any("stale" in w for w in rebaked["warnings"])


def test_a_light_edit_leaves_the_bake_up_to_date(capsys, shot):
    bake(capsys, shot)
    stage = Usd.Stage.Open(str(shot))
    UsdLux.SphereLight(stage.GetPrimAtPath("/World/Lights/Bulb")).GetIntensityAttr().Set(50.0)
    stage.GetRootLayer().Save()
    _, again = bake(capsys, shot, "--if-stale")
    assert again["previous"] == "fresh" and again["changed_inputs"] == []


def test_another_shading_rate_is_baked_beside_the_first(capsys, shot):
    _, first = bake(capsys, shot)
    _, second = bake(capsys, shot, "--shading-rate", "2")
    assert first["bake"] != second["bake"]
    assert Path(first["outputs"][1]).is_dir() and Path(second["outputs"][1]).is_dir()
    layer = Usd.Stage.Open(first["layer"])
    assert len(layer.GetPrimAtPath("/Lightspeed/Bakes").GetChildren()) == 2


def test_the_cpu_preview_at_per_sample_shading_equals_the_reference_render(capsys, shot,
                                                                          tmp_path):
    preview, reference = tmp_path / "preview.exr", tmp_path / "reference.exr"
    code, _ = bake(capsys, shot, "--shading-rate", "0.5", "--cpu-preview", str(preview))
    assert code == 0
    code, _ = run_json(capsys, "render", str(shot), "--samples", "2", "--no-shadows",
                       "--out", str(reference))
    assert code == 0
    mask = os.umask(0)
    os.umask(mask)
    for path in (preview, reference):  # readable by others, as umask allows
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    got, want = read_exr_parts(str(preview)), read_exr_parts(str(reference))
    assert set(got) == set(want)
    scale = max(np.abs(c).max() for c in want["beauty"].values())
    for part, channels in want.items():
        if part == "normal":  # the preview's is the interpolated normal
            continue
        for name, values in channels.items():
            if part == "depth":  # inf where nothing is hit
                np.testing.assert_array_equal(np.isinf(got[part][name]), np.isinf(values))
                values, got[part][name] = (np.where(np.isinf(v), 0, v)
                                           for v in (values, got[part][name]))
            np.testing.assert_allclose(got[part][name], values, rtol=1e-5, atol=1e-6 * scale,
                                       err_msg=f"{part}.{name}")


# ---------------------------------------------------------------- bad input

def test_a_camera_that_does_not_exist_is_named(capsys, shot):
    line = error_line(capsys, "bake", str(shot), "--camera", "/World/NoSuchCamera")
    assert "/World/NoSuchCamera" in line
    assert not shot.with_name("oracle.lightspeed.usda").exists()


def test_a_resolution_of_zero_is_refused(capsys, shot):
    line = error_line(capsys, "bake", str(shot), "--res", "0x12")
    assert "--res" in line and "'0x12'" in line


def test_an_unwritable_output_folder_is_named_and_nothing_is_left(capsys, shot, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the output folder should be")
    layer = blocker / "bakes" / "shot.lightspeed.usda"
    line = error_line(capsys, "bake", str(shot), "--samples", "1", "--out", str(layer))
    assert str(blocker) in line
    assert blocker.read_text().startswith("a file")


def test_a_stage_with_nothing_to_render_bakes_its_background(capsys, tmp_path):
    stage = new_stage(tmp_path / "empty.usda")
    add_top_camera(stage, 2.0, (8, 8))
    add_light(stage, "distant", "/World/Sun")
    stage.GetRootLayer().Save()
    code, report = run_json(capsys, "bake", str(tmp_path / "empty.usda"))
    assert code == 0, report
    assert report["stats"]["covered_pixels"] == 0
    assert any("nothing to render" in w and "empty.usda" in w for w in report["warnings"])


def test_geometry_outside_the_view_bakes_the_background_and_warns_naming_the_camera(
        capsys, tmp_path):
    stage = new_stage(tmp_path / "away.usda")
    add_top_camera(stage, 2.0, (8, 8))
    ball = UsdGeom.Sphere.Define(stage, "/World/Ball")
    ball.AddTranslateOp().Set(Gf.Vec3d(0, 0, 100))  # behind the camera
    stage.GetRootLayer().Save()
    code, report = run_json(capsys, "bake", str(tmp_path / "away.usda"))
    assert code == 0, report
    assert report["stats"]["covered_pixels"] == 0
    assert any("/World/Camera" in w and "sees no geometry" in w for w in report["warnings"])
