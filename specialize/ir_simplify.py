"""Simplification of dynamic programs once cache compression has inlined
the constant channels (paper section 3.4: "these optimizations inline
significant new static data in the dynamic shaders, which helps the compiler
reduce runtime shader complexity through constant folding").

* **Constant folding** - a pure built-in whose operands are all literals is
  evaluated now, with the same numpy semantics the interpreter uses.
* **Identities** - ``x * 0 = 0``, ``x * 1 = x``, ``x + 0 = x``, ``x - 0 = x``,
  ``x / 1 = x``, ``select`` and ``If`` on a literal condition.  ``x * 0 = 0``
  assumes ``x`` is finite, the usual shader-compiler assumption; it is what
  removes a whole clearcoat lobe when clearcoat is statically zero.
* **Constant propagation** - a variable use whose every reaching definition
  (from the dependence graph) assigns the same literal becomes that literal.
* **Dead code** - assignments to variables nothing reads, and control flow
  left empty, are dropped, repeatedly, until nothing changes.
"""
from __future__ import annotations

import numpy as np

from . import ir
from .builtins import BUILTINS
from .ir import (Assign, Break, CacheRead, Call, Const, Continue, Expr, For, If, Illuminance,
                 Program, SetOutput, VarRef, While)


def simplify(program: Program) -> Program:
    """Fold, propagate constants and prune until nothing changes."""
    def rebuilt(body):
        return Program(program.name, program.kind, body, dict(program.outputs),
                       dict(program.params), program.source, program.notes)

    body, size = program.body, _count(program.body)
    while True:
        body = _prune(_fold_block(_propagate_constants(rebuilt(body))))
        new_size = _count(body)
        if new_size == size:
            break
        size = new_size
    return rebuilt(body)


def _propagate_constants(program: Program) -> tuple:
    """Replace each variable use whose every reaching definition assigns the
    same literal by that literal (reaching definitions from the dependence
    graph, so branches and loops are respected)."""
    from .dependence_graph import DependenceGraph

    graph = DependenceGraph(program)
    literal_of: dict[int, Const] = {}
    for stmt in ir.walk_statements(program.body):
        if isinstance(stmt, Assign) and isinstance(stmt.value, Const):
            literal_of[stmt.id] = stmt.value
    replace: dict[int, Const] = {}
    for use, defs in graph.defs_at_use.items():
        values = [literal_of.get(d) for d in defs]
        if values and all(v is not None for v in values):
            first = values[0]
            if all(v.type == first.type and np.array_equal(v.value, first.value) for v in values):
                replace[use] = first
    if not replace:
        return program.body
    memo: dict[int, Expr] = {}

    def sub(expr: Expr) -> Expr:
        if expr.id in memo:
            return memo[expr.id]
        out = expr
        if isinstance(expr, VarRef) and expr.id in replace:
            out = replace[expr.id]
        elif isinstance(expr, Call):
            args = tuple(sub(a) for a in expr.args)
            if any(a is not b for a, b in zip(args, expr.args)):
                out = Call(expr.op, args, expr.type)
        memo[expr.id] = out
        return out

    return ir.map_expressions(program.body, sub)


def _count(block) -> int:
    return sum(1 for _ in ir.walk_statements(block)) + sum(
        1 for s in ir.walk_statements(block) for r in ir.statement_expressions(s)
        for _ in ir.walk_expression(r))


# ----------------------------------------------------------------- folding

def _is_zero(e: Expr) -> bool:
    return isinstance(e, Const) and e.type.kind != "string" and bool(np.all(e.value == 0))


def _is_one(e: Expr) -> bool:
    return isinstance(e, Const) and e.type.kind == "float" and bool(np.all(e.value == 1))


def _literal(value, t: ir.IRType) -> Const:
    value = np.asarray(value)
    if t.width > 1 and value.ndim == 0:
        value = np.repeat(value, t.width)
    return Const(value.tolist() if value.ndim else value.item(), t)


def fold_expr(expr: Expr, memo: dict[int, Expr] | None = None) -> Expr:
    memo = {} if memo is None else memo
    if expr.id in memo:
        return memo[expr.id]
    out = expr
    if isinstance(expr, Call):
        args = tuple(fold_expr(a, memo) for a in expr.args)
        builtin = BUILTINS[expr.op]
        t = expr.type
        if not builtin.context and builtin.evaluate is not None and \
                all(isinstance(a, Const) for a in args):
            values = [a.value for a in args]
            # IEEE results, quietly: a guarded 0/0 folds to NaN that a select
            # discards, as at run time.
            with np.errstate(all="ignore"):
                out = _literal(builtin.evaluate(values, [a.type for a in args]), t)
        elif expr.op == "mul" and any(_is_zero(a) for a in args) and t.kind == "float":
            out = _literal(np.zeros(t.width if t.width > 1 else ()), t)
        elif expr.op == "mul" and _is_one(args[1]) and args[0].type == t:
            out = args[0]
        elif expr.op == "mul" and _is_one(args[0]) and args[1].type == t:
            out = args[1]
        elif expr.op in ("add", "sub") and _is_zero(args[1]) and args[0].type == t:
            out = args[0]
        elif expr.op == "add" and _is_zero(args[0]) and args[1].type == t:
            out = args[1]
        elif expr.op == "div" and _is_one(args[1]) and args[0].type == t:
            out = args[0]
        elif expr.op == "mix" and (_is_zero(args[2]) or _is_one(args[2])):
            # mix(a, b, 0) is a, mix(a, b, 1) is b: a MaterialX graph mixes a
            # lobe in by its weight, and a weight of 0 or 1 drops a whole lobe.
            chosen = args[0] if _is_zero(args[2]) else args[1]
            out = chosen if chosen.type == t else Call(expr.op, args, t)
        elif expr.op == "select" and isinstance(args[0], Const) and np.ndim(args[0].value) == 0:
            chosen = args[1] if bool(args[0].value) else args[2]
            out = chosen if chosen.type == t else Call(expr.op, args, t)
        elif any(a is not b for a, b in zip(args, expr.args)):
            out = Call(expr.op, args, t)
    memo[expr.id] = out
    return out


