"""GLSL source of the shading IR's built-ins (the GPU half of builtins.py).

Every function here reproduces the numpy implementation in `builtins.py` (or,
for the renderer built-ins, `ies_profile.py`, `environment_map.py` and
`textures.py`) in float32, so the dynamic program on the GPU agrees with the
interpreter that proves it (docs/architecture.md section 5, step 2).  Where GLSL's own
built-in differs from numpy's definition it is not used:

* ``pow`` of a negative base or of 0, ``smoothstep`` with equal edges, ``mod``
  by 0 and ``normalize`` of 0 are undefined in GLSL but total in the IR;
* Mesa's ``asin``/``acos`` are low-order approximations (errors ~4e-4 rad on
  llvmpipe) and ``atan`` ~3e-6, so Cephes' float32 polynomials (~1 ulp) are
  used instead;
* ``dot`` is spelled out as the left-to-right sum numpy computes (llvmpipe's
  built-in reorders it), which keeps products and sums bit-identical;
* hashing and stratified sampling are integer code and bit-exact, and so
  is the lookup3 hash under MaterialX's noises (``mx_*`` snippets), whose
  float steps are marked ``precise`` so the driver keeps numpy's order.

Snippets are emitted on demand: `library_source` returns the snippets a shader
uses, with their dependencies, in dependency order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from . import blackbody

__all__ = ["DEGREES", "RADIANS", "SNIPPETS", "bilinear_function", "environment_functions",
           "glsl_float", "glsl_int", "ies_function", "library_source", "search_code",
           "shadow_visibility_source", "wrap_int32"]

# numpy's float32 np.radians / np.degrees multiply by these float32 constants.
RADIANS = float(np.radians(np.float32(1.0)))
DEGREES = float(np.degrees(np.float32(1.0)))


def glsl_float(x: float) -> str:
    """A GLSL literal for the float32 value nearest ``x``: the shortest
    decimal of the exact double, so the literal parses back to the same bits."""
    v = float(np.float32(x))
    if math.isnan(v):
        return "uintBitsToFloat(0x7fc00000u)"
    if math.isinf(v):
        return "uintBitsToFloat(0x7f800000u)" if v > 0 else "uintBitsToFloat(0xff800000u)"
    text = repr(v)
    if "e" not in text and "." not in text:
        text += ".0"
    return f"({text})" if text.startswith("-") else text


def wrap_int32(x: int) -> int:
    """An IR integer (int64 in numpy) as the GLSL int with the same low 32
    bits: hashes in [2^31, 2^32) keep their bits, as uint32 casts need."""
    return ((int(x) + 2 ** 31) % 2 ** 32) - 2 ** 31


def glsl_int(x: int) -> str:
    v = wrap_int32(x)
    return f"({v})" if v < 0 else str(v)


@dataclass(frozen=True)
class Snippet:
    """One library function (or constant block) and the snippets it calls."""

    source: str
    requires: tuple[str, ...] = ()


def _vectorized(name: str, nargs: int, scalar: str = "float") -> str:
    """vec2/vec3/vec4 overloads applying the scalar ``name`` per component
    (the IR's elementwise semantics)."""
    out = []
    for n, comps in ((2, "xy"), (3, "xyz"), (4, "xyzw")):
        t = f"vec{n}"
        params = ", ".join(f"{t} a{i}" for i in range(nargs))
        parts = ", ".join(f"{name}(" + ", ".join(f"a{i}.{c}" for i in range(nargs)) + ")"
                          for c in comps[:n])
        out.append(f"{t} {name}({params}) {{ return {t}({parts}); }}")
    return "\n".join(out)


_CONSTANTS = f"""const float LS_PI = {glsl_float(math.pi)};
const float LS_TWO_PI = {glsl_float(2.0 * math.pi)};
const float LS_PIO2 = {glsl_float(math.pi / 2.0)};
const float LS_PIO4 = {glsl_float(math.pi / 4.0)};
const float LS_INF = uintBitsToFloat(0x7f800000u);
const float LS_RADIANS = {glsl_float(RADIANS)};
const float LS_DEGREES = {glsl_float(DEGREES)};
const float LS_RAD_TO_DEG = {glsl_float(180.0 / math.pi)};
const float LS_TWO_PI2 = {glsl_float(2.0 * math.pi * math.pi)};"""

_POW = """// builtins._safe_pow: a negative base keeps its sign for odd integral
// exponents, is real for even ones and 0 otherwise; 0^b is 1, 0 or inf.
float ls_pow(float a, float b) {
    if (a == 0.0) return b == 0.0 ? 1.0 : (b > 0.0 ? 0.0 : LS_INF);
    float m = pow(abs(a), b);
    if (a > 0.0) return m;
    if (floor(b) != b) return 0.0;
    float ab = abs(b);
    return (ab - 2.0 * floor(ab * 0.5)) == 1.0 ? -m : m;
}
""" + _vectorized("ls_pow", 2)

_MOD = """// builtins "mod": a - b floor(a / b), and a where b is 0.
float ls_mod(float a, float b) { return a - b * floor(a / (b == 0.0 ? 1.0 : b)); }
""" + _vectorized("ls_mod", 2) + """
int ls_mod(int a, int b) { return a - b * int(floor(float(a) / float(b == 0 ? 1 : b))); }"""

_SMOOTHSTEP = """// builtins._smoothstep: equal edges give a step at the edge.
float ls_smoothstep(float e0, float e1, float x) {
    float w = e1 - e0;
    if (w == 0.0) return x >= e0 ? 1.0 : 0.0;
    float t = min(max((x - e0) / w, 0.0), 1.0);
    return t * t * (3.0 - 2.0 * t);
}
""" + _vectorized("ls_smoothstep", 3)

_DOT = """// Left-to-right sums, as builtins._dot computes them.
float ls_dot(vec2 a, vec2 b) { return a.x * b.x + a.y * b.y; }
float ls_dot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
float ls_dot(vec4 a, vec4 b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }"""

_NORMALIZE = """// builtins._normalize: v / |v|, and 0 for the zero vector.
vec2 ls_normalize(vec2 v) { float n = sqrt(ls_dot(v, v)); return n > 0.0 ? v / n : vec2(0.0); }
vec3 ls_normalize(vec3 v) { float n = sqrt(ls_dot(v, v)); return n > 0.0 ? v / n : vec3(0.0); }
vec4 ls_normalize(vec4 v) { float n = sqrt(ls_dot(v, v)); return n > 0.0 ? v / n : vec4(0.0); }"""

_ASIN = """// Cephes asinf (~1 ulp); the argument is already clamped to [-1, 1].
float ls_asin(float x) {
    float a = abs(x);
    bool big = a > 0.5;
    float z = big ? 0.5 * (1.0 - a) : a * a;
    float r = big ? sqrt(z) : a;
    float p = ((((4.2163199048e-2 * z + 2.4181311049e-2) * z + 4.5470025998e-2) * z
                + 7.4953002686e-2) * z + 1.6666752422e-1) * z * r + r;
    if (big) p = LS_PIO2 - (p + p);
    return x < 0.0 ? -p : p;
}
""" + _vectorized("ls_asin", 1)

_ACOS = """// Cephes acosf in terms of ls_asin; the argument is clamped to [-1, 1].
float ls_acos(float x) {
    if (x < -0.5) return LS_PI - 2.0 * ls_asin(sqrt(0.5 * (1.0 + x)));
    if (x > 0.5) return 2.0 * ls_asin(sqrt(0.5 * (1.0 - x)));
    return LS_PIO2 - ls_asin(x);
}
""" + _vectorized("ls_acos", 1)

_ATAN2 = """// Cephes atanf (~1 ulp) and numpy's arctan2 quadrants, signed zeros
// included (the sign bit is read, so no compiler rewrite of -0.0 matters).
float ls_atan(float x) {
    float a = abs(x);
    float y0 = 0.0;
    float t = a;
    if (a > 2.414213562373095) { y0 = LS_PIO2; t = -1.0 / a; }
    else if (a > 0.4142135623730950) { y0 = LS_PIO4; t = (a - 1.0) / (a + 1.0); }
    float z = t * t;
    float y = y0 + ((((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
                     - 3.33329491539e-1) * z * t + t);
    return x < 0.0 ? -y : y;
}
float ls_atan2(float y, float x) {
    bool y_negative = floatBitsToInt(y) < 0;
    bool x_negative = floatBitsToInt(x) < 0;
    if (y == 0.0) return x_negative ? (y_negative ? -LS_PI : LS_PI) : y;
    if (x == 0.0) return y_negative ? -LS_PIO2 : LS_PIO2;
    float r = ls_atan(y / x);
    if (x < 0.0) r += y_negative ? -LS_PI : LS_PI;
    return r;
}"""

_HASH = """// builtins._pcg_hash / _hash: PCG's output permutation on uint (bit-exact).
uint ls_pcg(uint x) {
    uint state = x * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
int ls_hash(int seed, int salt) {
    return int(ls_pcg(uint(seed) ^ (ls_pcg(uint(salt)) * 0x9E3779B9u)));
}"""

_SAMPLE_2D = """// builtins._sample_2d: Hammersley point k of count, rotated per point
// (Cranley-Patterson).  Every step is exact in float32, so this is bit-exact.
vec2 ls_sample_2d(int seed, int k, int count, int salt) {
    uint h1 = uint(ls_hash(seed, salt));
    uint h2 = ls_pcg(h1);
    vec2 rot = vec2(float(h1 >> 8u), float(h2 >> 8u)) / 16777216.0;
    vec2 base = vec2((float(k) + 0.5) / float(max(count, 1)),
                     float(bitfieldReverse(uint(k))) * 2.3283064365386963e-10);
    vec2 u = base + rot;
    return u - floor(u);
}"""


def _blackbody_snippet() -> str:
    rgb = np.asarray(blackbody.TABLE_RGB, np.float64)
    slope = np.asarray(blackbody.TABLE_SLOPE, np.float64)
    n = len(rgb)

    def table(name: str, rows: np.ndarray) -> str:
        entries = ",\n    ".join("vec3(" + ", ".join(glsl_float(v) for v in row) + ")"
                                 for row in rows)
        return f"const vec3 {name}[{n}] = vec3[{n}](\n    {entries});"

    return f"""// blackbody.blackbody_rgb: cubic Hermite through pxr's table every
// {blackbody.TABLE_STEP:g} K (slopes per table step), clamped to
// {blackbody.T_MIN:g}..{blackbody.T_MAX:g} K.
{table("LS_BB_RGB", rgb)}
{table("LS_BB_SLOPE", slope)}
vec3 ls_blackbody(float kelvin) {{
    float x = (clamp(kelvin, {glsl_float(blackbody.T_MIN)}, {glsl_float(blackbody.T_MAX)})
               - {glsl_float(blackbody.T_MIN)}) / {glsl_float(blackbody.TABLE_STEP)};
    int i = clamp(int(floor(x)), 0, {n - 2});
    float u = x - float(i);
    float u2 = u * u;
    float u3 = u2 * u;
    vec3 rgb = (2.0 * u3 - 3.0 * u2 + 1.0) * LS_BB_RGB[i] + (u3 - 2.0 * u2 + u) * LS_BB_SLOPE[i]
             + (-2.0 * u3 + 3.0 * u2) * LS_BB_RGB[i + 1] + (u3 - u2) * LS_BB_SLOPE[i + 1];
    return max(rgb, vec3(0.0));
}}"""


_FINITE = """// builtins "finite_or_zero"; also what the interpreter writes for a
// non-finite output component.
float ls_finite(float x) { return isnan(x) || isinf(x) ? 0.0 : x; }
""" + _vectorized("ls_finite", 1) + """
// 1 where a shading sample's colour was not finite (and written as 0): the
// alpha of a shading pass, summed like the colour, so the resolve can mark
// the pixels it reaches and the session report them - never dropped silently.
float ls_non_finite(vec3 c) { return any(isnan(c)) || any(isinf(c)) ? 1.0 : 0.0; }
"""

# The shadow lookup (paper 6.1) runs in a pass of its own, once per light
# and refinement level (`shadow_visibility_source`, graph/shadow_maps.py):
# a light shader only reads each sample's visibility.  Compiled into every
# light shader - and once per light sample of the unrolled loop - the
# lookup's unrolled filter loops (92 texel fetches, per light sample) were
# most of what llvmpipe compiled for a preview (issue 14: 28 of the demo's
# 45 s of compile, link and machine code for its 89 shade programs).
_SHADOW = """// SHADOW HOOKS (paper 6.1).  A full shader (the interpreter's oracle path)
// computes every light sample unoccluded, as the interpreter does for points
// without a shadow query (ShadingServices.shadow = None).  In the preview's
// sample-list mode the host binds each shading sample's visibility of the
// light: for a light with a shadow map, what the visibility pass looked up in
// the map at the sample's point P (graph/shadow_maps.py), laid out like this
// pass's target - the texel the fragment writes; for a dome, its visibility
// ray-cast at bake time, laid out like the channels.  The visibility depends
// on the point only (the hooks are called at P), so it is one number for all
// of a light's samples there, read once per sample (main() sets it).
#ifdef LS_SAMPLE_LIST
uniform int u_shadow_kind;          // 0 none, 1 per target texel (a shadow map's),
                                    // 2 per channel texel (the dome's baked visibility)
uniform sampler2D u_shadow_map;     // the samples' visibility
float ls_visibility = 1.0;          // this sample's
float ls_shadow_visibility() {
    if (u_shadow_kind == 0) return 1.0;
    ivec2 at = u_shadow_kind == 1 ? ivec2(gl_FragCoord.xy) : ls_sample_texel;
    return texelFetch(u_shadow_map, at, 0).r;
}
#endif
float ls_shadow_hook(vec3 p, vec3 target, int light_index) {
#ifdef LS_SAMPLE_LIST
    return ls_visibility;
#else
    return 1.0;
#endif
}
float ls_shadow_dir_hook(vec3 p, vec3 direction, int light_index) {
#ifdef LS_SAMPLE_LIST
    return ls_visibility;
#else
    return 1.0;
#endif
}"""

_VISIBILITY_HEAD = """#version 430 core
// The shadow-visibility pass (paper 6.1): per texel of a refinement level's
// radiance layout, the visibility of one light at that shading sample's
// point P, looked up in the light's shadow map - a cube atlas of distances
// from the light's centre (six faces side by side) for local lights, an
// orthographic map of depths along the light for distant ones.  Lookups
// are percentage-closer with a blocker search (PCSS): the penumbra widens
// with the light's size and the receiver's distance behind the blocker, so
// area lights cast soft shadows.
uniform sampler2D u_receivers;      // per texel: P, and w 1 where a sample is
uniform int u_shadow_projection;    // 1 cube atlas, 2 orthographic
uniform sampler2D u_shadow_map;
uniform vec3 u_shadow_center;       // cube: the light's centre
uniform vec3 u_shadow_f;            // ortho frame: along the light, right, up
uniform vec3 u_shadow_r;
uniform vec3 u_shadow_u;
uniform vec4 u_shadow_box;          // ortho: x0, y0, 1 / width, 1 / height
uniform int u_shadow_size;          // texels per cube face / ortho side
uniform float u_shadow_light_size;  // cube: light radius; ortho: tan(half angle)
uniform float u_shadow_texel;       // ortho: world size of a texel
layout(location = 0) out float ls_visibility;
"""
_SHADOW_TRANSLUCENT_UNIFORMS = """\
uniform int u_shadow_has_trans;     // 1: transparent casters have maps too
uniform sampler2D u_shadow_trans_depth;  // nearest transparent caster
uniform sampler2D u_shadow_trans;        // product of (1 - opacity) of them all
"""
_SHADOW_FETCH = """const vec3 LS_FACE_F[6] = vec3[6](vec3(1, 0, 0), vec3(-1, 0, 0), vec3(0, 1, 0),
                                  vec3(0, -1, 0), vec3(0, 0, 1), vec3(0, 0, -1));
const vec3 LS_FACE_R[6] = vec3[6](vec3(0, 0, -1), vec3(0, 0, 1), vec3(1, 0, 0),
                                  vec3(1, 0, 0), vec3(1, 0, 0), vec3(-1, 0, 0));
const vec3 LS_FACE_U[6] = vec3[6](vec3(0, 1, 0), vec3(0, 1, 0), vec3(0, 0, -1),
                                  vec3(0, 0, 1), vec3(0, 1, 0), vec3(0, 1, 0));
// The map's texel at (face, x, y), x and y clamped inside the face.
float ls_sh_fetch(int face, ivec2 t) {
    t = clamp(t, ivec2(0), ivec2(u_shadow_size - 1));
    return texelFetch(u_shadow_map, ivec2(face * u_shadow_size + t.x, t.y), 0).r;
}
"""
_SHADOW_TRANSLUCENCY = """\
// What transparent casters in front of the point let through (a 3x3 mean).
float ls_sh_translucency(int face, ivec2 centre, float depth, float bias) {
    if (u_shadow_has_trans == 0) return 1.0;
    float t = 0.0;
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            ivec2 c = clamp(centre + ivec2(i, j), ivec2(0), ivec2(u_shadow_size - 1));
            ivec2 at = ivec2(face * u_shadow_size + c.x, c.y);
            bool behind = texelFetch(u_shadow_trans_depth, at, 0).r < depth - bias;
            t += behind ? texelFetch(u_shadow_trans, at, 0).r : 1.0;
        }
    }
    return t / 9.0;
}
"""
# A shot whose shadow casters are all opaque has no translucency maps: the
# lookup leaves out their uniforms, samplers and gather ("model only what a
# scene requires").
_SHADOW_OPAQUE_CASTERS = """\
// Every shadow caster of the shot is opaque: nothing lets light through.
float ls_sh_translucency(int face, ivec2 centre, float depth, float bias) { return 1.0; }
"""
_SHADOW_LOOKUP = """float ls_shadow_lookup(vec3 p) {
    int face = 0;
    vec2 uv;
    float depth, texel_angle, bias, penumbra_per_depth;
    if (u_shadow_projection == 1) {
        vec3 d = p - u_shadow_center;
        vec3 a = abs(d);
        face = a.x >= a.y && a.x >= a.z ? (d.x > 0.0 ? 0 : 1)
             : a.y >= a.z ? (d.y > 0.0 ? 2 : 3) : (d.z > 0.0 ? 4 : 5);
        float w = dot(d, LS_FACE_F[face]);
        uv = vec2(dot(d, LS_FACE_R[face]), dot(d, LS_FACE_U[face])) / w * 0.5 + 0.5;
        depth = length(d);
        // A texel spans about 2 / size of the face plane at distance 1.
        texel_angle = 2.0 / float(u_shadow_size);
        bias = depth * texel_angle * 2.0 + 1e-4 * depth;
        penumbra_per_depth = u_shadow_light_size;  // divided by the blocker's distance below
    } else {
        uv = (vec2(dot(p, u_shadow_r), dot(p, u_shadow_u)) - u_shadow_box.xy) * u_shadow_box.zw;
        depth = dot(p, u_shadow_f);
        texel_angle = 0.0;
        bias = u_shadow_texel * 2.0 + 1e-4 * abs(depth);
        penumbra_per_depth = u_shadow_light_size;
    }
    vec2 at = uv * float(u_shadow_size);
    ivec2 centre = ivec2(floor(at));
    // Blocker search over a small window: the mean depth of what occludes.
    float blockers = 0.0, blocker_depth = 0.0;
    for (int j = -2; j <= 2; ++j) {
        for (int i = -2; i <= 2; ++i) {
            float stored = ls_sh_fetch(face, centre + ivec2(i, j) * 2);
            if (stored < depth - bias) { blockers += 1.0; blocker_depth += stored; }
        }
    }
    float through = ls_sh_translucency(face, centre, depth, bias);
    if (blockers == 0.0) return through;
    blocker_depth /= blockers;
    // Penumbra width in world units at the receiver, then in texels.
    float width = u_shadow_projection == 1
        ? penumbra_per_depth * (depth - blocker_depth) / max(blocker_depth, 1e-4)
        : penumbra_per_depth * (depth - blocker_depth);
    float texel_world = u_shadow_projection == 1 ? depth * texel_angle : u_shadow_texel;
    float radius = clamp(width / max(texel_world, 1e-8), 1.0, 12.0);
    float lit = 0.0;
    for (int j = -3; j <= 3; ++j) {
        for (int i = -3; i <= 3; ++i) {
            vec2 offset = vec2(i, j) * (radius / 3.0);
            float stored = ls_sh_fetch(face, ivec2(floor(at + offset)));
            lit += stored < depth - bias ? 0.0 : 1.0;
        }
    }
    return lit / 49.0 * through;
}
void main() {
    vec4 receiver = texelFetch(u_receivers, ivec2(gl_FragCoord.xy), 0);
    // A texel no sample occupies (the rows' padding) is lit.
    ls_visibility = receiver.w > 0.5 ? ls_shadow_lookup(receiver.xyz) : 1.0;
}
"""


def shadow_visibility_source(translucent: bool) -> str:
    """The fragment shader of the shadow-visibility pass: the PCSS lookup
    above at each texel's receiver point.  ``translucent``: the shot has
    transparent casters, whose two extra maps the lookup then reads."""
    if translucent:
        return (_VISIBILITY_HEAD + _SHADOW_TRANSLUCENT_UNIFORMS + _SHADOW_FETCH
                + _SHADOW_TRANSLUCENCY + _SHADOW_LOOKUP)
    return _VISIBILITY_HEAD + _SHADOW_FETCH + _SHADOW_OPAQUE_CASTERS + _SHADOW_LOOKUP


_LATLONG = """// environment_map.direction_to_st / st_to_direction (the lat-long frame).
vec2 ls_dir_to_st(vec3 d) {
    float lon = ls_atan2(d.x, d.z);
    float len = sqrt(ls_dot(d, d));
    float lat = ls_asin(clamp(d.y / max(len, 1e-30), -1.0, 1.0));
    return vec2(0.5 * (1.0 - lon / LS_PI), lat / LS_PI + 0.5);
}
vec3 ls_st_to_dir(vec2 st) {
    float lon = LS_PI * (1.0 - 2.0 * st.x);
    float lat = LS_PI * (st.y - 0.5);
    float c = cos(lat);
    return vec3(c * sin(lon), sin(lat), c * cos(lon));
}"""

_UNIFORM_ENV = """// interpreter._uniform_environment: a dome without a readable texture has
// unit radiance and is sampled uniformly over the sphere.
vec4 ls_env_uniform_sample(vec2 u) {
    float z = 1.0 - 2.0 * u.x;
    float r = sqrt(max(0.0, 1.0 - z * z));
    float phi = LS_TWO_PI * u.y;
    return vec4(r * cos(phi), r * sin(phi), z, 0.07957747154594767);
}"""


# MaterialX's noise library (builtins._mx_*): lookup3 on uint is bit-exact;
# the float steps are in builtins.py's order, and `precise` keeps the driver
# from re-associating them (Mesa folds `(t + 0.5) + 1.0` into `t + 1.5` once a
# loop is unrolled, which moves Worley distances by a few ulp).
_MX_HASH = """// builtins._mx_hash: Bob Jenkins' lookup3 (mix / final) on uint words.
uint ls_mx_rotl(uint x, uint k) { return (x << k) | (x >> (32u - k)); }
void ls_mx_bjmix(inout uint a, inout uint b, inout uint c) {
    a -= c; a ^= ls_mx_rotl(c, 4u); c += b;
    b -= a; b ^= ls_mx_rotl(a, 6u); a += c;
    c -= b; c ^= ls_mx_rotl(b, 8u); b += a;
    a -= c; a ^= ls_mx_rotl(c, 16u); c += b;
    b -= a; b ^= ls_mx_rotl(a, 19u); a += c;
    c -= b; c ^= ls_mx_rotl(b, 4u); b += a;
}
uint ls_mx_bjfinal(uint a, uint b, uint c) {
    c ^= b; c -= ls_mx_rotl(b, 14u);
    a ^= c; a -= ls_mx_rotl(c, 11u);
    b ^= a; b -= ls_mx_rotl(a, 25u);
    c ^= b; c -= ls_mx_rotl(b, 16u);
    a ^= c; a -= ls_mx_rotl(c, 4u);
    b ^= a; b -= ls_mx_rotl(a, 14u);
    c ^= b; c -= ls_mx_rotl(b, 24u);
    return c;
}
// The initial state of a key of n words: 0xdeadbeef + 4 n + 13.
uint ls_mx_seed(uint n) { return 0xdeadbeefu + (n << 2u) + 13u; }
uint ls_mx_hash(uint x) { uint s = ls_mx_seed(1u); return ls_mx_bjfinal(s + x, s, s); }
uint ls_mx_hash(uint x, uint y) { uint s = ls_mx_seed(2u); return ls_mx_bjfinal(s + x, s + y, s); }
uint ls_mx_hash(uint x, uint y, uint z) {
    uint s = ls_mx_seed(3u);
    return ls_mx_bjfinal(s + x, s + y, s + z);
}
uint ls_mx_hash(uint x, uint y, uint z, uint w) {
    uint s = ls_mx_seed(4u);
    uint a = s + x, b = s + y, c = s + z;
    ls_mx_bjmix(a, b, c);
    return ls_mx_bjfinal(a + w, b, c);
}
// int(floor(x)) as the bits uint() of it keeps; a hash as a float in [0, 1].
uint ls_mx_cell(float x) { return uint(int(floor(x))); }
float ls_mx_to01(uint bits) { return float(bits) / 4294967296.0; }"""

_MX_PERLIN = """// builtins._mx_perlin: gradient noise on the unit lattice, quintic fade.
float ls_mx_fade(float t) {
    precise float f = t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    return f;
}
float ls_mx_grad(uint h, float x, float y) {
    h &= 7u;
    float u = h < 4u ? x : y;
    float v = 2.0 * (h < 4u ? y : x);
    return ((h & 1u) != 0u ? -u : u) + ((h & 2u) != 0u ? -v : v);
}
float ls_mx_grad(uint h, float x, float y, float z) {
    h &= 15u;
    float u = h < 8u ? x : y;
    float v = h < 4u ? y : (h == 12u || h == 14u ? x : z);
    return ((h & 1u) != 0u ? -u : u) + ((h & 2u) != 0u ? -v : v);
}
vec3 ls_mx_grad3(uint h, float x, float y) {
    return vec3(ls_mx_grad(h & 255u, x, y), ls_mx_grad((h >> 8u) & 255u, x, y),
                ls_mx_grad((h >> 16u) & 255u, x, y));
}
vec3 ls_mx_grad3(uint h, float x, float y, float z) {
    return vec3(ls_mx_grad(h & 255u, x, y, z), ls_mx_grad((h >> 8u) & 255u, x, y, z),
                ls_mx_grad((h >> 16u) & 255u, x, y, z));
}
// The corner hashes of a cell: index + (i, j[, k]) with i, j, k in {0, 1}.
#define LS_MX_PERLIN2(T, GRAD, SCALE) \\
    uint X = ls_mx_cell(p.x), Y = ls_mx_cell(p.y); \\
    float fx = p.x - floor(p.x), fy = p.y - floor(p.y); \\
    float s = ls_mx_fade(fx), t = ls_mx_fade(fy); \\
    precise float s1 = 1.0 - s; \\
    precise T r = (1.0 - t) * (GRAD(ls_mx_hash(X, Y), fx, fy) * s1 \\
                             + GRAD(ls_mx_hash(X + 1u, Y), fx - 1.0, fy) * s) \\
                + t * (GRAD(ls_mx_hash(X, Y + 1u), fx, fy - 1.0) * s1 \\
                       + GRAD(ls_mx_hash(X + 1u, Y + 1u), fx - 1.0, fy - 1.0) * s); \\
    precise T scaled = SCALE * r; \\
    return scaled;
#define LS_MX_PERLIN3(T, GRAD, SCALE) \\
    uint X = ls_mx_cell(p.x), Y = ls_mx_cell(p.y), Z = ls_mx_cell(p.z); \\
    float fx = p.x - floor(p.x), fy = p.y - floor(p.y), fz = p.z - floor(p.z); \\
    float s = ls_mx_fade(fx), t = ls_mx_fade(fy), w = ls_mx_fade(fz); \\
    precise float s1 = 1.0 - s, t1 = 1.0 - t, w1 = 1.0 - w; \\
    float gx = fx - 1.0, gy = fy - 1.0, gz = fz - 1.0; \\
    precise T r = w1 * (t1 * (GRAD(ls_mx_hash(X, Y, Z), fx, fy, fz) * s1 \\
                              + GRAD(ls_mx_hash(X + 1u, Y, Z), gx, fy, fz) * s) \\
                        + t * (GRAD(ls_mx_hash(X, Y + 1u, Z), fx, gy, fz) * s1 \\
                               + GRAD(ls_mx_hash(X + 1u, Y + 1u, Z), gx, gy, fz) * s)) \\
                + w * (t1 * (GRAD(ls_mx_hash(X, Y, Z + 1u), fx, fy, gz) * s1 \\
                             + GRAD(ls_mx_hash(X + 1u, Y, Z + 1u), gx, fy, gz) * s) \\
                       + t * (GRAD(ls_mx_hash(X, Y + 1u, Z + 1u), fx, gy, gz) * s1 \\
                              + GRAD(ls_mx_hash(X + 1u, Y + 1u, Z + 1u), gx, gy, gz) * s)); \\
    precise T scaled = SCALE * r; \\
    return scaled;
float ls_mx_perlin(vec2 p) { LS_MX_PERLIN2(float, ls_mx_grad, 0.6616) }
vec3 ls_mx_perlin3(vec2 p) { LS_MX_PERLIN2(vec3, ls_mx_grad3, 0.6616) }
float ls_mx_perlin(vec3 p) { LS_MX_PERLIN3(float, ls_mx_grad, 0.982) }
vec3 ls_mx_perlin3(vec3 p) { LS_MX_PERLIN3(vec3, ls_mx_grad3, 0.982) }
#undef LS_MX_PERLIN2
#undef LS_MX_PERLIN3"""

_MX_CELL = """// builtins._mx_cell: one hash per lattice cell (three for vec3 results).
float ls_mx_cell_noise(float p) { return ls_mx_to01(ls_mx_hash(ls_mx_cell(p))); }
float ls_mx_cell_noise(vec2 p) { return ls_mx_to01(ls_mx_hash(ls_mx_cell(p.x), ls_mx_cell(p.y))); }
float ls_mx_cell_noise(vec3 p) {
    return ls_mx_to01(ls_mx_hash(ls_mx_cell(p.x), ls_mx_cell(p.y), ls_mx_cell(p.z)));
}
float ls_mx_cell_noise(vec4 p) {
    return ls_mx_to01(ls_mx_hash(ls_mx_cell(p.x), ls_mx_cell(p.y), ls_mx_cell(p.z),
                                 ls_mx_cell(p.w)));
}
vec3 ls_mx_cell_noise3(float p) {
    uint x = ls_mx_cell(p);
    return vec3(ls_mx_to01(ls_mx_hash(x, 0u)), ls_mx_to01(ls_mx_hash(x, 1u)),
                ls_mx_to01(ls_mx_hash(x, 2u)));
}
vec3 ls_mx_cell_noise3(vec2 p) {
    uint x = ls_mx_cell(p.x), y = ls_mx_cell(p.y);
    return vec3(ls_mx_to01(ls_mx_hash(x, y, 0u)), ls_mx_to01(ls_mx_hash(x, y, 1u)),
                ls_mx_to01(ls_mx_hash(x, y, 2u)));
}
vec3 ls_mx_cell_noise3(vec3 p) {
    uint s = ls_mx_seed(4u);
    uint a = s + ls_mx_cell(p.x), b = s + ls_mx_cell(p.y), c = s + ls_mx_cell(p.z);
    ls_mx_bjmix(a, b, c);
    return vec3(ls_mx_to01(ls_mx_bjfinal(a, b, c)), ls_mx_to01(ls_mx_bjfinal(a + 1u, b, c)),
                ls_mx_to01(ls_mx_bjfinal(a + 2u, b, c)));
}
vec3 ls_mx_cell_noise3(vec4 p) {
    uint s = ls_mx_seed(5u);
    uint a = s + ls_mx_cell(p.x), b = s + ls_mx_cell(p.y), c = s + ls_mx_cell(p.z);
    ls_mx_bjmix(a, b, c);
    a += ls_mx_cell(p.w);
    return vec3(ls_mx_to01(ls_mx_bjfinal(a, b, c)), ls_mx_to01(ls_mx_bjfinal(a, b + 1u, c)),
                ls_mx_to01(ls_mx_bjfinal(a, b + 2u, c)));
}"""

_MX_WORLEY = """// builtins._mx_worley: the nearest jittered feature points of the 3^d
// neighbouring cells (x-major), kept sorted in d.xyz; style 1 returns the
// cell noise of the nearest one.  Metric 0 Euclidean, 1 squared, 2 Manhattan,
// 3 Chebyshev.
float ls_mx_metric(vec2 d, int metric) {
    vec2 a = abs(d);
    return metric == 2 ? a.x + a.y : (metric == 3 ? max(a.x, a.y) : d.x * d.x + d.y * d.y);
}
float ls_mx_metric(vec3 d, int metric) {
    vec3 a = abs(d);
    return metric == 2 ? a.x + a.y + a.z
         : (metric == 3 ? max(max(a.x, a.y), a.z) : d.x * d.x + d.y * d.y + d.z * d.z);
}
// Insert distance `dist` of feature offset `diff` into the sorted `best`.
#define LS_MX_KEEP(V) \\
    float dist = ls_mx_metric(diff, metric); \\
    if (dist < best.x) { best.z = best.y; best.y = best.x; best.x = dist; nearest = diff; } \\
    else if (dist < best.y) { best.z = best.y; best.y = dist; } \\
    else if (dist < best.z) { best.z = dist; }
vec3 ls_mx_worley_cells(vec2 p, float jitter, int metric, out vec2 nearest) {
    int X = int(floor(p.x)), Y = int(floor(p.y));
    vec2 local = vec2(p.x - floor(p.x), p.y - floor(p.y));
    vec3 best = vec3(1e6);
    nearest = vec2(0.0);
    for (int i = -1; i <= 1; ++i) {
        for (int j = -1; j <= 1; ++j) {
            vec2 rand = ls_mx_cell_noise3(vec2(float(X + i), float(Y + j))).xy;
            precise vec2 off = (rand - 0.5) * jitter + 0.5;
            precise vec2 diff = (vec2(float(i), float(j)) + off) - local;
            LS_MX_KEEP(vec2)
        }
    }
    return metric == 0 ? sqrt(best) : best;
}
vec3 ls_mx_worley_cells(vec3 p, float jitter, int metric, out vec3 nearest) {
    int X = int(floor(p.x)), Y = int(floor(p.y)), Z = int(floor(p.z));
    vec3 local = vec3(p.x - floor(p.x), p.y - floor(p.y), p.z - floor(p.z));
    vec3 best = vec3(1e6);
    nearest = vec3(0.0);
    for (int i = -1; i <= 1; ++i) {
        for (int j = -1; j <= 1; ++j) {
            for (int k = -1; k <= 1; ++k) {
                vec3 rand = ls_mx_cell_noise3(vec3(float(X + i), float(Y + j), float(Z + k)));
                precise vec3 off = (rand - 0.5) * jitter + 0.5;
                precise vec3 diff = (vec3(float(i), float(j), float(k)) + off) - local;
                LS_MX_KEEP(vec3)
            }
        }
    }
    return metric == 0 ? sqrt(best) : best;
}
#undef LS_MX_KEEP
float ls_mx_worley(vec2 p, float jitter, int style, int metric) {
    vec2 n; vec3 d = ls_mx_worley_cells(p, jitter, metric, n);
    return style == 1 ? ls_mx_cell_noise(n + p) : d.x;
}
vec2 ls_mx_worley2(vec2 p, float jitter, int style, int metric) {
    vec2 n; vec3 d = ls_mx_worley_cells(p, jitter, metric, n);
    return style == 1 ? ls_mx_cell_noise3(n + p).xy : d.xy;
}
vec3 ls_mx_worley3(vec2 p, float jitter, int style, int metric) {
    vec2 n; vec3 d = ls_mx_worley_cells(p, jitter, metric, n);
    return style == 1 ? ls_mx_cell_noise3(n + p) : d;
}
float ls_mx_worley(vec3 p, float jitter, int style, int metric) {
    vec3 n; vec3 d = ls_mx_worley_cells(p, jitter, metric, n);
    return style == 1 ? ls_mx_cell_noise(n + p) : d.x;
}
vec2 ls_mx_worley2(vec3 p, float jitter, int style, int metric) {
    vec3 n; vec3 d = ls_mx_worley_cells(p, jitter, metric, n);
    return style == 1 ? ls_mx_cell_noise3(n + p).xy : d.xy;
}
vec3 ls_mx_worley3(vec3 p, float jitter, int style, int metric) {
    vec3 n; vec3 d = ls_mx_worley_cells(p, jitter, metric, n);
    return style == 1 ? ls_mx_cell_noise3(n + p) : d;
}"""


SNIPPETS: dict[str, Snippet] = {
    "constants": Snippet(_CONSTANTS),
    "pow": Snippet(_POW, ("constants",)),
    "mod": Snippet(_MOD),
    "smoothstep": Snippet(_SMOOTHSTEP),
    "dot": Snippet(_DOT),
    "normalize": Snippet(_NORMALIZE, ("dot",)),
    "asin": Snippet(_ASIN, ("constants",)),
    "acos": Snippet(_ACOS, ("asin",)),
    "atan2": Snippet(_ATAN2, ("constants",)),
    "hash": Snippet(_HASH),
    "sample_2d": Snippet(_SAMPLE_2D, ("hash",)),
    "blackbody": Snippet(_blackbody_snippet()),
    "finite": Snippet(_FINITE),
    "shadow": Snippet(_SHADOW),
    "latlong": Snippet(_LATLONG, ("atan2", "asin", "dot")),
    "uniform_env": Snippet(_UNIFORM_ENV, ("constants",)),
    "mx_hash": Snippet(_MX_HASH),
    "mx_perlin": Snippet(_MX_PERLIN, ("mx_hash",)),
    "mx_cell": Snippet(_MX_CELL, ("mx_hash",)),
    "mx_worley": Snippet(_MX_WORLEY, ("mx_cell",)),
}


def library_source(names: Iterable[str]) -> str:
    """The snippets ``names`` and everything they require, dependencies first."""
    order: list[str] = []
    seen: set[str] = set()

    def visit(name: str) -> None:
        if name in seen:
            return
        seen.add(name)
        for dep in SNIPPETS[name].requires:
            visit(dep)
        order.append(name)

    for name in sorted(names):
        visit(name)
    return "\n\n".join(SNIPPETS[name].source for name in order)


# ---------------------------------------------------------------------------
# Generators for code that depends on one resource (a file): the tables'
# sizes and the wrap modes are compile-time constants.


def search_code(fetch: str, nodes: int, x: str, out: str, less_equal: str | None = None) -> str:
    """GLSL that sets int ``out`` to the largest i in [0, nodes - 2] with
    node[i] <= x (0 when none is): numpy's
    ``clip(searchsorted(nodes, x, "right") - 1, 0, nodes - 2)``, by binary
    lifting with compile-time steps.  ``fetch`` formats a node from an index
    expression ``{i}``; ``less_equal`` (optional) formats the comparison from
    ``{node}`` and ``{x}``."""
    last = nodes - 2
    lines = [f"int {out} = 0;"]
    step = 1
    while step * 2 - 1 < last:
        step *= 2
    while step >= 1:
        node = fetch.format(i=f"{out} + {step}")
        test = (less_equal or "{node} <= {x}").format(node=node, x=x)
        lines.append(f"if ({out} + {step} <= {last} && {test}) {out} += {step};")
        step //= 2
    return "\n    ".join(lines)


def wrap_index_code(mode: str, i: str, n: str) -> tuple[str, str | None]:
    """(index expression, validity expression or None): textures._wrap_index."""
    if mode == "repeat":
        return f"({i} < 0 ? {i} + {n} : ({i} >= {n} ? {i} - {n} : {i}))", None
    if mode == "mirror":
        m = f"(({i}) - 2 * {n} * int(floor(float({i}) / float(2 * {n}))))"
        return f"({m} >= {n} ? 2 * {n} - 1 - {m} : {m})", None
    if mode == "clamp":
        return f"clamp({i}, 0, {n} - 1)", None
    if mode == "black":
        return f"clamp({i}, 0, {n} - 1)", f"({i} >= 0 && {i} < {n})"
    raise ValueError(f"unknown wrap mode {mode!r}")


def reduce_coord_code(mode: str, x: str) -> str:
    """textures._reduce_coord."""
    if mode == "repeat":
        return f"({x} - floor({x}))"
    if mode == "mirror":
        return f"({x} - 2.0 * floor(0.5 * {x}))"
    return f"clamp({x}, -1.0, 2.0)"


def bilinear_function(name: str, sampler: str, wrap_s: str, wrap_t: str) -> str:
    """A level-0 bilinear RGBA lookup with textures._bilinear's texel centres,
    wrap modes and tap order (row 0 of the texture is the top of the image)."""
    lines = [f"vec4 {name}(vec2 st) {{",
             f"    ivec2 size = textureSize({sampler}, 0);",
             "    float s = " + reduce_coord_code(wrap_s, "st.x") + ";",
             "    float t = " + reduce_coord_code(wrap_t, "st.y") + ";",
             "    float x = s * float(size.x) - 0.5;",
             "    float y = (1.0 - t) * float(size.y) - 0.5;",
             "    float x0 = floor(x);",
             "    float y0 = floor(y);",
             "    float fx = x - x0;",
             "    float fy = y - y0;",
             "    int ix = int(x0);",
             "    int iy = int(y0);",
             "    vec4 acc = vec4(0.0);"]
    for r, wy in ((0, "1.0 - fy"), (1, "fy")):
        row, row_ok = wrap_index_code(wrap_t, f"(iy + {r})", "size.y")
        for c, wx in ((0, "1.0 - fx"), (1, "fx")):
            col, col_ok = wrap_index_code(wrap_s, f"(ix + {c})", "size.x")
            weight = f"(({wx}) * ({wy}))"
            valid = " && ".join(v for v in (col_ok, row_ok) if v)
            if valid:
                weight = f"({weight} * ({valid} ? 1.0 : 0.0))"
            lines.append(f"    acc += texelFetch({sampler}, ivec2({col}, {row}), 0) * {weight};")
    lines += ["    return acc;", "}"]
    return "\n".join(lines)


def ies_function(name: str, sampler: str, profile) -> tuple[str, np.ndarray]:
    """GLSL ``float name(vec3 direction_light, float angle_scale, bool normalize)``
    reproducing `IesProfile.evaluate`, and the candela table it reads.

    The angles (and the two scale factors) are compile-time constant arrays;
    the candela grid is an R32F texture: texel (v, h) = candela[h, v], with
    the closing 360-degree row of a full profile appended as
    `IesProfile.candela_at` does.
    """
    va = np.asarray(profile.vertical_angles, np.float64)
    ha = np.asarray(profile.horizontal_angles, np.float64)
    cd = np.asarray(profile.candela, np.float64)
    if profile.symmetry == "full" and ha[-1] < 360.0:
        ha = np.append(ha, 360.0)
        cd = np.concatenate([cd, cd[:1]], axis=0)
    nv, nh = va.size, ha.size
    table = np.ascontiguousarray(cd, np.float32)  # (nh, nv): row h, column v

    def const_array(label: str, values: np.ndarray) -> str:
        items = ", ".join(glsl_float(v) for v in values)
        return f"const float {label}[{values.size}] = float[{values.size}]({items});"

    v_name, h_name = f"{name.upper()}_V", f"{name.upper()}_H"
    fold = {
        "quadrant": "float a = phi - 180.0 * floor(phi / 180.0); phi = min(a, 180.0 - a);",
        "bilateral": "if (phi > 180.0) phi = 360.0 - phi;",
        "bilateral-90-270": "phi = phi < 90.0 ? 180.0 - phi : (phi > 270.0 ? 540.0 - phi : phi);",
    }.get(profile.symmetry, "")
    lines = [f"// IES profile {profile.path!r} ({profile.symmetry}, {nv} x {nh} angles):",
             "// IesProfile.evaluate - bilinear in (vertical, horizontal) angle, zero",
             "// outside the vertical range, over the peak or the spherical mean.",
             const_array(v_name, va)]
    if nh > 1:
        lines.append(const_array(h_name, ha))
    lines += [
        f"float {name}_cd(int h, int v) {{ return texelFetch({sampler}, ivec2(v, h), 0).r; }}",
        f"float {name}(vec3 d, float angle_scale, bool normalize) {{",
        # numpy's -z + 0.0: a zero vector reads the nadir (atan2(0, +0) = 0).
        "    float theta = ls_atan2(sqrt(d.x * d.x + d.y * d.y), d.z == 0.0 ? 0.0 : -d.z);",
        "    float phi = ls_atan2(d.y, d.x) * LS_RAD_TO_DEG;",
        "    if (angle_scale > 0.0) theta = theta / angle_scale;",
        "    else if (angle_scale < 0.0) theta = (theta - LS_PI) / -angle_scale + LS_PI;",
        "    float th = theta * LS_RAD_TO_DEG;",
        "    phi = phi - 360.0 * floor(phi / 360.0);",
    ]
    if fold:
        lines.append("    " + fold)
    lines += [
        f"    if (!(th >= {v_name}[0] && th <= {v_name}[{nv - 1}])) return 0.0;",
        "    " + search_code(f"{v_name}[{{i}}]", nv, "th", "iv"),
        f"    float fv = clamp((th - {v_name}[iv]) / ({v_name}[iv + 1] - {v_name}[iv]), 0.0, 1.0);",
        f"    float value = {name}_cd(0, iv) * (1.0 - fv) + {name}_cd(0, iv + 1) * fv;",
    ]
    if nh > 1:
        lines += [
            "    " + search_code(f"{h_name}[{{i}}]", nh, "phi", "ih"),
            f"    float fh = clamp((phi - {h_name}[ih]) / ({h_name}[ih + 1] - {h_name}[ih]), "
            "0.0, 1.0);",
            f"    float lo = {name}_cd(ih, iv) * (1.0 - fv) + {name}_cd(ih, iv + 1) * fv;",
            f"    float hi = {name}_cd(ih + 1, iv) * (1.0 - fv) + {name}_cd(ih + 1, iv + 1) * fv;",
            "    value = lo * (1.0 - fh) + hi * fh;",
        ]
    mean, peak = float(profile.mean_candela), float(profile.max_candela)
    lines += [f"    float scale = normalize ? {glsl_float(mean)} : {glsl_float(peak)};",
              "    return scale <= 0.0 ? 0.0 : value / scale;",
              "}"]
    return "\n".join(lines), table


def split_float64(x: np.ndarray) -> np.ndarray:
    """x as (hi, lo) float32 pairs with hi + lo = x to ~2^-48 relative: CDFs
    keep float64 resolution on a float32 GPU."""
    x = np.asarray(x, np.float64)
    hi = x.astype(np.float32)
    lo = (x - hi.astype(np.float64)).astype(np.float32)
    return np.stack([hi, lo], axis=-1)


def environment_functions(prefix: str, samplers: dict[str, str], env,
                          needed: set[str]) -> tuple[str, dict[str, np.ndarray]]:
    """GLSL for one lat-long map (`EnvironmentMap`): ``{prefix}_radiance(dir)``,
    ``{prefix}_sample(u)`` and ``{prefix}_pdf(dir)`` as ``needed``, and the
    tables they read, keyed like ``samplers`` ("radiance", "marginal",
    "conditional", "pdf" -> GLSL sampler name).

    Sampling inverts the row CDF, then the chosen row's column CDF, exactly as
    `EnvironmentMap.sample`; the CDFs are float64 split into float32 pairs
    (RG32F), so the row and column chosen are numpy's, and the fraction within
    a texel loses nothing to cancellation.
    """
    w, h = int(env.width), int(env.height)
    data: dict[str, np.ndarray] = {}
    lines: list[str] = [f"// Environment map {env.texture.path!r}: lookup {env.texture.width} x "
                        f"{env.texture.height}, sampling tables {w} x {h}."]
    if "radiance" in needed:
        data["radiance"] = np.ascontiguousarray(env.texture.levels[0], np.float32)
        lines.append(bilinear_function(f"{prefix}_texel", samplers["radiance"], "repeat", "clamp"))
        lines.append(f"vec3 {prefix}_radiance(vec3 d) {{ "
                     f"return {prefix}_texel(ls_dir_to_st(d)).rgb; }}")
    if "sample" in needed or "pdf" in needed:
        data["pdf"] = np.ascontiguousarray(env.texel_probability * (w * h), np.float32)
        lines.append(f"""float {prefix}_pdf_at(int row, int col, float t) {{
    float sin_theta = cos(LS_PI * (t - 0.5));
    float p = texelFetch({samplers["pdf"]}, ivec2(col, row), 0).r;
    return sin_theta > 1e-8 ? p / (LS_TWO_PI2 * max(sin_theta, 1e-8)) : 0.0;
}}""")
    if "sample" in needed:
        data["marginal"] = split_float64(env.row_cdf)[None, :, :]        # (1, h + 1, 2)
        data["conditional"] = split_float64(env.col_cdf)                 # (h, w + 1, 2)
        le = "({node}.x < {x} || ({node}.x == {x} && {node}.y <= 0.0))"
        marg = "texelFetch(" + samplers["marginal"] + ", ivec2({i}, 0), 0).xy"
        cond = "texelFetch(" + samplers["conditional"] + ", ivec2({i}, row), 0).xy"
        lines.append(f"""float {prefix}_fraction(float u, vec2 lo, vec2 hi) {{
    float num = (u - lo.x) - lo.y;
    float den = (hi.x - lo.x) + (hi.y - lo.y);
    return clamp(num / max(den, 1e-30), 0.0, 1.0);
}}
vec4 {prefix}_sample(vec2 u) {{
    u = clamp(u, 0.0, 0.99999994);
    {search_code(marg, h + 1, "u.x", "row", le)}
    float fy = {prefix}_fraction(u.x, {marg.format(i="row")}, {marg.format(i="row + 1")});
    {search_code(cond, w + 1, "u.y", "col", le)}
    float fx = {prefix}_fraction(u.y, {cond.format(i="col")}, {cond.format(i="col + 1")});
    float s = (float(col) + fx) / {glsl_float(w)};
    float t = 1.0 - (float(row) + fy) / {glsl_float(h)};
    return vec4(ls_st_to_dir(vec2(s, t)), {prefix}_pdf_at(row, col, t));
}}""")
    if "pdf" in needed:
        lines.append(f"""float {prefix}_pdf(vec3 d) {{
    vec2 st = ls_dir_to_st(d);
    int col = clamp(int((st.x - floor(st.x)) * {glsl_float(w)}), 0, {w - 1});
    int row = clamp(int((1.0 - st.y) * {glsl_float(h)}), 0, {h - 1});
    return {prefix}_pdf_at(row, col, st.y);
}}""")
    return "\n".join(lines), data
