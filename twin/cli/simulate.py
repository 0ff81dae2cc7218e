"""twin simulate: a run written as a measurement file."""
from __future__ import annotations

import math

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
    s.add_argument("--rpm", type=float, required=True,
                   help="shaft speed, rpm (start speed of a ramp; 0 with --inject: levitated at rest)")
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
    injection_opts(s)
    run_output_opts(s, settle=3.0)
    s.set_defaults(func=run)


def injection_opts(parser) -> None:
    """--inject, --inject-band, --inject-points: test signals into the AMB loop (ISO 14839-3)."""
    from twin.sim.injection import DEFAULT_BAND_HZ, DEFAULT_POINTS, KINDS

    g = parser.add_argument_group("test signals (commissioning: measured sensitivity and plant)")
    g.add_argument("--inject", action="append", metavar="AXIS:KIND:AMP[:AT]",
                   help=f"inject a test signal into one axis (b1x b1y b2x b2y); KIND {'|'.join(KINDS)}; AT v (the "
                        "default: added to the sensor signal before the controller, AMP V rms: the sensitivity) "
                        "or a (added to the control current, A rms); repeat for several axes")
    g.add_argument("--inject-band", metavar="LO:HI", default=f"{DEFAULT_BAND_HZ[0]:g}:{DEFAULT_BAND_HZ[1]:g}",
                   help="the test signals' band, Hz (default %(default)s)")
    g.add_argument("--inject-points", type=int, default=DEFAULT_POINTS, metavar="N",
                   help="lines of a multisine or steps of a stepped sine over the band (default %(default)s)")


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
    injection = injection_plan(args)
    if injection is not None and args.rpm_end is not None:
        raise UsageError("--inject reads the loop at one operating point: a test signal through a ramp "
                         "(--rpm-end) mixes the speeds it passes; give one --rpm")
    if injection is None and args.rpm == 0:
        raise UsageError("--rpm must be above zero, not 0 (0 rpm, levitated at rest, is for an injection "
                         "record: add --inject AXIS:KIND:AMP)")
    at_rest = injection is not None and args.rpm == 0
    check_speeds(machine, names, **({} if at_rest else {"rpm": args.rpm}), rpm_end=args.rpm_end)
    check_controller_hz(args, machine)
    check_something_written(args)
    plan = RunPlan(rpm=args.rpm, rpm_end=args.rpm_end, duration=args.duration, settle=args.settle,
                   options=controller_options(machine, Options(fs=args.fs, controller=args.controller,
                                                               controller_hz=args.controller_hz, dt=args.dt,
                                                               injection=injection)),
                   noise_um=args.noise_um, offset_um=args.offset_um, seed=args.seed)
    return run_command(args, machine, names, NAME, plan, describe_run(args, machine, names, plan))


def injection_plan(args):
    """The run's test signals (a twin.sim.injection.InjectionPlan) from --inject, or None;
    --inject-band and --inject-points only with --inject."""
    from twin.sim import injection

    if not args.inject:
        if args.inject_points != injection.DEFAULT_POINTS:
            raise UsageError("--inject-points shapes a test signal: add --inject AXIS:KIND:AMP[:AT]")
        return None
    try:
        lo, hi = (float(v) for v in args.inject_band.split(":"))
    except ValueError:
        raise UsageError(f"--inject-band {args.inject_band}: expected LO:HI, Hz, such as 5:2000") from None
    requests = [injection.InjectionRequest.parse(text) for text in args.inject]
    made = injection.plan(requests, fs=args.fs, duration=args.duration, band_hz=(lo, hi),
                          points=args.inject_points, seed=args.seed)
    for signal in made.injections:
        cycles = injection.step_cycles(signal.lines_hz, args.duration) if signal.kind == "stepped" else math.inf
        if cycles < injection.STEP_CYCLES_AT_LEAST:
            need = injection.STEP_CYCLES_AT_LEAST * args.duration / cycles
            raise UsageError(f"--inject {signal.axis}:stepped: {len(signal.lines_hz)} steps from "
                             f"{min(signal.lines_hz):g} Hz hold {cycles:.3g} cycles each in --duration "
                             f"{args.duration:g} s, fewer than {injection.STEP_CYCLES_AT_LEAST} to read: record at "
                             f"least {need:.3g} s, or take fewer steps (--inject-points) or a higher band")
        if signal.period_s and args.duration < injection.PERIODS_AT_LEAST * signal.period_s * (1 - 1e-9):
            raise UsageError(f"--inject {signal.axis}:{signal.kind}: its period is {signal.period_s:g} s (set by "
                             f"the band's bottom, {lo:g} Hz); --duration {args.duration:g} s holds fewer than "
                             f"{injection.PERIODS_AT_LEAST} to average: record at least "
                             f"{injection.PERIODS_AT_LEAST * signal.period_s:g} s, or raise the band's bottom")
    return made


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
    injection = plan.options.injection
    signals = "" if injection is None else "; test signals " + ", ".join(
        f"{i.kind} {i.amplitude:g} {'V' if i.at == 'v' else 'A'} rms into {i.axis} at {i.at}" for i in injection.injections)
    extra = {**controller_keys(machine, plan), **({} if injection is None else {"injection": injection.to_dict()})}
    return sidecar(f"twin simulate: {speed}, {args.duration:g} s at {args.fs:g} Hz, effects {effects}, "
                   f"{law_text(machine, plan)}; sensor noise {args.noise_um:g} um RMS{signals}.",
                   machine, names, plan, sets=args.set or [], extra=extra)
