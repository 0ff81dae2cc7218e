"""Linear model of the levitated rotor: state space, modes, critical speeds.

Radial motion only, about the centred equilibrium (gravity is carried by the
integrators). Coordinates q = (x, y, p_x, p_y): centre of gravity and slopes, so the
axis at station z is X = x + z p_x, Y = y + z p_y. Rigid-body equations with the
gyroscopic coupling of the spinning rotor (omega about +z):
    m x'' = Q_x,  m y'' = Q_y,
    J_t p_x'' + J_p omega p_y' = Q_px,   J_t p_y'' - J_p omega p_x' = Q_py,
with Q = sum over stations of (F_x, F_y, z F_x, z F_y).
State: (q, q', I_a, w_a) with the PID integral I and filter state w of the four
radial axes a = x1, y1, x2, y2 (see twin.effects.amb). 16 states.

Each bearing's probes read along their own axes (geometry.sensor_angle_deg: probe x at
that angle from the machine's x axis, y 90 degrees further) and its coils push along the
actuator axes (geometry.actuator_angle_deg): the sensor rows Ts and the bearing rows Tb
are the machine-frame station rows turned into those axes (``R_sensors``, ``R_actuators``),
so axis a's PID acts on probe a and drives coil pair a, and the controller's states, the
readings (``C_sensors``) and the reading inputs are the probes'. k_s is isotropic, so only
the current's direction turns. Forces and displacements at stations (``B_force``,
``C_station``) stay in the machine's frame.

A digital controller (the Suspension's sample_rate_hz > 0, as twin.sim.kernel's ``_tick``
runs it: sample every T, Tustin's rule on I and w, zero-order hold of the current) has
two descriptions here: ``loop_matrix`` at a frequency nu (Tustin's s_T = (2j/T) tan(nu T/2)
for j nu in the controller's rows, the hold's (1 - e^{-j nu T})/(j nu T) on the current),
exact but for the hold's aliases (twin.linear.harmonic), which the harmonic steady state
solves; and ``sampled_map``, the loop from one sample to the next with the rotor under
the held current integrated exactly, whose eigenvalues mu give the modes,
lambda = ln(mu)/T (Floquet exponents, exact). The two agree on the rotor modes to 4e-11
at 20 kHz (tests/test_digital_controller.py). ``A`` stays the continuous law's.

A turning pull (the motor's) F = k_c (u . d) u splits (complex coordinates,
u = e^{j theta_s}) into an isotropic part k_c d / 2, which is time-invariant and belongs
here, and a turning part k_c conj(d) e^{2 j theta_s} / 2, which twin.linear.harmonic
handles.
"""
from __future__ import annotations

import copy
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from twin.core import memo
from twin.effects.base import axes_params
from twin.effects.linear_terms import (GainFactors, LoopLag, PullFactor, ReadingAtOrder, SpinForce, Stiffness,
                                      Suspension, TurningPull)

LOOPS_KEPT = 16     # results of its matrices a model keeps (loop matrices by their frequencies, ..),
LOOP_KEPT_SIZE = 256  # each at most this many frequencies (a harmonic steady state's lines)
#: terms that only drive the model (forces locked to the rotor angle, additions to the
#: readings): they leave its matrices as they are
INPUT_TERMS = (SpinForce, ReadingAtOrder)

NQ, NS = 4, 16
POLE_ITERATIONS = 60   # Newton steps, at most, that carry a pole of the model without its loop lags onto the lags'
POLE_TOL = 1e-12       # a pole has converged when its Newton step is below this times its size


def station_rows(zeta: float) -> np.ndarray:
    """2x4 map from q to the axis displacement (X, Y) at station zeta."""
    return np.array([[1.0, 0.0, zeta, 0.0], [0.0, 1.0, 0.0, zeta]])


def axis_rotation(cos_sin) -> np.ndarray:
    """4x4 block-diagonal map from the machine-frame (X, Y) of bearings 1 and 2 to the
    components along axes at angles a_j from x: ((cos a, sin a), (-sin a, cos a)) per bearing;
    ``cos_sin`` = (cos a_1, sin a_1, cos a_2, sin a_2)."""
    R = np.zeros((4, 4))
    for j in range(2):
        c, s = cos_sin[2 * j], cos_sin[2 * j + 1]
        R[2 * j:2 * j + 2, 2 * j:2 * j + 2] = ((c, s), (-s, c))
    return R


