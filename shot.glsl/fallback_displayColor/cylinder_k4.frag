#version 430 core
// Lightspeed dynamic shader: fallback_displayColor_cylinder_k4
// surface <fallback:displayColor>; light of type cylinder, 4 samples
layout(location = 0) out vec4 ls_color;
uniform int u_count;   // shading samples
uniform int u_width;   // texels per row of the channel textures and the target
#ifdef LS_SAMPLE_LIST
uniform usampler2D u_sample_list;  // block rows to shade, u_width per row
uniform int u_row0;                // first target row of this block's list
uniform int u_channel_width;       // texels per row of the channel textures
uniform float u_output_scale;      // -1 takes a contribution away (additive blending)
ivec2 ls_sample_texel;             // the sample's texel, for per-sample host tables
#endif
uniform int u_light_index;
const int LS_K = 4;
uniform bool u_use_light_link;
uniform int u_light_link_width;
uniform mat4 u_light_world_to_light;  // world_to_light
uniform float u_light_radius;  // radius
uniform float u_light_length;  // length
uniform mat4 u_light_light_to_world;  // light_to_world
uniform float u_light_exposure;  // exposure
uniform float u_light_intensity;  // intensity
uniform vec3 u_light_color;  // color
uniform float u_light_colorTemperature;  // colorTemperature
uniform bool u_light_enableColorTemperature;  // enableColorTemperature
uniform bool u_light_normalize;  // normalize
uniform bool u_light_shadow_enable;  // shadow_enable
uniform vec3 u_light_shadow_color;  // shadow_color
uniform float u_light_diffuse;  // diffuse
uniform float u_light_specular;  // specular
uniform float u_light_fold0;  // host-evaluated mul(...) of light parameters
uniform float u_light_fold1;  // host-evaluated mul(...) of light parameters
uniform float u_light_fold2;  // host-evaluated div(...) of light parameters
uniform vec3 u_light_fold3;  // host-evaluated select(...) of light parameters
uniform float u_light_fold4;  // host-evaluated mul(...) of light parameters
uniform usampler2D u_light_link;
uniform sampler2D u_ch_f0;
uniform sampler2D u_ch_f1;
uniform sampler2D u_ch_f2;
uniform sampler2D u_ch_f3;
uniform sampler2D u_ch_f4;
uniform sampler2D u_ch_f5;
uniform sampler2D u_ch_f6;
uniform sampler2D u_ch_f7;
uniform usampler2D u_ch_i0;

const float LS_PI = 3.1415927410125732;
const float LS_TWO_PI = 6.2831854820251465;
const float LS_PIO2 = 1.5707963705062866;
const float LS_PIO4 = 0.7853981852531433;
const float LS_INF = uintBitsToFloat(0x7f800000u);
const float LS_RADIANS = 0.01745329238474369;
const float LS_DEGREES = 57.2957763671875;
const float LS_RAD_TO_DEG = 57.295780181884766;
const float LS_TWO_PI2 = 19.739208221435547;

// Cephes atanf (~1 ulp) and numpy's arctan2 quadrants, signed zeros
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
}

// Left-to-right sums, as builtins._dot computes them.
float ls_dot(vec2 a, vec2 b) { return a.x * b.x + a.y * b.y; }
float ls_dot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
float ls_dot(vec4 a, vec4 b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }

// builtins "finite_or_zero"; also what the interpreter writes for a
// non-finite output component.
float ls_finite(float x) { return isnan(x) || isinf(x) ? 0.0 : x; }
vec2 ls_finite(vec2 a0) { return vec2(ls_finite(a0.x), ls_finite(a0.y)); }
vec3 ls_finite(vec3 a0) { return vec3(ls_finite(a0.x), ls_finite(a0.y), ls_finite(a0.z)); }
vec4 ls_finite(vec4 a0) { return vec4(ls_finite(a0.x), ls_finite(a0.y), ls_finite(a0.z), ls_finite(a0.w)); }

