"""The time-domain evaluator, for ramps and for effects without a harmonic form.

The model is a MuJoCo run over the measurement's own speed and slip, its rotor following
the measured (keyphasor) angle, started in the steady state. It follows the measured
angle exactly, so it has no alignment to fit; each trial of a fit is a run.
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.evaluator import Evaluator, added_effects
from twin.analysis.signals import nrmse, residual
from twin.core.profile import SpeedProfile
from twin.sim.engine import Options, Simulation, SimulationError


def _demean(a: np.ndarray) -> np.ndarray:
    return a - a.mean(axis=-1, keepdims=True)


class TimeDomainEvaluator(Evaluator):
    kind = "mujoco"
    fast = False
    refine_starts = 1
    max_trials = 40

    def __init__(self, meas, settle: float = 0.5, window: float | None = None):
        """The record ``meas``, or with ``window`` (s) its first stretch of that length."""
        self.meas = meas if window is None else meas.slice(meas.t[0], meas.t[0] + window)
        self.settle = settle
        mt = self.meas.displacements()
        self.measured_power = float(np.sum(residual(mt, np.zeros_like(mt), self.meas.mask) ** 2))

    def profile(self) -> SpeedProfile:
        """The measured rotor angle as the drive's reference: knots every 5 ms (or per
        sample for short records), speed from the keyphasor angle, slip from the record."""
        m = self.meas
        step = max(1, int(round(0.005 * m.fs)))
        idx = np.arange(0, len(m), step)
        if idx[-1] != len(m) - 1:
            idx = np.append(idx, len(m) - 1)
        t, th = m.t[idx], m["theta"][idx]
        w = np.gradient(m["theta"], m.t)[idx]
        prof = SpeedProfile.from_record(t, w * 30 / math.pi, m["slip_hz"][idx], settle=self.settle)
        prof.shift_angle(float(th[0]))
        return prof

    # the model and its error ----------------------------------------------------------
    def signals(self, machine, names) -> np.ndarray:
        sim = Simulation(machine, added_effects(names), Options(fs=self.meas.fs, progress=False, record_forces=False))
        res = sim.run(self.profile(), t_record=0.0)
        n = min(len(res), len(self.meas))
        out = np.zeros((4, len(self.meas)))
        out[:, :n] = res.displacements()[:, :n]
        return out

    def nrmse(self, machine, names) -> float:
        return nrmse(self.meas.displacements(), self.signals(machine, names), self.meas.mask)

    def sse(self, machine, names) -> np.ndarray:
        """Squared error per channel; a trial that cannot run (it diverges or touches
        down) counts as a very bad fit (NRMSE 10), not as an error."""
        try:
            y = self.signals(machine, names)
        except SimulationError:
            return np.full(4, 100.0 * self.measured_power / 4)
        d = residual(self.meas.displacements(), y, self.meas.mask)
        return np.sum(d ** 2, axis=1)

    # no alignment: the run follows the measured angle ---------------------------------
    def shift_bounds(self) -> tuple[()]:
        return ()

    def set_shift(self, x) -> None:
        if len(x):
            raise ValueError("a time-domain model has no alignment to shift")

    def align(self, machine, names) -> None:
        return None

    def alignment(self) -> None:
        return None

    # linear parameters ---------------------------------------------------------------
    def normal_equations(self, model, names, n, step):
        """From the signals: the columns D_i = d y / d x_i by runs, each channel de-meaned;
        H_ij = sum D_i D_j, g_i = sum D_i (m - y0)."""
        zero = np.zeros(n)
        try:
            y0 = self.signals(model(zero), names)
        except SimulationError:
            return None
        cols = []
        for k in range(n):
            x = zero.copy()
            x[k] = step
            cols.append((self.signals(model(x), names) - y0) / step)
        r = _demean(self.meas.displacements()) - _demean(y0)
        D = [_demean(c) for c in cols]
        H = np.array([[np.sum(Di * Dj) for Dj in D] for Di in D])
        g = np.array([np.sum(Di * r) for Di in D])
        return H, g
