"""Keyphasor-referenced 1X tracking against speed: Bode and polar data, critical speeds.

Per window of whole revolutions: the 1X phasor X of each channel (x ~ Re(X e^{j theta})),
amplitude 2|X| peak-to-peak and phase lag -arg X from the keyphasor, increasing against
rotation (unwrapped along speed), and the window's mean speed. A critical speed is an
amplitude peak that stands out of its neighbourhood and comes with a phase swing.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from twin.analysis.signals import CHANNELS
from twin.analysis.slow_roll import UNBALANCE_NOTE, acceleration

PROMINENCE = 0.03    # a peak stands this fraction above the lower of its two flanks,
SWING_DEG = 10.0     # the phase lag swings at least this much across it,
FLANK = 0.08         # flanks at +-8 % of the peak's speed, and it is the largest between them


def track(meas, revs: int = 4, slow_roll=None) -> dict:
    """1X against speed: {"speed_rpm", and per channel "amplitude_pkpk_m", "phase_lag_deg",
    "re_m", "im_m"}, sorted by speed. ``slow_roll`` (twin.analysis.slow_roll.SlowRoll): each
    point loses the slow roll's runout as it reads at the point's speed, given per channel
    as "slow_roll_re_m", "slow_roll_im_m"."""
    th = meas["theta"]
    k = np.floor((th - th[0]) / (2 * np.pi) / revs).astype(int)
    edges = np.concatenate([[0], np.nonzero(np.diff(k))[0] + 1, [len(th)]])
    starts, stops = edges[:-2], edges[1:-1]          # whole windows only
    sp = np.array([np.mean(meas["speed_rpm"][a:b]) for a, b in zip(starts, stops)])
    order = np.argsort(sp)
    out = {"speed_rpm": sp[order]}
    e = np.exp(-1j * th)
    runout = None
    if slow_roll is not None:            # (points, 4), each at its speed and the ramp's acceleration there
        alpha = acceleration(sp, 0.5 * (meas.t[starts] + meas.t[stops - 1]))
        runout = slow_roll.carried(sp[order], alpha[order])
    for i, c in enumerate(CHANNELS):
        z = meas[c] * e
        cs = np.concatenate([[0], np.cumsum(z)])
        X = 2 * (cs[stops] - cs[starts]) / (stops - starts)
        X = X[order]
        if runout is not None:
            X = X - runout[:, i]
        lag = np.degrees(np.unwrap(-np.angle(X)))
        out[c] = {"amplitude_pkpk_m": 2 * np.abs(X), "phase_lag_deg": lag, "re_m": X.real, "im_m": X.imag}
        if runout is not None:
            out[c].update(slow_roll_re_m=runout[:, i].real, slow_roll_im_m=runout[:, i].imag)
    return out


@dataclass(frozen=True)
class CriticalSpeed:
    """An amplitude peak with a phase swing across it."""
    rpm: float
    amplitude_pkpk_m: float
    phase_swing_deg: float

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        return (f"{self.rpm:.0f} ({self.amplitude_pkpk_m * 1e6:.1f} um pk-pk, "
                f"phase swing {self.phase_swing_deg:.0f} deg)")


def critical_speeds(speed, amp, lag, smooth: int = 5) -> list[float]:
    """Amplitude peaks with a phase swing, rpm (parabolic refinement of the peak)."""
    return [c.rpm for c in critical_peaks(speed, amp, lag, smooth)]


def smoothed(amp, smooth: int = 5) -> np.ndarray:
    """A centred running mean over ``smooth`` points (odd; an even one is taken one
    larger), shrinking towards the track's ends so that every point has its value: the
    end points are their own."""
    amp = np.asarray(amp, float)
    n, half = len(amp), max(smooth, 1) // 2
    cs = np.concatenate([[0.0], np.cumsum(amp)])
    i = np.arange(n)
    h = np.minimum(half, np.minimum(i, n - 1 - i))
    return (cs[i + h + 1] - cs[i - h]) / (2 * h + 1)


def flanks(speed, i: int) -> tuple[int, int, int]:
    """The points at -+FLANK of point i's speed (the last below, the first above), or the
    track's ends where it stops short of them; and how many of the two it reaches."""
    lo = np.nonzero(speed < speed[i] * (1 - FLANK))[0]
    hi = np.nonzero(speed > speed[i] * (1 + FLANK))[0]
    return (int(lo[-1]) if len(lo) else 0), (int(hi[0]) if len(hi) else len(speed) - 1), bool(len(lo)) + bool(len(hi))


