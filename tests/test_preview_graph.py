"""The GPU preview graph (paper chapters 5-6) against the CPU resolve.

Oracle step 3 (docs/architecture.md section 5) on the GPU: at the final level, with
shadows off (shadow maps are measured in test_shadow_maps.py), the preview equals the CPU resolve of the same bake - which
`test_bake_oracle.py` proves equal to the reference render - to float32
precision, on a shot with motion blur, depth of field, several layers of
transparency, a wide pixel filter and every UsdLux light type.  Then the
light cache: long random edit sequences give the image a fresh evaluation
gives; progressive levels keep the brightness and shade only what their
entries reference; dirty tracking re-runs only the edited light.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.cpu_resolve import resolve_images, shade_from_deep_framebuffer
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.bake.shot_setup import render_space_light
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.graph.refinement import LEVELS
from lightspeed.specialize.diagnostics import LightspeedError
from lightspeed.specialize.interpreter import ALL_LIGHTS, LightInstance
from lightspeed.specialize.light_shaders import lower_light

from bake_scenes import preview_shot

S = 2
EDITABLE = ("/World/Looks/Metal/Surface.inputs:roughness",
            "/World/Looks/Pane1/Surface.inputs:diffuseColor")
# float32 GPU arithmetic against numpy's float32 over up to ~40 entries a pixel.
ATOL = 2e-5


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    scene = sync_stage(str(preview_shot(tmp_path_factory.mktemp("preview"))),
                       motion_samples=S * S)
    bake, context = bake_shot(scene, BakeSettings(
        samples=S, shading_rate=1.0 / S, pixel_filter=PixelFilter("gaussian", 4.0),
        editable=EDITABLE))
    return scene, bake, context


@pytest.fixture(scope="module")
def session(shot):
    scene, bake, _ = shot
    with PreviewSession(scene, bake, shadows=False) as s:
        yield s


def cpu_image(shot, session):
    """The CPU resolve of the bake for the session's current lights and
    editable parameter values."""
    scene, bake, context = shot
    bindings = {k: v for b in session.graph.blocks for k, v in b.parameters.items()}
    programs, instances, links = [], [], {}
    for index, light in sorted(session.scene_lights.values(), key=lambda p: p[0]):
        lp = lower_light(light, bake.settings.light_samples)
        programs.append(lp)
        instances.append(LightInstance(lp.program, render_space_light(lp, session.origin),
                                       lp.samples, index, lp.path))
        links[index] = light.light_link
    edited = replace(context, light_programs=programs, lights=instances)
    edited.services.light_links = links
    colors = shade_from_deep_framebuffer(edited, bindings)
    return resolve_images(bake, {ALL_LIGHTS: colors[ALL_LIGHTS]}, [])["beauty"]


def test_the_shot_has_every_light_type(shot):
    scene, _, _ = shot
    assert {light.type for light in scene.lights} == {"sphere", "rect", "distant", "dome",
                                                      "disk", "cylinder"}


def test_the_final_level_equals_the_cpu_resolve(shot, session):
    image = session.render_level("final")
    np.testing.assert_allclose(image, cpu_image(shot, session), atol=ATOL)


def test_emission_is_counted_once_however_many_lights(shot, session):
    """The glowing pane's emission belongs to no light: with every light
    removed it is all that remains, and with all seven it is not repeated."""
    scene, bake, _ = shot
    assert len(session.scene_lights) == 7
    np.testing.assert_allclose(session.render_level("final"), cpu_image(shot, session),
                               atol=ATOL)
    with PreviewSession(replace(scene, lights=[]), bake, shadows=False) as dark:
        unlit = dark.render_level("final")
        np.testing.assert_allclose(unlit, cpu_image(shot, dark), atol=ATOL)
    glow = unlit[..., :3].max(axis=-1)
    assert glow.max() > 0.02 and np.count_nonzero(glow) > 0.01 * glow.size


def test_each_light_alone_equals_its_cpu_resolve(shot, tmp_path):
    scene, bake, _ = shot
    for keep in scene.lights:
        alone = replace(scene, lights=[keep])
        with PreviewSession(alone, bake, shadows=False) as s:
            np.testing.assert_allclose(s.render_level("final"), cpu_image(shot, s),
                                       atol=ATOL, err_msg=keep.path)


def light_params(session, path):
    return session.scene_lights[path][1]


def test_a_long_random_edit_sequence_matches_a_fresh_evaluation(shot, tmp_path):
    scene, bake, _ = shot
    rng = np.random.default_rng(7)
    with PreviewSession(scene, bake, shadows=False) as s:
        added = 0
        for step in range(200):
            live = list(s.scene_lights)
            action = rng.choice(["intensity", "color", "move", "add", "remove", "material"],
                                p=[0.35, 0.2, 0.2, 0.08, 0.07, 0.1])
            path = str(rng.choice(live))
            light = light_params(s, path)
            if action == "intensity":
                s.set(light.param_paths["intensity"], float(rng.uniform(0.2, 10.0)))
            elif action == "color":
                s.set(light.param_paths["color"], tuple(rng.uniform(0.1, 1.0, 3)))
            elif action == "move":
                m = np.array(light.transform, np.float64)
                m[3, :3] += rng.normal(0.0, 0.2, 3)
                s.set_light_transform(path, m)
            elif action == "add":
                added += 1
                source = scene.lights[int(rng.integers(len(scene.lights)))]
                new_path = f"{source.path}Copy{added}"
                s.add_light(replace(source, path=new_path, param_paths={
                    k: v.replace(source.path, new_path) for k, v in source.param_paths.items()}))
            elif action == "remove" and len(live) > 1:
                s.remove_light(path)
            elif action == "material":
                s.set(EDITABLE[step % 2], float(rng.uniform(0.1, 0.9)) if step % 2 == 0
                      else tuple(rng.uniform(0.1, 1.0, 3)))
            s.render_level(str(rng.choice(LEVELS, p=[0.7, 0.1, 0.1, 0.1])))
            if step % 50 == 49:
                for level in LEVELS:
                    cached = s.render_level(level)
                    np.testing.assert_allclose(cached, s.graph.render_uncached(level),
                                               atol=1e-4, err_msg=f"{level} after {step + 1}")
        np.testing.assert_allclose(s.render_level("final"), cpu_image(shot, s),
                                   atol=1e-4)
        assert len(s.scene_lights) != len(scene.lights) or added


def shaded_since(session, mark):
    """(level, block, light) shading passes run after ``mark``."""
    return session.graph.reshaded[mark:]


def test_editing_one_light_reshades_that_light_alone(shot, session):
    for level in LEVELS:
        session.render_level(level)
    key = "/World/Lights/Bulb"
    runs_before = {name: node.runs for name, node in session.graph.shade_nodes.items()}
    for value in (3.0, 5.0):  # the first edit moves it out of the base, the second not
        mark = len(session.graph.reshaded)
        session.set(light_params(session, key).param_paths["intensity"], value)
        for level in LEVELS:
            session.render_level(level)
        assert {light for _, _, light in shaded_since(session, mark)} == {key}
    bulb_nodes = {node.name for key, node in session.graph.shade_nodes.items()
                  if node.runs != runs_before[key]}
    # Only shaders of the bulb's variant ran (one per block it lights).
    assert bulb_nodes and all("sphere" in name and "shaped" not in name for name in bulb_nodes)
    np.testing.assert_allclose(session.render_level("final"), cpu_image(shot, session),
                               atol=ATOL)


def test_editing_a_material_parameter_reshades_that_material_with_every_light(shot, session):
    session.render_level("final")
    mark = len(session.graph.reshaded)
    assert session.set(EDITABLE[0], 0.8) == "material"
    image = session.render_level("final")
    passes = shaded_since(session, mark)
    assert {block for _, block, _ in passes} == {"/World/Looks/Metal"}
    assert {light for _, _, light in passes} == {"ambient"} | set(session.scene_lights) - {
        "/World/Lights/Sky"} | ({"/World/Lights/Sky"} & {light for _, _, light in passes})
    np.testing.assert_allclose(image, cpu_image(shot, session), atol=ATOL)


def test_adding_and_removing_a_light_round_trips(shot, session):
    before = session.render_level("final").copy()
    source = light_params(session, "/World/Lights/Panel")
    extra = replace(source, path="/World/Lights/Extra",
                    param_paths={k: v.replace("Panel", "Extra")
                                 for k, v in source.param_paths.items()})
    session.add_light(extra)
    brighter = session.render_level("final")
    np.testing.assert_allclose(brighter, cpu_image(shot, session), atol=ATOL)
    assert brighter[..., :3].sum() > before[..., :3].sum()
    session.remove_light("/World/Lights/Extra")
    np.testing.assert_allclose(session.render_level("final"), before, atol=ATOL)


def test_each_level_shades_only_the_samples_its_entries_reference(session):
    graph = session.graph
    for name in LEVELS:
        lv = graph.levels[name]
        with graph.ctx:  # read back the sample lists the shade nodes draw
            listed = np.concatenate([block.samples[
                np.frombuffer(tex.read(), np.uint32)[:count]] for block, (_, count, tex)
                in zip(graph.blocks, lv.rows)])
        assert sorted(listed) == sorted(set(lv.level.sample.tolist()))
    sizes = [len(graph.levels[n].level.samples) for n in LEVELS]
    assert sizes == sorted(sizes) and sizes[0] < sizes[-1]


def test_progressive_rendering_starts_coarse_and_converges(session):
    session.set(light_params(session, "/World/Lights/Sun").param_paths["intensity"], 2.5)
    first = session.render(budget_ms=0.0)
    assert first.level == "coarse" and not first.converged
    levels = [first.level]
    while not levels or levels[-1] != "final":
        frame = session.render(budget_ms=0.0)
        levels.append(frame.level)
    assert levels == list(LEVELS) and frame.converged
    assert session.render(budget_ms=0.0).level == "final"  # nothing dirty: stays final
    np.testing.assert_array_equal(session.render().image, session.render_level("final"))


def test_setting_a_light_to_the_state_it_has_keeps_the_converged_image(session):
    sun = light_params(session, "/World/Lights/Sun")
    session.set(sun.param_paths["intensity"], 1.75)
    converged = session.render()
    assert converged.converged
    session.set(sun.param_paths["intensity"], 1.75)  # a host re-syncing every light
    again = session.render(budget_ms=0.0)
    assert again.converged and again.level == "final"
    np.testing.assert_array_equal(again.image, converged.image)
    session.set(sun.param_paths["intensity"], 1.5)  # a real edit still restarts coarse
    assert session.render(budget_ms=0.0).level == "coarse"


def test_scatter_resolve_gives_the_gather_image(shot):
    scene, bake, _ = shot
    with PreviewSession(scene, bake, resolve_mode="scatter", shadows=False) as scatter:
        np.testing.assert_allclose(scatter.render_level("final"), cpu_image(shot, scatter),
                                   atol=ATOL)


def test_an_unknown_attribute_is_named(session):
    with pytest.raises(LightspeedError, match="/World/Lights/Nope.inputs:intensity"):
        session.set("/World/Lights/Nope.inputs:intensity", 1.0)


def test_a_bake_whose_glsl_this_version_would_not_generate_is_refused(shot):
    scene, bake, _ = shot
    material = next(iter(bake.shaders))
    tampered = dict(bake.shaders)
    tampered[material] = replace(bake.shaders[material], glsl={
        **bake.shaders[material].glsl, "ambient": "// another compiler\n"})
    with pytest.raises(LightspeedError, match="re-bake"):
        PreviewSession(scene, replace(bake, shaders=tampered))


def test_the_gpu_display_transform_matches_the_cpu_png_encoding(session):
    from lightspeed.bake.image_output import display_transform

    linear = session.render_level("final")
    processor, _, _ = display_transform()
    rgb = np.ascontiguousarray(linear[..., :3], np.float32).copy()
    processor.applyRGB(rgb)
    expected = np.round(np.clip(np.nan_to_num(rgb), 0.0, 1.0) * 255.0).astype(int)
    shown = session.graph.display_image("final").astype(int)
    assert np.abs(shown - expected).max() <= 1


def test_a_graph_attached_to_a_hosts_context_leaves_it_alive(shot):
    import moderngl

    scene, bake, _ = shot
    host = moderngl.create_context(standalone=True, backend="egl", require=430)
    try:
        with PreviewSession(scene, bake, ctx=host, shadows=False) as s:
            assert s.graph.ctx is host
            image = s.render_level("coarse")
        with host:  # still usable by its owner after the graph let go
            fbo = host.simple_framebuffer((2, 2))
            fbo.use()
            fbo.clear(0.25, 0.5, 0.75, 1.0)
            assert np.frombuffer(fbo.read(), np.uint8)[:3].tolist() == [64, 128, 191]
        assert np.isfinite(image).all()
    finally:
        host.release()


def test_the_running_graph_is_the_one_the_bake_described(shot, session):
    _, bake, _ = shot
    described = bake.graph["nodes"]
    running = session.graph.instantiated()
    shade = sorted((n["block"], v) for n in described if n["kind"] == "shade"
                   for v in n["variants"])
    assert running["shade"] == shade
    assert running["shadow_map"] == sorted(n["light"] for n in described
                                           if n["kind"] == "shadow_map")
    assert running["background"] == [light for n in described if n["kind"] == "background"
                                     for light in n["lights"]]


def test_a_stage_without_the_light_a_variant_was_baked_for_still_opens(shot):
    """Lights never stale a bake: another light of the same variant - here a
    copy of the bulb standing in for it - shares the stored shaders."""
    scene, bake, _ = shot
    bulb = next(li for li in scene.lights if li.path == "/World/Lights/Bulb")
    stand_in = replace(bulb, path="/World/Lights/Other", param_paths={
        k: v.replace("Bulb", "Other") for k, v in bulb.param_paths.items()})
    with PreviewSession(replace(scene, lights=[stand_in]), bake, shadows=False) as s:
        np.testing.assert_allclose(s.render_level("final"), cpu_image(shot, s), atol=ATOL)
        sources = {n.compiled.shader.source for n in s.graph.shade_nodes.values()}
    assert not any("/World/Lights/" in src for src in sources)


def test_light_groups_sum_to_the_image_and_reshade_only_what_changed(shot, session):
    """Per-light AOVs: each light's contribution resolved alone plus the
    unlit term (the glowing pane) add up to the level's image."""
    for level in ("coarse", "final"):
        groups = session.render_light_groups(level)
        assert set(groups) == set(session.scene_lights) | {"unlit"}
        total = sum(image[..., :3] for image in groups.values())
        np.testing.assert_allclose(total, session.render_level(level)[..., :3], atol=ATOL)
        assert groups["unlit"][..., :3].max() > 0.02  # the emission is in its own group
    sun = light_params(session, "/World/Lights/Sun")
    session.set(sun.param_paths["intensity"], 1.75)
    session.graph.reshaded.clear()
    again = session.render_light_groups("final")
    assert {light for _, _, light in session.graph.reshaded} == {"/World/Lights/Sun"}
    np.testing.assert_allclose(sum(i[..., :3] for i in again.values()),
                               session.render_level("final")[..., :3], atol=ATOL)
