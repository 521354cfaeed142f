"""Every option is checked before the work (issue 14, item 4): a value a
command cannot use - a ``--camera`` that is not a camera, a ``--set`` the
preview cannot apply, a ``--display`` the OCIO config lacks, an output that
is the stage itself - is refused with exit status 1 and one line naming the
option and what was expected, before anything is synced, baked, compiled or
written: the folder holding the stage holds nothing new afterwards."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from lightspeed.cli import main

from stage_factory import write_ground_under_sun_and_bulb

RES = "8x8"


@pytest.fixture
def stage(tmp_path, monkeypatch) -> Path:
    """A ground quad under a sun and a bulb, alone in its folder, which is
    also the working directory (where default outputs go)."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "shot.usda"
    return write_ground_under_sun_and_bulb(path)


def refused_before_work(capsys, folder: Path, *args: str) -> str:
    """Run the command plain and with --json: both refuse (status 1, one
    line on stderr; one JSON object with ok false) and neither writes
    anything under ``folder``.  Returns the error message."""
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    assert main(list(args)) == 1
    captured = capsys.readouterr()
    assert len(captured.err.splitlines()) == 1, captured.err
    assert main([*args, "--json"]) == 1
    captured = capsys.readouterr()
    (line,) = captured.out.strip().splitlines()
    report = json.loads(line)
    assert report["ok"] is False and report["outputs"] == []
    assert captured.err.strip() == f"lightspeed {args[0]}: error: {report['error']}"
    after = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    assert after == before, "nothing written or rewritten: refused before the work"
    return report["error"]


def sampling(stage: Path, command: str) -> list[str]:
    """A command line on ``stage`` that would otherwise work quickly."""
    if command in ("info", "specialize"):
        return [command, str(stage)]
    return [command, str(stage), "--res", RES, "--samples", "1"]


# ----------------------------------------------------------------- --camera

CAMERA_COMMANDS = ["info", "render", "bake", "preview", "specialize"]


@pytest.mark.parametrize("command", CAMERA_COMMANDS)
def test_a_camera_option_naming_a_light_is_refused_naming_option_and_type(capsys, stage,
                                                                          command):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, command),
                                  "--camera", "/World/Sun")
    assert message == "--camera /World/Sun: /World/Sun is a DistantLight, not a Camera"


@pytest.mark.parametrize("command", CAMERA_COMMANDS)
def test_a_camera_option_naming_no_prim_is_refused(capsys, stage, command):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, command),
                                  "--camera", "/World/Nope")
    assert message == "--camera /World/Nope: no prim at /World/Nope on the stage " \
                      "(expected a camera)"


def test_a_camera_option_that_is_not_a_prim_path_is_refused(capsys, stage):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, "render"),
                                  "--camera", "World/Camera")
    assert message.startswith("--camera World/Camera: expected the absolute path of a camera")


def test_the_demo_refuses_a_camera_its_shot_lacks_before_building_the_shot(capsys, tmp_path):
    message = refused_before_work(capsys, tmp_path, "demo", "--out", str(tmp_path / "demo"),
                                  "--res", RES, "--samples", "1", "--camera", "/World/Nope")
    assert message.startswith("--camera /World/Nope: no prim at /World/Nope")
    assert not (tmp_path / "demo").exists()


# ----------------------------------------------------------- OCIO names

@pytest.mark.parametrize("command", ["render", "preview"])
def test_a_display_the_ocio_config_lacks_is_refused_before_rendering(capsys, stage, command):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, command),
                                  "--display", "Bogus")
    assert message.startswith("--display Bogus: not a display of the OCIO config ")
    assert "expected one of: " in message and "sRGB - Display" in message


@pytest.mark.parametrize("command", ["render", "preview"])
def test_a_view_the_display_lacks_is_refused_before_rendering(capsys, stage, command):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, command),
                                  "--view", "Bogus")
    assert message.startswith("--view Bogus: not a view of display ")
    assert "expected one of: " in message


def test_the_demo_refuses_an_unknown_display_before_building_the_shot(capsys, tmp_path):
    message = refused_before_work(capsys, tmp_path, "demo", "--out", str(tmp_path / "demo"),
                                  "--no-preview", "--display", "Bogus")
    assert message.startswith("--display Bogus: not a display")
    assert not (tmp_path / "demo").exists()


