"""The renderer plugin and its registry (HdRendererPlugin and
HdRendererPluginRegistry, docs/architecture.md 3.7).

Hydra finds renderers through USD's Plug: a plugin's `plugInfo.json`
declares a type with ``bases``, a ``displayName`` and a ``priority``, and
``HfPluginRegistry::_DiscoverPlugins`` lists every type Plug knows derived
from ``HdRendererPlugin``; selecting one instantiates it through the C++
factory that ``HdRendererPluginRegistry::Define<T>()`` set on its TfType.  A
Python class has no such factory, so Lightspeed must not claim that base: a
real Hydra (usdview's renderer menu) would list it and then fail with "Plugin
... is missing TfType registration".  Lightspeed's type therefore derives from
a base of its own, ``LightspeedRendererPluginBase``, and keeps the Hydra-like
metadata for this registry.

`renderer_plugins` lists both kinds Plug knows - from ``PXR_PLUGINPATH_NAME``
and from installed packages - ranked exactly as Hydra ranks them
(``Hf_PluginEntry::operator<``: ascending priority, ties by type name,
bytewise): renderers written in Python (derived from
``LightspeedRendererPluginBase``), which `create_renderer_plugin` loads and
instantiates, and, read-only, the C++ ``HdRendererPlugin`` types of a full USD
build, which only a Hydra host can create.  As in Hydra, a declaration
without a non-empty ``displayName`` or an integer ``priority`` is left out and
reported.  `default_renderer_plugin` is ``GetDefaultPluginId``: the first
renderer in that order that can be created here and says it is supported.

`LightspeedRendererPlugin.is_supported` answers honestly: the preview needs
an OpenGL 4.3 context, so without one it is unsupported, with the reason.
"""
from __future__ import annotations

import importlib
import warnings
from dataclasses import dataclass
from typing import Any, NamedTuple

from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

# The base plugInfo.json gives Lightspeed's renderer type, and any renderer
# written in Python for this registry: nothing a Hydra host looks for.
LIGHTSPEED_RENDERER_PLUGIN_BASE = "LightspeedRendererPluginBase"
# Hydra's C++ base (a TfType its libhd defines): types derived from it are
# what HdRendererPluginRegistry lists and instantiates.
HD_RENDERER_PLUGIN = "HdRendererPlugin"


@dataclass(frozen=True)
class RendererPluginInfo:
    """One entry of the registry: Hydra's HfPluginDesc (the id, the display
    name a menu shows, the priority that ranks it) and where Plug found it.

    ``instantiable`` is true for a renderer written in Python (a type derived
    from ``LightspeedRendererPluginBase``); a C++ ``HdRendererPlugin`` is
    listed so a host sees what its Hydra offers, but only Hydra can create it.
    """

    id: str  # the type name, e.g. "LightspeedRendererPlugin"
    display_name: str
    priority: int
    plugin_name: str
    plugin_path: str
    instantiable: bool = True


class Support(NamedTuple):
    """Whether a renderer can run here, and why not (IsSupported)."""

    supported: bool
    reason: str

    def __bool__(self) -> bool:
        return self.supported


def renderer_plugins(diagnostics: Diagnostics | None = None) -> list[RendererPluginInfo]:
    """Every renderer plugin Plug knows, ranked as Hydra's HfPluginRegistry
    ranks them; incomplete declarations are left out and reported."""
    from pxr import Plug, Tf

    from .plug_registration import register_plugin

    register_plugin()  # an installed or imported lightspeed is always known
    registry = Plug.Registry()
    python_base = Tf.Type.FindByName(LIGHTSPEED_RENDERER_PLUGIN_BASE)
    hydra_base = Tf.Type.FindByName(HD_RENDERER_PLUGIN)
    found = []
    for type_ in _derived_types(python_base, hydra_base):
        plugin = registry.GetPluginForType(type_)
        meta = (plugin.GetMetadataForType(type_) if plugin is not None else None) or {}
        display_name, priority = meta.get("displayName"), meta.get("priority")
        missing = _incomplete(display_name, priority)
        if missing:
            _report(diagnostics, plugin.path if plugin is not None else type_.typeName,
                    f"renderer plugin {type_.typeName}: type information incomplete "
                    f"({missing}); left out, as Hydra leaves it out")
            continue
        # Python creates what a Python module declares under our base; a type
        # Hydra would list is Hydra's to create, whatever else it claims.
        instantiable = (plugin.isPythonModule
                        and not python_base.isUnknown and type_.IsA(python_base)
                        and not (not hydra_base.isUnknown and type_.IsA(hydra_base)))
        found.append(RendererPluginInfo(type_.typeName, display_name, priority, plugin.name,
                                        plugin.path, instantiable))
    return sorted(found, key=_hydra_order)


def find_renderer_plugin(name: str,
                         diagnostics: Diagnostics | None = None) -> RendererPluginInfo:
    """A renderer by id (as Hydra's registry takes it) or display name (as
    usdview's ``--renderer`` does): the first in rank order that matches."""
    plugins = renderer_plugins(diagnostics)
    for info in plugins:
        if name in (info.id, info.display_name):
            return info
    known = ", ".join(f"{p.id} ({p.display_name!r})" for p in plugins) or "none"
    raise LightspeedError(f"renderer plugin {name!r} not found (Plug knows: {known})")


