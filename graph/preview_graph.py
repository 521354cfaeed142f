"""The preview runtime: a bake's computation graph on moderngl (paper 5-6).

Read this after `preview_inputs.py` (what comes in) and `nodes.py` (the
passes).  `PreviewGraph` owns the GL resources of one bake:

* per deep-framebuffer block, its channel textures (uploaded once) and a
  `ShadeNode` per distinct shader (the light-independent term, each light
  variant; lights of a variant share one compiled program);
* per refinement level (`refinement.py`), the level's sample lists - each
  block's samples that the level's entries reference, packed row-aligned
  into the level's radiance textures - its `ResolveNode`, and its
  `LevelCache`, the light cache of paper 5.3;
* per light that casts shadows, its shadow map (`shadow_maps.py`), rendered
  when first needed and again only when the light's shadow state changes,
  and per level the samples' visibility looked up in it (one pass, which
  every material's light shader then reads); per block, the dome's baked
  occlusion;
* the display transform (`display_transform.py`) for what a viewport shows.

Building the graph compiles every program the first (coarse) image needs
and draws each once in the state its passes will draw it in: llvmpipe
generates a program's machine code at its first draw, so this is where a
preview's compile wait is - reported to ``progress(phase, fraction)`` as it
goes and recorded per program in ``log`` (`program_log.py`) - and not in
the first `render`.  What later levels alone need (the shadow-visibility
pass) is compiled when they first run.

A host sets state - `set_light`, `remove_light`, `set_material_parameters` -
and asks for images: `render_level(name)` brings one level up to date and
resolves it, `render(budget_ms)` refines progressively, coarse first, and
returns the best image so far with ``converged``.  What re-runs is decided
by content hashes: a level re-shades a light only when that light's hash
changed since the level last shaded it, and a block only when its editable
parameters did.
"""
from __future__ import annotations

import functools
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np

from lightspeed.specialize.glsl_codegen import with_sample_list
from lightspeed.specialize.gpu_evaluator import ChannelTextures, GpuEvaluator

from .display_transform import DisplayTransform
from .gl_context import headless_context, is_mesa, renderer_name, shader_cache_status
from .nodes import MAX_SUM_SOURCES, RADIANCE_WIDTH, SHADOW_PER_CHANNEL_TEXEL, ResolveNode, \
    ShadeNode, ShadowVisibility, SumNode, compile_sample_list, data_texture, pot_rows
from .preview_inputs import IndirectFramebufferData, PreviewLight, ShadingBlock, ShadowCasters, \
    shader_digest
from .program_log import ProgramLog, ProgramRecord
from .program_warmer import CompileHelper, ProgramSpec, SamplerFormat, helper_wanted
from .shadow_maps import ShadowMap, ShadowMapNode, ShadowVisibilityNode
from .refinement import LEVELS, RefinementLevel, build_levels

# Lights edited recently keep their own radiance texture; beyond this many
# the least recently edited one is folded into the cache's base.
MAX_ACTIVE_LIGHTS = MAX_SUM_SOURCES - 1  # the base and these sum in one pass
# The light cache's drift bound.  Taking a light out of the base subtracts
# its contribution, and float32 keeps the rounding error of everything the
# base ever held: a 1e6 light subtracted leaves ~1e6 ulps' residue over dim
# lights.  Each level tracks a per-texel bound on that error (`LevelCache`)
# and rebuilds its base when the bound could exceed DRIFT_RELATIVE of the
# texel's value plus DRIFT_ABSOLUTE of the base's brightest texel: about 12
# and 16 bits - below what a display's 8 bits show at any exposure that does
# not clip the brightest texel.
DRIFT_RELATIVE = 2.0 ** -12
DRIFT_ABSOLUTE = 2.0 ** -16
# One float32 ulp relative to the value: the rounding error of one add.
FLOAT32_ULP = float(np.finfo(np.float32).eps)
# Between subtractions the bound only grows by an ulp per add; it is checked
# at every subtraction and after this many adds.
DRIFT_CHECK_ADDS = 256


