"""The `lightspeed` commands: their outputs, their JSON contract, and how they
fail on bad input (one clear line naming the file, prim or attribute; nothing
half-written)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image
from pxr import Gf, UsdGeom

from lightspeed.bake.image_output import read_exr_parts
from lightspeed.cli import main

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

RES = "8x8"


def small_stage(tmp_path: Path, name: str = "shot.usda", camera: bool = True):
    stage = new_stage(tmp_path / name)
    if camera:
        add_top_camera(stage, 2.0, (8, 8))
    add_quad(stage, "/World/Ground", 5.0, material=lambert_material(stage, "/World/Looks/G"))
    add_light(stage, "distant", "/World/Sun", (0, 0, 5), angle=0.0, intensity=math.pi,
              specular=0.0)
    return stage


def run_json(capsys, *args) -> tuple[int, dict]:
    code = main([*args, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, "exactly one JSON object on stdout"
    return code, json.loads(out[0])


def error_line(capsys, *args) -> tuple[int, str]:
    code = main(list(args))
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1, err
    return code, err[0]


# ------------------------------------------------------------------ render

def test_render_json_reports_ok_seconds_and_the_files_it_wrote(tmp_path, capsys):
    small_stage(tmp_path).Save()
    out = tmp_path / "frame.exr"
    code, report = run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--samples", "2", "--out", str(out))
    assert code == 0 and report["ok"] is True
    assert report["seconds"] > 0
    assert report["outputs"] == [str(out), str(tmp_path / "frame.png")]
    assert all(Path(p).is_file() for p in report["outputs"])
    assert report["resolution"] == [8, 8]


def test_render_exr_has_beauty_aov_and_light_parts(tmp_path, capsys):
    small_stage(tmp_path).Save()
    out = tmp_path / "frame.exr"
    run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES, "--samples", "1",
             "--out", str(out))
    parts = read_exr_parts(str(out))
    assert set(parts) == {"beauty", "depth", "normal", "primId", "light:Sun"}
    assert set(parts["beauty"]) == {"R", "G", "B", "A"}
    assert parts["primId"]["id"].dtype == np.uint32
    # albedo 0.5 under irradiance pi: radiance 0.5 everywhere.
    assert np.allclose(parts["beauty"]["R"], 0.5, rtol=1e-4)
    assert np.allclose(parts["light:Sun"]["R"], parts["beauty"]["R"])
    assert np.allclose(parts["depth"]["Z"], 20.0, rtol=1e-5)


def test_render_png_is_the_beauty_through_the_ocio_display(tmp_path, capsys):
    import PyOpenColorIO as ocio

    small_stage(tmp_path).Save()
    code, report = run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--samples", "1", "--out", str(tmp_path / "f.exr"))
    png = np.asarray(Image.open(tmp_path / "f.png"))
    assert png.shape == (8, 8, 3) and png.dtype == np.uint8
    config = ocio.Config.CreateFromFile(os.environ.get("OCIO") or "ocio://default")
    cpu = config.getProcessor(ocio.DisplayViewTransform(
        src="lin_rec709_scene", display=report["display"], view=report["view"])).getDefaultCPUProcessor()
    pixel = np.array([[0.5, 0.5, 0.5]], np.float32)
    cpu.applyRGB(pixel)
    assert np.allclose(png[4, 4], np.round(np.clip(pixel[0], 0, 1) * 255), atol=1)


def test_same_settings_and_seed_give_identical_images(tmp_path, capsys):
    stage = small_stage(tmp_path)
    add_light(stage, "sphere", "/World/Bulb", (0.3, 0.2, 0.7), radius=0.2, intensity=3.0)
    stage.Save()
    for name in ("a", "b"):
        run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES, "--samples", "2",
                 "--seed", "3", "--out", str(tmp_path / f"{name}.exr"))
    a, b = read_exr_parts(str(tmp_path / "a.exr")), read_exr_parts(str(tmp_path / "b.exr"))
    for channel in "RGBA":
        assert np.array_equal(a["beauty"][channel], b["beauty"][channel])


def test_a_failed_write_keeps_the_previous_render_and_leaves_no_temp_file(tmp_path, capsys,
                                                                          monkeypatch):
    import OpenEXR

    small_stage(tmp_path).Save()
    out = tmp_path / "frame.exr"
    out.write_bytes(b"previous good render")

    def broken_write(self, path):
        Path(path).write_bytes(b"half")
        raise OSError(28, "No space left on device", path)

    monkeypatch.setattr(OpenEXR.File, "write", broken_write)
    code = main(["render", str(tmp_path / "shot.usda"), "--res", RES, "--samples", "1",
                 "--out", str(out)])
    assert code == 1
    assert out.read_bytes() == b"previous good render"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame.exr", "shot.usda"]


def test_running_out_of_memory_unforeseen_is_still_one_line(tmp_path, capsys, monkeypatch):
    # The memory estimates refuse what they foresee; whatever they miss must
    # still end as the contract says, not as a traceback.
    import lightspeed.bake.reference_render as reference_render

    def exhausted(*args, **kwargs):
        raise MemoryError("Unable to allocate 2.33 TiB for an array")

    small_stage(tmp_path).Save()
    monkeypatch.setattr(reference_render, "render_reference", exhausted)
    code, line = error_line(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--out", str(tmp_path / "f.exr"))
    assert code == 1
    assert line == ("lightspeed render: error: out of memory (Unable to allocate 2.33 TiB for "
                    "an array); lower --res, --samples or --light-samples")
    code, report = run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES)
    assert code == 1 and report["ok"] is False and report["error"].startswith("out of memory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shot.usda"]


def test_missing_texture_warns_and_still_renders(tmp_path, capsys):
    from test_reference_render import textured_ground

    textured_ground(tmp_path, file_name="gone.png", write=False).Save()
    code, report = run_json(capsys, "render", str(tmp_path / "tex.usda"), "--res", RES,
                            "--samples", "1", "--out", str(tmp_path / "f.exr"))
    assert code == 0
    assert any("gone.png" in w for w in report["warnings"])


# ------------------------------------------------------------- bad input

def test_missing_stage_is_one_error_line_naming_the_file(tmp_path, capsys):
    code, line = error_line(capsys, "render", str(tmp_path / "nope.usda"))
    assert code == 1 and str(tmp_path / "nope.usda") in line


def test_missing_stage_in_json_mode_reports_ok_false(tmp_path, capsys):
    code, report = run_json(capsys, "render", str(tmp_path / "nope.usda"))
    assert code == 1 and report["ok"] is False and "nope.usda" in report["error"]
    assert report["outputs"] == []


def test_unparsable_layer_names_the_file(tmp_path, capsys):
    bad = tmp_path / "broken.usda"
    bad.write_text("#usda 1.0\ndef Mesh \"M\" {\n  point3f[] points = [(0, 0\n")
    code, line = error_line(capsys, "info", str(bad))
    assert code == 1 and "broken.usda" in line


def test_missing_sublayer_names_the_missing_layer(tmp_path, capsys):
    stage = small_stage(tmp_path)
    stage.GetRootLayer().subLayerPaths.append("./lighting_missing.usda")
    stage.Save()
    code, line = error_line(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES)
    assert code == 1 and "lighting_missing.usda" in line


def test_stage_without_camera_renders_through_a_framing_camera_it_names(tmp_path, capsys):
    small_stage(tmp_path, camera=False).Save()
    code, report = run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--samples", "1", "--out", str(tmp_path / "f.exr"))
    assert code == 0, report
    assert report["camera"] == "/LightspeedDefaults/FramingCamera"
    assert report["defaults"]["framing_camera"]
    assert report["defaults"]["lighting_layer"] == str(tmp_path / "shot.lighting.usda")


def test_camera_option_naming_a_non_camera_prim_names_it(tmp_path, capsys):
    small_stage(tmp_path).Save()
    code, line = error_line(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--camera", "/World/Ground")
    assert code == 1 and "/World/Ground" in line


def test_nan_attribute_is_an_error_naming_the_attribute(tmp_path, capsys):
    stage = small_stage(tmp_path)
    stage.GetPrimAtPath("/World/Sun").GetAttribute("inputs:intensity").Set(float("nan"))
    stage.Save()
    code, line = error_line(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES)
    assert code == 1 and "/World/Sun.inputs:intensity" in line


def test_nan_point_is_an_error_naming_the_points_attribute(tmp_path, capsys):
    stage = small_stage(tmp_path)
    mesh = UsdGeom.Mesh.Get(stage, "/World/Ground")
    pts = list(mesh.GetPointsAttr().Get())
    pts[1] = Gf.Vec3f(float("nan"), 0, 0)
    mesh.GetPointsAttr().Set(pts)
    stage.Save()
    code, line = error_line(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES)
    assert code == 1 and "/World/Ground.points" in line


def test_empty_stage_renders_its_background_with_a_warning_naming_it(tmp_path, capsys):
    stage = new_stage(tmp_path / "empty.usda")
    add_top_camera(stage, 2.0, (8, 8))
    stage.Save()
    code, report = run_json(capsys, "render", str(tmp_path / "empty.usda"), "--res", RES,
                            "--samples", "1", "--out", str(tmp_path / "e.exr"))
    assert code == 0, report
    assert any("nothing to render" in w and "empty.usda" in w for w in report["warnings"])


def test_info_reports_unsupported_prims_by_path_and_render_still_succeeds(tmp_path, capsys):
    stage = small_stage(tmp_path)
    curves = UsdGeom.BasisCurves.Define(stage, "/World/Hair")
    curves.CreatePointsAttr([(0, 0, 0), (0, 0, 1), (0, 1, 1), (1, 1, 1)])
    curves.CreateCurveVertexCountsAttr([4])
    stage.Save()
    code, report = run_json(capsys, "info", str(tmp_path / "shot.usda"))
    assert code == 0
    assert "/World/Hair" in [s["path"] for s in report["scene"]["skipped"]]
    code, report = run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--samples", "1", "--out", str(tmp_path / "f.exr"))
    assert code == 0


def test_degenerate_triangles_are_skipped_and_counted(tmp_path, capsys):
    stage = small_stage(tmp_path)
    sliver = UsdGeom.Mesh.Define(stage, "/World/Sliver")
    sliver.CreatePointsAttr([(0, 0, 1), (1, 0, 1), (2, 0, 1), (0, 1, 1)])
    sliver.CreateFaceVertexCountsAttr([3, 3])
    sliver.CreateFaceVertexIndicesAttr([0, 1, 2, 0, 1, 3])  # the first is collinear
    stage.Save()
    code, report = run_json(capsys, "render", str(tmp_path / "shot.usda"), "--res", RES,
                            "--samples", "1", "--out", str(tmp_path / "f.exr"))
    assert code == 0
    assert any("/World/Sliver" in w and "1 zero-area triangles skipped" in w
               for w in report["warnings"])


# ------------------------------------------------------------ other commands

def test_info_prints_what_was_synced(tmp_path, capsys):
    small_stage(tmp_path).Save()
    assert main(["info", str(tmp_path / "shot.usda")]) == 0
    text = capsys.readouterr().out
    assert "/World/Camera" in text and "distant" in text


def test_demo_builds_the_shot_renders_it_and_runs_a_preview_session(tmp_path, capsys):
    out = tmp_path / "demo"
    code, report = run_json(capsys, "demo", "--out", str(out), "--res", "32x18", "--samples", "1",
                            "--light-samples", "1")
    assert code == 0
    # seconds: the command's wall time; the preview's phases under their own key.
    assert isinstance(report["seconds"], float)
    assert set(report["preview"]["phase_seconds"]) == {"bake", "open"}
    names = [Path(p).name for p in report["outputs"]]
    assert names[:3] == ["shot.usda", "shot.exr", "shot.png"]
    parts = read_exr_parts(str(out / "shot.exr"))
    assert len([p for p in parts if p.startswith("light:")]) == 8
    assert not [w for w in report["warnings"] if "NaN" in w]
    # The scripted session: every kind of edit, each timed at every level.
    edits = report["preview"]["edits"]
    labels = " ".join(e["edit"] for e in edits)
    for kind in ("intensity", "colour", "moved", "cone", "added", "removed", "material"):
        assert kind in labels
    assert all(set(e["seconds"]) == {"coarse", "half", "pixel", "final"} for e in edits)
    assert names[3:] == [f"preview_{i + 1:02d}.png" for i in range(len(edits))]
    assert (out / "shot.lightspeed.usda").is_file()


def test_plugin_path_points_at_a_plug_info(capsys):
    assert main(["plugin-path"]) == 0
    path = capsys.readouterr().out.strip()
    assert (Path(path) / "plugInfo.json").is_file()


def test_installed_command_runs_and_json_mode_draws_no_progress(tmp_path):
    small_stage(tmp_path).Save()
    exe = Path(sys.executable).with_name("lightspeed")
    proc = subprocess.run([str(exe), "render", str(tmp_path / "shot.usda"), "--res", RES,
                           "--samples", "1", "--out", str(tmp_path / "f.exr"), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["ok"] is True
    assert "[" not in proc.stderr  # no progress bar
