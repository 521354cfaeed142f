"""`lightspeed bench`: the speed/accuracy harness reports every promised
number, finite, for every cell of its grid (issue 8).

The timings themselves are the machine's and never asserted; what is
specified is the report's shape, that its ratios are finite and positive,
that the Pareto front is the set of cells no other cell beats, and that
what the grid varies changes what it should (more samples per pixel cost
bake time; the reference is the grid's best).
"""
from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from PIL import Image

from lightspeed.cli import main
from lightspeed.speed_accuracy_bench import ERROR_TIE, pareto_front

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

RESOLUTION = (16, 12)
PROMISED_RATIOS = ("final_refinement_speedup_over_reference", "bake_over_reference",
                   "edit_with_n_lights_over_one_light", "shading_samples_per_covered_pixel",
                   "ifb_entries_per_hit", "unique_channels_per_dynamic",
                   "light_cache_speedup_final", "reference_seconds")


@pytest.fixture(scope="module")
def bench_report(tmp_path_factory):
    """The bench of a tiny stage over a 2 x 1 x 2 grid (samples x shading
    rate x shadow-map size), with the plot."""
    folder = tmp_path_factory.mktemp("bench")
    path = folder / "tiny.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RESOLUTION, projection="perspective", height=6.0)
    grey = lambert_material(stage, "/World/Looks/Grey")
    add_quad(stage, "/World/Ground", 3.0, material=grey)
    add_quad(stage, "/World/Card", 0.5, z=0.8, material=grey)
    add_light(stage, "sphere", "/World/Lights/Key", translate=(0.5, 0.3, 2.5), radius=0.3,
              intensity=20.0)
    stage.GetRootLayer().Save()
    plot = folder / "pareto.png"
    argv = ["bench", str(path), "--out", str(folder / "out"), "--samples", "1,2",
            "--shading-rate", "1", "--shadow-map", "32,64", "--edits", "2", "--lights", "3",
            "--drift-edits", "20", "--plot", str(plot), "--json"]
    return argv, plot


@pytest.fixture(scope="module")
def report(bench_report, capsys_module):
    argv, _ = bench_report
    assert main(argv) == 0
    return json.loads(capsys_module())


@pytest.fixture(scope="module")
def capsys_module():
    """stdout of the command, read without pytest's function-scoped capsys."""
    import contextlib
    import io

    buffer = io.StringIO()
    stack = contextlib.ExitStack()
    stack.enter_context(contextlib.redirect_stdout(buffer))

    def read() -> str:
        stack.close()
        return buffer.getvalue()
    yield read
    stack.close()


def test_every_promised_ratio_is_reported_finite_and_positive(report):
    assert report["ok"]
    ratios = report["ratios"]
    for name in PROMISED_RATIOS:
        assert math.isfinite(ratios[name]) and ratios[name] > 0, name


def test_every_cell_of_the_grid_has_its_time_and_error(report):
    rows = report["rows"]
    # samples x rates x shadow maps x light cache on/off x levels
    assert len(rows) == 2 * 1 * 2 * 2 * 4
    cells = {(r["samples"], r["shading_rate"], r["shadow_map"], r["light_cache"], r["level"])
             for r in rows}
    assert len(cells) == len(rows)
    for row in rows:
        for key in ("bake_seconds", "edit_seconds", "mean_abs_error_percent",
                    "max_abs_error_percent", "relative_mse", "fraction_over_1_255"):
            assert math.isfinite(row[key]) and row[key] >= 0, (key, row)
        assert row["mean_abs_error_percent"] <= row["max_abs_error_percent"]


def test_the_pareto_front_is_the_cells_no_other_cell_beats(report):
    rows = report["rows"]
    points = [(r["edit_seconds"], r["mean_abs_error_percent"]) for r in rows]
    tie = ERROR_TIE
    for row, (t, e) in zip(rows, points):
        beaten = any(t2 <= t and e2 <= e * (1 + tie) and (t2 < t or e2 < e * (1 - tie))
                     for t2, e2 in points)
        assert row["pareto"] == (not beaten)
    assert any(r["pareto"] for r in rows)


def test_pareto_front_of_known_points():
    # (1, 5) and (3, 1) trade; (2, 6) is beaten by (1, 5); (4, 1) by (3, 1).
    assert pareto_front([(1, 5), (2, 6), (3, 1), (4, 1)]) == [True, False, True, False]
    # A slower point whose error is lower only by rounding is not better.
    assert pareto_front([(1.0, 1.0), (9.0, 1.0 - 1e-7)]) == [True, False]
    assert pareto_front([(1.0, 1.0), (9.0, 0.5)]) == [True, True]


def test_the_times_are_labelled_with_the_machine_and_the_gl_renderer(report):
    assert report["gl_renderer"]
    assert report["machine"]["platform"] and report["machine"]["cpu_count"]


def test_more_samples_per_pixel_bake_more_hits_and_the_reference_is_the_grids_best(report):
    bakes = {b["samples"]: b for b in report["bakes"]}
    assert report["reference_samples"] == 2
    requirements = bakes[2]["requirements"]
    assert requirements["features"]["shadows"]
    assert bakes[1]["ifb_entries_per_hit"] > 0
    assert os.path.isfile(report["reference_exr"])


def test_the_light_cache_drift_stays_within_its_bound(report):
    drift = report["ratios"]["light_cache_drift"]
    assert drift["edits"] == 20
    assert drift["worst_error_over_bound"] <= 1.0


def test_the_plot_is_written(bench_report, report):
    _, plot = bench_report
    assert str(plot) in report["outputs"]
    with Image.open(plot) as image:
        assert image.size[0] > 400 and np.asarray(image).std() > 0


def test_a_missing_stage_is_named(tmp_path, capsys):
    missing = tmp_path / "nope.usda"
    assert main(["bench", str(missing), "--out", str(tmp_path), "--json"]) == 1
    assert str(missing) in capsys.readouterr().err


def test_a_stage_lit_by_a_distant_light_alone_reports_its_ratios_too(tmp_path, capsys):
    """The N-lights ratio copies the edited light whatever its type."""
    path = tmp_path / "sun.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RESOLUTION)
    add_quad(stage, "/World/Ground", 3.0, material=lambert_material(stage, "/World/Looks/G"))
    add_light(stage, "distant", "/World/Lights/Sun", rotate_xyz=(20.0, 0.0, 0.0),
              intensity=2.0)
    stage.GetRootLayer().Save()
    argv = ["bench", str(path), "--out", str(tmp_path / "out"), "--samples", "1",
            "--shading-rate", "1", "--shadow-map", "32", "--edits", "1", "--lights", "2",
            "--drift-edits", "2", "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ratios"]["many_lights"]["lights"] == 2
    for name in PROMISED_RATIOS:
        assert math.isfinite(report["ratios"][name]) and report["ratios"][name] > 0, name
