"""MaterialX pbrlib closures as direct lighting (specialize/materialx_closures.py).

Each BSDF node is lowered through its registered implementation (a
`NodeCall` on a small `LoweringContext` of this file) into a `surface`
program, run by the interpreter under one delta light per shading point
(the light's program reads its unit direction from the point's ``P``), so
``Ci`` is the node's reflection-pass response ``f cos(theta_l)`` times the
light's ``Cl``; a ``layer`` over a white Lambertian base exposes the
throughput.  The oracles, each independent of the module:

* float64 numpy transcriptions of the MaterialX 1.39 BSDFs written below
  from the specification's formulas (GGX D and G2, the Fresnel models, the
  albedo fits, Oren-Nayar, Burley, sheen, the Burley diffusion integral),
  over random normals, views, lights, tangents and per-point parameters;
* MaterialX's own generated GLSL surface shader - a ``surface`` of the
  nodes, one directional light bound through ``bindLightShader``, no
  environment, no shadow map - run on the machine's OpenGL (Mesa llvmpipe
  without a GPU) for random normals, tangents and view directions; also the
  whole shading models (standard_surface, open_pbr_surface, gltf_pbr,
  UsdPreviewSurface, disney_principled) expanded by the front-end;
* closed forms (Lambertian standard_surface / open_pbr without specular, a
  metal at normal incidence reflecting its base colour), reciprocity where
  the model is reciprocal, non-negativity, white-furnace energy bounds of
  layer/mix/add by hemisphere quadrature;
* the specializing compiler and our GLSL back end: static numpy plus
  dynamic GLSL equals the full program, with inputs edited.
"""
from __future__ import annotations

import math
import re
import zlib

import numpy as np
import pytest

from lightspeed.specialize import ir
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir import COLOR, FLOAT, FLOAT2, VECTOR, Const
from lightspeed.specialize.ir_builder import ProgramBuilder, call, color, normalize
from lightspeed.specialize.materialx_closures import emit_surface
from lightspeed.specialize.materialx_library import node_definition
from lightspeed.specialize.materialx_nodes import NodeCall, implementation_for
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

from literal_primvars import LiteralPrimvars

EPS = 1e-8
TANGENT_PRIMVAR = "mx_test_tangent"


# ---------------------------------------------------------------------------
# Lowering and running


class PointGeometry:
    """The `LoweringContext` of these tests: Nworld is the point's N, Tworld
    a per-point primvar, the view direction the point's I."""

    def __init__(self, b: ProgramBuilder):
        self.b = b
        self.diagnostics = Diagnostics()

    def normal(self, space):
        return call("to_vector", normalize(self.b.global_("N")))

    def tangent(self, space):
        return normalize(self.b.primvar(TANGENT_PRIMVAR, VECTOR, ir.as_expr((1.0, 0.0, 0.0))))

    def bitangent(self, space):
        return call("cross", self.normal(space), self.tangent(space))

    def view_direction(self, space):
        return call("to_vector", self.b.global_("I"))

    def position(self, space):
        return self.b.global_("P")

    def texcoord(self, index, type):
        return ir.as_expr((0.0,) * type.width)

    def primvar(self, name, type, fallback):
        return self.b.primvar(name, type, fallback)

    def time(self):
        return ir.as_expr(0.0)

    def frame(self):
        return ir.as_expr(1.0)


def literal(value, t):
    if isinstance(value, ir.Expr):
        return value
    if t == ir.BOOL:
        return Const(bool(value), ir.BOOL)
    if t.width > 1 and np.ndim(value) == 0:
        value = (float(value),) * t.width
    return Const(value, t)


def lower(ctx, nodedef, tokens=None, **inputs):
    """One node through its registered implementation; unlisted inputs take
    the library defaults (Nworld, Tworld for the geometric ones)."""
    definition = node_definition(nodedef)
    assert definition is not None, nodedef
    if definition.implementation == "nodegraph":
        # standard_surface, open_pbr_surface, ...: the front-end expands the
        # library's graph (its inner nodes through the registry).
        from lightspeed.specialize.materialx_frontend import lower_node

        given = {name: value if definition.input(name).is_closure
                 else literal(value, definition.input(name).ir_type)
                 for name, value in inputs.items()}
        outputs = lower_node(ctx, definition, given, dict(tokens or {}))
        return outputs if len(outputs) > 1 else next(iter(outputs.values()))
    resolved, toks = {}, {}
    for inp in definition.inputs:
        if inp.is_token:
            toks[inp.name] = str(inp.default or "")
        elif inp.name in inputs:
            value = inputs[inp.name]
            resolved[inp.name] = value if inp.is_closure else literal(value, inp.ir_type)
        elif inp.is_closure:
            resolved[inp.name] = None
        elif inp.default_geomprop == "Nworld":
            resolved[inp.name] = ctx.normal("world")
        elif inp.default_geomprop == "Tworld":
            resolved[inp.name] = ctx.tangent("world")
        else:
            resolved[inp.name] = literal(inp.default, inp.ir_type)
    toks.update(tokens or {})
    outputs = implementation_for(definition)(NodeCall(definition, resolved, toks, ctx))
    return outputs if len(outputs) > 1 else outputs["out"]


def surface_program(build, kind="surface"):
    """``build(ctx)`` returns a BSDF (wrapped in a ``surface``) or a
    surfaceshader; the program is what `emit_surface` makes of it."""
    from lightspeed.specialize.materialx_closures import BSDF

    b = ProgramBuilder("test:mx", kind)
    ctx = PointGeometry(b)
    shader = build(ctx)
    if isinstance(shader, BSDF):
        shader = lower(ctx, "ND_surface", bsdf=shader)
    emit_surface(ctx, shader)
    return b.build()


def light_from_p(cl=(1.0, 1.0, 1.0), diffuse=1.0, specular=1.0):
    """A delta light whose unit direction is the shading point's P."""
    b = ProgramBuilder("test:light", "light")
    b.output("L", call("to_vector", normalize(b.global_("P"))))
    b.output("Cl", color(*map(float, cl)))
    b.output("light_diffuse", ir.as_expr(float(diffuse)))
    b.output("light_specular", ir.as_expr(float(specular)))
    return LightInstance(b.build(), {}, 1, 0)


def run(program, n, v, l, t=None, lights=None, primvars=None):
    """Run ``program`` at points with normal n, view v (towards the eye),
    light direction l and tangent t (arrays of shape (k, 3))."""
    k = len(n)
    f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    g = {"P": f32(l), "N": f32(n), "Ng": f32(n), "I": f32(-np.asarray(v)),
         "time": np.zeros(k, np.float32), "seed": np.arange(k, dtype=np.int64),
         "prim_id": np.ones(k, np.int64)}
    values = {TANGENT_PRIMVAR: f32(np.tile((1.0, 0.0, 0.0), (k, 1)) if t is None else t)}
    values.update(primvars or {})
    pts = ShadingPoints(k, g, ShadingServices(), LiteralPrimvars(**values))
    return run_program(program, pts, lights=[light_from_p()] if lights is None else lights)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def dot(a, b):
    return np.sum(np.asarray(a) * np.asarray(b), axis=-1)


def random_frames(rng, k, back_faces=True):
    """Random unit N, V, L, T; V on either side of N when ``back_faces``."""
    n = unit(rng.normal(size=(k, 3)))
    v = unit(rng.normal(size=(k, 3)))
    if not back_faces:
        v = np.where((dot(n, v) < 0)[:, None], -v, v)
    l = unit(rng.normal(size=(k, 3)))
    # Lights mostly above the (face-forwarded) surface, some below.
    nf = np.where((dot(n, v) < 0)[:, None], -n, n)
    flip = (dot(nf, l) < 0) & (rng.random(k) < 0.8)
    l = np.where(flip[:, None], l - 2 * dot(nf, l)[:, None] * nf, l)
    t = unit(rng.normal(size=(k, 3)))
    return n, v, l, t


# ---------------------------------------------------------------------------
# Oracle: MaterialX's own generated GLSL


@pytest.fixture(scope="module")
def gl():
    """A headless GL 4.3 context (a missing one fails or skips by the
    suite's rule, tests/conftest.py)."""
    import moderngl

    context = moderngl.create_context(standalone=True, backend="egl", require=430)
    yield context
    context.release()


_VERTEX = """#version 400
void main() {
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""


def _mx_value(mx, value, mx_type):
    if mx_type == "color3":
        return mx.Color3(*map(float, value))
    if mx_type == "vector2":
        return mx.Vector2(*map(float, value))
    if mx_type == "vector3":
        return mx.Vector3(*map(float, value))
    if mx_type == "boolean":
        return bool(value)
    if mx_type == "string":
        return str(value)
    return float(value)


def materialx_glsl(nodes, terminal):
    """The pixel shader MaterialX generates for a small document: ``nodes``
    is a list of (name, category, type, {input: value or ("node", name)}),
    ``terminal`` the surfaceshader node's name."""
    import MaterialX as mx
    from MaterialX import PyMaterialXGenGlsl as mx_glsl
    from MaterialX import PyMaterialXGenShader as mx_gen

    from lightspeed.specialize.materialx_library import library

    doc = mx.createDocument()
    doc.importLibrary(library())
    made = {}
    for name, category, mx_type, inputs in nodes:
        element = doc.addNode(category, name, mx_type)
        element.setNodeDefString(_nodedef_for(category, mx_type, inputs))
        made[name] = element
        nodedef = element.getNodeDef()
        for input_name, value in inputs.items():
            if isinstance(value, tuple) and value and value[0] == "node":
                element.setConnectedNode(input_name, made[value[1]])
            else:
                declared = nodedef.getActiveInput(input_name)
                element.setInputValue(input_name, _mx_value(mx, value, declared.getType()),
                                      declared.getType())
    generator = mx_glsl.GlslShaderGenerator.create()
    context = mx_gen.GenContext(generator)
    context.registerSourceCodeSearchPath(mx.getDefaultDataSearchPath())
    options = context.getOptions()
    options.hwMaxActiveLightSources = 1
    environment = mx_gen.HwSpecularEnvironmentMethod
    options.hwSpecularEnvironmentMethod = environment.SPECULAR_ENVIRONMENT_NONE
    options.hwShadowMap = False
    options.hwTransparency = True
    mx_gen.HwShaderGenerator.bindLightShader(library().getNodeDef("ND_directional_light"), 1,
                                             context)
    shader = generator.generate("oracle", made[terminal], context)
    return shader.getSourceCode(mx_gen.PIXEL_STAGE)


