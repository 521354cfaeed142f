"""GLSL generation for the dynamic half of a specialized shader (paper 3.2.2).

docs/architecture.md section 3.3: the dynamic program reads the deep framebuffer's cache
channels and the editable parameters, runs the light loop and returns one
light's contribution - or, with no light, the light-independent term.  This
module translates such an IR `Program` (and the light's own IR program, which
is translated whole, paper 3.2.3) into one GLSL 4.30 fragment shader:

* one fragment per shading sample: sample ``y * u_width + x`` of ``u_count``
  (fragments past the end are discarded);
* channels are ``texelFetch``es at the fragment's texel of RGBA32F textures
  ``u_ch_f<t>`` (float slots ``4t .. 4t+3``) and RGBA32UI textures
  ``u_ch_i<t>`` (integer slots), read once at the top of ``main``; literal
  channels are GLSL constants and aliases read the channel they duplicate;
* parameters are uniforms ``u_p_<name>`` (surface) and ``u_light_<name>``
  (light); string parameters (file names, tokens) are compile-time constants;
* the light loop calls ``ls_light(k, ...)`` for k = 0 .. K-1 with K the
  light's sample count (a compile-time constant; small K is unrolled), only
  on fragments whose prim id the light-link texture marks as lit;
* the surface is a function ``ls_surface(lit)``: a light's shader returns
  ``ls_surface(true) - ls_surface(false)`` - the surface lit minus unlit, as
  the reference defines a light's contribution - so the unlit term (emission)
  comes from the light-independent shader alone;
* a pure sub-expression of parameters and constants only ("uniform") is not
  computed per sample: it becomes one uniform ``u_fold<k>`` /
  ``u_light_fold<k>`` that the host evaluates with builtins.py - the very code
  the interpreter runs, so those values are bit-identical - and a
  sub-expression of constants only becomes a literal;
* the result is ``vec4(Ci, 1)`` with non-finite components written as 0.

Execution semantics are the interpreter's (interpreter.py): per-fragment
scalar control flow is exactly its per-lane masking - an If runs each branch
for the lanes that take it, break/continue stop one lane - locals start at
zero, and a pure sub-expression is computed once per block where it is first
needed and reused by later statements of that block (the interpreter's memo).
Built-ins are translated to the GLSL of `glsl_library.py`, which reproduces
builtins.py in float32.
"""
from __future__ import annotations

import os

import re
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from . import glsl_library as lib
from . import ir
from .builtins import BUILTINS
from .channel_layout import Channel, ChannelLayout
from .diagnostics import Diagnostics
from .ir import (Assign, Break, CacheRead, Call, Const, Continue, Expr, For, Global, If,
                 Illuminance, IRType, LightValue, Param, PrimvarRead, Program, SetOutput,
                 Variable, VarRef, While)

__all__ = ["FoldedUniform", "GlslCodegenError", "GlslShader", "SamplerSpec", "ShaderStats",
           "UniformSpec", "VERTEX_SHADER", "evaluate_folded", "generate_shader", "glsl_type",
           "with_sample_list"]

# A full-screen triangle from gl_VertexID: no vertex buffer needed.
VERTEX_SHADER = """#version 430 core
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

DEFAULT_UNROLL_LIMIT = 16  # K = 16 unrolled: ~2x faster draws on llvmpipe, ~3x compile
LIGHT_OUTPUTS = {"L": ir.VECTOR, "Cl": ir.COLOR, "light_diffuse": ir.FLOAT,
                 "light_specular": ir.FLOAT}


class GlslCodegenError(ValueError):
    """The program cannot be translated (a construct the GPU back-end does
    not support, or a contract violation such as a Global in a dynamic
    program); the message names the construct and the program."""


@dataclass(frozen=True)
class UniformSpec:
    """One parameter as the shader sees it: the GLSL uniform that holds it,
    its IR type, the USD attribute it comes from and its default value."""

    glsl_name: str
    type: IRType
    path: str = ""
    default: Any = None


@dataclass(frozen=True)
class SamplerSpec:
    """One texture the shader reads.  ``kind`` says what to bind:
    "channel_float" / "channel_int" (deep-framebuffer pool texture ``index``),
    "light_link" (one byte per prim id, non-zero where lit), or a resource
    loaded from ``file`` - "ies", "env_radiance", "env_marginal",
    "env_conditional", "env_pdf", "light_texture" - whose host data is in
    `GlslShader.resources` under the sampler's name."""

    name: str
    kind: str
    glsl_type: str
    index: int = 0
    file: str = ""


@dataclass(frozen=True)
class FoldedUniform:
    """A uniform sub-expression - built-ins of parameters and constants only -
    that the host evaluates per shade (`evaluate_folded`) instead of every
    sample per light sample; ``role`` says whose parameters it reads
    ("surface": the dynamic program's, "light": the light's)."""

    glsl_name: str
    type: IRType
    expr: Expr
    role: str


@dataclass(frozen=True)
class ShaderStats:
    """Size of the generated code: source bytes and lines, IR operations
    emitted (built-in calls, counting each unrolled copy), operations folded
    into host-evaluated uniforms or literals, channel slots fetched and the
    light loop's shape."""

    source_bytes: int
    source_lines: int
    ir_ops: int
    folded_ops: int
    channel_slots: int
    light_samples: int
    light_loop_unrolled: bool


@dataclass
class GlslShader:
    """A generated fragment shader and everything a host needs to run it.

    ``uniforms`` maps the dynamic program's parameter names, and
    ``light_uniforms`` the light program's, to their `UniformSpec`;
    ``samplers`` maps GLSL sampler names to `SamplerSpec`; ``constants`` are
    the string parameters baked into the code (editing one means
    regenerating); ``resources`` holds the host arrays for resource samplers;
    ``folded`` are the uniforms the host computes from the parameters.
    """

    name: str
    source: str
    uniforms: dict[str, UniformSpec]
    light_uniforms: dict[str, UniformSpec]
    samplers: dict[str, SamplerSpec]
    stats: ShaderStats
    light_samples: int
    light_type: str | None
    light_path: str | None
    constants: dict[str, str] = field(default_factory=dict)
    resources: dict[str, np.ndarray] = field(default_factory=dict)
    folded: tuple[FoldedUniform, ...] = ()
    notes: tuple[str, ...] = ()
    vertex_source: str = VERTEX_SHADER


# --------------------------------------------------------------------------
# Types and conversions
# --------------------------------------------------------------------------

_GLSL_FLOAT_TYPES = {1: "float", 2: "vec2", 3: "vec3", 4: "vec4", 16: "mat4"}


def glsl_type(t: IRType) -> str:
    """The GLSL type holding an IR type (colour, point, vector and normal are
    all vec3; the IR's distinction matters only to the transforms)."""
    if t.kind == "bool":
        return "bool"
    if t.kind == "int":
        return "int"
    if t.kind == "float" and t.width in _GLSL_FLOAT_TYPES:
        return _GLSL_FLOAT_TYPES[t.width]
    raise GlslCodegenError(f"type {t} has no GLSL representation")


def _zero(t: IRType) -> str:
    g = glsl_type(t)
    return {"bool": "false", "int": "0", "float": "0.0"}.get(g, f"{g}(0.0)")


def _convert(code: str, src: IRType, kind: str, width: int) -> str:
    """``code`` of type ``src`` as a GLSL value of ``kind`` ("float", "int",
    "bool") and ``width``: numpy's promotions made explicit (an int operand
    of a float operation becomes float, a scalar mixed with a vector is
    splatted)."""
    if src.kind == "string":
        raise GlslCodegenError("a string is not a run-time value")
    if src.width == width and (src.kind == kind or width > 1):
        return code
    if src.width == 1 and width == 1:
        if kind == "float":
            return f"float({code})"
        if kind == "int":
            return f"int({code})"
        zero = "0" if src.kind == "int" else "0.0"
        return f"({code} != {zero})"
    if src.width == 1 and width in (2, 3, 4):
        scalar = code if src.kind == "float" else f"float({code})"
        return f"vec{width}({scalar})"
    raise GlslCodegenError(f"cannot use a {src} value where width {width} is expected")


