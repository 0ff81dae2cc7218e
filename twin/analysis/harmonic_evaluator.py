"""The harmonic evaluator, for a steady record.

The model is the harmonic steady state (twin.linear.harmonic), a sum of lines at fixed
frequencies nu_n that depend only on the operating point. The squared error of any
parameter set follows from the record's projections B = E^H m on those lines and their
Gram matrix G, both computed once, so a fit's trial costs milliseconds, not a simulation:
SSE(Y) = |m|^2 - 2 Re(B^H Y) + Y^H G Y for line coefficients Y.

The rotor angle comes from the keyphasor; what the pulses leave open of it (an angle and
a drift of omega at mid-record) is the alignment, fitted with the model.
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.evaluator import Evaluator, added_effects
from twin.effects import build_effects
from twin.linear.harmonic import M_DEFAULT, SteadyState

CHUNK = 20000     # samples per block of the projections


def operating_point(meas) -> tuple[float, float, float]:
    """(omega rad/s, theta0 rad, slip Hz) of a steady record: a line fitted to theta(t)."""
    w, th0 = np.polyfit(meas.t, meas["theta"], 1)
    return float(w), float(th0), float(np.mean(meas["slip_hz"]))


def coverage_gap(pulse_idx, theta0, omega, t0, h) -> float:
    """Largest gap (in samples, 0..1) between the sub-sample phases at which the pulses
    sample the crossings. The period in samples P is known to about 1/revolutions; the
    phases {c + k P} cover the sample grid in steps of 1/q, with q the smallest
    denominator of a fraction within that tolerance of P's fractional part."""
    if len(pulse_idx) < 3:
        return 1.0
    k = np.round((theta0 + omega * (t0 + h * pulse_idx)) / (2 * np.pi))
    n_rev = float(k[-1] - k[0])
    if n_rev < 2:
        return 1.0
    P = (pulse_idx[-1] - pulse_idx[0]) / n_rev
    tol = 1.5 / n_rev
    phi = P % 1.0
    for q in range(1, int(n_rev) + 1):
        if abs(q * phi - round(q * phi)) <= q * tol:
            return 1.0 / q
    return 1.0 / n_rev


