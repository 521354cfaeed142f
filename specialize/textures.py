"""Texture loading and filtered lookup for `UsdUVTexture` (DESIGN.md section 4).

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
"""

from __future__ import annotations

import os
import struct
import threading
import zlib
from collections import OrderedDict

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError

__all__ = [
    "WRAP_MODES",
    "Texture",
    "TextureCache",
    "expand_channels",
    "linear_to_srgb",
    "load_texture",
    "sample_texture",
    "srgb_to_linear",
]

WRAP_MODES = ("black", "clamp", "repeat", "mirror", "useMetadata")
COLOR_SPACES = ("auto", "raw", "sRGB")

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


def _downsample_axis(img: np.ndarray, axis: int) -> np.ndarray:
    """Halve one axis with an area-weighted box filter (size n -> max(1, n // 2)).

    Even sizes average texel pairs.  Odd sizes give each output texel an
    interval of n / (n // 2) input texels (between 2 and 3), weighting the
    input texels by their overlap with it: every input texel contributes its
    full area once, so each level has exactly the mean of the level above.
    """
    n = img.shape[axis]
    if n == 1:
        return img
    m = n // 2
    if n % 2 == 0:
        shape = img.shape[:axis] + (m, 2) + img.shape[axis + 1 :]
        return img.reshape(shape).mean(axis=axis + 1, dtype=np.float32)
    scale = n / m
    lo = np.arange(m) * scale
    hi = lo + scale
    out = None
    for k in range(4):  # an interval shorter than 3 texels touches at most 4
        j = np.floor(lo).astype(np.int64) + k
        weight = np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None) / scale
        shape = [1] * img.ndim
        shape[axis] = m
        weight = weight.reshape(shape).astype(np.float32)
        term = np.take(img, np.minimum(j, n - 1), axis=axis) * weight
        out = term if out is None else out + term
    return out


class Texture:
    """A mip-mapped RGBA float32 image, ready for filtered lookup.

    Mip-mapping: level 0 is the full-resolution image; each further level
    halves both sizes (rounding down, never below 1) with an area-weighted box
    filter until the image is 1 x 1, so level k holds the image pre-averaged
    over footprints about 2^k texels wide.  A lookup whose footprint covers F
    texels reads level log2(F) instead of averaging F^2 texels; blending two
    adjacent levels (trilinear filtering) hides the switch between them.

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
    ):
        """`image` is (h, w) or (h, w, c) with c in 1..4, already in the value
        range and colour space to be sampled; it is channel-expanded here."""
        raw = np.asarray(image)
        channels = 1 if raw.ndim == 2 else raw.shape[-1]
        rgba = expand_channels(raw)
        rgba = np.nan_to_num(rgba, nan=0.0, posinf=1e30, neginf=-1e30)
        if rgba.shape[0] == 0 or rgba.shape[1] == 0:
            raise InputError("the image is empty", where=path or None)
        self.path = path
        self.source_channels = int(source_channels if source_channels is not None else channels)
        self.source_bit_depth = int(source_bit_depth)
        self.wrap_metadata = wrap_metadata

        pyramid = [rgba]
        while pyramid[-1].shape[0] > 1 or pyramid[-1].shape[1] > 1:
            pyramid.append(_downsample_axis(_downsample_axis(pyramid[-1], 0), 1))
        sizes = [lv.shape[0] * lv.shape[1] for lv in pyramid]
        self._flat = np.empty((sum(sizes), 4), np.float32)
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.levels: list[np.ndarray] = []
        for lv, off, size in zip(pyramid, offsets, sizes):
            self._flat[off : off + size] = lv.reshape(-1, 4)
            self.levels.append(self._flat[off : off + size].reshape(lv.shape))
        self._level_w = np.array([lv.shape[1] for lv in pyramid], np.int64)
        self._level_h = np.array([lv.shape[0] for lv in pyramid], np.int64)
        self._level_off = offsets

    @property
    def width(self) -> int:
        return int(self._level_w[0])

    @property
    def height(self) -> int:
        return int(self._level_h[0])

    @property
    def nbytes(self) -> int:
        return int(self._flat.nbytes)

    def __repr__(self) -> str:
        return (
            f"Texture({self.path!r}, {self.width}x{self.height}, "
            f"channels={self.source_channels}, bits={self.source_bit_depth}, "
            f"levels={len(self.levels)})"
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
    diagonal in one vectorized step.
    """
    rows = data.reshape(h, 1 + w * bpp)
    ftype = rows[:, 0].astype(np.int64)
    filt = rows[:, 1:].reshape(h, w, bpp).astype(np.int32)
    if ftype.max(initial=0) > 4:
        raise ValueError(f"unknown PNG filter type {int(ftype.max())}")
    # Padded with a zero row above and a zero column to the left.
    rec = np.zeros((h + 1, w + 1, bpp), np.int32)
    if ftype.max(initial=0) <= 2:
        for y in range(h):
            f = filt[y]
            if ftype[y] == 1:
                f = np.cumsum(f, axis=0)
            elif ftype[y] == 2:
                f = f + rec[y, 1:]
            rec[y + 1, 1:] = f & 0xFF
        return rec[1:, 1:].astype(np.uint8)
    flat = rec.reshape(-1, bpp)
    for k in range(h + w - 1):
        y = np.arange(max(0, k - w + 1), min(h, k + 1))
        x = k - y
        here = (y + 1) * (w + 1) + (x + 1)
        a = flat[here - 1]  # left
        b = flat[here - (w + 1)]  # up
        c = flat[here - (w + 2)]  # up-left
        t = ftype[y][:, None]
        p = a + b - c
        pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
        paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
        pred = np.select([t == 1, t == 2, t == 3, t == 4], [a, b, (a + b) >> 1, paeth], 0)
        flat[here] = (filt[y, x] + pred) & 0xFF
    return rec[1:, 1:].astype(np.uint8)


