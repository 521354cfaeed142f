"""The specializing compiler: split a surface program into static and dynamic
halves (paper chapter 3; docs/architecture.md section 3.3).

Given a material's full IR program and the set of *dynamic* inputs - every
light value (``L``, ``Cl``, ...: the light loop) plus the material parameters
the user marks editable by glob over their USD attribute paths - the compiler

0. binds the parameters that are not editable to their values and folds
   what they make constant (`ir_simplify.py`): a material is specialized for
   its own inputs before it is split;
1. builds the dependence graph (`dependence_graph.py`) with a ``<dynamic>``
   node wired to the dynamic inputs and an ``<output>`` node on ``Ci``;
2. marks every node reachable from ``<dynamic>`` dynamic, every node that does
   not reach ``<output>`` dead; cache-required operations (texture lookups,
   surface derivatives - nothing the GPU can recompute from the cache) are
   forced static, with a warning naming the material and input when they
   depended on a dynamic value (section 3.1.3);
3. unrolls loops whose iterations cache values (`loop_unrolling.py`);
4. takes as *cached values* the static nodes with a dynamic user, lays them out
   as channels (`channel_layout.py`) and emits
   * the **static program**: the static statements, with dynamic conditionals
     flattened (each branch runs on the state before the conditional - its
     assignments go to renamed variables, the paper's save/restore - and its
     channels are made finite, so a branch guarding a division by zero never
     poisons the cache), light-loop bodies run once (their static values are
     loop invariant), and one output per channel;
   * the **dynamic program**: the dynamic statements with every cached value
     replaced by a `CacheRead` of its channel; it outputs ``Ci`` and, run with
     one light or none, gives that light's contribution or the
     light-independent term.

A program with a light loop always caches the surface globals the lights
read (``global:P``, ``global:N``, ...), so the dynamic program can run the
light shaders.
"""
from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass, field
from typing import Iterable

from . import ir
from .builtins import BUILTINS
from .channel_layout import ChannelLayout
from .dependence_graph import DYNAMIC, OUTPUT, DependenceGraph
from .diagnostics import Diagnostics, InputError
from .ir import (Assign, Break, CacheRead, Call, Const, Continue, Expr, For, Global, If,
                 Illuminance, LightValue, Param, PrimvarRead, Program, SetOutput, VarRef,
                 Variable, While)
from .ir_simplify import bind_parameters, simplify
from .loop_unrolling import clone_expr, unroll_loops

# Surface-side built-ins the GPU cannot recompute from the cache.
CACHE_REQUIRED = frozenset({"texture", "texture_valid", "surface_tangent"})
# What a light shader may read of the surface point (lights are not motion
# blurred, so no light reads ``time``; a surface that does caches it as a
# value of its own).
LIGHT_LOOP_GLOBALS = ("P", "N", "Ng", "I", "seed", "prim_id")
# A cached value recomputable from those globals in at most this many
# built-in calls is recomputed by the dynamic program instead of stored.
REMATERIALIZE_MAX_OPS = 12
DYNAMIC_OUTPUTS = ("Ci",)
# The compositing opacity: what visibility, IFB weights and shadows use.
VISIBILITY_OUTPUTS = ("Oi",)
VISIBILITY_REFUSAL = ("not editable: it decides visibility - which hits a pixel keeps, the "
                      "indirect framebuffer's transparency weights and the shadow geometry's "
                      "opacity - which the bake freezes (paper section 4.1); it stays baked, "
                      "and an edit of it makes the bake stale")


