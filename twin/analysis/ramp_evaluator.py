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

The steady state is computed at anchor speeds only, spaced evenly in ln(speed) by at most
ANCHOR_SPEED_STEP over the windows' range (each anchor's slip and acceleration those of
the windows at its speed), and interpolated between them by the cubic through the four
nearest, each line's coefficient brought to a common rotor angle first: line (k, m) of a
steady state at rotor angle theta0 is that at 0 times e^{j (k + 2 m) theta0}, and a window
whose pull axis is ahead of what its own slip implies (the slip's integral since the
record's start) by phi gains e^{2 j m phi}. On the reference machine from 1500 to 3000 rpm
the cubic through anchors 3% apart misses the lines by at most 1.5e-3 of the largest
(7e-4 RMS), a quarter of what straight lines between anchors 2% apart missed (6e-3) with
two thirds of the anchors; against the independent plant (tests/plant.py) the windows'
error is then the response's lag behind the sweep (the diagnosis counts it in the
model's floor, twin.analysis.diagnosis.problem). A record that sweeps back and forth
reads its anchors' slip and acceleration from the windows at that speed, of either sweep.

The alignment is that of the whole ramp (the keyphasor's bounds for all of it; an angle
at mid-record, a drift of omega and, where the angle through the keyphasor is a
polynomial of p terms, its p - 2 terms past them: Legendre's P_2.. over the record,
``angle_term_bounds``), which each window reads at its own time; the windows' terms are
gathered onto the anchors as moments in the drift at each anchor, so an alignment costs
the anchors' work (``gather``). All shifts only turn each window's lines, so a fit holds
them among its unknowns, their columns exact (``turned_equations``):
each candidate is fitted at its own alignment, not at the model's as given (a pull fitted
at another model's alignment left a misalignment that an attenuated pull took up).

Quasi-steady holds while a mode's transient (decaying in 1/(zeta omega_n)) is short
against the time the 1X line takes to cross its half-power band (2 zeta omega_n / alpha):
the sweep rate eta = alpha / (2 zeta^2 omega_n^2) small (``sweep_rate``). Above
QUASI_STEADY_ETA the diagnosis falls back to MuJoCo runs (twin.analysis.evaluate).
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.evaluator import (Evaluator, added_effects, equilibrated_solve, keyphasor_shift_bounds, kept,
                                     linear_model)
from twin.analysis.harmonic_evaluator import taylor_order
from twin.analysis.ramp_windows import power_of, unit_powers, window_terms
from twin.effects import build_effects
from twin.linear.harmonic import M_DEFAULT, SteadyStates
from twin.linear.model import LinearModel, model_key

REVS_PER_WINDOW = 4          # a window holds at most this many revolutions,
WINDOW_SPEED_CHANGE = 0.005  # the speed changes by at most this share within it,
WINDOW_BANDWIDTH_SHARE = 0.007  # and by at most this share of the narrowest mode's half-power half-width zeta omega_n
MIN_WINDOW_SAMPLES = 32      # but it holds at least this many samples
ANCHOR_SPEED_STEP = 0.03     # the most relative speed between the anchors the steady state is computed at
ANCHOR_SPAN = 4              # anchors a window's lines are interpolated from (a cubic)
QUASI_STEADY_ETA = 0.05      # the largest sweep rate alpha / (2 zeta^2 omega_n^2) served
ALIGN_TOL = 0.02             # the alignment's tolerance, in units of the keyphasor's bounds (``align``)
ALIGN_STEPS = 6              # and its most Gauss-Newton steps
MAX_SHIFT_ORDER = 24         # the most terms of the anchors' expansion in the omega shift (beyond: summed exactly)
SIGNALS_KEPT = 2             # models whose readings over the whole ramp are kept
READING_BLOCK = 16384         # samples the readings are summed over at a time (``readings_of``)
ANGLE_TERMS_FROM = 2         # the alignment's angle terms past the drift: Legendre's P_2, P_3, ..
ANGLE_TERM_SIGMAS = 4        # each term's bound, in its standard deviations from the crossings' quantisation


def angle_term_bounds(meas) -> tuple[float, ...]:
    """Bounds (rad) on the terms of the rotor angle's error past the drift, P_2.. of time
    over the record: the angle through the keyphasor's crossings is a polynomial of p terms
    (measurement.rotor_angle, up to degree 5 on a ramp), so its error is one too, and the
    alignment's angle and drift take up its first two. Each crossing is known to
    h/sqrt(12) of time; the least-squares coefficient of P_j over n crossings then has a
    standard deviation of omega_max h / sqrt(12) sqrt((2 j + 1) / n). A sweep's crossings
    err alike where a revolution passes near a whole number of samples (the angle's error
    on the plant's 2 kHz ramps 1.6 times what independent errors give), so the bound is
    ANGLE_TERM_SIGMAS of them. Empty when the angle is a line or not a polynomial."""
    terms = int(meas.meta.get("angle_terms", 2))
    if not str(meas.meta.get("angle_fit", "")).startswith("polynomial") or terms <= 2 or "keyphasor" not in meas:
        return ()
    n = max(int(np.sum(meas["keyphasor"] > 0)), 1)
    omega_max = float(np.max(np.abs(meas["speed_rpm"]))) * math.pi / 30
    sigma = omega_max * meas.step / math.sqrt(12)
    return tuple(ANGLE_TERM_SIGMAS * sigma * math.sqrt((2 * j + 1) / n)
                 for j in range(ANGLE_TERMS_FROM, ANGLE_TERMS_FROM + terms - 2))


def window_bounds(meas, max_change: float = math.inf) -> list[tuple[int, int]]:
    """Sample ranges [a, b) of the windows, covering the record; ``max_change``: the most
    the speed may change within one, rad/s (besides WINDOW_SPEED_CHANGE of it). A line's
    coefficient is held constant over a window: near a mode it changes by about
    d omega / (zeta omega_n) of itself, and a linear change leaves 1/sqrt(12) of it."""
    theta, t = meas["theta"], meas.t
    omega = np.maximum(np.abs(np.gradient(theta, t)), 1e-9)
    out, a, n = [], 0, len(t)
    while a < n:
        ahead = 4 * MIN_WINDOW_SAMPLES           # looked at, doubled until a window closes in it
        while True:
            stop = min(n, a + ahead)
            revs = np.abs(theta[a:stop] - theta[a]) / (2 * np.pi)
            change = np.abs(omega[a:stop] - omega[a])
            over = np.nonzero((revs > REVS_PER_WINDOW) | (change > WINDOW_SPEED_CHANGE * omega[a])
                              | (change > max_change))[0]
            if len(over) or stop == n:
                break
            ahead *= 2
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


class RampEvaluator(Evaluator):
    kind = "harmonic windows"
    fast = True
    #: one: a trial costs the anchors' work (milliseconds, several times a steady record's),
    #: and on the independent plant's spin-downs (anisotropy, pulls x1.4 and x2.5, 3000 ->
    #: 1500 and 2400 rpm) refining the second-best start never gained 0.002 noise variances
    refine_starts = 1
    max_trials = 600

    def __init__(self, meas, M: int = M_DEFAULT, max_change: float = math.inf):
        """``max_change``: the most the speed may change within a window, rad/s
        (``window_speed_change`` of the machine)."""
        self.meas, self.M = meas, M
        self.tc = 0.5 * float(meas.t[0] + meas.t[-1])
        self.half_span = max(0.5 * float(meas.t[-1] - meas.t[0]), meas.step)
        self._bounds = (*keyphasor_shift_bounds(meas), *angle_term_bounds(meas))
        measured = meas.displacements()
        kept = np.ones(len(meas)) if meas.mask is None else meas.mask.astype(float)
        self.offset = (measured * kept).sum(axis=1) / kept.sum()    # the probe offsets: the record's mean
        self.windows = window_terms(meas, window_bounds(meas, max_change), self.offset, M)
        self.speeds = self.windows.omega
        self.alphas = self.windows.alpha
        self.pull_phase = self.pull_offsets()
        self.anchor_speeds, self.anchor_slips, self.anchor_alphas = self.anchor_points()
        self.power_channels = np.sum(self.windows.power_channels, axis=0)
        self.measured_power = float(np.sum(self.power_channels))
        nodes = self.windows.nodes
        self.node_index = self.windows.index
        self.angle_order = np.array([k + 2 * m for k, m in nodes], float)    # line (k, m) turns as e^{j (k + 2 m) theta0}
        self.pull_order = np.array([2 * m for _, m in nodes], float)
        self.weights = self.interpolation()
        self._anchor_cache: dict[tuple, np.ndarray] = {}
        self._model_cache: dict[tuple, LinearModel] = {}
        self._signals_cache: dict[tuple, np.ndarray] = {}
        self.tau = self.windows.tc - self.tc     # each window's time from mid-record, s
        self.base_phases = self.phases()
        self.gather()
        self.position = None
        self.move_to(np.zeros(len(self._bounds)))     # the alignment, in units of the keyphasor's bounds

    def pull_offsets(self) -> np.ndarray:
        """phi per window: how far the pull axis (pi times the slip's integral since the
        record's start) is ahead of what the window's own line of it holds."""
        t, f = self.meas.t, np.asarray(self.meas["slip_hz"], float)
        F = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])
        out = []
        for a, n, slip in zip(self.windows.starts, self.windows.lengths, self.windows.slip):
            tw, Fw = t[a:a + n], F[a:a + n] - F[a]
            out.append(math.pi * F[a] + math.pi * float(np.mean(Fw - slip * tw)))
        return np.array(out)

    def anchor_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(speeds rad/s, slips Hz, accelerations rad/s^2) of the anchors: evenly spaced in
        ln(speed), at most ANCHOR_SPEED_STEP apart, over the windows' speeds; the slip and
        acceleration those of the windows at each speed (interpolated in speed order)."""
        lo, hi = float(np.min(self.speeds)), float(np.max(self.speeds))
        n = 1 if hi <= lo else int(math.ceil(math.log(hi / lo) / ANCHOR_SPEED_STEP)) + 1
        speeds = np.exp(np.linspace(math.log(lo), math.log(hi), n)) if n > 1 else np.array([lo])
        order = np.argsort(self.speeds)
        slips = np.interp(speeds, self.speeds[order], self.windows.slip[order])
        return speeds, slips, np.interp(speeds, self.speeds[order], self.alphas[order])

    # the model -----------------------------------------------------------------------
    def interpolation(self) -> tuple[np.ndarray, np.ndarray]:
        """(the first of the anchors each window's lines are interpolated from (windows,),
        their weights (windows, span)): Lagrange's cubic in ln(speed) through the
        ANCHOR_SPAN nearest anchors (fewer when there are fewer)."""
        x_a, x_w = np.log(self.anchor_speeds), np.log(self.speeds)
        span = min(ANCHOR_SPAN, len(x_a))
        first = np.clip(np.searchsorted(x_a, x_w) - span // 2, 0, len(x_a) - span)
        points = x_a[first[:, None] + np.arange(span)]            # (windows, span)
        weights = np.ones((len(x_w), span))
        for i in range(span):
            for j in range(span):
                if i != j:
                    weights[:, i] *= (x_w - points[:, j]) / (points[:, i] - points[:, j])
        return first, weights

    def phases(self) -> np.ndarray:
        """e^{j ((k + 2 m) theta0 + 2 m phi)} per window and line (windows, nodes), at the
        keyphasor's angle (theta0 each window's own)."""
        theta0 = self.windows.theta0
        return np.exp(1j * (np.outer(theta0, self.angle_order) + np.outer(self.pull_phase, self.pull_order)))

    def anchor_coefficients(self, machine, names) -> np.ndarray:
        """The steady state's line coefficients at each anchor, at rotor angle 0
        (anchors, nodes, 4), all anchors in one batched solve (SteadyStates) of the
        linear model at the middle anchor (the others' follow from it,
        LinearModel.speed_changes). They do not move with the alignment, so the last few
        models' are kept: a fit that aligns at fixed parameters computes them once."""
        eff = build_effects(machine, added_effects(names))

        def compute():
            middle = len(self.anchor_speeds) // 2
            model = linear_model(self._model_cache, machine, eff, self.anchor_speeds[middle], self.anchor_slips[middle])
            states = SteadyStates(model, self.anchor_speeds, self.anchor_slips, self.anchor_alphas, 0.0, self.M)
            out = np.zeros((len(self.anchor_speeds), len(self.windows.nodes), 4), complex)
            out[:, [self.node_index[n] for n in states.nodes]] = states.Y
            return out

        return kept(self._anchor_cache, model_key(machine, eff), compute)

    def coefficients(self, machine, names) -> np.ndarray:
        """Each window's line coefficients (windows, nodes, 4) at its aligned rotor angle."""
        return self.interpolated(self.anchor_coefficients(machine, names)) * self._phases[:, :, None]

    def interpolated(self, at_anchor: np.ndarray) -> np.ndarray:
        """The windows' coefficients (windows, ...) from the anchors' (anchors, ...), before
        their phases."""
        first, weights = self.weights
        extra = (None,) * (at_anchor.ndim - 1)
        return sum(at_anchor[first + i] * weights[(slice(None), i, *extra)] for i in range(weights.shape[1]))

    # the windows' terms gathered onto the anchors ----------------------------------------
    def gather(self) -> None:
        """The windows' projections and Gram matrices gathered onto the anchors, as moments
        of the alignment's omega shift. Window w's coefficients are P_w sum_i W_wi Y_(f_w + i),
        P_w its lines' phases, W_wi its interpolation weights on the anchors f_w, f_w + 1, ..
        (``interpolation``), so its squared error's terms add up per anchor: the
        projections B~_a = sum_w W_wa conj(P_w) B_w and the Gram matrices between anchors a
        and a + j, Q_aj = sum_w W_wa W_w(a+j) G~_w, G~ = P^H G P, j = 0..span - 1 (Q is
        block banded). A trial then costs the anchors' work, not the windows'.

        The alignment (an angle dth at mid-record, an omega shift dw) turns line n of
        window w by e^{j o_n (dth + dw tau_w)}, o_n = k + 2 m, tau_w its time from
        mid-record; within a window the shift's o_n dw (t - t_w) is left out (at most
        11 dw T_w / 2, ~1e-3 rad on a 20 s ramp's keyphasor bounds). Each anchor's sums are
        kept as moments in dw about the anchor's own mean time tau_a,
        sum_r (j o dw)^r / r! sum_w weight G~ (tau_w - tau_a)^r, so an alignment whose
        angle is a line costs no new sums; where the terms needed pass MAX_SHIFT_ORDER (a
        keyphasor with long gaps) the sums are taken anew at each alignment. An alignment
        with the angle's terms past the drift (``angle_term_bounds``: an angle a(tau) that
        is no line, whose curvature the moments do not hold) sums each window's own turn
        e^{j o a(tau_w)} (``turned_sum``)."""
        P = self.base_phases
        self._B_w = self.windows.B * P.conj()[:, :, None]
        self._G_w = self.windows.G * P.conj()[:, :, None] * P[:, None, :]
        first, weights = self.weights
        span = weights.shape[1]
        self._entries = {"B": (first[:, None] + np.arange(span), weights)}    # (row anchors, weights) per window
        for j in range(span):
            self._entries[j] = (first[:, None] + np.arange(span - j), weights[:, :span - j] * weights[:, j:])
        rows, w = self._entries[0]
        total = np.bincount(rows.ravel(), w.ravel(), minlength=len(self.anchor_speeds))
        self.tau_anchor = (np.bincount(rows.ravel(), (w * self.tau[:, None]).ravel(), minlength=len(total))
                           / np.where(total != 0, total, 1.0))
        rows_b = self._entries["B"][0]
        #: the turn's largest rate within an anchor's windows per unit drift (2 o_max spread)
        self.turn_reach = 2 * float(np.max(np.abs(self.angle_order))) * float(
            np.max(np.abs(self.tau[:, None] - self.tau_anchor[rows_b]), initial=0.0))
        self._moments_held, self._window_gram = {}, {}
        #: the angle terms' shapes at the anchors, their slopes there, and at the windows
        self.term_shapes = (self.angle_terms(self.tau_anchor), self.angle_terms(self.tau_anchor, slope=True),
                            self.angle_terms(self.tau))

    # the angle's terms past the drift ----------------------------------------------------
    def angle_terms(self, tau: np.ndarray, slope: bool = False) -> np.ndarray:
        """The angle terms' shapes at times ``tau`` from mid-record (terms, len): Legendre's
        P_2.. of tau over half the record's span; with ``slope`` their d/dtau, 1/s."""
        x = np.asarray(tau, float) / self.half_span
        out = []
        for j in range(ANGLE_TERMS_FROM, ANGLE_TERMS_FROM + len(self._bounds) - 2):
            P = np.polynomial.legendre.Legendre.basis(j)
            out.append(P.deriv()(x) / self.half_span if slope else P(x))
        return np.array(out).reshape(-1, np.size(x))

    def turn_order(self, name) -> np.ndarray:
        """d (phase) / d (the alignment's angle) of term ``name``'s entries: -o for the
        projections (nodes, 4), o_m - o_n for the Gram matrices (nodes, nodes)."""
        o = self.angle_order
        return -o[:, None] * np.ones(4)[None] if name == "B" else o[None, :] - o[:, None]

    def gathered(self, name, r: int, held: np.ndarray | None = None) -> np.ndarray:
        """Moment r of term ``name`` ("B", or j for the Gram matrices between anchors a and
        a + j) per anchor a: sum_w weight (tau_w - tau_a)^r / r! X_w. ``held``: a Gram
        matrix's on these lines only."""
        X = self._B_w if name == "B" else (self._G_w if held is None else self.window_gram(held))
        rows = self._entries[name][0]
        dt = self.tau[:, None] - self.tau_anchor[rows]            # (windows, anchors of each)
        return self.onto_anchors(name, X, dt ** r / math.factorial(r))

    def onto_anchors(self, name, X: np.ndarray, factor=1.0) -> np.ndarray:
        """sum_w weight factor X_w per anchor (anchors, ...) of the windows' terms X
        (windows, ...), with the entries of term ``name`` (``gather``); ``factor`` per entry
        (windows, anchors of each) or one for all."""
        from scipy.sparse import csr_matrix
        rows, weights = self._entries[name]
        windows = np.repeat(np.arange(len(self.windows)), rows.shape[1])
        shape = (len(self.anchor_speeds), len(self.windows))
        to_anchor = csr_matrix(((weights * factor).ravel(), (rows.ravel(), windows)), shape=shape)
        return (to_anchor @ X.reshape(len(X), -1)).reshape((shape[0],) + X.shape[1:])

    def stack(self, dth: float, dw: float, terms=()) -> None:
        """The gathered terms at the alignment (dth rad, dw rad/s, the angle terms' rad):
        from the moments, e^{j o a(tau_a)} sum_r (j o a'(tau_a))^r T_r (o the lines' order,
        negated for the projections, their difference for the Gram matrices; a(tau) the
        alignment's angle at tau, a' its drift there: dw and the terms' slopes). The Gram
        matrices are summed only on the lines a model holds, when one asks
        (``held_blocks``)."""
        terms = np.asarray(terms, float)
        at_anchors, slopes, at_windows = self.term_shapes
        self._alignment = (dth + dw * self.tau_anchor + terms @ at_anchors, dw + terms @ slopes)
        self._window_angle = dth + dw * self.tau + terms @ at_windows
        self._curved = bool(np.any(terms))     # the angle is no line: its sums are taken window by window
        self._turn = np.exp(1j * np.outer(self._window_angle, self.angle_order))   # each window's lines, from the base
        self._B = self.stacked("B", None)
        self._phases = self.base_phases * self._turn
        self._held = {}         # the Gram blocks on subsets of the lines (held_blocks)

    def stacked(self, name, held: np.ndarray | None) -> np.ndarray:
        """Term ``name`` at the present alignment; a Gram matrix's on the lines ``held``.
        Where the angle terms past the drift are not zero (the moments hold the angle's line
        about each anchor, not its curvature), or the drift needs more than MAX_SHIFT_ORDER
        of the moments, each window's own turn (``turned_sum``)."""
        angle, drift = self._alignment       # at each anchor
        needed = taylor_order(self.turn_reach * float(np.max(np.abs(drift))))
        if self._curved or needed > MAX_SHIFT_ORDER:
            return self.turned_sum(name, held)
        order = self.turn_order(name)
        if held is not None:
            order = order[np.ix_(held, held)]
        turn = np.exp(1j * order[None] * angle[:, None, None])
        moments = self.held_moments(name, held, needed)
        x, power = 1j * order[None] * drift[:, None, None], 1.0
        total = np.zeros_like(moments[0])
        for moment in moments:
            total += power * moment
            power = power * x
        return turn * total

    def turned_sum(self, name, held: np.ndarray | None) -> np.ndarray:
        """Term ``name`` (on the lines ``held``) at the present alignment, exactly: each window's
        own terms turned by e^{j o a(tau_w)} and summed onto its anchors with their weights."""
        turn = self._turn if held is None else self._turn[:, held]        # e^{j o a(tau_w)} (windows, lines)
        if name == "B":
            turned = self._B_w * np.conj(turn)[:, :, None]
        else:      # entry (n, m) turns by e^{j (o_m - o_n) a}
            X = self._G_w if held is None else self.window_gram(held)
            turned = X * np.conj(turn)[:, :, None] * turn[:, None, :]
        return self.onto_anchors(name, turned)

    def held_moments(self, name, held: np.ndarray | None, order: int) -> list[np.ndarray]:
        """Moments 0..order of term ``name`` (on the lines ``held``), kept for each set of
        lines and gathered as far as an alignment has needed them (the order follows the
        drift at hand, ``stacked``: the angle terms' bounds allow drifts that a Taylor
        series at their bounds would need tens of terms for)."""
        kept_moments = self._moments_held.setdefault((name, None if held is None else held.tobytes()), [])
        while len(kept_moments) <= order:
            kept_moments.append(self.gathered(name, len(kept_moments), held=held))
        return kept_moments[:order + 1]

    def apply_Q(self, Y: np.ndarray) -> np.ndarray:
        """Q Y for anchor coefficients Y (..., anchors, nodes, 4): Q block banded,
        (Q Y)_a = sum_j Q_j[a] Y_(a+j) + sum_(j>0) Q_j[a-j]^H Y_(a-j). Only the lines Y
        holds are multiplied (a model without a pull holds 2 of the 54)."""
        held = np.nonzero(np.any(Y != 0, axis=tuple(i for i in range(Y.ndim) if i != Y.ndim - 2)))[0]
        blocks = self.held_blocks(held)
        Y_held = Y[..., held, :]
        n = Y.shape[-3]
        part = blocks[0] @ Y_held
        for j, Q in enumerate(blocks[1:], start=1):
            part[..., :n - j, :, :] += Q[:n - j] @ Y_held[..., j:, :, :]
            part[..., j:, :, :] += np.conj(np.swapaxes(Q[:n - j], -1, -2)) @ Y_held[..., :n - j, :, :]
        out = np.zeros_like(Y, dtype=complex)
        out[..., held, :] = part
        return out

    def held_blocks(self, held: np.ndarray) -> list[np.ndarray]:
        """The Q_j on the lines ``held`` only, kept until the alignment moves."""
        key = held.tobytes()
        if key not in self._held:
            self._held[key] = [self.stacked(j, held) for j in range(len(self._entries) - 1)]
        return self._held[key]

    def sse(self, machine, names) -> np.ndarray:
        return self.sse_of(self.anchor_coefficients(machine, names))

    def sse_of(self, Y: np.ndarray) -> np.ndarray:
        """Squared error per channel of the anchors' coefficients Y (anchors, nodes, 4), summed over the windows."""
        cross = np.real(np.sum(self._B.conj() * Y, axis=(0, 1)))
        quad = np.real(np.sum(Y.conj() * self.apply_Q(Y), axis=(0, 1)))
        return self.power_channels - 2 * cross + quad

    def signals(self, machine, names) -> np.ndarray:
        """The windows' readings, the last few models' kept (every candidate's evidence reads
        the model it is fitted on top of, at the same alignment)."""
        def compute():
            out = self.readings_of(self.coefficients(machine, names))
            out.flags.writeable = False
            return out

        key = model_key(machine, build_effects(machine, added_effects(names)))
        return kept(self._signals_cache, None if key is None else (key, self.position), compute, SIGNALS_KEPT)

    def readings_of(self, Y: np.ndarray) -> np.ndarray:
        """The readings (4, N) over the whole ramp of the windows' line coefficients Y
        (windows, nodes, 4): line (k, m) of a window is a^k b^m at its samples
        (WindowTerms), all windows at once, a stretch of whole windows (about
        READING_BLOCK samples) at a time; only the lines Y holds are summed."""
        windows = self.windows
        held = np.nonzero(np.any(Y != 0, axis=(0, 2)))[0]
        nodes = [windows.nodes[n] for n in held]
        k_max, m_max = (max((abs(x[i]) for x in nodes), default=0) for i in (0, 1))
        out = np.zeros((4, len(windows.a)))
        for first, last in self.reading_blocks():
            a0, a1 = windows.starts[first], windows.starts[last - 1] + windows.lengths[last - 1]
            powers_a, powers_b = unit_powers(windows.a[a0:a1], k_max), unit_powers(windows.b[a0:a1], m_max)
            lengths = windows.lengths[first:last]
            part = out[:, a0:a1]
            for n, (k, m) in zip(held, nodes):
                line = power_of(powers_a, k) * power_of(powers_b, m)
                per_sample = np.repeat(Y[first:last, n, :].T, lengths, axis=1)     # (4, samples)
                part += line.real * per_sample.real - line.imag * per_sample.imag
        return out

    def reading_blocks(self) -> list[tuple[int, int]]:
        """Runs [first, last) of whole windows of about READING_BLOCK samples each."""
        ends = np.cumsum(self.windows.lengths)
        cuts = np.searchsorted(ends, np.arange(READING_BLOCK, ends[-1], READING_BLOCK), side="right")
        bounds = [0, *dict.fromkeys(int(c) for c in cuts if 0 < c < len(ends)), len(ends)]
        return list(zip(bounds[:-1], bounds[1:]))

    def lines(self, machine, names):
        """The lines of the window where the record is largest (the evidence reads them)."""
        i = int(np.argmax(np.sum(self.windows.power_channels, axis=1)))
        return self.windows.nu(i) / (2 * np.pi), self.coefficients(machine, names)[i]

    # the alignment: the whole ramp's ---------------------------------------------------
    def shift_bounds(self) -> tuple[float, ...]:
        """The keyphasor's bounds on the angle at mid-record (rad), on omega (rad/s), those
        of the whole ramp, and on the angle's terms past them (rad, ``angle_term_bounds``).
        All only turn each window's lines, by e^{j o a(tau_w)}, so a fit holds them among
        its unknowns with exact columns (``turning_shifts``, ``normal_equations``), and a
        move costs the gathered moments' sum, not the windows'."""
        return self._bounds

    def turning_shifts(self) -> tuple[int, ...]:
        return tuple(i for i, b in enumerate(self._bounds) if b > 0)

    @property
    def shift(self) -> tuple[float, ...]:
        return self.position

    def set_shift(self, x) -> None:
        """Align by x = (angle shift, omega shift, angle terms) in units of the bounds; an
        empty x keeps it."""
        if len(x):
            self.move_to(x)

    def move_to(self, x) -> None:
        """Align by x = (angle shift, omega shift, angle terms) in units of the keyphasor's bounds."""
        position = tuple(float(v) for v in x)
        if self.position == position:
            return
        self.position = position
        values = np.array(position) * np.array(self._bounds)
        self.stack(values[0], values[1], values[2:])

    def alignment(self) -> dict:
        values = np.array(self.position) * np.array(self._bounds)
        out = {"angle_shift_rad": float(values[0]), "omega_shift_rad_s": float(values[1])}
        if len(values) > 2:
            out["angle_terms_rad"] = [float(v) for v in values[2:]]
        return out

    def align(self, machine, names) -> dict:
        """Gauss-Newton in the shifts (``normal_equations`` with no parameters), each step
        kept only if it lowers the squared error, until a step moves less than ALIGN_TOL of
        the bounds (at most ALIGN_STEPS steps); within the bounds."""
        sse = float(np.sum(self.sse(machine, names)))
        turning = list(self.turning_shifts())
        for _ in range(ALIGN_STEPS if turning else 0):
            step = np.zeros(len(self._bounds))
            step[turning] = equilibrated_solve(*self.normal_equations(lambda x: machine, names, 0, 1.0, turning=True))
            before = self.position
            self.move_to(np.clip(np.array(before) + step, -1.0, 1.0))
            moved = float(np.max(np.abs(np.array(self.position) - before)))
            sse_new = float(np.sum(self.sse(machine, names)))
            if sse_new >= sse:
                self.move_to(before)
                break
            sse = sse_new
            if moved < ALIGN_TOL:
                break
        return self.alignment()

    # linear parameters -----------------------------------------------------------------
    def normal_equations(self, model, names, n, step, turning: bool = False):
        """As the harmonic evaluator's, on the anchors' coefficients and the gathered terms.
        With ``turning`` the turning shifts follow as unknowns (units of their bounds), and
        the equations are taken on the windows' own terms (``turned_equations``)."""
        zero = np.zeros(n)
        Y0 = self.anchor_coefficients(model(zero), names)
        columns = []
        for k in range(n):
            x = zero.copy()
            x[k] = step
            columns.append((self.anchor_coefficients(model(x), names) - Y0) / step)
        if turning:
            return self.turned_equations(Y0, columns)
        D = np.array(columns).reshape((n,) + Y0.shape)       # (n, anchors, nodes, 4)
        QD = self.apply_Q(D).reshape(n, -1)
        flat = D.reshape(n, -1).conj()
        H = np.real(flat @ QD.T)
        g = np.real(flat @ (self._B - self.apply_Q(Y0)).reshape(-1))
        return H, g

    def turned_equations(self, Y0: np.ndarray, columns: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Normal equations in the anchors' columns and the turning shifts, at the present
        alignment, on the windows' own terms (the gathered ones' sources, ``gather``): window
        w's coefficients are its interpolated anchors turned by e^{j o a(tau_w)},
        a(tau) = dth + dw tau + sum_j c_j P_j(tau), so the shifts' columns are j o Y_w dth_max, j o tau_w Y_w dw_max and j o P_j(tau_w)
        Y_w c_j,max (per unit). Only the lines the model or a column holds are summed."""
        dth_max, dw_max = self._bounds[:2]
        at_anchor = np.array([Y0, *columns])                 # (1 + columns, anchors, nodes, 4)
        held = np.nonzero(np.any(at_anchor != 0, axis=(0, 1, 3)))[0]
        windows = self.interpolated(np.moveaxis(at_anchor[:, :, held], 0, 1)) * self._turn[:, None, held, None]
        Y, D = windows[:, 0], list(np.moveaxis(windows[:, 1:], 1, 0))   # (windows, held, 4) each
        jo_Y = 1j * self.angle_order[held][None, :, None] * Y
        shift_columns = (jo_Y * dth_max, jo_Y * self.tau[:, None, None] * dw_max,
                         *[jo_Y * (shape * bound)[:, None, None]
                           for shape, bound in zip(self.term_shapes[2], self._bounds[2:])])
        D += [shift_columns[i] for i in self.turning_shifts()]
        if not D:
            return np.zeros((0, 0)), np.zeros(0)
        D = np.array(D)                                      # (unknowns, windows, held, 4)
        G = self.window_gram(held)
        GD = G[None] @ D
        residual = self._B_w[:, held] - G @ Y
        flat = D.reshape(len(D), -1).conj()
        return np.real(flat @ GD.reshape(len(D), -1).T), np.real(flat @ residual.reshape(-1))

    def window_gram(self, held: np.ndarray) -> np.ndarray:
        """The windows' Gram matrices (base phases removed) on the lines ``held``, the last set's kept."""
        key = held.tobytes()
        if key not in self._window_gram:
            self._window_gram = {key: self._G_w[:, held][:, :, held]}
        return self._window_gram[key]
