"""MaterialX's noises as IR built-ins, and the pattern nodes built on them
(specialize/builtins.py ``mx_*``, glsl_library.py, materialx_pattern_nodes.py;
docs/architecture.md section 3.2).

Three sides are compared:

* the numpy built-ins against properties checked by hand (Perlin noise is 0
  on the lattice, cell noise is constant per cell and in [0, 1], Worley
  distances are sorted and vanish at an unjittered feature point) and
  against a scalar Python lookup3;
* the numpy built-ins against our GLSL on llvmpipe: bit-identical (the hash
  is integer code, the float steps keep one order, marked ``precise``);
* the numpy built-ins against MaterialX's own ``lib/mx_noise.glsl`` compiled
  as it ships: Perlin and cell noise bit-identical; Worley distances within
  a few ulp, because the driver re-associates MaterialX's unmarked
  ``(rand - 0.5) * jitter + 0.5 + cell`` once it unrolls the inner loop.

The node tests lower each node through the registry with channels standing
in for the geometry, then run the program both ways.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightspeed.specialize import ir
from lightspeed.specialize.builtins import BUILTINS
from lightspeed.specialize.channel_layout import ChannelLayout
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.glsl_codegen import SUPPORTED_BUILTINS, generate_shader
from lightspeed.specialize.gpu_evaluator import GpuEvaluator
from lightspeed.specialize.interpreter import run_program
from lightspeed.specialize.ir import (BOOL, COLOR, FLOAT, FLOAT2, FLOAT3, FLOAT4, INT, STRING,
                                      VECTOR, CacheRead, Const, Param, Program, SetOutput,
                                      call)
from lightspeed.specialize.ir_builder import ProgramBuilder
from lightspeed.specialize.materialx_library import node_definition, all_node_definitions
from lightspeed.specialize.materialx_nodes import (NodeCall, implementation_for,
                                                   unsupported_reason)
from lightspeed.specialize import materialx_pattern_nodes as pattern
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

N = 4096


def mx_noise_source() -> str:
    import MaterialX

    lib = Path(MaterialX.__file__).parent / "libraries/stdlib/genglsl/lib/mx_noise.glsl"
    return lib.read_text()


@pytest.fixture(scope="module")
def gpu():
    evaluator = GpuEvaluator()
    yield evaluator
    evaluator.release()


def numpy_builtin(op, *values_and_types):
    values = [v for v, _ in values_and_types]
    types = [t for _, t in values_and_types]
    with np.errstate(all="ignore"):
        return BUILTINS[op].bind(types)(values)


def positions(width, seed=0, n=N, spread=20.0):
    """Random positions plus the cases noise cares about: lattice points,
    negative cells, tiny values and large coordinates."""
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, spread, (n, width)).astype(np.float32)
    k = max(1, n // 64)
    p[:k] = np.round(p[:k])
    p[k:2 * k] *= 1e-4
    p[2 * k:3 * k] = rng.uniform(-3e5, 3e5, (len(p[2 * k:3 * k]), width))
    p[3 * k:4 * k] = -0.0
    return p if width > 1 else p[:, 0]


# ---------------------------------------------------------------------------
# a scalar lookup3, written from Jenkins' description, as the reference

def _rot(x, k):
    return ((x << k) | (x >> (32 - k))) & 0xFFFFFFFF


def lookup3_reference(*words):
    """mx_hash_int: lookup3's final() (after mix() for four words)."""
    a = b = c = (0xDEADBEEF + (len(words) << 2) + 13) & 0xFFFFFFFF
    m = 0xFFFFFFFF
    a, b = (a + words[0]) & m, (b + (words[1] if len(words) > 1 else 0)) & m
    c = (c + (words[2] if len(words) > 2 else 0)) & m
    if len(words) == 4:
        for s1, s2, s3 in ((4, 6, 8), (16, 19, 4)):
            a = ((a - c) & m) ^ _rot(c, s1); c = (c + b) & m       # noqa: E702
            b = ((b - a) & m) ^ _rot(a, s2); a = (a + c) & m       # noqa: E702
            c = ((c - b) & m) ^ _rot(b, s3); b = (b + a) & m       # noqa: E702
        a = (a + words[3]) & m
    for x, y, z, k in (("c", "b", None, 14), ("a", "c", None, 11), ("b", "a", None, 25),
                       ("c", "b", None, 16), ("a", "c", None, 4), ("b", "a", None, 14),
                       ("c", "b", None, 24)):
        env = {"a": a, "b": b, "c": c}
        env[x] = ((env[x] ^ env[y]) - _rot(env[y], k)) & m
        a, b, c = env["a"], env["b"], env["c"]
    return c


def test_cell_noise_is_lookup3_of_the_cell_over_two_to_the_32():
    cells = [(0,), (1,), (-1,), (7, -3), (2, 5, -9), (1, -2, 3, 40), (-2147483648,)]
    for cell in cells:
        p = np.array(cell, np.float32) + np.float32(0.25)
        t = ir.vector_of_width(len(cell))
        got = numpy_builtin("mx_cell_noise", (p if len(cell) > 1 else p[0], t))
        bits = lookup3_reference(*[c & 0xFFFFFFFF for c in cell])
        assert got == np.float32(np.float32(bits) / np.float32(2.0 ** 32)), cell


# ---------------------------------------------------------------------------
# properties of the numpy built-ins

