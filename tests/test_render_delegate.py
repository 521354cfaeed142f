"""The render delegate driven as a Hydra host drives it (docs/architecture.md 3.7).

A scripted host session on the demo stage: edits made with the plain Usd API
(`attr.Set()`, new prims, deactivation, `Sdf.ChangeBlock`) reach the preview
through `Usd.Notice` -> dirty bits -> sync -> the graph, re-shading only what
they touch; a mesh edit makes the bake stale and re-bakes it, and a stale
image is never converged.  The AOVs: light groups sum to the colour, primId
is the reference renderer's prim id.
"""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.delegate.change_tracking import DirtyBits
from lightspeed.delegate.light_sync import sync_light
from lightspeed.delegate.render_buffer import COLOR, DEFAULT_AOVS, PRIM_ID, UNLIT_AOV, \
    RenderBuffer, light_group_aov
from lightspeed.delegate.render_delegate import SETTING_DESCRIPTORS, LightspeedRenderDelegate
from lightspeed.delegate.render_pass import AovBinding
from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate
from lightspeed.demo_stage import build_demo_stage
from lightspeed.graph.refinement import LEVELS
from lightspeed.stage_render_testing import read_exr_rgba
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

RESOLUTION = (64, 36)
KEY, FILL, SUN = "/World/Lights/Key", "/World/Lights/Fill", "/World/Lights/Sun"
ATOL = 2e-5


def converge(host, bindings=None, limit_s=600.0) -> int:
    """Execute until converged, as a host's redraw loop would; returns the
    number of executions."""
    bindings = bindings if bindings is not None else host.bindings
    start, count = time.perf_counter(), 0
    while True:
        host.render_pass.execute(bindings)
        count += 1
        if host.render_pass.is_converged():
            return count
        if host.delegate.session is None or host.delegate.get_render_stats()["bake_state"] \
                == "baking":
            time.sleep(0.02)
        assert time.perf_counter() - start < limit_s, "did not converge"


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    stage = Usd.Stage.Open(str(build_demo_stage(tmp_path_factory.mktemp("demo"))))
    scene_delegate = UsdSceneDelegate(stage, resolution=RESOLUTION)
    delegate = LightspeedRenderDelegate({"lightspeed:samples": 1,
                                         "lightspeed:resolution": RESOLUTION})
    render_pass = delegate.create_render_pass(scene_delegate)
    color = RenderBuffer(COLOR)
    ns = SimpleNamespace(stage=stage, scene_delegate=scene_delegate, delegate=delegate,
                         render_pass=render_pass, color=color,
                         bindings=[AovBinding(COLOR, color)])
    converge(ns)
    yield ns
    scene_delegate.close()
    delegate.release()


def attr(host, path):
    return host.stage.GetAttributeAtPath(path)


def edited_lights(host) -> set[str]:
    return {light for _, _, light in host.delegate.session.graph.reshaded if light != "ambient"}


def edit_and_check(host, apply, light, bits=None):
    """``apply`` an edit through the Usd API; the next execution shows a
    changed image, only ``light`` is re-shaded, and the converged image is
    what shading everything afresh gives."""
    before = host.color.resolve()
    host.delegate.session.graph.reshaded.clear()
    apply()
    host.render_pass.execute(host.bindings)
    assert host.render_pass.level == LEVELS[0] or host.render_pass.level in LEVELS
    assert not np.allclose(host.color.resolve(), before)
    if bits is not None:  # the dirty bits the notice became: that light's only
        assert host.delegate.stats["last_changes"] == {light: bits}
    converge(host)
    assert edited_lights(host) == {light}
    _, previewed = host.delegate.session.scene_lights[light]
    scene = host.scene_delegate.scene
    synced = sync_light(host.stage.GetPrimAtPath(light), previewed.light_id, scene.frame,
                        list(scene.link_paths), scene.up_axis, Diagnostics())
    assert previewed.params == synced.params  # only the edited input re-read, correctly
    np.testing.assert_array_equal(previewed.transform, synced.transform)
    fresh = host.delegate.session.graph.render_uncached(LEVELS[-1])
    np.testing.assert_allclose(host.color.resolve(), fresh, atol=ATOL)


