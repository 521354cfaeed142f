"""The numpy interpreter of the shading IR: the oracle back-end.

docs/architecture.md section 3.2: it is vectorized over arrays of shading points, with
masks for divergent control flow, and runs large inputs in chunks so memory
stays bounded.  It executes the full program for the reference render and (in
the bake) the static part of a specialized program.

Execution model, the same as a SIMD GPU's:

* every statement runs for all *active* lanes; `If` splits the active mask,
  assignments merge with `where`, so lanes that a branch guards (a division by
  zero, say) never leak into live values;
* `For` / `While` iterate in Python with per-lane `break` / `continue` masks;
* `Illuminance` runs its body once per light sample of every light linked to
  the lane; the light's own IR program produces `L`, `Cl`, ... for the lanes
  that need them (compacted, so ray-cast shadows are only traced where used);
* pure sub-expressions (no variable or light reads) are memoized per chunk,
  with the set of lanes they are valid for;
* renderer-provided built-ins (textures, shadows, environment lookups) go
  through a `ShadingContext`, and only for active lanes.

Per-light outputs (light groups, the per-light AOVs of a render): when every
light loop is a top-level statement, the interpreter forks the state at the
first light loop into one copy per configuration - all lights, no lights, and
each light alone - and runs each light's body in "all" and in its own copy,
sharing the light evaluation (and its shadow rays).  The result is exact for
any shader body; nothing assumes that lights add up.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from . import ir
from .builtins import BUILTINS
from .diagnostics import Diagnostics
from .ir import (Assign, Break, CacheRead, Call, Const, Continue, Expr, For, Global, If,
                 Illuminance, LightValue, Param, PrimvarRead, Program, SetOutput, VarRef, While)

ALL_LIGHTS = "all"
NO_LIGHTS = "none"


class ShadingContext(Protocol):
    """What a renderer provides to run programs over a batch of shading points.

    `size` points; globals by name (`ir.SURFACE_GLOBALS`) with their screen-space
    derivatives (axis 0 = x, 1 = y, scaled to the footprint being filtered);
    primvars interpolated at the points; and the renderer-implemented
    built-ins.  `subset` returns the same view restricted to some points.
    """

    size: int

    def subset(self, index: np.ndarray | slice) -> "ShadingContext": ...
    def global_value(self, name: str) -> np.ndarray: ...
    def global_derivative(self, name: str, axis: int) -> np.ndarray | None: ...
    def primvar(self, name: str, width: int) -> tuple[np.ndarray | None, np.ndarray]: ...
    def primvar_derivative(self, name: str, width: int, axis: int) -> np.ndarray | None: ...
    def light_link_mask(self, light_index: int) -> np.ndarray | None: ...
    def channel(self, name: str) -> np.ndarray: ...
    def texture_valid(self, file: str, color_space: str) -> bool: ...
    def texture(self, file: str, st, dst_dx, dst_dy, wrap_s: str, wrap_t: str,
                color_space: str) -> np.ndarray | None: ...
    def surface_tangent(self, varname: str, axis: int) -> np.ndarray: ...
    def shadow(self, p: np.ndarray, p_light: np.ndarray, light_index: int) -> np.ndarray: ...
    def shadow_dir(self, p: np.ndarray, direction: np.ndarray, light_index: int) -> np.ndarray: ...
    def ies(self, file: str, direction: np.ndarray, angle_scale, normalize) -> np.ndarray | None: ...
    def environment(self, file: str, direction: np.ndarray) -> np.ndarray | None: ...
    def environment_sample(self, file: str, u: np.ndarray) -> np.ndarray | None: ...
    def environment_pdf(self, file: str, direction: np.ndarray) -> np.ndarray | None: ...


@dataclass
class LightInstance:
    """A light as the light loop sees it: its IR program, the parameter values
    bound for this run, how many samples to take, and its scene index (used
    for light linking, shadow queries and per-light outputs)."""

    program: Program
    bindings: Mapping[str, Any]
    samples: int
    index: int
    name: str = ""


OUTPUT_DEFAULTS = {"Oi": 1.0}


def run_program(program: Program, context: ShadingContext, *,
                bindings: Mapping[str, Any] | None = None,
                lights: Sequence[LightInstance] = (),
                light_groups: bool = False,
                chunk_size: int = 32768,
                diagnostics: Diagnostics | None = None,
                extra_globals: Mapping[str, Any] | None = None) -> dict:
    """Run ``program`` over every point of ``context``.

    Returns ``{output_name: array}``; with ``light_groups`` it returns
    ``{config: {output_name: array}}`` where config is ``"all"``, ``"none"`` or
    a light's ``index``.
    """
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    bindings = dict(bindings or {})
    split = light_groups and program.has_light_loop()
    fallback_per_config = split and not program.top_level_light_loops_only()
    n = context.size
    chunks: list[dict] = []
    for start in range(0, max(n, 1), chunk_size):
        stop = min(n, start + chunk_size)
        sub = context.subset(slice(start, stop))
        if fallback_per_config:
            # A light loop nested in control flow: re-run the whole program
            # per configuration instead (exact, slower).
            result = {ALL_LIGHTS: _Execution(program, sub, bindings, lights, diagnostics,
                                             extra_globals).run_single(),
                      NO_LIGHTS: _Execution(program, sub, bindings, (), diagnostics,
                                            extra_globals).run_single()}
            for light in lights:
                result[light.index] = _Execution(program, sub, bindings, (light,), diagnostics,
                                                 extra_globals).run_single()
        elif split:
            result = _Execution(program, sub, bindings, lights, diagnostics,
                                extra_globals).run_light_groups()
        else:
            result = {ALL_LIGHTS: _Execution(program, sub, bindings, lights, diagnostics,
                                             extra_globals).run_single()}
            if light_groups:
                # No light loop: every configuration shades the same.
                shared = result[ALL_LIGHTS]
                result[NO_LIGHTS] = shared
                for light in lights:
                    result[light.index] = shared
        chunks.append(result)
        if n == 0:
            break
    merged = {config: {name: _concat([c[config][name] for c in chunks], n)
                       for name in chunks[0][config]}
              for config in chunks[0]}
    for config, outputs in merged.items():
        for name, value in outputs.items():
            outputs[name] = _report_non_finite(value, program, name, diagnostics)
    return merged if light_groups else merged[ALL_LIGHTS]


def _concat(parts: list[np.ndarray], n: int) -> np.ndarray:
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts, axis=0)


def _report_non_finite(value: np.ndarray, program: Program, name: str,
                       diagnostics: Diagnostics) -> np.ndarray:
    if value.dtype.kind != "f":
        return value
    bad = ~np.isfinite(value)
    if bad.any():
        count = int(bad.reshape(bad.shape[0], -1).any(axis=1).sum()) if bad.ndim else 1
        diagnostics.warn("non-finite", program.source or program.name,
                         f"output {name} was NaN/Inf at {count} shading point(s); set to 0")
        value = np.where(bad, 0.0, value).astype(value.dtype)
    return value


@dataclass
class _LoopState:
    """Per-lane loop control: lanes that executed `break` or `continue`.
    ``version`` counts changes, so blocks recompute their active lanes only
    after loop control actually ran."""

    broken: np.ndarray
    continued: np.ndarray
    version: int = 0

    @property
    def stopped(self) -> np.ndarray:
        return self.broken | self.continued


@dataclass
class _Env:
    """Variable values (by variable id) and program outputs of one run."""

    values: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)

    def copy(self) -> "_Env":
        return _Env(dict(self.values), dict(self.outputs))


class _Execution:
    """One program over one chunk of shading points."""

    def __init__(self, program: Program, ctx: ShadingContext, bindings: Mapping[str, Any],
                 lights: Sequence[LightInstance], diagnostics: Diagnostics,
                 extra_globals: Mapping[str, Any] | None = None):
        self.program = program
        self.ctx = ctx
        self.n = ctx.size
        self.bindings = bindings
        self.lights = tuple(lights)
        self.diag = diagnostics
        self.extra_globals = dict(extra_globals or {})
        self.full = np.ones(self.n, dtype=bool)
        # memo: expr id -> (value, coverage mask or None for every lane)
        self.memo: dict[int, tuple[Any, np.ndarray | None]] = {}
        self.derivative_memo: dict[tuple[int, int], tuple[np.ndarray, np.ndarray | None]] = {}
        self.light_values: dict[str, np.ndarray] = {}
        self._pure: dict[int, bool] = {}
        self._last_mask: np.ndarray | None = None
        self._last_all = False

    # ------------------------------------------------------------ driving
    def run_single(self) -> dict[str, np.ndarray]:
        env = _Env()
        with np.errstate(all="ignore"):
            self.exec_block(self.program.body, env, self.full, None)
        return self._finish(env)

    def run_light_groups(self) -> dict[Any, dict[str, np.ndarray]]:
        envs: dict[Any, _Env] | None = None
        env = _Env()
        with np.errstate(all="ignore"):
            for stmt in self.program.body:
                if envs is None and not isinstance(stmt, Illuminance):
                    self.exec_stmt(stmt, env, self.full, None)
                    continue
                if envs is None:
                    envs = {ALL_LIGHTS: env, NO_LIGHTS: env.copy()}
                    for light in self.lights:
                        envs[light.index] = env.copy()
                if isinstance(stmt, Illuminance):
                    self.exec_light_loop_groups(stmt, envs)
                else:
                    for config_env in envs.values():
                        self.exec_stmt(stmt, config_env, self.full, None)
        assert envs is not None
        return {config: self._finish(e) for config, e in envs.items()}

    def _finish(self, env: _Env) -> dict[str, np.ndarray]:
        out = {}
        for name, t in self.program.outputs.items():
            value = env.outputs.get(name)
            if value is None:
                value = np.full(self._shape(t), OUTPUT_DEFAULTS.get(name, 0.0),
                                dtype=ir.numpy_dtype(t))
            out[name] = np.broadcast_to(value, self._shape(t)).astype(ir.numpy_dtype(t), copy=True)
        return out

    def _shape(self, t: ir.IRType) -> tuple[int, ...]:
        return (self.n,) if t.width == 1 else (self.n, t.width)

    # --------------------------------------------------------- statements
    def exec_block(self, block, env: _Env, mask: np.ndarray, loop: _LoopState | None) -> None:
        version = None
        active = mask
        for stmt in block:
            if loop is not None and loop.version != version:
                version = loop.version
                active = mask & ~loop.stopped
                if not active.any():
                    return
            elif version is None and loop is None:
                version = -1
                if not active.any():
                    return
            self.exec_stmt(stmt, env, active, loop)

    def exec_stmt(self, stmt, env: _Env, mask: np.ndarray, loop: _LoopState | None) -> None:
        if isinstance(stmt, Assign):
            value = self.eval(stmt.value, env, mask)
            env.values[stmt.var.id] = self._merge(value, env.values.get(stmt.var.id),
                                                  mask, stmt.var.type)
        elif isinstance(stmt, SetOutput):
            t = self.program.outputs[stmt.name]
            old = env.outputs.get(stmt.name)
            if old is None and stmt.name in OUTPUT_DEFAULTS:
                old = np.full(self._shape(t), OUTPUT_DEFAULTS[stmt.name], np.float32)
            env.outputs[stmt.name] = self._merge(self.eval(stmt.value, env, mask), old, mask, t)
        elif isinstance(stmt, If):
            cond = np.broadcast_to(np.asarray(self.eval(stmt.cond, env, mask), bool), (self.n,))
            then_mask = mask & cond
            else_mask = mask & ~cond
            if then_mask.any():
                self.exec_block(stmt.then, env, then_mask, loop)
            if stmt.orelse and else_mask.any():
                self.exec_block(stmt.orelse, env, else_mask, loop)
        elif isinstance(stmt, For):
            state = _LoopState(np.zeros(self.n, bool), np.zeros(self.n, bool))
            for i in range(stmt.start, stmt.stop):
                active = mask & ~state.broken
                if not active.any():
                    break
                state.continued[:] = False
                state.version += 1
                env.values[stmt.var.id] = np.int64(i)
                self.exec_block(stmt.body, env, active, state)
        elif isinstance(stmt, While):
            state = _LoopState(np.zeros(self.n, bool), np.zeros(self.n, bool))
            for _ in range(stmt.max_iterations):
                active = mask & ~state.broken
                if not active.any():
                    break
                cond = np.broadcast_to(np.asarray(self.eval(stmt.cond, env, active), bool),
                                       (self.n,))
                active = active & cond
                if not active.any():
                    break
                state.continued[:] = False
                state.version += 1
                self.exec_block(stmt.body, env, active, state)
            else:
                still = mask & ~state.broken
                if still.any() and np.broadcast_to(
                        np.asarray(self.eval(stmt.cond, env, still), bool), (self.n,))[still].any():
                    self.diag.warn("loop-bound", self.program.source or self.program.name,
                                   f"while loop stopped at its bound of {stmt.max_iterations} "
                                   "iterations")
        elif isinstance(stmt, Break):
            if loop is None:
                raise RuntimeError("break outside a loop")
            loop.broken |= mask
            loop.version += 1
        elif isinstance(stmt, Continue):
            if loop is None:
                raise RuntimeError("continue outside a loop")
            loop.continued |= mask
            loop.version += 1
        elif isinstance(stmt, Illuminance):
            self.exec_light_loop(stmt, {None: env}, mask, self.lights)
        else:
            raise TypeError(f"unknown statement {stmt!r}")

    def _all(self, mask: np.ndarray) -> bool:
        """mask.all(), remembered for the last mask seen (consecutive
        statements of a block share theirs)."""
        if self._last_mask is not mask:
            self._last_mask, self._last_all = mask, bool(mask.all())
        return self._last_all

    def _merge(self, value, old, mask: np.ndarray, t: ir.IRType):
        value = np.asarray(value)
        if mask is self.full or self._all(mask):
            return value
        shape = self._shape(t)
        if old is None:
            old = np.zeros(shape, dtype=ir.numpy_dtype(t))
        m = mask[:, None] if t.width > 1 else mask
        return np.where(m, value, old)

    # ------------------------------------------------------------- lights
    def exec_light_loop(self, stmt: Illuminance, envs: dict, mask: np.ndarray,
                        lights: Sequence[LightInstance]) -> None:
        """Run the loop body for every sample of ``lights`` in every env.

        Each env keeps its own break/continue state: in light-group mode the
        "all" env and a light's own env run the same samples independently.
        """
        for light in lights:
            link = self.ctx.light_link_mask(light.index)
            lit = mask if link is None else mask & link
            if not lit.any():
                continue
            samples = self.evaluate_light(light, lit)
            states = {key: _LoopState(np.zeros(self.n, bool), np.zeros(self.n, bool))
                      for key in envs}
            saved = self.light_values
            for k in range(samples["L"].shape[0]):
                self.light_values = {name: value[k] for name, value in samples.items()}
                running = False
                for key, env in envs.items():
                    state = states[key]
                    active = lit & ~state.broken
                    if not active.any():
                        continue
                    running = True
                    state.continued[:] = False
                    state.version += 1
                    self.exec_block(stmt.body, env, active, state)
                if not running:
                    break
            self.light_values = saved

    def exec_light_loop_groups(self, stmt: Illuminance, envs: dict) -> None:
        for light in self.lights:
            self.exec_light_loop(stmt, {ALL_LIGHTS: envs[ALL_LIGHTS], light.index: envs[light.index]},
                                 self.full, (light,))

    def evaluate_light(self, light: LightInstance, mask: np.ndarray) -> dict:
        """All K samples of the light program on the lanes in ``mask``, as
        arrays (K, n, ...).  The K samples run as one batch of lanes (the
        sample index is a per-lane global), so the program is interpreted
        once per light rather than once per sample."""
        count = max(1, light.samples)
        index = np.nonzero(mask)[0]
        m = len(index)
        lanes = np.tile(index, count)
        sub = self.ctx if (count == 1 and m == self.n) else self.ctx.subset(lanes)
        overlay = {"light_sample": np.repeat(np.arange(count, dtype=np.int64), m),
                   "light_sample_count": np.int64(count),
                   "light_index": np.int64(light.index)}
        outputs = _Execution(light.program, sub, light.bindings, (), self.diag,
                             overlay).run_single()
        dense = {}
        for name, t in ir.LIGHT_VALUES.items():
            shape = (count,) + self._shape(t)
            value = outputs.get(name)
            array = np.zeros(shape, np.float32)
            if value is not None:
                array[:, index] = np.asarray(value, np.float32).reshape((count, m) + shape[2:])
            dense[name] = array
        return dense

    # ---------------------------------------------------------- expressions
    def is_pure(self, expr: Expr) -> bool:
        cached = self._pure.get(expr.id)
        if cached is None:
            if isinstance(expr, (VarRef, LightValue)):
                cached = False
            else:
                cached = all(self.is_pure(c) for c in expr.children())
            self._pure[expr.id] = cached
        return cached

    def eval(self, expr: Expr, env: _Env, mask: np.ndarray):
        value, _ = self._eval(expr, env, mask)
        return value

    def _eval(self, expr: Expr, env: _Env, mask: np.ndarray):
        """Return (value, coverage); coverage None means valid on every lane."""
        pure = self.is_pure(expr)
        if not pure:
            return self._compute(expr, env, mask)
        hit = self.memo.get(expr.id)
        if hit is None:
            value, coverage = self._compute(expr, env, mask)
        else:
            value, coverage = hit
            if coverage is None:
                return hit
            missing = mask & ~coverage
            if not missing.any():
                return hit
            # Compute only the lanes not covered yet (a shadow ray traced
            # once is not traced again) and merge them in.
            new_value, new_coverage = self._compute(expr, env, missing)
            if new_coverage is None:  # valid on every lane after all
                value, coverage = new_value, None
            else:
                value = _merge_lanes(value, new_value, missing, expr.type, self.n)
                coverage = coverage | (missing & new_coverage)
                if coverage.all():
                    coverage = None
        self.memo[expr.id] = (value, coverage)
        return value, coverage

    def _compute(self, expr: Expr, env: _Env, mask: np.ndarray):
        if isinstance(expr, Const):
            return expr.value, None
        if isinstance(expr, Param):
            value = self.bindings.get(expr.name, expr.default)
            if expr.type.kind == "string":
                return value, None
            return np.asarray(value, dtype=ir.numpy_dtype(expr.type)), None
        if isinstance(expr, Global):
            if expr.name in self.extra_globals:
                return self.extra_globals[expr.name], None
            return self.ctx.global_value(expr.name), None
        if isinstance(expr, PrimvarRead):
            fallback, coverage = self._eval(expr.fallback, env, mask)
            values, found = self.ctx.primvar(expr.name, expr.type.width)
            if values is None:
                return np.broadcast_to(np.asarray(fallback, np.float32),
                                       self._shape(expr.type)), coverage
            f = found[:, None] if expr.type.width > 1 else found
            return np.where(f, values, fallback).astype(np.float32), coverage
        if isinstance(expr, LightValue):
            return self.light_values[expr.name], None
        if isinstance(expr, CacheRead):
            return self.ctx.channel(expr.name), None
        if isinstance(expr, VarRef):
            value = env.values.get(expr.var.id)
            if value is None:
                self.diag.warn("uninitialised", self.program.source or self.program.name,
                               f"variable {expr.var.name} read before assignment; using 0")
                value = np.zeros(self._shape(expr.type), ir.numpy_dtype(expr.type))
            return value, None
        if isinstance(expr, Call):
            builtin = BUILTINS[expr.op]
            if builtin.context:
                return self._context_call(expr, env, mask)
            coverage = None
            values = []
            for arg in expr.args:
                v, c = self._eval(arg, env, mask)
                values.append(v)
                coverage = _and_coverage(coverage, c)
            bound = expr.__dict__.get("_bound")
            if bound is None:
                bound = expr.__dict__["_bound"] = builtin.bind([a.type for a in expr.args])
            return bound(values), coverage
        raise TypeError(f"unknown expression {expr!r}")

    # ------------------------------------------------- renderer built-ins
    def _context_call(self, expr: Call, env: _Env, mask: np.ndarray):
        """Evaluate a renderer built-in on the active lanes only."""
        op = expr.op
        if op == "texture_valid":
            file, space = (self.eval(a, env, mask) for a in expr.args)
            return np.bool_(bool(file) and self.ctx.texture_valid(file, space)), None
        partial = not mask.all()
        index = np.nonzero(mask)[0] if partial else None
        ctx = self.ctx.subset(index) if partial else self.ctx

        def arg(i):
            value = self.eval(expr.args[i], env, mask)
            return _take(value, index, expr.args[i].type)

        if op == "texture":
            file, wrap_s, wrap_t, space = (self.eval(expr.args[i], env, mask) for i in (0, 2, 3, 4))
            st = arg(1)
            dst = [_take(self.derivative(expr.args[1], env, mask, axis), index, ir.FLOAT2)
                   for axis in (0, 1)]
            result = ctx.texture(file, st, dst[0], dst[1], wrap_s, wrap_t, space) if file else None
            if result is None:
                result = np.broadcast_to(np.asarray(arg(5), np.float32), (ctx.size, 4))
        elif op == "surface_tangent":
            result = ctx.surface_tangent(self.eval(expr.args[0], env, mask),
                                         int(self.eval(expr.args[1], env, mask)))
        elif op == "shadow":
            result = ctx.shadow(arg(0), arg(1), int(self.eval(expr.args[2], env, mask)))
        elif op == "shadow_dir":
            result = ctx.shadow_dir(arg(0), arg(1), int(self.eval(expr.args[2], env, mask)))
        elif op == "ies":
            file = self.eval(expr.args[0], env, mask)
            result = ctx.ies(file, arg(1), arg(2), arg(3)) if file else None
            if result is None:
                result = np.ones(ctx.size, np.float32)
        elif op in ("environment", "environment_sample", "environment_pdf"):
            file = self.eval(expr.args[0], env, mask)
            result = getattr(ctx, op)(file, arg(1)) if file else None
            if result is None:
                result = _uniform_environment(op, arg(1), ctx.size)
        else:
            raise TypeError(f"no context implementation for {op}")
        result = np.asarray(result, np.float32)
        if not partial:
            return result, None
        dense = np.zeros(self._shape(expr.type), np.float32)
        dense[index] = result
        return dense, mask.copy()

    # ---------------------------------------------------------- derivatives
    def derivative(self, expr: Expr, env: _Env, mask: np.ndarray, axis: int) -> np.ndarray:
        """Forward-mode screen-space derivative of ``expr`` (texture footprints)."""
        key = (expr.id, axis)
        pure = self.is_pure(expr)
        if pure and key in self.derivative_memo:
            value, coverage = self.derivative_memo[key]
            if coverage is None or not (mask & ~coverage).any():
                return value
        shape = self._shape(expr.type)
        if isinstance(expr, (Const, Param, LightValue)):
            result = np.zeros(shape, np.float32)
        elif isinstance(expr, VarRef):
            self.diag.warn("derivative", self.program.source or self.program.name,
                           f"derivative through variable {expr.var.name} taken as 0")
            result = np.zeros(shape, np.float32)
        elif isinstance(expr, Global):
            d = None if expr.name in self.extra_globals else self.ctx.global_derivative(expr.name, axis)
            result = np.zeros(shape, np.float32) if d is None else d
        elif isinstance(expr, PrimvarRead):
            values, found = self.ctx.primvar(expr.name, expr.type.width)
            d = self.ctx.primvar_derivative(expr.name, expr.type.width, axis) if values is not None else None
            if d is None:
                result = np.zeros(shape, np.float32)
            else:
                f = found[:, None] if expr.type.width > 1 else found
                result = np.where(f, d, 0.0).astype(np.float32)
        elif isinstance(expr, Call):
            builtin = BUILTINS[expr.op]
            if builtin.derivative is None:
                if not all(self.is_constant(a) for a in expr.args):
                    self.diag.warn("derivative", self.program.source or self.program.name,
                                   f"no derivative rule for {expr.op}; footprint taken as 0")
                result = np.zeros(shape, np.float32)
            else:
                values = [self.eval(a, env, mask) for a in expr.args]
                derivs = [self.derivative(a, env, mask, axis) for a in expr.args]
                result = np.asarray(builtin.derivative(values, derivs, [a.type for a in expr.args]),
                                    np.float32)
        else:
            result = np.zeros(shape, np.float32)
        if pure:
            # The derivative is only as valid as the value it came from.
            _, coverage = self._eval(expr, env, mask)
            self.derivative_memo[key] = (result, None if coverage is None else coverage & mask
                                         if not mask.all() else coverage)
        return result

    def is_constant(self, expr: Expr) -> bool:
        return all(isinstance(n, (Const, Param)) or (isinstance(n, Call) and not BUILTINS[n.op].context)
                   for n in ir.walk_expression(expr))


def _merge_lanes(old, new, lanes: np.ndarray, t: ir.IRType, n: int):
    """``new`` on ``lanes``, ``old`` elsewhere, as a per-point array."""
    shape = (n,) if t.width == 1 else (n, t.width)
    if t.kind == "string":
        return new
    old = np.broadcast_to(np.asarray(old), shape)
    new = np.broadcast_to(np.asarray(new), shape)
    m = lanes[:, None] if t.width > 1 else lanes
    return np.where(m, new, old)


def _and_coverage(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return b
    if b is None:
        return a
    return a & b


def _take(value, index: np.ndarray | None, t: ir.IRType):
    """Restrict a per-point value to some lanes (uniform values pass through)."""
    if index is None or isinstance(value, str):
        return value
    value = np.asarray(value)
    per_point = value.ndim >= (1 if t.width == 1 else 2)
    return value[index] if per_point else value


def _uniform_environment(op: str, arg: np.ndarray, n: int) -> np.ndarray:
    """A dome without a texture: unit radiance, sampled uniformly over the sphere."""
    if op == "environment":
        return np.ones((n, 3), np.float32)
    if op == "environment_pdf":
        return np.full(n, 1.0 / (4.0 * np.pi), np.float32)
    u = np.broadcast_to(np.asarray(arg, np.float32), (n, 2))
    z = 1.0 - 2.0 * u[:, 0]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), z,
                     np.full(n, 1.0 / (4.0 * np.pi), np.float32)], axis=-1).astype(np.float32)
