"""MaterialX standard-library value nodes written once in the shading IR.

docs/architecture.md section 3.2, front-end 2.  The MaterialX specification
("MaterialX: An Open Standard for Network-Based CG Object Looks", Standard
Nodes) defines the math, adjustment, application, channel, compositing,
conditional, organization and procedural ``constant`` nodes of the standard
library.  Their *atomic* definitions - the ones the library implements in
GLSL source (``libraries/stdlib/genglsl``) rather than as a node graph - are
lowered here, one implementation per node category covering every type
variant: ``add`` serves ``ND_add_float`` as well as ``ND_add_color3FA`` (a
float second input, broadcast) and ``ND_add_matrix44``.

The semantics are MaterialX's GLSL, in float32, so that an IR program and the
shader MaterialX generates for the same network agree:

* inline expressions (``{{in1}} + {{in2}}``, the compositing formulas, remap)
  keep the GLSL's operation order; the ``mx_*.glsl`` functions (burn, dodge,
  disjointover, the HSV conversions, smoothstep, rotations) keep their guards;
* GLSL built-ins map to IR built-ins: ``mod`` is ``x - y floor(x / y)``,
  ``atan2(iny, inx)`` is GLSL's two-argument ``atan``, ``round`` rounds half
  to even (GLSL leaves the direction to the driver; Mesa and GPUs commonly
  round to even);
* where GLSL is undefined the IR's total semantics stand (its ``pow`` of a
  negative base, ``sqrt``/``log`` outside their domain, ``normalize`` of zero;
  MaterialX leaves those results unspecified);
* the conditionals ``ifgreater``, ``ifgreatereq`` and ``ifequal`` are
  structured `If` statements, not ``select``: the specializing compiler sees
  the branch and flattens it when an editable parameter drives it (paper
  section 3.2.1).

Matrices.  A MaterialX ``matrix44`` is 16 values in row-major order with
row vectors (``v' = v M``, the translation in the last row), which is the IR's
MATRIX convention (`builtins.py`): GLSL receives the same 16 values as a
column-major ``mat4``, i.e. the transpose, so MaterialX's
``mx_matrix_mul(m, v)`` (``m * v``) is the IR's row-vector product ``v M`` and
its ``mx_matrix_mul(in2, in1)`` (``multiply``) is the row-major product
``in1 in2``.  A matrix33 is the 3x3 block of a MATRIX (the rest identity;
`materialx_library.embed_matrix33`), so the 4x4 code serves it, and the
front-end restores the identity around results that touch it.

Spaces.  ``transformpoint``/``vector``/``normal`` between "object" ("model")
and "world" use the lowering context's ``object_to_world()`` matrix (the
same row-vector convention; MaterialX's ``u_worldMatrix`` and its inverse and
transposes); equal or unknown spaces leave the value as MaterialX's GLSL
does (a normal is still normalized).
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from . import ir
from .ir import (BOOL, COLOR, FLOAT, FLOAT2, FLOAT3, FLOAT4, INT, MATRIX, NORMAL, POINT,
                 STRING, VECTOR, Const, Expr, IRType, as_expr, call)
from .materialx_nodes import NodeCall, node

# GLSL's M_FLOAT_EPS (lib/mx_math.glsl): the guard of burn, dodge, disjointover.
M_FLOAT_EPS = 1e-8
# mx_hsvtorgb treats saturations below this as grey.
HSV_GREY_SATURATION = 0.0001

Outputs = dict[str, Expr]


# --------------------------------------------------------------------------
# Type helpers
# --------------------------------------------------------------------------

def _zero(t: IRType) -> Const:
    """The zero value of a type (``false`` for booleans)."""
    if t.kind == "string":
        return Const("", STRING)
    if t.width == 1:
        return Const(False if t == BOOL else 0, t)
    return Const((0.0,) * t.width, t)


def as_type(expr: Expr, t: IRType) -> Expr:
    """``expr`` re-interpreted as the declared type ``t`` where only the role
    differs (a POINT arriving where MaterialX says vector3, an integer read
    as a float); other mismatches are left to the type rules."""
    expr = as_expr(expr)
    if expr.type == t:
        return expr
    if t in ir.TRIPLES and expr.type.width in (1, 3) and expr.type.kind == "float":
        return call(f"to_{t.name}", expr)
    if t == FLOAT and expr.type.width == 1 and expr.type.kind in ("int", "bool"):
        return call("to_float", expr)
    if t == INT and expr.type.width == 1 and expr.type.kind == "float":
        return call("to_int", expr)
    return expr


def _out(c: NodeCall, value: Expr, name: str = "out") -> Outputs:
    return {name: as_type(value, c.output_type(name))}


def _components(expr: Expr) -> list[Expr]:
    expr = as_expr(expr)
    if expr.type.width == 1:
        return [expr]
    return [expr[i] for i in range(expr.type.width)]


_MAKERS = {FLOAT2: "make_float2", FLOAT3: "make_float3", COLOR: "make_color",
           VECTOR: "make_vector", POINT: "make_point", NORMAL: "make_normal",
           FLOAT4: "make_float4"}


def _build(t: IRType, parts: Sequence[Expr]) -> Expr:
    """A value of type ``t`` from its scalar components."""
    if t.width == 1:
        return as_expr(parts[0])
    if t == MATRIX:
        return _matrix_from(parts)
    return call(_MAKERS[t], *parts)


def _componentwise(t: IRType, fn: Callable[..., Expr], *args: Expr) -> Expr:
    """``fn`` applied per component (scalar arguments broadcast): how a GLSL
    function written per channel (``mx_burn_color3``) or a per-channel branch
    becomes IR, since IR conditions are one bool per shading point."""
    if t.width == 1:
        return fn(*args)
    split = [_components(a) if as_expr(a).type.width > 1 else None for a in args]
    parts = [fn(*[s[i] if s is not None else a for s, a in zip(split, args)])
             for i in range(t.width)]
    return _build(t, parts)


def _rgb_alpha(rgb: Expr, alpha: Expr) -> Expr:
    """``vec4(rgb, alpha)``."""
    r, g, b = _components(rgb)
    return call("make_float4", r, g, b, alpha)


# --------------------------------------------------------------------------
# Matrices (row-major, row vectors; see the module docstring)
# --------------------------------------------------------------------------

def _unit_matrix(index: int) -> Const:
    entries = [0.0] * 16
    entries[index] = 1.0
    return Const(tuple(entries), MATRIX)


def _matrix_from(entries: Sequence[Expr]) -> Expr:
    """A MATRIX from 16 scalar expressions in row-major order.  The IR has no
    matrix constructor, so it is the sum of each entry times its unit matrix
    (exact: every other term adds a zero)."""
    if len(entries) != 16:
        raise ValueError("a matrix has 16 entries")
    total: Expr | None = None
    for i, entry in enumerate(entries):
        term = as_expr(entry) * _unit_matrix(i)
        total = term if total is None else total + term
    return total


def _matrix_entries(m: Expr) -> list[Expr]:
    return [m[i] for i in range(16)]


def _matrix_product(a: Expr, b: Expr) -> Expr:
    """Row-major ``a @ b``: ``v (a b)`` applies ``a`` first."""
    ea, eb = _matrix_entries(a), _matrix_entries(b)
    entries = []
    for r in range(4):
        for col in range(4):
            s = ea[4 * r] * eb[col]
            for k in range(1, 4):
                s = s + ea[4 * r + k] * eb[4 * k + col]
            entries.append(s)
    return _matrix_from(entries)


def _determinant(m: Expr) -> Expr:
    """Laplace expansion along the first two rows (2x2 minors)."""
    e = _matrix_entries(m)
    s0 = e[0] * e[5] - e[4] * e[1]
    s1 = e[0] * e[6] - e[4] * e[2]
    s2 = e[0] * e[7] - e[4] * e[3]
    s3 = e[1] * e[6] - e[5] * e[2]
    s4 = e[1] * e[7] - e[5] * e[3]
    s5 = e[2] * e[7] - e[6] * e[3]
    c5 = e[10] * e[15] - e[14] * e[11]
    c4 = e[9] * e[15] - e[13] * e[11]
    c3 = e[9] * e[14] - e[13] * e[10]
    c2 = e[8] * e[15] - e[12] * e[11]
    c1 = e[8] * e[14] - e[12] * e[10]
    c0 = e[8] * e[13] - e[12] * e[9]
    return s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0


def _row_times_matrix(v: Expr, m: Expr) -> Expr:
    """A vector4 times a matrix, ``v M`` (MaterialX ``mx_matrix_mul(m, v)``);
    a 3-vector times the 3x3 block of a matrix33's embedding."""
    vc, e = _components(v), _matrix_entries(m)
    size = len(vc)
    out = []
    for col in range(size):
        s = vc[0] * e[col]
        for k in range(1, size):
            s = s + vc[k] * e[4 * k + col]
        out.append(s)
    return call("make_float4" if size == 4 else "make_vector", *out)


