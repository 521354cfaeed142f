"""UsdLux lights as IR programs (specialize/light_shaders.py), run in the
light loop of a probe surface on literal shading points.

The probe returns the irradiance estimate ``E = sum_k Cl_k max(N.L_k, 0)``.
Expected values are closed-form radiometry for the schema's semantics
(usdLux/schema.usda of usd-core, docs/architecture.md section 4).  Where the light is
sampled, the samples are stratified per point (a rotated Hammersley set), so
the error of a smooth integrand falls as O(1/K); the tolerances below are a
few times the integrand's relative spread over the light divided by K.
Where an estimate is genuinely noisy (importance-sampled environment maps)
the test averages independent points and allows four standard errors.
"""
from __future__ import annotations

import math

import numpy as np
import OpenEXR
import pytest
from pxr import Usd, UsdLux

from lightspeed.bake.scene import Light
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir_builder import ProgramBuilder, color, dot, normalize, vmax
from lightspeed.specialize.light_shaders import (COMMON_INPUTS, SHAPING_INPUTS, TYPE_INPUTS,
                                                 lower_light)
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

UP = np.array([0.0, 0.0, 1.0])
DOWN = -UP


# ---------------------------------------------------------------------------
# helpers


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def probe_program():
    b = ProgramBuilder("test:probe", "surface")
    e = b.var("E", color(0.0))
    kd = b.var("kd", 0.0)
    ks = b.var("ks", 0.0)
    with b.illuminance():
        cos = vmax(dot(normalize(b.global_("N")), b.light("L")), 0.0)
        b.set(e, e.ref() + b.light("Cl") * cos)
        b.set(kd, b.light("light_diffuse"))
        b.set(ks, b.light("light_specular"))
    b.output("Ci", e.ref())
    b.output("kd", kd.ref())
    b.output("ks", ks.ref())
    return b.build()


PROBE = probe_program()


def matrix(translate=(0.0, 0.0, 0.0), scale=1.0, rotate=None):
    """Row-vector light-to-world matrix (p_world = p_local @ M)."""
    m = np.eye(4)
    m[:3, :3] = np.diag(np.broadcast_to(np.asarray(scale, np.float64), 3))
    if rotate is not None:
        m[:3, :3] = m[:3, :3] @ rotate
    m[3, :3] = translate
    return m


