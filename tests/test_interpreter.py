"""The numpy interpreter of the shading IR (docs/architecture.md sections 3.2 and 5.1).

Specification tests over literal shading points (`ShadingPoints` with literal
arrays, the real context): masked control flow, loops with per-lane break and
continue, the light loop driven by small hand-written light programs, light
groups, chunking, memoization with lane coverage, forward-mode derivatives
for texture footprints, non-finite reporting and output defaults.  Expected
values are derived in each test by hand or with plain numpy / Python loops.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from lightspeed.specialize.builtins import BUILTINS
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir import COLOR, FLOAT, FLOAT2, FLOAT4, INT, Const, Program, call
from lightspeed.specialize.ir_builder import (ProgramBuilder, color, dot, float2, normalize,
                                              point, vector, vmax)
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

FAST = settings(max_examples=20, deadline=None)


# --------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------

class ArrayPrimvars:
    """A PrimvarSource over literal arrays: values, optional per-point
    `found` masks, screen-space derivatives and surface tangents."""

    def __init__(self, values: dict[str, np.ndarray],
                 derivatives: dict[tuple[str, int], np.ndarray] | None = None,
                 found: dict[str, np.ndarray] | None = None):
        self.values = {k: np.asarray(v, np.float32) for k, v in values.items()}
        self.derivatives = derivatives or {}
        self.found = found or {}

    def primvar(self, name: str, width: int):
        v = self.values.get(name)
        if v is None:
            return None
        return v, self.found.get(name, np.ones(len(v), bool))

    def primvar_derivative(self, name: str, width: int, axis: int):
        d = self.derivatives.get((name, axis))
        return None if d is None else np.asarray(d, np.float32)

    def surface_tangent(self, varname: str, axis: int) -> np.ndarray:
        n = len(next(iter(self.values.values())))
        return np.zeros((n, 3), np.float32)


def make_points(n: int, *, P=None, N=None, services: ShadingServices | None = None,
                primvars=None, prim_id=None) -> ShadingPoints:
    rng = np.random.default_rng(n)
    up = np.tile(np.float32([0, 0, 1]), (n, 1))
    globals_ = {
        "P": np.asarray(rng.uniform(-1, 1, (n, 3)) if P is None else P, np.float32),
        "N": up if N is None else np.asarray(N, np.float32),
        "Ng": up, "I": -up,
        "time": np.zeros(n, np.float32),
        "seed": np.arange(n, dtype=np.int64) * 7919,
        "prim_id": np.arange(n, dtype=np.int64) if prim_id is None else np.asarray(prim_id),
    }
    return ShadingPoints(n, globals_, services or ShadingServices(), primvars)


def make_light(name: str = "light", shadowed: bool = False) -> Program:
    """A light whose sample k of K at a point P gives
    Cl = (power (k + 1), power (1 + P.x), light_index) and L = +Z;
    optionally times shadow(P, (0, 0, 10), light_index)."""
    b = ProgramBuilder(name, "light")
    power = b.param("power", FLOAT, 1.0)
    k = call("to_float", b.global_("light_sample"))
    index = b.global_("light_index")
    cl = color(power * (k + 1.0), power * (1.0 + b.global_("P").x), call("to_float", index))
    if shadowed:
        cl = cl * call("shadow", b.global_("P"), point(0.0, 0.0, 10.0), index)
    b.output("L", vector(0.0, 0.0, 1.0))
    b.output("Cl", cl)
    b.output("light_diffuse", 1.0)
    b.output("light_specular", 1.0)
    return b.build()


def light_cl(power: float, k: int, index: int, P: np.ndarray) -> np.ndarray:
    """make_light's Cl for sample k at points P, in numpy."""
    n = len(P)
    return np.stack([np.full(n, power * (k + 1.0)), power * (1.0 + P[:, 0].astype(np.float64)),
                     np.full(n, float(index))], -1)


def lights_for(powers_and_samples, shadowed: bool = False) -> list[LightInstance]:
    return [LightInstance(make_light(f"light{i}", shadowed), {"power": p}, k, i)
            for i, (p, k) in enumerate(powers_and_samples)]


def png(path, rgba_rows) -> str:
    Image.fromarray(np.asarray(rgba_rows, np.uint8), "RGBA").save(path)
    return str(path)


class TextureProbe:
    """A ShadingContext that delegates to a ShadingPoints view and records
    every texture lookup: the lanes (by prim id), st and the footprint."""

    def __init__(self, inner: ShadingPoints, log: list):
        self.inner, self.log, self.size = inner, log, inner.size

    def subset(self, index):
        return TextureProbe(self.inner.subset(index), self.log)

    def texture(self, file, st_, dst_dx, dst_dy, wrap_s, wrap_t, color_space):
        self.log.append({"lanes": self.inner.global_value("prim_id").copy(),
                         "st": np.array(st_), "dx": np.array(dst_dx), "dy": np.array(dst_dy)})
        return self.inner.texture(file, st_, dst_dx, dst_dy, wrap_s, wrap_t, color_space)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def texture_rgb(file: str, st_expr):
    return call("xyz", call("texture", file, st_expr, "clamp", "clamp", "raw",
                            Const((0.0, 0.0, 0.0, 0.0), FLOAT4)))


# --------------------------------------------------------------------------
# If / else under masks
# --------------------------------------------------------------------------

