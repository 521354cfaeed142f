"""The usdview plugin: its declaration, and the commands beneath its thin
shell, driven with a stand-in for usdview's UsdviewApi (usdview itself is
not installable here).  The stand-in has exactly the attributes the commands
read - ``stage``, ``frame``, ``cameraPrim`` - as usdview's API names them."""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pxr import Usd

from lightspeed.bake.bake_assets import list_bakes
from lightspeed.specialize.diagnostics import LightspeedError
from lightspeed.usdview_commands import LivePreview, bake_current_shot

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "usdview_scripts"


@pytest.fixture
def usdview_api(tmp_path):
    stage = new_stage(tmp_path / "shot.usda")
    camera = add_top_camera(stage, 3.0, (16, 12))
    add_quad(stage, "/World/Ground", 2.0, material=lambert_material(stage, "/World/Looks/Matte"))
    add_light(stage, "sphere", "/World/Lights/Bulb", translate=(0.3, 0.2, 2.0), intensity=5.0,
              radius=0.2)
    stage.GetRootLayer().Save()
    return SimpleNamespace(stage=stage, frame=Usd.TimeCode(1.0), cameraPrim=camera.GetPrim())


def test_the_usdview_plugin_is_a_python_plugin_container():
    assert json.loads((SCRIPTS / "plugInfo.json").read_text())["Includes"] == ["*/"]
    (plugin,) = json.loads((SCRIPTS / "lightspeed_usdview" / "plugInfo.json").read_text())[
        "Plugins"]
    assert plugin["Type"] == "python" and plugin["Name"] == "lightspeed_usdview"
    (declared,) = plugin["Info"]["Types"].values()
    assert declared["bases"] == ["pxr.Usdviewq.plugin.PluginContainer"]
    shell = ast.parse((SCRIPTS / "lightspeed_usdview" / "__init__.py").read_text())
    calls = {node.attr for node in ast.walk(shell) if isinstance(node, ast.Attribute)
             and isinstance(node.value, ast.Name) and node.value.id == "usdview_commands"}
    assert calls == {"bake_current_shot", "open_live_preview"}


# What usdview reads from Plug, without usdview: its plugin containers
# (types derived from PluginContainer) and its renderer menu (Hydra's
# HfPluginRegistry lists the types derived from HdRendererPlugin).
USDVIEW_VIEW = """
import json
from pxr import Plug, Tf
registry = Plug.Registry()
registry.GetAllPlugins()  # reads PXR_PLUGINPATH_NAME
def derived(base):
    return sorted(t.typeName for t in Plug.Registry.GetAllDerivedTypes(Tf.Type.FindByName(base)))
print(json.dumps({"containers": derived("pxr.Usdviewq.plugin.PluginContainer"),
                  "renderers": derived("HdRendererPlugin")}))
"""


def test_the_readmes_usdview_setup_gives_the_menu_and_no_broken_renderer(tmp_path):
    """PXR_PLUGINPATH_NAME as usdview_scripts/README.md sets it, in a USD
    build whose hdStorm declares the one Hydra renderer: usdview finds the
    Lightspeed container, and its renderer menu holds Storm alone - no
    "Lightspeed" entry that fails with "missing TfType registration"."""
    storm = tmp_path / "hdStorm"
    storm.mkdir()
    (storm / "plugInfo.json").write_text(json.dumps({"Plugins": [{
        "Type": "library", "Name": "hdStorm", "Root": ".", "LibraryPath": "libhdStorm.so",
        "Info": {"Types": {"HdStormRendererPlugin": {
            "bases": ["HdRendererPlugin"], "displayName": "GL", "priority": 0}}}}]}))
    lightspeed = Path(sys.executable).with_name("lightspeed")  # the installed command
    plugin_path = subprocess.run([str(lightspeed), "plugin-path"], capture_output=True,
                                 text=True, check=True).stdout.strip()
    env = {"PATH": os.environ.get("PATH", ""), "HOME": os.environ.get("HOME", str(tmp_path)),
           "PXR_PLUGINPATH_NAME": os.pathsep.join([str(SCRIPTS), plugin_path, str(storm)])}
    out = subprocess.run([sys.executable, "-c", USDVIEW_VIEW], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    view = json.loads(out.stdout.strip().splitlines()[-1])
    assert view["containers"] == ["lightspeed_usdview.LightspeedPluginContainer"]
    assert view["renderers"] == ["HdStormRendererPlugin"]


def test_bake_current_shot_bakes_beside_the_stage(usdview_api):
    layer = bake_current_shot(usdview_api, {"lightspeed:samples": 1})
    assert Path(layer) == Path(usdview_api.stage.GetRootLayer().realPath).with_suffix(
        ".lightspeed.usda")
    (info,) = list_bakes(layer)
    assert info.camera_path == "/World/Camera" and (info.width, info.height) == (16, 12)
    preview = LivePreview(usdview_api, {"lightspeed:samples": 1})
    try:
        while preview.tick() is None:
            time.sleep(0.01)
        assert preview.render_delegate.get_render_stats()["bakes"] == 0  # found it fresh
    finally:
        preview.close()


def test_an_anonymous_stage_cannot_be_baked_beside_itself():
    api = SimpleNamespace(stage=Usd.Stage.CreateInMemory(), frame=None, cameraPrim=None)
    with pytest.raises(LightspeedError, match="anonymous"):
        bake_current_shot(api)


def test_the_live_preview_follows_edits_made_on_usdviews_stage(usdview_api):
    preview = LivePreview(usdview_api, {"lightspeed:samples": 1})
    try:
        image = None
        for _ in range(2000):
            image = preview.tick()
            if preview.render_pass.is_converged():
                break
            time.sleep(0.01)
        assert preview.status.endswith("(converged)")
        assert image.dtype == np.uint8 and image.shape == (12, 16, 3)
        before = preview.color.resolve()
        usdview_api.stage.GetAttributeAtPath("/World/Lights/Bulb.inputs:intensity").Set(20.0)
        while True:
            preview.tick()
            if preview.render_pass.is_converged():
                break
        assert preview.color.resolve()[..., :3].mean() > 3.0 * before[..., :3].mean()
    finally:
        preview.close()