def rot_x(deg):
    """Row-vector rotation about +X by ``deg`` (right-handed)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, s], [0, -s, c]])


def make_light(kind, params, transform=None, shaping=False, pole="Y", paths=None):
    return Light(path=f"/Lights/{kind}", light_id=1, type=kind,
                 transform=matrix() if transform is None else transform,
                 params=dict(params), param_paths=dict(paths or {}), has_shaping=shaping,
                 has_shadow_api=False, light_link=np.ones(2, bool),
                 shadow_link=np.ones(2, bool), dome_pole_axis=pole)


def points(P, N, view=None, services=None):
    P = np.atleast_2d(np.asarray(P, np.float32))
    n = len(P)
    N = np.broadcast_to(np.asarray(N, np.float32), (n, 3)).copy()
    # The eye is on the side of N unless told otherwise.
    I = -np.broadcast_to(unit(N if view is None else view), (n, 3)).astype(np.float32)
    g = {"P": P, "N": N, "Ng": N.copy(), "I": I, "time": np.zeros(n, np.float32),
         "seed": np.arange(n, dtype=np.int64) * 7 + 3, "prim_id": np.ones(n, np.int64)}
    return ShadingPoints(n, g, services or ShadingServices())


def probe(light, P, N, samples=64, services=None, diagnostics=None):
    lp = lower_light(light, samples, diagnostics)
    instance = LightInstance(lp.program, lp.bindings, lp.samples, 0)
    return run_program(PROBE, points(P, N, services=services), lights=[instance])


def irradiance(light, P, N, samples=64, services=None):
    return probe(light, P, N, samples, services)["Ci"]


def on_plane(xs, z=0.0):
    return np.array([[x, 0.0, z] for x in xs])


def rgb(c):
    return np.asarray(c, np.float64)


# ---------------------------------------------------------------------------
# inputs and their defaults


SCHEMAS = {"sphere": "SphereLight", "rect": "RectLight", "disk": "DiskLight",
           "cylinder": "CylinderLight", "distant": "DistantLight", "dome": "DomeLight"}


def schema_fallback(definitions, name):
    for d in definitions:
        value = d.GetAttributeFallbackValue(f"inputs:{name}")
        if value is not None or f"inputs:{name}" in d.GetPropertyNames():
            return "" if value is None else value
    raise KeyError(name)


@pytest.mark.parametrize("kind", list(SCHEMAS))
def test_light_input_defaults_are_the_usdlux_schema_fallbacks(kind):
    reg = Usd.SchemaRegistry()
    defs = [reg.FindConcretePrimDefinition(SCHEMAS[kind]),
            reg.FindAppliedAPIPrimDefinition("ShadowAPI")]
    for name, (_, default) in {**COMMON_INPUTS, **TYPE_INPUTS[kind]}.items():
        expected = schema_fallback(defs, name)
        if isinstance(default, str):
            assert default == getattr(expected, "path", expected), name
        else:
            np.testing.assert_allclose(np.asarray(default, float), np.asarray(expected, float),
                                       rtol=1e-6, err_msg=name)


def test_shaping_input_defaults_are_the_shaping_api_fallbacks():
    shaping = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("ShapingAPI")
    for name, (_, default) in SHAPING_INPUTS.items():
        expected = schema_fallback([shaping], name)
        if isinstance(default, str):
            assert default == getattr(expected, "path", expected), name
        else:
            np.testing.assert_allclose(np.asarray(default, float), np.asarray(expected, float),
                                       err_msg=name)


def test_diffuse_and_specular_multipliers_reach_the_light_loop():
    light = make_light("distant", {"angle": 0.0, "diffuse": 0.3, "specular": 0.7})
    out = probe(light, [[0, 0, 0]], UP)
    assert out["kd"][0] == pytest.approx(0.3)
    assert out["ks"][0] == pytest.approx(0.7)


def test_param_paths_name_the_usd_attributes():
    light = make_light("sphere", {"radius": 0.5},
                       paths={"intensity": "/Lights/Key.inputs:intensity"})
    program = lower_light(light).program
    paths = {p.path for p in program.params.values()}
    assert "/Lights/Key.inputs:intensity" in paths
    assert "/Lights/sphere.inputs:radius" in paths


# ---------------------------------------------------------------------------
# sphere


SPHERE_AT = np.array([0.0, 0.0, 3.0])
L_SPHERE = {"intensity": 5.0, "color": (1.0, 0.5, 0.25)}
LE_SPHERE = 5.0 * rgb((1.0, 0.5, 0.25))


def sphere_geometry(P):
    d = SPHERE_AT - P
    dist2 = (d * d).sum(-1)
    return dist2, d[:, 2] / np.sqrt(dist2)


def test_sphere_light_irradiance_is_pi_L_sin2_alpha_cos_theta():
    r = 0.5
    P = on_plane([0.0, 1.0, 2.5, 4.0])
    E = irradiance(make_light("sphere", {**L_SPHERE, "radius": r}, matrix(SPHERE_AT)), P, UP)
    dist2, cos = sphere_geometry(P)
    expected = math.pi * LE_SPHERE * (r * r / dist2 * cos)[:, None]
    # Spread of N.L over the cap is ~ sin(alpha) <= 0.17: 1/64 of that << 1%.
    np.testing.assert_allclose(E, expected, rtol=5e-3)


def test_sphere_light_normalize_divides_by_the_world_area_including_scale():
    r, s = 0.25, 2.0
    P = on_plane([0.0, 2.0])
    light = make_light("sphere", {**L_SPHERE, "radius": r, "normalize": True},
                       matrix(SPHERE_AT, scale=s))
    dist2, cos = sphere_geometry(P)
    R = r * s  # world radius: Le / (4 pi R^2) times pi (R^2 / d^2) cos
    expected = math.pi * LE_SPHERE / (4 * math.pi * R * R) * (R * R / dist2 * cos)[:, None]
    np.testing.assert_allclose(irradiance(light, P, UP), expected, rtol=5e-3)


def test_sphere_treat_as_point_keeps_the_power_with_one_sample():
    r = 0.5
    P = on_plane([0.0, 1.0, 2.5])
    light = make_light("sphere", {**L_SPHERE, "radius": r, "treatAsPoint": True},
                       matrix(SPHERE_AT))
    assert lower_light(light, 64).samples == 1
    dist2, cos = sphere_geometry(P)
    expected = LE_SPHERE * (math.pi * r * r * cos / dist2)[:, None]
    np.testing.assert_allclose(irradiance(light, P, UP), expected, rtol=1e-5)


def test_normalized_point_light_matches_the_normalized_sphere():
    # Le / (4 pi r^2) times the sphere's intensity pi r^2: E = L cos / (4 d^2).
    P = on_plane([0.0, 2.0])
    light = make_light("sphere", {**L_SPHERE, "radius": 0.3, "normalize": True,
                                  "treatAsPoint": True}, matrix(SPHERE_AT))
    dist2, cos = sphere_geometry(P)
    np.testing.assert_allclose(irradiance(light, P, UP),
                               LE_SPHERE * (cos / (4 * dist2))[:, None], rtol=1e-5)


def test_point_inside_a_sphere_light_receives_nothing_from_it():
    light = make_light("sphere", {**L_SPHERE, "radius": 1.0}, matrix(SPHERE_AT))
    np.testing.assert_array_equal(irradiance(light, [SPHERE_AT + 0.1], UP), 0.0)


# ---------------------------------------------------------------------------
# rect and disk


def rect_corner_factor(a, b, d):
    """Configuration factor from a point to an a x b rectangle parallel to its
    plane at distance d, with the point on the normal through one corner."""
    A, B = a / d, b / d
    return (A / math.sqrt(1 + A * A) * math.atan(B / math.sqrt(1 + A * A))
            + B / math.sqrt(1 + B * B) * math.atan(A / math.sqrt(1 + B * B))) / (2 * math.pi)


def rect_factor(x, y, w, h, d):
    """Point below (x, y) inside a w x h rectangle centred at the origin."""
    return sum(rect_corner_factor(a, b, d)
               for a in (w / 2 + x, w / 2 - x) for b in (h / 2 + y, h / 2 - y))


RECT = {"intensity": 3.0, "width": 2.0, "height": 1.0}


@pytest.mark.parametrize("x, y", [(0.0, 0.0), (0.5, 0.25)])
def test_rect_light_irradiance_is_pi_L_times_the_configuration_factor(x, y):
    d = 1.5
    E = irradiance(make_light("rect", RECT, matrix((0, 0, d))), [[x, y, 0.0]], UP, samples=256)
    # The integrand cos cos / d^2 varies by ~2x over the rect; 256 stratified
    # samples bring the error well under 1%.
    np.testing.assert_allclose(E[0], math.pi * 3.0 * rect_factor(x, y, 2.0, 1.0, d), rtol=1e-2)


def test_rect_light_emits_only_along_its_minus_z_side():
    light = make_light("rect", RECT, matrix((0, 0, 1.5)))
    np.testing.assert_array_equal(irradiance(light, [[0, 0, 3.0]], DOWN), 0.0)
    # Turned over (180 degrees about X) it lights the point above instead.
    flipped = make_light("rect", RECT, matrix((0, 0, 1.5), rotate=rot_x(180)))
    np.testing.assert_array_equal(irradiance(flipped, [[0, 0, 0.0]], UP), 0.0)
    assert irradiance(flipped, [[0, 0, 3.0]], DOWN).min() > 0.0


def test_rect_light_normalize_divides_by_the_world_area_including_scale():
    d, s = 1.5, np.array([2.0, 0.5, 1.0])
    light = make_light("rect", {**RECT, "normalize": True}, matrix((0, 0, d), scale=s))
    w, h = 2.0 * s[0], 1.0 * s[1]
    E = irradiance(light, [[0, 0, 0]], UP, samples=256)
    np.testing.assert_allclose(E[0], math.pi * 3.0 / (w * h) * rect_factor(0, 0, w, h, d),
                               rtol=1e-2)


@pytest.mark.parametrize("radius, h", [(0.75, 2.0), (2.0, 0.5)])
def test_disk_light_on_axis_irradiance_is_pi_L_R2_over_R2_plus_h2(radius, h):
    light = make_light("disk", {"intensity": 2.0, "radius": radius}, matrix((0, 0, h)))
    E = irradiance(light, [[0, 0, 0]], UP, samples=256)
    np.testing.assert_allclose(E[0], math.pi * 2.0 * radius ** 2 / (radius ** 2 + h ** 2),
                               rtol=1e-2)


def test_disk_light_normalize_divides_by_the_world_area_including_scale():
    radius, h, s = 0.5, 1.0, 3.0
    light = make_light("disk", {"intensity": 2.0, "radius": radius, "normalize": True},
                       matrix((0, 0, h), scale=s))
    R = radius * s
    E = irradiance(light, [[0, 0, 0]], UP, samples=256)
    expected = math.pi * 2.0 / (math.pi * R * R) * R * R / (R * R + h * h)
    np.testing.assert_allclose(E[0], expected, rtol=1e-2)


# ---------------------------------------------------------------------------
# cylinder


def cylinder_quadrature(P, N, length, r, n=400):
    """Brute-force E = L int max(cos_l, 0) max(cos_p, 0) / d^2 dA (L = 1) over
    the side of a cylinder on the X axis."""
    x = (np.arange(n) + 0.5) / n * length - length / 2
    phi = (np.arange(n) + 0.5) / n * 2 * math.pi
    xx, pp = np.meshgrid(x, phi)
    normal = np.stack([np.zeros_like(pp), np.cos(pp), np.sin(pp)], -1)
    q = np.stack([xx, r * np.cos(pp), r * np.sin(pp)], -1)
    d = q - P
    dist2 = (d * d).sum(-1)
    w = d / np.sqrt(dist2)[..., None]
    cos_l = np.maximum(-(w * normal).sum(-1), 0)
    cos_p = np.maximum(w @ N, 0)
    return float((cos_l * cos_p / dist2).sum() * (length / n) * (2 * math.pi * r / n))


def test_cylinder_light_lights_all_sides_as_the_quadrature_says():
    length, r = 2.0, 0.25
    light = make_light("cylinder", {"length": length, "radius": r})
    P = np.array([[0, 0, 1.5], [0, 0, -1.5], [0, 1.5, 0], [0.8, 0, 1.0]])
    N = np.array([DOWN, UP, [0, -1, 0], unit([-0.3, 0, -1])])
    E = irradiance(light, P, N, samples=256)
    expected = [cylinder_quadrature(p, n, length, r) for p, n in zip(P, N)]
    # Half the side faces away from each point (a discontinuous integrand).
    np.testing.assert_allclose(E[:, 0], expected, rtol=2e-2)


def test_cylinder_light_normalize_divides_by_the_world_area_including_scale():
    length, r, s = 1.0, 0.1, 2.0
    light = make_light("cylinder", {"length": length, "radius": r, "normalize": True},
                       matrix(scale=s))
    P, N = np.array([0.0, 0.0, 1.5]), DOWN
    E = irradiance(light, [P], N, samples=256)
    area = 2 * math.pi * (r * s) * (length * s)
    np.testing.assert_allclose(E[0, 0], cylinder_quadrature(P, N, length * s, r * s) / area,
                               rtol=2e-2)


def test_cylinder_light_does_not_emit_from_its_end_caps():
    light = make_light("cylinder", {"length": 2.0, "radius": 0.25})
    np.testing.assert_allclose(irradiance(light, [[3.0, 0, 0]], [-1.0, 0, 0]), 0.0, atol=1e-7)


def test_cylinder_treat_as_line_matches_the_cylinder_far_away():
    params = {"length": 1.0, "radius": 0.05, "intensity": 4.0}
    P, N = [[0.3, 0, 4.0], [0, 3.0, 3.0]], [DOWN, unit([0, -1, -1])]
    line = irradiance(make_light("cylinder", {**params, "treatAsLine": True}), P, N, 128)
    tube = irradiance(make_light("cylinder", params), P, N, 128)
    # At 60+ radii the tube's own curvature changes the result by < 1%.
    np.testing.assert_allclose(line, tube, rtol=2e-2)


# ---------------------------------------------------------------------------
# distant


TILT = 30.0  # the light's axis leans 30 degrees from the plane's normal
COS_TILT = math.cos(math.radians(TILT))


def distant(angle, **params):
    # Local -Z is the travel direction (straight down unrotated); tilted
    # about X the light arrives from TILT degrees off the zenith.
    return make_light("distant", {"intensity": 2.0, "angle": angle, **params},
                      matrix(rotate=rot_x(TILT)))


def test_distant_light_of_angle_zero_gives_Le_cos_theta():
    E = irradiance(distant(0.0), [[0, 0, 0]], UP)
    np.testing.assert_allclose(E[0], 2.0 * COS_TILT, rtol=1e-5)


def test_distant_light_with_angle_gives_Le_pi_sin2_theta_max_cos_theta():
    angle = 10.0
    E = irradiance(distant(angle), [[0, 0, 0]], UP)
    sin2 = math.sin(math.radians(angle / 2)) ** 2
    np.testing.assert_allclose(E[0], 2.0 * math.pi * sin2 * COS_TILT, rtol=1e-3)


@pytest.mark.parametrize("angle", [0.53, 10.0, 60.0])
def test_normalized_distant_light_gives_Le_cos_theta_whatever_its_angle(angle):
    # 32 points at the origin, each with its own rotation of the 64 samples:
    # their mean is the estimator's expectation to well within the tolerance
    # whatever the light's sampling seed (one point's error at 60 degrees is
    # up to ~0.5%: cos varies over the cone).
    E = irradiance(distant(angle, normalize=True), np.zeros((32, 3)), UP)
    np.testing.assert_allclose(E.mean(axis=0), 2.0 * COS_TILT, rtol=2e-3)


def test_normalized_distant_light_wider_than_a_hemisphere_divides_by_2_minus_sin2_pi():
    # theta_max = 135 deg: the cone holds the plane's whole upper hemisphere
    # (30 + 90 < 135), so E = Le pi / ((2 - sin^2 theta_max) pi).
    # The horizon cuts the sampled cone, so average 64 independent points.
    E = irradiance(distant(270.0, normalize=True), np.zeros((64, 3)), UP, samples=256)
    sin2 = math.sin(math.radians(135.0)) ** 2
    np.testing.assert_allclose(E.mean(axis=0), 2.0 / (2.0 - sin2), rtol=3e-3)


def test_exposure_and_colour_temperature_multiply_the_colour():
    c, t = (0.5, 1.0, 0.25), 3000.0
    E = irradiance(distant(0.0, exposure=1.5, color=c, enableColorTemperature=True,
                           colorTemperature=t), [[0, 0, 0]], UP)
    blackbody = rgb(UsdLux.BlackbodyTemperatureAsRgb(t))
    np.testing.assert_allclose(E[0], 2.0 * 2 ** 1.5 * rgb(c) * blackbody * COS_TILT, rtol=1e-3)


def test_colour_temperature_is_ignored_unless_enabled():
    E = irradiance(distant(0.0, colorTemperature=2000.0), [[0, 0, 0]], UP)
    np.testing.assert_allclose(E[0], 2.0 * COS_TILT, rtol=1e-5)


# ---------------------------------------------------------------------------
# ShapingAPI, on a point light (one exact sample) at the origin aiming down


R_POINT, LE_POINT, DEPTH = 0.1, 4.0, 2.0
INTENSITY = LE_POINT * math.pi * R_POINT ** 2  # radiant intensity of the sphere


def shaped(**params):
    return make_light("sphere", {"radius": R_POINT, "intensity": LE_POINT, "treatAsPoint": True,
                                 **params}, shaping=True)


def off_axis_points(thetas_deg):
    """Points on the plane z = -DEPTH seen from the light at these angles off
    its axis (-Z); each point's normal is +Z."""
    t = np.radians(thetas_deg)
    return np.stack([DEPTH * np.tan(t), np.zeros_like(t), np.full_like(t, -DEPTH)], -1)


