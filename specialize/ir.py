"""The shading IR: a small typed language with structured control flow.

docs/architecture.md section 3.2; paper chapter 3.  Every material on a stage and every
UsdLux light is lowered to this IR once.  Two back-ends execute it: the numpy
interpreter (`interpreter.py`, the oracle and the bake-time engine) and GLSL
generation for the dynamic part (`glsl_codegen.py`).  The specializing compiler (paper section
3.1) builds its dependence graph directly from these nodes, so the IR keeps
data and control dependences explicit:

* every *use* of a variable is its own `VarRef` node (the analysis links each
  use to its last prior `Assign`);
* control flow is structured (`If`, `For` with static bounds, `While` with a
  static iteration bound, `Break`, `Continue`) so join points are known;
* lighting enters only through the `Illuminance` light loop (RSL's
  `illuminance`, paper section 3.1.1), whose body reads `LightValue` nodes
  (`L`, `Cl`, ...) produced by the light's own IR program;
* user functions do not exist at this level: front-ends inline them (the paper
  inlines before analysis), built-ins (`Call`) have known semantics in
  `builtins.py`.

Values are arrays over shading points with the component axis last: a float is
shape (n,), a colour (n, 3).  Uniform values (parameters, constants) simply lack
the leading point axis, and numpy broadcasting does the rest.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

import numpy as np

_ids = itertools.count(1)


# --------------------------------------------------------------------------
# Types
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class IRType:
    """A value type: its name, number of float components and role.

    Colour, point, vector and normal are all three floats but stay distinct
    so that transforms treat each correctly (docs/architecture.md section 3.2).
    """

    name: str
    width: int
    kind: str = "float"  # "float" | "int" | "bool" | "string"

    def __repr__(self) -> str:
        return self.name

    @property
    def is_numeric(self) -> bool:
        return self.kind in ("float", "int", "bool")


FLOAT = IRType("float", 1)
INT = IRType("int", 1, "int")
BOOL = IRType("bool", 1, "bool")
FLOAT2 = IRType("float2", 2)
COLOR = IRType("color", 3)
POINT = IRType("point", 3)
VECTOR = IRType("vector", 3)
NORMAL = IRType("normal", 3)
FLOAT3 = IRType("float3", 3)
FLOAT4 = IRType("float4", 4)
MATRIX = IRType("matrix", 16)
STRING = IRType("string", 1, "string")

TRIPLES = (COLOR, POINT, VECTOR, NORMAL, FLOAT3)
TYPES_BY_NAME = {t.name: t for t in (FLOAT, INT, BOOL, FLOAT2, COLOR, POINT, VECTOR,
                                     NORMAL, FLOAT3, FLOAT4, MATRIX, STRING)}


def vector_of_width(width: int) -> IRType:
    return {1: FLOAT, 2: FLOAT2, 3: FLOAT3, 4: FLOAT4}[width]


def numpy_dtype(t: IRType):
    return {"float": np.float32, "int": np.int64, "bool": np.bool_}.get(t.kind, object)


# --------------------------------------------------------------------------
# Expressions
# --------------------------------------------------------------------------

class _Operators:
    """Operators that build IR instead of computing, shared by expressions and
    variables (a variable operand reads it: one fresh `VarRef` per use)."""

    def _operand(self) -> "Expr":
        raise NotImplementedError

    def __add__(self, o): return call("add", self._operand(), o)
    def __radd__(self, o): return call("add", o, self._operand())
    def __sub__(self, o): return call("sub", self._operand(), o)
    def __rsub__(self, o): return call("sub", o, self._operand())
    def __mul__(self, o): return call("mul", self._operand(), o)
    def __rmul__(self, o): return call("mul", o, self._operand())
    def __truediv__(self, o): return call("div", self._operand(), o)
    def __rtruediv__(self, o): return call("div", o, self._operand())
    def __neg__(self): return call("neg", self._operand())
    def __pow__(self, o): return call("pow", self._operand(), o)
    def __rpow__(self, o): return call("pow", o, self._operand())
    def __lt__(self, o): return call("lt", self._operand(), o)
    def __le__(self, o): return call("le", self._operand(), o)
    def __gt__(self, o): return call("gt", self._operand(), o)
    def __ge__(self, o): return call("ge", self._operand(), o)
    # == and != build IR too; nodes hash by identity (their id).
    def __eq__(self, o): return call("eq", self._operand(), o)  # type: ignore[override]
    def __ne__(self, o): return call("ne", self._operand(), o)  # type: ignore[override]
    def __and__(self, o): return call("and", self._operand(), o)
    def __rand__(self, o): return call("and", o, self._operand())
    def __or__(self, o): return call("or", self._operand(), o)
    def __ror__(self, o): return call("or", o, self._operand())
    def __invert__(self): return call("not", self._operand())
    __hash__ = object.__hash__

    def __getitem__(self, index: int) -> "Expr":
        return call("component", self._operand(), Const(int(index), INT))

    @property
    def x(self): return self[0]
    @property
    def y(self): return self[1]
    @property
    def z(self): return self[2]
    @property
    def w(self): return self[3]

    def __bool__(self):
        raise TypeError("IR values have no truth value; use an If statement in the IR")


class Expr(_Operators):
    """Base of all expression nodes.

    Nodes are compared by identity (two structurally equal expressions at two
    sites are two nodes), which is what a dependence graph needs.  Operators
    build `Call` nodes so IR code reads like the maths it implements.
    """

    type: IRType
    id: int

    def children(self) -> tuple["Expr", ...]:
        return ()

    def _operand(self) -> "Expr":
        return self


def _new_id() -> int:
    return next(_ids)


@dataclass(eq=False)
class Const(Expr):
    """A literal.  Strings are ids (texture files, wrap modes, tokens)."""

    value: Any
    type: IRType
    id: int = field(default_factory=_new_id)

    def __post_init__(self):
        if self.type.kind != "string":
            self.value = np.asarray(self.value, dtype=numpy_dtype(self.type))


@dataclass(eq=False)
class Param(Expr):
    """A shader or light parameter bound per run (the uniforms of the GPU).

    ``name`` is unique within a program; ``path`` is the USD attribute path
    that holds it (``/World/Looks/Red/Surface.inputs:roughness``) - what users
    edit and what dynamic-parameter globs match (paper section 3.1.2).
    """

    name: str
    type: IRType
    default: Any
    path: str = ""
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class Global(Expr):
    """A per-shading-point value supplied by the renderer (P, N, I, ...)."""

    name: str
    type: IRType
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class PrimvarRead(Expr):
    """A geometric primvar interpolated at the shading point, or ``fallback``
    on prims that do not carry it (UsdPrimvarReader semantics)."""

    name: str
    type: IRType
    fallback: Expr
    id: int = field(default_factory=_new_id)

    def children(self):
        return (self.fallback,)


@dataclass(eq=False)
class LightValue(Expr):
    """A value the current light sample provides inside `Illuminance`:
    ``L`` (unit vector towards the light), ``Cl`` (its contribution: radiance
    over sampling density, shadowed), ``light_diffuse``, ``light_specular``."""

    name: str
    type: IRType
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class CacheRead(Expr):
    """A cached value read from the deep framebuffer (paper section 3.2):
    the specializing compiler replaces each static value that feeds dynamic
    code by one of these; ``name`` is the channel in the `ChannelLayout`."""

    name: str
    type: IRType
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class VarRef(Expr):
    """One use of a variable; it reads the last prior assignment."""

    var: "Variable"
    id: int = field(default_factory=_new_id)

    @property
    def type(self) -> IRType:  # type: ignore[override]
        return self.var.type


@dataclass(eq=False)
class Call(Expr):
    """An operator or built-in applied to arguments (see builtins.py)."""

    op: str
    args: tuple[Expr, ...]
    type: IRType
    id: int = field(default_factory=_new_id)

    def children(self):
        return self.args


LIGHT_VALUES = {
    "L": VECTOR,
    "Cl": COLOR,
    "light_diffuse": FLOAT,
    "light_specular": FLOAT,
}

SURFACE_GLOBALS = {
    "P": POINT,          # position, camera-relative world space
    "N": NORMAL,         # interpolated shading normal (not face-forwarded)
    "Ng": NORMAL,        # geometric normal
    "I": VECTOR,         # unit incident direction, eye towards P
    "time": FLOAT,       # shutter time of the shading point
    "seed": INT,         # per-point hash that decorrelates light samples
    "prim_id": INT,
}

LIGHT_GLOBALS = {
    **SURFACE_GLOBALS,
    "light_sample": INT,        # index k of the light sample (uniform)
    "light_sample_count": INT,  # number of samples K of this light (uniform)
    "light_index": INT,         # which light of the scene (uniform)
}


# --------------------------------------------------------------------------
# Variables and statements
# --------------------------------------------------------------------------

@dataclass(eq=False)
class Variable(_Operators):
    """A named, typed storage location.  Reading it creates a fresh `VarRef`
    per use, so every use is its own node for the dependence analysis."""

    name: str
    type: IRType
    id: int = field(default_factory=_new_id)

    def ref(self) -> VarRef:
        return VarRef(self)

    def _operand(self) -> VarRef:
        return self.ref()

    __hash__ = object.__hash__


class Stmt:
    id: int

    def blocks(self) -> tuple["Block", ...]:
        return ()


Block = tuple  # tuple[Stmt, ...]


@dataclass(eq=False)
class Assign(Stmt):
    var: Variable
    value: Expr
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class If(Stmt):
    cond: Expr
    then: Block
    orelse: Block = ()
    id: int = field(default_factory=_new_id)

    def blocks(self):
        return (self.then, self.orelse)


@dataclass(eq=False)
class For(Stmt):
    """``for var in range(start, stop)`` with compile-time bounds (the paper
    needs static bounds to lay out cached values, section 3.2.1)."""

    var: Variable
    start: int
    stop: int
    body: Block
    id: int = field(default_factory=_new_id)

    def blocks(self):
        return (self.body,)


@dataclass(eq=False)
class While(Stmt):
    """``while cond`` with a static iteration bound (``max_iterations``)."""

    cond: Expr
    body: Block
    max_iterations: int
    id: int = field(default_factory=_new_id)

    def blocks(self):
        return (self.body,)


@dataclass(eq=False)
class Break(Stmt):
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class Continue(Stmt):
    id: int = field(default_factory=_new_id)


@dataclass(eq=False)
class Illuminance(Stmt):
    """The light loop: ``body`` runs once per light sample of every light
    linked to the shading point, reading `LightValue` nodes (paper 3.1.1)."""

    body: Block
    id: int = field(default_factory=_new_id)

    def blocks(self):
        return (self.body,)


@dataclass(eq=False)
class SetOutput(Stmt):
    """Assign a program output (``Ci``, ``Oi``, ``L``, ``Cl``...)."""

    name: str
    value: Expr
    id: int = field(default_factory=_new_id)


# --------------------------------------------------------------------------
# Programs
# --------------------------------------------------------------------------

@dataclass(eq=False)
class Program:
    """A complete shader in the IR.

    ``kind`` is "surface" (outputs ``Ci`` premultiplied radiance towards the
    eye, ``Oi`` opacity, optional AOVs), "opacity" (``Oi`` only: what
    visibility needs to build hit lists), "light" (outputs the
    `LIGHT_VALUES`), "static" (the cache-computing half of a specialized
    surface: one output per channel) or "dynamic" (the re-shading half: reads
    `CacheRead` channels, outputs ``Ci``).  ``params`` are the parameters the program reads, by
    name; ``source`` names the USD prim it was lowered from.
    """

    name: str
    kind: str
    body: Block
    outputs: dict[str, IRType]
    params: dict[str, Param]
    source: str = ""
    notes: tuple[str, ...] = ()

    def walk_statements(self) -> Iterator[Stmt]:
        yield from walk_statements(self.body)

    def walk_expressions(self) -> Iterator[Expr]:
        yield from walk_program_expressions(self)

    def has_light_loop(self) -> bool:
        return any(isinstance(s, Illuminance) for s in self.walk_statements())

    def top_level_light_loops_only(self) -> bool:
        """True when every light loop is a top-level statement (what per-light
        output capture needs; see interpreter.run_light_groups)."""
        nested = any(isinstance(s, Illuminance)
                     for top in self.body for blk in top.blocks()
                     for s in walk_statements(blk))
        return not nested


def walk_statements(block: Sequence[Stmt]) -> Iterator[Stmt]:
    for stmt in block:
        yield stmt
        for sub in stmt.blocks():
            yield from walk_statements(sub)


def statement_expressions(stmt: Stmt) -> tuple[Expr, ...]:
    if isinstance(stmt, (Assign, SetOutput)):
        return (stmt.value,)
    if isinstance(stmt, (If, While)):
        return (stmt.cond,)
    return ()


def map_expressions(block: Sequence[Stmt], fn) -> tuple:
    """The statements of ``block`` rebuilt with every root expression
    replaced by ``fn(expr)`` (control flow kept, sub-blocks mapped too)."""
    out: list = []
    for stmt in block:
        if isinstance(stmt, Assign):
            out.append(Assign(stmt.var, fn(stmt.value)))
        elif isinstance(stmt, SetOutput):
            out.append(SetOutput(stmt.name, fn(stmt.value)))
        elif isinstance(stmt, If):
            out.append(If(fn(stmt.cond), map_expressions(stmt.then, fn),
                          map_expressions(stmt.orelse, fn)))
        elif isinstance(stmt, For):
            out.append(For(stmt.var, stmt.start, stmt.stop, map_expressions(stmt.body, fn)))
        elif isinstance(stmt, While):
            out.append(While(fn(stmt.cond), map_expressions(stmt.body, fn), stmt.max_iterations))
        elif isinstance(stmt, Illuminance):
            out.append(Illuminance(map_expressions(stmt.body, fn)))
        else:
            out.append(stmt)
    return tuple(out)


def walk_expression(expr: Expr, seen: set[int] | None = None) -> Iterator[Expr]:
    """Each node of an expression DAG once, children before parents."""
    seen = set() if seen is None else seen
    stack: list[tuple[Expr, bool]] = [(expr, False)]
    while stack:
        node, expanded = stack.pop()
        if node.id in seen:
            continue
        if expanded:
            seen.add(node.id)
            yield node
            continue
        stack.append((node, True))
        for child in node.children():
            if child.id not in seen:
                stack.append((child, False))


def walk_program_expressions(program: Program) -> Iterator[Expr]:
    seen: set[int] = set()
    for stmt in program.walk_statements():
        for root in statement_expressions(stmt):
            yield from walk_expression(root, seen)


# --------------------------------------------------------------------------
# Construction helpers
# --------------------------------------------------------------------------

def as_expr(value: Any) -> Expr:
    """Lift Python numbers, tuples and Variables into IR expressions."""
    if isinstance(value, Expr):
        return value
    if isinstance(value, Variable):
        return value.ref()
    if isinstance(value, bool):
        return Const(value, BOOL)
    if isinstance(value, (int, np.integer)):
        return Const(float(value), FLOAT)
    if isinstance(value, (float, np.floating)):
        return Const(float(value), FLOAT)
    if isinstance(value, (tuple, list)) and all(isinstance(v, (int, float)) for v in value):
        return Const(tuple(float(v) for v in value), vector_of_width(len(value)))
    if isinstance(value, str):
        return Const(value, STRING)
    raise TypeError(f"cannot use {value!r} in the shading IR")


def call(op: str, *args: Any) -> Call:
    """Build a `Call`, inferring its result type from the built-in's rule."""
    from .builtins import BUILTINS  # late import: builtins depends on ir

    exprs = tuple(as_expr(a) for a in args)
    builtin = BUILTINS.get(op)
    if builtin is None:
        raise KeyError(f"unknown shading IR built-in {op!r}")
    return Call(op, exprs, builtin.result_type(exprs))


def contains_state(expr: Expr) -> bool:
    """True if the value depends on variables or the current light sample, i.e.
    it cannot be memoized for a whole batch of shading points."""
    return any(isinstance(n, (VarRef, LightValue)) for n in walk_expression(expr))
