"""The renderer plugin and its registry (HdRendererPlugin and
HdRendererPluginRegistry, DESIGN.md 3.7).

Hydra finds renderers through USD's Plug: each plugin's `plugInfo.json`
declares a type derived from ``HdRendererPlugin`` with a ``displayName`` and
a ``priority``; the registry lists every such type Plug knows - from
``PXR_PLUGINPATH_NAME`` and from installed packages - sorted by ascending
priority (then id), and a host picks one by id or by display name.  usd-core
ships no Hd, but Plug declares the base type from the metadata alone, so the
same discovery works here: `renderer_plugins` reads the declarations,
`create_renderer_plugin` loads the plugin's Python module and instantiates
the class the type names.

`LightspeedRendererPlugin.is_supported` answers honestly: the preview needs
an OpenGL 4.3 context, so without one it is unsupported, with the reason.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, NamedTuple

from lightspeed.specialize.diagnostics import LightspeedError

HD_RENDERER_PLUGIN = "HdRendererPlugin"


@dataclass(frozen=True)
class RendererPluginInfo:
    """One renderer a Plug plugin declares."""

    id: str  # the type name, e.g. "LightspeedRendererPlugin"
    display_name: str
    priority: int
    plugin_name: str
    plugin_path: str


class Support(NamedTuple):
    """Whether a renderer can run here, and why not."""

    supported: bool
    reason: str

    def __bool__(self) -> bool:
        return self.supported


def renderer_plugins() -> list[RendererPluginInfo]:
    """Every renderer plugin Plug knows, by ascending priority then id."""
    from pxr import Plug, Tf

    from .plug_registration import register_plugin

    register_plugin()  # an installed or imported lightspeed is always known
    base = Tf.Type.FindByName(HD_RENDERER_PLUGIN)
    if base.isUnknown:
        return []
    registry = Plug.Registry()
    found = []
    for type_ in Plug.Registry.GetAllDerivedTypes(base):
        plugin = registry.GetPluginForType(type_)
        if plugin is None:
            continue
        meta = plugin.GetMetadataForType(type_) or {}
        try:
            priority = int(meta.get("priority", 0))
        except (TypeError, ValueError):
            raise LightspeedError(f"{plugin.path}: plugInfo.json gives {type_.typeName} the "
                                  f"priority {meta.get('priority')!r}, not an integer") from None
        found.append(RendererPluginInfo(type_.typeName,
                                        str(meta.get("displayName", type_.typeName)),
                                        priority, plugin.name, plugin.path))
    return sorted(found, key=lambda info: (info.priority, info.id))


def find_renderer_plugin(name: str) -> RendererPluginInfo:
    """A renderer by id or display name (HdRendererPluginRegistry lookup)."""
    plugins = renderer_plugins()
    for info in plugins:
        if name in (info.id, info.display_name):
            return info
    known = ", ".join(f"{p.id} ({p.display_name!r})" for p in plugins) or "none"
    raise LightspeedError(f"renderer plugin {name!r} not found (Plug knows: {known})")


def create_renderer_plugin(name: str) -> Any:
    """Load the plugin declaring ``name`` and instantiate its class."""
    from pxr import Plug

    info = find_renderer_plugin(name)
    plugin = Plug.Registry().GetPluginWithName(info.plugin_name)
    plugin.Load()
    module = importlib.import_module(info.plugin_name)
    cls = getattr(module, info.id, None)
    if cls is None:
        raise LightspeedError(f"{info.plugin_path}: module {info.plugin_name} declares "
                              f"{info.id} in plugInfo.json but defines no such class")
    return cls()


class LightspeedRendererPlugin:
    """Lightspeed as a Hydra renderer plugin: creates render delegates."""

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
