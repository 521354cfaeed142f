"""MaterialX pbrlib closures, evaluated as direct lighting in the shading IR.

docs/architecture.md section 3.2, front-end 2; the MaterialX specification
(Physically Based Shading Nodes, v1.39) and the GLSL that MaterialX 1.39
generates for it (`libraries/pbrlib/genglsl`), whose float32 semantics this
module reproduces.

**Closures are lowering-time objects.**  A BSDF, EDF, VDF or surfaceshader
input of a MaterialX node is not an IR value: the node implementations below
return Python objects that remember their (IR) inputs, and `emit_surface`
turns the surfaceshader at a material's terminal into the program body.  A
`BSDF` knows how to emit, for the light direction ``L`` of the current light
sample and the view direction ``V``:

* its *response* - ``f(V, L) cos(theta_l)``, exactly the ``bsdf.response``
  that MaterialX's GLSL computes for a `ClosureData` of type
  ``CLOSURE_TYPE_REFLECTION`` with one light and no shadow map (occlusion 1),
  split into a diffuse and a specular part for the UsdLux lobe multipliers;
* its *throughput* - ``bsdf.throughput``, the colour a `layer` passes to the
  BSDF below it (one minus the directional albedo for the microfacet and
  sheen lobes, zero for the diffuse ones, as MaterialX's fits give it).

An `EDF` emits its radiance towards ``V``; a surfaceshader is the triple
(bsdf, edf, opacity) of the ``surface`` node, the unlit ``surface_unlit``, or
a ``mix`` of two surfaceshaders.  ``layer``, ``mix``, ``add`` and
``multiply`` combine responses and throughputs as MaterialX does
(``layer``: ``top + base * top.throughput``; ``add``: throughput
``max(t1 + t2 - 1, 0)``; ``multiply``: the weight clamped to [0, 1] for
BSDFs, unclamped for EDFs).

**What MaterialX's surface node evaluates for a light** (read from the
``surface`` node's generated GLSL, MaterialX 1.39.5).  The shader runs each
BSDF four ways: once per light with ``CLOSURE_TYPE_REFLECTION`` (``color +=
light.intensity * response``), once with ``CLOSURE_TYPE_INDIRECT`` against
the environment map, once with ``CLOSURE_TYPE_EMISSION`` for the EDFs, and
once with ``CLOSURE_TYPE_TRANSMISSION`` for the view direction alone - never
per light.  The transmission pass's response is ``mx_surface_transmission``:
the *environment map* refracted through the surface (or, in the opacity
render method, the tint as a transparency), ignoring scene geometry and
lights.  So direct lights meet a transmissive closure only in the reflection
pass, where ``dielectric_bsdf`` / ``generalized_schlick_bsdf`` with
``scatter_mode`` "T" return at once (response 0, throughput 1), "RT" gives
exactly the "R" reflection lobe, and ``translucent_bsdf`` is its own
reflection-pass lobe about ``-N``.  This preview shades with direct lighting
only, so it keeps the reflection and emission passes: there is no
refraction.  Environment light is not lost: a UsdLux dome is sampled inside
the light loop like any light, which evaluates the same reflection-pass
response for each dome sample (MaterialX's prefiltered environment path is
not reproduced).  ``anisotropic_vdf`` acts only in the transmission pass, so
in the reflection pass it is the initial VDF (response 0, throughput 1) and
a ``layer`` of a BSDF over it is the BSDF: open_pbr_surface and gltf_pbr,
which both build one, lower exactly.

**Choices MaterialX 1.39 makes that are reproduced here:** directional
albedo by the analytic fits (``DIRECTIONAL_ALBEDO_METHOD 0``:
``mx_ggx_dir_albedo_analytic``, ``mx_imageworks_sheen_dir_albedo_analytic``,
Zeltner's Gaussian fit); GGX with the anisotropic NDF on the tangent frame
(``tangent`` input made orthogonal to N), the height-correlated Smith G2 on
``sqrt(alpha_x alpha_y)`` and Turquin's energy compensation ``1 + F (1 -
E)/E``; the exact polarized conductor Fresnel for ``conductor_bsdf`` (no F82
there), the exact dielectric Fresnel, and Hoffman's F82 generalised Schlick
for ``generalized_schlick_bsdf``; thin-film iridescence (``mx_fresnel_airy``,
two orders) whenever ``thinfilm_thickness > 0``; Oren-Nayar in its
qualitative form, or the energy-conserving Fujii/OpenPBR (EON) form when
``energy_compensation`` is set; sheen in Imageworks' Conty-Kulla form by
default and Zeltner's LTC form for ``mode`` "zeltner" (open_pbr_surface's
choice).  Roughness inputs are already GGX alphas (vector2), clamped to
[1e-8, 1].  Back faces: every BSDF turns its ``normal`` towards V
(``mx_forward_facing_normal``) except ``translucent_bsdf``, which uses
``-N`` as given; ``Nworld`` itself is not face-forwarded.  MaterialX clamps
``N.L`` to [1e-8, 1] rather than culling lights below the horizon, and so do
we.

**Opacity.**  ``Ci`` is premultiplied: the surface node scales its colour by
``opacity`` (unclamped) and sets transparency ``mix(1, 0, opacity)``;
``surface_unlit`` gives ``emission * emission_color * opacity`` and
transparency ``mix(1, transmission * transmission_color, opacity)``; ``mix``
mixes both.  A ``surface`` without a BSDF keeps its emission unscaled and
stays opaque, as MaterialX's surface node applies opacity only alongside a
BSDF.  ``Oi`` is MaterialX's output alpha ``clamp(1 - mean
(transparency), 0, 1)`` (its GLSL writes the third as 0.3333, an alpha 1e-4
off at partial opacity; we use one third).  standard_surface's colour
opacity reaches ``surface`` as its luminance, through its own graph.
``surfacematerial`` returns its surfaceshader: MaterialX's GLSL ignores
``backsurfaceshader`` and the ``displacementshader`` input, and so do we;
``surface``'s ``thin_walled`` changes nothing outside refraction.

**Approximations** (named where they differ from MaterialX's GLSL):
``subsurface_bsdf`` evaluates MaterialX's own direct term - the Burley
diffusion profile integrated over a sphere whose radius is the inverse
screen-space curvature ``|fwidth(N)| / |fwidth(P)|`` - at curvature 0 (radius
100), because a shading sample has no screen-space derivatives of N and P;
that is exact on planar geometry and a wrap-free Lambert-like lobe
elsewhere.  No true subsurface transport exists in either.

**Caching.**  Everything that does not depend on the light - face-forwarded
normals, tangent frames, ``N.V``, albedo fits, LTC coefficients, diffusion
weights, emission - is assigned before the light loop, so the specializing
compiler caches it (paper section 3.1); the loop body holds only what reads
``L``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import ir
from .ir import COLOR, Call, Const, Expr, Variable
from .ir_builder import (call, clamp, color, cross, dot, float2, mix, normalize, saturate,
                         select, sqrt, vector, vmax, vmin)
from .materialx_nodes import NODE_IMPLEMENTATIONS, NodeCall, exclude, exclude_definitions, node

M_FLOAT_EPS = 1e-8
M_PI = math.pi
M_PI_INV = 1.0 / math.pi
FUJII_CONSTANT_1 = 0.5 - 2.0 / (3.0 * M_PI)
FUJII_CONSTANT_2 = 2.0 / 3.0 - 28.0 / (15.0 * M_PI)
AIRY_FRESNEL_ITERATIONS = 2
# MaterialX's `subsurface_bsdf` integrates the diffusion profile over a
# sphere of radius 1 / max(curvature, 0.01); curvature is taken as 0.
SUBSURFACE_RADIUS = 1.0 / 0.01
SUBSURFACE_SAMPLES = 32
THIRD = 1.0 / 3.0

Value = Any  # an IR Expr or a Variable (read once per use)


# --------------------------------------------------------------------------
# Small IR helpers
# --------------------------------------------------------------------------

def _static(value: Value) -> np.ndarray | None:
    """The literal value of ``value`` when it is a constant, else None."""
    return value.value if isinstance(value, Const) else None


def _static_bool(value: Value) -> bool | None:
    """A boolean input's value when known at lowering time.  The USD
    front-end writes booleans as ``int != 0``; a literal compared is known."""
    literal = _static(value)
    if literal is not None:
        return bool(literal)
    if isinstance(value, Call) and value.op == "ne" and len(value.args) == 2:
        a, b = (_static(x) for x in value.args)
        if a is not None and b is not None:
            return bool(np.any(a != b))
    return None


def _below_eps(weight: Value) -> bool | None:
    """MaterialX's ``weight < M_FLOAT_EPS`` early return, when static."""
    literal = _static(weight)
    return None if literal is None else bool(float(literal) < M_FLOAT_EPS)


def _sq(x: Value) -> Expr:
    return x * x


def _pow5(x: Value) -> Expr:
    x2 = x * x
    return x2 * x2 * x


def _pow6(x: Value) -> Expr:
    x2 = x * x
    return x2 * x2 * x2


def _clamp_eps(x: Value) -> Expr:
    return clamp(x, M_FLOAT_EPS, 1.0)


def _forward_facing(n: Value, v: Value) -> Expr:
    """mx_forward_facing_normal: N turned towards V."""
    return select(dot(n, v) < 0.0, -ir.as_expr(n), n)


def _rgb(value: Value) -> Expr:
    """A colour expression (floats splat, other triples re-interpreted)."""
    expr = ir.as_expr(value)
    return expr if expr.type == COLOR else call("to_color", expr)


def _mean(c: Value) -> Expr:
    return dot(c, ir.Const((THIRD, THIRD, THIRD), COLOR))


class _Emission:
    """The state of one `emit_surface`: the view vector, the memo that makes
    every closure emit its light-independent part once before the light loop
    and its per-light part once inside it, and variable naming."""

    def __init__(self, ctx: Any, view: Variable, n_world: Variable):
        self.ctx = ctx
        self.b = ctx.b
        self.V = view
        self.N_world = n_world
        self.L: Variable | None = None
        self._memo: dict[tuple, Any] = {}

    def let(self, name: str, value: Value) -> Variable:
        return self.b.var(name, value)

    def once(self, key: tuple, build: Callable[[], Any]) -> Any:
        if key not in self._memo:
            self._memo[key] = build()
        return self._memo[key]


