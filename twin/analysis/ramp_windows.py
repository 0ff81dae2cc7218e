"""A ramp's quasi-steady windows, all of them at once.

Each window is held against its samples as the harmonic evaluator holds a steady record
(twin.analysis.harmonic_evaluator): its operating point (a line fitted to the rotor angle,
the mean slip), the angle's and the slip's departure from it (the wander, which turns the
lines), the projections B = E^H m of its samples on the lines (k, m) and their Gram matrix
G = E^H E, read from the table of the sums of a^p b^q. A window is not de-meaned (the
probe offsets are the whole record's mean) and its alignment is the ramp's, so none of
the harmonic evaluator's expansions in the speed shift is needed. Here every sum runs
over the whole record at once and is cut into the windows by ``np.add.reduceat``: a
ramp holds a thousand windows, whatever its length, and one evaluator each cost a
millisecond.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.analysis.harmonic_evaluator import WANDER_RAD
from twin.effects.linear_terms import SHAFT_ORDERS


@dataclass(frozen=True)
class WindowTerms:
    """The windows of one ramp: per window (W,) its first sample, samples, operating point
    (omega rad/s and the angle theta0 rad at t = 0 of the line fitted to its rotor angle;
    mean slip Hz), mid-time tc s, angular acceleration rad/s^2, the kept samples' power per
    channel (W, 4) m^2, projections B (W, nodes, 4) and Gram matrices G (W, nodes,
    nodes); per sample the line factors a, b (N,): line (k, m) of a sample's window is
    a^k b^m there."""
    starts: np.ndarray
    lengths: np.ndarray
    omega: np.ndarray
    theta0: np.ndarray
    slip: np.ndarray
    tc: np.ndarray
    alpha: np.ndarray
    power_channels: np.ndarray
    B: np.ndarray
    G: np.ndarray
    a: np.ndarray
    b: np.ndarray
    nodes: tuple

    def __len__(self) -> int:
        return len(self.starts)

    @property
    def index(self) -> dict:
        return {n: i for i, n in enumerate(self.nodes)}

    def nu(self, i: int) -> np.ndarray:
        """The lines' frequencies of window i, rad/s: k omega + 2 m (omega + pi slip)."""
        Omega = self.omega[i] + math.pi * self.slip[i]
        return np.array([k * self.omega[i] + 2 * m * Omega for k, m in self.nodes])


def line_nodes(M: int) -> tuple:
    """The lines (k, m) a window carries, as the harmonic evaluator orders them."""
    return tuple((s * k, m) for k in SHAFT_ORDERS for s in (1, -1) for m in range(-M, M + 1))


def window_terms(meas, bounds: list[tuple[int, int]], offset: np.ndarray, M: int) -> WindowTerms:
    """The terms of the windows [a, b) of ``bounds`` (covering the record), the probe
    offsets ``offset`` (4,) m taken off the samples."""
    starts = np.array([a for a, _ in bounds])
    lengths = np.array([b - a for a, b in bounds])
    which = np.repeat(np.arange(len(bounds)), lengths)          # each sample's window
    t, theta = meas.t, meas["theta"]
    omega, theta0 = angle_lines(t, theta, starts, lengths, which)
    slip = np.add.reduceat(np.asarray(meas["slip_hz"], float), starts) / lengths
    delta = theta - (theta0[which] + omega[which] * t)          # the angle's departure from its line
    wanders = np.maximum.reduceat(np.abs(delta), starts) > WANDER_RAD
    tc = 0.5 * (t[starts] + t[starts + lengths - 1])
    alpha = accelerations(t - tc[which], delta, starts, lengths, which)
    delta = np.where(wanders[which], delta, 0.0)
    slip_turn = np.where(wanders[which], slip_phases(t, meas["slip_hz"], slip, starts, lengths, which), 0.0)
    Omega = omega + math.pi * slip
    a = np.exp(1j * (omega[which] * t + delta))
    b = np.exp(2j * (Omega[which] * t + delta + slip_turn))
    kept = np.ones(len(t)) if meas.mask is None else meas.mask.astype(float)
    measured = (meas.displacements() - np.asarray(offset)[:, None]) * kept
    nodes = line_nodes(M)
    return WindowTerms(starts, lengths, omega, theta0, slip, tc, alpha,
                       np.add.reduceat(measured ** 2, starts, axis=1).T,
                       projections(a, b, measured, nodes, starts), gram(a, b, kept, nodes, M, starts),
                       a, b, nodes)


