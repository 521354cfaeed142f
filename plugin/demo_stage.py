"""The embedded demo shot that ``lightspeed demo`` renders.

`build_demo_stage` writes, with no downloads, a small lit room whose purpose
is coverage: every feature the reference renderer supports appears at least
once, so one bake and one preview exercise the whole pipeline.

* Geometry: a floor and two walls (Mesh, one wall shaded only by its
  ``displayColor`` fallback), six UsdGeom.Sphere gprims, a torus Mesh with
  normals and a faceVarying ``st``, a semi-transparent glass pane, and a
  small sphere whose time-sampled translate moves it across the shutter.
* Materials (UsdPreviewSurface): rough and smooth dielectrics, gold metal,
  red clearcoat, emission, the specular workflow, a textured floor through
  UsdPrimvarReader_float2 -> UsdTransform2d -> UsdUVTexture, a tangent-space
  normal map (raw colour space, scale 2 / bias -1), transparency, and a
  material interface input.
* Lights: eight, covering all six concrete UsdLux types (rect, sphere,
  distant, disk, cylinder, dome), with ShapingAPI, ShadowAPI, exposure,
  colour temperature, ``normalize``, diffuse/specular multipliers, light
  linking and shadow linking.
* A camera with a shutter interval and a UsdRender.Settings prim (640x360)
  named as the stage's render settings.

Everything is procedural and seeded, so the same call writes byte-identical
files.  Every file is written to a temporary name in its final directory and
then renamed into place, textures before the shot, so a killed build never
leaves a half-written file and a shot never references a missing texture.

Units are metres (metersPerUnit = 1), +Y is up, and the camera looks from the
open front of the room (+Z) towards the back wall (-Z).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import OpenEXR
from PIL import Image
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdRender, UsdShade, Vt

from lightspeed.bake.atomic_files import atomic_write

__all__ = [
    "DEMO_VERSION",
    "SHOT_FILE",
    "build_demo_stage",
]

#: Bumped whenever the content of the shot changes (recorded in customLayerData).
DEMO_VERSION = 1
#: Seed of every random choice in the textures.
DEMO_SEED = 20240611

SHOT_FILE = "shot.usda"
TEXTURE_DIR = "textures"
FLOOR_TEXTURE = "oak_planks.png"
NORMAL_TEXTURE = "ceramic_bumps_normal.png"
SKY_TEXTURE = "sky_latlong.exr"

FLOOR_TEXTURE_SIZE = 512
NORMAL_TEXTURE_SIZE = 256
SKY_TEXTURE_SIZE = (256, 128)  # width x height, 2:1 as lat-long requires

FRAME = 1.0
SHUTTER = (-0.25, 0.25)

ROOM_HALF_SIZE = 3.0  # the floor spans [-3, 3] in x and z
WALL_HEIGHT = 3.0

#: Centre of the row of material spheres: the key light aims here.
SUBJECT_CENTER = (0.0, 0.3, -1.5)
SPHERE_RADIUS = 0.3

MOVING_SPHERE_CENTER = (1.6, 0.2, 0.9)
MOVING_SPHERE_RADIUS = 0.2
MOVING_SPHERE_TRAVEL = 0.4  # metres along +X between shutter open and close

#: Direction the sun's light travels (the distant light's -Z axis).  It comes
#: from the open right side and slightly from behind, steep enough that the
#: back wall's shadow stops short of the sphere tops.
SUN_TRAVEL_DIRECTION = (-0.8, -0.5, 0.25)

WORLD = Sdf.Path("/World")
ROOM = WORLD.AppendChild("Room")
PROPS = WORLD.AppendChild("Props")
LOOKS = WORLD.AppendChild("Looks")
LIGHTS = WORLD.AppendChild("Lights")
CAMERA = WORLD.AppendChild("Camera")
RENDER_SETTINGS = Sdf.Path("/Render/Settings")

_INPUT_TYPES = {
    "diffuseColor": Sdf.ValueTypeNames.Color3f,
    "emissiveColor": Sdf.ValueTypeNames.Color3f,
    "specularColor": Sdf.ValueTypeNames.Color3f,
    "useSpecularWorkflow": Sdf.ValueTypeNames.Int,
    "metallic": Sdf.ValueTypeNames.Float,
    "roughness": Sdf.ValueTypeNames.Float,
    "clearcoat": Sdf.ValueTypeNames.Float,
    "clearcoatRoughness": Sdf.ValueTypeNames.Float,
    "opacity": Sdf.ValueTypeNames.Float,
    "opacityMode": Sdf.ValueTypeNames.Token,
    "opacityThreshold": Sdf.ValueTypeNames.Float,
    "ior": Sdf.ValueTypeNames.Float,
    "normal": Sdf.ValueTypeNames.Normal3f,
}


# --------------------------------------------------------------------------
# Atomic file writing


def write_atomically(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary name beside `path`, then rename
    (`atomic_files.atomic_write`: readers see the old file or the whole new
    one; a killed writer's temporary file is swept by the next)."""
    atomic_write(str(path), lambda temp: write(Path(temp)))


def write_png(path: Path, pixels: np.ndarray) -> None:
    """Write an HxWx3 uint8 array as an 8-bit RGB PNG, atomically."""
    image = Image.fromarray(pixels, mode="RGB")
    write_atomically(path, lambda tmp: image.save(tmp, format="PNG"))


