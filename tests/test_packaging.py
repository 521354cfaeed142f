"""The project installs as the `lightspeed` USD plugin, from a checkout and from
a wheel, and its README's two commands are what CI runs."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAYOUT = {"plugin": "lightspeed", "delegate": "lightspeed.delegate",
          "specialize": "lightspeed.specialize", "bake": "lightspeed.bake",
          "graph": "lightspeed.graph"}


def _python(code: str, env_extra: dict[str, str], cwd: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PXR_PLUGINPATH_NAME", "PYTHONPATH")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


PLUG_PROBE = """
import json
from pxr import Plug
plugin = Plug.Registry().GetPluginWithName("lightspeed")
info = {"found": plugin is not None}
if plugin is not None:
    plugin.Load()
    import lightspeed
    info.update(python=plugin.isPythonModule, loaded=plugin.isLoaded, path=plugin.path,
                module=lightspeed.__file__)
print(json.dumps(info))
"""


def test_top_level_folders_are_the_architecture():
    for folder in ("plugin", "delegate", "specialize", "bake", "graph", "tests", "usdview_scripts"):
        assert (REPO / folder).is_dir(), folder
    assert (REPO / "plugInfo.json").is_file()


def test_each_folder_is_a_lightspeed_subpackage():
    import importlib

    for folder, package in LAYOUT.items():
        module = importlib.import_module(package)
        assert Path(module.__file__).resolve().parent == REPO / folder


def test_plug_info_declares_a_python_plugin_rooted_at_the_package():
    info = json.loads((REPO / "plugin" / "plugInfo.json").read_text())
    (plugin,) = info["Plugins"]
    assert plugin["Type"] == "python"
    assert plugin["Name"] == "lightspeed"
    assert plugin["Root"] == "."
    assert (REPO / "plugin" / plugin["Root"] / "__init__.py").is_file()


def test_the_checkout_plug_info_only_includes_the_package_declaration():
    """One source of truth: the repository root's plugInfo.json is a Plug
    Includes file naming the package folder, not a second declaration."""
    assert json.loads((REPO / "plugInfo.json").read_text()) == {"Includes": ["plugin/"]}


def test_the_build_is_pyproject_only():
    assert not (REPO / "setup.py").exists()
    assert (REPO / "pyproject.toml").is_file()


def test_plugin_path_is_the_checkout_root_in_a_checkout():
    from lightspeed import plug_info_directory

    assert Path(plug_info_directory()).resolve() == REPO


def test_plug_finds_and_loads_the_checkout_through_pxr_pluginpath(tmp_path):
    info = _python(PLUG_PROBE, {"PXR_PLUGINPATH_NAME": str(REPO)}, tmp_path)
    assert info["found"] and info["python"] and info["loaded"]
    assert Path(info["path"]).resolve() == REPO / "plugin"


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory) -> Path:
    """The project built into a wheel and unpacked as pip would install it."""
    out = tmp_path_factory.mktemp("wheel")
    # -v: pip passes on what the build backend prints (its warnings too).
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps",
                            "--no-build-isolation", "-v", "-w", str(out)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    (out / "build.log").write_text(build.stdout + build.stderr)
    (wheel,) = out.glob("*.whl")
    site = out / "site-packages"
    with zipfile.ZipFile(wheel) as archive:
        archive.extractall(site)
    return site


def test_building_the_wheel_prints_no_deprecation_warning(installed_wheel):
    log = (installed_wheel.parent / "build.log").read_text()
    assert "Created wheel for lightspeed-usd" in log  # the backend's output is in the log
    assert "DeprecationWarning" not in log and "deprecated" not in log.lower()


def test_wheel_ships_the_plug_info_with_a_package_root(installed_wheel):
    shipped = installed_wheel / "lightspeed" / "plugInfo.json"
    info = json.loads(shipped.read_text())
    assert info["Plugins"][0]["Root"] == "."
    # The same file as the checkout's package declaration, not a rewritten copy.
    assert shipped.read_bytes() == (REPO / "plugin" / "plugInfo.json").read_bytes()
    for package in LAYOUT.values():
        assert (installed_wheel / package.replace(".", "/") / "__init__.py").is_file()


def test_plug_finds_and_loads_the_installed_wheel(installed_wheel, tmp_path):
    info = _python(PLUG_PROBE, {"PYTHONPATH": str(installed_wheel),
                                "PXR_PLUGINPATH_NAME": str(installed_wheel / "lightspeed")},
                   tmp_path)
    assert info["found"] and info["loaded"]
    assert Path(info["path"]).resolve() == (installed_wheel / "lightspeed").resolve()
    assert Path(info["module"]).resolve().is_relative_to(installed_wheel.resolve())


def test_importing_the_installed_package_registers_it_without_pluginpath(installed_wheel, tmp_path):
    code = ("import json, lightspeed\nfrom pxr import Plug\n"
            "p = lightspeed.register_plugin()\n"
            "print(json.dumps({'name': p.name, 'path': p.path}))")
    info = _python(code, {"PYTHONPATH": str(installed_wheel)}, tmp_path)
    assert info["name"] == "lightspeed"
    assert Path(info["path"]).resolve() == (installed_wheel / "lightspeed").resolve()


def _readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    block = re.search(r"## Quick start.*?```(?:sh|bash)?\n(.*?)```", text, re.S)
    assert block, "README has a Quick start code block"
    return [line.strip() for line in block.group(1).splitlines()
            if line.strip() and not line.strip().startswith("#")]


def test_readme_quick_start_is_exactly_two_commands_demo_and_test():
    commands = _readme_commands()
    assert commands == ["./bootstrap.sh demo", "./bootstrap.sh test"]


def test_ci_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text()
    assert "./bootstrap.sh test" in ci
    assert os.access(REPO / ".ci" / "run", os.X_OK)
    assert os.access(REPO / "bootstrap.sh", os.X_OK)


def test_every_cli_command_and_option_is_documented_in_the_readme():
    from lightspeed.cli import build_parser

    readme = (REPO / "README.md").read_text()
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.dest == "command")
    for name, sub in subparsers.choices.items():
        assert f"lightspeed {name}" in readme, name
        for action in sub._actions:
            for option in action.option_strings:
                if option.startswith("--") and option != "--help":
                    assert option in readme, f"{name} {option}"


# What a real Hydra sees (HfPluginRegistry::_DiscoverPlugins starts from
# PlugRegistry::GetAllDerivedTypes of HdRendererPlugin), and the ancestry of
# every type the lightspeed plugin declares.
HYDRA_VIEW = """
import json
from pxr import Plug, Tf
registry = Plug.Registry()
registry.GetAllPlugins()  # reads PXR_PLUGINPATH_NAME, as a Hydra host's Plug has by then
base = Tf.Type.FindByName("HdRendererPlugin")
derived = {t.typeName: registry.GetPluginForType(t).name
           for t in Plug.Registry.GetAllDerivedTypes(base)}