def angle_lines(t, theta, starts, lengths, which) -> tuple[np.ndarray, np.ndarray]:
    """(omega, theta0) of each window: the least-squares line through its rotor angle, about
    its mean time (twin.analysis.harmonic_evaluator.operating_point)."""
    t_mean = np.add.reduceat(t, starts) / lengths
    theta_mean = np.add.reduceat(theta, starts) / lengths
    dt = t - t_mean[which]
    spread = np.add.reduceat(dt * dt, starts)
    omega = np.where(lengths > 1, np.add.reduceat(dt * (theta - theta_mean[which]), starts)
                     / np.where(spread > 0, spread, 1.0), 0.0)
    return omega, theta_mean - omega * t_mean


def accelerations(tau, delta, starts, lengths, which) -> np.ndarray:
    """Each window's angular acceleration, rad/s^2: twice the curvature of the parabola
    fitted to its rotor angle (here to the angle's departure from its line, the same
    curvature) in its time from mid-window ``tau``, scaled to [-1, 1]; 0 for a window of
    three samples or fewer."""
    half = np.maximum.reduceat(np.abs(tau), starts)
    half = np.where(half > 0, half, 1.0)
    u = tau / half[which]
    powers = [np.ones_like(u), u, u * u, u ** 3, u ** 4]
    S = [np.add.reduceat(p, starts) for p in powers]
    R = [np.add.reduceat(p * delta, starts) for p in powers[:3]]
    normal = np.stack([np.stack(S[i:i + 3], axis=-1) for i in range(3)], axis=-2)     # (W, 3, 3)
    fitted = lengths > 3
    coefficients = np.zeros((len(starts), 3))
    if np.any(fitted):
        coefficients[fitted] = np.linalg.solve(normal[fitted], np.stack(R, axis=-1)[fitted][..., None])[..., 0]
    return 2 * coefficients[:, 2] / half ** 2


def slip_phases(t, slip_hz, slip, starts, lengths, which) -> np.ndarray:
    """pi (F(t) - f t) within each window, de-meaned: what the slip's departure from the
    window's mean f adds to the pull axis's angle (F the slip's integral from the window's
    start; twin.analysis.harmonic_evaluator.slip_phase)."""
    d = np.asarray(slip_hz, float) - slip[which]
    step = np.zeros(len(t))
    step[1:] = 0.5 * (d[1:] + d[:-1]) * np.diff(t)
    step[starts] = 0.0
    F = np.cumsum(step)
    F = F - F[starts][which]
    return math.pi * (F - (np.add.reduceat(F, starts) / lengths)[which])


def unit_powers(z: np.ndarray, p_max: int) -> list[np.ndarray]:
    """z^p for p = 0..p_max by repeated products (as the harmonic evaluator's line factors)."""
    out = [np.ones_like(z)]
    for _ in range(p_max):
        out.append(out[-1] * z)
    return out


def power_of(powers: list[np.ndarray], p: int) -> np.ndarray:
    """z^p from ``unit_powers`` for either sign of p (|z| = 1: z^-p = conj(z^p))."""
    return powers[p] if p >= 0 else np.conj(powers[-p])


def projections(a, b, measured, nodes, starts) -> np.ndarray:
    """B (W, nodes, 4): sum over each window of conj(a^k b^m) times the samples."""
    k_max, m_max = max(abs(k) for k, _ in nodes), max(abs(m) for _, m in nodes)
    powers_a, powers_b = unit_powers(a, k_max), unit_powers(b, m_max)
    out = np.empty((len(starts), len(nodes), measured.shape[0]), complex)
    for i, (k, m) in enumerate(nodes):
        line = np.conj(power_of(powers_a, k) * power_of(powers_b, m))
        out[:, i] = np.add.reduceat(line * measured, starts, axis=1).T
    return out


def gram(a, b, kept, nodes, M: int, starts) -> np.ndarray:
    """G (W, nodes, nodes): G_nm = sum over each window's kept samples of conj(line n) line m,
    read from the table T[p, q] = sum a^p b^q (|p| <= 2 k_max, |q| <= 2 M; T[-p, -q] is
    conj(T[p, q]))."""
    k_max = max(abs(k) for k, _ in nodes)
    P, Q = 2 * k_max, 2 * M
    powers_a, powers_b = unit_powers(a, P), unit_powers(b, Q)
    b_rows = np.array([power_of(powers_b, q) for q in range(-Q, Q + 1)])      # (2Q + 1, N)
    T = np.empty((len(starts), 2 * P + 1, 2 * Q + 1), complex)
    for p in range(P + 1):
        T[:, P + p] = np.add.reduceat(b_rows * (kept * powers_a[p]), starts, axis=1).T
    for p in range(1, P + 1):
        T[:, P - p] = np.conj(T[:, P + p, ::-1])
    ks, ms = np.array([k for k, _ in nodes]), np.array([m for _, m in nodes])
    return T[:, ks[None, :] - ks[:, None] + P, ms[None, :] - ms[:, None] + Q]
