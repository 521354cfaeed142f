"""MaterialX procedural, geometric and texture nodes written once in the IR.

docs/architecture.md section 3.2, front-end 2.  The MaterialX specification
(Standard Nodes: procedural, geometric, texture, and the ``normalmap`` math
node) defines these nodes; the *atomic* definitions - those the library
implements in GLSL source (``libraries/stdlib/genglsl``) - are lowered here,
one implementation per category covering every type variant (the node-graph
variants, ``noise2d_color3`` and friends, are expanded by the front-end from
the library's graphs and end up here through their atomic inner nodes).  The
semantics are MaterialX's GLSL in float32:

* **Noises.**  Perlin, cell and Worley noise are `builtins.py`'s
  ``mx_perlin_noise``/``mx_cell_noise``/``mx_worley_noise`` primitives,
  copies of ``lib/mx_noise.glsl`` (lookup3 hash, gradient tables, the
  0.6616/0.9820 scales) that equal MaterialX's GLSL to the bit (Worley
  distances to a few ulp, see there).  ``noise2d/3d`` is ``noise * amplitude +
  pivot``; the 4-channel variants take their fourth channel from the float
  noise at an offset position, as the GLSL does.  ``fractal2d/3d`` is an IR
  loop (``for octave < MAX_OCTAVES``, breaking at ``octaves``): MaterialX's
  ``for (i = 0; i < octaves; i++)`` has a run-time bound, the IR needs a
  static one (paper section 3.2.1), so at most `MAX_OCTAVES` octaves are
  summed - more is below float32 resolution at the default diminish of 0.5.
  ``worleynoise`` uses the Euclidean metric, as the nodes do; ``style`` 0 is
  the distance, 1 the cell noise of the nearest feature point.
* **Ramps and splits** follow the GLSL: ``mix(a, b, clamp(t, 0, 1))``.  The
  splits' edge is antialiased in MaterialX over the pixel footprint
  (``mx_aastep``, screen derivatives of the texture coordinate); a shading
  sample has no screen neighbours, so the split is the zero-footprint limit
  - ``valuer``/``valuet`` where the coordinate is at or past ``center``.
* **Flakes** (``flake2d/3d``): the 3x3x3 cell search of ``lib/mx_flake.glsl``
  as nested IR loops on the cell-noise primitives; its ``continue``s are one
  ``select`` per cell (every step is total), so an editable ``coverage``
  makes no control flow dynamic.
* **Geometric nodes** read the `LoweringContext` (``position``, ``normal``,
  ``tangent``, ``bitangent`` in their ``space``, ``texcoord``, primvars,
  ``viewdirection``) and return MaterialX's ``vector3`` as VECTOR.
  ``geomcolor`` reads the primvar ``displayColor`` for index 0 (USD's one
  per-vertex colour; the float variant its red channel, the color4 variant
  ``displayOpacity`` as alpha) with USD's display fallbacks, grey 0.18 and
  opacity 1; other indices have no USD counterpart and read the fallback.
  ``geompropvalue`` reads the named primvar, else ``default``;
  ``geompropvalueuniform`` (a string primvar) yields its ``default``: the IR
  has no string-valued primvars.
* **image** is the IR's ``texture`` lookup (trilinear, anisotropic - see
  `textures.py`) at ``texcoord``: MaterialX's texture coordinate has (0, 0)
  at the image's lower-left corner like USD's ``st``, so no flip.
  ``uaddressmode``/``vaddressmode`` constant, clamp, periodic and mirror are
  our wrap modes black, clamp, repeat and mirror; MaterialX's "constant"
  border is the ``default`` value, ours transparent black, so a non-zero
  ``default`` is added for the share of the filter that fell outside (the
  coverage, from a second, clamped lookup: `_border_coverage`).
  ``default`` is also the value when the file cannot be read.
  ``filtertype`` closest moves the coordinates to texel centres
  (`_texel_centre`); cubic is filtered linearly (warned): the texture
  built-in has one filter.  The file's colour space
  (``file.colorspace`` token) decodes colour outputs: ``srgb_texture`` is
  our sRGB decoding - applied before filtering, where MaterialX's colour
  transform follows the filtered lookup - ``lin_rec709``/``raw``/none raw,
  anything else raw with a warning; float and vector outputs are never
  colour-managed, as in MaterialX.  ``layer``, ``framerange``,
  ``frameoffset`` and ``frameendaction`` select image sequences and layers
  we do not read: ignored.  Channel expansion of 1- and 2-channel files is
  `textures.py`'s (UsdUVTexture's).
* **normalmap** is ``mx_normalmap``: the tangent-space value (0 maps to
  +Z) scaled per axis and rotated into the given ``normal``, ``tangent``,
  ``bitangent`` frame, normalized; the result is in that frame's space
  (world for the default geometric properties).
* **hextiledimage / hextilednormalmap** (``lib/mx_hextile.glsl``): three
  randomly rotated, scaled and offset lookups on a hexagonal tiling, blended
  by luminance-sharpened barycentric weights (normals as surface
  gradients).  MaterialX passes ``textureGrad`` the coordinate's screen
  derivatives rotated and scaled per tile; here each tile coordinate is a
  pure IR expression of the texture coordinate, so the texture footprint
  the interpreter derives from it is that same rotated, scaled derivative.
  The address mode is periodic (MaterialX binds the sampler so).  The tiling
  is computed where MaterialX's GL renderer computes it, in v-flipped
  coordinates (``fileTextureVerticalFlip``: its ``mx_transform_uv`` returns
  ``1 - v``), so the tiles fall where MaterialX draws them; the tile hash
  (the fract of products near 1e4, where one ulp is 1e-3 of a tile offset)
  sums its dot product in the order Mesa's llvmpipe does.

Excluded, with the reason recorded in the registry: ``heighttonormal``
(screen-space derivatives of an arbitrary upstream value).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from . import ir
from .ir import (COLOR, FLOAT, FLOAT2, FLOAT3, FLOAT4, INT, STRING, VECTOR, Const, Expr,
                 IRType, as_expr, call)
from .ir_builder import clamp, dot, mix, normalize, select, sqrt
from .materialx_nodes import NodeCall, exclude, node

Outputs = dict[str, Any]

# The most octaves a fractal noise sums: MaterialX's loop bound is the
# ``octaves`` input, which the IR's static loop bound caps (clamped, not an
# error).  With diminish 0.5 the 17th octave weighs 2^-16 of the first.
MAX_OCTAVES = 16

# Offsets of the extra float channel of the 2- and 4-channel noises
# (mx_noise2d/3d_vector4 and mx_fractal*_noise_vec2/vec4).
NOISE_W_OFFSET_2D = (19.0, 73.0)
NOISE_W_OFFSET_3D = (19.0, 73.0, 29.0)
FRACTAL_OFFSET_2D = (19.0, 193.0)
FRACTAL_OFFSET_3D = (19.0, 193.0, 17.0)

# The image node's address modes as our wrap modes (textures.WRAP_MODES).
ADDRESS_MODES = {"constant": "black", "clamp": "clamp", "periodic": "repeat",
                 "mirror": "mirror"}
# MaterialX colour spaces of a file and our texture decoding of them.
FILE_COLOR_SPACES = {"srgb_texture": "sRGB", "lin_rec709": "raw", "raw": "raw", "": "raw"}

# USD's display colour and opacity fallbacks (what a renderer shows for a
# gprim without them).
DISPLAY_COLOR_FALLBACK = (0.18, 0.18, 0.18)
DISPLAY_OPACITY_FALLBACK = 1.0

# mx_flake.glsl constants, folded in float32 as the GLSL compiler folds them.
_F32 = np.float32
M_PI_F32 = float(_F32(math.pi))
TWO_PI_F32 = float(_F32(M_PI_F32) * _F32(2.0))
FLAKE_DIAMETER = float(_F32(1.5) / np.sqrt(_F32(3.0)))
FLAKE_REACH2 = float(_F32(FLAKE_DIAMETER) * _F32(FLAKE_DIAMETER) * _F32(3.0))
FLAKE_DENSITY_FIT = (-26.19771808, 26.39663835, 85.53857017, -102.35069432,
                     -101.42634862, 118.45082288)
FLAKE_ID_SCALE = 16777215.0  # 2^24 - 1, exact in float32
# lib/mx_math.glsl's M_FLOAT_EPS: the surface-gradient guard.
M_FLOAT_EPS = 1e-8


# --------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------

def _as_type(expr: Any, t: IRType) -> Expr:
    """``expr`` as the declared MaterialX type ``t`` where only the IR role
    differs (a POINT or FLOAT3 where MaterialX says vector3 or color3)."""
    expr = as_expr(expr)
    if expr.type == t:
        return expr
    if t in ir.TRIPLES and expr.type.width in (1, 3) and expr.type.kind == "float":
        return call(f"to_{t.name}", expr)
    if t == FLOAT and expr.type.kind in ("int", "bool") and expr.type.width == 1:
        return call("to_float", expr)
    if t == INT and expr.type.kind == "float" and expr.type.width == 1:
        return call("to_int", expr)
    return expr


def _out(c: NodeCall, value: Any, name: str = "out") -> Outputs:
    return {name: _as_type(value, c.output_type(name))}


def _width(c: NodeCall, name: str = "out") -> int:
    return c.output_type(name).width


def _token(c: NodeCall, name: str) -> str:
    """A string input's compile-time value (the library default if absent)."""
    if name in c.tokens:
        return str(c.tokens[name])
    declared = c.definition.input(name)
    return "" if declared is None or declared.default is None else str(declared.default)


