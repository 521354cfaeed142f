"""Peak memory of a bake or a reference render, known before it is taken.

Both are numpy pipelines over whole frames, so their memory follows a few
counts that the settings and the scene fix before anything is allocated:

* ``N`` visibility samples, ``width x height x S^2``;
* ``H`` hits, estimated as ``N x layers`` with ``layers = 1 + t``, ``t`` the
  share of meshes that may be transparent (opacity connected or below 1, or
  a ``displayOpacity`` below 1): nothing says how much of the frame a mesh
  covers, so each is taken to cover an equal share;
* filter taps, ``N x w^2`` for a pixel filter ``w`` pixels wide (a sample
  reaches ``w`` pixel centres along each axis, on average);
* ``E`` indirect-framebuffer entries: ``H x w^2`` before coalescing and
  ``min(that, pixels x (w + 1)^2 x layers x cells)`` after, ``cells`` being
  the shading cells per pixel, ``clamp(1 / rate^2, 1, S^2)``; depth of field
  or a moving camera scatter a pixel's samples over cells, so then nothing
  coalesces, and moving meshes keep their share uncoalesced;
* shading lanes: the reference render shades hits in batches of
  ``SHADING_BATCH``, each batch evaluating every sampled light ``K`` times
  (``--light-samples``) at once: ``min(H, batch) x K_eff`` lanes, ``K_eff``
  being ``K`` when any light is sampled (all but point-like spheres and
  distant lights of angle 0) and 1 otherwise;
* the scene: ``T`` triangles in BVHs and render-space copies, and one more
  BVH of the moving meshes' triangles per motion time ``M``.

The peak is a constant, plus the scene, plus the largest phase (bytes)::

    24 MiB + 100 T_static + 30 T_moving M
      + max(visibility  = 360 N + 160 H,
            framebuffer = 50 N + 260 H + 15 N w^2 + 100 E          (the bake)
            shading     = 150 N + 50 H + 65 N L + 250 lanes)       (the render)

``L`` is the number of lights (the render keeps a colour per sample for
each light alone, all of them and none).  Visibility - camera samples,
rays, the tracing loop's temporaries - peaks first; what it leaves
allocated, or in the allocator's free lists, is where the later phases
start from.

The coefficients are bytes per item measured on this machine (CPython
3.11, numpy 2, embreex, x86-64): the per-phase peak RSS over the synced
scene (``VmHWM``, reset between phases) of 37 bakes and renders - an opaque
quad from 128x128 to 512x512 at S = 1 to 4 (65 k to 2.4 M samples), the
bake tests' oracle shot (transparent panes, depth of field, motion blur)
and the demo at 160x90 to 320x192 with filter widths 2 to 8, shading rates
0.25 and 1, 1 to 32 lights, 4 to 256 light samples, and grids of 0.5 and
2 M triangles, static and moving at 8 and 32 motion times - fitted by
non-negative least squares on the relative error, one fit per phase, and
rounded.  Over those runs the estimate is 0.86x to 1.6x the measured peak
(1.8x for the 0.5 M-triangle grid, whose BVH came out smaller than the 2 M
one's per triangle); `tests/test_resource_limits.py` holds real bakes and
renders to a factor of two (``VmHWM`` of subprocesses).

`machine_memory` says what this process may still take: the kernel's
``MemAvailable``, lowered by the cgroup's limit or ``ulimit -v`` where one
binds.  `check_bake_memory`, `check_render_memory` and
`check_cpu_preview_memory` refuse, with a `MemoryLimitError`, an estimate
above that - naming the setting that drives it.
"""
from __future__ import annotations

import os
import re
import resource
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from lightspeed.specialize.diagnostics import LightspeedError

from .scene import Scene
from .scene_requirements import may_be_transparent
from .shot_setup import SamplingSettings

if TYPE_CHECKING:  # the bake imports this module
    from .bake_pipeline import BakeContext
    from .shot_bake import BakeSettings

MIB = 1 << 20
GIB = 1 << 30