@dataclass
class SpecializationStats:
    """Counts in the spirit of the paper's Figs. 3-3 to 3-5: IR operations
    (calls) total / static / dynamic / dead, and the cache size;
    ``rematerialized`` counts the values the dynamic program recomputes from
    the light globals instead of reading from the cache, and
    ``recomputed_scalars`` the cache scalars that saves."""

    ops_total: int
    ops_static: int
    ops_dynamic: int
    ops_dead: int
    cached_channels: int
    cached_scalars: int
    editable_parameters: int
    forced_static: int
    unrolled_loops: int
    rematerialized: int = 0
    recomputed_scalars: int = 0
    # Control flow (outside the light loop's own iteration): as the front-end
    # lowered it, what is left once the material's fixed inputs are folded,
    # and what depends on a dynamic input (a dynamic conditional is
    # flattened in the static program and kept in the dynamic one).
    conditionals: int = 0
    conditionals_specialized: int = 0
    dynamic_conditionals: int = 0
    loops: int = 0
    loops_specialized: int = 0
    dynamic_loops: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class SpecializedProgram:
    """What the compiler returns for one material (docs/architecture.md section 3.3)."""

    name: str
    source: str
    static: Program
    dynamic: Program
    layout: ChannelLayout
    parameters: dict[str, tuple[str, ir.IRType]]  # USD attribute path -> (uniform, type)
    stats: SpecializationStats
    channel_labels: dict[str, str] = field(default_factory=dict)


def matching_parameters(program: Program, globs: Iterable[str]) -> set[str]:
    """Names of the program's parameters whose USD attribute path matches one
    of the glob patterns."""
    globs = list(globs)
    return {p.name for p in program.params.values()
            if p.path and any(fnmatch.fnmatchcase(p.path, g) for g in globs)}


def visibility_parameters(program: Program) -> set[str]:
    """Names of the parameters the program's opacity (``Oi``) depends on.

    The bake freezes visibility: which hits a sample keeps, the indirect
    framebuffer's transparency weights and the shadow geometry's opacity all
    come from opacity at bake time (paper section 4.1), and no shader the
    preview re-runs can change them.  Such a parameter cannot be editable -
    its value stays static, so editing it stales the bake instead."""
    graph = DependenceGraph(program, outputs=VISIBILITY_OUTPUTS)
    return {graph.nodes[n].ir_node.name for n in graph.dependencies_of(OUTPUT)
            if isinstance(graph.nodes[n].ir_node, Param)}


def editable_parameters(program: Program, globs: Iterable[str]) -> set[str]:
    """The parameters the globs make dynamic: those they match, less those
    that reach visibility (`visibility_parameters`)."""
    matched = matching_parameters(program, globs)
    return matched - visibility_parameters(program) if matched else matched


def check_editable_globs(programs: Iterable[Program], globs: Iterable[str],
                         diagnostics: Diagnostics) -> None:
    """What the editable globs do over a shot's surface programs: a glob
    matching nothing warns; a matched parameter that reaches visibility
    warns that it stays static (an edit re-bakes); a glob that matches only
    such parameters is an error - what it asks for cannot be previewed."""
    programs, globs = list(programs), list(globs)
    # One dependence graph per program, whatever the globs.
    frozen = [visibility_parameters(program) for program in programs] if globs else []
    for glob in globs:
        matched = [(program, name, name in visible)
                   for program, visible in zip(programs, frozen)
                   for name in matching_parameters(program, [glob])]
        if not matched:
            diagnostics.warn("edit-glob", glob, "matches no material parameter on the stage")
            continue
        refused = sorted({program.params[name].path for program, name, refuse in matched
                          if refuse})
        for path in refused:
            diagnostics.warn("not-editable", path, VISIBILITY_REFUSAL)
        if len(refused) == len({program.params[name].path for program, name, _ in matched}):
            raise InputError(f"--edit {glob!r} matches only inputs that cannot be editable: "
                             f"{', '.join(refused)}: {VISIBILITY_REFUSAL}", where=refused[0])


def prepare(program: Program, editable: Iterable[str] = ()) -> tuple[Program, set[str]]:
    """The program the split works on: parameters that are not editable are
    bound to their values and folded away (partial evaluation), and the names
    of the editable ones (never one that reaches visibility)."""
    dynamic_params = editable_parameters(program, editable)
    return simplify(bind_parameters(program, dynamic_params)), dynamic_params


