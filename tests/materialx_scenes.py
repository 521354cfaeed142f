"""MaterialX test shots: USD stages whose looks are MaterialX networks.

The networks are authored the way usdMtlx (or a DCC's USD export) writes
them: UsdShade Shader prims whose ``info:id`` is a MaterialX node definition,
wired by UsdShade connections, with the material's ``outputs:mtlx:surface``
on the surface shader.  Input types come from the MaterialX library's own
definitions, so a typo in a test input name fails loudly.  One material lives
in a ``.mtlx`` document that the stage references, as production assets do.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

from lightspeed.delegate.mtlx_documents import SDF_VALUE_TYPES as SDF_TYPES
from lightspeed.specialize.materialx_library import node_definition

from stage_factory import add_light, add_quad, add_top_camera, new_stage

VALUE_OF = {"color3": Gf.Vec3f, "vector3": Gf.Vec3f, "vector2": Gf.Vec2f, "color4": Gf.Vec4f,
            "vector4": Gf.Vec4f}

RESOLUTION = (32, 24)
VIEW_WIDTH = 4.0


def mtlx_shader(stage: Usd.Stage, path: str, nodedef: str, **inputs) -> UsdShade.Shader:
    """A Shader prim for MaterialX definition ``nodedef``.  Keyword inputs are
    values, or ``(shader, output)`` pairs / `UsdShade.Input`s to connect."""
    definition = node_definition(nodedef)
    assert definition is not None, nodedef
    shader = UsdShade.Shader.Define(stage, path)
    shader.CreateIdAttr(nodedef)
    for out_name, mx_type in definition.outputs.items():
        shader.CreateOutput(out_name, SDF_TYPES.get(mx_type, Sdf.ValueTypeNames.Token))
    for name, value in inputs.items():
        declared = definition.input(name)
        assert declared is not None, f"{nodedef} has no input {name}"
        usd_input = shader.CreateInput(name, SDF_TYPES[declared.mx_type])
        if isinstance(value, UsdShade.Input):
            usd_input.ConnectToSource(value)
        elif isinstance(value, tuple) and isinstance(value[0], UsdShade.Shader):
            usd_input.ConnectToSource(value[0].ConnectableAPI(), value[1])
        else:
            cast = VALUE_OF.get(declared.mx_type)
            usd_input.Set(cast(*value) if cast else value)
    return shader


def mtlx_material(stage: Usd.Stage, path: str, surface: UsdShade.Shader) -> UsdShade.Material:
    material = UsdShade.Material.Get(stage, path) or UsdShade.Material.Define(stage, path)
    material.CreateSurfaceOutput("mtlx").ConnectToSource(surface.ConnectableAPI(), "out")
    return material


def add_sphere(stage: Usd.Stage, path: str, center, radius: float,
               material: UsdShade.Material) -> UsdGeom.Sphere:
    sphere = UsdGeom.Sphere.Define(stage, path)
    sphere.CreateRadiusAttr(radius)
    UsdGeom.Xformable(sphere).AddTranslateOp().Set(Gf.Vec3d(*center))
    UsdShade.MaterialBindingAPI.Apply(sphere.GetPrim()).Bind(material)
    return sphere


def write_checker(path: Path, size: int = 16) -> Path:
    """An 8-bit sRGB checker with a colour ramp, so a flipped or shifted
    lookup shows."""
    y, x = np.mgrid[0:size, 0:size]
    checker = ((x // 4 + y // 4) % 2).astype(np.float64)
    rgb = np.stack([0.2 + 0.7 * checker, 0.2 + 0.6 * x / size, 0.2 + 0.6 * y / size], axis=-1)
    Image.fromarray(np.round(rgb * 255).astype(np.uint8)).save(path)
    return path


MTLX_DOCUMENT = """<?xml version="1.0"?>
<materialx version="1.39" colorspace="lin_rec709">
  <standard_surface name="Gold_Surface" type="surfaceshader">
    <input name="base" type="float" value="1" />
    <input name="base_color" type="color3" value="1.0, 0.78, 0.34" />
    <input name="metalness" type="float" value="1" />
    <input name="specular_roughness" type="float" value="0.35" />
  </standard_surface>
  <surfacematerial name="Gold" type="material">
    <input name="surfaceshader" type="surfaceshader" nodename="Gold_Surface" />
  </surfacematerial>
