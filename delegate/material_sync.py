"""UsdShade material binding and network sync.

A UsdShadeMaterial is a container of Shader prims (possibly grouped in
NodeGraphs) whose inputs hold values or connect to other shaders' outputs or
to the material's *interface* inputs, the knobs a look artist publishes.  The
renderer needs the network reachable from the surface terminal with every
connection resolved to either a producing shader output or a value, and, for
each value, the attribute a user edits to change it (``param_path``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

from lightspeed.bake.scene import (Connection, Material, ShaderInput, ShaderNode, SkippedPrim,
                                   reads_texture_file)
from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.materialx_frontend import MTLX_RENDER_CONTEXT, definition_support
from lightspeed.specialize.materialx_library import is_materialx_shader
from lightspeed.specialize.shader_registry import is_supported_shader
from lightspeed.specialize.textures import probe_texture
from lightspeed.specialize.usdshade_frontend import connection_cycle, connection_cycle_error

from .input_checks import check_finite_value

UNIVERSAL_RENDER_CONTEXT = UsdShade.Tokens.universalRenderContext  # ""
# UsdLux's texture input (rect and dome lights): its asset is a texture.
LIGHT_TEXTURE_INPUT = ".inputs:texture:file"


def binding_purposes(
    material_purpose: str, settings_purposes: tuple[str, ...] | None
) -> tuple[str, ...]:
    """The material purposes to try, strongest first.

    An explicit non-default ``material_purpose`` (e.g. "preview" from the
    command line) wins; otherwise the render settings' authored
    ``materialBindingPurposes`` are used, else ("full", "") - "" being
    UsdShade's allPurpose.
    """
    if material_purpose not in ("full", "preview", ""):
        raise InputError(
            f"material purpose must be 'full' or 'preview', not {material_purpose!r}",
            where="material_purpose",
        )
    if material_purpose != "full" or not settings_purposes:
        purposes = (material_purpose, "")
    else:
        purposes = tuple(settings_purposes)
    # Deduplicate, keeping order (("", "") when asked for allPurpose).
    return tuple(dict.fromkeys(purposes))


def bound_material(prim: Usd.Prim, purposes: tuple[str, ...]) -> UsdShade.Material | None:
    """The material bound to ``prim`` for the first purpose that binds one."""
    api = UsdShade.MaterialBindingAPI(prim)
    for purpose in purposes:
        material, _relationship = api.ComputeBoundMaterial(purpose)
        if material and material.GetPrim().IsValid():
            return material
    return None


def plain_value(value: Any, attr_path: str, diagnostics: Diagnostics) -> Any:
    """A USD attribute value as plain Python / numpy (docs/architecture.md 3.1): Gf
    vectors become float tuples, matrices nested tuples, tokens and strings
    str, assets their resolved absolute path ("" with a warning if missing)."""
    if value is None:
        return None
    if isinstance(value, Sdf.AssetPath):
        return resolve_asset(value, attr_path, diagnostics)
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (Gf.Quatf, Gf.Quatd, Gf.Quath)):
        return (float(value.GetReal()), *map(float, value.GetImaginary()))
    if isinstance(
        value, (Gf.Matrix2d, Gf.Matrix3d, Gf.Matrix4d, Gf.Matrix2f, Gf.Matrix3f, Gf.Matrix4f)
    ):
        return tuple(tuple(float(x) for x in row) for row in np.asarray(value))
    if isinstance(value, Sdf.AssetPathArray):
        return tuple(resolve_asset(v, attr_path, diagnostics) for v in value)
    if type(value).__module__.startswith("pxr.Gf"):
        return tuple(float(x) for x in value)
    if type(value).__module__.startswith("pxr.Vt"):
        array = np.asarray(value)
        return array if array.dtype.kind in "biuf" else tuple(str(x) for x in value)
    return str(value)


def resolve_asset(asset: Sdf.AssetPath, attr_path: str, diagnostics: Diagnostics) -> str:
    """The resolved absolute path of an asset value; "" (with a
    ``missing-asset`` warning naming the attribute) when it does not resolve.
    ``<UDIM>`` tile sets are not supported: "" and a warning."""
    authored = asset.path
    if not authored:
        return ""
    if "<UDIM>" in authored.upper():
        diagnostics.warn(
            "unsupported",
            attr_path,
            f"UDIM texture @{authored}@ is not supported; using the fallback",
        )
        return ""
    if not asset.resolvedPath:
        diagnostics.warn("missing-asset", attr_path, f"asset @{authored}@ could not be resolved")
        return ""
    if attr_path.endswith(LIGHT_TEXTURE_INPUT):
        return checked_texture(asset.resolvedPath, attr_path, diagnostics)
    return asset.resolvedPath


def checked_texture(file: str, attr_path: str, diagnostics: Diagnostics,
                    reader: str | None = None) -> str:
    """``file`` if it can be read as a texture, else "" with an
    ``unreadable-texture`` warning at the attribute that names it.

    The check is `textures.probe_texture`, the first step of loading: a file
    that is unreadable (not an image, truncated, failing a checksum, an
    unsupported layout) or refused (over `textures.MAX_TEXTURE_PIXELS`) is
    reported here, at sync, where the attribute is known - so ``info`` says
    what ``render`` would - and the renderer uses the fallback without
    trying it again.  ``reader`` is the shader input that reads the value
    when that is not ``attr_path`` itself (a material interface input).
    """
    if not file:
        return file
    try:
        probe_texture(file)
    except InputError as exc:
        via = f" (read by {reader})" if reader and reader != attr_path else ""
        diagnostics.warn("unreadable-texture", attr_path,
                         f"texture @{file}@{via}: {exc.message}; using the fallback")
        return ""
    return file


@dataclass
class MaterialSync:
    """Turns bound UsdShadeMaterials into `Material` networks, once each.

    Material ids are assigned 1..M in the order meshes first bind them, so
    only materials something renders with are synced.  Unsupported shader ids
    are reported as `SkippedPrim`s (once per shader prim) but the node stays in
    the network so connections do not dangle; the renderer falls back.
    """

    frame: float
    diagnostics: Diagnostics
    skipped: dict[str, SkippedPrim]
    materials: dict[str, Material] = field(default_factory=dict)

    def sync(self, material: UsdShade.Material) -> Material:
        path = str(material.GetPath())
        if path not in self.materials:
            self.materials[path] = self._build(material, len(self.materials) + 1)
        return self.materials[path]

    def _build(self, material: UsdShade.Material, material_id: int) -> Material:
        path = str(material.GetPath())
        nodes: dict[str, ShaderNode] = {}
        # A MaterialX network (the ``mtlx`` render context) is preferred; the
        # universal output stays as its fallback.
        universal = self._terminal(material.ComputeSurfaceSource(UNIVERSAL_RENDER_CONTEXT), nodes)
        mtlx = None
        if material.GetSurfaceOutput(MTLX_RENDER_CONTEXT):
            mtlx = self._terminal(material.ComputeSurfaceSource(MTLX_RENDER_CONTEXT), nodes)
        surface = mtlx or universal
        fallback = universal if mtlx is not None and universal != mtlx else None
        displacement = self._terminal(
            material.ComputeDisplacementSource(UNIVERSAL_RENDER_CONTEXT), nodes
        )
        roots = [t.node for t in (surface, fallback, displacement) if t is not None]
        cycle = connection_cycle(nodes, roots)
        if cycle is not None:
            raise connection_cycle_error(path, cycle)
        if surface is None:
            contexts = sorted(
                {
                    o.GetBaseName().split(":")[0]
                    for o in material.GetOutputs()
                    if ":" in o.GetBaseName()
                }
            )
            extra = f" (it has outputs for render contexts {contexts})" if contexts else ""
            self.diagnostics.warn(
                "material",
                path,
                f"material has no universal-render-context or mtlx surface{extra}; "
                "meshes bound to it use the displayColor fallback",
            )
        return Material(
            path=path,
            material_id=material_id,
            nodes=nodes,
            surface=surface,
            displacement=displacement,
            fallback_surface=fallback,
        )

    def _terminal(self, source, nodes: dict[str, ShaderNode]) -> Connection | None:
        shader, output_name, _source_type = source
        if not shader or not shader.GetPrim().IsValid():
            return None
        self._collect(shader, nodes)
        return Connection(node=str(shader.GetPath()), output=str(output_name))

    def _collect(self, root: UsdShade.Shader, nodes: dict[str, ShaderNode]) -> None:
        """Add ``root`` and every shader upstream of it to ``nodes``."""
        pending = [root]
        while pending:
            shader = pending.pop()
            path = str(shader.GetPath())
            if path in nodes:
                continue
            inputs: dict[str, ShaderInput] = {}
            shader_id = self._shader_id(shader)
            for shader_input in shader.GetInputs():
                resolved = self._input(shader_input, shader_id)
                if resolved is None:
                    continue
                inputs[resolved.name] = resolved
                if resolved.connection is not None:
                    stage = shader.GetPrim().GetStage()
                    pending.append(UsdShade.Shader(stage.GetPrimAtPath(resolved.connection.node)))
            nodes[path] = ShaderNode(path=path, shader_id=shader_id, inputs=inputs)

    def _shader_id(self, shader: UsdShade.Shader) -> str:
        shader_id = shader.GetShaderId() or ""
        path = str(shader.GetPath())
        if not is_supported_shader(shader_id) and path not in self.skipped:
            if is_materialx_shader(shader_id):
                why = definition_support(shader_id)
                reason = f"MaterialX node {shader_id!r} is not supported ({why}); the renderer falls back"
            elif shader_id:
                reason = f"unsupported shader id {shader_id!r}; the renderer falls back"
            else:
                source = shader.GetImplementationSource()
                reason = (
                    f"shader has no info:id (implementationSource {source!r}); "
                    "the renderer falls back"
                )
            self.skipped[path] = SkippedPrim(path, "Shader", reason)
        return str(shader_id)

    def _input(self, shader_input: UsdShade.Input, shader_id: str) -> ShaderInput | None:
        """Resolve one shader input; None when it is neither authored nor
        connected (the shader's own default applies).  A UsdUVTexture's file
        is checked as a texture (`checked_texture`)."""
        attr = shader_input.GetAttr()
        connected = shader_input.HasConnectedSource()
        if not connected and not attr.HasAuthoredValue():
            return None
        name = str(shader_input.GetBaseName())
        type_name = str(shader_input.GetTypeName())
        time = Usd.TimeCode(self.frame)
        producers = shader_input.GetValueProducingAttributes(shaderOutputsOnly=False)
        if len(producers) > 1:
            self.diagnostics.warn(
                "material",
                str(attr.GetPath()),
                f"input has {len(producers)} connected sources; using the first",
            )
        if producers:
            producer = producers[0]
            base, kind = UsdShade.Utils.GetBaseNameAndType(producer.GetName())
            if kind == UsdShade.AttributeType.Output:
                if not producer.GetPrim().IsA(UsdShade.Shader):
                    self.diagnostics.warn(
                        "material",
                        str(attr.GetPath()),
                        f"connected to {producer.GetPath()}, which is not a shader output; ignored",
                    )
                    return None
                # A connection holds no value; param_path still names the
                # input itself so reports and globs see one consistent name.
                return ShaderInput(
                    name=name,
                    type_name=type_name,
                    connection=Connection(node=str(producer.GetPrim().GetPath()), output=str(base)),
                    param_path=str(attr.GetPath()),
                )
            producer_path = str(producer.GetPath())
            value = plain_value(producer.Get(time), producer_path, self.diagnostics)
            if reads_texture_file(shader_id, name, type_name) and isinstance(value, str):
                value = checked_texture(value, producer_path, self.diagnostics,
                                        reader=str(attr.GetPath()))
            # The attribute that holds the value is the one to fix (a
            # material's interface input when the shader reads one).
            check_finite_value(value, name, producer_path)
            return ShaderInput(
                name=name,
                type_name=type_name,
                value=value,
                param_path=producer_path,
                color_space=str(producer.GetColorSpace()) if producer.HasColorSpace() else "",
            )
        # Connected to an interface input that holds no value: the shader's
        # default applies, but the interface input is still the knob to edit.
        return ShaderInput(
            name=name,
            type_name=type_name,
            value=None,
            param_path=_interface_end(shader_input),
            authored=False,
        )


def _interface_end(shader_input: UsdShade.Input) -> str:
    """Follow interface-input connections to the last input in the chain."""
    current = shader_input
    seen = set()
    while True:
        sources, _invalid = current.GetConnectedSources()
        if not sources:
            return str(current.GetAttr().GetPath())
        info = sources[0]
        if info.sourceType != UsdShade.AttributeType.Input:
            return str(current.GetAttr().GetPath())
        upstream = info.source.GetInput(info.sourceName)
        if not upstream:
            return str(current.GetAttr().GetPath())
        key = str(upstream.GetAttr().GetPath())
        if key in seen:  # a connection cycle: stop where it closes
            return key
        seen.add(key)
        current = upstream


def material_bind_subsets(prim: Usd.Prim, frame: float) -> list[tuple[Usd.Prim, np.ndarray]]:
    """The face GeomSubsets of the ``materialBind`` family on ``prim``, each
    with its face indices: per-face material assignment."""
    result = []
    for subset in UsdShade.MaterialBindingAPI(prim).GetMaterialBindSubsets():
        if subset.GetElementTypeAttr().Get() != UsdGeom.Tokens.face:
            continue
        indices = np.asarray(subset.GetIndicesAttr().Get(Usd.TimeCode(frame)) or [], dtype=np.int64)
        result.append((subset.GetPrim(), indices))
    return result
