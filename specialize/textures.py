"""Texture loading and filtered lookup for `UsdUVTexture` (docs/architecture.md section 4).

Semantics follow the `UsdUVTexture` definition in usd-core's
`usdShaders/resources/shaders/shaderDefs.usda`:

* Channel expansion: every texture is held as RGBA float32.  One channel
  gives rgb = (c, c, c), a = 1; two channels rgb = (c0, c0, c0), a = c1;
  three channels a = 1; four are kept as they are.
* Values: 8-bit integers / 255, 16-bit integers / 65535, floating-point (EXR)
  as stored.  NaN texels become 0 and infinities +-1e30 at load, so that a
  filter weight of zero never turns into NaN.
* `sourceColorSpace`: "sRGB" decodes the IEC 61966-2-1 transfer curve on the
  colour channels (never alpha); "raw" leaves values alone; "auto" means
  sRGB exactly when the source is 8-bit integer with 3 or 4 channels (RGB or
  RGBA PNG/JPEG/palette images).  Grey and grey+alpha 8-bit images, 16-bit
  images and floating-point images stay raw under "auto".  PNG gAMA/sRGB/iCCP
  chunks are ignored.  Decoding happens before mip-mapping, so filtering is
  done in linear space as on a GPU sRGB texture.

Coordinates (USD convention): st = (0, 0) is the bottom-left corner of the
image, s grows to the right and t grows up; image row 0 is the top row.
Texel centres sit at half-integers: texel (i, j) of a W x H level is centred
at s = (i + 0.5) / W, t = 1 - (j + 0.5) / H.

Wrap modes (`inputs:wrapS`, `inputs:wrapT`): "black" is clamp-to-border with a
transparent black border (0, 0, 0, 0), so filter taps outside the image read
zero and a lookup further outside than its footprint returns exactly zero;
"clamp" repeats the edge texels; "repeat" tiles; "mirror" is mirrored repeat;
"useMetadata" takes the mode from the file (EXR "wrapmodes" header) and falls
back to "black" when the file has no opinion, as Storm does.

Non-finite inputs: NaN or infinite st are treated as 0; NaN derivatives as 0
and infinite ones as a huge footprint (the texture's mean).  The result is
never NaN for a finite texture.

Memory policy (what a texture costs, whatever its size):

* Guard: a file whose header promises more than `MAX_TEXTURE_PIXELS` pixels
  is refused before anything is decoded, with an `InputError` naming the file
  and its size (Pillow's own decompression-bomb check, which would refuse or
  warn at a lower size, is replaced by this one).
* Decode once: the file is decoded once, into its stored form (8/16-bit
  integers or half/float planes, as the decoder hands them out), and turned
  into linear RGBA float32 band by band (`_BAND_TEXELS` texels at a time)
  while the mip chain is built from it.  No float32 copy of the full image
  exists unless level 0 is kept.
* Resident levels: a texture keeps the levels from the first one with at most
  `MAX_RESIDENT_TEXELS` texels down to 1 x 1.  Finer levels are computed on
  the way and dropped, so a texture holds at most
  16 bytes x 4/3 x MAX_RESIDENT_TEXELS (about 358 MB for 4096 x 4096) and
  loading it peaks at that, plus the decoder's stored copy (Pillow: up to 4
  bytes a pixel; EXR: its half/float planes), plus a few bands (under 100 MB).
  A lookup whose footprint wants finer detail reads the finest kept level;
  the shading context warns once per texture when that happened.
* `TextureCache` bounds the sum over textures (least recently used evicted).
"""

from __future__ import annotations

import functools
import os
import struct
import threading
import zlib
from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import Callable, Iterator

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError

__all__ = [
    "MAX_RESIDENT_TEXELS",
    "MAX_TEXTURE_PIXELS",
    "WRAP_MODES",
    "Texture",
    "TextureCache",
    "TextureInfo",
    "expand_channels",
    "held_size",
    "linear_to_srgb",
    "load_texture",
    "probe_texture",
    "sample_texture",
    "srgb_to_linear",
    "warn_if_reduced",
]

WRAP_MODES = ("black", "clamp", "repeat", "mirror", "useMetadata")
COLOR_SPACES = ("auto", "raw", "sRGB")

# Decompression-bomb guard: images with more pixels are refused unread.  2^29
# admits a 32768 x 16384 lat-long map or a 16384 x 16384 texture (a 16k RGB
# PNG decodes into about 1 GB of Pillow memory).
MAX_TEXTURE_PIXELS = 1 << 29
# Finest mip level a texture keeps, in texels (4096 x 4096).
MAX_RESIDENT_TEXELS = 1 << 24
# Level-0 texels converted to float32 RGBA per step while building the chain
# (16 MiB a band): bounds the transient memory of a load, whatever the image.
_BAND_TEXELS = 1 << 20

# OpenEXR's "wrapmodes" attribute vocabulary (the one OpenImageIO writes).
_EXR_WRAP_TOKENS = {
    "black": "black",
    "clamp": "clamp",
    "periodic": "repeat",
    "repeat": "repeat",
    "mirror": "mirror",
}

# Points processed per internal batch of `sample_texture`: bounds the
# temporaries to a few tens of MB whatever n is.
_CHUNK = 1 << 16


# ---------------------------------------------------------------------------
# sRGB transfer curve


def srgb_to_linear(x: np.ndarray | float) -> np.ndarray:
    """Decode the exact IEC 61966-2-1 sRGB transfer curve (encoded -> linear).

    The linear segment (x <= 0.04045) also covers negative inputs; values
    above 1 follow the power segment.
    """
    x = np.asarray(x)
    dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
    x = x.astype(np.float64, copy=False)
    powered = ((np.maximum(x, 0.04045) + 0.055) / 1.055) ** 2.4
    return np.where(x <= 0.04045, x / 12.92, powered).astype(dtype, copy=False)


def linear_to_srgb(x: np.ndarray | float) -> np.ndarray:
    """Encode with the exact IEC 61966-2-1 sRGB transfer curve (linear -> encoded)."""
    x = np.asarray(x)
    dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
    x = x.astype(np.float64, copy=False)
    powered = 1.055 * np.maximum(x, 0.0031308) ** (1.0 / 2.4) - 0.055
    return np.where(x <= 0.0031308, x * 12.92, powered).astype(dtype, copy=False)


# ---------------------------------------------------------------------------
# Texture


