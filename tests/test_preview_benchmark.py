"""The preview benchmark (`python -m lightspeed.preview_benchmark`) measures
what its report says.

Its timings are numbers for the README, never asserted here; what is
specified is the shape of the measurement: every edit re-shades the edited
light alone, once per block and level; the progressive levels keep the
brightness with shadows off; `render(budget)` only ever refines; the copies
make the session hold the light count asked for; and the report prints.
"""
from __future__ import annotations

import json

import pytest

from lightspeed.graph.refinement import LEVELS
from lightspeed.preview_benchmark import build_benchmark_parser, format_report, main, \
    run_benchmark
from lightspeed.cli import Progress
from lightspeed.specialize.diagnostics import Diagnostics

from bake_scenes import preview_shot

EDITS = 3
LIGHTS = 10


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    directory = tmp_path_factory.mktemp("benchmark")
    stage = preview_shot(directory)
    options = build_benchmark_parser().parse_args(
        ["--stage", str(stage), "--out", str(directory / "out"), "--res", "40x24",
         "--samples", "2", "--edits", str(EDITS), "--lights", str(LIGHTS),
         "--light", "/World/Lights/Bulb"])
    return run_benchmark(options, Diagnostics(), Progress(enabled=False), ["--stage", "..."])


def test_each_edit_reshades_the_edited_light_once_per_block_and_level(report):
    blocks = len(report["one_light"]["edits"][0]["reshaded"])
    assert blocks > 1
    for summary in (report["one_light"], report["many_lights"]["edit"]):
        assert len(summary["edits"]) == EDITS and summary["other_lights_reshaded"] == []
        for edit in summary["edits"][1:]:
            assert len(edit["lights_reshaded"]) == 1
            assert edit["passes_per_level"] == {level: blocks for level in LEVELS}
    # The first edit of a stage light also subtracts its old contribution
    # from the level caches' base, once.
    assert report["one_light"]["first"]["shading_passes"] == 2 * len(LEVELS) * blocks


def test_a_level_off_the_final_brightness_by_more_than_one_percent_is_a_problem(report):
    """Shadows off, where the levels should agree (on this 40x24 shot the
    coarse level's 4x4 blocks are too few to; the demo's are within 1%,
    test_refinement_levels.py); with shadows on the coarse level's missing
    shadows are the intended trade, reported but not a problem."""
    brightness = report["brightness"]
    assert brightness["relative"]["final"] == 0.0
    flagged = {(level, where) for where in ("relative", "covered_relative")
               for level, value in brightness[where].items() if abs(value) > 0.01}
    lines = [p for p in report["problems"] if p.startswith("brightness")]
    assert len(lines) == len(flagged)
    for level, where in flagged:
        assert any(f"{level} is" in p and where.replace("_", " ") in p for p in lines)
    shadowed = report["brightness_with_shadows"]["relative"]
    assert shadowed["coarse"] > brightness["relative"]["coarse"]  # no shadow maps there


def test_the_many_light_session_holds_the_lights_asked_for(report):
    many = report["many_lights"]
    assert many["lights"] == LIGHTS and many["added"] == LIGHTS - report["stage_lights"]
    assert set(many["ratio"]) == set(LEVELS)


def test_render_budget_refines_until_it_converges(report):
    for name in ("progressive", "many_lights_progressive"):
        run = report[name]
        assert run["converged"] and run["calls"][-1]["level"] == "final"
        order = [LEVELS.index(c["level"]) for c in run["calls"]]
        assert order == sorted(order)


def test_the_report_prints_every_target(report):
    text = format_report(report)
    for target in report["targets"]:
        assert target in text
    assert "brightness vs final, shadows off" in text


def test_a_light_the_stage_lacks_is_named(tmp_path, capsys):
    stage = preview_shot(tmp_path)
    code = main(["--stage", str(stage), "--out", str(tmp_path / "out"), "--res", "16x8",
                 "--samples", "1", "--light", "/World/Lights/Nope", "--json"])
    assert code == 1
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["ok"] is False
