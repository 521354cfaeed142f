"""UsdShade front-end: lowering material networks to the shading IR
(specialize/usdshade_frontend.py, usdshade_nodes.py).

Networks are built from `bake.scene` dataclasses, as the delegate fills them;
programs run on literal shading points with no USD stage.  Expected defaults
come from usd-core's own Sdr definitions (shaderDefs.usda).  Values that flow
to ``Ci`` are observed through ``emissiveColor``: with no lights in the loop a
UsdPreviewSurface returns exactly its emission.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pxr import Sdf, Sdr

from lightspeed.bake.scene import Connection, Material, ShaderInput, ShaderNode
from lightspeed.specialize import ir
from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir_builder import ProgramBuilder, color, vector
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.usdshade_frontend import FALLBACK_MATERIAL_PATH, lower_material
from lightspeed.specialize.usdshade_nodes import (PREVIEW_SURFACE_INPUTS, PREVIEW_SURFACE_TOKENS,
                                                  PRIMVAR_READER_TYPES, TRANSFORM2D_INPUTS,
                                                  UV_TEXTURE_INPUTS, UV_TEXTURE_TOKENS,
                                                  primvar_reader, transform_2d, uv_texture)

from literal_primvars import LiteralPrimvars

MAT = "/World/Looks/M"
SURF = f"{MAT}/Surface"
SDR = Sdr.Registry()


# ---------------------------------------------------------------------------
# helpers


def val(name, value, param_path=""):
    return ShaderInput(name, "", value=value, param_path=param_path)


def con(name, node, output="result"):
    return ShaderInput(name, "", connection=Connection(node, output))


def shader(path, shader_id, *inputs):
    return ShaderNode(path, shader_id, {i.name: i for i in inputs})


def material(*nodes, surface=SURF):
    conn = Connection(surface, "surface") if surface else None
    return Material(MAT, 1, {n.path: n for n in nodes}, conn)


def surface(*inputs, shader_id="UsdPreviewSurface"):
    return shader(SURF, shader_id, *inputs)


def points(n=1, primvars=None, services=None):
    up = np.tile(np.float32([0, 0, 1]), (n, 1))
    g = {"P": np.zeros((n, 3), np.float32), "N": up, "Ng": up, "I": -up,
         "time": np.zeros(n, np.float32), "seed": np.arange(n, dtype=np.int64),
         "prim_id": np.ones(n, np.int64)}
    return ShadingPoints(n, g, services or ShadingServices(), primvars)


def delta_light_along_n(cl, specular=0.0):
    """L = N, Cl given: a Lambertian surface returns diffuseColor * Cl / pi."""
    b = ProgramBuilder("test:delta", "light")
    b.output("L", vector(0.0, 0.0, 1.0))
    b.output("Cl", color(*cl))
    b.output("light_diffuse", ir.as_expr(1.0))
    b.output("light_specular", ir.as_expr(float(specular)))
    return LightInstance(b.build(), {}, 1, 0)


def emission_of(mat, n=1, primvars=None, **kw):
    """Ci of the lowered surface with no lights: its emissiveColor."""
    programs = lower_material(mat, **kw)
    return run_program(programs.surface, points(n, primvars))["Ci"]


def params_by_path(program):
    return {p.path: p for p in program.params.values()}


def sdr_inputs(shader_id):
    node = SDR.GetShaderNodeByIdentifier(shader_id)
    assert node is not None, shader_id
    return {name: node.GetShaderInput(name) for name in node.GetShaderInputNames()}


def plain(value):
    if isinstance(value, Sdf.AssetPath):
        return value.path
    if isinstance(value, str):
        return value
    return tuple(np.atleast_1d(np.asarray(value, np.float64)))


SDR_WIDTH = {"float": 1, "int": 1, "float2": 2, "float3": 3, "float4": 4, "color3f": 3,
             "normal3f": 3, "point3f": 3, "vector3f": 3}


# ---------------------------------------------------------------------------
# node tables against the Sdr definitions


@pytest.mark.parametrize("shader_id, values, tokens", [
    ("UsdPreviewSurface", PREVIEW_SURFACE_INPUTS, PREVIEW_SURFACE_TOKENS),
    ("UsdUVTexture", UV_TEXTURE_INPUTS, UV_TEXTURE_TOKENS),
    ("UsdTransform2d", TRANSFORM2D_INPUTS, {}),
])
def test_node_inputs_types_and_defaults_match_sdr(shader_id, values, tokens):
    sdr = sdr_inputs(shader_id)
    assert set(values) | set(tokens) == set(sdr)
    for name, (t, default) in values.items():
        sdr_type = sdr[name].GetMetadata()["sdrUsdDefinitionType"]
        assert t.width == SDR_WIDTH[sdr_type], name
        np.testing.assert_allclose(plain(default), plain(sdr[name].GetDefaultValue()),
                                   rtol=1e-6, err_msg=name)
    for name, default in tokens.items():
        assert default == plain(sdr[name].GetDefaultValue()), name


@pytest.mark.parametrize("value_type", sorted(PRIMVAR_READER_TYPES))
def test_primvar_reader_fallback_type_and_default_match_sdr(value_type):
    sdr = sdr_inputs(f"UsdPrimvarReader_{value_type}")
    assert set(sdr) == {"fallback", "varname"}
    t, default = PRIMVAR_READER_TYPES[value_type]
    fallback = sdr["fallback"]
    assert t.width == SDR_WIDTH[fallback.GetMetadata()["sdrUsdDefinitionType"]]
    np.testing.assert_allclose(plain(default), plain(fallback.GetDefaultValue()))


@pytest.mark.parametrize("shader_id, outputs", [
    ("UsdUVTexture", lambda b: uv_texture(
        {n: ir.as_expr(d) for n, (_, d) in UV_TEXTURE_INPUTS.items()}, dict(UV_TEXTURE_TOKENS))),
    ("UsdTransform2d", lambda b: transform_2d(
        {n: ir.as_expr(d) for n, (_, d) in TRANSFORM2D_INPUTS.items()})),
    ("UsdPrimvarReader_float2", lambda b: primvar_reader(b, "float2", "st", (0.0, 0.0))),
])
def test_nodes_provide_every_sdr_output(shader_id, outputs):
    names = set(SDR.GetShaderNodeByIdentifier(shader_id).GetShaderOutputNames())
    assert names <= set(outputs(ProgramBuilder("t", "surface")))


def test_unauthored_inputs_are_params_at_the_shader_attribute_with_sdr_defaults():
    programs = lower_material(material(surface()))
    params = params_by_path(programs.surface)
    for name, sdr_input in sdr_inputs("UsdPreviewSurface").items():
        if name in PREVIEW_SURFACE_TOKENS:
            continue  # compile-time tokens select code, they are not parameters
        param = params[f"{SURF}.inputs:{name}"]
        np.testing.assert_allclose(plain(param.default), plain(sdr_input.GetDefaultValue()),
                                   rtol=1e-6, err_msg=name)


# ---------------------------------------------------------------------------
# values and parameters


def test_value_read_through_the_material_interface_is_a_param_at_the_interface_path():
    interface = f"{MAT}.inputs:rough"
    programs = lower_material(material(surface(val("roughness", 0.3, interface))))
    params = params_by_path(programs.surface)
    assert params[interface].default == pytest.approx(0.3)
    assert params[interface].type == ir.FLOAT
    assert f"{SURF}.inputs:roughness" not in params


def test_authored_value_without_interface_is_a_param_at_the_shader_attribute():
    programs = lower_material(material(surface(val("metallic", 0.75))))
    assert params_by_path(programs.surface)[f"{SURF}.inputs:metallic"].default == \
        pytest.approx(0.75)


def test_binding_the_param_by_name_overrides_the_authored_value():
    interface = f"{MAT}.inputs:glow"
    programs = lower_material(material(surface(val("emissiveColor", (1.0, 2.0, 3.0), interface))))
    name = params_by_path(programs.surface)[interface].name
    pts = points()
    np.testing.assert_allclose(run_program(programs.surface, pts)["Ci"][0], [1, 2, 3])
    out = run_program(programs.surface, pts, bindings={name: (0.5, 0.25, 0.125)})
    np.testing.assert_allclose(out["Ci"][0], [0.5, 0.25, 0.125])


def test_scalar_value_on_a_colour_input_is_splatted():
    np.testing.assert_allclose(emission_of(material(surface(val("emissiveColor", 0.4))))[0],
                               [0.4, 0.4, 0.4], rtol=1e-6)


def test_nodes_whose_paths_sanitize_alike_keep_their_own_params():
    nested, sibling = f"{MAT}/G/Tex", f"{MAT}/G_Tex"
    mat = material(surface(con("emissiveColor", nested, "rgb"),
                           con("diffuseColor", sibling, "rgb")),
                   shader(nested, "UsdUVTexture", val("fallback", (0.1, 0.2, 0.3, 1.0))),
                   shader(sibling, "UsdUVTexture", val("fallback", (0.9, 0.8, 0.7, 1.0))))
    params = params_by_path(lower_material(mat).surface)
    assert params[f"{nested}.inputs:fallback"].default == (0.1, 0.2, 0.3, 1.0)
    assert params[f"{sibling}.inputs:fallback"].default == (0.9, 0.8, 0.7, 1.0)


@pytest.mark.parametrize("where, param_path", [
    (f"{MAT}.inputs:rough", f"{MAT}.inputs:rough"),
    (f"{SURF}.inputs:roughness", ""),
])
def test_nan_value_is_an_input_error_naming_the_attribute(where, param_path):
    with pytest.raises(InputError) as info:
        lower_material(material(surface(val("roughness", float("nan"), param_path))))
    assert info.value.where == where
    assert where in str(info.value)


def test_infinite_component_of_a_colour_is_an_input_error():
    with pytest.raises(InputError) as info:
        lower_material(material(surface(val("diffuseColor", (0.1, math.inf, 0.2)))))
    assert info.value.where == f"{SURF}.inputs:diffuseColor"


# ---------------------------------------------------------------------------
# connections


READER = f"{MAT}/Reader"


@pytest.mark.parametrize("reader_type, values, expected", [
    ("float", [0.25, 0.5], [[0.25] * 3, [0.5] * 3]),
    ("float3", [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]),
    ("float4", [[0.1, 0.2, 0.3, 0.9], [0.4, 0.5, 0.6, 0.0]], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]),
    ("vector", [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]),
])
def test_connected_primvar_reader_is_coerced_to_the_colour_input(reader_type, values, expected):
    mat = material(surface(con("emissiveColor", READER)),
                   shader(READER, f"UsdPrimvarReader_{reader_type}", val("varname", "v")))
    ci = emission_of(mat, 2, LiteralPrimvars(v=values))
    np.testing.assert_allclose(ci, expected, rtol=1e-6)


def test_primvar_reader_on_geometry_without_the_primvar_uses_its_fallback():
    mat = material(surface(con("emissiveColor", READER)),
                   shader(READER, "UsdPrimvarReader_float3", val("varname", "absent"),
                          val("fallback", (0.2, 0.3, 0.4))))
    np.testing.assert_allclose(emission_of(mat, 2, LiteralPrimvars(other=[1.0, 2.0])),
                               [[0.2, 0.3, 0.4]] * 2, rtol=1e-6)


def test_primvar_reader_fallback_is_a_param_at_the_reader_attribute():
    mat = material(surface(con("emissiveColor", READER)),
                   shader(READER, "UsdPrimvarReader_float3", val("varname", "v")))
    params = params_by_path(lower_material(mat).surface)
    assert params[f"{READER}.inputs:fallback"].default == (0.0, 0.0, 0.0)


TEX = f"{MAT}/Tex"


@pytest.mark.parametrize("output, expected", [
    ("rgb", [0.2, 0.4, 0.6]),
    ("r", [0.2, 0.2, 0.2]),
    ("b", [0.6, 0.6, 0.6]),
])
def test_uv_texture_outputs_are_coerced_to_the_colour_input(output, expected):
    # No file: every output reads the node's fallback.
    mat = material(surface(con("emissiveColor", TEX, output)),
                   shader(TEX, "UsdUVTexture", val("fallback", (0.2, 0.4, 0.6, 0.8))))
    np.testing.assert_allclose(emission_of(mat)[0], expected, rtol=1e-6)


def test_uv_texture_alpha_drives_opacity():
    mat = material(surface(con("opacity", TEX, "a")),
                   shader(TEX, "UsdUVTexture", val("fallback", (0.2, 0.4, 0.6, 0.3))))
    programs = lower_material(mat)
    assert run_program(programs.surface, points())["Oi"][0] == pytest.approx(0.3)
    assert run_program(programs.opacity, points())["Oi"][0] == pytest.approx(0.3)


def test_unsupported_shader_is_reported_once_and_its_consumers_use_their_defaults():
    other = f"{MAT}/Noise"
    mat = material(surface(con("emissiveColor", other, "out"), con("diffuseColor", other, "out")),
                   shader(other, "ND_noise3d_color3"))
    diag = Diagnostics()
    programs = lower_material(mat, diag)
    reports = diag.by_category("unsupported-shader")
    assert [w.where for w in reports] == [other]
    assert programs.unsupported == (other,)
    params = params_by_path(programs.surface)
    assert params[f"{SURF}.inputs:emissiveColor"].default == (0.0, 0.0, 0.0)
    assert params[f"{SURF}.inputs:diffuseColor"].default == pytest.approx((0.18,) * 3)
    np.testing.assert_allclose(run_program(programs.surface, points())["Ci"][0], 0.0)


def test_connection_to_an_output_the_node_lacks_warns_and_uses_the_default():
    mat = material(surface(con("emissiveColor", READER, "nope")),
                   shader(READER, "UsdPrimvarReader_float3", val("varname", "v")))
    diag = Diagnostics()
    ci = run_program(lower_material(mat, diag).surface,
                     points(1, LiteralPrimvars(v=[[1.0, 1.0, 1.0]])))["Ci"]
    assert [w.where for w in diag.by_category("bad-connection")] == [f"{SURF}.inputs:emissiveColor"]
    np.testing.assert_allclose(ci[0], 0.0)


def test_connection_of_incompatible_width_warns_and_uses_the_default():
    mat = material(surface(con("emissiveColor", READER)),
                   shader(READER, "UsdPrimvarReader_float2", val("varname", "st")))
    diag = Diagnostics()
    ci = run_program(lower_material(mat, diag).surface, points(1, LiteralPrimvars(st=[[0.5, 0.5]])))["Ci"]
    assert [w.where for w in diag.by_category("type-mismatch")] == [f"{SURF}.inputs:emissiveColor"]
    np.testing.assert_allclose(ci[0], 0.0)


# ---------------------------------------------------------------------------
# the displayColor fallback


@pytest.mark.parametrize("mat, at_fault", [
    (material(surface(shader_id="arnold:standard_surface")), SURF),
    (material(surface(), surface=None), MAT),
], ids=["other-surface-shader", "no-surface"])
def test_material_without_preview_surface_falls_back_to_display_color(mat, at_fault):
    diag = Diagnostics()
    programs = lower_material(mat, diag)
    assert programs.path == FALLBACK_MATERIAL_PATH
    # The warning names the prim at fault: the unknown shader, else the material.
    assert [w.where for w in diag.by_category("unsupported-material")] == [at_fault]
    # Lambert with L = N and Cl = pi returns the diffuse colour itself.
    pv = LiteralPrimvars(displayColor=[[0.9, 0.5, 0.1]], displayOpacity=[0.4])
    out = run_program(programs.surface, points(1, pv), lights=[delta_light_along_n([math.pi] * 3)])
    np.testing.assert_allclose(out["Ci"][0], np.array([0.9, 0.5, 0.1]) * 0.4, rtol=1e-5)
    assert out["Oi"][0] == pytest.approx(0.4)
    assert run_program(programs.opacity, points(1, pv))["Oi"][0] == pytest.approx(0.4)


# ---------------------------------------------------------------------------
# opacity: static opaque flag and opacityMode


@pytest.mark.parametrize("inputs, opaque", [
    ((), True),
    ((val("opacity", 1.0),), True),
    ((val("opacity", 0.5),), False),
    ((con("opacity", READER),), False),
    ((val("opacity", 0.6), val("opacityThreshold", 0.5)), True),
    ((val("opacity", 0.4), val("opacityThreshold", 0.5)), False),
    ((val("opacityThreshold", 0.5),), True),
], ids=["default", "one", "half", "connected", "above-threshold", "below-threshold",
        "threshold-only"])
def test_opaque_flag(inputs, opaque):
    mat = material(surface(*inputs),
                   shader(READER, "UsdPrimvarReader_float", val("varname", "o")))
    assert lower_material(mat).opaque is opaque


def unvalued(name):
    """What the delegate produces for an input connected to a material
    interface input that holds no value: no value, the interface's path."""
    return ShaderInput(name, "float", value=None, param_path=f"{MAT}.inputs:{name}_knob",
                       authored=False)


