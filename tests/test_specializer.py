"""The specializing compiler splits a shader into static and dynamic parts
that together compute exactly what the full shader computes (docs/architecture.md
section 5, oracle step 2, here with numpy on both sides; the GLSL side is in
test_specialization_glsl.py), for any value of the dynamic inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from PIL import Image

from lightspeed.bake.scene import Connection, Light, Material, ShaderInput, ShaderNode
from lightspeed.specialize import ir
from lightspeed.specialize.cache_compression import compress
from lightspeed.specialize.dependence_graph import DYNAMIC, OUTPUT, DependenceGraph
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir import COLOR, FLOAT, Param, VarRef
from lightspeed.specialize.ir_builder import ProgramBuilder, color, dot, normalize, vmax
from lightspeed.specialize.light_shaders import LightProgram, lower_light
from lightspeed.specialize.loop_unrolling import SpecializationError
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices
from lightspeed.specialize.specializer import specialize
from lightspeed.specialize.usdshade_frontend import lower_material

from literal_primvars import LiteralPrimvars

# What the light shaders read of the surface point (not time: lights do
# not move within a frame).
LIGHT_GLOBALS = ("P", "N", "Ng", "I", "seed", "prim_id")
MAT = "/World/Looks/M"


# ------------------------------------------------------------------ helpers


def shading_points(n: int, rng: np.random.Generator, primvars=None, services=None):
    p = np.column_stack([rng.uniform(-1, 1, (n, 2)), np.zeros(n)]).astype(np.float32)
    normal = rng.normal(size=(n, 3)) * 0.3 + (0, 0, 1)
    normal = (normal / np.linalg.norm(normal, axis=1, keepdims=True)).astype(np.float32)
    eye = np.array([0.3, -0.2, 4.0])
    incident = (p - eye) / np.linalg.norm(p - eye, axis=1, keepdims=True)
    globals_ = {"P": p, "N": normal, "Ng": np.tile(np.float32([0, 0, 1]), (n, 1)),
                "I": incident.astype(np.float32), "time": np.zeros(n, np.float32),
                "seed": rng.integers(0, 2 ** 31, n), "prim_id": np.ones(n, np.int64)}
    return ShadingPoints(n, globals_, services or ShadingServices(), primvars)


def random_light_program(kind: str, rng: np.random.Generator, index: int = 0,
                         samples: int = 2) -> LightProgram:
    """A light of ``kind`` with random parameters above the points, lowered
    to its light shader (shaped sometimes, where UsdLux allows)."""
    m = np.eye(4)
    m[3, :3] = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(1.0, 2.0)]
    params = {"intensity": float(rng.uniform(0.5, 5)), "exposure": float(rng.uniform(-1, 1)),
              "color": tuple(rng.uniform(0.2, 1, 3)), "specular": float(rng.uniform(0, 1)),
              "diffuse": float(rng.uniform(0.5, 1)), "normalize": bool(rng.integers(0, 2)),
              "enableColorTemperature": bool(rng.integers(0, 2)),
              "colorTemperature": float(rng.uniform(2000, 9000)),
              "radius": float(rng.uniform(0.1, 0.5)), "width": float(rng.uniform(0.3, 1.5)),
              "height": float(rng.uniform(0.3, 1.5)), "length": float(rng.uniform(0.5, 2)),
              "angle": float(rng.uniform(0, 10)), "shadow:enable": False}
    shaping = kind in ("sphere", "rect", "disk") and bool(rng.integers(0, 2))
    if shaping:
        params.update({"shaping:cone:angle": float(rng.uniform(20, 80)),
                       "shaping:cone:softness": float(rng.uniform(0, 1)),
                       "shaping:focus": float(rng.uniform(0, 3)),
                       "shaping:focusTint": tuple(rng.uniform(0, 1, 3))})
    desc = Light(f"/World/L{index}", index, kind, m, params,
                 {k: f"/World/L{index}.inputs:{k}" for k in params}, shaping, True,
                 np.ones(2, bool), np.ones(2, bool))
    return lower_light(desc, samples)


def light(kind: str, rng: np.random.Generator, index: int = 0, samples: int = 2) -> LightInstance:
    """A random light of ``kind`` as the interpreter's light instance."""
    lp = random_light_program(kind, rng, index, samples)
    return LightInstance(lp.program, lp.bindings, lp.samples, index)


def dynamic_points(points: ShadingPoints, channels: dict) -> ShadingPoints:
    """Shading points for the dynamic program: its channels, plus the globals
    (the light shaders read them)."""
    return ShadingPoints(points.size, {k: points.global_value(k) for k in LIGHT_GLOBALS},
                         points.services, channels=channels)


