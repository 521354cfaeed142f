"""Cache compression (paper section 3.4, docs/architecture.md section 3.4).

Static analysis is conservative; the data is not.  After the bake has run a
material's static program over every shading sample of the frame, each
channel is examined:

* **constant over the frame** - every sample holds the same value: the
  channel becomes a literal in the dynamic program;
* **identical to another channel** - the same values sample for sample: it
  becomes an alias and shares that channel's slots.

The dynamic program is then rewritten on the compressed layout and simplified
(`ir_simplify.py`), which is where literal inputs fold away whole terms, and
its code is regenerated from it.  `CompressionStats` reports the scalar
counts the way the paper's Fig. 3-4 does: dynamic (what the analysis cached)
-> varying (not constant) -> unique (not duplicated).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .channel_layout import ChannelLayout
from .ir import CacheRead, Call, Const, Expr, PrimvarRead, Program, map_expressions
from .ir_simplify import cache_reads, simplify
from .specializer import SpecializedProgram


@dataclass
class CompressionStats:
    dynamic_scalars: int
    varying_scalars: int
    unique_scalars: int
    literal_channels: list[str]
    aliased_channels: dict[str, str]
    unread_channels: list[str]

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def compress(specialized: SpecializedProgram, channels: dict[str, np.ndarray]
             ) -> tuple[SpecializedProgram, CompressionStats]:
    """``specialized`` rewritten for the values its static program produced
    over a whole frame (``channels``: name -> per-sample array)."""
    layout = specialized.layout
    literals: dict[str, object] = {}
    aliases: dict[str, str] = {}
    by_content: dict[tuple, str] = {}
    for name, channel in layout.channels.items():
        values = np.asarray(channels[name])
        if values.size == 0:
            continue
        flat = values.reshape(values.shape[0], -1)
        if np.all(flat == flat[0]):
            first = flat[0]
            literals[name] = first.item() if first.size == 1 else tuple(first.tolist())
            continue
        key = (channel.type.name, flat.dtype.str, flat.tobytes())
        twin = by_content.get(key)
        if twin is not None:
            aliases[name] = twin
        else:
            by_content[key] = name
    dynamic = simplify(_rewrite_channels(specialized.dynamic, layout, literals, aliases))
    still_read = cache_reads(dynamic)
    # Channels no dynamic code reads any more (simplification removed their
    # last use) need no storage; aliases of those go too.  The light-loop
    # globals stay: the light shaders read them.
    unread = [n for n in layout.channels
              if n not in literals and not n.startswith("global:")
              and (aliases.get(n, n) not in still_read)]
    for name in unread:
        aliases.pop(name, None)
        literals[name] = _zero_like(layout.channels[name])
    compressed_layout = layout.with_compression(literals, aliases)
    stats = CompressionStats(
        dynamic_scalars=sum(c.width for c in layout.channels.values()),
        varying_scalars=sum(c.width for n, c in layout.channels.items()
                            if n not in literals or n in unread),
        unique_scalars=compressed_layout.float_slots + compressed_layout.int_slots,
        literal_channels=sorted(n for n in literals if n not in unread),
        aliased_channels=dict(aliases), unread_channels=unread)
    return replace(specialized, dynamic=dynamic, layout=compressed_layout), stats


def apply_compression(specialized: SpecializedProgram, compressed_layout: ChannelLayout
                      ) -> SpecializedProgram:
    """``specialized`` rewritten for a compressed layout that `compress`
    produced from the same specialization (a stored bake's): the very same
    dynamic program, without the frame's data.  Raises ValueError when the
    layout does not belong to this specialization."""
    layout = specialized.layout
    if list(layout.channels) != list(compressed_layout.channels) or any(
            layout.channels[n].type != compressed_layout.channels[n].type for n in layout.channels):
        raise ValueError(f"{specialized.source or specialized.name}: the stored channel layout "
                         "does not match this material's specialization")
    literals = {n: c.literal for n, c in compressed_layout.channels.items() if c.literal is not None}
    aliases = {n: c.alias_of for n, c in compressed_layout.channels.items()
               if c.alias_of is not None}
    # Unread channels were made zero literals after simplification; they are
    # read by nothing, so inlining them up front yields the same program.
    dynamic = simplify(_rewrite_channels(specialized.dynamic, layout, literals, aliases))
    return replace(specialized, dynamic=dynamic, layout=compressed_layout)


def _zero_like(channel):
    return 0.0 if channel.width == 1 else tuple(0.0 for _ in range(channel.width))


def _rewrite_channels(program, layout: ChannelLayout, literals: dict, aliases: dict):
    """Literal channels become constants, aliases read their twin."""
    memo: dict = {}
    body = map_expressions(program.body,
                           lambda expr: _map_reads(expr, memo, layout, literals, aliases))
    return Program(program.name, program.kind, body, dict(program.outputs),
                   dict(program.params), program.source, program.notes)


def _map_reads(expr: Expr, memo: dict, layout, literals, aliases) -> Expr:
    if expr.id in memo:
        return memo[expr.id]
    out = expr
    if isinstance(expr, CacheRead):
        if expr.name in literals:
            out = Const(literals[expr.name], expr.type)
        elif expr.name in aliases:
            out = CacheRead(aliases[expr.name], expr.type)
    elif isinstance(expr, Call):
        args = tuple(_map_reads(a, memo, layout, literals, aliases) for a in expr.args)
        if any(a is not b for a, b in zip(args, expr.args)):
            out = Call(expr.op, args, expr.type)
    elif isinstance(expr, PrimvarRead):
        raise TypeError("dynamic programs read no primvars")
    memo[expr.id] = out
    return out
