"""Stability of the closed loop: its poles, and each axis' sensitivity function with its
ISO 14839-3 zone and its gain and phase margins.

Sensitivity of axis a (ISO 14839-3, API 617): a signal v added to that axis' sensor
signal, e the signal the controller then sees, every other loop closed:
    S_a(j nu) = e / v = 1 + C_a X,   loop_matrix(nu) X = reading input of a unit v on axis a
(twin.linear.model: ``loop_matrix``, ``reading_inputs``, ``C_sensors``). A digital
controller is its frequency response there (Tustin's rule and the hold; the hold's
aliases left out), up to 0.45 of its sampling rate. The signal is added after the probe
electronics (``controller_inputs``, ``controller_view``), so a probe's lag (sensor_lag) is in
the loop and not on v. The loop gain with axis a opened and
the others closed is L_a = 1/S_a - 1, so that S_a = 1/(1 + L_a).

Margins of L_a: at each phase crossover (L_a real and negative) the loop becomes
marginal when its gain is scaled by -1/L_a: above 1 a margin for a gain increase, below
1 one for a decrease (the suspension is open-loop unstable, so the loop is
conditionally stable and has one at low frequency: the integrator's). ``gain_margin_db``
is the one nearest 0 dB, positive for an increase, negative for a decrease (MATLAB's
convention). At each gain crossover (|L_a| = 1) the phase margin is 180 deg + arg L_a;
``phase_margin_deg`` is the smallest.

Axis a is probe a and the coil pair its PID drives: with the bearings' axes turned
(geometry.sensor_angle_deg, actuator_angle_deg) the signals are along the probes' own axes
(``C_sensors``, ``reading_inputs``), and coils off their probes couple the loops.

Zones of ISO 14839-3 by the peak of |S|: A below 3 (9.5 dB), B below 4 (12 dB), C below
5 (14 dB), D above.

The poles are ``LinearModel.poles``: A's, or the sampled map's for a digital controller.
A turning pull's turning part (twin.linear.harmonic) is time-varying and not in them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.core.errors import UnstableMachine
from twin.core.machine import Machine
from twin.core.result import CURRENTS
from twin.core.slip import slip_hz
from twin.core.units import RPM
from twin.effects import build_effects
from twin.linear.model import LinearModel
from twin.linear.shapes import describe_pole

AXES = tuple(c.removeprefix("i_") for c in CURRENTS)   # b1x ... b2y: the bearing axes the probes x1 ... y2 control
ZONE_LIMITS = (("A", 3.0), ("B", 4.0), ("C", 5.0))   # ISO 14839-3: peak |S| below these; D above
F_MIN_HZ = 0.05
F_MAX_HZ = 10000.0
N_GRID = 4000
UNSTABLE_TOL = 1e-9   # a pole is unstable when Re > this times the largest |pole| (1/s)


def zone(peak: float) -> str:
    """The ISO 14839-3 zone of a sensitivity peak (absolute value)."""
    for name, limit in ZONE_LIMITS:
        if peak < limit:
            return name
    return "D"


def db(x):
    return 20.0 * np.log10(x)


def frequency_grid(model, f_max_hz: float = F_MAX_HZ, n: int = N_GRID) -> np.ndarray:
    """Log-spaced frequencies, Hz, up to f_max_hz (a digital controller: 0.45 of its rate)."""
    top = f_max_hz if not model.sampled else min(f_max_hz, 0.45 / model.T)
    return np.geomspace(F_MIN_HZ, top, n)


def sensitivity_matrix(model, f_hz) -> np.ndarray:
    """The output sensitivity I + T at f_hz, (n, 4, 4): column b is the sensor signals the
    controller sees (x1, y1, x2, y2) per unit signal added to sensor b."""
    nu = 2 * np.pi * np.atleast_1d(np.asarray(f_hz, float))
    loop = model.loop_matrix(nu)
    view = model.controller_view(nu)     # what the controller receives of the probes
    out = np.empty((len(nu), 4, 4), complex)
    for b in range(4):
        unit = np.zeros((len(nu), 4))
        unit[:, b] = 1.0
        X = np.linalg.solve(loop, model.controller_inputs(nu, unit)[..., None])[..., 0]
        out[:, :, b] = np.einsum("nrs,ns->nr", view, X)
        out[:, b, b] += 1.0
    return out


def sensitivities(model, f_hz) -> np.ndarray:
    """S_a(j 2 pi f) of the four axes, (4, n): the diagonal of ``sensitivity_matrix``."""
    return np.einsum("naa->an", sensitivity_matrix(model, f_hz))


@dataclass(frozen=True)
class Pole:
    """A closed-loop pole lambda = re + j im, 1/s."""
    re: float
    im: float

    @property
    def freq_hz(self) -> float:
        return abs(self.im) / (2 * math.pi)

    @property
    def zeta(self) -> float:
        r = math.hypot(self.re, self.im)
        return -self.re / r if r > 0 else 1.0

    def to_dict(self) -> dict:
        return {"re_per_s": self.re, "im_rad_s": self.im, "freq_hz": self.freq_hz, "zeta": self.zeta}


@dataclass(frozen=True)
class AxisMargins:
    """One axis' sensitivity peak, zone and margins (gain margins: None where L has no
    such crossover)."""
    sensitivity_peak: float
    peak_hz: float
    zone: str
    gain_margin_db: float | None
    gain_margin_hz: float | None
    gain_increase_margin_db: float | None
    gain_increase_margin_hz: float | None
    gain_decrease_margin_db: float | None
    gain_decrease_margin_hz: float | None
    phase_margin_deg: float | None
    phase_margin_hz: float | None

    @property
    def sensitivity_peak_db(self) -> float:
        return float(db(self.sensitivity_peak))

    def to_dict(self) -> dict:
        return {"sensitivity_peak": self.sensitivity_peak, "sensitivity_peak_db": self.sensitivity_peak_db,
                "peak_hz": self.peak_hz, "zone": self.zone, "gain_margin_db": self.gain_margin_db,
                "gain_margin_hz": self.gain_margin_hz, "gain_increase_margin_db": self.gain_increase_margin_db,
                "gain_increase_margin_hz": self.gain_increase_margin_hz,
                "gain_decrease_margin_db": self.gain_decrease_margin_db,
                "gain_decrease_margin_hz": self.gain_decrease_margin_hz, "phase_margin_deg": self.phase_margin_deg,
                "phase_margin_hz": self.phase_margin_hz}


@dataclass(frozen=True)
class Stability:
    """The report of ``twin stability``: poles, per axis the sensitivity's peak, zone and
    margins, and |S| on the frequency grid (``f_hz``, ``S``: (4, n) complex)."""
    rpm: float
    effects: list[str]
    controller_hz: float          # 0: the continuous law
    stable: bool
    poles: list[Pole]
    axes: dict[str, AxisMargins]
    unstable_mode: str | None = None
    f_hz: np.ndarray = field(default=None, repr=False, compare=False)
    S: np.ndarray = field(default=None, repr=False, compare=False)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"rpm": self.rpm, "effects": list(self.effects), "controller_hz": self.controller_hz or None,
                "stable": self.stable, "unstable_mode": self.unstable_mode,
                "poles": [p.to_dict() for p in self.poles],
                "axes": {a: m.to_dict() for a, m in self.axes.items()}, "notes": list(self.notes)}

    def format(self) -> str:
        law = f"digital controller at {self.controller_hz:g} Hz" if self.controller_hz else "continuous controller"
        L = [f"stability at {self.rpm:g} rpm ({', '.join(self.effects)}; {law}): "
             + ("stable" if self.stable else f"UNSTABLE: {self.unstable_mode}"),
             "closed-loop poles (one of each conjugate pair)",
             "      re 1/s       im rad/s   frequency   damping"]
        for p in self.poles:
            L.append(f"  {p.re:11.2f}  {p.im:13.2f}  {p.freq_hz:8.2f} Hz  {p.zeta:8.3f}")
        if self.axes:
            L += ["", "sensitivity (ISO 14839-3)   peak            at      zone   gain margin            "
                  "phase margin"]
            for a, m in self.axes.items():
                gm = (f"{m.gain_margin_db:+6.1f} dB at {m.gain_margin_hz:7.2f} Hz" if m.gain_margin_db is not None
                      else "none")
                pm = (f"{m.phase_margin_deg:5.1f} deg at {m.phase_margin_hz:7.2f} Hz" if m.phase_margin_deg is not None
                      else "none")
                L.append(f"  {a:<25} {m.sensitivity_peak:5.3f} ({m.sensitivity_peak_db:4.1f} dB)  "
                         f"{m.peak_hz:7.2f} Hz  {m.zone:<5}  {gm:<22} {pm}")
            L.append("  zones: A < 3 (9.5 dB), B < 4 (12 dB), C < 5 (14 dB), D above; gain margin: + an increase, "
                     "- a decrease of the loop's gain")
        L += [f"note: {n}" for n in self.notes]
        return "\n".join(L)


def poles_of(model) -> tuple[np.ndarray, np.ndarray]:
    """(finite poles, their eigenvectors as columns) of the model's loop."""
    lam, vec = model.poles()
    keep = np.isfinite(lam)
    return lam[keep], vec[:, keep]


