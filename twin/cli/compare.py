"""twin compare: hold the model against a measurement."""
from __future__ import annotations

from twin.cli.options import (allow_gaps_opt, machine_from_args, machine_opts, measurement_opts, read_measurement,
                              read_slow_roll, slow_roll_opt)
from twin.cli.output import Output, add_options, emit, recording, refuse_overwrites
from twin.core.progress import StageProgress

NAME = "compare"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="hold the model against a measurement")
    measurement_opts(s)
    machine_opts(s)
    s.add_argument("--engine", choices=("auto", "harmonic", "mujoco"), default="auto",
                   help="model: harmonic steady state (steady records) or MuJoCo run; auto picks")
    add_options(s, "the report", recording="the measured and model signals")
    allow_gaps_opt(s)
    slow_roll_opt(s)
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.compare import compare

    refuse_overwrites(args, args.measurement, args.machine, args.slow_roll)
    machine, names = machine_from_args(args)
    with StageProgress.for_command() as progress:
        progress(f"reading {args.measurement}")
        sr = read_slow_roll(args, machine, names)
        meas = read_measurement(args, machine)
        comparison = compare(meas, machine, names, engine=args.engine, slow_roll=sr, progress=progress)
    emit(args, Output(comparison, record=lambda path: recording().save_compare(meas, comparison, path)))
    return 0
