"""Built-in operations of the shading IR: their types and numpy semantics.

Paper section 3.1.1: "built-in functions are not represented in the source
code; the analysis engine uses a priori knowledge of their implementation".
Each `Builtin` records that knowledge once:

* ``result_type`` - the type rule used when IR is built;
* ``evaluate`` - the numpy implementation over arrays of shading points (the
  interpreter calls it; a later GLSL back-end must match it to float32);
* ``derivative`` - a forward-mode rule, so texture footprints can be derived
  for any texture-coordinate expression (RSL's Du/Dv, paper section 3.2.2);
* ``context`` - evaluated through the renderer (textures, ray-cast shadows,
  surface derivatives) rather than as pure maths;
* ``cache_required`` - no GPU implementation exists: the specializing compiler
  must force the call static (paper section 3.1.3).  Shadows are not cache
  required: the preview substitutes shadow maps for the ray cast.

Semantics are chosen to be total over finite input: normalising a zero vector
gives zero, square roots and arc-cosines clamp their domain, `pow` of a
negative base is real for integral exponents and 0 otherwise.  Division follows IEEE (shaders guard it, as in RSL); the
interpreter reports any non-finite output instead of letting it reach a pixel.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .ir import (BOOL, COLOR, FLOAT, FLOAT2, FLOAT3, FLOAT4, INT, MATRIX, NORMAL, POINT,
                 VECTOR, Expr, IRType)


@dataclass(frozen=True)
class Builtin:
    name: str
    result_type: Callable[[Sequence[Expr]], IRType]
    evaluate: Callable | None = None
    derivative: Callable | None = None
    context: bool = False
    cache_required: bool = False
    doc: str = ""
    binder: Callable | None = None

    def bind(self, types: Sequence[IRType]) -> Callable:
        """``evaluate`` specialised to one call site's argument types, so the
        interpreter does the type-dependent work once per node, not per run."""
        if self.binder is not None:
            return self.binder(tuple(types))
        evaluate, types = self.evaluate, list(types)
        return lambda values: evaluate(values, types)


BUILTINS: dict[str, Builtin] = {}


def _register(name: str, result_type, evaluate=None, derivative=None, **kw) -> None:
    if evaluate is not None and hasattr(evaluate, "binder"):
        kw.setdefault("binder", evaluate.binder)
    BUILTINS[name] = Builtin(name, result_type, evaluate, derivative, **kw)


# --------------------------------------------------------------------------
# Type rules
# --------------------------------------------------------------------------

def _fixed(t: IRType):
    return lambda args: t


def _same_as(i: int):
    return lambda args: args[i].type


def _arith_type(args: Sequence[Expr]) -> IRType:
    a, b = args[0].type, args[1].type
    if a.kind == "string" or b.kind == "string":
        raise TypeError("arithmetic on strings")
    if a.width == 1 and b.width == 1:
        return FLOAT if FLOAT.kind in (a.kind, b.kind) else INT
    if a.width == 1:
        return b
    if b.width == 1:
        return a
    if a.width != b.width:
        raise TypeError(f"arithmetic between {a} and {b}")
    if a == POINT and b == POINT:
        return VECTOR
    if a == FLOAT3:
        return b
    return a


def _widest(args: Sequence[Expr]) -> IRType:
    result = args[0].type
    for a in args[1:]:
        if a.type.width > result.width or (a.type.width == result.width and result == FLOAT3):
            result = a.type
    return FLOAT if result.kind in ("int", "bool") and result.width == 1 else result


# --------------------------------------------------------------------------
# Shape helpers: the component axis is last, width-1 values have none.
# --------------------------------------------------------------------------

def _lift(values: Sequence[np.ndarray], types: Sequence[IRType], width: int):
    """Give width-1 operands a trailing axis when mixed with wider ones."""
    if width == 1:
        return [np.asarray(v) for v in values]
    return [np.asarray(v)[..., None] if t.width == 1 else np.asarray(v)
            for v, t in zip(values, types)]


def _elementwise(fn):
    def evaluate(values, types):
        width = max(t.width for t in types)
        return fn(*_lift(values, types, width))

    def binder(types):
        width = max(t.width for t in types)
        lift = tuple(width > 1 and t.width == 1 for t in types)
        if not any(lift):
            return lambda values: fn(*values)
        return lambda values: fn(*[np.asarray(v)[..., None] if up else v
                                   for v, up in zip(values, lift)])

    evaluate.binder = binder
    return evaluate


def _f32(x):
    return np.asarray(x, dtype=np.float32)


def _safe_pow(a, b):
    """Real power where it is defined: a negative base with an integral
    exponent keeps its sign, other negative bases give 0 (not NaN)."""
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    integral = np.floor(b) == b
    magnitude = np.power(np.where(a == 0, 1.0, np.abs(a)), b)
    odd = integral & (np.mod(np.abs(b), 2.0) == 1.0)
    signed = np.where((a < 0) & odd, -magnitude, magnitude)
    result = np.where(a > 0, magnitude, np.where((a < 0) & integral, signed, 0.0))
    zero = np.where(b == 0, 1.0, np.where(b > 0, 0.0, np.inf))
    return np.where(a == 0, zero, result).astype(np.float32)


def _smoothstep(e0, e1, x):
    width = e1 - e0
    degenerate = width == 0
    t = np.minimum(np.maximum((x - e0) / np.where(degenerate, 1.0, width), 0.0), 1.0)
    smooth = t * t * (3.0 - 2.0 * t)
    return np.where(degenerate, (x >= e0).astype(np.float32), smooth).astype(np.float32)


def _dot(a, b):
    # Explicit component sums: a reduction over a length-3 axis is ~6x slower.
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    total = a[..., 0] * b[..., 0]
    for i in range(1, max(a.shape[-1], b.shape[-1])):
        total = total + a[..., i] * b[..., i]
    return total


def _length(v):
    return np.sqrt(_dot(v, v)).astype(np.float32)


def _normalize(v):
    v = np.asarray(v, dtype=np.float32)
    n = _length(v)[..., None]
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0).astype(np.float32)


def _cross(a, b):
    a, b = np.broadcast_arrays(np.asarray(a, np.float32), np.asarray(b, np.float32))
    return np.cross(a, b).astype(np.float32)


def _faceforward(n, i, nref):
    flip = _dot(nref, i) < 0
    return np.where(flip[..., None], n, -np.asarray(n)).astype(np.float32)


def _reflect(i, n):
    return (np.asarray(i) - 2.0 * _dot(n, i)[..., None] * np.asarray(n)).astype(np.float32)


def _component(v, i):
    return np.asarray(v)[..., int(i)]


def _make(*parts):
    parts = np.broadcast_arrays(*[np.asarray(p, dtype=np.float32) for p in parts])
    return np.stack(parts, axis=-1)


def _select(c, a, b, width):
    """Per-lane choice; a condition of one bool per lane applies to every
    component of a wider result."""
    c, a, b = np.asarray(c), np.asarray(a), np.asarray(b)
    if width > 1:
        c = c[..., None]
    return np.where(c, a, b)


def _uniform_matrix(m):
    """A single row-major 4x4 (the usual case: a light or object transform)."""
    m = np.asarray(m)
    return m.reshape(4, 4).astype(np.float32) if m.ndim == 1 else None


def _rows_times(v, m3):
    """v @ m3 for (n, 3) v and one 3x3 matrix, as three broadcast products
    (faster than einsum on float64 copies)."""
    v = np.asarray(v, np.float32)
    return v[..., 0:1] * m3[0] + v[..., 1:2] * m3[1] + v[..., 2:3] * m3[2]


def _transform_point(m, p):
    um = _uniform_matrix(m)
    if um is not None:
        return (_rows_times(p, um[:3, :3]) + um[3, :3]).astype(np.float32)
    m = np.asarray(m, dtype=np.float64).reshape(*np.shape(m)[:-1], 4, 4)
    p = np.asarray(p, dtype=np.float64)
    out = np.einsum("...i,...ij->...j", p, m[..., :3, :3]) + m[..., 3, :3]
    return out.astype(np.float32)


def _transform_vector(m, v):
    um = _uniform_matrix(m)
    if um is not None:
        return _rows_times(v, um[:3, :3]).astype(np.float32)
    m = np.asarray(m, dtype=np.float64).reshape(*np.shape(m)[:-1], 4, 4)
    return np.einsum("...i,...ij->...j", np.asarray(v, np.float64), m[..., :3, :3]).astype(np.float32)


def _transform_normal(m, n):
    """Normals transform by the inverse transpose (row-vector convention)."""
    m = np.asarray(m, dtype=np.float64).reshape(*np.shape(m)[:-1], 4, 4)[..., :3, :3]
    inv_t = np.swapaxes(np.linalg.inv(m), -1, -2)
    if inv_t.ndim == 2:
        return _rows_times(n, inv_t.astype(np.float32)).astype(np.float32)
    return np.einsum("...i,...ij->...j", np.asarray(n, np.float64), inv_t).astype(np.float32)


def _matrix_inverse(m):
    m = np.asarray(m, dtype=np.float64).reshape(*np.shape(m)[:-1], 4, 4)
    return np.linalg.inv(m).reshape(*m.shape[:-2], 16).astype(np.float32)


# Integer hashing shared bit-for-bit with the GPU back-end (PCG output step).
def _pcg_hash(x):
    x = np.asarray(x).astype(np.uint32)
    with np.errstate(over="ignore"):
        state = x * np.uint32(747796405) + np.uint32(2891336453)
        word = ((state >> ((state >> np.uint32(28)) + np.uint32(4))) ^ state) * np.uint32(277803737)
        return (word >> np.uint32(22)) ^ word


def _hash(seed, salt):
    with np.errstate(over="ignore"):
        mixed = np.asarray(seed).astype(np.uint32) ^ (_pcg_hash(np.asarray(salt).astype(np.uint32))
                                                     * np.uint32(0x9E3779B9))
    return _pcg_hash(mixed).astype(np.int64)


def hash_u32(seed, salt) -> np.ndarray:
    """The IR's integer hash, for renderers that must seed shading points the
    same way everywhere (reference render and bake)."""
    return _hash(seed, salt)


def _radical_inverse_2(k):
    x = np.asarray(k).astype(np.uint32)
    x = ((x << np.uint32(16)) | (x >> np.uint32(16)))
    x = ((x & np.uint32(0x55555555)) << np.uint32(1)) | ((x & np.uint32(0xAAAAAAAA)) >> np.uint32(1))
    x = ((x & np.uint32(0x33333333)) << np.uint32(2)) | ((x & np.uint32(0xCCCCCCCC)) >> np.uint32(2))
    x = ((x & np.uint32(0x0F0F0F0F)) << np.uint32(4)) | ((x & np.uint32(0xF0F0F0F0)) >> np.uint32(4))
    x = ((x & np.uint32(0x00FF00FF)) << np.uint32(8)) | ((x & np.uint32(0xFF00FF00)) >> np.uint32(8))
    return (x.astype(np.float64) * (1.0 / 4294967296.0)).astype(np.float32)


def _sample_2d(seed, k, count, salt):
    """Stratified 2-D sample k of `count`: a Hammersley point set rotated per
    shading point (Cranley-Patterson), so each point's `count` samples are
    stratified and different points decorrelate."""
    h1 = _hash(seed, salt)
    h2 = _pcg_hash(h1)
    rot = np.stack([(np.asarray(h1).astype(np.uint32) >> np.uint32(8)).astype(np.float32) / 16777216.0,
                    (np.asarray(h2).astype(np.uint32) >> np.uint32(8)).astype(np.float32) / 16777216.0],
                   axis=-1)
    k = np.asarray(k)
    count = np.maximum(np.asarray(count), 1)
    base = np.stack(np.broadcast_arrays(((k + 0.5) / count).astype(np.float32),
                                        _radical_inverse_2(k)), axis=-1)
    u = base + rot
    return (u - np.floor(u)).astype(np.float32)


def _luminance(c):
    return (np.asarray(c) @ np.array([0.2126, 0.7152, 0.0722], np.float32)).astype(np.float32)


def _blackbody(t):
    from .blackbody import blackbody_rgb
    return np.asarray(blackbody_rgb(np.asarray(t, np.float32)), np.float32)


# --------------------------------------------------------------------------
# Forward-mode derivative rules: fn(values, derivs, types) -> derivative
# --------------------------------------------------------------------------

def _d_add(v, d, t):
    w = max(x.width for x in t)
    a, b = _lift(d, t, w)
    return a + b


def _d_sub(v, d, t):
    w = max(x.width for x in t)
    a, b = _lift(d, t, w)
    return a - b


def _d_mul(v, d, t):
    w = max(x.width for x in t)
    a, b = _lift(v, t, w)
    da, db = _lift(d, t, w)
    return da * b + a * db


def _d_div(v, d, t):
    w = max(x.width for x in t)
    a, b = _lift(v, t, w)
    da, db = _lift(d, t, w)
    safe_b = np.where(b == 0, 1.0, b)
    return (da * b - a * db) / (safe_b * safe_b)


def _d_component(v, d, t):
    return np.asarray(d[0])[..., int(v[1])]


def _d_make(v, d, t):
    return _make(*d)


def _d_chain(fprime):
    return lambda v, d, t: fprime(np.asarray(v[0])) * np.asarray(d[0])


def _d_mix(v, d, t):
    w = max(x.width for x in t)
    a, b, s = _lift(v, t, w)
    da, db, ds = _lift(d, t, w)
    return da * (1 - s) + db * s + (b - a) * ds


def _d_select(v, d, t):
    width = max(x.width for x in t[1:])
    return _select(v[0], *_lift(d[1:], t[1:], width), width)


def _d_first(v, d, t):
    return np.asarray(d[0])


# --------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------

_register("add", _arith_type, _elementwise(np.add), _d_add)
_register("sub", _arith_type, _elementwise(np.subtract), _d_sub)
_register("mul", _arith_type, _elementwise(np.multiply), _d_mul)
_register("div", _arith_type, _elementwise(np.divide), _d_div)  # IEEE: shaders guard
_register("neg", _same_as(0), lambda v, t: -np.asarray(v[0]), lambda v, d, t: -np.asarray(d[0]))
_register("pow", _arith_type, _elementwise(_safe_pow))
_register("mod", _arith_type, _elementwise(lambda a, b: a - b * np.floor(a / np.where(b == 0, 1, b))))
for _name, _fn in (("lt", np.less), ("le", np.less_equal), ("gt", np.greater),
                   ("ge", np.greater_equal)):
    _register(_name, _fixed(BOOL), _elementwise(_fn))


def _equality(reduce_all: bool):
    """== and != compare whole values (GLSL semantics): one bool per lane."""
    def evaluate(v, t):
        width = max(x.width for x in t)
        a, b = _lift(v, t, width)
        same = np.equal(a, b)
        if width > 1:
            same = np.all(same, axis=-1)
        return same if reduce_all else ~same
    return evaluate


_register("eq", _fixed(BOOL), _equality(True))
_register("ne", _fixed(BOOL), _equality(False))
_register("and", _fixed(BOOL), _elementwise(np.logical_and))
_register("or", _fixed(BOOL), _elementwise(np.logical_or))
_register("not", _fixed(BOOL), lambda v, t: np.logical_not(v[0]))
def _select_type(args):
    return args[1].type if args[1].type == args[2].type else _widest(args[1:])


def _evaluate_select(v, t):
    width = max(x.width for x in t[1:])
    return _select(v[0], *_lift(v[1:], t[1:], width), width)


_register("select", _select_type, _evaluate_select, _d_select)

_unary_math = {
    "abs": (np.abs, lambda x: np.sign(x)),
    "sign": (np.sign, lambda x: np.zeros_like(x)),
    "floor": (np.floor, lambda x: np.zeros_like(x)),
    "ceil": (np.ceil, lambda x: np.zeros_like(x)),
    "fract": (lambda x: x - np.floor(x), lambda x: np.ones_like(x)),
    "sqrt": (lambda x: np.sqrt(np.maximum(x, 0)), lambda x: 0.5 / np.sqrt(np.maximum(x, 1e-30))),
    "exp": (np.exp, np.exp),
    "exp2": (np.exp2, lambda x: np.exp2(x) * np.log(2.0)),
    "log": (lambda x: np.log(np.maximum(x, 1e-30)), lambda x: 1.0 / np.maximum(x, 1e-30)),
    "log2": (lambda x: np.log2(np.maximum(x, 1e-30)), lambda x: 1.0 / (np.maximum(x, 1e-30) * np.log(2.0))),
    "sin": (np.sin, np.cos),
    "cos": (np.cos, lambda x: -np.sin(x)),
    "tan": (np.tan, lambda x: 1.0 / np.cos(x) ** 2),
    "asin": (lambda x: np.arcsin(np.clip(x, -1, 1)), None),
    "acos": (lambda x: np.arccos(np.clip(x, -1, 1)), None),
    "radians": (np.radians, lambda x: np.full_like(x, np.pi / 180.0)),
    "degrees": (np.degrees, lambda x: np.full_like(x, 180.0 / np.pi)),
}
for _name, (_fn, _fp) in _unary_math.items():
    _register(_name, lambda a: FLOAT if a[0].type.width == 1 else a[0].type,
              (lambda f: lambda v, t: _f32(f(np.asarray(v[0], np.float32))))(_fn),
              _d_chain(_fp) if _fp is not None else None)

_register("atan2", _fixed(FLOAT), lambda v, t: _f32(np.arctan2(v[0], v[1])))
_register("min", _widest, _elementwise(np.minimum))
_register("max", _widest, _elementwise(np.maximum))
# clamp/saturate of a NaN give the lower bound, as the GPU's do (its max
# returns the non-NaN operand): numpy and the GLSL agree on a guarded 0/0.
_register("clamp", _widest, _elementwise(lambda x, lo, hi: np.fmin(np.fmax(x, lo), hi)),
          lambda v, d, t: np.asarray(d[0]) * ((np.asarray(v[0]) >= v[1]) & (np.asarray(v[0]) <= v[2])))
_register("saturate", _same_as(0), lambda v, t: np.fmin(np.fmax(v[0], 0.0), 1.0))
_register("mix", _widest, _elementwise(lambda a, b, s: a * (1 - s) + b * s), _d_mix)
_register("step", _widest, _elementwise(lambda e, x: (x >= e).astype(np.float32)))
_register("smoothstep", _widest, _elementwise(_smoothstep))

_register("dot", _fixed(FLOAT), lambda v, t: _dot(v[0], v[1]))
_register("cross", _same_as(0), lambda v, t: _cross(v[0], v[1]))
_register("length", _fixed(FLOAT), lambda v, t: _length(v[0]))
def _d_normalize(v, d, t):
    """d(v/|v|) = (dv - n (n . dv)) / |v|, and 0 where v is 0."""
    vec = np.asarray(v[0], np.float32)
    length = _length(vec)[..., None]
    n = _normalize(vec)
    dv = np.asarray(d[0], np.float32)
    tangential = dv - n * _dot(n, dv)[..., None]
    return np.where(length > 0, tangential / np.where(length > 0, length, 1.0), 0.0)


_register("normalize", _same_as(0), lambda v, t: _normalize(v[0]), _d_normalize)
_register("faceforward", _same_as(0), lambda v, t: _faceforward(*v))
_register("reflect", _same_as(0), lambda v, t: _reflect(*v))
_register("luminance", _fixed(FLOAT), lambda v, t: _luminance(v[0]))
_register("component", _fixed(FLOAT), lambda v, t: _component(*v), _d_component)
_register("make_float2", _fixed(FLOAT2), lambda v, t: _make(*v), _d_make)
_register("make_float3", _fixed(FLOAT3), lambda v, t: _make(*v), _d_make)
_register("make_color", _fixed(COLOR), lambda v, t: _make(*v), _d_make)
_register("make_vector", _fixed(VECTOR), lambda v, t: _make(*v), _d_make)
_register("make_point", _fixed(POINT), lambda v, t: _make(*v), _d_make)
_register("make_normal", _fixed(NORMAL), lambda v, t: _make(*v), _d_make)
_register("make_float4", _fixed(FLOAT4), lambda v, t: _make(*v), _d_make)
for _target in (COLOR, VECTOR, POINT, NORMAL, FLOAT3):
    # Re-interpret a triple (or splat a float) as another role; free at run time.
    _register(f"to_{_target.name}", _fixed(_target),
              lambda v, t: (np.repeat(np.asarray(v[0], np.float32)[..., None], 3, -1)
                            if t[0].width == 1 else np.asarray(v[0], np.float32)),
              lambda v, d, t: (np.repeat(np.asarray(d[0])[..., None], 3, -1)
                               if t[0].width == 1 else np.asarray(d[0])))
_register("finite_or_zero", _same_as(0),
          lambda v, t: np.where(np.isfinite(v[0]), v[0], 0.0).astype(np.float32),
          lambda v, d, t: np.where(np.isfinite(v[0]), d[0], 0.0),
          doc="x where finite, else 0: cached values of a flattened branch never "
              "poison the cache (paper section 3.2.1)")
_register("to_float", _fixed(FLOAT), lambda v, t: np.asarray(v[0]).astype(np.float32), _d_first)
_register("to_int", _fixed(INT), lambda v, t: np.trunc(np.asarray(v[0])).astype(np.int64))
_register("xyz", _fixed(FLOAT3), lambda v, t: np.asarray(v[0])[..., :3],
          lambda v, d, t: np.asarray(d[0])[..., :3])
_register("xy", _fixed(FLOAT2), lambda v, t: np.asarray(v[0])[..., :2],
          lambda v, d, t: np.asarray(d[0])[..., :2])

_register("transform_point", _fixed(POINT), lambda v, t: _transform_point(v[0], v[1]))
_register("transform_vector", _fixed(VECTOR), lambda v, t: _transform_vector(v[0], v[1]))
_register("transform_normal", _fixed(NORMAL), lambda v, t: _transform_normal(v[0], v[1]))
_register("matrix_inverse", _fixed(MATRIX), lambda v, t: _matrix_inverse(v[0]))

_register("hash", _fixed(INT), lambda v, t: _hash(v[0], v[1]))
# Sample positions are not functions of screen position: no texture footprint.
_register("sample_2d", _fixed(FLOAT2), lambda v, t: _sample_2d(*v),
          lambda v, d, t: np.zeros(np.shape(_sample_2d(*v)), np.float32),
          doc="sample_2d(seed, k, K, salt): stratified sample k of K in [0,1)^2")
_register("blackbody", _fixed(COLOR), lambda v, t: _blackbody(v[0]),
          doc="UsdLux blackbody colour (UsdLuxBlackbodyTemperatureAsRgb)")


# --------------------------------------------------------------------------
# MaterialX noise primitives (libraries/stdlib/genglsl/lib/mx_noise.glsl).
#
# MaterialX defines its Perlin, cell and Worley noise - OSL's, ported to GLSL -
# on Bob Jenkins' lookup3 hash of 32-bit unsigned lattice coordinates.  numpy's
# uint32 arithmetic wraps like GLSL's `uint`, so the hash is bit-exact, and
# every float step below is written in the order MaterialX's GLSL writes it
# (the GPU half in glsl_library.py keeps that order with `precise`): Perlin
# and cell noise equal MaterialX's GLSL as llvmpipe runs it to the bit, Worley
# distances to a few ulp (the driver folds MaterialX's unmarked constant
# additions once it unrolls the neighbour loop).  The MaterialX noise *nodes*
# (`materialx_pattern_nodes.py`) are built from these per-point primitives;
# fractal noise is an IR loop over `mx_perlin_noise`.
# --------------------------------------------------------------------------

_U32 = np.uint32
_MX_F = np.float32


def _mx_seed(words: int) -> np.uint32:
    """lookup3's initial state for a key of ``words`` 32-bit words."""
    return _U32((0xDEADBEEF + (words << 2) + 13) & 0xFFFFFFFF)


