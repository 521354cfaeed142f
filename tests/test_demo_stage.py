"""The embedded demo shot (lightspeed.demo_stage): what it must contain, and
how it must be written.

Expected values are derived from the brief and from first principles (light
geometry, the DomeLight lat-long convention, the UsdPreviewSurface normal-map
rule), not copied from the generator's output.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from PIL import Image
from pxr import Gf, Usd, UsdGeom, UsdLux, UsdRender, UsdShade, UsdValidation

from lightspeed import demo_stage
from lightspeed.specialize.diagnostics import LightspeedError

CONCRETE_LIGHT_TYPES = (
    UsdLux.SphereLight,
    UsdLux.RectLight,
    UsdLux.DiskLight,
    UsdLux.DistantLight,
    UsdLux.DomeLight,
    UsdLux.CylinderLight,
)
MATERIAL_SPHERES = (
    "RoughSphere",
    "SmoothSphere",
    "GoldSphere",
    "ClearcoatSphere",
    "EmissiveSphere",
    "SpecularSphere",
)


@pytest.fixture(scope="module")
def shot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return demo_stage.build_demo_stage(tmp_path_factory.mktemp("demo"))


@pytest.fixture(scope="module")
def stage(shot: Path) -> Usd.Stage:
    return Usd.Stage.Open(str(shot))


def all_files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def surface_of(stage: Usd.Stage, material_name: str) -> UsdShade.Shader:
    material = UsdShade.Material(stage.GetPrimAtPath(f"/World/Looks/{material_name}"))
    assert material, material_name
    return material.ComputeSurfaceSource()[0]


def resolved_value(shader: UsdShade.Shader, name: str) -> object:
    """The value an input takes after following connections through material
    interface inputs (None if it is connected to a shader output)."""
    attrs = UsdShade.Utils.GetValueProducingAttributes(shader.GetInput(name))
    assert len(attrs) == 1, (shader.GetPath(), name)
    attr = attrs[0]
    if UsdShade.Utils.GetBaseNameAndType(attr.GetName())[1] == UsdShade.AttributeType.Output:
        return None
    return attr.Get()


def upstream_shader(shader: UsdShade.Shader, name: str) -> tuple[UsdShade.Shader, str]:
    sources, _ = shader.GetInput(name).GetConnectedSources()
    assert len(sources) == 1, (shader.GetPath(), name)
    return UsdShade.Shader(sources[0].source.GetPrim()), sources[0].sourceName


def world_position(prim: Usd.Prim, time: float) -> Gf.Vec3d:
    return (
        UsdGeom.Xformable(prim)
        .ComputeLocalToWorldTransform(Usd.TimeCode(time))
        .ExtractTranslation()
    )


def emission_axis(prim: Usd.Prim) -> np.ndarray:
    """World direction of the prim's local -Z (where lights emit)."""
    xf = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(1.0))
    d = np.array(xf.TransformDir(Gf.Vec3d(0.0, 0.0, -1.0)))
    return d / np.linalg.norm(d)


def light_radiance(prim: Usd.Prim) -> float:
    api = UsdLux.LightAPI(prim)
    return api.GetIntensityAttr().Get() * 2.0 ** api.GetExposureAttr().Get()


def subject_center(stage: Usd.Stage) -> np.ndarray:
    return np.mean(
        [
            np.array(world_position(stage.GetPrimAtPath(f"/World/Props/{n}"), 1.0))
            for n in MATERIAL_SPHERES
        ],
        axis=0,
    )


# ---------------------------------------------------------------- the stage


def test_stage_opens_cleanly_with_shot_metadata(shot: Path, stage: Usd.Stage) -> None:
    assert shot.name == "shot.usda"
    assert stage.GetCompositionErrors() == []
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert stage.GetStartTimeCode() == stage.GetEndTimeCode() == 1.0
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert stage.GetDefaultPrim().GetPath() == "/World"
    info = stage.GetRootLayer().customLayerData["lightspeed:demo"]
    assert info["version"] == demo_stage.DEMO_VERSION


def test_usd_validators_find_nothing(stage: Usd.Stage) -> None:
    """USD's own validators, among them ShaderSdrCompliance (input types
    match the shader definitions), NormalMapTextureValidator (raw, scale 2,
    bias -1) and MaterialBindingApiAppliedValidator."""
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    names = {v.GetMetadata().name for v in validators}
    assert {
        "usdShadeValidators:ShaderSdrCompliance",
        "usdShadeValidators:NormalMapTextureValidator",
    } <= names
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    assert [e.GetMessage() for e in errors] == []