def _harness(source):
    """MaterialX's pixel shader with its vertex inputs read per fragment
    from float textures (one shading point per texel)."""
    block = re.search(r"in VertexData\s*\{(.*?)\}\s*vd;", source, re.S)
    body = block.group(1) if block else ""
    members = re.findall(r"(vec[234]|float)\s+(\w+);", body)
    decl = ("struct VertexData_ {" + body + "};\nVertexData_ vd;\n") if block else ""
    decl += "".join(f"uniform sampler2D ls_{name};\n" for _, name in members)
    if "u_refractionTwoSided" in source and "uniform bool u_refractionTwoSided" not in source:
        # MaterialX 1.39.5 reads it without declaring it when there is no
        # environment lighting.
        decl += "uniform bool u_refractionTwoSided = false;\n"
    at = block.start() if block else source.index("void main()")
    source = source[:at] + decl + source[block.end() if block else at:]
    swizzle = {"float": "x", "vec2": "xy", "vec3": "xyz", "vec4": "xyzw"}
    fill = "".join(f"    vd.{name} = texelFetch(ls_{name}, ivec2(gl_FragCoord.xy), 0)."
                   f"{swizzle[t]};\n" for t, name in members)
    source = source.replace("void main()\n{\n", "void main()\n{\n" + fill, 1)
    return source, [m[1] for m in members]


