"""Visibility samples are stratified in space, time and lens, permuted per
pixel, reproducible; the pixel filter reconstructs pixels from them."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from lightspeed.bake.camera_rays import camera_rays, generate_camera_samples
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.scene import Camera


@given(s=st.integers(1, 5), w=st.integers(1, 6), h=st.integers(1, 4), seed=st.integers(0, 99))
@settings(max_examples=30, deadline=None)
def test_each_pixel_has_one_sample_in_each_of_its_s_by_s_cells(s, w, h, seed):
    cs = generate_camera_samples(w, h, s, seed, bucket_count=s * s)
    film = cs.film.reshape(h * w, s * s, 2)
    pixel = np.stack([np.arange(w * h) % w, np.arange(w * h) // w], -1)[:, None, :]
    cell = np.floor((film - pixel) * s).astype(int)
    assert np.all((cell >= 0) & (cell < s))
    ids = cell[..., 1] * s + cell[..., 0]
    assert np.all(np.sort(ids, axis=1) == np.arange(s * s))


@given(s=st.integers(1, 5), seed=st.integers(0, 99))
@settings(max_examples=20, deadline=None)
def test_every_pixel_sees_every_time_bucket_once(s, seed):
    cs = generate_camera_samples(5, 3, s, seed, bucket_count=s * s)
    buckets = cs.time_bucket.reshape(15, s * s)
    assert np.all(np.sort(buckets, axis=1) == np.arange(s * s))


def test_fewer_time_buckets_than_samples_share_strata_evenly():
    cs = generate_camera_samples(4, 4, 4, 0, bucket_count=4)
    counts = np.stack([np.bincount(row, minlength=4) for row in cs.time_bucket.reshape(16, 16)])
    assert np.all(counts == 4)


def test_time_strata_are_permuted_differently_per_pixel():
    cs = generate_camera_samples(16, 16, 4, 0, bucket_count=16)
    orders = {tuple(row) for row in cs.time_bucket.reshape(256, 16)}
    assert len(orders) > 200  # not the same order (ghosted copies) everywhere


def test_lens_positions_fill_the_unit_disk_one_per_stratum():
    cs = generate_camera_samples(3, 3, 4, 1, bucket_count=1)
    r = np.linalg.norm(cs.lens, axis=1)
    assert np.all(r <= 1.0 + 1e-12)
    # The concentric map sends each square stratum to one disk region; the
    # samples' radii spread over the disk rather than clustering.
    assert r.min() < 0.4 and r.max() > 0.8


def test_same_seed_same_samples_other_seed_other_samples():
    a = generate_camera_samples(8, 4, 3, 42, 9)
    b = generate_camera_samples(8, 4, 3, 42, 9)
    c = generate_camera_samples(8, 4, 3, 43, 9)
    assert np.array_equal(a.film, b.film) and np.array_equal(a.time_bucket, b.time_bucket)
    assert np.array_equal(a.lens, b.lens)
    assert not np.array_equal(a.film, c.film)


def _camera(**kw) -> Camera:
    base = dict(path="/C", projection="perspective", transforms=np.eye(4)[None],
                focal_length=50.0, horizontal_aperture=36.0, vertical_aperture=24.0,
                horizontal_aperture_offset=0.0, vertical_aperture_offset=0.0,
                clipping=(0.1, 100.0), f_stop=0.0, focus_distance=5.0, shutter_open=0.0,
                shutter_close=0.0, exposure_scale=1.0)
    base.update(kw)
    return Camera(**base)


def test_pinhole_ray_through_the_image_corner_follows_the_aperture():
    cam = _camera()
    rays = camera_rays(cam, np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.zeros(1, int), 36, 24,
                       np.zeros(3))
    d = rays.directions[0]
    # Film corner (-18, +12) at focal length 50 looks along (-18/50, 12/50, -1).
    expected = np.array([-18 / 50, 12 / 50, -1.0])
    assert np.allclose(d, expected / np.linalg.norm(expected), atol=1e-6)
    # The ray starts on the near plane (depth 0.1 along -Z).
    assert rays.origins[0, 2] == pytest.approx(-0.1, rel=1e-5)
    assert rays.tmax[0] * -d[2] == pytest.approx(100.0 - 0.1, rel=1e-5)


def test_thin_lens_rays_converge_on_the_focus_plane():
    cam = _camera(f_stop=2.0, focus_distance=4.0)
    lens = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.6, 0.6]])
    film = np.tile([[10.0, 7.0]], (4, 1))
    rays = camera_rays(cam, film, lens, np.zeros(4, int), 36, 24, np.zeros(3))
    # Follow each ray back to its lens origin, then to depth -4: one point.
    origin = rays.origins - rays.directions * rays.start[:, None]
    t = (-4.0 - origin[:, 2]) / rays.directions[:, 2]
    hit = origin + rays.directions * t[:, None]
    assert np.allclose(hit, hit[0], atol=1e-5)
    radius = (50.0 * 0.1) / (2 * 2.0)
    assert np.linalg.norm(origin[1, :2]) == pytest.approx(radius, rel=1e-5)


@pytest.mark.parametrize("kind", ["box", "triangle", "gaussian"])
def test_filter_weights_vanish_at_the_edge_of_their_support(kind):
    f = PixelFilter(kind, 2.0)
    assert f.weight_1d(np.array([0.0]))[0] > 0
    assert f.weight_1d(np.array([1.0 + 1e-6]))[0] == 0.0
    if kind != "box":
        assert f.weight_1d(np.array([1.0]))[0] == pytest.approx(0.0, abs=1e-7)


def test_gaussian_filter_is_exp_of_distance_over_two_sigma_squared_minus_its_edge():
    f = PixelFilter("gaussian", 3.0)
    sigma, d = 0.5, 0.4
    expected = math.exp(-d * d / (2 * sigma * sigma)) - math.exp(-1.5 ** 2 / (2 * sigma * sigma))
    assert f.weight_1d(np.array([d]))[0] == pytest.approx(expected, rel=1e-6)


def test_box_filter_of_width_one_averages_each_pixels_own_samples():
    cs = generate_camera_samples(4, 3, 3, 5, 1)
    values = np.random.default_rng(0).random((cs.count, 2))
    image = PixelFilter("box", 1.0).resolve(cs.film, {"v": values}, 4, 3, cs.spp)["v"]
    assert np.allclose(image.reshape(12, 2), values.reshape(12, 9, 2).mean(axis=1), rtol=1e-6)


@pytest.mark.parametrize("kind,width", [("box", 1.0), ("triangle", 2.0), ("gaussian", 2.0),
                                        ("gaussian", 3.0), ("box", 2.5)])
def test_a_constant_is_reconstructed_exactly_by_every_filter(kind, width):
    cs = generate_camera_samples(6, 5, 2, 0, 1)
    image = PixelFilter(kind, width).resolve(cs.film, {"v": np.full((cs.count, 1), 0.25)},
                                             6, 5, cs.spp)["v"]
    assert np.allclose(image, 0.25, rtol=1e-6)


def test_dense_resolve_equals_the_scatter_over_filter_taps():
    cs = generate_camera_samples(5, 4, 2, 3, 1)
    values = np.random.default_rng(1).random(cs.count)
    f = PixelFilter("gaussian", 2.0)
    image = f.resolve(cs.film, {"v": values[:, None]}, 5, 4, cs.spp)["v"][..., 0]
    total, weight = np.zeros(20), np.zeros(20)
    for pixel, sample, w in f.taps(cs.film, 5, 4):
        np.add.at(total, pixel, w * values[sample])
        np.add.at(weight, pixel, w)
    assert np.allclose(image.ravel(), total / weight, rtol=1e-5)
