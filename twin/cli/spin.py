"""twin spin: a scripted spin-up or spin-down through a speed-controlled drive."""
from __future__ import annotations

import numpy as np

from twin.cli.options import machine_from_args, machine_opts, run_output_opts
from twin.cli.output import refuse_overwrites
from twin.cli.running import check_run_opts, check_something_written, check_speeds, run_command
from twin.core.errors import UsageError

NAME = "spin"
RATE_TOLERANCE = 0.03   # a rate this much below the asked one is said


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="a scripted spin-up or spin-down (speed-controlled drive)")
    machine_opts(s)
    s.add_argument("--from", dest="from_rpm", type=float, required=True, metavar="RPM", help="start speed, rpm")
    s.add_argument("--to", dest="to_rpm", type=float, required=True, metavar="RPM", help="end speed, rpm")
    s.add_argument("--rate", type=float, required=True, metavar="RPM_PER_S", help="ramp rate, rpm/s")
    s.add_argument("--fs", type=float, default=5000.0, help="sampling rate, Hz")
    run_output_opts(s, settle=1.0)
    s.set_defaults(func=run)


def run(args) -> int:
    """A spin-up or spin-down through a speed-controlled drive (torque, speed from the dynamics)."""
    from twin.io.runs import RunPlan, sidecar
    from twin.sim.engine import Options

    refuse_overwrites(args, args.machine, more=[args.out])
    if not args.rate > 0 or args.from_rpm == args.to_rpm:
        raise UsageError("--from and --to must be different speeds, and --rate above zero")
    check_run_opts(args)
    machine, names = machine_from_args(args)
    check_speeds(machine, names, **{"from": args.from_rpm, "to": args.to_rpm})
    check_something_written(args)
    plan = RunPlan(rpm=args.from_rpm, rpm_end=args.to_rpm, duration=abs(args.to_rpm - args.from_rpm) / args.rate,
                   settle=args.settle, options=Options(fs=args.fs, drive="speed"),
                   noise_um=args.noise_um, offset_um=args.offset_um, seed=args.seed)
    kind = "spin-down" if args.to_rpm < args.from_rpm else "spin-up"
    described = sidecar(f"twin spin: {kind} {args.from_rpm:g} -> {args.to_rpm:g} rpm at {args.rate:g} rpm/s, "
                        "speed-controlled drive", machine, names, plan, sets=args.set or [],
                        extra={"rate_rpm_s": args.rate, "drive_torque_max_nm": plan.options.drive_torque_max})

    def note_reached(record):
        """The rate and end speed the torque-limited drive reached, into the sidecar."""
        rate, end = reached(record)
        described.update(rate_reached_rpm_s=rate, speed_rpm_end_reached=end)

    def short_of_the_rate(outcome):
        """What to say when the drive fell short of the rate asked, or None."""
        rate, end = reached(outcome.record)
        if rate >= (1 - RATE_TOLERANCE) * args.rate:
            return None
        return (f"the drive's torque limit ({plan.options.drive_torque_max:g} N m) held the rate to {rate:.0f} rpm/s, "
                f"not the {args.rate:g} rpm/s asked: the record ends at {end:.0f} rpm, not {args.to_rpm:g} rpm")

    return run_command(args, machine, names, NAME, plan, described, before_writing=note_reached,
                       after=short_of_the_rate)


def reached(record) -> tuple[float, float]:
    """(the ramp rate the record reached, rpm/s, past the drive's start-up lag; its end speed, rpm)."""
    speed, t = record["speed_rpm"], record.t
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    rate = abs(float(np.polyfit(t[half], speed[half], 1)[0])) if half.sum() > 2 else 0.0
    return rate, float(speed[-1])