# ------------------------------------------------------- specialize, bench

def test_specialize_refuses_a_material_path_with_no_prim(capsys, stage):
    message = refused_before_work(capsys, stage.parent, "specialize", str(stage),
                                  "--material", "/World/Looks/Nope")
    assert message == "--material /World/Looks/Nope: no prim at /World/Looks/Nope on the " \
                      "stage (expected a material)"


def test_specialize_refuses_a_material_path_that_is_not_a_material(capsys, stage):
    message = refused_before_work(capsys, stage.parent, "specialize", str(stage),
                                  "--material", "/World/Ground")
    assert message == "--material /World/Ground: /World/Ground is a Mesh, not a Material"


BENCH = ["--samples", "1", "--shading-rate", "1", "--shadow-map", "16", "--edits", "1",
         "--drift-edits", "1", "--res", RES]


def test_bench_refuses_a_light_option_naming_a_mesh_before_the_reference_render(capsys,
                                                                              stage):
    message = refused_before_work(capsys, stage.parent, "bench", str(stage), "--out",
                                  str(stage.parent / "bench"), *BENCH, "--light", "/World/Ground")
    assert message.startswith("--light /World/Ground: /World/Ground is a Mesh, not a light")
    assert not (stage.parent / "bench").exists()


def test_bench_of_the_demo_refuses_a_light_it_lacks_before_building_it(capsys, tmp_path):
    message = refused_before_work(capsys, tmp_path, "bench", "--out", str(tmp_path / "bench"),
                                  *BENCH, "--light", "/World/Lights/Nope")
    assert message.startswith("--light /World/Lights/Nope: no prim at /World/Lights/Nope")
    assert not (tmp_path / "bench").exists()


# --------------------------------------------------------------------- --set

def preview_set(stage: Path, *edits: str) -> list[str]:
    return [*sampling(stage, "preview"), *[a for e in edits for a in ("--set", e)]]


def test_a_set_typo_is_reported_before_the_bake(capsys, stage):
    message = refused_before_work(capsys, stage.parent,
                                  *preview_set(stage, "/World/Bulb.inputs:intensty=2"))
    assert message.startswith("--set /World/Bulb.inputs:intensty=2: /World/Bulb has no "
                              "attribute inputs:intensty")


def test_a_set_of_a_material_parameter_no_edit_glob_matches_is_refused_before_the_bake(
        capsys, stage):
    edit = "/World/Looks/G/Surface.inputs:roughness=0.5"
    message = refused_before_work(capsys, stage.parent, *preview_set(stage, edit))
    assert message == (f"--set {edit}: /World/Looks/G/Surface.inputs:roughness is not an "
                       "editable material parameter of this bake: no --edit glob matches it; "
                       "add --edit '/World/Looks/G/Surface.inputs:roughness' to make it one")


def test_a_set_of_a_material_parameter_other_globs_miss_names_the_globs(capsys, stage):
    edit = "/World/Looks/G/Surface.inputs:roughness=0.5"
    message = refused_before_work(capsys, stage.parent, *preview_set(stage, edit),
                                  "--edit", "*.inputs:diffuseColor")
    assert "none of the --edit globs (*.inputs:diffuseColor) matches it" in message


def test_a_set_of_an_attribute_that_is_neither_a_light_input_nor_a_material_parameter(
        capsys, stage):
    edit = "/World/Ground.doubleSided=true"
    message = refused_before_work(capsys, stage.parent, *preview_set(stage, edit))
    assert message == (f"--set {edit}: /World/Ground is a Mesh; expected an input of a light "
                       "or an editable material parameter (--edit)")


def test_a_set_of_a_light_attribute_that_is_not_an_input_is_refused(capsys, stage):
    edit = "/World/Bulb.xformOp:translate=1,2,3"
    message = refused_before_work(capsys, stage.parent, *preview_set(stage, edit))
    assert message == (f"--set {edit}: xformOp:translate of light /World/Bulb cannot be "
                       "edited; expected one of its inputs (inputs:*) or treatAsPoint, "
                       "treatAsLine, poleAxis")


