"""Lat-long environment maps for DomeLight: lookup and importance sampling.

The DomeLight schema fixes the parameterisation (the OpenEXR lat-long
convention quoted in usdLux's schema): +Y is the top pole; latitude 0,
longitude 0 points along +Z and longitude pi/2 along +X; the image's top-left
pixel has latitude +pi/2 and longitude +pi.  In USD texture coordinates
(s right, t up):

    longitude = pi (1 - 2 s),   latitude = pi (t - 1/2)
    direction = (cos lat sin lon, sin lat, cos lat cos lon)

Sampling follows the texture: each texel of a reduced copy of the map is
chosen with probability proportional to its luminance times its solid angle
(``sin`` of the polar angle), then a point uniformly inside it.  The density
in solid angle is ``p_texel W H / (2 pi^2 sin theta)``.  A small floor keeps
the density positive wherever the map is not black, so the estimator stays
unbiased against the full-resolution lookup.
"""
from __future__ import annotations

import math

import numpy as np

from .diagnostics import Diagnostics
from .textures import Texture, TextureCache, sample_texture

MAX_SAMPLING_WIDTH = 512


def direction_to_st(direction: np.ndarray) -> np.ndarray:
    d = np.asarray(direction, np.float64)
    lon = np.arctan2(d[..., 0], d[..., 2])
    lat = np.arcsin(np.clip(d[..., 1] / np.maximum(np.linalg.norm(d, axis=-1), 1e-30), -1.0, 1.0))
    s = 0.5 * (1.0 - lon / math.pi)
    t = lat / math.pi + 0.5
    return np.stack([s, t], axis=-1).astype(np.float32)


def st_to_direction(st: np.ndarray) -> np.ndarray:
    st = np.asarray(st, np.float64)
    lon = math.pi * (1.0 - 2.0 * st[..., 0])
    lat = math.pi * (st[..., 1] - 0.5)
    cos_lat = np.cos(lat)
    return np.stack([cos_lat * np.sin(lon), np.sin(lat), cos_lat * np.cos(lon)], axis=-1)


class EnvironmentMap:
    """A dome texture with the tables to importance-sample it."""

    def __init__(self, texture: Texture):
        self.texture = texture
        level = next((lv for lv in texture.levels if lv.shape[1] <= MAX_SAMPLING_WIDTH),
                     texture.levels[-1])
        h, w = level.shape[:2]
        lum = level[..., :3].astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])
        lum = np.maximum(lum, 0.0)
        # Row j (top = 0) spans polar angles [j, j+1] * pi / h.
        theta_center = (np.arange(h) + 0.5) * math.pi / h
        weight = lum * np.sin(theta_center)[:, None]
        floor = 1e-3 * max(weight.mean(), 1e-12)
        weight = weight + floor
        self.width, self.height = w, h
        self.texel_probability = weight / weight.sum()
        row_mass = self.texel_probability.sum(axis=1)
        self.row_cdf = np.concatenate([[0.0], np.cumsum(row_mass)])
        self.row_cdf /= self.row_cdf[-1]
        cond = np.cumsum(self.texel_probability, axis=1)
        self.col_cdf = np.concatenate([np.zeros((h, 1)), cond / cond[:, -1:]], axis=1)
        self._flat_col_cdf = (self.col_cdf + 2.0 * np.arange(h)[:, None]).reshape(-1)

    def radiance(self, direction: np.ndarray) -> np.ndarray:
        st = direction_to_st(direction)
        zero = np.zeros_like(st)
        return sample_texture(self.texture, st, zero, zero, "repeat", "clamp")[..., :3]

    def sample(self, u: np.ndarray) -> np.ndarray:
        """Directions and solid-angle densities for uniforms ``u`` (n, 2)."""
        u = np.clip(np.asarray(u, np.float64), 0.0, np.nextafter(1.0, 0.0))
        row = np.clip(np.searchsorted(self.row_cdf, u[:, 0], side="right") - 1, 0, self.height - 1)
        row_lo, row_hi = self.row_cdf[row], self.row_cdf[row + 1]
        fy = (u[:, 0] - row_lo) / np.maximum(row_hi - row_lo, 1e-300)
        # Rows' CDFs offset by the row index form one increasing sequence, so
        # one binary search finds the column in every row at once.
        col = np.searchsorted(self._flat_col_cdf, u[:, 1] + row * 2.0, side="right")
        col = np.clip(col - row * (self.width + 1) - 1, 0, self.width - 1)
        c_lo = self.col_cdf[row, col]
        c_hi = self.col_cdf[row, col + 1]
        fx = (u[:, 1] - c_lo) / np.maximum(c_hi - c_lo, 1e-300)
        s = (col + np.clip(fx, 0.0, 1.0)) / self.width
        t = 1.0 - (row + np.clip(fy, 0.0, 1.0)) / self.height
        direction = st_to_direction(np.stack([s, t], axis=-1))
        pdf = self._pdf_at(row, col, t)
        return np.concatenate([direction, pdf[:, None]], axis=1).astype(np.float32)

    def pdf(self, direction: np.ndarray) -> np.ndarray:
        st = direction_to_st(direction).astype(np.float64)
        col = np.clip((st[:, 0] % 1.0 * self.width).astype(np.int64), 0, self.width - 1)
        row = np.clip(((1.0 - st[:, 1]) * self.height).astype(np.int64), 0, self.height - 1)
        return self._pdf_at(row, col, st[:, 1]).astype(np.float32)

    def _pdf_at(self, row: np.ndarray, col: np.ndarray, t: np.ndarray) -> np.ndarray:
        sin_theta = np.cos(math.pi * (np.asarray(t, np.float64) - 0.5))
        p = self.texel_probability[row, col] * self.width * self.height
        return np.where(sin_theta > 1e-8, p / (2.0 * math.pi * math.pi * np.maximum(sin_theta, 1e-8)),
                        0.0)


class EnvironmentMapCache:
    """Environment maps by file, built once, failures warned once."""

    def __init__(self, textures: TextureCache):
        self.textures = textures
        self._maps: dict[str, EnvironmentMap | None] = {}

    def get(self, path: str, diagnostics: Diagnostics) -> EnvironmentMap | None:
        if path not in self._maps:
            texture = self.textures.get(path, "auto", diagnostics)
            self._maps[path] = EnvironmentMap(texture) if texture is not None else None
        return self._maps[path]
