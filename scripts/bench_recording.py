"""Benchmark: saving a Rerun recording of a 32 s, 5 kHz compare, beside the same compare
without a recording, measured in one run.

    python scripts/bench_recording.py [--duration 32]
"""
import argparse
import tempfile
import time
from pathlib import Path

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
        t0 = time.perf_counter()
        comparison = compare(meas, ref, [])
        t_cmp = time.perf_counter() - t0
        t0 = time.perf_counter()
        recording.save_compare(meas, comparison, Path(d) / "c.rrd")
        t_rec = time.perf_counter() - t0
        size = (Path(d) / "c.rrd").stat().st_size
    print(f"record: {a.duration:g} s at 5 kHz ({len(meas)} samples x 4 channels)")
    print(f"compare without a recording: {t_cmp:6.2f} s")
    print(f"saving its recording:        {t_rec:6.2f} s   ({size / 1e6:.1f} MB)")
    print(f"recording / compare: {t_rec / t_cmp:.2f}")


if __name__ == "__main__":
    main()
