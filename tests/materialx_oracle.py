"""MaterialX's own GLSL as the oracle for the MaterialX value nodes we lower.

docs/architecture.md section 3.2, front-end 2: every MaterialX node
definition with value outputs is lowered into the shading IR once and runs
on both back-ends (the numpy interpreter, our GLSL).  This module checks that
lowering against an independent implementation - the GLSL MaterialX's own
generator (``MaterialXGenGlsl``) writes for the node, with the semantics of
the MaterialX specification - on random shading points.

1. *MaterialX side.*  A one-node document on the standard libraries: each
   non-uniform value input is connected from a ``geompropvalue`` reading a
   per-vertex attribute (booleans through ``convert`` from an integer one:
   MaterialX makes boolean geometric properties uniforms); uniform values,
   matrices and an image's ``default`` (its border colour) are one constant;
   string and enumerated inputs are set per *setting*; inputs with a default
   geometric property (``UV0``, ``Pobject``, ``Nworld``...) stay unconnected,
   so the generator reads its own vertex data.  The pixel shader shows a
   non-shader output as its colour (float ``(v, v, v, 1)``, vector2
   ``(x, y, 0, 1)``, triples ``(x, y, z, 1)``, four components as they are,
   integers and booleans as floats); a matrix44 output is multiplied by the
   basis vectors with ``transformmatrix`` (``mat * e_k`` is row k of
   MaterialX's row-major matrix, one draw each).  Our vertex shader feeds the
   ``VertexData`` block from a data texture (texel (member, point)) and puts
   point i at pixel i (GL_POINTS into RGBA32F).  ``u_worldMatrix`` and its
   inverse/transpose forms hold a random affine object transform, the view
   matrices are identity, ``u_time``/``u_frame``/``u_viewPosition`` fixed.
   File inputs read small random EXR textures uploaded and sampled as
   MaterialX's GL renderer does - ``fileTextureVerticalFlip`` (uv (0, 0) is
   the bottom-left corner), address modes as GL wrap modes, constant being
   clamp-to-border with the image's ``default`` (MaterialX's
   ``mapValueToColor``) - except that the sampler state is read from the
   document, through node-graph implementations down to their ``image``
   nodes (`image_bindings`; the renderer's uniform-name lookup misses those),
   and that closest filtering is nearest both ways, as the specification
   says (the renderer always magnifies bilinearly); linear and cubic are
   bilinear.  Points have no screen-space derivatives: every lookup is at
   level 0, on both sides.  A node MaterialX cannot generate inside a graph
   function (UsdPrimvarReader) is generated with its graph flattened.
2. *Our side.*  `PointContext`, a `LoweringContext` whose geometric methods
   (and ``object_to_world``) return `ir.CacheRead` channels of the same
   data; connected inputs are channels of the same random values, constant
   ones `ir.Const`, strings tokens.  `materialx_frontend.lower_node` lowers
   the node (resolving default geometric properties through the context; the
   registry's implementation for atomic definitions until the front-end
   exists); each output goes to ``Ci`` three components at a time, and the
   dynamic program runs on numpy (`interpreter.run_program`) and on our GLSL
   (`glsl_codegen` + `GpuEvaluator`, sharing the oracle's GL context).  A
   program that reads textures runs on numpy only: the texture built-in is a
   renderer call the specializing compiler keeps in the static half.
3. *Comparison.*  Each lane is held to ``atol + rtol * |mx|`` (`Tolerance`,
   per family) plus its *sensitivity*: MaterialX's shader also runs with
   every per-point float scaled by ``1 +- 2**-18`` (~32 float32 ulp) and -
   except for nodes that compare their operands (`STRICT_TIE_CATEGORIES`) -
   with each value moved by its own such amount, zeros included, which
   breaks ties; the largest change of MaterialX's output joins the lane's
   tolerance.  A smooth function adds its float32 conditioning; a lane on a
   discontinuity (floor of an integer, a noise cell edge, a zero
   denominator from equal operands) adds the jump and is in effect ignored.
   Integer and boolean inputs are never perturbed and exact values stay
   exact, so the special lanes of `PointData` (zeros, small integers, tied
   comparison operands) are held strictly where nothing rounds.  Not
   compared: lanes where MaterialX's value is not finite; lanes where its
   shader called a GLSL built-in outside the domain where GLSL defines it
   (see `GUARDED_BUILTINS`: the guards raise a flag read from a second
   colour attachment); and lanes where only our value is NaN/inf (our
   float32 met 0/0 at degenerate inputs, where GLSL's result is undefined) -
   at most `MAX_NON_FINITE_FRACTION` of them, more is a failure.  Integer
   and boolean outputs must match exactly.  MaterialX's conditionals compare
   as IEEE does, a NaN operand comparing false (`_COMPARISON`: the reading
   the library's hexagon graph is written for, which llvmpipe's optimizer
   does not keep).

Settings: the defaults, then each enumerated input's other values one at a
time (``extract``'s index over its components, ``texcoord``'s over two
sets, ``fromspace``/``tospace`` both ways); settings that only change a
uniform reuse the compiled MaterialX shader.  An implementation that raises
`UnsupportedError` for a setting excludes that setting (noted in the
result); for every setting, the definition.

API: `check_definition(name) -> DefinitionResult` (``status`` "pass",
"fail" or "skip", ``reason``, ``describe()``), with one shared `Oracle` (GL
context, MaterialX generator, caches); `value_definitions()`,
`exclusion_reason(definition)`, `check_all()`, `coverage_text(results)`,
`coverage_markdown(results)`, `write_coverage_markdown(results)`.  As a
script: ``python tests/materialx_oracle.py --table [--markdown]`` prints
the coverage table (and writes ``build/materialx_coverage.md``),
``--check ND_add_float ...`` each definition's detail.
"""
from __future__ import annotations

import argparse
import ctypes
import functools
import os
import re
import shutil
import sys
import tempfile
import time
import traceback
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from lightspeed.specialize import ir
from lightspeed.specialize.builtins import CONTEXT_BUILTINS
from lightspeed.specialize.channel_layout import ChannelLayout
from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.ir import (COLOR, FLOAT, INT, MATRIX, POINT, VECTOR, CacheRead, Call,
                                      Const, IRType, Program, call)
from lightspeed.specialize.ir_builder import ProgramBuilder
from lightspeed.specialize.materialx_library import (CLOSURE_TYPES, TOKEN_TYPES, VALUE_TYPES,
                                                     NodeDefinition, NodeInput,
                                                     all_node_definitions, library,
                                                     node_definition)
from lightspeed.specialize import materialx_nodes
from lightspeed.specialize.materialx_frontend import constant

__all__ = ["N_POINTS", "Tolerance", "OutputComparison", "DefinitionResult", "OracleError",
           "Oracle", "PointData", "PointContext", "oracle", "release_oracle",
           "check_definition", "check_all", "value_definitions", "exclusion_reason",
           "oracle_exclusion", "tolerance_for", "image_bindings", "guarded",
           "coverage_headline", "coverage_text", "coverage_markdown",
           "write_coverage_markdown", "main"]

# ---------------------------------------------------------------------------
# Fixed choices

N_POINTS = 512          # per definition; 32 x 16 pixels
GRID_WIDTH = 32
PERTURBATION = 2.0 ** -18  # relative input perturbation of the sensitivity runs
PRIMVAR_NAME = "mxtest_attr"   # what geompropvalue / UsdPrimvarReader read
BASIS_NAME = "mxtest_basis"    # the vector4 that reads a matrix44 output row by row
INPUT_PREFIX = "in_"           # geomprop name of a connected input: in_<input>
VIEW_POSITION = (0.25, -0.5, 6.0)
TIME = 1.75
FRAME = 42.0
MIN_COMPARED_FRACTION = 0.25   # fewer comparable lanes than this: the data is wrong
MAX_NON_FINITE_FRACTION = 0.05  # more lanes where only ours is NaN/inf: a failure
MAX_VARIANTS = 12
COVERAGE_MARKDOWN = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                 "build", "materialx_coverage.md")

# Inputs whose values only matter for image sequences and layered files: left
# at their defaults (MaterialX's GLSL passes them to functions that ignore them).
UNITERATED_INPUTS = frozenset({"framerange", "frameoffset", "frameendaction", "layer",
                               "layerx", "layery", "layerz", "note"})
# Uniform integer inputs iterated over more than their default, by category.
UNIFORM_INTEGER_CHOICES = {
    ("texcoord", "index"): (0, 1),
}
# Per-input value ranges for per-point data (low, high), by input name or by
# (category, input name); others use the default.  The guarded built-ins
# flag a whole lane, so a vector power or asin needs every component in the
# domain: their operands mostly stay inside it.
FLOAT_RANGES = {"which": (-0.75, 10.75), ("power", "in1"): (0.0, 3.0),
                ("asin", "in"): (-1.25, 1.25), ("acos", "in"): (-1.25, 1.25)}
INTEGER_RANGES = {"which": (-1, 12), "octaves": (0, 9), ("ramp", "num_intervals"): (1, 12),
                  ("ramp", "type"): (0, 5), ("ramp", "interpolation"): (0, 4)}
DEFAULT_FLOAT_RANGE = (-2.5, 2.5)
DEFAULT_INTEGER_RANGE = (-3, 9)
SPECIAL_FLOATS = np.array([0.0, 1.0, -1.0, 0.5, 2.0, -2.0], np.float32)
SPECIAL_INTEGERS = np.array([0, 1, -1, 2, 3], np.int64)
# Texture sizes of a definition's first, second, ... filename input (not
# square, not powers of two: a transposed or mis-scaled lookup shows).
TEXTURE_SIZES = ((13, 7), (9, 11), (7, 5), (11, 13))


# ---------------------------------------------------------------------------
# Tolerances

@dataclass(frozen=True)
class Tolerance:
    """Per-lane tolerance ``atol + rtol * |mx|`` (plus the lane's sensitivity)."""

    rtol: float
    atol: float
    why: str


EXACT = Tolerance(0.0, 0.0, "integer and boolean values are exact")
ALGEBRAIC = Tolerance(
    1e-4, 1e-5,
    "float32 arithmetic: both sides round each operation to 0.5 ulp but may order or "
    "fuse them differently (mix as a*(1-t)+b*t or a+t*(b-a), divisions as reciprocals); "
    "with operands up to ~3 the cancellation error is below 1e-5 absolute")
TRANSCENDENTAL = Tolerance(
    1e-4, 1e-5,
    "sin/cos/exp/log/pow/atan go through the driver on one side and numpy on the other "
    "(<= 3 ulp each on llvmpipe, pow as exp2(y log2 x) loses |y log2 x| ulp); the "
    "sensitivity term covers large arguments")