def test_every_asset_path_resolves_to_a_written_file(stage: Usd.Stage) -> None:
    assets = []
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            value = attr.Get()
            if attr.GetTypeName() == "asset" and value is not None and value.path:
                assets.append(value)
    assert len(assets) == 3  # floor texture, normal map, sky
    for asset in assets:
        assert asset.resolvedPath and Path(asset.resolvedPath).is_file(), asset


def test_eight_lights_cover_all_six_concrete_types(stage: Usd.Stage) -> None:
    lights = [p for p in stage.Traverse() if p.HasAPI(UsdLux.LightAPI)]
    assert len(lights) == 8
    assert all(p.GetPath().HasPrefix("/World/Lights") for p in lights)
    for light_type in CONCRETE_LIGHT_TYPES:
        assert any(p.IsA(light_type) for p in lights), light_type


def test_light_features_are_authored(stage: Usd.Stage) -> None:
    lights = [p for p in stage.Traverse() if p.HasAPI(UsdLux.LightAPI)]
    shaped = [p for p in lights if p.HasAPI(UsdLux.ShapingAPI)]
    assert len(shaped) == 1 and shaped[0].IsA(UsdLux.RectLight)
    shaping = UsdLux.ShapingAPI(shaped[0])
    assert shaping.GetShapingConeAngleAttr().Get() == pytest.approx(40.0)
    assert shaping.GetShapingConeSoftnessAttr().Get() == pytest.approx(0.3)
    assert shaping.GetShapingFocusAttr().Get() == pytest.approx(2.0)
    assert shaped[0].HasAPI(UsdLux.ShadowAPI)

    warm = [p for p in lights if UsdLux.LightAPI(p).GetEnableColorTemperatureAttr().Get()]
    assert len(warm) == 1 and warm[0].IsA(UsdLux.SphereLight)
    assert UsdLux.LightAPI(warm[0]).GetColorTemperatureAttr().Get() == pytest.approx(3200.0)
    assert any(
        p.IsA(UsdLux.RectLight) and UsdLux.LightAPI(p).GetNormalizeAttr().Get() for p in lights
    )

    dome = next(p for p in lights if p.IsA(UsdLux.DomeLight))
    assert UsdLux.DomeLight(dome).GetTextureFormatAttr().Get() == UsdLux.Tokens.latlong

    # Every light's intensity is authored: the distant light's fallback is 50000.
    assert all(UsdLux.LightAPI(p).GetIntensityAttr().HasAuthoredValue() for p in lights)


def test_camera_and_render_settings(stage: Usd.Stage) -> None:
    settings = UsdRender.Settings.GetStageRenderSettings(stage)
    assert settings and settings.GetPath() == "/Render/Settings"
    assert tuple(settings.GetResolutionAttr().Get()) == (640, 360)
    assert settings.GetCameraRel().GetTargets() == ["/World/Camera"]

    camera = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    assert camera.GetProjectionAttr().Get() == UsdGeom.Tokens.perspective
    assert camera.GetFocalLengthAttr().Get() == pytest.approx(35.0)
    # The aperture has the render's aspect ratio, so conforming is a no-op.
    aspect = camera.GetHorizontalApertureAttr().Get() / camera.GetVerticalApertureAttr().Get()
    assert aspect == pytest.approx(640 / 360)
    assert tuple(camera.GetClippingRangeAttr().Get()) == pytest.approx((0.1, 100.0))
    assert camera.GetFStopAttr().Get() == 0.0
    assert camera.GetExposureAttr().Get() == 0.0
    assert camera.GetShutterOpenAttr().Get() == -0.25
    assert camera.GetShutterCloseAttr().Get() == 0.25


def test_camera_sees_every_prop(stage: Usd.Stage) -> None:
    gf_camera = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera")).GetCamera(Usd.TimeCode(1.0))
    frustum = gf_camera.frustum
    to_ndc = frustum.ComputeViewMatrix() * frustum.ComputeProjectionMatrix()
    for prim in stage.GetPrimAtPath("/World/Props").GetChildren():
        ndc = to_ndc.Transform(world_position(prim, 1.0))
        assert abs(ndc[0]) < 1.0 and abs(ndc[1]) < 1.0, prim.GetPath()


# ---------------------------------------------------------------- geometry


