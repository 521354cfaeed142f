"""What a stage without a camera or lights gets: a framing camera and a
default light rig, authored into the lighting layer (issue 14).

Published assets - the USD Working Group's test stages among them - carry
geometry and materials but no camera and no lights; usdview, ``usdrecord``
and every DCC open them with a framing camera and a default light.  So does
every ``lightspeed`` command, and it does so the way the rest of the lighting
lives: as ordinary ``UsdGeom.Camera`` and ``UsdLux`` prims in the lighting
layer beside the shot (``<shot>.lighting.usda``, see `lighting_layer`), under
`DEFAULTS_ROOT`.  The shot's own layers are never written; a user can edit,
save or delete these prims like any others, and a saved session keeps them.

The sync itself never invents a camera (`camera_sync.select_camera` still
refuses a stage without one): the defaults are a decision of the command
that opens the shot, made once here and then ordinary scene data.

**The framing camera** looks at the centre of the world bounds of the
renderable gprims (the render settings' purposes, visible ones, at the
frame) from a three-quarter view: `FRAMING_AZIMUTH` degrees to the right of
the front and `FRAMING_ELEVATION` degrees above it, where the front is +Z
for a Y-up stage (USD's camera looks down -Z) and -Y for a Z-up one.  It is
perspective (`FRAMING_FOCAL_LENGTH` over the default 20.955 horizontal
aperture), its vertical aperture gives the image's aspect, and it stands
as near as it can with all eight corners of the bounds inside the image
(less a `FRAMING_MARGIN`), so every renderable prim's projection lies in
the image; an aspect policy that later expands the aperture keeps that.  The clipping range brackets that sphere.  It is
authored once: later commands at another resolution keep it (the aperture
is conformed to their image like any camera's), so a bake stays fresh.

**The default rig** is a constant-radiance dome (`DOME_RADIANCE`) and a key
distant light (`KEY_ILLUMINANCE`, angle `KEY_ANGLE`) over the framing view's
left shoulder, `KEY_AZIMUTH` degrees left of the view and `KEY_ELEVATION`
above it.  Both are independent of the scene's scale (neither falls off with
distance), so a model in centimetres and one in kilometres are lit alike;
the dome leaves no face black whichever way it points, and the key gives
shape and a visible shadow.  With UsdPreviewSurface's default grey (albedo
0.18) a face towards the key reads about 0.24 linear and one in shadow about
0.06, a 4:1 ratio.  ``--default-lights none`` leaves the rig out (and
deactivates a rig authored earlier, for that command only).  Once authored,
the lighting layer remembers it (`RIG_AUTHORED_KEY` in its custom data): a
rig the user deleted stays deleted.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from lightspeed.bake.atomic_files import atomic_write, write_bytes
from lightspeed.bake.scene import RenderSettings
from lightspeed.delegate.camera_sync import sync_render_settings
from lightspeed.delegate.light_sync import LIGHT_SCHEMAS
from lightspeed.delegate.stage_loading import open_stage
from lightspeed.specialize.diagnostics import Diagnostics, InputError, LightspeedError

from .lighting_layer import attach_lighting_layer, lighting_layer_path

DEFAULTS_ROOT = "/LightspeedDefaults"
FRAMING_CAMERA = f"{DEFAULTS_ROOT}/FramingCamera"
RIG_ROOT = f"{DEFAULTS_ROOT}/Lights"
DOME_LIGHT = f"{RIG_ROOT}/Dome"
KEY_LIGHT = f"{RIG_ROOT}/Key"
DEFAULT_LIGHTS = ("rig", "none")

FRAMING_AZIMUTH = 30.0  # degrees right of the front
FRAMING_ELEVATION = 20.0  # degrees above the horizon
FRAMING_FOCAL_LENGTH = 35.0
HORIZONTAL_APERTURE = 20.955  # UsdGeomCamera's default
FRAMING_MARGIN = 1.05  # the field of view kept free around the bounds: filter, motion

DOME_RADIANCE = 0.35
KEY_ILLUMINANCE = 3.0
KEY_ANGLE = 2.0  # degrees subtended: a soft but readable shadow edge
KEY_AZIMUTH = 35.0  # degrees left of the view direction
KEY_ELEVATION = 45.0

RIG_AUTHORED_KEY = "lightspeed:defaultLightsAuthored"


@dataclass
class ShotDefaults:
    """What opening a shot decided: the camera to render, what was authored
    into the lighting layer, and where that layer is."""

    stage: Usd.Stage
    camera_path: str | None  # None: the stage's own choice (render settings)
    lighting_layer: str | None  # the file, or None when nothing needed one
    authored: list[str] = field(default_factory=list)  # prim paths authored now
    framing_camera: bool = False  # the camera in use is the framing camera
    default_lights: list[str] = field(default_factory=list)  # the rig's lights in use
    layer: Sdf.Layer | None = None  # the lighting layer in the stage (maybe anonymous)
    unsaved: bool = False  # authored, not yet written to `lighting_layer`

    def save(self, diagnostics: Diagnostics) -> None:
        """Write what was authored to the lighting layer's file (once)."""
        if not self.unsaved:
            return
        self.unsaved = False
        if not _save(self.layer, self.lighting_layer, diagnostics):
            self.lighting_layer = None

    def report(self) -> dict:
        """For a command's JSON: what the defaults supplied."""
        return {"camera": self.camera_path, "framing_camera": self.framing_camera,
                "default_lights": list(self.default_lights),
                "authored": list(self.authored), "lighting_layer": self.lighting_layer}

    def note(self) -> str | None:
        """One line for a command's text output, or None when the stage had
        its own camera and lights."""
        parts = []
        if self.framing_camera:
            parts.append(f"framing camera {self.camera_path}")
        if self.default_lights:
            parts.append("default lights " + ", ".join(self.default_lights))
        if not parts:
            return None
        where = self.lighting_layer or "this command only (lighting layer not writable)"
        return f"using {' and '.join(parts)} (in {where})"


