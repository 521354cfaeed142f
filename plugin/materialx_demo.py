"""The demo shot with MaterialX looks: the stage issue 15's numbers are measured on.

`write_materialx_demo` writes ``shot_materialx.usda`` beside a built demo
(`demo_stage.build_demo_stage`): a layer that sublayers ``shot.usda`` and
gives every UsdPreviewSurface material a MaterialX network on the ``mtlx``
render context, which the sync prefers - the same geometry, lights and
camera with production-style materials, so a comparison isolates the
materials.  Half the looks become ``standard_surface``, half
``open_pbr_surface`` (`OPEN_PBR_MATERIALS`); the UsdPreviewSurface pattern
nodes become their MaterialX library counterparts (``ND_UsdUVTexture_23``,
``ND_UsdPrimvarReader_vector2``, ``ND_UsdTransform2d``, all node graphs the
front-end expands), and the ceramic's normal map goes through ``normalmap``.
The universal outputs stay as each material's fallback.

The translation of inputs is a look-development convention, not an identity:
the two surfaces have their own models (Oren-Nayar diffuse, energy-
compensated layering), so the MaterialX shot is a different image of the
same scene.

    python -m lightspeed.materialx_demo DEMO_DIR    # after `lightspeed demo --out DEMO_DIR`
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from pxr import Gf, Sdf, Usd, UsdShade

from lightspeed.bake.atomic_files import atomic_write
from lightspeed.delegate.mtlx_documents import SDF_VALUE_TYPES
from lightspeed.specialize.materialx_library import node_definition

MATERIALX_SHOT_FILE = "shot_materialx.usda"
STANDARD_SURFACE = "ND_standard_surface_surfaceshader"
OPEN_PBR = "ND_open_pbr_surface_surfaceshader"
OPEN_PBR_MATERIALS = frozenset({"PlasterWall", "Gold", "TintedGlass", "WarmEmitter",
                                "RoughPlastic"})

# UsdPreviewSurface input -> the surface's input (None: not carried over).
_SURFACE_INPUTS = {
    STANDARD_SURFACE: {
        "diffuseColor": "base_color", "metallic": "metalness",
        "roughness": "specular_roughness", "ior": "specular_IOR", "clearcoat": "coat",
        "clearcoatRoughness": "coat_roughness", "emissiveColor": "emission_color",
        "specularColor": "specular_color", "opacity": "opacity", "normal": "normal",
    },
    OPEN_PBR: {
        "diffuseColor": "base_color", "metallic": "base_metalness",
        "roughness": "specular_roughness", "ior": "specular_ior", "clearcoat": "coat_weight",
        "clearcoatRoughness": "coat_roughness", "emissiveColor": "emission_color",
        "specularColor": "specular_color", "opacity": "geometry_opacity",
        "normal": "geometry_normal",
    },
}
# Inputs set whatever the preview surface says: full-weight base, and
# emission enabled (its colour carries the amount, as in UsdPreviewSurface).
_FIXED_INPUTS = {
    STANDARD_SURFACE: {"base": 1.0, "emission": 1.0, "specular_roughness": 0.5},
    OPEN_PBR: {"base_weight": 1.0, "emission_luminance": 1.0, "specular_roughness": 0.5},
}
# UsdPreviewSurface family -> MaterialX library definition, with output renames.
_PATTERNS = {
    "UsdUVTexture": ("ND_UsdUVTexture_23", {}),
    "UsdPrimvarReader_float2": ("ND_UsdPrimvarReader_vector2", {"result": "out"}),
    "UsdTransform2d": ("ND_UsdTransform2d", {"result": "out"}),
}
_WRAP_MODES = {"repeat": "periodic", "clamp": "clamp", "black": "constant", "mirror": "mirror",
               "useMetadata": "periodic"}
_COLOR_SPACES = {"sRGB": "srgb_texture", "raw": "raw", "auto": ""}


def write_materialx_demo(demo_dir: str | os.PathLike[str]) -> Path:
    """Write ``shot_materialx.usda`` beside the demo in ``demo_dir`` (atomic)."""
    demo_dir = Path(demo_dir)
    shot = demo_dir / "shot.usda"
    if not shot.is_file():
        raise FileNotFoundError(f"{shot}: build the demo first (lightspeed demo --out {demo_dir})")
    out = demo_dir / MATERIALX_SHOT_FILE

    def write(temp: str) -> None:
        # atomic_write's temporary name keeps the .usda suffix, in the same folder.
        layer = Sdf.Layer.CreateNew(temp)
        layer.subLayerPaths.append(f"./{shot.name}")
        layer.comment = "The demo shot's looks as MaterialX networks (lightspeed.materialx_demo)."
        stage = Usd.Stage.Open(layer)
        stage.SetEditTarget(layer)
        for prim in stage.Traverse():
            if prim.IsA(UsdShade.Material):
                _convert_material(UsdShade.Material(prim))
        layer.Save()

    atomic_write(str(out), write)
    return out


def _convert_material(material: UsdShade.Material) -> None:
    preview, _, _ = material.ComputeSurfaceSource()
    if not preview or preview.GetShaderId() != "UsdPreviewSurface":
        return
    name = material.GetPrim().GetName()
    surface_id = OPEN_PBR if name in OPEN_PBR_MATERIALS else STANDARD_SURFACE
    converter = _NetworkConverter(material)
    surface = converter.define(material.GetPath().AppendChild("MtlxSurface"), surface_id)
    for input_name, value in _FIXED_INPUTS[surface_id].items():
        converter.set_value(surface, surface_id, input_name, value)
    for preview_name, target in _SURFACE_INPUTS[surface_id].items():
        source = preview.GetInput(preview_name)
        if not source:
            continue
        if preview_name == "specularColor" and not _uses_specular_workflow(preview):
            continue
        if preview_name == "normal":
            converter.connect_normal_map(surface, target, source)
            continue
        converter.carry(surface, surface_id, target, source)
    material.CreateSurfaceOutput("mtlx").ConnectToSource(surface.ConnectableAPI(), "out")


def _uses_specular_workflow(preview: UsdShade.Shader) -> bool:
    flag = preview.GetInput("useSpecularWorkflow")
    return bool(flag and flag.Get())


class _NetworkConverter:
    """Copies one material's UsdPreviewSurface network into MaterialX nodes."""

    def __init__(self, material: UsdShade.Material):
        self.material = material
        self.stage = material.GetPrim().GetStage()
        self.converted: dict[str, tuple[UsdShade.Shader, dict[str, str]]] = {}

    def define(self, path: Sdf.Path, nodedef: str) -> UsdShade.Shader:
        shader = UsdShade.Shader.Define(self.stage, path)
        shader.CreateIdAttr(nodedef)
        for output, mx_type in node_definition(nodedef).outputs.items():
            shader.CreateOutput(output, SDF_VALUE_TYPES.get(mx_type, Sdf.ValueTypeNames.Token))
        return shader

    def set_value(self, shader: UsdShade.Shader, nodedef: str, name: str, value) -> None:
        mx_type = node_definition(nodedef).input(name).mx_type
        if mx_type == "color3" and isinstance(value, (int, float)):
            value = Gf.Vec3f(value, value, value)
        shader.CreateInput(name, SDF_VALUE_TYPES[mx_type]).Set(value)

    def carry(self, shader: UsdShade.Shader, nodedef: str, target: str,
              source: UsdShade.Input) -> None:
        """Give ``target`` what the preview input ``source`` holds: its value,
        its interface connection, or a converted upstream node's output."""
        mx_type = node_definition(nodedef).input(target).mx_type
        usd_input = shader.CreateInput(target, SDF_VALUE_TYPES[mx_type])
        connections, _ = source.GetConnectedSources()
        if not connections:
            value = source.Get()
            if value is not None:
                self.set_value(shader, nodedef, target, value)
            return
        info = connections[0]
        if info.sourceType == UsdShade.AttributeType.Input:  # a material interface input
            usd_input.ConnectToSource(info.source.GetInput(info.sourceName))
            return
        upstream, renames = self.pattern(UsdShade.Shader(info.source.GetPrim()))
        usd_input.ConnectToSource(upstream.ConnectableAPI(),
                                  renames.get(info.sourceName, info.sourceName))

    def pattern(self, node: UsdShade.Shader, *, raw_normal_map: bool = False
                ) -> tuple[UsdShade.Shader, dict[str, str]]:
        key = f"{node.GetPath()}:{raw_normal_map}"
        if key in self.converted:
            return self.converted[key]
        nodedef, renames = _PATTERNS[node.GetShaderId()]
        copy = self.define(node.GetPath().GetParentPath().AppendChild(
            f"{node.GetPrim().GetName()}_mtlx"), nodedef)
        definition = node_definition(nodedef)
        for usd_input in node.GetInputs():
            name = usd_input.GetBaseName()
            if definition.input(name) is None:
                if name == "sourceColorSpace":
                    space = _COLOR_SPACES.get(str(usd_input.Get()), "")
                    if space:
                        copy.CreateInput("file", Sdf.ValueTypeNames.Asset).GetAttr() \
                            .SetColorSpace(space)
                continue
            if raw_normal_map and name in ("scale", "bias"):
                continue  # normalmap decodes [0, 1] itself
            if name in ("wrapS", "wrapT"):
                self.set_value(copy, nodedef, name, _WRAP_MODES.get(str(usd_input.Get()),
                                                                    "periodic"))
                continue
            self.carry(copy, nodedef, name, usd_input)
        self.converted[key] = (copy, renames)
        return copy, renames

    def connect_normal_map(self, surface: UsdShade.Shader, target: str,
                           source: UsdShade.Input) -> None:
        connections, _ = source.GetConnectedSources()
        if not connections or connections[0].sourceType != UsdShade.AttributeType.Output:
            return  # a constant tangent-space normal: the surface's own normal
        info = connections[0]
        texture, _ = self.pattern(UsdShade.Shader(info.source.GetPrim()), raw_normal_map=True)
        normal_map = self.define(surface.GetPath().GetParentPath().AppendChild("NormalMap"),
                                 "ND_normalmap_float")
        normal_map.CreateInput("in", Sdf.ValueTypeNames.Float3).ConnectToSource(
            texture.ConnectableAPI(), "rgb")
        surface.CreateInput(target, Sdf.ValueTypeNames.Float3).ConnectToSource(
            normal_map.ConnectableAPI(), "out")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lightspeed.materialx_demo",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("demo_dir", help="folder of a built demo (lightspeed demo --out DIR)")
    args = parser.parse_args(argv)
    print(write_materialx_demo(args.demo_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["MATERIALX_SHOT_FILE", "OPEN_PBR_MATERIALS", "write_materialx_demo"]
