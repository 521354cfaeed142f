"""Render settings and the render camera.

UsdRenderSettings says what to render (camera, resolution, pixel aspect,
how to conform a camera whose aperture has another shape, which purposes and
material purposes apply, whether to blur).  UsdGeomCamera is a physical
camera: apertures and offsets in tenths of a scene unit, a focal length, a
focus distance and f-stop for depth of field, and a shutter interval.  The
camera's aperture is conformed to the image's aspect here, once, as Hydra's
CameraUtil does, so the renderer never sees a mismatched frustum.
"""

from __future__ import annotations

import math

import numpy as np
from pxr import Usd, UsdGeom, UsdRender

from lightspeed.bake.scene import Camera, RenderSettings
from lightspeed.specialize.diagnostics import Diagnostics, InputError

from .input_checks import non_finite_transform_error
from .mesh_topology import read_only

DEFAULT_RESOLUTION = (640, 360)

CONFORM_POLICIES = (
    "expandAperture",
    "cropAperture",
    "adjustApertureWidth",
    "adjustApertureHeight",
    "adjustPixelAspectRatio",
)


def find_render_settings(stage: Usd.Stage) -> UsdRender.Settings | None:
    """The stage's render settings: the one named by the stage metadata
    ``renderSettingsPrimPath``, else the first Settings prim, else None."""
    settings = UsdRender.Settings.GetStageRenderSettings(stage)
    if settings and settings.GetPrim().IsValid():
        return settings
    for prim in stage.Traverse():
        if prim.IsA(UsdRender.Settings):
            return UsdRender.Settings(prim)
    return None


def sync_render_settings(
    stage: Usd.Stage, resolution: tuple[int, int] | None, diagnostics: Diagnostics
) -> RenderSettings:
    """Read `RenderSettings` from the stage (defaults without a Settings prim);
    ``resolution`` overrides the authored one."""
    settings = find_render_settings(stage)
    if settings is None:
        return RenderSettings(
            path=None,
            resolution=_checked_resolution(resolution or DEFAULT_RESOLUTION, "resolution"),
        )
    prim = settings.GetPrim()
    where = str(prim.GetPath())
    authored = _authored_resolution(settings.GetResolutionAttr().Get(), f"{where}.resolution")
    final = _checked_resolution(resolution or authored, f"{where}.resolution")
    policy = str(settings.GetAspectRatioConformPolicyAttr().Get() or "expandAperture")
    if policy not in CONFORM_POLICIES:
        diagnostics.warn(
            "settings",
            f"{where}.aspectRatioConformPolicy",
            f"unknown policy {policy!r}; using expandAperture",
        )
        policy = "expandAperture"
    pixel_aspect = float(settings.GetPixelAspectRatioAttr().Get())
    if not (math.isfinite(pixel_aspect) and pixel_aspect > 0):
        raise InputError(
            f"pixelAspectRatio must be positive ({pixel_aspect})", where=f"{where}.pixelAspectRatio"
        )

    def authored_tokens(attr) -> tuple[str, ...] | None:
        if not attr.HasAuthoredValue():
            return None
        return tuple(str(t) for t in attr.Get())

    purposes = authored_tokens(settings.GetIncludedPurposesAttr())
    material_purposes = authored_tokens(settings.GetMaterialBindingPurposesAttr())
    # "allPurpose" in the settings is UsdShade's "" binding purpose.
    if material_purposes is not None:
        material_purposes = tuple("" if p == "allPurpose" else p for p in material_purposes)
    cameras = settings.GetCameraRel().GetForwardedTargets()
    return RenderSettings(
        path=where,
        resolution=final,
        pixel_aspect_ratio=pixel_aspect,
        aspect_ratio_conform_policy=policy,
        instantaneous_shutter=bool(settings.GetInstantaneousShutterAttr().Get()),
        disable_motion_blur=bool(_get_or(settings, "GetDisableMotionBlurAttr", False)),
        disable_depth_of_field=bool(_get_or(settings, "GetDisableDepthOfFieldAttr", False)),
        included_purposes=purposes if purposes is not None else ("default", "render"),
        material_binding_purposes=material_purposes
        if material_purposes is not None
        else ("full", ""),
        camera_path=str(cameras[0]) if cameras else None,
        rendering_color_space=str(_get_or(settings, "GetRenderingColorSpaceAttr", "") or ""),
    )