# --------------------------------------------------------------------------
# Microfacet library (lib/mx_microfacet*.glsl)
# --------------------------------------------------------------------------

def ggx_dir_albedo_fit(n_dot_v: Value, alpha: Value) -> tuple[Expr, Expr]:
    """The (A, B) of mx_ggx_dir_albedo_analytic: albedo = F0 A + F90 B."""
    x, y = n_dot_v, alpha
    x2, y2 = x * x, y * y
    coeffs = ((0.1003, 0.9345, 1.0, 1.0), (-0.6303, -2.323, -1.765, 0.2281),
              (9.748, 2.229, 8.263, 15.94), (-2.038, -3.748, 11.53, -55.83),
              (29.34, 1.424, 28.96, 13.08), (-8.245, -0.7684, -7.507, 41.26),
              (-26.44, 1.436, -36.11, 54.9), (19.99, 0.2913, 15.86, 300.2),
              (-5.448, 0.6286, 33.37, -285.1))
    terms = (None, x, y, x * y, x2, y2, x2 * y, x * y2, x2 * y2)
    r = []
    for k in range(4):
        total: Expr = ir.as_expr(coeffs[0][k])
        for c, t in zip(coeffs[1:], terms[1:]):
            total = total + c[k] * t
        r.append(total)
    return saturate(r[0] / r[2]), saturate(r[1] / r[3])


def ggx_ndf(h_x: Value, h_y: Value, h_n: Value, alpha_x: Value, alpha_y: Value) -> Expr:
    """mx_ggx_NDF with the half vector in the (X, Y, N) frame."""
    ex, ey = h_x / alpha_x, h_y / alpha_y
    denom = ex * ex + ey * ey + h_n * h_n
    return 1.0 / (M_PI * alpha_x * alpha_y * (denom * denom))


def smith_lambda(n_dot_x: Value, alpha2: Value) -> Expr:
    """The square root shared by mx_ggx_smith_G2's two directions."""
    return sqrt(alpha2 + (1.0 - alpha2) * (n_dot_x * n_dot_x))


def ior_to_f0(ior: Value) -> Expr:
    return _sq((ior - 1.0) / (ior + 1.0))


def f0_to_ior(f0: Value) -> Expr:
    s = sqrt(clamp(f0, 0.01, 0.99))
    return (1.0 + s) / (1.0 - s)


def fresnel_schlick(cos_theta: Value, f0: Value, f90: Value, exponent: Value) -> Expr:
    """mx_fresnel_schlick with a variable exponent."""
    x = saturate(1.0 - cos_theta)
    return mix(f0, f90, x ** exponent)


def fresnel_dielectric(cos_theta: Value, ior: Value) -> Expr:
    """mx_fresnel_dielectric (1 under total internal reflection)."""
    c = cos_theta
    g2 = ior * ior + c * c - 1.0
    g = sqrt(g2)
    a = (g - c) / (g + c)
    b = ((g + c) * c - 1.0) / ((g - c) * c + 1.0)
    return select(g2 < 0.0, 1.0, 0.5 * (a * a) * (1.0 + b * b))


def fresnel_dielectric_polarized(em: _Emission, cos_theta: Value, ior: Value
                                 ) -> tuple[Variable, Variable]:
    """mx_fresnel_dielectric_polarized: (Rp, Rs)."""
    cos2 = em.let("mx_fdp_cos2", _sq(saturate(cos_theta)))
    sin2 = em.let("mx_fdp_sin2", 1.0 - cos2)
    t0 = em.let("mx_fdp_t0", vmax(ior * ior - sin2, 0.0))
    t1 = em.let("mx_fdp_t1", t0 + cos2)
    t2 = em.let("mx_fdp_t2", 2.0 * sqrt(t0) * cos_theta)
    rs = em.let("mx_fdp_Rs", (t1 - t2) / (t1 + t2))
    t3 = em.let("mx_fdp_t3", cos2 * t0 + sin2 * sin2)
    t4 = em.let("mx_fdp_t4", t2 * sin2)
    rp = em.let("mx_fdp_Rp", rs * (t3 - t4) / (t3 + t4))
    return rp, rs


def conductor_terms(em: _Emission, n: Value, k: Value) -> tuple[Variable, Variable]:
    """The light-independent part of the conductor Fresnel of complex index
    n + ik: (n^2 - k^2, 4 n^2 k^2)."""
    n2, k2 = n * n, k * k
    return em.let("mx_fc_n2_minus_k2", n2 - k2), em.let("mx_fc_4n2k2", 4.0 * (n * n) * k2)


def fresnel_conductor_polarized(em: _Emission, cos_theta: Value,
                                terms: tuple[Variable, Variable]) -> tuple[Variable, Variable]:
    """mx_fresnel_conductor_polarized: (Rp, Rs) per channel, from the
    `conductor_terms` of the index."""
    n2_minus_k2, four_n2k2 = terms
    cos2 = em.let("mx_fcp_cos2", _sq(saturate(cos_theta)))
    sin2 = em.let("mx_fcp_sin2", 1.0 - cos2)
    t0 = em.let("mx_fcp_t0", n2_minus_k2 - sin2)
    a2b2 = em.let("mx_fcp_a2b2", sqrt(t0 * t0 + four_n2k2))
    t1 = em.let("mx_fcp_t1", a2b2 + cos2)
    a = sqrt(vmax(0.5 * (a2b2 + t0), 0.0))
    t2 = em.let("mx_fcp_t2", 2.0 * a * cos_theta)
    rs = em.let("mx_fcp_Rs", (t1 - t2) / (t1 + t2))
    t3 = em.let("mx_fcp_t3", cos2 * a2b2 + sin2 * sin2)
    t4 = em.let("mx_fcp_t4", t2 * sin2)
    rp = em.let("mx_fcp_Rp", rs * (t3 - t4) / (t3 + t4))
    return rp, rs


def fresnel_conductor(em: _Emission, cos_theta: Value, terms: tuple[Variable, Variable]
                      ) -> Expr:
    """mx_fresnel_conductor: the mean of the two polarizations."""
    rp, rs = fresnel_conductor_polarized(em, cos_theta, terms)
    return 0.5 * (rp + rs)


def fresnel_hoffman_schlick(cos_theta: Value, f0: Value, f82: Value, f90: Value,
                            exponent: Value) -> Expr:
    """mx_fresnel_hoffman_schlick: Schlick with Hoffman's F82 tint."""
    cos_max = 1.0 / 7.0
    factor = 1.0 / (cos_max * (1.0 - cos_max) ** 6)
    x = saturate(cos_theta)
    a = mix(f0, f90, (1.0 - cos_max) ** ir.as_expr(exponent)) * (1.0 - f82) * factor
    return mix(f0, f90, (1.0 - x) ** ir.as_expr(exponent)) - a * x * _pow6(1.0 - x)


def _eval_sensitivity(opd: Value, shift: Value) -> Expr:
    """mx_eval_sensitivity: the Gaussian fits of the CIE XYZ sensitivities
    in the Fourier domain (Belcour and Barla 2017)."""
    phase = 2.0 * M_PI * opd
    val = np.array((5.4856e-13, 4.4201e-13, 5.2481e-13))
    pos = np.array((1.6810e+06, 1.7953e+06, 2.2084e+06))
    var = np.array((4.3278e+09, 9.3046e+09, 6.6121e+09))
    scale = tuple(float(v) for v in val * np.sqrt(2.0 * M_PI * var))
    xyz = (ir.Const(scale, COLOR) * call("cos", ir.Const(tuple(pos), COLOR) * phase + shift)
           * call("exp", ir.Const(tuple(-var), COLOR) * (phase * phase)))
    extra = (9.7470e-14 * math.sqrt(2.0 * M_PI * 4.5282e+09)
             * call("cos", 2.2399e+06 * phase + shift[0])
             * call("exp", -4.5282e+09 * (phase * phase)))
    return color(xyz[0] + extra, xyz[1], xyz[2]) / 1.0685e-7


@dataclass
class _FresnelData:
    """MaterialX's FresnelData: the model and its parameters (IR values),
    plus the thin film's light-independent terms once `prepare_airy` ran."""

    model: str                       # "dielectric" | "conductor" | "schlick"
    ior: Value = None                # colour (dielectric: the float splat)
    extinction: Value = None         # colour
    f0: Value = None
    f82: Value = None
    f90: Value = None
    exponent: Value = None
    tf_thickness: Value = None
    tf_ior: Value = None
    conductor: tuple | None = None   # `conductor_terms` of (ior, extinction)
    airy: dict | None = None

    @property
    def has_film(self) -> bool | None:
        """Whether the thin film is on: True/False when static, else None."""
        thickness = _static(self.tf_thickness)
        return None if thickness is None else bool(float(thickness) > 0.0)


def prepare_airy(em: _Emission, fd: _FresnelData) -> None:
    """The thin film's terms that do not depend on the light: the film and
    base indices, and the Brewster-angle cosine of the phase shift."""
    eta2 = em.let("mx_tf_eta2", vmax(fd.tf_ior, 1.0))
    schlick = fd.model == "schlick"
    eta3 = em.let("mx_tf_eta3", f0_to_ior(fd.f0) if schlick else _rgb(fd.ior))
    kappa3 = color(0.0) if schlick else _rgb(fd.extinction)
    fd.airy = {
        "eta2": eta2,
        "cos_b": em.let("mx_tf_cosB", call("cos", call("atan2", eta2, 1.0))),
        "inv_eta2_sq": em.let("mx_tf_inv_eta2_sq", _sq(1.0 / eta2)),
        "film_m": em.let("mx_tf_thickness_m", fd.tf_thickness * 1.0e-9),
    }
    if schlick:
        # (eta3 < eta2) ? pi : 0 per channel.
        fd.airy["phi23"] = em.let("mx_tf_phi23", M_PI * (1.0 - call("step", eta2, eta3)))
    else:
        fd.airy["R23"] = conductor_terms(em, eta3 / eta2, kappa3 / eta2)
        fd.airy["phase"] = _conductor_phase_terms(em, eta2, eta3, kappa3)


