"""twin identify: injection records (commissioning) held against the model: the measured
sensitivity and plant per axis, graded by ISO 14839-3, and the model updated from them."""
from __future__ import annotations

import time

from twin.cli.options import daq_opts, machine_from_args, machine_opts, read_measurement
from twin.cli.output import Output, add_options, emit, refuse_overwrites
from twin.core.errors import UsageError
from twin.core.files import atomic_write_bytes
from twin.core.progress import StageProgress

NAME = "identify"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="measured sensitivity and plant of injection records against the model; update it",
                       description="Reads injection records (twin simulate --inject, or a commissioning tool's: "
                                   "columns inj_<axis>_v or inj_<axis>_a beside the probes and, where measured, "
                                   "the coil currents), estimates per injected axis the measured responses with "
                                   "their 95% bands (periodic averaging, stepped sine, or Welch's H1), holds the "
                                   "model's against them and grades the measured sensitivity (ISO 14839-3). With "
                                   "--fit, the missing loop effects (amplifier_lag, delay, sensor_lag) and the "
                                   "machine values (k_s, k_i, sensor gain, ...) are tested one at a time at a "
                                   "stated false-claim rate and kept where they count; what is not found is given "
                                   "as the smallest change the test would find.")
    s.add_argument("measurement", metavar="MEAS", help="injection record (.csv, .csv.gz or .parquet)")
    s.add_argument("more", nargs="*", metavar="MEAS", help="more injection records of the same machine (other axes)")
    daq_opts(s)
    s.add_argument("--period", type=float, metavar="S",
                   help="the period of a periodic test signal, s, when no sidecar describes it (default: Welch's "
                        "estimate for such a record)")
    machine_opts(s)
    s.add_argument("--fit", action="store_true", help="update the model: test the loop's effects and machine values")
    s.add_argument("--apply", metavar="UPDATED.toml", help="write the machine file with the update's changes (implies --fit)")
    add_options(s, "the identification", recording="measured and model responses against frequency (Bode)")
    s.set_defaults(func=run)


def run(args) -> int:
    from twin.analysis.identify import identify, updated_machine
    from twin.analysis.measurement import read_sidecar
    from twin.io import plots_identify

    paths = [args.measurement, *args.more]
    refuse_overwrites(args, args.machine, more=[args.apply], records=paths)
    if args.period is not None and not args.period > 0:
        raise UsageError(f"--period must be above zero, not {args.period:g}")
    machine, names = machine_from_args(args)
    records = []
    for path in paths:
        record = read_measurement(args, machine, path)
        facts = read_sidecar(path, record) or {}
        record.meta["injection"] = facts.get("injection")
        records.append(record)
    t0 = time.monotonic()
    with StageProgress() as progress:
        result = identify(records, machine, names, fit=args.fit or bool(args.apply), progress=progress,
                          period_s=args.period)
    emit(args, Output(result, text=f"{result.format()}\n({time.monotonic() - t0:.1f} s)",
                      record=lambda path: plots_identify.save_identification(result, path)))
    if args.apply:
        if not result.update.changes:
            print(f"no change counts; {args.apply} not written")
        else:
            atomic_write_bytes(args.apply, updated_machine(result.update, machine, names).to_toml().encode())
            print(f"wrote {args.apply} with {', '.join(c.name for c in result.update.changes)} updated")
    return 0
