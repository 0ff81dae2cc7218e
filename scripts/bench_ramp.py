"""Benchmark: `twin diagnose` (ramps on quasi-steady windows, the default) on spin-downs and
spin-ups through the reference machine's critical speeds (3056, 3010 and 2000 rpm), at
2-20 kHz and 50-300 rpm/s, with one or two hidden effects. The records are the independent
plant's (tests/plant.py, which shares no code with the twin), 0.3 um of probe noise and
offsets up to 5 um, written as CSV. Each row is diagnosed (read + diagnose) quiet and again
beside one busy core (scripts/bench_busy.py); the table gives both wall times, each over
the record's length, and the quiet run's CPU time. Each row's noise is seeded with its row
number; all rows run in one process, so the first also pays the imports. Goal (issue 26,
part 1): <= 0.25x the record's length beside the busy core, the verdict naming exactly the
hidden effects.

    python scripts/bench_ramp.py [--rows 1,3] [--no-busy]
"""
import argparse
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench_busy import load_line, one_core_busy
from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose
from twin.core.machine import Machine
from twin.core.units import RPM

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import plant  # noqa: E402

ANISOTROPY = {"delta1": 0.08, "delta2": -0.04}
PULL = {"scale": 1.3, "field_angle": 1.0}
GOAL = 0.25


@dataclass(frozen=True)
class Ramp:
    rpm_from: float
    rpm_to: float
    rate: float                   # rpm/s
    fs: float                     # Hz
    hidden: dict = field(default_factory=lambda: {"anisotropy": ANISOTROPY})

    @property
    def duration(self) -> float:
        return abs(self.rpm_to - self.rpm_from) / self.rate

    @property
    def label(self) -> str:
        return f"{self.rpm_from:.0f}->{self.rpm_to:.0f}"


ROWS = [
    Ramp(3600, 1600, 100, 5000),
    Ramp(1600, 3600, 100, 5000),
    Ramp(3600, 1600, 300, 5000),
    Ramp(1600, 3600, 300, 20000),
    Ramp(3600, 1600, 50, 2000),
    Ramp(3600, 1600, 100, 2000),
    Ramp(3600, 1600, 100, 20000),
    Ramp(3600, 1600, 100, 5000, {"anisotropy": ANISOTROPY, "ump": PULL}),
]


def plant_effects(hidden: dict, slip_hz: float) -> dict:
    """The plant's arguments for the twin's effects: anisotropy as each bearing's gain split,
    the pull as k_m times its scale at its field angle."""
    kw = {}
    if "anisotropy" in hidden:
        d1, d2 = hidden["anisotropy"]["delta1"], hidden["anisotropy"]["delta2"]
        kw["gain_factors"] = (1 - d1, 1 + d1, 1 - d2, 1 + d2)
    if "ump" in hidden:
        kw.update(k_pull=hidden["ump"]["scale"] * plant.K_M, field_angle=hidden["ump"]["field_angle"],
                  slip_hz=slip_hz)
    return kw


def write_ramp(path, ramp: Ramp, seed: int) -> None:
    w0, alpha = ramp.rpm_from * RPM, math.copysign(ramp.rate, ramp.rpm_to - ramp.rpm_from) * RPM
    slip = plant.slip_at(0.5 * (ramp.rpm_from + ramp.rpm_to))
    theta = lambda t: w0 * t + 0.5 * alpha * t * t
    omega = lambda t: w0 + alpha * t
    readings = plant.record(ramp.fs, ramp.duration, theta, omega, lambda t: np.full_like(t, alpha), settle=2.0,
                            **plant_effects(ramp.hidden, slip))
    rng = np.random.default_rng(seed)
    readings = readings + 0.3e-6 * rng.standard_normal(readings.shape) + rng.uniform(-5e-6, 5e-6, (4, 1))
    n = readings.shape[1]
    t = np.arange(n) / ramp.fs
    plant.write_csv(path, t, readings, omega(t) / RPM, np.full(n, slip), plant.keyphasor(theta(t)))


def timed_diagnosis(path, machine):
    """(wall time, CPU time, the diagnosis) of reading and diagnosing the record at ``path``."""
    t0, c0 = time.perf_counter(), time.process_time()
    d = diagnose(measurement.read(path, machine), machine, [])
    return time.perf_counter() - t0, time.process_time() - c0, d


def fitted_line(d) -> str:
    parts = []
    for name, values in d.fitted.items():
        if name in d.verdict:
            parts.append(name + " " + " ".join(f"{k} {v:.4g}" for k, v in values.items()))
    return "; ".join(parts)


def header() -> str:
    return ("| ramp, rpm | rpm/s | kHz | hidden | record, s | quiet, s | x | CPU, s | busy, s | x | verdict | right |\n"
            "| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |")


def table_row(ramp: Ramp, quiet: float, cpu: float, busy, d) -> str:
    right = "yes" if sorted(d.verdict) == sorted(ramp.hidden) else "NO"
    busy_cells = f"{busy:.1f} | {busy / ramp.duration:.2f}" if busy is not None else "- | -"
    return (f"| {ramp.label} | {ramp.rate:g} | {ramp.fs / 1000:g} | {' + '.join(ramp.hidden)} | {ramp.duration:.1f} "
            f"| {quiet:.1f} | {quiet / ramp.duration:.2f} | {cpu:.1f} | {busy_cells} | {', '.join(d.verdict) or '-'} | {right} |")


def measure_row(ramp: Ramp, machine, seed: int, busy: bool):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ramp.csv"
        write_ramp(path, ramp, seed)
        quiet, cpu, d = timed_diagnosis(path, machine)
        t_busy = None
        if busy:
            with one_core_busy():
                t_busy, _, _ = timed_diagnosis(path, machine)
    return quiet, cpu, t_busy, d


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", help="comma-separated row numbers (1 = the first), default all")
    ap.add_argument("--no-busy", action="store_true", help="skip the runs beside a busy core")
    a = ap.parse_args()
    chosen = [int(i) for i in a.rows.split(",")] if a.rows else range(1, len(ROWS) + 1)
    machine = Machine.reference()
    print(load_line())
    lines, fits = [header()], []
    for i in chosen:
        quiet, cpu, busy, d = measure_row(ROWS[i - 1], machine, seed=i, busy=not a.no_busy)
        lines.append(table_row(ROWS[i - 1], quiet, cpu, busy, d))
        fits.append(f"row {i}: {fitted_line(d)}; NRMSE {d.nrmse_after:.4f} (floor {d.noise_floor_nrmse:.4f})")
        print(lines[-1], flush=True)
    print(f"\nhidden: anisotropy {ANISOTROPY}, ump {PULL}; goal <= {GOAL}x beside one busy core")
    print("\n".join(lines))
    print("\n".join(fits))
    print(load_line())


if __name__ == "__main__":
    main()
