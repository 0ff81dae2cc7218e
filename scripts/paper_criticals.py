"""Calibrate the reference machine's anisotropy to the paper's spin-down critical speeds
(1850 and 2200 rpm, then 2980 and 3200 rpm; the lower speed of each pair on the softer
axis), run the twin's own spin-down with the fitted values, and print as JSON the fitted
parameters and the critical speeds the twin's Bode analysis finds for x and y.

    python scripts/paper_criticals.py [--rate 200]

The calibration matches the linear model's steady-state Bode peaks at the plane-1 probes
(x1 softer for delta > 0); the check is a full MuJoCo spin-down 3600 -> 1600 rpm through
the speed-controlled drive, analysed by twin.analysis.bode exactly as a measurement would be.
"""
import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from twin.analysis import measurement
from twin.analysis.bode import bode, linear_bode_peaks
from twin.effects import build_effects
from twin.sim.engine import Options, simulate
from twin.core.machine import Machine


def pairs(machine):
    lo1, hi1, lo2, hi2 = machine["measured"]["spin_down_critical_rpm"]
    return (lo1, lo2), (hi1, hi2)      # softer axis, stiffer axis


def model_peaks(machine, d1, d2):
    m = machine.with_effects({"anisotropy": {"delta1": d1, "delta2": d2}})
    eff = build_effects(m, ["anisotropy"])
    return linear_bode_peaks(m, eff, "x1"), linear_bode_peaks(m, eff, "y1")


def misfit(machine, x):
    soft, stiff = pairs(machine)
    px, py = model_peaks(machine, *x)
    if len(px) < 2 or len(py) < 2:
        return 10.0
    err = [np.log(px[0] / soft[0]), np.log(px[-1] / soft[1]), np.log(py[0] / stiff[0]), np.log(py[-1] / stiff[1])]
    return float(np.sum(np.square(err)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=200.0, help="spin-down rate, rpm/s")
    a = ap.parse_args()
    ref = Machine.reference()
    best = min((minimize(lambda x: misfit(ref, x), x0, method="Nelder-Mead",
                         options={"xatol": 1e-4, "fatol": 1e-10, "maxfev": 200})
                for x0 in ([0.08, 0.08], [0.12, 0.04], [0.04, 0.12])), key=lambda r: r.fun)
    d1, d2 = (float(v) for v in best.x)
    fitted = ref.with_effects({"anisotropy": {"delta1": d1, "delta2": d2}})
    res = simulate(fitted, ["anisotropy"], rpm=3600, rpm_end=1600, duration=2000 / a.rate, settle=1.0,
                   options=Options(drive="speed", progress=False))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "spin_down.csv.gz"
        measurement.write(res, p)
        rep = bode(measurement.read(p, ref))
    crit = rep.critical_speeds_rpm
    soft, stiff = pairs(ref)
    twin_pairs = {"x (softer)": crit["x1"], "y (stiffer)": crit["y1"]}
    errors = [100 * (t / p - 1) for t, p in zip(crit["x1"] + crit["y1"], list(soft) + list(stiff))]
    print(json.dumps({
        "fitted": {"anisotropy": {"delta1": d1, "delta2": d2}},
        "paper_rpm": {"x (softer)": list(soft), "y (stiffer)": list(stiff)},
        "linear_model_bode_peaks_rpm": dict(zip(("x1", "y1"), model_peaks(ref, d1, d2))),
        "twin_spin_down_critical_rpm": twin_pairs,
        "errors_percent": [round(e, 2) for e in errors],
        "within_3_percent": bool(len(errors) == 4 and max(abs(e) for e in errors) <= 3.0),
        "spin_down": f"3600 -> 1600 rpm at {a.rate:g} rpm/s, speed-controlled drive",
    }, indent=1))


if __name__ == "__main__":
    main()
