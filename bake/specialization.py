"""Specializing a whole scene: every material it renders, for its lights.

The specializing compiler (`lightspeed.specialize.specializer`) works on one
program; a shot needs it for every material the meshes bind, with the user's
editable-parameter globs applied to all of them, and GLSL for each pair of a
material and a kind of light the stage holds ("model only what a scene
requires": no light function for a type the stage lacks).  Lights with the
same program structure (type, shaping, point/line treatment, sample count)
and the same IES profile or dome texture share one shader - those files'
table sizes are compiled in - and their parameters are uniforms.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

from lightspeed.specialize.diagnostics import Diagnostics
from lightspeed.specialize.light_shaders import LightProgram, lower_light
from lightspeed.specialize.specializer import SpecializedProgram, check_editable_globs, specialize
from lightspeed.specialize.usdshade_frontend import MaterialPrograms

from .shot_setup import lower_scene_materials
from .scene import Light, Scene


@dataclass
class LightVariant:
    """Lights whose IR programs have the same structure, so one shader serves
    them all (their parameters differ only in uniform values)."""

    key: str
    lights: list[LightProgram]

    @property
    def program(self) -> LightProgram:
        return self.lights[0]


@dataclass
class MaterialSpecialization:
    material: str
    programs: MaterialPrograms
    specialized: SpecializedProgram
    shaders: dict[str, object] = field(default_factory=dict)  # variant key -> GlslShader


def light_variant_key(light: Light, program: LightProgram) -> str:
    features = [light.type]
    if light.has_shaping:
        features.append("shaped")
        if light.param("shaping:ies:file"):
            features.append(f"ies-{_file_tag(light.param('shaping:ies:file'))}")
    if light.param("texture:file"):
        texture = _file_tag(light.param("texture:file"))
        # A rect light's texture is swapped per light at draw time; a dome's
        # sampling tables are compiled into its shader.
        features.append(f"textured-{texture}" if light.type == "dome" else "textured")
    if light.type == "sphere" and light.param("treatAsPoint"):
        features.append("point")
    if light.type == "cylinder" and light.param("treatAsLine"):
        features.append("line")
    if light.type == "dome" and light.dome_pole_axis == "Z":
        features.append("poleZ")
    features.append(f"k{program.samples}")
    return "_".join(features)


def light_variants(scene: Scene, light_samples: int, diagnostics: Diagnostics) -> list[LightVariant]:
    variants: dict[str, LightVariant] = {}
    for light in scene.lights:
        program = lower_light(light, light_samples, diagnostics)
        key = light_variant_key(light, program)
        variants.setdefault(key, LightVariant(key, [])).lights.append(program)
    return list(variants.values())


def specialize_scene(scene: Scene, editable: list[str], *, materials: list[str] | None = None,
                     diagnostics: Diagnostics | None = None) -> list[MaterialSpecialization]:
    """Specialize every material the scene's meshes use (or those listed)."""
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    lowered = lower_scene_materials(scene, diagnostics)
    chosen = [path for path in lowered if path is not None]
    if materials:
        missing = [m for m in materials if m not in lowered]
        for m in missing:
            diagnostics.warn("no-material", m, "no mesh on the stage uses this material")
        chosen = [m for m in chosen if m in materials]
    if not materials and any(m.material_path is None or m.material_path not in scene.materials
                             for m in scene.meshes):
        chosen.append(None)
    check_editable_globs([lowered[path].surface for path in chosen], editable, diagnostics)
    results = []
    for path in chosen:
        programs = lowered[path]
        results.append(MaterialSpecialization(
            programs.path, programs, specialize(programs.surface, editable,
                                                diagnostics=diagnostics)))
    return results


def generate_shaders(spec: MaterialSpecialization, variants: list[LightVariant],
                     services=None) -> None:
    """GLSL for the material's light-independent term and each light variant
    (``services`` load the IES profiles and textures whose sizes the shaders
    compile in)."""
    from lightspeed.specialize.glsl_codegen import generate_shader

    name = file_stem(spec.material)
    spec.shaders["ambient"] = generate_shader(spec.specialized.dynamic, None,
                                              spec.specialized.layout, name=f"{name}_ambient",
                                              services=services)
    for variant in variants:
        spec.shaders[variant.key] = generate_shader(spec.specialized.dynamic, variant.program,
                                                    spec.specialized.layout,
                                                    name=f"{name}_{variant.key}",
                                                    services=services)


def file_stem(path: str) -> str:
    return re.sub(r"[^0-9A-Za-z_.-]+", "_", path.strip("/<>")) or "material"


class ShaderBenchmark:
    """Compile and time a material's shaders on this machine's OpenGL:
    compile+link (with llvmpipe's first-draw JIT) and one shading pass over
    ``samples`` synthetic shading samples per light variant.  The static
    program runs on points of a unit quad seen from above, so the cached
    values are plausible; the timings measure the dynamic code's cost."""

    def __init__(self, samples: int):
        from lightspeed.specialize.gpu_evaluator import GpuEvaluator
        from lightspeed.specialize.shading_points import ShadingServices

        # Measure cold compiles: Mesa would otherwise serve repeats from disk.
        os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")
        self.samples = samples
        self.gpu = GpuEvaluator()
        self.renderer = self.gpu.ctx.info.get("GL_RENDERER", "unknown")
        self.services = ShadingServices()

    def points(self):
        import numpy as np

        from lightspeed.specialize.shading_points import ShadingPoints

        n = self.samples
        rng = np.random.default_rng(0)
        p = np.column_stack([rng.uniform(-1, 1, (n, 2)), np.zeros(n)]).astype(np.float32)
        up = np.tile(np.float32([0, 0, 1]), (n, 1))
        eye = np.array([0.0, 0.0, 3.0], np.float32)
        incident = (p - eye) / np.linalg.norm(p - eye, axis=1, keepdims=True)
        globals_ = {"P": p, "N": up, "Ng": up, "I": incident.astype(np.float32),
                    "time": np.zeros(n, np.float32), "seed": rng.integers(0, 2 ** 31, n),
                    "prim_id": np.ones(n, np.int64)}
        return ShadingPoints(n, globals_, self.services)

    def measure(self, spec: MaterialSpecialization, variants: list[LightVariant]) -> dict:
        from lightspeed.specialize.interpreter import run_program

        sp = spec.specialized
        static = run_program(sp.static, self.points(), diagnostics=self.services.diagnostics)
        floats, ints = sp.layout.pack(static, self.samples)
        params = {name: p.default for name, p in sp.dynamic.params.items()}
        by_key = {v.key: v for v in variants}
        timings = {}
        for key, shader in spec.shaders.items():
            compiled = self.gpu.compile(shader)
            light = by_key[key].program if key in by_key else None
            draws = []
            for _ in range(3):  # the first pass allocates targets; keep the best
                self.gpu.shade(compiled, floats, ints, self.samples, params,
                               light.bindings if light else None)
                draws.append(self.gpu.last_timings["draw"])
            timings[key] = {"compile": compiled.compile_seconds * 1e3,
                            "shade": min(draws) * 1e3}
            compiled.release()
        return timings

    def release(self) -> None:
        self.gpu.release()


def _file_tag(path: str) -> str:
    return file_stem(os.path.splitext(os.path.basename(path))[0])