def write_exr(path: Path, pixels: np.ndarray) -> None:
    """Write an HxWx3 float32 array as a ZIP-compressed scanline EXR."""

    def write(tmp: Path) -> None:
        # OpenEXR.File mutates the dicts it is given: build fresh ones.
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        channels = {"RGB": np.ascontiguousarray(pixels, dtype=np.float32)}
        OpenEXR.File(header, channels).write(str(tmp))

    write_atomically(path, write)


def write_text(path: Path, text: str) -> None:
    write_atomically(path, lambda tmp: tmp.write_bytes(text.encode("utf-8")))


# --------------------------------------------------------------------------
# Procedural textures


def _srgb_to_u8(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(values * 255.0), 0, 255).astype(np.uint8)


def draw_oak_planks(rng: np.random.Generator, size: int = FLOOR_TEXTURE_SIZE) -> np.ndarray:
    """A seamlessly tiling plank floor in sRGB: 8 boards across, running
    along t, two staggered butt joints per column, wavy grain, dark gaps.

    Everything periodic is periodic over the tile (integer frequencies,
    joints taken modulo the tile), so ``wrap = repeat`` shows no seam.
    """
    columns = 8
    board = size // columns
    y = np.arange(size, dtype=np.float64)[:, None]
    x = np.arange(size, dtype=np.float64)[None, :]
    column = (x // board).astype(int)
    u = (x % board) / board  # position across the board, 0..1

    # Two joints per column, staggered: each column's boards get an id.
    first_joint = rng.integers(0, size, columns)
    board_length = rng.integers(size * 3 // 8, size * 5 // 8, columns)
    second_joint = (first_joint + board_length) % size
    j0 = first_joint[column]
    j1 = second_joint[column]
    along = (y - j0) % size  # distance past the first joint, wrapped
    second_board = along >= ((j1 - j0) % size)
    board_id = column * 2 + second_board

    tone = rng.uniform(0.82, 1.08, columns * 2)[board_id]
    lines = rng.integers(5, 10, columns * 2)[board_id]
    waviness = rng.uniform(0.15, 0.45, columns * 2)[board_id]
    wave_freq = rng.integers(1, 4, columns * 2)[board_id]
    phase = rng.uniform(0.0, 2.0 * math.pi, columns * 2)[board_id]
    grain = 0.5 + 0.5 * np.sin(
        2.0
        * math.pi
        * (u * lines + waviness * np.sin(2.0 * math.pi * wave_freq * y / size + phase))
    )
    fibre = rng.uniform(-0.025, 0.025, (size, size))
    shade = tone * (0.80 + 0.20 * grain**3) + fibre

    oak = np.array([0.78, 0.58, 0.38])  # sRGB-encoded base colour
    rgb = shade[..., None] * oak

    # Gaps: two pixels straddling each board edge (so the tile's own edge
    # falls inside a gap, not on a wood-to-gap step) and at each butt joint.
    gap = ((x + 1) % board < 2) | ((y - j0) % size < 2) | ((y - j1) % size < 2)
    rgb = np.where(gap[..., None], oak * 0.25, rgb)
    return _srgb_to_u8(rgb)


def draw_bump_normal_map(size: int = NORMAL_TEXTURE_SIZE, cells: int = 4) -> np.ndarray:
    """A tangent-space normal map of rounded bumps, `cells` x `cells` per tile.

    Height per cell is ``(1 - r^2/R^2)^2`` inside radius R (smooth at the
    rim); the normal is ``normalize(-k dh/da, -k dh/db, 1)`` with +Y (green)
    along +t (OpenGL convention, as UsdPreviewSurface expects).  Row 0 of the
    image is t = 1, because st's origin is the bottom-left of the image.
    """
    radius = 0.38
    strength = 0.2  # max tilt = atan(0.2 * 1.54 / R) ~ 39 degrees
    centres = (np.arange(size) + 0.5) / size
    s = centres[None, :]
    t = 1.0 - centres[:, None]
    a = (s * cells) % 1.0 - 0.5
    b = (t * cells) % 1.0 - 0.5
    a, b = np.broadcast_arrays(a, b)
    falloff = np.maximum(0.0, 1.0 - (a * a + b * b) / radius**2)
    dh_da = -4.0 * a / radius**2 * falloff
    dh_db = -4.0 * b / radius**2 * falloff
    normal = np.stack([-strength * dh_da, -strength * dh_db, np.ones_like(a)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    return _srgb_to_u8(normal * 0.5 + 0.5)


def latlong_directions(width: int, height: int) -> np.ndarray:
    """World directions of lat-long pixel centres per the DomeLight doc:
    x runs longitude +pi -> -pi, y runs latitude +pi/2 -> -pi/2; longitude 0
    is +Z and longitude +pi/2 is +X."""
    lon = math.pi - 2.0 * math.pi * (np.arange(width) + 0.5) / width
    lat = 0.5 * math.pi - math.pi * (np.arange(height) + 0.5) / height
    lon, lat = np.meshgrid(lon, lat)
    return np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], axis=-1)


def sun_direction() -> np.ndarray:
    """Unit vector towards the sun (opposite to the distant light's travel)."""
    d = -np.asarray(SUN_TRAVEL_DIRECTION, dtype=np.float64)
    return d / np.linalg.norm(d)


def draw_sky(width: int = SKY_TEXTURE_SIZE[0], height: int = SKY_TEXTURE_SIZE[1]) -> np.ndarray:
    """A linear-light sky: blue zenith, warm horizon, dull ground and a sun
    blob (core plus halo) where the distant 'sun' light comes from."""
    dirs = latlong_directions(width, height)
    up = dirs[..., 1:2]
    zenith = np.array([0.25, 0.42, 0.85])
    horizon = np.array([1.0, 0.78, 0.55])
    ground = np.array([0.22, 0.20, 0.18])
    w = np.sqrt(np.clip(up, 0.0, 1.0))
    sky = horizon * (1.0 - w) + zenith * w
    # Blend to the ground over a few degrees below the horizon.
    g = np.clip(-up / 0.08, 0.0, 1.0)
    g = g * g * (3.0 - 2.0 * g)
    rgb = sky * (1.0 - g) + ground * g

    angle = np.arccos(np.clip(dirs @ sun_direction(), -1.0, 1.0))[..., None]
    sun_colour = np.array([1.0, 0.9, 0.75])
    rgb = rgb + sun_colour * (
        40.0 * np.exp(-((angle / 0.035) ** 2)) + 1.5 * np.exp(-((angle / 0.2) ** 2))
    )
    return rgb.astype(np.float32)


def write_textures(texture_dir: Path) -> None:
    texture_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(DEMO_SEED)
    write_png(texture_dir / FLOOR_TEXTURE, draw_oak_planks(rng))
    write_png(texture_dir / NORMAL_TEXTURE, draw_bump_normal_map())
    write_exr(texture_dir / SKY_TEXTURE, draw_sky())


# --------------------------------------------------------------------------
# Mesh generation


def quad_grid(
    origin: Sequence[float],
    u_edge: Sequence[float],
    v_edge: Sequence[float],
    divisions: tuple[int, int],
    st_repeats: tuple[float, float] = (1.0, 1.0),
) -> dict[str, np.ndarray]:
    """A planar grid of quads spanning ``origin + a*u_edge + b*v_edge``.

    Faces wind counter-clockwise seen from ``u_edge x v_edge``, which is also
    the authored normal; `st` is per vertex and spans `st_repeats`.
    """
    nu, nv = divisions
    o, eu, ev = (np.asarray(v, dtype=np.float64) for v in (origin, u_edge, v_edge))
    a = np.linspace(0.0, 1.0, nu + 1)
    b = np.linspace(0.0, 1.0, nv + 1)
    bb, aa = np.meshgrid(b, a, indexing="ij")  # row-major over v, then u
    points = o + aa[..., None] * eu + bb[..., None] * ev
    st = np.stack([aa * st_repeats[0], bb * st_repeats[1]], axis=-1)

    def vid(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return j * (nu + 1) + i

    j, i = np.meshgrid(np.arange(nv), np.arange(nu), indexing="ij")
    faces = np.stack([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)], axis=-1)
    n = np.cross(eu, ev)
    n /= np.linalg.norm(n)
    return {
        "points": points.reshape(-1, 3),
        "normals": np.tile(n, ((nu + 1) * (nv + 1), 1)),
        "counts": np.full(nu * nv, 4),
        "indices": faces.reshape(-1),
        "st": st.reshape(-1, 2),
    }


def torus_mesh(
    major: float, minor: float, rings: int, sides: int, st_repeats: tuple[int, int]
) -> dict[str, np.ndarray]:
    """A closed torus around +Y: shared points, outward vertex normals, and a
    faceVarying `st` so the texture wraps `st_repeats` times without seam
    vertices (the seam lives only in st)."""
    phi = 2.0 * math.pi * np.arange(rings) / rings  # around the major circle
    theta = 2.0 * math.pi * np.arange(sides) / sides  # around the tube
    p, t = np.meshgrid(phi, theta, indexing="ij")
    ring = major + minor * np.cos(t)
    points = np.stack([ring * np.cos(p), minor * np.sin(t), ring * np.sin(p)], axis=-1)
    normals = np.stack([np.cos(t) * np.cos(p), np.sin(t), np.cos(t) * np.sin(p)], axis=-1)

    i, j = np.meshgrid(np.arange(rings), np.arange(sides), indexing="ij")
    i1, j1 = (i + 1) % rings, (j + 1) % sides
    # (i, j) -> (i, j+1) -> (i+1, j+1) -> (i+1, j) winds with d/dtheta x d/dphi,
    # which points out of the tube.
    faces = np.stack([i * sides + j, i * sides + j1, i1 * sides + j1, i1 * sides + j], axis=-1)
    # st per face corner, using unwrapped indices so the last row/column
    # reaches s = repeats instead of jumping back to 0.
    corner_i = np.stack([i, i, i + 1, i + 1], axis=-1)
    corner_j = np.stack([j, j + 1, j + 1, j], axis=-1)
    st = np.stack([corner_i / rings * st_repeats[0], corner_j / sides * st_repeats[1]], axis=-1)
    return {
        "points": points.reshape(-1, 3),
        "normals": normals.reshape(-1, 3),
        "counts": np.full(rings * sides, 4),
        "indices": faces.reshape(-1),
        "st": st.reshape(-1, 2),
    }


# --------------------------------------------------------------------------
# Authoring helpers


def _vec3f_array(values: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(values, dtype=np.float32))


def define_mesh(
    stage: Usd.Stage,
    path: Sdf.Path,
    mesh: dict[str, np.ndarray],
    st_interpolation: str = UsdGeom.Tokens.vertex,
    double_sided: bool = False,
) -> UsdGeom.Mesh:
    prim = UsdGeom.Mesh.Define(stage, path)
    points = _vec3f_array(mesh["points"])
    prim.CreatePointsAttr(points)
    prim.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh["counts"].astype(np.int32)))
    prim.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh["indices"].astype(np.int32)))
    prim.CreateNormalsAttr(_vec3f_array(mesh["normals"]))
    prim.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    # Polygonal, not Catmull-Clark: the authored shape is the render shape.
    prim.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    prim.CreateDoubleSidedAttr(double_sided)
    prim.CreateExtentAttr(UsdGeom.Mesh.ComputeExtent(points))
    st = UsdGeom.PrimvarsAPI(prim).CreatePrimvar(
        "st", Sdf.ValueTypeNames.TexCoord2fArray, st_interpolation
    )
    st.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(mesh["st"], dtype=np.float32)))
    return prim


