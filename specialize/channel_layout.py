"""The deep framebuffer's channel layout: where each cached value lives.

Paper section 3.2.1: cached values are addressed with compile-time offsets,
never with indices incremented at run time, so the static program (which
writes them) and the dynamic program (which reads them) agree by
construction.  A channel is one cached IR value; its scalars occupy
consecutive *slots* in one of two pools - float slots and integer slots
(seeds and prim ids must survive bit-exact, which float32 cannot promise
beyond 2^24).  On the GPU four slots share one RGBA texel.

After the bake has run the static program, compression (section 3.4) may
mark a channel ``literal`` (constant over the frame: inlined into the dynamic
code) or ``alias_of`` another channel with identical values; only the
remaining channels keep slots.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .ir import IRType


@dataclass(frozen=True)
class Channel:
    """One cached value: its IR type, pool, first slot and width, or how
    compression replaced it (a literal value, or the channel it duplicates)."""

    name: str
    type: IRType
    pool: str  # "float" | "int"
    offset: int
    literal: Any = None
    alias_of: str | None = None

    @property
    def width(self) -> int:
        return self.type.width

    @property
    def stored(self) -> bool:
        return self.literal is None and self.alias_of is None


@dataclass
class ChannelLayout:
    """All channels of one material's deep framebuffer, in slot order."""

    channels: dict[str, Channel] = field(default_factory=dict)

    @staticmethod
    def build(values: list[tuple[str, IRType]]) -> "ChannelLayout":
        """Assign consecutive slots, float and integer values in their pools."""
        layout = ChannelLayout()
        next_slot = {"float": 0, "int": 0}
        for name, t in values:
            pool = "int" if t.kind in ("int", "bool") else "float"
            layout.channels[name] = Channel(name, t, pool, next_slot[pool])
            next_slot[pool] += t.width
        return layout

    @property
    def float_slots(self) -> int:
        return max((c.offset + c.width for c in self.channels.values()
                    if c.pool == "float" and c.stored), default=0)

    @property
    def int_slots(self) -> int:
        return max((c.offset + c.width for c in self.channels.values()
                    if c.pool == "int" and c.stored), default=0)

    def resolve(self, name: str) -> Channel:
        """The channel that actually holds ``name``'s data (following aliases)."""
        channel = self.channels[name]
        while channel.alias_of is not None:
            channel = self.channels[channel.alias_of]
        return channel

    def pack(self, values: dict[str, np.ndarray], count: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-point channel arrays into the two slot pools: float32
        (count, float_slots) and uint32 (count, int_slots)."""
        floats = np.zeros((count, self.float_slots), np.float32)
        ints = np.zeros((count, self.int_slots), np.uint32)
        for channel in self.channels.values():
            if not channel.stored:
                continue
            data = np.broadcast_to(np.asarray(values[channel.name]),
                                   (count,) if channel.width == 1 else (count, channel.width))
            data = data.reshape(count, channel.width)
            if channel.pool == "float":
                floats[:, channel.offset:channel.offset + channel.width] = data
            else:
                ints[:, channel.offset:channel.offset + channel.width] = \
                    data.astype(np.int64).astype(np.uint32)
        return floats, ints

    def unpack(self, floats: np.ndarray, ints: np.ndarray) -> dict[str, np.ndarray]:
        """The inverse of `pack` for stored channels (aliases follow their
        target; literals are not per-point data)."""
        out = {}
        for name, channel in self.channels.items():
            if channel.literal is not None:
                continue
            source = self.resolve(name)
            pool = floats if source.pool == "float" else ints
            data = pool[:, source.offset:source.offset + source.width]
            if source.pool == "int":
                data = data.astype(np.int64)
            out[name] = data[:, 0] if source.width == 1 else data
        return out

    def with_compression(self, literals: dict[str, Any], aliases: dict[str, str]) -> "ChannelLayout":
        """A layout where ``literals`` are inlined, ``aliases`` point at the
        channel they duplicate, and the remaining channels are re-packed."""
        kept = [(n, c.type) for n, c in self.channels.items()
                if n not in literals and n not in aliases]
        packed = ChannelLayout.build(kept)
        for name, channel in self.channels.items():
            if name in literals:
                packed.channels[name] = replace(channel, offset=-1, literal=literals[name])
            elif name in aliases:
                packed.channels[name] = replace(channel, offset=-1, alias_of=aliases[name])
        # Keep the original order for readability.
        packed.channels = {n: packed.channels[n] for n in self.channels}
        return packed
