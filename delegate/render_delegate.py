"""The Lightspeed render delegate (HdRenderDelegate, DESIGN.md 3.7).

Hydra hosts talk to a renderer through a render delegate: it says which prim
types it renders, which settings and AOVs it offers, and creates the render
pass the host executes every redraw.  Lightspeed's delegate owns one shot:

* the **bake** (paper chapter 4), made - or found fresh next to the stage -
  from what the scene delegate says, in a background thread so that the
  host's redraws never block on it;
* the **preview session** (delegate/preview_session.py) on the GPU graph,
  which re-shades what lights change (paper chapter 5).

`sync` is Hydra's SyncAll: it takes the scene delegate's dirty bits and
sorts them by the paper's split - light bits go to the preview, material
edits that keep the bake's material hash are editable-parameter edits, and
everything else makes the bake stale (a re-bake starts; the image stays the
old one and is never reported converged).  `commit_resources` pushes the
pulled light and material state to the GPU graph.  The render pass
(render_pass.py) then refines within its budget.
"""
from __future__ import annotations

import concurrent.futures
import os
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from lightspeed.bake.input_hashes import material_input_hash, scene_input_hashes
from lightspeed.bake.scene import Scene
from lightspeed.bake.shot_bake import BakeSettings, ShotBake
from lightspeed.graph.preview_graph import UNLIT_GROUP
from lightspeed.graph.refinement import LEVELS
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

from .change_tracking import DirtyBits, SceneChanges
from .render_buffer import DEFAULT_AOVS, LIGHT_GROUP_AOV, LIGHT_GROUP_PREFIX, UNLIT_AOV, \
    AovDescriptor, light_group_aov
from .scene_delegate import CAMERA, LIGHT_PRIM_TYPES, MATERIAL, MESH, SceneDelegate, \
    light_from_delegate, scene_from_delegate


@dataclass(frozen=True)
class RenderSettingDescriptor:
    """One setting a host can show and change (HdRenderSettingDescriptor)."""

    name: str
    key: str
    default: Any
    rebakes: bool = False  # changing it changes what the bake froze


SETTING_DESCRIPTORS = (
    RenderSettingDescriptor("Pixel samples (S x S)", "lightspeed:samples", 2, rebakes=True),
    RenderSettingDescriptor("Shading rate (pixels)", "lightspeed:shadingRate", 1.0,
                            rebakes=True),
    RenderSettingDescriptor("Light samples", "lightspeed:lightSamples", 4, rebakes=True),
    RenderSettingDescriptor("Resolution (stage's when unset)", "lightspeed:resolution", None,
                            rebakes=True),
    RenderSettingDescriptor("Editable material parameters", "lightspeed:editable", (),
                            rebakes=True),
    RenderSettingDescriptor("Refinement level to converge at", "lightspeed:refinementLevel",
                            LEVELS[-1]),
    RenderSettingDescriptor("Shadows", "lightspeed:shadows", True),
    RenderSettingDescriptor("Shadows at the coarse level", "lightspeed:coarseShadows", False),
    RenderSettingDescriptor("Shadow map size (cube face texels)", "lightspeed:shadowMapSize",
                            512),
    RenderSettingDescriptor("Light cache", "lightspeed:lightCache", True),
    RenderSettingDescriptor("Budget per execute (ms)", "lightspeed:budgetMs", 16.0),
    RenderSettingDescriptor("OCIO config (OCIO env / built-in when empty)", "ocio:config", ""),
    RenderSettingDescriptor("OCIO display", "ocio:display", ""),
    RenderSettingDescriptor("OCIO view", "ocio:view", ""),
    RenderSettingDescriptor("Bake layer (next to the stage when empty)", "lightspeed:bakeLayer",
                            ""),
    RenderSettingDescriptor("Bake in the background", "lightspeed:bakeInBackground", True),
)
_DESCRIPTORS = {d.key: d for d in SETTING_DESCRIPTORS}


def bake_settings_for(settings: dict[str, Any] | None) -> BakeSettings:
    """The `BakeSettings` render settings ask for (defaults for the rest)."""
    s = {**{d.key: d.default for d in SETTING_DESCRIPTORS}, **(settings or {})}
    resolution = s["lightspeed:resolution"]
    return BakeSettings(resolution=tuple(resolution) if resolution else None,
                        samples=int(s["lightspeed:samples"]),
                        light_samples=int(s["lightspeed:lightSamples"]),
                        shading_rate=float(s["lightspeed:shadingRate"]),
                        editable=tuple(s["lightspeed:editable"]))


