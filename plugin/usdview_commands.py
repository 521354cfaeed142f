"""What the usdview plugin's commands do, without usdview (docs/architecture.md 3.7).

`usdview_scripts/lightspeed_usdview` is the thin shell usdview loads (a
`PluginContainer`); everything it calls lives here, written against the few
attributes of usdview's `UsdviewApi` it needs - ``stage``, ``frame`` and
``cameraPrim`` - so that it is tested with a stand-in object (usdview itself
is not installable on the test machines).

* `bake_current_shot` bakes usdview's stage for its current camera and frame
  into the layer next to the stage (`lightspeed.bake.bake_assets`);
* `LivePreview` binds a render delegate to usdview's *open* stage - the
  `UsdSceneDelegate` listens to the same `Usd.Stage` object, so edits made
  in usdview's attribute editor or its Python interpreter reach the preview
  - and `tick` runs one render-pass execution and returns the display image,
  which the window (`open_live_preview`) shows on a Qt timer.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
from lightspeed.delegate.render_pass import AovBinding
from lightspeed.specialize.diagnostics import LightspeedError


def usdview_shot(usdview_api: Any) -> tuple[Any, str | None, float]:
    """(stage, camera path or None, frame) of what usdview shows."""
    stage = getattr(usdview_api, "stage", None)
    if stage is None:
        raise LightspeedError("usdview has no stage open")
    camera = getattr(usdview_api, "cameraPrim", None)
    frame = getattr(usdview_api, "frame", None)
    frame = stage.GetStartTimeCode() if frame is None else _time_value(frame)
    return stage, (str(camera.GetPath()) if camera else None), frame


def _time_value(frame: Any) -> float:
    return float(frame.GetValue()) if hasattr(frame, "GetValue") else float(frame)


def bake_current_shot(usdview_api: Any, settings: dict[str, Any] | None = None,
                      progress=None) -> str:
    """Bake usdview's stage, camera and frame next to the stage; returns
    the bake layer's path."""
    from lightspeed.bake.bake_assets import bake_layer_path, write_bake
    from lightspeed.bake.bake_pipeline import bake_shot
    from lightspeed.bake.input_hashes import scene_input_hashes
    from lightspeed.delegate.render_delegate import bake_settings_for
    from lightspeed.delegate.scene_sync import sync_stage

    stage, camera, frame = usdview_shot(usdview_api)
    layer_path = stage.GetRootLayer().realPath
    if not layer_path:
        raise LightspeedError("usdview's stage has no file on disk to bake beside (an "
                              "anonymous layer): save it first")
    bake_settings = bake_settings_for(settings)
    scene = sync_stage(stage, frame=frame, camera_path=camera,
                       motion_samples=bake_settings.samples ** 2)
    bake, _ = bake_shot(scene, bake_settings, progress=progress)
    bake.input_hashes = scene_input_hashes(scene, bake_settings, bake_settings.editable)
    layer = bake_layer_path(layer_path)
    write_bake(bake, layer)
    return layer


class LivePreview:
    """A render delegate bound to usdview's open stage, frame and camera."""

    def __init__(self, usdview_api: Any, settings: dict[str, Any] | None = None):
        from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
        from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

        stage, camera, frame = usdview_shot(usdview_api)
        self.render_delegate = LightspeedRenderDelegate(settings)
        samples = int(self.render_delegate.get_render_setting("lightspeed:samples"))
        self.scene_delegate = UsdSceneDelegate(stage, camera_path=camera, frame=frame,
                                               motion_samples=samples * samples)
        self.render_pass = self.render_delegate.create_render_pass(self.scene_delegate)
        self.color = RenderBuffer(COLOR)

    def tick(self) -> np.ndarray | None:
        """One execution; the display image (h, w, 3 uint8), or None while
        the first bake runs."""
        self.render_pass.execute([AovBinding(COLOR, self.color)])
        if self.render_delegate.session is None:
            return None
        return self.render_delegate.display_image(self.render_pass.level)

    @property
    def status(self) -> str:
        stats = self.render_delegate.get_render_stats()
        if stats["bake_state"] != "ready":
            phase = stats["bake_progress"]
            return f"{stats['bake_state']}: {phase['phase']} {100 * phase['fraction']:.0f}%"
        return f"{self.render_pass.level}{' (converged)' if self.render_pass.is_converged() else ''}"

    def close(self) -> None:
        self.scene_delegate.close()
        self.render_delegate.release()


def open_live_preview(usdview_api: Any, qt: Any, settings: dict[str, Any] | None = None):
    """A window showing `LivePreview` of usdview's shot, refreshed on a Qt
    timer; ``qt`` is usdview's Qt module namespace (QtCore, QtGui,
    QtWidgets).  Returns the window (keep a reference)."""
    preview = LivePreview(usdview_api, settings)
    parent = getattr(usdview_api, "qMainWindow", None)
    window = qt.QtWidgets.QLabel(parent)
    window.setWindowFlags(qt.QtCore.Qt.Window)
    window.setWindowTitle("Lightspeed preview")
    timer = qt.QtCore.QTimer(window)

    def refresh() -> None:
        image = preview.tick()
        window.setToolTip(preview.status)
        if image is None:
            window.setText(preview.status)
            return
        rgb = np.ascontiguousarray(image)
        height, width = rgb.shape[:2]
        qimage = qt.QtGui.QImage(rgb.data, width, height, 3 * width,
                                 qt.QtGui.QImage.Format_RGB888).copy()
        window.setPixmap(qt.QtGui.QPixmap.fromImage(qimage))

    timer.timeout.connect(refresh)
    window.destroyed.connect(lambda *_: (timer.stop(), preview.close()))
    timer.start(16)
    window.show()
    window.lightspeed_preview = preview
    return window