def _literal(value: Any, t: IRType) -> str:
    """A GLSL constant expression for an IR value (floats keep their bits)."""
    if t.kind == "string":
        raise GlslCodegenError("a string is not a run-time value")
    array = np.asarray(value)
    if t.kind == "bool":
        return "true" if bool(array.reshape(-1)[0]) else "false"
    if t.kind == "int":
        return lib.glsl_int(int(array.reshape(-1)[0]))
    flat = np.broadcast_to(np.asarray(value, np.float64).reshape(-1), (t.width,)) \
        if np.size(value) in (1, t.width) else None
    if flat is None:
        raise GlslCodegenError(f"value {value!r} does not fit {t}")
    parts = [lib.glsl_float(v) for v in flat]
    if t.width == 1:
        return parts[0]
    return f"{glsl_type(t)}({', '.join(parts)})"


def _identifier(text: str, limit: int = 40) -> str:
    """A GLSL-safe fragment of a name (no double underscores: reserved)."""
    clean = re.sub(r"_+", "_", re.sub(r"[^0-9A-Za-z]", "_", text)).strip("_")
    return clean[:limit] or "x"


# --------------------------------------------------------------------------
# Statement analysis
# --------------------------------------------------------------------------

def _loop_control(body: Iterable[ir.Stmt]) -> tuple[bool, bool]:
    """(has break, has continue) targeting the loop whose body this is: not
    looking into nested loops, which own their break/continue."""
    has_break = has_continue = False
    for stmt in body:
        if isinstance(stmt, Break):
            has_break = True
        elif isinstance(stmt, Continue):
            has_continue = True
        elif isinstance(stmt, If):
            for block in stmt.blocks():
                b, c = _loop_control(block)
                has_break, has_continue = has_break or b, has_continue or c
    return has_break, has_continue


def _variables(program: Program) -> list[Variable]:
    found: dict[int, Variable] = {}
    for stmt in program.walk_statements():
        if isinstance(stmt, (Assign, For)):
            found.setdefault(stmt.var.id, stmt.var)
    for node in program.walk_expressions():
        if isinstance(node, VarRef):
            found.setdefault(node.var.id, node.var)
    return sorted(found.values(), key=lambda v: v.id)


# --------------------------------------------------------------------------
# Emission of one program body
# --------------------------------------------------------------------------

@dataclass
class _Loop:
    """How ``break`` / ``continue`` of the innermost IR loop are spelled."""

    break_code: str
    continue_code: str


class _BodyEmitter:
    """Emits one IR program's statements as the body of one GLSL function.

    ``role`` is "surface" (the dynamic program, in ``main``) or "light" (the
    light program, in ``ls_light``).  Expression DAGs become SSA temporaries:
    a pure node (no variable or light-sample read) is emitted once per block
    and reused by nested and later statements there; any other node is
    shared only within its statement, as the interpreter evaluates it.
    """

    def __init__(self, shader: "_ShaderBuilder", program: Program, role: str):
        self.shader = shader
        self.program = program
        self.role = role
        self.lines: list[str] = []
        self.depth = 1
        self.scopes: list[dict[int, str]] = [{}]  # pure node id -> temp, per block
        self.text_scopes: list[dict[tuple[str, str], str]] = [{}]  # (type, code) -> temp
        self.local: dict[int, str] = {}  # within one statement
        self.local_text: dict[tuple[str, str], str] = {}
        self.loops: list[_Loop] = []
        self.pure: dict[int, bool] = {}
        self.uniform_nodes: dict[int, bool] = {}
        self.var_names: dict[int, str] = {}
        self.var_types: dict[int, IRType] = {}
        for var in _variables(program):
            if var.type.kind == "string":
                raise self.error(f"string variable {var.name!r}")
            self.var_names[var.id] = f"v{len(self.var_names)}_{_identifier(var.name, 24)}"
            self.var_types[var.id] = var.type
        self.in_light_loop = 0

    def error(self, what: str) -> GlslCodegenError:
        where = self.program.source or self.program.name
        return GlslCodegenError(f"{where}: {what} cannot be translated to GLSL")

    def line(self, text: str) -> None:
        self.lines.append("    " * self.depth + text)

    def declarations(self) -> list[str]:
        """Every variable, declared up front and zero (the interpreter reads
        a variable before its first assignment as 0)."""
        return [f"{glsl_type(self.var_types[vid])} {name} = {_zero(self.var_types[vid])};"
                for vid, name in self.var_names.items()]

    # ---------------------------------------------------------- statements
    def block(self, stmts: Iterable[ir.Stmt]) -> None:
        for stmt in stmts:
            self.statement(stmt)

    def nested(self, stmts: Iterable[ir.Stmt], prelude: Iterable[str] = ()) -> None:
        """A block in its own GLSL scope: pure temporaries made here stay here."""
        self.depth += 1
        self.scopes.append({})
        self.text_scopes.append({})
        for text in prelude:
            self.line(text)
        self.block(stmts)
        self.scopes.pop()
        self.text_scopes.pop()
        self.depth -= 1

    def statement(self, stmt: ir.Stmt) -> None:
        self.local, self.local_text = {}, {}
        if isinstance(stmt, Assign):
            code = self.value(stmt.value)
            target = stmt.var.type
            self.line(f"{self.var_names[stmt.var.id]} = "
                      f"{self.convert_to(code, stmt.value.type, target)};")
        elif isinstance(stmt, SetOutput):
            self.shader.set_output(self, stmt)
        elif isinstance(stmt, If):
            cond = self.condition(stmt.cond)
            self.line(f"if ({cond}) {{")
            self.nested(stmt.then)
            if stmt.orelse:
                self.line("} else {")
                self.nested(stmt.orelse)
            self.line("}")
        elif isinstance(stmt, For):
            self.for_loop(stmt)
        elif isinstance(stmt, While):
            self.while_loop(stmt)
        elif isinstance(stmt, Break):
            if not self.loops:
                raise self.error("break outside a loop")
            self.line(self.loops[-1].break_code)
        elif isinstance(stmt, Continue):
            if not self.loops:
                raise self.error("continue outside a loop")
            self.line(self.loops[-1].continue_code)
        elif isinstance(stmt, Illuminance):
            if self.role != "surface":
                raise self.error("a light loop in a light program")
            self.shader.light_loop(self, stmt)
        else:
            raise self.error(f"statement {type(stmt).__name__}")

    def convert_to(self, code: str, src: IRType, dst: IRType) -> str:
        if dst.width == 16 or src.width == 16:
            if src.width != dst.width:
                raise self.error(f"assigning {src} to {dst}")
            return code
        return _convert(code, src, dst.kind, dst.width)

    def condition(self, expr: Expr) -> str:
        if expr.type.width != 1:
            raise self.error(f"a {expr.type} condition")
        return _convert(self.value(expr), expr.type, "bool", 1)

    def unrolled_loop(self, label: str, count: int, body: tuple, iteration_prelude) -> None:
        """``count`` copies of ``body``.  Only when the body breaks or
        continues is each copy wrapped in ``do { } while (false)`` (continue
        leaves the copy, break also sets a flag that skips the rest)."""
        has_break, has_continue = _loop_control(body)
        flag = f"brk_{label}"
        if has_break:
            self.line(f"bool {flag} = false;")
        self.loops.append(_Loop(f"{{ {flag} = true; break; }}" if has_break else "break;",
                                "break;"))
        for i in range(count):
            guard = f"if (!{flag}) " if has_break else ""
            if has_break or has_continue:
                self.line(f"{guard}do {{")
                self.nested(body, iteration_prelude(str(i)))
                self.line("} while (false);")
            else:
                self.line("{")
                self.nested(body, iteration_prelude(str(i)))
                self.line("}")
        self.loops.pop()

    def rolled_loop(self, label: str, start: str, stop: str, body: tuple,
                    iteration_prelude) -> None:
        counter = f"i_{label}"
        self.line(f"for (int {counter} = {start}; {counter} < {stop}; ++{counter}) {{")
        self.loops.append(_Loop("break;", "continue;"))
        self.nested(body, iteration_prelude(counter))
        self.loops.pop()
        self.line("}")

    def for_loop(self, stmt: For) -> None:
        count = max(0, stmt.stop - stmt.start)
        var = self.var_names[stmt.var.id]
        label = self.shader.fresh_label()
        if count == 0:
            return
        if count <= self.shader.unroll_limit:
            self.unrolled_loop(label, count, stmt.body,
                               lambda i: [f"{var} = {int(i) + stmt.start};"])
        else:
            self.rolled_loop(label, str(stmt.start), str(stmt.stop), stmt.body,
                             lambda i: [f"{var} = {i};"])

    def while_loop(self, stmt: While) -> None:
        label = self.shader.fresh_label()
        counter = f"w_{label}"
        self.line(f"for (int {counter} = 0; {counter} < {int(stmt.max_iterations)}; "
                  f"++{counter}) {{")
        self.loops.append(_Loop("break;", "continue;"))
        self.depth += 1
        self.scopes.append({})
        self.text_scopes.append({})
        self.local, self.local_text = {}, {}
        cond = self.condition(stmt.cond)
        self.line(f"if (!{cond}) break;")
        self.block(stmt.body)
        self.scopes.pop()
        self.text_scopes.pop()
        self.depth -= 1
        self.loops.pop()
        self.line("}")

    # --------------------------------------------------------- expressions
    def is_pure(self, expr: Expr) -> bool:
        cached = self.pure.get(expr.id)
        if cached is None:
            if isinstance(expr, (VarRef, LightValue)):
                cached = False
            else:
                cached = all(self.is_pure(c) for c in expr.children())
            self.pure[expr.id] = cached
        return cached

    def is_uniform(self, expr: Expr) -> bool:
        """Built-ins of parameters and constants only: the same value on every
        sample (context built-ins and anything touching strings excluded)."""
        cached = self.uniform_nodes.get(expr.id)
        if cached is None:
            if isinstance(expr, (Const, Param)):
                cached = expr.type.kind != "string"
            elif isinstance(expr, Call):
                cached = (not BUILTINS[expr.op].context and expr.type.kind != "string"
                          and all(self.is_uniform(a) for a in expr.args))
            else:
                cached = False
            self.uniform_nodes[expr.id] = cached
        return cached

    def lookup(self, expr: Expr) -> str | None:
        """The GLSL code of an already available value, or None."""
        if not isinstance(expr, Call):
            return self.leaf(expr)
        if self.shader.fold_uniforms and self.is_uniform(expr):
            return self.shader.folded_value(self, expr)
        if expr.id in self.local:
            return self.local[expr.id]
        for scope in reversed(self.scopes):
            if expr.id in scope:
                return scope[expr.id]
        return None

    def value(self, root: Expr) -> str:
        """Emit the temporaries ``root`` needs; return its GLSL code."""
        if root.type.kind == "string":
            raise self.error("a string used as a value")
        stack: list[tuple[Expr, bool]] = [(root, False)]
        while stack:
            node, expanded = stack.pop()
            if isinstance(node, Call) and self.lookup(node) is not None:
                continue
            if not isinstance(node, Call):
                continue
            if expanded:
                self.emit_call(node)
                continue
            stack.append((node, True))
            for arg in reversed(node.args):
                if isinstance(arg, Call) and arg.type.kind != "string" \
                        and self.lookup(arg) is None:
                    stack.append((arg, False))
        code = self.lookup(root)
        assert code is not None
        return code

    def code(self, expr: Expr) -> str:
        code = self.lookup(expr)
        if code is None:
            code = self.value(expr)
        return code

    def emit_call(self, node: Call) -> None:
        code = self.shader.call_code(self, node)
        if node.type.kind == "string":
            return
        pure = self.is_pure(node)
        # Two IR nodes with the same GLSL text compute the same value (the
        # front-ends build a helper's maths once per call): share the temp -
        # across the block for pure code, within the statement otherwise.
        key = (glsl_type(node.type), code)
        name = self.local_text.get(key)
        if name is None and pure:
            name = next((scope[key] for scope in reversed(self.text_scopes) if key in scope),
                        None)
        if name is None:
            name = self.shader.fresh_temp()
            self.line(f"{key[0]} {name} = {code};")
            self.shader.ir_ops += 1
            (self.text_scopes[-1] if pure else self.local_text)[key] = name
        (self.scopes[-1] if pure else self.local)[node.id] = name

    def leaf(self, expr: Expr) -> str:
        if isinstance(expr, Const):
            return _literal(expr.value, expr.type)
        if isinstance(expr, Param):
            return self.shader.uniform(self, expr)
        if isinstance(expr, VarRef):
            return self.var_names[expr.var.id]
        if isinstance(expr, CacheRead):
            if self.role != "surface":
                raise self.error(f"CacheRead({expr.name!r}) in a light program")
            return self.shader.channel(expr.name, expr.type)
        if isinstance(expr, LightValue):
            if self.role != "surface" or not self.in_light_loop:
                raise self.error(f"light value {expr.name!r} outside a light loop")
            return self.shader.light_value(expr)
        if isinstance(expr, Global):
            if self.role != "light":
                raise self.error(f"Global({expr.name!r}) in a dynamic program (the compiler "
                                 "must turn it into CacheRead('global:...'))")
            return self.shader.light_global(expr)
        if isinstance(expr, PrimvarRead):
            raise self.error(f"PrimvarRead({expr.name!r}) (primvars are static: cache them)")
        raise self.error(f"expression {type(expr).__name__}")

    def string(self, expr: Expr) -> str:
        """A compile-time string: a constant or a string parameter's value."""
        if isinstance(expr, Const):
            return str(expr.value)
        if isinstance(expr, Param):
            return self.shader.string_param(self, expr)
        raise self.error("a string computed at run time")


