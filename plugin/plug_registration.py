"""Registration of Lightspeed with USD's Plug registry.

USD discovers plugins from `plugInfo.json` files: a `"Type": "python"` plugin
names a Python module that Plug imports on `Load()`.  Two layouts ship the
same declaration:

* a source checkout: `plugInfo.json` at the repository root, `Root` = `plugin`;
* an installed wheel: `lightspeed/plugInfo.json` inside the package, written by
  the build from the root file with `Root` = `.`.

Hosts can point `PXR_PLUGINPATH_NAME` at either directory
(`lightspeed plugin-path` prints it); importing `lightspeed` registers it too.
"""
from __future__ import annotations

import os

PLUGIN_NAME = "lightspeed"
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def plug_info_directory() -> str:
    """The directory holding the plugInfo.json that declares this package."""
    if os.path.isfile(os.path.join(_PACKAGE_DIR, "plugInfo.json")):
        return _PACKAGE_DIR  # installed wheel
    checkout_root = os.path.dirname(_PACKAGE_DIR)
    if os.path.isfile(os.path.join(checkout_root, "plugInfo.json")):
        return checkout_root  # source checkout
    raise FileNotFoundError(
        f"no plugInfo.json next to {_PACKAGE_DIR} or in {checkout_root}: "
        "the lightspeed installation is incomplete"
    )


def register_plugin():
    """Register the Lightspeed plugin with Plug (idempotent) and return it."""
    from pxr import Plug

    registry = Plug.Registry()
    plugin = registry.GetPluginWithName(PLUGIN_NAME)
    if plugin is None:
        registry.RegisterPlugins(plug_info_directory())
        plugin = registry.GetPluginWithName(PLUGIN_NAME)
    return plugin
