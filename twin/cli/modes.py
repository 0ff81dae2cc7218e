"""twin modes: the linear model's rotor modes and damped critical speeds."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts
from twin.core.units import RPM
from twin.effects import build_effects
from twin.linear.model import LinearModel, critical_speeds

NAME = "modes"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="linear model: rotor modes and damped critical speeds")
    machine_opts(s)
    s.add_argument("--rpm", type=float, default=0.0, help="spin speed of the mode table, rpm")
    s.set_defaults(func=run)


def run(args) -> int:
    machine, names = machine_from_args(args)
    effects = build_effects(machine, names)
    model = LinearModel(machine, effects, args.rpm * RPM)
    print(f"rotor modes at {args.rpm:g} rpm ({', '.join(effects)}):")
    if machine.controller_hz:
        print(f"  digital controller at {machine.controller_hz:g} Hz: the sampled loop's modes")
    print("  frequency      rpm  damping  whirl")
    for mode in model.rotor_modes():
        print(f"  {mode.freq_hz:7.2f} Hz {mode.freq_hz * 60:8.1f}  {mode.zeta:7.3f}  {mode.whirl}")
    speeds = critical_speeds(machine, effects)
    print("damped critical speeds (rpm): " + ", ".join(f"{c['rpm']:.0f} ({c['whirl']})" for c in speeds))
    return 0