# --------------------------------------------------------------------------
# The shader
# --------------------------------------------------------------------------

@dataclass
class _EnvEntry:
    index: int
    env: Any
    needed: set[str] = field(default_factory=set)


class _ShaderBuilder:
    """Collects declarations, uniforms, channels and resources while the
    bodies are emitted, then assembles the shader source."""

    def __init__(self, dynamic: Program, light: Any, layout: ChannelLayout, name: str,
                 services: Any, unroll_limit: int, fold_uniforms: bool):
        self.dynamic = dynamic
        self.light = light
        self.layout = layout
        self.name = name or dynamic.name
        self.services = services
        self.diagnostics: Diagnostics = getattr(services, "diagnostics", None) or Diagnostics()
        self.unroll_limit = int(unroll_limit)
        self.fold_uniforms = bool(fold_uniforms)
        self.folds: dict[tuple[str, int], str] = {}  # (role, node id) -> GLSL code
        self.folded: list[FoldedUniform] = []
        self.folded_ops = 0
        self.helpers: set[str] = {"finite"}
        self.uniforms: dict[str, UniformSpec] = {}
        self.light_uniforms: dict[str, UniformSpec] = {}
        self.samplers: dict[str, SamplerSpec] = {}
        self.constants: dict[str, str] = {}
        self.resources: dict[str, np.ndarray] = {}
        self.notes: list[str] = []
        # channel name -> (GLSL variable, GLSL type, initialiser, is a literal)
        self.channel_vars: dict[str, tuple[str, str, str, bool]] = {}
        self.float_textures: set[int] = set()
        self.int_textures: set[int] = set()
        self.channel_slots = 0
        self.ir_ops = 0
        self._temps = 0
        self._labels = 0
        self.ies: dict[str, tuple[str, str] | None] = {}
        self.envs: dict[str, _EnvEntry | None] = {}
        self.light_textures: dict[tuple, tuple[str, str]] = {}  # key -> (function, source)
        self.light_samples = max(1, int(light.samples)) if light is not None else 0
        self.unrolled_light = 0 < self.light_samples <= self.unroll_limit

    # ------------------------------------------------------------- naming
    def fresh_temp(self) -> str:
        self._temps += 1
        return f"t{self._temps}"

    def fresh_label(self) -> str:
        self._labels += 1
        return str(self._labels)

    # ----------------------------------------------------------- uniforms
    def _light_bindings(self) -> Mapping[str, Any]:
        return getattr(self.light, "bindings", {}) or {}

    def uniform(self, em: _BodyEmitter, param: Param) -> str:
        if param.type.kind == "string":
            raise em.error(f"string parameter {param.name!r} used as a value")
        if em.role == "light":
            table, prefix = self.light_uniforms, "u_light_"
            default = self._light_bindings().get(param.name, param.default)
        else:
            table, prefix = self.uniforms, "u_p_"
            default = param.default
        spec = table.get(param.name)
        if spec is None:
            existing = {s.glsl_name for s in table.values()}
            base = prefix + _identifier(param.name)
            glsl_name, n = base, 1
            while glsl_name in existing:
                glsl_name, n = f"{base}_{n}", n + 1
            spec = table[param.name] = UniformSpec(glsl_name, param.type, param.path, default)
        if spec.type != param.type:
            raise em.error(f"parameter {param.name!r} read as {spec.type} and {param.type}")
        return spec.glsl_name

    def folded_value(self, em: _BodyEmitter, node: Call) -> str:
        """A uniform sub-expression as a literal (constants only, evaluated
        now) or as a host-evaluated uniform."""
        key = (em.role, node.id)
        code = self.folds.get(key)
        if code is not None:
            return code
        leaves = [n for n in ir.walk_expression(node) if isinstance(n, Param)]
        self.folded_ops += sum(1 for n in ir.walk_expression(node) if isinstance(n, Call))
        if not leaves:
            code = _literal(evaluate_folded(node, {}), node.type)
        else:
            for param in leaves:  # the host needs their values: list them
                self.uniform(em, param)
            prefix = "u_light_fold" if em.role == "light" else "u_fold"
            code = f"{prefix}{len(self.folded)}"
            self.folded.append(FoldedUniform(code, node.type, node, em.role))
        self.folds[key] = code
        return code

    def string_param(self, em: _BodyEmitter, param: Param) -> str:
        if em.role == "light":
            value = self._light_bindings().get(param.name, param.default)
            key = f"light:{param.name}"
        else:
            value, key = param.default, param.name
        value = "" if value is None else str(value)
        self.constants[key] = value
        return value

    # ----------------------------------------------------------- channels
    def channel(self, name: str, t: IRType) -> str:
        """The file-scope variable holding channel ``name`` (read once)."""
        if name in self.channel_vars:
            var, gtype, _, _ = self.channel_vars[name]
            if gtype != glsl_type(t):
                raise GlslCodegenError(f"channel {name!r} read as {t} and as {gtype}")
            return var
        if name not in self.layout.channels:
            raise GlslCodegenError(f"{self.dynamic.source or self.dynamic.name}: channel "
                                   f"{name!r} is not in the channel layout")
        declared = self.layout.channels[name]
        if declared.type.width != t.width or (declared.pool == "int") != (t.kind != "float"):
            raise GlslCodegenError(f"channel {name!r} is {declared.type}, read as {t}")
        source = self._resolve(name)
        var = f"ch{len(self.channel_vars)}_{_identifier(name, 24)}"
        if source.literal is not None:
            # Constant over the frame (paper 3.4): inlined, the compiler folds it.
            self.channel_vars[name] = (var, glsl_type(t), _literal(source.literal, t), True)
        else:
            self.channel_vars[name] = (var, glsl_type(t), self._fetch(source, t), False)
        return var

    def _resolve(self, name: str) -> Channel:
        seen = set()
        channel = self.layout.channels[name]
        while channel.alias_of is not None:
            if channel.name in seen or channel.alias_of not in self.layout.channels:
                raise GlslCodegenError(f"channel {name!r}: broken alias chain")
            seen.add(channel.name)
            channel = self.layout.channels[channel.alias_of]
        return channel

    def _fetch(self, channel: Channel, t: IRType) -> str:
        """GLSL reading a stored channel's slots from the fetched texels."""
        self.channel_slots += channel.width
        comps = []
        for j in range(channel.width):
            slot = channel.offset + j
            tex, comp = divmod(slot, 4)
            (self.float_textures if channel.pool == "float" else self.int_textures).add(tex)
            comps.append((tex, "xyzw"[comp]))
        prefix = "ls_f" if channel.pool == "float" else "ls_i"
        groups: list[tuple[int, str]] = []
        for tex, comp in comps:  # consecutive slots of one texel share a swizzle
            if groups and groups[-1][0] == tex:
                groups[-1] = (tex, groups[-1][1] + comp)
            else:
                groups.append((tex, comp))
        parts = [f"{prefix}{tex}.{swizzle}" for tex, swizzle in groups]
        if channel.pool == "int":
            if t.kind == "bool":
                return f"({parts[0]} != 0u)"
            return f"int({parts[0]})"
        if t.width == 1 or (len(parts) == 1 and t.width <= 4):
            return parts[0]
        return f"{glsl_type(t)}({', '.join(parts)})"

    def light_global(self, expr: Global) -> str:
        if expr.name == "light_sample":
            return "ls_k"
        if expr.name == "light_sample_count":
            return "LS_K"
        if expr.name == "light_index":
            return "u_light_index"
        if expr.name not in ir.SURFACE_GLOBALS:
            raise GlslCodegenError(f"unknown light global {expr.name!r}")
        return self.channel(f"global:{expr.name}", ir.SURFACE_GLOBALS[expr.name])

    def light_value(self, expr: LightValue) -> str:
        if expr.name not in LIGHT_OUTPUTS:
            raise GlslCodegenError(f"unknown light value {expr.name!r}")
        return f"lv_{expr.name}"

    # ------------------------------------------------------------- outputs
    def set_output(self, em: _BodyEmitter, stmt: SetOutput) -> None:
        if em.role == "surface":
            if stmt.name != "Ci":
                return  # the preview needs Ci only; other outputs are dead here
            target = ir.COLOR
            name = "o_Ci"
        else:
            target = LIGHT_OUTPUTS.get(stmt.name)
            if target is None:
                return
            name = f"lo_{stmt.name}"
        if stmt.value.type.width != target.width:
            raise em.error(f"output {stmt.name} of type {stmt.value.type}")
        code = em.value(stmt.value)
        em.line(f"{name} = {_convert(code, stmt.value.type, 'float', target.width)};")

    # ------------------------------------------------------------ lights
    def light_loop(self, em: _BodyEmitter, stmt: Illuminance) -> None:
        if self.light is None:
            em.line("// light loop: no light bound (the light-independent term)")
            return
        em.line("if (ls_lit) {")
        em.depth += 1
        em.in_light_loop += 1
        call = "ls_light({k}, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);"
        label = self.fresh_label()
        if self.unrolled_light:
            em.unrolled_loop(label, self.light_samples, stmt.body,
                             lambda k: [call.format(k=k)])
        else:
            em.rolled_loop(label, "0", "LS_K", stmt.body, lambda k: [call.format(k=k)])
        em.in_light_loop -= 1
        em.depth -= 1
        em.line("}")

    # ----------------------------------------------------- built-in calls
    def call_code(self, em: _BodyEmitter, node: Call) -> str:
        op = node.op
        builtin = BUILTINS.get(op)
        if builtin is None:
            raise em.error(f"unknown built-in {op!r}")
        if builtin.context:
            return self.context_call(em, node)
        handler = _OPS.get(op)
        if handler is None:
            raise em.error(f"built-in {op!r}")
        return handler(self, em, node)

    def context_call(self, em: _BodyEmitter, node: Call) -> str:
        op, args = node.op, node.args
        if op in ("shadow", "shadow_dir"):
            # The hooks read the sample's visibility, which the preview's
            # visibility pass looks up at the sample's P: a query at any
            # other point has no value there.
            point = args[0]
            if not (isinstance(point, Global) and point.name == "P") and not (
                    isinstance(point, CacheRead) and point.name == "global:P"):
                raise em.error(f"{op}() at a point other than the shading point P (the "
                               "preview's shadow visibility is one value per sample)")
            self.helpers.add("shadow")
            hook = "ls_shadow_hook" if op == "shadow" else "ls_shadow_dir_hook"
            return (f"{hook}({_vec(em, args[0], 3)}, {_vec(em, args[1], 3)}, "
                    f"{_scalar(em, args[2], 'int')})")
        if op == "ies":
            file = em.string(args[0])
            fn = self._ies(file) if file else None
            if fn is None:
                return "1.0"
            self.helpers.add("atan2")
            return (f"{fn}({_vec(em, args[1], 3)}, {_scalar(em, args[2], 'float')}, "
                    f"{_scalar(em, args[3], 'bool')})")
        if op in ("environment", "environment_sample", "environment_pdf"):
            file = em.string(args[0])
            entry = self._environment(file) if file else None
            arg = _vec(em, args[1], 2 if op == "environment_sample" else 3)
            if entry is None:
                if op == "environment":
                    return "vec3(1.0)"
                if op == "environment_pdf":
                    return lib.glsl_float(1.0 / (4.0 * np.pi))
                self.helpers.add("uniform_env")
                return f"ls_env_uniform_sample({arg})"
            which = {"environment": "radiance", "environment_sample": "sample",
                     "environment_pdf": "pdf"}[op]
            entry.needed.add(which)
            self.helpers.update(("latlong", "constants"))
            return f"ls_env{entry.index}_{which}({arg})"
        if em.role != "light":
            raise em.error(f"renderer built-in {op!r} (the compiler forces it static)")
        if op == "texture_valid":
            file, space = em.string(args[0]), em.string(args[1])
            return "true" if self._texture(file, space) is not None else "false"
        if op == "texture":
            file, ws, wt, space = (em.string(args[i]) for i in (0, 2, 3, 4))
            fallback = _vec(em, args[5], 4)
            texture = self._texture(file, space)
            if texture is None:
                return fallback
            fn = self._light_texture(file, space, texture, ws, wt)
            return f"{fn}({_vec(em, args[1], 2)})"
        raise em.error(f"renderer built-in {op!r}")

    # ---------------------------------------------------------- resources
    def _ies(self, file: str) -> str | None:
        if file not in self.ies:
            profile = self.services.ies_profiles.get(file, self.diagnostics)
            if profile is None:
                self.ies[file] = None
            else:
                k = len([v for v in self.ies.values() if v is not None])
                sampler, fn = f"u_ies{k}", f"ls_ies{k}"
                source, table = lib.ies_function(fn, sampler, profile)
                self.samplers[sampler] = SamplerSpec(sampler, "ies", "sampler2D", file=file)
                self.resources[sampler] = table
                self.ies[file] = (fn, source)
        entry = self.ies[file]
        return None if entry is None else entry[0]

    def _environment(self, file: str) -> _EnvEntry | None:
        if file not in self.envs:
            env = self.services.environments.get(file, self.diagnostics)
            self.envs[file] = None if env is None else _EnvEntry(
                len([v for v in self.envs.values() if v is not None]), env)
        return self.envs[file]

    def _texture(self, file: str, space: str):
        if not file:
            return None
        return self.services.textures.get(file, space, self.diagnostics)

    def _light_texture(self, file: str, space: str, texture, wrap_s: str, wrap_t: str) -> str:
        modes = []
        for mode, meta in zip((wrap_s, wrap_t), texture.wrap_metadata):
            mode = (meta or "black") if mode == "useMetadata" else mode
            if mode not in ("black", "clamp", "repeat", "mirror"):
                raise GlslCodegenError(f"{file}: unknown wrap mode {mode!r}")
            modes.append(mode)
        key = (file, space, modes[0], modes[1])
        if key not in self.light_textures:
            k = len(self.light_textures)
            sampler, fn = f"u_ltex{k}", f"ls_ltex{k}"
            self.samplers[sampler] = SamplerSpec(sampler, "light_texture", "sampler2D", file=file)
            self.resources[sampler] = np.ascontiguousarray(texture.levels[0], np.float32)
            # The file's name, not its path: the source is the bake's, and
            # a shot moved with its bake must generate it again unchanged.
            source = (f"// Light texture {os.path.basename(file)!r}: level-0 bilinear, wrap "
                      f"{modes[0]}/{modes[1]} "
                      "(the light loop's lookups have no footprint).\n"
                      + lib.bilinear_function(fn, sampler, modes[0], modes[1]))
            self.light_textures[key] = (fn, source)
        return self.light_textures[key][0]

    def resource_sources(self) -> list[str]:
        out = [source for entry in self.ies.values() if entry is not None
               for source in (entry[1],)]
        for file, entry in self.envs.items():
            if entry is None or not entry.needed:
                continue
            prefix = f"ls_env{entry.index}"
            names = {}
            kinds = {"radiance": ("radiance",), "sample": ("pdf", "marginal", "conditional"),
                     "pdf": ("pdf",)}
            for which in sorted(entry.needed):  # a stable source: bakes compare it
                for part in kinds[which]:
                    names[part] = f"u_env{entry.index}_{part}"
            source, data = lib.environment_functions(prefix, names, entry.env, entry.needed)
            for part, sampler in names.items():
                self.samplers[sampler] = SamplerSpec(sampler, f"env_{part}", "sampler2D", file=file)
                self.resources[sampler] = data[part]
            out.append(source)
        out.extend(source for _, source in self.light_textures.values())
        return out


