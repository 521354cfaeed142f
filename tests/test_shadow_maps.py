"""Shadow maps (paper 6.1) against the reference renderer's ray-cast shadows.

docs/architecture.md section 5, step 4: shadow maps are an approximation, so their
error is measured and bounded, not asserted to be zero.  The bounds:

* the whole preview shot - six local and distant lights over three
  semi-transparent panes, a transparent sphere and a metal ball, and a dome
  whose occlusion the bake ray-casts per sample - keeps the mean error at
  most 4% of the mean brightness (measured 2.9%) and at most 40% of what
  leaving shadows out costs (measured 28%): what remains is transparent
  receivers dimmed by their own transmittance, one visibility per point
  where the reference casts a ray per light sample (a long tube light is the
  worst case), and the dome's visibility being one number per sample rather
  than one per direction;
* the dome alone keeps it within 5% (measured 2.9%, against 9% without);
* a small light over opaque casters - where a map is exact but for its
  texel size and the filter - keeps it within 1% (measured 0.5%).

Mean errors over a whole frame cannot see where a shadow is, only how much
of it there is, so a pillar standing on the ground checks the two things a
depth bias gets wrong: the contact shadow where the caster meets the ground
(the bias lets light leak under it, "peter-panning") and the position of
the shadow's edges along scanlines - each against the ray-traced shadows,
within the shadow map's texel footprint on the ground and the image's pixel.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.graph.shadow_maps import FACES

from bake_scenes import preview_shot
from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    pixel_world_xy

S = 2
RES = (96, 64)
FILTER = PixelFilter("gaussian", 2.0)


def shot_of(path, lights=None):
    scene = sync_stage(str(path), motion_samples=S * S)
    if lights is not None:
        scene = replace(scene, lights=[li for li in scene.lights if li.path in lights])
    bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S, pixel_filter=FILTER))
    return scene, bake


def reference(scene, shadows):
    return render_reference(scene, ReferenceSettings(samples=S, shadows=shadows,
                                                     pixel_filter=FILTER)).beauty


def relative_error(image, truth):
    return float(np.abs(image[..., :3] - truth[..., :3]).mean() / truth[..., :3].mean())


@pytest.fixture(scope="module")
def full_shot(tmp_path_factory):
    return shot_of(preview_shot(tmp_path_factory.mktemp("shadows"), resolution=RES))


@pytest.fixture(scope="module")
def opaque_spot(tmp_path_factory):
    path = preview_shot(tmp_path_factory.mktemp("opaque"), resolution=RES)
    stage = Usd.Stage.Open(str(path))
    for prim in stage.Traverse():
        opacity = UsdShade.Shader(prim).GetInput("opacity") if prim.GetName() == "Surface" \
            else None
        if opacity:
            opacity.Set(1.0)
    stage.GetRootLayer().Save()
    return shot_of(path, lights={"/World/Lights/Spot"})


def test_shadow_maps_bring_the_preview_close_to_ray_traced_shadows(full_shot):
    scene, bake = full_shot
    truth = reference(scene, shadows=True)
    with PreviewSession(scene, bake, shadows=True) as s:
        mapped = s.render_level("final")
        s.set_shadows(False)
        unshadowed = s.render_level("final")
    error, without = relative_error(mapped, truth), relative_error(unshadowed, truth)
    assert error <= 0.04 and error <= 0.4 * without, (error, without)


def test_the_dome_is_occluded_by_its_baked_visibility(full_shot):
    scene, bake = full_shot
    dome = replace(scene, lights=[li for li in scene.lights if li.type == "dome"])
    truth = reference(dome, shadows=True)
    with PreviewSession(dome, bake, shadows=True) as s:
        error = relative_error(s.render_level("final"), truth)
    without = relative_error(reference(dome, shadows=False), truth)
    assert error <= 0.05 and error < 0.5 * without, (error, without)
    assert all(b.dome_visibility is not None for b in bake.dfb.blocks
               if b.material != "<background>")


def test_a_small_light_over_opaque_casters_matches_ray_traced_shadows_closely(opaque_spot):
    scene, bake = opaque_spot
    truth = reference(scene, shadows=True)
    with PreviewSession(scene, bake, shadows=True) as s:
        error = relative_error(s.render_level("final"), truth)
    assert error <= 0.01, error
    assert relative_error(reference(scene, shadows=False), truth) > 0.05  # shadows matter here


def test_the_coarse_level_has_no_shadow_maps_by_default_but_keeps_the_dome_occlusion(
        full_shot):
    scene, bake = full_shot
    dome = replace(scene, lights=[li for li in scene.lights if li.type == "dome"])
    with PreviewSession(dome, bake, shadows=True) as s:
        occluded = s.render_level("coarse").copy()
        s.set_shadows(False)
        assert occluded[..., :3].mean() < s.render_level("coarse")[..., :3].mean()
    local = replace(scene, lights=[li for li in scene.lights if li.type != "dome"])
    with PreviewSession(local, bake, shadows=True) as s:
        coarse = s.render_level("coarse").copy()
        s.set_shadows(False)
        np.testing.assert_array_equal(coarse, s.render_level("coarse"))
        s.set_shadows(True, coarse_shadows=True)
        assert not np.array_equal(coarse, s.render_level("coarse"))


def test_shadow_enable_off_and_an_empty_shadow_link_cast_no_shadow(full_shot):
    scene, bake = full_shot
    bulb = next(li for li in scene.lights if li.path == "/World/Lights/Bulb")
    alone = replace(scene, lights=[bulb])
    with PreviewSession(alone, bake, shadows=False) as s:
        unshadowed = s.render_level("final").copy()
    with PreviewSession(alone, bake, shadows=True) as s:
        assert not np.allclose(s.render_level("final"), unshadowed, atol=1e-4)
        assert s.set(f"{bulb.path}.inputs:shadow:enable", False) == "light"  # not authored
        np.testing.assert_allclose(s.render_level("final"), unshadowed, atol=1e-6)
    unlinked = replace(bulb, shadow_link=np.zeros_like(bulb.shadow_link))
    with PreviewSession(replace(scene, lights=[unlinked]), bake, shadows=True) as s:
        np.testing.assert_allclose(s.render_level("final"), unshadowed, atol=1e-6)


def test_moving_a_light_renders_its_shadow_map_again_and_no_other(full_shot):
    scene, bake = full_shot
    with PreviewSession(scene, bake, shadows=True) as s:
        for level in ("coarse", "half", "pixel", "final"):
            s.render_level(level)
        maps = s.graph.shadow_node.runs
        kept = set(s.graph._shadow_maps)
        bulb = s.scene_lights["/World/Lights/Bulb"][1]
        moved = np.array(bulb.transform)
        moved[3, :3] += (0.3, -0.2, 0.0)
        s.set_light_transform(bulb.path, moved)
        for level in ("coarse", "half", "pixel", "final"):
            s.render_level(level)
        assert s.graph.shadow_node.runs == maps + 1
        # The old map went once no cache held the old light any more.
        assert len(set(s.graph._shadow_maps) - kept) == 1
        assert len(s.graph._shadow_maps) == len(kept)


def test_without_shadows_the_preview_is_the_reference_render_without_shadows(full_shot):
    """Oracle step 3 end to end: GPU preview at the final level against the
    reference renderer over the same samples (shading rate one sample
    spacing), every light type, blur, defocus and transparency."""
    scene, bake = full_shot
    with PreviewSession(scene, bake, shadows=False) as s:
        preview = s.render_level("final")
    truth = reference(scene, shadows=False)
    np.testing.assert_allclose(preview, truth, atol=2e-5, rtol=1e-5)


def test_a_white_shadow_colour_undoes_the_shadow(full_shot):
    """UsdLux's shadow:color tints the occluded part, Cl * mix(color, 1, T):
    white makes the shadow map's T irrelevant, so the image is unshadowed."""
    scene, bake = full_shot
    bulb = next(li for li in scene.lights if li.path == "/World/Lights/Bulb")
    alone = replace(scene, lights=[bulb])
    with PreviewSession(alone, bake, shadows=False) as s:
        unshadowed = s.render_level("final").copy()
    with PreviewSession(alone, bake, shadows=True) as s:
        shadowed = s.render_level("final").copy()
        s.set(f"{bulb.path}.inputs:shadow:color", (1.0, 1.0, 1.0))
        np.testing.assert_allclose(s.render_level("final"), unshadowed, atol=1e-6)
        s.set(f"{bulb.path}.inputs:shadow:color", (1.0, 0.0, 0.0))
        tinted = s.render_level("final")
    # Red shadows: red as if unshadowed, green and blue as the black shadow.
    np.testing.assert_allclose(tinted[..., 0], unshadowed[..., 0], atol=1e-6)
    np.testing.assert_allclose(tinted[..., 1:3], shadowed[..., 1:3], atol=1e-6)