def _fold_block(block, memo: dict[int, Expr] | None = None) -> tuple:
    """Fold every statement; ``memo`` is shared across the whole program so a
    sub-expression used by several statements stays one node."""
    memo = {} if memo is None else memo
    out: list = []
    for stmt in block:
        if isinstance(stmt, Assign):
            out.append(Assign(stmt.var, fold_expr(stmt.value, memo)))
        elif isinstance(stmt, SetOutput):
            out.append(SetOutput(stmt.name, fold_expr(stmt.value, memo)))
        elif isinstance(stmt, If):
            cond = fold_expr(stmt.cond, memo)
            if isinstance(cond, Const) and np.ndim(cond.value) == 0:
                out.extend(_fold_block(stmt.then if bool(cond.value) else stmt.orelse, memo))
            else:
                out.append(If(cond, _fold_block(stmt.then, memo), _fold_block(stmt.orelse, memo)))
        elif isinstance(stmt, For):
            out.append(For(stmt.var, stmt.start, stmt.stop, _fold_block(stmt.body, memo)))
        elif isinstance(stmt, While):
            out.append(While(fold_expr(stmt.cond, memo), _fold_block(stmt.body, memo),
                             stmt.max_iterations))
        elif isinstance(stmt, Illuminance):
            out.append(Illuminance(_fold_block(stmt.body, memo)))
        else:
            out.append(stmt)
    return tuple(out)


# ------------------------------------------------------------- dead code

def _read_vars(block) -> set[int]:
    read = set()
    for stmt in ir.walk_statements(block):
        for root in ir.statement_expressions(stmt):
            for node in ir.walk_expression(root):
                if isinstance(node, VarRef):
                    read.add(node.var.id)
    return read


def _has_effect(block) -> bool:
    return any(isinstance(s, (SetOutput, Break, Continue)) for s in ir.walk_statements(block))


def _prune(block) -> tuple:
    read = _read_vars(block)

    def walk(stmts) -> tuple:
        out: list = []
        for stmt in stmts:
            if isinstance(stmt, Assign):
                if stmt.var.id in read:
                    out.append(stmt)
            elif isinstance(stmt, If):
                then, orelse = walk(stmt.then), walk(stmt.orelse)
                if then or orelse:
                    out.append(If(stmt.cond, then, orelse))
            elif isinstance(stmt, For):
                body = walk(stmt.body)
                if body:
                    out.append(For(stmt.var, stmt.start, stmt.stop, body))
            elif isinstance(stmt, While):
                body = walk(stmt.body)
                if body:
                    out.append(While(stmt.cond, body, stmt.max_iterations))
            elif isinstance(stmt, Illuminance):
                body = walk(stmt.body)
                if body:
                    out.append(Illuminance(body))
            else:
                out.append(stmt)
        return tuple(out)

    return walk(block)


def bind_parameters(program: Program, keep: set[str]) -> Program:
    """Partial evaluation: every parameter not in ``keep`` takes its bound
    (default) value as a literal, so what it makes constant folds away before
    the split - a material whose clearcoat is 0 and not editable has no
    clearcoat lobe at all."""
    bound: dict[int, Expr] = {}

    def substitute(expr: Expr, memo: dict) -> Expr:
        if expr.id in memo:
            return memo[expr.id]
        out = expr
        if isinstance(expr, ir.Param) and expr.name not in keep:
            out = bound.setdefault(expr.id, Const(expr.default, expr.type))
        elif isinstance(expr, Call):
            args = tuple(substitute(a, memo) for a in expr.args)
            if any(a is not b for a, b in zip(args, expr.args)):
                out = Call(expr.op, args, expr.type)
        elif isinstance(expr, ir.PrimvarRead):
            fallback = substitute(expr.fallback, memo)
            if fallback is not expr.fallback:
                out = ir.PrimvarRead(expr.name, expr.type, fallback)
        memo[expr.id] = out
        return out

    memo: dict = {}  # one for the program: shared sub-expressions stay shared

    params = {n: p for n, p in program.params.items() if n in keep}
    body = ir.map_expressions(program.body, lambda e: substitute(e, memo))
    return Program(program.name, program.kind, body, dict(program.outputs), params,
                   program.source, program.notes)


def cache_reads(program: Program) -> set[str]:
    """Channels a (simplified) dynamic program still reads."""
    return {n.name for n in program.walk_expressions() if isinstance(n, CacheRead)}