def split_and_compare(program, points, lights, editable=(), bindings=None, compressed=False,
                      atol=1e-6):
    """Run full vs static + dynamic for every light configuration; ``bindings``
    are new values of the editable parameters (the cache was computed with
    the program's defaults)."""
    diag = Diagnostics()
    sp = specialize(program, editable, diagnostics=diag)
    static = run_program(sp.static, points, diagnostics=diag)
    assert not diag.by_category("non-finite"), diag.by_category("non-finite")
    if compressed:
        sp, _ = compress(sp, static)
        static = sp.layout.unpack(*sp.layout.pack(static, points.size))
    full = run_program(program, points, bindings=bindings, lights=lights, light_groups=True)
    dyn = run_program(sp.dynamic, dynamic_points(points, static), bindings=bindings,
                      lights=lights, light_groups=True)
    for config in full:
        np.testing.assert_allclose(dyn[config]["Ci"], full[config]["Ci"], rtol=1e-6, atol=atol)
    return sp, diag


def shader_input(node: str, name: str, value=None, connection=None):
    return ShaderInput(name, "", value=value, connection=connection,
                       param_path=f"{node}.inputs:{name}")


def random_material(rng: np.random.Generator, texture_file: str | None) -> Material:
    """A UsdPreviewSurface network with random inputs, optionally a texture
    through a UsdTransform2d and primvar readers."""
    surf = f"{MAT}/Surface"
    inputs = {
        "metallic": float(rng.uniform(0, 1)), "roughness": float(rng.uniform(0.05, 1)),
        "clearcoat": float(rng.choice([0.0, rng.uniform(0, 1)])),
        "clearcoatRoughness": float(rng.uniform(0.01, 0.5)), "ior": float(rng.uniform(1.0, 2.0)),
        "opacity": float(rng.uniform(0.2, 1)), "useSpecularWorkflow": int(rng.integers(0, 2)),
        "specularColor": tuple(rng.uniform(0, 1, 3)), "emissiveColor": tuple(rng.uniform(0, 0.3, 3)),
        "diffuseColor": tuple(rng.uniform(0, 1, 3)),
    }
    nodes = {}
    surface_inputs = {k: shader_input(surf, k, v) for k, v in inputs.items()}
    reader = f"{MAT}/ST"
    nodes[reader] = ShaderNode(reader, "UsdPrimvarReader_float2",
                               {"varname": shader_input(reader, "varname", "st")})
    rough_reader = f"{MAT}/Rough"
    if rng.integers(0, 2):
        nodes[rough_reader] = ShaderNode(rough_reader, "UsdPrimvarReader_float", {
            "varname": shader_input(rough_reader, "varname", "rough"),
            "fallback": shader_input(rough_reader, "fallback", 0.5)})
        surface_inputs["roughness"] = shader_input(surf, "roughness",
                                                   connection=Connection(rough_reader, "result"))
    if texture_file:
        st_source = Connection(reader, "result")
        if rng.integers(0, 2):
            xf = f"{MAT}/Transform"
            nodes[xf] = ShaderNode(xf, "UsdTransform2d", {
                "in": shader_input(xf, "in", connection=st_source),
                "rotation": shader_input(xf, "rotation", float(rng.uniform(0, 90))),
                "scale": shader_input(xf, "scale", (float(rng.uniform(0.5, 2)),) * 2)})
            st_source = Connection(xf, "result")
        tex = f"{MAT}/Texture"
        nodes[tex] = ShaderNode(tex, "UsdUVTexture", {
            "file": shader_input(tex, "file", texture_file),
            "st": shader_input(tex, "st", connection=st_source),
            "wrapS": shader_input(tex, "wrapS", "repeat"),
            "wrapT": shader_input(tex, "wrapT", "repeat"),
            "scale": shader_input(tex, "scale", tuple(rng.uniform(0.5, 1, 4)))})
        surface_inputs["diffuseColor"] = shader_input(surf, "diffuseColor",
                                                      connection=Connection(tex, "rgb"))
    nodes[surf] = ShaderNode(surf, "UsdPreviewSurface", surface_inputs)
    return Material(MAT, 1, nodes, Connection(surf, "surface"))


@pytest.fixture(scope="module")
def texture_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("tex") / "noise.png"
    rng = np.random.default_rng(3)
    Image.fromarray(rng.integers(0, 255, (16, 16, 3), dtype=np.uint8), "RGB").save(path)
    return str(path)


