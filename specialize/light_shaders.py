"""UsdLux lights as shading-IR programs (the paper's light shaders, 3.2.3).

Lights are not specialized: they are translated whole, and run inside the
surface's light loop.  A light program computes, for shading point ``P`` and
light sample ``k`` of ``K``:

* ``L``  - the unit direction from ``P`` towards the sampled point on the light;
* ``Cl`` - the sample's contribution ``Le(x, -L) / (pdf(L) K)`` times the
  shadow transmission, so the surface's sum over samples of
  ``f(L) Cl (N.L)`` estimates the reflected radiance;
* ``light_diffuse`` / ``light_specular`` - the UsdLux lobe multipliers.

Semantics (docs/architecture.md section 4, the usdLux schema of usd-core 26.11):
``Le = intensity * 2^exposure * color * blackbody(colorTemperature)`` when
colour temperature is enabled, divided by the light's world-space area when
``normalize`` is on (distant lights: by ``pi sin^2(theta_max)``, or
``(2 - sin^2) pi`` beyond a hemisphere; dome lights ignore it).  Area lights
emit along their local -Z (rect, disk) or outwards (sphere, cylinder);
ShapingAPI multiplies by ``mix(focusTint, 1, |e.axis|^focus)``, the cone
``1 - smoothstep(theta_off, cutoff (1 - softness), cutoff)`` and the IES
profile; ShadowAPI tints the shadowed part: ``Cl *= mix(shadow:color, 1, T)``.

Sampling: spheres by the solid angle they subtend (uniform cone), rect and
disk by area, cylinders equiangularly along their axis (uniformly around it),
distant lights over their angular cone, the dome by its texture's importance
(or cosine-weighted about the normal when untextured).
Samples are stratified per shading point (`sample_2d`), seeded by the
point's ``seed`` and the light's ``sample_seed`` - a hash of the light's
prim path (`light_sample_seed`), never its position in the stage's light
list: a light's samples are the same whichever lights are added or removed
before it, so an edited preview and a fresh render of the edited stage draw
the same samples.

Edge choices the schema leaves open, made here: ``treatAsPoint`` keeps the
sphere's power (radiant intensity ``Le pi r^2``) at a point; ``treatAsLine``
keeps the cylinder's (``Le 2 r`` per unit length, times the sine to the axis);
a distant light of angle 0 delivers irradiance ``Le`` along its axis; a point
inside a sphere light receives nothing from it.  A light of zero size is the
limit of shrinking it: without ``normalize`` it emits nothing; with it the
power is held, so a sphere becomes an isotropic point of intensity ``Le/4``
(power ``pi Le``), a rect or disk a Lambertian point (``Le cos``), a tube a
line of ``Le sin / pi`` per unit length - the division by the area is done
in closed form, never as 0/0.  Likewise a normalized distant light keeps
delivering ``Le`` as its angle vanishes.  A cone of softness 0 (or of angle
0) cuts hard and keeps angles at or below the cutoff, as the schema says, so
a cone of 0 still passes the light on its axis.

Inputs that are NaN or Inf (or overflow float32, or whose ``intensity``
times ``2^exposure`` does) and transforms that are not finite or not
invertible raise `InputError` naming the attribute, whether they were
authored or set live.
"""
from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import ir
from .diagnostics import Diagnostics, InputError
from .ir import BOOL, COLOR, FLOAT, INT, MATRIX, STRING, Expr
from .ir_builder import (ProgramBuilder, call, color, dot, mix, normalize, saturate, select,
                         smoothstep, sqrt, vector, vmax, vmin)

TWO_PI = 2.0 * math.pi
TINY = 1e-20

