"""The catalogue of effects: their registry by stable name (PHYSICS.md) and the
specification of their parameters.

Effects register themselves here when their modules are imported (twin.effects); the
machine file's [effects] tables are checked against it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from twin.core.errors import MachineError

REGISTRY: dict[str, type] = {}
ALWAYS_ON = ("amb", "unbalance")


@dataclass(frozen=True)
class Param:
    default: float
    unit: str
    doc: str
    fit: bool = True          # adjusted by the diagnosis
    lo: float = -math.inf     # physical range, inclusive
    hi: float = math.inf
    angle: bool = False       # wraps modulo ``period``
    period: float = 2 * math.pi
    step: float = 0.1         # typical size of a fit step (initial simplex)


def register(cls: type) -> type:
    """Class decorator: make an effect known under its catalogue name."""
    if cls.name in REGISTRY and REGISTRY[cls.name] is not cls:
        raise ValueError(f"effect {cls.name!r} is already registered by {REGISTRY[cls.name].__module__}")
    REGISTRY[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


def lookup(name: str) -> type:
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown effect {name!r}; valid effects: {', '.join(sorted(REGISTRY))}") from None


def check_effect_params(name: str, values: dict, where: str = "") -> dict[str, float]:
    """Validate parameters of effect ``name``; raise ValueError naming the key and the range."""
    cls = lookup(name)
    where = where or name
    out = {}
    for k, v in values.items():
        if k not in cls.params:
            valid = ", ".join(cls.params) or "none"
            raise MachineError(f"unknown key {where}.{k} = {v!r}; valid parameters of {name}: {valid}")
        spec = cls.params[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise MachineError(f"{where}.{k} = {v!r}: expected a number in [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        if not spec.lo <= v <= spec.hi:
            raise MachineError(f"{where}.{k} = {v!r}: out of range, allowed [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        out[k] = float(v)
    return out


