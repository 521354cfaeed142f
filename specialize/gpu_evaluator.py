"""Run generated dynamic shaders on the GPU with moderngl (docs/architecture.md 3.3, 3.6).

The deep framebuffer lives on the GPU as textures (paper chapter 3: "real-time
GPU shaders that access the deep framebuffer as textures"): shading sample i
is texel (i % W, i // W) of every channel texture, W <= 4096, so one
full-screen triangle over a W x H RGBA32F target runs the dynamic program once
per sample and the target holds one colour per sample.  The float slot pool
becomes RGBA32F textures (slots 4t..4t+3 in texture t), the integer pool
RGBA32UI textures, the light links one R8UI texel per prim id.

`GpuEvaluator` owns (or borrows) a moderngl context, compiles `GlslShader`s
into `CompiledShader`s - uploading the resource tables they carry (IES
candela, environment CDFs, light textures) once - and shades: uniforms from
the parameter values, textures bound to units, one draw, one read-back.
Compile+link and draw times are measured with ``ctx.finish()`` around them.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any, Hashable, Mapping

import numpy as np

from .glsl_codegen import GlslShader, SamplerSpec, evaluate_folded, with_sample_list
from .glsl_library import wrap_int32

__all__ = ["ChannelTextures", "CompiledShader", "GlslCompileError", "GpuEvaluator",
           "MAX_TEXTURE_WIDTH"]

MAX_TEXTURE_WIDTH = 4096
# Lowered uniform sets a shader keeps (a session's lights x its material's
# parameter states, with room to spare).
UNIFORM_MEMO_SIZE = 4096


class GlslCompileError(RuntimeError):
    """The driver rejected a generated shader; the message quotes the
    offending source lines next to the driver's log."""


def _annotate_compile_error(log: str, source: str, name: str) -> str:
    lines = source.splitlines()
    quoted = []
    for match in re.finditer(r"\b\d+:(\d+)\(\d+\)", log):
        n = int(match.group(1))
        if 1 <= n <= len(lines):
            quoted.append(f"  line {n}: {lines[n - 1].strip()}")
    detail = "\n".join(dict.fromkeys(quoted))
    return f"GLSL compile of {name!r} failed:\n{log.strip()}" + (f"\n{detail}" if detail else "")


@dataclass
class CompiledShader:
    """A linked program for one `GlslShader`, its empty vertex array (the
    triangle comes from gl_VertexID) and its uploaded resource textures."""

    shader: GlslShader
    program: Any
    vao: Any
    compile_seconds: float  # GLSL compile + link + the driver's first-draw JIT
    link_seconds: float = 0.0  # GLSL compile + link alone
    resource_textures: dict[str, Any] = field(default_factory=dict)
    # Its uniform writes by the key of the inputs they were lowered from
    # (`GpuEvaluator.bind`'s ``uniform_key``): a light's state is lowered to
    # uniforms once, not on every pass that draws it.
    uniform_writes: dict[Hashable, list[tuple[str, bool, Any]]] = field(default_factory=dict)

    def release(self) -> None:
        for tex in self.resource_textures.values():
            tex.release()
        self.resource_textures.clear()
        self.vao.release()
        self.program.release()


@dataclass
class ChannelTextures:
    """The deep framebuffer (one material's packed channel pools) as GPU
    textures: ``count`` samples laid out ``width`` per row, ``height`` rows."""

    count: int
    width: int
    height: int
    float_textures: list[Any]
    int_textures: list[Any]
    upload_seconds: float = 0.0

    def release(self) -> None:
        for tex in self.float_textures + self.int_textures:
            tex.release()
        self.float_textures.clear()
        self.int_textures.clear()


