#version 430 core
// Lightspeed dynamic shader: World_Looks_Gold_cylinder_k4
// surface /World/Looks/Gold; light of type cylinder, 4 samples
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
uniform vec3 u_p_PreviewSurface_diffuseColor;  // PreviewSurface__diffuseColor
uniform float u_p_PreviewSurface_roughness;  // PreviewSurface__roughness
uniform vec3 u_p_PreviewSurface_emissiveColor;  // PreviewSurface__emissiveColor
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
uniform vec3 u_fold0;  // host-evaluated mix(...) of surface parameters
uniform vec3 u_fold1;  // host-evaluated mix(...) of surface parameters
uniform float u_fold2;  // host-evaluated pow(...) of surface parameters
uniform float u_light_fold3;  // host-evaluated mul(...) of light parameters
uniform float u_light_fold4;  // host-evaluated mul(...) of light parameters
uniform float u_light_fold5;  // host-evaluated div(...) of light parameters
uniform vec3 u_light_fold6;  // host-evaluated select(...) of light parameters
uniform float u_light_fold7;  // host-evaluated mul(...) of light parameters
uniform usampler2D u_light_link;
uniform sampler2D u_ch_f0;
uniform sampler2D u_ch_f1;
uniform sampler2D u_ch_f2;
uniform sampler2D u_ch_f3;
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
vec3 ch0_c0_specular;  // c0_specular
vec3 ch1_global_N;  // global:N
vec3 ch2_global_Ng;  // global:Ng
vec3 ch3_global_I;  // global:I
float ch4_c1_div;  // c1_div
int ch5_global_seed;  // global:seed
vec3 ch6_global_P;  // global:P
int ch7_global_prim_id;  // global:prim_id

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
    float t250 = (float(u_light_index) * 7919.0);
    float t251 = (t250 + 17.0);
    int t252 = int(t251);
    vec2 t253 = ls_sample_2d(ch5_global_seed, ls_k, LS_K, t252);
    v0_u = t253;
    vec3 t254 = (u_light_world_to_light * vec4(ch6_global_P, 1.0)).xyz;
    float t255 = t254.y;
    float t256 = (t255 * t255);
    float t257 = t254.z;
    float t258 = (t257 * t257);
    float t259 = (t256 + t258);
    float t260 = sqrt(max(t259, 0.0));
    float t261 = max(t260, u_light_radius);
    v1_axis_distance = t261;
    float t262 = t254.x;
    float t263 = (u_light_fold3 - t262);
    float t264 = ls_atan2(t263, v1_axis_distance);
    float t265 = (u_light_fold4 - t262);
    float t266 = ls_atan2(t265, v1_axis_distance);
    float t267 = (t264 - t266);
    bool t268 = (t267 < 9.999999717180685e-10);
    float t269 = v0_u.x;
    float t270 = (t269 - 0.5);
    float t271 = (t270 * u_light_length);
    float t272 = (t267 * t269);
    float t273 = (t266 + t272);
    float t274 = tan(t273);
    float t275 = (v1_axis_distance * t274);
    float t276 = (t262 + t275);
    float t277 = (t268 ? t271 : t276);
    v2_along = t277;
    float t278 = ls_atan2(t263, v1_axis_distance);
    float t279 = ls_atan2(t265, v1_axis_distance);
    float t280 = (t278 - t279);
    bool t281 = (t280 < 9.999999717180685e-10);
    float t282 = max(t280, 9.999999960041972e-13);
    float t283 = (v1_axis_distance * v1_axis_distance);
    float t284 = v0_u.x;
    float t285 = (t280 * t284);
    float t286 = (t279 + t285);
    float t287 = tan(t286);
    float t288 = (v1_axis_distance * t287);
    float t289 = (t262 + t288);
    float t290 = (t289 - t262);
    float t291 = (t290 * t290);
    float t292 = (t283 + t291);
    float t293 = (t282 * t292);
    float t294 = (v1_axis_distance / t293);
    float t295 = (t281 ? u_light_fold5 : t294);
    v3_along_density = t295;
    float t296 = v0_u.y;
    float t297 = (6.2831854820251465 * t296);
    float t298 = cos(t297);
    float t299 = (u_light_radius * t298);
    float t300 = sin(t297);
    float t301 = (u_light_radius * t300);
    vec3 t302 = vec3(v2_along, t299, t301);
    vec3 t303 = (u_light_light_to_world * vec4(t302, 1.0)).xyz;
    vec3 t304 = (t303 - ch6_global_P);
    v4_to_light = t304;
    float t305 = ls_dot(v4_to_light, v4_to_light);
    float t306 = max(t305, 9.999999682655225e-21);
    float t307 = sqrt(max(t306, 0.0));
    vec3 t308 = (v4_to_light / t307);
    v5_Ldir = t308;
    float t309 = v0_u.y;
    float t310 = (6.2831854820251465 * t309);
    float t311 = cos(t310);
    float t312 = sin(t310);
    vec3 t313 = vec3(0.0, t311, t312);
    vec3 t314 = (t313 * inverse(mat3(u_light_light_to_world)));
    vec3 t315 = ls_normalize(t314);
    vec3 t316 = (-v5_Ldir);
    float t317 = ls_dot(t315, t316);
    bool t318 = (t317 > 0.0);
    float t319 = (u_light_fold7 / v3_along_density);
    float t320 = (t317 * t319);
    float t321 = ls_dot(v4_to_light, v4_to_light);
    float t322 = max(t321, 9.999999682655225e-21);
    float t323 = float(LS_K);
    float t324 = (t322 * t323);
    float t325 = (t320 / t324);
    vec3 t326 = (u_light_fold6 * t325);
    vec3 t327 = (t318 ? t326 : vec3(0.0, 0.0, 0.0));
    v6_Cl = t327;
    float t328 = v6_Cl.x;
    float t329 = abs(t328);
    float t330 = v6_Cl.y;
    float t331 = abs(t330);
    float t332 = v6_Cl.z;
    float t333 = abs(t332);
    float t334 = max(t331, t333);
    float t335 = max(t329, t334);
    bool t336 = (t335 > 0.0);
    bool t337 = (u_light_shadow_enable && t336);
    if (t337) {
        float t338 = v0_u.y;
        float t339 = (6.2831854820251465 * t338);
        float t340 = cos(t339);
        float t341 = (u_light_radius * t340);
        float t342 = sin(t339);
        float t343 = (u_light_radius * t342);
        vec3 t344 = vec3(v2_along, t341, t343);
        vec3 t345 = (u_light_light_to_world * vec4(t344, 1.0)).xyz;
        float t346 = ls_shadow_hook(ch6_global_P, t345, u_light_index);
        vec3 t347 = (u_light_shadow_color * (1.0 - t346) + vec3(1.0, 1.0, 1.0) * t346);
        vec3 t348 = (v6_Cl * t347);
        v6_Cl = t348;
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
    vec3 v0_F0 = vec3(0.0);
    vec3 v1_F90 = vec3(0.0);
    float v2_alpha = 0.0;
    vec3 v3_specular = vec3(0.0);
    float v4_NdotL = 0.0;
    vec3 v5_H = vec3(0.0);
    float v6_sin2_NH = 0.0;
    float v7_VdotH = 0.0;
    v0_F0 = u_fold0;
    v1_F90 = u_fold1;
    v2_alpha = u_fold2;
    v3_specular = ch0_c0_specular;
    if (ls_lit) {
        {
            ls_light(0, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t1 = ls_normalize(ch1_global_N);
            vec3 t2 = ls_normalize(ch2_global_Ng);
            float t3 = ls_dot(t1, t2);
            bool t4 = (t3 < 0.0);
            vec3 t5 = (-t1);
            vec3 t6 = (t4 ? t5 : t1);
            vec3 t7 = (ls_dot(t2, ch3_global_I) < 0.0 ? t6 : -t6);
            float t8 = ls_dot(t7, lv_L);
            v4_NdotL = t8;
            bool t9 = (v4_NdotL > 0.0);
            if (t9) {
                vec3 t10 = (-ch3_global_I);
                vec3 t11 = (lv_L + t10);
                vec3 t12 = ls_normalize(t11);
                v5_H = t12;
                vec3 t13 = cross(t7, v5_H);
                float t14 = ls_dot(t13, t13);
                v6_sin2_NH = t14;
                float t15 = ls_dot(t10, v5_H);
                float t16 = min(max(t15, 0.0), 1.0);
                v7_VdotH = t16;
                vec3 t17 = (lv_Cl * lv_light_specular);
                vec3 t18 = (v1_F90 - v0_F0);
                float t19 = (1.0 - v7_VdotH);
                float t20 = min(max(t19, 0.0), 1.0);
                float t21 = (t20 * t20);
                float t22 = (t21 * t21);
                float t23 = (t22 * t20);
                vec3 t24 = (t18 * t23);
                vec3 t25 = (v0_F0 + t24);
                float t26 = (v2_alpha * v2_alpha);
                float t27 = (t26 * 0.31830987334251404);
                float t28 = ls_dot(t7, v5_H);
                float t29 = min(max(t28, 0.0), 1.0);
                float t30 = (t26 * t29);
                float t31 = (t30 * t29);
                float t32 = (t31 + v6_sin2_NH);
                float t33 = (t32 * t32);
                float t34 = max(t33, 1.0000000031710769e-30);
                float t35 = (t27 / t34);
                float t36 = (2.0 * v4_NdotL);
                float t37 = (1.0 - t26);
                float t38 = (t37 * v4_NdotL);
                float t39 = (t38 * v4_NdotL);
                float t40 = (t26 + t39);
                float t41 = sqrt(max(t40, 0.0));
                float t42 = (v4_NdotL + t41);
                float t43 = max(t42, 9.999999960041972e-13);
                float t44 = (t36 / t43);
                float t45 = ls_dot(t7, t10);
                float t46 = max(t45, 9.999999747378752e-05);
                float t47 = (2.0 * t46);
                float t48 = (t37 * t46);
                float t49 = (t48 * t46);
                float t50 = (t26 + t49);
                float t51 = sqrt(max(t50, 0.0));
                float t52 = (t46 + t51);
                float t53 = max(t52, 9.999999960041972e-13);
                float t54 = (t47 / t53);
                float t55 = (t44 * t54);
                float t56 = (t35 * t55);
                float t57 = (4.0 * t46);
                float t58 = (t56 / t57);
                vec3 t59 = (t25 * t58);
                vec3 t60 = (t59 + ch4_c1_div);
                vec3 t61 = (t17 * t60);
                vec3 t62 = (v3_specular + t61);
                v3_specular = t62;
            }
        }
        {
            ls_light(1, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t63 = ls_normalize(ch1_global_N);
            vec3 t64 = ls_normalize(ch2_global_Ng);
            float t65 = ls_dot(t63, t64);
            bool t66 = (t65 < 0.0);
            vec3 t67 = (-t63);
            vec3 t68 = (t66 ? t67 : t63);
            vec3 t69 = (ls_dot(t64, ch3_global_I) < 0.0 ? t68 : -t68);
            float t70 = ls_dot(t69, lv_L);
            v4_NdotL = t70;
            bool t71 = (v4_NdotL > 0.0);
            if (t71) {
                vec3 t72 = (-ch3_global_I);
                vec3 t73 = (lv_L + t72);
                vec3 t74 = ls_normalize(t73);
                v5_H = t74;
                vec3 t75 = cross(t69, v5_H);
                float t76 = ls_dot(t75, t75);
                v6_sin2_NH = t76;
                float t77 = ls_dot(t72, v5_H);
                float t78 = min(max(t77, 0.0), 1.0);
                v7_VdotH = t78;
                vec3 t79 = (lv_Cl * lv_light_specular);
                vec3 t80 = (v1_F90 - v0_F0);
                float t81 = (1.0 - v7_VdotH);
                float t82 = min(max(t81, 0.0), 1.0);
                float t83 = (t82 * t82);
                float t84 = (t83 * t83);
                float t85 = (t84 * t82);
                vec3 t86 = (t80 * t85);
                vec3 t87 = (v0_F0 + t86);
                float t88 = (v2_alpha * v2_alpha);
                float t89 = (t88 * 0.31830987334251404);
                float t90 = ls_dot(t69, v5_H);
                float t91 = min(max(t90, 0.0), 1.0);
                float t92 = (t88 * t91);
                float t93 = (t92 * t91);
                float t94 = (t93 + v6_sin2_NH);
                float t95 = (t94 * t94);
                float t96 = max(t95, 1.0000000031710769e-30);
                float t97 = (t89 / t96);
                float t98 = (2.0 * v4_NdotL);
                float t99 = (1.0 - t88);
                float t100 = (t99 * v4_NdotL);
                float t101 = (t100 * v4_NdotL);
                float t102 = (t88 + t101);
                float t103 = sqrt(max(t102, 0.0));
                float t104 = (v4_NdotL + t103);
                float t105 = max(t104, 9.999999960041972e-13);
                float t106 = (t98 / t105);
                float t107 = ls_dot(t69, t72);
                float t108 = max(t107, 9.999999747378752e-05);
                float t109 = (2.0 * t108);
                float t110 = (t99 * t108);
                float t111 = (t110 * t108);
                float t112 = (t88 + t111);
                float t113 = sqrt(max(t112, 0.0));
                float t114 = (t108 + t113);
                float t115 = max(t114, 9.999999960041972e-13);
                float t116 = (t109 / t115);
                float t117 = (t106 * t116);
                float t118 = (t97 * t117);
                float t119 = (4.0 * t108);
                float t120 = (t118 / t119);
                vec3 t121 = (t87 * t120);
                vec3 t122 = (t121 + ch4_c1_div);
                vec3 t123 = (t79 * t122);
                vec3 t124 = (v3_specular + t123);
                v3_specular = t124;
            }
        }
        {
            ls_light(2, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t125 = ls_normalize(ch1_global_N);
            vec3 t126 = ls_normalize(ch2_global_Ng);
            float t127 = ls_dot(t125, t126);
            bool t128 = (t127 < 0.0);
            vec3 t129 = (-t125);
            vec3 t130 = (t128 ? t129 : t125);
            vec3 t131 = (ls_dot(t126, ch3_global_I) < 0.0 ? t130 : -t130);
            float t132 = ls_dot(t131, lv_L);
            v4_NdotL = t132;
            bool t133 = (v4_NdotL > 0.0);
            if (t133) {
                vec3 t134 = (-ch3_global_I);
                vec3 t135 = (lv_L + t134);
                vec3 t136 = ls_normalize(t135);
                v5_H = t136;
                vec3 t137 = cross(t131, v5_H);
                float t138 = ls_dot(t137, t137);
                v6_sin2_NH = t138;
                float t139 = ls_dot(t134, v5_H);
                float t140 = min(max(t139, 0.0), 1.0);
                v7_VdotH = t140;
                vec3 t141 = (lv_Cl * lv_light_specular);
                vec3 t142 = (v1_F90 - v0_F0);
                float t143 = (1.0 - v7_VdotH);
                float t144 = min(max(t143, 0.0), 1.0);
                float t145 = (t144 * t144);
                float t146 = (t145 * t145);
                float t147 = (t146 * t144);
                vec3 t148 = (t142 * t147);
                vec3 t149 = (v0_F0 + t148);
                float t150 = (v2_alpha * v2_alpha);
                float t151 = (t150 * 0.31830987334251404);
                float t152 = ls_dot(t131, v5_H);
                float t153 = min(max(t152, 0.0), 1.0);
                float t154 = (t150 * t153);
                float t155 = (t154 * t153);
                float t156 = (t155 + v6_sin2_NH);
                float t157 = (t156 * t156);
                float t158 = max(t157, 1.0000000031710769e-30);
                float t159 = (t151 / t158);
                float t160 = (2.0 * v4_NdotL);
                float t161 = (1.0 - t150);
                float t162 = (t161 * v4_NdotL);
                float t163 = (t162 * v4_NdotL);
                float t164 = (t150 + t163);
                float t165 = sqrt(max(t164, 0.0));
                float t166 = (v4_NdotL + t165);
                float t167 = max(t166, 9.999999960041972e-13);
                float t168 = (t160 / t167);
                float t169 = ls_dot(t131, t134);
                float t170 = max(t169, 9.999999747378752e-05);
                float t171 = (2.0 * t170);
                float t172 = (t161 * t170);
                float t173 = (t172 * t170);
                float t174 = (t150 + t173);
                float t175 = sqrt(max(t174, 0.0));
                float t176 = (t170 + t175);
                float t177 = max(t176, 9.999999960041972e-13);
                float t178 = (t171 / t177);
                float t179 = (t168 * t178);
                float t180 = (t159 * t179);
                float t181 = (4.0 * t170);
                float t182 = (t180 / t181);
                vec3 t183 = (t149 * t182);
                vec3 t184 = (t183 + ch4_c1_div);
                vec3 t185 = (t141 * t184);
                vec3 t186 = (v3_specular + t185);
                v3_specular = t186;
            }
        }
        {
            ls_light(3, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t187 = ls_normalize(ch1_global_N);
            vec3 t188 = ls_normalize(ch2_global_Ng);
            float t189 = ls_dot(t187, t188);
            bool t190 = (t189 < 0.0);
            vec3 t191 = (-t187);
            vec3 t192 = (t190 ? t191 : t187);
            vec3 t193 = (ls_dot(t188, ch3_global_I) < 0.0 ? t192 : -t192);
            float t194 = ls_dot(t193, lv_L);
            v4_NdotL = t194;
            bool t195 = (v4_NdotL > 0.0);
            if (t195) {
                vec3 t196 = (-ch3_global_I);
                vec3 t197 = (lv_L + t196);
                vec3 t198 = ls_normalize(t197);
                v5_H = t198;
                vec3 t199 = cross(t193, v5_H);
                float t200 = ls_dot(t199, t199);
                v6_sin2_NH = t200;
                float t201 = ls_dot(t196, v5_H);
                float t202 = min(max(t201, 0.0), 1.0);
                v7_VdotH = t202;
                vec3 t203 = (lv_Cl * lv_light_specular);
                vec3 t204 = (v1_F90 - v0_F0);
                float t205 = (1.0 - v7_VdotH);
                float t206 = min(max(t205, 0.0), 1.0);
                float t207 = (t206 * t206);
                float t208 = (t207 * t207);
                float t209 = (t208 * t206);
                vec3 t210 = (t204 * t209);
                vec3 t211 = (v0_F0 + t210);
                float t212 = (v2_alpha * v2_alpha);
                float t213 = (t212 * 0.31830987334251404);
                float t214 = ls_dot(t193, v5_H);
                float t215 = min(max(t214, 0.0), 1.0);
                float t216 = (t212 * t215);
                float t217 = (t216 * t215);
                float t218 = (t217 + v6_sin2_NH);
                float t219 = (t218 * t218);
                float t220 = max(t219, 1.0000000031710769e-30);
                float t221 = (t213 / t220);
                float t222 = (2.0 * v4_NdotL);
                float t223 = (1.0 - t212);
                float t224 = (t223 * v4_NdotL);
                float t225 = (t224 * v4_NdotL);
                float t226 = (t212 + t225);
                float t227 = sqrt(max(t226, 0.0));
                float t228 = (v4_NdotL + t227);
                float t229 = max(t228, 9.999999960041972e-13);
                float t230 = (t222 / t229);
                float t231 = ls_dot(t193, t196);
                float t232 = max(t231, 9.999999747378752e-05);
                float t233 = (2.0 * t232);
                float t234 = (t223 * t232);
                float t235 = (t234 * t232);
                float t236 = (t212 + t235);
                float t237 = sqrt(max(t236, 0.0));
                float t238 = (t232 + t237);
                float t239 = max(t238, 9.999999960041972e-13);
                float t240 = (t233 / t239);
                float t241 = (t230 * t240);
                float t242 = (t221 * t241);
                float t243 = (4.0 * t232);
                float t244 = (t242 / t243);
                vec3 t245 = (t211 * t244);
                vec3 t246 = (t245 + ch4_c1_div);
                vec3 t247 = (t203 * t246);
                vec3 t248 = (v3_specular + t247);
                v3_specular = t248;
            }
        }
    }
    vec3 t249 = (u_p_PreviewSurface_emissiveColor + v3_specular);
    o_Ci = t249;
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
    uvec4 ls_i0 = texelFetch(u_ch_i0, ls_texel, 0);
    ch0_c0_specular = ls_f3.xyz;
    ch1_global_N = vec3(ls_f0.w, ls_f1.xy);
    ch2_global_Ng = vec3(ls_f1.zw, ls_f2.x);
    ch3_global_I = ls_f2.yzw;
    ch4_c1_div = ls_f3.w;
    ch5_global_seed = int(ls_i0.x);
    ch6_global_P = ls_f0.xyz;
    ch7_global_prim_id = int(ls_i0.y);
    int ls_pid = ch7_global_prim_id;
    bool ls_linked = !u_use_light_link || texelFetch(u_light_link, ivec2(ls_pid % u_light_link_width, ls_pid / u_light_link_width), 0).r != 0u;
    vec3 o_Ci = ls_linked ? ls_surface(true) - ls_surface(false) : vec3(0.0);
#ifdef LS_SAMPLE_LIST
    ls_color = vec4(ls_finite(o_Ci) * u_output_scale, 1.0);
#else
    ls_color = vec4(ls_finite(o_Ci), 1.0);
#endif
}