NOISE = Tolerance(
    1e-4, 2e-5,
    "the lattice hash is exact integer code; the gradient, fade and interpolation are "
    "~50 float32 operations on values of magnitude ~1, and fractal sums add octaves; "
    "cell boundaries are covered by the sensitivity term")
TEXTURE = Tolerance(
    1e-4, 1e-5,
    "llvmpipe filters RGBA32F textures with float weights (measured <= 4e-7 from a "
    "float64 bilinear lookup), but a coordinate computed in float32 (tiling, rotation) "
    "moves by a few ulp, times texel differences of ~1 over 1/13 of uv; texel edges "
    "under nearest filtering are covered by the sensitivity term")

TRANSCENDENTAL_CATEGORIES = frozenset({
    "sin", "cos", "tan", "asin", "acos", "atan2", "exp", "ln", "power", "safepower",
    "sqrt", "normalize", "magnitude", "distance", "rotate2d", "rotate3d", "hsvtorgb",
    "rgbtohsv", "hsvadjust", "blackbody", "artistic_ior", "colorcorrect", "contrast",
    "place2d", "facingratio", "viewdirection", "refract", "reflect"})
NOISE_CATEGORIES = frozenset({
    "noise2d", "noise3d", "fractal2d", "fractal3d", "cellnoise2d", "cellnoise3d",
    "worleynoise2d", "worleynoise3d", "unifiednoise2d", "unifiednoise3d", "flake2d",
    "flake3d", "randomfloat", "randomcolor"})


# Nodes that compare their operands: GLSL defines their result when the
# operands are equal, so tied lanes are held strictly.  Every other node's
# sensitivity also comes from runs that perturb each input value
# independently (breaking ties): equal operands elsewhere mostly mean a zero
# denominator or a degenerate step, whose NaN/inf intermediates GLSL leaves
# undefined (llvmpipe folds x * 0 to 0 whatever x is).
STRICT_TIE_CATEGORIES = frozenset({
    "ifgreater", "ifgreatereq", "ifequal", "switch", "and", "or", "not", "xor", "min", "max",
    "constant", "dot", "convert", "extract", "combine2", "combine3", "combine4",
    "separate2", "separate3", "separate4"})


def tolerance_for(definition: NodeDefinition, mx_type: str) -> Tolerance:
    """The tolerance family of one output of ``definition``."""
    if mx_type in ("integer", "boolean"):
        return EXACT
    if any(inp.mx_type == "filename" for inp in definition.inputs):
        return TEXTURE
    if definition.category in NOISE_CATEGORIES:
        return NOISE
    if definition.category in TRANSCENDENTAL_CATEGORIES:
        return TRANSCENDENTAL
    return ALGEBRAIC


# ---------------------------------------------------------------------------
# Which definitions, and which the oracle itself cannot check

def _value_outputs(definition: NodeDefinition) -> bool:
    return bool(definition.outputs) and not any(t in CLOSURE_TYPES
                                                for t in definition.outputs.values())


def value_definitions() -> list[NodeDefinition]:
    """Every library definition whose outputs are values (not closures or
    shaders: those are the closure tests' job), in library order."""
    return [d for d in all_node_definitions() if _value_outputs(d)]


def oracle_exclusion(definition: NodeDefinition) -> str | None:
    """Why the oracle itself cannot check ``definition`` (None if it can)."""
    for name, mx_type in definition.outputs.items():
        if mx_type in TOKEN_TYPES:
            return ("oracle: a string/filename output is a compile-time token, not a value "
                    "MaterialX's shader can show")
    return None


def exclusion_reason(definition: NodeDefinition) -> str | None:
    """Why ``definition`` is skipped: the project's own reason
    (`materialx_nodes.unsupported_reason`) first, then the oracle's."""
    support = _definition_support()
    reason = (support(definition.name) if support is not None
              else materialx_nodes.unsupported_reason(definition))
    if reason is not None:
        return reason
    reason = oracle_exclusion(definition)
    if reason is not None:
        return reason
    if definition.implementation == "nodegraph" and _lower_node() is None:
        return ("node-graph definition: needs materialx_frontend.lower_node "
                "(the front-end expands library graphs)")
    return None


@functools.lru_cache(maxsize=1)
def _frontend():
    """`materialx_frontend` (None until it exists)."""
    try:
        from lightspeed.specialize import materialx_frontend
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.endswith("materialx_frontend"):
            return None
        raise
    return materialx_frontend


def _lower_node():
    """`materialx_frontend.lower_node`: atomic definitions through the
    registry, node-graph ones expanded from the library graph."""
    return getattr(_frontend(), "lower_node", None)


def _definition_support():
    """`materialx_frontend.definition_support`: why a definition - or a node
    its library graph uses, recursively - cannot be lowered."""
    return getattr(_frontend(), "definition_support", None)


# ---------------------------------------------------------------------------
# Results

@dataclass
class OutputComparison:
    """One output of one setting on one back-end against MaterialX."""

    output: str
    backend: str            # "numpy" | "glsl"
    lanes: int              # lanes compared (MaterialX finite in some component)
    failing: int            # lanes outside tolerance
    worst: float            # largest |ours - mx| - tolerance over failing lanes (0 if none)
    example: str = ""       # the worst lane, for the message
    lane: int = -1          # its index
    singular: int = 0       # lanes skipped: ours NaN/inf, MaterialX finite

    @property
    def ok(self) -> bool:
        return self.failing == 0