def test_room_is_two_walls_and_a_floor_with_the_display_color_fallback(stage: Usd.Stage) -> None:
    room = {p.GetName(): p for p in stage.GetPrimAtPath("/World/Room").GetChildren()}
    assert set(room) == {"Floor", "BackWall", "LeftWall"}
    assert all(p.IsA(UsdGeom.Mesh) for p in room.values())
    floor_range = (
        UsdGeom.BBoxCache(1.0, ["default"]).ComputeWorldBound(room["Floor"]).ComputeAlignedRange()
    )
    assert tuple(floor_range.GetSize()) == pytest.approx((6.0, 0.0, 6.0))

    unbound = UsdShade.MaterialBindingAPI(room["LeftWall"]).ComputeBoundMaterial()[0]
    assert not unbound
    assert len(UsdGeom.Mesh(room["LeftWall"]).GetDisplayColorAttr().Get()) == 1
    assert UsdShade.MaterialBindingAPI(room["BackWall"]).ComputeBoundMaterial()[0]


def test_floor_st_repeats_the_texture(stage: Usd.Stage) -> None:
    floor = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Room/Floor"))
    st = UsdGeom.PrimvarsAPI(floor).GetPrimvar("st")
    assert st.GetInterpolation() in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.faceVarying)
    values = np.array(st.Get())
    assert values.min() == pytest.approx(0.0) and values.max() > 2.0  # several repeats


def test_material_spheres_are_implicit_gprims(stage: Usd.Stage) -> None:
    for name in MATERIAL_SPHERES:
        prim = stage.GetPrimAtPath(f"/World/Props/{name}")
        assert prim.IsA(UsdGeom.Sphere), name
        assert UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0], name


def test_torus_is_a_mesh_whose_winding_agrees_with_its_normals(stage: Usd.Stage) -> None:
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Props/Torus"))
    points = np.array(mesh.GetPointsAttr().Get())
    normals = np.array(mesh.GetNormalsAttr().Get())
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get())
    indices = np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 4)
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    assert np.all(counts == 4) and len(normals) == len(points)
    # Right-handed: the (p1 - p0) x (p2 - p0) face normal points like the
    # authored vertex normals.
    p0, p1, p2 = (points[indices[:, k]] for k in range(3))
    face_normal = np.cross(p1 - p0, p2 - p0)
    assert np.all(np.einsum("ij,ij->i", face_normal, normals[indices[:, 0]]) > 0.0)
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying
    assert len(st.Get()) == indices.size


def test_moving_sphere_travels_over_the_shutter(stage: Usd.Stage) -> None:
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    frame = stage.GetStartTimeCode()
    opening = frame + camera.GetShutterOpenAttr().Get()
    closing = frame + camera.GetShutterCloseAttr().Get()
    prim = stage.GetPrimAtPath("/World/Props/MovingSphere")
    travel = world_position(prim, closing) - world_position(prim, opening)
    assert tuple(travel) == pytest.approx((demo_stage.MOVING_SPHERE_TRAVEL, 0.0, 0.0), abs=1e-9)
    assert demo_stage.MOVING_SPHERE_TRAVEL == pytest.approx(0.4)
    # Linear motion: the frame sample is halfway.
    middle = world_position(prim, frame) - world_position(prim, opening)
    assert tuple(middle) == pytest.approx((0.2, 0.0, 0.0), abs=1e-9)


# ---------------------------------------------------------------- materials


def test_sphere_materials_have_the_advertised_lobes(stage: Usd.Stage) -> None:
    rough = surface_of(stage, "RoughPlastic")
    assert resolved_value(rough, "roughness") == pytest.approx(0.8)
    assert resolved_value(surface_of(stage, "SmoothPorcelain"), "roughness") == pytest.approx(0.15)

    gold = surface_of(stage, "Gold")
    assert resolved_value(gold, "metallic") == 1.0
    assert resolved_value(gold, "roughness") == pytest.approx(0.3)
    r, g, b = resolved_value(gold, "diffuseColor")
    assert r > g > b  # gold-ish

    coat = surface_of(stage, "RedClearcoat")
    assert resolved_value(coat, "clearcoat") == 1.0
    assert resolved_value(coat, "clearcoatRoughness") == pytest.approx(0.05)
    r, g, b = resolved_value(coat, "diffuseColor")
    assert r > 5 * max(g, b)

    emission = resolved_value(surface_of(stage, "WarmEmitter"), "emissiveColor")
    assert emission[0] > emission[1] > emission[2] > 0.0  # warm
    assert 0.5 < max(emission) < 4.0  # moderate: brighter than lit paper, not a lamp

    specular = surface_of(stage, "TintedSpecular")
    assert resolved_value(specular, "useSpecularWorkflow") == 1
    assert max(resolved_value(specular, "specularColor")) > 0.0