@pytest.mark.parametrize("op", ["mx_perlin_noise", "mx_perlin_noise3"])
@pytest.mark.parametrize("width", [2, 3])
def test_perlin_noise_is_zero_on_the_lattice_and_continuous(op, width):
    t = ir.vector_of_width(width)
    rng = np.random.default_rng(width)
    lattice = rng.integers(-1000, 1000, (500, width)).astype(np.float32)
    assert np.all(numpy_builtin(op, (lattice, t)) == 0.0)
    # Across a cell face the two cells' gradients agree: no seam.
    eps = np.float32(1e-3)
    face = lattice + rng.uniform(0, 1, (500, width)).astype(np.float32)
    face[:, 0] = lattice[:, 0]
    below, above = face.copy(), face.copy()
    below[:, 0] -= eps
    above[:, 0] += eps
    jump = np.abs(numpy_builtin(op, (above, t)) - numpy_builtin(op, (below, t)))
    assert jump.max() < 0.02
    values = numpy_builtin(op, (positions(width), t))
    assert np.all(np.abs(values) < 1.2) and values.std() > 0.1


@pytest.mark.parametrize("op", ["mx_cell_noise", "mx_cell_noise3"])
@pytest.mark.parametrize("width", [1, 2, 3, 4])
def test_cell_noise_is_constant_per_cell_and_in_the_unit_interval(op, width):
    t = ir.vector_of_width(width)
    rng = np.random.default_rng(10 + width)
    cells = rng.integers(-500, 500, (300, width)).astype(np.float32)
    inside = cells + rng.uniform(0.0, 0.999, (4, 300, width)).astype(np.float32)
    squeeze = (lambda a: a[..., 0]) if width == 1 else (lambda a: a)
    values = [numpy_builtin(op, (squeeze(x), t)) for x in [cells, *inside]]
    for v in values[1:]:
        np.testing.assert_array_equal(v, values[0])
    everywhere = numpy_builtin(op, (positions(width, seed=width), t))
    assert np.all((everywhere >= 0.0) & (everywhere <= 1.0))
    many_cells = rng.uniform(-1e5, 1e5, (N, width)).astype(np.float32)
    spread = numpy_builtin(op, (squeeze(many_cells), t))
    assert abs(float(np.mean(spread)) - 0.5) < 0.02  # uniform over cells


@pytest.mark.parametrize("width", [2, 3])
def test_worley_distances_are_sorted_and_vanish_at_a_centred_feature_point(width):
    t = ir.vector_of_width(width)
    p = positions(width, seed=20 + width)
    f = numpy_builtin("mx_worley_noise3", (p, t), (np.float32(1.0), FLOAT),
                      (np.int64(0), INT), (np.int64(0), INT))
    assert np.all(f[:, 0] <= f[:, 1]) and np.all(f[:, 1] <= f[:, 2]) and np.all(f >= 0)
    np.testing.assert_array_equal(
        numpy_builtin("mx_worley_noise", (p, t), (np.float32(1.0), FLOAT), (np.int64(0), INT),
                      (np.int64(0), INT)), f[:, 0])
    np.testing.assert_array_equal(
        numpy_builtin("mx_worley_noise2", (p, t), (np.float32(1.0), FLOAT), (np.int64(0), INT),
                      (np.int64(0), INT)), f[:, :2])
    # Jitter 0 puts every feature point at its cell's centre.
    centres = np.floor(p[:500]) + np.float32(0.5)
    zero = numpy_builtin("mx_worley_noise", (centres, t), (np.float32(0.0), FLOAT),
                         (np.int64(0), INT), (np.int64(0), INT))
    np.testing.assert_array_equal(zero, 0.0)
    # The metrics order as norms do: Chebyshev <= Euclidean <= Manhattan.
    by_metric = [numpy_builtin("mx_worley_noise", (p, t), (np.float32(0.7), FLOAT),
                               (np.int64(0), INT), (np.int64(m), INT)) for m in range(4)]
    np.testing.assert_allclose(by_metric[1], by_metric[0] ** 2, rtol=2e-6, atol=1e-12)
    assert np.all(by_metric[3] <= by_metric[0] * (1 + 1e-6))
    assert np.all(by_metric[0] <= by_metric[2] * (1 + 1e-6))
    # Style 1 is the cell noise at the nearest feature point: in [0, 1].
    solid = numpy_builtin("mx_worley_noise", (p, t), (np.float32(1.0), FLOAT),
                          (np.int64(1), INT), (np.int64(0), INT))
    assert np.all((solid >= 0) & (solid <= 1)) and len(np.unique(solid)) > 100


def test_noise_is_deterministic_and_uniform_inputs_broadcast():
    p = positions(3, seed=5, n=64)
    for op in ("mx_perlin_noise", "mx_perlin_noise3", "mx_cell_noise", "mx_cell_noise3"):
        once = numpy_builtin(op, (p, FLOAT3))
        np.testing.assert_array_equal(once, numpy_builtin(op, (p.copy(), FLOAT3)))
        for i in (0, 17, 40):  # one uniform point (no point axis) = that lane
            np.testing.assert_array_equal(numpy_builtin(op, (p[i], FLOAT3)), once[i])
    jitter = np.linspace(0.0, 1.5, len(p)).astype(np.float32)
    style = np.arange(len(p)) % 2
    per_lane = numpy_builtin("mx_worley_noise3", (p, FLOAT3), (jitter, FLOAT), (style, INT),
                             (np.int64(0), INT))
    for i in (3, 4, 63):
        np.testing.assert_array_equal(
            numpy_builtin("mx_worley_noise3", (p[i], FLOAT3), (jitter[i], FLOAT),
                          (style[i], INT), (np.int64(0), INT)), per_lane[i])


def test_noise_builtins_have_types_derivatives_and_glsl():
    for op in ("mx_perlin_noise", "mx_perlin_noise3", "mx_cell_noise", "mx_cell_noise3",
               "mx_worley_noise", "mx_worley_noise2", "mx_worley_noise3"):
        assert op in SUPPORTED_BUILTINS and not BUILTINS[op].context
    assert call("mx_perlin_noise3", CacheRead("p", FLOAT2)).type == FLOAT3
    assert call("mx_worley_noise2", CacheRead("p", FLOAT3), 1.0, Const(0, INT),
                Const(0, INT)).type == FLOAT2
    with pytest.raises(TypeError):
        call("mx_perlin_noise", CacheRead("p", FLOAT4))
    # Cell noise is piecewise constant: a zero footprint derivative.
    d = BUILTINS["mx_cell_noise3"].derivative([positions(2, n=8)], [np.ones((8, 2))], [FLOAT2])
    np.testing.assert_array_equal(d, np.zeros((8, 3)))