@FAST
@given(seed=st.integers(0, 2**31), n=st.integers(1, 30))
def test_masked_if_else_equals_numpy_where(seed, n):
    rng = np.random.default_rng(seed)
    a, bb, c = (rng.uniform(-2, 2, n).astype(np.float32) for _ in range(3))
    b = ProgramBuilder("t", "surface")
    ra, rb, rc = (b.primvar(k, FLOAT, 0.0) for k in "abc")
    x = b.var("x", ra)
    with b.if_(rc > 0.0):
        b.set(x, rb * 2.0)
    with b.else_():
        b.set(x, x - 1.0)
    b.output("out", x)
    out = run_program(b.build(), make_points(n, primvars=ArrayPrimvars({"a": a, "b": bb, "c": c})))
    expected = np.where(c > 0, bb * np.float32(2), a - np.float32(1))
    np.testing.assert_array_equal(out["out"], expected)


@FAST
@given(seed=st.integers(0, 2**31), n=st.integers(1, 30))
def test_nested_ifs_equal_numpy_select(seed, n):
    rng = np.random.default_rng(seed)
    a, c = (rng.uniform(-2, 2, n).astype(np.float32) for _ in range(2))
    b = ProgramBuilder("t", "surface")
    ra, rc = b.primvar("a", FLOAT, 0.0), b.primvar("c", FLOAT, 0.0)
    x = b.var("x", 0.0)
    with b.if_(ra > 0.0):
        with b.if_(rc > 0.0):
            b.set(x, 1.0)
        with b.else_():
            b.set(x, 2.0)
    with b.else_():
        with b.if_(rc > 1.0):
            b.set(x, 3.0)
    b.output("out", x)
    out = run_program(b.build(), make_points(n, primvars=ArrayPrimvars({"a": a, "c": c})))
    expected = np.select([(a > 0) & (c > 0), (a > 0), (c > 1)], [1.0, 2.0, 3.0], 0.0)
    np.testing.assert_array_equal(out["out"], expected)


def test_lanes_a_branch_does_not_take_keep_their_old_values():
    b = ProgramBuilder("t", "surface")
    P = b.global_("P")
    x = b.var("x", color(P.x, P.y, P.z))
    with b.if_(P.x > 0.0):
        b.set(x, color(9.0, 9.0, 9.0))
    b.output("Ci", x)
    Pv = np.float32([[1, 2, 3], [-1, -2, -3], [0.5, 0, 0], [-0.5, 7, 8]])
    out = run_program(b.build(), make_points(4, P=Pv))["Ci"]
    np.testing.assert_array_equal(out, np.where(Pv[:, :1] > 0, 9.0, Pv))


def test_variable_first_assigned_inside_a_branch_is_zero_elsewhere():
    b = ProgramBuilder("t", "surface")
    P = b.global_("P")
    with b.if_(P.x > 0.0):
        y = b.var("y", P.y + 10.0)
    b.output("out", y)
    Pv = np.float32([[1, 2, 0], [-1, 3, 0], [2, 4, 0]])
    out = run_program(b.build(), make_points(3, P=Pv))["out"]
    np.testing.assert_array_equal(out, [12.0, 0.0, 14.0])


def test_branch_guarding_a_division_by_zero_leaves_no_non_finite_value():
    b = ProgramBuilder("t", "surface")
    x = b.primvar("x", FLOAT, 0.0)
    r = b.var("r", 0.0)
    with b.if_(x != 0.0):
        b.set(r, 1.0 / x)
    b.output("Ci", color(r, call("log", x) * 0.0, 0.0))
    diag = Diagnostics()
    xs = np.float32([0.0, 2.0, 0.0, -4.0])
    out = run_program(b.build(), make_points(4, primvars=ArrayPrimvars({"x": xs})),
                      diagnostics=diag)["Ci"]
    np.testing.assert_array_equal(out[:, 0], [0.0, 0.5, 0.0, -0.25])
    assert np.isfinite(out).all()
    assert diag.by_category("non-finite") == []


# --------------------------------------------------------------------------
# For / While with per-lane break and continue
# --------------------------------------------------------------------------

def test_for_loop_runs_its_static_range_with_an_int_loop_variable():
    b = ProgramBuilder("t", "surface")
    total = b.var("total", 0.0)
    with b.for_range("i", 2, 6) as i:
        assert i.type == INT
        b.set(total, total + call("to_float", i.ref()))
    b.output("out", total)
    out = run_program(b.build(), make_points(3))["out"]
    np.testing.assert_array_equal(out, [2 + 3 + 4 + 5] * 3)


def test_for_break_stops_each_lane_at_its_own_iteration():
    limits = np.float32([0, 1, 3, 7, 20])
    b = ProgramBuilder("t", "surface")
    limit = b.primvar("limit", FLOAT, 0.0)
    count = b.var("count", 0.0)
    with b.for_range("i", 0, 10) as i:
        with b.if_(call("to_float", i.ref()) >= limit):
            b.break_()
        b.set(count, count + 1.0)
    b.output("out", count)
    out = run_program(b.build(), make_points(5, primvars=ArrayPrimvars({"limit": limits})))
    np.testing.assert_array_equal(out["out"], np.minimum(limits, 10))


def test_for_continue_skips_the_rest_of_the_body_per_lane():
    flags = np.float32([1, 0, 1, 0])
    b = ProgramBuilder("t", "surface")
    flag = b.primvar("flag", FLOAT, 0.0)
    total = b.var("total", 0.0)
    with b.for_range("i", 0, 6) as i:
        fi = call("to_float", i.ref())
        with b.if_((call("mod", fi, 2.0) > 0.5) & (flag > 0.5)):
            b.continue_()
        b.set(total, total + fi)
    b.output("out", total)
    out = run_program(b.build(), make_points(4, primvars=ArrayPrimvars({"flag": flags})))
    expected = [sum(i for i in range(6) if not (i % 2 == 1 and f)) for f in flags]
    np.testing.assert_array_equal(out["out"], expected)


