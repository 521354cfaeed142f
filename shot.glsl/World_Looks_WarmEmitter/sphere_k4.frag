#version 430 core
// Lightspeed dynamic shader: World_Looks_WarmEmitter_sphere_k4
// surface /World/Looks/WarmEmitter; light of type sphere, 4 samples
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
uniform mat4 u_light_light_to_world;  // light_to_world
uniform float u_light_radius;  // radius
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
uniform vec3 u_light_fold3;  // host-evaluated transform_point(...) of light parameters
uniform float u_light_fold4;  // host-evaluated mul(...) of light parameters
uniform vec3 u_light_fold5;  // host-evaluated select(...) of light parameters
uniform usampler2D u_light_link;
uniform sampler2D u_ch_f0;
uniform sampler2D u_ch_f1;
uniform sampler2D u_ch_f2;
uniform sampler2D u_ch_f3;
uniform sampler2D u_ch_f4;
uniform usampler2D u_ch_i0;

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
float ch5_c2_div;  // c2_div
vec3 ch6_global_P;  // global:P
int ch7_global_seed;  // global:seed
int ch8_global_prim_id;  // global:prim_id

// The light, translated whole (paper 3.2.3): sample k of LS_K.
void ls_light(int ls_k, out vec3 lo_L, out vec3 lo_Cl, out float lo_light_diffuse, out float lo_light_specular) {
    lo_L = vec3(0.0);
    lo_Cl = vec3(0.0);
    lo_light_diffuse = 0.0;
    lo_light_specular = 0.0;
    vec3 v0_center = vec3(0.0);
    float v1_radius = 0.0;
    vec3 v2_to_center = vec3(0.0);
    float v3_dist2 = 0.0;
    float v4_one_minus_cos = 0.0;
    vec3 v5_direction = vec3(0.0);
    vec3 v6_Cl = vec3(0.0);
    v0_center = u_light_fold3;
    v1_radius = u_light_fold4;
    vec3 t268 = (v0_center - ch6_global_P);
    v2_to_center = t268;
    float t269 = ls_dot(v2_to_center, v2_to_center);
    float t270 = max(t269, 9.999999682655225e-21);
    v3_dist2 = t270;
    float t271 = (v1_radius * v1_radius);
    float t272 = (t271 / v3_dist2);
    float t273 = min(t272, 1.0);
    float t274 = (1.0 - t273);
    float t275 = sqrt(max(t274, 0.0));
    float t276 = (1.0 + t275);
    float t277 = (t273 / t276);
    v4_one_minus_cos = t277;
    float t278 = sqrt(max(v3_dist2, 0.0));
    vec3 t279 = (v2_to_center / t278);
    float t280 = t279.z;
    bool t281 = (t280 >= 0.0);
    float t282 = (t281 ? 1.0 : (-1.0));
    float t283 = t279.x;
    float t284 = (t282 * t283);
    float t285 = (t284 * t283);
    float t286 = (t282 + t280);
    float t287 = ((-1.0) / t286);
    float t288 = (t285 * t287);
    float t289 = (1.0 + t288);
    float t290 = t279.y;
    float t291 = (t283 * t290);
    float t292 = (t291 * t287);
    float t293 = (t282 * t292);
    float t294 = (-t282);
    float t295 = (t294 * t283);
    vec3 t296 = vec3(t289, t293, t295);
    float t297 = (float(u_light_index) * 7919.0);
    float t298 = (t297 + 17.0);
    int t299 = int(t298);
    vec2 t300 = ls_sample_2d(ch7_global_seed, ls_k, LS_K, t299);
    float t301 = t300.x;
    float t302 = (t301 * v4_one_minus_cos);
    float t303 = (2.0 - t302);
    float t304 = (t302 * t303);
    float t305 = sqrt(max(t304, 0.0));
    float t306 = t300.y;
    float t307 = (6.2831854820251465 * t306);
    float t308 = cos(t307);
    float t309 = (t305 * t308);
    vec3 t310 = (t296 * t309);
    float t311 = (t290 * t290);
    float t312 = (t311 * t287);
    float t313 = (t282 + t312);
    float t314 = (-t290);
    vec3 t315 = vec3(t292, t313, t314);
    float t316 = sin(t307);
    float t317 = (t305 * t316);
    vec3 t318 = (t315 * t317);
    vec3 t319 = (t310 + t318);
    float t320 = (1.0 - t302);
    vec3 t321 = (t279 * t320);
    vec3 t322 = (t319 + t321);
    vec3 t323 = ls_normalize(t322);
    v5_direction = t323;
    float t324 = (v1_radius * v1_radius);
    bool t325 = (v3_dist2 > t324);
    float t326 = (12.566370964050293 * v1_radius);
    float t327 = (t326 * v1_radius);
    float t328 = max(t327, 9.999999682655225e-21);
    vec3 t329 = (u_light_fold5 / t328);
    vec3 t330 = (u_light_normalize ? t329 : u_light_fold5);
    float t331 = (6.2831854820251465 * v4_one_minus_cos);
    float t332 = float(LS_K);
    float t333 = (t331 / t332);
    vec3 t334 = (t330 * t333);
    vec3 t335 = (t325 ? t334 : vec3(0.0, 0.0, 0.0));
    v6_Cl = t335;
    float t336 = v6_Cl.x;
    float t337 = abs(t336);
    float t338 = v6_Cl.y;
    float t339 = abs(t338);
    float t340 = v6_Cl.z;
    float t341 = abs(t340);
    float t342 = max(t339, t341);
    float t343 = max(t337, t342);
    bool t344 = (t343 > 0.0);
    bool t345 = (u_light_shadow_enable && t344);
    if (t345) {
        float t346 = ls_dot(v5_direction, v2_to_center);
        float t347 = (v1_radius * v1_radius);
        float t348 = (t346 * t346);
        float t349 = (v3_dist2 - t348);
        float t350 = (t347 - t349);
        float t351 = max(t350, 0.0);
        float t352 = sqrt(max(t351, 0.0));
        float t353 = (t346 - t352);
        vec3 t354 = (v5_direction * t353);
        vec3 t355 = (ch6_global_P + t354);
        float t356 = ls_shadow_hook(ch6_global_P, t355, u_light_index);
        vec3 t357 = (u_light_shadow_color * (1.0 - t356) + vec3(1.0, 1.0, 1.0) * t356);
        vec3 t358 = (v6_Cl * t357);
        v6_Cl = t358;
    }
    lo_L = v5_direction;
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
    vec3 v2_kd = vec3(0.0);
    float v3_alpha = 0.0;
    vec3 v4_diffuse_irradiance = vec3(0.0);
    vec3 v5_specular = vec3(0.0);
    float v6_NdotL = 0.0;
    vec3 v7_H = vec3(0.0);
    float v8_sin2_NH = 0.0;
    float v9_VdotH = 0.0;
    v0_F0 = u_fold0;
    v1_F90 = u_fold1;
    v2_kd = u_p_PreviewSurface_diffuseColor;
    v3_alpha = u_fold2;
    v4_diffuse_irradiance = ch0_c0_diffuse_irradiance;
    v5_specular = ch1_c1_specular;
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
            v6_NdotL = t8;
            bool t9 = (v6_NdotL > 0.0);
            if (t9) {
                vec3 t10 = (-ch4_global_I);
                vec3 t11 = (lv_L + t10);
                vec3 t12 = ls_normalize(t11);
                v7_H = t12;
                vec3 t13 = cross(t7, v7_H);
                float t14 = ls_dot(t13, t13);
                v8_sin2_NH = t14;
                float t15 = ls_dot(t10, v7_H);
                float t16 = min(max(t15, 0.0), 1.0);
                v9_VdotH = t16;
                vec3 t17 = (lv_Cl * lv_light_specular);
                vec3 t18 = (v1_F90 - v0_F0);
                float t19 = (1.0 - v9_VdotH);
                float t20 = min(max(t19, 0.0), 1.0);
                float t21 = (t20 * t20);
                float t22 = (t21 * t21);
                float t23 = (t22 * t20);
                vec3 t24 = (t18 * t23);
                vec3 t25 = (v0_F0 + t24);
                float t26 = (v3_alpha * v3_alpha);
                float t27 = (t26 * 0.31830987334251404);
                float t28 = ls_dot(t7, v7_H);
                float t29 = min(max(t28, 0.0), 1.0);
                float t30 = (t26 * t29);
                float t31 = (t30 * t29);
                float t32 = (t31 + v8_sin2_NH);
                float t33 = (t32 * t32);
                float t34 = max(t33, 1.0000000031710769e-30);
                float t35 = (t27 / t34);
                float t36 = (2.0 * v6_NdotL);
                float t37 = (1.0 - t26);
                float t38 = (t37 * v6_NdotL);
                float t39 = (t38 * v6_NdotL);
                float t40 = (t26 + t39);
                float t41 = sqrt(max(t40, 0.0));
                float t42 = (v6_NdotL + t41);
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
                vec3 t60 = (t59 + ch5_c2_div);
                vec3 t61 = (t17 * t60);
                vec3 t62 = (v5_specular + t61);
                v5_specular = t62;
                float t63 = (lv_light_diffuse * v6_NdotL);
                float t64 = (t63 * 0.31830987334251404);
                vec3 t65 = (lv_Cl * t64);
                vec3 t66 = (v4_diffuse_irradiance + t65);
                v4_diffuse_irradiance = t66;
            }
        }
        {
            ls_light(1, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t67 = ls_normalize(ch2_global_N);
            vec3 t68 = ls_normalize(ch3_global_Ng);
            float t69 = ls_dot(t67, t68);
            bool t70 = (t69 < 0.0);
            vec3 t71 = (-t67);
            vec3 t72 = (t70 ? t71 : t67);
            vec3 t73 = (ls_dot(t68, ch4_global_I) < 0.0 ? t72 : -t72);
            float t74 = ls_dot(t73, lv_L);
            v6_NdotL = t74;
            bool t75 = (v6_NdotL > 0.0);
            if (t75) {
                vec3 t76 = (-ch4_global_I);
                vec3 t77 = (lv_L + t76);
                vec3 t78 = ls_normalize(t77);
                v7_H = t78;
                vec3 t79 = cross(t73, v7_H);
                float t80 = ls_dot(t79, t79);
                v8_sin2_NH = t80;
                float t81 = ls_dot(t76, v7_H);
                float t82 = min(max(t81, 0.0), 1.0);
                v9_VdotH = t82;
                vec3 t83 = (lv_Cl * lv_light_specular);
                vec3 t84 = (v1_F90 - v0_F0);
                float t85 = (1.0 - v9_VdotH);
                float t86 = min(max(t85, 0.0), 1.0);
                float t87 = (t86 * t86);
                float t88 = (t87 * t87);
                float t89 = (t88 * t86);
                vec3 t90 = (t84 * t89);
                vec3 t91 = (v0_F0 + t90);
                float t92 = (v3_alpha * v3_alpha);
                float t93 = (t92 * 0.31830987334251404);
                float t94 = ls_dot(t73, v7_H);
                float t95 = min(max(t94, 0.0), 1.0);
                float t96 = (t92 * t95);
                float t97 = (t96 * t95);
                float t98 = (t97 + v8_sin2_NH);
                float t99 = (t98 * t98);
                float t100 = max(t99, 1.0000000031710769e-30);
                float t101 = (t93 / t100);
                float t102 = (2.0 * v6_NdotL);
                float t103 = (1.0 - t92);
                float t104 = (t103 * v6_NdotL);
                float t105 = (t104 * v6_NdotL);
                float t106 = (t92 + t105);
                float t107 = sqrt(max(t106, 0.0));
                float t108 = (v6_NdotL + t107);
                float t109 = max(t108, 9.999999960041972e-13);
                float t110 = (t102 / t109);
                float t111 = ls_dot(t73, t76);
                float t112 = max(t111, 9.999999747378752e-05);
                float t113 = (2.0 * t112);
                float t114 = (t103 * t112);
                float t115 = (t114 * t112);
                float t116 = (t92 + t115);
                float t117 = sqrt(max(t116, 0.0));
                float t118 = (t112 + t117);
                float t119 = max(t118, 9.999999960041972e-13);
                float t120 = (t113 / t119);
                float t121 = (t110 * t120);
                float t122 = (t101 * t121);
                float t123 = (4.0 * t112);
                float t124 = (t122 / t123);
                vec3 t125 = (t91 * t124);
                vec3 t126 = (t125 + ch5_c2_div);
                vec3 t127 = (t83 * t126);
                vec3 t128 = (v5_specular + t127);
                v5_specular = t128;
                float t129 = (lv_light_diffuse * v6_NdotL);
                float t130 = (t129 * 0.31830987334251404);
                vec3 t131 = (lv_Cl * t130);
                vec3 t132 = (v4_diffuse_irradiance + t131);
                v4_diffuse_irradiance = t132;
            }
        }
        {
            ls_light(2, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t133 = ls_normalize(ch2_global_N);
            vec3 t134 = ls_normalize(ch3_global_Ng);
            float t135 = ls_dot(t133, t134);
            bool t136 = (t135 < 0.0);
            vec3 t137 = (-t133);
            vec3 t138 = (t136 ? t137 : t133);
            vec3 t139 = (ls_dot(t134, ch4_global_I) < 0.0 ? t138 : -t138);
            float t140 = ls_dot(t139, lv_L);
            v6_NdotL = t140;
            bool t141 = (v6_NdotL > 0.0);
            if (t141) {
                vec3 t142 = (-ch4_global_I);
                vec3 t143 = (lv_L + t142);
                vec3 t144 = ls_normalize(t143);
                v7_H = t144;
                vec3 t145 = cross(t139, v7_H);
                float t146 = ls_dot(t145, t145);
                v8_sin2_NH = t146;
                float t147 = ls_dot(t142, v7_H);
                float t148 = min(max(t147, 0.0), 1.0);
                v9_VdotH = t148;
                vec3 t149 = (lv_Cl * lv_light_specular);
                vec3 t150 = (v1_F90 - v0_F0);
                float t151 = (1.0 - v9_VdotH);
                float t152 = min(max(t151, 0.0), 1.0);
                float t153 = (t152 * t152);
                float t154 = (t153 * t153);
                float t155 = (t154 * t152);
                vec3 t156 = (t150 * t155);
                vec3 t157 = (v0_F0 + t156);
                float t158 = (v3_alpha * v3_alpha);
                float t159 = (t158 * 0.31830987334251404);
                float t160 = ls_dot(t139, v7_H);
                float t161 = min(max(t160, 0.0), 1.0);
                float t162 = (t158 * t161);
                float t163 = (t162 * t161);
                float t164 = (t163 + v8_sin2_NH);
                float t165 = (t164 * t164);
                float t166 = max(t165, 1.0000000031710769e-30);
                float t167 = (t159 / t166);
                float t168 = (2.0 * v6_NdotL);
                float t169 = (1.0 - t158);
                float t170 = (t169 * v6_NdotL);
                float t171 = (t170 * v6_NdotL);
                float t172 = (t158 + t171);
                float t173 = sqrt(max(t172, 0.0));
                float t174 = (v6_NdotL + t173);
                float t175 = max(t174, 9.999999960041972e-13);
                float t176 = (t168 / t175);
                float t177 = ls_dot(t139, t142);
                float t178 = max(t177, 9.999999747378752e-05);
                float t179 = (2.0 * t178);
                float t180 = (t169 * t178);
                float t181 = (t180 * t178);
                float t182 = (t158 + t181);
                float t183 = sqrt(max(t182, 0.0));
                float t184 = (t178 + t183);
                float t185 = max(t184, 9.999999960041972e-13);
                float t186 = (t179 / t185);
                float t187 = (t176 * t186);
                float t188 = (t167 * t187);
                float t189 = (4.0 * t178);
                float t190 = (t188 / t189);
                vec3 t191 = (t157 * t190);
                vec3 t192 = (t191 + ch5_c2_div);
                vec3 t193 = (t149 * t192);
                vec3 t194 = (v5_specular + t193);
                v5_specular = t194;
                float t195 = (lv_light_diffuse * v6_NdotL);
                float t196 = (t195 * 0.31830987334251404);
                vec3 t197 = (lv_Cl * t196);
                vec3 t198 = (v4_diffuse_irradiance + t197);
                v4_diffuse_irradiance = t198;
            }
        }
        {
            ls_light(3, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t199 = ls_normalize(ch2_global_N);
            vec3 t200 = ls_normalize(ch3_global_Ng);
            float t201 = ls_dot(t199, t200);
            bool t202 = (t201 < 0.0);
            vec3 t203 = (-t199);
            vec3 t204 = (t202 ? t203 : t199);
            vec3 t205 = (ls_dot(t200, ch4_global_I) < 0.0 ? t204 : -t204);
            float t206 = ls_dot(t205, lv_L);
            v6_NdotL = t206;
            bool t207 = (v6_NdotL > 0.0);
            if (t207) {
                vec3 t208 = (-ch4_global_I);
                vec3 t209 = (lv_L + t208);
                vec3 t210 = ls_normalize(t209);
                v7_H = t210;
                vec3 t211 = cross(t205, v7_H);
                float t212 = ls_dot(t211, t211);
                v8_sin2_NH = t212;
                float t213 = ls_dot(t208, v7_H);
                float t214 = min(max(t213, 0.0), 1.0);
                v9_VdotH = t214;
                vec3 t215 = (lv_Cl * lv_light_specular);
                vec3 t216 = (v1_F90 - v0_F0);
                float t217 = (1.0 - v9_VdotH);
                float t218 = min(max(t217, 0.0), 1.0);
                float t219 = (t218 * t218);
                float t220 = (t219 * t219);
                float t221 = (t220 * t218);
                vec3 t222 = (t216 * t221);
                vec3 t223 = (v0_F0 + t222);
                float t224 = (v3_alpha * v3_alpha);
                float t225 = (t224 * 0.31830987334251404);
                float t226 = ls_dot(t205, v7_H);
                float t227 = min(max(t226, 0.0), 1.0);
                float t228 = (t224 * t227);
                float t229 = (t228 * t227);
                float t230 = (t229 + v8_sin2_NH);
                float t231 = (t230 * t230);
                float t232 = max(t231, 1.0000000031710769e-30);
                float t233 = (t225 / t232);
                float t234 = (2.0 * v6_NdotL);
                float t235 = (1.0 - t224);
                float t236 = (t235 * v6_NdotL);
                float t237 = (t236 * v6_NdotL);
                float t238 = (t224 + t237);
                float t239 = sqrt(max(t238, 0.0));
                float t240 = (v6_NdotL + t239);
                float t241 = max(t240, 9.999999960041972e-13);
                float t242 = (t234 / t241);
                float t243 = ls_dot(t205, t208);
                float t244 = max(t243, 9.999999747378752e-05);
                float t245 = (2.0 * t244);
                float t246 = (t235 * t244);
                float t247 = (t246 * t244);
                float t248 = (t224 + t247);
                float t249 = sqrt(max(t248, 0.0));
                float t250 = (t244 + t249);
                float t251 = max(t250, 9.999999960041972e-13);
                float t252 = (t245 / t251);
                float t253 = (t242 * t252);
                float t254 = (t233 * t253);
                float t255 = (4.0 * t244);
                float t256 = (t254 / t255);
                vec3 t257 = (t223 * t256);
                vec3 t258 = (t257 + ch5_c2_div);
                vec3 t259 = (t215 * t258);
                vec3 t260 = (v5_specular + t259);
                v5_specular = t260;
                float t261 = (lv_light_diffuse * v6_NdotL);
                float t262 = (t261 * 0.31830987334251404);
                vec3 t263 = (lv_Cl * t262);
                vec3 t264 = (v4_diffuse_irradiance + t263);
                v4_diffuse_irradiance = t264;
            }
        }
    }
    vec3 t265 = (v2_kd * v4_diffuse_irradiance);
    vec3 t266 = (u_p_PreviewSurface_emissiveColor + t265);
    vec3 t267 = (t266 + v5_specular);
    o_Ci = t267;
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
    uvec4 ls_i0 = texelFetch(u_ch_i0, ls_texel, 0);
    ch0_c0_diffuse_irradiance = ls_f3.xyz;
    ch1_c1_specular = vec3(ls_f3.w, ls_f4.xy);
    ch2_global_N = vec3(ls_f0.w, ls_f1.xy);
    ch3_global_Ng = vec3(ls_f1.zw, ls_f2.x);
    ch4_global_I = ls_f2.yzw;
    ch5_c2_div = ls_f4.z;
    ch6_global_P = ls_f0.xyz;
    ch7_global_seed = int(ls_i0.x);
    ch8_global_prim_id = int(ls_i0.y);
    int ls_pid = ch8_global_prim_id;
    bool ls_linked = !u_use_light_link || texelFetch(u_light_link, ivec2(ls_pid % u_light_link_width, ls_pid / u_light_link_width), 0).r != 0u;
    vec3 o_Ci = ls_linked ? ls_surface(true) - ls_surface(false) : vec3(0.0);
#ifdef LS_SAMPLE_LIST
    ls_color = vec4(ls_finite(o_Ci) * u_output_scale, 1.0);
#else
    ls_color = vec4(ls_finite(o_Ci), 1.0);
#endif
}