# --------------------------------------------------------------------------
# Built-in translations: (builder, emitter, call) -> GLSL expression
# --------------------------------------------------------------------------

def _kind_of(types: Iterable[IRType]) -> str:
    kinds = {t.kind for t in types}
    if "float" in kinds:
        return "float"
    return "int" if "int" in kinds else "bool"


def _arg(em: _BodyEmitter, node: Call, i: int, kind: str, width: int | None = None) -> str:
    a = node.args[i]
    width = a.type.width if width is None else width
    if a.type.width == 16 or width == 16:
        if a.type.width != width:
            raise em.error(f"{node.op} with a {a.type} argument")
        return em.code(a)
    return _convert(em.code(a), a.type, kind, width)


def _vec(em: _BodyEmitter, expr: Expr, width: int) -> str:
    if expr.type.width not in (1, width):
        raise em.error(f"a {expr.type} where width {width} is expected")
    return _convert(em.code(expr), expr.type, "float", width)


def _scalar(em: _BodyEmitter, expr: Expr, kind: str) -> str:
    if expr.type.width != 1:
        raise em.error(f"a {expr.type} where a scalar is expected")
    return _convert(em.code(expr), expr.type, kind, 1)


def _arith(symbol: str):
    def emit(sb: _ShaderBuilder, em: _BodyEmitter, node: Call) -> str:
        r = node.type
        if r.kind in ("int", "bool"):
            if symbol == "/":
                raise em.error("integer division (numpy divides ints to a float; convert "
                               "the operands with to_float)")
            return f"({_arg(em, node, 0, 'int', 1)} {symbol} {_arg(em, node, 1, 'int', 1)})"
        a, b = node.args
        if symbol == "*" and a.type.width == 16 and b.type.width == 16:
            return f"matrixCompMult({em.code(a)}, {em.code(b)})"
        if (a.type.width == 16) != (b.type.width == 16) and not (
                a.type.width == 1 or b.type.width == 1):
            raise em.error(f"{node.op} of {a.type} and {b.type}")
        return f"({_arg(em, node, 0, 'float')} {symbol} {_arg(em, node, 1, 'float')})"
    return emit