def unshaped_E(thetas_deg):
    cos = np.cos(np.radians(thetas_deg))
    return INTENSITY * cos ** 3 / DEPTH ** 2  # I cos / d^2 with d = DEPTH / cos


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def test_cone_softness_fades_as_one_minus_smoothstep_towards_the_cutoff():
    cone, softness = 30.0, 0.5
    thetas = np.array([5.0, 12.0, 18.0, 22.5, 27.0, 29.5])
    E = irradiance(shaped(**{"shaping:cone:angle": cone, "shaping:cone:softness": softness}),
                   off_axis_points(thetas), UP)
    factor = 1.0 - smoothstep(cone * (1 - softness), cone, thetas)
    np.testing.assert_allclose(E[:, 0], unshaped_E(thetas) * factor, rtol=1e-4, atol=1e-9)


def test_cone_without_softness_is_a_hard_cutoff():
    thetas = np.array([5.0, 20.0, 29.0, 31.0, 45.0])
    E = irradiance(shaped(**{"shaping:cone:angle": 30.0}), off_axis_points(thetas), UP)
    inside = thetas < 30.0
    np.testing.assert_allclose(E[:, 0], unshaped_E(thetas) * inside, rtol=1e-4)


def test_cone_is_zero_past_the_cutoff_whatever_the_softness():
    thetas = np.array([40.0, 60.0, 80.0])
    E = irradiance(shaped(**{"shaping:cone:angle": 35.0, "shaping:cone:softness": 1.0}),
                   off_axis_points(thetas), UP)
    np.testing.assert_array_equal(E, 0.0)


