"""The pixel reconstruction filter: how visibility samples become pixels.

A pixel is the filter-weighted average of the samples around it:
``pixel = sum_s w(x_s - c) value_s / sum_s w(x_s - c)`` with ``c`` the pixel
centre and ``w`` separable.  Filters (``width`` is the full support in pixels):

* ``box``      - 1 inside the square of side ``width``;
* ``triangle`` - ``max(0, 1 - |d| / (width/2))`` per axis;
* ``gaussian`` - ``exp(-d^2 / 2 sigma^2)`` with ``sigma = width / 6`` (so the
  support holds three sigma), minus its value at the edge so it reaches 0.

The taps (pixel, sample, weight) are exposed so the bake's indirect
framebuffer folds exactly the same weights (paper section 4.1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FILTERS = ("box", "triangle", "gaussian")


@dataclass(frozen=True)
class PixelFilter:
    kind: str = "gaussian"
    width: float = 2.0

    def __post_init__(self):
        if self.kind not in FILTERS:
            raise ValueError(f"unknown pixel filter {self.kind!r}; choose one of {', '.join(FILTERS)}")
        if not (self.width > 0 and math.isfinite(self.width)):
            raise ValueError("pixel filter width must be a positive number")

    @property
    def radius(self) -> float:
        return 0.5 * self.width

    def weight_1d(self, d: np.ndarray) -> np.ndarray:
        d = np.abs(d)
        r = self.radius
        if self.kind == "box":
            return (d <= r).astype(np.float32)
        if self.kind == "triangle":
            return np.maximum(0.0, 1.0 - d / r).astype(np.float32)
        sigma = self.width / 6.0
        edge = math.exp(-(r * r) / (2 * sigma * sigma))
        w = np.exp(-(d * d) / (2 * sigma * sigma)) - edge
        return np.where(d <= r, np.maximum(w, 0.0), 0.0).astype(np.float32)

    def taps(self, film: np.ndarray, width: int, height: int):
        """Yield (pixel_index, sample_index, weight) arrays, one batch per
        pixel offset inside the filter's support, dropping zero weights."""
        film = np.asarray(film, np.float64)
        base = np.floor(film).astype(np.int64)
        samples = np.arange(film.shape[0], dtype=np.int64)
        for dx, dy in self.offsets():
            px = base[:, 0] + dx
            py = base[:, 1] + dy
            inside = (px >= 0) & (px < width) & (py >= 0) & (py < height)
            w = self.weight_1d(film[:, 0] - (px + 0.5)) * self.weight_1d(film[:, 1] - (py + 0.5))
            keep = inside & (w > 0)
            if keep.any():
                yield (py[keep] * width + px[keep]), samples[keep], w[keep]

    def offsets(self):
        """Pixel offsets a sample can reach: a sample at fraction f of its
        pixel reaches [f - r - 1/2, f + r - 1/2], so over f in [0, 1) lo..hi."""
        lo = -int(math.floor(self.radius + 0.5))
        hi = int(math.floor(self.radius + 0.5 - 1e-12))
        return [(dx, dy) for dy in range(lo, hi + 1) for dx in range(lo, hi + 1)]

    def resolve(self, film: np.ndarray, values: dict[str, np.ndarray], width: int, height: int,
                spp: int) -> dict[str, np.ndarray]:
        """Filter per-sample arrays (N, C) into images (height, width, C).

        Samples must be grouped by pixel, ``spp`` per pixel in row-major pixel
        order with each film position inside its pixel (`CameraSamples`), so
        each filter offset is a dense sum over a pixel's samples followed by
        a shifted add - no scatter, and one pass shares the weights among all
        the arrays.
        """
        film = np.asarray(film, np.float64)
        pixels = width * height
        if film.shape[0] != pixels * spp:
            raise ValueError("film positions do not match the resolution and samples per pixel")
        frac = film - np.floor(film)
        names = list(values)
        columns = [np.asarray(values[n], np.float32).reshape(pixels * spp, -1) for n in names]
        splits = np.cumsum([c.shape[1] for c in columns])[:-1]
        # All arrays side by side: one weighted sum per filter offset serves them all.
        stacked = np.concatenate(columns, axis=1).reshape(pixels, spp, -1)
        weight_total = np.zeros((height, width))
        total = np.zeros((height, width, stacked.shape[2]))
        for dx, dy in self.offsets():
            w = self.weight_1d(frac[:, 0] - (dx + 0.5)) * self.weight_1d(frac[:, 1] - (dy + 0.5))
            if not w.any():
                continue
            w = w.astype(np.float32).reshape(pixels, spp)
            _shifted_add(weight_total, w.sum(1, dtype=np.float64).reshape(height, width), dx, dy)
            summed = np.einsum("ps,psc->pc", w, stacked)
            _shifted_add(total, summed.reshape(height, width, -1), dx, dy)
        image = (total / np.maximum(weight_total, _WEIGHT_FLOOR)[..., None]).astype(np.float32)
        return dict(zip(names, np.split(image, splits, axis=2)))


_WEIGHT_FLOOR = 1e-12  # pixels no sample reaches stay 0, not NaN


def _shifted_add(target: np.ndarray, source: np.ndarray, dx: int, dy: int) -> None:
    """target[y + dy, x + dx] += source[y, x] where both are inside."""
    h, w = target.shape[:2]
    ys, yt = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
    xs, xt = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
    target[yt, xt] += source[ys, xs]