class LightspeedRenderDelegate:
    """A render delegate for one shot of one scene delegate; see the module
    docstring.  ``ctx``: a host's current moderngl context (a Qt viewport's);
    by default the preview makes its own headless EGL one."""

    SUPPORTED_RPRIM_TYPES = (MESH,)
    SUPPORTED_SPRIM_TYPES = (CAMERA, MATERIAL, *LIGHT_PRIM_TYPES)
    SUPPORTED_BPRIM_TYPES = ("renderBuffer",)

    def __init__(self, settings: dict[str, Any] | None = None, *, ctx: Any = None,
                 diagnostics: Diagnostics | None = None):
        self.settings = {d.key: d.default for d in SETTING_DESCRIPTORS}
        self.settings_version = 1
        self.ctx = ctx
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.scene_delegate: SceneDelegate | None = None
        self.scene: Scene | None = None
        self.bake: ShotBake | None = None
        self.session = None
        self.stale_reasons: list[str] = ["no bake yet"]
        self.bake_progress: tuple[str, float] = ("", 0.0)
        # The latest (phase, fraction) of a shader compile - installing a
        # bake compiles its programs on the host thread - kept after it ends;
        # None before the first.  ``progress_listener``, when set, hears each
        # report as it comes (on the host thread, inside the blocking compile).
        self.compile_progress: tuple[str, float] | None = None
        self.progress_listener: Callable[[str, float], None] | None = None
        self.paused = self.stopped = False
        self._executor = concurrent.futures.ThreadPoolExecutor(1, "lightspeed-bake")
        self._job: concurrent.futures.Future | None = None
        self._stale_during_job = False
        self._bake_failed = False
        self._force_bake = False
        self._light_ids: dict[str, int] = {}
        self._pending_lights: set[str] = set()
        self._pending_materials: set[str] = set()
        self._pending_settings: set[str] = set()
        self._editable_values: dict[str, Any] = {}
        self._static_aovs: tuple | None = None
        self.stats: dict[str, Any] = {"syncs": 0, "bakes": 0, "bake_seconds": None,
                                      "last_changes": {}}
        for key, value in (settings or {}).items():
            self.set_render_setting(key, value)
        self.settings_version = 1

    # ----------------------------------------------------------- settings
    def get_render_setting_descriptors(self) -> tuple[RenderSettingDescriptor, ...]:
        return SETTING_DESCRIPTORS

    def get_render_setting(self, key: str) -> Any:
        self._descriptor(key)
        return self.settings[key]

    def set_render_setting(self, key: str, value: Any) -> None:
        """Change a setting; settings that shape the bake make it stale."""
        descriptor = self._descriptor(key)
        if key == "lightspeed:refinementLevel" and value not in LEVELS:
            raise LightspeedError(f"{key}: {value!r} is not one of {', '.join(LEVELS)}")
        if isinstance(value, list):
            value = tuple(value)
        if self.settings[key] == value:
            return
        self.settings[key] = value
        self.settings_version += 1
        if descriptor.rebakes:
            self._mark_stale(f"render setting {key} = {value!r}")
        self._pending_settings.add(key)

    def _descriptor(self, key: str) -> RenderSettingDescriptor:
        if key not in _DESCRIPTORS:
            raise LightspeedError(f"{key}: not a Lightspeed render setting (known: "
                                  f"{', '.join(sorted(_DESCRIPTORS))})")
        return _DESCRIPTORS[key]

    def bake_settings(self) -> BakeSettings:
        return bake_settings_for(self.settings)

    # ---------------------------------------------------------------- AOVs
    def get_default_aov_descriptor(self, name: str) -> AovDescriptor:
        if name in DEFAULT_AOVS:
            return DEFAULT_AOVS[name]
        if name.startswith(LIGHT_GROUP_PREFIX):
            return LIGHT_GROUP_AOV
        raise LightspeedError(f"AOV {name!r}: Lightspeed renders {', '.join(DEFAULT_AOVS)} "
                              f"and {LIGHT_GROUP_PREFIX}<light path>")

    def aov_names(self) -> list[str]:
        """Every AOV this shot offers: the defaults and a light group per light."""
        lights = sorted(self.session.scene_lights) if self.session is not None else \
            sorted(self._light_ids)
        return [*DEFAULT_AOVS, UNLIT_AOV, *(light_group_aov(p) for p in lights)]

    # -------------------------------------------------------- render pass
    def create_render_pass(self, scene_delegate: SceneDelegate):
        """The render pass that draws ``scene_delegate`` (one per delegate:
        a second scene delegate needs a second render delegate)."""
        from .render_pass import LightspeedRenderPass

        if self.scene_delegate is not None and self.scene_delegate is not scene_delegate:
            raise LightspeedError("this render delegate already renders another scene delegate")
        self.scene_delegate = scene_delegate
        return LightspeedRenderPass(self, scene_delegate)

    def pause(self) -> bool:
        self.paused = True
        return True

    def resume(self) -> bool:
        self.paused = False
        return True

    def stop(self) -> bool:
        """Stop rendering (a running bake finishes but is not installed
        until `restart`)."""
        self.stopped = True
        return True

    def restart(self) -> bool:
        self.stopped = False
        return True

    def rebake(self) -> None:
        """Bake again even if nothing the bake froze changed (a user's
        re-bake action)."""
        self._force_bake = True
        self._mark_stale("re-bake requested")

    @property
    def is_stale(self) -> bool:
        return bool(self.stale_reasons)

    def get_render_stats(self) -> dict[str, Any]:
        """What the delegate is doing (HdRenderDelegate::GetRenderStats)."""
        state = "baking" if self._job is not None else ("stale" if self.is_stale else "ready")
        return {**self.stats, "bake_state": state, "stale_reasons": list(self.stale_reasons),
                "bake_progress": {"phase": self.bake_progress[0],
                                  "fraction": self.bake_progress[1]},
                "settings_version": self.settings_version, "paused": self.paused,
                "stopped": self.stopped,
                "lights": len(self.session.scene_lights) if self.session is not None else 0,
                "gl_renderer": self.session.graph.renderer if self.session is not None else None}

    # --------------------------------------------------------------- sync
    def sync(self) -> SceneChanges:
        """Hydra's SyncAll: the scene delegate's changes since the last
        sync, sorted into light updates, material updates and staleness."""
        delegate = self._delegate()
        delegate.sync()
        changes = delegate.change_tracker.take()
        if not changes:
            return changes
        self.stats["syncs"] += 1
        self.stats["last_changes"] = {p: DirtyBits(b).name or str(int(b))
                                      for p, b in changes.dirty.items()}
        prims = delegate.prims()
        for prim_id in changes.removed:
            if prim_id in self._light_ids:
                self._pending_lights.add(prim_id)
            else:
                self._mark_stale(f"{prim_id} removed")
        for prim_id, token in changes.inserted.items():
            if token in LIGHT_PRIM_TYPES:
                self._pending_lights.add(prim_id)
            else:
                self._mark_stale(f"{prim_id} ({token}) added")
        for prim_id, bits in changes.dirty.items():
            token = prims.get(prim_id)
            if token in LIGHT_PRIM_TYPES:
                self._pending_lights.add(prim_id)
            elif token == MATERIAL and bits == DirtyBits.DirtyMaterialResource:
                self._pending_materials.add(prim_id)
            else:
                self._mark_stale(f"{prim_id}: {DirtyBits(bits).name or int(bits)}")
        return changes

    def _delegate(self) -> SceneDelegate:
        if self.scene_delegate is None:
            raise LightspeedError("no scene delegate: call create_render_pass first")
        return self.scene_delegate

    def _mark_stale(self, reason: str) -> None:
        self._bake_failed = False  # a new change: worth another try
        if reason not in self.stale_reasons:
            self.stale_reasons.append(reason)
        if self._job is not None:
            self._stale_during_job = True

    def commit_resources(self) -> None:
        """Push what `sync` pulled to the GPU graph: lights re-synced from
        the scene delegate, editable material values, live settings."""
        session, delegate = self.session, self._delegate()
        if session is None:
            return
        prims = delegate.prims()
        for prim_id in sorted(self._pending_lights):
            if prims.get(prim_id) in LIGHT_PRIM_TYPES and delegate.get_visible(prim_id):
                light_id = self._light_ids.setdefault(
                    prim_id, max(self._light_ids.values(), default=0) + 1)
                session.update_light(light_from_delegate(delegate, prim_id, light_id))
            elif prim_id in session.scene_lights:
                session.remove_light(prim_id)
                self._light_ids.pop(prim_id, None)
        self._pending_lights.clear()
        for material in sorted(self._pending_materials):
            self._commit_material(material)
        self._pending_materials.clear()
        self._commit_settings()

    def _commit_material(self, path: str) -> None:
        """A material edit: its editable values re-shade it; anything else
        changes the bake's material hash and makes the bake stale."""
        material = self._delegate().get_material_resource(path)
        globs = self.bake.settings.editable
        if material_input_hash(material, globs, self.scene.stage_path) != \
                self.bake.input_hashes.get(f"material:{path}"):
            self._mark_stale(f"{path}: a static input changed")
            return
        editable = self.session.editable_paths()
        for node in material.nodes.values():
            for shader_input in node.inputs.values():
                param = shader_input.param_path
                if param in editable and self._editable_values.get(param) != shader_input.value:
                    self.session.set(param, shader_input.value)
                    self._editable_values[param] = shader_input.value

    def _commit_settings(self) -> None:
        session = self.session
        for key in sorted(self._pending_settings):
            if key in ("lightspeed:shadows", "lightspeed:coarseShadows"):
                session.set_shadows(bool(self.settings["lightspeed:shadows"]),
                                    bool(self.settings["lightspeed:coarseShadows"]))
            elif key == "lightspeed:shadowMapSize":
                session.graph.set_shadow_map_size(int(self.settings[key]))
        self._pending_settings.clear()

    # --------------------------------------------------------------- bake
    def advance_bake(self) -> None:
        """Start a bake when the shot is stale and none runs; install a
        finished one.  Never waits for a background bake."""
        if self._job is not None and self._job.done():
            job, self._job = self._job, None
            try:
                scene, bake, seconds = job.result()
            except Exception as exc:
                # Raised once, named; tried again only after the next change.
                self._bake_failed = True
                self.stats["bake_error"] = str(exc)
                raise
            self.stats["bakes"] += 1
            self.stats["bake_seconds"] = seconds
            if not self.stopped:
                self._install(scene, bake)
            if not self._stale_during_job:
                self.stale_reasons = []
            self._stale_during_job = False
        if self._job is None and self.is_stale and not self.stopped and not self._bake_failed:
            self._start_bake()

    def _start_bake(self) -> None:
        delegate = self._delegate()
        if self.bake is not None:
            delegate.resync()  # the snapshot of what the bake freezes, fresh
        scene = scene_from_delegate(delegate, self._light_ids)
        settings = self.bake_settings()
        hashes = scene_input_hashes(scene, settings, settings.editable)
        forced, self._force_bake = self._force_bake, False
        if self.bake is not None and self.bake.input_hashes == hashes and not forced:
            self.stale_reasons = []  # e.g. an edit undone: the bake holds
            self._install_lights(scene)
            return
        layer = self._bake_layer()
        if layer is not None and not forced:
            fresh = self._fresh_bake(layer, scene, settings, hashes)
            if fresh is not None:
                self.stale_reasons = []
                self._install(scene, fresh)
                return
        self._stale_during_job = False
        # This bake's progress from its first report on, not the last bake's
        # end ("visibility 100%") until then.
        self.bake_progress = ("starting", 0.0)
        work = lambda: self._bake(scene, settings, hashes, layer)  # noqa: E731
        if self.settings["lightspeed:bakeInBackground"]:
            self._job = self._executor.submit(work)
        else:
            self._job = concurrent.futures.Future()
            try:
                self._job.set_result(work())
            except Exception as exc:  # re-raised, named, by advance_bake
                self._job.set_exception(exc)
            self.advance_bake()

    def _bake_layer(self) -> str | None:
        from lightspeed.bake.bake_assets import bake_layer_path

        layer = self.settings["lightspeed:bakeLayer"]
        if layer:
            return str(layer)
        identifier = self._delegate().identifier
        return bake_layer_path(identifier) if os.path.isfile(identifier) else None

    def _fresh_bake(self, layer: str, scene: Scene, settings: BakeSettings,
                    hashes: dict[str, str]) -> ShotBake | None:
        from lightspeed.bake.bake_assets import load_fresh_bake
        from lightspeed.bake.bake_pipeline import bake_name

        name = bake_name(scene, settings,
                         settings.resolution or scene.render_settings.resolution)
        # The bake found fresh is the bake opened (one read of the layer);
        # a stale, corrupt or edited one is baked again.
        bake, status = load_fresh_bake(layer, name, hashes)
        if bake is None and status.problem:
            self.diagnostics.warn("stale-bake", name, f"{status.problem}; re-baking")
        return bake

    def _bake(self, scene: Scene, settings: BakeSettings, hashes: dict[str, str],
              layer: str | None) -> tuple[Scene, ShotBake, float]:
        """The bake job (CPU only - no GL, no USD: safe off the main thread)."""
        from lightspeed.bake.bake_assets import write_bake
        from lightspeed.bake.bake_pipeline import bake_shot

        clock = time.perf_counter()

        def progress(phase: str, fraction: float) -> None:
            self.bake_progress = (phase, float(fraction))

        bake, _ = bake_shot(scene, settings, self.diagnostics, progress)
        bake.input_hashes = hashes
        if layer is not None:
            write_bake(bake, layer)
        return scene, bake, time.perf_counter() - clock

    def _install(self, scene: Scene, bake: ShotBake) -> None:
        """Open the preview of a new bake (on the host's thread: GL)."""
        from .preview_session import PreviewSession

        if self.session is not None:
            self.session.release()
            self.session = None
        self.scene, self.bake, self._static_aovs = scene, bake, None

        def compile_progress(phase: str, fraction: float) -> None:
            self.compile_progress = (phase, float(fraction))
            if self.progress_listener is not None:
                self.progress_listener(phase, float(fraction))

        self.session = PreviewSession(
            scene, bake, ctx=self.ctx, diagnostics=self.diagnostics,
            shadows=bool(self.settings["lightspeed:shadows"]),
            coarse_shadows=bool(self.settings["lightspeed:coarseShadows"]),
            progress=compile_progress)
        self._light_ids = {li.path: li.light_id for li in scene.lights}
        self._editable_values = {inp.param_path: inp.value for m in scene.materials.values()
                                 for node in m.nodes.values() for inp in node.inputs.values()
                                 if inp.param_path in self.session.editable_paths()}
        self._pending_settings.add("lightspeed:shadowMapSize")
        self._install_lights(scene)

    def _install_lights(self, scene: Scene) -> None:
        """Every light's state re-pulled: edits made while a bake ran."""
        delegate = self._delegate()
        prims = delegate.prims()
        self._pending_lights |= {p for p, t in prims.items() if t in LIGHT_PRIM_TYPES}
        self._pending_lights |= set(self.session.scene_lights)
        for material in scene.materials:
            self._pending_materials.add(material)
        self.commit_resources()

    # ------------------------------------------------------------ images
    def render_frame(self):
        """One bounded step of refinement (the render pass's work)."""
        last = self.settings["lightspeed:refinementLevel"]
        if not self.settings["lightspeed:lightCache"]:
            from lightspeed.graph.preview_graph import ProgressiveFrame

            clock = time.perf_counter()
            image = self.session.render_uncached(last)
            return ProgressiveFrame(image, last, True, {last: time.perf_counter() - clock})
        return self.session.render(float(self.settings["lightspeed:budgetMs"]), last)

    def static_aovs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._static_aovs is None:
            self._static_aovs = self.session.static_aovs()
        return self._static_aovs

    def light_group_images(self, level: str) -> dict[str, np.ndarray]:
        groups = self.session.render_light_groups(level)
        return {UNLIT_AOV if key == UNLIT_GROUP else light_group_aov(key): image
                for key, image in groups.items()}

    def display_image(self, level: str | None = None) -> np.ndarray:
        """The image through the OCIO display/view of the settings (uint8)."""
        level = level or self.settings["lightspeed:refinementLevel"]
        s = self.settings
        return self.session.display_image(level, config_path=s["ocio:config"] or None,
                                          display=s["ocio:display"] or None,
                                          view=s["ocio:view"] or None)

    # ----------------------------------------------------------- lifetime
    def release(self) -> None:
        self._executor.shutdown(wait=True)
        if self.session is not None:
            self.session.release()
            self.session = None

    def __enter__(self) -> "LightspeedRenderDelegate":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