def axis_rotations(machine) -> tuple[np.ndarray, np.ndarray]:
    """(R_sensors, R_actuators): the 4x4 maps (``axis_rotation``) of the machine frame's
    (X1, Y1, X2, Y2) to the components along each bearing's probe axes and along its coils'
    axes (geometry.sensor_angle_deg, actuator_angle_deg; identities when none is turned)."""
    axes = axes_params(machine)
    return axis_rotation(axes[1:5]), axis_rotation(axes[5:9])


def cplx_matrix(a: complex) -> np.ndarray:
    """Real 2x2 matrix of z -> a z in complex coordinates z = x + j y."""
    return np.array([[a.real, -a.imag], [a.imag, a.real]])


def as_in_matrices(term):
    """A declared term as the model's matrices hold it: a TurningPull without its field angle
    (only the steady state's coupling of the lines reads it, twin.linear.harmonic)."""
    return replace(term, field_angle=0.0) if isinstance(term, TurningPull) else term


def model_key(machine, effects: dict, inputs: bool = True) -> tuple | None:
    """What a linear model of these effects is built from: the rotor and the geometry, and
    every declared term (with ``inputs`` False, all but the INPUT_TERMS, which only drive
    it: the key of its matrices, equal for models that differ only in their inputs,
    ``with_inputs``; a TurningPull's field angle, which only turns the lines it couples, is
    left out of it too). None when a term cannot be compared (it then has no key)."""
    terms = tuple(t if inputs else as_in_matrices(t) for e in effects.values() for t in e.linear_part()
                  if inputs or not isinstance(t, INPUT_TERMS))
    frame = tuple(sorted((section, k, repr(v)) for section in ("rotor", "geometry")
                         for k, v in machine[section].items()))
    try:
        hash(terms)
    except TypeError:
        return None
    return frame, terms