# --------------------------------------------------------------------------
# Math: element-wise built-ins
# --------------------------------------------------------------------------

_UNARY = {"absval": "abs", "ceil": "ceil", "floor": "floor", "fract": "fract", "sign": "sign",
          "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
          "sqrt": "sqrt", "exp": "exp", "ln": "log"}


@node(*_UNARY)
def unary_math(c: NodeCall) -> Outputs:
    """GLSL's element-wise functions; ``floor_integer`` and ``ceil_integer``
    are ``int(floor(x))``, ``int(ceil(x))``."""
    value = call(_UNARY[c.definition.category], c.inputs["in"])
    if c.output_type() == INT:
        value = call("to_int", value)
    return _out(c, value)


def _round_half_even(x: Expr) -> Expr:
    f = call("floor", x)
    d = x - f                       # exact: fract of a float32 is representable
    odd = call("mod", f, 2.0) == 1.0
    up = (d > 0.5) | ((d == 0.5) & odd)
    return f + call("select", up, 1.0, 0.0)


@node("round")
def round_(c: NodeCall) -> Outputs:
    """GLSL ``round``: nearest integer, ties to even (``round_integer`` is
    ``int(round(x))``)."""
    x = as_expr(c.inputs["in"])
    value = _componentwise(x.type if x.type.width > 1 else FLOAT, _round_half_even, x)
    if c.output_type() == INT:
        value = call("to_int", value)
    return _out(c, value)


