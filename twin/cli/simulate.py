"""twin simulate: a run written as a measurement file."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts, run_output_opts
from twin.cli.running import (check_run_opts, check_speeds, effect_values, exit_status, open_viewer, plugin_origins,
                              run_to_outputs)
from twin.core.errors import UsageError
from twin.io.output import refuse_overwrite
from twin.linear.stability import require_stable_over
from twin.sim.engine import DEFAULT_CONTROLLER_HZ, Options, SimulationError, controller_options, simulate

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
    s.add_argument("--dt", type=float, default=Options.dt, help=f"largest integration step, s (default {Options.dt:g}, the engine's)")
    run_output_opts(s, settle=3.0)
    s.set_defaults(func=run)


def run(args) -> int:
    refuse_overwrite(args.out, args.machine)
    refuse_overwrite(args.rrd, args.machine, args.out)
    machine, names = machine_from_args(args)
    for name, v in (("--duration", args.duration), ("--dt", args.dt)):
        if not v > 0:
            raise UsageError(f"{name} must be above zero, not {v:g}")
    check_run_opts(args)
    check_speeds(machine, names, rpm=args.rpm, rpm_end=args.rpm_end)
    if args.controller_hz is not None and (args.controller or ("digital" if machine.controller_hz else "continuous")) \
            != "digital":
        raise UsageError(f"--controller-hz {args.controller_hz:g} is the digital controller's rate, but the run's "
                         f"controller is continuous; add --controller digital")
    opts = controller_options(machine, Options(fs=args.fs, controller=args.controller,
                                               controller_hz=args.controller_hz, dt=args.dt))
    sidecar = describe_run(args, machine, names, opts)
    if args.out and not args.rrd:       # a recording is made of the whole record: that run keeps it
        return stream_to_file(args, machine, names, opts, sidecar)
    return run_to_outputs(args, machine, names, NAME, rpm=args.rpm, rpm_end=args.rpm_end,
                          duration=args.duration, options=opts, sidecar=sidecar)


def stream_to_file(args, machine, names, opts, sidecar) -> int:
    """The run streamed to its measurement file (and to a viewer with --connect): each block
    written as it comes with its currents and probe errors, so the run's memory does not grow
    with its length; the file is the one run_to_outputs writes from the kept record, and a
    run that had to stop writes what it computed and exits with status 3, as there."""
    from twin.io.stream import BLOCK_S, MeasurementStream

    require_stable_over(machine, names, args.rpm, args.rpm_end,
                        opts.controller_hz if opts.controller == "digital" else 0.0)
    streamer = open_viewer(args)
    out = MeasurementStream(args.out, machine, names, args.noise_um, args.offset_um, args.seed)

    def on_block(block, i0, i1):
        out(block, i0, i1)
        if streamer is not None:
            streamer(block, 0, len(block))

    stopped = None
    try:
        res = simulate(machine, names, rpm=args.rpm, duration=args.duration, rpm_end=args.rpm_end,
                       settle=args.settle, options=opts, on_block=on_block, keep=False, block_s=BLOCK_S)
    except SimulationError as e:
        stopped, res = e, e.result
    except BaseException:
        out.abort()
        raise
    finally:
        if streamer is not None:
            streamer.close()
    if out.samples:
        if stopped is not None:
            sidecar["stopped"] = str(stopped)
        out.close(sidecar)
        print(f"wrote {args.out}: {out.samples} samples, {out.duration:.3f} s at {opts.fs:g} Hz")
    else:
        out.abort()
    for event in res.events if res is not None else []:
        print(event.format())
    return exit_status(NAME, stopped, streamer)


def describe_run(args, machine, names, opts) -> dict:
    """The sidecar of a simulated measurement: how it was made."""
    effects = effect_values(machine, names)
    speed = f"{args.rpm:g} rpm" if args.rpm_end is None else f"a ramp {args.rpm:g} -> {args.rpm_end:g} rpm"
    digital = opts.controller == "digital"
    law = f"a digital controller at {opts.controller_hz:g} Hz" if digital else "the continuous controller"
    return {"description": f"twin simulate: {speed}, {args.duration:g} s at {args.fs:g} Hz, "
                           f"effects {', '.join(effects)}, {law}; sensor noise {args.noise_um:g} um RMS.",
            "speed_rpm": args.rpm, "speed_rpm_end": args.rpm_end, "sampling_hz": args.fs,
            "machine": machine.source, "effects": effects, "controller": opts.controller,
            "controller_hz": opts.controller_hz if digital else None, "noise_um_rms": args.noise_um,
            "offset_um_max": args.offset_um, "seed": args.seed, "settle_s": args.settle,
            "set": list(getattr(args, "set", None) or []),      # --set as given: machine values and effect parameters
            **({"plugins": plugin_origins(names)} if plugin_origins(names) else {})}
