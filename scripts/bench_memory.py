"""Benchmark: peak memory of long simulations at 5 kHz with all channels and the per-effect
forces, beside a ``twin modes`` process (what importing twin costs), quiet and with one
other core busy. Goals: ``twin simulate --duration 600 --fs 5000`` under 300 MB, flat in
the duration.

- ``twin simulate --out`` as a command (it streams: each block with its coil currents and
  probe errors written as it comes, twin.io.stream);
- the engine streaming (``simulate(..., keep=False)``), each block written as it comes
  (the measurement format's CSV, gzip, no currents or probe errors): the engine's own share.

    python scripts/bench_memory.py [--durations 60,600]
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_busy import CLI, PEAK_KB, load_line, quiet_and_busy

STREAMED = """
import gzip, sys
from twin.analysis import measurement
from twin.core.machine import Machine
from twin.sim.engine import Options, simulate
out = gzip.open(sys.argv[2], "wb", compresslevel=6)
def write(block, i0, i1):
    for c in measurement.csv_chunks(block, t0=0.0, header=i0 == 0):
        out.write(c)
m = Machine.reference()
simulate(m, ["ump", "anisotropy", "touchdown"], rpm=2200, duration=float(sys.argv[1]), settle=1.0,
         options=Options(progress=False), on_block=write, keep=False)
out.close()
""" + PEAK_KB


def peak_mb(code, args) -> tuple[float, float]:
    """(peak resident MB, wall s) of a child process running ``code`` with ``args``."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True)
    return int(out.stderr.strip().splitlines()[-1]) / 1024, time.perf_counter() - t0


def measure(durations, d):
    rows = {"twin modes": peak_mb(CLI, ["modes"])}
    for T in durations:
        out = str(Path(d) / f"cli_{T:g}.csv.gz")
        rows[f"twin simulate --duration {T:g}"] = peak_mb(CLI, [
            "simulate", "--rpm", "2200", "--duration", f"{T:g}", "--fs", "5000", "--effects",
            "ump,anisotropy,touchdown", "--settle", "1", "--out", out])
        rows[f"engine streaming {T:g} s to a file"] = peak_mb(STREAMED, [f"{T:g}", str(Path(d) / f"s_{T:g}.csv.gz")])
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--durations", default="60,600", help="recorded seconds, comma-separated")
    a = ap.parse_args()
    durations = [float(x) for x in a.durations.split(",")]
    print(load_line())
    print("5 kHz, effects ump, anisotropy, touchdown: 7 channels and 15 force channels, 4 currents in the file")
    with tempfile.TemporaryDirectory() as d:
        quiet, busy = quiet_and_busy(lambda: measure(durations, d))
    base = quiet["twin modes"][0]
    print(f"{'':42s} {'peak MB':>8} {'wall s':>8} {'peak busy':>10} {'wall busy':>10} {'/ twin modes':>13}")
    for name, (peak, wall) in quiet.items():
        pb, wb = busy[name]
        print(f"{name:42s} {peak:8.0f} {wall:8.1f} {pb:10.0f} {wb:10.1f} {peak / base:13.2f}")
    long = max(durations)
    print(f"peak / goal (300 MB), {long:g} s: twin simulate {quiet[f'twin simulate --duration {long:g}'][0] / 300:.2f}, "
          f"engine streaming {quiet[f'engine streaming {long:g} s to a file'][0] / 300:.2f}")


if __name__ == "__main__":
    main()