COMMON_INPUTS = {
    "intensity": (FLOAT, 1.0), "exposure": (FLOAT, 0.0), "color": (COLOR, (1.0, 1.0, 1.0)),
    "enableColorTemperature": (BOOL, False), "colorTemperature": (FLOAT, 6500.0),
    "normalize": (BOOL, False), "diffuse": (FLOAT, 1.0), "specular": (FLOAT, 1.0),
    "shadow:enable": (BOOL, True), "shadow:color": (COLOR, (0.0, 0.0, 0.0)),
}
TYPE_INPUTS = {
    "sphere": {"radius": (FLOAT, 0.5)},
    "rect": {"width": (FLOAT, 1.0), "height": (FLOAT, 1.0), "texture:file": (STRING, "")},
    "disk": {"radius": (FLOAT, 0.5)},
    "cylinder": {"length": (FLOAT, 1.0), "radius": (FLOAT, 0.5)},
    "distant": {"angle": (FLOAT, 0.53), "intensity": (FLOAT, 50000.0)},
    "dome": {"texture:file": (STRING, "")},
}
SHAPING_INPUTS = {
    "shaping:focus": (FLOAT, 0.0), "shaping:focusTint": (COLOR, (0.0, 0.0, 0.0)),
    "shaping:cone:angle": (FLOAT, 90.0), "shaping:cone:softness": (FLOAT, 0.0),
    "shaping:ies:file": (STRING, ""), "shaping:ies:angleScale": (FLOAT, 0.0),
    "shaping:ies:normalize": (BOOL, False),
}
IGNORED_SHADOW_INPUTS = {"shadow:distance": -1.0, "shadow:falloff": -1.0,
                         "shadow:falloffGamma": 1.0}

TRANSFORM_PARAMS = ("light_to_world", "world_to_light")
# The light's sampling seed: a uniform with no USD attribute behind it.
SAMPLE_SEED = "sample_seed"


def light_sample_seed(path: str) -> int:
    """The seed of a light's samples: CRC-32 of its prim path, in a
    non-negative int32 (a GLSL ``int`` uniform).  Derived from what names
    the light, not from its index, so it survives any edit of other lights."""
    return zlib.crc32(path.encode("utf-8")) & 0x7FFFFFFF


@dataclass
class LightProgram:
    """One light lowered to IR: the sampling program, the dome's background
    program (radiance seen along a camera ray), the parameter values to bind,
    and how many samples the light loop takes of it."""

    path: str
    type: str
    program: ir.Program
    bindings: dict[str, Any]
    samples: int
    background: ir.Program | None = None
    transform: np.ndarray | None = None  # light-to-world, float64 (render space is derived)
    notes: tuple[str, ...] = field(default_factory=tuple)


def uniform_name(usd_name: str) -> str:
    return re.sub(r"[^0-9A-Za-z_]", "_", usd_name)


