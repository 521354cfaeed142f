"""Registration of Lightspeed with USD's Plug registry.

USD discovers plugins from `plugInfo.json` files: a `"Type": "python"` plugin
names a Python module that Plug imports on `Load()`.  The declaration is one
file, `plugin/plugInfo.json` (`Root` = `.`, the package folder), shipped in the
wheel as package data; a source checkout's top-level `plugInfo.json` is a
Plug ``Includes`` file naming that folder, so the repository root registers
the same declaration.

Hosts can point `PXR_PLUGINPATH_NAME` at either directory
(`lightspeed plugin-path` prints it); importing `lightspeed` registers it too.
"""
from __future__ import annotations

import json
import os

PLUGIN_NAME = "lightspeed"
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def plug_info_directory() -> str:
    """The directory whose plugInfo.json declares this package: the
    repository root in a source checkout (its Includes file names the
    package folder), else the installed package's own folder."""
    checkout_root = os.path.dirname(_PACKAGE_DIR)
    if _includes_package(os.path.join(checkout_root, "plugInfo.json")):
        return checkout_root  # source checkout
    if os.path.isfile(os.path.join(_PACKAGE_DIR, "plugInfo.json")):
        return _PACKAGE_DIR  # installed package
    raise FileNotFoundError(
        f"no plugInfo.json in {_PACKAGE_DIR}: the lightspeed installation is incomplete"
    )


def _includes_package(path: str) -> bool:
    """Whether the plugInfo.json at ``path`` is a checkout's Includes file
    naming the package folder (a stray file beside site-packages is not)."""
    try:
        with open(path, encoding="utf-8") as f:
            includes = json.load(f).get("Includes", [])
    except (OSError, ValueError, AttributeError):
        return False
    if not os.path.isfile(os.path.join(_PACKAGE_DIR, "plugInfo.json")):
        return False
    folder = os.path.basename(_PACKAGE_DIR)
    return any(isinstance(entry, str) and os.path.normpath(entry).split(os.sep)[0] == folder
               for entry in includes)


def register_plugin():
    """Register the Lightspeed plugin with Plug (idempotent) and return it."""
    from pxr import Plug

    registry = Plug.Registry()
    plugin = registry.GetPluginWithName(PLUGIN_NAME)
    if plugin is None:
        registry.RegisterPlugins(plug_info_directory())
        plugin = registry.GetPluginWithName(PLUGIN_NAME)
    return plugin
