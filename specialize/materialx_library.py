"""The MaterialX data libraries as the source of truth for MaterialX nodes.

docs/architecture.md section 3.2, front-end 2.  A MaterialX shader network names
its nodes by *node definition* (``ND_standard_surface_surfaceshader``,
``ND_image_color3``, ...).  The `materialx` package ships the standard data
libraries (stdlib, pbrlib, bxdf, cmlib, ...) that give every definition its
signature - inputs, their types, defaults, uniform flags, enumerations and
default geometric properties - and, for the definitions that are themselves
node graphs (standard_surface, open_pbr_surface, tiledimage, the colour-space
transforms, ...), their implementation.  Nothing here restates a node by
hand: the front-end reads signatures from this module and expands node graphs
from the library's own definition.

The libraries are loaded once per process (`library()`), and each definition
is summarised once into a `NodeDefinition`, plain data the rest of
`specialize/` reads without touching MaterialX objects.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import ir
from .ir import IRType

# MaterialX value types that are IR values.  ``vector3`` is a VECTOR: the
# spaces of `position`/`normal`/`tangent` are explicit node inputs, so the
# front-end coerces points and normals into it where they meet.
VALUE_TYPES: dict[str, IRType] = {
    "float": ir.FLOAT,
    "integer": ir.INT,
    "boolean": ir.BOOL,
    "color3": ir.COLOR,
    "color4": ir.FLOAT4,
    "vector2": ir.FLOAT2,
    "vector3": ir.VECTOR,
    "vector4": ir.FLOAT4,
    "matrix44": ir.MATRIX,
    # A matrix33 is a MATRIX holding it in its upper-left 3x3, the rest of
    # the identity around it (`embed_matrix33`): the 4x4 products, inverse,
    # transpose and determinant then give the 3x3 ones.
    "matrix33": ir.MATRIX,
    "string": ir.STRING,
    "filename": ir.STRING,
}
# Closure and shader types: lowering-time objects (`materialx_closures`), not
# IR values - they are evaluated inside the light loop of the surface.
CLOSURE_TYPES = frozenset({"BSDF", "EDF", "VDF", "surfaceshader", "material",
                           "displacementshader", "volumeshader", "lightshader"})
# Types the IR has no representation for (the reason is reported).
UNSUPPORTED_TYPES = {
    "floatarray": "the IR has no array values",
    "integerarray": "the IR has no array values",
}
TOKEN_TYPES = frozenset({"string", "filename"})


@dataclass(frozen=True)
class NodeInput:
    """One input of a node definition, as the library declares it."""

    name: str
    mx_type: str
    default: Any            # a Python value (float, int, bool, str, tuple) or None
    uniform: bool
    enum: tuple[str, ...]
    default_geomprop: str   # "UV0", "Nworld", "Pobject", ... or ""

    @property
    def ir_type(self) -> IRType | None:
        return VALUE_TYPES.get(self.mx_type)

    @property
    def is_closure(self) -> bool:
        return self.mx_type in CLOSURE_TYPES

    @property
    def is_token(self) -> bool:
        return self.mx_type in TOKEN_TYPES


@dataclass(frozen=True)
class NodeDefinition:
    """A MaterialX node definition: what the `ND_*` id of a shader means.

    ``category`` is the node's name in documents (``image``, ``ifgreater``,
    ``standard_surface``); ``outputs`` maps output names to MaterialX types;
    ``implementation`` is "nodegraph" when the library implements it as a
    graph of other nodes (expanded by the front-end), "atomic" when it is a
    source-code node (written once in the IR, `materialx_nodes`), "none"
    when the library has no GLSL implementation at all.
    """

    name: str
    category: str
    node_group: str
    inputs: tuple[NodeInput, ...]
    outputs: dict[str, str]
    implementation: str
    graph_name: str = ""

    def input(self, name: str) -> NodeInput | None:
        for inp in self.inputs:
            if inp.name == name:
                return inp
        return None

    @property
    def output_type(self) -> str:
        """The type of the first (usually only) output."""
        return next(iter(self.outputs.values()))


@functools.lru_cache(maxsize=1)
def library() -> Any:
    """The MaterialX standard data libraries, loaded once per process."""
    import MaterialX as mx

    document = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), document)
    return document


def library_version() -> str:
    import MaterialX as mx

    return mx.getVersionString()


def embed_matrix33(values: Any) -> tuple[float, ...]:
    """Nine row-major values of a matrix33 as the 16 of its MATRIX."""
    flat = [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]
    if len(flat) != 9:
        raise ValueError(f"a matrix33 has 9 values, not {len(flat)}")
    out = [float(i == j) for i in range(4) for j in range(4)]
    for r in range(3):
        out[4 * r:4 * r + 3] = flat[3 * r:3 * r + 3]
    return tuple(out)


def python_value(element: Any) -> Any:
    """A MaterialX value element's value as plain Python (None if unset)."""
    if not element.getValueString():
        return None
    value = element.getValue()
    if isinstance(value, (bool, int, float, str)):
        return value
    if hasattr(value, "numRows"):  # Matrix33/44: row-major rows, flattened
        n = value.numRows()
        return tuple(float(value[i, j]) for i in range(n) for j in range(n))
    try:
        return tuple(float(v) for v in value.asTuple())
    except AttributeError:
        pass
    try:
        return tuple(float(v) for v in value)
    except TypeError:
        return str(element.getValueString())