_BINARY = {"add": "add", "subtract": "sub", "multiply": "mul", "divide": "div",
           "modulo": "mod", "power": "pow", "min": "min", "max": "max"}


@node(*_BINARY)
def binary_math(c: NodeCall) -> Outputs:
    """``in1 op in2``, a float ``in2`` broadcast (the ``FA`` variants).
    ``multiply``/``divide`` of matrix44 are matrix products
    (``mx_matrix_mul(in2, in1)``, ``mx_matrix_mul(mx_inverse(in2), in1)``);
    ``power`` keeps the IR's ``pow`` where GLSL's is undefined."""
    category = c.definition.category
    a, b = as_expr(c.inputs["in1"]), as_expr(c.inputs["in2"])
    if a.type == MATRIX and b.type == MATRIX and category in ("multiply", "divide"):
        if category == "divide":
            b = call("matrix_inverse", b)
        return _out(c, _matrix_product(a, b))
    return _out(c, call(_BINARY[category], a, b))


@node("clamp")
def clamp(c: NodeCall) -> Outputs:
    return _out(c, call("clamp", c.inputs["in"], c.inputs["low"], c.inputs["high"]))


@node("invert")
def invert(c: NodeCall) -> Outputs:
    """``amount - in``."""
    return _out(c, as_expr(c.inputs["amount"]) - c.inputs["in"])


@node("atan2")
def atan2(c: NodeCall) -> Outputs:
    """GLSL ``atan(iny, inx)``, per component."""
    t = c.output_type()
    return _out(c, _componentwise(t, lambda y, x: call("atan2", y, x),
                                  c.inputs["iny"], c.inputs["inx"]))


