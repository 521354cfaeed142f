"""AOVs and their render buffers (HdAovDescriptor, HdRenderBuffer, docs/architecture.md 3.7).

A Hydra host asks for outputs by AOV name and binds each to a render buffer
it owns; the render pass writes the buffer and the host maps it to read the
pixels.  Lightspeed's AOVs: ``color`` (scene-linear RGBA, camera exposure
applied), ``depth`` (camera distance of each pixel's front sample), ``primId``
(0 = background), ``normal`` (world-space shading normal) and, per light,
``lightGroup:<light path>`` - that light's contribution alone - with
``lightGroup:unlit`` holding what no light adds (emission), so the light
groups sum to ``color`` (paper 5.3's per-light cache made visible).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightspeed.bake.atomic_files import atomic_write
from lightspeed.specialize.diagnostics import LightspeedError

COLOR, DEPTH, PRIM_ID, NORMAL = "color", "depth", "primId", "normal"
LIGHT_GROUP_PREFIX = "lightGroup:"
UNLIT_AOV = LIGHT_GROUP_PREFIX + "unlit"


@dataclass(frozen=True)
class AovDescriptor:
    """What an AOV holds (HdAovDescriptor): a format and the clear value."""

    format: str  # "float32Vec4", "float32Vec3", "float32", "int32"
    clear_value: Any
    multi_sampled: bool = False

    @property
    def components(self) -> int:
        return {"float32Vec4": 4, "float32Vec3": 3}.get(self.format, 1)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.int32 if self.format == "int32" else np.float32)


DEFAULT_AOVS = {
    COLOR: AovDescriptor("float32Vec4", (0.0, 0.0, 0.0, 0.0)),
    DEPTH: AovDescriptor("float32", np.inf),
    PRIM_ID: AovDescriptor("int32", 0),
    NORMAL: AovDescriptor("float32Vec3", (0.0, 0.0, 0.0)),
}
LIGHT_GROUP_AOV = AovDescriptor("float32Vec4", (0.0, 0.0, 0.0, 0.0))


def light_group_aov(light_path: str) -> str:
    return LIGHT_GROUP_PREFIX + light_path


class RenderBuffer:
    """One AOV's pixels (HdRenderBuffer): allocated by the host with its
    size and format, written by the render pass, read through `map` /
    `unmap` (a mapped buffer is not written: a host reading it never sees a
    half-updated image) or `resolve` to a copy, and written to EXR."""

    def __init__(self, name: str = "") -> None:
        self.name = name
        self.width = self.height = 0
        self.descriptor: AovDescriptor | None = None
        self._pixels = np.zeros((0, 0), np.float32)
        self._mapped = 0
        self.converged = False
        self.level: str | None = None

    def allocate(self, width: int, height: int, descriptor: AovDescriptor) -> None:
        if width <= 0 or height <= 0:
            raise LightspeedError(f"render buffer {self.name}: size {width}x{height} is empty")
        self.width, self.height, self.descriptor = int(width), int(height), descriptor
        shape = (self.height, self.width, descriptor.components)
        self._pixels = np.empty(shape, descriptor.dtype)
        self._pixels[...] = descriptor.clear_value
        self.converged = False

    @property
    def allocated(self) -> bool:
        return self.descriptor is not None

    def map(self) -> np.ndarray:
        """The pixels, (height, width, components), read-only until `unmap`."""
        self._mapped += 1
        view = self._pixels.view()
        view.flags.writeable = False
        return view

    def unmap(self) -> None:
        if self._mapped == 0:
            raise LightspeedError(f"render buffer {self.name}: unmap without map")
        self._mapped -= 1

    @property
    def is_mapped(self) -> bool:
        return self._mapped > 0

    def resolve(self) -> np.ndarray:
        """A copy of the pixels."""
        return self._pixels.copy()

    def write(self, pixels: np.ndarray, level: str, converged: bool) -> bool:
        """Store a new image (the render pass); False while mapped."""
        if self.is_mapped:
            return False
        pixels = np.asarray(pixels)
        if pixels.ndim == 2:
            pixels = pixels[..., None]
        if pixels.shape[:2] != (self.height, self.width):
            raise LightspeedError(
                f"render buffer {self.name}: allocated {self.width}x{self.height}, the bake "
                f"renders {pixels.shape[1]}x{pixels.shape[0]}")
        # No copy when the type matches: the preview hands over a new array
        # per image and the buffer only ever replaces it.
        self._pixels = np.asarray(pixels[..., :self.descriptor.components],
                                  self.descriptor.dtype)
        self.level, self.converged = level, converged
        return True

    def write_exr(self, path: str) -> str:
        """The buffer as a float EXR (int AOVs as UINT), written aside and
        renamed into place."""
        import OpenEXR

        names = {1: ["Y"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}[self.descriptor.components]
        from lightspeed.bake.image_output import report_non_finite

        pixels = self._pixels
        # No NaN/Inf written silently (depth's +Inf means nothing was hit).
        report_non_finite(pixels, self.name, path, None, inf_allowed=self.name == DEPTH)
        if self.descriptor.dtype == np.int32:
            pixels = np.maximum(pixels, 0).astype(np.uint32)
        channels = {n: np.ascontiguousarray(pixels[..., i]) for i, n in enumerate(names)}
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        def write(temp: str) -> None:
            with OpenEXR.File(header, channels) as f:
                f.write(temp)

        atomic_write(path, write, what=f"the {self.name} AOV")
        return path