def expand_channels(image: np.ndarray) -> np.ndarray:
    """Apply the UsdUVTexture channel-expansion rule: (h, w[, c]) -> (h, w, 4)."""
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3 or not 1 <= img.shape[2] <= 4:
        raise ValueError(f"expected an (h, w, 1..4) image, got shape {img.shape}")
    h, w, c = img.shape
    out = np.empty((h, w, 4), np.float32)
    if c <= 2:
        out[:, :, :3] = img[:, :, :1]
    else:
        out[:, :, :3] = img[:, :, :3]
    out[:, :, 3] = img[:, :, c - 1] if c in (2, 4) else 1.0
    return out


def _downsample_axis(
    img: np.ndarray, axis: int, *, n: int | None = None, start: int = 0,
    stop: int | None = None, offset: int = 0
) -> np.ndarray:
    """Halve one axis with an area-weighted box filter (size n -> max(1, n // 2)).

    Even sizes average texel pairs.  Odd sizes give each output texel an
    interval of n / (n // 2) input texels (between 2 and 3), weighting the
    input texels by their overlap with it: every input texel contributes its
    full area once, so each level has exactly the mean of the level above.

    By default the whole axis is reduced.  For streaming, `img` may hold only
    input indices ``offset ..`` of an axis `n` long, and only outputs
    ``start .. stop`` are computed (their inputs must all be in `img`); the
    arithmetic per output is the same, so bands give bitwise the same level.
    """
    n = img.shape[axis] if n is None else int(n)
    if n == 1:
        return img
    m = n // 2
    stop = m if stop is None else stop
    if n % 2 == 0:
        even = [slice(None)] * img.ndim
        odd = [slice(None)] * img.ndim
        even[axis] = slice(2 * start - offset, 2 * stop - offset, 2)
        odd[axis] = slice(2 * start - offset + 1, 2 * stop - offset, 2)
        return (img[tuple(even)] + img[tuple(odd)]) / np.float32(2.0)
    scale = n / m
    lo = np.arange(start, stop) * scale
    hi = lo + scale
    out = None
    for k in range(4):  # an interval shorter than 3 texels touches at most 4
        j = np.floor(lo).astype(np.int64) + k
        weight = np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None) / scale
        shape = [1] * img.ndim
        shape[axis] = stop - start
        weight = weight.reshape(shape).astype(np.float32)
        term = np.take(img, np.minimum(j, n - 1) - offset, axis=axis) * weight
        out = term if out is None else out + term
    return out