def critical_peaks(speed, amp, lag, smooth: int = 5) -> list[CriticalSpeed]:
    """Amplitude peaks with their phase swing. Every point of the track is looked at (the
    smoothing shrinks at its ends): a peak near an end is tested with the flank the track
    has there (the other must reach its full FLANK). A maximum at the very end is only a
    rising edge (``rising_edges``)."""
    speed, amp, lag = (np.asarray(v, float) for v in (speed, amp, lag))
    if len(amp) < 3:
        return []
    a = smoothed(amp, smooth)
    out = []
    for i in range(1, len(a) - 1):
        if not (a[i] >= a[i - 1] and a[i] > a[i + 1]):
            continue
        lo, hi, full = flanks(speed, i)
        if not full or a[i] < a[lo:hi + 1].max():
            continue
        flank = min(a[lo], a[hi])
        if a[i] < (1 + PROMINENCE) * flank:
            continue
        if abs(lag[hi] - lag[lo]) < SWING_DEG:
            continue
        y0, y1, y2 = a[i - 1], a[i], a[i + 1]
        den = y0 - 2 * y1 + y2
        d = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        out.append(CriticalSpeed(rpm=float(speed[i] + d * (speed[i + 1] - speed[i - 1]) / 2),
                                 amplitude_pkpk_m=float(a[i]), phase_swing_deg=float(lag[hi] - lag[lo])))
    return out


@dataclass(frozen=True)
class RisingEdge:
    """The 1X amplitude still rising, with a phase swing, at an end of the track: a
    critical speed may lie beyond it, not located."""
    rpm: float                  # the track's end
    amplitude_pkpk_m: float
    phase_swing_deg: float      # over the last FLANK of speed
    beyond: str                 # "below" or "above"

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        return (f"rising at the track's end, {self.rpm:.0f} rpm ({self.amplitude_pkpk_m * 1e6:.1f} um pk-pk, phase "
                f"swing {self.phase_swing_deg:.0f} deg): a critical speed may lie {self.beyond}, not located")


def rising_edges(speed, amp, lag, smooth: int = 5) -> list[RisingEdge]:
    """The track's ends where the amplitude is still rising into them with a phase swing."""
    speed, amp, lag = (np.asarray(v, float) for v in (speed, amp, lag))
    if len(amp) < 3:
        return []
    a = smoothed(amp, smooth)
    out = []
    for e, step in ((0, 1), (len(a) - 1, -1)):
        if not a[e] > a[e + step]:
            continue
        lo, hi, full = flanks(speed, e)
        far = hi if step == 1 else lo
        if not full or a[e] < a[min(e, far):max(e, far) + 1].max() or a[e] < (1 + PROMINENCE) * a[far]:
            continue
        if abs(lag[e] - lag[far]) < SWING_DEG:
            continue
        out.append(RisingEdge(float(speed[e]), float(a[e]), float(lag[e] - lag[far]),
                              "below" if speed[e] < speed[far] else "above"))
    return out


