"""The ramp evaluator: a spin-up or spin-down as a chain of quasi-steady windows.

The record is cut into short windows (at most REVS_PER_WINDOW revolutions, and short
enough that the speed changes by at most WINDOW_SPEED_CHANGE within one). In each, the
model is the harmonic steady state at the window's own speed, slip and angular
acceleration (twin.linear.harmonic, with the unbalance force's -j alpha U term and the
response's first-order lag behind the sweep), held against the window's samples as the
harmonic evaluator holds a steady record (its projections and Gram matrix computed once,
the rotor angle within it following the keyphasor). A window is not de-meaned (shorter
than a revolution, its mean holds the lines too): the probe offsets are the whole
record's mean. The squared errors of the windows add.

The steady state is computed at anchor windows only, spaced by ANCHOR_SPEED_STEP of
relative speed, and interpolated linearly in speed between them, each line's coefficient
brought to a common rotor angle first: line (k, m) of a steady state at rotor angle
theta0 is that at 0 times e^{j (k + 2 m) theta0}, and a window whose pull axis is ahead
of what its own slip implies (the slip's integral since the record's start) by phi
gains e^{2 j m phi}. Anchors 2% apart in speed leave ~(2%)^2/8 of a line's second
derivative in speed; against the independent plant (tests/plant.py) they add under 5e-4
of the signal to the windows' error, which is the response's lag behind the sweep (the
diagnosis counts it in the model's floor, twin.analysis.diagnosis.problem).

The alignment is that of the whole ramp (the keyphasor's bounds for all of it; an angle
at mid-record and a drift of omega), which each window reads at its own time.

Quasi-steady holds while a mode's transient (decaying in 1/(zeta omega_n)) is short
against the time the 1X line takes to cross its half-power band (2 zeta omega_n / alpha):
the sweep rate eta = alpha / (2 zeta^2 omega_n^2) small (``sweep_rate``). Above
QUASI_STEADY_ETA the diagnosis falls back to MuJoCo runs (twin.analysis.evaluate).
"""
from __future__ import annotations

import json
import math

import numpy as np

from twin.analysis.evaluator import Evaluator, added_effects, keyphasor_shift_bounds
from twin.analysis.harmonic_evaluator import HarmonicEvaluator
from twin.effects import build_effects
from twin.linear.harmonic import M_DEFAULT, SteadyState
from twin.linear.model import INPUT_TERMS, LinearModel

REVS_PER_WINDOW = 4          # a window holds at most this many revolutions,
WINDOW_SPEED_CHANGE = 0.005  # the speed changes by at most this share within it,
WINDOW_BANDWIDTH_SHARE = 0.007  # and by at most this share of the narrowest mode's half-power half-width zeta omega_n
MIN_WINDOW_SAMPLES = 32      # but it holds at least this many samples
ANCHOR_SPEED_STEP = 0.02     # relative speed between the windows the steady state is computed at
QUASI_STEADY_ETA = 0.05      # the largest sweep rate alpha / (2 zeta^2 omega_n^2) served
ANCHOR_MODELS_KEPT = 64      # models whose anchor coefficients are remembered
ALIGN_TOL = 0.02             # the alignment's tolerance, in units of the keyphasor's bounds (each trial moves every window)
ALIGN_TRIALS = 60            # and its most trials


def window_bounds(meas, max_change: float = math.inf) -> list[tuple[int, int]]:
    """Sample ranges [a, b) of the windows, covering the record; ``max_change``: the most
    the speed may change within one, rad/s (besides WINDOW_SPEED_CHANGE of it). A line's
    coefficient is held constant over a window: near a mode it changes by about
    d omega / (zeta omega_n) of itself, and a linear change leaves 1/sqrt(12) of it."""
    theta, t = meas["theta"], meas.t
    omega = np.maximum(np.abs(np.gradient(theta, t)), 1e-9)
    out, a, n = [], 0, len(t)
    while a < n:
        revs = np.abs(theta[a:] - theta[a]) / (2 * np.pi)
        change = np.abs(omega[a:] - omega[a])
        over = np.nonzero((revs > REVS_PER_WINDOW) | (change > WINDOW_SPEED_CHANGE * omega[a])
                          | (change > max_change))[0]
        b = a + max(int(over[0]) if len(over) else n - a, MIN_WINDOW_SAMPLES)
        b = n if n - b < MIN_WINDOW_SAMPLES else min(b, n)
        out.append((a, b))
        a = b
    return out


def rotor_modes(meas, machine):
    """The machine's rotor modes at the ramp's median speed."""
    omega = np.gradient(meas["theta"], meas.t)
    w_mid = float(np.median(np.abs(omega)))
    return LinearModel(machine, build_effects(machine, []), w_mid, float(np.mean(meas["slip_hz"]))).rotor_modes()


