"""Benchmark: peak memory of ``twin simulate --duration 60 --fs 5000`` with all channels
and the per-effect forces in the record, beside a bare Python that imports twin.
Goal: under 500 MB.

    python scripts/bench_memory.py [--duration 60]
"""
import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def peak_mb(args) -> tuple[float, float]:
    """(peak resident MB, wall s) of a child process running ``args``."""
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c",
         "import resource, sys; from twin.cli.main import main; rc = main(sys.argv[1:]); "
         "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(rc)", *args],
        capture_output=True, text=True, check=True)
    return int(out.stderr.strip().splitlines()[-1]) / 1024, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "long.csv.gz"
        base, _ = peak_mb(["modes"])
        peak, wall = peak_mb(["simulate", "--rpm", "2200", "--duration", f"{a.duration:g}", "--fs", "5000",
                              "--effects", "ump,anisotropy,touchdown", "--settle", "1", "--out", str(out)])
        size = out.stat().st_size / 1e6
    n = int(a.duration * 5000)
    print(f"twin simulate --duration {a.duration:g} --fs 5000 (ump, anisotropy, touchdown; {n} samples, "
          f"7 channels + 15 force channels in memory): {wall:.1f} s, file {size:.1f} MB")
    print(f"peak resident memory: {peak:.0f} MB (a `twin modes` process: {base:.0f} MB)")
    print(f"peak / goal (500 MB) = {peak / 500:.2f}")


if __name__ == "__main__":
    main()
