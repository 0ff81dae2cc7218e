"""A machine as a run asks for it: the machine file, effects switched on, values set.

``NAME.KEY=VALUE`` sets an effect parameter (``ump.scale=1.3``) or a machine value
(``rotor.mass=6.2``); the command line's ``--effects`` and ``--set`` and the batch
sweeps both come through here.
"""
from __future__ import annotations

import json

from twin.core.catalogue import ALWAYS_ON, REGISTRY, known
from twin.core.errors import UsageError
from twin.core.machine import SCHEMA, Machine

#: the engine's defaults the command line shows (twin.sim.engine.Options)
DEFAULT_DT = 2e-4                 # s, the RK4 step at most
DEFAULT_CONTROLLER_HZ = 20000.0   # Hz, a digital run's rate when neither the options nor the machine say
#: the analyses' defaults the command line shows
RINGING_BAND_HZ = (5.0, 300.0)    # Hz, where twin ringing looks for modes (twin.analysis.running_modes)


def effect_list(text: str | None) -> list[str]:
    """Effect names of a comma-separated list, each checked against the catalogue."""
    names = [n.strip() for n in (text or "").split(",") if n.strip()]
    for n in names:
        if not known(n):
            raise UsageError(f"unknown effect {n!r}; valid effects: {', '.join(sorted(REGISTRY))}")
    return names


def parse_value(text: str):
    """The VALUE of NAME.KEY=VALUE: a number or a list (JSON)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise UsageError(f"--set value {text!r} is not a number or a list") from None


def configure(machine_path, effects: list[str] | None = None,
              settings: list[str] | None = None) -> tuple[Machine, list[str]]:
    """(machine, names of the effects on besides the always-on ones): the machine file at
    ``machine_path`` (None: the reference machine), with ``effects`` switched on and each
    ``NAME.KEY=VALUE`` of ``settings`` applied. Effects already in the machine file stay on."""
    machine = Machine.load(machine_path)
    names = list(dict.fromkeys([*machine.effects, *(effects or [])]))
    eff = {n: dict(machine.effects.get(n, {})) for n in names if n not in ALWAYS_ON}
    eff.update({n: dict(p) for n, p in machine.effects.items() if n in ALWAYS_ON})   # e.g. unbalance.scale
    raw = {k: dict(v) for k, v in machine.data.items() if k != "effects"}
    for item in settings or []:
        head, param, value = split_setting(item)
        if head in REGISTRY and head in raw and param not in REGISTRY[head].params:
            # amb and unbalance are effects and machine sections: a key the effect lacks is the section's
            if param not in SCHEMA.get(head, raw[head]):
                keys = [*(f"{head}.{k}" for k in REGISTRY[head].params), *(f"{head}.{k}" for k in SCHEMA[head])]
                raise UsageError(f"--set {item!r}: unknown key {head}.{param}; valid keys: {', '.join(keys)}")
            raw[head][param] = value
        elif head in REGISTRY:
            if head in ALWAYS_ON:
                eff.setdefault(head, {})[param] = value
            elif head not in eff:
                raise UsageError(f"--set {item!r}: effect {head!r} is not on; add it with --effects")
            else:
                eff[head][param] = value
        elif head in raw:
            if param not in SCHEMA.get(head, raw[head]):     # optional keys may be set where the file lacks them
                raise UsageError(f"--set {item!r}: unknown key {head}.{param}; valid keys: "
                                 f"{', '.join(SCHEMA.get(head, raw[head]))}")
            raw[head][param] = value
        else:
            raise UsageError(f"--set {item!r}: {head!r} is neither an effect nor a machine section")
    raw["effects"] = eff
    return Machine(raw, machine.source), [n for n in names if n not in ALWAYS_ON]


def split_setting(item: str) -> tuple[str, str, object]:
    """NAME.KEY=VALUE as (NAME, KEY, value)."""
    key, sep, text = item.partition("=")
    head, dot, param = key.strip().partition(".")
    if not sep or not dot or not param:
        raise UsageError(f"--set {item!r}: expected NAME.KEY=VALUE, such as ump.scale=1.3")
    return head, param, parse_value(text)