def test_the_opaque_triangles_of_a_partly_transparent_prim_cast_depth(tmp_path):
    """A card whose left face is opaque (displayOpacity 1) and right face
    half transparent: the prim is not opaque, but its left triangles have
    centroid opacity 1 and must shadow like an opaque caster (dark, as the
    ray-traced reference), the right ones pass half the light."""
    from pxr import Gf, Sdf, UsdGeom

    from stage_factory import add_light, add_quad, add_top_camera, lambert_material, \
        new_stage, pixel_world_xy

    path = tmp_path / "card.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, (32, 32))
    add_quad(stage, "/World/Ground", 2.0, material=lambert_material(stage, "/World/Looks/G"))
    card = UsdGeom.Mesh.Define(stage, "/World/Card")
    card.CreatePointsAttr([Gf.Vec3f(x, y, 1.0) for y in (-0.5, 0.5) for x in (-1.0, 0.0, 1.0)])
    card.CreateFaceVertexCountsAttr([4, 4])
    card.CreateFaceVertexIndicesAttr([0, 1, 4, 3, 1, 2, 5, 4])
    card.CreateSubdivisionSchemeAttr("none")
    UsdGeom.PrimvarsAPI(card).CreatePrimvar(
        "displayOpacity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.uniform).Set([1.0, 0.5])
    # A small light behind the card in y: its shadow lands on open ground at
    # y = 1 (the card's centres projected from the light onto z = 0).
    light_at = np.array([0.0, -6.0, 7.0])
    add_light(stage, "sphere", "/World/Lights/Key", translate=tuple(light_at), radius=0.05,
              intensity=2000.0)
    stage.GetRootLayer().Save()
    scene, bake = shot_of(path)
    truth, unshadowed = reference(scene, shadows=True), reference(scene, shadows=False)
    with PreviewSession(scene, bake, shadows=True) as s:
        image = s.render_level("final").copy()
        s.set_shadows(False)
        unmapped = s.render_level("final")
    xy = pixel_world_xy(4.0, (32, 32))

    def at(img, x, y):
        d = np.hypot(xy[..., 0] - x, xy[..., 1] - y)
        return float(img[..., :3][d < 0.2].mean())

    scale = light_at[2] / (light_at[2] - 1.0)  # card plane z=1 projected to z=0
    left = (-0.5 * scale, light_at[1] + (0.0 - light_at[1]) * scale)
    right = (0.5 * scale, left[1])
    for shadowed, open_sky in ((truth, unshadowed), (image, unmapped)):
        assert at(shadowed, *left) <= 0.05 * at(open_sky, *left)
        assert at(shadowed, *right) == pytest.approx(0.5 * at(open_sky, *right), rel=0.2)


# ---------------------------------------------------------------------------
# A pillar on the ground: the contact shadow and the shadow's edges.
#
# The pillar is 2 PILLAR_HALF wide and PILLAR_HEIGHT tall, standing on the
# ground at the origin; a small sphere light is LIGHT_DISTANCE from the
# foot of its +x face at LIGHT_ELEVATION, so the shadow runs along +x.  An
# orthographic camera looks straight down, so each pixel sees a known
# ground point and pixel edges fall on the pillar's faces (PILLAR_HALF is a
# whole number of pixels): no pixel mixes pillar and ground.
#
# Why these numbers: a shadow map stores the caster surface nearest the
# light, here the pillar's lit face, so light leaks under the caster where
# the depth from that surface to the ground is below the lookup's bias (two
# texels of depth: 0.063 at the default 512-texel faces, 8 units from the
# light).  Just behind the pillar that depth is the pillar's thickness along
# the rays, 0.2 / cos 30 = 0.23, 3.6 biases: the lookup's own bias moves no
# edge, while a bias six or more times larger (0.38 and up) opens a lit gap
# behind the pillar, (bias - 0.23) cos 30 wide, wider than the tolerances
# below (0.10 there); ten times, a gap of 0.37.  The pillar is tall enough
# (its shadow's far part lies over 0.8 deep behind its top) that such a bias
# displaces the shadow's near edge rather than erasing the whole shadow.

PILLAR_HALF = 0.1
PILLAR_HEIGHT = 0.5
LIGHT_DISTANCE = 8.0
LIGHT_ELEVATION = np.radians(30.0)
LIGHT_RADIUS = 0.01  # penumbra under 0.002 wide here: the edges are hard
PIXEL = 0.01
PILLAR_RES = (120, 40)  # x from 0 to 1.2 past the shadow's end, y +-0.2
PILLAR_VIEW_CENTER = (0.6, 0.0)
BOX_FILTER = PixelFilter("box", 1.0)  # a pixel is its own footprint, nothing else


def pillar_light_position() -> np.ndarray:
    foot = np.array([PILLAR_HALF, 0.0, 0.0])
    return foot + LIGHT_DISTANCE * np.array([-np.cos(LIGHT_ELEVATION), 0.0,
                                             np.sin(LIGHT_ELEVATION)])


@pytest.fixture(scope="module")
def pillar(tmp_path_factory):
    """The pillar shot's visibility of the light per pixel - shadowed over
    unshadowed, from the reference renderer (ray-traced, over the same
    visibility samples) and from the preview (final level) - the world
    (x, y) of each pixel centre, and the cube map's face size."""
    path = tmp_path_factory.mktemp("pillar") / "pillar.usda"
    stage = new_stage(path)
    add_top_camera(stage, PIXEL * PILLAR_RES[0], PILLAR_RES, center=PILLAR_VIEW_CENTER)
    grey = lambert_material(stage, "/World/Looks/Grey")
    add_quad(stage, "/World/Ground", 10.0, material=grey)
    box = UsdGeom.Cube.Define(stage, "/World/Pillar")  # size 2: scaled to the pillar
    box.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, PILLAR_HEIGHT / 2))
    box.AddScaleOp().Set(Gf.Vec3f(PILLAR_HALF, PILLAR_HALF, PILLAR_HEIGHT / 2))
    UsdShade.MaterialBindingAPI.Apply(box.GetPrim()).Bind(grey)
    add_light(stage, "sphere", "/World/Lights/Key", translate=tuple(pillar_light_position()),
              radius=LIGHT_RADIUS, intensity=4e5)
    stage.GetRootLayer().Save()
    scene = sync_stage(str(path), motion_samples=S * S)
    bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S,
                                            pixel_filter=BOX_FILTER))

    def traced(shadows):
        return render_reference(scene, ReferenceSettings(
            samples=S, shadows=shadows, pixel_filter=BOX_FILTER)).beauty[..., :3].mean(-1)

    with PreviewSession(scene, bake, shadows=True) as s:
        shadowed = s.render_level("final")[..., :3].mean(-1).copy()
        face_size = s.graph.shadow_node.cube_size
        s.set_shadows(False)
        lit = s.render_level("final")[..., :3].mean(-1)
        mapped = shadowed / lit
    return {"traced": traced(True) / traced(False), "mapped": mapped, "face_size": face_size,
            "xy": pixel_world_xy(PIXEL * PILLAR_RES[0], PILLAR_RES, PILLAR_VIEW_CENTER)}


