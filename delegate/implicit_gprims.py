"""Tessellation of UsdGeom's implicit surfaces into triangle meshes.

Sphere, Cube, Cylinder, Cone, Capsule, Plane and the two-radius Cylinder_1 /
Capsule_1 are described by a few numbers instead of points.  Hydra turns
them into meshes with GeomUtil's mesh generators; usd-core does not ship
GeomUtil, so this module does the same in object space: fine enough for smooth
silhouettes, with analytic normals that are smooth where the surface is and
split where it has an edge (cube faces, cylinder and cone caps), and an ``st``
parameterisation.  The result flows through the ordinary mesh path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pxr import Usd

from lightspeed.specialize.diagnostics import InputError

IMPLICIT_TYPES = frozenset(
    {"Sphere", "Cube", "Cylinder", "Cylinder_1", "Cone", "Capsule", "Capsule_1", "Plane"}
)

# Tessellation density: 64 segments around keeps a sphere's silhouette within
# about 0.1 % of its radius, smooth at preview resolutions.
AROUND = 64
SPHERE_RINGS = 32
CAPSULE_CAP_RINGS = 16


@dataclass(frozen=True)
class ImplicitSurface:
    """An implicit gprim (UsdGeomSphere, UsdGeomCube, ...) tessellated into
    object-space triangles, with analytic per-vertex normals and ``st``."""

    points: np.ndarray  # (V, 3) float64
    triangles: np.ndarray  # (T, 3), counter-clockwise about the outward normal
    normals: np.ndarray  # (V, 3) unit, outward
    st: np.ndarray  # (V, 2)


def tessellate(prim: Usd.Prim, time: float) -> ImplicitSurface:
    """Tessellate the implicit gprim ``prim`` with its attributes at ``time``.

    Raises `InputError` naming the attribute for a negative or non-finite
    size.  The caller owns ``orientation`` (it re-winds and flips normals for
    ``leftHanded`` like any mesh).
    """
    kind = prim.GetTypeName()
    get = _AttributeReader(prim, time)
    if kind == "Sphere":
        surface = _sphere(get.length("radius"))
    elif kind == "Cube":
        surface = _cube(get.length("size"))
    elif kind == "Cylinder":
        radius = get.length("radius")
        surface = _along(_frustum(radius, radius, get.length("height")), get.axis())
    elif kind == "Cylinder_1":
        surface = _along(
            _frustum(get.length("radiusBottom"), get.length("radiusTop"), get.length("height")),
            get.axis(),
        )
    elif kind == "Cone":
        surface = _along(_frustum(get.length("radius"), 0.0, get.length("height")), get.axis())
    elif kind == "Capsule":
        radius = get.length("radius")
        surface = _along(_capsule(radius, radius, get.length("height")), get.axis())
    elif kind == "Capsule_1":
        surface = _along(
            _capsule(get.length("radiusBottom"), get.length("radiusTop"), get.length("height")),
            get.axis(),
        )
    elif kind == "Plane":
        surface = _plane(get.length("width"), get.length("length"), get.axis())
    else:
        raise ValueError(f"{kind} is not an implicit gprim")
    return surface


class _AttributeReader:
    """Reads and validates the few attributes an implicit gprim has."""

    def __init__(self, prim: Usd.Prim, time: float):
        self.prim = prim
        self.time = Usd.TimeCode(time)

    def length(self, name: str) -> float:
        attr = self.prim.GetAttribute(name)
        value = float(attr.Get(self.time))
        where = f"{self.prim.GetPath()}.{name}"
        if not math.isfinite(value):
            raise InputError(f"{name} is not finite ({value})", where=where)
        if value < 0:
            raise InputError(f"{name} must not be negative ({value})", where=where)
        return value

    def axis(self) -> str:
        axis = str(self.prim.GetAttribute("axis").Get(self.time))
        if axis not in ("X", "Y", "Z"):
            raise InputError(
                f"axis must be X, Y or Z (got {axis!r})", where=f"{self.prim.GetPath()}.axis"
            )
        return axis


def _lathe(
    r: np.ndarray, z: np.ndarray, nr: np.ndarray, nz: np.ndarray, v: np.ndarray
) -> ImplicitSurface:
    """Revolve a profile (r, z) with profile normals (nr, nz) about +Z.

    The profile runs from the bottom of the surface to the top; with ``u``
    increasing counter-clockwise seen from +Z, (u, v) quads then face outward.
    The seam column is duplicated so ``st`` is continuous; triangles that
    collapse on the axis (poles, apexes) are dropped.
    """
    rings = r.shape[0]
    u = np.linspace(0.0, 1.0, AROUND + 1)
    phi = 2.0 * np.pi * u
    cos, sin = np.cos(phi)[None, :], np.sin(phi)[None, :]
    points = np.stack(
        [r[:, None] * cos, r[:, None] * sin, np.broadcast_to(z[:, None], (rings, AROUND + 1))],
        axis=-1,
    ).reshape(-1, 3)
    normals = np.stack(
        [nr[:, None] * cos, nr[:, None] * sin, np.broadcast_to(nz[:, None], (rings, AROUND + 1))],
        axis=-1,
    ).reshape(-1, 3)
    st = np.stack(np.broadcast_arrays(u[None, :], v[:, None]), axis=-1).reshape(-1, 2)

    j, i = np.meshgrid(np.arange(rings - 1), np.arange(AROUND), indexing="ij")
    a = (j * (AROUND + 1) + i).reshape(-1)
    b, c = a + 1, a + AROUND + 1
    d = c + 1
    triangles = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return _drop_collapsed(ImplicitSurface(points, triangles, normals, st))


def _join(*parts: ImplicitSurface) -> ImplicitSurface:
    offsets = np.cumsum([0] + [p.points.shape[0] for p in parts[:-1]])
    return ImplicitSurface(
        points=np.concatenate([p.points for p in parts]),
        triangles=np.concatenate([p.triangles + o for p, o in zip(parts, offsets, strict=True)]),
        normals=np.concatenate([p.normals for p in parts]),
        st=np.concatenate([p.st for p in parts]),
    )


def _drop_collapsed(surface: ImplicitSurface) -> ImplicitSurface:
    p = surface.points[surface.triangles]
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    scale = max(float(np.abs(surface.points).max(initial=0.0)), 1e-300)
    keep = area2 > 1e-12 * scale * scale
    return ImplicitSurface(surface.points, surface.triangles[keep], surface.normals, surface.st)


def _sphere(radius: float) -> ImplicitSurface:
    polar = np.linspace(0.0, np.pi, SPHERE_RINGS + 1)  # from the -Z pole up
    nr, nz = np.sin(polar), -np.cos(polar)
    return _lathe(radius * nr, radius * nz, nr, nz, polar / np.pi)


def _frustum(radius_bottom: float, radius_top: float, height: float) -> ImplicitSurface:
    """A closed cylinder (equal radii), cone (top radius 0) or frustum along Z."""
    half = height / 2.0
    slant = math.hypot(height, radius_bottom - radius_top)
    side_nr, side_nz = (
        (height / slant, (radius_bottom - radius_top) / slant) if slant > 0 else (1.0, 0.0)
    )
    parts = [
        _lathe(
            np.array([radius_bottom, radius_top]),
            np.array([-half, half]),
            np.full(2, side_nr),
            np.full(2, side_nz),
            np.array([0.0, 1.0]),
        ),
    ]
    if radius_bottom > 0:
        parts.append(
            _lathe(
                np.array([0.0, radius_bottom]),
                np.full(2, -half),
                np.zeros(2),
                np.full(2, -1.0),
                np.array([0.0, 1.0]),
            )
        )
    if radius_top > 0:
        parts.append(
            _lathe(
                np.array([radius_top, 0.0]),
                np.full(2, half),
                np.zeros(2),
                np.full(2, 1.0),
                np.array([0.0, 1.0]),
            )
        )
    return _join(*parts)


def _capsule(radius_bottom: float, radius_top: float, height: float) -> ImplicitSurface:
    """Two spherical caps joined by the cone tangent to both (C1 continuous).

    With the caps centred at -/+height/2, the side's outward profile normal
    (cos a, sin a) satisfies sin a = (radius_bottom - radius_top) / height.
    """
    half = height / 2.0
    if height > 0:
        alpha = math.asin(max(-1.0, min(1.0, (radius_bottom - radius_top) / height)))
    else:
        alpha = 0.0
    low = np.linspace(-np.pi / 2, alpha, CAPSULE_CAP_RINGS + 1)
    high = np.linspace(alpha, np.pi / 2, CAPSULE_CAP_RINGS + 1)
    psi = np.concatenate([low, high])
    radius = np.concatenate([np.full(low.shape, radius_bottom), np.full(high.shape, radius_top)])
    centre = np.concatenate([np.full(low.shape, -half), np.full(high.shape, half)])
    nr, nz = np.cos(psi), np.sin(psi)
    r, z = radius * nr, centre + radius * nz
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(r), np.diff(z)))])
    v = arc / arc[-1] if arc[-1] > 0 else np.linspace(0.0, 1.0, arc.shape[0])
    return _lathe(r, z, nr, nz, v)


def _cube(size: float) -> ImplicitSurface:
    half = size / 2.0
    parts = []
    eye = np.eye(3)
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = sign * eye[axis]
            u = eye[(axis + 1) % 3]
            v = np.cross(n, u)  # u x v = n: counter-clockwise about n
            corners = np.array([-u - v, u - v, u + v, -u + v])
            parts.append(
                ImplicitSurface(
                    points=(n + corners) * half,
                    triangles=np.array([[0, 1, 2], [0, 2, 3]]),
                    normals=np.repeat(n[None, :], 4, axis=0),
                    st=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
                )
            )
    return _join(*parts)


# Plane axes from the UsdGeomPlane schema table: (width direction, length
# direction) for each normal axis.
_PLANE_AXES = {"X": (2, 1), "Y": (0, 2), "Z": (0, 1)}


def _plane(width: float, length: float, axis: str) -> ImplicitSurface:
    eye = np.eye(3)
    n = eye["XYZ".index(axis)]
    w_axis, l_axis = _PLANE_AXES[axis]
    u, v = eye[w_axis] * width / 2.0, eye[l_axis] * length / 2.0
    points = np.array([-u - v, u - v, u + v, -u + v])
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    if np.dot(np.cross(u, v), n) < 0:
        triangles = triangles[:, [0, 2, 1]]
    return ImplicitSurface(
        points=points,
        triangles=triangles,
        normals=np.repeat(n[None, :], 4, axis=0),
        st=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
    )


# Cyclic permutations (determinant +1, so winding survives) taking the
# generator's +Z spine to the requested axis.
_AXIS_PERMUTATION = {"X": [2, 0, 1], "Y": [1, 2, 0], "Z": [0, 1, 2]}


def _along(surface: ImplicitSurface, axis: str) -> ImplicitSurface:
    order = _AXIS_PERMUTATION[axis]
    return ImplicitSurface(
        points=surface.points[:, order],
        triangles=surface.triangles,
        normals=surface.normals[:, order],
        st=surface.st,
    )
