"""Lightspeed is found the way Hydra finds renderer plugins, and a real Hydra
never takes it for one of its own (docs/architecture.md 3.7).

Hydra's HfPluginRegistry lists every type Plug knows derived from
HdRendererPlugin and creates one through the C++ factory on its TfType; a
Python type has none, so `plugInfo.json` declares Lightspeed under a base of
its own, LightspeedRendererPluginBase, keeping Hydra's displayName and
priority for our registry.  The registry ranks Python renderers and,
read-only, C++ ones as `Hf_PluginEntry::operator<` does - ascending priority,
ties by type name compared bytewise - and leaves out, reporting them, the
declarations `HfPluginRegistry::_DiscoverPlugins` leaves out (no non-empty
displayName, or a priority that is not an integer).

Every Plug check runs in a subprocess with a clean environment: Plug's
registrations last for the process, so nothing registered here reaches
another test.  A full USD build is stood in for by a plugInfo.json of the
shape hdStorm's has (`"bases": ["HdRendererPlugin"]`): that is how
HdRendererPlugin becomes a type Plug knows (libhd defines it in C++ and its
own plugInfo.json declares no types).
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from lightspeed.renderer_plugin import LightspeedRendererPlugin, create_renderer_plugin

REPO = Path(__file__).resolve().parents[1]
# The declaration lives in plugin/plugInfo.json; the root plugInfo.json includes it.
(CHECKOUT_PLUGIN,) = json.loads((REPO / "plugin" / "plugInfo.json").read_text())["Plugins"]
LIGHTSPEED = CHECKOUT_PLUGIN["Info"]["Types"]["LightspeedRendererPlugin"]
# What a Hydra of any version instantiates renderers from (HdxRendererPlugin
# was the base before USD 0.19.11).
HYDRA_BASES = {"HdRendererPlugin", "HdxRendererPlugin", "HfPluginBase"}


def _clean_python(code: str, extra: dict[str, str], cwd: Path,
                  args: list[str] | None = None) -> Any:
    env = {"PATH": os.environ.get("PATH", ""), "HOME": os.environ.get("HOME", str(cwd)),
           **extra}
    out = subprocess.run([sys.executable, "-c", code, *(args or [])], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _write_plug_info(folder: Path, name: str, kind: str, types: dict) -> Path:
    """One plugin's plugInfo.json: a Python module rooted in ``folder``, or a
    C++ library as a USD build installs it (the library is never loaded)."""
    folder.mkdir(parents=True, exist_ok=True)
    plugin = {"Type": kind, "Name": name, "Root": ".", "Info": {"Types": types}}
    if kind == "library":
        plugin["LibraryPath"] = f"lib{name}.so"
    (folder / "plugInfo.json").write_text(json.dumps({"Plugins": [plugin]}))
    return folder


def _hd_storm(folder: Path) -> Path:
    """hdStorm's plugInfo.json, as a full USD build ships it."""
    return _write_plug_info(folder, "hdStorm", "library", {"HdStormRendererPlugin": {
        "bases": ["HdRendererPlugin"], "displayName": "GL", "priority": 0}})


# Discovery with Plug alone: nothing of lightspeed is imported before Plug
# lists the renderer types.
DISCOVERY = """
import json
from pxr import Plug, Tf
Plug.Registry().GetAllPlugins()  # reads PXR_PLUGINPATH_NAME: declares the types
base = Tf.Type.FindByName("LightspeedRendererPluginBase")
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

# What a real Hydra sees: HfPluginRegistry::_DiscoverPlugins starts from
# PlugRegistry::GetAllDerivedTypes(TfType::Find<HdRendererPlugin>()).
HYDRA_VIEW = """
import json, sys
from pxr import Plug, Tf
registry = Plug.Registry()
registry.RegisterPlugins(sys.argv[1:])
base = Tf.Type.FindByName("HdRendererPlugin")
derived = {t.typeName: registry.GetPluginForType(t).name
           for t in Plug.Registry.GetAllDerivedTypes(base)}
