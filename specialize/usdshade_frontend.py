"""Front-end: lower a UsdShade material network to shading IR programs.

docs/architecture.md section 3.2, front-end 1.  A material arrives as plain data shaped
like `lightspeed.bake.scene.Material` (shader nodes, their inputs with values
or connections, the surface terminal); this package imports nothing else of
ours, so the network is read by attribute access only.

Lowering walks the network from the surface terminal.  Each node becomes IR
through its implementation in `usdshade_nodes.py`; each input becomes:

* a connection - the upstream node's output expression, type-coerced the way
  UsdShade connections are (a float drives a colour by splatting, ``rgb``
  drives a colour directly);
* otherwise a `Param` whose ``path`` is the USD attribute holding the value
  (the material interface input when the network reads one).  Unauthored
  inputs are parameters too, with the schema default, so a user can still mark
  them editable later by glob;
* "interfaceOnly" inputs that select code (wrap modes, colour spaces, the file
  of a texture, ``opacityMode``, a primvar reader's ``varname``) are compile-time
  constants: changing one recompiles, as it would in any shading system.

Two programs come out: the full ``surface`` program (Ci, Oi, N) and the
``opacity`` program (Oi only) that visibility runs to build hit lists.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import ir
from .diagnostics import Diagnostics, InputError
from .ir import FLOAT, FLOAT2, FLOAT4, Expr, IRType
from .ir_builder import ProgramBuilder, call
from .materialx_library import is_materialx_shader
from .shader_registry import PRIMVAR_READER_IDS
from .usdshade_nodes import (PREVIEW_SURFACE_INPUTS, PREVIEW_SURFACE_TOKENS,
                             PRIMVAR_READER_TYPES, TRANSFORM2D_INPUTS, UV_TEXTURE_INPUTS,
                             UV_TEXTURE_TOKEN_VALUES, UV_TEXTURE_TOKENS, NormalMapFrame,
                             preview_surface,
                             primvar_reader, transform_2d, uv_texture)

FALLBACK_MATERIAL_PATH = "<fallback:displayColor>"


@dataclass
class MaterialPrograms:
    """The IR of one material: what the renderer runs for it.

    ``opaque`` is known at compile time when opacity is neither connected nor
    below 1: visibility then skips the opacity program for its hits.
    """

    path: str
    surface: ir.Program
    opacity: ir.Program
    opaque: bool
    unsupported: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)


def lower_material(material: Any, diagnostics: Diagnostics | None = None) -> MaterialPrograms:
    """Lower a material network (shaped like `bake.scene.Material`)."""
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    surface_conn = getattr(material, "surface", None)
    node = material.nodes.get(surface_conn.node) if surface_conn is not None else None
    if node is not None and is_materialx_shader(node.shader_id):
        # A MaterialX network (front-end 2); when it cannot be lowered the
        # universal-context output, if the material has one, is the fallback.
        from .materialx_frontend import lower_materialx_material

        programs = lower_materialx_material(material, surface_conn, diagnostics)
        if programs is not None:
            return programs
        fallback = getattr(material, "fallback_surface", None)
        node = material.nodes.get(fallback.node) if fallback is not None else None
        if node is not None and node.shader_id == "UsdPreviewSurface":
            diagnostics.warn("unsupported-material", material.path,
                             f"material {material.path} renders with its universal "
                             f"UsdPreviewSurface output {node.path} instead")
        else:
            diagnostics.warn("unsupported-material", material.path,
                             f"material {material.path} renders with the default grey "
                             "displayColor fallback")
            return fallback_material_programs()
    if node is None or node.shader_id != "UsdPreviewSurface":
        where = material.path if node is None else node.path
        what = "no surface output" if node is None else f"surface shader id {node.shader_id!r}"
        diagnostics.warn("unsupported-material", where,
                         f"{what} is not supported; material {material.path} renders with the "
                         "default grey displayColor fallback")
        return fallback_material_programs()
    programs = {}
    unsupported: set[str] = set()
    for kind in ("surface", "opacity"):
        b = ProgramBuilder(f"{material.path}:{kind}", kind, source=material.path)
        lowering = NetworkLowering(material, b, diagnostics)
        inputs = {name: lowering.input_expr(node, name, t, default)
                  for name, (t, default) in PREVIEW_SURFACE_INPUTS.items()}
        mode = lowering.token(node, "opacityMode", PREVIEW_SURFACE_TOKENS["opacityMode"],
                              ("transparent", "presence"))
        frame = lowering.normal_map_frame(node) if kind == "surface" else None
        preview_surface(b, inputs, mode, frame)
        if kind == "surface":
            lowering.report_ignored_inputs(node)
        programs[kind] = b.build()
        unsupported |= lowering.unsupported
    return MaterialPrograms(material.path, programs["surface"], programs["opacity"],
                            _statically_opaque(node), tuple(sorted(unsupported)))


def fallback_material_programs() -> MaterialPrograms:
    """What Hydra renders without a usable material: a UsdPreviewSurface whose
    diffuse colour and opacity come from the displayColor/displayOpacity
    primvars."""
    programs = {}
    for kind in ("surface", "opacity"):
        b = ProgramBuilder(f"{FALLBACK_MATERIAL_PATH}:{kind}", kind, source=FALLBACK_MATERIAL_PATH)
        inputs = {}
        for name, (t, default) in PREVIEW_SURFACE_INPUTS.items():
            inputs[name] = b.param(f"fallback_{name}", t, default)
        inputs["diffuseColor"] = b.primvar("displayColor", ir.COLOR,
                                           ir.as_expr(PREVIEW_SURFACE_INPUTS["diffuseColor"][1]))
        inputs["opacity"] = b.primvar("displayOpacity", FLOAT, ir.as_expr(1.0))
        preview_surface(b, inputs, "transparent", None)
        programs[kind] = b.build()
    return MaterialPrograms(FALLBACK_MATERIAL_PATH, programs["surface"], programs["opacity"],
                            opaque=False)


def _statically_opaque(node: Any) -> bool:
    """Opacity is a known constant >= 1 (or at or above a cut-out threshold)."""
    def value_of(name: str) -> float | None:
        inp = node.inputs.get(name)
        if inp is not None and inp.connection is not None:
            return None
        if inp is None or inp.value is None:
            return float(PREVIEW_SURFACE_INPUTS[name][1])
        return float(inp.value)

    opacity, threshold = value_of("opacity"), value_of("opacityThreshold")
    if opacity is None:
        return False
    if threshold is None:
        return opacity >= 1.0
    return opacity >= threshold if threshold > 0 else opacity >= 1.0


class NetworkLowering:
    """Turns the nodes reachable from one surface into IR for one builder.

    Its parameter rules - an input's `Param` named by the attribute that
    holds its value, one GLSL-safe uniform name per path - are shared with
    the MaterialX front-end, so globs and edits name the same paths there."""

    def __init__(self, material: Any, builder: ProgramBuilder, diagnostics: Diagnostics):
        self.material = material
        self.b = builder
        self.diag = diagnostics
        self.node_outputs: dict[str, dict[str, Expr] | None] = {}
        self.unsupported: set[str] = set()
        self._visiting: dict[str, None] = {}  # the nodes being lowered, consumer first
        self._names: dict[str, str] = {}  # attribute path -> uniform name

    # ------------------------------------------------------------ inputs
    def input_expr(self, node: Any, name: str, t: IRType, default: Any) -> Expr:
        inp = node.inputs.get(name)
        if inp is not None and inp.connection is not None:
            upstream = self.connected_output(inp.connection, f"{node.path}.inputs:{name}")
            if upstream is not None:
                coerced = coerce_connection(upstream, t)
                if coerced is not None:
                    return coerced
                self.diag.warn("type-mismatch", f"{node.path}.inputs:{name}",
                               f"cannot connect a {upstream.type} output to a {t} input; "
                               "using the default")
            value = default
        else:
            value = default if inp is None or inp.value is None else inp.value
        path = inp.param_path if inp is not None and inp.param_path else f"{node.path}.inputs:{name}"
        return self.b.param(self.uniform_name(node, name, path), t,
                            parameter_value(value, t, path), path)

    def token(self, node: Any, name: str, default: str,
              allowed: tuple[str, ...] | None = None) -> str:
        """A compile-time token; a value outside ``allowed`` warns at the
        attribute and falls back to ``default``."""
        inp = node.inputs.get(name)
        if inp is None or inp.value is None:
            return default
        value = str(inp.value)
        if allowed is not None and value not in allowed:
            self.diag.warn("bad-value", f"{node.path}.inputs:{name}",
                           f"unknown {name} {value!r}; using {default!r}")
            return default
        return value

    def connected_output(self, conn: Any, consumer: str) -> Expr | None:
        outputs = self.node_output_exprs(conn.node)
        if outputs is None:
            return None
        expr = outputs.get(conn.output)
        if expr is None:
            self.diag.warn("bad-connection", consumer,
                           f"{conn.node} has no output {conn.output!r}; using the default")
        return expr

    # ------------------------------------------------------------- nodes
    def node_output_exprs(self, path: str) -> dict[str, Expr] | None:
        if path in self.node_outputs:
            return self.node_outputs[path]
        node = self.material.nodes.get(path)
        if node is None:
            self.diag.warn("bad-connection", path, "connected shader is not in the network")
            self.node_outputs[path] = None
            return None
        if path in self._visiting:
            chain = list(self._visiting)
            raise connection_cycle_error(self.material.path, chain[chain.index(path):] + [path])
        self._visiting[path] = None
        try:
            outputs = self._lower_node(node)
        finally:
            del self._visiting[path]
        self.node_outputs[path] = outputs
        return outputs

    def _lower_node(self, node: Any) -> dict[str, Expr] | None:
        sid = node.shader_id
        if sid == "UsdUVTexture":
            inputs = {n: self.input_expr(node, n, t, d) for n, (t, d) in UV_TEXTURE_INPUTS.items()}
            tokens = {n: self.token(node, n, d, UV_TEXTURE_TOKEN_VALUES.get(n))
                      for n, d in UV_TEXTURE_TOKENS.items()}
            return uv_texture(inputs, tokens)
        if sid == "UsdTransform2d":
            inputs = {n: self.input_expr(node, n, t, d) for n, (t, d) in TRANSFORM2D_INPUTS.items()}
            return transform_2d(inputs)
        if sid in PRIMVAR_READER_IDS:
            value_type = sid[len("UsdPrimvarReader_"):]
            t, default = PRIMVAR_READER_TYPES[value_type]
            fallback = self.input_expr(node, "fallback", t, default)
            varname = self.token(node, "varname", "")
            if not varname:
                self.diag.warn("bad-value", f"{node.path}.inputs:varname",
                               "primvar reader has no varname; using its fallback")
                return {"result": fallback}
            return primvar_reader(self.b, value_type, varname, fallback)
        self.unsupported.add(node.path)
        self.diag.warn("unsupported-shader", node.path,
                       f"shader id {sid!r} is not supported; inputs it drives use their defaults")
        return None

    # ------------------------------------------------------- normal maps
    def normal_map_frame(self, surface: Any) -> NormalMapFrame | None:
        """The tangent frame for a connected ``normal`` input, found by
        following the normal map's texture coordinates back to a primvar."""
        inp = surface.inputs.get("normal")
        if inp is None or inp.connection is None:
            return None
        texture = self.material.nodes.get(inp.connection.node)
        varname, matrix = "st", None
        if texture is not None and texture.shader_id == "UsdUVTexture":
            st = texture.inputs.get("st")
            source = self.material.nodes.get(st.connection.node) if st and st.connection else None
            if source is not None and source.shader_id == "UsdTransform2d":
                scale = self.input_expr(source, "scale", FLOAT2, (1.0, 1.0))
                rotation = call("radians", self.input_expr(source, "rotation", FLOAT, 0.0))
                c, s = call("cos", rotation), call("sin", rotation)
                matrix = (c * scale[0], -s * scale[1], s * scale[0], c * scale[1])
                inner = source.inputs.get("in")
                source = (self.material.nodes.get(inner.connection.node)
                          if inner is not None and inner.connection else None)
            if source is not None and source.shader_id in PRIMVAR_READER_IDS:
                varname = self.token(source, "varname", "st") or "st"
            else:
                self.diag.warn("normal-map", f"{surface.path}.inputs:normal",
                               "normal map coordinates do not come from a primvar reader; "
                               "tangent frame uses primvar 'st'")
        return NormalMapFrame(varname, matrix)

    def report_ignored_inputs(self, surface: Any) -> None:
        disp = surface.inputs.get("displacement")
        if disp is not None and (disp.connection is not None or float(disp.value or 0.0) != 0.0):
            self.diag.warn("unsupported-input", f"{surface.path}.inputs:displacement",
                           "displacement is not supported and is ignored")

    # --------------------------------------------------------------- names
    def uniform_name(self, node: Any, name: str, path: str) -> str:
        """A GLSL-safe parameter name, unique per attribute path (two paths
        that sanitize alike get a numeric suffix)."""
        if path in self._names:
            return self._names[path]
        rel = node.path[len(self.material.path):] if node.path.startswith(self.material.path) \
            else node.path
        base = re.sub(r"[^0-9A-Za-z_]", "_", f"{rel.strip('/')}__{name}") or name
        taken = set(self._names.values())
        unique, suffix = base, 1
        while unique in taken:
            unique, suffix = f"{base}_{suffix}", suffix + 1
        self._names[path] = unique
        return unique


