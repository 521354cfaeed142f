"""The preview's performance benchmark: the issue's targets, measured.

Run it as ``python -m lightspeed.preview_benchmark [options]``.  On the demo
shot (built into ``--out``) or on ``--stage``, it opens the preview - baking
first when no up-to-date bake with these settings exists - and measures what
a lighting artist feels while editing:

1. the bake and the opening of the session, then the first image of every
   refinement level (coarse, half, pixel, final);
2. one-light edits: ``--edits`` changes of one light's intensity (the demo's
   key light), each followed by every level in turn.  The first edit moves
   the light out of its level caches' base (its contribution is subtracted
   once), so it is reported apart; the median and the maximum of edits 2..N
   are the steady state, together with how many shading passes each edit
   ran and which lights they shaded - an edit should re-shade its own light
   only;
3. progressive brightness: each level's mean RGB relative to the final
   level's, over the whole frame and over covered pixels (alpha > 0), with
   shadows off - a level's single entry per pixel carries the pixel's whole
   weight, so only colours, not brightness, should differ - and again with
   the session's shadows, where the coarse level is brighter by the shadows
   it leaves out (shadow maps are off there by default);
4. many lights: copies of the stage's local lights (sphere, rect, disk,
   cylinder), each moved by a small deterministic offset and dimmed to
   ``intensity * 8 / L``, until the session holds ``--lights`` lights; the
   first image with all of them, then the same one-light edits on one of the
   copies.  The light cache should make an edit's cost independent of how
   many other lights there are;
5. ``render(budget_ms=16)`` called until it converges after one edit - each
   call's level and wall time - as a viewport's redraw loop would;
6. with ``--reference``, the reference (final-frame, CPU) render of the same
   shot and sampling, for the preview's speed-up (it takes minutes).

The targets (the issue's): after a one-light edit, the coarse level within
50 ms and the final level within 1 s; the final level with 64 lights within
1.3x its time with few lights (here: the stage's own lights); the final level
at least 100x faster than the reference render.  The report says which are
met; timings mean what they say only on an otherwise idle machine.

Every time is ``time.perf_counter()`` around a call that reads the image
back (`PreviewSession.render_level`), so the GPU has finished its work.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import statistics
import sys
import time
from dataclasses import replace
from typing import Any, Callable, Sequence

import numpy as np

from lightspeed.cli import build_parser, sync_shot
from lightspeed.command_options import Progress, json_default, parse_positive_int, parse_resolution
from lightspeed.preview_command import DEMO_EDITABLE, LEVEL_NAMES, edit_report, open_preview, \
    timed_levels
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

KEY_LIGHT = "/World/Lights/Key"
LOCAL_LIGHT_TYPES = ("sphere", "rect", "disk", "cylinder")
BUDGET_MS = 16.0
# Alternating factors on the edited light's intensity: every edit changes it.
EDIT_FACTORS = (2.0, 0.5)
# Copies are moved at most this far (scene units) along each axis.
COPY_OFFSET = 0.25
COPY_SEED = 1
# The targets.
COARSE_TARGET_S = 0.050
FINAL_TARGET_S = 1.0
MANY_LIGHTS_TARGET_RATIO = 1.3
REFERENCE_TARGET_SPEEDUP = 100.0
# A level whose brightness, shadows off, is further than this from the
# final's is reported as a problem (the 1%).
BRIGHTNESS_TOLERANCE = 0.01
# render(budget) calls allowed per level before it counts as not progressing.
MAX_CALLS_PER_LEVEL = 4


# ------------------------------------------------------------------ options

def build_benchmark_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m lightspeed.preview_benchmark",
        description="Time the GPU preview against the issue's targets: per-level latency "
                    "after a one-light edit, with the stage's lights and with many, the "
                    "progressive levels' brightness, render(budget) refinement and, "
                    "optionally, the reference render.")
    parser.add_argument("--out", default="lightspeed-benchmark",
                        help="directory for the demo shot and its bake "
                             "(default ./lightspeed-benchmark)")
    parser.add_argument("--stage", help="USD stage to benchmark (default: build the demo shot "
                                        "into --out); its bake goes beside it")
    parser.add_argument("--res", type=parse_resolution, default=(640, 360),
                        help="resolution WxH (default 640x360)")
    parser.add_argument("--samples", type=parse_positive_int, default=4,
                        help="S: S x S visibility samples per pixel (default 4)")
    parser.add_argument("--edits", type=parse_positive_int, default=10,
                        help="one-light edits per measurement (default 10)")
    parser.add_argument("--lights", type=parse_positive_int, default=64,
                        help="lights in the many-lights measurement (default 64)")
    parser.add_argument("--light", default=KEY_LIGHT,
                        help=f"the light whose intensity is edited (default {KEY_LIGHT})")
    parser.add_argument("--reference", action="store_true",
                        help="also time the reference render (minutes)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def preview_args(stage: str, resolution: tuple[int, int], samples: int) -> argparse.Namespace:
    """The options `open_preview` takes, as ``lightspeed bake`` would parse
    them, with every other sampling option at its default."""
    width, height = resolution
    args = build_parser().parse_args(["bake", stage, "--samples", str(samples),
                                      "--res", f"{width}x{height}"])
    args.layer = None
    args.no_bake = False
    return args


# ------------------------------------------------------------------- edits

def intensity_edits(session, light_path: str, count: int, label: str) -> list[dict]:
    """``count`` edits of one light's intensity, alternating around its
    current value, each timed per level with what it re-shaded."""
    _, light = session.scene_lights[light_path]
    attribute = light.param_paths["intensity"]
    base = float(light.params.get("intensity", 1.0))
    entries = []
    for i in range(count):
        value = base * EDIT_FACTORS[i % len(EDIT_FACTORS)]
        mark = len(session.graph.reshaded)
        entry = edit_report(session, f"{label} intensity={value:g}",
                            lambda v=value: session.set(attribute, v))
        entry.pop("_image")
        passes = [(level, light) for level, _block, light in session.graph.reshaded[mark:]]
        entry["lights_reshaded"] = sorted({light for _, light in passes})
        entry["passes_per_level"] = {level: sum(1 for lv, _ in passes if lv == level)
                                     for level in LEVEL_NAMES}
        entries.append(entry)
    return entries


def edit_summary(entries: list[dict], light_path: str) -> dict:
    """The first edit apart; the median and maximum per level of the rest
    (the steady state), and any edit that shaded another light."""
    steady = entries[1:]
    summary: dict[str, Any] = {
        "first": {"seconds": entries[0]["seconds"], "set_seconds": entries[0]["set_seconds"],
                  "shading_passes": entries[0]["shading_passes"]},
        "median": None, "max": None, "median_set_seconds": None,
        "median_shading_passes": None}
    if steady:
        summary["median"] = {level: statistics.median(e["seconds"][level] for e in steady)
                             for level in LEVEL_NAMES}
        summary["max"] = {level: max(e["seconds"][level] for e in steady)
                          for level in LEVEL_NAMES}
        summary["median_set_seconds"] = statistics.median(e["set_seconds"] for e in steady)
        summary["median_shading_passes"] = statistics.median(e["shading_passes"]
                                                             for e in steady)
    summary["other_lights_reshaded"] = sorted(
        {light for e in entries for light in e["lights_reshaded"] if light != light_path})
    summary["edits"] = entries
    return summary


def steady_seconds(summary: dict) -> dict[str, float]:
    """Per level, the steady-state median - or the first edit's when there
    was only one."""
    return summary["median"] or summary["first"]["seconds"]


# -------------------------------------------------------------- brightness

def level_brightness(session) -> dict:
    """Per level, (mean RGB / the final level's) - 1, over the frame and over
    the pixels the final level covers (alpha > 0)."""
    images = {level: session.render_level(level) for level in LEVEL_NAMES}
    covered = images["final"][..., 3] > 0
    means = {level: float(image[..., :3].mean()) for level, image in images.items()}
    covered_means = {level: float(image[covered][:, :3].mean()) if covered.any() else 0.0
                     for level, image in images.items()}

    def relative(values: dict[str, float]) -> dict[str, float | None]:
        final = values["final"]
        return {level: (v / final - 1.0) if final else None for level, v in values.items()}

    return {"mean_rgb": means, "relative": relative(means),
            "covered_mean_rgb": covered_means, "covered_relative": relative(covered_means),
            "covered_pixels": int(covered.sum()), "pixels": int(covered.size)}


# ------------------------------------------------------------ many lights

def light_copies(session, total: int, types: tuple[str, ...] | None = LOCAL_LIGHT_TYPES) -> list:
    """Copies of the session's lights of ``types`` (None: every type),
    cycling through them, until the session would hold ``total`` lights:
    each moved by a small seeded offset and dimmed to
    ``intensity * 8 / total``."""
    present = sorted(session.scene_lights.values(), key=lambda entry: entry[0])
    sources = [light for _, light in present if types is None or light.type in types]
    count = total - len(present)
    if count <= 0:
        return []
    if not sources:
        raise LightspeedError(f"the stage has no {', '.join(types or ())} light to copy")
    offsets = np.random.default_rng(COPY_SEED).uniform(-COPY_OFFSET, COPY_OFFSET, (count, 3))
    next_id = max(light.light_id for _, light in present) + 1
    copies = []
    for i, offset in enumerate(offsets):
        source = sources[i % len(sources)]
        parent, name = source.path.rsplit("/", 1)
        path = f"{parent}/{name}BenchmarkCopy{i:03d}"
        moved = np.array(source.transform, np.float64)
        moved[3, :3] += offset
        intensity = float(source.params.get("intensity", 1.0)) * 8.0 / total
        copies.append(replace(
            source, path=path, light_id=next_id + i, transform=moved,
            params={**source.params, "intensity": intensity},
            param_paths={k: v.replace(source.path, path) for k, v in source.param_paths.items()}))
    return copies


def many_lights(session, total: int, edits: int) -> dict:
    """Add the copies, time the first image with all of them, then edit one
    copy's intensity ``edits`` times."""
    copies = light_copies(session, total)
    clock = time.perf_counter()
    for light in copies:
        session.add_light(light)
    add_seconds = time.perf_counter() - clock
    mark = len(session.graph.reshaded)
    first, _ = timed_levels(session)
    report = {"lights": len(session.scene_lights), "added": len(copies),
              "add_seconds": add_seconds,
              "many_lights_first_seconds": sum(first.values()),
              "first_image_seconds": first,
              "first_image_shading_passes": len(session.graph.reshaded) - mark}
    edited = copies[0].path if copies else next(iter(session.scene_lights))
    report["edited_light"] = edited
    report["edit"] = edit_summary(intensity_edits(session, edited, edits, "copy"), edited)
    return report


# ------------------------------------------------------ progressive render

def budgeted_refinement(session, apply: Callable[[], Any], budget_ms: float = BUDGET_MS) -> dict:
    """After one edit, ``render(budget_ms)`` until converged: per call the
    level it returned, the levels it refreshed and its wall time."""
    apply()
    calls = []
    converged = False
    for _ in range(MAX_CALLS_PER_LEVEL * len(LEVEL_NAMES)):
        clock = time.perf_counter()
        frame = session.render(budget_ms)
        calls.append({"level": frame.level, "seconds": time.perf_counter() - clock,
                      "refreshed": list(frame.seconds), "converged": frame.converged})
        if frame.converged:
            converged = True
            break
    return {"budget_ms": budget_ms, "converged": converged, "calls": calls,
            "seconds_to_converge": sum(c["seconds"] for c in calls) if converged else None}


# -------------------------------------------------------------- reference

def reference_seconds(scene, args: argparse.Namespace, diagnostics: Diagnostics,
                      progress: Callable) -> float:
    """Wall seconds of ``lightspeed render``'s reference render of the shot
    with the same sampling (images discarded)."""
    from lightspeed.bake.reference_render import render_reference
    from lightspeed.cli import reference_settings

    clock = time.perf_counter()
    render_reference(scene, reference_settings(args, shadows=True), diagnostics, progress)
    return time.perf_counter() - clock


# ------------------------------------------------------------- the report

def targets(report: dict) -> dict:
    """Each of the issue's targets: the measured value, the limit, met."""
    one = steady_seconds(report["one_light"])
    rows = {"coarse_after_edit_seconds": (one["coarse"], COARSE_TARGET_S, "<="),
            "final_after_edit_seconds": (one["final"], FINAL_TARGET_S, "<=")}
    ratios = report.get("many_lights", {}).get("ratio")
    if ratios:
        rows["many_lights_final_ratio"] = (ratios["final"], MANY_LIGHTS_TARGET_RATIO, "<=")
    if report.get("reference_seconds"):
        rows["reference_speedup"] = (report["reference_speedup"], REFERENCE_TARGET_SPEEDUP, ">=")
    return {name: {"value": value, "limit": limit,
                   "met": value <= limit if sense == "<=" else value >= limit}
            for name, (value, limit, sense) in rows.items()}


def problems(report: dict) -> list[str]:
    """What the numbers say is wrong with the preview, one line each."""
    found = []
    for name in ("one_light", "many_lights"):
        summary = report[name] if name == "one_light" else report.get(name, {}).get("edit")
        if summary and summary["other_lights_reshaded"]:
            found.append(f"{name}: an intensity edit re-shaded other lights: "
                         + ", ".join(summary["other_lights_reshaded"]))
    for where in ("relative", "covered_relative"):
        for level, value in report["brightness"][where].items():
            if value is not None and abs(value) > BRIGHTNESS_TOLERANCE:
                found.append(f"brightness: {level} is {100 * value:+.2f}% from final "
                             f"({where.replace('_', ' ')})")
    for name in ("progressive", "many_lights_progressive"):
        run = report.get(name)
        if run is None:
            continue
        if not run["converged"]:
            found.append(f"{name}: render(budget_ms={run['budget_ms']:g}) did not converge "
                         f"in {len(run['calls'])} calls")
        order = [LEVEL_NAMES.index(c["level"]) for c in run["calls"]]
        if any(b < a for a, b in zip(order, order[1:])):
            found.append(f"{name}: render(budget) went back to a coarser level")
    return found


def run_benchmark(options: argparse.Namespace, diagnostics: Diagnostics,
                  progress: Progress, command: Sequence[str]) -> dict:
    """Every measurement of the module docstring, in order, on one session."""
    os.makedirs(options.out, exist_ok=True)
    if options.stage:
        stage, editable = options.stage, ()
    else:
        from lightspeed.demo_stage import build_demo_stage

        stage, editable = str(build_demo_stage(options.out)), DEMO_EDITABLE
    args = preview_args(stage, options.res, options.samples)
    session, opened = open_preview(args, diagnostics, progress, sync_shot, editable)
    report: dict[str, Any] = {
        "stage": os.path.abspath(stage), "bake": opened["bake"], "layer": opened["layer"],
        "previous_bake": opened["previous"], "gl_renderer": opened["gl_renderer"],
        "resolution": [session.bake.width, session.bake.height], "samples": options.samples,
        "stage_lights": len(session.scene_lights),
        "bake_seconds": opened["phase_seconds"]["bake"],
        "open_seconds": opened["phase_seconds"]["open"],
        # What opening compiled (most of "open" on llvmpipe) and the disk cache.
        "shaders": opened.get("shaders")}
    with session:
        if options.light not in session.scene_lights:
            raise LightspeedError(f"{options.light}: no such light on the stage (--light)")
        report["first_image_seconds"], _ = timed_levels(session)
        progress("one light", 0.0)
        report["edited_light"] = options.light
        report["one_light"] = edit_summary(
            intensity_edits(session, options.light, options.edits, "key"), options.light)
        shadows = session.graph.shadows
        session.set_shadows(False)
        report["brightness"] = level_brightness(session)
        session.set_shadows(shadows)
        report["brightness_with_shadows"] = level_brightness(session) if shadows else None
        key = session.scene_lights[options.light][1]
        attribute = key.param_paths["intensity"]
        report["progressive"] = budgeted_refinement(
            session, lambda: session.set(attribute, 1.25 * float(key.params["intensity"])))
        progress("many lights", 0.5)
        many = many_lights(session, options.lights, options.edits)
        few_steady, many_steady = steady_seconds(report["one_light"]), steady_seconds(many["edit"])
        many["ratio"] = {level: many_steady[level] / few_steady[level] for level in LEVEL_NAMES}
        report["many_lights"] = many
        copy = session.scene_lights[many["edited_light"]][1]
        report["many_lights_progressive"] = budgeted_refinement(
            session, lambda: session.set(copy.param_paths["intensity"],
                                         1.25 * float(copy.params["intensity"])))
        progress("many lights", 1.0)
        scene = session.scene
    if options.reference:
        report["reference_seconds"] = reference_seconds(scene, args, diagnostics, progress)
        report["reference_speedup"] = (report["reference_seconds"]
                                       / steady_seconds(report["one_light"])["final"])
    report["targets"] = targets(report)
    report["problems"] = problems(report)
    report["machine"] = {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                         "python": platform.python_version()}
    report["command"] = shlex.join([sys.executable, "-m", "lightspeed.preview_benchmark",
                                    *command])
    return report


# ------------------------------------------------------------------- table

def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{1000 * seconds:.1f}"


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:+.2f}%"