class LinearModel:
    """State space x' = A x + B u of the machine with the given effects at spin omega (rad/s).

    The sum of what the effects declare (``Effect.linear_part``, twin.effects.linear_terms):
    one Suspension, the GainFactors on it, the Stiffness terms and the isotropic part of
    every TurningPull (its k_c times the PullFactors at ``slip_hz``)."""

    def __init__(self, machine, effects: dict, omega: float = 0.0, slip_hz: float = 0.0):
        self.machine, self.effects = machine, effects
        self.omega, self.slip_hz = float(omega), float(slip_hz)
        r, g = machine["rotor"], machine["geometry"]
        self.z_s = (g["sensor1_z"], g["sensor2_z"])
        self.axes_turned = axes_params(machine)[0] != 0.0
        #: 4x4 maps of the machine-frame displacements (X1, Y1, X2, Y2) at the sensor and the
        #: actuator planes to those along each bearing's probe and actuator axes
        self.R_sensors, self.R_actuators = axis_rotations(machine)
        self.mass = r["mass"]
        self.M = np.diag([r["mass"], r["mass"], r["J_transverse"], r["J_transverse"]])
        self.J_p = r["J_polar"]
        self.terms = [t for e in effects.values() for t in e.linear_part()]
        suspensions = self.declared(Suspension)
        if len(suspensions) != 1:
            raise ValueError(f"the linear model needs exactly one Suspension term (the magnetic bearings), "
                             f"got {len(suspensions)}")
        self.suspension = suspensions[0]
        rate = self.suspension.sample_rate_hz
        self.T = 1.0 / rate if rate > 0 else 0.0   # the digital controller's sample period s; 0: continuous
        self.lags = self.declared(LoopLag)   # the loop's dynamic elements (amplifier, delay, probe electronics)
        self.gains = np.ones(4)           # controller gain factors of x1, y1, x2, y2
        for t in self.declared(GainFactors):
            self.gains = self.gains * np.asarray(t.factors, float)
        self.pulls = [self._with_factors(t) for t in self.declared(TurningPull)]   # k_c at this slip
        self.K_added = np.zeros((NQ, NQ))  # declared stiffness in q: generalised force Q = K_added q
        for t in self.declared(Stiffness):
            self._add_force_gradient(t.z, -np.asarray(t.K, float))
        for t in self.pulls:               # the pull's isotropic part, F = k_c d / 2
            self._add_force_gradient(t.z, cplx_matrix(t.k_c / 2))
        self._build()
        self._kept: dict = {}             # results of the matrices (kept)

    def declared(self, kind: type) -> list:
        """The effects' terms of one type, in the effects' order."""
        return [t for t in self.terms if isinstance(t, kind)]

    def with_inputs(self, effects: dict) -> "LinearModel":
        """This model driven by the inputs of ``effects`` (their INPUT_TERMS) and with their
        pulls' field angles, its matrices kept: for effects that differ from this model's in
        these only (a balance state, a runout, a pull's angle), at no cost of a rebuild."""
        out = copy.copy(self)
        out.effects = effects
        taken = (*INPUT_TERMS, TurningPull)
        out.terms = ([t for t in self.terms if not isinstance(t, taken)]
                     + [t for e in effects.values() for t in e.linear_part() if isinstance(t, taken)])
        out.pulls = [out._with_factors(t) for t in out.declared(TurningPull)]
        return out

    def _with_factors(self, pull: TurningPull, slip_hz: float | None = None) -> TurningPull:
        """The pull with its k_c times the PullFactors at ``slip_hz`` (default the model's)."""
        k_c = pull.k_c
        for t in self.declared(PullFactor):
            k_c = k_c * t.of_slip(self.slip_hz if slip_hz is None else slip_hz)
        return replace(pull, k_c=k_c)

    def _add_force_gradient(self, zeta: float, dF_dX: np.ndarray):
        """A force F = dF_dX (X, Y) at station zeta (2x2, N/m), proportional to the displacement there."""
        T = station_rows(zeta)
        self.K_added += T.T @ dF_dX @ T

    # matrices ------------------------------------------------------------------
    def _build(self):
        a = self.suspension
        Minv = np.linalg.inv(self.M)                     # inverse mass matrix
        G = np.zeros((NQ, NQ))                           # gyroscopic matrix
        G[2, 3], G[3, 2] = self.J_p * self.omega, -self.J_p * self.omega
        Tb = np.vstack([station_rows(a.z_b[0]), station_rows(a.z_b[1])])  # 4x4 bearing rows
        Ts = np.vstack([station_rows(self.z_s[0]), station_rows(self.z_s[1])])  # 4x4 sensor rows
        if self.axes_turned:   # along each bearing's probe and actuator axes
            Ts, Tb = self.R_sensors @ Ts, self.R_actuators @ Tb
        self.Ts = Ts
        Kg = a.K_ac * self.gains                         # per-axis K_a K_c (1 -/+ delta)
        cP = a.K_t * (1 + a.t_d / a.tau_d)               # bracket per metre of reading
        # i_c = -Kg [cP * r + inv_ti I - t_d/tau_d w], r = Ts q + rho
        Ki_q = -(Kg * cP)[:, None] * Ts                  # 4x4: current from q
        Ki_I = -np.diag(Kg * a.inv_ti)
        Ki_w = np.diag(Kg * a.t_d / a.tau_d)
        K_q = Tb.T @ (a.k_s * Tb + a.k_i * Ki_q) + self.K_added
        A = np.zeros((NS, NS))
        A[0:4, 4:8] = np.eye(4)
        A[4:8, 0:4] = Minv @ K_q
        A[4:8, 4:8] = -Minv @ G
        A[4:8, 8:12] = Minv @ Tb.T @ (a.k_i * Ki_I)
        A[4:8, 12:16] = Minv @ Tb.T @ (a.k_i * Ki_w)
        A[8:12, 0:4] = a.K_t * Ts
        A[12:16, 0:4] = a.K_t * Ts / a.tau_d
        A[12:16, 12:16] = -np.eye(4) / a.tau_d
        self.A = A
        # reading input rho (4): enters exactly like Ts q
        Br = np.zeros((NS, 4))                           # B_reading
        Br[4:8] = Minv @ Tb.T @ (a.k_i * (-(Kg * cP)[:, None] * np.eye(4)))
        Br[8:12] = a.K_t * np.eye(4)
        Br[12:16] = a.K_t * np.eye(4) / a.tau_d
        self.B_reading = Br
        self._Minv = Minv
        # the part of A through the control current (all of the controller states' columns of
        # the rotor rows, and the current's share of the q columns), which a hold delays
        Ac = np.zeros((NS, NS))
        Ac[4:8, 0:4] = Minv @ Tb.T @ (a.k_i * Ki_q)
        Ac[4:8, 8:16] = A[4:8, 8:16]
        self._A_current, self._A_rest = Ac, A - Ac
        # the same split by path, for the loop's lags: the current from the reading (through both
        # paths), the current from the controller's states, and the controller's states from the reading
        self._A_current_reading, self._A_current_states = np.zeros((NS, NS)), np.zeros((NS, NS))
        self._A_current_reading[4:8, 0:4], self._A_current_states[4:8, 8:16] = Ac[4:8, 0:4], Ac[4:8, 8:16]
        self._A_reading = np.zeros((NS, NS))
        self._A_reading[8:16, 0:4] = A[8:16, 0:4]
        self._A_fixed = A - Ac - self._A_reading
        self._B_current = Minv @ Tb.T * a.k_i            # 4x4: q'' per ampere of the axes' currents
        self._Ki = (Ki_q, Ki_I, Ki_w)
        self._Ki_reading = -np.diag(Kg * cP)               # 4x4: current per metre of reading

    @property
    def sampled(self) -> bool:
        """Whether the controller is digital (the Suspension's sample_rate_hz > 0)."""
        return self.T > 0

    def _tustin_and_hold(self, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s_T = (2j/T) tan(nu T/2), hold (1 - e^{-j nu T})/(j nu T)) at the frequencies nu."""
        half = 0.5 * nu * self.T
        s_T = 2j / self.T * np.tan(half)
        hold = np.exp(-1j * half) * np.sinc(half / np.pi)   # sinc(x) = sin(pi x)/(pi x)
        return s_T, hold

    def loop_matrix(self, nu) -> np.ndarray:
        """The loop at each frequency nu (rad/s), (len(nu), 16, 16): the steady response to
        an input b e^{j nu t} is the solution X of loop_matrix X = b.

        Continuous: j nu I - A. Digital: the controller's rows with Tustin's s_T for j nu
        (its states are then their values at the samples) and the current scaled by the
        hold; the lines the hold adds at nu + 2 pi k/T (k != 0) are left out
        (twin.linear.harmonic says how small they are). A complex nu = -j s evaluates the
        loop at s (the Laplace variable: zero determinant at a pole)."""
        nu = np.asarray(nu)
        if nu.size > LOOP_KEPT_SIZE:      # a sweep: computed, not kept
            return self._loop_matrix(nu)
        return self.kept(("loop", nu.tobytes()), lambda: self._loop_matrix(nu))

    def kept(self, key, compute):
        """A result of this model's matrices, ``compute()`` the first time, then kept (the
        last LOOPS_KEPT) for this model and the models that share its matrices
        (``with_inputs``): arrays made read-only, for a caller must not change them."""
        def read_only():
            value = compute()
            for array in (value if isinstance(value, tuple) else (value,)):
                array.setflags(write=False)
            return value

        return memo.kept(self._kept, key, read_only, LOOPS_KEPT)

    def _loop_matrix(self, nu: np.ndarray) -> np.ndarray:
        return self.loop_matrices(nu[None], np.zeros((1, NS, NS)))[0]

    # the same model at other speeds ---------------------------------------------------
    def pull_strengths(self, slips) -> np.ndarray:
        """The turning pulls' k_c at each slip (S, pulls), N/m: times the PullFactors at that slip."""
        declared = self.declared(TurningPull)
        factors = self.declared(PullFactor)
        out = np.empty((len(slips), len(declared)), complex)
        for i, slip in enumerate(np.asarray(slips, float)):
            if slip == self.slip_hz:
                out[i] = [t.k_c for t in self.pulls]
                continue
            scale = 1.0
            for f in factors:
                scale = scale * f.of_slip(slip)
            out[i] = [t.k_c * scale for t in declared]
        return out

    def speed_changes(self, omegas, slips) -> np.ndarray:
        """(S, 16, 16): A at each (omega rad/s, slip Hz) less this model's A. Two terms of
        the assembly move with the operating point, the gyroscopic coupling (J_p omega) and
        the pulls' isotropic part (k_c d / 2 with k_c at the slip); the rest stays."""
        omegas, slips = np.asarray(omegas, float), np.asarray(slips, float)
        out = np.zeros((len(omegas), NS, NS))
        G_rate = np.zeros((NQ, NQ))                      # d G / d omega
        G_rate[2, 3], G_rate[3, 2] = self.J_p, -self.J_p
        out[:, 4:8, 4:8] = -(omegas - self.omega)[:, None, None] * (self._Minv @ G_rate)[None]
        if not self.pulls or np.all(slips == self.slip_hz):
            return out
        change = (self.pull_strengths(slips) - np.array([t.k_c for t in self.pulls])[None]) / 2     # (S, pulls)
        for j, pull in enumerate(self.pulls):        # K += T^T cplx_matrix(change) T, cplx_matrix linear in it
            T = station_rows(pull.z)
            along, across = (self._Minv @ T.T @ cplx_matrix(unit) @ T for unit in (1.0, 1j))
            out[:, 4:8, 0:4] += change[:, j].real[:, None, None] * along + change[:, j].imag[:, None, None] * across
        return out

    def loop_matrices(self, nu, changes: np.ndarray) -> np.ndarray:
        """``loop_matrix`` of the models whose A is this one's plus ``changes`` (S, 16, 16)
        (``speed_changes``), at the frequencies nu (S, N) rad/s: (S, N, 16, 16)."""
        nu = np.asarray(nu)
        base = self._A_fixed if self.lags else (self._A_rest if self.sampled else self.A)
        rest = base[None] + changes
        out = -np.repeat(rest[:, None], nu.shape[1], axis=1).astype(complex)
        return self._add_frequency_terms(out, nu)

    def _add_frequency_terms(self, out: np.ndarray, nu) -> np.ndarray:
        """``out`` (..., 16, 16) plus the loop's terms in the frequency nu (...): j nu on the
        diagonal for the continuous law; for a digital controller j nu on the rotor's rows,
        Tustin's s_T on the controller's and the hold on the current's share of A."""
        diagonal = np.arange(NS)
        if not self.sampled and not self.lags:
            out[..., diagonal, diagonal] += 1j * nu[..., None]
            return out
        s_T, hold = self._tustin_and_hold(nu) if self.sampled else (1j * nu, np.ones_like(nu, complex))
        if self.lags:
            on_current, on_reading = self.path_factors(nu)
            out -= ((hold * on_current * on_reading)[..., None, None] * self._A_current_reading
                    + (hold * on_current)[..., None, None] * self._A_current_states
                    + on_reading[..., None, None] * self._A_reading)
        else:
            out -= hold[..., None, None] * self._A_current
        out[..., diagonal[:8], diagonal[:8]] += 1j * nu[..., None]
        out[..., diagonal[8:], diagonal[8:]] += s_T[..., None]
        return out

    def path_factors(self, nu) -> tuple[np.ndarray, np.ndarray]:
        """(H_current, H_reading) at the frequencies nu rad/s (any shape, complex nu = -j s for
        the Laplace variable s): the products of the LoopLags on the two paths, 1 without."""
        s = 1j * np.asarray(nu, complex)
        on = {"current": np.ones_like(s), "reading": np.ones_like(s)}
        for lag in self.lags:
            on[lag.path] = on[lag.path] * lag.factor(s)
        return on["current"], on["reading"]

    def loop_derivative(self, nu):
        """d loop_matrix / d nu at the frequencies nu (any shape): j (times the identity)
        for the continuous law, the same at any speed; for a digital controller the
        Tustin and hold terms' (..., 16, 16), by a central difference (they do not move
        with the speed either)."""
        if not self.sampled and not self.lags:
            return 1j
        nu = np.asarray(nu, float if not np.iscomplexobj(nu) else complex)
        eps = 1e-6 * max(float(np.max(np.abs(nu), initial=0.0)), 1.0)

        def moving(v):      # the terms of the loop that depend on nu
            return self._add_frequency_terms(np.zeros(v.shape + (NS, NS), complex), v)

        return (moving(nu + eps) - moving(nu - eps)) / (2 * eps)

    def reading_inputs(self, nu, readings: np.ndarray) -> np.ndarray:
        """The inputs (len(nu), 16) of additions to the probe readings (len(nu), 4) at the
        frequencies nu: the controller acts on them (through the hold when digital)."""
        return self._controlled_inputs(nu, readings, through_probe=True)

    def controller_inputs(self, nu, signals: np.ndarray) -> np.ndarray:
        """The inputs (len(nu), 16) of signals (len(nu), 4) added at the controller's input,
        in metres of reading (a voltage v there is v/K_t): as ``reading_inputs``, but after the
        probe electronics (an ISO 14839-3 injection)."""
        return self._controlled_inputs(nu, signals, through_probe=False)

    def _controlled_inputs(self, nu, signals, through_probe: bool) -> np.ndarray:
        if not self.sampled and not self.lags:
            return signals @ self.B_reading.T
        nu = np.atleast_1d(np.asarray(nu))
        hold = self._tustin_and_hold(nu)[1] if self.sampled else np.ones(len(nu), complex)
        on_current, on_reading = self.path_factors(nu)
        if not through_probe:
            on_reading = np.ones_like(on_reading)
        B = np.broadcast_to(self.B_reading, (len(nu), NS, 4)).astype(complex)
        B[:, 4:8] *= (hold * on_current * on_reading)[:, None, None]
        B[:, 8:16] *= on_reading[:, None, None]
        return np.einsum("nsr,nr->ns", B, signals)

    def current_inputs(self, currents: np.ndarray) -> np.ndarray:
        """The inputs (n, 16) of currents (n, 4) A added to the axes' coil currents (x1, y1,
        x2, y2), after the amplifier (an injection at the coils)."""
        B = np.zeros((NS, 4))
        B[4:8] = self._B_current
        return currents @ B.T

    def controller_view(self, nu) -> np.ndarray:
        """(len(nu), 4, 16): the probe signals the controller receives (x1, y1, x2, y2, m of
        reading) from the state, through the probe electronics."""
        _, on_reading = self.path_factors(np.atleast_1d(nu))
        return on_reading[:, None, None] * self.C_sensors[None]

    def coil_currents(self, nu, X: np.ndarray, readings: np.ndarray | None = None) -> np.ndarray:
        """The axes' control currents (len(nu), 4) A, in the coils (through the amplifier),
        of the states X (len(nu), 16) and (optionally) signals added at the controller's
        input (len(nu), 4, m of reading); a digital controller's as the rotor feels it (hold)."""
        nu = np.atleast_1d(np.asarray(nu))
        hold = self._tustin_and_hold(nu)[1] if self.sampled else np.ones(len(nu), complex)
        on_current, on_reading = self.path_factors(nu)
        Ki_q, Ki_I, Ki_w = self._Ki
        command = on_reading[:, None] * (X[:, 0:4] @ Ki_q.T) + X[:, 8:12] @ Ki_I.T + X[:, 12:16] @ Ki_w.T
        if readings is not None:
            command = command + readings @ self._Ki_reading.T
        return (hold * on_current)[:, None] * command

    def sampled_map(self) -> np.ndarray:
        """The digital loop from one sample to the next, 16x16: (q, q', I, w) just after
        sample n (I and w stepped on the reading of sample n) to the same just after n + 1.

        The rotor under the held current is integrated exactly (the zero-order hold's
        matrix exponential); the controller steps as twin.sim.kernel's ``_tick``:
        I_n+1 = I_n + T/2 (e_n + e_n+1), w_n+1 = ((1 - h) w_n + h (e_n + e_n+1))/(1 + h),
        h = T/(2 tau_d), e = K_t x_s."""
        from scipy.linalg import expm
        a, T = self.suspension, self.T
        Ki_q, Ki_I, Ki_w = self._Ki
        aug = np.zeros((12, 12))                         # (q, q', current) with the current held
        aug[0:8, 0:8] = self._A_rest[0:8, 0:8]
        aug[4:8, 8:12] = self._B_current
        E = expm(aug * T)
        Phi, Gamma = E[0:8, 0:8], E[0:8, 8:12]
        U = np.hstack([Ki_q, np.zeros((4, 4)), Ki_I, Ki_w])   # the current after the sample, from the state
        mech = np.hstack([Phi, np.zeros((8, 8))]) + Gamma @ U  # rotor states at the next sample
        e_now = np.zeros((4, NS))
        e_now[:, 0:4] = a.K_t * self.Ts
        e_sum = e_now + a.K_t * self.Ts @ mech[0:4]      # e_n + e_n+1 from the state after sample n
        h = T / (2 * a.tau_d)
        out = np.zeros((NS, NS))
        out[0:8] = mech
        out[8:12] = T / 2 * e_sum
        out[8:12, 8:12] += np.eye(4)
        out[12:16] = h * e_sum / (1 + h)
        out[12:16, 12:16] += (1 - h) / (1 + h) * np.eye(4)
        return out

    def B_force(self, zeta: float) -> np.ndarray:
        """16x2 input matrix of a force (F_x, F_y) at station zeta, N (read-only)."""
        def compute():
            B = np.zeros((NS, 2))
            B[4:8] = self._Minv @ station_rows(zeta).T
            return B
        return self.kept(("B_force", float(zeta)), compute)

    def C_station(self, zeta: float) -> np.ndarray:
        """2x16 output matrix of the displacement (X, Y) at station zeta, m."""
        C = np.zeros((2, NS))
        C[:, 0:4] = station_rows(zeta)
        return C

    @property
    def C_sensors(self) -> np.ndarray:
        """4x16 output matrix of the probe readings x1, y1, x2, y2, m: the sensor-plane
        displacements along each bearing's probe axes."""
        C = np.zeros((4, NS))
        C[:, 0:4] = self.Ts
        return C

    # modes ------------------------------------------------------------------------
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A, the continuous law's state matrix (the stiffness the RK4 step
        must resolve; a digital controller's states do not move between its samples)."""
        return np.linalg.eigvals(self.A)

    def poles(self) -> tuple[np.ndarray, np.ndarray]:
        """(poles 1/s, eigenvectors as columns over (q, q', I, w)) of the loop: A's, or for a
        digital controller the sampled map's, lambda = ln(mu)/T (exact at the samples;
        |Im lambda| < pi/T; a pole the map sends to 0 comes out at -inf).

        With loop lags (``LoopLag``: an amplifier, a delay, the probe electronics) the poles
        are the roots of det loop_matrix(-j s) = 0 that the model's poles without them move
        to: each carried by Newton's method on log det (its derivative is the trace of
        loop_matrix^-1 d loop_matrix / d nu), its eigenvector the loop's null vector there. The
        lags' own poles (fast and stable, or a delay's infinitely many) are not among them."""
        if not self.sampled:
            lam, vec = np.linalg.eig(self.A)
        else:
            mu, vec = np.linalg.eig(self.sampled_map())
            with np.errstate(divide="ignore"):
                lam = np.log(mu) / self.T
        if not self.lags:
            return lam, vec
        return self._carried_onto_lags(lam, vec)

    def _carried_onto_lags(self, lam: np.ndarray, vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The poles lam of the loop without its lags carried onto the loop with them (``poles``);
        one that does not converge comes out at -inf."""
        keep = np.isfinite(lam)
        nu = -1j * lam[keep]
        done = np.zeros(len(nu), bool)
        for _ in range(POLE_ITERATIONS):
            L = self.loop_matrices(nu[None], np.zeros((1, NS, NS)))[0]
            dL = np.broadcast_to(self.loop_derivative(nu), L.shape)
            step = 1.0 / np.trace(np.linalg.solve(L, dL), axis1=1, axis2=2)
            step[done] = 0.0
            nu = nu - step
            done |= np.abs(step) <= POLE_TOL * np.maximum(np.abs(nu), 1.0)
            if done.all():
                break
        L = self.loop_matrices(nu[None], np.zeros((1, NS, NS)))[0]
        null = np.linalg.svd(L)[2][:, -1, :].conj().T      # the right singular vectors of the smallest values
        out_lam = np.full(len(lam), -np.inf, complex)
        out_vec = vec.astype(complex).copy()
        out_lam[np.flatnonzero(keep)[done]] = 1j * nu[done]
        out_vec[:, np.flatnonzero(keep)[done]] = null[:, done]
        return out_lam, out_vec

    def rotor_modes(self, f_max_hz: float = 300.0, zeta_max: float = 0.7):
        """Rotor modes: [Mode(freq_hz, zeta, whirl)] sorted by frequency.

        The damped natural frequency is Im(lambda)/2 pi. The controller's own poles
        (real, overdamped, or above f_max_hz) are left out. Whirl is "forward" when
        the mode's x + j y turns with the spin, from its eigenvector at the CG. With a
        digital controller these are the sampled loop's modes (``poles``)."""
        lam, vec = self.poles()
        out = []
        for l, v in zip(lam, vec.T):
            if not np.isfinite(l):
                continue
            f = l.imag / (2 * np.pi)
            z = -l.real / abs(l) if abs(l) > 0 else 1.0
            if l.imag > 1e-6 and f < f_max_hz and z < zeta_max and f > 0.5:
                fw = np.abs(v[0] + 1j * v[1]) + np.abs(v[2] + 1j * v[3])
                bw = np.abs(v[0] - 1j * v[1]) + np.abs(v[2] - 1j * v[3])
                whirl = "forward" if fw > 1.05 * bw else ("backward" if bw > 1.05 * fw else "planar")
                out.append(Mode(float(f), float(z), whirl))
        out.sort()
        for i in range(len(out) - 1):   # a degenerate (isotropic) pair: one forward, one backward
            a, b = out[i], out[i + 1]
            if abs(a.freq_hz - b.freq_hz) < 1e-5 * a.freq_hz and abs(a.zeta - b.zeta) < 1e-5:
                out[i], out[i + 1] = a._replace(whirl="forward"), b._replace(whirl="backward")
        return out


class Mode(NamedTuple):
    freq_hz: float
    zeta: float
    whirl: str


def critical_speeds(machine, effects: dict, rpm_max: float = 6000.0, n: int = 300, whirl=("forward", "planar")):
    """Damped critical speeds: spin speeds at which a rotor mode's damped natural
    frequency equals the spin frequency (the Campbell diagram's crossings with 1X).
    Returns [{"rpm", "freq_hz", "zeta", "whirl"}] by speed; ``whirl`` selects which modes
    count (unbalance excites forward whirl; anisotropy makes modes planar)."""
    from twin.core.slip import slip_hz as table_slip

    def modes(r):
        return LinearModel(machine, effects, r * np.pi / 30, table_slip(machine, r)).rotor_modes()

    rpm = np.linspace(30.0, rpm_max, n)
    table = [modes(r) for r in rpm]
    out = []
    nm = min(len(t) for t in table)
    for k in range(nm):
        g = np.array([t[k].freq_hz * 60 - r for t, r in zip(table, rpm)])
        for i in np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]:
            lo, hi, glo = rpm[i], rpm[i + 1], g[i]
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                gm = modes(mid)[k].freq_hz * 60 - mid
                if np.sign(gm) == np.sign(glo):
                    lo = mid
                else:
                    hi = mid
            md = modes(0.5 * (lo + hi))[k]
            if md.whirl in whirl:
                out.append({"rpm": float(0.5 * (lo + hi)), "freq_hz": md.freq_hz, "zeta": md.zeta, "whirl": md.whirl})
    out.sort(key=lambda c: c["rpm"])
    merged = []
    for c in out:   # an isotropic pair (x and y) crosses at one speed
        if not merged or abs(c["rpm"] - merged[-1]["rpm"]) > 0.5 or c["whirl"] != merged[-1]["whirl"]:
            merged.append(c)
    return merged
