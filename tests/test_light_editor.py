"""The light editor (`lightspeed view`) driven as an artist drives it, under
Xvfb (issue 7).

The demo stage opens in the window; a key press on the intensity slider
(QTest) edits the key light; once the preview converges the viewport's image
is brighter where that light reaches and equals `lightspeed preview` run
with the same edit; undo brings the previous image back; saving writes the
lighting layer - never the shot - and a second window on the reopened stage
shows the edit again.  A screenshot of the window after the scripted edit
goes to pytest's cache folder (``.pytest_cache/d/lightspeed-screenshots``).

An X server is needed: the test uses $DISPLAY when it answers, else starts
Xvfb (bootstrap.sh installs it), and is skipped - saying why - only when
neither works or PySide6 is not installed.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from lightspeed.cli import main as lightspeed_main
from lightspeed.stage_render_testing import read_exr_rgba

KEY = "/World/Lights/Key"
RESOLUTION = (96, 54)


def _x_server_answers(display: str) -> bool:
    """Whether a local X server listens on ``display`` (":N" or ":N.S")."""
    import socket

    number = display.partition(":")[2].partition(".")[0]
    if not display.startswith(":") or not number.isdigit():
        return bool(display)  # a remote display: trust it
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect(f"/tmp/.X11-unix/X{number}")
        return True
    except OSError:
        return False
    finally:
        probe.close()


@pytest.fixture(scope="module")
def x_display():
    pytest.importorskip("PySide6", reason="the light editor needs PySide6 (the [viewer] extra)")
    if os.environ.get("DISPLAY") and _x_server_answers(os.environ["DISPLAY"]):
        yield os.environ["DISPLAY"]
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("no X server: $DISPLAY is unset and Xvfb is not installed "
                    "(apt-get install xvfb)")
    read, write = os.pipe()
    server = subprocess.Popen([xvfb, "-displayfd", str(write), "-screen", "0", "1600x900x24",
                               "-nolisten", "tcp"], pass_fds=(write,),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    # Read up to the newline: Xvfb may write the number and the newline
    # separately, and dies if the pipe is closed in between.
    text = b""
    while not text.endswith(b"\n"):
        chunk = os.read(read, 64)
        if not chunk:
            break
        text += chunk
    os.close(read)
    number = text.decode().strip()
    deadline = time.monotonic() + 20.0
    while number and not _x_server_answers(f":{number}") and time.monotonic() < deadline:
        time.sleep(0.05)  # ready, it said; wait until it also answers
    if not number or not _x_server_answers(f":{number}"):
        server.kill()
        pytest.skip("Xvfb did not start")
    previous = {k: os.environ.get(k) for k in ("DISPLAY", "QT_QPA_PLATFORM")}
    os.environ.update(DISPLAY=f":{number}", QT_QPA_PLATFORM="xcb")
    yield os.environ["DISPLAY"]
    for key, value in previous.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    server.terminate()
    server.wait(timeout=10)


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    from lightspeed.demo_stage import build_demo_stage

    return str(build_demo_stage(tmp_path_factory.mktemp("editor")))


@pytest.fixture(scope="module")
def session(x_display, shot, tmp_path_factory, request):
    """The scripted session (light_editor_session.py) in its own process."""
    out = tmp_path_factory.mktemp("session")
    original = open(shot, "rb").read()
    script = os.path.join(os.path.dirname(__file__), "light_editor_session.py")
    run = subprocess.run([sys.executable, script, shot, str(out), *map(str, RESOLUTION)],
                         capture_output=True, text=True, timeout=1200,
                         env={**os.environ, "DISPLAY": x_display, "QT_QPA_PLATFORM": "xcb"})
    assert run.returncode == 0, run.stderr[-3000:]
    cache = getattr(request.config, "cache", None)  # None under -p no:cacheprovider
    folder = cache.mkdir("lightspeed-screenshots") if cache is not None else str(out)
    screenshot = os.path.join(folder, "light_editor.png")
    if os.path.abspath(screenshot) != os.path.abspath(out / "light_editor.png"):
        shutil.copyfile(out / "light_editor.png", screenshot)
    images = dict(np.load(out / "session.npz"))
    facts = json.loads((out / "session.json").read_text())
    return {**images, **facts, "screenshot": screenshot,
            "shot_unchanged": open(shot, "rb").read() == original}


def test_the_slider_edit_brightens_the_lit_region(session):
    assert session["value"] > session["old"]
    change = session["after"][..., :3] - session["before"][..., :3]
    assert change.min() > -1e-5  # more key light darkens nothing
    lit = change.max(axis=-1) > 1e-3
    assert 0.05 < lit.mean() < 1.0  # the key's cone, not the whole frame
    assert os.path.getsize(session["screenshot"]) > 10_000
    assert "converged" in session["status"] and "bake current" in session["status"]


def test_the_converged_viewport_equals_lightspeed_preview_with_the_same_edit(session, shot,
                                                                              tmp_path):
    out = tmp_path / "preview.exr"
    code = lightspeed_main(["preview", shot, "--res", "x".join(map(str, RESOLUTION)),
                            "--samples", "1",
                            "--set", f"{KEY}.inputs:intensity={session['value']!r}",
                            "--out", str(out), "--png", str(tmp_path / "preview.png"),
                            "--json"])
    assert code == 0
    np.testing.assert_allclose(session["after"], read_exr_rgba(str(out)), atol=1e-5)


def test_undo_restores_the_previous_image_and_redo_the_edit(session):
    assert session["undone_value"] == session["old"]
    np.testing.assert_allclose(session["undone"], session["before"], atol=1e-5)
    np.testing.assert_allclose(session["redone"], session["after"], atol=1e-5)


def test_saving_writes_the_lighting_layer_and_reopening_shows_the_edit(session, shot):
    from lightspeed.lighting_layer import lighting_layer_path

    assert os.path.isfile(lighting_layer_path(shot))
    assert session["shot_unchanged"]  # the shot itself is never written
    assert session["reopened_value"] == session["value"]
    np.testing.assert_allclose(session["reopened"], session["after"], atol=1e-5)


def test_the_compare_modes_show_the_reference_beside_the_preview(session):
    """The reference (rendered in the background for the edited lights) is
    close to the converged preview - they differ by shadow maps against
    ray-traced shadows - and the wipe and heat map views differ from the
    plain preview where they should."""
    reference, preview = session["reference"], session["after"]
    assert reference.shape == preview.shape
    error = np.abs(reference[..., :3] - preview[..., :3]).mean() / reference[..., :3].mean()
    assert error < 0.15
    shown, wipe = session["preview_shown"].astype(int), session["wipe"].astype(int)
    half = shown.shape[1] // 2
    right = slice(half + 10, None)
    # The right of the split is the preview (through an 8-bit copy: a few
    # code values), the left the reference.
    same_side = np.abs(wipe[:, right] - shown[:, right]).mean()
    assert same_side < 4.0
    assert np.abs(wipe[:, :half - 10] - shown[:, :half - 10]).mean() > same_side
    assert np.abs(session["heat_map"].astype(int) - shown).mean() > 5.0


# ------------------------------------------ `lightspeed view` cannot open
# Without a display Qt prints several lines and aborts the process; without
# PySide6 nothing can start.  Either is one line from the command, status 1
# (and, with --json, the one JSON object with ok false) - no X server here.
DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")
_RUN_CLI = "import sys; from lightspeed.cli import main; sys.exit(main(sys.argv[1:]))"
_RUN_CLI_WITHOUT_PYSIDE6 = ("import sys; sys.modules['PySide6'] = None; "  # import fails
                            "from lightspeed.cli import main; sys.exit(main(sys.argv[1:]))")


def _view_without_a_display(stage: str, *options: str, program: str = _RUN_CLI):
    env = {k: v for k, v in os.environ.items() if k not in DISPLAY_VARIABLES}
    return subprocess.run([sys.executable, "-c", program, "view", stage, *options],
                          capture_output=True, text=True, timeout=300, env=env)


@pytest.fixture(scope="module")
def tiny_stage(tmp_path_factory) -> str:
    """A stage file (the command fails before opening it)."""
    path = tmp_path_factory.mktemp("view") / "tiny.usda"
    path.write_text('#usda 1.0\n\ndef Xform "World"\n{\n}\n')
    return str(path)


def test_view_without_a_display_fails_in_one_line_naming_the_variables(tiny_stage):
    pytest.importorskip("PySide6", reason="without PySide6 the command names the extra instead")
    run = _view_without_a_display(tiny_stage)
    assert run.returncode == 1, run.stderr
    assert run.stdout == ""
    lines = run.stderr.splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("lightspeed view: error: no display: set DISPLAY (X11) or "
                               "WAYLAND_DISPLAY")
    assert "qt.qpa" not in run.stderr  # Qt was never started


def test_view_without_a_display_with_json_prints_one_object_with_ok_false(tiny_stage):
    pytest.importorskip("PySide6", reason="without PySide6 the command names the extra instead")
    run = _view_without_a_display(tiny_stage, "--json")
    assert run.returncode == 1, run.stderr
    assert len(run.stderr.splitlines()) == 1, run.stderr
    lines = run.stdout.splitlines()
    assert len(lines) == 1, run.stdout
    result = json.loads(lines[0])
    assert result["ok"] is False and result["outputs"] == []
    assert result["error"].startswith("no display: ")


def test_view_without_pyside6_fails_in_one_line_naming_the_viewer_extra(tiny_stage):
    for options in ((), ("--json",)):
        run = _view_without_a_display(tiny_stage, *options, program=_RUN_CLI_WITHOUT_PYSIDE6)
        assert run.returncode == 1, run.stderr
        lines = run.stderr.splitlines()
        assert len(lines) == 1, run.stderr
        assert lines[0].startswith("lightspeed view: error: the light editor needs PySide6")
        assert "pip install 'lightspeed-usd[viewer]'" in lines[0]
        if options:
            assert json.loads(run.stdout)["ok"] is False


def test_display_problem_asks_for_a_display_only_where_qt_needs_one():
    from lightspeed.light_editor import NO_DISPLAY, display_problem

    assert display_problem({}, "linux") == NO_DISPLAY
    assert display_problem({"DISPLAY": " "}, "linux") == NO_DISPLAY  # blank is unset
    assert display_problem({"DISPLAY": ":0"}, "linux") is None
    assert display_problem({"WAYLAND_DISPLAY": "wayland-0"}, "linux") is None
    assert display_problem({"QT_QPA_PLATFORM": "vnc"}, "linux") is None  # the user's choice
    assert display_problem({}, "darwin") is None and display_problem({}, "win32") is None


BARE_STAGE_SESSION = r'''
import json, sys, time
import numpy as np
from lightspeed.light_editor import build_editor, require_qt, set_default_surface_format

QtCore, QtGui, QtWidgets = require_qt()
set_default_surface_format()
app = QtWidgets.QApplication([])
window = build_editor(sys.argv[1], resolution=(48, 32), samples=1)
window.show()
start = time.perf_counter()
while not (window.viewport.render_pass is not None and window.viewport.render_pass.is_converged()):
    app.processEvents()
    if time.perf_counter() - start > 600:
        raise SystemExit("the editor did not converge")
    time.sleep(0.002)
app.processEvents()
image = window.viewport.color.resolve()
lights = [window.light_list.item(i).text() for i in range(window.light_list.count())]
print(json.dumps({"lights": lights, "max": float(np.max(image[..., :3])),
                  "finite": bool(np.isfinite(image).all())}))
window.close()
'''


def test_the_editor_opens_a_stage_without_camera_or_lights_framed_and_lit(x_display, tmp_path):
    from lightspeed.shot_defaults import DOME_LIGHT, KEY_LIGHT

    stage = tmp_path / "bare.usda"
    stage.write_text('#usda 1.0\ndef Sphere "Ball" {}\n')
    run = subprocess.run([sys.executable, "-c", BARE_STAGE_SESSION, str(stage)],
                         capture_output=True, text=True, timeout=900,
                         env={**os.environ, "DISPLAY": x_display, "QT_QPA_PLATFORM": "xcb"})
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["lights"] == [DOME_LIGHT, KEY_LIGHT]
    assert report["finite"] and report["max"] > 0.0
    assert stage.read_text() == '#usda 1.0\ndef Sphere "Ball" {}\n'  # the shot is never written
