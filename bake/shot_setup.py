"""What the reference render and the bake set up the same way for a frame.

docs/architecture.md section 3.4: the bake reuses the reference renderer's visibility
so that differences between the preview and the final frame isolate shading
approximations.  Both therefore start here - render space, the ray tracer,
the materials and lights lowered to IR, the shading services - and trace the
frame's visibility samples with `trace_shot`, which gives bit-identical hit
lists for equal resolution, samples, seed, opacity threshold and depth of
field.
"""
from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.interpreter import LightInstance
from lightspeed.specialize.light_shaders import LightProgram, lower_light
from lightspeed.specialize.shading_points import ShadingServices
from lightspeed.specialize.usdshade_frontend import (MaterialPrograms,
                                                     fallback_material_programs, lower_material)

from .camera_rays import generate_camera_samples, render_origin
from .hit_shading import HitShading
from .pixel_filter import PixelFilter
from .ray_tracer import RayTracer
from .scene import Scene
from .visibility import HitLists, trace_visibility


@dataclass(frozen=True)
class SamplingSettings:
    """The settings that decide a frame's visibility samples, hit lists and
    pixel weights; `ReferenceSettings` and `BakeSettings` extend them, so
    equal values give the same samples, hits and filter taps.

    ``samples`` is S: S x S visibility samples per pixel.  ``light_samples``
    is the number of samples each area or dome light takes per shading point.
    ``resolution`` None uses the stage's render settings.
    """

    resolution: tuple[int, int] | None = None
    samples: int = 4
    seed: int = 0
    light_samples: int = 4
    pixel_filter: PixelFilter = PixelFilter()
    opacity_threshold: float = 0.995
    depth_of_field: bool = True

    def __post_init__(self):
        if self.samples < 1 or self.light_samples < 1:
            raise ValueError("samples and light samples must be at least 1")
        if not 0.0 < self.opacity_threshold <= 1.0:
            raise ValueError("opacity threshold must be in (0, 1]")
        if self.resolution is not None and min(self.resolution) <= 0:
            raise ValueError(f"resolution {self.resolution[0]}x{self.resolution[1]} is empty: "
                             "width and height must be positive")


@dataclass
class ShotSetup:
    """A frame ready to trace and shade: render space (world minus
    ``origin``, the camera at mid-shutter), the ray tracer, every material
    and light in IR, the services shading needs, and `HitShading` at the
    visibility samples' footprint."""

    width: int
    height: int
    depth_of_field: bool
    origin: np.ndarray
    tracer: RayTracer
    materials: dict[str | None, MaterialPrograms]
    services: ShadingServices
    shading: HitShading
    light_programs: list[LightProgram]
    lights: list[LightInstance]


def lower_scene_materials(scene: Scene, diagnostics: Diagnostics) -> dict[str | None, MaterialPrograms]:
    """IR programs for every material the meshes use (None: the fallback)."""
    materials: dict[str | None, MaterialPrograms] = {None: fallback_material_programs()}
    used = {m.material_path for m in scene.meshes if m.material_path}
    for path in sorted(used):
        material = scene.materials.get(path)
        materials[path] = (lower_material(material, diagnostics) if material is not None
                           else materials[None])
    return materials


def render_space_light(program: LightProgram, origin: np.ndarray) -> dict:
    """Bindings with the light's matrices moved into render space (from the
    float64 transform: a float32 world matrix would lose the precision
    camera-relative rendering is there to keep)."""
    bindings = dict(program.bindings)
    m = np.asarray(program.transform, np.float64).reshape(4, 4).copy()
    m[3, :3] -= origin
    bindings["light_to_world"] = m.reshape(16).astype(np.float32)
    bindings["world_to_light"] = np.linalg.inv(m).reshape(16).astype(np.float32)
    return bindings


def prepare_shot(scene: Scene, settings: SamplingSettings, diagnostics: Diagnostics) -> ShotSetup:
    width, height = settings.resolution or scene.render_settings.resolution
    dof = settings.depth_of_field and not scene.render_settings.disable_depth_of_field
    origin = render_origin(scene.camera)
    tracer = RayTracer(scene, origin)
    materials = lower_scene_materials(scene, diagnostics)
    services = ShadingServices(diagnostics=diagnostics)
    services.light_links = {i: light.light_link for i, light in enumerate(scene.lights)}
    shading = HitShading(scene, tracer, materials, services, scene.camera, width, height,
                         settings.samples, dof)
    light_programs = [lower_light(light, settings.light_samples, diagnostics)
                      for light in scene.lights]
    lights = [LightInstance(lp.program, render_space_light(lp, origin), lp.samples, i, lp.path)
              for i, lp in enumerate(light_programs)]
    return ShotSetup(width, height, dof, origin, tracer, materials, services, shading,
                     light_programs, lights)


def trace_shot(scene: Scene, setup: ShotSetup, settings: SamplingSettings) -> HitLists:
    """The frame's visibility samples and their front-to-back hit lists."""
    samples = generate_camera_samples(setup.width, setup.height, settings.samples,
                                      settings.seed, len(scene.motion_times))
    return trace_visibility(scene.camera, samples, setup.tracer, setup.shading,
                            seed=settings.seed, opacity_threshold=settings.opacity_threshold,
                            depth_of_field=setup.depth_of_field)
