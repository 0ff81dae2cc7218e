"""twin compare: hold the model against a measurement."""
from __future__ import annotations

from twin.analysis.compare import compare
from twin.analysis.currents import with_file_currents
from twin.cli.options import allow_gaps_opt, machine_from_args, machine_opts, measurement_opts, read_measurement
from twin.io.output import refuse_overwrite, write_json

NAME = "compare"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="hold the model against a measurement")
    measurement_opts(s)
    machine_opts(s)
    s.add_argument("--engine", choices=("auto", "harmonic", "mujoco"), default="auto",
                   help="model: harmonic steady state (steady records) or MuJoCo run; auto picks")
    s.add_argument("--json", metavar="OUT", help="write the report as JSON")
    s.add_argument("--rrd", metavar="PATH", help="save a Rerun recording")
    allow_gaps_opt(s)
    s.set_defaults(func=run)


def run(args) -> int:
    for out in (args.json, args.rrd):
        refuse_overwrite(out, args.measurement, args.machine)
    machine, names = machine_from_args(args)
    meas = with_file_currents(read_measurement(args, machine), args.measurement)   # the coil currents, if it has them
    comparison = compare(meas, machine, names, engine=args.engine)
    print(comparison.format())
    if args.json:
        write_json(args.json, comparison)
    if args.rrd:
        from twin.io import recording
        recording.save_compare(meas, comparison, args.rrd)
        print(f"wrote {args.rrd}")
    return 0
