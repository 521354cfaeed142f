"""``lightspeed bench``: speed against accuracy, measured in one run.

A lighting artist trades accuracy for speed with a handful of knobs: the
refinement level (paper 5.2), the shading rate (3.4), the visibility
samples per pixel, the shadow-map size (6.1) and whether the light cache
(5.3) is used.  This harness walks a grid of them on one stage and, for
every cell, measures

* the bake's wall time (per samples x shading rate; in memory, not written),
* the latency of a one-light edit at each refinement level (the median of
  ``--edits`` intensity edits after one warm-up edit; with the cache, each
  level brought up to date in turn as progressive refinement does; without
  it, each level shaded from nothing),
* the error of the level's image against the reference render (the
  final-frame renderer with ray-traced shadows, at the grid's most samples
  per pixel: the image every preview setting approximates), with the
  metrics of `image_metrics.py`,

then prints a table and, with ``--plot``, draws error against time with the
Pareto front (the cells no other cell beats on both) marked.  It also
reports the ratios the README promises - final refinement against the
reference render, bake against the reference render, edit cost with N lights
against one light, shading samples and IFB entries against pixels and hits,
unique against dynamic cache channels - the light cache's drift over random
edits of intensities from 1e-6 to 1e6, and per bake what the scene required
(`bake/scene_requirements.py`).  Absolute times carry the machine and the GL
renderer; only the ratios travel.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from typing import Any, Callable

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

LEVEL_NAMES = ("coarse", "half", "pixel", "final")
DEFAULT_SAMPLES = (2, 4)
DEFAULT_SHADING_RATES = (0.25, 1.0, 2.0)  # 0.25: per-sample shading at S <= 4
DEFAULT_SHADOW_MAPS = (256, 1024)
DEMO_RESOLUTION = (320, 180)
DEMO_KEY_LIGHT = "/World/Lights/Key"
# Alternating factors on the edited light's intensity: every edit changes it.
EDIT_FACTORS = (2.0, 0.5)
# The drift run: intensities log-uniform over the issue's range.
DRIFT_RANGE = (-6.0, 6.0)
DRIFT_SEED = 8


# ------------------------------------------------------------------ setup

def _shot_args(stage: str, resolution: tuple[int, int] | None, samples: int,
               shading_rate: float = 1.0) -> argparse.Namespace:
    """The options `lightspeed bake` would parse for these settings, every
    other sampling option at its default."""
    from lightspeed.cli import build_parser

    argv = ["bake", stage, "--samples", str(samples), "--shading-rate", str(shading_rate)]
    if resolution:
        argv += ["--res", f"{resolution[0]}x{resolution[1]}"]
    return build_parser().parse_args(argv)


def reference_render(stage: str, resolution, samples: int, out_dir: str,
                     diagnostics: Diagnostics, progress: Callable) -> tuple[np.ndarray, float, str]:
    """(beauty RGB, wall seconds, EXR path): the final-frame render with
    ray-traced shadows, written to ``out_dir`` for `lightspeed compare`."""
    from lightspeed.bake.image_output import write_exr
    from lightspeed.bake.reference_render import render_reference
    from lightspeed.cli import sync_shot, reference_settings

    args = _shot_args(stage, resolution, samples)
    scene = sync_shot(stage, args, diagnostics, progress)
    clock = time.perf_counter()
    result = render_reference(scene, reference_settings(args, shadows=True), diagnostics,
                              progress)
    seconds = time.perf_counter() - clock
    path = os.path.join(out_dir, f"reference_s{samples}.exr")
    write_exr(result, path, {"stage": os.path.abspath(stage), "samples": samples}, diagnostics)
    return np.asarray(result.beauty, np.float64)[..., :3], seconds, os.path.abspath(path)


# ------------------------------------------------------------------ edits

def _edited_attribute(session, light_path: str) -> tuple[str, float]:
    _, light = session.scene_lights[light_path]
    return light.param_paths["intensity"], float(light.params.get("intensity", 1.0))


def cached_edit_seconds(session, light_path: str, edits: int) -> dict[str, float]:
    """Per level, the median seconds to bring it up to date after a
    one-light intensity edit (each level in turn, the light cache on)."""
    from lightspeed.preview_command import timed_levels

    attribute, base = _edited_attribute(session, light_path)
    runs = []
    for i in range(edits + 1):  # the first: the light leaves the cache's base
        session.set(attribute, base * EDIT_FACTORS[i % len(EDIT_FACTORS)])
        runs.append(timed_levels(session)[0])
    session.set(attribute, base)
    return {level: statistics.median(r[level] for r in runs[1:]) for level in LEVEL_NAMES}


def uncached_edit_seconds(session, light_path: str, edits: int) -> dict[str, float]:
    """Per level, the median seconds to shade it from nothing after a
    one-light edit: what the light cache saves."""
    attribute, base = _edited_attribute(session, light_path)
    seconds: dict[str, list[float]] = {level: [] for level in LEVEL_NAMES}
    for i in range(edits):
        session.set(attribute, base * EDIT_FACTORS[i % len(EDIT_FACTORS)])
        for level in LEVEL_NAMES:
            clock = time.perf_counter()
            session.render_uncached(level)  # reads the image back: the GPU is done
            seconds[level].append(time.perf_counter() - clock)
    session.set(attribute, base)
    return {level: statistics.median(values) for level, values in seconds.items()}


def level_errors(session, reference: np.ndarray, cached: bool) -> dict[str, dict]:
    """Per level, the image's error against the reference."""
    from lightspeed.image_metrics import image_error

    errors = {}
    for level in LEVEL_NAMES:
        image = session.render_level(level) if cached else session.render_uncached(level)
        errors[level] = image_error(np.asarray(image, np.float64)[..., :3], reference)
    return errors