def run_materialx(gl, source, n, v, t, light_dir, width=32):
    """MaterialX's colour and alpha at each point under one directional
    light of unit colour towards ``light_dir``.

    Each point fills a 2x2 block of fragments with the same normal and
    tangent and positions 1e-4 apart at distance 1e3 along -V, so the
    screen-space curvature |fwidth(N)| / |fwidth(P)| subsurface_bsdf reads
    is 0, as a flat surface's is."""
    import moderngl

    source, members = _harness(source)
    k = len(n)
    height = -(-k // width)
    offsets = np.array([[0.0, 0.0, 0.0], [1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [1e-4, 1e-4, 0.0]])
    arrays = {"normalWorld": n, "tangentWorld": t, "bitangentWorld": np.cross(n, t)}
    program = gl.program(vertex_shader=_VERTEX, fragment_shader=source)
    textures = []
    for unit_index, name in enumerate(members):
        data = np.zeros((height, 2, width, 2, 4), np.float32)
        for q, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            block = np.zeros((height * width, 3))
            if name == "positionWorld":
                block[:k] = -1e3 * np.asarray(v) + offsets[q]
            else:
                block[:k] = arrays.get(name, np.zeros((k, 3)))
            data[:, dy, :, dx, :3] = block.reshape(height, width, 3)
        tex = gl.texture((2 * width, 2 * height), 4, data.tobytes(), dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.use(unit_index)
        if f"ls_{name}" in program:  # unused inputs are optimised away
            program[f"ls_{name}"] = unit_index
        textures.append(tex)
    uniforms = {"u_numActiveLightSources": 1, "u_lightData[0].type": 1,
                "u_lightData[0].direction": tuple(float(x) for x in -np.asarray(light_dir)),
                "u_lightData[0].color": (1.0, 1.0, 1.0), "u_lightData[0].intensity": 1.0,
                "u_viewPosition": (0.0, 0.0, 0.0)}
    for name, value in uniforms.items():
        if name in program:
            program[name] = value
    target = gl.texture((2 * width, 2 * height), 4, dtype="f4")
    fbo = gl.framebuffer(color_attachments=[target])
    fbo.use()
    vao = gl.vertex_array(program, [])
    vao.render(moderngl.TRIANGLES, vertices=3)
    pixels = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)
    out = pixels.reshape(height, 2, width, 2, 4)[:, 0, :, 0].reshape(-1, 4)[:k]
    for obj in (*textures, vao, fbo, target, program):
        obj.release()
    return out


def build_ir(nodes, terminal):
    """The same document lowered through our registry."""
    def build(ctx):
        made = {}
        for name, category, mx_type, inputs in nodes:
            nodedef = _nodedef_for(category, mx_type, inputs)
            kwargs, tokens = {}, {}
            definition = node_definition(nodedef)
            for key, value in inputs.items():
                if isinstance(value, tuple) and value[:1] == ("node",):
                    kwargs[key] = made[value[1]]
                elif definition.input(key).is_token:
                    tokens[key] = value
                else:
                    kwargs[key] = value
            made[name] = lower(ctx, nodedef, tokens, **kwargs)
        return made[terminal]
    return build


_NODEDEFS = {("layer", "BSDF"): "ND_layer_bsdf", ("mix", "BSDF"): "ND_mix_bsdf",
             ("mix", "EDF"): "ND_mix_edf", ("mix", "surfaceshader"): "ND_mix_surfaceshader",
             ("add", "BSDF"): "ND_add_bsdf", ("add", "EDF"): "ND_add_edf"}


_SHADER_NODEDEFS = {"standard_surface": "ND_standard_surface_surfaceshader",
                    "open_pbr_surface": "ND_open_pbr_surface_surfaceshader",
                    "gltf_pbr": "ND_gltf_pbr_surfaceshader",
                    "UsdPreviewSurface": "ND_UsdPreviewSurface_surfaceshader",
                    "disney_principled": "ND_disney_principled"}


def _nodedef_for(category, mx_type, inputs):
    if category in _SHADER_NODEDEFS:
        return _SHADER_NODEDEFS[category]
    if (category, mx_type) in _NODEDEFS:
        return _NODEDEFS[(category, mx_type)]
    if category == "multiply":
        weight = inputs.get("in2", 1.0)
        suffix = "C" if np.ndim(weight) else "F"
        return f"ND_multiply_{mx_type.lower()}{suffix}"
    if category == "surface":
        return "ND_surface"
    return f"ND_{category}"


def node(name, category, mx_type="BSDF", **inputs):
    return (name, category, mx_type, inputs)


def ref(name):
    return ("node", name)


def surface(*nodes, top=None, **surface_inputs):
    """A document: ``nodes`` then a ``surface`` of ``top`` (default: the last
    node) named "surf"."""
    top = top or nodes[-1][0]
    return list(nodes) + [node("surf", "surface", "surfaceshader", bsdf=ref(top),
                               **surface_inputs)], "surf"


ORACLE_CASES = {
    "oren_nayar": surface(node("b", "oren_nayar_diffuse_bsdf", color=(0.8, 0.5, 0.2),
                               roughness=0.6, weight=0.9)),
    "oren_nayar_eon": surface(node("b", "oren_nayar_diffuse_bsdf", color=(0.9, 0.6, 0.3),
                                   roughness=0.7, energy_compensation=True)),
    "burley": surface(node("b", "burley_diffuse_bsdf", color=(0.3, 0.6, 0.9), roughness=0.4)),
    "translucent": surface(node("b", "translucent_bsdf", color=(0.7, 0.8, 0.2), weight=0.8)),
    "subsurface": surface(node("b", "subsurface_bsdf", color=(0.9, 0.4, 0.3),
                               radius=(0.5, 1.0, 2.0))),
    "dielectric": surface(node("b", "dielectric_bsdf", ior=1.6, roughness=(0.3, 0.1),
                               tint=(1.0, 0.9, 0.8), weight=0.9)),
    "dielectric_rt": surface(node("b", "dielectric_bsdf", ior=1.33, roughness=(0.2, 0.2),
                                  scatter_mode="RT")),
    "dielectric_retro": surface(node("b", "dielectric_bsdf", roughness=(0.25, 0.4),
                                     retroreflective=True)),
    "dielectric_thinfilm": surface(node("b", "dielectric_bsdf", roughness=(0.3, 0.3),
                                        thinfilm_thickness=450.0, thinfilm_ior=1.35)),
    "conductor": surface(node("b", "conductor_bsdf", roughness=(0.2, 0.45),
                              ior=(0.27, 0.68, 1.32), extinction=(3.6, 2.6, 2.3))),
    "conductor_thinfilm": surface(node("b", "conductor_bsdf", roughness=(0.35, 0.35),
                                       thinfilm_thickness=300.0, thinfilm_ior=1.6)),
    "schlick": surface(node("b", "generalized_schlick_bsdf", color0=(0.9, 0.6, 0.2),
                            color82=(0.7, 0.8, 0.9), color90=(1.0, 0.95, 0.9), exponent=4.0,
                            roughness=(0.3, 0.15), weight=0.8)),
    "schlick_thinfilm": surface(node("b", "generalized_schlick_bsdf", color0=(0.2, 0.3, 0.4),
                                     roughness=(0.3, 0.3), thinfilm_thickness=600.0,
                                     thinfilm_ior=1.5)),
    "sheen": surface(node("b", "sheen_bsdf", color=(0.9, 0.7, 0.8), roughness=0.4)),
    "sheen_zeltner": surface(node("b", "sheen_bsdf", color=(0.5, 0.9, 0.7), roughness=0.35,
                                  mode="zeltner")),
    "layer": surface(node("base", "oren_nayar_diffuse_bsdf", color=(0.6, 0.5, 0.4)),
                     node("top", "dielectric_bsdf", ior=1.5, roughness=(0.2, 0.2)),
                     node("b", "layer", top=ref("top"), base=ref("base"))),
    "layer_transmission": surface(
        node("base", "burley_diffuse_bsdf", color=(0.2, 0.7, 0.4), roughness=0.5),
        node("top", "dielectric_bsdf", roughness=(0.1, 0.1), scatter_mode="T"),
        node("b", "layer", top=ref("top"), base=ref("base"))),
    "layer_sheen_schlick": surface(
        node("base", "oren_nayar_diffuse_bsdf", color=(0.5, 0.5, 0.5)),
        node("spec", "generalized_schlick_bsdf", color0=(0.04, 0.04, 0.04),
             roughness=(0.4, 0.4)),
        node("l1", "layer", top=ref("spec"), base=ref("base")),
        node("fuzz", "sheen_bsdf", color=(0.8, 0.8, 1.0), roughness=0.5, mode="zeltner"),
        node("b", "layer", top=ref("fuzz"), base=ref("l1"))),
    "mix": surface(node("fg", "conductor_bsdf", roughness=(0.3, 0.3)),
                   node("bg", "burley_diffuse_bsdf", color=(0.4, 0.4, 0.8)),
                   node("b", "mix", fg=ref("fg"), bg=ref("bg"), mix=0.3)),
    "add_multiply": surface(
        node("d", "oren_nayar_diffuse_bsdf", color=(0.5, 0.6, 0.7)),
        node("dc", "multiply", in1=ref("d"), in2=(0.9, 0.5, 1.4)),
        node("s", "sheen_bsdf", roughness=0.6),
        node("sf", "multiply", in1=ref("s"), in2=0.5),
        node("b", "add", in1=ref("dc"), in2=ref("sf"))),
    "weight_zero": surface(
        node("base", "oren_nayar_diffuse_bsdf", color=(0.5, 0.6, 0.7)),
        node("top", "dielectric_bsdf", weight=0.0),
        node("b", "layer", top=ref("top"), base=ref("base"))),
    "emission_opacity": (
        [node("d", "oren_nayar_diffuse_bsdf", color=(0.5, 0.5, 0.5)),
         node("e", "uniform_edf", "EDF", color=(0.3, 0.2, 0.1)),
         node("g", "generalized_schlick_edf", "EDF", color0=(1.0, 0.5, 0.2),
              color90=(0.2, 0.5, 1.0), exponent=3.0, base=ref("e")),
         node("surf", "surface", "surfaceshader", bsdf=ref("d"), edf=ref("g"),
              opacity=0.6)], "surf"),
    "mix_surfaces": (
        [node("d", "dielectric_bsdf", roughness=(0.3, 0.3)),
         node("s1", "surface", "surfaceshader", bsdf=ref("d"), opacity=0.8),
         node("o", "oren_nayar_diffuse_bsdf", color=(0.7, 0.2, 0.2)),
         node("e", "uniform_edf", "EDF", color=(0.1, 0.3, 0.2)),
         node("s2", "surface", "surfaceshader", bsdf=ref("o"), edf=ref("e"), opacity=0.4),
         node("surf", "mix", "surfaceshader", fg=ref("s1"), bg=ref("s2"), mix=0.35)], "surf"),
    # MaterialX applies opacity only when a BSDF is connected.
    "emission_only": ([node("e", "uniform_edf", "EDF", color=(0.3, 0.2, 0.1)),
                       node("surf", "surface", "surfaceshader", edf=ref("e"), opacity=0.5)],
                      "surf"),
    # (MaterialX 1.39.5 drops a surface_unlit's call inside a mix of
    # surfaceshaders, so the unlit shader is checked on its own.)
    "unlit": ([node("unlit", "surface_unlit", "surfaceshader", emission=2.0,
                    emission_color=(0.2, 0.4, 0.6), transmission=0.5,
                    transmission_color=(0.9, 0.5, 0.1), opacity=0.7)], "unlit"),
}


def shader_case(category, **inputs):
    return [node("surf", category, "surfaceshader", **inputs)], "surf"


# Whole shading models: the library's node graphs expanded by the front-end
# (their value nodes lowered by the other MaterialX category modules).
SHADER_CASES = {
    "standard_surface": shader_case("standard_surface"),
    "standard_surface_metal_coat_sheen": shader_case(
        "standard_surface", metalness=1.0, base_color=(0.9, 0.6, 0.3), specular_roughness=0.35,
        specular_anisotropy=0.6, specular_rotation=0.2, coat=0.7, coat_roughness=0.2,
        coat_color=(0.9, 0.95, 1.0), sheen=0.5, sheen_roughness=0.4,
        thin_film_thickness=350.0, thin_film_IOR=1.4),
    "standard_surface_transmission_subsurface": shader_case(
        "standard_surface", transmission=0.6, subsurface=0.5, subsurface_color=(0.9, 0.3, 0.2),
        diffuse_roughness=0.6, specular_IOR=1.33, emission=0.3, opacity=(0.8, 0.6, 0.4)),
    "open_pbr_surface": shader_case("open_pbr_surface"),
    "open_pbr_surface_fuzz_coat_metal": shader_case(
        "open_pbr_surface", base_metalness=0.7, base_diffuse_roughness=0.5,
        specular_roughness=0.4, specular_roughness_anisotropy=0.5, coat_weight=0.6,
        coat_darkening=0.5, fuzz_weight=0.7, fuzz_roughness=0.4, thin_film_weight=0.5,
        thin_film_thickness=0.4, emission_luminance=0.2, geometry_opacity=0.7),
    "open_pbr_surface_transmission": shader_case(
        "open_pbr_surface", transmission_weight=0.7, subsurface_weight=0.3,
        geometry_thin_walled=True),
    "gltf_pbr": shader_case("gltf_pbr", metallic=0.3, roughness=0.4, clearcoat=0.5,
                            sheen_color=(0.5, 0.4, 0.3), iridescence=0.5),
    "UsdPreviewSurface": shader_case("UsdPreviewSurface", metallic=0.4, roughness=0.3,
                                     clearcoat=0.5, opacity=0.8),
    "disney_principled": shader_case("disney_principled", metallic=0.2, sheen=0.4,
                                     clearcoat=0.3, subsurface=0.2, specTrans=0.3),
}


@pytest.mark.parametrize("case", sorted(ORACLE_CASES) + sorted(SHADER_CASES))
def test_matches_materialx_generated_glsl(gl, case):
    nodes, terminal = ORACLE_CASES[case] if case in ORACLE_CASES else SHADER_CASES[case]
    if case in SHADER_CASES:
        from lightspeed.specialize.materialx_frontend import definition_support

        reason = definition_support(_SHADER_NODEDEFS[nodes[0][1]])
        if reason is not None:
            pytest.skip(f"not lowered yet: {reason}")
    rng = np.random.default_rng(zlib.crc32(case.encode()))
    k = 512
    n, v, _, t = random_frames(rng, k)
    light_dir = unit(np.array([0.35, -0.25, 0.9]))
    expected = run_materialx(gl, materialx_glsl(nodes, terminal), n, v, t, light_dir)
    program = surface_program(build_ir(nodes, terminal))
    out = run(program, n, v, np.tile(light_dir, (k, 1)), t)
    scale = max(np.abs(expected[:, :3]).max(), 1e-6)
    # MaterialX integrates the diffusion profile with cos(acos(N.L) + x):
    # llvmpipe's float32 acos/cos leave it 5e-4 off a float64 evaluation,
    # which ours matches to 1e-6 (cos and sin of theta directly).
    rtol, atol = (1e-3, 1e-4) if case == "subsurface" else (1e-4, 2e-5)
    np.testing.assert_allclose(out["Ci"], expected[:, :3], rtol=rtol, atol=atol * scale)
    np.testing.assert_allclose(out["Oi"], expected[:, 3], atol=2e-4)


# ---------------------------------------------------------------------------
# Oracle: float64 transcriptions of the MaterialX 1.39 BSDFs


def clamp_eps(x):
    return np.clip(x, EPS, 1.0)


def forward_facing(n, v):
    return np.where((dot(n, v) < 0)[:, None], -n, n)


def col(x):
    return np.asarray(x, np.float64)[:, None] if np.ndim(x) == 1 else np.asarray(x)


def ref_oren_nayar(n, v, l, colour, r, weight, compensated):
    n = forward_facing(n, v)
    nv, nl, lv = clamp_eps(dot(n, v)), clamp_eps(dot(n, l)), clamp_eps(dot(l, v))
    s = lv - nl * nv
    if not compensated:
        s2 = r * r
        a = 1.0 - 0.5 * s2 / (s2 + 0.33)
        b = 0.45 * s2 / (s2 + 0.09)
        f = col(a + b * np.where(s > 0, s / np.maximum(nl, nv), 0.0)) * colour
    else:
        c1, c2 = 0.5 - 2.0 / (3.0 * math.pi), 2.0 / 3.0 - 28.0 / (15.0 * math.pi)
        a = 1.0 / (1.0 + c1 * r)
        stinv = np.where(s > 0, s / np.maximum(nl, nv), s)
        single = colour * col(a * (1.0 + r * stinv))

        def albedo(mu):
            si = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
            g = si * (np.arccos(mu) - si * mu) + 2.0 / 3.0 * ((si / mu) * (1.0 - si ** 3) - si)
            return a + r * a * g / math.pi
        avg = a * (1.0 + c2 * r)
        ms = colour ** 2 * col(avg) / (1.0 - colour * col(np.maximum(0.0, 1.0 - avg)))
        f = single + ms * col(np.maximum(EPS, 1 - albedo(nv)) * np.maximum(EPS, 1 - albedo(nl))
                              / np.maximum(EPS, 1 - avg))
    return f * col(weight * nl / math.pi)


def ref_burley(n, v, l, colour, r, weight):
    n = forward_facing(n, v)
    nv, nl = clamp_eps(dot(n, v)), clamp_eps(dot(n, l))
    ldh = clamp_eps(dot(l, unit(l + v)))
    f90 = 0.5 + 2.0 * r * ldh ** 2
    schlick = lambda c: 1.0 + (f90 - 1.0) * np.clip(1 - c, 0, 1) ** 5  # noqa: E731
    return colour * col(weight * nl / math.pi * schlick(nl) * schlick(nv))


def ref_translucent(n, v, l, colour, weight):
    return colour * col(weight * np.clip(dot(-n, l), 0, 1) / math.pi)


def ref_subsurface(n, v, l, colour, radius, weight):
    """MaterialX's Burley diffusion integral over a sphere of radius 100."""
    n = forward_facing(n, v)
    theta = np.arccos(np.clip(dot(n, l), -1, 1))
    shape = 1.0 / np.maximum(radius, 0.1)
    sum_d = sum_r = 0.0
    for i in range(32):
        x = -math.pi + (i + 0.5) * 2 * math.pi / 32
        dist = 100.0 * abs(2 * math.sin(x / 2))
        profile = (np.exp(-shape * dist) + np.exp(-shape * dist / 3)) / dist
        sum_d = sum_d + profile * col(np.maximum(np.cos(theta + x), 0.0))
        sum_r = sum_r + profile
    return colour * sum_d / sum_r / math.pi * col(weight)


def ggx_albedo_fit(x, y):
    """Rational fit of GGX directional albedo: (A, B) with E = F0 A + F90 B."""
    c = np.array([[0.1003, 0.9345, 1.0, 1.0], [-0.6303, -2.323, -1.765, 0.2281],
                  [9.748, 2.229, 8.263, 15.94], [-2.038, -3.748, 11.53, -55.83],
                  [29.34, 1.424, 28.96, 13.08], [-8.245, -0.7684, -7.507, 41.26],
                  [-26.44, 1.436, -36.11, 54.9], [19.99, 0.2913, 15.86, 300.2],
                  [-5.448, 0.6286, 33.37, -285.1]])
    basis = np.stack([np.ones_like(x), x, y, x * y, x * x, y * y, x * x * y, x * y * y,
                      x * x * y * y], -1)
    r = basis @ c
    return np.clip(r[:, 0] / r[:, 2], 0, 1), np.clip(r[:, 1] / r[:, 3], 0, 1)


def fresnel_dielectric_ref(c, eta):
    g2 = eta ** 2 + c ** 2 - 1
    g = np.sqrt(np.maximum(g2, 0))
    f = 0.5 * ((g - c) / (g + c)) ** 2 * (1 + ((c * (g + c) - 1) / (c * (g - c) + 1)) ** 2)
    return np.where(g2 < 0, 1.0, f)


def fresnel_conductor_ref(c, n, k):
    """Unpolarized conductor Fresnel (exact, per channel)."""
    c = col(np.clip(c, 0, 1))
    c2, s2 = c * c, 1 - c * c
    t0 = n * n - k * k - s2
    a2b2 = np.sqrt(t0 * t0 + 4 * n * n * k * k)
    a = np.sqrt(np.maximum(0.5 * (a2b2 + t0), 0))
    rs = (a2b2 + c2 - 2 * a * c) / (a2b2 + c2 + 2 * a * c)
    rp = rs * (c2 * a2b2 + s2 * s2 - 2 * a * c * s2) / (c2 * a2b2 + s2 * s2 + 2 * a * c * s2)
    return 0.5 * (rp + rs)


def fresnel_f82_ref(c, f0, f82, f90, exponent):
    """Hoffman's generalized Schlick with the F82 tint."""
    c = col(np.clip(c, 0, 1))
    cmax = 1.0 / 7.0
    e = col(exponent)
    a = (f0 + (f90 - f0) * (1 - cmax) ** e) * (1 - f82) / (cmax * (1 - cmax) ** 6)
    return f0 + (f90 - f0) * (1 - c) ** e - a * c * (1 - c) ** 6


def ref_ggx(n, v, l, t, alpha, fresnel, retro=False):
    """GGX reflection as MaterialX evaluates it: (response / weight before
    tint, energy compensation, (A, B) albedo fit, N.V)."""
    if retro:
        v = -v + 2 * col(dot(n, v)) * n
    n = forward_facing(n, v)
    nv = clamp_eps(dot(n, v))
    a = np.clip(alpha, EPS, 1)
    ax, ay = a[:, 0], a[:, 1]
    avg = np.sqrt(ax * ay)
    x = unit(t - col(dot(t, n)) * n)
    y = np.cross(n, x)
    h = unit(l + v)
    nl, vh = clamp_eps(dot(n, l)), clamp_eps(dot(v, h))
    stretched = (dot(h, x) / ax) ** 2 + (dot(h, y) / ay) ** 2 + dot(h, n) ** 2
    d = 1 / (math.pi * ax * ay * stretched ** 2)
    a2 = avg ** 2
    lambda_l, lambda_v = np.sqrt(a2 + (1 - a2) * nl ** 2), np.sqrt(a2 + (1 - a2) * nv ** 2)
    g = 2 * nl * nv / (lambda_l * nv + lambda_v * nl)
    f = fresnel(vh)
    fa, fb = ggx_albedo_fit(nv, avg)
    e = fa + fb
    comp = 1 + f * col((1 - e) / e)
    return col(d * g / (4 * nv)) * f * comp, comp, (fa, fb)


def ref_sheen_imageworks(n, v, l, colour, r, weight):
    n = forward_facing(n, v)
    nv, nl = clamp_eps(dot(n, v)), clamp_eps(dot(n, l))
    nh = clamp_eps(dot(n, unit(l + v)))
    inv = 1 / np.maximum(r, 0.005)
    d = (2 + inv) * (1 - nh ** 2) ** (inv / 2) / (2 * math.pi)
    brdf = d / (4 * (nl + nv - nl * nv))
    num = 13.67300 - 68.78018 * nv + 799.08825 * r - 905.00061 * nv * r + 60.28956 * nv ** 2 \
        + 1086.96473 * r ** 2
    den = 1.0 + 61.57746 * nv + 442.78211 * r + 2597.49308 * nv * r + 121.81241 * nv ** 2 \
        + 3045.55075 * r ** 2
    albedo = np.clip(num / den, 0, 1)
    return colour * col(brdf * nl * weight), col(1 - albedo * weight) * np.ones(3)


def ref_sheen_zeltner(n, v, l, colour, r, weight):
    n = forward_facing(n, v)
    nv = clamp_eps(dot(n, v))
    r = np.clip(r, 0.01, 1)
    xl = v - n * col(nv)
    x = unit(xl)
    y = np.cross(n, x)
    w = np.stack([dot(x, l), dot(y, l), dot(n, l)], -1)
    a_inv = (2.58126 * nv + 0.813703 * r) * r / (1 + 0.310327 * nv ** 2 + 2.60994 * nv * r)
    b_inv = np.sqrt(1 - nv) * (r - 1) * r ** 3 / (0.0000254053 + 1.71228 * nv - 1.71506 * nv * r
                                                  + 1.34174 * r ** 2)
    wo = np.stack([a_inv * w[:, 0] + b_inv * w[:, 2], a_inv * w[:, 1], w[:, 2]], -1)
    brdf = np.maximum(wo[:, 2], 0) / math.pi * (a_inv / dot(wo, wo)) ** 2
    s = r * (0.0206607 + 1.58491 * r) / (0.0379424 + r * (1.32227 + r))
    m = r * (-0.193854 + r * (-1.14885 + r * (1.7932 - 0.95943 * r * r))) / (0.046391 + r)
    o = r * (0.000654023 + (-0.0207818 + 0.119681 * r) * r) / (1.26264 + r * (-1.92021 + r))
    albedo = np.exp(-0.5 * ((nv - m) / s) ** 2) / (s * math.sqrt(2 * math.pi)) + o
    return colour * col(albedo * brdf * weight), col(1 - albedo * weight) * np.ones(3)


def pv(ctx, name, t):
    """A per-point parameter read from the test's primvars."""
    return ctx.b.primvar(name, t, ir.as_expr((0.0,) * t.width if t.width > 1 else 0.0))


def white_base(ctx):
    """A white Lambertian base (Oren-Nayar at roughness 0): response N.L/pi."""
    return lower(ctx, "ND_oren_nayar_diffuse_bsdf", color=(1.0, 1.0, 1.0))


def compare(got, want, rtol=2e-4):
    scale = max(np.abs(want).max(), 1e-12)
    np.testing.assert_allclose(got, want, rtol=rtol, atol=1e-5 * scale)


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(11)
    k = 3000
    n, v, l, t = random_frames(rng, k)
    params = {"colour": rng.uniform(0, 1, (k, 3)), "rough": rng.uniform(0, 1, k),
              "weight": np.where(rng.random(k) < 0.1, 0.0, rng.uniform(0, 1, k)),
              "alpha": rng.uniform(0.05, 1.0, (k, 2)), "ior": rng.uniform(1.05, 2.5, k),
              "n": rng.uniform(0.1, 3.0, (k, 3)), "k": rng.uniform(0.0, 5.0, (k, 3)),
              "c0": rng.uniform(0, 1, (k, 3)), "c82": rng.uniform(0, 1, (k, 3)),
              "c90": rng.uniform(0, 1, (k, 3)), "exponent": rng.uniform(1, 8, k),
              "radius": rng.uniform(0.05, 3, (k, 3))}
    return n, v, l, t, params


def run_frames(frames, build, **kw):
    n, v, l, t, params = frames
    return run(surface_program(build, **kw), n, v, l, t, primvars=params)


@pytest.mark.parametrize("compensated", [False, True])
def test_oren_nayar_matches_its_formula(frames, compensated):
    n, v, l, t, p = frames
    out = run_frames(frames, lambda ctx: lower(
        ctx, "ND_oren_nayar_diffuse_bsdf", color=pv(ctx, "colour", COLOR),
        roughness=pv(ctx, "rough", FLOAT), weight=pv(ctx, "weight", FLOAT),
        energy_compensation=compensated))
    compare(out["Ci"], ref_oren_nayar(n, v, l, p["colour"], p["rough"], p["weight"], compensated))


def test_burley_translucent_and_subsurface_match_their_formulas(frames):
    n, v, l, t, p = frames
    for nodedef, want in (
            ("ND_burley_diffuse_bsdf", ref_burley(n, v, l, p["colour"], p["rough"], p["weight"])),
            ("ND_translucent_bsdf", ref_translucent(n, v, l, p["colour"], p["weight"])),
            ("ND_subsurface_bsdf", ref_subsurface(n, v, l, p["colour"], p["radius"],
                                                  p["weight"]))):
        def build(ctx, nodedef=nodedef):
            inputs = {"color": pv(ctx, "colour", COLOR), "weight": pv(ctx, "weight", FLOAT)}
            if "burley" in nodedef:
                inputs["roughness"] = pv(ctx, "rough", FLOAT)
            if "subsurface" in nodedef:
                inputs["radius"] = pv(ctx, "radius", COLOR)
            return lower(ctx, nodedef, **inputs)
        compare(run_frames(frames, build)["Ci"], want)


def _layered(ctx, top):
    return lower(ctx, "ND_layer_bsdf", top=top, base=white_base(ctx))


def _base_response(n, v, l):
    return col(clamp_eps(dot(forward_facing(n, v), l)) / math.pi) * np.ones(3)


@pytest.mark.parametrize("retro", [False, True])
def test_dielectric_response_and_throughput_match_the_formula(frames, retro):
    n, v, l, t, p = frames
    w = p["weight"]
    resp, comp, (fa, fb) = ref_ggx(n, v, l, t, p["alpha"],
                                   lambda c: col(fresnel_dielectric_ref(c, p["ior"])), retro)
    tint = p["colour"]
    want = resp * tint * col(w)
    f0 = ((p["ior"] - 1) / (p["ior"] + 1)) ** 2
    throughput = 1 - col((f0 * fa + fb) * w) * comp

    def top(ctx):
        return lower(ctx, "ND_dielectric_bsdf", tint=pv(ctx, "colour", COLOR),
                     ior=pv(ctx, "ior", FLOAT), roughness=pv(ctx, "alpha", FLOAT2),
                     weight=pv(ctx, "weight", FLOAT), retroreflective=retro)
    compare(run_frames(frames, top)["Ci"], want)
    layered = run_frames(frames, lambda ctx: _layered(ctx, top(ctx)))["Ci"]
    compare(layered, want + throughput * _base_response(n, v, l))


def test_conductor_matches_the_formula_and_transmits_nothing(frames):
    n, v, l, t, p = frames
    resp, _, _ = ref_ggx(n, v, l, t, p["alpha"],
                         lambda c: fresnel_conductor_ref(c, p["n"], p["k"]))
    want = resp * col(p["weight"])

    def top(ctx):
        return lower(ctx, "ND_conductor_bsdf", ior=pv(ctx, "n", COLOR),
                     extinction=pv(ctx, "k", COLOR), roughness=pv(ctx, "alpha", FLOAT2),
                     weight=pv(ctx, "weight", FLOAT))
    compare(run_frames(frames, top)["Ci"], want)
    compare(run_frames(frames, lambda ctx: _layered(ctx, top(ctx)))["Ci"], want)


def test_generalized_schlick_matches_the_f82_formula(frames):
    n, v, l, t, p = frames
    f0, f82, f90, w = p["c0"], p["c82"], p["c90"], p["weight"]
    resp, comp, (fa, fb) = ref_ggx(n, v, l, t, p["alpha"],
                                   lambda c: fresnel_f82_ref(c, f0, f82, f90, p["exponent"]))
    want = resp * col(w)
    albedo = (f0 * col(fa) + f90 * col(fb)) * comp
    throughput = col(1 - albedo.mean(-1) * w) * np.ones(3)

    def top(ctx):
        return lower(ctx, "ND_generalized_schlick_bsdf", color0=pv(ctx, "c0", COLOR),
                     color82=pv(ctx, "c82", COLOR), color90=pv(ctx, "c90", COLOR),
                     exponent=pv(ctx, "exponent", FLOAT), roughness=pv(ctx, "alpha", FLOAT2),
                     weight=pv(ctx, "weight", FLOAT))
    compare(run_frames(frames, top)["Ci"], want)
    compare(run_frames(frames, lambda ctx: _layered(ctx, top(ctx)))["Ci"],
            want + throughput * _base_response(n, v, l))


@pytest.mark.parametrize("mode", ["conty_kulla", "zeltner"])
def test_sheen_matches_its_formula(frames, mode):
    n, v, l, t, p = frames
    reference = ref_sheen_imageworks if mode == "conty_kulla" else ref_sheen_zeltner
    want, throughput = reference(n, v, l, p["colour"], p["rough"], p["weight"])
    # The gate: a weight below 1e-8 leaves MaterialX's initial BSDF(0, 1).
    gated = p["weight"] < EPS
    want[gated], throughput[gated] = 0.0, 1.0

    def top(ctx):
        return lower(ctx, "ND_sheen_bsdf", {"mode": mode}, color=pv(ctx, "colour", COLOR),
                     roughness=pv(ctx, "rough", FLOAT), weight=pv(ctx, "weight", FLOAT))
    compare(run_frames(frames, top)["Ci"], want)
    compare(run_frames(frames, lambda ctx: _layered(ctx, top(ctx)))["Ci"],
            want + throughput * _base_response(n, v, l))


def test_normal_incidence_fresnel_of_the_references_is_the_textbook_one():
    # Guards the references themselves: F(0) = ((n-1)^2 + k^2) / ((n+1)^2 + k^2).
    n, k = np.array([[0.2, 1.5, 2.9]]), np.array([[3.0, 0.0, 1.2]])
    np.testing.assert_allclose(fresnel_conductor_ref(np.array([1.0]), n, k),
                               ((n - 1) ** 2 + k ** 2) / ((n + 1) ** 2 + k ** 2), rtol=1e-12)
    np.testing.assert_allclose(fresnel_dielectric_ref(np.array([1.0]), 1.5), 0.04, rtol=1e-12)
    np.testing.assert_allclose(fresnel_f82_ref(np.array([1.0 / 7.0]), np.zeros((1, 3)),
                                               np.full((1, 3), 0.3), np.ones((1, 3)), 5.0),
                               0.3 * (6.0 / 7.0) ** 5 + 0.0, rtol=1e-12)


# ---------------------------------------------------------------------------
# Properties


RECIPROCAL = {
    "oren_nayar": lambda ctx: lower(ctx, "ND_oren_nayar_diffuse_bsdf", roughness=0.8,
                                    color=(0.9, 0.5, 0.3)),
    "oren_nayar_eon": lambda ctx: lower(ctx, "ND_oren_nayar_diffuse_bsdf", roughness=0.8,
                                        color=(0.9, 0.5, 0.3), energy_compensation=True),
    "burley": lambda ctx: lower(ctx, "ND_burley_diffuse_bsdf", roughness=0.7),
    "sheen": lambda ctx: lower(ctx, "ND_sheen_bsdf", roughness=0.3),
}


@pytest.mark.parametrize("name", sorted(RECIPROCAL))
def test_reciprocal_models_are_reciprocal(name):
    """f(V, L) = f(L, V), f = response / cos(theta_l), on the front side.
    (MaterialX's GGX lobes are not: their energy compensation depends on
    N.V alone; Zeltner's LTC sheen is fitted per view direction.)"""
    rng = np.random.default_rng(5)
    n, v, l, _ = random_frames(rng, 2000, back_faces=False)
    l = np.where(col(dot(n, l) < 0), l - 2 * col(dot(n, l)) * n, l)
    program = surface_program(RECIPROCAL[name])
    cos_l, cos_v = clamp_eps(dot(n, l)), clamp_eps(dot(n, v))
    forward = run(program, n, v, l)["Ci"] / col(cos_l)
    backward = run(program, n, l, v)["Ci"] / col(cos_v)
    keep = (cos_l > 0.05) & (cos_v > 0.05)
    np.testing.assert_allclose(forward[keep], backward[keep], rtol=2e-4, atol=1e-6)


NON_NEGATIVE = dict(RECIPROCAL, **{
    "translucent": lambda ctx: lower(ctx, "ND_translucent_bsdf"),
    "dielectric": lambda ctx: lower(ctx, "ND_dielectric_bsdf", {"scatter_mode": "RT"},
                                    roughness=pv(ctx, "alpha", FLOAT2),
                                    ior=pv(ctx, "ior", FLOAT)),
    "conductor": lambda ctx: lower(ctx, "ND_conductor_bsdf", roughness=pv(ctx, "alpha", FLOAT2),
                                   ior=pv(ctx, "n", COLOR), extinction=pv(ctx, "k", COLOR)),
    # (color82 stays 1: Hoffman's F82 term goes negative for a dark F82.)
    "schlick": lambda ctx: lower(ctx, "ND_generalized_schlick_bsdf",
                                 roughness=pv(ctx, "alpha", FLOAT2),
                                 color0=pv(ctx, "c0", COLOR), color90=pv(ctx, "c90", COLOR)),
    "thin_film": lambda ctx: lower(ctx, "ND_conductor_bsdf", roughness=pv(ctx, "alpha", FLOAT2),
                                   thinfilm_thickness=520.0, thinfilm_ior=1.4),
    "zeltner": lambda ctx: lower(ctx, "ND_sheen_bsdf", {"mode": "zeltner"},
                                 roughness=pv(ctx, "rough", FLOAT)),
    "subsurface": lambda ctx: lower(ctx, "ND_subsurface_bsdf", radius=pv(ctx, "radius", COLOR)),
})


@pytest.mark.parametrize("name", sorted(NON_NEGATIVE))
def test_responses_are_non_negative_and_finite(frames, name):
    out = run_frames(frames, NON_NEGATIVE[name])["Ci"]
    assert np.all(np.isfinite(out))
    assert out.max() > 0.0
    # Zeltner's Gaussian albedo fit (unclamped, in MaterialX too) dips just
    # below zero at grazing views.
    floor = -1e-4 * out.max() if name == "zeltner" else 0.0
    assert out.min() >= floor


@pytest.mark.parametrize("name", sorted(NON_NEGATIVE))
def test_a_view_along_the_normal_is_finite_without_warnings(frames, name):
    """V == N exactly (an orthographic camera over a plane): the LTC sheen's
    frame degenerates to Pixar's basis of N, nothing divides by zero."""
    n, _, l, t, params = frames
    with np.errstate(all="raise"):
        out = run(surface_program(NON_NEGATIVE[name]), n, n.copy(), l, t, primvars=params)
    assert np.all(np.isfinite(out["Ci"]))


def hemisphere(m=96):
    """Stratified directions over the upper hemisphere of +z with their
    solid-angle weights (uniform in cos(theta) and phi)."""
    u = (np.arange(m) + 0.5) / m
    cos_t, phi = np.meshgrid(u, 2 * math.pi * (np.arange(2 * m) + 0.5) / (2 * m), indexing="ij")
    sin_t = np.sqrt(1 - cos_t ** 2)
    d = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], -1).reshape(-1, 3)
    return d, 2 * math.pi / d.shape[0]


