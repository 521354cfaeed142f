"""Writing renders: a multi-part EXR of every AOV, and a display PNG.

Outputs are never written half: each file is written beside its destination
under a temporary name and renamed into place, so a killed render leaves the
previous file (or none), never a truncated one.

The EXR holds scene-linear data: part ``beauty`` (R, G, B, A with the camera
exposure applied), ``depth`` (Z, camera-space distance along the view axis;
inf where nothing was hit), ``normal`` (X, Y, Z world-space shading normal),
``primId`` (id, uint32; 0 is background) and one part ``light:<name>`` per
light (R, G, B: that light's own contribution).  The PNG is beauty through
an OpenColorIO display transform: ``$OCIO`` if set, else the built-in
``ocio://default`` config, from the rendering colour space (USD's default
``lin_rec709_scene``) to the config's default display and view.
"""
from __future__ import annotations

import os
import re
import warnings
from typing import Iterable

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError

from .atomic_files import atomic_write  # noqa: F401 - the writers' entry point
from .reference_render import RenderResult

RENDERING_COLOR_SPACE = "lin_rec709_scene"


def light_part_names(paths: Iterable[str]) -> dict[str, str]:
    """``light:<prim name>``, disambiguated by path when names repeat."""
    paths = list(paths)
    names = {}
    base = {p: p.rstrip("/").split("/")[-1] or "light" for p in paths}
    for p in paths:
        name = base[p]
        if sum(1 for q in paths if base[q] == name) > 1:
            name = re.sub(r"[^0-9A-Za-z_]+", "_", p.strip("/"))
        names[p] = f"light:{name}"
    return names


def report_non_finite(array: np.ndarray, name: str, path: str,
                      diagnostics: Diagnostics | None, *, inf_allowed: bool = False) -> int:
    """Pixels of part ``name`` of the EXR at ``path`` holding NaN/Inf,
    reported - a ``non-finite`` warning in ``diagnostics``, else a Python
    `RuntimeWarning` - so none is ever written silently.  The writer writes
    what it is given (renderers zero and report their own non-finite pixels
    before this point; an EXR from elsewhere may hold them on purpose).
    ``inf_allowed``: +Inf is the part's own value for "nothing here" (depth
    where nothing was hit); NaN and -Inf still count."""
    array = np.asarray(array)
    if array.dtype.kind != "f":
        return 0
    bad = (np.isnan(array) | np.isneginf(array)) if inf_allowed else ~np.isfinite(array)
    if not bad.any():
        return 0
    pixels = bad.reshape(bad.shape[0], bad.shape[1], -1).any(axis=-1) if bad.ndim >= 2 else bad
    count = int(pixels.sum())
    message = f"{count} pixels of {name} are NaN/Inf (written as they are)"
    if diagnostics is not None:
        diagnostics.warn("non-finite", path, message)
    else:
        warnings.warn(f"{path}: {message}", RuntimeWarning, stacklevel=4)
    return count


def write_exr(result: RenderResult, path: str, metadata: dict[str, str] | None = None,
              diagnostics: Diagnostics | None = None) -> None:
    """Every AOV of ``result`` as one part of a multi-part EXR (see the
    module docstring).  A part holding NaN/Inf is reported
    (`report_non_finite`) and says so in its header
    (``lightspeed:nonFinitePixels``)."""
    import OpenEXR

    def header(name: str, array: np.ndarray | None = None, inf_allowed: bool = False) -> dict:
        h = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        for key, value in (metadata or {}).items():
            h[f"lightspeed:{key}"] = str(value)
        if array is not None:
            count = report_non_finite(array, name, path, diagnostics, inf_allowed=inf_allowed)
            if count:
                h["lightspeed:nonFinitePixels"] = str(count)
        return h

    def channels(array: np.ndarray, names: str) -> dict:
        array = np.ascontiguousarray(array)
        if len(names) == 1:
            return {names: array}
        return {c: np.ascontiguousarray(array[..., i]) for i, c in enumerate(names)}

    beauty = result.beauty.astype(np.float32)
    depth = result.depth.astype(np.float32)
    normal = result.normal.astype(np.float32)
    parts = [
        OpenEXR.Part(header("beauty", beauty), channels(beauty, "RGBA"), name="beauty"),
        OpenEXR.Part(header("depth", depth, inf_allowed=True), {"Z": depth}, name="depth"),
        OpenEXR.Part(header("normal", normal), channels(normal, "XYZ"), name="normal"),
        OpenEXR.Part(header("primId"), {"id": result.prim_id.astype(np.uint32)}, name="primId"),
    ]
    for light_path, part_name in light_part_names(result.lights).items():
        light = result.lights[light_path].astype(np.float32)
        h = header(part_name, light)
        h["lightspeed:lightPath"] = light_path
        parts.append(OpenEXR.Part(h, channels(light, "RGB"), name=part_name))
    atomic_write(path, lambda temp: OpenEXR.File(parts).write(temp))


def read_exr_parts(path: str) -> dict[str, dict[str, np.ndarray]]:
    """Every part of an EXR as {part name: {channel: array}} (for tests and
    comparisons)."""
    import OpenEXR

    if not os.path.isfile(path):
        raise InputError("no such EXR file", where=path)
    f = OpenEXR.File(path, separate_channels=True)
    return {part.name(): {name: ch.pixels for name, ch in part.channels.items()} for part in f.parts}


def display_transform(config_path: str | None = None, display: str | None = None,
                      view: str | None = None, source: str = RENDERING_COLOR_SPACE,
                      diagnostics: Diagnostics | None = None):
    """A CPU processor from the rendering space to a display/view."""
    import PyOpenColorIO as ocio

    config_path = config_path or os.environ.get("OCIO") or "ocio://default"
    try:
        config = ocio.Config.CreateFromFile(config_path)
    except Exception as exc:  # OCIO raises its own Exception type
        raise InputError(f"cannot load OpenColorIO config: {exc}", where=config_path) from None
    display = display or config.getDefaultDisplay()
    view = view or config.getDefaultView(display)
    if config.getColorSpace(source) is None:
        if diagnostics is not None:
            diagnostics.warn("color", config_path,
                             f"config has no colour space {source!r}; treating the render as "
                             "its scene_linear role")
        source = ocio.ROLE_SCENE_LINEAR
    try:
        transform = ocio.DisplayViewTransform(src=source, display=display, view=view)
        processor = config.getProcessor(transform)
    except Exception as exc:
        raise InputError(f"display {display!r} / view {view!r}: {exc}", where=config_path) from None
    return processor.getDefaultCPUProcessor(), display, view


def write_display_png(beauty: np.ndarray, path: str, *, config_path: str | None = None,
                      display: str | None = None, view: str | None = None,
                      diagnostics: Diagnostics | None = None) -> tuple[str, str]:
    """Beauty through the OCIO display transform into an 8-bit PNG."""
    from PIL import Image

    processor, display, view = display_transform(config_path, display, view,
                                                  diagnostics=diagnostics)
    rgb = np.ascontiguousarray(beauty[..., :3], dtype=np.float32).copy()
    processor.applyRGB(rgb)
    encoded = np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0)
    image = Image.fromarray(np.round(encoded * 255.0).astype(np.uint8), "RGB")
    atomic_write(path, lambda temp: image.save(temp, format="PNG"))
    return display, view
