"""The bake on disk: a USD layer beside the shot and the assets it references.

DESIGN.md section 3.5.  Beside ``/dir/shot.usda`` a bake writes

* ``/dir/shot.lightspeed.usda`` - a USD layer holding only ``/Lightspeed``
  (so a pipeline can sublayer it into the shot without clashing), with one
  prim ``/Lightspeed/Bakes/<name>`` per bake: camera, stage, frame,
  resolution, every `BakeSettings` field, render origin, exposure scale,
  parameter tables, channel layouts, light variants, stats, the content hash
  of every input (customData ``lightspeed.inputHashes``) and of every asset
  file (``lightspeed.assetHashes``), and relative asset paths into
* ``/dir/shot.lightspeed/<name>.<token>/`` - one versioned folder per bake
  (``token``: a hash of the folder's content):

  - ``dfb.exr``     one flat part per deep-framebuffer block: the block's
                    rows laid out in a 2D image ``IMAGE_WIDTH`` wide (row r
                    at pixel r, zero padded), channels ``sample`` and
                    ``primId`` (UINT, int32 bits), float slots ``f000``...
                    (FLOAT), int slots ``i000``... (UINT) and, with a dome
                    that casts shadows, ``domeVisibility`` (FLOAT); the header
                    carries the material, the row count, the channel layout
                    and the compression record as JSON;
  - ``ifb.exr``     part ``pixels`` (flat: ``alpha``, ``depth`` FLOAT,
                    ``primId``, ``frontSample`` UINT with ``id + 1``, 0 for
                    none) and part ``entries`` (DEEP scanline: per pixel as
                    many samples as the pixel has CSR entries, channels
                    ``sample`` UINT and ``weight`` FLOAT, in entry order; the
                    part is absent when there are no entries at all, which
                    the binding cannot type);
  - ``shadow.exr``  parts ``positions`` (X, Y, Z FLOAT) and ``triangles``
                    (``v0``-``v2``, ``primId``, ``flags`` UINT: bit 0 opaque,
                    bit 1 double-sided; ``opacity`` FLOAT at the centroid),
                    each laid out like a DFB block;
  - ``glsl/<material>/<variant>.frag`` and ``graph.json``.

Compression is lossless everywhere (ZIP for flat parts, ZIPS for the deep
one; EXR allows no ZIP on deep data) and every array round-trips bit-exact.

Writes are atomic (write aside, then rename): the files go into a fresh
``.tmp-*`` folder, which is renamed to its versioned name; only then is the
layer replaced (written aside, ``os.replace``), and only then are folders it
no longer references removed.  A crash at any point leaves the previous
layer and the folder it references intact; a killed writer's ``.tmp-*``
folder is never referenced, so readers ignore it, and the next write sweeps
it.  Writers of one shot serialize on a lock file; several bakes (cameras,
settings) share one layer and folder and writing one never touches the
others.  Readers verify every asset against its recorded hash, and never
hand out a stale bake without being told (`open_fresh_bake`).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from lightspeed.specialize.channel_layout import Channel, ChannelLayout
from lightspeed.specialize.diagnostics import LightspeedError
from lightspeed.specialize.ir import TYPES_BY_NAME

from .deep_framebuffer import DeepFramebuffer, DeepFramebufferBlock
from .indirect_framebuffer import IndirectFramebuffer
from .input_hashes import BAKE_FORMAT_VERSION
from .pixel_filter import PixelFilter
from .shadow_geometry import ShadowGeometry
from .shot_bake import BakeSettings, MaterialShaders, ShotBake

DFB_FILE = "dfb.exr"
IFB_FILE = "ifb.exr"
SHADOW_FILE = "shadow.exr"
GRAPH_FILE = "graph.json"
GLSL_FOLDER = "glsl"
IMAGE_WIDTH = 1024  # rows of a table per image scanline (a texture-friendly width)
TEMP_PREFIX = ".tmp-"
LOCK_FILE = ".lock"
ROOT = "/Lightspeed"
BAKES = "/Lightspeed/Bakes"
# The steps of `write_bake`, in order; ``_fail_after`` names one.
WRITE_STEPS = ("dfb", "ifb", "shadow", "glsl", "graph", "folder", "layer")

_NS = "lightspeed:"
_TOKEN_CHARS = 12
_FLAG_OPAQUE = 1
_FLAG_DOUBLE_SIDED = 2


class SimulatedCrash(RuntimeError):
    """Raised by `write_bake`'s ``_fail_after`` hook (tests of atomicity)."""


@dataclass(frozen=True)
class BakeInfo:
    """What the layer says about one bake, without reading its assets."""

    name: str
    camera_path: str
    stage_path: str
    frame: float
    width: int
    height: int
    settings: BakeSettings
    folder: str  # absolute path of the bake's asset folder


@dataclass
class BakeStatus:
    """Whether a bake matches the current inputs (DESIGN.md section 3.5: a
    stale bake is detected, never silently used).  ``changed`` lists the
    input names whose hash differs, was added or was removed."""

    name: str | None
    fresh: bool
    changed: list[str] = field(default_factory=list)
    missing: bool = False


# --------------------------------------------------------------------------
# Paths
# --------------------------------------------------------------------------

def bake_layer_path(stage_path: str) -> str:
    """``/dir/shot.usda`` -> ``/dir/shot.lightspeed.usda``."""
    root, _ext = os.path.splitext(os.path.abspath(stage_path))
    return f"{root}.lightspeed.usda"


def bake_folder_path(layer_path: str) -> str:
    """``/dir/shot.lightspeed.usda`` -> ``/dir/shot.lightspeed``."""
    root, _ext = os.path.splitext(os.path.abspath(layer_path))
    return root


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------

def _checkpoint(step: str, fail_after: str | None) -> None:
    """Test hook: the simulated crash after ``step`` (monkeypatched by the
    kill test to end the process instead)."""
    if step == fail_after:
        raise SimulatedCrash(f"simulated crash after the {step!r} step of a bake write")


