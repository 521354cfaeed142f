"""NaN and Inf: rejected on the way in, never an unreported pixel on the way out.

Issue 8: "NaN and Inf in attributes (rejected with a clear error). No NaN or
Inf ever reaches an output pixel without being reported."

On the way in, every attribute the renderer reads that can hold a float -
mesh points, velocities, normals, primvars, xform ops (on the prim or an
ancestor), implicit-gprim sizes, PointInstancer positions, orientations and
scales, every camera length and exposure input, material inputs (direct,
through an interface input, a texture's scale), the render settings' pixel
aspect and a resolution authored with the wrong type - is checked at sync:
a NaN or Inf raises `InputError` whose message names the attribute holding
it (the prim path is its prefix), and the ``lightspeed render`` / ``bake``
commands exit 1 with that message on stderr.

On the way out, the reference renderer zeroes and reports non-finite pixels
(`bake/reference_render.py`); the GPU preview does the same in
`PreviewSession` for every image it hands back.  The generated shaders
write 0 for a shading sample whose colour is not finite (`glsl_codegen`'s
``ls_finite``: the light cache must not hold an Inf) and flag it in the
pass's alpha, and the resolve makes a pixel a flagged sample reaches NaN,
so the session reports it too.  What else can reach a pixel is made after
shading: the light cache's sums and the resolve's exposure.  The tests
drive all three - the exposure uniform set to Inf straight into the graph
(past the camera's validation), a finite emission at float32's largest
value whose sum with a light overflows, and a light bright enough that the
lit surface overflows inside its shader - and check the report (count and
first pixel equal to the raw graph image's) and that exactly those values
became 0.
The EXR writer, last, reports (and flags in the part's header) every part
that still holds NaN/Inf: it writes what it is given, never silently.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.image_output import read_exr_parts, write_exr
from lightspeed.bake.reference_render import RenderResult
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.cli import main
from lightspeed.delegate.preview_session import PreviewSession
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics, InputError

from stage_factory import add_light, add_quad, add_top_camera, new_stage, preview_material

NAN, INF = float("nan"), float("inf")
RES = (12, 8)
GROUND, BALL = "/World/Ground", "/World/Ball"
GROUND_LOOK, BALL_LOOK = "/World/Looks/Ground", "/World/Looks/Ball"
ROUGHNESS = f"{BALL_LOOK}/Surface.inputs:roughness"
EMISSION = f"{BALL_LOOK}/Surface.inputs:emissiveColor"


def build_stage(path: Path) -> Usd.Stage:
    """A ground quad with authored normals, st, displayColor and a
    translate op; a sphere with its own material; a textured emission whose
    UsdUVTexture has a scale; a perspective camera; one sphere light."""
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RES, height=6.0, projection="perspective")
    ground = preview_material(stage, GROUND_LOOK, diffuseColor=(0.6, 0.6, 0.6), roughness=0.5,
                              opacity=1.0)
    texture = UsdShade.Shader.Define(stage, f"{GROUND_LOOK}/Texture")
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set("")
    texture.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(1, 1, 1, 1))
    texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    UsdShade.Shader.Get(stage, f"{GROUND_LOOK}/Surface").CreateInput(
        "emissiveColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        texture.ConnectableAPI(), "rgb")
    quad = add_quad(stage, GROUND, 1.5, material=ground, st_scale=1.0)
    quad.CreateNormalsAttr([Gf.Vec3f(0, 0, 1)] * 4)
    quad.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    UsdGeom.PrimvarsAPI(quad).CreatePrimvar(
        "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.constant).Set(
        [Gf.Vec3f(1, 0.5, 0.25)])
    quad.AddTranslateOp().Set(Gf.Vec3d(0, 0, 0))
    ball = UsdGeom.Sphere.Define(stage, BALL)
    ball.CreateRadiusAttr(0.5)
    ball.AddTranslateOp().Set(Gf.Vec3d(0.3, 0.0, 0.5))
    UsdShade.MaterialBindingAPI.Apply(ball.GetPrim()).Bind(
        preview_material(stage, BALL_LOOK, diffuseColor=(0.8, 0.3, 0.2), roughness=0.4,
                         emissiveColor=(0.0, 0.0, 0.0)))
    add_light(stage, "sphere", "/World/Key", translate=(1.0, 1.0, 3.0), intensity=6.0,
              radius=0.3)
    return stage


def attr(stage: Usd.Stage, path: str) -> Usd.Attribute:
    found = stage.GetAttributeAtPath(path)
    assert found, path
    return found


def set_value(path: str, value):
    return lambda stage: attr(stage, path).Set(value)


def vec3s(*rows):
    return [Gf.Vec3f(*row) for row in rows]


def nan_velocities(stage):
    UsdGeom.Mesh.Get(stage, GROUND).CreateVelocitiesAttr().Set(vec3s(*[(NAN, 0, 0)] * 4))


def inf_parent_scale(stage):
    UsdGeom.Xformable(stage.GetPrimAtPath("/World")).AddScaleOp().Set(Gf.Vec3f(INF, 1, 1))


def instancer(name: str, bad):
    def edit(stage):
        inst = UsdGeom.PointInstancer.Define(stage, "/World/Crowd")
        box = UsdGeom.Cube.Define(stage, "/World/Crowd/Protos/Box")
        box.CreateSizeAttr(0.1)
        inst.CreatePrototypesRel().SetTargets([box.GetPath()])
        inst.CreateProtoIndicesAttr([0, 0])
        inst.CreatePositionsAttr(vec3s((0, 0, 1), (0.3, 0, 1)))
        getattr(inst, f"Create{name}Attr")().Set(bad)
    return edit


def nan_interface_input(stage):
    knob = UsdShade.Material.Get(stage, BALL_LOOK).CreateInput("rough", Sdf.ValueTypeNames.Float)
    knob.Set(NAN)
    UsdShade.Shader.Get(stage, f"{BALL_LOOK}/Surface").GetInput("roughness").ConnectToSource(knob)


def new_exposure_input(name: str, value):
    def edit(stage):
        stage.GetPrimAtPath("/World/Camera").CreateAttribute(
            name, Sdf.ValueTypeNames.Float).Set(value)
    return edit


CAMERA = "/World/Camera"
SETTINGS = "/Render/Settings"
# (what is authored, the attribute the error must name, the prim it must name)
CASES = {
    "mesh points": (set_value(f"{GROUND}.points", vec3s((NAN, 0, 0), (1, 0, 0), (1, 1, 0),
                                                       (0, 1, 0))), f"{GROUND}.points", GROUND),
    "mesh velocities": (nan_velocities, f"{GROUND}.velocities", GROUND),
    "normals": (set_value(f"{GROUND}.normals", vec3s(*[(0, 0, INF)] * 4)), f"{GROUND}.normals",
                GROUND),
    "displayColor": (set_value(f"{GROUND}.primvars:displayColor", vec3s((NAN, 0, 0))),
                     f"{GROUND}.primvars:displayColor", GROUND),
    "st": (set_value(f"{GROUND}.primvars:st", [Gf.Vec2f(0, 0), Gf.Vec2f(INF, 0),
                                               Gf.Vec2f(1, 1), Gf.Vec2f(0, 1)]),
           f"{GROUND}.primvars:st", GROUND),
    "translate op": (set_value(f"{GROUND}.xformOp:translate", Gf.Vec3d(NAN, 0, 0)),
                     f"{GROUND}.xformOp:translate", GROUND),
    "an ancestor's scale op": (inf_parent_scale, "/World.xformOp:scale", "/World/"),
    "sphere radius": (set_value(f"{BALL}.radius", NAN), f"{BALL}.radius", BALL),
    "instancer positions": (instancer("Positions", vec3s((0, 0, 1), (NAN, 0, 1))),
                            "/World/Crowd.positions", "/World/Crowd"),
    "instancer orientations": (instancer("Orientations", [Gf.Quath(1, 0, 0, 0),
                                                          Gf.Quath(NAN, 0, 0, 0)]),
                               "/World/Crowd.orientations", "/World/Crowd"),
    "instancer scales": (instancer("Scales", vec3s((1, 1, 1), (INF, 1, 1))),
                         "/World/Crowd.scales", "/World/Crowd"),
    "camera focalLength": (set_value(f"{CAMERA}.focalLength", NAN), f"{CAMERA}.focalLength",
                           CAMERA),
    "camera clippingRange": (set_value(f"{CAMERA}.clippingRange", Gf.Vec2f(0.1, INF)),
                             f"{CAMERA}.clippingRange", CAMERA),
    "camera horizontalAperture": (set_value(f"{CAMERA}.horizontalAperture", INF),
                                  f"{CAMERA}.horizontalAperture", CAMERA),
    "camera verticalAperture": (set_value(f"{CAMERA}.verticalAperture", NAN),
                                f"{CAMERA}.verticalAperture", CAMERA),
    "camera focusDistance": (set_value(f"{CAMERA}.focusDistance", NAN),
                             f"{CAMERA}.focusDistance", CAMERA),
    "camera fStop": (set_value(f"{CAMERA}.fStop", INF), f"{CAMERA}.fStop", CAMERA),
    "camera translate op": (set_value(f"{CAMERA}.xformOp:translate", Gf.Vec3d(0, 0, INF)),
                            f"{CAMERA}.xformOp:translate", CAMERA),
    "camera exposure": (new_exposure_input("exposure", INF), f"{CAMERA}.exposure", CAMERA),
    "camera exposure:iso": (new_exposure_input("exposure:iso", NAN), f"{CAMERA}.exposure:iso",
                            CAMERA),
    "material diffuseColor": (set_value(f"{GROUND_LOOK}/Surface.inputs:diffuseColor",
                                        Gf.Vec3f(NAN, 0, 0)),
                              f"{GROUND_LOOK}/Surface.inputs:diffuseColor", GROUND_LOOK),
    "material roughness": (set_value(ROUGHNESS, INF), ROUGHNESS, BALL_LOOK),
    "material opacity": (set_value(f"{GROUND_LOOK}/Surface.inputs:opacity", NAN),
                         f"{GROUND_LOOK}/Surface.inputs:opacity", GROUND_LOOK),
    "material interface input": (nan_interface_input, f"{BALL_LOOK}.inputs:rough", BALL_LOOK),
    "texture scale": (set_value(f"{GROUND_LOOK}/Texture.inputs:scale", Gf.Vec4f(1, INF, 1, 1)),
                      f"{GROUND_LOOK}/Texture.inputs:scale", GROUND_LOOK),
    "render settings pixelAspectRatio": (set_value(f"{SETTINGS}.pixelAspectRatio", NAN),
                                         f"{SETTINGS}.pixelAspectRatio", SETTINGS),
}


def authored(tmp_path: Path, edit) -> Path:
    path = tmp_path / "shot.usda"
    stage = build_stage(path)
    if edit is not None:
        edit(stage)
    stage.GetRootLayer().Save()
    return path


def test_the_stage_without_a_bad_value_syncs(tmp_path):
    """The control: every rejection below is the edited value's doing."""
    scene = sync_stage(str(authored(tmp_path, None)), motion_samples=2)
    assert {m.path for m in scene.meshes} == {GROUND, BALL}
    assert scene.materials and scene.lights