# ---------------------------------------------------------------------------
# numpy == our GLSL

def _run_both(gpu, program: Program, values: dict, types: dict, n: int):
    layout = ChannelLayout.build(list(types.items()))
    compiled = gpu.compile(generate_shader(program, None, layout))
    try:
        floats, ints = layout.pack(values, n)
        got = gpu.shade(compiled, floats, ints, n)
    finally:
        compiled.release()
    points = ShadingPoints(n, {}, ShadingServices(), channels=values)
    want = run_program(program, points)["Ci"]
    return got, want


def _rgb(expr):
    parts = [expr] if expr.type.width == 1 else [expr[i] for i in range(expr.type.width)]
    parts = [call("to_float", x) if x.type.kind != "float" else x for x in parts]
    return call("make_color", *(parts + [ir.as_expr(0.0)] * 3)[:3])


def _dynamic(outputs, params=()):
    return Program("test:mx", "dynamic", (SetOutput("Ci", _rgb(outputs)),), {"Ci": COLOR},
                   {p.name: p for p in params})


NOISE_CASES = [(op, w) for op in ("mx_perlin_noise", "mx_perlin_noise3") for w in (2, 3)] + \
    [(op, w) for op in ("mx_cell_noise", "mx_cell_noise3") for w in (1, 2, 3, 4)]


@pytest.mark.parametrize("op,width", NOISE_CASES, ids=[f"{o}-{w}" for o, w in NOISE_CASES])
def test_glsl_perlin_and_cell_noise_are_bit_identical_to_numpy(gpu, op, width):
    t = ir.vector_of_width(width)
    values = {"p": positions(width, seed=width)}
    got, want = _run_both(gpu, _dynamic(call(op, CacheRead("p", t))), values, {"p": t}, N)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("op", ["mx_worley_noise", "mx_worley_noise2", "mx_worley_noise3"])
@pytest.mark.parametrize("width", [2, 3])
def test_glsl_worley_noise_is_bit_identical_to_numpy(gpu, op, width):
    t = ir.vector_of_width(width)
    rng = np.random.default_rng(width)
    n = 2048
    values = {"p": positions(width, seed=30 + width, n=n),
              "jitter": rng.uniform(0.0, 1.5, n).astype(np.float32),
              "style": rng.integers(0, 2, n), "metric": rng.integers(0, 4, n)}
    types = {"p": t, "jitter": FLOAT, "style": INT, "metric": INT}
    args = [CacheRead(k, types[k]) for k in types]
    got, want = _run_both(gpu, _dynamic(call(op, *args)), values, types, n)
    np.testing.assert_array_equal(got, want)
    # A uniform jitter and constant style/metric (the nodes' case).
    jitter = Param("jitter", FLOAT, 0.8)
    program = _dynamic(call(op, CacheRead("p", t), jitter, Const(0, INT), Const(0, INT)),
                       [jitter])
    got, want = _run_both(gpu, program, {"p": values["p"]}, {"p": t}, n)
    np.testing.assert_array_equal(got, want)


# ---------------------------------------------------------------------------
# numpy == MaterialX's own mx_noise.glsl (as it ships)

_VS = """#version 430 core
void main() { vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0); }"""


