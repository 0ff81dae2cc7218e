"""Keyphasor-referenced 1X tracking against speed: Bode and polar data, critical speeds.

Per window of whole revolutions: the 1X phasor X of each channel (x ~ Re(X e^{j theta})),
amplitude 2|X| peak-to-peak and phase lag -arg X from the keyphasor, increasing against
rotation (unwrapped along speed), and the window's mean speed. A critical speed is an
amplitude peak that stands out of its neighbourhood and comes with a phase swing.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from twin.analysis.signals import CHANNELS

PROMINENCE = 0.03    # a peak stands this fraction above the lower of its two flanks,
SWING_DEG = 10.0     # the phase lag swings at least this much across it,
FLANK = 0.08         # flanks at +-8 % of the peak's speed, and it is the largest between them


def track(meas, revs: int = 4) -> dict:
    """1X against speed: {"speed_rpm", and per channel "amplitude_pkpk_m", "phase_lag_deg",
    "re_m", "im_m"}, sorted by speed."""
    th = meas["theta"]
    k = np.floor((th - th[0]) / (2 * np.pi) / revs).astype(int)
    edges = np.concatenate([[0], np.nonzero(np.diff(k))[0] + 1, [len(th)]])
    starts, stops = edges[:-2], edges[1:-1]          # whole windows only
    sp = np.array([np.mean(meas["speed_rpm"][a:b]) for a, b in zip(starts, stops)])
    order = np.argsort(sp)
    out = {"speed_rpm": sp[order]}
    e = np.exp(-1j * th)
    for c in CHANNELS:
        z = meas[c] * e
        cs = np.concatenate([[0], np.cumsum(z)])
        X = 2 * (cs[stops] - cs[starts]) / (stops - starts)
        X = X[order]
        lag = np.degrees(np.unwrap(-np.angle(X)))
        out[c] = {"amplitude_pkpk_m": 2 * np.abs(X), "phase_lag_deg": lag, "re_m": X.real, "im_m": X.imag}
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


def critical_peaks(speed, amp, lag, smooth: int = 5) -> list[CriticalSpeed]:
    """Amplitude peaks with their phase swing."""
    if len(amp) < 2 * smooth + 3:
        return []
    ker = np.ones(smooth) / smooth
    a = np.convolve(amp, ker, mode="same")
    out = []
    for i in range(smooth, len(a) - smooth):
        if not (a[i] >= a[i - 1] and a[i] > a[i + 1]):
            continue
        lo = np.nonzero(speed < speed[i] * (1 - FLANK))[0]
        hi = np.nonzero(speed > speed[i] * (1 + FLANK))[0]
        if not len(lo) or not len(hi) or a[i] < a[lo[-1]:hi[0] + 1].max():
            continue
        flank = min(a[lo[-1]], a[hi[0]])
        if a[i] < (1 + PROMINENCE) * flank:
            continue
        if abs(lag[hi[0]] - lag[lo[-1]]) < SWING_DEG:
            continue
        y0, y1, y2 = a[i - 1], a[i], a[i + 1]
        den = y0 - 2 * y1 + y2
        d = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        out.append(CriticalSpeed(rpm=float(speed[i] + d * (speed[i + 1] - speed[i - 1]) / 2),
                                 amplitude_pkpk_m=float(a[i]), phase_swing_deg=float(lag[hi[0]] - lag[lo[-1]])))
    return out


@dataclass(frozen=True)
class Bode:
    """The report of ``twin bode``: the 1X track against speed and each channel's critical speeds."""
    measurement: str | None
    revolutions_per_point: int
    critical_peaks: dict[str, list[CriticalSpeed]]
    track: dict                 # "speed_rpm" and per channel the track() columns, as lists

    @property
    def critical_speeds_rpm(self) -> dict[str, list[float]]:
        return {c: [p.rpm for p in v] for c, v in self.critical_peaks.items()}

    def to_dict(self) -> dict:
        return {"measurement": self.measurement, "revolutions_per_point": self.revolutions_per_point,
                "critical_speeds_rpm": self.critical_speeds_rpm,
                "critical_peaks": {c: [p.to_dict() for p in v] for c, v in self.critical_peaks.items()},
                "bode": self.track}

    def format(self) -> str:
        sp = self.track["speed_rpm"]
        L = [f"measurement  {self.measurement}",
             f"1X tracked   {len(sp)} points, {min(sp):.0f} - {max(sp):.0f} rpm, {self.revolutions_per_point} rev each",
             "critical speeds (amplitude peak with phase swing), rpm:"]
        for c, v in self.critical_peaks.items():
            L.append(f"  {c:<3} " + (", ".join(p.format() for p in v) if v else "none"))
        return "\n".join(L)


def bode(meas, revs: int = 4) -> Bode:
    """The Bode report of ``twin bode``."""
    tr = track(meas, revs)
    peaks = {c: critical_peaks(tr["speed_rpm"], tr[c]["amplitude_pkpk_m"], tr[c]["phase_lag_deg"])
             for c in CHANNELS}
    return Bode(measurement=meas.meta.get("source"), revolutions_per_point=revs, critical_peaks=peaks,
                track={"speed_rpm": tr["speed_rpm"].tolist(),
                       **{c: {k: v.tolist() for k, v in tr[c].items()} for c in CHANNELS}})


def linear_bode_peaks(machine, effects: dict, channel: str, rpm=None) -> list[float]:
    """Bode peaks (rpm) of one channel in the linear model's steady unbalance response."""
    from twin.linear.harmonic import unbalance_response

    rpm = np.arange(1500.0, 3800.0, 10.0) if rpm is None else np.asarray(rpm, float)
    i = CHANNELS.index(channel)
    X = np.array([unbalance_response(machine, effects, r)[i] for r in rpm])
    return critical_speeds(rpm, 2 * np.abs(X), np.degrees(np.unwrap(-np.angle(X))), smooth=1)
