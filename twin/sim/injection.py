"""Test signals injected into the AMB loop, as a commissioning tool injects them (ISO 14839-3).

An injection goes into one radial axis (b1x, b1y, b2x, b2y: the coil pair and the probe
x1, y1, x2, y2 of its loop) at one point: "v", added to the sensor signal at the
controller's input, V (the sensitivity measurement), or "a", added to the coils' control
current, A. Kinds:

- ``multisine``: lines on a grid of multiples of 1/period over the band, log-spaced, each
  of the same amplitude and a random phase (Schroeder's crest-factor care left out);
  periodic, so that a record of whole periods is averaged period by period without leakage.
- ``prbs``: a maximum-length binary sequence clocked at a whole fraction of the sampling
  rate, its lines (those of the held sequence) within the band: the sequence band-limited
  as a DAC's reconstruction filter would shape it; periodic too.
- ``stepped``: one sine at a time, the band's points in turn, each for an equal dwell of
  the same number of cycles (the first step also through the settling before it), faded in
  and out over STEP_FADE of its dwell (a switched sine at a mode kicks the rotor to the
  backup bearings).

Several axes at once take disjoint grids (their lines dealt out in turn), so that each
axis' response is read at its own lines. A signal is a list of lines, each a cosine
A cos(2 pi f t + phi) switched on over [t_on, t_off); the laws below and ``values`` sum the
same lines, so the record holds exactly what went in.

The record holds the signal as a column ``inj_<axis>_<at>`` (docs/measurement-format.md);
the probe columns hold what the probes put out, without the injection.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.core.errors import UsageError
from twin.core.result import BEARING_AXES
from twin.core.state import helper
from twin.effects.base import READ, T, Effect, axes_params
from twin.linear.responses import INJECTION_POINTS as POINTS   # the sensor signal (V) or the control current (A)

KINDS = ("multisine", "prbs", "stepped")
DEFAULT_BAND_HZ = (5.0, 2000.0)
DEFAULT_POINTS = 40
GRID_PER_LOW = 4                 # a multisine's period holds this many periods of the band's lowest line
PRBS_CLOCK_PER_TOP = 2.5         # a PRBS's clock rate over the band's top (its lines are flat within -3 dB to 0.44 of it)
LINE_FIELDS = 7                  # (axis, f Hz, amplitude, phase rad, t_on s, t_off s, fade s) per line in a law's p
STEP_FADE = 0.15                 # the share of a step's dwell its sine fades in over, and out (a raised cosine)
STEP_CYCLES_AT_LEAST = 12        # cycles a step of a stepped sine holds: its read part (after the fades) in blocks
MIN_CAPACITY = 64                # lines a law's parameters hold room for, at least (InjectionLaw.lines)
PERIODS_AT_LEAST = 3             # periods of a periodic signal a record holds: the first dropped, two averaged
NO_END = 1e30                    # s, "never": a line on for the whole run


@dataclass(frozen=True)
class Injection:
    """The plan of one axis' test signal: its lines (Hz), 0-pk amplitudes, phases (rad) and
    windows [t_on, t_off) s, and for a periodic kind its period, s."""
    axis: str
    kind: str
    amplitude: float          # rms, V (at "v") or A (at "a")
    at: str
    lines_hz: tuple[float, ...]
    line_amplitudes: tuple[float, ...]
    line_phases: tuple[float, ...]
    t_on: tuple[float, ...] = ()
    t_off: tuple[float, ...] = ()
    period_s: float = 0.0     # 0: not periodic (stepped)
    fades: tuple[float, ...] = ()   # s each step's sine fades in over after t_on and out before t_off (none: switched)

    @property
    def column(self) -> str:
        """The record's column of this signal (docs/measurement-format.md)."""
        return f"inj_{self.axis}_{self.at}"

    @property
    def axis_index(self) -> int:
        return BEARING_AXES.index(self.axis)

    def windows(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.lines_hz)
        on = np.asarray(self.t_on, float) if self.t_on else np.full(n, -NO_END)
        off = np.asarray(self.t_off, float) if self.t_off else np.full(n, NO_END)
        return on, off

    def values(self, t) -> np.ndarray:
        """The signal at times t, V or A."""
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        on, off = self.windows()
        for f, a, phi, t0, t1, fade in zip(self.lines_hz, self.line_amplitudes, self.line_phases, on, off,
                                           self.fade_times()):
            live = np.flatnonzero((t >= t0) & (t < t1))
            gain = np.array([envelope(float(tt), t0, t1, fade) for tt in t[live]]) if fade else 1.0
            out[live] += gain * a * np.cos(2 * math.pi * f * t[live] + phi)
        return out

    def fade_times(self) -> tuple[float, ...]:
        """Each line's fade, s (0: switched on and off)."""
        return self.fades or (0.0,) * len(self.lines_hz)

    def line_rows(self) -> list[float]:
        """Its lines as a law's p takes them (LINE_FIELDS each)."""
        on, off = self.windows()
        rows = []
        for f, a, phi, t0, t1, fade in zip(self.lines_hz, self.line_amplitudes, self.line_phases, on, off,
                                           self.fade_times()):
            rows += [float(self.axis_index), f, a, phi, t0, t1, fade]
        return rows

    def to_dict(self) -> dict:
        """The sidecar's facts (what ``identify`` reads back: the kind, the lines, the period, the windows)."""
        out = {"axis": self.axis, "kind": self.kind, "at": self.at, "amplitude_rms": self.amplitude,
               "column": self.column, "period_s": self.period_s, "lines_hz": list(self.lines_hz)}
        if self.kind == "stepped":
            out["t_on"], out["t_off"], out["fade_s"] = list(self.t_on), list(self.t_off), list(self.fade_times())
        return out


