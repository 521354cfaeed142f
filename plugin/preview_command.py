"""``lightspeed preview`` and the demo's scripted edit session.

`open_preview` syncs the stage, bakes it when no up-to-date bake with these
settings exists (or refuses with ``--no-bake``), and opens a
`PreviewSession` on the GPU.  `cmd_preview` applies ``--set`` edits and
writes the image at the requested refinement level; `scripted_session` is
the demo's tour of light edits, timing every refinement level of each.
"""
from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from lightspeed.graph.gl_context import shader_cache_entries, shader_cache_status
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

LEVEL_NAMES = ("coarse", "half", "pixel", "final")
# What the demo's bake lets the preview change besides lights.
DEMO_EDITABLE = ("/World/Looks/RedClearcoat/*.inputs:diffuseColor",)


def parse_edit(text: str) -> tuple[str, Any]:
    """``PATH.ATTR=VALUE`` -> (attribute path, value).  VALUE is JSON (a
    number, true/false, a list for a colour or vector, a quoted string) or
    comma-separated numbers; anything else is taken as a string.  Only the
    syntax: `typed_edits` checks the value against the attribute's type."""
    path, sep, raw = text.partition("=")
    if not sep or not path or "." not in path:
        raise LightspeedError(f"--set {text!r}: expected PATH.ATTR=VALUE, e.g. "
                              "/World/Lights/Key.inputs:intensity=5")
    raw = raw.strip()
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        try:
            value = [float(v) for v in raw.split(",")]
            value = value[0] if len(value) == 1 else value
        except ValueError:
            value = raw
    if isinstance(value, list):
        value = tuple(value)
    return path.strip(), value


class EditValueType:
    """What one ``--set`` value must be to fit its USD attribute: a kind
    (number, integer, bool or text) and how many of them (3 for a
    ``color3f``, 16 for a ``matrix4d``).

    Typed from the stage itself - the authored attribute, else the light's
    UsdLux schemas (an input never authored, ``inputs:shadow:enable`` before
    ShadowAPI is applied) or the shader's Sdr definition (a UsdPreviewSurface
    input left at its default) - so a wrong value is refused by name before
    the bake, not deep inside the preview as a numpy error."""

    _SCALARS = {"float": "number", "double": "number", "pxr_half::half": "number",
                "int": "integer", "unsigned int": "integer", "long": "integer",
                "unsigned long": "integer", "unsigned char": "integer", "bool": "bool",
                "TfToken": "text", "std::string": "text", "string": "text",
                "SdfAssetPath": "text"}

    def __init__(self, type_name: Any):
        self.name = str(type_name)
        self.is_array = bool(type_name.isArray)
        cpp = type_name.scalarType.type.typeName
        self.kind, self.width = self._SCALARS.get(cpp), 1
        vector = re.fullmatch(r"Gf(Vec|Matrix|Quat)(\d?)([fdhi])", cpp)
        if vector:
            family, size, scalar = vector.groups()
            self.kind = "integer" if scalar == "i" else "number"
            self.width = {"Vec": int(size or 0), "Matrix": int(size or 0) ** 2,
                          "Quat": 4}[family]

    def describe(self) -> str:
        if self.width > 1:
            example = ", ".join(["1", "0.5", "0.25", "0"][:self.width] if self.width <= 4
                                else ["1"] * self.width)
            noun = "integers" if self.kind == "integer" else "numbers"
            return f"a {self.name} ({self.width} finite {noun}, e.g. [{example}])"
        what = {"number": "a finite number, e.g. 5", "integer": "an integer, e.g. 2",
                "bool": "true or false", "text": "text"}.get(self.kind)
        return f"a {self.name} ({what})" if what else f"a {self.name}"

    def conform(self, value: Any, raw: str) -> Any:
        """``value`` (as `parse_edit` read it) as this type's Python value,
        or None when it does not fit."""
        if self.kind is None or self.is_array:
            return None
        if self.kind == "text":
            return value if isinstance(value, str) else raw  # 123 may name a file
        if self.width == 1:
            return self._scalar(value)
        if not isinstance(value, tuple) or len(value) != self.width:
            return None
        items = [self._scalar(v) for v in value]
        return None if any(v is None for v in items) else tuple(items)

    def _scalar(self, value: Any) -> Any:
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            return bool(value) if isinstance(value, (int, float)) and value in (0, 1) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        if not math.isfinite(value):
            return None
        if self.kind == "integer":
            return int(value) if float(value).is_integer() else None
        return float(value)


