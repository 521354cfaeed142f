"""UsdLux light sync: the six concrete light types, their inputs and links.

A UsdLux light is a prim with LightAPI (intensity, exposure, color...) plus
its shape (radius, width...), optionally ShapingAPI (focus, cone, IES) and
ShadowAPI (shadow colour, distance, falloff).  Hydra's light Sprims see every
input, schema fallbacks included, and the ``lightLink`` / ``shadowLink``
collections that say which geometry each light illuminates and which
geometry shadows it.  This module produces the same as a `Light`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdLux

from lightspeed.bake.scene import Light
from lightspeed.specialize.diagnostics import Diagnostics, InputError

from .input_checks import check_finite_value, non_finite_transform_error
from .material_sync import plain_value
from .mesh_topology import read_only
from .scene_delegate import NON_INPUT_PARAMETERS

# Concrete UsdLux schema -> Light.type (lightspeed.bake.scene.LIGHT_TYPES).
LIGHT_SCHEMAS = {
    "SphereLight": "sphere",
    "RectLight": "rect",
    "DiskLight": "disk",
    "DistantLight": "distant",
    "DomeLight": "dome",
    "DomeLight_1": "dome",
    "CylinderLight": "cylinder",
}

# Sizes and angles where a negative value has no meaning.
_NON_NEGATIVE = ("radius", "width", "height", "length", "angle", "shaping:cone:angle")


def unsupported_light_reason(prim: Usd.Prim) -> str | None:
    """Why a light-like prim cannot be synced, or None when it is not one.

    Covers the other UsdLux types (GeometryLight, PortalLight, PluginLight),
    light filters, and geometry that emits through MeshLightAPI /
    VolumeLightAPI (whose geometry still renders)."""
    if prim.GetTypeName() in LIGHT_SCHEMAS:
        return None
    if prim.IsA(UsdLux.LightFilter):
        return "light filters are not supported; the filter is ignored"
    if prim.HasAPI(UsdLux.MeshLightAPI):
        return (
            "mesh lights (MeshLightAPI) are not supported; the geometry renders, it does not emit"
        )
    if prim.HasAPI(UsdLux.VolumeLightAPI):
        return "volume lights (VolumeLightAPI) are not supported; the volume does not emit"
    if prim.HasAPI(UsdLux.LightAPI):
        return f"{prim.GetTypeName() or 'this'} light type is not supported; it does not emit"
    return None


def sync_light(
    prim: Usd.Prim,
    light_id: int,
    frame: float,
    link_paths: list[str | None],
    up_axis: str,
    diagnostics: Diagnostics,
) -> Light:
    """Sync one supported light at ``frame``.

    ``link_paths[i]`` is the USD path whose collection membership decides
    the links of prim id ``i`` (None for id 0, the background).
    """
    kind = LIGHT_SCHEMAS[prim.GetTypeName()]
    time = Usd.TimeCode(frame)
    params: dict = {}
    param_paths: dict[str, str] = {}
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if name.startswith("inputs:"):
            key = name[len("inputs:") :]
        elif name in NON_INPUT_PARAMETERS:
            key = name
        else:
            continue
        attr_path = str(attr.GetPath())
        if attr.HasAuthoredConnections():
            diagnostics.warn(
                "light",
                attr_path,
                "connected light inputs are not supported; using the authored value",
            )
        value = plain_value(attr.Get(time), attr_path, diagnostics)
        if value is None and attr.GetTypeName() == Sdf.ValueTypeNames.Asset:
            value = ""  # an asset input without a file, as a resolved path
        check_finite_value(value, key, attr_path)
        params[key] = value
        param_paths[key] = attr_path
    validate_light(kind, params, param_paths, diagnostics)

    light_api = UsdLux.LightAPI(prim)
    return Light(
        path=str(prim.GetPath()),
        light_id=light_id,
        type=kind,
        transform=read_only(_world(prim, frame)),
        params=params,
        param_paths=param_paths,
        has_shaping=prim.HasAPI(UsdLux.ShapingAPI),
        has_shadow_api=prim.HasAPI(UsdLux.ShadowAPI),
        light_link=_link_mask(
            light_api.GetLightLinkCollectionAPI().ComputeMembershipQuery(), link_paths
        ),
        shadow_link=_link_mask(
            light_api.GetShadowLinkCollectionAPI().ComputeMembershipQuery(), link_paths
        ),
        dome_pole_axis=_pole_axis(prim, params, up_axis),
    )


def _world(prim: Usd.Prim, frame: float) -> np.ndarray:
    matrix = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(frame))
    world = np.asarray(matrix, dtype=np.float64)
    if not np.all(np.isfinite(world)):
        raise non_finite_transform_error(prim, [frame], "light transform")
    return world


def validate_light(kind: str, params: dict, paths: dict[str, str], diagnostics: Diagnostics) -> None:
    """Reject impossible values; clamp the recoverable ones with a warning."""
    for key in _NON_NEGATIVE:
        value = params.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value < 0:
            raise InputError(f"{key} must not be negative ({value})", where=paths[key])

    def clamp(key: str, fix: Callable[[float], float], why: str) -> None:
        value = params.get(key)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return
        fixed = fix(float(value))
        if fixed != value:
            diagnostics.warn("light", paths[key], f"{key} {value} {why}; using {fixed}")
            params[key] = fixed

    clamp("shaping:cone:softness", lambda v: min(max(v, 0.0), 1.0), "is outside [0, 1]")
    clamp("shaping:focus", lambda v: max(v, 0.0), "is negative")
    if kind == "distant":
        clamp(
            "angle",
            lambda v: v if v < 360.0 else math.nextafter(360.0, 0.0),
            "is not below 360 degrees",
        )


def _link_mask(query: Usd.CollectionMembershipQuery, link_paths: list[str | None]) -> np.ndarray:
    """Membership of every prim id in a light's link collection."""
    mask = np.zeros(len(link_paths), dtype=bool)
    memo: dict[str, bool] = {}
    for prim_id, path in enumerate(link_paths):
        if path is None:
            continue
        if path not in memo:
            memo[path] = bool(query.IsPathIncluded(Sdf.Path(path)))
        mask[prim_id] = memo[path]
    return read_only(mask)


def _pole_axis(prim: Usd.Prim, params: dict, up_axis: str) -> str:
    """Where a dome's texture pole points: +Y for DomeLight; DomeLight_1's
    ``poleAxis`` with "scene" meaning the stage's up axis."""
    if prim.GetTypeName() != "DomeLight_1":
        return "Y"
    pole = str(params.get("poleAxis") or "scene")
    return up_axis if pole == "scene" else pole
