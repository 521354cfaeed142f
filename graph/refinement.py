"""Progressive refinement levels of the indirect framebuffer (paper 5.2).

The preview does not wait for the full IFB: it shows a sequence of cheaper
approximations, each a complete image.  A level is itself an indirect
framebuffer - per pixel, (shading sample, weight) entries in CSR form - and
shading at a level touches only the shading samples its entries reference:

* ``coarse``: per 4x4 block of pixels, one shading sample for each group
  (material, or the background) the block shows - the heaviest entry of
  that group in the block's centre pixel, or in its heaviest pixel when
  the centre does not show it - shared by the block's pixels that show it;
* ``half``: the same with 2x2 blocks;
* ``pixel``: each pixel's own heaviest entry of each group it shows;
* ``final``: every entry - the exact image.

At the coarser levels a pixel's entry for a group carries the pixel's whole
weight of that group, so brightness and coverage stay right at every level
(a glass pane and the wall behind it, a silhouette against the sky): only
the colours are approximated, and a level shades one sample per block and
material, more only where materials meet.  The IFB's entries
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
                 width: int, height: int, group: np.ndarray | None = None
                 ) -> dict[str, RefinementLevel]:
    """Every level of an IFB of ``width`` x ``height`` pixels (CSR by pixel,
    row-major, each pixel's entries heaviest first).  ``group`` gives each
    shading sample's group - its deep-framebuffer block: a material, or the
    background - and the coarser levels keep one entry per group a pixel
    shows, so a pane and the wall behind it, or a silhouette against the
    sky, keep their own weights."""
    offsets = np.asarray(offsets, np.int64)
    sample = np.asarray(sample, np.int64)
    weight = np.asarray(weight, np.float32)
    pixels = width * height
    if len(offsets) != pixels + 1:
        raise ValueError(f"IFB offsets cover {len(offsets) - 1} pixels, not {width}x{height}")
    groups = np.zeros(int(sample.max(initial=0)) + 1, np.int64) if group is None else \
        np.asarray(group, np.int64)
    pixel_of = np.repeat(np.arange(pixels, dtype=np.int64), np.diff(offsets))
    g_of = groups[sample]
    n_groups = int(groups.max(initial=0)) + 1
    key = pixel_of * n_groups + g_of
    # Entries come heaviest first within a pixel, so a stable sort by key
    # leaves each (pixel, group)'s heaviest entry first.
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    starts = np.flatnonzero(np.r_[True, key_sorted[1:] != key_sorted[:-1]]) if len(key) else \
        np.zeros(0, np.int64)
    keys = key_sorted[starts]
    first = sample[order[starts]]
    total = np.add.reduceat(weight[order].astype(np.float64), starts).astype(np.float32) \
        if len(starts) else np.zeros(0, np.float32)
    key_pixel, key_group = np.divmod(keys, n_groups)
    levels = {}
    for name, block in BLOCK_SIZE.items():
        chosen = _block_leaders(key_pixel, key_group, first, total, width, height, block)
        levels[name] = _level(name, key_pixel, chosen, total, pixels)
    levels["pixel"] = _level("pixel", key_pixel, first, total, pixels)
    levels["final"] = RefinementLevel("final", offsets, sample, weight, np.unique(sample))
    return levels


def _block_leaders(key_pixel: np.ndarray, key_group: np.ndarray, first: np.ndarray,
                   total: np.ndarray, width: int, height: int, block: int) -> np.ndarray:
    """For each (pixel, group), the sample its block shows for that group:
    the block's centre pixel's heaviest entry of the group, or the heaviest
    pixel's when the centre does not show the group."""
    ys, xs = np.divmod(key_pixel, width)
    by, bx = ys // block, xs // block
    block_id = by * (-(-width // block)) + bx
    cy = np.minimum(by * block + block // 2, height - 1)
    cx = np.minimum(bx * block + block // 2, width - 1)
    is_centre = (ys == cy) & (xs == cx)
    n_groups = int(key_group.max(initial=0)) + 1
    bg = block_id * n_groups + key_group
    order = np.lexsort((-total, ~is_centre, bg))
    sorted_bg = bg[order]
    heads = np.flatnonzero(np.r_[True, sorted_bg[1:] != sorted_bg[:-1]]) if len(bg) else \
        np.zeros(0, np.int64)
    unique_bg, inverse = np.unique(bg, return_inverse=True)
    leader = np.empty(len(unique_bg), np.int64)
    leader[np.searchsorted(unique_bg, sorted_bg[heads])] = first[order[heads]]
    return leader[inverse]


def _level(name: str, key_pixel: np.ndarray, chosen: np.ndarray, total: np.ndarray,
           pixels: int) -> RefinementLevel:
    """One entry per (pixel, group): the chosen sample with the group's
    whole weight in the pixel; each pixel's entries heaviest first."""
    order = np.lexsort((-total, key_pixel))
    counts = np.bincount(key_pixel, minlength=pixels)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    sample = chosen[order].astype(np.int64)
    return RefinementLevel(name, offsets, sample, total[order].astype(np.float32),
                           np.unique(sample))
