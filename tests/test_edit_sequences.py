"""Any sequence of light edits leaves the preview equal to a fresh session of
the edited stage (the promise of paper chapter 1; docs/architecture.md section 5's
oracle for the light cache).

A hypothesis state machine edits a real USD stage the ways a lighting
artist does - add, remove, move, rename, mute, solo, re-link lights and
edit every input a light has - and after every step compares each
refinement level of the long-lived preview with a session opened afresh on
the stage as it now is, over the same bake.  It runs twice: through
`PreviewSession`'s calls (a host driving the session directly) and through
the render delegate (`attr.Set()` -> `Usd.Notice` -> dirty bits -> sync).

The fresh session shares no state with the edited one - no light cache,
no shadow maps, no light indices - so any ordering or caching assumption
shows up as a difference.  Before light samples were seeded by the light's
path, removing a light that preceded others re-seeded the later ones in the
fresh session only: a 0.75% mean difference after four edits.

Tolerance: the light cache's stated bound (graph/preview_graph.py) - each
radiance texel within ``DRIFT_RELATIVE`` of itself plus ``DRIFT_ABSOLUTE``
of the brightest texel - carried through the resolve, whose weights are
non-negative (a pixel is a weighted sum of texels, so the relative part
stays relative and the absolute part is at most the brightest texel times
the exposure); plus float32 rounding of both sides' sums in different
orders, (lights + 2) ulps of the value each.
"""
from __future__ import annotations

import shutil
import time
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, settings, strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, \
    rule, run_state_machine_as_test
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.light_sync import sync_light
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
from lightspeed.delegate.render_pass import AovBinding
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate
from lightspeed.graph.preview_graph import DRIFT_ABSOLUTE, DRIFT_RELATIVE
from lightspeed.graph.refinement import LEVELS
from lightspeed.specialize.diagnostics import Diagnostics

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    preview_material

RESOLUTION = (24, 16)
FLOAT32_EPS = float(np.finfo(np.float32).eps)
MESHES = ("/World/Ground", "/World/Ball")
KINDS = ("sphere", "rect", "disk", "distant", "cylinder", "dome")

# Every input a light of each kind has that an artist edits, with the
# range the machine draws from (UsdLux names; shaping only where applied).
COMMON = {"intensity": ("float", 0.0, 12.0), "exposure": ("float", -2.0, 2.0),
          "color": ("color", 0.1, 1.0), "enableColorTemperature": ("bool",),
          "colorTemperature": ("float", 2500.0, 9000.0), "normalize": ("bool",),
          "diffuse": ("float", 0.0, 2.0), "specular": ("float", 0.0, 2.0),
          "shadow:enable": ("bool",), "shadow:color": ("color", 0.0, 0.5)}
BY_KIND = {"sphere": {"radius": ("float", 0.02, 0.6), "treatAsPoint": ("bool",)},
           "rect": {"width": ("float", 0.1, 1.5), "height": ("float", 0.1, 1.5)},
           "disk": {"radius": ("float", 0.05, 0.8)},
           "cylinder": {"length": ("float", 0.1, 1.5), "radius": ("float", 0.02, 0.3),
                        "treatAsLine": ("bool",)},
           "distant": {"angle": ("float", 0.0, 8.0), "intensity": ("float", 0.0, 3.0)},
           "dome": {"intensity": ("float", 0.0, 0.6)}}
SHAPING = {"shaping:cone:angle": ("float", 5.0, 90.0), "shaping:cone:softness": ("float", 0.0, 1.0),
           "shaping:focus": ("float", 0.0, 4.0), "shaping:focusTint": ("color", 0.0, 1.0)}
NON_INPUTS = ("treatAsPoint", "treatAsLine")


