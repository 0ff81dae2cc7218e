"""Benchmark: ``twin simulate --rpm 2304 --duration 60 --fs 5000 --out F`` as a whole
process (start-up, 3 s of settling, 60 s recorded, the file written: 300 000 rows of 12
columns), beside the in-process stepping of the same run (the engine streaming the same
60 s after the same settling, its blocks thrown away: ``simulate(..., keep=False)``, timed
inside a process of its own once the engine is linked). Goal: the process within 1.3x the
stepping, for the gzip CSV. The Parquet file and a plain CSV are timed in the same run.

Then the writer on its own: the kept record (300 000 rows) written as the CSV by twin's
writer (numbers a column at a time, gzip level 2) against the writer it replaced (Python's
``%`` row by row, gzip level 6), the same text checked; and two reruns of the command
checked byte-identical.

Each command in turn, A B C D A B C D ..., the median of ``--runs``, quiet and with one
other core busy.

    python scripts/bench_simulate.py [--runs 3] [--duration 60]
"""
import argparse
import gzip
import hashlib
import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_busy import load_line, quiet_and_busy

ROOT = Path(__file__).resolve().parents[1]
GOAL = 1.3
RPM = 2304.0
SETTLE = 3.0        # twin simulate's default
STEPPING = """
import sys, time
from twin.core.machine import Machine
from twin.sim.engine import Options, simulate
from twin.io.stream import BLOCK_S
m = Machine.reference()
drop = lambda block, i0, i1: None
simulate(m, [], rpm={rpm}, duration=0.1, settle=0.0, options=Options(progress=False), keep=False, on_block=drop)
t0 = time.perf_counter()
simulate(m, [], rpm={rpm}, duration=float(sys.argv[1]), settle={settle}, options=Options(progress=False, fs=5000.0),
         keep=False, on_block=drop, block_s=BLOCK_S)
print(time.perf_counter() - t0)
"""


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