def write_bake(bake: ShotBake, layer_path: str | None = None, *,
               _fail_after: str | None = None) -> list[str]:
    """Write ``bake`` beside its stage (or into ``layer_path``) and return the
    paths written, the layer first.  ``_fail_after`` (one of `WRITE_STEPS`)
    raises `SimulatedCrash` right after that step, to test atomicity."""
    if _fail_after is not None and _fail_after not in WRITE_STEPS:
        raise ValueError(f"unknown write step {_fail_after!r}; one of {', '.join(WRITE_STEPS)}")
    layer_path = os.path.abspath(layer_path or bake_layer_path(bake.stage_path))
    folder = bake_folder_path(layer_path)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise LightspeedError(f"cannot create the bake folder: {exc.strerror or exc}",
                              where=folder) from None
    with _write_lock(folder):
        _sweep_temp_folders(folder)
        return _write_locked(bake, layer_path, folder, _fail_after)


def _write_locked(bake: ShotBake, layer_path: str, folder: str,
                  fail_after: str | None) -> list[str]:
    # Read the layer first: a corrupt layer stops the write before any work.
    layer = _layer_for_edit(layer_path)
    stem = _folder_stem(bake.name)
    temp = final = None
    created_final = committed = False
    try:
        temp = tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{stem}-", dir=folder)
        # mkdtemp's private 0700 would lock the render farm out of the bake.
        os.chmod(temp, 0o777 & ~_umask())
        files = _write_assets(bake, temp, fail_after)
        for rel in files:  # on disk before the rename makes the folder count
            _fsync_file(os.path.join(temp, rel))
        asset_hashes = {rel: _sha256_file(os.path.join(temp, rel)) for rel in files}
        token = hashlib.sha256("".join(f"{rel}\0{h}\n" for rel, h in sorted(asset_hashes.items()))
                               .encode()).hexdigest()[:_TOKEN_CHARS]
        final_name = f"{stem}.{token}"
        final = os.path.join(folder, final_name)
        if os.path.isdir(final):
            # The same content is already there, complete: only finished
            # folders ever get a versioned name.
            shutil.rmtree(temp)
        else:
            os.rename(temp, final)
            created_final = True
            _fsync_dir(folder)
        temp = None
        _checkpoint("folder", fail_after)
        _author_bake(layer, bake, layer_path, final_name, files, asset_hashes)
        _atomic_write(layer_path, lambda path: _export(layer, path))
        committed = True
        _checkpoint("layer", fail_after)
        _remove_superseded(folder, stem, _referenced_folders(layer))
    except BaseException as exc:
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)
        if created_final and not committed:
            shutil.rmtree(final, ignore_errors=True)
        if isinstance(exc, OSError):
            # Name what the user can fix: the bake folder, or the layer's
            # folder when its write-aside file failed.
            failed = exc.filename if isinstance(exc.filename, str) else folder
            where = folder if failed.startswith(folder + os.sep) or failed == folder \
                else layer_path
            raise LightspeedError(f"cannot write the bake: {exc.strerror or exc}",
                                  where=where) from None
        raise
    return [layer_path] + [os.path.join(final, rel) for rel in files]


def _write_assets(bake: ShotBake, folder: str, fail_after: str | None) -> list[str]:
    """Every asset file of ``bake`` into ``folder``; their relative paths."""
    _write_dfb(bake.dfb, os.path.join(folder, DFB_FILE))
    _checkpoint("dfb", fail_after)
    _write_ifb(bake.ifb, os.path.join(folder, IFB_FILE))
    _checkpoint("ifb", fail_after)
    _write_shadow(bake.shadow_geometry, os.path.join(folder, SHADOW_FILE))
    _checkpoint("shadow", fail_after)
    glsl = []
    for rel, source in _glsl_files(bake.shaders).values():
        path = os.path.join(folder, rel)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        _write_bytes(path, source.encode("utf-8"))
        glsl.append(rel)
    _checkpoint("glsl", fail_after)
    _write_bytes(os.path.join(folder, GRAPH_FILE), _dumps(bake.graph, tagged=True).encode())
    _checkpoint("graph", fail_after)
    return [DFB_FILE, IFB_FILE, SHADOW_FILE, GRAPH_FILE] + glsl


def _glsl_files(shaders: dict[str, MaterialShaders]) -> dict[tuple[str, str], tuple[str, str]]:
    """(material key, variant) -> (relative file, source), with file-safe,
    collision-free folder and file names."""
    out = {}
    folders: set[str] = set()
    for key in shaders:
        folder = _unique(_file_stem(key), folders)
        names: set[str] = set()
        for variant, source in shaders[key].glsl.items():
            name = _unique(_file_stem(variant), names)
            out[(key, variant)] = (f"{GLSL_FOLDER}/{folder}/{name}.frag", source)
    return out


def _unique(stem: str, used: set[str]) -> str:
    name, n = stem, 1
    while name.lower() in used:  # case-insensitive file systems
        n += 1
        name = f"{stem}_{n}"
    used.add(name.lower())
    return name


# --------------------------------------------------------------------------
# EXR files
# --------------------------------------------------------------------------

def _table_image(column: np.ndarray, rows: int) -> np.ndarray:
    """A (rows,) column as a zero-padded (ceil(rows / W), W) image."""
    height = max(1, math.ceil(rows / IMAGE_WIDTH))
    image = np.zeros(height * IMAGE_WIDTH, column.dtype)
    image[:rows] = column
    return image.reshape(height, IMAGE_WIDTH)


def _table_column(channels: dict, name: str, dtype, rows: int, path: str) -> np.ndarray:
    """The inverse of `_table_image`, checking what the file holds."""
    image = channels.get(name)
    height = max(1, math.ceil(rows / IMAGE_WIDTH))
    if (image is None or image.dtype != dtype or image.ndim != 2
            or image.shape != (height, IMAGE_WIDTH)):
        raise LightspeedError(f"bake asset is corrupt: channel {name!r} is missing or has the "
                              "wrong type or size; re-bake", where=path)
    return image.reshape(-1)[:rows].copy()


