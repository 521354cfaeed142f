"""The deep framebuffer: the cached static values of every shading sample.

Paper chapters 3.2 and 3.4, docs/architecture.md section 3.4.  Each material's static
program (from the specializing compiler) runs once over the material's
shading samples; what it writes - the values the dynamic program reads - is
stored per shading sample in the material's channel layout.  Compression then
turns channels that are constant over the frame into literals of the dynamic
program and lets identical channels share one slot, and the dynamic GLSL is
regenerated from the compressed layout.

The framebuffer is organised in *blocks*, one per material (plus one for the
background seen through the scene, shaded by the dome lights): a block holds
the global ids of its shading samples (ascending), their prim ids, and the two
slot pools of its layout - float32 and uint32 (seeds and ids stay bit-exact).
A shading sample id indexes the indirect framebuffer's entries; ``block_of``
and ``row_of`` find its row.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lightspeed.specialize.channel_layout import ChannelLayout

BACKGROUND = "<background>"


@dataclass
class DeepFramebufferBlock:
    """One material's shading samples and their cached channels."""

    material: str  # material prim path, the fallback's name, or BACKGROUND
    samples: np.ndarray  # (rows,) int32 global shading sample ids, ascending
    prim_id: np.ndarray  # (rows,) int32 (0 for the background)
    layout: ChannelLayout  # compressed layout: what `floats`/`ints` hold
    floats: np.ndarray  # (rows, layout.float_slots) float32
    ints: np.ndarray  # (rows, layout.int_slots) uint32
    compression: dict = field(default_factory=dict)  # dynamic/varying/unique scalars, literals
    # (rows,) float32: how much of the hemisphere around each sample's normal
    # is open to the dome (cosine-weighted, ray-cast at bake time); None
    # without a dome that casts shadows.  The preview's dome has no map.
    dome_visibility: np.ndarray | None = None

    @property
    def rows(self) -> int:
        return int(self.samples.shape[0])


@dataclass
class DeepFramebuffer:
    """All blocks; shading sample ids run over ``0 .. sample_count - 1``."""

    blocks: list[DeepFramebufferBlock]
    sample_count: int

    def block_of(self) -> np.ndarray:
        """(sample_count,) int32: the block holding each shading sample."""
        out = np.full(self.sample_count, -1, np.int32)
        for b, block in enumerate(self.blocks):
            out[block.samples] = b
        return out

    def row_of(self) -> np.ndarray:
        """(sample_count,) int32: each shading sample's row in its block."""
        out = np.full(self.sample_count, -1, np.int32)
        for block in self.blocks:
            out[block.samples] = np.arange(block.rows, dtype=np.int32)
        return out