def _static_int(c: NodeCall, name: str, default: int = 0) -> int:
    """A uniform integer input (``index``) at compile time: a constant's
    value, a parameter's authored value (editing it is not dynamic)."""
    value = c.inputs.get(name)
    if isinstance(value, Const):
        return int(np.asarray(value.value).reshape(-1)[0])
    if isinstance(value, ir.Param):
        return int(np.asarray(value.default).reshape(-1)[0])
    if value is not None:
        c.warn("uniform-input", f"input {name} must be a constant; using {default}")
    return default


def _space(c: NodeCall) -> str:
    """The ``space`` token: MaterialX's "model" is object space."""
    space = _token(c, "space") or "object"
    if space == "model":
        return "object"
    if space not in ("object", "world"):
        c.warn("unsupported-space", f"space {space!r} is not supported; using object space")
        return "object"
    return space


def _float4(xyz: Expr, w: Expr) -> Expr:
    return call("make_float4", xyz[0], xyz[1], xyz[2], w)


def _offset(p: Expr, offset: Sequence[float]) -> Expr:
    return p + Const(tuple(offset), FLOAT2 if len(offset) == 2 else FLOAT3)


def _is_zero(expr: Expr) -> bool:
    return isinstance(expr, Const) and not np.any(np.asarray(expr.value, np.float64))


