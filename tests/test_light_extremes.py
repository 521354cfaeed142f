"""Light parameters at their extremes stay finite and right (issue 8, part 3).

Every extreme is checked twice.  On whole images, the GPU preview at its
final level and the CPU reference render - both with shadows off, over the
same visibility samples, per-sample shading (oracle step 3 of docs/architecture.md
section 5) - give finite images that agree to ~1e-5, with nothing reported
non-finite on the way; one baked shot serves every case through live
`PreviewSession` edits.  And where the value is derivable in closed form it
is derived: either as an exact relation between two images (exposure e
scales by 2^e, a colour temperature tints by USD's own blackbody, a cone of
180 degrees is no cone) or, where the light's geometry must be known
exactly, by running the light program in the numpy interpreter on literal
shading points and comparing with the UsdLux formula
(usdLux/schema.usda of usd-core 26.11).

The semantics this file fixes where the schema leaves an edge open:

* ``shaping:cone:angle`` 0: the schema says emission at an off-axis angle
  at or below the cone angle is unaltered (softness 0), so a cone of 0 passes
  the light exactly on its axis and nothing else; with softness 1 the smooth
  start equals the cutoff and the same hard edge applies (GLSL's smoothstep
  is undefined there, so the light shader never asks it).
* ``normalize`` divides by the world-space area; a light of zero area is its
  limit with the power held: a sphere becomes an isotropic point of
  intensity ``L/4`` (power ``pi L``), a rect or disk a Lambertian point
  (``I = L cos``), a line light a point of ``I = L sin(axis angle) / pi``.
  Without ``normalize`` a zero-size light emits nothing.
* NaN or Inf on a light - authored, or set live - is refused with an error
  naming the attribute, and a live edit that is refused leaves the image as
  it was.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, UsdLux

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.bake.scene import Light, Scene
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.blackbody import blackbody_rgb
from lightspeed.specialize.diagnostics import Diagnostics, InputError, LightspeedError
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.ir_builder import ProgramBuilder, color, dot, normalize, vmax
from lightspeed.specialize.light_shaders import lower_light
from lightspeed.specialize.shading_points import ShadingPoints, ShadingServices

from stage_factory import add_light, add_quad, add_top_camera, new_stage, preview_material

S = 2
RES = (16, 16)
VIEW = 4.0
LIGHT_SAMPLES = 2
FILTER = PixelFilter("box", 1.0)
REFERENCE = ReferenceSettings(samples=S, light_samples=LIGHT_SAMPLES, shadows=False,
                              pixel_filter=FILTER)
# Oracle step 3 at per-sample shading: float32 on both sides.
RTOL = 1e-5
LUMA = np.array([0.2126, 0.7152, 0.0722])

SPOT, BULB, PANEL, DISK, TUBE, SUN = (f"/World/Lights/{name}" for name in (
    "Spot", "Bulb", "Panel", "Disk", "Tube", "Sun"))
ALL_LIGHTS = (SPOT, BULB, PANEL, DISK, TUBE, SUN)


# ---------------------------------------------------------------------------
# shots: one bake, live edits


@dataclass
class Shot:
    """A baked shot and its open preview, with the lights as the stage
    authored them, so each test starts a light from its authored state and
    compares the preview of that light with the reference render of the
    same light."""

    scene: Scene
    session: PreviewSession
    authored: dict[str, Light] = field(default_factory=dict)

    def light(self, path: str) -> Light:
        return self.session.scene_lights[path][1]

    def attribute(self, path: str, name: str) -> str:
        return self.authored[path].param_paths.get(name, f"{path}.inputs:{name}")

    def edit(self, path: str, params: dict | None = None, **changes) -> Light:
        """The light as authored, then ``params`` set live one by one
        (``changes`` replace fields of the Light, e.g. ``has_shaping``)."""
        self.session.update_light(replace(self.authored[path], **changes))
        for name, value in (params or {}).items():
            assert self.session.set(self.attribute(path, name), value) == "light"
        return self.light(path)

    def preview(self, path: str) -> np.ndarray:
        return self.session.render_light_groups("final")[path][..., :3].astype(np.float64)

    def reference(self, path: str) -> np.ndarray:
        # Every light, in the preview's order: a light's samples are seeded
        # by its index.
        lights = [self.light(light.path) for light in self.scene.lights]
        diagnostics = Diagnostics()
        result = render_reference(replace(self.scene, lights=lights), REFERENCE, diagnostics)
        assert not diagnostics.by_category("non-finite"), diagnostics.warnings
        return result.lights[path][..., :3].astype(np.float64)

    def agreed(self, path: str) -> np.ndarray:
        """The light's image: finite in the preview and the reference, the
        two equal to float32 precision."""
        preview, reference = self.preview(path), self.reference(path)
        assert np.isfinite(preview).all() and np.isfinite(reference).all()
        # The session zeroes a non-finite pixel only with a report.
        assert not self.session.diagnostics.by_category("non-finite")
        scale = np.abs(reference).max()
        np.testing.assert_allclose(preview, reference, rtol=RTOL, atol=1e-6 * scale + 1e-30,
                                   err_msg=path)
        return preview


def open_shot(stage_path: Path) -> Shot:
    scene = sync_stage(str(stage_path), motion_samples=S * S)
    bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S, pixel_filter=FILTER,
                                            light_samples=LIGHT_SAMPLES))
    session = PreviewSession(scene, bake, shadows=False)
    return Shot(scene, session, {light.path: light for light in scene.lights})


def top_stage(directory: Path) -> Path:
    """A glossy dielectric plane (GGX, Schlick) seen from straight above,
    lit by one light of each kind with every input the tests edit authored."""
    path = directory / "lights.usda"
    stage = new_stage(path)
    add_top_camera(stage, VIEW, RES)
    ground = preview_material(stage, "/World/Looks/Glossy", diffuseColor=(0.5, 0.5, 0.5),
                              roughness=0.4)
    add_quad(stage, "/World/Ground", 50.0, material=ground)
    add_light(stage, "sphere", SPOT, (0.2, -0.1, 1.5), radius=0.3, intensity=2.0,
              shaping__cone__angle=90.0, shaping__cone__softness=0.0, shaping__focus=0.0,
              shaping__focusTint=(0.0, 0.0, 0.0))
    add_light(stage, "sphere", BULB, (-0.4, 0.6, 1.2), radius=0.2, intensity=3.0,
              normalize=False, treatAsPoint=False)
    add_light(stage, "rect", PANEL, (0.5, 0.5, 1.0), width=0.8, height=0.5, normalize=False)
    add_light(stage, "disk", DISK, (-0.5, -0.5, 1.0), radius=0.3, normalize=False)
    add_light(stage, "cylinder", TUBE, (0.0, 0.8, 0.8), length=1.0, radius=0.1,
              normalize=False, treatAsLine=False)
    add_light(stage, "distant", SUN, rotate_xyz=(30.0, 0.0, 0.0), angle=0.0, intensity=1.0,
              enableColorTemperature=False, colorTemperature=6500.0)
    stage.GetRootLayer().Save()
    return path


@pytest.fixture(scope="module")
def top(tmp_path_factory):
    shot = open_shot(top_stage(tmp_path_factory.mktemp("extremes")))
    yield shot
    shot.session.release()


# ---------------------------------------------------------------------------
# the light program alone, on literal shading points (closed forms)


def probe_program():
    """A surface returning the irradiance estimate sum_k Cl_k max(N.L_k, 0)."""
    b = ProgramBuilder("test:irradiance", "surface")
    e = b.var("E", color(0.0))
    with b.illuminance():
        b.set(e, e.ref() + b.light("Cl") * vmax(dot(normalize(b.global_("N")), b.light("L")),
                                                0.0))
    b.output("Ci", e.ref())
    return b.build()


PROBE = probe_program()


def light_at(kind: str, params: dict, height: float, shaping: bool = False) -> Light:
    """A light at (0, 0, height), its -Z axis pointing down at the plane."""
    m = np.eye(4)
    m[3, 2] = height
    return Light(path=f"/Lights/{kind}", light_id=1, type=kind, transform=m,
                 params=dict(params), param_paths={}, has_shaping=shaping,
                 has_shadow_api=False, light_link=np.ones(2, bool),
                 shadow_link=np.ones(2, bool))


def irradiance(light: Light, xs, samples: int = 8) -> np.ndarray:
    """E at the ground points (x, 0, 0) under normal +Z, float64 (n, 3)."""
    P = np.array([[x, 0.0, 0.0] for x in xs], np.float32)
    n = len(P)
    N = np.tile(np.float32([0.0, 0.0, 1.0]), (n, 1))
    g = {"P": P, "N": N, "Ng": N.copy(), "I": -N, "time": np.zeros(n, np.float32),
         "seed": np.arange(n, dtype=np.int64) * 7 + 3, "prim_id": np.ones(n, np.int64)}
    diagnostics = Diagnostics()
    program = lower_light(light, samples)
    out = run_program(PROBE, ShadingPoints(n, g, ShadingServices()),
                      lights=[LightInstance(program.program, program.bindings, program.samples,
                                            0)], diagnostics=diagnostics)["Ci"]
    assert not diagnostics.by_category("non-finite"), diagnostics.warnings
    assert np.isfinite(out).all()
    return np.asarray(out, np.float64)


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def usdlux_cone(theta, angle_deg, softness):
    """The ShapingAPI cone factor as the schema defines it; at softness 0 a
    hard cut that keeps angles at or below the cone."""
    cutoff = math.radians(angle_deg)
    start = cutoff * (1.0 - softness)
    if start >= cutoff:
        return np.where(theta > cutoff, 0.0, 1.0)
    return 1.0 - smoothstep(start, cutoff, theta)


# ---------------------------------------------------------------------------
# exposure


@pytest.mark.parametrize("exposure", [-30.0, 30.0])
@pytest.mark.parametrize("path", ALL_LIGHTS)
def test_exposure_scales_the_light_by_exactly_two_to_the_exposure(top, path, exposure):
    top.edit(path)
    base = top.agreed(path)
    top.edit(path, {"exposure": exposure})
    scaled = top.agreed(path)
    assert base.max() > 0
    # A power of two scales every float32 product exactly while nothing nears
    # float32's limits (here 2^30 times at most ~10, 2^-30 times ~1e-3).
    np.testing.assert_allclose(scaled, base * 2.0 ** exposure, rtol=1e-6, atol=0.0)


def test_an_exposure_whose_radiance_overflows_float32_is_refused(top):
    top.edit(SUN)
    before = top.session.render_level("final").copy()
    attribute = top.attribute(SUN, "exposure")
    with pytest.raises(LightspeedError, match=re.escape(attribute)):
        top.session.set(attribute, 128.0)  # 2^128 is past float32's largest finite value
    np.testing.assert_array_equal(top.session.render_level("final"), before)


@pytest.mark.parametrize("exposure", [-30.0, 30.0])
def test_a_camera_exposure_of_30_stops_scales_preview_and_reference_alike(tmp_path, exposure):
    """The camera's exposure is the image's scale, 2^e at the default ISO,
    time and f-stop (docs/architecture.md 4): through sync, bake and the resolve's
    float32 multiply, +-30 stops scale the preview as they scale the
    reference, and nothing overflows or flushes to zero."""
    from pxr import UsdGeom

    images = {}
    for stops in (0.0, exposure):
        folder = tmp_path / f"e{stops:+g}"
        folder.mkdir()
        path = folder / "exposed.usda"
        stage = new_stage(path)
        camera = add_top_camera(stage, VIEW, RES)
        UsdGeom.Camera(camera).CreateExposureAttr(stops)
        add_quad(stage, "/World/Ground", 50.0, material=preview_material(
            stage, "/World/Looks/Glossy", diffuseColor=(0.5, 0.5, 0.5), roughness=0.4))
        add_light(stage, "sphere", BULB, (-0.4, 0.6, 1.2), radius=0.2, intensity=3.0)
        stage.GetRootLayer().Save()
        scene = sync_stage(str(path), motion_samples=S * S)
        assert scene.camera.exposure_scale == 2.0 ** stops
        bake, _ = bake_shot(scene, BakeSettings(samples=S, shading_rate=1.0 / S,
                                                pixel_filter=FILTER, light_samples=LIGHT_SAMPLES))
        with PreviewSession(scene, bake, shadows=False) as session:
            preview = session.render_level("final")[..., :3].astype(np.float64)
            assert not session.diagnostics.by_category("non-finite")
        reference = render_reference(scene, REFERENCE).beauty[..., :3].astype(np.float64)
        np.testing.assert_allclose(preview, reference, rtol=RTOL,
                                   atol=1e-6 * np.abs(reference).max())
        images[stops] = preview
    assert images[0.0].max() > 0
    np.testing.assert_allclose(images[exposure], images[0.0] * 2.0 ** exposure, rtol=1e-6)


# ---------------------------------------------------------------------------
# colour temperature


def test_the_blackbody_is_finite_luminance_one_and_bluer_with_temperature():
    kelvin = np.linspace(1000.0, 40000.0, 3901)
    rgb = blackbody_rgb(kelvin).astype(np.float64)
    assert np.isfinite(rgb).all() and (rgb >= 0).all()
    np.testing.assert_allclose(rgb @ LUMA, 1.0, atol=1e-3)  # as blackbody.py documents
    # Hue runs from red to blue: red/green never rises, blue/green never
    # falls but for USD's own wiggle where blue is under 1e-3 (1600-1700 K).
    assert (np.diff(rgb[:, 0] / rgb[:, 1]) <= 0).all()
    falls = np.diff(rgb[:, 2] / rgb[:, 1]) < 0
    assert (rgb[1:][falls, 2] < 1e-3).all()
    red, blue = rgb[0], rgb[-1]
    assert red[0] > red[1] > red[2]  # 1000 K: red
    assert blue[2] > blue[1] > blue[0]  # 40000 K (USD clamps at 10000 K): blue-ish


@pytest.mark.parametrize("kelvin", [1000.0, 40000.0])
@pytest.mark.parametrize("path", [SUN, SPOT])
def test_a_colour_temperature_extreme_tints_the_light_by_the_usd_blackbody(top, path, kelvin):
    top.edit(path)
    white = top.agreed(path)
    top.edit(path, {"enableColorTemperature": True, "colorTemperature": kelvin})
    tinted = top.agreed(path)
    usd = np.asarray(UsdLux.BlackbodyTemperatureAsRgb(kelvin), np.float64)
    np.testing.assert_allclose(tinted, white * usd, rtol=1e-5, atol=1e-6 * white.max())


# ---------------------------------------------------------------------------
# cone and softness


@pytest.mark.parametrize("softness", [0.0, 1.0])
@pytest.mark.parametrize("angle", [0.0, 180.0])
def test_cone_extremes_agree_between_preview_and_reference(top, angle, softness):
    top.edit(SPOT, {"shaping:cone:angle": angle, "shaping:cone:softness": softness})
    image = top.agreed(SPOT)
    if angle == 0.0:
        # No jittered shading point lies exactly on the axis.
        assert not image.any()
    else:
        assert image.min() > 0


def test_a_cone_of_180_degrees_without_softness_is_no_cone(top):
    top.edit(SPOT, has_shaping=False)
    unshaped = top.agreed(SPOT)
    top.edit(SPOT, {"shaping:cone:angle": 180.0, "shaping:cone:softness": 0.0})
    np.testing.assert_allclose(top.agreed(SPOT), unshaped, rtol=1e-6, atol=0.0)


POINT_SPOT = {"radius": 0.1, "intensity": 4.0, "treatAsPoint": True, "specular": 0.0}
POINT_INTENSITY = 4.0 * math.pi * 0.1 ** 2  # treatAsPoint keeps the sphere's L pi r^2


def point_irradiance(xs, height):
    """E = I cos / d^2 under a point of intensity POINT_INTENSITY at (0, 0, h)."""
    xs = np.asarray(xs, np.float64)
    d2 = xs * xs + height * height
    return POINT_INTENSITY * (height / np.sqrt(d2)) / d2


@pytest.mark.parametrize("softness", [0.0, 1.0])
def test_a_cone_of_0_degrees_passes_the_light_exactly_on_its_axis(softness):
    spot = light_at("sphere", {**POINT_SPOT, "shaping:cone:angle": 0.0,
                               "shaping:cone:softness": softness}, 2.0, shaping=True)
    e = irradiance(spot, [0.0, 1e-3, 0.5])
    np.testing.assert_allclose(e[0], point_irradiance([0.0], 2.0)[0], rtol=1e-6)
    assert not e[1:].any()


@pytest.mark.parametrize("angle, softness", [(40.0, 0.0), (40.0, 0.5), (40.0, 1.0),
                                             (180.0, 1.0)])
def test_the_cone_follows_the_usdlux_smoothstep(angle, softness):
    height = 1.0
    xs = np.tan(np.radians(np.linspace(0.0, 85.0, 35) + 0.3))  # none on the cutoff
    spot = light_at("sphere", {**POINT_SPOT, "shaping:cone:angle": angle,
                               "shaping:cone:softness": softness}, height, shaping=True)
    theta = np.arctan2(xs, height)
    expected = point_irradiance(xs, height) * usdlux_cone(theta, angle, softness)
    np.testing.assert_allclose(irradiance(spot, xs)[:, 0], expected, rtol=2e-4,
                               atol=1e-6 * expected.max())


# ---------------------------------------------------------------------------
# focus


FOCUS_TINT = (0.2, 0.5, 1.0)


def test_focus_of_1e3_is_the_usdlux_power_blended_to_the_tint():
    height = 1.0
    xs = np.array([0.0, 0.01, 0.05, 0.1, 0.5, 3.0, 1e3])
    spot = light_at("sphere", {**POINT_SPOT, "shaping:focus": 1e3,
                               "shaping:focusTint": FOCUS_TINT}, height, shaping=True)
    cos_off = height / np.sqrt(xs * xs + height * height)
    factor = np.asarray(FOCUS_TINT) + (1.0 - np.asarray(FOCUS_TINT)) * (cos_off ** 1e3)[:, None]
    expected = point_irradiance(xs, height)[:, None] * factor
    # cos^1000 carries 1000 times cos's float32 rounding.
    np.testing.assert_allclose(irradiance(spot, xs), expected, rtol=2e-4, atol=1e-30)


def test_focus_of_1e3_agrees_between_preview_and_reference(top):
    top.edit(SPOT)
    plain = top.agreed(SPOT)
    top.edit(SPOT, {"shaping:focus": 1e3, "shaping:focusTint": FOCUS_TINT})
    focused = top.agreed(SPOT)
    # Far off the axis only the tint remains; nowhere is it brighter.
    assert (focused <= plain * (1.0 + 1e-6)).all()
    corner = (0, 0)
    np.testing.assert_allclose(focused[corner] / plain[corner], FOCUS_TINT, rtol=1e-3)


def test_a_white_focus_tint_disables_focus(top):
    top.edit(SPOT)
    plain = top.agreed(SPOT)
    top.edit(SPOT, {"shaping:focus": 1e3, "shaping:focusTint": (1.0, 1.0, 1.0)})
    np.testing.assert_allclose(top.agreed(SPOT), plain, rtol=1e-6, atol=0.0)


# ---------------------------------------------------------------------------
# lights of vanishing size, normalized or not, as points and lines

SIZE_CASES = {
    "sphere": (BULB, ("radius",), {}),
    "point": (BULB, ("radius",), {"treatAsPoint": True}),
    "rect": (PANEL, ("width", "height"), {}),
    "disk": (DISK, ("radius",), {}),
    "cylinder": (TUBE, ("radius",), {}),
    "line": (TUBE, ("radius",), {"treatAsLine": True}),
}


def sized(case: str, size: float, normalized: bool) -> tuple[str, dict]:
    path, sizes, extra = SIZE_CASES[case]
    return path, {**extra, "normalize": normalized, **{name: size for name in sizes}}


@pytest.mark.parametrize("normalized", [False, True])
@pytest.mark.parametrize("case", list(SIZE_CASES))
def test_a_light_shrunk_to_nothing_stays_finite_and_tends_to_its_limit(top, case, normalized):
    path, params = sized(case, 1e-6, normalized)
    top.edit(path, params)
    tiny = top.agreed(path)
    path, params = sized(case, 0.0, normalized)
    top.edit(path, params)
    zero = top.agreed(path)
    if normalized:
        # The power is held: the zero-size light is the limit of the tiny one.
        assert zero.min() > 0
        np.testing.assert_allclose(zero, tiny, rtol=1e-4)
    else:
        assert not zero.any()  # no area, no light


def test_a_normalized_sphere_shrunk_to_nothing_is_its_point_light(top):
    top.edit(BULB, {"radius": 0.0, "normalize": True})
    sampled = top.agreed(BULB)
    assert sampled.min() > 0
    top.edit(BULB, {"radius": 0.0, "normalize": True, "treatAsPoint": True})
    np.testing.assert_allclose(top.agreed(BULB), sampled, rtol=1e-5)


INTENSITY = 3.0
HEIGHT = 1.5
XS = np.array([0.0, 0.4, 1.0, 3.0])


def zero_size_limit(case: str) -> np.ndarray:
    """E at (x, 0, 0) from a normalized light of zero size at (0, 0, HEIGHT)
    facing down: the UsdLux radiance L / area over a vanishing area."""
    d2 = XS * XS + HEIGHT * HEIGHT
    cos = HEIGHT / np.sqrt(d2)  # at the receiver, from the axis, and sin to the X axis
    if case in ("sphere", "point"):
        return INTENSITY / 4.0 * cos / d2  # isotropic, I = L / 4 (power pi L)
    if case in ("rect", "disk"):
        return INTENSITY * cos * cos / d2  # Lambertian point, I = L cos
    return INTENSITY * cos * cos / (math.pi * d2)  # line of no length, I = L sin / pi


LIMIT_CASES = {"sphere": ("sphere", ("radius",), {}),
               "point": ("sphere", ("radius",), {"treatAsPoint": True}),
               "rect": ("rect", ("width", "height"), {}),
               "disk": ("disk", ("radius",), {}),
               "line": ("cylinder", ("radius", "length"), {"treatAsLine": True})}


@pytest.mark.parametrize("size", [0.0, 1e-6])
@pytest.mark.parametrize("case", list(LIMIT_CASES))
def test_a_normalized_light_of_zero_size_keeps_its_power(case, size):
    kind, sizes, extra = LIMIT_CASES[case]
    params = {"intensity": INTENSITY, "normalize": True, **extra,
              **{name: size for name in sizes}}
    expected = zero_size_limit(case)
    np.testing.assert_allclose(irradiance(light_at(kind, params, HEIGHT), XS)[:, 0], expected,
                               rtol=1e-5)
    params["normalize"] = False
    assert not irradiance(light_at(kind, {**params, **{n: 0.0 for n in sizes}}, HEIGHT),
                          XS).any()


@pytest.mark.parametrize("angle", [1e-30, 1e-6])
def test_a_normalized_distant_light_of_vanishing_angle_delivers_its_intensity(angle):
    # Schema property 1: normalized, intensity is the illuminance on a
    # surface facing the light, whatever the angle.
    sun = light_at("distant", {"intensity": 2.0, "angle": angle, "normalize": True}, 5.0)
    np.testing.assert_allclose(irradiance(sun, [0.0, 1.0]), 2.0, rtol=1e-6)


# ---------------------------------------------------------------------------
# grazing: camera and light 89.9 degrees from the normal

GRAZING = 89.9
GRAZING_RES = (8, 8)
GRAZING_VIEW = 2.0
ROUGHNESS = {"left": 0.4, "right": 0.1}  # the plane's two halves, x < 0 and x > 0
KD = 0.5
F0 = ((1.0 - 1.5) / (1.0 + 1.5)) ** 2  # UsdPreviewSurface's default ior 1.5


def rotation_x(degrees: float) -> np.ndarray:
    """Row-vector rotation about +X (USD's rotateX)."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def grazing_stage(directory: Path) -> Path:
    """An orthographic camera looking down at GRAZING degrees from the
    plane's normal (towards +Y): every pixel sees the plane with the same
    N.V = cos(89.9 deg) ~ 1.7e-3, so a 2 x 2 view spans ~1100 units of
    plane.  The plane's halves are glossy dielectrics of two roughnesses."""
    path = directory / "grazing.usda"
    stage = new_stage(path)
    cam = add_top_camera(stage, GRAZING_VIEW, GRAZING_RES, height=0.0)
    distance = 1000.0
    view = np.array([0.0, 0.0, -1.0]) @ rotation_x(GRAZING)
    cam.GetPrim().GetAttribute("xformOp:translate").Set(Gf.Vec3d(*(-distance * view)))
    cam.AddRotateXOp().Set(GRAZING)
    cam.CreateClippingRangeAttr(Gf.Vec2f(1.0, 4000.0))
    for side, sign in (("left", -1.0), ("right", 1.0)):
        look = preview_material(stage, f"/World/Looks/{side}", diffuseColor=(KD, KD, KD),
                                roughness=ROUGHNESS[side])
        add_quad(stage, f"/World/{side}", 2000.0, center=(sign * 2000.0, 0.0), material=look)
    add_light(stage, "distant", SUN, angle=0.0, intensity=1.0)
    stage.GetRootLayer().Save()
    return path


@pytest.fixture(scope="module")
def grazing(tmp_path_factory):
    shot = open_shot(grazing_stage(tmp_path_factory.mktemp("grazing")))
    yield shot
    shot.session.release()


def preview_surface_radiance(normal, view, light, roughness) -> np.ndarray:
    """UsdPreviewSurface lit by a unit distant light, from its specification
    in float64: Lambert kd/pi N.L plus GGX D G F / (4 N.L N.V) times N.L, with
    Smith's G1 and Schlick's F (F0 from ior, F90 = 1)."""
    n_dot_l, n_dot_v = normal @ light, normal @ view
    if n_dot_l <= 0.0:
        return np.zeros(3)
    half = (light + view) / np.linalg.norm(light + view)
    alpha = roughness * roughness
    a2 = alpha * alpha
    d = a2 / (math.pi * ((normal @ half) ** 2 * (a2 - 1.0) + 1.0) ** 2)

    def g1(x):
        return 2.0 * x / (x + math.sqrt(a2 + (1.0 - a2) * x * x))

    fresnel = F0 + (1.0 - F0) * (1.0 - view @ half) ** 5
    return np.full(3, KD / math.pi * n_dot_l + fresnel * d * g1(n_dot_l) * g1(n_dot_v)
                   / (4.0 * n_dot_v))


# Light rotations about X: the mirror direction of the camera (the GGX peak,
# H = N), the camera's own direction (H = V), the horizon, just below it.
LIGHT_TILTS = {"mirror": -GRAZING, "behind the camera": GRAZING, "horizon": -90.0,
               "below the horizon": -90.1}


@pytest.mark.parametrize("where", list(LIGHT_TILTS))
def test_grazing_light_and_view_stay_finite_and_match_the_preview_surface(grazing, where):
    grazing.edit(SUN)
    m = np.eye(4)
    m[:3, :3] = rotation_x(LIGHT_TILTS[where])
    grazing.session.set_light_transform(SUN, m)
    image = grazing.agreed(SUN)
    camera = np.asarray(grazing.scene.camera.transforms[0], np.float64)
    view = -(np.array([0.0, 0.0, -1.0]) @ camera[:3, :3])
    view /= np.linalg.norm(view)
    light = -(np.array([0.0, 0.0, -1.0]) @ m[:3, :3])  # towards the light
    normal = np.array([0.0, 0.0, 1.0])
    assert normal @ view == pytest.approx(math.cos(math.radians(GRAZING)), rel=1e-4)
    columns = GRAZING_RES[0] // 2
    for side, pixels in (("left", image[:, :columns]), ("right", image[:, columns:])):
        expected = preview_surface_radiance(normal, view, light, ROUGHNESS[side])
        np.testing.assert_allclose(pixels, np.broadcast_to(expected, pixels.shape), rtol=1e-3,
                                   atol=1e-9 * expected.max(), err_msg=side)
    if where in ("mirror", "behind the camera"):
        assert image.min() > 0
    if where == "below the horizon":
        assert not image.any()


# ---------------------------------------------------------------------------
# NaN and Inf on a light: refused, naming the attribute

NAN, INF = float("nan"), float("inf")
NON_FINITE = [("intensity", NAN), ("intensity", INF), ("exposure", NAN), ("exposure", -INF),
              ("color", (NAN, 1.0, 1.0)), ("color", (1.0, INF, 1.0)),
              ("colorTemperature", NAN), ("colorTemperature", INF),
              ("shaping:cone:angle", NAN), ("shaping:cone:angle", INF),
              ("radius", NAN), ("radius", INF)]


def case_id(case) -> str:
    name, value = case
    return f"{name}={value}"


def key_light_stage(directory: Path) -> tuple:
    path = directory / "key.usda"
    stage = new_stage(path)
    add_top_camera(stage, VIEW, RES)
    add_quad(stage, "/World/Ground", 5.0, material=preview_material(stage, "/World/Looks/M"))
    light = add_light(stage, "sphere", "/World/Lights/Key", (0.0, 0.0, 2.0), radius=0.3,
                      shaping__cone__angle=60.0, enableColorTemperature=True)
    return path, stage, light


@pytest.mark.parametrize("case", NON_FINITE, ids=case_id)
def test_a_non_finite_light_input_is_refused_at_sync_naming_it(tmp_path, case):
    name, value = case
    path, stage, light = key_light_stage(tmp_path)
    attribute = light.GetPrim().GetAttribute(f"inputs:{name}")
    attribute.Set(Gf.Vec3f(*value) if isinstance(value, tuple) else value)
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=re.escape(f"/World/Lights/Key.inputs:{name}")):
        sync_stage(str(path))


