"""The preview's display transform, on the GPU.

The resolved image is scene-linear; what the viewport shows is that image
through an OpenColorIO display/view transform - the same one the bake's PNG
goes through (`bake.image_output.display_transform`), so the preview and the
final render look alike.  OCIO writes the transform as a GLSL function plus
the lookup tables and uniforms it reads; `DisplayTransform` compiles that
function into a full-screen pass and uploads the tables.

* The config is ``config_path``, else ``$OCIO``, else the built-in
  ``ocio://default``; display and view default to the config's, and a config
  without the rendering space ``lin_rec709_scene`` reads the render as its
  ``scene_linear`` role.  These rules are `bake.image_output`'s, restated
  here because graph/ does not import bake/.
* OCIO is asked for no 1-D textures: moderngl cannot bind them, and with
  them off OCIO lays its 1-D LUTs out as 2-D textures (and addresses them so
  in the shader text it writes).
* Dynamic properties (a grading transform made dynamic) become uniforms;
  they are re-read from OCIO on every run, so editing the property through
  the processor's shader description takes effect on the next pass.
"""
from __future__ import annotations

import os
from typing import Any, Callable

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.glsl_codegen import VERTEX_SHADER

from .nodes import TEXTURE, GraphNode, Port

RENDERING_COLOR_SPACE = "lin_rec709_scene"  # USD's default rendering space
OCIO_FUNCTION = "ls_ocio_display"

_FRAGMENT_TEMPLATE = """#version 430 core
%(ocio)s
uniform sampler2D u_image;
uniform float u_exposure;
layout(location = 0) out vec4 ls_color;
void main() {
    vec4 c = texelFetch(u_image, ivec2(gl_FragCoord.xy), 0);
    // Alpha 1 into OCIO, as the CPU path's applyRGB; the image's alpha out.
    ls_color = vec4(%(function)s(vec4(c.rgb * u_exposure, 1.0)).rgb, c.a);
}
"""


def display_processor(config_path: str | None = None, display: str | None = None,
                      view: str | None = None, source: str = RENDERING_COLOR_SPACE,
                      diagnostics: Diagnostics | None = None) -> tuple[Any, str, str]:
    """The OCIO processor from ``source`` to a display/view, with the names
    chosen; the rules of `bake.image_output.display_transform`."""
    import PyOpenColorIO as ocio

    config_path = config_path or os.environ.get("OCIO") or "ocio://default"
    try:
        config = ocio.Config.CreateFromFile(config_path)
    except Exception as exc:  # OCIO raises its own Exception type
        raise InputError(f"cannot load OpenColorIO config: {exc}", where=config_path) from None
    display = display or config.getDefaultDisplay()
    view = view or config.getDefaultView(display)
    if config.getColorSpace(source) is None:
        if diagnostics is not None:
            diagnostics.warn("color", config_path,
                             f"config has no colour space {source!r}; treating the render as "
                             "its scene_linear role")
        source = ocio.ROLE_SCENE_LINEAR
    try:  # an unknown display has no default view: the constructor raises
        transform = ocio.DisplayViewTransform(src=source, display=display, view=view)
        processor = config.getProcessor(transform)
    except Exception as exc:
        raise InputError(f"display {display!r} / view {view!r}: {exc}", where=config_path) from None
    return processor, display, view


def _uniform_getter(data: Any) -> Callable[[], Any]:
    """How to read one OCIO uniform's current value (a dynamic property's
    value can change after the shader is built, so read it at each run)."""
    import PyOpenColorIO as ocio

    kind = data.type
    if kind == ocio.UNIFORM_DOUBLE:
        return lambda: float(data.getDouble())
    if kind == ocio.UNIFORM_BOOL:
        return lambda: bool(data.getBool())
    if kind == ocio.UNIFORM_FLOAT3:
        return lambda: tuple(float(v) for v in data.getFloat3())
    if kind == ocio.UNIFORM_VECTOR_FLOAT:
        return lambda: np.asarray(data.getVectorFloat(), np.float32)
    if kind == ocio.UNIFORM_VECTOR_INT:
        return lambda: np.asarray(data.getVectorInt(), np.int32)
    raise TypeError(f"OpenColorIO uniform of type {kind!r} is not supported by the "
                    "GPU display transform")