def lower_light(light: Any, samples: int = 4, diagnostics: Diagnostics | None = None) -> LightProgram:
    """Lower a light shaped like `bake.scene.Light` to a `LightProgram`.

    ``samples`` is the number of samples per shading point for lights with
    extent; lights that are points or parallel take one.
    """
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    if light.type not in TYPE_INPUTS:
        raise ValueError(f"{light.path}: unknown light type {light.type!r}")
    declared = dict(COMMON_INPUTS)
    declared.update(TYPE_INPUTS[light.type])
    if light.has_shaping and light.type != "dome":
        declared.update(SHAPING_INPUTS)
    for name, default in IGNORED_SHADOW_INPUTS.items():
        value = light.params.get(name)
        if value is not None and float(value) != default:
            diagnostics.warn("unsupported-input", light.param_paths.get(name, light.path),
                             f"{name} is not supported and is ignored")
    if light.type == "dome":
        fmt = str(light.params.get("texture:format", "automatic"))
        if fmt not in ("automatic", "latlong"):
            diagnostics.warn("unsupported-input", light.param_paths.get("texture:format", light.path),
                             f"dome texture format {fmt!r} is not supported; read as latlong")

    bindings = {}
    for name, (t, default) in declared.items():
        bindings[uniform_name(name)] = _binding_value(light.params.get(name, default), t)
    _refuse_non_finite(light, declared, bindings)
    matrix = np.asarray(light.transform, dtype=np.float64).reshape(4, 4)
    bindings["light_to_world"] = matrix.reshape(16).astype(np.float32)
    bindings["world_to_light"] = _inverse_transform(light, matrix).reshape(16).astype(np.float32)
    bindings[SAMPLE_SEED] = light_sample_seed(light.path)

    point_like = ((light.type == "sphere" and bool(light.params.get("treatAsPoint", False)))
                  or (light.type == "cylinder" and bool(light.params.get("treatAsLine", False))))
    parallel = light.type == "distant" and float(light.params.get("angle", 0.53)) == 0.0
    count = 1 if (point_like and light.type == "sphere") or parallel else max(1, int(samples))

    b = ProgramBuilder(f"{light.path}:light", "light", source=light.path)
    params = {name: b.param(uniform_name(name), t, bindings[uniform_name(name)],
                            light.param_paths.get(name, f"{light.path}.inputs:{name}"))
              for name, (t, _) in declared.items()}
    params[SAMPLE_SEED] = b.param(SAMPLE_SEED, INT, bindings[SAMPLE_SEED])
    to_world = b.param("light_to_world", MATRIX, bindings["light_to_world"], f"{light.path}.xformOp")
    to_light = b.param("world_to_light", MATRIX, bindings["world_to_light"], f"{light.path}.xformOp")
    frame = _LightFrame(to_world, to_light)
    builder = _SAMPLERS[light.type]
    builder(b, params, frame, light, point_like)
    program = b.build()

    background = None
    if light.type == "dome":
        bg = ProgramBuilder(f"{light.path}:background", "light", source=light.path)
        bparams = {name: bg.param(uniform_name(name), t, bindings[uniform_name(name)],
                                  light.param_paths.get(name, f"{light.path}.inputs:{name}"))
                   for name, (t, _) in declared.items()}
        bframe = _LightFrame(bg.param("light_to_world", MATRIX, bindings["light_to_world"]),
                             bg.param("world_to_light", MATRIX, bindings["world_to_light"]))
        direction = _to_dome(bframe.to_local_dir(bg.global_("I")), light.dome_pole_axis)
        radiance = _emitted_radiance(bparams) * _dome_texture(bparams, direction)
        bg.output("Cl", radiance)
        background = bg.build()
    return LightProgram(light.path, light.type, program, bindings, count, background, matrix)


def _refuse_non_finite(light: Any, declared: dict, bindings: dict[str, Any]) -> None:
    """NaN or Inf in a light input - authored, set live, or a finite value
    past float32's range - never reaches the shaders: raise `InputError`
    naming the attribute.  So does a finite intensity and exposure whose
    radiance overflows float32."""
    def where(name: str) -> str:
        return light.param_paths.get(name, f"{light.path}.inputs:{name}")

    for name, (t, _) in declared.items():
        if t.kind in ("string", "bool", "int"):
            continue
        if not np.isfinite(np.asarray(bindings[uniform_name(name)], np.float32)).all():
            raise InputError(f"{name} {light.params.get(name)!r} is not a finite float32 value",
                             where=where(name))
    with np.errstate(over="ignore"):
        peak = (np.float32(bindings["intensity"]) * np.exp2(np.float32(bindings["exposure"]))
                * np.float32(max(1.0, *np.abs(bindings["color"]))))
    if not np.isfinite(peak):
        raise InputError(f"intensity {bindings['intensity']:g} times 2^exposure "
                         f"(exposure {bindings['exposure']:g}) overflows float32",
                         where=where("exposure"))


def _inverse_transform(light: Any, matrix: np.ndarray) -> np.ndarray:
    """world-to-light, refusing a transform that is not finite or not
    invertible (a light scaled to nothing has no frame to emit in)."""
    where = f"{light.path}.xformOpOrder"
    if not np.isfinite(matrix).all() or not np.isfinite(matrix.astype(np.float32)).all():
        raise InputError("light-to-world transform is not finite", where=where)
    try:
        inverse = np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        inverse = None
    if inverse is None or not np.isfinite(inverse.astype(np.float32)).all():
        raise InputError("light-to-world transform is singular (a scale of 0?)", where=where)
    return inverse


def _binding_value(value: Any, t: ir.IRType) -> Any:
    if t.kind == "string":
        return "" if value is None else str(value)
    if t.kind == "bool":
        return bool(value)
    if t.kind == "int":
        return int(value)
    array = np.asarray(value, dtype=np.float32).reshape(-1)
    return float(array[0]) if t.width == 1 else tuple(float(v) for v in array[: t.width])


