"""twin bode: keyphasor-referenced 1X against speed, and the critical speeds."""
from __future__ import annotations

from twin.analysis.bode import bode
from twin.cli.options import read_measurement
from twin.core.machine import Machine
from twin.io.output import refuse_overwrite, write_json

NAME = "bode"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="keyphasor-referenced 1X against speed, and the critical speeds")
    s.add_argument("measurement", metavar="MEAS")
    s.add_argument("--machine", metavar="FILE")
    s.add_argument("--revs", type=int, default=4, help="revolutions per Bode point (default 4)")
    s.add_argument("--json", metavar="OUT")
    s.add_argument("--rrd", metavar="PATH")
    s.add_argument("--allow-gaps", action="store_true")
    s.set_defaults(func=run)


def run(args) -> int:
    for out in (args.json, args.rrd):
        refuse_overwrite(out, args.measurement)
    meas = read_measurement(args, Machine.load(args.machine))
    report = bode(meas, revs=args.revs)
    print(report.format())
    if args.json:
        write_json(args.json, report)
    if args.rrd:
        from twin.io import recording
        recording.save_bode(report, args.rrd)
        print(f"wrote {args.rrd}")
    return 0
