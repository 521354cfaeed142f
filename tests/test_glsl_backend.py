"""The GLSL back-end (specialize/glsl_codegen.py, gpu_evaluator.py) against
its oracle, the numpy interpreter (docs/architecture.md section 5, step 2).

Every test runs the *same* IR program both ways - GLSL on llvmpipe through
EGL, and `run_program` on the same channels - and compares.  Tolerances:

* Arithmetic, comparisons, selections, dot/cross/normalize and the rest of
  the algebra are bit-identical on llvmpipe (IEEE float32, no contraction; the
  back-end spells dot products out in numpy's order), so they are held to
  ~1 ulp (``EXACT``).  Hashing and stratified sampling are integer code and
  are compared for equality.
* Transcendental built-ins go through the driver's sin/cos/tan/exp/exp2/log
  (<= 3 ulp measured on llvmpipe; pow = exp2(b log2 a) loses ~|b log2 a| ulp)
  or the library's Cephes asin/acos/atan (~1 ulp): ``TRANSCENDENTAL``.
* Matrix inverses are float64 in numpy and float32 cofactors on the GPU; the
  test matrices have condition numbers below ~10: ``INVERSE``.
* Whole shading (a UsdPreviewSurface lit by a sampled UsdLux light) chains
  a few hundred operations; differences are the transcendental ulps above,
  amplified by the BRDF's conditioning.  With a well-conditioned material
  (GGX alpha >= 0.09) the measured worst is ~3e-5 of the image's peak, so
  ``SHADING`` allows 1e-4 of the peak plus rtol 1e-4.  (Near-mirror lobes -
  the default clearcoatRoughness 0.01, alpha 1e-4 - turn a 1-ulp difference
  in L into ~1e-3 on single samples; that is float32, not the back-end.)
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lightspeed.bake.scene import Connection, Light, Material, ShaderInput, ShaderNode
from lightspeed.specialize import ir
from lightspeed.specialize.builtins import BUILTINS, hash_u32
from lightspeed.specialize.channel_layout import ChannelLayout
from lightspeed.specialize.glsl_codegen import (SUPPORTED_BUILTINS, GlslCodegenError, GlslShader,
                                                generate_shader)
from lightspeed.specialize.gpu_evaluator import GlslCompileError, GpuEvaluator
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir import (BOOL, COLOR, FLOAT, FLOAT2, FLOAT3, FLOAT4, INT, MATRIX,
                                      NORMAL, POINT, VECTOR, Assign, Break, CacheRead, Call,
                                      Const, Continue, For, Global, If, Illuminance, LightValue,
                                      Param, PrimvarRead, Program, SetOutput, Variable, While,
                                      call)
from lightspeed.specialize.ir_builder import ProgramBuilder, color, vector
from lightspeed.specialize.light_shaders import lower_light
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.usdshade_frontend import lower_material

from literal_primvars import LiteralPrimvars

EXACT = dict(rtol=2.5e-7, atol=1e-30)
TRANSCENDENTAL = dict(rtol=5e-6, atol=2e-6)
INVERSE = dict(rtol=2e-5, atol=2e-6)


@pytest.fixture(scope="module")
def gpu():
    """The evaluator on its own headless GL 4.3 context; one that cannot be
    made fails the tests (or skips them where LIGHTSPEED_ALLOW_NO_GL=1 says
    there is no GL on purpose): the suite's rule, tests/conftest.py."""
    evaluator = GpuEvaluator()
    yield evaluator
    evaluator.release()


# ---------------------------------------------------------------------------
# helpers: one program, both back-ends


def dynamic_program(body, params=(), name="test:dynamic") -> Program:
    return Program(name, "dynamic", tuple(body), {"Ci": COLOR}, {p.name: p for p in params})


def run_gpu(gpu, program, layout, values, count, *, light=None, params=None, light_link=None,
            light_index=0, services=None, unroll_limit=8, fold_uniforms=True):
    shader = generate_shader(program, light, layout, services=services,
                             unroll_limit=unroll_limit, fold_uniforms=fold_uniforms)
    compiled = gpu.compile(shader)
    floats, ints = layout.pack({k: v for k, v in values.items()
                                if layout.channels[k].stored}, count)
    try:
        outputs = []
        for p in params if isinstance(params, list) else [params]:
            outputs.append(gpu.shade(compiled, floats, ints, count, p,
                                     light.bindings if light is not None else None,
                                     light_link, None, light_index=light_index))
        return outputs if isinstance(params, list) else outputs[0]
    finally:
        compiled.release()


def run_numpy(program, values, count, *, lights=(), params=None, globals_=None, services=None):
    pts = ShadingPoints(count, globals_ or {}, services or ShadingServices(), channels=values)
    return run_program(program, pts, bindings=params, lights=list(lights))["Ci"]


def components(expr) -> list:
    """An IR value as scalar float expressions (bools as 0/1)."""
    t = expr.type
    if t.width == 1:
        if t.kind == "bool":
            return [call("select", expr, 1.0, 0.0)]
        return [call("to_float", expr)]
    return [call("component", expr, Const(i, INT)) for i in range(t.width)]


