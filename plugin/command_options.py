"""Option values and output helpers every command-line tool shares.

`lightspeed`'s commands and the benchmark tools (`preview_benchmark`,
`delegate_benchmark`, `editor_benchmark`, `first_image_benchmark`) parse the
same option kinds and print the same JSON; these are the one spelling of
each, so a tool never reaches into the CLI module for a private helper.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any


class Progress:
    """A one-line progress bar on stderr, only for interactive terminals."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self._last = ""

    def __call__(self, phase: str, fraction: float) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(round(width * max(0.0, min(1.0, fraction))))
        line = f"\r{phase:<11} [{'#' * filled}{'.' * (width - filled)}] {fraction * 100:5.1f}%"
        if line != self._last:
            sys.stderr.write(line)
            sys.stderr.flush()
            self._last = line

    def done(self) -> None:
        if self.enabled and self._last:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._last = ""


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 640x360, not {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive width and height, not {text!r}")
    return w, h


def parse_positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, not {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, not {text!r}")
    return value


def parse_positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, not {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, not {text!r}")
    return value


def json_default(value: Any):
    """`json.dumps`'s default for what the commands report: numpy scalars
    and arrays as numbers and lists, anything else as its text."""
    try:
        import numpy as np
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray):
            return value.tolist()
    except ImportError:  # pragma: no cover
        pass
    return str(value)


__all__ = ["Progress", "parse_resolution", "parse_positive_int", "parse_positive_float",
           "json_default"]
