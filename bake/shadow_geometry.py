"""Shadow geometry: the shot's triangles for shadow maps and shadow linking.

Paper section 6.1, docs/architecture.md section 3.4.  Lights move in the preview but
geometry does not, so the bake keeps every mesh's triangles in render space
(camera-relative, the space the deep framebuffer's positions are in) at the
shading reference time, each tagged with its prim id - a light's shadow link
mask, indexed by prim id, says which triangles cast its shadows - and whether
its material is statically opaque (transparent casters need their opacity in
a shadow map - the bake evaluates it at each transparent triangle's
centroid - while opaque ones need depth only).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ShadowGeometry:
    positions: np.ndarray  # (vertices, 3) float32 render space
    triangles: np.ndarray  # (triangles, 3) int32 indices into positions
    prim_id: np.ndarray  # (triangles,) int32
    opaque: np.ndarray  # (triangles,) bool: the material is statically opaque
    double_sided: np.ndarray  # (triangles,) bool
    # (triangles,) float32: each triangle's opacity at its centroid (1 where
    # opaque) - what a transparent caster lets through is 1 - opacity.
    opacity: np.ndarray | None = None

    def __post_init__(self):
        if self.opacity is None:
            self.opacity = np.ones(len(self.triangles), np.float32)

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def translucent(self) -> bool:
        """Whether any caster lets light through (not statically opaque, and
        its centroid opacity below 1): only then do shadow maps need
        translucency maps, and the light shaders their lookup."""
        opaque = np.asarray(self.opaque, bool)
        return bool(np.any(~opaque & (np.asarray(self.opacity, np.float32) < 1.0)))
