"""The suite's one rule for a missing OpenGL context.

The GPU tests need a headless OpenGL 4.3 context through EGL.  Where the
README's install ran (`./bootstrap.sh` installs Mesa's EGL and llvmpipe:
`libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri`), such a context can always be
made, so failing to make one means a broken install or driver - and a suite
that skipped those tests would pass while proving nothing about the GPU
path.  So a missing context **fails** the test that asked for it, with the
EGL error in the message, unless the environment says the machine has no
GPU/GL on purpose:

    LIGHTSPEED_ALLOW_NO_GL=1 ./bootstrap.sh test

and then each such test is skipped, saying why (with the same error).

The rule covers every standalone context the tests' process makes, whether
a fixture makes it or library code does on a test's behalf
(`lightspeed.graph.gl_context.headless_context` inside `PreviewGraph`, a
`GpuEvaluator` making its own): `moderngl.create_context` is wrapped for the
session, and a standalone context it cannot make is reported by
`missing_gl_context`.  Contexts attached to a host's (Qt's, standalone
False) are not the suite's to make and keep their own errors.
"""
from __future__ import annotations

import os
from typing import NoReturn

import pytest

ALLOW_NO_GL = "LIGHTSPEED_ALLOW_NO_GL"


def no_gl_on_purpose() -> bool:
    """Whether the environment declares a machine without GPU/GL."""
    return os.environ.get(ALLOW_NO_GL, "").strip().lower() in ("1", "true", "yes")


def missing_gl_context(error: BaseException) -> NoReturn:
    """Fail - or, where the machine has no GL on purpose, skip - the test
    that could not get a context, naming what EGL said."""
    reason = f"no OpenGL 4.3 context through EGL: {type(error).__name__}: {error}"
    if no_gl_on_purpose():
        pytest.skip(f"{reason} ({ALLOW_NO_GL} is set: no GPU/GL here on purpose)")
    pytest.fail(f"{reason}\nThe install (./bootstrap.sh) provides Mesa's EGL and llvmpipe "
                f"(libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri), so this is a broken GL "
                f"install or driver. On a machine without GPU/GL on purpose, set "
                f"{ALLOW_NO_GL}=1 to skip the GPU tests instead.", pytrace=False)


_original_create_context = None


def pytest_configure(config) -> None:
    """Route every standalone context the session fails to make through
    `missing_gl_context`."""
    global _original_create_context
    try:
        import moderngl
    except ImportError:  # a dependency: the tests that need it say so themselves
        return
    if _original_create_context is not None:
        return
    original = _original_create_context = moderngl.create_context

    def create_context(*args, **kwargs):
        try:
            return original(*args, **kwargs)
        except Exception as error:  # glcontext raises a bare Exception
            if not kwargs.get("standalone", False):
                raise
            failure = error
        missing_gl_context(failure)  # outside the handler: the message alone

    create_context.__wrapped__ = original
    create_context.__doc__ = original.__doc__
    moderngl.create_context = create_context


def pytest_unconfigure(config) -> None:
    global _original_create_context
    if _original_create_context is not None:
        import moderngl

        moderngl.create_context = _original_create_context
        _original_create_context = None
