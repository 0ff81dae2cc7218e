"""Slip of the induction motor from the machine's slip table (paper T5).

Inside the table: linear interpolation of the mid value (min + max)/2 over speed.
Outside it: slip is proportional to the load torque, and the drag torque of the
spindle (windage) grows as speed squared, so f_slip = f_edge (n / n_edge)^2 from the
nearest end row. At 2200 rpm this gives 0.068 (2200/2304)^2 = 0.0620 Hz.
"""
from __future__ import annotations

import numpy as np


def slip_hz(machine, speed_rpm):
    """Slip frequency (field minus shaft frequency), Hz, at shaft speed(s) speed_rpm."""
    s = machine["slip"]
    n = np.asarray(s["speed_rpm"])
    f = 0.5 * (np.asarray(s["min_hz"]) + np.asarray(s["max_hz"]))
    r = np.abs(np.asarray(speed_rpm, float))
    out = np.interp(r, n, f)
    out = np.where(r < n[0], f[0] * (r / n[0]) ** 2, out)
    out = np.where(r > n[-1], f[-1] * (r / n[-1]) ** 2, out)
    return float(out) if np.ndim(out) == 0 else out