class HarmonicEvaluator(Evaluator):
    kind = "harmonic"
    fast = True
    refine_starts = 2
    max_trials = 600

    def __init__(self, meas, M: int = M_DEFAULT):
        self.meas = meas
        self.omega, self.theta0, self.slip = operating_point(meas)
        self.omega_kp, self.theta0_kp = self.omega, self.theta0
        self.M = M
        self.nodes = [(s * k, m) for k in (1, 2, 3) for s in (1, -1) for m in range(-M, M + 1)]
        self.index = {n: i for i, n in enumerate(self.nodes)}
        self.order = np.array([k + 2 * m for k, m in self.nodes], float)   # d nu / d omega
        self.mask = meas.mask        # samples kept (False: a masked dropout)
        w = np.ones(len(meas)) if self.mask is None else self.mask.astype(float)
        self.weights = w
        measured = meas.displacements()
        self.measured = (measured - (measured * w).sum(axis=1, keepdims=True) / w.sum()) * w   # de-meaned, kept
        self.measured_power_channels = np.sum(self.measured ** 2, axis=1)
        self.measured_power = float(self.measured_power_channels.sum())
        t = meas.t
        self.tc = 0.5 * (t[0] + t[-1])
        self.h = float(np.median(np.diff(t)))
        self.shift = (0.0, 0.0)
        self._bounds = None
        self._G_masked = None
        self._project(self.omega, expansions=True)

    # the projections ------------------------------------------------------------------
    def _nu(self, omega):
        Omega = omega + math.pi * self.slip
        return np.array([k * omega + 2 * m * Omega for k, m in self.nodes])

    def _project(self, omega, expansions=False):
        """B = E^H m at spin omega; with ``expansions`` also the terms of B's expansion in
        a small change of omega (t - t_c)^1, ^2, so that aligning costs no new projections."""
        self.nu = self._nu(omega)
        t, measured = self.meas.t, self.measured
        B = np.zeros((len(self.nodes), 4), complex)
        B1, B2 = np.zeros_like(B), np.zeros_like(B)
        for a in range(0, len(t), CHUNK):
            tt = t[a:a + CHUNK]
            E = np.exp(-1j * np.outer(tt, self.nu))
            block = measured[:, a:a + CHUNK].T
            B += E.T @ block
            if expansions:
                dt = (tt - self.tc)[:, None]
                B1 += (E * dt).T @ block
                B2 += (E * dt * dt).T @ block
        self.B = B
        if expansions:
            self._B0, self._B1, self._B2, self._omega0 = B, B1, B2, omega
        self.G = self._gram(t)

    def _shift(self, d_omega):
        """Projections at omega0 + d_omega by the expansion (exp(-j dnu (t - t_c)) to 2nd order)."""
        dnu = self.order[:, None] * d_omega
        ph = np.exp(-1j * dnu * self.tc)
        return ph * (self._B0 - 1j * dnu * self._B1 - 0.5 * dnu ** 2 * self._B2)

    def _gram(self, t):
        """G = E~^H E~ of the de-meaned line basis: in closed form (geometric series), or,
        with masked samples, summed over the kept ones (once: the basis then stays put)."""
        if self.mask is not None:
            if self._G_masked is None:
                w = self.weights
                G = np.zeros((len(self.nu), len(self.nu)), complex)
                mu = np.zeros(len(self.nu), complex)
                for a in range(0, len(t), CHUNK):
                    E = np.exp(1j * np.outer(t[a:a + CHUNK], self.nu)) * w[a:a + CHUNK, None]
                    G += E.conj().T @ E
                    mu += E.sum(axis=0)
                n = w.sum()
                self._G_masked = G - np.outer(mu.conj(), mu) / n
            return self._G_masked
        N, h, t0 = len(t), self.h, float(t[0])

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

    # the rotor-angle alignment ----------------------------------------------------------
    def shift_bounds(self) -> tuple[float, float]:
        """What the keyphasor cannot tell: bounds on the angle at mid-record (rad) and on
        omega (rad/s), from the pulses themselves. Their sub-sample phases, against the
        fitted line, are usually spread over a whole sample, and the regression then
        averages the quantisation out (bounds of 4 sigma). At speeds where a revolution
        is a whole number of samples they are locked to one phase of the sampling, and
        the keyphasor alone leaves up to half a sample of angle and a sample over the
        record of drift. Without a keyphasor the angle is free."""
        if self._bounds is not None:
            return self._bounds
        m, h = self.meas, float(np.median(np.diff(self.meas.t)))
        T = float(m.t[-1] - m.t[0]) or h
        w = self.omega_kp
        if "keyphasor" not in m or m.meta.get("angle_from") != "keyphasor":
            self._bounds = (math.pi, 2 * w * h / T)
            return self._bounds
        idx = np.nonzero(m["keyphasor"] > 0)[0]
        gap = coverage_gap(idx, self.theta0_kp, w, m.t[0], h)
        stat = 4 * 0.2887 / math.sqrt(max(len(idx), 1))
        self._bounds = (w * h * (0.5 * gap + stat), w * h / T * (2 * gap + 4 * math.sqrt(12) * stat))
        if self.mask is not None:     # masked record: the line basis stays put, only the angle moves
            self._bounds = (self._bounds[0], 0.0)
        return self._bounds

    def set_shift(self, x) -> None:
        """Align the model's rotor angle: x = (angle shift, omega shift) in units of
        ``shift_bounds``, each within [-1, 1]. Costs no new projections."""
        dth_max, dw_max = self.shift_bounds()
        dth, dw = float(x[0]) * dth_max, float(x[1]) * dw_max
        self.shift = (float(x[0]), float(x[1]))
        self.B = self._shift(dw)
        self.nu = self._nu(self._omega0 + dw)
        self.G = self._gram(self.meas.t)
        self.omega = self.omega_kp + dw
        self.theta0 = self.theta0_kp + dth - dw * self.tc

    def alignment(self) -> dict:
        dth_max, dw_max = self.shift_bounds()
        return {"angle_shift_rad": self.shift[0] * dth_max, "omega_shift_rad_s": self.shift[1] * dw_max}

    def align(self, machine, names) -> dict:
        """Fit the angle alignment alone, for this model."""
        from scipy.optimize import minimize

        eff = build_effects(machine, added_effects(names))

        def sse(x):
            self.set_shift(x)
            return float(np.sum(self.sse_of(self.coefficients(
                SteadyState(machine, eff, self.omega, self.slip, self.theta0, self.M)))))

        r = minimize(sse, np.zeros(2), method="Nelder-Mead", bounds=[(-1, 1), (-1, 1)],
                     options={"initial_simplex": [[0, 0], [0.3, 0], [0, 0.3]], "xatol": 1e-3, "fatol": 0})
        self.set_shift(r.x)
        return self.alignment()

    # the model and its error ----------------------------------------------------------
    def steady_state(self, machine, names) -> SteadyState:
        eff = build_effects(machine, added_effects(names))
        return SteadyState(machine, eff, self.omega, self.slip, self.theta0, self.M)

    def coefficients(self, ss: SteadyState) -> np.ndarray:
        """The steady state's reading coefficients on this evaluator's lines (nodes, 4)."""
        Y = np.zeros((len(self.nodes), 4), complex)
        for i, n in enumerate(ss.nodes):
            Y[self.index[n]] += ss.Y[i]
        return Y

    def sse(self, machine, names) -> np.ndarray:
        """Squared error of each channel, m^2 s (summed over samples)."""
        return self.sse_of(self.coefficients(self.steady_state(machine, names)))

    def sse_of(self, Y: np.ndarray) -> np.ndarray:
        cross = np.real(np.sum(self.B.conj() * Y, axis=0))
        quad = np.real(np.sum(Y.conj() * (self.G @ Y), axis=0))
        return self.measured_power_channels - 2 * cross + quad

    def signals(self, machine, names) -> np.ndarray:
        return self.steady_state(machine, names).readings(self.meas.t)

    def lines(self, machine, names) -> tuple[np.ndarray, np.ndarray]:
        return self.nu / (2 * np.pi), self.coefficients(self.steady_state(machine, names))

    def normal_equations(self, model, names, n, step):
        """From the line coefficients: with Y = Y0 + sum x_i D_i, SSE(x) = |m|^2 - 2 Re(B^H Y)
        + Y^H G Y, so H_ij = Re(D_i^H G D_j) and g_i = Re(D_i^H (B - G Y0))."""
        zero = np.zeros(n)
        Y0 = self.coefficients(self.steady_state(model(zero), names))
        cols = []
        for k in range(n):
            x = zero.copy()
            x[k] = step
            cols.append((self.coefficients(self.steady_state(model(x), names)) - Y0) / step)
        R = self.B - self.G @ Y0
        H = np.array([[np.real(np.sum(np.conj(Di) * (self.G @ Dj))) for Dj in cols] for Di in cols])
        g = np.array([np.real(np.sum(np.conj(Di) * R)) for Di in cols])
        return H, g
