"""Baking a shot: from a frozen Scene to the data the preview re-shades.

Paper chapters 3.4 and 4, docs/architecture.md sections 3.4-3.5.  One bake, read top to
bottom:

1. visibility: the reference renderer's camera samples and hit lists
   (`visibility.py`), so the preview and the reference see the same hits;
2. shading samples (`shading_samples.py`): hits grouped by prim, smooth
   region and a screen cell of ``shading_rate`` pixels;
3. the deep framebuffer (`deep_framebuffer.py`): each material's static
   program over its shading samples, then compression and the dynamic GLSL
   regenerated from the compressed layout;
4. the indirect framebuffer (`indirect_framebuffer.py`): per pixel,
   (shading sample, weight) entries folding the pixel filter and
   transparency, coalesced, culled, sorted;
5. shadow geometry (`shadow_geometry.py`);
6. the assets beside the stage (`bake_assets.py`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .deep_framebuffer import DeepFramebuffer
from .indirect_framebuffer import IndirectFramebuffer
from .shadow_geometry import ShadowGeometry
from .shot_setup import SamplingSettings


@dataclass(frozen=True)
class BakeSettings(SamplingSettings):
    """What a bake is made with: the sampling settings (the same meaning as
    for the reference render, so equal values give its visibility samples and
    hit lists), ``shading_rate`` - the side of a shading cell in pixels (at or
    below one sample spacing, ``1/samples``, every hit is its own shading
    sample: per-sample shading) - and ``editable``, the material parameter
    globs the preview may change (lights always may)."""

    shading_rate: float = 1.0
    editable: tuple[str, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        if not (self.shading_rate > 0 and np.isfinite(self.shading_rate)):
            raise ValueError("shading rate must be a positive number of pixels")

    def as_dict(self) -> dict:
        return {"resolution": list(self.resolution) if self.resolution else None,
                "samples": self.samples, "seed": self.seed,
                "light_samples": self.light_samples,
                "pixel_filter": {"kind": self.pixel_filter.kind,
                                 "width": self.pixel_filter.width},
                "opacity_threshold": self.opacity_threshold,
                "depth_of_field": self.depth_of_field, "shading_rate": self.shading_rate,
                "editable": list(self.editable)}


@dataclass
class MaterialShaders:
    """The dynamic half of one DFB block: GLSL per light variant (plus
    "ambient", the light-independent term) and the parameter table."""

    material: str
    glsl: dict[str, str]  # variant key -> fragment shader source
    parameters: dict[str, tuple[str, str]]  # USD attribute path -> (uniform, IR type name)


@dataclass
class ShotBake:
    """One finished bake of one camera with one set of settings."""

    name: str  # unique per (camera, settings) within the stage's bake layer
    stage_path: str
    camera_path: str
    frame: float
    width: int
    height: int
    settings: BakeSettings
    render_origin: np.ndarray  # (3,) float64: render space = world - origin
    exposure_scale: float
    dfb: DeepFramebuffer
    ifb: IndirectFramebuffer
    shadow_geometry: ShadowGeometry
    shaders: dict[str, MaterialShaders]  # by DFB block material
    light_variants: dict[str, list[str]]  # variant key -> light prim paths
    graph: dict  # the computation graph description (docs/architecture.md section 3.6)
    input_hashes: dict[str, str]  # input name -> content hash (staleness)
    stats: dict = field(default_factory=dict)
