"""The time-domain evaluator, for ramps and for effects without a harmonic form.

The model is a MuJoCo run over the measurement's own speed and slip, its rotor following
the measured (keyphasor) angle, started in the steady state; each trial of a fit is a
run. The run's record covers every sample of the measurement (it runs a little past the
last one and is cut).

The rotor angle is aligned as the harmonic evaluator aligns it (twin.analysis.evaluator:
the same bounds, from what the keyphasor leaves open of the whole record, and the same
shifts: an angle at mid-record and a drift of omega): the run follows the measured angle
plus dtheta + domega (t - t_c), at the measured speed plus domega. The signals are
linearised in the shifts about a run, with the derivative by the angle taken from the
run itself (d y / d theta = (d y / d t) / omega for whatever turns with the rotor), so:

- ``sse`` is the squared error at the best alignment near the present one (a bounded
  least squares in the two shifts, no further run): a fit's trial sees the alignment
  fitted jointly with its parameters, as the harmonic evaluator's fits see it, without
  two more dimensions to search by runs (for a fit with linear amplitudes each trial is
  already 1 + 2n runs); ``n_shift`` is therefore 0;
- ``align`` makes the present alignment that best one, by runs: the linearised solution,
  run and confirmed, then a second step for what the linearisation leaves (the omega
  shift also changes the speed, which the derivative by the angle does not see: ~3% of
  its column). Three runs (four when the angle is free, with no keyphasor).
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.evaluator import Evaluator, added_effects, keyphasor_shift_bounds
from twin.analysis.signals import residual
from twin.core.profile import SpeedProfile
from twin.core.result import Result
from twin.sim.engine import Options, Simulation, SimulationError

KNOT_S = 0.005        # spacing of the profile's knots, s
FREE_ANGLE = 0.5      # rad: an angle bound beyond this is searched before it is linearised
TRUST_RAD = 0.1       # rad: the largest angle change a linearised step makes (1X to 0.5%)
ALIGN_STEPS = 2       # linearised steps of an align, each confirmed by a run
RUNS_KEPT = 2         # runs remembered (an align's last two), so asking again costs no run


def every_nth(meas: Result, n: int) -> Result:
    """Every n-th sample of ``meas`` (its mask too), from the first: the run then records at
    fs / n and integrates in the engine's own step, not one that divides 1 / fs."""
    meta = dict(meas.meta)
    if meas.mask is not None:
        meta["mask"] = meas.mask[::n]
    return Result(meas.t[::n], {k: v[::n] for k, v in meas.channels.items()}, meta, list(meas.events))