def _full(em: _BodyEmitter, node: Call, width: int | None = None) -> list[str]:
    """Every argument as a float of the result's width (numpy's lifting)."""
    width = node.type.width if width is None else width
    return [_arg(em, node, i, "float", width) for i in range(len(node.args))]


def _pow(sb: _ShaderBuilder, em: _BodyEmitter, node: Call) -> str:
    base, exponent = _full(em, node)
    e = node.args[1]
    if isinstance(e, Const) and np.all(np.asarray(e.value, np.float32) == 2.0):
        # _safe_pow(a, 2) is |a|^2 = a*a for every a; powf(x, 2) rounds like x*x.
        return f"({base} * {base})"
    sb.helpers.add("pow")
    return f"ls_pow({base}, {exponent})"


def _mod(sb, em, node) -> str:
    sb.helpers.add("mod")
    if node.type.kind == "int":
        return f"ls_mod({_arg(em, node, 0, 'int', 1)}, {_arg(em, node, 1, 'int', 1)})"
    a, b = _full(em, node)
    return f"ls_mod({a}, {b})"


def _compare(symbol: str):
    def emit(sb, em, node) -> str:
        if any(a.type.width != 1 for a in node.args):
            raise em.error(f"component-wise comparison {node.op} of "
                           f"{node.args[0].type} and {node.args[1].type}")
        kind = _kind_of(a.type for a in node.args)
        kind = "int" if kind == "bool" else kind
        return f"({_arg(em, node, 0, kind, 1)} {symbol} {_arg(em, node, 1, kind, 1)})"
    return emit