FURNACE = {
    "lambert": lambda ctx: white_base(ctx),
    "dielectric_over_diffuse": lambda ctx: _layered(ctx, lower(
        ctx, "ND_dielectric_bsdf", roughness=(0.3, 0.3), ior=1.5)),
    "schlick_white": lambda ctx: lower(ctx, "ND_generalized_schlick_bsdf", roughness=(0.5, 0.5)),
    "sheen_over_schlick_over_diffuse": lambda ctx: lower(
        ctx, "ND_layer_bsdf", top=lower(ctx, "ND_sheen_bsdf", roughness=0.4),
        base=_layered(ctx, lower(ctx, "ND_generalized_schlick_bsdf",
                                 color0=(0.04, 0.04, 0.04), roughness=(0.25, 0.25)))),
    "mix": lambda ctx: lower(
        ctx, "ND_mix_bsdf", mix=0.4, fg=lower(ctx, "ND_conductor_bsdf", roughness=(0.4, 0.4),
                                              ior=(0.0, 0.0, 0.0), extinction=(1e4, 1e4, 1e4)),
        bg=lower(ctx, "ND_oren_nayar_diffuse_bsdf", color=(1.0, 1.0, 1.0), roughness=0.5)),
    "add_of_halves": lambda ctx: lower(
        ctx, "ND_add_bsdf", in1=lower(ctx, "ND_multiply_bsdfF", in1=white_base(ctx), in2=0.5),
        in2=lower(ctx, "ND_multiply_bsdfC", in2=(0.5, 0.5, 0.5), in1=lower(
            ctx, "ND_generalized_schlick_bsdf", roughness=(0.6, 0.6)))),
}