def _get_or(settings: UsdRender.Settings, getter: str, default):
    """Attributes newer than some usd-core releases: read when present."""
    method = getattr(settings, getter, None)
    if method is None:
        return default
    value = method().Get()
    return default if value is None else value


def _authored_resolution(value, where: str) -> tuple[int, int]:
    """The settings' ``resolution``: two finite whole numbers (a layer can
    author the wrong type - ``float2 (nan, 8)`` - which the schema reads
    back as it is)."""
    try:
        numbers = [float(v) for v in value]
    except TypeError:
        raise InputError(f"resolution must be two integers (got {value!r})", where=where) from None
    if len(numbers) != 2 or not all(math.isfinite(v) and v == int(v) for v in numbers):
        raise InputError(f"resolution must be two finite integers (got {value})", where=where)
    return int(numbers[0]), int(numbers[1])


def _checked_resolution(resolution, where: str) -> tuple[int, int]:
    width, height = (int(v) for v in resolution)
    if width <= 0 or height <= 0:
        raise InputError(f"resolution must be positive ({width}x{height})", where=where)
    return width, height


def select_camera(
    stage: Usd.Stage, camera_path: str | None, settings: RenderSettings, stage_name: str
) -> Usd.Prim:
    """The render camera: ``camera_path``, else the settings' camera, else
    the first camera in traversal order.  Raises `InputError` when there is
    none, or when the chosen path is not a UsdGeomCamera."""
    path = camera_path or settings.camera_path
    if path:
        prim = stage.GetPrimAtPath(path)
        if not prim or not prim.IsValid():
            raise InputError(f"no camera prim at {path}", where=path)
        if not prim.IsA(UsdGeom.Camera):
            raise InputError(
                f"{path} is a {prim.GetTypeName() or 'typeless prim'}, not a Camera", where=path
            )
        return prim
    for prim in stage.Traverse(Usd.TraverseInstanceProxies()):
        if prim.IsA(UsdGeom.Camera):
            return prim
    raise InputError("stage has no camera; pass --camera PATH", where=stage_name)


def conform_aperture(
    horizontal: float, vertical: float, image_aspect: float, policy: str
) -> tuple[float, float]:
    """Conform an aperture to ``image_aspect`` (width / height) as Hydra's
    CameraUtilConformWindow does; offsets are unaffected (the window keeps
    its centre)."""
    aperture_aspect = horizontal / vertical
    if policy == "adjustApertureWidth":
        return vertical * image_aspect, vertical
    if policy == "adjustApertureHeight":
        return horizontal, horizontal / image_aspect
    wider = aperture_aspect > image_aspect
    if policy == "cropAperture":
        wider = not wider
    # expandAperture grows the short side; cropAperture shrinks the long side.
    if wider:
        return horizontal, horizontal / image_aspect
    return vertical * image_aspect, vertical