@dataclass(frozen=True)
class InjectionRequest:
    """``--inject AXIS:KIND:AMPLITUDE[:AT]`` as asked."""
    axis: str
    kind: str
    amplitude: float
    at: str = "v"

    @classmethod
    def parse(cls, text: str) -> "InjectionRequest":
        parts = text.split(":")
        if len(parts) not in (3, 4):
            raise UsageError(f"--inject {text}: expected AXIS:KIND:AMPLITUDE[:AT], such as b1x:multisine:0.1:v")
        axis, kind, amplitude = parts[0].strip().lower(), parts[1].strip().lower(), parts[2].strip()
        at = parts[3].strip().lower() if len(parts) == 4 else "v"
        if axis not in BEARING_AXES:
            raise UsageError(f"--inject {text}: the axis is one of {', '.join(BEARING_AXES)}, not {axis!r}")
        if kind not in KINDS:
            raise UsageError(f"--inject {text}: the kind is one of {', '.join(KINDS)}, not {kind!r}")
        if at not in POINTS:
            raise UsageError(f"--inject {text}: AT is v (the sensor signal, V rms) or a (the control current, "
                             f"A rms), not {at!r}")
        try:
            value = float(amplitude)
        except ValueError:
            raise UsageError(f"--inject {text}: the amplitude {amplitude!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise UsageError(f"--inject {text}: the amplitude must be above zero")
        return cls(axis, kind, value, at)


@dataclass(frozen=True)
class InjectionPlan:
    """The run's test signals and what they were made from."""
    injections: tuple[Injection, ...]
    band_hz: tuple[float, float]
    points: int
    seed: int = 0
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        return {"band_hz": list(self.band_hz), "points": self.points, "seed": self.seed,
                "signals": [i.to_dict() for i in self.injections]}


def plan(requests, fs: float, duration: float, band_hz=DEFAULT_BAND_HZ, points: int = DEFAULT_POINTS,
         seed: int = 0) -> InjectionPlan:
    """The signals of ``requests`` (InjectionRequest) for a record of ``duration`` s at ``fs`` Hz:
    one axis a request, several on disjoint grids."""
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not (0 < lo < hi):
        raise UsageError(f"--inject-band {lo:g}:{hi:g}: expected 0 < LO < HI, Hz")
    if hi >= 0.5 * fs:
        raise UsageError(f"--inject-band {lo:g}:{hi:g}: its top must be below half the sampling rate "
                         f"({0.5 * fs:g} Hz)")
    if points < 1:
        raise UsageError("--inject-points must be at least 1")
    axes = [r.axis for r in requests]
    if len(set(axes)) != len(axes):
        raise UsageError(f"--inject: one signal an axis ({', '.join(axes)})")
    kinds = sorted({r.kind for r in requests})
    if len(kinds) > 1:
        raise UsageError(f"--inject: several axes at once take one kind (here {', '.join(kinds)}), so that their "
                         "lines share one grid and stay apart")
    rng = np.random.default_rng(seed)
    out = []
    for k, r in enumerate(requests):
        maker = {"multisine": _multisine, "prbs": _prbs, "stepped": _stepped}[r.kind]
        out.append(maker(r, k, len(requests), fs, duration, lo, hi, points, rng))
    return InjectionPlan(tuple(out), (lo, hi), points, seed)


def _period_samples(fs: float, lo: float) -> int:
    return max(2, int(round(GRID_PER_LOW * fs / lo)))


def _dealt(candidates: np.ndarray, k: int, n: int) -> np.ndarray:
    """Axis k's share of the sorted unique candidate lines, dealt out in turn to n axes."""
    return np.unique(candidates)[k::n]


def _multisine(r, k, n, fs, duration, lo, hi, points, rng) -> Injection:
    period = _period_samples(fs, lo) / fs
    df = 1.0 / period
    candidates = np.round(np.geomspace(lo, hi, points * n) / df)
    lines = _dealt(candidates[candidates >= 1], k, n) * df
    amp = r.amplitude * math.sqrt(2.0 / len(lines))
    return Injection(r.axis, r.kind, r.amplitude, r.at, tuple(lines.tolist()), (amp,) * len(lines),
                     tuple(rng.uniform(0, 2 * math.pi, len(lines)).tolist()), period_s=period)


def _prbs(r, k, n, fs, duration, lo, hi, points, rng) -> Injection:
    hold = max(1, int(fs // (PRBS_CLOCK_PER_TOP * hi)))     # samples a bit is held
    clock = fs / hold
    bits = max(3, math.ceil(math.log2(GRID_PER_LOW * clock / lo + 1)))
    sequence = maximum_length_sequence(bits, rng)
    length = len(sequence)
    coef = np.fft.rfft(sequence) / length                    # the held sequence's lines, m clock/length apart
    m = np.arange(len(coef))
    coef = coef * np.sinc(m / length) * np.exp(-1j * math.pi * m / length)   # the hold's shape and half-bit delay
    f = m * clock / length
    mine = np.flatnonzero((f >= lo) & (f <= hi))[k::n]
    amps = 2 * np.abs(coef[mine])
    amps *= r.amplitude / math.sqrt(0.5 * np.sum(amps ** 2))
    return Injection(r.axis, r.kind, r.amplitude, r.at, tuple(f[mine].tolist()), tuple(amps.tolist()),
                     tuple(np.angle(coef[mine]).tolist()), period_s=length / clock)


def maximum_length_sequence(bits: int, rng) -> np.ndarray:
    """A +-1 maximum-length sequence of 2^bits - 1 chips (a Fibonacci LFSR on primitive taps),
    started at a random non-zero state."""
    taps = {3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7),
            11: (11, 9), 12: (12, 11, 10, 4), 13: (13, 12, 11, 8), 14: (14, 13, 12, 2), 15: (15, 14),
            16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11), 19: (19, 18, 17, 14), 20: (20, 17)}
    if bits not in taps:
        raise UsageError(f"a PRBS of {bits} bits is too long for the band; raise the band's bottom")
    state = int(rng.integers(1, 2 ** bits))
    out = np.empty(2 ** bits - 1)
    for i in range(len(out)):
        bit = 0
        for tap in taps[bits]:
            bit ^= (state >> (tap - 1)) & 1
        out[i] = 1.0 if state & 1 else -1.0
        state = (state >> 1) | (bit << (bits - 1))
    return out


def _stepped(r, k, n, fs, duration, lo, hi, points, rng) -> Injection:
    lines = _dealt(np.geomspace(lo, hi, points * n), k, n)
    dwell = step_cycles(lines, duration) / lines         # each step the same number of cycles
    off = np.cumsum(dwell)
    on = off - dwell
    fades = STEP_FADE * dwell
    on[0] = -NO_END                      # the first step through the settling too (faded in there)
    phases = -2 * math.pi * lines * np.maximum(on, 0.0)     # each step's sine starts at its own start
    return Injection(r.axis, r.kind, r.amplitude, r.at, tuple(lines.tolist()),
                     (r.amplitude * math.sqrt(2.0),) * len(lines), tuple(phases.tolist()),
                     tuple(on.tolist()), tuple(off.tolist()), fades=tuple(fades.tolist()))


def step_cycles(lines_hz, duration: float) -> float:
    """The cycles each step of a stepped sine over ``lines_hz`` holds in ``duration`` s: the
    same for every step (a step of f lasts cycles / f), as a stepped-sine analyser dwells."""
    return duration / float(np.sum(1.0 / np.asarray(lines_hz, float)))


# the laws ------------------------------------------------------------------------------
@helper
def envelope(t: float, t_on: float, t_off: float, fade: float) -> float:
    """A step's amplitude factor at t: a raised cosine from 0 to 1 over ``fade`` s after t_on
    and back over ``fade`` s before t_off, 1 between (and always, for fade 0), so that a step
    starts and ends without a jump that kicks the loop (the derivative term's answer to one
    is amperes)."""
    if fade <= 0.0:
        return 1.0
    u = min(1.0, (t - t_on) / fade, (t_off - t) / fade)
    return 0.5 - 0.5 * math.cos(math.pi * max(u, 0.0))


def signal_law(x, p, f, dx):
    """p = (scale per axis x1, y1, x2, y2 (1/K_t m/V for a signal at the controller's input,
    0 for an axis without one), line count, then LINE_FIELDS per line): adds each live
    line's A cos(2 pi f t + phi) times its axis' scale to that axis' reading."""
    t = x[T]
    for k in range(int(p[4])):
        o = 5 + LINE_FIELDS * k
        if p[o + 4] <= t < p[o + 5]:
            a = int(p[o])
            gain = envelope(t, p[o + 4], p[o + 5], p[o + 6])
            x[READ + a] += gain * p[a] * p[o + 2] * math.cos(2 * math.pi * p[o + 1] * t + p[o + 3])


def current_law(x, p, f, dx):
    """p = (z_b1, z_b2 m, k_i N/A per axis' scale (0 for an axis without one) x 4, line count,
    then LINE_FIELDS per line): the force k_i i of each live line's current along its coil pair."""
    t = x[T]
    f[0, 0], f[1, 0] = p[0], p[1]
    for k in range(int(p[6])):
        o = 7 + LINE_FIELDS * k
        if p[o + 4] <= t < p[o + 5]:
            a = int(p[o])
            gain = envelope(t, p[o + 4], p[o + 5], p[o + 6])
            f[a // 2, 1 + a % 2] += gain * p[2 + a] * p[o + 2] * math.cos(2 * math.pi * p[o + 1] * t + p[o + 3])


class InjectionLaw(Effect):
    """The test signals of one injection point as a law of the run (not a catalogue effect)."""
    at: str = "v"

    def __init__(self, machine, injections, amb):
        super().__init__(machine)
        self.injections = [i for i in injections if i.at == self.at]
        self.amb = amb

    def lines(self) -> list[float]:
        """The line count, then LINE_FIELDS per line, padded with unused lines to a capacity of
        a power of two (at least MIN_CAPACITY): the composition of laws is compiled for the
        length of its parameters, so plans of 39 or 50 lines share one compilation."""
        rows = [v for i in self.injections for v in i.line_rows()]
        count = len(rows) // LINE_FIELDS
        capacity = max(MIN_CAPACITY, 1 << max(count - 1, 0).bit_length())
        return [float(count), *rows, *[0.0] * (LINE_FIELDS * (capacity - count))]

    def columns(self, t) -> dict[str, np.ndarray]:
        """The record's columns of these signals at the sample times t."""
        return {i.column: i.values(t) for i in self.injections}

    def wrench_at(self, t: float) -> np.ndarray:
        """(F_x, F_y, F_z N, T_x, T_y N m) the law puts on the centred rotor at time t: what a
        preload of the integrators must not take for the weight."""
        return np.zeros(5)

    def reading_offsets(self, t) -> np.ndarray | None:
        """What the probe columns must take back, (4, len(t)) m: a signal at the controller's
        input reaches the record's readings only through the kernel's shared reading slots."""
        return None


class SignalInjection(InjectionLaw):
    """Signals added to the sensor signal at the controller's input (V)."""
    name = "injection"
    kind = "reading"
    reading_stage = "controller"
    at = "v"
    law = staticmethod(signal_law)

    def law_params(self, at):
        scale = [0.0] * 4
        for i in self.injections:
            scale[i.axis_index] = 1.0 / self.amb.K_t
        return [*scale, *self.lines()]

    def reading_offsets(self, t):
        out = np.zeros((4, len(t)))
        for i in self.injections:
            out[i.axis_index] = i.values(t) / self.amb.K_t
        return out


class CurrentInjection(InjectionLaw):
    """Currents added to the coils' control current (A)."""
    name = "injection_current"
    planes = ("bearing1", "bearing2")
    actuator_frame = True
    adds_current = True
    at = "a"
    law = staticmethod(current_law)

    def law_params(self, at):
        scale = [0.0] * 4
        for i in self.injections:
            scale[i.axis_index] = self.amb.k_i
        return [*self.amb.z_b, *scale, *self.lines()]

    def wrench_at(self, t):
        out = np.zeros(5)
        axes = axes_params(self.machine)
        for i in self.injections:
            a = i.axis_index
            j = a // 2
            c, sn = axes[5 + 2 * j], axes[6 + 2 * j]       # bearing j's coil axes
            along = (c, sn) if a % 2 == 0 else (-sn, c)
            force = self.amb.k_i * float(i.values(np.array([t]))[0])
            fx, fy = force * along[0], force * along[1]
            z = self.amb.z_b[j]
            out += (fx, fy, 0.0, -z * fy, z * fx)
        return out


def injection_laws(machine, plan_: InjectionPlan | None, amb) -> dict[str, InjectionLaw]:
    """The laws a run's injection plan needs, by name (none without one)."""
    if plan_ is None or not plan_.injections:
        return {}
    out = {}
    for cls in (SignalInjection, CurrentInjection):
        law = cls(machine, plan_.injections, amb)
        if law.injections:
            out[law.name] = law
    return out