# --------------------------------------------------------------------------
# procedural2d / procedural3d: noises
# --------------------------------------------------------------------------

def _noise_position(c: NodeCall) -> Expr:
    return c.inputs["texcoord"] if "texcoord" in c.inputs else c.inputs["position"]


@node("noise2d", "noise3d")
def noise(c: NodeCall) -> Outputs:
    """mx_noise2d/3d_*: Perlin noise * amplitude + pivot."""
    p = _noise_position(c)
    width = _width(c)
    if width == 1:
        value = call("mx_perlin_noise", p)
    elif width in (2, 3):
        value = call("mx_perlin_noise3", p)
        if width == 2:
            value = call("xy", value)
    else:
        w_offset = NOISE_W_OFFSET_2D if p.type.width == 2 else NOISE_W_OFFSET_3D
        value = _float4(call("mx_perlin_noise3", p),
                        call("mx_perlin_noise", _offset(p, w_offset)))
    return _out(c, value * c.inputs["amplitude"] + c.inputs["pivot"])


@node("fractal2d", "fractal3d")
def fractal(c: NodeCall) -> Outputs:
    """mx_fractal2d/3d_*: ``octaves`` octaves of Perlin noise, each at
    ``lacunarity`` times the frequency and ``diminish`` times the amplitude
    of the last, times ``amplitude`` - as an IR loop of at most MAX_OCTAVES."""
    b = c.b
    p = _noise_position(c)
    width = _width(c)
    offset = FRACTAL_OFFSET_2D if p.type.width == 2 else FRACTAL_OFFSET_3D
    # The sums the GLSL keeps: the 3-channel noise at p (3 and 4 channels),
    # the float noise at p (1 and 2 channels) and at p + offset (the second
    # channel of 2, the fourth of 4) - one loop, as their octaves agree.
    total3 = b.var("fractal_sum3", Const((0.0, 0.0, 0.0), FLOAT3)) if width >= 3 else None
    total0 = b.var("fractal_sum0", 0.0) if width <= 2 else None
    total1 = b.var("fractal_sum1", 0.0) if width in (2, 4) else None
    weight = b.var("fractal_weight", 1.0)
    at = b.var("fractal_p", p)
    at_offset = b.var("fractal_q", _offset(p, offset)) if width in (2, 4) else None
    octaves = c.inputs["octaves"]
    lacunarity, diminish = c.inputs["lacunarity"], c.inputs["diminish"]
    with b.for_range("octave", 0, MAX_OCTAVES) as octave:
        with b.if_(octave.ref() >= octaves):
            b.break_()
        if total3 is not None:
            b.set(total3, total3.ref() + weight.ref() * call("mx_perlin_noise3", at.ref()))
        if total0 is not None:
            b.set(total0, total0.ref() + weight.ref() * call("mx_perlin_noise", at.ref()))
        if total1 is not None:
            b.set(total1, total1.ref() + weight.ref() * call("mx_perlin_noise", at_offset.ref()))
        b.set(weight, weight.ref() * diminish)
        b.set(at, at.ref() * lacunarity)
        if at_offset is not None:
            b.set(at_offset, at_offset.ref() * lacunarity)
    if width == 1:
        value = total0.ref()
    elif width == 2:
        value = call("make_float2", total0.ref(), total1.ref())
    elif width == 3:
        value = total3.ref()
    else:
        value = _float4(total3.ref(), total1.ref())
    return _out(c, value * c.inputs["amplitude"])


@node("cellnoise2d", "cellnoise3d")
def cellnoise(c: NodeCall) -> Outputs:
    """mx_cellnoise2d/3d_float: one value in [0, 1] per unit lattice cell."""
    return _out(c, call("mx_cell_noise", _noise_position(c)))


@node("worleynoise2d", "worleynoise3d")
def worleynoise(c: NodeCall) -> Outputs:
    """mx_worleynoise2d/3d_*: Euclidean Worley noise of ``jitter``; the
    1-3 nearest distances (style 0) or the nearest cell's noise (style 1)."""
    op = {1: "mx_worley_noise", 2: "mx_worley_noise2", 3: "mx_worley_noise3"}[_width(c)]
    value = call(op, _noise_position(c), c.inputs["jitter"], c.inputs["style"],
                 Const(0, INT))
    return _out(c, value)


# --------------------------------------------------------------------------
# procedural2d: ramps and splits
# --------------------------------------------------------------------------

@node("ramplr")
def ramplr(c: NodeCall) -> Outputs:
    """mx_ramplr: valuel to valuer along texcoord.x, clamped to [0, 1]."""
    t = clamp(c.inputs["texcoord"][0], 0.0, 1.0)
    return _out(c, mix(c.inputs["valuel"], c.inputs["valuer"], t))


@node("ramptb")
def ramptb(c: NodeCall) -> Outputs:
    """mx_ramptb: valueb to valuet along texcoord.y, clamped to [0, 1]."""
    t = clamp(c.inputs["texcoord"][1], 0.0, 1.0)
    return _out(c, mix(c.inputs["valueb"], c.inputs["valuet"], t))


@node("splitlr")
def splitlr(c: NodeCall) -> Outputs:
    """mx_splitlr at zero footprint: valuer where texcoord.x >= center."""
    past = c.inputs["texcoord"][0] >= c.inputs["center"]
    return _out(c, select(past, c.inputs["valuer"], c.inputs["valuel"]))


@node("splittb")
def splittb(c: NodeCall) -> Outputs:
    """mx_splittb at zero footprint: valuet where texcoord.y >= center."""
    past = c.inputs["texcoord"][1] >= c.inputs["center"]
    return _out(c, select(past, c.inputs["valuet"], c.inputs["valueb"]))