def run_materialx_glsl(gpu, expr: str, points: np.ndarray, *, library: str | None = None,
                       per_point: dict[str, np.ndarray] | None = None,
                       image: np.ndarray | None = None, width: int = 256) -> np.ndarray:
    """``expr`` of ``q`` (the point's vec4) in a fragment shader that
    includes MaterialX's GLSL ``library`` (default: the noise library), one
    fragment per point.  ``per_point`` arrays are read as vec4 ``v_<name>``;
    ``image`` (rows top first, RGBA) is ``u_image``, bilinear and periodic,
    uploaded top row first as MaterialX's GL renderer does (its generated
    code flips v: ``mx_transform_uv_vflip``)."""
    import moderngl

    ctx = gpu.ctx
    n = len(points)
    height = -(-n // width)

    def point_texture(values):
        data = np.zeros((width * height, 4), np.float32)
        data[:n, :values.shape[1]] = values
        tex = ctx.texture((width, height), 4, data.tobytes(), dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return tex

    per_point = per_point or {}
    reads = "".join(f"    vec4 v_{k} = texelFetch(u_{k}, ivec2(gl_FragCoord.xy), 0);\n"
                    for k in per_point)
    source = f"""#version 430 core
#define M_PI 3.1415926535897932
#define M_FLOAT_EPS 1e-8
uniform sampler2D u_image;
{mx_noise_source() if library is None else library}
uniform sampler2D u_points;
{"".join(f"uniform sampler2D u_{k};" for k in per_point)}
out vec4 result;
void main() {{
    vec4 q = texelFetch(u_points, ivec2(gl_FragCoord.xy), 0);
{reads}    result = {expr};
}}"""
    program = ctx.program(vertex_shader=_VS, fragment_shader=source)
    textures = [point_texture(points)] + [point_texture(v) for v in per_point.values()]
    if image is not None:
        rows = np.ascontiguousarray(image, np.float32)
        tex = ctx.texture((image.shape[1], image.shape[0]), 4, rows.tobytes(), dtype="f4")
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        textures.append(tex)
    target = ctx.texture((width, height), 4, dtype="f4")
    fbo = ctx.framebuffer([target])
    vao = ctx.vertex_array(program, [])
    try:
        fbo.use()
        names = ["u_points"] + [f"u_{k}" for k in per_point] + (["u_image"] if image is not None
                                                                 else [])
        for unit, (name, tex) in enumerate(zip(names, textures)):
            tex.use(unit)
            if name in program:
                program[name] = unit
        vao.render(moderngl.TRIANGLES, vertices=3)
        return np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(-1, 4)[:n]
    finally:
        for obj in (vao, fbo, target, *textures, program):
            obj.release()


def _ulps(a, b):
    return np.abs(np.asarray(a, np.float32).view(np.int32).astype(np.int64)
                  - np.asarray(b, np.float32).view(np.int32).astype(np.int64))


MX_CASES = [
    ("mx_perlin_noise", 2, "vec4(mx_perlin_noise_float(q.xy))"),
    ("mx_perlin_noise", 3, "vec4(mx_perlin_noise_float(q.xyz))"),
    ("mx_perlin_noise3", 2, "vec4(mx_perlin_noise_vec3(q.xy), 0.0)"),
    ("mx_perlin_noise3", 3, "vec4(mx_perlin_noise_vec3(q.xyz), 0.0)"),
    ("mx_cell_noise", 1, "vec4(mx_cell_noise_float(q.x))"),
    ("mx_cell_noise", 4, "vec4(mx_cell_noise_float(q))"),
    ("mx_cell_noise3", 2, "vec4(mx_cell_noise_vec3(q.xy), 0.0)"),
    ("mx_cell_noise3", 3, "vec4(mx_cell_noise_vec3(q.xyz), 0.0)"),
    ("mx_cell_noise3", 4, "vec4(mx_cell_noise_vec3(q), 0.0)"),
]


@pytest.mark.parametrize("op,width,expr", MX_CASES, ids=[f"{c[0]}-{c[1]}" for c in MX_CASES])
def test_perlin_and_cell_noise_are_materialx_glsl_to_the_bit(gpu, op, width, expr):
    p = positions(width, seed=40 + width)
    points = p if width > 1 else p[:, None]
    got = run_materialx_glsl(gpu, expr, points)
    want = numpy_builtin(op, (p, ir.vector_of_width(width)))
    channels = 1 if want.ndim == 1 else want.shape[1]
    np.testing.assert_array_equal(got[:, :channels], want.reshape(len(p), channels))


@pytest.mark.parametrize("width", [2, 3])
def test_worley_noise_is_materialx_glsl_within_a_few_ulp(gpu, width):
    p = positions(width, seed=50 + width, n=2048)
    swizzle = "q.xy" if width == 2 else "q.xyz"
    for style in (0, 1):
        for metric in (0, 1, 2, 3):
            for fn, op, k in (("mx_worley_noise_float", "mx_worley_noise", 1),
                              ("mx_worley_noise_vec3", "mx_worley_noise3", 3)):
                pad = "vec4({}, 0.0)" if k == 3 else "vec4({})"
                points = np.concatenate([p, np.full((len(p), 4 - width), 0.8, np.float32)], 1)
                got = run_materialx_glsl(
                    gpu, pad.format(f"{fn}({swizzle}, q.w, {style}, {metric})"), points)[:, :k]
                want = numpy_builtin(op, (p, ir.vector_of_width(width)),
                                     (np.float32(0.8), FLOAT), (np.int64(style), INT),
                                     (np.int64(metric), INT)).reshape(len(p), k)
                where = f"{fn} {width}-D style {style} metric {metric}"
                if style == 1:  # the nearest cell's noise: the same cell
                    assert np.mean(got == want) > 0.999, where
                else:
                    assert np.max(_ulps(got, want)) <= 16, where
                    assert np.mean(got == want) > 0.6, where


# ---------------------------------------------------------------------------
# the nodes: lowered through the registry, with channels as geometry

class ChannelGeometry:
    """A `LoweringContext` whose geometry is channels of random points."""

    def __init__(self, b: ProgramBuilder):
        self.b = b
        self.diagnostics = Diagnostics()
        self.asked: list[tuple] = []

    def position(self, space):
        self.asked.append(("position", space))
        return CacheRead(f"P_{space}", ir.POINT)

    def normal(self, space):
        self.asked.append(("normal", space))
        return CacheRead(f"N_{space}", VECTOR)

    def tangent(self, space):
        self.asked.append(("tangent", space))
        return CacheRead(f"T_{space}", VECTOR)

    def bitangent(self, space):
        self.asked.append(("bitangent", space))
        return CacheRead(f"B_{space}", VECTOR)

    def texcoord(self, index, type):
        self.asked.append(("texcoord", index))
        uv = CacheRead(f"uv{index}", FLOAT2)
        return uv if type.width == 2 else call("make_vector", uv[0], uv[1], 0.0)

    def primvar(self, name, type, fallback):
        self.asked.append(("primvar", name))
        return CacheRead(f"pv_{name}", type) if not name.startswith("missing") else fallback

    def view_direction(self, space):
        self.asked.append(("view", space))
        return CacheRead("I", VECTOR)

    def time(self):
        return Const(0.0, FLOAT)

    def frame(self):
        return Const(1.0, FLOAT)


GEOMETRY_TYPES = {"P_object": ir.POINT, "P_world": ir.POINT, "N_world": VECTOR,
                  "T_world": VECTOR, "B_world": VECTOR, "uv0": FLOAT2}


def geometry_values(n=N, seed=7):
    rng = np.random.default_rng(seed)
    n_world = rng.normal(size=(n, 3)).astype(np.float32)
    n_world /= np.linalg.norm(n_world, axis=1, keepdims=True)
    t_world = np.cross(n_world, [0.0, 0.0, 1.0]).astype(np.float32)
    t_world /= np.maximum(np.linalg.norm(t_world, axis=1, keepdims=True), 1e-6)
    return {"P_object": rng.normal(0, 3, (n, 3)).astype(np.float32),
            "P_world": rng.normal(0, 3, (n, 3)).astype(np.float32),
            "N_world": n_world, "T_world": t_world,
            "B_world": np.cross(n_world, t_world).astype(np.float32),
            "uv0": rng.uniform(-1.5, 2.5, (n, 2)).astype(np.float32)}


def _library_default(ctx, declared):
    t = declared.ir_type
    if declared.default_geomprop:
        prop = declared.default_geomprop
        if prop.startswith("UV"):
            return ctx.texcoord(0, t)
        kind = {"P": "position", "N": "normal", "T": "tangent", "B": "bitangent"}[prop[0]]
        value = getattr(ctx, kind)(prop[1:])
        return call("to_vector", value) if value.type != VECTOR else value
    if t.kind == "int":
        return Const(int(declared.default or 0), INT)
    if t.kind == "bool":
        return Const(bool(declared.default), BOOL)
    value = declared.default if declared.default is not None else (0.0,) * t.width
    return Const(value if t.width > 1 else float(value), t)


def lower(name, inputs=None, tokens=None, ctx=None, b=None):
    """The outputs of definition ``name`` with ``inputs`` (the rest at their
    library defaults), as the front-end would hand them to the registry."""
    definition = node_definition(name)
    b = b or ProgramBuilder(f"test:{name}", "surface")
    ctx = ctx or ChannelGeometry(b)
    given = dict(inputs or {})
    all_tokens = {}
    for declared in definition.inputs:
        if declared.is_token:
            all_tokens[declared.name] = str(declared.default or "")
        elif declared.name not in given:
            given[declared.name] = _library_default(ctx, declared)
    all_tokens.update(tokens or {})
    outputs = implementation_for(definition)(NodeCall(definition, given, all_tokens, ctx, name))
    return outputs, b, ctx


def run_node(gpu, name, inputs=None, tokens=None, output="out", values=None, types=None,
             n=N, params=()):
    """Lower one node, show ``output`` as Ci, and run it on GPU and numpy."""
    outputs, b, ctx = lower(name, inputs, tokens)
    value = outputs[output]
    b.output("Ci", _rgb(value))
    program = b.build()
    values = {**geometry_values(n), **(values or {})}
    types = {**GEOMETRY_TYPES, **(types or {})}
    used = {e.name for e in program.walk_expressions() if isinstance(e, CacheRead)}
    values = {k: v for k, v in values.items() if k in used}
    types = {k: t for k, t in types.items() if k in used}
    dynamic = Program(program.name, "dynamic", program.body, {"Ci": COLOR},
                      {p.name: p for p in params} | program.params)
    got, want = _run_both(gpu, dynamic, values, types, n)
    return got, want, values, ctx


def test_every_atomic_pattern_definition_is_implemented_or_excluded_with_a_reason():
    categories = {"cellnoise2d", "cellnoise3d", "noise2d", "noise3d", "fractal2d", "fractal3d",
                  "worleynoise2d", "worleynoise3d", "ramplr", "ramptb", "splitlr", "splittb",
                  "flake2d", "flake3d", "position", "normal", "tangent", "bitangent",
                  "texcoord", "geomcolor", "geompropvalue", "geompropvalueuniform",
                  "viewdirection", "image", "normalmap", "heighttonormal", "hextiledimage",
                  "hextilednormalmap"}
    atomic = [d for d in all_node_definitions()
              if d.category in categories and d.implementation == "atomic"]
    excluded = {d.name: unsupported_reason(d) for d in atomic if unsupported_reason(d)}
    assert set(excluded) == {"ND_heighttonormal_vector3"}
    assert all(len(reason) > 20 for reason in excluded.values())
    assert len(atomic) - len(excluded) == 81


def _expected_fractal(p, octaves, lacunarity, diminish, channels):
    total = np.zeros(p.shape[:-1] + ((3,) if channels == 3 else ()), np.float32)
    weight = np.float32(1.0)
    for _ in range(max(0, min(octaves, pattern.MAX_OCTAVES))):
        op = "mx_perlin_noise3" if channels == 3 else "mx_perlin_noise"
        noise = numpy_builtin(op, (p, ir.vector_of_width(p.shape[-1])))
        total = total + weight * noise
        weight = weight * np.float32(diminish)
        p = p * np.float32(lacunarity)
    return total


@pytest.mark.parametrize("name", ["ND_fractal3d_float", "ND_fractal3d_vector4",
                                  "ND_fractal2d_vector2", "ND_fractal2d_vector3"])
def test_fractal_is_an_octave_loop_summing_perlin_noise(gpu, name):
    n = 1024
    rng = np.random.default_rng(3)
    octaves = rng.integers(-1, pattern.MAX_OCTAVES + 4, n)
    octaves[:4] = [0, 1, 3, 40]
    values = {"octaves": octaves}
    inputs = {"octaves": CacheRead("octaves", INT), "lacunarity": Const(2.1, FLOAT),
              "diminish": Const(0.6, FLOAT)}
    definition = node_definition(name)
    got, want, vals, _ = run_node(gpu, name, inputs, values=values, types={"octaves": INT}, n=n)
    np.testing.assert_array_equal(got, want)
    two_d = "2d" in name
    p = vals["uv0"] if two_d else vals["P_object"]
    offset = np.asarray(pattern.FRACTAL_OFFSET_2D if two_d else pattern.FRACTAL_OFFSET_3D,
                        np.float32)
    expect = np.stack([_expected_fractal(p[i:i + 1], int(octaves[i]), 2.1, 0.6,
                                         3 if definition.output_type in ("vector3", "vector4")
                                         else 1)[0]
                       for i in range(0, n, 97)])
    if definition.output_type == "float":
        np.testing.assert_array_equal(want[::97, 0], expect)
    elif definition.output_type in ("vector3", "vector4"):
        np.testing.assert_array_equal(want[::97], expect)
    else:
        np.testing.assert_array_equal(want[::97, 0], expect)
        extra = np.stack([_expected_fractal(p[i:i + 1] + offset, int(octaves[i]), 2.1, 0.6, 1)[0]
                          for i in range(0, n, 97)])
        np.testing.assert_array_equal(want[::97, 1], extra)


@pytest.mark.parametrize("name", ["ND_noise2d_float", "ND_noise2d_vector2", "ND_noise3d_vector3",
                                  "ND_noise3d_vector4"])
def test_noise_nodes_scale_and_offset_perlin_noise(gpu, name):
    amplitude = {"float": 0.5, "vector2": (0.5, 2.0), "vector3": (0.5, 2.0, -1.0),
                 "vector4": (0.5, 2.0, -1.0, 3.0)}[node_definition(name).output_type]
    t = node_definition(name).input("amplitude").ir_type
    inputs = {"amplitude": Const(amplitude, t), "pivot": Const(0.25, FLOAT)}
    outputs, _, _ = lower(name, inputs)
    assert outputs["out"].type == t  # amplitude has the output's type
    got, want, vals, _ = run_node(gpu, name, inputs)
    np.testing.assert_array_equal(got, want)
    p = vals.get("uv0") if "2d" in name else vals["P_object"]
    width = np.size(amplitude)
    if width == 1:
        expect = numpy_builtin("mx_perlin_noise", (p, ir.vector_of_width(p.shape[1])))
        np.testing.assert_array_equal(want[:, 0], expect * np.float32(0.5) + np.float32(0.25))
    else:
        three = numpy_builtin("mx_perlin_noise3", (p, ir.vector_of_width(p.shape[1])))
        amp = np.asarray(amplitude, np.float32)
        np.testing.assert_array_equal(want[:, :min(width, 3)],
                                      three[:, :min(width, 3)] * amp[:3] + np.float32(0.25))


def test_cell_and_worley_nodes(gpu):
    got, want, vals, _ = run_node(gpu, "ND_cellnoise3d_float")
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(want[:, 0], numpy_builtin(
        "mx_cell_noise", (vals["P_object"], FLOAT3)))
    for name in ("ND_worleynoise2d_vector2", "ND_worleynoise3d_vector3"):
        for style in (0, 1):
            inputs = {"jitter": Const(0.9, FLOAT), "style": Const(style, INT)}
            got, want, vals, _ = run_node(gpu, name, inputs, n=1024)
            np.testing.assert_array_equal(got, want)
            p = vals["uv0"] if "2d" in name else vals["P_object"]
            op = "mx_worley_noise2" if "vector2" in name else "mx_worley_noise3"
            expect = numpy_builtin(op, (p, ir.vector_of_width(p.shape[1])),
                                   (np.float32(0.9), FLOAT), (np.int64(style), INT),
                                   (np.int64(0), INT))
            np.testing.assert_array_equal(want[:, :expect.shape[1]], expect)


def test_ramps_and_splits(gpu):
    left, right = Const((1.0, 0.0, 0.0), COLOR), Const((0.0, 0.5, 1.0), COLOR)
    cases = [("ND_ramplr_color3", {"valuel": left, "valuer": right}, 0, "ramp"),
             ("ND_ramptb_color3", {"valueb": left, "valuet": right}, 1, "ramp"),
             ("ND_splitlr_color3", {"valuel": left, "valuer": right,
                                    "center": Const(0.3, FLOAT)}, 0, "split"),
             ("ND_splittb_color3", {"valueb": left, "valuet": right,
                                    "center": Const(0.3, FLOAT)}, 1, "split")]
    for name, inputs, axis, kind in cases:
        got, want, vals, _ = run_node(gpu, name, inputs)
        np.testing.assert_array_equal(got, want)
        x = vals["uv0"][:, axis]
        if kind == "ramp":
            s = np.clip(x, 0, 1)[:, None]
            expect = left.value * (np.float32(1) - s) + right.value * s
        else:
            expect = np.where((x >= np.float32(0.3))[:, None], right.value, left.value)
        np.testing.assert_allclose(want, expect, rtol=0, atol=1e-7)


def test_flakes(gpu):
    n = 2048
    for name in ("ND_flake3d", "ND_flake2d"):
        size = Const(0.5 if name == "ND_flake3d" else 0.05, FLOAT)
        inputs = {"size": size, "coverage": Const(0.7, FLOAT)}
        outputs = {}
        for output in ("presence", "rand", "id", "flakenormal"):
            got, want, vals, _ = run_node(gpu, name, inputs, output=output, n=n)
            # sin/cos are the driver's: a few ulp, amplified by nothing here.
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-6, err_msg=output)
            outputs[output] = want
        present = outputs["presence"][:, 0] > 0
        assert 0.2 < present.mean() < 1.0
        assert np.all((outputs["presence"][:, 0] >= 0) & (outputs["presence"][:, 0] <= 1))
        np.testing.assert_array_equal(outputs["id"][:, 0],
                                      np.trunc(outputs["rand"][:, 0] * np.float32(16777215.0)))
        np.testing.assert_allclose(np.linalg.norm(outputs["flakenormal"], axis=1), 1.0,
                                   atol=1e-5)
        # No flake: the surface normal itself.
        np.testing.assert_array_equal(outputs["flakenormal"][~present],
                                      vals["N_world"][~present])


def test_geometric_nodes_read_the_lowering_context():
    _, _, ctx = lower("ND_position_vector3", tokens={"space": "model"})
    assert ctx.asked == [("position", "object")]
    outputs, _, ctx = lower("ND_normal_vector3", tokens={"space": "world"})
    assert ctx.asked == [("normal", "world")] and outputs["out"].type == VECTOR
    outputs, _, ctx = lower("ND_tangent_vector3", {"index": Const(1, INT)},
                            tokens={"space": "world"})
    assert ctx.asked == [("tangent", "world")] and ctx.diagnostics.warnings
    outputs, _, ctx = lower("ND_texcoord_vector3", {"index": Const(2, INT)})
    assert ctx.asked == [("texcoord", 2)] and outputs["out"].type == VECTOR
    outputs, _, ctx = lower("ND_viewdirection_vector3")
    assert ctx.asked == [("view", "world")]
    outputs, _, ctx = lower("ND_geomcolor_color4")
    assert ("primvar", "displayColor") in ctx.asked and outputs["out"].type == FLOAT4
    outputs, _, ctx = lower("ND_geompropvalue_vector2", tokens={"geomprop": "uvset2"})
    assert ctx.asked == [("primvar", "uvset2")] and outputs["out"].type == FLOAT2
    outputs, _, ctx = lower("ND_geompropvalue_integer", {"default": Const(7, INT)},
                            tokens={"geomprop": "missing_id"})
    assert outputs["out"].type == INT
    outputs, _, ctx = lower("ND_geompropvalueuniform_filename",
                            tokens={"geomprop": "tex", "default": "a.png"})
    assert outputs["out"].type == STRING and outputs["out"].value == "a.png"


def test_normalmap_is_materialx_formula(gpu):
    n = 2048
    rng = np.random.default_rng(4)
    encoded = rng.uniform(0, 1, (n, 3)).astype(np.float32)
    encoded[:16] = 0.0
    for name, scale in (("ND_normalmap_float", Const(0.7, FLOAT)),
                        ("ND_normalmap_vector2", Const((0.7, 1.3), FLOAT2))):
        inputs = {"in": CacheRead("encoded", VECTOR), "scale": scale}
        got, want, vals, _ = run_node(gpu, name, inputs, values={"encoded": encoded},
                                      types={"encoded": VECTOR}, n=n)
        np.testing.assert_allclose(got, want, rtol=0, atol=3e-7)
        s = np.broadcast_to(np.asarray(scale.value, np.float32), (2,))
        v = np.where((encoded == 0).all(axis=1, keepdims=True), [0.0, 0.0, 1.0],
                     encoded * 2 - 1).astype(np.float32)
        m = (vals["T_world"] * v[:, :1] * s[0] + vals["B_world"] * v[:, 1:2] * s[1]
             + vals["N_world"] * v[:, 2:])
        expect = m / np.linalg.norm(m, axis=1, keepdims=True)
        np.testing.assert_allclose(want, expect, atol=2e-6)
        np.testing.assert_allclose(want[:16], vals["N_world"][:16], atol=1e-6)


def _write_png(path, rgb):
    from PIL import Image

    Image.fromarray(rgb).save(path)


def test_image_node_reads_the_texture_with_materialx_address_modes(tmp_path):
    texels = np.zeros((4, 4, 3), np.uint8)
    texels[..., 0] = np.arange(4)[None, :] * 60  # red grows with u
    texels[..., 1] = (3 - np.arange(4))[:, None] * 60  # green grows with v (row 0 on top)
    file = str(tmp_path / "ramp.png")
    _write_png(file, texels)
    uv = np.array([[0.125, 0.125], [0.875, 0.875], [1.25, 0.5], [-0.4, 0.5]], np.float32)
    results = {}
    for mode, space, default in (("periodic", "", (0.0, 0.0, 0.0)),
                                 ("constant", "srgb_texture", (0.5, 0.25, 1.0)),
                                 ("clamp", "lin_rec709", (0.0, 0.0, 0.0))):
        inputs = {"texcoord": CacheRead("uv0", FLOAT2), "default": Const(default, COLOR)}
        tokens = {"file": file, "uaddressmode": mode, "vaddressmode": mode}
        if space:
            tokens["file.colorspace"] = space
        outputs, b, ctx = lower("ND_image_color3", inputs, tokens)
        b.output("Ci", outputs["out"])
        points = ShadingPoints(len(uv), {}, ShadingServices(), channels={"uv0": uv})
        results[mode] = run_program(b.build(), points)["Ci"]
    lin = texels.astype(np.float32) / 255.0
    # Texel centres read the texel; v up (row 3 is v in [0, 0.25)).
    np.testing.assert_allclose(results["periodic"][0], lin[3, 0], atol=1e-6)
    np.testing.assert_allclose(results["periodic"][1], lin[0, 3], atol=1e-6)
    np.testing.assert_allclose(results["periodic"][2][0], lin[2, 1, 0] * 0.5 + lin[2, 0, 0] * 0.5,
                               atol=1e-6)
    np.testing.assert_allclose(results["constant"][2], (0.5, 0.25, 1.0))  # outside: default
    np.testing.assert_allclose(results["constant"][3], (0.5, 0.25, 1.0))
    assert results["constant"][1][0] < lin[0, 3, 0]  # sRGB decoded: darker
    np.testing.assert_allclose(results["clamp"][3][0], lin[2, 0, 0], atol=1e-6)
    # An unreadable file yields the default.
    outputs, b, ctx = lower("ND_image_vector2", {"default": Const((0.3, 0.6), FLOAT2)},
                            {"file": str(tmp_path / "missing.png")})
    b.output("Ci", _rgb(outputs["out"]))
    points = ShadingPoints(len(uv), {}, ShadingServices(), channels={"uv0": uv})
    np.testing.assert_allclose(run_program(b.build(), points)["Ci"][:, :2],
                               np.tile([0.3, 0.6], (len(uv), 1)), atol=1e-7)


def materialx_genglsl(*files: str) -> str:
    """MaterialX's GLSL files (relative to stdlib/genglsl), includes resolved
    by concatenation and the texture placeholders bound to ``u_image``."""
    import MaterialX

    root = Path(MaterialX.__file__).parent / "libraries/stdlib/genglsl"
    text = "\n".join((root / f).read_text() for f in files)
    text = "\n".join(line for line in text.splitlines() if not line.startswith("#include"))
    return text.replace("$texSamplerSignature", "sampler2D tex").replace(
        "$texSamplerSampler2D", "tex")


HEX_LIBRARY = ("lib/mx_math.glsl", "lib/mx_transform_uv_vflip.glsl", "lib/mx_hextile.glsl",
               "lib/mx_geometry.glsl", "mx_hextiledimage.glsl", "mx_hextilednormalmap.glsl")


def _level0(source: str) -> str:
    # Our lookups at a zero footprint are level-0 bilinear: so are these.
    import re

    return re.sub(r"textureGrad\(tex, (tile_data\.coords\[\d\]), [^)]*\)",
                  r"textureLod(tex, \1, 0.0)", source)


@pytest.mark.parametrize("randomized", [False, True])
def test_hex_tiling_is_materialx_glsl(gpu, tmp_path, randomized):
    """Tile coordinates, weights and blends against MaterialX's GLSL as its
    GL renderer runs it (v flipped), with and without the tiles' random
    rotation, scale and offset.  The hash (the fract of products near 1e4)
    would turn one ulp into 1e-3 of a tile offset: its dot product is summed
    in the driver's order."""
    n = 2048
    rng = np.random.default_rng(8)
    image = rng.uniform(0, 1, (16, 16, 4)).astype(np.float32)
    image[..., 3] = 1.0
    file = str(tmp_path / "tile.png")
    _write_png(file, np.round(image[..., :3] * 255).astype(np.uint8))
    image[..., :3] = np.round(image[..., :3] * 255) / 255
    vals = geometry_values(n)
    rotation, scale, offset = (0.8, 0.6, 0.9) if randomized else (0.8, 0.0, 0.0)
    rotation_range = (0.0, 360.0) if randomized else (90.0, 90.0)  # a fixed rotation
    common = {"tiling": Const((1.3, 0.7), FLOAT2), "rotation": Const(rotation, FLOAT),
              "rotationrange": Const(rotation_range, FLOAT2), "scale": Const(scale, FLOAT),
              "offset": Const(offset, FLOAT), "falloff": Const(0.3, FLOAT)}
    args = (f"vec2(1.3, 0.7), {rotation}, vec2{rotation_range}, {scale}, vec2(0.5, 2.0), "
            f"{offset}, vec2(0.0, 1.0), 0.3")
    library = _level0(materialx_genglsl(*HEX_LIBRARY)) + f"""
vec3 hex_image(vec2 uv) {{
    vec3 r; mx_hextiledimage_color3(u_image, vec3(0.0), uv, {args}, 0.5,
                                    vec3(0.2722287, 0.6740818, 0.0536895), r); return r; }}
vec3 hex_normal(vec2 uv, vec3 N, vec3 T, vec3 B) {{
    vec3 r; mx_hextilednormalmap_vector3(u_image, vec3(0.5, 0.5, 1.0), uv, {args}, 1.4, true,
                                         N, T, B, r); return r; }}"""
    frame = {"n": vals["N_world"], "t": vals["T_world"], "b": vals["B_world"]}
    cases = [("ND_hextiledimage_color3", {"falloffcontrast": Const(0.5, FLOAT)},
              "vec4(hex_image(q.xy), 0.0)"),
             ("ND_hextilednormalmap_vector3", {"strength": Const(1.4, FLOAT),
                                               "flip_g": Const(True, BOOL)},
              "vec4(hex_normal(q.xy, v_n.xyz, v_t.xyz, v_b.xyz), 0.0)")]
    for name, extra, expr in cases:
        got = run_materialx_glsl(gpu, expr, vals["uv0"], library=library, per_point=frame,
                                 image=image)[:, :3]
        outputs, b, ctx = lower(name, {**common, **extra}, {"file": file})
        b.output("Ci", call("to_color", outputs["out"]))
        points = ShadingPoints(n, {}, ShadingServices(), channels=vals)
        want = run_program(b.build(), points)["Ci"]
        error = np.abs(got - want)
        # Level-0 bilinear lookups of the same texels; sin/cos, pow and
        # normalize are the driver's on one side (a few ulp, amplified by
        # the surface-gradient blend where a tile normal grazes N).
        assert np.quantile(error, 0.99) < 2e-5 and error.max() < 1e-3, name


def test_hex_tiling_blends_a_constant_texture_to_itself_and_defaults_without_a_file(tmp_path):
    file = str(tmp_path / "flat.png")
    _write_png(file, np.full((8, 8, 3), (200, 100, 50), np.uint8))
    uv = geometry_values(512)["uv0"]
    for name, inputs, tokens, expect in (
            ("ND_hextiledimage_color3", {}, {"file": file},
             np.array([200, 100, 50], np.float32) / 255),
            ("ND_hextiledimage_color4", {"default": Const((0.1, 0.2, 0.3, 0.4), FLOAT4)},
             {"file": str(tmp_path / "missing.png")}, np.array([0.1, 0.2, 0.3, 0.4])),
    ):
        outputs, b, ctx = lower(name, inputs, tokens)
        value = outputs["out"]
        b.output("Ci", call("to_color", call("xyz", value)) if value.type.width == 4 else value)
        points = ShadingPoints(len(uv), {}, ShadingServices(), channels={"uv0": uv})
        got = run_program(b.build(), points)["Ci"]
        np.testing.assert_allclose(got, np.broadcast_to(expect[:3], got.shape), atol=2e-6)