# ------------------------------------------------------------------ ratios

def many_lights_ratio(session, light_path: str, total: int, edits: int) -> dict:
    """The final level's edit latency with ``total`` lights against with the
    edited light alone (the others removed, then copies of it added, of
    whatever type it is)."""
    from lightspeed.preview_benchmark import light_copies

    for path in [p for p in session.scene_lights if p != light_path]:
        session.remove_light(path)
    one = cached_edit_seconds(session, light_path, edits)["final"]
    for light in light_copies(session, total, types=None):
        session.add_light(light)
    many = cached_edit_seconds(session, light_path, edits)["final"]
    return {"lights": len(session.scene_lights), "one_light_final_seconds": one,
            "many_lights_final_seconds": many, "ratio": many / one}


def light_cache_drift(session, edits: int, level: str = "coarse") -> dict:
    """``edits`` random intensity edits, 10^U(-6, 6), at ``level``: the
    largest |cached - fresh| in units of the cache's stated bound (at most
    1 holds; `graph/preview_graph.py` ``DRIFT_*``) and the base rebuilds."""
    from lightspeed.graph.preview_graph import DRIFT_RELATIVE, FLOAT32_ULP

    rng = np.random.default_rng(DRIFT_SEED)
    paths = sorted(session.scene_lights)
    attributes = [_edited_attribute(session, p)[0] for p in paths]
    graph = session.graph
    worst, checks = 0.0, max(1, edits // 10)
    for step in range(edits):
        session.set(attributes[int(rng.integers(len(paths)))],
                    float(10.0 ** rng.uniform(*DRIFT_RANGE)))
        cached = graph.render_level(level)[..., :3].astype(np.float64)
        if step % checks == checks - 1 or step == edits - 1:
            # The bound: the cache's allowance plus both sides' rounding,
            # (n + 8) ulps (tests/test_light_cache_drift.py derives it).
            allowed = graph.light_cache_drift(level)["allowed"]
            fresh = graph.render_uncached(level)[..., :3].astype(np.float64)
            ulps = (len(graph.lights) + 8) * FLOAT32_ULP
            bound = (DRIFT_RELATIVE + ulps) * np.abs(fresh) + allowed + 1e-38
            worst = max(worst, float((np.abs(cached - fresh) / bound).max()))
    drift = graph.light_cache_drift(level)
    return {"edits": edits, "level": level, "worst_error_over_bound": worst,
            "rebuilds": drift["rebuilds"], "checks": drift["checks"],
            "bound_relative": drift["relative"], "bound_absolute": drift["absolute"]}


def bake_ratios(stats: dict) -> dict:
    """The bake's size ratios (paper Figs. 3-4 and 4-2)."""
    channels = stats["channels"].values()
    dynamic = sum(c["dynamic_scalars"] for c in channels)
    unique = sum(c["unique_scalars"] for c in channels)
    return {"shading_samples_per_covered_pixel":
            stats["shading_samples"] / max(stats["covered_pixels"], 1),
            "ifb_entries_per_hit": stats["ifb_entries"] / max(stats["hits"], 1),
            "unique_channels_per_dynamic": unique / dynamic if dynamic else 0.0}


# ------------------------------------------------------------------ pareto

# Errors this close (relative) are one error: the light cache and a fresh
# evaluation differ by rounding (within 2^-12), which must not make the
# slower of two equal images look more accurate.
ERROR_TIE = 1e-3


def pareto_front(points: list[tuple[float, float]], tie: float = ERROR_TIE) -> list[bool]:
    """Per (time, error) point, whether no other point is at least as good
    on both and better on one (errors within ``tie`` of each other, relative,
    counting as equal)."""
    def beats(a: tuple[float, float], b: tuple[float, float]) -> bool:
        (ta, ea), (tb, eb) = a, b
        no_worse = ta <= tb and ea <= eb * (1.0 + tie)
        return no_worse and (ta < tb or ea < eb * (1.0 - tie))

    return [not any(beats(other, point) for j, other in enumerate(points) if j != i)
            for i, point in enumerate(points)]


def write_plot(rows: list[dict], path: str, title: str) -> str:
    """Error (mean abs, % of the reference max) against edit latency, one
    marker per level, the Pareto front joined; written aside and renamed."""
    try:
        import matplotlib
    except ImportError:
        raise LightspeedError("--plot needs matplotlib (pip install matplotlib, or the "
                              "package's [bench] extra)") from None
    matplotlib.use("Agg")
    from matplotlib import pyplot, ticker

    from lightspeed.bake.image_output import atomic_write

    figure, axes = pyplot.subplots(figsize=(8, 5.5), dpi=110)
    markers = dict(zip(LEVEL_NAMES, "v^os"))
    for level in LEVEL_NAMES:
        for cached, fill in ((True, None), (False, "none")):
            chosen = [r for r in rows if r["level"] == level and r["light_cache"] == cached]
            if chosen:
                axes.scatter([1000 * r["edit_seconds"] for r in chosen],
                             [max(r["mean_abs_error_percent"], 1e-6) for r in chosen],
                             marker=markers[level], facecolors=fill,
                             edgecolors="C%d" % LEVEL_NAMES.index(level),
                             c=None if fill else "C%d" % LEVEL_NAMES.index(level),
                             label=f"{level}{'' if cached else ' (no light cache)'}")
    front = sorted((1000 * r["edit_seconds"], max(r["mean_abs_error_percent"], 1e-6), r)
                   for r in rows if r["pareto"])
    axes.plot([f[0] for f in front], [f[1] for f in front], "k--", lw=1, label="Pareto front")
    for t, e, r in front:
        axes.annotate(f"S{r['samples']} r{r['shading_rate']:g} sm{r['shadow_map']}",
                      (t, e), fontsize=7, xytext=(4, 3), textcoords="offset points")
    axes.set_xscale("log")
    axes.set_yscale("log")
    for axis, low, high in ((axes.xaxis, *axes.get_xlim()), (axes.yaxis, *axes.get_ylim())):
        axis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        # Within a decade the minor ticks need labels; across several they crowd.
        axis.set_minor_formatter(ticker.FormatStrFormatter("%g") if high < 10 * low
                                 else ticker.NullFormatter())
    axes.set_xlabel("edit latency (ms)")
    axes.set_ylabel("mean abs error (% of reference max)")
    axes.set_title(title, fontsize=9)
    axes.legend(fontsize=7)
    axes.grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    atomic_write(path, lambda temp: figure.savefig(temp, format="png"))
    pyplot.close(figure)
    return os.path.abspath(path)


# ------------------------------------------------------------------ driver

def run_bench(stage: str, *, resolution, samples: list[int], shading_rates: list[float],
              shadow_maps: list[int], edits: int, light: str | None, lights: int,
              drift_edits: int, out_dir: str, diagnostics: Diagnostics,
              progress: Callable) -> dict:
    """Every measurement of the module docstring: the report as a dict."""
    from lightspeed.bake.bake_pipeline import bake_shot
    from lightspeed.bake.scene_requirements import scene_requirements
    from lightspeed.cli import sync_shot, bake_settings
    from lightspeed.delegate.preview_session import PreviewSession

    reference, reference_seconds, reference_exr = reference_render(
        stage, resolution, max(samples), out_dir, diagnostics, progress)
    rows: list[dict] = []
    bakes: list[dict] = []
    renderer = None
    ratios: dict[str, Any] = {}
    cells = len(samples) * len(shading_rates)
    for n, (s, rate) in enumerate((s, r) for s in samples for r in shading_rates):
        progress(f"S{s} r{rate:g}", n / cells)
        args = _shot_args(stage, resolution, s, rate)
        scene = sync_shot(stage, args, diagnostics, progress)
        clock = time.perf_counter()
        bake, _ = bake_shot(scene, bake_settings(args), diagnostics)
        bake_seconds = time.perf_counter() - clock
        entry = {"samples": s, "shading_rate": rate, "bake_seconds": bake_seconds,
                 **bake_ratios(bake.stats), "requirements": scene_requirements(bake)}
        bakes.append(entry)
        with PreviewSession(scene, bake, diagnostics=diagnostics, shadows=True) as session:
            renderer = session.graph.renderer
            edited = light or (DEMO_KEY_LIGHT if DEMO_KEY_LIGHT in session.scene_lights
                               else min(session.scene_lights, default=None))
            if edited not in session.scene_lights:
                raise LightspeedError(f"{edited}: no such light on the stage (--light)")
            entry["edited_light"] = edited
            for size in shadow_maps:
                session.graph.set_shadow_map_size(size)
                for cached in (True, False):
                    seconds = (cached_edit_seconds if cached else uncached_edit_seconds)(
                        session, edited, edits)
                    for level, error in level_errors(session, reference, cached).items():
                        rows.append({"samples": s, "shading_rate": rate, "shadow_map": size,
                                     "light_cache": cached, "level": level,
                                     "bake_seconds": bake_seconds,
                                     "edit_seconds": seconds[level], **error})
            if n == 0:
                ratios["light_cache_drift"] = light_cache_drift(session, drift_edits)
                ratios["many_lights"] = many_lights_ratio(session, edited, lights, edits)
    front = pareto_front([(r["edit_seconds"], r["mean_abs_error_percent"]) for r in rows])
    for row, on_front in zip(rows, front):
        row["pareto"] = on_front
    # The ratios are the most accurate bake's: the most samples, the finest
    # shading rate.
    best = next(b for b in bakes if b["samples"] == max(samples)
                and b["shading_rate"] == min(shading_rates))
    final = min(r["edit_seconds"] for r in rows if r["level"] == "final" and r["light_cache"]
                and r["samples"] == best["samples"] and r["shading_rate"] == best["shading_rate"])
    ratios.update({
        "reference_seconds": reference_seconds,
        "final_refinement_speedup_over_reference": reference_seconds / final,
        "bake_over_reference": best["bake_seconds"] / reference_seconds,
        "edit_with_n_lights_over_one_light": ratios["many_lights"]["ratio"],
        "shading_samples_per_covered_pixel": best["shading_samples_per_covered_pixel"],
        "ifb_entries_per_hit": best["ifb_entries_per_hit"],
        "unique_channels_per_dynamic": best["unique_channels_per_dynamic"],
        "ratios_from": {"samples": best["samples"], "shading_rate": best["shading_rate"]},
        "light_cache_speedup_final": _cache_speedup(rows)})
    return {"stage": os.path.abspath(stage), "reference_exr": reference_exr,
            "reference_samples": max(samples), "gl_renderer": renderer,
            "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                        "processor": platform.processor() or platform.machine(),
                        "python": platform.python_version()},
            "grid": {"samples": samples, "shading_rates": shading_rates,
                     "shadow_maps": shadow_maps, "levels": list(LEVEL_NAMES),
                     "light_cache": [True, False], "edits": edits},
            "bakes": bakes, "rows": rows, "ratios": ratios}