# --------------------------------------------------------------------------
# procedural2d / procedural3d: flakes (lib/mx_flake.glsl)
# --------------------------------------------------------------------------

def _flake_probability(coverage: Expr) -> Expr:
    """mx_flake_density_to_probability: a rational fit of flake coverage."""
    a, b_, cc, d, e, f = FLAKE_DENSITY_FIT
    x = clamp(coverage, 0.0, 1.0)
    xx = x * x
    return (a * xx + b_ * x) / (cc * xx * x + d * xx + e * x + f)


def _rotate_flake(p: Expr, rand: Expr) -> Expr:
    """mx_rotate_flake: Arvo's random rotation of ``p`` by three uniforms;
    the GLSL matrix is column-major, so row i of the product sums the
    columns' component i times p.x, p.y, p.z in that order."""
    theta = TWO_PI_F32 * rand[0]
    phi = TWO_PI_F32 * rand[1]
    z = rand[2] * 2.0
    r = sqrt(z)
    vx = call("sin", phi) * r
    vy = call("cos", phi) * r
    vz = sqrt(2.0 - z)
    s_theta, c_theta = call("sin", theta), call("cos", theta)
    sx = vx * c_theta - vy * s_theta
    sy = vx * s_theta + vy * c_theta
    col0 = (vx * sx - c_theta, vx * sy - s_theta, vx * vz)
    col1 = (vy * sx + s_theta, vy * sy - c_theta, vy * vz)
    col2 = (vz * sx, vz * sy, 1.0 - z)
    px, py, pz = p[0], p[1], p[2]
    return call("make_float3", *(col0[i] * px + col1[i] * py + col2[i] * pz for i in range(3)))


@node("flake2d", "flake3d")
def flake(c: NodeCall) -> Outputs:
    """mx_flake2d/3d: the highest-priority flake among the 3x3x3 cells around
    ``position / size`` (flake2d: texcoord at z = 0) - its id, random value,
    presence (priority) and a GGX-distributed flake normal about ``normal``."""
    b = c.b
    if "texcoord" in c.inputs:
        uv = c.inputs["texcoord"]
        position = call("make_float3", uv[0], uv[1], 0.0)
    else:
        position = c.inputs["position"]
    size, roughness = c.inputs["size"], c.inputs["roughness"]
    normal, tangent = c.inputs["normal"], c.inputs["tangent"]
    bitangent = c.inputs["bitangent"]
    probability = b.var("flake_probability", _flake_probability(c.inputs["coverage"]))
    scaled = b.var("flake_P", call("to_float3", position) / size)
    base = b.var("flake_base", call("floor", scaled.ref()))
    priority_best = b.var("flake_priority", 0.0)
    cell_best = b.var("flake_cell", Const((0.0, 0.0, 0.0), FLOAT3))
    with b.for_range("flake_i", -1, 2) as i:
        with b.for_range("flake_j", -1, 2) as j:
            with b.for_range("flake_k", -1, 2) as k:
                step = call("make_float3", call("to_float", i.ref()), call("to_float", j.ref()),
                            call("to_float", k.ref()))
                cell = b.var("flake_cell_pos", base.ref() + step)
                pp = b.var("flake_PP", scaled.ref() - cell.ref() - 0.5)
                cell4 = call("make_float4", cell.ref()[0], cell.ref()[1], cell.ref()[2], 3.0)
                priority = b.var("flake_candidate", call("mx_cell_noise", cell4))
                rotated = b.var("flake_rotated", _rotate_flake(
                    pp.ref(), call("mx_cell_noise3", cell.ref())))
                a = call("abs", rotated.ref())
                # The GLSL's three `continue`s and its final test as one
                # condition (selects, not branches: every step is total, and
                # an editable coverage then leaves the loop's control static).
                accept = b.var("flake_accept", (
                    (dot(pp.ref(), pp.ref()) < FLAKE_REACH2)
                    & (call("mx_cell_noise", cell.ref()) <= probability.ref())
                    & (priority.ref() >= priority_best.ref())
                    & (a[0] <= FLAKE_DIAMETER) & (a[1] <= FLAKE_DIAMETER)
                    & (a[2] <= FLAKE_DIAMETER)))
                b.set(priority_best, select(accept.ref(), priority.ref(), priority_best.ref()))
                b.set(cell_best, select(accept.ref(), cell.ref(), cell_best.ref()))
    found = b.var("flake_found", priority_best.ref() > 0.0)
    cell = cell_best.ref()
    noise3 = b.var("flake_noise", call("mx_cell_noise3", call(
        "make_float4", cell[0], cell[1], cell[2], 2.0)))
    xi0, xi1, rand = noise3.ref()[0], noise3.ref()[1], noise3.ref()[2]
    phi = TWO_PI_F32 * xi0
    tan_theta = roughness * roughness * sqrt(xi1) / sqrt(1.0 - xi1)
    sin_theta = b.var("flake_sin_theta", tan_theta / sqrt(1.0 + tan_theta * tan_theta))
    cos_theta = sqrt(1.0 - sin_theta.ref() * sin_theta.ref())
    tilted = normalize(tangent * call("cos", phi) * sin_theta.ref()
                       + bitangent * call("sin", phi) * sin_theta.ref()
                       + normal * cos_theta)
    found_ref = found.ref()
    return {
        "id": select(found_ref, call("to_int", rand * FLAKE_ID_SCALE), Const(0, INT)),
        "rand": select(found_ref, rand, 0.0),
        "presence": select(found_ref, priority_best.ref(), 0.0),
        "flakenormal": _as_type(select(found_ref, tilted, normal), c.output_type("flakenormal")),
    }