@node("normalize")
def normalize(c: NodeCall) -> Outputs:
    return _out(c, call("normalize", c.inputs["in"]))


@node("magnitude")
def magnitude(c: NodeCall) -> Outputs:
    return _out(c, call("length", c.inputs["in"]))


@node("dotproduct")
def dotproduct(c: NodeCall) -> Outputs:
    return _out(c, call("dot", c.inputs["in1"], c.inputs["in2"]))


@node("crossproduct")
def crossproduct(c: NodeCall) -> Outputs:
    return _out(c, call("cross", as_type(c.inputs["in1"], VECTOR),
                        as_type(c.inputs["in2"], VECTOR)))


# --------------------------------------------------------------------------
# Math: matrices and transforms
# --------------------------------------------------------------------------

@node("transpose")
def transpose(c: NodeCall) -> Outputs:
    e = _matrix_entries(as_expr(c.inputs["in"]))
    return _out(c, _matrix_from([e[4 * col + r] for r in range(4) for col in range(4)]))


@node("determinant")
def determinant(c: NodeCall) -> Outputs:
    return _out(c, _determinant(as_expr(c.inputs["in"])))


@node("invertmatrix")
def invertmatrix(c: NodeCall) -> Outputs:
    return _out(c, call("matrix_inverse", c.inputs["in"]))


@node("creatematrix")
def creatematrix(c: NodeCall) -> Outputs:
    """Rows ``in1``..``in4`` (GLSL columns): vector3 rows get the affine
    column (0, 0, 0, 1)."""
    rows = [as_expr(c.inputs[f"in{i}"]) for i in range(1, 5) if f"in{i}" in c.inputs]
    if len(rows) == 3:  # matrix33: the rows' block in the identity
        rows.append(Const((0.0, 0.0, 0.0), VECTOR))
    entries: list[Expr] = []
    for i, row in enumerate(rows):
        parts = _components(row)
        if len(parts) == 3:
            parts.append(Const(1.0 if i == 3 else 0.0, FLOAT))
        entries.extend(parts)
    return _out(c, _matrix_from(entries))


@node("transformmatrix")
def transformmatrix(c: NodeCall) -> Outputs:
    """``vector3M4``: ``(vec4(in, 1) M).xyz``; ``vector4``: ``in M``;
    ``vector3`` (matrix33): ``in M``; ``vector2M3``: ``(vec3(in, 1) M).xy``."""
    v, m = as_expr(c.inputs["in"]), as_expr(c.inputs["mat"])
    three = c.definition.input("mat").mx_type == "matrix33"
    if v.type.width == 2:
        row = _row_times_matrix(call("make_vector", v[0], v[1], 1.0), m)
        return _out(c, call("make_float2", row[0], row[1]))
    if v.type.width == 3 and three:
        return _out(c, _row_times_matrix(as_type(v, VECTOR), m))
    if v.type.width == 3:
        return _out(c, call("transform_point", m, call("to_point", v)))
    return _out(c, _row_times_matrix(v, m))


@node("rotate2d")
def rotate2d(c: NodeCall) -> Outputs:
    """``mx_rotate_vector2``: ``amount`` degrees."""
    v = as_expr(c.inputs["in"])
    angle = call("radians", c.inputs["amount"])
    sa, ca = call("sin", angle), call("cos", angle)
    x, y = v[0], v[1]
    return _out(c, call("make_float2", ca * x + sa * y, -sa * x + ca * y))


@node("rotate3d")
def rotate3d(c: NodeCall) -> Outputs:
    """``mx_rotate_vector3``: Rodrigues' rotation about the normalized
    ``axis`` by ``amount`` degrees, in row-vector order."""
    v = as_type(c.inputs["in"], VECTOR)
    axis = call("normalize", as_type(c.inputs["axis"], VECTOR))
    angle = call("radians", c.inputs["amount"])
    s, co = call("sin", angle), call("cos", angle)
    oc = 1.0 - co
    return _out(c, v * co + call("cross", v, axis) * s + axis * call("dot", axis, v) * oc)