def _equality(symbol: str):
    def emit(sb, em, node) -> str:
        a, b = node.args
        if a.type.kind == "string" or b.type.kind == "string":
            if a.type.kind != b.type.kind:
                return "false" if symbol == "==" else "true"
            same = em.string(a) == em.string(b)
            return "true" if same == (symbol == "==") else "false"
        width = max(a.type.width, b.type.width)
        if width == 16:
            return f"({_arg(em, node, 0, 'float', 16)} {symbol} {_arg(em, node, 1, 'float', 16)})"
        kind = "float" if width > 1 else _kind_of((a.type, b.type))
        return f"({_arg(em, node, 0, kind, width)} {symbol} {_arg(em, node, 1, kind, width)})"
    return emit


def _logical(symbol: str):
    def emit(sb, em, node) -> str:
        return f"({_arg(em, node, 0, 'bool', 1)} {symbol} {_arg(em, node, 1, 'bool', 1)})"
    return emit


def _select(sb, em, node) -> str:
    cond = _scalar(em, node.args[0], "bool")
    r = node.type
    if r.kind == "string":
        raise em.error("select between strings")
    if r.width == 16:
        a, b = (_arg(em, node, i, "float", 16) for i in (1, 2))
    else:
        kind = r.kind if r.width == 1 else "float"
        a, b = (_arg(em, node, i, kind, r.width) for i in (1, 2))
    return f"({cond} ? {a} : {b})"


_UNARY = {
    "abs": "abs({x})", "sign": "sign({x})", "floor": "floor({x})", "ceil": "ceil({x})",
    "fract": "({x} - floor({x}))", "sqrt": "sqrt(max({x}, 0.0))", "exp": "exp({x})",
    "exp2": "exp2({x})", "log": "log(max({x}, 1e-30))", "log2": "log2(max({x}, 1e-30))",
    "sin": "sin({x})", "cos": "cos({x})", "tan": "tan({x})",
    "asin": "ls_asin(clamp({x}, -1.0, 1.0))", "acos": "ls_acos(clamp({x}, -1.0, 1.0))",
    "radians": "({x} * LS_RADIANS)", "degrees": "({x} * LS_DEGREES)",
}
_UNARY_HELPERS = {"asin": ("asin",), "acos": ("acos",), "radians": ("constants",),
                  "degrees": ("constants",)}


def _unary(op: str):
    def emit(sb, em, node) -> str:
        sb.helpers.update(_UNARY_HELPERS.get(op, ()))
        (x,) = _full(em, node)
        return _UNARY[op].format(x=x)
    return emit


def _atan2(sb, em, node) -> str:
    sb.helpers.add("atan2")
    return f"ls_atan2({_scalar(em, node.args[0], 'float')}, {_scalar(em, node.args[1], 'float')})"


def _minmax(fn: str):
    def emit(sb, em, node) -> str:
        a, b = _full(em, node)
        return f"{fn}({a}, {b})"
    return emit


def _clamp(sb, em, node) -> str:
    x, lo, hi = _full(em, node)
    return f"min(max({x}, {lo}), {hi})"


def _saturate(sb, em, node) -> str:
    t = node.args[0].type
    if t.kind == "float":
        return f"min(max({em.code(node.args[0])}, 0.0), 1.0)"
    if t.width == 1:
        return f"min(max({_arg(em, node, 0, 'int', 1)}, 0), 1)"
    raise em.error(f"saturate of {t}")


def _mix(sb, em, node) -> str:
    a, b = (_arg(em, node, i, "float", node.type.width) for i in (0, 1))
    s = _arg(em, node, 2, "float")
    # builtins "mix": a * (1 - s) + b * s, in that order.
    return f"({a} * (1.0 - {s}) + {b} * {s})"


def _step(sb, em, node) -> str:
    e, x = _full(em, node)
    return f"step({e}, {x})"


def _smoothstep(sb, em, node) -> str:
    sb.helpers.add("smoothstep")
    e0, e1, x = _full(em, node)
    return f"ls_smoothstep({e0}, {e1}, {x})"


def _same_width_vectors(em, node, count: int) -> list[str]:
    widths = {a.type.width for a in node.args[:count]}
    if len(widths) != 1 or widths.pop() not in (2, 3, 4):
        raise em.error(f"{node.op} of " + ", ".join(str(a.type) for a in node.args))
    return [em.code(a) for a in node.args[:count]]


def _dot(sb, em, node) -> str:
    sb.helpers.add("dot")
    a, b = _same_width_vectors(em, node, 2)
    return f"ls_dot({a}, {b})"


def _cross(sb, em, node) -> str:
    a, b = _same_width_vectors(em, node, 2)
    if node.args[0].type.width != 3:
        raise em.error("cross of non-triples")
    return f"cross({a}, {b})"


def _length(sb, em, node) -> str:
    sb.helpers.add("dot")
    (a,) = _same_width_vectors(em, node, 1)
    return f"sqrt(ls_dot({a}, {a}))"


def _normalize(sb, em, node) -> str:
    sb.helpers.add("normalize")
    (a,) = _same_width_vectors(em, node, 1)
    return f"ls_normalize({a})"


def _faceforward(sb, em, node) -> str:
    sb.helpers.add("dot")
    n, i, nref = _same_width_vectors(em, node, 3)
    return f"(ls_dot({nref}, {i}) < 0.0 ? {n} : -{n})"


def _reflect(sb, em, node) -> str:
    sb.helpers.add("dot")
    i, n = _same_width_vectors(em, node, 2)
    return f"({i} - 2.0 * ls_dot({n}, {i}) * {n})"


def _luminance(sb, em, node) -> str:
    sb.helpers.add("dot")
    c = _vec(em, node.args[0], 3)
    return f"ls_dot({c}, vec3(0.2126, 0.7152, 0.0722))"


def _component(sb, em, node) -> str:
    v, index = node.args
    if not isinstance(index, Const):
        raise em.error("component with a run-time index")
    i = int(np.asarray(index.value).reshape(-1)[0])
    if not 0 <= i < v.type.width or v.type.width == 1:
        raise em.error(f"component {i} of {v.type}")
    code = em.code(v)
    if v.type.width == 16:
        # Row-major M uploaded column-major is G = M^T: M[r][c] = G[r][c] read as column r.
        return f"{code}[{i // 4}][{i % 4}]"
    return f"{code}.{'xyzw'[i]}"


def _make(width: int):
    def emit(sb, em, node) -> str:
        if len(node.args) != width:
            raise em.error(f"{node.op} with {len(node.args)} arguments")
        parts = [_scalar(em, a, "float") for a in node.args]
        return f"vec{width}({', '.join(parts)})"
    return emit


def _to_triple(sb, em, node) -> str:
    return _vec(em, node.args[0], 3)


def _to_scalar(kind: str):
    def emit(sb, em, node) -> str:
        return _scalar(em, node.args[0], kind)
    return emit


def _swizzle(fields: str):
    def emit(sb, em, node) -> str:
        t = node.args[0].type
        if t.width < len(fields) or t.width > 4:
            raise em.error(f"{node.op} of {t}")
        return f"{em.code(node.args[0])}.{fields}"
    return emit


def _matrix(em, expr) -> str:
    if expr.type.width != 16:
        raise em.error(f"a {expr.type} where a matrix is expected")
    return em.code(expr)


def _transform_point(sb, em, node) -> str:
    # p @ M (row vectors, translation in the last row) is (G * vec4(p, 1)).xyz.
    return f"({_matrix(em, node.args[0])} * vec4({_vec(em, node.args[1], 3)}, 1.0)).xyz"