class TimeDomainEvaluator(Evaluator):
    kind = "mujoco"
    fast = False
    refine_starts = 1
    max_trials = 40

    def __init__(self, meas, settle: float = 0.5, window: float | None = None, every: int = 1):
        """The record ``meas``, or with ``window`` (s) its first stretch of that length;
        with ``every`` > 1 only every such sample of it (``every_nth``: a check of a record
        sampled faster than the engine needs). The alignment is that of the whole record
        (its bounds and its mid-record t_c), so a shift means the same on a stretch as on
        all of it, and as in the harmonic evaluator."""
        self.record = meas
        if window is None:
            self.meas = meas
        else:
            keep = (meas.t >= meas.t[0]) & (meas.t < meas.t[0] + window)
            self.meas = meas.slice(meas.t[0], meas.t[0] + window)
            if meas.mask is not None:
                self.meas.meta["mask"] = meas.mask[keep]
        if every > 1:
            self.meas = every_nth(self.meas, every)
        self.settle = settle
        mt = self.meas.displacements()
        self.measured_power = float(np.sum(residual(mt, np.zeros_like(mt), self.meas.mask) ** 2))
        self.tc = 0.5 * float(meas.t[0] + meas.t[-1])
        self.omega_measured = np.gradient(self.meas["theta"], self.meas.t)   # rad/s at the samples
        self._bounds = keyphasor_shift_bounds(meas)
        self.shift = (0.0, 0.0)
        self._runs = {}              # the last few runs' signals, by (machine, effects, shift)

    def profile(self) -> SpeedProfile:
        """The measured rotor angle, aligned, as the drive's reference: knots every 5 ms
        (or per sample for short records), speed from the keyphasor angle, slip from the
        record; held at its last acceleration two samples past the record's end, so the
        run records its last sample too."""
        m = self.meas
        dth, dw = self.shift_values()
        step = max(1, int(round(KNOT_S * m.fs)))
        idx = np.arange(0, len(m), step)
        if idx[-1] != len(m) - 1:
            idx = np.append(idx, len(m) - 1)
        t, w, slip = m.t[idx], self.omega_measured[idx] + dw, m["slip_hz"][idx]
        if len(t) > 1:
            past = 2.0 / m.fs
            alpha = (w[-1] - w[-2]) / (t[-1] - t[-2])
            t, w, slip = np.append(t, t[-1] + past), np.append(w, w[-1] + alpha * past), np.append(slip, slip[-1])
        prof = SpeedProfile.from_record(t, w * 30 / math.pi, slip, settle=self.settle)
        prof.shift_angle(float(m["theta"][0]) + dth + dw * (float(m.t[0]) - self.tc))
        return prof

    # the model and its error ----------------------------------------------------------
    def signals(self, machine, names) -> np.ndarray:
        """The run's probe readings (4, N) at the record's samples, every one of them."""
        key = (repr(machine.data), tuple(added_effects(names)), self.shift)
        if key in self._runs:
            return self._runs[key].copy()
        sim = Simulation(machine, added_effects(names), Options(fs=self.meas.fs, progress=False, record_forces=False))
        res = sim.run(self.profile(), t_record=0.0)
        n = len(self.meas)
        if len(res) < n:
            raise SimulationError(f"the run recorded {len(res)} of the record's {n} samples", res)
        y = res.displacements()[:, :n]
        self._runs[key] = y
        while len(self._runs) > RUNS_KEPT:
            del self._runs[next(iter(self._runs))]
        return y.copy()

    def sse(self, machine, names) -> np.ndarray:
        """Squared error per channel at the best alignment near the present one: the run's
        signals linearised in the shifts (``_linearised``), solved within the bounds, with
        no further run. A fit's trial thus sees the alignment fitted jointly with its
        parameters, as the harmonic evaluator's fits adjust it, without searching it by
        runs (``n_shift`` is 0); after ``align`` the present alignment is that best one.
        A trial that cannot run (it diverges or touches down) counts as a very bad fit
        (NRMSE 10), not as an error."""
        try:
            y = self.signals(machine, names)
        except SimulationError:
            return np.full(4, 100.0 * self.measured_power / 4)
        return np.sum(self._linearised(y)[1] ** 2, axis=1)

    # the rotor-angle alignment ----------------------------------------------------------
    def shift_bounds(self) -> tuple[float, float]:
        """Bounds on the angle at the record's middle (rad) and on omega (rad/s): what the
        keyphasor leaves open (twin.analysis.evaluator.keyphasor_shift_bounds)."""
        return self._bounds

    @property
    def n_shift(self) -> int:
        """0: a fit searches no shift by runs; every squared error is already the best over
        the alignment (``sse``)."""
        return 0

    def set_shift(self, x) -> None:
        """Align the model's rotor angle: x = (angle shift, omega shift) in units of
        ``shift_bounds``, each within [-1, 1]; the next run follows the shifted angle.
        An empty x (a fit's trial, or a fit's alignment: ``n_shift`` is 0) keeps it."""
        if len(x):
            self.shift = (float(x[0]), float(x[1]))

    def start_at(self, alignment: dict) -> None:
        """Align to ``alignment`` (another evaluator's, in physical units) within the bounds."""
        x = [alignment["angle_shift_rad"], alignment["omega_shift_rad_s"]]
        self.set_shift([float(np.clip(v / b, -1.0, 1.0)) if b > 0 else 0.0 for v, b in zip(x, self._bounds)])

    def shift_values(self) -> tuple[float, float]:
        """The present shifts in physical units: (angle at mid-record rad, omega rad/s)."""
        return self.shift[0] * self._bounds[0], self.shift[1] * self._bounds[1]

    def alignment(self) -> dict:
        dth, dw = self.shift_values()
        return {"angle_shift_rad": dth, "omega_shift_rad_s": dw}

    def align(self, machine, names) -> dict:
        """Fit the angle alignment alone, for this model: linearised about a run (a
        search of the angle first when the keyphasor leaves it free), then run at the
        solution; kept only if the run confirms it lowers the squared error."""
        try:
            y = self.signals(machine, names)
            if self._bounds[0] > FREE_ANGLE:
                self._search_angle(y)
                y = self.signals(machine, names)
            sse = self._sse_of(y)
            for _ in range(ALIGN_STEPS):
                before, sse_before = self.shift, sse
                self.set_shift(self._linearised(y)[0])
                if self.shift == before:
                    break
                y = self.signals(machine, names)
                sse = self._sse_of(y)
                if sse >= sse_before:       # the run does not confirm the step
                    self.set_shift(before)
                    break
        except SimulationError:
            pass
        return self.alignment()

    def _kept_demeaned(self, a: np.ndarray) -> np.ndarray:
        return residual(a, np.zeros_like(a), self.meas.mask)

    def _sse_of(self, y: np.ndarray) -> float:
        return float(np.sum(residual(self.meas.displacements(), y, self.meas.mask) ** 2))

    def _angle_derivative(self, y: np.ndarray) -> np.ndarray:
        """d y / d theta of the run's signals: their time derivative over the speed (exact
        for what turns with the rotor at the rotor's speed; the pull's lines, turning with
        the field, are off by f_slip / f, ~0.2%)."""
        w = self.omega_measured + self.shift_values()[1]
        return np.gradient(y, self.meas.t, axis=1) / w

    def _search_angle(self, y: np.ndarray) -> None:
        """With the angle free (no keyphasor): the angle shift that best fits the run
        turned by it, y cos d + (d y / d theta) sin d (exact for the 1X lines), on a grid."""
        m = self._kept_demeaned(self.meas.displacements())
        a, b = self._kept_demeaned(y), self._kept_demeaned(self._angle_derivative(y))
        d = np.linspace(-math.pi, math.pi, 721)
        maa, mbb, mab = np.sum(a * a), np.sum(b * b), np.sum(a * b)
        ma, mb = np.sum(m * a), np.sum(m * b)
        c, s = np.cos(d), np.sin(d)
        sse = -2 * (c * ma + s * mb) + c * c * maa + s * s * mbb + 2 * c * s * mab
        bound = self._bounds[0]
        turn = float(np.clip(self.shift_values()[0] + d[int(np.argmin(sse))], -bound, bound))
        self.set_shift((turn / bound, self.shift[1]))

    def _linearised(self, y: np.ndarray) -> tuple[tuple[float, float], np.ndarray]:
        """(the shifts, in units of the bounds and within [-1, 1], that minimise the squared
        error of the signals linearised about the run ``y`` at the present shift; the
        residual (4, N) there): y(theta + d(t)) = y + d(t) d y / d theta, with
        d(t) = dtheta + domega (t - t_c)."""
        from scipy.optimize import lsq_linear
        r = residual(self.meas.displacements(), y, self.meas.mask)
        use = [i for i, b in enumerate(self._bounds) if b > 0]
        if not use:
            return self.shift, r
        dy = self._angle_derivative(y)
        cols = [self._kept_demeaned(dy) * self._bounds[0],
                self._kept_demeaned(dy * (self.meas.t - self.tc)) * self._bounds[1]]
        J = np.column_stack([cols[i].ravel() for i in use])
        scale = np.sqrt(np.sum(J * J, axis=0))
        if not np.all(scale > 0):
            return self.shift, r
        x0 = np.array([self.shift[i] for i in use])
        # within the bounds, and within TRUST_RAD of angle anywhere in the record, where
        # the linearisation holds (the bounds are far inside it unless the angle is free)
        reach = (1.0, float(np.max(np.abs(self.meas.t - self.tc))))
        trust = np.array([TRUST_RAD / (reach[i] * self._bounds[i]) for i in use])
        lo, hi = np.maximum(-1 - x0, -trust), np.minimum(1 - x0, trust)
        step = lsq_linear(J / scale, r.ravel(), bounds=(lo * scale, hi * scale)).x / scale
        out = list(self.shift)
        for i, dx in zip(use, step):
            out[i] = float(np.clip(out[i] + dx, -1.0, 1.0))
            r = r - (out[i] - self.shift[i]) * cols[i]
        return (out[0], out[1]), r

    # linear parameters ---------------------------------------------------------------
    def normal_equations(self, model, names, n, step, turning: bool = False):
        """From the signals: the columns D_i = d y / d x_i by runs, each channel de-meaned;
        H_ij = sum D_i D_j, g_i = sum D_i (m - y0), over the kept samples."""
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
        r = residual(self.meas.displacements(), y0, self.meas.mask)
        D = [self._kept_demeaned(c) for c in cols]
        H = np.array([[np.sum(Di * Dj) for Dj in D] for Di in D])
        g = np.array([np.sum(Di * r) for Di in D])
        return H, g