def test_the_delegate_says_what_it_renders_and_offers():
    delegate = LightspeedRenderDelegate()
    try:
        assert delegate.SUPPORTED_RPRIM_TYPES == ("mesh",)
        assert {"sphereLight", "rectLight", "diskLight", "distantLight", "domeLight",
                "cylinderLight", "camera", "material"} == set(delegate.SUPPORTED_SPRIM_TYPES)
        keys = {d.key for d in delegate.get_render_setting_descriptors()}
        for wanted in ("lightspeed:samples", "lightspeed:shadingRate", "lightspeed:shadows",
                       "lightspeed:refinementLevel", "lightspeed:shadowMapSize",
                       "lightspeed:lightCache", "ocio:display", "ocio:view",
                       "lightspeed:budgetMs"):
            assert wanted in keys
        assert all(delegate.get_render_setting(d.key) == d.default for d in SETTING_DESCRIPTORS)
        version = delegate.settings_version
        delegate.set_render_setting("lightspeed:budgetMs", 33.0)
        delegate.set_render_setting("lightspeed:budgetMs", 33.0)  # no change, no new version
        assert delegate.settings_version == version + 1
        with pytest.raises(LightspeedError, match="lightspeed:nope"):
            delegate.set_render_setting("lightspeed:nope", 1)
        with pytest.raises(LightspeedError, match="sideways"):
            delegate.set_render_setting("lightspeed:refinementLevel", "sideways")
        assert delegate.get_default_aov_descriptor(PRIM_ID).format == "int32"
        assert delegate.get_default_aov_descriptor(light_group_aov(KEY)).components == 4
        assert set(DEFAULT_AOVS) == {"color", "depth", "primId", "normal"}
        with pytest.raises(LightspeedError, match="'albedo'"):
            delegate.get_default_aov_descriptor("albedo")
    finally:
        delegate.release()


def test_the_first_image_comes_from_a_bake_made_for_the_host(host):
    stats = host.delegate.get_render_stats()
    assert stats["bake_state"] == "ready" and stats["bakes"] == 1
    assert host.color.resolve().shape == (RESOLUTION[1], RESOLUTION[0], 4)
    assert host.color.converged and host.color.level == LEVELS[-1]
    assert set(host.delegate.session.scene_lights) >= {KEY, FILL, SUN}


def test_a_light_intensity_set_through_usd_reshades_that_light(host):
    intensity = attr(host, f"{KEY}.inputs:intensity")
    edit_and_check(host, lambda: intensity.Set(intensity.Get() * 2.0), KEY, "DirtyParams")


def test_a_light_colour_set_through_usd_reshades_that_light(host):
    edit_and_check(host, lambda: attr(host, f"{FILL}.inputs:color").Set(Gf.Vec3f(0.2, 0.4, 1.0)),
                   FILL)


def test_a_light_moved_through_usd_reshades_that_light(host):
    op = next(o for o in UsdGeom.Xformable(host.stage.GetPrimAtPath(FILL)).GetOrderedXformOps()
              if o.GetOpType() == UsdGeom.XformOp.TypeTranslate)
    edit_and_check(host, lambda: op.Set(op.Get() + Gf.Vec3d(-1.0, 0.3, 0.5)), FILL,
                   "DirtyTransform")
    assert host.scene_delegate.change_tracker.version > 0


def test_a_cone_angle_set_through_usd_reshades_that_light(host):
    cone = attr(host, f"{KEY}.inputs:shaping:cone:angle")
    edit_and_check(host, lambda: cone.Set(15.0), KEY)


def test_a_shadow_input_is_a_shadow_param_edit(host):
    host.delegate.session.graph.reshaded.clear()
    attr(host, f"{KEY}.inputs:shadow:color").Set(Gf.Vec3f(0.3, 0.0, 0.0))
    host.scene_delegate.sync()
    assert host.scene_delegate.change_tracker._changes.dirty[KEY] == DirtyBits.DirtyShadowParams
    converge(host)
    assert edited_lights(host) == {KEY}


def test_a_light_link_edit_is_a_collection_edit_of_that_light(host):
    wall = host.delegate.scene.mesh_by_path("/World/Room/BackWall").prim_id
    link = UsdLux.LightAPI(host.stage.GetPrimAtPath(FILL)).GetLightLinkCollectionAPI()
    edit_and_check(host, lambda: link.ExcludePath("/World/Room/BackWall"), FILL,
                   "DirtyCollection")
    _, light = host.delegate.session.scene_lights[FILL]
    assert not light.light_link[wall] and light.light_link.sum() > 1


def test_a_new_light_prim_joins_and_a_deactivated_one_leaves(host):
    before = host.color.resolve()[..., :3].mean()
    lamp = UsdLux.SphereLight.Define(host.stage, "/World/Lights/Added")
    lamp.CreateIntensityAttr(40.0)
    lamp.CreateRadiusAttr(0.2)
    lamp.AddTranslateOp().Set(Gf.Vec3d(0.0, 2.0, 1.0))
    converge(host)
    assert "/World/Lights/Added" in host.delegate.session.scene_lights
    brighter = host.color.resolve()[..., :3].mean()
    assert brighter > before
    host.stage.GetPrimAtPath("/World/Lights/Added").SetActive(False)
    converge(host)
    assert "/World/Lights/Added" not in host.delegate.session.scene_lights
    np.testing.assert_allclose(host.color.resolve()[..., :3].mean(), before, rtol=1e-4)
    assert host.delegate.get_render_stats()["bakes"] == 1  # lights never re-bake