def _as_uint32_bits(array: np.ndarray) -> np.ndarray:
    """int32 ids stored as UINT channels bit for bit."""
    return np.ascontiguousarray(array, dtype=np.int32).view(np.uint32)


def _flat_header(**metadata) -> dict:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "lightspeed:format": BAKE_FORMAT_VERSION}
    header.update({f"lightspeed:{k}": v for k, v in metadata.items()})
    return header


def _write_dfb(dfb: DeepFramebuffer, path: str) -> None:
    import OpenEXR

    parts = []
    for b, block in enumerate(dfb.blocks):
        rows = block.rows
        layout = block.layout
        floats = np.asarray(block.floats, np.float32) if rows else \
            np.zeros((0, layout.float_slots), np.float32)
        ints = np.asarray(block.ints, np.uint32) if rows else \
            np.zeros((0, layout.int_slots), np.uint32)
        if floats.shape != (rows, layout.float_slots) or ints.shape != (rows, layout.int_slots) \
                or np.shape(block.prim_id) != (rows,):
            raise ValueError(f"deep framebuffer block {block.material!r}: arrays do not match "
                             f"its layout ({layout.float_slots} float and {layout.int_slots} "
                             "int slots, one prim id per row)")
        channels = {"sample": _table_image(_as_uint32_bits(block.samples), rows),
                    "primId": _table_image(_as_uint32_bits(block.prim_id), rows)}
        for s in range(layout.float_slots):
            channels[f"f{s:03d}"] = _table_image(floats[:, s], rows)
        for s in range(layout.int_slots):
            channels[f"i{s:03d}"] = _table_image(ints[:, s], rows)
        if block.dome_visibility is not None:
            channels["domeVisibility"] = _table_image(
                np.ascontiguousarray(block.dome_visibility, np.float32), rows)
        header = _flat_header(block=b, blocks=len(dfb.blocks), sampleCount=int(dfb.sample_count),
                              material=block.material, rows=rows,
                              layout=_dumps(_layout_to_json(layout)),
                              compression=_dumps(block.compression, tagged=True))
        parts.append(OpenEXR.Part(header, channels, name=f"block{b}"))
    if not parts:  # an EXR needs a part; this one only records the count
        header = _flat_header(blocks=0, sampleCount=int(dfb.sample_count))
        parts.append(OpenEXR.Part(header, {"sample": np.zeros((1, 1), np.uint32)}, name="empty"))
    _write_exr(parts, path)


def _read_dfb(path: str) -> DeepFramebuffer:
    parts = _read_exr(path)
    first = parts[0][1] if parts else {}
    count = _header_int(first, "blocks", path)
    sample_count = _header_int(first, "sampleCount", path)
    blocks = []
    if count:
        by_index = {}
        for _name, header, channels in parts:
            b = _header_int(header, "block", path)
            rows = _header_int(header, "rows", path)
            layout = _layout_from_json(_loads(_header_str(header, "layout", path), path), path)
            samples = _table_column(channels, "sample", np.uint32, rows, path).view(np.int32)
            prim_id = _table_column(channels, "primId", np.uint32, rows, path).view(np.int32)
            floats = _slot_columns(channels, "f", layout.float_slots, np.float32, rows, path)
            ints = _slot_columns(channels, "i", layout.int_slots, np.uint32, rows, path)
            compression = _loads(_header_str(header, "compression", path), path, tagged=True)
            visibility = (_table_column(channels, "domeVisibility", np.float32, rows, path)
                          if "domeVisibility" in channels else None)
            by_index[b] = DeepFramebufferBlock(_header_str(header, "material", path), samples,
                                               prim_id, layout, floats, ints, compression,
                                               visibility)
        if sorted(by_index) != list(range(count)):
            raise LightspeedError(f"bake asset is corrupt: expected {count} deep framebuffer "
                                  "blocks; re-bake", where=path)
        blocks = [by_index[b] for b in range(count)]
    return DeepFramebuffer(blocks, sample_count)


def _slot_columns(channels: dict, prefix: str, slots: int, dtype, rows: int,
                  path: str) -> np.ndarray:
    if not slots:
        return np.zeros((rows, 0), dtype)
    return np.stack([_table_column(channels, f"{prefix}{s:03d}", dtype, rows, path)
                     for s in range(slots)], axis=1)


def _write_ifb(ifb: IndirectFramebuffer, path: str) -> None:
    import OpenEXR

    shape = (ifb.height, ifb.width)
    if ifb.pixels <= 0:
        raise ValueError("the indirect framebuffer has no pixels")
    offsets = np.asarray(ifb.offsets, np.int64)
    counts = np.diff(offsets)
    entries = ifb.entry_count
    if offsets.shape != (ifb.pixels + 1,) or offsets[0] != 0 or offsets[-1] != entries \
            or (counts < 0).any() or np.shape(ifb.weight) != (entries,):
        raise ValueError("indirect framebuffer offsets do not describe its entries")
    front = np.asarray(ifb.front_sample, np.int64)
    if front.size and front.min() < -1:
        raise ValueError("front shading sample ids must be -1 (none) or valid ids")
    pixels = {"alpha": np.ascontiguousarray(ifb.alpha, np.float32).reshape(shape),
              "depth": np.ascontiguousarray(ifb.depth, np.float32).reshape(shape),
              "primId": np.ascontiguousarray(ifb.prim_id, np.uint32).reshape(shape),
              # Stored as id + 1 so that 0 means "no front sample", like primId.
              "frontSample": (front + 1).astype(np.uint32).reshape(shape)}
    header = _flat_header(entries=str(entries), stats=_dumps(ifb.stats, tagged=True),
                          frontSampleEncoding="shading sample id + 1; 0 = none")
    parts = [OpenEXR.Part(header, pixels, name="pixels")]
    if entries:
        sample = _as_uint32_bits(ifb.sample)
        weight = np.ascontiguousarray(ifb.weight, np.float32)
        deep = {"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline,
                "lightspeed:format": BAKE_FORMAT_VERSION}
        parts.append(OpenEXR.Part(deep, {"sample": _deep_pixels(sample, offsets, counts, shape),
                                         "weight": _deep_pixels(weight, offsets, counts, shape)},
                                  name="entries"))
    _write_exr(parts, path)


