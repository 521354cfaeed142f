"""The UsdPreviewSurface model and its pattern nodes, run on shading points
(specialize/usdshade_nodes.py through the front-end and the interpreter).

Lighting comes from a delta light written in the IR: one sample with a known
direction ``L``, contribution ``Cl`` and lobe multipliers, so the reflected
radiance is exactly ``f(V, L) Cl (N.L)``.  The BRDF below is an independent
numpy transcription of docs/architecture.md section 4 / the module's model: Lambert,
GGX with ``alpha = roughness^2``, separable Smith masking
``G1 = 2x / (x + sqrt(a^2 + (1 - a^2) x^2))`` and Schlick Fresnel.
"""
from __future__ import annotations

import math

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from lightspeed.bake.scene import Connection, Material, ShaderInput, ShaderNode
from lightspeed.specialize import ir
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir_builder import ProgramBuilder, color, vector
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.usdshade_frontend import lower_material

from literal_primvars import LiteralPrimvars

MAT = "/World/Looks/M"
SURF = f"{MAT}/Surface"
TEX = f"{MAT}/Tex"
ST = f"{MAT}/St"
XF = f"{MAT}/Xf"
UP = np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------
# helpers


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def direction(theta_deg, phi_deg=0.0):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


def val(name, value):
    return ShaderInput(name, "", value=value)


def con(name, node, output):
    return ShaderInput(name, "", connection=Connection(node, output))


def shader(path, shader_id, *inputs):
    return ShaderNode(path, shader_id, {i.name: i for i in inputs})


def material(*inputs, nodes=()):
    all_nodes = (shader(SURF, "UsdPreviewSurface", *inputs),) + tuple(nodes)
    return Material(MAT, 1, {n.path: n for n in all_nodes}, Connection(SURF, "surface"))


def points(n=1, view=UP, normal=UP, geometric=None, primvars=None, services=None):
    """n points at the origin seen from ``view`` (unit vector towards the eye)."""
    tile = lambda v: np.tile(np.asarray(v, np.float32), (n, 1))  # noqa: E731
    g = {"P": np.zeros((n, 3), np.float32), "N": tile(normal),
         "Ng": tile(normal if geometric is None else geometric), "I": tile(-unit(view)),
         "time": np.zeros(n, np.float32), "seed": np.arange(n, dtype=np.int64),
         "prim_id": np.ones(n, np.int64)}
    return ShadingPoints(n, g, services or ShadingServices(), primvars)


def delta_light(to_light, cl, diffuse=1.0, specular=1.0):
    b = ProgramBuilder("test:delta", "light")
    b.output("L", vector(*map(float, unit(to_light))))
    b.output("Cl", color(*map(float, cl)))
    b.output("light_diffuse", ir.as_expr(float(diffuse)))
    b.output("light_specular", ir.as_expr(float(specular)))
    return LightInstance(b.build(), {}, 1, 0)


def shade(mat, pts=None, lights=(), diagnostics=None):
    programs = lower_material(mat, diagnostics)
    return run_program(programs.surface, pts if pts is not None else points(), lights=list(lights))


def ggx(n, v, l, roughness, f0, f90):
    """Specular BRDF value D G F / (4 NdotL NdotV)."""
    alpha = roughness ** 2
    a2 = alpha * alpha
    h = unit(v + l)
    nl, nv, nh, vh = n @ l, n @ v, n @ h, v @ h
    d = a2 / (math.pi * (nh * nh * (a2 - 1.0) + 1.0) ** 2)
    g1 = lambda x: 2.0 * x / (x + math.sqrt(a2 + (1.0 - a2) * x * x))  # noqa: E731
    f = np.asarray(f0) + (np.asarray(f90) - np.asarray(f0)) * (1.0 - vh) ** 5
    return d * g1(nl) * g1(nv) * f / (4.0 * nl * nv)


def schlick_f0(ior):
    return ((1.0 - ior) / (1.0 + ior)) ** 2


CL = np.array([2.0, 3.0, 4.0])
DC = np.array([0.2, 0.5, 0.8])


# ---------------------------------------------------------------------------
# diffuse and specular lobes