def test_each_sphere_has_its_own_material(stage: Usd.Stage) -> None:
    bound = {
        UsdShade.MaterialBindingAPI(stage.GetPrimAtPath(f"/World/Props/{n}"))
        .ComputeBoundMaterial()[0]
        .GetPath()
        for n in MATERIAL_SPHERES
    }
    assert len(bound) == len(MATERIAL_SPHERES)


def test_interface_inputs_drive_the_shader(stage: Usd.Stage) -> None:
    material = UsdShade.Material(stage.GetPrimAtPath("/World/Looks/RoughPlastic"))
    surface = surface_of(stage, "RoughPlastic")
    source, name = upstream_shader(surface, "roughness")
    assert source.GetPrim() == material.GetPrim() and name == "roughness"
    assert material.GetInput("roughness").Get() == pytest.approx(0.8)
    assert resolved_value(surface, "roughness") == pytest.approx(0.8)
    assert material.GetInterfaceInputs()


def test_floor_texture_network_runs_through_transform2d(stage: Usd.Stage) -> None:
    floor = stage.GetPrimAtPath("/World/Room/Floor")
    material = UsdShade.MaterialBindingAPI(floor).ComputeBoundMaterial()[0]
    surface = material.ComputeSurfaceSource()[0]
    assert resolved_value(surface, "roughness") == pytest.approx(0.6)

    texture, output = upstream_shader(surface, "diffuseColor")
    assert texture.GetIdAttr().Get() == "UsdUVTexture" and output == "rgb"
    assert texture.GetInput("sourceColorSpace").Get() == "sRGB"
    assert texture.GetInput("wrapS").Get() == texture.GetInput("wrapT").Get() == "repeat"

    transform, _ = upstream_shader(texture, "st")
    assert transform.GetIdAttr().Get() == "UsdTransform2d"
    assert transform.GetInput("rotation").Get() != 0.0  # exercised, not identity

    reader, _ = upstream_shader(transform, "in")
    assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float2"
    assert reader.GetInput("varname").Get() == "st"


def test_torus_normal_map_follows_the_preview_surface_rule(stage: Usd.Stage) -> None:
    torus = stage.GetPrimAtPath("/World/Props/Torus")
    surface = (
        UsdShade.MaterialBindingAPI(torus).ComputeBoundMaterial()[0].ComputeSurfaceSource()[0]
    )
    texture, output = upstream_shader(surface, "normal")
    assert texture.GetIdAttr().Get() == "UsdUVTexture" and output == "rgb"
    # An 8-bit normal map is data (raw) remapped [0, 1] -> [-1, 1].
    assert texture.GetInput("sourceColorSpace").Get() == "raw"
    assert tuple(texture.GetInput("scale").Get()) == (2.0, 2.0, 2.0, 1.0)
    assert tuple(texture.GetInput("bias").Get()) == (-1.0, -1.0, -1.0, 0.0)
    reader, _ = upstream_shader(texture, "st")
    assert reader.GetInput("varname").Get() == "st"


def test_glass_pane_is_transparent_not_cut_out(stage: Usd.Stage) -> None:
    pane = stage.GetPrimAtPath("/World/Props/GlassPane")
    assert pane.IsA(UsdGeom.Mesh)
    surface = UsdShade.MaterialBindingAPI(pane).ComputeBoundMaterial()[0].ComputeSurfaceSource()[0]
    assert resolved_value(surface, "opacity") == pytest.approx(0.35)
    assert resolved_value(surface, "opacityMode") == "transparent"
    assert resolved_value(surface, "opacityThreshold") == 0.0  # > 0 would cut it out
    tint = resolved_value(surface, "diffuseColor")
    assert max(tint) - min(tint) > 0.05  # slightly tinted


# ---------------------------------------------------------------- linking


def test_light_and_shadow_linking_exclude_the_intended_prims(stage: Usd.Stage) -> None:
    lamp = UsdLux.LightAPI(stage.GetPrimAtPath("/World/Lights/Practical"))
    lit = lamp.GetLightLinkCollectionAPI().ComputeMembershipQuery()
    assert not lit.IsPathIncluded("/World/Room/LeftWall")
    assert lit.IsPathIncluded("/World/Room/Floor")
    assert lit.IsPathIncluded("/World/Props/RoughSphere")

    key = UsdLux.LightAPI(stage.GetPrimAtPath("/World/Lights/Key"))
    shadowed = key.GetShadowLinkCollectionAPI().ComputeMembershipQuery()
    assert not shadowed.IsPathIncluded("/World/Props/GlassPane")
    assert shadowed.IsPathIncluded("/World/Props/Torus")
    # Shadow linking does not stop the key lighting the pane.
    assert (
        key.GetLightLinkCollectionAPI()
        .ComputeMembershipQuery()
        .IsPathIncluded("/World/Props/GlassPane")
    )


