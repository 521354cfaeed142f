"""Checking a command line against the stage before any work (issue 14).

A value a command cannot use is refused before the command syncs, bakes,
compiles a shader or writes a file, in one line that names the option (and
the prim or attribute) with the value and what was expected.  argparse's
types check each value alone (`lightspeed.cli`); this module checks what
needs more than the value:

* `check_options` - what the options decide without the stage: every
  output can be written and is none of the inputs (the stage, the images
  ``compare`` reads) nor another output; a ``--no-bake`` layer is a file;
  the OCIO config has the ``--display`` and ``--view``; the demo shot has
  the ``--camera`` (and the ``--light`` of a ``bench`` of it);
* `check_against_stage` - what needs the stage the command opens (with its
  lighting layer): ``--camera`` is a camera, specialize's ``--material``
  are materials, bench's ``--light`` is a light the preview syncs, and no
  output is one of the stage's layers;
* `check_edit_targets` - each ``--set`` (typed by
  `preview_command.typed_edits`) is an input of a light or an editable
  material parameter of the bake these options make, with a value the sync
  would accept for the light;
* `check_preview_size` - once the shot is synced, before it is baked: the
  bake fits in memory and the preview's images fit the GPU's textures.

`lightspeed.cli.main` runs the first two before it calls the command;
``preview`` runs the third once the edits are typed, and `open_preview` the
last (for ``preview``, the demo and the benchmarks alike).
"""
from __future__ import annotations

import contextlib
import fnmatch
import math
import os
from typing import Any, Iterable, Sequence

from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

FILE, FOLDER = "file", "folder"
# OpenGL 4.3 (the preview's GL_VERSION) guarantees textures this wide; only a
# larger image needs the GL asked.
GL_MIN_MAX_TEXTURE_SIZE = 16384


# ------------------------------------------------------------ output paths

def check_output_file(option: str, path: str) -> None:
    """Refuse, before any work, an output file the writers could not put in
    place: a path that is a folder, or whose folder cannot be made or
    written.  Missing folders are fine: the writers make them."""
    target = os.path.abspath(path)
    if os.path.isdir(target):
        raise LightspeedError(f"{option} {path}: is a directory, not a file")
    _check_writable_folder(option, path, os.path.dirname(target))


def check_output_folder(option: str, path: str) -> None:
    """As `check_output_file`, for an output that is a folder."""
    target = os.path.abspath(path)
    if os.path.exists(target) and not os.path.isdir(target):
        raise LightspeedError(f"{option} {path}: is a file, not a directory")
    _check_writable_folder(option, path, target)