# Inputs the GPU can recompute.  Inputs of cache-required operations (a
# Transform2d feeding a texture, a primvar reader's fallback) keep their
# baked values by design; test_..._forced_static_... covers them.
EDITABLE_GLOBS = ["*.inputs:roughness", "*.inputs:diffuseColor", "*.inputs:metallic",
                  "*.inputs:clearcoat", "*.inputs:emissiveColor", "*.inputs:specularColor",
                  "*.inputs:ior", f"{MAT}/Texture.inputs:fallback", "*.inputs:opacity"]


def new_values(program, editable, rng):
    """Random new values for the parameters the globs make editable (an
    opacity glob matches, but opacity stays baked: it is never changed)."""
    from lightspeed.specialize.specializer import editable_parameters

    out = {}
    for name in editable_parameters(program, editable):
        p = program.params[name]
        if p.type.kind == "int":
            out[name] = int(rng.integers(0, 2))
        elif p.type.width == 1:
            out[name] = float(rng.uniform(0.05, 1))
        else:
            out[name] = tuple(rng.uniform(0.05, 1, p.type.width))
    return out


# -------------------------------------------------------------- equivalence

@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 31), textured=st.booleans(),
       edits=st.lists(st.sampled_from(EDITABLE_GLOBS), max_size=4, unique=True),
       kinds=st.lists(st.sampled_from(["sphere", "rect", "disk", "distant", "cylinder", "dome"]),
                      min_size=1, max_size=3))
def test_static_plus_dynamic_equals_the_full_material_for_any_edit(texture_file, seed, textured,
                                                                    edits, kinds):
    rng = np.random.default_rng(seed)
    material = random_material(rng, texture_file if textured else None)
    program = lower_material(material).surface
    n = 64
    pv = LiteralPrimvars(st=rng.uniform(0, 2, (n, 2)), rough=rng.uniform(0.05, 1, n))
    points = shading_points(n, rng, pv)
    lights = [light(k, rng, i) for i, k in enumerate(kinds)]
    split_and_compare(program, points, lights, edits, new_values(program, edits, rng))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 31), edits=st.lists(st.sampled_from(EDITABLE_GLOBS), max_size=3,
                                                    unique=True))
def test_compressed_cache_and_simplified_dynamic_program_stay_equal(texture_file, seed, edits):
    rng = np.random.default_rng(seed)
    program = lower_material(random_material(rng, texture_file)).surface
    n = 48
    points = shading_points(n, rng, LiteralPrimvars(st=rng.uniform(0, 2, (n, 2)),
                                             rough=rng.uniform(0.05, 1, n)))
    lights = [light(k, rng, i) for i, k in enumerate(["sphere", "rect", "dome"])]
    split_and_compare(program, points, lights, edits, new_values(program, edits, rng),
                      compressed=True)


# ---------------------------------------------- hand-written control flow

def light_loop_program(body) -> ir.Program:
    """A surface program: acc = sum over light samples of body(b, acc)."""
    b = ProgramBuilder("hand", "surface", source="/hand")
    a = b.var("a", b.primvar("a", FLOAT, 0.0))
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        body(b, a, acc)
    b.output("Ci", acc)
    return b.build()


def hand_points(n=40, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, n)
    a[::5] = 0.0  # some lanes would divide by zero if a guard were ignored
    return shading_points(n, rng, LiteralPrimvars(a=a)), rng


def test_static_guard_inside_a_dynamic_branch_keeps_its_division_safe():
    def body(b, a, acc):
        cl = b.light("Cl")
        with b.if_(dot(b.light("L"), b.global_("N")) > 0.3):  # dynamic
            with b.if_(a != 0.0):  # static guard
                b.set(acc, acc + cl * (1.0 / a))
    points, rng = hand_points()
    split_and_compare(light_loop_program(body), points, [light("sphere", rng)])


def test_cached_value_of_a_flattened_dynamic_branch_cannot_poison_the_cache():
    def body(b, a, acc):
        cl = b.light("Cl")
        # The condition is dynamic, so the static program computes 1/a on every
        # lane, a == 0 included; only lanes with a > 0.1 ever read it.
        with b.if_((cl[0] > 0.0) & (a > 0.1)):
            inv = b.var("inv", 1.0 / a)
            b.set(acc, acc + cl * inv)
    points, rng = hand_points()
    sp, diag = split_and_compare(light_loop_program(body), points, [light("sphere", rng)])
    static = run_program(sp.static, points)
    assert all(np.isfinite(v).all() for v in static.values())


def test_flattened_branches_each_see_the_state_before_the_conditional():
    def body(b, a, acc):
        cl = b.light("Cl")
        safe = b.var("safe", a * a + 1.0)
        with b.if_(cl[1] > cl[0]):  # dynamic
            b.set(safe, 0.0)  # if the else branch saw this it would divide by zero
            b.set(acc, acc + cl * 2.0)
        with b.else_():
            b.set(acc, acc + cl / safe)
    points, rng = hand_points()
    sp, _ = split_and_compare(light_loop_program(body), points, [light("rect", rng)])
    static = run_program(sp.static, points)
    assert all(np.isfinite(v).all() for v in static.values())


