#version 430 core
// Lightspeed dynamic shader: World_Looks_RoughPlastic_disk_k4
// surface /World/Looks/RoughPlastic; light of type disk, 4 samples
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
uniform float u_p_PreviewSurface_roughness;  // PreviewSurface__roughness
uniform vec3 u_p_PreviewSurface_emissiveColor;  // PreviewSurface__emissiveColor
uniform float u_light_radius;  // radius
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
uniform float u_fold0;  // host-evaluated pow(...) of surface parameters
uniform vec3 u_light_fold1;  // host-evaluated normalize(...) of light parameters
uniform vec3 u_light_fold2;  // host-evaluated select(...) of light parameters
uniform float u_light_fold3;  // host-evaluated mul(...) of light parameters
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
int ch6_global_seed;  // global:seed
vec3 ch7_global_P;  // global:P
int ch8_global_prim_id;  // global:prim_id

// The light, translated whole (paper 3.2.3): sample k of LS_K.
void ls_light(int ls_k, out vec3 lo_L, out vec3 lo_Cl, out float lo_light_diffuse, out float lo_light_specular) {
    lo_L = vec3(0.0);
    lo_Cl = vec3(0.0);
    lo_light_diffuse = 0.0;
    lo_light_specular = 0.0;
    float v0_a = 0.0;
    float v1_c = 0.0;
    vec3 v2_to_light = vec3(0.0);
    vec3 v3_Ldir = vec3(0.0);
    vec3 v4_Cl = vec3(0.0);
    float t264 = (float(u_light_index) * 7919.0);
    float t265 = (t264 + 17.0);
    int t266 = int(t265);
    vec2 t267 = ls_sample_2d(ch6_global_seed, ls_k, LS_K, t266);
    float t268 = t267.x;
    float t269 = (2.0 * t268);
    float t270 = (t269 - 1.0);
    v0_a = t270;
    float t271 = t267.y;
    float t272 = (2.0 * t271);
    float t273 = (t272 - 1.0);
    v1_c = t273;
    float t274 = abs(v0_a);
    float t275 = abs(v1_c);
    bool t276 = (t274 > t275);
    float t277 = (t276 ? v0_a : v1_c);
    float t278 = (u_light_radius * t277);
    bool t279 = (t274 > 0.0);
    float t280 = (t279 ? v0_a : 1.0);
    float t281 = (v1_c / t280);
    float t282 = (0.7853981852531433 * t281);
    bool t283 = (t275 > 0.0);
    float t284 = (t283 ? v1_c : 1.0);
    float t285 = (v0_a / t284);
    float t286 = (0.7853981852531433 * t285);
    float t287 = (1.5707963705062866 - t286);
    float t288 = (t276 ? t282 : t287);
    float t289 = cos(t288);
    float t290 = (t278 * t289);
    float t291 = sin(t288);
    float t292 = (t278 * t291);
    vec3 t293 = vec3(t290, t292, 0.0);
    vec3 t294 = (u_light_light_to_world * vec4(t293, 1.0)).xyz;
    vec3 t295 = (t294 - ch7_global_P);
    v2_to_light = t295;
    float t296 = ls_dot(v2_to_light, v2_to_light);
    float t297 = max(t296, 9.999999682655225e-21);
    float t298 = sqrt(max(t297, 0.0));
    vec3 t299 = (v2_to_light / t298);
    v3_Ldir = t299;
    vec3 t300 = (-v3_Ldir);
    float t301 = ls_dot(u_light_fold1, t300);
    bool t302 = (t301 > 0.0);
    float t303 = (t301 * u_light_fold3);
    float t304 = ls_dot(v2_to_light, v2_to_light);
    float t305 = max(t304, 9.999999682655225e-21);
    float t306 = float(LS_K);
    float t307 = (t305 * t306);
    float t308 = (t303 / t307);
    vec3 t309 = (u_light_fold2 * t308);
    vec3 t310 = (t302 ? t309 : vec3(0.0, 0.0, 0.0));
    v4_Cl = t310;
    float t311 = v4_Cl.x;
    float t312 = abs(t311);
    float t313 = v4_Cl.y;
    float t314 = abs(t313);
    float t315 = v4_Cl.z;
    float t316 = abs(t315);
    float t317 = max(t314, t316);
    float t318 = max(t312, t317);
    bool t319 = (t318 > 0.0);
    bool t320 = (u_light_shadow_enable && t319);
    if (t320) {
        float t321 = abs(v0_a);
        float t322 = abs(v1_c);
        bool t323 = (t321 > t322);
        float t324 = (t323 ? v0_a : v1_c);
        float t325 = (u_light_radius * t324);
        bool t326 = (t321 > 0.0);
        float t327 = (t326 ? v0_a : 1.0);
        float t328 = (v1_c / t327);
        float t329 = (0.7853981852531433 * t328);
        bool t330 = (t322 > 0.0);
        float t331 = (t330 ? v1_c : 1.0);
        float t332 = (v0_a / t331);
        float t333 = (0.7853981852531433 * t332);
        float t334 = (1.5707963705062866 - t333);
        float t335 = (t323 ? t329 : t334);
        float t336 = cos(t335);
        float t337 = (t325 * t336);
        float t338 = sin(t335);
        float t339 = (t325 * t338);
        vec3 t340 = vec3(t337, t339, 0.0);
        vec3 t341 = (u_light_light_to_world * vec4(t340, 1.0)).xyz;
        float t342 = ls_shadow_hook(ch7_global_P, t341, u_light_index);
        vec3 t343 = (u_light_shadow_color * (1.0 - t342) + vec3(1.0, 1.0, 1.0) * t342);
        vec3 t344 = (v4_Cl * t343);
        v4_Cl = t344;
    }
    lo_L = v3_Ldir;
    lo_Cl = v4_Cl;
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
    float v0_alpha = 0.0;
    vec3 v1_diffuse_irradiance = vec3(0.0);
    vec3 v2_specular = vec3(0.0);
    float v3_NdotL = 0.0;
    vec3 v4_H = vec3(0.0);
    float v5_sin2_NH = 0.0;
    float v6_VdotH = 0.0;
    v0_alpha = u_fold0;
    v1_diffuse_irradiance = ch0_c0_diffuse_irradiance;
    v2_specular = ch1_c1_specular;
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
            v3_NdotL = t8;
            bool t9 = (v3_NdotL > 0.0);
            if (t9) {
                vec3 t10 = (-ch4_global_I);
                vec3 t11 = (lv_L + t10);
                vec3 t12 = ls_normalize(t11);
                v4_H = t12;
                vec3 t13 = cross(t7, v4_H);
                float t14 = ls_dot(t13, t13);
                v5_sin2_NH = t14;
                float t15 = ls_dot(t10, v4_H);
                float t16 = min(max(t15, 0.0), 1.0);
                v6_VdotH = t16;
                vec3 t17 = (lv_Cl * lv_light_specular);
                float t18 = (1.0 - v6_VdotH);
                float t19 = min(max(t18, 0.0), 1.0);
                float t20 = (t19 * t19);
                float t21 = (t20 * t20);
                float t22 = (t21 * t19);
                vec3 t23 = (vec3(0.9599999785423279, 0.9599999785423279, 0.9599999785423279) * t22);
                vec3 t24 = (vec3(0.04000000283122063, 0.04000000283122063, 0.04000000283122063) + t23);
                float t25 = (v0_alpha * v0_alpha);
                float t26 = (t25 * 0.31830987334251404);
                float t27 = ls_dot(t7, v4_H);
                float t28 = min(max(t27, 0.0), 1.0);
                float t29 = (t25 * t28);
                float t30 = (t29 * t28);
                float t31 = (t30 + v5_sin2_NH);
                float t32 = (t31 * t31);
                float t33 = max(t32, 1.0000000031710769e-30);
                float t34 = (t26 / t33);
                float t35 = (2.0 * v3_NdotL);
                float t36 = (1.0 - t25);
                float t37 = (t36 * v3_NdotL);
                float t38 = (t37 * v3_NdotL);
                float t39 = (t25 + t38);
                float t40 = sqrt(max(t39, 0.0));
                float t41 = (v3_NdotL + t40);
                float t42 = max(t41, 9.999999960041972e-13);
                float t43 = (t35 / t42);
                float t44 = ls_dot(t7, t10);
                float t45 = max(t44, 9.999999747378752e-05);
                float t46 = (2.0 * t45);
                float t47 = (t36 * t45);
                float t48 = (t47 * t45);
                float t49 = (t25 + t48);
                float t50 = sqrt(max(t49, 0.0));
                float t51 = (t45 + t50);
                float t52 = max(t51, 9.999999960041972e-13);
                float t53 = (t46 / t52);
                float t54 = (t43 * t53);
                float t55 = (t34 * t54);
                float t56 = (4.0 * t45);
                float t57 = (t55 / t56);
                vec3 t58 = (t24 * t57);
                vec3 t59 = (t58 + ch5_c2_div);
                vec3 t60 = (t17 * t59);
                vec3 t61 = (v2_specular + t60);
                v2_specular = t61;
                float t62 = (lv_light_diffuse * v3_NdotL);
                float t63 = (t62 * 0.31830987334251404);
                vec3 t64 = (lv_Cl * t63);
                vec3 t65 = (v1_diffuse_irradiance + t64);
                v1_diffuse_irradiance = t65;
            }
        }
        {
            ls_light(1, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t66 = ls_normalize(ch2_global_N);
            vec3 t67 = ls_normalize(ch3_global_Ng);
            float t68 = ls_dot(t66, t67);
            bool t69 = (t68 < 0.0);
            vec3 t70 = (-t66);
            vec3 t71 = (t69 ? t70 : t66);
            vec3 t72 = (ls_dot(t67, ch4_global_I) < 0.0 ? t71 : -t71);
            float t73 = ls_dot(t72, lv_L);
            v3_NdotL = t73;
            bool t74 = (v3_NdotL > 0.0);
            if (t74) {
                vec3 t75 = (-ch4_global_I);
                vec3 t76 = (lv_L + t75);
                vec3 t77 = ls_normalize(t76);
                v4_H = t77;
                vec3 t78 = cross(t72, v4_H);
                float t79 = ls_dot(t78, t78);
                v5_sin2_NH = t79;
                float t80 = ls_dot(t75, v4_H);
                float t81 = min(max(t80, 0.0), 1.0);
                v6_VdotH = t81;
                vec3 t82 = (lv_Cl * lv_light_specular);
                float t83 = (1.0 - v6_VdotH);
                float t84 = min(max(t83, 0.0), 1.0);
                float t85 = (t84 * t84);
                float t86 = (t85 * t85);
                float t87 = (t86 * t84);
                vec3 t88 = (vec3(0.9599999785423279, 0.9599999785423279, 0.9599999785423279) * t87);
                vec3 t89 = (vec3(0.04000000283122063, 0.04000000283122063, 0.04000000283122063) + t88);
                float t90 = (v0_alpha * v0_alpha);
                float t91 = (t90 * 0.31830987334251404);
                float t92 = ls_dot(t72, v4_H);
                float t93 = min(max(t92, 0.0), 1.0);
                float t94 = (t90 * t93);
                float t95 = (t94 * t93);
                float t96 = (t95 + v5_sin2_NH);
                float t97 = (t96 * t96);
                float t98 = max(t97, 1.0000000031710769e-30);
                float t99 = (t91 / t98);
                float t100 = (2.0 * v3_NdotL);
                float t101 = (1.0 - t90);
                float t102 = (t101 * v3_NdotL);
                float t103 = (t102 * v3_NdotL);
                float t104 = (t90 + t103);
                float t105 = sqrt(max(t104, 0.0));
                float t106 = (v3_NdotL + t105);
                float t107 = max(t106, 9.999999960041972e-13);
                float t108 = (t100 / t107);
                float t109 = ls_dot(t72, t75);
                float t110 = max(t109, 9.999999747378752e-05);
                float t111 = (2.0 * t110);
                float t112 = (t101 * t110);
                float t113 = (t112 * t110);
                float t114 = (t90 + t113);
                float t115 = sqrt(max(t114, 0.0));
                float t116 = (t110 + t115);
                float t117 = max(t116, 9.999999960041972e-13);
                float t118 = (t111 / t117);
                float t119 = (t108 * t118);
                float t120 = (t99 * t119);
                float t121 = (4.0 * t110);
                float t122 = (t120 / t121);
                vec3 t123 = (t89 * t122);
                vec3 t124 = (t123 + ch5_c2_div);
                vec3 t125 = (t82 * t124);
                vec3 t126 = (v2_specular + t125);
                v2_specular = t126;
                float t127 = (lv_light_diffuse * v3_NdotL);
                float t128 = (t127 * 0.31830987334251404);
                vec3 t129 = (lv_Cl * t128);
                vec3 t130 = (v1_diffuse_irradiance + t129);
                v1_diffuse_irradiance = t130;
            }
        }
        {
            ls_light(2, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t131 = ls_normalize(ch2_global_N);
            vec3 t132 = ls_normalize(ch3_global_Ng);
            float t133 = ls_dot(t131, t132);
            bool t134 = (t133 < 0.0);
            vec3 t135 = (-t131);
            vec3 t136 = (t134 ? t135 : t131);
            vec3 t137 = (ls_dot(t132, ch4_global_I) < 0.0 ? t136 : -t136);
            float t138 = ls_dot(t137, lv_L);
            v3_NdotL = t138;
            bool t139 = (v3_NdotL > 0.0);
            if (t139) {
                vec3 t140 = (-ch4_global_I);
                vec3 t141 = (lv_L + t140);
                vec3 t142 = ls_normalize(t141);
                v4_H = t142;
                vec3 t143 = cross(t137, v4_H);
                float t144 = ls_dot(t143, t143);
                v5_sin2_NH = t144;
                float t145 = ls_dot(t140, v4_H);
                float t146 = min(max(t145, 0.0), 1.0);
                v6_VdotH = t146;
                vec3 t147 = (lv_Cl * lv_light_specular);
                float t148 = (1.0 - v6_VdotH);
                float t149 = min(max(t148, 0.0), 1.0);
                float t150 = (t149 * t149);
                float t151 = (t150 * t150);
                float t152 = (t151 * t149);
                vec3 t153 = (vec3(0.9599999785423279, 0.9599999785423279, 0.9599999785423279) * t152);
                vec3 t154 = (vec3(0.04000000283122063, 0.04000000283122063, 0.04000000283122063) + t153);
                float t155 = (v0_alpha * v0_alpha);
                float t156 = (t155 * 0.31830987334251404);
                float t157 = ls_dot(t137, v4_H);
                float t158 = min(max(t157, 0.0), 1.0);
                float t159 = (t155 * t158);
                float t160 = (t159 * t158);
                float t161 = (t160 + v5_sin2_NH);
                float t162 = (t161 * t161);
                float t163 = max(t162, 1.0000000031710769e-30);
                float t164 = (t156 / t163);
                float t165 = (2.0 * v3_NdotL);
                float t166 = (1.0 - t155);
                float t167 = (t166 * v3_NdotL);
                float t168 = (t167 * v3_NdotL);
                float t169 = (t155 + t168);
                float t170 = sqrt(max(t169, 0.0));
                float t171 = (v3_NdotL + t170);
                float t172 = max(t171, 9.999999960041972e-13);
                float t173 = (t165 / t172);
                float t174 = ls_dot(t137, t140);
                float t175 = max(t174, 9.999999747378752e-05);
                float t176 = (2.0 * t175);
                float t177 = (t166 * t175);
                float t178 = (t177 * t175);
                float t179 = (t155 + t178);
                float t180 = sqrt(max(t179, 0.0));
                float t181 = (t175 + t180);
                float t182 = max(t181, 9.999999960041972e-13);
                float t183 = (t176 / t182);
                float t184 = (t173 * t183);
                float t185 = (t164 * t184);
                float t186 = (4.0 * t175);
                float t187 = (t185 / t186);
                vec3 t188 = (t154 * t187);
                vec3 t189 = (t188 + ch5_c2_div);
                vec3 t190 = (t147 * t189);
                vec3 t191 = (v2_specular + t190);
                v2_specular = t191;
                float t192 = (lv_light_diffuse * v3_NdotL);
                float t193 = (t192 * 0.31830987334251404);
                vec3 t194 = (lv_Cl * t193);
                vec3 t195 = (v1_diffuse_irradiance + t194);
                v1_diffuse_irradiance = t195;
            }
        }
        {
            ls_light(3, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t196 = ls_normalize(ch2_global_N);
            vec3 t197 = ls_normalize(ch3_global_Ng);
            float t198 = ls_dot(t196, t197);
            bool t199 = (t198 < 0.0);
            vec3 t200 = (-t196);
            vec3 t201 = (t199 ? t200 : t196);
            vec3 t202 = (ls_dot(t197, ch4_global_I) < 0.0 ? t201 : -t201);
            float t203 = ls_dot(t202, lv_L);
            v3_NdotL = t203;
            bool t204 = (v3_NdotL > 0.0);
            if (t204) {
                vec3 t205 = (-ch4_global_I);
                vec3 t206 = (lv_L + t205);
                vec3 t207 = ls_normalize(t206);
                v4_H = t207;
                vec3 t208 = cross(t202, v4_H);
                float t209 = ls_dot(t208, t208);
                v5_sin2_NH = t209;
                float t210 = ls_dot(t205, v4_H);
                float t211 = min(max(t210, 0.0), 1.0);
                v6_VdotH = t211;
                vec3 t212 = (lv_Cl * lv_light_specular);
                float t213 = (1.0 - v6_VdotH);
                float t214 = min(max(t213, 0.0), 1.0);
                float t215 = (t214 * t214);
                float t216 = (t215 * t215);
                float t217 = (t216 * t214);
                vec3 t218 = (vec3(0.9599999785423279, 0.9599999785423279, 0.9599999785423279) * t217);
                vec3 t219 = (vec3(0.04000000283122063, 0.04000000283122063, 0.04000000283122063) + t218);
                float t220 = (v0_alpha * v0_alpha);
                float t221 = (t220 * 0.31830987334251404);
                float t222 = ls_dot(t202, v4_H);
                float t223 = min(max(t222, 0.0), 1.0);
                float t224 = (t220 * t223);
                float t225 = (t224 * t223);
                float t226 = (t225 + v5_sin2_NH);
                float t227 = (t226 * t226);
                float t228 = max(t227, 1.0000000031710769e-30);
                float t229 = (t221 / t228);
                float t230 = (2.0 * v3_NdotL);
                float t231 = (1.0 - t220);
                float t232 = (t231 * v3_NdotL);
                float t233 = (t232 * v3_NdotL);
                float t234 = (t220 + t233);
                float t235 = sqrt(max(t234, 0.0));
                float t236 = (v3_NdotL + t235);
                float t237 = max(t236, 9.999999960041972e-13);
                float t238 = (t230 / t237);
                float t239 = ls_dot(t202, t205);
                float t240 = max(t239, 9.999999747378752e-05);
                float t241 = (2.0 * t240);
                float t242 = (t231 * t240);
                float t243 = (t242 * t240);
                float t244 = (t220 + t243);
                float t245 = sqrt(max(t244, 0.0));
                float t246 = (t240 + t245);
                float t247 = max(t246, 9.999999960041972e-13);
                float t248 = (t241 / t247);
                float t249 = (t238 * t248);
                float t250 = (t229 * t249);
                float t251 = (4.0 * t240);
                float t252 = (t250 / t251);
                vec3 t253 = (t219 * t252);
                vec3 t254 = (t253 + ch5_c2_div);
                vec3 t255 = (t212 * t254);
                vec3 t256 = (v2_specular + t255);
                v2_specular = t256;
                float t257 = (lv_light_diffuse * v3_NdotL);
                float t258 = (t257 * 0.31830987334251404);
                vec3 t259 = (lv_Cl * t258);
                vec3 t260 = (v1_diffuse_irradiance + t259);
                v1_diffuse_irradiance = t260;
            }
        }
    }
    vec3 t261 = (vec3(0.20000000298023224, 0.3499999940395355, 0.6000000238418579) * v1_diffuse_irradiance);
    vec3 t262 = (u_p_PreviewSurface_emissiveColor + t261);
    vec3 t263 = (t262 + v2_specular);
    o_Ci = t263;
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
    ch6_global_seed = int(ls_i0.x);
    ch7_global_P = ls_f0.xyz;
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