@pytest.mark.parametrize("name", sorted(FURNACE))
def test_white_furnace_energy_is_bounded(name):
    """The response integrated over all light directions (a white furnace)
    stays at most 1, up to the albedo fits' error, for several views.
    (Not every MaterialX lobe is bounded: Burley's retro-reflection, the EON
    Oren-Nayar at roughness 1 and anisotropic GGX - whose masking uses the
    mean alpha - exceed 1 at grazing views, in MaterialX's GLSL as here.)"""
    d, w = hemisphere()
    program = surface_program(FURNACE[name])
    n = np.tile([0.0, 0.0, 1.0], (len(d), 1))
    t = np.tile([1.0, 0.0, 0.0], (len(d), 1))
    for theta in (0.0, 40.0, 75.0):
        r = math.radians(theta)
        v = np.tile([math.sin(r), 0.0, math.cos(r)], (len(d), 1))
        energy = run(program, n, v, d, t)["Ci"].sum(0) * w
        assert np.all(energy <= 1.02), (theta, energy)
        assert np.all(energy >= 0.5), (theta, energy)


# ---------------------------------------------------------------------------
# The surface program


def _points(k=64, seed=2):
    rng = np.random.default_rng(seed)
    return random_frames(rng, k)


def test_opacity_program_has_only_oi_and_no_light_loop():
    def build(ctx):
        d = lower(ctx, "ND_dielectric_bsdf")
        return lower(ctx, "ND_surface", bsdf=d, opacity=0.3)
    program = surface_program(build, kind="opacity")
    assert set(program.outputs) == {"Oi"}
    assert not program.has_light_loop()
    n, v, l, t = _points()
    np.testing.assert_allclose(run(program, n, v, l, t, lights=[])["Oi"], 0.3, rtol=1e-6)