def typed_edits(stage: Any, texts: list[str]) -> list[tuple[str, Any]]:
    """Every ``--set`` as (attribute path, value of the attribute's type),
    or a `LightspeedError` naming the option, the attribute, the type it
    expects and what was given.  ``stage`` is the opened stage - with its
    lighting layer, so the default rig's lights can be edited - or a path."""
    if not texts:
        return []
    from lightspeed.delegate.stage_loading import open_stage

    parsed = [(text, *parse_edit(text)) for text in texts]  # syntax before the stage
    if isinstance(stage, (str, os.PathLike)):
        stage = open_stage(stage, Diagnostics())  # its warnings are the sync's to give
    edits = []
    for text, path, value in parsed:
        expected = EditValueType(attribute_type(stage, path, text))
        raw = text.partition("=")[2].strip()
        typed = expected.conform(value, raw)
        if typed is None:
            given = f"{raw!r}" if isinstance(value, str) else raw
            count = f" ({len(value)} value{'s' * (len(value) != 1)})" \
                if isinstance(value, tuple) else ""
            array = "; arrays cannot be edited" if expected.is_array else ""
            raise LightspeedError(f"--set {text}: {path} expects {expected.describe()}{array}, "
                                  f"not {given}{count}")
        edits.append((path, typed))
    return edits


def attribute_type(stage: Any, path: str, text: str) -> Any:
    """The Sdf value type of the attribute at ``path``: authored, else from
    the light's API schemas or the shader's Sdr node (see `EditValueType`)."""
    from pxr import Sdf, Sdr, Usd, UsdLux, UsdShade

    if not Sdf.Path.IsValidPathString(path) or not Sdf.Path(path).IsPropertyPath() or \
            not Sdf.Path(path).IsAbsolutePath():
        raise LightspeedError(f"--set {text}: {path!r} is not an attribute path like "
                              "/World/Lights/Key.inputs:intensity")
    sdf_path = Sdf.Path(path)
    prim = stage.GetPrimAtPath(sdf_path.GetPrimPath())
    if not prim:
        raise LightspeedError(f"--set {text}: no prim {sdf_path.GetPrimPath()} on the stage "
                              f"(for {path})")
    name = sdf_path.name
    attr = prim.GetAttribute(name)
    if attr:
        return attr.GetTypeName()
    if prim.HasAPI(UsdLux.LightAPI):
        registry = Usd.SchemaRegistry()
        for api in ("ShadowAPI", "ShapingAPI"):
            definition = registry.FindAppliedAPIPrimDefinition(api)
            if definition and name in definition.GetPropertyNames():
                return definition.GetAttributeDefinition(name).GetTypeName()
    shader = UsdShade.Shader(prim)
    if shader and name.startswith("inputs:"):
        node = Sdr.Registry().GetShaderNodeByIdentifier(shader.GetShaderId() or "")
        shader_input = node.GetShaderInput(name[len("inputs:"):]) if node else None
        if shader_input:
            return shader_input.GetTypeAsSdfType().GetSdfType()
    raise LightspeedError(f"--set {text}: {sdf_path.GetPrimPath()} has no attribute {name} "
                          f"(for {path})")


