"""Front-end 2: lower MaterialX shader networks to shading IR programs.

docs/architecture.md section 3.2.  USD carries MaterialX looks as UsdShade
prims whose ``info:id`` names a MaterialX node definition
(``ND_standard_surface_surfaceshader``, ``ND_image_color3``...), bound through
the ``mtlx`` render context (``outputs:mtlx:surface``).  This front-end lowers
such a network the way the UsdPreviewSurface front-end does - a connection is
the upstream node's output, an authored or unauthored value a `Param` named
by its USD attribute path, a string input a compile-time token - with two
differences:

* a node's signature (inputs, types, defaults, default geometric properties)
  comes from the MaterialX data libraries (`materialx_library`), never from
  a table of ours;
* a definition the library implements as a *node graph* (standard_surface,
  open_pbr_surface, tiledimage, the colour-space transforms, ...) is
  **expanded from the library's own graph**: its interface inputs bind to the
  outer node's inputs, its inner values are constants, and each inner node is
  lowered in turn.  Only *atomic* definitions have IR written by hand, once
  each (`materialx_nodes`).

The surface terminal yields a surfaceshader closure; `materialx_closures`
turns it into the light loop (direct lighting, paper section 3.1.1) and the
``Ci``/``Oi``/``N`` outputs.  A network with a node we cannot lower is
reported once per prim and id; the material then renders with its universal
(UsdPreviewSurface) output when it has one, else grey - the caller decides.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from . import ir
from .diagnostics import Diagnostics
from .ir import FLOAT2, Expr, IRType
from .ir_builder import ProgramBuilder, call, normalize
from .materialx_library import (VALUE_TYPES, NodeDefinition, definition_of_node,
                                embed_matrix33, implementation_graph, is_materialx_shader,
                                node_definition)
from .materialx_nodes import NodeCall, implementation_for, unsupported_reason

MTLX_RENDER_CONTEXT = "mtlx"
# Geometry MaterialX asks for that the shading point does not carry as a
# global: the scene sync provides them as primvars of these names.
WORLD_POSITION_PRIMVAR = "__mx_Pworld"
OBJECT_POSITION_PRIMVAR = "__mx_Pobject"
# The prim's object-to-world matrix (row-major, row vectors: the IR's and
# USD's convention), a constant primvar of 16 values.
OBJECT_TO_WORLD_PRIMVAR = "__mx_object_to_world"
GEOMETRY_PRIMVARS = (WORLD_POSITION_PRIMVAR, OBJECT_POSITION_PRIMVAR, OBJECT_TO_WORLD_PRIMVAR)

# MaterialX default geometric properties (stdlib's geompropdefs).
_GEOMPROPS = {
    "Pworld": ("position", "world"), "Pobject": ("position", "object"),
    "Nworld": ("normal", "world"), "Nobject": ("normal", "object"),
    "Tworld": ("tangent", "world"), "Tobject": ("tangent", "object"),
    "Bworld": ("bitangent", "world"), "Bobject": ("bitangent", "object"),
    "Vworld": ("viewdirection", "world"),
}


# --------------------------------------------------------------------------
# Support: can a definition be lowered (recursively through its graph)?
# --------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def definition_support(name: str) -> str | None:
    """Why definition ``name`` cannot be lowered, or None when it can: an
    atomic one needs an implementation, a node graph every inner node."""
    definition = node_definition(name)
    if definition is None:
        return f"{name} is not a node definition of MaterialX {_version()}"
    reason = unsupported_reason(definition)
    if reason is not None or definition.implementation != "nodegraph":
        return reason
    for inner in implementation_graph(definition).getNodes():
        inner_def = definition_of_node(inner)
        if inner_def is None:
            return f"its graph node {inner.getName()!r} ({inner.getCategory()}) has no definition"
        inner_reason = definition_support(inner_def.name)
        if inner_reason is not None:
            return f"its graph uses {inner_def.name} ({inner_reason})"
    return None


def _version() -> str:
    from .materialx_library import library_version

    return library_version()


# --------------------------------------------------------------------------
# Geometry for material programs
# --------------------------------------------------------------------------

class MaterialGeometry:
    """The `LoweringContext` of a material program: MaterialX's geometric
    properties read from the shading point (globals and primvars).

    World- and object-space position and the prim's object-to-world matrix
    are primvars the scene sync supplies (`GEOMETRY_PRIMVARS`); the shading
    point's own ``P`` is camera-relative, which a noise over position must
    not see.  Object-space normals, tangents and view directions are the
    world-space ones taken back through that matrix.
    Tangents come from the ``st`` parameterisation (the derivative of P along
    s), made orthogonal to N, as MaterialX's generated code builds them from
    texture-coordinate derivatives when a mesh has no tangents.
    """

    def __init__(self, b: ProgramBuilder, diagnostics: Diagnostics, frame: float = 1.0):
        self.b = b
        self.diagnostics = diagnostics
        self._frame = float(frame)
        self._memo: dict[str, Expr] = {}

    def _once(self, key: str, build) -> Expr:
        # One expression node per geometric value, shared by every node that
        # reads it (not a variable: texture footprints need derivatives,
        # which the IR carries through expressions only).
        if key not in self._memo:
            self._memo[key] = build()
        return self._memo[key]

    def position(self, space: str) -> Expr:
        world = lambda: self.b.primvar(WORLD_POSITION_PRIMVAR, ir.POINT, self.b.global_("P"))
        if _space(space) == "object":
            return self._once("mx_Pobject", lambda: self.b.primvar(
                OBJECT_POSITION_PRIMVAR, ir.POINT, world()))
        return self._once("mx_Pworld", world)

    def normal(self, space: str) -> Expr:
        world = lambda: call("to_vector", normalize(self.b.global_("N")))
        if _space(space) == "object":
            # Back through the prim's matrix: normals go by the inverse
            # transpose, so the inverse's inverse transpose undoes it.
            return self._once("mx_Nobject", lambda: call("to_vector", normalize(call(
                "transform_normal", self._world_to_object(),
                call("to_normal", self.normal("world"))))))
        return self._once("mx_Nworld", world)

    def _world_to_object(self) -> Expr:
        return self._once("mx_world_to_object",
                          lambda: call("matrix_inverse", self.object_to_world()))

    def tangent(self, space: str) -> Expr:
        if _space(space) == "object":
            return self._once("mx_Tobject", lambda: call("to_vector", normalize(call(
                "transform_vector", self._world_to_object(), self.tangent("world")))))

        def build() -> Expr:
            n = self.normal(space)
            dp_ds = call("to_vector", call("surface_tangent", "st", ir.Const(0, ir.INT)))
            t = dp_ds - n * call("dot", n, dp_ds)
            # A degenerate parameterisation gets any vector perpendicular to N.
            helper = call("select", call("abs", n[0]) < 0.9, ir.as_expr((1.0, 0.0, 0.0)),
                          ir.as_expr((0.0, 1.0, 0.0)))
            other = call("cross", n, call("to_vector", helper))
            return call("to_vector", normalize(call("select", call("length", t) > 1e-12, t,
                                                   other)))
        return self._once(f"mx_T{_space(space)}", build)

    def bitangent(self, space: str) -> Expr:
        return self._once(f"mx_B{_space(space)}", lambda: call(
            "to_vector", call("cross", self.normal(space), self.tangent(space))))

    def texcoord(self, index: int, type: IRType) -> Expr:
        name = "st" if int(index) == 0 else f"st{int(index)}"
        st = self.b.primvar(name, FLOAT2, ir.as_expr((0.0, 0.0)))
        if type.width == 3:
            return call("make_vector", st[0], st[1], 0.0)
        return st

    def primvar(self, name: str, type: IRType, fallback: Expr) -> Expr:
        return self.b.primvar(name, type, fallback)

    def object_to_world(self) -> Expr:
        """The shading point's prim transform (``p_world = transform_point(M,
        p_object)``), identity where the sync supplied none."""
        return self._once("mx_object_to_world", lambda: self.b.primvar(
            OBJECT_TO_WORLD_PRIMVAR, ir.MATRIX, ir.Const(_IDENTITY, ir.MATRIX)))

    def view_direction(self, space: str) -> Expr:
        # MaterialX's view direction points from the eye to the surface: I.
        # Its object-space one is what its GLSL computes: the world vector
        # through the world matrix's inverse transpose.
        world = call("to_vector", self.b.global_("I"))
        if _space(space) == "object":
            return self._once("mx_Vobject", lambda: call("to_vector", normalize(call(
                "transform_normal", self.object_to_world(), call("to_normal", world)))))
        return world

    def time(self) -> Expr:
        return self.b.global_("time")

    def frame(self) -> Expr:
        return ir.Const(self._frame, ir.FLOAT)


def _space(space: str) -> str:
    return "object" if space in ("object", "model") else "world"


def geometric_default(ctx: Any, geomprop: str, type: IRType) -> Expr | None:
    """The value of a default geometric property (``UV0``, ``Nworld``...)."""
    if geomprop.startswith("UV"):
        return ctx.texcoord(int(geomprop[2:] or 0), type)
    kind, space = _GEOMPROPS.get(geomprop, (None, None))
    if kind is None:
        return None
    return getattr(ctx, kind if kind != "viewdirection" else "view_direction")(space)


# --------------------------------------------------------------------------
# Values: coercion and constants
# --------------------------------------------------------------------------

def coerce(value: Any, t: IRType | None) -> Any:
    """A value connected to an input of type ``t`` (closures pass through)."""
    if not isinstance(value, Expr) or t is None:
        return value
    src = value.type
    if src == t:
        return value
    if t == ir.BOOL:
        return value != ir.Const(0, ir.INT) if src.kind == "int" else value != 0.0
    if t == ir.INT:
        return call("to_int", value) if src.kind == "float" else value
    if src.kind in ("int", "bool") and src.width == 1:
        value = call("select", value, 1.0, 0.0) if src.kind == "bool" else call("to_float", value)
    from .usdshade_frontend import coerce_connection

    coerced = coerce_connection(value, t)
    return coerced if coerced is not None else value


def constant(value: Any, t: IRType) -> Expr:
    """A library constant of type ``t``."""
    from .usdshade_frontend import parameter_value

    if t == ir.BOOL:
        return ir.Const(bool(value), ir.BOOL)
    if t == ir.INT:
        return ir.Const(int(value), ir.INT)
    if t == ir.MATRIX:
        flat = tuple(float(v) for v in _flatten(value))
        if len(flat) == 9:  # a matrix33 (materialx_library.VALUE_TYPES)
            flat = embed_matrix33(flat)
        return ir.Const(flat if len(flat) == 16 else _IDENTITY, ir.MATRIX)
    return ir.Const(parameter_value(value, t, "MaterialX library"), t)


_IDENTITY = tuple(float(i == j) for i in range(4) for j in range(4))


def _flatten(value: Any):
    if isinstance(value, (tuple, list)):
        for v in value:
            yield from _flatten(v)
    else:
        yield value


def zero_of(t: IRType) -> Expr:
    if t == ir.MATRIX:
        return ir.Const(_IDENTITY, ir.MATRIX)
    if t.kind == "bool":
        return ir.Const(False, ir.BOOL)
    if t.kind == "int":
        return ir.Const(0, ir.INT)
    return ir.Const(0.0 if t.width == 1 else (0.0,) * t.width, t)


# --------------------------------------------------------------------------
# Lowering one node (atomic or a library graph)
# --------------------------------------------------------------------------

def lower_node(ctx: Any, definition: NodeDefinition, inputs: dict[str, Any],
               tokens: dict[str, str], path: str = "",
               authored: frozenset[str] = frozenset()) -> dict[str, Any]:
    """The outputs of one node of ``definition`` given its resolved inputs.

    ``inputs`` holds every value/closure input by name (missing ones take the
    library default or default geometric property), ``tokens`` the string
    inputs.  Atomic definitions run their registered IR; node-graph ones are
    expanded from the library graph.
    """
    inputs = dict(inputs)
    tokens = dict(tokens)
    for inp in definition.inputs:
        if inp.is_token:
            tokens.setdefault(inp.name, "" if inp.default is None else str(inp.default))
        elif inp.name not in inputs:
            inputs[inp.name] = default_input(ctx, inp)
        else:
            inputs[inp.name] = coerce(inputs[inp.name], inp.ir_type)
    if definition.implementation == "nodegraph":
        return _expand_graph(ctx, definition, inputs, tokens, path)
    implementation = implementation_for(definition)
    if implementation is None:
        raise KeyError(f"MaterialX {definition.name} has no IR implementation")
    outputs = implementation(NodeCall(definition, inputs, tokens, ctx, path, authored))
    for name, mx_type in definition.outputs.items():
        if mx_type == "matrix33" and isinstance(outputs.get(name), Expr):
            outputs[name] = reembed_matrix33(outputs[name])
    return outputs


_BLOCK_MASK = ir.Const(tuple(float(i < 3 and j < 3) for i in range(4) for j in range(4)),
                       ir.MATRIX)
_CORNER = ir.Const(tuple(float(i == j == 3) for i in range(4) for j in range(4)), ir.MATRIX)


def reembed_matrix33(m: Expr) -> Expr:
    """A matrix33 result put back in its embedding: the 4x4 maths of a 3x3
    keeps the block, but ``add``, ``subtract`` and the ``FA`` variants touch
    the identity around it too (m * mask + corner, elementwise)."""
    return m * _BLOCK_MASK + _CORNER


def default_input(ctx: Any, inp) -> Any:
    """An unconnected, unauthored input: its default geometric property, its
    library default, or zero (closures: None, no closure)."""
    if inp.is_closure:
        return None
    t = inp.ir_type
    if inp.default_geomprop:
        geometric = geometric_default(ctx, inp.default_geomprop, t)
        if geometric is not None:
            return coerce(geometric, t)
    return constant(inp.default, t) if inp.default is not None else zero_of(t)


def _expand_graph(ctx: Any, definition: NodeDefinition, inputs: dict[str, Any],
                  tokens: dict[str, str], path: str) -> dict[str, Any]:
    """Lower the library graph implementing ``definition``: interface inputs
    are the outer node's, every inner node is lowered once."""
    graph = implementation_graph(definition)
    done: dict[str, dict[str, Any]] = {}

    def inner_outputs(name: str) -> dict[str, Any]:
        if name not in done:
            node = graph.getNode(name)
            done[name] = _lower_graph_node(ctx, node, definition, inputs, tokens,
                                           inner_outputs,
                                           f"{path}/{definition.graph_name}/{name}")
        return done[name]

    outputs: dict[str, Any] = {}
    for out in graph.getOutputs():
        if out.getInterfaceName():
            outputs[out.getName()] = inputs.get(out.getInterfaceName())
            continue
        produced = inner_outputs(out.getNodeName())
        outputs[out.getName()] = _pick_output(produced, out.getOutputString())
        mx_type = definition.outputs.get(out.getName())
        outputs[out.getName()] = coerce(outputs[out.getName()], VALUE_TYPES.get(mx_type or ""))
    return outputs


