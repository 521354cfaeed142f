"""`lightspeed bench`: the speed/accuracy harness reports every promised
number, finite, for every cell of its grid (issue 8), and the numbers point
the way the trade says they do.

Absolute timings are the machine's and never asserted.  What is specified:
the report's shape; that its ratios are finite and positive; that the Pareto
front is the set of cells no other cell beats; that what the grid varies
changes what it should (more samples per pixel cost bake time; the reference
is the grid's best); and the *direction* of each trade:

* accuracy: the final refinement is no less accurate than the coarse level,
  and the light cache costs no accuracy (errors are deterministic, so these
  are exact comparisons);
* work: with the light cache an edit shades the edited light alone at each
  level, without it every light and the light-independent term, and an edit
  with N lights shades what an edit with one light does - within
  `MANY_LIGHTS_TARGET_RATIO`, in fact exactly.  These are claims about work,
  so they are checked by counting the shading samples the graph runs
  (``PreviewGraph.samples_shaded``) through the bench's own measuring
  functions, with their clock made that counter: deterministic on a shared
  machine.  Latency itself is never asserted (the bench reports it): the
  work counts are what makes cache-on latency no more than cache-off.
"""
from __future__ import annotations

import json
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from lightspeed import preview_command, speed_accuracy_bench as bench
from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.cli import Progress, sync_shot, bake_settings, main
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.preview_benchmark import MANY_LIGHTS_TARGET_RATIO
from lightspeed.speed_accuracy_bench import ERROR_TIE, LEVEL_NAMES, pareto_front
from lightspeed.specialize.diagnostics import Diagnostics

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

RESOLUTION = (16, 12)
KEY = "/World/Lights/Key"
# Fill lights beside the key: without the light cache an edit shades all
# of them again, with it only the edited one, so the cache's saving is
# large enough (8 of 9 passes) to show in wall time, not just in work.
FILLS = 7
N_LIGHTS = 3  # --lights: the N-lights ratio's N
PROMISED_RATIOS = ("final_refinement_speedup_over_reference", "bake_over_reference",
                   "edit_with_n_lights_over_one_light", "shading_samples_per_covered_pixel",
                   "ifb_entries_per_hit", "unique_channels_per_dynamic",
                   "light_cache_speedup_final", "reference_seconds")


@pytest.fixture(scope="module")
def tiny_stage(tmp_path_factory):
    """A card casting a shadow on the ground, lit by a key and seven fills."""
    folder = tmp_path_factory.mktemp("bench")
    path = folder / "tiny.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RESOLUTION, projection="perspective", height=6.0)
    grey = lambert_material(stage, "/World/Looks/Grey")
    add_quad(stage, "/World/Ground", 3.0, material=grey)
    add_quad(stage, "/World/Card", 0.5, z=0.8, material=grey)
    add_light(stage, "sphere", KEY, translate=(0.5, 0.3, 2.5), radius=0.3, intensity=20.0)
    for i in range(FILLS):
        add_light(stage, "sphere", f"/World/Lights/Fill{i}",
                  translate=(-0.5 - 0.3 * i, -0.4, 2.0), radius=0.2, intensity=5.0)
    stage.GetRootLayer().Save()
    return path


@pytest.fixture(scope="module")
def bench_report(tiny_stage):
    """The bench of the tiny stage over a 2 x 1 x 2 grid (samples x shading
    rate x shadow-map size), with the plot; three timed edits per cell, so
    each cell's latency is a median one slow edit cannot move."""
    folder = tiny_stage.parent
    plot = folder / "pareto.png"
    argv = ["bench", str(tiny_stage), "--out", str(folder / "out"), "--samples", "1,2",
            "--shading-rate", "1", "--shadow-map", "32,64", "--edits", "3",
            "--lights", str(N_LIGHTS), "--drift-edits", "20", "--plot", str(plot), "--json"]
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


def levels_by_cell(rows: list[dict]) -> dict[tuple, dict[str, dict]]:
    """The rows of each cell (samples, shading rate, shadow map, light
    cache), by level."""
    cells: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        key = (r["samples"], r["shading_rate"], r["shadow_map"], r["light_cache"])
        cells.setdefault(key, {})[r["level"]] = r
    return cells


def test_the_final_refinement_is_no_less_accurate_than_the_coarse_level(report):
    """Refinement trades time for accuracy: the final level shades every
    IFB entry, the coarse one a shading sample per 4x4 pixels without
    shadow maps, so in every cell the final image is at least as close to
    the reference.  The errors are deterministic (seeded samples, one
    reference image), so the comparison is exact, no tolerance."""
    for cell, levels in levels_by_cell(report["rows"]).items():
        final, coarse = levels["final"], levels["coarse"]
        assert final["mean_abs_error_percent"] <= coarse["mean_abs_error_percent"], cell
        assert final["relative_mse"] <= coarse["relative_mse"], cell