@dataclass(frozen=True)
class Bode:
    """The report of ``twin bode``: the 1X track against speed and each channel's critical speeds."""
    measurement: str | None
    revolutions_per_point: int
    critical_peaks: dict[str, list[CriticalSpeed]]
    track: dict                 # "speed_rpm" and per channel the track() columns, as lists
    slow_roll: dict | None = None                # the slow roll subtracted (twin.analysis.slow_roll), if any
    slow_roll_lines: list[str] = field(default_factory=list, repr=False, compare=False)
    rising_edges: dict[str, list[RisingEdge]] = field(default_factory=dict)   # per channel, the ends still rising

    @property
    def critical_speeds_rpm(self) -> dict[str, list[float]]:
        return {c: [p.rpm for p in v] for c, v in self.critical_peaks.items()}

    def to_dict(self) -> dict:
        return {"measurement": self.measurement, "revolutions_per_point": self.revolutions_per_point,
                "critical_speeds_rpm": self.critical_speeds_rpm,
                "critical_peaks": {c: [p.to_dict() for p in v] for c, v in self.critical_peaks.items()},
                "rising_edges": {c: [e.to_dict() for e in v] for c, v in self.rising_edges.items()},
                "bode": self.track, "slow_roll": self.slow_roll}

    def format(self) -> str:
        sp = self.track["speed_rpm"]
        L = [f"measurement  {self.measurement}",
             f"1X tracked   {len(sp)} points, {min(sp):.0f} - {max(sp):.0f} rpm, {self.revolutions_per_point} rev each"
             + (", slow-roll compensated" if self.slow_roll else ""),
             *self.slow_roll_lines,
             "critical speeds (amplitude peak with phase swing), rpm:"]
        for c, v in self.critical_peaks.items():
            edges = self.rising_edges.get(c, [])
            L.append(f"  {c:<3} " + "; ".join([", ".join(p.format() for p in v) if v else "none",
                                                 *(e.format() for e in edges)]))
        return "\n".join(L)


def bode(meas, revs: int = 4, slow_roll=None) -> Bode:
    """The Bode report of ``twin bode``; ``slow_roll``: compensated (``track``)."""
    tr = track(meas, revs, slow_roll)
    peaks = {c: critical_peaks(tr["speed_rpm"], tr[c]["amplitude_pkpk_m"], tr[c]["phase_lag_deg"])
             for c in CHANNELS}
    edges = {c: rising_edges(tr["speed_rpm"], tr[c]["amplitude_pkpk_m"], tr[c]["phase_lag_deg"]) for c in CHANNELS}
    report, lines = None, []
    if slow_roll is not None:
        report, lines = slow_roll_summary(slow_roll, tr["speed_rpm"])
    return Bode(measurement=meas.meta.get("source"), revolutions_per_point=revs, critical_peaks=peaks,
                track={"speed_rpm": tr["speed_rpm"].tolist(),
                       **{c: {k: v.tolist() for k, v in tr[c].items()} for c in CHANNELS}},
                slow_roll=report, slow_roll_lines=lines, rising_edges=edges)


def slow_roll_summary(sr, speed_rpm) -> tuple[dict, list[str]]:
    """The JSON's ``slow_roll`` and its lines: the slow roll, and per channel the largest
    vector subtracted along the track and the largest share a wholly wrong balance state
    would leave (the model's slow-roll unbalance response carried as the runout is)."""
    sub, unb = np.abs(sr.carried(speed_rpm)), np.abs(sr.unbalance_carried(speed_rpm))
    per = {}
    lines = [*sr.format_lines(), "  along the track (pk-pk um)  largest subtracted     unbalance share*"]
    for i, c in enumerate(CHANNELS):
        k, u = int(np.argmax(sub[:, i])), int(np.argmax(unb[:, i]))
        per[c] = {"max_pkpk_m": float(2 * sub[k, i]), "max_at_rpm": float(speed_rpm[k]),
                  "unbalance_carried_max_pkpk_m": float(2 * unb[u, i]), "unbalance_carried_at_rpm": float(speed_rpm[u])}
        lines.append(f"  {c:<4}                        {2 * sub[k, i] * 1e6:7.3f} at {speed_rpm[k]:5.0f}    "
                     f"{2 * unb[u, i] * 1e6:7.3f} at {speed_rpm[u]:5.0f}")
    lines.append(UNBALANCE_NOTE)
    return {"applied": True, **sr.to_dict(), "subtracted": per}, lines


def linear_bode_peaks(machine, effects: dict, channel: str, rpm=None) -> list[float]:
    """Bode peaks (rpm) of one channel in the linear model's steady unbalance response."""
    from twin.linear.harmonic import unbalance_response

    rpm = np.arange(1500.0, 3800.0, 10.0) if rpm is None else np.asarray(rpm, float)
    i = CHANNELS.index(channel)
    X = np.array([unbalance_response(machine, effects, r)[i] for r in rpm])
    return critical_speeds(rpm, 2 * np.abs(X), np.degrees(np.unwrap(-np.angle(X))), smooth=1)
