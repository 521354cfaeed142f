"""The render pass (HdRenderPass, docs/architecture.md 3.7): one bounded step per call.

A host's redraw calls `execute` with the AOVs it wants bound to its render
buffers, then shows what they hold; it keeps calling while `is_converged`
is false.  Each call: sync the scene delegate's edits (`sync` +
`commit_resources` of the render delegate), move the bake along (start a
re-bake if stale, install a finished one - never wait for it), refine the
preview by one budget (`lightspeed:budgetMs`, at least one level), and write
the bound buffers.  Converged means: the configured refinement level is
current, no edit is pending and the bake is not stale.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from lightspeed.specialize.diagnostics import LightspeedError

from .render_buffer import COLOR, DEPTH, LIGHT_GROUP_PREFIX, NORMAL, PRIM_ID, RenderBuffer
from .render_delegate import LightspeedRenderDelegate
from .scene_delegate import SceneDelegate


@dataclass
class AovBinding:
    """An AOV name bound to the host's render buffer (HdRenderPassAovBinding)."""

    aov_name: str
    render_buffer: RenderBuffer


class LightspeedRenderPass:
    """Draws one scene delegate's shot with one render delegate."""

    def __init__(self, render_delegate: LightspeedRenderDelegate,
                 scene_delegate: SceneDelegate):
        self.render_delegate = render_delegate
        self.scene_delegate = scene_delegate
        self._converged = False
        self.level: str | None = None
        self.executions = 0
        self.last_seconds: dict[str, float] = {}

    def execute(self, aov_bindings: list[AovBinding]) -> None:
        delegate = self.render_delegate
        clock = time.perf_counter()
        changes = delegate.sync()
        delegate.commit_resources()
        self._converged = False
        if delegate.paused or delegate.stopped:
            return
        delegate.advance_bake()
        if delegate.session is None:
            return  # the first bake runs: nothing to show yet
        frame = delegate.render_frame()
        self.level = frame.level
        self.executions += 1
        converged = frame.converged and not delegate.is_stale and \
            not self.scene_delegate.has_pending_changes()
        self._write(aov_bindings, frame, converged)
        self._converged = converged
        self.last_seconds = {"total": time.perf_counter() - clock, **frame.seconds}
        delegate.stats.update(level=frame.level, converged=converged,
                              execute_seconds=self.last_seconds,
                              changes_synced=bool(changes))

    def _write(self, bindings: list[AovBinding], frame, converged: bool) -> None:
        delegate = self.render_delegate
        static = None
        groups = None
        for binding in bindings:
            name, buffer = binding.aov_name, binding.render_buffer
            if not buffer.allocated:
                buffer.allocate(delegate.bake.width, delegate.bake.height,
                                delegate.get_default_aov_descriptor(name))
            if name == COLOR:
                pixels = frame.image
            elif name in (DEPTH, NORMAL, PRIM_ID):
                static = static or delegate.static_aovs()
                pixels = static[(DEPTH, NORMAL, PRIM_ID).index(name)]
            elif name.startswith(LIGHT_GROUP_PREFIX):
                groups = groups or delegate.light_group_images(frame.level)
                if name not in groups:
                    raise LightspeedError(f"AOV {name!r}: no such light in the shot (light "
                                          f"groups: {', '.join(sorted(groups))})")
                pixels = groups[name]
            else:
                delegate.get_default_aov_descriptor(name)  # raises, naming the AOV
                continue
            buffer.write(pixels, frame.level, converged)

    def is_converged(self) -> bool:
        """The last execution reached the configured level and no edit has
        arrived since (an edit the next execution will see counts)."""
        return self._converged and not self.scene_delegate.has_pending_changes()
