"""Dot products and lengths of arrays of 3-vectors (n, 3).

numpy reduces a length-3 trailing axis several times slower than it adds
three columns, and these run once per ray or hit on the renderer's hot paths.
"""
from __future__ import annotations

import numpy as np


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def length3(v: np.ndarray) -> np.ndarray:
    return np.sqrt(dot3(v, v))


def unit3(v: np.ndarray) -> np.ndarray:
    """v / |v|, and 0 for zero vectors."""
    length = length3(v)[..., None]
    return np.where(length > 0, v / np.where(length > 0, length, 1.0), 0.0).astype(v.dtype)
