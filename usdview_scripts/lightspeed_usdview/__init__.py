"""Lightspeed in usdview: a PluginContainer adding a "Lightspeed" menu.

A thin shell over `lightspeed.usdview_commands` (tested there, without
usdview): "Bake Current Shot" bakes usdview's stage, camera and frame next to
the stage; "Live Preview" opens a window bound to usdview's open stage, so
light edits made in usdview re-shade progressively.  Enable it as the
README's "usdview" section says.
"""
from pxr import Tf
from pxr.Usdviewq import qt
from pxr.Usdviewq.plugin import PluginContainer

from lightspeed import usdview_commands


def _bake(usdview_api) -> None:
    layer = usdview_commands.bake_current_shot(usdview_api)
    usdview_api.statusMessage(f"Lightspeed: baked into {layer}", 8)


def _live_preview(usdview_api) -> None:
    windows = getattr(_live_preview, "windows", [])
    windows.append(usdview_commands.open_live_preview(usdview_api, qt))
    _live_preview.windows = windows  # usdview keeps no reference to our windows


class LightspeedPluginContainer(PluginContainer):
    """Registers the Lightspeed commands with usdview and puts them in a menu."""

    def registerPlugins(self, plugRegistry, usdviewApi):
        self._bake = plugRegistry.registerCommandPlugin(
            "LightspeedPluginContainer.bake", "Bake Current Shot", _bake)
        self._preview = plugRegistry.registerCommandPlugin(
            "LightspeedPluginContainer.livePreview", "Live Preview", _live_preview)

    def configureView(self, plugRegistry, plugUIBuilder):
        menu = plugUIBuilder.findOrCreateMenu("Lightspeed")
        menu.addItem(self._bake)
        menu.addItem(self._preview)


Tf.Type.Define(LightspeedPluginContainer)
