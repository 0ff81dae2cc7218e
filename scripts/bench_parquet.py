"""Benchmark: a 10-minute, 5 kHz record (2304 rpm, a hidden pull, 0.3 um probe noise, the
coil currents: 3 000 000 rows of 12 columns) as a gzip CSV and as Parquet, the same record
written both ways: the file sizes, the time ``measurement.read`` takes to read each (the
reader every command uses: the checks, offsets removed, the keyphasor's rotor angle), the
two in turn, the median of ``--runs``; then ``twin diagnose`` of each file as a whole
process, its wall time and peak resident memory. Quiet and with one other core busy.
Goals: Parquet read >= 10x faster than the gzip CSV; diagnose of the Parquet file under
500 MB.

    python scripts/bench_parquet.py [--duration 600] [--runs 3] [--skip-diagnose]
"""
import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_busy import CLI, load_line, one_core_busy

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.analysis import measurement  # noqa: E402
from twin.core.machine import Machine  # noqa: E402
from twin.sim.currents import with_currents  # noqa: E402
from twin.sim.engine import Options, simulate  # noqa: E402
from twin.sim.sensors import add_sensor_errors  # noqa: E402

READ_GOAL, MEMORY_GOAL_MB = 10.0, 500.0


def make_record(duration: float, folder: Path) -> dict[str, Path]:
    """The one record, written as .csv.gz and as .parquet."""
    ref = Machine.reference()
    hidden = ref.with_effects({"ump": {"scale": 1.3}})
    res = simulate(hidden, ["ump"], rpm=2304, duration=duration, settle=3.0, options=Options(progress=False))
    res = add_sensor_errors(with_currents(res, hidden, ["ump"]), 0.3, 5.0, 1)
    files = {"gzip CSV": folder / "long.csv.gz", "Parquet": folder / "long.parquet"}
    for path in files.values():
        measurement.write(res, path)
    return files


def read_s(path: Path, machine) -> float:
    t0 = time.perf_counter()
    meas = measurement.read(path, machine)
    wall = time.perf_counter() - t0
    del meas
    return wall


def reads(files, runs: int) -> dict[str, list[float]]:
    ref = Machine.reference()
    times = {k: [] for k in files}
    for _ in range(runs):
        for k, path in files.items():
            times[k].append(read_s(path, ref))
    return times


def diagnose(path: Path, out: Path) -> tuple[float, float]:
    """(wall s, peak resident MB) of ``twin diagnose path`` in a process of its own."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", CLI, "diagnose", str(path), "--json", str(out)],
                          capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"twin diagnose {path} failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    return wall, int(done.stderr.strip().splitlines()[-1]) / 1024


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--skip-diagnose", action="store_true")
    a = ap.parse_args()
    print(load_line())
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        files = make_record(a.duration, d)
        ref = Machine.reference()
        for path in files.values():
            read_s(path, ref)                  # warm-up: pyarrow imported, the page cache filled
        rows = {}
        rows["quiet"] = {"read": reads(files, a.runs)}
        if not a.skip_diagnose:
            rows["quiet"]["diagnose"] = {k: diagnose(p, d / "d.json") for k, p in files.items()}
        with one_core_busy():
            rows["busy"] = {"read": reads(files, a.runs)}
            if not a.skip_diagnose:
                rows["busy"]["diagnose"] = {k: diagnose(p, d / "d.json") for k, p in files.items()}
        sizes = {k: p.stat().st_size / 1e6 for k, p in files.items()}
    n = int(round(a.duration * 5000))
    print(f"record: {a.duration:g} s at 5 kHz ({n} rows, 12 columns), 2304 rpm, hidden pull, 0.3 um noise; "
          + ", ".join(f"{k} {s:.0f} MB" for k, s in sizes.items()))
    for label, row in rows.items():
        r = row["read"]
        med = {k: statistics.median(v) for k, v in r.items()}
        pairs = [c / p for c, p in zip(r["gzip CSV"], r["Parquet"])]
        print(f"{label}: measurement.read, median of {a.runs} in turn (min-max):")
        for k, v in r.items():
            print(f"  {k:10s} {med[k]:7.2f} s  ({min(v):.2f}-{max(v):.2f})")
        print(f"  gzip CSV / Parquet = {med['gzip CSV'] / med['Parquet']:.1f} (run by run "
              f"{', '.join(f'{x:.1f}' for x in pairs)}); goal >= {READ_GOAL:g}")
        if "diagnose" in row:
            print(f"{label}: twin diagnose as a process:")
            for k, (wall, peak) in row["diagnose"].items():
                print(f"  {k:10s} {wall:7.1f} s ({wall / a.duration:.3f} of the record)  peak {peak:6.0f} MB")
            print(f"  Parquet peak / goal ({MEMORY_GOAL_MB:g} MB) = {row['diagnose']['Parquet'][1] / MEMORY_GOAL_MB:.2f}")


if __name__ == "__main__":
    main()