def unstable_mode(model) -> str | None:
    """None when every pole of the loop is in the left half plane; otherwise a line naming
    the fastest-growing unstable mode (its shape, frequency and growth rate) and how many
    more there are."""
    lam, vec = poles_of(model)
    tol = UNSTABLE_TOL * max(1.0, float(np.max(np.abs(lam)))) if len(lam) else 0.0
    bad = [i for i in np.argsort(-lam.real) if lam[i].real > tol and lam[i].imag >= -tol]   # one of each pair
    if not bad:
        return None
    i = bad[0]
    growth, f = float(lam[i].real), abs(float(lam[i].imag)) / (2 * math.pi)
    more = f"; {len(bad) - 1} more unstable pole{'s' if len(bad) > 2 else ''}" if len(bad) > 1 else ""
    at = f"at {f:.2f} Hz" if f > 1e-3 else "at 0 Hz (not oscillating)"
    return (f"the closed loop is unstable: {describe_pole(model, vec[:, i])} {at} grows at {growth:.4g} 1/s "
            f"(doubling every {math.log(2) / growth:.3g} s){more}")


def require_stable(model, where: str = "") -> None:
    """Raise UnstableMachine naming the unstable mode if the model's loop is unstable."""
    line = unstable_mode(model)
    if line is not None:
        raise UnstableMachine(f"{where}{line}")