_SPACES = {"object": "object", "model": "object", "world": "world"}


def _space_change(c: NodeCall) -> tuple[str, str] | None:
    """(from, to) when the node changes between object and world space, None
    when MaterialX's GLSL leaves the value as it is (equal spaces, or a space
    it does not know)."""
    names = [c.tokens.get("fromspace", "") or "", c.tokens.get("tospace", "") or ""]
    for name in names:
        if name and name not in _SPACES:
            c.warn("materialx-space", f"space {name!r} is not model, object or world; "
                   "MaterialX's GLSL leaves the value untransformed")
    spaces = [_SPACES.get(name) for name in names]
    if None in spaces or spaces[0] == spaces[1]:
        return None
    return spaces[0], spaces[1]


def _object_to_world(c: NodeCall, direction: tuple[str, str]) -> Expr:
    """The matrix taking ``direction[0]`` space to ``direction[1]``: the
    context's ``object_to_world()`` (a row-major MATRIX, ``p_world =
    transform_point(M, p_object)``; a material's is its prim's transform) or
    its inverse."""
    provider = c.ctx.object_to_world
    m = provider()
    return m if direction == ("object", "world") else call("matrix_inverse", m)


@node("transformpoint")
def transformpoint(c: NodeCall) -> Outputs:
    v = as_type(c.inputs["in"], VECTOR)
    change = _space_change(c)
    if change is None:
        return _out(c, v)
    return _out(c, call("transform_point", _object_to_world(c, change), call("to_point", v)))


@node("transformvector")
def transformvector(c: NodeCall) -> Outputs:
    v = as_type(c.inputs["in"], VECTOR)
    change = _space_change(c)
    if change is None:
        return _out(c, v)
    return _out(c, call("transform_vector", _object_to_world(c, change), v))


@node("transformnormal")
def transformnormal(c: NodeCall) -> Outputs:
    """By the inverse transpose, then normalized (also between equal
    spaces, as MaterialX's GLSL does)."""
    n = as_type(c.inputs["in"], VECTOR)
    change = _space_change(c)
    if change is not None:
        n = call("transform_normal", _object_to_world(c, change), call("to_normal", n))
    return _out(c, call("normalize", as_type(n, VECTOR)))


# --------------------------------------------------------------------------
# Adjustment
# --------------------------------------------------------------------------

@node("remap")
def remap(c: NodeCall) -> Outputs:
    """``outlow + (in - inlow) * (outhigh - outlow) / (inhigh - inlow)``."""
    i = c.inputs
    x = as_expr(i["in"])
    scaled = (x - i["inlow"]) * (as_expr(i["outhigh"]) - i["outlow"])
    return _out(c, as_expr(i["outlow"]) + scaled / (as_expr(i["inhigh"]) - i["inlow"]))


@node("smoothstep")
def smoothstep(c: NodeCall) -> Outputs:
    """``mx_smoothstep_float``: 1 at or above ``high``, else 0 at or below
    ``low``, else GLSL's smoothstep (``high > low`` there)."""
    x, lo, hi = (as_expr(c.inputs[n]) for n in ("in", "low", "high"))
    inner = call("select", x <= lo, 0.0, call("smoothstep", lo, hi, x))
    return _out(c, call("select", x >= hi, 1.0, inner))


@node("luminance")
def luminance(c: NodeCall) -> Outputs:
    """``dot(rgb, lumacoeffs)`` in every colour channel; alpha kept."""
    x = as_expr(c.inputs["in"])
    coeffs = as_expr(c.inputs["lumacoeffs"])
    if x.type.width == 4:
        y = call("dot", call("xyz", x), coeffs)
        return _out(c, call("make_float4", y, y, y, x[3]))
    return _out(c, call("to_color", call("dot", x, coeffs)))


def _select_chain(index: Expr, choices: Sequence[Expr]) -> Expr:
    """``choices[index]`` for a whole-number float index, clamped to the
    first and last choice outside their range."""
    value = choices[-1]
    for k in range(len(choices) - 2, -1, -1):
        value = call("select", index <= float(k), choices[k], value)
    return value