@pytest.mark.parametrize("inputs, opaque, default", [
    ((unvalued("opacity"),), True, ("opacity", 1.0)),
    ((val("opacity", 0.5), unvalued("opacityThreshold")), False, ("opacityThreshold", 0.0)),
], ids=["opacity", "opacityThreshold"])
def test_input_without_a_value_takes_its_schema_default(inputs, opaque, default):
    programs = lower_material(material(surface(*inputs)))
    name, value = default
    assert params_by_path(programs.surface)[f"{MAT}.inputs:{name}_knob"].default == value
    assert programs.opaque is opaque


def test_unknown_opacity_mode_warns_and_behaves_as_transparent():
    lights = [delta_light_along_n([math.pi] * 3, specular=1.0)]
    common = (val("opacity", 0.25), val("emissiveColor", (0.1, 0.2, 0.3)))
    diag = Diagnostics()
    bad = lower_material(material(surface(val("opacityMode", "ghostly"), *common)), diag)
    good = lower_material(material(surface(val("opacityMode", "transparent"), *common)))
    assert [w.where for w in diag.by_category("bad-value")] == [f"{SURF}.inputs:opacityMode"]
    np.testing.assert_array_equal(run_program(bad.surface, points(), lights=lights)["Ci"],
                                  run_program(good.surface, points(), lights=lights)["Ci"])


def test_authored_displacement_is_reported_as_unsupported():
    diag = Diagnostics()
    lower_material(material(surface(val("displacement", 0.1))), diag)
    assert [w.where for w in diag.by_category("unsupported-input")] == \
        [f"{SURF}.inputs:displacement"]


def test_connection_cycle_is_an_error_naming_the_material_and_its_shaders():
    # Two transforms feeding each other, the second feeding the emission:
    # neither has a value to compute.
    a, b_ = f"{MAT}/A", f"{MAT}/B"
    mat = material(surface(con("emissiveColor", b_, "result")),
                   shader(a, "UsdTransform2d", con("in", b_, "result")),
                   shader(b_, "UsdTransform2d", con("in", a, "result")))
    with pytest.raises(InputError, match="cycle") as info:
        lower_material(mat, Diagnostics())
    assert info.value.where == MAT
    assert f"{b_} -> {a} -> {b_}" in info.value.message