def test_no_surfaceshader_is_materialx_zero_shader_black_and_opaque():
    out = run(surface_program(lambda ctx: None), *_points())
    np.testing.assert_array_equal(out["Ci"], 0.0)
    np.testing.assert_array_equal(out["Oi"], 1.0)


def test_opacity_premultiplies_and_is_clamped_in_oi():
    n, v, l, t = _points()
    plain = run(surface_program(lambda ctx: lower(ctx, "ND_burley_diffuse_bsdf")), n, v, l, t)

    def build(opacity):
        return lambda ctx: lower(ctx, "ND_surface", bsdf=lower(ctx, "ND_burley_diffuse_bsdf"),
                                 opacity=opacity)
    for opacity in (0.25, 1.5, -0.5):
        out = run(surface_program(build(opacity)), n, v, l, t)
        np.testing.assert_allclose(out["Ci"], plain["Ci"] * opacity, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(out["Oi"], min(max(opacity, 0.0), 1.0))


def test_emission_is_light_independent_and_scaled_by_opacity():
    def build(ctx):
        edf = lower(ctx, "ND_multiply_edfF", in1=lower(ctx, "ND_uniform_edf",
                                                        color=(0.2, 0.4, 0.8)), in2=3.0)
        return lower(ctx, "ND_surface", bsdf=lower(ctx, "ND_oren_nayar_diffuse_bsdf"), edf=edf,
                     opacity=0.5)
    out = run(surface_program(build), *_points(), lights=[])
    np.testing.assert_allclose(out["Ci"], np.tile([0.3, 0.6, 1.2], (64, 1)), rtol=1e-6)


def test_lobe_multipliers_scale_the_diffuse_and_specular_responses():
    n, v, l, t = _points(256)

    def build(ctx):
        return _layered(ctx, lower(ctx, "ND_dielectric_bsdf", roughness=(0.3, 0.3)))
    program = surface_program(build)
    full = run(program, n, v, l, t)["Ci"]
    spec = run(program, n, v, l, t, lights=[light_from_p(diffuse=0.0)])["Ci"]
    diff = run(program, n, v, l, t, lights=[light_from_p(specular=0.0)])["Ci"]
    mixed = run(program, n, v, l, t, lights=[light_from_p((2.0, 1.0, 0.5), 0.3, 0.7)])["Ci"]
    top_alone = run(surface_program(lambda ctx: lower(ctx, "ND_dielectric_bsdf",
                                                      roughness=(0.3, 0.3))), n, v, l, t)["Ci"]
    np.testing.assert_allclose(spec, top_alone, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(spec + diff, full, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(mixed, (0.3 * diff + 0.7 * spec) * [2.0, 1.0, 0.5],
                               rtol=1e-5, atol=1e-8)
    assert diff.max() > 0 and spec.max() > 0


def test_light_independent_values_are_assigned_before_the_light_loop():
    def build(ctx):
        top = lower(ctx, "ND_sheen_bsdf", {"mode": "zeltner"})
        coat = lower(ctx, "ND_dielectric_bsdf", roughness=(0.2, 0.4))
        base = lower(ctx, "ND_oren_nayar_diffuse_bsdf", energy_compensation=True)
        sss = lower(ctx, "ND_subsurface_bsdf")
        film = ctx.b.param("film", FLOAT, 300.0, "/M/Metal.inputs:thinfilm_thickness")
        metal = lower(ctx, "ND_conductor_bsdf", thinfilm_thickness=film)
        iridescent = lower(ctx, "ND_generalized_schlick_bsdf", thinfilm_thickness=250.0)
        under = lower(ctx, "ND_add_bsdf", in1=lower(ctx, "ND_mix_bsdf", fg=base, bg=sss,
                                                    mix=0.5),
                      in2=lower(ctx, "ND_add_bsdf", in1=metal, in2=iridescent))
        return lower(ctx, "ND_layer_bsdf", top=top, base=lower(
            ctx, "ND_layer_bsdf", top=coat, base=under))
    program = surface_program(build)
    loop = next(s for s in program.body if isinstance(s, ir.Illuminance))
    inside = {s.var.name for s in ir.walk_statements(loop.body) if isinstance(s, ir.Assign)}
    outside = {s.var.name for s in program.body if isinstance(s, ir.Assign)}
    for name in ("mx_dielectric_albedoA", "mx_dielectric_albedoB", "mx_dielectric_NdotV",
                 "mx_dielectric_X", "mx_dielectric_lambdaV", "mx_sheen_aInv", "mx_sheen_albedo",
                 "mx_eon_ms", "mx_sss_w", "mx_oren_nayar_N", "mx_tf_cosB", "mx_tf_phi23",
                 "mx_cph_A0", "mx_fc_4n2k2", "mx_conductor_albedoA"):
        assert name in outside, name
        assert not any(v == name or v.startswith(name + "_") for v in inside), name
    # Nothing inside the loop reads no light value (transitively).
    reads_light = {}
    for stmt in ir.walk_statements(loop.body):
        if isinstance(stmt, ir.Assign):
            nodes = list(ir.walk_expression(stmt.value))
            reads_light[stmt.var.id] = any(
                isinstance(x, ir.LightValue) or (isinstance(x, ir.VarRef)
                                                 and reads_light.get(x.var.id, False))
                for x in nodes)
            assert reads_light[stmt.var.id], f"{stmt.var.name} does not depend on the light"


def test_shading_normal_output_is_world_normal_turned_to_the_eye():
    n, v, l, t = _points()
    out = run(surface_program(lambda ctx: lower(ctx, "ND_oren_nayar_diffuse_bsdf")), n, v, l, t)
    np.testing.assert_allclose(out["N"], forward_facing(n, v), atol=1e-6)


def test_mix_of_surfaceshaders_mixes_colour_and_transparency():
    n, v, l, t = _points()

    def lit(ctx):
        return lower(ctx, "ND_surface", bsdf=lower(ctx, "ND_burley_diffuse_bsdf"), opacity=0.8)

    def unlit(ctx):
        return lower(ctx, "ND_surface_unlit", emission=2.0, emission_color=(0.2, 0.4, 0.6),
                     transmission=0.5, transmission_color=(0.9, 0.5, 0.1), opacity=0.7)
    a, b = run(surface_program(lit), n, v, l, t), run(surface_program(unlit), n, v, l, t)
    mixed = run(surface_program(lambda ctx: lower(ctx, "ND_mix_surfaceshader", fg=lit(ctx),
                                                  bg=unlit(ctx), mix=0.35)), n, v, l, t)
    np.testing.assert_allclose(mixed["Ci"], 0.65 * b["Ci"] + 0.35 * a["Ci"], rtol=1e-5,
                               atol=1e-8)
    np.testing.assert_allclose(b["Ci"], np.tile([0.28, 0.56, 0.84], (64, 1)), rtol=1e-6)
    unlit_t = 0.3 + 0.7 * 0.5 * np.array([0.9, 0.5, 0.1])
    np.testing.assert_allclose(b["Oi"], 1 - unlit_t.mean(), rtol=1e-6)
    np.testing.assert_allclose(mixed["Oi"], 1 - (0.65 * unlit_t + 0.35 * 0.2).mean(),
                               rtol=1e-6)


def test_surfacematerial_is_its_surfaceshader_and_ignores_the_back_shader():
    n, v, l, t = _points()
    seen = {}

    def build(ctx):
        front = lower(ctx, "ND_surface", bsdf=lower(ctx, "ND_oren_nayar_diffuse_bsdf"))
        back = lower(ctx, "ND_surface_unlit")
        seen["ctx"] = ctx
        return lower(ctx, "ND_surfacematerial", surfaceshader=front, backsurfaceshader=back)
    out = run(surface_program(build), n, v, l, t)
    plain = run(surface_program(lambda ctx: lower(ctx, "ND_oren_nayar_diffuse_bsdf")), n, v, l, t)
    np.testing.assert_array_equal(out["Ci"], plain["Ci"])
    assert seen["ctx"].diagnostics.by_category("unsupported-input")


def test_a_vdf_under_a_layer_is_the_identity_for_direct_light():
    """anisotropic_vdf acts in MaterialX's transmission pass only."""
    n, v, l, t = _points()

    def build(ctx):
        top = lower(ctx, "ND_dielectric_bsdf", {"scatter_mode": "RT"})
        vdf = lower(ctx, "ND_anisotropic_vdf", absorption=(1.0, 2.0, 3.0),
                    scattering=(0.5, 0.5, 0.5))
        return lower(ctx, "ND_layer_vdf", top=top, base=vdf)
    plain = run(surface_program(lambda ctx: lower(ctx, "ND_dielectric_bsdf")), n, v, l, t)
    np.testing.assert_array_equal(run(surface_program(build), n, v, l, t)["Ci"], plain["Ci"])


def test_dynamic_inputs_evaluate_like_constant_ones():
    """Inputs that are parameters (edited later) take the select paths of
    the weight gate, retroreflection, energy compensation and the thin film;
    bound to the constants' values they give the same result."""
    n, v, l, t = _points(256)

    def build(dynamic):
        def make(ctx):
            b = ctx.b

            def value(name, t_, x):
                if not dynamic:
                    return x
                if t_ == ir.BOOL:
                    return b.param(name, ir.INT, int(x), f"/M/N.inputs:{name}") != Const(0, ir.INT)
                return b.param(name, t_, x, f"/M/N.inputs:{name}")
            diffuse = lower(ctx, "ND_oren_nayar_diffuse_bsdf", roughness=value("r", FLOAT, 0.6),
                            energy_compensation=value("ec", ir.BOOL, True),
                            weight=value("wd", FLOAT, 0.0))
            coat = lower(ctx, "ND_conductor_bsdf", roughness=value("a", FLOAT2, (0.3, 0.2)),
                         retroreflective=value("retro", ir.BOOL, True),
                         thinfilm_thickness=value("tf", FLOAT, 350.0),
                         weight=value("wc", FLOAT, 0.7))
            spec = lower(ctx, "ND_dielectric_bsdf", thinfilm_thickness=value("tf0", FLOAT, 0.0),
                         weight=value("ws", FLOAT, 1e-9))
            return lower(ctx, "ND_add_bsdf", in1=_layered(ctx, spec), in2=lower(
                ctx, "ND_add_bsdf", in1=diffuse, in2=coat))
        return make
    static = run(surface_program(build(False)), n, v, l, t)["Ci"]
    dynamic = run(surface_program(build(True)), n, v, l, t)["Ci"]
    np.testing.assert_allclose(dynamic, static, rtol=1e-6, atol=1e-9)
    assert static.max() > 0


# ---------------------------------------------------------------------------
# pbr value nodes


def value_program(build):
    b = ProgramBuilder("test:value", "surface")
    ctx = PointGeometry(b)
    out = build(ctx)
    if isinstance(out, dict):
        for name, value in out.items():
            b.output(name, value)
    else:
        b.output("value", out)
    return b.build()


def run_values(program, values, name="x"):
    """Run a value program with one primvar ``name`` per point."""
    k = len(values)
    n = np.tile([0.0, 0.0, 1.0], (k, 1))
    return run(program, n, n, n, primvars={name: values}, lights=[])


def test_artistic_ior_inverts_to_the_reflectivity_at_normal_incidence():
    rng = np.random.default_rng(3)
    k = 200
    refl, edge = rng.uniform(0, 1, (k, 3)), rng.uniform(0, 1, (k, 3))
    program = value_program(lambda ctx: lower(ctx, "ND_artistic_ior",
                                              reflectivity=pv(ctx, "refl", COLOR),
                                              edge_color=pv(ctx, "edge", COLOR)))
    nn = np.tile([0.0, 0.0, 1.0], (k, 1))
    out = run(program, nn, nn, nn, primvars={"refl": refl, "edge": edge}, lights=[])
    r = np.clip(refl, 0, 0.99)
    n_min, n_max = (1 - r) / (1 + r), (1 + np.sqrt(r)) / (1 - np.sqrt(r))
    ior = n_max * (1 - edge) + n_min * edge
    k2 = np.maximum(((ior + 1) ** 2 * r - (ior - 1) ** 2) / (1 - r), 0)
    compare(out["ior"], ior, rtol=1e-5)
    compare(out["extinction"], np.sqrt(k2), rtol=1e-4)
    # Where k^2 is not clamped, the conductor Fresnel at normal incidence
    # gives back the reflectivity (the parameterisation's defining property).
    ok = k2 > 0
    f0 = ((out["ior"] - 1) ** 2 + out["extinction"] ** 2) / ((out["ior"] + 1) ** 2
                                                              + out["extinction"] ** 2)
    np.testing.assert_allclose(f0[ok], r[ok], atol=2e-4)


def test_roughness_anisotropy_and_dual_give_ggx_alphas():
    rng = np.random.default_rng(4)
    k = 300
    rough, aniso = rng.uniform(0, 1.2, k), rng.uniform(-0.5, 1.2, k)
    dual = rng.uniform(-0.5, 1.2, (k, 2))
    nn = np.tile([0.0, 0.0, 1.0], (k, 1))
    out = run(value_program(lambda ctx: {
        "aniso": call("make_color", *[lower(ctx, "ND_roughness_anisotropy",
                                            roughness=pv(ctx, "r", FLOAT),
                                            anisotropy=pv(ctx, "a", FLOAT))[i]
                                      for i in (0, 1)], 0.0),
        "dual": call("make_color", *[lower(ctx, "ND_roughness_dual",
                                           roughness=pv(ctx, "d", FLOAT2))[i] for i in (0, 1)],
                     0.0)}), nn, nn, nn, primvars={"r": rough, "a": aniso, "d": dual}, lights=[])
    r2 = np.clip(rough ** 2, EPS, 1)
    aspect = np.sqrt(1 - np.clip(aniso, 0, 0.98))
    ax = np.where(aniso > 0, np.minimum(r2 / aspect, 1), r2)
    ay = np.where(aniso > 0, r2 * aspect, r2)
    compare(out["aniso"][:, :2], np.stack([ax, ay], -1), rtol=1e-5)
    dy = np.where(dual[:, 1] < 0, dual[:, 0], dual[:, 1])
    compare(out["dual"][:, :2], np.clip(np.stack([dual[:, 0], dy], -1) ** 2, EPS, 1), rtol=1e-5)


def blackbody_ref(kelvin):
    """MaterialX's blackbody: Kang et al. (2002) cubics in 1000/T for the
    Planckian locus chromaticity, XYZ at Y = 1, to linear Rec.709."""
    t_k = np.clip(kelvin, 800.0, 25000.0)
    t = 1000.0 / t_k
    xc = np.where(t_k < 4000, -0.2661239 * t ** 3 - 0.2343580 * t ** 2 + 0.8776956 * t + 0.179910,
                  -3.0258469 * t ** 3 + 2.1070379 * t ** 2 + 0.2226347 * t + 0.240390)
    yc = np.where(t_k < 2222,
                  -1.1063814 * xc ** 3 - 1.34811020 * xc ** 2 + 2.18555832 * xc - 0.20219683,
                  np.where(t_k < 4000,
                           -0.9549476 * xc ** 3 - 1.37418593 * xc ** 2 + 2.09137015 * xc
                           - 0.16748867,
                           3.0817580 * xc ** 3 - 5.87338670 * xc ** 2 + 3.75112997 * xc
                           - 0.37001483))
    xyz = np.stack([xc / yc, np.ones_like(xc), (1 - xc - yc) / yc], -1)
    m = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415],
                  [0.0557, -0.2040, 1.0570]])
    return np.maximum(xyz @ m.T, 0.0)


