"""twin campbell: the rotor modes' frequencies and damping against speed, with the 1X line."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts
from twin.cli.output import Output, add_options, emit, refuse_overwrites
from twin.core.errors import UnstableMachine, UsageError

NAME = "campbell"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="Campbell diagram: mode frequencies and damping against speed, 1X crossings",
                       description="Damped natural frequencies and damping ratios of the rotor modes against speed, "
                                   "forward and backward (the gyroscopic split), and the critical speeds where the "
                                   "1X line crosses them, from the linear model. Exit status 3 when the closed loop "
                                   "is unstable at some speed of the range.")
    machine_opts(s)
    s.add_argument("--to", dest="to_rpm", type=float, required=True, metavar="RPM", help="top speed, rpm")
    s.add_argument("--from", dest="from_rpm", type=float, default=0.0, metavar="RPM", help="lowest speed, rpm (default 0)")
    s.add_argument("--points", type=int, default=61, help="speeds in the range (default 61)")
    add_options(s, "the diagram", recording="the diagram")
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.campbell import campbell
    from twin.io import plots_amb

    refuse_overwrites(args, args.machine)
    if not 0 <= args.from_rpm < args.to_rpm:
        raise UsageError(f"--from {args.from_rpm:g} --to {args.to_rpm:g}: need 0 <= --from < --to")
    if args.points < 3:
        raise UsageError(f"--points {args.points}: need at least 3")
    machine, names = machine_from_args(args)
    report = campbell(machine, names, args.to_rpm, n=args.points, rpm_from=args.from_rpm)
    emit(args, Output(report, record=lambda path: plots_amb.save_campbell(report, path)))
    if report.unstable:
        raise UnstableMachine(report.unstable[0])
    return 0
