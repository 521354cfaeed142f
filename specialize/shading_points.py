"""Shading points: the concrete `ShadingContext` programs run over.

A batch of shading points is a set of arrays - the globals of
`ir.SURFACE_GLOBALS`, their screen-space derivatives, and a source of
primvars - plus the renderer's services behind the context built-ins
(texture, IES and environment caches; shadow queries; light-link masks).
The reference renderer builds batches from camera-ray hits; the bake will
build them from shading samples; tests build them from literal arrays.

Derivatives are per unit step along the two axes of the footprint being
filtered (a pixel sample spacing for the reference render, a shading-sample
cell in the bake): texture lookups use them for their filter width.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .diagnostics import Diagnostics
from .environment_map import EnvironmentMapCache
from .ies_profile import IesProfileCache
from .textures import TextureCache, sample_texture, warn_if_reduced


class PrimvarSource(Protocol):
    """Interpolates primvars for every point of a batch."""

    def primvar(self, name: str, width: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(values (n, width) or (n,), found (n,)) or None if no point has it."""

    def primvar_derivative(self, name: str, width: int, axis: int) -> np.ndarray | None: ...

    def surface_tangent(self, varname: str, axis: int) -> np.ndarray: ...


# shadow(points, P, target_or_direction, light_index) -> transmission (n,)
ShadowQuery = Callable[["ShadingPoints", np.ndarray, np.ndarray, int], np.ndarray]


@dataclass
class ShadingServices:
    """What the renderer lends every batch: caches, shadow queries and the
    light-link masks (indexed by prim id) of each light."""

    textures: TextureCache = field(default_factory=TextureCache)
    ies_profiles: IesProfileCache = field(default_factory=IesProfileCache)
    environments: EnvironmentMapCache | None = None
    # Ray-cast shadows towards a point on the light / along a direction; the
    # query reads what else it needs (Ng, prim_id, time) from the points.
    shadow: ShadowQuery | None = None
    shadow_dir: ShadowQuery | None = None
    light_links: dict[int, np.ndarray] = field(default_factory=dict)
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    max_anisotropy: int = 8

    def __post_init__(self):
        if self.environments is None:
            self.environments = EnvironmentMapCache(self.textures)