def test_break_in_an_inner_loop_only_leaves_the_inner_loop():
    offsets = np.float32([0, 1, 2])
    b = ProgramBuilder("t", "surface")
    offset = b.primvar("offset", FLOAT, 0.0)
    count = b.var("count", 0.0)
    with b.for_range("i", 0, 4) as i:
        with b.for_range("j", 0, 10) as j:
            with b.if_(call("to_float", j.ref()) >= call("to_float", i.ref()) + offset):
                b.break_()
            b.set(count, count + 1.0)
        b.set(count, count + 100.0)
    b.output("out", count)
    out = run_program(b.build(), make_points(3, primvars=ArrayPrimvars({"offset": offsets})))
    expected = [sum(min(i + o, 10) for i in range(4)) + 400 for o in offsets]
    np.testing.assert_array_equal(out["out"], expected)


def _halving_program(max_iterations: int) -> Program:
    b = ProgramBuilder("halve", "surface")
    v = b.var("v", b.primvar("v0", FLOAT, 0.0))
    steps = b.var("steps", 0.0)
    with b.while_(v >= 1.0, max_iterations):
        b.set(v, v / 2.0)
        b.set(steps, steps + 1.0)
    b.output("out", steps)
    return b.build()


def _python_halving(v: float, bound: int) -> int:
    steps = 0
    while v >= 1.0 and steps < bound:
        v /= 2.0
        steps += 1
    return steps


def test_while_runs_each_lane_until_its_condition_fails():
    v0 = np.float32([0.5, 1.0, 3.0, 100.0, 1000.0])
    diag = Diagnostics()
    out = run_program(_halving_program(50), make_points(5, primvars=ArrayPrimvars({"v0": v0})),
                      diagnostics=diag)
    np.testing.assert_array_equal(out["out"], [_python_halving(float(v), 50) for v in v0])
    assert diag.by_category("loop-bound") == []


def test_while_that_hits_its_bound_stops_there_and_warns_loop_bound():
    v0 = np.float32([0.5, 3.0, 1000.0])   # 1000 needs 10 halvings
    diag = Diagnostics()
    out = run_program(_halving_program(4), make_points(3, primvars=ArrayPrimvars({"v0": v0})),
                      diagnostics=diag)
    np.testing.assert_array_equal(out["out"], [_python_halving(float(v), 4) for v in v0])
    assert len(diag.by_category("loop-bound")) == 1


def test_while_finishing_exactly_at_its_bound_does_not_warn():
    v0 = np.float32([8.0, 2.0])   # 8 -> 4 -> 2 -> 1 -> 0.5: exactly 4 iterations
    diag = Diagnostics()
    out = run_program(_halving_program(4), make_points(2, primvars=ArrayPrimvars({"v0": v0})),
                      diagnostics=diag)
    np.testing.assert_array_equal(out["out"], [4, 2])
    assert diag.by_category("loop-bound") == []


def test_while_break_stops_a_lane_before_its_condition_fails():
    caps = np.float32([1, 2, 100])
    b = ProgramBuilder("t", "surface")
    cap = b.primvar("cap", FLOAT, 0.0)
    v = b.var("v", 0.0)
    with b.while_(v < 5.0, 20):
        b.set(v, v + 1.0)
        with b.if_(v >= cap):
            b.break_()
    b.output("out", v)
    diag = Diagnostics()
    out = run_program(b.build(), make_points(3, primvars=ArrayPrimvars({"cap": caps})),
                      diagnostics=diag)
    np.testing.assert_array_equal(out["out"], [1, 2, 5])
    assert diag.by_category("loop-bound") == []


# --------------------------------------------------------------------------
# The light loop
# --------------------------------------------------------------------------

def _accumulating_surface() -> Program:
    """Ci = sum of Cl over every light sample; count = number of samples."""
    b = ProgramBuilder("acc", "surface")
    acc = b.var("acc", color(0.0))
    count = b.var("count", 0.0)
    with b.illuminance():
        b.set(acc, acc + b.light("Cl"))
        b.set(count, count + 1.0)
    b.output("Ci", acc)
    b.output("count", count)
    return b.build()


def test_illuminance_visits_every_sample_of_every_light():
    spec = [(1.0, 3), (0.5, 1), (2.0, 4)]
    ctx = make_points(5)
    P = ctx.global_value("P")
    out = run_program(_accumulating_surface(), ctx, lights=lights_for(spec))
    expected = sum(light_cl(p, k, i, P) for i, (p, samples) in enumerate(spec)
                   for k in range(samples))
    np.testing.assert_allclose(out["Ci"], expected, rtol=1e-6)
    np.testing.assert_array_equal(out["count"], [3 + 1 + 4] * 5)


def test_light_link_mask_excludes_unlinked_lanes_from_that_light():
    prim = np.array([0, 1, 2, 0, 1, 2])
    links = {1: np.array([True, False, True])}   # light 1 does not light prim 1
    ctx = make_points(6, prim_id=prim, services=ShadingServices(light_links=links))
    P = ctx.global_value("P")
    out = run_program(_accumulating_surface(), ctx, lights=lights_for([(1.0, 2), (3.0, 2)]))
    light0 = light_cl(1.0, 0, 0, P) + light_cl(1.0, 1, 0, P)
    light1 = light_cl(3.0, 0, 1, P) + light_cl(3.0, 1, 1, P)
    linked = links[1][prim][:, None]
    np.testing.assert_allclose(out["Ci"], light0 + np.where(linked, light1, 0.0), rtol=1e-6)
    np.testing.assert_array_equal(out["count"], np.where(prim == 1, 2, 4))