# ------------------------------------------------------------------ queries

def shot_cameras(stage: Usd.Stage) -> list[str]:
    """The stage's cameras outside `DEFAULTS_ROOT`, in traversal order."""
    return [str(p.GetPath()) for p in _traverse(stage)
            if p.IsA(UsdGeom.Camera) and not _is_default(p.GetPath())]


def stage_lights(stage: Usd.Stage) -> list[str]:
    """Every active light on the composed stage (the rig's included)."""
    return [str(p.GetPath()) for p in _traverse(stage) if p.GetTypeName() in LIGHT_SCHEMAS]


def renderable_bounds(stage: Usd.Stage, time: float,
                      purposes: tuple[str, ...] = ("default", "render")) -> Gf.Range3d:
    """World bounds of the visible gprims of ``purposes`` at ``time``
    (PointInstancers by their instances; prototypes are not rendered where
    they stand).  Extents are computed from the points, never read from a
    possibly stale ``extent`` hint."""
    cache = UsdGeom.BBoxCache(Usd.TimeCode(time), list(purposes), useExtentsHint=False)
    box = Gf.Range3d()
    iterator = iter(Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies()))
    for prim in iterator:
        instancer = prim.IsA(UsdGeom.PointInstancer)
        if not (instancer or prim.IsA(UsdGeom.Gprim)):
            continue
        if instancer:
            iterator.PruneChildren()
        range_ = cache.ComputeWorldBound(prim).ComputeAlignedRange()
        if range_.IsEmpty():
            continue
        corners = [range_.GetMin(), range_.GetMax()]
        if all(math.isfinite(v) for c in corners for v in c):
            box.UnionWith(range_)
    return box


@dataclass(frozen=True)
class FramingCamera:
    """A perspective camera framing a sphere: its camera-to-world matrix,
    lens and clipping range (see the module docstring)."""

    transform: Gf.Matrix4d
    focal_length: float
    horizontal_aperture: float
    vertical_aperture: float
    clipping_range: tuple[float, float]
    center: Gf.Vec3d
    radius: float
    eye: Gf.Vec3d
    up: Gf.Vec3d


