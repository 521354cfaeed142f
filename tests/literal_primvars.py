"""A PrimvarSource (specialize/shading_points.py) over literal per-point
arrays, for tests that shade points without a baked mesh behind them."""
from __future__ import annotations

import numpy as np


class LiteralPrimvars:
    """Primvars given as arrays, one row per shading point, all valid; no
    screen-space derivatives; surface tangents only when ``tangents`` (the
    dPdu and dPdv arrays of ``tangent_varname``) are given."""

    def __init__(self, tangents=None, tangent_varname: str = "st", **values):
        self.values = {k: np.asarray(v, np.float32) for k, v in values.items()}
        self.tangents = tangents
        self.tangent_varname = tangent_varname

    def primvar(self, name, width):
        v = self.values.get(name)
        return None if v is None else (v, np.ones(len(v), bool))

    def primvar_derivative(self, name, width, axis):
        return None

    def surface_tangent(self, varname, axis):
        assert self.tangents is not None, "no normal maps in this test"
        assert varname == self.tangent_varname
        return np.asarray(self.tangents[axis], np.float32)
