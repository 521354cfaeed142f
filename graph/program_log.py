"""What compiling a preview's GPU programs cost, program by program.

A program's compile is two waits on llvmpipe: the GLSL front end when it
links (``ctx.program``), and LLVM generating machine code at its first draw,
for the formats of the textures and the blending that draw has.  The graph
makes every program the first image needs when it is built, draws each once
in the state its real passes will draw it in (so the machine code exists
before the first image is asked for), and records both waits here, with
the GLSL's size - the numbers behind ``lightspeed preview --json``'s
``shaders`` key.  Programs made later (the shadow-visibility pass at the
first shadowed level, a light variant added in an edit, the display
transform) are recorded when they are made.

`ProgramLog.compile` is how the graph's nodes make programs, so none is
left out of the count; the optional ``progress(phase, fraction)`` callable
hears of each one while the graph is being built.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

COMPILING = "compiling"  # the phase name progress callables hear


@dataclass
class ProgramRecord:
    """One program: its name, its GLSL's size in bytes (vertex + fragment),
    the seconds its compile and link took and those its first draw took
    (llvmpipe's machine code generation; 0 until it is drawn)."""

    name: str
    glsl_bytes: int
    link_seconds: float
    first_draw_seconds: float = 0.0

    @property
    def seconds(self) -> float:
        return self.link_seconds + self.first_draw_seconds


class ProgramLog:
    """The programs one graph compiled, and progress while it builds.

    ``expect(n)`` announces the programs the build will make (the fraction's
    denominator); `compile` makes one, `first_draw` times a program's first
    draw; each finished program counts once toward the fraction reported."""

    def __init__(self, ctx: Any, progress: Callable[[str, float], None] | None = None):
        self.ctx = ctx
        self.progress = progress
        self.records: list[ProgramRecord] = []
        self._expected = 0
        self._done = 0
        # Programs handed to a second process to compile alongside
        # (`program_warmer`); 0 when none was started.
        self.helper_programs = 0

    # ------------------------------------------------------------ progress
    def expect(self, programs: int) -> None:
        """``programs`` more to make before the current build is done."""
        self._expected += int(programs)
        self._report()

    def finished(self) -> None:
        """One announced program is compiled and drawn."""
        self._done = min(self._done + 1, self._expected)
        self._report()

    def _report(self) -> None:
        if self.progress is not None and self._expected:
            self.progress(COMPILING, self._done / self._expected)

    def end(self) -> None:
        """The build is over: what it announced and did not make is dropped."""
        if self.progress is not None and self._expected:
            self.progress(COMPILING, 1.0)
        self._expected = self._done = 0

    # ------------------------------------------------------------- records
    def compile(self, name: str, vertex_shader: str, fragment_shader: str,
                **kwargs: Any) -> Any:
        """``ctx.program(...)``, timed (the driver finishes before and after)."""
        self.ctx.finish()
        start = time.perf_counter()
        program = self.ctx.program(vertex_shader=vertex_shader, fragment_shader=fragment_shader,
                                   **kwargs)
        self.ctx.finish()
        self.record(name, len(vertex_shader) + len(fragment_shader),
                    time.perf_counter() - start)
        return program

    def record(self, name: str, glsl_bytes: int, link_seconds: float) -> ProgramRecord:
        entry = ProgramRecord(name, int(glsl_bytes), float(link_seconds))
        self.records.append(entry)
        return entry

    def first_draw(self, record: ProgramRecord, draw: Callable[[], Any]) -> None:
        """Run ``draw`` (a program's first draw) to completion, its seconds
        counted as the record's machine-code generation."""
        self.ctx.finish()
        start = time.perf_counter()
        draw()
        self.ctx.finish()
        record.first_draw_seconds += time.perf_counter() - start

    def named(self, name: str) -> ProgramRecord | None:
        return next((r for r in reversed(self.records) if r.name == name), None)

    def summary(self) -> dict[str, Any]:
        """Programs compiled, their seconds (link, first draw, total) and
        GLSL bytes, and the slowest few."""
        slowest = sorted(self.records, key=lambda r: -r.seconds)[:5]
        return {
            "programs_compiled": len(self.records),
            "compile_seconds": round(sum(r.seconds for r in self.records), 3),
            "link_seconds": round(sum(r.link_seconds for r in self.records), 3),
            "first_draw_seconds": round(sum(r.first_draw_seconds for r in self.records), 3),
            "glsl_bytes": sum(r.glsl_bytes for r in self.records),
            "helper_programs": self.helper_programs,
            "slowest": [{"name": r.name, "seconds": round(r.seconds, 3),
                         "glsl_bytes": r.glsl_bytes} for r in slowest],
        }