def sync_camera(
    prim: Usd.Prim,
    frame: float,
    motion_times: tuple[float, ...],
    settings: RenderSettings,
    diagnostics: Diagnostics,
) -> Camera:
    """Read the camera at ``frame`` (transforms at every motion time),
    conformed to the settings' image aspect."""
    camera = UsdGeom.Camera(prim)
    time = Usd.TimeCode(frame)
    path = str(prim.GetPath())

    def value(attr, name: str) -> float:
        result = float(attr.Get(time))
        if not math.isfinite(result):
            raise InputError(f"{name} is not finite ({result})", where=f"{path}.{name}")
        return result

    def positive(attr, name: str) -> float:
        result = value(attr, name)
        if result <= 0:
            raise InputError(f"{name} must be positive ({result})", where=f"{path}.{name}")
        return result

    projection = str(camera.GetProjectionAttr().Get(time))
    if projection not in ("perspective", "orthographic"):
        diagnostics.warn(
            "camera", f"{path}.projection", f"unknown projection {projection!r}; using perspective"
        )
        projection = "perspective"
    focal_length = positive(camera.GetFocalLengthAttr(), "focalLength")
    horizontal = positive(camera.GetHorizontalApertureAttr(), "horizontalAperture")
    vertical = positive(camera.GetVerticalApertureAttr(), "verticalAperture")

    policy = settings.aspect_ratio_conform_policy
    if policy == "adjustPixelAspectRatio":
        diagnostics.warn(
            "approximation",
            settings.path or path,
            "aspectRatioConformPolicy adjustPixelAspectRatio is not supported; "
            "using expandAperture",
        )
        policy = "expandAperture"
    width, height = settings.resolution
    image_aspect = width * settings.pixel_aspect_ratio / height
    horizontal, vertical = conform_aperture(horizontal, vertical, image_aspect, policy)

    near, far = (float(v) for v in camera.GetClippingRangeAttr().Get(time))
    if not (math.isfinite(near) and math.isfinite(far)) or near < 0 or far <= near:
        raise InputError(
            f"clippingRange must be finite with 0 <= near < far (got ({near}, {far}))",
            where=f"{path}.clippingRange",
        )
    f_stop = value(camera.GetFStopAttr(), "fStop")
    if f_stop < 0:
        raise InputError(f"fStop must not be negative ({f_stop})", where=f"{path}.fStop")
    focus_distance = value(camera.GetFocusDistanceAttr(), "focusDistance")
    if focus_distance < 0:
        raise InputError(
            f"focusDistance must not be negative ({focus_distance})", where=f"{path}.focusDistance"
        )
    if settings.disable_depth_of_field:
        f_stop = 0.0
    shutter_open = value(camera.GetShutterOpenAttr(), "shutter:open")
    shutter_close = value(camera.GetShutterCloseAttr(), "shutter:close")
    if settings.instantaneous_shutter or settings.disable_motion_blur:
        # The effective shutter the image is rendered with.
        shutter_open = shutter_close = 0.0

    transforms = np.stack(
        [
            np.asarray(camera.ComputeLocalToWorldTransform(Usd.TimeCode(t)), dtype=np.float64)
            for t in motion_times
        ]
    )
    if not np.all(np.isfinite(transforms)):
        raise non_finite_transform_error(prim, motion_times, "camera transform")
    exposure_scale = _exposure_scale(camera, time, path, value)
    if all(np.array_equal(transforms[0], m) for m in transforms[1:]):
        transforms = transforms[:1]
    return Camera(
        path=path,
        projection=projection,
        transforms=read_only(transforms),
        focal_length=focal_length,
        horizontal_aperture=horizontal,
        vertical_aperture=vertical,
        horizontal_aperture_offset=value(
            camera.GetHorizontalApertureOffsetAttr(), "horizontalApertureOffset"
        ),
        vertical_aperture_offset=value(
            camera.GetVerticalApertureOffsetAttr(), "verticalApertureOffset"
        ),
        clipping=(near, far),
        f_stop=f_stop,
        focus_distance=focus_distance,
        shutter_open=shutter_open,
        shutter_close=shutter_close,
        exposure_scale=exposure_scale,
    )


FLOAT32_MAX = float(np.finfo(np.float32).max)


def _exposure_scale(camera: UsdGeom.Camera, time: Usd.TimeCode, path: str, value) -> float:
    """``ComputeLinearExposureScale`` once every input of it is finite, and
    the scale itself a finite float32 (the preview multiplies in float32:
    ``exposure = 200`` would make every lit pixel Inf)."""
    for attr, name in (
        (camera.GetExposureAttr(), "exposure"),
        (camera.GetExposureIsoAttr(), "exposure:iso"),
        (camera.GetExposureTimeAttr(), "exposure:time"),
        (camera.GetExposureFStopAttr(), "exposure:fStop"),
        (camera.GetExposureResponsivityAttr(), "exposure:responsivity"),
    ):
        value(attr, name)
    scale = float(camera.ComputeLinearExposureScale(time))
    if not (math.isfinite(scale) and abs(scale) <= FLOAT32_MAX):
        raise InputError(
            f"the linear exposure scale ({scale}) is not a finite float32: lower exposure",
            where=f"{path}.exposure",
        )
    return scale


def shutter_interval(prim: Usd.Prim, frame: float) -> tuple[float, float]:
    """The camera's authored ``shutter:open`` / ``shutter:close`` (offsets
    from the frame, in time codes)."""
    camera = UsdGeom.Camera(prim)
    time = Usd.TimeCode(frame)
    return float(camera.GetShutterOpenAttr().Get(time)), float(
        camera.GetShutterCloseAttr().Get(time)
    )