def texel_footprint(face_size: int, point, direction) -> float:
    """Ground distance along ``direction`` from ``point`` that one texel of
    the light's cube map spans there: the map's projection differentiated
    (the face of the dominant axis of the direction from the light, as the
    lookup picks it; its texel coordinates (d.r, d.u) / d.f * size / 2)."""
    center = pillar_light_position()
    offset = np.asarray(point, np.float64) - center
    axis = int(np.argmax(np.abs(offset)))
    forward, right, up = FACES[2 * axis + (0 if offset[axis] > 0 else 1)].astype(np.float64)

    def texel(p):
        d = p - center
        return np.array([d @ right, d @ up]) / (d @ forward) * face_size / 2

    step = 1e-5
    moved = np.asarray(point, np.float64) + step * np.asarray(direction, np.float64)
    return step / float(np.linalg.norm(texel(moved) - texel(np.asarray(point, np.float64))))


def edge_tolerance(face_size: int, point, direction) -> float:
    """How far a mapped shadow edge may sit from the ray-traced one: a
    texel, since the map keeps one depth per texel (looked up nearest);
    another texel, the reach of the percentage-closer filter (a light this
    small gets its smallest kernel, +-1 texel); and a pixel, to which the
    image places an edge."""
    return 2.0 * texel_footprint(face_size, point, direction) + PIXEL