def test_a_flattened_branch_reads_the_saved_value_before_reassigning_it():
    def body(b, a, acc):
        cl = b.light("Cl")
        scale = b.var("scale", a + 2.0)
        with b.if_(cl[2] > cl[1]):  # dynamic
            b.set(scale, scale * 3.0)  # reads the value from before the If
            b.set(acc, acc + cl * scale)
        b.set(acc, acc + cl * scale)  # dynamic after the If: the join
    points, rng = hand_points()
    split_and_compare(light_loop_program(body), points, [light("sphere", rng)])


def test_loop_that_caches_values_is_unrolled_with_its_break():
    def body(b, a, acc):
        cl = b.light("Cl")
        with b.for_range("layer", 0, 3) as layer:
            weight = b.var("weight", (call_float(layer) + 1.0) * a)  # static per layer
            with b.if_(weight > 1.5):  # static break condition
                b.break_()
            b.set(acc, acc + cl * weight)
    points, rng = hand_points()
    sp, _ = split_and_compare(light_loop_program(body), points, [light("disk", rng)])
    assert sp.stats.unrolled_loops == 1


def test_while_loop_with_dynamic_condition_is_unrolled_to_its_bound():
    def body(b, a, acc):
        cl = b.light("Cl")
        k = b.var("k", 0.0)
        with b.while_(k < cl[0] * 3.0, 4):  # dynamic trip count, static bound
            b.set(acc, acc + cl * (a * a + k))  # a * a is cached per iteration
            b.set(k, k + 1.0)
    points, rng = hand_points()
    sp, _ = split_and_compare(light_loop_program(body), points, [light("sphere", rng)])
    assert sp.stats.unrolled_loops >= 1


def test_loop_caching_values_beyond_the_unroll_limit_is_a_clear_error():
    def body(b, a, acc):
        cl = b.light("Cl")
        with b.for_range("i", 0, 1000) as i:
            b.set(acc, acc + cl * (a * call_float(i)))
    with pytest.raises(SpecializationError, match="static bound"):
        specialize(light_loop_program(body))


def view_shading_program(extra_ops: int = 0) -> ir.Program:
    """A surface whose light loop reads the view vector and the face-forward
    normal (both a few built-ins of the light globals) and a primvar-scaled
    albedo; ``extra_ops`` pads the view vector with that many more calls."""
    b = ProgramBuilder("view", "surface", source="/view")
    albedo = b.var("albedo", color(b.primvar("a", FLOAT, 0.0)) * 0.8)
    eye = -b.global_("I")
    for _ in range(extra_ops):
        eye = eye * 1.5  # same direction, one more call
    view = b.var("V", normalize(eye))
    nf = b.var("Nf", ir.call("faceforward", normalize(b.global_("N")), b.global_("I"),
                            b.global_("Ng")))
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        half = normalize(b.light("L") + view)
        b.set(acc, acc + b.light("Cl") * albedo * vmax(dot(nf, half), 0.0))
    b.output("Ci", acc)
    return b.build()


def stored_labels(sp) -> set[str]:
    """What the cache stores besides the light globals, by source label."""
    return {c.split("_", 1)[1] for c in sp.layout.channels if not c.startswith("global:")}


def test_values_cheaply_recomputed_from_the_light_globals_are_not_cached():
    from lightspeed.specialize.specializer import REMATERIALIZE_MAX_OPS

    # The view vector at the cost limit: neg, the padding, normalize.
    program = view_shading_program(extra_ops=REMATERIALIZE_MAX_OPS - 2)
    points, rng = hand_points()
    sp, _ = split_and_compare(program, points, [light("sphere", rng), light("rect", rng, 1)])
    # The albedo reads a primvar and the accumulator starts as a constant
    # (compression makes it a literal); V and Nf are recomputed.
    assert stored_labels(sp) == {"albedo", "acc"}
    assert sp.stats.rematerialized == 2
    assert sp.stats.recomputed_scalars == 3 + 3  # V and Nf, one channel each
    ops = [n.op for n in sp.dynamic.walk_expressions() if isinstance(n, ir.Call)]
    assert "faceforward" in ops and ops.count("normalize") >= 3


