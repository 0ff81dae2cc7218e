"""The Campbell diagram: each rotor mode's damped natural frequency and damping ratio
against spin speed, forward and backward (the gyroscopic split), with the 1X line and the
critical speeds where it crosses them.

The modes are the linear model's (twin.linear.shapes.mode_shapes: rotor_modes with their
shapes) at each speed, slip from the machine's table. They are followed from speed to
speed by their frequency (extrapolated from the two speeds before) and eigenvector (one
minus the modal assurance criterion), an assignment that lets modes cross; a track is
named by its shape and whirl at the top speed, where the split is widest. A critical
speed is where a track's frequency, times 60, equals the speed: found between two grid
speeds by the secant rule on the model itself (each step the model's mode nearest the
track). Unbalance excites the forward ones; an isotropic machine's backward ones show
only with anisotropy or in the full spectrum's negative side.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.core.errors import UnstableMachine, UsageError
from twin.effects import ALWAYS_ON
from twin.linear.shapes import mode_shapes
from twin.linear.stability import loop_model, unstable_mode


@dataclass(frozen=True)
class Track:
    """One mode followed over the speeds; ``whirl_name`` is its whirl at the top speed, where
    the gyroscopic split is widest (``whirl``: at each speed)."""
    name: str
    whirl_name: str
    freq_hz: np.ndarray
    zeta: np.ndarray
    whirl: list[str] = field(compare=False)

    def to_dict(self) -> dict:
        return {"name": self.name, "whirl": self.whirl_name, "freq_hz": self.freq_hz.tolist(), "zeta": self.zeta.tolist()}


@dataclass(frozen=True)
class CriticalSpeed:
    """A crossing of the 1X line with a mode: the speed, its frequency (= rpm/60) and damping."""
    rpm: float
    freq_hz: float
    zeta: float
    mode: str
    whirl: str

    def to_dict(self) -> dict:
        return {"rpm": self.rpm, "freq_hz": self.freq_hz, "zeta": self.zeta, "mode": self.mode, "whirl": self.whirl}


@dataclass(frozen=True)
class Campbell:
    """The report of ``twin campbell``."""
    effects: list[str]
    controller_hz: float
    rpm: np.ndarray
    tracks: list[Track]
    critical_speeds: list[CriticalSpeed]
    unstable: list[str]              # one line per speed range where the loop is unstable

    def to_dict(self) -> dict:
        return {"effects": list(self.effects), "controller_hz": self.controller_hz or None,
                "rpm": self.rpm.tolist(), "modes": [t.to_dict() for t in self.tracks],
                "critical_speeds": [c.to_dict() for c in self.critical_speeds], "unstable": list(self.unstable)}

    def format(self) -> str:
        law = f"digital controller at {self.controller_hz:g} Hz" if self.controller_hz else "continuous controller"
        L = [f"Campbell diagram 0 - {self.rpm[-1]:g} rpm ({', '.join(self.effects)}; {law})",
             "damped natural frequency, Hz (damping ratio)"]
        picks = np.unique(np.linspace(0, len(self.rpm) - 1, min(len(self.rpm), 5)).round().astype(int))
        L.append("  " + f"{'mode':<22}" + "".join(f"{self.rpm[i]:>16.0f}" for i in picks) + "  rpm")
        for t in self.tracks:
            L.append("  " + f"{t.name:<22}" + "".join(f"{t.freq_hz[i]:>8.2f} ({t.zeta[i]:5.3f})" for i in picks))
        L.append("critical speeds (1X crossings; unbalance excites the forward and planar modes, a backward "
                 "one only through anisotropy)")
        for c in self.critical_speeds:
            L.append(f"  {c.rpm:8.1f} rpm  {c.freq_hz:7.2f} Hz  damping {c.zeta:5.3f}  {c.mode}")
        if not self.critical_speeds:
            L.append("  none in the range")
        L += [f"unstable: {u}" for u in self.unstable]
        return "\n".join(L)


def _mac(a: np.ndarray, b: np.ndarray) -> float:
    """Modal assurance criterion of two rotor displacement vectors (complex, q only)."""
    den = np.vdot(a, a).real * np.vdot(b, b).real
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def _track(speeds_modes, rpm):
    """Assign each speed's modes to tracks; returns tracks as lists of modes (None where missing)."""
    from scipy.optimize import linear_sum_assignment
    n_tracks = max(len(m) for m in speeds_modes)
    first = next(m for m in speeds_modes if len(m) == n_tracks)
    tracks = [[None] * len(rpm) for _ in range(n_tracks)]
    k0 = speeds_modes.index(first)
    for j, mode in enumerate(first):
        tracks[j][k0] = mode
    for order in (range(k0 + 1, len(rpm)), range(k0 - 1, -1, -1)):
        for k in order:
            step = 1 if order.step == 1 else -1
            cost = np.full((n_tracks, len(speeds_modes[k])), 1e9)
            for j, tr in enumerate(tracks):
                prev = tr[k - step]
                if prev is None:
                    continue
                before = tr[k - 2 * step] if 0 <= k - 2 * step < len(rpm) else None
                pred = prev.freq_hz if before is None else 2 * prev.freq_hz - before.freq_hz
                for i, mode in enumerate(speeds_modes[k]):
                    cost[j, i] = (abs(mode.freq_hz - pred) / max(pred, 1e-9)
                                  + 0.1 * (1 - _mac(prev.vector[:4], mode.vector[:4])))
            rows, cols = linear_sum_assignment(cost)
            for j, i in zip(rows, cols):
                if cost[j, i] < 1e8:
                    tracks[j][k] = speeds_modes[k][i]
    return tracks


