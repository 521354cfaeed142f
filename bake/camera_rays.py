"""Visibility samples and the camera rays through them.

docs/architecture.md section 3.4, visibility samples: per pixel S x S stratified jittered
film positions, each with a time in the shutter and a lens position.  The time
and lens strata are permuted independently per pixel, so motion blur and depth
of field integrate like a film renderer's (every pixel sees every time
stratum, decorrelated from position) instead of as ghosted copies.  Sampling
is seeded and reproducible: the same resolution, S and seed always give the
same samples, which is what lets the bake reuse the reference render's
visibility exactly.

Times are carried as *time buckets*: the shutter is divided into
``len(Scene.motion_times)`` equal intervals, and a sample whose time stratum
falls in bucket b sees the geometry the scene sync sampled at
``motion_times[b]`` (see ray_tracer.py for why).

Camera model (UsdGeomCamera): the camera looks down its local -Z with +Y up;
apertures and focal length are in the same units (tenths of a scene unit), so
a film point at aperture coordinates (fx, fy) looks along (fx/f, fy/f, -1).
Depth of field uses a thin lens of radius ``(focalLength/10) / (2 fStop)``
focused on the plane ``z = -focusDistance``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Camera
from .vec3 import length3


@dataclass
class CameraSamples:
    """Visibility samples of a whole frame, grouped by pixel.

    Sample ``i`` belongs to pixel ``i // spp`` (row-major, row 0 at the top);
    ``film`` is its position in pixel units (x right, y down) over the image.
    """

    width: int
    height: int
    spp: int
    film: np.ndarray  # (N, 2) float64
    time_bucket: np.ndarray  # (N,) int64
    lens: np.ndarray  # (N, 2) float64, unit disk

    @property
    def count(self) -> int:
        return int(self.film.shape[0])

    @property
    def pixel(self) -> np.ndarray:
        return np.arange(self.count, dtype=np.int64) // self.spp


def _concentric_disk(u: np.ndarray) -> np.ndarray:
    """Shirley-Chiu concentric map from the unit square to the unit disk."""
    a = 2.0 * u[:, 0] - 1.0
    b = 2.0 * u[:, 1] - 1.0
    use_a = np.abs(a) > np.abs(b)
    r = np.where(use_a, a, b)
    safe_a = np.where(a == 0, 1.0, a)
    safe_b = np.where(b == 0, 1.0, b)
    phi = np.where(use_a, (np.pi / 4) * (b / safe_a), (np.pi / 2) - (np.pi / 4) * (a / safe_b))
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def generate_camera_samples(width: int, height: int, samples: int, seed: int,
                            bucket_count: int) -> CameraSamples:
    """S x S stratified jittered samples per pixel with permuted time and lens
    strata; ``bucket_count`` time buckets partition the shutter."""
    if width <= 0 or height <= 0 or samples <= 0:
        raise ValueError("resolution and samples must be positive")
    spp = samples * samples
    pixels = width * height
    rng = np.random.Generator(np.random.PCG64(np.uint64(seed)))
    k = np.arange(spp)
    sx, sy = k % samples, k // samples
    jitter = rng.random((pixels, spp, 2))
    px = np.arange(pixels) % width
    py = np.arange(pixels) // width
    film = np.empty((pixels, spp, 2))
    film[..., 0] = px[:, None] + (sx[None, :] + jitter[..., 0]) / samples
    film[..., 1] = py[:, None] + (sy[None, :] + jitter[..., 1]) / samples
    # Independent per-pixel permutations of the S^2 strata for time and lens.
    time_stratum = np.argsort(rng.random((pixels, spp)), axis=1)
    lens_stratum = np.argsort(rng.random((pixels, spp)), axis=1)
    bucket = (time_stratum * bucket_count) // spp
    lens_jitter = rng.random((pixels, spp, 2))
    lens_u = np.stack([(lens_stratum % samples + lens_jitter[..., 0]) / samples,
                       (lens_stratum // samples + lens_jitter[..., 1]) / samples], axis=-1)
    lens = _concentric_disk(lens_u.reshape(-1, 2))
    return CameraSamples(width, height, spp, film.reshape(-1, 2),
                         bucket.reshape(-1).astype(np.int64), lens)


@dataclass
class CameraRays:
    """Rays in render space.  ``directions`` are unit vectors; ``origins``
    already sit on the near clipping plane and ``tmax`` reaches the far one.
    ``start`` is the distance from the eye to the origin along the ray."""

    origins: np.ndarray
    directions: np.ndarray
    tmax: np.ndarray
    start: np.ndarray


def camera_rays(camera: Camera, film: np.ndarray, lens: np.ndarray, bucket: np.ndarray,
                width: int, height: int, render_origin: np.ndarray,
                depth_of_field: bool = True) -> CameraRays:
    """Rays through film positions (pixel units) at the given lens positions
    and time buckets, in render space (world minus ``render_origin``)."""
    film = np.asarray(film, np.float64)
    ndc_x = 2.0 * film[:, 0] / width - 1.0
    ndc_y = 1.0 - 2.0 * film[:, 1] / height
    fx = ndc_x * camera.horizontal_aperture * 0.5 + camera.horizontal_aperture_offset
    fy = ndc_y * camera.vertical_aperture * 0.5 + camera.vertical_aperture_offset
    n = film.shape[0]
    if camera.projection == "orthographic":
        origin_cam = np.stack([fx * 0.1, fy * 0.1, np.zeros(n)], axis=-1)
        dir_cam = np.tile([0.0, 0.0, -1.0], (n, 1))
    else:
        dir_cam = np.stack([fx / camera.focal_length, fy / camera.focal_length, -np.ones(n)], axis=-1)
        origin_cam = np.zeros((n, 3))
        if depth_of_field and camera.f_stop > 0 and camera.focus_distance > 0:
            lens_radius = (camera.focal_length * 0.1) / (2.0 * camera.f_stop)
            focus = dir_cam * camera.focus_distance  # on the plane z = -focusDistance
            origin_cam = np.column_stack([np.asarray(lens, np.float64) * lens_radius, np.zeros(n)])
            dir_cam = focus - origin_cam
    length = length3(dir_cam)
    dir_cam = dir_cam / length[:, None]
    # Clipping planes are depths along -Z; convert to distances along the ray.
    dz = np.maximum(-dir_cam[:, 2], 1e-12)
    near, far = camera.clipping
    start = near / dz
    tmax = (far - near) / dz
    transforms = np.asarray(camera.transforms, np.float64)
    xf = transforms[np.minimum(np.asarray(bucket, np.int64), len(transforms) - 1)]
    origins = np.einsum("ni,nij->nj", origin_cam, xf[:, :3, :3]) + xf[:, 3, :3] - render_origin
    directions = np.einsum("ni,nij->nj", dir_cam, xf[:, :3, :3])
    directions /= length3(directions)[:, None]
    origins = origins + directions * start[:, None]
    return CameraRays(origins.astype(np.float32), directions.astype(np.float32),
                      tmax.astype(np.float32), start.astype(np.float32))


def project_to_film(camera: Camera, points: np.ndarray, bucket: int, width: int, height: int,
                    render_origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Film positions (pixel units, the inverse of `camera_rays` through the
    lens centre) and depths along the view axis of render-space ``points``,
    seen by the camera at time ``bucket``.  Depth is the distance in front of
    the camera (negative behind it)."""
    transforms = np.asarray(camera.transforms, np.float64)
    xf = transforms[min(int(bucket), len(transforms) - 1)].copy()
    xf[3, :3] -= render_origin
    world = np.column_stack([np.asarray(points, np.float64), np.ones(len(points))])
    local = world @ np.linalg.inv(xf)
    depth = -local[:, 2]
    if camera.projection == "orthographic":
        fx, fy = local[:, 0] * 10.0, local[:, 1] * 10.0
    else:
        safe = np.where(np.abs(depth) > 1e-12, depth, 1e-12)
        fx = local[:, 0] / safe * camera.focal_length
        fy = local[:, 1] / safe * camera.focal_length
    ndc_x = (fx - camera.horizontal_aperture_offset) / (camera.horizontal_aperture * 0.5)
    ndc_y = (fy - camera.vertical_aperture_offset) / (camera.vertical_aperture * 0.5)
    film = np.column_stack([(ndc_x + 1.0) * 0.5 * width, (1.0 - ndc_y) * 0.5 * height])
    return film, depth


def render_origin(camera: Camera) -> np.ndarray:
    """The camera position at the middle of the shutter: the origin of render
    space (camera-relative world space)."""
    transforms = np.asarray(camera.transforms, np.float64)
    return transforms[len(transforms) // 2, 3, :3].copy()
