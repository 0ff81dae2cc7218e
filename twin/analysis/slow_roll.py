"""Slow-roll compensation of the 1X vectors (``--slow-roll FILE`` of compare and bode).

The Bently convention: the 1X vector each probe reads at a slow roll (a few hundred rpm,
where the rotor's dynamic response is negligible) is its probe track's runout, electrical
and mechanical, and it is subtracted from the 1X vectors at speed. On active magnetic
bearings the runout is not a fixed reading: the controller acts on what its probe reads,
so a 1X addition R to the readings reads S(omega) R, S the loop's output sensitivity at
the shaft frequency (twin.linear.stability's ``sensitivity_matrix``, 4x4: a runout at one
probe moves the rotor under the others too). On the reference machine S is -0.27 at
300 rpm and 2.9 at 103 deg at 2000 rpm: the slow-roll vector subtracted as it is would
leave most of the runout in place near the critical speed, at another phase. So:

- the runout is what the slow roll reads beyond the model's own runout-free 1X there
  (its unbalance response, ~0.45 um pk-pk at 300 rpm on the reference machine), seen
  through the loop at the slow roll's speed: R = S(omega_sr)^-1 (V_sr - M_sr), by least
  squares over the slow roll's revolutions, each at its own speed;
- at each speed the measured 1X loses S(omega) R, and the model's 1X loses its own
  runout, S(omega) R_model (R_model the 1X reading terms its effects declare; none
  unless ``runout`` is on). Both sides lose the same operator's image of what each holds
  beyond the model's runout-free slow roll, so measured against model is compared as
  without compensation, less the runout.

What is left is the slow roll's unbalance response beyond the model's, carried through
the loop: a balance state off by a fraction e leaves e times ``unbalance_carried``
(reported), which falls as the square of the slow-roll speed.

A slow roll must have a keyphasor, and at least MIN_REVOLUTIONS revolutions below
SLOW_FRACTION of the lowest rotor mode's natural frequency at its speed (the rigid
rotor's first critical speed: 1999.7 rpm, so 400 rpm, on the reference machine). A ramp
(a coast-down to a slow roll) gives its revolutions below that speed; a steady record
all of its own.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.analysis.signals import CHANNELS, amplitude_phase, noise_floor, revolutions
from twin.core.errors import UsageError
from twin.core.slip import slip_hz as table_slip
from twin.core.units import RPM
from twin.effects import build_effects
from twin.effects.linear_terms import ReadingAtOrder
from twin.linear.harmonic import SteadyState
from twin.linear.model import LinearModel
from twin.linear.stability import sensitivity_matrix

SLOW_FRACTION = 0.2       # a slow roll runs below this fraction of the first critical speed
MIN_REVOLUTIONS = 4       # and holds at least this many whole revolutions there
MIN_SENSITIVITY = 0.05    # below this the loop hides a runout from its probes (smallest singular value of S)
STEADY = 2e-3             # revolutions whose speeds lie within this (peak to peak, relative) share one loop
UNBALANCE_NOTE = ("  * the model's unbalance response at the slow roll, carried as its runout is: a balance state "
                  "off by 10% leaves 10% of it in the compensated 1X")


def revolution_windows(meas, revs: int = 1):
    """(starts, stops, rpm, alpha rad/s^2) of the record's whole windows of ``revs``
    revolutions, the speed the rotor angle's over each."""
    th, t = meas["theta"], meas.t
    k = revolutions(th, revs).astype(int)
    edges = np.nonzero(np.diff(k))[0] + 1
    starts, stops = edges[:-1], edges[1:]
    rpm = (th[stops - 1] - th[starts]) / (t[stops - 1] - t[starts]) / RPM
    return starts, stops, rpm, acceleration(rpm, 0.5 * (t[starts] + t[stops - 1]))


def acceleration(rpm, t) -> np.ndarray:
    """Angular acceleration, rad/s^2, of speeds rpm at times t (0 for fewer than two)."""
    rpm = np.asarray(rpm, float)
    return np.gradient(rpm * RPM, t) if len(rpm) > 1 else np.zeros_like(rpm)


