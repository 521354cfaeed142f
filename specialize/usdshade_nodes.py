"""UsdPreviewSurface and its pattern nodes, written once in the shading IR.

docs/architecture.md sections 3.2 and 4.  Each function emits the IR of one UsdShade node
type given IR expressions for its inputs (already resolved by the front-end:
a connection becomes the upstream node's expression, a value becomes a
`Param` carrying the USD attribute path).  Input names, types and defaults
follow the definitions usd-core ships in
`pxr/pluginfo/usdShaders/resources/shaders/shaderDefs.usda`.

The surface model (UsdPreviewSurface specification):

* Lambert diffuse, weighted by ``1 - metallic`` in the metallic workflow;
* GGX specular (``alpha = roughness^2``) with the separable Smith masking term
  and Schlick Fresnel from F0 to F90: metallic workflow
  ``F0 = mix(((1-ior)/(1+ior))^2, diffuseColor, metallic)``,
  ``F90 = mix(1, diffuseColor, metallic)``; specular workflow
  ``F0 = specularColor``, ``F90 = 1``;
* clearcoat: a second, white GGX lobe (``clearcoatRoughness``, F0 from ior)
  that attenuates the base layer by ``1 - clearcoat * Fc``;
* emission added unlit;
* opacity: ``opacityThreshold > 0`` turns opacity into a 0/1 cut-out;
  ``opacityMode = "transparent"`` scales only the diffuse term by opacity (clear
  glass keeps its highlights), ``"presence"`` scales the whole response;
  ``Ci`` is premultiplied radiance and ``Oi`` the compositing opacity;
* ``normal`` is a tangent-space normal; the tangent frame comes from the
  derivatives of the texture coordinates feeding the normal map;
* ``displacement`` is not supported (reported), ``occlusion`` is ignored, as
  the specification allows path tracers to do.

Lighting arrives through the light loop: ``Cl`` is the light sample's
contribution (radiance over sampling density, shadowed), ``L`` the unit
direction towards it, ``light_diffuse``/``light_specular`` the UsdLux lobe
multipliers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import ir
from .ir import COLOR, FLOAT, FLOAT2, FLOAT4, INT, NORMAL, Expr, Variable
from .ir_builder import (ProgramBuilder, call, color, dot, float2, mix, normalize, saturate,
                         select, sqrt, vmax)

INV_PI = 1.0 / math.pi
MIN_ROUGHNESS = 0.01  # keeps GGX finite; a mirror needs BSDF sampling we do not do

# name -> (IR type, default) from shaderDefs.usda
PREVIEW_SURFACE_INPUTS: dict[str, tuple[ir.IRType, object]] = {
    "diffuseColor": (COLOR, (0.18, 0.18, 0.18)),
    "emissiveColor": (COLOR, (0.0, 0.0, 0.0)),
    "useSpecularWorkflow": (INT, 0),
    "specularColor": (COLOR, (0.0, 0.0, 0.0)),
    "metallic": (FLOAT, 0.0),
    "roughness": (FLOAT, 0.5),
    "clearcoat": (FLOAT, 0.0),
    "clearcoatRoughness": (FLOAT, 0.01),
    "opacity": (FLOAT, 1.0),
    "opacityThreshold": (FLOAT, 0.0),
    "ior": (FLOAT, 1.5),
    "normal": (NORMAL, (0.0, 0.0, 1.0)),
    "displacement": (FLOAT, 0.0),
    "occlusion": (FLOAT, 1.0),
}
PREVIEW_SURFACE_TOKENS = {"opacityMode": "transparent"}

UV_TEXTURE_INPUTS: dict[str, tuple[ir.IRType, object]] = {
    "st": (FLOAT2, (0.0, 0.0)),
    "fallback": (FLOAT4, (0.0, 0.0, 0.0, 1.0)),
    "scale": (FLOAT4, (1.0, 1.0, 1.0, 1.0)),
    "bias": (FLOAT4, (0.0, 0.0, 0.0, 0.0)),
}
UV_TEXTURE_TOKENS = {"file": "", "wrapS": "useMetadata", "wrapT": "useMetadata",
                     "sourceColorSpace": "auto"}
WRAP_MODES = ("black", "clamp", "repeat", "mirror", "useMetadata")
UV_TEXTURE_TOKEN_VALUES = {"wrapS": WRAP_MODES, "wrapT": WRAP_MODES,
                           "sourceColorSpace": ("raw", "sRGB", "auto")}

TRANSFORM2D_INPUTS: dict[str, tuple[ir.IRType, object]] = {
    "in": (FLOAT2, (0.0, 0.0)),
    "rotation": (FLOAT, 0.0),
    "scale": (FLOAT2, (1.0, 1.0)),
    "translation": (FLOAT2, (0.0, 0.0)),
}

PRIMVAR_READER_TYPES: dict[str, tuple[ir.IRType, object]] = {
    "float": (FLOAT, 0.0),
    "float2": (FLOAT2, (0.0, 0.0)),
    "float3": (ir.FLOAT3, (0.0, 0.0, 0.0)),
    "float4": (FLOAT4, (0.0, 0.0, 0.0, 0.0)),
    "int": (FLOAT, 0.0),
    "normal": (NORMAL, (0.0, 0.0, 0.0)),
    "point": (ir.POINT, (0.0, 0.0, 0.0)),
    "vector": (ir.VECTOR, (0.0, 0.0, 0.0)),
}


# --------------------------------------------------------------------------
# Pattern nodes
# --------------------------------------------------------------------------

def uv_texture(inputs: dict[str, Expr], tokens: dict[str, str]) -> dict[str, Expr]:
    """UsdUVTexture: filtered lookup, ``value * scale + bias``, or ``fallback``
    when the file cannot be read.  Returns every output by name."""
    file = tokens["file"]
    # The lookup itself ignores the fallback (the select below applies it), so
    # editing a fallback never touches the cached texture lookup.
    texel = call("texture", file, inputs["st"], tokens["wrapS"], tokens["wrapT"],
                 tokens["sourceColorSpace"], ir.Const((0.0, 0.0, 0.0, 0.0), FLOAT4))
    valid = call("texture_valid", file, tokens["sourceColorSpace"])
    rgba = select(valid, texel * inputs["scale"] + inputs["bias"], inputs["fallback"])
    return {"rgba": rgba, "rgb": call("to_float3", call("xyz", rgba)),
            "r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}


def transform_2d(inputs: dict[str, Expr]) -> dict[str, Expr]:
    """UsdTransform2d: ``in * scale * rotate + translation`` (rotation in
    degrees, counter-clockwise)."""
    scaled = inputs["in"] * inputs["scale"]
    angle = call("radians", inputs["rotation"])
    c, s = call("cos", angle), call("sin", angle)
    rotated = float2(scaled[0] * c - scaled[1] * s, scaled[0] * s + scaled[1] * c)
    return {"result": rotated + inputs["translation"]}


def primvar_reader(b: ProgramBuilder, value_type: str, varname: str,
                   fallback: Expr) -> dict[str, Expr]:
    """UsdPrimvarReader_*: the named primvar at the shading point, or the
    fallback on geometry that lacks it."""
    t, _ = PRIMVAR_READER_TYPES[value_type]
    return {"result": b.primvar(varname, t, fallback)}


# --------------------------------------------------------------------------
# The surface
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class NormalMapFrame:
    """How to build the tangent frame of a normal map: the primvar that
    parameterizes it and the 2x2 matrix ``M`` (row-major) mapping primvar st to
    the texture st (UsdTransform2d's scale and rotation), as IR expressions."""

    varname: str
    matrix: tuple[Expr, Expr, Expr, Expr] | None = None


def _ggx_d(n_dot_h: Expr, sin2_h: Expr, alpha: Expr) -> Expr:
    """GGX's D with its denominator ``cos^2 (a^2 - 1) + 1`` written as
    ``a^2 cos^2 + sin^2``: near the peak of a glossy coat (a^2 ~ 1e-7) the
    textbook form cancels catastrophically in float32, and the GPU's fused
    multiply-adds then disagree with numpy by percents.  ``sin2_h`` comes from
    a cross product, which keeps its relative precision as it vanishes."""
    a2 = alpha * alpha
    denom = a2 * n_dot_h * n_dot_h + sin2_h
    return a2 * INV_PI / vmax(denom * denom, 1e-30)


def _smith_g1(n_dot_x: Expr, alpha: Expr) -> Expr:
    a2 = alpha * alpha
    return 2.0 * n_dot_x / vmax(n_dot_x + sqrt(a2 + (1.0 - a2) * n_dot_x * n_dot_x), 1e-12)


def _schlick(f0: Expr, f90: Expr, v_dot_h: Expr) -> Expr:
    m = saturate(1.0 - v_dot_h)
    m2 = m * m
    return f0 + (f90 - f0) * (m2 * m2 * m)


def _perturbed_normal(b: ProgramBuilder, nf: Variable, tangent_normal: Expr,
                      frame: NormalMapFrame) -> None:
    """Replace ``nf`` by the tangent-space normal mapped into world space."""
    dp_ds = call("surface_tangent", frame.varname, ir.Const(0, INT))
    dp_dt = call("surface_tangent", frame.varname, ir.Const(1, INT))
    if frame.matrix is not None:
        # dP/d(st') = dP/d(st) * M^-1 where st' = M st + t.
        m00, m01, m10, m11 = frame.matrix
        det = m00 * m11 - m01 * m10
        safe = select(call("abs", det) > 1e-12, det, 1.0)
        i00, i01, i10, i11 = m11 / safe, -m01 / safe, -m10 / safe, m00 / safe
        dp_ds, dp_dt = dp_ds * i00 + dp_dt * i10, dp_ds * i01 + dp_dt * i11
    n = nf.ref()
    t_raw = dp_ds - n * dot(n, dp_ds)
    t_len = call("length", t_raw)
    # Degenerate parameterisation: keep the geometric normal.
    with b.if_(t_len > 1e-12):
        t = b.var("tangent", t_raw / t_len)
        bt = call("cross", n, t.ref())
        # Keep the bitangent on the side of dP/dt (mirrored UVs).
        bsign = select(dot(bt, dp_dt) < 0.0, -1.0, 1.0)
        ts = normalize(tangent_normal)
        mapped = normalize(t.ref() * ts[0] + bt * (ts[1] * bsign) + n * ts[2])
        b.set(nf, call("to_normal", mapped))


def preview_surface(b: ProgramBuilder, inputs: dict[str, Expr], opacity_mode: str,
                    normal_frame: NormalMapFrame | None) -> None:
    """Emit the body of a UsdPreviewSurface surface program: outputs Ci, Oi, N."""
    opacity = _effective_opacity(inputs)
    if b.kind == "opacity":
        b.output("Oi", opacity)
        return

    nn = normalize(b.global_("N"))
    ng = normalize(b.global_("Ng"))
    incident = b.global_("I")
    view = b.var("V", -incident)
    # Perturb the normal on the front side (oriented with Ng), then turn it
    # to the eye: a double-sided back face shows the flipped bumped normal.
    nf = b.var("Nf", select(dot(nn, ng) < 0.0, -nn, nn))
    if normal_frame is not None:
        _perturbed_normal(b, nf, inputs["normal"], normal_frame)
    b.set(nf, call("faceforward", nf.ref(), incident, ng))

    diffuse_color = inputs["diffuseColor"]
    metallic = saturate(inputs["metallic"])
    ior = inputs["ior"]
    f0_ior = b.var("f0_ior", ((1.0 - ior) / vmax(1.0 + ior, 1e-6)) ** 2.0)
    use_specular = inputs["useSpecularWorkflow"] != ir.Const(0, INT)
    white = color(1.0)
    f0 = b.var("F0", select(use_specular, inputs["specularColor"],
                            mix(color(f0_ior.ref()), diffuse_color, metallic)))
    f90 = b.var("F90", select(use_specular, white, mix(white, diffuse_color, metallic)))
    kd = b.var("kd", select(use_specular, diffuse_color, diffuse_color * (1.0 - metallic)))
    alpha = b.var("alpha", vmax(inputs["roughness"], MIN_ROUGHNESS) ** 2.0)
    clearcoat = b.var("clearcoat", saturate(inputs["clearcoat"]))
    coat_alpha = b.var("coat_alpha", vmax(inputs["clearcoatRoughness"], MIN_ROUGHNESS) ** 2.0)
    n_dot_v = b.var("NdotV", vmax(dot(nf.ref(), view.ref()), 1e-4))

    irradiance = b.var("diffuse_irradiance", color(0.0))
    specular = b.var("specular", color(0.0))
    with b.illuminance():
        light_dir = b.light("L")
        cl = b.light("Cl")
        n_dot_l = b.var("NdotL", dot(nf.ref(), light_dir))
        with b.if_(n_dot_l > 0.0):
            h = b.var("H", normalize(light_dir + view.ref()))
            n_dot_h = saturate(dot(nf.ref(), h.ref()))
            n_cross_h = call("cross", nf.ref(), h.ref())
            sin2_h = b.var("sin2_NH", dot(n_cross_h, n_cross_h))
            v_dot_h = b.var("VdotH", saturate(dot(view.ref(), h.ref())))
            fresnel = _schlick(f0.ref(), f90.ref(), v_dot_h.ref())
            # Smith-GGX specular: D G F / (4 NdotL NdotV), times NdotL.
            geometric = (_smith_g1(n_dot_l.ref(), alpha.ref())
                         * _smith_g1(n_dot_v.ref(), alpha.ref()))
            spec_lobe = (_ggx_d(n_dot_h, sin2_h.ref(), alpha.ref()) * geometric
                         / (4.0 * n_dot_v.ref()))
            coat_f = _schlick(f0_ior.ref(), 1.0, v_dot_h.ref())
            coat_lobe = (clearcoat.ref() * coat_f
                         * _ggx_d(n_dot_h, sin2_h.ref(), coat_alpha.ref())
                         * _smith_g1(n_dot_l.ref(), coat_alpha.ref())
                         * _smith_g1(n_dot_v.ref(), coat_alpha.ref()) / (4.0 * n_dot_v.ref()))
            base = 1.0 - clearcoat.ref() * coat_f
            spec_weight = cl * b.light("light_specular")
            b.set(specular, specular.ref() + spec_weight * (fresnel * (spec_lobe * base) + coat_lobe))
            b.set(irradiance, irradiance.ref()
                  + cl * (b.light("light_diffuse") * n_dot_l.ref() * base * INV_PI))

    emission = inputs["emissiveColor"]
    diffuse = kd.ref() * irradiance.ref()
    if opacity_mode == "presence":
        b.output("Ci", (emission + diffuse + specular.ref()) * opacity)
    else:
        b.output("Ci", emission + diffuse * opacity + specular.ref())
    b.output("Oi", opacity)
    b.output("N", nf.ref())


def _effective_opacity(inputs: dict[str, Expr]) -> Expr:
    """Cut-out when opacityThreshold > 0 (0 below the threshold, 1 at or
    above it), otherwise the clamped opacity."""
    opacity = saturate(inputs["opacity"])
    threshold = inputs["opacityThreshold"]
    cut = select(opacity >= threshold, 1.0, 0.0)
    return select(threshold > 0.0, cut, opacity)


__all__ = ["PREVIEW_SURFACE_INPUTS", "PREVIEW_SURFACE_TOKENS", "UV_TEXTURE_INPUTS",
           "UV_TEXTURE_TOKENS", "UV_TEXTURE_TOKEN_VALUES", "WRAP_MODES", "TRANSFORM2D_INPUTS", "PRIMVAR_READER_TYPES", "NormalMapFrame",
           "uv_texture", "transform_2d", "primvar_reader", "preview_surface"]