</materialx>
"""


def materialx_shot(directory: Path, *, with_document: bool = True,
                   resolution=RESOLUTION) -> Path:
    """A ground and two spheres under a distant sun and a sphere bulb:

    * ``/World/Looks/Floor``: standard_surface, base_color from an sRGB
      ``image`` through the default ``texcoord`` (UV0 = primvar st);
    * ``/World/Looks/Marble``: open_pbr_surface whose base colour mixes two
      colours by a 3-octave ``fractal3d`` over world-space position (object
      position through ``transformpoint``: the prim's matrix), tinted
      by an ``ifgreater`` that the material interface input
      ``inputs:tint_switch`` drives (above 0.5: red, else blue);
    * ``/World/Looks/Mtlx/Materials/Gold``: standard_surface gold, from the
      referenced ``looks.mtlx`` (when ``with_document``).
    """
    directory.mkdir(parents=True, exist_ok=True)
    texture = write_checker(directory / "checker.png")
    path = directory / "materialx_shot.usda"
    stage = new_stage(path)
    add_top_camera(stage, VIEW_WIDTH, resolution, height=10.0, projection="perspective")

    image = mtlx_shader(stage, "/World/Looks/Floor/Image", "ND_image_color3",
                        file=Sdf.AssetPath(texture.name))
    image.GetInput("file").GetAttr().SetColorSpace("srgb_texture")
    floor_surface = mtlx_shader(stage, "/World/Looks/Floor/Surface",
                                "ND_standard_surface_surfaceshader",
                                base_color=(image, "out"), specular_roughness=0.45)
    floor = mtlx_material(stage, "/World/Looks/Floor", floor_surface)

    marble = UsdShade.Material.Define(stage, "/World/Looks/Marble")
    switch = marble.CreateInput("tint_switch", Sdf.ValueTypeNames.Float)
    switch.Set(1.0)
    # The veins follow world space: object position through the prim's matrix.
    position = mtlx_shader(stage, "/World/Looks/Marble/Position", "ND_position_vector3",
                           space="object")
    to_world = mtlx_shader(stage, "/World/Looks/Marble/ToWorld", "ND_transformpoint_vector3",
                           **{"in": (position, "out")}, fromspace="object", tospace="world")
    scaled = mtlx_shader(stage, "/World/Looks/Marble/Scaled", "ND_multiply_vector3FA",
                         in1=(to_world, "out"), in2=3.0)
    noise = mtlx_shader(stage, "/World/Looks/Marble/Noise", "ND_fractal3d_float",
                        octaves=3, amplitude=0.5, position=(scaled, "out"))
    veins = mtlx_shader(stage, "/World/Looks/Marble/Veins", "ND_mix_color3",
                        fg=(0.92, 0.9, 0.85), bg=(0.25, 0.25, 0.3), mix=(noise, "out"))
    tint = mtlx_shader(stage, "/World/Looks/Marble/Tint", "ND_ifgreater_color3",
                       value1=switch, value2=0.5, in1=(1.0, 0.45, 0.4), in2=(0.4, 0.5, 1.0))
    tinted = mtlx_shader(stage, "/World/Looks/Marble/Tinted", "ND_multiply_color3",
                         in1=(veins, "out"), in2=(tint, "out"))
    marble_surface = mtlx_shader(stage, "/World/Looks/Marble/Surface",
                                 "ND_open_pbr_surface_surfaceshader",
                                 base_color=(tinted, "out"), specular_roughness=0.3)
    mtlx_material(stage, "/World/Looks/Marble", marble_surface)

    add_quad(stage, "/World/Floor", 2.0, material=floor, st_scale=1.0)
    ball = add_sphere(stage, "/World/MarbleBall", (-0.8, 0.0, 0.6), 0.6, marble)
    UsdGeom.Xformable(ball).AddRotateXYZOp().Set(Gf.Vec3f(20.0, 35.0, 0.0))
    if with_document:
        (directory / "looks.mtlx").write_text(MTLX_DOCUMENT)
        holder = stage.DefinePrim("/World/Looks/Mtlx/Materials")
        holder.GetReferences().AddReference("./looks.mtlx", "/MaterialX/Materials")
        sphere = UsdGeom.Sphere.Define(stage, "/World/GoldBall")
        sphere.CreateRadiusAttr(0.5)
        UsdGeom.Xformable(sphere).AddTranslateOp().Set(Gf.Vec3d(0.9, 0.3, 0.5))
        binding = UsdShade.MaterialBindingAPI.Apply(sphere.GetPrim())
        # The material exists only once the document composes: bind by path.
        binding.GetDirectBindingRel().SetTargets(["/World/Looks/Mtlx/Materials/Gold"])
    add_light(stage, "distant", "/World/Lights/Sun", rotate_xyz=(30.0, 20.0, 0.0),
              intensity=2.5)
    add_light(stage, "sphere", "/World/Lights/Bulb", translate=(1.0, -1.5, 2.5),
              intensity=15.0, radius=0.2)
    stage.GetRootLayer().Save()
    return path
