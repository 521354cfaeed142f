"""The indirect framebuffer: pixels as static linear combinations of shading samples.

Paper chapter 4.1.  Under a frozen camera every filtered pixel is a fixed
linear combination of the colours of the shading samples visible in it:

    pixel_p = sum_s  w(p, s) / W(p)  *  sum_i T_i  Ci(shading_sample(i))
                                      + T_final(s) * background(s)

over the visibility samples ``s`` near ``p`` (pixel filter weights ``w``,
normalised by their total ``W(p)``) and the hits ``i`` of each sample
(transmittance ``T_i`` in front of the hit, premultiplied ``Ci``).  The
weights fold the pixel filter, antialiasing, motion blur, depth of field and
front-to-back transparency into one number per (pixel, shading sample) pair;
the preview only has to shade the samples and sum.

Entries that reference the same shading sample at the same pixel are
coalesced into one (section 4.3), shading samples no entry references are
culled, and each pixel's entries are sorted by decreasing weight, which is
the order progressive refinement adds them in (section 5.2).  The layout is
CSR by pixel: ``offsets[p]:offsets[p + 1]`` are pixel ``p``'s entries, pixels
in row-major order with row 0 at the top.

Static per-pixel images ride along: coverage alpha (what the samples'
hits cover, filtered like colour), and depth / prim id / the front shading
sample of the visibility sample nearest each pixel centre (ids and depths are
never filtered).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .pixel_filter import PixelFilter
from .scene import Camera
from .shading_samples import ShadingSamples
from .visibility import HitLists, hit_depth, nearest_sample_front_hits


@dataclass
class IndirectFramebuffer:
    """CSR (pixel -> [(shading sample, weight)]) plus the static pixel images."""

    width: int
    height: int
    offsets: np.ndarray  # (pixels + 1,) int64, CSR row starts
    sample: np.ndarray  # (entries,) int32 shading sample ids
    weight: np.ndarray  # (entries,) float32, decreasing within each pixel
    alpha: np.ndarray  # (height, width) float32 coverage
    depth: np.ndarray  # (height, width) float32, inf where nothing is hit
    prim_id: np.ndarray  # (height, width) uint32, 0 for background
    front_sample: np.ndarray  # (height, width) int32 shading sample of the front hit, -1 none
    stats: dict = field(default_factory=dict)

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def entry_count(self) -> int:
        return int(self.sample.shape[0])

    def entries_per_pixel(self) -> np.ndarray:
        return np.diff(self.offsets)


@dataclass
class CulledSamples:
    """Which shading samples the indirect framebuffer references, and their
    new ids after culling the rest (section 4.3)."""

    referenced: np.ndarray  # (old count,) bool
    new_id: np.ndarray  # (old count,) int64, -1 for culled samples

    @property
    def kept(self) -> int:
        return int(self.referenced.sum())


def build_indirect_framebuffer(hits: HitLists, shading: ShadingSamples,
                               pixel_filter: PixelFilter, camera: Camera,
                               render_origin: np.ndarray, prim_ids: np.ndarray, *,
                               coalesce: bool = True, cull: bool = True
                               ) -> tuple[IndirectFramebuffer, CulledSamples]:
    """Fold the pixel filter and front-to-back compositing into per-pixel
    (shading sample, weight) entries, coalesce them, cull unreferenced
    shading samples (renumbering the rest) and sort each pixel's entries.

    ``prim_ids`` maps mesh index to prim id (for the prim id image).
    ``coalesce`` and ``cull`` off keep one entry per (hit, pixel) and every
    shading sample: the uncompressed structure, to measure and test against."""
    samples = hits.samples
    width, height = samples.width, samples.height
    pixels = width * height
    total_samples = shading.count
    taps = list(pixel_filter.taps(samples.film, width, height))
    weight_total = np.zeros(pixels)
    for pixel, _, w in taps:
        weight_total += np.bincount(pixel, weights=w, minlength=pixels)
    hit_count = np.bincount(hits.sample, minlength=samples.count) if hits.count else \
        np.zeros(samples.count, np.int64)
    hit_start = np.concatenate([[0], np.cumsum(hit_count)[:-1]]).astype(np.int64)
    coverage = 1.0 - hits.final_transmittance.astype(np.float64)
    alpha = np.zeros(pixels)
    keys, weights = [], []
    entries_before = 0
    for pixel, sample, w in taps:
        share = w / np.maximum(weight_total[pixel], _WEIGHT_FLOOR)
        alpha += np.bincount(pixel, weights=share * coverage[sample], minlength=pixels)
        # Surface entries: every hit of the sample, weighted by what is in front.
        counts = hit_count[sample]
        total = int(counts.sum())
        run_start = np.repeat(np.cumsum(counts) - counts, counts)
        rows = np.repeat(hit_start[sample], counts) + (np.arange(total) - run_start)
        entry_pixel = np.repeat(pixel, counts)
        entry_weight = np.repeat(share, counts) * hits.transmittance[rows]
        entry_sample = shading.of_hit[rows]
        # Background entries: what is left of the sample reaches the dome.
        bg = shading.background_of_sample[sample]
        sees = bg >= 0
        entry_pixel = np.concatenate([entry_pixel, pixel[sees]])
        entry_weight = np.concatenate([entry_weight,
                                       share[sees] * hits.final_transmittance[sample[sees]]])
        entry_sample = np.concatenate([entry_sample, bg[sees]])
        entries_before += len(entry_pixel)
        key = entry_pixel * total_samples + entry_sample
        if coalesce:
            key, entry_weight = _coalesce(key, entry_weight)
        keys.append(key)
        weights.append(entry_weight)
    if keys:
        key, weight = np.concatenate(keys), np.concatenate(weights)
        if coalesce:
            key, weight = _coalesce(key, weight)
    else:
        key, weight = np.zeros(0, np.int64), np.zeros(0)
    keep = weight > 0
    key, weight = key[keep], weight[keep]
    entry_pixel, entry_sample = key // max(total_samples, 1), key % max(total_samples, 1)

    referenced = np.zeros(total_samples, bool)
    referenced[entry_sample] = True
    if not cull:
        referenced[:] = True
    new_id = np.full(total_samples, -1, np.int64)
    new_id[referenced] = np.arange(int(referenced.sum()))
    culled = CulledSamples(referenced, new_id)
    entry_sample = new_id[entry_sample]

    # CSR by pixel, heaviest entry first: the order progressive refinement adds them.
    order = np.lexsort((-weight, entry_pixel))
    entry_pixel, entry_sample, weight = entry_pixel[order], entry_sample[order], weight[order]
    offsets = np.zeros(pixels + 1, np.int64)
    offsets[1:] = np.cumsum(np.bincount(entry_pixel, minlength=pixels))

    front = nearest_sample_front_hits(hits)
    has = front >= 0
    depth = np.full(pixels, np.inf, np.float32)
    prim_id = np.zeros(pixels, np.uint32)
    front_sample = np.full(pixels, -1, np.int32)
    if has.any():
        rows = front[has]
        depth[has] = hit_depth(hits, rows, camera, render_origin)
        prim_id[has] = np.asarray(prim_ids, np.int64)[hits.mesh[rows]].astype(np.uint32)
        front_sample[has] = new_id[shading.of_hit[rows]].astype(np.int32)
    stats = {"visibility_samples": samples.count, "hits": hits.count,
             "entries_before_coalescing": int(entries_before), "entries": int(len(weight)),
             "shading_samples_before_culling": int(total_samples),
             "shading_samples": culled.kept}
    ifb = IndirectFramebuffer(width, height, offsets, entry_sample.astype(np.int32),
                              weight.astype(np.float32), alpha.reshape(height, width).astype(np.float32),
                              depth.reshape(height, width), prim_id.reshape(height, width),
                              front_sample.reshape(height, width), stats)
    return ifb, culled


def resolve(ifb: IndirectFramebuffer, colors: np.ndarray) -> np.ndarray:
    """The image the entries make from per-shading-sample values
    ``colors`` (samples, channels): ``pixel = sum weight * colors[sample]``
    - the sparse matrix product the preview computes on the GPU."""
    colors = np.asarray(colors)
    channels = 1 if colors.ndim == 1 else colors.shape[1]
    values = colors.reshape(colors.shape[0], channels)[ifb.sample].astype(np.float64)
    pixel = np.repeat(np.arange(ifb.pixels), ifb.entries_per_pixel())
    image = np.stack([np.bincount(pixel, weights=ifb.weight * values[:, c], minlength=ifb.pixels)
                      for c in range(channels)], axis=-1)
    return image.reshape(ifb.height, ifb.width, channels).astype(np.float32)


_WEIGHT_FLOOR = 1e-12  # pixels no sample reaches stay empty, not NaN


def _coalesce(key: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum the weights of equal keys (float64)."""
    unique, inverse = np.unique(key, return_inverse=True)
    return unique, np.bincount(inverse, weights=weight, minlength=len(unique))
