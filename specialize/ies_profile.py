"""IES LM-63 photometric profiles for UsdLux `inputs:shaping:ies:file`.

Conventions (shared with the shading IR's light loop):

* The luminaire's nadir -- IES vertical angle 0 -- is the light's primary
  axis, local -Z (area lights emit along -Z).  Vertical angle 180 is +Z.
* IES horizontal angle 0 is local +X, increasing towards +Y (counter-
  clockwise seen from above, the LM-63 type C convention).
* theta_light is the angle between the emission direction and -Z; phi is
  atan2(y, x) in [0, 360) degrees.  A zero or NaN direction reads the nadir.
* `shaping:ies:angleScale` (UsdLux ShapingAPI): angleScale > 0 samples at
  theta / angleScale, 0 at theta, < 0 at (theta - pi) / -angleScale + pi.
* Output, without `normalize`: candela / max candela (the peak is 1).  With
  `normalize`: candela / (mean candela over the sphere), so the profile
  integrates to 4*pi over the sphere.  The mean is that of the profile as
  interpolated here, integrated exactly (see `_mean_candela`) and
  independent of angleScale.
* The profile is bilinear in (vertical, horizontal) angle and zero outside
  the vertical range the file covers (e.g. above the horizon for a 0..90
  profile).

Supported: LM-63-1986/1991/1995/2002/2019 headers, TILT=NONE, TILT=INCLUDE
and TILT=<file> (tilt factors describe lamp-output change with luminaire
tilt; like most renderers we ignore them, and an INCLUDE block is parsed
only to be skipped), photometric type C with horizontal symmetries: a single
angle (axial), 0..90 (quadrant), 0..180 (bilateral), 90..270 (bilateral
about the 90-270 plane) and 0..>180 (full; the circle is closed between the
last angle and 360).  Types A and B raise InputError.
"""

from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass, field

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError

__all__ = ["IesProfile", "IesProfileCache", "load_ies_profile", "parse_ies_profile"]

_SEPARATORS = re.compile(r"[\s,]+")


@dataclass
class IesProfile:
    """A luminaire's photometric web: luminous intensity (candela) sampled on
    a grid of vertical angles (from the nadir) and horizontal angles (around
    the axis), as measured by a goniophotometer.

    `candela[h, v]` is the intensity at `horizontal_angles[h]`,
    `vertical_angles[v]` (degrees) with the file's candela multiplier and
    ballast factors applied.  `symmetry` is how horizontal angles outside the
    measured range map into it: "axial", "quadrant", "bilateral",
    "bilateral-90-270" or "full".
    """

    path: str
    vertical_angles: np.ndarray
    horizontal_angles: np.ndarray
    candela: np.ndarray
    symmetry: str
    version: str = ""
    keywords: dict[str, str] = field(default_factory=dict)
    tilt: str = "NONE"

    def __post_init__(self) -> None:
        self.max_candela = float(self.candela.max(initial=0.0))
        self.mean_candela = _mean_candela(self)

    def candela_at(self, theta_deg: np.ndarray, phi_deg: np.ndarray) -> np.ndarray:
        """Interpolated candela at IES angles (degrees); 0 outside the vertical range."""
        theta = np.asarray(theta_deg, np.float64)
        phi = _fold_horizontal(np.mod(np.asarray(phi_deg, np.float64), 360.0), self.symmetry)
        va, ha, cd = self.vertical_angles, self.horizontal_angles, self.candela
        if self.symmetry == "full" and ha[-1] < 360.0:
            ha = np.append(ha, 360.0)
            cd = np.concatenate([cd, cd[:1]], axis=0)
        inside = (theta >= va[0]) & (theta <= va[-1])
        iv, fv = _segment(va, theta)
        if ha.size == 1:
            ih, fh = np.zeros(theta.shape, np.int64), np.zeros(theta.shape)
            cd = np.concatenate([cd, cd], axis=0)
        else:
            ih, fh = _segment(ha, phi)
        lo = cd[ih, iv] * (1.0 - fv) + cd[ih, iv + 1] * fv
        hi = cd[ih + 1, iv] * (1.0 - fv) + cd[ih + 1, iv + 1] * fv
        return np.where(inside, lo * (1.0 - fh) + hi * fh, 0.0)

    def evaluate(
        self, direction_local: np.ndarray, angle_scale: float = 0.0, normalize: bool = False
    ) -> np.ndarray:
        """Relative intensity towards each light-space direction (n, 3) -> (n,).

        See the module docstring for the axes, angleScale and scaling rules.
        """
        d = np.nan_to_num(np.asarray(direction_local, np.float64).reshape(-1, 3))
        # + 0.0 turns -0.0 into +0.0, so a zero vector reads the nadir, not the zenith.
        theta = np.arctan2(np.hypot(d[:, 0], d[:, 1]), -d[:, 2] + 0.0)  # from -Z, in [0, pi]
        phi = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        if angle_scale > 0:
            theta = theta / angle_scale
        elif angle_scale < 0:
            theta = (theta - np.pi) / -angle_scale + np.pi
        cd = self.candela_at(np.degrees(theta), phi)
        scale = self.mean_candela if normalize else self.max_candela
        if scale <= 0:
            return np.zeros(cd.shape, np.float32)
        return (cd / scale).astype(np.float32)