def _grid(count: int, max_width: int) -> tuple[int, int]:
    width = max(1, min(int(count), max_width))
    return width, max(1, -(-int(count) // width))


def _uniform_value(name: str, t, value: Any) -> Any:
    """A parameter value as moderngl wants it for a uniform of IR type ``t``."""
    if t.kind == "bool":
        return bool(np.asarray(value).reshape(-1)[0])
    if t.kind == "int":
        return wrap_int32(int(np.asarray(value).reshape(-1)[0]))
    flat = np.asarray(value, np.float32).reshape(-1)
    if flat.size == 1 and t.width > 1:
        flat = np.repeat(flat, t.width)
    if flat.size != t.width:
        raise ValueError(f"uniform {name}: {value!r} is not a {t}")
    return float(flat[0]) if t.width == 1 else flat


class GpuEvaluator:
    """Compiles and runs dynamic shaders on one moderngl context.

    By default it creates a standalone EGL context (GL 4.3+ core), and
    releases it in `release`; pass ``ctx`` to share an existing one.  Render
    targets and pool textures are cached by size and reused between calls.
    ``last_timings`` holds the upload, draw and read-back seconds of the most
    recent `shade`.
    """

    def __init__(self, ctx: Any = None, *, max_width: int = MAX_TEXTURE_WIDTH):
        import moderngl

        self._moderngl = moderngl
        self._owns_ctx = ctx is None
        self.ctx = ctx if ctx is not None else moderngl.create_context(
            standalone=True, backend="egl", require=430)
        self.max_width = int(max_width)
        self._targets: dict[tuple[int, int], tuple[Any, Any]] = {}
        self._link_textures: dict[tuple[int, int], Any] = {}
        # What each link texture holds: lights linked alike share an upload.
        self._link_contents: dict[tuple[int, int], bytes] = {}
        self.last_timings: dict[str, float] = {}
        self.next_texture_unit = 0

    # ------------------------------------------------------------ lifetime
    def release(self) -> None:
        for tex, fbo in self._targets.values():
            fbo.release()
            tex.release()
        self._targets.clear()
        for tex in self._link_textures.values():
            tex.release()
        self._link_textures.clear()
        if self._owns_ctx and self.ctx is not None:
            self.ctx.release()
        self.ctx = None

    def __enter__(self) -> "GpuEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    # ------------------------------------------------------------- compile
    def compile(self, shader: GlslShader, *, sample_list: bool = False) -> CompiledShader:
        """Compile and link ``shader``; raises `GlslCompileError` quoting the
        failing source lines.  Records compile+link seconds (after finish).
        ``sample_list`` compiles the sample-list mode (`with_sample_list`),
        which the caller draws with its own list and target."""
        self.ctx.finish()
        start = time.perf_counter()
        source = with_sample_list(shader.source) if sample_list else shader.source
        try:
            program = self.ctx.program(vertex_shader=shader.vertex_source,
                                       fragment_shader=source)
        except self._moderngl.Error as exc:
            raise GlslCompileError(_annotate_compile_error(str(exc), shader.source,
                                                           shader.name)) from None
        vao = self.ctx.vertex_array(program, [])
        self.ctx.finish()
        linked = time.perf_counter()
        compiled = CompiledShader(shader, program, vao, 0.0, linked - start)
        for name, data in shader.resources.items():
            compiled.resource_textures[name] = self._float_texture(data)
        # Drivers (llvmpipe among them) generate machine code at the first draw
        # with the real texture formats: draw one sample now so that compile
        # time is counted here and `shade` times only shading.
        warm_start = time.perf_counter()
        if not sample_list:
            self._warm_up(compiled)
        compiled.compile_seconds = (linked - start) + (time.perf_counter() - warm_start)
        return compiled

    def _warm_up(self, compiled: CompiledShader) -> None:
        shader = compiled.shader
        floats = max((s.index + 1 for s in shader.samplers.values()
                      if s.kind == "channel_float"), default=0)
        ints = max((s.index + 1 for s in shader.samplers.values()
                    if s.kind == "channel_int"), default=0)
        channels = self.upload(np.zeros((1, 4 * floats), np.float32),
                               np.zeros((1, 4 * ints), np.uint32), 1)
        try:
            link = np.zeros(1, bool) if "u_light_link" in shader.samplers else None
            self.shade_textures(compiled, channels, light_link=link)
        finally:
            channels.release()

    # -------------------------------------------------------------- upload
    def _float_texture(self, data: np.ndarray) -> Any:
        data = np.ascontiguousarray(data, np.float32)
        if data.ndim == 2:
            data = data[:, :, None]
        h, w, c = data.shape
        tex = self.ctx.texture((w, h), c, data.tobytes(), dtype="f4")
        tex.filter = (self._moderngl.NEAREST, self._moderngl.NEAREST)
        return tex

    def upload(self, floats: np.ndarray, ints: np.ndarray, count: int) -> ChannelTextures:
        """The packed pools (`ChannelLayout.pack`) as RGBA textures."""
        start = time.perf_counter()
        count = int(count)
        width, height = _grid(count, self.max_width)
        limit = int(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
        if height > limit:
            raise ValueError(f"{count} shading samples need {height} texture rows of {width}; "
                             f"the GPU allows {limit}: shade the deep framebuffer in tiles")
        textures: dict[str, list[Any]] = {"f4": [], "u4": []}
        for pool, dtype in ((floats, "f4"), (ints, "u4")):
            pool = np.asarray(pool, np.float32 if dtype == "f4" else np.uint32)
            pool = pool.reshape(count, -1) if pool.size else np.zeros((count, 0), pool.dtype)
            for t in range(-(-pool.shape[1] // 4)):
                block = np.zeros((width * height, 4), pool.dtype)
                chunk = pool[:, 4 * t:4 * t + 4]
                block[:count, :chunk.shape[1]] = chunk
                tex = self.ctx.texture((width, height), 4, block.tobytes(), dtype=dtype)
                tex.filter = (self._moderngl.NEAREST, self._moderngl.NEAREST)
                textures[dtype].append(tex)
        return ChannelTextures(count, width, height, textures["f4"], textures["u4"],
                               time.perf_counter() - start)

    def _light_link_texture(self, link: np.ndarray) -> tuple[Any, int]:
        """The light-link table as an R8UI texture, power-of-two sized
        whatever the prim count: llvmpipe generates a shader's machine code
        anew for a texture of the other kind, so lights with and without a
        link (a 1x1 table) share one."""
        link = np.asarray(link).reshape(-1).astype(bool)
        count = max(1, link.size)
        width = min(1 << (count - 1).bit_length(), 1 << (self.max_width.bit_length() - 1))
        height = 1 << (-(-count // width) - 1).bit_length()
        key = (width, height)
        tex = self._link_textures.get(key)
        if tex is None:
            tex = self._link_textures[key] = self.ctx.texture((width, height), 1, dtype="u1")
            tex.filter = (self._moderngl.NEAREST, self._moderngl.NEAREST)
        data = np.zeros(width * height, np.uint8)
        data[:link.size] = link
        content = data.tobytes()
        if self._link_contents.get(key) != content:  # unchanged: no upload
            tex.write(content)
            self._link_contents[key] = content
        return tex, width

    def _target(self, width: int, height: int) -> tuple[Any, Any]:
        key = (width, height)
        if key not in self._targets:
            tex = self.ctx.texture((width, height), 4, dtype="f4")
            fbo = self.ctx.framebuffer(color_attachments=[tex])
            self._targets[key] = (tex, fbo)
        return self._targets[key]

    # --------------------------------------------------------------- shade
    def shade(self, compiled: CompiledShader, floats: np.ndarray, ints: np.ndarray, count: int,
              params: Mapping[str, Any] | None = None,
              light_bindings: Mapping[str, Any] | None = None,
              light_link: np.ndarray | None = None,
              resources: Mapping[str, np.ndarray] | None = None, *,
              light_index: int = 0) -> np.ndarray:
        """Shade ``count`` samples from packed pools -> (count, 3) float32.

        ``params`` are the dynamic program's parameter values by name and
        ``light_bindings`` the light's (`LightProgram.bindings`); missing ones
        take the shader's defaults.  ``light_link`` is this light's mask by
        prim id (None: every prim lit); ``light_index`` its scene index (it
        seeds the light's samples).  ``resources`` may replace the host data
        of resource samplers by sampler name (another texture of the same
        light variant, say).
        """
        if int(count) == 0:
            return np.zeros((0, 3), np.float32)
        channels = self.upload(floats, ints, count)
        try:
            return self.shade_textures(compiled, channels, params, light_bindings, light_link,
                                       resources, light_index=light_index)
        finally:
            self.last_timings["upload"] = channels.upload_seconds
            channels.release()

    def shade_textures(self, compiled: CompiledShader, channels: ChannelTextures,
                       params: Mapping[str, Any] | None = None,
                       light_bindings: Mapping[str, Any] | None = None,
                       light_link: np.ndarray | None = None,
                       resources: Mapping[str, np.ndarray] | None = None, *,
                       light_index: int = 0) -> np.ndarray:
        """Shade an uploaded deep framebuffer (the interactive path: the
        channels stay on the GPU while parameters change)."""
        extra = self.bind(compiled, channels, params, light_bindings, light_link, resources,
                          light_index=light_index)
        tex, fbo = self._target(channels.width, channels.height)
        fbo.use()
        self.ctx.finish()
        start = time.perf_counter()
        compiled.vao.render(self._moderngl.TRIANGLES, vertices=3)
        self.ctx.finish()
        drawn = time.perf_counter()
        raw = fbo.read(components=4, dtype="f4")
        out = np.frombuffer(raw, np.float32).reshape(-1, 4)[:channels.count, :3].copy()
        self.last_timings.update(draw=drawn - start, readback=time.perf_counter() - drawn)
        for t in extra:
            t.release()
        return out

    def bind(self, compiled: CompiledShader, channels: ChannelTextures,
             params: Mapping[str, Any] | None = None,
             light_bindings: Mapping[str, Any] | None = None,
             light_link: np.ndarray | None = None,
             resources: Mapping[str, np.ndarray] | None = None, *,
             light_index: int = 0, uniform_key: Hashable | None = None) -> list[Any]:
        """Set ``compiled``'s uniforms and bind its textures for a draw over
        ``channels`` (see `shade`); the caller draws into its own target.
        Returns the temporary textures to release after the draw;
        ``next_texture_unit`` is the first unit left free.  ``uniform_key``,
        when given, names the values of ``params`` and ``light_bindings``
        (e.g. their content hashes): the uniforms they lower to are then
        computed once per key and shader, and reused."""
        shader, program = compiled.shader, compiled.program

        def set_uniform(name: str, value: Any) -> None:
            if name in program:  # the GLSL compiler drops unused uniforms
                program[name].value = value

        set_uniform("u_count", int(channels.count))
        set_uniform("u_width", int(channels.width))
        set_uniform("u_light_index", int(light_index))
        kept = compiled.uniform_writes
        writes = kept.get(uniform_key) if uniform_key is not None else None
        if writes is None:
            writes = self._uniform_writes(compiled, params or {}, light_bindings or {})
            if uniform_key is not None:
                if len(kept) >= UNIFORM_MEMO_SIZE:
                    kept.clear()
                kept[uniform_key] = writes
        for name, raw, value in writes:
            if raw:
                program[name].write(value)
            else:
                program[name].value = value
        extra: list[Any] = []
        unit = 0
        for sname, spec in shader.samplers.items():
            if spec.kind == "light_link":
                # Absent links: every prim is lit (a one-texel table keeps the
                # usampler complete).
                tex, link_width = self._light_link_texture(
                    np.zeros(1, bool) if light_link is None else light_link)
                set_uniform("u_use_light_link", light_link is not None)
                set_uniform("u_light_link_width", link_width)
            else:
                tex = self._sampler_texture(compiled, channels, spec, resources, extra)
            if sname not in program or tex is None:
                continue
            tex.use(unit)
            program[sname].value = unit
            unit += 1
        self.next_texture_unit = unit
        return extra

    @staticmethod
    def _uniform_writes(compiled: CompiledShader, params: Mapping[str, Any],
                        light_bindings: Mapping[str, Any]) -> list[tuple[str, bool, Any]]:
        """(uniform, written as raw bytes, value) for every surface and light
        parameter and every uniform sub-expression the program uses."""
        shader, program = compiled.shader, compiled.program
        writes: list[tuple[str, bool, Any]] = []

        def add(name: str, t, value: Any) -> None:
            if name not in program:  # the GLSL compiler drops unused uniforms
                return
            value = _uniform_value(name, t, value)
            if t.width == 16:
                writes.append((name, True, np.asarray(value, np.float32).tobytes()))
            elif isinstance(value, np.ndarray):
                writes.append((name, False, tuple(float(v) for v in value)))
            else:
                writes.append((name, False, value))

        bound: dict[str, dict] = {"surface": {}, "light": {}}
        for role, table, values in (("surface", shader.uniforms, params),
                                    ("light", shader.light_uniforms, light_bindings)):
            for pname, spec in table.items():
                value = values.get(pname, spec.default)
                bound[role][pname] = value
                add(spec.glsl_name, spec.type, value)
        # Uniform sub-expressions, computed on the host as the interpreter would.
        memos: dict[str, dict] = {"surface": {}, "light": {}}
        for fold in shader.folded:
            if fold.glsl_name in program:
                add(fold.glsl_name, fold.type,
                    evaluate_folded(fold.expr, bound[fold.role], memos[fold.role]))
        return writes

    def _sampler_texture(self, compiled: CompiledShader, channels: ChannelTextures,
                         spec: SamplerSpec, resources: Mapping[str, np.ndarray] | None,
                         extra: list) -> Any:
        if spec.kind == "channel_float":
            return channels.float_textures[spec.index]
        if spec.kind == "channel_int":
            return channels.int_textures[spec.index]
        if resources and spec.name in resources:
            tex = self._float_texture(resources[spec.name])
            extra.append(tex)
            return tex
        return compiled.resource_textures.get(spec.name)
