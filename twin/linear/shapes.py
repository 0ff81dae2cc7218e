"""Mode shapes of the rotor on its bearings, and each bearing's equivalent stiffness and
damping at a mode's frequency.

Shape: the eigenvector's displacements at the two sensor planes, X_1 and X_2 (x and y
together); their ratio r = X_2 / X_1 (least squares over x and y) is real for an undamped
symmetric rotor: the mode is cylindrical when the planes move in phase (Re r > 0) and
conical when they move against each other (Re r < 0). ``plane_ratio`` is Re r: the
amplitude of plane 2 over plane 1, signed.

Equivalent bearing: the controller's frequency response G_a(j nu), i_a = -G_a r_a
(A per m of reading; the PID's K_a K_c g_a K_t [1 + 1/(T_i s) + T_d s/(1 + tau_d s)],
a digital controller's with Tustin's s_T = (2j/T) tan(nu T/2) for s and the hold
(1 - e^{-j nu T})/(j nu T)) gives the force at actuator j, F = k_s X_b - k_i G X_s. For a
mode of shape v at frequency nu the probe sees X_s of v and the actuator X_b of v, so the
bearing acts on the mode as F = -(k + j nu c) X_b with
    k + j nu c = sum over the bearing's axes of conj(X_b) (k_i G X_s - k_s X_b) / sum |X_b|^2,
the non-collocation (X_s != X_b) included. A rigid rotor on springs k and dampers c at the
actuator planes then has the mode's frequency and damping (tests/test_stability.py).

With the bearings' axes turned (geometry.sensor_angle_deg, actuator_angle_deg) axis a's
PID acts on probe a, X_s,a = (R_s X_s)_a, and drives coil pair a, whose force turns back
into the machine's frame by R_a^T (R_s, R_a: a bearing's 2x2 blocks of the model's
``R_sensors``, ``R_actuators``; k_s is isotropic). In the machine's frame
    F = k_s X_b - k_i R_a^T G R_s X_s,   G = diag(G_x, G_y) of the bearing's two axes,
so in the sums above k_i G X_s is k_i R_a^T G R_s X_s: equal angles with equal gains leave
it as it is (the aligned bearing turned), probes off their coils (R_a^T R_s a turn by the
angle between them) or unequal gains (anisotropy) at an angle do not. The bearing as a 2x2
dynamic stiffness on X_b (F = -K X_b), with the mode's plane ratio rho = X_s/X_b (least
squares over x and y) for the non-collocation, is
    K = k_i rho R_a^T G R_s - k_s I,
the stiffness matrix Re K and the damping matrix Im K / nu (``BearingEquivalent.matrix``):
its cross terms are the coupling a turn between probe and coils makes, and a rigid rotor on
these 2x2 springs and dampers has the mode's frequency and damping (tests/test_axes_currents.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.linear.model import NQ, Mode, station_rows


def controller_response(model, nu, hold: bool = True) -> np.ndarray:
    """G_a(j nu) of the four axes (x1, y1, x2, y2), (len(nu), 4) complex, A per m of reading:
    the control current is i_a = -G_a r_a. A digital controller's with its hold, as the
    rotor feels the current (``hold`` False: the current at the samples); the loop's lags
    (``LinearModel.path_factors``) in it."""
    a = model.suspension
    nu = np.atleast_1d(np.asarray(nu, float))
    if model.sampled:
        half = 0.5 * nu * model.T
        s = 2j / model.T * np.tan(half)
        zoh = np.exp(-1j * half) * np.sinc(half / np.pi) if hold else np.ones_like(s)
    else:
        s = 1j * nu
        zoh = np.ones_like(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        bracket = 1.0 + a.inv_ti / s + a.t_d * s / (1.0 + a.tau_d * s)
    on_current, on_reading = model.path_factors(nu)     # the loop's lags (amplifier, delay, probe)
    return (zoh * on_current * on_reading * bracket * a.K_t)[:, None] * (a.K_ac * model.gains)[None, :]


def plane_displacements(model, v: np.ndarray, planes) -> np.ndarray:
    """(X, Y) of the eigenvector v (its first NQ entries q) at the stations ``planes``, (len, 2)."""
    return np.array([station_rows(z) @ v[:NQ] for z in planes])


def plane_ratio(model, v: np.ndarray) -> complex:
    """X_2 / X_1 of the eigenvector at the sensor planes, least squares over x and y."""
    s1, s2 = plane_displacements(model, v, model.z_s)
    den = np.vdot(s1, s1)
    return complex(np.vdot(s1, s2) / den) if abs(den) > 0 else complex("inf")


def shape_name(ratio: complex) -> str:
    return "cylindrical" if ratio.real > 0 else "conical"


def describe_pole(model, v: np.ndarray) -> str:
    """A few words for the motion of an eigenvector: 'a conical mode' and the like."""
    r = plane_ratio(model, v)
    if not np.isfinite(r):
        return "a mode of the rotor's plane 2 alone"
    return f"a {shape_name(r)} mode (plane 2/plane 1 {r.real:+.2f})"


@dataclass(frozen=True)
class BearingEquivalent:
    """A bearing as a spring and a damper at its actuator plane, for one mode; ``matrix``:
    the 2x2 complex dynamic stiffness K (machine frame, F = -K X_b) at the mode's frequency,
    whose real part is the stiffness matrix and imaginary part over nu the damping matrix."""
    stiffness_n_m: float
    damping_n_s_m: float
    matrix: np.ndarray = field(repr=False, compare=False, default=None)
    nu: float = field(repr=False, compare=False, default=0.0)

    @property
    def stiffness_matrix(self) -> np.ndarray:
        """2x2, N/m: Re K (machine frame, F_x, F_y per X_b, Y_b)."""
        return self.matrix.real

    @property
    def damping_matrix(self) -> np.ndarray:
        """2x2, N s/m: Im K / nu."""
        return self.matrix.imag / self.nu

    def to_dict(self) -> dict:
        out = {"stiffness_n_m": self.stiffness_n_m, "damping_n_s_m": self.damping_n_s_m}
        if self.matrix is not None:
            out["stiffness_matrix_n_m"] = self.stiffness_matrix.tolist()
            out["damping_matrix_n_s_m"] = self.damping_matrix.tolist()
        return out


@dataclass(frozen=True)
class ModeShape:
    """A rotor mode with its shape and the bearings' equivalent stiffness and damping at its
    frequency. ``vector``: the eigenvector (q, q', controller states)."""
    freq_hz: float
    zeta: float
    whirl: str
    shape: str
    plane_ratio: float
    bearings: tuple[BearingEquivalent, BearingEquivalent]
    eigenvalue: complex = field(repr=False, compare=False, default=0j)
    vector: np.ndarray = field(repr=False, compare=False, default=None)

    def to_dict(self) -> dict:
        return {"freq_hz": self.freq_hz, "rpm": self.freq_hz * 60, "zeta": self.zeta, "whirl": self.whirl,
                "shape": self.shape, "plane_ratio": self.plane_ratio,
                "bearings": [b.to_dict() for b in self.bearings]}


def equivalent_bearings(model, nu: float, v: np.ndarray) -> tuple[BearingEquivalent, BearingEquivalent]:
    """Each bearing's equivalent (k N/m, c N s/m) for the motion v at nu rad/s (module doc)."""
    a = model.suspension
    G = controller_response(model, [nu])[0]
    Xb = plane_displacements(model, v, a.z_b)
    Xs = plane_displacements(model, v, model.z_s)
    out = []
    for j in range(2):
        xb, xs, b = Xb[j], Xs[j], slice(2 * j, 2 * j + 2)
        # the bearing's current force per metre of sensor-plane displacement, machine frame
        KG = model.R_actuators[b, b].T @ np.diag(a.k_i * G[b]) @ model.R_sensors[b, b]
        den = np.sum(np.abs(xb) ** 2)
        K = np.vdot(xb, KG @ xs - a.k_s * xb) / den
        rho = np.vdot(xb, xs) / den
        matrix = rho * KG - a.k_s * np.eye(2)
        out.append(BearingEquivalent(float(K.real), float(K.imag / nu), matrix, float(nu)))
    return tuple(out)


def mode_shapes(model, **kwargs) -> list[ModeShape]:
    """``model.rotor_modes(**kwargs)``, each with its shape and the equivalent bearings."""
    lam, vec = model.poles()
    used = set()
    out = []
    for mode in model.rotor_modes(**kwargs):
        i = _pole_of(mode, lam, used)
        v = vec[:, i]
        r = plane_ratio(model, v)
        nu = float(lam[i].imag)
        out.append(ModeShape(mode.freq_hz, mode.zeta, mode.whirl, shape_name(r), float(r.real),
                             equivalent_bearings(model, nu, v), complex(lam[i]), v))
    return out


def _pole_of(mode: Mode, lam: np.ndarray, used: set) -> int:
    """The index of the pole a rotor mode was made from (each used once: a degenerate pair
    has two)."""
    target = mode.freq_hz * 2 * np.pi
    cand = [i for i in np.argsort(np.abs(lam.imag - target)) if i not in used and lam[i].imag > 0]
    best = min(cand[:4], key=lambda i: abs(lam[i].imag - target) + abs(-lam[i].real / abs(lam[i]) - mode.zeta) * abs(lam[i]))
    used.add(best)
    return best