def _crossings(f, g):
    """Indices i with a sign change of g between f[i] and f[i + 1]."""
    s = np.sign(g)
    return np.nonzero((s[:-1] != s[1:]) & (s[:-1] != 0))[0]


def axis_margins(model, axis: int, f: np.ndarray, S: np.ndarray) -> AxisMargins:
    """Peak, zone and margins of one axis from S on the grid f, each refined on the model."""
    from scipy.optimize import brentq, minimize_scalar
    def s_at(fr):
        return complex(sensitivities(model, [fr])[axis, 0])

    def l_at(fr):
        return 1.0 / s_at(fr) - 1.0

    i = int(np.argmax(np.abs(S)))
    lo, hi = f[max(i - 1, 0)], f[min(i + 1, len(f) - 1)]
    best = minimize_scalar(lambda fr: -abs(s_at(fr)), bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-7 * f[i]})
    peak_hz, peak = (float(best.x), -float(best.fun)) if -best.fun >= abs(S[i]) else (float(f[i]), float(abs(S[i])))
    Lg = 1.0 / S - 1.0
    gains = []          # (dB to the marginal gain, Hz) at each phase crossover
    for k in _crossings(f, Lg.imag):
        fr = brentq(lambda x: l_at(x).imag, f[k], f[k + 1], xtol=1e-10 * f[k])
        lv = l_at(fr)
        if lv.real < 0:
            gains.append((float(db(-1.0 / lv.real)), float(fr)))
    phases = []         # (phase margin deg, Hz) at each gain crossover
    for k in _crossings(f, np.abs(Lg) - 1.0):
        fr = brentq(lambda x: abs(l_at(x)) - 1.0, f[k], f[k + 1], xtol=1e-10 * f[k])
        pm = (math.degrees(np.angle(l_at(fr))) + 180.0 + 180.0) % 360.0 - 180.0
        phases.append((float(pm), float(fr)))
    up = min((g for g in gains if g[0] > 0), default=(None, None))
    down = max((g for g in gains if g[0] <= 0), default=(None, None))
    nearest = min(gains, key=lambda g: abs(g[0])) if gains else (None, None)
    pm = min(phases, key=lambda p: abs(p[0])) if phases else (None, None)
    return AxisMargins(sensitivity_peak=peak, peak_hz=peak_hz, zone=zone(peak),
                       gain_margin_db=nearest[0], gain_margin_hz=nearest[1],
                       gain_increase_margin_db=up[0], gain_increase_margin_hz=up[1],
                       gain_decrease_margin_db=down[0], gain_decrease_margin_hz=down[1],
                       phase_margin_deg=pm[0], phase_margin_hz=pm[1])