def framing_camera(bounds: Gf.Range3d, up_axis: str, aspect: float) -> FramingCamera:
    """The framing camera for ``bounds`` on a stage of ``up_axis`` ("Y" or
    "Z"), for an image of ``aspect`` (width / height): the nearest camera
    on the framing direction from which all eight corners of the bounds
    project inside the image (shrunk by `FRAMING_MARGIN`)."""
    if bounds.IsEmpty():
        bounds = Gf.Range3d(Gf.Vec3d(-1, -1, -1), Gf.Vec3d(1, 1, 1))
    center = Gf.Vec3d(bounds.GetMidpoint())
    radius = 0.5 * Gf.Vec3d(bounds.GetSize()).GetLength()
    if not radius > 0:  # a point: a size the clipping range can hold
        radius = max(1e-3, 1e-6 * max(map(abs, center)))
        bounds = Gf.Range3d(center - Gf.Vec3d(radius, radius, radius),
                            center + Gf.Vec3d(radius, radius, radius))
    az, el = math.radians(FRAMING_AZIMUTH), math.radians(FRAMING_ELEVATION)
    right_of_front = math.sin(az) * math.cos(el)
    front, height = math.cos(az) * math.cos(el), math.sin(el)
    if up_axis == "Z":
        up, back = Gf.Vec3d(0, 0, 1), Gf.Vec3d(right_of_front, -front, height)
    else:
        up, back = Gf.Vec3d(0, 1, 0), Gf.Vec3d(right_of_front, height, front)
    back = back.GetNormalized()  # from the centre towards the camera
    right = Gf.Cross(up, back).GetNormalized()
    camera_up = Gf.Cross(back, right)
    aspect = aspect if math.isfinite(aspect) and aspect > 0 else 16.0 / 9.0
    horizontal = HORIZONTAL_APERTURE
    vertical = horizontal / aspect
    tan_x = 0.5 * horizontal / FRAMING_FOCAL_LENGTH / FRAMING_MARGIN
    tan_y = 0.5 * vertical / FRAMING_FOCAL_LENGTH / FRAMING_MARGIN
    # A corner at offset o from the centre, seen from centre + back * d,
    # lies at depth d - o.back; it is in the image when |o.right| <= tan_x *
    # depth and |o.up| <= tan_y * depth.
    offsets = [bounds.GetCorner(i) - center for i in range(8)]
    distance = max(max(abs(o * right) / tan_x, abs(o * camera_up) / tan_y) + o * back
                   for o in offsets)
    distance = max(distance, max(o * back for o in offsets) + 0.05 * radius)
    depths = [distance - o * back for o in offsets]
    eye = center + back * distance
    # SetLookAt builds world-to-camera; the prim's transform is its inverse.
    transform = Gf.Matrix4d().SetLookAt(eye, center, up).GetInverse()
    near = max(0.5 * min(depths), 1e-4 * distance)
    far = 1.5 * max(depths)
    return FramingCamera(transform, FRAMING_FOCAL_LENGTH, horizontal, vertical,
                         (near, far), center, radius, eye, up)


def key_light_transform(camera: FramingCamera) -> Gf.Matrix4d:
    """The key's orientation: its +Z (it shines down -Z) towards a point
    `KEY_AZIMUTH` left of the view and `KEY_ELEVATION` above it."""
    back = (camera.eye - camera.center).GetNormalized()  # towards the camera
    right = Gf.Cross(camera.up, back).GetNormalized()
    up = Gf.Cross(back, right)
    az, el = math.radians(KEY_AZIMUTH), math.radians(KEY_ELEVATION)
    toward_light = (back * (math.cos(el) * math.cos(az)) - right * (math.cos(el) * math.sin(az))
                    + up * math.sin(el)).GetNormalized()
    # Any frame whose z is toward_light: look from the light's side.
    return Gf.Matrix4d().SetLookAt(Gf.Vec3d(0, 0, 0), -toward_light, up).GetInverse()