def _chain_sizes(height: int, width: int) -> list[tuple[int, int]]:
    """(height, width) of every mip level, level 0 first, down to 1 x 1."""
    sizes = [(int(height), int(width))]
    while sizes[-1] != (1, 1):
        h, w = sizes[-1]
        sizes.append((max(1, h // 2), max(1, w // 2)))
    return sizes


def _first_held_level(sizes: list[tuple[int, int]], max_texels: int | None) -> int:
    budget = MAX_RESIDENT_TEXELS if max_texels is None else int(max_texels)
    if budget < 1:
        raise ValueError("max_texels must be >= 1")
    return next(i for i, (h, w) in enumerate(sizes) if h * w <= budget)


def held_size(width: int, height: int, max_texels: int | None = None) -> tuple[int, int]:
    """(width, height) of the finest level a `width` x `height` texture keeps
    under a budget of `max_texels` texels (default `MAX_RESIDENT_TEXELS`)."""
    sizes = _chain_sizes(height, width)
    h, w = sizes[_first_held_level(sizes, max_texels)]
    return w, h


def _halved_rows(bands: Iterator[np.ndarray], n: int) -> Iterator[np.ndarray]:
    """The next mip level of a level arriving as bands of rows, top to bottom.

    `n` is the level's height.  Rows are buffered only until every output row
    that reads them is out, so a level is never held whole.  Rows are reduced
    first, then columns: the order `Texture` always uses.
    """
    if n == 1:
        for band in bands:
            yield _downsample_axis(band, 1)
        return
    m = n // 2
    out_rows = np.arange(m)
    if n % 2 == 0:
        first, last = 2 * out_rows, 2 * out_rows + 1
    else:
        first = np.floor(out_rows * (n / m)).astype(np.int64)
        last = np.minimum(first + 3, n - 1)  # the taps `_downsample_axis` reads
    buffered, buffer_start, done = None, 0, 0
    for band in bands:
        buffered = band if buffered is None else np.concatenate([buffered, band])
        ready = int(np.searchsorted(last, buffer_start + buffered.shape[0]))
        if ready <= done:
            continue
        rows = _downsample_axis(buffered, 0, n=n, start=done, stop=ready, offset=buffer_start)
        yield _downsample_axis(rows, 1)
        done = ready
        if done == m:
            return
        keep = int(first[done])
        buffered = buffered[keep - buffer_start :]
        buffer_start = keep


def _row_bands(rows: Callable[[int, int], np.ndarray], height: int, width: int
               ) -> Iterator[np.ndarray]:
    """Level 0 as bands of about `_BAND_TEXELS` texels (an even row count)."""
    step = max(2, (_BAND_TEXELS // max(width, 1)) & ~1)
    for y0 in range(0, height, step):
        yield rows(y0, min(height, y0 + step))


def _check_image_shape(image: np.ndarray) -> None:
    if image.ndim not in (2, 3) or (image.ndim == 3 and not 1 <= image.shape[2] <= 4):
        raise ValueError(f"expected an (h, w, 1..4) image, got shape {image.shape}")


def _finite_rgba(image: np.ndarray) -> np.ndarray:
    """Channel-expanded float32 RGBA with NaN -> 0 and infinities -> +-1e30."""
    return np.nan_to_num(expand_channels(image), nan=0.0, posinf=1e30, neginf=-1e30)


class Texture:
    """A mip-mapped RGBA float32 image, ready for filtered lookup.

    Mip-mapping: level 0 is the full-resolution image; each further level
    halves both sizes (rounding down, never below 1) with an area-weighted box
    filter until the image is 1 x 1, so level k holds the image pre-averaged
    over footprints about 2^k texels wide.  A lookup whose footprint covers F
    texels reads level log2(F) instead of averaging F^2 texels; blending two
    adjacent levels (trilinear filtering) hides the switch between them.

    Residency: only levels ``base_level ..`` are held, the first of them being
    the finest with at most `max_texels` texels (`MAX_RESIDENT_TEXELS` by
    default); ``levels[0]`` is that level.  `width` and `height` stay the
    image's own size, so footprints are measured in level-0 texels whatever
    is held, and a lookup that wants a finer level than ``base_level`` reads
    ``base_level`` (`finest_level_wanted` records the finest level asked for,
    so the caller can say so).

    `levels` are views into one flat texel array, which lets a single gather
    read texels of different levels for different points.
    """

    def __init__(
        self,
        image: np.ndarray,
        *,
        path: str = "",
        source_channels: int | None = None,
        source_bit_depth: int = 32,
        wrap_metadata: tuple[str | None, str | None] = (None, None),
        max_texels: int | None = None,
    ):
        """`image` is (h, w) or (h, w, c) with c in 1..4, already in the value
        range and colour space to be sampled; it is channel-expanded here."""
        raw = np.asarray(image)
        _check_image_shape(raw)
        channels = 1 if raw.ndim == 2 else raw.shape[-1]
        self._build(
            raw.shape[0], raw.shape[1], lambda y0, y1: _finite_rgba(raw[y0:y1]),
            path=path,
            source_channels=source_channels if source_channels is not None else channels,
            source_bit_depth=source_bit_depth, wrap_metadata=wrap_metadata,
            max_texels=max_texels,
        )

    @classmethod
    def from_rows(
        cls,
        height: int,
        width: int,
        rows: Callable[[int, int], np.ndarray],
        *,
        path: str = "",
        source_channels: int = 4,
        source_bit_depth: int = 32,
        wrap_metadata: tuple[str | None, str | None] = (None, None),
        max_texels: int | None = None,
    ) -> "Texture":
        """A texture whose level 0 is handed out in bands: ``rows(y0, y1)``
        returns rows y0..y1 as finite float32 RGBA (y1 - y0, width, 4).  Each
        row is asked for once, top to bottom."""
        texture = cls.__new__(cls)
        texture._build(height, width, rows, path=path, source_channels=source_channels,
                       source_bit_depth=source_bit_depth, wrap_metadata=wrap_metadata,
                       max_texels=max_texels)
        return texture

    def _build(self, height, width, rows, *, path, source_channels, source_bit_depth,
               wrap_metadata, max_texels) -> None:
        if height == 0 or width == 0:
            raise InputError("the image is empty", where=path or None)
        self.path = path
        self.texel_budget = MAX_RESIDENT_TEXELS if max_texels is None else int(max_texels)
        self.source_channels = int(source_channels)
        self.source_bit_depth = int(source_bit_depth)
        self.wrap_metadata = wrap_metadata
        sizes = _chain_sizes(height, width)
        self.base_level = _first_held_level(sizes, self.texel_budget)
        self.finest_level_wanted = len(sizes)
        kept = sizes[self.base_level :]
        counts = [h * w for h, w in kept]
        self._flat = np.empty((sum(counts), 4), np.float32)
        offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.levels: list[np.ndarray] = [
            self._flat[off : off + count].reshape(h, w, 4)
            for off, count, (h, w) in zip(offsets, counts, kept)
        ]
        # The finest kept level arrives band by band through the finer,
        # transient ones; the coarser levels are reduced from it in place.
        stream = _row_bands(rows, height, width)
        for h, _w in sizes[: self.base_level]:
            stream = _halved_rows(stream, h)
        y = 0
        for band in stream:
            self.levels[0][y : y + band.shape[0]] = band
            y += band.shape[0]
        if y != kept[0][0]:
            raise RuntimeError(f"mip chain got {y} of {kept[0][0]} rows")
        for finer, level in zip(self.levels, self.levels[1:]):
            level[...] = _downsample_axis(_downsample_axis(finer, 0), 1)
        self._level_w = np.array([w for _h, w in kept], np.int64)
        self._level_h = np.array([h for h, _w in kept], np.int64)
        self._level_off = offsets
        self._full_size = (int(height), int(width))

    @property
    def width(self) -> int:
        return self._full_size[1]

    @property
    def height(self) -> int:
        return self._full_size[0]

    @property
    def level_count(self) -> int:
        """Levels of the whole chain, held or not."""
        return self.base_level + len(self.levels)

    @property
    def nbytes(self) -> int:
        return int(self._flat.nbytes)

    def _note_wanted(self, level: int) -> None:
        if level < self.finest_level_wanted:
            self.finest_level_wanted = level

    def __repr__(self) -> str:
        held = "" if not self.base_level else (
            f", held from level {self.base_level} "
            f"({self.levels[0].shape[1]}x{self.levels[0].shape[0]})")
        return (
            f"Texture({self.path!r}, {self.width}x{self.height}, "
            f"channels={self.source_channels}, bits={self.source_bit_depth}, "
            f"levels={self.level_count}{held})"
        )
# ---------------------------------------------------------------------------
# File reading


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_EXR_MAGIC = b"\x76\x2f\x31\x01"

# Adam7 passes: (x start, y start, x step, y step).
_ADAM7 = (
    (0, 0, 8, 8),
    (4, 0, 8, 8),
    (0, 4, 4, 8),
    (2, 0, 4, 4),
    (0, 2, 2, 4),
    (1, 0, 2, 2),
    (0, 1, 1, 2),
)
_PNG_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}




def _png_unfilter(data: np.ndarray, h: int, w: int, bpp: int) -> np.ndarray:
    """Undo PNG scanline filters: `data` is h rows of (1 + w * bpp) bytes.

    Rows using only None/Sub/Up are reconstructed a row at a time.  Average
    and Paeth depend on the left, upper and upper-left neighbours, so those
    images are reconstructed along anti-diagonals (a wavefront), each
    diagonal in one vectorized step.  Bytes are stored as bytes and widened
    one row or diagonal at a time, so the work memory is about the image's.
    """
    rows = data.reshape(h, 1 + w * bpp)
    ftype = rows[:, 0].astype(np.int64)
    filt = rows[:, 1:].reshape(h, w, bpp)
    if ftype.max(initial=0) > 4:
        raise ValueError(f"unknown PNG filter type {int(ftype.max())}")
    # Padded with a zero row above and a zero column to the left.
    rec = np.zeros((h + 1, w + 1, bpp), np.uint8)
    if ftype.max(initial=0) <= 2:
        for y in range(h):
            f = filt[y].astype(np.int32)
            if ftype[y] == 1:
                f = np.cumsum(f, axis=0)
            elif ftype[y] == 2:
                f = f + rec[y, 1:]
            rec[y + 1, 1:] = f & 0xFF
        return rec[1:, 1:]
    flat = rec.reshape(-1, bpp)
    for k in range(h + w - 1):
        y = np.arange(max(0, k - w + 1), min(h, k + 1))
        x = k - y
        here = (y + 1) * (w + 1) + (x + 1)
        a = flat[here - 1].astype(np.int32)  # left
        b = flat[here - (w + 1)].astype(np.int32)  # up
        c = flat[here - (w + 2)].astype(np.int32)  # up-left
        t = ftype[y][:, None]
        p = a + b - c
        pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
        paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
        pred = np.select([t == 1, t == 2, t == 3, t == 4], [a, b, (a + b) >> 1, paeth], 0)
        flat[here] = (filt[y, x] + pred) & 0xFF
    return rec[1:, 1:]
def decode_png(blob: bytes) -> tuple[np.ndarray, int]:
    """Decode a non-palette PNG of bit depth 8 or 16 with numpy and zlib.

    Returns (uint8 or uint16 array (h, w, c), bit depth).  Pillow reduces
    16-bit RGB(A) and grey+alpha PNGs to 8 bits, so 16-bit files come here.
    A tRNS colour key becomes an alpha channel.
    """
    if not blob.startswith(_PNG_SIGNATURE):
        raise ValueError("not a PNG file")
    pos = len(_PNG_SIGNATURE)
    ihdr = None
    idat = []
    trns = None
    while True:
        if pos + 8 > len(blob):
            raise ValueError("truncated PNG (no IEND chunk)")
        length, ctype = struct.unpack(">I4s", blob[pos : pos + 8])
        body = blob[pos + 8 : pos + 8 + length]
        crc = blob[pos + 8 + length : pos + 12 + length]
        if len(body) != length or len(crc) != 4:
            raise ValueError(f"truncated PNG chunk {ctype!r}")
        if zlib.crc32(ctype + body) & 0xFFFFFFFF != struct.unpack(">I", crc)[0]:
            raise ValueError(f"CRC mismatch in PNG chunk {ctype!r}")
        pos += 12 + length
        if ctype == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif ctype == b"IDAT":
            idat.append(body)
        elif ctype == b"tRNS":
            trns = body
        elif ctype == b"IEND":
            break
    if ihdr is None or not idat:
        raise ValueError("PNG without IHDR or IDAT")
    w, h, depth, ctype_, _comp, _filter, interlace = ihdr
    if ctype_ not in _PNG_CHANNELS or depth not in (8, 16):
        raise ValueError(f"unsupported PNG colour type {ctype_} / bit depth {depth}")
    channels = _PNG_CHANNELS[ctype_]
    bpp = channels * depth // 8
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    if interlace == 0:
        passes = [(0, 0, 1, 1)]
    elif interlace == 1:
        passes = list(_ADAM7)
    else:
        raise ValueError(f"unknown PNG interlace method {interlace}")
    geometry = []
    for x0, y0, dx, dy in passes:
        pw, ph = (w - x0 + dx - 1) // dx, (h - y0 + dy - 1) // dy
        if pw > 0 and ph > 0:
            geometry.append((x0, y0, dx, dy, pw, ph, ph * (1 + pw * bpp)))
    # Checked before allocating, so a lying IHDR cannot ask for gigabytes.
    if sum(g[-1] for g in geometry) > raw.size:
        raise ValueError("truncated PNG image data")
    out = np.zeros((h, w, bpp), np.uint8)
    pos = 0
    for x0, y0, dx, dy, pw, ph, size in geometry:
        out[y0::dy, x0::dx] = _png_unfilter(raw[pos : pos + size], ph, pw, bpp)
        pos += size
    if depth == 16:
        img = out.view(">u2").reshape(h, w, channels).astype(np.uint16)
    else:
        img = out.reshape(h, w, channels)
    if trns is not None and ctype_ in (0, 2) and len(trns) == 2 * channels:
        key = np.array(struct.unpack(f">{channels}H", trns), np.uint16)
        if depth == 8:
            key = key & 0xFF
        alpha_max = 65535 if depth == 16 else 255
        alpha = np.where(np.all(img == key.astype(img.dtype), axis=2), 0, alpha_max).astype(
            img.dtype
        )
        img = np.concatenate([img, alpha[:, :, None]], axis=2)
    return img, depth



def _read_png_chunks(path: str) -> set[bytes]:
    """Walk a PNG's chunks, checking each CRC, up to IEND -> the chunk types.

    Streams the file (a megabyte at a time), so a huge PNG is checked without
    being held; a truncated or corrupted file fails here, before decoding.
    """
    seen: set[bytes] = set()
    with open(path, "rb") as fh:
        if fh.read(len(_PNG_SIGNATURE)) != _PNG_SIGNATURE:
            raise ValueError("not a PNG file")
        while True:
            head = fh.read(8)
            if len(head) < 8:
                raise ValueError("truncated PNG (no IEND chunk)")
            length, ctype = struct.unpack(">I4s", head)
            crc = zlib.crc32(ctype)
            remaining = length
            while remaining:
                piece = fh.read(min(remaining, 1 << 20))
                if not piece:
                    raise ValueError(f"truncated PNG chunk {ctype!r}")
                crc = zlib.crc32(piece, crc)
                remaining -= len(piece)
            stored = fh.read(4)
            if len(stored) != 4:
                raise ValueError(f"truncated PNG chunk {ctype!r}")
            if crc & 0xFFFFFFFF != struct.unpack(">I", stored)[0]:
                raise ValueError(f"CRC mismatch in PNG chunk {ctype!r}")
            seen.add(ctype)
            if ctype == b"IEND":
                break
    if b"IHDR" not in seen or b"IDAT" not in seen:
        raise ValueError("PNG without IHDR or IDAT")
    return seen


def _parse_exr_wrapmodes(value) -> tuple[str | None, str | None]:
    if value is None:
        return (None, None)
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    tokens = [_EXR_WRAP_TOKENS.get(t.strip().lower()) for t in str(value).split(",")]
    if len(tokens) == 1:
        tokens = tokens * 2
    return (tokens[0], tokens[1])


@dataclass(frozen=True)
class TextureInfo:
    """What a texture file is, as far as it can be told without decoding its
    texels: format, size, channels after UsdUVTexture's reading rules, and
    whether the values are integers of `bit_depth` bits (`bit_depth` 0: a
    floating-point file whose half/float planes are only known once read)."""

    path: str
    format: str
    width: int
    height: int
    channels: int
    bit_depth: int
    integer: bool

    @property
    def pixels(self) -> int:
        return self.width * self.height


class _ImageFile:
    """An opened texture file whose header has been read and checked (the
    size guard, the format, the channel layout) and whose texels are decoded
    on demand: `decode` once, then `rows` in their stored form (integers or
    half/float, (r, width, channels)).  `info` is what `probe_texture` says."""

    info: TextureInfo
    wrap_metadata: tuple[str | None, str | None] = (None, None)

    def verify(self) -> None:
        """Checks a probe can afford beyond the header (default: none)."""

    def decode(self) -> None:
        raise NotImplementedError

    def rows(self, y0: int, y1: int) -> np.ndarray:
        raise NotImplementedError

    @property
    def bit_depth(self) -> int:
        return self.info.bit_depth

    def close(self) -> None:
        pass


class _Png16File(_ImageFile):
    """A 16-bit PNG, decoded by `decode_png` (Pillow reduces 16-bit colour
    PNGs to 8 bits)."""

    def __init__(self, path: str, head: bytes):
        self.path = path
        chunks = _read_png_chunks(path)
        w, h, depth, colour_type = struct.unpack(">IIBB", head[16:26])
        if colour_type not in _PNG_CHANNELS:
            raise ValueError(f"unsupported PNG colour type {colour_type} / bit depth {depth}")
        channels = _PNG_CHANNELS[colour_type]
        if b"tRNS" in chunks and colour_type in (0, 2):
            channels += 1  # a colour key becomes alpha
        self.info = TextureInfo(path, "PNG", w, h, channels, 16, True)
        self._image: np.ndarray | None = None

    def decode(self) -> None:
        with open(self.path, "rb") as fh:
            self._image, _depth = decode_png(fh.read())
        self.info = replace(self.info, channels=int(self._image.shape[2]))

    def rows(self, y0: int, y1: int) -> np.ndarray:
        return self._image[y0:y1]


class _ExrFile(_ImageFile):
    """The first part of an OpenEXR file, top-level channels only: R, G, B, A,
    or Y.  One of R/G/B or Y alone is a single channel (grey); two or three of
    R/G/B are RGB with a missing one read as 0; A adds alpha (an A-only image
    is a single channel)."""

    def __init__(self, path: str):
        import OpenEXR

        self.path = path
        header = OpenEXR.File(path, header_only=True).parts[0].header
        names = {c.name for c in header.get("channels", [])}
        lo, hi = header["dataWindow"]
        w, h = int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)
        colour = [c for c in ("R", "G", "B") if c in names]
        if len(colour) >= 2:
            plan: list[str | None] = [c if c in names else None for c in ("R", "G", "B")]
        elif colour:
            plan = [colour[0]]
        elif "Y" in names:
            plan = ["Y"]
        elif "A" in names:
            plan = []
        else:
            listed = ", ".join(sorted(names)) or "none"
            raise InputError(f"EXR has no R, G, B, A or Y channel (channels: {listed})",
                             where=path)
        if "A" in names:
            plan.append("A")
        self._plan = plan
        self.info = TextureInfo(path, "OpenEXR", w, h, len(plan), 0, False)
        self.wrap_metadata = _parse_exr_wrapmodes(header.get("wrapmodes"))
        self._planes: list[np.ndarray | None] = []
        self._depth = 32

    def decode(self) -> None:
        import OpenEXR

        part = OpenEXR.File(self.path, separate_channels=True).parts[0]
        self._planes = [None if name is None else part.channels[name].pixels
                        for name in self._plan]
        present = [p for p in self._planes if p is not None]
        self._depth = 16 if all(p.dtype == np.float16 for p in present) else 32

    @property
    def bit_depth(self) -> int:
        return self._depth

    def rows(self, y0: int, y1: int) -> np.ndarray:
        shape = (y1 - y0, self.info.width)
        return np.stack([np.zeros(shape, np.float32) if p is None else p[y0:y1]
                         for p in self._planes], axis=-1)


# Pillow modes -> the mode the texels are read in (UsdUVTexture's channels).
_PILLOW_READ_MODES = {"1": "L", "La": "LA", "RGBa": "RGBA", "CMYK": "RGB", "YCbCr": "RGB",
                      "LAB": "RGB", "HSV": "RGB"}
_PILLOW_OPEN = threading.Lock()


class _PillowFile(_ImageFile):
    """8-bit PNG, JPEG and the other formats Pillow reads.  Pillow keeps the
    decoded image (up to 4 bytes a pixel); bands are cropped and converted
    from it, never the whole image at once."""

    def __init__(self, path: str, max_pixels: int):
        from PIL import Image

        # Our guard replaces Pillow's: it would refuse (or warn about) images
        # that MAX_TEXTURE_PIXELS admits.  Opening reads only the header, so
        # the check is off for milliseconds, under a lock.
        with _PILLOW_OPEN:
            saved = Image.MAX_IMAGE_PIXELS
            Image.MAX_IMAGE_PIXELS = None
            try:
                self._im = Image.open(path)
            finally:
                Image.MAX_IMAGE_PIXELS = saved
        im = self._im
        w, h = im.size
        _check_size(path, w, h, max_pixels)
        mode, keyed = im.mode, "transparency" in im.info
        if mode in ("P", "PA"):
            read = "RGBA" if (keyed or mode == "PA") else "RGB"
        elif mode in ("L", "RGB") and keyed:
            read = "LA" if mode == "L" else "RGBA"
        else:
            read = _PILLOW_READ_MODES.get(mode, mode)
        if read in ("L", "LA", "RGB", "RGBA"):
            depth, integer = 8, True
        elif read.startswith("I;16"):
            depth, integer = 16, True
        elif read == "F":
            depth, integer = 32, False
        else:
            im.close()
            raise InputError(f"unsupported image mode {read!r}", where=path)
        self._read_mode = read
        channels = {"L": 1, "LA": 2, "RGB": 3, "RGBA": 4}.get(read, 1)
        self.info = TextureInfo(path, str(im.format or "image"), w, h, channels, depth, integer)

    def verify(self) -> None:
        # A JPEG decoded at 1/8 scale reads all its entropy-coded data: a
        # truncated or corrupt file fails as it would at full size.
        if self._im.format == "JPEG":
            w, h = self._im.size
            self._im.draft(self._im.mode, (max(1, w // 8), max(1, h // 8)))
            self._im.load()

    def decode(self) -> None:
        self._im.load()

    def rows(self, y0: int, y1: int) -> np.ndarray:
        band = self._im.crop((0, y0, self.info.width, y1))
        if band.mode != self._read_mode:
            band = band.convert(self._read_mode)
        values = np.asarray(band)
        if self._read_mode.startswith("I;16"):
            return values.astype(np.uint16)
        if self._read_mode == "F":
            return values.astype(np.float32)
        return values

    def close(self) -> None:
        self._im.close()


def _check_size(path: str, width: int, height: int, max_pixels: int) -> None:
    if width <= 0 or height <= 0:
        raise InputError("the image is empty", where=path)
    if width * height > max_pixels:
        raise InputError(
            f"image is {width} x {height} = {width * height:,} pixels, more than the "
            f"{max_pixels:,} pixels a texture may have (textures.MAX_TEXTURE_PIXELS); "
            "refused before decoding", where=path)


def _open_image(path: str, max_pixels: int | None) -> _ImageFile:
    """Open and check `path` as a texture; raises InputError(where=path)."""
    limit = MAX_TEXTURE_PIXELS if max_pixels is None else int(max_pixels)
    try:
        with open(path, "rb") as fh:
            head = fh.read(33)
    except FileNotFoundError:
        raise InputError("texture file not found", where=path) from None
    except OSError as exc:
        raise InputError(f"cannot open texture file: {exc.strerror or exc}", where=path) from None
    try:
        if head.startswith(_EXR_MAGIC):
            image: _ImageFile = _ExrFile(path)
        elif (head.startswith(_PNG_SIGNATURE) and len(head) >= 26 and head[12:16] == b"IHDR"
              and head[24] == 16):
            image = _Png16File(path, head)
        else:
            if head.startswith(_PNG_SIGNATURE):
                _read_png_chunks(path)
            image = _PillowFile(path, limit)
    except InputError:
        raise
    except Exception as exc:  # decoders raise many types; report them uniformly
        raise InputError(f"cannot read texture: {exc}", where=path) from None
    try:
        _check_size(path, image.info.width, image.info.height, limit)
    except InputError:
        image.close()
        raise
    return image


def probe_texture(path: str, *, max_pixels: int | None = None) -> TextureInfo:
    """What `load_texture` would find in `path`, short of decoding its texels.

    Raises the InputError(where=path) that loading would raise when the file
    is missing, unreadable (not an image, truncated, failing a CRC, an
    unsupported mode or channel set) or refused by the `MAX_TEXTURE_PIXELS`
    guard.  PNG chunks are all checked, JPEG is decoded at 1/8 scale; other
    formats are judged by their header.  Results are remembered per file
    version (size and modification time).
    """
    limit = MAX_TEXTURE_PIXELS if max_pixels is None else int(max_pixels)
    try:
        stat = os.stat(path)
    except FileNotFoundError:
        raise InputError("texture file not found", where=path) from None
    except OSError as exc:
        raise InputError(f"cannot open texture file: {exc.strerror or exc}", where=path) from None
    found = _probe(path, stat.st_size, stat.st_mtime_ns, limit)
    if isinstance(found, str):
        raise InputError(found, where=path)
    return found


@functools.lru_cache(maxsize=512)
def _probe(path: str, _size: int, _mtime_ns: int, limit: int) -> TextureInfo | str:
    try:
        image = _open_image(path, limit)
    except InputError as exc:
        return exc.message
    try:
        image.verify()
    except Exception as exc:  # as load_texture words a failed decode
        return f"cannot read texture: {exc}"
    finally:
        image.close()
    return image.info


@functools.lru_cache(maxsize=8)
def _value_table(bit_depth: int, srgb: bool) -> np.ndarray:
    """float32 value of every integer code: code / (2^bits - 1), sRGB-decoded
    when asked (the same arithmetic as converting texel by texel)."""
    codes = np.arange(1 << bit_depth, dtype=np.float32) / np.float32((1 << bit_depth) - 1)
    return srgb_to_linear(codes) if srgb else codes


def _linear_rgba(stored: np.ndarray, *, integer: bool, bit_depth: int, srgb: bool) -> np.ndarray:
    """Stored texels (r, w[, c]) -> finite linear float32 RGBA (r, w, 4)."""
    if stored.ndim == 2:
        stored = stored[:, :, None]
    r, w, c = stored.shape
    ncolour = 1 if c <= 2 else 3  # alpha is never decoded
    if integer:
        # Table lookups, written straight into RGBA (channel expansion as
        # `expand_channels` does it); flat indices gather fastest.
        rgba = np.empty((r, w, 4), np.float32)
        colour = np.ascontiguousarray(stored[:, :, :ncolour]).reshape(-1)
        rgba[:, :, :3] = _value_table(bit_depth, srgb)[colour].reshape(r, w, ncolour)
        if c in (2, 4):
            alpha = np.ascontiguousarray(stored[:, :, c - 1]).reshape(-1)
            rgba[:, :, 3] = _value_table(bit_depth, False)[alpha].reshape(r, w)
        else:
            rgba[:, :, 3] = 1.0
        return rgba
    values = stored.astype(np.float32)
    if srgb:
        values[:, :, :ncolour] = srgb_to_linear(values[:, :, :ncolour])
    return _finite_rgba(values)


def load_texture(
    path: str,
    color_space: str = "auto",
    *,
    max_texels: int | None = None,
    max_pixels: int | None = None,
) -> Texture:
    """Read an image file as a mip-mapped `Texture`.

    Formats: PNG (8 and 16 bit; grey, grey+alpha, RGB, RGBA, palette), JPEG
    and other Pillow formats, and OpenEXR (half/float, first part).
    `color_space` is UsdUVTexture's `sourceColorSpace` ("auto", "raw", "sRGB").
    `max_pixels` (default `MAX_TEXTURE_PIXELS`) refuses bigger files unread;
    `max_texels` (default `MAX_RESIDENT_TEXELS`) bounds the finest level kept.
    Raises InputError(where=path) when the file is missing, unreadable or
    refused: the same error `probe_texture` gives.
    """
    if color_space not in COLOR_SPACES:
        raise InputError(
            f"unknown sourceColorSpace {color_space!r} (expected auto, raw or sRGB)", where=path
        )
    image = _open_image(path, max_pixels)
    info = image.info
    try:
        image.decode()
        info = image.info
        srgb = color_space == "sRGB" or (
            color_space == "auto" and info.integer and info.bit_depth == 8 and info.channels >= 3
        )

        def rows(y0: int, y1: int) -> np.ndarray:
            return _linear_rgba(image.rows(y0, y1), integer=info.integer,
                                bit_depth=image.bit_depth, srgb=srgb)

        return Texture.from_rows(
            info.height, info.width, rows, path=path, source_channels=info.channels,
            source_bit_depth=image.bit_depth, wrap_metadata=image.wrap_metadata,
            max_texels=max_texels,
        )
    except InputError:
        raise
    except MemoryError:
        raise InputError(f"not enough memory to decode this {info.width} x {info.height} texture",
                         where=path) from None
    except Exception as exc:  # decoders raise many types; report them uniformly
        raise InputError(f"cannot read texture: {exc}", where=path) from None
    finally:
        image.close()


# ---------------------------------------------------------------------------
# Cache


class TextureCache:
    """Loaded textures keyed by (path, colour space, modification time).

    An edited file (new mtime) is reloaded.  A file that fails to load is
    remembered too, so a broken texture costs one attempt, and every `get`
    reports it to the caller's Diagnostics (which keeps one warning per
    path, category "missing-texture"); the caller then uses the node's
    `inputs:fallback`.  Memory is bounded twice: each texture keeps mip levels
    of at most `max_texels` texels (`MAX_RESIDENT_TEXELS` by default, see the
    module docstring), and least recently used textures are evicted once
    their total size passes `max_bytes` (the texture just returned is always
    kept).
    """

    def __init__(self, max_bytes: int = 2 << 30, max_texels: int | None = None):
        self.max_bytes = int(max_bytes)
        self.max_texels = max_texels
        self._entries: OrderedDict[tuple, Texture | str] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, path: str, color_space: str, diagnostics: Diagnostics) -> Texture | None:
        try:
            mtime = os.stat(path).st_mtime_ns
        except OSError:
            mtime = None
        key = (path, color_space, mtime)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                self._entries.move_to_end(key)
        if entry is None:
            try:
                entry = load_texture(path, color_space, max_texels=self.max_texels)
            except InputError as exc:
                entry = exc.message
            with self._lock:
                if key in self._entries:  # another thread loaded it meanwhile
                    entry = self._entries[key]
                else:
                    self._drop_stale(path, color_space)
                    self._entries[key] = entry
                    self._bytes += entry.nbytes if isinstance(entry, Texture) else 0
                    self._evict(keep=key)
        if isinstance(entry, str):
            diagnostics.warn("missing-texture", path, f"{entry}; using the fallback value")
            return None
        return entry

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
            self._bytes = 0

    @property
    def nbytes(self) -> int:
        return self._bytes

    def __len__(self) -> int:
        return len(self._entries)

    def _drop_stale(self, path: str, color_space: str) -> None:
        for key in [k for k in self._entries if k[0] == path and k[1] == color_space]:
            self._remove(key)

    def _remove(self, key: tuple) -> None:
        entry = self._entries.pop(key)
        if isinstance(entry, Texture):
            self._bytes -= entry.nbytes

    def _evict(self, keep: tuple) -> None:
        while self._bytes > self.max_bytes:
            victim = next(
                (k for k in self._entries if k != keep and isinstance(self._entries[k], Texture)),
                None,
            )
            if victim is None:
                break
            self._remove(victim)


def warn_if_reduced(texture: Texture, diagnostics: Diagnostics) -> None:
    """Say once per texture when lookups wanted finer detail than it holds."""
    if texture.base_level and texture.finest_level_wanted < texture.base_level:
        held_h, held_w = texture.levels[0].shape[:2]
        diagnostics.warn(
            "texture-reduced", texture.path,
            f"this {texture.width} x {texture.height} texture is held from {held_w} x {held_h} "
            f"down (a texture keeps levels of at most {texture.texel_budget:,} texels, "
            "textures.MAX_RESIDENT_TEXELS); lookups that wanted finer detail read that level")
# ---------------------------------------------------------------------------
# Filtered lookup


def _resolve_wrap(mode: str, metadata: str | None, path: str) -> str:
    if mode == "useMetadata":
        return metadata or "black"
    if mode not in WRAP_MODES:
        raise InputError(
            f"unknown wrap mode {mode!r} (expected one of {', '.join(WRAP_MODES)})",
            where=path or None,
        )
    return mode


def _reduce_coord(x: np.ndarray, mode: str) -> np.ndarray:
    """Bring a normalized coordinate into a small range with the same lookup
    result, so huge values never overflow the integer texel indices."""
    if mode == "repeat":
        return x - np.floor(x)
    if mode == "mirror":
        return x - 2.0 * np.floor(0.5 * x)
    # clamp / black: every tap of every level is already off the image at -1 and 2.
    return np.clip(x, -1.0, 2.0)


def _wrap_index(i: np.ndarray, n: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Texel index -> (index inside [0, n), validity mask or None)."""
    if mode == "repeat":
        # Coordinates were reduced to [0, 1), so indices lie in [-1, n].
        return np.where(i < 0, i + n, np.where(i >= n, i - n, i)), None
    if mode == "mirror":
        m = i % (2 * n)
        return np.where(m >= n, 2 * n - 1 - m, m), None
    if mode == "clamp":
        return np.clip(i, 0, n - 1), None
    return np.clip(i, 0, n - 1), (i >= 0) & (i < n)  # black border


def _bilinear(
    tex: Texture, s: np.ndarray, t: np.ndarray, level: np.ndarray, wrap_s: str, wrap_t: str
) -> np.ndarray:
    """Bilinear lookup of each point in its own mip level -> (n, 4) float32."""
    w = tex._level_w[level]
    h = tex._level_h[level]
    x = s * w - 0.5
    y = (1.0 - t) * h - 0.5  # row 0 is the top of the image, t = 1
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    ix0 = x0.astype(np.int64)
    iy0 = y0.astype(np.int64)
    cols = [_wrap_index(ix0, w, wrap_s), _wrap_index(ix0 + 1, w, wrap_s)]
    rows = [_wrap_index(iy0, h, wrap_t), _wrap_index(iy0 + 1, h, wrap_t)]
    base = tex._level_off[level]
    out = np.zeros((s.shape[0], 4), np.float32)
    for (iy, vy), wy in zip(rows, (1.0 - fy, fy)):
        for (ix, vx), wx in zip(cols, (1.0 - fx, fx)):
            weight = wx * wy
            valid = vy if vx is None else (vx if vy is None else vx & vy)
            if valid is not None:
                weight = weight * valid[:, None]
            out += np.take(tex._flat, base + iy * w + ix, axis=0) * weight
    return out


def _sample_chunk(
    tex: Texture, st, dx, dy, wrap_s: str, wrap_t: str, max_aniso: int
) -> np.ndarray:
    st = np.nan_to_num(np.asarray(st, np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    size = np.array([tex.width, tex.height], np.float64)
    # Footprint axes in level-0 texel units (t is not flipped: only lengths
    # and the spread direction matter, and both are mirror-invariant).
    dx = np.nan_to_num(np.asarray(dx, np.float64), nan=0.0, posinf=1e30, neginf=-1e30) * size
    dy = np.nan_to_num(np.asarray(dy, np.float64), nan=0.0, posinf=1e30, neginf=-1e30) * size

    # The unit pixel circle maps to an ellipse with J = [dx dy]; its semi-axes
    # are the singular values of J, the eigenvalues of J J^T = [[a, b], [b, c]].
    a = dx[:, 0] ** 2 + dy[:, 0] ** 2
    b = dx[:, 0] * dx[:, 1] + dy[:, 0] * dy[:, 1]
    c = dx[:, 1] ** 2 + dy[:, 1] ** 2
    lam1 = 0.5 * (a + c) + np.sqrt((0.5 * (a - c)) ** 2 + b * b)
    major = np.sqrt(lam1)
    cross = np.abs(dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0])  # = major * minor, no cancellation
    with np.errstate(divide="ignore", invalid="ignore"):
        minor = np.where(major > 0, cross / major, 0.0)
    # Major-axis direction: eigenvector of lam1, from whichever form is better conditioned.
    v1 = np.stack([lam1 - c, b], axis=1)
    v2 = np.stack([b, lam1 - a], axis=1)
    n1 = np.hypot(v1[:, 0], v1[:, 1])
    n2 = np.hypot(v2[:, 0], v2[:, 1])
    v = np.where((n1 >= n2)[:, None], v1, v2)
    nv = np.maximum(n1, n2)
    with np.errstate(divide="ignore", invalid="ignore"):
        direction = np.where((nv > 0)[:, None], v / nv[:, None], np.array([1.0, 0.0]))

    # Probes along the major axis, each filtering a footprint of the minor
    # axis' size -- unless that would take more than max_aniso probes.
    probe_len = np.maximum(minor, major / max_aniso)
    with np.errstate(divide="ignore", invalid="ignore"):
        count = np.where(probe_len > 0, np.ceil(major / probe_len - 1e-9), 1.0)
    count = np.clip(count, 1, max_aniso).astype(np.int64)
    # Levels are numbered in the whole chain; only base .. are held, and a
    # footprint finer than the base level reads the base level.
    base, top = tex.base_level, tex.level_count - 1
    lod = np.clip(np.log2(np.maximum(probe_len, 1.0)), 0.0, top)
    if lod.size:
        tex._note_wanted(int(lod.min()))
    lod = np.maximum(lod, base)
    lev0 = np.floor(lod).astype(np.int64)
    frac = (lod - lev0).astype(np.float32)[:, None]
    lev1 = np.minimum(lev0 + 1, top) - base
    lev0 -= base
    step = direction * major[:, None] / size  # footprint major axis in st units

    out = np.zeros((st.shape[0], 4), np.float32)
    for k in range(int(count.max(initial=1))):
        idx = np.nonzero(count > k)[0]
        if idx.size == 0:
            break
        n_k = count[idx]
        offset = ((k + 0.5) / n_k - 0.5)[:, None] * step[idx]
        p = st[idx] + offset
        s = _reduce_coord(p[:, 0], wrap_s)
        t = _reduce_coord(p[:, 1], wrap_t)
        value = _bilinear(tex, s, t, lev0[idx], wrap_s, wrap_t)
        # Trilinear blend, skipping the second level where the lod is integral
        # (always so when magnifying).
        blend = np.nonzero(frac[idx, 0] > 0)[0]
        if blend.size:
            f = frac[idx[blend]]
            upper = _bilinear(tex, s[blend], t[blend], lev1[idx[blend]], wrap_s, wrap_t)
            value[blend] += (upper - value[blend]) * f
        out[idx] += value / n_k[:, None].astype(np.float32)
    return out


def sample_texture(
    tex: Texture,
    st: np.ndarray,
    dst_dx: np.ndarray,
    dst_dy: np.ndarray,
    wrap_s: str,
    wrap_t: str,
    *,
    max_anisotropy: int = 8,
) -> np.ndarray:
    """Filtered RGBA lookup at n points -> (n, 4) float32.

    `st` (n, 2) are texture coordinates (USD convention, see the module
    docstring); any (..., 2) shape works and gives (..., 4).  `dst_dx`,
    `dst_dy` (same shape, or broadcastable with it both ways: a single st
    with n footprints gives n lookups) are the change of
    st per unit step along the two axes of each point's footprint (a pixel's
    screen-space derivatives, or a shading sample's extent); both zero means
    bilinear at level 0.

    Anisotropic filtering: the footprint is the ellipse J * unit circle with
    J = [dst_dx dst_dy] in texel units.  Up to `max_anisotropy` trilinear
    probes are spread evenly over its major axis; the mip level comes from
    the minor axis, raised where needed so that probes * probe size covers
    the major axis.  Each probe is bilinear in two adjacent levels blended by
    the fractional level (trilinear); a level finer than the texture holds
    (see `Texture`) reads its finest held level.  Deterministic, vectorized,
    and processed in batches of 65536 points.
    """
    if max_anisotropy < 1:
        raise ValueError("max_anisotropy must be >= 1")
    ws = _resolve_wrap(wrap_s, tex.wrap_metadata[0], tex.path)
    wt = _resolve_wrap(wrap_t, tex.wrap_metadata[1], tex.path)
    st, dst_dx, dst_dy = (np.asarray(a) for a in (st, dst_dx, dst_dy))
    for name, value in (("st", st), ("dst_dx", dst_dx), ("dst_dy", dst_dy)):
        if value.ndim < 1 or value.shape[-1] != 2:
            raise ValueError(f"{name} must have shape (..., 2), got {value.shape}")
    # A uniform st (a constant or unconnected input) with per-point
    # footprints, or the other way round: every point gets a lookup.
    shape = np.broadcast_shapes(st.shape, dst_dx.shape, dst_dy.shape)
    batch = shape[:-1]
    st, dst_dx, dst_dy = (np.broadcast_to(a, shape).reshape(-1, 2) for a in (st, dst_dx, dst_dy))
    n = st.shape[0]
    out = np.empty((n, 4), np.float32)
    for lo in range(0, n, _CHUNK):
        hi = min(n, lo + _CHUNK)
        out[lo:hi] = _sample_chunk(
            tex, st[lo:hi], dst_dx[lo:hi], dst_dy[lo:hi], ws, wt, int(max_anisotropy)
        )
    return out.reshape(batch + (4,))