def _segment(nodes: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index i and fraction f with nodes[i] + f * (nodes[i+1] - nodes[i]) = x, clamped."""
    i = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, nodes.size - 2)
    f = np.clip((x - nodes[i]) / (nodes[i + 1] - nodes[i]), 0.0, 1.0)
    return i, f


def _fold_horizontal(phi: np.ndarray, symmetry: str) -> np.ndarray:
    """Map phi in [0, 360) into the measured horizontal range."""
    if symmetry == "quadrant":
        a = np.mod(phi, 180.0)
        return np.minimum(a, 180.0 - a)
    if symmetry == "bilateral":
        return np.where(phi > 180.0, 360.0 - phi, phi)
    if symmetry == "bilateral-90-270":
        return np.where(phi < 90.0, 180.0 - phi, np.where(phi > 270.0, 540.0 - phi, phi))
    return phi


def _mean_candela(p: IesProfile) -> float:
    """Mean of the interpolated profile over the sphere, integrated exactly.

    The profile is linear in phi between horizontal nodes, so its average
    over the circle at vertical node v is a trapezoid rule over the measured
    horizontal range (the symmetries map the circle uniformly onto it).
    Bilinear interpolation makes the phi-average g(theta) piecewise linear
    between vertical nodes, and the integral of a linear function times
    sin(theta) over a segment is closed-form.  mean = (2 pi / 4 pi) * sum.
    """
    ha, cd = p.horizontal_angles, p.candela
    if p.symmetry == "full" and ha[-1] < 360.0:
        ha = np.append(ha, 360.0)
        cd = np.concatenate([cd, cd[:1]], axis=0)
    if ha.size == 1:
        g = cd[0]
    else:
        widths = np.diff(ha)[:, None]
        g = (0.5 * (cd[1:] + cd[:-1]) * widths).sum(axis=0) / (ha[-1] - ha[0])
    a = np.radians(p.vertical_angles[:-1])
    b = np.radians(p.vertical_angles[1:])
    ga, gb = g[:-1], g[1:]
    integral = ga * (np.cos(a) - np.cos(b)) + (gb - ga) / (b - a) * (
        np.sin(b) - np.sin(a) - (b - a) * np.cos(b)
    )
    return float(0.5 * integral.sum())


class _Tokens:
    """Numbers after the TILT line, each with its 1-based line number."""

    def __init__(self, path: str, lines: list[str], start: int):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for lineno in range(start, len(lines)):
            self.items.extend(
                (tok, lineno + 1) for tok in _SEPARATORS.split(lines[lineno].strip()) if tok
            )
        self.pos = 0
        self.last_line = len(lines)

    def line(self) -> int:
        return self.items[self.pos][1] if self.pos < len(self.items) else self.last_line

    def number(self, what: str) -> float:
        if self.pos >= len(self.items):
            raise InputError(f"line {self.last_line}: file ends before {what}", where=self.path)
        tok, lineno = self.items[self.pos]
        try:
            value = float(tok)
        except ValueError:
            raise InputError(
                f"line {lineno}: expected a number for {what}, got {tok!r}", where=self.path
            ) from None
        if not np.isfinite(value):
            raise InputError(f"line {lineno}: {what} is not finite ({tok!r})", where=self.path)
        self.pos += 1
        return value

    def integer(self, what: str, minimum: int) -> int:
        lineno = self.line()
        value = self.number(what)
        if value != int(value) or value < minimum:
            raise InputError(
                f"line {lineno}: {what} must be an integer >= {minimum}, got {value:g}",
                where=self.path,
            )
        return int(value)

    def array(self, count: int, what: str) -> tuple[np.ndarray, list[int]]:
        lines = []
        values = []
        for i in range(count):
            lines.append(self.line())
            values.append(self.number(f"{what} ({i + 1} of {count})"))
        return np.array(values, np.float64), lines


def parse_ies_profile(text: str, path: str = "<string>") -> IesProfile:
    """Parse LM-63 text; `path` names the file in errors."""
    lines = text.splitlines()
    version = (
        lines[0].strip()
        if lines and lines[0].strip().upper().startswith(("IESNA", "IES:"))
        else "LM-63-1986"
    )
    keywords: dict[str, str] = {}
    last_key = None
    tilt_line = None
    for i, raw in enumerate(lines):
        line = raw.strip()
        if line.upper().startswith("TILT"):
            tilt_line = i
            break
        m = re.match(r"\[([^\]]+)\]\s*(.*)", line)
        if m:
            key, value = m.group(1).strip().upper(), m.group(2).strip()
            if key == "MORE" and last_key is not None:
                keywords[last_key] += "\n" + value
            else:
                keywords[key] = value
                last_key = key
    if tilt_line is None:
        raise InputError("not an IES LM-63 file: no TILT= line", where=path)
    tilt = lines[tilt_line].split("=", 1)[1].strip() if "=" in lines[tilt_line] else ""
    if not tilt:
        raise InputError(f"line {tilt_line + 1}: malformed TILT line", where=path)

    tokens = _Tokens(path, lines, tilt_line + 1)
    if tilt.upper() == "INCLUDE":
        # Lamp-to-luminaire geometry, then N tilt angles and N factors: skipped.
        tokens.number("the lamp-to-luminaire geometry")
        n_tilt = tokens.integer("the number of tilt angles", 0)
        tokens.array(2 * n_tilt, "tilt angles and factors")
        tilt = "INCLUDE"
    elif tilt.upper() == "NONE":
        tilt = "NONE"

    tokens.integer("the number of lamps", 0)
    tokens.number("lumens per lamp")
    mult_line = tokens.line()
    multiplier = tokens.number("the candela multiplier")
    n_vert = tokens.integer("the number of vertical angles", 2)
    n_horiz = tokens.integer("the number of horizontal angles", 1)
    type_line = tokens.line()
    ptype = tokens.number("the photometric type")
    tokens.integer("the units type", 0)
    for what in ("luminaire width", "luminaire length", "luminaire height"):
        tokens.number(what)
    ballast = tokens.number("the ballast factor")
    ballast_lamp = tokens.number("the ballast-lamp photometric factor")
    tokens.number("input watts")
    if ptype != 1:
        name = {2: "B", 3: "A"}.get(int(ptype) if ptype == int(ptype) else -1, f"{ptype:g}")
        raise InputError(
            f"line {type_line}: photometric type {name} is unsupported (only type C)", where=path
        )
    if multiplier < 0:
        raise InputError(
            f"line {mult_line}: negative candela multiplier {multiplier:g}", where=path
        )

    vert, vlines = tokens.array(n_vert, "vertical angles")
    horiz, hlines = tokens.array(n_horiz, "horizontal angles")
    cd_lines_start = tokens.line()
    cd, _ = tokens.array(n_vert * n_horiz, "candela values")
    for angles, alines, what in ((vert, vlines, "vertical"), (horiz, hlines, "horizontal")):
        bad = np.nonzero(np.diff(angles) <= 0)[0]
        if bad.size:
            raise InputError(f"line {alines[bad[0] + 1]}: {what} angles must increase", where=path)
    if vert[0] < 0 or vert[-1] > 180:
        raise InputError(
            f"line {vlines[0]}: vertical angles must lie in 0..180, got {vert[0]:g}..{vert[-1]:g}",
            where=path,
        )
    if np.any(cd < 0):
        raise InputError(f"line {cd_lines_start}: negative candela value", where=path)

    first, last = horiz[0], horiz[-1]
    if n_horiz == 1:
        symmetry = "axial"
    elif first == 0 and last == 90:
        symmetry = "quadrant"
    elif first == 0 and last == 180:
        symmetry = "bilateral"
    elif first == 90 and last == 270:
        symmetry = "bilateral-90-270"
    elif first == 0 and 180 < last <= 360:
        symmetry = "full"
    else:
        raise InputError(
            f"line {hlines[0]}: unsupported horizontal angle range {first:g}..{last:g} "
            "(expected 0, 0..90, 0..180, 90..270 or 0..360)",
            where=path,
        )
    candela = cd.reshape(n_horiz, n_vert) * (multiplier * ballast * ballast_lamp)
    return IesProfile(
        path=path,
        vertical_angles=vert,
        horizontal_angles=horiz,
        candela=candela,
        symmetry=symmetry,
        version=version,
        keywords=keywords,
        tilt=tilt,
    )


def load_ies_profile(path: str) -> IesProfile:
    """Read and parse an IES file; InputError(where=path) if missing or malformed."""
    try:
        with open(path, "rb") as fh:
            blob = fh.read()
    except FileNotFoundError:
        raise InputError("IES file not found", where=path) from None
    except OSError as exc:
        raise InputError(f"cannot open IES file: {exc.strerror or exc}", where=path) from None
    # LM-63 is ASCII; older files are often Latin-1 in their free text.
    return parse_ies_profile(blob.decode("latin-1"), path)


class IesProfileCache:
    """Parsed profiles keyed by (path, modification time).

    Failures are cached too and reported on every `get` to the caller's
    Diagnostics (one warning per path, category "missing-ies"); `get` then
    returns None and the light is left unshaped by IES.
    """

    def __init__(self) -> None:
        self._entries: dict[tuple, IesProfile | str] = {}
        self._lock = threading.Lock()

    def get(self, path: str, diagnostics: Diagnostics) -> IesProfile | None:
        try:
            mtime = os.stat(path).st_mtime_ns
        except OSError:
            mtime = None
        key = (path, mtime)
        with self._lock:
            entry = self._entries.get(key)
        if entry is None:
            try:
                entry = load_ies_profile(path)
            except InputError as exc:
                entry = exc.message
            with self._lock:
                for stale in [k for k in self._entries if k[0] == path]:
                    del self._entries[stale]
                self._entries[key] = entry
        if isinstance(entry, str):
            diagnostics.warn("missing-ies", path, f"{entry}; the light is not IES-shaped")
            return None
        return entry

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