def specialize(program: Program, editable: Iterable[str] = (), *,
               diagnostics: Diagnostics | None = None) -> SpecializedProgram:
    """Split ``program`` for the dynamic inputs: all lights plus the
    parameters whose paths match the ``editable`` globs."""
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    lowered_control_flow = control_flow(program)
    program, dynamic_params = prepare(program, editable)
    specialized_control_flow = control_flow(program)
    unrolled = 0
    while True:
        analysis = _Analysis(program, dynamic_params, diagnostics)
        loops = analysis.loops_with_cached_values()
        if not loops:
            break
        unrolled += len(loops)
        program = unroll_loops(program, loops)
    analysis.warn_forced(diagnostics)
    split = _Splitter(program, analysis, dynamic_params, unrolled).split()
    dynamic_ifs, dynamic_loops = analysis.dynamic_control_flow()
    split.stats.conditionals, split.stats.loops = lowered_control_flow
    split.stats.conditionals_specialized, split.stats.loops_specialized = \
        specialized_control_flow
    # An unrolled loop is no longer a loop of the program: count it dynamic
    # when its copies are.
    split.stats.dynamic_conditionals = dynamic_ifs
    split.stats.dynamic_loops = dynamic_loops
    return split


def control_flow(program: Program) -> tuple[int, int]:
    """(conditionals, loops) of a program: its If statements and its For /
    While loops (light loops are not counted: every surface has one)."""
    ifs = sum(1 for s in program.walk_statements() if isinstance(s, If))
    loops = sum(1 for s in program.walk_statements() if isinstance(s, (For, While)))
    return ifs, loops