def test_blackbody_is_materialx_blackbody_not_usdlux():
    kelvin = np.concatenate([np.linspace(500, 26000, 997), [2221.9, 2222.0, 3999.9, 4000.0]])
    out = run_values(value_program(lambda ctx: lower(ctx, "ND_blackbody",
                                                     temperature=pv(ctx, "x", FLOAT))), kelvin)
    compare(out["value"], blackbody_ref(kelvin), rtol=2e-5)
    # 6500 K is near white in Rec.709 (D65's locus neighbour), not luminance-normalised.
    near_white = blackbody_ref(np.array([6504.0]))[0]
    assert np.allclose(near_white / near_white.max(), 1.0, atol=0.1)


# ---------------------------------------------------------------------------
# The registry and the back ends


def test_every_closure_definition_is_implemented_or_excluded_with_a_reason():
    from lightspeed.specialize.materialx_library import CLOSURE_TYPES, all_node_definitions
    from lightspeed.specialize.materialx_nodes import (NODE_IMPLEMENTATIONS, registry_key,
                                                       unsupported_reason)

    for d in all_node_definitions():
        if d.implementation != "atomic" or not (d.output_type in CLOSURE_TYPES
                                                or d.node_group == "pbr"):
            continue
        reason = unsupported_reason(d)
        assert (reason is None) == (registry_key(d) in NODE_IMPLEMENTATIONS
                                    and d.name not in ("ND_dot_displacementshader",
                                                       "ND_dot_volumeshader",
                                                       "ND_dot_lightshader")), d.name
    for name, words in (("ND_chiang_hair_bsdf", "hair"), ("ND_light", "UsdLux"),
                        ("ND_point_light", "UsdLux"), ("ND_displacement_float", "displacement"),
                        ("ND_chiang_hair_roughness", "chiang_hair_bsdf"),
                        ("ND_dot_displacementshader", "displacement")):
        assert words in unsupported_reason(node_definition(name)), name
    for name in ("ND_anisotropic_vdf", "ND_layer_vdf", "ND_surface", "ND_surface_unlit",
                 "ND_surfacematerial", "ND_mix_surfaceshader", "ND_multiply_edfC",
                 "ND_generalized_schlick_edf", "ND_artistic_ior", "ND_blackbody",
                 "ND_roughness_dual", "ND_dot_surfaceshader"):
        assert unsupported_reason(node_definition(name)) is None, name