def _mx_rotl(x, k: int):
    return (x << _U32(k)) | (x >> _U32(32 - k))


def _mx_bjmix(a, b, c):
    """lookup3's mix() of three uint32 words (returns the new words): six
    rounds of ``x -= y; x ^= rotl(y, k); y += z`` over (a, c, b), (b, a, c),
    (c, b, a), twice."""
    w = [a, b, c]
    for (x, y, z), k in zip(((0, 2, 1), (1, 0, 2), (2, 1, 0)) * 2, (4, 6, 8, 16, 19, 4)):
        w[x] = (w[x] - w[y]) ^ _mx_rotl(w[y], k)
        w[y] = w[y] + w[z]
    return w[0], w[1], w[2]


def _mx_bjfinal(a, b, c):
    """lookup3's final() of three uint32 words, the hash: seven rounds of
    ``x ^= y; x -= rotl(y, k)`` over (c, b), (a, c), (b, a), ..."""
    w = [a, b, c]
    for (x, y), k in zip(((2, 1), (0, 2), (1, 0)) * 3, (14, 11, 25, 16, 4, 14, 24)):
        w[x] = (w[x] ^ w[y]) - _mx_rotl(w[y], k)
    return w[2]


def _mx_hash(*words):
    """mx_hash_int over 1 to 4 lattice coordinates (uint32 arrays)."""
    seed = _mx_seed(len(words))
    if len(words) == 1:
        return _mx_bjfinal(seed + words[0], seed, seed)
    if len(words) == 2:
        return _mx_bjfinal(seed + words[0], seed + words[1], seed)
    a, b, c = seed + words[0], seed + words[1], seed + words[2]
    if len(words) == 3:
        return _mx_bjfinal(a, b, c)
    a, b, c = _mx_bjmix(a, b, c)
    return _mx_bjfinal(a + words[3], b, c)