def _through_interface(value: str, outer: Any, inner: Any) -> str:
    """An enumerated string passed into a graph: MaterialX connects enums by
    *index*, so UsdUVTexture's wrapS "black" (0 of black, clamp, repeat,
    mirror) reaches its image as "constant" (0 of constant, clamp, periodic,
    mirror)."""
    if outer is None or not outer.enum or not inner.enum or value not in outer.enum:
        return value
    index = outer.enum.index(value)
    return inner.enum[index] if index < len(inner.enum) else value


def _pick_output(produced: dict[str, Any], name: str) -> Any:
    if name:
        return produced[name]
    return produced.get("out", next(iter(produced.values())))


def _lower_graph_node(ctx: Any, node: Any, outer: NodeDefinition, outer_inputs: dict[str, Any],
                      outer_tokens: dict[str, str], inner_outputs, path: str) -> dict[str, Any]:
    definition = definition_of_node(node)
    if definition is None:
        raise KeyError(f"MaterialX graph node {path} ({node.getCategory()}) has no definition")
    inputs: dict[str, Any] = {}
    tokens: dict[str, str] = {}
    for element in node.getInputs():
        declared = definition.input(element.getName())
        if declared is None:
            continue
        interface = element.getInterfaceName()
        if interface:
            if declared.is_token:
                tokens[declared.name] = _through_interface(
                    outer_tokens.get(interface, ""), outer.input(interface), declared)
            elif interface in outer_inputs:
                inputs[declared.name] = outer_inputs[interface]
            # An interface the outer node does not have keeps the default.
            continue
        if element.getNodeName():
            produced = inner_outputs(element.getNodeName())
            inputs[declared.name] = _pick_output(produced, element.getOutputString())
            continue
        if element.getValueString() == "" and element.getDefaultGeomPropString():
            inputs[declared.name] = geometric_default(ctx, element.getDefaultGeomPropString(),
                                                      declared.ir_type)
            continue
        from .materialx_library import python_value

        value = python_value(element)
        if value is None:
            continue
        if declared.is_token:
            tokens[declared.name] = str(value)
        elif not declared.is_closure:
            inputs[declared.name] = constant(value, declared.ir_type)
    return lower_node(ctx, definition, inputs, tokens, path)