class _Analysis:
    """Static/dynamic, live/dead and cached classification of one program."""

    def __init__(self, program: Program, dynamic_params: set[str], diagnostics: Diagnostics):
        self.program = program
        self.graph = DependenceGraph(program, outputs=DYNAMIC_OUTPUTS,
                                     dynamic_params=dynamic_params)
        g = self.graph
        dynamic = g.reachable_from(DYNAMIC)
        # Cache-required operations stay static even when an input is dynamic.
        self.forced = {n for n in dynamic if _is_cache_required(g.nodes[n].ir_node)}
        self.forced_inputs = {n: self._dynamic_inputs_of(n, dynamic) for n in self.forced}
        self.dynamic = g.reachable_from(DYNAMIC, blocked=self.forced) - self.forced
        self.live = g.dependencies_of(OUTPUT)
        users = g.users()
        self.cached: set[int] = set()
        for node in self.live - self.dynamic:
            if node in (DYNAMIC, OUTPUT) or isinstance(g.nodes[node].ir_node, Const):
                continue  # literals are copied into dynamic code, never cached
            if any(u in self.dynamic and u in self.live for u in users[node]):
                self.cached.add(node)
        self.has_light_loop = program.has_light_loop()
        # Cached values the dynamic program can recompute from the cached
        # light globals more cheaply than it can read them (section 3.4's
        # cache size, traded for a few ALU ops); the rest get channels.
        self.rematerialized = self._rematerializable() if self.has_light_loop else set()
        self.stored = self.cached - self.rematerialized

    def _rematerializable(self) -> set[int]:
        """Cached values that are a few pure built-ins of the light-loop
        globals (cached anyway) and constants, through variables set once by
        such expressions - e.g. the view vector and the face-forward normal.
        The dynamic program inlines them (`_Splitter._recompute`)."""
        memo: dict[int, int | None] = {}
        return {node for node in self.cached
                if isinstance(self.graph.nodes[node].ir_node, (Call, VarRef))
                and self._recompute_cost(self.graph.nodes[node].ir_node, memo) is not None}

    def _recompute_cost(self, expr: Expr, memo: dict[int, int | None]) -> int | None:
        """Built-in calls needed to recompute ``expr`` from the light globals,
        or None when it cannot be (or costs more than the limit)."""
        if expr.id in memo:
            return memo[expr.id]
        memo[expr.id] = None  # guards cycles through loop-carried variables
        cost: int | None = 0
        for node in ir.walk_expression(expr):
            if isinstance(node, Global):
                if node.name not in LIGHT_LOOP_GLOBALS:
                    cost = None
            elif isinstance(node, VarRef):
                assign = self._single_assignment(node)
                inner = self._recompute_cost(assign.value, memo) if assign is not None else None
                cost = None if inner is None or cost is None else cost + inner
            elif isinstance(node, Call):
                if BUILTINS[node.op].context or _is_cache_required(node):
                    cost = None
                elif cost is not None:
                    cost += 1
            elif not isinstance(node, Const):
                cost = None
            if cost is None or cost > REMATERIALIZE_MAX_OPS:
                return None
        memo[expr.id] = cost
        return cost

    def _single_assignment(self, ref: VarRef) -> Assign | None:
        """The one assignment reaching a variable use, if exactly one does."""
        defs = self.graph.defs_at_use.get(ref.id, frozenset())
        if len(defs) != 1:
            return None
        stmt = self.graph.nodes[next(iter(defs))].ir_node
        return stmt if isinstance(stmt, Assign) else None

    def _dynamic_inputs_of(self, node: int, dynamic: set[int]) -> list[str]:
        g = self.graph
        names = []
        for d in g.dependencies_of(node):
            n = g.nodes[d].ir_node
            if isinstance(n, Param) and d in dynamic:
                names.append(n.path or n.name)
        return sorted(set(names)) or ["the lights"]

    def warn_forced(self, diagnostics: Diagnostics) -> None:
        for node, inputs in self.forced_inputs.items():
            ir_node = self.graph.nodes[node].ir_node
            op = ir_node.op if isinstance(ir_node, Call) else f"primvar {ir_node.name!r}"
            diagnostics.warn("cache-required", self.program.source or self.program.name,
                             f"{op} depends on {', '.join(inputs)} but has no GPU "
                             "implementation; it is computed at bake time and editing "
                             "those inputs re-bakes")

    def dynamic_control_flow(self) -> tuple[int, int]:
        """(conditionals, loops) whose control depends on a dynamic input:
        an If on a dynamic condition, a While on a dynamic condition or a For
        whose body computes dynamic values."""
        ifs = loops = 0
        for stmt in self.program.walk_statements():
            if isinstance(stmt, If) and stmt.cond.id in self.dynamic:
                ifs += 1
            elif isinstance(stmt, While) and stmt.cond.id in self.dynamic:
                loops += 1
            elif isinstance(stmt, For) and any(
                    inner.id in self.dynamic for inner in ir.walk_statements(stmt.body)):
                loops += 1
        return ifs, loops

    def loops_with_cached_values(self) -> set[int]:
        """For/While loops (not light loops) with a cached value inside."""
        found = set()

        def visit(block, enclosing: list[int]):
            for stmt in block:
                inner = enclosing
                if isinstance(stmt, (For, While)):
                    inner = enclosing + [stmt.id]
                if self._caches_here(stmt) and enclosing:
                    found.add(enclosing[-1])
                for sub in stmt.blocks():
                    visit(sub, inner)

        visit(self.program.body, [])
        return found

    def _caches_here(self, stmt) -> bool:
        """Does this statement itself (not its sub-blocks) produce a cached value?"""
        if stmt.id in self.cached:
            return True
        for root in ir.statement_expressions(stmt):
            if any(n.id in self.cached for n in ir.walk_expression(root)):
                return True
        return False