def _mx_lattice(x):
    """mx_floor: int(floor(x)) as the uint32 bits GLSL's uint(int) keeps."""
    return np.floor(x).astype(np.int64).astype(np.uint32)


def _mx_floorfrac(x):
    """(lattice index as uint32, x - floor(x)) - mx_floorfrac."""
    whole = np.floor(x)
    return whole.astype(np.int64).astype(np.uint32), (x - whole).astype(_MX_F)


def _mx_to_01(bits):
    """mx_bits_to_01: float(bits) / float(0xffffffffu); the divisor rounds to
    2^32 in float32, so the result lies in [0, 1] (1 for the top 128 codes)."""
    return np.asarray(bits).astype(_MX_F) / _MX_F(4294967296.0)


def _mx_fade(t):
    return t * t * t * (t * (t * _MX_F(6.0) - _MX_F(15.0)) + _MX_F(10.0))


def _mx_gradient2(h, x, y):
    h = h & _U32(7)
    low = h < _U32(4)
    u = np.where(low, x, y)
    v = _MX_F(2.0) * np.where(low, y, x)
    return (np.where((h & _U32(1)) != 0, -u, u) + np.where((h & _U32(2)) != 0, -v, v))


def _mx_gradient3(h, x, y, z):
    h = h & _U32(15)
    u = np.where(h < _U32(8), x, y)
    v = np.where(h < _U32(4), y, np.where((h == _U32(12)) | (h == _U32(14)), x, z))
    return (np.where((h & _U32(1)) != 0, -u, u) + np.where((h & _U32(2)) != 0, -v, v))