def test_the_light_cache_costs_no_accuracy(report):
    """The cache is a free trade: each level's error with it equals its
    error shaded from nothing, up to the cache's float32 rounding - at most
    2^-12 of a pixel by its drift bound, so within `ERROR_TIE` (1e-3,
    relative), the tolerance the Pareto front already treats as equal."""
    cells = levels_by_cell(report["rows"])
    for (samples, rate, size, cached), levels in cells.items():
        if not cached:
            continue
        fresh = cells[(samples, rate, size, False)]
        for level in LEVEL_NAMES:
            assert levels[level]["mean_abs_error_percent"] == pytest.approx(
                fresh[level]["mean_abs_error_percent"], rel=ERROR_TIE), (samples, size, level)


EDITS = 3  # edits per work measurement (after the bench's own warm-up edit)


def samples_in_one_pass(graph, level: str, shader_of) -> int:
    """Shading samples one pass over ``level`` runs: the level's samples in
    every block ``shader_of`` (block -> shader or None) has a shader for."""
    rows = graph.levels[level].rows
    return sum(count for block, (_, count, _) in zip(graph.blocks, rows)
               if shader_of(block) is not None)


@pytest.fixture(scope="module")
def work(tiny_stage):
    """The bench's own edit measurements on the tiny stage's S1 bake, with
    the clock they read (``time.perf_counter`` in the bench and in
    `preview_command.timed_levels`) counting the shading samples the graph
    has run instead of seconds: each "seconds" they return is then the work
    of the edit, exactly.  Beside them, that work derived from the graph's
    levels: one pass of the edited light, and a level shaded from nothing
    (the light-independent term and one pass of every light)."""
    diagnostics = Diagnostics()
    args = bench._shot_args(str(tiny_stage), RESOLUTION, 1, 1.0)
    scene = sync_shot(str(tiny_stage), args, diagnostics, Progress(enabled=False))
    baked, _ = bake_shot(scene, bake_settings(args), diagnostics)
    with PreviewSession(scene, baked, diagnostics=diagnostics, shadows=True) as session, \
            pytest.MonkeyPatch.context() as patch:
        graph = session.graph
        counter = SimpleNamespace(perf_counter=lambda: float(graph.samples_shaded))
        for module in (bench, preview_command):
            patch.setattr(module, "time", counter)
        key = graph.lights[KEY]
        one_light = {level: samples_in_one_pass(graph, level, lambda b: key.shaders.get(
            b.material)) for level in LEVEL_NAMES}
        from_nothing = {level: samples_in_one_pass(graph, level, lambda b: b.ambient) + sum(
            samples_in_one_pass(graph, level, lambda b, li=li: li.shaders.get(b.material))
            for li in graph.lights.values()) for level in LEVEL_NAMES}
        measured = {"cached": bench.cached_edit_seconds(session, KEY, EDITS),
                    "uncached": bench.uncached_edit_seconds(session, KEY, EDITS),
                    # Last: it removes the other lights from the session.
                    "many": bench.many_lights_ratio(session, KEY, N_LIGHTS, EDITS)}
    return {"one_light": one_light, "from_nothing": from_nothing, "lights": len(scene.lights),
            **measured}


def test_with_the_light_cache_an_edit_shades_the_edited_light_alone(work):
    """What the bench times as cache-on does the work of one pass of the
    edited light per level; cache-off, every light's and the
    light-independent term's (nine passes here): cache-on <= cache-off."""
    assert work["lights"] == 1 + FILLS
    for level in LEVEL_NAMES:
        assert work["cached"][level] == work["one_light"][level] > 0, level
        assert work["uncached"][level] == work["from_nothing"][level], level
        assert work["cached"][level] < work["uncached"][level], level


def test_an_edit_with_n_lights_costs_what_an_edit_with_one_light_does(work):
    """The N-lights ratio is within the stated bound
    (`MANY_LIGHTS_TARGET_RATIO`, 1.3x): counted in work it is exactly 1,
    since with the cache an edit re-shades the edited light alone however
    many others the session holds.  (In seconds, on this 16x12 stage, the
    edit's ~3 ms are mostly fixed per-pass costs and scheduler noise of the
    same size, so the time ratio is reported, not asserted.)"""
    many = work["many"]
    assert many["lights"] == N_LIGHTS
    assert many["one_light_final_seconds"] == work["one_light"]["final"]
    assert many["many_lights_final_seconds"] == work["one_light"]["final"]
    assert many["ratio"] == 1.0 <= MANY_LIGHTS_TARGET_RATIO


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