def output_chunks(expr, chunk: Param) -> list:
    """Statements writing components 3j..3j+2 of ``expr`` to Ci when the
    ``chunk`` parameter is j (one shader shows any width)."""
    comps = components(expr)
    out = []
    for j in range(0, len(comps), 3):
        part = (comps[j:j + 3] + [ir.as_expr(0.0)] * 3)[:3]
        out.append(If(call("eq", chunk, Const(j // 3, INT)),
                      (SetOutput("Ci", call("make_color", *part)),)))
    return out, -(-len(comps) // 3)


# ---------------------------------------------------------------------------
# random channel data with the edge cases each built-in cares about

N_POINTS = 2048
SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 3.0, -3.0, 1.5, 0.25, 4.0,
                    -4.0, 1e-3, 10.0], np.float32)


def random_values(t, rng, n, hint=None):
    if t == MATRIX:
        m = rng.normal(0.0, 0.5, (n, 4, 4)) + 3.0 * np.eye(4)
        return m.reshape(n, 16).astype(np.float32)
    if t.kind == "bool":
        return rng.random(n) < 0.5
    if t.kind == "int":
        return rng.integers(-50, 50, n).astype(np.int64)
    shape = (n,) if t.width == 1 else (n, t.width)
    if hint == "unit":
        v = rng.uniform(-1.5, 1.5, shape)
    elif hint == "kelvin":
        v = rng.uniform(500.0, 12000.0, shape)
    elif hint == "small":
        v = rng.uniform(-3.0, 3.0, shape)
    elif hint == "exponent":
        v = np.where(rng.random(shape) < 0.5, rng.integers(-3, 4, shape), rng.normal(0, 2, shape))
        v = np.where(rng.random(shape) < 0.2, 0.5 * rng.integers(-5, 6, shape), v)
    else:
        v = rng.normal(0.0, 3.0, shape)
    v = np.asarray(v, np.float32)
    if hint not in ("kelvin",):
        lanes = min(n, 4 * SPECIAL.size)
        pick = SPECIAL[rng.integers(0, SPECIAL.size, (lanes,) + shape[1:])]
        v[:lanes] = pick
    if t.width > 1:
        v[lanes - 8:lanes] = 0.0  # zero vectors (normalize, length)
    return v


def builtin_case(gpu, op, types, hints=(), *, seed=0, consts=None, tolerance=EXACT,
                 tweak=None):
    """op(CacheRead args...) on N_POINTS random points, GLSL vs numpy."""
    rng = np.random.default_rng(seed)
    values = {f"a{i}": random_values(t, rng, N_POINTS, hints[i] if i < len(hints) else None)
              for i, t in enumerate(types)}
    if tweak is not None:
        tweak(values, rng)
    args = [CacheRead(f"a{i}", t) for i, t in enumerate(types)]
    for i, c in (consts or {}).items():
        args.insert(i, c)
    result = call(op, *args)
    chunk = Param("chunk", INT, 0)
    body, chunks = output_chunks(result, chunk)
    program = dynamic_program(body, [chunk])
    layout = ChannelLayout.build([(f"a{i}", t) for i, t in enumerate(types)])
    params = [{"chunk": j} for j in range(chunks)]
    got = run_gpu(gpu, program, layout, values, N_POINTS, params=params)
    for p, g in zip(params, got):
        want = run_numpy(program, values, N_POINTS, params=p)
        np.testing.assert_allclose(g, want, err_msg=f"{op}{tuple(types)} chunk {p}",
                                   **tolerance)
    return values, got


# ---------------------------------------------------------------------------
# built-ins, one shader each

F, I, B, C, V, P, Nn = FLOAT, INT, BOOL, COLOR, VECTOR, POINT, NORMAL

ALGEBRA = [
    ("add", (F, F)), ("add", (C, F)), ("add", (F, C)), ("add", (I, I)), ("add", (I, F)),
    ("add", (P, P)), ("add", (FLOAT2, FLOAT2)), ("add", (FLOAT4, F)), ("add", (MATRIX, F)),
    ("sub", (V, V)), ("sub", (I, I)), ("sub", (F, C)),
    ("mul", (C, C)), ("mul", (F, V)), ("mul", (I, I)), ("mul", (MATRIX, MATRIX)),
    ("div", (F, F)), ("div", (C, F)), ("div", (F, C)), ("div", (I, F)),
    ("neg", (F,)), ("neg", (C,)), ("neg", (I,)),
    ("mod", (F, F)), ("mod", (C, F)), ("mod", (I, I)),
    ("lt", (F, F)), ("le", (I, F)), ("gt", (I, I)), ("ge", (F, I)),
    ("and", (B, B)), ("or", (B, B)), ("not", (B,)),
    ("select", (B, C, C)), ("select", (B, F, F)), ("select", (B, C, F)), ("select", (B, I, I)),
    ("select", (B, I, F)),
    ("abs", (F,)), ("abs", (C,)), ("sign", (F,)), ("floor", (C,)), ("ceil", (F,)),
    ("fract", (F,)), ("fract", (FLOAT2,)), ("sqrt", (F,)), ("sqrt", (C,)),
    ("radians", (F,)), ("degrees", (V,)),
    ("min", (F, F)), ("min", (C, F)), ("max", (F, C)), ("max", (I, I)),
    ("clamp", (F, F, F)), ("clamp", (C, F, F)), ("clamp", (C, C, C)),
    ("saturate", (F,)), ("saturate", (C,)), ("saturate", (I,)),
    ("mix", (C, C, F)), ("mix", (F, F, F)), ("mix", (C, C, C)),
    ("step", (F, F)), ("step", (F, C)),
    ("dot", (V, V)), ("dot", (FLOAT2, FLOAT2)), ("dot", (FLOAT4, FLOAT4)), ("dot", (Nn, V)),
    ("cross", (V, V)), ("length", (V,)), ("length", (FLOAT2,)),
    ("normalize", (V,)), ("normalize", (FLOAT2,)), ("normalize", (FLOAT4,)),
    ("faceforward", (Nn, V, Nn)), ("reflect", (V, Nn)), ("luminance", (C,)),
    ("make_float2", (F, F)), ("make_float3", (F, I, F)), ("make_color", (F, F, F)),
    ("make_vector", (F, F, F)), ("make_point", (I, F, F)), ("make_normal", (F, F, F)),
    ("make_float4", (F, F, F, F)),
    ("to_color", (F,)), ("to_vector", (I,)), ("to_point", (C,)), ("to_normal", (V,)),
    ("to_float3", (C,)), ("to_float", (I,)), ("to_float", (B,)), ("to_int", (F,)),
    ("xyz", (FLOAT4,)), ("xy", (FLOAT4,)), ("xy", (C,)),
    ("finite_or_zero", (F,)), ("finite_or_zero", (C,)),
]


def _name(case):
    op, types = case
    return f"{op}({','.join(t.name for t in types)})"


@pytest.mark.parametrize("case", ALGEBRA, ids=[_name(c) for c in ALGEBRA])
def test_algebraic_builtins_match_numpy_to_an_ulp(gpu, case):
    op, types = case
    hints = {"mod": ("small", "small"), "div": ("small", "small")}.get(op, ())
    # numpy's luminance is a BLAS matrix product (its own summation order):
    # allow an ulp of the largest term (|c| < ~12 here) instead of the result's.
    tolerance = dict(rtol=2.5e-7, atol=2e-6) if op == "luminance" else EXACT
    builtin_case(gpu, op, types, hints, tolerance=tolerance)


def _equal_lanes(values, rng):
    """Make a0 == a1 on half the lanes (and equal in one component only on
    others), so eq/ne see every case."""
    a0, a1 = values["a0"], values["a1"]
    same = rng.random(len(a0)) < 0.5
    if a1.shape == a0.shape:
        a1[same] = a0[same]
        if a0.ndim > 1:
            a1[~same, 0] = a0[~same, 0]
    else:  # a vector against a scalar: splat the scalar into some lanes
        a0[same] = a1[same][:, None]


@pytest.mark.parametrize("op", ["eq", "ne"])
@pytest.mark.parametrize("types", [(F, F), (C, C), (I, I), (B, B), (C, F), (V, Nn)],
                         ids=lambda t: ",".join(x.name for x in t))
def test_equality_compares_whole_values(gpu, op, types):
    builtin_case(gpu, op, types, tweak=_equal_lanes)


TRANSCENDENTALS = [
    ("exp", (F,), ("small",)), ("exp2", (C,), ("small",)), ("log", (F,), ()),
    ("log2", (C,), ()), ("sin", (F,), ()), ("cos", (V,), ()), ("tan", (F,), ("small",)),
    ("asin", (F,), ("unit",)), ("acos", (C,), ("unit",)), ("atan2", (F, F), ()),
    ("pow", (F, F), ("small", "exponent")), ("pow", (C, F), ("small", "exponent")),
    ("pow", (F, C), ("small", "exponent")),
    ("smoothstep", (F, F, F), ()), ("smoothstep", (C, C, C), ()), ("smoothstep", (F, F, C), ()),
    ("blackbody", (F,), ("kelvin",)),
]


@pytest.mark.parametrize("case", TRANSCENDENTALS, ids=[_name(c[:2]) for c in TRANSCENDENTALS])
def test_transcendental_builtins_match_numpy_in_float32(gpu, case):
    op, types, hints = case

    def tweak(values, rng):
        if op == "smoothstep":  # equal edges on some lanes, ordered edges elsewhere
            e0, e1 = values["a0"], values["a1"]
            if e0.shape == e1.shape:
                values["a1"] = np.where(rng.random(e0.shape) < 0.2, e0, e0 + np.abs(e1))
    builtin_case(gpu, op, types, hints, tolerance=TRANSCENDENTAL, tweak=tweak)


@pytest.mark.parametrize("op,types", [("transform_normal", (MATRIX, Nn)),
                                      ("matrix_inverse", (MATRIX,))])
def test_matrix_inverses_match_numpy_float64_to_float32(gpu, op, types):
    builtin_case(gpu, op, types, tolerance=INVERSE)


@pytest.mark.parametrize("op,types", [("transform_point", (MATRIX, P)),
                                      ("transform_vector", (MATRIX, V))])
def test_transforms_by_per_point_matrices(gpu, op, types):
    # numpy transforms by per-point matrices in float64 (einsum): an ulp of
    # the largest term (|m p| < ~40 here) rather than of the result.
    builtin_case(gpu, op, types, tolerance=dict(rtol=2.5e-7, atol=8e-6))


@pytest.mark.parametrize("op", ["transform_point", "transform_vector", "transform_normal"])
def test_transforms_by_a_uniform_matrix_use_the_row_vector_convention(gpu, op):
    """A light's 4x4 as a parameter: numpy's p @ M with translation in the
    last row, uploaded as the 16 row-major floats (G = M^T in GLSL)."""
    rng = np.random.default_rng(8)
    m = rng.normal(0.0, 0.5, (4, 4)) + 2.0 * np.eye(4)
    m[:3, 3] = (0.0, 0.0, 0.0)
    m[3, :3] = (1.0, -2.0, 3.0)
    flat = m.reshape(16).astype(np.float32)
    matrix = Param("xf", MATRIX, flat)
    kind = {"transform_point": P, "transform_vector": V, "transform_normal": Nn}[op]
    program = dynamic_program([SetOutput("Ci", call("to_color", call(op, matrix,
                                                                   CacheRead("v", kind))))],
                              [matrix])
    values = {"v": rng.normal(size=(512, 3)).astype(np.float32)}
    layout = ChannelLayout.build([("v", kind)])
    got = run_gpu(gpu, program, layout, values, 512)
    want = run_numpy(program, values, 512)
    tolerance = INVERSE if op == "transform_normal" else dict(rtol=2.5e-7, atol=2e-6)
    np.testing.assert_allclose(got, want, **tolerance)
    v64 = values["v"].astype(np.float64)
    expected = {"transform_point": v64 @ m[:3, :3] + m[3, :3],
                "transform_vector": v64 @ m[:3, :3],
                "transform_normal": v64 @ np.linalg.inv(m[:3, :3]).T}[op]
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("source,index", [(COLOR, 1), (FLOAT4, 3), (MATRIX, 7), (MATRIX, 12)])
def test_component_reads_rows_of_the_row_major_matrix(gpu, source, index):
    builtin_case(gpu, "component", (source,), consts={1: Const(index, INT)})


def test_every_pure_builtin_is_supported():
    pure = {name for name, b in BUILTINS.items() if not b.context}
    assert pure <= SUPPORTED_BUILTINS
    assert {"shadow", "shadow_dir", "ies", "environment", "environment_sample",
            "environment_pdf"} <= SUPPORTED_BUILTINS


PI = math.pi
# (arguments..., the value builtins.py defines); a non-finite result is
# written as 0 by both back-ends.
EDGES = [
    ("pow", [(-2.0, 3.0, -8.0), (-2.0, 2.0, 4.0), (-2.0, 0.5, 0.0), (0.0, 0.0, 1.0),
             (0.0, 2.5, 0.0), (0.0, -1.0, 0.0), (-0.0, 3.0, 0.0), (2.0, -1.0, 0.5),
             (-8.0, -3.0, -1.0 / 512.0), (4.0, 0.5, 2.0)]),
    ("sqrt", [(-1.0, 0.0), (0.0, 0.0), (4.0, 2.0)]),
    ("acos", [(1.5, 0.0), (-1.5, PI), (1.0, 0.0), (-1.0, PI), (0.5, PI / 3.0)]),
    ("asin", [(2.0, PI / 2.0), (-2.0, -PI / 2.0), (1.0, PI / 2.0), (0.0, 0.0)]),
    ("log", [(0.0, math.log(1e-30)), (-1.0, math.log(1e-30)), (1.0, 0.0)]),
    ("mod", [(5.5, 0.0, 5.5), (-5.5, 2.0, 0.5), (5.5, -2.0, -0.5), (-1.0, 3.0, 2.0)]),
    ("smoothstep", [(1.0, 1.0, 0.5, 0.0), (1.0, 1.0, 1.0, 1.0), (1.0, 1.0, 2.0, 1.0),
                    (2.0, 1.0, 1.5, 0.5)]),
    ("atan2", [(0.0, 0.0, 0.0), (1.0, 0.0, PI / 2.0), (-1.0, 0.0, -PI / 2.0), (0.0, -1.0, PI),
               (-0.0, -1.0, -PI), (-1.0, -1.0, -0.75 * PI)]),
]


@pytest.mark.parametrize("op,rows", EDGES, ids=[e[0] for e in EDGES])
def test_builtin_edge_cases_have_the_ir_semantics(gpu, op, rows):
    data = np.array(rows, np.float32)
    arity = data.shape[1] - 1
    values = {f"a{i}": np.ascontiguousarray(data[:, i]) for i in range(arity)}
    args = [CacheRead(f"a{i}", FLOAT) for i in range(arity)]
    program = dynamic_program([SetOutput("Ci", call("to_color", call(op, *args)))])
    layout = ChannelLayout.build([(f"a{i}", FLOAT) for i in range(arity)])
    got = run_gpu(gpu, program, layout, values, len(rows))
    want = run_numpy(program, values, len(rows))
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got[:, 0], data[:, -1], rtol=1e-6, atol=1e-7)


