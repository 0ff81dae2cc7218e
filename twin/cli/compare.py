"""twin compare: hold the model against a measurement."""
from __future__ import annotations

from twin.analysis import measurement
from twin.analysis.compare import compare
from twin.analysis.currents import with_file_currents
from twin.analysis.slow_roll import slow_roll
from twin.cli.options import (allow_gaps_opt, layout_from_args, machine_from_args, machine_opts, measurement_opts,
                              read_measurement)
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
    slow_roll_opt(s)
    s.set_defaults(func=run)


def slow_roll_opt(sp) -> None:
    """--slow-roll FILE: compensate the 1X vectors by a slow roll's (twin.analysis.slow_roll)."""
    sp.add_argument("--slow-roll", metavar="FILE",
                    help="a slow-roll record (keyphasor, below 20%% of the first critical speed; the same DAQ "
                         "options): its runout, carried through the bearings' loop, is subtracted from the 1X vectors")


def read_slow_roll(args, machine, names):
    """The SlowRoll of --slow-roll, read as the measurement is, or None."""
    if not args.slow_roll:
        return None
    rec = measurement.read(args.slow_roll, machine, allow_gaps=getattr(args, "allow_gaps", False),
                           layout=layout_from_args(args))
    return slow_roll(rec, machine, names)


def run(args) -> int:
    for out in (args.json, args.rrd):
        refuse_overwrite(out, args.measurement, args.machine, args.slow_roll)
    machine, names = machine_from_args(args)
    sr = read_slow_roll(args, machine, names)
    meas = with_file_currents(read_measurement(args, machine), args.measurement)   # the coil currents, if it has them
    comparison = compare(meas, machine, names, engine=args.engine, slow_roll=sr)
    print(comparison.format())
    if args.json:
        write_json(args.json, comparison)
    if args.rrd:
        from twin.io import recording
        recording.save_compare(meas, comparison, args.rrd)
        print(f"wrote {args.rrd}")
    return 0