def _is_cache_required(node) -> bool:
    """Operations the dynamic program cannot redo from the cache: geometry
    lookups (primvars, surface derivatives), textures, and built-ins marked so."""
    if isinstance(node, Call):
        builtin = BUILTINS[node.op]
        return node.op in CACHE_REQUIRED or builtin.cache_required
    return isinstance(node, PrimvarRead)


class _Splitter:
    def __init__(self, program: Program, analysis: _Analysis, dynamic_params: set[str],
                 unrolled: int):
        self.program = program
        self.a = analysis
        self.g = analysis.graph
        self.dynamic_params = dynamic_params
        self.unrolled = unrolled
        self.channels: dict[int, str] = {}  # cached node id -> channel name
        self._value_channels: dict[tuple, str] = {}
        self._defined: set[int] = set()  # variables the static program has assigned
        self.channel_types: dict[str, ir.IRType] = {}
        self.labels: dict[str, str] = {}
        self.static_statements: list = []
        self._static_needed = self._static_needed_nodes()

    # ----------------------------------------------------------- channels
    def _channel(self, node_id: int, t: ir.IRType, label: str) -> str:
        name = self.channels.get(node_id)
        node = self.g.nodes[node_id].ir_node
        value_key = None
        if isinstance(node, VarRef):
            # Two uses of a variable reached by the same definitions are one value.
            value_key = (node.var.id, self.g.defs_at_use.get(node.id, frozenset()))
            name = name or self._value_channels.get(value_key)
            if name is not None:
                self.channels[node_id] = name
        if name is None:
            safe = re.sub(r"[^0-9A-Za-z_]", "_", label)[:40] or "value"
            name = f"c{len(self.channel_types)}_{safe}"
            self.channels[node_id] = name
            self.channel_types[name] = t
            self.labels[name] = label
            if value_key is not None:
                self._value_channels[value_key] = name
        return name

    def _static_needed_nodes(self) -> set[int]:
        """Static nodes the cached values (and the light-loop globals) need."""
        needed: set[int] = set()
        for node in self.a.stored:
            needed |= self.g.dependencies_of(node)
        return needed - self.a.dynamic

    # ------------------------------------------------------------- driver
    def split(self) -> SpecializedProgram:
        static_body = self._static_block(self.program.body, {}, flattened=False)
        global_outputs = []
        if self.a.has_light_loop:
            # The light shaders read the surface point: cache its globals.
            for name in LIGHT_LOOP_GLOBALS:
                t = ir.SURFACE_GLOBALS[name]
                channel = f"global:{name}"
                self.channel_types[channel] = t
                self.labels[channel] = name
                global_outputs.append(SetOutput(channel, Global(name, t)))
        static_body = tuple(global_outputs) + static_body
        static_outputs = {name: t for name, t in self.channel_types.items()}
        static = Program(f"{self.program.name}:static", "static", static_body, static_outputs,
                         dict(self.program.params), self.program.source)
        dynamic_body = self._dynamic_block(self.program.body)
        # Editable parameters the dynamic code reads (one feeding only dead
        # code is no uniform at all).
        read = {n.name for s in ir.walk_statements(dynamic_body)
                for root in ir.statement_expressions(s) for n in ir.walk_expression(root)
                if isinstance(n, Param)}
        dynamic_params = {n: p for n, p in self.program.params.items()
                          if n in self.dynamic_params and n in read}
        dynamic = Program(f"{self.program.name}:dynamic", "dynamic", dynamic_body,
                          {k: self.program.outputs[k] for k in DYNAMIC_OUTPUTS
                           if k in self.program.outputs},
                          dynamic_params, self.program.source)
        # Channels in first-use order, the globals first.
        order = [c for c in self.channel_types if c.startswith("global:")] + \
                [c for c in self.channel_types if not c.startswith("global:")]
        layout = ChannelLayout.build([(c, self.channel_types[c]) for c in order])
        parameters = {p.path or p.name: (p.name, p.type) for p in dynamic_params.values()}
        return SpecializedProgram(self.program.name, self.program.source, static, dynamic,
                                  layout, parameters, self._stats(layout), dict(self.labels))

    def _stats(self, layout: ChannelLayout) -> SpecializationStats:
        calls = [n for n in self.g.nodes.values() if isinstance(n.ir_node, Call)]
        live = [n for n in calls if n.id in self.a.live]
        dyn = [n for n in live if n.id in self.a.dynamic]
        return SpecializationStats(
            ops_total=len(calls), ops_static=len(live) - len(dyn), ops_dynamic=len(dyn),
            ops_dead=len(calls) - len(live), cached_channels=len(layout.channels),
            cached_scalars=layout.float_slots + layout.int_slots,
            editable_parameters=len(self.dynamic_params), forced_static=len(self.a.forced),
            unrolled_loops=self.unrolled, rematerialized=len(self.a.rematerialized),
            recomputed_scalars=self._recomputed_scalars())

    def _recomputed_scalars(self) -> int:
        """Scalars the recomputed values would have taken as channels (uses of
        one variable reached by the same definitions share one channel)."""
        widths: dict = {}
        for node_id in self.a.rematerialized:
            node = self.g.nodes[node_id].ir_node
            key = (node.var.id, self.g.defs_at_use.get(node.id, frozenset())) \
                if isinstance(node, VarRef) else node_id
            widths[key] = node.type.width
        return sum(widths.values())

    # ------------------------------------------------------ static program
    def _static_block(self, block, rename: dict[int, Variable], flattened: bool) -> tuple:
        out: list = []
        for stmt in block:
            out.extend(self._static_stmt(stmt, rename, flattened))
        return tuple(out)

    def _cache_outputs(self, roots, rename, flattened) -> list:
        """SetOutputs for cached nodes inside these expressions, evaluated
        just before the statement that contains them."""
        out = []
        memo: dict[int, Expr] = {}
        for root in roots:
            for node in ir.walk_expression(root):
                if node.id in self.a.stored and node.id not in self.channels:
                    name = self._channel(node.id, node.type, _label(node))
                    value = clone_expr(node, rename, memo)
                    if flattened and value.type.kind == "float":
                        value = ir.call("finite_or_zero", value)
                    out.append(SetOutput(name, value))
        return out

    def _static_stmt(self, stmt, rename: dict[int, Variable], flattened: bool) -> list:
        a = self.a
        out: list = []
        out.extend(self._cache_outputs(ir.statement_expressions(stmt), rename, flattened))
        if isinstance(stmt, (Assign, SetOutput)):
            needed = stmt.id in self._static_needed or stmt.id in a.stored
            if isinstance(stmt, Assign) and needed and stmt.id not in a.dynamic:
                target = rename.get(stmt.var.id, stmt.var)
                value = clone_expr(stmt.value, rename, {})
                out.append(Assign(target, value))
                self._defined.add(target.id)
                if stmt.id in a.stored:
                    out.append(self._var_channel(stmt.id, target, flattened))
            elif isinstance(stmt, SetOutput) and stmt.id in a.cached:
                name = self._channel(stmt.id, stmt.value.type, f"out_{stmt.name}")
                out.append(SetOutput(name, clone_expr(stmt.value, rename, {})))
        elif isinstance(stmt, If):
            if stmt.cond.id in a.dynamic:
                # Flatten: each branch runs on the state before the If.
                for branch in (stmt.then, stmt.orelse):
                    local, saved = self._saved_state(branch, rename, "flat")
                    out.extend(saved)
                    out.extend(self._static_block(branch, local, True))
            else:
                cond = clone_expr(stmt.cond, rename, {})
                then = self._static_block(stmt.then, rename, flattened)
                orelse = self._static_block(stmt.orelse, rename, flattened)
                if then or orelse:
                    out.append(If(cond, then, orelse))
        elif isinstance(stmt, Illuminance):
            # Static values in a light loop are loop invariant: compute once,
            # on renamed variables (after the loop they are dynamic anyway).
            local, saved = self._saved_state(stmt.body, rename, "lit")
            out.extend(saved)
            out.extend(self._static_block(stmt.body, local, True))
        elif isinstance(stmt, (For, While)):
            body = self._static_block(stmt.body, rename, flattened)
            if body:
                if isinstance(stmt, For):
                    out.append(For(stmt.var, stmt.start, stmt.stop, body))
                elif stmt.cond.id not in a.dynamic:
                    out.append(While(clone_expr(stmt.cond, rename, {}), body,
                                     stmt.max_iterations))
                else:
                    # A dynamic trip count with no cached values inside: its
                    # static statements only matter after the loop, where the
                    # variables they define are dynamic.
                    pass
        elif isinstance(stmt, (Break, Continue)):
            if not flattened:  # loop control of a loop the static program keeps
                out.append(type(stmt)())
        # Static joins after this statement whose value dynamic code reads.
        out.extend(self._join_channels_after(stmt, rename, flattened))
        return out

    def _saved_state(self, block, rename: dict[int, Variable], tag: str):
        """Rename the variables ``block`` assigns and copy their current values
        into the copies: the block works on saved state and the variables
        outside it are untouched afterwards (the paper's save/restore)."""
        local = dict(rename)
        saved = []
        for var in _assigned_vars(block):
            copy = Variable(f"{var.name}_{tag}", var.type)
            outer = rename.get(var.id, var)
            if outer.id in self._defined:
                saved.append(Assign(copy, VarRef(outer)))
            local[var.id] = copy
        return local, saved

    def _var_channel(self, def_id: int, var: Variable, flattened: bool) -> SetOutput:
        name = self._channel(def_id, var.type, var.name)
        value: Expr = VarRef(var)
        if flattened and var.type.kind == "float":
            value = ir.call("finite_or_zero", value)
        return SetOutput(name, value)

    def _join_channels_after(self, stmt, rename, flattened) -> list:
        out = []
        for join in self._joins_after(stmt):
            if join in self.a.cached:
                key = self.g.var_of_def[join]
                if isinstance(key, tuple):
                    continue
                out.append(self._var_channel(join, rename.get(key.id, key), flattened))
        return out

    def _joins_after(self, stmt) -> list[int]:
        """Join nodes that define variables right after ``stmt``."""
        return self.g.joins_after.get(stmt.id, [])

    # ----------------------------------------------------- dynamic program
    def _dynamic_block(self, block) -> tuple:
        out: list = []
        for stmt in block:
            out.extend(self._dynamic_stmt(stmt))
        return tuple(out)

    def _keeps(self, stmt) -> bool:
        """Does the dynamic program need this statement (or its sub-blocks)?"""
        a = self.a
        for s in ir.walk_statements((stmt,)):
            if s.id in a.dynamic and s.id in a.live:
                return True
            if isinstance(s, (Assign, SetOutput)) and s.id in a.cached:
                return True
        return any(j in a.dynamic for j in self._joins_after(stmt))

    def _dynamic_stmt(self, stmt) -> list:
        a = self.a
        out: list = []
        if isinstance(stmt, Assign):
            if stmt.id in a.dynamic and stmt.id in a.live:
                out.append(Assign(stmt.var, self._rewrite(stmt.value)))
            elif stmt.id in a.cached:
                out.append(Assign(stmt.var, CacheRead(self.channels[stmt.id], stmt.var.type)))
        elif isinstance(stmt, SetOutput):
            if stmt.name in DYNAMIC_OUTPUTS:
                if stmt.id in a.dynamic:
                    out.append(SetOutput(stmt.name, self._rewrite(stmt.value)))
                elif stmt.id in a.cached:
                    out.append(SetOutput(stmt.name, CacheRead(self.channels[stmt.id],
                                                              stmt.value.type)))
        elif isinstance(stmt, If):
            if self._keeps(stmt) or _raises_loop_control(stmt):
                then, orelse = self._dynamic_block(stmt.then), self._dynamic_block(stmt.orelse)
                if then or orelse:
                    out.append(If(self._rewrite(stmt.cond), then, orelse))
        elif isinstance(stmt, For):
            if self._keeps(stmt):
                out.append(For(stmt.var, stmt.start, stmt.stop, self._dynamic_block(stmt.body)))
        elif isinstance(stmt, While):
            if self._keeps(stmt):
                out.append(While(self._rewrite(stmt.cond), self._dynamic_block(stmt.body),
                                 stmt.max_iterations))
        elif isinstance(stmt, Illuminance):
            out.append(Illuminance(self._dynamic_block(stmt.body)))
        elif isinstance(stmt, (Break, Continue)):
            out.append(type(stmt)())
        for join in self._joins_after(stmt):
            if join in a.cached:
                key = self.g.var_of_def[join]
                if not isinstance(key, tuple):
                    out.append(Assign(key, CacheRead(self.channels[join], key.type)))
        return out

    def _rewrite(self, expr: Expr, memo: dict[int, Expr] | None = None) -> Expr:
        """A dynamic expression with its cached operands read from channels."""
        memo = {} if memo is None else memo
        if expr.id in memo:
            return memo[expr.id]
        a = self.a
        if expr.id in a.rematerialized:
            out: Expr = self._recompute(expr)
        elif expr.id in self.channels:
            out = CacheRead(self.channels[expr.id], expr.type)
        elif expr.id in a.cached:
            raise AssertionError(f"cached node {expr!r} has no channel")
        elif isinstance(expr, VarRef):
            out = VarRef(expr.var)
        elif isinstance(expr, LightValue):
            out = LightValue(expr.name, expr.type)
        elif isinstance(expr, Param):
            out = expr
        elif isinstance(expr, Const):
            out = expr
        elif isinstance(expr, Call):
            out = Call(expr.op, tuple(self._rewrite(c, memo) for c in expr.args), expr.type)
        elif isinstance(expr, (Global, PrimvarRead)) and expr.id not in a.dynamic:
            raise AssertionError(f"static {type(expr).__name__} reached dynamic code uncached")
        else:
            raise TypeError(f"cannot place {expr!r} in a dynamic program")
        memo[expr.id] = out
        return out

    def _recompute(self, expr: Expr, memo: dict[int, Expr] | None = None) -> Expr:
        """A rematerialized value rebuilt in dynamic code on the cached light
        globals, its variables replaced by the expressions assigned to them."""
        memo = {} if memo is None else memo
        if expr.id in memo:
            return memo[expr.id]
        if isinstance(expr, Global):
            out: Expr = CacheRead(f"global:{expr.name}", expr.type)
        elif isinstance(expr, VarRef):
            out = self._recompute(self.a._single_assignment(expr).value, memo)
        elif isinstance(expr, Call):
            out = Call(expr.op, tuple(self._recompute(c, memo) for c in expr.args), expr.type)
        else:
            out = expr
        memo[expr.id] = out
        return out


def _raises_loop_control(stmt) -> bool:
    return any(isinstance(s, (Break, Continue)) for s in ir.walk_statements((stmt,)))


def _assigned_vars(block) -> list[Variable]:
    seen, out = set(), []
    for stmt in ir.walk_statements(block):
        var = stmt.var if isinstance(stmt, (Assign, For)) else None
        if var is not None and var.id not in seen:
            seen.add(var.id)
            out.append(var)
    return out


def _label(node: Expr) -> str:
    if isinstance(node, VarRef):
        return node.var.name
    if isinstance(node, Param):
        return node.name
    if isinstance(node, Global):
        return node.name
    if isinstance(node, PrimvarRead):
        return f"primvar_{node.name}"
    if isinstance(node, Call):
        return node.op
    return type(node).__name__