def _mx_bytes(h):
    """mx_hash_vec3: the low three bytes of one hash, one per channel."""
    return (h & _U32(0xFF), (h >> _U32(8)) & _U32(0xFF), (h >> _U32(16)) & _U32(0xFF))


def _mx_perlin(p, channels: int):
    """mx_perlin_noise_float (channels 1) / mx_perlin_noise_vec3 (3) of a
    float2 or float3 position: gradients at the cell corners, quintic fade,
    bilinear/trilinear blend, then the 0.6616 (2-D) / 0.9820 (3-D) scale."""
    p = np.asarray(p, _MX_F)
    dims = p.shape[-1]
    lattice, frac = zip(*(_mx_floorfrac(p[..., i]) for i in range(dims)))
    fade = [_mx_fade(f) for f in frac]
    one = _U32(1)

    def corner(offsets):
        words = [lattice[i] + (one if o else _U32(0)) for i, o in enumerate(offsets)]
        coords = [frac[i] - _MX_F(1.0) if o else frac[i] for i, o in enumerate(offsets)]
        h = _mx_hash(*words)
        grad = _mx_gradient2 if dims == 2 else _mx_gradient3
        if channels == 1:
            return grad(h, *coords)
        return np.stack([grad(part, *coords) for part in _mx_bytes(h)], axis=-1)

    def lift(w):  # a per-point weight against a (..., 3) corner value
        return w if channels == 1 else w[..., None]

    if dims == 2:
        s, t = lift(fade[0]), lift(fade[1])
        s1 = _MX_F(1.0) - s
        v0, v1, v2, v3 = (corner(o) for o in ((0, 0), (1, 0), (0, 1), (1, 1)))
        result = (_MX_F(1.0) - t) * (v0 * s1 + v1 * s) + t * (v2 * s1 + v3 * s)
        return (_MX_F(0.6616) * result).astype(_MX_F)
    if dims != 3:
        raise ValueError("MaterialX Perlin noise is defined over 2 or 3 dimensions")
    s, t, r = lift(fade[0]), lift(fade[1]), lift(fade[2])
    s1, t1, r1 = _MX_F(1.0) - s, _MX_F(1.0) - t, _MX_F(1.0) - r
    v = [corner((i & 1, (i >> 1) & 1, (i >> 2) & 1)) for i in range(8)]
    result = (r1 * (t1 * (v[0] * s1 + v[1] * s) + t * (v[2] * s1 + v[3] * s))
              + r * (t1 * (v[4] * s1 + v[5] * s) + t * (v[6] * s1 + v[7] * s)))
    return (_MX_F(0.9820) * result).astype(_MX_F)