def _in_context(method):
    """Run a `PreviewGraph` method with its GL context current: a process
    may hold several contexts (sessions, a host's), and GL calls go to
    whichever is current."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if getattr(self, "_context_depth", 0):  # already current (a nested call)
            return method(self, *args, **kwargs)
        self._context_depth = 1
        try:
            with self.ctx:
                return method(self, *args, **kwargs)
        finally:
            self._context_depth = 0
    return wrapper


@dataclass
class ProgressiveFrame:
    """The best image so far: (height, width, 4) scene-linear RGBA with the
    camera exposure applied, the level it is from, and whether it is final."""

    image: np.ndarray
    level: str
    converged: bool
    seconds: dict[str, float] = field(default_factory=dict)  # per level refreshed


@dataclass
class _LightGroup:
    """One light's contribution at one level in its own radiance texture
    (or the unlit term's), resolved alone: a per-light AOV, valid while
    ``state`` (parameter hashes, light hash, shadow choice, exposure) holds."""

    texture: Any
    fbo: Any
    state: tuple
    image: np.ndarray


UNLIT_GROUP = "unlit"


@dataclass
class _ActiveLight:
    texture: Any
    fbo: Any
    hash: str
    light: PreviewLight


class LevelCache:
    """The light cache of one refinement level (paper 5.3).

    ``base`` holds the summed radiance of the light-independent terms and of
    every light not being edited, with the hash each was shaded with; each
    light being edited has its own texture.  Editing a light that is in the
    base moves it out (its old contribution is subtracted, blending in
    reverse) and from then on re-shades that light alone; the level's image
    is base + the edited lights, summed then resolved.

    Subtraction is where float32 bites: the base keeps the rounding error of
    every light it held, so a bright light taken out leaves a residue that
    can swamp dim ones.  ``drift`` is a per-texel bound on the base's error
    against the exact sum of its members' float32 shading: a rebuild of n
    lights starts it at (n + 1) ulps of ``|base|`` (n adds, each rounding to
    within an ulp of a partial sum no larger than the total when
    contributions are non-negative), and every add or subtraction adds one
    ulp of the result.  After a subtraction the cache checks the bound
    against ``DRIFT_RELATIVE * |base| + DRIFT_ABSOLUTE * max |base|`` and
    rebuilds the base when it could be exceeded - the paper's cache (5.3)
    with its precision made explicit."""

    def __init__(self, ctx: Any, texels: int):
        self.ctx = ctx
        self.texels = texels
        self.size = (RADIANCE_WIDTH, pot_rows(texels, RADIANCE_WIDTH))
        self.base, self.base_fbo = self.new_target()
        self.drift, self.drift_fbo = self.new_target()
        self.total, self.total_fbo = self.new_target()
        self.base_members: dict[str, str] = {}
        self.base_states: dict[str, PreviewLight] = {}
        self.material_hashes: dict[int, str] = {}
        self.active: OrderedDict[str, _ActiveLight] = OrderedDict()
        self.subtractions = 0  # since the last rebuild
        self.adds_unchecked = 0
        self.rebuilds = 0
        self.drift_checks = 0
        self.initialized = False

    def _read(self, texture: Any) -> np.ndarray:
        rgba = np.frombuffer(texture.read(), np.float32).reshape(-1, 4)
        return rgba[:self.texels, :3]

    def drift_state(self) -> tuple[float, float]:
        """(the largest tracked bound minus its relative allowance, the
        absolute allowance) over the base's texels: the base is within its
        bound while the first is at most the second.  Reads both textures
        back, so it runs only when the bound may have moved."""
        magnitude = np.abs(self._read(self.base))
        excess = self._read(self.drift) - DRIFT_RELATIVE * magnitude
        peak = float(magnitude.max()) if magnitude.size else 0.0
        return (float(excess.max()) if excess.size else 0.0), DRIFT_ABSOLUTE * peak

    def over_drift_bound(self, subtracted: bool) -> bool:
        """Whether the base must be rebuilt: checked (read back) after a
        subtraction - only subtraction shrinks a texel below its bound - and
        after `DRIFT_CHECK_ADDS` adds, each of which grows it by an ulp."""
        if not subtracted and self.adds_unchecked < DRIFT_CHECK_ADDS:
            return False
        self.drift_checks += 1
        self.adds_unchecked = 0
        excess, allowed = self.drift_state()
        return excess > allowed

    def new_target(self) -> tuple[Any, Any]:
        """A cleared RGBA32F texture of the level's size and its framebuffer."""
        tex = self.ctx.texture(self.size, 4, dtype="f4")
        fbo = self.ctx.framebuffer(color_attachments=[tex])
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        return tex, fbo

    def new_active(self, light: PreviewLight) -> _ActiveLight:
        tex, fbo = self.new_target()
        entry = _ActiveLight(tex, fbo, light.content_hash, light)
        self.active[light.path] = entry
        return entry

    def drop_active(self, path: str) -> None:
        entry = self.active.pop(path)
        entry.fbo.release()
        entry.texture.release()

    def release(self) -> None:
        for path in list(self.active):
            self.drop_active(path)
        for obj in (self.base_fbo, self.base, self.drift_fbo, self.drift, self.total_fbo,
                    self.total):
            obj.release()


@dataclass
class _Level:
    level: RefinementLevel
    rows: list[tuple[int, int, Any]]  # per block: (row0, count, sample-list texture)
    resolve: ResolveNode
    cache: LevelCache
    texels: np.ndarray  # per sample of ``level.samples``: its texel in the radiance layout
    version: int = -1
    image: np.ndarray | None = None


class PreviewGraph:
    """The runtime of one bake's preview graph; see the module docstring.

    ``blocks`` are the deep framebuffer's blocks (their ``samples`` the
    global shading-sample ids the IFB's entries use), ``lights`` the lights'
    current state.  ``ctx``: a moderngl context to attach to (a host's);
    by default a headless EGL one is created and owned.  ``progress``
    hears ``("compiling", fraction)`` while programs compile (see the
    module docstring)."""

    def __init__(self, ifb: IndirectFramebufferData, blocks: list[ShadingBlock],
                 lights: list[PreviewLight], exposure: float = 1.0, *, ctx: Any = None,
                 resolve_mode: str = "gather", description: dict | None = None,
                 casters: ShadowCasters | None = None, receivers: np.ndarray | None = None,
                 shadows: bool = True, coarse_shadows: bool = False,
                 progress: Callable[[str, float], None] | None = None):
        self._owns_ctx = ctx is None
        self.ctx = ctx if ctx is not None else headless_context()
        self.shadows, self.coarse_shadows = bool(shadows), bool(coarse_shadows)
        self.log = ProgramLog(self.ctx, progress)
        self._shadow_maps: dict[str, ShadowMap] = {}
        # Per (shadow key, level): the samples' visibility of that light.
        self._visibility: dict[tuple[str, str], ShadowVisibility] = {}
        self._receivers: dict[str, Any] = {}  # per level: its samples' points, as a texture
        with self.ctx:
            self._build(ifb, blocks, lights, exposure, resolve_mode, description)
            self.shadow_node = self.visibility_node = None
            if casters is not None:
                self.shadow_node = ShadowMapNode(
                    "shadow_maps", self.ctx, casters,
                    receivers if receivers is not None else casters.positions, self.log.compile)
                opacity = np.ones(len(casters.triangles), np.float32) \
                    if casters.opacity is None else np.asarray(casters.opacity, np.float32)
                translucent = bool(np.any(~np.asarray(casters.opaque, bool) & (opacity < 1.0)))
                self.visibility_node = ShadowVisibilityNode(
                    "shadow_visibility", self.ctx, translucent, self._shadow_stand_in,
                    self.log.compile)
            self._first_draws()

    def _build(self, ifb, blocks, lights, exposure, resolve_mode, description) -> None:
        self.renderer = renderer_name(self.ctx)
        self.gpu = GpuEvaluator(self.ctx)
        self.ifb = ifb
        self.blocks = list(blocks)
        self.exposure = float(exposure)
        self.description = description or {}
        self.lights: dict[str, PreviewLight] = {light.path: light for light in lights}
        self._version = 0
        self.shade_nodes: dict[str, ShadeNode] = {}
        # (shader digest, block) pairs drawn once since compiling (`_first_draws`).
        self._drawn: set[tuple[str, int]] = set()
        self._records: dict[str, ProgramRecord] = {}  # per shader digest: its compile's
        # The coarse image's programs: the sum's two, the resolve, a shade
        # program per distinct shader (the rest come when first needed).
        self.log.expect(3 + len({shader_digest(s) for _, s, _ in self._pass_shaders(blocks,
                                                                                   lights)}))
        self.sum_node = SumNode("sum", self.ctx, self.log.compile)
        self._resolve_programs: dict[str, Any] = {}  # one per resolve mode, for every level
        self._shadow_stand_in = data_texture(self.ctx, np.float32([1e30]), "f4", 1)
        self.reshaded: list[tuple[str, str, str]] = []  # (level, block, light or ambient)
        self.samples_shaded = 0  # shading samples run through shade nodes, ever
        clock = time.perf_counter()
        self.channels: list[ChannelTextures] = [
            self.gpu.upload(b.floats, b.ints, b.rows) for b in self.blocks]
        block_of = np.full(ifb.sample_count, -1, np.int64)
        row_of = np.zeros(ifb.sample_count, np.int64)
        for i, b in enumerate(self.blocks):
            block_of[b.samples] = i
            row_of[b.samples] = np.arange(b.rows)
        levels = build_levels(ifb.offsets, ifb.sample, ifb.weight, ifb.width, ifb.height,
                              np.maximum(block_of, 0))
        self.levels = {name: self._level(levels[name], block_of, row_of, resolve_mode)
                       for name in LEVELS}
        # Each sample's shading point (w = 1 where it has one), for the
        # shadow-visibility pass.
        self._points = np.zeros((ifb.sample_count, 4), np.float32)
        for b in self.blocks:
            if b.positions is not None and b.rows:
                self._points[b.samples, :3] = np.asarray(b.positions, np.float32).reshape(-1, 3)
                self._points[b.samples, 3] = 1.0
        # Per block, the baked dome visibility as a texture laid out like
        # its channels (texel of row r = (r % width, r // width)), in a
        # power-of-two texture like every other visibility a shader reads.
        self._dome_maps: list[ShadowVisibility | None] = []
        for b, channels in zip(self.blocks, self.channels):
            if b.dome_visibility is None:
                self._dome_maps.append(None)
                continue
            flat = np.zeros(channels.width * channels.height, np.float32)
            flat[:b.rows] = b.dome_visibility
            data = np.zeros((pot_rows(channels.height, 1), pot_rows(channels.width, 1)),
                            np.float32)
            data[:channels.height, :channels.width] = flat.reshape(channels.height,
                                                                   channels.width)
            tex = self.ctx.texture(data.shape[::-1], 1, data.tobytes(), dtype="f4")
            tex.filter = (self._nearest, self._nearest)
            self._dome_maps.append(ShadowVisibility(tex, SHADOW_PER_CHANNEL_TEXEL))
        self._display: DisplayTransform | None = None
        self._display_key: tuple = ()
        self._light_groups: dict[str, dict[str, _LightGroup]] = {}
        self.setup_seconds = time.perf_counter() - clock

    @property
    def _nearest(self) -> int:
        import moderngl

        return moderngl.NEAREST

    # ------------------------------------------------------------ set-up
    def _level(self, level: RefinementLevel, block_of: np.ndarray, row_of: np.ndarray,
               resolve_mode: str) -> _Level:
        """Pack the level's samples block by block, each block starting on a
        new row of the radiance textures, and point its entries at them."""
        if np.any(block_of[level.samples] < 0):
            raise ValueError("the IFB references shading samples no deep-framebuffer block holds")
        position = np.zeros(self.ifb.sample_count, np.int64)
        rows, row0 = [], 0
        for i in range(len(self.blocks)):
            mine = level.samples[block_of[level.samples] == i]
            position[mine] = row0 * RADIANCE_WIDTH + np.arange(len(mine))
            rows.append((row0, len(mine), data_texture(self.ctx, row_of[mine], "u4",
                                                       RADIANCE_WIDTH)))
            row0 += -(-len(mine) // RADIANCE_WIDTH)
        resolve = ResolveNode(f"resolve:{level.name}", self.ctx, self.ifb.width, self.ifb.height,
                              level.offsets, position[level.sample], level.weight,
                              self.ifb.alpha, resolve_mode, programs=self._resolve_programs,
                              compile_program=self.log.compile)
        return _Level(level, rows, resolve, LevelCache(self.ctx, row0 * RADIANCE_WIDTH),
                      position[level.samples])

    @staticmethod
    def _pass_shaders(blocks: list[ShadingBlock], lights: Any
                      ) -> Iterator[tuple[int, Any, PreviewLight | None]]:
        """(block index, shader, light or None for the unlit term) of every
        shade pass a refresh draws."""
        lights = list(lights.values()) if isinstance(lights, dict) else list(lights)
        for i, block in enumerate(blocks):
            if block.ambient is not None:
                yield i, block.ambient, None
            for light in lights:
                shader = light.shaders.get(block.material)
                if shader is not None:
                    yield i, shader, light

    def _node(self, shader) -> ShadeNode:
        """The shade node for a shader: one compiled program per source and
        resource set, shared by every light that uses it."""
        key = shader_digest(shader)
        node = self.shade_nodes.get(key)
        if node is None:
            compiled = compile_sample_list(self.gpu, shader)
            self._records[key] = self.log.record(
                shader.name, len(shader.vertex_source) + len(shader.source),
                compiled.link_seconds)
            node = self.shade_nodes[key] = ShadeNode(shader.name, self.gpu, compiled,
                                                     self._shadow_stand_in)
        return node

    def _pass_arguments(self, block: ShadingBlock, light: PreviewLight | None) -> dict:
        """The uniform inputs of a shade pass of ``block`` lit by ``light``
        (None: the unlit term).  The light's and the material's content
        hashes name every uniform value the pass sets: lowered once per
        pair, not per pass."""
        if light is None:
            return {"params": block.parameters,
                    "uniform_key": ("ambient", block.parameter_hash())}
        if block.is_background:
            return {"params": light.background_bindings,
                    "uniform_key": (light.content_hash, "background")}
        return {"params": block.parameters, "light_bindings": light.bindings,
                "light_link": light.link, "light_index": light.index,
                "uniform_key": (light.content_hash, block.parameter_hash())}

    def _first_draws(self, lights: list[PreviewLight] | None = None) -> None:
        """Compile every shade program the passes of ``lights`` need (None:
        every light's, the unlit terms', and the sum and resolve programs)
        and draw each once, on one sample into a scratch target, in the
        state its passes draw it in - the channels, sample-list, light-link
        and visibility textures of the kinds they bind, additive blending
        into RGBA32F - so that llvmpipe generates its machine code now.

        With Mesa's disk cache on, a second process (`program_warmer`)
        compiles the list from its far end meanwhile: the programs it did
        are cache hits here."""
        import moderngl

        everything = lights is None
        passes = [(i, shader, light) for i, shader, light in self._pass_shaders(
            self.blocks, self.lights if everything else lights)
            if (everything or light is not None) and (shader_digest(shader), i) not in self._drawn]
        if not passes and not everything:
            return  # an edit of a light whose shaders are all drawn: the usual case
        fresh: dict[str, int] = {}  # shader digest -> its index among the programs to compile
        for i, shader, light in passes:
            key = shader_digest(shader)
            if key not in self.shade_nodes and key not in fresh:
                fresh[key] = len(fresh)
        if not everything:
            self.log.expect(len(fresh))
        coarse = self.levels[LEVELS[0]]
        helper = self._compile_helper(passes, fresh)
        scratch = self.ctx.texture((RADIANCE_WIDTH, 1), 4, dtype="f4")
        scratch_fbo = self.ctx.framebuffer(color_attachments=[scratch])
        try:
            for i, shader, light in passes:
                key = shader_digest(shader)
                is_fresh = key not in self.shade_nodes
                if is_fresh and helper is not None:
                    helper.before(fresh[key])
                node = self._node(shader)
                if (key, i) in self._drawn:
                    continue
                self._drawn.add((key, i))
                shadow = None if light is None else self._shadow_for(LEVELS[0], light, i)
                self.log.first_draw(self._records[key], lambda: node.run(
                    self.channels[i], coarse.rows[i][2], 0, 1, scratch_fbo, shadow=shadow,
                    **self._pass_arguments(self.blocks[i], light)))
                node.runs -= 1  # not one of the graph's passes
                if is_fresh:
                    self.log.finished()
            if helper is not None:
                helper.close()
                helper = None
            if everything:
                for name, draw in (
                        ("sum", lambda: self.sum_node.run(coarse.cache.base, scratch_fbo)),
                        ("sum:total", lambda: self.sum_node.run_total([coarse.cache.base],
                                                                      coarse.cache.total_fbo)),
                        (f"resolve:{coarse.resolve.mode}",
                         lambda: coarse.resolve.run(coarse.cache.total, self.exposure))):
                    self.log.first_draw(self.log.named(name), draw)
                    self.log.finished()
                self.sum_node.runs = coarse.resolve.runs = 0
            self.ctx.disable(moderngl.BLEND)
        finally:
            if helper is not None:
                helper.close()
            scratch_fbo.release()
            scratch.release()
            self.log.end()

    def _compile_helper(self, passes: list, fresh: dict[str, int]) -> CompileHelper | None:
        """The second process for ``fresh`` programs, when it is worth one
        (`program_warmer.helper_wanted`: llvmpipe - which compiles on the
        thread that draws - with a usable disk cache, enough programs, a
        second core); None otherwise."""
        cache_shared = is_mesa(self.ctx) and "llvmpipe" in self.renderer and \
            shader_cache_status().usable
        if not helper_wanted(len(fresh), cache_shared):
            return None
        try:
            helper = CompileHelper(self._program_specs(passes, fresh))
        except OSError:
            return None
        self.log.helper_programs = len(fresh)
        return helper

    @_in_context
    def program_specs(self) -> list[ProgramSpec]:
        """What a second process is given to compile for this graph's
        first image (`program_warmer`): every shade program in the order
        `_first_draws` makes them, then the shadow-visibility pass."""
        passes = list(self._pass_shaders(self.blocks, self.lights))
        order: dict[str, int] = {}
        for _, shader, _ in passes:
            order.setdefault(shader_digest(shader), len(order))
        return self._program_specs(passes, order, with_visibility=True)

    def _program_specs(self, passes: list, order: dict[str, int], *,
                       with_visibility: bool = False) -> list[ProgramSpec]:
        specs: list[ProgramSpec | None] = [None] * len(order)
        for i, shader, light in passes:
            index = order.get(shader_digest(shader))
            if index is not None and specs[index] is None:
                specs[index] = self._program_spec(i, shader, light)
        # Last in the list, so the helper does it first: the visibility
        # pass, which the first shadowed level compiles - a cache hit then.
        node = self.visibility_node
        if node is not None and (with_visibility or node.program is None):
            specs.append(node.program_spec())
        return specs

    def _program_spec(self, i: int, shader, light: PreviewLight | None) -> ProgramSpec:
        """What the first draw of ``shader`` on block ``i`` binds (see
        `ShadeNode.run` and `GpuEvaluator.bind`), for the second process."""
        channels = self.channels[i]
        samplers: dict[str, SamplerFormat] = {}
        for name, spec in shader.samplers.items():
            if spec.kind == "channel_float":
                samplers[name] = SamplerFormat.of_texture(channels.float_textures[spec.index])
            elif spec.kind == "channel_int":
                samplers[name] = SamplerFormat.of_texture(channels.int_textures[spec.index])
            elif spec.kind == "light_link":  # GpuEvaluator's tables: power-of-two R8UI
                samplers[name] = SamplerFormat(1, "u1", True, True)
            elif name in shader.resources:  # GpuEvaluator's resource textures
                data = np.asarray(shader.resources[name])
                samplers[name] = SamplerFormat.of(
                    (data.shape[1], data.shape[0]), data.shape[2] if data.ndim == 3 else 1, "f4")
        samplers["u_sample_list"] = SamplerFormat.of_texture(self.levels[LEVELS[0]].rows[i][2])
        if "u_shadow_kind" in shader.source:
            shadow = None if light is None else self._shadow_for(LEVELS[0], light, i)
            samplers["u_shadow_map"] = SamplerFormat.of_texture(
                self._shadow_stand_in if shadow is None else shadow.texture)
        return ProgramSpec(shader.name, shader.vertex_source, with_sample_list(shader.source),
                           samplers, {"u_count": 1, "u_width": RADIANCE_WIDTH, "u_row0": 0,
                                      "u_channel_width": 1, "u_output_scale": 1})

    def instantiated(self) -> dict[str, list]:
        """The graph as it runs, in the bake's description vocabulary
        (docs/architecture.md 3.6): shade nodes per (block, variant) that occur, the
        background's lights, shadow maps per light that casts, a resolve and
        a display."""
        shade = {(b.material, "ambient") for b in self.blocks if b.ambient is not None}
        background = set()
        for light in self.lights.values():
            for material in light.shaders:
                block = next(b for b in self.blocks if b.material == material)
                if block.is_background:
                    background.add(light.path)
                else:
                    shade.add((material, light.variant))
        shadows = sorted(p for p, light in self.lights.items()
                         if light.shadow is not None and light.shadow.kind != "dome")
        return {"shade": sorted(shade), "background": sorted(background),
                "shadow_map": shadows, "resolve": list(LEVELS), "display": ["display"]}

    # ------------------------------------------------------------- state
    @_in_context
    def set_light(self, light: PreviewLight) -> None:
        """Add a light or replace its state (an edit).  A shader it brings
        that no light had (a new light type, a new texture) is compiled
        and drawn once now - the edit's wait, reported to ``progress``.
        A light set to the state it has (a host re-syncing every light)
        changes nothing: the image refined so far stays, no coarse restart."""
        old = self.lights.get(light.path)
        if old is not None and old.content_hash == light.content_hash:
            return
        self._first_draws([light])
        self.lights[light.path] = light
        self._version += 1

    def remove_light(self, path: str) -> None:
        if path not in self.lights:
            raise KeyError(f"{path}: no such light in the preview")
        del self.lights[path]
        self._version += 1

    def set_material_parameters(self, material: str, values: dict[str, Any]) -> None:
        """New values for a material's editable parameters (by uniform name)."""
        matches = [b for b in self.blocks if b.material == material]
        if not matches:
            raise KeyError(f"{material}: no such material in the bake")
        for block in matches:
            unknown = set(values) - set(block.parameters)
            if unknown:
                raise KeyError(f"{material}: {sorted(unknown)} are not editable parameters")
            block.parameters = {**block.parameters, **values}
        self._version += 1

    @_in_context
    def set_shadows(self, shadows: bool, coarse_shadows: bool | None = None) -> None:
        """Shadow maps on or off (and at the coarse level): every level's
        cache was shaded with the old choice, so each starts over."""
        coarse = self.coarse_shadows if coarse_shadows is None else bool(coarse_shadows)
        if (bool(shadows), coarse) == (self.shadows, self.coarse_shadows):
            return
        self.shadows, self.coarse_shadows = bool(shadows), coarse
        self._reset_caches()

    @_in_context
    def set_shadow_map_size(self, cube_face: int) -> None:
        """Cube-map faces of ``cube_face`` texels (orthographic maps 4x as
        wide): every map is rendered again and every level starts over."""
        cube_face = int(cube_face)
        if not 16 <= cube_face <= 2048:
            raise ValueError(f"shadow map size {cube_face}: must be 16..2048 texels")
        if self.shadow_node is None or self.shadow_node.cube_size == cube_face:
            return
        self.shadow_node.cube_size, self.shadow_node.ortho_size = cube_face, 4 * cube_face
        for key in list(self._shadow_maps):
            self._shadow_maps.pop(key).release()
        for key in list(self._visibility):
            self._visibility.pop(key).release()
        self._reset_caches()

    def _reset_caches(self) -> None:
        for lv in self.levels.values():
            size = lv.cache.size[0] * lv.cache.size[1]
            lv.cache.release()
            lv.cache = LevelCache(self.ctx, size)
        self._version += 1

    def _shadow_for(self, level: str, light: PreviewLight, block: int
                    ) -> ShadowVisibility | None:
        """The samples' visibility of the light at this level: looked up in
        its shadow map (rendered on first use) once per shadow state and
        level, for every block; a dome's is the block's baked visibility.
        None when the light has none or shadows are off here."""
        if light.shadow is None or self.shadow_node is None or not self.shadows:
            return None
        if light.shadow.kind == "dome":
            # Baked: a texture read, so even the coarse level keeps it.
            return self._dome_maps[block]
        if level == LEVELS[0] and not self.coarse_shadows:
            return None
        key = light.shadow.key
        if key not in self._shadow_maps:
            self._shadow_maps[key] = self.shadow_node.render(light.shadow)
        visibility = self._visibility.get((key, level))
        if visibility is None:
            visibility = self._visibility[(key, level)] = self._look_up_visibility(
                level, self._shadow_maps[key])
        return visibility

    def _look_up_visibility(self, level: str, shadow_map: ShadowMap) -> ShadowVisibility:
        """One visibility pass over the level's samples (the first compiles
        the pass, timed and reported like the graph's other programs)."""
        receivers = self._receivers.get(level)
        if receivers is None:
            lv = self.levels[level]
            data = np.zeros((lv.cache.size[0] * lv.cache.size[1], 4), np.float32)
            data[lv.texels] = self._points[lv.level.samples]
            receivers = self._receivers[level] = self.ctx.texture(lv.cache.size, 4,
                                                                  data.tobytes(), dtype="f4")
            receivers.filter = (self._nearest, self._nearest)
        node = self.visibility_node
        if node.program is not None:
            return node.run(shadow_map, receivers)
        self.log.expect(1)
        start = len(self.log.records)
        result: list[ShadowVisibility] = []
        try:
            node.compile()
            self.log.first_draw(self.log.records[start],
                                lambda: result.append(node.run(shadow_map, receivers)))
        finally:
            self.log.finished()
            self.log.end()
        return result[0]

    def _drop_unused_shadow_maps(self) -> None:
        """Maps no light state still shaded anywhere refers to (a moved
        light's old map is kept until its contribution has been taken out
        of every level's cache)."""
        used = set()
        states = list(self.lights.values())
        for lv in self.levels.values():
            states += list(lv.cache.base_states.values())
            states += [entry.light for entry in lv.cache.active.values()]
        for light in states:
            if light.shadow is not None:
                used.add(light.shadow.key)
        for key in [k for k in self._shadow_maps if k not in used]:
            self._shadow_maps.pop(key).release()
        for key in [k for k in self._visibility if k[0] not in used]:
            self._visibility.pop(key).release()

    def set_exposure(self, exposure: float) -> None:
        self.exposure = float(exposure)
        self._version += 1

    # ------------------------------------------------------------ render
    @property
    def version(self) -> int:
        """Bumped by every change that can alter an image (a light, a
        parameter, exposure, shadows): a host redraws when it moves."""
        return self._version

    def level_image(self, name: str) -> Any:
        """The GPU texture holding level ``name``'s resolved image (valid
        after `render_level(name)`), for a host's own display pass."""
        return self.levels[name].resolve.image

    @_in_context
    def render_level(self, name: str) -> np.ndarray:
        """Level ``name`` brought up to date and resolved: (h, w, 4)."""
        lv = self.levels[name]
        if lv.version != self._version or lv.image is None:
            self._refresh(name, lv)
            lv.resolve.run(lv.cache.total, self.exposure)
            lv.image = lv.resolve.read()
            lv.version = self._version
            self._drop_unused_shadow_maps()
        return lv.image

    @_in_context
    def render(self, budget_ms: float | None = None, last_level: str = LEVELS[-1]
               ) -> ProgressiveFrame:
        """Refine progressively within ``budget_ms`` (None: to the end): the
        levels not yet current, up to ``last_level``, are brought up to date
        coarse first; at least one level is done per call; ``converged``
        once ``last_level`` is current."""
        start = time.perf_counter()
        seconds: dict[str, float] = {}
        best = None
        for name in LEVELS[:LEVELS.index(last_level) + 1]:
            lv = self.levels[name]
            if lv.version == self._version and lv.image is not None:
                best = name
                continue
            if seconds and budget_ms is not None and \
                    (time.perf_counter() - start) * 1000.0 >= budget_ms:
                break
            clock = time.perf_counter()
            self.render_level(name)
            self.ctx.finish()
            seconds[name] = time.perf_counter() - clock
            best = name
        return ProgressiveFrame(self.levels[best].image, best, best == last_level, seconds)

    @_in_context
    def display_image(self, name: str, *, config_path: str | None = None,
                      display: str | None = None, view: str | None = None) -> np.ndarray:
        """Level ``name`` through the OCIO display/view transform on the GPU
        (`display_transform.py`): (h, w, 3) uint8, as the PNG writer encodes."""
        self.render_level(name)
        key = (config_path, display, view)
        if self._display is None or self._display_key != key:
            if self._display is not None:
                self._display.release()
            self.ctx.finish()
            clock = time.perf_counter()
            self._display = DisplayTransform(self.ctx, config_path, display, view)
            self.ctx.finish()
            record = self.log.record("display", 0, time.perf_counter() - clock)
            self._display_key = key
            # Exposure is in the resolve; the first run generates the code.
            self.log.first_draw(record, lambda: self._display.run(
                self.level_image(name)))
        else:
            self._display.run(self.level_image(name))
        return self._display.read_rgb8()

    @_in_context
    def render_light_groups(self, name: str) -> dict[str, np.ndarray]:
        """Level ``name`` split by light: per light path its contribution
        resolved alone, and under `UNLIT_GROUP` the light-independent term
        (emission), so the groups sum to `render_level` - the per-light AOVs
        of the reference renderer.  A group is re-shaded only when its light,
        a material's parameters, the shadows or the exposure changed."""
        lv = self.levels[name]
        self.render_level(name)
        groups = self._light_groups.setdefault(name, {})
        materials = tuple(b.parameter_hash() for b in self.blocks)
        wanted = [(UNLIT_GROUP, None)] + list(self.lights.items())
        resolved = False
        for key, light in wanted:
            state = (materials, None if light is None else light.content_hash,
                     self.shadows, self.coarse_shadows, self.exposure,
                     None if self.shadow_node is None else self.shadow_node.cube_size)
            group = groups.get(key)
            if group is not None and group.state == state:
                continue
            if group is None:
                texture, fbo = lv.cache.new_target()
                group = groups[key] = _LightGroup(texture, fbo, (), np.zeros(0))
            group.fbo.clear(0.0, 0.0, 0.0, 0.0)
            if light is None:
                for i in range(len(self.blocks)):
                    self._shade_ambient(name, lv, i, group.fbo)
            else:
                self._shade_light(name, lv, light, group.fbo)
            lv.resolve.run(group.texture, self.exposure)
            group.image, group.state, resolved = lv.resolve.read(), state, True
        for key in [k for k in groups if k != UNLIT_GROUP and k not in self.lights]:
            self._release_group(groups.pop(key))
        if resolved:  # the resolve's target holds the level's image again
            lv.resolve.run(lv.cache.total, self.exposure)
        return {key: groups[key].image for key, _ in wanted}

    @staticmethod
    def _release_group(group: _LightGroup) -> None:
        group.fbo.release()
        group.texture.release()

    @_in_context
    def render_uncached(self, name: str) -> np.ndarray:
        """Level ``name`` shaded from nothing - every light and every
        light-independent term into a fresh cache - then resolved: what the
        light cache must always agree with."""
        lv = self.levels[name]
        fresh = _Level(lv.level, lv.rows, lv.resolve,
                       LevelCache(self.ctx, lv.cache.size[0] * lv.cache.size[1]), lv.texels)
        try:
            self._refresh(name, fresh)
            lv.resolve.run(fresh.cache.total, self.exposure)
            lv.version = -1  # the resolve's image is not the cached level's now
            return lv.resolve.read()
        finally:
            fresh.cache.release()

    @_in_context
    def light_cache_drift(self, name: str) -> dict:
        """Level ``name``'s light cache against its drift bound: the rebuilds
        and checks so far, and (read back now) the largest tracked error
        bound in excess of ``DRIFT_RELATIVE * |base|`` next to the allowance
        ``DRIFT_ABSOLUTE * max |base|`` - within bound while
        ``excess <= allowed``."""
        cache = self.levels[name].cache
        excess, allowed = cache.drift_state() if cache.initialized else (0.0, 0.0)
        return {"rebuilds": cache.rebuilds, "checks": cache.drift_checks,
                "subtractions_since_rebuild": cache.subtractions, "excess": excess,
                "allowed": allowed, "relative": DRIFT_RELATIVE, "absolute": DRIFT_ABSOLUTE}

    # ------------------------------------------------------- light cache
    def _refresh(self, name: str, lv: _Level) -> None:
        cache = lv.cache
        hashes = {i: b.parameter_hash() for i, b in enumerate(self.blocks)}
        if not cache.initialized:
            self._rebuild_base(name, lv, hashes)
        else:
            dirty = [i for i, h in hashes.items() if cache.material_hashes.get(i) != h]
            for i in dirty:
                self._reshade_block(name, lv, i)
                cache.material_hashes[i] = hashes[i]
            subtractions = cache.subtractions
            self._refresh_lights(name, lv)
            if cache.over_drift_bound(subtracted=cache.subtractions > subtractions):
                self._rebuild_base(name, lv, hashes)
        self.sum_node.run_total([cache.base] + [e.texture for e in cache.active.values()],
                                cache.total_fbo)

    def _rebuild_base(self, name: str, lv: _Level, hashes: dict[int, str]) -> None:
        cache = lv.cache
        cache.base_fbo.clear(0.0, 0.0, 0.0, 0.0)
        for i in range(len(self.blocks)):
            self._shade_ambient(name, lv, i, cache.base_fbo)
        if not cache.initialized:
            cache.base_members = {p: li.content_hash for p, li in self.lights.items()}
            cache.base_states = dict(self.lights)
            cache.initialized = True
        for light in cache.base_states.values():
            self._shade_light(name, lv, light, cache.base_fbo)
        cache.material_hashes = dict(hashes)
        cache.drift_fbo.clear(0.0, 0.0, 0.0, 0.0)
        self._track_drift(cache, len(cache.base_states) + 1)
        cache.subtractions = 0
        cache.adds_unchecked = 0
        cache.rebuilds += 1

    def _track_drift(self, cache: LevelCache, ulps: float,
                     viewport: tuple[int, int, int, int] | None = None) -> None:
        """The base's error bound grows by ``ulps`` ulps of its value."""
        self.sum_node.run(cache.base, cache.drift_fbo, scale=ulps * FLOAT32_ULP,
                          absolute=True, viewport=viewport)

    def _refresh_lights(self, name: str, lv: _Level) -> None:
        cache = lv.cache
        for path in list(cache.base_members):
            light = self.lights.get(path)
            if light is not None and light.content_hash == cache.base_members[path]:
                continue
            # Out of the base: subtract what it added there.
            self._shade_light(name, lv, cache.base_states.pop(path), cache.base_fbo,
                              subtract=True)
            self._track_drift(cache, 1)
            del cache.base_members[path]
            cache.subtractions += 1
            if light is not None:
                self._shade_light(name, lv, light, cache.new_active(light).fbo)
        for path in list(cache.active):
            entry = cache.active[path]
            light = self.lights.get(path)
            if light is None:
                cache.drop_active(path)
            elif light.content_hash != entry.hash:
                entry.fbo.clear(0.0, 0.0, 0.0, 0.0)
                self._shade_light(name, lv, light, entry.fbo)
                entry.hash, entry.light = light.content_hash, light
                cache.active.move_to_end(path)
        for path, light in self.lights.items():
            if path not in cache.base_members and path not in cache.active:
                self._shade_light(name, lv, light, cache.new_active(light).fbo)
        while len(cache.active) > MAX_ACTIVE_LIGHTS:
            path, entry = next(iter(cache.active.items()))
            self.sum_node.run(entry.texture, cache.base_fbo)
            self._track_drift(cache, 1)
            cache.adds_unchecked += 1
            cache.base_members[path] = entry.hash
            cache.base_states[path] = entry.light
            cache.drop_active(path)

    def _reshade_block(self, name: str, lv: _Level, i: int) -> None:
        """A material's editable parameters changed: its rows of every
        texture of the cache are shaded again, with every light."""
        cache = lv.cache
        row0, count, _ = lv.rows[i]
        if count == 0:
            return
        rect = (0, row0, RADIANCE_WIDTH, -(-count // RADIANCE_WIDTH))
        cache.base_fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=rect)
        self._shade_ambient(name, lv, i, cache.base_fbo)
        for light in cache.base_states.values():
            self._shade_block_light(name, lv, i, light, cache.base_fbo)
        # These rows are rebuilt: their bound starts again.
        cache.drift_fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=rect)
        self._track_drift(cache, len(cache.base_states) + 1, viewport=rect)
        for entry in cache.active.values():
            entry.fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=rect)
            self._shade_block_light(name, lv, i, entry.light, entry.fbo)

    def _shade_ambient(self, name: str, lv: _Level, i: int, target: Any) -> None:
        block = self.blocks[i]
        row0, count, sample_list = lv.rows[i]
        if block.ambient is None or count == 0:
            return
        self._node(block.ambient).run(self.channels[i], sample_list, row0, count, target,
                                      **self._pass_arguments(block, None))
        self.reshaded.append((name, block.material, "ambient"))
        self.samples_shaded += count

    def _shade_light(self, name: str, lv: _Level, light: PreviewLight, target: Any,
                     subtract: bool = False) -> None:
        for i in range(len(self.blocks)):
            self._shade_block_light(name, lv, i, light, target, subtract)

    def _shade_block_light(self, name: str, lv: _Level, i: int, light: PreviewLight,
                           target: Any, subtract: bool = False) -> None:
        block = self.blocks[i]
        shader = light.shaders.get(block.material)
        row0, count, sample_list = lv.rows[i]
        if shader is None or count == 0:
            return
        self._node(shader).run(self.channels[i], sample_list, row0, count, target,
                               subtract=subtract, shadow=self._shadow_for(name, light, i),
                               **self._pass_arguments(block, light))
        self.reshaded.append((name, block.material, light.path))
        self.samples_shaded += count

    # ---------------------------------------------------------- lifetime
    def release(self) -> None:
        with self.ctx:
            for groups in self._light_groups.values():
                for group in groups.values():
                    self._release_group(group)
            for lv in self.levels.values():
                lv.cache.release()
                lv.resolve.release()
                for _, _, tex in lv.rows:
                    tex.release()
            for node in self.shade_nodes.values():
                node.compiled.release()
            for program in self._resolve_programs.values():
                program.release()
            for channels in self.channels:
                channels.release()
            self.sum_node.release()
            self._shadow_stand_in.release()
            for dome_map in self._dome_maps:
                if dome_map is not None:
                    dome_map.release()
            for shadow_map in self._shadow_maps.values():
                shadow_map.release()
            for visibility in self._visibility.values():
                visibility.release()
            for receivers in self._receivers.values():
                receivers.release()
            if self.shadow_node is not None:
                self.shadow_node.release()
                self.visibility_node.release()
            if self._display is not None:
                self._display.release()
            self.gpu.release()
        if self._owns_ctx:
            self.ctx.release()

    def __enter__(self) -> "PreviewGraph":
        return self

    def __exit__(self, *exc) -> None:
        self.release()
