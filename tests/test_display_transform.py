"""The GPU display transform against OpenColorIO's CPU processor.

The bake's PNG goes through `bake.image_output.display_transform` (OCIO's
CPU processor); the preview's `DisplayTransform` runs the same OCIO
display/view as a GLSL pass.  Every expected value here comes from that CPU
processor applied to the same pixels, so the preview and the PNG agree.

Tolerances, in display-referred units (1.0 = display white):

* ACES 2.0 view: 1e-3.  On llvmpipe the two agree to ~7e-6; OCIO's CPU
  evaluates pow/log with fast SSE approximations and the GPU with float32
  GLSL, and the ACES 2.0 gamut-mapping tables are sampled NEAREST by hue, so
  a GPU whose transcendentals round differently can land a boundary hue on
  the neighbouring entry.  1e-3 is a quarter of an 8-bit code value
  (1/255): 8-bit output must stay within one code value for >= 99.9% of
  pixels whatever the hardware, which is what a viewer sees.
* Analytic views (Un-tone-mapped, Video, PQ through OCIO's 1-D LUT):
  rtol 2e-5 + atol 1e-4: float32 pow/log on both sides (measured 3e-5 on
  HDR inputs, whose sRGB-encoded values reach ~5).
* Raw: an identity to 1e-6 (measured exact).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from lightspeed.bake.image_output import display_transform, write_display_png
from lightspeed.graph.display_transform import DisplayTransform
from lightspeed.graph.nodes import TEXTURE
from lightspeed.specialize.diagnostics import Diagnostics, InputError

DEFAULT_CONFIG = "ocio://default"
ACES_ATOL = 1e-3
ANALYTIC = dict(rtol=2e-5, atol=1e-4)
RAW_ATOL = 1e-6


@pytest.fixture(scope="module")
def ctx():
    """A headless GL 4.3 context; one that cannot be made fails the tests
    (or skips them where LIGHTSPEED_ALLOW_NO_GL=1 says there is no GL on
    purpose): the suite's rule, tests/conftest.py."""
    import moderngl

    context = moderngl.create_context(standalone=True, backend="egl", require=430)
    yield context
    context.release()


@pytest.fixture(scope="module")
def default_node(ctx):
    node = DisplayTransform(ctx, config_path=DEFAULT_CONFIG)
    yield node
    node.release()


def varied_image(height: int, width: int, seed: int = 0) -> np.ndarray:
    """RGBA float32: mostly 0..1, a band of HDR values up to 50, exact
    zeros, a few negatives; alpha spread over 0..1 including both ends."""
    rng = np.random.default_rng(seed)
    rgb = rng.uniform(0.0, 1.0, (height, width, 3))
    hdr = rng.random((height, width)) < 0.2
    rgb[hdr] *= 50.0
    rgb.reshape(-1, 3)[::7] = 0.0
    rgb.reshape(-1, 3)[3::11] *= -0.05
    alpha = rng.uniform(0.0, 1.0, (height, width, 1))
    alpha.reshape(-1)[:2] = (0.0, 1.0)[:alpha.size]
    return np.concatenate([rgb, alpha], -1).astype(np.float32)


def upload(ctx, image: np.ndarray):
    h, w = image.shape[:2]
    return ctx.texture((w, h), 4, np.ascontiguousarray(image, np.float32).tobytes(), dtype="f4")


def cpu_display(image: np.ndarray, config_path: str | None = DEFAULT_CONFIG,
                display: str | None = None, view: str | None = None) -> np.ndarray:
    """The bake's CPU display transform of ``image``'s RGB."""
    processor, _, _ = display_transform(config_path, display, view)
    rgb = np.ascontiguousarray(image[..., :3], np.float32).copy()
    processor.applyRGB(rgb)
    return rgb


def encode8(rgb: np.ndarray) -> np.ndarray:
    return np.round(np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0) * 255.0).astype(np.int32)


def gpu_display(ctx, node: DisplayTransform, image: np.ndarray, exposure: float = 1.0):
    tex = upload(ctx, image)
    try:
        node.run(tex, exposure=exposure)
        return node.read()
    finally:
        tex.release()


def test_default_view_matches_the_cpu_processor_and_the_png(ctx, default_node, tmp_path):
    import PyOpenColorIO as ocio
    from PIL import Image

    config = ocio.Config.CreateFromFile(DEFAULT_CONFIG)
    assert default_node.display == config.getDefaultDisplay()
    assert default_node.view == config.getDefaultView(default_node.display)
    assert [p.kind for p in DisplayTransform.inputs + DisplayTransform.outputs] == [TEXTURE] * 2
    image = varied_image(48, 64)
    runs = default_node.runs
    gpu = gpu_display(ctx, default_node, image)
    assert default_node.runs == runs + 1
    expected = cpu_display(image)
    assert gpu.shape == (48, 64, 4) and gpu.dtype == np.float32
    assert np.abs(gpu[..., :3] - expected).max() <= ACES_ATOL
    code_diff = np.abs(default_node.read_rgb8().astype(np.int32) - encode8(expected))
    assert np.mean(code_diff <= 1) >= 0.999
    # The node's 8-bit encoding is the PNG writer's.
    png = tmp_path / "beauty.png"
    write_display_png(image, str(png), config_path=DEFAULT_CONFIG)
    written = np.asarray(Image.open(png)).astype(np.int32)
    assert np.mean(np.abs(default_node.read_rgb8().astype(np.int32) - written) <= 1) >= 0.999