def _direction(v: np.ndarray) -> str:
    """The axis a planar mode moves along: x or y (its displacement and slope together)."""
    return "x" if abs(v[0]) ** 2 + abs(v[2]) ** 2 > abs(v[1]) ** 2 + abs(v[3]) ** 2 else "y"


def _names(tracks) -> list[tuple[str, str]]:
    """(name, whirl) of each track: its shape and whirl at the top speed."""
    last = [next(m for m in reversed(tr) if m is not None) for tr in tracks]
    names = [f"{m.shape} {m.whirl}" + (f" ({_direction(m.vector)})" if m.whirl == "planar" else "") for m in last]
    for n in sorted(set(names)):   # anisotropy: two planar modes of one shape
        same = [i for i, m in enumerate(names) if m == n]
        if len(same) > 1:
            for k, i in enumerate(same, start=1):
                names[i] = f"{n} {k}"
    return [(n, m.whirl) for n, m in zip(names, last)]


def campbell(machine, names, rpm_to: float, n: int = 61, rpm_from: float = 0.0,
             controller_hz: float | None = None) -> Campbell:
    """The Campbell diagram of ``machine`` with the effects ``names`` (besides the always-on
    ones) from rpm_from to rpm_to (n speeds); the controller at controller_hz (None: the
    machine's, 0: continuous)."""
    rpm = np.linspace(rpm_from, rpm_to, n)
    models = [loop_model(machine, names, float(r), controller_hz) for r in rpm]
    modes = [mode_shapes(m) for m in models]
    unstable = _unstable_ranges(models, rpm)
    if not all(modes):
        if unstable:
            raise UnstableMachine(unstable[0])
        raise UsageError(f"the linear model has no rotor modes at some speed of {rpm_from:g} - {rpm_to:g} rpm")
    tracks = _track(modes, rpm)
    labels = _names(tracks)
    out = []
    for (name, whirl), tr in zip(labels, tracks):
        f = np.array([m.freq_hz if m is not None else np.nan for m in tr])
        z = np.array([m.zeta if m is not None else np.nan for m in tr])
        out.append(Track(name, whirl, f, z, [m.whirl if m is not None else "" for m in tr]))
    crit = []
    for t, tr in zip(out, tracks):
        g = t.freq_hz * 60 - rpm
        for i in np.nonzero((np.sign(g[:-1]) != np.sign(g[1:])) & np.isfinite(g[:-1]) & np.isfinite(g[1:]))[0]:
            crit.append(_crossing(machine, names, controller_hz, rpm[i], rpm[i + 1], g[i], g[i + 1], t.name,
                                  t.whirl_name, tr[i]))
    crit.sort(key=lambda c: c.rpm)
    rate = 1.0 / models[0].T if models[0].sampled else 0.0
    return Campbell([*ALWAYS_ON, *[n for n in names if n not in ALWAYS_ON]], rate, rpm, out, crit, unstable)


def _crossing(machine, names, controller_hz, r0, r1, g0, g1, name, whirl, m0) -> CriticalSpeed:
    """The speed between r0 and r1 where the track's frequency times 60 is the speed
    (regula falsi on the model; at each step the mode nearest r/60 Hz that looks like the
    track's mode m0 at r0). ``whirl``: the track's (a degenerate pair's modes have none of
    their own)."""
    mode, r = m0, r0
    for _ in range(40):
        r = r0 - g0 * (r1 - r0) / (g1 - g0)
        cand = mode_shapes(loop_model(machine, names, float(r), controller_hz))
        mode = min(cand, key=lambda m: abs(m.freq_hz * 60 - r) / max(r, 1.0) + (1 - _mac(m.vector[:4], m0.vector[:4])))
        g = mode.freq_hz * 60 - r
        if abs(g) < 1e-7 * max(r, 1.0) or abs(r1 - r0) < 1e-6:
            break
        if np.sign(g) == np.sign(g0):
            r0, g0 = r, g
        else:
            r1, g1 = r, g
    return CriticalSpeed(float(r), float(mode.freq_hz), float(mode.zeta), name, whirl)


def _unstable_ranges(models, rpm) -> list[str]:
    """One line per run of grid speeds where the loop is unstable: the speeds and the mode at the first."""
    out, start = [], None
    for k, m in enumerate(models):
        bad = unstable_mode(m)
        if bad is not None and start is None:
            start, line = k, bad
        if (bad is None or k == len(models) - 1) and start is not None:
            end = k if bad is not None else k - 1
            out.append(f"{rpm[start]:g} - {rpm[end]:g} rpm: {line}")
            start = None
    return out
