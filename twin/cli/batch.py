"""twin batch diagnose / simulate: many files or a sweep, on local cores or a Dask cluster."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from twin.batch import run as batch
from twin.cli.options import daq_opts, layout_from_args, machine_from_args, machine_opts, plugin_opt
from twin.core.errors import UsageError
from twin.core.plugins import canonical
from twin.core.progress import StageProgress

NAME = "batch"


def run_diagnose(args) -> int:
    """twin batch diagnose: one CSV row per measurement file."""
    check_jobs(args)
    files = batch.measurement_files(args.files)
    if any(Path(f).resolve() == Path(args.out).resolve() for f in files):
        raise UsageError(f"{args.out} is an input of this batch; refusing to overwrite it")
    machine, names = machine_from_args(args)
    if args.rrd_dir:
        Path(args.rrd_dir).mkdir(parents=True, exist_ok=True)
    table = batch.Table(args.out, batch.DIAGNOSE_COLUMNS, args.resume)
    skipped = sum(f in table.done for f in files)
    print(f"{len(files)} files" + (f", {skipped} already done" if skipped else "") + f"; {where(args)}",
          file=sys.stderr)
    plugins = [canonical(p) for p in args.plugin or []]     # as a worker in another folder loads them
    layout = layout_from_args(args)
    rows, failed = run_each(args, batch.diagnose_task,
                            [(f, machine, names, args.rrd_dir, plugins, layout) for f in files], table, "diagnosing")
    print(f"wrote {args.out}: {len(rows)} rows, {failed} failed")
    return failed_status(failed, len(rows), args.out)


def run_simulate(args) -> int:
    """twin batch simulate: every combination of a sweep as a measurement file."""
    check_jobs(args)
    runs, effects, _ = batch.read_sweep(args.sweep)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = batch.Table(out / batch.SWEEP_INDEX, batch.SIMULATE_COLUMNS, args.resume)
    plugins = [canonical(p) for p in args.plugin or []]
    tasks = [(str(out / f"run_{k:04d}.{args.format}"), args.machine, effects, r["set"], r, plugins)
             for k, r in enumerate(runs)]
    print(f"{len(tasks)} runs; {where(args)}", file=sys.stderr)
    rows, failed = run_each(args, batch.simulate_task, tasks, table, "simulating")
    print(f"wrote {len(rows) - failed} measurement files and {table.path}; {failed} failed")
    return failed_status(failed, len(rows), table.path)


def failed_status(failed: int, total: int, table) -> int:
    """Exit status 2 when any task failed (its row has the error), with one line saying so."""
    if not failed:
        return 0
    print(f"twin batch: {failed} of {total} failed; the error column of {table} says why", file=sys.stderr)
    return 2


def run_each(args, task, tasks, table, doing: str) -> tuple[list[dict], int]:
    """Run the tasks where --jobs / --scheduler say, a line for each row as it comes (and a
    bar below them on a terminal); (rows, failed)."""
    todo = sum(t[0] not in table.done for t in tasks)
    with StageProgress(prefix="") as progress:
        rows = batch.batch(task, tasks, table, jobs=args.jobs, scheduler=args.scheduler,
                           on_row=RowReporter(progress, todo, doing))
    return rows, sum(bool(r["error"]) for r in rows)


class RowReporter:
    """Each finished row as a line, ``  [k/n] file: verdict (t s)``; on a terminal, a bar of
    the rows done below them."""

    def __init__(self, progress: StageProgress, todo: int, doing: str):
        self.progress, self.todo, self.doing, self.done = progress, todo, doing, 0

    def __call__(self, row: dict) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.progress.t0
        self.progress.note(f"  [{self.done}/{self.todo}] {row['file']}: "
                           f"{row['error'] or row.get('verdict', '') or 'done'} ({elapsed:.1f} s)")
        if self.progress.tty:
            self.progress(f"{self.doing}: {self.done} of {self.todo} done", self.done / max(self.todo, 1))


def check_jobs(args) -> None:
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs {args.jobs}: must be at least 1 (leave it out for one per core)")


def where(args) -> str:
    return f"on {args.scheduler}" if args.scheduler else f"{args.jobs or os.cpu_count()} local process(es)"


def show_subcommands(parser) -> int:
    """``twin batch`` alone: its two commands, each with its line (exit status 2)."""
    print(parser.format_help().rstrip(), file=sys.stderr)
    return 2


def add_parser(sub) -> None:
    b = sub.add_parser("batch", help="many files or a sweep, on local cores or a Dask cluster")
    bs = b.add_subparsers(dest="batch_command", metavar="diagnose|simulate")
    b.set_defaults(func=lambda args: show_subcommands(b))

    def exec_opts(parser):
        """Where the tasks run."""
        parser.add_argument("--jobs", type=int, help="local worker processes (default: all cores)")
        parser.add_argument("--scheduler", metavar="ADDRESS",
                            help="a dask.distributed scheduler, tcp://HOST:PORT (pip install 'twin[dask]')")
        parser.add_argument("--resume", action="store_true", help="skip the rows already in the output")

    s = bs.add_parser("diagnose", help="diagnose every measurement file; one CSV row per file")
    s.add_argument("files", metavar="DIR_OR_GLOB", help="a folder of *.csv / *.csv.gz / *.parquet, or a glob pattern")
    s.add_argument("--out", required=True, metavar="CSV",
                   help="results: file, verdict, nrmse_before, nrmse_after, noise_floor_nrmse, params, error")
    s.add_argument("--rrd-dir", metavar="DIR", help="also keep each file's Rerun recording here")
    daq_opts(s)
    machine_opts(s)
    exec_opts(s)
    s.set_defaults(func=run_diagnose)

    s = bs.add_parser("simulate", help="a sweep of speeds and parameters, as measurement files")
    s.add_argument("sweep", metavar="SWEEP.toml",
                   help='rpm = [...], duration, settle, fs, effects = [...], noise_um, seed, [set] "ump.scale" = [...]')
    s.add_argument("--out", required=True, metavar="DIR", help="folder for run_NNNN.csv.gz and index.csv")
    s.add_argument("--format", choices=("csv.gz", "parquet"), default="csv.gz",
                   help="the measurement files' format (default csv.gz; parquet: typed, compressed, fast to read)")
    s.add_argument("--machine", metavar="FILE", help="machine file (TOML); default: the reference machine")
    plugin_opt(s)
    exec_opts(s)
    s.set_defaults(func=run_simulate)