class DisplayTransform(GraphNode):
    """The last pass of the preview: a scene-linear RGBA image, times the
    exposure, through an OCIO display/view into display-referred RGBA
    (alpha untouched).  Its target is RGBA32F so a caller can still
    quantize it itself (`read_rgb8` does it as the bake's PNG writer)."""

    inputs = (Port("image", TEXTURE),)
    outputs = (Port("display", TEXTURE),)

    def __init__(self, ctx: Any, config_path: str | None = None, display: str | None = None,
                 view: str | None = None, source: str = RENDERING_COLOR_SPACE,
                 diagnostics: Diagnostics | None = None):
        super().__init__("display_transform")
        self.config_path = config_path or os.environ.get("OCIO") or "ocio://default"
        processor, self._display, self._view = display_processor(
            self.config_path, display, view, source, diagnostics)
        self._build(ctx, processor)

    @classmethod
    def from_processor(cls, ctx: Any, processor: Any, display: str = "",
                       view: str = "") -> "DisplayTransform":
        """The pass for an OCIO processor built elsewhere (a look, a dynamic
        grading transform); ``display`` and ``view`` are only labels."""
        node = cls.__new__(cls)
        GraphNode.__init__(node, "display_transform")
        node.config_path, node._display, node._view = None, display, view
        node._build(ctx, processor)
        return node

    @property
    def display(self) -> str:
        return self._display

    @property
    def view(self) -> str:
        return self._view

    def _build(self, ctx: Any, processor: Any) -> None:
        import moderngl
        import PyOpenColorIO as ocio

        self.ctx = ctx
        self.luts: list[Any] = []
        self.target = self.fbo = None
        desc = ocio.GpuShaderDesc.CreateShaderDesc(language=ocio.GPU_LANGUAGE_GLSL_4_0,
                                                   functionName=OCIO_FUNCTION)
        desc.setAllowTexture1D(False)
        processor.getDefaultGPUProcessor().extractGpuShaderInfo(desc)
        self.shader_desc = desc  # kept: it owns the dynamic properties
        fragment = _FRAGMENT_TEMPLATE % {"ocio": desc.getShaderText(), "function": OCIO_FUNCTION}
        try:
            self.program = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=fragment)
        except Exception as exc:
            raise RuntimeError(f"OCIO display shader does not compile: {exc}") from None
        self.vao = ctx.vertex_array(self.program, [])

        def filter_of(interpolation: Any) -> tuple[int, int]:
            f = moderngl.NEAREST if interpolation == ocio.INTERP_NEAREST else moderngl.LINEAR
            return f, f

        samplers: list[tuple[str, Any]] = []
        for i, tex in enumerate(desc.getTextures()):
            if tex.dimensions != ocio.GpuShaderDesc.TEXTURE_2D:
                raise RuntimeError(f"OCIO asked for a 1-D texture {tex.textureName!r}")
            channels = 1 if tex.channel == ocio.GpuShaderDesc.TEXTURE_RED_CHANNEL else 3
            values = tex.getValues() if hasattr(tex, "getValues") else desc.getTextureValues(i)
            lut = ctx.texture((tex.width, tex.height), channels,
                              np.ascontiguousarray(values, np.float32).tobytes(), dtype="f4")
            lut.filter = filter_of(tex.interpolation)
            lut.repeat_x = lut.repeat_y = False  # clamp to edge, as OCIO's own viewer
            samplers.append((tex.samplerName, lut))
        for i, tex in enumerate(desc.get3DTextures()):
            n = tex.edgeLen
            values = tex.getValues() if hasattr(tex, "getValues") else desc.get3DTextureValues(i)
            # OCIO's order is blue fastest; its shader swizzles (.zyx) to match.
            lut = ctx.texture3d((n, n, n), 3, np.ascontiguousarray(values, np.float32).tobytes(),
                                dtype="f4")
            lut.filter = filter_of(tex.interpolation)
            lut.repeat_x = lut.repeat_y = lut.repeat_z = False
            samplers.append((tex.samplerName, lut))
        # Unit 0 is the input image; the LUTs follow.
        self.samplers: list[tuple[int, Any]] = []
        for unit, (name, lut) in enumerate(samplers, start=1):
            self.luts.append(lut)
            if name in self.program:  # the compiler may drop an unread table
                self.program[name].value = unit
                self.samplers.append((unit, lut))
        self.uniforms: list[tuple[Any, Callable[[], Any]]] = [
            (self.program[name], _uniform_getter(data))
            for name, data in desc.getUniforms() if name in self.program]

    def _set_uniforms(self) -> None:
        for uniform, value_of in self.uniforms:
            value = value_of()
            if isinstance(value, np.ndarray):
                # A GLSL array is declared at OCIO's maximum size; pad the rest.
                padded = np.zeros(uniform.array_length, value.dtype)
                padded[:min(len(value), len(padded))] = value[:len(padded)]
                uniform.write(padded.tobytes())
            else:
                uniform.value = value

    def run(self, image_texture: Any, exposure: float = 1.0) -> None:
        """Transform ``image_texture`` (RGBA32F, scene-linear) into the
        node's display texture, of the same size."""
        import moderngl

        size = tuple(image_texture.size)
        if self.target is None or tuple(self.target.size) != size:
            self._release_target()
            self.target = self.ctx.texture(size, 4, dtype="f4")
            self.target.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.fbo = self.ctx.framebuffer(color_attachments=[self.target])
        image_texture.use(0)
        self.program["u_image"].value = 0
        for unit, lut in self.samplers:
            lut.use(unit)
        if "u_exposure" in self.program:
            self.program["u_exposure"].value = float(exposure)
        self._set_uniforms()
        self.fbo.use()
        self.fbo.viewport = (0, 0) + size
        self.ctx.disable(moderngl.BLEND)
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        self.runs += 1

    @property
    def texture(self) -> Any:
        """The display texture of the last run (None before the first)."""
        return self.target

    def read(self) -> np.ndarray:
        """The display image, (height, width, 4) float32, texture row 0 first."""
        if self.fbo is None:
            raise RuntimeError("DisplayTransform.read before any run")
        w, h = self.target.size
        raw = self.fbo.read(components=4, dtype="f4")
        return np.frombuffer(raw, np.float32).reshape(h, w, 4).copy()

    def read_rgb8(self) -> np.ndarray:
        """The display image as 8-bit RGB, encoded as the bake's PNG writer
        does (NaN to 0, clipped to 0..1, rounded)."""
        rgb = self.read()[..., :3]
        encoded = np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0)
        return np.round(encoded * 255.0).astype(np.uint8)

    def _release_target(self) -> None:
        if self.fbo is not None:
            self.fbo.release()
            self.target.release()
        self.fbo = self.target = None

    def release(self) -> None:
        self._release_target()
        for lut in self.luts:
            lut.release()
        self.luts, self.samplers, self.uniforms = [], [], []
        self.vao.release()
        self.program.release()