# ---------------------------------------------------------------- authoring

def author_framing_camera(stage: Usd.Stage, camera: FramingCamera) -> str:
    """Define `FRAMING_CAMERA` (in the stage's current edit target)."""
    prim = UsdGeom.Camera.Define(stage, FRAMING_CAMERA)
    prim.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    prim.CreateFocalLengthAttr(float(camera.focal_length))
    prim.CreateHorizontalApertureAttr(float(camera.horizontal_aperture))
    prim.CreateVerticalApertureAttr(float(camera.vertical_aperture))
    prim.CreateClippingRangeAttr(Gf.Vec2f(*camera.clipping_range))
    prim.MakeMatrixXform().Set(camera.transform)
    prim.GetPrim().SetDocumentation(
        "Framing camera authored by lightspeed: the stage has no camera of its own.")
    return FRAMING_CAMERA


def author_default_rig(stage: Usd.Stage, camera: FramingCamera) -> list[str]:
    """Define the dome and the key (in the stage's current edit target)."""
    UsdGeom.Scope.Define(stage, RIG_ROOT)
    dome = UsdLux.DomeLight.Define(stage, DOME_LIGHT)
    dome.CreateIntensityAttr(DOME_RADIANCE)
    dome.CreateColorAttr(Gf.Vec3f(1.0, 1.0, 1.0))
    key = UsdLux.DistantLight.Define(stage, KEY_LIGHT)
    key.CreateIntensityAttr(KEY_ILLUMINANCE)
    key.CreateAngleAttr(KEY_ANGLE)
    key.CreateNormalizeAttr(True)  # irradiance = intensity, whatever the angle
    key.CreateColorAttr(Gf.Vec3f(1.0, 1.0, 1.0))
    key.MakeMatrixXform().Set(key_light_transform(camera))
    for light in (dome, key):
        light.GetPrim().SetDocumentation(
            "Default light authored by lightspeed: the stage has no lights of its own.")
    return [DOME_LIGHT, KEY_LIGHT]


# ------------------------------------------------------------------ opening

def open_shot(stage_path: str, *, camera: str | None = None,
              resolution: tuple[int, int] | None = None, frame: float | None = None,
              default_lights: str = "rig", lighting_layer: str | None = None,
              diagnostics: Diagnostics | None = None, save: bool = True) -> ShotDefaults:
    """Open ``stage_path`` with its lighting layer (when one exists or the
    defaults need one) and `apply_shot_defaults`.  What was authored is
    written (``save``; else by `ShotDefaults.save`, once the command's
    options are known good), aside and renamed into place; where the layer
    cannot be written, the defaults hold for this command only and a
    warning says so."""
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    check_default_lights(default_lights)
    stage = open_stage(stage_path, diagnostics)
    path = lighting_layer or lighting_layer_path(stage_path)
    layer = _open_lighting_layer(path)
    if layer is not None:
        attach_lighting_layer(stage, layer)
    shot = apply_shot_defaults(stage, layer, camera=camera, resolution=resolution, frame=frame,
                               default_lights=default_lights, name=os.path.basename(path))
    shot.lighting_layer = path if layer is not None or shot.authored else None
    shot.unsaved = bool(shot.authored)
    if save:
        shot.save(diagnostics)
    return shot


def check_default_lights(default_lights: str) -> None:
    if default_lights not in DEFAULT_LIGHTS:
        raise InputError(f"--default-lights must be one of {', '.join(DEFAULT_LIGHTS)} "
                         f"(got {default_lights!r})", where="--default-lights")


