"""Benchmark: saving a Rerun recording of a 32 s, 5 kHz compare, beside the same compare
without a recording, measured in one run, quiet and with one other core busy.

    python scripts/bench_recording.py [--duration 32]
"""
import argparse
import tempfile
import time
from pathlib import Path

from bench_busy import load_line, quiet_and_busy
from twin.analysis import measurement
from twin.io import recording
from twin.sim.sensors import add_sensor_errors
from twin.analysis.compare import compare
from twin.sim.engine import Options, simulate
from twin.core.machine import Machine


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=32.0)
    a = ap.parse_args()
    ref = Machine.reference()
    hidden = ref.with_effects({"ump": {"scale": 1.3}})
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "m.csv.gz"
        res = simulate(hidden, ["ump"], rpm=2304, duration=a.duration, settle=1.0, options=Options(progress=False))
        measurement.write(add_sensor_errors(res, 0.3, 5.0, 1), p)
        meas = measurement.read(p, ref)

        def measure():
            t0 = time.perf_counter()
            comparison = compare(meas, ref, [])
            t_cmp = time.perf_counter() - t0
            t0 = time.perf_counter()
            recording.save_compare(meas, comparison, Path(d) / "c.rrd")
            return t_cmp, time.perf_counter() - t0
        print(load_line())
        (t_cmp, t_rec), (b_cmp, b_rec) = quiet_and_busy(measure)
        size = (Path(d) / "c.rrd").stat().st_size
    print(f"record: {a.duration:g} s at 5 kHz ({len(meas)} samples x 4 channels)")
    print(f"{'':30s} {'quiet':>8} {'busy':>8}")
    print(f"{'compare without a recording':30s} {t_cmp:7.2f}s {b_cmp:7.2f}s")
    print(f"{'saving its recording':30s} {t_rec:7.2f}s {b_rec:7.2f}s   ({size / 1e6:.1f} MB)")
    print(f"recording / compare: {t_rec / t_cmp:.2f} quiet, {b_rec / b_cmp:.2f} busy")


if __name__ == "__main__":
    main()