_POW_PROGRAM = dynamic_program([SetOutput("Ci", color(call("pow", CacheRead("a", F),
                                                           CacheRead("b", F))))])
_POW_LAYOUT = ChannelLayout.build([("a", F), ("b", F)])


@pytest.fixture(scope="module")
def pow_shader(gpu):
    compiled = gpu.compile(generate_shader(_POW_PROGRAM, None, _POW_LAYOUT))
    yield compiled
    compiled.release()


_FLOATS = dict(width=32, allow_nan=False, allow_subnormal=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-100.0, 100.0, **_FLOATS),
                          st.one_of(st.integers(-8, 8).map(float),
                                    st.floats(-8.0, 8.0, **_FLOATS))),
                min_size=1, max_size=64))
def test_pow_matches_numpy_for_any_base_and_exponent(gpu, pow_shader, pairs):
    # GLSL pow is exp2(b log2 |a|): its error is ~|b log2 |a|| ulp, <= ~60 ulp
    # here; atol covers results in float32's subnormal range.
    data = np.array(pairs, np.float32).reshape(-1, 2)
    values = {"a": np.ascontiguousarray(data[:, 0]), "b": np.ascontiguousarray(data[:, 1])}
    floats, ints = _POW_LAYOUT.pack(values, len(data))
    got = gpu.shade(pow_shader, floats, ints, len(data))
    np.testing.assert_allclose(got, run_numpy(_POW_PROGRAM, values, len(data)), rtol=2e-5,
                               atol=1e-37)