def _mx_cell_lattice(p, width: int):
    p = np.asarray(p, _MX_F)
    if width == 1:
        return [_mx_lattice(p)]
    return [_mx_lattice(p[..., i]) for i in range(width)]


def _mx_cell_from_lattice(words, channels: int):
    """mx_cell_noise_float / mx_cell_noise_vec3 of a lattice cell."""
    if channels == 1:
        return _mx_to_01(_mx_hash(*words))
    n = len(words)
    if n <= 2:  # the channel index is one more key word
        parts = [_mx_hash(*words, _U32(k)) for k in range(3)]
    elif n == 3:
        seed = _mx_seed(4)
        a, b, c = _mx_bjmix(seed + words[0], seed + words[1], seed + words[2])
        parts = [_mx_bjfinal(a + _U32(k), b, c) for k in range(3)]
    else:
        seed = _mx_seed(5)
        a, b, c = _mx_bjmix(seed + words[0], seed + words[1], seed + words[2])
        a = a + words[3]
        parts = [_mx_bjfinal(a, b + _U32(k), c) for k in range(3)]
    return np.stack([_mx_to_01(h) for h in np.broadcast_arrays(*parts)], axis=-1)


def _mx_cell(p, width: int, channels: int):
    """Cell noise of a ``width``-component position: one hash per unit
    lattice cell, in [0, 1]."""
    return _mx_cell_from_lattice(_mx_cell_lattice(p, width), channels)


