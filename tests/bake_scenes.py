"""Shots for the bake tests: small real USD stages with everything the
indirect framebuffer must fold - motion blur, depth of field, several layers
of transparency (a stack of panes, and a transparent sphere whose front and
back are one mesh), a textured ground, every kind of light that lights a
surface differently, and a dome for the background."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image
from pxr import Gf, Sdf, UsdGeom, UsdShade

from stage_factory import add_light, add_quad, add_top_camera, new_stage, preview_material

RESOLUTION = (40, 24)


def textured_material(stage, path: str, texture: Path) -> UsdShade.Material:
    material = UsdShade.Material.Define(stage, path)
    surface = UsdShade.Shader.Define(stage, f"{path}/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.6)
    reader = UsdShade.Shader.Define(stage, f"{path}/St")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    tex = UsdShade.Shader.Define(stage, f"{path}/Texture")
    tex.CreateIdAttr("UsdUVTexture")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(str(texture))
    tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
        reader.ConnectableAPI(), "result")
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        tex.ConnectableAPI(), "rgb")
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    return material


def oracle_shot(directory: Path, *, resolution=RESOLUTION) -> Path:
    """A perspective shot with depth of field and a moving sphere behind
    three overlapping semi-transparent panes and a transparent sphere."""
    path = directory / "oracle.usda"
    stage = new_stage(path)
    cam = add_top_camera(stage, 4.0, resolution, height=6.0, projection="perspective")
    cam.CreateFStopAttr(2.0)
    cam.CreateFocusDistanceAttr(5.0)
    cam.CreateShutterOpenAttr(-0.25)
    cam.CreateShutterCloseAttr(0.25)

    texture = directory / "checker.png"
    checker = (np.indices((8, 8)).sum(axis=0) % 2).astype(np.uint8)
    rgb = np.stack([checker * 200 + 30, 90 + checker * 60, 160 - checker * 100], axis=-1)
    Image.fromarray(rgb.astype(np.uint8), "RGB").save(texture)
    # Smaller than the view, so the dome shows around it.
    add_quad(stage, "/World/Ground", 1.8, material=textured_material(stage, "/World/Looks/Ground",
                                                                        texture), st_scale=3.0)

    for i, (z, opacity, center, color) in enumerate([
            (0.6, 0.5, (-0.4, 0.2), (0.9, 0.2, 0.2)),
            (1.2, 0.4, (0.0, -0.1), (0.2, 0.9, 0.2)),
            (1.8, 0.6, (0.4, 0.1), (0.2, 0.3, 0.9))]):
        pane = preview_material(stage, f"/World/Looks/Pane{i}", diffuseColor=color,
                                opacity=opacity, roughness=0.3)
        add_quad(stage, f"/World/Pane{i}", 0.7, z=z, material=pane, center=center,
                 double_sided=True)

    glass = preview_material(stage, "/World/Looks/Bubble", diffuseColor=(0.8, 0.8, 0.3),
                             opacity=0.35, roughness=0.2, clearcoat=0.5)
    bubble = UsdGeom.Sphere.Define(stage, "/World/Bubble")
    bubble.CreateRadiusAttr(0.6)
    bubble.CreateDoubleSidedAttr(True)  # its back is seen through its front
    bubble.AddTranslateOp().Set(Gf.Vec3d(1.2, -0.6, 0.8))
    UsdShade.MaterialBindingAPI.Apply(bubble.GetPrim()).Bind(glass)

    metal = preview_material(stage, "/World/Looks/Metal", diffuseColor=(0.9, 0.7, 0.4),
                             metallic=1.0, roughness=0.35)
    ball = UsdGeom.Sphere.Define(stage, "/World/Ball")
    ball.CreateRadiusAttr(0.45)
    op = ball.AddTranslateOp()
    op.Set(Gf.Vec3d(-1.4, -0.5, 0.45), 0.75)  # sweeps 0.8 units over the shutter
    op.Set(Gf.Vec3d(-0.6, -0.5, 0.45), 1.25)
    UsdShade.MaterialBindingAPI.Apply(ball.GetPrim()).Bind(metal)

    add_light(stage, "sphere", "/World/Lights/Bulb", translate=(1.0, 1.0, 2.5),
              intensity=8.0, radius=0.3)
    add_light(stage, "rect", "/World/Lights/Panel", translate=(-1.5, 1.0, 3.0),
              rotate_xyz=(20.0, -20.0, 0.0), intensity=4.0, width=1.0, height=0.6)
    add_light(stage, "distant", "/World/Lights/Sun", rotate_xyz=(30.0, 10.0, 0.0),
              intensity=1.5, angle=2.0)
    add_light(stage, "dome", "/World/Lights/Sky", intensity=0.4, color=(0.5, 0.7, 1.0))
    stage.GetRootLayer().Save()
    return path


def preview_shot(directory: Path, *, resolution=RESOLUTION) -> Path:
    """The oracle shot with every UsdLux type lighting it: a disk, a
    cylinder and a spot (a shaped sphere) join its sphere, rect, distant
    and dome lights.  The first pane glows faintly, so the shot has an unlit
    term that the preview must count once, not once per light."""
    from pxr import Gf, Sdf, Usd, UsdShade

    path = oracle_shot(directory, resolution=resolution)
    stage = Usd.Stage.Open(str(path))
    pane = UsdShade.Shader.Get(stage, "/World/Looks/Pane0/Surface")
    pane.CreateInput("emissiveColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.06, 0.03, 0.0))
    add_light(stage, "disk", "/World/Lights/Disk", translate=(0.5, -1.5, 2.0),
              rotate_xyz=(-30.0, 0.0, 0.0), intensity=6.0, radius=0.4)
    add_light(stage, "cylinder", "/World/Lights/Tube", translate=(-0.5, 1.5, 1.5),
              intensity=3.0, length=1.2, radius=0.1)
    add_light(stage, "sphere", "/World/Lights/Spot", translate=(0.0, 0.0, 3.5),
              intensity=20.0, radius=0.1, shaping__cone__angle=25.0,
              shaping__cone__softness=0.3)
    stage.GetRootLayer().Save()
    return path
