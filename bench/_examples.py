"""Deterministic valid instances of every message, drawn field by field from the codec's own spec."""

from __future__ import annotations

import random

from shared import messages as M


def value(conv, rng: random.Random):
    """A valid value for one field converter of the codec."""
    if isinstance(conv, M._Float):
        return rng.uniform(max(conv.lo, -1e3), min(conv.hi, 1e3))
    if isinstance(conv, M._Int):
        return rng.randint(max(conv.lo, 0), min(conv.hi, 10**6))
    if isinstance(conv, M._Bool):
        return rng.random() < 0.5
    if isinstance(conv, M._Str):
        return rng.choice(conv.choices) if conv.choices else rng.choice(["r1", "", "robot-7"])
    if isinstance(conv, M._Bytes):
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, 16)))
    if isinstance(conv, M._Optional):
        return None if rng.random() < 0.3 else value(conv.inner, rng)
    if isinstance(conv, M._Tuple):
        if conv.variable:
            return tuple(value(conv.items[0], rng) for _ in range(rng.randint(0, 4)))
        return tuple(value(c, rng) for c in conv.items)
    if isinstance(conv, M._Record):
        return typical(conv.cls, rng)
    raise TypeError(f"no example for {conv!r}")


def typical(cls, rng: random.Random | None = None):
    """One valid instance of message class `cls` (the same for the same rng state)."""
    rng = rng or random.Random(7)
    return cls(**{name: value(conv, rng) for name, conv in cls._spec})