def test_focus_raises_the_cosine_and_blends_towards_the_focus_tint():
    focus, tint = 4.0, rgb((0.2, 0.5, 1.0))
    thetas = np.array([0.0, 30.0, 60.0])
    E = irradiance(shaped(**{"shaping:focus": focus, "shaping:focusTint": tuple(tint)}),
                   off_axis_points(thetas), UP)
    f = np.cos(np.radians(thetas))[:, None] ** focus
    expected = unshaped_E(thetas)[:, None] * (tint + (1 - tint) * f)
    np.testing.assert_allclose(E, expected, rtol=1e-4)


IES_VERT = [0.0, 30.0, 60.0, 90.0, 180.0]
IES_CD = [100.0, 90.0, 50.0, 10.0, 0.0]


def write_ies(tmp_path):
    lines = ["IESNA:LM-63-2002", "[TEST] lightspeed", "TILT=NONE",
             f"1 -1 1 {len(IES_VERT)} 1 1 2 0.1 0.1 0.0", "1.0 1.0 100",
             " ".join(map(str, IES_VERT)), "0", " ".join(map(str, IES_CD))]
    path = tmp_path / "axial.ies"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def ies_mean_candela():
    """(1 / 4 pi) int c(theta) dOmega for the piecewise-linear profile."""
    theta = (np.arange(200000) + 0.5) * math.pi / 200000
    c = np.interp(np.degrees(theta), IES_VERT, IES_CD)
    return 0.5 * float((c * np.sin(theta)).sum() * math.pi / 200000)