def _decode_png(blob: bytes) -> tuple[np.ndarray, int]:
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


def _read_exr(path: str) -> tuple[np.ndarray, int, tuple[str | None, str | None]]:
    """First part of an EXR file -> (float32 (h, w, c), bit depth, wrap metadata).

    Uses top-level channels only: R, G, B, A, or Y.  One of R/G/B or Y alone
    is a single channel (grey); two or three of R/G/B are RGB with a missing
    one read as 0; A adds alpha (an A-only image is a single channel).
    """
    import OpenEXR

    f = OpenEXR.File(path, separate_channels=True)
    part = f.parts[0]
    chans = {name: ch.pixels for name, ch in part.channels.items()}
    header = part.header
    colour = [c for c in ("R", "G", "B") if c in chans]
    if len(colour) >= 2:
        ref = chans[colour[0]]
        planes = [chans.get(c, np.zeros_like(ref)) for c in ("R", "G", "B")]
    elif colour:
        planes = [chans[colour[0]]]
    elif "Y" in chans:
        planes = [chans["Y"]]
    elif "A" in chans:
        planes = []
    else:
        names = ", ".join(sorted(chans)) or "none"
        raise InputError(f"EXR has no R, G, B, A or Y channel (channels: {names})", where=path)
    if "A" in chans:
        planes.append(chans["A"])
    depth = 16 if all(p.dtype == np.float16 for p in planes) else 32
    img = np.stack([p.astype(np.float32) for p in planes], axis=-1)
    return img, depth, _parse_exr_wrapmodes(header.get("wrapmodes"))


def _parse_exr_wrapmodes(value) -> tuple[str | None, str | None]:
    if value is None:
        return (None, None)
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    tokens = [_EXR_WRAP_TOKENS.get(t.strip().lower()) for t in str(value).split(",")]
    if len(tokens) == 1:
        tokens = tokens * 2
    return (tokens[0], tokens[1])


def _read_with_pillow(path: str) -> tuple[np.ndarray, int]:
    """8-bit PNG/JPEG/other Pillow formats -> (array (h, w, c), bit depth)."""
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        mode = im.mode
        has_key = "transparency" in im.info
        if mode == "1":
            im = im.convert("L")
        elif mode in ("P", "PA"):
            im = im.convert("RGBA" if (has_key or mode == "PA") else "RGB")
        elif mode in ("L", "RGB") and has_key:
            im = im.convert("LA" if mode == "L" else "RGBA")
        elif mode in ("CMYK", "YCbCr", "LAB", "HSV"):
            im = im.convert("RGB")
        elif mode == "La":
            im = im.convert("LA")
        elif mode == "RGBa":
            im = im.convert("RGBA")
        mode = im.mode
        arr = np.asarray(im)
    if mode in ("L", "LA", "RGB", "RGBA"):
        return arr, 8
    if mode.startswith("I;16"):
        return arr.astype(np.uint16), 16
    if mode == "F":
        return arr.astype(np.float32), 32
    raise InputError(f"unsupported image mode {mode!r}", where=path)


