"""Small, real USD stages for tests: a Lambertian ground plane seen from above
by an orthographic camera, and helpers to add lights, occluders and textures.

The camera looks straight down -Z at the plane z = 0, so pixel (col, row)
sees the ground point `pixel_world_xy(...)` and expected values can be derived
from closed-form radiometry at those points.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdRender, UsdShade


def new_stage(path: Path) -> Usd.Stage:
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(1)
    UsdGeom.Xform.Define(stage, "/World")
    return stage


def add_top_camera(stage: Usd.Stage, view_width: float, resolution: tuple[int, int],
                   height: float = 20.0, center=(0.0, 0.0), path: str = "/World/Camera",
                   projection: str = "orthographic") -> UsdGeom.Camera:
    """A camera at z = ``height`` looking down -Z; orthographic by default,
    covering ``view_width`` scene units horizontally."""
    cam = UsdGeom.Camera.Define(stage, path)
    cam.CreateProjectionAttr(projection)
    w, h = resolution
    if projection == "orthographic":
        cam.CreateHorizontalApertureAttr(view_width * 10.0)
        cam.CreateVerticalApertureAttr(view_width * 10.0 * h / w)
    else:
        cam.CreateFocalLengthAttr(50.0)
        cam.CreateHorizontalApertureAttr(36.0)
        cam.CreateVerticalApertureAttr(36.0 * h / w)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.01, 1000.0))
    cam.AddTranslateOp().Set(Gf.Vec3d(center[0], center[1], height))
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateResolutionAttr(Gf.Vec2i(w, h))
    settings.GetCameraRel().SetTargets([cam.GetPath()])
    stage.SetMetadata("renderSettingsPrimPath", "/Render/Settings")
    return cam


def pixel_world_xy(view_width: float, resolution: tuple[int, int], center=(0.0, 0.0)) -> np.ndarray:
    """World (x, y) seen through each pixel centre, shape (h, w, 2)."""
    w, h = resolution
    view_height = view_width * h / w
    cols = (np.arange(w) + 0.5) / w
    rows = (np.arange(h) + 0.5) / h
    x = center[0] + (cols - 0.5) * view_width
    y = center[1] + (0.5 - rows) * view_height
    return np.stack(np.meshgrid(x, y), axis=-1)


def preview_material(stage: Usd.Stage, path: str, **inputs) -> UsdShade.Material:
    """A UsdPreviewSurface material; keyword inputs set shader inputs."""
    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    types = {"diffuseColor": Sdf.ValueTypeNames.Color3f, "emissiveColor": Sdf.ValueTypeNames.Color3f,
             "specularColor": Sdf.ValueTypeNames.Color3f, "useSpecularWorkflow": Sdf.ValueTypeNames.Int,
             "opacityMode": Sdf.ValueTypeNames.Token, "normal": Sdf.ValueTypeNames.Normal3f}
    for name, value in inputs.items():
        vtype = types.get(name, Sdf.ValueTypeNames.Float)
        if vtype == Sdf.ValueTypeNames.Color3f:
            value = Gf.Vec3f(*value)
        shader.CreateInput(name, vtype).Set(value)
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return material


def lambert_material(stage: Usd.Stage, path: str, albedo=(0.5, 0.5, 0.5)) -> UsdShade.Material:
    return preview_material(stage, path, diffuseColor=albedo, roughness=1.0, ior=1.0)


def add_quad(stage: Usd.Stage, path: str, half_size: float, z: float = 0.0,
             material: UsdShade.Material | None = None, center=(0.0, 0.0),
             st_scale: float | None = None, double_sided: bool = False) -> UsdGeom.Mesh:
    """An upward-facing square in the plane z = ``z``."""
    mesh = UsdGeom.Mesh.Define(stage, path)
    cx, cy = center
    s = half_size
    mesh.CreatePointsAttr([Gf.Vec3f(cx - s, cy - s, z), Gf.Vec3f(cx + s, cy - s, z),
                           Gf.Vec3f(cx + s, cy + s, z), Gf.Vec3f(cx - s, cy + s, z)])
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    mesh.CreateSubdivisionSchemeAttr("none")
    mesh.CreateDoubleSidedAttr(double_sided)
    if st_scale is not None:
        st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                     UsdGeom.Tokens.vertex)
        st.Set([Gf.Vec2f(0, 0), Gf.Vec2f(st_scale, 0), Gf.Vec2f(st_scale, st_scale),
                Gf.Vec2f(0, st_scale)])
    if material is not None:
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    return mesh


LIGHT_TYPES = {"sphere": UsdLux.SphereLight, "rect": UsdLux.RectLight, "disk": UsdLux.DiskLight,
               "distant": UsdLux.DistantLight, "dome": UsdLux.DomeLight,
               "cylinder": UsdLux.CylinderLight}


def add_light(stage: Usd.Stage, kind: str, path: str, translate=(0.0, 0.0, 0.0),
              rotate_xyz=(0.0, 0.0, 0.0), scale=None, **inputs):
    """A UsdLux light; keyword inputs are set by their schema names with
    ':' written as '__' (``shaping__cone__angle=30``)."""
    light = LIGHT_TYPES[kind].Define(stage, path)
    xf = UsdGeom.Xformable(light)
    xf.AddTranslateOp().Set(Gf.Vec3d(*translate))
    if any(rotate_xyz):
        xf.AddRotateXYZOp().Set(Gf.Vec3f(*rotate_xyz))
    if scale is not None:
        xf.AddScaleOp().Set(Gf.Vec3f(*scale))
    prim = light.GetPrim()
    for key, value in inputs.items():
        name = key.replace("__", ":")
        if name.startswith("shaping:"):
            UsdLux.ShapingAPI.Apply(prim)
        if name.startswith("shadow:"):
            UsdLux.ShadowAPI.Apply(prim)
        attr_name = name if name in ("treatAsPoint", "treatAsLine") else f"inputs:{name}"
        attr = prim.GetAttribute(attr_name)
        if not attr:
            raise KeyError(f"{path} has no {attr_name}")
        if isinstance(value, tuple):
            value = Gf.Vec3f(*value)
        attr.Set(value)
    return light


def write_ground_under_sun_and_bulb(path: Path) -> Path:
    """A camera over a Lambert ground quad under a distant sun and a sphere
    bulb (no ShadowAPI or ShapingAPI applied, so those inputs exist only in
    the schemas): the command-line tests' shot."""
    import math

    shot = new_stage(path)
    add_top_camera(shot, 2.0, (8, 8))
    add_quad(shot, "/World/Ground", 5.0, material=lambert_material(shot, "/World/Looks/G"))
    add_light(shot, "distant", "/World/Sun", (0, 0, 5), angle=0.0, intensity=math.pi)
    add_light(shot, "sphere", "/World/Bulb", (0.3, 0.2, 0.7), radius=0.2, intensity=3.0)
    shot.Save()
    return path
