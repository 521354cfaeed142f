"""The USD scene delegate: a `Usd.Stage` behind the `SceneDelegate`
interface, its edits turned into dirty bits (UsdImagingDelegate, docs/architecture.md 3.7).

Follow a light edit in from the host:

1. the host calls ``attr.Set(5.0)`` on ``/World/Lights/Key.inputs:intensity``;
2. USD sends `Usd.Notice.ObjectsChanged`; `_on_objects_changed` copies the
   changed paths out (the notice is only valid inside the callback) - no
   other work happens in the host's call;
3. before its next execution the render pass calls `sync`, which classifies
   each path as UsdImaging's light adapter does: ``inputs:shadow:*`` ->
   DirtyShadowParams, other inputs -> DirtyParams, ``xformOp*`` on the light
   or an ancestor -> DirtyTransform, ``collection:lightLink`` /
   ``collection:shadowLink`` -> DirtyCollection, a new light prim ->
   insert, a deactivated or deleted one -> remove;
4. the render delegate (render_delegate.py) pulls the light's new state
   through `get_light_param_value`, which re-reads the prim once per batch.

Everything else a path can touch - a mesh's points or transform, the
camera, a material's shader inputs, the render settings, a prim added or
removed - is marked with the matching geometry/camera/material bits; the
render delegate decides from the bake's input hashes whether it is stale.
A shader input is answered from the live stage (`get_material_resource`), so
an editable material parameter edit never needs a re-sync of the stage.
"""
from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdShade

from lightspeed.bake.scene import Camera, Light, Material, Mesh, Scene
from lightspeed.specialize.diagnostics import Diagnostics, InputError

from .change_tracking import ChangeTracker, DirtyBits
from .input_checks import check_finite_value
from .light_sync import LIGHT_SCHEMAS, sync_light, validate_light
from .material_sync import plain_value
from .scene_delegate import CAMERA, DOME_POLE_AXIS, LIGHT_LINK, MATERIAL, MESH, \
    NON_INPUT_PARAMETERS, PRIM_TYPE_OF_LIGHT, SHADOW_API, SHADOW_LINK, SHAPING_API, \
    SceneDelegate, SceneInfo
from .scene_sync import sync_stage

_MESH_PROPERTY_BITS = (("points", DirtyBits.DirtyPoints), ("normals", DirtyBits.DirtyPrimvar),
                       ("primvars:", DirtyBits.DirtyPrimvar),
                       ("material:binding", DirtyBits.DirtyMaterialId),
                       ("visibility", DirtyBits.DirtyVisibility),
                       ("xformOp", DirtyBits.DirtyTransform))


def _light_property_bits(name: str) -> DirtyBits:
    """A light property's dirty bit, as UsdImaging's light adapter decides."""
    if name.startswith("inputs:shadow:"):
        return DirtyBits.DirtyShadowParams
    if name.startswith("inputs:") or name in NON_INPUT_PARAMETERS:
        return DirtyBits.DirtyParams
    if name.startswith("xformOp"):
        return DirtyBits.DirtyTransform
    if name.startswith(("collection:lightLink", "collection:shadowLink")):
        return DirtyBits.DirtyCollection
    if name == "visibility":
        return DirtyBits.DirtyVisibility
    return DirtyBits.Clean  # extent, documentation...: nothing the light emits


