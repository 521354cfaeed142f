"""The bake on disk: a USD layer beside the shot and the assets it references.

docs/architecture.md section 3.5.  Beside ``/dir/shot.usda`` a bake writes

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
folder and temporary layer file are never referenced, so readers ignore
them, and the next write sweeps them (`atomic_files`).  A full disk is one
error naming the file ("no space left on device").  Writers of one shot
serialize on a lock file; several bakes (cameras, settings, frames) share
one layer and folder and writing one never touches the others, except that
a layer keeps the `MAX_BAKES` most recently written: writing one more
removes the oldest, with its folder.

Nothing a layer says is trusted unchecked.  The bake prim's own values -
settings, camera, frame, render origin, exposure scale, tables, input and
asset hashes - are covered by ``lightspeed.recordHash``; every asset file by
its content hash; every asset path must resolve inside the bake's own
folder.  A reader opens a bake with one read of the layer (`load_fresh_bake`):
the record it checks fresh is the record whose assets it reads and verifies,
so a bake re-written by another process meanwhile is either read whole or
reported, and any failed check makes the bake stale (re-baked), never used.
"""
from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lightspeed.specialize.channel_layout import Channel, ChannelLayout
from lightspeed.specialize.diagnostics import LightspeedError
from lightspeed.specialize.ir import TYPES_BY_NAME

from .atomic_files import atomic_write, current_umask, disk_full, fsync_dir, fsync_file, \
    write_bytes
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
# Bakes one layer keeps: writing one more removes the least recently written.
MAX_BAKES = 8
# How often a reader re-reads a layer that was re-written while it read.
READ_ATTEMPTS = 4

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
    """Whether a bake matches the current inputs (docs/architecture.md section 3.5: a
    stale bake is detected, never silently used).  ``changed`` lists the
    input names whose hash differs, was added or was removed; ``problem``
    says why a bake whose inputs match cannot be used (corrupt or edited
    files, a record changed by hand, an asset outside its folder, a re-write
    by another process under way) - such a bake is stale too."""

    name: str | None
    fresh: bool
    changed: list[str] = field(default_factory=list)
    missing: bool = False
    problem: str = ""

    def reason(self) -> str:
        """Why the bake is not fresh, in words."""
        if self.missing:
            return "missing"
        if self.problem:
            return self.problem
        return "stale: changed inputs: " + ", ".join(self.changed)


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
        os.chmod(temp, 0o777 & ~current_umask())
        files = _write_assets(bake, temp, fail_after)
        for rel in files:  # on disk before the rename makes the folder count
            fsync_file(os.path.join(temp, rel))
        asset_hashes = {rel: _sha256_file(os.path.join(temp, rel)) for rel in files}
        token = hashlib.sha256("".join(f"{rel}\0{h}\n" for rel, h in sorted(asset_hashes.items()))
                               .encode()).hexdigest()[:_TOKEN_CHARS]
        final_name = f"{stem}.{token}"
        final = os.path.join(folder, final_name)
        if os.path.isdir(final) and _folder_matches(final, asset_hashes):
            # The same content is already there, complete: only finished
            # folders ever get a versioned name.
            shutil.rmtree(temp)
        else:
            if os.path.isdir(final):
                # Damaged since it was written (why it is baked again): moved
                # aside under the lock, then removed.
                damaged = tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}damaged-", dir=folder)
                os.rename(final, damaged)
                shutil.rmtree(damaged, ignore_errors=True)
            os.rename(temp, final)
            created_final = True
            fsync_dir(folder)
        temp = None
        _checkpoint("folder", fail_after)
        _author_bake(layer, bake, layer_path, final_name, files, asset_hashes)
        # USD writes the text; Python writes the file, so a full disk is
        # one named error, not USD's diagnostics on stderr.
        text = layer.ExportToString().encode("utf-8")
        atomic_write(layer_path, lambda path: write_bytes(path, text), what="the bake layer")
        committed = True
        _checkpoint("layer", fail_after)
        _remove_unreferenced(folder, _referenced_folders(layer))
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
            reason = "no space left on device" if exc.errno in (errno.ENOSPC, errno.EDQUOT) \
                else exc.strerror or str(exc)
            raise LightspeedError(f"cannot write the bake: {reason}", where=where) from None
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
        write_bytes(path, source.encode("utf-8"))
        glsl.append(rel)
    _checkpoint("glsl", fail_after)
    write_bytes(os.path.join(folder, GRAPH_FILE), _dumps(bake.graph, tagged=True).encode())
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
        reason = "no space left on device" if disk_full(os.path.dirname(path)) else str(exc)
        raise LightspeedError(f"cannot write the bake asset: {reason}", where=path) from None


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
    _prune(bakes, MAX_BAKES - 1)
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
    # Relative to the layer, like the assets: a moved shot keeps its bake.
    attr("stagePath", T.String, _relative_to(bake.stage_path, os.path.dirname(layer_path)))
    attr("writtenAt", T.Double, time.time())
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
    hashes = {"inputHashes": dict(bake.input_hashes), "assetHashes": dict(asset_hashes)}
    spec.customData = {"lightspeed": hashes}
    spec.customData = {"lightspeed": {**hashes, "recordHash": _record_hash(spec)}}


