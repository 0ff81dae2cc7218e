"""twin spin: a scripted spin-up or spin-down through a speed-controlled drive."""
from __future__ import annotations

import numpy as np

from twin.cli.options import machine_from_args, machine_opts, run_output_opts
from twin.cli.running import check_run_opts, check_speeds, effect_values, plugin_origins, run_to_outputs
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
    if not args.rate > 0 or args.from_rpm == args.to_rpm:
        raise UsageError("--from and --to must be different speeds, and --rate above zero")
    check_run_opts(args)
    machine, names = machine_from_args(args)
    check_speeds(machine, names, **{"from": args.from_rpm, "to": args.to_rpm})
    duration = abs(args.to_rpm - args.from_rpm) / args.rate
    opts = Options(fs=args.fs, drive="speed")
    kind = "spin-down" if args.to_rpm < args.from_rpm else "spin-up"
    sidecar = {"description": f"twin spin: {kind} {args.from_rpm:g} -> {args.to_rpm:g} rpm at {args.rate:g} rpm/s, "
                              "speed-controlled drive",
               "effects": effect_values(machine, names), "speed_rpm": args.from_rpm,
               "speed_rpm_end": args.to_rpm, "rate_rpm_s": args.rate, "sampling_hz": args.fs,
               "noise_um_rms": args.noise_um, "offset_um_max": args.offset_um, "seed": args.seed,
               "settle_s": args.settle, "drive_torque_max_nm": opts.drive_torque_max,
               "set": list(getattr(args, "set", None) or []),    # --set as given: machine values and effect parameters
               **({"plugins": plugin_origins(names)} if plugin_origins(names) else {})}

    def reached(res):
        """The rate and end speed the torque-limited drive reached, into the sidecar; what to
        say when it fell short of the rate asked."""
        sp, t = res["speed_rpm"], res.t
        half = t >= t[0] + 0.5 * (t[-1] - t[0])      # past the drive's start-up lag
        rate = abs(float(np.polyfit(t[half], sp[half], 1)[0])) if half.sum() > 2 else 0.0
        sidecar.update(rate_reached_rpm_s=rate, speed_rpm_end_reached=float(sp[-1]))
        if rate < (1 - RATE_TOLERANCE) * args.rate:
            return (f"the drive's torque limit ({opts.drive_torque_max:g} N m) held the rate to {rate:.0f} rpm/s, "
                    f"not the {args.rate:g} rpm/s asked: the record ends at {sp[-1]:.0f} rpm, not {args.to_rpm:g} rpm")
        return None

    return run_to_outputs(args, machine, names, NAME, rpm=args.from_rpm, rpm_end=args.to_rpm,
                          duration=duration, options=opts, sidecar=sidecar, after=reached)


RATE_TOLERANCE = 0.03   # a rate this much below the asked one is said