@pytest.mark.parametrize("case", list(CASES))
def test_a_non_finite_value_is_rejected_naming_its_prim_and_attribute(tmp_path, case):
    edit, attribute, prim = CASES[case]
    with pytest.raises(InputError) as caught:
        sync_stage(str(authored(tmp_path, edit)), motion_samples=2)
    message = str(caught.value)
    assert attribute in message and prim in message, message
    assert "finite" in message or "positive" in message, message


def test_an_ancestors_bad_op_names_the_prim_it_places(tmp_path):
    """/World's scale places everything: the error names the op, and the
    prim whose placement found it."""
    with pytest.raises(InputError, match=r"^/World\.xformOp:scale: .*it places /World/\w+"):
        sync_stage(str(authored(tmp_path, inf_parent_scale)))


def test_an_exposure_whose_linear_scale_overflows_float32_is_rejected(tmp_path):
    """2^200 is a finite double but Inf in the preview's float32."""
    with pytest.raises(InputError, match=r"/World/Camera\.exposure: .*float32"):
        sync_stage(str(authored(tmp_path, new_exposure_input("exposure", 200.0))))


def test_a_resolution_authored_as_floats_with_nan_is_rejected_naming_it(tmp_path):
    """``int2 resolution`` cannot hold NaN, but a layer can author the
    attribute with another type, and the schema reads that value back."""
    path = authored(tmp_path, None)
    text = path.read_text()
    assert "uniform int2 resolution = (12, 8)" in text
    bad = tmp_path / "float_resolution.usda"
    bad.write_text(text.replace("uniform int2 resolution = (12, 8)",
                                "uniform float2 resolution = (nan, 8)"))
    with pytest.raises(InputError, match=r"^/Render/Settings\.resolution: .*finite integers"):
        sync_stage(str(bad))