def test_a_value_too_costly_to_recompute_keeps_its_channel():
    from lightspeed.specialize.specializer import REMATERIALIZE_MAX_OPS

    program = view_shading_program(extra_ops=REMATERIALIZE_MAX_OPS - 1)
    points, rng = hand_points()
    sp, _ = split_and_compare(program, points, [light("disk", rng)])
    assert stored_labels(sp) == {"albedo", "acc", "V"}
    assert sp.stats.rematerialized == 1 and sp.stats.recomputed_scalars == 3


def test_a_recomputed_variable_follows_the_assignment_that_reaches_each_use():
    b = ProgramBuilder("reassigned", "surface", source="/reassigned")
    a = b.primvar("a", FLOAT, 0.0)
    view = b.var("V", normalize(-b.global_("I")))
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        b.set(acc, acc + b.light("Cl") * vmax(dot(view, b.light("L")), 0.0))
    b.set(view, normalize(b.global_("N")))  # straight-line: still recomputable
    with b.illuminance():
        b.set(acc, acc + b.light("Cl") * vmax(dot(view, b.light("L")), 0.0))
    with b.if_(a > 0.0):  # after this, V is a join of two values: stored
        b.set(view, normalize(b.global_("Ng")))
    with b.illuminance():
        b.set(acc, acc + b.light("Cl") * vmax(dot(view, b.light("L")), 0.0))
    b.output("Ci", acc)
    points, rng = hand_points()
    sp, _ = split_and_compare(b.build(), points, [light("sphere", rng)])
    assert "V" in stored_labels(sp)
    assert sp.stats.rematerialized >= 2


def call_float(var) -> ir.Expr:
    return ir.call("to_float", var)


# ---------------------------------------------------------- reachability

def preview(material, editable=()):
    program = lower_material(material).surface
    diag = Diagnostics()
    return program, specialize(program, editable, diagnostics=diag), diag


def test_a_light_only_edit_caches_the_whole_pattern_network(texture_file):
    rng = np.random.default_rng(11)
    material = random_material(rng, texture_file)
    program, sp, diag = preview(material)
    ops = {n.op for n in sp.dynamic.walk_expressions() if isinstance(n, ir.Call)}
    assert not ops & {"texture", "texture_valid", "surface_tangent"}
    assert not any(isinstance(n, (ir.PrimvarRead, ir.Global)) for n in sp.dynamic.walk_expressions())
    assert not diag.warnings
    # The pattern network adds static work only: the dynamic side is the
    # same as an untextured material's.
    plain_program, plain, _ = preview(random_material(np.random.default_rng(11), None))
    assert sp.stats.ops_dynamic == plain.stats.ops_dynamic
    assert sp.stats.ops_static > plain.stats.ops_static


def test_editable_roughness_moves_exactly_the_ops_that_depend_on_it():
    from lightspeed.specialize.specializer import prepare

    material = random_material(np.random.default_rng(5), None)
    program, editable = prepare(lower_material(material).surface, ["*.inputs:roughness"])
    (roughness,) = [program.params[n] for n in editable]
    lights_only = DependenceGraph(program, outputs=["Ci"]).reachable_from(DYNAMIC)
    edited = DependenceGraph(program, outputs=["Ci"], dynamic_params=[roughness.name])
    newly_dynamic = edited.reachable_from(DYNAMIC) - lights_only
    # Exactly what depends on roughness and was not already dynamic moves.
    assert newly_dynamic == edited.reachable_from(roughness.id) - lights_only
    live = edited.dependencies_of(OUTPUT)
    moved_calls = {n for n in newly_dynamic & live if isinstance(edited.nodes[n].ir_node, ir.Call)}
    assert moved_calls
    split = specialize(lower_material(material).surface, ["*.inputs:roughness"])
    lights_only_calls = {n for n in lights_only & live
                         if isinstance(edited.nodes[n].ir_node, ir.Call)}
    assert split.stats.ops_dynamic == len(lights_only_calls) + len(moved_calls)
    assert split.parameters == {roughness.path: (roughness.name, roughness.type)}


def test_an_editable_parameter_feeding_only_dead_code_adds_nothing():
    material = random_material(np.random.default_rng(6), None)
    _, light_split, _ = preview(material)
    # UsdPreviewSurface ignores occlusion: editing it changes nothing.
    program, occlusion_split, _ = preview(material, ["*.inputs:occlusion"])
    assert occlusion_split.stats.ops_dynamic == light_split.stats.ops_dynamic
    assert occlusion_split.stats.cached_scalars == light_split.stats.cached_scalars
    assert occlusion_split.parameters == {} and occlusion_split.dynamic.params == {}


