"""The dependence graph of a shading program (paper section 3.1.1).

The IR is an expression DAG inside structured statements.  The AST alone only
says what an expression computes from its operands; to decide what is static
we also need every *global* dependence: each use of a variable depends on its
last prior assignment, and "last prior" is blurred by control flow.  This
module adds those edges, following the paper's rules:

* **variables** - a `VarRef` depends on the assignments that can reach it;
* **conditionals** - after an `If`, a variable assigned in either branch is
  defined by a virtual *join* node that depends on both branches' definitions
  and on the condition;
* **loops** - a variable assigned in a loop body is defined at the loop head by
  a join over its value before the loop, at the end of the body and at every
  `continue` (loop-carried dependences), and after the loop by a join over the
  head, the end of the body and every `break`; both joins depend on the loop's
  control: the bounds or condition, and the conditions that guard a `break`
  or `continue`;
* **the light loop** - `Illuminance` is a loop whose trip count and bounds are
  the lights themselves, so its joins depend on the `<dynamic>` node, and the
  `LightValue`s (`L`, `Cl`, ...) are dynamic inputs;
* **user functions** were inlined by the front-end; **built-ins** contribute
  their known internal dependences (every operand, for all of ours);
* **outputs** (`SetOutput`) are treated like variables, and the `<output>`
  node depends on the final definition of each requested output.

Node ids are the IR node ids for expressions and statements; joins, the
loop-control nodes and `<dynamic>` / `<output>` get negative ids.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Iterable

from . import ir
from .ir import (Assign, Break, Continue, Expr, For, If, Illuminance, LightValue, Param,
                 Program, SetOutput, Stmt, Variable, VarRef, While)

DYNAMIC = -1
OUTPUT = -2


@dataclass
class GraphNode:
    """One node: ``kind`` is "expr", "assign", "output" (a SetOutput), "join",
    "loopvar" (a For's index), "dynamic" or "outputs"."""

    id: int
    kind: str
    ir_node: object = None
    label: str = ""


@dataclass
class _LoopContext:
    break_defs: list[dict] = field(default_factory=list)
    continue_defs: list[dict] = field(default_factory=list)
    guards: set[int] = field(default_factory=set)  # conditions guarding break/continue


class DependenceGraph:
    """Nodes and "depends on" edges of one program; see the module docstring."""

    def __init__(self, program: Program, outputs: Iterable[str] | None = None,
                 dynamic_params: Iterable[str] = ()):
        self.program = program
        self.nodes: dict[int, GraphNode] = {}
        self.deps: dict[int, set[int]] = {}
        self.dynamic_params = set(dynamic_params)
        self._virtual = itertools.count(-3, -1)
        self.var_of_def: dict[int, object] = {}  # definition node -> Variable / output name
        self.defs_at_use: dict[int, frozenset[int]] = {}  # VarRef id -> reaching definitions
        self.statement_of_expr: dict[int, int] = {}  # root expression id -> statement id
        # Control statement id -> the join nodes that are the definitions
        # right after it (what a variable holds once the If or loop is done).
        self.joins_after: dict[int, list[int]] = {}
        # Every variable by id: a join defines the variable itself, so the
        # splitter can give a cached join a channel and a CacheRead.
        self._variables: dict[int, Variable] = {}
        for stmt in ir.walk_statements(program.body):
            if isinstance(stmt, (Assign, For)):
                self._variables[stmt.var.id] = stmt.var
        self._add(DYNAMIC, "dynamic", label="<dynamic>")
        self._add(OUTPUT, "outputs", label="<output>")
        final = self._block(program.body, {}, None, ())
        wanted = list(program.outputs) if outputs is None else list(outputs)
        for name in wanted:
            for d in final.get(("output", name), ()):
                self._edge(OUTPUT, d)
        self.final_defs = final

    # ------------------------------------------------------------ building
    def _add(self, node_id: int, kind: str, ir_node=None, label: str = "") -> int:
        if node_id not in self.nodes:
            self.nodes[node_id] = GraphNode(node_id, kind, ir_node, label)
            self.deps[node_id] = set()
        return node_id

    def _edge(self, node: int, depends_on: int) -> None:
        self.deps[node].add(depends_on)

    def _defined_by(self, key):
        """What a join of ``key`` defines: the Variable, or the output key."""
        return self._variables.get(key, key) if isinstance(key, int) else key

    def _virtual_node(self, kind: str, label: str) -> int:
        return self._add(next(self._virtual), kind, label=label)

    def _expr(self, expr: Expr, defs: dict) -> int:
        """Add an expression DAG; VarRefs are linked to their reaching defs."""
        for node in ir.walk_expression(expr):
            new = node.id not in self.nodes
            self._add(node.id, "expr", node, type(node).__name__)
            if new:
                for child in node.children():
                    self._edge(node.id, child.id)
                if isinstance(node, LightValue):
                    self._edge(node.id, DYNAMIC)
                if isinstance(node, Param) and node.name in self.dynamic_params:
                    self._edge(node.id, DYNAMIC)
            if isinstance(node, VarRef):
                reaching = frozenset(defs.get(node.var.id, ()))
                # A shared node reached from two program points keeps both.
                self.defs_at_use[node.id] = self.defs_at_use.get(node.id, frozenset()) | reaching
                for d in reaching:
                    self._edge(node.id, d)
        return expr.id

    def _block(self, block, defs: dict, loop: _LoopContext | None, guards: tuple) -> dict:
        for stmt in block:
            defs = self._stmt(stmt, defs, loop, guards)
        return defs

    def _stmt(self, stmt: Stmt, defs: dict, loop: _LoopContext | None, guards: tuple) -> dict:
        if isinstance(stmt, Assign):
            value = self._expr(stmt.value, defs)
            self._add(stmt.id, "assign", stmt, stmt.var.name)
            self._edge(stmt.id, value)
            self.statement_of_expr[stmt.value.id] = stmt.id
            self.var_of_def[stmt.id] = stmt.var
            return {**defs, stmt.var.id: frozenset({stmt.id})}
        if isinstance(stmt, SetOutput):
            value = self._expr(stmt.value, defs)
            self._add(stmt.id, "output", stmt, stmt.name)
            self._edge(stmt.id, value)
            self.statement_of_expr[stmt.value.id] = stmt.id
            key = ("output", stmt.name)
            self.var_of_def[stmt.id] = key
            return {**defs, key: frozenset({stmt.id})}
        if isinstance(stmt, If):
            cond = self._expr(stmt.cond, defs)
            self.statement_of_expr[stmt.cond.id] = stmt.id
            inner = guards + (cond,)
            then_defs = self._block(stmt.then, defs, loop, inner)
            else_defs = self._block(stmt.orelse, defs, loop, inner)
            after = self._join(defs, [then_defs, else_defs], {cond}, "if")
            self.joins_after[stmt.id] = [next(iter(after[k])) for k in after
                                         if after[k] != defs.get(k)]
            return after
        if isinstance(stmt, (For, While, Illuminance)):
            return self._loop(stmt, defs, guards)
        if isinstance(stmt, (Break, Continue)):
            if loop is not None:
                (loop.break_defs if isinstance(stmt, Break) else loop.continue_defs).append(defs)
                loop.guards.update(guards)
            return defs
        raise TypeError(f"unknown statement {stmt!r}")

    def _join(self, before: dict, branches: list[dict], control: set[int], label: str) -> dict:
        """Join definitions after control flow: every variable whose reaching
        definitions differ between the paths gets a join node."""
        keys = set(before)
        for b in branches:
            keys |= set(b)
        out = dict(before)
        for key in keys:
            reaching = set()
            for b in branches:
                reaching |= set(b.get(key, before.get(key, frozenset())))
            if all(b.get(key, before.get(key)) == before.get(key) for b in branches):
                continue
            join = self._virtual_node("join", f"{label} join of {_key_name(key)}")
            for d in reaching | set(before.get(key, ())):
                self._edge(join, d)
            for c in control:
                self._edge(join, c)
            self.var_of_def[join] = self._defined_by(key)
            out[key] = frozenset({join})
        return out

    def _loop(self, stmt, defs: dict, guards: tuple) -> dict:
        assigned = assigned_keys(stmt.body)
        control: set[int] = set()
        if isinstance(stmt, Illuminance):
            control.add(DYNAMIC)
        head = {}
        for key in assigned:
            join = self._virtual_node("join", f"loop head of {_key_name(key)}")
            for d in defs.get(key, ()):
                self._edge(join, d)
            self.var_of_def[join] = self._defined_by(key)
            head[key] = join
        inside = {**defs, **{k: frozenset({j}) for k, j in head.items()}}
        if isinstance(stmt, For):
            index = self._add(stmt.id, "loopvar", stmt, stmt.var.name)
            self.var_of_def[index] = stmt.var
            inside[stmt.var.id] = frozenset({index})
        if isinstance(stmt, While):
            cond = self._expr(stmt.cond, inside)
            self.statement_of_expr[stmt.cond.id] = stmt.id
            control.add(cond)
        context = _LoopContext()
        end = self._block(stmt.body, inside, context, ())
        control |= context.guards
        after = dict(defs)
        for key, join in head.items():
            sources = [end] + context.continue_defs
            for s in sources:
                for d in s.get(key, ()):
                    self._edge(join, d)
            for c in control:
                self._edge(join, c)
            exit_join = self._virtual_node("join", f"loop exit of {_key_name(key)}")
            self._edge(exit_join, join)
            for s in [end] + context.break_defs:
                for d in s.get(key, ()):
                    self._edge(exit_join, d)
            for c in control:
                self._edge(exit_join, c)
            self.var_of_def[exit_join] = self._defined_by(key)
            after[key] = frozenset({exit_join})
        self.joins_after[stmt.id] = [next(iter(after[k])) for k in head]
        if isinstance(stmt, For):
            # The index keeps its last value after the loop.
            after[stmt.var.id] = frozenset({stmt.id})
            self.joins_after[stmt.id].append(stmt.id)
        return after

    # ------------------------------------------------------------- queries
    def users(self) -> dict[int, set[int]]:
        reverse: dict[int, set[int]] = {n: set() for n in self.nodes}
        for node, deps in self.deps.items():
            for d in deps:
                reverse[d].add(node)
        return reverse

    def reachable_from(self, start: int, blocked: set[int] = frozenset()) -> set[int]:
        """Nodes that depend (transitively) on ``start``, not passing through
        ``blocked`` nodes."""
        users = self.users()
        seen, stack = {start}, [start]
        while stack:
            node = stack.pop()
            for u in users[node]:
                if u not in seen and u not in blocked:
                    seen.add(u)
                    stack.append(u)
        return seen

    def dependencies_of(self, start: int) -> set[int]:
        """Nodes ``start`` depends on, transitively (including itself)."""
        seen, stack = {start}, [start]
        while stack:
            node = stack.pop()
            for d in self.deps[node]:
                if d not in seen:
                    seen.add(d)
                    stack.append(d)
        return seen


def assigned_keys(block) -> set:
    """Variable ids and ("output", name) keys assigned anywhere in a block."""
    keys = set()
    for stmt in ir.walk_statements(block):
        if isinstance(stmt, Assign):
            keys.add(stmt.var.id)
        elif isinstance(stmt, SetOutput):
            keys.add(("output", stmt.name))
        elif isinstance(stmt, For):
            keys.add(stmt.var.id)
    return keys


def _key_name(key) -> str:
    return key[1] if isinstance(key, tuple) else f"v{key}"