BASE_BYTES = 24 * MIB  # modules and buffers a first bake or render loads
SCENE_BYTES_PER_TRIANGLE = 100  # BVH nodes, render-space points, shadow geometry
SCENE_BYTES_PER_MOVING_TRIANGLE_TIME = 30  # one more BVH per motion time
VISIBILITY_BYTES_PER_SAMPLE = 360  # film, time and lens strata, camera rays and their temporaries
VISIBILITY_BYTES_PER_HIT = 160  # a hit-list row and the tracing loop's temporaries
FRAMEBUFFER_BYTES_PER_SAMPLE = 50  # samples and rays, kept for the framebuffer
FRAMEBUFFER_BYTES_PER_HIT = 260  # hit lists, shading-sample ids, per-hit weights
FRAMEBUFFER_BYTES_PER_TAP = 15  # (pixel, sample, weight) per filter tap
FRAMEBUFFER_BYTES_PER_ENTRY = 100  # keys and weights, the coalescing sort, the CSR order
SHADING_BYTES_PER_SAMPLE = 150  # samples, rays and hit lists kept while shading
SHADING_BYTES_PER_HIT = 50
SHADING_BYTES_PER_SAMPLE_LIGHT = 65  # a colour per light configuration, the resolve's columns
SHADING_BYTES_PER_LANE = 250  # one light sample of one hit: globals, light program values
COLOR_BYTES = 12  # an RGB float32 per shading sample and light configuration

# The sampling options' defaults: a setting's ratio to its default says which
# one drives an estimate (README: 640x360, S = 4, K = 4, filter width 2).
DEFAULT_PIXELS = 640 * 360
DEFAULT_SAMPLES = 4
DEFAULT_LIGHT_SAMPLES = 4
DEFAULT_FILTER_WIDTH = 2.0
DEFAULT_MOTION_TIMES = 16


class MemoryLimitError(LightspeedError):
    """A bake or render refused because its estimated peak memory exceeds
    what the machine has available; ``needed`` and ``available`` in bytes,
    ``setting`` the option that drives the estimate (``--res 20000x20000``)."""

    def __init__(self, message: str, setting: str, needed: int, available: int):
        super().__init__(message)
        self.setting = setting
        self.needed = needed
        self.available = available


@dataclass(frozen=True)
class MachineMemory:
    """Memory as this process sees it, in bytes: ``total`` of the machine
    (or of its cgroup, when that is smaller), ``available`` to allocate now,
    and ``limit`` - what lowers ``available`` below the kernel's
    MemAvailable ("ulimit -v", "cgroup") or None."""

    total: int
    available: int
    limit: str | None = None


@dataclass(frozen=True)
class Term:
    """One addend of an estimate: its bytes and the settings that scale it."""

    bytes: int
    drivers: tuple[str, ...]


@dataclass
class MemoryEstimate:
    """The estimated peak of one job: ``phases`` (name -> terms) of which
    the largest, plus the constant and the scene, is the peak; ``labels``
    spells each driver as the user set it (``--samples 1000``)."""

    what: str
    base: list[Term]
    phases: dict[str, list[Term]]
    labels: dict[str, str]
    excess: dict[str, float] = field(default_factory=dict)

    def phase_bytes(self, name: str) -> int:
        return sum(t.bytes for t in self.phases[name])

    @property
    def peak_phase(self) -> str:
        return max(self.phases, key=self.phase_bytes)

    @property
    def peak(self) -> int:
        return sum(t.bytes for t in self.base) + self.phase_bytes(self.peak_phase)

    def driver(self) -> str:
        """The setting most responsible for the peak: of the largest term,
        the driver furthest above its default."""
        terms = self.base + self.phases[self.peak_phase]
        largest = max(terms, key=lambda t: t.bytes)
        # A setting at or below its default drives nothing: then the term's
        # first driver (the resolution, for what scales with the samples).
        return max(largest.drivers, key=lambda d: max(self.excess.get(d, 0.0) - 1.0, 0.0))

    def setting(self) -> str:
        return self.labels[self.driver()]


# ------------------------------------------------------------------ counts

