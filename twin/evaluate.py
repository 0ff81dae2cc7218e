"""Models held against one measurement: their signals and their error.

Two evaluators with one interface:
- ``HarmonicEvaluator`` for a steady record: the model is the harmonic steady state
  (twin.harmonic), a sum of lines at fixed frequencies nu_n that depend only on the
  operating point. The squared error of any parameter set follows from the record's
  projections on those lines and their Gram matrix, both computed once, so a fit's
  trial costs milliseconds, not a simulation.
- ``TimeDomainEvaluator`` for ramps and for effects without a harmonic form: a MuJoCo
  run over the measurement's own speed and slip, its rotor following the measured
  (keyphasor) angle, started in the steady state.
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis import nrmse
from twin.effects import build_effects
from twin.harmonic import M_DEFAULT, SteadyState



def has_harmonic_form(names) -> bool:
    from twin.effects import lookup
    return all(lookup(n).harmonic for n in names)


def is_steady(meas, tol: float = 2e-3) -> bool:
    sp = meas["speed_rpm"]
    return float(np.ptp(sp)) <= tol * float(np.mean(sp))


def operating_point(meas) -> tuple[float, float, float]:
    """(omega rad/s, theta0 rad, slip Hz) of a steady record: a line fitted to theta(t)."""
    w, th0 = np.polyfit(meas.t, meas["theta"], 1)
    return float(w), float(th0), float(np.mean(meas["slip_hz"]))


def _active(names):
    return [n for n in names if n not in ("amb", "unbalance", "touchdown")]


class HarmonicEvaluator:
    kind = "harmonic"

    def __init__(self, meas, M: int = M_DEFAULT):
        self.meas = meas
        self.omega, self.theta0, self.slip = operating_point(meas)
        self.M = M
        Omega = self.omega + math.pi * self.slip
        self.nodes = [(s * k, m) for k in (1, 2, 3) for s in (1, -1) for m in range(-M, M + 1)]
        self.index = {n: i for i, n in enumerate(self.nodes)}
        self.nu = np.array([k * self.omega + 2 * m * Omega for k, m in self.nodes])
        mt = meas.displacements()
        mt = mt - mt.mean(axis=1, keepdims=True)
        self.m2 = np.sum(mt ** 2, axis=1)
        self.mm = float(self.m2.sum())
        t = meas.t
        self.B = np.zeros((len(self.nodes), 4), complex)   # E^H m
        for a in range(0, len(t), 20000):
            E = np.exp(1j * np.outer(t[a:a + 20000], self.nu))
            self.B += E.conj().T @ mt[:, a:a + 20000].T
        self.G = self._gram(t)

    def _gram(self, t):
        """G = E~^H E~ of the de-meaned line basis, in closed form (geometric series)."""
        N, h, t0 = len(t), float(np.median(np.diff(t))), float(t[0])

        def S(d):
            d = np.asarray(d, float)
            q = np.exp(1j * d * h)
            num = 1 - np.exp(1j * d * h * N)
            den = 1 - q
            small = np.abs(den) < 1e-12
            out = np.where(small, N + 0j, num / np.where(small, 1, den))
            return np.exp(1j * d * t0) * out

        D = self.nu[None, :] - self.nu[:, None]
        Sn = S(self.nu)
        return S(D) - np.outer(Sn.conj(), Sn) / N

    def steady_state(self, machine, names) -> SteadyState:
        eff = build_effects(machine, _active(names))
        return SteadyState(machine, eff, self.omega, self.slip, self.theta0, self.M)

    def coefficients(self, ss: SteadyState) -> np.ndarray:
        Y = np.zeros((len(self.nodes), 4), complex)
        for i, n in enumerate(ss.nodes):
            Y[self.index[n]] += ss.Y[i]
        return Y

    def sse(self, machine, names) -> np.ndarray:
        """Squared error of each channel, m^2 s (summed over samples)."""
        return self.sse_of(self.coefficients(self.steady_state(machine, names)))

    def sse_of(self, Y: np.ndarray) -> np.ndarray:
        cross = np.real(np.sum(self.B.conj() * Y, axis=0))
        quad = np.real(np.einsum("ac,ab,bc->c", Y.conj(), self.G, Y))
        return self.m2 - 2 * cross + quad

    def nrmse(self, machine, names) -> float:
        return float(math.sqrt(max(self.sse(machine, names).sum(), 0.0) / self.mm))

    def signals(self, machine, names) -> np.ndarray:
        return self.steady_state(machine, names).readings(self.meas.t)

    def supports(self, names) -> bool:
        return has_harmonic_form(names)


class TimeDomainEvaluator:
    kind = "mujoco"

    def __init__(self, meas, settle: float = 0.5, window: float | None = None):
        self.meas = meas if window is None else meas.slice(meas.t[0], meas.t[0] + window)
        self.settle = settle
        mt = self.meas.displacements()
        self.mm = float(np.sum((mt - mt.mean(axis=1, keepdims=True)) ** 2))

    def profile(self):
        """The measured rotor angle as the drive's reference: knots every 5 ms (or per
        sample for short records), speed from the keyphasor angle, slip from the record."""
        from twin.profile import SpeedProfile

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

    def signals(self, machine, names) -> np.ndarray:
        from twin.engine import Options, Simulation

        sim = Simulation(machine, _active(names), Options(fs=self.meas.fs, progress=False, record_forces=False))
        res = sim.run(self.profile(), t_record=0.0)
        n = min(len(res), len(self.meas))
        out = np.zeros((4, len(self.meas)))
        out[:, :n] = res.displacements()[:, :n]
        return out

    def nrmse(self, machine, names) -> float:
        return nrmse(self.meas.displacements(), self.signals(machine, names))

    def sse(self, machine, names) -> np.ndarray:
        y = self.signals(machine, names)
        m = self.meas.displacements()
        d = (m - m.mean(1, keepdims=True)) - (y - y.mean(1, keepdims=True))
        return np.sum(d ** 2, axis=1)

    def supports(self, names) -> bool:
        return True


def evaluator_for(meas, names=(), engine: str = "auto"):
    """The fastest evaluator that is right for this record and these effects."""
    if engine == "mujoco":
        return TimeDomainEvaluator(meas)
    if engine == "harmonic":
        if not is_steady(meas):
            raise ValueError("the harmonic model needs a steady-speed record; use the MuJoCo engine for ramps")
        return HarmonicEvaluator(meas)
    if is_steady(meas) and has_harmonic_form(names):
        return HarmonicEvaluator(meas)
    return TimeDomainEvaluator(meas)