def _conductor_phase_terms(em: _Emission, eta1: Value, eta2: Value, kappa2: Value) -> dict:
    """The light-independent part of `_conductor_phase_polarized`."""
    k2 = em.let("mx_cph_k2", kappa2 / eta2)
    e22 = em.let("mx_cph_eta2sq", eta2 * eta2)
    return {"eta1": eta1, "k2": k2, "e22": e22,
            "A0": em.let("mx_cph_A0", e22 * (1.0 - k2 * k2)),
            "B0": em.let("mx_cph_B0", _sq(2.0 * e22 * k2)),
            "p_num": em.let("mx_cph_pnum", 2.0 * eta1 * e22),
            "p_den": em.let("mx_cph_pden", e22 * (1.0 + k2 * k2))}


def _conductor_phase_polarized(em: _Emission, cos_theta: Value, pre: dict
                               ) -> tuple[Expr, Expr]:
    """mx_fresnel_conductor_phase_polarized: (phiP, phiS) per channel, for
    incidence from index eta1 on eta2 + i kappa2 (`_conductor_phase_terms`)."""
    eta1, k2 = pre["eta1"], pre["k2"]
    sin2 = 1.0 - cos_theta * cos_theta
    a = em.let("mx_cph_A", pre["A0"] - eta1 * eta1 * sin2)
    b = em.let("mx_cph_B", sqrt(a * a + pre["B0"]))
    u = em.let("mx_cph_U", sqrt((a + b) / 2.0))
    v = em.let("mx_cph_V", vmax(color(0.0), sqrt((b - a) / 2.0)))
    uv2 = em.let("mx_cph_UV2", u * u + v * v)
    phi_s = _atan2_rgb(2.0 * eta1 * v * cos_theta, uv2 - _sq(eta1 * cos_theta))
    phi_p = _atan2_rgb(pre["p_num"] * cos_theta * (2.0 * k2 * u - (1.0 - k2 * k2) * v),
                       _sq(pre["p_den"] * cos_theta) - eta1 * eta1 * uv2)
    return phi_p, phi_s


def _atan2_rgb(y: Value, x: Value) -> Expr:
    return color(call("atan2", y[0], x[0]), call("atan2", y[1], x[1]),
                 call("atan2", y[2], x[2]))


def fresnel_airy(em: _Emission, cos_theta: Value, fd: _FresnelData) -> Variable:
    """mx_fresnel_airy: thin-film iridescence over the base Fresnel model
    (Belcour and Barla 2017), vacuum outside, two orders."""
    if fd.airy is None:
        prepare_airy(em, fd)
    pre = fd.airy
    eta2 = pre["eta2"]
    schlick = fd.model == "schlick"
    cos_t = em.let("mx_tf_cosT", sqrt(1.0 - (1.0 - cos_theta * cos_theta) * pre["inv_eta2_sq"]))
    rp12, rs12 = fresnel_dielectric_polarized(em, cos_theta, eta2)
    tir = cos_t <= 0.0
    r12p = em.let("mx_tf_R12p", select(tir, 1.0, rp12))
    r12s = em.let("mx_tf_R12s", select(tir, 1.0, rs12))
    t121p, t121s = 1.0 - r12p, 1.0 - r12s
    if schlick:
        f = em.let("mx_tf_f", fresnel_hoffman_schlick(cos_t, fd.f0, fd.f82, fd.f90,
                                                      fd.exponent))
        r23p = r23s = em.let("mx_tf_R23", 0.5 * f)
        phi23p = phi23s = pre["phi23"]
    else:
        r23p, r23s = fresnel_conductor_polarized(em, cos_t, pre["R23"])
        phi23p, phi23s = _conductor_phase_polarized(em, cos_t, pre["phase"])
        phi23p, phi23s = em.let("mx_tf_phi23p", phi23p), em.let("mx_tf_phi23s", phi23s)
    phi21p = select(cos_theta < pre["cos_b"], 0.0, M_PI)
    phi21s = M_PI
    r123p = em.let("mx_tf_r123p", vmax(sqrt(r12p * r23p), 0.0))
    r123s = em.let("mx_tf_r123s", vmax(sqrt(r12s * r23s), 0.0))
    opd = em.let("mx_tf_opd", 2.0 * eta2 * cos_t * pre["film_m"])

    total: Expr = color(0.0)
    for r12, t121, r23, r123, phi23, phi21 in ((r12p, t121p, r23p, r123p, phi23p, phi21p),
                                               (r12s, t121s, r23s, r123s, phi23s, phi21s)):
        # m = 0: the DC term; m > 0: pairs of diracs of the spectral
        # anti-aliasing, one per order.
        rdc = em.let("mx_tf_Rdc", _sq(t121) * r23 / (1.0 - r12 * r23))
        total = total + r12 + rdc
        cm: Expr = rdc - t121
        for m in range(1, AIRY_FRESNEL_ITERATIONS + 1):
            cm = em.let("mx_tf_Cm", cm * r123)
            sm = 2.0 * _eval_sensitivity(float(m) * opd, float(m) * (phi23 + phi21))
            total = total + cm * sm
    xyz = em.let("mx_tf_I", 0.5 * total)
    x, y, z = xyz[0], xyz[1], xyz[2]
    rgb = color(2.3706743 * x - 0.9000405 * y - 0.4706338 * z,
                -0.5138850 * x + 1.4253036 * y + 0.0885814 * z,
                0.0052982 * x - 0.0146949 * y + 1.0093968 * z)
    return em.let("mx_tf_F", saturate(rgb))


def compute_fresnel(em: _Emission, cos_theta: Value, fd: _FresnelData) -> Expr:
    """mx_compute_fresnel: the thin film when its thickness is positive,
    else the model's own Fresnel."""
    film = fd.has_film
    if film is not False:
        airy = fresnel_airy(em, cos_theta, fd)
        if film:
            return airy.ref()
    if fd.model == "dielectric":
        plain: Expr = color(fresnel_dielectric(cos_theta, fd.ior))
    elif fd.model == "conductor":
        plain = fresnel_conductor(em, cos_theta, fd.conductor)
    else:
        plain = fresnel_hoffman_schlick(cos_theta, fd.f0, fd.f82, fd.f90, fd.exponent)
    if film is None:
        return select(fd.tf_thickness > 0.0, airy, plain)
    return plain


# --------------------------------------------------------------------------
# Closure objects
# --------------------------------------------------------------------------

Throughput = Any  # an IR colour, or the Python floats 0.0 / 1.0 (uniform)


@dataclass
class Scatter:
    """A BSDF's reflection-pass result for the current light: the diffuse
    and specular parts of its response (None: zero) and its throughput."""

    diffuse: Value | None
    specular: Value | None
    throughput: Throughput


def _scale(response: Value | None, factor: Throughput) -> Value | None:
    if response is None or (isinstance(factor, float) and factor == 0.0):
        return None
    if isinstance(factor, float) and factor == 1.0:
        return response
    return response * factor


def _plus(a: Value | None, b: Value | None) -> Value | None:
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def _t_expr(t: Throughput) -> Expr:
    return color(t) if isinstance(t, float) else ir.as_expr(t)


def _t_mul(a: Throughput, b: Throughput) -> Throughput:
    if isinstance(a, float) and isinstance(b, float):
        return a * b
    if isinstance(a, float):
        return 0.0 if a == 0.0 else (b if a == 1.0 else a * b)
    if isinstance(b, float):
        return 0.0 if b == 0.0 else (a if b == 1.0 else a * b)
    return a * b


class BSDF:
    """A bidirectional scattering distribution function (MaterialX ``BSDF``).

    `prepare` emits the light-independent part before the light loop and
    returns the throughput when it does not depend on the light (None when
    it does: the microfacet lobes' energy compensation reads ``V.H``);
    `scatter` emits the response and throughput for the current light
    inside the loop.  Both run once per closure however often the graph
    reuses it.
    """

    def prepare(self, em: _Emission) -> Throughput | None:
        return em.once(("prepare", id(self)), lambda: self._prepare(em))

    def scatter(self, em: _Emission) -> Scatter:
        return em.once(("scatter", id(self)), lambda: self._scatter(em))

    def _prepare(self, em: _Emission) -> Throughput | None:
        raise NotImplementedError

    def _scatter(self, em: _Emission) -> Scatter:
        raise NotImplementedError


class _NoBSDF(BSDF):
    """An unconnected BSDF input: MaterialX's ``BSDF(vec3(0), vec3(1))``."""

    def _prepare(self, em):
        return 1.0

    def _scatter(self, em):
        return Scatter(None, None, 1.0)


NO_BSDF = _NoBSDF()


def _bsdf(value: Any) -> BSDF:
    return NO_BSDF if value is None else value


def _hoist(em: _Emission, name: str, t: Throughput) -> Throughput:
    """A throughput assigned once (floats and variables stay as they are)."""
    return t if isinstance(t, (float, Variable)) else em.let(name, t)


