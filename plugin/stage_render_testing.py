"""Stage render tests for pipelines: a pytest plugin shipped with the package.

A studio puts its shots under test the way renderer teams do with `idiff`:
render the stage, compare to a baseline EXR, fail beyond thresholds.  The
plugin registers through the ``pytest11`` entry point, so installing the
package is enough::

    def test_hero_shot(lightspeed_stage_render):
        lightspeed_stage_render("shots/hero.usda", "baselines/hero.exr",
                                level="final", fail=0.01, fail_percent=0.5)

``pytest --lightspeed-update-baselines`` writes the baselines instead of
comparing (and reports each as written).  The render goes through the render
delegate as any Hydra host would drive it (`UsdSceneDelegate`, a render pass
executed until converged at ``level``), with its bake kept next to the
stage, so a second run reuses it.

Thresholds follow `idiff`: a pixel *fails* when any channel differs by more
than ``fail``; the test fails when more than ``fail_percent`` percent of the
pixels fail, or when any pixel differs by more than ``hard_fail``.  A pixel
over ``warn`` is counted and reported.  With ``flip`` set, the mean HDR-FLIP
error (NVIDIA's perceptual metric, the optional ``flip-evaluator`` package)
must also stay at or below it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from lightspeed.image_metrics import flip_mean_error, read_exr_rgba  # noqa: F401 (API)

UPDATE_OPTION = "--lightspeed-update-baselines"


@dataclass(frozen=True)
class ImageComparison:
    """The outcome of comparing an image to its baseline."""

    passed: bool
    pixels: int
    failed_pixels: int
    warned_pixels: int
    max_error: float
    mean_error: float
    worst_pixel: tuple[int, int]  # (x, y)
    why: str

    @property
    def failed_percent(self) -> float:
        return 100.0 * self.failed_pixels / max(self.pixels, 1)


def compare_images(result: np.ndarray, baseline: np.ndarray, *, fail: float = 1e-3,
                   fail_percent: float = 0.0, hard_fail: float = np.inf,
                   warn: float | None = None) -> ImageComparison:
    """``result`` against ``baseline``, both (h, w[, c]), with idiff's
    thresholds (absolute per-channel differences)."""
    result = np.asarray(result, np.float64)
    baseline = np.asarray(baseline, np.float64)
    if result.shape != baseline.shape:
        return ImageComparison(False, 0, 0, 0, np.inf, np.inf, (0, 0),
                               f"the image is {result.shape}, the baseline {baseline.shape}")
    error = np.abs(result - baseline)
    error = np.where(np.isnan(error), np.inf, error)  # a NaN on either side fails
    per_pixel = error.reshape(error.shape[0], error.shape[1], -1).max(axis=-1)
    failed = int(np.count_nonzero(per_pixel > fail))
    warned = int(np.count_nonzero(per_pixel > (fail if warn is None else warn)))
    worst = np.unravel_index(int(np.argmax(per_pixel)), per_pixel.shape)
    max_error = float(per_pixel.max()) if per_pixel.size else 0.0
    mean_error = float(error.mean()) if error.size else 0.0
    percent = 100.0 * failed / max(per_pixel.size, 1)
    reasons = []
    if percent > fail_percent:
        reasons.append(f"{failed} pixels ({percent:.3f}%) differ by more than {fail:g} "
                       f"(allowed {fail_percent:g}%)")
    if not np.isfinite(max_error):
        reasons.append(f"pixel {worst[1]},{worst[0]} is NaN or infinite on one side")
    elif max_error > hard_fail:
        reasons.append(f"pixel {worst[1]},{worst[0]} differs by {max_error:g} "
                       f"(hard fail {hard_fail:g})")
    return ImageComparison(not reasons, int(per_pixel.size), failed, warned, max_error,
                           mean_error, (int(worst[1]), int(worst[0])),
                           "; ".join(reasons) or "within thresholds")


def render_stage(stage_path: str, *, level: str = "final", aov: str = "color",
                 settings: dict[str, Any] | None = None, camera: str | None = None,
                 max_executions: int = 100000) -> np.ndarray:
    """The stage rendered through the render delegate, converged at ``level``."""
    import time

    from lightspeed.delegate.render_buffer import RenderBuffer
    from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
    from lightspeed.delegate.render_pass import AovBinding
    from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

    options = {"lightspeed:refinementLevel": level, **(settings or {})}
    scene = UsdSceneDelegate(stage_path, camera_path=camera,
                             motion_samples=int(options.get("lightspeed:samples", 2)) ** 2)
    try:
        with LightspeedRenderDelegate(options) as delegate:
            render_pass = delegate.create_render_pass(scene)
            buffer = RenderBuffer(aov)
            for _ in range(max_executions):
                render_pass.execute([AovBinding(aov, buffer)])
                if render_pass.is_converged():
                    return buffer.resolve()
                if delegate.session is None:
                    time.sleep(0.05)  # the bake runs in the background
            raise RuntimeError(f"{stage_path}: not converged after {max_executions} executions")
    finally:
        scene.close()


def pytest_addoption(parser) -> None:
    group = parser.getgroup("lightspeed", "Lightspeed stage render tests")
    group.addoption(UPDATE_OPTION, action="store_true", default=False,
                    help="write the baselines of lightspeed_stage_render tests instead of "
                         "comparing to them")


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "lightspeed_render: a Lightspeed stage render test")


@pytest.fixture
def lightspeed_stage_render(request):
    """``render(stage, baseline, *, level, aov, settings, fail, fail_percent,
    hard_fail, warn, flip)``: render ``stage`` and compare it to the EXR
    ``baseline`` (relative paths: from the test file's folder); returns the
    `ImageComparison` (None when the baseline was written)."""
    from lightspeed.delegate.render_buffer import RenderBuffer

    update = request.config.getoption(UPDATE_OPTION)
    here = os.path.dirname(str(request.node.fspath))

    def render(stage: str, baseline: str, *, level: str = "final", aov: str = "color",
               settings: dict[str, Any] | None = None, fail: float = 1e-3,
               fail_percent: float = 0.0, hard_fail: float = np.inf,
               warn: float | None = None, flip: float | None = None
               ) -> ImageComparison | None:
        stage = stage if os.path.isabs(stage) else os.path.join(here, stage)
        baseline = baseline if os.path.isabs(baseline) else os.path.join(here, baseline)
        image = render_stage(stage, level=level, aov=aov, settings=settings)
        if update:
            os.makedirs(os.path.dirname(baseline) or ".", exist_ok=True)
            buffer = RenderBuffer(aov)
            buffer.allocate(image.shape[1], image.shape[0], _descriptor_for(aov, image))
            buffer.write(image, level, True)
            buffer.write_exr(baseline)
            request.node.user_properties.append(("lightspeed_baseline_written", baseline))
            return None
        if not os.path.exists(baseline):
            pytest.fail(f"{baseline}: no baseline; run pytest {UPDATE_OPTION} to write it",
                        pytrace=False)
        expected = read_exr_rgba(baseline)
        got = image if image.ndim == 3 else image[..., None]
        comparison = compare_images(got[..., :expected.shape[-1]], expected, fail=fail,
                                    fail_percent=fail_percent, hard_fail=hard_fail, warn=warn)
        request.node.user_properties.append(("lightspeed_comparison", comparison))
        if flip is not None and comparison.passed:
            mean = flip_mean_error(got, expected)
            if mean > flip:
                pytest.fail(f"{stage} at level {level} against {baseline}: mean FLIP error "
                            f"{mean:.4g} over {flip:g}", pytrace=False)
        if not comparison.passed:
            pytest.fail(f"{stage} at level {level} against {baseline}: {comparison.why} "
                        f"(max {comparison.max_error:g} at {comparison.worst_pixel}, mean "
                        f"{comparison.mean_error:g})", pytrace=False)
        return comparison

    return render


def _descriptor_for(aov: str, image: np.ndarray):
    from lightspeed.delegate.render_buffer import AovDescriptor

    components = 1 if image.ndim == 2 else image.shape[-1]
    fmt = {1: "float32", 3: "float32Vec3", 4: "float32Vec4"}[components]
    return AovDescriptor(fmt, 0.0)
