"""The interactive light editor: `lightspeed view STAGE` (issue 7).

A host like any other (docs/architecture.md 3.7): it edits the stage through the Usd
API - every edit into the lighting layer (lighting_layer.py) - and draws
what the render delegate returns.  The pieces:

* `PreviewViewport`, a `QOpenGLWidget` whose moderngl context *is* Qt's (the
  render delegate's graph renders in it); a timer executes the render pass
  with Qt's context current, one budget at a time, and `paintGL` draws the
  current level through the OCIO display transform, with the viewport's own
  exposure and gamma (never authored);
* the light list (mute by its check box, solo, add / duplicate / remove) and
  the attribute panel, generated from the selected light's UsdLux schema
  (`schema_fields`): a slider edits while it is dragged, one undo step per
  drag;
* compare modes: preview vs the reference render as a split wipe (the
  paper's Fig. 7-2) or an error heat map, the reference rendered on demand
  in a background thread;
* the status line: level reached, milliseconds per level, samples shaded,
  bake state (with a re-bake action and its progress).

**While a re-bake runs** (an edit the bake froze - camera, geometry, a
material's static input - or a resolution or sample setting changed) the
editor keeps working on the previous bake: the render delegate bakes in a
background thread (always, in the editor: a bake on the GUI thread would
freeze the window), the old preview keeps refining and taking light edits,
and the status line says "re-baking: <phase> <n>% (showing the previous
image)".  Installing the new bake compiles its shaders on the GUI thread;
the delegate reports that compile's progress to `progress_listener`, which
updates the status line and lets Qt repaint - and a paint then draws the
last image shown, held by the viewport, never a blank or a half-built
preview - until the new preview renders its first level.

Everything Qt-free a test needs - fields, the heat map, the wipe, the status
line's bake part, whether a window can open - is a plain function here.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom

from lightspeed.delegate.light_sync import LIGHT_SCHEMAS
from lightspeed.specialize.diagnostics import LightspeedError

# The attribute panel's fields, in the order shown: property name, label,
# slider range.  A light shows those its schema (applied APIs included)
# defines.
LIGHT_FIELDS = (
    ("inputs:intensity", "Intensity", (0.0, 100.0)),
    ("inputs:exposure", "Exposure", (-10.0, 10.0)),
    ("inputs:color", "Colour", None),
    ("inputs:enableColorTemperature", "Use colour temperature", None),
    ("inputs:colorTemperature", "Colour temperature (K)", (1000.0, 12000.0)),
    ("inputs:normalize", "Normalize", None),
    ("inputs:radius", "Radius", (0.0, 5.0)),
    ("inputs:width", "Width", (0.0, 10.0)),
    ("inputs:height", "Height", (0.0, 10.0)),
    ("inputs:length", "Length", (0.0, 10.0)),
    ("inputs:angle", "Angle", (0.0, 90.0)),
    ("inputs:shaping:cone:angle", "Cone angle", (0.0, 180.0)),
    ("inputs:shaping:cone:softness", "Cone softness", (0.0, 1.0)),
    ("inputs:shaping:focus", "Focus", (0.0, 20.0)),
    ("inputs:shadow:enable", "Shadows", None),
    ("inputs:shadow:color", "Shadow colour", None),
)
SLIDER_STEPS = 1000
COMPARE_MODES = ("preview", "wipe", "heat map")


@dataclass(frozen=True)
class FieldSpec:
    """One editable input of a light, as its schema defines it."""

    name: str
    label: str
    kind: str  # "float", "bool" or "color"
    value: Any
    value_range: tuple[float, float] | None


def schema_fields(prim: Usd.Prim) -> list[FieldSpec]:
    """The panel's fields for a light: `LIGHT_FIELDS` its prim definition
    (the concrete schema and its applied API schemas) has."""
    definition = prim.GetPrimDefinition()
    names = set(definition.GetPropertyNames())
    fields = []
    for name, label, value_range in LIGHT_FIELDS:
        if name not in names:
            continue
        type_name = definition.GetSchemaAttributeSpec(name).typeName
        kind = "bool" if type_name == Sdf.ValueTypeNames.Bool else \
            "color" if type_name == Sdf.ValueTypeNames.Color3f else "float"
        value = prim.GetAttribute(name).Get()
        if kind == "color":
            value = tuple(float(c) for c in value)
        elif kind == "float":
            value = float(value)
            low, high = value_range
            value_range = (min(low, value), max(high, value))  # an authored 500 still fits
        fields.append(FieldSpec(name, label, kind, value, value_range))
    return fields


def transform_fields(prim: Usd.Prim) -> tuple[Gf.Vec3d, Gf.Vec3f] | None:
    """(translate, rotateXYZ) when the light's xform ops are the common
    translate-then-rotate kind the panel edits; None otherwise."""
    ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
    kinds = [op.GetOpType() for op in ops]
    if kinds not in ([UsdGeom.XformOp.TypeTranslate],
                     [UsdGeom.XformOp.TypeTranslate, UsdGeom.XformOp.TypeRotateXYZ]):
        return None
    translate = ops[0].Get()
    rotate = ops[1].Get() if len(ops) > 1 else Gf.Vec3f(0.0, 0.0, 0.0)
    return Gf.Vec3d(translate), Gf.Vec3f(rotate)


def error_heat_map(preview: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(h, w, 3) uint8: per pixel |preview - reference| over the reference's
    mean brightness, black (0) through red to yellow-white (>= 25%)."""
    difference = np.abs(preview[..., :3] - reference[..., :3]).mean(axis=-1)
    scale = max(float(reference[..., :3].mean()), 1e-6)
    t = np.clip(difference / scale / 0.25, 0.0, 1.0)
    rgb = np.stack([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1), np.clip(3 * t - 2, 0, 1)],
                   axis=-1)
    return (rgb * 255 + 0.5).astype(np.uint8)