def window_phasors(x, theta, starts, stops, mask=None) -> np.ndarray:
    """Keyphasor-referenced 1X phasor X (x ~ Re(X e^{j theta})) of each window, m: the mean
    over the rotor angle, each sample weighted by the angle it spans, so that on a ramp (the
    speed changing by several per cent in a slow revolution) the other orders do not leak in;
    masked samples (``mask`` False) left out."""
    w = np.gradient(theta) if mask is None else np.gradient(theta) * mask
    cs = np.concatenate([[0], np.cumsum(w * x * np.exp(-1j * theta))])
    cw = np.concatenate([[0], np.cumsum(w)])
    return 2 * (cs[stops] - cs[starts]) / (cw[stops] - cw[starts])


def model_runout(effects: dict) -> np.ndarray:
    """The 1X additions to the readings (x1, y1, x2, y2) the effects declare, m (complex)."""
    R = np.zeros(4, complex)
    for e in effects.values():
        for term in e.linear_part():
            if isinstance(term, ReadingAtOrder) and term.order == 1:
                R += np.asarray(term.R, complex)
    return R


def runout_free(effects: dict) -> dict:
    """The effects without those that add to the readings (runout)."""
    return {k: e for k, e in effects.items() if not any(isinstance(t, ReadingAtOrder) for t in e.linear_part())}


class Loop:
    """The machine's closed loop at 1X, by speed: its output sensitivity S (4x4), the
    reading a unit 1X addition to each probe's reading gives at every probe, and the
    model's runout-free 1X response.

    On a ramp the reading lags the sweep: for an addition R e^{j theta(t)}, theta'' = alpha,
    the response is e^{j theta} (S(nu) - j alpha/2 d^2S/dnu^2) R to first order in alpha,
    at nu = omega (the ramp evaluator's lag, twin.linear.harmonic, for a constant input)."""

    SWEEP_STEP = 1e-3         # relative step in nu of d^2S/dnu^2

    def __init__(self, machine, effects: dict):
        self.machine, self.effects = machine, effects
        self._free = runout_free(effects)
        self._S: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def model(self, rpm: float) -> LinearModel:
        return LinearModel(self.machine, self.effects, rpm * RPM, float(table_slip(self.machine, rpm)))

    def _at(self, rpm: float) -> tuple[np.ndarray, np.ndarray]:
        """(S, d^2S/dnu^2 in (s/rad)^2) at the shaft frequency of rpm."""
        key = round(float(rpm), 3)
        if key not in self._S:
            f = key / 60.0
            h = self.SWEEP_STEP * f
            lo, S, hi = sensitivity_matrix(self.model(key), [f - h, f, f + h])
            self._S[key] = S, (hi - 2 * S + lo) / (2 * np.pi * h) ** 2
        return self._S[key]

    def sensitivity(self, rpm: float) -> np.ndarray:
        return self._at(rpm)[0]

    def carry(self, rpm, R, alpha=None) -> np.ndarray:
        """(len(rpm), 4): the readings of the 1X additions R at each speed (alpha rad/s^2: on a ramp)."""
        rpm = np.atleast_1d(rpm)
        alpha = np.zeros(len(rpm)) if alpha is None else np.broadcast_to(alpha, rpm.shape)
        out = []
        for r, a in zip(rpm, alpha):
            S, S2 = self._at(r)
            out.append((S - 0.5j * a * S2) @ R)
        return np.array(out)

    def response(self, rpm: float, slip: float, alpha: float = 0.0) -> np.ndarray:
        """The model's 1X readings (4,) at rpm without its runout: unbalance and what acts on it
        (alpha rad/s^2: the quasi-steady state of a ramp, twin.linear.harmonic)."""
        ss = SteadyState(self.machine, self._free, rpm * RPM, slip, alpha=alpha)
        return 2 * ss.Y[ss.index[(1, 0)]]

    def lowest_mode_rpm(self, rpm: float) -> float:
        modes = self.model(rpm).rotor_modes()
        if not modes:
            raise UsageError("the machine's linear model has no rotor mode to judge a slow roll by")
        return 60.0 * min(m.freq_hz for m in modes)


def _vectors(X: np.ndarray, stderr=None) -> dict:
    out = {}
    for i, c in enumerate(CHANNELS):
        a, p = amplitude_phase(complex(X[i]))
        out[c] = {"pkpk_m": a, "lag_deg": p}
        if stderr is not None:
            out[c]["stderr_pkpk_m"] = float(stderr[i])
    return out