def test_without_ocio_set_the_builtin_default_config_is_used(ctx, monkeypatch):
    import PyOpenColorIO as ocio

    monkeypatch.delenv("OCIO", raising=False)
    config = ocio.Config.CreateFromFile(DEFAULT_CONFIG)
    node = DisplayTransform(ctx, view="Raw")
    try:
        assert node.config_path == DEFAULT_CONFIG
        assert node.display == config.getDefaultDisplay()
    finally:
        node.release()


def test_raw_view_is_an_exact_identity(ctx):
    node = DisplayTransform(ctx, DEFAULT_CONFIG, view="Raw")
    try:
        image = varied_image(9, 13, seed=1)
        gpu = gpu_display(ctx, node, image)
        assert node.view == "Raw"
        assert np.abs(gpu - image).max() <= RAW_ATOL
    finally:
        node.release()


@pytest.mark.parametrize("display, view", [
    ("sRGB - Display", "Un-tone-mapped"),
    # PQ encodes through a 1-D LUT that OCIO lays out as a 2-D texture
    # (setAllowTexture1D(False)) sampled LINEAR.
    ("ST2084-P3-D65 - Display", "Un-tone-mapped"),
    ("Display P3 - Display", "Video (colorimetric)"),
])
def test_analytic_views_match_the_cpu_processor(ctx, display, view):
    node = DisplayTransform(ctx, DEFAULT_CONFIG, display=display, view=view)
    try:
        image = varied_image(24, 40, seed=2)
        gpu = gpu_display(ctx, node, image)
        np.testing.assert_allclose(gpu[..., :3], cpu_display(image, display=display, view=view),
                                   **ANALYTIC)
    finally:
        node.release()


def test_exposure_multiplies_the_image_before_the_transform(ctx, default_node):
    image = varied_image(16, 16, seed=3)
    exposure = 2.5
    gpu = gpu_display(ctx, default_node, image, exposure=exposure)
    scaled = image.copy()
    scaled[..., :3] *= exposure
    assert np.abs(gpu[..., :3] - cpu_display(scaled)).max() <= ACES_ATOL
    # ... and it is not a scale after the transform.
    unexposed = gpu_display(ctx, default_node, image)
    assert np.abs(gpu[..., :3] - exposure * unexposed[..., :3]).max() > 0.1
    assert np.array_equal(gpu[..., 3], image[..., 3])


def test_alpha_passes_through_unchanged(ctx, default_node):
    image = varied_image(12, 20, seed=4)
    image[0, :4, 3] = (0.0, 1.0, 0.25, 3.0)  # including a value outside 0..1
    gpu = gpu_display(ctx, default_node, image, exposure=4.0)
    assert np.array_equal(gpu[..., 3], image[..., 3])


def test_unknown_view_raises_input_error_naming_it(ctx):
    with pytest.raises(InputError) as err:
        DisplayTransform(ctx, DEFAULT_CONFIG, view="No Such View")
    assert "No Such View" in str(err.value) and err.value.where == DEFAULT_CONFIG


def test_unknown_display_raises_input_error_naming_it(ctx):
    with pytest.raises(InputError) as err:
        DisplayTransform(ctx, DEFAULT_CONFIG, display="No Such Display")
    assert "No Such Display" in str(err.value)


def test_unreadable_config_raises_input_error_naming_the_path(ctx, tmp_path):
    missing = str(tmp_path / "missing.ocio")
    with pytest.raises(InputError) as err:
        DisplayTransform(ctx, missing)
    assert err.value.where == missing and missing in str(err.value)


def test_one_pixel_and_odd_non_square_images_and_resizing(ctx, default_node):
    for seed, (h, w) in enumerate([(1, 1), (7, 3), (5, 11), (1, 1)]):
        image = varied_image(h, w, seed=10 + seed)
        gpu = gpu_display(ctx, default_node, image)
        assert gpu.shape == (h, w, 4)
        assert tuple(default_node.texture.size) == (w, h)
        assert np.abs(gpu[..., :3] - cpu_display(image)).max() <= ACES_ATOL
        assert np.array_equal(gpu[..., 3], image[..., 3])
    # Row 0 of the result is row 0 of the input: a gradient keeps its order.
    ramp = np.zeros((6, 2, 4), np.float32)
    ramp[..., :3] = np.linspace(0.05, 0.9, 6)[:, None, None]
    gpu = gpu_display(ctx, default_node, ramp)
    assert np.all(np.diff(gpu[:, 0, 1]) > 0)
    np.testing.assert_allclose(gpu[..., :3], cpu_display(ramp), atol=ACES_ATOL)


