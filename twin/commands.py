"""Sub-commands that read measurements: compare, diagnose, and the demo."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np


def _refuse_overwrite(out, *inputs):
    from twin.cli import UsageError

    if out is None:
        return
    o = Path(out).resolve()
    for i in inputs:
        if i is not None and Path(i).resolve() == o:
            raise UsageError(f"{out} is an input of this run; refusing to overwrite it")


def write_json(path, obj) -> None:
    from twin.measurement import atomic_write_bytes

    atomic_write_bytes(path, (json.dumps(_plain(obj), indent=1) + "\n").encode())


def _plain(o):
    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items() if not str(k).startswith("_")}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return o


def _read(args, machine):
    from twin import measurement

    return measurement.read(args.measurement, machine, allow_gaps=getattr(args, "allow_gaps", False))


def cmd_compare(args) -> int:
    from twin.cli import _effect_list, machine_from_args
    from twin.compare import compare, format_report

    _refuse_overwrite(args.json, args.measurement, args.machine)
    _refuse_overwrite(args.rrd, args.measurement, args.machine)
    machine, names = machine_from_args(args, _effect_list(args.effects))
    meas = _read(args, machine)
    rep, model = compare(meas, machine, names, engine=args.engine)
    print(format_report(rep))
    if args.json:
        write_json(args.json, rep)
    if args.rrd:
        from twin import recording
        recording.save_compare(meas, {"model": model}, rep, args.rrd)
        print(f"wrote {args.rrd}")
    return 0


def cmd_diagnose(args) -> int:
    from twin.cli import _effect_list, machine_from_args
    from twin.diagnose import applied_machine, diagnose, format_report
    from twin.measurement import atomic_write_bytes

    for out in (args.json, args.apply, args.rrd):
        _refuse_overwrite(out, args.measurement, args.machine)
    machine, names = machine_from_args(args, _effect_list(args.effects))
    meas = _read(args, machine)
    t0 = time.monotonic()
    tty = sys.stderr.isatty()
    rep = diagnose(meas, machine, names, progress=(lambda s: print(f"  {s}", file=sys.stderr)) if tty else None)
    print(format_report(rep))
    print(f"({time.monotonic() - t0:.1f} s)")
    if args.json:
        write_json(args.json, rep)
    if args.apply:
        fitted = applied_machine(rep, machine)
        if fitted is None:
            print(f"nothing significant to apply; {args.apply} not written")
        else:
            atomic_write_bytes(args.apply, fitted.to_toml().encode())
            print(f"wrote {args.apply} with {rep['verdict'][0]} fitted")
    if args.rrd:
        from twin import recording
        recording.save_diagnosis(meas, rep, args.rrd)
        print(f"wrote {args.rrd}")
    return 0


def cmd_demo(args) -> int:
    """Simulate the reference machine with a hidden pull, diagnose it, and show the error fall."""
    from twin import measurement
    from twin.cli import add_sensor_errors
    from twin.compare import compare, format_report as fmt_compare
    from twin.diagnose import applied_machine, diagnose, format_report
    from twin.engine import Options, simulate
    from twin.machine import Machine

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ref = Machine.reference()
    hidden = ref.with_effects({"ump": {"scale": 1.3, "field_angle": 1.0}})
    print(f"1/4 simulating the reference spindle at {args.rpm:g} rpm for {args.duration:g} s, "
          "with the motor's pull hidden in it (scale 1.3)")
    t0 = time.monotonic()
    res = simulate(hidden, ["ump"], rpm=args.rpm, duration=args.duration, settle=2.0, options=Options())
    res = add_sensor_errors(res, 0.3, 5.0, 1)
    meas_path = out / "demo_measurement.csv.gz"
    measurement.write(res, meas_path, sidecar={"description": "twin demo: hidden ump", "effects": {
        "amb": {}, "unbalance": {}, "ump": {"scale": 1.3, "field_angle": 1.0}}, "speed_rpm": args.rpm,
        "noise_um_rms": 0.3})
    print(f"    wrote {meas_path} ({time.monotonic() - t0:.1f} s)")
    meas = measurement.read(meas_path, ref)
    print("2/4 comparing with the plain model (amb + unbalance)")
    rep0, model0 = compare(meas, ref, [])
    print("    " + fmt_compare(rep0).replace("\n", "\n    "))
    print("3/4 diagnosing")
    t0 = time.monotonic()
    rep = diagnose(meas, ref, [])
    print("    " + format_report(rep).replace("\n", "\n    "))
    print(f"    ({time.monotonic() - t0:.1f} s)")
    fitted = applied_machine(rep, ref)
    if fitted is not None:
        (out / "demo_fitted.toml").write_text(fitted.to_toml())
        rep1, _ = compare(meas, fitted, list(fitted.effects))
        print(f"4/4 with {rep['verdict'][0]} added: NRMSE {rep0['nrmse']:.4f} -> {rep1['nrmse']:.4f} "
              f"(noise floor {rep1['noise_floor_nrmse']:.4f}); fitted machine in {out / 'demo_fitted.toml'}")
    else:
        print("4/4 nothing significant found")
    from twin import recording   # imports Rerun only when it records
    if recording.available():
        path = out / "demo.rrd"
        recording.save_diagnosis(meas, rep, path)
        print(f"    recording: {path} (open it with: twin view {path})")
    return 0


def cmd_view(args) -> int:
    """Open a saved recording in the Rerun viewer.

    Privacy: the Rerun viewer sends anonymous usage analytics and checks for updates by
    default. Turn analytics off once with `rerun analytics disable` (`rerun analytics
    config` shows the setting). Turn the update check off in the viewer's settings
    (menu > Settings: "Check for updates on startup"); Rerun 0.41 keeps it as a saved
    preference and has no command-line or environment switch for it. Recordings that
    twin writes never touch the network."""
    from twin.cli import UsageError
    from twin import recording

    if not Path(args.path).exists():
        raise UsageError(f"{args.path}: no such recording")
    try:
        return recording.view(args.path)
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None


def cmd_spin(args) -> int:
    """A spin-up or spin-down through a speed-controlled drive (torque, speed from the dynamics)."""
    from twin.cli import UsageError, _effect_list, machine_from_args, run_to_outputs
    from twin.engine import Options

    for out in (args.out, args.rrd):
        _refuse_overwrite(out, args.machine)
    if args.rate <= 0 or args.from_rpm <= 0 or args.to_rpm <= 0 or args.from_rpm == args.to_rpm:
        raise UsageError("--from and --to must be different speeds above zero, and --rate above zero")
    machine, names = machine_from_args(args, _effect_list(args.effects))
    duration = abs(args.to_rpm - args.from_rpm) / args.rate
    opts = Options(fs=args.fs, drive="speed")
    kind = "spin-down" if args.to_rpm < args.from_rpm else "spin-up"
    sidecar = {"description": f"twin spin: {kind} {args.from_rpm:g} -> {args.to_rpm:g} rpm at {args.rate:g} rpm/s, "
                              "speed-controlled drive",
               "effects": {n: machine.effects.get(n, {}) for n in names}, "speed_rpm": args.from_rpm,
               "speed_rpm_end": args.to_rpm, "rate_rpm_s": args.rate, "sampling_hz": args.fs,
               "noise_um_rms": args.noise_um, "seed": args.seed}
    return run_to_outputs(args, machine, names, "spin", rpm=args.from_rpm, rpm_end=args.to_rpm,
                          duration=duration, options=opts, sidecar=sidecar)


def cmd_bode(args) -> int:
    from twin.bode import bode, format_report

    for out in (args.json, args.rrd):
        _refuse_overwrite(out, args.measurement)
    from twin.machine import Machine
    meas = _read(args, Machine.load(args.machine))
    rep = bode(meas, revs=args.revs)
    print(format_report(rep))
    if args.json:
        write_json(args.json, rep)
    if args.rrd:
        from twin import recording
        recording.save_bode(rep, args.rrd)
        print(f"wrote {args.rrd}")
    return 0


def cmd_batch_diagnose(args) -> int:
    from twin import batch
    from twin.cli import UsageError, _effect_list, machine_from_args

    try:
        files = batch.measurement_files(args.files)
        if args.out in files or any(Path(f).resolve() == Path(args.out).resolve() for f in files):
            raise UsageError(f"{args.out} is an input of this batch; refusing to overwrite it")
        machine, names = machine_from_args(args, _effect_list(args.effects))
        if args.rrd_dir:
            Path(args.rrd_dir).mkdir(parents=True, exist_ok=True)
        table = batch.Table(args.out, batch.DIAGNOSE_COLUMNS, args.resume)
        skipped = sum(f in table.done for f in files)
        print(f"{len(files)} files" + (f", {skipped} already done" if skipped else "")
              + f"; {_where(args)}", file=sys.stderr)
        rows, failed = _run_batch(args, batch.diagnose_task, [(f, machine, names, args.rrd_dir) for f in files],
                                  table)
    except batch.BatchError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {args.out}: {len(rows)} rows, {failed} failed")
    return 0


def cmd_batch_simulate(args) -> int:
    from twin import batch
    from twin.cli import UsageError

    try:
        runs, effects, _ = batch.read_sweep(args.sweep)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        table = batch.Table(out / batch.SWEEP_INDEX, batch.SIMULATE_COLUMNS, args.resume)
        tasks = [(str(out / f"run_{k:04d}.csv.gz"), args.machine, effects, r["set"], r) for k, r in enumerate(runs)]
        print(f"{len(tasks)} runs; {_where(args)}", file=sys.stderr)
        rows, failed = _run_batch(args, batch.simulate_task, tasks, table)
    except batch.BatchError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {len(rows) - failed} measurement files and {table.path}; {failed} failed")
    return 0


def _run_batch(args, task, tasks, table) -> tuple[list[dict], int]:
    """Run the tasks where --jobs / --scheduler say, reporting each row; (rows, failed)."""
    from twin import batch

    rows = batch.batch(task, tasks, table, jobs=args.jobs, scheduler=args.scheduler, on_row=_say_row)
    return rows, sum(bool(r["error"]) for r in rows)


def _where(args) -> str:
    import os
    return f"on {args.scheduler}" if args.scheduler else f"{args.jobs or os.cpu_count()} local process(es)"


def _say_row(row):
    print(f"  {row['file']}: {row['error'] or row.get('verdict', '') or 'done'}", file=sys.stderr)


def _batch_parsers(sub, machine_opts):
    b = sub.add_parser("batch", help="many files or a sweep, on local cores or a Dask cluster")
    bs = b.add_subparsers(dest="batch_command", required=True)

    def exec_opts(sp):
        sp.add_argument("--jobs", type=int, help="local worker processes (default: all cores)")
        sp.add_argument("--scheduler", metavar="ADDRESS",
                        help="a dask.distributed scheduler, tcp://HOST:PORT (pip install 'twin[dask]')")
        sp.add_argument("--resume", action="store_true", help="skip the rows already in the output")

    s = bs.add_parser("diagnose", help="diagnose every measurement file; one CSV row per file")
    s.add_argument("files", metavar="DIR_OR_GLOB", help="a folder of *.csv / *.csv.gz, or a glob pattern")
    s.add_argument("--out", required=True, metavar="CSV",
                   help="results: file, verdict, nrmse_before, nrmse_after, params, error")
    s.add_argument("--rrd-dir", metavar="DIR", help="also keep each file's Rerun recording here")
    machine_opts(s)
    exec_opts(s)
    s.set_defaults(func=cmd_batch_diagnose)

    s = bs.add_parser("simulate", help="a sweep of speeds and parameters, as measurement files")
    s.add_argument("sweep", metavar="SWEEP.toml",
                   help='rpm = [...], duration, settle, fs, effects = [...], noise_um, seed, [set] "ump.scale" = [...]')
    s.add_argument("--out", required=True, metavar="DIR", help="folder for run_NNNN.csv.gz and index.csv")
    s.add_argument("--machine", metavar="FILE", help="machine file (TOML); default: the reference machine")
    exec_opts(s)
    s.set_defaults(func=cmd_batch_simulate)


def add_subcommands(sub, machine_opts):
    s = sub.add_parser("compare", help="hold the model against a measurement")
    s.add_argument("measurement", metavar="MEAS", help="measurement file (.csv or .csv.gz)")
    machine_opts(s)
    s.add_argument("--engine", choices=("auto", "harmonic", "mujoco"), default="auto",
                   help="model: harmonic steady state (steady records) or MuJoCo run; auto picks")
    s.add_argument("--json", metavar="OUT", help="write the report as JSON")
    s.add_argument("--rrd", metavar="PATH", help="save a Rerun recording")
    s.add_argument("--allow-gaps", action="store_true", help="mask short NaN dropouts instead of refusing")
    s.set_defaults(func=cmd_compare)

    s = sub.add_parser("diagnose", help="find, name and fit the effect the model lacks")
    s.add_argument("measurement", metavar="MEAS", help="measurement file (.csv or .csv.gz)")
    machine_opts(s)
    s.add_argument("--json", metavar="OUT", help="write the diagnosis as JSON")
    s.add_argument("--apply", metavar="FITTED.toml", help="write the machine file with the best effect fitted")
    s.add_argument("--rrd", metavar="PATH", help="save a Rerun recording")
    s.add_argument("--allow-gaps", action="store_true", help="mask short NaN dropouts instead of refusing")
    s.set_defaults(func=cmd_diagnose)

    s = sub.add_parser("spin", help="a scripted spin-up or spin-down (speed-controlled drive)")
    machine_opts(s)
    s.add_argument("--from", dest="from_rpm", type=float, required=True, metavar="RPM", help="start speed, rpm")
    s.add_argument("--to", dest="to_rpm", type=float, required=True, metavar="RPM", help="end speed, rpm")
    s.add_argument("--rate", type=float, required=True, metavar="RPM_PER_S", help="ramp rate, rpm/s")
    s.add_argument("--fs", type=float, default=5000.0, help="sampling rate, Hz")
    from twin.cli import run_output_opts
    run_output_opts(s, settle=1.0)
    s.set_defaults(func=cmd_spin)

    s = sub.add_parser("bode", help="keyphasor-referenced 1X against speed, and the critical speeds")
    s.add_argument("measurement", metavar="MEAS")
    s.add_argument("--machine", metavar="FILE")
    s.add_argument("--revs", type=int, default=4, help="revolutions per Bode point (default 4)")
    s.add_argument("--json", metavar="OUT")
    s.add_argument("--rrd", metavar="PATH")
    s.add_argument("--allow-gaps", action="store_true")
    s.set_defaults(func=cmd_bode)

    s = sub.add_parser("view", help="open a saved recording in the Rerun viewer (analytics and update "
                                    "checks off: see 'twin view --help')",
                       description=cmd_view.__doc__)
    s.add_argument("path", metavar="PATH", help="a .rrd recording")
    s.set_defaults(func=cmd_view)

    s = sub.add_parser("demo", help="the main job on the reference machine: simulate, diagnose, record")
    s.add_argument("--out-dir", default="twin-demo", help="folder for the demo's files (default twin-demo)")
    s.add_argument("--rpm", type=float, default=2304.0)
    s.add_argument("--duration", type=float, default=16.0, help="recorded time, s")
    s.set_defaults(func=cmd_demo)

    _batch_parsers(sub, machine_opts)
