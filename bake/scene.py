"""The scene snapshot: what a frozen shot says, as plain data with no USD types.

docs/architecture.md section 3.1.  `delegate/` fills a `Scene` from a `Usd.Stage` at one
frame over the camera's shutter interval; `bake/` (the reference renderer, and
later the deep- and indirect-framebuffer bake) consumes it.  Living here, the
contract can be imported by both without a cycle, and nothing in it needs
`pxr`, so a host that is not USD can fill it too.

Conventions every producer and consumer shares:

* Positions, directions and matrices are in world space, float64 on the way in
  (the renderer moves them to camera-relative float32 itself).  Matrices are
  row-vector style like Gf: ``p_world = p_local @ M`` with the translation in
  the last row.
* Meshes are triangulated.  A mesh that moves over the shutter carries one
  array of world-space points per *motion time* (``Scene.motion_times``); a
  static mesh carries exactly one.  Consumers interpolate linearly between
  motion times.
* Every primvar (normals included) uses one representation that honours all
  interpolations: a value table and, per triangle corner, the row of the table
  that corner reads (``corner_index``).  Interpolating at barycentrics is then
  the same gather for constant, uniform, vertex, varying and faceVarying data.
* Prim ids are small positive integers, stable for a given stage (traversal
  order); 0 means "no prim" (background) in id AOVs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lightspeed.specialize.materialx_library import is_materialx_shader

INTERPOLATIONS = ("constant", "uniform", "vertex", "varying", "faceVarying")

LIGHT_TYPES = ("sphere", "rect", "disk", "distant", "dome", "cylinder")


@dataclass(frozen=True)
class Primvar:
    """A primvar resolved onto triangle corners.

    ``values`` has shape (rows, components), or (times, rows, components) for
    time-varying data such as normals of a deforming mesh (one slice per motion
    time, like ``Mesh.points``).  ``corner_index`` has shape (triangles, 3) and
    names the row each triangle corner reads; ``interpolation`` is the USD
    interpolation it came from (kept for reporting and for the bake's "never
    straddle a seam" rule).
    """

    name: str
    interpolation: str
    type_name: str  # Sdf value type name, e.g. "texCoord2f", "color3f", "float"
    values: np.ndarray
    corner_index: np.ndarray

    @property
    def components(self) -> int:
        return int(self.values.shape[-1])

    @property
    def time_varying(self) -> bool:
        return self.values.ndim == 3


@dataclass(frozen=True)
class Mesh:
    """One renderable triangle mesh (an Rprim) in world space.

    ``points``: (motion_times, vertices, 3) world-space positions; a static
    mesh has a leading dimension of 1.  ``triangles``: (T, 3) vertex indices,
    wound so that ``cross(p1 - p0, p2 - p0)`` is the front-facing geometric
    normal (left-handed USD meshes are re-wound on sync).  ``face_of_triangle``
    maps each triangle to the authored face it came from.
    ``normals`` is None when the stage authors none and the mesh is faceted
    (``subdivisionScheme = "none"``); smooth meshes without authored normals get
    computed vertex normals.
    """

    path: str
    prim_id: int
    points: np.ndarray
    triangles: np.ndarray
    face_of_triangle: np.ndarray
    normals: Primvar | None
    primvars: dict[str, Primvar]
    material_path: str | None
    double_sided: bool
    source_type: str = "Mesh"  # the USD prim type it came from (Sphere, Mesh, ...)
    instance_of: str | None = None  # prototype path for instanced geometry
    subdivision_scheme: str = "none"

    @property
    def moving(self) -> bool:
        return self.points.shape[0] > 1

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])


@dataclass(frozen=True)
class Connection:
    """A shader input connected to another node's output."""

    node: str  # shader prim path
    output: str  # output name without the "outputs:" prefix


@dataclass(frozen=True)
class ShaderInput:
    """One shader input after resolving material interface connections.

    Exactly one of ``value`` / ``connection`` is meaningful: a connected input
    has ``connection`` set and ``value`` None.  ``param_path`` is the USD
    attribute that actually holds the value (the material's interface input
    when the shader input is connected to one) - it is the name a user edits
    and the name dynamic-parameter globs match.  ``value`` uses plain Python
    and numpy types: float, int, bool, str (tokens, strings and resolved asset
    paths), tuples for vectors.
    """

    name: str
    type_name: str
    value: Any = None
    connection: Connection | None = None
    param_path: str = ""
    authored: bool = True
    color_space: str = ""  # the attribute's authored colorSpace metadata (MaterialX files)


@dataclass(frozen=True)
class ShaderNode:
    path: str
    shader_id: str  # info:id, e.g. "UsdPreviewSurface"
    inputs: dict[str, ShaderInput]

    def texture_inputs(self) -> list[ShaderInput]:
        """The unconnected inputs naming a texture file (`reads_texture_file`)."""
        return [i for name, i in self.inputs.items() if i.connection is None
                and reads_texture_file(self.shader_id, name, i.type_name)]


def reads_texture_file(shader_id: str, input_name: str, type_name: str) -> bool:
    """Whether a shader input names a texture file to read: UsdUVTexture's
    ``file``, every asset input of a MaterialX node (``image``'s ``file``...)."""
    return ((shader_id == "UsdUVTexture" and input_name == "file")
            or (is_materialx_shader(shader_id) and type_name == "asset"))


@dataclass(frozen=True)
class Material:
    """A UsdShade material network: shader nodes plus the surface terminal.

    ``surface`` is the connection of the material's ``outputs:mtlx:surface``
    when it has one (a MaterialX network), else of ``outputs:surface`` (the
    universal render context); None when the material has no usable surface.
    ``fallback_surface`` is the universal output of a material whose
    ``surface`` is the MaterialX one: what renders if that network cannot be
    lowered.
    """

    path: str
    material_id: int
    nodes: dict[str, ShaderNode]
    surface: Connection | None
    displacement: Connection | None = None
    fallback_surface: Connection | None = None

    @property
    def is_materialx(self) -> bool:
        """Whether any of its shaders is a MaterialX node."""
        return any(is_materialx_shader(node.shader_id) for node in self.nodes.values())


@dataclass(frozen=True)
class Light:
    """One UsdLux light (an Sprim) with every input it has, resolved.

    ``params`` maps input names without the ``inputs:`` prefix (``intensity``,
    ``shaping:cone:angle``, ``shadow:color``, ``texture:file``...) and the
    non-input attributes ``treatAsPoint``, ``treatAsLine`` and ``poleAxis`` to
    plain values; asset inputs hold resolved absolute paths ("" when missing).
    ``param_paths`` maps the same names to the USD attribute paths a host edits.
    ``transform`` is the light-to-world matrix at the frame (lights are not
    motion blurred).  ``light_link`` / ``shadow_link`` are boolean masks
    indexed by prim id (length ``Scene.prim_id_count``): True where the prim is
    illuminated by / casts shadows from this light.
    """

    path: str
    light_id: int
    type: str  # one of LIGHT_TYPES
    transform: np.ndarray
    params: dict[str, Any]
    param_paths: dict[str, str]
    has_shaping: bool
    has_shadow_api: bool
    light_link: np.ndarray
    shadow_link: np.ndarray
    dome_pole_axis: str = "Y"  # dome orientation resolved from schema/poleAxis

    def param(self, name: str, default: Any = None) -> Any:
        return self.params.get(name, default)


@dataclass(frozen=True)
class Camera:
    """A UsdGeomCamera resolved for rendering, aperture already conformed.

    Lengths follow UsdGeomCamera: ``focal_length`` and the apertures/offsets in
    tenths of a scene unit (what the schema stores), ``focus_distance`` and
    ``clipping`` in scene units.  ``transforms`` holds the camera-to-world
    matrix at each of ``Scene.motion_times`` (one entry when it does not move).
    ``f_stop`` 0 disables depth of field.  ``shutter_open``/``shutter_close``
    are offsets from the frame, in time codes.  ``exposure_scale`` is
    ``UsdGeomCamera.ComputeLinearExposureScale()`` at the frame.
    """

    path: str
    projection: str  # "perspective" | "orthographic"
    transforms: np.ndarray
    focal_length: float
    horizontal_aperture: float
    vertical_aperture: float
    horizontal_aperture_offset: float
    vertical_aperture_offset: float
    clipping: tuple[float, float]
    f_stop: float
    focus_distance: float
    shutter_open: float
    shutter_close: float
    exposure_scale: float

    @property
    def moving(self) -> bool:
        return self.transforms.shape[0] > 1


@dataclass(frozen=True)
class RenderSettings:
    """What a `UsdRender.Settings` prim asks for (or the defaults without one)."""

    path: str | None
    resolution: tuple[int, int]
    pixel_aspect_ratio: float = 1.0
    aspect_ratio_conform_policy: str = "expandAperture"
    instantaneous_shutter: bool = False
    disable_motion_blur: bool = False
    disable_depth_of_field: bool = False
    included_purposes: tuple[str, ...] = ("default", "render")
    material_binding_purposes: tuple[str, ...] = ("full", "")
    camera_path: str | None = None
    rendering_color_space: str = ""


@dataclass(frozen=True)
class SkippedPrim:
    """A prim the sync did not turn into renderable data, and why."""

    path: str
    type_name: str
    reason: str


@dataclass(frozen=True)
class Scene:
    """An immutable snapshot of a stage at ``frame`` over the shutter.

    ``motion_times`` are absolute time codes at which moving meshes and the
    camera were sampled (a single entry, the frame, without motion blur).
    ``skipped`` lists every prim that was not synced, by path; ``warnings``
    carries everything else worth telling the user (approximations, clamped
    values, missing textures).  ``link_paths[i]`` is the path whose
    collection membership decides light and shadow links of prim id ``i``
    (None for 0, the background): what a light added later is linked by.
    ``material_purpose`` is the binding purpose the sync asked for ("full"
    or "preview"): part of what a bake is of.
    """

    stage_path: str
    frame: float
    motion_times: tuple[float, ...]
    meshes: tuple[Mesh, ...]
    materials: dict[str, Material]
    lights: tuple[Light, ...]
    camera: Camera
    render_settings: RenderSettings
    prim_id_count: int
    skipped: tuple[SkippedPrim, ...] = ()
    warnings: tuple[str, ...] = ()
    meters_per_unit: float = 0.01
    up_axis: str = "Y"
    time_codes_per_second: float = 24.0
    stats: dict[str, Any] = field(default_factory=dict)
    link_paths: tuple[str | None, ...] = ()
    material_purpose: str = "full"

    def mesh_by_path(self, path: str) -> Mesh:
        for mesh in self.meshes:
            if mesh.path == path:
                return mesh
        raise KeyError(path)

    def light_by_path(self, path: str) -> Light:
        for light in self.lights:
            if light.path == path:
                return light
        raise KeyError(path)