def test_a_set_value_the_sync_would_refuse_on_the_stage_is_refused(capsys, stage):
    """A negative radius is an error in a stage (`light_sync.validate_light`),
    so it is one in a --set too, not a silently wrong preview."""
    edit = "/World/Bulb.inputs:radius=-1"
    message = refused_before_work(capsys, stage.parent, *preview_set(stage, edit))
    assert message == f"--set {edit}: /World/Bulb.inputs:radius: radius must not be " \
                      "negative (-1.0)"


def test_a_bad_set_after_good_ones_is_still_refused_before_the_bake(capsys, stage):
    message = refused_before_work(capsys, stage.parent, *preview_set(
        stage, "/World/Bulb.inputs:intensity=2", "/World/Sun.inputs:color=1,1,1",
        "/World/Camera.focalLength=30"))
    assert message.startswith("--set /World/Camera.focalLength=30: /World/Camera is a Camera")


# --------------------------------------------------- outputs that are inputs

@pytest.mark.parametrize("command, option", [("render", "--out"), ("render", "--png"),
                                             ("bake", "--out"), ("preview", "--layer"),
                                             ("preview", "--out")])
def test_an_output_that_is_the_stage_is_refused_and_the_stage_kept(capsys, stage, command,
                                                                   option):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, command),
                                  option, str(stage))
    assert message == f"{option} {stage}: is the stage; writing there would overwrite it"


def test_an_output_that_is_a_sublayer_of_the_stage_is_refused(capsys, stage):
    sub = stage.parent / "lighting_sub.usda"
    sub.write_text("#usda 1.0\n")
    layer = stage.read_text().replace("(\n", '(\n    subLayers = [@./lighting_sub.usda@]\n', 1)
    stage.write_text(layer)
    message = refused_before_work(capsys, stage.parent, *sampling(stage, "render"),
                                  "--out", str(sub))
    assert message == (f"--out {sub}: is a layer of the stage ({sub}); writing there would "
                       "overwrite it")


def test_two_outputs_on_one_file_are_refused(capsys, stage):
    out = stage.parent / "frame.exr"
    message = refused_before_work(capsys, stage.parent, *sampling(stage, "render"),
                                  "--out", str(out), "--png", str(out))
    assert message == f"--png {out}: is also --out; each output needs a file of its own"


def test_a_heatmap_that_is_the_reference_is_refused(capsys, tmp_path):
    image, reference = tmp_path / "a.exr", tmp_path / "b.exr"
    image.write_bytes(b"not read")
    reference.write_bytes(b"not read")
    message = refused_before_work(capsys, tmp_path, "compare", str(image), str(reference),
                                  "--heatmap", str(reference))
    assert message == f"--heatmap {reference}: is the reference image; writing there " \
                      "would overwrite it"


def test_a_no_bake_layer_that_is_a_directory_is_named_as_the_option(capsys, stage):
    folder = stage.parent / "bakes"
    folder.mkdir()
    message = refused_before_work(capsys, stage.parent, *sampling(stage, "preview"),
                                  "--no-bake", "--layer", str(folder))
    assert message == f"--layer {folder}: is a directory, not a bake layer file"


# ------------------------------------------------------------------ numbers

@pytest.mark.parametrize("command", ["info", "render", "bake", "preview"])
def test_a_frame_past_32_bit_floats_is_refused(capsys, stage, command):
    message = refused_before_work(capsys, stage.parent, *sampling(stage, command),
                                  "--frame", "1e300")
    assert message == "argument --frame: expected a time code within +-3.4e38 (a 32-bit " \
                      "float), not '1e300'"


def test_a_resolution_in_scientific_notation_is_refused_naming_the_form_expected(capsys, stage):
    message = refused_before_work(capsys, stage.parent, "render", str(stage), "--res", "1e9x1e9")
    assert message == "argument --res: expected WxH, e.g. 640x360, not '1e9x1e9'"


def test_a_preview_resolution_past_the_gl_textures_is_refused_before_the_bake(capsys, stage):
    from lightspeed.graph.gl_context import headless_context

    ctx = headless_context()
    largest = min(int(ctx.info["GL_MAX_TEXTURE_SIZE"]), *ctx.info["GL_MAX_VIEWPORT_DIMS"])
    ctx.release()
    res = f"{largest + 1}x1"
    message = refused_before_work(capsys, stage.parent, "preview", str(stage), "--samples", "1",
                                  "--res", res)
    assert message.startswith(f"--res {res}: the GPU preview's images are at most {largest} "
                              "pixels a side")
