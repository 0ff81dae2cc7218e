"""Options shared by the commands, and the steps every command begins with."""
from __future__ import annotations

from twin.analysis import measurement
from twin.cli.output import add_options
from twin.core.settings import configure, effect_list


def plugin_opt(parser) -> None:
    """--plugin, repeatable: a user's effects (loaded by main before the command runs)."""
    parser.add_argument("--plugin", action="append", metavar="FILE.py|package.module",
                    help="load a user's effects from a Python file or an importable module (repeatable); "
                         "installed packages' entry points (group twin.effects) load without it")


def machine_opts(parser, effects: bool = True) -> None:
    """--machine, --effects, --set and --plugin."""
    parser.add_argument("--machine", metavar="FILE", help="machine file (TOML); default: the reference machine")
    plugin_opt(parser)
    if effects:
        parser.add_argument("--effects", metavar="A,B", default="", help="effects to switch on, comma-separated")
    parser.add_argument("--set", action="append", metavar="NAME.KEY=VALUE",
                    help="set an effect parameter (ump.scale=1.3) or a machine value (rotor.mass=6.2)")


def run_output_opts(parser, settle: float) -> None:
    """Options of the commands that run the twin and write what it measured."""
    parser.add_argument("--settle", type=float, default=settle,
                        help=f"settling time before recording, s (default {settle:g})")
    parser.add_argument("--noise-um", type=float, default=0.0, help="probe noise, um RMS")
    parser.add_argument("--offset-um", type=float, default=0.0, help="probe offsets, up to +- this many um")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise and offsets")
    parser.add_argument("--out", metavar="FILE", help="measurement file to write (.csv, .csv.gz or .parquet)")
    add_options(parser, None, recording="the run")
    parser.add_argument("--connect", nargs="?", const="rerun+http://127.0.0.1:9876/proxy", metavar="URL",
                        help="stream to a running Rerun viewer while running (default: the local viewer)")
    parser.add_argument("--dry-run", action="store_true",
                        help="run it and write nothing (without --out, --rrd or --connect a run is refused)")


def measurement_opts(parser) -> None:
    """The measurement file (positional) and how a DAQ file differs from the format."""
    parser.add_argument("measurement", metavar="MEAS", help="measurement file (.csv, .csv.gz or .parquet)")
    daq_opts(parser)


def daq_opts(parser) -> None:
    """--columns, --units, --fs, --keyphasor-level: a DAQ file read as it comes."""
    g = parser.add_argument_group("DAQ files as they come")
    g.add_argument("--columns", metavar="x1=CH1,y1=CH2,...",
                   help="the file's own column names for ours (t, x1, y1, x2, y2, speed_rpm, slip_hz, keyphasor)")
    g.add_argument("--units", choices=tuple(measurement.UNITS),
                   help="the displacements' unit (default m, or what a units row under the header says)")
    g.add_argument("--fs", dest="daq_fs", type=float, metavar="HZ",
                   help="sampling rate of a file without a time column, Hz")
    g.add_argument("--keyphasor-level", type=float, metavar="V",
                   help="threshold of an analogue keyphasor, V (default: mid-level of the signal)")


def layout_from_args(args) -> measurement.Layout:
    """The Layout of --columns, --units, --fs and --keyphasor-level."""
    return measurement.Layout(columns=measurement.Layout.parse_columns(getattr(args, "columns", None)),
                              units=getattr(args, "units", None), fs=getattr(args, "daq_fs", None),
                              keyphasor_level=getattr(args, "keyphasor_level", None))


def allow_gaps_opt(parser) -> None:
    """--allow-gaps: mask short NaN dropouts."""
    parser.add_argument("--allow-gaps", action="store_true", help="mask short NaN dropouts instead of refusing")


def slow_roll_opt(parser) -> None:
    """--slow-roll FILE: compensate the 1X vectors by a slow roll's (twin.analysis.slow_roll)."""
    parser.add_argument("--slow-roll", metavar="FILE",
                        help="a slow-roll record (keyphasor, below 20%% of the first critical speed; the same DAQ "
                             "options): its runout, carried through the bearings' loop, is subtracted from the 1X "
                             "vectors")


def machine_from_args(args):
    """(machine, effect names) of --machine, --effects and --set."""
    return configure(getattr(args, "machine", None), effect_list(getattr(args, "effects", None)),
                     getattr(args, "set", None))


def read_measurement(args, machine, path=None):
    """The record of ``path`` (default: the command's measurement), read as its options say."""
    return measurement.read(path or args.measurement, machine, allow_gaps=getattr(args, "allow_gaps", False),
                            layout=layout_from_args(args))


def read_slow_roll(args, machine, names):
    """The SlowRoll of --slow-roll, read as the measurement is, or None."""
    from twin.analysis.slow_roll import slow_roll

    if not args.slow_roll:
        return None
    return slow_roll(read_measurement(args, machine, args.slow_roll), machine, names)