def connection_cycle(nodes: dict[str, Any], roots: list[str]) -> list[str] | None:
    """The first connection cycle reachable from ``roots`` in a network
    (``nodes`` shaped like `bake.scene.Material.nodes`), as the shader paths
    along it, consumer first and closing on its first node; None if the
    network is acyclic.  A cycle has no value to compute: each of its shaders
    would need its own output first."""
    done: set[str] = set()
    for root in roots:
        if root in done or root not in nodes:
            continue
        path_to: list[str] = [root]
        on_path = {root}
        pending = [iter(_upstream(nodes[root], nodes))]
        while pending:
            upstream = next(pending[-1], None)
            if upstream is None:
                pending.pop()
                finished = path_to.pop()
                on_path.discard(finished)
                done.add(finished)
            elif upstream in on_path:
                return path_to[path_to.index(upstream):] + [upstream]
            elif upstream not in done:
                path_to.append(upstream)
                on_path.add(upstream)
                pending.append(iter(_upstream(nodes[upstream], nodes)))
    return None


def _upstream(node: Any, nodes: dict[str, Any]) -> list[str]:
    return sorted({inp.connection.node for inp in node.inputs.values()
                   if inp.connection is not None and inp.connection.node in nodes})


def connection_cycle_error(material_path: str, cycle: list[str]) -> InputError:
    """The error for a connection cycle, naming its shaders."""
    return InputError(f"shader connection cycle {' -> '.join(cycle)} (each reads the next one's "
                      "output): the network has no value to compute; break one connection",
                      where=material_path)


