"""twin diagnose: find, name and fit the effect the model lacks."""
from __future__ import annotations

import sys
import time

from twin.analysis.diagnosis import applied_machine, diagnose
from twin.cli.options import allow_gaps_opt, machine_from_args, machine_opts, measurement_opts, read_measurement
from twin.core.files import atomic_write_bytes
from twin.io.output import refuse_overwrite, write_json

NAME = "diagnose"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="find, name and fit the effect the model lacks")
    measurement_opts(s)
    machine_opts(s)
    s.add_argument("--json", metavar="OUT", help="write the diagnosis as JSON")
    s.add_argument("--apply", metavar="FITTED.toml", help="write the machine file with every effect of the verdict, jointly fitted "
                        "(a fitted unbalance goes into [unbalance])")
    s.add_argument("--rrd", metavar="PATH", help="save a Rerun recording")
    allow_gaps_opt(s)
    s.set_defaults(func=run)


def run(args) -> int:
    for out in (args.json, args.apply, args.rrd):
        refuse_overwrite(out, args.measurement, args.machine)
    machine, names = machine_from_args(args)
    meas = read_measurement(args, machine)
    t0 = time.monotonic()
    progress = (lambda s: print(f"  {s}", file=sys.stderr)) if sys.stderr.isatty() else None
    diagnosis = diagnose(meas, machine, names, progress=progress)
    print(diagnosis.format())
    print(f"({time.monotonic() - t0:.1f} s)")
    if args.json:
        write_json(args.json, diagnosis)
    if args.apply:
        fitted = applied_machine(diagnosis, machine)
        if fitted is None:
            print(f"nothing significant to apply; {args.apply} not written")
        else:
            atomic_write_bytes(args.apply, fitted.to_toml().encode())
            print(f"wrote {args.apply} with {', '.join(diagnosis.verdict)} fitted (jointly)")
    if args.rrd:
        from twin.io import recording
        recording.save_diagnosis(meas, diagnosis, args.rrd)
        print(f"wrote {args.rrd}")
    return 0