@pytest.mark.parametrize("translate", [(NAN, 0.0, 0.0), (0.0, INF, 0.0)])
def test_a_non_finite_light_transform_is_refused_at_sync_naming_the_op(tmp_path, translate):
    path, stage, light = key_light_stage(tmp_path)
    light.GetPrim().GetAttribute("xformOp:translate").Set(Gf.Vec3d(*translate))
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=re.escape("/World/Lights/Key.xformOp:translate")):
        sync_stage(str(path))


@pytest.mark.parametrize("case", NON_FINITE, ids=case_id)
def test_a_non_finite_live_edit_is_refused_and_the_image_kept(top, case):
    name, value = case
    top.edit(SPOT)
    before = top.session.render_level("final").copy()
    attribute = top.attribute(SPOT, name)
    with pytest.raises(LightspeedError, match=re.escape(attribute)):
        top.session.set(attribute, value)
    assert top.light(SPOT).params == top.authored[SPOT].params
    np.testing.assert_array_equal(top.session.render_level("final"), before)


@pytest.mark.parametrize("bad", [NAN, INF])
def test_a_non_finite_or_singular_live_transform_is_refused_and_the_image_kept(top, bad):
    top.edit(SPOT)
    before = top.session.render_level("final").copy()
    for broken in (np.where(np.eye(4) == 1, bad, 0.0), np.diag([0.0, 0.0, 0.0, 1.0])):
        with pytest.raises(LightspeedError, match=re.escape(f"{SPOT}.xformOp")):
            top.session.set_light_transform(SPOT, broken)
    np.testing.assert_array_equal(top.light(SPOT).transform, top.authored[SPOT].transform)
    np.testing.assert_array_equal(top.session.render_level("final"), before)


def test_the_reference_renderer_refuses_a_non_finite_light_too(top):
    spot = top.authored[SPOT]
    broken = replace(spot, params={**spot.params, "intensity": NAN})
    with pytest.raises(InputError, match=re.escape(top.attribute(SPOT, "intensity"))):
        render_reference(replace(top.scene, lights=[broken]), REFERENCE)