@pytest.mark.parametrize("normalize", [False, True])
def test_ies_profile_scales_emission_by_candela_relative_to_peak_or_mean(tmp_path, normalize):
    thetas = np.array([0.0, 15.0, 45.0, 70.0])
    light = shaped(**{"shaping:ies:file": write_ies(tmp_path),
                      "shaping:ies:normalize": normalize})
    E = irradiance(light, off_axis_points(thetas), UP)
    scale = ies_mean_candela() if normalize else max(IES_CD)
    factor = np.interp(thetas, IES_VERT, IES_CD) / scale
    np.testing.assert_allclose(E[:, 0], unshaped_E(thetas) * factor, rtol=1e-4)


# ---------------------------------------------------------------------------
# ShadowAPI


class ShadowRecorder:
    def __init__(self, transmission):
        self.transmission = transmission
        self.calls = []

    def __call__(self, pts, p, target, light_index):
        self.calls.append(np.array(target, copy=True))
        return np.full(pts.size, self.transmission, np.float32)


def shadow_services(transmission):
    rec = ShadowRecorder(transmission)
    return ShadingServices(shadow=rec, shadow_dir=rec), rec


@pytest.mark.parametrize("light", [shaped(), distant(0.0)], ids=["point", "distant"])
def test_shadow_enable_false_never_queries_shadows(light):
    services, rec = shadow_services(0.0)
    light = make_light(light.type, {**light.params, "shadow:enable": False}, light.transform)
    E = irradiance(light, off_axis_points([10.0]), UP, services=services)
    assert rec.calls == []
    assert E.min() > 0.0