class _Leaf(BSDF):
    """A BSDF node evaluated from its inputs (the pbrlib ``*_bsdf`` nodes).

    ``lobe`` says which UsdLux multiplier scales its response.  Subclasses
    fill ``self.p`` (light-independent variables) in `_setup` and return
    (response, throughput or None when it is light-independent) from
    `_light`; MaterialX's ``if (weight < M_FLOAT_EPS) return;`` gate is
    applied here, statically when the weight is a constant.
    """

    lobe = "specular"
    name = "bsdf"
    # What MaterialX leaves when the weight gate or a "T" scatter mode
    # returns early: diffuse and conductor nodes zero the throughput before
    # returning, the dielectric, Schlick and sheen nodes keep the initial 1.
    gated_throughput: float = 1.0
    # The throughput when it is a constant (None: computed).
    constant_throughput: float | None = None

    def __init__(self, inputs: dict[str, Any], tokens: dict[str, str] | None = None):
        self.inputs = inputs
        self.tokens = tokens or {}
        self.p: dict[str, Any] = {}

    def _skip(self) -> bool:
        return False

    def _gated_statically(self) -> bool:
        return self._skip() or _below_eps(self.inputs["weight"]) is True

    def _gate(self) -> Expr | None:
        """The dynamic ``weight < M_FLOAT_EPS`` condition (None: static)."""
        if _below_eps(self.inputs["weight"]) is not None:
            return None
        return self.inputs["weight"] < M_FLOAT_EPS

    def _prepare(self, em):
        if self._gated_statically():
            return self.gated_throughput
        self._setup(em)
        thr = self._static_throughput(em)
        gate = self._gate()
        if thr is None or gate is None or (isinstance(thr, float)
                                           and thr == self.gated_throughput):
            return thr
        return em.let(f"mx_{self.name}_thr", select(gate, _t_expr(self.gated_throughput),
                                                    _t_expr(thr)))

    def _static_throughput(self, em: _Emission) -> Throughput | None:
        return self.constant_throughput

    def _scatter(self, em):
        static_thr = self.prepare(em)
        if self._gated_statically():
            return Scatter(None, None, static_thr)
        response, throughput = self._light(em)
        response = em.let(f"mx_{self.name}_resp", response)
        gate = self._gate()
        if gate is not None:
            response = em.let(f"mx_{self.name}_resp", select(gate, color(0.0), response))
        if static_thr is not None:
            throughput = static_thr
        else:
            throughput = _hoist(em, f"mx_{self.name}_thr", throughput)
            if gate is not None:
                throughput = em.let(f"mx_{self.name}_thr", select(
                    gate, _t_expr(self.gated_throughput), _t_expr(throughput)))
        if self.lobe == "diffuse":
            return Scatter(response, None, throughput)
        return Scatter(None, response, throughput)

    def _setup(self, em: _Emission) -> None:
        raise NotImplementedError

    def _light(self, em: _Emission) -> tuple[Expr, Throughput | None]:
        raise NotImplementedError

    # Shared setup: the normal turned to V and the clamped N.V.
    def _normal_and_nv(self, em: _Emission, view: Value) -> None:
        n_in = em.let(f"mx_{self.name}_Nin", self.inputs["normal"])
        self.p["N"] = em.let(f"mx_{self.name}_N", _forward_facing(n_in, view))
        self.p["NdotV"] = em.let(f"mx_{self.name}_NdotV", _clamp_eps(dot(self.p["N"], view)))
        self.p["N_in"] = n_in


class OrenNayarDiffuse(_Leaf):
    """``oren_nayar_diffuse_bsdf``: qualitative Oren-Nayar, or the
    energy-compensated EON form (Fujii's improved model plus a
    multiple-scattering lobe) when ``energy_compensation`` is on."""

    lobe = "diffuse"
    gated_throughput = 0.0
    constant_throughput = 0.0
    name = "oren_nayar"

    def _setup(self, em):
        self._normal_and_nv(em, em.V)
        r = em.let("mx_on_roughness", self.inputs["roughness"])
        self.p["roughness"] = r
        self.p["color"] = em.let("mx_on_color", self.inputs["color"])
        self.p["scale"] = em.let("mx_on_scale", self.inputs["weight"] * M_PI_INV)
        compensated = _static_bool(self.inputs["energy_compensation"])
        self.p["compensated"] = compensated
        if compensated is not False:
            nv = self.p["NdotV"]
            a = em.let("mx_eon_A", 1.0 / (1.0 + FUJII_CONSTANT_1 * r))
            self.p["eon_A"] = a
            avg = em.let("mx_eon_avg", a * (1.0 + FUJII_CONSTANT_2 * r))
            c = self.p["color"]
            ms_color = c * c * avg / (1.0 - c * vmax(0.0, 1.0 - avg))
            self.p["eon_ms"] = em.let("mx_eon_ms", ms_color
                                      * vmax(M_FLOAT_EPS, 1.0 - fujii_dir_albedo(nv, r, a))
                                      / vmax(M_FLOAT_EPS, 1.0 - avg))
        if compensated is not True:
            sigma2 = em.let("mx_on_sigma2", r * r)
            self.p["on_A"] = em.let("mx_on_A", 1.0 - 0.5 * (sigma2 / (sigma2 + 0.33)))
            self.p["on_B"] = em.let("mx_on_B", 0.45 * sigma2 / (sigma2 + 0.09))

    def _light(self, em):
        n, nv = self.p["N"], self.p["NdotV"]
        nl = em.let("mx_on_NdotL", _clamp_eps(dot(n, em.L)))
        lv = _clamp_eps(dot(em.L, em.V))
        s = em.let("mx_on_s", lv - nl * nv)
        compensated = self.p["compensated"]
        diffuse = None
        if compensated is not True:
            stinv = select(s > 0.0, s / vmax(nl, nv), 0.0)
            diffuse = (self.p["on_A"] + self.p["on_B"] * stinv) * self.p["color"]
        if compensated is not False:
            r = self.p["roughness"]
            stinv_c = select(s > 0.0, s / vmax(nl, nv), s)
            single = self.p["color"] * self.p["eon_A"] * (1.0 + r * stinv_c)
            multi = self.p["eon_ms"] * vmax(M_FLOAT_EPS,
                                            1.0 - fujii_dir_albedo(nl, r, self.p["eon_A"]))
            eon = single + multi
            diffuse = eon if diffuse is None else select(
                self.inputs["energy_compensation"], eon, diffuse)
        return diffuse * (self.p["scale"] * nl), None


def fujii_dir_albedo(cos_theta: Value, roughness: Value, a: Value) -> Expr:
    """mx_oren_nayar_fujii_diffuse_dir_albedo (``a`` = 1 / (1 + C1 r))."""
    b = roughness * a
    si = sqrt(vmax(0.0, 1.0 - cos_theta * cos_theta))
    g = (si * (call("acos", clamp(cos_theta, -1.0, 1.0)) - si * cos_theta)
         + 2.0 * ((si / cos_theta) * (1.0 - si * si * si) - si) / 3.0)
    return a + b * g * M_PI_INV


class BurleyDiffuse(_Leaf):
    """``burley_diffuse_bsdf``: Disney's diffuse with its retro-reflection."""

    lobe = "diffuse"
    gated_throughput = 0.0
    constant_throughput = 0.0
    name = "burley"

    def _setup(self, em):
        self._normal_and_nv(em, em.V)
        self.p["roughness"] = em.let("mx_burley_roughness", self.inputs["roughness"])
        self.p["scale"] = em.let("mx_burley_scale",
                                 self.inputs["color"] * (self.inputs["weight"] * M_PI_INV))
        self.p["schlick_v"] = em.let("mx_burley_schlick_v",
                                     _pow5(saturate(1.0 - self.p["NdotV"])))

    def _light(self, em):
        n = self.p["N"]
        nl = em.let("mx_burley_NdotL", _clamp_eps(dot(n, em.L)))
        l_dot_h = _clamp_eps(dot(em.L, normalize(em.L + em.V)))
        f90 = em.let("mx_burley_F90", 0.5 + 2.0 * self.p["roughness"] * _sq(l_dot_h))
        # mx_fresnel_schlick(cos, 1, F90) towards L and towards V.
        ref_l = mix(1.0, f90, _pow5(saturate(1.0 - nl)))
        ref_v = mix(1.0, f90, self.p["schlick_v"])
        return self.p["scale"] * (nl * (ref_l * ref_v)), None


class TranslucentBSDF(_Leaf):
    """``translucent_bsdf``: Lambertian transmission, lit from behind the
    surface (MaterialX evaluates it in the reflection pass about ``-N``)."""

    lobe = "diffuse"
    gated_throughput = 0.0
    constant_throughput = 0.0
    name = "translucent"

    def _setup(self, em):
        self.p["N"] = em.let("mx_translucent_N", -ir.as_expr(self.inputs["normal"]))
        self.p["scale"] = em.let("mx_translucent_scale",
                                 self.inputs["color"] * (self.inputs["weight"] * M_PI_INV))

    def _light(self, em):
        return self.p["scale"] * saturate(dot(self.p["N"], em.L)), None


