"""twin simulate: a run written as a measurement file."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts, run_output_opts
from twin.cli.output import refuse_overwrites
from twin.cli.running import check_run_opts, check_something_written, check_speeds, run_command
from twin.core.errors import UsageError
from twin.io.output import refuse_overwrite
from twin.core.settings import DEFAULT_CONTROLLER_HZ, DEFAULT_DT

NAME = "simulate"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="simulate the spindle and write a measurement file")
    machine_opts(s)
    s.add_argument("--rpm", type=float, required=True, help="shaft speed, rpm (start speed of a ramp)")
    s.add_argument("--rpm-end", type=float, help="end speed of a linear ramp, rpm")
    s.add_argument("--duration", type=float, default=4.0, help="recorded time, s (default 4)")
    s.add_argument("--fs", type=float, default=5000.0, help="sampling rate, Hz (default 5000)")
    s.add_argument("--controller", choices=("continuous", "digital"),
                   help="the control law (default: the machine's: digital when its controller.sample_rate_hz "
                        "is set, else continuous)")
    s.add_argument("--controller-hz", type=float,
                   help="digital controller rate, Hz (>= 10000; default: the machine's "
                        f"controller.sample_rate_hz, else {DEFAULT_CONTROLLER_HZ:g})")
    s.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"largest integration step, s (default {DEFAULT_DT:g}, the engine's)")
    run_output_opts(s, settle=3.0)
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.io.runs import RunPlan
    from twin.sim.engine import Options, controller_options

    refuse_overwrites(args, args.machine, more=[args.out])
    refuse_overwrite(args.rrd, args.out)
    machine, names = machine_from_args(args)
    for name, v in (("--duration", args.duration), ("--dt", args.dt)):
        if not v > 0:
            raise UsageError(f"{name} must be above zero, not {v:g}")
    check_run_opts(args)
    check_speeds(machine, names, rpm=args.rpm, rpm_end=args.rpm_end)
    check_controller_hz(args, machine)
    check_something_written(args)
    plan = RunPlan(rpm=args.rpm, rpm_end=args.rpm_end, duration=args.duration, settle=args.settle,
                   options=controller_options(machine, Options(fs=args.fs, controller=args.controller,
                                                               controller_hz=args.controller_hz, dt=args.dt)),
                   noise_um=args.noise_um, offset_um=args.offset_um, seed=args.seed)
    return run_command(args, machine, names, NAME, plan, describe_run(args, machine, names, plan))


def check_controller_hz(args, machine) -> None:
    """--controller-hz only with a digital controller (asked for, or the machine's)."""
    law = args.controller or ("digital" if machine.controller_hz else "continuous")
    if args.controller_hz is not None and law != "digital":
        raise UsageError(f"--controller-hz {args.controller_hz:g} is the digital controller's rate, but the run's "
                         f"controller is continuous; add --controller digital")


def describe_run(args, machine, names, plan) -> dict:
    """The sidecar of a simulated measurement (``plan``: its RunPlan): how it was made."""
    from twin.io.runs import controller_keys, effect_values, law_text, sidecar

    speed = f"{args.rpm:g} rpm" if args.rpm_end is None else f"a ramp {args.rpm:g} -> {args.rpm_end:g} rpm"
    effects = ", ".join(effect_values(machine, names))
    return sidecar(f"twin simulate: {speed}, {args.duration:g} s at {args.fs:g} Hz, effects {effects}, "
                   f"{law_text(machine, plan)}; sensor noise {args.noise_um:g} um RMS.",
                   machine, names, plan, sets=args.set or [], extra=controller_keys(machine, plan))