def _deep_pixels(values: np.ndarray, offsets: np.ndarray, counts: np.ndarray,
                 shape: tuple[int, int]) -> np.ndarray:
    """CSR values as the binding's deep channel: an object image holding
    each pixel's entries (None where it has none).  Pixels with equal entry
    counts are gathered at once, so the work is per distinct count, not per
    entry."""
    out = np.full(counts.shape[0], None, dtype=object)
    for k in np.unique(counts[counts > 0]):
        pixels = np.flatnonzero(counts == k)
        rows = values[offsets[pixels][:, None] + np.arange(k)]  # (pixels, k)
        out[pixels] = np.fromiter(iter(rows), dtype=object, count=pixels.size)
    return out.reshape(shape)


def _read_ifb(path: str) -> IndirectFramebuffer:
    parts = {name: (header, channels) for name, header, channels in _read_exr(path)}
    if "pixels" not in parts:
        raise LightspeedError("bake asset is corrupt: no 'pixels' part; re-bake", where=path)
    header, pixels = parts["pixels"]
    entries = _header_int(header, "entries", path)
    alpha = pixels.get("alpha")
    if alpha is None or alpha.ndim != 2:
        raise LightspeedError("bake asset is corrupt: no alpha image; re-bake", where=path)
    height, width = alpha.shape

    def image(name, dtype):
        data = pixels.get(name)
        if data is None or data.dtype != dtype or data.shape != (height, width):
            raise LightspeedError(f"bake asset is corrupt: image {name!r} is missing or has "
                                  "the wrong type or size; re-bake", where=path)
        return data

    front = (image("frontSample", np.uint32).astype(np.int64) - 1).astype(np.int32)
    if entries:
        if "entries" not in parts:
            raise LightspeedError("bake asset is corrupt: no 'entries' part; re-bake", where=path)
        deep = parts["entries"][1]
        # The channels of a deep part share one sample count table.
        counts = _deep_counts(deep.get("sample"), (height, width), path)
        sample = _flatten_deep(deep.get("sample"), counts, np.uint32, path).view(np.int32)
        weight = _flatten_deep(deep.get("weight"), counts, np.float32, path)
        if sample.shape[0] != entries:
            raise LightspeedError("bake asset is corrupt: the entry count disagrees with the "
                                  "header; re-bake", where=path)
    else:
        counts = np.zeros(height * width, np.int64)
        sample, weight = np.zeros(0, np.int32), np.zeros(0, np.float32)
    offsets = np.zeros(height * width + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    return IndirectFramebuffer(width, height, offsets, sample, weight,
                               image("alpha", np.float32).copy(),
                               image("depth", np.float32).copy(),
                               image("primId", np.uint32).copy(), front,
                               _loads(_header_str(header, "stats", path), path, tagged=True))


def _deep_counts(pixels, shape, path) -> np.ndarray:
    """Per-pixel sample counts of a deep channel (an object image of
    per-pixel arrays, None where a pixel has no samples)."""
    if pixels is None or pixels.shape != shape:
        raise LightspeedError("bake asset is corrupt: a deep channel is missing or has the "
                              "wrong size; re-bake", where=path)
    flat = pixels.reshape(-1)
    return np.fromiter((0 if p is None else len(p) for p in flat), np.int64, count=flat.size)


def _flatten_deep(pixels, counts: np.ndarray, dtype, path) -> np.ndarray:
    """A deep channel's samples concatenated in pixel order (CSR values)."""
    if pixels is None or pixels.size != counts.size:
        raise LightspeedError("bake asset is corrupt: a deep channel is missing; re-bake",
                              where=path)
    present = pixels.reshape(-1)[counts > 0]
    values = np.concatenate(list(present)) if present.size else np.zeros(0, dtype)
    if values.dtype != dtype or values.shape[0] != counts.sum():
        raise LightspeedError("bake asset is corrupt: a deep channel has the wrong type or "
                              "length; re-bake", where=path)
    return values


def _write_shadow(shadow: ShadowGeometry, path: str) -> None:
    import OpenEXR

    positions = np.asarray(shadow.positions, np.float32).reshape(-1, 3)
    triangles = np.asarray(shadow.triangles, np.int32).reshape(-1, 3)
    count = triangles.shape[0]
    flags = (np.where(np.asarray(shadow.opaque, bool), _FLAG_OPAQUE, 0)
             | np.where(np.asarray(shadow.double_sided, bool), _FLAG_DOUBLE_SIDED, 0))
    flags = np.broadcast_to(flags, (count,)).astype(np.uint32)
    vertices = positions.shape[0]
    parts = [
        OpenEXR.Part(_flat_header(count=vertices),
                     {axis: _table_image(np.ascontiguousarray(positions[:, i]), vertices)
                      for i, axis in enumerate("XYZ")}, name="positions"),
        OpenEXR.Part(_flat_header(count=count, flags="bit 0 opaque, bit 1 double-sided"),
                     {"v0": _table_image(_as_uint32_bits(triangles[:, 0]), count),
                      "v1": _table_image(_as_uint32_bits(triangles[:, 1]), count),
                      "v2": _table_image(_as_uint32_bits(triangles[:, 2]), count),
                      "primId": _table_image(_as_uint32_bits(shadow.prim_id), count),
                      "flags": _table_image(flags, count),
                      "opacity": _table_image(np.ascontiguousarray(
                          shadow.opacity, np.float32), count)}, name="triangles"),
    ]
    _write_exr(parts, path)


def _read_shadow(path: str) -> ShadowGeometry:
    parts = {name: (header, channels) for name, header, channels in _read_exr(path)}
    if "positions" not in parts or "triangles" not in parts:
        raise LightspeedError("bake asset is corrupt: missing a part; re-bake", where=path)
    header, channels = parts["positions"]
    vertices = _header_int(header, "count", path)
    positions = np.stack([_table_column(channels, a, np.float32, vertices, path)
                          for a in "XYZ"], axis=1)
    header, channels = parts["triangles"]
    count = _header_int(header, "count", path)
    triangles = np.stack([_table_column(channels, f"v{i}", np.uint32, count, path)
                          for i in range(3)], axis=1).view(np.int32)
    prim_id = _table_column(channels, "primId", np.uint32, count, path).view(np.int32)
    flags = _table_column(channels, "flags", np.uint32, count, path)
    opacity = _table_column(channels, "opacity", np.float32, count, path)
    return ShadowGeometry(positions, triangles, prim_id, (flags & _FLAG_OPAQUE) != 0,
                          (flags & _FLAG_DOUBLE_SIDED) != 0, opacity)


def _exr():
    """The binding, with its thread pool on (it is off by default, and ZIP
    of large tables is the bulk of a bake write)."""
    import OpenEXR

    if OpenEXR.global_thread_count() == 0:
        OpenEXR.set_global_thread_count(min(os.cpu_count() or 1, 8))
    return OpenEXR


def _write_exr(parts: list, path: str) -> None:
    OpenEXR = _exr()
    # The parts of a multi-part file must share one display window (their
    # data windows differ): the smallest that holds them all.
    width = height = 1
    for part in parts:
        for channel in part.channels.values():
            shape = np.shape(channel.pixels)
            height, width = max(height, shape[0]), max(width, shape[1] if len(shape) > 1 else 1)
    for part in parts:
        part.header["displayWindow"] = (np.array([0, 0], np.int32),
                                        np.array([width - 1, height - 1], np.int32))
    try:
        OpenEXR.File(parts).write(path)
    except RuntimeError as exc:  # the binding's I/O errors (disk full, permissions)
        raise LightspeedError(f"cannot write the bake asset: {exc}", where=path) from None


def _read_exr(path: str) -> list[tuple[str, dict, dict[str, np.ndarray]]]:
    """Every part as (name, header, {channel: pixels}); decoding failures
    become an error naming the file."""
    OpenEXR = _exr()
    try:
        f = OpenEXR.File(path, separate_channels=True)
        return [(part.name(), dict(part.header),
                 {name: ch.pixels for name, ch in part.channels.items()}) for part in f.parts]
    except Exception as exc:  # the binding raises RuntimeError/ValueError/...
        raise LightspeedError(f"bake asset cannot be read ({exc}); re-bake", where=path) from None


def _header_str(header: dict, key: str, path: str) -> str:
    value = header.get(f"lightspeed:{key}")
    if not isinstance(value, str):
        raise LightspeedError(f"bake asset is corrupt: header lacks lightspeed:{key}; re-bake",
                              where=path)
    return value


def _header_int(header: dict, key: str, path: str) -> int:
    value = header.get(f"lightspeed:{key}")
    try:
        return int(value)
    except (TypeError, ValueError):
        raise LightspeedError(f"bake asset is corrupt: header lacks lightspeed:{key}; re-bake",
                              where=path) from None


# --------------------------------------------------------------------------
# JSON: channel layouts and free-form records
# --------------------------------------------------------------------------

def _layout_to_json(layout: ChannelLayout) -> list[dict]:
    return [{"name": c.name, "type": c.type.name, "pool": c.pool, "offset": c.offset,
             "literal": _plain(c.literal), "alias_of": c.alias_of}
            for c in layout.channels.values()]


def _layout_from_json(data: Any, path: str) -> ChannelLayout:
    try:
        channels = {}
        for c in data:
            literal = _tuples(c["literal"])
            channels[c["name"]] = Channel(c["name"], TYPES_BY_NAME[c["type"]], c["pool"],
                                          int(c["offset"]), literal, c["alias_of"])
        return ChannelLayout(channels)
    except (KeyError, TypeError, ValueError) as exc:
        raise LightspeedError(f"bake asset is corrupt: bad channel layout ({exc}); re-bake",
                              where=path) from None


def _plain(value: Any) -> Any:
    """Literals as JSON: numpy scalars as Python ones, tuples as lists
    (`_tuples` turns them back: a literal is never a list)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _tag(value: Any) -> Any:
    """Free-form records (graph, stats, compression) as JSON, keeping what
    JSON would lose: tuples, dictionaries with non-string keys, arrays."""
    if isinstance(value, tuple):
        return {"__tuple__": [_tag(v) for v in value]}
    if isinstance(value, list):
        return [_tag(v) for v in value]
    if isinstance(value, dict):
        if all(isinstance(k, str) for k in value) and not any(k.startswith("__") for k in value):
            return {k: _tag(v) for k, v in value.items()}
        return {"__items__": [[_tag(k), _tag(v)] for k, v in value.items()]}
    if isinstance(value, np.ndarray):
        return {"__ndarray__": _tag(value.tolist()), "dtype": value.dtype.str,
                "shape": list(value.shape)}
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} in a bake record")


def _untag(value: Any) -> Any:
    if isinstance(value, list):
        return [_untag(v) for v in value]
    if isinstance(value, dict):
        if set(value) == {"__tuple__"}:
            return tuple(_untag(v) for v in value["__tuple__"])
        if set(value) == {"__items__"}:
            return {_hashable(_untag(k)): _untag(v) for k, v in value["__items__"]}
        if set(value) == {"__ndarray__", "dtype", "shape"}:
            return np.array(_untag(value["__ndarray__"]), dtype=np.dtype(value["dtype"])
                            ).reshape(value["shape"])
        return {k: _untag(v) for k, v in value.items()}
    return value


def _hashable(key: Any) -> Any:
    return tuple(_hashable(k) for k in key) if isinstance(key, list) else key


def _dumps(value: Any, *, tagged: bool = False) -> str:
    return json.dumps(_tag(value) if tagged else value, separators=(",", ":"))


def _loads(text: str, path: str, *, tagged: bool = False) -> Any:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise LightspeedError(f"bake record is not valid JSON ({exc}); re-bake",
                              where=path) from None
    return _untag(value) if tagged else value


# --------------------------------------------------------------------------
# The layer
# --------------------------------------------------------------------------

def _layer_for_edit(layer_path: str):
    from pxr import Sdf

    if os.path.exists(layer_path):
        return _open_layer(layer_path)
    return Sdf.Layer.CreateAnonymous(".usda")


def _open_layer(layer_path: str):
    """The layer as it is on disk now (anonymous: never a cached copy from
    the layer registry, which would predate the last write)."""
    from pxr import Sdf, Tf

    if not os.path.isfile(layer_path):
        raise LightspeedError("no bake layer (the shot was never baked)", where=layer_path)
    try:
        layer = Sdf.Layer.OpenAsAnonymous(layer_path)
    except Tf.ErrorException as exc:
        layer, reason = None, str(exc).strip().splitlines()[-1]
    else:
        reason = "not a USD layer"
    if layer is None:
        raise LightspeedError(f"the bake layer cannot be read ({reason}); delete it and re-bake",
                              where=layer_path)
    return layer


def _export(layer, path: str) -> None:
    if not layer.Export(path):
        raise OSError(f"USD could not write {path}")


def _scope(layer, path: str):
    from pxr import Sdf

    spec = layer.GetPrimAtPath(path)
    if spec is None:
        spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    spec.typeName = "Scope"
    return spec


def _prim_name(name: str) -> str:
    """A valid, collision-free prim name for a bake name."""
    from pxr import Tf

    ident = Tf.MakeValidIdentifier(name or "bake")
    if ident != name:
        ident = f"{ident}_{hashlib.sha256(name.encode()).hexdigest()[:8]}"
    return ident


def _folder_stem(name: str) -> str:
    return _file_stem(name).lstrip(".") or "bake"


def _file_stem(text: str) -> str:
    # Same rule as `bake.specialization.file_stem` (not imported: it would
    # pull the renderer into every reader of a bake).
    return re.sub(r"[^0-9A-Za-z_.-]+", "_", text.strip("/<>")) or "material"


def _author_bake(layer, bake: ShotBake, layer_path: str, folder_name: str,
                 files: list[str], asset_hashes: dict[str, str]) -> None:
    from pxr import Gf, Sdf, Vt

    layer.defaultPrim = ROOT.strip("/")
    layer.documentation = ("Lightspeed bakes of the shot (generated; sublayer it, do not edit: "
                           "rewritten by every bake)")
    _scope(layer, ROOT)
    bakes = _scope(layer, BAKES)
    for existing in list(bakes.nameChildren.values()):
        if _spec_value(existing, "name") == bake.name:
            del bakes.nameChildren[existing.name]
    spec = Sdf.PrimSpec(bakes, _prim_name(bake.name), Sdf.SpecifierDef, "Scope")
    T = Sdf.ValueTypeNames

    def attr(name, type_name, value):
        a = Sdf.AttributeSpec(spec, _NS + name, type_name, declaresCustom=True)
        a.default = value

    def asset(rel):
        return f"./{os.path.basename(bake_folder_path(layer_path))}/{folder_name}/{rel}"

    settings = bake.settings
    attr("name", T.String, bake.name)
    attr("formatVersion", T.Int, BAKE_FORMAT_VERSION)
    attr("stagePath", T.String, bake.stage_path)
    attr("cameraPath", T.String, bake.camera_path)
    if Sdf.Path.IsValidPathString(bake.camera_path) and Sdf.Path(bake.camera_path).IsPrimPath():
        rel = Sdf.RelationshipSpec(spec, _NS + "camera", custom=True)
        rel.targetPathList.explicitItems = [Sdf.Path(bake.camera_path)]
    attr("frame", T.Double, float(bake.frame))
    attr("resolution", T.Int2, Gf.Vec2i(int(bake.width), int(bake.height)))
    if settings.resolution is not None:
        attr("settings:resolution", T.Int2, Gf.Vec2i(*map(int, settings.resolution)))
    attr("settings:samples", T.Int, int(settings.samples))
    attr("settings:seed", T.Int64, int(settings.seed))
    attr("settings:lightSamples", T.Int, int(settings.light_samples))
    attr("settings:pixelFilter", T.Token, settings.pixel_filter.kind)
    attr("settings:pixelFilterWidth", T.Double, float(settings.pixel_filter.width))
    attr("settings:opacityThreshold", T.Double, float(settings.opacity_threshold))
    attr("settings:depthOfField", T.Bool, bool(settings.depth_of_field))
    attr("settings:shadingRate", T.Double, float(settings.shading_rate))
    attr("settings:editable", T.StringArray, Vt.StringArray(list(settings.editable)))
    attr("renderOrigin", T.Double3, Gf.Vec3d(*map(float, np.asarray(bake.render_origin))))
    attr("exposureScale", T.Double, float(bake.exposure_scale))
    attr("folder", T.String, folder_name)
    attr("assets:dfb", T.Asset, Sdf.AssetPath(asset(DFB_FILE)))
    attr("assets:ifb", T.Asset, Sdf.AssetPath(asset(IFB_FILE)))
    attr("assets:shadowGeometry", T.Asset, Sdf.AssetPath(asset(SHADOW_FILE)))
    attr("assets:graph", T.Asset, Sdf.AssetPath(asset(GRAPH_FILE)))
    glsl = _glsl_files(bake.shaders)
    attr("assets:glsl", T.AssetArray, Sdf.AssetPathArray([asset(rel) for rel, _ in glsl.values()]))
    shaders = {key: {"material": ms.material,
                     "glsl": {variant: glsl[(key, variant)][0] for variant in ms.glsl},
                     "parameters": {p: {"uniform": u, "type": t}
                                    for p, (u, t) in ms.parameters.items()}}
               for key, ms in bake.shaders.items()}
    attr("shaders", T.String, json.dumps(shaders))
    attr("channelLayouts", T.String, json.dumps(
        {block.material: _layout_to_json(block.layout) for block in bake.dfb.blocks}))
    attr("lightVariants", T.String, json.dumps(bake.light_variants))
    attr("stats", T.String, _dumps(bake.stats, tagged=True))
    spec.customData = {"lightspeed": {"inputHashes": dict(bake.input_hashes),
                                      "assetHashes": dict(asset_hashes)}}


def _spec_value(spec, name: str, default: Any = None) -> Any:
    attr = spec.attributes.get(_NS + name) if spec is not None else None
    return default if attr is None else attr.default


def _bake_specs(layer) -> dict[str, Any]:
    bakes = layer.GetPrimAtPath(BAKES)
    if bakes is None:
        return {}
    out = {}
    for spec in bakes.nameChildren.values():
        name = _spec_value(spec, "name")
        if isinstance(name, str):
            out[name] = spec
    return out


def _referenced_folders(layer) -> set[str]:
    return {_spec_value(s, "folder") for s in _bake_specs(layer).values()}


def _find_bake(layer, layer_path: str, name: str | None):
    specs = _bake_specs(layer)
    names = ", ".join(sorted(specs)) or "none"
    if name is None:
        if len(specs) != 1:
            raise LightspeedError(f"the layer holds {len(specs)} bakes ({names}); name one",
                                  where=layer_path)
        return next(iter(specs.values()))
    if name not in specs:
        raise LightspeedError(f"no bake named {name!r}; bakes: {names}", where=layer_path)
    return specs[name]


def _required(spec, layer_path: str, name: str) -> Any:
    value = _spec_value(spec, name)
    if value is None:
        raise LightspeedError(f"bake prim lacks {_NS}{name}; re-bake",
                              where=f"{layer_path}:{spec.path}")
    return value


def _info(spec, layer_path: str) -> BakeInfo:
    try:
        return _info_unchecked(spec, layer_path)
    except (TypeError, ValueError) as exc:  # a hand-edited layer
        raise LightspeedError(f"bake prim has invalid settings ({exc}); re-bake",
                              where=f"{layer_path}:{spec.path}") from None


def _info_unchecked(spec, layer_path: str) -> BakeInfo:
    resolution = _spec_value(spec, "settings:resolution")
    settings = BakeSettings(
        resolution=None if resolution is None else (int(resolution[0]), int(resolution[1])),
        samples=int(_required(spec, layer_path, "settings:samples")),
        seed=int(_required(spec, layer_path, "settings:seed")),
        light_samples=int(_required(spec, layer_path, "settings:lightSamples")),
        pixel_filter=PixelFilter(str(_required(spec, layer_path, "settings:pixelFilter")),
                                 float(_required(spec, layer_path, "settings:pixelFilterWidth"))),
        opacity_threshold=float(_required(spec, layer_path, "settings:opacityThreshold")),
        depth_of_field=bool(_required(spec, layer_path, "settings:depthOfField")),
        shading_rate=float(_required(spec, layer_path, "settings:shadingRate")),
        editable=tuple(str(g) for g in _required(spec, layer_path, "settings:editable")))
    width, height = _required(spec, layer_path, "resolution")
    return BakeInfo(name=_required(spec, layer_path, "name"),
                    camera_path=_required(spec, layer_path, "cameraPath"),
                    stage_path=_required(spec, layer_path, "stagePath"),
                    frame=float(_required(spec, layer_path, "frame")),
                    width=int(width), height=int(height), settings=settings,
                    folder=os.path.dirname(_asset_path(spec, layer_path, "assets:dfb")))


def _asset_path(spec, layer_path: str, attr_name: str) -> str:
    """An asset attribute resolved against the layer (what USD does for a
    sublayer's relative asset paths)."""
    rel = _required(spec, layer_path, attr_name).path
    return os.path.normpath(os.path.join(os.path.dirname(layer_path), rel))


def _input_hashes(spec) -> dict[str, str]:
    data = dict(spec.customData).get("lightspeed", {})
    return {str(k): str(v) for k, v in dict(data.get("inputHashes", {})).items()}


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------

class _AssetMissing(LightspeedError):
    """An asset file the layer references is gone (perhaps swept by a
    concurrent writer after we read the layer: `read_bake` retries once)."""


def list_bakes(layer_path: str) -> list[BakeInfo]:
    """Every bake in the layer (none when there is no layer), by name."""
    layer_path = os.path.abspath(layer_path)
    if not os.path.exists(layer_path):
        return []
    layer = _open_layer(layer_path)
    return [_info(spec, layer_path) for _name, spec in sorted(_bake_specs(layer).items())]


def read_bake(layer_path: str, name: str | None = None) -> ShotBake:
    """The bake ``name`` (None: the layer's only bake), assets verified
    against their recorded hashes.  Does not check freshness: see
    `open_fresh_bake`."""
    layer_path = os.path.abspath(layer_path)
    try:
        try:
            return _read(layer_path, name)
        except _AssetMissing:
            # A writer may have replaced the layer and swept the folder we
            # were reading between our two steps; the new layer is complete.
            return _read(layer_path, name)
    except (KeyError, TypeError, ValueError) as exc:  # a hand-edited layer
        raise LightspeedError(f"bake records in the layer are invalid ({exc!r}); re-bake",
                              where=layer_path) from None


def _read(layer_path: str, name: str | None) -> ShotBake:
    layer = _open_layer(layer_path)  # keep it alive: specs do not own their layer
    spec = _find_bake(layer, layer_path, name)
    version = _required(spec, layer_path, "formatVersion")
    if version != BAKE_FORMAT_VERSION:
        raise LightspeedError(f"bake format {version} is not this version's "
                              f"{BAKE_FORMAT_VERSION}; re-bake", where=f"{layer_path}:{spec.path}")
    info = _info(spec, layer_path)
    recorded = dict(dict(spec.customData).get("lightspeed", {}).get("assetHashes", {}))

    def asset(path: str) -> str:
        rel = os.path.relpath(path, info.folder).replace(os.sep, "/")
        if not os.path.isfile(path):
            raise _AssetMissing("bake asset file is missing (deleted or moved?); re-bake",
                                where=path)
        if rel not in recorded or _sha256_file(path) != recorded[rel]:
            raise LightspeedError("bake asset file is corrupt or was changed after the bake "
                                  "(its content hash differs); re-bake", where=path)
        return path

    def asset_attr(attr_name: str) -> str:
        return asset(_asset_path(spec, layer_path, attr_name))

    dfb = _read_dfb(asset_attr("assets:dfb"))
    ifb = _read_ifb(asset_attr("assets:ifb"))
    shadow = _read_shadow(asset_attr("assets:shadowGeometry"))
    graph_path = asset_attr("assets:graph")
    with open(graph_path, "rb") as f:
        graph = _loads(f.read().decode("utf-8"), graph_path, tagged=True)
    shaders = {}
    for key, entry in _loads(_required(spec, layer_path, "shaders"), layer_path).items():
        glsl = {}
        for variant, rel in entry["glsl"].items():
            with open(asset(os.path.join(info.folder, rel)), "rb") as f:
                glsl[variant] = f.read().decode("utf-8")
        parameters = {p: (v["uniform"], v["type"]) for p, v in entry["parameters"].items()}
        shaders[key] = MaterialShaders(entry["material"], glsl, parameters)
    origin = np.array(tuple(_required(spec, layer_path, "renderOrigin")), np.float64)
    return ShotBake(
        name=info.name, stage_path=info.stage_path, camera_path=info.camera_path,
        frame=info.frame, width=info.width, height=info.height, settings=info.settings,
        render_origin=origin, exposure_scale=float(_required(spec, layer_path, "exposureScale")),
        dfb=dfb, ifb=ifb, shadow_geometry=shadow, shaders=shaders,
        light_variants={k: list(v) for k, v in
                        _loads(_required(spec, layer_path, "lightVariants"), layer_path).items()},
        graph=graph, input_hashes=_input_hashes(spec),
        stats=_loads(_required(spec, layer_path, "stats"), layer_path, tagged=True))


def bake_status(layer_path: str, name: str | None, current_hashes: dict[str, str]) -> BakeStatus:
    """Compare the bake's recorded input hashes with ``current_hashes``
    (from `scene_input_hashes`).  Reads the layer only."""
    layer_path = os.path.abspath(layer_path)
    if not os.path.exists(layer_path):
        return BakeStatus(name, fresh=False, missing=True)
    layer = _open_layer(layer_path)
    specs = _bake_specs(layer)
    if name is None:
        if len(specs) > 1:
            raise LightspeedError(f"the layer holds {len(specs)} bakes "
                                  f"({', '.join(sorted(specs))}); name one", where=layer_path)
        name = next(iter(specs), None)
    if name not in specs:
        return BakeStatus(name, fresh=False, missing=True)
    recorded = _input_hashes(specs[name])
    changed = sorted(k for k in set(recorded) | set(current_hashes)
                     if recorded.get(k) != current_hashes.get(k))
    return BakeStatus(name, fresh=not changed, changed=changed)


def open_fresh_bake(layer_path: str, name: str | None,
                    current_hashes: dict[str, str]) -> ShotBake:
    """`read_bake`, but only when the bake matches ``current_hashes``: a
    missing or stale bake raises, naming the inputs that changed."""
    layer_path = os.path.abspath(layer_path)
    status = bake_status(layer_path, name, current_hashes)
    if status.missing:
        names = ", ".join(b.name for b in list_bakes(layer_path)) or "none"
        raise LightspeedError(f"no bake named {name!r} (bakes: {names}); bake the shot",
                              where=layer_path)
    if not status.fresh:
        shown = ", ".join(status.changed[:12])
        more = f" and {len(status.changed) - 12} more" if len(status.changed) > 12 else ""
        raise LightspeedError(f"bake {status.name!r} is stale: changed inputs: {shown}{more}; "
                              "re-bake", where=layer_path)
    return read_bake(layer_path, status.name)


# --------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------

@contextlib.contextmanager
def _write_lock(folder: str):
    """Serialize writers of one shot (the layer is read-modify-written and
    temp folders are swept); the lock dies with its process."""
    try:
        import fcntl
    except ImportError:  # no advisory locks: single writer assumed
        yield
        return
    path = os.path.join(folder, LOCK_FILE)
    try:
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
    except OSError as exc:
        raise LightspeedError(f"cannot write in the bake folder: {exc.strerror or exc}",
                              where=folder) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _sweep_temp_folders(folder: str) -> None:
    """Remove ``.tmp-*`` folders: under the lock, any there were left by a
    writer that was killed."""
    for entry in os.listdir(folder):
        if entry.startswith(TEMP_PREFIX):
            shutil.rmtree(os.path.join(folder, entry), ignore_errors=True)


def _remove_superseded(folder: str, stem: str, referenced: set[str]) -> None:
    """Remove this bake's older versioned folders (``<stem>.<token>``) that
    no bake in the new layer references."""
    pattern = re.compile(rf"{re.escape(stem)}\.[0-9a-f]{{{_TOKEN_CHARS}}}")
    for entry in os.listdir(folder):
        if pattern.fullmatch(entry) and entry not in referenced:
            shutil.rmtree(os.path.join(folder, entry), ignore_errors=True)


def _write_bytes(path: str, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: str, write: Callable[[str], None]) -> None:
    """``write(temp)`` beside ``path``, flushed to disk, then renamed onto
    it: readers see the old file or the new one, never a partial one."""
    directory = os.path.dirname(path)
    fd, temp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.",
                                suffix=os.path.splitext(path)[1], dir=directory)
    os.close(fd)
    try:
        os.chmod(temp, 0o666 & ~_umask())  # as a plain open() would create it
        write(temp)
        _fsync_file(temp)
        os.replace(temp, path)
        _fsync_dir(directory)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        raise


def _fsync_file(path: str) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


def _fsync_dir(path: str) -> None:
    with contextlib.suppress(OSError):  # not every platform can open a folder
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _sha256_file(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