def test_break_inside_illuminance_ends_the_current_lights_samples_per_lane():
    thresholds = np.float32([0.5, 2.5, 100.0, 4.5])
    b = ProgramBuilder("t", "surface")
    thr = b.primvar("thr", FLOAT, 0.0)
    acc = b.var("acc", 0.0)
    with b.illuminance():
        b.set(acc, acc + b.light("Cl").x)
        with b.if_(acc > thr):
            b.break_()
    b.output("out", acc)
    spec = [(1.0, 4), (0.25, 3)]
    out = run_program(b.build(), make_points(4, primvars=ArrayPrimvars({"thr": thresholds})),
                      lights=lights_for(spec))
    expected = []
    for t in thresholds:
        a = 0.0
        for power, samples in spec:
            for k in range(samples):
                a += power * (k + 1)
                if a > t:
                    break
        expected.append(a)
    np.testing.assert_allclose(out["out"], expected, rtol=1e-6)


def test_light_programs_and_their_shadow_rays_run_only_on_lit_lanes():
    traced = []

    def shadow(points, p, p_light, light_index):
        traced.append((light_index, np.sort(points.global_value("prim_id"))))
        return np.full(points.size, 0.5, np.float32)

    prim = np.arange(6)
    links = {1: np.array([True, True, True, False, True, True])}
    P = np.float32([[1, 0, 0], [-1, 0, 0], [2, 0, 0], [3, 0, 0], [-2, 0, 0], [0.5, 0, 0]])
    ctx = make_points(6, P=P, prim_id=prim,
                      services=ShadingServices(shadow=shadow, light_links=links))
    b = ProgramBuilder("t", "surface")
    acc = b.var("acc", color(0.0))
    with b.if_(b.global_("P").x > 0.0):
        with b.illuminance():
            b.set(acc, acc + b.light("Cl"))
    b.output("Ci", acc)
    out = run_program(b.build(), ctx, lights=lights_for([(1.0, 2), (1.0, 3)], shadowed=True))
    active = P[:, 0] > 0
    assert [t[0] for t in traced] == [0, 1]
    np.testing.assert_array_equal(traced[0][1], np.repeat(prim[active], 2))
    np.testing.assert_array_equal(traced[1][1], np.repeat(prim[active & links[1]], 3))
    full = (sum(light_cl(1.0, k, 0, P) for k in range(2))
            + np.where(links[1][:, None], sum(light_cl(1.0, k, 1, P) for k in range(3)), 0.0))
    np.testing.assert_allclose(out["Ci"], np.where(active[:, None], 0.5 * full, 0.0), rtol=1e-6)


# --------------------------------------------------------------------------
# Light groups
# --------------------------------------------------------------------------

def _lambert_surface() -> Program:
    """Additive: Ci = emission + sum Cl * light_diffuse * max(0, N.L)."""
    b = ProgramBuilder("lambert", "surface")
    acc = b.var("acc", color(0.25, 0.5, 0.75))
    n = normalize(b.global_("N"))
    with b.illuminance():
        b.set(acc, acc + b.light("Cl") * (b.light("light_diffuse")
                                          * vmax(dot(n, b.light("L")), 0.0)))
    b.output("Ci", acc)
    return b.build()


def _max_surface(nested: bool = False) -> Program:
    """Not additive: Ci = the largest Cl.y over the light samples (times 2,
    after the loop), optionally with the light loop inside an If."""
    b = ProgramBuilder("max", "surface")
    m = b.var("m", 0.0)
    P = b.global_("P")

    def loop():
        with b.illuminance():
            b.set(m, vmax(m, b.light("Cl").y))
    if nested:
        with b.if_(P.y > 0.0):
            loop()
    else:
        loop()
    b.output("Ci", color(m * 2.0, m, 0.0))
    return b.build()


def _assert_outputs_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-6, atol=1e-7, err_msg=name)


SPEC = [(1.0, 2), (0.5, 3), (2.0, 1)]


def test_light_groups_of_an_additive_shader_sum_to_all():
    ctx = make_points(7, N=np.tile(np.float32([0, 0.6, 0.8]), (7, 1)))
    groups = run_program(_lambert_surface(), ctx, lights=lights_for(SPEC), light_groups=True)
    assert set(groups) == {"all", "none", 0, 1, 2}
    none = groups["none"]["Ci"]
    total = none + sum(groups[i]["Ci"] - none for i in range(3))
    np.testing.assert_allclose(groups["all"]["Ci"], total, rtol=1e-6)
    np.testing.assert_allclose(none, np.tile([0.25, 0.5, 0.75], (7, 1)))


def test_light_group_none_equals_a_run_without_lights():
    ctx = make_points(5)
    groups = run_program(_max_surface(), ctx, lights=lights_for(SPEC), light_groups=True)
    _assert_outputs_equal(groups["none"], run_program(_max_surface(), ctx, lights=[]))
    _assert_outputs_equal(groups["all"], run_program(_max_surface(), ctx, lights=lights_for(SPEC)))


def test_light_group_of_a_non_additive_shader_equals_running_that_light_alone():
    ctx = make_points(6)
    lights = lights_for(SPEC)
    groups = run_program(_max_surface(), ctx, lights=lights, light_groups=True)
    P = ctx.global_value("P")
    for light in lights:
        alone = run_program(_max_surface(), ctx, lights=[light])
        _assert_outputs_equal(groups[light.index], alone)
        power = SPEC[light.index][0]
        expected_m = np.maximum(0.0, power * (1.0 + P[:, 0]))   # Cl.y is the same each sample
        np.testing.assert_allclose(alone["Ci"][:, 1], expected_m, rtol=1e-6)
    # max is not additive: all != none + sum of differences in general
    assert not np.allclose(groups["all"]["Ci"], sum(groups[i]["Ci"] for i in range(3)))