def load_texture(path: str, color_space: str = "auto") -> Texture:
    """Read an image file as a mip-mapped `Texture`.

    Formats: PNG (8 and 16 bit; grey, grey+alpha, RGB, RGBA, palette), JPEG
    and other Pillow formats, and OpenEXR (half/float, first part).
    `color_space` is UsdUVTexture's `sourceColorSpace` ("auto", "raw", "sRGB").
    Raises InputError(where=path) when the file is missing or unreadable.
    """
    if color_space not in COLOR_SPACES:
        raise InputError(
            f"unknown sourceColorSpace {color_space!r} (expected auto, raw or sRGB)", where=path
        )
    try:
        with open(path, "rb") as fh:
            head = fh.read(33)
    except FileNotFoundError:
        raise InputError("texture file not found", where=path) from None
    except OSError as exc:
        raise InputError(f"cannot open texture file: {exc.strerror or exc}", where=path) from None

    wrap_md: tuple[str | None, str | None] = (None, None)
    try:
        if head.startswith(_EXR_MAGIC):
            img, depth, wrap_md = _read_exr(path)
            integer = False
        elif (
            head.startswith(_PNG_SIGNATURE)
            and len(head) >= 25
            and head[12:16] == b"IHDR"
            and head[24] == 16
        ):
            with open(path, "rb") as fh:
                img, depth = _decode_png(fh.read())
            integer = True
        else:
            img, depth = _read_with_pillow(path)
            integer = np.issubdtype(img.dtype, np.integer)
    except InputError:
        raise
    except Exception as exc:  # decoders raise many types; report them uniformly
        raise InputError(f"cannot read texture: {exc}", where=path) from None

    if img.ndim == 2:
        img = img[:, :, None]
    channels = img.shape[2]
    if integer:
        values = img.astype(np.float32) / np.float32(255.0 if depth == 8 else 65535.0)
    else:
        values = img.astype(np.float32)
    srgb = color_space == "sRGB" or (
        color_space == "auto" and integer and depth == 8 and channels >= 3
    )
    if srgb:
        ncolour = 1 if channels <= 2 else 3  # alpha is never decoded
        values[:, :, :ncolour] = srgb_to_linear(values[:, :, :ncolour])
    return Texture(
        values,
        path=path,
        source_channels=channels,
        source_bit_depth=depth,
        wrap_metadata=wrap_md,
    )


# ---------------------------------------------------------------------------
# Cache


class TextureCache:
    """Loaded textures keyed by (path, colour space, modification time).

    An edited file (new mtime) is reloaded.  A file that fails to load is
    remembered too, so a broken texture costs one attempt, and every `get`
    reports it to the caller's Diagnostics (which keeps one warning per
    path, category "missing-texture"); the caller then uses the node's
    `inputs:fallback`.  Memory is bounded: least recently used textures are
    evicted once their total size passes `max_bytes` (the texture just
    returned is always kept).
    """

    def __init__(self, max_bytes: int = 2 << 30):
        self.max_bytes = int(max_bytes)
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
                entry = load_texture(path, color_space)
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
    nlev = len(tex.levels)
    lod = np.clip(np.log2(np.maximum(probe_len, 1.0)), 0.0, nlev - 1)
    lev0 = np.floor(lod).astype(np.int64)
    frac = (lod - lev0).astype(np.float32)[:, None]
    lev1 = np.minimum(lev0 + 1, nlev - 1)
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
    `dst_dy` (same shape, or broadcastable to it) are the change of
    st per unit step along the two axes of each point's footprint (a pixel's
    screen-space derivatives, or a shading sample's extent); both zero means
    bilinear at level 0.

    Anisotropic filtering: the footprint is the ellipse J * unit circle with
    J = [dst_dx dst_dy] in texel units.  Up to `max_anisotropy` trilinear
    probes are spread evenly over its major axis; the mip level comes from
    the minor axis, raised where needed so that probes * probe size covers
    the major axis.  Each probe is bilinear in two adjacent levels blended by
    the fractional level (trilinear).  Deterministic, vectorized, and
    processed in batches of 65536 points.
    """
    if max_anisotropy < 1:
        raise ValueError("max_anisotropy must be >= 1")
    ws = _resolve_wrap(wrap_s, tex.wrap_metadata[0], tex.path)
    wt = _resolve_wrap(wrap_t, tex.wrap_metadata[1], tex.path)
    st = np.asarray(st)
    if st.ndim < 1 or st.shape[-1] != 2:
        raise ValueError(f"st must have shape (..., 2), got {st.shape}")
    batch = st.shape[:-1]
    dst_dx = np.broadcast_to(np.asarray(dst_dx), st.shape).reshape(-1, 2)
    dst_dy = np.broadcast_to(np.asarray(dst_dy), st.shape).reshape(-1, 2)
    st = st.reshape(-1, 2)
    n = st.shape[0]
    out = np.empty((n, 4), np.float32)
    for lo in range(0, n, _CHUNK):
        hi = min(n, lo + _CHUNK)
        out[lo:hi] = _sample_chunk(
            tex, st[lo:hi], dst_dx[lo:hi], dst_dy[lo:hi], ws, wt, int(max_anisotropy)
        )
    return out.reshape(batch + (4,))