@dataclass(frozen=True)
class SlowRoll:
    """A slow roll's 1X per probe and the runout it shows, ready to be carried to any speed."""
    source: str | None
    rpm: float                   # the mean speed of the revolutions used
    rpm_min: float
    rpm_max: float
    revolutions: int
    whole_record: bool           # all of the record's whole revolutions (else its stretch below limit_rpm)
    first_mode_rpm: float
    limit_rpm: float
    vector: np.ndarray           # (4,) the slow-roll 1X vector, m
    vector_stderr: np.ndarray    # (4,) its standard error from the record's probe noise, pk-pk m
    model_response: np.ndarray   # (4,) the model's runout-free 1X there (mean over the revolutions), m
    runout: np.ndarray           # (4,) R: the 1X additions to the readings it shows, m
    runout_cov: np.ndarray = field(repr=False)   # (4, 4) E[dR dR^H] from the probe noise
    loop: Loop = field(repr=False, compare=False)

    def carried(self, rpm, alpha=None) -> np.ndarray:
        """(len(rpm), 4): what the runout reads at each speed (alpha rad/s^2: on a ramp), m."""
        return self.loop.carry(rpm, self.runout, alpha)

    def carried_stderr(self, rpm: float) -> np.ndarray:
        """(4,) standard error (pk-pk m) of ``carried`` at rpm, from the slow roll's probe noise."""
        S = self.loop.sensitivity(rpm)
        return 2 * np.sqrt(np.maximum(np.real(np.diag(S @ self.runout_cov @ S.conj().T)), 0.0) / 2)

    def unbalance_carried(self, rpm, alpha=None) -> np.ndarray:
        """(len(rpm), 4): the model's runout-free slow-roll 1X, carried through the loop as the
        runout is: what a balance state wrong by 100% would leave in the compensated 1X, m."""
        Ssr = self.loop.sensitivity(self.rpm)
        return self.loop.carry(rpm, np.linalg.solve(Ssr, self.model_response), alpha)

    def subtracted(self, meas) -> dict:
        """The vectors compensation takes from the 1X of ``meas`` over its whole revolutions
        (each revolution at its own speed): ``measured`` (the slow roll's runout), ``model``
        (the model's own runout), ``unbalance`` (``unbalance_carried``), each (4,) m, and
        ``stderr`` (4,) pk-pk m, the measured one's."""
        starts, stops, rpm, alpha = revolution_windows(meas)
        if len(rpm) == 0:
            raise UsageError(f"{meas.meta.get('source')}: no whole revolution to compensate")
        n = (stops - starts).astype(float)
        if np.ptp(rpm) <= STEADY * np.mean(rpm):
            speeds, alpha, w = np.array([float(np.sum(n * rpm) / np.sum(n))]), None, np.array([1.0])
        else:
            speeds, w = rpm, n / np.sum(n)
        R_model = model_runout(self.loop.effects)
        return {"rpm": float(np.sum(w * speeds)),
                "measured": w @ self.carried(speeds, alpha), "model": w @ self.loop.carry(speeds, R_model, alpha),
                "unbalance": w @ self.unbalance_carried(speeds, alpha),
                "stderr": self.carried_stderr(float(np.sum(w * speeds)))}

    def to_dict(self) -> dict:
        return {"file": self.source, "rpm": self.rpm, "rpm_min": self.rpm_min, "rpm_max": self.rpm_max,
                "revolutions": self.revolutions, "whole_record": self.whole_record,
                "first_mode_rpm": self.first_mode_rpm, "limit_rpm": self.limit_rpm,
                "vectors": _vectors(self.vector, self.vector_stderr),
                "model_response": _vectors(self.model_response),
                "runout": _vectors(self.runout, 2 * np.sqrt(np.real(np.diag(self.runout_cov)) / 2))}

    def format_lines(self) -> list[str]:
        um = 1e6
        span = "the whole record" if self.whole_record else f"those below {self.limit_rpm:.0f} rpm"
        speed = (f"{self.rpm:.0f} rpm" if self.rpm_max - self.rpm_min < 1 else
                 f"{self.rpm_min:.0f}-{self.rpm_max:.0f} rpm (mean {self.rpm:.0f})")
        L = [f"slow roll    {self.source}: {speed}, {self.revolutions} revolutions ({span}); "
             f"slow below {self.limit_rpm:.0f} rpm ({SLOW_FRACTION:.0%} of the lowest rotor mode, "
             f"{self.first_mode_rpm:.0f} rpm)",
             "  1X (pk-pk um, lag deg)   slow roll        model there      runout (the loop's reaction out)"]
        for i, c in enumerate(CHANNELS):
            cols = [amplitude_phase(complex(X[i])) for X in (self.vector, self.model_response, self.runout)]
            L.append(f"  {c:<4}                   " + "   ".join(f"{a * um:7.3f} {p:6.1f}" for a, p in cols))
        return L