@dataclass(frozen=True)
class _Counts:
    """The sizes the model multiplies, from the settings and the scene."""

    width: int
    height: int
    samples: int
    layers: float
    filter_width: float
    uncoalesced: float
    light_samples: int
    lights: int
    static_triangles: int
    moving_triangles: int
    motion_times: int

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def visibility_samples(self) -> int:
        return self.pixels * self.samples * self.samples

    @property
    def hits(self) -> float:
        return self.visibility_samples * self.layers

    @property
    def taps(self) -> float:
        return self.visibility_samples * self.filter_width ** 2

    def entries(self, shading_rate: float) -> float:
        before = self.hits * self.filter_width ** 2
        cells = min(float(self.samples ** 2), max(1.0, 1.0 / shading_rate ** 2))
        after = min(before, self.pixels * (self.filter_width + 1.0) ** 2 * self.layers * cells)
        return after + self.uncoalesced * (before - after)


def _counts(scene: Scene, settings: SamplingSettings) -> _Counts:
    width, height = settings.resolution or scene.render_settings.resolution
    camera = scene.camera
    dof = (settings.depth_of_field and not scene.render_settings.disable_depth_of_field
           and camera.projection != "orthographic" and camera.f_stop > 0
           and camera.focus_distance > 0)
    moving = [m for m in scene.meshes if m.moving]
    meshes = max(len(scene.meshes), 1)
    # Nothing says how much of the frame a mesh covers: each is taken to
    # cover an equal share, so a glass pane among twelve meshes adds a
    # twelfth of a layer, and a moving one un-coalesces a twelfth.
    transparent = sum(may_be_transparent(m, scene.materials.get(m.material_path or ""))
                      for m in scene.meshes) / meshes
    blurred = len(scene.motion_times) > 1 and camera.moving
    uncoalesced = 1.0 if dof or blurred else (len(moving) / meshes
                                             if len(scene.motion_times) > 1 else 0.0)
    return _Counts(
        width=int(width), height=int(height), samples=int(settings.samples),
        layers=1.0 + transparent,
        filter_width=float(settings.pixel_filter.width), uncoalesced=uncoalesced,
        light_samples=_light_samples(scene, settings.light_samples),
        lights=len(scene.lights),
        static_triangles=sum(m.triangle_count for m in scene.meshes if not m.moving),
        moving_triangles=sum(m.triangle_count for m in moving),
        motion_times=len(scene.motion_times))


def _light_samples(scene: Scene, light_samples: int) -> int:
    """``light_samples`` when any light is sampled (as `lower_light` decides:
    all but point-like spheres and parallel distant lights), else 1."""
    for light in scene.lights:
        point = light.type == "sphere" and bool(light.params.get("treatAsPoint", False))
        parallel = light.type == "distant" and float(light.params.get("angle", 0.53)) == 0.0
        if not (point or parallel):
            return max(1, int(light_samples))
    return 1


# ---------------------------------------------------------------- estimates

def estimate_bake_memory(scene: Scene, settings: BakeSettings) -> MemoryEstimate:
    """The peak of `bake_shot(scene, settings)`."""
    c = _counts(scene, settings)
    sampled = ("res", "samples")
    phases = {
        "visibility": _visibility_terms(c),
        "framebuffer": [
            Term(FRAMEBUFFER_BYTES_PER_SAMPLE * c.visibility_samples, sampled),
            Term(int(FRAMEBUFFER_BYTES_PER_HIT * c.hits), sampled),
            Term(int(FRAMEBUFFER_BYTES_PER_TAP * c.taps), sampled + ("filter",)),
            Term(int(FRAMEBUFFER_BYTES_PER_ENTRY * c.entries(settings.shading_rate)),
                 sampled + ("filter",))],
    }
    return _estimate("the bake", scene, settings, c, phases)