class UsdSceneDelegate(SceneDelegate):
    """A stage at one frame and camera, synced once (`sync_stage`) and kept
    current for what the preview edits: lights, re-read when dirty, and
    shader inputs, read live.  Geometry, camera and render settings are the
    snapshot's until `resync` (the render delegate calls it before a
    re-bake)."""

    def __init__(self, stage: Usd.Stage | str | os.PathLike[str], *,
                 camera_path: str | None = None, frame: float | None = None,
                 resolution: tuple[int, int] | None = None, motion_samples: int = 1,
                 diagnostics: Diagnostics | None = None):
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.stage = stage if isinstance(stage, Usd.Stage) else Usd.Stage.Open(os.fspath(stage))
        if self.stage is None:
            raise InputError(f"{stage}: could not open the stage", where=str(stage))
        self.identifier = self.stage.GetRootLayer().realPath or self.stage.GetRootLayer().identifier
        self._options = {"camera_path": camera_path, "frame": frame, "resolution": resolution,
                         "motion_samples": motion_samples}
        self.change_tracker = ChangeTracker()
        self._pending: list[tuple[str, bool]] = []
        self.resync()
        self._listener = Tf.Notice.Register(Usd.Notice.ObjectsChanged, self._on_objects_changed,
                                            self.stage)

    # ------------------------------------------------------------ snapshot
    def resync(self) -> Scene:
        """Sync the whole stage again (geometry, camera, materials, lights)."""
        self.scene = sync_stage(self.stage, diagnostics=self.diagnostics, **self._options)
        self._meshes = {m.path: m for m in self.scene.meshes}
        self._lights: dict[str, Light] = {li.path: li for li in self.scene.lights}
        # Lights to re-read: None re-syncs the whole prim, a set of property
        # names re-reads just those inputs (a slider drags one).
        self._stale_lights: dict[str, set[str] | None] = {}
        self._changed_inputs: set[str] = set()  # shader inputs edited since the sync
        self._materials = dict(self.scene.materials)
        self._input_owner = {inp.param_path: (m.path, node.path, name)
                             for m in self._materials.values() for node in m.nodes.values()
                             for name, inp in node.inputs.items() if inp.param_path}
        return self.scene

    def close(self) -> None:
        """Stop listening to the stage."""
        if self._listener is not None:
            self._listener.Revoke()
            self._listener = None

    # --------------------------------------------------------- the notice
    def _on_objects_changed(self, notice: Usd.Notice.ObjectsChanged, sender: Usd.Stage) -> None:
        # The notice lives only inside this call: copy the paths out.
        self._pending.extend((str(p), True) for p in notice.GetResyncedPaths())
        self._pending.extend((str(p), False) for p in notice.GetChangedInfoOnlyPaths())

    def has_pending_changes(self) -> bool:
        return bool(self._pending) or self.change_tracker.pending()

    def sync(self) -> None:
        pending, self._pending = self._pending, []
        for path, resynced in pending:
            self._classify(Sdf.Path(path), resynced)

    def _classify(self, path: Sdf.Path, resynced: bool) -> None:
        tracker = self.change_tracker
        if path.IsPropertyPath():
            prim_path, name = str(path.GetPrimPath()), path.name
            if prim_path in self._lights:
                bits = _light_property_bits(name)
                if bits:
                    if bits & (DirtyBits.DirtyParams | DirtyBits.DirtyShadowParams) and \
                            not resynced and name != "poleAxis":
                        self._stale_input(prim_path, name)
                    else:
                        self._stale_lights[prim_path] = None
                    tracker.mark_dirty(prim_path, bits)
                return
            if name.startswith("xformOp"):
                self._transform_changed(path.GetPrimPath())
            elif prim_path in self._meshes:
                bits = next((b for prefix, b in _MESH_PROPERTY_BITS if name.startswith(prefix)),
                            DirtyBits.DirtyTopology)
                tracker.mark_dirty(prim_path, bits)
            elif str(path) in self._input_owner:
                material, _, _ = self._input_owner[str(path)]
                self._changed_inputs.add(str(path))
                tracker.mark_dirty(material, DirtyBits.DirtyMaterialResource)
            elif prim_path == self.scene.camera.path:
                tracker.mark_dirty(prim_path, DirtyBits.DirtyCameraParams)
            else:
                self._other_change(path.GetPrimPath(), name)
            return
        self._prim_resynced(path)

    def _transform_changed(self, prim_path: Sdf.Path) -> None:
        """An xform changed: every light, mesh and camera at or below it."""
        root = str(prim_path)
        below = (lambda p: p == root or p.startswith(root.rstrip("/") + "/"))
        for light in self._lights:
            if below(light):
                self._stale_lights[light] = None
                self.change_tracker.mark_dirty(light, DirtyBits.DirtyTransform)
        for mesh in self._meshes:
            if below(mesh) or below(mesh.split(".")[0]):
                self.change_tracker.mark_dirty(mesh, DirtyBits.DirtyTransform)
        if below(self.scene.camera.path):
            self.change_tracker.mark_dirty(self.scene.camera.path, DirtyBits.DirtyCameraParams)

    def _other_change(self, prim_path: Sdf.Path, name: str) -> None:
        """A property of a prim the snapshot holds no record for: a shader
        input never authored before, a render-settings attribute, a
        material's connection..."""
        prim = self.stage.GetPrimAtPath(prim_path)
        if prim and prim.IsA(UsdShade.Shader):
            material = next((m for m in self._materials
                             if str(prim_path).startswith(m.rstrip("/") + "/")), None)
            if material is not None:
                self.change_tracker.mark_dirty(material, DirtyBits.DirtyMaterialResource)
                return
        self.change_tracker.mark_dirty(str(prim_path), DirtyBits.DirtyRenderSettings
                                       if prim and prim.GetTypeName().startswith("Render")
                                       else DirtyBits.DirtyTopology)

    def _prim_resynced(self, path: Sdf.Path) -> None:
        """A prim (and its subtree) was added, removed, (de)activated or
        recomposed: lights are inserted or removed; anything else changes
        what the bake froze."""
        root = str(path)
        below = (lambda p: p == root or p.startswith(root.rstrip("/") + "/"))
        for light in [p for p in self._lights if below(p)]:
            if not self._is_live_light(light):
                del self._lights[light]
                self._stale_lights.pop(light, None)
                self.change_tracker.remove(light)
            else:
                self._stale_lights[light] = None
                self.change_tracker.mark_dirty(light, DirtyBits.DirtyParams
                                               | DirtyBits.DirtyTransform)
        geometry = False
        for prim in Usd.PrimRange(self.stage.GetPrimAtPath(path)) if \
                self.stage.GetPrimAtPath(path) else ():
            prim_path = str(prim.GetPath())
            if prim.GetTypeName() in LIGHT_SCHEMAS:
                if prim_path not in self._lights and self._is_live_light(prim_path):
                    self._lights[prim_path] = self._read_light(prim, self._next_light_id())
                    self.change_tracker.insert(
                        prim_path, PRIM_TYPE_OF_LIGHT[LIGHT_SCHEMAS[prim.GetTypeName()]])
            elif prim.IsA(UsdGeom.Gprim) or prim.IsA(UsdShade.Material) or \
                    prim.IsA(UsdGeom.Camera):
                geometry = True
        if geometry or any(below(m) for m in self._meshes) or below(self.scene.camera.path):
            self.change_tracker.mark_dirty(root, DirtyBits.DirtyTopology)

    def _is_live_light(self, path: str) -> bool:
        prim = self.stage.GetPrimAtPath(path)
        return bool(prim) and prim.IsActive() and prim.IsDefined() and \
            prim.GetTypeName() in LIGHT_SCHEMAS

    def _next_light_id(self) -> int:
        return max((li.light_id for li in self._lights.values()), default=0) + 1

    def _read_light(self, prim: Usd.Prim, light_id: int) -> Light:
        return sync_light(prim, light_id, self.scene.frame, list(self.scene.link_paths),
                          self.scene.up_axis, self.diagnostics)

    def _light(self, prim_id: str) -> Light:
        if prim_id in self._stale_lights:
            names = self._stale_lights.pop(prim_id)
            old = self._lights[prim_id]
            prim = self.stage.GetPrimAtPath(prim_id)
            self._lights[prim_id] = self._read_light(prim, old.light_id) if names is None \
                else self._read_inputs(prim, old, names)
        return self._lights[prim_id]

    def _stale_input(self, light: str, name: str) -> None:
        names = self._stale_lights.get(light, set())
        if names is not None:
            names.add(name)
            self._stale_lights[light] = names

    def _read_inputs(self, prim: Usd.Prim, light: Light, names: set[str]) -> Light:
        """``light`` with only the edited inputs read again, checked as
        `sync_light` checks them."""
        params, paths = dict(light.params), dict(light.param_paths)
        time = Usd.TimeCode(self.scene.frame)
        for name in names:
            attr = prim.GetAttribute(name)
            key = name[len("inputs:"):] if name.startswith("inputs:") else name
            if not attr:
                params.pop(key, None)
                paths.pop(key, None)
                continue
            value = plain_value(attr.Get(time), str(attr.GetPath()), self.diagnostics)
            if value is None and attr.GetTypeName() == Sdf.ValueTypeNames.Asset:
                value = ""  # as sync_light: an asset input without a file
            check_finite_value(value, key, str(attr.GetPath()))
            params[key], paths[key] = value, str(attr.GetPath())
        validate_light(light.type, params, paths, self.diagnostics)
        return replace(light, params=params, param_paths=paths)

    # ------------------------------------------------------------ queries
    def prims(self) -> dict[str, str]:
        prims = {path: MESH for path in self._meshes}
        prims.update({path: MATERIAL for path in self._materials})
        prims[self.scene.camera.path] = CAMERA
        prims.update({path: PRIM_TYPE_OF_LIGHT[li.type] for path, li in self._lights.items()})
        return prims

    def get_scene_info(self) -> SceneInfo:
        s = self.scene
        return SceneInfo(s.frame, s.motion_times, s.render_settings, s.camera.path,
                         s.prim_id_count, s.meters_per_unit, s.up_axis, s.time_codes_per_second)

    def get_transform(self, prim_id: str) -> np.ndarray:
        if prim_id in self._lights:
            return self._light(prim_id).transform
        cache = UsdGeom.XformCache(Usd.TimeCode(self.scene.frame))
        return np.array(cache.GetLocalToWorldTransform(self.stage.GetPrimAtPath(prim_id)))

    def get_visible(self, prim_id: str) -> bool:
        if prim_id in self._lights:
            prim = self.stage.GetPrimAtPath(prim_id)
            return UsdGeom.Imageable(prim).ComputeVisibility(Usd.TimeCode(self.scene.frame)) \
                != UsdGeom.Tokens.invisible
        return prim_id in self._meshes or prim_id in self._materials or \
            prim_id == self.scene.camera.path

    def get_mesh(self, prim_id: str) -> Mesh:
        return self._meshes[prim_id]

    def get_material_resource(self, prim_id: str) -> Material:
        """The material, with the shader inputs edited since the sync read
        from the stage now: editable parameter edits arrive without a re-sync."""
        material = self._materials[prim_id]
        time = Usd.TimeCode(self.scene.frame)
        nodes = {}
        for node_path, node in material.nodes.items():
            inputs = {}
            for name, shader_input in node.inputs.items():
                if shader_input.param_path in self._changed_inputs and \
                        shader_input.connection is None:
                    attr = self.stage.GetAttributeAtPath(shader_input.param_path)
                    if attr:
                        value = plain_value(attr.Get(time), shader_input.param_path,
                                            self.diagnostics)
                        shader_input = replace(shader_input, value=value,
                                               authored=attr.HasAuthoredValue())
                inputs[name] = shader_input
            nodes[node_path] = replace(node, inputs=inputs)
        return replace(material, nodes=nodes)

    def get_camera(self, prim_id: str) -> Camera:
        return self.scene.camera

    def get_light_param_names(self, prim_id: str) -> tuple[str, ...]:
        return tuple(self._light(prim_id).params)

    def get_light_param_value(self, prim_id: str, name: str) -> Any:
        light = self._light(prim_id)
        special = {LIGHT_LINK: light.light_link, SHADOW_LINK: light.shadow_link,
                   SHAPING_API: light.has_shaping, SHADOW_API: light.has_shadow_api,
                   DOME_POLE_AXIS: light.dome_pole_axis}
        if name in special:
            return special[name]
        return light.params.get(name)

    def light_record(self, prim_id: str) -> Light:
        """The light as synced (what `light_from_delegate` reassembles)."""
        return self._light(prim_id)