@dataclass
class _LightFrame:
    to_world: Expr
    to_local: Expr

    def point(self, x, y, z) -> Expr:
        return call("transform_point", self.to_world, call("make_point", x, y, z))

    def direction(self, x, y, z) -> Expr:
        return call("transform_vector", self.to_world, vector(x, y, z))

    def normal(self, x, y, z) -> Expr:
        return normalize(call("transform_normal", self.to_world, call("make_normal", x, y, z)))

    def to_local_dir(self, v: Expr) -> Expr:
        return normalize(call("transform_vector", self.to_local, v))

    def axis(self) -> Expr:
        """The primary axis, local -Z, in world space."""
        return normalize(self.direction(0.0, 0.0, -1.0))

    def scale(self, axis: int) -> Expr:
        unit = [0.0, 0.0, 0.0]
        unit[axis] = 1.0
        return call("length", self.direction(*unit))


# --------------------------------------------------------------------------
# Shared pieces
# --------------------------------------------------------------------------

def _emitted_radiance(p: dict[str, Expr]) -> Expr:
    """Le before shaping and ``normalize``: intensity 2^exposure color [blackbody]."""
    le = p["color"] * (p["intensity"] * call("exp2", p["exposure"]))
    return select(p["enableColorTemperature"], le * call("blackbody", p["colorTemperature"]), le)


def _sized(p: dict[str, Expr], geometric: Expr, per_size: Expr) -> Expr:
    """The factor that turns Le into a sample's contribution: ``geometric``
    as it is, or with ``normalize`` on ``per_size`` - the same factor divided
    by the light's size (area, or the distant light's size factor) with the
    size cancelled in closed form, so a light of vanishing size keeps its
    power instead of dividing 0 by 0."""
    return select(p["normalize"], per_size, geometric)


def _shaping(p: dict[str, Expr], frame: _LightFrame, emission: Expr) -> Expr:
    """ShapingAPI factor for emission direction ``emission`` (light towards P)."""
    cos_off = dot(emission, frame.axis())
    focus = call("pow", call("abs", cos_off), vmax(p["shaping:focus"], 0.0))
    factor = mix(p["shaping:focusTint"], color(1.0), focus)
    theta = call("acos", cos_off)
    cutoff = call("radians", p["shaping:cone:angle"])
    start = cutoff * (1.0 - saturate(p["shaping:cone:softness"]))
    # Softness 0 (or a cone of 0): the schema's hard cut keeps angles at or
    # below the cutoff, so a cone of 0 still passes its axis; smoothstep's
    # equal edges (undefined in GLSL) are never asked.
    hard = select(theta > cutoff, 1.0, 0.0)
    cone = 1.0 - select(start < cutoff, smoothstep(start, cutoff, theta), hard)
    ies = call("ies", p["shaping:ies:file"], frame.to_local_dir(emission),
               p["shaping:ies:angleScale"], p["shaping:ies:normalize"])
    return factor * (cone * ies)


def _sample(b: ProgramBuilder, p: dict[str, Expr]) -> Expr:
    """Stratified u in [0,1)^2 for this point, sample index and light."""
    return call("sample_2d", b.global_("seed"), b.global_("light_sample"),
                b.global_("light_sample_count"), p[SAMPLE_SEED])