lightspeed = registry.GetPluginWithName("lightspeed")
ancestors = {name: [a.typeName for a in Tf.Type.FindByName(name).GetAllAncestorTypes()]
             for name in lightspeed.metadata["Types"]}
print(json.dumps({"derived": derived, "ancestors": ancestors, "path": lightspeed.path}))
"""


def test_a_real_hydra_would_not_list_the_installed_wheels_renderer(installed_wheel, tmp_path):
    """The wheel's plugInfo.json beside a full USD build's hdStorm (whose
    plugInfo.json declares "bases": ["HdRendererPlugin"], as a USD build
    ships it): Hydra's renderer types are hdStorm's alone."""
    storm = tmp_path / "hdStorm"
    storm.mkdir()
    (storm / "plugInfo.json").write_text(json.dumps({"Plugins": [{
        "Type": "library", "Name": "hdStorm", "Root": ".", "LibraryPath": "libhdStorm.so",
        "Info": {"Types": {"HdStormRendererPlugin": {
            "bases": ["HdRendererPlugin"], "displayName": "GL", "priority": 0}}}}]}))
    plugin_path = os.pathsep.join([str(installed_wheel / "lightspeed"), str(storm)])
    view = _python(HYDRA_VIEW, {"PYTHONPATH": str(installed_wheel),
                                "PXR_PLUGINPATH_NAME": plugin_path}, tmp_path)
    assert Path(view["path"]).resolve() == (installed_wheel / "lightspeed").resolve()
    assert view["derived"] == {"HdStormRendererPlugin": "hdStorm"}
    assert "LightspeedRendererPluginBase" in view["ancestors"]["LightspeedRendererPlugin"]
    for name, ancestors in view["ancestors"].items():
        assert not {"HdRendererPlugin", "HdxRendererPlugin", "HfPluginBase"} & set(ancestors), \
            name


RENDERER_PROBE = """
import json
from lightspeed.renderer_plugin import create_renderer_plugin, renderer_plugins
plugin = create_renderer_plugin("Lightspeed")
print(json.dumps({"renderers": [[p.id, p.display_name, p.priority, p.plugin_path,
                                 p.instantiable] for p in renderer_plugins()],
                  "class_module": type(plugin).__module__,
                  "module_file": __import__(type(plugin).__module__).__file__}))
"""


def test_the_installed_wheel_offers_the_renderer_plugin(installed_wheel, tmp_path):
    """Hydra-style discovery from the installed package alone: no
    PXR_PLUGINPATH_NAME, no checkout on the path."""
    info = _python(RENDERER_PROBE, {"PYTHONPATH": str(installed_wheel)}, tmp_path)
    ((renderer, display, priority, path, instantiable),) = [
        r for r in info["renderers"] if r[0] == "LightspeedRendererPlugin"]
    assert (display, priority, instantiable) == ("Lightspeed", 99, True)
    assert Path(path).resolve() == (installed_wheel / "lightspeed").resolve()
    assert Path(info["module_file"]).resolve().is_relative_to(installed_wheel.resolve())


def test_the_wheel_registers_the_stage_render_pytest_plugin(installed_wheel):
    (entry_points,) = installed_wheel.glob("*.dist-info/entry_points.txt")
    text = entry_points.read_text()
    assert "[pytest11]" in text and "lightspeed = lightspeed.stage_render_testing" in text
