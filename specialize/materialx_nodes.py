"""MaterialX source-code nodes in the shading IR: the registry and its contract.

docs/architecture.md section 3.2, front-end 2.  Every *atomic* MaterialX node
definition (one the library implements in GLSL source rather than as a node
graph) has its semantics written once in the IR, like the UsdPreviewSurface
nodes of `usdshade_nodes.py`, so the numpy interpreter and the GLSL back-end
run the same maths.  Implementations are registered per node *category*
(``add``, ``ifgreater``, ``noise3d``, ``dielectric_bsdf``) and cover every
type variant of it: a `NodeCall` carries the definition, so an
implementation reads the output type from it.

An implementation receives the node's inputs already resolved - a
connection is the upstream output, an authored value a `Param` carrying the
USD attribute path, an unauthored one the library default (or its default
geometric property, through the `LoweringContext`) - and returns its outputs
by name.  String and filename inputs (``filtertype``, ``file``, ``space``)
arrive in ``tokens`` as compile-time constants.  Closure inputs (BSDF, EDF,
surfaceshader) are lowering-time objects from `materialx_closures`.

The category modules register themselves on import:
`materialx_math_nodes` (math, channel, compositing, adjustment,
conditional, organization, constants), `materialx_pattern_nodes` (noises,
ramps, geometric and texture nodes), `materialx_closures` (pbrlib).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from .diagnostics import Diagnostics
from .ir import Expr, IRType
from .ir_builder import ProgramBuilder
from .materialx_library import CLOSURE_TYPES, VALUE_TYPES, NodeDefinition


class LoweringContext(Protocol):
    """What a node implementation may ask of the program being built.

    Geometric data comes through here, never from ``b.global_`` directly, so
    the same node IR runs in a material (globals and primvars of the shading
    point) and in the node tests (channels of random points).  Spaces are
    "world" or "object" (MaterialX's ``space`` input; "model" reads as
    "object").  Vectors come back as VECTOR, positions as POINT.
    """

    b: ProgramBuilder
    diagnostics: Diagnostics

    def position(self, space: str) -> Expr: ...
    def normal(self, space: str) -> Expr: ...
    def tangent(self, space: str) -> Expr: ...
    def bitangent(self, space: str) -> Expr: ...
    def texcoord(self, index: int, type: IRType) -> Expr: ...
    def primvar(self, name: str, type: IRType, fallback: Expr) -> Expr: ...
    def view_direction(self, space: str) -> Expr: ...
    def object_to_world(self) -> Expr: ...
    def time(self) -> Expr: ...
    def frame(self) -> Expr: ...


@dataclass
class NodeCall:
    """One node instance being lowered."""

    definition: NodeDefinition
    inputs: dict[str, Any]        # input name -> Expr (values) or closure object
    tokens: dict[str, str]        # string/filename inputs, compile-time
    ctx: LoweringContext
    path: str = ""                # the USD prim (or graph node) it came from, for messages
    authored: frozenset[str] = field(default_factory=frozenset)  # inputs given a value/connection

    @property
    def b(self) -> ProgramBuilder:
        return self.ctx.b

    def output_type(self, name: str = "out") -> IRType:
        """The IR type of an output (the only one when ``name`` is absent)."""
        mx_type = self.definition.outputs.get(name) or self.definition.output_type
        return VALUE_TYPES[mx_type]

    def warn(self, code: str, message: str) -> None:
        self.ctx.diagnostics.warn(code, self.path or self.definition.name, message)


NodeImplementation = Callable[[NodeCall], dict[str, Any]]

# category -> implementation; `unsupported` below lists the deliberate gaps.
NODE_IMPLEMENTATIONS: dict[str, NodeImplementation] = {}
# category -> why it is not implemented (the coverage table's exclusions).
EXCLUDED_CATEGORIES: dict[str, str] = {}
# nodedef name -> why (one type variant excluded while its category is not).
EXCLUDED_DEFINITIONS: dict[str, str] = {}


def registry_key(definition: NodeDefinition) -> str:
    """The registry key of a definition: its category, prefixed with
    ``closure:`` when it outputs a closure or shader - ``mix``, ``add`` and
    ``multiply`` exist for values (stdlib) and for BSDFs (pbrlib)."""
    closure = definition.output_type in CLOSURE_TYPES
    return ("closure:" if closure else "") + definition.category


def node(*categories: str, closure: bool = False
         ) -> Callable[[NodeImplementation], NodeImplementation]:
    """Register an implementation for one or more node categories (of the
    closure-typed definitions when ``closure``)."""
    def register(fn: NodeImplementation) -> NodeImplementation:
        for category in categories:
            key = ("closure:" if closure else "") + category
            if key in NODE_IMPLEMENTATIONS:
                raise ValueError(f"MaterialX category {key!r} registered twice")
            NODE_IMPLEMENTATIONS[key] = fn
        return fn
    return register


def implementation_for(definition: NodeDefinition) -> NodeImplementation | None:
    load_implementations()
    return NODE_IMPLEMENTATIONS.get(registry_key(definition))


def exclude(reason: str, *categories: str, closure: bool = False) -> None:
    """Record categories deliberately left out, with the reason."""
    for category in categories:
        EXCLUDED_CATEGORIES[("closure:" if closure else "") + category] = reason


def exclude_definitions(reason: str, *names: str) -> None:
    for name in names:
        EXCLUDED_DEFINITIONS[name] = reason


def load_implementations() -> dict[str, NodeImplementation]:
    """Import the category modules (they register on import) and return the
    registry."""
    from . import materialx_closures, materialx_math_nodes, materialx_pattern_nodes  # noqa: F401

    return NODE_IMPLEMENTATIONS


def unsupported_reason(definition: NodeDefinition) -> str | None:
    """Why ``definition`` cannot be lowered as an atomic node, or None."""
    from .materialx_library import UNSUPPORTED_TYPES

    load_implementations()
    if definition.name in EXCLUDED_DEFINITIONS:
        return EXCLUDED_DEFINITIONS[definition.name]
    for inp in definition.inputs:
        if inp.mx_type in UNSUPPORTED_TYPES:
            return f"input {inp.name}: {UNSUPPORTED_TYPES[inp.mx_type]}"
    for name, mx_type in definition.outputs.items():
        if mx_type in UNSUPPORTED_TYPES:
            return f"output {name}: {UNSUPPORTED_TYPES[mx_type]}"
    if definition.implementation == "none":
        return "the MaterialX library has no GLSL implementation for it"
    if definition.implementation == "nodegraph":
        return None
    key = registry_key(definition)
    if key in EXCLUDED_CATEGORIES:
        return EXCLUDED_CATEGORIES[key]
    if key not in NODE_IMPLEMENTATIONS:
        return "not implemented"
    return None


__all__ = ["LoweringContext", "NodeCall", "NodeImplementation", "NODE_IMPLEMENTATIONS",
           "registry_key", "implementation_for",
           "EXCLUDED_CATEGORIES", "EXCLUDED_DEFINITIONS", "node", "exclude",
           "exclude_definitions", "load_implementations", "unsupported_reason"]