def _check_writable_folder(option: str, path: str, folder: str) -> None:
    existing = folder
    while not os.path.exists(existing):  # the writers make what is missing
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise LightspeedError(f"{option} {path}: {existing} is a file, not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise LightspeedError(f"{option} {path}: cannot write in {existing} (permission denied)")
    with contextlib.suppress(OSError, AttributeError):
        if os.statvfs(existing).f_flag & os.ST_RDONLY:
            raise LightspeedError(f"{option} {path}: cannot write in {existing} "
                                  "(read-only file system)")


def planned_outputs(args) -> list[tuple[str, str, str]]:
    """(option, path, FILE or FOLDER) of everything ``args.command`` writes,
    each default filled in as the command fills it: the one place the
    default output names are decided."""
    from lightspeed.bake.bake_assets import bake_layer_path

    command = args.command
    stem = os.path.splitext(os.path.basename(getattr(args, "stage", None) or ""))[0]
    outputs: list[tuple[str, str, str]] = []
    if command in ("render", "preview"):
        exr = args.out or (f"{stem or 'render'}.exr" if command == "render"
                           else f"{stem}.preview.exr")
        outputs += [("--out", exr, FILE),
                    ("--png", args.png or os.path.splitext(exr)[0] + ".png", FILE)]
        if command == "preview" and not args.no_bake:
            outputs.append(("--layer", args.layer or bake_layer_path(args.stage), FILE))
    elif command == "bake":
        outputs.append(("--out", args.out or bake_layer_path(args.stage), FILE))
        if args.cpu_preview:
            outputs.append(("--cpu-preview", args.cpu_preview, FILE))
    elif command == "specialize":
        outputs.append(("--out", args.out or f"{stem}.glsl", FOLDER))
    elif command in ("demo", "bench"):
        outputs.append(("--out", args.out, FOLDER))
        if getattr(args, "plot", None):
            outputs.append(("--plot", args.plot, FILE))
    elif command == "compare" and args.heatmap:
        outputs.append(("--heatmap", args.heatmap, FILE))
    return outputs


def output_path(args, option: str) -> str:
    """The path `planned_outputs` gives ``option``."""
    return next(path for name, path, _ in planned_outputs(args) if name == option)


def _inputs(args) -> list[tuple[str, str]]:
    """(what it is, path) of the files the command reads by name."""
    if args.command == "compare":
        return [("the image under test", args.image), ("the reference image", args.reference)]
    stage = getattr(args, "stage", None)
    return [("the stage", stage)] if stage else []


def _same_file(a: str, b: str) -> bool:
    return os.path.realpath(a) == os.path.realpath(b)


# ------------------------------------------------------ without the stage

def check_options(args) -> None:
    """Everything about ``args`` that can be refused without the stage
    (module docstring); raises `LightspeedError` naming the option."""
    outputs = planned_outputs(args)
    for option, path, kind in outputs:
        (check_output_file if kind == FILE else check_output_folder)(option, path)
    files = [(option, path) for option, path, kind in outputs if kind == FILE]
    for option, path in files:
        for what, source in _inputs(args):
            if _same_file(path, source):
                raise LightspeedError(f"{option} {path}: is {what}; writing there would "
                                      "overwrite it")
    for i, (option, path) in enumerate(files):
        for other, earlier in files[:i]:
            if _same_file(path, earlier):
                raise LightspeedError(f"{option} {path}: is also {other}; each output needs "
                                      "a file of its own")
    if args.command == "bake":
        from lightspeed.bake.bake_assets import bake_folder_path

        layer = output_path(args, "--out")
        assets = bake_folder_path(layer)
        if os.path.exists(assets) and not os.path.isdir(assets):
            raise LightspeedError(f"--out {layer}: its asset folder {assets} is a file")
    if args.command == "preview" and args.no_bake and args.layer and os.path.isdir(args.layer):
        raise LightspeedError(f"--layer {args.layer}: is a directory, not a bake layer file")
    if getattr(args, "display", None) or getattr(args, "view", None):
        check_display_view(args.display, args.view)
    if args.command == "demo" and args.camera:
        check_camera(_demo_stage(), args.camera)
    if args.command == "bench" and not args.stage and args.light:
        check_light(_demo_stage(), args.light)


def check_display_view(display: str | None, view: str | None) -> None:
    """``--display`` and ``--view`` name a display, and a view of it, in the
    OCIO config the images go through (``$OCIO``, else OCIO's built-in
    default, as `bake.image_output.display_transform` chooses)."""
    import PyOpenColorIO as ocio

    from lightspeed.bake.image_output import display_transform

    config_path = os.environ.get("OCIO") or "ocio://default"
    try:
        config = ocio.Config.CreateFromFile(config_path)
    except Exception as exc:  # OCIO raises its own Exception type
        raise LightspeedError(f"cannot load OpenColorIO config: {exc}",
                              where=config_path) from None
    displays = list(config.getDisplays())
    if display and display not in displays:
        raise LightspeedError(f"--display {display}: not a display of the OCIO config "
                              f"{config_path} (expected one of: {', '.join(displays)})")
    shown = display or config.getDefaultDisplay()
    views = list(config.getViews(shown))
    if view and view not in views:
        raise LightspeedError(f"--view {view}: not a view of display {shown!r} in the OCIO "
                              f"config {config_path} (expected one of: {', '.join(views)})")
    try:  # anything else the config cannot do with them, before the render
        display_transform(config_path, display, view)
    except LightspeedError as exc:
        option = "--view" if view else "--display"
        raise LightspeedError(f"{option} {view if view else display}: {exc}") from None


def check_preview_size(scene, settings, resolution: tuple[int, int], option: bool) -> None:
    """The preview of ``scene`` can be made, checked once it is synced and
    before it is baked: with ``settings`` (a bake to be made), the bake fits
    in memory (refused as the bake would refuse it, so that reason comes
    first); then the images fit the GPU's textures
    (`check_preview_resolution`).  ``option``: the resolution is ``--res``'s
    (else the render settings')."""
    if settings is not None:
        from lightspeed.bake.memory_estimate import check_bake_memory

        check_bake_memory(scene, settings)
    check_preview_resolution(resolution, option)


def check_preview_resolution(resolution: tuple[int, int], option: bool = True) -> None:
    """The GPU preview's images at ``resolution``: each side at most the
    GL's largest texture and viewport (asked only past what GL 4.3
    guarantees)."""
    if max(resolution) <= GL_MIN_MAX_TEXTURE_SIZE:
        return
    from lightspeed.graph.gl_context import headless_context, renderer_name

    try:
        ctx = headless_context()
    except Exception:  # no GL here: the preview reports that itself
        return
    try:
        largest = min(int(ctx.info["GL_MAX_TEXTURE_SIZE"]),
                      *(int(v) for v in ctx.info["GL_MAX_VIEWPORT_DIMS"]))
        renderer = renderer_name(ctx)
    finally:
        ctx.release()
    width, height = resolution
    if max(width, height) > largest:
        where = "--res" if option else "the render settings' resolution"
        raise LightspeedError(f"{where} {width}x{height}: the GPU preview's images are at most "
                              f"{largest} pixels a side on this OpenGL ({renderer}); expected "
                              f"a width and height of at most {largest}"
                              + ("" if option else " (pass --res)"))


def _demo_stage():
    """The demo shot, authored in memory (the demo builds it to disk later)."""
    from lightspeed.demo_stage import author_demo_stage

    return author_demo_stage()


# --------------------------------------------------------- with the stage

def check_against_stage(args, stage) -> None:
    """What ``args`` names on ``stage`` (the stage the command opens, with
    its lighting layer): see the module docstring."""
    if getattr(args, "camera", None):
        check_camera(stage, args.camera)
    for material in getattr(args, "material", None) or ():
        check_material(stage, material)
    if args.command == "bench" and args.light:
        check_light(stage, args.light)
    layers = {os.path.realpath(layer.realPath): layer.realPath
              for layer in stage.GetUsedLayers() if layer.realPath}
    for option, path, kind in planned_outputs(args):
        layer = layers.get(os.path.realpath(path)) if kind == FILE else None
        if layer is not None:
            raise LightspeedError(f"{option} {path}: is a layer of the stage ({layer}); "
                                  "writing there would overwrite it")


def _prim(stage, option: str, path: str, expected: str):
    """The prim at ``path``, or a `LightspeedError` naming ``option``."""
    from pxr import Sdf

    if not Sdf.Path.IsValidPathString(path) or not Sdf.Path(path).IsAbsolutePath() or \
            not Sdf.Path(path).IsPrimPath():
        raise LightspeedError(f"{option} {path}: expected the absolute path of {expected}, "
                              "e.g. /World/Name")
    prim = stage.GetPrimAtPath(path)
    if not prim or not prim.IsValid():
        raise LightspeedError(f"{option} {path}: no prim at {path} on the stage "
                              f"(expected {expected})")
    return prim


def _type_name(prim) -> str:
    return prim.GetTypeName() or "typeless prim"


def check_camera(stage, path: str) -> None:
    from pxr import UsdGeom

    prim = _prim(stage, "--camera", path, "a camera")
    if not prim.IsA(UsdGeom.Camera):
        raise LightspeedError(f"--camera {path}: {path} is a {_type_name(prim)}, not a Camera")


def check_material(stage, path: str) -> None:
    from pxr import UsdShade

    prim = _prim(stage, "--material", path, "a material")
    if not prim.IsA(UsdShade.Material):
        raise LightspeedError(f"--material {path}: {path} is a {_type_name(prim)}, "
                              "not a Material")


def check_light(stage, path: str) -> None:
    """``--light``: a light the preview syncs."""
    from lightspeed.delegate.light_sync import LIGHT_SCHEMAS, unsupported_light_reason

    prim = _prim(stage, "--light", path, "a light")
    if prim.GetTypeName() in LIGHT_SCHEMAS:
        return
    reason = unsupported_light_reason(prim)
    if reason:
        raise LightspeedError(f"--light {path}: {reason}")
    raise LightspeedError(f"--light {path}: {path} is a {_type_name(prim)}, not a light "
                          f"(expected one of: {', '.join(LIGHT_SCHEMAS)})")


# ------------------------------------------------------------------ --set

def check_edit_targets(stage, texts: Sequence[str], edits: Iterable[tuple[str, Any]],
                       editable: Iterable[str]) -> None:
    """Each ``--set`` (its text, and its (path, value) from `typed_edits`)
    edits what the preview can change: an input of a light the sync keeps
    (``inputs:*``, ``treatAsPoint``, ``treatAsLine``, ``poleAxis``), with a
    value the sync would accept, or a material parameter one of the
    ``editable`` globs (``--edit``) makes dynamic in the bake."""
    from pxr import Sdf, UsdLux, UsdShade

    from lightspeed.delegate.light_sync import (LIGHT_SCHEMAS, unsupported_light_reason,
                                                validate_light)
    from lightspeed.delegate.scene_delegate import NON_INPUT_PARAMETERS

    globs = list(editable)
    for text, (path, value) in zip(texts, edits):
        sdf_path = Sdf.Path(path)
        prim = stage.GetPrimAtPath(sdf_path.GetPrimPath())
        name = sdf_path.name
        if prim.HasAPI(UsdLux.LightAPI) or prim.GetTypeName() in LIGHT_SCHEMAS:
            reason = unsupported_light_reason(prim)
            if reason:
                raise LightspeedError(f"--set {text}: {prim.GetPath()}: {reason}")
            if not (name.startswith("inputs:") or name in NON_INPUT_PARAMETERS):
                raise LightspeedError(
                    f"--set {text}: {name} of light {prim.GetPath()} cannot be edited; expected "
                    f"one of its inputs (inputs:*) or {', '.join(NON_INPUT_PARAMETERS)}")
            key = name[len("inputs:"):] if name.startswith("inputs:") else name
            try:  # the sync's own rule for the value (a negative radius...)
                validate_light(LIGHT_SCHEMAS[prim.GetTypeName()], {key: value}, {key: path},
                               Diagnostics())
            except LightspeedError as exc:
                raise LightspeedError(f"--set {text}: {exc}") from None
            continue
        if any(fnmatch.fnmatchcase(path, glob) for glob in globs):
            continue  # a material parameter the bake makes dynamic
        if (prim.IsA(UsdShade.Shader) or prim.IsA(UsdShade.NodeGraph)) and \
                name.startswith("inputs:"):
            matched = f"none of the --edit globs ({', '.join(globs)})" if globs \
                else "no --edit glob"
            raise LightspeedError(
                f"--set {text}: {path} is not an editable material parameter of this bake: "
                f"{matched} matches it; add --edit '{path}' to make it one")
        raise LightspeedError(
            f"--set {text}: {prim.GetPath()} is a {_type_name(prim)}; expected an input of "
            "a light or an editable material parameter (--edit)")


# ---------------------------------------------------------------- numbers

FLOAT32_MAX = 3.4028234663852886e38


def is_time_code(value: float) -> bool:
    """Finite, and finite still as the 32-bit float the shutter times are."""
    return math.isfinite(value) and abs(value) <= FLOAT32_MAX