# ---------------------------------------------------------------- exposure


def test_key_light_aims_at_the_subjects(stage: Usd.Stage) -> None:
    key = stage.GetPrimAtPath("/World/Lights/Key")
    to_subject = subject_center(stage) - np.array(world_position(key, 1.0))
    to_subject /= np.linalg.norm(to_subject)
    assert math.degrees(math.acos(np.clip(emission_axis(key) @ to_subject, -1, 1))) < 0.1


def test_exposure_budget_from_first_principles(stage: Usd.Stage) -> None:
    """Irradiance at the sphere row: key dominant and ~2, fill ~1/3 of it,
    all direct light together in the brief's 2-4 band (before the dome)."""
    center = subject_center(stage)

    def distance2(path: str) -> float:
        return float(
            np.sum((np.array(world_position(stage.GetPrimAtPath(path), 1.0)) - center) ** 2)
        )

    key = UsdLux.RectLight(stage.GetPrimAtPath("/World/Lights/Key"))
    area = key.GetWidthAttr().Get() * key.GetHeightAttr().Get()
    # On the key's axis (previous test) the cone and focus factors are 1.
    e_key = light_radiance(key.GetPrim()) * area / distance2("/World/Lights/Key")

    fill = UsdLux.SphereLight(stage.GetPrimAtPath("/World/Lights/Fill"))
    e_fill = (
        light_radiance(fill.GetPrim())
        * math.pi
        * fill.GetRadiusAttr().Get() ** 2
        / distance2("/World/Lights/Fill")
    )

    sun = UsdLux.DistantLight(stage.GetPrimAtPath("/World/Lights/Sun"))
    half_angle = math.radians(sun.GetAngleAttr().Get()) / 2
    e_sun = light_radiance(sun.GetPrim()) * math.pi * math.sin(half_angle) ** 2

    assert 1.5 < e_key < 2.5
    assert e_fill / e_key == pytest.approx(1 / 3, rel=0.1)
    assert e_sun < e_key
    assert 2.0 < e_key + e_fill + e_sun < 4.0


def test_dome_is_a_soft_ambient(stage: Usd.Stage) -> None:
    dome = UsdLux.DomeLight(stage.GetPrimAtPath("/World/Lights/Sky"))
    sky = read_exr(Path(dome.GetTextureFileAttr().Get().resolvedPath))
    height, width, _ = sky.shape
    lat = math.pi / 2 - math.pi * (np.arange(height) + 0.5) / height
    weight = np.cos(lat)[:, None] * np.ones(width)  # lat-long solid angle per pixel
    upper = lat[:, None] * np.ones(width) > 0
    luminance = sky @ np.array([0.2126, 0.7152, 0.0722])
    mean_sky = float((luminance * weight)[upper].sum() / weight[upper].sum())
    assert 0.3 <= light_radiance(dome.GetPrim()) * mean_sky <= 0.5


def test_sky_sun_blob_sits_where_the_sun_light_comes_from(stage: Usd.Stage) -> None:
    """DomeLight lat-long convention: x runs longitude +pi -> -pi with
    longitude 0 along +Z and +pi/2 along +X; y runs latitude +pi/2 -> -pi/2."""
    dome = UsdLux.DomeLight(stage.GetPrimAtPath("/World/Lights/Sky"))
    sky = read_exr(Path(dome.GetTextureFileAttr().Get().resolvedPath))
    height, width, _ = sky.shape
    row, col = np.unravel_index(np.argmax(sky.sum(axis=-1)), sky.shape[:2])
    lon = math.pi - 2 * math.pi * (col + 0.5) / width
    lat = math.pi / 2 - math.pi * (row + 0.5) / height
    brightest = np.array(
        [math.cos(lat) * math.sin(lon), math.sin(lat), math.cos(lat) * math.cos(lon)]
    )
    towards_sun = -emission_axis(stage.GetPrimAtPath("/World/Lights/Sun"))
    pixel_degrees = 360.0 / width
    assert math.degrees(math.acos(np.clip(brightest @ towards_sun, -1, 1))) < 1.5 * pixel_degrees
    assert towards_sun[1] > 0.0  # above the horizon


