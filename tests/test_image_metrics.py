"""Fidelity metrics of an image against a reference (`lightspeed.image_metrics`)
and `lightspeed compare`: each metric against values derived by hand on small
synthetic images, NaN/Inf handling, the heat map's colour scale, and the
command's JSON contract and errors."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from lightspeed.bake.image_output import write_exr
from lightspeed.bake.reference_render import RenderResult
from lightspeed.cli import main
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.image_metrics import (HEATMAP_FULL_SCALE_PERCENT, error_heatmap, flip_available,
                                      image_error, read_exr_rgb)

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

METRIC_KEYS = {"mean_abs_error_percent", "max_abs_error_percent", "relative_mse",
               "fraction_over_1_255", "flip", "pixels", "non_finite_pixels", "reference_max"}
needs_flip = pytest.mark.skipif(not flip_available(), reason="flip-evaluator is not installed")


def ramp(height: int = 6, width: int = 8, peak: float = 2.0) -> np.ndarray:
    """A reference whose values rise evenly from 0 to ``peak`` (its max), in
    steps of peak / (h*w*3 - 1)."""
    return np.linspace(0.0, peak, height * width * 3).reshape(height, width, 3)


def binary_ramp(height: int = 6, width: int = 8) -> np.ndarray:
    """A reference of max 2 whose values are multiples of 1/64: exact in
    float32, so an EXR round trip keeps the hand-derived values exact."""
    steps = np.arange(height * width * 3) % 129  # 0..128
    image = (steps / 64.0).reshape(height, width, 3)
    image[0, 0, 0] = 2.0
    return image


def write_rgb_exr(path: Path, rgb: np.ndarray) -> str:
    """``rgb`` as the beauty of a `lightspeed render`-style multi-part EXR."""
    h, w = rgb.shape[:2]
    beauty = np.concatenate([rgb, np.ones((h, w, 1))], axis=-1).astype(np.float32)
    result = RenderResult(width=w, height=h, beauty=beauty, depth=np.ones((h, w), np.float32),
                          normal=np.zeros((h, w, 3), np.float32),
                          prim_id=np.zeros((h, w), np.uint32), lights={})
    # NaN test images are written on purpose: the writer's report goes to a
    # Diagnostics of its own instead of a Python warning.
    write_exr(result, str(path), diagnostics=Diagnostics())
    return str(path)


def compare_json(capsys, *args) -> tuple[int, dict]:
    code = main(["compare", *map(str, args), "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, "exactly one JSON object on stdout"
    return code, json.loads(out[0])


def compare_error(capsys, *args) -> tuple[int, str]:
    code = main(["compare", *map(str, args)])
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1, err
    return code, err[0]


# ----------------------------------------------------------------- metrics

def test_a_constant_offset_is_that_offset_in_percent_of_the_reference_max():
    reference = ramp(peak=2.0)
    for offset in (0.01, -0.01):
        error = image_error(reference + offset, reference)
        # |0.01| / 2 = 0.5% at every pixel and channel.
        assert error["mean_abs_error_percent"] == pytest.approx(0.5, rel=1e-9)
        assert error["max_abs_error_percent"] == pytest.approx(0.5, rel=1e-9)
        assert error["reference_max"] == 2.0


def test_the_mean_averages_over_pixels_and_channels_and_the_max_is_the_worst_value():
    reference = ramp(peak=2.0)
    image = reference.copy()
    image[4, 5, 2] += 0.3
    error = image_error(image, reference)
    samples = 6 * 8 * 3
    assert error["mean_abs_error_percent"] == pytest.approx(0.3 / samples / 2.0 * 100, rel=1e-9)
    assert error["max_abs_error_percent"] == pytest.approx(0.3 / 2.0 * 100, rel=1e-9)


def test_one_pixel_over_one_code_value_out_of_n_is_a_fraction_of_one_over_n():
    reference = ramp()
    image = reference.copy()
    delta = 1e-6
    image[2, 3, 1] += 1 / 255 + delta   # fails: over one 8-bit code value
    image[4, 6, 0] -= 1 / 255 - delta   # passes: just under it
    error = image_error(image, reference)
    assert error["pixels"] == 48
    assert error["fraction_over_1_255"] == pytest.approx(1 / 48, abs=0)


def test_the_relative_mse_of_a_scaled_image_is_the_scale_change_squared():
    reference = ramp()
    for k in (0.1, -0.25):
        # sum(((1+k)R - R)^2) / sum(R^2) = k^2
        assert image_error((1 + k) * reference, reference)["relative_mse"] == \
            pytest.approx(k * k, rel=1e-9)


def test_alpha_is_ignored():
    reference = np.concatenate([ramp(), np.ones((6, 8, 1))], axis=-1)
    image = reference.copy()
    image[..., 3] = 0.0
    error = image_error(image, reference)
    assert error["max_abs_error_percent"] == 0.0 and error["relative_mse"] == 0.0


def test_identical_images_score_zero_on_every_metric():
    reference = ramp()
    error = image_error(reference.copy(), reference)
    assert set(error) == METRIC_KEYS
    assert error["mean_abs_error_percent"] == 0.0
    assert error["max_abs_error_percent"] == 0.0
    assert error["relative_mse"] == 0.0
    assert error["fraction_over_1_255"] == 0.0
    assert error["non_finite_pixels"] == 0
    assert error["flip"] == (0.0 if flip_available() else None)


@needs_flip
def test_flip_is_positive_for_a_different_image_and_grows_with_the_difference():
    reference = ramp(16, 16)
    small = image_error(reference * 1.05, reference)["flip"]
    large = image_error(reference * 1.5, reference)["flip"]
    assert 0.0 < small < large


@pytest.mark.parametrize("bad_value", [math.nan, math.inf, -math.inf])
def test_a_nan_or_infinite_pixel_in_the_image_is_counted_and_fails_every_metric(bad_value):
    reference = ramp()
    image = reference.copy()
    image[1, 2, 0] = bad_value
    error = image_error(image, reference)
    assert error["non_finite_pixels"] == 1
    assert error["fraction_over_1_255"] == pytest.approx(1 / 48, abs=0)  # the only differing one
    assert error["mean_abs_error_percent"] == math.inf
    assert error["max_abs_error_percent"] == math.inf
    assert error["relative_mse"] == math.inf
    assert error["flip"] == (math.inf if flip_available() else None)


def test_a_reference_with_a_nan_pixel_is_refused_naming_the_pixel():
    reference = ramp()
    reference[3, 5, 1] = math.nan
    with pytest.raises(ValueError, match=r"1 NaN or infinite pixels, the first at x=5, y=3"):
        image_error(ramp(), reference)


def test_a_black_reference_normalises_by_one_and_divides_nothing_by_zero():
    reference = np.zeros((4, 4, 3))
    with np.errstate(all="raise"):
        error = image_error(reference + 0.01, reference)
    # Percent of 1.0: 0.01 -> 1%; relative MSE over a unit energy: 48 values of 0.01^2.
    assert error["mean_abs_error_percent"] == pytest.approx(1.0, rel=1e-9)
    assert error["max_abs_error_percent"] == pytest.approx(1.0, rel=1e-9)
    assert error["relative_mse"] == pytest.approx(48 * 1e-4, rel=1e-9)
    assert error["reference_max"] == 0.0
    assert error["flip"] is None  # HDR-FLIP has no exposure range for a black reference


def test_images_of_different_sizes_are_refused():
    with pytest.raises(ValueError, match="8x6.*8x5"):
        image_error(ramp(6, 8), ramp(5, 8))


# ---------------------------------------------------------------- heat map

def test_the_heat_map_follows_its_stated_colour_scale():
    # Reference max 2, so the full scale (10%) is an error of 0.2.
    reference = np.zeros((1, 9, 3))
    reference[0, 0] = 2.0
    errors = [0.0, 0.01, 0.05, 0.1, 0.15, 0.2, 0.4, 0.0, math.nan]
    assert HEATMAP_FULL_SCALE_PERCENT == 10.0
    image = reference.copy()
    image[0, :, 1] += errors                   # only the green channel: the max channel
    image[0, 7, 0] -= 0.1                      # a negative error counts by its magnitude
    heat = error_heatmap(image, reference)
    assert heat.shape == (1, 9, 3) and heat.dtype == np.uint8
    expected = [(0, 0, 0),        # 0%: black
                (0, 0, 51),       # 0.5%: a fifth of the way to blue
                (0, 0, 255),      # 2.5%: blue
                (255, 0, 0),      # 5%: red
                (255, 255, 0),    # 7.5%: yellow
                (255, 255, 255),  # 10%: white
                (255, 255, 255),  # 20%: clipped to white
                (255, 0, 0),      # |-0.1| = 5%: red
                (255, 0, 255)]    # NaN: magenta
    assert [tuple(int(v) for v in p) for p in heat[0]] == expected


# --------------------------------------------------------------- EXR input

def test_the_beauty_part_is_read_from_a_multi_part_exr_whichever_part_comes_first(tmp_path):
    rgb = binary_ramp(3, 4).astype(np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    parts = [OpenEXR.Part(dict(header), {"Z": np.ones((3, 4), np.float32)}, name="depth"),
             OpenEXR.Part(dict(header), {c: np.ascontiguousarray(rgb[..., i])
                                         for i, c in enumerate("RGB")}, name="beauty")]
    OpenEXR.File(parts).write(str(tmp_path / "depth_first.exr"))
    np.testing.assert_array_equal(read_exr_rgb(str(tmp_path / "depth_first.exr")), rgb)
    written = read_exr_rgb(write_rgb_exr(tmp_path / "render.exr", rgb))
    assert written.shape == (3, 4, 4)
    np.testing.assert_array_equal(written[..., :3], rgb)


# ------------------------------------------------------------------ the CLI

def test_compare_json_has_every_metric_and_writes_the_heat_map(tmp_path, capsys):
    reference = binary_ramp(6, 8)
    image = reference + 1 / 128  # exact in float32
    heatmap = tmp_path / "maps" / "error.png"
    code, report = compare_json(capsys, write_rgb_exr(tmp_path / "preview.exr", image),
                                write_rgb_exr(tmp_path / "reference.exr", reference),
                                "--heatmap", heatmap)
    assert code == 0 and report["ok"] is True and report["seconds"] >= 0
    assert METRIC_KEYS | {"finite", "first_non_finite_pixel", "resolution", "image",
                          "reference", "heatmap", "outputs", "warnings"} <= set(report)
    # (1/128) / 2 = 0.390625% everywhere; every pixel is over 1/255.
    assert report["mean_abs_error_percent"] == pytest.approx(0.390625, rel=1e-12)
    assert report["max_abs_error_percent"] == pytest.approx(0.390625, rel=1e-12)
    assert report["fraction_over_1_255"] == 1.0
    assert report["relative_mse"] == pytest.approx(48 * 3 / 128 ** 2 / np.sum(reference ** 2),
                                                   rel=1e-9)
    assert report["reference_max"] == 2.0 and report["pixels"] == 48
    assert report["finite"] is True and report["first_non_finite_pixel"] is None
    assert report["resolution"] == [8, 6]
    assert report["outputs"] == [str(heatmap)] and report["heatmap"] == str(heatmap)
    with Image.open(heatmap) as png:
        assert png.size == (8, 6) and png.mode == "RGB"
    assert not [p for p in heatmap.parent.iterdir() if p.name != "error.png"], "no temporaries"


def test_compare_prints_a_table_of_the_metrics(tmp_path, capsys):
    reference = write_rgb_exr(tmp_path / "reference.exr", binary_ramp())
    assert main(["compare", reference, reference]) == 0
    out = capsys.readouterr().out
    for row in ("mean abs error", "max abs error", "relative MSE", "pixels over 1/255",
                "mean HDR-FLIP", "NaN/Inf pixels"):
        assert row in out


def test_compare_reports_a_nan_pixel_of_the_image_and_counts_it_as_failing(tmp_path, capsys):
    reference = binary_ramp(6, 8)
    image = reference.copy()
    image[4, 7, 2] = math.nan
    heatmap = tmp_path / "heat.png"
    code, report = compare_json(capsys, write_rgb_exr(tmp_path / "preview.exr", image),
                                write_rgb_exr(tmp_path / "reference.exr", reference),
                                "--heatmap", heatmap)
    assert code == 0 and report["ok"] is True
    assert report["finite"] is False and report["non_finite_pixels"] == 1
    assert report["first_non_finite_pixel"] == [7, 4]
    assert report["fraction_over_1_255"] == pytest.approx(1 / 48, abs=0)
    assert report["max_abs_error_percent"] is None  # infinite: JSON has no infinity
    assert report["mean_abs_error_percent"] is None
    assert any("preview.exr" in w and "1 NaN or infinite pixels" in w and "x=7, y=4" in w
               for w in report["warnings"])
    with Image.open(heatmap) as png:
        assert png.getpixel((7, 4)) == (255, 0, 255)


def test_compare_refuses_a_reference_with_a_nan_naming_it_and_the_pixel(tmp_path, capsys):
    reference = binary_ramp()
    image = write_rgb_exr(tmp_path / "preview.exr", reference)
    reference[2, 3, 0] = math.inf
    reference[5, 1, 1] = math.nan
    ref_path = write_rgb_exr(tmp_path / "reference.exr", reference)
    code, line = compare_error(capsys, image, ref_path)
    assert code == 1
    assert ref_path in line and "2 NaN or infinite pixels" in line and "x=3, y=2" in line


def test_compare_of_a_missing_file_exits_1_naming_it(tmp_path, capsys):
    present = write_rgb_exr(tmp_path / "present.exr", binary_ramp())
    missing = str(tmp_path / "missing.exr")
    for args in ((missing, present), (present, missing)):
        code, line = compare_error(capsys, *args)
        assert code == 1 and missing in line
    code, report = compare_json(capsys, missing, present)
    assert code == 1 and report["ok"] is False and missing in report["error"]


def test_compare_of_images_of_different_sizes_exits_1_naming_both(tmp_path, capsys):
    image = write_rgb_exr(tmp_path / "small.exr", binary_ramp(4, 8))
    reference = write_rgb_exr(tmp_path / "large.exr", binary_ramp(6, 8))
    code, line = compare_error(capsys, image, reference)
    assert code == 1 and image in line and reference in line and "8x4" in line and "8x6" in line


def test_compare_of_a_file_that_is_not_an_rgb_exr_exits_1_naming_it(tmp_path, capsys):
    reference = write_rgb_exr(tmp_path / "reference.exr", binary_ramp(2, 2))
    text = tmp_path / "notes.exr"
    text.write_text("not an image")
    depth = tmp_path / "depth.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"Z": np.ones((2, 2), np.float32)}).write(str(depth))
    for bad in (text, depth):
        code, line = compare_error(capsys, bad, reference)
        assert code == 1 and str(bad) in line


def test_compare_against_a_black_reference_warns_and_uses_percent_of_one(tmp_path, capsys):
    reference = np.zeros((4, 4, 3))
    code, report = compare_json(capsys, write_rgb_exr(tmp_path / "image.exr", reference + 0.25),
                                write_rgb_exr(tmp_path / "black.exr", reference))
    assert code == 0
    assert report["mean_abs_error_percent"] == pytest.approx(25.0, rel=1e-12)  # 0.25 of 1.0
    assert any("black.exr" in w and "of 1.0" in w for w in report["warnings"])
    assert report["flip"] is None


def test_a_real_render_compared_with_itself_scores_zero(tmp_path, capsys):
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 2.0, (16, 16))
    add_quad(stage, "/World/Ground", 5.0, material=lambert_material(stage, "/World/Looks/G"))
    add_light(stage, "distant", "/World/Sun", (0, 0, 5), angle=0.0, intensity=math.pi,
              specular=0.0)
    stage.Save()
    exr = tmp_path / "frame.exr"
    assert main(["render", str(tmp_path / "shot.usda"), "--res", "16x16", "--samples", "1",
                 "--out", str(exr), "--json"]) == 0
    capsys.readouterr()
    code, report = compare_json(capsys, exr, exr)
    assert code == 0 and report["resolution"] == [16, 16]
    assert report["reference_max"] > 0  # the lit ground: a real comparison, not a black one
    for key in ("mean_abs_error_percent", "max_abs_error_percent", "relative_mse",
                "fraction_over_1_255", "non_finite_pixels"):
        assert report[key] == 0, key
    assert report["flip"] == (0.0 if flip_available() else None)