def rgb_to_hsv(rgb: Expr) -> Expr:
    """``mx_rgbtohsv`` (Foley & van Dam), hue in [0, 1)."""
    r, g, b = _components(rgb)
    mincomp = call("min", r, call("min", g, b))
    maxcomp = call("max", r, call("max", g, b))
    delta = maxcomp - mincomp
    positive = maxcomp > 0.0
    s = call("select", positive, delta / call("select", positive, maxcomp, 1.0), 0.0)
    grey = s <= 0.0
    safe_delta = call("select", grey, 1.0, delta)   # delta > 0 wherever s > 0
    h = call("select", r >= maxcomp, (g - b) / safe_delta,
             call("select", g >= maxcomp, 2.0 + (b - r) / safe_delta,
                  4.0 + (r - g) / safe_delta))
    h = h * Const(np.float32(1.0) / np.float32(6.0), FLOAT)
    h = call("select", h < 0.0, h + 1.0, h)
    return call("make_color", call("select", grey, 0.0, h), s, maxcomp)


def hsv_to_rgb(hsv: Expr) -> Expr:
    """``mx_hsvtorgb``: sextant ``hi`` of ``6 fract(h)`` picks the channel
    order; saturations below 0.0001 are grey."""
    h, s, v = _components(hsv)
    h6 = 6.0 * (h - call("floor", h))   # >= 0, so trunc is floor
    hi = call("floor", h6)
    f = h6 - hi
    p = v * (1.0 - s)
    q = v * (1.0 - s * f)
    t = v * (1.0 - s * (1.0 - f))
    orders = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)]
    rgb = _select_chain(hi, [call("make_color", *o) for o in orders])
    return call("select", s < HSV_GREY_SATURATION, call("make_color", v, v, v), rgb)


@node("rgbtohsv", "hsvtorgb")
def hsv_conversion(c: NodeCall) -> Outputs:
    fn = rgb_to_hsv if c.definition.category == "rgbtohsv" else hsv_to_rgb
    x = as_expr(c.inputs["in"])
    if x.type.width == 4:
        return _out(c, _rgb_alpha(fn(call("xyz", x)), x[3]))
    return _out(c, fn(x))


# --------------------------------------------------------------------------
# Application
# --------------------------------------------------------------------------

@node("frame")
def frame(c: NodeCall) -> Outputs:
    return _out(c, c.ctx.frame())


@node("time")
def time(c: NodeCall) -> Outputs:
    """The host's time in seconds (``fps`` is unused, as the library says)."""
    return _out(c, c.ctx.time())


# --------------------------------------------------------------------------
# Channel
# --------------------------------------------------------------------------

@node("combine2", "combine3", "combine4")
def combine(c: NodeCall) -> Outputs:
    """The inputs' components in order (``combine2_color4CF``: rgb, a)."""
    count = int(c.definition.category[-1])
    parts: list[Expr] = []
    for i in range(1, count + 1):
        parts.extend(_components(c.inputs[f"in{i}"]))
    return _out(c, _build(c.output_type(), parts))


@node("convert")
def convert(c: NodeCall) -> Outputs:
    """The atomic conversions are ``float(in)`` of a boolean or integer; the
    library implements every other one as a node graph."""
    return _out(c, call("to_float", c.inputs["in"]))


@node("extract")
def extract(c: NodeCall) -> Outputs:
    """``in[index]``: a component, or row ``index`` of a matrix44 (GLSL's
    column of the transposed upload).  An index outside the value (undefined
    in GLSL) reads the nearest component, with a warning when it is known
    at lowering time."""
    x = as_expr(c.inputs["in"])
    index = as_expr(c.inputs["index"])
    if x.type == MATRIX and c.definition.input("in").mx_type == "matrix33":
        e = _matrix_entries(x)
        choices = [call("make_vector", *e[4 * r:4 * r + 3]) for r in range(3)]
    elif x.type == MATRIX:
        e = _matrix_entries(x)
        choices = [call("make_float4", *e[4 * r:4 * r + 4]) for r in range(4)]
    else:
        choices = _components(x)
    if isinstance(index, Const):
        k = int(np.asarray(index.value).reshape(-1)[0])
        if not 0 <= k < len(choices):
            c.warn("materialx-index", f"extract index {k} is outside 0..{len(choices) - 1}; "
                   "clamped")
            k = min(max(k, 0), len(choices) - 1)
        return _out(c, choices[k])
    return _out(c, _select_chain(call("to_float", index), choices))