# ---------------------------------------------------------------- textures


def read_exr(path: Path) -> np.ndarray:
    with OpenEXR.File(str(path)) as exr:
        return np.array(exr.channels()["RGB"].pixels)


def test_texture_files_have_the_advertised_formats(shot: Path) -> None:
    textures = shot.parent / "textures"
    with Image.open(textures / "oak_planks.png") as floor:
        assert (floor.format, floor.mode, floor.size) == (
            "PNG",
            "RGB",
            (512, 512),
        )  # 8 bits per channel
    with Image.open(textures / "ceramic_bumps_normal.png") as normal:
        assert (normal.format, normal.mode, normal.size) == ("PNG", "RGB", (256, 256))

    with OpenEXR.File(str(textures / "sky_latlong.exr")) as exr:
        (x0, y0), (x1, y1) = exr.header()["dataWindow"]
        assert (x1 - x0 + 1, y1 - y0 + 1) == (256, 128)  # 2:1 lat-long
        pixels = exr.channels()["RGB"].pixels
    assert pixels.dtype == np.float32 and pixels.shape == (128, 256, 3)
    assert np.all(pixels > 0.0) and pixels.max() > 10.0  # HDR: the sun outshines the sky


def test_floor_texture_tiles_without_a_seam(shot: Path) -> None:
    rgb = np.asarray(Image.open(shot.parent / "textures" / "oak_planks.png"), dtype=np.float64)
    luminance = rgb.mean(axis=-1)
    assert luminance.std() > 10.0  # visible structure
    for axis in (0, 1):
        steps = np.abs(np.diff(luminance, axis=axis)).mean()
        seam = np.abs(np.take(luminance, 0, axis) - np.take(luminance, -1, axis)).mean()
        assert seam < 2.0 * steps


def test_normal_map_encodes_unit_normals_facing_out(shot: Path) -> None:
    rgb = np.asarray(
        Image.open(shot.parent / "textures" / "ceramic_bumps_normal.png"), dtype=np.float64
    )
    normal = rgb / 255.0 * 2.0 - 1.0  # the scale/bias the material applies
    length = np.linalg.norm(normal, axis=-1)
    assert np.all(np.abs(length - 1.0) < 0.02)  # 8-bit quantization
    assert np.all(normal[..., 2] > 0.5)
    assert np.ptp(normal[..., 0]) > 0.5 and np.ptp(normal[..., 1]) > 0.5  # real bumps


# ---------------------------------------------------------------- writing


def test_two_builds_are_byte_identical(shot: Path, tmp_path: Path) -> None:
    again = demo_stage.build_demo_stage(tmp_path / "again")
    assert again == tmp_path / "again" / "shot.usda"
    first, second = all_files(shot.parent), all_files(again.parent)
    assert sorted(first) == [
        "shot.usda",
        "textures/ceramic_bumps_normal.png",
        "textures/oak_planks.png",
        "textures/sky_latlong.exr",
    ]
    assert first == second


@pytest.mark.parametrize(
    ("failing_file", "error", "raised"),
    # A failing disk is one error naming the file; an interrupt stays one.
    [("shot.usda", OSError, LightspeedError),
     ("oak_planks.png", KeyboardInterrupt, KeyboardInterrupt)]
)
def test_interrupted_rebuild_leaves_the_previous_files_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failing_file: str, error: type[BaseException],
    raised: type[BaseException],
) -> None:
    out = tmp_path / "shot"
    shot = demo_stage.build_demo_stage(out)
    old = {
        "shot.usda": b"#usda 1.0\n# previous shot\n",
        "textures/oak_planks.png": b"previous texture",
    }
    for name, content in old.items():
        (out / name).write_bytes(content)
    before = all_files(out)

    real_replace = os.replace

    def interrupted_replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        if Path(dst).name == failing_file:
            raise error("killed mid-build")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", interrupted_replace)
    with pytest.raises(raised):
        demo_stage.build_demo_stage(out)

    after = all_files(out)
    assert sorted(after) == sorted(before)  # no temporary file left behind
    assert after["shot.usda"] == old["shot.usda"]  # never half-written
    if failing_file == "oak_planks.png":
        assert after["textures/oak_planks.png"] == old["textures/oak_planks.png"]

    monkeypatch.setattr(os, "replace", real_replace)
    assert demo_stage.build_demo_stage(out) == shot
    assert (out / "shot.usda").read_bytes() != old["shot.usda"]
