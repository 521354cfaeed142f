"""Lightspeed for USD: an interactive lighting preview presented as a
Hydra-style render delegate (Ragan-Kelley et al., "The Lightspeed Automatic
Interactive Lighting Preview System").

`plugin/` is the package root of `lightspeed`; the other top-level folders are
its subpackages (docs/architecture.md section 2).  Importing the package registers it with
USD's Plug registry, so a host that imports `lightspeed` finds it by name even
when `PXR_PLUGINPATH_NAME` does not point at it.
"""
from __future__ import annotations

from .plug_registration import plug_info_directory, register_plugin
# The class plugInfo.json's "LightspeedRendererPlugin" type names: Plug loads
# this module and a Hydra-style registry instantiates it.
from .renderer_plugin import LightspeedRendererPlugin

__version__ = "0.1.0"

__all__ = ["__version__", "LightspeedRendererPlugin", "plug_info_directory", "register_plugin"]