def lut_config(directory, size: int = 9) -> str:
    """A config with a 3-D LUT view per interpolation, and no
    ``lin_rec709_scene`` (so the render is read as its scene_linear role)."""
    import PyOpenColorIO as ocio

    b, g, r = np.meshgrid(*[np.linspace(0.0, 1.0, size)] * 3, indexing="ij")  # red fastest
    rows = np.stack([r ** 2, np.sqrt(g), 0.5 * b + 0.25 * r], -1).reshape(-1, 3)
    with open(os.path.join(directory, "bend.cube"), "w") as f:
        f.write(f"LUT_3D_SIZE {size}\n")
        f.writelines(f"{x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in rows)
    config = ocio.Config.CreateRaw()
    config.setSearchPath(str(directory))
    config.addColorSpace(ocio.ColorSpace(name="linear", isData=False))
    config.setRole(ocio.ROLE_SCENE_LINEAR, "linear")
    for name, interp in (("tetrahedral", ocio.INTERP_TETRAHEDRAL), ("linear", ocio.INTERP_LINEAR)):
        config.addColorSpace(ocio.ColorSpace(
            name=f"bend_{name}", fromReference=ocio.FileTransform(src="bend.cube",
                                                                   interpolation=interp)))
        config.addDisplayView("LUT", name, f"bend_{name}")
    path = os.path.join(directory, "config.ocio")
    config.serialize(path)
    return path


@pytest.mark.parametrize("view", ["tetrahedral", "linear"])
def test_ocio_config_3d_lut_matches_the_cpu_processor(ctx, tmp_path, monkeypatch, view):
    # Tetrahedral samples its 3-D texture NEAREST, linear relies on LINEAR
    # filtering: a wrong filter mode would be off by far more than this.
    path = lut_config(tmp_path)
    monkeypatch.setenv("OCIO", path)
    diagnostics = Diagnostics()
    node = DisplayTransform(ctx, display="LUT", view=view, diagnostics=diagnostics)
    try:
        assert node.config_path == path and node.view == view
        assert diagnostics.by_category("color")
        image = varied_image(10, 14, seed=5)
        image[..., :3] = np.clip(image[..., :3], -0.1, 1.1)
        gpu = gpu_display(ctx, node, image)
        expected = cpu_display(image, config_path=None, display="LUT", view=view)
        assert np.abs(expected - image[..., :3]).max() > 0.1  # the LUT does something
        np.testing.assert_allclose(gpu[..., :3], expected, rtol=0, atol=1e-5)
    finally:
        node.release()


def test_dynamic_properties_become_uniforms_that_follow_edits(ctx):
    # Float, bool, float3, float-vector and int-vector uniforms: exposure /
    # contrast, a primary grade, an RGB curve, all made dynamic.
    import PyOpenColorIO as ocio

    config = ocio.Config.CreateRaw()
    ec = ocio.ExposureContrastTransform(style=ocio.EXPOSURE_CONTRAST_LINEAR, exposure=0.5,
                                        contrast=1.3, gamma=1.0, pivot=0.18)
    ec.makeExposureDynamic()
    ec.makeContrastDynamic()
    primary = ocio.GradingPrimary(ocio.GRADING_LIN)
    primary.saturation = 0.7
    primary.contrast = ocio.GradingRGBM(1.1, 0.9, 1.0, 1.2)
    grade = ocio.GradingPrimaryTransform(primary, ocio.GRADING_LIN)
    grade.makeDynamic()
    curve = ocio.GradingRGBCurve(ocio.GRADING_LIN)
    curve.master = ocio.GradingBSplineCurve([-5.0, -5.0, 0.0, 0.3, 2.0, 2.5, 6.0, 5.0])
    curves = ocio.GradingRGBCurveTransform(curve, ocio.GRADING_LIN)
    curves.makeDynamic()
    processor = config.getProcessor(ocio.GroupTransform([ec, grade, curves]))
    node = DisplayTransform.from_processor(ctx, processor, "grade", "dynamic")
    try:
        assert len(node.uniforms) > 0
        image = np.random.default_rng(6).uniform(0.0, 2.0, (8, 12, 4)).astype(np.float32)
        cpu = processor.getDefaultCPUProcessor()
        for exposure in (0.5, -1.0):
            node.shader_desc.getDynamicProperty(ocio.DYNAMIC_PROPERTY_EXPOSURE).setDouble(exposure)
            cpu.getDynamicProperty(ocio.DYNAMIC_PROPERTY_EXPOSURE).setDouble(exposure)
            expected = np.ascontiguousarray(image[..., :3]).copy()
            cpu.applyRGB(expected)
            gpu = gpu_display(ctx, node, image)
            np.testing.assert_allclose(gpu[..., :3], expected, rtol=2e-4, atol=1e-5)
    finally:
        node.release()