def test_normalize_of_zero_and_select_per_lane(gpu):
    v = np.zeros((6, 3), np.float32)
    v[::2] = [[3.0, 4.0, 0.0]]
    cond = np.array([True, False, True, True, False, False])
    values = {"v": v, "c": cond}
    program = dynamic_program([SetOutput("Ci", call("select", CacheRead("c", BOOL),
                                                    call("to_color", call("normalize",
                                                                          CacheRead("v", V))),
                                                    color(7.0)))])
    layout = ChannelLayout.build([("v", V), ("c", BOOL)])
    got = run_gpu(gpu, program, layout, values, 6)
    np.testing.assert_array_equal(got, run_numpy(program, values, 6))
    np.testing.assert_array_equal(got[0], np.float32([0.6, 0.8, 0.0]))
    np.testing.assert_array_equal(got[3], [0.0, 0.0, 0.0])  # normalize(0) = 0
    np.testing.assert_array_equal(got[1], [7.0, 7.0, 7.0])


# ---------------------------------------------------------------------------
# hash and sample_2d: bit-exact


_HASH_PROGRAM = dynamic_program([SetOutput("Ci", color(call(
    "select", call("eq", call("hash", CacheRead("seed", INT), CacheRead("salt", INT)),
                   CacheRead("expected", INT)), 1.0, 0.0)))])
_HASH_LAYOUT = ChannelLayout.build([("seed", INT), ("salt", INT), ("expected", INT)])


@pytest.fixture(scope="module")
def hash_shader(gpu):
    compiled = gpu.compile(generate_shader(_HASH_PROGRAM, None, _HASH_LAYOUT))
    yield compiled
    compiled.release()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2 ** 32 - 1), st.integers(-2 ** 31, 2 ** 31 - 1)),
                min_size=1, max_size=64))
def test_hash_is_bit_exact_for_any_seed_and_salt(gpu, hash_shader, pairs):
    seeds = np.array([p[0] for p in pairs], np.int64)
    salts = np.array([p[1] for p in pairs], np.int64)
    values = {"seed": seeds, "salt": salts, "expected": hash_u32(seeds, salts)}
    floats, ints = _HASH_LAYOUT.pack(values, len(pairs))
    got = gpu.shade(hash_shader, floats, ints, len(pairs))
    np.testing.assert_array_equal(got, 1.0)
    np.testing.assert_array_equal(run_numpy(_HASH_PROGRAM, values, len(pairs)), 1.0)


@pytest.mark.parametrize("count", [1, 3, 16, 64])
def test_sample_2d_is_bit_exact(gpu, count):
    rng = np.random.default_rng(count)
    n = 4096
    values = {"seed": rng.integers(0, 2 ** 32, n, dtype=np.int64),
              "k": rng.integers(0, count, n).astype(np.int64),
              "salt": rng.integers(-1000, 100000, n).astype(np.int64)}
    u = call("sample_2d", CacheRead("seed", INT), CacheRead("k", INT), Const(count, INT),
             CacheRead("salt", INT))
    program = dynamic_program([SetOutput("Ci", call("make_color", u[0], u[1], 0.0))])
    layout = ChannelLayout.build([(k, INT) for k in values])
    got = run_gpu(gpu, program, layout, values, n)
    np.testing.assert_array_equal(got, run_numpy(program, values, n))


# ---------------------------------------------------------------------------
# control flow: per-fragment GLSL branches == the interpreter's lane masks


def _flow_values(n=N_POINTS, seed=11):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 2.0, n).astype(np.float32)
    x[:8] = [0.0, -0.0, 1.0, -1.0, 0.0, 2.0, 0.0, -3.0]
    return {"x": x, "y": rng.normal(0.0, 2.0, n).astype(np.float32),
            "n": rng.integers(0, 12, n).astype(np.int64)}


_FLOW_LAYOUT = ChannelLayout.build([("x", F), ("y", F), ("n", I)])


def _check_flow(gpu, body, unroll_limits=(0, 64)):
    program = dynamic_program(body)
    values = _flow_values()
    want = run_numpy(program, values, N_POINTS)
    for limit in unroll_limits:  # rolled and unrolled loops
        got = run_gpu(gpu, program, _FLOW_LAYOUT, values, N_POINTS, unroll_limit=limit)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7, err_msg=f"unroll {limit}")
    return want


X, Y, NUM = CacheRead("x", F), CacheRead("y", F), CacheRead("n", I)


def test_if_else_runs_each_branch_on_its_own_lanes(gpu):
    r = Variable("r", F)
    want = _check_flow(gpu, [If(X > 0.0, (Assign(r, call("sqrt", X)),),
                                (Assign(r, X * -2.0),)),
                             SetOutput("Ci", color(r))])
    assert (want[:, 0] > 0).any() and (want[:, 0] == 0).any()


def test_nested_ifs_and_a_read_of_an_unassigned_variable(gpu):
    r, s = Variable("r", F), Variable("s", F)
    body = [If(X > 0.0,
               (If(Y > 0.0, (Assign(r, X * Y),), (Assign(r, X - Y),
                                                  Assign(s, ir.as_expr(1.0)))),),
               (If(Y > 1.0, (Assign(s, Y),)),)),
            SetOutput("Ci", call("make_color", r, s, r + s))]
    _check_flow(gpu, body)


def test_a_branch_guards_a_division_by_zero(gpu):
    r = Variable("r", F)
    want = _check_flow(gpu, [Assign(r, ir.as_expr(7.0)),
                             If(call("ne", X, 0.0), (Assign(r, 1.0 / X),)),
                             SetOutput("Ci", color(r))])
    assert np.all(np.isfinite(want)) and want[0, 0] == 7.0


def test_for_with_per_lane_break_and_continue(gpu):
    acc, i = Variable("acc", F), Variable("i", INT)
    body = [For(i, 0, 10, (If(call("gt", i.ref(), NUM), (Break(),)),
                           If(call("eq", call("mod", i.ref(), Const(2, INT)), Const(1, INT)),
                              (Continue(),)),
                           Assign(acc, acc.ref() + call("to_float", i.ref()) * X))),
            SetOutput("Ci", call("make_color", acc, call("to_float", NUM), 0.0))]
    _check_flow(gpu, body)


def test_nested_loops_break_only_the_inner_one(gpu):
    acc, i, j = Variable("acc", F), Variable("i", INT), Variable("j", INT)
    inner = For(j, 0, 5, (If(call("ge", j.ref(), i.ref()), (Break(),)),
                          Assign(acc, acc.ref() + Y)))
    body = [For(i, 0, 6, (inner, If(call("gt", acc.ref(), X * 3.0), (Break(),)))),
            SetOutput("Ci", color(acc))]
    _check_flow(gpu, body)


def test_while_stops_at_its_condition_or_its_bound(gpu):
    x, count = Variable("x", F), Variable("count", F)
    body = [Assign(x, call("abs", X) * 8.0),
            While(call("gt", x.ref(), 1.0), (Assign(x, x.ref() * 0.5),
                                              Assign(count, count.ref() + 1.0)), 4),
            SetOutput("Ci", call("make_color", x, count, 0.0))]
    want = _check_flow(gpu, body, unroll_limits=(8,))
    assert want[:, 1].max() == 4.0 and want[:, 1].min() == 0.0  # bound and no iteration


