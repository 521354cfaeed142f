"""`lightspeed specialize`: the specializing compiler over a whole stage,
writing the dynamic GLSL and the paper-style statistics."""
from __future__ import annotations

import os
import json
from pathlib import Path

from lightspeed.cli import main

from stage_factory import add_light, add_quad, add_top_camera, new_stage, preview_material


def stage_with_two_materials(tmp_path: Path) -> Path:
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 2.0, (8, 8))
    add_quad(stage, "/World/A", 1.0, material=preview_material(
        stage, "/World/Looks/Red", diffuseColor=(0.8, 0.1, 0.1), roughness=0.4))
    add_quad(stage, "/World/B", 1.0, center=(2, 0), material=preview_material(
        stage, "/World/Looks/Coat", diffuseColor=(0.2, 0.2, 0.8), clearcoat=1.0))
    add_light(stage, "sphere", "/World/Bulb", (0, 0, 2), radius=0.2)
    add_light(stage, "rect", "/World/Key", (1, 0, 3))
    stage.Save()
    return tmp_path / "shot.usda"


def run(capsys, *args):
    code = main([*args, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_specialize_writes_one_shader_per_material_and_light_kind(tmp_path, capsys):
    shot = stage_with_two_materials(tmp_path)
    code, report = run(capsys, "specialize", str(shot), "--out", str(tmp_path / "glsl"))
    assert code == 0
    assert sorted(report["light_variants"]) == ["rect_k4", "sphere_k4"]
    names = sorted(Path(p).relative_to(tmp_path / "glsl").as_posix() for p in report["outputs"])
    assert names == sorted(f"World_Looks_{m}/{k}.frag" for m in ("Coat", "Red")
                           for k in ("ambient", "rect_k4", "sphere_k4"))
    for path in report["outputs"]:
        assert Path(path).read_text().startswith("#version 430 core")
    for m in report["materials"]:
        assert m["ops_total"] == m["ops_static"] + m["ops_dynamic"] + m["ops_dead"]
        assert m["cached_scalars"] >= m["cached_channels"] > 0
        assert set(m["glsl_bytes"]) == {"ambient", "rect_k4", "sphere_k4"}


def test_editable_roughness_is_reported_per_material(tmp_path, capsys):
    shot = stage_with_two_materials(tmp_path)
    _, light_only = run(capsys, "specialize", str(shot), "--out", str(tmp_path / "a"))
    _, rough = run(capsys, "specialize", str(shot), "--edit", "*.inputs:roughness",
                   "--out", str(tmp_path / "b"))
    by_name = {m["material"]: m for m in rough["materials"]}
    assert by_name["/World/Looks/Red"]["parameters"] == ["/World/Looks/Red/Surface.inputs:roughness"]
    before = {m["material"]: m["ops_dynamic"] for m in light_only["materials"]}
    assert by_name["/World/Looks/Red"]["ops_dynamic"] > before["/World/Looks/Red"]


def test_a_glob_that_matches_nothing_warns(tmp_path, capsys):
    shot = stage_with_two_materials(tmp_path)
    code, report = run(capsys, "specialize", str(shot), "--edit", "*.inputs:sheen",
                       "--out", str(tmp_path / "glsl"))
    assert code == 0
    assert any("*.inputs:sheen" in w and "matches no material parameter" in w
               for w in report["warnings"])


def test_material_option_limits_the_output_and_measure_times_the_shaders(tmp_path, capsys):
    shot = stage_with_two_materials(tmp_path)
    code, report = run(capsys, "specialize", str(shot), "--material", "/World/Looks/Red",
                       "--measure", "256", "--out", str(tmp_path / "glsl"))
    assert code == 0
    (material,) = report["materials"]
    assert material["material"] == "/World/Looks/Red"
    for timing in material["timings_ms"].values():
        assert timing["compile"] > 0 and timing["shade"] > 0
    assert report["gl_renderer"]


def test_generated_glsl_does_not_depend_on_the_hash_seed(tmp_path):
    """A bake stores its GLSL and a later process regenerates and compares it:
    the source must not follow set iteration order (a textured dome's
    sampling tables once did)."""
    import subprocess
    import sys

    from lightspeed.demo_stage import build_demo_stage

    shot = build_demo_stage(tmp_path / "demo")
    script = (
        "import hashlib, sys\n"
        "from lightspeed.delegate.scene_sync import sync_stage\n"
        "from lightspeed.bake.specialization import specialize_scene, light_variants, "
        "generate_shaders\n"
        "from lightspeed.specialize.diagnostics import Diagnostics\n"
        "scene = sync_stage(sys.argv[1], resolution=(8, 6), motion_samples=1)\n"
        "d = Diagnostics()\n"
        "variants = [v for v in light_variants(scene, 2, d) if v.key.startswith('dome')]\n"
        "spec = specialize_scene(scene, [], diagnostics=d)[0]\n"
        "generate_shaders(spec, variants)\n"
        "print(hashlib.sha1(''.join(s.source for s in spec.shaders.values()).encode())"
        ".hexdigest())\n")
    digests = set()
    for seed in ("1", "2", "3"):
        proc = subprocess.run([sys.executable, "-c", script, str(shot)], capture_output=True,
                              text=True, timeout=300, env={**os.environ, "PYTHONHASHSEED": seed})
        assert proc.returncode == 0, proc.stderr
        digests.add(proc.stdout.strip())
    assert len(digests) == 1


def test_the_text_table_prints_whole_material_paths_in_aligned_columns(tmp_path, capsys):
    long_path = "/World/Looks/Library_Of_Painted_Metals/Clearcoat_Variant_Number_07"
    assert len(long_path) > 34  # once cut to 34 characters
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 2.0, (8, 8))
    add_quad(stage, "/World/A", 1.0, material=preview_material(stage, long_path, roughness=0.4))
    add_quad(stage, "/World/B", 1.0, center=(2, 0), material=preview_material(
        stage, "/World/Looks/Red", diffuseColor=(0.8, 0.1, 0.1)))
    add_light(stage, "sphere", "/World/Bulb", (0, 0, 2), radius=0.2)
    stage.Save()
    assert main(["specialize", str(tmp_path / "shot.usda"), "--out", str(tmp_path / "glsl")]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = next(line for line in lines if line.startswith("material "))
    rows = [line for line in lines if line.startswith("/World/Looks/")]
    assert sorted(row.split()[0] for row in rows) == sorted([long_path, "/World/Looks/Red"])
    assert {len(row) for row in rows} == {len(header)}  # every column lines up
