"""Harmonic steady state at constant speed: the exact long-time response of the
linear model with the turning pull of the motor.

Every signal is a sum of complex exponentials c_n e^{j nu_n t} over the frequencies
nu = k omega + 2 m Omega_s (k = +-1..3 shaft orders, m = -M..M), Omega_s = omega + pi f_slip.
Unbalance and runout drive the orders k at m = 0. The turning part of the pull,
F = P(t) d, P(t) = P+ e^{2 j Omega_s t} + P- e^{-2 j Omega_s t}, moves energy from node
(k, m) to (k, m +- 1): unbalance at 1X gives the field frequency f + f_slip (k = -1, m = 1),
which beats against 1X at f_slip.

A digital controller (the Suspension's sample_rate_hz; twin.sim.kernel's ``_tick``)
samples the readings every T, steps its PID by Tustin's rule and holds the current. The
rotor then sees, at each line nu, the discrete PID's response C_d(e^{j nu T}) times the
hold (1 - e^{-j nu T})/(j nu T) = e^{-j nu T/2} sin(nu T/2)/(nu T/2): the model's
``loop_matrix`` at nu. The hold also puts the line's current at nu + 2 pi k/T (k != 0), smaller by
nu/|nu + 2 pi k/T| (1.7e-3 for 33 Hz at 20 kHz), and the rotor answers a force there
as a bare mass: a displacement 7e-9 of the line's on the reference machine at 2000 rpm
and 20 kHz (3e-8 at 6000 rpm; it grows as T^3, 3e-7 at 10 kHz and 6000 rpm), which the
samples fold back onto nu and which is left out. The controller states I, w of
``states`` are then their values just after a sample at t.
"""
from __future__ import annotations

import numpy as np

from twin.effects.linear_terms import PullFactor, ReadingAtOrder, SpinForce, TurningPull
from twin.linear.model import NS, LinearModel

#: the lines m = -M..M of the pull's ladder the steady state carries. A turning pull alone
#: couples 1X only to the field frequency (k = -1, m = 1) and back, the lines past |m| = 1
#: vanish (1e-20 of the largest); anisotropy lets the ladder go on, each rung ~1e-4 of the
#: last: leaving out |m| > 2 misses at most 4e-6 of the largest line on the reference
#: machine with the pull x3 and delta 0.3 (6e-5 with the pull x5 and delta 0.4 at 1200 rpm;
#: M = 4 took 1.8 times the solves for under 1e-11 more)
M_DEFAULT = 2