class ShadingPoints:
    """A view of a batch of shading points (all of it, or a subset)."""

    def __init__(self, size: int, globals_: dict[str, np.ndarray], services: ShadingServices,
                 primvars: PrimvarSource | None = None,
                 derivatives: dict[tuple[str, int], np.ndarray] | None = None,
                 index: np.ndarray | None = None,
                 channels: dict[str, np.ndarray] | None = None):
        self._n = int(size)
        self._globals = globals_
        self._channels = channels or {}
        self._derivatives = derivatives or {}
        self._primvars = primvars
        self.services = services
        self._index = index
        self._primvar_cache: dict = {}
        self._view_globals: dict[str, np.ndarray] = {}  # gathered once per view
        self.size = self._n if index is None else int(len(index))

    # -------------------------------------------------------------- views
    def subset(self, index) -> "ShadingPoints":
        if isinstance(index, slice):
            index = np.arange(self.size)[index]
        index = np.asarray(index, dtype=np.int64)
        composed = index if self._index is None else self._index[index]
        view = ShadingPoints(self._n, self._globals, self.services, self._primvars,
                             self._derivatives, composed, self._channels)
        view._primvar_cache = self._primvar_cache  # share batch-wide interpolations
        return view

    def _take(self, array: np.ndarray) -> np.ndarray:
        return array if self._index is None else array[self._index]

    # ------------------------------------------------------------ globals
    def global_value(self, name: str) -> np.ndarray:
        value = self._view_globals.get(name)
        if value is None:
            try:
                value = self._take(self._globals[name])
            except KeyError:
                raise KeyError(f"shading points carry no global {name!r}") from None
            self._view_globals[name] = value
        return value

    def channel(self, name: str) -> np.ndarray:
        """A deep-framebuffer channel of these points (a dynamic program's
        `CacheRead`), one row per point."""
        try:
            return self._take(self._channels[name])
        except KeyError:
            raise KeyError(f"shading points carry no channel {name!r}") from None

    def global_derivative(self, name: str, axis: int) -> np.ndarray | None:
        d = self._derivatives.get((name, axis))
        return None if d is None else self._take(d)

    # ------------------------------------------------------------ primvars
    def _batch_primvar(self, name: str, width: int):
        key = (name, width)
        if key not in self._primvar_cache:
            self._primvar_cache[key] = (self._primvars.primvar(name, width)
                                        if self._primvars is not None else None)
        return self._primvar_cache[key]

    def primvar(self, name: str, width: int):
        found = self._batch_primvar(name, width)
        if found is None:
            return None, np.zeros(self.size, bool)
        values, mask = found
        return self._take(values), self._take(mask)

    def primvar_derivative(self, name: str, width: int, axis: int):
        if self._primvars is None:
            return None
        key = (name, width, "d", axis)
        if key not in self._primvar_cache:
            self._primvar_cache[key] = self._primvars.primvar_derivative(name, width, axis)
        d = self._primvar_cache[key]
        return None if d is None else self._take(d)

    def surface_tangent(self, varname: str, axis: int) -> np.ndarray:
        if self._primvars is None:
            return np.zeros((self.size, 3), np.float32)
        key = (varname, "tangent", axis)
        if key not in self._primvar_cache:
            self._primvar_cache[key] = self._primvars.surface_tangent(varname, axis)
        return self._take(self._primvar_cache[key])

    def light_link_mask(self, light_index: int) -> np.ndarray | None:
        link = self.services.light_links.get(light_index)
        if link is None:
            return None
        return link[self.global_value("prim_id")]

    # ------------------------------------------------------------ services
    def texture_valid(self, file: str, color_space: str = "auto") -> bool:
        return bool(file) and self.services.textures.get(file, color_space,
                                                         self.services.diagnostics) is not None

    def texture(self, file, st, dst_dx, dst_dy, wrap_s, wrap_t, color_space):
        """One filtered lookup per point, (n, 4).  A uniform st (a constant
        or unconnected ``inputs:st``) is looked up at every point, with each
        point's own footprint."""
        diagnostics = self.services.diagnostics
        tex = self.services.textures.get(file, color_space, diagnostics)
        if tex is None:
            return None
        st = np.broadcast_to(np.asarray(st, np.float32), (self.size, 2))
        rgba = sample_texture(tex, st, dst_dx, dst_dy, wrap_s, wrap_t,
                              max_anisotropy=self.services.max_anisotropy)
        warn_if_reduced(tex, diagnostics)
        return rgba

    def _points3(self, value) -> np.ndarray:
        """Per-point (n, 3) arrays from possibly uniform IR values."""
        return np.broadcast_to(np.asarray(value, np.float32), (self.size, 3))

    def shadow(self, p, p_light, light_index: int):
        if self.services.shadow is None:
            return np.ones(self.size, np.float32)
        return self.services.shadow(self, self._points3(p), self._points3(p_light), light_index)

    def shadow_dir(self, p, direction, light_index: int):
        if self.services.shadow_dir is None:
            return np.ones(self.size, np.float32)
        return self.services.shadow_dir(self, self._points3(p), self._points3(direction),
                                        light_index)

    def ies(self, file, direction, angle_scale, normalize):
        profile = self.services.ies_profiles.get(file, self.services.diagnostics)
        if profile is None:
            return None
        return profile.evaluate(np.asarray(direction), float(angle_scale), bool(normalize))

    def _environment(self, file):
        return self.services.environments.get(file, self.services.diagnostics)

    def environment(self, file, direction):
        env = self._environment(file)
        return None if env is None else env.radiance(direction)

    def environment_sample(self, file, u):
        env = self._environment(file)
        return None if env is None else env.sample(np.broadcast_to(u, (self.size, 2)))

    def environment_pdf(self, file, direction):
        env = self._environment(file)
        return None if env is None else env.pdf(direction)