@pytest.fixture(scope="module")
def gpu():
    from lightspeed.specialize.gpu_evaluator import GpuEvaluator

    evaluator = GpuEvaluator()
    yield evaluator
    evaluator.release()


def test_specialized_halves_run_as_numpy_plus_glsl_like_the_full_program(gpu):
    """The closures' IR survives the specializing compiler and the GLSL back
    end: static numpy plus dynamic GLSL (llvmpipe here) equals the full
    program in numpy, with roughness, colour and film thickness edited."""
    from lightspeed.specialize.glsl_codegen import generate_shader
    from lightspeed.specialize.specializer import specialize

    from test_specializer import random_light_program, shading_points

    def build(ctx):
        b = ctx.b

        def param(node_name, name, t, default):
            return b.param(f"{node_name}_{name}", t, default, f"/M/{node_name}.inputs:{name}")
        diffuse = lower(ctx, "ND_oren_nayar_diffuse_bsdf",
                        color=param("Diffuse", "color", COLOR, (0.6, 0.4, 0.3)),
                        roughness=param("Diffuse", "roughness", FLOAT, 0.5),
                        energy_compensation=True)
        sss = lower(ctx, "ND_subsurface_bsdf", color=param("Sss", "color", COLOR, (0.8, 0.3, 0.2)))
        coat = lower(ctx, "ND_generalized_schlick_bsdf",
                     color0=param("Coat", "color0", COLOR, (0.04, 0.04, 0.04)),
                     roughness=param("Coat", "roughness", FLOAT2, (0.2, 0.3)),
                     thinfilm_thickness=param("Coat", "thinfilm_thickness", FLOAT, 400.0))
        fuzz = lower(ctx, "ND_sheen_bsdf", {"mode": "zeltner"},
                     roughness=param("Fuzz", "roughness", FLOAT, 0.4),
                     weight=param("Fuzz", "weight", FLOAT, 0.5))
        metal = lower(ctx, "ND_conductor_bsdf", retroreflective=True, thinfilm_thickness=300.0,
                      roughness=param("Metal", "roughness", FLOAT2, (0.3, 0.3)),
                      weight=param("Metal", "weight", FLOAT, 0.3))
        others = lower(ctx, "ND_add_bsdf", in1=lower(ctx, "ND_burley_diffuse_bsdf", weight=0.2),
                       in2=lower(ctx, "ND_add_bsdf", in1=lower(ctx, "ND_translucent_bsdf",
                                                               weight=0.3),
                                 in2=lower(ctx, "ND_dielectric_bsdf", {"scatter_mode": "RT"},
                                           thinfilm_thickness=500.0, weight=0.5)))
        under = lower(ctx, "ND_add_bsdf", in1=lower(ctx, "ND_mix_bsdf", fg=diffuse, bg=sss,
                                                    mix=0.3),
                      in2=lower(ctx, "ND_multiply_bsdfF", in1=lower(
                          ctx, "ND_add_bsdf", in1=metal, in2=others), in2=0.5))
        bsdf = lower(ctx, "ND_layer_bsdf", top=fuzz, base=lower(
            ctx, "ND_layer_bsdf", top=coat, base=under))
        edf = lower(ctx, "ND_generalized_schlick_edf", base=lower(
            ctx, "ND_uniform_edf", color=param("Glow", "color", COLOR, (0.1, 0.0, 0.05))),
            color90=(0.5, 1.0, 2.0))
        return lower(ctx, "ND_surface", bsdf=bsdf, edf=edf, opacity=0.9)
    program = surface_program(build)
    rng = np.random.default_rng(8)
    k = 128
    points = shading_points(k, rng, LiteralPrimvars(**{
        TANGENT_PRIMVAR: unit(rng.normal(size=(k, 3))).astype(np.float32)}))
    lights = [random_light_program(kind, rng, i) for i, kind in enumerate(("distant", "sphere"))]
    edits = ["*.inputs:roughness", "*.inputs:color", "*.inputs:thinfilm_thickness"]
    bindings = {"Diffuse_roughness": 0.8, "Coat_roughness": (0.5, 0.1),
                "Metal_roughness": (0.2, 0.25), "Sss_color": (0.2, 0.9, 0.4),
                "Coat_thinfilm_thickness": 650.0, "Glow_color": (0.3, 0.2, 0.1)}
    full = run_program(program, points, bindings=bindings, light_groups=True,
                       lights=[LightInstance(lp.program, lp.bindings, lp.samples, i)
                               for i, lp in enumerate(lights)])
    sp = specialize(program, edits)
    static = run_program(sp.static, points)
    floats, ints = sp.layout.pack({name: value for name, value in static.items()
                                   if sp.layout.channels[name].stored}, k)

    def shade(light, index):
        compiled = gpu.compile(generate_shader(sp.dynamic, light, sp.layout))
        try:
            return gpu.shade(compiled, floats, ints, k, bindings,
                             light.bindings if light is not None else None, None, None,
                             light_index=index)
        finally:
            compiled.release()

    np.testing.assert_allclose(shade(None, 0), full["none"]["Ci"], rtol=1e-5, atol=1e-6)
    for index, light in enumerate(lights):
        want = full[index]["Ci"] - full["none"]["Ci"]
        assert np.abs(want).max() > 1e-3
        np.testing.assert_allclose(shade(light, index), want, rtol=1e-3,
                                   atol=2e-4 * np.abs(want).max())


def _require_graph(nodedef):
    from lightspeed.specialize.materialx_frontend import definition_support

    reason = definition_support(nodedef)
    if reason is not None:
        pytest.skip(f"not lowered yet: {reason}")


@pytest.mark.parametrize("model", ["standard_surface", "open_pbr_surface"])
def test_shading_models_without_specular_are_lambertian(model):
    """Specular weight 0 and diffuse roughness 0 under a distant light of
    irradiance E give base_color * base / pi * E * cos(theta).  open_pbr
    keeps its specular layer at weight 1 and turns specular_weight into an
    IOR of 1: no reflection, but MaterialX's throughput still subtracts the
    albedo fit's F90 term, 1 - B(N.V, alpha), from the diffuse below (its
    GLSL does the same; the EON diffuse at roughness 0 is Lambert to 1e-8)."""
    nodedef = _SHADER_NODEDEFS[model]
    _require_graph(nodedef)
    inputs = ({"base": 0.8, "specular": 0.0, "diffuse_roughness": 0.0}
              if model == "standard_surface" else
              {"base_weight": 0.8, "specular_weight": 0.0, "base_diffuse_roughness": 0.0,
               "specular_roughness": 0.4})
    n, v, l, t = random_frames(np.random.default_rng(9), 400, back_faces=False)
    base_color = (0.7, 0.4, 0.2)
    program = surface_program(lambda ctx: lower(ctx, nodedef, base_color=base_color, **inputs))
    e = np.array([1.5, 2.0, 2.5])
    out = run(program, n, v, l, t, lights=[light_from_p(e)])
    want = np.array(base_color) * 0.8 / math.pi * e * col(clamp_eps(dot(n, l)))
    if model == "open_pbr_surface":
        _, b = ggx_albedo_fit(clamp_eps(dot(n, v)), np.full(len(n), 0.4 ** 2))
        want = want * col(1 - b)
    compare(out["Ci"], want, rtol=1e-5)


def test_standard_surface_metal_at_normal_incidence_reflects_its_base_colour():
    """metalness 1: the conductor's Fresnel at normal incidence is the
    reflectivity artistic_ior was given (base_color * base), so with V = L
    = N the response is D G F comp / 4 = F (1 + F (1 - E) / E) / (4 pi a^2)."""
    _require_graph("ND_standard_surface_surfaceshader")
    base_color, roughness = np.array([0.9, 0.6, 0.3]), 0.5
    program = surface_program(lambda ctx: lower(
        ctx, "ND_standard_surface_surfaceshader", metalness=1.0, specular=0.0,
        base_color=tuple(base_color), specular_roughness=roughness))
    n = np.tile([0.0, 0.0, 1.0], (4, 1))
    out = run(program, n, n, n, np.tile([1.0, 0.0, 0.0], (4, 1)))
    alpha = roughness ** 2
    fa, fb = ggx_albedo_fit(np.array([1.0]), np.array([alpha]))
    e = fa + fb
    want = base_color * (1 + base_color * (1 - e) / e) / (4 * math.pi * alpha ** 2)
    compare(out["Ci"], np.tile(want, (4, 1)), rtol=1e-4)