class SteadyStates:
    """Steady states of one linear model at S operating points at once: spins omega
    (rad/s), slips (Hz) and, on a ramp, angular accelerations alpha (rad/s^2) (S,), the
    rotor angle theta(t) = theta0 + omega t. The model's matrices move with the operating
    point as ``LinearModel.speed_changes`` says, and every solve is batched over the
    points. ``X`` (S, nodes, 16) and ``Y`` (S, nodes, 4) hold the lines of each.

    ``alpha``: the quasi-steady state of a slow ramp at that speed, the spin force then
    (omega^2 - j alpha / k) U e^{j k theta} (docs/physics.md's unbalance force at order k = 1;
    a body turning at k theta in general); 0 at constant speed. The response then lags
    the sweep: with x = X(t) e^{j phi(t)}, phi' = nu(t), the loop's operator
    L(nu - j d/dt) X = B U(t) gives to first order in the rates
    X = R B U + j R L' (d/dt)(R B U), R = L(nu)^-1, L' = dL/dnu (j I for the continuous
    law), d/dt(R B U) = -R L' R nu' B U + R B U', nu' = (k + 2 m) alpha, U' the spin
    force's 2 omega alpha U. It is added to each line's direct response (the pull's
    coupling of the lines then carries it; the coupling's own lag is left out).

    Built from the effects' declared terms (twin.effects.linear_terms): the linear model,
    the SpinForce and ReadingAtOrder terms as direct inputs at their orders, and the
    turning part of every TurningPull as the coupling between lines."""

    def __init__(self, model: LinearModel, omegas, slips, alphas=None, theta0: float = 0.0, M: int = M_DEFAULT):
        self.model, self.theta0 = model, float(theta0)
        self.omega = np.atleast_1d(np.asarray(omegas, float))
        self.slip_hz = np.atleast_1d(np.asarray(slips, float))
        self.alpha = np.zeros_like(self.omega) if alphas is None else np.atleast_1d(np.asarray(alphas, float))
        self.Omega = self.omega + np.pi * self.slip_hz      # speed of the pull's axis, rad/s
        self._place_nodes(M)
        self.loop = self._loops()
        inputs, self.reading_added = self._direct_inputs()
        X_direct = self._direct_response(inputs)
        if np.any(self.alpha):
            X_direct = X_direct + self._sweep_lag(X_direct, self._spin_input_rates())
        self.X = X_direct if not model.pulls else X_direct + self._pull_coupling(X_direct)
        self.Y = self.X @ model.C_sensors.T + self.reading_added   # reading coefficients (x1, y1, x2, y2)
        if model.lags:    # what the probes' electronics put out (sensor_lag), as a record holds it
            self.Y = self.Y * model.path_factors(self.nu)[1][..., None]

    def _place_nodes(self, M: int) -> None:
        """The lines (k, m) at nu = k omega + 2 m Omega: the orders k (1 and every declared
        order, both signs), and m = -M..M when a pull turns (else m = 0)."""
        model = self.model
        orders = sorted({1, *(t.order for t in model.declared(SpinForce)),
                         *(t.order for t in model.declared(ReadingAtOrder))})
        ms = range(-M, M + 1) if model.pulls else [0]
        self.nodes = [(s * k, m) for k in orders for s in (1, -1) for m in ms]
        self.index = {n: i for i, n in enumerate(self.nodes)}
        k = np.array([k for k, _ in self.nodes], float)
        m = np.array([m for _, m in self.nodes], float)
        self.nu = np.outer(self.omega, k) + 2 * np.outer(self.Omega, m)     # (S, nodes)
        self.nu_order = k + 2 * m                        # d nu / d omega at a fixed slip

    def _loops(self) -> np.ndarray:
        """The loop at each point and line (S, nodes, 16, 16); one point at the model's own
        operating point reads the model's kept loop matrix."""
        model, nu = self.model, self.nu
        if len(self.omega) == 1 and self.omega[0] == model.omega and self.slip_hz[0] == model.slip_hz:
            return model.loop_matrix(nu[0])[None]
        return model.kept(("loops", nu.tobytes(), self.omega.tobytes(), self.slip_hz.tobytes()),
                          lambda: model.loop_matrices(nu, model.speed_changes(self.omega, self.slip_hz)))

    def _spin_forces(self, rate: bool = False):
        """[(node of order k, node of -k, state-space input (S, 16) at +k)] of every spin
        force: F = Re([F_c, -j F_c] e^{j k omega t}), F_c = (omega^2 - j alpha / k) U e^{j k
        theta0}; with ``rate``, its d/dt on a ramp, (omega^2)' = 2 omega alpha."""
        out = []
        for t in self.model.declared(SpinForce):
            scale = 2 * self.omega * self.alpha if rate else self.omega ** 2 - 1j * self.alpha / t.order
            F_c = scale * t.U * np.exp(1j * t.order * self.theta0)
            b = self.model.B_force(t.z) @ np.array([0.5, -0.5j])
            out.append((self.index[(t.order, 0)], self.index[(-t.order, 0)], F_c[:, None] * b[None]))
        return out

    def _direct_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """(state-space input vectors (S, nodes, 16), reading feedthrough (S, nodes, 4)) at each node."""
        model, theta0 = self.model, self.theta0
        S, N = self.nu.shape
        inputs = self._placed(self._spin_forces())
        readings = np.zeros((S, N, 4), complex)
        added = model.declared(ReadingAtOrder)
        for t in added:
            c = np.asarray(t.R) * np.exp(1j * t.order * theta0) / 2
            readings[:, self.index[(t.order, 0)]] += c
            readings[:, self.index[(-t.order, 0)]] += np.conj(c)
        if added:    # the controller acts on the reading
            inputs += model.reading_inputs(self.nu.reshape(-1), readings.reshape(-1, 4)).reshape(S, N, NS)
        return inputs, readings

    def _spin_input_rates(self) -> np.ndarray:
        """d/dt of the spin forces' inputs on a ramp (S, nodes, 16)."""
        return self._placed(self._spin_forces(rate=True))

    def _placed(self, forces) -> np.ndarray:
        """The state-space inputs (S, nodes, 16) of ``_spin_forces``: each at its +k line and,
        conjugated, at its -k line (the force is real)."""
        out = np.zeros(self.nu.shape + (NS,), complex)
        for up, down, b in forces:
            out[:, up] += b
            out[:, down] += np.conj(b)
        return out

    def _sweep_lag(self, X0: np.ndarray, input_rates: np.ndarray) -> np.ndarray:
        """The first-order lag of the direct response behind a ramp (see the class):
        (S, nodes, 16), at the lines the direct inputs drive (zero at the others)."""
        driven = np.nonzero(np.any(X0 != 0, axis=(0, 2)) | np.any(input_rates != 0, axis=(0, 2)))[0]
        nu = self.nu[:, driven]
        L = self.loop[:, driven]
        dL = self.model.loop_derivative(nu)
        nu_rate = self.alpha[:, None] * self.nu_order[None, driven]

        def dL_times(v):
            return dL * v if np.isscalar(dL) else np.einsum("snab,snb->sna", dL, v)

        R = self._resolvent(driven)

        def solve(v):        # R v
            return (R @ v[..., None])[..., 0]

        X0_rate = -nu_rate[..., None] * solve(dL_times(X0[:, driven])) + solve(input_rates[:, driven])
        lag = np.zeros_like(X0)
        lag[:, driven] = 1j * solve(dL_times(X0_rate))
        return lag

    def _resolvent(self, driven: np.ndarray) -> np.ndarray:
        """R = L^-1 of the loop at the lines ``driven`` (S, driven, 16, 16), kept with the
        model's matrices like the loops: the direct response and the sweep's lag solve
        with it three times, and a model that differs only in its inputs reuses it."""
        loop = self.loop
        return self.model.kept(("resolvent", self.nu.tobytes(), self.omega.tobytes(), self.slip_hz.tobytes(),
                                driven.tobytes()), lambda: np.linalg.inv(loop[:, driven]))

    def _direct_response(self, inputs: np.ndarray) -> np.ndarray:
        """The loop's response to the direct inputs (S, nodes, 16), solved at the lines they
        drive only (the others' is zero)."""
        driven = np.nonzero(np.any(inputs != 0, axis=(0, 2)))[0]
        X = np.zeros_like(inputs)
        if len(driven):
            X[:, driven] = (self._resolvent(driven) @ inputs[:, driven, :, None])[..., 0]
        return X

    def _pull_response(self):
        """(states per unit force (F_x, F_y) at each pull's station (S, nodes, 16, 2 pulls),
        the pull stations' output rows (2 pulls, 16), P_up (S, 2 pulls, 2 pulls), and for
        each chain of lines of one order k (``chains``: the turning part couples (k, m) to
        (k, m +- 1) only) the inverse of its system I - H P), kept with the model's matrices
        and the pulls' field angles: a model that differs only in its inputs (a balance
        state, a runout) reuses them, one that differs in a field angle the receptance.

        Turning part: F = P_up d e^{2 j Omega t} + P_down d e^{-2 j Omega t} on the
        displacements d at the pull stations, so line (k, m) feels d of (k, m - 1) through
        P_up and of (k, m + 1) through P_down: d_n = C X_direct_n + H_n (P_up d_(k,m-1) +
        P_down d_(k,m+1)), H = C X_per_pull_force the receptance at the stations."""
        model = self.model

        def compute():
            X_force, C_pulls, H = self._pull_receptance()
            P_up = self._turning_pull_matrix()
            return X_force, C_pulls, P_up, self._chain_inverses(H[:, self.chains()], P_up)

        angles = tuple(t.field_angle for t in model.pulls)
        return model.kept(("pull response", self.nu.tobytes(), self.slip_hz.tobytes(), self.theta0, angles), compute)

    def _pull_receptance(self):
        """(states per unit force at the pull stations (S, nodes, 16, 2 pulls), the stations'
        output rows (2 pulls, 16), the receptance H there (S, nodes, 2 pulls, 2 pulls)), kept
        with the model's matrices (the pulls' field angles do not enter them)."""
        model = self.model

        def compute():
            S, N = self.nu.shape
            B_pulls = np.hstack([model.B_force(t.z) for t in model.pulls])
            X_force = np.linalg.solve(self.loop, np.broadcast_to(B_pulls, (S, N) + B_pulls.shape))
            C_pulls = np.vstack([model.C_station(t.z) for t in model.pulls])
            return X_force, C_pulls, C_pulls @ X_force

        return model.kept(("pull receptance", self.nu.tobytes(), self.slip_hz.tobytes()), compute)

    def _turning_pull_matrix(self) -> np.ndarray:
        """P_up (S, 2 pulls, 2 pulls): the turning part's force F = c0 conj(d) e^{2 j Omega t},
        c0 = k_c / 2 e^{2 j (field angle + theta0)} (k_c the pull's stiffness at the slip,
        N/m; docs/physics.md, "Unbalanced magnetic pull", paper eqs 1-15), on (F_x, F_y) per unit (X, Y), N/m."""
        pulls, strengths = self.model.pulls, self.model.pull_strengths(self.slip_hz)
        P_up = np.zeros((len(self.omega), 2 * len(pulls), 2 * len(pulls)), complex)
        for i, t in enumerate(pulls):
            c0 = strengths[:, i] / 2 * np.exp(2j * (t.field_angle + self.theta0))
            P_up[:, 2 * i:2 * i + 2, 2 * i:2 * i + 2] = (c0 / 2)[:, None, None] * np.array([[1, -1j], [-1j, -1]])
        return P_up

    @staticmethod
    def _chain_inverses(Hc: np.ndarray, P_up: np.ndarray) -> np.ndarray:
        """The inverses of the systems I - H P of the chains of lines (S, chains, n npf,
        n npf), Hc their lines' receptances (S, chains, n, npf, npf): line m feels m - 1
        through P_up, m + 1 through conj(P_up). All chains in one batched inverse."""
        S, C, n, npf = Hc.shape[0], Hc.shape[1], Hc.shape[2], P_up.shape[-1]
        system = np.zeros((S, C, n, npf, n, npf), complex)
        system[:, :, np.arange(n), :, np.arange(n), :] = np.eye(npf)
        lower, upper = np.arange(n - 1), np.arange(1, n)
        up, down = P_up[:, None, None], np.conj(P_up)[:, None, None]
        system[:, :, upper, :, lower, :] -= np.moveaxis(Hc[:, :, 1:] @ up, 2, 0)      # d of m - 1
        system[:, :, lower, :, upper, :] -= np.moveaxis(Hc[:, :, :-1] @ down, 2, 0)   # d of m + 1
        return np.linalg.inv(system.reshape(S, C, n * npf, n * npf))

    def chains(self) -> np.ndarray:
        """The lines of each order k, by m ascending (chains, lines of one; the nodes list
        them so: k, then m, each order with the same m)."""
        if "_chains" not in self.__dict__:
            ks = np.array([k for k, _ in self.nodes])
            self._chains = np.array([np.nonzero(ks == k)[0] for k in dict.fromkeys(ks.tolist())])
        return self._chains

    def _pull_coupling(self, X_direct) -> np.ndarray:
        """The states the turning part of the pulls adds at each point and node (S, nodes, 16)
        (``_pull_response``)."""
        X_force, C_pulls, P_up, inverses = self._pull_response()
        S, N = self.nu.shape
        npf = C_pulls.shape[0]
        chains = self.chains()
        C, n = chains.shape
        d_direct = X_direct @ C_pulls.T                     # (S, nodes, 2 pulls)
        d = (inverses @ d_direct[:, chains].reshape(S, C, n * npf, 1)).reshape(S, C, n, npf)
        force = np.zeros((S, N, npf), complex)              # the turning pull force at each node
        force[:, chains[:, 1:]] += d[:, :, :-1] @ np.swapaxes(P_up, 1, 2)[:, None]          # from m - 1 through P_up
        force[:, chains[:, :-1]] += d[:, :, 1:] @ np.swapaxes(np.conj(P_up), 1, 2)[:, None]
        return np.einsum("snab,snb->sna", X_force, force)