def build_shot(path) -> None:
    """A ball on a ground plane, seen in perspective, under four lights (a
    shaped sphere, a rect, a distant light and a disk)."""
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RESOLUTION, height=6.0, projection="perspective")
    add_quad(stage, MESHES[0], 2.5, material=lambert_material(stage, "/World/Looks/Ground"))
    ball = UsdGeom.Sphere.Define(stage, MESHES[1])
    ball.CreateRadiusAttr(0.6)
    ball.AddTranslateOp().Set(Gf.Vec3d(0.3, -0.2, 0.6))
    UsdShade.MaterialBindingAPI.Apply(ball.GetPrim()).Bind(preview_material(
        stage, "/World/Looks/Ball", diffuseColor=(0.7, 0.3, 0.2), roughness=0.3))
    add_light(stage, "sphere", "/World/Lights/Key", translate=(1.5, 1.0, 3.0), intensity=6.0,
              radius=0.3, shaping__cone__angle=50.0, shaping__cone__softness=0.2)
    add_light(stage, "rect", "/World/Lights/Fill", translate=(-1.5, 0.5, 2.5),
              rotate_xyz=(-15.0, -25.0, 0.0), intensity=3.0, width=0.8, height=0.5)
    add_light(stage, "distant", "/World/Lights/Sun", rotate_xyz=(25.0, 15.0, 0.0),
              intensity=0.8, angle=3.0)
    add_light(stage, "disk", "/World/Lights/Rim", translate=(0.0, -2.0, 1.5),
              rotate_xyz=(-60.0, 0.0, 0.0), intensity=4.0, radius=0.3)
    stage.GetRootLayer().Save()


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """The shot on disk and its bake (lights are not in a bake: one bake
    serves every edit sequence)."""
    directory = tmp_path_factory.mktemp("edit_sequences")
    path = directory / "shot.usda"
    build_shot(path)
    scene = sync_stage(str(path))
    bake, _ = bake_shot(scene, BakeSettings(samples=1, shading_rate=1.0, light_samples=2))
    return path, scene, bake


def within_cache_bound(edited: np.ndarray, fresh_session: PreviewSession, level: str,
                       what: str) -> None:
    """``edited`` equals the fresh session's ``level`` within the light
    cache's bound (module docstring)."""
    fresh = fresh_session.render_level(level)
    graph = fresh_session.graph
    with graph.ctx:  # the fresh session's own context, whichever is current
        total = np.frombuffer(graph.levels[level].cache.total.read(), np.float32)
    brightest = float(np.abs(total).max()) * graph.exposure if total.size else 0.0
    lights = len(fresh_session.scene_lights)
    allowed = (DRIFT_RELATIVE + 2.0 * (lights + 2) * FLOAT32_EPS) * np.abs(fresh) \
        + DRIFT_ABSOLUTE * brightest + 1e-30
    excess = np.abs(edited - fresh) - allowed
    if excess.max() > 0.0:
        y, x, c = np.unravel_index(int(np.argmax(excess)), excess.shape)
        raise AssertionError(
            f"{what}: level {level} differs from a fresh session at pixel ({x}, {y}) channel "
            f"{c}: {edited[y, x, c]!r} against {fresh[y, x, c]!r} (allowed {allowed[y, x, c]:.3g};"
            f" mean difference {np.abs(edited - fresh).mean():.3g})")


@dataclass
class Edit:
    """One step, as the machine's log shows it on a failure."""

    rule: str
    light: str
    detail: str = ""


