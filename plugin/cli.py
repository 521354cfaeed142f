"""The `lightspeed` command line.

Conventions every command follows:

* ``--json`` prints exactly one JSON object on stdout when the command ends,
  with at least ``ok``, ``seconds`` and ``outputs`` (the paths written);
* an error exits with status 1 and one line on stderr naming the file, prim,
  attribute or option (with its value) at fault - a command line that does
  not parse too, and a request estimated to need more memory than the
  machine has (in ``--json`` mode the object also carries it);
* every option is checked before the work (`check_before_work`,
  `lightspeed.command_checks`): a refused command has synced, baked,
  compiled and written nothing;
* long work draws a progress bar on stderr when it is a terminal, and stays
  quiet in ``--json`` mode;
* outputs are written aside and renamed into place, never half-written.

Commands: ``info`` (what a stage syncs to), ``render`` (the reference
final-frame render), ``demo`` (build the embedded demo shot, render it, bake
it and run a scripted preview session), ``specialize`` (split the materials,
write the dynamic GLSL), ``bake`` (the deep and indirect framebuffers and the
bake layer beside the stage), ``preview`` (the GPU preview of a bake, with
edits), ``view`` (the light editor), ``compare`` (fidelity metrics of an image
against a reference), ``bench`` (speed against accuracy over a grid of
settings), ``plugin-path`` (where the Plug registration lives).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Sequence

from lightspeed.command_checks import is_time_code
from lightspeed.command_options import (Progress, json_default, parse_positive_float,
                                        parse_positive_int, parse_resolution)
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

DEFAULT_SAMPLES = 4
DEMO_SAMPLES = 2


class CommandLineError(LightspeedError):
    """A command line that does not parse: an unknown option, a missing
    value, a value of the wrong kind or out of range.

    argparse would print its usage block and exit with status 2; the
    commands' contract is one line naming the option and the value, status
    1, and - with ``--json`` - the one JSON object with ``ok`` false.  So
    the parser raises this and `main` reports it like any other error."""

    def __init__(self, message: str, prog: str):
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    """argparse, whose errors are `CommandLineError` (its subcommands'
    parsers are of the same class)."""

    def error(self, message: str):  # type: ignore[override]
        raise CommandLineError(message, self.prog)


def _finite_float(text: str) -> float:
    """A number that is neither NaN nor infinite (a time code)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, not {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, not {text!r}")
    if not is_time_code(value):  # 1e300 is finite, its 32-bit shutter times are not
        raise argparse.ArgumentTypeError(f"expected a time code within +-3.4e38 (a 32-bit "
                                         f"float), not {text!r}")
    return value


MAX_SEED = 2 ** 63 - 1  # seeds feed numpy's PCG64 (unsigned) and int64 hashes


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, not {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer from 0 to 2^63-1, not {text!r}")
    return value


def _int_list(text: str) -> list[int]:
    return [parse_positive_int(v) for v in text.split(",")]


def _float_list(text: str) -> list[float]:
    return [parse_positive_float(v) for v in text.split(",")]


def _add_render_options(p: argparse.ArgumentParser, default_samples: int) -> None:
    _add_sampling_options(p, default_samples)
    p.add_argument("--no-shadows", action="store_true", help="render without ray-traced shadows")
    p.add_argument("--display", help="OCIO display for the PNG (default: the config's)")
    p.add_argument("--view", help="OCIO view for the PNG (default: the display's)")


def _add_sampling_options(p: argparse.ArgumentParser, default_samples: int) -> None:
    """What decides a frame's visibility samples: shared by render and bake,
    so equal options give the same samples and hits."""
    p.add_argument("--camera", help="camera prim path (default: the render settings' camera, "
                                    "else the first camera on the stage, else a framing "
                                    "camera authored into the lighting layer)")
    _add_default_lights_option(p)
    p.add_argument("--frame", type=_finite_float,
                   help="time code to render (default: the stage's start)")
    p.add_argument("--res", type=parse_resolution,
                   help="resolution WxH (default: the render settings')")
    p.add_argument("--samples", type=parse_positive_int, default=default_samples,
                   help=f"S: S x S visibility samples per pixel (default {default_samples})")
    p.add_argument("--seed", type=_seed, default=0, help="sampling seed (default 0)")
    p.add_argument("--light-samples", type=parse_positive_int, default=4,
                   help="samples per area/dome light per shading point (default 4)")
    p.add_argument("--motion-samples", type=parse_positive_int,
                   help="motion times across the shutter (default: min(S*S, 32))")
    p.add_argument("--filter", choices=("box", "triangle", "gaussian"), default="gaussian",
                   help="pixel filter (default gaussian)")
    p.add_argument("--filter-width", type=parse_positive_float, default=2.0,
                   help="pixel filter width in pixels (default 2)")
    p.add_argument("--material-purpose", choices=("full", "preview"), default="full",
                   help="material binding purpose (default full)")


def _add_default_lights_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--default-lights", choices=("rig", "none"), default="rig",
                   help="for a stage without lights: 'rig' authors a dome and a key light "
                        "into the lighting layer (default), 'none' renders it unlit")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="lightspeed", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    info = sub.add_parser("info", help="print what a stage syncs to and every skipped prim")
    info.add_argument("stage", help="USD stage file")
    info.add_argument("--camera", help="camera prim path (default as for render)")
    info.add_argument("--frame", type=_finite_float)
    info.add_argument("--res", type=parse_resolution, help="resolution WxH (default: the render "
                                                      "settings')")
    _add_default_lights_option(info)
    info.add_argument("--material-purpose", choices=("full", "preview"), default="full")
    info.add_argument("--json", action="store_true", help="print one JSON object")

    render = sub.add_parser("render", help="reference (final-frame) render to a multi-part EXR")
    render.add_argument("stage", help="USD stage file")
    _add_render_options(render, DEFAULT_SAMPLES)
    render.add_argument("--out", help="EXR to write (default: <stage name>.exr here)")
    render.add_argument("--png", help="display PNG to write (default: beside the EXR)")
    render.add_argument("--json", action="store_true", help="print one JSON object")

    demo = sub.add_parser("demo", help="build the embedded demo stage and render it")
    demo.add_argument("--out", default="lightspeed-demo",
                      help="directory for the shot and its renders (default ./lightspeed-demo)")
    _add_render_options(demo, DEMO_SAMPLES)
    demo.add_argument("--no-preview", action="store_true",
                      help="only the reference render: no bake and no scripted preview session")
    demo.add_argument("--json", action="store_true", help="print one JSON object")

    spec = sub.add_parser("specialize",
                          help="split the stage's materials into static and dynamic parts and "
                               "write the dynamic GLSL")
    spec.add_argument("stage", help="USD stage file")
    spec.add_argument("--edit", action="append", default=[], metavar="GLOB",
                      help="editable material parameters by USD attribute path glob, e.g. "
                           "'*.inputs:roughness' (repeatable; lights are always editable)")
    spec.add_argument("--material", action="append", default=[], metavar="PATH",
                      help="only this material (repeatable; default: every material in use)")
    spec.add_argument("--camera", help="camera prim (default as for render)")
    _add_default_lights_option(spec)
    spec.add_argument("--light-samples", type=parse_positive_int, default=4,
                      help="samples per area/dome light compiled into the shaders (default 4)")
    spec.add_argument("--out", help="directory for the GLSL (default: <stage name>.glsl here)")
    spec.add_argument("--measure", type=parse_positive_int, metavar="SAMPLES",
                      help="also compile every shader on this machine's OpenGL and time "
                           "shading SAMPLES synthetic shading samples per light")
    spec.add_argument("--json", action="store_true", help="print one JSON object")

    bake = sub.add_parser("bake", help="bake a shot for the preview: deep and indirect "
                                       "framebuffers and shadow geometry beside the stage")
    bake.add_argument("stage", help="USD stage file")
    _add_sampling_options(bake, DEFAULT_SAMPLES)
    bake.add_argument("--shading-rate", type=parse_positive_float, default=1.0, metavar="R",
                      help="side of a shading cell in pixels (default 1; at or below 1/S every "
                           "hit is shaded: per-sample shading)")
    bake.add_argument("--edit", action="append", default=[], metavar="GLOB",
                      help="editable material parameters by USD attribute path glob "
                           "(repeatable; lights are always editable)")
    bake.add_argument("--out", metavar="LAYER",
                      help="bake layer to write (default: <stage>.lightspeed.usda beside the "
                           "stage, its assets in <stage>.lightspeed/)")
    bake.add_argument("--if-stale", action="store_true",
                      help="skip the bake when an up-to-date bake with these settings exists")
    bake.add_argument("--cpu-preview", metavar="EXR",
                      help="also resolve the preview on the CPU (the dynamic programs over "
                           "the deep framebuffer) into this multi-part EXR")
    bake.add_argument("--json", action="store_true", help="print one JSON object")

    preview = sub.add_parser("preview", help="the GPU preview of a baked shot: apply light and "
                                             "material edits, write the image")
    preview.add_argument("stage", help="USD stage file")
    _add_sampling_options(preview, DEFAULT_SAMPLES)
    preview.add_argument("--shading-rate", type=parse_positive_float, default=1.0, metavar="R",
                         help="shading rate of the bake to use (default 1)")
    preview.add_argument("--edit", action="append", default=[], metavar="GLOB",
                         help="editable material parameters of the bake (repeatable)")
    preview.add_argument("--layer", help="bake layer (default: <stage>.lightspeed.usda)")
    preview.add_argument("--no-bake", action="store_true",
                         help="refuse instead of baking when the bake is missing or stale")
    preview.add_argument("--set", action="append", default=[], metavar="PATH.ATTR=VALUE",
                         help="an edit before the image, e.g. "
                              "/World/Lights/Key.inputs:intensity=5 (repeatable, in order)")
    preview.add_argument("--shadows", choices=("on", "off"), default="on",
                         help="shadow maps (default on; never at the coarse level)")
    preview.add_argument("--level", choices=("coarse", "half", "pixel", "final"),
                         default="final", help="refinement level of the image (default final)")
    preview.add_argument("--out", help="EXR to write (default: <stage name>.preview.exr here)")
    preview.add_argument("--png", help="display PNG (default: beside the EXR)")
    preview.add_argument("--display", help="OCIO display for the PNG (default: the config's)")
    preview.add_argument("--view", help="OCIO view for the PNG (default: the display's)")
    preview.add_argument("--json", action="store_true", help="print one JSON object")

    view = sub.add_parser("view", help="the interactive light editor: a window with the "
                                       "progressive preview, the lights and their inputs")
    view.add_argument("stage", help="USD stage file")
    view.add_argument("--camera", help="camera prim path (default: the render settings' or "
                                       "the first camera)")
    _add_default_lights_option(view)
    view.add_argument("--res", type=parse_resolution, metavar="WxH",
                      help="preview resolution (default: the stage's render settings)")
    view.add_argument("--samples", type=parse_positive_int, default=2, metavar="S",
                      help="S x S samples per pixel of the bake (default 2)")
    view.add_argument("--json", action="store_true", help="print one JSON object on exit")

    compare = sub.add_parser("compare", help="fidelity metrics of an image against a reference "
                                             "image (both EXR), and a heat map")
    compare.add_argument("image", help="the EXR under test (e.g. a preview)")
    compare.add_argument("reference", help="the reference EXR (e.g. lightspeed render's)")
    compare.add_argument("--heatmap", metavar="FILE.png",
                         help="write a heat map of the per-pixel error")
    compare.add_argument("--json", action="store_true", help="print one JSON object")

    bench = sub.add_parser("bench", help="speed against accuracy: bake time, edit latency and "
                                         "error against the reference over a grid of settings")
    bench.add_argument("stage", nargs="?", help="USD stage (default: build the demo shot "
                                                "into --out)")
    bench.add_argument("--out", default="lightspeed-bench",
                       help="directory for the demo shot, the bakes and the reference renders "
                            "(default ./lightspeed-bench)")
    bench.add_argument("--res", type=parse_resolution, metavar="WxH",
                       help="resolution (default: the stage's render settings; the demo "
                            "shot at 320x180)")
    bench.add_argument("--samples", type=_int_list, default=None, metavar="S[,S...]",
                       help="visibility samples per pixel side to try (default 2,4)")
    bench.add_argument("--shading-rate", type=_float_list, default=None, metavar="R[,R...]",
                       help="shading rates to try (default 0.25,1,2)")
    bench.add_argument("--shadow-map", type=_int_list, default=None, metavar="N[,N...]",
                       help="cube-face shadow map sizes to try (default 256,1024)")
    bench.add_argument("--edits", type=parse_positive_int, default=5,
                       help="one-light edits timed per setting (default 5)")
    bench.add_argument("--light", help="the light whose intensity is edited (default: the "
                                       "stage's first light)")
    bench.add_argument("--lights", type=parse_positive_int, default=16,
                       help="lights in the edit-cost-with-N-lights ratio (default 16)")
    bench.add_argument("--drift-edits", type=parse_positive_int, default=2000, metavar="N",
                       help="random edits, intensities 1e-6..1e6, in the light cache's drift "
                            "measurement (default 2000)")
    bench.add_argument("--plot", metavar="FILE.png",
                       help="write a plot of error against time, the Pareto front marked")
    bench.add_argument("--json", action="store_true", help="print one JSON object")

    path = sub.add_parser("plugin-path", help="print the directory to add to PXR_PLUGINPATH_NAME")
    path.add_argument("--json", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    start = time.perf_counter()
    try:
        args = build_parser().parse_args(argv)
    except CommandLineError as exc:
        # No namespace yet: --json is honoured wherever it was given, and
        # the top parser's errors (unknown options) name the command too.
        prog, message = exc.prog, str(exc)
        if prog == "lightspeed" and argv and argv[0] in COMMANDS:
            prog = f"lightspeed {argv[0]}"
        elif prog == "lightspeed":
            message = _top_level_error(argv, message)
        return _fail(prog, "--json" in argv, message, start)
    prog = f"lightspeed {args.command}"
    progress = Progress(enabled=not args.json)
    diagnostics = Diagnostics()
    try:
        check_before_work(args, diagnostics)
        result = COMMANDS[args.command](args, diagnostics, progress)
    except LightspeedError as exc:
        progress.done()
        return _fail(prog, args.json, str(exc), start)
    except (OSError, ValueError) as exc:
        progress.done()
        where = getattr(exc, "filename", None)
        message = f"{where}: {exc.strerror}" if where and getattr(exc, "strerror", None) else str(exc)
        return _fail(prog, args.json, message, start)
    except MemoryError as exc:
        # The memory estimates refuse what they foresee; this is the rest.
        progress.done()
        return _fail(prog, args.json, f"out of memory ({exc or 'MemoryError'}); lower --res, "
                     "--samples or --light-samples", start)
    progress.done()
    result.setdefault("outputs", [])
    result["warnings"] = [str(w) for w in diagnostics.warnings]
    text = result.pop("_text", None)
    shot = getattr(args, "shot_defaults", None)
    if shot is not None:  # every command names the camera and lights it supplied
        result["defaults"] = shot.report()
        note = shot.note()
        if note and not args.json:
            print(note)
    if args.json:
        print(json.dumps({"ok": True, "seconds": round(time.perf_counter() - start, 3), **result},
                         default=json_default))
    else:
        if text:
            print(text)
        for w in diagnostics.warnings:
            print(f"warning: {w}", file=sys.stderr)
        for path in result["outputs"]:
            print(f"wrote {path}")
    return 0


def _top_level_error(argv: Sequence[str], message: str) -> str:
    """The top parser's error, naming what is wrong with the command line:
    argparse reports a missing command before an unknown option."""
    words = [w for w in argv if w != "--json"]
    expected = f"expected a command: {', '.join(COMMANDS)}"
    if not words:
        return f"no command given; {expected}"
    if words[0].startswith("-") and words[0] not in ("-h", "--help"):
        return (f"unrecognized arguments: {words[0]} (options follow the command: "
                f"lightspeed COMMAND [options]; {expected})")
    return message


# Commands whose options name things on their stage (`check_before_work`).
STAGE_COMMANDS = ("info", "render", "bake", "preview", "specialize", "bench")


def check_before_work(args, diagnostics: Diagnostics) -> None:
    """Refuse, before the command syncs, bakes or writes anything, every
    value it cannot use (`lightspeed.command_checks`): the options alone,
    then what they name on the stage, opened as the command opens it
    (`open_shot_defaults`, kept for the command)."""
    from lightspeed.command_checks import check_against_stage, check_options

    check_options(args)
    if args.command in STAGE_COMMANDS and getattr(args, "stage", None):
        check_against_stage(args, open_shot_defaults(args, diagnostics).stage)


def _fail(prog: str, json_mode: bool, message: str, start: float) -> int:
    message = " ".join(message.split())  # one line, whatever the cause wrote
    print(f"{prog}: error: {message}", file=sys.stderr)
    if json_mode:
        print(json.dumps({"ok": False, "seconds": round(time.perf_counter() - start, 3),
                          "outputs": [], "error": message}))
    return 1





def cmd_info(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.delegate.scene_report import format_scene_report, scene_report
    from lightspeed.delegate.scene_sync import sync_stage

    shot = open_shot_defaults(args, diagnostics)
    shot.save(diagnostics)
    scene = sync_stage(shot.stage, frame=args.frame, camera_path=shot.camera_path,
                       resolution=args.res, material_purpose=args.material_purpose,
                       diagnostics=diagnostics)
    report = scene_report(scene)
    if args.json:
        return {"scene": report}
    return {"_text": format_scene_report(report)}


# ----------------------------------------------------------------- commands

def open_shot_defaults(args, diagnostics: Diagnostics, stage_path: str | None = None):
    """The stage (default ``args.stage``) with its lighting layer, and the
    framing camera and default rig where the stage has none
    (`shot_defaults.open_shot`): opened once per stage and command, kept on
    ``args`` (``shot_defaults`` is the last one, which the output names).
    What it authors is written to the lighting layer only when the command
    syncs (`ShotDefaults.save`): a command refused by its checks writes
    nothing."""
    from lightspeed.shot_defaults import open_shot

    stage_path = stage_path or args.stage
    opened = vars(args).setdefault("opened_shots", {})
    shot = opened.get(stage_path)
    if shot is None:
        shot = opened[stage_path] = open_shot(
            stage_path, camera=getattr(args, "camera", None),
            resolution=getattr(args, "res", None), frame=getattr(args, "frame", None),
            default_lights=getattr(args, "default_lights", "rig"), diagnostics=diagnostics,
            save=False)
    args.shot_defaults = shot
    return shot


def sync_shot(stage_path: str, args, diagnostics: Diagnostics, progress: Progress):
    """The stage as a shot for the sampling options (render and bake), with
    its lighting layer and the defaults a stage without a camera or lights
    gets (`open_shot_defaults`)."""
    from lightspeed.delegate.scene_sync import sync_stage

    strata = args.samples * args.samples
    if args.motion_samples and args.motion_samples > strata:
        # Each pixel's S x S samples see S x S times of the shutter; the sync
        # and the ray tracer would hold every further motion time unseen.
        raise LightspeedError(f"--motion-samples {args.motion_samples}: more than the "
                              f"{strata} shutter times a pixel samples at --samples "
                              f"{args.samples}; use at most {strata}")
    motion = args.motion_samples or min(strata, 32)
    progress("sync", 0.0)
    shot = open_shot_defaults(args, diagnostics, stage_path)
    shot.save(diagnostics)
    scene = sync_stage(shot.stage, frame=args.frame, camera_path=shot.camera_path,
                       resolution=args.res, motion_samples=motion,
                       material_purpose=args.material_purpose, diagnostics=diagnostics)
    progress("sync", 1.0)
    return scene


def reference_settings(args, shadows: bool):
    """The reference render's settings from the sampling options (render,
    the benchmarks): with the bake's, equal options mean equal samples."""
    from lightspeed.bake.pixel_filter import PixelFilter
    from lightspeed.bake.reference_render import ReferenceSettings

    return ReferenceSettings(resolution=args.res, samples=args.samples, seed=args.seed,
                             light_samples=args.light_samples,
                             pixel_filter=PixelFilter(args.filter, args.filter_width),
                             shadows=shadows)


def bake_settings(args, editable: Sequence[str] | None = None):
    """A bake's settings from the sampling options and ``--shading-rate``
    (bake, preview, the benchmarks); ``editable`` defaults to ``--edit``."""
    from lightspeed.bake.pixel_filter import PixelFilter
    from lightspeed.bake.shot_bake import BakeSettings

    return BakeSettings(resolution=args.res, samples=args.samples, seed=args.seed,
                        light_samples=args.light_samples,
                        pixel_filter=PixelFilter(args.filter, args.filter_width),
                        shading_rate=args.shading_rate,
                        editable=tuple(editable if editable is not None else args.edit))


def _render_stage(stage_path: str, args, diagnostics: Diagnostics, progress: Progress,
                  exr_path: str, png_path: str) -> dict:
    from lightspeed.bake.image_output import write_display_png, write_exr
    from lightspeed.bake.reference_render import render_reference

    scene = sync_shot(stage_path, args, diagnostics, progress)
    settings = reference_settings(args, shadows=not args.no_shadows)
    result = render_reference(scene, settings, diagnostics, progress)
    progress("writing", 0.0)
    metadata = {"stage": os.path.abspath(stage_path), "camera": scene.camera.path,
                "frame": scene.frame, "samples": args.samples, "seed": args.seed}
    write_exr(result, exr_path, metadata, diagnostics=diagnostics)
    display, view = write_display_png(result.beauty, png_path, display=args.display,
                                      view=args.view, diagnostics=diagnostics)
    progress("writing", 1.0)
    return {"outputs": [os.path.abspath(exr_path), os.path.abspath(png_path)],
            "stage": os.path.abspath(stage_path), "camera": scene.camera.path,
            "frame": scene.frame, "resolution": [result.width, result.height],
            "display": display, "view": view, "stats": result.stats,
            "lights": list(result.lights)}


def cmd_render(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.command_checks import output_path

    # The outputs were checked before the command (`check_before_work`).
    exr_path, png_path = output_path(args, "--out"), output_path(args, "--png")
    return _render_stage(args.stage, args, diagnostics, progress, exr_path, png_path)


def cmd_demo(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.demo_stage import build_demo_stage

    progress("building", 0.0)
    shot = build_demo_stage(args.out)
    progress("building", 1.0)
    result = _render_stage(str(shot), args, diagnostics, progress,
                           os.path.join(args.out, "shot.exr"), os.path.join(args.out, "shot.png"))
    result["outputs"].insert(0, os.path.abspath(shot))
    if not args.no_preview:
        from lightspeed.preview_command import (DEMO_EDITABLE, open_preview, preview_summary,
                                                scripted_session)

        args.stage, args.shading_rate = str(shot), 1.0
        session, report = open_preview(args, diagnostics, progress, sync_shot, DEMO_EDITABLE)
        with session:
            report.update(scripted_session(session, args.out, args, diagnostics))
        report["reference_seconds"] = result.get("stats", {}).get("seconds")
        result["preview"] = report
        result["outputs"] += [e["png"] for e in report["edits"]]
        result["_text"] = preview_summary(report)
    return result


def cmd_preview(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.preview_command import cmd_preview as run_preview

    return run_preview(args, diagnostics, progress, sync_shot)


def cmd_specialize(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.bake.image_output import atomic_write
    from lightspeed.bake.specialization import (file_stem, generate_shaders, light_variants,
                                                specialize_scene)
    from lightspeed.delegate.scene_sync import sync_stage

    from lightspeed.command_checks import output_path

    out_dir = output_path(args, "--out")  # checked before the command (`check_before_work`)
    progress("sync", 0.0)
    shot = open_shot_defaults(args, diagnostics)
    shot.save(diagnostics)
    scene = sync_stage(shot.stage, camera_path=shot.camera_path, diagnostics=diagnostics)
    progress("specialize", 0.0)
    variants = light_variants(scene, args.light_samples, diagnostics)
    results = specialize_scene(scene, args.edit, materials=args.material or None,
                               diagnostics=diagnostics)
    outputs, report = [], []
    bench = None
    if args.measure:
        from lightspeed.bake.specialization import ShaderBenchmark
        bench = ShaderBenchmark(args.measure)
    for i, spec in enumerate(results):
        generate_shaders(spec, variants, bench.services if bench else None)
        stats = spec.specialized.stats.as_dict()
        glsl = {}
        for key, shader in spec.shaders.items():
            path = os.path.join(out_dir, file_stem(spec.material), f"{key}.frag")
            atomic_write(path, lambda temp, text=shader.source: _write_text(temp, text))
            outputs.append(os.path.abspath(path))
            glsl[key] = len(shader.source.encode())
        entry = {"material": spec.material, **stats, "glsl_bytes": glsl,
                 "parameters": sorted(spec.specialized.parameters)}
        if bench is not None:
            entry["timings_ms"] = bench.measure(spec, variants)
        report.append(entry)
        progress("specialize", (i + 1) / max(len(results), 1))
    text = _specialization_table(report, [v.key for v in variants])
    result = {"outputs": outputs, "materials": report,
              "light_variants": [v.key for v in variants], "_text": text}
    if bench is not None:
        result["gl_renderer"] = bench.renderer
        bench.release()
    return result


def _write_text(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def _specialization_table(report: list[dict], variants: list[str]) -> str:
    """Per material: IR ops total/static/dynamic/dead, cache, control flow
    (conditionals/loops as lowered, left after folding, dynamic), GLSL size
    (the paper's Figs. 3-3 and 3-5).  The material column is as wide as the
    longest path: paths are printed whole."""
    width = max([len("material"), *(len(r["material"]) for r in report)])
    lines = [f"light variants: {', '.join(variants) or 'none'}",
             f"{'material':{width}s} {'ops total/static/dynamic/dead':>30s} "
             f"{'channels (scalars)':>19s} {'editable':>8s} "
             f"{'if/loop (kept, dynamic)':>23s} "
             f"{'GLSL bytes (ambient / per light)':>34s}"]
    for r in report:
        ops = f"{r['ops_total']}/{r['ops_static']}/{r['ops_dynamic']}/{r['ops_dead']}"
        cache = f"{r['cached_channels']} ({r['cached_scalars']})"
        sizes = r["glsl_bytes"]
        per_light = [v for k, v in sizes.items() if k != "ambient"]
        glsl = f"{sizes.get('ambient', 0)} / {min(per_light, default=0)}-{max(per_light, default=0)}"
        flow = (f"{r['conditionals']}/{r['loops']} ({r['conditionals_specialized']}/"
                f"{r['loops_specialized']}, {r['dynamic_conditionals']}/{r['dynamic_loops']})")
        lines.append(f"{r['material']:{width}s} {ops:>30s} {cache:>19s} "
                     f"{r['editable_parameters']:>8d} {flow:>23s} {glsl:>34s}")
        for key, t in r.get("timings_ms", {}).items():
            lines.append(f"    {key:36s} compile {t['compile']:8.1f} ms   shade {t['shade']:8.2f} ms")
    return "\n".join(lines)


def cmd_bake(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.bake.bake_assets import bake_status, write_bake
    from lightspeed.bake.bake_pipeline import bake_name, bake_shot
    from lightspeed.bake.input_hashes import scene_input_hashes

    from lightspeed.command_checks import output_path

    layer = output_path(args, "--out")  # checked before the command (`check_before_work`)
    scene = sync_shot(args.stage, args, diagnostics, progress)
    settings = bake_settings(args)
    resolution = args.res or scene.render_settings.resolution
    name = bake_name(scene, settings, resolution)
    hashes = scene_input_hashes(scene, settings, settings.editable, diagnostics)
    # Fresh means usable: the record intact and every asset file verified.
    previous = bake_status(layer, name, hashes)
    status = "new" if previous.missing else ("fresh" if previous.fresh else "stale")
    result = {"layer": os.path.abspath(layer), "bake": name, "previous": status,
              "changed_inputs": previous.changed, "outputs": []}
    if previous.problem:
        result["problem"] = previous.problem
    if args.if_stale and status == "fresh":
        result["_text"] = f"{name}: up to date in {layer}, nothing to do"
        return result
    bake, context = bake_shot(scene, settings, diagnostics, progress)
    bake.input_hashes = hashes
    progress("writing", 0.0)
    clock = time.perf_counter()
    files = write_bake(bake, layer)
    bake.stats["seconds"]["writing"] = time.perf_counter() - clock
    progress("writing", 1.0)
    # The layer and its asset folder; the JSON lists every file.
    result["outputs"] = [files[0], os.path.dirname(os.path.commonpath(files[1:]) + os.sep)
                         if len(files) > 1 else files[0]]
    result["assets"] = files[1:]
    if args.cpu_preview:
        from lightspeed.bake.cpu_resolve import preview_render_result, shade_from_deep_framebuffer
        from lightspeed.bake.image_output import write_exr
        from lightspeed.bake.memory_estimate import check_cpu_preview_memory

        check_cpu_preview_memory(context)  # the bake is written: refusing keeps it
        progress("cpu preview", 0.0)
        preview = preview_render_result(bake, context, shade_from_deep_framebuffer(context))
        write_exr(preview, args.cpu_preview, {"stage": os.path.abspath(args.stage),
                                              "camera": scene.camera.path, "bake": name},
                  diagnostics=diagnostics)
        result["outputs"].append(os.path.abspath(args.cpu_preview))
        progress("cpu preview", 1.0)
    stats = dict(bake.stats)
    stats["bytes_on_disk"] = int(sum(os.path.getsize(p) for p in files))
    result.update({"camera": scene.camera.path, "frame": scene.frame,
                   "resolution": [bake.width, bake.height], "stats": stats})
    if status == "stale":
        diagnostics.warn("stale-bake", name, f"the previous bake was {previous.reason()}; "
                         "re-baked")
    result["_text"] = _bake_summary(name, layer, stats)
    return result


def _bake_summary(name: str, layer: str, stats: dict) -> str:
    """The paper's Figs. 3-4 and 4-2 for this bake."""
    lines = [f"bake {name} -> {layer}",
             f"  visibility: {stats['visibility_samples']} samples, {stats['hits']} hits",
             f"  shading samples: {stats['shading_samples_before_culling']} -> "
             f"{stats['shading_samples']} after culling "
             f"({stats['surface_shading_samples']} surface, "
             f"{stats['background_shading_samples']} background; "
             f"{stats['covered_pixels']} covered pixels)",
             f"  IFB entries: {stats['ifb_entries_before_coalescing']} -> "
             f"{stats['ifb_entries']} after coalescing",
             "  channels (scalars) dynamic -> varying -> unique (and recomputed instead):"]
    for material, c in stats["channels"].items():
        lines.append(f"    {material:40s} {c['dynamic_scalars']} -> {c['varying_scalars']} -> "
                     f"{c['unique_scalars']} (+{c['recomputed_scalars']})")
    lines.append(f"  bytes on disk: {stats['bytes_on_disk']}")
    lines.append("  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in stats["seconds"].items()))
    return "\n".join(lines)


def cmd_plugin_path(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed import plug_info_directory

    path = plug_info_directory()
    return {"plugin_path": path, "_text": path} if not args.json else {"plugin_path": path}


def cmd_view(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.light_editor import run_editor

    if not os.path.isfile(args.stage):
        raise LightspeedError(f"{args.stage}: no such stage file")
    code = run_editor(args.stage, camera=args.camera, resolution=args.res, samples=args.samples,
                      default_lights=args.default_lights)
    return {"exit_code": code}


def cmd_compare(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.image_metrics import cmd_compare as run_compare

    return run_compare(args, diagnostics, progress)


def cmd_bench(args, diagnostics: Diagnostics, progress: Progress) -> dict:
    from lightspeed.speed_accuracy_bench import cmd_bench as run_bench

    return run_bench(args, diagnostics, progress)


COMMANDS = {"info": cmd_info, "render": cmd_render, "demo": cmd_demo,
            "specialize": cmd_specialize, "bake": cmd_bake, "preview": cmd_preview,
            "view": cmd_view, "compare": cmd_compare, "bench": cmd_bench,
            "plugin-path": cmd_plugin_path}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
