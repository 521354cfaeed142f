#version 430 core
// Lightspeed dynamic shader: World_Looks_WarmEmitter_ambient
// surface /World/Looks/WarmEmitter; light none (light-independent term)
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
uniform vec3 u_p_PreviewSurface_diffuseColor;  // PreviewSurface__diffuseColor
uniform float u_p_PreviewSurface_roughness;  // PreviewSurface__roughness
uniform vec3 u_p_PreviewSurface_emissiveColor;  // PreviewSurface__emissiveColor
uniform vec3 u_fold0;  // host-evaluated mix(...) of surface parameters
uniform vec3 u_fold1;  // host-evaluated mix(...) of surface parameters
uniform float u_fold2;  // host-evaluated pow(...) of surface parameters
uniform sampler2D u_ch_f3;
uniform sampler2D u_ch_f4;

// builtins "finite_or_zero"; also what the interpreter writes for a
// non-finite output component.
float ls_finite(float x) { return isnan(x) || isinf(x) ? 0.0 : x; }
vec2 ls_finite(vec2 a0) { return vec2(ls_finite(a0.x), ls_finite(a0.y)); }
vec3 ls_finite(vec3 a0) { return vec3(ls_finite(a0.x), ls_finite(a0.y), ls_finite(a0.z)); }
vec4 ls_finite(vec4 a0) { return vec4(ls_finite(a0.x), ls_finite(a0.y), ls_finite(a0.z), ls_finite(a0.w)); }

// Deep-framebuffer channels, read once per sample.
vec3 ch0_c0_diffuse_irradiance;  // c0_diffuse_irradiance
vec3 ch1_c1_specular;  // c1_specular

// The surface; with ls_lit false its light loop is skipped (the unlit term).
vec3 ls_surface(bool ls_lit) {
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
    // light loop: no light bound (the light-independent term)
    vec3 t1 = (v2_kd * v4_diffuse_irradiance);
    vec3 t2 = (u_p_PreviewSurface_emissiveColor + t1);
    vec3 t3 = (t2 + v5_specular);
    o_Ci = t3;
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
    vec4 ls_f3 = texelFetch(u_ch_f3, ls_texel, 0);
    vec4 ls_f4 = texelFetch(u_ch_f4, ls_texel, 0);
    ch0_c0_diffuse_irradiance = ls_f3.xyz;
    ch1_c1_specular = vec3(ls_f3.w, ls_f4.xy);
    vec3 o_Ci = ls_surface(false);
#ifdef LS_SAMPLE_LIST
    ls_color = vec4(ls_finite(o_Ci) * u_output_scale, 1.0);
#else
    ls_color = vec4(ls_finite(o_Ci), 1.0);
#endif
}
