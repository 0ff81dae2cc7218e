"""Harmonic steady state at constant speed: the exact long-time response of the
linear model with the turning pull of the motor.

Every signal is a sum of complex exponentials c_n e^{j nu_n t} over the frequencies
nu = k omega + 2 m Omega_s (k = +-1..3 shaft orders, m = -M..M), Omega_s = omega + pi f_slip.
Unbalance and runout drive the orders k at m = 0. The turning part of the pull,
F = P(t) d, P(t) = P+ e^{2 j Omega_s t} + P- e^{-2 j Omega_s t}, moves energy from node
(k, m) to (k, m +- 1): unbalance at 1X gives the field frequency f + f_slip (k = -1, m = 1),
which beats against 1X at f_slip.
"""
from __future__ import annotations

import numpy as np

from twin.linear.model import NS, LinearModel

M_DEFAULT = 4


class SteadyState:
    """Steady state at spin omega (rad/s), slip (Hz), rotor angle theta(t) = theta0 + omega t."""

    def __init__(self, machine, effects: dict, omega: float, slip_hz: float, theta0: float = 0.0,
                 M: int = M_DEFAULT):
        self.omega, self.slip_hz, self.theta0 = float(omega), float(slip_hz), float(theta0)
        lm = self.lm = LinearModel(machine, effects, omega, slip_hz)
        self.Omega = omega + np.pi * slip_hz
        ump = effects.get("ump")
        runout = effects.get("runout")
        orders = [1, 2, 3] if runout is not None else [1]
        ms = range(-M, M + 1) if ump is not None else [0]
        self.nodes = [(s * k, m) for k in orders for s in (1, -1) for m in ms]
        self.index = {n: i for i, n in enumerate(self.nodes)}
        self.nu = np.array([k * omega + 2 * m * self.Omega for k, m in self.nodes])
        nn = len(self.nodes)
        # direct inputs (state-space input vectors) and reading feedthrough at each node
        U = np.zeros((nn, NS), complex)
        R = np.zeros((nn, 4), complex)
        unb = effects.get("unbalance")
        if unb is not None:
            for zeta, Uk in unb.harmonic_forces():
                Fc = omega ** 2 * Uk * np.exp(1j * theta0)
                Bf = lm.B_force(zeta)
                U[self.index[(1, 0)]] += Bf @ np.array([Fc / 2, -1j * Fc / 2])
                U[self.index[(-1, 0)]] += Bf @ np.conj(np.array([Fc / 2, -1j * Fc / 2]))
        if runout is not None:
            for k, row in runout.harmonic_readings():
                c = np.asarray(row) * np.exp(1j * k * theta0) / 2
                R[self.index[(k, 0)]] += c
                R[self.index[(-k, 0)]] += np.conj(c)
            U += R @ lm.B_reading.T
        self.R = R
        # resolvent at every node in one batched solve
        Bm = lm.B_force(ump.z_m) if ump is not None else None
        rhs = U[:, :, None] if Bm is None else np.concatenate([U[:, :, None], np.broadcast_to(Bm, (nn, NS, 2))], axis=2)
        K = 1j * self.nu[:, None, None] * np.eye(NS)[None] - lm.A[None]
        sol = np.linalg.solve(K, rhs)
        X0 = sol[:, :, 0]
        Xm = sol[:, :, 1:] if Bm is not None else None
        if ump is not None:
            Cm = lm.C_station(ump.z_m)
            k_c = lm.pull_stiffness()
            c0 = k_c / 2 * np.exp(2j * (ump.p["field_angle"] + theta0))
            Pp = c0 / 2 * np.array([[1, -1j], [-1j, -1]])
            Pm = np.conj(Pp)
            # D_n = Cm X0_n + Cm Xm_n (P+ D_(k,m-1) + P- D_(k,m+1)), all nodes at once
            jm = np.array([self.index.get((k, m - 1), -1) for k, m in self.nodes])
            jp = np.array([self.index.get((k, m + 1), -1) for k, m in self.nodes])
            Hm = Cm[None] @ Xm                                   # (nn, 2, 2)
            A4 = np.zeros((nn, 2, nn, 2), complex)
            A4[np.arange(nn), :, np.arange(nn), :] = np.eye(2)
            for j, P in ((jm, Pp), (jp, Pm)):
                ok = np.nonzero(j >= 0)[0]
                A4[ok, :, j[ok], :] -= Hm[ok] @ P
            D = np.linalg.solve(A4.reshape(2 * nn, 2 * nn), (X0 @ Cm.T).reshape(-1)).reshape(nn, 2)
            FD = np.zeros((nn, 2), complex)
            for j, P in ((jm, Pp), (jp, Pm)):
                ok = np.nonzero(j >= 0)[0]
                FD[ok] += D[j[ok]] @ P.T
            self.X = X0 + np.einsum("nsa,na->ns", Xm, FD)
        else:
            self.X = X0
        self.Y = self.X @ lm.C_sensors.T + R   # reading coefficients (x1, y1, x2, y2)

    # evaluation -------------------------------------------------------------------
    def _sum(self, coef: np.ndarray, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = np.empty((coef.shape[1], len(t)))
        for a in range(0, len(t), 20000):
            E = np.exp(1j * np.outer(t[a:a + 20000], self.nu))
            out[:, a:a + 20000] = (E @ coef).real.T
        return out

    def readings(self, t) -> np.ndarray:
        """Probe readings (x1, y1, x2, y2) at times t, m: shape (4, len(t))."""
        return self._sum(self.Y, t)

    def states(self, t) -> np.ndarray:
        """Linear-model states (q, q', I, w) at times t: shape (16, len(t))."""
        return self._sum(self.X, t)

    def lines(self) -> list[tuple[float, np.ndarray]]:
        """[(frequency Hz, complex amplitude of x + j y at planes 1, 2)], forward > 0, backward < 0."""
        zc = np.column_stack([self.Y[:, 0] + 1j * self.Y[:, 1], self.Y[:, 2] + 1j * self.Y[:, 3]])
        return [(nu / (2 * np.pi), zc[i]) for i, nu in enumerate(self.nu)]


def unbalance_response(machine, effects: dict, rpm: float, slip_hz: float = 0.0) -> np.ndarray:
    """1X phasors of (x1, y1, x2, y2), m: reading = Re(X e^{j theta_r}), without the pull."""
    eff = {k: v for k, v in effects.items() if k not in ("ump", "ump_eddy", "runout")}
    ss = SteadyState(machine, eff, rpm * np.pi / 30, slip_hz)
    return 2 * ss.Y[ss.index[(1, 0)]]
