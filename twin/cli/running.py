"""Running the twin from a command (simulate, spin): the checks of its options, the run
through the one pipeline (twin.io.runs), its outputs and exit status."""
from __future__ import annotations

import sys
from dataclasses import replace

from twin.cli.output import Output, emit, recording
from twin.core.errors import UsageError
from twin.core.progress import StageProgress


def run_command(args, machine, names, command: str, plan: RunPlan, sidecar: dict, before_writing=None,
                after=None) -> int:
    """Run as ``plan`` says and write what the options ask (--out, --rrd, --connect, or
    nothing with --dry-run), say what was written, and return the exit status: 3 when the
    run had to stop (what it computed is written), 2 when its viewer failed, else 0. A
    machine whose closed loop is unstable is not run (UnstableMachine, status 3).
    ``before_writing(record)``: a look at the whole record before it is written (it may add
    to the sidecar); ``after(outcome)``: a line to say on stderr once all is written, or None."""
    from twin.io.runs import run_to_file

    viewer = open_viewer(args)
    try:
        with StageProgress.for_command() as progress:
            outcome = run_to_file(machine, names, replace(plan, options=replace(plan.options, progress=progress)),
                                  out=args.out, sidecar=sidecar, keep=bool(args.rrd), viewer=viewer,
                                  before_writing=before_writing)
    finally:
        if viewer is not None:
            viewer.close()
    record = outcome.record
    emit(args, Output(outcome, record=None if record is None else
                      lambda path: recording().save_simulation(record, path, machine)))
    said = after(outcome) if after is not None and outcome.samples else None
    if said:
        print(f"twin {command}: {said}", file=sys.stderr)
    return exit_status(command, outcome.stopped, viewer)


def open_viewer(args):
    """The viewer a run streams to (--connect), or None: checked before the run, so that no
    viewer is one line, not a lost run."""
    if not getattr(args, "connect", None):
        return None
    recording().check_viewer(args.connect)
    return recording().Streamer(args.connect)


def exit_status(command: str, stopped: str | None, viewer) -> int:
    """A run's exit, its outputs written: 3 when it had to stop (``stopped``: why), 2 when its
    viewer failed, else 0; each said on stderr."""
    if stopped is not None:
        print(f"twin {command}: stopped: {stopped}", file=sys.stderr)
        return 3
    if viewer is not None and viewer.error:
        print(f"twin {command}: {viewer.error}; the outputs were written", file=sys.stderr)
        return 2
    return 0


def check_run_opts(args) -> None:
    """The options every run has: none below zero (settling, noise, offsets), a rate above."""
    for name, v in (("--settle", args.settle), ("--noise-um", args.noise_um), ("--offset-um", args.offset_um)):
        if not v >= 0:
            raise UsageError(f"{name} must be zero or more, not {v:g}")
    if not args.fs > 0:
        raise UsageError(f"--fs must be above zero, not {args.fs:g}")


def check_something_written(args) -> None:
    """A run writes what it computed somewhere (--out, --rrd, --connect) or is told not to
    (--dry-run), never neither; and --dry-run writes nothing."""
    outputs = [name for name, value in (("--out", args.out), ("--rrd", args.rrd)) if value]
    if args.dry_run and outputs:
        raise UsageError(f"--dry-run writes nothing, but {' and '.join(outputs)} asks for a file; "
                         "give one or the other")
    if not (outputs or args.connect or args.dry_run):
        raise UsageError("nothing would be written: give --out FILE.csv.gz for the measurement file (or --rrd PATH, "
                         "--connect), or --dry-run to run it and keep nothing")


def speed_limit_rpm(machine, names) -> float:
    """The highest speed a run may ask of the machine, rpm: 10% past the larger of its slip
    table's last speed and its highest rotor mode at standstill (beyond both the machine
    file describes nothing: no measured slip, no modes it was made for)."""
    from twin.effects import build_effects
    from twin.linear.model import LinearModel

    top = max(machine["slip"]["speed_rpm"])
    modes = LinearModel(machine, build_effects(machine, names), 0.0).rotor_modes()
    highest = max((m.freq_hz * 60 for m in modes), default=0.0)
    return 1.1 * max(top, highest)


def check_speeds(machine, names, **speeds) -> None:
    """Each speed (option name -> rpm) above zero and within speed_limit_rpm."""
    for opt, rpm in speeds.items():
        if rpm is not None and not rpm > 0:
            raise UsageError(f"--{opt.replace('_', '-')} must be above zero, not {rpm:g}")
    top = max(machine["slip"]["speed_rpm"])
    asked = {k: v for k, v in speeds.items() if v is not None and v > top}
    if asked:
        limit = speed_limit_rpm(machine, names)
        for opt, rpm in asked.items():
            if rpm > limit:
                raise UsageError(f"--{opt.replace('_', '-')} {rpm:g}: beyond what the machine describes (its slip "
                                 f"table ends at {top:g} rpm, and no rotor mode lies that high); allowed up to "
                                 f"{limit:.0f} rpm")
