"""Batch work: diagnose many measurement files, or simulate a sweep, one row per task.

Tasks run serially (``jobs=1``), on a local pool of processes (one per core by default),
or on a ``dask.distributed`` cluster (``scheduler="tcp://host:port"``, the optional extra
``pip install twin[dask]``). Each task is a pure function of its inputs, and the
numbers in a row are written to 7 significant digits, so the rows are the same in all
three. A task that fails gives a row with its error and does not stop the others.

Rows are appended to the output as tasks finish, so ``resume`` can skip the rows already
there after a run was stopped; at the end the table is rewritten in input order.
On a cluster, the workers must see the same paths (a shared file system).
"""
from __future__ import annotations

import csv
import glob
import io
import itertools
import json
import os
import threading
from pathlib import Path

from twin.core.errors import BatchError

DIAGNOSE_COLUMNS = ("file", "verdict", "nrmse_before", "nrmse_after", "noise_floor_nrmse", "params", "error")
SIMULATE_COLUMNS = ("file", "rpm", "params", "error")
DIGITS = 7
SWEEP_INDEX = "index.csv"
MEASUREMENT_SUFFIXES = (".csv.gz", ".csv", ".parquet")   # a folder's measurement files, by their names


# the tasks (module level, so processes and Dask workers can import them) ----------------
def diagnose_task(path: str, machine, names: list[str], rrd_dir: str | None, plugins=(), layout=None) -> dict:
    """Diagnose one file: its row of DIAGNOSE_COLUMNS. ``plugins``: the user's effects to
    load first (a worker process starts without them); ``layout``: how the files differ
    from the format (twin.analysis.measurement.Layout)."""
    from twin.analysis import measurement
    from twin.analysis.diagnosis import diagnose
    from twin.core.plugins import load_all

    row = dict.fromkeys(DIAGNOSE_COLUMNS, "")
    row["file"] = path
    try:
        load_all(plugins)
        meas = measurement.read(path, machine, layout=layout)
        diagnosis = diagnose(meas, machine, names)
        row.update(verdict=";".join(diagnosis.verdict), nrmse_before=_num(diagnosis.nrmse),
                   nrmse_after=_num(diagnosis.nrmse_after), noise_floor_nrmse=_num(diagnosis.noise_floor_nrmse),
                   params=_params(diagnosis.fitted))
        if rrd_dir:
            from twin.io import recording
            recording.save_diagnosis(meas, diagnosis, Path(rrd_dir) / (_stem(path) + ".rrd"))
    except Exception as e:   # a row, not a stop: the others go on
        row.update({c: "" for c in DIAGNOSE_COLUMNS[1:]}, error=_one_line(e, path))
    return row


def simulate_task(out_path: str, machine_path: str | None, effects: list[str], sets: dict[str, float],
                  run: dict, plugins=()) -> dict:
    """Simulate one point of a sweep into ``out_path`` (twin.io.runs, as twin simulate
    does): its row of SIMULATE_COLUMNS. A run that had to stop writes what it computed and
    its row says why."""
    from twin.core.plugins import load_all
    from twin.core.settings import configure
    from twin.io.runs import RunPlan, controller_keys, run_to_file, sidecar
    from twin.sim.engine import Options

    row = {"file": out_path, "rpm": _num(run["rpm"]), "params": json.dumps(sets, sort_keys=True), "error": ""}
    try:
        load_all(plugins)
        given = [f"{k}={v!r}" for k, v in sets.items()]
        machine, names = configure(machine_path, effects, given)
        plan = RunPlan(rpm=run["rpm"], duration=run["duration"], settle=run["settle"],
                       options=Options(fs=run["fs"], progress=False), noise_um=run["noise_um"],
                       offset_um=run["offset_um"], seed=run["seed"])
        described = sidecar(f"twin batch simulate: {run['rpm']:g} rpm, {run['duration']:g} s, "
                            f"effects {', '.join(['amb', 'unbalance', *names])}", machine, names, plan, sets=given,
                            extra=controller_keys(machine, plan))
        outcome = run_to_file(machine, names, plan, out_path, described)
        if outcome.stopped is not None:    # the file holds what the run computed, its sidecar why it stopped
            row["error"] = f"stopped: {outcome.stopped.splitlines()[0][:500]}"
    except Exception as e:
        row["error"] = _one_line(e, out_path)
    return row


