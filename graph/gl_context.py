"""Where the preview's OpenGL comes from (DESIGN.md section 3.6).

Headless - the CLI, tests, pipeline tasks - the graph creates its own
standalone EGL context (Mesa llvmpipe on machines without a GPU).  Hosted -
a Qt viewport, a DCC's GL widget - it attaches to the context the host has
made current, without ``backend='egl'`` (asking EGL for a context inside a
Qt window crashes), and never releases what it does not own.
"""
from __future__ import annotations

from typing import Any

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
