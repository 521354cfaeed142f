#version 430 core
// Lightspeed dynamic shader: World_Looks_CeramicBumps_cylinder_k4
// surface /World/Looks/CeramicBumps; light of type cylinder, 4 samples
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
uniform sampler2D u_ch_f2;
uniform sampler2D u_ch_f3;
uniform sampler2D u_ch_f4;
uniform sampler2D u_ch_f5;
uniform sampler2D u_ch_f6;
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
vec3 ch2_c2_Nf;  // c2_Nf
vec3 ch3_global_I;  // global:I
float ch4_c5_NdotV;  // c5_NdotV
float ch5_c6_mul;  // c6_mul
float ch6_c4_mul;  // c4_mul
float ch7_c3_div;  // c3_div
int ch8_global_seed;  // global:seed
vec3 ch9_global_P;  // global:P
int ch10_global_prim_id;  // global:prim_id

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
    float t224 = (float(u_light_index) * 7919.0);
    float t225 = (t224 + 17.0);
    int t226 = int(t225);
    vec2 t227 = ls_sample_2d(ch8_global_seed, ls_k, LS_K, t226);
    v0_u = t227;
    vec3 t228 = (u_light_world_to_light * vec4(ch9_global_P, 1.0)).xyz;
    float t229 = t228.y;
    float t230 = (t229 * t229);
    float t231 = t228.z;
    float t232 = (t231 * t231);
    float t233 = (t230 + t232);
    float t234 = sqrt(max(t233, 0.0));
    float t235 = max(t234, u_light_radius);
    v1_axis_distance = t235;
    float t236 = t228.x;
    float t237 = (u_light_fold3 - t236);
    float t238 = ls_atan2(t237, v1_axis_distance);
    float t239 = (u_light_fold4 - t236);
    float t240 = ls_atan2(t239, v1_axis_distance);
    float t241 = (t238 - t240);
    bool t242 = (t241 < 9.999999717180685e-10);
    float t243 = v0_u.x;
    float t244 = (t243 - 0.5);
    float t245 = (t244 * u_light_length);
    float t246 = (t241 * t243);
    float t247 = (t240 + t246);
    float t248 = tan(t247);
    float t249 = (v1_axis_distance * t248);
    float t250 = (t236 + t249);
    float t251 = (t242 ? t245 : t250);
    v2_along = t251;
    float t252 = ls_atan2(t237, v1_axis_distance);
    float t253 = ls_atan2(t239, v1_axis_distance);
    float t254 = (t252 - t253);
    bool t255 = (t254 < 9.999999717180685e-10);
    float t256 = max(t254, 9.999999960041972e-13);
    float t257 = (v1_axis_distance * v1_axis_distance);
    float t258 = v0_u.x;
    float t259 = (t254 * t258);
    float t260 = (t253 + t259);
    float t261 = tan(t260);
    float t262 = (v1_axis_distance * t261);
    float t263 = (t236 + t262);
    float t264 = (t263 - t236);
    float t265 = (t264 * t264);
    float t266 = (t257 + t265);
    float t267 = (t256 * t266);
    float t268 = (v1_axis_distance / t267);
    float t269 = (t255 ? u_light_fold5 : t268);
    v3_along_density = t269;
    float t270 = v0_u.y;
    float t271 = (6.2831854820251465 * t270);
    float t272 = cos(t271);
    float t273 = (u_light_radius * t272);
    float t274 = sin(t271);
    float t275 = (u_light_radius * t274);
    vec3 t276 = vec3(v2_along, t273, t275);
    vec3 t277 = (u_light_light_to_world * vec4(t276, 1.0)).xyz;
    vec3 t278 = (t277 - ch9_global_P);
    v4_to_light = t278;
    float t279 = ls_dot(v4_to_light, v4_to_light);
    float t280 = max(t279, 9.999999682655225e-21);
    float t281 = sqrt(max(t280, 0.0));
    vec3 t282 = (v4_to_light / t281);
    v5_Ldir = t282;
    float t283 = v0_u.y;
    float t284 = (6.2831854820251465 * t283);
    float t285 = cos(t284);
    float t286 = sin(t284);
    vec3 t287 = vec3(0.0, t285, t286);
    vec3 t288 = (t287 * inverse(mat3(u_light_light_to_world)));
    vec3 t289 = ls_normalize(t288);
    vec3 t290 = (-v5_Ldir);
    float t291 = ls_dot(t289, t290);
    bool t292 = (t291 > 0.0);
    float t293 = (u_light_fold7 / v3_along_density);
    float t294 = (t291 * t293);
    float t295 = ls_dot(v4_to_light, v4_to_light);
    float t296 = max(t295, 9.999999682655225e-21);
    float t297 = float(LS_K);
    float t298 = (t296 * t297);
    float t299 = (t294 / t298);
    vec3 t300 = (u_light_fold6 * t299);
    vec3 t301 = (t292 ? t300 : vec3(0.0, 0.0, 0.0));
    v6_Cl = t301;
    float t302 = v6_Cl.x;
    float t303 = abs(t302);
    float t304 = v6_Cl.y;
    float t305 = abs(t304);
    float t306 = v6_Cl.z;
    float t307 = abs(t306);
    float t308 = max(t305, t307);
    float t309 = max(t303, t308);
    bool t310 = (t309 > 0.0);
    bool t311 = (u_light_shadow_enable && t310);
    if (t311) {
        float t312 = v0_u.y;
        float t313 = (6.2831854820251465 * t312);
        float t314 = cos(t313);
        float t315 = (u_light_radius * t314);
        float t316 = sin(t313);
        float t317 = (u_light_radius * t316);
        vec3 t318 = vec3(v2_along, t315, t317);
        vec3 t319 = (u_light_light_to_world * vec4(t318, 1.0)).xyz;
        float t320 = ls_shadow_hook(ch9_global_P, t319, u_light_index);
        vec3 t321 = (u_light_shadow_color * (1.0 - t320) + vec3(1.0, 1.0, 1.0) * t320);
        vec3 t322 = (v6_Cl * t321);
        v6_Cl = t322;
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
            float t1 = ls_dot(ch2_c2_Nf, lv_L);
            v6_NdotL = t1;
            bool t2 = (v6_NdotL > 0.0);
            if (t2) {
                vec3 t3 = (-ch3_global_I);
                vec3 t4 = (lv_L + t3);
                vec3 t5 = ls_normalize(t4);
                v7_H = t5;
                vec3 t6 = cross(ch2_c2_Nf, v7_H);
                float t7 = ls_dot(t6, t6);
                v8_sin2_NH = t7;
                float t8 = ls_dot(t3, v7_H);
                float t9 = min(max(t8, 0.0), 1.0);
                v9_VdotH = t9;
                vec3 t10 = (lv_Cl * lv_light_specular);
                vec3 t11 = (v1_F90 - v0_F0);
                float t12 = (1.0 - v9_VdotH);
                float t13 = min(max(t12, 0.0), 1.0);
                float t14 = (t13 * t13);
                float t15 = (t14 * t14);
                float t16 = (t15 * t13);
                vec3 t17 = (t11 * t16);
                vec3 t18 = (v0_F0 + t17);
                float t19 = (v3_alpha * v3_alpha);
                float t20 = (t19 * 0.31830987334251404);
                float t21 = ls_dot(ch2_c2_Nf, v7_H);
                float t22 = min(max(t21, 0.0), 1.0);
                float t23 = (t19 * t22);
                float t24 = (t23 * t22);
                float t25 = (t24 + v8_sin2_NH);
                float t26 = (t25 * t25);
                float t27 = max(t26, 1.0000000031710769e-30);
                float t28 = (t20 / t27);
                float t29 = (2.0 * v6_NdotL);
                float t30 = (1.0 - t19);
                float t31 = (t30 * v6_NdotL);
                float t32 = (t31 * v6_NdotL);
                float t33 = (t19 + t32);
                float t34 = sqrt(max(t33, 0.0));
                float t35 = (v6_NdotL + t34);
                float t36 = max(t35, 9.999999960041972e-13);
                float t37 = (t29 / t36);
                float t38 = (t30 * ch4_c5_NdotV);
                float t39 = (t38 * ch4_c5_NdotV);
                float t40 = (t19 + t39);
                float t41 = sqrt(max(t40, 0.0));
                float t42 = (ch4_c5_NdotV + t41);
                float t43 = max(t42, 9.999999960041972e-13);
                float t44 = (ch5_c6_mul / t43);
                float t45 = (t37 * t44);
                float t46 = (t28 * t45);
                float t47 = (t46 / ch6_c4_mul);
                vec3 t48 = (t18 * t47);
                vec3 t49 = (t48 + ch7_c3_div);
                vec3 t50 = (t10 * t49);
                vec3 t51 = (v5_specular + t50);
                v5_specular = t51;
                float t52 = (lv_light_diffuse * v6_NdotL);
                float t53 = (t52 * 0.31830987334251404);
                vec3 t54 = (lv_Cl * t53);
                vec3 t55 = (v4_diffuse_irradiance + t54);
                v4_diffuse_irradiance = t55;
            }
        }
        {
            ls_light(1, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            float t56 = ls_dot(ch2_c2_Nf, lv_L);
            v6_NdotL = t56;
            bool t57 = (v6_NdotL > 0.0);
            if (t57) {
                vec3 t58 = (-ch3_global_I);
                vec3 t59 = (lv_L + t58);
                vec3 t60 = ls_normalize(t59);
                v7_H = t60;
                vec3 t61 = cross(ch2_c2_Nf, v7_H);
                float t62 = ls_dot(t61, t61);
                v8_sin2_NH = t62;
                float t63 = ls_dot(t58, v7_H);
                float t64 = min(max(t63, 0.0), 1.0);
                v9_VdotH = t64;
                vec3 t65 = (lv_Cl * lv_light_specular);
                vec3 t66 = (v1_F90 - v0_F0);
                float t67 = (1.0 - v9_VdotH);
                float t68 = min(max(t67, 0.0), 1.0);
                float t69 = (t68 * t68);
                float t70 = (t69 * t69);
                float t71 = (t70 * t68);
                vec3 t72 = (t66 * t71);
                vec3 t73 = (v0_F0 + t72);
                float t74 = (v3_alpha * v3_alpha);
                float t75 = (t74 * 0.31830987334251404);
                float t76 = ls_dot(ch2_c2_Nf, v7_H);
                float t77 = min(max(t76, 0.0), 1.0);
                float t78 = (t74 * t77);
                float t79 = (t78 * t77);
                float t80 = (t79 + v8_sin2_NH);
                float t81 = (t80 * t80);
                float t82 = max(t81, 1.0000000031710769e-30);
                float t83 = (t75 / t82);
                float t84 = (2.0 * v6_NdotL);
                float t85 = (1.0 - t74);
                float t86 = (t85 * v6_NdotL);
                float t87 = (t86 * v6_NdotL);
                float t88 = (t74 + t87);
                float t89 = sqrt(max(t88, 0.0));
                float t90 = (v6_NdotL + t89);
                float t91 = max(t90, 9.999999960041972e-13);
                float t92 = (t84 / t91);
                float t93 = (t85 * ch4_c5_NdotV);
                float t94 = (t93 * ch4_c5_NdotV);
                float t95 = (t74 + t94);
                float t96 = sqrt(max(t95, 0.0));
                float t97 = (ch4_c5_NdotV + t96);
                float t98 = max(t97, 9.999999960041972e-13);
                float t99 = (ch5_c6_mul / t98);
                float t100 = (t92 * t99);
                float t101 = (t83 * t100);
                float t102 = (t101 / ch6_c4_mul);
                vec3 t103 = (t73 * t102);
                vec3 t104 = (t103 + ch7_c3_div);
                vec3 t105 = (t65 * t104);
                vec3 t106 = (v5_specular + t105);
                v5_specular = t106;
                float t107 = (lv_light_diffuse * v6_NdotL);
                float t108 = (t107 * 0.31830987334251404);
                vec3 t109 = (lv_Cl * t108);
                vec3 t110 = (v4_diffuse_irradiance + t109);
                v4_diffuse_irradiance = t110;
            }
        }
        {
            ls_light(2, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            float t111 = ls_dot(ch2_c2_Nf, lv_L);
            v6_NdotL = t111;
            bool t112 = (v6_NdotL > 0.0);
            if (t112) {
                vec3 t113 = (-ch3_global_I);
                vec3 t114 = (lv_L + t113);
                vec3 t115 = ls_normalize(t114);
                v7_H = t115;
                vec3 t116 = cross(ch2_c2_Nf, v7_H);
                float t117 = ls_dot(t116, t116);
                v8_sin2_NH = t117;
                float t118 = ls_dot(t113, v7_H);
                float t119 = min(max(t118, 0.0), 1.0);
                v9_VdotH = t119;
                vec3 t120 = (lv_Cl * lv_light_specular);
                vec3 t121 = (v1_F90 - v0_F0);
                float t122 = (1.0 - v9_VdotH);
                float t123 = min(max(t122, 0.0), 1.0);
                float t124 = (t123 * t123);
                float t125 = (t124 * t124);
                float t126 = (t125 * t123);
                vec3 t127 = (t121 * t126);
                vec3 t128 = (v0_F0 + t127);
                float t129 = (v3_alpha * v3_alpha);
                float t130 = (t129 * 0.31830987334251404);
                float t131 = ls_dot(ch2_c2_Nf, v7_H);
                float t132 = min(max(t131, 0.0), 1.0);
                float t133 = (t129 * t132);
                float t134 = (t133 * t132);
                float t135 = (t134 + v8_sin2_NH);
                float t136 = (t135 * t135);
                float t137 = max(t136, 1.0000000031710769e-30);
                float t138 = (t130 / t137);
                float t139 = (2.0 * v6_NdotL);
                float t140 = (1.0 - t129);
                float t141 = (t140 * v6_NdotL);
                float t142 = (t141 * v6_NdotL);
                float t143 = (t129 + t142);
                float t144 = sqrt(max(t143, 0.0));
                float t145 = (v6_NdotL + t144);
                float t146 = max(t145, 9.999999960041972e-13);
                float t147 = (t139 / t146);
                float t148 = (t140 * ch4_c5_NdotV);
                float t149 = (t148 * ch4_c5_NdotV);
                float t150 = (t129 + t149);
                float t151 = sqrt(max(t150, 0.0));
                float t152 = (ch4_c5_NdotV + t151);
                float t153 = max(t152, 9.999999960041972e-13);
                float t154 = (ch5_c6_mul / t153);
                float t155 = (t147 * t154);
                float t156 = (t138 * t155);
                float t157 = (t156 / ch6_c4_mul);
                vec3 t158 = (t128 * t157);
                vec3 t159 = (t158 + ch7_c3_div);
                vec3 t160 = (t120 * t159);
                vec3 t161 = (v5_specular + t160);
                v5_specular = t161;
                float t162 = (lv_light_diffuse * v6_NdotL);
                float t163 = (t162 * 0.31830987334251404);
                vec3 t164 = (lv_Cl * t163);
                vec3 t165 = (v4_diffuse_irradiance + t164);
                v4_diffuse_irradiance = t165;
            }
        }
        {
            ls_light(3, lv_L, lv_Cl, lv_light_diffuse, lv_light_specular);
            float t166 = ls_dot(ch2_c2_Nf, lv_L);
            v6_NdotL = t166;
            bool t167 = (v6_NdotL > 0.0);
            if (t167) {
                vec3 t168 = (-ch3_global_I);
                vec3 t169 = (lv_L + t168);
                vec3 t170 = ls_normalize(t169);
                v7_H = t170;
                vec3 t171 = cross(ch2_c2_Nf, v7_H);
                float t172 = ls_dot(t171, t171);
                v8_sin2_NH = t172;
                float t173 = ls_dot(t168, v7_H);
                float t174 = min(max(t173, 0.0), 1.0);
                v9_VdotH = t174;
                vec3 t175 = (lv_Cl * lv_light_specular);
                vec3 t176 = (v1_F90 - v0_F0);
                float t177 = (1.0 - v9_VdotH);
                float t178 = min(max(t177, 0.0), 1.0);
                float t179 = (t178 * t178);
                float t180 = (t179 * t179);
                float t181 = (t180 * t178);
                vec3 t182 = (t176 * t181);
                vec3 t183 = (v0_F0 + t182);
                float t184 = (v3_alpha * v3_alpha);
                float t185 = (t184 * 0.31830987334251404);
                float t186 = ls_dot(ch2_c2_Nf, v7_H);
                float t187 = min(max(t186, 0.0), 1.0);
                float t188 = (t184 * t187);
                float t189 = (t188 * t187);
                float t190 = (t189 + v8_sin2_NH);
                float t191 = (t190 * t190);
                float t192 = max(t191, 1.0000000031710769e-30);
                float t193 = (t185 / t192);
                float t194 = (2.0 * v6_NdotL);
                float t195 = (1.0 - t184);
                float t196 = (t195 * v6_NdotL);
                float t197 = (t196 * v6_NdotL);
                float t198 = (t184 + t197);
                float t199 = sqrt(max(t198, 0.0));
                float t200 = (v6_NdotL + t199);
                float t201 = max(t200, 9.999999960041972e-13);
                float t202 = (t194 / t201);
                float t203 = (t195 * ch4_c5_NdotV);
                float t204 = (t203 * ch4_c5_NdotV);
                float t205 = (t184 + t204);
                float t206 = sqrt(max(t205, 0.0));
                float t207 = (ch4_c5_NdotV + t206);
                float t208 = max(t207, 9.999999960041972e-13);
                float t209 = (ch5_c6_mul / t208);
                float t210 = (t202 * t209);
                float t211 = (t193 * t210);
                float t212 = (t211 / ch6_c4_mul);
                vec3 t213 = (t183 * t212);
                vec3 t214 = (t213 + ch7_c3_div);
                vec3 t215 = (t175 * t214);
                vec3 t216 = (v5_specular + t215);
                v5_specular = t216;
                float t217 = (lv_light_diffuse * v6_NdotL);
                float t218 = (t217 * 0.31830987334251404);
                vec3 t219 = (lv_Cl * t218);
                vec3 t220 = (v4_diffuse_irradiance + t219);
                v4_diffuse_irradiance = t220;
            }
        }
    }
    vec3 t221 = (v2_kd * v4_diffuse_irradiance);
    vec3 t222 = (u_p_PreviewSurface_emissiveColor + t221);
    vec3 t223 = (t222 + v5_specular);
    o_Ci = t223;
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
    vec4 ls_f2 = texelFetch(u_ch_f2, ls_texel, 0);
    vec4 ls_f3 = texelFetch(u_ch_f3, ls_texel, 0);
    vec4 ls_f4 = texelFetch(u_ch_f4, ls_texel, 0);
    vec4 ls_f5 = texelFetch(u_ch_f5, ls_texel, 0);
    vec4 ls_f6 = texelFetch(u_ch_f6, ls_texel, 0);
    uvec4 ls_i0 = texelFetch(u_ch_i0, ls_texel, 0);
    ch0_c0_diffuse_irradiance = ls_f3.xyz;
    ch1_c1_specular = vec3(ls_f3.w, ls_f4.xy);
    ch2_c2_Nf = vec3(ls_f4.zw, ls_f5.x);
    ch3_global_I = ls_f2.yzw;
    ch4_c5_NdotV = ls_f5.w;
    ch5_c6_mul = ls_f6.x;
    ch6_c4_mul = ls_f5.z;
    ch7_c3_div = ls_f5.y;
    ch8_global_seed = int(ls_i0.x);
    ch9_global_P = ls_f0.xyz;
    ch10_global_prim_id = int(ls_i0.y);
    int ls_pid = ch10_global_prim_id;
    bool ls_linked = !u_use_light_link || texelFetch(u_light_link, ivec2(ls_pid % u_light_link_width, ls_pid / u_light_link_width), 0).r != 0u;
    vec3 o_Ci = ls_linked ? ls_surface(true) - ls_surface(false) : vec3(0.0);
#ifdef LS_SAMPLE_LIST
    ls_color = vec4(ls_finite(o_Ci) * u_output_scale, 1.0);
#else
    ls_color = vec4(ls_finite(o_Ci), 1.0);
#endif
}
