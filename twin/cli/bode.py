"""twin bode: keyphasor-referenced 1X against speed, and the critical speeds."""
from __future__ import annotations

import numpy as np

from twin.cli.options import allow_gaps_opt, daq_opts, plugin_opt, read_measurement, read_slow_roll, slow_roll_opt
from twin.cli.output import Output, add_options, emit, recording, refuse_overwrites
from twin.core.errors import UsageError
from twin.core.settings import configure

NAME = "bode"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="keyphasor-referenced 1X against speed, and the critical speeds",
                       description="1X amplitude and phase lag against speed from a ramp or a spin-down "
                                   "(twin spin), and each channel's critical speeds.")
    s.add_argument("measurement", metavar="MEAS", help="measurement file of a ramp (.csv, .csv.gz or .parquet)")
    daq_opts(s)
    s.add_argument("--machine", metavar="FILE",
                   help="machine file (TOML) for the bearing gap and slip table; default: the reference machine")
    plugin_opt(s)
    s.add_argument("--revs", type=int, default=4, help="revolutions per Bode point (default 4)")
    add_options(s, "the Bode data and critical speeds", recording="the Bode and polar plots")
    allow_gaps_opt(s)
    slow_roll_opt(s)
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.bode import bode
    from twin.analysis.evaluate import is_steady

    refuse_overwrites(args, args.measurement, args.slow_roll)
    if args.revs < 1:
        raise UsageError(f"--revs {args.revs}: must be at least 1")
    machine, names = configure(args.machine)
    meas = read_measurement(args, machine)
    if is_steady(meas):
        rpm = float(np.mean(meas["speed_rpm"]))
        raise UsageError(f"{args.measurement}: a steady record ({rpm:.0f} rpm throughout); bode needs a ramp "
                         f"through the speeds, such as a spin-down from twin spin")
    report = bode(meas, revs=args.revs, slow_roll=read_slow_roll(args, machine, names))
    emit(args, Output(report, record=lambda path: recording().save_bode(report, path)))
    return 0
