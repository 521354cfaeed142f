"""A host that is not USD drives the same render delegate (docs/architecture.md 3.7).

The host here is an in-memory scene - numpy arrays and dictionaries, no
`pxr` anywhere in it - behind the `SceneDelegate` interface: a matte ground
quad seen from above by an orthographic camera, lit by distant lights.  Its
expected pixels are closed-form: a Lambertian surface of albedo rho under a
distant light of illuminance E at incidence theta has radiance
rho E cos(theta) / pi.  Edits go through the host's own change tracker.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from lightspeed.bake.scene import Camera, Connection, Material, Mesh, RenderSettings, \
    ShaderInput, ShaderNode
from lightspeed.delegate.change_tracking import ChangeTracker, DirtyBits
from lightspeed.delegate.render_buffer import COLOR, PRIM_ID, RenderBuffer, light_group_aov
from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
from lightspeed.delegate.render_pass import AovBinding
from lightspeed.delegate.scene_delegate import CAMERA, DOME_POLE_AXIS, LIGHT_LINK, MATERIAL, \
    MESH, SHADOW_API, SHADOW_LINK, SHAPING_API, SceneDelegate, SceneInfo

WIDTH, HEIGHT = 24, 16
VIEW_WIDTH = 3.0
ALBEDO = 0.5
MATTE = "/Looks/Matte"
SURFACE = f"{MATTE}/Surface"


def rotation_x(degrees: float) -> np.ndarray:
    """Row-vector rotation about X: a distant light's -Z tilted towards +Y."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    m = np.eye(4)
    m[1, 1], m[1, 2], m[2, 1], m[2, 2] = c, s, -s, c
    return m


class InMemoryScene(SceneDelegate):
    """The whole host: one quad, one material, a camera and its lights."""

    identifier = "in-memory:matte-ground"

    def __init__(self) -> None:
        self.change_tracker = ChangeTracker()
        camera = np.eye(4)
        camera[3, :3] = (0.0, 0.0, 20.0)
        self.camera = Camera("/Camera", "orthographic", camera[None], 50.0, VIEW_WIDTH * 10.0,
                             VIEW_WIDTH * 10.0 * HEIGHT / WIDTH, 0.0, 0.0, (0.01, 1000.0), 0.0,
                             10.0, 0.0, 0.0, 1.0)
        points = np.array([[-2.0, -2.0, 0.0], [2.0, -2.0, 0.0], [2.0, 2.0, 0.0],
                           [-2.0, 2.0, 0.0]])
        self.mesh = Mesh("/Ground", 1, points[None], np.array([[0, 1, 2], [0, 2, 3]]),
                         np.array([0, 0]), None, {}, MATTE, False)
        self.inputs = {"diffuseColor": ("color3f", (ALBEDO,) * 3), "roughness": ("float", 1.0),
                       "ior": ("float", 1.0)}
        self.lights: dict[str, dict] = {}

    def add_distant_light(self, path: str, intensity: float, tilt_degrees: float = 0.0) -> None:
        self.lights[path] = {"params": {"intensity": intensity, "angle": 0.0,
                                        "color": (1.0, 1.0, 1.0), "exposure": 0.0},
                             "transform": rotation_x(tilt_degrees)}
        self.change_tracker.insert(path, "distantLight")

    def set_light_param(self, path: str, name: str, value) -> None:
        self.lights[path]["params"][name] = value
        self.change_tracker.mark_dirty(path, DirtyBits.DirtyParams)

    def remove_light(self, path: str) -> None:
        del self.lights[path]
        self.change_tracker.remove(path)

    # ------------------------------------------------- the interface
    def prims(self):
        return {"/Ground": MESH, MATTE: MATERIAL, "/Camera": CAMERA,
                **{path: "distantLight" for path in self.lights}}

    def get_scene_info(self):
        return SceneInfo(1.0, (1.0,), RenderSettings(None, (WIDTH, HEIGHT)), "/Camera", 2,
                         1.0, "Z")

    def get_transform(self, prim_id):
        return self.lights[prim_id]["transform"] if prim_id in self.lights else np.eye(4)

    def get_visible(self, prim_id):
        return True

    def get_mesh(self, prim_id):
        return self.mesh

    def get_material_resource(self, prim_id):
        inputs = {name: ShaderInput(name, type_name, value, param_path=f"{SURFACE}.inputs:{name}")
                  for name, (type_name, value) in self.inputs.items()}
        return Material(MATTE, 1, {SURFACE: ShaderNode(SURFACE, "UsdPreviewSurface", inputs)},
                        Connection(SURFACE, "surface"))

    def get_camera(self, prim_id):
        return self.camera

    def get_light_param_names(self, prim_id):
        return tuple(self.lights[prim_id]["params"])

    def get_light_param_value(self, prim_id, name):
        every_prim = np.ones(2, bool)
        return {LIGHT_LINK: every_prim, SHADOW_LINK: every_prim, SHAPING_API: False,
                SHADOW_API: False, DOME_POLE_AXIS: "Z"}.get(
                    name, self.lights[prim_id]["params"].get(name))


