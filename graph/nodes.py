"""The building blocks of the preview's computation graph (paper 6.3).

Lightspeed's runtime is a graph of GPU passes: nodes with typed ports whose
edges carry textures, buffers and uniforms.  Each node here is one kind of
pass; `preview_graph.PreviewGraph` instantiates them for a bake's graph
description and decides, by parameter hashes, which ones re-run.

* `ShadeNode` - one block's dynamic shader (the light-independent term, or
  one light variant): shades a refinement level's samples of the block into
  a radiance texture, adding to (or subtracting from) what is there;
* `SumNode` - adds radiance textures (the light cache's base and the lights
  being edited);
* `ResolveNode` - the IFB as a gather: per pixel, the weighted sum of its
  entries' radiance (or the scatter alternative, kept for the benchmark);
  it applies the camera exposure and writes the coverage as alpha.

Every node counts its executions (`runs`), which is how tests prove that an
edit re-ran only what it had to.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from lightspeed.specialize.glsl_codegen import VERTEX_SHADER, GlslShader
from lightspeed.specialize.gpu_evaluator import ChannelTextures, CompiledShader, GpuEvaluator

TEXTURE, BUFFER, UNIFORMS = "texture", "buffer", "uniforms"
# How a light shader reads its samples' visibility (``u_shadow_kind``, the
# shadow hooks of specialize/glsl_library.py): not at all, one texel per
# texel of the pass's target (a shadow map's, from the visibility pass), or
# one per channel texel (a dome's, ray-cast at bake time).
SHADOW_NONE, SHADOW_PER_TARGET_TEXEL, SHADOW_PER_CHANNEL_TEXEL = 0, 1, 2
RADIANCE_WIDTH = 1024  # texels per row of a level's radiance textures
DATA_WIDTH = 4096  # texels per row of the IFB's entry textures


@dataclass
class ShadowVisibility:
    """What a shade pass reads for a light's shadows: an R32F texture of
    per-sample visibility and its layout (`SHADOW_PER_TARGET_TEXEL` or
    `SHADOW_PER_CHANNEL_TEXEL`)."""

    texture: Any
    kind: int

    def release(self) -> None:
        self.texture.release()


@dataclass(frozen=True)
class Port:
    """A typed input or output of a node."""

    name: str
    kind: str  # TEXTURE, BUFFER or UNIFORMS


class GraphNode:
    """A pass of the graph: declared ports, a run counter."""

    inputs: tuple[Port, ...] = ()
    outputs: tuple[Port, ...] = ()

    def __init__(self, name: str):
        self.name = name
        self.runs = 0


# How a node makes a program: (name, vertex source, fragment source) ->
# program; the graph's `ProgramLog.compile`, which counts and times each.
CompileProgram = Callable[[str, str, str], Any]


def plain_compile(ctx: Any) -> CompileProgram:
    """How a node makes a program when no graph counts them: ``ctx.program``."""
    return lambda name, vertex, fragment: ctx.program(vertex_shader=vertex,
                                                      fragment_shader=fragment)


def pot_rows(texels: int, width: int) -> int:
    """Rows for ``texels`` at ``width`` per row, rounded up to a power of
    two: llvmpipe specializes (JIT-compiles anew) each shader for whether
    its textures' sizes are powers of two, so every texture a shader reads
    per level keeps one kind of size."""
    rows = max(1, -(-int(texels) // width))
    return 1 << (rows - 1).bit_length()


def data_texture(ctx: Any, values: np.ndarray, dtype: str, width: int = DATA_WIDTH) -> Any:
    """A 1-D array as a one-channel 2-D texture ``width`` texels wide (value
    i at texel (i % width, i // width)), a power of two rows high."""
    import moderngl

    values = np.asarray(values).reshape(-1)
    w = width
    h = pot_rows(len(values), w)
    padded = np.zeros(w * h, {"u4": np.uint32, "f4": np.float32}[dtype])
    padded[:len(values)] = values
    tex = ctx.texture((w, h), 1, padded.tobytes(), dtype=dtype)
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex


class ShadeNode(GraphNode):
    """One block's shader for one kind of light (or none): paper 3.2's
    dynamic program, run per shading sample over the deep framebuffer.

    It shades the samples a refinement level lists for the block (the
    shader's sample-list mode: fragment j shades block row list[j]) into the
    rows ``row0 ..`` of a radiance texture, with additive blending, so a
    light's contribution lands on top of what the target already holds;
    ``subtract`` takes a contribution away again (the light cache, 5.3)."""

    inputs = (Port("channels", TEXTURE), Port("sample_list", TEXTURE),
              Port("parameters", UNIFORMS), Port("light", UNIFORMS))
    outputs = (Port("radiance", TEXTURE),)

    def __init__(self, name: str, gpu: GpuEvaluator, compiled: CompiledShader,
                 shadow_stand_in: Any = None):
        super().__init__(name)
        self.gpu = gpu
        self.compiled = compiled
        # A 1x1 texture bound to the shadow sampler when a draw has no shadows.
        self.shadow_stand_in = shadow_stand_in

    def run(self, channels: ChannelTextures, sample_list: Any, row0: int, count: int,
            target: Any, *, params: dict | None = None, light_bindings: dict | None = None,
            light_link: np.ndarray | None = None, light_index: int = 0,
            subtract: bool = False, shadow: ShadowVisibility | None = None,
            uniform_key: Any = None) -> None:
        import moderngl

        if count == 0:
            return
        ctx = self.gpu.ctx
        program = self.compiled.program
        extra = self.gpu.bind(self.compiled, channels, params, light_bindings, light_link,
                              light_index=light_index, uniform_key=uniform_key)
        unit = self.gpu.next_texture_unit
        if "u_sample_list" in program:  # a shader reading no channel has none
            sample_list.use(unit)
            program["u_sample_list"].value = unit
        for name, value in (("u_row0", row0), ("u_channel_width", channels.width),
                            ("u_width", RADIANCE_WIDTH), ("u_count", count)):
            if name in program:
                program[name].value = int(value)
        if "u_output_scale" in program:
            program["u_output_scale"].value = -1.0 if subtract else 1.0
        if "u_shadow_kind" in program:  # a light shader with shadow hooks
            # The samples' visibility (`ShadowVisibility`), or a 1x1 stand-in
            # bound with kind 0: the sampler state llvmpipe compiles for is
            # the same with shadows on and off (every visibility texture is
            # R32F, nearest, power-of-two sized).
            program["u_shadow_kind"].value = SHADOW_NONE if shadow is None else shadow.kind
            if "u_shadow_map" in program:
                unit += 1
                (self.shadow_stand_in if shadow is None else shadow.texture).use(unit)
                program["u_shadow_map"].value = unit
        rows = -(-count // RADIANCE_WIDTH)
        target.use()
        target.viewport = (0, row0, RADIANCE_WIDTH, rows)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        ctx.blend_equation = moderngl.FUNC_ADD
        self.compiled.vao.render(moderngl.TRIANGLES, vertices=3)
        ctx.disable(moderngl.BLEND)
        for tex in extra:
            tex.release()
        self.runs += 1


_SUM_SHADER = """#version 430 core
uniform sampler2D u_radiance;
uniform float u_scale;
uniform bool u_absolute;
layout(location = 0) out vec4 ls_color;
void main() {
    vec4 v = texelFetch(u_radiance, ivec2(gl_FragCoord.xy), 0);
    ls_color = u_scale * (u_absolute ? abs(v) : v);
}
"""


class SumNode(GraphNode):
    """Adds one radiance texture onto another (same size): the light cache's
    base plus each light being edited.  Scaled and absolute, it also keeps
    the cache's rounding-error bound (``scale`` = k ulps of ``|source|``)."""

    inputs = (Port("radiance", TEXTURE),)
    outputs = (Port("sum", TEXTURE),)

    def __init__(self, name: str, ctx: Any, compile_program: CompileProgram | None = None):
        super().__init__(name)
        self.ctx = ctx
        self._compile = compile_program or plain_compile(ctx)
        self.program = self._compile(name, VERTEX_SHADER, _SUM_SHADER)
        self.vao = ctx.vertex_array(self.program, [])
        self.total_program = self._compile(f"{name}:total", VERTEX_SHADER, _total_shader())
        self.total_vao = ctx.vertex_array(self.total_program, [])

    def run(self, source: Any, target: Any, *, scale: float = 1.0, absolute: bool = False,
            viewport: tuple[int, int, int, int] | None = None) -> None:
        """target += scale * (|source| if absolute else source), over
        ``viewport`` (x, y, width, height; default all of it)."""
        import moderngl

        source.use(0)
        self.program["u_radiance"].value = 0
        self.program["u_scale"].value = float(scale)
        self.program["u_absolute"].value = bool(absolute)
        target.use()
        target.viewport = viewport or (0, 0) + tuple(target.size)
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = moderngl.ONE, moderngl.ONE
        self.ctx.blend_equation = moderngl.FUNC_ADD
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        self.ctx.disable(moderngl.BLEND)
        self.runs += 1

    def run_total(self, sources: list[Any], target: Any) -> None:
        """target = the sum of up to `MAX_SUM_SOURCES` textures, in one pass
        (the same additions, in the same order, as blending them one by
        one onto a cleared target)."""
        import moderngl

        if len(sources) > MAX_SUM_SOURCES:
            raise ValueError(f"{len(sources)} textures: a total pass sums at most "
                             f"{MAX_SUM_SOURCES}")
        program = self.total_program
        for unit, source in enumerate(sources):
            source.use(unit)
            program[f"u_radiance{unit}"].value = unit
        for unit in range(len(sources), MAX_SUM_SOURCES):
            sources[0].use(unit)  # every sampler bound, the unused ones unread
            program[f"u_radiance{unit}"].value = unit
        program["u_sources"].value = len(sources)
        target.use()
        target.viewport = (0, 0) + tuple(target.size)
        self.ctx.disable(moderngl.BLEND)  # written, not blended: no clear needed
        self.total_vao.render(moderngl.TRIANGLES, vertices=3)
        self.runs += 1

    def release(self) -> None:
        self.vao.release()
        self.program.release()
        self.total_vao.release()
        self.total_program.release()


# The light cache's base and its active lights (graph/preview_graph.py).
MAX_SUM_SOURCES = 5


def _total_shader() -> str:
    """Unrolled (llvmpipe runs rolled loops ~4x slower): each source is
    added in turn while ``u_sources`` says it is there."""
    lines = ["#version 430 core"]
    lines += [f"uniform sampler2D u_radiance{i};" for i in range(MAX_SUM_SOURCES)]
    lines += ["uniform int u_sources;", "layout(location = 0) out vec4 ls_color;",
              "void main() {", "    ivec2 at = ivec2(gl_FragCoord.xy);",
              "    vec4 sum = texelFetch(u_radiance0, at, 0);"]
    lines += [f"    if (u_sources > {i}) sum += texelFetch(u_radiance{i}, at, 0);"
              for i in range(1, MAX_SUM_SOURCES)]
    lines += ["    ls_color = sum;", "}", ""]
    return "\n".join(lines)


_GATHER_SHADER = """#version 430 core
// Resolve by gather: pixel p = y * u_image_width + x sums its CSR entries.
uniform usampler2D u_offsets;    // pixels + 1 entry offsets
uniform usampler2D u_positions;  // per entry: texel of its sample in u_radiance
uniform sampler2D u_weights;     // per entry: weight
uniform sampler2D u_radiance;    // the level's summed radiance, RADIANCE_WIDTH per row
uniform sampler2D u_alpha;       // the static coverage
uniform int u_image_width;
uniform float u_exposure;
layout(location = 0) out vec4 ls_color;
const int DATA_W = %(data)d;
const int RAD_W = %(radiance)d;
uint ls_u(usampler2D t, int i) { return texelFetch(t, ivec2(i %% DATA_W, i / DATA_W), 0).r; }
void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    int p = px.y * u_image_width + px.x;
    int begin = int(ls_u(u_offsets, p));
    int end = int(ls_u(u_offsets, p + 1));
    vec3 sum = vec3(0.0);
    float non_finite = 0.0;  // shading samples whose colour was not finite
    for (int e = begin; e < end; ++e) {
        int pos = int(ls_u(u_positions, e));
        float w = texelFetch(u_weights, ivec2(e %% DATA_W, e / DATA_W), 0).r;
        vec4 radiance = texelFetch(u_radiance, ivec2(pos %% RAD_W, pos / RAD_W), 0);
        sum += w * radiance.rgb;
        non_finite = max(non_finite, radiance.a);
    }
    // A pixel reached by one is NaN, for the session to report and zero.
    vec3 rgb = non_finite > 0.5 ? vec3(uintBitsToFloat(0x7fc00000u)) : sum * u_exposure;
    ls_color = vec4(rgb, texelFetch(u_alpha, px, 0).r);
}
""" % {"data": DATA_WIDTH, "radiance": RADIANCE_WIDTH}

_SCATTER_VERTEX = """#version 430 core
// Resolve by scatter: entry e is a point on its pixel carrying w * radiance.
uniform usampler2D u_pixels;     // per entry: its pixel
uniform usampler2D u_positions;
uniform sampler2D u_weights;
uniform sampler2D u_radiance;
uniform ivec2 u_image_size;
uniform float u_exposure;
out vec3 v_color;
const int DATA_W = %(data)d;
const int RAD_W = %(radiance)d;
void main() {
    int e = gl_VertexID;
    ivec2 at = ivec2(e %% DATA_W, e / DATA_W);
    int p = int(texelFetch(u_pixels, at, 0).r);
    int pos = int(texelFetch(u_positions, at, 0).r);
    float w = texelFetch(u_weights, at, 0).r;
    vec4 radiance = texelFetch(u_radiance, ivec2(pos %% RAD_W, pos / RAD_W), 0);
    v_color = radiance.a > 0.5 ? vec3(uintBitsToFloat(0x7fc00000u))  // as the gather does
                               : w * u_exposure * radiance.rgb;
    vec2 centre = (vec2(p %% u_image_size.x, p / u_image_size.x) + 0.5) / vec2(u_image_size);
    gl_Position = vec4(centre * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = 1.0;
}
""" % {"data": DATA_WIDTH, "radiance": RADIANCE_WIDTH}

_SCATTER_FRAGMENT = """#version 430 core
in vec3 v_color;
layout(location = 0) out vec4 ls_color;
void main() { ls_color = vec4(v_color, 0.0); }
"""


class ResolveNode(GraphNode):
    """The indirect framebuffer of one refinement level, resolved on the GPU
    (paper 4: the image is a fixed linear function of the shading samples'
    colours).  ``positions`` are the entries' samples as texels of the
    level's radiance texture.  Gather (one fragment per pixel looping over
    its entries) is the runtime's choice; scatter (one blended point per
    entry) is kept to measure against it, and gives the same image."""

    inputs = (Port("radiance", TEXTURE), Port("entries", BUFFER), Port("exposure", UNIFORMS))
    outputs = (Port("image", TEXTURE),)

    def __init__(self, name: str, ctx: Any, width: int, height: int, offsets: np.ndarray,
                 positions: np.ndarray, weights: np.ndarray, alpha: np.ndarray,
                 mode: str = "gather", programs: dict[str, Any] | None = None,
                 compile_program: CompileProgram | None = None):
        super().__init__(name)
        if mode not in ("gather", "scatter"):
            raise ValueError(f"resolve mode {mode!r}: expected 'gather' or 'scatter'")
        # ``programs`` shares one program per mode between the levels' nodes
        # (the same source: one compile, one generation of machine code);
        # whoever passes it releases them.
        self._owns_program = programs is None
        programs = {} if programs is None else programs
        compile_program = compile_program or plain_compile(ctx)
        self.ctx, self.width, self.height, self.mode = ctx, width, height, mode
        self.entry_count = int(offsets[-1])
        self.textures = {
            "u_positions": data_texture(ctx, positions, "u4"),
            "u_weights": data_texture(ctx, weights, "f4"),
        }
        if mode == "gather":
            self.textures["u_offsets"] = data_texture(ctx, offsets, "u4")
            alpha_tex = ctx.texture((width, height), 1, np.ascontiguousarray(
                alpha, np.float32).tobytes(), dtype="f4")
            self.textures["u_alpha"] = alpha_tex
            if mode not in programs:
                programs[mode] = compile_program("resolve:gather", VERTEX_SHADER, _GATHER_SHADER)
        else:
            pixel = np.repeat(np.arange(width * height, dtype=np.uint32), np.diff(offsets))
            self.textures["u_pixels"] = data_texture(ctx, pixel, "u4")
            if mode not in programs:
                programs[mode] = compile_program("resolve:scatter", _SCATTER_VERTEX,
                                                 _SCATTER_FRAGMENT)
            self.alpha = np.ascontiguousarray(alpha, np.float32)
        self.program = programs[mode]
        self.vao = ctx.vertex_array(self.program, [])
        self.image = ctx.texture((width, height), 4, dtype="f4")
        self.fbo = ctx.framebuffer(color_attachments=[self.image])

    def run(self, radiance: Any, exposure: float) -> None:
        import moderngl

        program = self.program
        unit = 0
        for name, tex in list(self.textures.items()) + [("u_radiance", radiance)]:
            if name in program:
                tex.use(unit)
                program[name].value = unit
                unit += 1
        if "u_exposure" in program:
            program["u_exposure"].value = float(exposure)
        self.fbo.use()
        self.fbo.viewport = (0, 0, self.width, self.height)
        if self.mode == "gather":
            program["u_image_width"].value = self.width
            self.vao.render(moderngl.TRIANGLES, vertices=3)
        else:
            program["u_image_size"].value = (self.width, self.height)
            self.fbo.clear(0.0, 0.0, 0.0, 0.0)
            self.ctx.enable(moderngl.BLEND)
            self.ctx.blend_func = moderngl.ONE, moderngl.ONE
            self.ctx.blend_equation = moderngl.FUNC_ADD
            if self.entry_count:
                self.vao.render(moderngl.POINTS, vertices=self.entry_count)
            self.ctx.disable(moderngl.BLEND)
        self.runs += 1

    def read(self) -> np.ndarray:
        """The resolved image, (height, width, 4) float32, row 0 on top."""
        raw = self.fbo.read(components=4, dtype="f4")
        image = np.frombuffer(raw, np.float32).reshape(self.height, self.width, 4).copy()
        if self.mode == "scatter":
            image[..., 3] = self.alpha
        return image

    def release(self) -> None:
        for tex in self.textures.values():
            tex.release()
        self.fbo.release()
        self.image.release()
        self.vao.release()
        if self._owns_program:
            self.program.release()


def compile_sample_list(gpu: GpuEvaluator, shader: GlslShader) -> CompiledShader:
    """``shader`` compiled for drawing refinement-level sample lists."""
    return gpu.compile(shader, sample_list=True)