def _transform_vector(sb, em, node) -> str:
    return f"(mat3({_matrix(em, node.args[0])}) * {_vec(em, node.args[1], 3)})"


def _transform_normal(sb, em, node) -> str:
    # n @ inverse(A)^T is, with G3 = A^T, the row-vector product n * inverse(G3).
    return f"({_vec(em, node.args[1], 3)} * inverse(mat3({_matrix(em, node.args[0])})))"


def _matrix_inverse(sb, em, node) -> str:
    return f"inverse({_matrix(em, node.args[0])})"


def _hash(sb, em, node) -> str:
    sb.helpers.add("hash")
    return f"ls_hash({_scalar(em, node.args[0], 'int')}, {_scalar(em, node.args[1], 'int')})"


def _sample_2d(sb, em, node) -> str:
    sb.helpers.add("sample_2d")
    args = ", ".join(_scalar(em, a, "int") for a in node.args)
    return f"ls_sample_2d({args})"


def _finite_or_zero(sb, em, node) -> str:
    t = node.args[0].type
    if t.kind != "float":
        return em.code(node.args[0])  # integers are always finite
    if t.width == 16:
        raise em.error("finite_or_zero of a matrix")
    sb.helpers.add("finite")
    return f"ls_finite({em.code(node.args[0])})"


def _blackbody(sb, em, node) -> str:
    sb.helpers.add("blackbody")
    return f"ls_blackbody({_scalar(em, node.args[0], 'float')})"


def _mx_noise(function: str, snippet: str, widths: tuple[int, ...]):
    """A MaterialX noise built-in: ``function(p[, jitter, style, metric])``
    of glsl_library's ``snippet`` (overloaded on the position's width)."""
    def emit(sb, em, node) -> str:
        p = node.args[0]
        if p.type.width not in widths:
            raise em.error(f"{node.op} of a {p.type}")
        sb.helpers.add(snippet)
        args = [_vec(em, p, p.type.width)]
        if len(node.args) == 4:  # Worley: jitter, style, metric
            args += [_scalar(em, node.args[1], "float"), _scalar(em, node.args[2], "int"),
                     _scalar(em, node.args[3], "int")]
        return f"{function}({', '.join(args)})"
    return emit


_OPS = {
    "add": _arith("+"), "sub": _arith("-"), "mul": _arith("*"), "div": _arith("/"),
    "neg": lambda sb, em, node: f"(-{em.code(node.args[0])})",
    "pow": _pow, "mod": _mod,
    "lt": _compare("<"), "le": _compare("<="), "gt": _compare(">"), "ge": _compare(">="),
    "eq": _equality("=="), "ne": _equality("!="),
    "and": _logical("&&"), "or": _logical("||"),
    "not": lambda sb, em, node: f"(!{_scalar(em, node.args[0], 'bool')})",
    "select": _select,
    **{op: _unary(op) for op in _UNARY},
    "atan2": _atan2, "min": _minmax("min"), "max": _minmax("max"), "clamp": _clamp,
    "saturate": _saturate, "mix": _mix, "step": _step, "smoothstep": _smoothstep,
    "dot": _dot, "cross": _cross, "length": _length, "normalize": _normalize,
    "faceforward": _faceforward, "reflect": _reflect, "luminance": _luminance,
    "component": _component,
    "make_float2": _make(2), "make_float3": _make(3), "make_color": _make(3),
    "make_vector": _make(3), "make_point": _make(3), "make_normal": _make(3),
    "make_float4": _make(4),
    **{f"to_{t.name}": _to_triple for t in ir.TRIPLES},
    "to_float": _to_scalar("float"), "to_int": _to_scalar("int"),
    "xyz": _swizzle("xyz"), "xy": _swizzle("xy"),
    "transform_point": _transform_point, "transform_vector": _transform_vector,
    "transform_normal": _transform_normal, "matrix_inverse": _matrix_inverse,
    "hash": _hash, "sample_2d": _sample_2d, "blackbody": _blackbody,
    "finite_or_zero": _finite_or_zero,
    "mx_perlin_noise": _mx_noise("ls_mx_perlin", "mx_perlin", (2, 3)),
    "mx_perlin_noise3": _mx_noise("ls_mx_perlin3", "mx_perlin", (2, 3)),
    "mx_cell_noise": _mx_noise("ls_mx_cell_noise", "mx_cell", (1, 2, 3, 4)),
    "mx_cell_noise3": _mx_noise("ls_mx_cell_noise3", "mx_cell", (1, 2, 3, 4)),
    "mx_worley_noise": _mx_noise("ls_mx_worley", "mx_worley", (2, 3)),
    "mx_worley_noise2": _mx_noise("ls_mx_worley2", "mx_worley", (2, 3)),
    "mx_worley_noise3": _mx_noise("ls_mx_worley3", "mx_worley", (2, 3)),
}

SUPPORTED_BUILTINS = frozenset(_OPS) | {"shadow", "shadow_dir", "ies", "environment",
                                        "environment_sample", "environment_pdf",
                                        "texture", "texture_valid"}


# --------------------------------------------------------------------------
# Host evaluation of uniform sub-expressions
# --------------------------------------------------------------------------

# How a fragment finds its shading sample.  By default fragment (x, y) of
# the target shades sample y * u_width + x.  A host that shades a subset -
# the preview's refinement levels (paper 5.2) - compiles the same source with
# SAMPLE_LIST_DEFINE inserted after the #version line: fragment j of the
# rows from u_row0 on then shades the block row held by texel j of
# u_sample_list, and the channels are read at that row's texel of
# textures u_channel_width wide; the colour is scaled by u_output_scale (the
# host subtracts with -1 under additive blending: one blend state, so
# llvmpipe JIT-compiles one variant per shader).
SAMPLE_LIST_DEFINE = "#define LS_SAMPLE_LIST 1"
SAMPLE_LIST_UNIFORMS = [
    "#ifdef LS_SAMPLE_LIST",
    "uniform usampler2D u_sample_list;  // block rows to shade, u_width per row",
    "uniform int u_row0;                // first target row of this block's list",
    "uniform int u_channel_width;       // texels per row of the channel textures",
    "uniform float u_output_scale;      // -1 takes a contribution away (additive blending)",
    "ivec2 ls_sample_texel;             // the sample's texel, for per-sample host tables",
    "#endif",
]
SAMPLE_INDEXING = [
    "#ifdef LS_SAMPLE_LIST",
    "    ivec2 ls_frag = ivec2(gl_FragCoord.xy);",
    "    int ls_j = (ls_frag.y - u_row0) * u_width + ls_frag.x;",
    "    if (ls_j < 0 || ls_j >= u_count) discard;",
    "    int ls_row = int(texelFetch(u_sample_list, ivec2(ls_j % u_width, ls_j / u_width), 0).r);",
    "    ivec2 ls_texel = ivec2(ls_row % u_channel_width, ls_row / u_channel_width);",
    "    ls_sample_texel = ls_texel;",
    "#else",
    "    ivec2 ls_texel = ivec2(gl_FragCoord.xy);",
    "    if (ls_texel.y * u_width + ls_texel.x >= u_count) discard;",
    "#endif",
]


def with_sample_list(source: str) -> str:
    """``source`` compiled in sample-list mode (see SAMPLE_LIST_DEFINE)."""
    version, _, rest = source.partition("\n")
    return f"{version}\n{SAMPLE_LIST_DEFINE}\n{rest}"


def evaluate_folded(expr: Expr, bindings: Mapping[str, Any],
                    memo: dict[int, Any] | None = None) -> Any:
    """The value of a uniform sub-expression, computed exactly as the
    interpreter computes it (`Builtin.bind` on the parameter values, defaults
    from the `Param` nodes); ``memo`` shares common sub-expressions."""
    memo = {} if memo is None else memo
    stack: list[tuple[Expr, bool]] = [(expr, False)]
    with np.errstate(all="ignore"):
        while stack:
            node, expanded = stack.pop()
            if node.id in memo:
                continue
            if isinstance(node, Const):
                memo[node.id] = node.value
            elif isinstance(node, Param):
                memo[node.id] = np.asarray(bindings.get(node.name, node.default),
                                           dtype=ir.numpy_dtype(node.type))
            elif not isinstance(node, Call):
                raise GlslCodegenError(f"{type(node).__name__} in a folded expression")
            elif expanded:
                bound = BUILTINS[node.op].bind([a.type for a in node.args])
                memo[node.id] = bound([memo[a.id] for a in node.args])
            else:
                stack.append((node, True))
                stack.extend((a, False) for a in node.args if a.id not in memo)
    return memo[expr.id]