def test_a_change_block_of_many_edits_is_one_sync_and_one_reexecution(host):
    syncs = host.delegate.stats["syncs"]
    host.delegate.session.graph.reshaded.clear()
    with Sdf.ChangeBlock():
        for i, light in enumerate((KEY, FILL, SUN)):
            for step in range(10):
                attr(host, f"{light}.inputs:exposure").Set(0.1 * step + 0.05 * i)
    converge(host)
    assert host.delegate.stats["syncs"] == syncs + 1
    assert edited_lights(host) == {KEY, FILL, SUN}
    lights = host.delegate.session.scene_lights
    assert [lights[p][1].params["exposure"] for p in (KEY, FILL, SUN)] == \
        pytest.approx([0.9, 0.95, 1.0])


def test_light_groups_sum_to_the_colour_and_prim_ids_are_the_scenes(host):
    names = host.delegate.aov_names()
    assert UNLIT_AOV in names and light_group_aov(KEY) in names
    buffers = {name: RenderBuffer(name) for name in names}
    bindings = [AovBinding(name, b) for name, b in buffers.items()]
    converge(host, bindings)
    color = buffers[COLOR].resolve()
    groups = [b.resolve() for n, b in buffers.items() if n.startswith("lightGroup:")]
    assert len(groups) == len(host.delegate.session.scene_lights) + 1
    np.testing.assert_allclose(sum(g[..., :3] for g in groups), color[..., :3],
                               atol=ATOL * len(groups))
    prim_id = buffers[PRIM_ID].resolve()[..., 0]
    scene = host.delegate.scene
    assert set(np.unique(prim_id)) - {0} <= {m.prim_id for m in scene.meshes}
    reference = render_reference(scene, ReferenceSettings(resolution=RESOLUTION, samples=1,
                                                          shadows=False))
    np.testing.assert_array_equal(prim_id, reference.prim_id)
    assert np.all(prim_id[color[..., 3] == 0] == 0)


def test_a_mapped_buffer_is_not_written_and_buffers_write_exr(host, tmp_path):
    pixels = host.color.map()
    assert host.color.is_mapped and not pixels.flags.writeable
    intensity = attr(host, f"{SUN}.inputs:intensity")
    intensity.Set(intensity.Get() * 1.5)
    host.render_pass.execute(host.bindings)
    assert np.array_equal(host.color.map(), pixels)  # the host still reads the old image
    host.color.unmap()
    host.color.unmap()
    converge(host)
    path = host.color.write_exr(str(tmp_path / "color.exr"))
    np.testing.assert_array_equal(read_exr_rgba(path), host.color.resolve())
    with pytest.raises(LightspeedError, match="unmap without map"):
        host.color.unmap()


def test_paused_the_pass_does_no_work(host):
    host.delegate.pause()
    intensity = attr(host, f"{SUN}.inputs:intensity")
    intensity.Set(intensity.Get() * 0.5)
    executions = host.render_pass.executions
    host.render_pass.execute(host.bindings)
    assert host.render_pass.executions == executions and not host.render_pass.is_converged()
    host.delegate.resume()
    converge(host)
    host.delegate.stop()
    intensity.Set(intensity.Get() * 2.0)
    host.render_pass.execute(host.bindings)
    assert not host.render_pass.is_converged()
    host.delegate.restart()
    converge(host)


def test_moving_a_mesh_makes_the_bake_stale_and_rebakes(host):
    bakes = host.delegate.get_render_stats()["bakes"]
    torus = UsdGeom.Xformable(host.stage.GetPrimAtPath("/World/Props/Torus"))
    op = next(o for o in torus.GetOrderedXformOps()
              if o.GetOpType() == UsdGeom.XformOp.TypeTranslate)
    old_hash = host.delegate.bake.input_hashes["mesh:/World/Props/Torus"]
    op.Set(op.Get() + Gf.Vec3d(0.3, 0.0, 0.0))
    host.render_pass.execute(host.bindings)
    stats = host.delegate.get_render_stats()
    assert not host.render_pass.is_converged()
    assert any("/World/Props/Torus" in r for r in stats["stale_reasons"])
    assert not host.color.converged  # a stale image is never reported converged
    converge(host)
    assert host.delegate.get_render_stats()["bakes"] == bakes + 1
    assert host.delegate.bake.input_hashes["mesh:/World/Props/Torus"] != old_hash
    assert not host.delegate.stale_reasons