class LightEditSequence(RuleBasedStateMachine):
    """The edits, made on the USD stage; `applied` tells the preview under
    test (a subclass: the session directly, or the render delegate)."""

    shot = None  # (path, scene, bake), set by the test

    def __init__(self):
        super().__init__()
        path, self.scene, self.bake = self.shot
        self.stage = Usd.Stage.Open(str(path))
        self.stage.SetEditTarget(self.stage.GetSessionLayer())  # the shot file stays as baked
        self.log: list[Edit] = []
        self.counter = 0
        self.muted: set[str] = set()

    # ------------------------------------------------------- stage state
    def live_lights(self) -> list[str]:
        return sorted(str(p.GetPath()) for p in self.stage.Traverse()
                      if p.HasAPI(UsdLux.LightAPI) and str(p.GetPath()) not in self.muted)

    def all_lights(self) -> list[str]:
        return sorted(str(p.GetPath()) for p in self.stage.Traverse()
                      if p.HasAPI(UsdLux.LightAPI))

    def light_record(self, path: str):
        return sync_light(self.stage.GetPrimAtPath(path), 1, self.scene.frame,
                          list(self.scene.link_paths), self.scene.up_axis, Diagnostics())

    def kind(self, path: str) -> str:
        return self.light_record(path).type

    # ------------------------------------------------------------ rules
    @rule(kind=st.sampled_from(KINDS), data=st.data())
    def add(self, kind, data):
        if kind == "dome" and any(self.kind(p) == "dome" for p in self.all_lights()):
            kind = "sphere"  # one dome a shot
        self.counter += 1
        path = f"/World/Lights/Added{self.counter}"
        position = data.draw(st.tuples(*[st.floats(-2.0, 2.0)] * 2, st.floats(0.8, 3.5)))
        inputs = {"intensity": data.draw(st.floats(0.5, 8.0))}
        if kind == "dome":
            inputs = {"intensity": 0.3}
        elif kind == "distant":
            inputs = {"intensity": 0.5, "angle": 2.0}
        rotate = (data.draw(st.floats(-40.0, 40.0)), data.draw(st.floats(-40.0, 40.0)), 0.0)
        light = add_light(self.stage, kind, path, translate=position, rotate_xyz=rotate,
                          **inputs)
        UsdLux.ShadowAPI.Apply(light.GetPrim())
        self.log.append(Edit("add", path, kind))
        self.applied("add", path)

    @precondition(lambda self: len(self.live_lights()) > 1)
    @rule(data=st.data())
    def remove(self, data):
        path = data.draw(st.sampled_from(self.all_lights()))
        if self.stage.GetRootLayer().GetPrimAtPath(path) is None:
            self.stage.RemovePrim(path)  # a light of this session: deleted
        else:
            self.stage.GetPrimAtPath(path).SetActive(False)  # the shot's: deactivated
        self.muted.discard(path)
        self.log.append(Edit("remove", path))
        self.applied("remove", path)

    @precondition(lambda self: self.live_lights())
    @rule(data=st.data())
    def move(self, data):
        path = data.draw(st.sampled_from(self.live_lights()))
        xf = UsdGeom.Xformable(self.stage.GetPrimAtPath(path))
        op = next(o for o in xf.GetOrderedXformOps() if o.GetOpType() == UsdGeom.XformOp.TypeTranslate)
        position = data.draw(st.tuples(*[st.floats(-2.0, 2.0)] * 2, st.floats(0.8, 3.5)))
        op.Set(Gf.Vec3d(*position))
        self.log.append(Edit("move", path, str(position)))
        self.applied("move", path)

    @precondition(lambda self: self.live_lights())
    @rule(data=st.data())
    def edit_input(self, data):
        path = data.draw(st.sampled_from(self.live_lights()))
        prim = self.stage.GetPrimAtPath(path)
        kind = self.kind(path)
        table = {**COMMON, **BY_KIND[kind], **(SHAPING if prim.HasAPI(UsdLux.ShapingAPI) else {})}
        name = data.draw(st.sampled_from(sorted(table)))
        spec = table[name]
        if spec[0] == "bool":
            value = data.draw(st.booleans())
        elif spec[0] == "color":
            value = Gf.Vec3f(*data.draw(st.tuples(*[st.floats(spec[1], spec[2])] * 3)))
        else:
            value = data.draw(st.floats(spec[1], spec[2]))
        attr_name = name if name in NON_INPUTS else f"inputs:{name}"
        attr = prim.GetAttribute(attr_name)
        if not attr:
            sdf_type = {"bool": Sdf.ValueTypeNames.Bool, "color": Sdf.ValueTypeNames.Color3f,
                        "float": Sdf.ValueTypeNames.Float}[spec[0]]
            attr = prim.CreateAttribute(attr_name, sdf_type)
        attr.Set(value)
        self.log.append(Edit("edit", str(attr.GetPath()), repr(value)))
        self.applied("edit", path, str(attr.GetPath()), attr.Get())

    @precondition(lambda self: len(self.live_lights()) > 1)
    @rule(data=st.data())
    def mute(self, data):
        path = data.draw(st.sampled_from(self.live_lights()))
        UsdGeom.Imageable(self.stage.GetPrimAtPath(path)).MakeInvisible()
        self.muted.add(path)
        self.log.append(Edit("mute", path))
        self.applied("mute", path)

    @precondition(lambda self: self.muted)
    @rule(data=st.data())
    def unmute(self, data):
        path = data.draw(st.sampled_from(sorted(self.muted)))
        UsdGeom.Imageable(self.stage.GetPrimAtPath(path)).MakeVisible()
        self.muted.discard(path)
        self.log.append(Edit("unmute", path))
        self.applied("unmute", path)

    @precondition(lambda self: len(self.live_lights()) > 1)
    @rule(data=st.data())
    def solo(self, data):
        """Every light but one muted (a light editor's solo)."""
        path = data.draw(st.sampled_from(self.live_lights()))
        others = [p for p in self.live_lights() if p != path]
        with Sdf.ChangeBlock():
            for other in others:
                UsdGeom.Imageable(self.stage.GetPrimAtPath(other)).MakeInvisible()
        self.muted.update(others)
        self.log.append(Edit("solo", path))
        self.applied("solo", path, others)

    @precondition(lambda self: self.live_lights())
    @rule(data=st.data(), which=st.sampled_from(("lightLink", "shadowLink")),
          how=st.sampled_from(("exclude", "only", "all")))
    def relink(self, data, which, how):
        """A light's light- or shadow-link collection changed: one mesh
        excluded, only one mesh included, or back to everything."""
        path = data.draw(st.sampled_from(self.live_lights()))
        mesh = data.draw(st.sampled_from(MESHES))
        api = UsdLux.LightAPI(self.stage.GetPrimAtPath(path))
        collection = api.GetLightLinkCollectionAPI() if which == "lightLink" else \
            api.GetShadowLinkCollectionAPI()
        with Sdf.ChangeBlock():
            collection.CreateIncludeRootAttr().Set(how != "only")
            collection.CreateIncludesRel().SetTargets([mesh] if how == "only" else [])
            collection.CreateExcludesRel().SetTargets([mesh] if how == "exclude" else [])
        self.log.append(Edit("relink", path, f"{which} {how} {mesh}"))
        self.applied("relink", path)

    @precondition(lambda self: self.all_lights())
    @rule(data=st.data())
    def rename(self, data):
        path = data.draw(st.sampled_from(self.all_lights()))
        self.counter += 1
        new_path = f"/World/Lights/Renamed{self.counter}"
        layer = self.stage.GetSessionLayer()
        with Sdf.ChangeBlock():
            # The prim is defined by the shot and overridden in the session
            # layer: move it by defining the new one from the composed
            # prim and deactivating the old, as a host's rename does across
            # layers it may not write.
            source = self.stage.GetPrimAtPath(path)
            Sdf.CreatePrimInLayer(layer, new_path)
            flat = Usd.Stage.Open(self.stage.Flatten())
            Sdf.CopySpec(flat.GetRootLayer(), path, layer, new_path)
            layer.GetPrimAtPath(new_path).specifier = Sdf.SpecifierDef
            source.SetActive(False)
        if path in self.muted:
            self.muted.discard(path)
            self.muted.add(new_path)
        self.log.append(Edit("rename", path, new_path))
        self.applied("rename", path, new_path)

    # ---------------------------------------------------------- checking
    def applied(self, rule: str, path: str, *args) -> None:
        raise NotImplementedError

    def edited_levels(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    @invariant()
    def equals_a_fresh_session_of_the_stage(self):
        if not hasattr(self, "preview_bake"):
            return
        images = self.edited_levels()
        scene = sync_stage(self.stage)
        steps = "; ".join(f"{e.rule} {e.light} {e.detail}".strip() for e in self.log)
        assert sorted(li.path for li in scene.lights) == sorted(self.preview_lights()), steps
        with PreviewSession(scene, self.preview_bake, shadows=True) as fresh:
            for level in LEVELS:
                within_cache_bound(images[level], fresh, level, f"after: {steps}")


class EditsThroughTheSession(LightEditSequence):
    """The preview driven by `PreviewSession`'s own calls."""

    @initialize()
    def open_session(self):
        self.preview_bake = self.bake
        self.session = PreviewSession(self.scene, self.bake, shadows=True)

    def applied(self, rule: str, path: str, *args) -> None:
        s = self.session
        if rule in ("add", "unmute"):
            s.add_light(self.light_record(path))
        elif rule in ("remove", "mute"):
            if path in s.scene_lights:  # a muted light is out of the preview already
                s.remove_light(path)
        elif rule == "move":
            s.set_light_transform(path, self.light_record(path).transform)
        elif rule == "edit":
            attribute, value = args
            s.set(attribute, tuple(value) if isinstance(value, Gf.Vec3f) else value)
        elif rule == "solo":
            for other in args[0]:
                s.remove_light(other)
        elif rule == "relink":
            s.update_light(self.light_record(path))
        elif rule == "rename":
            if path in s.scene_lights:
                s.remove_light(path)
                s.add_light(self.light_record(args[0]))
        else:
            raise AssertionError(rule)
        s.render_level(LEVELS[0])  # a host shows the coarse image between edits

    def preview_lights(self) -> list[str]:
        return list(self.session.scene_lights)

    def edited_levels(self) -> dict[str, np.ndarray]:
        return {level: self.session.render_level(level) for level in LEVELS}

    def teardown(self):
        if hasattr(self, "session"):
            self.session.release()


class EditsThroughTheRenderDelegate(LightEditSequence):
    """The preview driven as a Hydra host drives it: USD edits, notices,
    dirty bits, `execute` until converged."""

    @initialize()
    def open_delegate(self):
        self.scene_delegate = UsdSceneDelegate(self.stage)
        self.delegate = LightspeedRenderDelegate({"lightspeed:samples": 1,
                                                  "lightspeed:shadingRate": 1.0,
                                                  "lightspeed:lightSamples": 2,
                                                  "lightspeed:bakeInBackground": False})
        self.render_pass = self.delegate.create_render_pass(self.scene_delegate)
        self.color = RenderBuffer(COLOR)
        self.bindings = [AovBinding(COLOR, self.color)]
        self.converge()
        self.preview_bake = self.delegate.bake
        self.baked_once = self.delegate.stats["bakes"]

    def converge(self) -> None:
        start = time.perf_counter()
        while True:
            self.render_pass.execute(self.bindings)
            if self.render_pass.is_converged():
                return
            assert time.perf_counter() - start < 300.0, "did not converge"

    def applied(self, rule: str, path: str, *args) -> None:
        self.render_pass.execute(self.bindings)  # the coarse image of the edit

    def preview_lights(self) -> list[str]:
        return list(self.delegate.session.scene_lights)

    def edited_levels(self) -> dict[str, np.ndarray]:
        self.converge()
        # A light edit never re-bakes: the bake is the one the fresh session opens.
        assert self.delegate.bake is self.preview_bake
        assert self.delegate.stats["bakes"] == self.baked_once
        images = {level: self.delegate.session.render_level(level) for level in LEVELS}
        np.testing.assert_array_equal(self.color.resolve(), images[LEVELS[-1]])
        return images

    def teardown(self):
        if hasattr(self, "delegate"):
            self.scene_delegate.close()
            self.delegate.release()


# Few, long sequences: each step opens a fresh session (shaders compiled,
# shadow maps rendered, four levels resolved), about a second here.
SEQUENCES = settings(max_examples=8, stateful_step_count=16, deadline=None,
                     suppress_health_check=[HealthCheck.too_slow,
                                            HealthCheck.filter_too_much])


def test_any_light_edit_sequence_through_the_session_equals_a_fresh_session(shot):
    EditsThroughTheSession.shot = shot
    run_state_machine_as_test(EditsThroughTheSession, settings=SEQUENCES)


def test_any_light_edit_sequence_through_the_render_delegate_equals_a_fresh_session(
        shot, tmp_path):
    # The delegate bakes next to its stage: a copy of the shot of its own.
    path = tmp_path / "shot.usda"
    shutil.copy(shot[0], path)
    EditsThroughTheRenderDelegate.shot = (path, *shot[1:])
    run_state_machine_as_test(EditsThroughTheRenderDelegate, settings=SEQUENCES)


def test_removing_the_first_light_after_adding_two_keeps_the_later_lights_samples(shot):
    """The sequence the defect was found with: add A, move A, add B, remove
    the stage's first light - then the converged preview is the fresh one."""
    path, scene, bake = shot
    stage = Usd.Stage.Open(str(path))
    stage.SetEditTarget(stage.GetSessionLayer())
    with PreviewSession(scene, bake, shadows=True) as session:
        session.render_level(LEVELS[-1])

        def record(light_path):
            return sync_light(stage.GetPrimAtPath(light_path), 1, scene.frame,
                              list(scene.link_paths), scene.up_axis, Diagnostics())

        add_light(stage, "sphere", "/World/Lights/A", translate=(0.5, 0.5, 2.0), intensity=5.0,
                  radius=0.2)
        session.add_light(record("/World/Lights/A"))
        UsdGeom.Xformable(stage.GetPrimAtPath("/World/Lights/A")).GetOrderedXformOps()[0].Set(
            Gf.Vec3d(-0.5, 0.8, 2.2))
        session.set_light_transform("/World/Lights/A", record("/World/Lights/A").transform)
        add_light(stage, "rect", "/World/Lights/B", translate=(-0.5, 0.5, 2.0), intensity=5.0,
                  width=0.5, height=0.5)
        session.add_light(record("/World/Lights/B"))
        first = scene.lights[0].path
        stage.GetPrimAtPath(first).SetActive(False)
        session.remove_light(first)
        with PreviewSession(sync_stage(stage), bake, shadows=True) as fresh:
            for level in LEVELS:
                within_cache_bound(session.render_level(level), fresh, level,
                                   "add A, move A, add B, remove the first light")