# --------------------------------------------------------------------------
# Compositing (fg over bg, blended by mix)
# --------------------------------------------------------------------------

def _fg_bg_mix(c: NodeCall) -> tuple[Expr, Expr, Expr]:
    return as_expr(c.inputs["fg"]), as_expr(c.inputs["bg"]), as_expr(c.inputs["mix"])


_BLENDS: dict[str, Callable[[Expr, Expr], Expr]] = {
    "plus": lambda fg, bg: bg + fg,
    "minus": lambda fg, bg: bg - fg,
    "difference": lambda fg, bg: call("abs", bg - fg),
    "screen": lambda fg, bg: 1.0 - (1.0 - fg) * (1.0 - bg),
}


@node(*_BLENDS)
def blend(c: NodeCall) -> Outputs:
    """``mix * blend(fg, bg) + (1 - mix) * bg``."""
    fg, bg, m = _fg_bg_mix(c)
    return _out(c, m * _BLENDS[c.definition.category](fg, bg) + (1.0 - m) * bg)


def _burn(fg: Expr, bg: Expr, m: Expr) -> Expr:
    small = call("abs", fg) < M_FLOAT_EPS
    safe_fg = call("select", small, 1.0, fg)
    return call("select", small, 0.0, m * (1.0 - (1.0 - bg) / safe_fg) + (1.0 - m) * bg)


def _dodge(fg: Expr, bg: Expr, m: Expr) -> Expr:
    small = call("abs", 1.0 - fg) < M_FLOAT_EPS
    safe = call("select", small, 1.0, 1.0 - fg)
    return call("select", small, 0.0, m * (bg / safe) + (1.0 - m) * bg)


@node("burn", "dodge")
def burn_dodge(c: NodeCall) -> Outputs:
    """``mx_burn_float``/``mx_dodge_float`` per channel: 0 where the divisor
    is below M_FLOAT_EPS."""
    fg, bg, m = _fg_bg_mix(c)
    fn = _burn if c.definition.category == "burn" else _dodge
    return _out(c, _componentwise(c.output_type(), fn, fg, bg, m))


@node("disjointover")
def disjointover(c: NodeCall) -> Outputs:
    """``mx_disjointover_color4``."""
    fg, bg, m = _fg_bg_mix(c)
    fg_rgb, bg_rgb = call("xyz", fg), call("xyz", bg)
    summed = fg[3] + bg[3]
    no_bg = call("abs", bg[3]) < M_FLOAT_EPS
    x = (1.0 - fg[3]) / call("select", no_bg, 1.0, bg[3])
    over = call("select", no_bg, Const((0.0, 0.0, 0.0), FLOAT3), fg_rgb + bg_rgb * x)
    rgb = call("select", summed <= 1.0, fg_rgb + bg_rgb, over)
    alpha = call("min", summed, 1.0)
    rgb = rgb * m + (1.0 - m) * bg_rgb
    alpha = alpha * m + (1.0 - m) * bg[3]
    return _out(c, _rgb_alpha(rgb, alpha))


@node("in")
def in_(c: NodeCall) -> Outputs:
    fg, bg, m = _fg_bg_mix(c)
    return _out(c, fg * bg[3] * m + bg * (1.0 - m))


@node("mask")
def mask(c: NodeCall) -> Outputs:
    fg, bg, m = _fg_bg_mix(c)
    return _out(c, bg * fg[3] * m + bg * (1.0 - m))


@node("out")
def out(c: NodeCall) -> Outputs:
    fg, bg, m = _fg_bg_mix(c)
    return _out(c, fg * (1.0 - bg[3]) * m + bg * (1.0 - m))


