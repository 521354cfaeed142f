"""``lightspeed preview`` and the demo's scripted edit session.

`open_preview` syncs the stage, bakes it when no up-to-date bake with these
settings exists (or refuses with ``--no-bake``), and opens a
`PreviewSession` on the GPU.  `cmd_preview` applies ``--set`` edits and
writes the image at the requested refinement level; `scripted_session` is
the demo's tour of light edits, timing every refinement level of each.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

LEVEL_NAMES = ("coarse", "half", "pixel", "final")
# What the demo's bake lets the preview change besides lights.
DEMO_EDITABLE = ("/World/Looks/RedClearcoat/*.inputs:diffuseColor",)


def parse_edit(text: str) -> tuple[str, Any]:
    """``PATH.ATTR=VALUE`` -> (attribute path, value).  VALUE is JSON (a
    number, true/false, a list for a colour or vector, a quoted string) or
    comma-separated numbers; anything else is taken as a string."""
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
        value = tuple(float(v) for v in value)
    return path.strip(), value


def open_preview(args, diagnostics: Diagnostics, progress: Callable,
                 sync: Callable, editable: tuple[str, ...] | None = None):
    """(session, report): the stage's bake for these settings - baked now
    when missing or stale, unless ``args.no_bake`` - opened on the GPU."""
    from lightspeed.bake.bake_assets import bake_layer_path, bake_status, open_fresh_bake, \
        write_bake
    from lightspeed.bake.bake_pipeline import bake_name, bake_shot
    from lightspeed.bake.input_hashes import scene_input_hashes
    from lightspeed.cli import bake_settings
    from lightspeed.delegate.preview_session import PreviewSession

    layer = getattr(args, "layer", None) or bake_layer_path(args.stage)
    scene = sync(args.stage, args, diagnostics, progress)
    settings = bake_settings(args, editable)
    resolution = args.res or scene.render_settings.resolution
    name = bake_name(scene.camera.path, settings, resolution)
    hashes = scene_input_hashes(scene, settings, settings.editable)
    status = bake_status(layer, name, hashes)
    report: dict[str, Any] = {"layer": os.path.abspath(layer), "bake": name,
                              "seconds": {}, "outputs": []}
    clock = time.perf_counter()
    if status.fresh:
        bake = open_fresh_bake(layer, name, hashes)
        report["previous"] = "fresh"
    elif getattr(args, "no_bake", False):
        why = "missing" if status.missing else "stale: " + ", ".join(status.changed)
        raise LightspeedError(f"{args.stage}: bake {name} is {why}; run lightspeed bake "
                              "(or drop --no-bake)")
    else:
        report["previous"] = "new" if status.missing else "stale"
        bake, _ = bake_shot(scene, settings, diagnostics, progress)
        bake.input_hashes = hashes
        write_bake(bake, layer)
    report["seconds"]["bake"] = time.perf_counter() - clock
    clock = time.perf_counter()
    progress("compiling shaders", 0.0)
    session = PreviewSession(scene, bake, diagnostics=diagnostics,
                             shadows=getattr(args, "shadows", "on") != "off")
    progress("compiling shaders", 1.0)
    report["seconds"]["open"] = time.perf_counter() - clock
    report["gl_renderer"] = session.graph.renderer
    return session, report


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
    edits = [parse_edit(text) for text in args.set]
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
        stem = os.path.splitext(os.path.basename(args.stage))[0]
        exr = args.out or f"{stem}.preview.exr"
        png = args.png or os.path.splitext(exr)[0] + ".png"
        metadata = {"stage": os.path.abspath(args.stage), "bake": report["bake"],
                    "level": args.level, "edits": json.dumps([t for t in args.set])}
        report["outputs"] = write_preview(session, args.level, image, exr, png, args, metadata)
        report["level"] = args.level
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
             "  opened in {:.2f} s (bake {:.2f} s)".format(report["seconds"]["open"],
                                                           report["seconds"]["bake"]),
             "  first image: " + _levels_text(report["first_image_seconds"])]
    for entry in report.get("edits", []):
        lines.append(f"  {entry['edit']}: " + _levels_text(entry["seconds"])
                     + f" ({entry['shading_passes']} shading passes)")
    return "\n".join(lines)


def _levels_text(seconds: dict[str, float]) -> str:
    return ", ".join(f"{level} {1000 * s:.0f} ms" for level, s in seconds.items())