def test_point_light_shadow_ray_targets_the_light_centre():
    services, rec = shadow_services(1.0)
    centre = np.array([0.5, -0.25, 2.0])
    light = make_light("sphere", {"radius": 0.1, "treatAsPoint": True}, matrix(centre))
    irradiance(light, [[0, 0, 0], [1, 1, 0]], UP, services=services)
    assert len(rec.calls) == 1
    np.testing.assert_allclose(rec.calls[0], np.tile(centre, (2, 1)), atol=1e-6)


def test_area_light_shadow_rays_target_points_on_the_light():
    services, rec = shadow_services(1.0)
    light = make_light("rect", RECT, matrix((0, 0, 1.5)))
    irradiance(light, [[0, 0, 0], [0.3, 0.2, 0]], UP, samples=16, services=services)
    targets = np.concatenate(rec.calls)
    assert len(targets) == 2 * 16
    np.testing.assert_allclose(targets[:, 2], 1.5, atol=1e-6)
    assert np.all(np.abs(targets[:, 0]) <= 1.0) and np.all(np.abs(targets[:, 1]) <= 0.5)


@pytest.mark.parametrize("light", [shaped(), distant(0.0)], ids=["point", "distant"])
def test_shadow_colour_tints_the_blocked_part(light):
    shadow_colour, T = rgb((1.0, 0.5, 0.0)), 0.25
    P = off_axis_points([10.0])
    light = make_light(light.type, {**light.params, "shadow:color": tuple(shadow_colour)},
                       light.transform, light.has_shaping)
    unshadowed = irradiance(light, P, UP)
    services, rec = shadow_services(T)
    E = irradiance(light, P, UP, services=services)
    assert rec.calls
    np.testing.assert_allclose(E, unshadowed * (shadow_colour + (1 - shadow_colour) * T),
                               rtol=1e-5)