def radiance(*lights: tuple[float, float]) -> float:
    """rho / pi * sum of E cos(theta) over (E, theta in degrees)."""
    return ALBEDO / math.pi * sum(e * math.cos(math.radians(t)) for e, t in lights)


@pytest.fixture(scope="module")
def host():
    scene = InMemoryScene()
    scene.add_distant_light("/Sun", 2.0)
    delegate = LightspeedRenderDelegate({"lightspeed:samples": 1, "lightspeed:shadows": False,
                                         "lightspeed:bakeInBackground": False})
    render_pass = delegate.create_render_pass(scene)
    yield scene, delegate, render_pass
    delegate.release()


def render(render_pass, *aovs: str) -> dict[str, np.ndarray]:
    buffers = {aov: RenderBuffer(aov) for aov in (COLOR, *aovs)}
    for _ in range(100):
        render_pass.execute([AovBinding(aov, b) for aov, b in buffers.items()])
        if render_pass.is_converged():
            return {aov: b.resolve() for aov, b in buffers.items()}
        time.sleep(0.01)
    raise AssertionError("not converged")


def test_the_host_scene_renders_its_closed_form_radiance(host):
    scene, delegate, render_pass = host
    images = render(render_pass, PRIM_ID)
    assert delegate.scene.stage_path == InMemoryScene.identifier
    assert delegate._bake_layer() is None  # nothing on disk: the bake stays in memory
    np.testing.assert_allclose(images[COLOR][..., :3], radiance((2.0, 0.0)), rtol=1e-4)
    np.testing.assert_array_equal(images[PRIM_ID][..., 0], 1)


def test_host_edits_through_its_change_tracker_reshade_the_light(host):
    scene, delegate, render_pass = host
    scene.set_light_param("/Sun", "intensity", 3.0)
    np.testing.assert_allclose(render(render_pass)[COLOR][..., :3], radiance((3.0, 0.0)),
                               rtol=1e-4)
    scene.add_distant_light("/Slanted", 1.0, tilt_degrees=60.0)
    images = render(render_pass, light_group_aov("/Slanted"))
    np.testing.assert_allclose(images[COLOR][..., :3], radiance((3.0, 0.0), (1.0, 60.0)),
                               rtol=1e-4)
    np.testing.assert_allclose(images[light_group_aov("/Slanted")][..., :3],
                               radiance((1.0, 60.0)), rtol=1e-4)
    scene.remove_light("/Sun")
    np.testing.assert_allclose(render(render_pass)[COLOR][..., :3], radiance((1.0, 60.0)),
                               rtol=1e-4)
    assert delegate.get_render_stats()["bakes"] == 1


def test_a_static_material_edit_from_the_host_rebakes(host):
    scene, delegate, render_pass = host
    scene.inputs["diffuseColor"] = ("color3f", (0.25, 0.25, 0.25))
    scene.change_tracker.mark_dirty(MATTE, DirtyBits.DirtyMaterialResource)
    images = render(render_pass)
    assert delegate.get_render_stats()["bakes"] == 2
    np.testing.assert_allclose(images[COLOR][..., :3], 0.5 * radiance((1.0, 60.0)), rtol=1e-4)


def test_a_bake_that_fails_is_named_once_and_retried_after_the_next_change(host):
    from lightspeed.specialize.diagnostics import LightspeedError

    scene, delegate, render_pass = host
    bindings = [AovBinding(COLOR, RenderBuffer(COLOR))]
    render(render_pass)
    # A resolution whose bake cannot fit in memory: refused by the estimate.
    delegate.set_render_setting("lightspeed:resolution", (200_000, 200_000))
    with pytest.raises(LightspeedError, match="the bake needs about"):
        render_pass.execute(bindings)
    render_pass.execute(bindings)  # not tried again until something changes
    assert not render_pass.is_converged()
    assert "the bake needs about" in delegate.get_render_stats()["bake_error"]
    delegate.set_render_setting("lightspeed:resolution", None)
    np.testing.assert_allclose(render(render_pass)[COLOR][..., :3], 0.5 * radiance((1.0, 60.0)),
                               rtol=1e-4)


def test_a_host_that_hides_every_prim_gets_the_background_not_an_error(host):
    scene, delegate, render_pass = host
    visible = scene.get_visible
    scene.get_visible = lambda prim_id: prim_id != "/Ground"  # the host hides the ground
    scene.change_tracker.mark_dirty("/Ground", DirtyBits.DirtyVisibility)
    bakes = delegate.get_render_stats()["bakes"]
    images = render(render_pass, PRIM_ID)
    assert delegate.get_render_stats()["bakes"] == bakes + 1
    np.testing.assert_array_equal(images[PRIM_ID][..., 0], 0)  # nothing in view (id 0)
    np.testing.assert_array_equal(images[COLOR][..., :3], 0.0)  # and no dome behind it
    scene.get_visible = visible
    scene.change_tracker.mark_dirty("/Ground", DirtyBits.DirtyVisibility)