# --------------------------------------------------------------------------
# geometric / npr
# --------------------------------------------------------------------------

def _vector(expr: Expr) -> Expr:
    return _as_type(expr, VECTOR)


def _frame_index(c: NodeCall) -> None:
    index = _static_int(c, "index")
    if index != 0:
        c.warn("unsupported-input", f"tangent frame index {index}: only texture coordinate "
                                    "set 0 has a tangent frame here; using it")


@node("position")
def position(c: NodeCall) -> Outputs:
    return _out(c, _vector(c.ctx.position(_space(c))))


@node("normal")
def normal_node(c: NodeCall) -> Outputs:
    return _out(c, _vector(c.ctx.normal(_space(c))))


@node("tangent")
def tangent_node(c: NodeCall) -> Outputs:
    _frame_index(c)
    return _out(c, _vector(c.ctx.tangent(_space(c))))


@node("bitangent")
def bitangent_node(c: NodeCall) -> Outputs:
    _frame_index(c)
    return _out(c, _vector(c.ctx.bitangent(_space(c))))


@node("texcoord")
def texcoord(c: NodeCall) -> Outputs:
    t = c.output_type()
    return _out(c, c.ctx.texcoord(_static_int(c, "index"), t))


@node("geomcolor")
def geomcolor(c: NodeCall) -> Outputs:
    """The per-vertex colour: USD's ``displayColor`` (and ``displayOpacity``)."""
    index = _static_int(c, "index")
    fallback = Const(DISPLAY_COLOR_FALLBACK, COLOR)
    if index == 0:
        rgb = c.ctx.primvar("displayColor", COLOR, fallback)
        alpha = c.ctx.primvar("displayOpacity", FLOAT, Const(DISPLAY_OPACITY_FALLBACK, FLOAT))
    else:
        c.warn("unsupported-input", f"geomcolor index {index}: USD has one display colour "
                                    "(index 0); using the fallback colour")
        rgb, alpha = fallback, Const(DISPLAY_OPACITY_FALLBACK, FLOAT)
    width = _width(c)
    if width == 1:
        return _out(c, rgb[0])
    if width == 3:
        return _out(c, rgb)
    return _out(c, _float4(rgb, alpha))


@node("geompropvalue")
def geompropvalue(c: NodeCall) -> Outputs:
    """The primvar named by ``geomprop``, else ``default``.  Integer and
    boolean primvars are read as floats (how primvars reach the IR)."""
    name = _token(c, "geomprop")
    default = c.inputs["default"]
    t = c.output_type()
    if not name:
        c.warn("unsupported-input", "geompropvalue without a geomprop name; using its default")
        return _out(c, default)
    if t.kind == "int":
        value = c.ctx.primvar(name, FLOAT, call("to_float", default))
        return _out(c, call("to_int", call("floor", value + 0.5)))
    if t.kind == "bool":
        value = c.ctx.primvar(name, FLOAT, select(default, 1.0, 0.0))
        return _out(c, value != 0.0)
    return _out(c, c.ctx.primvar(name, t, _as_type(default, t)))


@node("geompropvalueuniform")
def geompropvalueuniform(c: NodeCall) -> Outputs:
    """A string-valued geometric property: the IR reads no string primvars,
    so the node yields its ``default`` (a compile-time token)."""
    name = _token(c, "geomprop")
    if name:
        c.warn("unsupported-input", f"string primvar {name!r} is not read; using the default")
    return {"out": Const(_token(c, "default"), STRING)}


@node("viewdirection")
def viewdirection(c: NodeCall) -> Outputs:
    """The direction from the eye to the shading point (MaterialX's V)."""
    return _out(c, _vector(c.ctx.view_direction(_space(c))))


# --------------------------------------------------------------------------
# texture2d: image
# --------------------------------------------------------------------------

def _file_color_space(c: NodeCall) -> tuple[str, Any]:
    """How the image's file colour space is decoded (colour outputs only;
    MaterialX manages no other type): our texture decoding, and the
    MaterialX transform to apply after the lookup (None: nothing more).
    ``srgb_texture``/``lin_rec709``/``raw`` are decoded by our texture
    code; any other space by MaterialX's own cmlib transform to the
    scene-linear lin_rec709 (``ND_<space>_to_lin_rec709_<type>``: acescg,
    adobergb, displayp3, the gamma spaces...) on raw texels."""
    if c.definition.output_type not in ("color3", "color4"):
        return "raw", None
    space = c.tokens.get("file.colorspace", "")
    decoding = FILE_COLOR_SPACES.get(space)
    if decoding is not None:
        return decoding, None
    from .materialx_frontend import definition_support
    from .materialx_library import node_definition

    name = f"ND_{space}_to_lin_rec709_{c.definition.output_type}"
    if node_definition(name) is not None and definition_support(name) is None:
        return "raw", node_definition(name)
    c.warn("unsupported-colorspace", f"file colour space {space!r} is not supported; "
                                     "reading the texture as raw")
    return "raw", None


def _color_managed(c: NodeCall, value: Expr, transform: Any) -> Expr:
    """As MaterialX's colour management does: the node's looked-up value,
    then the space's transform node (expanded from the library's graph)."""
    if transform is None:
        return value
    from .materialx_frontend import lower_node

    return lower_node(c.ctx, transform, {"in": value}, {}, f"{c.path}:colorspace")["out"]