def test_cache_required_texture_under_an_editable_transform_is_forced_static_with_a_warning(
        texture_file):
    rng = np.random.default_rng(2)
    while True:  # a material whose texture coordinates go through a Transform2d
        material = random_material(rng, texture_file)
        if f"{MAT}/Transform" in material.nodes:
            break
    program, sp, diag = preview(material, ["*.inputs:rotation"])
    warnings = diag.by_category("cache-required")
    assert len(warnings) == 1
    assert warnings[0].where == MAT and "Transform.inputs:rotation" in warnings[0].message
    assert sp.stats.forced_static == 1
    assert "texture" not in {n.op for n in sp.dynamic.walk_expressions() if isinstance(n, ir.Call)}


# -------------------------------------------------------- dependence graph

def test_each_use_depends_on_its_last_prior_assignment():
    b = ProgramBuilder("t", "surface")
    x = b.var("x", 1.0)
    first = b.var("y", x + 1.0)  # reads the first assignment
    b.set(x, 2.0)
    b.output("Ci", color(x))  # reads the second
    program = b.build()
    g = DependenceGraph(program)
    assigns = [s for s in program.body if isinstance(s, ir.Assign)]
    uses = [n for n in program.walk_expressions() if isinstance(n, VarRef) and n.var is x]
    assert g.defs_at_use[uses[0].id] == {assigns[0].id}
    assert g.defs_at_use[uses[1].id] == {assigns[2].id}
    assert first.name == "y"


def test_a_use_after_an_if_depends_on_a_join_of_both_branches_and_the_condition():
    b = ProgramBuilder("t", "surface")
    x = b.var("x", 1.0)
    cond = b.primvar("c", FLOAT, 0.0) > 0.5
    with b.if_(cond):
        b.set(x, 2.0)
    b.output("Ci", color(x))
    program = b.build()
    g = DependenceGraph(program)
    use = [n for n in program.walk_expressions() if isinstance(n, VarRef)][0]
    (join,) = g.defs_at_use[use.id]
    assert g.nodes[join].kind == "join"
    assigns = [s.id for s in ir.walk_statements(program.body) if isinstance(s, ir.Assign)]
    assert g.deps[join] == set(assigns) | {cond.id}


def test_a_loop_carried_use_depends_on_the_value_before_and_at_the_end_of_the_body():
    b = ProgramBuilder("t", "surface")
    x = b.var("x", 0.0)
    with b.for_range("i", 0, 3):
        b.set(x, x + 1.0)
    b.output("Ci", color(x))
    program = b.build()
    g = DependenceGraph(program)
    inner_use = next(n for s in ir.walk_statements(program.body) if isinstance(s, ir.Assign)
                     and s is not program.body[0] for n in ir.walk_expression(s.value)
                     if isinstance(n, VarRef))
    (head,) = g.defs_at_use[inner_use.id]
    body_assign = program.body[1].body[0]
    assert {program.body[0].id, body_assign.id} <= g.deps[head]


def test_a_break_makes_the_loop_exit_depend_on_its_guard():
    b = ProgramBuilder("t", "surface")
    x = b.var("x", 0.0)
    guard = b.primvar("g", FLOAT, 0.0) > 0.5
    with b.for_range("i", 0, 3):
        with b.if_(guard):
            b.break_()
        b.set(x, x + 1.0)
    b.output("Ci", color(x))
    g = DependenceGraph(b.build())
    assert guard.id in g.dependencies_of(OUTPUT)
    exit_joins = [n for n in g.nodes.values() if n.kind == "join" and "exit" in n.label]
    assert all(guard.id in g.deps[j.id] for j in exit_joins)


def test_the_light_loop_makes_what_it_assigns_dynamic():
    b = ProgramBuilder("t", "surface")
    x = b.var("x", 1.0)
    with b.illuminance():
        b.set(x, x * 0.5)  # no light value read, yet run once per light sample
    b.output("Ci", color(x))
    g = DependenceGraph(b.build())
    assert OUTPUT in g.reachable_from(DYNAMIC)


def test_code_that_reaches_no_output_is_dead():
    b = ProgramBuilder("t", "surface")
    unused = b.var("unused", b.global_("P")[0] * 3.0)
    b.output("Ci", color(1.0))
    program = b.build()
    g = DependenceGraph(program, outputs=["Ci"])
    assert program.body[0].id not in g.dependencies_of(OUTPUT)
    assert unused.name == "unused"


