"""Benchmark: long records as a user gets them, each command a whole process: ``twin
simulate --duration 600 --fs 5000 --out F.csv.gz`` (a hidden pull, 0.3 um probe noise),
then ``twin compare`` and ``twin diagnose`` of that 10-minute record: wall time as a share
of the record's length and peak resident memory, quiet and with one other core busy (the
benchmark starts its own busy process and stops it). Goals: simulate under 300 MB, flat in
the duration (it streams its file); compare and diagnose <= 0.25 of the record's length,
under 1.5 GB.

    python scripts/bench_long.py [--duration 600] [--skip-diagnose]
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_busy import CLI, load_line, quiet_and_busy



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

        def simulate(duration, out):     # the same file each time it is made
            return ["simulate", "--rpm", "2304", "--duration", f"{duration:g}", "--fs", "5000", "--effects", "ump",
                    "--set", "ump.scale=1.3", "--noise-um", "0.3", "--offset-um", "5", "--seed", "1", "--settle", "3",
                    "--out", out]
        short = min(60.0, a.duration)
        commands = {f"simulate {short:g} s": (simulate(short, str(Path(d) / "short.csv.gz")), short),
                    f"simulate {a.duration:g} s": (simulate(a.duration, rec), a.duration),
                    "compare": (["compare", rec, "--json", str(Path(d) / "c.json")], a.duration)}
        if not a.skip_diagnose:
            commands["diagnose"] = (["diagnose", rec, "--json", str(Path(d) / "d.json")], a.duration)
        quiet, busy = quiet_and_busy(lambda: {k: run(v) for k, (v, _) in commands.items()})
        size = Path(rec).stat().st_size / 1e6
    print(f"record: {a.duration:g} s at 5 kHz, 2304 rpm, hidden pull, 0.3 um noise; file {size:.0f} MB (gzip)")
    print(f"{'':15s} {'wall s':>8} {'/ record':>9} {'peak MB':>8} {'busy wall':>10} {'/ record':>9} {'busy MB':>8}")
    for k, (_, length) in commands.items():
        (w, p), (wb, pb) = quiet[k], busy[k]
        print(f"{k:15s} {w:8.1f} {w / length:9.3f} {p:8.0f} {wb:10.1f} {wb / length:9.3f} {pb:8.0f}")
    print("goals: simulate under 300 MB; compare and diagnose <= 0.25 of the record's length, under 1500 MB")


if __name__ == "__main__":
    main()
