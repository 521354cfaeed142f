"""Cache compression (paper section 3.4): channels constant over the frame
become literals, identical channels share one slot, and the dynamic program
regenerated from the compressed layout folds what the literals make dead.

"Constant" and "identical" are over the whole frame - every sample, every
component - so the negative cases matter as much as the positive ones: two
channels equal on some samples but not all keep a slot each, and a channel
constant on some samples only stays stored.  A comparison of the first row
(or any prefix of the samples, or the first component of a vector) would
alias or inline them, and the image would be wrong on the samples that
differ; the cases below put the difference where such a shortcut cannot see
it, and check the image as well as the layout.
"""
from __future__ import annotations

import numpy as np
import pytest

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


N_POINTS = 30
# Samples where a channel departs from its twin, or from its constant: never
# sample 0, so a first-row comparison sees two equal channels (a constant
# one); the last alone defeats any comparison of a prefix of the samples.
DEPARTURES = {"the last sample": [N_POINTS - 1], "one sample mid-frame": [N_POINTS // 2],
              "every other sample but the first": list(range(1, N_POINTS, 2))}


def compressed_two_values(u, v, w):
    """`two_value_program` over points with primvars u, v, w: the
    compressed layout's channels by their variable's name, the stats, the
    points."""
    points = shading_points(len(u), np.random.default_rng(5), LiteralPrimvars(u=u, v=v, w=w))
    sp = specialize(two_value_program())
    compressed, stats = compress(sp, run_program(sp.static, points))
    by_label = {sp.channel_labels[n]: compressed.layout.channels[n] for n in sp.layout.channels}
    return by_label, stats, points


@pytest.mark.parametrize("where", DEPARTURES.values(), ids=DEPARTURES.keys())
def test_channels_equal_on_some_samples_but_not_all_keep_a_slot_each(where):
    rng = np.random.default_rng(2)
    u = rng.uniform(0, 1, N_POINTS)
    w = u.copy()
    w[where] += 0.5  # u * 2 and w * 2 differ there, agree everywhere else
    by_label, stats, points = compressed_two_values(u, np.full(N_POINTS, 0.25), w)
    for name in ("u", "w"):
        channel = by_label[name]
        assert channel.stored and channel.alias_of is None and channel.literal is None, name
    assert stats.aliased_channels == {}
    assert stats.unique_scalars == stats.varying_scalars  # nothing shared
    # And the image: an alias would read u's values where w's differ.
    split_and_compare(two_value_program(), points, [light("sphere", rng)], compressed=True)


@pytest.mark.parametrize("where", DEPARTURES.values(), ids=DEPARTURES.keys())
def test_a_channel_constant_on_some_samples_only_is_not_a_literal(where):
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 1, N_POINTS)
    v = np.full(N_POINTS, 0.25)
    v[where] = 0.75
    by_label, stats, points = compressed_two_values(u, v, u)
    assert by_label["v"].stored and by_label["v"].literal is None
    assert by_label["v"].name not in stats.literal_channels
    # The positive case still holds beside it: w is u on every sample.
    assert by_label["w"].alias_of == by_label["u"].name or \
        by_label["u"].alias_of == by_label["w"].name
    split_and_compare(two_value_program(), points, [light("sphere", rng)], compressed=True)


def two_colour_program():
    """Ci = sum of Cl * (a + c), a = 2 * (x, y, z) and c = 2 * (x, y', z):
    two colour channels whose first component is the same everywhere."""
    b = ProgramBuilder("colours", "surface", source="/colours")
    x, y, z = (b.primvar(n, FLOAT, 0.0) for n in ("x", "y", "z"))
    y2 = b.primvar("y2", FLOAT, 0.0)
    a = b.var("a", color(x * 2.0, y * 2.0, z * 2.0))
    c = b.var("c", color(x * 2.0, y2 * 2.0, z * 2.0))
    acc = b.var("acc", color(0.0))
    with b.illuminance():
        b.set(acc, acc + b.light("Cl") * a + b.light("Cl") * c)
    b.output("Ci", acc)
    return b.build()


def test_colour_channels_are_compared_in_every_component():
    """a and c are constant in red, agree in blue on every sample and in
    green on all but the last: neither is a literal and they keep two
    slots, since a channel is compared in every component (a comparison of
    the first component alone would make both literals, or alias them)."""
    rng = np.random.default_rng(6)
    x, z = np.full(N_POINTS, 0.3), rng.uniform(0, 1, N_POINTS)
    y = rng.uniform(0, 1, N_POINTS)
    y2 = y.copy()
    y2[-1] = 0.9
    points = shading_points(N_POINTS, rng, LiteralPrimvars(x=x, y=y, z=z, y2=y2))
    sp = specialize(two_colour_program())
    compressed, stats = compress(sp, run_program(sp.static, points))
    by_label = {sp.channel_labels[n]: compressed.layout.channels[n] for n in sp.layout.channels}
    for name in ("a", "c"):
        channel = by_label[name]
        assert channel.stored and channel.alias_of is None and channel.literal is None, name
    assert stats.aliased_channels == {}
    split_and_compare(two_colour_program(), points, [light("sphere", rng)], compressed=True)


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