def shadow_polygon() -> np.ndarray:
    """The pillar's ray-traced shadow on the ground: the convex hull of its
    foot and of its top corners projected from the light's centre onto
    z = 0, counter-clockwise."""
    light = pillar_light_position()
    corners = [(sx * PILLAR_HALF, sy * PILLAR_HALF) for sx in (-1, 1) for sy in (-1, 1)]
    reach = light[2] / (light[2] - PILLAR_HEIGHT)
    points = corners + [tuple(light[:2] + (np.array(c) - light[:2]) * reach) for c in corners]
    points = sorted(set(points))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    hull = []
    for sweep in (points, points[::-1]):  # lower chain, then upper
        chain = []
        for p in sweep:
            while len(chain) >= 2 and cross(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        hull += chain[:-1]
    return np.array(hull)


def polygon_span(polygon: np.ndarray, axis: int, at: float) -> tuple[float, float]:
    """Where the line {coordinate ``1 - axis`` == ``at``} crosses the convex
    ``polygon``: its extent along ``axis``."""
    other = 1 - axis
    hits = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        if (a[other] - at) * (b[other] - at) <= 0 and a[other] != b[other]:
            t = (at - a[other]) / (b[other] - a[other])
            hits.append(a[axis] + t * (b[axis] - a[axis]))
    return min(hits), max(hits)


def edges_along(visibility: np.ndarray, coords: np.ndarray, start: float) -> list[float]:
    """Where a scanline's visibility (at pixel centres ``coords``, rising)
    crosses one half, linearly interpolated; a scanline whose first pixel
    is already in shadow has an edge at ``start``, its ground's first
    boundary (the caster's face: a contact shadow)."""
    dark = visibility < 0.5
    edges = [start] if dark[0] else []
    for i in np.flatnonzero(dark[1:] != dark[:-1]):
        v0, v1 = visibility[i], visibility[i + 1]
        edges.append(float(coords[i] + (0.5 - v0) / (v1 - v0) * (coords[i + 1] - coords[i])))
    return edges


def test_a_pillar_standing_on_the_ground_keeps_its_contact_shadow(pillar):
    """Right behind the pillar the ground is in shadow up to the pillar's
    face.  Measured per pixel row along the face: the light the map lets
    through where the ray-traced image is dark, as a width (the sum over
    the row of mapped minus traced visibility, times the pixel), at most an
    edge's tolerance: a texel of quantization, a texel of filter, a pixel.
    A bias that reaches through the pillar leaks a gap that wide."""
    xy, traced, mapped = pillar["xy"], pillar["traced"], pillar["mapped"]
    far = polygon_span(shadow_polygon(), 0, 0.0)[1]
    rows = np.flatnonzero(np.abs(xy[:, 0, 1]) < PILLAR_HALF - PIXEL)  # beside the face
    behind = xy[0, :, 0] > PILLAR_HALF  # ground pixels: the face is a pixel edge
    assert len(rows) >= 10 and traced[np.ix_(rows, behind)][:, 0].max() <= 0.05  # the oracle's
    tolerance = edge_tolerance(pillar["face_size"], (PILLAR_HALF, 0.0, 0.0), (1.0, 0.0, 0.0))
    for row in rows:
        band = behind & (xy[row, :, 0] < far)
        leak = float(np.clip(mapped[row, band] - traced[row, band], 0.0, None).sum() * PIXEL)
        assert leak <= tolerance, (xy[row, 0, 1], leak, tolerance)


def test_the_shadow_edges_on_the_ground_are_where_the_ray_traced_ones_are(pillar):
    """Along the row through the middle of the shadow (its near edge at the
    pillar's face, its far edge where the top's shadow ends) and along the
    column just behind the pillar (its two side edges), the edges - where
    the visibility crosses one half - are where the reference renderer's
    are, each within `edge_tolerance` along the scanline; the reference's
    are where the geometry puts them, within a pixel, so the scanlines
    measure what they are meant to."""
    xy, size, polygon = pillar["xy"], pillar["face_size"], shadow_polygon()
    row = int(np.argmin(np.abs(xy[:, 0, 1])))  # through y = 0
    column = int(np.argmin(np.abs(xy[0, :, 0] - (PILLAR_HALF + 0.1))))  # 0.1 behind the face
    y_row, x_column = float(xy[row, 0, 1]), float(xy[0, column, 0])
    behind = xy[row, :, 0] > PILLAR_HALF
    far = polygon_span(polygon, 0, y_row)[1]
    low, high = polygon_span(polygon, 1, x_column)
    scanlines = {
        # pixels (coordinate rising) and their coordinate, the ground's first
        # boundary, the expected edges (x, y), the scanline's direction
        "row": ((row, behind), xy[row, behind, 0], PILLAR_HALF,
                [(PILLAR_HALF, y_row), (far, y_row)], (1.0, 0.0)),
        "column": ((slice(None, None, -1), column), xy[::-1, column, 1],
                   float(xy[-1, column, 1]) - PIXEL / 2, [(x_column, low), (x_column, high)],
                   (0.0, 1.0))}
    for name, (pixels, coords, start, expected, direction) in scanlines.items():
        traced = edges_along(pillar["traced"][pixels], coords, start)
        mapped = edges_along(pillar["mapped"][pixels], coords, start)
        along = [x if direction[0] else y for x, y in expected]
        assert len(traced) == 2 and np.allclose(traced, along, atol=PIXEL), (name, traced, along)
        assert len(mapped) == 2, (name, "mapped edges", mapped, "ray-traced", traced)
        for (x, y), t, m in zip(expected, traced, mapped):
            tolerance = edge_tolerance(size, (x, y, 0.0), (*direction, 0.0))
            assert abs(m - t) <= tolerance, (name, (x, y), "mapped", m, "traced", t, tolerance)


@pytest.mark.xfail(strict=True,
                   reason="shadow acne: the lookup's bias is a constant two texels of depth, "
                          "while a receiver lit at 30 degrees changes by cot 30 = 1.7 texels of "
                          "depth per texel and the filter's taps land up to two texels away; "
                          "measured: 16% of this lit ground below 0.99, darkest 0.86 (a bias "
                          "scaled by the receiver's slope to the light would remove it)")
def test_lit_ground_away_from_the_shadow_is_fully_lit(pillar):
    """Ground no caster hides from the light - farther from the shadow than
    an edge's tolerance - is lit as the ray-traced image has it: every tap
    of the percentage-closer filter unoccluded, visibility 1 (one occluded
    tap of the 49 would be 0.98)."""
    xy, traced, mapped = pillar["xy"], pillar["traced"], pillar["mapped"]
    margin = edge_tolerance(pillar["face_size"], (PILLAR_HALF + 0.1, 0.12, 0.0), (0.0, 1.0, 0.0))
    polygon = shadow_polygon()
    away = np.abs(xy[..., 1]) > polygon[:, 1].max() + margin
    assert away.sum() >= 2 * PILLAR_RES[0] and traced[away].min() == 1.0
    assert mapped[away].min() >= 1.0 - 0.5 / 49, mapped[away].min()