@dataclass
class DefinitionResult:
    """What `check_definition` found for one definition."""

    name: str
    status: str                     # "pass" | "fail" | "skip"
    reason: str = ""                # skip reason, or the failure's summary
    settings: list[dict] = field(default_factory=list)
    comparisons: list[tuple[str, OutputComparison]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        return self.status == "pass"

    def describe(self) -> str:
        lines = [f"{self.name}: {self.status}" + (f" - {self.reason}" if self.reason else "")]
        for setting, comp in self.comparisons:
            mark = "ok  " if comp.ok else "FAIL"
            lines.append(f"  {mark} {setting or 'defaults'} {comp.output} [{comp.backend}] "
                         f"{comp.lanes} lanes, {comp.failing} failing"
                         + (f", {comp.singular} skipped (ours NaN/inf)" if comp.singular else "")
                         + (f", worst excess {comp.worst:.3g}: {comp.example}"
                            if comp.failing else ""))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


class OracleError(RuntimeError):
    """The oracle could not produce MaterialX's reference (not our failure)."""


# ---------------------------------------------------------------------------
# Random per-point data

def _unit(v: np.ndarray) -> np.ndarray:
    return (v / np.linalg.norm(v, axis=-1, keepdims=True)).astype(np.float32)


class PointData:
    """The random shading points of one definition: geometry, primvars and
    each connected input's values, as float32/int arrays, one row a point.

    Lanes 0..n/8 take special values (zeros, small integers, halves), lanes
    n/8..n/4 tie the comparison operands (``value2 = value1`` in the first
    half, ``in2 = in1`` in the second), the rest are uniform random."""

    def __init__(self, n: int, seed: int):
        self.n = n
        self.rng = np.random.default_rng(seed)
        rng = self.rng
        self.special = slice(0, n // 8)
        self.tied_values = slice(n // 8, 3 * n // 16)
        self.tied_ins = slice(3 * n // 16, n // 4)
        self.geometry: dict[str, np.ndarray] = {}
        for space in ("object", "world"):
            p = rng.uniform(-3.0, 3.0, (n, 3)).astype(np.float32)
            p[self.special] = self._specials((n // 8, 3))
            nrm = _unit(rng.normal(size=(n, 3)))
            t = rng.normal(size=(n, 3))
            t = _unit(t - np.sum(t * nrm, axis=1, keepdims=True) * nrm)
            self.geometry[f"position_{space}"] = p
            self.geometry[f"normal_{space}"] = nrm
            self.geometry[f"tangent_{space}"] = t
            self.geometry[f"bitangent_{space}"] = _unit(np.cross(nrm, t))
        self.texcoords: dict[int, np.ndarray] = {}
        self.color0 = rng.uniform(0.0, 1.0, (n, 4)).astype(np.float32)
        # The primvar geompropvalue reads holds values of the node's type:
        # floats, or integers (booleans: MaterialX's GLSL reads boolean
        # geometric properties as a uniform, so all points are true).
        self.primvar_float = self._floats(4, DEFAULT_FLOAT_RANGE)
        self.primvar_int: np.ndarray | None = None
        # Object-to-world transform, row-vector convention (the IR's): a
        # well-conditioned affine matrix on a 1/16 grid.
        m = np.eye(4)
        m[:3, :3] += np.round(rng.normal(0.0, 0.3, (3, 3)) * 16.0) / 16.0
        m[3, :3] = np.round(rng.uniform(-2.0, 2.0, 3) * 16.0) / 16.0
        self.object_to_world = m
        # MaterialX's view direction: normalize(Pworld - eye) in world space;
        # in object space it applies u_worldInverseTransposeMatrix (the GLSL
        # matrix (G^-1)^T, G = m^T, i.e. m^-1 acting on column vectors).
        view = (self.geometry["position_world"].astype(np.float64)
                - np.asarray(VIEW_POSITION, np.float64))
        self.geometry["view_world"] = _unit(view)
        self.geometry["view_object"] = _unit(view @ np.linalg.inv(m)[:3, :3].T)
        self.inputs: dict[str, np.ndarray] = {}

    def set_primvar_type(self, mx_type: str) -> None:
        if mx_type == "integer":
            self.primvar_int = self.rng.integers(*DEFAULT_INTEGER_RANGE, self.n).astype(np.int64)
        elif mx_type == "boolean":
            self.primvar_int = np.ones(self.n, np.int64)

    def _specials(self, shape) -> np.ndarray:
        return SPECIAL_FLOATS[self.rng.integers(0, SPECIAL_FLOATS.size, shape)]

    def _floats(self, width: int, bounds) -> np.ndarray:
        shape = (self.n,) if width == 1 else (self.n, width)
        v = self.rng.uniform(bounds[0], bounds[1], shape).astype(np.float32)
        v[self.special] = self._specials((self.n // 8,) + shape[1:])
        return v

    def texcoord(self, index: int) -> np.ndarray:
        """Texture coordinate set ``index`` as (n, 3); v up, outside [0, 1]
        too so that address modes matter."""
        if index not in self.texcoords:
            uv = self.rng.uniform(-0.5, 1.5, (self.n, 3)).astype(np.float32)
            uv[self.special] = self.rng.choice(np.array([0.0, 0.5, 1.0, 0.25], np.float32),
                                               (self.n // 8, 3))
            self.texcoords[index] = uv
        return self.texcoords[index]

    def make_input(self, inp: NodeInput, category: str = "") -> np.ndarray:
        """Per-point values for connected input ``inp`` (kept for ties)."""
        t = VALUE_TYPES[inp.mx_type]
        if t.kind == "bool":
            v = self.rng.random(self.n) < 0.5
        elif t.kind == "int":
            lo, hi = INTEGER_RANGES.get((category, inp.name),
                                        INTEGER_RANGES.get(inp.name, DEFAULT_INTEGER_RANGE))
            v = self.rng.integers(lo, hi, self.n).astype(np.int64)
            v[self.special] = SPECIAL_INTEGERS[self.rng.integers(0, SPECIAL_INTEGERS.size,
                                                                 self.n // 8)]
        else:
            v = self._floats(t.width, FLOAT_RANGES.get((category, inp.name),
                                                       FLOAT_RANGES.get(inp.name,
                                                                        DEFAULT_FLOAT_RANGE)))
        self.inputs[inp.name] = v
        return v

    def order(self) -> None:
        """Put bounds in order: ``<x>low <= <x>high`` and ``<x>min <= <x>max``
        in three lanes out of four (a reversed range is legal for remap, but
        undefined for GLSL's clamp), ``interval1 <= interval2 <= ...`` in all."""
        names = set(self.inputs)
        pairs = [(a, a[:-3] + "high") for a in names if a.endswith("low")]
        pairs += [(a, a[:-3] + "max") for a in names if a.endswith("min")]
        keep = self.rng.random(self.n) < 0.25
        for lo, hi in pairs:
            if hi not in names or self.inputs[lo].shape != self.inputs[hi].shape:
                continue
            a, b = self.inputs[lo], self.inputs[hi]
            if a.dtype.kind != "f":
                continue
            swap = (a > b) & (~keep if a.ndim == 1 else ~keep[:, None])
            a[swap], b[swap] = b[swap], a[swap].copy()
        sequence = sorted((int(m.group(1)), name) for name in names
                          for m in [re.fullmatch(r"interval(\d+)", name)] if m)
        if len(sequence) > 1 and all(self.inputs[n].ndim == 1 for _, n in sequence):
            stacked = np.sort(np.stack([self.inputs[n] for _, n in sequence], axis=1), axis=1)
            for k, (_, n) in enumerate(sequence):
                self.inputs[n][:] = stacked[:, k]

    def describe_lane(self, i: int) -> str:
        """The connected inputs of lane ``i``, for failure messages."""
        parts = [f"{k}={np.array2string(np.asarray(v[i]), precision=6)}"
                 for k, v in self.inputs.items()]
        return ", ".join(parts) if parts else "(geometry only)"

    def tie(self) -> None:
        """Copy the first operand of each comparison pair into the second in
        the tied lanes (leading components where the widths differ)."""
        for (a, b), lanes in ((("value1", "value2"), self.tied_values),
                              (("in1", "in2"), self.tied_ins)):
            if a not in self.inputs or b not in self.inputs:
                continue
            va, vb = self.inputs[a], self.inputs[b]
            if va.dtype != vb.dtype:
                continue
            a2, b2 = va.reshape(self.n, -1), vb.reshape(self.n, -1)  # views
            if a2.shape[1] == b2.shape[1] or a2.shape[1] == 1:
                b2[lanes] = a2[lanes]
            elif b2.shape[1] == 1:
                b2[lanes] = a2[lanes, :1]


# ---------------------------------------------------------------------------
# Our side: the lowering context over channels

def _space(space: str) -> str:
    return "object" if space in ("model", "object") else "world"


class PointContext:
    """A `materialx_nodes.LoweringContext` whose geometric data are
    deep-framebuffer channels (`ir.CacheRead`) holding the same random
    per-point values the MaterialX shader reads from its vertex data."""

    def __init__(self, b: ProgramBuilder, diagnostics: Diagnostics, points: PointData):
        self.b = b
        self.diagnostics = diagnostics
        self.points = points
        self.channels: dict[str, tuple[IRType, np.ndarray]] = {}
        self.unknown_primvars: list[str] = []

    def read(self, name: str, t: IRType, data: np.ndarray) -> CacheRead:
        self.channels[name] = (t, data)
        return CacheRead(name, t)

    def position(self, space: str) -> ir.Expr:
        s = _space(space)
        return self.read(f"geom:position:{s}", POINT, self.points.geometry[f"position_{s}"])

    def normal(self, space: str) -> ir.Expr:
        s = _space(space)
        return self.read(f"geom:normal:{s}", VECTOR, self.points.geometry[f"normal_{s}"])

    def tangent(self, space: str) -> ir.Expr:
        s = _space(space)
        return self.read(f"geom:tangent:{s}", VECTOR, self.points.geometry[f"tangent_{s}"])

    def bitangent(self, space: str) -> ir.Expr:
        s = _space(space)
        return self.read(f"geom:bitangent:{s}", VECTOR, self.points.geometry[f"bitangent_{s}"])

    def texcoord(self, index: int, type: IRType) -> ir.Expr:
        uv = self.points.texcoord(int(index))
        data = uv[:, 0] if type.width == 1 else uv[:, :type.width]
        return self.read(f"geom:texcoord{int(index)}:{type.name}", type, data)

    def primvar(self, name: str, type: IRType, fallback: ir.Expr) -> ir.Expr:
        if name == PRIMVAR_NAME:
            data = _primvar_data(self.points, type)
            return self.read(f"primvar:{name}:{type.name}", type, data)
        if name == "displayColor":  # MaterialX's color_0 rgb
            c = self.points.color0
            return self.read(f"geom:color0:{type.name}", type,
                             c[:, 0] if type.width == 1 else c[:, :type.width])
        if name == "displayOpacity" and type.width == 1:  # color_0's alpha
            return self.read(f"geom:opacity0:{type.name}", type, self.points.color0[:, 3])
        self.unknown_primvars.append(name)
        return fallback

    def view_direction(self, space: str) -> ir.Expr:
        s = _space(space)
        return self.read(f"geom:view:{s}", VECTOR, self.points.geometry[f"view_{s}"])

    def object_to_world(self) -> ir.Expr:
        """The object-to-world matrix (row-vector convention); MaterialX's
        shader gets the same as ``u_worldMatrix`` and its inverses."""
        flat = self.points.object_to_world.reshape(-1).astype(np.float32)
        return self.read("geom:object_to_world", MATRIX, np.tile(flat, (self.points.n, 1)))

    def time(self) -> ir.Expr:
        return self.read("geom:time", FLOAT, np.full(self.points.n, TIME, np.float32))

    def frame(self) -> ir.Expr:
        return self.read("geom:frame", FLOAT, np.full(self.points.n, FRAME, np.float32))


def _primvar_data(points: PointData, t: IRType) -> np.ndarray:
    """The test primvar as type ``t`` (an integer primvar read as floats
    converts, as primvar interpolation does)."""
    if points.primvar_int is not None:
        ints = points.primvar_int
        if t.kind == "int":
            return ints
        if t.kind == "bool":
            return ints != 0
        f = ints.astype(np.float32)
        return f if t.width == 1 else np.repeat(f[:, None], t.width, axis=1)
    if t.kind in ("int", "bool"):
        raise OracleError(f"an integer read of the float test primvar {PRIMVAR_NAME!r}")
    return points.primvar_float[:, 0] if t.width == 1 else points.primvar_float[:, :t.width]


GEOMPROP_RESOLUTION = {
    "UV0": lambda ctx, t: ctx.texcoord(0, t),
    "Pobject": lambda ctx, t: ctx.position("object"),
    "Pworld": lambda ctx, t: ctx.position("world"),
    "Nobject": lambda ctx, t: ctx.normal("object"),
    "Nworld": lambda ctx, t: ctx.normal("world"),
    "Tobject": lambda ctx, t: ctx.tangent("object"),
    "Tworld": lambda ctx, t: ctx.tangent("world"),
    "Bobject": lambda ctx, t: ctx.bitangent("object"),
    "Bworld": lambda ctx, t: ctx.bitangent("world"),
    "Vworld": lambda ctx, t: ctx.view_direction("world"),
}


# ---------------------------------------------------------------------------
# Image sampling state, from the document

SAMPLING_PROPERTIES = ("uaddressmode", "vaddressmode", "filtertype", "default")
ADDRESS_MODES = {"constant": 0, "black": 0, "clamp": 1, "periodic": 2, "repeat": 2, "mirror": 3}
FILTER_TYPES = {"closest": 0, "linear": 1, "cubic": 2}


@functools.lru_cache(maxsize=None)
def image_bindings(name: str) -> dict[str, dict[str, tuple[str, Any]]]:
    """For each filename input of definition ``name``: where the sampling
    state of the image lookup reading it comes from, per property of
    `SAMPLING_PROPERTIES` - ``("input", <input of name>)`` or ``("value",
    <value string>)`` - following node-graph implementations down to the
    ``image`` nodes.  (MaterialX's GL renderer finds the state by uniform
    name, ``<root>_uaddressmode``, which misses images inside graphs such as
    UsdUVTexture's; the oracle reads the document instead.)"""
    from lightspeed.specialize.materialx_library import definition_of_node, implementation_graph

    definition = node_definition(name)
    files = [i.name for i in definition.inputs if i.mx_type == "filename"]
    if not files:
        return {}
    if definition.implementation != "nodegraph":
        return {f: {p: ("input", p) for p in SAMPLING_PROPERTIES if definition.input(p)}
                for f in files}
    found: dict[str, dict[str, tuple[str, Any]]] = {}
    for node in implementation_graph(definition).getNodes():
        inner = definition_of_node(node)
        if inner is None:
            continue
        for inner_file, props in image_bindings(inner.name).items():
            file_input = node.getInput(inner_file)
            if file_input is None or not file_input.getInterfaceName():
                continue
            resolved = {}
            for prop, (kind, ref) in props.items():
                if kind == "value":
                    resolved[prop] = (kind, ref)
                    continue
                src = node.getInput(ref)
                if src is not None and src.getInterfaceName():
                    resolved[prop] = ("input", src.getInterfaceName())
                elif src is not None and src.getValueString():
                    resolved[prop] = ("value", src.getValueString())
                else:
                    declared = inner.input(ref)
                    value = declared.default if declared is not None else None
                    resolved[prop] = ("value", None if value is None
                                      else _mx_value_string(value, declared.mx_type))
            found.setdefault(file_input.getInterfaceName(), resolved)
    return found


def _border_inputs(definition: NodeDefinition) -> set[str]:
    """Inputs that become an image's ``default`` - its border colour in
    constant address mode, which the GL sampler takes once per draw, so the
    oracle gives them one value for all points."""
    return {ref for props in image_bindings(definition.name).values()
            for prop, (kind, ref) in props.items() if prop == "default" and kind == "input"}


# ---------------------------------------------------------------------------
# Settings: what each non-per-point input is set to

@dataclass(frozen=True)
class InputPlan:
    """How one input of the node is fed: "varying" (per-point attribute),
    "geometric" (left to its default geometric property), "constant" (one
    value: uniform values, matrices, an image's default), "token" (string
    and filename inputs)."""

    name: str
    role: str
    mx_type: str


def _plan(definition: NodeDefinition) -> list[InputPlan]:
    border = _border_inputs(definition)
    plans = []
    for inp in definition.inputs:
        if inp.mx_type in TOKEN_TYPES:
            role = "token"
        elif inp.default_geomprop:
            role = "geometric"
        elif inp.uniform or inp.mx_type in ("matrix44", "matrix33") or inp.name in border:
            role = "constant"
        else:
            role = "varying"
        plans.append(InputPlan(inp.name, role, inp.mx_type))
    return plans


def _grid_value(rng: np.random.Generator, width: int, lo=-2.0, hi=2.0) -> tuple:
    """Random values on a 1/16 grid: exact in float32 and in the six decimals
    MaterialX writes into uniform initializers."""
    return tuple(float(v) for v in np.round(rng.uniform(lo, hi, width) * 16.0) / 16.0)


def _constant_value(inp: NodeInput, rng: np.random.Generator) -> Any:
    """The one value of a constant (non-per-point) input."""
    t = inp.mx_type
    if t in ("matrix44", "matrix33"):
        size = 4 if t == "matrix44" else 3
        m = np.eye(size) * 2.0 + np.round(rng.normal(0.0, 0.5, (size, size)) * 16.0) / 16.0
        return tuple(float(v) for v in m.reshape(-1))
    if t in ("integer", "boolean"):
        return inp.default if inp.default is not None else (0 if t == "integer" else False)
    width = VALUE_TYPES[t].width
    # A border colour (a non-uniform input made constant) stays in [0, 1].
    value = _grid_value(rng, width, 0.0, 1.0) if not inp.uniform else _grid_value(rng, width)
    return value[0] if width == 1 else value


def _settings(definition: NodeDefinition) -> list[dict[str, Any]]:
    """The token/uniform settings to check: the defaults, then each
    enumerated input's other values one at a time."""
    base: dict[str, Any] = {}
    variations: list[dict[str, Any]] = []
    for inp in definition.inputs:
        if inp.name in UNITERATED_INPUTS:
            continue
        if inp.mx_type == "filename":
            continue
        if inp.mx_type == "string":
            if inp.name == "geomprop" or inp.name == "varname":
                base[inp.name] = PRIMVAR_NAME
            elif inp.enum:
                default = inp.default if inp.default in inp.enum else inp.enum[0]
                base[inp.name] = default
                variations += [{inp.name: v} for v in inp.enum if v != default]
            elif inp.name in ("fromspace", "tospace"):
                base[inp.name] = inp.default or ""
            continue
        if inp.uniform and inp.mx_type == "integer":
            choices = UNIFORM_INTEGER_CHOICES.get((definition.category, inp.name))
            if definition.category == "extract" and inp.name == "index":
                # components (rows of a matrix: vector4 of a matrix44)
                whole = _mx_width(definition.input("in").mx_type)
                choices = tuple(range(whole // _mx_width(definition.output_type)))
            if inp.enum:  # integer enumerations: the value is the index
                choices = tuple(range(len(inp.enum)))
            if choices:
                default = inp.default if inp.default in choices else choices[0]
                base[inp.name] = default
                variations += [{inp.name: v} for v in choices if v != default]
    if any(i.name == "fromspace" for i in definition.inputs):
        variations += [{"fromspace": "object", "tospace": "world"},
                       {"fromspace": "world", "tospace": "object"}]
    settings = [base] + [{**base, **v} for v in variations]
    return settings[:MAX_VARIANTS]


def _setting_label(setting: dict, base: dict) -> str:
    changed = {k: v for k, v in setting.items() if base.get(k) != v}
    return ", ".join(f"{k}={v}" for k, v in changed.items())


# ---------------------------------------------------------------------------
# The MaterialX side

def _mx_value_string(value: Any, mx_type: str) -> str:
    if isinstance(value, str):
        return value
    if mx_type == "boolean":
        return "true" if value else "false"
    if mx_type == "integer":
        return str(int(value))
    if isinstance(value, (tuple, list)):
        return ", ".join(f"{float(v):.9g}" for v in value)
    return f"{float(value):.9g}"


_VD_BLOCK = re.compile(r"\bin\s+VertexData\s*\{(.*?)\}\s*vd\s*;", re.S)
_VD_MEMBER = re.compile(r"(flat\s+)?(\w+)\s+(\w+)\s*;")
_UNIFORM = re.compile(r"^uniform\s+(\w+)\s+(\w+)\s*(=[^;]*)?;", re.M)
_GLSL_WIDTH = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4, "int": 1}
IDENTITY = tuple(float(v) for v in np.eye(4).reshape(-1))


@dataclass
class MxShader:
    """One generated MaterialX pixel shader compiled with our vertex shader."""

    source: str
    program: Any
    vao: Any
    members: list[tuple[bool, str, str]]    # (flat, glsl type, name)
    data: Any                               # RGBA32F texture: texel (member, point)
    int_data: Any                           # RGBA32I texture: texel (member, point)
    # Per setting (the program is shared by settings that differ in uniforms only):
    uniform_values: dict[str, Any] = field(default_factory=dict)  # public uniform -> value
    # sampler -> (u address mode, v address mode, filter type, border RGBA)
    sampling: dict[str, tuple] = field(default_factory=dict)
    file_of: dict[str, tuple] = field(default_factory=dict)  # sampler -> (path, texels, texture)

    def release(self) -> None:
        self.data.release()
        self.int_data.release()
        self.vao.release()
        self.program.release()


def _vertex_shader(members: Sequence[tuple[bool, str, str]], grid_width: int) -> str:
    """Feeds ``vd.<member>`` from texel (k, i) of a data texture - member k
    of point i; floats in ``u_vdata``, integers in ``u_vidata`` (attributes
    would cap the members at GL's 16) - and puts point i at the centre of
    pixel (i % W, i / W)."""
    lines = ["#version 400", f"const int W = {grid_width};", "uniform int u_rows;",
             "uniform sampler2D u_vdata;", "uniform isampler2D u_vidata;"]
    if members:
        lines.append("out VertexData {")
        lines += [f"    {'flat ' if flat else ''}{t} {name};" for flat, t, name in members]
        lines.append("} vd;")
    lines += ["void main() {", "    int i = gl_VertexID;"]
    for k, (_, t, name) in enumerate(members):
        swizzle = "xyzw"[:_GLSL_WIDTH[t]]
        sampler = "u_vidata" if t == "int" else "u_vdata"
        lines.append(f"    vd.{name} = texelFetch({sampler}, ivec2({k}, i), 0).{swizzle};")
    lines += ["    gl_Position = vec4(float(2 * (i % W) + 1) / float(W) - 1.0,",
              "                       float(2 * (i / W) + 1) / float(u_rows) - 1.0, 0.0, 1.0);",
              "}"]
    return "\n".join(lines)


def _normalized_source(source: str) -> str:
    """The source with uniform initializers removed: two settings whose
    shaders differ only there share a compiled program."""
    return _UNIFORM.sub(lambda m: f"uniform {m.group(1)} {m.group(2)};", source)


# GLSL leaves some built-ins undefined on part of their domain (pow of a
# negative base or of 0 with a non-positive exponent, asin/acos beyond
# [-1, 1], atan(0, 0), clamp with min > max, smoothstep with edge0 >= edge1,
# a texture lookup at a NaN or infinite coordinate)
# and llvmpipe returns some finite value there; such a lane has no reference
# value.  MaterialX's source is compiled with these calls routed through
# guards that raise a per-fragment flag (written to a second colour
# attachment) where the arguments leave the defined domain; flagged lanes
# are not compared.  (A NaN marker would not survive: NIR folds x * 0 to 0
# and texture lookups at NaN coordinates return texels.)  llvmpipe's asin
# and acos are polynomial fits off by up to 4e-4; the guards compute them
# from atan (3e-6), so the comparison tests MaterialX's maths, not the
# driver's.  smoothstep(e, e, x) - MaterialX's anti-aliased steps at a point,
# which has no screen-space derivatives - is the step it tends to, flagged
# at x == e.
GUARDED_BUILTINS = ("pow", "asin", "acos", "atan", "clamp", "smoothstep", "texture")
_GUARDED = re.compile(r"(?<![\w.])(" + "|".join(GUARDED_BUILTINS) + r")(?!\w)")
# The conditionals' inline code ``(value1 > value2) ? in1 : in2`` (``>=``,
# ``==`` likewise) compares values a graph computed; where one is NaN -
# sqrt of a negative number inside the library's hexagon graph, whose
# "inside" test is ``sqrt(s) > 0`` - GLSL defines neither the NaN nor the
# comparison, and NIR rewrites comparisons as if NaN did not exist (in
# tiledhexagons' shader max(0, [NaN > 0 ? 0 : 1]) came out 0, and 1 with the
# same graph flattened).  The comparisons go through guards that pin IEEE's
# answer - false for a NaN operand, through an exact isnan NIR keeps - the
# reading the hexagon graph is written for (its "inside" is NaN > 0 being
# false), which hardware gives and our numpy interpreter follows.
_COMPARISON = re.compile(r"\((\w+) (>=|>|==) (\w+)\) \?")
_COMPARISON_GUARD = {">": "gt", ">=": "ge", "==": "eq"}
_MAIN = re.compile(r"\bvoid\s+main\s*\(\s*\)")
_PIXEL_OUTPUT = re.compile(r"^out\s+vec4\s+(\w+)\s*;", re.M)


def _guard_source() -> str:
    lines = ["bool mxo_undefined = false;",
             "layout(location = 1) out vec4 mxo_flag;",
             "float mxo_pow(float x, float y) {",
             "    if (x < 0.0 || (x == 0.0 && y <= 0.0)) mxo_undefined = true;",
             "    return pow(x, y); }",
             "float mxo_asin(float x) {",
             "    if (abs(x) > 1.0) mxo_undefined = true;",
             "    return atan(x, sqrt(max((1.0 - x) * (1.0 + x), 0.0))); }",
             "float mxo_acos(float x) {",
             "    if (abs(x) > 1.0) mxo_undefined = true;",
             "    return atan(sqrt(max((1.0 - x) * (1.0 + x), 0.0)), x); }",
             "float mxo_atan(float y, float x) {",
             "    if (x == 0.0 && y == 0.0) mxo_undefined = true;",
             "    return atan(y, x); }",
             "float mxo_atan(float y_over_x) { return atan(y_over_x); }",
             "float mxo_clamp(float x, float lo, float hi) {",
             "    if (lo > hi) mxo_undefined = true;",
             "    return clamp(x, lo, hi); }",
             "int mxo_clamp(int x, int lo, int hi) {",
             "    if (lo > hi) mxo_undefined = true;",
             "    return clamp(x, lo, hi); }",
             # A lookup at a NaN or infinite coordinate (a zero tiling or
             # size upstream) has no defined result either.
             "vec4 mxo_texture(sampler2D s, vec2 uv) {",
             "    if (any(isnan(uv)) || any(isinf(uv))) mxo_undefined = true;",
             "    return texture(s, uv); }",
             "float mxo_smoothstep(float e0, float e1, float x) {",
             "    if (e0 > e1 || (e0 == e1 && x == e0)) mxo_undefined = true;",
             "    return e0 >= e1 ? (x > e0 ? 1.0 : 0.0) : smoothstep(e0, e1, x); }"]
    for op, name in ((">", "gt"), (">=", "ge"), ("==", "eq")):
        lines += [f"bool mxo_{name}(float a, float b) {{",
                  f"    return !(isnan(a) || isnan(b)) && a {op} b; }}",
                  f"bool mxo_{name}(int a, int b) {{ return a {op} b; }}"]
    lines.append("bool mxo_eq(bool a, bool b) { return a == b; }")
    for n in (2, 3, 4):
        v, iv = f"vec{n}", f"ivec{n}"
        comps = "xyzw"[:n]

        def each(kind: str, expr: str) -> str:
            return f"{kind}(" + ", ".join(expr.format(c=c) for c in comps) + ")"

        lines += [
            f"{v} mxo_pow({v} x, {v} y) {{ return {each(v, 'mxo_pow(x.{c}, y.{c})')}; }}",
            f"{v} mxo_asin({v} x) {{ return {each(v, 'mxo_asin(x.{c})')}; }}",
            f"{v} mxo_acos({v} x) {{ return {each(v, 'mxo_acos(x.{c})')}; }}",
            f"{v} mxo_atan({v} y, {v} x) {{ return {each(v, 'mxo_atan(y.{c}, x.{c})')}; }}",
            f"{v} mxo_atan({v} y_over_x) {{ return atan(y_over_x); }}",
            f"{v} mxo_clamp({v} x, {v} lo, {v} hi) "
            f"{{ return {each(v, 'mxo_clamp(x.{c}, lo.{c}, hi.{c})')}; }}",
            f"{v} mxo_clamp({v} x, float lo, float hi) "
            f"{{ return {each(v, 'mxo_clamp(x.{c}, lo, hi)')}; }}",
            f"{iv} mxo_clamp({iv} x, {iv} lo, {iv} hi) "
            f"{{ return {each(iv, 'mxo_clamp(x.{c}, lo.{c}, hi.{c})')}; }}",
            f"{iv} mxo_clamp({iv} x, int lo, int hi) "
            f"{{ return {each(iv, 'mxo_clamp(x.{c}, lo, hi)')}; }}",
            f"{v} mxo_smoothstep({v} e0, {v} e1, {v} x) "
            f"{{ return {each(v, 'mxo_smoothstep(e0.{c}, e1.{c}, x.{c})')}; }}",
            f"{v} mxo_smoothstep(float e0, float e1, {v} x) "
            f"{{ return {each(v, 'mxo_smoothstep(e0, e1, x.{c})')}; }}"]
    return "\n".join(lines) + "\n"


_GUARDS = _guard_source()


def guarded(source: str) -> str:
    """MaterialX's pixel shader with the `GUARDED_BUILTINS` routed through
    the domain guards and the guards' flag written to colour attachment 1."""
    body = _GUARDED.sub(lambda m: "mxo_" + m.group(1), source)
    body = _COMPARISON.sub(lambda m: f"(mxo_{_COMPARISON_GUARD[m.group(2)]}"
                                     f"({m.group(1)}, {m.group(3)})) ?", body)
    body = _PIXEL_OUTPUT.sub(lambda m: f"layout(location = 0) out vec4 {m.group(1)};", body)
    body = _MAIN.sub("void mxo_main()", body)
    first, _, rest = body.partition("\n")
    return (first + "\n" + _GUARDS + rest
            + "\nvoid main() {\n    mxo_main();\n"
            "    mxo_flag = vec4(mxo_undefined ? 1.0 : 0.0, 0.0, 0.0, 1.0);\n}\n")


def _world_matrices(m: np.ndarray) -> dict[str, tuple]:
    """MaterialX's object-transform uniforms for the IR matrix ``m``
    (row-vector convention, p' = p m).  The GLSL matrix is G = m^T (column
    vectors); moderngl uploads a flat tuple column by column, so G uploads
    as ``m``'s own row-major flattening."""
    inv = np.linalg.inv(m)

    def upload(glsl: np.ndarray) -> tuple:
        return tuple(float(v) for v in glsl.T.reshape(-1))

    g, g_inv = m.T, inv.T
    return {"u_worldMatrix": upload(g), "u_worldInverseMatrix": upload(g_inv),
            "u_worldTransposeMatrix": upload(g.T),
            "u_worldInverseTransposeMatrix": upload(g_inv.T)}


class _GL:
    """The few GL entry points moderngl does not expose (wrap modes other
    than repeat/clamp, border colours), through EGL's loader."""

    TEXTURE_2D = 0x0DE1
    WRAP_S, WRAP_T = 0x2802, 0x2803
    BORDER_COLOR = 0x1004
    MODES = (0x812D, 0x812F, 0x2901, 0x8370)  # border, edge, repeat, mirrored (MaterialX order)

    def __init__(self):
        egl = ctypes.CDLL("libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]

        def fn(name, *args):
            address = egl.eglGetProcAddress(name.encode())
            if not address:
                raise OracleError(f"EGL has no {name}")
            return ctypes.CFUNCTYPE(None, *args)(address)

        self.bind = fn("glBindTexture", ctypes.c_uint, ctypes.c_uint)
        self.parameteri = fn("glTexParameteri", ctypes.c_uint, ctypes.c_uint, ctypes.c_int)
        self.parameterfv = fn("glTexParameterfv", ctypes.c_uint, ctypes.c_uint,
                              ctypes.POINTER(ctypes.c_float))

    def sampling(self, texture: Any, uaddress: int, vaddress: int, border: Sequence[float]):
        self.bind(self.TEXTURE_2D, texture.glo)
        for axis, mode in ((self.WRAP_S, uaddress), (self.WRAP_T, vaddress)):
            self.parameteri(self.TEXTURE_2D, axis,
                            self.MODES[mode] if 0 <= mode < 4 else self.MODES[2])
        colour = (ctypes.c_float * 4)(*[float(c) for c in border])
        self.parameterfv(self.TEXTURE_2D, self.BORDER_COLOR, colour)
        self.bind(self.TEXTURE_2D, 0)


def _port_value(port: Any) -> Any:
    value = port.getValue()
    if value is None:
        return None
    data = value.getData()
    if isinstance(data, (bool, int, float, str)):
        return data
    try:
        return tuple(float(v) for v in data.asTuple())
    except AttributeError:
        return None


def _sampling_state(definition: NodeDefinition, props: dict, setting: dict,
                    constants: dict) -> tuple[int, int, int, tuple]:
    """(u mode, v mode, filter type, border RGBA) of one image lookup, the
    node's settings substituted into `image_bindings`."""
    def value(prop: str) -> Any:
        kind, ref = props.get(prop, ("value", None))
        if kind == "value":
            return ref
        if ref in setting:
            return setting[ref]
        if ref in constants:
            return constants[ref]
        declared = definition.input(ref)
        return None if declared is None else declared.default

    def index(v: Any, table: dict, default: int) -> int:
        if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            return int(v)
        return table.get(str(v).strip(), default) if v is not None else default

    border = value("default")
    if isinstance(border, str):
        border = tuple(float(x) for x in border.split(","))
    flat = [float(x) for x in np.atleast_1d(np.asarray(border if border is not None else 0.0,
                                                       np.float64))]
    # MaterialX's mapValueToColor: float (f, 0, 0, 1), vector2 (x, y, 0, 1),
    # three components (x, y, z, 1), four as they are.
    rgba = tuple((flat + [0.0, 0.0, 0.0])[:3] + [1.0]) if len(flat) < 4 else tuple(flat[:4])
    return (index(value("uaddressmode"), ADDRESS_MODES, 2),
            index(value("vaddressmode"), ADDRESS_MODES, 2),
            index(value("filtertype"), FILTER_TYPES, 1), rgba)


# ---------------------------------------------------------------------------
# The oracle

def _outputs_of(definition: NodeDefinition) -> list[tuple[str, str]]:
    return [(name, t) for name, t in definition.outputs.items()]


# An IR value as scalar float expressions (booleans as 0/1), as the GLSL
# back-end's tests show any width through Ci.
from test_glsl_backend import components as _components  # noqa: E402


def _mx_width(mx_type: str) -> int:
    return {"matrix44": 16, "matrix33": 9}.get(mx_type) or VALUE_TYPES[mx_type].width


class Oracle:
    """MaterialX's generator, one GL context for its shaders and our
    `GpuEvaluator`, the texture files and the caches shared by every check."""

    def __init__(self, points: int = N_POINTS, ctx: Any = None):
        import MaterialX as mx
        import MaterialX.PyMaterialXGenGlsl as mx_gen_glsl
        import MaterialX.PyMaterialXGenShader as mx_gen_shader
        import moderngl

        from lightspeed.specialize.gpu_evaluator import GpuEvaluator
        from lightspeed.specialize.shading_points import ShadingServices

        self.mx, self.mx_gen_shader, self.moderngl = mx, mx_gen_shader, moderngl
        self.points = int(points)
        self.rows = -(-self.points // GRID_WIDTH)
        self.generator = mx_gen_glsl.GlslShaderGenerator.create()
        self.gen_context = mx_gen_shader.GenContext(self.generator)
        self.gen_context.registerSourceCodeSearchPath(mx.getDefaultDataSearchPath())
        options = self.gen_context.getOptions()
        options.fileTextureVerticalFlip = True   # what MaterialX's GL renderer sets
        options.shaderInterfaceType = mx_gen_shader.SHADER_INTERFACE_COMPLETE
        self.ctx = ctx if ctx is not None else moderngl.create_context(
            standalone=True, backend="egl", require=430)
        self.gpu = GpuEvaluator(ctx=self.ctx)
        self.gl = _GL()
        self.target = self.ctx.texture((GRID_WIDTH, self.rows), 4, dtype="f4")
        self.flags = self.ctx.texture((GRID_WIDTH, self.rows), 4, dtype="f4")
        self.fbo = self.ctx.framebuffer(color_attachments=[self.target, self.flags])
        self.services = ShadingServices()
        self.texture_dir = tempfile.mkdtemp(prefix="mx_oracle_")
        self.textures: dict[str, tuple[str, np.ndarray, Any]] = {}
        self.mx_programs: dict[str, MxShader] = {}
        self.our_programs: dict[str, Any] = {}
        self.results: dict[str, DefinitionResult] = {}
        self.timings: dict[str, float] = defaultdict(float)

    # ---------------------------------------------------------- lifetime
    def release(self) -> None:
        for shader in self.mx_programs.values():
            shader.release()
        self.mx_programs.clear()
        for compiled in self.our_programs.values():
            compiled.release()
        self.our_programs.clear()
        for _, _, tex in self.textures.values():
            tex.release()
        self.textures.clear()
        self.fbo.release()
        self.target.release()
        self.flags.release()
        self.gpu.release()
        self.ctx.release()
        shutil.rmtree(self.texture_dir, ignore_errors=True)

    # ---------------------------------------------------------- textures
    def texture(self, slot: int) -> tuple[str, np.ndarray, Any]:
        """Random texture ``slot`` (an EXR file, its RGBA float32 texels with
        row 0 the top row, and the GL texture uploaded in file row order)."""
        key = f"tex{slot}"
        if key not in self.textures:
            import OpenEXR

            w, h = TEXTURE_SIZES[slot % len(TEXTURE_SIZES)]
            rng = np.random.default_rng(1000 + slot)
            texels = rng.uniform(0.0, 1.0, (h, w, 4)).astype(np.float32)
            path = os.path.join(self.texture_dir, f"oracle_{slot}.exr")
            OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION,
                          "type": OpenEXR.scanlineimage}, {"RGBA": texels}).write(path)
            tex = self.ctx.texture((w, h), 4, texels.tobytes(), dtype="f4")
            self.textures[key] = (path, texels, tex)
        return self.textures[key]

    # ---------------------------------------------------------- checking
    def check(self, definition: NodeDefinition | str) -> DefinitionResult:
        """Check one definition on every setting (see the module docstring)."""
        if isinstance(definition, str):
            found = node_definition(definition)
            if found is None:
                raise KeyError(f"no MaterialX definition {definition!r}")
            definition = found
        start = time.perf_counter()
        reason = exclusion_reason(definition)
        if reason is not None:
            result = DefinitionResult(definition.name, "skip", reason)
        else:
            try:
                result = self._check(definition)
            except OracleError as exc:
                result = DefinitionResult(definition.name, "skip", f"oracle: {exc}")
        result.seconds = time.perf_counter() - start
        self.results[definition.name] = result
        return result

    def _check(self, definition: NodeDefinition) -> DefinitionResult:
        from lightspeed.specialize.diagnostics import UnsupportedError

        result = DefinitionResult(definition.name, "pass")
        seed = zlib.crc32(definition.name.encode())
        plans = _plan(definition)
        settings = _settings(definition)
        result.settings = settings
        points = PointData(self.points, seed)
        if any(p.name in ("geomprop", "varname") for p in plans):
            points.set_primvar_type(definition.output_type)
        for plan in plans:
            if plan.role == "varying":
                points.make_input(definition.input(plan.name), definition.category)
        points.tie()
        points.order()
        rng = np.random.default_rng(seed + 1)
        constants = {p.name: _constant_value(definition.input(p.name), rng)
                     for p in plans if p.role == "constant"}
        files = {}
        for slot, inp in enumerate(i for i in definition.inputs if i.mx_type == "filename"):
            files[inp.name] = self.texture(slot)
        excluded = []
        for setting in settings:
            label = _setting_label(setting, settings[0]) or "defaults"
            mx_out = self._materialx(definition, plans, setting, constants, files, points)
            try:
                ours, non_finite = self._ours(definition, plans, setting, constants, files,
                                              points, result)
            except UnsupportedError as exc:
                # The implementation declines this setting, saying why: an
                # exclusion of the setting, reported with the definition.
                message = str(exc).removeprefix(f"/oracle/{definition.name}: ")
                excluded.append(message)
                result.notes.append(f"{label}: excluded by the implementation: {message}")
                continue
            except Exception as exc:  # the implementation (or our back-ends) failed
                result.status = "fail"
                result.reason = (f"{label}: lowering/running failed: "
                                 f"{type(exc).__name__}: {exc}")
                result.notes.append(traceback.format_exc(limit=6))
                return result
            for backend, values in ours.items():
                for name, mx_type in _outputs_of(definition):
                    comp = _compare(name, backend, values.get(name), mx_out[name],
                                    tolerance_for(definition, mx_type), mx_type,
                                    non_finite[name])
                    if not comp.ok and comp.lane >= 0:
                        comp.example += f"; inputs {points.describe_lane(comp.lane)}"
                    result.comparisons.append((label, comp))
        failing = [(label, c) for label, c in result.comparisons if not c.ok]
        if failing:
            result.status = "fail"
            label, comp = failing[0]
            result.reason = (f"{len(failing)} comparison(s) off; first: {label} output "
                             f"{comp.output} [{comp.backend}] {comp.failing}/{comp.lanes} "
                             f"lanes, {comp.example}")
        elif len(excluded) == len(settings):
            result.status = "skip"
            result.reason = f"the implementation excludes it: {excluded[0]}"
        return result

    # ---------------------------------------------------------- MaterialX
    def _document(self, definition: NodeDefinition, plans, setting, constants, files,
                  output: str, mx_type: str, flatten: bool = False):
        """The one-node document (see the module docstring).  With
        ``flatten`` the nodes sit in a node graph whose library graphs are
        flattened into it: MaterialX's generator cannot bind an interface
        string (UsdPrimvarReader's ``varname`` as its geompropvalue's
        ``geomprop``) inside a graph function, but can once inlined."""
        mx = self.mx
        doc = mx.createDocument()
        doc.setDataLibrary(library())
        box = doc.addNodeGraph("oracle") if flatten else doc
        nodedef = library().getNodeDef(definition.name)
        node = box.addNodeInstance(nodedef, "n1")
        node.setNodeDefString(definition.name)
        for plan in plans:
            if plan.role == "varying":
                if plan.mx_type == "boolean":
                    reader = box.addNode("geompropvalue", f"gp_{plan.name}", "integer")
                    reader.setInputValue("geomprop", INPUT_PREFIX + plan.name)
                    source = box.addNode("convert", f"cv_{plan.name}", "boolean")
                    source.addInput("in", "integer").setConnectedNode(reader)
                else:
                    source = box.addNode("geompropvalue", f"gp_{plan.name}", plan.mx_type)
                    source.setInputValue("geomprop", INPUT_PREFIX + plan.name)
                node.addInput(plan.name, plan.mx_type).setConnectedNode(source)
            elif plan.role == "constant":
                value = setting.get(plan.name, constants[plan.name])
                node.addInput(plan.name, plan.mx_type).setValueString(
                    _mx_value_string(value, plan.mx_type))
            elif plan.role == "token":
                if plan.mx_type == "filename":
                    node.addInput(plan.name, "filename").setValueString(files[plan.name][0])
                elif plan.name in setting:
                    node.addInput(plan.name, "string").setValueString(str(setting[plan.name]))
        multi = len(definition.outputs) > 1
        if mx_type in ("matrix44", "matrix33"):
            row_type = "vector4" if mx_type == "matrix44" else "vector3"
            basis = box.addNode("geompropvalue", "gp_basis", row_type)
            basis.setInputValue("geomprop", BASIS_NAME)
            mul = box.addNode("transformmatrix", "rows", row_type)
            mul.setNodeDefString("ND_transformmatrix_vector4" if mx_type == "matrix44"
                                 else "ND_transformmatrix_vector3")
            mul.addInput("in", row_type).setConnectedNode(basis)
            mat = mul.addInput("mat", mx_type)
            mat.setConnectedNode(node)
            if multi:
                mat.setOutputString(output)
            out = box.addOutput("out", row_type)
            out.setConnectedNode(mul)
        else:
            out = box.addOutput("out", mx_type)
            out.setConnectedNode(node)
            if multi:
                out.setOutputString(output)
        if flatten:
            box.flattenSubgraphs()
        return doc, out

    def _mx_shader(self, definition, plans, setting, constants, files, output, mx_type):
        start = time.perf_counter()
        doc, out = self._document(definition, plans, setting, constants, files, output, mx_type)
        try:
            shader = self.generator.generate("oracle", out, self.gen_context)
        except Exception as exc:
            if files:  # flattening renames the node whose samplers we bind
                raise OracleError(f"MaterialX's GLSL generator failed: {exc}") from None
            doc, out = self._document(definition, plans, setting, constants, files, output,
                                      mx_type, flatten=True)
            try:
                shader = self.generator.generate("oracle", out, self.gen_context)
            except Exception as exc2:
                raise OracleError(f"MaterialX's GLSL generator failed: {exc} "
                                  f"(and with its graph flattened: {exc2})") from None
        source = shader.getSourceCode(self.mx_gen_shader.PIXEL_STAGE)
        self.timings["mx generate"] += time.perf_counter() - start
        stage = shader.getStage(self.mx_gen_shader.PIXEL_STAGE)
        block = stage.getUniformBlock(self.mx_gen_shader.HW_PUBLIC_UNIFORMS)
        values = {}
        kinds = {}
        for i in range(block.size()):
            port = block[i]
            values[port.getVariable()] = port
            kinds[port.getVariable()] = port.getType().getName()
        key = _normalized_source(source)
        compiled = self.mx_programs.get(key)
        if compiled is None:
            compiled = self._compile_mx(source)
            self.mx_programs[key] = compiled
        compiled.uniform_values = {name: _port_value(port) for name, port in values.items()
                                   if kinds[name] != "filename"}
        compiled.sampling, compiled.file_of = {}, {}
        bindings = image_bindings(definition.name)
        for sampler in (name for name in values if kinds[name] == "filename"):
            input_name = sampler[len("n1_"):] if sampler.startswith("n1_") else None
            if input_name not in files:
                raise OracleError(f"sampler {sampler} belongs to no file input of the node")
            compiled.file_of[sampler] = files[input_name]
            compiled.sampling[sampler] = _sampling_state(
                definition, bindings.get(input_name, {}), setting, constants)
        return compiled

    def _compile_mx(self, source: str) -> MxShader:
        start = time.perf_counter()
        block = _VD_BLOCK.search(source)
        members = [(bool(f), t, n) for f, t, n in _VD_MEMBER.findall(block.group(1))] \
            if block else []
        vertex = _vertex_shader(members, GRID_WIDTH)
        try:
            program = self.ctx.program(vertex_shader=vertex, fragment_shader=guarded(source))
        except self.moderngl.Error as exc:
            raise OracleError(f"MaterialX's GLSL does not compile: {str(exc)[:300]}") from None
        for _, t, name in members:
            if t not in _GLSL_WIDTH:
                raise OracleError(f"vertex data {name} of type {t}")
        width = max(1, len(members))
        data = self.ctx.texture((width, self.points), 4, dtype="f4")
        int_data = self.ctx.texture((width, self.points), 4, dtype="i4")
        for tex in (data, int_data):
            tex.filter = (self.moderngl.NEAREST, self.moderngl.NEAREST)
        vao = self.ctx.vertex_array(program, [])
        self.timings["mx compile"] += time.perf_counter() - start
        return MxShader(source, program, vao, members, data, int_data)

    def _vertex_data(self, name: str, glsl_type: str, points: PointData, scale: Any,
                     basis: int) -> np.ndarray:
        """The per-point values of vertex-data member ``name``."""
        width = _GLSL_WIDTH[glsl_type]
        geometry = {"positionObject": "position_object", "positionWorld": "position_world",
                    "normalObject": "normal_object", "normalWorld": "normal_world",
                    "tangentObject": "tangent_object", "tangentWorld": "tangent_world",
                    "bitangentObject": "bitangent_object", "bitangentWorld": "bitangent_world"}
        if name in geometry:
            data = points.geometry[geometry[name]]
        elif name.startswith("texcoord_"):
            data = points.texcoord(int(name.split("_")[1]))[:, :width]
        elif name == "color_0":
            data = points.color0[:, :width]
        elif name == "i_geomprop_" + BASIS_NAME:
            data = np.zeros((points.n, width), np.float32)
            data[:, basis] = 1.0
            return data
        elif name == "i_geomprop_" + PRIMVAR_NAME:
            kind = IRType("p", width, "int" if glsl_type == "int" else "float")
            data = _primvar_data(points, kind)
        elif name.startswith("i_geomprop_" + INPUT_PREFIX):
            data = points.inputs[name[len("i_geomprop_" + INPUT_PREFIX):]]
        else:
            raise OracleError(f"MaterialX's shader reads vertex data {name!r} the oracle "
                              "does not provide")
        if glsl_type == "int":
            return np.asarray(data).astype(np.int32).reshape(points.n, 1)
        data = np.asarray(data, np.float32).reshape(points.n, width)
        if isinstance(scale, str):
            # "split<k>": each value moves by its own amount, zeros too, so
            # values that were equal no longer are.
            rng = np.random.default_rng(zlib.crc32(f"{scale}:{name}".encode()))
            step = PERTURBATION * rng.uniform(-1.0, 1.0, data.shape)
            return (data + step * np.maximum(np.abs(data), 2.0 ** -10)).astype(np.float32)
        return data * np.float32(scale) if scale != 1.0 else data

    def _draw(self, shader: MxShader, points: PointData, scale: float, basis: int) -> np.ndarray:
        width = max(1, len(shader.members))
        floats = np.zeros((points.n, width, 4), np.float32)
        ints = np.zeros((points.n, width, 4), np.int32)
        for k, (_, t, name) in enumerate(shader.members):
            values = self._vertex_data(name, t, points, scale, basis)
            (ints if t == "int" else floats)[:, k, :values.shape[1]] = values
        shader.data.write(floats.tobytes())
        shader.int_data.write(ints.tobytes())
        program = shader.program
        for name, value in shader.uniform_values.items():
            if name in program and value is not None and not isinstance(value, str):
                program[name].value = value
        for uname, value in (("u_viewPosition", VIEW_POSITION), ("u_time", TIME),
                             ("u_frame", FRAME), ("u_rows", self.rows)):
            if uname in program:
                program[uname].value = value
        matrices = _world_matrices(points.object_to_world)
        for m in _UNIFORM.finditer(shader.source):
            gtype, uname, init = m.groups()
            if gtype == "mat4" and uname in program and (uname in matrices or init is None):
                program[uname].value = matrices.get(uname, IDENTITY)
        if f"u_geomprop_{PRIMVAR_NAME}" in program:  # a boolean geometric property
            program[f"u_geomprop_{PRIMVAR_NAME}"].value = True
        unit = 0
        for sampler, tex in (("u_vdata", shader.data), ("u_vidata", shader.int_data)):
            if sampler in program:
                tex.use(unit)
                program[sampler].value = unit
                unit += 1
        for sampler, (_, _, tex) in shader.file_of.items():
            if sampler not in program:
                continue
            umode, vmode, filtertype, border = shader.sampling[sampler]
            # closest is nearest both ways (MaterialX's renderer always
            # magnifies bilinearly); linear and cubic are bilinear.
            filt = self.moderngl.NEAREST if filtertype == 0 else self.moderngl.LINEAR
            tex.filter = (filt, filt)
            self.gl.sampling(tex, umode, vmode, border)
            tex.use(unit)
            program[sampler].value = unit
            unit += 1
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        shader.vao.render(self.moderngl.POINTS, vertices=points.n)
        value = np.frombuffer(self.fbo.read(components=4, dtype="f4", attachment=0),
                              np.float32).reshape(-1, 4)[:points.n]
        flag = np.frombuffer(self.fbo.read(components=4, dtype="f4", attachment=1),
                             np.float32).reshape(-1, 4)[:points.n, 0]
        # A lane whose computation left a built-in's defined domain reads NaN.
        return np.where(flag[:, None] != 0.0, np.nan, value).astype(np.float32)

    def _materialx(self, definition, plans, setting, constants, files, points):
        """MaterialX's value of every output: {output: (base, sensitivity)}
        with base (n, width) and sensitivity (n, width)."""
        out = {}
        for name, mx_type in _outputs_of(definition):
            shader = self._mx_shader(definition, plans, setting, constants, files, name, mx_type)
            start = time.perf_counter()
            scales: list[Any] = [1.0, 1.0 + PERTURBATION, 1.0 - PERTURBATION]
            if definition.category not in STRICT_TIE_CATEGORIES:
                scales += ["split0", "split1"]
            runs = []
            for scale in scales:
                if mx_type in ("matrix44", "matrix33"):
                    size = 4 if mx_type == "matrix44" else 3
                    rows = [self._draw(shader, points, scale, k)[:, :size] for k in range(size)]
                    runs.append(np.concatenate(rows, axis=1))
                else:
                    runs.append(self._draw(shader, points, scale, 0)[:, :_mx_width(mx_type)])
            self.timings["mx draw"] += time.perf_counter() - start
            base = runs[0]
            with np.errstate(invalid="ignore", over="ignore"):
                sens = np.max([np.abs(r - base) for r in runs[1:]], axis=0)
            out[name] = (base, np.where(np.isfinite(sens), sens, np.inf))
        return out

    # ---------------------------------------------------------- our side
    def _lower(self, definition, plans, setting, constants, files, points, diagnostics):
        b = ProgramBuilder(f"mxtest:{definition.name}", "surface", source=definition.name)
        ctx = PointContext(b, diagnostics, points)
        inputs: dict[str, Any] = {}
        tokens: dict[str, str] = {}
        lower = _lower_node()
        for plan in plans:
            inp = definition.input(plan.name)
            t = VALUE_TYPES.get(plan.mx_type)
            if plan.role == "varying":
                inputs[plan.name] = ctx.read(f"in:{plan.name}", t, points.inputs[plan.name])
            elif plan.role == "geometric" and lower is None:
                # lower_node resolves default geometric properties itself
                # (through this context), as it does in a material.
                inputs[plan.name] = GEOMPROP_RESOLUTION[inp.default_geomprop](ctx, t)
            elif plan.role == "constant":
                value = setting.get(plan.name, constants[plan.name])
                # The front-end's constants (a matrix33 is embedded in a MATRIX).
                inputs[plan.name] = constant(value, t) if plan.mx_type == "matrix33" \
                    else Const(value, t)
            elif plan.mx_type == "filename":
                tokens[plan.name] = files[plan.name][0]
            else:
                value = setting.get(plan.name, inp.default)
                tokens[plan.name] = "" if value is None else str(value)
        path = f"/oracle/{definition.name}"
        authored = frozenset(inputs) | frozenset(tokens)
        if lower is not None:
            outputs = lower(ctx, definition, inputs, tokens, path=path, authored=authored)
        else:
            impl = materialx_nodes.implementation_for(definition)
            if impl is None:
                raise RuntimeError("no implementation registered")
            outputs = impl(materialx_nodes.NodeCall(definition, inputs, tokens, ctx, path=path,
                                                    authored=authored))
        return b, ctx, outputs

    def _ours(self, definition, plans, setting, constants, files, points, result):
        """Our values of every output on numpy and (where it applies) our GLSL,
        ``{backend: {output: (n, width)}}``, and where numpy's were NaN/inf
        before the interpreter zeroed them, ``{output: (n, width) bool}``."""
        from lightspeed.specialize.glsl_codegen import generate_shader
        from lightspeed.specialize.interpreter import run_program
        from lightspeed.specialize.shading_points import ShadingPoints

        start = time.perf_counter()
        diagnostics = Diagnostics()
        b, ctx, outputs = self._lower(definition, plans, setting, constants, files, points,
                                      diagnostics)
        if ctx.unknown_primvars:
            result.notes.append(f"primvars read that the oracle does not feed: "
                                f"{sorted(set(ctx.unknown_primvars))}")
        widths, comps = {}, []
        for name, mx_type in _outputs_of(definition):
            value = outputs.get(name)
            if value is None:
                raise RuntimeError(f"the lowering returned no output {name!r} "
                                   f"(got {sorted(outputs)})")
            value = ir.as_expr(value)
            want = _mx_width(mx_type)
            if mx_type == "matrix33":  # its 3x3 block, row by row
                widths[name] = want
                comps += [call("component", value, Const(4 * r + k, INT))
                          for r in range(3) for k in range(3)]
                continue
            if value.type.width != want:
                raise RuntimeError(f"output {name} is {value.type}, MaterialX's {mx_type} "
                                   f"has {want} components")
            widths[name] = want
            comps += _components(value)
        chunk = b.param("oracle_chunk", INT, 0)
        chunks = -(-len(comps) // 3)
        for j in range(chunks):
            part = (comps[3 * j:3 * j + 3] + [ir.as_expr(0.0)] * 3)[:3]
            with b.if_(call("eq", chunk, Const(j, INT))):
                b.output("Ci", call("make_color", *part))
        # As many chunks again, run on numpy only: 1 for each component that is
        # NaN or infinite (x - x is 0 exactly for finite x), seen before the
        # interpreter replaces non-finite outputs by 0.
        probes = [call("select", call("ne", call("sub", c, c), 0.0), 1.0, 0.0) for c in comps]
        for j in range(chunks):
            part = (probes[3 * j:3 * j + 3] + [ir.as_expr(0.0)] * 3)[:3]
            with b.if_(call("eq", chunk, Const(chunks + j, INT))):
                b.output("Ci", call("make_color", *part))
        built = b.build()
        program = Program(built.name, "dynamic", built.body, {"Ci": COLOR}, built.params,
                          built.source)
        # Our GLSL runs the value chunks only: the probes' code would only
        # lengthen llvmpipe's compile.
        glsl_program = Program(built.name, "dynamic", built.body[:-chunks], {"Ci": COLOR},
                               built.params, built.source)
        self.timings["ours lower"] += time.perf_counter() - start
        used = sorted({e.name for e in program.walk_expressions() if isinstance(e, CacheRead)})
        values = {name: ctx.channels[name][1] for name in used}
        n = points.n

        start = time.perf_counter()
        pts = ShadingPoints(n, {}, self.services, channels=values)
        numpy_flat = [run_program(program, pts, bindings={"oracle_chunk": j},
                                  diagnostics=diagnostics)["Ci"] for j in range(2 * chunks)]
        self.timings["ours numpy"] += time.perf_counter() - start
        probes = _split(np.concatenate(numpy_flat[chunks:], axis=1), widths)
        non_finite = {name: p != 0.0 for name, p in probes.items()}
        results = {"numpy": _split(np.concatenate(numpy_flat[:chunks], axis=1), widths)}

        context_calls = sorted({e.op for e in program.walk_expressions()
                                if isinstance(e, Call) and e.op in CONTEXT_BUILTINS})
        if context_calls:
            note = (f"our GLSL not run: the program calls renderer built-ins {context_calls}, "
                    "which the specializing compiler keeps in the static (cached) half")
            if note not in result.notes:
                result.notes.append(note)
            return results, non_finite
        start = time.perf_counter()
        layout = ChannelLayout.build([(name, ctx.channels[name][0]) for name in used])
        shader = generate_shader(glsl_program, None, layout, services=self.services)
        compiled = self.our_programs.get(shader.source)
        if compiled is None:
            compiled = self.our_programs[shader.source] = self.gpu.compile(shader)
        self.timings["ours glsl compile"] += time.perf_counter() - start
        start = time.perf_counter()
        floats, ints = layout.pack(values, n)
        glsl_flat = [self.gpu.shade(compiled, floats, ints, n, {"oracle_chunk": j})
                     for j in range(chunks)]
        self.timings["ours glsl run"] += time.perf_counter() - start
        results["glsl"] = _split(np.concatenate(glsl_flat, axis=1), widths)
        return results, non_finite


def _split(flat: np.ndarray, widths: dict[str, int]) -> dict[str, np.ndarray]:
    out, at = {}, 0
    for name, w in widths.items():
        out[name] = flat[:, at:at + w]
        at += w
    return out


def _compare(name: str, backend: str, ours: np.ndarray | None, reference, tol: Tolerance,
             mx_type: str, ours_non_finite: np.ndarray | None = None) -> OutputComparison:
    """Lanes where MaterialX is not finite are skipped, and so are lanes where
    our float32 evaluation met NaN or infinity (0/0, x/0 at degenerate
    inputs) while MaterialX's is finite: GLSL leaves arithmetic on those
    undefined and llvmpipe folds it (x * 0 is 0 for any x), so there is no
    reference - unless that happens on more than `MAX_NON_FINITE_FRACTION` of
    the lanes, which is a failure (a systematic NaN is a bug, not a corner)."""
    base, sensitivity = reference
    n = base.shape[0]
    ours = np.asarray(ours, np.float64).reshape(n, -1)
    mx_values = base.astype(np.float64)
    finite = np.isfinite(mx_values)
    singular = (np.zeros_like(finite) if ours_non_finite is None
                else np.asarray(ours_non_finite).reshape(n, -1) & finite)
    finite = finite & ~singular
    singular = singular.any(axis=1)
    lanes = finite.any(axis=1)
    allowed = tol.atol + tol.rtol * np.abs(mx_values) + sensitivity
    with np.errstate(invalid="ignore"):
        excess = np.where(finite, np.abs(ours - mx_values) - allowed, -np.inf)
    excess = np.where(np.isnan(excess), np.inf, excess)  # ours NaN where MaterialX is finite
    bad = (excess > 0).any(axis=1)
    compared = int(lanes.sum())
    comp = OutputComparison(name, backend, compared, int(bad.sum()),
                            float(excess[bad].max()) if bad.any() else 0.0,
                            singular=int(singular.sum()))
    if bad.any():
        i = comp.lane = int(np.argmax(np.where(bad, excess.max(axis=1), -np.inf)))
        comp.example = (f"lane {i}: ours {np.array2string(ours[i], precision=6)} "
                        f"MaterialX {np.array2string(mx_values[i], precision=6)}")
    elif singular.mean() > MAX_NON_FINITE_FRACTION:
        comp.failing = int(singular.sum())
        comp.worst = float("inf")
        comp.example = (f"ours is NaN/inf on {singular.sum()} of {n} lanes where MaterialX's "
                        "value is finite")
    elif finite.mean() < MIN_COMPARED_FRACTION:
        comp.failing = n - compared
        comp.worst = float("inf")
        comp.example = (f"only {finite.mean():.0%} of the values MaterialX computes are "
                        "finite: the oracle's inputs miss the node's domain")
    return comp


# ---------------------------------------------------------------------------
# Shared instance and whole-library runs

_ORACLE: Oracle | None = None


def oracle() -> Oracle:
    """The process-wide oracle (one GL context, caches), made on first use."""
    global _ORACLE
    if _ORACLE is None:
        _ORACLE = Oracle()
    return _ORACLE


def release_oracle() -> None:
    global _ORACLE
    if _ORACLE is not None:
        _ORACLE.release()
        _ORACLE = None


def check_definition(name: str | NodeDefinition) -> DefinitionResult:
    """Check one definition (``ND_...``) with the shared oracle; results are
    kept in ``oracle().results`` for the coverage table."""
    return oracle().check(name)


def check_all(definitions: Iterable[NodeDefinition] | None = None) -> dict[str, DefinitionResult]:
    """Every value definition's result (reusing results already computed)."""
    o = oracle()
    for d in definitions if definitions is not None else value_definitions():
        if d.name not in o.results:
            o.check(d)
    return dict(o.results)


# ---------------------------------------------------------------------------
# Coverage report

def _grouped(results: dict[str, DefinitionResult]):
    passed = [r for r in results.values() if r.status == "pass"]
    failed = [r for r in results.values() if r.status == "fail"]
    skipped: dict[str, list[str]] = defaultdict(list)
    for r in results.values():
        if r.status == "skip":
            skipped[r.reason].append(r.name)
    return passed, failed, dict(sorted(skipped.items(), key=lambda kv: (-len(kv[1]), kv[0])))


def coverage_headline(results: dict[str, DefinitionResult]) -> str:
    passed, _, _ = _grouped(results)
    return f"MaterialX pattern nodes: {len(passed)} of {len(results)} node definitions pass"


def coverage_text(results: dict[str, DefinitionResult]) -> str:
    """The headline, the failures and every exclusion grouped by reason."""
    passed, failed, skipped = _grouped(results)
    lines = [coverage_headline(results),
             f"({len(failed)} fail, {sum(len(v) for v in skipped.values())} excluded)"]
    if failed:
        lines.append("Failures:")
        lines += [f"  {r.name}: {r.reason}" for r in failed]
    lines.append("Exclusions by reason:")
    for reason, names in skipped.items():
        lines.append(f"  [{len(names)}] {reason}")
        lines.append("      " + " ".join(names))
    return "\n".join(lines)


def coverage_markdown(results: dict[str, DefinitionResult]) -> str:
    """The same table as markdown (for the README)."""
    passed, failed, skipped = _grouped(results)
    lines = [f"**{coverage_headline(results)}** (MaterialX {_mx_version()}; "
             f"{len(failed)} fail, {sum(len(v) for v in skipped.values())} excluded), checked "
             "against MaterialX's own generated GLSL by `tests/test_materialx_nodes.py`.", ""]
    if failed:
        lines += ["| Failing definition | Why |", "| --- | --- |"]
        lines += [f"| `{r.name}` | {_md(r.reason)} |" for r in failed]
        lines.append("")
    lines += ["| Excluded because | Count | Definitions |", "| --- | ---: | --- |"]
    for reason, names in skipped.items():
        lines.append(f"| {_md(reason)} | {len(names)} | "
                     + ", ".join(f"`{n}`" for n in names) + " |")
    return "\n".join(lines) + "\n"


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _mx_version() -> str:
    from lightspeed.specialize.materialx_library import library_version
    return library_version()


def write_coverage_markdown(results: dict[str, DefinitionResult],
                            path: str = COVERAGE_MARKDOWN) -> str:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        f.write(coverage_markdown(results))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", action="store_true", help="check every value definition "
                        "and print the coverage table")
    parser.add_argument("--markdown", metavar="PATH", nargs="?", const=COVERAGE_MARKDOWN,
                        help="also write the table as markdown "
                        "(default build/materialx_coverage.md)")
    parser.add_argument("--check", metavar="ND_NAME", nargs="*", default=[],
                        help="check these definitions and print the detail")
    args = parser.parse_args(argv)
    try:
        for name in args.check:
            print(check_definition(name).describe())
        if args.table or args.markdown:
            start = time.perf_counter()
            results = check_all()
            print(coverage_text(results))
            print(f"({time.perf_counter() - start:.1f} s: "
                  + ", ".join(f"{k} {v:.1f}" for k, v in oracle().timings.items()) + ")")
            if args.markdown:
                print("wrote", write_coverage_markdown(results, args.markdown))
        elif not args.check:
            parser.print_help()
    finally:
        release_oracle()
    return 0


if __name__ == "__main__":
    sys.exit(main())
