"""A scripted light-editor session, run in its own process by
test_light_editor.py (the process owns the Qt application and its X
connection, so the X server can go away after it).

usage: python light_editor_session.py STAGE OUT_DIR WIDTH HEIGHT
Writes OUT_DIR/session.npz (the colour AOV at each step), session.json and
light_editor.png (a screenshot after the scripted edit).
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

KEY = "/World/Lights/Key"


def framebuffer_rgb(qimage) -> np.ndarray:
    """A QImage's pixels as (h, w, 3) uint8."""
    from PySide6.QtGui import QImage

    image = qimage.convertToFormat(QImage.Format_RGB888)
    row = image.bytesPerLine()
    data = np.frombuffer(image.constBits(), np.uint8, row * image.height())
    return data.reshape(image.height(), row)[:, :3 * image.width()].reshape(
        image.height(), image.width(), 3).copy()


def main(stage: str, out: str, width: int, height: int) -> None:
    from lightspeed.light_editor import build_editor, require_qt, set_default_surface_format

    QtCore, QtGui, QtWidgets = require_qt()
    from PySide6.QtTest import QTest

    set_default_surface_format()
    app = QtWidgets.QApplication([])

    def converge(window, timeout=600.0):
        start = time.perf_counter()
        while not (window.viewport.render_pass is not None
                   and window.viewport.render_pass.is_converged()):
            app.processEvents()
            if time.perf_counter() - start > timeout:
                raise SystemExit("the editor did not converge")
            time.sleep(0.002)
        app.processEvents()

    def action(window, name):
        window.findChild(QtGui.QAction, f"action:{name}").trigger()

    images, facts = {}, {}
    window = build_editor(stage, resolution=(width, height), samples=1)
    window.resize(1400, 800)
    window.show()
    converge(window)
    images["before"] = window.viewport.color.resolve()
    window.select_light(KEY)
    slider = window.panel.findChild(QtWidgets.QSlider, "field:inputs:intensity")
    attribute = window.lighting.stage.GetAttributeAtPath(f"{KEY}.inputs:intensity")
    facts["old"] = attribute.Get()
    QTest.keyClick(slider, QtCore.Qt.Key_PageUp)  # the artist's edit, through the slider
    converge(window)
    facts["value"] = attribute.Get()
    images["after"] = window.viewport.color.resolve()
    window.grab().save(os.path.join(out, "light_editor.png"))
    window.refresh_status()  # the status line updates on its own timer
    facts["status"] = window.status.text()
    action(window, "undo")
    converge(window)
    facts["undone_value"] = attribute.Get()
    images["undone"] = window.viewport.color.resolve()
    action(window, "redo")
    converge(window)
    images["redone"] = window.viewport.color.resolve()
    # Compare modes: the reference renders in the background, then the wipe
    # and the heat map are drawn from it.
    window.compare.setCurrentText("wipe")
    start = time.perf_counter()
    while window.viewport.reference_state != "ready":
        app.processEvents()
        if time.perf_counter() - start > 600:
            raise SystemExit("the reference render did not finish")
        time.sleep(0.01)
    app.processEvents()
    images["reference"] = window.viewport.reference
    images["wipe"] = framebuffer_rgb(window.viewport.grabFramebuffer())
    window.compare.setCurrentText("heat map")
    app.processEvents()
    images["heat_map"] = framebuffer_rgb(window.viewport.grabFramebuffer())
    window.compare.setCurrentText("preview")
    app.processEvents()
    images["preview_shown"] = framebuffer_rgb(window.viewport.grabFramebuffer())
    action(window, "save")
    window.close()
    again = build_editor(stage, resolution=(width, height), samples=1)
    again.show()
    converge(again)
    facts["reopened_value"] = again.lighting.stage.GetAttributeAtPath(
        f"{KEY}.inputs:intensity").Get()
    images["reopened"] = again.viewport.color.resolve()
    again.close()
    app.processEvents()
    np.savez(os.path.join(out, "session.npz"), **images)
    with open(os.path.join(out, "session.json"), "w") as f:
        json.dump(facts, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