def open_preview(args, diagnostics: Diagnostics, progress: Callable,
                 sync: Callable, editable: tuple[str, ...] | None = None):
    """(session, report): the stage's bake for these settings - baked now
    when missing or stale, unless ``args.no_bake`` - opened on the GPU."""
    from lightspeed.bake.bake_assets import bake_layer_path, load_fresh_bake, write_bake
    from lightspeed.bake.bake_pipeline import bake_name, bake_shot
    from lightspeed.bake.input_hashes import scene_input_hashes
    from lightspeed.cli import bake_settings
    from lightspeed.command_checks import check_preview_size
    from lightspeed.delegate.preview_session import PreviewSession

    layer = getattr(args, "layer", None) or bake_layer_path(args.stage)
    scene = sync(args.stage, args, diagnostics, progress)
    settings = bake_settings(args, editable)
    resolution = args.res or scene.render_settings.resolution
    name = bake_name(scene, settings, resolution)
    hashes = scene_input_hashes(scene, settings, settings.editable, diagnostics)
    report: dict[str, Any] = {"layer": os.path.abspath(layer), "bake": name,
                              "phase_seconds": {}, "outputs": []}
    clock = time.perf_counter()
    # One read of the layer: the bake opened is the bake found fresh, its
    # files verified; anything else - missing, stale, corrupt, edited - bakes.
    bake, status = load_fresh_bake(layer, name, hashes)
    # Before a bake: an image the GPU cannot show is refused (after the bake's
    # own memory refusal, which names the settings).
    check_preview_size(scene, settings if bake is None else None, resolution,
                       option=bool(args.res))
    if bake is not None:
        report["previous"] = "fresh"
    elif getattr(args, "no_bake", False):
        raise LightspeedError(f"{args.stage}: bake {name} is {status.reason()}; run lightspeed "
                              "bake (or drop --no-bake)")
    else:
        report["previous"] = "new" if status.missing else "stale"
        if status.problem:
            diagnostics.warn("stale-bake", name, f"{status.problem}; re-baked")
        bake, _ = bake_shot(scene, settings, diagnostics, progress)
        bake.input_hashes = hashes
        write_bake(bake, layer)
    report["phase_seconds"]["bake"] = time.perf_counter() - clock
    clock = time.perf_counter()
    entries_before = shader_cache_entries()
    # The session reports its compile ("compiling", fraction) as it goes:
    # the CLI's progress bar, a host's status line.
    session = PreviewSession(scene, bake, diagnostics=diagnostics,
                             shadows=getattr(args, "shadows", "on") != "off", progress=progress)
    report["phase_seconds"]["open"] = time.perf_counter() - clock
    report["gl_renderer"] = session.graph.renderer
    # Counted, not waited for: the first image should not wait on Mesa's
    # cache writer (`cmd_preview` waits for it at the end).
    report["shaders"] = shader_report(session, entries_before, settle=False)
    return session, report


def shader_report(session, entries_before: int | None, settle: bool = True
                  ) -> dict[str, Any]:
    """The ``shaders`` key of a preview's result: the programs the session
    compiled (how many, their compile and first-draw seconds, the slowest)
    and Mesa's disk cache - its state, and its entries before the session
    opened and now: the entries added are the cache's own count of what
    was compiled from scratch (none when every program was a cache hit).
    ``settle``: when the session compiled, wait until Mesa has written it
    all (a process exiting earlier loses what is queued)."""
    cache = shader_cache_status()
    after = shader_cache_entries(cache)
    if settle and after is not None and after != entries_before:
        after = shader_cache_entries(cache, settle=True)
    added = None if after is None or entries_before is None else after - entries_before
    return {**session.graph.log.summary(),
            "disk_cache": {**cache.as_dict(), "entries_before": entries_before,
                           "entries_after": after, "entries_added": added}}


def timed_levels(session, levels=LEVEL_NAMES) -> tuple[dict[str, float], np.ndarray]:
    """Each level brought up to date in turn (as progressive refinement
    does), with its seconds; the last level's image."""
    seconds, image = {}, None
    for level in levels:
        mark = time.perf_counter()
        image = session.render_level(level)  # reads the image back: the GPU is done
        seconds[level] = time.perf_counter() - mark
    return seconds, image


def edit_report(session, label: str, apply: Callable[[], Any], levels=LEVEL_NAMES) -> dict:
    """Apply one edit, then time each level and list what it re-shaded."""
    mark = len(session.graph.reshaded)
    clock = time.perf_counter()
    apply()
    set_seconds = time.perf_counter() - clock
    seconds, image = timed_levels(session, levels)
    passes = session.graph.reshaded[mark:]
    return {"edit": label, "set_seconds": set_seconds, "seconds": seconds,
            "reshaded": sorted({f"{block} x {light}" for _, block, light in passes}),
            "shading_passes": len(passes), "_image": image}


def write_preview(session, level: str, image: np.ndarray, exr: str | None, png: str | None,
                  args, metadata: dict) -> list[str]:
    """The level's linear image as a multi-part EXR (beauty, depth, normal,
    prim id) and its display-referred PNG."""
    from PIL import Image

    from lightspeed.bake.image_output import atomic_write, write_exr
    from lightspeed.bake.reference_render import RenderResult

    written = []
    if exr:
        depth, normal, prim_id = session.static_aovs()
        result = RenderResult(session.bake.width, session.bake.height,
                              image.astype(np.float32), depth, normal, prim_id, {})
        write_exr(result, exr, metadata, diagnostics=session.diagnostics)
        written.append(os.path.abspath(exr))
    if png:
        # The display transform runs on the GPU, on the level last rendered.
        rgb = session.display_image(level, display=getattr(args, "display", None),
                                    view=getattr(args, "view", None))
        atomic_write(png, lambda temp: Image.fromarray(rgb, "RGB").save(temp, format="PNG"))
        written.append(os.path.abspath(png))
    return written