def _prune(bakes, keep: int) -> None:
    """Leave at most ``keep`` bakes under ``bakes``: the most recently
    written (their folders go once the new layer is in place)."""
    specs = sorted(bakes.nameChildren.values(),
                   key=lambda spec: float(_spec_value(spec, "writtenAt", 0.0) or 0.0))
    for spec in specs[:max(0, len(specs) - keep)]:
        del bakes.nameChildren[spec.name]


def _relative_to(path: str, directory: str) -> str:
    if not path or not os.path.isabs(path):
        return path
    return os.path.relpath(path, directory).replace(os.sep, "/")


def _record_hash(spec) -> str:
    """SHA-256 of every value the bake prim holds - its attributes, the
    camera relationship, the input and asset hashes - in a canonical
    encoding: a layer edited by hand (an exposure scale, a render origin,
    a setting, an asset path) no longer matches it."""
    attributes = [[name, str(a.typeName), _canonical(a.default)]
                  for name, a in sorted(spec.attributes.items())]
    relationships = [[name, [str(p) for p in r.targetPathList.explicitItems]]
                     for name, r in sorted(spec.relationships.items())]
    data = dict(dict(spec.customData).get("lightspeed", {}))
    hashes = {key: sorted((str(k), str(v)) for k, v in dict(data.get(key, {})).items())
              for key in ("inputHashes", "assetHashes")}
    record = json.dumps([spec.name, attributes, relationships, hashes], separators=(",", ":"))
    return hashlib.sha256(record.encode("utf-8")).hexdigest()


