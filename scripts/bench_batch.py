"""Benchmark: throughput of ``twin batch diagnose`` (files per minute) with 1 local
worker, 2 local workers, and a Dask LocalCluster of 2 worker processes on loopback,
on the same files in one run. Process start-up (and numba's first compile in each
worker) counts, as a user would see it. Every worker, the serial one too, has one BLAS
thread (as the pool and Dask give their workers), so "1 worker" is one core. The three are
measured quiet and again with one other core busy.

    python scripts/bench_batch.py [--files 8] [--duration 4]
"""
import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_k] = "1"   # before numpy is imported

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from bench_busy import load_line, quiet_and_busy  # noqa: E402
from twin.batch import run as batch  # noqa: E402
from twin.analysis import measurement  # noqa: E402
from twin.sim.sensors import add_sensor_errors  # noqa: E402
from twin.sim.engine import Options, simulate  # noqa: E402
from twin.core.machine import Machine  # noqa: E402


def make_files(folder: Path, n: int, duration: float) -> list[str]:
    ref = Machine.reference()
    hidden = ref.with_effects({"anisotropy": {"delta1": 0.08, "delta2": -0.05}})
    for k in range(n):
        m, eff = (hidden, ["anisotropy"]) if k % 2 else (ref, [])
        res = simulate(m, eff, rpm=2050 + 97 * k, duration=duration, settle=0.3, options=Options(progress=False))
        measurement.write(add_sensor_errors(res, 0.3, 2.0, k), folder / f"rec_{k:02d}.csv.gz")
    return batch.measurement_files(str(folder))


def timed(files, out, **kw):
    ref = Machine.reference()
    t0 = time.perf_counter()
    rows = batch.batch(batch.diagnose_task, [(f, ref, [], None) for f in files],
                       batch.Table(out, batch.DIAGNOSE_COLUMNS, resume=False), **kw)
    return time.perf_counter() - t0, rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--files", type=int, default=8)
    ap.add_argument("--duration", type=float, default=4.0)
    a = ap.parse_args()
    from distributed import LocalCluster

    print(load_line())
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        files = make_files(d, a.files, a.duration)

        def measure():
            t1, r1 = timed(files, d / "one.csv", jobs=1)
            t2, r2 = timed(files, d / "two.csv", jobs=2)
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=None) as cluster:
                td, rd = timed(files, d / "dask.csv", scheduler=cluster.scheduler_address)
            return (t1, t2, td), r1 == r2 == rd
        quiet, busy = quiet_and_busy(measure)
    print(f"{len(files)} files of {a.duration:g} s at 5 kHz (half with hidden anisotropy); rows identical: "
          f"{quiet[1] and busy[1]}")
    print(f"{'':16s} {'quiet s':>8} {'files/min':>10} {'busy s':>8} {'files/min':>10}")
    for k, label in enumerate(("1 local worker", "2 local workers", "Dask, 2 workers")):
        tq, tb = quiet[0][k], busy[0][k]
        print(f"{label:16s} {tq:8.1f} {60 * len(files) / tq:10.1f} {tb:8.1f} {60 * len(files) / tb:10.1f}")
    for label, (t1, t2, td) in (("quiet", quiet[0]), ("busy", busy[0])):
        print(f"speed-up {label}: 2 local workers / 1 = {t1 / t2:.2f}; Dask 2 workers / 1 = {t1 / td:.2f}")


if __name__ == "__main__":
    main()
