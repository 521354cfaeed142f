"""Errors and warnings every part of Lightspeed reports in one vocabulary.

Bad input must produce one clear line that names the file, prim or attribute at
fault (docs/architecture.md section 3.1: "anything unsupported is reported once, by prim
path").  This module is the leaf of the dependency graph (`specialize/` imports
nothing of ours), so every other package can raise and collect through it.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field


class LightspeedError(Exception):
    """A failure the user can act on, located at a file, prim or attribute.

    `where` is the most specific location known: a file path, a prim path such
    as `/World/Floor`, or an attribute path such as
    `/World/Lights/Key.inputs:intensity`.  `str(error)` is the one-line message
    the CLI prints.
    """

    def __init__(self, message: str, where: str | None = None):
        self.message = message
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)


class InputError(LightspeedError):
    """The stage, a layer, an asset or an attribute value cannot be used."""


class UnsupportedError(LightspeedError):
    """The input is valid USD, but this renderer does not implement it."""


@dataclass(frozen=True)
class Warning_:
    """One reported problem that did not stop the work (a skipped prim, a
    missing texture replaced by its fallback, a clamped value)."""

    category: str
    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


@dataclass
class Diagnostics:
    """Collects warnings so each distinct problem is reported exactly once.

    The key is (category, where, message): a texture missing from ten
    materials is ten warnings, the same texture read by a million shading
    points is one.
    """

    warnings: list[Warning_] = field(default_factory=list)
    _seen: set = field(default_factory=set, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def warn(self, category: str, where: str, message: str) -> None:
        key = (category, where, message)
        with self._lock:
            if key in self._seen:
                return
            self._seen.add(key)
            self.warnings.append(Warning_(category, where, message))

    def extend(self, other: "Diagnostics") -> None:
        for w in other.warnings:
            self.warn(w.category, w.where, w.message)

    def by_category(self, category: str) -> list[Warning_]:
        return [w for w in self.warnings if w.category == category]

    def __len__(self) -> int:
        return len(self.warnings)
