"""Options shared by the commands, and the steps every command begins with."""
from __future__ import annotations

from twin.analysis import measurement
from twin.core.settings import configure, effect_list


def plugin_opt(sp) -> None:
    """--plugin, repeatable: a user's effects (loaded by main before the command runs)."""
    sp.add_argument("--plugin", action="append", metavar="FILE.py|package.module",
                    help="load a user's effects from a Python file or an importable module (repeatable); "
                         "installed packages' entry points (group twin.effects) load without it")


def machine_opts(sp, effects: bool = True) -> None:
    """--machine, --effects, --set and --plugin."""
    sp.add_argument("--machine", metavar="FILE", help="machine file (TOML); default: the reference machine")
    plugin_opt(sp)
    if effects:
        sp.add_argument("--effects", metavar="A,B", default="", help="effects to switch on, comma-separated")
    sp.add_argument("--set", action="append", metavar="NAME.KEY=VALUE",
                    help="set an effect parameter (ump.scale=1.3) or a machine value (rotor.mass=6.2)")


def report_opts(sp, json_what: str, rrd_what: str | None = None) -> None:
    """--json OUT ("write {json_what} as JSON") and, with ``rrd_what``, --rrd PATH: a
    report's outputs."""
    sp.add_argument("--json", metavar="OUT", help=f"write {json_what} as JSON")
    if rrd_what is not None:
        sp.add_argument("--rrd", metavar="PATH", help=f"save a Rerun recording of {rrd_what}")


def run_output_opts(sp, settle: float) -> None:
    """Options of the commands that run the twin and write what it measured."""
    sp.add_argument("--settle", type=float, default=settle, help=f"settling time before recording, s (default {settle:g})")
    sp.add_argument("--noise-um", type=float, default=0.0, help="probe noise, um RMS")
    sp.add_argument("--offset-um", type=float, default=0.0, help="probe offsets, up to +- this many um")
    sp.add_argument("--seed", type=int, default=0, help="seed of the noise and offsets")
    sp.add_argument("--out", metavar="FILE", help="measurement file to write (.csv or .csv.gz)")
    sp.add_argument("--rrd", metavar="PATH", help="also save a Rerun recording")
    sp.add_argument("--connect", nargs="?", const="rerun+http://127.0.0.1:9876/proxy", metavar="URL",
                    help="stream to a running Rerun viewer while running (default: the local viewer)")


def measurement_opts(sp) -> None:
    """The measurement file (positional) and how a DAQ file differs from the format."""
    sp.add_argument("measurement", metavar="MEAS", help="measurement file (.csv or .csv.gz)")
    daq_opts(sp)


def daq_opts(sp) -> None:
    """--columns, --units, --fs, --keyphasor-level: a DAQ file read as it comes."""
    g = sp.add_argument_group("DAQ files as they come")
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


def allow_gaps_opt(sp) -> None:
    """--allow-gaps: mask short NaN dropouts."""
    sp.add_argument("--allow-gaps", action="store_true", help="mask short NaN dropouts instead of refusing")


def machine_from_args(args):
    """(machine, effect names) of --machine, --effects and --set."""
    return configure(getattr(args, "machine", None), effect_list(getattr(args, "effects", None)),
                     getattr(args, "set", None))


def read_measurement(args, machine):
    return measurement.read(args.measurement, machine, allow_gaps=getattr(args, "allow_gaps", False),
                            layout=layout_from_args(args))
