"""The rotation's lines in a record: the harmonics k f of the shaft frequency (and, where
the record resolves the slip, the pull's k f +- f_slip), fitted by least squares on the
record's rotor angle theta and subtracted, so that a 1X of tens of um leaves nothing that
leaks into what lies beside it (a mode rung by broadband forces, an injected test signal's
lines)."""
from __future__ import annotations

import numpy as np

CHUNK = 16384       # samples a block of the least squares' normal equations takes at once


def slip_angle(meas) -> np.ndarray:
    """The slip's angle 2 pi integral of f_slip dt, rad, at the record's samples (trapezoidal)."""
    slip = meas["slip_hz"]
    return 2 * np.pi * np.concatenate([[0.0], np.cumsum(0.5 * (slip[1:] + slip[:-1]) * np.diff(meas.t))])


def line_frequencies(shaft_hz: float, slip_hz: float, duration: float, top_hz: float) -> list[tuple[int, int]]:
    """(k, m) of the lines k f + m f_slip to remove: k = 1 .. up to ``top_hz``; m = -1, 0, 1
    where the record resolves f_slip (duration * f_slip > 2), else m = 0."""
    kmax = max(int(np.ceil(top_hz / shaft_hz)) + 1, 1)
    ms = (-1, 0, 1) if duration * slip_hz > 2 else (0,)
    return [(k, m) for k in range(1, kmax + 1) for m in ms]


def line_centres_hz(shaft_hz: float, slip_hz: float, lines) -> np.ndarray:
    """The frequencies k f + m f_slip of the lines (k, m), Hz."""
    return np.array([k * shaft_hz + m * slip_hz for k, m in lines])


def far_from(f_hz: np.ndarray, centres_hz: np.ndarray, guard_hz) -> np.ndarray:
    """Which of f_hz lie farther than ``guard_hz`` (one value, or one a frequency) from every centre."""
    if not len(centres_hz):
        return np.ones(len(f_hz), bool)
    return np.min(np.abs(np.asarray(f_hz)[:, None] - centres_hz[None, :]), axis=1) > guard_hz


def _basis(theta: np.ndarray, slip: np.ndarray, lines) -> np.ndarray:
    """(N, 1 + 2 L): a constant, then cos and sin of each line's phase k theta + m slip."""
    phases = np.array([k * theta + m * slip for k, m in lines])
    return np.vstack([np.ones_like(theta), np.cos(phases), np.sin(phases)]).T


def without_lines(x: np.ndarray, theta: np.ndarray, slip: np.ndarray, lines) -> np.ndarray:
    """x (channels, N) less its mean and, by least squares, the sinusoids at k theta + m slip
    (the normal equations summed CHUNK samples at a time: a long record's basis is never
    held whole)."""
    n = x.shape[1]
    gram = np.zeros((1 + 2 * len(lines),) * 2)
    moments = np.zeros((1 + 2 * len(lines), x.shape[0]))
    for start in range(0, n, CHUNK):
        part = slice(start, min(start + CHUNK, n))
        B = _basis(theta[part], slip[part], lines)
        gram += B.T @ B
        moments += B.T @ x[:, part].T
    coef = np.linalg.lstsq(gram, moments, rcond=1e-12)[0]
    out = np.array(x, float, copy=True)
    for start in range(0, n, CHUNK):
        part = slice(start, min(start + CHUNK, n))
        out[:, part] -= (_basis(theta[part], slip[part], lines) @ coef).T
    return out
