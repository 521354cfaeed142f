"""Cache compression (paper section 3.4): channels constant over the frame
become literals, identical channels share one slot, and the dynamic program
regenerated from the compressed layout folds what the literals make dead."""
from __future__ import annotations

import numpy as np

from lightspeed.specialize import ir
from lightspeed.specialize.cache_compression import compress
from lightspeed.specialize.interpreter import run_program
from lightspeed.specialize.ir import FLOAT
from lightspeed.specialize.ir_builder import ProgramBuilder, color
from lightspeed.specialize.ir_simplify import cache_reads, simplify
from lightspeed.specialize.specializer import specialize
from lightspeed.specialize.usdshade_frontend import lower_material

from literal_primvars import LiteralPrimvars
from test_specializer import (dynamic_points, light, random_material, shading_points,
                              split_and_compare)


def two_value_program():
    """Ci = sum of Cl * (u + v + w) with u varying, v constant and w == u."""
    b = ProgramBuilder("c", "surface", source="/c")
    u = b.var("u", b.primvar("u", FLOAT, 0.0) * 2.0)
    v = b.var("v", b.primvar("v", FLOAT, 0.0) + 1.0)
    w = b.var("w", b.primvar("w", FLOAT, 0.0) * 2.0)
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        b.set(acc, acc + b.light("Cl") * u + b.light("Cl") * v + b.light("Cl") * w)
    b.output("Ci", acc)
    return b.build()


def test_constant_channel_becomes_a_literal_and_identical_ones_share_a_slot():
    rng = np.random.default_rng(0)
    n = 30
    u = rng.uniform(0, 1, n)
    points = shading_points(n, rng, LiteralPrimvars(u=u, v=np.full(n, 0.25), w=u))
    sp = specialize(two_value_program())
    channels = run_program(sp.static, points)
    compressed, stats = compress(sp, channels)
    label = {name: sp.channel_labels[name] for name in sp.layout.channels}
    by_label = {label[n]: compressed.layout.channels[n] for n in sp.layout.channels}
    assert by_label["v"].literal == 1.25  # 0.25 + 1 on every sample
    u, w = by_label["u"], by_label["w"]
    kept, twin = (u, w) if u.stored else (w, u)
    assert kept.stored and twin.alias_of == kept.name  # one slot for both
    # Scalars: acc (3) + u + v + w cached, v constant, w duplicate: the
    # paper's dynamic -> varying -> unique.
    globals_scalars = 3 * 4 + 2  # P, N, Ng, I; seed, prim_id
    assert stats.dynamic_scalars == globals_scalars + 6
    # Constant over these points: acc's start (3), v (1), and of the globals
    # Ng (3: every point faces +Z) and prim_id (1).
    assert stats.varying_scalars == stats.dynamic_scalars - (3 + 1 + 3 + 1)
    assert stats.unique_scalars == stats.varying_scalars - 1
    # The compressed program reads only the kept channel of the three.
    reads = cache_reads(compressed.dynamic)
    assert kept.name in reads and twin.name not in reads and by_label["v"].name not in reads


def test_compressed_dynamic_program_gives_the_same_image():
    rng = np.random.default_rng(1)
    n = 30
    u = rng.uniform(0, 1, n)
    points = shading_points(n, rng, LiteralPrimvars(u=u, v=np.full(n, 0.25), w=u))
    split_and_compare(two_value_program(), points, [light("sphere", rng)], compressed=True)


def test_statically_zero_clearcoat_removes_the_clearcoat_lobe():
    def dynamic_ops(clearcoat: float) -> int:
        rng = np.random.default_rng(4)
        material = random_material(rng, None)
        surf = material.nodes["/World/Looks/M/Surface"]
        surf.inputs["clearcoat"] = type(surf.inputs["clearcoat"])(
            "clearcoat", "", value=clearcoat, param_path=surf.inputs["clearcoat"].param_path)
        program = lower_material(material).surface
        points = shading_points(20, rng)
        sp = specialize(program)
        compressed, _ = compress(sp, run_program(sp.static, points))
        return sum(1 for n in compressed.dynamic.walk_expressions() if isinstance(n, ir.Call))

    with_coat, without = dynamic_ops(0.7), dynamic_ops(0.0)
    # The coat lobe is a GGX D and two Smith terms with its own Fresnel: well
    # over a dozen operations disappear when clearcoat is a literal 0.
    assert with_coat - without >= 12


def test_simplify_folds_literals_and_drops_what_becomes_dead():
    b = ProgramBuilder("s", "surface")
    x = b.var("x", ir.call("sqrt", 16.0) + 1.0)  # folds to 5
    unused = b.var("unused", ir.CacheRead("c0", FLOAT) * 3.0)
    with b.if_(ir.Const(False, ir.BOOL)):
        b.set(x, ir.CacheRead("c1", FLOAT))
    b.output("Ci", color(ir.CacheRead("c2", FLOAT) * 0.0 + x))
    simple = simplify(b.build())
    assert cache_reads(simple) == set()  # c0 dead, c1 in a never-taken branch, c2 * 0
    assert unused.name == "unused"
    out = run_program(simple, dynamic_points(shading_points(2, np.random.default_rng(0)), {}))
    np.testing.assert_allclose(out["Ci"], 5.0)
