"""The reference renderer reproduces closed-form radiometry (oracle step 1).

Every test renders a real USD stage - a Lambertian plane of albedo rho seen
straight down by an orthographic camera - and compares pixels with
``rho / pi * E(x)``, where E is the irradiance the UsdLux semantics
(docs/architecture.md section 4) deliver at the point the pixel sees.  Lights have
``inputs:specular = 0`` so the plane is exactly Lambertian.  Tolerance: 1%
at the sample counts used (S = 8 visibility samples per axis and 8-16 light
samples per shading point).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pxr import UsdLux

from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    pixel_world_xy

RHO = 0.5
RES = (12, 12)
VIEW = 2.0


def render_plane(tmp_path, add_lights, light_samples=8, samples=8, camera_exposure=None):
    stage = new_stage(tmp_path / "plane.usda")
    cam = add_top_camera(stage, VIEW, RES)
    if camera_exposure is not None:
        cam.CreateExposureAttr(camera_exposure)
    add_quad(stage, "/World/Ground", 50.0, material=lambert_material(stage, "/World/Looks/Lambert",
                                                                      (RHO, RHO, RHO)))
    add_lights(stage)
    stage.Save()
    diagnostics = Diagnostics()
    scene = sync_stage(str(tmp_path / "plane.usda"), diagnostics=diagnostics)
    result = render_reference(scene, ReferenceSettings(samples=samples, light_samples=light_samples,
                                                       pixel_filter=PixelFilter("box", 1.0)),
                              diagnostics)
    assert not diagnostics.by_category("non-finite")
    return result


SUBPIXELS = 6


def ground_points() -> np.ndarray:
    """Ground points on a SUBPIXELS x SUBPIXELS grid inside each pixel, shape
    (h, w, SUBPIXELS^2, 3): expected pixel values are averages over the pixel
    (the box filter's footprint), not values at its centre."""
    xy = pixel_world_xy(VIEW, RES)
    step = VIEW / RES[0]
    offsets = ((np.arange(SUBPIXELS) + 0.5) / SUBPIXELS - 0.5) * step
    ox, oy = np.meshgrid(offsets, offsets)
    sub = xy[:, :, None, :] + np.stack([ox.ravel(), oy.ravel()], -1)[None, None]
    return np.concatenate([sub, np.zeros(sub.shape[:3] + (1,))], axis=-1)


def expected_radiance(irradiance: np.ndarray) -> np.ndarray:
    """rho/pi E averaged over each pixel's sub-points (last axis, if any)."""
    if irradiance.ndim == 3:
        irradiance = irradiance.mean(axis=-1)
    return RHO / math.pi * irradiance


def assert_matches(result, irradiance, color=(1.0, 1.0, 1.0), tolerance=0.01):
    expected = expected_radiance(irradiance)[..., None] * np.asarray(color)
    rel = result.beauty[..., :3] / expected - 1.0
    assert np.abs(rel).max() < tolerance, f"max relative error {np.abs(rel).max():.4f}"


def sphere_irradiance(center, radius, radiance):
    """E = L pi sin^2(alpha) cos(theta) for a sphere wholly above the horizon."""
    p = ground_points()
    to_c = np.asarray(center) - p
    d2 = np.sum(to_c * to_c, -1)
    cos_theta = to_c[..., 2] / np.sqrt(d2)
    return radiance * math.pi * radius * radius / d2 * cos_theta


def rect_irradiance(center_height, width, height, radiance, grid=60):
    """Midpoint quadrature of L cos(theta_p) cos(theta_l) / d^2 over a
    downward-facing rectangle centred above the origin."""
    p = ground_points().reshape(-1, 3)
    u = (np.arange(grid) + 0.5) / grid - 0.5
    lx, ly = np.meshgrid(u * width, u * height)
    light = np.stack([lx.ravel(), ly.ravel(), np.full(lx.size, center_height)], -1)
    d = light[None, :, :] - p[:, None, :]
    d2 = np.sum(d * d, -1)
    cos = d[..., 2] / np.sqrt(d2)  # same for receiver (+Z) and emitter (-Z)
    e = radiance * np.sum(cos * cos / d2, axis=1) * (width * height / grid ** 2)
    return e.reshape(RES[1], RES[0], -1)


def disk_irradiance(center_height, radius, radiance, grid=60):
    p = ground_points().reshape(-1, 3)
    r = np.sqrt((np.arange(grid) + 0.5) / grid) * radius
    phi = (np.arange(grid) + 0.5) / grid * 2 * math.pi
    rr, pp = np.meshgrid(r, phi)
    light = np.stack([(rr * np.cos(pp)).ravel(), (rr * np.sin(pp)).ravel(),
                      np.full(rr.size, center_height)], -1)
    d = light[None] - p[:, None]
    d2 = np.sum(d * d, -1)
    cos = d[..., 2] / np.sqrt(d2)
    e = radiance * np.sum(cos * cos / d2, axis=1) * (math.pi * radius ** 2 / rr.size)
    return e.reshape(RES[1], RES[0], -1)


def test_sphere_light_irradiance_is_pi_l_sin2_alpha_cos_theta(tmp_path):
    center, radius = (0.3, -0.2, 1.5), 0.4
    result = render_plane(tmp_path, lambda s: add_light(s, "sphere", "/World/Key", center,
                                                        radius=radius, intensity=3.0, specular=0.0))
    assert_matches(result, sphere_irradiance(center, radius, 3.0))


def test_normalized_sphere_light_divides_by_its_world_area(tmp_path):
    center, radius, scale = (0.0, 0.0, 2.0), 0.25, 2.0
    result = render_plane(tmp_path, lambda s: add_light(
        s, "sphere", "/World/Key", center, scale=(scale,) * 3, radius=radius, intensity=20.0,
        normalize=True, specular=0.0))
    world_radius = radius * scale
    radiance = 20.0 / (4 * math.pi * world_radius ** 2)
    assert_matches(result, sphere_irradiance(center, world_radius, radiance))


def test_point_treated_sphere_keeps_the_power_of_the_sphere(tmp_path):
    center, radius = (0.0, 0.5, 1.0), 0.2
    result = render_plane(tmp_path, lambda s: add_light(s, "sphere", "/World/Key", center,
                                                        radius=radius, intensity=5.0,
                                                        treatAsPoint=True, specular=0.0))
    p = ground_points()
    to_c = np.asarray(center) - p
    d2 = np.sum(to_c * to_c, -1)
    # Radiant intensity L pi r^2 from a point: E = I cos(theta) / d^2.
    irradiance = 5.0 * math.pi * radius ** 2 * (to_c[..., 2] / np.sqrt(d2)) / d2
    assert_matches(result, irradiance)


def test_rect_light_matches_quadrature_of_its_area(tmp_path):
    result = render_plane(tmp_path, lambda s: add_light(s, "rect", "/World/Key", (0, 0, 1.2),
                                                        width=1.5, height=0.8, intensity=2.0,
                                                        specular=0.0), light_samples=32)
    assert_matches(result, rect_irradiance(1.2, 1.5, 0.8, 2.0))


def test_normalized_rect_light_divides_by_area(tmp_path):
    result = render_plane(tmp_path, lambda s: add_light(s, "rect", "/World/Key", (0, 0, 1.2),
                                                        width=1.5, height=0.8, intensity=2.0,
                                                        normalize=True, specular=0.0),
                          light_samples=64)
    assert_matches(result, rect_irradiance(1.2, 1.5, 0.8, 2.0 / (1.5 * 0.8)))


def test_rect_quadrature_matches_the_closed_form_configuration_factor_on_axis():
    """The expected values above come from quadrature; on the axis it agrees
    with the exact configuration factor of a rectangle."""
    h, w, l, radiance = 1.2, 1.5, 0.8, 2.0

    def corner_factor(a, b, c):  # point below a corner of an a x b rectangle at distance c
        x, y = a / c, b / c
        return (x / math.sqrt(1 + x * x) * math.atan(y / math.sqrt(1 + x * x))
                + y / math.sqrt(1 + y * y) * math.atan(x / math.sqrt(1 + y * y))) / (2 * math.pi)

    exact = 4 * math.pi * radiance * corner_factor(w / 2, l / 2, h)
    u = (np.arange(400) + 0.5) / 400 - 0.5
    lx, ly = np.meshgrid(u * w, u * l)
    d2 = lx ** 2 + ly ** 2 + h * h
    quadrature = radiance * np.sum(h * h / d2 ** 2) * w * l / lx.size
    assert quadrature == pytest.approx(exact, rel=1e-4)


def test_disk_light_matches_quadrature_and_on_axis_formula(tmp_path):
    h, radius, radiance = 1.0, 0.5, 3.0
    result = render_plane(tmp_path, lambda s: add_light(s, "disk", "/World/Key", (0, 0, h),
                                                        radius=radius, intensity=radiance,
                                                        specular=0.0), light_samples=32)
    assert_matches(result, disk_irradiance(h, radius, radiance))
    # The quadrature itself agrees with the closed form on the axis.
    on_axis = math.pi * radiance * radius ** 2 / (radius ** 2 + h ** 2)
    p = np.array([[0.0, 0.0, 0.0]])
    r = np.sqrt((np.arange(400) + 0.5) / 400) * radius
    phi = (np.arange(400) + 0.5) / 400 * 2 * math.pi
    rr, pp = np.meshgrid(r, phi)
    d = np.stack([rr * np.cos(pp), rr * np.sin(pp), np.full_like(rr, h)], -1).reshape(-1, 3) - p
    d2 = np.sum(d * d, -1)
    quadrature = radiance * np.sum(d[:, 2] ** 2 / d2 ** 2) * math.pi * radius ** 2 / rr.size
    assert quadrature == pytest.approx(on_axis, rel=1e-3)


def test_distant_light_of_zero_angle_delivers_its_intensity_as_illuminance(tmp_path):
    # Rotating -Z by 30 degrees about X tilts the light 30 degrees off the normal.
    result = render_plane(tmp_path, lambda s: add_light(s, "distant", "/World/Sun", (0, 0, 5),
                                                        rotate_xyz=(30, 0, 0), angle=0.0,
                                                        intensity=2.0, specular=0.0))
    assert_matches(result, np.full((RES[1], RES[0]), 2.0 * math.cos(math.radians(30))))


def test_distant_light_with_an_angle_integrates_its_cone(tmp_path):
    angle = 10.0
    result = render_plane(tmp_path, lambda s: add_light(s, "distant", "/World/Sun", (0, 0, 5),
                                                        angle=angle, intensity=2.0, specular=0.0))
    theta_max = math.radians(angle) / 2
    assert_matches(result, np.full((RES[1], RES[0]), 2.0 * math.pi * math.sin(theta_max) ** 2))


def test_normalized_distant_light_intensity_is_illuminance(tmp_path):
    result = render_plane(tmp_path, lambda s: add_light(s, "distant", "/World/Sun", (0, 0, 5),
                                                        angle=10.0, intensity=2.0,
                                                        normalize=True, specular=0.0))
    assert_matches(result, np.full((RES[1], RES[0]), 2.0))


def test_light_exposure_scales_by_powers_of_two(tmp_path):
    result = render_plane(tmp_path, lambda s: add_light(s, "distant", "/World/Sun", (0, 0, 5),
                                                        angle=0.0, intensity=0.25, exposure=3.0,
                                                        specular=0.0))
    assert_matches(result, np.full((RES[1], RES[0]), 0.25 * 2 ** 3))


def test_color_temperature_multiplies_by_the_usdlux_blackbody(tmp_path):
    kelvin = 3200.0
    result = render_plane(tmp_path, lambda s: add_light(s, "distant", "/World/Sun", (0, 0, 5),
                                                        angle=0.0, intensity=1.0,
                                                        color=(0.8, 1.0, 0.9),
                                                        enableColorTemperature=True,
                                                        colorTemperature=kelvin, specular=0.0))
    blackbody = np.asarray(UsdLux.BlackbodyTemperatureAsRgb(kelvin))
    assert_matches(result, np.ones((RES[1], RES[0])), color=blackbody * (0.8, 1.0, 0.9))


def test_untextured_dome_gives_pi_times_its_radiance(tmp_path):
    result = render_plane(tmp_path, lambda s: add_light(s, "dome", "/World/Sky", intensity=0.7,
                                                        specular=0.0), light_samples=4)
    assert_matches(result, np.full((RES[1], RES[0]), math.pi * 0.7), tolerance=1e-4)


def test_camera_exposure_scales_the_image(tmp_path):
    result = render_plane(tmp_path, lambda s: add_light(s, "distant", "/World/Sun", (0, 0, 5),
                                                        angle=0.0, intensity=1.0, specular=0.0),
                          camera_exposure=1.5)
    assert_matches(result, np.full((RES[1], RES[0]), 2 ** 1.5))
