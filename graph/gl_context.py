"""Where the preview's OpenGL comes from (docs/architecture.md section 3.6).

Headless - the CLI, tests, pipeline tasks - the graph creates its own
standalone EGL context (Mesa llvmpipe on machines without a GPU).  Hosted -
a Qt viewport, a DCC's GL widget - it attaches to the context the host has
made current, without ``backend='egl'`` (asking EGL for a context inside a
Qt window crashes), and never releases what it does not own.

On Mesa the driver's on-disk shader cache decides whether opening a preview
compiles for a minute or a few seconds: `shader_cache_status` says whether
it is on and writable, `shader_cache_entries` what it holds (see below).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any, Mapping

GL_VERSION = 430  # texelFetch on integer textures, layout qualifiers


def headless_context() -> Any:
    """A standalone EGL context the caller owns (release it when done)."""
    import moderngl

    return moderngl.create_context(standalone=True, backend="egl", require=GL_VERSION)


def host_context() -> Any:
    """The host's current GL context, wrapped for moderngl."""
    import moderngl

    return moderngl.create_context(require=GL_VERSION)


def renderer_name(ctx: Any) -> str:
    """The GL renderer string, for benchmark reports."""
    return str(ctx.info.get("GL_RENDERER", "unknown"))


# ------------------------------------------------------- Mesa's shader cache
#
# On Mesa (llvmpipe here) compiling is most of the wait before a preview's
# first image: the GLSL front end at link, then LLVM generating machine code
# at each program's first draw.  Mesa keeps both in an on-disk cache - the
# linked program by its GLSL's hash, the machine code by the program and the
# draw state it was generated for - so a second preview of the same bake
# generates nothing.  With the cache off (MESA_SHADER_CACHE_DISABLE) or its
# folder unwritable every preview compiles from scratch; `shader_cache_status`
# says which, as Mesa 22.3 decides it (util/disk_cache_os.c), and
# `shader_cache_entries` counts what the cache holds - before and after a
# compile, the entries it added: the cache's own record of what was compiled
# from scratch.  (Mesa 22.3 has no per-process statistics of its own:
# MESA_SHADER_CACHE_SHOW_STATS came with 23.x.)

CACHE_FOLDERS = {"multi-file": "mesa_shader_cache", "single-file": "mesa_shader_cache_sf",
                 "database": "mesa_shader_cache_db"}
DEFAULT_CACHE_MAX_SIZE = "1G"  # Mesa's default
SETTLE_QUIET = 0.3  # seconds without a new entry: Mesa's writer thread is done
SETTLE_LIMIT = 10.0  # at most this long waiting for it


@dataclass(frozen=True)
class ShaderCacheStatus:
    """Whether Mesa reads and writes its on-disk shader cache, and where.

    ``enabled``: the environment leaves it on; ``writable``: its folder can
    be created or written (a cache that cannot be written keeps nothing);
    ``reason`` says why it is not usable when it is not; ``layout`` is
    Mesa's kind of cache (one file per entry unless MESA_DISK_CACHE_SINGLE_FILE
    or MESA_DISK_CACHE_DATABASE); ``max_size`` what it may grow to."""

    enabled: bool
    writable: bool
    directory: str | None
    layout: str
    max_size: str
    reason: str = ""

    @property
    def usable(self) -> bool:
        return self.enabled and self.writable

    def as_dict(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "writable": self.writable, "directory": self.directory,
                "layout": self.layout, "max_size": self.max_size, "reason": self.reason}


def _env_flag(value: str | None, default: bool) -> bool:
    """Mesa's env_var_as_boolean."""
    if value is None:
        return default
    if value == "1" or value.lower() in ("true", "y", "yes"):
        return True
    if value == "0" or value.lower() in ("false", "n", "no"):
        return False
    return default


def _home() -> str:
    try:  # Mesa asks the password database, not $HOME
        import pwd

        return pwd.getpwuid(os.getuid()).pw_dir
    except (ImportError, KeyError):
        return os.path.expanduser("~")


