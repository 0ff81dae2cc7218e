"""Speed profiles: the spin speed, rotor angle and slip a run follows.

Time t = 0 is the start of the record; a run may start earlier (t < 0) to settle.
A profile is tabulated on a grid with constant angular acceleration and linear slip
on each segment, so a constant speed or a linear ramp is represented exactly.
"""
from __future__ import annotations

import math

import numpy as np

from twin.core.slip import slip_hz as table_slip

RPM = math.pi / 30  # rad/s per rpm


class SpeedProfile:
    """Reference spin omega(t) (rad/s), angle theta(t) (rad, 0 at t = 0), slip (Hz).

    t_grid: knots, s; omega: speed at the knots, rad/s; slip: slip at the knots, Hz.
    """

    def __init__(self, t_grid, omega, slip):
        self.t = np.asarray(t_grid, float)
        self.omega = np.asarray(omega, float)
        self.slip = np.asarray(slip, float)
        h = np.diff(self.t)
        self.alpha = np.append(np.diff(self.omega) / h, 0.0)
        self.dslip = np.append(np.diff(self.slip) / h, 0.0)
        dtheta = self.omega[:-1] * h + 0.5 * self.alpha[:-1] * h * h
        dphi = math.pi * (self.slip[:-1] * h + 0.5 * self.dslip[:-1] * h * h)
        self.theta = np.concatenate([[0.0], np.cumsum(dtheta)])
        self.phi = np.concatenate([[0.0], np.cumsum(dphi)])
        self._t0, self._n = float(self.t[0]), len(self.t)
        self._uniform_h = float(h[0]) if np.allclose(h, h[0], rtol=1e-9) else None
        self._refresh()
        th0, _, _, phi0, _ = self.at(0.0)      # angle and slip angle are zero at t = 0
        self.theta -= th0
        self.phi -= phi0
        self._refresh()

    def _refresh(self):
        self._lists = [a.tolist() for a in (self.t, self.omega, self.alpha, self.theta,
                                           self.slip, self.dslip, self.phi)]

    def shift_angle(self, theta0: float) -> None:
        """Make the rotor angle theta0 (rad) at t = 0."""
        self.theta += theta0
        self._refresh()

    def at(self, t: float):
        """(theta rad, omega rad/s, alpha rad/s^2, slip_angle rad, slip Hz) at time t (scalar, fast)."""
        T, W, A, TH, F, DF, PH = self._lists
        if self._uniform_h is not None:
            i = int((t - self._t0) / self._uniform_h)
        else:
            i = int(np.searchsorted(self.t, t, side="right") - 1)
        i = 0 if i < 0 else (self._n - 1 if i >= self._n else i)
        tau = t - T[i]
        w, a, f, df = W[i], A[i], F[i], DF[i]
        return (TH[i] + w * tau + 0.5 * a * tau * tau, w + a * tau, a,
                PH[i] + math.pi * (f * tau + 0.5 * df * tau * tau), f + df * tau)

    def table(self) -> tuple[np.ndarray, float]:
        """(rows t s, omega rad/s, alpha rad/s^2, theta rad, slip Hz, dslip Hz/s, phi rad at the
        knots, shape (7, n); the knot spacing s if uniform, else 0): what ``at`` reads, for the
        compiled step (twin.sim.kernel.profile_at)."""
        return np.array(self._lists, float), self._uniform_h or 0.0

    @property
    def t_start(self) -> float:
        return float(self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    # constructors -----------------------------------------------------------
    @classmethod
    def constant(cls, machine, rpm: float, duration: float, settle: float = 0.0, slip=None):
        f = table_slip(machine, rpm) if slip is None else float(slip)
        t = np.array([-settle, duration]) if settle > 0 else np.array([0.0, duration])
        return cls(t, [rpm * RPM] * len(t), [f] * len(t))

    @classmethod
    def ramp(cls, machine, rpm0: float, rpm1: float, duration: float, settle: float = 0.0, n: int = 400):
        """Linear ramp rpm0 -> rpm1 over [0, duration]; constant rpm0 while settling before."""
        t = np.linspace(0.0, duration, n + 1)
        rpm = rpm0 + (rpm1 - rpm0) * t / duration
        if settle > 0:
            t, rpm = np.concatenate([[-settle], t]), np.concatenate([[rpm0], rpm])
        return cls(t, rpm * RPM, table_slip(machine, rpm))

    @classmethod
    def from_record(cls, t, speed_rpm, slip_hz, settle: float = 0.0):
        """Follow a measurement's own speed and slip columns; hold the first values while settling."""
        t, w, f = np.asarray(t, float), np.asarray(speed_rpm, float) * RPM, np.asarray(slip_hz, float)
        t = t - t[0]
        if settle > 0:
            t, w, f = np.concatenate([[-settle], t]), np.concatenate([[w[0]], w]), np.concatenate([[f[0]], f])
        return cls(t, w, f)
