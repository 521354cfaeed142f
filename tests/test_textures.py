"""Texture loading and filtered lookup for UsdUVTexture (specialize/textures.py)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import zlib

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from lightspeed.specialize import textures
from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.textures import (
    Texture,
    TextureCache,
    decode_png,
    linear_to_srgb,
    load_texture,
    sample_texture,
    srgb_to_linear,
)

ZERO = np.zeros(2)


# ---------------------------------------------------------------------------
# helpers


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
    return np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))


def _filter_rows(rows: np.ndarray, bpp: int, filters) -> bytes:
    """PNG-filter each row of `rows` (h, row_bytes uint8), cycling `filters`."""
    rows = rows.astype(np.int32)
    prior = np.vstack([np.zeros((1, rows.shape[1]), np.int32), rows[:-1]])
    left = np.hstack([np.zeros((rows.shape[0], bpp), np.int32), rows[:, :-bpp]])
    upleft = np.hstack([np.zeros((rows.shape[0], bpp), np.int32), prior[:, :-bpp]])
    pred = {
        0: np.zeros_like(rows),
        1: left,
        2: prior,
        3: (left + prior) >> 1,
        4: _paeth(left, prior, upleft),
    }
    out = b""
    for y in range(rows.shape[0]):
        ftype = filters[y % len(filters)]
        out += bytes([ftype]) + ((rows[y] - pred[ftype][y]) & 0xFF).astype(np.uint8).tobytes()
    return out


def _chunk(ctype: bytes, body: bytes) -> bytes:
    return (
        struct.pack(">I", len(body))
        + ctype
        + body
        + struct.pack(">I", zlib.crc32(ctype + body) & 0xFFFFFFFF)
    )


def write_png(path, img: np.ndarray, filters=(0,), interlace: bool = False) -> None:
    """Minimal PNG encoder (8 or 16 bit, grey/grey+alpha/RGB/RGBA), for
    16-bit colour images that Pillow cannot write."""
    img = img if img.ndim == 3 else img[:, :, None]
    h, w, c = img.shape
    depth = 16 if img.dtype == np.uint16 else 8
    colour_type = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    bpp = c * depth // 8

    def encode(sub):
        sh, sw = sub.shape[:2]
        data = sub.astype(">u2" if depth == 16 else np.uint8).tobytes()
        return _filter_rows(np.frombuffer(data, np.uint8).reshape(sh, sw * bpp), bpp, filters)

    if interlace:
        passes = (
            (0, 0, 8, 8),
            (4, 0, 8, 8),
            (0, 4, 4, 8),
            (2, 0, 4, 4),
            (0, 2, 2, 4),
            (1, 0, 2, 2),
            (0, 1, 1, 2),
        )
        raw = b"".join(
            encode(img[y0::dy, x0::dx]) for x0, y0, dx, dy in passes if img[y0::dy, x0::dx].size
        )
    else:
        raw = encode(img)
    blob = b"\x89PNG\r\n\x1a\n"
    blob += _chunk(
        b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour_type, 0, 0, int(interlace))
    )
    blob += _chunk(b"IDAT", zlib.compress(raw)) + _chunk(b"IEND", b"")
    with open(path, "wb") as fh:
        fh.write(blob)


def write_exr(path, channels: dict, header: dict | None = None) -> None:
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    hdr.update(header or {})
    with OpenEXR.File(hdr, channels) as f:
        f.write(str(path))


def texel_centre(i: int, j: int, w: int, h: int) -> tuple[float, float]:
    """st of texel (column i, row j), row 0 at the top."""
    return ((i + 0.5) / w, 1.0 - (j + 0.5) / h)


def lookup(tex, st, wrap_s="clamp", wrap_t="clamp", dx=ZERO, dy=ZERO, **kw):
    return sample_texture(
        tex, np.atleast_2d(np.asarray(st, np.float64)), dx, dy, wrap_s, wrap_t, **kw
    )


@pytest.fixture
def tex2x2():
    # Rows top to bottom; each texel a distinct RGBA.
    img = np.array(
        [
            [[1, 2, 3, 4], [5, 6, 7, 8]],
            [[9, 10, 11, 12], [13, 14, 15, 16]],
        ],
        np.float32,
    )
    return Texture(img)


def row_texture(values) -> Texture:
    """A W x 1 texture whose red channel holds `values` (alpha 1)."""
    return Texture(np.asarray(values, np.float32)[None, :, None].repeat(3, axis=2))


def checkerboard(n: int) -> np.ndarray:
    return ((np.arange(n)[:, None] + np.arange(n)[None, :]) % 2).astype(np.float32)


# ---------------------------------------------------------------------------
# sRGB curve


def test_srgb_decode_of_8bit_128_is_0_2158605():
    assert srgb_to_linear(128 / 255) == pytest.approx(0.2158605, abs=1e-7)


def test_srgb_curve_endpoints_and_linear_segment():
    assert srgb_to_linear(0.0) == 0.0
    assert srgb_to_linear(1.0) == pytest.approx(1.0, abs=1e-12)
    assert srgb_to_linear(0.04) == pytest.approx(0.04 / 12.92, abs=1e-15)


def test_linear_to_srgb_inverts_srgb_to_linear():
    x = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)


def test_srgb_helpers_keep_float32():
    assert srgb_to_linear(np.ones(3, np.float32)).dtype == np.float32


# ---------------------------------------------------------------------------
# Texture: channel expansion and mip levels


@pytest.mark.parametrize(
    "texel, expected",
    [
        ([0.25], [0.25, 0.25, 0.25, 1.0]),
        ([0.25, 0.5], [0.25, 0.25, 0.25, 0.5]),
        ([0.25, 0.5, 0.75], [0.25, 0.5, 0.75, 1.0]),
        ([0.25, 0.5, 0.75, 0.125], [0.25, 0.5, 0.75, 0.125]),
    ],
    ids=["1ch", "2ch", "3ch", "4ch"],
)
def test_channel_expansion_follows_usduvtexture(texel, expected):
    tex = Texture(np.array([[texel]], np.float32))
    np.testing.assert_array_equal(tex.levels[0][0, 0], expected)
    assert tex.source_channels == len(texel)


def test_mip_chain_of_power_of_two_halves_to_1x1_with_box_means():
    img = np.random.default_rng(1).random((8, 8, 4)).astype(np.float32)
    tex = Texture(img)
    assert [lv.shape for lv in tex.levels] == [(8, 8, 4), (4, 4, 4), (2, 2, 4), (1, 1, 4)]
    np.testing.assert_allclose(tex.levels[1][1, 2], img[2:4, 4:6].mean(axis=(0, 1)), rtol=1e-6)
    np.testing.assert_allclose(tex.levels[3][0, 0], img.mean(axis=(0, 1)), rtol=1e-5)


def test_mip_chain_of_odd_size_rounds_down_and_keeps_the_mean():
    img = np.random.default_rng(2).random((3, 5, 4)).astype(np.float32)
    tex = Texture(img)
    assert [lv.shape[:2] for lv in tex.levels] == [(3, 5), (1, 2), (1, 1)]
    for lv in tex.levels:
        np.testing.assert_allclose(lv.mean(axis=(0, 1)), img.mean(axis=(0, 1)), rtol=1e-5)


def test_odd_size_reduction_weights_texels_by_overlap():
    # 3 texels -> 1: plain mean; 5 -> 2: intervals of 2.5 texels.
    tex = row_texture([1.0, 2.0, 4.0, 8.0, 16.0])
    expected = [(1 + 2 + 0.5 * 4) / 2.5, (0.5 * 4 + 8 + 16) / 2.5]
    np.testing.assert_allclose(tex.levels[1][0, :, 0], expected, rtol=1e-6)


def test_nan_texels_are_stored_as_zero():
    tex = Texture(np.array([[[np.nan, 1.0, np.inf]]], np.float32))
    assert np.all(np.isfinite(tex.levels[0]))
    assert tex.levels[0][0, 0, 0] == 0.0


# ---------------------------------------------------------------------------
# sample_texture: bilinear, orientation, wrap modes


def test_bilinear_at_texel_centre_returns_the_texel_with_row_0_on_top(tex2x2):
    for j in range(2):
        for i in range(2):
            got = lookup(tex2x2, texel_centre(i, j, 2, 2))[0]
            np.testing.assert_array_equal(got, tex2x2.levels[0][j, i])


def test_st_origin_is_bottom_left(tex2x2):
    got = lookup(tex2x2, [0.0, 0.0], "clamp", "clamp")[0]
    np.testing.assert_array_equal(got, [9, 10, 11, 12])


def test_bilinear_half_way_between_texel_centres_is_the_mean(tex2x2):
    lv = tex2x2.levels[0]
    np.testing.assert_allclose(lookup(tex2x2, [0.5, 0.75])[0], (lv[0, 0] + lv[0, 1]) / 2)
    np.testing.assert_allclose(lookup(tex2x2, [0.5, 0.5])[0], lv.mean(axis=(0, 1)))


def test_bilinear_quarter_way_weights_three_to_one():
    tex = row_texture([0.0, 4.0])
    assert lookup(tex, [0.375, 0.5])[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize(
    "wrap, s, expected",
    [
        ("clamp", -5.0, 10.0),
        ("clamp", 7.3, 40.0),
        ("repeat", 1.125, 10.0),
        ("repeat", -0.125, 40.0),
        ("repeat", 3.625, 30.0),
        ("mirror", -0.125, 10.0),
        ("mirror", 1.125, 40.0),
        ("mirror", 1.375, 30.0),
        ("mirror", 2.125, 10.0),
        ("mirror", -1.125, 40.0),
    ],
)
def test_wrap_mode_outside_unit_square(wrap, s, expected):
    tex = row_texture([10.0, 20.0, 30.0, 40.0])
    assert lookup(tex, [s, 0.5], wrap, "clamp")[0, 0] == pytest.approx(expected)


def test_black_wrap_outside_is_transparent_black():
    tex = row_texture([10.0, 20.0, 30.0, 40.0])
    for s in (-5.0, -0.2, 1.125, 9.0):
        np.testing.assert_array_equal(lookup(tex, [s, 0.5], "black", "clamp")[0], [0, 0, 0, 0])


def test_black_wrap_is_clamp_to_border_so_the_image_edge_is_half_border():
    tex = row_texture([10.0, 20.0, 30.0, 40.0])
    np.testing.assert_allclose(lookup(tex, [0.0, 0.5], "black", "clamp")[0], [5, 5, 5, 0.5])


def test_wrap_modes_apply_per_axis():
    tex = Texture(np.full((4, 4, 3), 0.5, np.float32))
    np.testing.assert_allclose(lookup(tex, [3.3, 0.5], "repeat", "black")[0], [0.5, 0.5, 0.5, 1.0])
    np.testing.assert_array_equal(lookup(tex, [0.5, 3.3], "repeat", "black")[0], [0, 0, 0, 0])


def test_use_metadata_without_file_opinion_means_black():
    tex = row_texture([10.0, 20.0, 30.0, 40.0])
    np.testing.assert_array_equal(
        lookup(tex, [-5.0, 0.5], "useMetadata", "clamp")[0], [0, 0, 0, 0]
    )


def test_use_metadata_follows_texture_wrap_metadata():
    tex = Texture(
        np.array([[[10.0], [20.0], [30.0], [40.0]]], np.float32), wrap_metadata=("repeat", "clamp")
    )
    assert lookup(tex, [1.125, 9.0], "useMetadata", "useMetadata")[0, 0] == pytest.approx(10.0)


def test_unknown_wrap_mode_is_an_input_error():
    with pytest.raises(InputError, match="wrap mode"):
        lookup(row_texture([1.0]), [0.5, 0.5], "wobble", "clamp")


def test_nan_and_infinite_st_read_as_zero(tex2x2):
    st = np.array([[np.nan, np.nan], [np.inf, -np.inf], [0.0, 0.0]])
    got = sample_texture(tex2x2, st, ZERO, ZERO, "repeat", "repeat")
    assert np.all(np.isfinite(got))
    np.testing.assert_array_equal(got[0], got[2])
    np.testing.assert_array_equal(got[1], got[2])


def test_huge_st_values_stay_finite(tex2x2):
    st = np.array([[1e30, -1e30], [3e8 + 0.25, 0.75]])
    for wrap in ("black", "clamp", "repeat", "mirror"):
        assert np.all(np.isfinite(sample_texture(tex2x2, st, ZERO, ZERO, wrap, wrap)))


# ---------------------------------------------------------------------------
# sample_texture: mip-mapping and anisotropy


def test_zero_derivatives_select_finest_level_bilinear():
    tex = Texture(checkerboard(16))
    st = np.array([texel_centre(3, 5, 16, 16)])
    assert sample_texture(tex, st, ZERO, ZERO, "repeat", "repeat")[0, 0] == tex.levels[0][5, 3, 0]


def test_checkerboard_with_whole_texture_footprint_reads_its_mean():
    tex = Texture(checkerboard(16))
    st = np.array([texel_centre(3, 5, 16, 16)])
    got = sample_texture(tex, st, np.array([1.0, 0.0]), np.array([0.0, 1.0]), "repeat", "repeat")
    assert got[0, 0] == pytest.approx(0.5, abs=1e-6)


def test_checkerboard_converges_to_mean_as_footprint_grows():
    tex = Texture(checkerboard(64))
    rng = np.random.default_rng(3)
    st = rng.random((200, 2))
    errors = []
    for texels in (1, 2, 4, 8, 16):
        d = texels / 64
        got = sample_texture(tex, st, np.array([d, 0.0]), np.array([0.0, d]), "repeat", "repeat")
        errors.append(np.abs(got[:, 0] - 0.5).max())
    assert errors[-1] < 1e-6
    assert all(later <= earlier + 1e-7 for earlier, later in zip(errors, errors[1:]))


def test_trilinear_blends_adjacent_levels_by_fractional_lod():
    tex = Texture(np.array([[1.0, 0.0], [0.0, 1.0]], np.float32))
    d = np.sqrt(2.0) / 2  # footprint of sqrt(2) texels: lod 0.5
    got = lookup(
        tex, texel_centre(0, 0, 2, 2), "repeat", "repeat", np.array([d, 0.0]), np.array([0.0, d])
    )
    assert got[0, 0] == pytest.approx(0.5 * 1.0 + 0.5 * 0.5, abs=1e-6)


def _stripes(n: int = 64) -> Texture:
    """Red alternates along s (columns), green along t (rows)."""
    cols = np.broadcast_to((np.arange(n) % 2)[None, :], (n, n))
    rows = np.broadcast_to((np.arange(n) % 2)[:, None], (n, n))
    return Texture(np.stack([cols, rows, np.zeros((n, n))], axis=-1).astype(np.float32))


def test_anisotropic_footprint_along_s_blurs_s_but_not_t():
    tex = _stripes()
    st = np.array([texel_centre(10, 21, 64, 64)])
    got = lookup(tex, st, "repeat", "repeat", np.array([8 / 64, 0.0]), np.array([0.0, 0.0]))[0]
    assert got[0] == pytest.approx(0.5, abs=1e-6)
    assert got[1] == tex.levels[0][21, 10, 1]


def test_anisotropic_footprint_along_t_blurs_t_but_not_s():
    tex = _stripes()
    st = np.array([texel_centre(10, 21, 64, 64)])
    got = lookup(tex, st, "repeat", "repeat", np.array([0.0, 0.0]), np.array([0.0, 8 / 64]))[0]
    assert got[0] == tex.levels[0][21, 10, 0]
    assert got[1] == pytest.approx(0.5, abs=1e-6)


def test_parallel_footprint_axes_form_a_line_along_their_direction():
    tex = _stripes()
    st = np.array([texel_centre(10, 21, 64, 64)])
    d = np.array([4 / 64, 0.0])  # both axes along s: a segment of length 4*sqrt(2) texels
    got = lookup(tex, st, "repeat", "repeat", d, d)[0]
    assert got[0] == pytest.approx(0.5, abs=0.05)
    assert got[1] == tex.levels[0][21, 10, 1]


def test_diagonal_footprint_blurs_along_its_major_axis_only():
    n = 64
    cols, rows = np.meshgrid(np.arange(n), np.arange(n))
    along = np.sin(2 * np.pi * (cols - rows) / 8)  # varies along st direction (1, 1)
    across = np.sin(2 * np.pi * (cols + rows) / 8)  # varies along st direction (1, -1)
    tex = Texture(np.stack([along, across, np.zeros((n, n))], axis=-1).astype(np.float32))
    st = np.array([texel_centre(10, 20, n, n)])
    got = lookup(tex, st, "repeat", "repeat", np.array([8 / n, 8 / n]), ZERO)[0]
    assert tex.levels[0][20, 10, 0] == pytest.approx(-1.0) and tex.levels[0][
        20, 10, 1
    ] == pytest.approx(-1.0)
    assert abs(got[0]) < 0.05  # a whole period along the footprint averages out
    assert got[1] < -0.5  # across it, only the mip level's own blur


def test_isotropic_footprint_of_same_size_blurs_both_axes():
    tex = _stripes()
    st = np.array([texel_centre(10, 21, 64, 64)])
    got = lookup(tex, st, "repeat", "repeat", np.array([8 / 64, 0.0]), np.array([0.0, 8 / 64]))[0]
    np.testing.assert_allclose(got[:2], [0.5, 0.5], atol=1e-6)


def test_anisotropy_limit_raises_lod_so_probes_cover_the_major_axis():
    tex = _stripes()
    st = np.array([texel_centre(10, 21, 64, 64)])
    dx = np.array([8 / 64, 0.0])
    # One probe must filter 8 texels on its own: level 3 blurs t as well.
    got = lookup(tex, st, "repeat", "repeat", dx, ZERO, max_anisotropy=1)[0]
    np.testing.assert_allclose(got[:2], [0.5, 0.5], atol=1e-6)


def test_infinite_derivatives_read_the_texture_mean():
    tex = Texture(checkerboard(8))
    got = lookup(
        tex, [0.3, 0.6], "repeat", "repeat", np.array([np.inf, 0.0]), np.array([0.0, np.inf])
    )
    assert got[0, 0] == pytest.approx(0.5, abs=1e-6)


def test_nan_derivatives_act_as_zero():
    tex = Texture(checkerboard(8))
    st = [texel_centre(2, 3, 8, 8)]
    nan = np.array([np.nan, np.nan])
    np.testing.assert_array_equal(
        lookup(tex, st, "repeat", "repeat", nan, nan), lookup(tex, st, "repeat", "repeat")
    )


def test_large_batches_match_small_batches_and_are_deterministic():
    tex = Texture(np.random.default_rng(4).random((32, 32, 4)).astype(np.float32))
    rng = np.random.default_rng(5)
    n = 70_000  # more than one internal chunk
    st = rng.random((n, 2)) * 3 - 1
    dx = rng.normal(size=(n, 2)) * 0.05
    dy = rng.normal(size=(n, 2)) * 0.02
    full = sample_texture(tex, st, dx, dy, "mirror", "repeat")
    assert full.dtype == np.float32 and full.shape == (n, 4)
    tail = slice(n - 50, n)
    np.testing.assert_array_equal(
        full[tail], sample_texture(tex, st[tail], dx[tail], dy[tail], "mirror", "repeat")
    )
    np.testing.assert_array_equal(full, sample_texture(tex, st, dx, dy, "mirror", "repeat"))


def test_st_of_any_batch_shape_gives_matching_rgba_shape(tex2x2):
    st = np.full((3, 5, 2), 0.25)
    got = sample_texture(tex2x2, st, ZERO, ZERO, "clamp", "clamp")
    assert got.shape == (3, 5, 4)
    np.testing.assert_array_equal(got[2, 4], lookup(tex2x2, [0.25, 0.25])[0])


def test_filtering_a_constant_texture_returns_the_constant():
    tex = Texture(np.full((7, 5, 4), 0.25, np.float32))
    rng = np.random.default_rng(6)
    st = rng.random((500, 2))
    got = sample_texture(
        tex, st, rng.normal(size=(500, 2)), rng.normal(size=(500, 2)), "clamp", "repeat"
    )
    np.testing.assert_allclose(got, 0.25, atol=1e-6)


# ---------------------------------------------------------------------------
# load_texture: PNG, JPEG, EXR


def test_8bit_rgb_png_auto_decodes_srgb(tmp_path):
    path = tmp_path / "c.png"
    Image.fromarray(np.full((2, 2, 3), 128, np.uint8)).save(path)
    tex = load_texture(str(path))
    np.testing.assert_allclose(
        tex.levels[0][0, 0], [0.2158605, 0.2158605, 0.2158605, 1.0], atol=1e-6
    )
    assert (tex.source_channels, tex.source_bit_depth) == (3, 8)


def test_raw_color_space_keeps_code_values(tmp_path):
    path = tmp_path / "c.png"
    Image.fromarray(np.full((2, 2, 3), 128, np.uint8)).save(path)
    np.testing.assert_allclose(
        load_texture(str(path), "raw").levels[0][0, 0, :3], 128 / 255, atol=1e-7
    )


def test_alpha_is_never_srgb_decoded(tmp_path):
    path = tmp_path / "a.png"
    Image.fromarray(np.full((2, 2, 4), 128, np.uint8), "RGBA").save(path)
    texel = load_texture(str(path), "sRGB").levels[0][0, 0]
    np.testing.assert_allclose(texel, [0.2158605, 0.2158605, 0.2158605, 128 / 255], atol=1e-6)


def test_8bit_grey_png_stays_raw_under_auto_but_decodes_when_srgb(tmp_path):
    path = tmp_path / "g.png"
    Image.fromarray(np.full((2, 2), 128, np.uint8), "L").save(path)
    np.testing.assert_allclose(
        load_texture(str(path)).levels[0][0, 0], [128 / 255] * 3 + [1.0], atol=1e-7
    )
    np.testing.assert_allclose(
        load_texture(str(path), "sRGB").levels[0][0, 0, :3], 0.2158605, atol=1e-6
    )


def test_8bit_grey_alpha_png_expands_grey_to_rgb_and_keeps_alpha(tmp_path):
    path = tmp_path / "la.png"
    img = np.zeros((1, 1, 2), np.uint8)
    img[0, 0] = (51, 204)
    Image.fromarray(img, "LA").save(path)
    tex = load_texture(str(path))
    np.testing.assert_allclose(tex.levels[0][0, 0], [0.2, 0.2, 0.2, 0.8], atol=1e-7)
    assert tex.source_channels == 2


def test_palette_png_reads_as_rgb(tmp_path):
    path = tmp_path / "p.png"
    Image.fromarray(np.full((2, 2, 3), (255, 0, 0), np.uint8)).convert("P").save(path)
    tex = load_texture(str(path))
    np.testing.assert_allclose(tex.levels[0][0, 0], [1, 0, 0, 1], atol=1e-7)


def test_16bit_grey_png_keeps_a_value_8_bits_cannot_represent(tmp_path):
    path = tmp_path / "g16.png"
    Image.fromarray(np.full((2, 3), 1000, np.uint16)).save(path)  # Pillow writes mode I;16
    tex = load_texture(str(path))
    assert tex.levels[0][0, 0, 0] == pytest.approx(1000 / 65535, abs=1e-8)
    assert tex.source_bit_depth == 16
    assert abs(round(1000 / 65535 * 255) / 255 - 1000 / 65535) > 1e-4  # 8 bits would lose it


@pytest.mark.parametrize("channels", [2, 3, 4])
def test_16bit_colour_png_round_trips_exactly(tmp_path, channels):
    rng = np.random.default_rng(channels)
    img = rng.integers(0, 65536, size=(5, 7, channels), dtype=np.uint16)
    img[0, 0, 0] = 1000
    path = tmp_path / f"c{channels}.png"
    write_png(path, img)
    tex = load_texture(str(path))
    expected = Texture(img.astype(np.float32) / 65535).levels[0]
    np.testing.assert_allclose(tex.levels[0], expected, atol=1e-7)
    assert (tex.source_channels, tex.source_bit_depth) == (channels, 16)


def test_16bit_rgb_png_stays_raw_under_auto(tmp_path):
    path = tmp_path / "c.png"
    write_png(path, np.full((1, 1, 3), 32768, np.uint16))
    assert load_texture(str(path)).levels[0][0, 0, 0] == pytest.approx(32768 / 65535, abs=1e-8)


@pytest.mark.parametrize("filters", [(0,), (1,), (2,), (3,), (4,), (0, 1, 2, 3, 4)], ids=str)
def test_16bit_png_decoder_undoes_every_filter_type(tmp_path, filters):
    img = np.random.default_rng(7).integers(0, 65536, size=(9, 11, 3), dtype=np.uint16)
    path = tmp_path / "f.png"
    write_png(path, img, filters=filters)
    decoded, depth = decode_png(path.read_bytes())
    assert depth == 16
    np.testing.assert_array_equal(decoded, img)


def test_16bit_png_decoder_reads_adam7_interlacing(tmp_path):
    img = np.random.default_rng(8).integers(0, 65536, size=(13, 10, 4), dtype=np.uint16)
    path = tmp_path / "i.png"
    write_png(path, img, filters=(4, 3, 1), interlace=True)
    np.testing.assert_array_equal(decode_png(path.read_bytes())[0], img)


@pytest.mark.parametrize("mode, channels", [("L", 1), ("LA", 2), ("RGB", 3), ("RGBA", 4)])
def test_png_decoder_agrees_with_pillow_on_pillow_written_8bit_files(tmp_path, mode, channels):
    rng = np.random.default_rng(9)
    img = rng.integers(0, 256, size=(23, 31, channels), dtype=np.uint8)
    img[:8] //= 16  # smoother rows make Pillow pick Sub/Up/Paeth filters
    path = tmp_path / "p.png"
    Image.fromarray(img[:, :, 0] if channels == 1 else img, mode).save(path)
    decoded, depth = decode_png(path.read_bytes())
    assert depth == 8
    np.testing.assert_array_equal(decoded, np.asarray(Image.open(path)).reshape(img.shape))


def test_jpeg_loads_as_8bit_srgb_rgb(tmp_path):
    path = tmp_path / "c.jpg"
    Image.fromarray(np.full((16, 16, 3), 200, np.uint8)).save(path, quality=95)
    tex = load_texture(str(path))
    assert (tex.source_channels, tex.source_bit_depth) == (3, 8)
    np.testing.assert_allclose(tex.levels[0][8, 8, :3], srgb_to_linear(200 / 255), atol=0.01)


def test_exr_half_rgba_reads_values_as_stored(tmp_path):
    img = np.array([[[3.5, 0.25, -1.0, 0.5], [0.0, 1.0, 2.0, 1.0]]], np.float16)
    path = tmp_path / "c.exr"
    write_exr(path, {"RGBA": img})
    tex = load_texture(str(path))
    np.testing.assert_array_equal(tex.levels[0], img.astype(np.float32))
    assert (tex.source_channels, tex.source_bit_depth, tex.wrap_metadata) == (4, 16, (None, None))


def test_exr_float_rgb_is_never_srgb_decoded_under_auto(tmp_path):
    path = tmp_path / "c.exr"
    write_exr(
        path,
        {
            "R": np.full((2, 2), 0.5, np.float32),
            "G": np.full((2, 2), 0.5, np.float32),
            "B": np.full((2, 2), 0.5, np.float32),
        },
    )
    tex = load_texture(str(path))
    np.testing.assert_array_equal(tex.levels[0][0, 0], [0.5, 0.5, 0.5, 1.0])
    assert tex.source_bit_depth == 32


def test_exr_luminance_only_expands_to_grey(tmp_path):
    path = tmp_path / "y.exr"
    write_exr(path, {"Y": np.full((2, 2), 0.75, np.float16)})
    tex = load_texture(str(path))
    np.testing.assert_array_equal(tex.levels[0][1, 1], [0.75, 0.75, 0.75, 1.0])
    assert tex.source_channels == 1


def test_exr_wrapmodes_header_becomes_wrap_metadata(tmp_path):
    path = tmp_path / "w.exr"
    img = np.array([[10.0, 20.0, 30.0, 40.0]], np.float32)
    write_exr(path, {"R": img, "G": img, "B": img}, {"wrapmodes": "clamp,periodic"})
    tex = load_texture(str(path))
    assert tex.wrap_metadata == ("clamp", "repeat")
    assert lookup(tex, [-3.0, 0.5], "useMetadata", "useMetadata")[0, 0] == pytest.approx(10.0)


def test_exr_without_colour_channels_is_an_input_error(tmp_path):
    path = tmp_path / "z.exr"
    write_exr(path, {"Z": np.ones((2, 2), np.float32)})
    with pytest.raises(InputError, match="no R, G, B, A or Y"):
        load_texture(str(path))


def test_missing_file_raises_input_error_naming_the_path(tmp_path):
    path = str(tmp_path / "nope.png")
    with pytest.raises(InputError) as info:
        load_texture(path)
    assert info.value.where == path
    assert path in str(info.value)


def test_corrupt_file_raises_input_error_naming_the_path(tmp_path):
    path = tmp_path / "bad.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    with pytest.raises(InputError) as info:
        load_texture(str(path))
    assert info.value.where == str(path)


def test_unknown_color_space_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="sourceColorSpace"):
        load_texture(str(tmp_path / "x.png"), "linear")


# ---------------------------------------------------------------------------
# TextureCache


def test_cache_warns_once_for_a_missing_texture_and_returns_none(tmp_path):
    cache = TextureCache()
    diag = Diagnostics()
    path = str(tmp_path / "missing.png")
    assert cache.get(path, "auto", diag) is None
    assert cache.get(path, "auto", diag) is None
    warnings = diag.by_category("missing-texture")
    assert len(warnings) == 1 and warnings[0].where == path


def test_cache_returns_the_same_texture_until_the_file_changes(tmp_path):
    path = tmp_path / "c.png"
    Image.fromarray(np.full((2, 2, 3), 10, np.uint8)).save(path)
    cache = TextureCache()
    diag = Diagnostics()
    first = cache.get(str(path), "raw", diag)
    assert cache.get(str(path), "raw", diag) is first
    Image.fromarray(np.full((2, 2, 3), 200, np.uint8)).save(path)
    stat = os.stat(path)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    second = cache.get(str(path), "raw", diag)
    assert second is not first
    assert second.levels[0][0, 0, 0] == pytest.approx(200 / 255)
    assert len(cache) == 1 and len(diag) == 0


def test_cache_keys_by_color_space(tmp_path):
    path = tmp_path / "c.png"
    Image.fromarray(np.full((2, 2, 3), 128, np.uint8)).save(path)
    cache = TextureCache()
    diag = Diagnostics()
    assert cache.get(str(path), "raw", diag) is not cache.get(str(path), "sRGB", diag)


def test_cache_evicts_least_recently_used_beyond_its_byte_budget(tmp_path):
    paths = []
    for i in range(3):
        paths.append(str(tmp_path / f"t{i}.png"))
        Image.fromarray(np.full((8, 8, 3), i, np.uint8)).save(paths[-1])
    one = load_texture(paths[0]).nbytes
    cache = TextureCache(max_bytes=2 * one)
    diag = Diagnostics()
    a = cache.get(paths[0], "auto", diag)
    cache.get(paths[1], "auto", diag)
    assert cache.get(paths[0], "auto", diag) is a  # touch: t1 is now least recent
    cache.get(paths[2], "auto", diag)
    assert len(cache) == 2 and cache.nbytes <= 2 * one
    assert cache.get(paths[0], "auto", diag) is a


# ---------------------------------------------------------------------------
# A uniform st (a constant or unauthored inputs:st)


def test_one_st_with_per_point_footprints_is_looked_up_at_every_point(tex2x2):
    # The interpreter hands a constant st over as one pair, its (zero)
    # footprints per point: each point reads the texel under that st.
    st = np.array(texel_centre(1, 0, 2, 2))
    got = sample_texture(tex2x2, st, np.zeros((3, 2)), np.zeros((3, 2)), "clamp", "clamp")
    np.testing.assert_array_equal(got, np.broadcast_to(tex2x2.levels[0][0, 1], (3, 4)))


def test_shading_points_look_a_uniform_st_up_for_each_point(tmp_path):
    from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

    path = tmp_path / "c.png"
    img = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3) * 20
    Image.fromarray(img).save(path)
    points = ShadingPoints(4, {}, ShadingServices())
    st = np.array(texel_centre(0, 1, 2, 2), np.float32)  # bottom-left texel
    got = points.texture(str(path), st, np.zeros((4, 2)), np.zeros((4, 2)), "clamp", "clamp",
                         "raw")
    expected = np.append(img[1, 0] / np.float32(255.0), 1.0).astype(np.float32)
    np.testing.assert_array_equal(got, np.broadcast_to(expected, (4, 4)))


# ---------------------------------------------------------------------------
# Memory policy: the pixel guard, the resident budget, banded building


def chain_sizes(h: int, w: int) -> list[tuple[int, int]]:
    sizes = [(h, w)]
    while sizes[-1] != (1, 1):
        sizes.append((max(1, sizes[-1][0] // 2), max(1, sizes[-1][1] // 2)))
    return sizes


def test_a_texture_holds_only_the_levels_within_its_texel_budget():
    img = np.random.default_rng(3).random((16, 12, 3)).astype(np.float32)
    whole = Texture(img)
    held = Texture(img, max_texels=8 * 6)  # 16 x 12 = 192 texels do not fit, 8 x 6 do
    assert held.base_level == 1 and held.level_count == len(whole.levels)
    assert (held.width, held.height) == (12, 16)  # footprints still in level-0 texels
    assert len(held.levels) == len(whole.levels) - 1
    for mine, full in zip(held.levels, whole.levels[1:]):
        np.testing.assert_array_equal(mine, full)
    assert held.nbytes == 16 * sum(h * w for h, w in chain_sizes(16, 12)[1:])


@pytest.mark.parametrize("shape", [(13, 7), (9, 16), (1, 11), (17, 1), (6, 6)])
def test_a_chain_built_from_two_row_bands_is_bitwise_the_whole_image_chain(
        monkeypatch, shape):
    img = np.random.default_rng(4).random(shape + (4,)).astype(np.float32)
    whole = Texture(img)  # one band: these images are far below _BAND_TEXELS
    monkeypatch.setattr(textures, "_BAND_TEXELS", 1)  # two rows a band
    # Every budget: each level in turn arrives through the finer, transient ones.
    for h, w in chain_sizes(*shape):
        held = Texture(img, max_texels=h * w)
        assert held.levels[0].shape[:2] == (h, w)
        for mine, full in zip(held.levels, whole.levels[held.base_level:]):
            np.testing.assert_array_equal(mine, full)


def write_kind(path, kind: str):
    rng = np.random.default_rng(5)
    if kind == "exr":
        plane = rng.random((7, 10)).astype(np.float16)
        write_exr(path, {"R": plane, "G": plane * 2, "A": plane / 2})
    elif kind == "rgb16":
        write_png(path, rng.integers(0, 65536, (7, 10, 3), dtype=np.uint16))
    elif kind == "palette":
        im = Image.fromarray(rng.integers(0, 4, (7, 10), dtype=np.uint8), "P")
        im.putpalette([0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255] + [0] * 756)
        im.save(path, transparency=2)
    else:
        channels = {"grey": 1, "grey_alpha": 2, "rgb": 3, "rgba": 4}[kind]
        img = rng.integers(0, 256, (7, 10, channels), dtype=np.uint8)
        Image.fromarray(img[:, :, 0] if channels == 1 else img).save(path)


@pytest.mark.parametrize("kind", ["grey", "grey_alpha", "rgb", "rgba", "palette", "rgb16", "exr"])
def test_files_decode_to_the_same_texture_in_bands_as_whole(tmp_path, monkeypatch, kind):
    path = str(tmp_path / ("t.exr" if kind == "exr" else "t.png"))
    write_kind(path, kind)
    whole = load_texture(path)
    monkeypatch.setattr(textures, "_BAND_TEXELS", 1)
    banded = load_texture(path)
    for a, b in zip(whole.levels, banded.levels, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_pixel_guard_refuses_a_file_by_its_header_before_decoding(tmp_path, monkeypatch):
    path = tmp_path / "big.png"
    Image.fromarray(np.zeros((12, 10, 3), np.uint8)).save(path)

    def decode(self):
        raise AssertionError("a refused file was decoded")

    monkeypatch.setattr(textures._PillowFile, "decode", decode)
    with pytest.raises(InputError, match="10 x 12 = 120 pixels") as info:
        load_texture(str(path), max_pixels=119)
    assert info.value.where == str(path) and "MAX_TEXTURE_PIXELS" in info.value.message
    monkeypatch.setattr(textures, "MAX_TEXTURE_PIXELS", 119)
    with pytest.raises(InputError, match="10 x 12"):
        textures.probe_texture(str(path))
    monkeypatch.setattr(textures, "MAX_TEXTURE_PIXELS", 120)
    assert textures.probe_texture(str(path)).pixels == 120


def test_a_texture_over_pillows_own_limit_loads_when_ours_admits_it(tmp_path, monkeypatch):
    from PIL import Image as PillowImage

    path = tmp_path / "t.png"
    img = np.random.default_rng(6).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    Image.fromarray(img).save(path)
    monkeypatch.setattr(PillowImage, "MAX_IMAGE_PIXELS", 10)  # 64 > 2 x 10: Pillow refuses
    tex = load_texture(str(path), "raw")
    np.testing.assert_array_equal(tex.levels[0][:, :, :3], img / np.float32(255.0))
    assert PillowImage.MAX_IMAGE_PIXELS == 10  # Pillow's setting is left as it was


def test_a_lookup_finer_than_the_held_levels_reads_the_finest_held_and_says_so(tmp_path):
    from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

    path = str(tmp_path / "t.png")
    Image.fromarray(np.random.default_rng(7).integers(0, 256, (8, 8, 3), np.uint8)).save(path)
    diagnostics = Diagnostics()
    services = ShadingServices(textures=TextureCache(max_texels=16), diagnostics=diagnostics)
    points = ShadingPoints(1, {}, services)
    st = np.array([texel_centre(1, 2, 4, 4)], np.float32)  # a texel centre of the 4 x 4 level
    two_texels = np.array([[2 / 8, 0.0]]), np.array([[0.0, 2 / 8]])
    points.texture(path, st, *two_texels, "clamp", "clamp", "raw")  # wants level 1: held
    assert diagnostics.by_category("texture-reduced") == []
    got = points.texture(path, st, np.zeros((1, 2)), np.zeros((1, 2)), "clamp", "clamp", "raw")
    held = services.textures.get(path, "raw", diagnostics)
    assert held.base_level == 1
    np.testing.assert_array_equal(got[0], held.levels[0][2, 1])
    [warning] = diagnostics.by_category("texture-reduced")
    assert warning.where == path and "8 x 8" in warning.message and "4 x 4" in warning.message


def test_loading_a_large_texture_never_holds_a_float_copy_of_it(tmp_path, monkeypatch):
    import tracemalloc

    size = 2048  # a realistic texture; its float32 RGBA copy would be 64 MiB
    path = tmp_path / "large.png"
    ramp = np.linspace(0, 255, size, dtype=np.float32)
    img = np.stack(np.broadcast_arrays(ramp[None, :], ramp[:, None], ramp[None, ::-1]), axis=-1)
    Image.fromarray(img.astype(np.uint8)).save(path, compress_level=1)
    monkeypatch.setattr(textures, "_BAND_TEXELS", 1 << 16)  # 32-row bands, 1 MiB each
    tracemalloc.start()
    try:
        tex = load_texture(str(path), max_texels=256 * 256)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_float_copy = size * size * 16
    assert tex.base_level == 3  # 2048 / 2^3 = 256
    assert tex.nbytes == 16 * sum(h * w for h, w in chain_sizes(size, size)[3:])
    assert peak < one_float_copy / 4  # what is held plus a few bands, never the image


@pytest.mark.parametrize("make", ["truncated", "bad_crc", "not_an_image", "exr_no_colour"])
def test_a_probe_raises_the_error_loading_raises(tmp_path, make):
    path = tmp_path / ("t.exr" if make.startswith("exr") else "t.png")
    if make == "exr_no_colour":
        write_exr(path, {"Z": np.ones((2, 2), np.float32)})
    elif make == "not_an_image":
        path.write_text("not an image")
    else:
        Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(path)
        data = bytearray(path.read_bytes())
        if make == "truncated":
            data = data[:-20]
        else:
            data[40] ^= 0xFF  # inside IDAT: its CRC no longer matches
        path.write_bytes(bytes(data))
    with pytest.raises(InputError) as probed:
        textures.probe_texture(str(path))
    with pytest.raises(InputError) as loaded:
        load_texture(str(path))
    assert probed.value.where == loaded.value.where == str(path)
    assert probed.value.message == loaded.value.message


def test_a_probe_finds_a_truncated_jpeg(tmp_path):
    path = tmp_path / "t.jpg"
    Image.fromarray(np.random.default_rng(8).integers(0, 256, (64, 64, 3), np.uint8)).save(path)
    path.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(InputError, match="cannot read texture"):
        textures.probe_texture(str(path))
    with pytest.raises(InputError, match="cannot read texture"):
        load_texture(str(path))


# ---------------------------------------------------------------------------
# dependency rule


def test_module_imports_neither_pxr_nor_other_lightspeed_packages():
    code = (
        "import sys, lightspeed.specialize.textures\n"
        "bad = [m for m in sys.modules if m.split('.')[0] == 'pxr'"
        " or m.split('.')[:2] in (['lightspeed', 'delegate'], ['lightspeed', 'bake'], ['lightspeed', 'graph'])]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
