"""A summary of a synced `Scene` for ``lightspeed info STAGE [--json]``.

The report says what the renderer will see: how much geometry, which
materials and lights, the camera and image, the motion samples, the texture
files and the size each is held at, and - one line each, by path - every
prim the sync skipped and every warning, so nothing unsupported goes
unnoticed.  Texture files the renderer cannot use (missing, unreadable,
refused by the pixel guard) are among the warnings: the sync reports them
at the attribute that names them, as ``render`` and ``bake`` do.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from lightspeed.bake.scene import LIGHT_TYPES, Scene
from lightspeed.specialize.diagnostics import InputError
from lightspeed.specialize.textures import held_size, probe_texture

# Light inputs whose asset is a texture (UsdLux rect and dome lights).
_LIGHT_TEXTURE = "texture:file"


def scene_report(scene: Scene) -> dict[str, Any]:
    """A JSON-serialisable summary of ``scene``."""
    camera = scene.camera
    lights_by_type = Counter(light.type for light in scene.lights)
    source_types = Counter(mesh.source_type for mesh in scene.meshes)
    return {
        "stage": scene.stage_path,
        "frame": float(scene.frame),
        "motion_times": [float(t) for t in scene.motion_times],
        "resolution": [int(v) for v in scene.render_settings.resolution],
        "render_settings": scene.render_settings.path,
        "up_axis": scene.up_axis,
        "meters_per_unit": float(scene.meters_per_unit),
        "counts": {
            "meshes": len(scene.meshes),
            "moving_meshes": sum(1 for m in scene.meshes if m.moving),
            "triangles": int(sum(m.triangle_count for m in scene.meshes)),
            "points": int(sum(m.points.shape[1] for m in scene.meshes)),
            "materials": len(scene.materials),
            "shader_nodes": int(sum(len(m.nodes) for m in scene.materials.values())),
            "lights": len(scene.lights),
            "skipped": len(scene.skipped),
            "warnings": len(scene.warnings),
        },
        "meshes_by_source_type": dict(sorted(source_types.items())),
        "lights_by_type": {kind: lights_by_type.get(kind, 0) for kind in LIGHT_TYPES},
        "lights": [{"path": light.path, "type": light.type} for light in scene.lights],
        "materials": [
            {
                "path": m.path,
                "surface": m.surface.node if m.surface else None,
                "nodes": len(m.nodes),
            }
            for m in scene.materials.values()
        ],
        "camera": {
            "path": camera.path,
            "projection": camera.projection,
            "focal_length": float(camera.focal_length),
            "aperture": [float(camera.horizontal_aperture), float(camera.vertical_aperture)],
            "clipping": [float(v) for v in camera.clipping],
            "f_stop": float(camera.f_stop),
            "focus_distance": float(camera.focus_distance),
            "shutter": [float(camera.shutter_open), float(camera.shutter_close)],
            "exposure_scale": float(camera.exposure_scale),
            "moving": bool(camera.moving),
        },
        "textures": texture_files(scene),
        "skipped": [
            {"path": s.path, "type": s.type_name, "reason": s.reason} for s in scene.skipped
        ],
        "warnings": list(scene.warnings),
        "stats": {key: _plain(value) for key, value in scene.stats.items()},
    }


def format_scene_report(report: dict[str, Any]) -> str:
    """The report as text for a terminal; every skipped prim by path."""
    counts = report["counts"]
    camera = report["camera"]
    width, height = report["resolution"]
    lines = [
        f"stage      {report['stage']}",
        f"frame      {report['frame']:g}  motion times "
        + ", ".join(f"{t:g}" for t in report["motion_times"]),
        f"image      {width}x{height}"
        + (f"  (render settings {report['render_settings']})" if report["render_settings"] else ""),
        f"camera     {camera['path']} ({camera['projection']}, "
        f"focal length {camera['focal_length']:g}, "
        f"aperture {camera['aperture'][0]:g}x{camera['aperture'][1]:g}, f/{camera['f_stop']:g}, "
        f"exposure x{camera['exposure_scale']:g})",
        f"geometry   {counts['meshes']} meshes ({counts['moving_meshes']} moving), "
        f"{counts['triangles']} triangles",
    ]
    if report["meshes_by_source_type"]:
        lines.append(
            "           "
            + ", ".join(f"{n} {kind}" for kind, n in report["meshes_by_source_type"].items())
        )
    lines.append(f"materials  {counts['materials']} ({counts['shader_nodes']} shader nodes)")
    lights = ", ".join(f"{n} {kind}" for kind, n in report["lights_by_type"].items() if n)
    lines.append(f"lights     {counts['lights']}" + (f" ({lights})" if lights else ""))
    lines.append(f"textures   {len(report['textures'])}")
    for texture in report["textures"]:
        width, height = texture["size"]
        held = texture["held"]
        reduced = f", held from {held[0]}x{held[1]}" if held != [width, height] else ""
        lines.append(f"  {texture['file']} ({texture['format']} {width}x{height}{reduced}): "
                     + ", ".join(texture["attributes"]))
    lines.append(f"skipped    {counts['skipped']}")
    for skipped in report["skipped"]:
        lines.append(f"  {skipped['path']} [{skipped['type'] or 'typeless'}]: {skipped['reason']}")
    lines.append(f"warnings   {counts['warnings']}")
    for warning in report["warnings"]:
        lines.append(f"  {warning}")
    filtered = {k: v for k, v in report["stats"].items() if "skipped_by" in k and v}
    if filtered:
        lines.append("filtered   " + ", ".join(f"{k} {v}" for k, v in filtered.items()))
    return "\n".join(lines)


def texture_files(scene: Scene) -> list[dict[str, Any]]:
    """Every texture file the scene reads, once each, with the attributes
    that name it, its size and the size of the finest level a texture keeps
    (`textures.MAX_RESIDENT_TEXELS`).  Files the sync found unusable are not
    here: it replaced them by "" and warned."""
    named_by: dict[str, list[str]] = {}
    for material in scene.materials.values():
        for node in material.nodes.values():
            for file in node.texture_inputs():
                if isinstance(file.value, str) and file.value:
                    named_by.setdefault(file.value, []).append(
                        file.param_path or f"{node.path}.inputs:{file.name}")
    for light in scene.lights:
        file = light.param(_LIGHT_TEXTURE)
        if isinstance(file, str) and file:
            named_by.setdefault(file, []).append(
                light.param_paths.get(_LIGHT_TEXTURE, f"{light.path}.inputs:{_LIGHT_TEXTURE}"))
    report = []
    for file, attributes in sorted(named_by.items()):
        try:
            info = probe_texture(file)
        except InputError:
            continue  # changed since the sync, which warned about what it saw
        report.append({
            "file": file,
            "attributes": sorted(set(attributes)),
            "format": info.format,
            "size": [info.width, info.height],
            "channels": info.channels,
            "bit_depth": info.bit_depth,
            "held": list(held_size(info.width, info.height)),
        })
    return report


def _plain(value: Any) -> Any:
    """Stats may carry numpy scalars; JSON wants Python numbers."""
    if hasattr(value, "item"):
        return value.item()
    return value
