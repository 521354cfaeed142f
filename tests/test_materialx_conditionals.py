"""MaterialX conditionals are structured control flow in the shading IR.

docs/architecture.md section 3.2 (front-end 2) and the MaterialX
specification's conditional nodes: ``ifgreater``, ``ifgreatereq`` and
``ifequal`` output ``in1`` when ``value1 > / >= / == value2`` and ``in2``
otherwise (the boolean variants output the comparison itself).  They lower
to an `If` statement assigning one variable in both arms - never to a
``select`` - so the specializing compiler sees the branch and flattens it
when an editable parameter drives the condition (paper section 3.2.1).

Specification tests: the statement shape is read from the built program;
the values each point must take are derived by hand from the comparison
table below.
"""
from __future__ import annotations

import numpy as np
import pytest

from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import run_program
from lightspeed.specialize.ir import (BOOL, COLOR, FLOAT, INT, Assign, CacheRead, Call, Const,
                                      If, Param, VarRef)
from lightspeed.specialize.ir_builder import ProgramBuilder
from lightspeed.specialize.materialx_library import node_definition
from lightspeed.specialize.materialx_nodes import NodeCall, implementation_for
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.specializer import specialize

from literal_primvars import LiteralPrimvars

# value1, value2 per shading point (whole numbers, so integer variants read the
# same), and by hand which points take in1.
VALUE1 = [2.0, 0.0, 1.0, -1.0, 1.0, -3.0]
VALUE2 = [1.0, 0.0, 1.0, 3.0, -1.0, -3.0]
TAKES_IN1 = {
    "ifgreater": [True, False, False, False, True, False],
    "ifgreatereq": [True, True, True, False, True, True],
    "ifequal": [False, True, True, False, False, True],
}
IN1 = (1.0, 2.0, 3.0)
IN2 = (-4.0, 5.0, 0.25)


class PointContext:
    """The least `LoweringContext` a value node needs: the builder."""

    def __init__(self, b: ProgramBuilder):
        self.b = b
        self.diagnostics = Diagnostics()

    def frame(self):
        return Const(1.0, FLOAT)

    def time(self):
        return Const(0.0, FLOAT)


def lower(name: str, inputs: dict, kind: str = "surface"):
    """A program whose output ``out`` is node ``name`` over ``inputs``."""
    definition = node_definition(name)
    b = ProgramBuilder(f"test:{name}", kind, source="/Test")
    outputs = implementation_for(definition)(NodeCall(definition, inputs, {}, PointContext(b),
                                                      "/Test/node"))
    b.output("out", outputs["out"])
    return b.build(), outputs["out"]


def run(program, channels: dict) -> np.ndarray:
    n = len(next(iter(channels.values())))
    points = ShadingPoints(n, {}, ShadingServices(), channels=channels)
    return run_program(program, points)["out"]


def comparison_inputs(value_type, in_type=COLOR, in1=IN1, in2=IN2) -> tuple[dict, dict]:
    inputs = {"value1": CacheRead("v1", value_type), "value2": CacheRead("v2", value_type)}
    dtype = np.int64 if value_type == INT else np.float32
    channels = {"v1": np.asarray(VALUE1, dtype), "v2": np.asarray(VALUE2, dtype)}
    if in_type is not None:
        inputs.update(in1=Const(in1, in_type), in2=Const(in2, in_type))
    return inputs, channels


@pytest.mark.parametrize("name", [
    "ND_ifgreater_float", "ND_ifgreater_color3", "ND_ifgreatereq_vector2I",
    "ND_ifgreatereq_matrix44", "ND_ifequal_integer", "ND_ifequal_color4B",
    "ND_ifgreater_boolean", "ND_ifequal_booleanI"])