@node("over")
def over(c: NodeCall) -> Outputs:
    fg, bg, m = _fg_bg_mix(c)
    return _out(c, (fg + bg * (1.0 - fg[3])) * m + bg * (1.0 - m))


@node("matte")
def matte(c: NodeCall) -> Outputs:
    fg, bg, m = _fg_bg_mix(c)
    a = fg[3]
    rgb = call("xyz", fg) * a + call("xyz", bg) * (1.0 - a)
    return _out(c, _rgb_alpha(rgb, a + bg[3] * (1.0 - a)) * m + bg * (1.0 - m))


@node("inside")
def inside(c: NodeCall) -> Outputs:
    return _out(c, as_expr(c.inputs["in"]) * c.inputs["mask"])


@node("outside")
def outside(c: NodeCall) -> Outputs:
    return _out(c, as_expr(c.inputs["in"]) * (1.0 - as_expr(c.inputs["mask"])))


@node("mix")
def mix(c: NodeCall) -> Outputs:
    """GLSL ``mix(bg, fg, mix)``: ``bg (1 - mix) + fg mix``."""
    fg, bg, m = _fg_bg_mix(c)
    return _out(c, call("mix", bg, fg, m))


@node("premult")
def premult(c: NodeCall) -> Outputs:
    x = as_expr(c.inputs["in"])
    return _out(c, _rgb_alpha(call("xyz", x) * x[3], x[3]))


@node("unpremult")
def unpremult(c: NodeCall) -> Outputs:
    """``rgb / a`` (IEEE where a is 0, as GLSL)."""
    x = as_expr(c.inputs["in"])
    return _out(c, _rgb_alpha(call("xyz", x) / x[3], x[3]))


# --------------------------------------------------------------------------
# Conditional
# --------------------------------------------------------------------------

def branch(c: NodeCall, cond: Expr, then_value: Expr, else_value: Expr) -> Expr:
    """A variable set in both arms of a structured `If` on ``cond`` (not a
    ``select``: the specializing compiler must see the branch)."""
    b = c.b
    t = c.output_type()
    result = b.var(f"mx_{c.definition.category}", _zero(t), t)
    with b.if_(cond):
        b.set(result, as_type(then_value, t))
    with b.else_():
        b.set(result, as_type(else_value, t))
    return result.ref()


_COMPARISONS = {"ifgreater": "gt", "ifgreatereq": "ge", "ifequal": "eq"}


@node(*_COMPARISONS)
def if_compare(c: NodeCall) -> Outputs:
    """``(value1 OP value2) ? in1 : in2``; the boolean variants output the
    comparison itself (``? true : false``)."""
    cond = call(_COMPARISONS[c.definition.category], c.inputs["value1"], c.inputs["value2"])
    if c.output_type() == BOOL:
        return {"out": branch(c, cond, Const(True, BOOL), Const(False, BOOL))}
    return {"out": branch(c, cond, c.inputs["in1"], c.inputs["in2"])}


@node("and", "or")
def logical_binary(c: NodeCall) -> Outputs:
    return _out(c, call(c.definition.category, c.inputs["in1"], c.inputs["in2"]))


@node("not")
def logical_not(c: NodeCall) -> Outputs:
    return _out(c, call("not", c.inputs["in"]))


# --------------------------------------------------------------------------
# Organization and procedural constants
# --------------------------------------------------------------------------

def _pass_through(c: NodeCall, name: str) -> Outputs:
    if c.output_type() == STRING:
        value = c.inputs.get(name)
        if value is None:
            value = Const(c.tokens.get(name, "") or "", STRING)
        return {"out": as_expr(value)}
    return _out(c, c.inputs[name])


@node("dot")
def dot(c: NodeCall) -> Outputs:
    """The organizational pass-through."""
    return _pass_through(c, "in")


@node("constant")
def constant(c: NodeCall) -> Outputs:
    return _pass_through(c, "value")


__all__ = ["as_type", "branch", "rgb_to_hsv", "hsv_to_rgb", "M_FLOAT_EPS"]
