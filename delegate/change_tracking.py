"""Dirty bits and the change tracker (Hydra's HdChangeTracker, docs/architecture.md 3.7).

A Hydra scene delegate never pushes data into the renderer: it marks prims
dirty with bits that say *what* changed, and the render delegate pulls the
changed data on its next sync.  The bits are Hydra's (HdChangeTracker and
HdLight's DirtyBits); what each means for Lightspeed is the paper's split
(chapter 1): light bits are re-shaded by the preview graph, every other bit
changes something the bake froze and makes it stale.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field


class DirtyBits(enum.IntFlag):
    """What changed on one prim (HdChangeTracker::RprimDirtyBits and
    HdLight::DirtyBits, by their Hydra names)."""

    Clean = 0
    DirtyTransform = 1 << 0
    DirtyVisibility = 1 << 1
    DirtyParams = 1 << 2           # a light input (intensity, color, cone...)
    DirtyShadowParams = 1 << 3     # a light's shadow:* inputs
    DirtyCollection = 1 << 4       # a light's lightLink / shadowLink
    DirtyPoints = 1 << 5
    DirtyTopology = 1 << 6
    DirtyPrimvar = 1 << 7
    DirtyMaterialId = 1 << 8       # a mesh's material binding
    DirtyMaterialResource = 1 << 9  # a material's shader network or inputs
    DirtyCameraParams = 1 << 10
    DirtyRenderSettings = 1 << 11
    AllDirty = (1 << 12) - 1


# Bits of a light Sprim the preview graph re-shades without a re-bake.
LIGHT_BITS = (DirtyBits.DirtyTransform | DirtyBits.DirtyParams | DirtyBits.DirtyShadowParams
              | DirtyBits.DirtyCollection | DirtyBits.DirtyVisibility)


@dataclass
class SceneChanges:
    """One batch of changes taken from the tracker: dirty bits per prim id,
    inserted prims (id -> prim type) and removed prim ids."""

    dirty: dict[str, DirtyBits] = field(default_factory=dict)
    inserted: dict[str, str] = field(default_factory=dict)
    removed: set[str] = field(default_factory=set)

    def __bool__(self) -> bool:
        return bool(self.dirty or self.inserted or self.removed)


class ChangeTracker:
    """Collects dirty bits between syncs (HdChangeTracker).

    Marking is cheap and may happen many times per prim (an `Sdf.ChangeBlock`
    of a hundred edits, a slider dragged); the bits accumulate and `take`
    hands the render delegate one batch, so a burst of edits costs one
    re-execution.  ``version`` counts batches that held anything."""

    def __init__(self) -> None:
        self._changes = SceneChanges()
        self.version = 0

    def mark_dirty(self, prim_id: str, bits: DirtyBits) -> None:
        self._changes.dirty[prim_id] = self._changes.dirty.get(prim_id, DirtyBits.Clean) | bits

    def insert(self, prim_id: str, prim_type: str) -> None:
        self._changes.removed.discard(prim_id)
        self._changes.inserted[prim_id] = prim_type
        self._changes.dirty.pop(prim_id, None)  # an inserted prim is synced whole

    def remove(self, prim_id: str) -> None:
        if self._changes.inserted.pop(prim_id, None) is None:
            self._changes.removed.add(prim_id)
        self._changes.dirty.pop(prim_id, None)

    def pending(self) -> bool:
        return bool(self._changes)

    def take(self) -> SceneChanges:
        """The changes since the last `take`, and a clean tracker."""
        changes, self._changes = self._changes, SceneChanges()
        if changes:
            self.version += 1
        return changes