def wipe(left: np.ndarray, right: np.ndarray, position: float) -> np.ndarray:
    """``left`` left of the split at ``position`` (0..1 of the width),
    ``right`` beyond it, with a one-pixel white divide."""
    out = right.copy()
    split = int(round(position * left.shape[1]))
    out[:, :split] = left[:, :split]
    if 0 < split < out.shape[1]:
        out[:, split] = 255
    return out


SHOWING_PREVIOUS = "(showing the previous image)"
NO_DISPLAY = ("no display: set DISPLAY (X11) or WAYLAND_DISPLAY; on a machine without one, "
              "run it under a virtual X server (xvfb-run lightspeed view ...)")


def _phase_percent(progress: tuple[str, float]) -> str:
    phase, fraction = progress
    return f"{phase or 'starting'} {100 * max(0.0, min(1.0, float(fraction))):.0f}%"


def bake_status(state: str, bake_progress: tuple[str, float],
                compile_progress: tuple[str, float] | None = None,
                showing_previous: bool = False) -> str:
    """The status line's bake part.

    ``state`` is the render delegate's ``bake_state`` ("baking", "stale" or
    "ready"), ``bake_progress`` its bake thread's latest (phase, fraction),
    ``compile_progress`` the (phase, fraction) of a shader compile running
    now (installing a bake), or None.  ``showing_previous``: the viewport
    shows an image of an earlier bake meanwhile - a bake then is a
    *re*-bake, and the line says which image is up."""
    suffix = f" {SHOWING_PREVIOUS}" if showing_previous else ""
    if compile_progress is not None:
        return f"compiling shaders: {_phase_percent(compile_progress)}{suffix}"
    if state == "baking":
        verb = "re-baking" if showing_previous else "baking"
        return f"{verb}: {_phase_percent(bake_progress)}{suffix}"
    return "bake stale" if state == "stale" else "bake current"