def _wrap_mode(c: NodeCall, name: str) -> str:
    mode = _token(c, name) or "periodic"
    wrap = ADDRESS_MODES.get(mode)
    if wrap is None:
        c.warn("unsupported-input", f"{name} {mode!r} is not an address mode; using periodic")
        return "repeat"
    return wrap


def _border_coverage(file: str, uv: Expr, wrap_u: str, wrap_v: str, space: str,
                     bordered: Expr) -> Expr:
    """The share of a "constant"-mode lookup's filter weight that falls
    inside the image.  The same lookup with those axes clamped instead,
    ``clamped``, relates to the bordered one as ``bordered = coverage *
    clamped`` - a clamped tap outside repeats the edge texel its inside
    neighbour reads - so the coverage is their ratio (least squares over
    RGBA; exact for level-0 bilinear lookups, an estimate for wider
    footprints).  Where the clamped lookup is all zero the ratio is
    undefined and the coverage is 1 inside the image, 0 outside."""
    modes = ["clamp" if w == "black" else w for w in (wrap_u, wrap_v)]
    clamped = call("texture", file, uv, modes[0], modes[1], space,
                   Const((0.0, 0.0, 0.0, 0.0), FLOAT4))
    energy = dot(clamped, clamped)
    ratio = clamp(dot(bordered, clamped) / select(energy > 0.0, energy, 1.0), 0.0, 1.0)
    inside = None
    for axis, wrap in ((0, wrap_u), (1, wrap_v)):
        if wrap == "black":
            in_axis = (uv[axis] >= 0.0) & (uv[axis] <= 1.0)
            inside = in_axis if inside is None else inside & in_axis
    return select(energy > 0.0, ratio, select(inside, 1.0, 0.0))


def _texel_centre(file: str, uv: Expr, wraps: tuple[str, str]) -> Expr:
    """"closest" filtering: the coordinates moved to the centre of the texel
    they fall in, where a bilinear lookup returns that texel alone (rows
    count from the top, t = 1; `textures._bilinear`).  The size is the
    file's, read at lowering; ``floor`` has no derivative, so the footprint
    is one texel and the lookup reads level 0, as GL_NEAREST does.  Repeat
    and mirror axes are first reduced to one period (1 and 2), so a far
    coordinate (|uv| ~ 1e3) keeps the float32 precision to pick its texel."""
    from .diagnostics import InputError
    from .textures import probe_texture

    try:
        info = probe_texture(file) if file else None
    except InputError:
        info = None  # unreadable: the default applies anyway
    if info is None:
        return uv
    w, h = float(info.width), float(info.height)
    period = {"repeat": 1.0, "mirror": 2.0}
    s, t = uv[0], uv[1]
    if wraps[0] in period:
        s = s - period[wraps[0]] * call("floor", s / period[wraps[0]])
    if wraps[1] in period:
        t = t - period[wraps[1]] * call("floor", t / period[wraps[1]])
    s = (call("floor", s * w) + 0.5) / w
    t = 1.0 - (call("floor", (1.0 - t) * h) + 0.5) / h
    return call("make_float2", s, t)


@node("image")
def image(c: NodeCall) -> Outputs:
    """mx_image_*: the texture at ``texcoord``; ``default`` where the file
    cannot be read, and the border colour of "constant" address modes."""
    file = _token(c, "file")
    space, transform = _file_color_space(c)
    filtering = _token(c, "filtertype") or "linear"
    wrap_u, wrap_v = _wrap_mode(c, "uaddressmode"), _wrap_mode(c, "vaddressmode")
    uv = c.inputs["texcoord"]
    if filtering == "closest":
        uv = _texel_centre(file, uv, (wrap_u, wrap_v))
    elif filtering != "linear":
        c.warn("unsupported-input", f"filtertype {filtering!r} is filtered as linear")
    texel = call("texture", file, uv, wrap_u, wrap_v, space,
                 Const((0.0, 0.0, 0.0, 0.0), FLOAT4))
    width = _width(c)
    pick = {1: lambda t: t[0], 2: lambda t: call("xy", t), 3: lambda t: call("xyz", t),
            4: lambda t: t}[width]
    default = _as_type(c.inputs["default"], c.output_type())
    value = _as_type(pick(texel), c.output_type())
    if not _is_zero(default) and "black" in (wrap_u, wrap_v):
        # Our border is transparent black, MaterialX's the default colour:
        # add the default for the filter weight that fell outside.
        coverage = _border_coverage(file, uv, wrap_u, wrap_v, space, texel)
        value = value + (1.0 - coverage) * default
    value = _color_managed(c, value, transform)
    valid = call("texture_valid", file, space)
    return _out(c, select(valid, value, default))


# --------------------------------------------------------------------------
# math: normalmap
# --------------------------------------------------------------------------

@node("normalmap")
def normalmap(c: NodeCall) -> Outputs:
    """mx_normalmap_float/vector2: a [0, 1]-encoded tangent-space normal
    (all zeros meaning +Z) in the ``tangent``/``bitangent``/``normal`` frame,
    its tangential components scaled by ``scale``; normalized."""
    value = c.inputs["in"]
    scale = c.inputs["scale"]
    sx, sy = (scale, scale) if scale.type.width == 1 else (scale[0], scale[1])
    decoded = select(dot(value, value) == 0.0, Const((0.0, 0.0, 1.0), VECTOR),
                     value * 2.0 - 1.0)
    n, t, bt = c.inputs["normal"], c.inputs["tangent"], c.inputs["bitangent"]
    mapped = t * decoded[0] * sx + bt * decoded[1] * sy + n * decoded[2]
    return _out(c, normalize(mapped))