class SubsurfaceBSDF(_Leaf):
    """``subsurface_bsdf``: MaterialX's direct term, the Burley diffusion
    profile integrated over a sphere of radius `SUBSURFACE_RADIUS` (flat
    curvature; module docstring), ``albedo * integral / pi``."""

    lobe = "diffuse"
    gated_throughput = 0.0
    constant_throughput = 0.0
    name = "subsurface"

    def _setup(self, em):
        self._normal_and_nv(em, em.V)
        shape = em.let("mx_sss_shape", 1.0 / vmax(_rgb(self.inputs["radius"]), 0.1))
        width = 2.0 * M_PI / SUBSURFACE_SAMPLES
        # The samples come in pairs +-x of equal distance: one weight each.
        profile = []
        for i in range(SUBSURFACE_SAMPLES // 2):
            x = -M_PI + (i + 0.5) * width
            dist = SUBSURFACE_RADIUS * abs(2.0 * math.sin(x * 0.5))
            r = ((call("exp", -shape * dist) + call("exp", -shape * dist / 3.0))
                 / max(dist, M_FLOAT_EPS))
            profile.append((x, em.let("mx_sss_R", r)))
        total: Expr = color(0.0)
        for _, r in profile:
            total = total + r
        inv_total = em.let("mx_sss_norm", 0.5 / total)
        self.p["profile"] = [(x, em.let("mx_sss_w", r * inv_total)) for x, r in profile]
        self.p["scale"] = em.let("mx_sss_scale", _rgb(self.inputs["color"])
                                 * (self.inputs["weight"] * M_PI_INV))

    def _light(self, em):
        cos_t = em.let("mx_sss_cos", clamp(dot(self.p["N"], em.L), -1.0, 1.0))
        sin_t = em.let("mx_sss_sin", sqrt(1.0 - cos_t * cos_t))
        total: Expr | None = None
        for x, w in self.p["profile"]:
            c, s = math.cos(x), math.sin(x)
            # max(cos(theta + x), 0) + max(cos(theta - x), 0)
            pair = vmax(cos_t * c - sin_t * s, 0.0) + vmax(cos_t * c + sin_t * s, 0.0)
            term = w * pair
            total = term if total is None else total + term
        return self.p["scale"] * total, None


class _Microfacet(_Leaf):
    """The GGX lobes (dielectric, conductor, generalized Schlick): the
    anisotropic NDF on the tangent frame, height-correlated G2, energy
    compensation; subclasses give the Fresnel data and the throughput."""

    lobe = "specular"

    def _skip(self):
        return self.tokens.get("scatter_mode", "R") == "T"

    def _setup(self, em):
        n_in = em.let(f"mx_{self.name}_Nin", self.inputs["normal"])
        retro = _static_bool(self.inputs["retroreflective"])
        view: Value = em.V
        if retro is not False:
            reflected = call("reflect", -em.V.ref(), n_in)
            view = em.let(f"mx_{self.name}_V", reflected if retro else select(
                self.inputs["retroreflective"], reflected, em.V))
        self.p["V"] = view
        n = em.let(f"mx_{self.name}_N", _forward_facing(n_in, view))
        self.p["N"] = n
        nv = em.let(f"mx_{self.name}_NdotV", _clamp_eps(dot(n, view)))
        self.p["NdotV"] = nv
        alpha = em.let(f"mx_{self.name}_alpha", clamp(self.inputs["roughness"], M_FLOAT_EPS, 1.0))
        ax = em.let(f"mx_{self.name}_ax", alpha[0])
        ay = em.let(f"mx_{self.name}_ay", alpha[1])
        avg = em.let(f"mx_{self.name}_avg_alpha", sqrt(ax * ay))
        self.p.update(ax=ax, ay=ay, avg=avg)
        a2 = em.let(f"mx_{self.name}_a2", avg * avg)
        self.p["a2"] = a2
        self.p["lambdaV"] = em.let(f"mx_{self.name}_lambdaV", smith_lambda(nv, a2))
        t_in = ir.as_expr(self.inputs["tangent"])
        x = em.let(f"mx_{self.name}_X", normalize(t_in - dot(t_in, n) * n))
        self.p["X"] = x
        self.p["Y"] = em.let(f"mx_{self.name}_Y", cross(n, x))
        a, b = ggx_dir_albedo_fit(nv, avg)
        self.p["A"] = em.let(f"mx_{self.name}_albedoA", a)
        self.p["B"] = em.let(f"mx_{self.name}_albedoB", b)
        ess = self.p["A"] + self.p["B"]
        self.p["ms"] = em.let(f"mx_{self.name}_ms", (1.0 - ess) / ess)
        self.p["fd"] = fd = self._fresnel_data(em)
        if fd.has_film is not False:
            prepare_airy(em, fd)
        self.p["scale"] = em.let(f"mx_{self.name}_scale", self._response_scale(em))

    def _fresnel_data(self, em) -> _FresnelData:
        raise NotImplementedError

    def _response_scale(self, em) -> Expr:
        return ir.as_expr(self.inputs["weight"])

    def _throughput(self, em, comp: Variable) -> Throughput:
        raise NotImplementedError

    def _light(self, em):
        n, v, nv = self.p["N"], self.p["V"], self.p["NdotV"]
        h = em.let(f"mx_{self.name}_H", normalize(em.L + v))
        nl = em.let(f"mx_{self.name}_NdotL", _clamp_eps(dot(n, em.L)))
        vh = em.let(f"mx_{self.name}_VdotH", _clamp_eps(dot(v, h)))
        d = ggx_ndf(dot(h, self.p["X"]), dot(h, self.p["Y"]), dot(h, n),
                    self.p["ax"], self.p["ay"])
        lambda_l = smith_lambda(nl, self.p["a2"])
        g = 2.0 * nl * nv / (lambda_l * nv + self.p["lambdaV"] * nl)
        f = em.let(f"mx_{self.name}_F", compute_fresnel(em, vh, self.p["fd"]))
        comp = em.let(f"mx_{self.name}_comp", 1.0 + f * self.p["ms"])
        # N.L cancels against the BRDF's denominator.
        response = (d * g / (4.0 * nv)) * (f * comp) * self.p["scale"]
        return response, self._throughput(em, comp)


class DielectricBSDF(_Microfacet):
    """``dielectric_bsdf``: GGX reflection with the dielectric Fresnel
    (transmission: module docstring)."""

    name = "dielectric"

    def _fresnel_data(self, em):
        ior = em.let("mx_dielectric_ior", self.inputs["ior"])
        self.p["F0"] = em.let("mx_dielectric_F0", ior_to_f0(ior))
        self.p["albedo"] = em.let("mx_dielectric_albedo",
                                  self.p["F0"] * self.p["A"] + self.p["B"])
        return _FresnelData("dielectric", ior=ior, extinction=color(0.0),
                            tf_thickness=self.inputs["thinfilm_thickness"],
                            tf_ior=self.inputs["thinfilm_ior"])

    def _response_scale(self, em):
        return vmax(_rgb(self.inputs["tint"]), 0.0) * self.inputs["weight"]

    def _throughput(self, em, comp):
        return 1.0 - self.p["albedo"] * comp * self.inputs["weight"]


class ConductorBSDF(_Microfacet):
    """``conductor_bsdf``: GGX with the exact conductor Fresnel."""

    name = "conductor"
    gated_throughput = 0.0
    constant_throughput = 0.0

    def _skip(self):
        return False

    def _fresnel_data(self, em):
        n = em.let("mx_conductor_n", _rgb(self.inputs["ior"]))
        k = em.let("mx_conductor_k", _rgb(self.inputs["extinction"]))
        fd = _FresnelData("conductor", ior=n, extinction=k,
                          tf_thickness=self.inputs["thinfilm_thickness"],
                          tf_ior=self.inputs["thinfilm_ior"])
        if fd.has_film is not True:
            fd.conductor = conductor_terms(em, n, k)
        return fd

    def _throughput(self, em, comp):
        return None


class GeneralizedSchlickBSDF(_Microfacet):
    """``generalized_schlick_bsdf``: GGX with Hoffman's F82-tinted Schlick
    Fresnel; its throughput is one minus the mean directional albedo."""

    name = "schlick"

    def _fresnel_data(self, em):
        f0 = em.let("mx_schlick_F0", vmax(_rgb(self.inputs["color0"]), 0.0))
        f82 = em.let("mx_schlick_F82", vmax(_rgb(self.inputs["color82"]), 0.0))
        f90 = em.let("mx_schlick_F90", vmax(_rgb(self.inputs["color90"]), 0.0))
        self.p["albedo"] = em.let("mx_schlick_albedo", f0 * self.p["A"] + f90 * self.p["B"])
        return _FresnelData("schlick", f0=f0, f82=f82, f90=f90,
                            exponent=em.let("mx_schlick_exponent", self.inputs["exponent"]),
                            tf_thickness=self.inputs["thinfilm_thickness"],
                            tf_ior=self.inputs["thinfilm_ior"])

    def _throughput(self, em, comp):
        return color(1.0 - _mean(self.p["albedo"] * comp) * self.inputs["weight"])


class SheenBSDF(_Leaf):
    """``sheen_bsdf``: Imageworks' sheen (Conty and Kulla 2017) for mode
    "conty_kulla", or Zeltner's LTC sheen (2022) for "zeltner"."""

    lobe = "specular"
    name = "sheen"

    def _setup(self, em):
        self._normal_and_nv(em, em.V)
        nv = self.p["NdotV"]
        zeltner = self.tokens.get("mode", "conty_kulla") == "zeltner"
        self.p["zeltner"] = zeltner
        r = ir.as_expr(self.inputs["roughness"])
        if zeltner:
            r = em.let("mx_sheen_roughness", clamp(r, 0.01, 1.0))
            albedo = zeltner_sheen_dir_albedo(nv, r)
            self.p["aInv"] = em.let("mx_sheen_aInv", zeltner_ltc_a_inv(nv, r))
            self.p["bInv"] = em.let("mx_sheen_bInv", zeltner_ltc_b_inv(nv, r))
            self._ltc_basis(em)
        else:
            r = em.let("mx_sheen_roughness", r)
            albedo = saturate(imageworks_sheen_dir_albedo(nv, r))
            inv = em.let("mx_sheen_inv_roughness", 1.0 / vmax(r, 0.005))
            self.p["inv_r"] = inv
            self.p["ndf_scale"] = em.let("mx_sheen_ndf_scale", (2.0 + inv) / (2.0 * M_PI))
        self.p["albedo"] = em.let("mx_sheen_albedo", albedo)
        scale = _rgb(self.inputs["color"]) * self.inputs["weight"]
        if zeltner:
            scale = scale * self.p["albedo"]
        self.p["scale"] = em.let("mx_sheen_scale", scale)
        self.p["throughput"] = em.let("mx_sheen_thr", color(
            1.0 - self.p["albedo"] * self.inputs["weight"]))

    def _static_throughput(self, em):
        return self.p["throughput"]

    def _ltc_basis(self, em):
        """mx_orthonormal_basis_ltc: X in the plane of V and N (Pixar's
        basis of N when V is N)."""
        n, nv = self.p["N"], self.p["NdotV"]
        xl = em.let("mx_sheen_Xl", em.V - n * nv)
        len_sq = em.let("mx_sheen_lenSq", dot(xl, xl))
        ok = len_sq > 0.0
        x_ltc = xl / sqrt(select(ok, len_sq, 1.0))  # (no 0/0 in the branch not taken)
        sign = em.let("mx_sheen_sign", select(n[2] < 0.0, -1.0, 1.0))
        a = em.let("mx_sheen_pa", -1.0 / (sign + n[2]))
        bb = em.let("mx_sheen_pb", n[0] * n[1] * a)
        x_pixar = vector(1.0 + sign * n[0] * n[0] * a, sign * bb, -sign * n[0])
        y_pixar = vector(bb, sign + n[1] * n[1] * a, -ir.as_expr(n[1]))
        x = em.let("mx_sheen_X", select(ok, x_ltc, x_pixar))
        self.p["X"] = x
        self.p["Y"] = em.let("mx_sheen_Y", select(ok, cross(n, x), y_pixar))

    def _light(self, em):
        n, nv = self.p["N"], self.p["NdotV"]
        if self.p["zeltner"]:
            wx = dot(self.p["X"], em.L)
            wy = dot(self.p["Y"], em.L)
            wz = em.let("mx_sheen_wz", dot(n, em.L))
            a_inv, b_inv = self.p["aInv"], self.p["bInv"]
            ox = em.let("mx_sheen_ox", a_inv * wx + b_inv * wz)
            oy = em.let("mx_sheen_oy", a_inv * wy)
            len_sq = em.let("mx_sheen_olen", ox * ox + oy * oy + wz * wz)
            brdf = vmax(wz, 0.0) * M_PI_INV * _sq(a_inv / len_sq)
            return self.p["scale"] * brdf, None
        h = normalize(em.L + em.V)
        nl = em.let("mx_sheen_NdotL", _clamp_eps(dot(n, em.L)))
        nh = _clamp_eps(dot(n, h))
        sin2 = 1.0 - nh * nh
        d = self.p["ndf_scale"] * sin2 ** (self.p["inv_r"] * 0.5)
        brdf = d / (4.0 * (nl + nv - nl * nv))
        return self.p["scale"] * (brdf * nl), None


def imageworks_sheen_dir_albedo(n_dot_v: Value, roughness: Value) -> Expr:
    """mx_imageworks_sheen_dir_albedo_analytic (before its clamp)."""
    x, y = n_dot_v, roughness
    num = (13.67300 - 68.78018 * x + 799.08825 * y - 905.00061 * x * y + 60.28956 * x * x
           + 1086.96473 * y * y)
    den = (1.0 + 61.57746 * x + 442.78211 * y + 2597.49308 * x * y + 121.81241 * x * x
           + 3045.55075 * y * y)
    return num / den


def zeltner_sheen_dir_albedo(x: Value, y: Value) -> Expr:
    """mx_zeltner_sheen_dir_albedo: a Gaussian fit in N.V per roughness."""
    s = y * (0.0206607 + 1.58491 * y) / (0.0379424 + y * (1.32227 + y))
    m = y * (-0.193854 + y * (-1.14885 + y * (1.7932 - 0.95943 * y * y))) / (0.046391 + y)
    o = y * (0.000654023 + (-0.0207818 + 0.119681 * y) * y) / (1.26264 + y * (-1.92021 + y))
    return call("exp", -0.5 * _sq((x - m) / s)) / (s * math.sqrt(2.0 * M_PI)) + o


def zeltner_ltc_a_inv(x: Value, y: Value) -> Expr:
    return (2.58126 * x + 0.813703 * y) * y / (1.0 + 0.310327 * x * x + 2.60994 * x * y)


def zeltner_ltc_b_inv(x: Value, y: Value) -> Expr:
    return (sqrt(1.0 - x) * (y - 1.0) * y * y * y
            / (0.0000254053 + 1.71228 * x - 1.71506 * x * y + 1.34174 * y * y))


def _mix_t(fg: Throughput, bg: Throughput, w: Value) -> Throughput:
    """``mix(bg, fg, w)`` of throughputs."""
    if isinstance(fg, float) and isinstance(bg, float) and fg == bg:
        return fg
    return mix(_t_expr(bg), _t_expr(fg), w)


def _add_t(a: Throughput, b: Throughput) -> Throughput:
    """``max(a + b - 1, 0)``: the throughput of a sum of BSDFs."""
    if isinstance(a, float) and isinstance(b, float):
        return max(a + b - 1.0, 0.0)
    if isinstance(a, float) and a == 1.0:
        return vmax(b, 0.0)
    if isinstance(b, float) and b == 1.0:
        return vmax(a, 0.0)
    return vmax(_t_expr(a) + _t_expr(b) - 1.0, 0.0)


class LayerBSDF(BSDF):
    """``layer``: ``top + base * top.throughput``; throughputs multiply."""

    def __init__(self, top: Any, base: Any):
        self.top, self.base = _bsdf(top), _bsdf(base)

    def _prepare(self, em):
        tt, bt = self.top.prepare(em), self.base.prepare(em)
        if tt is None or bt is None:
            return None
        return _hoist(em, "mx_layer_thr", _t_mul(tt, bt))

    def _scatter(self, em):
        static_thr = self.prepare(em)
        top, base = self.top.scatter(em), self.base.scatter(em)
        thr = top.throughput
        return _let_scatter(em, "layer", Scatter(
            _plus(top.diffuse, _scale(base.diffuse, thr)),
            _plus(top.specular, _scale(base.specular, thr)),
            static_thr if static_thr is not None else _t_mul(thr, base.throughput)))


class LayerVDF(BSDF):
    """``layer`` of a BSDF over a VDF: ``top.response * vdf.throughput``."""

    def __init__(self, top: Any, base: Any):
        self.top = _bsdf(top)
        self.base = base if base is not None else NO_VDF

    def _prepare(self, em):
        tt = self.top.prepare(em)
        return None if tt is None else _t_mul(tt, self.base.throughput)

    def _scatter(self, em):
        top = self.top.scatter(em)
        thr = self.base.throughput
        return Scatter(_scale(top.diffuse, thr), _scale(top.specular, thr),
                       _t_mul(top.throughput, thr))


class MixBSDF(BSDF):
    """``mix``: ``mix(bg, fg, mix)`` of responses and throughputs."""

    def __init__(self, fg: Any, bg: Any, weight: Value):
        self.fg, self.bg, self.weight = _bsdf(fg), _bsdf(bg), weight

    def _prepare(self, em):
        ft, bt = self.fg.prepare(em), self.bg.prepare(em)
        self.w = em.let("mx_mix_w", self.weight)
        if ft is None or bt is None:
            return None
        return _hoist(em, "mx_mix_thr", _mix_t(ft, bt, self.w))

    def _scatter(self, em):
        static_thr = self.prepare(em)
        fg, bg = self.fg.scatter(em), self.bg.scatter(em)

        def blend(a, b):  # mix(b, a, w)
            if a is None and b is None:
                return None
            return mix(color(0.0) if b is None else b, color(0.0) if a is None else a,
                       self.w)
        thr = static_thr if static_thr is not None else _mix_t(fg.throughput, bg.throughput,
                                                               self.w)
        return _let_scatter(em, "mix", Scatter(blend(fg.diffuse, bg.diffuse),
                                               blend(fg.specular, bg.specular), thr))


class AddBSDF(BSDF):
    """``add``: responses add; throughput ``max(t1 + t2 - 1, 0)``."""

    def __init__(self, a: Any, b: Any):
        self.a, self.b = _bsdf(a), _bsdf(b)

    def _prepare(self, em):
        at, bt = self.a.prepare(em), self.b.prepare(em)
        if at is None or bt is None:
            return None
        return _hoist(em, "mx_add_thr", _add_t(at, bt))

    def _scatter(self, em):
        static_thr = self.prepare(em)
        a, b = self.a.scatter(em), self.b.scatter(em)
        thr = static_thr if static_thr is not None else _add_t(a.throughput, b.throughput)
        return _let_scatter(em, "add", Scatter(_plus(a.diffuse, b.diffuse),
                                               _plus(a.specular, b.specular), thr))


class MultiplyBSDF(BSDF):
    """``multiply``: the response scaled by the weight clamped to [0, 1];
    the throughput is the input's."""

    def __init__(self, inner: Any, weight: Value):
        self.inner, self.weight = _bsdf(inner), weight

    def _prepare(self, em):
        thr = self.inner.prepare(em)
        self.w = em.let("mx_mul_w", saturate(self.weight))
        return thr

    def _scatter(self, em):
        inner = self.inner.scatter(em)
        return _let_scatter(em, "mul", Scatter(_scale(inner.diffuse, self.w),
                                               _scale(inner.specular, self.w),
                                               inner.throughput))


def _let_scatter(em: _Emission, name: str, s: Scatter) -> Scatter:
    """Assign a combinator's results once, so shared closures are not
    re-evaluated per use."""
    d = None if s.diffuse is None else em.let(f"mx_{name}_diffuse", s.diffuse)
    sp = None if s.specular is None else em.let(f"mx_{name}_specular", s.specular)
    return Scatter(d, sp, _hoist(em, f"mx_{name}_thr", s.throughput))


class VDF:
    """A volume distribution function (``anisotropic_vdf``).  MaterialX's
    GLSL sets it only in the transmission pass, so for direct light it is
    the initial ``VDF(0, 1)``: no response, throughput 1."""

    throughput: Throughput = 1.0

    def __init__(self, inputs: dict[str, Any] | None = None):
        self.inputs = inputs or {}


NO_VDF = VDF()


# ----------------------------------------------------------------- EDFs

class EDF:
    """An emission distribution function: `emission` gives the radiance
    emitted towards V (a colour), or None for none; light-independent."""

    def emission(self, em: _Emission) -> Value | None:
        return em.once(("emission", id(self)), lambda: self._emission(em))

    def _emission(self, em: _Emission) -> Value | None:
        raise NotImplementedError


def _edf_emission(edf: Any, em: _Emission) -> Value | None:
    return None if edf is None else edf.emission(em)


class UniformEDF(EDF):
    """``uniform_edf``: the same radiance in every direction."""

    def __init__(self, colour: Value):
        self.colour = colour

    def _emission(self, em):
        return em.let("mx_edf_uniform", _rgb(self.colour))


class GeneralizedSchlickEDF(EDF):
    """``generalized_schlick_edf``: the base EDF attenuated by
    ``mix(color0, color90, (1 - N.V)^exponent)`` about the surface's
    face-forwarded world normal."""

    def __init__(self, color0: Value, color90: Value, exponent: Value, base: Any):
        self.color0, self.color90, self.exponent, self.base = color0, color90, exponent, base

    def _emission(self, em):
        base = _edf_emission(self.base, em)
        if base is None:
            return None
        n = _forward_facing(em.N_world, em.V)
        nv = _clamp_eps(dot(n, em.V))
        return em.let("mx_edf_schlick", base * fresnel_schlick(nv, self.color0, self.color90,
                                                               self.exponent))


class MixEDF(EDF):
    """``mix`` of two EDFs: ``mix(bg, fg, weight)`` of their emission (an
    absent side emits nothing)."""

    def __init__(self, fg: Any, bg: Any, weight: Value):
        self.fg, self.bg, self.weight = fg, bg, weight

    def _emission(self, em):
        fg, bg = _edf_emission(self.fg, em), _edf_emission(self.bg, em)
        if fg is None and bg is None:
            return None
        return em.let("mx_edf_mix", mix(color(0.0) if bg is None else bg,
                                        color(0.0) if fg is None else fg, self.weight))


class AddEDF(EDF):
    """``add`` of two EDFs: the sum of their emission."""

    def __init__(self, a: Any, b: Any):
        self.a, self.b = a, b

    def _emission(self, em):
        total = _plus(_edf_emission(self.a, em), _edf_emission(self.b, em))
        return None if total is None else em.let("mx_edf_add", total)


class MultiplyEDF(EDF):
    """``multiply`` of an EDF: the weight is not clamped."""

    def __init__(self, inner: Any, weight: Value):
        self.inner, self.weight = inner, weight

    def _emission(self, em):
        inner = _edf_emission(self.inner, em)
        return None if inner is None else em.let("mx_edf_mul", inner * self.weight)


# -------------------------------------------------------- surfaceshaders

class SurfaceShader:
    """A MaterialX ``surfaceshader``: premultiplied colour and transparency
    (`Surface`, `UnlitSurface`, `MixSurface`)."""


class Surface(SurfaceShader):
    """The ``surface`` node: the triple (bsdf, edf, opacity)."""

    def __init__(self, bsdf: Any, edf: Any, opacity: Value):
        self.bsdf, self.edf, self.opacity = bsdf, edf, opacity


class UnlitSurface(SurfaceShader):
    """``surface_unlit``: colour ``emission * emission_color * opacity``,
    transparency ``mix(1, transmission * transmission_color, opacity)``."""

    def __init__(self, inputs: dict[str, Any]):
        self.inputs = inputs


class MixSurface(SurfaceShader):
    """``mix`` of surfaceshaders: colours and transparencies mix."""

    def __init__(self, fg: Any, bg: Any, weight: Value):
        self.fg, self.bg, self.weight = fg, bg, weight


def _surface_terms(shader: Any, weight: Value | None, b: Any
                   ) -> list[tuple[Value | None, SurfaceShader]]:
    """The leaves of a surfaceshader tree with their mix weights (None: 1)."""
    if shader is None:
        return []
    if isinstance(shader, MixSurface):
        w = b.var("mx_surface_mix", shader.weight)
        fg_w = w if weight is None else b.var("mx_surface_w", weight * w)
        bg_w = b.var("mx_surface_w", 1.0 - w if weight is None else weight * (1.0 - w))
        return _surface_terms(shader.fg, fg_w, b) + _surface_terms(shader.bg, bg_w, b)
    return [(weight, shader)]


def _times(weight: Value | None, value: Value) -> Value:
    return value if weight is None else weight * value


def emit_surface(ctx: Any, shader: Any) -> None:
    """Emit the body of a material program whose terminal is ``shader`` (a
    `SurfaceShader`, or None: MaterialX's zero surfaceshader - black and
    opaque).  Kind "surface" outputs ``Ci`` (emission plus, per light
    sample, ``Cl`` times the diffuse response times ``light_diffuse`` and
    the specular response times ``light_specular``, all premultiplied by
    opacity), ``Oi`` and ``N``; kind "opacity" only ``Oi``."""
    b = ctx.b
    if shader is not None and not isinstance(shader, SurfaceShader):
        ctx.diagnostics.warn("unsupported-shader", b.source or b.name,
                             f"a MaterialX material terminal must be a surfaceshader, "
                             f"not {type(shader).__name__}; rendering black")
        shader = None
    terms = _surface_terms(shader, None, b)
    b.output("Oi", _opacity(b, terms))
    if b.kind == "opacity":
        return

    incident = ctx.view_direction("world")
    n_world = b.var("mx_Nworld", ctx.normal("world"))
    view = b.var("mx_Vworld", -ir.as_expr(incident))
    em = _Emission(ctx, view, n_world)

    emission: Value | None = None
    lit: list[tuple[Variable | None, BSDF]] = []
    for weight, leaf in terms:
        if isinstance(leaf, Surface):
            scale = b.var("mx_surface_scale", _times(weight, _surface_opacity(leaf)))
            emitted = _edf_emission(leaf.edf, em)
            if emitted is not None:
                emission = _plus(emission, emitted * scale)
            if leaf.bsdf is not None:
                leaf.bsdf.prepare(em)
                lit.append((scale, leaf.bsdf))
        elif isinstance(leaf, UnlitSurface):
            i = leaf.inputs
            emitted = _rgb(i["emission_color"]) * (i["emission"] * i["opacity"])
            emission = _plus(emission, _times(weight, emitted))

    radiance: Value = color(0.0) if emission is None else b.var("mx_emission", emission)
    if lit:
        diffuse = b.var("mx_diffuse", color(0.0))
        specular = b.var("mx_specular", color(0.0))
        with b.illuminance():
            em.L = b.var("mx_L", b.light("L"))
            sum_d: Value | None = None
            sum_s: Value | None = None
            for scale, bsdf in lit:
                s = bsdf.scatter(em)
                sum_d = _plus(sum_d, _scale(s.diffuse, scale))
                sum_s = _plus(sum_s, _scale(s.specular, scale))
            cl = b.light("Cl")
            if sum_d is not None:
                b.set(diffuse, diffuse + cl * (b.light("light_diffuse") * sum_d))
            if sum_s is not None:
                b.set(specular, specular + cl * (b.light("light_specular") * sum_s))
        radiance = radiance + diffuse + specular
    b.output("Ci", radiance)
    b.output("N", call("to_normal", _forward_facing(n_world, view)))


def _surface_opacity(surface: Surface) -> Value:
    """The opacity a ``surface`` node applies: MaterialX's GLSL applies it
    only when a BSDF is connected (an emission-only surface is opaque)."""
    return 1.0 if surface.bsdf is None else surface.opacity


def _opacity(b: Any, terms: list) -> Expr:
    """MaterialX's output alpha, ``clamp(1 - mean(transparency), 0, 1)``."""
    if len(terms) == 1 and terms[0][0] is None and isinstance(terms[0][1], Surface):
        return saturate(_surface_opacity(terms[0][1]))
    transparency: Value | None = None
    for weight, leaf in terms:
        if isinstance(leaf, Surface):
            if leaf.bsdf is None:
                continue  # transparency stays 0
            t: Value = color(1.0 - ir.as_expr(leaf.opacity))
        else:
            i = leaf.inputs
            t = mix(color(1.0), _rgb(i["transmission_color"]) * i["transmission"],
                    i["opacity"])
        transparency = _plus(transparency, _times(weight, t))
    if transparency is None:  # no surface at all: MaterialX's zero shader
        return ir.as_expr(1.0)
    return saturate(1.0 - _mean(transparency))


# --------------------------------------------------------------------------
# Node registrations: closures
# --------------------------------------------------------------------------

def _leaf_inputs(c: NodeCall, *names: str) -> dict[str, Any]:
    return {name: c.inputs[name] for name in names}


@node("oren_nayar_diffuse_bsdf", closure=True)
def _oren_nayar_diffuse_bsdf(c: NodeCall) -> dict[str, Any]:
    return {"out": OrenNayarDiffuse(_leaf_inputs(
        c, "weight", "color", "roughness", "normal", "energy_compensation"))}


@node("burley_diffuse_bsdf", closure=True)
def _burley_diffuse_bsdf(c: NodeCall) -> dict[str, Any]:
    return {"out": BurleyDiffuse(_leaf_inputs(c, "weight", "color", "roughness", "normal"))}


@node("translucent_bsdf", closure=True)
def _translucent_bsdf(c: NodeCall) -> dict[str, Any]:
    return {"out": TranslucentBSDF(_leaf_inputs(c, "weight", "color", "normal"))}


@node("subsurface_bsdf", closure=True)
def _subsurface_bsdf(c: NodeCall) -> dict[str, Any]:
    return {"out": SubsurfaceBSDF(_leaf_inputs(
        c, "weight", "color", "radius", "anisotropy", "normal"))}


_MICROFACET_COMMON = ("weight", "roughness", "retroreflective", "thinfilm_thickness",
                      "thinfilm_ior", "normal", "tangent")


def _check_distribution(c: NodeCall) -> None:
    if c.tokens.get("distribution", "ggx") not in ("ggx", ""):
        c.warn("unsupported-input", f"distribution {c.tokens['distribution']!r} is not "
               "MaterialX's (only ggx exists); using ggx")


def _check_scatter_mode(c: NodeCall) -> dict[str, str]:
    mode = c.tokens.get("scatter_mode", "R") or "R"
    if mode not in ("R", "T", "RT"):
        c.warn("unsupported-input", f"scatter_mode {mode!r} is not R, T or RT; using R")
        mode = "R"
    return {"scatter_mode": mode}


@node("dielectric_bsdf", closure=True)
def _dielectric_bsdf(c: NodeCall) -> dict[str, Any]:
    _check_distribution(c)
    return {"out": DielectricBSDF(_leaf_inputs(c, "tint", "ior", *_MICROFACET_COMMON),
                                  _check_scatter_mode(c))}


@node("conductor_bsdf", closure=True)
def _conductor_bsdf(c: NodeCall) -> dict[str, Any]:
    _check_distribution(c)
    return {"out": ConductorBSDF(_leaf_inputs(c, "ior", "extinction", *_MICROFACET_COMMON))}


@node("generalized_schlick_bsdf", closure=True)
def _generalized_schlick_bsdf(c: NodeCall) -> dict[str, Any]:
    _check_distribution(c)
    return {"out": GeneralizedSchlickBSDF(
        _leaf_inputs(c, "color0", "color82", "color90", "exponent", *_MICROFACET_COMMON),
        _check_scatter_mode(c))}


@node("sheen_bsdf", closure=True)
def _sheen_bsdf(c: NodeCall) -> dict[str, Any]:
    mode = c.tokens.get("mode", "conty_kulla") or "conty_kulla"
    if mode not in ("conty_kulla", "zeltner"):
        c.warn("unsupported-input", f"sheen mode {mode!r} is not conty_kulla or zeltner; "
               "using conty_kulla")
        mode = "conty_kulla"
    return {"out": SheenBSDF(_leaf_inputs(c, "weight", "color", "roughness", "normal"),
                             {"mode": mode})}


@node("anisotropic_vdf", closure=True)
def _anisotropic_vdf(c: NodeCall) -> dict[str, Any]:
    return {"out": VDF(_leaf_inputs(c, "absorption", "scattering", "anisotropy"))}


@node("layer", closure=True)
def _layer(c: NodeCall) -> dict[str, Any]:
    base_type = c.definition.input("base").mx_type
    if base_type == "VDF":
        return {"out": LayerVDF(c.inputs.get("top"), c.inputs.get("base"))}
    return {"out": LayerBSDF(c.inputs.get("top"), c.inputs.get("base"))}


@node("mix", closure=True)
def _mix(c: NodeCall) -> dict[str, Any]:
    kind = c.definition.output_type
    fg, bg, w = c.inputs.get("fg"), c.inputs.get("bg"), c.inputs["mix"]
    if kind == "BSDF":
        return {"out": MixBSDF(fg, bg, w)}
    if kind == "EDF":
        return {"out": MixEDF(fg, bg, w)}
    if kind == "surfaceshader":
        return {"out": MixSurface(fg, bg, w)}
    raise KeyError(f"MaterialX mix of {kind} is not supported")


@node("add", closure=True)
def _add(c: NodeCall) -> dict[str, Any]:
    a, b = c.inputs.get("in1"), c.inputs.get("in2")
    if c.definition.output_type == "BSDF":
        return {"out": AddBSDF(a, b)}
    return {"out": AddEDF(a, b)}


@node("multiply", closure=True)
def _multiply(c: NodeCall) -> dict[str, Any]:
    inner, weight = c.inputs.get("in1"), c.inputs["in2"]
    if c.definition.output_type == "BSDF":
        return {"out": MultiplyBSDF(inner, weight)}
    return {"out": MultiplyEDF(inner, weight)}


@node("uniform_edf", closure=True)
def _uniform_edf(c: NodeCall) -> dict[str, Any]:
    return {"out": UniformEDF(c.inputs["color"])}


@node("generalized_schlick_edf", closure=True)
def _generalized_schlick_edf(c: NodeCall) -> dict[str, Any]:
    return {"out": GeneralizedSchlickEDF(c.inputs["color0"], c.inputs["color90"],
                                         c.inputs["exponent"], c.inputs.get("base"))}


@node("surface", closure=True)
def _surface(c: NodeCall) -> dict[str, Any]:
    return {"out": Surface(c.inputs.get("bsdf"), c.inputs.get("edf"), c.inputs["opacity"])}


@node("surface_unlit", closure=True)
def _surface_unlit(c: NodeCall) -> dict[str, Any]:
    return {"out": UnlitSurface(_leaf_inputs(c, "emission", "emission_color", "transmission",
                                             "transmission_color", "opacity"))}


@node("surfacematerial", closure=True)
def _surfacematerial(c: NodeCall) -> dict[str, Any]:
    if c.inputs.get("backsurfaceshader") is not None:
        c.warn("unsupported-input", "backsurfaceshader is ignored, as MaterialX's GLSL "
               "ignores it: back faces use surfaceshader")
    return {"out": c.inputs.get("surfaceshader")}


if "closure:dot" not in NODE_IMPLEMENTATIONS:
    @node("dot", closure=True)
    def _dot_closure(c: NodeCall) -> dict[str, Any]:
        """``dot`` of a shader: a pass-through."""
        return {"out": c.inputs.get("in")}


# --------------------------------------------------------------------------
# Node registrations: pbr value nodes
# --------------------------------------------------------------------------

@node("artistic_ior")
def _artistic_ior(c: NodeCall) -> dict[str, Any]:
    """Gulbrandsen's artist-friendly metallic Fresnel: reflectivity and edge
    colour to complex IOR."""
    b = c.b
    r = b.var("mx_aior_r", clamp(_rgb(c.inputs["reflectivity"]), 0.0, 0.99))
    r_sqrt = sqrt(r)
    n_min = (1.0 - r) / (1.0 + r)
    n_max = (1.0 + r_sqrt) / (1.0 - r_sqrt)
    ior = b.var("mx_aior_n", mix(n_max, n_min, _rgb(c.inputs["edge_color"])))
    k2 = ((ior + 1.0) * (ior + 1.0) * r - (ior - 1.0) * (ior - 1.0)) / (1.0 - r)
    return {"ior": ior.ref(), "extinction": sqrt(vmax(k2, 0.0))}


@node("roughness_anisotropy")
def _roughness_anisotropy(c: NodeCall) -> dict[str, Any]:
    """Scalar roughness and anisotropy to the GGX alpha pair."""
    b = c.b
    r = ir.as_expr(c.inputs["roughness"])
    a = b.var("mx_ra_anisotropy", c.inputs["anisotropy"])
    r2 = b.var("mx_ra_r2", clamp(r * r, M_FLOAT_EPS, 1.0))
    aspect = b.var("mx_ra_aspect", sqrt(1.0 - clamp(a, 0.0, 0.98)))
    aniso = float2(vmin(r2 / aspect, 1.0), r2 * aspect)
    return {"out": select(a > 0.0, aniso, float2(r2, r2))}


@node("roughness_dual")
def _roughness_dual(c: NodeCall) -> dict[str, Any]:
    """A (possibly one-sided) roughness pair to alphas: y < 0 copies x."""
    b = c.b
    r = b.var("mx_rd_roughness", c.inputs["roughness"])
    x = r[0]
    y = select(r[1] < 0.0, r[0], r[1])
    return {"out": float2(clamp(x * x, M_FLOAT_EPS, 1.0), clamp(y * y, M_FLOAT_EPS, 1.0))}


@node("blackbody")
def _blackbody(c: NodeCall) -> dict[str, Any]:
    """mx_blackbody: Kang et al.'s Planckian-locus cubics to CIE xy, then
    XYZ (Y = 1) to linear Rec.709, clamped at 0.  (The IR's ``blackbody``
    built-in is UsdLux's, normalised to luminance 1 over 1000-10000 K: a
    different function.)"""
    b = c.b
    t_k = b.var("mx_bb_T", clamp(c.inputs["temperature"], 800.0, 25000.0))
    t = b.var("mx_bb_t", 1000.0 / t_k)
    t2 = t * t
    t3 = t * t * t
    xc = b.var("mx_bb_xc", select(
        t_k < 4000.0, -0.2661239 * t3 - 0.2343580 * t2 + 0.8776956 * t + 0.179910,
        -3.0258469 * t3 + 2.1070379 * t2 + 0.2226347 * t + 0.240390))
    xc2 = xc * xc
    xc3 = xc * xc * xc
    yc = b.var("mx_bb_yc", select(
        t_k < 2222.0, -1.1063814 * xc3 - 1.34811020 * xc2 + 2.18555832 * xc - 0.20219683,
        select(t_k < 4000.0,
               -0.9549476 * xc3 - 1.37418593 * xc2 + 2.09137015 * xc - 0.16748867,
               3.0817580 * xc3 - 5.87338670 * xc2 + 3.75112997 * xc - 0.37001483)))
    safe_y = select(yc <= 0.0, 1.0, yc)
    x_ = xc / safe_y
    z_ = (1.0 - xc - yc) / safe_y
    rgb = color(3.2406 * x_ - 1.5372 - 0.4986 * z_,
                -0.9689 * x_ + 1.8758 + 0.0415 * z_,
                0.0557 * x_ - 0.2040 + 1.0570 * z_)
    return {"out": select(yc <= 0.0, color(1.0), vmax(rgb, 0.0))}


# --------------------------------------------------------------------------
# Exclusions (the coverage table's reasons)
# --------------------------------------------------------------------------

exclude("a hair BSDF (Chiang et al.) shades curves along their direction, and scene sync "
        "renders meshes and implicit surfaces only (BasisCurves are skipped)",
        "chiang_hair_bsdf", closure=True)
exclude("hair absorption/roughness helpers feed only chiang_hair_bsdf, which is not "
        "supported", "deon_hair_absorption_from_melanin", "chiang_hair_absorption_from_color",
        "chiang_hair_roughness")
exclude("a MaterialX light shader: the preview's lights are the stage's UsdLux lights",
        "light", "point_light", "directional_light", "spot_light", closure=True)
exclude("displacement moves geometry, which is frozen when a shot is baked",
        "displacement", closure=True)
exclude("a volume shader: the preview shades surfaces only", "volume", closure=True)
exclude_definitions("a dot of a displacement shader: displacement is not supported",
                    "ND_dot_displacementshader")
exclude_definitions("a dot of a volume shader: the preview shades surfaces only",
                    "ND_dot_volumeshader")
exclude_definitions("a dot of a light shader: the preview's lights are UsdLux lights",
                    "ND_dot_lightshader")


__all__ = ["BSDF", "EDF", "VDF", "Scatter", "SurfaceShader", "Surface", "UnlitSurface",
           "MixSurface", "OrenNayarDiffuse", "BurleyDiffuse", "TranslucentBSDF",
           "SubsurfaceBSDF", "DielectricBSDF", "ConductorBSDF", "GeneralizedSchlickBSDF",
           "SheenBSDF", "LayerBSDF", "LayerVDF", "MixBSDF", "AddBSDF", "MultiplyBSDF",
           "UniformEDF", "GeneralizedSchlickEDF", "MixEDF", "AddEDF", "MultiplyEDF",
           "NO_BSDF", "emit_surface", "ggx_dir_albedo_fit", "ggx_ndf", "fresnel_dielectric",
           "fresnel_conductor", "fresnel_hoffman_schlick", "fresnel_airy", "compute_fresnel"]