def estimate_render_memory(scene: Scene, settings: SamplingSettings) -> MemoryEstimate:
    """The peak of `render_reference(scene, settings)`."""
    from .reference_render import SHADING_BATCH

    c = _counts(scene, settings)
    lanes = int(min(c.hits, SHADING_BATCH) * c.light_samples)
    phases = {
        "visibility": _visibility_terms(c),
        "shading": [
            Term(SHADING_BYTES_PER_SAMPLE * c.visibility_samples, ("res", "samples")),
            Term(int(SHADING_BYTES_PER_HIT * c.hits), ("res", "samples")),
            Term(SHADING_BYTES_PER_SAMPLE_LIGHT * c.visibility_samples * c.lights,
                 ("res", "samples")),
            Term(SHADING_BYTES_PER_LANE * lanes, ("light_samples",))],
    }
    return _estimate("the reference render", scene, settings, c, phases)


def estimate_cpu_preview_memory(context: BakeContext) -> MemoryEstimate:
    """The peak `shade_from_deep_framebuffer(context)` adds to a finished
    bake (``context``: its `BakeContext`): each material's dynamic program
    runs over its whole block at once, every sampled light ``K`` times, and
    each light configuration keeps a colour per shading sample."""
    c = _counts(context.scene, context.settings)
    rows = max((m.block.rows for m in context.materials), default=0)
    samples = context.shading_samples.count
    phases = {"shading": [
        Term(SHADING_BYTES_PER_LANE * rows * c.light_samples, ("light_samples",)),
        Term(COLOR_BYTES * (c.lights + 2) * samples, ("res", "samples"))]}
    # The bake before it holds the scene and the modules already.
    return _estimate("the CPU preview", context.scene, context.settings, c, phases, base=[])


def check_cpu_preview_memory(context: BakeContext, memory: MachineMemory | None = None
                             ) -> MemoryEstimate:
    """Refuse (`MemoryLimitError`) a CPU preview this machine cannot hold."""
    return check_memory(estimate_cpu_preview_memory(context), memory)


def _visibility_terms(c: _Counts) -> list[Term]:
    return [Term(VISIBILITY_BYTES_PER_SAMPLE * c.visibility_samples, ("res", "samples")),
            Term(int(VISIBILITY_BYTES_PER_HIT * c.hits), ("res", "samples"))]


def _estimate(what: str, scene: Scene, settings: SamplingSettings, c: _Counts,
              phases: dict[str, list[Term]], base: list[Term] | None = None) -> MemoryEstimate:
    if base is None:
        base = [Term(BASE_BYTES, ("scene",)),
                Term(SCENE_BYTES_PER_TRIANGLE * c.static_triangles, ("scene",)),
                Term(SCENE_BYTES_PER_MOVING_TRIANGLE_TIME * c.moving_triangles * c.motion_times,
                     ("motion", "scene"))]
    resolution = f"{c.width}x{c.height}"
    triangles = c.static_triangles + c.moving_triangles
    labels = {
        "res": f"--res {resolution}" if settings.resolution else
               f"the stage's resolution {resolution}",
        "samples": f"--samples {c.samples}",
        "light_samples": f"--light-samples {settings.light_samples}",
        "filter": f"--filter-width {c.filter_width:g}",
        "motion": f"--motion-samples {c.motion_times}",
        "scene": f"{scene.stage_path} ({triangles:,} triangles)",
    }
    excess = {
        "res": c.pixels / DEFAULT_PIXELS,
        "samples": (c.samples / DEFAULT_SAMPLES) ** 2,
        "light_samples": settings.light_samples / DEFAULT_LIGHT_SAMPLES,
        "filter": (c.filter_width / DEFAULT_FILTER_WIDTH) ** 2,
        "motion": c.motion_times / DEFAULT_MOTION_TIMES,
        "scene": 0.0,  # named only when no setting scales the largest term
    }
    return MemoryEstimate(what, base, phases, labels, excess)


# ------------------------------------------------------------------ checks

def check_bake_memory(scene: Scene, settings: BakeSettings,
                      memory: MachineMemory | None = None) -> MemoryEstimate:
    """Refuse (`MemoryLimitError`) a bake this machine cannot hold."""
    return check_memory(estimate_bake_memory(scene, settings), memory)


