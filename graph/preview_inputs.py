"""What the preview graph consumes: the bake's data and the lights' state.

The graph never imports ``bake/`` (docs/architecture.md section 2): whoever opens a bake
- the preview session in ``delegate/``, a test - hands it these plain
records of numpy arrays and generated shaders (`GlslShader`, from
``specialize/``).  Every record offers a content hash: the graph's dirty
tracking compares hashes, never objects (paper 5.3).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from lightspeed.specialize.glsl_codegen import GlslShader


def _digest(*parts: Any) -> str:
    h = hashlib.sha1()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(str(part.dtype).encode() + str(part.shape).encode())
            h.update(np.ascontiguousarray(part).tobytes())
        elif isinstance(part, dict):
            for key in sorted(part):
                h.update(str(key).encode())
                h.update(_digest(part[key]).encode())
        elif isinstance(part, (list, tuple)):
            for item in part:
                h.update(_digest(item).encode())
        else:
            h.update(repr(part).encode())
        h.update(b"\0")
    return h.hexdigest()


_SHADER_DIGESTS: dict[int, tuple[GlslShader, str]] = {}


def shader_digest(shader: GlslShader) -> str:
    """A shader's source and resource tables as one hash, computed once per
    shader object (resource tables - environment maps - are megabytes)."""
    known = _SHADER_DIGESTS.get(id(shader))
    if known is None or known[0] is not shader:
        known = _SHADER_DIGESTS[id(shader)] = (shader, _digest(shader.source, shader.resources))
    return known[1]


@dataclass
class IndirectFramebufferData:
    """The IFB as the graph needs it: CSR entries by pixel (row-major, each
    pixel's heaviest first) and the static coverage image."""

    width: int
    height: int
    offsets: np.ndarray  # (pixels + 1,) int64
    sample: np.ndarray  # (entries,) global shading sample ids
    weight: np.ndarray  # (entries,) float32
    alpha: np.ndarray  # (height, width) float32
    sample_count: int  # shading samples in the deep framebuffer


@dataclass
class ShadingBlock:
    """One deep-framebuffer block: a material's shading samples (or the
    background's) with their packed channel pools and its shaders.

    ``ambient`` is the light-independent term (None for the background,
    which only lights shade); ``parameters`` are the editable material
    parameters by uniform name, with their current values; ``positions``
    each row's shading point P as the light shaders read it (None: the
    background, which has none) - where the shadow-visibility pass looks
    up the lights' shadow maps."""

    material: str
    samples: np.ndarray  # (rows,) global shading sample ids
    floats: np.ndarray  # (rows, float slots) float32
    ints: np.ndarray  # (rows, int slots) uint32
    ambient: GlslShader | None
    parameters: dict[str, Any] = field(default_factory=dict)
    is_background: bool = False
    dome_visibility: np.ndarray | None = None  # (rows,) baked sky visibility
    positions: np.ndarray | None = None  # (rows, 3) float32 render-space P

    @property
    def rows(self) -> int:
        return len(self.samples)

    def parameter_hash(self) -> str:
        return _digest(self.parameters)


@dataclass
class ShadowCasters:
    """The bake's shadow geometry: render-space triangles with the prim id of
    each, whether it is opaque (those cast depth) and its opacity (the
    others cast a translucent shadow, 1 - opacity of the light through)."""

    positions: np.ndarray  # (vertices, 3) float32
    triangles: np.ndarray  # (triangles, 3) int32
    prim_id: np.ndarray  # (triangles,) int32
    opaque: np.ndarray  # (triangles,) bool
    opacity: np.ndarray | None = None  # (triangles,) float32; None: all opaque


@dataclass
class ShadowSpec:
    """How a light casts shadows: a ``cube`` map around ``center`` (local
    lights; ``size`` the light's radius), an ``ortho`` map along
    ``direction`` (distant lights; ``size`` the penumbra per unit of depth,
    2 tan of half the angle), or ``dome``: each sample's visibility baked
    into its block; ``caster_mask`` by prim id from shadowLink (None: every
    prim casts)."""

    kind: str
    center: np.ndarray
    direction: np.ndarray
    size: float
    caster_mask: np.ndarray | None = None

    @cached_property
    def key(self) -> str:
        return _digest(self.kind, np.asarray(self.center, np.float64),
                       np.asarray(self.direction, np.float64), float(self.size),
                       self.caster_mask if self.caster_mask is not None else "all")


@dataclass
class PreviewLight:
    """One light's state: the uniform values of its shaders (in render
    space), its light-link mask by prim id (None: every prim lit), its
    scene index (it seeds the light's samples, as in the reference) and
    its shader for each block it shades (the background block only for a
    dome)."""

    path: str
    index: int
    bindings: dict[str, Any]
    link: np.ndarray | None
    shaders: dict[str, GlslShader]  # block material -> shader
    background_bindings: dict[str, Any] | None = None  # a dome's, for the background block
    shadow: ShadowSpec | None = None  # None: no shadow map (shadows off, or a dome)
    variant: str = ""  # the light variant key its shaders were generated for

    @cached_property
    def content_hash(self) -> str:
        """Computed once: an edit replaces the record (resources are big)."""
        sources = {m: shader_digest(s) for m, s in self.shaders.items()}
        return _digest(self.index, self.bindings, self.link if self.link is not None else "all",
                       sources, self.background_bindings or {},
                       self.shadow.key if self.shadow is not None else "no shadow")