def _cache_speedup(rows: list[dict]) -> float:
    """The final level's median uncached over cached edit latency."""
    pairs = {}
    for r in rows:
        if r["level"] == "final":
            key = (r["samples"], r["shading_rate"], r["shadow_map"])
            pairs.setdefault(key, {})[r["light_cache"]] = r["edit_seconds"]
    return statistics.median(p[False] / p[True] for p in pairs.values())


# ------------------------------------------------------------------- text

def format_bench(report: dict) -> str:
    """The grid as a table (Pareto cells starred), then the ratios."""
    ratios = report["ratios"]
    lines = [f"lightspeed bench: {report['stage']}",
             f"  {report['machine']['platform']}, {report['machine']['cpu_count']} CPUs, "
             f"GL {report['gl_renderer']}",
             f"  reference: {report['reference_samples']}x{report['reference_samples']} "
             f"samples, ray-traced shadows, {ratios['reference_seconds']:.1f} s "
             f"({report['reference_exr']})", "",
             f"  {'S':>2} {'rate':>4} {'smap':>5} {'cache':>5} {'level':>6} {'bake s':>7} "
             f"{'edit ms':>8} {'mean %':>8} {'max %':>8} {'rel MSE':>9} {'>1/255':>7} "
             f"{'FLIP':>6}"]
    for r in report["rows"]:
        flip = "-" if r["flip"] is None else f"{r['flip']:.3f}"
        lines.append(
            f"{'*' if r['pareto'] else ' '} {r['samples']:>2} {r['shading_rate']:>4g} "
            f"{r['shadow_map']:>5} {'on' if r['light_cache'] else 'off':>5} {r['level']:>6} "
            f"{r['bake_seconds']:>7.2f} {1000 * r['edit_seconds']:>8.1f} "
            f"{r['mean_abs_error_percent']:>8.3f} {r['max_abs_error_percent']:>8.2f} "
            f"{r['relative_mse']:>9.2e} {r['fraction_over_1_255']:>7.3f} {flip:>6}")
    drift = ratios["light_cache_drift"]
    many = ratios["many_lights"]
    lines += ["  (* on the Pareto front of edit latency against mean error)", "",
              f"  ratios (the bake of S{ratios['ratios_from']['samples']} "
              f"r{ratios['ratios_from']['shading_rate']:g}):",
              f"    final refinement vs reference render: "
              f"{ratios['final_refinement_speedup_over_reference']:.0f}x faster",
              f"    bake vs reference render:            {ratios['bake_over_reference']:.3f}",
              f"    edit with {many['lights']} lights vs 1 light:      "
              f"{ratios['edit_with_n_lights_over_one_light']:.2f}x",
              f"    light cache speed-up (final level):   "
              f"{ratios['light_cache_speedup_final']:.2f}x",
              f"    shading samples per covered pixel:    "
              f"{ratios['shading_samples_per_covered_pixel']:.3f}",
              f"    IFB entries per hit:                  {ratios['ifb_entries_per_hit']:.3f}",
              f"    unique / dynamic cache channels:      "
              f"{ratios['unique_channels_per_dynamic']:.3f}",
              f"    light cache drift over {drift['edits']} edits (1e-6..1e6): "
              f"{drift['worst_error_over_bound']:.3g} of its bound, {drift['rebuilds']} "
              f"rebuilds in {drift['checks']} checks"]
    from lightspeed.bake.scene_requirements import format_scene_requirements

    first = report["bakes"][0]
    lines += ["", f"  what the scene required (S{first['samples']} "
                  f"r{first['shading_rate']:g}):",
              *("    " + line for line in
                format_scene_requirements(first["requirements"]).splitlines())]
    return "\n".join(lines)