# --------------------------------------------------------------------------
# texture2d / math: hex tiling (lib/mx_hextile.glsl; Mikkelsen, JCGT 2022)
# --------------------------------------------------------------------------

# Constants of mx_hextile_coord, folded in float32 as the GLSL compiler does.
HEX_SCALE = float(np.sqrt(_F32(3.0)) * _F32(2.0))
HEX_SKEW = (-0.57735027, 1.15470054)
HEX_UNSKEW_Y = float(_F32(1.0) / _F32(1.15470054))
HEX_SEED_OFFSET = 0.12345
HEX_HASH_SCALE = (0.1031, 0.1030, 0.0973)


def _hex_hash(p: Expr) -> Expr:
    """mx_hextile_hash (Hoskins' hash without sine) of a float2, in [0, 1)^2."""
    k = HEX_HASH_SCALE
    p3 = [call("fract", p[0] * k[0]), call("fract", p[1] * k[1]), call("fract", p[0] * k[2])]
    # dot(p3, p3.yzx + 33.33), spelled out (a sum keeps its derivative
    # rule) in the order Mesa's llvmpipe sums a dot product - y and z terms
    # first: the fract of products near 1e4 that follows magnifies one
    # ulp of it into 1e-3 of a tile offset.
    d = p3[1] * (p3[2] + 33.33) + p3[2] * (p3[0] + 33.33) + p3[0] * (p3[1] + 33.33)
    x, y, z = (v + d for v in p3)
    return call("make_float2", call("fract", (x + y) * z), call("fract", (x + z) * y))


def _hex_tiles(c: NodeCall, coord: Expr) -> tuple[list[Expr], Expr, list[Expr]]:
    """mx_hextile_coord: the three tiles' coordinates, barycentric weights
    and rotations at ``coord``.  Pure expressions - no variables - so the
    texture footprint of each tile coordinate comes from its derivatives:
    the coordinate's, rotated and scaled as MaterialX's ``textureGrad``
    arguments are (the tile ids are floors, of zero derivative)."""
    st = coord * HEX_SCALE
    skewed = call("make_float2", st[0] + HEX_SKEW[0] * st[1], HEX_SKEW[1] * st[1])
    frac = call("fract", skewed)
    fz = 1.0 - frac[0] - frac[1]
    # step(0, -fz): 1 where fz <= 0.  fz lies in (-1, 1], so this is
    # 1 - ceil(fz) - a floor-like step whose derivative rule is zero.
    s = 1.0 - call("ceil", fz)
    s2 = 2.0 * s - 1.0
    weights = call("make_float3", -fz * s2, s - frac[1] * s2, s - frac[0] * s2)
    base = call("floor", skewed)
    ids = [base + call("make_float2", s, s), base + call("make_float2", s, 1.0 - s),
           base + call("make_float2", 1.0 - s, s)]
    rr = call("radians", c.inputs["rotationrange"])
    scale_range, offset_range = c.inputs["scalerange"], c.inputs["offsetrange"]
    coords, rotations = [], []
    for tile in ids:
        v = tile / HEX_SCALE
        centre = call("make_float2", v[0] + 0.5 * v[1], HEX_UNSKEW_Y * v[1])
        rand = _hex_hash(tile + HEX_SEED_OFFSET)
        rotation = mix(rr[0], rr[1], rand[0] * c.inputs["rotation"])
        scale = mix(1.0, mix(scale_range[0], scale_range[1], rand[1]), c.inputs["scale"])
        offset = mix(offset_range[0], offset_range[1], rand * c.inputs["offset"])
        cos_r, sin_r = call("cos", rotation), call("sin", rotation)
        d = coord - centre
        # v * mat2(cos, -sin, sin, cos): the row vector times the columns.
        rotated = call("make_float2", d[0] * cos_r + d[1] * -sin_r, d[0] * sin_r + d[1] * cos_r)
        coords.append(rotated / scale + centre + offset)
        rotations.append(rotation)
    return coords, weights, rotations


def _schlick_gain(x: Expr, r: Expr) -> Expr:
    rr = clamp(r, 0.001, 0.999)
    a = (1.0 / rr - 2.0) * (1.0 - 2.0 * x)
    return select(x < 0.5, x / (a + 1.0), (a - x) / (a - 1.0))


def _hex_blend_weights(luminance: Expr, tiles: Expr, falloff: Expr) -> list[Expr]:
    """mx_hextile_compute_blend_weights: luminance * tile^7, normalized, then
    a Schlick gain where ``falloff`` is not 0.5, normalized again."""
    w = luminance * call("pow", tiles, 7.0)
    w = w / (w[0] + w[1] + w[2])
    gained = call("make_float3", *(_schlick_gain(w[i], falloff) for i in range(3)))
    gained = gained / (gained[0] + gained[1] + gained[2])
    w = select(falloff != 0.5, gained, w)
    return [w[0], w[1], w[2]]