@pytest.mark.parametrize("command", ["render", "bake"])
def test_the_cli_exits_1_with_the_attribute_on_stderr(tmp_path, capsys, command):
    path = authored(tmp_path, set_value(ROUGHNESS, NAN))
    args = [command, str(path), "--samples", "1"]
    if command == "render":
        args += ["--out", str(tmp_path / "shot.exr")]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert f"lightspeed {command}: error: {ROUGHNESS}: roughness is not finite" in err, err
    assert not list(tmp_path.glob("*.exr")) and not (tmp_path / "shot.lightspeed.usda").exists()


# ------------------------------------------------------------ the GPU side
FLOAT32_MAX = float(np.finfo(np.float32).max)


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    scene = sync_stage(str(authored(tmp_path_factory.mktemp("finite"), None)))
    bake, _ = bake_shot(scene, BakeSettings(samples=1, light_samples=1,
                                            editable=(ROUGHNESS, EMISSION)))
    return scene, bake


def covered_by(bake, material: str) -> np.ndarray:
    """Pixels with an indirect-framebuffer entry on ``material``'s shading
    samples: where a value poisoned in that material can show."""
    block = next(b for b in bake.dfb.blocks if b.material == material)
    hits = np.zeros(bake.dfb.sample_count, bool)
    hits[block.samples] = True
    ifb = bake.ifb
    pixel = np.repeat(np.arange(len(ifb.offsets) - 1), np.diff(ifb.offsets))
    return np.bincount(pixel, weights=hits[ifb.sample] & (ifb.weight != 0),
                       minlength=bake.width * bake.height).reshape(bake.height, bake.width) > 0