def sweep_rate(meas, machine) -> float:
    """eta = |alpha| / (2 zeta^2 omega_n^2), the largest over the rotor modes the ramp's
    1X line passes (their damped frequency within its speed range) and the ramp's
    steepest acceleration near each; 0 when it passes none."""
    omega = np.gradient(meas["theta"], meas.t)
    alpha = np.gradient(omega, meas.t)
    worst = 0.0
    for mode in rotor_modes(meas, machine):
        w_n = 2 * np.pi * mode.freq_hz
        near = np.abs(np.abs(omega) - w_n) < 3 * mode.zeta * w_n
        if np.any(near):
            worst = max(worst, float(np.max(np.abs(alpha[near]))) / (2 * mode.zeta ** 2 * w_n ** 2))
    return worst


def window_speed_change(meas, machine) -> float:
    """The most the speed may change within a window, rad/s: WINDOW_BANDWIDTH_SHARE of the
    narrowest rotor mode's zeta omega_n."""
    widths = [m.zeta * 2 * np.pi * m.freq_hz for m in rotor_modes(meas, machine)]
    return WINDOW_BANDWIDTH_SHARE * min(widths) if widths else math.inf


def kept(cache: dict, key, compute):
    """cache[key], computed by ``compute()`` when missing; past ANCHOR_MODELS_KEPT entries
    the least recently used goes."""
    if key in cache:
        cache[key] = cache.pop(key)       # now the most recently used
        return cache[key]
    cache[key] = compute()
    while len(cache) > ANCHOR_MODELS_KEPT:
        cache.pop(next(iter(cache)))
    return cache[key]