# ---------------------------------------------------------------------------
# dome


def test_untextured_dome_gives_pi_Le_on_any_unoccluded_plane_without_noise():
    light = make_light("dome", {"intensity": 1.5, "color": (1.0, 0.8, 0.6)})
    N = unit([[0, 0, 1], [1, 0, 0], [0.3, -0.4, 0.5], [0, -1, 0]])
    E = irradiance(light, np.zeros((4, 3)), N, samples=16)
    # Cosine-weighted sampling: every sample contributes pi Le / K exactly.
    np.testing.assert_allclose(E, np.tile(math.pi * 1.5 * rgb((1.0, 0.8, 0.6)), (4, 1)),
                               rtol=1e-5)


def test_dome_ignores_normalize():
    light = make_light("dome", {"intensity": 1.5, "normalize": True})
    np.testing.assert_allclose(irradiance(light, [[0, 0, 0]], UP, samples=4)[0],
                               math.pi * 1.5, rtol=1e-5)


def write_exr(path, image):
    image = np.asarray(image, np.float32)
    channels = {c: np.ascontiguousarray(image[..., i]) for i, c in enumerate("RGB")}
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION,
                       "type": OpenEXR.scanlineimage}, channels) as f:
        f.write(str(path))
    return str(path)


# An 8 x 4 lat-long map whose texel corners at latitude 0 carry one colour per
# cardinal direction.  Longitude runs from +pi at the left edge to -pi at the
# right, latitude from +pi/2 on the top row to -pi/2 on the bottom row, so
# +Z (lon 0) is the corner between columns 3 and 4, +X (lon pi/2) between 1
# and 2, -X between 5 and 6, -Z between 7 and 0 (wrapping); rows 1-2 are
# latitude 0.  The top row is the +Y pole and the bottom row -Y.
RED, GREEN, BLUE, YELLOW = (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0)
TOP, BOTTOM = (0.5, 0.5, 0.5), (0.25, 0.0, 0.5)


def cardinal_map():
    img = np.zeros((4, 8, 3))
    img[0], img[3] = TOP, BOTTOM
    for cols, c in (((3, 4), RED), ((1, 2), GREEN), ((5, 6), BLUE), ((7, 0), YELLOW)):
        img[1:3, list(cols)] = c
    return img


def background(light, directions):
    lp = lower_light(light)
    assert lp.background is not None
    pts = points(np.zeros((len(directions), 3)), UP, view=-np.asarray(directions, float))
    return run_program(lp.background, pts)["Cl"]


def test_dome_texture_directions_follow_the_lat_long_convention(tmp_path):
    light = make_light("dome", {"texture:file": write_exr(tmp_path / "d.exr", cardinal_map())})
    dirs = [[0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 0, -1], [0, 1, 0], [0, -1, 0]]
    np.testing.assert_allclose(background(light, dirs),
                               [RED, GREEN, BLUE, YELLOW, TOP, BOTTOM], atol=1e-5)


def test_dome_light_1_with_pole_axis_z_puts_the_top_pole_on_z(tmp_path):
    # Latitude +pi/2 on +Z; latitude 0, longitude 0 on -Y; longitude pi/2 on +X.
    path = write_exr(tmp_path / "d.exr", cardinal_map())
    light = make_light("dome", {"texture:file": path}, pole="Z")
    dirs = [[0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1]]
    np.testing.assert_allclose(background(light, dirs),
                               [RED, GREEN, BLUE, YELLOW, TOP, BOTTOM], atol=1e-5)


def lat_long_directions(s, t):
    lon = math.pi * (1 - 2 * s)
    lat = math.pi * (t - 0.5)
    return np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1)


def dome_quadrature(image, N, refine=8):
    """E = int L(w) max(N.w, 0) dw over the bilinearly filtered lat-long map
    (repeat in longitude, clamp in latitude), midpoint rule."""
    h, w = image.shape[:2]
    s = (np.arange(w * refine) + 0.5) / (w * refine)
    t = (np.arange(h * refine) + 0.5) / (h * refine)
    ss, tt = np.meshgrid(s, t)
    x, y = ss * w - 0.5, (1 - tt) * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    col = lambda i: np.mod(i, w)  # noqa: E731
    row = lambda j: np.clip(j, 0, h - 1)  # noqa: E731
    radiance = ((1 - fy) * ((1 - fx) * image[row(y0), col(x0)] + fx * image[row(y0), col(x0 + 1)])
                + fy * ((1 - fx) * image[row(y0 + 1), col(x0)]
                        + fx * image[row(y0 + 1), col(x0 + 1)]))
    d = lat_long_directions(ss, tt)
    d_omega = np.cos(math.pi * (tt - 0.5)) * (2 * math.pi / s.size) * (math.pi / t.size)
    cos = np.maximum(d @ np.asarray(N, float), 0.0)
    return (radiance * (cos * d_omega)[..., None]).sum(axis=(0, 1))


