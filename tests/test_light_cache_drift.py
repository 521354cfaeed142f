"""The light cache's float32 drift stays within a stated bound (issue 8).

The cache (paper 5.3, `graph/preview_graph.py` `LevelCache`) keeps the sum
of the lights not being edited in one float32 base, and takes a light out
by subtracting it.  Float32 keeps the rounding error of everything the
base ever held: a light of intensity 1e6 subtracted leaves a residue of
about an ulp of its contribution, 1e6 * 1.2e-7 = 0.12, over lights of 1e-6
- a hundred thousand times their value.  The cache therefore tracks a
per-texel bound on its error and rebuilds the base when the bound could
exceed ``DRIFT_RELATIVE * |texel| + DRIFT_ABSOLUTE * max |texel|``.

The bound these tests hold a cached image to, against the same level
shaded from nothing (`render_uncached`), per pixel: the cache's own
allowance - ``DRIFT_RELATIVE`` of the pixel plus ``DRIFT_ABSOLUTE`` of the
base's brightest texel (pixels are weighted averages of texels, the
weights summing to at most 1) - plus both sides' ordinary rounding, (n + 8)
ulps of the pixel for n lights summed into a texture and a total of at most
five textures, resolved.
"""
from __future__ import annotations

import numpy as np
import pytest

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.graph.preview_graph import DRIFT_RELATIVE, FLOAT32_ULP, MAX_ACTIVE_LIGHTS
from lightspeed.graph.refinement import LEVELS

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

RESOLUTION = (16, 16)
LIGHTS = 8
# The range of intensities, log-spaced; each value is lowered to its
# uniforms once, so the long run costs only the cache's own passes.
INTENSITIES = 10.0 ** np.linspace(-6.0, 6.0, 49)
EDITS = 100_000


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """A ground plane under a ring of sphere lights, each reaching every
    pixel with a different weight."""
    path = tmp_path_factory.mktemp("drift") / "ring.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RESOLUTION)
    add_quad(stage, "/World/Ground", 3.0, material=lambert_material(stage, "/World/Looks/Grey"))
    for i in range(LIGHTS):
        angle = 2.0 * np.pi * i / LIGHTS
        add_light(stage, "sphere", f"/World/Lights/L{i}",
                  translate=(1.5 * np.cos(angle), 1.5 * np.sin(angle), 1.0), radius=0.2,
                  intensity=1.0)
    stage.GetRootLayer().Save()
    scene = sync_stage(str(path), resolution=RESOLUTION, motion_samples=1)
    bake, _ = bake_shot(scene, BakeSettings(samples=1))
    return scene, bake


def within_bound(session, level: str) -> tuple[float, np.ndarray]:
    """(the largest excess of |cached - fresh| over the bound, normalised
    by the pixel's allowance; <= 1 holds), and the cached image."""
    graph = session.graph
    cached = graph.render_level(level)[..., :3].astype(np.float64)
    drift = graph.light_cache_drift(level)
    fresh = graph.render_uncached(level)[..., :3].astype(np.float64)
    ulps = (len(graph.lights) + 8) * FLOAT32_ULP
    allowance = (DRIFT_RELATIVE + ulps) * np.abs(fresh) + drift["allowed"] + 1e-38
    return float((np.abs(cached - fresh) / allowance).max()), cached


def intensity_attribute(session, path: str) -> str:
    return session.scene_lights[path][1].param_paths["intensity"]


def fold_into_base(session, keep: str, level: str) -> None:
    """Edit every other light so that ``keep`` is folded into the base."""
    others = [p for p in sorted(session.scene_lights) if p != keep]
    for path in others[:MAX_ACTIVE_LIGHTS + 1]:
        session.set(intensity_attribute(session, path), 1e-6)
        session.render_level(level)


@pytest.mark.parametrize("level", ["coarse", "final"])
def test_a_bright_light_taken_out_of_the_cache_leaves_no_residue_over_dim_ones(shot, level):
    scene, bake = shot
    with PreviewSession(scene, bake, shadows=False) as session:
        bright = "/World/Lights/L0"
        session.set(intensity_attribute(session, bright), 1e6)
        session.render_level(level)
        fold_into_base(session, bright, level)
        assert bright not in session.graph.levels[level].cache.active
        rebuilds = session.graph.light_cache_drift(level)["rebuilds"]
        # Dimmed by twelve decades: subtracted from the base, whose rounding
        # error is an ulp of 1e6-scale texels - a million times the dim lights.
        session.set(intensity_attribute(session, bright), 1e-6)
        excess, cached = within_bound(session, level)
        assert excess <= 1.0
        assert session.graph.light_cache_drift(level)["rebuilds"] == rebuilds + 1
        # Every light is now 1e-6: the image is 1e-12 of what it was, and finite.
        assert np.isfinite(cached).all() and cached.max() > 0


def test_edits_of_like_lights_never_rebuild_the_base(shot):
    """The bound costs nothing in the common case: lights of one magnitude
    subtract to within a few ulps, far inside DRIFT_RELATIVE (2^-12, ~2000
    ulps), so only the first image builds the base."""
    scene, bake = shot
    rng = np.random.default_rng(11)
    paths = sorted(scene_light.path for scene_light in scene.lights)
    with PreviewSession(scene, bake, shadows=False) as session:
        for _ in range(300):
            path = paths[int(rng.integers(len(paths)))]
            session.set(intensity_attribute(session, path), float(rng.uniform(0.5, 2.0)))
            session.render_level("coarse")
        drift = session.graph.light_cache_drift("coarse")
        assert drift["checks"] > 100  # lights did leave the base, many times
        assert drift["rebuilds"] == 1
        assert within_bound(session, "coarse")[0] <= 1.0


def test_a_hundred_thousand_edits_from_1e_minus_6_to_1e6_stay_within_the_bound(shot):
    scene, bake = shot
    rng = np.random.default_rng(2026)
    with PreviewSession(scene, bake, shadows=False) as session:
        paths = sorted(session.scene_lights)
        variants = {}
        for path in paths:
            attribute = intensity_attribute(session, path)
            variants[path] = []
            for value in INTENSITIES:
                session.set(attribute, float(value))
                variants[path].append(session.graph.lights[path])
        graph = session.graph
        worst = {level: 0.0 for level in LEVELS}
        choices = rng.integers(0, len(paths), EDITS)
        values = rng.integers(0, len(INTENSITIES), EDITS)
        levels = rng.choice(LEVELS, EDITS, p=[0.97, 0.01, 0.01, 0.01])
        for step in range(EDITS):
            graph.set_light(variants[paths[choices[step]]][values[step]])
            graph.render_level(str(levels[step]))
            if step % 10_000 == 9_999:
                for level in LEVELS:
                    worst[level] = max(worst[level], within_bound(session, level)[0])
        assert max(worst.values()) <= 1.0, worst
        drift = graph.light_cache_drift("coarse")
        # The base was rebuilt where a bright light left it - not after
        # every subtraction.
        assert 0 < drift["rebuilds"] < drift["checks"]
