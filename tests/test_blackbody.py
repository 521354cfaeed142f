"""blackbody_rgb reproduces pxr.UsdLux.BlackbodyTemperatureAsRgb without pxr."""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest

from lightspeed.specialize import blackbody
from lightspeed.specialize.blackbody import blackbody_rgb

UsdLux = pytest.importorskip("pxr.UsdLux")


def _pxr(temps: np.ndarray) -> np.ndarray:
    return np.array([tuple(UsdLux.BlackbodyTemperatureAsRgb(float(t))) for t in temps])


def test_matches_pxr_over_dense_sweep_within_1e_3():
    temps = np.linspace(500.0, 40000.0, 40001)
    err = np.abs(blackbody_rgb(temps) - _pxr(temps)).max()
    assert err < 1e-3


def test_matches_pxr_at_table_knots_to_float32_precision():
    temps = np.arange(1000.0, 10001.0, 100.0)
    np.testing.assert_allclose(blackbody_rgb(temps), _pxr(temps), atol=1e-6)


def test_clamps_below_1000k_and_above_10000k():
    np.testing.assert_array_equal(blackbody_rgb(0.0), blackbody_rgb(1000.0))
    np.testing.assert_array_equal(blackbody_rgb(np.inf), blackbody_rgb(10000.0))
    np.testing.assert_array_equal(blackbody_rgb(1e9), blackbody_rgb(10000.0))


def test_scalar_gives_shape_3_and_arrays_keep_their_shape():
    assert blackbody_rgb(6500.0).shape == (3,)
    assert blackbody_rgb(np.full((4, 5), 3000.0)).shape == (4, 5, 3)


def test_result_has_unit_rec709_luminance():
    rgb = blackbody_rgb(np.linspace(1000.0, 10000.0, 901)).astype(np.float64)
    luma = rgb @ np.array([0.2126, 0.7152, 0.0722])
    np.testing.assert_allclose(luma, 1.0, atol=1e-3)


def test_finite_input_never_gives_nan_or_negative():
    rgb = blackbody_rgb(np.linspace(-1e6, 1e6, 10001))
    assert np.all(np.isfinite(rgb)) and np.all(rgb >= 0)


def test_module_does_not_import_pxr():
    tree = ast.parse(pathlib.Path(blackbody.__file__).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not any(name.split(".")[0] == "pxr" for name in names)