lightspeed = registry.GetPluginWithName("lightspeed")
ancestors = {name: [a.typeName for a in Tf.Type.FindByName(name).GetAllAncestorTypes()]
             for name in lightspeed.metadata["Types"]}
print(json.dumps({"derived": derived, "ancestors": ancestors, "path": lightspeed.path}))
"""


def test_plug_discovers_the_renderer_from_pxr_pluginpath_in_a_clean_environment(tmp_path):
    info = _clean_python(DISCOVERY, {"PXR_PLUGINPATH_NAME": str(REPO)}, tmp_path)
    renderer = info["found"]["LightspeedRendererPlugin"]
    assert renderer["meta"]["displayName"] == "Lightspeed"
    assert renderer["meta"]["bases"] == ["LightspeedRendererPluginBase"]
    assert Path(renderer["path"]).resolve() == REPO / "plugin"
    assert info["loaded"] == "LightspeedRendererPlugin"


def test_without_the_plugin_path_plug_alone_does_not_know_it(tmp_path):
    info = _clean_python(DISCOVERY, {}, tmp_path)
    assert "LightspeedRendererPlugin" not in info["found"]


def test_a_real_hydra_lists_its_own_renderers_and_never_lightspeed(tmp_path):
    """With the checkout on PXR_PLUGINPATH_NAME beside a full USD build's
    hdStorm, Hydra's renderer types are hdStorm's alone, and no type the
    lightspeed plugin declares descends from a Hydra plugin base."""
    storm = _hd_storm(tmp_path / "hdStorm")
    view = _clean_python(HYDRA_VIEW, {"PXR_PLUGINPATH_NAME": str(REPO)}, tmp_path, [str(storm)])
    assert Path(view["path"]).resolve() == REPO / "plugin"  # the checkout was registered
    assert view["derived"] == {"HdStormRendererPlugin": "hdStorm"}
    assert set(view["ancestors"]) == set(CHECKOUT_PLUGIN["Info"]["Types"])
    for name, ancestors in view["ancestors"].items():
        assert not HYDRA_BASES & set(ancestors), name
    assert "LightspeedRendererPluginBase" in view["ancestors"]["LightspeedRendererPlugin"]


ABSENT = object()  # a metadata key the declaration leaves out


@dataclass(frozen=True)
class Fake:
    """A renderer declaration in a temporary plugInfo.json.

    ``kind``: "python" - under LightspeedRendererPluginBase in a Python
    plugin; "cpp" - under HdRendererPlugin in a C++ library plugin;
    "legacy" - under HdRendererPlugin in a Python plugin (what Lightspeed
    declared before).  ``support``: what its class's is_supported answers -
    "always", "gpu" (only with the GPU enabled), "never" - or "no class"."""

    type_name: str
    display_name: Any
    priority: Any
    kind: str
    support: str = "always"

    def metadata(self) -> dict:
        base = "LightspeedRendererPluginBase" if self.kind == "python" else "HdRendererPlugin"
        meta = {"bases": [base], "displayName": self.display_name, "priority": self.priority}
        return {key: value for key, value in meta.items() if value is not ABSENT}

    def supported(self, gpu_enabled: bool) -> bool:
        if self.support == "machine":
            raise AssertionError(f"{self.type_name} answers as this machine's OpenGL does: "
                                 "the fixture must rank a supported fake before it")
        return self.support == "always" or (self.support == "gpu" and gpu_enabled)


LIGHTSPEED_FAKE = Fake("LightspeedRendererPlugin", LIGHTSPEED["displayName"],
                       LIGHTSPEED["priority"], "python", "machine")
COMPLETE = [
    Fake("GhostRendererPlugin", "Ghost", -20, "python", "no class"),
    Fake("NegativeRendererPlugin", "Negative", -10, "python", "never"),
    Fake("HdStormRendererPlugin", "GL", 0, "cpp"),
    Fake("aardvarkRendererPlugin", "A", 5, "python", "always"),
    Fake("BRendererPlugin", "Z", 5, "python", "gpu"),
    Fake("LegacyRendererPlugin", "Legacy", 7, "legacy"),
    Fake("HdEmbreeRendererPlugin", "Embree", LIGHTSPEED["priority"], "cpp"),
    Fake("ZetaRendererPlugin", "Zeta", LIGHTSPEED["priority"], "python"),
]
INCOMPLETE = [
    Fake("NamelessRendererPlugin", ABSENT, 1, "python"),
    Fake("BlankRendererPlugin", "", 1, "python"),
    Fake("RealRendererPlugin", "Real", 2.0, "python"),
    Fake("StringRendererPlugin", "String", "3", "python"),
    Fake("BoolRendererPlugin", "Bool", True, "python"),
    Fake("UnrankedRendererPlugin", "Unranked", ABSENT, "python"),
    Fake("HdUnrankedRendererPlugin", "Cpp", ABSENT, "cpp"),
]
EVERY = [LIGHTSPEED_FAKE, *COMPLETE, *INCOMPLETE]


def hydra_rank(fakes: list[Fake]) -> list[Fake]:
    """HfPluginRegistry::_DiscoverPlugins then std::sort with
    Hf_PluginEntry::operator<: only declarations with a non-empty string
    displayName and an integer priority, by ascending priority, ties by type
    name as std::string compares (bytes)."""
    listed = [f for f in fakes if isinstance(f.display_name, str) and f.display_name
              and type(f.priority) is int]
    return sorted(listed, key=lambda f: (f.priority, f.type_name.encode()))


def expected_default(gpu_enabled: bool) -> str:
    """HdRendererPluginRegistry::GetDefaultPluginId: the first in rank order
    that can be created (here: a Python renderer with a class) and is
    supported."""
    return next(f.type_name for f in hydra_rank(EVERY)
                if f.kind == "python" and f.support != "no class" and f.supported(gpu_enabled))


REGISTRY_PROBE = """
import json, sys
names, root, *plugins = json.loads(sys.argv[1]), sys.argv[2], *sys.argv[3:]
sys.path.insert(0, root)
from pxr import Plug
Plug.Registry().RegisterPlugins(plugins)
from lightspeed.renderer_plugin import create_renderer_plugin, default_renderer_plugin, \\
    find_renderer_plugin, renderer_plugins
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