def test_lambert_diffuse_is_diffuse_colour_over_pi_times_cl_cos_and_light_diffuse():
    to_light = direction(60.0, 30.0)
    out = shade(material(val("diffuseColor", tuple(DC))),
                lights=[delta_light(to_light, CL, diffuse=0.7, specular=0.0)])
    np.testing.assert_allclose(out["Ci"][0], DC / math.pi * CL * 0.5 * 0.7, rtol=1e-5)


def test_light_below_the_horizon_contributes_nothing():
    out = shade(material(val("diffuseColor", tuple(DC))),
                lights=[delta_light(direction(100.0), CL)])
    np.testing.assert_array_equal(out["Ci"][0], 0.0)


@pytest.mark.parametrize("roughness", [0.2, 0.5, 0.9])
@pytest.mark.parametrize("theta", [0.0, 30.0, 70.0])
def test_ggx_lobe_seen_at_normal_incidence_matches_the_reference_brdf(roughness, theta):
    to_light = direction(theta, 45.0)
    out = shade(material(val("diffuseColor", (0.0, 0.0, 0.0)), val("roughness", roughness)),
                lights=[delta_light(to_light, CL)])
    f0 = schlick_f0(1.5)
    expected = ggx(UP, UP, to_light, roughness, f0, 1.0) * CL * (UP @ to_light)
    np.testing.assert_allclose(out["Ci"][0], expected, rtol=1e-4)


def test_ggx_peak_at_normal_incidence_is_f0_over_4_pi_alpha_squared():
    # V = L = N: D = 1 / (pi alpha^2), G = 1, F = F0.
    out = shade(material(val("diffuseColor", (0.0, 0.0, 0.0)), val("roughness", 0.5),
                         val("ior", 2.0)),
                lights=[delta_light(UP, CL)])
    alpha = 0.5 ** 2
    np.testing.assert_allclose(out["Ci"][0], schlick_f0(2.0) / (4 * math.pi * alpha ** 2) * CL,
                               rtol=1e-5)


@pytest.mark.parametrize("roughness", [0.01, 0.02, 0.05])
def test_a_near_mirror_lobe_is_resolved_in_float32_next_to_its_peak(roughness):
    # Shading runs in float32.  With V = N, a light at 2 atan(alpha) from N
    # puts H where D falls to a quarter of its peak; there cos^2(theta_h) is
    # within a few float32 ulps of 1, so D's textbook denominator
    # cos^2 (a^2 - 1) + 1 would be all rounding error.
    alpha = roughness ** 2
    to_light = direction(math.degrees(2.0 * math.atan(alpha)), 30.0)
    out = shade(material(val("diffuseColor", (0.0, 0.0, 0.0)), val("roughness", roughness)),
                lights=[delta_light(to_light, CL)])
    expected = ggx(UP, UP, to_light, roughness, schlick_f0(1.5), 1.0) * CL * (UP @ to_light)
    np.testing.assert_allclose(out["Ci"][0], expected, rtol=2e-3)


def test_metallic_removes_diffuse_and_tints_specular_by_diffuse_colour():
    view, to_light = direction(40.0, 0.0), direction(35.0, 150.0)
    out = shade(material(val("diffuseColor", tuple(DC)), val("metallic", 1.0),
                         val("roughness", 0.4)),
                points(view=view), lights=[delta_light(to_light, CL)])
    expected = ggx(UP, view, to_light, 0.4, DC, DC) * CL * (UP @ to_light)
    np.testing.assert_allclose(out["Ci"][0], expected, rtol=1e-4)


def test_specular_workflow_uses_specular_colour_as_f0_with_white_f90():
    view, to_light = direction(60.0, 0.0), direction(60.0, 180.0)
    spec = (0.3, 0.6, 0.9)
    out = shade(material(val("useSpecularWorkflow", 1), val("specularColor", spec),
                         val("diffuseColor", tuple(DC)), val("roughness", 0.3)),
                points(view=view), lights=[delta_light(to_light, CL)])
    cos = UP @ to_light
    expected = (ggx(UP, view, to_light, 0.3, spec, 1.0) + DC / math.pi) * CL * cos
    np.testing.assert_allclose(out["Ci"][0], expected, rtol=1e-4)


