"""The stage render test plugin pipelines use (`lightspeed_stage_render`,
`pytest --lightspeed-update-baselines`) fails beyond its thresholds and
passes within them.

The thresholds are idiff's, checked first on images whose differences are
known by construction; then a real pytest session (pytester, in a
subprocess, with the plugin loaded through its installed entry point)
writes a baseline for a small stage, passes against it, fails when a light
changes, and passes again when the thresholds allow that change.
"""
from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd

from lightspeed.stage_render_testing import compare_images, flip_mean_error

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

pytest_plugins = ["pytester"]


def _known_difference(pixels: int = 100, off: int = 3, by: float = 0.05):
    baseline = np.full((10, pixels // 10, 4), 0.5, np.float32)
    result = baseline.copy()
    result.reshape(-1, 4)[:off, 1] += by
    return result, baseline


def test_a_pixel_fails_when_any_channel_differs_by_more_than_fail():
    result, baseline = _known_difference()
    assert compare_images(result, baseline, fail=0.06).failed_pixels == 0
    comparison = compare_images(result, baseline, fail=0.01)
    assert comparison.failed_pixels == 3 and not comparison.passed
    assert comparison.max_error == pytest.approx(0.05, rel=1e-5)
    assert comparison.worst_pixel == (0, 0)


def test_the_image_fails_past_the_fail_percent_or_a_hard_fail():
    result, baseline = _known_difference()  # 3% of the pixels off by 0.05
    assert not compare_images(result, baseline, fail=0.01, fail_percent=2.0).passed
    assert compare_images(result, baseline, fail=0.01, fail_percent=5.0).passed
    assert not compare_images(result, baseline, fail=0.01, fail_percent=5.0,
                              hard_fail=0.04).passed
    warned = compare_images(result, baseline, fail=0.1, warn=0.01)
    assert warned.passed and warned.warned_pixels == 3


def test_nan_and_a_different_size_always_fail():
    result, baseline = _known_difference(off=0)
    result[0, 0, 0] = np.nan
    assert not compare_images(result, baseline, fail=1.0, fail_percent=50.0).passed
    assert "baseline" in compare_images(result[:5], baseline, fail=1.0).why


def test_flip_is_zero_for_equal_images_and_grows_with_the_difference():
    result, baseline = _known_difference(off=0)
    rng = np.random.default_rng(3)
    baseline[..., :3] = rng.uniform(0.1, 1.0, baseline[..., :3].shape)
    assert flip_mean_error(baseline, baseline) == pytest.approx(0.0, abs=1e-6)
    slightly = flip_mean_error(baseline * 1.05, baseline)
    assert 0.0 < slightly < flip_mean_error(baseline * 2.0, baseline)


INNER_TEST = """
def test_shot(lightspeed_stage_render):
    lightspeed_stage_render({stage!r}, "baselines/shot.exr", level="final",
                            settings={{"lightspeed:samples": 1}}, fail={fail}, fail_percent=1.0)
"""


@pytest.fixture
def small_stage(tmp_path):
    stage = new_stage(tmp_path / "shot.usda")
    add_top_camera(stage, 3.0, (16, 12))
    add_quad(stage, "/World/Ground", 2.0, material=lambert_material(stage, "/World/Looks/Matte"))
    add_light(stage, "sphere", "/World/Lights/Bulb", translate=(0.3, 0.2, 2.0), intensity=5.0,
              radius=0.2)
    stage.GetRootLayer().Save()
    return tmp_path / "shot.usda"


def test_baselines_are_written_then_compared(pytester, small_stage):
    pytester.makepyfile(test_shot=INNER_TEST.format(stage=str(small_stage), fail=0.002))
    written = pytester.runpytest_subprocess("--lightspeed-update-baselines")
    written.assert_outcomes(passed=1)
    assert (pytester.path / "baselines" / "shot.exr").is_file()
    pytester.runpytest_subprocess().assert_outcomes(passed=1)

    stage = Usd.Stage.Open(str(small_stage))
    stage.GetAttributeAtPath("/World/Lights/Bulb.inputs:intensity").Set(7.5)
    stage.GetRootLayer().Save()
    failed = pytester.runpytest_subprocess()
    failed.assert_outcomes(failed=1)
    failed.stdout.fnmatch_lines(["*differ by more than 0.002*"])

    pytester.makepyfile(test_shot=INNER_TEST.format(stage=str(small_stage), fail=10.0))
    pytester.runpytest_subprocess().assert_outcomes(passed=1)


def test_a_missing_baseline_fails_and_says_how_to_write_it(pytester, small_stage):
    pytester.makepyfile(test_shot=INNER_TEST.format(stage=str(small_stage), fail=0.002))
    result = pytester.runpytest_subprocess()
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*no baseline; run pytest --lightspeed-update-baselines*"])