def test_each_variant_lowers_to_one_if_assigning_its_result_in_both_arms(name):
    definition = node_definition(name)
    inputs = {}
    for inp in definition.inputs:
        inputs[inp.name] = Param(inp.name, inp.ir_type, 0, f"/Test/node.inputs:{inp.name}")
    program, result = lower(name, inputs)
    ifs = [s for s in program.walk_statements() if isinstance(s, If)]
    assert len(ifs) == 1
    branch = ifs[0]
    op = {"ifgreater": "gt", "ifgreatereq": "ge", "ifequal": "eq"}[definition.category]
    assert isinstance(branch.cond, Call) and branch.cond.op == op
    assert [type(s) for s in branch.then] == [Assign]
    assert [type(s) for s in branch.orelse] == [Assign]
    assert branch.then[0].var is branch.orelse[0].var
    assert isinstance(result, VarRef) and result.var is branch.then[0].var
    assert not any(isinstance(e, Call) and e.op == "select" for e in program.walk_expressions())


@pytest.mark.parametrize("category", sorted(TAKES_IN1))
def test_the_branch_takes_in1_exactly_where_the_comparison_holds(category):
    inputs, channels = comparison_inputs(FLOAT)
    program, _ = lower(f"ND_{category}_color3", inputs)
    want = np.where(np.asarray(TAKES_IN1[category])[:, None], IN1, IN2)
    np.testing.assert_array_equal(run(program, channels), want.astype(np.float32))


@pytest.mark.parametrize("category", sorted(TAKES_IN1))
def test_integer_and_boolean_operands_compare_the_same_way(category):
    inputs, channels = comparison_inputs(INT, FLOAT, 1.0, 0.0)
    program, _ = lower(f"ND_{category}_floatI", inputs)
    np.testing.assert_array_equal(run(program, channels), np.asarray(TAKES_IN1[category], float))
    if category == "ifequal":
        # booleanB: equal truth values (F==F, T==T) take in1.
        b1, b2 = [False, True, True, False], [False, True, False, True]
        inputs = {"value1": CacheRead("v1", BOOL), "value2": CacheRead("v2", BOOL),
                  "in1": Const(7, INT), "in2": Const(-2, INT)}
        program, _ = lower("ND_ifequal_integerB", inputs)
        got = run(program, {"v1": np.asarray(b1), "v2": np.asarray(b2)})
        np.testing.assert_array_equal(got, [7, 7, -2, -2])


@pytest.mark.parametrize("category", sorted(TAKES_IN1))
def test_boolean_outputs_are_the_comparison_itself(category):
    inputs, channels = comparison_inputs(FLOAT, None)
    program, _ = lower(f"ND_{category}_boolean", inputs)
    np.testing.assert_array_equal(run(program, channels), TAKES_IN1[category])


def test_an_editable_value_makes_the_branch_dynamic_and_each_edit_picks_its_arm():
    # in1/in2 vary per point (primvars, cached); value1 is the editable switch.
    rng = np.random.default_rng(7)
    n = 12
    c1, c2 = rng.uniform(0, 1, (n, 3)), rng.uniform(0, 1, (n, 3))
    path = "/Looks/M/Switch.inputs:value1"
    b = ProgramBuilder("test:switch", "surface", source="/Looks/M")
    definition = node_definition("ND_ifgreater_color3")
    inputs = {"value1": b.param("switch", FLOAT, 0.0, path), "value2": Const(0.5, FLOAT),
              "in1": b.primvar("c1", COLOR, IN1), "in2": b.primvar("c2", COLOR, IN2)}
    out = implementation_for(definition)(NodeCall(definition, inputs, {}, PointContext(b)))
    b.output("Ci", out["out"])
    program = b.build()

    sp = specialize(program, [path])
    assert sp.stats.dynamic_conditionals == 1
    points = ShadingPoints(n, {}, ShadingServices(), LiteralPrimvars(c1=c1, c2=c2))
    cache = run_program(sp.static, points)
    dynamic_points = ShadingPoints(n, {}, ShadingServices(), channels=cache)
    uniform = next(iter(sp.parameters.values()))[0]
    for switch, want in ((1.0, c1), (0.5, c2), (-2.0, c2), (0.75, c1)):
        got = run_program(sp.dynamic, dynamic_points, bindings={uniform: switch})["Ci"]
        np.testing.assert_allclose(got, want, rtol=1e-7)
