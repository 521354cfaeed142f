"""Lightspeed is found the way Hydra finds renderer plugins (DESIGN.md 3.7).

`plugInfo.json` declares a type derived from HdRendererPlugin with a
displayName and a priority; Plug discovers it from PXR_PLUGINPATH_NAME (here
in a subprocess with a clean environment, so nothing imported beforehand
registers it); the registry sorts by ascending priority and finds a renderer
by id or display name; `is_supported` is honest about OpenGL.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lightspeed.renderer_plugin import LightspeedRendererPlugin, create_renderer_plugin, \
    find_renderer_plugin, renderer_plugins
from lightspeed.specialize.diagnostics import LightspeedError

REPO = Path(__file__).resolve().parents[1]

# Discovery with Plug alone: nothing of lightspeed is imported before Plug
# lists the renderer types.
DISCOVERY = """
import json
from pxr import Plug, Tf
Plug.Registry().GetAllPlugins()  # reads PXR_PLUGINPATH_NAME: declares the types
base = Tf.Type.FindByName("HdRendererPlugin")
found = {}
if not base.isUnknown:
    for t in Plug.Registry.GetAllDerivedTypes(base):
        plugin = Plug.Registry().GetPluginForType(t)
        found[t.typeName] = {"meta": plugin.GetMetadataForType(t), "path": plugin.path}
loaded = None
if "LightspeedRendererPlugin" in found:
    plugin = Plug.Registry().GetPluginForType(Tf.Type.FindByName("LightspeedRendererPlugin"))
    plugin.Load()
    import lightspeed
    loaded = type(lightspeed.LightspeedRendererPlugin()).__name__
print(json.dumps({"found": found, "loaded": loaded}))
"""


def _clean_python(code: str, extra: dict[str, str], cwd: Path) -> dict:
    env = {"PATH": os.environ.get("PATH", ""), "HOME": os.environ.get("HOME", str(cwd)),
           **extra}
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_plug_discovers_the_renderer_from_pxr_pluginpath_in_a_clean_environment(tmp_path):
    info = _clean_python(DISCOVERY, {"PXR_PLUGINPATH_NAME": str(REPO)}, tmp_path)
    renderer = info["found"]["LightspeedRendererPlugin"]
    assert renderer["meta"]["displayName"] == "Lightspeed"
    assert renderer["meta"]["bases"] == ["HdRendererPlugin"]
    assert Path(renderer["path"]).resolve() == REPO / "plugin"
    assert info["loaded"] == "LightspeedRendererPlugin"


def test_without_the_plugin_path_plug_alone_does_not_know_it(tmp_path):
    info = _clean_python(DISCOVERY, {}, tmp_path)
    assert "LightspeedRendererPlugin" not in info["found"]


@pytest.fixture(scope="module")
def other_renderers(tmp_path_factory):
    """Two more renderer plugins in a module of their own: one of lower
    priority than Lightspeed's 99, one declaring a class it lacks."""
    root = tmp_path_factory.mktemp("renderers")
    package = root / "ls_test_renderers"
    package.mkdir()
    (package / "__init__.py").write_text("class FastRendererPlugin:\n    pass\n")
    (package / "plugInfo.json").write_text(json.dumps({"Plugins": [{
        "Type": "python", "Name": "ls_test_renderers", "Root": ".", "Info": {"Types": {
            "FastRendererPlugin": {"bases": ["HdRendererPlugin"], "displayName": "Fast",
                                   "priority": 5},
            "GhostRendererPlugin": {"bases": ["HdRendererPlugin"], "displayName": "Ghost",
                                    "priority": 200}}}}]}))
    from pxr import Plug

    sys.path.insert(0, str(root))
    Plug.Registry().RegisterPlugins(str(package))
    yield
    sys.path.remove(str(root))


def test_renderers_sort_by_ascending_priority(other_renderers):
    ids = [p.id for p in renderer_plugins()]
    assert ids.index("FastRendererPlugin") < ids.index("LightspeedRendererPlugin") < \
        ids.index("GhostRendererPlugin")
    priorities = [p.priority for p in renderer_plugins()]
    assert priorities == sorted(priorities)


def test_a_host_picks_a_renderer_by_id_or_display_name(other_renderers):
    assert find_renderer_plugin("Lightspeed") == find_renderer_plugin("LightspeedRendererPlugin")
    assert isinstance(create_renderer_plugin("Lightspeed"), LightspeedRendererPlugin)
    assert type(create_renderer_plugin("Fast")).__name__ == "FastRendererPlugin"
    with pytest.raises(LightspeedError, match="'Cycles' not found.*Lightspeed"):
        find_renderer_plugin("Cycles")
    with pytest.raises(LightspeedError, match="GhostRendererPlugin.*defines no such class"):
        create_renderer_plugin("Ghost")


def test_is_supported_with_an_opengl_context():
    support = LightspeedRendererPlugin().is_supported()
    assert support and "OpenGL" in support.reason
    assert not LightspeedRendererPlugin().is_supported(gpu_enabled=False)


def test_without_an_opengl_driver_it_is_unsupported_and_says_why(tmp_path):
    """EGL finds no vendor library: a machine without a GL driver."""
    code = ("import json\nfrom lightspeed.renderer_plugin import LightspeedRendererPlugin\n"
            "s = LightspeedRendererPlugin().is_supported()\n"
            "print(json.dumps([s.supported, s.reason]))")
    supported, reason = _clean_python(code, {"__EGL_VENDOR_LIBRARY_FILENAMES":
                                             str(tmp_path / "no-vendor.json")}, tmp_path)
    assert not supported and reason.startswith("no OpenGL 4.3 context")


def test_the_plugin_creates_a_render_delegate():
    delegate = create_renderer_plugin("Lightspeed").create_render_delegate(
        {"lightspeed:samples": 3})
    try:
        assert delegate.get_render_setting("lightspeed:samples") == 3
        assert delegate.settings_version == 1
    finally:
        delegate.release()