def _hex_lookups(c: NodeCall, space: str, fallback: Expr
                 ) -> tuple[list[Expr], Expr, list[Expr]]:
    """The three tiles' texels, barycentric weights and rotations.  An
    unreadable file reads ``fallback`` at every tile, as MaterialX's image
    handler substitutes an image of the ``default`` value."""
    file = _token(c, "file")
    # MaterialX's GL rendering flips v in mx_transform_uv (its textures are
    # uploaded top row first): the hex grid, its hash and the rotations
    # live in the flipped space, and each lookup flips back to our st.
    uv = c.inputs["texcoord"] * c.inputs["tiling"]
    coords, weights, rotations = _hex_tiles(c, call("make_float2", uv[0], 1.0 - uv[1]))
    valid = call("texture_valid", file, space)
    # The sampler's address mode is unspecified: periodic, as MaterialX binds it.
    texels = [select(valid, call("texture", file, call("make_float2", st[0], 1.0 - st[1]),
                                 "repeat", "repeat", space,
                                 Const((0.0, 0.0, 0.0, 0.0), FLOAT4)), fallback)
              for st in coords]
    return texels, weights, rotations


def _rgba(value: Expr) -> Expr:
    return value if value.type.width == 4 else _float4(value, ir.as_expr(1.0))


@node("hextiledimage")
def hextiledimage(c: NodeCall) -> Outputs:
    """mx_hextiledimage_color3/4: three randomly rotated, scaled and offset
    lookups per point on a hexagonal tiling, blended by their barycentric
    weights sharpened by luminance (``falloffcontrast``) and ``falloff``."""
    space, transform = _file_color_space(c)
    texels, tiles, _ = _hex_lookups(c, space, _rgba(c.inputs["default"]))
    rgb = [call("xyz", t) for t in texels]
    luma = c.inputs["lumacoeffs"]
    cw = call("make_float3", *(dot(x, luma) for x in rgb))
    cw = mix(Const((1.0, 1.0, 1.0), FLOAT3), cw, c.inputs["falloffcontrast"])
    falloff = c.inputs["falloff"]
    w = _hex_blend_weights(cw, tiles, falloff)
    colour = w[0] * rgb[0] + w[1] * rgb[1] + w[2] * rgb[2]
    if _width(c) == 4:
        aw = _hex_blend_weights(Const((1.0, 1.0, 1.0), FLOAT3), tiles, falloff)
        alpha = aw[0] * texels[0][3] + aw[1] * texels[1][3] + aw[2] * texels[2][3]
        colour = _float4(colour, alpha)
    return _out(c, _color_managed(c, colour, transform))


def _axis_rotation(axis: Expr, angle: Expr, v: Expr) -> Expr:
    """mx_matrix_mul(mx_axis_rotation_matrix(axis, angle), v): the GLSL
    matrix is built column by column, so m * v sums column j times v[j]."""
    sn, cs = call("sin", angle), call("cos", angle)
    omc = 1.0 - cs
    x, y, z = axis[0], axis[1], axis[2]
    cols = ((x * x * omc + cs, x * y * omc - z * sn, x * z * omc + y * sn),
            (y * x * omc + z * sn, y * y * omc + cs, y * z * omc - x * sn),
            (z * x * omc - y * sn, z * y * omc + x * sn, z * z * omc + cs))
    return call("make_float3", *(cols[0][i] * v[0] + cols[1][i] * v[1] + cols[2][i] * v[2]
                                 for i in range(3)))


def _normal_to_gradient(n: Expr, np_: Expr) -> Expr:
    """mx_normals_to_gradient: the surface gradient of ``np_`` about ``n``."""
    d = dot(n, np_)
    return (d * n - np_) / call("max", M_FLOAT_EPS, call("abs", d))


@node("hextilednormalmap")
def hextilednormalmap(c: NodeCall) -> Outputs:
    """mx_hextilednormalmap_vector3: three hex-tiled normal-map lookups,
    each decoded in the tangent frame rotated about N by its tile's
    rotation, blended as surface gradients (Mikkelsen 2020)."""
    texels, tiles, rotations = _hex_lookups(c, "raw", _rgba(c.inputs["default"]))
    n, t, bt = c.inputs["normal"], c.inputs["tangent"], c.inputs["bitangent"]
    strength, flip = c.inputs["strength"], c.inputs["flip_g"]
    normals = []
    for texel, rotation in zip(texels, rotations):
        g = select(flip, 1.0 - texel[1], texel[1])
        nm = call("make_float3", texel[0], g, texel[2]) * 2.0 - 1.0
        ti = _axis_rotation(n, -rotation, t) * strength
        bi = _axis_rotation(n, -rotation, bt) * strength
        normals.append(normalize(ti * nm[0] + bi * nm[1] + n * nm[2]))
    w = _hex_blend_weights(Const((1.0, 1.0, 1.0), FLOAT3), tiles, c.inputs["falloff"])
    gradients = [_normal_to_gradient(n, ni) for ni in normals]
    ws = [clamp(wi, 0.0, 1.0) for wi in w]
    blended = ws[0] * gradients[0] + ws[1] * gradients[1] + ws[2] * gradients[2]
    return _out(c, normalize(n - blended))


exclude("needs screen-space derivatives (dFdx/dFdy) of its upstream height: a shading "
        "sample has no screen neighbours, and the IR carries derivatives only for "
        "texture footprints", "heighttonormal")


__all__ = ["MAX_OCTAVES", "ADDRESS_MODES", "FILE_COLOR_SPACES", "DISPLAY_COLOR_FALLBACK",
           "noise", "fractal", "cellnoise", "worleynoise", "ramplr", "ramptb", "splitlr",
           "splittb", "flake", "position", "normal_node", "tangent_node", "bitangent_node",
           "texcoord", "geomcolor", "geompropvalue", "geompropvalueuniform", "viewdirection",
           "image", "normalmap", "hextiledimage", "hextilednormalmap"]