# --------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------

def generate_shader(dynamic: Program, light: Any, layout: ChannelLayout, *, name: str = "",
                    services: Any = None, unroll_limit: int = DEFAULT_UNROLL_LIMIT,
                    fold_uniforms: bool = True) -> GlslShader:
    """Translate a dynamic program (and one light, or none) to a fragment shader.

    ``light`` is a `LightProgram` (its ``program``, ``bindings`` and
    ``samples``) or None for the light-independent term.  ``services``
    (a `ShadingServices`, default a fresh one) loads the light's files - IES
    profiles, environment maps, light textures - whose presence and table
    sizes are compile-time facts.  Loops of at most ``unroll_limit``
    iterations (the light-sample loop included) are unrolled.  With
    ``fold_uniforms`` (the default) uniform sub-expressions are evaluated on
    the host (see `FoldedUniform`).
    """
    if services is None:
        from .shading_points import ShadingServices
        services = ShadingServices()
    requested = light
    if not dynamic.has_light_loop():
        light = None  # nothing would call the light: emit no light code at all
    if light is not None and "global:prim_id" not in layout.channels:
        raise GlslCodegenError("a program with a light loop needs the channel "
                               "'global:prim_id' (light linking)")
    sb = _ShaderBuilder(dynamic, light, layout, name, services, unroll_limit, fold_uniforms)

    main = _BodyEmitter(sb, dynamic, "surface")
    main.block(dynamic.body)
    light_fn: list[str] = []
    if light is not None:
        lp = light.program
        lem = _BodyEmitter(sb, lp, "light")
        lem.block(lp.body)
        light_fn = (["// The light, translated whole (paper 3.2.3): sample k of LS_K.",
                     "void ls_light(int ls_k, out vec3 lo_L, out vec3 lo_Cl, "
                     "out float lo_light_diffuse, out float lo_light_specular) {",
                     "    lo_L = vec3(0.0);", "    lo_Cl = vec3(0.0);",
                     "    lo_light_diffuse = 0.0;", "    lo_light_specular = 0.0;"]
                    + ["    " + d for d in lem.declarations()] + lem.lines + ["}"])
    uses_light_loop = light is not None
    linked_code = []
    if uses_light_loop:
        pid = sb.channel("global:prim_id", ir.INT)
        linked_code = [
            f"int ls_pid = {pid};",
            "bool ls_linked = !u_use_light_link || texelFetch(u_light_link, ivec2("
            "ls_pid % u_light_link_width, ls_pid / u_light_link_width), 0).r != 0u;"]
        sb.samplers["u_light_link"] = SamplerSpec("u_light_link", "light_link", "usampler2D")
    resource_sources = sb.resource_sources()

    for t in sorted(sb.float_textures):
        sb.samplers[f"u_ch_f{t}"] = SamplerSpec(f"u_ch_f{t}", "channel_float", "sampler2D", t)
    for t in sorted(sb.int_textures):
        sb.samplers[f"u_ch_i{t}"] = SamplerSpec(f"u_ch_i{t}", "channel_int", "usampler2D", t)

    header = [
        "#version 430 core",
        f"// Lightspeed dynamic shader: {sb.name}",
        # The light's type, not its path: every light of a variant shares
        # this source (one compiled program; a bake's stored copy matches).
        f"// surface {dynamic.source or dynamic.name}; light "
        + (f"of type {getattr(light, 'type', '?')}, {sb.light_samples} samples"
           if light is not None else "none (light-independent term)"),
        "layout(location = 0) out vec4 ls_color;",
        "uniform int u_count;   // shading samples",
        "uniform int u_width;   // texels per row of the channel textures and the target",
    ] + SAMPLE_LIST_UNIFORMS
    if light is not None:
        header += ["uniform int u_light_index;",
                   f"const int LS_K = {sb.light_samples};"]
    if uses_light_loop:
        header += ["uniform bool u_use_light_link;", "uniform int u_light_link_width;"]
    for table in (sb.uniforms, sb.light_uniforms):
        for pname, spec in table.items():
            header.append(f"uniform {glsl_type(spec.type)} {spec.glsl_name};  // {pname}")
    for fold in sb.folded:
        header.append(f"uniform {glsl_type(fold.type)} {fold.glsl_name};  // host-evaluated "
                      f"{fold.expr.op}(...) of {fold.role} parameters")
    for spec in sb.samplers.values():
        header.append(f"uniform {spec.glsl_type} {spec.name};")
    library = lib.library_source(sb.helpers)

    channel_decls, channel_inits = [], []
    for cname, (var, gtype, init, literal) in sb.channel_vars.items():
        if literal:
            channel_decls.append(f"const {gtype} {var} = {init};  // literal {cname}")
        else:
            channel_decls.append(f"{gtype} {var};  // {cname}")
            channel_inits.append(f"{var} = {init};")

    body = ["void main() {"] + SAMPLE_INDEXING
    body += [f"    vec4 ls_f{t} = texelFetch(u_ch_f{t}, ls_texel, 0);"
             for t in sorted(sb.float_textures)]
    body += [f"    uvec4 ls_i{t} = texelFetch(u_ch_i{t}, ls_texel, 0);"
             for t in sorted(sb.int_textures)]
    body += ["    " + line for line in channel_inits + linked_code]
    if "shadow" in sb.helpers:  # the sample's visibility, for every shadow hook
        body += ["#ifdef LS_SAMPLE_LIST", "    ls_visibility = ls_shadow_visibility();",
                 "#endif"]
    if light is not None:
        # One light's contribution is the surface lit minus the surface unlit
        # - the reference's per-light definition - so emission and ambient
        # terms, which every light variant's program also computes, cancel
        # instead of being summed once per light.
        body += ["    vec3 o_Ci = ls_linked ? ls_surface(true) - ls_surface(false) "
                 ": vec3(0.0);"]
    else:
        body += ["    vec3 o_Ci = ls_surface(false);"]
    body += ["#ifdef LS_SAMPLE_LIST",
             "    ls_color = vec4(ls_finite(o_Ci), ls_non_finite(o_Ci)) * u_output_scale;",
             "#else",
             "    ls_color = vec4(ls_finite(o_Ci), ls_non_finite(o_Ci));",
             "#endif", "}"]

    surface = ["// The surface; with ls_lit false its light loop is skipped (the unlit term).",
               "vec3 ls_surface(bool ls_lit) {"]
    if light is not None:
        surface += ["    vec3 lv_L = vec3(0.0);", "    vec3 lv_Cl = vec3(0.0);",
                    "    float lv_light_diffuse = 0.0;", "    float lv_light_specular = 0.0;"]
    surface += ["    vec3 o_Ci = vec3(0.0);"] + ["    " + d for d in main.declarations()]
    surface += main.lines + ["    return o_Ci;", "}"]

    sections = [
        "\n".join(header), library, "\n\n".join(resource_sources),
        "// Deep-framebuffer channels, read once per sample.\n" + "\n".join(channel_decls),
        "\n".join(light_fn), "\n".join(surface), "\n".join(body)]
    source = "\n\n".join(s for s in sections if s.strip()) + "\n"
    stats = ShaderStats(len(source.encode()), source.count("\n"), sb.ir_ops, sb.folded_ops,
                        sb.channel_slots, sb.light_samples, bool(sb.unrolled_light))
    return GlslShader(sb.name, source, dict(sb.uniforms), dict(sb.light_uniforms),
                      dict(sb.samplers), stats, sb.light_samples,
                      getattr(requested, "type", None) if requested is not None else None,
                      getattr(requested, "path", None) if requested is not None else None,
                      dict(sb.constants), dict(sb.resources), tuple(sb.folded), tuple(sb.notes))
