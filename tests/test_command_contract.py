"""The commands' contract on bad input (README, "Commands"): a value a command
cannot use is refused with exit status 1 and one line on stderr naming the
option and the value - with ``--json``, one JSON object whose ``ok`` is false
and whose ``error`` is that line's message - before any work, so nothing is
written.

The classes of bad input, over every command that takes them: numbers that
are not finite or out of range, ``--set`` values that do not fit the type of
their USD attribute, and output paths that are directories, lie under a file,
or lie in a folder that cannot be written."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from lightspeed.cli import main
from lightspeed.preview_command import typed_edits

from stage_factory import write_ground_under_sun_and_bulb

RES = "8x8"


@pytest.fixture(scope="module")
def stage(tmp_path_factory) -> Path:
    """A ground quad under a sun and a bulb (no ShadowAPI or ShapingAPI
    applied, so those inputs exist only in the schemas)."""
    path = tmp_path_factory.mktemp("contract") / "shot.usda"
    return write_ground_under_sun_and_bulb(path)


def refusal(capsys, *args: str) -> str:
    """Run the command twice - plain and with --json - and check both
    halves of the contract; returns the error message."""
    assert main(list(args)) == 1
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, lines
    assert captured.out == ""
    assert main([*args, "--json"]) == 1
    captured = capsys.readouterr()
    out = captured.out.strip().splitlines()
    assert len(out) == 1, "exactly one JSON object on stdout"
    report = json.loads(out[0])
    assert report["ok"] is False and report["outputs"] == []
    command = args[0]
    assert lines[0] == captured.err.strip() == f"lightspeed {command}: error: {report['error']}"
    return report["error"]


def files_in(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*")}


# ------------------------------------------------------------------ numbers

NUMBERS = [
    # (arguments after the stage, the option, the value the message quotes)
    ("info", ["--frame", "nan"], "--frame", "nan"),
    ("render", ["--frame", "inf"], "--frame", "inf"),
    ("bake", ["--frame=-inf"], "--frame", "-inf"),
    ("preview", ["--frame", "nan"], "--frame", "nan"),
    ("render", ["--filter-width", "nan"], "--filter-width", "nan"),
    ("bake", ["--filter-width", "inf"], "--filter-width", "inf"),
    ("preview", ["--filter-width", "0"], "--filter-width", "0"),
    ("bake", ["--shading-rate", "nan"], "--shading-rate", "nan"),
    ("preview", ["--shading-rate", "inf"], "--shading-rate", "inf"),
    ("render", ["--samples", "0"], "--samples", "0"),
    ("bake", ["--samples=-2"], "--samples", "-2"),
    ("preview", ["--light-samples", "0"], "--light-samples", "0"),
    ("render", ["--motion-samples", "0"], "--motion-samples", "0"),
    ("render", ["--seed=-1"], "--seed", "-1"),
    ("bake", ["--seed", str(2 ** 64)], "--seed", str(2 ** 64)),
    ("render", ["--res", "0x8"], "--res", "0x8"),
    ("bake", ["--res", "8x-1"], "--res", "8x-1"),
    ("preview", ["--res", "8"], "--res", "8"),
    ("specialize", ["--light-samples", "0"], "--light-samples", "0"),
    ("specialize", ["--measure", "0"], "--measure", "0"),
    ("view", ["--samples", "0"], "--samples", "0"),
    ("view", ["--res", "0x0"], "--res", "0x0"),
]


@pytest.mark.parametrize("command, extra, option, value", NUMBERS,
                         ids=[f"{c} {' '.join(e)}" for c, e, _, _ in NUMBERS])
def test_a_number_a_command_cannot_use_is_refused_naming_the_option_and_value(
        capsys, stage, command, extra, option, value):
    message = refusal(capsys, command, str(stage), *extra)
    assert option in message and repr(value) in message


@pytest.mark.parametrize("command, extra, option, value", [
    ("bench", ["--samples", "0"], "--samples", "0"),
    ("bench", ["--shading-rate", "1,nan"], "--shading-rate", "nan"),
    ("bench", ["--shadow-map", "256,0"], "--shadow-map", "0"),
    ("bench", ["--edits", "0"], "--edits", "0"),
    ("demo", ["--frame", "nan"], "--frame", "nan"),
    ("demo", ["--samples", "0"], "--samples", "0"),
])
def test_the_stageless_commands_refuse_bad_numbers_the_same_way(capsys, tmp_path, command,
                                                                 extra, option, value):
    message = refusal(capsys, command, "--out", str(tmp_path / "out"), *extra)
    assert option in message and repr(value) in message
    assert not files_in(tmp_path)


def test_more_motion_samples_than_a_pixel_has_time_strata_are_refused(capsys, stage):
    # S = 2: each pixel's 4 samples see 4 shutter times; a 5th is never seen.
    message = refusal(capsys, "render", str(stage), "--res", RES, "--samples", "2",
                      "--motion-samples", "5")
    assert "--motion-samples 5" in message and "at most 4" in message


def test_an_unknown_option_is_one_line_too(capsys, stage):
    message = refusal(capsys, "render", str(stage), "--resolution", RES)
    assert "--resolution" in message


# --------------------------------------------------------------------- --set

BAD_EDITS = [
    # (edit, the type the message names, what the message says was given)
    ("/World/Bulb.inputs:color=[1,2]", "color3f (3 finite numbers", "[1,2] (2 values)"),
    ("/World/Bulb.inputs:color=hello", "color3f (3 finite numbers", "'hello'"),
    ("/World/Bulb.inputs:color=[1, 0.5, NaN]", "color3f (3 finite numbers",
     "[1, 0.5, NaN] (3 values)"),
    ("/World/Bulb.inputs:intensity=[1,2]", "float (a finite number", "[1,2] (2 values)"),
    ("/World/Bulb.inputs:intensity=hello", "float (a finite number", "'hello'"),
    ("/World/Bulb.inputs:intensity=NaN", "float (a finite number", "NaN"),
    ("/World/Bulb.inputs:intensity=1e999", "float (a finite number", "1e999"),
    ("/World/Bulb.inputs:intensity=true", "float (a finite number", "true"),
    ('/World/Bulb.inputs:intensity={"a": 1}', "float (a finite number", '{"a": 1}'),
    ("/World/Bulb.inputs:normalize=5", "bool (true or false)", "5"),
    # Only in the schemas: ShadowAPI is not applied, the shader input not authored.
    ("/World/Bulb.inputs:shadow:enable=2", "bool (true or false)", "2"),
    ("/World/Bulb.inputs:shadow:color=0.5", "color3f (3 finite numbers", "0.5"),
    ("/World/Looks/G/Surface.inputs:metallic=[0, 1]", "float (a finite number",
     "[0, 1] (2 values)"),
]


@pytest.mark.parametrize("edit, expected, given", BAD_EDITS, ids=[e for e, _, _ in BAD_EDITS])
def test_a_set_value_that_does_not_fit_its_attribute_names_path_type_and_value(
        capsys, stage, tmp_path, edit, expected, given):
    message = refusal(capsys, "preview", str(stage), "--res", RES, "--samples", "1",
                      "--layer", str(tmp_path / "bake.lightspeed.usda"),
                      "--out", str(tmp_path / "p.exr"), "--set", edit)
    path = edit.partition("=")[0]
    assert message.startswith(f"--set {edit}: {path} expects a {expected}")
    assert message.endswith(f"not {given}")
    assert not files_in(tmp_path), "refused before the bake"


@pytest.mark.parametrize("edit, named", [
    ("/World/Bulb.inputs:bogus=1", "/World/Bulb has no attribute inputs:bogus"),
    ("/World/Nope.inputs:intensity=1", "no prim /World/Nope on the stage"),
    ("World/Bulb.inputs:intensity=1", "is not an attribute path"),
])
def test_a_set_of_an_attribute_the_stage_does_not_have_is_named(capsys, stage, tmp_path, edit,
                                                                named):
    message = refusal(capsys, "preview", str(stage), "--res", RES, "--samples", "1",
                      "--out", str(tmp_path / "p.exr"), "--set", edit)
    assert message.startswith(f"--set {edit}: ") and named in message


def test_set_values_that_fit_become_the_attribute_types_python_values(stage):
    edits = typed_edits(str(stage), [
        "/World/Bulb.inputs:color=1,0.5,0", "/World/Bulb.inputs:intensity=5",
        "/World/Bulb.inputs:normalize=1", "/World/Bulb.inputs:shadow:enable=false",
        "/World/Bulb.treatAsPoint=true", "/World/Looks/G/Surface.inputs:metallic=0.5"])
    assert edits == [("/World/Bulb.inputs:color", (1.0, 0.5, 0.0)),
                     ("/World/Bulb.inputs:intensity", 5.0),
                     ("/World/Bulb.inputs:normalize", True),
                     ("/World/Bulb.inputs:shadow:enable", False),
                     ("/World/Bulb.treatAsPoint", True),
                     ("/World/Looks/G/Surface.inputs:metallic", 0.5)]
    assert [type(v) for _, v in edits] == [tuple, float, bool, bool, bool, float]


# ------------------------------------------------------------- output paths

def output_cases(stage: Path, folder: Path, file: Path) -> list[tuple[list[str], str, Path]]:
    """(command line, the option at fault, its value) for every output a
    command writes: files given a folder, folders given a file."""
    s = str(stage)
    return [
        (["render", s, "--res", RES, "--out", str(folder)], "--out", folder),
        (["render", s, "--res", RES, "--png", str(folder)], "--png", folder),
        (["bake", s, "--res", RES, "--out", str(folder)], "--out", folder),
        (["bake", s, "--res", RES, "--cpu-preview", str(folder)], "--cpu-preview", folder),
        (["preview", s, "--res", RES, "--out", str(folder)], "--out", folder),
        (["preview", s, "--res", RES, "--png", str(folder)], "--png", folder),
        (["preview", s, "--res", RES, "--layer", str(folder)], "--layer", folder),
        (["compare", str(file), str(file), "--heatmap", str(folder)], "--heatmap", folder),
        (["bench", "--out", str(folder), "--plot", str(folder)], "--plot", folder),
        (["demo", "--out", str(file)], "--out", file),
        (["specialize", s, "--out", str(file)], "--out", file),
        (["bench", "--out", str(file)], "--out", file),
    ]


def test_every_output_given_the_wrong_kind_of_path_is_refused_naming_it(capsys, stage,
                                                                       tmp_path):
    folder, file = tmp_path / "a_folder", tmp_path / "a_file.exr"
    folder.mkdir()
    file.write_bytes(b"not an image")
    before = files_in(tmp_path)
    for argv, option, value in output_cases(stage, folder, file):
        message = refusal(capsys, *argv)
        assert message.startswith(f"{option} {value}: is a "), (argv, message)
        assert files_in(tmp_path) == before, argv


@pytest.mark.parametrize("command, option, name", [
    ("render", "--out", "frame.exr"), ("render", "--png", "frame.png"),
    ("bake", "--out", "shot.lightspeed.usda"), ("preview", "--out", "p.exr"),
    ("specialize", "--out", "glsl"), ("demo", "--out", "demo")])
def test_an_output_under_a_file_is_refused_naming_the_file_in_the_way(capsys, stage, tmp_path,
                                                                      command, option, name):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    value = blocker / "sub" / name
    argv = {"demo": ["demo"], "specialize": ["specialize", str(stage)]}.get(
        command, [command, str(stage), "--res", RES])
    message = refusal(capsys, *argv, option, str(value))
    assert message == f"{option} {value}: {blocker} is a file, not a directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


def test_an_output_in_a_folder_that_cannot_be_written_is_refused(capsys, stage, tmp_path,
                                                                 monkeypatch):
    # The suite may run as root, whom no permission bit stops: the folder's
    # refusal is what os.access says, so os.access says no for it.
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: False if Path(path) == locked
                        else real_access(path, mode, **kw))
    value = locked / "new" / "frame.exr"
    message = refusal(capsys, "render", str(stage), "--res", RES, "--out", str(value))
    assert message == f"--out {value}: cannot write in {locked} (permission denied)"
    assert not any(locked.iterdir())


def test_missing_output_folders_are_made(capsys, stage, tmp_path):
    out = tmp_path / "new" / "deeper" / "frame.exr"
    assert main(["render", str(stage), "--res", RES, "--samples", "1", "--out", str(out)]) == 0
    assert out.is_file() and out.with_suffix(".png").is_file()


# ------------------------------------------------------- command-line errors
# A command line that does not parse keeps the contract too: status 1, one
# line on stderr, and with --json the one JSON object - for the top-level
# parser and for every option of every command.

def parse_refusal(capsys, prog: str, *args: str) -> str:
    """As `refusal`, for a command line that does not parse (``prog`` is
    the parser that refuses it)."""
    for argv in (list(args), [*args, "--json"]):
        assert main(argv) == 1, argv
        captured = capsys.readouterr()
        (line,) = captured.err.strip().splitlines()
        assert line.startswith(f"{prog}: error: "), line
        if "--json" in argv:
            (out,) = captured.out.strip().splitlines()
            report = json.loads(out)
            assert report["ok"] is False and report["outputs"] == []
            assert isinstance(report["seconds"], float)
            assert line == f"{prog}: error: {report['error']}"
        else:
            assert captured.out == ""
    return report["error"]


def _subcommands() -> dict:
    from lightspeed.cli import build_parser

    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices


SUBCOMMANDS = _subcommands()
# Positionals that parse (the files need not exist: parsing fails first).
POSITIONALS = {"compare": ["a.exr", "b.exr"], "demo": [], "bench": [], "plugin-path": []}


def positionals(command: str) -> list[str]:
    return POSITIONALS.get(command, ["shot.usda"])


def test_no_command_at_all_is_refused_naming_the_commands(capsys):
    message = parse_refusal(capsys, "lightspeed")
    assert message == ("no command given; expected a command: info, render, demo, specialize, "
                       "bake, preview, view, compare, bench, plugin-path")


def test_an_unknown_command_is_refused_naming_it(capsys):
    message = parse_refusal(capsys, "lightspeed", "rendr", "shot.usda")
    assert message.startswith("argument command: invalid choice: 'rendr'")


def test_an_option_before_the_command_is_refused_naming_it(capsys):
    message = parse_refusal(capsys, "lightspeed", "--res", "8x8", "render", "shot.usda")
    assert message.startswith("unrecognized arguments: --res (options follow the command")


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_every_command_refuses_an_unknown_option_naming_it(capsys, command):
    message = parse_refusal(capsys, f"lightspeed {command}", command, *positionals(command),
                            "--no-such-option")
    assert message == "unrecognized arguments: --no-such-option"


@pytest.mark.parametrize("command", sorted(c for c in SUBCOMMANDS if positionals(c)))
def test_every_command_refuses_a_missing_stage_or_image_naming_it(capsys, command):
    message = parse_refusal(capsys, f"lightspeed {command}", command)
    expected = "image, reference" if command == "compare" else "stage"
    assert message == f"the following arguments are required: {expected}"


def _options(select) -> list[tuple[str, str, Any]]:
    return [(name, option, action) for name, sub in sorted(SUBCOMMANDS.items())
            for action in sub._actions if select(action)
            for option in action.option_strings[:1] if option.startswith("--")]


CHOICES = _options(lambda a: a.choices)
VALUED = _options(lambda a: a.option_strings and a.nargs is None and a.const is None
                  and a.dest != "help")


@pytest.mark.parametrize("command, option, action", CHOICES,
                         ids=[f"{c} {o}" for c, o, _ in CHOICES])
def test_every_choice_option_refuses_a_value_outside_its_choices(capsys, command, option,
                                                                  action):
    message = parse_refusal(capsys, f"lightspeed {command}", command, *positionals(command),
                            option, "not-a-choice")
    assert message.startswith(f"argument {option}: invalid choice: 'not-a-choice' (choose "
                              f"from {', '.join(repr(c) for c in action.choices)}")


@pytest.mark.parametrize("command, option, action", VALUED,
                         ids=[f"{c} {o}" for c, o, _ in VALUED])
def test_every_option_refuses_a_missing_value_naming_it(capsys, command, option, action):
    message = parse_refusal(capsys, f"lightspeed {command}", command, *positionals(command),
                            option)
    assert message == f"argument {option}: expected one argument"
