"""Unrolling loops whose iterations cache values, and cloning IR.

Paper section 3.2.1: cached values sit at compile-time offsets, so a value
computed inside a loop needs one channel per iteration - the loop must have a
static bound and be unrolled.  `For` loops have compile-time bounds; `While`
loops have their static ``max_iterations`` bound.  ``break`` and ``continue``
survive unrolling as flags: after a statement that may raise one, the rest of
the iteration runs only while neither is set.

Every unrolled iteration is a fresh copy of the body's statements and
expressions (new node ids), so each iteration's values are distinct nodes
for the dependence analysis and distinct channels in the layout.
"""
from __future__ import annotations

from . import ir
from .diagnostics import LightspeedError
from .ir import (BOOL, INT, Assign, Break, CacheRead, Call, Const, Continue, Expr, For, Global,
                 If, Illuminance, LightValue, Param, PrimvarRead, Program, SetOutput, VarRef,
                 Variable, While)

UNROLL_LIMIT = 64


class SpecializationError(LightspeedError):
    """A program cannot be split as asked (e.g. an unbounded loop caches values)."""


def clone_expr(expr: Expr, rename: dict[int, Variable] | None = None,
               memo: dict[int, Expr] | None = None) -> Expr:
    """A copy of an expression DAG with fresh node ids; variables in
    ``rename`` are read from their replacement."""
    rename = rename or {}
    memo = {} if memo is None else memo
    if expr.id in memo:
        return memo[expr.id]
    if isinstance(expr, VarRef):
        out: Expr = VarRef(rename.get(expr.var.id, expr.var))
    elif isinstance(expr, Call):
        out = Call(expr.op, tuple(clone_expr(a, rename, memo) for a in expr.args), expr.type)
    elif isinstance(expr, PrimvarRead):
        out = PrimvarRead(expr.name, expr.type, clone_expr(expr.fallback, rename, memo))
    elif isinstance(expr, Const):
        out = Const(expr.value, expr.type)
    elif isinstance(expr, Global):
        out = Global(expr.name, expr.type)
    elif isinstance(expr, LightValue):
        out = LightValue(expr.name, expr.type)
    elif isinstance(expr, CacheRead):
        out = CacheRead(expr.name, expr.type)
    elif isinstance(expr, Param):
        out = expr  # parameters are program-wide: the same node everywhere
    else:
        raise TypeError(f"cannot clone {expr!r}")
    memo[expr.id] = out
    return out


def clone_block(block, rename: dict[int, Variable] | None = None) -> tuple:
    """Fresh copies of statements (and their expressions)."""
    out = []
    for stmt in block:
        memo: dict[int, Expr] = {}
        if isinstance(stmt, Assign):
            out.append(Assign(stmt.var, clone_expr(stmt.value, rename, memo)))
        elif isinstance(stmt, SetOutput):
            out.append(SetOutput(stmt.name, clone_expr(stmt.value, rename, memo)))
        elif isinstance(stmt, If):
            out.append(If(clone_expr(stmt.cond, rename, memo), clone_block(stmt.then, rename),
                          clone_block(stmt.orelse, rename)))
        elif isinstance(stmt, For):
            out.append(For(stmt.var, stmt.start, stmt.stop, clone_block(stmt.body, rename)))
        elif isinstance(stmt, While):
            out.append(While(clone_expr(stmt.cond, rename, memo), clone_block(stmt.body, rename),
                             stmt.max_iterations))
        elif isinstance(stmt, Illuminance):
            out.append(Illuminance(clone_block(stmt.body, rename)))
        elif isinstance(stmt, Break):
            out.append(Break())
        elif isinstance(stmt, Continue):
            out.append(Continue())
        else:
            raise TypeError(f"cannot clone {stmt!r}")
    return tuple(out)


def _raises_control(block) -> bool:
    """Does the block execute a break/continue of the loop it belongs to?"""
    for stmt in block:
        if isinstance(stmt, (Break, Continue)):
            return True
        if isinstance(stmt, If) and (_raises_control(stmt.then) or _raises_control(stmt.orelse)):
            return True
    return False


def _guarded(block, broken: Variable, continued: Variable) -> tuple:
    """Replace this loop level's break/continue by flag assignments and run
    what follows them only while no flag is set."""
    out: list = []
    for i, stmt in enumerate(block):
        if isinstance(stmt, Break):
            out.append(Assign(broken, Const(True, BOOL)))
            return tuple(out)  # the rest of the block never runs
        if isinstance(stmt, Continue):
            out.append(Assign(continued, Const(True, BOOL)))
            return tuple(out)
        if isinstance(stmt, If) and (_raises_control(stmt.then) or _raises_control(stmt.orelse)):
            out.append(If(stmt.cond, _guarded(stmt.then, broken, continued),
                          _guarded(stmt.orelse, broken, continued)))
            rest = _guarded(block[i + 1:], broken, continued)
            if rest:
                running = ir.call("not", ir.call("or", VarRef(broken), VarRef(continued)))
                out.append(If(running, rest))
            return tuple(out)
        out.append(stmt)
    return tuple(out)


def unroll(stmt: For | While) -> tuple:
    """The statements of an unrolled loop."""
    trips = (stmt.stop - stmt.start) if isinstance(stmt, For) else stmt.max_iterations
    if trips > UNROLL_LIMIT:
        raise SpecializationError(
            f"a loop that caches values must be unrolled, and this one runs up to {trips} "
            f"iterations (the limit is {UNROLL_LIMIT}); give it a smaller static bound")
    broken = Variable("loop_broken", BOOL)
    continued = Variable("loop_continued", BOOL)
    out: list = [Assign(broken, Const(False, BOOL))]
    for k in range(max(trips, 0)):
        body = clone_block(stmt.body)
        iteration: list = [Assign(continued, Const(False, BOOL))]
        if isinstance(stmt, For):
            iteration.append(Assign(stmt.var, Const(stmt.start + k, INT)))
            iteration.extend(_guarded(body, broken, continued))
        else:
            cond = clone_expr(stmt.cond)
            iteration.append(If(cond, _guarded(body, broken, continued),
                                (Assign(broken, Const(True, BOOL)),)))
        out.append(If(ir.call("not", VarRef(broken)), tuple(iteration)))
    return tuple(out)


def unroll_loops(program: Program, loop_ids: set[int]) -> Program:
    """A copy of ``program`` with the loops whose statement ids are in
    ``loop_ids`` unrolled (nested loops are unrolled where listed)."""

    def rewrite(block) -> tuple:
        out: list = []
        for stmt in block:
            if isinstance(stmt, (For, While)) and stmt.id in loop_ids:
                out.extend(rewrite(unroll(stmt)))
            elif isinstance(stmt, If):
                stmt = If(stmt.cond, rewrite(stmt.then), rewrite(stmt.orelse))
                out.append(stmt)
            elif isinstance(stmt, For):
                out.append(For(stmt.var, stmt.start, stmt.stop, rewrite(stmt.body)))
            elif isinstance(stmt, While):
                out.append(While(stmt.cond, rewrite(stmt.body), stmt.max_iterations))
            elif isinstance(stmt, Illuminance):
                out.append(Illuminance(rewrite(stmt.body)))
            else:
                out.append(stmt)
        return tuple(out)

    return Program(program.name, program.kind, rewrite(program.body), dict(program.outputs),
                   dict(program.params), program.source, program.notes)