def cmd_bench(args, diagnostics: Diagnostics, progress: Callable) -> dict:
    """The ``lightspeed bench`` command (see `lightspeed.cli`)."""
    os.makedirs(args.out, exist_ok=True)
    resolution = args.res
    if args.stage:
        stage = args.stage
        if not os.path.isfile(stage):
            raise LightspeedError(f"{stage}: no such stage file")
    else:
        from lightspeed.demo_stage import build_demo_stage

        stage = str(build_demo_stage(args.out))
        resolution = resolution or DEMO_RESOLUTION
    report = run_bench(stage, resolution=resolution,
                       samples=list(args.samples or DEFAULT_SAMPLES),
                       shading_rates=list(args.shading_rate or DEFAULT_SHADING_RATES),
                       shadow_maps=list(args.shadow_map or DEFAULT_SHADOW_MAPS),
                       edits=args.edits, light=args.light, lights=args.lights,
                       drift_edits=args.drift_edits, out_dir=args.out,
                       diagnostics=diagnostics, progress=progress)
    report["outputs"] = [report["reference_exr"]]
    if args.plot:
        title = (f"{os.path.basename(stage)} - {report['machine']['platform']}, "
                 f"{report['gl_renderer']}")
        report["outputs"].append(write_plot(report["rows"], args.plot, title))
    report["_text"] = format_bench(report)
    return report