def dome_estimates(light, N, n_points=1024, samples=64):
    P = np.zeros((n_points, 3))
    return irradiance(light, P, np.tile(N, (n_points, 1)), samples).astype(np.float64)


def assert_mean_within_four_standard_errors(estimates, expected):
    mean = estimates.mean(axis=0)
    stderr = estimates.std(axis=0, ddof=1) / math.sqrt(len(estimates))
    assert np.all(np.abs(mean - expected) <= 4 * stderr + 1e-4 * np.abs(expected)), \
        (mean, expected, stderr)


def test_importance_sampled_constant_dome_integrates_to_pi_L(tmp_path):
    c = rgb((0.8, 0.4, 0.2))
    path = write_exr(tmp_path / "c.exr", np.tile(c, (16, 32, 1)))
    light = make_light("dome", {"texture:file": path, "intensity": 2.0})
    N = unit([0.2, 0.9, -0.3])
    assert_mean_within_four_standard_errors(dome_estimates(light, N), math.pi * 2.0 * c)


def bright_patch_map():
    img = np.full((16, 32, 3), 0.1)
    img[3:6, 7:11] = (40.0, 30.0, 20.0)  # longitude 62-96 deg (near +X), latitude 28-51 deg
    return img


@pytest.mark.parametrize("N", [unit([1.0, 1.0, 0.0]), unit([-1.0, 0.2, 0.3]),
                               unit([0.0, -1.0, 0.0])], ids=["facing", "away", "down"])
def test_importance_sampled_dome_with_a_bright_patch_matches_quadrature(tmp_path, N):
    img = bright_patch_map()
    light = make_light("dome", {"texture:file": write_exr(tmp_path / "p.exr", img)})
    assert_mean_within_four_standard_errors(dome_estimates(light, N), dome_quadrature(img, N))


def test_dome_light_1_pole_axis_z_is_the_y_dome_turned_y_to_z(tmp_path):
    # The map frame's +Y goes to world +Z and +Z to -Y: a rotation about X.
    path = write_exr(tmp_path / "p.exr", bright_patch_map())
    n_y = unit([[1.0, 1.0, 0.0], [0.3, -0.2, 0.9]])
    n_z = np.stack([n_y[:, 0], -n_y[:, 2], n_y[:, 1]], -1)
    y_dome = irradiance(make_light("dome", {"texture:file": path}), np.zeros((2, 3)), n_y)
    z_dome = irradiance(make_light("dome", {"texture:file": path}, pole="Z"), np.zeros((2, 3)),
                        n_z)
    np.testing.assert_allclose(z_dome, y_dome, rtol=1e-4)
    assert y_dome.min() > 0.0


def test_dome_transform_rotates_the_environment(tmp_path):
    path = write_exr(tmp_path / "d.exr", cardinal_map())
    turn = np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]])  # rows: local X, Y, Z in world
    light = make_light("dome", {"texture:file": path}, matrix(rotate=turn))
    # The map's +Z (red) now lies along world +Z @ turn = +X, its +X (green) along -Z.
    np.testing.assert_allclose(background(light, [[1, 0, 0], [0, 0, -1]]), [RED, GREEN],
                               atol=1e-5)
    # Sampling agrees with the lookup: irradiance turns with the dome.
    n_local = unit([[1.0, 1.0, 0.0], [0.3, -0.2, 0.9]])
    img_path = write_exr(tmp_path / "p.exr", bright_patch_map())
    plain = irradiance(make_light("dome", {"texture:file": img_path}), np.zeros((2, 3)), n_local)
    turned = irradiance(make_light("dome", {"texture:file": img_path}, matrix(rotate=turn)),
                        np.zeros((2, 3)), n_local @ turn)
    np.testing.assert_allclose(turned, plain, rtol=1e-4)


def test_missing_dome_texture_is_reported_once(tmp_path):
    missing = str(tmp_path / "nowhere.exr")
    services = ShadingServices(diagnostics=Diagnostics())
    irradiance(make_light("dome", {"texture:file": missing}), np.zeros((4, 3)), UP, 8, services)
    assert [w.where for w in services.diagnostics.by_category("missing-texture")] == [missing]
