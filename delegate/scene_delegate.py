"""The scene delegate interface: how any host feeds the render delegate
(Hydra's HdSceneDelegate, docs/architecture.md 3.7).

Hydra separates the scene (a scene delegate answers queries by prim id) from
the renderer (a render delegate pulls what it needs on sync).  Lightspeed
keeps that split so that usdview, a DCC that is not USD, or a test's
in-memory scene drive the same delegate: `UsdSceneDelegate`
(usd_scene_delegate.py) answers from a `Usd.Stage`; another host implements
these few methods over its own data.

Prims are identified by path-like string ids and typed by Hydra's prim type
tokens (`PRIM_TYPES`).  Geometry, materials and the camera are answered as
the plain records of `lightspeed.bake.scene` - the synced form of Hydra's
mesh topology, material network and camera parameters - since those are
frozen by the bake.  Lights are answered parameter by parameter
(`get_light_param_value`), as in Hydra, because light edits are what the
preview re-shades.  Besides its inputs (``intensity``, ``shaping:cone:angle``
... without the ``inputs:`` prefix) a light answers the pseudo-parameters
named by `LIGHT_LINK`, `SHADOW_LINK`, `SHAPING_API`, `SHADOW_API` and
`DOME_POLE_AXIS`: its resolved link masks (one bool per prim id), whether
the API schemas are applied, and a dome's resolved pole axis.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightspeed.bake.scene import Camera, Light, Material, Mesh, RenderSettings, Scene

from .change_tracking import ChangeTracker

# Hydra's prim type tokens (HdPrimTypeTokens) for what Lightspeed renders.
MESH = "mesh"
CAMERA = "camera"
MATERIAL = "material"
LIGHT_PRIM_TYPES = {"sphereLight": "sphere", "rectLight": "rect", "diskLight": "disk",
                    "distantLight": "distant", "domeLight": "dome",
                    "cylinderLight": "cylinder"}
PRIM_TYPE_OF_LIGHT = {kind: token for token, kind in LIGHT_PRIM_TYPES.items()}
PRIM_TYPES = (MESH, CAMERA, MATERIAL, *LIGHT_PRIM_TYPES)

# Light pseudo-parameters (see the module docstring).
LIGHT_LINK = "lightLink"
SHADOW_LINK = "shadowLink"
SHAPING_API = "ShapingAPI"
SHADOW_API = "ShadowAPI"
DOME_POLE_AXIS = "domePoleAxis"
PSEUDO_PARAMETERS = (LIGHT_LINK, SHADOW_LINK, SHAPING_API, SHADOW_API, DOME_POLE_AXIS)
# Light parameters that are schema attributes, not inputs (no "inputs:").
NON_INPUT_PARAMETERS = ("treatAsPoint", "treatAsLine", "poleAxis")


@dataclass(frozen=True)
class SceneInfo:
    """What holds for the whole shot: the frame and motion times, render
    settings, the camera id, how many prim ids exist (id 0 is the
    background) and the stage metrics."""

    frame: float
    motion_times: tuple[float, ...]
    render_settings: RenderSettings
    camera: str
    prim_id_count: int
    meters_per_unit: float = 0.01
    up_axis: str = "Y"
    time_codes_per_second: float = 24.0


class SceneDelegate(abc.ABC):
    """A host's scene as the render delegate sees it (HdSceneDelegate).

    ``change_tracker`` collects the host's edits as dirty bits; `sync` is
    called by the render pass before it pulls data, so a host that batches
    its own notifications (the USD delegate) applies them there."""

    identifier: str = "scene"
    change_tracker: ChangeTracker

    @abc.abstractmethod
    def prims(self) -> dict[str, str]:
        """Every prim id and its type token (`PRIM_TYPES`)."""

    @abc.abstractmethod
    def get_scene_info(self) -> SceneInfo: ...

    @abc.abstractmethod
    def get_transform(self, prim_id: str) -> np.ndarray:
        """The prim's 4x4 local-to-world matrix (row vectors, like Gf)."""

    @abc.abstractmethod
    def get_visible(self, prim_id: str) -> bool: ...

    @abc.abstractmethod
    def get_mesh(self, prim_id: str) -> Mesh:
        """The synced, triangulated mesh (topology, points, primvars)."""

    @abc.abstractmethod
    def get_material_resource(self, prim_id: str) -> Material:
        """The material's shader network."""

    @abc.abstractmethod
    def get_camera(self, prim_id: str) -> Camera: ...

    @abc.abstractmethod
    def get_light_param_names(self, prim_id: str) -> tuple[str, ...]:
        """The light's input names (not the pseudo-parameters)."""

    @abc.abstractmethod
    def get_light_param_value(self, prim_id: str, name: str) -> Any: ...

    def get_material_id(self, prim_id: str) -> str | None:
        """The material a mesh binds (HdSceneDelegate::GetMaterialId)."""
        return self.get_mesh(prim_id).material_path

    def sync(self) -> None:
        """Turn the host's pending notifications into dirty bits."""

    def has_pending_changes(self) -> bool:
        """Edits made since the last `sync` - notifications not yet turned
        into dirty bits, or dirty bits not yet taken."""
        return self.change_tracker.pending()

    def resync(self) -> None:
        """Re-read everything the bake freezes (called before a re-bake);
        a delegate that answers every query live has nothing to do."""


