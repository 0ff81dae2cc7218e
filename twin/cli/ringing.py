"""twin ringing: the modes a running record's broadband forces ring, read from its probes
and held against the model's at its speed, with the machine values that would move them."""
from __future__ import annotations

from twin.cli.options import machine_from_args, machine_opts, measurement_opts, read_measurement
from twin.cli.output import Output, add_options, emit, refuse_overwrites
from twin.core.errors import UsageError
from twin.core.settings import RINGING_BAND_HZ

NAME = "ringing"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="modes rung by a running record's broadband forces, against the model's",
                       description="Reads a steady running record whose random forces (a process, the drive) ring "
                                   "the rotor's modes: the rotation's lines removed, the probes' cross-spectra "
                                   "(Welch), each resonance above the probe noise fitted as a second-order response "
                                   "(frequency, damping ratio, with standard errors), its shape from the planes' "
                                   "phase (cylindrical, conical) and its whirl; held against the linear model's "
                                   "modes at the record's speed, with how much each machine value (k_s, k_i, the "
                                   "gains, mass, inertia) moves them per 1% and the single change of each that "
                                   "puts the model on the measured frequencies.")
    measurement_opts(s)
    machine_opts(s)
    s.add_argument("--band", nargs=2, type=float, default=RINGING_BAND_HZ, metavar=("LOW_HZ", "HIGH_HZ"),
                   help="the band searched for modes, Hz (default 5 300)")
    add_options(s, "the modes")
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.running_modes import running_modes

    refuse_overwrites(args, args.machine, records=[args.measurement])
    low, high = args.band
    if not 0 < low < high:
        raise UsageError(f"--band needs 0 < LOW_HZ < HIGH_HZ, not {low:g} {high:g}")
    machine, names = machine_from_args(args)
    record = read_measurement(args, machine)
    if high >= record.fs / 2:
        raise UsageError(f"--band's top {high:g} Hz must lie below the record's Nyquist frequency {record.fs / 2:g} Hz")
    emit(args, Output(running_modes(record, machine, names, (low, high))))
    return 0