def process_s(args) -> float:
    """Wall s of one child process (it must succeed)."""
    t0 = time.perf_counter()
    subprocess.run(args, env=env(), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def stepping_s(duration: float) -> float:
    out = subprocess.run([sys.executable, "-c", STEPPING.format(rpm=RPM, settle=SETTLE), f"{duration:g}"],
                         env=env(), check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def simulate_args(duration: float, out: Path) -> list[str]:
    return [sys.executable, "-m", "twin", "simulate", "--rpm", f"{RPM:g}", "--duration", f"{duration:g}",
            "--fs", "5000", "--out", str(out)]


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def old_csv(res) -> bytes:
    """The CSV as the writer before twin.core.number_text wrote it: Python's ``%`` a row at a time."""
    import numpy as np
    from twin.analysis.measurement import COLUMNS, EXTRA_COLUMNS
    from twin.core.result import DISPLACEMENTS

    extra = [c for c in EXTRA_COLUMNS if c in res]
    fmt = "%.6f,%.6e,%.6e,%.6e,%.6e,%.3f,%.4f,%d" + ",%.6e" * len(extra)
    parts = [",".join([*COLUMNS, *extra]).encode() + b"\n"]
    t0 = res.t[0]
    for i in range(0, len(res.t), 20000):
        sl = slice(i, i + 20000)
        arr = np.column_stack([res.t[sl] - t0] + [res[c][sl] for c in DISPLACEMENTS]
                              + [res["speed_rpm"][sl], res["slip_hz"][sl]])
        kp = res["keyphasor"][sl].astype(int).tolist()
        more = np.column_stack([res[c][sl] for c in extra]).tolist() if extra else [()] * len(kp)
        parts.append("".join(fmt % (*row, k, *e) + "\n" for row, k, e in zip(arr.tolist(), kp, more)).encode())
    return b"".join(parts)


def writers(duration: float) -> dict:
    """The kept record's CSV by twin's writer and by the old one: seconds each (best of 3),
    whether the text is the same, and the gzip sizes."""
    sys.path.insert(0, str(ROOT))
    from twin.analysis import measurement
    from twin.core.machine import Machine
    from twin.sim.currents import with_currents
    from twin.sim.engine import Options, simulate

    m = Machine.reference()
    res = with_currents(simulate(m, [], rpm=RPM, duration=duration, settle=SETTLE,
                                 options=Options(progress=False)), m, [])

    def new():
        buf = io.BytesIO()
        w = measurement.RecordWriter(buf, "r.csv.gz")
        w.write(res, res.t[0])
        w.close()
        return buf.getvalue()

    def old():
        return gzip.compress(old_csv(res), compresslevel=6, mtime=0)

    def best(fn):
        times, out = [], None
        for _ in range(3):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return min(times), out
    t_new, b_new = best(new)
    t_old, b_old = best(old)
    t_text = best(lambda: measurement.to_csv_bytes(res))[0]
    t_text_old = best(lambda: old_csv(res))[0]
    return {"rows": len(res.t), "new": t_new, "old": t_old, "text": t_text, "text_old": t_text_old,
            "same": gzip.decompress(b_new) == gzip.decompress(b_old), "size_new": len(b_new), "size_old": len(b_old)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0)
    a = ap.parse_args()
    print(load_line())
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        commands = {
            "twin simulate --out F.csv.gz": lambda: process_s(simulate_args(a.duration, d / "r.csv.gz")),
            "twin simulate --out F.parquet": lambda: process_s(simulate_args(a.duration, d / "r.parquet")),
            "twin simulate --out F.csv": lambda: process_s(simulate_args(a.duration, d / "r.csv")),
            "stepping in a process (engine only)": lambda: stepping_s(a.duration),
        }
        stepping = "stepping in a process (engine only)"
        for fn in commands.values():
            fn()        # warm-up: caches
        first = {n: sha(d / n) for n in ("r.csv.gz", "r.parquet", "r.csv")}

        def measure():
            times = {k: [] for k in commands}
            for _ in range(a.runs):
                for k, fn in commands.items():
                    times[k].append(fn())
            return times
        quiet, busy = quiet_and_busy(measure)
        same = {n: sha(d / n) == h for n, h in first.items()}
        sizes = {n: (d / n).stat().st_size / 1e6 for n in first}
    print(f"{a.duration:g} s at 5 kHz, {RPM:g} rpm, after {SETTLE:g} s of settling; median of {a.runs} "
          f"(min-max), in turn")
    print(f"{'':38s} {'quiet s':>20} {'/ stepping':>10} {'busy s':>20} {'/ stepping':>10}")
    q_step, b_step = statistics.median(quiet[stepping]), statistics.median(busy[stepping])
    for k in commands:
        q, b = quiet[k], busy[k]
        qm, bm = statistics.median(q), statistics.median(b)
        print(f"{k:38s} {qm:7.2f} ({min(q):.2f}-{max(q):.2f}) {qm / q_step:10.2f} "
              f"{bm:7.2f} ({min(b):.2f}-{max(b):.2f}) {bm / b_step:10.2f}")
    pairs_q = [p / s for p, s in zip(quiet["twin simulate --out F.csv.gz"], quiet[stepping])]
    pairs_b = [p / s for p, s in zip(busy["twin simulate --out F.csv.gz"], busy[stepping])]
    print(f"process (.csv.gz) / stepping, run by run: quiet {', '.join(f'{r:.2f}' for r in pairs_q)}; "
          f"busy {', '.join(f'{r:.2f}' for r in pairs_b)}; goal <= {GOAL:g}")
    print("files: " + ", ".join(f"{n} {sizes[n]:.1f} MB" for n in first)
          + "; reruns byte-identical: " + ", ".join(f"{n} {'yes' if s else 'NO'}" for n, s in same.items()))
    w = writers(a.duration)
    print(f"the writer alone, the kept record ({w['rows']} rows, best of 3): text {w['text']:.2f} s against "
          f"{w['text_old']:.2f} s row by row ({w['text_old'] / w['text']:.1f}x); gzip CSV {w['new']:.2f} s "
          f"({w['size_new'] / 1e6:.1f} MB, level 2) against {w['old']:.2f} s ({w['size_old'] / 1e6:.1f} MB, "
          f"level 6): {w['old'] / w['new']:.1f}x; the same text: {'yes' if w['same'] else 'NO'}")


if __name__ == "__main__":
    main()