def test_light_groups_with_a_light_loop_nested_in_an_if_are_exact():
    ctx = make_points(8)
    lights = lights_for(SPEC)
    program = _max_surface(nested=True)
    assert not program.top_level_light_loops_only()
    groups = run_program(program, ctx, lights=lights, light_groups=True)
    for light in lights:
        _assert_outputs_equal(groups[light.index], run_program(program, ctx, lights=[light]))
    _assert_outputs_equal(groups["none"], run_program(program, ctx, lights=[]))
    _assert_outputs_equal(groups["all"], run_program(program, ctx, lights=lights))


def test_light_groups_respect_light_links():
    prim = np.array([0, 1, 0, 1])
    links = {0: np.array([False, True])}
    ctx = make_points(4, prim_id=prim, services=ShadingServices(light_links=links))
    lights = lights_for(SPEC)
    groups = run_program(_max_surface(), ctx, lights=lights, light_groups=True)
    for light in lights:
        _assert_outputs_equal(groups[light.index], run_program(_max_surface(), ctx, lights=[light]))
    np.testing.assert_array_equal(groups[0]["Ci"][prim == 0], 0.0)


def test_light_groups_of_a_program_without_light_loop_are_all_the_same():
    b = ProgramBuilder("flat", "surface")
    b.output("Ci", color(0.5))
    groups = run_program(b.build(), make_points(3), lights=lights_for(SPEC), light_groups=True)
    for config in ("none", 0, 1, 2):
        _assert_outputs_equal(groups[config], groups["all"])


def test_light_groups_with_two_top_level_light_loops_equal_each_light_alone():
    b = ProgramBuilder("two_loops", "surface")
    m = b.var("m", 0.0)
    with b.illuminance():
        b.set(m, vmax(m, b.light("Cl").y))
    s = b.var("s", 0.0)
    with b.illuminance():
        b.set(s, s + b.light("Cl").x * m)   # reads the first loop's result
    b.output("Ci", color(m, s, 0.0))
    program = b.build()
    ctx = make_points(5)
    lights = lights_for(SPEC)
    groups = run_program(program, ctx, lights=lights, light_groups=True)
    for light in lights:
        _assert_outputs_equal(groups[light.index], run_program(program, ctx, lights=[light]))


def test_light_groups_evaluate_each_light_and_its_shadow_rays_once():
    traced = []

    def shadow(points, p, p_light, light_index):
        traced.append(light_index)
        return np.ones(points.size, np.float32)
    ctx = make_points(5, services=ShadingServices(shadow=shadow))
    run_program(_max_surface(), ctx, lights=lights_for(SPEC, shadowed=True), light_groups=True)
    assert traced == [0, 1, 2]


@pytest.mark.parametrize("control", ["break_", "continue_"])
def test_light_groups_with_loop_control_in_the_light_loop_equal_each_light_alone(control):
    b = ProgramBuilder("t", "surface")
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        b.set(acc, acc + b.light("Cl"))
        getattr(b, control)()
    b.output("Ci", acc)
    program = b.build()
    ctx = make_points(4)
    lights = lights_for(SPEC)
    groups = run_program(program, ctx, lights=lights, light_groups=True)
    for light in lights:
        _assert_outputs_equal(groups[light.index], run_program(program, ctx, lights=[light]))


# --------------------------------------------------------------------------
# Chunking
# --------------------------------------------------------------------------

def _busy_surface() -> Program:
    """Branches, a loop with per-lane break, a light loop with continue and
    a shadowed light, a primvar read and partially assigned outputs."""
    b = ProgramBuilder("busy", "surface")
    P = b.global_("P")
    w = b.primvar("w", FLOAT, 0.5)
    x = b.var("x", 0.0)
    with b.if_(P.x > 0.0):
        b.set(x, P.x * 2.0 + w)
    with b.else_():
        b.set(x, -P.y)
    with b.for_range("i", 0, 5) as i:
        with b.if_(x > call("to_float", i.ref()) * 0.5):
            b.break_()
        b.set(x, x + 0.25)
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        with b.if_(b.light("Cl").y > 1.5):
            b.continue_()
        b.set(acc, acc + b.light("Cl") * vmax(dot(b.global_("N"), b.light("L")), 0.0))
    b.output("Ci", acc + color(x))
    with b.if_(P.z > 0.0):
        b.output("Oi", color(w))
    return b.build()


def _shadow_by_prim(points, p, p_light, light_index):
    ids = points.global_value("prim_id")
    return (0.25 + 0.75 * ((ids + light_index) % 3 == 0)).astype(np.float32)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 25), groups=st.booleans())
def test_results_do_not_depend_on_chunk_size(seed, n, groups):
    rng = np.random.default_rng(seed)
    prim = rng.integers(0, 4, n)
    services = ShadingServices(shadow=_shadow_by_prim,
                               light_links={1: np.array([True, False, True, True])})
    primvars = ArrayPrimvars({"w": rng.uniform(0, 1, n)},
                             found={"w": rng.uniform(size=n) > 0.3})
    ctx = make_points(n, P=rng.uniform(-1, 1, (n, 3)), prim_id=prim, services=services,
                      primvars=primvars)
    lights = lights_for([(1.0, 3), (0.7, 2)], shadowed=True)
    runs = [run_program(_busy_surface(), ctx, lights=lights, light_groups=groups, chunk_size=c)
            for c in (1, 7, 1000)]
    configs = runs[0] if groups else {"all": runs[0]}
    for other in runs[1:]:
        other = other if groups else {"all": other}
        assert other.keys() == configs.keys()
        for config in configs:
            for name, value in configs[config].items():
                np.testing.assert_array_equal(other[config][name], value)