def test_light_lobe_multipliers_scale_diffuse_and_specular_separately():
    to_light = direction(20.0)
    mat = material(val("diffuseColor", tuple(DC)), val("roughness", 0.5))
    cos = UP @ to_light
    diffuse = DC / math.pi * CL * cos
    specular = ggx(UP, UP, to_light, 0.5, schlick_f0(1.5), 1.0) * CL * cos
    out = shade(mat, lights=[delta_light(to_light, CL, diffuse=0.5, specular=0.25)])
    np.testing.assert_allclose(out["Ci"][0], 0.5 * diffuse + 0.25 * specular, rtol=1e-4)


def test_clearcoat_adds_a_white_lobe_and_attenuates_the_base():
    # V = L = N: every lobe is F0 / (4 pi alpha^2); the coat's Fresnel is F0(ior).
    coat, coat_rough, rough = 0.8, 0.3, 0.5
    out = shade(material(val("diffuseColor", tuple(DC)), val("roughness", rough),
                         val("clearcoat", coat), val("clearcoatRoughness", coat_rough)),
                lights=[delta_light(UP, CL)])
    f0 = schlick_f0(1.5)
    base = 1.0 - coat * f0
    peak = lambda r: 1.0 / (4.0 * math.pi * r ** 4)  # noqa: E731
    expected = CL * ((DC / math.pi + f0 * peak(rough)) * base + coat * f0 * peak(coat_rough))
    np.testing.assert_allclose(out["Ci"][0], expected, rtol=1e-4)


def test_emission_is_added_unlit():
    emission = (0.1, 0.2, 0.3)
    mat = material(val("emissiveColor", emission), val("diffuseColor", tuple(DC)))
    np.testing.assert_allclose(shade(mat)["Ci"][0], emission, rtol=1e-6)
    lit = shade(mat, lights=[delta_light(UP, CL, specular=0.0)])
    np.testing.assert_allclose(lit["Ci"][0], np.add(emission, DC / math.pi * CL), rtol=1e-5)


# ---------------------------------------------------------------------------
# opacity


def lobes_at_normal_incidence():
    """(emission, diffuse, specular) of the opacity test material with V = L = N."""
    emission = np.array([0.05, 0.1, 0.15])
    spec = schlick_f0(1.5) / (4 * math.pi * 0.5 ** 4) * CL
    return emission, DC / math.pi * CL, spec


def test_transparent_mode_scales_only_the_diffuse_term_by_opacity():
    e, d, s = lobes_at_normal_incidence()
    out = shade(material(val("diffuseColor", tuple(DC)), val("emissiveColor", tuple(e)),
                         val("opacity", 0.25)), lights=[delta_light(UP, CL)])
    np.testing.assert_allclose(out["Ci"][0], e + 0.25 * d + s, rtol=1e-5)
    assert out["Oi"][0] == pytest.approx(0.25)


def test_presence_mode_scales_the_whole_response_by_opacity():
    e, d, s = lobes_at_normal_incidence()
    out = shade(material(val("diffuseColor", tuple(DC)), val("emissiveColor", tuple(e)),
                         val("opacity", 0.25), val("opacityMode", "presence")),
                lights=[delta_light(UP, CL)])
    np.testing.assert_allclose(out["Ci"][0], 0.25 * (e + d + s), rtol=1e-5)
    assert out["Oi"][0] == pytest.approx(0.25)


def test_opacity_threshold_cuts_out_to_zero_or_one():
    reader = shader(ST, "UsdPrimvarReader_float", val("varname", "alpha"))
    mat = material(con("opacity", ST, "result"), val("opacityThreshold", 0.5), nodes=[reader])
    alpha = [0.1, 0.49, 0.5, 0.51, 0.9]
    pts = points(5, primvars=LiteralPrimvars(alpha=alpha))
    programs = lower_material(mat)
    expected = [0.0, 0.0, 1.0, 1.0, 1.0]
    np.testing.assert_array_equal(run_program(programs.surface, pts)["Oi"], expected)
    np.testing.assert_array_equal(run_program(programs.opacity, pts)["Oi"], expected)


def test_opacity_without_threshold_is_clamped_to_the_unit_interval():
    reader = shader(ST, "UsdPrimvarReader_float", val("varname", "alpha"))
    mat = material(con("opacity", ST, "result"), nodes=[reader])
    pts = points(3, primvars=LiteralPrimvars(alpha=[-0.5, 0.3, 1.7]))
    np.testing.assert_allclose(shade(mat, pts)["Oi"], [0.0, 0.3, 1.0], rtol=1e-6)