def create_renderer_plugin(name: str, diagnostics: Diagnostics | None = None) -> Any:
    """Load the Python plugin declaring ``name`` and instantiate its class
    (a C++ Hydra renderer is refused, with the reason)."""
    return _instantiate(find_renderer_plugin(name, diagnostics))


def default_renderer_plugin(gpu_enabled: bool = True,
                            diagnostics: Diagnostics | None = None
                            ) -> RendererPluginInfo | None:
    """The first renderer in rank order that can be created here and is
    supported (HdRendererPluginRegistry::GetDefaultPluginId); ``None`` if
    none is.  Renderers after it are not loaded."""
    for info in renderer_plugins(diagnostics):
        if not info.instantiable:
            continue  # Hydra's to create: its registry would find no factory here
        try:
            plugin = _instantiate(info)
        except LightspeedError as exc:
            _report(diagnostics, info.plugin_path, f"renderer plugin {info.id} cannot be "
                    f"created, so it cannot be the default: {exc.message}")
            continue
        if plugin.is_supported(gpu_enabled):
            return info
    return None


def _derived_types(*bases) -> list:
    """Every type Plug knows derived from any of ``bases`` (unknown ones
    skipped), each once."""
    from pxr import Plug

    types = {}
    for base in bases:
        if not base.isUnknown:
            for type_ in Plug.Registry.GetAllDerivedTypes(base):
                types[type_.typeName] = type_
    return list(types.values())


def _incomplete(display_name: Any, priority: Any) -> str:
    """What HfPluginRegistry::_DiscoverPlugins finds missing: a non-empty
    string displayName and an integer priority (a JSON true or 5.0 is not)."""
    missing = []
    if not isinstance(display_name, str) or not display_name:
        missing.append("no displayName" if display_name is None
                       else f"displayName {display_name!r} is not a non-empty string")
    if type(priority) is not int:
        missing.append("no priority" if priority is None
                       else f"priority {priority!r} is not an integer")
    return "; ".join(missing)


def _hydra_order(info: RendererPluginInfo) -> tuple[int, bytes]:
    """Hf_PluginEntry::operator<: ascending priority, then the type names as
    std::string compares them (bytewise, so "Z" before "a")."""
    return info.priority, info.id.encode("utf-8")


def _report(diagnostics: Diagnostics | None, where: str, message: str) -> None:
    if diagnostics is not None:
        diagnostics.warn("renderer-plugin", where, message)
    else:
        warnings.warn(f"{where}: {message}", RuntimeWarning, stacklevel=3)


def _instantiate(info: RendererPluginInfo) -> Any:
    from pxr import Plug

    plugin = Plug.Registry().GetPluginWithName(info.plugin_name)
    if not info.instantiable:
        raise LightspeedError(_not_instantiable(info, plugin.isPythonModule), info.plugin_path)
    plugin.Load()
    module = importlib.import_module(info.plugin_name)
    cls = getattr(module, info.id, None)
    if cls is None:
        raise LightspeedError(f"module {info.plugin_name} declares {info.id} in plugInfo.json "
                              "but defines no such class", info.plugin_path)
    return cls()


def _not_instantiable(info: RendererPluginInfo, python_plugin: bool) -> str:
    if python_plugin:
        return (f"{info.id} is declared by the Python plugin {info.plugin_name} with the base "
                f"{HD_RENDERER_PLUGIN}: a real Hydra lists it and fails to create it ('missing "
                f"TfType registration'); declare it with the base "
                f"{LIGHTSPEED_RENDERER_PLUGIN_BASE}")
    return (f"{info.id} ({info.display_name!r}) is a C++ Hydra renderer ({HD_RENDERER_PLUGIN} "
            f"of the plugin {info.plugin_name}): only a Hydra host, such as usdview's renderer "
            "menu, can create it")


class LightspeedRendererPlugin:
    """Lightspeed as a renderer plugin (the role of Hydra's HdRendererPlugin):
    the factory a host asks for render delegates, and the judge of whether it
    can run here (IsSupported).  plugInfo.json declares it under
    ``LightspeedRendererPluginBase``, so only this registry creates it."""

    display_name = "Lightspeed"
    _support: Support | None = None

    def create_render_delegate(self, settings: dict[str, Any] | None = None, *,
                               ctx: Any = None):
        """A new render delegate (``ctx``: the host's current GL context)."""
        from lightspeed.delegate.render_delegate import LightspeedRenderDelegate

        return LightspeedRenderDelegate(settings, ctx=ctx)

    def is_supported(self, gpu_enabled: bool = True) -> Support:
        """Whether an OpenGL 4.3 context can be made here (checked once)."""
        if not gpu_enabled:
            return Support(False, "Lightspeed shades on the GPU; the host disabled it")
        if LightspeedRendererPlugin._support is None:
            LightspeedRendererPlugin._support = _probe_context()
        return LightspeedRendererPlugin._support


def _probe_context() -> Support:
    try:
        from lightspeed.graph.gl_context import headless_context, renderer_name

        ctx = headless_context()
    except Exception as exc:  # no EGL, no driver, GL too old: all say "no"
        return Support(False, f"no OpenGL 4.3 context: {type(exc).__name__}: {exc}")
    try:
        return Support(True, f"OpenGL {ctx.version_code} on {renderer_name(ctx)}")
    finally:
        ctx.release()