def test_an_empty_batch_gives_empty_outputs_for_every_configuration():
    groups = run_program(_max_surface(), make_points(0), lights=lights_for(SPEC),
                         light_groups=True)
    assert set(groups) == {"all", "none", 0, 1, 2}
    for outputs in groups.values():
        assert outputs["Ci"].shape == (0, 3)


# --------------------------------------------------------------------------
# Memoization of pure expressions, with lane coverage
# --------------------------------------------------------------------------

def _shadow_recorder(calls: list):
    def shadow(points, p, p_light, light_index):
        ids = points.global_value("prim_id")
        calls.append(ids.copy())
        return (0.1 * ids + 0.05).astype(np.float32)
    return shadow


def _branch_then_all_program():
    """x = shadow(...) for P.x < 2 only; y = the *same* node for every lane."""
    b = ProgramBuilder("memo", "surface")
    P = b.global_("P")
    shadow = call("shadow", P, point(0.0, 0.0, 1.0), Const(0, INT))
    x = b.var("x", 0.0)
    with b.if_(P.x < 2.0):
        b.set(x, shadow)
    y = b.var("y", shadow * 2.0)
    b.output("Ci", color(x, y, 0.0))
    return b.build()


def _lane_points(n: int, services: ShadingServices) -> ShadingPoints:
    P = np.zeros((n, 3), np.float32)
    P[:, 0] = np.arange(n)
    return make_points(n, P=P, services=services)


def test_renderer_builtin_inside_an_if_runs_only_on_the_active_lanes():
    calls: list = []
    ctx = _lane_points(6, ShadingServices(shadow=_shadow_recorder(calls)))
    b = ProgramBuilder("t", "surface")
    P = b.global_("P")
    x = b.var("x", 0.0)
    with b.if_(P.x < 2.0):
        b.set(x, call("shadow", P, point(0.0, 0.0, 1.0), Const(0, INT)))
    b.output("out", x)
    out = run_program(b.build(), ctx)["out"]
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0], [0, 1])
    np.testing.assert_allclose(out, [0.05, 0.15, 0, 0, 0, 0], rtol=1e-6)


def test_memoized_expression_reused_under_a_larger_mask_is_correct_on_every_lane():
    calls: list = []
    ctx = _lane_points(6, ShadingServices(shadow=_shadow_recorder(calls)))
    out = run_program(_branch_then_all_program(), ctx)["Ci"]
    ids = np.arange(6)
    expected_shadow = 0.1 * ids + 0.05
    np.testing.assert_allclose(out[:, 0], np.where(ids < 2, expected_shadow, 0.0), rtol=1e-6)
    np.testing.assert_allclose(out[:, 1], 2.0 * expected_shadow, rtol=1e-6)
    assert set(np.concatenate(calls)) == set(ids)   # every lane was traced at some point


def test_memoized_expression_reused_under_a_smaller_mask_is_not_recomputed():
    calls: list = []
    ctx = _lane_points(6, ShadingServices(shadow=_shadow_recorder(calls)))
    b = ProgramBuilder("t", "surface")
    P = b.global_("P")
    shadow = call("shadow", P, point(0.0, 0.0, 1.0), Const(0, INT))
    y = b.var("y", shadow)
    with b.if_(P.x < 2.0):
        b.set(y, shadow * 3.0)
    b.output("out", y)
    out = run_program(b.build(), ctx)["out"]
    assert len(calls) == 1 and len(calls[0]) == 6
    ids = np.arange(6)
    np.testing.assert_allclose(out, np.where(ids < 2, 3.0, 1.0) * (0.1 * ids + 0.05), rtol=1e-6)


def test_memoized_expression_under_a_larger_mask_only_traces_the_missing_lanes():
    calls: list = []
    ctx = _lane_points(6, ShadingServices(shadow=_shadow_recorder(calls)))
    run_program(_branch_then_all_program(), ctx)
    assert [list(c) for c in calls] == [[0, 1], [2, 3, 4, 5]]


