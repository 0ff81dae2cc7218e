"""The harmonic evaluator, for a steady record.

The model is the harmonic steady state (twin.linear.harmonic), a sum of lines at fixed
frequencies nu_n that depend only on the operating point. The squared error of any
parameter set follows from the record's projections B = E^H m on those lines and their
Gram matrix G, both computed once, so a fit's trial costs milliseconds, not a simulation:
SSE(Y) = |m|^2 - 2 Re(B^H Y) + Y^H G Y for line coefficients Y.

The rotor angle comes from the keyphasor; what the pulses leave open of it (an angle and
a drift of omega at mid-record) is the alignment, fitted with the model.

A speed that wanders a little (the record's theta(t) is not a straight line, as the
measurement reader rebuilds it through every keyphasor crossing when the speed wanders)
turns the lines into e^{j (k theta(t) + 2 m theta_s(t))}, theta_s(t) = theta(t) + pi int
f_slip dt the pull's axis, which turns with the field: the basis of line n is
e^{j (nu_n t + psi_n(t))}, psi_n = (k + 2 m) delta(t) + 2 m pi (F(t) - f t), delta the
angle's departure from its line and F the slip's integral. The Gram matrix then has no
closed form: it is summed over the samples once, as a table of the sums of
a^p b^q (a = e^{j (omega t + delta)}, b = e^{2 j (Omega t + delta + pi (F - f t))}) that
every pair of lines reads, and, like the projections, expanded in the speed shift (to
the order the bound needs), so the alignment still costs no new projections.

The lines' coefficients stay those of the steady state at the mean speed and slip: the
response's quasi-static change with the speed, relative d ln Y / d ln omega = 3-8 on the
reference machine (the most near the 2000 rpm critical speed), is left out, an error of
that times the speed's relative departure from its mean: 4.85 x 4e-4 = 0.2% of the
lines (0.14% RMS) at 2304 rpm with a wander of +-0.04%, NRMSE ~0.0014 against a noise
floor of 0.015. The unbalance force's -j alpha U term (alpha/omega^2 ~ 1e-6 here) and the
response's lag behind a wander far slower than the modes' decay (~0.04 s) are smaller
still. A wander large enough to matter fails the steady test (twin.analysis.evaluate)
and goes to the time domain.
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.evaluator import Evaluator, added_effects, coverage_gap, linear_model
from twin.analysis.likelihood import Change, RecordNoise, line_statistic
from twin.core.result import DISPLACEMENTS
from twin.effects import build_effects
from twin.effects.linear_terms import SHAFT_ORDERS
from twin.linear.harmonic import M_DEFAULT, SteadyState

CHUNK = 20000     # samples per block of the projections
WANDER_RAD = 1e-6  # a rotor angle further than this from a straight line turns the lines with it
TAYLOR_TOL = 1e-10  # relative truncation of the expansions in the speed shift (wandering lines)
FIELD_BOUND = math.pi / 2   # a record's own field angle shift, rad: the field angle's period is pi


def operating_point(meas) -> tuple[float, float, float]:
    """(omega rad/s, theta0 rad, slip Hz) of a steady record: a line fitted to theta(t)
    by least squares (in closed form about the mean time: a ramp's hundreds of windows
    each fit one)."""
    t, theta = meas.t, meas["theta"]
    dt = t - t.mean()
    w = float(np.dot(dt, theta - theta.mean()) / np.dot(dt, dt)) if len(t) > 1 else 0.0
    return w, float(theta.mean() - w * t.mean()), float(np.mean(meas["slip_hz"]))


def angle_wander(meas, omega, theta0) -> np.ndarray | None:
    """delta(t) = theta(t) - (theta0 + omega t), rad, the rotor angle's departure from its
    line, or None when it is a line (within WANDER_RAD)."""
    delta = meas["theta"] - (theta0 + omega * meas.t)
    return delta if float(np.max(np.abs(delta))) > WANDER_RAD else None


def slip_phase(meas) -> np.ndarray:
    """pi (F(t) - f t), rad: what the slip's departure from its mean f adds to the pull
    axis's angle (F the slip's integral), de-meaned."""
    t, f = meas.t, np.asarray(meas["slip_hz"], float)
    d = f - float(np.mean(f))
    F = np.concatenate([[0.0], np.cumsum(0.5 * (d[1:] + d[:-1]) * np.diff(t))])
    return math.pi * (F - F.mean())


def taylor_order(x_max: float) -> int:
    """The order R at which the expansion of e^{x}, |x| <= x_max, leaves less than TAYLOR_TOL:
    x_max^(R+1) / (R+1)! <= TAYLOR_TOL (at least 2, at most 60); 0 when x_max is 0 (a
    shift bounded to nothing: a ramp's window, which its ramp aligns)."""
    if x_max == 0:
        return 0
    r, term = 0, 1.0
    while r < 60:
        term *= x_max / (r + 1)
        if term <= TAYLOR_TOL and r >= 2:
            return r
        r += 1
    return r


def _powers(z: np.ndarray, n: int) -> np.ndarray:
    """z^p for p = -n..n, (len(z), 2 n + 1), for |z| = 1 (z^-p = conj(z^p))."""
    out = np.empty((len(z), 2 * n + 1), complex)
    out[:, n] = 1.0
    for p in range(1, n + 1):
        out[:, n + p] = out[:, n + p - 1] * z
        out[:, n - p] = np.conj(out[:, n + p])
    return out


def _taylor_weights(tau: np.ndarray, R: int) -> np.ndarray:
    """tau^r / r! for r = 0..R, (len(tau), R + 1)."""
    out = np.empty((len(tau), R + 1))
    out[:, 0] = 1.0
    for r in range(1, R + 1):
        out[:, r] = out[:, r - 1] * tau / r
    return out


class HarmonicEvaluator(Evaluator):
    kind = "harmonic"
    fast = True
    refine_starts = 2
    max_trials = 600

    def __init__(self, meas, M: int = M_DEFAULT, bounds: tuple[float, float] | None = None,
                 offset: np.ndarray | None = None, field_free: bool = False):
        """``bounds``: the alignment's bounds when they come from a longer record than
        ``meas`` (a window of a ramp); by default from ``meas``'s own keyphasor.
        ``offset``: the probe offsets (4,), m, when they are known from a longer record (a
        window of a ramp, shorter than a revolution, is not de-meaned: its mean holds
        the lines too); by default the record's mean, and the lines de-meaned with it.
        ``field_free``: the pull's field angle at the record's start is this record's own
        (a record diagnosed with others that share the effects' parameters): a third
        alignment shift, within +-pi/2 (the field angle's period is pi), turns line (k, m)
        by e^{2 j m dphi}."""
        self.demeaned = offset is None
        self.meas = meas
        self.omega, self.theta0, self.slip = operating_point(meas)
        self.omega_kp, self.theta0_kp = self.omega, self.theta0
        self.M = M
        self.nodes = [(s * k, m) for k in SHAFT_ORDERS for s in (1, -1) for m in range(-M, M + 1)]
        self.index = {n: i for i, n in enumerate(self.nodes)}
        self.order = np.array([k + 2 * m for k, m in self.nodes], float)   # d nu / d omega
        self.field_order = np.array([2 * m for _, m in self.nodes], float)   # d (line phase) / d (field angle)
        self.mask = meas.mask        # samples kept (False: a masked dropout)
        #: each sample's weight (1 kept, 0 a masked dropout); None when all are kept
        self.weights = None if self.mask is None else self.mask.astype(float)
        self.n_weight = float(len(meas) if self.weights is None else np.sum(self.weights))
        self.offsets = self._record_offsets() if offset is None else np.asarray(offset, float)
        self.measured_power_channels = np.zeros(4)
        for a in range(0, len(meas), CHUNK):
            self.measured_power_channels += np.sum(self.measured_block(a, a + CHUNK) ** 2, axis=1)
        self.measured_power = float(self.measured_power_channels.sum())
        t = meas.t
        self.tc = 0.5 * (t[0] + t[-1])
        self.h = meas.step
        self.field_free = field_free
        self.field = 0.0                # the field angle's shift, rad
        self.shift = (0.0, 0.0, 0.0) if field_free else (0.0, 0.0)
        self._bounds = bounds
        self._models: dict = {}       # linear models by their matrices (linear_model)
        self.wander = angle_wander(meas, self.omega, self.theta0)    # None: theta(t) is a line
        if self.wander is not None:
            self._prepare_wander()
        self._project(self.omega, expansions=True)

    # the record, a block at a time ---------------------------------------------------
    def _record_offsets(self) -> np.ndarray:
        """The probe offsets (4,), m: each channel's mean over the kept samples."""
        total, n = np.zeros(4), len(self.meas)
        for a in range(0, n, CHUNK):
            total += np.sum(self.measured_block(a, a + CHUNK, demeaned=False), axis=1)
        return total / self.n_weight

    def weights_block(self, a: int, b: int) -> np.ndarray | float:
        """The samples a:b's weights, or 1.0 when all are kept."""
        return 1.0 if self.weights is None else self.weights[a:b]

    def measured_block(self, a: int, b: int, demeaned: bool = True) -> np.ndarray:
        """The samples a:b of the record (4, b - a), m: less the offsets, weighted (a masked
        dropout 0); a block at a time, so that no weighted copy of a long record is held."""
        channels = self.meas.channels
        block = np.vstack([channels[c][a:b] for c in DISPLACEMENTS])
        if demeaned:
            block -= self.offsets[:, None]
        block *= self.weights_block(a, b)
        return block

    # the projections ------------------------------------------------------------------
    def _nu(self, omega):
        Omega = omega + math.pi * self.slip
        return np.array([k * omega + 2 * m * Omega for k, m in self.nodes])

    def _project(self, omega, expansions=False):
        """B = E^H m at spin omega; with ``expansions`` also the terms of B's expansion in
        a small change of omega (t - t_c)^1, ^2, so that aligning costs no new projections."""
        self.nu = self._nu(omega)
        if self.wander is not None:
            return self._project_wander(omega)
        t = self.meas.t
        B = np.zeros((len(self.nodes), 4), complex)
        B1, B2 = np.zeros_like(B), np.zeros_like(B)
        for a in range(0, len(t), CHUNK):
            tt = t[a:a + CHUNK]
            E = np.exp(-1j * np.outer(tt, self.nu))
            block = self.measured_block(a, a + CHUNK).T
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
        if self.wander is not None:
            return self._shift_wander(dnu)
        ph = np.exp(-1j * dnu * self.tc)
        return ph * (self._B0 - 1j * dnu * self._B1 - 0.5 * dnu ** 2 * self._B2)

    def _gram(self, t):
        """G = E~^H E~ of the de-meaned line basis over the kept samples: in closed form
        (geometric series) over all of them, less the masked samples' own terms, so that it
        follows the alignment's omega shift on a masked record too. A wandering angle's
        comes from its table of sums instead (``_gram_wander``)."""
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
        G, Sn = S(D), S(self.nu)
        if self.mask is not None:
            Em = np.exp(1j * np.outer(t[~self.mask], self.nu))
            G, Sn, N = G - Em.conj().T @ Em, Sn - Em.sum(axis=0), N - len(Em)
        return G - np.outer(Sn.conj(), Sn) / N if self.demeaned else G

    # the lines of a wandering angle -----------------------------------------------------
    def _prepare_wander(self) -> None:
        """The phases psi_n(t) each line gains from the angle's wander and the slip's, and
        the order of the expansions in the speed shift that its bound needs."""
        self.slip_wander = slip_phase(self.meas)
        self._ks = np.array([k for k, _ in self.nodes])
        self._ms = np.array([m for _, m in self.nodes])
        t = self.meas.t
        half = float(np.max(np.abs(t - self.tc)))
        _, dw_max = self.angle_bounds()
        k_max = max(abs(k) for k, _ in self.nodes)
        self.gram_span = (2 * k_max, 2 * self.M)       # |dk|, |dm| of a pair of lines
        x_b = float(np.max(np.abs(self.order))) * dw_max * half
        x_g = (2 * k_max + 4 * self.M) * dw_max * half
        self.taylor_b, self.taylor_g = taylor_order(x_b), taylor_order(x_g)

    def _line_factors(self, omega, a, b):
        """(e^{j p (omega t + delta)} for p = -P..P, e^{j q 2 (Omega t + delta + pi (F - f t))}
        for q = -Q..Q) at the samples a:b, Omega = omega + pi f: line (k, m) is their product
        at (k, m). Powers by repeated products of one exponential each."""
        t, P, Q = self.meas.t[a:b], *self.gram_span
        Omega = omega + math.pi * self.slip
        ang_a = omega * t + self.wander[a:b]
        ang_b = 2 * (Omega * t + self.wander[a:b] + self.slip_wander[a:b])
        return _powers(np.exp(1j * ang_a), P), _powers(np.exp(1j * ang_b), Q)

    def _wander_basis(self, omega, a, b):
        """The lines e^{j (nu_n t + psi_n(t))} at the samples a:b, (b - a, nodes)."""
        fa, fb = self._line_factors(omega, a, b)
        P, Q = self.gram_span
        return fa[:, self._ks + P] * fb[:, self._ms + Q]

    def _project_wander(self, omega) -> None:
        """B = E^H m and its expansion in the speed shift, B_r = sum conj(E) (t - t_c)^r / r! m,
        r = 0..taylor_b; the table of the Gram matrix (``_gram_table``)."""
        t = self.meas.t
        R, n = self.taylor_b, len(self.nodes)
        Bs = np.zeros((n, (R + 1) * 4), complex)
        for a in range(0, len(t), CHUNK):
            b = min(a + CHUNK, len(t))
            E = self._wander_basis(omega, a, b)
            scaled = (self.measured_block(a, b).T[:, None, :] * _taylor_weights(t[a:b] - self.tc, R)[:, :, None])
            scaled = scaled.reshape(b - a, -1)
            Bs += E.real.T @ scaled - 1j * (E.imag.T @ scaled)     # conj(E)^T m (t - t_c)^r / r!
        self._Bs, self._omega0 = Bs.reshape(n, R + 1, 4).transpose(1, 0, 2).copy(), omega
        self.B = self._Bs[0]
        self._gram_table(omega)
        self.G = self._gram_wander(0.0)

    def _shift_wander(self, dnu):
        """Projections at omega0 + d_omega: e^{-j dnu t_c} sum_r (-j dnu)^r B_r."""
        x = -1j * dnu
        out = np.zeros_like(self._Bs[0])
        power = np.ones_like(x)
        for r in range(self.taylor_b + 1):
            out += power * self._Bs[r]
            power = power * x
        return np.exp(-1j * dnu * self.tc) * out

    def _gram_table(self, omega) -> None:
        """T_r[p, q] = sum w a^p b^q (t - t_c)^r / r! over the samples, |p| <= 2 k_max,
        |q| <= 2 M, r = 0..taylor_g, with a = e^{j (omega t + delta)} and
        b = e^{2 j (Omega t + delta + pi (F - f t))}: line n is a^k b^m, so G_nm reads
        T at (k_m - k_n, m_m - m_n) and the sum of line n at (k_n, m_n)."""
        t = self.meas.t
        P, Q = self.gram_span
        R = self.taylor_g
        T = np.zeros(((R + 1) * (2 * P + 1), 2 * Q + 1), complex)
        for a in range(0, len(t), CHUNK):
            b = min(a + CHUNK, len(t))
            fa, fb = self._line_factors(omega, a, b)
            if self.weights is not None:
                fa = fa * self.weights[a:b, None]
            stacked = (_taylor_weights(t[a:b] - self.tc, R)[:, :, None] * fa[:, None, :]).reshape(b - a, -1)
            T += stacked.T @ fb
        self._T = T.reshape(R + 1, 2 * P + 1, 2 * Q + 1)
        p, q = np.arange(-P, P + 1), np.arange(-Q, Q + 1)
        self._T_order = (p[:, None] + 2 * q[None, :]).astype(float)     # d (angle of a^p b^q) / d omega
        ks, ms = self._ks, self._ms
        self._T_pair = (ks[None, :] - ks[:, None] + P, ms[None, :] - ms[:, None] + Q)
        self._T_line = (ks + P, ms + Q)
        self._T_n = self.n_weight

    def _gram_wander(self, d_omega):
        """G = E~^H E~ of the de-meaned wandering lines at omega0 + d_omega, from the table:
        T[p, q](d_omega) = e^{j o d_omega t_c} sum_r (j o d_omega)^r T_r[p, q], o = p + 2 q."""
        x = 1j * self._T_order * d_omega
        Tw = np.zeros_like(self._T[0])
        power = np.ones_like(x)
        for r in range(self.taylor_g + 1):
            Tw += power * self._T[r]
            power = power * x
        Tw *= np.exp(x * self.tc)
        G = Tw[self._T_pair]
        mu = Tw[self._T_line]
        return G - np.outer(mu.conj(), mu) / self._T_n if self.demeaned else G

    # the rotor-angle alignment ----------------------------------------------------------
    def shift_bounds(self) -> tuple[float, ...]:
        """The angle's and omega's bounds (``angle_bounds``), and the field angle's, pi/2,
        when it is this record's own."""
        return (*self.angle_bounds(), FIELD_BOUND) if self.field_free else self.angle_bounds()

    def angle_bounds(self) -> tuple[float, float]:
        """What the keyphasor cannot tell: bounds on the angle at mid-record (rad) and on
        omega (rad/s), from the pulses themselves. Their sub-sample phases, against the
        fitted line, are usually spread over a whole sample, and the regression then
        averages the quantisation out (bounds of 4 sigma). At speeds where a revolution
        is a whole number of samples they are locked to one phase of the sampling, and
        the keyphasor alone leaves up to half a sample of angle and a sample over the
        record of drift. Without a keyphasor the angle is free."""
        if self._bounds is not None:
            return self._bounds
        m, h = self.meas, self.meas.step
        T = float(m.t[-1] - m.t[0]) or h
        w = self.omega_kp
        if "keyphasor" not in m or m.meta.get("angle_from") != "keyphasor":
            self._bounds = (math.pi, 2 * w * h / T)
            return self._bounds
        idx = np.nonzero(m["keyphasor"] > 0)[0]
        # the pulses' revolution numbers from the line, or, for a wandering angle, from the
        # angle itself (each pulse is just past a whole revolution)
        revolution = (np.round((self.theta0_kp + w * (m.t[0] + h * idx)) / (2 * np.pi)) if self.wander is None
                      else np.round(m["theta"][idx] / (2 * np.pi)))
        gap = coverage_gap(idx, revolution)
        stat = 4 * 0.2887 / math.sqrt(max(len(idx), 1))
        self._bounds = (w * h * (0.5 * gap + stat), w * h / T * (2 * gap + 4 * math.sqrt(12) * stat))
        return self._bounds

    def set_shift(self, x) -> None:
        """Align the model's rotor angle: x = (angle shift, omega shift[, field shift]) in
        units of ``shift_bounds``, each within [-1, 1]. Costs no new projections."""
        dth_max, dw_max = self.angle_bounds()
        self.shift = tuple(float(v) for v in x[:3 if self.field_free else 2])
        self.field = self.shift[2] * FIELD_BOUND if self.field_free else 0.0
        self.set_alignment(float(x[0]) * dth_max, float(x[1]) * dw_max)

    def set_alignment(self, dth: float, dw: float) -> None:
        """Align by an angle shift at mid-record ``dth`` (rad) and an omega shift ``dw`` (rad/s)."""
        self.B = self._shift(dw)
        self.nu = self._nu(self._omega0 + dw)
        self.G = self._gram(self.meas.t) if self.wander is None else self._gram_wander(dw)
        self.omega = self.omega_kp + dw
        self.theta0 = self.theta0_kp + dth - dw * self.tc

    def alignment(self) -> dict:
        dth_max, dw_max = self.angle_bounds()
        out = {"angle_shift_rad": self.shift[0] * dth_max, "omega_shift_rad_s": self.shift[1] * dw_max}
        return out | ({"field_shift_rad": self.field} if self.field_free else {})

    def align(self, machine, names) -> dict:
        """Fit the angle alignment alone, for this model."""
        from scipy.optimize import minimize

        def sse(x):
            self.set_shift(x)
            return float(np.sum(self.sse_of(self.coefficients(self.steady_state(machine, names)))))

        n = len(self.shift)
        r = minimize(sse, np.zeros(n), method="Nelder-Mead", bounds=[(-1, 1)] * n,
                     options={"initial_simplex": np.vstack([np.zeros(n), 0.3 * np.eye(n)]), "xatol": 1e-3, "fatol": 0})
        self.set_shift(r.x)
        return self.alignment()

    # the model and its error ----------------------------------------------------------
    def steady_state(self, machine, names) -> SteadyState:
        """The steady state of the model at the aligned operating point; its linear model,
        at the keyphasor's speed (the steady state moves it to the aligned one,
        LinearModel.speed_changes), kept for the trials that change only its inputs or the
        alignment (``linear_model``)."""
        eff = build_effects(machine, added_effects(names))
        model = linear_model(self._models, machine, eff, self.omega_kp, self.slip)
        return SteadyState(machine, eff, self.omega, self.slip, self.theta0, self.M, model=model)

    def coefficients(self, ss: SteadyState) -> np.ndarray:
        """The steady state's reading coefficients on this evaluator's lines (nodes, 4)."""
        Y = np.zeros((len(self.nodes), 4), complex)
        for i, n in enumerate(ss.nodes):
            Y[self.index[n]] += ss.Y[i]
        if self.field:
            Y *= np.exp(1j * self.field_order * self.field)[:, None]
        return Y

    def sse(self, machine, names) -> np.ndarray:
        """Squared error of each channel, m^2 s (summed over samples)."""
        return self.sse_of(self.coefficients(self.steady_state(machine, names)))

    def sse_of(self, Y: np.ndarray) -> np.ndarray:
        cross = np.real(np.sum(self.B.conj() * Y, axis=0))
        quad = np.real(np.sum(Y.conj() * (self.G @ Y), axis=0))
        return self.measured_power_channels - 2 * cross + quad

    def signals(self, machine, names) -> np.ndarray:
        ss = self.steady_state(machine, names)
        if self.wander is None and not self.field:
            return ss.readings(self.meas.t)
        return self.readings_of(self.coefficients(ss))

    def readings_of(self, Y: np.ndarray) -> np.ndarray:
        """The readings (4, N) of line coefficients Y (nodes, 4) at the record's samples."""
        t = self.meas.t
        if self.wander is None:
            return (np.exp(1j * np.outer(t, self.nu)) @ Y).real.T
        out = np.empty((4, len(t)))
        for a in range(0, len(t), CHUNK):
            b = min(a + CHUNK, len(t))
            out[:, a:b] = (self._wander_basis(self.omega, a, b) @ Y).real.T
        return out

    def lines(self, machine, names) -> tuple[np.ndarray, np.ndarray]:
        return self.nu / (2 * np.pi), self.coefficients(self.steady_state(machine, names))

    def change(self, base, base_shift, fit, fit_shift, noise: RecordNoise) -> Change:
        """Line by line (twin.analysis.likelihood.line_statistic): both models on the fit's
        basis (its omega shift), each at its own rotor angle (which only turns its lines),
        so the residual outside the lines is the same for both."""
        self.set_shift(fit_shift)
        Y1 = self.coefficients(self.steady_state(*fit))
        self.set_shift([*base_shift[:1], fit_shift[1], *base_shift[2:]] if len(base_shift) == len(fit_shift) else fit_shift)
        Y0 = self.coefficients(self.steady_state(*base))
        moves = [self.coefficients(self.steady_state(machine, base[1])) - Y0 for machine in noise.perturbed(base[0])]
        statistic = line_statistic(self.B - self.G @ Y0, self.B - self.G @ Y1, self.G, Y0, self.nu / (2 * np.pi), noise,
                                   moves)
        drop = float(np.sum(self.sse_of(Y0) - self.sse_of(Y1)))
        D = Y1 - Y0
        changed = float(np.real(np.sum(D.conj() * (self.G @ D))))
        self.set_shift(fit_shift)
        return Change(statistic, drop, self.measured_power,
                      math.sqrt(2 * max(changed, 0.0) / (4 * self.n_weight)))

    def turning_shifts(self) -> tuple[int, ...]:
        return ((0,) if self.angle_bounds()[0] > 0 else ()) + ((2,) if self.field_free else ())

    def normal_equations(self, model, names, n, step, turning: bool = False):
        """From the line coefficients: with Y = Y0 + sum x_i D_i, SSE(x) = |m|^2 - 2 Re(B^H Y)
        + Y^H G Y, so H_ij = Re(D_i^H G D_j) and g_i = Re(D_i^H (B - G Y0)). The angle shift's
        column (``turning``): line n of a steady state at theta0 is that at 0 times
        e^{j o_n theta0}, so d Y / d x = j o Y0 dtheta_max."""
        zero = np.zeros(n)
        Y0 = self.coefficients(self.steady_state(model(zero), names))
        cols = []
        for k in range(n):
            x = zero.copy()
            x[k] = step
            cols.append((self.coefficients(self.steady_state(model(x), names)) - Y0) / step)
        if turning and self.angle_bounds()[0] > 0:
            cols.append(1j * self.order[:, None] * Y0 * self.angle_bounds()[0])
        if turning and self.field_free:
            cols.append(1j * self.field_order[:, None] * Y0 * FIELD_BOUND)
        D = np.array(cols)                                  # (n, nodes, 4)
        H = np.real(np.einsum("inc,jnc->ij", np.conj(D), self.G @ D))
        g = np.real(np.einsum("inc,nc->i", np.conj(D), self.B - self.G @ Y0))
        return H, g