def cmd_preview(args, diagnostics: Diagnostics, progress: Callable, sync: Callable) -> dict:
    from lightspeed.cli import open_shot_defaults
    from lightspeed.command_checks import check_edit_targets, output_path

    # Everything that can be refused is, before the bake and the GPU: the
    # options and outputs were checked before the command
    # (`lightspeed.cli.check_before_work`), the edits are checked here.
    exr, png = output_path(args, "--out"), output_path(args, "--png")
    edits = typed_edits(open_shot_defaults(args, diagnostics).stage, args.set)
    check_edit_targets(open_shot_defaults(args, diagnostics).stage, args.set, edits, args.edit)
    session, report = open_preview(args, diagnostics, progress, sync)
    with session:
        levels = LEVEL_NAMES[:LEVEL_NAMES.index(args.level) + 1]
        first, image = timed_levels(session, levels)
        report["first_image_seconds"] = first
        report["edits"] = []
        for path, value in edits:
            kind: list[str] = []
            entry = edit_report(session, f"{path}={value!r}",
                                lambda p=path, v=value: kind.append(session.set(p, v)), levels)
            image = entry.pop("_image")
            entry["kind"] = kind[0]
            report["edits"].append(entry)
        metadata = {"stage": os.path.abspath(args.stage), "bake": report["bake"],
                    "level": args.level, "edits": json.dumps([t for t in args.set])}
        report["outputs"] = write_preview(session, args.level, image, exr, png, args, metadata)
        report["level"] = args.level
    # Again at the end: the programs compiled since (the display transform,
    # an edit's new light variant) and the cache's entries once written.
    report["shaders"] = shader_report(session, report["shaders"]["disk_cache"]["entries_before"])
    report["_text"] = preview_summary(report)
    return report


def scripted_session(session, out_dir: str, args, diagnostics: Diagnostics) -> dict:
    """The demo's light-editing tour: intensity, colour, a move, a cone, a
    light added and removed, one material parameter - each timed per level,
    each final image written as a PNG."""
    lights = {path: light for path, (_, light) in session.scene_lights.items()}
    key, fill = lights["/World/Lights/Key"], lights["/World/Lights/Fill"]
    practical = lights["/World/Lights/Practical"]
    moved = np.array(key.transform, np.float64)
    moved[3, :3] += (0.6, 0.0, 0.3)
    added = replace(practical, path="/World/Lights/Added", param_paths={
        k: v.replace("/World/Lights/Practical", "/World/Lights/Added")
        for k, v in practical.param_paths.items()})
    added_at = np.array(practical.transform, np.float64)
    added_at[3, :3] += (-1.0, 0.5, 0.0)
    added = replace(added, transform=added_at)
    material = next(iter(sorted(session.editable_paths())), None)
    steps = [
        ("key intensity x2", lambda: session.set(key.param_paths["intensity"],
                                                 2.0 * float(key.params["intensity"]))),
        ("fill colour warmer", lambda: session.set(fill.param_paths["color"], (1.0, 0.7, 0.45))),
        ("key moved", lambda: session.set_light_transform(key.path, moved)),
        ("key cone narrower", lambda: session.set(key.param_paths["shaping:cone:angle"], 25.0)),
        ("light added", lambda: session.add_light(added)),
        ("light removed", lambda: session.remove_light(added.path)),
    ]
    if material is not None:
        steps.append((f"material {material}", lambda: session.set(material, (0.1, 0.35, 0.9))))
    report = {"first_image_seconds": timed_levels(session)[0], "edits": []}
    for i, (label, apply) in enumerate(steps):
        entry = edit_report(session, label, apply)
        image = entry.pop("_image")
        png = os.path.join(out_dir, f"preview_{i + 1:02d}.png")
        write_preview(session, "final", image, None, png, args, {})
        entry["png"] = os.path.abspath(png)
        report["edits"].append(entry)
    return report


def preview_summary(report: dict) -> str:
    """Per-level seconds of the first image and of each edit."""
    lines = [f"preview {report['bake']} on {report['gl_renderer']}",
             "  opened in {open:.2f} s (bake {bake:.2f} s)".format(**report["phase_seconds"]),
             "  first image: " + _levels_text(report["first_image_seconds"])]
    for entry in report.get("edits", []):
        lines.append(f"  {entry['edit']}: " + _levels_text(entry["seconds"])
                     + f" ({entry['shading_passes']} shading passes)")
    return "\n".join(lines)


def _levels_text(seconds: dict[str, float]) -> str:
    return ", ".join(f"{level} {1000 * s:.0f} ms" for level, s in seconds.items())