def _mx_worley(p, jitter, style, metric, channels: int):
    """mx_worley_noise_float/vec2/vec3 over a float2 or float3 position: the
    1 to 3 smallest distances to the jittered feature points of the 3^d
    neighbouring cells (visited x-major, as the GLSL loops), square-rooted for
    metric 0 (Euclidean; 1 keeps the squares, 2 is Manhattan, 3 Chebyshev);
    style 1 ("solid") is the cell noise of the nearest point instead."""
    p = np.asarray(p, _MX_F)
    dims = p.shape[-1]
    if dims not in (2, 3):
        raise ValueError("MaterialX Worley noise is defined over 2 or 3 dimensions")
    jitter = np.asarray(jitter, _MX_F)[..., None]
    metric = np.asarray(metric)
    split = [_mx_floorfrac(p[..., i]) for i in range(dims)]
    base = [s[0].astype(np.int32).astype(np.int64) for s in split]  # GLSL's int X
    local = np.stack([s[1] for s in split], axis=-1)
    batch = np.broadcast_shapes(local.shape[:-1], jitter.shape[:-1], metric.shape)
    best = [np.full(batch, 1e6, _MX_F) for _ in range(channels)]
    nearest = np.zeros(batch + (dims,), _MX_F)
    offsets = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)] if dims == 2 else \
        [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]
    for offset in offsets:
        # The cell's feature point: cell noise of the (float) cell index,
        # moved towards the cell centre by (1 - jitter).
        cell = [(base[i] + offset[i]).astype(np.int32).astype(_MX_F) for i in range(dims)]
        rand = _mx_cell_from_lattice([_mx_lattice(c) for c in cell], 3)[..., :dims]
        off = (rand - _MX_F(0.5)) * jitter + _MX_F(0.5)
        diff = (np.asarray(offset, _MX_F) + off) - local
        ad = np.abs(diff)
        manhattan = ad[..., 0] + ad[..., 1]
        chebyshev = np.maximum(ad[..., 0], ad[..., 1])
        squared = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]
        if dims == 3:
            manhattan = manhattan + ad[..., 2]
            chebyshev = np.maximum(chebyshev, ad[..., 2])
            squared = squared + diff[..., 2] * diff[..., 2]
        dist = np.where(metric == 2, manhattan, np.where(metric == 3, chebyshev, squared))
        closer = dist < best[0]
        nearest = np.where(closer[..., None], diff, nearest)
        # Insert into the sorted list of the `channels` smallest distances
        # (the GLSL's if / else-if chain): entries after the insertion shift.
        placed = closer
        new = [np.where(closer, dist, best[0])]
        for k in range(1, channels):
            here = ~placed & (dist < best[k])
            new.append(np.where(placed, best[k - 1], np.where(here, dist, best[k])))
            placed = placed | here
        best = new
    distances = np.stack(best, axis=-1) if channels > 1 else best[0]
    distances = np.where((metric == 0)[..., None] if channels > 1 else metric == 0,
                         np.sqrt(distances), distances)
    solid = _mx_cell(nearest + p, dims, 1 if channels == 1 else 3)
    if channels == 2:
        solid = solid[..., :2]
    style = np.asarray(style)
    pick = (style == 1)[..., None] if channels > 1 else style == 1
    return np.where(pick, solid, distances).astype(_MX_F)