# running ----------------------------------------------------------------------------
def run_tasks(fn, tasks: list[tuple], jobs: int | None = None, scheduler: str | None = None, on_row=None) -> list[dict]:
    """Run ``fn(*task)`` for each task; rows in task order. ``on_row(row)`` as each finishes."""
    rows: list[dict | None] = [None] * len(tasks)

    def done(i, row):
        rows[i] = row
        if on_row is not None:
            on_row(row)

    if not tasks:
        return []
    if scheduler:
        _on_dask(fn, tasks, scheduler, done)
    elif (jobs or os.cpu_count() or 1) == 1 or len(tasks) == 1:
        for i, t in enumerate(tasks):
            done(i, fn(*t))
    else:
        _on_pool(fn, tasks, jobs or os.cpu_count() or 1, done)
    return rows


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _on_pool(fn, tasks, jobs, done):
    """A local pool. A worker that dies (a crash, not an exception) breaks the pool: the
    unfinished tasks then run again, each in a worker of its own, so that only the one
    that kills its worker gets an error row."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")   # no fork of a process holding MuJoCo and numba state
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: "1" for k in THREAD_VARS})   # one thread per worker: the workers fill the cores
    pending, isolate = list(range(len(tasks))), False
    try:
        while pending:
            groups = [[i] for i in pending] if isolate else [pending]
            for group in groups:
                with ProcessPoolExecutor(max_workers=min(jobs, len(group)), mp_context=ctx) as pool:
                    futures = {pool.submit(fn, *tasks[i]): i for i in group}
                    for f in as_completed(futures):
                        i = futures[f]
                        try:
                            row = f.result()
                        except BrokenProcessPool:
                            if not isolate:
                                continue   # run again, on its own
                            row = _error_row(fn, tasks[i], "its worker process died")
                        except Exception as e:
                            row = _error_row(fn, tasks[i], f"worker failed: {_one_line(e)}")
                        done(i, row)
                        pending.remove(i)
            isolate = True
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _on_dask(fn, tasks, scheduler, done):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise BatchError("--scheduler needs Dask: pip install 'twin[dask]'") from None
    try:
        client = Client(scheduler)
    except (OSError, TimeoutError) as e:
        raise BatchError(f"cannot reach the Dask scheduler at {scheduler} ({_one_line(e)})") from None
    with client:
        futures = [client.submit(fn, *t, pure=False, key=f"twin-{fn.__name__}-{i}-{os.getpid()}")
                   for i, t in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            i = index[f.key]
            done(i, _result_or_error_row(f, fn, tasks[i]))


def _result_or_error_row(future, fn, task) -> dict:
    """The task's row, or (if its worker died) a row with the error."""
    try:
        return future.result()
    except Exception as e:
        return _error_row(fn, task, f"worker failed: {_one_line(e)}")


def _error_row(fn, task, error: str) -> dict:
    cols = SIMULATE_COLUMNS if fn is simulate_task else DIAGNOSE_COLUMNS
    row = dict.fromkeys(cols, "")
    row["file"], row["error"] = task[0], error
    return row


# the table ----------------------------------------------------------------------------
class Table:
    """The output CSV: rows appended as they come (for --resume), rewritten whole at the end."""

    def __init__(self, path, columns, resume: bool):
        self.path, self.columns = Path(path), columns
        self.done = self._read() if resume else {}
        self._lock = threading.Lock()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not resume or not self.path.exists():
            self.path.write_text(",".join(columns) + "\n")
        self._f = self.path.open("a", newline="")

    def _read(self) -> dict[str, dict]:
        """Rows already written; a line cut by a stop (no newline, wrong width) is not done."""
        if not self.path.exists():
            return {}
        text = self.path.read_text()
        text = text[:text.rfind("\n") + 1]
        reader = csv.DictReader(io.StringIO(text))
        if tuple(reader.fieldnames or ()) != self.columns:
            raise BatchError(f"{self.path}: not a table of this batch (columns {', '.join(self.columns)})")
        return {r["file"]: r for r in reader if None not in r and None not in r.values()}

    def append(self, row: dict):
        with self._lock:
            csv.writer(self._f, lineterminator="\n").writerow([row[c] for c in self.columns])
            self._f.flush()

    def finish(self, order: list[str], rows: dict[str, dict]):
        """Rewrite the table, atomically, in input order."""
        from twin.core.files import atomic_write_bytes

        self._f.close()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        for key in order:
            if key in rows:
                w.writerow([rows[key][c] for c in self.columns])
        atomic_write_bytes(self.path, buf.getvalue().encode())


