"""`lightspeed preview`: bake if needed, apply --set edits in order, write
the image of the asked level, report per-level seconds and what each edit
re-shaded; refuse bad edits and missing bakes with one line naming them."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lightspeed.bake.image_output import read_exr_parts
from lightspeed.cli import main
from lightspeed.preview_command import parse_edit

from bake_scenes import oracle_shot

BULB = "/World/Lights/Bulb.inputs:intensity"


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


@pytest.fixture(scope="module")
def shot(tmp_path_factory) -> Path:
    return oracle_shot(tmp_path_factory.mktemp("preview_cli"), resolution=(16, 12))


def preview(capsys, shot, tmp_path, *extra):
    return run_json(capsys, "preview", str(shot), "--samples", "2",
                    "--out", str(tmp_path / "p.exr"), *extra)


def test_edits_are_applied_in_order_and_each_is_timed_per_level(capsys, shot, tmp_path):
    code, report = preview(capsys, shot, tmp_path, "--set", f"{BULB}=2",
                           "--set", "/World/Lights/Sun.inputs:color=[1, 0.5, 0.2]")
    assert code == 0 and report["previous"] in ("new", "stale", "fresh")
    assert [e["kind"] for e in report["edits"]] == ["light", "light"]
    for entry in report["edits"]:
        assert set(entry["seconds"]) == {"coarse", "half", "pixel", "final"}
    assert report["edits"][0]["reshaded"] and all(
        "Bulb" in r for r in report["edits"][0]["reshaded"])
    beauty = read_exr_parts(str(tmp_path / "p.exr"))["beauty"]
    assert set(beauty) == {"R", "G", "B", "A"} and np.isfinite(beauty["R"]).all()
    assert Path(report["outputs"][1]).name == "p.png"


def test_a_brighter_light_gives_a_brighter_image(capsys, shot, tmp_path):
    def mean_red(value):
        out = tmp_path / f"bulb{value}.exr"
        assert main(["preview", str(shot), "--samples", "2", "--set", f"{BULB}={value}",
                     "--out", str(out)]) == 0
        return read_exr_parts(str(out))["beauty"]["R"].mean()
    capsys.readouterr()
    assert mean_red(40) > mean_red(1)


def test_the_coarse_level_is_written_when_asked(capsys, shot, tmp_path):
    code, report = preview(capsys, shot, tmp_path, "--level", "coarse")
    assert code == 0 and report["level"] == "coarse"
    assert set(report["first_image_seconds"]) == {"coarse"}


def test_without_a_bake_no_bake_refuses_and_names_the_bake(capsys, tmp_path):
    lonely = oracle_shot(tmp_path, resolution=(8, 6))
    line = error_line(capsys, "preview", str(lonely), "--samples", "1", "--no-bake")
    assert "missing" in line and "lightspeed bake" in line


def test_an_attribute_no_light_or_parameter_has_is_named(capsys, shot, tmp_path):
    line = error_line(capsys, "preview", str(shot), "--samples", "2", "--set",
                      "/World/Lights/Nope.inputs:intensity=1", "--out", str(tmp_path / "x.exr"))
    assert "/World/Lights/Nope.inputs:intensity" in line
    assert not (tmp_path / "x.exr").exists()


def test_a_malformed_edit_is_refused_before_anything_runs(capsys, shot):
    line = error_line(capsys, "preview", str(shot), "--set", "intensity")
    assert "PATH.ATTR=VALUE" in line


@pytest.mark.parametrize("text, value", [
    ("/L.inputs:intensity=5", 5), ("/L.inputs:color=[1, 0.5, 0]", (1.0, 0.5, 0.0)),
    ("/L.inputs:color=1,0.5,0", (1.0, 0.5, 0.0)), ("/L.inputs:normalize=true", True),
    ("/L.inputs:texture:file=sky.exr", "sky.exr")])
def test_edit_values_parse_as_json_numbers_lists_or_text(text, value):
    path, parsed = parse_edit(text)
    assert path == text.split("=")[0] and parsed == value


def test_shadows_off_gives_a_brighter_image_than_shadows_on(capsys, shot, tmp_path):
    def mean(flag):
        out = tmp_path / f"shadows_{flag}.exr"
        assert main(["preview", str(shot), "--samples", "2", "--shadows", flag,
                     "--out", str(out)]) == 0
        return read_exr_parts(str(out))["beauty"]["G"].mean()
    capsys.readouterr()
    assert mean("off") > mean("on")


def test_json_seconds_is_the_commands_wall_seconds_as_in_every_command(capsys, shot, tmp_path):
    """``seconds`` means what it means for render or bake: one number, the
    command's wall time; the bake and GPU-open phases have their own key."""
    code, report = preview(capsys, shot, tmp_path)
    assert code == 0
    assert isinstance(report["seconds"], float)
    assert set(report["phase_seconds"]) == {"bake", "open"}
    inside = sum(report["phase_seconds"].values()) + sum(report["first_image_seconds"].values())
    assert report["seconds"] >= round(inside, 3) - 0.001  # the phases are part of the whole