def test_editable_glob_matches_usd_attribute_paths_including_interface_inputs():
    from lightspeed.specialize.specializer import matching_parameters

    b = ProgramBuilder("t", "surface")
    b.param("a", FLOAT, 0.5, "/World/Looks/Red/Surface.inputs:roughness")
    b.param("b", FLOAT, 0.5, "/World/Looks/Red.inputs:roughness")  # interface input
    b.param("c", COLOR, (1, 1, 1), "/World/Looks/Blue/Surface.inputs:diffuseColor")
    b.output("Ci", color(1.0))
    program = b.build()
    assert matching_parameters(program, ["/World/Looks/*.inputs:roughness"]) == {"a", "b"}
    assert matching_parameters(program, ["*.inputs:diffuseColor"]) == {"c"}
    assert matching_parameters(program, ["*.inputs:nothing"]) == set()


def test_params_are_nodes_of_the_graph():
    b = ProgramBuilder("t", "surface")
    p = b.param("gain", FLOAT, 2.0, "/M/S.inputs:gain")
    b.output("Ci", color(p))
    g = DependenceGraph(b.build(), dynamic_params=["gain"])
    assert isinstance(g.nodes[p.id].ir_node, Param)
    assert p.id in g.reachable_from(DYNAMIC)


@pytest.mark.parametrize("kind", ["sphere", "rect", "disk", "distant", "cylinder", "dome"])
def test_light_shaders_read_only_the_cached_light_globals(kind):
    program = random_light_program(kind, np.random.default_rng(4)).program
    surface_globals = {n.name for n in program.walk_expressions()
                       if isinstance(n, ir.Global) and n.name in ir.SURFACE_GLOBALS}
    assert surface_globals <= set(LIGHT_GLOBALS)


def test_specialized_output_contract_names_channels_and_parameters():
    material = random_material(np.random.default_rng(8), None)
    program, sp, _ = preview(material, ["*.inputs:diffuseColor"])
    assert set(sp.static.outputs) == set(sp.layout.channels)
    reads = {n.name for n in sp.dynamic.walk_expressions() if isinstance(n, ir.CacheRead)}
    assert reads <= set(sp.layout.channels)
    assert {f"global:{g}" for g in LIGHT_GLOBALS} <= set(sp.layout.channels)
    (path,) = sp.parameters
    assert path == f"{MAT}/Surface.inputs:diffuseColor"
    assert math.isfinite(sp.stats.cached_scalars) and sp.stats.ops_total == (
        sp.stats.ops_static + sp.stats.ops_dynamic + sp.stats.ops_dead)


def test_an_editable_primvar_reader_fallback_is_forced_static_with_a_warning():
    rng = np.random.default_rng(0)
    while True:  # a material whose roughness comes from a primvar reader
        material = random_material(rng, None)
        if f"{MAT}/Rough" in material.nodes:
            break
    program, sp, diag = preview(material, [f"{MAT}/Rough.inputs:fallback"])
    (warning,) = diag.by_category("cache-required")
    assert "primvar 'rough'" in warning.message and "Rough.inputs:fallback" in warning.message
    assert not any(isinstance(n, ir.PrimvarRead) for n in sp.dynamic.walk_expressions())
    assert sp.parameters == {}  # the fallback reaches the GPU only through the cache


def test_a_join_defines_its_variable_so_a_cached_join_can_be_read_back():
    """Joins after an If and around a loop stand for the variable they merge
    (the splitter gives a cached join a channel and reads it back into that
    variable); a join that named only the variable's id crashed the split
    of MaterialX flake noise with an editable coverage."""
    b = ProgramBuilder("joins", "surface")
    u = b.primvar("u", ir.FLOAT, 0.0)
    x = b.var("x", 0.0)
    with b.for_range("i", 0, 2):
        with b.if_(u > 0.5):
            b.set(x, x.ref() + u)
    b.output("Ci", color(x.ref()))
    graph = DependenceGraph(b.build())
    joins = [n for n in graph.nodes.values() if n.kind == "join"]
    assert joins
    defined = [graph.var_of_def[n.id] for n in joins]
    assert all(d is x for d in defined if not isinstance(d, tuple))
    assert any(d is x for d in defined)


# ------------------------------------------------- MaterialX surfaces

