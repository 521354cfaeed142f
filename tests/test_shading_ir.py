"""The shading IR, its builder and its built-ins (docs/architecture.md section 3.2).

Specification tests: type rules, the embedded builder's structure and its
errors, and the numpy semantics of the built-ins.  Built-ins run through the
real interpreter over literal per-point inputs (supplied as primvars), except
where a test states a property of the built-in table itself.  Every expected
value is derived in the test, by hand or with plain numpy.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lightspeed.specialize import ir
from lightspeed.specialize.builtins import BUILTINS, hash_u32
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import run_program
from lightspeed.specialize.ir import (BOOL, COLOR, FLOAT, FLOAT2, FLOAT3, FLOAT4, INT, MATRIX,
                                      NORMAL, POINT, STRING, VECTOR, Call, Const, If,
                                      Illuminance, VarRef, as_expr, call)
from lightspeed.specialize.ir_builder import ProgramBuilder, color, float2, select, smoothstep
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

FAST = settings(max_examples=25, deadline=None)


# --------------------------------------------------------------------------
# Helpers: literal shading points, per-point inputs as primvars
# --------------------------------------------------------------------------

class ArrayPrimvars:
    """A PrimvarSource over literal arrays (every point carries every primvar)."""

    def __init__(self, values: dict[str, np.ndarray]):
        self.values = values

    def primvar(self, name: str, width: int):
        v = self.values.get(name)
        if v is None:
            return None
        return np.asarray(v, np.float32), np.ones(len(v), bool)

    def primvar_derivative(self, name: str, width: int, axis: int):
        return None

    def surface_tangent(self, varname: str, axis: int) -> np.ndarray:
        n = len(next(iter(self.values.values())))
        return np.zeros((n, 3), np.float32)


def make_points(n: int, primvars=None) -> ShadingPoints:
    z = np.zeros((n, 3), np.float32)
    up = np.tile(np.float32([0, 0, 1]), (n, 1))
    globals_ = {"P": z, "N": up, "Ng": up, "I": -up, "time": np.zeros(n, np.float32),
                "seed": np.arange(n, dtype=np.int64), "prim_id": np.arange(n, dtype=np.int64)}
    return ShadingPoints(n, globals_, ShadingServices(), primvars)


def evaluate(make, **inputs: tuple[ir.IRType, np.ndarray]) -> np.ndarray:
    """Run ``make(**primvar_reads)`` as the output of a surface program over
    one shading point per row of the inputs and return the output array."""
    n = len(next(iter(inputs.values()))[1])
    b = ProgramBuilder("eval", "surface")
    reads = {name: b.primvar(name, t, Const(np.zeros(t.width).squeeze(), t))
             for name, (t, _) in inputs.items()}
    b.output("out", make(**reads))
    arrays = {name: np.asarray(a, np.float32) for name, (_, a) in inputs.items()}
    out = run_program(b.build(), make_points(n, ArrayPrimvars(arrays)), diagnostics=Diagnostics())
    return out["out"]


def f32(x) -> np.ndarray:
    return np.asarray(x, np.float32)


def matrix_const(m: np.ndarray) -> Const:
    return Const(np.asarray(m, np.float32).reshape(16), MATRIX)


# --------------------------------------------------------------------------
# Type rules
# --------------------------------------------------------------------------

def test_float_times_color_is_color_on_either_side():
    c = Const((1.0, 2.0, 3.0), COLOR)
    assert (as_expr(2.0) * c).type == COLOR
    assert (c * 2.0).type == COLOR
    assert (2.0 * c).type == COLOR


def test_point_minus_point_is_vector():
    p = Const((1.0, 2.0, 3.0), POINT)
    q = Const((0.0, 0.0, 1.0), POINT)
    assert (p - q).type == VECTOR


def test_point_plus_vector_stays_point():
    p = Const((1.0, 2.0, 3.0), POINT)
    v = Const((0.0, 0.0, 1.0), VECTOR)
    assert (p + v).type == POINT


def test_untyped_triple_takes_the_role_of_the_other_operand():
    f3 = Const((1.0, 2.0, 3.0), FLOAT3)
    n = Const((0.0, 0.0, 1.0), NORMAL)
    assert (f3 * n).type == NORMAL
    assert (n * f3).type == NORMAL


@pytest.mark.parametrize("a, b", [
    (Const((1.0, 2.0), FLOAT2), Const((1.0, 2.0, 3.0), COLOR)),
    (Const((1.0, 2.0, 3.0), COLOR), Const((1.0, 2.0, 3.0, 4.0), FLOAT4)),
    (Const((1.0, 2.0, 3.0, 4.0), FLOAT4), Const(np.eye(4).ravel(), MATRIX)),
])
def test_arithmetic_between_different_widths_raises_type_error(a, b):
    with pytest.raises(TypeError):
        a + b
    with pytest.raises(TypeError):
        b * a


def test_arithmetic_on_strings_raises_type_error():
    with pytest.raises(TypeError):
        Const("file.png", STRING) + 1.0


def test_scalar_arithmetic_is_int_only_when_both_operands_are_integral():
    i = Const(2, INT)
    assert (i + Const(3, INT)).type == INT
    assert (i * 1.5).type == FLOAT


def test_comparisons_and_logic_are_bool():
    x = Const(1.0, FLOAT)
    for e in (x < 2.0, x <= 2.0, x > 2.0, x >= 2.0, (x < 2.0) & (x > 0.0),
              (x < 2.0) | (x > 0.0), ~(x < 2.0)):
        assert e.type == BOOL


def test_expr_has_no_truth_value():
    x = Const(1.0, FLOAT)
    with pytest.raises(TypeError):
        bool(x)
    with pytest.raises(TypeError):
        if x < 2.0:
            pass
    with pytest.raises(TypeError):
        x and True


def test_variable_has_no_truth_value():
    b = ProgramBuilder("t", "surface")
    v = b.var("v", 1.0)
    with pytest.raises(TypeError):
        bool(v)


def test_expr_equality_operators_build_ir_calls():
    x = Const(1.0, FLOAT)
    y = Const(2.0, FLOAT)
    eq, ne = x == y, x != y
    assert isinstance(eq, Call) and eq.op == "eq" and eq.args == (x, y) and eq.type == BOOL
    assert isinstance(ne, Call) and ne.op == "ne" and ne.args == (x, y) and ne.type == BOOL


def test_expr_nodes_hash_by_identity_despite_overloaded_equality():
    a, b = Const(1.0, FLOAT), Const(1.0, FLOAT)
    assert len({a, b, a}) == 2
    assert {a: 1}[a] == 1


def test_variable_equality_operators_build_ir_calls():
    b = ProgramBuilder("t", "surface")
    v = b.var("v", 1.0)
    eq = v == 1.0
    ne = v != 1.0
    assert isinstance(eq, Call) and eq.op == "eq" and isinstance(eq.args[0], VarRef)
    assert isinstance(ne, Call) and ne.op == "ne" and isinstance(ne.args[0], VarRef)


def test_each_variable_use_is_a_distinct_varref_node():
    b = ProgramBuilder("t", "surface")
    v = b.var("v", 1.0)
    e = v * v
    left, right = e.args
    assert isinstance(left, VarRef) and isinstance(right, VarRef)
    assert left is not right and left.id != right.id
    assert left.var is v and right.var is v
    assert v.ref() is not v.ref()
    assert v.ref().type == FLOAT


def test_indexing_builds_a_component_call_with_an_int_index():
    p = Const((1.0, 2.0, 3.0), POINT)
    for i, e in enumerate((p.x, p.y, p.z)):
        assert isinstance(e, Call) and e.op == "component" and e.type == FLOAT
        assert e.args[0] is p and e.args[1].type == INT and int(e.args[1].value) == i


def test_as_expr_lifts_python_values():
    assert as_expr(True).type == BOOL
    assert as_expr(3).type == FLOAT and float(as_expr(3).value) == 3.0
    assert as_expr(2.5).type == FLOAT
    assert as_expr((1, 2.0)).type == FLOAT2
    assert as_expr((1, 2, 3)).type == FLOAT3
    assert as_expr((1, 2, 3, 4)).type == FLOAT4
    assert as_expr("st").type == STRING
    with pytest.raises(TypeError):
        as_expr(object())


def test_unknown_builtin_raises_key_error():
    with pytest.raises(KeyError):
        call("no_such_builtin", 1.0)


def test_walk_expression_yields_each_node_once_children_first():
    a = Const(1.0, FLOAT)
    s = a + a           # a shared child
    top = s * (s - a)   # s and a shared across branches
    order = list(ir.walk_expression(top))
    ids = [n.id for n in order]
    assert len(ids) == len(set(ids)) == 4
    pos = {n.id: i for i, n in enumerate(order)}
    for node in order:
        for child in node.children():
            assert pos[child.id] < pos[node.id]


def test_contains_state_detects_variable_and_light_reads():
    b = ProgramBuilder("t", "surface")
    v = b.var("v", 1.0)
    assert not ir.contains_state(b.global_("P").x + 1.0)
    assert ir.contains_state(v + 1.0)
    with b.illuminance():
        assert ir.contains_state(b.light("Cl").x * 2.0)


# --------------------------------------------------------------------------
# The builder: structure and errors
# --------------------------------------------------------------------------

def test_if_else_builds_one_if_statement_with_both_blocks():
    b = ProgramBuilder("t", "surface")
    x = b.var("x", 0.0)
    with b.if_(b.global_("time") > 0.5):
        b.set(x, 1.0)
    with b.else_():
        b.set(x, 2.0)
        b.set(x, 3.0)
    prog = b.build()
    assert len(prog.body) == 2
    stmt = prog.body[1]
    assert isinstance(stmt, If) and len(stmt.then) == 1 and len(stmt.orelse) == 2


def test_else_without_if_raises_syntax_error():
    b = ProgramBuilder("t", "surface")
    b.var("x", 0.0)
    with pytest.raises(SyntaxError):
        with b.else_():
            pass


def test_second_else_for_one_if_raises_syntax_error():
    b = ProgramBuilder("t", "surface")
    with b.if_(b.global_("time") > 0.5):
        b.var("x", 1.0)
    with b.else_():
        b.var("y", 1.0)
    with pytest.raises(SyntaxError):
        with b.else_():
            pass


def test_light_value_outside_illuminance_raises_syntax_error():
    b = ProgramBuilder("t", "surface")
    with pytest.raises(SyntaxError):
        b.light("Cl")
    with b.illuminance():
        b.light("Cl")
    with pytest.raises(SyntaxError):
        b.light("L")


@pytest.mark.parametrize("statement", ["break_", "continue_"])
def test_loop_control_outside_a_loop_raises_syntax_error(statement):
    b = ProgramBuilder("t", "surface")
    with pytest.raises(SyntaxError):
        getattr(b, statement)()
    with b.if_(b.global_("time") > 0.5):
        with pytest.raises(SyntaxError):
            getattr(b, statement)()


@pytest.mark.parametrize("statement", ["break_", "continue_"])
def test_loop_control_is_allowed_inside_every_loop_kind(statement):
    b = ProgramBuilder("t", "surface")
    with b.for_range("i", 0, 2):
        with b.if_(b.global_("time") > 0.5):
            getattr(b, statement)()
    with b.while_(b.global_("time") > 0.5, 3):
        getattr(b, statement)()
    with b.illuminance():
        getattr(b, statement)()
    b.build()


def test_only_surface_programs_have_a_light_loop():
    for kind in ("light", "opacity"):
        b = ProgramBuilder("t", kind)
        with pytest.raises(SyntaxError):
            with b.illuminance():
                pass


def test_unknown_program_kind_raises_value_error():
    with pytest.raises(ValueError):
        ProgramBuilder("t", "volume")


def test_light_sample_globals_exist_only_in_light_programs():
    with pytest.raises(KeyError):
        ProgramBuilder("t", "surface").global_("light_sample")
    light = ProgramBuilder("t", "light")
    for name in ("light_sample", "light_sample_count", "light_index", "P"):
        assert light.global_(name).type == ir.LIGHT_GLOBALS[name]


def test_variable_declaration_and_assignment_check_width():
    b = ProgramBuilder("t", "surface")
    with pytest.raises(TypeError):
        b.var("c", 0.5, COLOR)
    c = b.var("c", Const((0.0, 0.0, 0.0), COLOR))
    with pytest.raises(TypeError):
        b.set(c, Const((1.0, 2.0), FLOAT2))
    b.set(c, Const((1.0, 2.0, 3.0), FLOAT3))  # same width: a role change is fine


def test_output_assigned_two_widths_raises_type_error():
    b = ProgramBuilder("t", "surface")
    b.output("Ci", color(1.0, 0.0, 0.0))
    with pytest.raises(TypeError):
        b.output("Ci", 1.0)


def test_parameter_reuse_returns_the_same_node_and_checks_type_and_path():
    b = ProgramBuilder("t", "surface")
    p = b.param("roughness", FLOAT, 0.5, "/M.inputs:roughness")
    assert b.param("roughness", FLOAT, 0.9, "/M.inputs:roughness") is p
    with pytest.raises(TypeError):
        b.param("roughness", COLOR, (0.0, 0.0, 0.0), "/M.inputs:roughness")
    with pytest.raises(ValueError):  # one name, two attributes: a silent alias
        b.param("roughness", FLOAT, 0.5, "/Other.inputs:roughness")
    b.output("Ci", color(p))
    prog = b.build()
    assert prog.params == {"roughness": p} and p.path == "/M.inputs:roughness"


def test_repeated_variable_names_are_made_unique():
    b = ProgramBuilder("t", "surface")
    names = [b.var("x", 0.0).name for _ in range(3)]
    assert len(set(names)) == 3 and names[0] == "x"


def test_build_with_an_open_block_raises_syntax_error():
    b = ProgramBuilder("t", "surface")
    cm = b.if_(b.global_("time") > 0.5)
    cm.__enter__()
    with pytest.raises(SyntaxError):
        b.build()


def test_light_loop_placement_is_recorded():
    b = ProgramBuilder("t", "surface")
    with b.illuminance():
        pass
    top = b.build()
    assert top.has_light_loop() and top.top_level_light_loops_only()

    b = ProgramBuilder("t", "surface")
    with b.if_(b.global_("time") > 0.5):
        with b.illuminance():
            pass
    nested = b.build()
    assert nested.has_light_loop() and not nested.top_level_light_loops_only()
    assert any(isinstance(s, Illuminance) for s in nested.walk_statements())

    b = ProgramBuilder("t", "surface")
    b.output("Ci", color(1.0))
    assert not b.build().has_light_loop()


# --------------------------------------------------------------------------
# Built-in semantics
# --------------------------------------------------------------------------

@FAST
@given(bases=st.lists(st.floats(-4, 4, width=32), min_size=1, max_size=8),
       k=st.integers(0, 5))
def test_pow_with_integral_exponent_keeps_the_sign_of_a_negative_base(bases, k):
    a = f32(bases)
    out = evaluate(lambda a, e: call("pow", a, e), a=(FLOAT, a), e=(FLOAT, np.full(len(a), k)))
    expected = np.array([math.pow(float(x), k) for x in a])  # real power, sign kept
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-30)


def test_pow_with_negative_integral_exponent_of_a_negative_base():
    out = evaluate(lambda a, e: call("pow", a, e),
                   a=(FLOAT, f32([-2.0, -2.0, -0.5])), e=(FLOAT, f32([-1.0, -2.0, -3.0])))
    np.testing.assert_allclose(out, [-0.5, 0.25, -8.0], rtol=1e-6)


def test_pow_of_negative_base_with_fractional_exponent_is_zero():
    out = evaluate(lambda a, e: call("pow", a, e),
                   a=(FLOAT, f32([-8.0, -1.0, -0.25])), e=(FLOAT, f32([1.0 / 3.0, 0.5, 2.5])))
    np.testing.assert_array_equal(out, [0.0, 0.0, 0.0])


def test_pow_of_zero():
    out = evaluate(lambda a, e: call("pow", a, e),
                   a=(FLOAT, f32([0.0, 0.0, 0.0])), e=(FLOAT, f32([0.0, 2.0, 0.5])))
    np.testing.assert_array_equal(out, [1.0, 0.0, 0.0])


@FAST
@given(values=st.lists(st.floats(-3, 3, width=32), min_size=1, max_size=8))
def test_sqrt_and_inverse_trig_clamp_their_domain(values):
    x = f32(values)
    out = evaluate(lambda x: color(call("sqrt", x), call("acos", x), call("asin", x)),
                   x=(FLOAT, x))
    c = np.clip(x.astype(np.float64), -1.0, 1.0)
    np.testing.assert_allclose(out[:, 0], np.sqrt(np.maximum(x, 0.0)), rtol=1e-6)
    np.testing.assert_allclose(out[:, 1], np.arccos(c), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out[:, 2], np.arcsin(c), rtol=1e-6, atol=1e-6)


def test_acos_at_and_past_the_ends_of_its_domain():
    out = evaluate(lambda x: call("acos", x), x=(FLOAT, f32([1.0, 1.5, -1.0, -7.0])))
    np.testing.assert_allclose(out, [0.0, 0.0, math.pi, math.pi], atol=1e-6)


def test_normalize_of_zero_is_zero_and_of_nonzero_is_unit():
    v = f32([[0, 0, 0], [3, 0, 4], [0, -2, 0]])
    out = evaluate(lambda v: call("normalize", v), v=(VECTOR, v))
    np.testing.assert_allclose(out, [[0, 0, 0], [0.6, 0, 0.8], [0, -1, 0]], rtol=1e-6)


def test_smoothstep_is_the_cubic_hermite_between_distinct_edges():
    x = f32([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0])
    t = np.clip(x, 0.0, 1.0)
    out = evaluate(lambda x: smoothstep(0.0, 1.0, x), x=(FLOAT, x))
    np.testing.assert_allclose(out, t * t * (3 - 2 * t), rtol=1e-6)


def test_smoothstep_with_equal_edges_is_a_step_at_the_edge():
    x = f32([0.49, 0.5, 0.51])
    out = evaluate(lambda x: smoothstep(0.5, 0.5, x), x=(FLOAT, x))
    np.testing.assert_array_equal(out, [0.0, 1.0, 1.0])


def test_faceforward_flips_n_to_oppose_the_incident_direction():
    n = f32([[0, 0, 1], [0, 0, 1]])
    i = f32([[0, 0, -1], [0, 0, 1]])   # eye above / eye below the surface
    out = evaluate(lambda n, i: call("faceforward", n, i, n), n=(NORMAL, n), i=(VECTOR, i))
    np.testing.assert_array_equal(out, [[0, 0, 1], [0, 0, -1]])


def test_reflect_mirrors_about_the_normal():
    s = 1.0 / math.sqrt(2.0)
    i = f32([[s, 0, -s], [0, 0, -1]])
    n = f32([[0, 0, 1], [0, 0, 1]])
    out = evaluate(lambda i, n: call("reflect", i, n), i=(VECTOR, i), n=(NORMAL, n))
    np.testing.assert_allclose(out, [[s, 0, s], [0, 0, 1]], rtol=1e-6)


def test_select_with_per_point_condition_and_vector_operands():
    c = f32([1, 0, 1, 0, 0])
    a = f32(np.arange(15).reshape(5, 3))
    bb = f32(-np.arange(15).reshape(5, 3))
    out = evaluate(lambda c, a, b: select(c > 0.5, a, b), c=(FLOAT, c), a=(COLOR, a), b=(COLOR, bb))
    np.testing.assert_array_equal(out, np.where(c[:, None] > 0.5, a, bb))


def test_select_with_per_point_condition_and_uniform_vector_operands():
    c = f32([1, 0, 1, 1, 0])
    out = evaluate(lambda c: select(c > 0.5, color(1.0, 2.0, 3.0), color(4.0, 5.0, 6.0)),
                   c=(FLOAT, c))
    np.testing.assert_array_equal(out, np.where(c[:, None] > 0.5, [1, 2, 3], [4, 5, 6]))


def test_select_between_a_float_and_a_color_splats_the_float():
    c = f32([1, 0, 1, 1, 0])
    a = f32(np.arange(15).reshape(5, 3))
    out = evaluate(lambda c, a: select(c > 0.5, 0.5, a), c=(FLOAT, c), a=(COLOR, a))
    np.testing.assert_array_equal(out, np.where(c[:, None] > 0.5, 0.5, a))


def test_equality_of_triples_is_one_bool_per_point():
    n = f32([[0, 0, 1], [0, 1, 0], [0, 0, 1]])

    def make(n):
        return select(n == Const((0.0, 0.0, 1.0), NORMAL), 1.0, 0.0)
    out = evaluate(make, n=(NORMAL, n))
    np.testing.assert_array_equal(out, [1.0, 0.0, 1.0])


def test_step_of_a_color_is_a_color():
    x = f32([[0.2, 0.6, 0.5], [1.0, 0.0, 0.4]])
    e = call("step", 0.5, Const((0.0, 0.0, 0.0), COLOR))
    assert e.type.width == 3
    out = evaluate(lambda x: call("step", 0.5, x), x=(COLOR, x))
    np.testing.assert_array_equal(out, (x >= 0.5).astype(np.float32))


def test_mod_takes_the_sign_of_the_divisor():
    out = evaluate(lambda a, b: call("mod", a, b),
                   a=(FLOAT, f32([7.0, -1.0, 5.5, 1.0])), b=(FLOAT, f32([3.0, 3.0, -2.0, 0.25])))
    np.testing.assert_allclose(out, [1.0, 2.0, -0.5, 0.0], atol=1e-6)


def test_clamp_saturate_mix_and_luminance():
    x = f32([-0.5, 0.25, 1.5])
    out = evaluate(lambda x: float2(call("clamp", x, 0.0, 1.0), call("saturate", x)),
                   x=(FLOAT, x))
    np.testing.assert_array_equal(out, np.stack([np.clip(x, 0, 1)] * 2, -1))
    m = evaluate(lambda t: call("mix", Const((0.0, 10.0, 20.0), COLOR),
                                Const((1.0, 30.0, 20.0), COLOR), t), t=(FLOAT, f32([0.0, 0.5])))
    np.testing.assert_allclose(m, [[0, 10, 20], [0.5, 20, 20]], rtol=1e-6)
    rgb = f32([[1, 0, 0], [0, 1, 0], [1, 1, 1]])
    lum = evaluate(lambda c: call("luminance", c), c=(COLOR, rgb))
    np.testing.assert_allclose(lum, [0.2126, 0.7152, 1.0], rtol=1e-5)


# Row-vector convention (p @ M): the translation is the last row.
SCALE_TRANSLATE = np.array([[2, 0, 0, 0],
                            [0, 3, 0, 0],
                            [0, 0, 4, 0],
                            [5, 6, 7, 1]], np.float64)


def test_transform_point_applies_scale_then_translation_row_vector_convention():
    p = f32([[1, 1, 1], [0, 0, 0], [1, -1, 0.5]])
    out = evaluate(lambda p: call("transform_point", matrix_const(SCALE_TRANSLATE), p),
                   p=(POINT, p))
    np.testing.assert_allclose(out, [[7, 9, 11], [5, 6, 7], [7, 3, 9]], rtol=1e-6)


def test_transform_vector_ignores_translation():
    v = f32([[1, 1, 1], [1, -1, 0.5]])
    out = evaluate(lambda v: call("transform_vector", matrix_const(SCALE_TRANSLATE), v),
                   v=(VECTOR, v))
    np.testing.assert_allclose(out, [[2, 3, 4], [2, -3, 2]], rtol=1e-6)


def test_transform_normal_uses_the_inverse_transpose():
    n = f32([[1, 1, 1]])
    out = evaluate(lambda n: call("transform_normal", matrix_const(SCALE_TRANSLATE), n),
                   n=(NORMAL, n))
    np.testing.assert_allclose(out, [[1 / 2, 1 / 3, 1 / 4]], rtol=1e-6)


@FAST
@given(seed=st.integers(0, 2**31))
def test_transformed_normal_stays_perpendicular_to_transformed_tangents(seed):
    rng = np.random.default_rng(seed)
    m = np.eye(4)
    m[:3, :3] = rng.uniform(-1, 1, (3, 3)) + np.diag([2.0, 3.0, 4.0])  # shear + scale
    m[3, :3] = rng.uniform(-5, 5, 3)
    normal = rng.normal(size=3)
    tangent = np.cross(normal, rng.normal(size=3))  # any vector perpendicular to it
    out = evaluate(lambda n, t: float2(
        call("dot", call("transform_normal", matrix_const(m), n),
             call("transform_vector", matrix_const(m), t)), 0.0),
        n=(NORMAL, f32([normal])), t=(VECTOR, f32([tangent])))
    scale = np.linalg.norm(normal) * np.linalg.norm(tangent) * np.linalg.norm(m) ** 2
    assert abs(out[0, 0]) <= 1e-5 * scale


def test_matrix_inverse_undoes_transform_point():
    m = SCALE_TRANSLATE.copy()
    m[0, 1] = 0.5  # a shear too
    p = f32([[1, 2, 3], [-4, 0.5, 2]])

    def make(p):
        mc = matrix_const(m)
        return call("transform_point", call("matrix_inverse", mc), call("transform_point", mc, p))
    np.testing.assert_allclose(evaluate(make, p=(POINT, p)), p, rtol=1e-5, atol=1e-5)
    inv = evaluate(lambda t: call("matrix_inverse", matrix_const(m)) * t, t=(FLOAT, f32([1.0])))
    np.testing.assert_allclose(inv[0].reshape(4, 4) @ m, np.eye(4), atol=1e-6)


def _samples(seed: int, count: int, salt: int = 7) -> np.ndarray:
    """All `count` samples of sample_2d for one seed, via the interpreter."""
    k = np.arange(count)
    return evaluate(lambda s, k, c: call("sample_2d", call("to_int", s), call("to_int", k),
                                         call("to_int", c), Const(salt, INT)),
                    s=(FLOAT, np.full(count, seed)), k=(FLOAT, k), c=(FLOAT, np.full(count, count)))


@FAST
@given(seed=st.integers(0, 2**20), count=st.integers(1, 24))
def test_sample_2d_puts_one_sample_in_each_stratum_of_the_first_coordinate(seed, count):
    u = _samples(seed, count)
    assert np.all((u >= 0.0) & (u < 1.0))
    strata = np.floor(u[:, 0].astype(np.float64) * count).astype(int)
    assert sorted(strata) == list(range(count))


@FAST
@given(seed=st.integers(0, 2**20), log2_count=st.integers(0, 5))
def test_sample_2d_stratifies_the_second_coordinate_for_power_of_two_counts(seed, log2_count):
    count = 2 ** log2_count
    u = _samples(seed, count)
    strata = np.floor(u[:, 1].astype(np.float64) * count).astype(int)
    assert sorted(strata) == list(range(count))


def test_sample_2d_is_deterministic_and_decorrelated_between_seeds():
    a, b = _samples(12345, 8), _samples(12345, 8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(_samples(12346, 8), a)
    assert not np.array_equal(_samples(12345, 8, salt=8), a)


def test_hash_is_deterministic_32_bit_and_salt_dependent():
    seeds = np.arange(64)

    def run(salt):
        def make(s):
            return call("to_float", call("hash", call("to_int", s), Const(salt, INT)))
        return evaluate(make, s=(FLOAT, seeds))
    h = BUILTINS["hash"].evaluate([seeds, np.int64(3)], [INT, INT])
    assert h.dtype == np.int64 and np.all((h >= 0) & (h < 2**32))
    np.testing.assert_array_equal(h, BUILTINS["hash"].evaluate([seeds, np.int64(3)], [INT, INT]))
    np.testing.assert_array_equal(h, hash_u32(seeds, 3))
    assert len(np.unique(h)) == len(seeds)   # no collisions among 64 consecutive seeds
    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
