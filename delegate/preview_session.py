"""A preview session: one baked shot, its lights and editable parameters as
USD attribute paths, driving the GPU preview graph (docs/architecture.md 3.6-3.7).

This is where a light edit enters the preview.  Follow one:

1. a host calls ``session.set("/World/Lights/Key.inputs:intensity", 5.0)``
   (a CLI ``--set``, a `Usd.Notice` turned into a call, a UI slider);
2. `PreviewSession` finds the light that owns the attribute, rebuilds its
   plain `Light` record with the new value, lowers it to its IR light
   program (`specialize/light_shaders.py`) and generates its shader for
   every block (`specialize/glsl_codegen.py`: the same GLSL the bake wrote,
   with this light's uniforms);
3. the new `PreviewLight` goes to `graph/preview_graph.py`, whose light
   cache notices the changed hash and re-shades that light alone, level by
   level, before the IFB is resolved into the image.

Opening a session re-derives each material's compressed dynamic program
from the stage and the bake's stored channel layout
(`cache_compression.apply_compression`) and checks that the GLSL it
generates is the GLSL the bake stored: a bake made by another compiler is
refused, never shaded with mismatched channels.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from lightspeed.bake.deep_framebuffer import BACKGROUND
from lightspeed.bake.reference_render import zero_non_finite
from lightspeed.bake.scene import Light, Scene
from lightspeed.bake.shot_bake import ShotBake
from lightspeed.bake.shot_setup import lower_scene_materials, render_space_light
from lightspeed.bake.specialization import file_stem, light_variant_key
from lightspeed.delegate.input_checks import is_finite_value
from lightspeed.delegate.scene_delegate import NON_INPUT_PARAMETERS
from lightspeed.graph.gl_context import is_mesa, shader_cache_status
from lightspeed.graph.preview_graph import PreviewGraph, ProgressiveFrame
from lightspeed.graph.preview_inputs import IndirectFramebufferData, PreviewLight, ShadingBlock, \
    ShadowCasters, ShadowSpec
from lightspeed.specialize.cache_compression import apply_compression
from lightspeed.specialize.diagnostics import Diagnostics, InputError, LightspeedError
from lightspeed.specialize.glsl_codegen import generate_shader
from lightspeed.specialize.light_shaders import background_dynamic_program, lower_light
from lightspeed.specialize.shading_points import ShadingServices
from lightspeed.specialize.specializer import SpecializedProgram, specialize


@dataclass
class _MaterialState:
    """A material block's compressed specialization and its editable
    parameters: USD attribute path -> uniform name."""

    material: str
    specialized: SpecializedProgram
    parameter_paths: dict[str, str]


class PreviewSession:
    """The interactive preview of one bake (paper chapter 5's loop).

    Build it with `from_bake` (a scene and its bake in memory) or `open` (a
    stage on disk and its bake layer).  Edit with `set` (any light input or
    editable material parameter, by USD attribute path), `set_light_transform`,
    `add_light` and `remove_light`; get images with `render` (progressive,
    within a budget) or `render_level`.  No image leaves the session with a
    NaN or Inf in it unreported (`_finite`).

    Opening compiles the GPU programs of the first image (most of the wait
    on llvmpipe): ``progress(phase, fraction)``, when given, hears it as it
    goes ("compiling", the fraction of programs done), and a light edit
    that brings new shaders reports its compile the same way."""

    def __init__(self, scene: Scene, bake: ShotBake, *, ctx: Any = None,
                 diagnostics: Diagnostics | None = None, resolve_mode: str = "gather",
                 shadows: bool = True, coarse_shadows: bool = False,
                 progress: Callable[[str, float], None] | None = None):
        self.scene = scene
        self.bake = bake
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.services = ShadingServices(diagnostics=self.diagnostics)
        self.origin = np.asarray(bake.render_origin, np.float64)
        self.materials: dict[str, _MaterialState] = {}
        blocks = [self._block(block) for block in bake.dfb.blocks]
        self._background = next((b for b in bake.dfb.blocks if b.material == BACKGROUND), None)
        self.scene_lights: dict[str, tuple[int, Light]] = {
            light.path: (i, light) for i, light in enumerate(scene.lights)}
        self._verified: set[tuple[str, str]] = set()
        self._shaders: dict[tuple, Any] = {}  # (block, light structure) -> GlslShader
        lights = [self._preview_light(light, i) for i, light in enumerate(scene.lights)]
        ifb = bake.ifb
        data = IndirectFramebufferData(bake.width, bake.height, ifb.offsets, ifb.sample,
                                       ifb.weight, ifb.alpha, bake.dfb.sample_count)
        geometry = bake.shadow_geometry
        casters = ShadowCasters(geometry.positions, geometry.triangles, geometry.prim_id,
                                geometry.opaque, geometry.opacity)
        self.graph = PreviewGraph(data, blocks, lights, bake.exposure_scale, ctx=ctx,
                                  resolve_mode=resolve_mode, description=bake.graph,
                                  casters=casters, receivers=self._receivers(blocks),
                                  shadows=shadows, coarse_shadows=coarse_shadows,
                                  progress=progress)
        self._check_shader_cache()

    def _check_shader_cache(self) -> None:
        """A ``shader-cache`` warning when Mesa's on-disk shader cache is
        off or cannot be written: then every preview of every bake compiles
        all its programs from scratch - the longest wait before a first
        image on llvmpipe - where a second preview of a bake compiles
        nothing (`graph/gl_context.py`)."""
        if not is_mesa(self.graph.ctx):
            return
        status = shader_cache_status()
        if status.usable:
            return
        fix = ("unset it" if not status.enabled else
               "make the folder writable or point MESA_SHADER_CACHE_DIR at one that is")
        self.diagnostics.warn(
            "shader-cache", "Mesa shader cache",
            f"{status.reason}: every preview compiles its shaders from scratch "
            f"({len(self.graph.log.records)} programs for this bake); {fix} to keep them "
            "between previews")

    @classmethod
    def from_bake(cls, scene: Scene, bake: ShotBake, **kwargs) -> "PreviewSession":
        return cls(scene, bake, **kwargs)

    # ------------------------------------------------------------ set-up
    def _block(self, block) -> ShadingBlock:
        if block.material == BACKGROUND:
            return ShadingBlock(BACKGROUND, block.samples, block.floats, block.ints, None,
                                {}, is_background=True)
        programs = self._lowered().get(block.material)
        if programs is None:
            raise LightspeedError(f"{self.bake.stage_path}: the bake shades material "
                                  f"{block.material}, which the stage no longer uses; re-bake")
        try:
            specialized = apply_compression(
                specialize(programs.surface, self.bake.settings.editable,
                           diagnostics=self.diagnostics), block.layout)
        except ValueError as exc:
            raise LightspeedError(f"{exc}; re-bake") from None
        stem = file_stem(block.material)
        ambient = generate_shader(specialized.dynamic, None, specialized.layout,
                                  name=f"{stem}_ambient", services=self.services)
        self._check_source(block.material, "ambient", ambient.source)
        paths = {path: uniform for path, (uniform, _t) in specialized.parameters.items()}
        self.materials[block.material] = _MaterialState(block.material, specialized, paths)
        defaults = {uniform: specialized.dynamic.params[uniform].default
                    for uniform in paths.values()}
        return ShadingBlock(block.material, block.samples, block.floats, block.ints, ambient,
                            defaults, dome_visibility=block.dome_visibility,
                            positions=self._positions(block))

    @staticmethod
    def _positions(block) -> np.ndarray | None:
        """Each row's shading point P as the light shaders read it (its
        channel, or the literal compression inlined); None without one."""
        channel = block.layout.channels.get("global:P")
        if channel is None:
            return None
        if channel.literal is not None:
            point = np.asarray(channel.literal, np.float32).reshape(1, 3)
            return np.repeat(point, block.rows, axis=0)
        return np.ascontiguousarray(
            block.layout.unpack(block.floats, block.ints)["global:P"], np.float32).reshape(-1, 3)

    def _lowered(self) -> dict:
        if not hasattr(self, "_lowered_materials"):
            lowered = lower_scene_materials(self.scene, self.diagnostics)
            self._lowered_materials = {p.path: p for p in lowered.values()}
        return self._lowered_materials

    def _check_source(self, material: str, variant: str, source: str) -> None:
        stored = self.bake.shaders.get(material)
        if stored is None or variant not in stored.glsl:
            return  # a light variant the bake did not see (an added light)
        if stored.glsl[variant] != source:
            raise LightspeedError(
                f"{self.bake.stage_path}: the stored GLSL of {material} ({variant}) is not what "
                "this version generates for the baked channel layout; re-bake")

    def _preview_light(self, light: Light, index: int) -> PreviewLight:
        """A light's state for the graph: lowered, in render space, with its
        shader for every block."""
        program = lower_light(light, self.bake.settings.light_samples, self.diagnostics)
        key = light_variant_key(light, program)
        # Numbers and flags are uniforms; only the variant (the program's
        # structure) and the files and tokens a shader compiles in change
        # its source, so most edits reuse the generated shaders.
        structure = (key, tuple(sorted((n, v) for n, v in light.params.items()
                                       if isinstance(v, str))))
        shaders = {}
        for material, state in self.materials.items():
            shader = self._shaders.get((material, structure))
            if shader is None:
                sp = state.specialized
                shader = generate_shader(sp.dynamic, program, sp.layout,
                                         name=f"{file_stem(material)}_{key}",
                                         services=self.services)
                self._shaders[(material, structure)] = shader
            if (material, key) not in self._verified:
                self._check_source(material, key, shader.source)
                self._verified.add((material, key))
            shaders[material] = shader
        bindings = render_space_light(program, self.origin)
        background_bindings = None
        if program.background is not None and self._background is not None:
            shader = self._shaders.get((BACKGROUND, structure))
            if shader is None:
                shader = self._shaders[(BACKGROUND, structure)] = generate_shader(
                    background_dynamic_program(program), None, self._background.layout,
                    name=f"background_{key}", services=self.services)
            shaders[BACKGROUND] = shader
            background_bindings = bindings
        link = np.asarray(light.light_link, bool)
        return PreviewLight(light.path, index, bindings, None if link.all() else link, shaders,
                            background_bindings, self._shadow_spec(light), key)

    def _shadow_spec(self, light: Light) -> ShadowSpec | None:
        """How the light's shadow map is made (None: it casts none).  A
        dome's occlusion no map can hold: the bake ray-cast it per sample."""
        if not light.param("shadow:enable", True):
            return None
        if light.type == "dome":
            baked = any(b.dome_visibility is not None for b in self.bake.dfb.blocks)
            return ShadowSpec("dome", np.zeros(3), np.zeros(3), 0.0) if baked else None
        m = np.asarray(light.transform, np.float64)
        scale = float(np.mean(np.linalg.norm(m[:3, :3], axis=1)))
        mask = np.asarray(light.shadow_link, bool)
        mask = None if mask.all() else mask
        if light.type == "distant":
            half_angle = np.radians(float(light.param("angle", 0.53))) / 2.0
            return ShadowSpec("ortho", np.zeros(3), -m[2, :3], 2.0 * np.tan(half_angle), mask)
        size = {"sphere": 0.0 if light.param("treatAsPoint") else light.param("radius", 0.5),
                "disk": light.param("radius", 0.5),
                "rect": 0.5 * max(light.param("width", 1.0), light.param("height", 1.0)),
                "cylinder": 0.0 if light.param("treatAsLine") else 0.5 * light.param(
                    "length", 1.0)}[light.type]
        return ShadowSpec("cube", m[3, :3] - self.origin, np.zeros(3), float(size) * scale, mask)

    def _receivers(self, blocks: list[ShadingBlock]) -> np.ndarray:
        """Render-space positions of the surface shading samples (what the
        camera sees: distant lights' maps are fitted to them)."""
        points = [b.positions for b in blocks if not b.is_background and b.positions is not None]
        return np.concatenate(points) if points else self.bake.shadow_geometry.positions

    def set_shadows(self, shadows: bool, coarse_shadows: bool | None = None) -> None:
        """Shadow maps on or off (off at the coarse level unless asked)."""
        self.graph.set_shadows(shadows, coarse_shadows)

    # ------------------------------------------------------------- edits
    def set(self, attribute_path: str, value: Any) -> str:
        """Set a light input or an editable material parameter by its USD
        attribute path; returns what it was ("light" or "material")."""
        for path, (index, light) in self.scene_lights.items():
            names = [name for name, attr in light.param_paths.items() if attr == attribute_path]
            if not names and attribute_path.startswith(f"{path}.inputs:"):
                # An input the stage never authored (a schema default, e.g.
                # shadow:enable before ShadowAPI is applied).
                names = [attribute_path[len(f"{path}.inputs:"):]]
            elif not names and attribute_path[len(path) + 1:] in NON_INPUT_PARAMETERS and \
                    attribute_path.startswith(f"{path}."):
                names = [attribute_path[len(path) + 1:]]  # treatAsPoint, never authored
            if names:
                params = {**light.params, names[0]: value}
                paths = {**light.param_paths, names[0]: attribute_path}
                self._replace_light(replace(light, params=params, param_paths=paths), index)
                return "light"
        for material, state in self.materials.items():
            uniform = state.parameter_paths.get(attribute_path)
            if uniform is not None:
                if not is_finite_value(value):
                    raise InputError(f"not finite ({value}); the preview keeps the last value",
                                     where=attribute_path)
                self.graph.set_material_parameters(material, {uniform: value})
                return "material"
        raise LightspeedError(f"{attribute_path}: not an input of a light on the stage nor an "
                              "editable material parameter of this bake (editable: "
                              f"{', '.join(sorted(self.editable_paths())) or 'none'})")

    def editable_paths(self) -> set[str]:
        paths = {p for s in self.materials.values() for p in s.parameter_paths}
        return paths

    def set_light_transform(self, path: str, light_to_world: np.ndarray) -> None:
        index, light = self._light(path)
        self._replace_light(replace(light, transform=np.asarray(light_to_world, np.float64)),
                            index)

    def add_light(self, light: Light) -> None:
        if light.path in self.scene_lights:
            raise LightspeedError(f"{light.path}: the preview already has this light")
        self.update_light(light)

    def remove_light(self, path: str) -> None:
        self._light(path)
        del self.scene_lights[path]
        self.graph.remove_light(path)

    def _light(self, path: str) -> tuple[int, Light]:
        if path not in self.scene_lights:
            raise LightspeedError(f"{path}: no light of that path in the preview")
        return self.scene_lights[path]

    def _replace_light(self, light: Light, index: int) -> None:
        preview = self._preview_light(light, index)
        self.scene_lights[light.path] = (index, light)
        self.graph.set_light(preview)

    # ------------------------------------------------------------ images
    def static_aovs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth, normal and prim id per pixel - the same for every light
        edit: from the IFB's static images and the shading normal cached for
        each pixel's front shading sample."""
        ifb = self.bake.ifb
        normals = np.zeros((self.bake.dfb.sample_count, 3), np.float32)
        for block in self.bake.dfb.blocks:
            channel = block.layout.channels.get("global:N")
            if block.material == BACKGROUND or channel is None:
                continue
            if channel.literal is not None:
                normals[block.samples] = np.asarray(channel.literal, np.float32)
            else:
                normals[block.samples] = block.layout.unpack(block.floats,
                                                             block.ints)["global:N"]
        front = ifb.front_sample
        normal = np.where((front >= 0)[..., None], normals[np.maximum(front, 0)], 0.0)
        return ifb.depth, normal.astype(np.float32), ifb.prim_id

    # Every image the graph hands back passes `_finite` on its way to the
    # user: the GPU has no input validation of its own, so a value that got
    # past sync (a host setting bindings directly, a float32 overflow of
    # finite inputs) is reported and zeroed here, as the reference renderer
    # does for its images - no NaN or Inf reaches a pixel unreported.
    def render(self, budget_ms: float | None = None, last_level: str = "final"
               ) -> ProgressiveFrame:
        frame = self.graph.render(budget_ms, last_level)
        return replace(frame, image=self._finite(frame.image, f"level {frame.level}"))

    def render_level(self, level: str) -> np.ndarray:
        return self._finite(self.graph.render_level(level), f"level {level}")

    def render_uncached(self, level: str) -> np.ndarray:
        """Level ``level`` shaded afresh, the light cache bypassed (see
        `PreviewGraph.render_uncached`)."""
        return self._finite(self.graph.render_uncached(level), f"level {level}, uncached")

    def render_light_groups(self, level: str) -> dict[str, np.ndarray]:
        """Per light path its contribution alone, and "unlit" (see
        `PreviewGraph.render_light_groups`)."""
        return {key: self._finite(image, f"level {level}, light group {key}")
                for key, image in self.graph.render_light_groups(level).items()}

    def display_image(self, level: str, **kwargs) -> np.ndarray:
        """Level ``level`` through the OCIO display transform (uint8, see
        `PreviewGraph.display_image`); the linear image is checked first, so
        a non-finite pixel is reported even where only the display is seen."""
        self.render_level(level)
        return self.graph.display_image(level, **kwargs)

    def _finite(self, image: np.ndarray, what: str) -> np.ndarray:
        """``image`` with every NaN/Inf value set to 0, in place (the graph's
        cached copy is the one corrected), reported once per distinct
        occurrence as a ``non-finite`` warning at the stage naming the bake,
        ``what`` was rendered, the pixel count and the first pixel."""
        image, count, first = zero_non_finite(image)
        if count:
            self.diagnostics.warn(
                "non-finite", self.bake.stage_path,
                f"preview of bake {self.bake.name} ({what}): {count} pixels were NaN/Inf "
                f"(the first at x={first[0]}, y={first[1]}); set to 0")
        return image

    def update_light(self, light: Light) -> None:
        """Replace a light's whole state (a host's re-synced light Sprim),
        or add it; its preview index is kept."""
        index = self.scene_lights[light.path][0] if light.path in self.scene_lights else \
            max((i for i, _ in self.scene_lights.values()), default=-1) + 1
        self._replace_light(light, index)

    def release(self) -> None:
        self.graph.release()

    def __enter__(self) -> "PreviewSession":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def default_layer_path(stage_path: str) -> str:
    stem, _ = os.path.splitext(os.path.abspath(stage_path))
    return f"{stem}.lightspeed.usda"