def test_while_with_continue(gpu):
    x, acc = Variable("x", F), Variable("acc", F)
    body = [Assign(x, call("abs", X) * 4.0),
            While(call("gt", x.ref(), 0.5),
                  (Assign(x, x.ref() - 1.0),
                   If(call("lt", x.ref(), Y), (Continue(),)),
                   Assign(acc, acc.ref() + x.ref())), 10),
            SetOutput("Ci", call("make_color", x, acc, 0.0))]
    _check_flow(gpu, body, unroll_limits=(8,))


# ---------------------------------------------------------------------------
# the light loop


GLOBALS = [(f"global:{name}", t) for name, t in ir.SURFACE_GLOBALS.items()]
MAT = "/World/Looks/M"
SURF = f"{MAT}/Surface"


def to_dynamic(program: Program) -> Program:
    """A stand-in for the specializing compiler's split: every Global becomes
    CacheRead("global:<name>"), every primvar its fallback; Params stay."""
    memo: dict[int, ir.Expr] = {}

    def expr(e):
        done = memo.get(e.id)
        if done is not None:
            return done
        if isinstance(e, Global):
            out = CacheRead(f"global:{e.name}", e.type)
        elif isinstance(e, PrimvarRead):
            out = expr(e.fallback)
        elif isinstance(e, Call):
            out = Call(e.op, tuple(expr(a) for a in e.args), e.type)
        else:
            out = e
        memo[e.id] = out
        return out

    def stmt(s):
        if isinstance(s, Assign):
            return Assign(s.var, expr(s.value))
        if isinstance(s, SetOutput):
            return SetOutput(s.name, expr(s.value))
        if isinstance(s, If):
            return If(expr(s.cond), block(s.then), block(s.orelse))
        if isinstance(s, For):
            return For(s.var, s.start, s.stop, block(s.body))
        if isinstance(s, While):
            return While(expr(s.cond), block(s.body), s.max_iterations)
        if isinstance(s, Illuminance):
            return Illuminance(block(s.body))
        return s

    def block(b):
        return tuple(stmt(s) for s in b)

    return Program(f"{program.name}:dynamic", "dynamic", block(program.body),
                   dict(program.outputs), dict(program.params), program.source)


def preview_surface(**inputs) -> Program:
    node = ShaderNode(SURF, "UsdPreviewSurface",
                      {k: ShaderInput(k, "", value=v) for k, v in inputs.items()})
    material = Material(MAT, 1, {SURF: node}, Connection(SURF, "surface"))
    return to_dynamic(lower_material(material).surface)


# Well conditioned (alpha >= 0.09 on both lobes): see the module docstring.
SURFACE = preview_surface(diffuseColor=(0.5, 0.3, 0.2), roughness=0.4, metallic=0.2,
                          clearcoat=0.3, clearcoatRoughness=0.3, emissiveColor=(0.01, 0.02, 0.0))