# ---------------------------------------------------------------------------
# orientation and normal maps


def test_back_face_is_shaded_with_the_flipped_normal():
    # The eye is below the surface (whose normal is +Z): light from below lights it.
    to_light = direction(120.0)
    mat = material(val("diffuseColor", tuple(DC)))
    below = points(view=-UP)
    out = shade(mat, below, lights=[delta_light(to_light, CL, specular=0.0)])
    np.testing.assert_allclose(out["Ci"][0], DC / math.pi * CL * (-UP @ to_light), rtol=1e-5)
    np.testing.assert_allclose(out["N"][0], -UP, atol=1e-7)
    from_above = shade(mat, below, lights=[delta_light(direction(60.0), CL)])
    np.testing.assert_array_equal(from_above["Ci"][0], 0.0)


def write_png(path, rgb):
    Image.fromarray(np.asarray(rgb, np.uint8)).save(path)
    return str(path)


NORMAL_TEXEL = np.array([200, 70, 220])


def normal_map_material(path, transform=None, varname="st"):
    nodes = [shader(ST, "UsdPrimvarReader_float2", val("varname", varname)),
             shader(TEX, "UsdUVTexture", val("file", path), val("sourceColorSpace", "raw"),
                    val("scale", (2.0, 2.0, 2.0, 1.0)), val("bias", (-1.0, -1.0, -1.0, 0.0)),
                    val("wrapS", "repeat"), val("wrapT", "repeat"),
                    con("st", XF if transform else ST, "result"))]
    if transform:
        nodes.append(shader(XF, "UsdTransform2d", con("in", ST, "result"), *transform))
    return material(val("diffuseColor", tuple(DC)), con("normal", TEX, "rgb"), nodes=nodes)


def mapped_normal(dp_ds, dp_dt):
    """Tangent-space texel -> world normal: T along dP/ds, B along dP/dt."""
    n_ts = unit(2.0 * NORMAL_TEXEL / 255.0 - 1.0)
    t = unit(dp_ds - UP * (UP @ dp_ds))
    b = np.cross(UP, t)
    b = b if b @ dp_dt > 0 else -b
    return unit(t * n_ts[0] + b * n_ts[1] + UP * n_ts[2])


@pytest.mark.parametrize("dp_ds, dp_dt", [
    ((0.0, 2.0, 0.0), (-3.0, 0.0, 0.0)),
    ((1.0, 0.0, 0.5), (0.0, 1.0, 0.0)),
    ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),  # mirrored parameterisation
], ids=["rotated", "sheared", "mirrored"])
def test_tangent_space_normal_map_tilts_the_normal_along_the_surface_tangent(
        tmp_path, dp_ds, dp_dt):
    path = write_png(tmp_path / "n.png", np.tile(NORMAL_TEXEL, (2, 2, 1)))
    pv = LiteralPrimvars(tangents=(np.array([dp_ds]), np.array([dp_dt])), st=[[0.5, 0.5]])
    to_light = direction(30.0, 60.0)
    out = shade(normal_map_material(path), points(primvars=pv),
                lights=[delta_light(to_light, CL, specular=0.0)])
    n = mapped_normal(np.array(dp_ds), np.array(dp_dt))
    np.testing.assert_allclose(out["N"][0], n, atol=1e-5)
    np.testing.assert_allclose(out["Ci"][0], DC / math.pi * CL * (n @ to_light), rtol=1e-4)


def test_normal_map_tangent_frame_comes_from_the_primvar_its_coordinates_read(tmp_path):
    path = write_png(tmp_path / "n.png", np.tile(NORMAL_TEXEL, (2, 2, 1)))
    dp_ds, dp_dt = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    pv = LiteralPrimvars(tangents=(dp_ds[None], dp_dt[None]), tangent_varname="uv", uv=[[0.5, 0.5]])
    out = shade(normal_map_material(path, varname="uv"), points(primvars=pv))
    np.testing.assert_allclose(out["N"][0], mapped_normal(dp_ds, dp_dt), atol=1e-5)


