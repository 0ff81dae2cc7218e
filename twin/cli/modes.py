"""twin modes: the linear model's rotor modes (shapes, equivalent bearings) and damped critical speeds."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts
from twin.cli.output import Output, add_options, emit, refuse_overwrites

NAME = "modes"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="linear model: rotor modes, their shapes and equivalent bearings, critical speeds",
                       description="The linear model's rotor modes: frequency, damping, whirl, shape (cylindrical or "
                                   "conical, with the ratio of the sensor planes' amplitudes) and each bearing's "
                                   "equivalent stiffness and damping at the mode's frequency (from the controller's "
                                   "frequency response); the derived k_s, k_i, k_m; the damped critical speeds. Exit "
                                   "status 3 when the closed loop is unstable.")
    machine_opts(s)
    s.add_argument("--rpm", type=float, default=0.0, help="spin speed of the mode table, rpm")
    add_options(s, "the modes")
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.modes import rotor_modes

    refuse_overwrites(args, args.machine)
    machine, names = machine_from_args(args)
    emit(args, Output(rotor_modes(machine, names, args.rpm)))
    return 0