# --------------------------------------------------------------------------
# USD materials
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class UnsupportedNode:
    """A shader prim of a MaterialX network that cannot be lowered, and why
    (the definition, or the inner node of its graph, that is missing)."""

    path: str
    shader_id: str
    reason: str


def unsupported_nodes(material: Any, root: str) -> list[UnsupportedNode]:
    """The shader prims reachable from ``root`` that cannot be lowered."""
    found: list[UnsupportedNode] = []
    seen: set[str] = set()
    pending = [root]
    while pending:
        path = pending.pop()
        if path in seen or path not in material.nodes:
            continue
        seen.add(path)
        node = material.nodes[path]
        if not is_materialx_shader(node.shader_id):
            found.append(UnsupportedNode(path, node.shader_id,
                                         "a MaterialX network node must name an ND_ definition"))
        else:
            reason = definition_support(node.shader_id)
            if reason is not None:
                found.append(UnsupportedNode(path, node.shader_id, reason))
        pending.extend(inp.connection.node for inp in node.inputs.values()
                       if inp.connection is not None)
    return found


class UsdNetworkLowering:
    """Lowers the USD shader prims of one MaterialX network for one program
    builder: each prim once, each input resolved as the module docstring
    says (authored values and interface inputs through the UsdPreviewSurface
    front-end's parameter rules, so globs and edits name the same paths)."""

    def __init__(self, material: Any, ctx: MaterialGeometry):
        from .usdshade_frontend import NetworkLowering

        self.material = material
        self.ctx = ctx
        self.params = NetworkLowering(material, ctx.b, ctx.diagnostics)
        self.outputs: dict[str, dict[str, Any]] = {}

    def output(self, path: str, name: str) -> Any:
        if path not in self.outputs:
            self.outputs[path] = self._lower(self.material.nodes[path])
        produced = self.outputs[path]
        if name in produced:
            return produced[name]
        return _pick_output(produced, "")

    def _lower(self, node: Any) -> dict[str, Any]:
        definition = node_definition(node.shader_id)
        for name in sorted(set(node.inputs) - {i.name for i in definition.inputs}):
            self.ctx.diagnostics.warn(
                "unknown-input", f"{node.path}.inputs:{name}",
                f"{node.shader_id} has no input {name!r} (MaterialX {_version()}); ignored")
        inputs: dict[str, Any] = {}
        tokens: dict[str, str] = {}
        authored: set[str] = set()
        for declared in definition.inputs:
            usd_input = node.inputs.get(declared.name)
            if usd_input is not None and usd_input.connection is not None:
                authored.add(declared.name)
                upstream = self.output(usd_input.connection.node, usd_input.connection.output)
                if declared.is_token:
                    self.ctx.diagnostics.warn(
                        "unsupported-input", f"{node.path}.inputs:{declared.name}",
                        "a connected string input is not supported; using its default")
                    continue
                inputs[declared.name] = coerce(upstream, declared.ir_type)
                continue
            if declared.is_token:
                value = usd_input.value if usd_input is not None else None
                tokens[declared.name] = str(value if value is not None else declared.default or "")
                space = getattr(usd_input, "color_space", "") if usd_input is not None else ""
                if space:
                    tokens[f"{declared.name}.colorspace"] = space
                continue
            if declared.is_closure:
                continue
            if usd_input is None and declared.default_geomprop:
                continue  # lower_node reads the geometric default
            if usd_input is not None and usd_input.authored:
                authored.add(declared.name)
            default = declared.default
            t = declared.ir_type
            if t == ir.BOOL:
                # Booleans are integer uniforms on the GPU; compare to keep BOOL.
                param = self.params.input_expr(node, declared.name, ir.INT, int(bool(default)))
                inputs[declared.name] = param != ir.Const(0, ir.INT)
                continue
            if default is None:
                default = zero_of(t).value.tolist() if t.kind != "string" else ""
            if declared.mx_type == "matrix33":
                inputs[declared.name] = self._matrix33_param(node, declared.name, usd_input,
                                                             default)
                continue
            inputs[declared.name] = self.params.input_expr(node, declared.name, t, default)
        return lower_node(self.ctx, definition, inputs, tokens, node.path, frozenset(authored))

    def _matrix33_param(self, node: Any, name: str, usd_input: Any, default: Any) -> Expr:
        """A matrix33 input's parameter, its nine values embedded in a MATRIX."""
        value = usd_input.value if usd_input is not None and usd_input.value is not None \
            else default
        flat = tuple(float(v) for v in _flatten(value))
        embedded = embed_matrix33(flat) if len(flat) == 9 else flat
        path = usd_input.param_path if usd_input is not None and usd_input.param_path \
            else f"{node.path}.inputs:{name}"
        return self.ctx.b.param(self.params.uniform_name(node, name, path), ir.MATRIX,
                                embedded, path)


