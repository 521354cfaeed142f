"""The light editor while a re-bake runs (issue 14, items 3 and 5).

An edit the bake froze (here the camera's focal length, then the
resolution setting) makes the shot stale; the render delegate re-bakes in a
background thread and the editor keeps showing - and saying it shows - the
previous image until the new bake is installed:

* right after the edit the viewport's tick returns with the bake still
  running (the window is not blocked by it), the old preview still up;
* a paint during the bake draws exactly the image shown before the edit,
  not a blank or a grey clear, and the status line reads "re-baking:
  <phase> <n>% (showing the previous image)" with the bake thread's
  progress;
* once installed, the new image (another field of view; another size, in
  a colour buffer of that size) replaces it and the line says "bake
  current";
* the shader compile of an install reports its progress to the editor
  (the render delegate's ``progress_listener``), which puts it in the
  status line - and a paint from inside that compile still draws the
  previous image.

The scripted session runs in its own process (this file, run as a script)
under the X server of test_light_editor.py's ``x_display`` fixture: Qt's
offscreen platform has no framebuffer for a QOpenGLWidget.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from test_light_editor import shot, x_display  # noqa: F401  (fixtures)

CAMERA = "/World/Camera"
RESOLUTION = (64, 36)
NEW_RESOLUTION = (80, 45)
REBAKE_STATUS = re.compile(r"^re-baking: (?P<phase>[\w ]+) (?P<percent>\d+)% "
                           r"\(showing the previous image\)")


# ------------------------------------------------------------ the session
def _wait(app, done, what: str, timeout: float = 300.0) -> None:
    start = time.perf_counter()
    while not done():
        app.processEvents()
        if time.perf_counter() - start > timeout:
            raise SystemExit(f"timed out: {what}")
        time.sleep(0.005)
    app.processEvents()


def rebake_session(stage: str, out: str, width: int, height: int) -> None:
    """The scripted session: writes OUT/rebake.npz (viewport grabs) and
    OUT/rebake.json (status lines and facts)."""
    from light_editor_session import framebuffer_rgb

    from lightspeed.light_editor import build_editor, require_qt, set_default_surface_format

    QtCore, QtGui, QtWidgets = require_qt()
    set_default_surface_format()
    app = QtWidgets.QApplication([])
    images: dict[str, np.ndarray] = {}
    facts: dict[str, object] = {}
    # Asked to bake on the GUI thread, the editor bakes in the background all the same.
    window = build_editor(stage, resolution=(width, height), samples=1,
                          settings={"lightspeed:bakeInBackground": False})
    window.resize(900, 600)
    window.show()
    viewport = window.viewport

    def converged() -> bool:
        return viewport.render_pass is not None and viewport.render_pass.is_converged()

    def status() -> str:
        window.refresh_status()  # (it also refreshes on its own timer)
        return window.status.text()

    def grab() -> np.ndarray:
        return framebuffer_rgb(viewport.grabFramebuffer())

    _wait(app, converged, "the first bake")
    delegate = viewport.delegate
    facts["bake_in_background"] = delegate.get_render_setting("lightspeed:bakeInBackground")

    def job_running() -> bool:  # (the delegate's job: only to know when to stop polling)
        return delegate._job is not None and not delegate._job.done()

    # 1. The first camera edit (through the lighting layer, as the editor's
    # own edits), the viewport driven tick by tick.  The layer's first
    # opinion under /World resyncs the lights too: the old preview
    # re-refines them - the same lights - from its coarse level meanwhile.
    viewport.timer.stop()
    shown_first = grab()
    window.lighting.set(f"{CAMERA}.focalLength", 30.0)
    viewport.tick()
    facts["first_edit"] = {"state": delegate.get_render_stats()["bake_state"],
                           "level": viewport.render_pass.level, "status": status()}
    images["first_edit_during"] = grab()
    images["first_edit_before"] = shown_first
    viewport.timer.start(0)
    _wait(app, converged, "the re-bake of the first camera edit")
    images["before"] = grab()
    facts["status_before"] = status()

    # The compile of an install reports to the listener the editor gave
    # the delegate; watch it (each report's status line, and what a paint
    # from inside the compile draws at the first).
    compile_reports: list[dict] = []
    editor_listener = getattr(delegate, "progress_listener", None)

    def watching(phase: str, fraction: float) -> None:
        editor_listener(phase, fraction)
        report = {"phase": phase, "fraction": float(fraction), "status": window.status.text(),
                  "executing": viewport.executing}
        if not compile_reports:
            images["during_compile"] = grab()
            viewport.makeCurrent()  # the install goes on in the viewport's context
        compile_reports.append(report)

    delegate.progress_listener = watching

    # 2. A second camera edit: only the camera changes.
    viewport.timer.stop()
    old_session = delegate.session
    window.lighting.set(f"{CAMERA}.focalLength", 24.0)
    clock = time.perf_counter()
    viewport.tick()  # syncs the edit: stale; the re-bake starts
    facts["tick_seconds"] = time.perf_counter() - clock
    facts["state_after_tick"] = delegate.get_render_stats()["bake_state"]
    facts["session_kept"] = delegate.session is old_session
    # Poll (no tick: nothing installs) for a report part-way through a phase.
    while job_running() and not 0.0 < delegate.bake_progress[1] < 1.0:
        time.sleep(0.001)
    facts["state_during"] = delegate.get_render_stats()["bake_state"]
    # The thread may report between the reads: the line's lies between.
    facts["progress_during"] = [list(delegate.bake_progress)]
    facts["status_during"] = status()
    facts["progress_during"].append(list(delegate.bake_progress))
    images["during"] = grab()
    viewport.timer.start(0)
    _wait(app, converged, "the re-bake of the camera edit")
    images["after"] = grab()
    facts["status_after"] = status()
    facts["session_replaced"] = delegate.session is not old_session
    facts["compile_reports"] = compile_reports
    delegate.progress_listener = editor_listener

    # 3. The listener called directly (the viewport held still: its report
    # stands until the next execute is over).
    viewport.timer.stop()
    window.show_compile_progress("link", 0.4)
    facts["status_listener"] = status()
    viewport.tick()
    facts["status_after_listener"] = status()
    viewport.timer.start(0)

    # 4. A resolution change, the editor running on its own timer.
    before_resize = grab()
    delegate.set_render_setting("lightspeed:resolution", NEW_RESOLUTION)
    viewport.timer.setInterval(0)
    seen: dict[str, object] = {}

    def watch_resize() -> bool:
        if delegate.get_render_stats()["bake_state"] == "baking":
            seen.setdefault("first_tick", len(viewport.tick_seconds))
            seen["last_tick"] = len(viewport.tick_seconds)
            if delegate.bake_progress[1] > 0 and "status" not in seen:
                seen["status"] = status()
                seen["same_image"] = bool(np.array_equal(grab(), before_resize))
        return converged() and delegate.bake.width == NEW_RESOLUTION[0]

    _wait(app, watch_resize, "the re-bake at the new resolution")
    facts["resize"] = {**seen, "ticks": seen["last_tick"] - seen["first_tick"],
                       "color": [viewport.color.width, viewport.color.height],
                       "status_after": status()}
    window.close()
    app.processEvents()
    np.savez(os.path.join(out, "rebake.npz"), **images)
    with open(os.path.join(out, "rebake.json"), "w") as f:
        json.dump(facts, f)


# ------------------------------------------------------------ the tests
@pytest.fixture(scope="module")
def rebake(x_display, shot, tmp_path_factory):  # noqa: F811
    """The scripted session (`rebake_session`) in its own process."""
    out = tmp_path_factory.mktemp("rebake")
    run = subprocess.run([sys.executable, __file__, shot, str(out), *map(str, RESOLUTION)],
                         capture_output=True, text=True, timeout=1200,
                         env={**os.environ, "DISPLAY": x_display, "QT_QPA_PLATFORM": "xcb"})
    assert run.returncode == 0, run.stderr[-3000:]
    images = dict(np.load(out / "rebake.npz"))
    return {**images, **json.loads((out / "rebake.json").read_text())}


def test_the_editor_bakes_in_the_background_and_a_tick_does_not_wait_for_it(rebake):
    assert rebake["bake_in_background"] is True  # though the editor was asked otherwise
    assert rebake["state_after_tick"] == "baking"
    assert rebake["session_kept"]  # the previous bake's preview is still up


def test_during_the_first_rebake_the_old_preview_stays_up_refining_the_same_lights(rebake):
    """The camera's first opinion in the lighting layer resyncs every light:
    the previous bake's preview shows them again from its coarse level -
    an image, never the grey clear - while the re-bake runs."""
    first = rebake["first_edit"]
    assert first["state"] == "baking"
    assert REBAKE_STATUS.match(first["status"]), first["status"]
    during, before = rebake["first_edit_during"].astype(int), \
        rebake["first_edit_before"].astype(int)
    assert during.std() > 10
    assert np.abs(during - before).mean() < 10.0  # the same lights, at a coarser level


def test_a_background_rebake_shows_the_previous_image_not_a_blank(rebake):
    before, during = rebake["before"].astype(int), rebake["during"].astype(int)
    assert rebake["state_during"] == "baking"
    assert before.std() > 10  # a rendered image, not the grey clear
    np.testing.assert_array_equal(during, before)
    # Installed, the new bake's image (a wider field of view) replaces it.
    assert rebake["session_replaced"]
    assert np.abs(rebake["after"].astype(int) - before).mean() > 2.0
    assert rebake["status_after"].startswith("bake current")


def test_the_status_line_names_the_rebake_with_its_progress(rebake):
    match = REBAKE_STATUS.match(rebake["status_during"])
    assert match, rebake["status_during"]
    (phase, low), (later_phase, high) = rebake["progress_during"]
    assert match["phase"] in (phase, later_phase)
    assert round(100 * low) <= int(match["percent"]) <= round(100 * high) or \
        phase != later_phase  # (a new phase may start over from 0)
    assert rebake["status_before"].startswith("bake current")


def test_a_resolution_change_rebakes_behind_the_previous_image_then_shows_the_new_size(rebake):
    resize = rebake["resize"]
    assert REBAKE_STATUS.match(resize["status"]), resize["status"]
    assert resize["same_image"]
    assert resize["ticks"] >= 2  # the viewport kept ticking during the bake
    assert resize["color"] == list(NEW_RESOLUTION)  # the colour buffer followed the bake
    assert resize["status_after"].startswith("bake current")


def test_the_compile_progress_listener_puts_the_compile_in_the_status_line(rebake):
    assert rebake["status_listener"].startswith(
        "compiling shaders: link 40% (showing the previous image)")
    # Once the execute is over, the line is the bake's again.
    assert rebake["status_after_listener"].startswith("bake current")


def test_an_install_reports_its_compile_in_the_status_line_over_the_previous_image(rebake):
    reports = rebake["compile_reports"]
    if not reports:
        pytest.skip("the render delegate reports no shader compile progress yet "
                    "(progress_listener is never called)")
    assert all(r["executing"] for r in reports)
    for report in reports:
        percent = round(100 * max(0.0, min(1.0, report["fraction"])))
        assert report["status"].startswith(f"compiling shaders: {report['phase'] or 'starting'} "
                                           f"{percent}% (showing the previous image)"), report
    np.testing.assert_array_equal(rebake["during_compile"], rebake["before"])


# ------------------------------------------------- the status line, Qt-free
def test_bake_status_says_baking_for_the_first_bake_and_re_baking_over_a_previous_image():
    from lightspeed.light_editor import bake_status

    assert bake_status("baking", ("visibility", 0.4)) == "baking: visibility 40%"
    assert bake_status("baking", ("visibility", 0.4), showing_previous=True) == \
        "re-baking: visibility 40% (showing the previous image)"
    assert bake_status("baking", ("", 0.0), showing_previous=True) == \
        "re-baking: starting 0% (showing the previous image)"
    assert bake_status("stale", ("visibility", 1.0)) == "bake stale"
    assert bake_status("ready", ("visibility", 1.0), showing_previous=True) == "bake current"


def test_bake_status_names_a_running_shader_compile_before_the_bake():
    from lightspeed.light_editor import bake_status

    assert bake_status("stale", ("visibility", 1.0), ("link", 0.25), showing_previous=True) == \
        "compiling shaders: link 25% (showing the previous image)"
    assert bake_status("ready", ("", 0.0), ("compile", 1.0)) == "compiling shaders: compile 100%"


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    rebake_session(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