def define_sphere(
    stage: Usd.Stage, path: Sdf.Path, center: Sequence[float], radius: float
) -> UsdGeom.Sphere:
    sphere = UsdGeom.Sphere.Define(stage, path)
    sphere.CreateRadiusAttr(radius)
    sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-radius), Gf.Vec3f(radius)]))
    sphere.AddTranslateOp().Set(Gf.Vec3d(*center))
    return sphere


def aim_angles(direction: Sequence[float]) -> tuple[float, float]:
    """(pitch, yaw) in degrees such that ``rotateXYZ = (pitch, yaw, 0)`` turns
    -Z (where cameras look and area lights emit) into `direction`.

    rotateXYZ applies X first: pitching -Z gives (0, sin p, -cos p), and the
    yaw about Y then gives (-cos p sin a, sin p, -cos p cos a).
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    pitch = math.degrees(math.asin(d[1]))
    yaw = math.degrees(math.atan2(-d[0], -d[2]))
    return round(pitch, 3), round(yaw, 3)


def place_aimed(
    xformable: UsdGeom.Xformable,
    position: Sequence[float],
    target: Sequence[float] | None = None,
    direction: Sequence[float] | None = None,
) -> None:
    """Translate to `position` and turn -Z towards `target` (or along `direction`)."""
    if direction is None:
        assert target is not None
        direction = np.subtract(target, position)
    pitch, yaw = aim_angles(direction)
    xformable.AddTranslateOp().Set(Gf.Vec3d(*position))
    xformable.AddRotateXYZOp().Set(Gf.Vec3f(pitch, yaw, 0.0))


def define_material(
    stage: Usd.Stage, name: str, doc: str, **inputs: object
) -> tuple[UsdShade.Material, UsdShade.Shader]:
    """A Material with one UsdPreviewSurface whose inputs are set from `inputs`."""
    material = UsdShade.Material.Define(stage, LOOKS.AppendChild(name))
    material.GetPrim().SetDocumentation(doc)
    surface = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("PreviewSurface"))
    surface.CreateIdAttr("UsdPreviewSurface")
    for input_name, value in inputs.items():
        surface.CreateInput(input_name, _INPUT_TYPES[input_name]).Set(value)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    return material, surface


def define_st_reader(stage: Usd.Stage, material: UsdShade.Material) -> UsdShade.Shader:
    reader = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("STReader"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    return reader


def define_uv_texture(
    stage: Usd.Stage,
    material: UsdShade.Material,
    name: str,
    file: str,
    st_source: UsdShade.Shader,
    color_space: str,
) -> UsdShade.Shader:
    texture = UsdShade.Shader.Define(stage, material.GetPath().AppendChild(name))
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
    texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
        st_source.ConnectableAPI(), "result"
    )
    texture.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("repeat")
    texture.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("repeat")
    texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(color_space)
    texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    return texture


def bind(prim: Usd.Prim, material: UsdShade.Material) -> None:
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)


def texture_asset(name: str) -> str:
    return f"./{TEXTURE_DIR}/{name}"


# --------------------------------------------------------------------------
# Materials


def author_floor_material(stage: Usd.Stage) -> UsdShade.Material:
    """Oak planks: st -> Transform2d (5 degrees, x1.2) -> sRGB texture -> diffuse.

    The rotation is deliberately not a multiple of 90 degrees so a sign error
    in the Transform2d implementation shows in the image.
    """
    material, surface = define_material(
        stage,
        "OakPlanks",
        "Textured wooden floor; exercises the UsdTransform2d node.",
        roughness=0.6,
    )
    reader = define_st_reader(stage, material)
    transform = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("PlankTransform"))
    transform.CreateIdAttr("UsdTransform2d")
    transform.CreateInput("in", Sdf.ValueTypeNames.Float2).ConnectToSource(
        reader.ConnectableAPI(), "result"
    )
    transform.CreateInput("rotation", Sdf.ValueTypeNames.Float).Set(5.0)
    transform.CreateInput("scale", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(1.2, 1.2))
    transform.CreateInput("translation", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(0.1, 0.0))
    transform.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    texture = define_uv_texture(
        stage, material, "PlankTexture", texture_asset(FLOOR_TEXTURE), transform, "sRGB"
    )
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        texture.ConnectableAPI(), "rgb"
    )
    return material


def author_normal_mapped_material(stage: Usd.Stage) -> UsdShade.Material:
    """Glazed ceramic with a tangent-space bump normal map.

    Per the UsdPreviewSurface spec, an 8-bit normal map is read raw (no sRGB
    decode) and remapped from [0, 1] to [-1, 1] with scale 2 and bias -1.
    """
    material, surface = define_material(
        stage,
        "CeramicBumps",
        "Glazed ceramic whose bumps come from a tangent-space normal map.",
        diffuseColor=Gf.Vec3f(0.75, 0.72, 0.65),
        roughness=0.35,
    )
    reader = define_st_reader(stage, material)
    texture = define_uv_texture(
        stage, material, "NormalTexture", texture_asset(NORMAL_TEXTURE), reader, "raw"
    )
    texture.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(2.0, 2.0, 2.0, 1.0))
    texture.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(-1.0, -1.0, -1.0, 0.0))
    surface.CreateInput("normal", Sdf.ValueTypeNames.Normal3f).ConnectToSource(
        texture.ConnectableAPI(), "rgb"
    )
    return material


def author_rough_plastic_material(stage: Usd.Stage) -> UsdShade.Material:
    """Rough blue plastic whose colour and roughness are material interface
    inputs: editing /World/Looks/RoughPlastic.inputs:roughness must reach the
    shader through the connection."""
    material, surface = define_material(
        stage, "RoughPlastic", "Rough dielectric with an interface."
    )
    for name, type_name, value in (
        ("roughness", Sdf.ValueTypeNames.Float, 0.8),
        ("baseColor", Sdf.ValueTypeNames.Color3f, Gf.Vec3f(0.2, 0.35, 0.6)),
    ):
        interface = material.CreateInput(name, type_name)
        interface.Set(value)
        target = "diffuseColor" if name == "baseColor" else name
        surface.CreateInput(target, _INPUT_TYPES[target]).ConnectToSource(interface)
    return material


def author_materials(stage: Usd.Stage) -> dict[str, UsdShade.Material]:
    UsdGeom.Scope.Define(stage, LOOKS)
    materials = {
        "floor": author_floor_material(stage),
        "ceramic": author_normal_mapped_material(stage),
        "rough": author_rough_plastic_material(stage),
    }
    simple = {
        "plaster": (
            "PlasterWall",
            "Matte painted plaster on the back wall.",
            {"diffuseColor": Gf.Vec3f(0.62, 0.58, 0.52), "roughness": 0.9},
        ),
        "smooth": (
            "SmoothPorcelain",
            "Smooth white dielectric.",
            {"diffuseColor": Gf.Vec3f(0.85, 0.85, 0.82), "roughness": 0.15, "ior": 1.5},
        ),
        "gold": (
            "Gold",
            "Metallic workflow: diffuseColor is the metal's F0.",
            {"diffuseColor": Gf.Vec3f(1.0, 0.766, 0.336), "metallic": 1.0, "roughness": 0.3},
        ),
        "clearcoat": (
            "RedClearcoat",
            "Red base under a near-mirror clearcoat (car paint).",
            {
                "diffuseColor": Gf.Vec3f(0.55, 0.04, 0.03),
                "roughness": 0.45,
                "clearcoat": 1.0,
                "clearcoatRoughness": 0.05,
            },
        ),
        # Emission ~1 glows against lit mid-albedo surfaces (radiance ~0.2-0.5)
        # without blowing out at exposure 0.
        "emissive": (
            "WarmEmitter",
            "Self-lit warm glow.",
            {
                "diffuseColor": Gf.Vec3f(0.05, 0.05, 0.05),
                "emissiveColor": Gf.Vec3f(1.2, 0.6, 0.25),
                "roughness": 0.5,
            },
        ),
        "specular": (
            "TintedSpecular",
            "Specular workflow: specularColor is F0, not derived from metallic.",
            {
                "useSpecularWorkflow": 1,
                "diffuseColor": Gf.Vec3f(0.05, 0.25, 0.12),
                "specularColor": Gf.Vec3f(0.35, 0.55, 0.9),
                "roughness": 0.25,
            },
        ),
        "glass": (
            "TintedGlass",
            "Thin tinted glass; opacity blends, it does not cut out (threshold 0).",
            {
                "diffuseColor": Gf.Vec3f(0.6, 0.8, 0.75),
                "roughness": 0.05,
                "opacity": 0.35,
                "opacityMode": "transparent",
                "opacityThreshold": 0.0,
                "ior": 1.5,
            },
        ),
    }
    for key, (name, doc, inputs) in simple.items():
        materials[key] = define_material(stage, name, doc, **inputs)[0]
    return materials


# --------------------------------------------------------------------------
# Geometry


def add_room(stage: Usd.Stage, materials: dict[str, UsdShade.Material]) -> None:
    """Floor, back wall and left wall; front, right and top stay open so the
    dome and the sun reach inside."""
    UsdGeom.Xform.Define(stage, ROOM)
    h = ROOM_HALF_SIZE
    # u = +X, v = -Z gives normal +Y; st repeats the plank tile 3 times.
    floor = define_mesh(
        stage,
        ROOM.AppendChild("Floor"),
        quad_grid((-h, 0.0, h), (2 * h, 0.0, 0.0), (0.0, 0.0, -2 * h), (6, 6), (3.0, 3.0)),
    )
    floor.GetPrim().SetDocumentation(
        "6 m x 6 m plank floor; the st primvar repeats the texture 3x3."
    )
    bind(floor.GetPrim(), materials["floor"])

    back = define_mesh(
        stage,
        ROOM.AppendChild("BackWall"),
        quad_grid((-h, 0.0, -h), (2 * h, 0.0, 0.0), (0.0, WALL_HEIGHT, 0.0), (6, 3), (2.0, 1.0)),
        double_sided=True,
    )
    bind(back.GetPrim(), materials["plaster"])

    # u = -Z, v = +Y gives normal +X (facing into the room).
    left = define_mesh(
        stage,
        ROOM.AppendChild("LeftWall"),
        quad_grid((-h, 0.0, h), (0.0, 0.0, -2 * h), (0.0, WALL_HEIGHT, 0.0), (6, 3), (2.0, 1.0)),
        double_sided=True,
    )
    left.GetPrim().SetDocumentation("No material bound: shades with the displayColor fallback.")
    left.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.35, 0.45, 0.55)]))


def add_material_spheres(stage: Usd.Stage, materials: dict[str, UsdShade.Material]) -> None:
    """Six spheres in a row in front of the back wall, 0.9 m apart, so every
    one is seen whole from the camera."""
    order = [
        ("RoughSphere", "rough"),
        ("SmoothSphere", "smooth"),
        ("GoldSphere", "gold"),
        ("ClearcoatSphere", "clearcoat"),
        ("EmissiveSphere", "emissive"),
        ("SpecularSphere", "specular"),
    ]
    cx, cy, cz = SUBJECT_CENTER
    for k, (name, key) in enumerate(order):
        x = cx + 0.9 * (k - (len(order) - 1) / 2)
        sphere = define_sphere(stage, PROPS.AppendChild(name), (x, cy, cz), SPHERE_RADIUS)
        bind(sphere.GetPrim(), materials[key])


def add_torus(stage: Usd.Stage, materials: dict[str, UsdShade.Material]) -> None:
    # Tilted 45 degrees towards the camera and kept low and forward, so it
    # hides none of the spheres behind it (its top is at ~0.76 m).
    mesh = define_mesh(
        stage,
        PROPS.AppendChild("Torus"),
        torus_mesh(0.32, 0.11, 64, 32, (6, 1)),
        st_interpolation=UsdGeom.Tokens.faceVarying,
    )
    mesh.GetPrim().SetDocumentation(
        "Normal-mapped torus; faceVarying st wraps 6x around the ring."
    )
    mesh.AddTranslateOp().Set(Gf.Vec3d(-0.2, 0.39, 0.8))
    mesh.AddRotateXOp().Set(45.0)
    bind(mesh.GetPrim(), materials["ceramic"])


def add_glass_pane(stage: Usd.Stage, materials: dict[str, UsdShade.Material]) -> None:
    """An upright 1.2 m x 1.1 m pane at front left; the rough and smooth
    spheres are seen through it."""
    pane = define_mesh(
        stage,
        PROPS.AppendChild("GlassPane"),
        quad_grid((-0.6, 0.0, 0.0), (1.2, 0.0, 0.0), (0.0, 1.1, 0.0), (1, 1)),
        double_sided=True,
    )
    pane.GetPrim().SetDocumentation(
        "Semi-transparent (opacity 0.35); excluded from the key's shadowLink."
    )
    pane.AddTranslateOp().Set(Gf.Vec3d(-1.9, 0.0, 0.5))
    pane.AddRotateYOp().Set(15.0)
    bind(pane.GetPrim(), materials["glass"])


def add_moving_sphere(stage: Usd.Stage, materials: dict[str, UsdShade.Material]) -> None:
    """Translate sampled at shutter open, frame and shutter close: it moves
    MOVING_SPHERE_TRAVEL along +X while the shutter is open (motion blur)."""
    sphere = UsdGeom.Sphere.Define(stage, PROPS.AppendChild("MovingSphere"))
    r = MOVING_SPHERE_RADIUS
    sphere.CreateRadiusAttr(r)
    sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-r), Gf.Vec3f(r)]))
    sphere.GetPrim().SetDocumentation("Moves 0.4 m along +X over the shutter interval.")
    translate = sphere.AddTranslateOp()
    x, y, z = MOVING_SPHERE_CENTER
    for offset in (SHUTTER[0], 0.0, SHUTTER[1]):
        fraction = offset / (SHUTTER[1] - SHUTTER[0])  # -0.5, 0, +0.5
        translate.Set(
            Gf.Vec3d(x + MOVING_SPHERE_TRAVEL * fraction, y, z), Usd.TimeCode(FRAME + offset)
        )
    bind(sphere.GetPrim(), materials["rough"])  # shares RoughPlastic with RoughSphere


# --------------------------------------------------------------------------
# Lights
#
# Exposure budget, from first principles.  A UsdLux light's radiance is
# L = intensity * 2^exposure (nits).  Targets at the sphere row centre
# S = (0, 0.3, -1.5): total irradiance E ~ 3, key dominant, fill ~ key/3;
# a Lambertian albedo rho then reflects rho * E / pi (rho 0.5 -> ~0.45).
#
#   key   rect 1.2 x 0.8 (A = 0.96) at (-2.5, 3.2, 2.5) aimed at S:
#         d^2 = 2.5^2 + 2.9^2 + 4.0^2 = 30.66, on axis (cone and focus = 1)
#         E = L A / d^2 = (16 * 2^2) * 0.96 / 30.66 = 2.00
#   fill  sphere r = 0.3 at (2.6, 1.8, 2.0): d^2 = 2.6^2 + 1.5^2 + 3.5^2 = 21.26
#         E = L pi r^2 / d^2 = 50 * 0.2827 / 21.26 = 0.665  (= key / 3.0)
#   rim   distant, angle 2 deg: E = L pi sin^2(1 deg) = 800 * 9.57e-4 = 0.77
#         on faces towards the sun (the floor gets 0.77 * sin 30.8 deg = 0.39)
#   dome  intensity 0.6 x the sky texture, whose solid-angle mean luminance
#         over the upper hemisphere is 0.60 (sun included): sky radiance
#         0.36; an unoccluded upward face would get 0.6 * 1.71 = 1.03 (the
#         cosine-weighted integral of the texture), the walls block part.
#   down  disk r = 0.25 at y = 2.95 over the right spheres, top at d = 2.35:
#         E = 9 * pi 0.0625 / 5.5 = 0.32
#   soft  rect 2 x 1.5 overhead, normalize on, so L = I / A and
#         E ~ I / d^2 = 1.6 / 2.3^2 = 0.30 at the sphere tops
#   lamp  sphere r = 0.08, 3200 K, by the left wall: at the rough sphere
#         d^2 = 1.82, E = 30 * pi 0.0064 / 1.82 = 0.33; the wall 0.3 m
#         away would get 6.7 (a hot spot), hence it is light-linked out.
#   neon  cylinder r = 0.025, 3 m: projected area 2 r l = 0.15 m^2, so at the
#         spheres (d ~ 1.5) E <= 4 * 0.15 / 2.25 = 0.27 (less off its ends).


def _apply_common(
    light: UsdLux.BoundableLightBase | UsdLux.NonboundableLightBase,
    doc: str,
    intensity: float,
    color: tuple[float, float, float] = (1.0, 1.0, 1.0),
    exposure: float = 0.0,
) -> UsdLux.LightAPI:
    api = UsdLux.LightAPI(light.GetPrim())
    light.GetPrim().SetDocumentation(doc)
    api.CreateIntensityAttr(intensity)
    api.CreateExposureAttr(exposure)
    api.CreateColorAttr(Gf.Vec3f(*color))
    return api


def add_key_light(stage: Usd.Stage) -> UsdLux.RectLight:
    key = UsdLux.RectLight.Define(stage, LIGHTS.AppendChild("Key"))
    api = _apply_common(
        key,
        "Shaped key softbox from front left; its shadows ignore the glass pane.",
        intensity=16.0,
        exposure=2.0,
        color=(1.0, 0.97, 0.92),
    )
    key.CreateWidthAttr(1.2)
    key.CreateHeightAttr(0.8)
    place_aimed(key, (-2.5, 3.2, 2.5), target=SUBJECT_CENTER)
    shaping = UsdLux.ShapingAPI.Apply(key.GetPrim())
    shaping.CreateShapingConeAngleAttr(40.0)
    shaping.CreateShapingConeSoftnessAttr(0.3)
    shaping.CreateShapingFocusAttr(2.0)
    shadow = UsdLux.ShadowAPI.Apply(key.GetPrim())
    shadow.CreateShadowEnableAttr(True)
    shadow.CreateShadowColorAttr(Gf.Vec3f(0.0, 0.0, 0.0))
    # A thin glass pane should not throw a solid shadow: a classic cheat.
    api.GetShadowLinkCollectionAPI().ExcludePath(PROPS.AppendChild("GlassPane"))
    return key


def add_fill_light(stage: Usd.Stage) -> UsdLux.SphereLight:
    fill = UsdLux.SphereLight.Define(stage, LIGHTS.AppendChild("Fill"))
    api = _apply_common(
        fill,
        "Cool fill from front right, a third of the key, half specular.",
        intensity=50.0,
        color=(0.85, 0.92, 1.0),
    )
    api.CreateSpecularAttr(0.5)  # keep its highlight from competing with the key's
    fill.CreateRadiusAttr(0.3)
    fill.AddTranslateOp().Set(Gf.Vec3d(2.6, 1.8, 2.0))
    return fill


def add_rim_light(stage: Usd.Stage) -> UsdLux.DistantLight:
    rim = UsdLux.DistantLight.Define(stage, LIGHTS.AppendChild("Sun"))
    # Set explicitly: the schema's fallback intensity is 50000.
    _apply_common(
        rim,
        "Sun from the open right side, grazing from behind; matches the sky's sun blob.",
        intensity=800.0,
        color=(1.0, 0.92, 0.8),
    )
    rim.CreateAngleAttr(2.0)
    pitch, yaw = aim_angles(SUN_TRAVEL_DIRECTION)
    rim.AddRotateXYZOp().Set(Gf.Vec3f(pitch, yaw, 0.0))
    UsdLux.ShadowAPI.Apply(rim.GetPrim()).CreateShadowEnableAttr(True)
    return rim


def add_sky_dome(stage: Usd.Stage) -> UsdLux.DomeLight:
    dome = UsdLux.DomeLight.Define(stage, LIGHTS.AppendChild("Sky"))
    _apply_common(
        dome, "Procedural lat-long sky: soft ambient, warm horizon, sun blob.", intensity=0.6
    )
    dome.CreateTextureFileAttr(Sdf.AssetPath(texture_asset(SKY_TEXTURE)))
    dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
    return dome


def add_downlight(stage: Usd.Stage) -> UsdLux.DiskLight:
    disk = UsdLux.DiskLight.Define(stage, LIGHTS.AppendChild("Downlight"))
    _apply_common(disk, "Recessed ceiling downlight over the right-hand spheres.", intensity=9.0)
    disk.CreateRadiusAttr(0.25)
    disk.AddTranslateOp().Set(Gf.Vec3d(1.4, 2.95, -1.5))
    disk.AddRotateXOp().Set(-90.0)  # -Z (emission) -> -Y (down)
    return disk


def add_neon_tube(stage: Usd.Stage) -> UsdLux.CylinderLight:
    neon = UsdLux.CylinderLight.Define(stage, LIGHTS.AppendChild("Neon"))
    _apply_common(
        neon,
        "Magenta neon tube along the back wall (its axis is local X); casts no shadows.",
        intensity=4.0,
        color=(1.0, 0.25, 0.7),
    )
    neon.CreateLengthAttr(3.0)
    neon.CreateRadiusAttr(0.025)
    neon.AddTranslateOp().Set(Gf.Vec3d(0.0, 1.9, -2.9))
    UsdLux.ShadowAPI.Apply(neon.GetPrim()).CreateShadowEnableAttr(False)
    return neon


def add_practical_lamp(stage: Usd.Stage) -> UsdLux.SphereLight:
    lamp = UsdLux.SphereLight.Define(stage, LIGHTS.AppendChild("Practical"))
    api = _apply_common(
        lamp,
        "Tungsten bulb (3200 K) by the left wall; light-linked off that wall.",
        intensity=30.0,
    )
    api.CreateEnableColorTemperatureAttr(True)
    api.CreateColorTemperatureAttr(3200.0)
    lamp.CreateRadiusAttr(0.08)
    lamp.AddTranslateOp().Set(Gf.Vec3d(-2.7, 1.2, -0.6))
    # The wall is 0.3 m away and would get a hot spot of E ~ 6.7.
    api.GetLightLinkCollectionAPI().ExcludePath(ROOM.AppendChild("LeftWall"))
    return lamp


def add_softbox(stage: Usd.Stage) -> UsdLux.RectLight:
    soft = UsdLux.RectLight.Define(stage, LIGHTS.AppendChild("Softbox"))
    api = _apply_common(
        soft, "Overhead softbox; normalized, so resizing it keeps its power.", intensity=1.6
    )
    api.CreateNormalizeAttr(True)
    soft.CreateWidthAttr(2.0)
    soft.CreateHeightAttr(1.5)
    soft.AddTranslateOp().Set(Gf.Vec3d(-0.5, 2.9, -1.2))
    soft.AddRotateXOp().Set(-90.0)  # -Z (emission) -> -Y (down)
    return soft


def add_lights(stage: Usd.Stage) -> None:
    UsdGeom.Scope.Define(stage, LIGHTS)
    add_key_light(stage)
    add_fill_light(stage)
    add_rim_light(stage)
    add_sky_dome(stage)
    add_downlight(stage)
    add_neon_tube(stage)
    add_practical_lamp(stage)
    add_softbox(stage)


# --------------------------------------------------------------------------
# Camera and render settings


def add_camera(stage: Usd.Stage) -> UsdGeom.Camera:
    """35 mm lens on a 36 x 20.25 back (16:9, 54 x 32 degrees), from the open
    front, high enough that the forward props sit below the sphere row."""
    camera = UsdGeom.Camera.Define(stage, CAMERA)
    camera.GetPrim().SetDocumentation(
        "Shot camera: no depth of field (fStop 0), shutter -0.25..0.25."
    )
    camera.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    camera.CreateFocalLengthAttr(35.0)
    camera.CreateHorizontalApertureAttr(36.0)
    camera.CreateVerticalApertureAttr(20.25)
    camera.CreateClippingRangeAttr(Gf.Vec2f(0.1, 100.0))
    camera.CreateFStopAttr(0.0)
    camera.CreateFocusDistanceAttr(7.0)
    camera.CreateExposureAttr(0.0)
    camera.CreateShutterOpenAttr(SHUTTER[0])
    camera.CreateShutterCloseAttr(SHUTTER[1])
    place_aimed(camera, (0.0, 2.6, 5.4), target=(0.0, 0.5, -0.6))
    return camera


def add_render_settings(stage: Usd.Stage) -> UsdRender.Settings:
    UsdGeom.Scope.Define(stage, RENDER_SETTINGS.GetParentPath())
    settings = UsdRender.Settings.Define(stage, RENDER_SETTINGS)
    settings.CreateResolutionAttr(Gf.Vec2i(640, 360))
    settings.CreatePixelAspectRatioAttr(1.0)
    settings.CreateCameraRel().SetTargets([CAMERA])
    stage.SetMetadata("renderSettingsPrimPath", str(RENDER_SETTINGS))
    return settings


# --------------------------------------------------------------------------
# The shot


def author_demo_stage() -> Usd.Stage:
    """The demo shot as an in-memory stage (texture paths are relative to the
    directory `build_demo_stage` writes it to)."""
    stage = Usd.Stage.CreateInMemory()
    layer = stage.GetRootLayer()
    layer.documentation = (
        "Lightspeed demo shot: a lit room that exercises every supported feature."
    )
    layer.customLayerData = {
        "lightspeed:demo": {
            "version": DEMO_VERSION,
            "seed": DEMO_SEED,
            "generator": "lightspeed.demo_stage.build_demo_stage",
            "description": "Room with six material spheres, a normal-mapped torus, a glass pane, "
            "a motion-blurred sphere and eight lights of all six UsdLux types.",
        }
    }
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(FRAME)
    stage.SetEndTimeCode(FRAME)
    stage.SetTimeCodesPerSecond(24.0)
    stage.SetFramesPerSecond(24.0)

    world = UsdGeom.Xform.Define(stage, WORLD)
    stage.SetDefaultPrim(world.GetPrim())
    UsdGeom.Xform.Define(stage, PROPS)
    materials = author_materials(stage)
    add_room(stage, materials)
    add_material_spheres(stage, materials)
    add_torus(stage, materials)
    add_glass_pane(stage, materials)
    add_moving_sphere(stage, materials)
    add_lights(stage)
    add_camera(stage)
    add_render_settings(stage)
    return stage


def build_demo_stage(out_dir: str | os.PathLike[str]) -> Path:
    """Write ``out_dir/shot.usda`` and ``out_dir/textures/*``; return the shot path.

    Deterministic: the same call writes byte-identical files.  Textures are
    written first and the shot last, each atomically, so an interrupted build
    leaves any previous shot intact.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_textures(out / TEXTURE_DIR)
    shot = out / SHOT_FILE
    stage = author_demo_stage()  # keep the stage alive: it owns the layer
    write_text(shot, stage.GetRootLayer().ExportToString())
    return shot
