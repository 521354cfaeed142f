"""Compiling a preview's programs on a second core, through Mesa's disk cache.

llvmpipe compiles in the thread that links or draws, and moderngl holds the
GIL throughout, so one preview process compiles on one core however many
the machine has.  Mesa's on-disk shader cache (`gl_context.shader_cache_status`)
is shared between processes and read at every link and first draw, so a
second process can do half the work: it compiles and draws programs into
the cache, and when the preview reaches one of those its link and its first
draw are cache hits - milliseconds instead of a second.

`ProgramSpec` is everything a program's machine code depends on: its GLSL
and, per sampler, the format of the texture bound there and whether its
sides are powers of two (llvmpipe generates code per texture format and
"power-of-two-ness"), with the blending and target format of its draw.
`CompileHelper` starts ``python -m lightspeed.graph.program_warmer``, hands
it the specs, and shares the list with it from both ends: the preview takes
programs from the front, the helper from the back, each telling the other
where it is (the preview its next index on the helper's stdin, the helper
"start i" / "done i" on its stdout), so they meet in the middle and neither
compiles from scratch what the other has done.  Nothing depends on the
helper: if it is slow, fails, or the cache misses, the preview compiles the
program itself (it links and draws every program either way).

The helper is only worth starting when the cache is usable and there are
enough programs; `HELPER_ENV` turns it off (``LIGHTSPEED_COMPILE_HELPER=0``).
"""
from __future__ import annotations

import json
import os
import re
import select
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

HELPER_ENV = "LIGHTSPEED_COMPILE_HELPER"
MIN_PROGRAMS = 8  # fewer: the helper's start (~0.4 s) costs more than it saves
WAIT_LIMIT = 120.0  # seconds to wait on a program the helper started, at most
REAP_SECONDS = 10.0  # a closed helper's time to finish its program and flush the cache


@dataclass
class SamplerFormat:
    """What a draw binds to one sampler, as llvmpipe's code depends on it."""

    components: int
    dtype: str  # moderngl's: "f4", "u4", "u1", ...
    pot_width: bool
    pot_height: bool

    @classmethod
    def of(cls, size: tuple[int, int], components: int, dtype: str) -> "SamplerFormat":
        w, h = int(size[0]), int(size[1])
        return cls(int(components), str(dtype), w & (w - 1) == 0, h & (h - 1) == 0)

    @classmethod
    def of_texture(cls, texture: Any) -> "SamplerFormat":
        return cls.of(texture.size, texture.components, texture.dtype)

    def stand_in_size(self) -> tuple[int, int]:
        """The smallest texture of the same kind (1 and 3: a power of two or not)."""
        return (1 if self.pot_width else 3, 1 if self.pot_height else 3)


@dataclass
class ProgramSpec:
    """One program and the state of its first draw (see the module docstring)."""

    name: str
    vertex: str
    fragment: str
    samplers: dict[str, SamplerFormat] = field(default_factory=dict)
    uniforms: dict[str, int] = field(default_factory=dict)  # ints that make one fragment run
    blend: bool = True  # additive (ONE, ONE), as the shade passes draw
    target_components: int = 4
    target_dtype: str = "f4"

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "ProgramSpec":
        samplers = {k: SamplerFormat(**v) for k, v in data.pop("samplers").items()}
        return cls(samplers=samplers, **data)