def _summarize(nodedef: Any) -> NodeDefinition:
    import MaterialX as mx

    inputs = []
    for inp in nodedef.getActiveInputs():
        enum = inp.getAttribute("enum")
        inputs.append(NodeInput(
            name=inp.getName(), mx_type=inp.getType(), default=python_value(inp),
            uniform=bool(inp.getIsUniform()),
            enum=tuple(e.strip() for e in enum.split(",")) if enum else (),
            default_geomprop=inp.getDefaultGeomPropString()))
    outputs = {out.getName(): out.getType() for out in nodedef.getActiveOutputs()}
    impl = nodedef.getImplementation("genglsl")
    if impl is None:
        kind, graph = "none", ""
    elif impl.isA(mx.NodeGraph):
        kind, graph = "nodegraph", impl.getName()
    else:
        kind, graph = "atomic", ""
    return NodeDefinition(nodedef.getName(), nodedef.getNodeString(), nodedef.getNodeGroup(),
                          tuple(inputs), outputs, kind, graph)


@functools.lru_cache(maxsize=None)
def node_definition(name: str) -> NodeDefinition | None:
    """The definition ``name`` (``ND_...``) in the standard libraries, or None."""
    nodedef = library().getNodeDef(name)
    return None if nodedef is None else _summarize(nodedef)


@functools.lru_cache(maxsize=1)
def all_node_definitions() -> tuple[NodeDefinition, ...]:
    """Every definition of the standard libraries, in library order."""
    return tuple(node_definition(nd.getName()) for nd in library().getNodeDefs())


def is_materialx_shader(shader_id: str) -> bool:
    """True for a UsdShade ``info:id`` that names a MaterialX node definition
    (MaterialX's ``ND_`` convention; whether this library has it, and whether
    we can lower it, are `node_definition` and
    `materialx_frontend.definition_support`)."""
    return shader_id.startswith("ND_")


def implementation_graph(definition: NodeDefinition) -> Any:
    """The library's node graph implementing ``definition`` (a MaterialX
    NodeGraph element), for definitions with ``implementation == "nodegraph"``."""
    nodedef = library().getNodeDef(definition.name)
    return nodedef.getImplementation("genglsl")


def definition_of_node(node: Any) -> NodeDefinition | None:
    """The definition a node inside a library graph uses: its explicit
    ``nodedef`` attribute, else the library's match by category and types."""
    explicit = node.getNodeDefString()
    if explicit:
        return node_definition(explicit)
    nodedef = node.getNodeDef()
    return None if nodedef is None else node_definition(nodedef.getName())


__all__ = ["VALUE_TYPES", "CLOSURE_TYPES", "UNSUPPORTED_TYPES", "NodeInput", "NodeDefinition",
           "embed_matrix33",
           "library", "library_version", "python_value", "node_definition",
           "all_node_definitions", "is_materialx_shader", "implementation_graph",
           "definition_of_node"]
