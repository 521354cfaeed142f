"""Oracle step 2 (docs/architecture.md section 5): the static program in numpy plus the
dynamic program as GLSL on llvmpipe equals the full program in numpy, for
random materials (with and without textures, UsdTransform2d and primvar
readers), random shading points, random lights of every type and random
editable subsets edited after the bake, within float32 tolerance."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from lightspeed.specialize.cache_compression import compress
from lightspeed.specialize.glsl_codegen import generate_shader
from lightspeed.specialize.gpu_evaluator import GpuEvaluator
from lightspeed.specialize.interpreter import LightInstance, run_program
from lightspeed.specialize.specializer import specialize
from lightspeed.specialize.usdshade_frontend import lower_material

from PIL import Image

from literal_primvars import LiteralPrimvars
from test_specializer import (EDITABLE_GLOBS, new_values, random_light_program,
                              random_material, shading_points)

KINDS = ["sphere", "rect", "disk", "distant", "cylinder", "dome"]


@pytest.fixture(scope="module")
def texture_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("tex") / "noise.png"
    noise = np.random.default_rng(3).integers(0, 255, (16, 16, 3), dtype=np.uint8)
    Image.fromarray(noise, "RGB").save(path)
    return str(path)


@pytest.fixture(scope="module")
def gpu():
    """The evaluator on its own headless GL 4.3 context; one that cannot be
    made fails the tests (or skips them where LIGHTSPEED_ALLOW_NO_GL=1 says
    there is no GL on purpose): the suite's rule, tests/conftest.py."""
    evaluator = GpuEvaluator()
    yield evaluator
    evaluator.release()



@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 31), textured=st.booleans(), compressed=st.booleans(),
       edits=st.lists(st.sampled_from(EDITABLE_GLOBS), max_size=4, unique=True),
       kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=2, unique=True))
def test_static_numpy_plus_dynamic_glsl_equals_the_full_program(gpu, texture_file, seed, textured,
                                                                 compressed, edits, kinds):
    rng = np.random.default_rng(seed)
    material = random_material(rng, texture_file if textured else None)
    program = lower_material(material).surface
    n = 256
    points = shading_points(n, rng, LiteralPrimvars(st=rng.uniform(0, 2, (n, 2)),
                                             rough=rng.uniform(0.05, 1, n)))
    lights = [random_light_program(k, rng, i) for i, k in enumerate(kinds)]
    bindings = new_values(program, edits, rng)
    full = run_program(program, points, bindings=bindings, light_groups=True,
                       lights=[LightInstance(lp.program, lp.bindings, lp.samples, i)
                               for i, lp in enumerate(lights)])
    sp = specialize(program, edits)
    static = run_program(sp.static, points)
    if compressed:
        sp, _ = compress(sp, static)
    floats, ints = sp.layout.pack({k: v for k, v in static.items()
                                   if sp.layout.channels[k].stored}, n)

    def shade(light, index):
        compiled = gpu.compile(generate_shader(sp.dynamic, light, sp.layout))
        try:
            return gpu.shade(compiled, floats, ints, n, bindings,
                             light.bindings if light is not None else None, None, None,
                             light_index=index)
        finally:
            compiled.release()

    unlit = shade(None, 0)
    np.testing.assert_allclose(unlit, full["none"]["Ci"], rtol=1e-5, atol=1e-6)
    for index, light in enumerate(lights):
        got = shade(light, index)  # the light's contribution alone
        want = full[index]["Ci"] - full["none"]["Ci"]
        # Both sides are lit minus unlit in float32, so a faint light is known
        # to a few ulps of the lit surface, not of its own contribution.
        scale = max(np.abs(want).max(), 1e-6)
        ulps = 4 * np.finfo(np.float32).eps * np.abs(full[index]["Ci"]).max()
        np.testing.assert_allclose(got, want, rtol=1e-3, atol=max(2e-4 * scale, ulps),
                                   err_msg=f"{kinds[index]} light")