def helper_wanted(programs: int, cache_shared: bool, environ=None) -> bool:
    """Whether to start a helper for ``programs``: ``cache_shared`` (llvmpipe
    with a usable disk cache, through which the helper's work arrives),
    enough programs, a second core, an interpreter to run it with (a host
    embedding Python - a DCC - may have its own binary as sys.executable),
    and not turned off by `HELPER_ENV`."""
    env = os.environ if environ is None else environ
    if env.get(HELPER_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    python = re.fullmatch(r"python[\d.]*(\.exe)?", os.path.basename(sys.executable or ""))
    return bool(cache_shared and python and programs >= MIN_PROGRAMS
                and (os.cpu_count() or 1) > 1 and os.name == "posix")  # select() on pipes


class CompileHelper:
    """The preview's side of the second process (see the module docstring).

    ``before(j)`` is called before the preview compiles program ``j``: it
    returns True when the helper has compiled it (wait for it if the helper
    is at it), else tells the helper the preview is taking ``j`` and returns
    False.  `close` ends the helper; it is also ended if anything fails."""

    def __init__(self, specs: list[ProgramSpec]):
        self.count = len(specs)
        self.done: set[int] = set()
        self.started: set[int] = set()
        self.alive = True
        self._buffer = b""
        env = dict(os.environ)
        env[HELPER_ENV] = "0"  # the helper starts no helper
        self.process = subprocess.Popen(
            [sys.executable, "-m", "lightspeed.graph.program_warmer"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
        # Sent from a thread: the pipe takes the specs (megabytes of GLSL)
        # as fast as the helper, still starting, reads them - the preview
        # compiles meanwhile.
        self._sent = threading.Event()
        payload = json.dumps([s.to_json() for s in specs]).encode() + b"\n"
        threading.Thread(target=self._send, args=(payload,), daemon=True,
                         name="lightspeed-compile-helper").start()

    def _send(self, payload: bytes) -> None:
        try:
            self.process.stdin.write(payload)
            self.process.stdin.flush()
            self._sent.set()
        except (OSError, ValueError):  # it ended (or was closed) first
            self.alive = False

    def _poll(self, timeout: float = 0.0) -> None:
        """Read what the helper reported (waiting up to ``timeout`` s)."""
        if not self.alive:
            return
        stream = self.process.stdout
        ready, _, _ = select.select([stream], [], [], timeout)
        if not ready:
            return
        chunk = os.read(stream.fileno(), 65536)
        if not chunk:  # it ended
            self.alive = False
            return
        self._buffer += chunk
        *lines, self._buffer = self._buffer.split(b"\n")
        for line in lines:
            word, _, index = line.decode(errors="replace").partition(" ")
            if word == "start" and index.isdigit():
                self.started.add(int(index))
            elif word == "done" and index.isdigit():
                self.done.add(int(index))

    def before(self, j: int) -> bool:
        self._poll()
        if j in self.done:
            return True
        if j in self.started:
            deadline = time.monotonic() + WAIT_LIMIT
            while self.alive and j not in self.done and time.monotonic() < deadline:
                self._poll(0.05)
            return j in self.done
        if self.alive and self._sent.is_set():  # (before that, it has started nothing)
            try:
                self.process.stdin.write(f"{j}\n".encode())
                self.process.stdin.flush()
            except (OSError, ValueError):
                self.alive = False
        return False

    def close(self) -> None:
        """Tell the helper the preview has every program (its last index),
        so it stops after the program it is drawing and lets Mesa's cache
        thread write what it compiled - killing it would lose those
        entries, and the next preview would compile them again.  It is
        reaped in the background (killed after `REAP_SECONDS`)."""
        self.alive = False
        if self.process.poll() is None:
            try:
                if not self._sent.is_set():  # mid-payload: nothing of use to keep
                    raise ValueError
                self.process.stdin.write(f"{self.count}\n".encode())
                self.process.stdin.close()
            except (OSError, ValueError):
                self.process.kill()
        threading.Thread(target=self._reap, daemon=True,
                         name="lightspeed-compile-helper-reaper").start()

    def _reap(self) -> None:
        try:
            self.process.wait(timeout=REAP_SECONDS)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        for stream in (self.process.stdin, self.process.stdout):
            try:
                stream.close()
            except (OSError, ValueError):
                pass


# ------------------------------------------------------------ the helper
def _draw(ctx: Any, spec: ProgramSpec) -> None:
    """Compile ``spec`` and draw one fragment in its state (the cache keeps
    the linked program and the machine code)."""
    import moderngl

    program = ctx.program(vertex_shader=spec.vertex, fragment_shader=spec.fragment)
    vao = ctx.vertex_array(program, [])
    textures = []
    for unit, (name, fmt) in enumerate(spec.samplers.items()):
        texture = ctx.texture(fmt.stand_in_size(), fmt.components, dtype=fmt.dtype)
        texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        texture.use(unit)
        textures.append(texture)
        if name in program:
            program[name].value = unit
    for name, value in spec.uniforms.items():
        if name in program:
            program[name].value = value
    target = ctx.texture((1, 1), spec.target_components, dtype=spec.target_dtype)
    fbo = ctx.framebuffer(color_attachments=[target])
    fbo.use()
    fbo.viewport = (0, 0, 1, 1)
    if spec.blend:
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        ctx.blend_equation = moderngl.FUNC_ADD
    else:
        ctx.disable(moderngl.BLEND)
    vao.render(moderngl.TRIANGLES, vertices=3)
    ctx.finish()
    for obj in [fbo, target, vao, program] + textures:
        obj.release()


def main() -> int:
    """``python -m lightspeed.graph.program_warmer``: specs as one JSON line
    on stdin, then the preview's next index per line; programs from the
    back, each reported "start i" and "done i" on stdout, until the
    preview's index is reached (the preview sends its last index when it is
    done).
    Without a preview on the other end (stdin closed), every program."""
    from .gl_context import headless_context, shader_cache_entries

    line = sys.stdin.buffer.readline()
    if not line:
        return 0
    specs = [ProgramSpec.from_json(d) for d in json.loads(line)]
    ctx = headless_context()
    frontier = -1  # the highest index the preview has taken
    stdin = sys.stdin.buffer
    pending = b""
    listening = True  # until stdin ends: no more news of the preview then
    for i in range(len(specs) - 1, -1, -1):
        while listening and select.select([stdin], [], [], 0.0)[0]:
            chunk = os.read(stdin.fileno(), 65536)
            if not chunk:
                listening = False
                break
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for taken in lines:
                if taken.strip().isdigit():
                    frontier = max(frontier, int(taken))
        if i <= frontier:
            break
        sys.stdout.write(f"start {i}\n")
        sys.stdout.flush()
        try:
            _draw(ctx, specs[i])
        except Exception:  # the preview compiles it and reports the error
            pass
        sys.stdout.write(f"done {i}\n")
        sys.stdout.flush()
    ctx.release()
    # Mesa writes cache entries from a thread that exit would cut short.
    shader_cache_entries(settle=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