def the_report(session) -> str:
    warnings = session.diagnostics.by_category("non-finite")
    assert len(warnings) == 1, warnings
    assert warnings[0].where == session.bake.stage_path
    return warnings[0].message


def assert_reported_and_zeroed(session, raw, image, what):
    """``image`` is ``raw`` (the graph's own image, read before the session
    saw it) with its NaN/Inf values set to 0, and the one report names the
    bake, what was rendered, the pixel count and the first such pixel in
    row-major order."""
    bad = ~np.isfinite(raw)
    pixels = bad.any(axis=-1)
    assert pixels.any(), "the set-up failed to drive a non-finite value into the image"
    row, col = np.argwhere(pixels)[0]
    message = the_report(session)
    assert session.bake.name in message and what in message, message
    assert f"{pixels.sum()} pixels were NaN/Inf (the first at x={col}, y={row})" in message
    assert np.isfinite(image).all()
    np.testing.assert_array_equal(image[bad], 0.0)
    np.testing.assert_array_equal(image[~bad], raw[~bad])


def test_an_inf_exposure_makes_every_pixel_non_finite_and_each_is_reported_and_zeroed(shot):
    """The resolve multiplies by the exposure: with the uniform at Inf (no
    camera syncs one) a lit pixel is Inf and a black one 0 x Inf = NaN, so
    every pixel is reported - (0, 0) first - and alpha, which the exposure
    does not scale, survives."""
    scene, bake = shot
    with PreviewSession(scene, bake, shadows=False) as session:
        clean = session.render_level("final").copy()
        session.graph.set_exposure(INF)
        raw = session.graph.render_level("final").copy()
        image = session.render_level("final")
        assert_reported_and_zeroed(session, raw, image, "level final")
        assert f"{bake.width * bake.height} pixels were NaN/Inf (the first at x=0, y=0)" in \
            the_report(session)
        np.testing.assert_array_equal(image[..., :3], 0.0)
        np.testing.assert_array_equal(image[..., 3], clean[..., 3])


def test_a_float32_overflow_of_finite_inputs_is_reported_and_zeroed(shot):
    """A finite edit - the ball's emission at float32's largest value -
    passes every input check, but the key light's contribution added to it
    overflows: those pixels are Inf, and only pixels that show the ball."""
    scene, bake = shot
    with PreviewSession(scene, bake, shadows=False) as session:
        session.set(EMISSION, (FLOAT32_MAX,) * 3)
        raw = session.graph.render_level("final").copy()
        frame = session.render()
        assert frame.level == "final"
        assert_reported_and_zeroed(session, raw, frame.image, "level final")
        bad = ~np.isfinite(raw).all(axis=-1)
        assert not (bad & ~covered_by(bake, BALL_LOOK)).any()


