"""Shadow maps from the baked shadow geometry (paper 6.1).

The reference renderer ray-casts a shadow ray per light sample; the preview
cannot afford that per edit, so each light that casts shadows gets a map of
what its light sees, rendered from the bake's shadow geometry (world-space
triangles in render space, with the prim id of each):

* a local light (sphere, rect, disk, cylinder) - a *cube atlas*: six 90-degree
  faces around the light's centre side by side in one R32F texture (eight
  slots wide, a power of two), each texel the distance from the centre to
  the nearest caster;
* a distant light - an *orthographic* map along the light's direction,
  fitted to the shading samples the camera sees (what is not seen needs no
  shadow) and deep enough for every caster in front of them.

Opaque triangles cast depth; transparent ones (their opacity evaluated at
each centroid by the bake) go into two more maps of the same layout - the
nearest transparent caster, and the product of what each lets through - so
a point behind them is dimmed by that product (a pane's coloured shadow
would need a colour map; opacity is scalar in UsdPreviewSurface).  A
light's ``shadowLink`` removes the prims it excludes from its maps.

The lookup - percentage-closer filtering with a blocker search, so an area
light's penumbra widens with its size - is a pass of its own,
`ShadowVisibilityNode`: per refinement level and light it writes each
shading sample's visibility into a texture laid out like the level's
radiance textures, which the light shaders' shadow hooks read at the texel
they shade (`specialize/glsl_library.py`).  The lookup's GLSL is compiled
once per preview rather than into every material's shader for every light
variant - on llvmpipe its unrolled filter loops were most of the code
generated for a preview - and a light edit that keeps its shadow state (an
intensity, a colour) re-shades without looking anything up again.  A map is
re-rendered, and its visibility looked up again, only when its light's
shadow state changes (`ShadowSpec.key`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightspeed.specialize.glsl_codegen import VERTEX_SHADER
from lightspeed.specialize.glsl_library import shadow_visibility_source

from .nodes import BUFFER, SHADOW_PER_TARGET_TEXEL, TEXTURE, UNIFORMS, CompileProgram, \
    GraphNode, Port, ShadowVisibility, plain_compile
from .preview_inputs import ShadowCasters, ShadowSpec
from .program_warmer import ProgramSpec, SamplerFormat

CUBE_FACE_SIZE = 512
ORTHO_SIZE = 2048
# Cube faces: forward, right, up - the same table as the GLSL lookup.
FACES = np.array([
    [(1, 0, 0), (0, 0, -1), (0, 1, 0)], [(-1, 0, 0), (0, 0, 1), (0, 1, 0)],
    [(0, 1, 0), (1, 0, 0), (0, 0, -1)], [(0, -1, 0), (1, 0, 0), (0, 0, 1)],
    [(0, 0, 1), (1, 0, 0), (0, 1, 0)], [(0, 0, -1), (-1, 0, 0), (0, 1, 0)]], np.float32)

_VERTEX = """#version 430 core
in vec3 in_position;
in float in_opacity;       // transparent casters only (1 for opaque ones)
out float v_opacity;
uniform int u_kind;        // 1 cube face, 2 orthographic
uniform vec3 u_origin;     // cube: the light's centre
uniform vec3 u_f;
uniform vec3 u_r;
uniform vec3 u_u;
uniform vec4 u_box;        // ortho: x0, y0, 1 / width, 1 / height
uniform vec2 u_range;      // near, far (cube: distances; ortho: depths)
out vec3 v_offset;  // cube: from the light's centre (its length is not linear)
out float v_depth;  // ortho: depth along the light (linear)
void main() {
    float n = u_range.x, f = u_range.y;
    v_opacity = in_opacity;
    if (u_kind == 1) {
        vec3 d = in_position - u_origin;
        float w = dot(d, u_f);
        v_offset = d;
        v_depth = 0.0;
        gl_Position = vec4(dot(d, u_r), dot(d, u_u),
                           (f + n) / (f - n) * w - 2.0 * f * n / (f - n), w);
    } else {
        vec2 uv = (vec2(dot(in_position, u_r), dot(in_position, u_u)) - u_box.xy) * u_box.zw;
        float z = dot(in_position, u_f);
        v_offset = vec3(0.0);
        v_depth = z;
        gl_Position = vec4(uv * 2.0 - 1.0, (z - n) / (f - n) * 2.0 - 1.0, 1.0);
    }
}
"""
_FRAGMENT = """#version 430 core
in vec3 v_offset;
in float v_depth;
in float v_opacity;
uniform int u_kind;
uniform int u_output;      // 0 depth (distance), 1 what the caster lets through
layout(location = 0) out float ls_value;
void main() {
    ls_value = u_output == 1 ? 1.0 - v_opacity : (u_kind == 1 ? length(v_offset) : v_depth);
}
"""


@dataclass
class ShadowMap:
    """A rendered map - its textures by the sampler that reads each - and
    the uniforms its lookups read."""

    textures: dict[str, Any]
    key: str
    uniforms: dict[str, Any]

    def release(self) -> None:
        for texture in self.textures.values():
            texture.release()


class ShadowMapNode(GraphNode):
    """Renders a light's shadow map from the shadow geometry (one vertex
    buffer for all lights; an index buffer per shadow-link set)."""

    inputs = (Port("shadow_geometry", BUFFER), Port("light", UNIFORMS))
    outputs = (Port("shadow_map", TEXTURE),)

    def __init__(self, name: str, ctx: Any, casters: ShadowCasters, receivers: np.ndarray,
                 compile_program: CompileProgram | None = None):
        super().__init__(name)
        self.ctx = ctx
        self.casters = casters
        self.receivers = np.asarray(receivers, np.float64).reshape(-1, 3)
        self.cube_size, self.ortho_size = CUBE_FACE_SIZE, ORTHO_SIZE
        self.program = (compile_program or plain_compile(ctx))(name, _VERTEX, _FRAGMENT)
        # GL has no empty buffers: a stage without geometry keeps one point.
        positions = casters.positions if len(casters.positions) else np.zeros((1, 3))
        self.vbo = ctx.buffer(np.ascontiguousarray(positions, np.float32).tobytes())
        self.ones = ctx.buffer(np.ones(max(len(casters.positions), 1), np.float32).tobytes())
        self.opacity = (np.ones(len(casters.triangles), np.float32) if casters.opacity is None
                        else np.asarray(casters.opacity, np.float32))
        self._indices: dict[bytes, tuple[Any, Any, int]] = {}
        self._translucent: dict[bytes, tuple[Any, Any, int]] = {}
        extent = casters.positions.max(0) - casters.positions.min(0) if len(
            casters.positions) else np.ones(3)
        self.scene_size = float(np.linalg.norm(extent)) or 1.0

    def _vertex_array(self, mask: np.ndarray | None) -> tuple[Any, int]:
        """The opaque triangles of the prims ``mask`` lets cast: those of
        opaque prims, and those of transparent prims whose centroid opacity
        is 1 (else they would cast in neither pass)."""
        key = b"all" if mask is None else np.packbits(mask).tobytes()
        if key not in self._indices:
            keep = self.casters.opaque | (self.opacity >= 1.0)
            if mask is not None:
                ids = self.casters.prim_id
                inside = ids < len(mask)
                keep &= inside & mask[np.where(inside, ids, 0)]
            tris = np.ascontiguousarray(self.casters.triangles[keep], np.int32)
            ibo = self.ctx.buffer(tris.tobytes() if len(tris) else np.zeros(3, np.int32).tobytes())
            vao = self.ctx.vertex_array(self.program, [(self.vbo, "3f", "in_position"),
                                                       (self.ones, "1f", "in_opacity")],
                                        index_buffer=ibo, index_element_size=4)
            self._indices[key] = (vao, ibo, 3 * len(tris))
            # Transparent casters, one vertex per corner so each carries its
            # triangle's opacity.
            clear = ~self.casters.opaque & (self.opacity < 1.0)
            if mask is not None:
                ids = self.casters.prim_id
                inside = ids < len(mask)
                clear &= inside & mask[np.where(inside, ids, 0)]
            corners = self.casters.triangles[clear].reshape(-1)
            data = np.concatenate([self.casters.positions[corners].astype(np.float32),
                                   np.repeat(self.opacity[clear], 3)[:, None]], axis=1)
            buf = self.ctx.buffer(np.ascontiguousarray(data, np.float32).tobytes()
                                  if len(data) else np.zeros(4, np.float32).tobytes())
            tvao = self.ctx.vertex_array(self.program, [(buf, "3f 1f", "in_position",
                                                         "in_opacity")])
            self._translucent[key] = (tvao, buf, len(corners))
        vao, _, count = self._indices[key]
        return vao, count

    def _translucent_array(self, mask: np.ndarray | None) -> tuple[Any, int]:
        self._vertex_array(mask)
        key = b"all" if mask is None else np.packbits(mask).tobytes()
        vao, _, count = self._translucent[key]
        return vao, count

    def render(self, spec: ShadowSpec) -> ShadowMap:
        vao, count = self._vertex_array(spec.caster_mask)
        tvao, tcount = self._translucent_array(spec.caster_mask)
        size = self.cube_size if spec.kind == "cube" else self.ortho_size
        # Eight face slots (six used): power-of-two sides like every other
        # texture a shader reads, so llvmpipe keeps one compiled variant.
        shape = (8 * size, size) if spec.kind == "cube" else (size, size)
        program = self.program
        if spec.kind == "cube":
            near, far = self._cube_range(np.asarray(spec.center, np.float64))
            program["u_kind"].value = 1
            program["u_origin"].value = tuple(float(v) for v in spec.center)
            program["u_range"].value = (near, far)
            views = [((face * size, 0, size, size), f, r, u)
                     for face, (f, r, u) in enumerate(FACES)]
            uniforms = {"u_shadow_projection": 1, "u_shadow_center": tuple(map(float, spec.center)),
                        "u_shadow_size": size, "u_shadow_light_size": float(spec.size)}
        else:
            f, r, u = _frame(spec.direction)
            box, near, far, texel = self._ortho_fit(f, r, u, size)
            program["u_kind"].value = 2
            program["u_box"].value = box
            program["u_range"].value = (near, far)
            views = [((0, 0, size, size), f, r, u)]
            uniforms = {"u_shadow_projection": 2, "u_shadow_f": tuple(map(float, f)),
                        "u_shadow_r": tuple(map(float, r)), "u_shadow_u": tuple(map(float, u)),
                        "u_shadow_box": box, "u_shadow_size": size,
                        "u_shadow_light_size": float(spec.size), "u_shadow_texel": texel}
        textures = {"u_shadow_map": self._pass(shape, views, vao, count, "depth")}
        uniforms["u_shadow_has_trans"] = int(tcount > 0)
        if tcount:
            textures["u_shadow_trans_depth"] = self._pass(shape, views, tvao, tcount, "nearest")
            textures["u_shadow_trans"] = self._pass(shape, views, tvao, tcount, "through")
        self.runs += 1
        return ShadowMap(textures, spec.key, uniforms)

    def _cube_range(self, center: np.ndarray) -> tuple[float, float]:
        """Near and far clipping distances of a cube map around ``center``,
        both relative to the shot, never absolute: far just past the
        farthest caster vertex (a triangle lies within the sphere through
        its farthest corner), near a thousandth of the distance to the
        nearest receiver (a caster nearer the centre than that is inside
        any light but a near-point one).  A 1-unit set on a 1e5-unit
        terrain keeps its shadows: the range follows the light's own
        surroundings, not the extent of everything (it was a fraction of
        the whole shot's extent, which clipped every nearby caster)."""
        positions = self.casters.positions
        reach = float(np.sqrt(((positions - center) ** 2).sum(axis=1).max())) if len(
            positions) else self.scene_size
        far = max(reach, 1e-30) * (1.0 + 1e-3)
        nearest = float(np.sqrt(((self.receivers - center) ** 2).sum(axis=1).min())) if len(
            self.receivers) else 1e-4 * far
        return max(1e-3 * nearest, 1e-7 * far), far

    def _pass(self, shape: tuple[int, int], views: list, vao: Any, count: int,
              what: str) -> Any:
        """One R32F map: the distance (cube) or depth (ortho) of the nearest
        opaque caster - ``depth`` - or of the ``nearest`` transparent caster,
        both by min blending of the linear float32 value (a depth buffer
        would quantize the near-far range, which a shot's extent can make
        1e5 times what a light's surroundings need); or what all the
        transparent casters let ``through`` (multiplicative blending)."""
        import moderngl

        ctx, program = self.ctx, self.program
        texture = ctx.texture(shape, 1, dtype="f4")
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        fbo = ctx.framebuffer(color_attachments=[texture])
        fbo.use()
        fbo.clear(1.0 if what == "through" else 1e30, 0.0, 0.0, 0.0)
        ctx.disable(moderngl.CULL_FACE)  # a caster shadows from both sides
        ctx.enable(moderngl.BLEND)
        if what in ("depth", "nearest"):
            ctx.blend_equation = moderngl.MIN
            ctx.blend_func = moderngl.ONE, moderngl.ONE
        else:
            ctx.blend_equation = moderngl.FUNC_ADD
            ctx.blend_func = moderngl.ZERO, moderngl.SRC_COLOR
        program["u_output"].value = 1 if what == "through" else 0
        for viewport, f, r, u in views:
            fbo.viewport = viewport
            for name, v in (("u_f", f), ("u_r", r), ("u_u", u)):
                program[name].value = tuple(float(x) for x in v)
            if count:
                vao.render(moderngl.TRIANGLES, vertices=count)
        ctx.disable(moderngl.BLEND)
        ctx.blend_equation = moderngl.FUNC_ADD
        fbo.release()
        return texture

    def _ortho_fit(self, f, r, u, size) -> tuple[tuple, float, float, float]:
        """The map's window: the visible shading samples across the light,
        every caster in front of them along it."""
        pts = self.receivers
        x, y = pts @ r, pts @ u
        x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
        side = max(x1 - x0, y1 - y0, 1e-6) * 1.02
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        x0, y0 = cx - side / 2, cy - side / 2
        depths = np.concatenate([self.casters.positions @ f, pts @ f])
        near, far = float(depths.min()), float(depths.max())
        pad = 1e-3 * (far - near) + 1e-4
        return (float(x0), float(y0), 1.0 / side, 1.0 / side), near - pad, far + pad, side / size

    def release(self) -> None:
        for vao, buf, _ in list(self._indices.values()) + list(self._translucent.values()):
            vao.release()
            buf.release()
        self.vbo.release()
        self.ones.release()
        self.program.release()


class ShadowVisibilityNode(GraphNode):
    """The shadow lookup as a pass (paper 6.1): one light's visibility at
    every shading sample of a refinement level, from the light's shadow map.

    ``receivers`` is the level's RGBA32F texture of sample points laid out
    like its radiance textures (P, and w = 1 where a sample is); the output
    is an R32F texture of the same layout, which the light shaders read at
    the texel they shade.  The program - the translucent casters' variant
    when the shot has any - is compiled on the first run: the coarse level
    has no shadow maps by default, so its first image never waits for it."""

    inputs = (Port("shadow_map", TEXTURE), Port("receivers", TEXTURE), Port("light", UNIFORMS))
    outputs = (Port("visibility", TEXTURE),)

    def __init__(self, name: str, ctx: Any, translucent: bool, stand_in: Any,
                 compile_program: CompileProgram | None = None):
        super().__init__(name)
        self.ctx = ctx
        self.translucent = bool(translucent)
        self.stand_in = stand_in  # bound to translucency samplers a map lacks
        self._compile = compile_program or plain_compile(ctx)
        self.program: Any = None
        self.vao: Any = None

    def compile(self) -> None:
        """Compile the pass's program (once; `run` does when it must)."""
        if self.program is None:
            self.program = self._compile(self.name, VERTEX_SHADER,
                                         shadow_visibility_source(self.translucent))
            self.vao = self.ctx.vertex_array(self.program, [])

    def program_spec(self) -> ProgramSpec:
        """The pass's program and draw state for a second process to
        compile (`program_warmer`): every texture it reads is R32F but the
        receivers (RGBA32F), all power-of-two sized, drawn unblended into
        R32F."""
        samplers = {"u_receivers": SamplerFormat(4, "f4", True, True),
                    "u_shadow_map": SamplerFormat(1, "f4", True, True)}
        if self.translucent:
            samplers["u_shadow_trans_depth"] = SamplerFormat(1, "f4", True, True)
            samplers["u_shadow_trans"] = SamplerFormat(1, "f4", True, True)
        return ProgramSpec(self.name, VERTEX_SHADER, shadow_visibility_source(self.translucent),
                           samplers, {}, blend=False, target_components=1)

    def run(self, shadow_map: ShadowMap, receivers: Any) -> ShadowVisibility:
        import moderngl

        self.compile()
        ctx, program = self.ctx, self.program
        texture = ctx.texture(receivers.size, 1, dtype="f4")
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        fbo = ctx.framebuffer(color_attachments=[texture])
        fbo.use()
        fbo.viewport = (0, 0) + tuple(receivers.size)
        ctx.disable(moderngl.BLEND)
        samplers = ["u_receivers", "u_shadow_map"]
        if self.translucent:
            samplers += ["u_shadow_trans_depth", "u_shadow_trans"]
        for unit, name in enumerate(samplers):
            source = receivers if name == "u_receivers" else shadow_map.textures.get(
                name, self.stand_in)
            source.use(unit)
            if name in program:
                program[name].value = unit
        for name, value in shadow_map.uniforms.items():
            if name in program:
                program[name].value = value
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        fbo.release()
        self.runs += 1
        return ShadowVisibility(texture, SHADOW_PER_TARGET_TEXEL)

    def release(self) -> None:
        if self.program is not None:
            self.vao.release()
            self.program.release()
            self.program = self.vao = None


def _frame(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = np.asarray(direction, np.float64)
    f = f / np.linalg.norm(f)
    helper = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    r = np.cross(helper, f)
    r /= np.linalg.norm(r)
    return f, r, np.cross(f, r)