def lower_materialx_material(material: Any, terminal: Any, diagnostics: Diagnostics,
                             frame: float = 1.0):
    """The `MaterialPrograms` of a material whose surface terminal is a
    MaterialX node, or None (after one warning per unsupported node) when
    the network has a node we cannot lower."""
    from .materialx_closures import emit_surface
    from .usdshade_frontend import MaterialPrograms

    problems = unsupported_nodes(material, terminal.node)
    if problems:
        for problem in problems:
            diagnostics.warn("unsupported-shader", problem.path,
                             f"MaterialX node {problem.shader_id!r} is not supported: "
                             f"{problem.reason}")
        return None
    programs = {}
    for kind in ("surface", "opacity"):
        b = ProgramBuilder(f"{material.path}:{kind}", kind, source=material.path)
        ctx = MaterialGeometry(b, diagnostics, frame)
        network = UsdNetworkLowering(material, ctx)
        shader = network.output(terminal.node, terminal.output)
        emit_surface(ctx, shader)
        programs[kind] = b.build()
    return MaterialPrograms(material.path, programs["surface"], programs["opacity"],
                            statically_opaque(programs["opacity"]))


def statically_opaque(opacity_program: ir.Program) -> bool:
    """True when the opacity program's ``Oi`` folds to a constant >= 1 with
    every parameter at its value (visibility then skips it)."""
    from .ir_simplify import bind_parameters, simplify

    folded = simplify(bind_parameters(opacity_program, set()))
    values = [s.value for s in folded.walk_statements()
              if isinstance(s, ir.SetOutput) and s.name == "Oi"]
    return bool(values) and all(isinstance(v, ir.Const) and float(v.value) >= 1.0
                                for v in values)


__all__ = ["MTLX_RENDER_CONTEXT", "GEOMETRY_PRIMVARS", "WORLD_POSITION_PRIMVAR",
           "OBJECT_TO_WORLD_PRIMVAR",
           "OBJECT_POSITION_PRIMVAR", "MaterialGeometry",
           "UsdNetworkLowering", "UnsupportedNode", "definition_support", "is_materialx_shader",
           "lower_node", "default_input", "lower_materialx_material", "unsupported_nodes",
           "statically_opaque", "coerce", "constant", "geometric_default"]