def test_a_shading_sample_whose_colour_overflows_is_reported_not_dropped(shot):
    """The ball's emission at float32's largest value, and the key light at
    1e36 (finite radiance, every input check passes): the lit ball is
    emission + ~1e33, past float32 - Inf inside the light's shader, which
    writes 0 there (the cache must not hold an Inf) and flags the sample.
    The resolve turns a pixel reached by a flagged sample into NaN, and the
    session reports it: every such pixel shows the ball."""
    scene, bake = shot
    with PreviewSession(scene, bake, shadows=False) as session:
        key = session.scene_lights["/World/Key"][1]
        session.set(EMISSION, (FLOAT32_MAX,) * 3)
        session.set(key.param_paths["intensity"], 1e36)
        raw = session.graph.render_level("final").copy()
        image = session.render_level("final")
        flagged = np.isnan(raw[..., :3]).all(axis=-1)
        assert flagged.any() and not (flagged & ~covered_by(bake, BALL_LOOK)).any()
        assert_reported_and_zeroed(session, raw, image, "level final")
        # Dimmed again, the flags leave the cache with the light's old
        # contribution (subtracted like its colour): no pixel is flagged.
        session.set(key.param_paths["intensity"], 6.0)
        assert not np.isnan(session.graph.render_level("final")).any()


def test_light_groups_and_the_display_image_are_guarded_too(shot):
    scene, bake = shot
    with PreviewSession(scene, bake, shadows=False) as session:
        session.graph.set_exposure(INF)
        groups = session.render_light_groups("final")
        assert set(groups) == {"/World/Key", "unlit"}
        assert all(np.isfinite(image).all() for image in groups.values())
        reports = [w.message for w in session.diagnostics.by_category("non-finite")]
        assert any("light group /World/Key" in m for m in reports), reports
        assert any("light group unlit" in m for m in reports), reports
    with PreviewSession(scene, bake, shadows=False) as session:
        session.graph.set_exposure(INF)
        rgb = session.display_image("final")
        assert rgb.dtype == np.uint8 and "level final" in the_report(session)


def test_a_non_finite_edit_of_a_material_parameter_is_refused(shot):
    scene, bake = shot
    with PreviewSession(scene, bake, shadows=False) as session:
        with pytest.raises(InputError, match=f"^{ROUGHNESS}: not finite"):
            session.set(ROUGHNESS, NAN)
        assert session.set(ROUGHNESS, 0.7) == "material"


# ------------------------------------------------------------- EXR writers
def render_result(beauty: np.ndarray) -> RenderResult:
    h, w = beauty.shape[:2]
    depth = np.full((h, w), np.inf, np.float32)  # nothing hit: the part's own value
    return RenderResult(w, h, beauty, depth, np.zeros((h, w, 3), np.float32),
                        np.zeros((h, w), np.uint32), {})


def test_the_exr_writer_never_writes_nan_silently(tmp_path):
    """The writer keeps what it is given (an EXR may hold NaN on purpose;
    renderers zero their own first) but reports every part that holds
    NaN/Inf - to the diagnostics, else as a RuntimeWarning - and flags it in
    the part's header.  Depth's +Inf is that part's "nothing hit"."""
    import OpenEXR

    beauty = np.ones((4, 5, 4), np.float32)
    beauty[1, 2, 0] = NAN
    beauty[3, 0, 1] = -INF
    loose = tmp_path / "loose.exr"
    with pytest.warns(RuntimeWarning, match="2 pixels of beauty are NaN/Inf"):
        write_exr(render_result(beauty), str(loose))
    diagnostics = Diagnostics()
    out = tmp_path / "reported.exr"
    write_exr(render_result(beauty), str(out), diagnostics=diagnostics)
    [warning] = diagnostics.by_category("non-finite")
    assert warning.where == str(out) and "2 pixels of beauty" in warning.message
    for path in (loose, out):
        parts = read_exr_parts(str(path))
        assert np.isnan(parts["beauty"]["R"][1, 2]) and np.isneginf(parts["beauty"]["G"][3, 0])
        assert np.isinf(parts["depth"]["Z"]).all()
        headers = {p.name(): p.header for p in OpenEXR.File(str(path)).parts}
        assert headers["beauty"]["lightspeed:nonFinitePixels"] == "2"
        assert "lightspeed:nonFinitePixels" not in headers["depth"]