def coerce_connection(expr: Expr, t: IRType) -> Expr | None:
    """UsdShade connection rules between our value types."""
    src = expr.type
    if src.width == t.width:
        if t in ir.TRIPLES and src != t:
            return call(f"to_{t.name}", expr)
        return expr
    if src.width == 1:
        if t in ir.TRIPLES:
            return call(f"to_{t.name}", expr)
        if t == FLOAT2:
            return call("make_float2", expr, expr)
        if t == FLOAT4:
            return call("make_float4", expr, expr, expr, expr)
    if t.width == 1:
        return expr[0]
    if src.width == 4 and t.width == 3:
        inner = call("xyz", expr)
        return call(f"to_{t.name}", inner) if t in ir.TRIPLES else inner
    if src.width == 3 and t == FLOAT4:
        return call("make_float4", expr[0], expr[1], expr[2], 1.0)
    if src.width >= 2 and t == FLOAT2:
        return call("make_float2", expr[0], expr[1])
    return None


def parameter_value(value: Any, t: IRType, where: str) -> Any:
    """Plain USD values to parameter values of type ``t`` (finite only)."""
    if t.kind == "string":
        return str(value)
    if t.kind == "int":
        return int(value)
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(array)):
        raise InputError(f"value {value!r} is not finite", where=where)
    if array.size == 1 and t.width > 1:
        array = np.repeat(array, t.width)
    if array.size != t.width:
        if array.size > t.width:
            array = array[: t.width]
        else:
            array = np.concatenate([array, np.ones(t.width - array.size)])
    return float(array[0]) if t.width == 1 else tuple(float(v) for v in array)


__all__ = ["MaterialPrograms", "NetworkLowering", "lower_material", "fallback_material_programs",
           "coerce_connection", "parameter_value",
           "connection_cycle", "connection_cycle_error", "FALLBACK_MATERIAL_PATH"]
