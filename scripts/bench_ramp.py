"""Benchmark: `twin diagnose` (ramps on quasi-steady windows, the default) on a 20 s, 5 kHz spin-down, beside the same
diagnosis of a steady record of the same length, measured in one run, then again with one
other core busy (a spinning process). Goal (issue "Many speeds at once"): the spin-down
diagnosed in <= 0.25x its length.

    python scripts/bench_ramp.py [--duration 20] [--from 3000] [--to 1500] [--no-busy]
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose
from twin.core.machine import Machine
from twin.sim.engine import Options, simulate
from twin.sim.sensors import add_sensor_errors

HIDDEN = {"anisotropy": {"delta1": 0.08, "delta2": -0.04}}


def record(path, machine, duration, rpm, rpm_end=None):
    res = simulate(machine, ["anisotropy"], rpm=rpm, rpm_end=rpm_end, duration=duration, settle=2.0,
                   options=Options(progress=False))
    measurement.write(add_sensor_errors(res, 0.3, 5.0, 1), path)


def timed(path, ref, **kw):
    t0 = time.perf_counter()
    d = diagnose(measurement.read(path, ref), ref, [], **kw)
    return time.perf_counter() - t0, d


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--from", dest="rpm_from", type=float, default=3000.0)
    ap.add_argument("--to", dest="rpm_to", type=float, default=1500.0)
    ap.add_argument("--no-busy", action="store_true", help="skip the run beside a busy core")
    a = ap.parse_args()
    ref = Machine.reference()
    hidden = ref.with_effects(HIDDEN)
    with tempfile.TemporaryDirectory() as d:
        ramp, steady = Path(d) / "ramp.csv.gz", Path(d) / "steady.csv.gz"
        record(ramp, hidden, a.duration, a.rpm_from, a.rpm_to)
        record(steady, hidden, a.duration, 0.5 * (a.rpm_from + a.rpm_to))
        t_ramp, d_ramp = timed(ramp, ref, ramp_windows=True)
        t_steady, d_steady = timed(steady, ref)
        busy_ramp = busy_steady = None
        if not a.no_busy:
            busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                busy_ramp, _ = timed(ramp, ref, ramp_windows=True)
                busy_steady, _ = timed(steady, ref)
            finally:
                busy.kill()
                busy.wait()
    print(f"records: {a.duration:g} s at 5 kHz, hidden anisotropy {HIDDEN['anisotropy']}")
    for name, t, dg in (("spin-down", t_ramp, d_ramp), ("steady", t_steady, d_steady)):
        print(f"{name:<10} {dg.engine:<17} verdict {dg.verdict} {dg.fitted.get('anisotropy')}, NRMSE "
              f"{dg.nrmse_after:.4f} (floor {dg.noise_floor_nrmse:.4f})"
              + (f", by runs {dg.nrmse_by_runs:.4f}" if dg.nrmse_by_runs is not None else ""))
        print(f"{'':<10} {t:7.1f} s, / record length {t / a.duration:.3f}   (goal <= 0.25)")
    print(f"spin-down / steady, side by side: {t_ramp / t_steady:.2f}")
    if busy_ramp is not None:
        print(f"with one other core busy: spin-down {busy_ramp:.1f} s ({busy_ramp / a.duration:.3f} of the record), "
              f"steady {busy_steady:.1f} s ({busy_steady / a.duration:.3f}); busy / quiet {busy_ramp / t_ramp:.2f}")


if __name__ == "__main__":
    main()