def _creatable(path: str) -> bool:
    """Whether ``path`` is (or can be made) a folder this process can write."""
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            return False
        probe = parent
    return os.path.isdir(probe) and os.access(probe, os.W_OK | os.X_OK)


def shader_cache_status(environ: Mapping[str, str] | None = None) -> ShaderCacheStatus:
    """Mesa's on-disk shader cache as this process's environment sets it up
    (MESA_SHADER_CACHE_DISABLE / MESA_GLSL_CACHE_DISABLE, the folder from
    MESA_SHADER_CACHE_DIR or XDG_CACHE_HOME or ~/.cache, MESA_SHADER_CACHE_MAX_SIZE)."""
    env = os.environ if environ is None else environ
    layout = "multi-file"
    if _env_flag(env.get("MESA_DISK_CACHE_SINGLE_FILE"), False):
        layout = "single-file"
    elif _env_flag(env.get("MESA_DISK_CACHE_DATABASE"), False):
        layout = "database"
    max_size = env.get("MESA_SHADER_CACHE_MAX_SIZE") or env.get("MESA_GLSL_CACHE_MAX_SIZE") \
        or DEFAULT_CACHE_MAX_SIZE
    name = "MESA_SHADER_CACHE_DISABLE" if "MESA_SHADER_CACHE_DISABLE" in env \
        else "MESA_GLSL_CACHE_DISABLE"
    if _env_flag(env.get(name), False):
        return ShaderCacheStatus(False, False, None, layout, max_size,
                                 f"{name}={env.get(name)} turns Mesa's shader cache off")
    if hasattr(os, "geteuid") and os.geteuid() != os.getuid():
        return ShaderCacheStatus(False, False, None, layout, max_size,
                                 "Mesa keeps no shader cache for a set-user-id process")
    base = env.get("MESA_SHADER_CACHE_DIR") or env.get("MESA_GLSL_CACHE_DIR")
    if not base:
        base = env.get("XDG_CACHE_HOME") or os.path.join(_home(), ".cache")
    directory = os.path.join(base, CACHE_FOLDERS[layout])
    if not _creatable(directory):
        return ShaderCacheStatus(True, False, directory, layout, max_size,
                                 f"the shader cache folder {directory} cannot be written")
    return ShaderCacheStatus(True, True, directory, layout, max_size)


def shader_cache_entries(status: ShaderCacheStatus | None = None, *,
                         settle: bool = False) -> int | None:
    """How many entries Mesa's multi-file cache holds (one file per compiled
    program or generated machine code, in folders named by the first two hex
    digits of its key); None when there is no such cache to count.
    ``settle``: Mesa writes entries from a thread of its own, and a process
    that exits first loses what is still queued (the next one compiles it
    again), so count until the count has held for `SETTLE_QUIET` seconds
    (at most `SETTLE_LIMIT`)."""
    status = status if status is not None else shader_cache_status()
    if not status.enabled or status.layout != "multi-file" or status.directory is None:
        return None
    count = _count_entries(status.directory)
    deadline = time.monotonic() + SETTLE_LIMIT
    quiet_since = time.monotonic()
    while settle and time.monotonic() < deadline:
        time.sleep(0.05)
        again = _count_entries(status.directory)
        if again != count:
            count, quiet_since = again, time.monotonic()
        elif time.monotonic() - quiet_since >= SETTLE_QUIET:
            break
    return count


def _count_entries(directory: str) -> int:
    count = 0
    try:
        with os.scandir(directory) as folders:
            for folder in folders:
                if len(folder.name) == 2 and folder.is_dir():
                    with os.scandir(folder.path) as entries:
                        count += sum(1 for e in entries if e.is_file() and "." not in e.name)
    except FileNotFoundError:
        return 0
    return count


def is_mesa(ctx: Any) -> bool:
    """Whether ``ctx`` is a Mesa driver's (whose disk cache the above is)."""
    return "Mesa" in str(ctx.info.get("GL_VERSION", ""))