def display_problem(environ: Mapping[str, str] | None = None,
                    platform: str | None = None) -> str | None:
    """Why Qt could not open a window here, in one line, or None.

    On Linux and the BSDs a window needs a display server: an X server
    (``DISPLAY``) or a Wayland compositor (``WAYLAND_DISPLAY``).  Without
    either Qt prints several lines and aborts the process, so `run_editor`
    asks first.  ``QT_QPA_PLATFORM`` set is the user's own choice of Qt
    platform, trusted as it is; Windows and macOS need no variable."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform.startswith(("win", "cygwin", "darwin")):
        return None
    if any(environ.get(key, "").strip()
           for key in ("QT_QPA_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")):
        return None
    return NO_DISPLAY


def require_qt():
    """PySide6, or a one-line error naming the extra that installs it."""
    try:
        from PySide6 import QtCore, QtGui, QtWidgets
    except ImportError as exc:
        raise LightspeedError("the light editor needs PySide6, which is not installed "
                              f"({exc}): pip install 'lightspeed-usd[viewer]' (the viewer "
                              "extra)") from None
    return QtCore, QtGui, QtWidgets


def set_default_surface_format() -> None:
    """GL 4.5 core for every Qt GL surface (before the QApplication)."""
    _, QtGui, _ = require_qt()
    fmt = QtGui.QSurfaceFormat()
    fmt.setVersion(4, 5)
    fmt.setProfile(QtGui.QSurfaceFormat.CoreProfile)
    QtGui.QSurfaceFormat.setDefaultFormat(fmt)


_QUAD_VERTEX = """
#version 430 core
out vec2 v_uv;
void main() {
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    v_uv = vec2(corner.x, 1.0 - corner.y);  // image rows run top to bottom
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}
"""
_QUAD_FRAGMENT = """
#version 430 core
in vec2 v_uv;
out vec4 f_color;
uniform sampler2D u_display;
uniform float u_gamma;
void main() {
    vec3 rgb = texture(u_display, v_uv).rgb;
    f_color = vec4(pow(max(rgb, vec3(0.0)), vec3(1.0 / u_gamma)), 1.0);
}
"""


def build_editor(stage_path: str, *, camera: str | None = None,
                 resolution: tuple[int, int] | None = None, samples: int = 2,
                 settings: dict[str, Any] | None = None, default_lights: str = "rig"):
    """The editor's main window for ``stage_path`` (a QApplication must
    exist; see `run_editor`)."""
    QtCore, QtGui, QtWidgets = require_qt()
    from PySide6.QtOpenGLWidgets import QOpenGLWidget

    from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
    from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
    from lightspeed.delegate.render_pass import AovBinding
    from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate
    from lightspeed.lighting_layer import LightingLayer

    class ViewportBuffer(RenderBuffer):
        """The viewport's colour buffer: it follows the bake's size.

        A host allocates its render buffers once, at the shot's size; a
        re-bake at another resolution would then not fit the buffer the
        render pass writes in the execute that installs it.  Like a Hydra
        host's buffers, which are re-allocated when the render size
        changes, this one re-allocates itself for an image of a new size."""

        def write(self, pixels: np.ndarray, level: str, converged: bool) -> bool:
            pixels = np.asarray(pixels)
            if self.allocated and pixels.shape[:2] != (self.height, self.width) \
                    and not self.is_mapped:
                self.allocate(pixels.shape[1], pixels.shape[0], self.descriptor)
            return super().write(pixels, level, converged)

    class PreviewViewport(QOpenGLWidget):
        """The preview in Qt's GL context (see the module docstring).

        The image on screen is *held*: each paint of a rendered level keeps
        the texture it drew (`_held`, the viewport's own, not the preview
        session's), and a paint that cannot draw the current preview - a
        new bake being installed, its shaders compiling, its first level not
        rendered yet - draws the held one.  So an edit that re-bakes never
        blanks the viewport: the previous image stays until the new bake's
        first level replaces it."""

        frame_shown = QtCore.Signal(str, int)  # level, graph version shown

        def __init__(self, lighting: LightingLayer, parent=None):
            super().__init__(parent)
            self.lighting = lighting
            self.ctx = None
            self.delegate = None
            self.render_pass = None
            self.color = ViewportBuffer(COLOR)
            # Called with a shader compile's (phase, fraction) while it
            # blocks this thread (the render delegate's progress_listener).
            self.compile_listener: Callable[[str, float], None] | None = None
            self.executing = False  # inside the render pass's execute
            self.ticks_done = 0  # executions finished (or failed)
            self._frame_session = None  # the preview session that rendered render_pass.level
            self._held: tuple[Any, tuple[int, int]] | None = None  # (texture, size) last drawn
            self.exposure, self.gamma = 0.0, 1.0
            self.ocio = {"config": "", "display": "", "view": ""}
            self.compare_mode, self.wipe_position = "preview", 0.5
            self.reference: np.ndarray | None = None
            self.reference_state = "none"
            self._display = None
            self._display_key = None
            self._overlay = None
            self.tick_seconds: list[float] = []
            self._shown: tuple | None = None  # (level, graph version) last painted
            self.timer = QtCore.QTimer(self)
            self.timer.timeout.connect(self.tick)

        def initializeGL(self) -> None:
            import moderngl

            self.ctx = moderngl.create_context(require=430)  # Qt's context, attached
            options = {"lightspeed:samples": samples, **(settings or {})}
            if resolution:
                options["lightspeed:resolution"] = tuple(resolution)
            # Always: a bake on this (the GUI) thread would freeze the window.
            options["lightspeed:bakeInBackground"] = True
            self.delegate = LightspeedRenderDelegate(options, ctx=self.ctx)
            # Set even where the delegate does not report compiles (yet).
            self.delegate.progress_listener = self.compile_listener
            scene = UsdSceneDelegate(self.lighting.stage,
                                     camera_path=camera or self.lighting.defaults.camera_path,
                                     resolution=resolution, motion_samples=samples * samples)
            self.scene_delegate = scene
            self.render_pass = self.delegate.create_render_pass(scene)
            self.quad = self.ctx.program(vertex_shader=_QUAD_VERTEX,
                                         fragment_shader=_QUAD_FRAGMENT)
            self.vao = self.ctx.vertex_array(self.quad, [])
            self.timer.start(0)

        def tick(self) -> None:
            """One bounded execution, Qt's context current.

            Never re-entered: a compile reporting its progress lets Qt
            process events - this timer's among them - in the middle of an
            execute."""
            if self.render_pass is None or self.executing:
                return
            clock = time.perf_counter()
            executions = self.render_pass.executions
            self.executing = True
            self.makeCurrent()
            try:
                self.render_pass.execute([AovBinding(COLOR, self.color)])
            finally:
                self.doneCurrent()
                self.executing = False
                self.ticks_done += 1
            self.tick_seconds.append(time.perf_counter() - clock)
            delegate = self.delegate
            session = delegate.session
            if session is not None and self.render_pass.executions > executions:
                self._frame_session = session  # its level is rendered: paintable
            shown = None if session is None or session is not self._frame_session else \
                (id(session), self.render_pass.level, session.graph.version)
            if shown is not None and shown != self._shown:
                self._shown = shown  # repaint only a new image (settings repaint themselves)
                self.update()
            # Idle when converged, or when only a background bake is left to
            # wait for (polled, not spun: the bake thread gets the CPU); a
            # notice (an edit) restarts the timer.
            waiting = delegate.get_render_stats()["bake_state"] == "baking" and (
                session is None
                or (self.render_pass.level == delegate.get_render_setting(
                    "lightspeed:refinementLevel")
                    and not self.scene_delegate.has_pending_changes()))
            self.timer.setInterval(50 if waiting or self.render_pass.is_converged() else 0)

        @property
        def has_image(self) -> bool:
            """Whether a rendered image is on screen (held; see the class)."""
            return self._held is not None

        def paintGL(self) -> None:
            target = self.ctx.detect_framebuffer()  # Qt's, bound for this paint
            session = self.delegate.session if self.delegate is not None else None
            # The current preview only when it rendered the level named and
            # no execute is half-way (a paint from inside a compile).
            live = not self.executing and session is not None and \
                session is self._frame_session and self.render_pass.level is not None
            if live:
                texture = self._display_texture(session)  # binds its own target
                self._held = (texture, (session.bake.width, session.bake.height))
            texture, (w, h) = self._held if self._held is not None else (None, (0, 0))
            target.use()
            self.ctx.disable(self.ctx.BLEND)
            self.ctx.clear(0.1, 0.1, 0.1, 1.0)
            if texture is None:
                return  # nothing rendered yet: the first bake runs
            scale = min(self.width() * self.devicePixelRatio() / w,
                        self.height() * self.devicePixelRatio() / h)
            vw, vh = int(w * scale), int(h * scale)
            vx = (int(self.width() * self.devicePixelRatio()) - vw) // 2
            vy = (int(self.height() * self.devicePixelRatio()) - vh) // 2
            target.viewport = (vx, vy, vw, vh)
            texture.use(0)
            self.quad["u_display"] = 0
            self.quad["u_gamma"] = float(self.gamma)
            self.vao.render(self.ctx.TRIANGLE_STRIP, vertices=4)
            if live:
                self.frame_shown.emit(self.render_pass.level, session.graph.version)

        def _display_texture(self, session):
            from lightspeed.graph.display_transform import DisplayTransform

            key = tuple(self.ocio.values())
            if self._display is None or self._display_key != key:
                if self._display is not None:
                    self._display.release()
                self._display = DisplayTransform(self.ctx, self.ocio["config"] or None,
                                                 self.ocio["display"] or None,
                                                 self.ocio["view"] or None)
                self._display_key = key
            self._display.run(session.graph.level_image(self.render_pass.level),
                              2.0 ** self.exposure)
            if self.compare_mode == "preview" or self.reference is None or \
                    self.reference.shape[:2] != (session.bake.height, session.bake.width):
                return self._display.texture  # (a reference of an earlier bake's size: none)
            preview = self._display.read_rgb8()
            if self.compare_mode == "wipe":
                self._display.run(self._reference_texture(), 2.0 ** self.exposure)
                composite = wipe(self._display.read_rgb8(), preview, self.wipe_position)
            else:
                composite = error_heat_map(self.color.resolve(), self.reference)
            return self._upload_overlay(composite)

        def _reference_texture(self):
            h, w = self.reference.shape[:2]
            if getattr(self, "_reference_tex", None) is None:
                self._reference_tex = self.ctx.texture((w, h), 4, dtype="f4")
            self._reference_tex.write(np.ascontiguousarray(self.reference, np.float32).tobytes())
            return self._reference_tex

        def _upload_overlay(self, rgb: np.ndarray):
            h, w = rgb.shape[:2]
            rgba = np.concatenate([rgb, np.full((h, w, 1), 255, np.uint8)], axis=-1)
            if self._overlay is None or self._overlay.size != (w, h):
                self._overlay = self.ctx.texture((w, h), 4)
            self._overlay.write(np.ascontiguousarray(rgba).tobytes())
            return self._overlay

        def compute_reference(self, done) -> None:
            """The reference render of the current lights, in a thread."""
            from lightspeed.bake.reference_render import ReferenceSettings, render_reference

            session, bake = self.delegate.session, self.delegate.bake
            lights = tuple(light for _, light in sorted(session.scene_lights.values(),
                                                        key=lambda entry: entry[0]))
            scene = replace(self.delegate.scene, lights=lights)
            settings = ReferenceSettings(resolution=(bake.width, bake.height),
                                         samples=bake.settings.samples,
                                         light_samples=bake.settings.light_samples)
            self.reference_state = "rendering"

            def work():
                result = render_reference(scene, settings)
                self.reference = result.beauty
                self.reference_state = "ready"
                done()

            threading.Thread(target=work, name="lightspeed-reference", daemon=True).start()

        def release(self) -> None:
            self.timer.stop()
            if self.delegate is not None:
                self.makeCurrent()
                try:
                    self.scene_delegate.close()
                    self.delegate.release()
                finally:
                    self.doneCurrent()
                self.delegate = None

    class LightEditor(QtWidgets.QMainWindow):
        """The window: viewport, light list, attribute panel, status line."""

        def __init__(self) -> None:
            super().__init__()
            self.setWindowTitle(f"Lightspeed - {stage_path}")
            self.lighting = LightingLayer.open(stage_path, camera=camera, resolution=resolution,
                                               default_lights=default_lights)
            self.viewport = PreviewViewport(self.lighting, self)
            self.viewport.compile_listener = self.show_compile_progress
            self._last_pump = 0.0
            # The listener's last report and the viewport's tick count then.
            self._compile_report: tuple[tuple[str, float], int] | None = None
            self.viewport.setMinimumSize(320, 180)
            self.setCentralWidget(self.viewport)
            self._build_lights_dock()
            self._build_panel_dock()
            self._build_actions()
            self.status = QtWidgets.QLabel("opening")
            self.statusBar().addWidget(self.status, 1)
            self._last_samples = 0
            self._status_timer = QtCore.QTimer(self)
            self._status_timer.timeout.connect(self.refresh_status)
            self._status_timer.start(100)
            self._listener = None
            from pxr import Tf

            self._listener = Tf.Notice.Register(Usd.Notice.ObjectsChanged, self._on_stage,
                                                self.lighting.stage)
            self.refresh_lights()

        # ------------------------------------------------------ building
        def _build_lights_dock(self) -> None:
            dock = QtWidgets.QDockWidget("Lights", self)
            body = QtWidgets.QWidget()
            layout = QtWidgets.QVBoxLayout(body)
            self.light_list = QtWidgets.QListWidget()
            self.light_list.setObjectName("lights")
            self.light_list.currentItemChanged.connect(lambda *_: self.refresh_panel())
            self.light_list.itemChanged.connect(lambda *_: self._apply_mute())
            layout.addWidget(self.light_list)
            row = QtWidgets.QHBoxLayout()
            for label, slot in (("Solo", self.solo), ("Add", self.add_light),
                                ("Duplicate", self.duplicate_light),
                                ("Remove", self.remove_light)):
                button = QtWidgets.QPushButton(label)
                button.setObjectName(f"button:{label.lower()}")
                button.clicked.connect(slot)
                row.addWidget(button)
            self.add_type = QtWidgets.QComboBox()
            self.add_type.addItems(sorted({name for name in LIGHT_SCHEMAS if "_" not in name}))
            layout.addLayout(row)
            layout.addWidget(self.add_type)
            dock.setWidget(body)
            dock.setMaximumWidth(300)
            self.addDockWidget(QtCore.Qt.LeftDockWidgetArea, dock)

        def _build_panel_dock(self) -> None:
            dock = QtWidgets.QDockWidget("Attributes", self)
            self.panel = QtWidgets.QWidget()
            self.panel_layout = QtWidgets.QFormLayout(self.panel)
            scroll = QtWidgets.QScrollArea()
            scroll.setWidgetResizable(True)
            scroll.setWidget(self.panel)
            dock.setWidget(scroll)
            dock.setMinimumWidth(380)
            self.addDockWidget(QtCore.Qt.RightDockWidgetArea, dock)

        def _build_actions(self) -> None:
            bar = self.addToolBar("Lightspeed")
            for label, key, slot in (("Undo", QtGui.QKeySequence.Undo, self.undo),
                                     ("Redo", QtGui.QKeySequence.Redo, self.redo),
                                     ("Save", QtGui.QKeySequence.Save, self.save),
                                     ("Save As...", QtGui.QKeySequence.SaveAs, self.save_as),
                                     ("Re-bake", None, self.rebake)):
                action = QtGui.QAction(label, self)
                action.setObjectName(f"action:{label.lower().rstrip('.')}")
                if key is not None:
                    action.setShortcut(key)
                action.triggered.connect(slot)
                bar.addAction(action)
                self.addAction(action)
            self.compare = QtWidgets.QComboBox()
            self.compare.setObjectName("compare")
            self.compare.addItems(COMPARE_MODES)
            self.compare.currentTextChanged.connect(self.set_compare_mode)
            bar.addWidget(QtWidgets.QLabel(" Compare "))
            bar.addWidget(self.compare)
            self.display = QtWidgets.QComboBox()
            self.view = QtWidgets.QComboBox()
            self._fill_ocio()
            self.display.currentTextChanged.connect(self._ocio_changed)
            self.view.currentTextChanged.connect(self._ocio_changed)
            bar.addWidget(QtWidgets.QLabel(" Display "))
            bar.addWidget(self.display)
            bar.addWidget(self.view)
            self.exposure = QtWidgets.QDoubleSpinBox()
            self.exposure.setRange(-10, 10)
            self.exposure.setSingleStep(0.25)
            self.exposure.valueChanged.connect(self._viewport_exposure)
            self.gamma = QtWidgets.QDoubleSpinBox()
            self.gamma.setRange(0.2, 5.0)
            self.gamma.setValue(1.0)
            self.gamma.setSingleStep(0.1)
            self.gamma.valueChanged.connect(self._viewport_gamma)
            bar.addWidget(QtWidgets.QLabel(" Exposure "))
            bar.addWidget(self.exposure)
            bar.addWidget(QtWidgets.QLabel(" Gamma "))
            bar.addWidget(self.gamma)

        def _fill_ocio(self) -> None:
            import PyOpenColorIO as ocio

            # The config the display transform uses: $OCIO, else OCIO's built-in default.
            self.ocio_config = ocio.Config.CreateFromFile(os.environ.get("OCIO")
                                                          or "ocio://default")
            self.display.addItems(list(self.ocio_config.getDisplays()))
            self.display.setCurrentText(self.ocio_config.getDefaultDisplay())
            self._fill_views()

        def _fill_views(self) -> None:
            config = self.ocio_config
            display = self.display.currentText()
            self.view.blockSignals(True)
            self.view.clear()
            self.view.addItems(list(config.getViews(display)))
            self.view.setCurrentText(config.getDefaultView(display))
            self.view.blockSignals(False)

        # --------------------------------------------------- the stage
        def _on_stage(self, notice, sender) -> None:
            # A light added, removed or renamed: the list follows (later,
            # outside USD's notice delivery).
            # (A first opinion on an input resyncs only that property: the
            # panel - and the slider being dragged - stays.)
            if any(p.IsPrimPath() or p.IsAbsoluteRootPath() for p in notice.GetResyncedPaths()):
                QtCore.QTimer.singleShot(0, self.refresh_lights)
            self.viewport.timer.setInterval(0)

        def lights(self) -> list[Usd.Prim]:
            return [p for p in self.lighting.stage.Traverse()
                    if p.GetTypeName() in LIGHT_SCHEMAS]

        def refresh_lights(self) -> None:
            current = self.selected_light()
            muted = self._muted()
            self.light_list.blockSignals(True)
            self.light_list.clear()
            for prim in self.lights():
                item = QtWidgets.QListWidgetItem(str(prim.GetPath()))
                item.setFlags(item.flags() | QtCore.Qt.ItemIsUserCheckable)
                item.setCheckState(QtCore.Qt.Unchecked if str(prim.GetPath()) in muted
                                   else QtCore.Qt.Checked)
                self.light_list.addItem(item)
                if str(prim.GetPath()) == current:
                    self.light_list.setCurrentItem(item)
            self.light_list.blockSignals(False)
            self.refresh_panel()

        def selected_light(self) -> str | None:
            item = self.light_list.currentItem() if hasattr(self, "light_list") else None
            return item.text() if item is not None else None

        def select_light(self, path: str) -> None:
            for i in range(self.light_list.count()):
                if self.light_list.item(i).text() == path:
                    self.light_list.setCurrentRow(i)
                    return
            raise LightspeedError(f"{path}: not in the light list")

        def _muted(self) -> set[str]:
            return {self.light_list.item(i).text() for i in range(self.light_list.count())
                    if self.light_list.item(i).checkState() == QtCore.Qt.Unchecked}

        def _apply_mute(self) -> None:
            self.lighting.set_muted(self._muted())

        def solo(self) -> None:
            chosen = self.selected_light()
            self.light_list.blockSignals(True)
            for i in range(self.light_list.count()):
                item = self.light_list.item(i)
                item.setCheckState(QtCore.Qt.Checked if item.text() == chosen or not chosen
                                   else QtCore.Qt.Unchecked)
            self.light_list.blockSignals(False)
            self._apply_mute()

        def _free_path(self, base: str) -> str:
            """``base``, or ``base2``, ``base3``... the first no prim uses."""
            path, n = base, 1
            while self.lighting.stage.GetPrimAtPath(path):
                n += 1
                path = f"{base}{n}"
            return path

        def add_light(self) -> None:
            schema = self.add_type.currentText()
            self.lighting.add_light(self._free_path(f"/World/Lights/New{schema}"), schema)

        def duplicate_light(self) -> None:
            source = self.selected_light()
            if source:
                self.lighting.duplicate_light(source, self._free_path(f"{source}Copy"))

        def remove_light(self) -> None:
            source = self.selected_light()
            if source:
                self.lighting.remove_light(source)

        # ------------------------------------------------------ panel
        def refresh_panel(self) -> None:
            while self.panel_layout.rowCount():
                self.panel_layout.removeRow(0)
            path = self.selected_light()
            prim = self.lighting.stage.GetPrimAtPath(path) if path else None
            if not prim or not prim.IsActive():
                return
            for spec in schema_fields(prim):
                self.panel_layout.addRow(spec.label, self._field(f"{path}.{spec.name}", spec))
            transform = transform_fields(prim)
            if transform is not None:
                ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
                for op, values, label in zip(ops, transform, ("Translate", "Rotate XYZ")):
                    self.panel_layout.addRow(label, self._vector(str(op.GetAttr().GetPath()),
                                                                 values))

        def _field(self, attr_path: str, spec: FieldSpec):
            if spec.kind == "bool":
                box = QtWidgets.QCheckBox()
                box.setObjectName(f"field:{spec.name}")
                box.setChecked(bool(spec.value))
                box.toggled.connect(lambda on: self.lighting.set(attr_path, bool(on)))
                return box
            if spec.kind == "color":
                button = QtWidgets.QPushButton("pick...")
                button.setObjectName(f"field:{spec.name}")

                def pick():
                    old = QtGui.QColor.fromRgbF(*[min(max(c, 0.0), 1.0) for c in spec.value])
                    color = QtWidgets.QColorDialog.getColor(old, self, spec.label)
                    if color.isValid():
                        self.lighting.set(attr_path, Gf.Vec3f(color.redF(), color.greenF(),
                                                              color.blueF()))
                button.clicked.connect(pick)
                return button
            low, high = spec.value_range
            row = QtWidgets.QWidget()
            layout = QtWidgets.QHBoxLayout(row)
            layout.setContentsMargins(0, 0, 0, 0)
            slider = QtWidgets.QSlider(QtCore.Qt.Horizontal)
            slider.setObjectName(f"field:{spec.name}")
            slider.setRange(0, SLIDER_STEPS)
            slider.setPageStep(SLIDER_STEPS // 10)
            spin = QtWidgets.QDoubleSpinBox()
            spin.setRange(low, high)
            spin.setDecimals(3)
            spin.setValue(spec.value)
            to_slider = (lambda v: int(round((v - low) / (high - low) * SLIDER_STEPS))
                         if high > low else 0)
            slider.setValue(to_slider(spec.value))

            def slid(position: int) -> None:
                value = low + (high - low) * position / SLIDER_STEPS
                spin.blockSignals(True)
                spin.setValue(value)
                spin.blockSignals(False)
                self.lighting.set(attr_path, float(value))

            slider.sliderPressed.connect(lambda: self.lighting.begin_gesture(f"drag {attr_path}"))
            slider.sliderReleased.connect(self.lighting.end_gesture)
            slider.valueChanged.connect(slid)

            def typed(value: float) -> None:
                slider.blockSignals(True)
                slider.setValue(to_slider(value))
                slider.blockSignals(False)
                self.lighting.set(attr_path, float(value))
            spin.valueChanged.connect(typed)
            layout.addWidget(slider, 1)
            layout.addWidget(spin)
            return row

        def _vector(self, attr_path: str, values) -> Any:
            row = QtWidgets.QWidget()
            layout = QtWidgets.QHBoxLayout(row)
            layout.setContentsMargins(0, 0, 0, 0)
            boxes = []
            for i, value in enumerate(values):
                box = QtWidgets.QDoubleSpinBox()
                box.setObjectName(f"field:{attr_path.split('.')[-1]}:{i}")
                box.setRange(-1e4, 1e4)
                box.setDecimals(3)
                box.setValue(float(value))
                boxes.append(box)
                layout.addWidget(box)
            vector = type(values)

            def changed(_):
                self.lighting.set(attr_path, vector(*[b.value() for b in boxes]))
            for box in boxes:
                box.valueChanged.connect(changed)
            return row

        # ---------------------------------------------------- actions
        def undo(self) -> None:
            self.lighting.undo()
            self.refresh_panel()

        def redo(self) -> None:
            self.lighting.redo()
            self.refresh_panel()

        def save(self) -> None:
            path = self.lighting.save()
            self.statusBar().showMessage(f"saved {path}", 5000)

        def save_as(self) -> None:
            path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save the lit shot as", "",
                                                            "USD (*.usda *.usdc *.usd)")
            if path:
                self.lighting.save_as(path)

        def rebake(self) -> None:
            if self.viewport.delegate is not None:
                self.viewport.delegate.rebake()
                self.viewport.timer.setInterval(0)

        def set_compare_mode(self, mode: str) -> None:
            self.viewport.compare_mode = mode
            if mode != "preview" and self.viewport.reference_state == "none" and \
                    self.viewport.delegate is not None and \
                    self.viewport.delegate.session is not None:
                self.viewport.compute_reference(
                    lambda: QtCore.QTimer.singleShot(0, self.viewport.update))
            self.viewport.update()

        def _ocio_changed(self, *_):
            if self.sender() is self.display:
                self._fill_views()
            self.viewport.ocio.update(display=self.display.currentText(),
                                      view=self.view.currentText())
            self.viewport.update()

        def _viewport_exposure(self, value: float) -> None:
            self.viewport.exposure = value
            self.viewport.update()

        def _viewport_gamma(self, value: float) -> None:
            self.viewport.gamma = value
            self.viewport.update()

        # ----------------------------------------------------- status
        def show_compile_progress(self, phase: str, fraction: float) -> None:
            """The render delegate's ``progress_listener``: a shader compile
            (installing a bake) has reached ``phase``, ``fraction`` done.

            The compile blocks this thread, so the status line is set here
            and Qt gets to repaint (at most every 30 ms): user input is held
            back - no edit lands in a half-installed bake - and the viewport
            draws its held image (`PreviewViewport`).  The report stands
            until the viewport's execute (the install) is over."""
            self._compile_report = ((str(phase), float(fraction)), self.viewport.ticks_done)
            self.refresh_status()
            now = time.perf_counter()
            if now - self._last_pump < 0.03 and fraction < 1.0:
                return
            self._last_pump = now
            QtWidgets.QApplication.processEvents(QtCore.QEventLoop.ExcludeUserInputEvents)
            if self.viewport.executing:
                self.viewport.makeCurrent()  # painting may have made another context current

        def refresh_status(self) -> None:
            """The status line: the bake's part (`bake_status`), then the
            preview's level, times and samples, and the reference's state.

            A shader compile shows while it runs: the listener's report
            until the execute it came from is over, else the delegate's
            ``compile_progress`` while an execute runs (the compile blocks
            this thread, so outside an execute none runs - the attribute
            keeps the last compile's end)."""
            delegate, render_pass = self.viewport.delegate, self.viewport.render_pass
            if delegate is None:
                return
            compile_progress = None
            report = self._compile_report
            if report is not None and report[1] == self.viewport.ticks_done:
                compile_progress = report[0]
            elif self.viewport.executing:
                compile_progress = getattr(delegate, "compile_progress", None)
            stats = delegate.get_render_stats()
            progress = stats["bake_progress"]
            parts = [bake_status(stats["bake_state"], (progress["phase"], progress["fraction"]),
                                 compile_progress, self.viewport.has_image)]
            if delegate.session is not None:
                shaded = delegate.session.graph.samples_shaded
                if shaded < self._last_samples:
                    self._last_samples = 0  # a new bake's preview counts afresh
                levels = ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in
                                   render_pass.last_seconds.items() if k != "total")
                parts += [f"level {render_pass.level}"
                          + (" (converged)" if render_pass.is_converged() else ""),
                          levels or "-", f"{shaded - self._last_samples:,} samples shaded"]
                self._last_samples = shaded
            if self.viewport.reference_state != "none":
                parts.append(f"reference {self.viewport.reference_state}")
            self.status.setText("  |  ".join(parts))

        def closeEvent(self, event) -> None:
            if self.viewport.executing:
                # Asked from inside a compile (its progress lets Qt process
                # events): close once the execute is over.
                event.ignore()
                QtCore.QTimer.singleShot(0, self.close)
                return
            self._status_timer.stop()
            if self._listener is not None:
                self._listener.Revoke()
                self._listener = None
            self.viewport.release()
            super().closeEvent(event)

    return LightEditor()


def run_editor(stage_path: str, *, camera: str | None = None,
               resolution: tuple[int, int] | None = None, samples: int = 2,
               default_lights: str = "rig") -> int:
    """`lightspeed view`: the editor until its window closes.

    Without PySide6 or without a display this raises a one-line
    `LightspeedError` (see `require_qt`, `display_problem`) before Qt is
    started: Qt itself would abort the process with several lines."""
    QtCore, QtGui, QtWidgets = require_qt()
    app = QtWidgets.QApplication.instance()
    if app is None:
        problem = display_problem()
        if problem is not None:
            raise LightspeedError(problem)
    set_default_surface_format()
    app = app or QtWidgets.QApplication([])
    window = build_editor(stage_path, camera=camera, resolution=resolution, samples=samples,
                          default_lights=default_lights)
    window.resize(1400, 800)
    window.show()
    return app.exec()
