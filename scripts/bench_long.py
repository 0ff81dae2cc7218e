"""Benchmark: ``twin compare`` and ``twin diagnose`` of a 10-minute record at 5 kHz (a
hidden pull, 0.3 um probe noise), each as a whole process: wall time as a share of the
record's length and peak memory, quiet and with one other core busy. Goals: <= 0.25 of the
record's length, under 1.5 GB.

    python scripts/bench_long.py [--duration 600] [--skip-diagnose]
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_busy import load_line, quiet_and_busy

CLI = ("import resource, sys; from twin.cli.main import main; rc = main(sys.argv[1:]); "
       "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(rc)")


def run(args) -> tuple[float, float]:
    """(wall s, peak resident MB) of one twin command in a child process."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CLI, *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"twin {' '.join(args)} failed ({out.returncode}): {out.stderr.strip()[-400:]}")
    return wall, int(out.stderr.strip().splitlines()[-1]) / 1024


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--skip-diagnose", action="store_true")
    a = ap.parse_args()
    print(load_line())
    with tempfile.TemporaryDirectory() as d:
        rec = str(Path(d) / "long.csv.gz")
        wall, peak = run(["simulate", "--rpm", "2304", "--duration", f"{a.duration:g}", "--effects", "ump",
                          "--set", "ump.scale=1.3", "--noise-um", "0.3", "--offset-um", "5", "--seed", "1",
                          "--settle", "3", "--out", rec])
        size = Path(rec).stat().st_size / 1e6
        print(f"record: {a.duration:g} s at 5 kHz, 2304 rpm, hidden pull; made in {wall:.0f} s, peak {peak:.0f} MB, "
              f"file {size:.0f} MB")
        commands = {"compare": ["compare", rec, "--json", str(Path(d) / "c.json")]}
        if not a.skip_diagnose:
            commands["diagnose"] = ["diagnose", rec, "--json", str(Path(d) / "d.json")]
        quiet, busy = quiet_and_busy(lambda: {k: run(v) for k, v in commands.items()})
    print(f"{'':10s} {'wall s':>8} {'/ record':>9} {'peak MB':>8} {'busy wall':>10} {'/ record':>9} {'busy MB':>8}")
    for k in commands:
        (w, p), (wb, pb) = quiet[k], busy[k]
        print(f"{k:10s} {w:8.1f} {w / a.duration:9.3f} {p:8.0f} {wb:10.1f} {wb / a.duration:9.3f} {pb:8.0f}")
    print("goals: <= 0.25 of the record's length, under 1500 MB")


if __name__ == "__main__":
    main()
