"""Benchmark: `twin diagnose` on a 32 s record at 5 kHz, beside one plain simulation of
the same record, measured in one run, then again with one other core busy (a spinning
process). Goals: diagnosis under 60 s of wall time, and faster than the record lasts
(ratio to record length <= 0.5), quiet or busy.

    python scripts/bench_diagnose.py [--duration 32]
"""
import argparse
import tempfile
import time
from pathlib import Path

from bench_busy import load_line, one_core_busy
from twin.analysis import measurement
from twin.sim.sensors import add_sensor_errors
from twin.analysis.diagnosis import diagnose
from twin.sim.engine import Options, simulate
from twin.core.machine import Machine


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=32.0)
    ap.add_argument("--rpm", type=float, default=2304.0)
    a = ap.parse_args()
    print(load_line())
    ref = Machine.reference()
    hidden = ref.with_effects({"ump": {"scale": 1.3, "field_angle": 2.1}})
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.csv.gz"
        t0 = time.perf_counter()
        res = simulate(hidden, ["ump"], rpm=a.rpm, duration=a.duration, settle=3.0, options=Options(progress=False))
        t_sim = time.perf_counter() - t0
        measurement.write(add_sensor_errors(res, 0.3, 5.0, 1), path)
        t0 = time.perf_counter()
        meas = measurement.read(path, ref)
        diagnosis = diagnose(meas, ref, [])
        t_diag = time.perf_counter() - t0
        with one_core_busy():
            t0 = time.perf_counter()
            diagnose(measurement.read(path, ref), ref, [])
            t_busy = time.perf_counter() - t0
    print(f"record: {a.duration:g} s at 5 kHz, {a.rpm:g} rpm, hidden ump (scale 1.3)")
    print(f"verdict: {diagnosis.verdict}, NRMSE {diagnosis.nrmse:.4f} -> {diagnosis.nrmse_after:.4f} "
          f"(noise floor {diagnosis.noise_floor_nrmse:.4f})")
    print(f"plain simulation of the record (incl. 3 s settle): {t_sim:7.2f} s")
    print(f"twin diagnose (read + fit all candidates):        {t_diag:7.2f} s   (goal < 60 s)")
    print(f"diagnose / simulation:    {t_diag / t_sim:.3f}")
    print(f"diagnose / record length: {t_diag / a.duration:.3f}   (goal <= 0.5)")
    print(f"with one other core busy: {t_busy:7.2f} s, / record length {t_busy / a.duration:.3f}, "
          f"busy / quiet {t_busy / t_diag:.2f}")


if __name__ == "__main__":
    main()