def shading_points(n, seed=5, prim_ids=(0,)):
    """Points on z = 0 seen from above, unit normals tilted up to ~60 degrees,
    I the unit direction from the eye."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32)
    P[:, 2] = 0.0
    N = rng.normal(0.0, 1.0, (n, 3))
    N[:, 2] = np.abs(N[:, 2]) + 1.0
    N = (N / np.linalg.norm(N, axis=1, keepdims=True)).astype(np.float32)
    I = P - np.array([0.3, -0.5, 4.0])
    I = (I / np.linalg.norm(I, axis=1, keepdims=True)).astype(np.float32)
    return {"P": P, "N": N, "Ng": N.copy(), "I": I, "time": np.zeros(n, np.float32),
            "seed": rng.integers(0, 2 ** 32, n, dtype=np.int64),
            "prim_id": rng.choice(np.asarray(prim_ids), n).astype(np.int64)}


def make_light(kind, params, transform=None, shaping=False, pole="Y"):
    return Light(path=f"/Lights/{kind}", light_id=1, type=kind,
                 transform=np.eye(4) if transform is None else transform,
                 params=dict(params), param_paths={}, has_shaping=shaping,
                 has_shadow_api=False, light_link=np.ones(3, bool),
                 shadow_link=np.ones(3, bool), dome_pole_axis=pole)


def xform(translate=(0.0, 0.0, 0.0), scale=1.0, rotate_x=0.0):
    """Row-vector light-to-world matrix (p_world = p_local @ M)."""
    c, s = math.cos(math.radians(rotate_x)), math.sin(math.radians(rotate_x))
    m = np.eye(4)
    m[:3, :3] = np.array([[1, 0, 0], [0, c, s], [0, -s, c]]) * scale
    m[3, :3] = translate
    return m


def write_exr(path, image):
    import OpenEXR

    image = np.asarray(image, np.float32)
    channels = {c: np.ascontiguousarray(image[..., i]) for i, c in enumerate("RGB")}
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION,
                       "type": OpenEXR.scanlineimage}, channels) as f:
        f.write(str(path))
    return str(path)


def write_ies(path):
    """A bilateral type C profile (horizontal 0..180) with uneven angles."""
    vert = [0.0, 15.0, 30.0, 60.0, 90.0, 120.0, 180.0]
    horiz = [0.0, 45.0, 90.0, 135.0, 180.0]
    cd = np.random.default_rng(3).uniform(10.0, 100.0, (len(horiz), len(vert)))
    lines = ["IESNA:LM-63-2002", "TILT=NONE",
             f"1 -1 1 {len(vert)} {len(horiz)} 1 2 0.1 0.1 0.0", "1.0 1.0 100",
             " ".join(map(str, vert)), " ".join(map(str, horiz))]
    lines += [" ".join(f"{v:.3f}" for v in row) for row in cd]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("glsl_backend")
    rng = np.random.default_rng(7)
    env = rng.uniform(0.05, 1.0, (16, 32, 3))
    env[3:6, 7:11] = (40.0, 30.0, 20.0)  # a bright patch for importance sampling
    return SimpleNamespace(env=write_exr(root / "env.exr", env),
                           texture=write_exr(root / "rect.exr", rng.uniform(0, 1, (8, 12, 3))),
                           ies=write_ies(root / "profile.ies"), missing=str(root / "missing"))


ABOVE = xform((0.2, 0.1, 2.0))
TILTED = xform((0.3, -0.2, 1.5), 1.5, 20.0)
LIGHT_CASES = {
    "sphere": ("sphere", {"intensity": 5.0, "radius": 0.5}, ABOVE, False, "Y"),
    "sphere-point-temperature-exposure": (
        "sphere", {"intensity": 3.0, "treatAsPoint": True, "enableColorTemperature": True,
                   "colorTemperature": 3200.0, "exposure": 1.5}, ABOVE, False, "Y"),
    "sphere-spot-cone-focus": (
        "sphere", {"intensity": 8.0, "radius": 0.2, "shaping:cone:angle": 30.0,
                   "shaping:cone:softness": 0.4, "shaping:focus": 2.0,
                   "shaping:focusTint": (0.2, 0.3, 0.9)}, TILTED, True, "Y"),
    "rect": ("rect", {"intensity": 4.0, "width": 1.5, "height": 0.7}, TILTED, False, "Y"),
    "rect-textured-normalized": (
        "rect", {"intensity": 4.0, "width": 1.5, "height": 0.7, "texture:file": "@texture",
                 "normalize": True}, TILTED, False, "Y"),
    "disk-ies": ("disk", {"intensity": 8.0, "radius": 0.3, "shaping:ies:file": "@ies",
                          "shaping:ies:angleScale": 0.3, "shaping:ies:normalize": True},
                 TILTED, True, "Y"),
    "disk-ies-peak": ("disk", {"intensity": 8.0, "radius": 0.3, "shaping:ies:file": "@ies"},
                      ABOVE, True, "Y"),
    "cylinder": ("cylinder", {"intensity": 3.0, "length": 2.0, "radius": 0.2}, TILTED, False, "Y"),
    "cylinder-line": ("cylinder", {"intensity": 3.0, "treatAsLine": True, "length": 2.0,
                                   "radius": 0.1}, TILTED, False, "Y"),
    "distant-normalized": ("distant", {"intensity": 2.0, "angle": 10.0, "normalize": True,
                                       "color": (1.0, 0.7, 0.4)}, TILTED, False, "Y"),
    "distant-angle-0": ("distant", {"intensity": 2.0, "angle": 0.0}, TILTED, False, "Y"),
    "dome": ("dome", {"intensity": 0.7}, np.eye(4), False, "Y"),
    "dome-textured": ("dome", {"texture:file": "@env"}, TILTED, False, "Y"),
    "dome-textured-pole-z": ("dome", {"texture:file": "@env"}, np.eye(4), False, "Z"),
    # Files that do not load: the interpreter's fallbacks (a unit dome sampled
    # uniformly, no IES shaping, an untextured rect) are compile-time choices.
    "dome-missing-texture": ("dome", {"texture:file": "@missing"}, np.eye(4), False, "Y"),
    "disk-missing-ies": ("disk", {"intensity": 8.0, "shaping:ies:file": "@missing"}, ABOVE,
                         True, "Y"),
    "rect-missing-texture": ("rect", {"intensity": 4.0, "texture:file": "@missing"}, TILTED,
                             False, "Y"),
}


@pytest.fixture(scope="module")
def scene():
    """Shading points as channels, and the light-independent term both ways."""
    n = 2048
    g = shading_points(n)
    channels = {f"global:{k}": v for k, v in g.items()}
    return SimpleNamespace(n=n, globals=g, channels=channels,
                           layout=ChannelLayout.build(GLOBALS), services=ShadingServices())


@pytest.fixture(scope="module")
def unlit(gpu, scene):
    got = run_gpu(gpu, SURFACE, scene.layout, scene.channels, scene.n, services=scene.services)
    want = run_numpy(SURFACE, scene.channels, scene.n, globals_=scene.globals,
                     services=scene.services)
    return got, want


def test_the_light_independent_term_has_no_light_code(gpu, scene, unlit):
    shader = generate_shader(SURFACE, None, scene.layout, services=scene.services)
    assert "ls_light" not in shader.source and "u_light_link" not in shader.samplers
    got, want = unlit
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got, [[0.01, 0.02, 0.0]] * scene.n, rtol=1e-6)


def _lower(case, files, samples=4):
    kind, params, transform, shaping, pole = LIGHT_CASES[case]
    params = {k: getattr(files, v[1:]) if isinstance(v, str) and v.startswith("@") else v
              for k, v in params.items()}
    return lower_light(make_light(kind, params, transform, shaping, pole), samples)


def _assert_shading_close(got, want, what):
    scale = np.abs(want).max()
    assert scale > 0, f"{what}: nothing lit"
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4 * scale, err_msg=what)


@pytest.mark.parametrize("case", list(LIGHT_CASES))
def test_one_light_matches_the_interpreter(gpu, scene, unlit, files, case):
    """GLSL(light) == numpy(only that light) - numpy(no light): a light's shader
    is its contribution alone."""
    lp = _lower(case, files)
    got = run_gpu(gpu, SURFACE, scene.layout, scene.channels, scene.n, light=lp,
                  services=scene.services, light_index=2)
    want = run_numpy(SURFACE, scene.channels, scene.n, globals_=scene.globals,
                     services=scene.services,
                     lights=[LightInstance(lp.program, lp.bindings, lp.samples, 2)])
    _assert_shading_close(got, want - unlit[1], case)


def test_the_unlit_term_plus_each_light_is_the_surface_under_all_lights(gpu, scene, unlit,
                                                                       files):
    """The preview sums one unlit pass and one pass per light, so a light's
    shader must not repeat the unlit term (here a 0.01/0.02 ambient)."""
    lights = [_lower(case, files) for case in ("disk-ies", "dome")]
    got = unlit[0] + sum(run_gpu(gpu, SURFACE, scene.layout, scene.channels, scene.n,
                                 light=lp, services=scene.services, light_index=i)
                         for i, lp in enumerate(lights))
    want = run_numpy(SURFACE, scene.channels, scene.n, globals_=scene.globals,
                     services=scene.services,
                     lights=[LightInstance(lp.program, lp.bindings, lp.samples, i)
                             for i, lp in enumerate(lights)])
    _assert_shading_close(got, want, "unlit + disk + dome")


@pytest.mark.parametrize("case", ["sphere-point-temperature-exposure", "disk-ies",
                                  "cylinder", "dome-textured-pole-z"])
def test_uniform_expressions_folded_on_the_host_or_computed_in_glsl_agree(gpu, scene, unlit,
                                                                          files, case):
    """Folding moves light-frame and radiance maths (parameters only) to the
    host; without it the same maths runs per sample in GLSL."""
    lp = _lower(case, files)
    want = run_numpy(SURFACE, scene.channels, scene.n, globals_=scene.globals,
                     services=scene.services,
                     lights=[LightInstance(lp.program, lp.bindings, lp.samples, 0)]) - unlit[1]
    for fold in (True, False):
        got = run_gpu(gpu, SURFACE, scene.layout, scene.channels, scene.n, light=lp,
                      services=scene.services, fold_uniforms=fold)
        _assert_shading_close(got, want, f"{case} fold={fold}")
    folded = generate_shader(SURFACE, lp, scene.layout, services=scene.services)
    plain = generate_shader(SURFACE, lp, scene.layout, services=scene.services,
                            fold_uniforms=False)
    assert folded.stats.folded_ops > 10 and plain.stats.folded_ops == 0
    assert folded.stats.ir_ops < plain.stats.ir_ops
    assert all(f.role == "light" for f in folded.folded if "u_light_fold" in f.glsl_name)


def test_constant_expressions_become_literals_and_parameter_ones_uniforms(gpu):
    k = Param("k", FLOAT, 2.0)
    x = CacheRead("x", F)
    constant = call("sqrt", ir.as_expr(2.0)) * 3.0
    program = dynamic_program([SetOutput("Ci", color(x * constant + call("exp2", k) * 0.5))],
                              [k])
    layout = ChannelLayout.build([("x", F)])
    shader = generate_shader(program, None, layout)
    assert [f.glsl_name for f in shader.folded] == ["u_fold0"]
    assert "sqrt" not in shader.source and "exp2" not in shader.source
    values = {"x": np.linspace(-2.0, 2.0, 64, dtype=np.float32)}
    for p in ({}, {"k": -1.5}):
        got = run_gpu(gpu, program, layout, values, 64, params=p)
        np.testing.assert_array_equal(got, run_numpy(program, values, 64, params=p))


def test_resources_are_emitted_only_where_used(scene, files):
    def shader(case):
        return generate_shader(SURFACE, _lower(case, files), scene.layout,
                               services=scene.services)

    sphere, ies, dome, rect = (shader(c) for c in ("sphere", "disk-ies", "dome-textured",
                                                   "rect-textured-normalized"))
    assert not any(n in sphere.source for n in ("ls_ies", "ls_env", "ls_ltex"))
    assert {s.kind for s in ies.samplers.values()} >= {"ies"} and "ls_env" not in ies.source
    assert {s.kind for s in dome.samplers.values()} >= {"env_radiance", "env_marginal",
                                                         "env_conditional", "env_pdf"}
    assert "ls_ies" not in dome.source
    assert [s.kind for s in rect.samplers.values()].count("light_texture") == 1
    assert rect.constants["light:texture_file"] == files.texture
    assert sphere.stats.source_bytes == len(sphere.source.encode())
    assert sphere.stats.ir_ops > 100 and sphere.light_samples == 4
    assert "u_light_intensity" == sphere.light_uniforms["intensity"].glsl_name


@pytest.mark.parametrize("unroll_limit", [0, 16])
def test_light_samples_rolled_or_unrolled_agree(gpu, scene, unlit, files, unroll_limit):
    lp = _lower("disk-ies-peak", files, samples=6)
    got = run_gpu(gpu, SURFACE, scene.layout, scene.channels, scene.n, light=lp,
                  services=scene.services, unroll_limit=unroll_limit)
    want = run_numpy(SURFACE, scene.channels, scene.n, globals_=scene.globals,
                     services=scene.services,
                     lights=[LightInstance(lp.program, lp.bindings, lp.samples, 0)])
    _assert_shading_close(got, want - unlit[1], f"unroll {unroll_limit}")


def test_material_and_light_parameters_are_uniforms(gpu, scene, files):
    """Edited values reach the shader without regenerating it."""
    lp = _lower("sphere", files)
    shader = generate_shader(SURFACE, lp, scene.layout, services=scene.services)
    roughness = next(n for n in shader.uniforms if n.endswith("roughness"))
    assert shader.uniforms[roughness].path.endswith(".inputs:roughness")
    compiled = gpu.compile(shader)
    floats, ints = scene.layout.pack(scene.channels, scene.n)
    edits = {roughness: 0.7}
    light_edits = dict(lp.bindings, intensity=2.5, color=(0.2, 0.9, 0.4))
    got = gpu.shade(compiled, floats, ints, scene.n, edits, light_edits)
    compiled.release()
    want = run_program(SURFACE, ShadingPoints(scene.n, scene.globals, scene.services,
                                              channels=scene.channels), bindings=edits,
                       lights=[LightInstance(lp.program, light_edits, lp.samples, 0)],
                       light_groups=True)
    _assert_shading_close(got, want[0]["Ci"] - want["none"]["Ci"], "edited parameters")


def test_light_linking_lights_only_linked_prims(gpu, files):
    n = 1024
    g = shading_points(n, seed=9, prim_ids=(0, 1, 2))
    channels = {f"global:{k}": v for k, v in g.items()}
    layout = ChannelLayout.build(GLOBALS)
    link = np.array([True, False, True])
    services = ShadingServices(light_links={5: link})
    lp = _lower("sphere", files)
    got = run_gpu(gpu, SURFACE, layout, channels, n, light=lp, light_link=link, light_index=5)
    unlit = run_numpy(SURFACE, channels, n, globals_=g, services=services)
    want = run_numpy(SURFACE, channels, n, globals_=g, services=services,
                     lights=[LightInstance(lp.program, lp.bindings, lp.samples, 5)])
    dark = g["prim_id"] == 1
    np.testing.assert_array_equal(got[dark], 0.0)  # an unlinked prim: no contribution
    assert np.all(got[~dark].sum(axis=1) > 0.0)
    _assert_shading_close(got, want - unlit, "light linking")


def _sample_light(samples=4):
    """A light whose sample k comes from direction (0.2 k, 0, 1) with Cl = k + 1."""
    b = ProgramBuilder("test:samples", "light")
    k = call("to_float", b.global_("light_sample"))
    b.output("L", call("normalize", vector(k * 0.2, 0.0, 1.0)))
    b.output("Cl", color(k + 1.0))
    b.output("light_diffuse", ir.as_expr(1.0))
    b.output("light_specular", ir.as_expr(0.5))
    return SimpleNamespace(program=b.build(), bindings={}, samples=samples, path="/test",
                           type="test")


@pytest.mark.parametrize("unroll_limit", [0, 8])
def test_break_and_continue_in_the_light_loop(gpu, unroll_limit):
    acc = Variable("acc", C)
    body = [Illuminance((If(call("gt", LightValue("L", V)[0], X * 0.1), (Break(),)),
                         If(call("lt", Y, 0.0) & call("gt", LightValue("Cl", C)[0], 2.5),
                            (Continue(),)),
                         Assign(acc, acc.ref() + LightValue("Cl", C)
                                * LightValue("light_specular", F)))),
            SetOutput("Ci", acc.ref())]
    program = dynamic_program(body)
    values = _flow_values(512)
    values.update({"global:prim_id": np.zeros(512, np.int64)})
    layout = ChannelLayout.build([("x", F), ("y", F), ("n", I), ("global:prim_id", I)])
    light = _sample_light()
    got = run_gpu(gpu, program, layout, values, 512, light=light, unroll_limit=unroll_limit)
    want = run_numpy(program, values, 512,
                     lights=[LightInstance(light.program, {}, light.samples, 0)],
                     globals_={"prim_id": values["global:prim_id"]})
    np.testing.assert_array_equal(got, want)
    assert len(np.unique(want[:, 0])) > 3


# ---------------------------------------------------------------------------
# the whole chain: specialize, static program in numpy, dynamic program in GLSL


def _textured_material(texture: str) -> Material:
    surf, tex, reader = f"{MAT}/Surface", f"{MAT}/Texture", f"{MAT}/ST"

    def inp(node, name, value=None, connection=None):
        return ShaderInput(name, "", value=value, connection=connection,
                           param_path=f"{node}.inputs:{name}")

    nodes = {
        reader: ShaderNode(reader, "UsdPrimvarReader_float2", {"varname": inp(reader, "varname",
                                                                              "st")}),
        tex: ShaderNode(tex, "UsdUVTexture", {
            "file": inp(tex, "file", texture), "st": inp(tex, "st", connection=Connection(
                reader, "result")), "wrapS": inp(tex, "wrapS", "repeat"),
            "wrapT": inp(tex, "wrapT", "repeat")}),
        surf: ShaderNode(surf, "UsdPreviewSurface", {
            "diffuseColor": inp(surf, "diffuseColor", connection=Connection(tex, "rgb")),
            "roughness": inp(surf, "roughness", 0.5), "metallic": inp(surf, "metallic", 0.3),
            "clearcoat": inp(surf, "clearcoat", 0.4), "clearcoatRoughness":
                inp(surf, "clearcoatRoughness", 0.3), "opacity": inp(surf, "opacity", 0.8),
            "emissiveColor": inp(surf, "emissiveColor", (0.02, 0.01, 0.0))}),
    }
    return Material(MAT, 1, nodes, Connection(surf, "surface"))


@pytest.mark.parametrize("compressed", [False, True], ids=["raw", "compressed"])
def test_static_numpy_plus_dynamic_glsl_equals_the_full_program(gpu, files, compressed):
    """docs/architecture.md section 5, step 2, for a textured UsdPreviewSurface with
    editable roughness and metallic, edited after the bake."""
    from lightspeed.specialize.cache_compression import compress
    from lightspeed.specialize.specializer import specialize

    program = lower_material(_textured_material(files.texture)).surface
    n = 1024
    g = shading_points(n, seed=13)
    rng = np.random.default_rng(13)
    services = ShadingServices()
    points = ShadingPoints(n, g, services, LiteralPrimvars(st=rng.uniform(0.0, 2.0, (n, 2))))
    sp = specialize(program, ["*.inputs:roughness", "*.inputs:metallic"])
    static = run_program(sp.static, points)
    if compressed:
        sp, _ = compress(sp, static)
    edits = {sp.dynamic.params[name].name: value for name, value in
             zip(sorted(sp.dynamic.params), [0.35, 0.6])}
    lp = _lower("rect", files)
    instance = LightInstance(lp.program, lp.bindings, lp.samples, 1)
    full = run_program(program, points, bindings=edits, lights=[instance], light_groups=True)
    values = {name: static[name] for name in sp.layout.channels}
    lit = run_gpu(gpu, sp.dynamic, sp.layout, values, n, light=lp, params=edits,
                  services=services, light_index=1)
    unlit = run_gpu(gpu, sp.dynamic, sp.layout, values, n, params=edits, services=services)
    np.testing.assert_allclose(unlit, full["none"]["Ci"], rtol=1e-6, atol=1e-7)
    _assert_shading_close(lit, full[1]["Ci"] - full["none"]["Ci"], "specialized")


# ---------------------------------------------------------------------------
# compressed channels


def test_literal_and_alias_channels_read_correctly(gpu):
    n = 256
    rng = np.random.default_rng(2)
    full = ChannelLayout.build([("a", C), ("b", F), ("k", I), ("copy", C), ("flag", B),
                                ("m", MATRIX), ("same", I)])
    layout = full.with_compression({"b": 0.25, "k": 3, "m": np.arange(16.0) + 1.0},
                                   {"copy": "a", "same": "k"})
    a = rng.normal(size=(n, 3)).astype(np.float32)
    values = {"a": a, "b": np.full(n, 0.25, np.float32), "k": np.full(n, 3, np.int64),
              "copy": a, "flag": rng.random(n) < 0.5,
              "m": np.tile(np.arange(16.0, dtype=np.float32) + 1.0, (n, 1)),
              "same": np.full(n, 3, np.int64)}
    m = CacheRead("m", MATRIX)
    result = (CacheRead("a", C) * CacheRead("b", F) + CacheRead("copy", C)
              + call("to_float", CacheRead("k", I) + CacheRead("same", I))
              + call("select", CacheRead("flag", B), 1.0, 0.0)
              + call("to_color", call("transform_point", m, call("make_point", 1.0, 2.0, 3.0))))
    program = dynamic_program([SetOutput("Ci", result)])
    shader = generate_shader(program, None, layout)
    assert "const float" in shader.source and "literal b" in shader.source
    assert layout.float_slots == 3 and layout.int_slots == 1
    got = run_gpu(gpu, program, layout, values, n)
    np.testing.assert_allclose(got, run_numpy(program, values, n), rtol=1e-6, atol=1e-6)


def test_channels_straddling_texels(gpu):
    # Slots 3..5 of a colour span textures 0 and 1.
    layout = ChannelLayout.build([("s", FLOAT3), ("c", C), ("w", F), ("q", FLOAT4)])
    rng = np.random.default_rng(4)
    n = 5000  # more than one 4096-texel row
    values = {"s": rng.normal(size=(n, 3)).astype(np.float32),
              "c": rng.normal(size=(n, 3)).astype(np.float32),
              "w": rng.normal(size=n).astype(np.float32),
              "q": rng.normal(size=(n, 4)).astype(np.float32)}
    program = dynamic_program([SetOutput("Ci", CacheRead("c", C) + CacheRead("w", F)
                                         * call("to_color", call("xyz", CacheRead("q", FLOAT4))))])
    got = run_gpu(gpu, program, layout, values, n)
    np.testing.assert_array_equal(got, run_numpy(program, values, n))


# ---------------------------------------------------------------------------
# contracts and compile errors


def test_dynamic_programs_may_not_read_globals_primvars_or_textures():
    layout = ChannelLayout.build([])
    bad = [Global("P", POINT), PrimvarRead("st", FLOAT2, ir.as_expr((0.0, 0.0))),
           call("texture", "a.png", ir.as_expr((0.5, 0.5)), "clamp", "clamp", "auto",
                ir.as_expr((0.0, 0.0, 0.0, 1.0)))]
    for expr in bad:
        value = expr if expr.type.width == 3 else call("make_color", expr[0], 0.0, 0.0)
        with pytest.raises(GlslCodegenError):
            generate_shader(dynamic_program([SetOutput("Ci", value)]), None, layout)


def test_a_light_for_a_program_without_light_loop_adds_no_code(gpu, files):
    program = dynamic_program([SetOutput("Ci", CacheRead("e", C))])
    layout = ChannelLayout.build([("e", C)])  # no global:* channels: nothing lights it
    shader = generate_shader(program, _lower("sphere", files), layout)
    assert "ls_light" not in shader.source and shader.light_samples == 0
    values = {"e": np.random.default_rng(0).normal(size=(16, 3)).astype(np.float32)}
    np.testing.assert_array_equal(run_gpu(gpu, program, layout, values, 16), values["e"])


def test_missing_channel_is_a_clear_error():
    with pytest.raises(GlslCodegenError, match="not in the channel layout"):
        generate_shader(dynamic_program([SetOutput("Ci", CacheRead("nope", C))]), None,
                        ChannelLayout.build([]))


def test_compile_errors_quote_the_failing_source_line(gpu):
    shader = generate_shader(dynamic_program([SetOutput("Ci", color(1.0))]), None,
                             ChannelLayout.build([]))
    broken = GlslShader(**{**shader.__dict__,
                           "source": shader.source.replace("ls_color = vec4(",
                                                           "ls_color = vec4(undefined_x + ")})
    with pytest.raises(GlslCompileError) as info:
        gpu.compile(broken)
    assert "undefined_x" in str(info.value) and "line" in str(info.value)


def test_compile_and_draw_are_timed(gpu):
    shader = generate_shader(dynamic_program([SetOutput("Ci", color(CacheRead("x", F)))]), None,
                             ChannelLayout.build([("x", F)]))
    compiled = gpu.compile(shader)
    assert compiled.compile_seconds >= compiled.link_seconds > 0.0
    out = gpu.shade(compiled, np.ones((10, 1), np.float32), np.zeros((10, 0), np.uint32), 10)
    np.testing.assert_array_equal(out, 1.0)
    assert set(gpu.last_timings) >= {"draw", "upload", "readback"}
    empty = gpu.shade(compiled, np.zeros((0, 1), np.float32), np.zeros((0, 0), np.uint32), 0)
    assert empty.shape == (0, 3)
    compiled.release()