def _basis(w: Expr) -> tuple[Expr, Expr]:
    """Two unit vectors completing ``w`` to an orthonormal frame (branchless,
    Duff et al. 2017)."""
    sign = select(w[2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + w[2])
    bb = w[0] * w[1] * a
    t1 = vector(1.0 + sign * w[0] * w[0] * a, sign * bb, -sign * w[0])
    t2 = vector(bb, sign + w[1] * w[1] * a, -w[1])
    return t1, t2


def _cone_direction(w: Expr, one_minus_cos_max: Expr, u: Expr) -> Expr:
    """A direction uniform in solid angle within the cone about ``w``; the
    1 - cos form keeps tiny cones (distant suns, far spheres) exact."""
    omc = u[0] * one_minus_cos_max
    cos_t = 1.0 - omc
    sin_t = sqrt(omc * (2.0 - omc))
    phi = TWO_PI * u[1]
    t1, t2 = _basis(w)
    return normalize(t1 * (sin_t * call("cos", phi)) + t2 * (sin_t * call("sin", phi)) + w * cos_t)


def _finish(b: ProgramBuilder, p: dict[str, Expr], light_dir: Expr, cl: Expr,
            shadow_target: Expr | None) -> None:
    """Shadow the contribution and emit the light outputs."""
    contribution = b.var("Cl", cl)
    blocked = p["shadow:enable"] & (call("max", call("abs", contribution[0]),
                                         call("max", call("abs", contribution[1]),
                                              call("abs", contribution[2]))) > 0.0)
    with b.if_(blocked):
        if shadow_target is None:
            transmission = call("shadow_dir", b.global_("P"), light_dir, b.global_("light_index"))
        else:
            transmission = call("shadow", b.global_("P"), shadow_target, b.global_("light_index"))
        b.set(contribution, contribution.ref() * mix(p["shadow:color"], color(1.0), transmission))
    b.output("L", light_dir)
    b.output("Cl", contribution.ref())
    b.output("light_diffuse", p["diffuse"])
    b.output("light_specular", p["specular"])


def _area_contribution(b, p, frame, light, sample_point, light_normal, inverse_pdf,
                       inverse_pdf_per_area=1.0):
    """Contribution of an area sample at ``sample_point`` with emitting
    normal ``light_normal``: Le cos_l / (pdf_area d^2 K), and with
    ``normalize`` the same over the area A, written with
    ``inverse_pdf_per_area`` = 1 / (pdf_area A) so that A never divides;
    uniform sampling (the default) has 1 / pdf_area = A and the ratio 1."""
    to_light = b.var("to_light", sample_point - b.global_("P"))
    dist2 = vmax(dot(to_light.ref(), to_light.ref()), TINY)
    light_dir = b.var("Ldir", to_light.ref() / sqrt(dist2))
    cos_l = dot(light_normal, -light_dir.ref())
    le = _emitted_radiance(p)
    if light.has_shaping:
        le = le * _shaping(p, frame, -light_dir.ref())
    count = call("to_float", b.global_("light_sample_count"))
    falloff = cos_l / (dist2 * count)
    cl = select(cos_l > 0.0, le * (falloff * _sized(p, inverse_pdf, inverse_pdf_per_area)),
                color(0.0))
    return light_dir.ref(), cl


# --------------------------------------------------------------------------
# Per-type samplers
# --------------------------------------------------------------------------

def _sphere(b: ProgramBuilder, p, frame: _LightFrame, light, point_like: bool) -> None:
    center = b.var("center", frame.point(0.0, 0.0, 0.0))
    scale = call("pow", frame.scale(0) * frame.scale(1) * frame.scale(2), 1.0 / 3.0)
    radius = b.var("radius", p["radius"] * scale)
    to_center = b.var("to_center", center.ref() - b.global_("P"))
    dist2 = b.var("dist2", vmax(dot(to_center.ref(), to_center.ref()), TINY))
    count = call("to_float", b.global_("light_sample_count"))
    if point_like:
        light_dir = normalize(to_center.ref())
        le = _emitted_radiance(p)
        if light.has_shaping:
            le = le * _shaping(p, frame, -light_dir)
        # Radiant intensity of the sphere (Le pi r^2) emitted from its centre;
        # normalized, over the area 4 pi r^2: Le / 4 at any radius.
        intensity = _sized(p, math.pi * radius.ref() * radius.ref(), 0.25)
        cl = le * (intensity / (dist2.ref() * count))
        _finish(b, p, light_dir, cl, center.ref())
        return
    dist = sqrt(dist2.ref())
    sin2 = b.var("sin2", vmin(radius.ref() * radius.ref() / dist2.ref(), 1.0))
    cos_max = b.var("cos_max", sqrt(1.0 - sin2.ref()))
    omc = b.var("one_minus_cos", sin2.ref() / (1.0 + cos_max.ref()))
    w = to_center.ref() / dist
    direction = b.var("direction", _cone_direction(w, omc.ref(), _sample(b, p)))
    # Where the sampled ray meets the sphere: the shadow target.
    along = dot(direction.ref(), to_center.ref())
    disc = vmax(radius.ref() * radius.ref() - (dist2.ref() - along * along), 0.0)
    hit = b.global_("P") + direction.ref() * (along - sqrt(disc))
    le = _emitted_radiance(p)
    if light.has_shaping:
        le = le * _shaping(p, frame, -direction.ref())
    outside = dist2.ref() > radius.ref() * radius.ref()
    # The solid angle 2 pi (1 - cos_max) and, normalized, the same over
    # 4 pi r^2 with r^2 cancelled: 1 / (2 d^2 (1 + cos_max)), finite as r -> 0.
    solid_angle = _sized(p, TWO_PI * omc.ref(), 0.5 / (dist2.ref() * (1.0 + cos_max.ref())))
    cl = select(outside, le * (solid_angle / count), color(0.0))
    _finish(b, p, direction.ref(), cl, hit)


def _rect(b: ProgramBuilder, p, frame: _LightFrame, light, point_like: bool) -> None:
    u = b.var("u", _sample(b, p))
    width, height = p["width"], p["height"]
    sample_point = frame.point((u[0] - 0.5) * width, (u[1] - 0.5) * height, 0.0)
    area = call("length", call("cross", frame.direction(width, 0.0, 0.0),
                               frame.direction(0.0, height, 0.0)))
    light_dir, cl = _area_contribution(b, p, frame, light, sample_point,
                                       frame.normal(0.0, 0.0, -1.0), area)
    if str(light.params.get("texture:file", "") or ""):
        # The texture's min corner sits at local (+X, +Y).
        st = call("make_float2", 1.0 - u[0], 1.0 - u[1])
        texel = call("texture", p["texture:file"], st, "clamp", "clamp", "auto",
                     (1.0, 1.0, 1.0, 1.0))
        cl = select(call("texture_valid", p["texture:file"], "auto"),
                    cl * call("to_color", call("xyz", texel)), cl)
    _finish(b, p, light_dir, cl, sample_point)


def _disk(b: ProgramBuilder, p, frame: _LightFrame, light, point_like: bool) -> None:
    u = _sample(b, p)
    # Shirley-Chiu concentric mapping keeps the strata compact on the disk.
    a = b.var("a", 2.0 * u[0] - 1.0)
    c = b.var("c", 2.0 * u[1] - 1.0)
    use_a = call("abs", a.ref()) > call("abs", c.ref())
    r = select(use_a, a.ref(), c.ref())
    safe_a = select(call("abs", a.ref()) > 0.0, a.ref(), 1.0)
    safe_c = select(call("abs", c.ref()) > 0.0, c.ref(), 1.0)
    phi = select(use_a, (math.pi / 4.0) * (c.ref() / safe_a),
                 (math.pi / 2.0) - (math.pi / 4.0) * (a.ref() / safe_c))
    radius = p["radius"]
    sample_point = frame.point(radius * r * call("cos", phi), radius * r * call("sin", phi), 0.0)
    area = math.pi * radius * radius * call("length", call("cross", frame.direction(1.0, 0.0, 0.0),
                                                           frame.direction(0.0, 1.0, 0.0)))
    light_dir, cl = _area_contribution(b, p, frame, light, sample_point,
                                       frame.normal(0.0, 0.0, -1.0), area)
    _finish(b, p, light_dir, cl, sample_point)


def _equiangular_along_axis(b: ProgramBuilder, frame: _LightFrame, length, radius, u0):
    """A position along the cylinder's X axis, sampled uniformly in the angle
    it subtends from P (Kulla and Fajardo's equiangular sampling), and its
    density per unit length.  Points next to a long tube see most of their
    light from the nearest stretch; uniform sampling along the length leaves
    that to chance and speckles.  Also returns ``1 / (density length)``, the
    factor a normalized tube needs, computed without dividing by the length.

    The span is ``atan2(L h, h^2 + x0^2 - L^2/4)`` (the difference of the
    two end angles in one step): their difference cancels catastrophically
    for a short tube seen from afar."""
    local = call("transform_point", frame.to_local, b.global_("P"))
    x0 = local[0]
    h = b.var("axis_distance", vmax(sqrt(local[1] * local[1] + local[2] * local[2]), radius))
    start = call("atan2", -0.5 * length - x0, h.ref())
    span = b.var("span", call("atan2", length * h.ref(),
                              h.ref() * h.ref() + (x0 - 0.5 * length) * (x0 + 0.5 * length)))
    along = x0 + h.ref() * call("tan", start + span.ref() * u0)
    offset = along - x0
    spread = span.ref() * (h.ref() * h.ref() + offset * offset)
    density = h.ref() / vmax(spread, 1e-12)
    # A vanishing length: uniform is exact and the angle span degenerates.
    use_uniform = span.ref() < 1e-9
    return (b.var("along", select(use_uniform, (u0 - 0.5) * length, along)),
            b.var("along_density", select(use_uniform, 1.0 / vmax(length, TINY), density)),
            b.var("per_length", select(use_uniform, 1.0,
                                       spread / vmax(h.ref() * length, TINY))))


def _cylinder(b: ProgramBuilder, p, frame: _LightFrame, light, point_like: bool) -> None:
    u = b.var("u", _sample(b, p))
    length, radius = p["length"], p["radius"]
    along, density, per_length = _equiangular_along_axis(b, frame, length, radius, u[0])
    sx, sy, sz = frame.scale(0), frame.scale(1), frame.scale(2)
    area_scale = sx * sqrt(sy * sz)
    count = call("to_float", b.global_("light_sample_count"))
    if point_like:
        # A line light: each length element radiates Le * 2r * sin(angle to axis).
        sample_point = frame.point(along.ref(), 0.0, 0.0)
        to_light = b.var("to_light", sample_point - b.global_("P"))
        dist2 = vmax(dot(to_light.ref(), to_light.ref()), TINY)
        light_dir = b.var("Ldir", to_light.ref() / sqrt(dist2))
        axis = normalize(frame.direction(1.0, 0.0, 0.0))
        sin_axis = call("length", call("cross", light_dir.ref(), axis))
        le = _emitted_radiance(p)
        if light.has_shaping:
            le = le * _shaping(p, frame, -light_dir.ref())
        # Normalized: over the area 2 pi r L, i.e. Le sin / pi per unit length.
        width = _sized(p, 2.0 * radius * sqrt(sy * sz) * sx / density.ref(),
                       per_length.ref() / math.pi)
        cl = le * (width * sin_axis / (dist2 * count))
        _finish(b, p, light_dir.ref(), cl, sample_point)
        return
    phi = TWO_PI * u[1]
    cphi, sphi = call("cos", phi), call("sin", phi)
    sample_point = frame.point(along.ref(), radius * cphi, radius * sphi)
    # Density in area: (density along the axis) / (2 pi r), scaled to world.
    inverse_pdf = TWO_PI * radius * area_scale / density.ref()
    light_dir, cl = _area_contribution(b, p, frame, light, sample_point,
                                       frame.normal(0.0, cphi, sphi), inverse_pdf,
                                       per_length.ref())
    _finish(b, p, light_dir, cl, sample_point)


def _distant(b: ProgramBuilder, p, frame: _LightFrame, light, point_like: bool) -> None:
    towards = b.var("towards", -frame.axis())
    theta_max = b.var("theta_max", call("clamp", call("radians", p["angle"]) * 0.5, 0.0, math.pi))
    sin_t = call("sin", theta_max.ref())
    sin2 = sin_t * sin_t
    cos_t = call("cos", theta_max.ref())
    # 1 - cos(theta) without cancellation for the sun's half a degree.
    omc = select(cos_t > 0.0, sin2 / (1.0 + cos_t), 1.0 - cos_t)
    # The solid angle 2 pi (1 - cos) over the schema's size factor (pi sin^2,
    # or (2 - sin^2) pi past a hemisphere), sin^2 cancelled where it vanishes.
    hemisphere = theta_max.ref() <= math.pi / 2.0
    per_size = select(cos_t > 0.0, 2.0 / (1.0 + cos_t),
                      2.0 * omc / select(hemisphere, sin2, 2.0 - sin2))
    count = call("to_float", b.global_("light_sample_count"))
    le = _emitted_radiance(p)
    direction = b.var("direction", towards.ref())
    cl = b.var("cl", le / count)  # angle 0: irradiance Le along the axis
    with b.if_(theta_max.ref() > 0.0):
        b.set(direction, _cone_direction(towards.ref(), omc, _sample(b, p)))
        b.set(cl, le * (_sized(p, TWO_PI * omc, per_size) / count))
    _finish(b, p, direction.ref(), cl.ref(), None)


def _dome(b: ProgramBuilder, p, frame: _LightFrame, light, point_like: bool) -> None:
    u = b.var("u", _sample(b, p))
    count = call("to_float", b.global_("light_sample_count"))
    le = _emitted_radiance(p)
    if str(light.params.get("texture:file", "") or ""):
        sample = b.var("env_sample", call("environment_sample", p["texture:file"], u.ref()))
        dome_dir = call("to_vector", call("xyz", sample.ref()))
        local = _from_dome(dome_dir, light.dome_pole_axis)
        direction = normalize(call("transform_vector", frame.to_world, local))
        pdf = sample.ref()[3]
        radiance = le * _dome_texture(p, dome_dir)
        cl = select(pdf > 0.0, radiance / (vmax(pdf, TINY) * count), color(0.0))
        _finish(b, p, direction, cl, None)
        return
    # Untextured: cosine-weighted about the shading normal; f Cl N.L then has
    # no variance for a diffuse surface.
    nf = call("faceforward", normalize(b.global_("N")), b.global_("I"),
              normalize(b.global_("Ng")))
    r = sqrt(u[0])
    phi = TWO_PI * u[1]
    cos_t = sqrt(vmax(1.0 - u[0], 0.0))
    t1, t2 = _basis(nf)
    direction = normalize(t1 * (r * call("cos", phi)) + t2 * (r * call("sin", phi)) + nf * cos_t)
    pdf = cos_t / math.pi
    cl = select(pdf > 1e-7, le / (pdf * count), color(0.0))
    _finish(b, p, direction, cl, None)


def _dome_texture(p: dict[str, Expr], dome_dir: Expr) -> Expr:
    return call("environment", p["texture:file"], dome_dir)


def _to_dome(v: Expr, pole: str) -> Expr:
    """Light-local direction to the lat-long frame (+Y is the top pole)."""
    if pole == "Z":
        return vector(v[0], v[2], -v[1])
    return v


def _from_dome(v: Expr, pole: str) -> Expr:
    if pole == "Z":
        return vector(v[0], -v[2], v[1])
    return v


_SAMPLERS = {"sphere": _sphere, "rect": _rect, "disk": _disk, "cylinder": _cylinder,
             "distant": _distant, "dome": _dome}

__all__ = ["LightProgram", "lower_light", "uniform_name", "COMMON_INPUTS", "TYPE_INPUTS",
           "SHAPING_INPUTS"]


def background_dynamic_program(light: LightProgram) -> ir.Program:
    """A dome light's background program in the form of a dynamic surface
    program, so the GLSL backend can shade background samples with it: the
    view direction read from the channel ``global:I`` (the bake's background
    block holds it) and the radiance as ``Ci``.  Its parameters are the
    light's, bound as the shader's surface uniforms."""
    if light.background is None:
        raise ValueError(f"{light.path}: a {light.type} light has no background")
    memo: dict[int, Expr] = {}

    def channel_reads(expr: Expr) -> Expr:
        if expr.id in memo:
            return memo[expr.id]
        if isinstance(expr, ir.Global):
            out: Expr = ir.CacheRead(f"global:{expr.name}", expr.type)
        elif isinstance(expr, ir.Call):
            out = ir.Call(expr.op, tuple(channel_reads(a) for a in expr.args), expr.type)
        else:
            out = expr
        memo[expr.id] = out
        return out

    bg = light.background
    body = tuple(ir.SetOutput("Ci", s.value) if isinstance(s, ir.SetOutput) and s.name == "Cl"
                 else s for s in ir.map_expressions(bg.body, channel_reads))
    return ir.Program(bg.name, "surface", body, {"Ci": COLOR}, dict(bg.params), bg.source,
                      bg.notes)