def _canonical(value: Any) -> Any:
    """A USD value as JSON that round-trips it exactly (floats by hex)."""
    from pxr import Sdf

    if isinstance(value, Sdf.AssetPath):
        return ["asset", value.path]
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return ["float", value.hex()]
    try:
        return [_canonical(v) for v in value]  # Gf vectors, Vt arrays
    except TypeError:
        return ["repr", repr(value)]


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
        raise _Unusable(f"bake prim has invalid settings ({exc}); re-bake",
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
    stage = str(_required(spec, layer_path, "stagePath"))
    folder = str(_required(spec, layer_path, "folder"))
    if folder in ("", ".", "..") or os.path.basename(folder) != folder or "\\" in folder:
        raise ValueError(f"the bake folder {folder!r} is not a folder of {layer_path}'s own")
    return BakeInfo(name=_required(spec, layer_path, "name"),
                    camera_path=_required(spec, layer_path, "cameraPath"),
                    stage_path=os.path.normpath(os.path.join(os.path.dirname(layer_path), stage)),
                    frame=float(_required(spec, layer_path, "frame")),
                    width=int(width), height=int(height), settings=settings,
                    folder=os.path.join(bake_folder_path(layer_path), folder))


def _asset_path(spec, layer_path: str, attr_name: str) -> str:
    """An asset attribute resolved against the layer (what USD does for a
    sublayer's relative asset paths)."""
    rel = _required(spec, layer_path, attr_name).path
    return os.path.normpath(os.path.join(os.path.dirname(layer_path), rel))


def _inside(path: str, folder: str, layer_path: str, spec) -> str:
    """``path`` when it resolves (links followed) inside ``folder``: a layer
    never makes a reader open a file outside its own bake's folder."""
    real, root = os.path.realpath(path), os.path.realpath(folder)
    if os.path.commonpath([real, root]) != root or real == root:
        raise _Unusable(f"the bake names the asset {path}, outside its bake folder {folder}; "
                        "refused (re-bake)", where=f"{layer_path}:{spec.path}")
    return path


def _input_hashes(spec) -> dict[str, str]:
    data = dict(spec.customData).get("lightspeed", {})
    return {str(k): str(v) for k, v in dict(data.get("inputHashes", {})).items()}


def _recorded(spec, key: str) -> Any:
    return dict(dict(spec.customData).get("lightspeed", {})).get(key)


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------

class _Unusable(LightspeedError):
    """The stored bake cannot be used as it is - a corrupt or changed asset,
    a record edited by hand, an asset outside its folder: it is stale."""


class _AssetMissing(_Unusable):
    """An asset file the layer references is gone (perhaps swept by a
    concurrent writer after we read the layer: readers read the layer again)."""


def list_bakes(layer_path: str) -> list[BakeInfo]:
    """Every bake in the layer (none when there is no layer), by name."""
    layer_path = os.path.abspath(layer_path)
    if not os.path.exists(layer_path):
        return []
    layer = _open_layer(layer_path)
    return [_info(spec, layer_path) for _name, spec in sorted(_bake_specs(layer).items())]


def read_bake(layer_path: str, name: str | None = None) -> ShotBake:
    """The bake ``name`` (None: the layer's only bake), its record and
    assets verified.  Does not check freshness: see `load_fresh_bake`."""
    layer_path = os.path.abspath(layer_path)
    for attempt in range(READ_ATTEMPTS):
        layer = _open_layer(layer_path)  # keep it alive: specs do not own their layer
        spec = _find_bake(layer, layer_path, name)
        try:
            return _read_spec(spec, layer_path)
        except _AssetMissing:
            if attempt == READ_ATTEMPTS - 1 or not _rewritten(layer_path, spec, name):
                raise
    raise AssertionError("unreachable")


def bake_status(layer_path: str, name: str | None, current_hashes: dict[str, str], *,
                verify_assets: bool = True) -> BakeStatus:
    """Whether the bake ``name`` can be used for ``current_hashes`` (from
    `scene_input_hashes`): its record intact, its inputs unchanged and - with
    ``verify_assets`` - every asset file there with its recorded content."""
    layer_path = os.path.abspath(layer_path)
    if not os.path.exists(layer_path):
        return BakeStatus(name, fresh=False, missing=True)
    layer = _open_layer(layer_path)
    spec, name = _named_spec(layer, layer_path, name)
    if spec is None:
        return BakeStatus(name, fresh=False, missing=True)
    status = _record_status(spec, layer_path, name, current_hashes)
    if status.fresh and verify_assets:
        try:
            info = _info(spec, layer_path)
            for path in _asset_files(spec, layer_path, info):
                _verified(path, spec, info)
        except _Unusable as exc:
            return BakeStatus(name, fresh=False, problem=str(exc))
    return status


def load_fresh_bake(layer_path: str, name: str | None, current_hashes: dict[str, str]
                    ) -> tuple[ShotBake | None, BakeStatus]:
    """The bake ``name``, when it is fresh for ``current_hashes``, with the
    status that says so; else (None, why not).

    One read of the layer decides: the record checked fresh is the one whose
    assets are read, each verified against that record's hash, so a bake
    another process re-writes meanwhile is never mixed with the old one.
    When its files vanish mid-read (the writer swept the old folder) the
    layer is read again - up to `READ_ATTEMPTS` times - and the new record
    is judged afresh: the answer is the bake for these inputs, or a status
    naming why there is none (stale, corrupt, being re-written)."""
    layer_path = os.path.abspath(layer_path)
    last = ""
    for _attempt in range(READ_ATTEMPTS):
        if not os.path.exists(layer_path):
            return None, BakeStatus(name, fresh=False, missing=True)
        layer = _open_layer(layer_path)
        spec, found = _named_spec(layer, layer_path, name)
        if spec is None:
            return None, BakeStatus(found, fresh=False, missing=True)
        status = _record_status(spec, layer_path, found, current_hashes)
        if not status.fresh:
            return None, status
        try:
            bake = _read_spec(spec, layer_path)
        except _AssetMissing as exc:
            last = str(exc)
            if not _rewritten(layer_path, spec, found):
                return None, BakeStatus(found, fresh=False, problem=last)
            continue
        except _Unusable as exc:
            return None, BakeStatus(found, fresh=False, problem=str(exc))
        return bake, status
    return None, BakeStatus(name, fresh=False,
                            problem=f"the bake is being re-written by another process ({last})")


def open_fresh_bake(layer_path: str, name: str | None,
                    current_hashes: dict[str, str]) -> ShotBake:
    """`load_fresh_bake`, raising when there is no fresh bake: a missing,
    stale or unusable bake is an error naming why."""
    layer_path = os.path.abspath(layer_path)
    bake, status = load_fresh_bake(layer_path, name, current_hashes)
    if bake is not None:
        return bake
    if status.missing:
        names = ", ".join(b.name for b in list_bakes(layer_path)) or "none"
        raise LightspeedError(f"no bake named {name!r} (bakes: {names}); bake the shot",
                              where=layer_path)
    if status.problem:
        raise LightspeedError(f"bake {status.name!r} cannot be used: {status.problem}",
                              where=layer_path)
    shown = ", ".join(status.changed[:12])
    more = f" and {len(status.changed) - 12} more" if len(status.changed) > 12 else ""
    raise LightspeedError(f"bake {status.name!r} is stale: changed inputs: {shown}{more}; "
                          "re-bake", where=layer_path)


def _named_spec(layer, layer_path: str, name: str | None):
    """(spec or None, name): ``name`` None picks the layer's only bake."""
    specs = _bake_specs(layer)
    if name is None:
        if len(specs) > 1:
            raise LightspeedError(f"the layer holds {len(specs)} bakes "
                                  f"({', '.join(sorted(specs))}); name one", where=layer_path)
        name = next(iter(specs), None)
    return specs.get(name), name


def _record_status(spec, layer_path: str, name: str, current: dict[str, str]) -> BakeStatus:
    """The bake's status from its record alone: intact, of this format,
    made from ``current`` inputs."""
    recorded = _input_hashes(spec)
    if _spec_value(spec, "formatVersion") == BAKE_FORMAT_VERSION and \
            _recorded(spec, "recordHash") != _record_hash(spec):
        return BakeStatus(name, fresh=False, problem=(
            f"{layer_path}:{spec.path}: the bake's record was changed after the bake (its "
            "values no longer match their hash); re-bake"))
    changed = sorted(k for k in set(recorded) | set(current) if recorded.get(k) != current.get(k))
    return BakeStatus(name, fresh=not changed, changed=changed)


def _rewritten(layer_path: str, spec, name: str | None) -> bool:
    """Whether the layer on disk now holds another record for ``name``
    than ``spec`` (a writer replaced it while we read)."""
    try:
        layer = _open_layer(layer_path)  # alive while its spec is read
        now, _ = _named_spec(layer, layer_path, name)
        return now is not None and _recorded(now, "recordHash") != _recorded(spec, "recordHash")
    except LightspeedError:
        return False


def _asset_files(spec, layer_path: str, info: BakeInfo) -> list[str]:
    """Every asset file the bake's record names, each inside its folder."""
    files = [_asset_path(spec, layer_path, a) for a in
             ("assets:dfb", "assets:ifb", "assets:shadowGeometry", "assets:graph")]
    for entry in _shader_entries(spec, layer_path).values():
        files += [os.path.join(info.folder, rel) for rel in entry["glsl"].values()]
    return [_inside(path, info.folder, layer_path, spec) for path in files]


def _shader_entries(spec, layer_path: str) -> dict:
    try:
        entries = _loads(_required(spec, layer_path, "shaders"), layer_path)
        for entry in entries.values():
            entry["material"], dict(entry["glsl"]), dict(entry["parameters"])
        return entries
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise _Unusable(f"bake records in the layer are invalid ({exc!r}); re-bake",
                        where=layer_path) from None


def _verified(path: str, spec, info: BakeInfo) -> str:
    """``path`` after checking its content against the record's hash."""
    recorded = dict(_recorded(spec, "assetHashes") or {})
    rel = os.path.relpath(path, info.folder).replace(os.sep, "/")
    try:
        digest = _sha256_file(path)
    except FileNotFoundError:
        raise _AssetMissing("bake asset file is missing (deleted or moved?); re-bake",
                            where=path) from None
    except OSError as exc:
        raise _Unusable(f"bake asset file cannot be read ({exc.strerror or exc}); re-bake",
                        where=path) from None
    if recorded.get(rel) != digest:
        raise _Unusable("bake asset file is corrupt or was changed after the bake (its content "
                        "hash differs); re-bake", where=path)
    return path


def _read_spec(spec, layer_path: str) -> ShotBake:
    """The bake one layer record describes, every asset verified."""
    if _recorded(spec, "recordHash") != _record_hash(spec):
        raise _Unusable("the bake's record in the layer was changed after the bake; re-bake",
                        where=f"{layer_path}:{spec.path}")
    version = _required(spec, layer_path, "formatVersion")
    if version != BAKE_FORMAT_VERSION:
        raise LightspeedError(f"bake format {version} is not this version's "
                              f"{BAKE_FORMAT_VERSION}; re-bake", where=f"{layer_path}:{spec.path}")
    info = _info(spec, layer_path)

    def asset(path: str) -> str:
        return _verified(_inside(path, info.folder, layer_path, spec), spec, info)

    def asset_attr(attr_name: str) -> str:
        return asset(_asset_path(spec, layer_path, attr_name))

    try:
        dfb = _read_dfb(asset_attr("assets:dfb"))
        ifb = _read_ifb(asset_attr("assets:ifb"))
        shadow = _read_shadow(asset_attr("assets:shadowGeometry"))
        graph_path = asset_attr("assets:graph")
        graph = _loads(_read_text(graph_path), graph_path, tagged=True)
        shaders = {}
        for key, entry in _shader_entries(spec, layer_path).items():
            glsl = {variant: _read_text(asset(os.path.join(info.folder, rel)))
                    for variant, rel in entry["glsl"].items()}
            parameters = {p: (v["uniform"], v["type"]) for p, v in entry["parameters"].items()}
            shaders[key] = MaterialShaders(entry["material"], glsl, parameters)
        origin = np.array(tuple(_required(spec, layer_path, "renderOrigin")), np.float64)
        return ShotBake(
            name=info.name, stage_path=info.stage_path, camera_path=info.camera_path,
            frame=info.frame, width=info.width, height=info.height, settings=info.settings,
            render_origin=origin,
            exposure_scale=float(_required(spec, layer_path, "exposureScale")),
            dfb=dfb, ifb=ifb, shadow_geometry=shadow, shaders=shaders,
            light_variants={k: list(v) for k, v in
                            _loads(_required(spec, layer_path, "lightVariants"),
                                   layer_path).items()},
            graph=graph, input_hashes=_input_hashes(spec),
            stats=_loads(_required(spec, layer_path, "stats"), layer_path, tagged=True))
    except _Unusable:
        raise
    except LightspeedError as exc:  # a decoding failure of a verified file, a bad record
        if exc.where and exc.where.startswith(info.folder) and not os.path.exists(exc.where):
            # Verified, then swept by a writer before the decoder opened it.
            raise _AssetMissing("bake asset file is missing (deleted or moved?); re-bake",
                                where=exc.where) from None
        raise _Unusable(exc.message, where=exc.where) from None
    except (KeyError, TypeError, ValueError) as exc:  # a hand-edited record
        raise _Unusable(f"bake records in the layer are invalid ({exc!r}); re-bake",
                        where=layer_path) from None


def _read_text(path: str) -> str:
    try:
        with open(path, "rb") as f:
            return f.read().decode("utf-8")
    except FileNotFoundError:
        raise _AssetMissing("bake asset file is missing (deleted or moved?); re-bake",
                            where=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise _Unusable(f"bake asset file cannot be read ({exc}); re-bake", where=path) from None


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


def _folder_matches(folder: str, asset_hashes: dict[str, str]) -> bool:
    """Whether ``folder`` holds exactly these files with these contents."""
    try:
        return all(_sha256_file(os.path.join(folder, rel)) == digest
                   for rel, digest in asset_hashes.items())
    except OSError:
        return False


def _remove_unreferenced(folder: str, referenced: set[str]) -> None:
    """Remove the versioned bake folders (``<stem>.<token>``) no bake in
    the new layer references: superseded versions and pruned bakes."""
    pattern = re.compile(rf".+\.[0-9a-f]{{{_TOKEN_CHARS}}}")
    for entry in os.listdir(folder):
        path = os.path.join(folder, entry)
        if pattern.fullmatch(entry) and entry not in referenced and os.path.isdir(path) \
                and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)


def _sha256_file(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