def check_render_memory(scene: Scene, settings: SamplingSettings,
                        memory: MachineMemory | None = None) -> MemoryEstimate:
    """Refuse (`MemoryLimitError`) a reference render this machine cannot hold."""
    return check_memory(estimate_render_memory(scene, settings), memory)


def check_memory(estimate: MemoryEstimate, memory: MachineMemory | None = None
                 ) -> MemoryEstimate:
    """``estimate`` when it fits ``memory`` (by default `machine_memory`),
    else a `MemoryLimitError`: "<setting>: <job> needs about <peak>; this
    machine has <total> (<available> available)"."""
    memory = memory or machine_memory()
    if estimate.peak <= memory.available:
        return estimate
    setting = estimate.setting()
    where = f" ({format_bytes(memory.available)} available"
    where += f" under its {memory.limit})" if memory.limit else ")"
    raise MemoryLimitError(f"{setting}: {estimate.what} needs about "
                           f"{format_bytes(estimate.peak)}; this machine has "
                           f"{format_bytes(memory.total)}{where}",
                           setting, estimate.peak, memory.available)


def format_bytes(count: float) -> str:
    """``61 GiB``, ``3.9 GiB``, ``512 MiB``: two or three significant digits."""
    for unit, size in (("TiB", 1 << 40), ("GiB", GIB), ("MiB", MIB)):
        if count >= size or unit == "MiB":
            value = count / size
            return f"{value:.0f} {unit}" if value >= 10 else f"{value:.1f} {unit}"
    return f"{count} B"  # pragma: no cover


# ------------------------------------------------------------------ machine

def machine_memory() -> MachineMemory:
    """The kernel's MemTotal and MemAvailable (``/proc/meminfo``, else
    ``sysconf``), each lowered by the process's cgroup limit and its
    address-space limit (``ulimit -v``) where those are smaller."""
    total, available = _meminfo()
    limit = None
    cgroup = _cgroup_limit()
    if cgroup is not None:
        cap, used = cgroup
        total = min(total, cap)
        if cap - used < available:
            available, limit = max(cap - used, 0), "cgroup"
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        headroom = max(soft - _vm_size(), 0)
        if headroom < available:
            available, limit = headroom, "ulimit -v"
    return MachineMemory(int(total), int(available), limit)


def _meminfo() -> tuple[int, int]:
    fields = {}
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                name, _, rest = line.partition(":")
                fields[name] = int(rest.split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    page = os.sysconf("SC_PAGE_SIZE")
    total = fields.get("MemTotal") or os.sysconf("SC_PHYS_PAGES") * page
    available = fields.get("MemAvailable") or os.sysconf("SC_AVPHYS_PAGES") * page
    return total, available


def _cgroup_limit() -> tuple[int, int] | None:
    """(limit, usage) of this process's memory cgroup, v2 or v1, when it
    has a limit."""
    try:
        with open("/proc/self/cgroup", encoding="ascii") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers == "":
            found = _read_limit(f"/sys/fs/cgroup{path}", "memory.max", "memory.current")
        elif "memory" in controllers.split(","):
            found = _read_limit(f"/sys/fs/cgroup/memory{path}", "memory.limit_in_bytes",
                                "memory.usage_in_bytes")
        else:
            continue
        if found is not None:
            return found
    return None


def _read_limit(folder: str, limit_file: str, usage_file: str) -> tuple[int, int] | None:
    try:
        with open(os.path.join(folder, limit_file), encoding="ascii") as f:
            text = f.read().strip()
        with open(os.path.join(folder, usage_file), encoding="ascii") as f:
            usage = int(f.read().strip())
    except (OSError, ValueError):
        return None
    if not re.fullmatch(r"\d+", text):
        return None  # "max": no limit
    limit = int(text)
    return (limit, usage) if limit < (1 << 60) else None  # v1's "unlimited"


def _vm_size() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return 0


__all__ = ["MachineMemory", "MemoryEstimate", "MemoryLimitError", "Term", "check_bake_memory",
           "check_cpu_preview_memory", "check_memory", "check_render_memory",
           "estimate_bake_memory", "estimate_cpu_preview_memory", "estimate_render_memory",
           "format_bytes", "machine_memory"]