def _mx_noise_type(widths: tuple[int, ...], result: IRType, name: str):
    def rule(args: Sequence[Expr]) -> IRType:
        t = args[0].type
        if not t.is_numeric or t.width not in widths:
            raise TypeError(f"{name} of a {t} (expects width {' or '.join(map(str, widths))})")
        return result
    return rule


def _mx_errstate(fn):
    """``fn(values, types)`` with uint32 wrap-around (the point of the hash)
    and out-of-range float-to-int casts (GLSL leaves them undefined) quiet."""
    def evaluate(v, t):
        with np.errstate(over="ignore", invalid="ignore"):
            return fn(v, t)
    return evaluate


def _d_cell(channels: int):
    """Cell noise is constant over each lattice cell: its derivative is 0."""
    def derivative(v, d, t):
        p = np.shape(v[0])
        batch = p if t[0].width == 1 else p[:-1]
        return np.zeros(batch + ((channels,) if channels > 1 else ()), np.float32)
    return derivative


_register("mx_perlin_noise", _mx_noise_type((2, 3), FLOAT, "mx_perlin_noise"),
          _mx_errstate(lambda v, t: _mx_perlin(v[0], 1)),
          doc="mx_perlin_noise(p2|p3) -> float: MaterialX's Perlin noise (mx_noise.glsl)")