def _compile_text(shaders: dict | None) -> str:
    """", of which compiling N programs X s (disk cache: +E entries)"."""
    if not shaders:
        return ""
    added = shaders.get("disk_cache", {}).get("entries_added")
    cache = "disk cache off" if added is None else f"disk cache +{added} entries"
    return (f", of which compiling {shaders['programs_compiled']} programs "
            f"{shaders['compile_seconds']:.2f} s ({cache})")


def _ratio(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}x"


def _row(label: str, values: dict | None, cell: Callable[[Any], str] = _ms) -> str:
    values = values or {}
    return f"  {label:34s}" + "".join(f"{cell(values.get(level)):>10s}" for level in LEVEL_NAMES)


def format_report(report: dict) -> str:
    """The report as a table, levels as columns (milliseconds unless said)."""
    one, many = report["one_light"], report["many_lights"]
    w, h = report["resolution"]
    lines = [f"preview benchmark: {report['stage']}",
             f"  {w}x{h}, {report['samples']}x{report['samples']} samples, bake "
             f"{report['bake']} ({report['previous_bake']}) on {report['gl_renderer']}",
             f"  {report['machine']['platform']}, {report['machine']['cpu_count']} CPUs",
             f"  bake {report['bake_seconds']:.2f} s, open {report['open_seconds']:.2f} s"
             + _compile_text(report.get("shaders")),
             "", f"  {'':34s}" + "".join(f"{level:>10s}" for level in LEVEL_NAMES),
             _row("first image (ms)", report["first_image_seconds"]),
             f"  {report['stage_lights']} stage lights, {len(one['edits'])} edits of "
             f"{report['edited_light']}:",
             _row("  first edit (ms)", one["first"]["seconds"]),
             _row("  median, edits 2..N (ms)", one["median"]),
             _row("  max, edits 2..N (ms)", one["max"]),
             _row("  passes per edit (last)", one["edits"][-1]["passes_per_level"], str),
             "  brightness vs final, shadows off:",
             _row("  frame", report["brightness"]["relative"], _percent),
             _row("  covered pixels", report["brightness"]["covered_relative"], _percent),
             *([] if report["brightness_with_shadows"] is None else [
                 "  brightness vs final, shadows on (none at coarse):",
                 _row("  frame", report["brightness_with_shadows"]["relative"], _percent)]),
             f"  {many['lights']} lights ({many['added']} copies added in "
             f"{many['add_seconds']:.2f} s), edits of {many['edited_light']}:",
             _row("  first image (ms)", many["first_image_seconds"]),
             _row("  first edit (ms)", many["edit"]["first"]["seconds"]),
             _row("  median, edits 2..N (ms)", many["edit"]["median"]),
             _row("  max, edits 2..N (ms)", many["edit"]["max"]),
             _row("  passes per edit (last)", many["edit"]["edits"][-1]["passes_per_level"],
                  str),
             _row(f"  median vs {report['stage_lights']} lights", many["ratio"], _ratio), ""]
    for name in ("progressive", "many_lights_progressive"):
        run = report[name]
        calls = ", ".join(("+".join(c["refreshed"]) or "nothing new") + f" {_ms(c['seconds'])}"
                          for c in run["calls"])
        state = "converged" if run["converged"] else "NOT converged"
        lines.append(f"  {name} render(budget_ms={run['budget_ms']:g}), ms per call: "
                     f"{calls} ({state})")
    if report.get("reference_seconds"):
        lines.append(f"  reference render {report['reference_seconds']:.1f} s: the final level "
                     f"is {report['reference_speedup']:.0f}x faster")
    lines.append("  targets:")
    for name, t in report["targets"].items():
        lines.append(f"    {name:28s} {t['value']:10.4g} (limit {t['limit']:g}) "
                     + ("met" if t["met"] else "NOT MET"))
    lines.extend(f"  problem: {p}" for p in report["problems"])
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    command = list(sys.argv[1:] if argv is None else argv)
    options = build_benchmark_parser().parse_args(command)
    start = time.perf_counter()
    progress = Progress(enabled=not options.json)
    diagnostics = Diagnostics()
    try:
        report = run_benchmark(options, diagnostics, progress, command)
    except (LightspeedError, OSError, ValueError) as exc:
        progress.done()
        print(f"lightspeed benchmark: error: {exc}", file=sys.stderr)
        if options.json:
            print(json.dumps({"ok": False, "error": str(exc)}))
        return 1
    progress.done()
    report["seconds"] = time.perf_counter() - start
    report["warnings"] = [str(w) for w in diagnostics.warnings]
    if options.json:
        print(json.dumps({"ok": True, **report}, default=json_default))
    else:
        print(format_report(report))
        for w in report["warnings"]:
            print(f"warning: {w}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