def test_back_face_of_a_normal_mapped_surface_uses_the_flipped_perturbed_normal(tmp_path):
    path = write_png(tmp_path / "n.png", np.tile(NORMAL_TEXEL, (2, 2, 1)))
    dp_ds, dp_dt = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    pv = LiteralPrimvars(tangents=(dp_ds[None], dp_dt[None]), st=[[0.5, 0.5]])
    out = shade(normal_map_material(path), points(view=-UP, primvars=pv))
    np.testing.assert_allclose(out["N"][0], -mapped_normal(dp_ds, dp_dt), atol=1e-5)


def test_normal_map_frame_follows_a_rotation_of_its_texture_coordinates(tmp_path):
    # st' = R(90 deg) st, so dP/ds' = -dP/dt and dP/dt' = dP/ds.
    path = write_png(tmp_path / "n.png", np.tile(NORMAL_TEXEL, (2, 2, 1)))
    dp_ds, dp_dt = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    pv = LiteralPrimvars(tangents=(dp_ds[None], dp_dt[None]), st=[[0.25, 0.25]])
    mat = normal_map_material(path, transform=[val("rotation", 90.0)])
    out = shade(mat, points(primvars=pv), lights=[delta_light(UP, CL, specular=0.0)])
    np.testing.assert_allclose(out["N"][0], mapped_normal(-dp_dt, dp_ds), atol=1e-5)


# ---------------------------------------------------------------------------
# UsdUVTexture and UsdTransform2d through a lowered network
#
# The texture drives emissiveColor and no light is in the loop, so Ci is the
# node's rgb output exactly.

IMAGE = np.array([[[10, 20, 30], [40, 50, 60], [70, 80, 90], [100, 110, 120]],
                  [[130, 140, 150], [160, 170, 180], [190, 200, 210], [220, 230, 240]]])


def texel_st(i, j, w=4, h=2):
    """st of the centre of texel column i, row j (row 0 at the top)."""
    return ((i + 0.5) / w, 1.0 - (j + 0.5) / h)


def texture_material(path, *inputs, st_node=ST, extra=()):
    nodes = [shader(ST, "UsdPrimvarReader_float2", val("varname", "st")),
             shader(TEX, "UsdUVTexture", val("file", path), con("st", st_node, "result"), *inputs),
             *extra]
    return material(con("emissiveColor", TEX, "rgb"), nodes=nodes)


def texture_emission(mat, st, services=None):
    pts = points(len(st), primvars=LiteralPrimvars(st=st), services=services)
    return shade(mat, pts)["Ci"]


