"""twin diagnose: find, name and fit the effect the model lacks, in one record or in
several records of one machine fitted together."""
from __future__ import annotations

import time

from twin.cli.options import allow_gaps_opt, machine_from_args, machine_opts, measurement_opts, read_measurement
from twin.cli.output import Output, add_options, emit, recording, refuse_overwrites
from twin.core.errors import UsageError
from twin.core.files import atomic_write_bytes
from twin.core.progress import StageProgress

NAME = "diagnose"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="find, name and fit the effect the model lacks")
    measurement_opts(s)
    s.add_argument("more", nargs="*", metavar="MEAS",
                   help="more records of the same machine (other speeds, a slow roll, ramps), fitted together "
                        "with the first: one set of effect parameters, each record its own alignment and offsets")
    machine_opts(s)
    add_options(s, "the diagnosis", recording="the record, each model variant and the error")
    s.add_argument("--apply", metavar="FITTED.toml", help="write the machine file with every effect of the verdict, jointly fitted "
                        "(a fitted unbalance goes into [unbalance])")
    s.add_argument("--ramp-by-runs", action="store_true",
                   help="fit a ramp by MuJoCo runs at every trial, not on quasi-steady harmonic windows (the "
                        "default for a ramp slow against the modes' damping; exact to the sweep's lag, counted "
                        "in the model's floor, and checked by runs at the end)")
    allow_gaps_opt(s)
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.diagnosis import diagnose, diagnose_records

    paths = [args.measurement, *args.more]
    refuse_overwrites(args, *paths, args.machine, more=[args.apply])
    if args.rrd and args.more:
        raise UsageError("--rrd records one record's diagnosis; give one measurement file with it")
    machine, names = machine_from_args(args)
    records = [read_measurement(args, machine, p) for p in paths]
    t0 = time.monotonic()
    with StageProgress() as progress:     # a bar on a terminal, one line per stage otherwise
        diagnosis = (diagnose_records(records, machine, names, progress=progress, ramp_windows=not args.ramp_by_runs)
                     if args.more else
                     diagnose(records[0], machine, names, progress=progress, ramp_windows=not args.ramp_by_runs))
    text = f"{report_text(diagnosis)}\n({time.monotonic() - t0:.1f} s)"
    emit(args, Output(diagnosis, text=text,
                      record=lambda path: recording().save_diagnosis(records[0], diagnosis, path)))
    return write_applied(args.apply, diagnosis, machine) if args.apply else 0


def write_applied(path, diagnosis, machine) -> int:
    """--apply: the machine file with the verdict's effects fitted, written to ``path``;
    the exit status. Not written (status 2) when the coil currents put the machine file's
    axes in doubt: its fit holds a balance state turned by the axes' error."""
    from twin.analysis.diagnosis import applied_machine

    if diagnosis.axes_doubt:
        print(f"--apply: {path} not written: the coil currents put the machine file's axes in doubt (the first "
              "note); set geometry.actuator_angle_deg and diagnose again")
        return 2
    fitted = applied_machine(diagnosis, machine)
    if fitted is None:
        print(f"nothing significant to apply; {path} not written")
    else:
        atomic_write_bytes(path, fitted.to_toml().encode())
        print(f"wrote {path} with {', '.join(diagnosis.verdict)} fitted (jointly)")
    return 0


def report_text(diagnosis) -> str:
    """The diagnosis as text, with every note of its JSON (a note the text lacks is added)."""
    text = diagnosis.format()
    missing = [n for n in diagnosis.to_dict().get("notes", []) if n not in text]
    return "\n".join([text, *(f"note          {n}" for n in missing)])