def test_texture_lookup_in_a_branch_and_again_for_all_lanes(tmp_path):
    # 2 x 2 RGBA texture, raw values; row 0 is the top (t = 1).
    texels = np.array([[[255, 0, 0, 255], [0, 255, 0, 255]],
                       [[0, 0, 255, 255], [255, 255, 255, 255]]], np.uint8)
    file = png(tmp_path / "quad.png", texels)
    # Texel centres: (i + 0.5) / 2, t = 1 - (j + 0.5) / 2.
    st_values = np.float32([[0.25, 0.75], [0.75, 0.75], [0.25, 0.25], [0.75, 0.25]])
    expected = np.float32([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    log: list = []
    ctx = TextureProbe(make_points(4, primvars=ArrayPrimvars({"st": st_values})), log)
    b = ProgramBuilder("t", "surface")
    texel = texture_rgb(file, b.primvar("st", FLOAT2, (0.0, 0.0)))
    first = b.var("first", Const((0.0, 0.0, 0.0), texel.type))
    with b.if_(b.primvar("st", FLOAT2, (0.0, 0.0)).x < 0.5):
        b.set(first, texel)
    b.output("first", first)
    b.output("again", texel)
    out = run_program(b.build(), ctx)
    left = st_values[:, 0] < 0.5
    np.testing.assert_array_equal(log[0]["lanes"], np.nonzero(left)[0])
    np.testing.assert_allclose(out["first"], np.where(left[:, None], expected, 0.0), atol=1e-6)
    np.testing.assert_allclose(out["again"], expected, atol=1e-6)


# --------------------------------------------------------------------------
# Forward-mode derivatives (texture footprints)
# --------------------------------------------------------------------------

def _footprint_run(tmp_path, make_st, st_values, dst_dx, dst_dy, found=None, bindings=None):
    """Run Ci = texture(make_st(st primvar)) and return the recorded lookups."""
    file = png(tmp_path / "grey.png", np.full((4, 4, 4), 128, np.uint8))
    primvars = ArrayPrimvars({"st": st_values}, {("st", 0): dst_dx, ("st", 1): dst_dy},
                             None if found is None else {"st": found})
    log: list = []
    ctx = TextureProbe(make_points(len(st_values), primvars=primvars), log)
    b = ProgramBuilder("t", "surface")
    st_expr = make_st(b, b.primvar("st", FLOAT2, (0.0, 0.0)))
    b.output("Ci", call("to_color", texture_rgb(file, st_expr)))
    diag = Diagnostics()
    run_program(b.build(), ctx, bindings=bindings or {}, diagnostics=diag)
    return log, diag


@FAST
@given(seed=st.integers(0, 2**31), angle=st.floats(-180, 180),
       sx=st.floats(0.1, 4), sy=st.floats(-4, -0.1))
def test_footprint_of_an_affine_map_of_a_primvar_matches_the_analytic_jacobian(
        tmp_path_factory, seed, angle, sx, sy):
    rng = np.random.default_rng(seed)
    n = 5
    st_values, dx, dy = (rng.uniform(-1, 1, (n, 2)).astype(np.float32) for _ in range(3))

    def transform_2d(b, st_in):   # UsdTransform2d: in * scale, rotated, translated
        scale = b.param("scale", FLOAT2, (1.0, 1.0))
        rotation = call("radians", b.param("rotation", FLOAT, 0.0))
        c, s = call("cos", rotation), call("sin", rotation)
        scaled = st_in * scale
        return float2(scaled[0] * c - scaled[1] * s,
                      scaled[0] * s + scaled[1] * c) + b.param("translation", FLOAT2, (0.0, 0.0))
    log, diag = _footprint_run(tmp_path_factory.mktemp("fp"), transform_2d, st_values, dx, dy,
                               bindings={"scale": (sx, sy), "rotation": angle,
                                         "translation": (0.3, -2.0)})
    theta = math.radians(angle)
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    jac = rot @ np.diag([sx, sy])
    (lookup,) = log
    np.testing.assert_allclose(lookup["st"], st_values @ jac.T + [0.3, -2.0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(lookup["dx"], dx @ jac.T, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(lookup["dy"], dy @ jac.T, rtol=1e-5, atol=1e-5)
    assert diag.by_category("derivative") == []


def test_footprint_is_zero_where_the_primvar_is_missing(tmp_path):
    st_values = np.float32([[0.1, 0.2], [0.3, 0.4]])
    d = np.float32([[0.5, 0.25], [0.5, 0.25]])
    log, _ = _footprint_run(tmp_path, lambda b, s: s * 2.0, st_values, d, d,
                            found=np.array([True, False]))
    np.testing.assert_allclose(log[0]["dx"], [[1.0, 0.5], [0.0, 0.0]])
    np.testing.assert_allclose(log[0]["st"], [[0.2, 0.4], [0.0, 0.0]])   # fallback (0, 0)


def test_footprint_through_a_variable_is_zero_and_warned(tmp_path):
    st_values = np.float32([[0.1, 0.2]])
    d = np.float32([[0.5, 0.25]])

    def via_variable(b, s):
        return b.var("uv", s).ref()
    log, diag = _footprint_run(tmp_path, via_variable, st_values, d, d)
    np.testing.assert_array_equal(log[0]["dx"], 0.0)
    assert len(diag.by_category("derivative")) == 1


def test_footprint_of_a_normalized_coordinate_matches_the_analytic_derivative(tmp_path):
    st_values = np.float32([[3.0, 4.0], [1.0, 0.0]])
    dx = np.float32([[1.0, 0.0], [0.0, 2.0]])
    log, _ = _footprint_run(tmp_path, lambda b, s: normalize(s), st_values, dx, dx)
    v = st_values.astype(np.float64)
    length = np.linalg.norm(v, axis=1, keepdims=True)
    unit = v / length
    expected = (dx - unit * np.sum(unit * dx, axis=1, keepdims=True)) / length
    np.testing.assert_allclose(log[0]["dx"], expected, rtol=1e-5, atol=1e-6)


def test_footprint_reused_under_a_larger_mask_is_correct_on_every_lane(tmp_path):
    grey = png(tmp_path / "half.png", np.full((1, 1, 4), 51, np.uint8))   # 0.2 everywhere
    other = png(tmp_path / "other.png", np.full((4, 4, 4), 128, np.uint8))
    n = 4
    st_values = np.float32(np.random.default_rng(1).uniform(0, 1, (n, 2)))
    d = np.float32(np.tile([0.5, 0.25], (n, 1)))
    primvars = ArrayPrimvars({"st": st_values}, {("st", 0): d, ("st", 1): d})
    log: list = []
    ctx = TextureProbe(make_points(n, primvars=primvars), log)
    b = ProgramBuilder("t", "surface")
    st_in = b.primvar("st", FLOAT2, (0.0, 0.0))
    scale = call("component", texture_rgb(grey, st_in), Const(0, INT))   # 0.2, no footprint
    warped = texture_rgb(other, st_in * scale)
    x = b.var("x", Const((0.0, 0.0, 0.0), warped.type))
    with b.if_(st_in.x < 0.5):
        b.set(x, warped)
    b.output("a", x)
    b.output("b", warped)
    run_program(b.build(), ctx)
    # Each lane's last lookup of `other` (lanes already looked up inside the
    # branch are not looked up again) used the footprint d * 0.2.
    last_dx = {}
    for entry in log:
        if len(entry["st"]) and np.allclose(entry["st"], st_values[entry["lanes"]] * 0.2,
                                            rtol=1e-5):
            for lane, dx in zip(entry["lanes"], entry["dx"]):
                last_dx[int(lane)] = dx
    assert sorted(last_dx) == list(range(n))
    np.testing.assert_allclose(np.array([last_dx[i] for i in range(n)]), d * 0.2, rtol=1e-5)


UNARY_DOMAINS = {
    "sqrt": (0.1, 4.0), "exp": (-2.0, 2.0), "exp2": (-2.0, 2.0), "log": (0.1, 4.0),
    "log2": (0.1, 4.0), "sin": (-3.0, 3.0), "cos": (-3.0, 3.0), "tan": (-1.2, 1.2),
    "radians": (-90.0, 90.0), "degrees": (-2.0, 2.0), "abs": (0.1, 2.0), "fract": (0.1, 0.9),
    "floor": (0.1, 0.9), "neg": (-2.0, 2.0),
}


def _finite_difference(op, values, types, direction, which, h=1e-3):
    def f(t):
        shifted = [np.asarray(v, np.float64) + (t * direction if i == which else 0.0)
                   for i, v in enumerate(values)]
        return np.asarray(BUILTINS[op].evaluate([a.astype(np.float32) for a in shifted], types),
                          np.float64)
    return (f(h) - f(-h)) / (2 * h)


@FAST
@given(op=st.sampled_from(sorted(UNARY_DOMAINS)), u=st.floats(0, 1), d=st.floats(-2, 2))
def test_unary_derivative_rules_match_finite_differences(op, u, d):
    lo, hi = UNARY_DOMAINS[op]
    x = np.float32([lo + (hi - lo) * u])
    rule = BUILTINS[op].derivative([x], [np.float32([d])], [FLOAT])
    # f'(x) d: a unit-step central difference scaled by d (float32 evaluation).
    fd = _finite_difference(op, [x], [FLOAT], np.float32([1.0]), 0) * d
    np.testing.assert_allclose(rule, fd, rtol=2e-3, atol=2e-3)


@FAST
@given(op=st.sampled_from(["add", "sub", "mul", "div", "mix"]), seed=st.integers(0, 2**31))
def test_arithmetic_derivative_rules_match_finite_differences(op, seed):
    rng = np.random.default_rng(seed)
    types = [FLOAT, COLOR] if op != "mix" else [COLOR, COLOR, FLOAT]
    values = [rng.uniform(0.5, 2.0, (3, t.width)).squeeze(-1) if t.width == 1 else
              rng.uniform(0.5, 2.0, (3, t.width)) for t in types]
    values = [np.asarray(v, np.float32) for v in values]
    derivs = [np.asarray(rng.uniform(-1, 1, np.shape(v)), np.float32) for v in values]
    rule = BUILTINS[op].derivative(values, derivs, types)
    fd = sum(_finite_difference(op, values, types, derivs[i], i) for i in range(len(values)))
    np.testing.assert_allclose(rule, fd, rtol=2e-3, atol=2e-3)


# --------------------------------------------------------------------------
# Non-finite outputs and output defaults
# --------------------------------------------------------------------------

def test_non_finite_output_is_reported_once_and_set_to_zero():
    x = np.float32([1.0, 0.0, 2.0, 0.0, -1.0, 4.0, 0.0])
    b = ProgramBuilder("nan", "surface")
    v = b.primvar("x", FLOAT, 1.0)
    b.output("Ci", color(1.0 / v, v, 0.0 / v))   # inf and NaN where x == 0
    diag = Diagnostics()
    out = run_program(b.build(), make_points(7, primvars=ArrayPrimvars({"x": x})),
                      chunk_size=2, diagnostics=diag)["Ci"]
    bad = x == 0
    expected = np.stack([np.where(bad, 0.0, 1.0 / np.where(bad, 1, x)), x, np.zeros(7)], -1)
    np.testing.assert_array_equal(out, expected)
    (warning,) = diag.by_category("non-finite")
    assert "Ci" in warning.message and f"{int(bad.sum())} shading point" in warning.message


def test_unassigned_oi_defaults_to_one_and_ci_to_zero():
    b = ProgramBuilder("partial", "surface")
    P = b.global_("P")
    with b.if_(P.x > 0.0):
        b.output("Ci", color(0.5, 0.25, 0.125))
        b.output("Oi", color(0.5))
    with b.if_(P.x > 100.0):   # taken by no lane at all
        b.output("extra", 7.0)
    Pv = np.float32([[1, 0, 0], [-1, 0, 0], [2, 0, 0]])
    out = run_program(b.build(), make_points(3, P=Pv))
    lit = (Pv[:, 0] > 0)[:, None]
    np.testing.assert_array_equal(out["Ci"], np.where(lit, [0.5, 0.25, 0.125], 0.0))
    np.testing.assert_array_equal(out["Oi"], np.where(lit, 0.5, 1.0) * np.ones(3))
    np.testing.assert_array_equal(out["extra"], [0.0, 0.0, 0.0])
    assert out["Ci"].dtype == np.float32 and out["Ci"].shape == (3, 3)
