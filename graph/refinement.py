"""Progressive refinement levels of the indirect framebuffer (paper 5.2).

The preview does not wait for the full IFB: it shows a sequence of cheaper
approximations, each a complete image.  A level is itself an indirect
framebuffer - per pixel, (shading sample, weight) entries in CSR form - and
shading at a level touches only the shading samples its entries reference:

* ``coarse``: one shading sample per 4x4 block of pixels (the heaviest entry
  of the block's centre pixel, or of its heaviest pixel when the centre is
  empty), shared by every pixel of the block that has any coverage;
* ``half``: the same with 2x2 blocks;
* ``pixel``: each pixel's own heaviest entry;
* ``final``: every entry - the exact image.

A pixel's single entry carries the pixel's whole weight (the sum of its
entries' weights, background included), so brightness and coverage stay
right at every level; only the colours are approximated.  The IFB's entries
are sorted heaviest first (bake/indirect_framebuffer.py), which is what
makes "the first entry" the best single choice.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVELS = ("coarse", "half", "pixel", "final")
BLOCK_SIZE = {"coarse": 4, "half": 2}


@dataclass(frozen=True)
class RefinementLevel:
    """One level: CSR entries over the frame's pixels and the sorted, unique
    shading samples they reference (the only samples this level shades)."""

    name: str
    offsets: np.ndarray  # (pixels + 1,) int64
    sample: np.ndarray  # (entries,) int64 global shading sample ids
    weight: np.ndarray  # (entries,) float32
    samples: np.ndarray  # (referenced,) int64, sorted

    @property
    def entry_count(self) -> int:
        return int(self.offsets[-1])


def build_levels(offsets: np.ndarray, sample: np.ndarray, weight: np.ndarray,
                 width: int, height: int) -> dict[str, RefinementLevel]:
    """Every level of an IFB of ``width`` x ``height`` pixels (CSR by pixel,
    row-major, each pixel's entries heaviest first)."""
    offsets = np.asarray(offsets, np.int64)
    sample = np.asarray(sample, np.int64)
    weight = np.asarray(weight, np.float32)
    pixels = width * height
    if len(offsets) != pixels + 1:
        raise ValueError(f"IFB offsets cover {len(offsets) - 1} pixels, not {width}x{height}")
    counts = np.diff(offsets)
    covered = counts > 0
    # A float64 running sum: each pixel's total is its entries' sum to
    # float32 precision.
    running = np.concatenate([[0.0], np.cumsum(weight, dtype=np.float64)])
    total = (running[offsets[1:]] - running[offsets[:-1]]).astype(np.float32)
    first = np.full(pixels, -1, np.int64)
    first[covered] = sample[offsets[:-1][covered]]
    levels = {}
    for name, block in BLOCK_SIZE.items():
        levels[name] = _one_entry_level(name, _block_choice(first, total, width, height, block),
                                        total)
    levels["pixel"] = _one_entry_level("pixel", first, total)
    levels["final"] = RefinementLevel("final", offsets, sample, weight, np.unique(sample))
    return levels


def _block_choice(first: np.ndarray, total: np.ndarray, width: int, height: int,
                  block: int) -> np.ndarray:
    """Per pixel, the shading sample its block shows: the centre pixel's
    first entry, or the block's heaviest covered pixel's when the centre has
    none; -1 for pixels without coverage of their own."""
    ys, xs = np.divmod(np.arange(width * height), width)
    by, bx = ys // block, xs // block
    block_id = by * (-(-width // block)) + bx
    # Rank pixels within their block: the centre first, then by weight.
    cy = np.minimum(by * block + block // 2, height - 1)
    cx = np.minimum(bx * block + block // 2, width - 1)
    is_centre = (ys == cy) & (xs == cx)
    usable = first >= 0
    order = np.lexsort((-total, ~is_centre, ~usable, block_id))
    leader = np.full(block_id.max() + 1, -1, np.int64)
    sorted_blocks = block_id[order]
    starts = np.flatnonzero(np.r_[True, sorted_blocks[1:] != sorted_blocks[:-1]])
    leader[sorted_blocks[starts]] = first[order[starts]]
    return np.where(usable, leader[block_id], -1)


def _one_entry_level(name: str, chosen: np.ndarray, total: np.ndarray) -> RefinementLevel:
    has = chosen >= 0
    offsets = np.concatenate([[0], np.cumsum(has)]).astype(np.int64)
    sample = chosen[has].astype(np.int64)
    return RefinementLevel(name, offsets, sample, total[has].astype(np.float32),
                           np.unique(sample))
