"""An embedded language for writing shading IR in Python.

Like Halide's front-end, IR is written by running ordinary Python that builds
nodes: operators on `Expr` build calls, `with b.if_(...)` builds structured
control flow, and a Python function that emits IR is an inlined user function
(the paper inlines user functions before analysis, section 3.1.1).  Node
implementations (`usdshade_nodes.py`) and light shaders (`light_shaders.py`)
are written this way, once, and both back-ends execute the result.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator

from . import ir
from .ir import (Assign, Break, Continue, Expr, For, Global, If, Illuminance, IRType,
                 LightValue, Param, PrimvarRead, Program, SetOutput, Variable, While,
                 as_expr, call)


class ProgramBuilder:
    """Accumulates statements into nested blocks and produces a `Program`."""

    def __init__(self, name: str, kind: str, source: str = ""):
        if kind not in ("surface", "opacity", "light"):
            raise ValueError(f"unknown program kind {kind!r}")
        self.name = name
        self.kind = kind
        self.source = source
        self._blocks: list[list[ir.Stmt]] = [[]]
        self._params: dict[str, Param] = {}
        self._outputs: dict[str, IRType] = {}
        self._var_names: dict[str, int] = {}
        self._light_loop_depth = 0
        self._loop_depth = 0
        self.notes: list[str] = []

    # ------------------------------------------------------------- values
    def param(self, name: str, type: IRType, default: Any, path: str = "") -> Param:
        """A parameter (uniform).  Reusing a name returns the same node."""
        existing = self._params.get(name)
        if existing is not None:
            if existing.type != type:
                raise TypeError(f"parameter {name} declared as {existing.type} and {type}")
            if existing.path != path:
                raise ValueError(f"parameter {name} declared for {existing.path!r} and {path!r}")
            return existing
        p = Param(name, type, default, path)
        self._params[name] = p
        return p

    def global_(self, name: str) -> Global:
        table = ir.LIGHT_GLOBALS if self.kind == "light" else ir.SURFACE_GLOBALS
        if name not in table:
            raise KeyError(f"{self.kind} programs have no global {name!r}")
        return Global(name, table[name])

    def primvar(self, name: str, type: IRType, fallback: Any) -> PrimvarRead:
        return PrimvarRead(name, type, as_expr(fallback))

    def light(self, name: str) -> LightValue:
        if self._light_loop_depth == 0:
            raise SyntaxError(f"light value {name!r} read outside an illuminance loop")
        return LightValue(name, ir.LIGHT_VALUES[name])

    # ---------------------------------------------------------- variables
    def var(self, name: str, init: Any, type: IRType | None = None) -> Variable:
        """Declare a variable and assign its initial value."""
        value = as_expr(init)
        var_type = type or value.type
        if var_type.width != value.type.width:
            raise TypeError(f"{name}: cannot initialise {var_type} from {value.type}")
        count = self._var_names.get(name, 0)
        self._var_names[name] = count + 1
        var = Variable(name if count == 0 else f"{name}_{count}", var_type)
        self._emit(Assign(var, value))
        return var

    def set(self, var: Variable, value: Any) -> None:
        value = as_expr(value)
        if value.type.width != var.type.width:
            raise TypeError(f"{var.name}: cannot assign {value.type} to {var.type}")
        self._emit(Assign(var, value))

    def output(self, name: str, value: Any, type: IRType | None = None) -> None:
        value = as_expr(value)
        out_type = type or value.type
        previous = self._outputs.get(name)
        if previous is not None and previous.width != out_type.width:
            raise TypeError(f"output {name} assigned {previous} and {out_type}")
        self._outputs[name] = out_type
        self._emit(SetOutput(name, value))

    # ------------------------------------------------------- control flow
    @contextmanager
    def if_(self, cond: Any) -> Iterator[None]:
        cond = as_expr(cond)
        self._blocks.append([])
        try:
            yield
        finally:
            then = tuple(self._blocks.pop())
        self._emit(If(cond, then, ()))

    @contextmanager
    def else_(self) -> Iterator[None]:
        block = self._blocks[-1]
        if not block or not isinstance(block[-1], If) or block[-1].orelse:
            raise SyntaxError("else_() must directly follow an if_() block")
        self._blocks.append([])
        try:
            yield
        finally:
            block[-1].orelse = tuple(self._blocks.pop())

    @contextmanager
    def for_range(self, name: str, start: int, stop: int) -> Iterator[Variable]:
        var = Variable(name, ir.INT)
        self._blocks.append([])
        self._loop_depth += 1
        try:
            yield var
        finally:
            self._loop_depth -= 1
            body = tuple(self._blocks.pop())
        self._emit(For(var, int(start), int(stop), body))

    @contextmanager
    def while_(self, cond: Any, max_iterations: int) -> Iterator[None]:
        cond = as_expr(cond)
        self._blocks.append([])
        self._loop_depth += 1
        try:
            yield
        finally:
            self._loop_depth -= 1
            body = tuple(self._blocks.pop())
        self._emit(While(cond, body, int(max_iterations)))

    def break_(self) -> None:
        if self._loop_depth == 0 and self._light_loop_depth == 0:
            raise SyntaxError("break outside a loop")
        self._emit(Break())

    def continue_(self) -> None:
        if self._loop_depth == 0 and self._light_loop_depth == 0:
            raise SyntaxError("continue outside a loop")
        self._emit(Continue())

    @contextmanager
    def illuminance(self) -> Iterator[None]:
        if self.kind != "surface":
            raise SyntaxError("only surface programs have a light loop")
        self._blocks.append([])
        self._light_loop_depth += 1
        try:
            yield
        finally:
            self._light_loop_depth -= 1
            body = tuple(self._blocks.pop())
        self._emit(Illuminance(body))

    # ------------------------------------------------------------- result
    def build(self) -> Program:
        if len(self._blocks) != 1:
            raise SyntaxError("unclosed block")
        return Program(self.name, self.kind, tuple(self._blocks[0]), dict(self._outputs),
                       dict(self._params), self.source, tuple(self.notes))

    def _emit(self, stmt: ir.Stmt) -> None:
        self._blocks[-1].append(stmt)


# Short names for building maths in node implementations.
def dot(a, b): return call("dot", a, b)
def cross(a, b): return call("cross", a, b)
def normalize(v): return call("normalize", v)
def length(v): return call("length", v)
def mix(a, b, t): return call("mix", a, b, t)
def clamp(x, lo, hi): return call("clamp", x, lo, hi)
def saturate(x): return call("saturate", x)
def vmax(a, b): return call("max", a, b)
def vmin(a, b): return call("min", a, b)
def sqrt(x): return call("sqrt", x)
def select(c, a, b): return call("select", c, a, b)
def smoothstep(e0, e1, x): return call("smoothstep", e0, e1, x)
def color(r, g=None, b=None):
    return call("to_color", r) if g is None else call("make_color", r, g, b)
def vector(x, y, z): return call("make_vector", x, y, z)
def point(x, y, z): return call("make_point", x, y, z)
def float2(x, y): return call("make_float2", x, y)
def float4(x, y, z, w): return call("make_float4", x, y, z, w)


def const(value: Any, type: IRType) -> Expr:
    return ir.Const(value, type)


__all__ = ["ProgramBuilder", "dot", "cross", "normalize", "length", "mix", "clamp",
           "saturate", "vmax", "vmin", "sqrt", "select", "smoothstep", "color", "vector",
           "point", "float2", "float4", "const", "call", "as_expr"]