class SteadyState:
    """Steady state at spin omega (rad/s), slip (Hz), rotor angle theta(t) = theta0 + omega t:
    ``SteadyStates`` at one operating point (see it for ``alpha``, the quasi-steady state
    of a slow ramp). ``X`` (nodes, 16) and ``Y`` (nodes, 4) hold its lines at ``nu``."""

    def __init__(self, machine, effects: dict, omega: float, slip_hz: float, theta0: float = 0.0,
                 M: int = M_DEFAULT, alpha: float = 0.0, model: LinearModel | None = None):
        """``model``: the linear model with these effects, when the caller has it
        (LinearModel.with_inputs), at this or another operating point (its matrices follow
        the speed and slip, LinearModel.speed_changes); built here otherwise."""
        self.omega, self.slip_hz, self.theta0 = float(omega), float(slip_hz), float(theta0)
        self.alpha = float(alpha)
        self.model = model if model is not None else LinearModel(machine, effects, omega, slip_hz)
        self.Omega = omega + np.pi * slip_hz      # speed of the pull's axis, rad/s
        states = SteadyStates(self.model, [omega], [slip_hz], [alpha], theta0, M)
        self.nodes, self.index = states.nodes, states.index
        self.nu, self.X, self.Y = states.nu[0], states.X[0], states.Y[0]
        self.reading_added = states.reading_added[0]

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
    """1X phasors of (x1, y1, x2, y2), m: reading = Re(X e^{j theta_r}), of the time-invariant
    model: the effects that declare a turning pull, a factor on it, or a reading are left out."""
    left_out = (TurningPull, PullFactor, ReadingAtOrder)
    eff = {k: e for k, e in effects.items() if not any(isinstance(t, left_out) for t in e.linear_part())}
    ss = SteadyState(machine, eff, rpm * np.pi / 30, slip_hz)
    return 2 * ss.Y[ss.index[(1, 0)]]