_register("mx_perlin_noise3", _mx_noise_type((2, 3), FLOAT3, "mx_perlin_noise3"),
          _mx_errstate(lambda v, t: _mx_perlin(v[0], 3)),
          doc="mx_perlin_noise3(p2|p3) -> float3: MaterialX's Perlin noise, 3 channels")
_register("mx_cell_noise", _mx_noise_type((1, 2, 3, 4), FLOAT, "mx_cell_noise"),
          _mx_errstate(lambda v, t: _mx_cell(v[0], t[0].width, 1)), _d_cell(1),
          doc="mx_cell_noise(p1..p4) -> float in [0, 1]: one hash per lattice cell")
_register("mx_cell_noise3", _mx_noise_type((1, 2, 3, 4), FLOAT3, "mx_cell_noise3"),
          _mx_errstate(lambda v, t: _mx_cell(v[0], t[0].width, 3)), _d_cell(3),
          doc="mx_cell_noise3(p1..p4) -> float3 in [0, 1]: three hashes per cell")
def _mx_worley_builtin(channels: int):
    return _mx_errstate(lambda v, t: _mx_worley(v[0], v[1], v[2], v[3], channels))


for _width, _wtype in ((1, FLOAT), (2, FLOAT2), (3, FLOAT3)):
    _name = "mx_worley_noise" + ("" if _width == 1 else str(_width))
    _register(_name, _mx_noise_type((2, 3), _wtype, _name), _mx_worley_builtin(_width),
              doc=f"{_name}(p2|p3, jitter, style, metric) -> the {_width} nearest feature "
                  "distances (style 0) or the nearest cell's cell noise (style 1)")


# Built-ins the renderer implements (the interpreter routes them to the
# shading context).  Arguments that must be compile-time constants: strings.
_register("texture", _fixed(FLOAT4), context=True,
          doc="texture(file, st, wrapS, wrapT, sourceColorSpace, fallback) -> rgba; "
              "the footprint comes from the derivatives of st")
_register("texture_valid", _fixed(BOOL), context=True,
          doc="texture_valid(file, sourceColorSpace): the file could be read (else "
              "UsdUVTexture's fallback)")
_register("surface_tangent", _fixed(VECTOR), context=True,
          doc="surface_tangent(varname, axis): dP/d(primvar[axis]) on the triangle")
_register("shadow", _fixed(FLOAT), context=True,
          doc="shadow(P, P_light) -> transmission from P to a point on the current light")
_register("shadow_dir", _fixed(FLOAT), context=True,
          doc="shadow_dir(P, L) -> transmission from P towards direction L (distant, dome)")
_register("ies", _fixed(FLOAT), context=True,
          doc="ies(file, direction_light_space, angleScale, normalize) -> profile factor")
_register("environment", _fixed(COLOR), context=True,
          doc="environment(file, direction_dome_space) -> lat-long radiance")
_register("environment_sample", _fixed(FLOAT4), context=True,
          doc="environment_sample(file, u) -> (direction_dome_space, pdf) importance sampled")
_register("environment_pdf", _fixed(FLOAT), context=True,
          doc="environment_pdf(file, direction_dome_space) -> solid-angle density")

CONTEXT_BUILTINS = frozenset(name for name, b in BUILTINS.items() if b.context)
