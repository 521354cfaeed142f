"""The lighting layer: where a light editor's edits live (issue 7).

Pipelines keep lighting apart from the shot: the light editor authors every
edit into ``<shot>.lighting.usda`` beside the stage, sublayered in through
the stage's *session* layer so that the shot's own layers are never touched
(only an explicit `save_as` writes a new, flattened file).  Reopening the
shot with `open_with_lighting` brings the saved edits back.

Each `set` (or light creation, duplication, removal) is an undoable step:
the step remembers the lighting layer's opinion before and after, so undo
puts the old opinion back - or clears it, so the shot's own value shows
through again.  A slider drag is one step: edits inside `gesture()` merge.

Mute and solo are viewport state, not lighting: they are authored into the
session layer itself (never saved) as light visibility.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from typing import Any, Iterator

from pxr import Sdf, Usd, UsdGeom

from lightspeed.delegate.light_sync import LIGHT_SCHEMAS
from lightspeed.specialize.diagnostics import LightspeedError

_NO_OPINION = object()


def lighting_layer_path(stage_path: str) -> str:
    stem, _ = os.path.splitext(os.path.abspath(stage_path))
    return f"{stem}.lighting.usda"


def open_with_lighting(stage_path: str) -> tuple[Usd.Stage, Sdf.Layer]:
    """The stage with its lighting layer (created empty when missing)
    sublayered through the session layer; the lighting layer is returned."""
    stage = Usd.Stage.Open(stage_path)
    if stage is None:
        raise LightspeedError(f"{stage_path}: could not open the stage")
    path = lighting_layer_path(stage_path)
    layer = Sdf.Layer.FindOrOpen(path) if os.path.exists(path) else Sdf.Layer.CreateNew(path)
    if layer is None:
        raise LightspeedError(f"{path}: the lighting layer could not be opened or created")
    attach_lighting_layer(stage, layer)
    return stage, layer


def attach_lighting_layer(stage: Usd.Stage, layer: Sdf.Layer) -> None:
    """The lighting layer as the session layer's strongest sublayer: over
    the shot, under viewport state (mute, solo)."""
    session = stage.GetSessionLayer()
    if layer.identifier not in session.subLayerPaths:
        session.subLayerPaths.insert(0, layer.identifier)


@dataclass
class _Change:
    """One opinion in the lighting layer, before and after."""

    path: str  # attribute path, or prim path for "active" / a created prim
    kind: str  # "attribute", "active" or "prim"
    before: Any
    after: Any


@dataclass
class _Step:
    label: str
    changes: list[_Change] = field(default_factory=list)


class LightingLayer:
    """Undoable light edits authored into the lighting layer."""

    def __init__(self, stage: Usd.Stage, layer: Sdf.Layer):
        self.stage, self.layer = stage, layer
        self._undo: list[_Step] = []
        self._redo: list[_Step] = []
        self._gesture: _Step | None = None
        self.defaults = None  # the framing camera and rig `open` supplied (ShotDefaults)

    @classmethod
    def open(cls, stage_path: str, *, camera: str | None = None,
             resolution: tuple[int, int] | None = None,
             default_lights: str = "rig") -> "LightingLayer":
        """The shot's lighting layer, with a framing camera and the default
        rig authored into it where the stage has none (`shot_defaults`);
        they are saved with the layer, when the user saves."""
        from .shot_defaults import apply_shot_defaults

        lighting = cls(*open_with_lighting(stage_path))
        lighting.defaults = apply_shot_defaults(lighting.stage, lighting.layer, camera=camera,
                                                resolution=resolution,
                                                default_lights=default_lights)
        return lighting

    # ------------------------------------------------------------ edits
    @contextlib.contextmanager
    def gesture(self, label: str) -> Iterator[None]:
        """Edits made inside are one undo step (a slider drag)."""
        outer = self._gesture is None
        if outer:
            self._gesture = _Step(label)
        try:
            yield
        finally:
            if outer:
                step, self._gesture = self._gesture, None
                if step.changes:
                    self._push(step)

    def begin_gesture(self, label: str) -> None:
        """Start a step that `end_gesture` closes (a slider pressed)."""
        if self._gesture is None:
            self._gesture = _Step(label)

    def end_gesture(self) -> None:
        step, self._gesture = self._gesture, None
        if step is not None and step.changes:
            self._push(step)

    def set(self, attribute_path: str, value: Any, type_name: Sdf.ValueTypeName | None = None
            ) -> None:
        """Author ``value`` on the attribute (created on the prim when the
        schema defines it but nothing authored it yet)."""
        attr = self.stage.GetAttributeAtPath(attribute_path)
        if not attr:
            prim = self.stage.GetPrimAtPath(Sdf.Path(attribute_path).GetPrimPath())
            if not prim or type_name is None:
                raise LightspeedError(f"{attribute_path}: no such attribute on the stage")
            with Usd.EditContext(self.stage, self.layer):
                attr = prim.CreateAttribute(Sdf.Path(attribute_path).name, type_name)
        change = _Change(attribute_path, "attribute", self._opinion(attribute_path), value)
        self._apply(change, value)
        self._record(f"set {attribute_path}", change)

    def add_light(self, path: str, schema: str = "SphereLight", **inputs: Any) -> Usd.Prim:
        """Define a new light in the lighting layer."""
        if schema not in LIGHT_SCHEMAS:
            raise LightspeedError(f"{schema}: not a light type ({', '.join(LIGHT_SCHEMAS)})")
        if self.stage.GetPrimAtPath(path):
            raise LightspeedError(f"{path}: a prim already exists there")
        with Usd.EditContext(self.stage, self.layer):
            prim = self.stage.DefinePrim(path, schema)
            for name, value in inputs.items():
                prim.GetAttribute(f"inputs:{name}").Set(value)
        self._record(f"add {path}", _Change(path, "prim", None,
                                            _PrimSnapshot.take(self.layer, path)))
        return prim

    def duplicate_light(self, source: str, path: str) -> Usd.Prim:
        """A new light with every authored value and transform of ``source``."""
        src = self.stage.GetPrimAtPath(source)
        if not src or src.GetTypeName() not in LIGHT_SCHEMAS:
            raise LightspeedError(f"{source}: not a light on the stage")
        if self.stage.GetPrimAtPath(path):
            raise LightspeedError(f"{path}: a prim already exists there")
        with Usd.EditContext(self.stage, self.layer):
            prim = self.stage.DefinePrim(path, src.GetTypeName())
            for schema in src.GetAppliedSchemas():
                prim.AddAppliedSchema(schema)
            for attr in src.GetAuthoredAttributes():
                if attr.HasAuthoredValue() or attr.GetName() == "xformOpOrder":
                    prim.CreateAttribute(attr.GetName(), attr.GetTypeName()).Set(attr.Get())
        self._record(f"duplicate {source}", _Change(path, "prim", None,
                                                    _PrimSnapshot.take(self.layer, path)))
        return prim

    def remove_light(self, path: str) -> None:
        """Deactivate the light (the shot's prim cannot be deleted from a
        stronger layer; a light this layer created is removed whole)."""
        prim = self.stage.GetPrimAtPath(path)
        if not prim:
            raise LightspeedError(f"{path}: no such prim")
        spec = self.layer.GetPrimAtPath(path)
        if spec is not None and spec.specifier == Sdf.SpecifierDef:
            change = _Change(path, "prim", _PrimSnapshot.take(self.layer, path), None)
            self._apply(change, None)
            self._record(f"remove {path}", change)
            return
        change = _Change(path, "active", self._active_opinion(path), False)
        self._apply(change, False)
        self._record(f"remove {path}", change)

    # -------------------------------------------------------- undo/redo
    def undo(self) -> str | None:
        if not self._undo:
            return None
        step = self._undo.pop()
        for change in reversed(step.changes):
            self._apply(change, change.before)
        self._redo.append(step)
        return step.label

    def redo(self) -> str | None:
        if not self._redo:
            return None
        step = self._redo.pop()
        for change in step.changes:
            self._apply(change, change.after)
        self._undo.append(step)
        return step.label

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    # ------------------------------------------------------------ files
    def save(self) -> str:
        """Write the lighting layer (the shot's layers are never written)."""
        if not self.layer.Save():
            raise LightspeedError(f"{self.layer.realPath}: could not save the lighting layer")
        return self.layer.realPath

    @property
    def dirty(self) -> bool:
        return self.layer.dirty

    def save_as(self, path: str) -> str:
        """The shot with its lighting, flattened into one new file (mute and
        solo, viewport state in the session layer, are left out)."""
        from pxr import UsdUtils

        stack = Sdf.Layer.CreateAnonymous(".usda")
        stack.subLayerPaths = [self.layer.identifier, self.stage.GetRootLayer().identifier]
        flat = UsdUtils.FlattenLayerStack(Usd.Stage.Open(stack))
        if not flat.Export(path):
            raise LightspeedError(f"{path}: could not write the flattened shot")
        return path

    # ------------------------------------------------------ mute / solo
    def set_muted(self, paths: set[str]) -> None:
        """Viewport-only: exactly these lights invisible (session layer)."""
        session = self.stage.GetSessionLayer()
        with Usd.EditContext(self.stage, session):
            for prim in self.stage.Traverse():
                if prim.GetTypeName() not in LIGHT_SCHEMAS:
                    continue
                imageable = UsdGeom.Imageable(prim)
                if str(prim.GetPath()) in paths:
                    imageable.MakeInvisible()
                elif session.GetAttributeAtPath(prim.GetPath().AppendProperty("visibility")):
                    imageable.GetVisibilityAttr().Clear()

    # ---------------------------------------------------------- helpers
    def _record(self, label: str, change: _Change) -> None:
        if self._gesture is not None:
            merged = next((c for c in self._gesture.changes
                           if (c.path, c.kind) == (change.path, change.kind)), None)
            if merged is not None:
                merged.after = change.after  # a drag: first before, last after
            else:
                self._gesture.changes.append(change)
            return
        self._push(_Step(label, [change]))

    def _push(self, step: _Step) -> None:
        self._undo.append(step)
        self._redo.clear()

    def _opinion(self, attribute_path: str) -> Any:
        spec = self.layer.GetAttributeAtPath(attribute_path)
        if spec is None or not spec.HasDefaultValue():
            return _NO_OPINION
        return spec.default

    def _active_opinion(self, prim_path: str) -> Any:
        spec = self.layer.GetPrimAtPath(prim_path)
        return spec.active if spec is not None and spec.HasActive() else _NO_OPINION

    def _apply(self, change: _Change, value: Any) -> None:
        with Usd.EditContext(self.stage, self.layer):
            if change.kind == "attribute":
                attr = self.stage.GetAttributeAtPath(change.path)
                if value is _NO_OPINION:
                    attr.Clear()
                else:
                    attr.Set(value)
            elif change.kind == "active":
                prim = self.stage.GetPrimAtPath(change.path)
                if value is _NO_OPINION:
                    prim.ClearActive()
                else:
                    prim.SetActive(bool(value))
            elif value is None:  # the prim goes
                self.stage.RemovePrim(change.path)
            else:  # the prim (re)appears as it was authored
                value.restore(self.layer)


@dataclass
class _PrimSnapshot:
    """A prim spec of the lighting layer, kept to undo its removal."""

    path: str
    layer: Sdf.Layer

    @classmethod
    def take(cls, layer: Sdf.Layer, path: str) -> "_PrimSnapshot":
        keep = Sdf.Layer.CreateAnonymous()
        Sdf.CreatePrimInLayer(keep, path)
        Sdf.CopySpec(layer, path, keep, path)
        return cls(path, keep)

    def restore(self, layer: Sdf.Layer) -> None:
        Sdf.CreatePrimInLayer(layer, self.path)
        Sdf.CopySpec(self.layer, self.path, layer, self.path)


