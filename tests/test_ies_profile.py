"""IES LM-63 photometric profiles (specialize/ies_profile.py)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.ies_profile import IesProfileCache, load_ies_profile, parse_ies_profile


def ies_text(
    vert,
    horiz,
    candela,
    *,
    multiplier: float = 1.0,
    header: str | None = "IESNA:LM-63-2002",
    tilt: str = "NONE",
    ptype: int = 1,
    per_line: int = 6,
) -> str:
    """An LM-63 file; `candela[h][v]`, numbers wrapped `per_line` to a line."""
    lines = [header] if header else []
    lines += [
        "[TEST] lightspeed unit test",
        "[MANUFAC] nobody",
        "[MORE] really nobody",
        f"TILT={tilt}",
    ]
    if tilt == "INCLUDE":
        lines += ["1", "3", "0 45 90", "1.0 0.9 0.8"]
    lines.append(f"1 -1 {multiplier} {len(vert)} {len(horiz)} {ptype} 2 0.1 0.1 0.0")
    lines.append("1.0 1.0 100")
    for values in (list(vert), list(horiz), list(np.asarray(candela, float).ravel())):
        for i in range(0, len(values), per_line):
            lines.append(" ".join(f"{v:g}" for v in values[i : i + per_line]))
    return "\n".join(lines) + "\n"


def write_ies(tmp_path, name="p.ies", **kw) -> str:
    path = tmp_path / name
    path.write_text(ies_text(**kw))
    return str(path)


def direction(theta_deg, phi_deg) -> np.ndarray:
    """Light-space direction at IES angles: theta from -Z, phi from +X towards +Y."""
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.stack(
        np.broadcast_arrays(np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), -np.cos(t)), axis=-1
    )


def sphere_integral(profile, **kw) -> float:
    """Midpoint-rule integral of evaluate() over the sphere (solid angle)."""
    nt, nphi = 720, 360
    theta = (np.arange(nt) + 0.5) * 180.0 / nt
    phi = (np.arange(nphi) + 0.5) * 360.0 / nphi
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    values = profile.evaluate(direction(tt, pp).reshape(-1, 3), **kw).reshape(nt, nphi)
    d_omega = np.sin(np.radians(tt)) * np.radians(180.0 / nt) * np.radians(360.0 / nphi)
    return float((values * d_omega).sum())


AXIAL = dict(vert=[0, 45, 90, 135, 180], horiz=[0], candela=[[100, 80, 60, 40, 20]])


# ---------------------------------------------------------------------------
# evaluate: axes, interpolation, symmetries


def test_axial_profile_peaks_at_nadir_along_minus_z(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **AXIAL))
    assert prof.symmetry == "axial"
    np.testing.assert_allclose(
        prof.evaluate(np.array([[0, 0, -1.0], [0, 0, 1.0]])), [1.0, 0.2], atol=1e-6
    )


def test_axial_profile_depends_on_vertical_angle_only(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **AXIAL))
    got = prof.evaluate(direction(45.0, np.array([0.0, 37.0, 123.0, 270.0])))
    np.testing.assert_allclose(got, 0.8, atol=1e-6)


def test_vertical_angles_interpolate_linearly(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **AXIAL))
    np.testing.assert_allclose(
        prof.evaluate(direction(np.array([22.5, 100.0]), 0.0)),
        [0.9, 0.6 - 0.2 * 10 / 45],
        atol=1e-6,
    )


def test_directions_need_not_be_normalised(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **AXIAL))
    np.testing.assert_allclose(prof.evaluate(5.0 * direction(22.5, 10.0)), 0.9, atol=1e-6)


def test_profile_is_zero_outside_its_vertical_range(tmp_path):
    prof = load_ies_profile(
        write_ies(tmp_path, vert=[0, 45, 90], horiz=[0], candela=[[100, 50, 10]])
    )
    got = prof.evaluate(direction(np.array([90.0, 91.0, 180.0]), 0.0))
    np.testing.assert_allclose(got, [0.1, 0.0, 0.0], atol=1e-6)


def test_upper_hemisphere_profile_is_zero_below_the_horizon(tmp_path):
    prof = load_ies_profile(
        write_ies(tmp_path, vert=[90, 135, 180], horiz=[0], candela=[[10, 50, 100]])
    )
    np.testing.assert_allclose(
        prof.evaluate(direction(np.array([0.0, 89.0, 135.0, 180.0]), 0.0)),
        [0, 0, 0.5, 1],
        atol=1e-6,
    )


QUADRANT = dict(vert=[0, 45, 90], horiz=[0, 90], candela=[[100, 50, 0], [100, 10, 0]])


@pytest.mark.parametrize(
    "phi, expected",
    [
        (0, 0.5),
        (90, 0.1),
        (45, 0.3),
        (30, 0.5 - 0.4 / 3),
        (135, 0.3),
        (180, 0.5),
        (210, 0.5 - 0.4 / 3),
        (270, 0.1),
        (330, 0.5 - 0.4 / 3),
    ],
)
def test_quadrant_symmetric_profile_mirrors_both_planes(tmp_path, phi, expected):
    prof = load_ies_profile(write_ies(tmp_path, **QUADRANT))
    assert prof.symmetry == "quadrant"
    assert prof.evaluate(direction(45.0, float(phi)))[0] == pytest.approx(expected, abs=1e-6)


BILATERAL = dict(vert=[0, 90], horiz=[0, 90, 180], candela=[[100, 40], [100, 20], [100, 80]])


@pytest.mark.parametrize(
    "phi, expected", [(0, 0.4), (90, 0.2), (180, 0.8), (135, 0.5), (270, 0.2), (225, 0.5)]
)
def test_bilateral_profile_mirrors_the_0_180_plane(tmp_path, phi, expected):
    prof = load_ies_profile(write_ies(tmp_path, **BILATERAL))
    assert prof.symmetry == "bilateral"
    assert prof.evaluate(direction(90.0, float(phi)))[0] == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(
    "phi, expected", [(90, 0.4), (180, 0.2), (270, 0.8), (0, 0.2), (45, 0.3), (315, 0.5)]
)
def test_bilateral_90_270_profile_mirrors_the_90_270_plane(tmp_path, phi, expected):
    prof = load_ies_profile(
        write_ies(
            tmp_path, vert=[0, 90], horiz=[90, 180, 270], candela=[[100, 40], [100, 20], [100, 80]]
        )
    )
    assert prof.symmetry == "bilateral-90-270"
    assert prof.evaluate(direction(90.0, float(phi)))[0] == pytest.approx(expected, abs=1e-6)


FULL = dict(
    vert=[0, 90],
    horiz=[0, 90, 180, 270, 360],
    candela=[[100, 10], [100, 20], [100, 30], [100, 40], [100, 10]],
)


@pytest.mark.parametrize(
    "phi, expected", [(0, 0.1), (90, 0.2), (180, 0.3), (270, 0.4), (315, 0.25), (-45, 0.25)]
)
def test_full_profile_reads_each_horizontal_angle(tmp_path, phi, expected):
    prof = load_ies_profile(write_ies(tmp_path, **FULL))
    assert prof.symmetry == "full"
    assert prof.evaluate(direction(90.0, float(phi)))[0] == pytest.approx(expected, abs=1e-6)


def test_full_profile_ending_before_360_closes_the_circle(tmp_path):
    prof = load_ies_profile(
        write_ies(
            tmp_path,
            vert=[0, 90],
            horiz=[0, 90, 180, 270],
            candela=[[100, 10], [100, 20], [100, 30], [100, 40]],
        )
    )
    assert prof.evaluate(direction(90.0, 315.0))[0] == pytest.approx(0.25, abs=1e-6)


def test_horizontal_angle_0_is_plus_x_and_90_is_plus_y(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **FULL))
    got = prof.evaluate(np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]]))
    np.testing.assert_allclose(got, [0.1, 0.2, 0.3, 0.4], atol=1e-6)


def test_bilinear_in_vertical_and_horizontal_angle(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **FULL))
    # Half-way to the horizon between phi 0 (0.1 at 90) and 90 (0.2 at 90); 1.0 at nadir.
    assert prof.evaluate(direction(45.0, 45.0))[0] == pytest.approx(
        0.5 * 1.0 + 0.5 * 0.15, abs=1e-6
    )


def test_evaluate_is_vectorized_float32_and_never_nan(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, **QUADRANT))
    d = np.array([[0, 0, 0], [np.nan, 0, 0], [0, 0, -2.0]])
    got = prof.evaluate(d)
    assert got.shape == (3,) and got.dtype == np.float32
    np.testing.assert_allclose(got, 1.0)  # zero and NaN directions read the nadir


# ---------------------------------------------------------------------------
# angleScale and normalisation


@pytest.mark.parametrize(
    "angle_scale, theta_light, theta_ies",
    [
        (0.5, 22.5, 45.0),
        (2.0, 90.0, 45.0),
        (1.0, 100.0, 100.0),
        (-0.5, 157.5, 135.0),
        (-2.0, 90.0, 135.0),
    ],
)
def test_angle_scale_maps_theta_as_the_schema_says(tmp_path, angle_scale, theta_light, theta_ies):
    prof = load_ies_profile(write_ies(tmp_path, **AXIAL))
    expected = prof.evaluate(direction(theta_ies, 0.0))[0]
    assert prof.evaluate(direction(theta_light, 0.0), angle_scale=angle_scale)[0] == pytest.approx(
        expected, abs=1e-6
    )


def test_angle_scale_pushing_theta_past_the_profile_gives_zero(tmp_path):
    prof = load_ies_profile(
        write_ies(tmp_path, vert=[0, 45, 90], horiz=[0], candela=[[100, 50, 10]])
    )
    assert prof.evaluate(direction(60.0, 0.0), angle_scale=0.5)[0] == 0.0


def test_without_normalize_the_peak_is_one(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, multiplier=3.0, **FULL))
    assert prof.max_candela == pytest.approx(300.0)
    t, p = np.meshgrid(np.linspace(0, 180, 91), np.linspace(0, 360, 181), indexing="ij")
    assert prof.evaluate(direction(t, p).reshape(-1, 3)).max() == pytest.approx(1.0)


@pytest.mark.parametrize(
    "spec", [AXIAL, QUADRANT, BILATERAL, FULL], ids=["axial", "quadrant", "bilateral", "full"]
)
def test_normalized_profile_integrates_to_4pi_over_the_sphere(tmp_path, spec):
    prof = load_ies_profile(write_ies(tmp_path, **spec))
    assert sphere_integral(prof, normalize=True) == pytest.approx(4 * np.pi, rel=1e-4)


def test_normalized_isotropic_profile_is_one_everywhere(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, vert=[0, 90, 180], horiz=[0], candela=[[7, 7, 7]]))
    np.testing.assert_allclose(
        prof.evaluate(direction(np.array([0.0, 33.0, 180.0]), 0.0), normalize=True), 1.0, rtol=1e-6
    )


def test_candela_multiplier_does_not_change_the_shape(tmp_path):
    a = load_ies_profile(write_ies(tmp_path, "a.ies", multiplier=1.0, **QUADRANT))
    b = load_ies_profile(write_ies(tmp_path, "b.ies", multiplier=2.5, **QUADRANT))
    d = direction(np.array([0.0, 30.0, 60.0]), 20.0)
    np.testing.assert_allclose(a.evaluate(d), b.evaluate(d), rtol=1e-6)
    np.testing.assert_allclose(
        a.evaluate(d, normalize=True), b.evaluate(d, normalize=True), rtol=1e-6
    )
    assert b.max_candela == pytest.approx(2.5 * a.max_candela)


# ---------------------------------------------------------------------------
# parsing


@pytest.mark.parametrize(
    "header", [None, "IESNA91", "IESNA:LM-63-1995", "IESNA:LM-63-2002", "IES:LM-63-2019"]
)
def test_parses_every_lm63_revision_header(tmp_path, header):
    prof = load_ies_profile(write_ies(tmp_path, header=header, **AXIAL))
    assert prof.keywords["TEST"] == "lightspeed unit test"
    assert prof.keywords["MANUFAC"] == "nobody\nreally nobody"
    np.testing.assert_allclose(prof.candela, [[100, 80, 60, 40, 20]])


def test_numeric_block_may_spread_over_any_number_of_lines(tmp_path):
    one = load_ies_profile(write_ies(tmp_path, "one.ies", per_line=1, **FULL))
    many = load_ies_profile(write_ies(tmp_path, "many.ies", per_line=100, **FULL))
    np.testing.assert_array_equal(one.candela, many.candela)
    np.testing.assert_array_equal(one.horizontal_angles, [0, 90, 180, 270, 360])


def test_comma_separated_numbers_are_accepted():
    text = ies_text(**AXIAL).replace("100 80 60", "100,80, 60")
    np.testing.assert_allclose(parse_ies_profile(text).candela, [[100, 80, 60, 40, 20]])


def test_tilt_include_block_is_skipped(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, tilt="INCLUDE", **AXIAL))
    assert prof.tilt == "INCLUDE"
    np.testing.assert_allclose(prof.candela, [[100, 80, 60, 40, 20]])


def test_tilt_file_reference_is_accepted_and_ignored(tmp_path):
    prof = load_ies_profile(write_ies(tmp_path, tilt="lamp.tlt", **AXIAL))
    assert prof.tilt == "lamp.tlt"


@pytest.mark.parametrize("ptype, name", [(2, "B"), (3, "A")])
def test_photometric_types_a_and_b_are_unsupported(tmp_path, ptype, name):
    path = write_ies(tmp_path, ptype=ptype, **AXIAL)
    with pytest.raises(InputError, match=f"type {name} is unsupported") as info:
        load_ies_profile(path)
    assert info.value.where == path


def test_malformed_number_names_the_file_and_line(tmp_path):
    text = ies_text(per_line=1, **AXIAL).splitlines()
    text[12] = "abc"  # somewhere among the vertical angles
    path = tmp_path / "bad.ies"
    path.write_text("\n".join(text))
    with pytest.raises(InputError, match="line 13") as info:
        load_ies_profile(str(path))
    assert str(path) in str(info.value)


def test_truncated_candela_block_is_an_input_error(tmp_path):
    path = tmp_path / "short.ies"
    path.write_text(ies_text(**FULL).rsplit("\n", 3)[0])
    with pytest.raises(InputError, match="file ends before candela values"):
        load_ies_profile(str(path))


def test_missing_tilt_line_is_an_input_error(tmp_path):
    path = tmp_path / "nt.ies"
    path.write_text("IESNA:LM-63-2002\n[TEST] x\n1 2 3\n")
    with pytest.raises(InputError, match="no TILT"):
        load_ies_profile(str(path))


def test_decreasing_angles_are_an_input_error(tmp_path):
    path = write_ies(tmp_path, vert=[0, 90, 45], horiz=[0], candela=[[1, 2, 3]], per_line=1)
    with pytest.raises(InputError, match="vertical angles must increase"):
        load_ies_profile(path)


def test_unsupported_horizontal_range_is_an_input_error(tmp_path):
    path = write_ies(tmp_path, vert=[0, 90], horiz=[0, 45], candela=[[1, 2], [3, 4]])
    with pytest.raises(InputError, match="horizontal angle range 0..45"):
        load_ies_profile(path)


def test_missing_file_raises_input_error_naming_the_path(tmp_path):
    path = str(tmp_path / "none.ies")
    with pytest.raises(InputError) as info:
        load_ies_profile(path)
    assert info.value.where == path


# ---------------------------------------------------------------------------
# cache and dependency rule


def test_cache_warns_once_for_a_missing_profile_and_returns_none(tmp_path):
    cache = IesProfileCache()
    diag = Diagnostics()
    path = str(tmp_path / "none.ies")
    assert cache.get(path, diag) is None
    assert cache.get(path, diag) is None
    warnings = diag.by_category("missing-ies")
    assert len(warnings) == 1 and warnings[0].where == path


def test_cache_returns_the_same_profile_for_an_unchanged_file(tmp_path):
    path = write_ies(tmp_path, **AXIAL)
    cache = IesProfileCache()
    diag = Diagnostics()
    assert cache.get(path, diag) is cache.get(path, diag)
    assert len(diag) == 0


def test_module_does_not_import_pxr():
    code = "import sys, lightspeed.specialize.ies_profile\nassert not [m for m in sys.modules if m.startswith('pxr')]\n"
    subprocess.run([sys.executable, "-c", code], check=True)