def analyse(model, rpm: float, effects=(), f_max_hz: float = F_MAX_HZ) -> Stability:
    """The stability report of a LinearModel at ``rpm`` (its omega): poles; unless the loop
    is unstable, each axis' sensitivity on the grid, its peak, zone and margins."""
    lam, _ = poles_of(model)
    poles = sorted((Pole(float(l.real), float(l.imag)) for l in lam if l.imag >= 0),
                   key=lambda p: (p.freq_hz if p.freq_hz > 0.5 else 0.0, p.re))   # real (or nearly) first
    notes = []
    if model.pulls:
        notes.append("the turning part of the motor's pull (a time-varying stiffness) is not in this "
                     "time-invariant loop; only its isotropic part is")
    rate = 1.0 / model.T if model.sampled else 0.0
    bad = unstable_mode(model)
    if bad is not None:
        return Stability(rpm, list(effects), rate, False, poles, {}, bad, notes=notes)
    f = frequency_grid(model, f_max_hz)
    S = sensitivities(model, f)
    axes = {a: axis_margins(model, k, f, S[k]) for k, a in enumerate(AXES)}
    if model.sampled:
        notes.append(f"the sensitivity is the digital loop's frequency response up to {f[-1]:.0f} Hz "
                     "(0.45 of the controller's rate; the hold's aliases left out)")
    return Stability(rpm, list(effects), rate, True, poles, axes, None, f, S, notes)


def with_controller_rate(machine, rate_hz: float | None):
    """The machine with its controller at rate_hz (0: the continuous law); None: as it is."""
    if rate_hz is None or rate_hz == machine.controller_hz:
        return machine
    data = dict(machine.data)   # the machine's sections are checked and never mutated
    data["controller"] = {**machine["controller"], "sample_rate_hz": float(rate_hz)}
    return Machine(data, machine.source, _checked=True)


def loop_model(machine, names, rpm: float, controller_hz: float | None = None):
    """The LinearModel of ``machine`` with the effects ``names`` at ``rpm`` (slip from its table),
    its controller at controller_hz (None: the machine's; 0: continuous)."""
    machine = with_controller_rate(machine, controller_hz)
    return LinearModel(machine, build_effects(machine, names), rpm * RPM, slip_hz(machine, rpm))


def require_stable_over(machine, names, rpm: float, rpm_end: float | None = None,
                        controller_hz: float | None = None, n: int = 9) -> None:
    """Raise UnstableMachine if the closed loop is unstable at ``rpm`` or anywhere on the way
    to ``rpm_end`` (n speeds), naming the speed and the mode."""
    speeds = [rpm] if rpm_end is None or rpm_end == rpm else np.linspace(rpm, rpm_end, n)
    for r in speeds:
        require_stable(loop_model(machine, names, float(r), controller_hz), f"at {r:g} rpm: ")