class RampEvaluator(Evaluator):
    kind = "harmonic windows"
    fast = True
    refine_starts = 2
    max_trials = 600

    def __init__(self, meas, M: int = M_DEFAULT, max_change: float = math.inf):
        """``max_change``: the most the speed may change within a window, rad/s
        (``window_speed_change`` of the machine)."""
        self.meas, self.M = meas, M
        self._bounds = keyphasor_shift_bounds(meas)
        self.tc = 0.5 * float(meas.t[0] + meas.t[-1])
        measured = meas.displacements()
        kept = np.ones(len(meas)) if meas.mask is None else meas.mask.astype(float)
        self.offset = (measured * kept).sum(axis=1) / kept.sum()    # the probe offsets: the record's mean
        self.windows = [self.window(a, b) for a, b in window_bounds(meas, max_change)]
        self.speeds = np.array([w.omega for w in self.windows])
        self.alphas = self.accelerations()
        self.pull_phase = self.pull_offsets()
        self.anchors = self.anchor_windows()
        self.measured_power = float(sum(w.measured_power for w in self.windows))
        nodes = self.windows[0].nodes
        self.angle_order = np.array([k + 2 * m for k, m in nodes], float)    # line (k, m) turns as e^{j (k + 2 m) theta0}
        self.pull_order = np.array([2 * m for _, m in nodes], float)
        self.power_channels = np.sum([w.measured_power_channels for w in self.windows], axis=0)
        self.weights = self.interpolation()
        self._anchor_cache: dict[tuple, np.ndarray] = {}
        self._model_cache: dict[tuple, list] = {}
        self.stack()
        self.shift = ()                   # no searched shifts (see shift_bounds)
        self.position = (0.0, 0.0)        # the alignment, in units of the keyphasor's bounds

    def window(self, a: int, b: int) -> HarmonicEvaluator:
        meas = self.meas
        part = meas.slice(float(meas.t[a]), float(meas.t[b - 1]) + 0.5 * meas.step)
        if meas.mask is not None:
            part.meta["mask"] = meas.mask[a:b]
        return HarmonicEvaluator(part, self.M, bounds=self._bounds, offset=self.offset)

    def accelerations(self) -> np.ndarray:
        """Each window's angular acceleration, rad/s^2: a parabola through its rotor angle."""
        return np.array([2 * np.polyfit(w.meas.t - w.tc, w.meas["theta"], 2)[0] if len(w.meas) > 3 else 0.0
                         for w in self.windows])

    def pull_offsets(self) -> np.ndarray:
        """phi per window: how far the pull axis (pi times the slip's integral since the
        record's start) is ahead of what the window's own line of it holds."""
        t, f = self.meas.t, np.asarray(self.meas["slip_hz"], float)
        F = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])
        out, a = [], 0
        for w in self.windows:
            b = a + len(w.meas)
            tw, Fw = t[a:b], F[a:b] - F[a]
            out.append(math.pi * F[a] + math.pi * float(np.mean(Fw - w.slip * tw)))
            a = b
        return np.array(out)

    def anchor_windows(self) -> list[int]:
        """The windows the steady state is computed at: the first, the last, and one each
        ANCHOR_SPEED_STEP of relative speed between."""
        out = [0]
        for i, w in enumerate(self.speeds):
            if abs(w - self.speeds[out[-1]]) > ANCHOR_SPEED_STEP * abs(self.speeds[out[-1]]):
                out.append(i)
        if out[-1] != len(self.windows) - 1:
            out.append(len(self.windows) - 1)
        return sorted(out, key=lambda i: self.speeds[i])      # in speed: neighbours are neighbours

    # the model -----------------------------------------------------------------------
    def interpolation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(the anchor below each window, the window's fraction of the way to the next
        anchor, that anchor), in speed; anchors are in speed order."""
        speeds = self.speeds[self.anchors]
        if len(speeds) == 1:
            zero = np.zeros(len(self.speeds), int)
            return zero, np.zeros(len(self.speeds)), zero
        j = np.clip(np.searchsorted(speeds, self.speeds) - 1, 0, len(speeds) - 2)
        frac = np.clip((self.speeds - speeds[j]) / (speeds[j + 1] - speeds[j]), 0.0, 1.0)
        return j, frac, j + 1

    def phases(self) -> np.ndarray:
        """e^{j ((k + 2 m) theta0 + 2 m phi)} per window and line (windows, nodes)."""
        theta0 = np.array([w.theta0 for w in self.windows])
        return np.exp(1j * (np.outer(theta0, self.angle_order) + np.outer(self.pull_phase, self.pull_order)))

    def anchor_coefficients(self, machine, names) -> np.ndarray:
        """The steady state's line coefficients at each anchor, at rotor angle 0
        (anchors, nodes, 4). They do not move with the alignment, so the last few models'
        are kept: a fit that aligns at fixed parameters computes them once."""
        def compute():
            eff = build_effects(machine, added_effects(names))
            models = [m.with_inputs(eff) for m in self.anchor_models(machine, eff, names)]
            return np.array([self.windows[0].coefficients(SteadyState(
                machine, eff, self.speeds[i], self.windows[i].slip, 0.0, self.M, alpha=self.alphas[i], model=model))
                for i, model in zip(self.anchors, models)])

        key = (tuple(names), json.dumps(machine.data, sort_keys=True, default=str))
        return kept(self._anchor_cache, key, compute)

    def anchor_models(self, machine, eff: dict, names) -> list[LinearModel]:
        """The linear model at each anchor, kept for the models that differ only in their
        inputs (INPUT_TERMS: a balance state's or a runout's linear solve builds each once)."""
        inputs_only = {n for n, e in eff.items() if all(isinstance(t, INPUT_TERMS) for t in e.linear_part())}
        data = {**machine.data, "effects": {n: p for n, p in machine.data.get("effects", {}).items()
                                            if n not in inputs_only}}
        key = (tuple(names), json.dumps(data, sort_keys=True, default=str))
        return kept(self._model_cache, key,
                    lambda: [LinearModel(machine, eff, self.speeds[i], self.windows[i].slip) for i in self.anchors])

    def coefficients(self, machine, names) -> np.ndarray:
        """Each window's line coefficients (windows, nodes, 4) at its aligned rotor angle."""
        at_anchor = self.anchor_coefficients(machine, names)
        below, frac, above = self.weights
        Y = at_anchor[below] * (1 - frac)[:, None, None] + at_anchor[above] * frac[:, None, None]
        return Y * self._phases[:, :, None]

    def stack(self) -> None:
        """The windows' projections and Gram matrices gathered onto the anchors (after each
        alignment). Window w's coefficients are P_w (c_w Y_a + d_w Y_b), P_w its lines'
        phases, (c_w, d_w) = (1 - f, f) its interpolation between anchors a and b = a + 1,
        so its squared error's terms add up per anchor: the projections
        B~_a = sum c conj(P) B (and d for the anchor above), and the Gram matrices
        Q_aa = sum c^2 G~, Q_ab = sum c d G~, Q_bb = sum d^2 G~, G~ = P^H G P. A trial
        then costs the anchors' work, not the windows'."""
        self._phases = self.phases()
        below, frac, above = self.weights
        c, d = 1 - frac, frac
        P = self._phases
        B = np.array([w.B for w in self.windows]) * P.conj()[:, :, None]
        G = np.array([w.G for w in self.windows]) * P.conj()[:, :, None] * P[:, None, :]
        n_anchors, n_windows = len(self.anchors), len(self.windows)

        def gathered(weights_below, weights_above, X):
            """sum over windows of weight x X, onto the anchors below and above each (anchors, ...)."""
            to_anchor = np.zeros((n_anchors, n_windows))
            np.add.at(to_anchor, (below, np.arange(n_windows)), weights_below)
            np.add.at(to_anchor, (above, np.arange(n_windows)), weights_above)
            return (to_anchor @ X.reshape(n_windows, -1)).reshape((n_anchors,) + X.shape[1:])

        self._B = gathered(c, d, B)
        self._Q_diag = gathered(c * c, d * d, G)
        self._Q_up = gathered(c * d, np.zeros(n_windows), G)[:-1] if n_anchors > 1 else G[:0]   # Q_(a, a+1)

    def apply_Q(self, Y: np.ndarray) -> np.ndarray:
        """Q Y for anchor coefficients Y (..., anchors, nodes, 4): Q block tridiagonal."""
        out = self._Q_diag @ Y
        if len(self._Q_up):
            out[..., :-1, :, :] += self._Q_up @ Y[..., 1:, :, :]
            out[..., 1:, :, :] += np.conj(np.swapaxes(self._Q_up, -1, -2)) @ Y[..., :-1, :, :]
        return out

    def sse(self, machine, names) -> np.ndarray:
        return self.sse_of(self.anchor_coefficients(machine, names))

    def sse_of(self, Y: np.ndarray) -> np.ndarray:
        """Squared error per channel of the anchors' coefficients Y (anchors, nodes, 4), summed over the windows."""
        cross = np.real(np.sum(self._B.conj() * Y, axis=(0, 1)))
        quad = np.real(np.sum(Y.conj() * self.apply_Q(Y), axis=(0, 1)))
        return self.power_channels - 2 * cross + quad

    def signals(self, machine, names) -> np.ndarray:
        return np.concatenate([w.readings_of(Y) for w, Y in zip(self.windows, self.coefficients(machine, names))],
                              axis=1)

    def lines(self, machine, names):
        """The lines of the window where the record is largest (the evidence reads them)."""
        i = int(np.argmax([w.measured_power for w in self.windows]))
        return self.windows[i].nu / (2 * np.pi), self.coefficients(machine, names)[i]

    # the alignment: the whole ramp's ---------------------------------------------------
    def shift_bounds(self) -> tuple[()]:
        """None searched with the parameters: a ramp's thousands of keyphasor pulses leave
        little of its angle open, and each shift costs every window's Gram matrix. The
        alignment is fitted by ``align`` (the diagnosis aligns the model as given and each
        model it adopts), within the keyphasor's bounds (``keyphasor_bounds``)."""
        return ()

    def keyphasor_bounds(self) -> tuple[float, float]:
        return self._bounds

    def set_shift(self, x) -> None:
        """Nothing to set (no searched shifts); ``align`` moves the alignment."""

    def move_to(self, x) -> None:
        """Align by x = (angle shift, omega shift) in units of the keyphasor's bounds."""
        dth_max, dw_max = self._bounds
        self.position = (float(x[0]), float(x[1]))
        dth, dw = self.position[0] * dth_max, self.position[1] * dw_max
        for w in self.windows:
            w.set_alignment(dth + dw * (w.tc - self.tc), dw)
        self.stack()

    def alignment(self) -> dict:
        dth_max, dw_max = self._bounds
        return {"angle_shift_rad": self.position[0] * dth_max, "omega_shift_rad_s": self.position[1] * dw_max}

    def align(self, machine, names) -> dict:
        from scipy.optimize import minimize
        def sse(x):
            self.move_to(x)
            return float(np.sum(self.sse(machine, names)))

        start = np.array(self.position)
        r = minimize(sse, start, method="Nelder-Mead", bounds=[(-1, 1), (-1, 1)],
                     options={"initial_simplex": [start, start + [0.3, 0], start + [0, 0.3]], "xatol": ALIGN_TOL,
                              "fatol": 0, "maxfev": ALIGN_TRIALS})
        self.move_to(r.x)
        return self.alignment()

    # linear parameters -----------------------------------------------------------------
    def normal_equations(self, model, names, n, step):
        """As the harmonic evaluator's, on the anchors' coefficients and the gathered terms."""
        zero = np.zeros(n)
        Y0 = self.anchor_coefficients(model(zero), names)
        columns = []
        for k in range(n):
            x = zero.copy()
            x[k] = step
            columns.append((self.anchor_coefficients(model(x), names) - Y0) / step)
        D = np.array(columns)                                # (n, anchors, nodes, 4)
        QD = self.apply_Q(D).reshape(n, -1)
        flat = D.reshape(n, -1).conj()
        H = np.real(flat @ QD.T)
        g = np.real(flat @ (self._B - self.apply_Q(Y0)).reshape(-1))
        return H, g
