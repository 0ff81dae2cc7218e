"""twin stability: closed-loop poles, and each axis' sensitivity peak, ISO 14839-3 zone and margins."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts
from twin.cli.output import Output, add_options, emit, refuse_overwrites
from twin.core.errors import UnstableMachine, UsageError
from twin.effects import ALWAYS_ON

NAME = "stability"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="closed-loop poles, sensitivity peaks (ISO 14839-3 zones), gain and phase margins",
                       description="The linear model's closed loop: its poles; per axis (b1x, b1y, b2x, b2y) the "
                                   "sensitivity function S = e/v (v added to that axis' sensor signal, e what the "
                                   "controller sees, the other loops closed), its peak and zone (ISO 14839-3: A < 3, "
                                   "B < 4, C < 5, D above), gain and phase margins. A digital controller "
                                   "(controller.sample_rate_hz) is analysed as it samples. Exit status 3 when the "
                                   "closed loop is unstable.")
    machine_opts(s)
    s.add_argument("--rpm", type=float, default=0.0, help="spin speed, rpm (default 0)")
    add_options(s, "the report", recording="|S| against frequency")
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.io import plots_amb
    from twin.linear.stability import analyse, loop_model

    refuse_overwrites(args, args.machine)
    if args.rpm < 0:
        raise UsageError(f"--rpm {args.rpm:g}: must be zero or above")
    machine, names = machine_from_args(args)
    model = loop_model(machine, names, args.rpm)
    report = analyse(model, args.rpm, [*ALWAYS_ON, *names])
    output = Output(report, record=lambda path: plots_amb.save_stability(report, path))
    if not report.stable:
        emit(args, output, only=("json",))     # "stable": false and the unstable mode
        raise UnstableMachine(f"at {args.rpm:g} rpm: {report.unstable_mode}")
    emit(args, output)
    return 0