def apply_shot_defaults(stage: Usd.Stage, layer: Sdf.Layer | None, *,
                        camera: str | None = None, resolution: tuple[int, int] | None = None,
                        frame: float | None = None, default_lights: str = "rig",
                        name: str = "lighting.usda") -> ShotDefaults:
    """Decide the camera and author what is missing into ``layer`` (the
    lighting layer, sublayered in; an anonymous one is made and attached
    when it is None and something must be authored): the framing camera
    when the stage has no camera and ``camera`` is not given, the default
    rig when it has no lights and ``default_lights`` is "rig".  Nothing is
    saved here (the light editor saves when the user does)."""
    check_default_lights(default_lights)
    time = stage.GetStartTimeCode() if frame is None else float(frame)
    # The render settings as the sync reads them (its warnings are the sync's to give).
    settings = sync_render_settings(stage, resolution, Diagnostics())
    chosen = camera or settings.camera_path
    own_cameras = shot_cameras(stage)
    use_framing = chosen is None and not own_cameras
    if chosen is None and own_cameras:
        chosen = own_cameras[0]  # the shot's camera before a framing camera kept from before
    framing = stage.GetPrimAtPath(FRAMING_CAMERA)
    need_camera = use_framing and not (framing and framing.IsA(UsdGeom.Camera))

    lights_in_use = [p for p in stage_lights(stage) if not _is_default(Sdf.Path(p))]
    rig_remembered = layer is not None and bool(layer.customLayerData.get(RIG_AUTHORED_KEY))
    need_rig = default_lights == "rig" and not lights_in_use and not rig_remembered \
        and not stage.GetPrimAtPath(RIG_ROOT)

    authored: list[str] = []
    if need_camera or need_rig:
        if layer is None:
            layer = Sdf.Layer.CreateAnonymous(name)
            attach_lighting_layer(stage, layer)
        placement = _framing_for(stage, time, settings)
        with Usd.EditContext(stage, layer):
            UsdGeom.Scope.Define(stage, DEFAULTS_ROOT)
            if need_camera:
                authored.append(author_framing_camera(stage, placement))
            if need_rig:
                authored += author_default_rig(stage, placement)
                data = dict(layer.customLayerData)
                data[RIG_AUTHORED_KEY] = True
                layer.customLayerData = data
    if default_lights == "none" and stage.GetPrimAtPath(RIG_ROOT):
        with Usd.EditContext(stage, stage.GetSessionLayer()):
            stage.GetPrimAtPath(RIG_ROOT).SetActive(False)  # viewport state: never saved
    rig = [p for p in stage_lights(stage) if _is_default(Sdf.Path(p))]
    return ShotDefaults(stage, FRAMING_CAMERA if use_framing else chosen,
                        None if layer is None or layer.anonymous else layer.realPath,
                        authored, framing_camera=use_framing, default_lights=rig, layer=layer)


def _framing_for(stage: Usd.Stage, time: float, settings: RenderSettings) -> FramingCamera:
    width, height = settings.resolution
    up = "Z" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "Y"
    return framing_camera(renderable_bounds(stage, time, settings.included_purposes), up,
                          width / height)


def _open_lighting_layer(path: str) -> Sdf.Layer | None:
    if not os.path.exists(path):
        return None
    layer = Sdf.Layer.FindOrOpen(path)
    if layer is None:
        raise InputError("the lighting layer cannot be read", where=path)
    return layer


def _save(layer: Sdf.Layer, path: str, diagnostics: Diagnostics) -> bool:
    """Write the lighting layer to ``path`` aside-and-rename; False (with a
    warning) where the folder cannot be written."""
    text = layer.ExportToString().encode("utf-8")  # as bake_assets writes the bake layer
    try:
        atomic_write(path, lambda temp: write_bytes(temp, text), what="lighting layer")
    except (OSError, LightspeedError) as exc:
        diagnostics.warn("lighting-layer", path, f"{exc}; the framing camera and default "
                         "lights hold for this command only")
        return False
    if not layer.anonymous:
        layer.Reload(force=True)
    return True


def _traverse(stage: Usd.Stage):
    return stage.Traverse(Usd.TraverseInstanceProxies())


def _is_default(path: Sdf.Path) -> bool:
    return path.HasPrefix(Sdf.Path(DEFAULTS_ROOT))