def attempt(call):
    try:
        return {"ok": call()}
    except LightspeedError as exc:
        return {"error": str(exc)}

def warnings(diagnostics):
    return [[w.category, w.where, w.message] for w in diagnostics.warnings]

listing, choosing = Diagnostics(), Diagnostics()
ranked = renderer_plugins(listing)
defaults = {gpu: getattr(default_renderer_plugin(gpu, choosing), "id", None)
            for gpu in (True, False)}
print(json.dumps({
    "ranked": [[p.id, p.display_name, p.priority, p.instantiable] for p in ranked],
    "reported": warnings(listing),
    "found": {n: attempt(lambda: find_renderer_plugin(n, Diagnostics()).id) for n in names},
    "created": {n: attempt(lambda: type(create_renderer_plugin(n, Diagnostics())).__name__)
                for n in names},
    "default": {"gpu": defaults[True], "no gpu": defaults[False]},
    "choosing": warnings(choosing)}))
"""


def _fake_class(fake: Fake) -> str:
    if fake.support == "no class":
        return ""
    answer = {"always": "True", "gpu": "gpu_enabled", "never": "False"}[fake.support]
    return (f"class {fake.type_name}:\n    def is_supported(self, gpu_enabled=True):\n"
            f"        return {answer}\n\n")


@pytest.fixture(scope="module")
def fake_world(tmp_path_factory) -> dict:
    """Lightspeed among Python, legacy and C++ renderer plugins, asked in a
    clean interpreter for its ranking, look-ups, creations and default."""
    root = tmp_path_factory.mktemp("renderers")
    by_kind = {kind: [f for f in COMPLETE + INCOMPLETE if f.kind == kind]
               for kind in ("python", "cpp", "legacy")}
    plugins = []
    for kind, module, plug_type in (("python", "ls_fake_renderers", "python"),
                                    ("legacy", "ls_legacy_renderers", "python"),
                                    ("cpp", "hdFakeRenderers", "library")):
        folder = _write_plug_info(root / module, module, plug_type,
                                  {f.type_name: f.metadata() for f in by_kind[kind]})
        if plug_type == "python":
            (folder / "__init__.py").write_text("".join(_fake_class(f) for f in by_kind[kind]
                                                        if f in COMPLETE))
        plugins.append(str(folder))
    names = [name for f in [LIGHTSPEED_FAKE, *COMPLETE] for name in (f.type_name, f.display_name)]
    return _clean_python(REGISTRY_PROBE, {}, root, [json.dumps(names + ["Cycles"]), str(root),
                                                    *plugins])


def test_renderers_rank_as_hydras_plugin_registry_does(fake_world):
    expected = [f.type_name for f in hydra_rank(EVERY)]
    assert [entry[0] for entry in fake_world["ranked"]] == expected
    assert {entry[0]: entry[2] for entry in fake_world["ranked"]} == {
        f.type_name: f.priority for f in hydra_rank(EVERY)}
    # The fakes tell the rule from its look-alikes: by descending priority,
    # by display name on a tie, or case-insensitively, the order differs.
    listed = hydra_rank(EVERY)
    assert expected != [f.type_name for f in sorted(listed, key=lambda f: -f.priority)]
    assert expected != [f.type_name for f in sorted(listed, key=lambda f: (f.priority,
                                                                           f.display_name))]
    assert expected != [f.type_name for f in sorted(listed, key=lambda f: (
        f.priority, f.type_name.lower()))]


def test_python_renderers_are_instantiable_and_hydras_are_listed_read_only(fake_world):
    assert {entry[0]: entry[3] for entry in fake_world["ranked"]} == {
        f.type_name: f.kind == "python" for f in hydra_rank(EVERY)}


def test_incomplete_declarations_are_left_out_and_reported_as_hydra_warns(fake_world):
    listed = {entry[0] for entry in fake_world["ranked"]}
    assert not listed & {f.type_name for f in INCOMPLETE}
    reported = {}
    for category, where, message in fake_world["reported"]:
        assert category == "renderer-plugin" and "type information incomplete" in message
        reported[re.match(r"renderer plugin (\w+):", message).group(1)] = where
    assert set(reported) == {f.type_name for f in INCOMPLETE}
    # Each is reported at the plugin declaring it (a C++ plugin's path is its library's).
    assert Path(reported["HdUnrankedRendererPlugin"]).parent.name == "hdFakeRenderers"
    assert Path(reported["BoolRendererPlugin"]).name == "ls_fake_renderers"


def test_a_host_picks_a_renderer_by_id_or_display_name(fake_world):
    found = fake_world["found"]
    for fake in [LIGHTSPEED_FAKE, *COMPLETE]:
        assert found[fake.type_name] == found[fake.display_name] == {"ok": fake.type_name}
    assert re.search(r"'Cycles' not found.*LightspeedRendererPlugin \('Lightspeed'\)",
                     found["Cycles"]["error"])


def test_only_renderers_written_in_python_are_created(fake_world):
    created = fake_world["created"]
    assert created["Lightspeed"] == {"ok": "LightspeedRendererPlugin"}
    assert created["Zeta"] == created["ZetaRendererPlugin"] == {"ok": "ZetaRendererPlugin"}
    assert re.search(r"HdStormRendererPlugin \('GL'\) is a C\+\+ Hydra renderer",
                     created["GL"]["error"])
    assert re.search(r"LegacyRendererPlugin is declared by the Python plugin .* HdRendererPlugin.*"
                     r"missing TfType registration.*LightspeedRendererPluginBase",
                     created["Legacy"]["error"])
    assert "GhostRendererPlugin in plugInfo.json but defines no such class" in \
        created["Ghost"]["error"]


def test_the_default_is_the_first_supported_renderer_in_rank_order(fake_world):
    assert fake_world["default"] == {"gpu": expected_default(True),
                                     "no gpu": expected_default(False)}
    assert any("GhostRendererPlugin cannot be created" in message
               for _, _, message in fake_world["choosing"])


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