def batch(fn, tasks: list[tuple], table: Table, jobs=None, scheduler=None, on_row=None) -> list[dict]:
    """Run the tasks not yet in ``table``; return every row (old and new) in task order."""
    todo = [t for t in tasks if t[0] not in table.done]
    rows = dict(table.done)

    def got(row):
        table.append(row)
        rows[row["file"]] = row
        if on_row is not None:
            on_row(row)

    run_tasks(fn, todo, jobs, scheduler, got)
    order = [t[0] for t in tasks]
    table.finish(order, rows)
    return [rows[k] for k in order if k in rows]


# inputs ---------------------------------------------------------------------------------
def measurement_files(spec: str) -> list[str]:
    """The measurement files of a folder (*.csv, *.csv.gz, *.parquet) or a glob pattern, sorted; a
    batch's own tables (a sweep's index.csv, a diagnosis' results) are not among them."""
    p = Path(spec)
    if p.is_dir():
        found = [str(f) for f in sorted(p.iterdir()) if f.name.endswith(MEASUREMENT_SUFFIXES)]
    else:
        found = sorted(str(Path(f)) for f in glob.glob(spec))   # one spelling per file, for --resume
    found = [f for f in found if not is_batch_table(f)]
    if not found:
        raise BatchError(f"{spec}: no measurement files (*.csv, *.csv.gz, *.parquet)")
    return found


def is_batch_table(path) -> bool:
    """Whether a file is one of the batch's own tables: its header is a row of column names
    of a diagnosis' results or a sweep's index."""
    try:
        with open(path, "rb") as f:
            head = f.readline(512).decode("utf-8", "replace").strip()
    except OSError:
        return False
    return head in (",".join(DIAGNOSE_COLUMNS), ",".join(SIMULATE_COLUMNS)) or \
        head.startswith("file,verdict,") or Path(path).name == SWEEP_INDEX and head.startswith("file,")


SWEEP_KEYS = {"rpm": list, "duration": float, "settle": float, "fs": float, "effects": list,
              "noise_um": float, "offset_um": float, "seed": int, "set": dict}


def read_sweep(path) -> tuple[list[dict], list[str], dict]:
    """The runs of a sweep file: (one dict per point, effects, the [set] grid).

    A sweep file holds ``rpm = [...]`` and, optionally, ``duration``, ``settle``, ``fs``,
    ``effects = [...]``, ``noise_um``, ``offset_um``, ``seed`` and a table ``[set]`` of
    ``"effect.param" = [values]`` (or machine values); the runs are every combination."""
    import tomllib

    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise BatchError(f"{path}: cannot read the sweep ({e})") from None
    for k, v in raw.items():
        if k not in SWEEP_KEYS:
            raise BatchError(f"{path}: unknown key {k!r}; valid keys: {', '.join(SWEEP_KEYS)}")
    rpms = raw.get("rpm")
    if not isinstance(rpms, list) or not rpms or not all(isinstance(r, (int, float)) and r > 0 for r in rpms):
        raise BatchError(f"{path}: rpm must be a list of speeds above zero, such as rpm = [1800, 2200]")
    grid = raw.get("set", {})
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise BatchError(f"{path}: set.{k} must be a list of values, such as [1.0, 1.3]")
    base = {"duration": float(raw.get("duration", 4.0)), "settle": float(raw.get("settle", 1.0)),
            "fs": float(raw.get("fs", 5000.0)), "noise_um": float(raw.get("noise_um", 0.3)),
            "offset_um": float(raw.get("offset_um", 0.0))}
    seed = int(raw.get("seed", 1))
    keys = sorted(grid)
    runs = []
    for k, (rpm, values) in enumerate(itertools.product(rpms, itertools.product(*(grid[g] for g in keys)))):
        runs.append({**base, "rpm": float(rpm), "seed": seed + k, "set": dict(zip(keys, values))})
    return runs, list(raw.get("effects", [])), grid


# formatting ---------------------------------------------------------------------------------
def _num(v: float) -> str:
    return f"{v:.{DIGITS}g}"


def _params(fitted: dict) -> str:
    return json.dumps({e: {k: float(_num(v)) for k, v in p.items()} for e, p in fitted.items()}, sort_keys=True)


def _one_line(e: Exception, path: str | None = None) -> str:
    """The error's first line, without the file name the row already has."""
    msg = str(e).strip().splitlines()
    line = msg[0] if msg else type(e).__name__
    if path is not None and line.startswith(f"{path}: "):
        line = line[len(path) + 2:]
    return line[:500]


def _stem(path: str) -> str:
    name = Path(path).name
    for suf in MEASUREMENT_SUFFIXES:
        if name.endswith(suf):
            return name[: -len(suf)]
    return name
