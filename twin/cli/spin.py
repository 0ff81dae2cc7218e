"""twin spin: a scripted spin-up or spin-down through a speed-controlled drive."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts, run_output_opts
from twin.cli.running import run_to_outputs
from twin.core.errors import UsageError
from twin.io.output import refuse_overwrite
from twin.sim.engine import Options

NAME = "spin"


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
    for out in (args.out, args.rrd):
        refuse_overwrite(out, args.machine)
    if args.rate <= 0 or args.from_rpm <= 0 or args.to_rpm <= 0 or args.from_rpm == args.to_rpm:
        raise UsageError("--from and --to must be different speeds above zero, and --rate above zero")
    machine, names = machine_from_args(args)
    duration = abs(args.to_rpm - args.from_rpm) / args.rate
    opts = Options(fs=args.fs, drive="speed")
    kind = "spin-down" if args.to_rpm < args.from_rpm else "spin-up"
    sidecar = {"description": f"twin spin: {kind} {args.from_rpm:g} -> {args.to_rpm:g} rpm at {args.rate:g} rpm/s, "
                              "speed-controlled drive",
               "effects": {n: machine.effects.get(n, {}) for n in names}, "speed_rpm": args.from_rpm,
               "speed_rpm_end": args.to_rpm, "rate_rpm_s": args.rate, "sampling_hz": args.fs,
               "noise_um_rms": args.noise_um, "seed": args.seed}
    return run_to_outputs(args, machine, names, NAME, rpm=args.from_rpm, rpm_end=args.to_rpm,
                          duration=duration, options=opts, sidecar=sidecar)