def slow_roll(meas, machine, names) -> SlowRoll:
    """The slow roll of the record ``meas`` (read with twin.analysis.measurement.read), on the
    model of ``machine`` with the effects ``names``; refused (UsageError) without a
    keyphasor, or without MIN_REVOLUTIONS revolutions below the slow-roll speed limit."""
    src = meas.meta.get("source")
    if meas.meta.get("angle_from") != "keyphasor":
        raise UsageError(f"{src}: a slow roll needs a keyphasor: without one its 1X vectors have no "
                         f"reference angle to be subtracted at")
    loop = Loop(machine, build_effects(machine, list(names)))
    starts, stops, rpm, alpha = revolution_windows(meas)
    if len(rpm) == 0:
        raise UsageError(f"{src}: not a slow roll: not one whole revolution")
    first = loop.lowest_mode_rpm(float(np.min(rpm)))
    limit = SLOW_FRACTION * first
    keep = rpm <= limit
    if int(keep.sum()) < MIN_REVOLUTIONS:
        where = (f"{np.min(rpm):.0f} rpm" if np.ptp(rpm) < 1 else f"{np.min(rpm):.0f}-{np.max(rpm):.0f} rpm")
        raise UsageError(f"{src}: not a slow roll: {where}, {int(keep.sum())} whole revolutions below "
                         f"{limit:.0f} rpm ({SLOW_FRACTION:.0%} of the lowest rotor mode, {first:.0f} rpm), "
                         f"where the unbalance response is negligible; {MIN_REVOLUTIONS} needed")
    starts, stops, rpm, alpha = starts[keep], stops[keep], rpm[keep], alpha[keep]
    n = (stops - starts).astype(float)
    th = meas["theta"]
    V = np.column_stack([window_phasors(meas[c], th, starts, stops, meas.mask) for c in CHANNELS])   # (windows, 4)
    slip = float(np.mean(meas["slip_hz"]))
    steady = np.ptp(rpm) <= STEADY * np.mean(rpm)
    groups = [np.arange(len(rpm))] if steady else [np.array([i]) for i in range(len(rpm))]
    sigma = noise_floor(meas.displacements(), meas.fs)                 # per probe, m RMS
    A = np.zeros((4, 4), complex)
    b = np.zeros(4, complex)
    noise = np.zeros((4, 4), complex)
    M_mean = np.zeros(4, complex)
    smallest = np.inf
    for g in groups:
        r = float(np.sum(n[g] * rpm[g]) / np.sum(n[g]))
        S, S2 = loop._at(r)
        a = 0.0 if steady else float(alpha[g[0]])
        S, M = S - 0.5j * a * S2, loop.response(r, slip, a)
        smallest = min(smallest, float(np.linalg.svd(S, compute_uv=False)[-1]))
        Ng = float(np.sum(n[g]))
        Vg = (n[g] @ V[g]) / Ng
        A += Ng * S.conj().T @ S
        b += Ng * S.conj().T @ (Vg - M)
        noise += Ng * S.conj().T @ np.diag(4 * sigma ** 2) @ S      # Ng^2 S^H (4 sigma^2 / Ng) S
        M_mean += Ng * M
    if smallest < MIN_SENSITIVITY:
        raise UsageError(f"{src}: at {np.mean(rpm):.0f} rpm the controller holds a runout's reading to "
                         f"{smallest:.3f} of it: the slow roll cannot show the runout; take one faster")
    Ainv = np.linalg.inv(A)
    N = float(np.sum(n))
    vector = (n @ V) / N
    return SlowRoll(source=src, rpm=float(np.sum(n * rpm) / N), rpm_min=float(np.min(rpm)), rpm_max=float(np.max(rpm)),
                    revolutions=int(len(rpm)), whole_record=bool(keep.all()), first_mode_rpm=float(first),
                    limit_rpm=float(limit), vector=vector, vector_stderr=2 * sigma * np.sqrt(2.0 / N),
                    model_response=M_mean / N, runout=Ainv @ b, runout_cov=Ainv @ noise @ Ainv.conj().T, loop=loop)