// builtins._normalize: v / |v|, and 0 for the zero vector.
vec2 ls_normalize(vec2 v) { float n = sqrt(ls_dot(v, v)); return n > 0.0 ? v / n : vec2(0.0); }
vec3 ls_normalize(vec3 v) { float n = sqrt(ls_dot(v, v)); return n > 0.0 ? v / n : vec3(0.0); }
vec4 ls_normalize(vec4 v) { float n = sqrt(ls_dot(v, v)); return n > 0.0 ? v / n : vec4(0.0); }

// builtins._pcg_hash / _hash: PCG's output permutation on uint (bit-exact).
uint ls_pcg(uint x) {
    uint state = x * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
int ls_hash(int seed, int salt) {
    return int(ls_pcg(uint(seed) ^ (ls_pcg(uint(salt)) * 0x9E3779B9u)));
}

// builtins._sample_2d: Hammersley point k of count, rotated per point
// (Cranley-Patterson).  Every step is exact in float32, so this is bit-exact.
vec2 ls_sample_2d(int seed, int k, int count, int salt) {
    uint h1 = uint(ls_hash(seed, salt));
    uint h2 = ls_pcg(h1);
    vec2 rot = vec2(float(h1 >> 8u), float(h2 >> 8u)) / 16777216.0;
    vec2 base = vec2((float(k) + 0.5) / float(max(count, 1)),
                     float(bitfieldReverse(uint(k))) * 2.3283064365386963e-10);
    vec2 u = base + rot;
    return u - floor(u);
}

// SHADOW HOOKS (paper 6.1).  A full shader (the interpreter's oracle path)
// computes every light sample unoccluded, as the interpreter does for points
// without a shadow query (ShadingServices.shadow = None).  In the preview's
// sample-list mode the host binds the light's shadow map: a cube atlas of
// distances from the light's centre (six faces side by side) for local
// lights, an orthographic map of depths along the light for distant ones,
// and for a dome each sample's visibility of the sky, ray-cast at bake time.
// Lookups are percentage-closer with a blocker search (PCSS): the penumbra
// widens with the light's size and the receiver's distance behind the
// blocker, so area lights cast soft shadows.  The visibility depends on the
// point only, so it is computed once for all of a light's samples there.
#ifdef LS_SAMPLE_LIST
uniform int u_shadow_kind;          // 0 none, 1 cube atlas, 2 orthographic, 3 dome
                                    // (u_shadow_map: each sample's baked visibility)
uniform sampler2D u_shadow_map;
uniform vec3 u_shadow_center;       // cube: the light's centre
uniform vec3 u_shadow_f;            // ortho frame: along the light, right, up
uniform vec3 u_shadow_r;
uniform vec3 u_shadow_u;
uniform vec4 u_shadow_box;          // ortho: x0, y0, 1 / width, 1 / height
uniform int u_shadow_size;          // texels per cube face / ortho side
uniform float u_shadow_light_size;  // cube: light radius; ortho: tan(half angle)
uniform float u_shadow_texel;       // ortho: world size of a texel
uniform int u_shadow_has_trans;     // 1: transparent casters have maps too
uniform sampler2D u_shadow_trans_depth;  // nearest transparent caster
uniform sampler2D u_shadow_trans;        // product of (1 - opacity) of them all
const vec3 LS_FACE_F[6] = vec3[6](vec3(1, 0, 0), vec3(-1, 0, 0), vec3(0, 1, 0),
                                  vec3(0, -1, 0), vec3(0, 0, 1), vec3(0, 0, -1));
const vec3 LS_FACE_R[6] = vec3[6](vec3(0, 0, -1), vec3(0, 0, 1), vec3(1, 0, 0),
                                  vec3(1, 0, 0), vec3(1, 0, 0), vec3(-1, 0, 0));
const vec3 LS_FACE_U[6] = vec3[6](vec3(0, 1, 0), vec3(0, 1, 0), vec3(0, 0, -1),
                                  vec3(0, 0, 1), vec3(0, 1, 0), vec3(0, 1, 0));
vec3 ls_sh_last_p = vec3(1e30);
float ls_sh_last_v = 1.0;
// The map's texel at (face, x, y), x and y clamped inside the face.
float ls_sh_fetch(int face, ivec2 t) {
    t = clamp(t, ivec2(0), ivec2(u_shadow_size - 1));
    return texelFetch(u_shadow_map, ivec2(face * u_shadow_size + t.x, t.y), 0).r;
}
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
float ls_shadow_lookup(vec3 p) {
    int face = 0;
    vec2 uv;
    float depth, texel_angle, bias, penumbra_per_depth;
    if (u_shadow_kind == 1) {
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
    float width = u_shadow_kind == 1
        ? penumbra_per_depth * (depth - blocker_depth) / max(blocker_depth, 1e-4)
        : penumbra_per_depth * (depth - blocker_depth);
    float texel_world = u_shadow_kind == 1 ? depth * texel_angle : u_shadow_texel;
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
float ls_shadow_visibility(vec3 p) {
    if (u_shadow_kind == 0) return 1.0;
    if (u_shadow_kind == 3) return texelFetch(u_shadow_map, ls_sample_texel, 0).r;
    if (p != ls_sh_last_p) { ls_sh_last_p = p; ls_sh_last_v = ls_shadow_lookup(p); }
    return ls_sh_last_v;
}
#endif
float ls_shadow_hook(vec3 p, vec3 target, int light_index) {
#ifdef LS_SAMPLE_LIST
    return ls_shadow_visibility(p);
#else
    return 1.0;
#endif
}
float ls_shadow_dir_hook(vec3 p, vec3 direction, int light_index) {
#ifdef LS_SAMPLE_LIST
    return ls_shadow_visibility(p);
#else
    return 1.0;
#endif
}

// Deep-framebuffer channels, read once per sample.
vec3 ch0_c0_diffuse_irradiance;  // c0_diffuse_irradiance
vec3 ch1_c1_specular;  // c1_specular
vec3 ch2_global_N;  // global:N
vec3 ch3_global_Ng;  // global:Ng
vec3 ch4_global_I;  // global:I
vec3 ch5_c5_sub;  // c5_sub
vec3 ch6_c4_F0;  // c4_F0
float ch7_c3_div;  // c3_div
float ch8_c2_div;  // c2_div
vec3 ch9_c7_kd;  // c7_kd
float ch10_c6_saturate;  // c6_saturate
int ch11_global_seed;  // global:seed
vec3 ch12_global_P;  // global:P
int ch13_global_prim_id;  // global:prim_id

// The light, translated whole (paper 3.2.3): sample k of LS_K.
void ls_light(int ls_k, out vec3 lo_L, out vec3 lo_Cl, out float lo_light_diffuse, out float lo_light_specular) {
    lo_L = vec3(0.0);
    lo_Cl = vec3(0.0);
    lo_light_diffuse = 0.0;
    lo_light_specular = 0.0;
    vec2 v0_u = vec2(0.0);
    float v1_axis_distance = 0.0;
    float v2_along = 0.0;
    float v3_along_density = 0.0;
    vec3 v4_to_light = vec3(0.0);
    vec3 v5_Ldir = vec3(0.0);
    vec3 v6_Cl = vec3(0.0);
    float t220 = (float(u_light_index) * 7919.0);
    float t221 = (t220 + 17.0);
    int t222 = int(t221);
    vec2 t223 = ls_sample_2d(ch11_global_seed, ls_k, LS_K, t222);
    v0_u = t223;
    vec3 t224 = (u_light_world_to_light * vec4(ch12_global_P, 1.0)).xyz;
    float t225 = t224.y;
    float t226 = (t225 * t225);
    float t227 = t224.z;
    float t228 = (t227 * t227);
    float t229 = (t226 + t228);
    float t230 = sqrt(max(t229, 0.0));
    float t231 = max(t230, u_light_radius);
    v1_axis_distance = t231;
    float t232 = t224.x;
    float t233 = (u_light_fold0 - t232);
    float t234 = ls_atan2(t233, v1_axis_distance);
    float t235 = (u_light_fold1 - t232);
    float t236 = ls_atan2(t235, v1_axis_distance);
    float t237 = (t234 - t236);
    bool t238 = (t237 < 9.999999717180685e-10);
    float t239 = v0_u.x;
    float t240 = (t239 - 0.5);
    float t241 = (t240 * u_light_length);
    float t242 = (t237 * t239);
    float t243 = (t236 + t242);
    float t244 = tan(t243);
    float t245 = (v1_axis_distance * t244);
    float t246 = (t232 + t245);
    float t247 = (t238 ? t241 : t246);
    v2_along = t247;
    float t248 = ls_atan2(t233, v1_axis_distance);
    float t249 = ls_atan2(t235, v1_axis_distance);
    float t250 = (t248 - t249);
    bool t251 = (t250 < 9.999999717180685e-10);
    float t252 = max(t250, 9.999999960041972e-13);
    float t253 = (v1_axis_distance * v1_axis_distance);
    float t254 = v0_u.x;
    float t255 = (t250 * t254);
    float t256 = (t249 + t255);
    float t257 = tan(t256);
    float t258 = (v1_axis_distance * t257);
    float t259 = (t232 + t258);
    float t260 = (t259 - t232);
    float t261 = (t260 * t260);
    float t262 = (t253 + t261);
    float t263 = (t252 * t262);
    float t264 = (v1_axis_distance / t263);
    float t265 = (t251 ? u_light_fold2 : t264);
    v3_along_density = t265;
    float t266 = v0_u.y;
    float t267 = (6.2831854820251465 * t266);
    float t268 = cos(t267);
    float t269 = (u_light_radius * t268);
    float t270 = sin(t267);
    float t271 = (u_light_radius * t270);
    vec3 t272 = vec3(v2_along, t269, t271);
    vec3 t273 = (u_light_light_to_world * vec4(t272, 1.0)).xyz;
    vec3 t274 = (t273 - ch12_global_P);
    v4_to_light = t274;
    float t275 = ls_dot(v4_to_light, v4_to_light);
    float t276 = max(t275, 9.999999682655225e-21);
    float t277 = sqrt(max(t276, 0.0));
    vec3 t278 = (v4_to_light / t277);
    v5_Ldir = t278;
    float t279 = v0_u.y;
    float t280 = (6.2831854820251465 * t279);
    float t281 = cos(t280);
    float t282 = sin(t280);
    vec3 t283 = vec3(0.0, t281, t282);
    vec3 t284 = (t283 * inverse(mat3(u_light_light_to_world)));
    vec3 t285 = ls_normalize(t284);
    vec3 t286 = (-v5_Ldir);
    float t287 = ls_dot(t285, t286);
    bool t288 = (t287 > 0.0);
    float t289 = (u_light_fold4 / v3_along_density);
    float t290 = (t287 * t289);
    float t291 = ls_dot(v4_to_light, v4_to_light);
    float t292 = max(t291, 9.999999682655225e-21);
    float t293 = float(LS_K);
    float t294 = (t292 * t293);
    float t295 = (t290 / t294);
    vec3 t296 = (u_light_fold3 * t295);
    vec3 t297 = (t288 ? t296 : vec3(0.0, 0.0, 0.0));
    v6_Cl = t297;
    float t298 = v6_Cl.x;
    float t299 = abs(t298);
    float t300 = v6_Cl.y;
    float t301 = abs(t300);
    float t302 = v6_Cl.z;
    float t303 = abs(t302);
    float t304 = max(t301, t303);
    float t305 = max(t299, t304);
    bool t306 = (t305 > 0.0);
    bool t307 = (u_light_shadow_enable && t306);
    if (t307) {
        float t308 = v0_u.y;
        float t309 = (6.2831854820251465 * t308);
        float t310 = cos(t309);
        float t311 = (u_light_radius * t310);
        float t312 = sin(t309);
        float t313 = (u_light_radius * t312);
        vec3 t314 = vec3(v2_along, t311, t313);
        vec3 t315 = (u_light_light_to_world * vec4(t314, 1.0)).xyz;
        float t316 = ls_shadow_hook(ch12_global_P, t315, u_light_index);
        vec3 t317 = (u_light_shadow_color * (1.0 - t316) + vec3(1.0, 1.0, 1.0) * t316);
        vec3 t318 = (v6_Cl * t317);
        v6_Cl = t318;
    }
    lo_L = v5_Ldir;
    lo_Cl = v6_Cl;
    lo_light_diffuse = u_light_diffuse;
    lo_light_specular = u_light_specular;
}

// The surface; with ls_lit false its light loop is skipped (the unlit term).
vec3 ls_surface(bool ls_lit) {
    vec3 lv_L = vec3(0.0);
    vec3 lv_Cl = vec3(0.0);
    float lv_light_diffuse = 0.0;
    float lv_light_specular = 0.0;
    vec3 o_Ci = vec3(0.0);
    vec3 v0_diffuse_irradiance = vec3(0.0);
    vec3 v1_specular = vec3(0.0);
    float v2_NdotL = 0.0;
    vec3 v3_H = vec3(0.0);
    float v4_sin2_NH = 0.0;
    float v5_VdotH = 0.0;
    v0_diffuse_irradiance = ch0_c0_diffuse_irradiance;
    v1_specular = ch1_c1_specular;
    if (ls_lit) {
        {
            ls_light(0, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t1 = ls_normalize(ch2_global_N);
            vec3 t2 = ls_normalize(ch3_global_Ng);
            float t3 = ls_dot(t1, t2);
            bool t4 = (t3 < 0.0);
            vec3 t5 = (-t1);
            vec3 t6 = (t4 ? t5 : t1);
            vec3 t7 = (ls_dot(t2, ch4_global_I) < 0.0 ? t6 : -t6);
            float t8 = ls_dot(t7, lv_L);
            v2_NdotL = t8;
            bool t9 = (v2_NdotL > 0.0);
            if (t9) {
                vec3 t10 = (-ch4_global_I);
                vec3 t11 = (lv_L + t10);
                vec3 t12 = ls_normalize(t11);
                v3_H = t12;
                vec3 t13 = cross(t7, v3_H);
                float t14 = ls_dot(t13, t13);
                v4_sin2_NH = t14;
                float t15 = ls_dot(t10, v3_H);
                float t16 = min(max(t15, 0.0), 1.0);
                v5_VdotH = t16;
                vec3 t17 = (lv_Cl * lv_light_specular);
                float t18 = (1.0 - v5_VdotH);
                float t19 = min(max(t18, 0.0), 1.0);
                float t20 = (t19 * t19);
                float t21 = (t20 * t20);
                float t22 = (t21 * t19);
                vec3 t23 = (ch5_c5_sub * t22);
                vec3 t24 = (ch6_c4_F0 + t23);
                float t25 = ls_dot(t7, v3_H);
                float t26 = min(max(t25, 0.0), 1.0);
                float t27 = (0.0625 * t26);
                float t28 = (t27 * t26);
                float t29 = (t28 + v4_sin2_NH);
                float t30 = (t29 * t29);
                float t31 = max(t30, 1.0000000031710769e-30);
                float t32 = (0.019894367083907127 / t31);
                float t33 = (2.0 * v2_NdotL);
                float t34 = (0.9375 * v2_NdotL);
                float t35 = (t34 * v2_NdotL);
                float t36 = (0.0625 + t35);
                float t37 = sqrt(max(t36, 0.0));
                float t38 = (v2_NdotL + t37);
                float t39 = max(t38, 9.999999960041972e-13);
                float t40 = (t33 / t39);
                float t41 = (t40 * ch7_c3_div);
                float t42 = (t32 * t41);
                float t43 = ls_dot(t7, t10);
                float t44 = max(t43, 9.999999747378752e-05);
                float t45 = (4.0 * t44);
                float t46 = (t42 / t45);
                vec3 t47 = (t24 * t46);
                vec3 t48 = (t47 + ch8_c2_div);
                vec3 t49 = (t17 * t48);
                vec3 t50 = (v1_specular + t49);
                v1_specular = t50;
                float t51 = (lv_light_diffuse * v2_NdotL);
                float t52 = (t51 * 0.31830987334251404);
                vec3 t53 = (lv_Cl * t52);
                vec3 t54 = (v0_diffuse_irradiance + t53);
                v0_diffuse_irradiance = t54;
            }
        }
        {
            ls_light(1, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t55 = ls_normalize(ch2_global_N);
            vec3 t56 = ls_normalize(ch3_global_Ng);
            float t57 = ls_dot(t55, t56);
            bool t58 = (t57 < 0.0);
            vec3 t59 = (-t55);
            vec3 t60 = (t58 ? t59 : t55);
            vec3 t61 = (ls_dot(t56, ch4_global_I) < 0.0 ? t60 : -t60);
            float t62 = ls_dot(t61, lv_L);
            v2_NdotL = t62;
            bool t63 = (v2_NdotL > 0.0);
            if (t63) {
                vec3 t64 = (-ch4_global_I);
                vec3 t65 = (lv_L + t64);
                vec3 t66 = ls_normalize(t65);
                v3_H = t66;
                vec3 t67 = cross(t61, v3_H);
                float t68 = ls_dot(t67, t67);
                v4_sin2_NH = t68;
                float t69 = ls_dot(t64, v3_H);
                float t70 = min(max(t69, 0.0), 1.0);
                v5_VdotH = t70;
                vec3 t71 = (lv_Cl * lv_light_specular);
                float t72 = (1.0 - v5_VdotH);
                float t73 = min(max(t72, 0.0), 1.0);
                float t74 = (t73 * t73);
                float t75 = (t74 * t74);
                float t76 = (t75 * t73);
                vec3 t77 = (ch5_c5_sub * t76);
                vec3 t78 = (ch6_c4_F0 + t77);
                float t79 = ls_dot(t61, v3_H);
                float t80 = min(max(t79, 0.0), 1.0);
                float t81 = (0.0625 * t80);
                float t82 = (t81 * t80);
                float t83 = (t82 + v4_sin2_NH);
                float t84 = (t83 * t83);
                float t85 = max(t84, 1.0000000031710769e-30);
                float t86 = (0.019894367083907127 / t85);
                float t87 = (2.0 * v2_NdotL);
                float t88 = (0.9375 * v2_NdotL);
                float t89 = (t88 * v2_NdotL);
                float t90 = (0.0625 + t89);
                float t91 = sqrt(max(t90, 0.0));
                float t92 = (v2_NdotL + t91);
                float t93 = max(t92, 9.999999960041972e-13);
                float t94 = (t87 / t93);
                float t95 = (t94 * ch7_c3_div);
                float t96 = (t86 * t95);
                float t97 = ls_dot(t61, t64);
                float t98 = max(t97, 9.999999747378752e-05);
                float t99 = (4.0 * t98);
                float t100 = (t96 / t99);
                vec3 t101 = (t78 * t100);
                vec3 t102 = (t101 + ch8_c2_div);
                vec3 t103 = (t71 * t102);
                vec3 t104 = (v1_specular + t103);
                v1_specular = t104;
                float t105 = (lv_light_diffuse * v2_NdotL);
                float t106 = (t105 * 0.31830987334251404);
                vec3 t107 = (lv_Cl * t106);
                vec3 t108 = (v0_diffuse_irradiance + t107);
                v0_diffuse_irradiance = t108;
            }
        }
        {
            ls_light(2, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t109 = ls_normalize(ch2_global_N);
            vec3 t110 = ls_normalize(ch3_global_Ng);
            float t111 = ls_dot(t109, t110);
            bool t112 = (t111 < 0.0);
            vec3 t113 = (-t109);
            vec3 t114 = (t112 ? t113 : t109);
            vec3 t115 = (ls_dot(t110, ch4_global_I) < 0.0 ? t114 : -t114);
            float t116 = ls_dot(t115, lv_L);
            v2_NdotL = t116;
            bool t117 = (v2_NdotL > 0.0);
            if (t117) {
                vec3 t118 = (-ch4_global_I);
                vec3 t119 = (lv_L + t118);
                vec3 t120 = ls_normalize(t119);
                v3_H = t120;
                vec3 t121 = cross(t115, v3_H);
                float t122 = ls_dot(t121, t121);
                v4_sin2_NH = t122;
                float t123 = ls_dot(t118, v3_H);
                float t124 = min(max(t123, 0.0), 1.0);
                v5_VdotH = t124;
                vec3 t125 = (lv_Cl * lv_light_specular);
                float t126 = (1.0 - v5_VdotH);
                float t127 = min(max(t126, 0.0), 1.0);
                float t128 = (t127 * t127);
                float t129 = (t128 * t128);
                float t130 = (t129 * t127);
                vec3 t131 = (ch5_c5_sub * t130);
                vec3 t132 = (ch6_c4_F0 + t131);
                float t133 = ls_dot(t115, v3_H);
                float t134 = min(max(t133, 0.0), 1.0);
                float t135 = (0.0625 * t134);
                float t136 = (t135 * t134);
                float t137 = (t136 + v4_sin2_NH);
                float t138 = (t137 * t137);
                float t139 = max(t138, 1.0000000031710769e-30);
                float t140 = (0.019894367083907127 / t139);
                float t141 = (2.0 * v2_NdotL);
                float t142 = (0.9375 * v2_NdotL);
                float t143 = (t142 * v2_NdotL);
                float t144 = (0.0625 + t143);
                float t145 = sqrt(max(t144, 0.0));
                float t146 = (v2_NdotL + t145);
                float t147 = max(t146, 9.999999960041972e-13);
                float t148 = (t141 / t147);
                float t149 = (t148 * ch7_c3_div);
                float t150 = (t140 * t149);
                float t151 = ls_dot(t115, t118);
                float t152 = max(t151, 9.999999747378752e-05);
                float t153 = (4.0 * t152);
                float t154 = (t150 / t153);
                vec3 t155 = (t132 * t154);
                vec3 t156 = (t155 + ch8_c2_div);
                vec3 t157 = (t125 * t156);
                vec3 t158 = (v1_specular + t157);
                v1_specular = t158;
                float t159 = (lv_light_diffuse * v2_NdotL);
                float t160 = (t159 * 0.31830987334251404);
                vec3 t161 = (lv_Cl * t160);
                vec3 t162 = (v0_diffuse_irradiance + t161);
                v0_diffuse_irradiance = t162;
            }
        }
        {
            ls_light(3, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t163 = ls_normalize(ch2_global_N);
            vec3 t164 = ls_normalize(ch3_global_Ng);
            float t165 = ls_dot(t163, t164);
            bool t166 = (t165 < 0.0);
            vec3 t167 = (-t163);
            vec3 t168 = (t166 ? t167 : t163);
            vec3 t169 = (ls_dot(t164, ch4_global_I) < 0.0 ? t168 : -t168);
            float t170 = ls_dot(t169, lv_L);
            v2_NdotL = t170;
            bool t171 = (v2_NdotL > 0.0);
            if (t171) {
                vec3 t172 = (-ch4_global_I);
                vec3 t173 = (lv_L + t172);
                vec3 t174 = ls_normalize(t173);
                v3_H = t174;
                vec3 t175 = cross(t169, v3_H);
                float t176 = ls_dot(t175, t175);
                v4_sin2_NH = t176;
                float t177 = ls_dot(t172, v3_H);
                float t178 = min(max(t177, 0.0), 1.0);
                v5_VdotH = t178;
                vec3 t179 = (lv_Cl * lv_light_specular);
                float t180 = (1.0 - v5_VdotH);
                float t181 = min(max(t180, 0.0), 1.0);
                float t182 = (t181 * t181);
                float t183 = (t182 * t182);
                float t184 = (t183 * t181);
                vec3 t185 = (ch5_c5_sub * t184);
                vec3 t186 = (ch6_c4_F0 + t185);
                float t187 = ls_dot(t169, v3_H);
                float t188 = min(max(t187, 0.0), 1.0);
                float t189 = (0.0625 * t188);
                float t190 = (t189 * t188);
                float t191 = (t190 + v4_sin2_NH);
                float t192 = (t191 * t191);
                float t193 = max(t192, 1.0000000031710769e-30);
                float t194 = (0.019894367083907127 / t193);
                float t195 = (2.0 * v2_NdotL);
                float t196 = (0.9375 * v2_NdotL);
                float t197 = (t196 * v2_NdotL);
                float t198 = (0.0625 + t197);
                float t199 = sqrt(max(t198, 0.0));
                float t200 = (v2_NdotL + t199);
                float t201 = max(t200, 9.999999960041972e-13);
                float t202 = (t195 / t201);
                float t203 = (t202 * ch7_c3_div);
                float t204 = (t194 * t203);
                float t205 = ls_dot(t169, t172);
                float t206 = max(t205, 9.999999747378752e-05);
                float t207 = (4.0 * t206);
                float t208 = (t204 / t207);
                vec3 t209 = (t186 * t208);
                vec3 t210 = (t209 + ch8_c2_div);
                vec3 t211 = (t179 * t210);
                vec3 t212 = (v1_specular + t211);
                v1_specular = t212;
                float t213 = (lv_light_diffuse * v2_NdotL);
                float t214 = (t213 * 0.31830987334251404);
                vec3 t215 = (lv_Cl * t214);
                vec3 t216 = (v0_diffuse_irradiance + t215);
                v0_diffuse_irradiance = t216;
            }
        }
    }
    vec3 t217 = (ch9_c7_kd * v0_diffuse_irradiance);
    vec3 t218 = (t217 * ch10_c6_saturate);
    vec3 t219 = (t218 + v1_specular);
    o_Ci = t219;
    return o_Ci;
}

void main() {
#ifdef LS_SAMPLE_LIST
    ivec2 ls_frag = ivec2(gl_FragCoord.xy);
    int ls_j = (ls_frag.y - u_row0) * u_width + ls_frag.x;
    if (ls_j < 0 || ls_j >= u_count) discard;
    int ls_row = int(texelFetch(u_sample_list, ivec2(ls_j % u_width, ls_j / u_width), 0).r);
    ivec2 ls_texel = ivec2(ls_row % u_channel_width, ls_row / u_channel_width);
    ls_sample_texel = ls_texel;
#else
    ivec2 ls_texel = ivec2(gl_FragCoord.xy);
    if (ls_texel.y * u_width + ls_texel.x >= u_count) discard;
#endif
    vec4 ls_f0 = texelFetch(u_ch_f0, ls_texel, 0);
    vec4 ls_f1 = texelFetch(u_ch_f1, ls_texel, 0);
    vec4 ls_f2 = texelFetch(u_ch_f2, ls_texel, 0);
    vec4 ls_f3 = texelFetch(u_ch_f3, ls_texel, 0);
    vec4 ls_f4 = texelFetch(u_ch_f4, ls_texel, 0);
    vec4 ls_f5 = texelFetch(u_ch_f5, ls_texel, 0);
    vec4 ls_f6 = texelFetch(u_ch_f6, ls_texel, 0);
    vec4 ls_f7 = texelFetch(u_ch_f7, ls_texel, 0);
    uvec4 ls_i0 = texelFetch(u_ch_i0, ls_texel, 0);
    ch0_c0_diffuse_irradiance = ls_f3.xyz;
    ch1_c1_specular = vec3(ls_f3.w, ls_f4.xy);
    ch2_global_N = vec3(ls_f0.w, ls_f1.xy);
    ch3_global_Ng = vec3(ls_f1.zw, ls_f2.x);
    ch4_global_I = ls_f2.yzw;
    ch5_c5_sub = vec3(ls_f5.w, ls_f6.xy);
    ch6_c4_F0 = ls_f5.xyz;
    ch7_c3_div = ls_f4.w;
    ch8_c2_div = ls_f4.z;
    ch9_c7_kd = vec3(ls_f6.w, ls_f7.xy);
    ch10_c6_saturate = ls_f6.z;
    ch11_global_seed = int(ls_i0.x);
    ch12_global_P = ls_f0.xyz;
    ch13_global_prim_id = int(ls_i0.y);
    int ls_pid = ch13_global_prim_id;
    bool ls_linked = !u_use_light_link || texelFetch(u_light_link, ivec2(ls_pid % u_light_link_width, ls_pid / u_light_link_width), 0).r != 0u;
    vec3 o_Ci = ls_linked ? ls_surface(true) - ls_surface(false) : vec3(0.0);
#ifdef LS_SAMPLE_LIST
    ls_color = vec4(ls_finite(o_Ci) * u_output_scale, 1.0);
#else
    ls_color = vec4(ls_finite(o_Ci), 1.0);
#endif
}