# Inputs of each MaterialX surface a look artist edits, with random ranges.
MATERIALX_SURFACES = {
    "ND_standard_surface_surfaceshader": {
        "base": (0.2, 1.0), "base_color": (0.0, 1.0), "diffuse_roughness": (0.0, 1.0),
        "metalness": (0.0, 1.0), "specular": (0.0, 1.0), "specular_color": (0.5, 1.0),
        "specular_roughness": (0.05, 1.0), "specular_IOR": (1.1, 2.5),
        "specular_anisotropy": (0.0, 0.8), "sheen": (0.0, 1.0), "sheen_color": (0.0, 1.0),
        "coat": (0.0, 1.0), "coat_roughness": (0.05, 0.6), "coat_color": (0.5, 1.0),
        "thin_film_thickness": (0.0, 600.0), "emission": (0.0, 0.5),
        "emission_color": (0.0, 1.0), "subsurface": (0.0, 1.0), "opacity": (0.3, 1.0),
    },
    "ND_open_pbr_surface_surfaceshader": {
        "base_weight": (0.2, 1.0), "base_color": (0.0, 1.0),
        "base_diffuse_roughness": (0.0, 1.0), "base_metalness": (0.0, 1.0),
        "specular_weight": (0.0, 1.0), "specular_color": (0.5, 1.0),
        "specular_roughness": (0.05, 1.0), "specular_ior": (1.1, 2.5),
        "specular_roughness_anisotropy": (0.0, 0.8), "fuzz_weight": (0.0, 1.0),
        "coat_weight": (0.0, 1.0), "coat_roughness": (0.05, 0.6), "coat_darkening": (0.0, 1.0),
        "thin_film_weight": (0.0, 1.0), "emission_luminance": (0.0, 0.5),
        "subsurface_weight": (0.0, 1.0), "geometry_opacity": (0.3, 1.0),
    },
}


def random_materialx_material(rng: np.random.Generator, nodedef: str) -> Material:
    """One MaterialX surface node with random values for its artist inputs
    (some left at the library default), as the sync reads a USD network."""
    from lightspeed.specialize.materialx_library import node_definition

    surf = f"{MAT}/Surface"
    definition = node_definition(nodedef)
    inputs = {}
    for name, (low, high) in MATERIALX_SURFACES[nodedef].items():
        if rng.uniform() < 0.3:
            continue
        width = definition.input(name).ir_type.width
        value = rng.uniform(low, high, width)
        inputs[name] = shader_input(surf, name, float(value[0]) if width == 1 else tuple(value))
    nodes = {surf: ShaderNode(surf, nodedef, inputs)}
    return Material(MAT, 1, nodes, Connection(surf, "out"))


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2 ** 31), nodedef=st.sampled_from(sorted(MATERIALX_SURFACES)),
       edit_count=st.integers(0, 5),
       kinds=st.lists(st.sampled_from(["sphere", "rect", "distant", "dome"]), min_size=1,
                      max_size=2))
def test_static_plus_dynamic_equals_the_full_materialx_surface_for_any_edit(
        seed, nodedef, edit_count, kinds):
    """Issue 15's split equivalence: standard_surface and open_pbr_surface,
    expanded from the MaterialX library's graphs, split for any subset of
    their inputs and re-shaded with new values, equal the full program."""
    rng = np.random.default_rng(seed)
    program = lower_material(random_materialx_material(rng, nodedef)).surface
    names = sorted(MATERIALX_SURFACES[nodedef])
    edits = [f"*.inputs:{names[i]}" for i in rng.choice(len(names), edit_count, replace=False)]
    edits = [g for g in edits if not g.endswith(("opacity", "geometry_opacity"))]
    n = 48
    st_values = rng.uniform(0, 2, (n, 2))
    tangents = (np.tile(np.float32([1, 0, 0]), (n, 1)), np.tile(np.float32([0, 1, 0]), (n, 1)))
    points = shading_points(n, rng, LiteralPrimvars(tangents=tangents, st=st_values))
    lights = [light(k, rng, i) for i, k in enumerate(kinds)]
    split_and_compare(program, points, lights, edits, new_values(program, edits, rng),
                      atol=2e-6)


def test_a_lobe_mixed_in_by_a_fixed_weight_of_zero_or_one_is_folded_away():
    """MaterialX graphs blend lobes with mix(base, lobe, weight); with the
    weight bound to 0 the lobe is dead code, with 1 the base is: open_pbr's
    thin-film lobe alone was ~800 dynamic operations per light."""
    from lightspeed.specialize.ir_simplify import bind_parameters, simplify

    b = ProgramBuilder("mix", "surface")
    u = b.primvar("u", FLOAT, 0.0)
    w = b.param("w", FLOAT, 0.0, path="/M.inputs:w")
    b.output("Ci", color(call_mix(u, call_sin(u), w)))
    program = b.build()
    ops = lambda p: {e.op for e in p.walk_expressions() if isinstance(e, ir.Call)}  # noqa: E731
    assert "sin" not in ops(simplify(bind_parameters(program, set())))
    program.params["w"].default = 1.0
    folded = simplify(bind_parameters(program, set()))
    assert "sin" in ops(folded) and "mix" not in ops(folded)
    assert "mix" in ops(simplify(bind_parameters(program, {"w"})))  # editable: kept


def call_mix(a, b, t):
    return ir.call("mix", a, b, t)


def call_sin(x):
    return ir.call("sin", x)