def light_from_delegate(delegate: SceneDelegate, prim_id: str, light_id: int) -> Light:
    """A light Sprim's sync: its `Light` record, pulled parameter by
    parameter."""
    token = delegate.prims()[prim_id]
    names = delegate.get_light_param_names(prim_id)
    value = delegate.get_light_param_value
    return Light(
        path=prim_id, light_id=light_id, type=LIGHT_PRIM_TYPES[token],
        transform=np.asarray(delegate.get_transform(prim_id), np.float64),
        params={name: value(prim_id, name) for name in names},
        param_paths={name: f"{prim_id}.{name}" if name in NON_INPUT_PARAMETERS
                     else f"{prim_id}.inputs:{name}" for name in names},
        has_shaping=bool(value(prim_id, SHAPING_API)),
        has_shadow_api=bool(value(prim_id, SHADOW_API)),
        light_link=np.asarray(value(prim_id, LIGHT_LINK), bool),
        shadow_link=np.asarray(value(prim_id, SHADOW_LINK), bool),
        dome_pole_axis=str(value(prim_id, DOME_POLE_AXIS) or "Y"))


def scene_from_delegate(delegate: SceneDelegate, light_ids: dict[str, int] | None = None
                        ) -> Scene:
    """The whole shot pulled from a scene delegate: the render delegate's
    first sync, and its sync before a re-bake.  ``light_ids`` keeps the ids
    lights already have (new lights get the next free one)."""
    info = delegate.get_scene_info()
    prims = delegate.prims()
    meshes = tuple(delegate.get_mesh(i) for i, t in prims.items()
                   if t == MESH and delegate.get_visible(i))
    materials = {i: delegate.get_material_resource(i) for i, t in prims.items() if t == MATERIAL}
    ids = dict(light_ids or {})
    lights = []
    for prim_id, token in prims.items():
        if token not in LIGHT_PRIM_TYPES or not delegate.get_visible(prim_id):
            continue
        if prim_id not in ids:
            ids[prim_id] = max(ids.values(), default=0) + 1
        lights.append(light_from_delegate(delegate, prim_id, ids[prim_id]))
    return Scene(stage_path=delegate.identifier, frame=info.frame,
                 motion_times=info.motion_times, meshes=meshes, materials=materials,
                 lights=tuple(lights), camera=delegate.get_camera(info.camera),
                 render_settings=info.render_settings, prim_id_count=info.prim_id_count,
                 meters_per_unit=info.meters_per_unit, up_axis=info.up_axis,
                 time_codes_per_second=info.time_codes_per_second)
