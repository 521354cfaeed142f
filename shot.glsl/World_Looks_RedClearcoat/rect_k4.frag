#version 430 core
// Lightspeed dynamic shader: World_Looks_RedClearcoat_rect_k4
// surface /World/Looks/RedClearcoat; light of type rect, 4 samples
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
uniform float u_p_PreviewSurface_clearcoatRoughness;  // PreviewSurface__clearcoatRoughness
uniform vec3 u_p_PreviewSurface_emissiveColor;  // PreviewSurface__emissiveColor
uniform float u_light_width;  // width
uniform float u_light_height;  // height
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
uniform float u_fold3;  // host-evaluated pow(...) of surface parameters
uniform vec3 u_light_fold4;  // host-evaluated normalize(...) of light parameters
uniform vec3 u_light_fold5;  // host-evaluated select(...) of light parameters
uniform float u_light_fold6;  // host-evaluated length(...) of light parameters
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
    vec3 v1_to_light = vec3(0.0);
    vec3 v2_Ldir = vec3(0.0);
    vec3 v3_Cl = vec3(0.0);
    float t428 = (float(u_light_index) * 7919.0);
    float t429 = (t428 + 17.0);
    int t430 = int(t429);
    vec2 t431 = ls_sample_2d(ch5_global_seed, ls_k, LS_K, t430);
    v0_u = t431;
    float t432 = v0_u.x;
    float t433 = (t432 - 0.5);
    float t434 = (t433 * u_light_width);
    float t435 = v0_u.y;
    float t436 = (t435 - 0.5);
    float t437 = (t436 * u_light_height);
    vec3 t438 = vec3(t434, t437, 0.0);
    vec3 t439 = (u_light_light_to_world * vec4(t438, 1.0)).xyz;
    vec3 t440 = (t439 - ch6_global_P);
    v1_to_light = t440;
    float t441 = ls_dot(v1_to_light, v1_to_light);
    float t442 = max(t441, 9.999999682655225e-21);
    float t443 = sqrt(max(t442, 0.0));
    vec3 t444 = (v1_to_light / t443);
    v2_Ldir = t444;
    vec3 t445 = (-v2_Ldir);
    float t446 = ls_dot(u_light_fold4, t445);
    bool t447 = (t446 > 0.0);
    float t448 = (t446 * u_light_fold6);
    float t449 = ls_dot(v1_to_light, v1_to_light);
    float t450 = max(t449, 9.999999682655225e-21);
    float t451 = float(LS_K);
    float t452 = (t450 * t451);
    float t453 = (t448 / t452);
    vec3 t454 = (u_light_fold5 * t453);
    vec3 t455 = (t447 ? t454 : vec3(0.0, 0.0, 0.0));
    v3_Cl = t455;
    float t456 = v3_Cl.x;
    float t457 = abs(t456);
    float t458 = v3_Cl.y;
    float t459 = abs(t458);
    float t460 = v3_Cl.z;
    float t461 = abs(t460);
    float t462 = max(t459, t461);
    float t463 = max(t457, t462);
    bool t464 = (t463 > 0.0);
    bool t465 = (u_light_shadow_enable && t464);
    if (t465) {
        float t466 = v0_u.x;
        float t467 = (t466 - 0.5);
        float t468 = (t467 * u_light_width);
        float t469 = v0_u.y;
        float t470 = (t469 - 0.5);
        float t471 = (t470 * u_light_height);
        vec3 t472 = vec3(t468, t471, 0.0);
        vec3 t473 = (u_light_light_to_world * vec4(t472, 1.0)).xyz;
        float t474 = ls_shadow_hook(ch6_global_P, t473, u_light_index);
        vec3 t475 = (u_light_shadow_color * (1.0 - t474) + vec3(1.0, 1.0, 1.0) * t474);
        vec3 t476 = (v3_Cl * t475);
        v3_Cl = t476;
    }
    lo_L = v2_Ldir;
    lo_Cl = v3_Cl;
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
    float v4_coat_alpha = 0.0;
    vec3 v5_diffuse_irradiance = vec3(0.0);
    vec3 v6_specular = vec3(0.0);
    float v7_NdotL = 0.0;
    vec3 v8_H = vec3(0.0);
    float v9_sin2_NH = 0.0;
    float v10_VdotH = 0.0;
    v0_F0 = u_fold0;
    v1_F90 = u_fold1;
    v2_kd = u_p_PreviewSurface_diffuseColor;
    v3_alpha = u_fold2;
    v4_coat_alpha = u_fold3;
    v5_diffuse_irradiance = ch0_c0_diffuse_irradiance;
    v6_specular = ch1_c1_specular;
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
            v7_NdotL = t8;
            bool t9 = (v7_NdotL > 0.0);
            if (t9) {
                vec3 t10 = (-ch4_global_I);
                vec3 t11 = (lv_L + t10);
                vec3 t12 = ls_normalize(t11);
                v8_H = t12;
                vec3 t13 = cross(t7, v8_H);
                float t14 = ls_dot(t13, t13);
                v9_sin2_NH = t14;
                float t15 = ls_dot(t10, v8_H);
                float t16 = min(max(t15, 0.0), 1.0);
                v10_VdotH = t16;
                vec3 t17 = (lv_Cl * lv_light_specular);
                vec3 t18 = (v1_F90 - v0_F0);
                float t19 = (1.0 - v10_VdotH);
                float t20 = min(max(t19, 0.0), 1.0);
                float t21 = (t20 * t20);
                float t22 = (t21 * t21);
                float t23 = (t22 * t20);
                vec3 t24 = (t18 * t23);
                vec3 t25 = (v0_F0 + t24);
                float t26 = (v3_alpha * v3_alpha);
                float t27 = (t26 * 0.31830987334251404);
                float t28 = ls_dot(t7, v8_H);
                float t29 = min(max(t28, 0.0), 1.0);
                float t30 = (t26 * t29);
                float t31 = (t30 * t29);
                float t32 = (t31 + v9_sin2_NH);
                float t33 = (t32 * t32);
                float t34 = max(t33, 1.0000000031710769e-30);
                float t35 = (t27 / t34);
                float t36 = (2.0 * v7_NdotL);
                float t37 = (1.0 - t26);
                float t38 = (t37 * v7_NdotL);
                float t39 = (t38 * v7_NdotL);
                float t40 = (t26 + t39);
                float t41 = sqrt(max(t40, 0.0));
                float t42 = (v7_NdotL + t41);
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
                float t59 = (0.9599999785423279 * t23);
                float t60 = (0.04000000283122063 + t59);
                float t61 = (1.0 - t60);
                float t62 = (t58 * t61);
                vec3 t63 = (t25 * t62);
                float t64 = (v4_coat_alpha * v4_coat_alpha);
                float t65 = (t64 * 0.31830987334251404);
                float t66 = (t64 * t29);
                float t67 = (t66 * t29);
                float t68 = (t67 + v9_sin2_NH);
                float t69 = (t68 * t68);
                float t70 = max(t69, 1.0000000031710769e-30);
                float t71 = (t65 / t70);
                float t72 = (t60 * t71);
                float t73 = (1.0 - t64);
                float t74 = (t73 * v7_NdotL);
                float t75 = (t74 * v7_NdotL);
                float t76 = (t64 + t75);
                float t77 = sqrt(max(t76, 0.0));
                float t78 = (v7_NdotL + t77);
                float t79 = max(t78, 9.999999960041972e-13);
                float t80 = (t36 / t79);
                float t81 = (t72 * t80);
                float t82 = (t73 * t46);
                float t83 = (t82 * t46);
                float t84 = (t64 + t83);
                float t85 = sqrt(max(t84, 0.0));
                float t86 = (t46 + t85);
                float t87 = max(t86, 9.999999960041972e-13);
                float t88 = (t47 / t87);
                float t89 = (t81 * t88);
                float t90 = (t89 / t57);
                vec3 t91 = (t63 + t90);
                vec3 t92 = (t17 * t91);
                vec3 t93 = (v6_specular + t92);
                v6_specular = t93;
                float t94 = (lv_light_diffuse * v7_NdotL);
                float t95 = (1.0 - v10_VdotH);
                float t96 = min(max(t95, 0.0), 1.0);
                float t97 = (t96 * t96);
                float t98 = (t97 * t97);
                float t99 = (t98 * t96);
                float t100 = (0.9599999785423279 * t99);
                float t101 = (0.04000000283122063 + t100);
                float t102 = (1.0 - t101);
                float t103 = (t94 * t102);
                float t104 = (t103 * 0.31830987334251404);
                vec3 t105 = (lv_Cl * t104);
                vec3 t106 = (v5_diffuse_irradiance + t105);
                v5_diffuse_irradiance = t106;
            }
        }
        {
            ls_light(1, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t107 = ls_normalize(ch2_global_N);
            vec3 t108 = ls_normalize(ch3_global_Ng);
            float t109 = ls_dot(t107, t108);
            bool t110 = (t109 < 0.0);
            vec3 t111 = (-t107);
            vec3 t112 = (t110 ? t111 : t107);
            vec3 t113 = (ls_dot(t108, ch4_global_I) < 0.0 ? t112 : -t112);
            float t114 = ls_dot(t113, lv_L);
            v7_NdotL = t114;
            bool t115 = (v7_NdotL > 0.0);
            if (t115) {
                vec3 t116 = (-ch4_global_I);
                vec3 t117 = (lv_L + t116);
                vec3 t118 = ls_normalize(t117);
                v8_H = t118;
                vec3 t119 = cross(t113, v8_H);
                float t120 = ls_dot(t119, t119);
                v9_sin2_NH = t120;
                float t121 = ls_dot(t116, v8_H);
                float t122 = min(max(t121, 0.0), 1.0);
                v10_VdotH = t122;
                vec3 t123 = (lv_Cl * lv_light_specular);
                vec3 t124 = (v1_F90 - v0_F0);
                float t125 = (1.0 - v10_VdotH);
                float t126 = min(max(t125, 0.0), 1.0);
                float t127 = (t126 * t126);
                float t128 = (t127 * t127);
                float t129 = (t128 * t126);
                vec3 t130 = (t124 * t129);
                vec3 t131 = (v0_F0 + t130);
                float t132 = (v3_alpha * v3_alpha);
                float t133 = (t132 * 0.31830987334251404);
                float t134 = ls_dot(t113, v8_H);
                float t135 = min(max(t134, 0.0), 1.0);
                float t136 = (t132 * t135);
                float t137 = (t136 * t135);
                float t138 = (t137 + v9_sin2_NH);
                float t139 = (t138 * t138);
                float t140 = max(t139, 1.0000000031710769e-30);
                float t141 = (t133 / t140);
                float t142 = (2.0 * v7_NdotL);
                float t143 = (1.0 - t132);
                float t144 = (t143 * v7_NdotL);
                float t145 = (t144 * v7_NdotL);
                float t146 = (t132 + t145);
                float t147 = sqrt(max(t146, 0.0));
                float t148 = (v7_NdotL + t147);
                float t149 = max(t148, 9.999999960041972e-13);
                float t150 = (t142 / t149);
                float t151 = ls_dot(t113, t116);
                float t152 = max(t151, 9.999999747378752e-05);
                float t153 = (2.0 * t152);
                float t154 = (t143 * t152);
                float t155 = (t154 * t152);
                float t156 = (t132 + t155);
                float t157 = sqrt(max(t156, 0.0));
                float t158 = (t152 + t157);
                float t159 = max(t158, 9.999999960041972e-13);
                float t160 = (t153 / t159);
                float t161 = (t150 * t160);
                float t162 = (t141 * t161);
                float t163 = (4.0 * t152);
                float t164 = (t162 / t163);
                float t165 = (0.9599999785423279 * t129);
                float t166 = (0.04000000283122063 + t165);
                float t167 = (1.0 - t166);
                float t168 = (t164 * t167);
                vec3 t169 = (t131 * t168);
                float t170 = (v4_coat_alpha * v4_coat_alpha);
                float t171 = (t170 * 0.31830987334251404);
                float t172 = (t170 * t135);
                float t173 = (t172 * t135);
                float t174 = (t173 + v9_sin2_NH);
                float t175 = (t174 * t174);
                float t176 = max(t175, 1.0000000031710769e-30);
                float t177 = (t171 / t176);
                float t178 = (t166 * t177);
                float t179 = (1.0 - t170);
                float t180 = (t179 * v7_NdotL);
                float t181 = (t180 * v7_NdotL);
                float t182 = (t170 + t181);
                float t183 = sqrt(max(t182, 0.0));
                float t184 = (v7_NdotL + t183);
                float t185 = max(t184, 9.999999960041972e-13);
                float t186 = (t142 / t185);
                float t187 = (t178 * t186);
                float t188 = (t179 * t152);
                float t189 = (t188 * t152);
                float t190 = (t170 + t189);
                float t191 = sqrt(max(t190, 0.0));
                float t192 = (t152 + t191);
                float t193 = max(t192, 9.999999960041972e-13);
                float t194 = (t153 / t193);
                float t195 = (t187 * t194);
                float t196 = (t195 / t163);
                vec3 t197 = (t169 + t196);
                vec3 t198 = (t123 * t197);
                vec3 t199 = (v6_specular + t198);
                v6_specular = t199;
                float t200 = (lv_light_diffuse * v7_NdotL);
                float t201 = (1.0 - v10_VdotH);
                float t202 = min(max(t201, 0.0), 1.0);
                float t203 = (t202 * t202);
                float t204 = (t203 * t203);
                float t205 = (t204 * t202);
                float t206 = (0.9599999785423279 * t205);
                float t207 = (0.04000000283122063 + t206);
                float t208 = (1.0 - t207);
                float t209 = (t200 * t208);
                float t210 = (t209 * 0.31830987334251404);
                vec3 t211 = (lv_Cl * t210);
                vec3 t212 = (v5_diffuse_irradiance + t211);
                v5_diffuse_irradiance = t212;
            }
        }
        {
            ls_light(2, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t213 = ls_normalize(ch2_global_N);
            vec3 t214 = ls_normalize(ch3_global_Ng);
            float t215 = ls_dot(t213, t214);
            bool t216 = (t215 < 0.0);
            vec3 t217 = (-t213);
            vec3 t218 = (t216 ? t217 : t213);
            vec3 t219 = (ls_dot(t214, ch4_global_I) < 0.0 ? t218 : -t218);
            float t220 = ls_dot(t219, lv_L);
            v7_NdotL = t220;
            bool t221 = (v7_NdotL > 0.0);
            if (t221) {
                vec3 t222 = (-ch4_global_I);
                vec3 t223 = (lv_L + t222);
                vec3 t224 = ls_normalize(t223);
                v8_H = t224;
                vec3 t225 = cross(t219, v8_H);
                float t226 = ls_dot(t225, t225);
                v9_sin2_NH = t226;
                float t227 = ls_dot(t222, v8_H);
                float t228 = min(max(t227, 0.0), 1.0);
                v10_VdotH = t228;
                vec3 t229 = (lv_Cl * lv_light_specular);
                vec3 t230 = (v1_F90 - v0_F0);
                float t231 = (1.0 - v10_VdotH);
                float t232 = min(max(t231, 0.0), 1.0);
                float t233 = (t232 * t232);
                float t234 = (t233 * t233);
                float t235 = (t234 * t232);
                vec3 t236 = (t230 * t235);
                vec3 t237 = (v0_F0 + t236);
                float t238 = (v3_alpha * v3_alpha);
                float t239 = (t238 * 0.31830987334251404);
                float t240 = ls_dot(t219, v8_H);
                float t241 = min(max(t240, 0.0), 1.0);
                float t242 = (t238 * t241);
                float t243 = (t242 * t241);
                float t244 = (t243 + v9_sin2_NH);
                float t245 = (t244 * t244);
                float t246 = max(t245, 1.0000000031710769e-30);
                float t247 = (t239 / t246);
                float t248 = (2.0 * v7_NdotL);
                float t249 = (1.0 - t238);
                float t250 = (t249 * v7_NdotL);
                float t251 = (t250 * v7_NdotL);
                float t252 = (t238 + t251);
                float t253 = sqrt(max(t252, 0.0));
                float t254 = (v7_NdotL + t253);
                float t255 = max(t254, 9.999999960041972e-13);
                float t256 = (t248 / t255);
                float t257 = ls_dot(t219, t222);
                float t258 = max(t257, 9.999999747378752e-05);
                float t259 = (2.0 * t258);
                float t260 = (t249 * t258);
                float t261 = (t260 * t258);
                float t262 = (t238 + t261);
                float t263 = sqrt(max(t262, 0.0));
                float t264 = (t258 + t263);
                float t265 = max(t264, 9.999999960041972e-13);
                float t266 = (t259 / t265);
                float t267 = (t256 * t266);
                float t268 = (t247 * t267);
                float t269 = (4.0 * t258);
                float t270 = (t268 / t269);
                float t271 = (0.9599999785423279 * t235);
                float t272 = (0.04000000283122063 + t271);
                float t273 = (1.0 - t272);
                float t274 = (t270 * t273);
                vec3 t275 = (t237 * t274);
                float t276 = (v4_coat_alpha * v4_coat_alpha);
                float t277 = (t276 * 0.31830987334251404);
                float t278 = (t276 * t241);
                float t279 = (t278 * t241);
                float t280 = (t279 + v9_sin2_NH);
                float t281 = (t280 * t280);
                float t282 = max(t281, 1.0000000031710769e-30);
                float t283 = (t277 / t282);
                float t284 = (t272 * t283);
                float t285 = (1.0 - t276);
                float t286 = (t285 * v7_NdotL);
                float t287 = (t286 * v7_NdotL);
                float t288 = (t276 + t287);
                float t289 = sqrt(max(t288, 0.0));
                float t290 = (v7_NdotL + t289);
                float t291 = max(t290, 9.999999960041972e-13);
                float t292 = (t248 / t291);
                float t293 = (t284 * t292);
                float t294 = (t285 * t258);
                float t295 = (t294 * t258);
                float t296 = (t276 + t295);
                float t297 = sqrt(max(t296, 0.0));
                float t298 = (t258 + t297);
                float t299 = max(t298, 9.999999960041972e-13);
                float t300 = (t259 / t299);
                float t301 = (t293 * t300);
                float t302 = (t301 / t269);
                vec3 t303 = (t275 + t302);
                vec3 t304 = (t229 * t303);
                vec3 t305 = (v6_specular + t304);
                v6_specular = t305;
                float t306 = (lv_light_diffuse * v7_NdotL);
                float t307 = (1.0 - v10_VdotH);
                float t308 = min(max(t307, 0.0), 1.0);
                float t309 = (t308 * t308);
                float t310 = (t309 * t309);
                float t311 = (t310 * t308);
                float t312 = (0.9599999785423279 * t311);
                float t313 = (0.04000000283122063 + t312);
                float t314 = (1.0 - t313);
                float t315 = (t306 * t314);
                float t316 = (t315 * 0.31830987334251404);
                vec3 t317 = (lv_Cl * t316);
                vec3 t318 = (v5_diffuse_irradiance + t317);
                v5_diffuse_irradiance = t318;
            }
        }
        {
            ls_light(3, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            vec3 t319 = ls_normalize(ch2_global_N);
            vec3 t320 = ls_normalize(ch3_global_Ng);
            float t321 = ls_dot(t319, t320);
            bool t322 = (t321 < 0.0);
            vec3 t323 = (-t319);
            vec3 t324 = (t322 ? t323 : t319);
            vec3 t325 = (ls_dot(t320, ch4_global_I) < 0.0 ? t324 : -t324);
            float t326 = ls_dot(t325, lv_L);
            v7_NdotL = t326;
            bool t327 = (v7_NdotL > 0.0);
            if (t327) {
                vec3 t328 = (-ch4_global_I);
                vec3 t329 = (lv_L + t328);
                vec3 t330 = ls_normalize(t329);
                v8_H = t330;
                vec3 t331 = cross(t325, v8_H);
                float t332 = ls_dot(t331, t331);
                v9_sin2_NH = t332;
                float t333 = ls_dot(t328, v8_H);
                float t334 = min(max(t333, 0.0), 1.0);
                v10_VdotH = t334;
                vec3 t335 = (lv_Cl * lv_light_specular);
                vec3 t336 = (v1_F90 - v0_F0);
                float t337 = (1.0 - v10_VdotH);
                float t338 = min(max(t337, 0.0), 1.0);
                float t339 = (t338 * t338);
                float t340 = (t339 * t339);
                float t341 = (t340 * t338);
                vec3 t342 = (t336 * t341);
                vec3 t343 = (v0_F0 + t342);
                float t344 = (v3_alpha * v3_alpha);
                float t345 = (t344 * 0.31830987334251404);
                float t346 = ls_dot(t325, v8_H);
                float t347 = min(max(t346, 0.0), 1.0);
                float t348 = (t344 * t347);
                float t349 = (t348 * t347);
                float t350 = (t349 + v9_sin2_NH);
                float t351 = (t350 * t350);
                float t352 = max(t351, 1.0000000031710769e-30);
                float t353 = (t345 / t352);
                float t354 = (2.0 * v7_NdotL);
                float t355 = (1.0 - t344);
                float t356 = (t355 * v7_NdotL);
                float t357 = (t356 * v7_NdotL);
                float t358 = (t344 + t357);
                float t359 = sqrt(max(t358, 0.0));
                float t360 = (v7_NdotL + t359);
                float t361 = max(t360, 9.999999960041972e-13);
                float t362 = (t354 / t361);
                float t363 = ls_dot(t325, t328);
                float t364 = max(t363, 9.999999747378752e-05);
                float t365 = (2.0 * t364);
                float t366 = (t355 * t364);
                float t367 = (t366 * t364);
                float t368 = (t344 + t367);
                float t369 = sqrt(max(t368, 0.0));
                float t370 = (t364 + t369);
                float t371 = max(t370, 9.999999960041972e-13);
                float t372 = (t365 / t371);
                float t373 = (t362 * t372);
                float t374 = (t353 * t373);
                float t375 = (4.0 * t364);
                float t376 = (t374 / t375);
                float t377 = (0.9599999785423279 * t341);
                float t378 = (0.04000000283122063 + t377);
                float t379 = (1.0 - t378);
                float t380 = (t376 * t379);
                vec3 t381 = (t343 * t380);
                float t382 = (v4_coat_alpha * v4_coat_alpha);
                float t383 = (t382 * 0.31830987334251404);
                float t384 = (t382 * t347);
                float t385 = (t384 * t347);
                float t386 = (t385 + v9_sin2_NH);
                float t387 = (t386 * t386);
                float t388 = max(t387, 1.0000000031710769e-30);
                float t389 = (t383 / t388);
                float t390 = (t378 * t389);
                float t391 = (1.0 - t382);
                float t392 = (t391 * v7_NdotL);
                float t393 = (t392 * v7_NdotL);
                float t394 = (t382 + t393);
                float t395 = sqrt(max(t394, 0.0));
                float t396 = (v7_NdotL + t395);
                float t397 = max(t396, 9.999999960041972e-13);
                float t398 = (t354 / t397);
                float t399 = (t390 * t398);
                float t400 = (t391 * t364);
                float t401 = (t400 * t364);
                float t402 = (t382 + t401);
                float t403 = sqrt(max(t402, 0.0));
                float t404 = (t364 + t403);
                float t405 = max(t404, 9.999999960041972e-13);
                float t406 = (t365 / t405);
                float t407 = (t399 * t406);
                float t408 = (t407 / t375);
                vec3 t409 = (t381 + t408);
                vec3 t410 = (t335 * t409);
                vec3 t411 = (v6_specular + t410);
                v6_specular = t411;
                float t412 = (lv_light_diffuse * v7_NdotL);
                float t413 = (1.0 - v10_VdotH);
                float t414 = min(max(t413, 0.0), 1.0);
                float t415 = (t414 * t414);
                float t416 = (t415 * t415);
                float t417 = (t416 * t414);
                float t418 = (0.9599999785423279 * t417);
                float t419 = (0.04000000283122063 + t418);
                float t420 = (1.0 - t419);
                float t421 = (t412 * t420);
                float t422 = (t421 * 0.31830987334251404);
                vec3 t423 = (lv_Cl * t422);
                vec3 t424 = (v5_diffuse_irradiance + t423);
                v5_diffuse_irradiance = t424;
            }
        }
    }
    vec3 t425 = (v2_kd * v5_diffuse_irradiance);
    vec3 t426 = (u_p_PreviewSurface_emissiveColor + t425);
    vec3 t427 = (t426 + v6_specular);
    o_Ci = t427;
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