def srgb_decode(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@pytest.mark.parametrize("space, decode", [
    ("raw", lambda c: c), ("sRGB", srgb_decode), ("auto", srgb_decode),
])
def test_uv_texture_reads_texel_centres_in_its_source_colour_space(tmp_path, space, decode):
    path = write_png(tmp_path / "c.png", IMAGE)
    ij = [(0, 0), (3, 0), (1, 1), (2, 1)]
    ci = texture_emission(texture_material(path, val("sourceColorSpace", space)),
                          [texel_st(i, j) for i, j in ij])
    expected = [decode(IMAGE[j, i] / 255.0) for i, j in ij]
    np.testing.assert_allclose(ci, expected, rtol=1e-5, atol=1e-6)


def test_uv_texture_output_is_value_times_scale_plus_bias(tmp_path):
    path = write_png(tmp_path / "c.png", IMAGE)
    scale, bias = (2.0, -1.0, 0.5, 1.0), (0.25, 1.0, -0.125, 0.0)
    ci = texture_emission(texture_material(path, val("sourceColorSpace", "raw"),
                                           val("scale", scale), val("bias", bias)),
                          [texel_st(2, 1)])
    expected = IMAGE[1, 2] / 255.0 * np.array(scale[:3]) + np.array(bias[:3])
    np.testing.assert_allclose(ci[0], expected, rtol=1e-5)


# s = 1.125 and s = -0.125 lie one texel width outside the image.
@pytest.mark.parametrize("wrap, s, column", [
    ("repeat", 1.125, 0), ("repeat", -0.125, 3),
    ("mirror", 1.125, 3), ("mirror", -0.125, 0),
    ("clamp", 1.125, 3), ("clamp", -0.125, 0),
    ("black", 1.125, None), ("useMetadata", 1.125, None),  # PNG: no metadata -> black
])
def test_uv_texture_wrap_mode_outside_the_unit_square(tmp_path, wrap, s, column):
    path = write_png(tmp_path / "c.png", IMAGE)
    t = texel_st(0, 1)[1]
    ci = texture_emission(texture_material(path, val("sourceColorSpace", "raw"),
                                           val("wrapS", wrap), val("wrapT", "clamp")), [(s, t)])
    expected = np.zeros(3) if column is None else IMAGE[1, column] / 255.0
    np.testing.assert_allclose(ci[0], expected, rtol=1e-5, atol=1e-7)


def test_missing_texture_uses_the_unscaled_fallback_and_warns_once(tmp_path):
    missing = str(tmp_path / "nowhere.png")
    mat = texture_material(missing, val("fallback", (0.1, 0.2, 0.3, 1.0)),
                           val("scale", (2.0, 2.0, 2.0, 2.0)), val("bias", (0.5, 0.5, 0.5, 0.5)))
    services = ShadingServices(diagnostics=Diagnostics())
    ci = texture_emission(mat, [(0.1, 0.1), (0.5, 0.5), (0.9, 0.2)], services)
    np.testing.assert_allclose(ci, [[0.1, 0.2, 0.3]] * 3, rtol=1e-6)
    texture_emission(mat, [(0.3, 0.3)], services)
    assert [w.where for w in services.diagnostics.by_category("missing-texture")] == [missing]


def test_unknown_source_colour_space_warns_at_the_attribute_and_reads_as_auto(tmp_path):
    path = write_png(tmp_path / "c.png", IMAGE)
    mat = texture_material(path, val("sourceColorSpace", "linear"))
    diag = Diagnostics()
    pts = points(1, primvars=LiteralPrimvars(st=[texel_st(1, 1)]))
    ci = run_program(lower_material(mat, diag).surface, pts)["Ci"]
    assert [w.where for w in diag.by_category("bad-value")] == [f"{TEX}.inputs:sourceColorSpace"]
    np.testing.assert_allclose(ci[0], srgb_decode(IMAGE[1, 1] / 255.0), rtol=1e-5)


def test_unknown_wrap_mode_warns_at_the_attribute_and_uses_the_file_metadata(tmp_path):
    path = write_png(tmp_path / "c.png", IMAGE)
    mat = texture_material(path, val("sourceColorSpace", "raw"), val("wrapS", "periodic"))
    diag = Diagnostics()
    pts = points(1, primvars=LiteralPrimvars(st=[(1.125, texel_st(0, 1)[1])]))
    ci = run_program(lower_material(mat, diag).surface, pts)["Ci"]
    assert [w.where for w in diag.by_category("bad-value")] == [f"{TEX}.inputs:wrapS"]
    np.testing.assert_allclose(ci[0], 0.0, atol=1e-7)  # useMetadata on a PNG: black


def write_st_exr(path, w=16, h=16):
    """A float texture whose red/green hold the st of each texel centre, so a
    bilinear lookup inside the centres' span returns st itself."""
    s = (np.arange(w) + 0.5) / w
    t = 1.0 - (np.arange(h) + 0.5) / h
    ss, tt = np.meshgrid(s, t)
    channels = {"R": ss.astype(np.float32), "G": tt.astype(np.float32),
                "B": np.zeros((h, w), np.float32)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))
    return str(path)


def test_transform2d_scales_then_rotates_then_translates(tmp_path):
    path = write_st_exr(tmp_path / "st.exr")
    scale, angle, translation = np.array([2.0, 3.0]), 30.0, np.array([0.5, 0.4])
    xf = shader(XF, "UsdTransform2d", con("in", ST, "result"), val("scale", tuple(scale)),
                val("rotation", angle), val("translation", tuple(translation)))
    mat = texture_material(path, val("wrapS", "clamp"), val("wrapT", "clamp"),
                           st_node=XF, extra=[xf])
    st_in = np.array([[0.1, 0.05], [-0.05, 0.08], [0.0, 0.0]])
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    rotate = np.array([[c, -s], [s, c]])
    expected = (st_in * scale) @ rotate.T + translation
    ci = texture_emission(mat, st_in)
    np.testing.assert_allclose(ci[:, :2], expected, atol=1e-5)
